"""What the verdicts catch: defects injected through the engines' own APIs (tests/faults.py) are caught, and the
same engines undamaged pass (issue 30; the full table is benchmarks/detection.py's, docs/detection.md).

A selection at relative size 1e-4 on first-order configurations (the ones people run), each engine with a
different defect in one command: through ``redham run kuka-free``, held to the committed budgets of every
metric it exercises, and through ``redham validate`` on the KUKA (fixed base, gravity), failed by the
conformance checks.  The undamaged engines run through the same wrapper at size 0, so a pass there also
shows that the wrapper itself changes nothing.
"""
from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import faults
from redham.harness.budgets import budget_for, budget_provenance, load_budgets, regression_limit, within
from redham.harness.compare import compare
from redham.harness.metrics import METRICS

TESTS = Path(__file__).resolve().parent

#: One first-order configuration per engine, the kuka-free default step (its budgets were measured there).
FIRST_ORDER = {"mujoco": "euler", "pybullet": "euler", "dart": "semi-implicit-euler", "drake": "discrete"}
#: engine -> the defect it carries in the test: every defect the engines share that kuka-free (zero gravity)
#: can show, spread over the four engines.
SELECTION = {"mujoco": "damping", "pybullet": "clock", "dart": "damping", "drake": "clock"}
SIZE = 1e-4


def _run_kuka_free(tmp_path: Path, size: float) -> tuple[int, dict, str]:
    env = {**os.environ, "PYTHONPATH": str(TESTS), "REDHAM_PLUGINS": "faults",
           faults.ENV_VAR: ",".join(f"{e}~{d}~{size:g}" for e, d in SELECTION.items())}
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "redham", "run", "kuka-free", "--engines", ",".join(FIRST_ORDER),
                        "--integrator", ",".join(f"{e}={i}" for e, i in FIRST_ORDER.items()), "--out", str(out)],
                       env=env, capture_output=True, text=True, timeout=600)
    return r.returncode, json.loads((out / "summary.json").read_text()), r.stdout + r.stderr


@pytest.mark.crosscheck
def test_run_catches_first_order_defects_of_1e_4_by_their_budgets(tmp_path):
    code, summary, text = _run_kuka_free(tmp_path, SIZE)
    assert code == 1, text
    for e in FIRST_ORDER:
        (run,) = [r for r in summary["runs"] if r["engine"] == e]
        assert run["status"] == "ok", run
        assert run["engine_version"].endswith(f"+{SELECTION[e]}~{SIZE:g}"), run["engine_version"]
        assert run["within_budget"] is False, (e, run["metrics"], run["budget"])


@pytest.mark.crosscheck
def test_the_same_engines_undamaged_pass_their_budgets(tmp_path):
    code, summary, text = _run_kuka_free(tmp_path, 0.0)
    assert code == 0, text
    for e in FIRST_ORDER:
        (run,) = [r for r in summary["runs"] if r["engine"] == e]
        assert run["within_budget"] is True, (e, run["metrics"], run["budget"])
        assert set(run["budget"]) >= {"com_error_max_m", "orientation_error_max_rad", "energy_drift_rel",
                                      "momentum_linear_drift_rel", "momentum_angular_drift_rel"}, run["budget"]


#: engine -> its defect in the validate test: on the KUKA (fixed base, gravity) every defect kind is visible.
VALIDATE_SELECTION = {"mujoco": "friction", "pybullet": "gravity", "dart": "clock", "drake": "damping", faults.TOY: "coriolis"}


@pytest.mark.crosscheck
def test_validate_catches_first_order_defects_of_1e_4_by_the_conformance_checks(tmp_path):
    """Integrator-free: the forward dynamics (accelerations) and the one-step consistency at random states
    see what a first-order trajectory's own error hides; each damaged engine fails with the check named."""
    import pybullet_data
    env = {**os.environ, "PYTHONPATH": str(TESTS), "REDHAM_PLUGINS": "faults",
           faults.ENV_VAR: ",".join(f"{e}~{d}~{SIZE:g}" for e, d in VALIDATE_SELECTION.items())}
    integ = {**FIRST_ORDER, faults.TOY: "semi-implicit-euler"}
    out = tmp_path / "out"
    urdf = Path(pybullet_data.getDataPath()) / "kuka_iiwa" / "model.urdf"
    r = subprocess.run([sys.executable, "-m", "redham", "validate", str(urdf), "--base", "fixed", "--gravity", "0", "0",
                        "-9.81", "--engines", ",".join(integ), "--integrator",
                        ",".join(f"{e}={i}" for e, i in integ.items()), "--duration", "0.2", "--out", str(out)],
                       env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 1, r.stdout + r.stderr
    summary = json.loads((out / "summary.json").read_text())
    for e in integ:
        assert summary["verdicts"][e]["verdict"] == "fail", (e, summary["verdicts"][e])
        (c,) = [c for c in summary["conformance"] if c["engine"] == e]
        failed = [name for name, check in c["checks"].items() if not check["passed"]]
        assert failed, (e, c["checks"])


def test_a_fault_spec_names_an_engine_whose_api_carries_the_defect():
    assert faults.parse("MuJoCo~Inertia~1e-4") == faults.Fault("mujoco", "inertia", 1e-4)
    for bad in ("mujoco~coriolis~1e-4", "pybullet~friction~1e-4", "mujoco~damping", "mujoco~damping~big",
                "mujoco~damping~-1e-4", "mujoco~rust~1e-4"):
        with pytest.raises(ValueError, match=faults.ENV_VAR):
            faults.parse(bad)


def test_compare_and_the_budgets_draw_the_line_of_a_regression_at_the_same_value(tmp_path):
    """A committed budget bounds a measured metric by regression_limit; compare, given that run as its
    baseline, calls a new value a regression exactly beyond the same limit."""
    key, entry = next((k, e) for k, e in load_budgets()["budgets"].items()
                      if e.get("points") and e["fixed_step"] and k.startswith("kuka-free/mujoco"))
    scenario, engine, integrator = key.split("/")
    point = next(p for p in entry["points"] if p["dt"] == 1e-3)
    budget = budget_for(scenario, engine, integrator, 1e-3, entry["duration"])
    assert budget == point["bounds"]
    metric = "com_error_max_m"
    w = entry["widths"][metric]
    limit = regression_limit(point["measured"][metric], w["rtol"], w["atol"])
    assert budget[metric] == limit
    base = {"id": "r", "scenario": scenario, "engine": engine, "engine_version": "1", "integrator": integrator,
            "dt": 1e-3, "status": "ok", "reason": None, "budget": None, "within_budget": None,
            "budget_source": {"widths": entry["widths"]}, "metrics": dict(point["measured"]), "match_key": "k"}
    # 1e-12 relative either side of the line: far inside the width (rtol 1e-6), far outside float64 round-off
    for name, value, regression in (("inside", limit * (1 - 1e-12), False), ("beyond", limit * (1 + 1e-12), True)):
        new = copy.deepcopy(base)
        new["metrics"][metric] = value
        assert within(budget, new["metrics"]) is not regression
        folders = []
        for side, run in (("b", base), ("n", new)):
            d = tmp_path / f"{name}-{side}"
            d.mkdir()
            (d / "summary.json").write_text(json.dumps({"redham_version": "0", "scenario": scenario, "runs": [run]}))
            folders.append(d)
        got = {ch.what for ch in compare(*folders).regressions}
        assert (metric in got) is regression, (name, got)


def test_every_committed_bound_is_the_regression_limit_of_its_measured_value():
    """One rule: each bound of budgets.json (a studied step's, a contact or closed-loop horizon's) is
    regression_limit of the measured value under the widths its provenance states, the widths compare uses."""
    checked = 0
    for key, entry in load_budgets()["budgets"].items():
        scenario, engine, integrator = key.split("/")
        widths = budget_provenance(scenario, engine, integrator)["widths"]
        for h in entry.get("points", []) + entry.get("horizons", []):
            for bound_key, bound in h["bounds"].items():
                metric = bound_key.removesuffix("_min")
                w = widths[metric]
                want = regression_limit(h["measured"][metric], w["rtol"], w["atol"], METRICS[metric].better)
                # the writers multiply where regression_limit adds: equal to float64 round-off
                np.testing.assert_allclose(bound, want, rtol=1e-14, atol=0, err_msg=f"{key} {bound_key}")
                checked += 1
    assert checked > 1000


@pytest.mark.crosscheck
@pytest.mark.parametrize("size, caught", [(0.0, False), (SIZE, True)])
def test_an_error_controlled_integrators_clock_is_caught_by_the_step_probe(monkeypatch, size, caught):
    """Drake rk3 and rk5 (error-controlled: validate's limit test does not assess them) with the clock 1e-4 fast
    failed no check of validate; the conformance's step probe, run at their maximum step, sees it (1.0e-4
    against its 1e-6 bound), and the undamaged Drake through the same wrapper passes (~1e-10)."""
    from redham.engines import base
    from redham.harness.conformance import conformance_run
    from redham.scenarios import get_scenario
    monkeypatch.setattr(base, "ENGINE_MODULES", dict(base.ENGINE_MODULES))
    monkeypatch.setattr(base, "_cache", {})
    monkeypatch.setenv(faults.ENV_VAR, f"drake~clock~{size:g}")
    faults.register()
    c = conformance_run(get_scenario("kuka-free").model, "drake", [("rk3", 1e-3), ("rk5", 1e-3)])
    steps = {k: v for k, v in c["checks"].items() if k.startswith("step consistency")}
    assert sorted(steps) == ["step consistency rk3", "step consistency rk5"], c
    assert all(v["passed"] is not caught for v in steps.values()), steps
    assert c["passed"] is not caught
