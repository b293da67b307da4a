"""redham compare: a manufactured regression (PyBullet with its default damping left on, as a new
"release" of PyBullet) is caught against the baseline and lined up with it across the version
change; identical folders compare clean; the rules (status, budget, rtol/atol) on hand-made folders;
exit 2 for unusable input; diff.html is self-contained with before/after plots of the moved run.
"""
from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import pytest

from redham.harness import cli
from redham.harness.compare import compare

HARD_TIMEOUT_S = 240          # per test; a hung sweep fails its test (pytest-timeout), the session goes on

SWEEP = """
scenarios = ["spacecraft6dof"]
engines = ["pybullet"]
durations = [0.2]
"""


pytestmark = pytest.mark.timeout(HARD_TIMEOUT_S)


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """(baseline, damped): the same sweep with PyBullet as shipped and with its default damping on."""
    from redham.engines.base import ENGINE_MODULES, EngineUnavailable, get_engine, register_engine
    from redham.harness.sweep import run_sweep
    try:
        get_engine("pybullet")
    except EngineUnavailable as e:
        pytest.skip(f"pybullet unavailable: {e}")
    d = tmp_path_factory.mktemp("compare")
    (d / "sweep.toml").write_text(SWEEP)
    base = run_sweep(d / "sweep.toml", d / "baseline", workers=2, progress=False)
    original = ENGINE_MODULES["pybullet"]
    register_engine("pybullet", "damped_pybullet")
    try:
        new = run_sweep(d / "sweep.toml", d / "damped", workers=2, progress=False)
    finally:
        register_engine("pybullet", original)
    # the committed budget of pybullet-euler at 1e-3 s (every metric of the 2 s study, for shorter horizons too)
    # holds the shipped engine and fails the damped one
    assert base.exit_code == 0 and new.exit_code == 1
    return d / "baseline", d / "damped"


@pytest.mark.crosscheck
def test_compare_catches_default_damping(folders, tmp_path, capsys):
    base, damped = folders
    out = tmp_path / "diff.html"
    assert cli.main(["compare", str(base), str(damped), "-o", str(out)]) == 1
    text = capsys.readouterr().out
    assert "pybullet 3.2.7 -> 3.2.7+default-damping" in text
    c = compare(base, damped)
    assert c.matched_by == "content key" and len(c.pairs) == 3      # matched across the version change
    reg = {(ch.run, ch.what) for ch in c.regressions}
    pb = "spacecraft6dof@0.2s/pybullet-euler-0.001"
    # damping is an external force: energy and both momenta drift, and the trajectory leaves the reference
    for m in ("energy_drift_rel", "momentum_linear_drift_rel", "momentum_angular_drift_rel", "com_error_max_m"):
        assert (pb, m) in reg
    assert all(run == pb for run, _ in reg)                        # the references did not move
    energy = next(ch for ch in c.regressions if ch.what == "energy_drift_rel")
    assert energy.after > 10 * energy.before
    assert c.versions["pybullet"] == (["3.2.7"], ["3.2.7+default-damping"])
    page = out.read_text()
    assert "<script src=" not in page and "Plotly" in page            # self-contained
    # before/after plots of the moved run only: five moved metrics, three panels to a figure
    assert page.count('<div class="figure" data-figure="fig-run-') == 2
    assert page.count(f'data-figure="fig-run-0-0" data-run="{pb}"') == 1
    assert "baseline \\u00b7 pybullet 3.2.7" in page and "new \\u00b7 pybullet 3.2.7+default-damping" in page
    assert 'id="regressions"' in page and page.count('class="change regression"') == len(c.regressions)


@pytest.mark.crosscheck
def test_identical_folders_compare_clean(folders, tmp_path, capsys):
    base, _ = folders
    twin = tmp_path / "twin"
    shutil.copytree(base, twin)
    assert cli.main(["compare", str(base), str(twin)]) == 0
    assert "no regression" in capsys.readouterr().out
    c = compare(base, twin)
    assert c.changes == [] and len(c.pairs) == 3
    assert (twin / "diff.html").is_file()                         # default: NEW_DIR/diff.html
    # the improvement direction is not a regression
    _, damped = folders
    back = compare(damped, base)
    assert not back.regressions and any(ch.what == "energy_drift_rel" for ch in back.changes)


# --------------------------------------------------------------------------- the rules on hand-made folders (no engine)

def _run(rid, engine="mujoco", status="ok", within=None, budget=None, key=None, **metrics):
    m = {"energy_drift_rel": 1e-6, "com_error_max_m": 1e-4, "wall_time_s": 1.0}
    m.update(metrics)
    return {"id": rid, "scenario": "s", "engine": engine, "engine_version": "1", "integrator": "rk4",
            "dt": 1e-3, "status": status, "reason": None, "within_budget": within, "budget": budget,
            "metrics": m if status == "ok" else {}, "match_key": key or rid}


def _folder(path: Path, runs) -> Path:
    path.mkdir()
    (path / "summary.json").write_text(json.dumps({"redham_version": "0.1.0", "scenario": "s", "runs": runs}))
    return path


def test_rules(tmp_path):
    base = [_run("a"), _run("b"), _run("c", status="failed"), _run("d"), _run("e"),
            _run("f", within=True, budget={"com_error_max_m": 2e-4}), _run("g", energy_drift_rel=1e-16)]
    new = copy.deepcopy(base)
    new[0]["metrics"]["energy_drift_rel"] = 1.0000005e-6     # 5e-7 worse, relative: below the default rtol 1e-6
    new[1]["status"], new[1]["metrics"] = "failed", {}         # ok -> failed
    new[2]["status"], new[2]["metrics"] = "ok", dict(base[0]["metrics"])    # failed -> ok
    new[3]["metrics"]["com_error_max_m"] = 0.5e-4              # better
    new[4]["metrics"]["wall_time_s"] = 10.0                    # timing: never judged
    new[5]["within_budget"], new[5]["metrics"]["com_error_max_m"] = False, 3e-4   # over its budget now
    new[6]["metrics"]["energy_drift_rel"] = 5e-16              # round-off: below atol
    del new[3]                                                 # ... and d is absent from the new folder
    new.append(_run("z"))                                      # only in the new folder
    b, n = _folder(tmp_path / "b", base), _folder(tmp_path / "n", new)
    c = compare(b, n)
    got = {(ch.run, ch.kind, ch.what, ch.regression) for ch in c.changes}
    assert got == {("b", "status", "status", True), ("c", "status", "status", False),
                   ("d", "missing", "status", True), ("z", "new", "status", False),
                   ("f", "budget", "budget", True), ("f", "metric", "com_error_max_m", True)}
    strict = compare(b, n, rtol=1e-8, atol=1e-18)
    extra = {(ch.run, ch.what) for ch in strict.regressions} - {(ch.run, ch.what) for ch in c.regressions}
    assert extra == {("a", "energy_drift_rel"), ("g", "energy_drift_rel")}
    assert c.matched_by == "content key"
    # folders of `redham run` have no keys: matched by scenario, engine, integrator, step, duration
    for r in base + new:
        r.pop("match_key")
    (tmp_path / "b" / "summary.json").write_text(json.dumps({"scenario": "s", "runs": base[:1]}))
    (tmp_path / "n" / "summary.json").write_text(json.dumps({"scenario": "s", "runs": new[:1]}))
    assert compare(b, n).matched_by == "name"


@pytest.mark.parametrize("case", ["missing", "not-a-result", "disjoint", "negative-rtol"])
def test_unusable_input_exits_2(tmp_path, capsys, case):
    b = _folder(tmp_path / "b", [_run("a")])
    args = ["compare", str(b)]
    if case == "missing":
        args.append(str(tmp_path / "nowhere"))
    elif case == "not-a-result":
        (tmp_path / "n").mkdir()
        (tmp_path / "n" / "summary.json").write_text("{not json")
        args.append(str(tmp_path / "n"))
    elif case == "disjoint":
        args.append(str(_folder(tmp_path / "n", [_run("other")])))
    else:
        args += [str(_folder(tmp_path / "n", [_run("a")])), "--rtol", "-0.1"]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("redham: ") and err.count("\n") == 1, err
