"""redham sweep: expansion and keys, exit 2 on unusable input, reruns skip finished runs, an interrupted
sweep resumes, a Dask sweep (real LocalCluster on loopback) equals a local one, and a worker killed
mid-sweep loses no finished run; a controlled scenario (rover-tracking) sweeps closed-loop, keyed by its
control period, and refuses seeds > 0.

Runs are tiny (spacecraft6dof for 0.2 s, rover-tracking for 0.5 s) so the module finishes in well under
90 s on two cores.
Equality between executors is exact (``==``): both run the same engine code on the same machine and
compute every metric on the client from the same stored reference, so nothing but the timing keys
may differ.
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from redham.harness import cli
from redham.harness.runner import redham_version
from redham.harness.sweep import TIMING_KEYS, load_sweep, run_key, run_sweep
from redham.reduction.model import metric

TESTS = Path(__file__).resolve().parent
HARD_TIMEOUT_S = 240          # per test; a hung executor fails its test (pytest-timeout), the session goes on

TINY = """
name = "tiny"
scenarios = ["spacecraft6dof"]
engines = ["pybullet", "mujoco"]
integrators = {pybullet = ["euler"], mujoco = ["rk4"]}
durations = [0.2]
seeds = [0, 1]
"""


# Every test here is bounded; those that load an engine (get_engine, a sweep, a worker) carry the
# crosscheck marker, the rest load none.
pytestmark = pytest.mark.timeout(HARD_TIMEOUT_S)


def _engines_or_skip(*names):
    from redham.engines.base import EngineUnavailable, get_engine
    for n in names:
        try:
            get_engine(n)
        except EngineUnavailable as e:
            pytest.skip(f"{n} unavailable: {e}")


def _write(tmp: Path, text: str, name: str = "sweep.toml") -> Path:
    p = tmp / name
    p.write_text(text)
    return p


def _runs_without_timing(summary: dict) -> list[dict]:
    out = []
    for r in summary["runs"]:
        r = dict(r)
        r["metrics"] = {k: v for k, v in (r["metrics"] or {}).items() if k not in TIMING_KEYS}
        out.append(r)
    return out


def _whole(out: Path, summary: dict) -> None:
    """Every run of the summary has its json in runs/ and, if ok, both parquet files."""
    for r in summary["runs"]:
        rec = json.loads((out / "runs" / f"{r['key']}.json").read_text())
        assert rec["entry"]["id"] == r["id"]
        if r["status"] == "ok":
            for suffix in ("traj", "ts"):
                assert (out / "runs" / f"{r['key']}.{suffix}.parquet").stat().st_size > 0


# --------------------------------------------------------------------------- expansion and keys (no runs)

@pytest.mark.crosscheck
def test_expansion_and_keys(tmp_path):
    _engines_or_skip("pybullet", "mujoco")
    p = _write(tmp_path, TINY)
    plan = load_sweep(p)
    assert [c.label for c in plan.cases] == ["spacecraft6dof@0.2s", "spacecraft6dof~s1@0.2s"]
    assert [r.label for r in plan.runs[:4]] == [
        "spacecraft6dof@0.2s/reference-reduced", "spacecraft6dof@0.2s/reference-full",
        "spacecraft6dof@0.2s/pybullet-euler-0.001", "spacecraft6dof@0.2s/mujoco-rk4-0.001"]
    assert len(plan.runs) == 8 and len({r.key for r in plan.runs}) == 8
    # the same file gives the same keys (the model is rebuilt, the hash is of its content)
    assert [r.key for r in load_sweep(p).runs] == [r.key for r in plan.runs]
    # seed 1 perturbs the state: same model, other keys
    assert plan.cases[0].model_hash == plan.cases[1].model_hash
    assert plan.cases[0].scenario.q0.tolist() != plan.cases[1].scenario.q0.tolist()
    # step and duration enter the key
    p2 = _write(tmp_path, TINY.replace("durations = [0.2]", "durations = [0.3]\nsteps = [0.002]"), "b.toml")
    assert not {r.key for r in load_sweep(p2).runs} & {r.key for r in plan.runs}
    # the match key is the key without the two versions
    from redham.harness.sweep import key_fields
    f = key_fields(plan.cases[0].scenario, 0.2, "pybullet", "euler", 1e-3)
    k1, m1 = run_key(f, plan.runs[2].engine_version, plan.redham_version)
    k2, m2 = run_key(f, "3.2.8", plan.redham_version)
    k3, m3 = run_key(f, plan.runs[2].engine_version, plan.redham_version + ".other")
    assert m1 == m2 == m3 == plan.runs[2].match_key and len({k1, k2, k3}) == 3 and k1 == plan.runs[2].key
    assert plan.redham_version == redham_version()


URDF_FILE = str(Path(__file__).resolve().parent / "data" / "merged_root.urdf")


def _refused(tmp_path, capsys, text, fragment):
    p = _write(tmp_path, text)
    assert cli.main(["sweep", str(p), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("redham: ") and fragment in err, err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("text, fragment", [
    ("scenarios = [\"spacecraft6dof\"\nengines = 3", "not valid TOML"),
    ("scenarios = [\"no-such-scenario\"]", "unknown scenario 'no-such-scenario'"),
    ("scenarios = [\"spacecraft6dof\"]\nengines = [\"havok\"]", "unknown engine 'havok'"),
    ("scenarios = [\"spacecraft6dof\"]\nengine = [\"mujoco\"]", "unknown key(s) engine"),
    ("scenarios = [\"spacecraft6dof\"]\ndurations = [-1]", "`durations` must be positive"),
    ("scenarios = [\"spacecraft6dof\"]\nseeds = [1.5]", "`seeds` must be a non-empty list of integers"),
    ("[[urdf]]\npath = \"missing.urdf\"", "urdf #1 (missing.urdf)"),
    ("engines = [\"mujoco\"]", "nothing to run"),
    ("scenarios = [\"spacecraft6dof\"]\nsteps = [1e-300]", "`steps` must be at least 1e-06"),
    ("scenarios = [\"spacecraft6dof\"]\ndurations = [1e9]", "at most 1000000 samples"),
    (f"[[urdf]]\npath = \"{URDF_FILE}\"\njoint_positions = [nan]", "`joint_positions`: value 1 is nan"),
    (f"[[urdf]]\npath = \"{URDF_FILE}\"\ngravity = [0.0, 0.0]", "`gravity` needs 3 values, got 2"),
    (f"[[urdf]]\npath = \"{URDF_FILE}\"\nbase_twist = [0, 0, 0, 0, 0, 1e9]", "`base_twist`: value 6"),
])
def test_unusable_input_exits_2_with_one_line(tmp_path, capsys, text, fragment):
    """Refused before any engine loads."""
    _refused(tmp_path, capsys, text, fragment)


@pytest.mark.crosscheck
@pytest.mark.parametrize("text, fragment", [
    ("scenarios = [\"spacecraft6dof\"]\nengines = [\"mujoco\"]\nintegrators = [\"leapfrog\"]",
     "offers none of the integrators leapfrog"),
    ("scenarios = [\"spacecraft6dof\"]\nengines = [\"mujoco\"]\nsteps = [0.003]", "does not divide"),
    ("scenarios = [\"free-body\"]\nengines = [\"mujoco\"]\ndurations = [0.5005]",
     "is not a whole number of steps of 0.001 s"),
])
def test_unusable_engine_configuration_exits_2_with_one_line(tmp_path, capsys, text, fragment):
    """Refused once the engine says what it offers (its integrators, its default step)."""
    _engines_or_skip("mujoco")
    _refused(tmp_path, capsys, text, fragment)


def test_unusable_options_exit_2(tmp_path, capsys):
    p = _write(tmp_path, TINY)
    assert cli.main(["sweep", str(tmp_path / "none.toml")]) == 2
    assert "none.toml does not exist" in capsys.readouterr().err
    assert cli.main(["sweep", str(p), "--executor", "local", "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "--scheduler needs --executor dask" in capsys.readouterr().err


@pytest.mark.crosscheck
def test_a_sweep_takes_mjcf_and_sdf_files_and_each_is_the_same_robot(tmp_path):
    """[[urdf]] entries go through the format-detecting reader: the arm written in MJCF (MuJoCo's compiler)
    and SDF (Drake's parser) becomes the same model as its URDF, and each case gets the default excitation."""
    _engines_or_skip("mujoco", "drake")
    arm = Path(__file__).resolve().parent / "data" / "formats" / "arm3"
    text = "engines = [\"mujoco\"]\ndurations = [0.1]\n" + "".join(
        f"[[urdf]]\npath = \"{arm}.{ext}\"\nbase = \"fixed\"\n" for ext in ("urdf", "xml", "sdf"))
    plan = load_sweep(_write(tmp_path, text))
    cases = {c.scenario.name: c.scenario for c in plan.cases}
    assert sorted(cases) == ["mjcf:arm3", "sdf:arm3", "urdf:arm3"]
    assert [cases[n].params["import"]["format"] for n in ("urdf:arm3", "mjcf:arm3", "sdf:arm3")] == [
        "URDF", "MJCF", "SDF"]
    ref = cases["urdf:arm3"]
    q = np.asarray(ref.q0, float)
    for name in ("mjcf:arm3", "sdf:arm3"):
        K, K0 = metric(cases[name].model, q), metric(ref.model, q)
        # each parser's own trigonometry: measured 1.6e-15 for arm3 on a fixed base (docs/sim-to-sim.md §6)
        assert np.linalg.norm(K - K0) / np.linalg.norm(K0) <= 1e-12
        assert cases[name].params["initial_state"]["how"] == ref.params["initial_state"]["how"]
        assert np.linalg.norm(cases[name].v0) > 0


# --------------------------------------------------------------------------- local executor

@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    """The TINY sweep run once on the local pool: (sweep file, result folder, SweepResult)."""
    _engines_or_skip("pybullet", "mujoco")
    d = tmp_path_factory.mktemp("local")
    p = _write(d, TINY)
    t0 = time.monotonic()
    res = run_sweep(p, d / "out", workers=2, progress=False)
    print(f"local sweep of {len(res.summary['runs'])} runs: {time.monotonic() - t0:.1f} s")
    return p, d / "out", res


@pytest.mark.crosscheck
def test_local_sweep_writes_whole_runs(local_sweep):
    p, out, res = local_sweep
    s = json.loads((out / "summary.json").read_text())
    assert res.exit_code == 0 and res.executed == 6 and res.skipped == 0      # 2 reference tasks + 4 engine runs
    assert s["complete"] is True and len(s["runs"]) == 8
    assert [r["status"] for r in s["runs"]] == ["ok"] * 8
    assert [r["engine"] for r in s["runs"][:4]] == ["reference-reduced", "reference-full", "pybullet", "mujoco"]
    assert {c["case"] for c in s["cases"]} == {"spacecraft6dof@0.2s", "spacecraft6dof~s1@0.2s"}
    assert all(c["scales"]["energy"] > 0 for c in s["cases"])
    _whole(out, s)
    # the aggregated tables hold exactly the runs of the summary; the report renders from them
    import pandas as pd
    ts = pd.read_parquet(out / "timeseries.parquet")
    assert set(ts["run"]) == {r["id"] for r in s["runs"]}
    assert (out / "report.html").stat().st_size > 100_000
    # MuJoCo RK4 at 1e-3 follows the reference far closer than semi-implicit Euler
    m = {r["id"]: r["metrics"] for r in s["runs"]}
    assert m["spacecraft6dof@0.2s/mujoco-rk4-0.001"]["com_error_max_m"] < \
        1e-3 * m["spacecraft6dof@0.2s/pybullet-euler-0.001"]["com_error_max_m"]


@pytest.mark.crosscheck
def test_rerun_skips_and_interrupted_sweep_resumes(local_sweep, tmp_path, capsys):
    p, out0, res0 = local_sweep
    out = tmp_path / "out"
    shutil.copytree(out0, out)
    stamps = {f.name: f.stat().st_mtime_ns for f in (out / "runs").iterdir()}
    # a rerun of a finished sweep runs nothing and rewrites no run
    assert cli.main(["sweep", str(p), "--out", str(out), "--workers", "2"]) == 0
    assert "0 task(s) executed, 8 run(s) already in" in capsys.readouterr().out
    assert {f.name: f.stat().st_mtime_ns for f in (out / "runs").iterdir()} == stamps
    # an interruption before a run's json was committed leaves it absent (orphan parquet files
    # and a temp file included); the next sweep runs that one and nothing else
    victim = next(r for r in res0.summary["runs"] if r["id"] == "spacecraft6dof~s1@0.2s/mujoco-rk4-0.001")
    (out / "runs" / f"{victim['key']}.json").unlink()
    (out / "runs" / f".{victim['key']}.json.x.tmp").write_text("{partial")
    res = run_sweep(p, out, workers=2, progress=False)
    assert res.executed == 1 and res.skipped == 7 and res.exit_code == 0
    assert _runs_without_timing(res.summary) == _runs_without_timing(res0.summary)
    changed = {n for n, t in stamps.items() if (out / "runs" / n).stat().st_mtime_ns != t}
    assert changed == {f"{victim['key']}.{s}" for s in ("json", "traj.parquet", "ts.parquet")}
    # a damaged parquet of a finished run (here: truncated) is detected by its checksum, set aside
    # in runs/corrupt/ and the run redone; nothing else is touched
    other = next(r for r in res0.summary["runs"] if r["id"] == "spacecraft6dof@0.2s/pybullet-euler-0.001")
    traj = out / "runs" / f"{other['key']}.traj.parquet"
    traj.write_bytes(traj.read_bytes()[:100])
    res = run_sweep(p, out, workers=2, progress=False)
    assert res.executed == 1 and res.skipped == 7 and res.exit_code == 0
    assert _runs_without_timing(res.summary) == _runs_without_timing(res0.summary)
    assert sorted(f.name.split(".")[0] for f in (out / "runs" / "corrupt").iterdir()) == [other["key"]] * 3


# --------------------------------------------------------------------------- Dask executor

@pytest.fixture(scope="module")
def cluster():
    """A real LocalCluster: scheduler in this process, two worker processes, loopback only.

    allowed-failures = 0 makes a task whose worker dies fail at once (KilledWorker) instead of
    being retried on another worker, so the kill test sees a run the machinery lost.
    """
    distributed = pytest.importorskip("distributed", reason="dask.distributed not installed (redham[dask])")
    import dask
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(TESTS), old]))   # the test engines' modules
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        c = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                     dashboard_address=None)
        client = distributed.Client(c, timeout="30s")
        try:
            yield c, client
        finally:
            client.close()
            c.close()
            if old is None:
                os.environ.pop("PYTHONPATH", None)
            else:
                os.environ["PYTHONPATH"] = old


@pytest.mark.crosscheck
def test_dask_sweep_equals_local_sweep(local_sweep, cluster, tmp_path, capsys):
    p, out_local, res_local = local_sweep
    c, _ = cluster
    out = tmp_path / "dask"
    t0 = time.monotonic()
    assert cli.main(["sweep", str(p), "--executor", "dask", "--scheduler", c.scheduler_address,
                     "--out", str(out)]) == 0
    print(f"dask sweep: {time.monotonic() - t0:.1f} s", file=sys.stderr)
    s = json.loads((out / "summary.json").read_text())
    assert s["sweep"]["executor"] == "dask" and s["complete"] is True
    local = json.loads((out_local / "summary.json").read_text())
    assert _runs_without_timing(s) == _runs_without_timing(local)
    assert [c_["scales"] for c_ in s["cases"]] == [c_["scales"] for c_ in local["cases"]]
    _whole(out, s)
    capsys.readouterr()
    assert cli.main(["compare", str(out_local), str(out), "-o", str(tmp_path / "diff.html")]) == 0
    assert "no regression" in capsys.readouterr().out


@pytest.mark.crosscheck
def test_killed_worker_loses_no_finished_run(cluster, tmp_path):
    _engines_or_skip("mujoco")
    from redham.engines.base import ENGINE_MODULES, register_engine
    c, client = cluster
    client.wait_for_workers(2, timeout=60)
    p = _write(tmp_path, """
scenarios = ["spacecraft6dof"]
engines = ["mujoco", "slow"]
integrators = {mujoco = ["euler"], slow = ["euler"]}
steps = [0.01]
durations = [0.2]
""")
    register_engine("slow", "slow_mujoco")      # 20 steps x 0.25 s: long enough to be killed mid-run
    try:
        plan = load_sweep(p)
        slow = next(r for r in plan.runs if r.engine == "slow")
        others = [r for r in plan.runs if r.engine != "slow"]
        out = tmp_path / "out"
        killed = {}

        def killer():
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                if all((out / "runs" / f"{r.key}.json").exists() for r in others):
                    for addr, keys in client.processing().items():
                        if any(str(k).startswith(f"redham-{slow.key}-") for k in keys):
                            pid = client.run(os.getpid, workers=[addr])[addr]
                            killed["stamps"] = {r.key: (out / "runs" / f"{r.key}.json").stat().st_mtime_ns
                                                for r in others}
                            os.kill(pid, 9)
                            killed["pid"] = pid
                            return
                time.sleep(0.05)

        th = threading.Thread(target=killer, daemon=True)
        th.start()
        res = run_sweep(p, out, executor="dask", scheduler=c.scheduler_address, progress=False, render=False)
        th.join(5)
        assert "pid" in killed, "the slow run finished before it could be killed"
        by_id = {r["id"]: r for r in res.summary["runs"]}
        lost = by_id[slow.label]
        assert res.exit_code == 1 and lost["status"] == "failed" and "KilledWorker" in lost["reason"]
        assert "the next sweep retries it" in lost["reason"]
        assert all(by_id[r.label]["status"] == "ok" for r in others)
        _whole(out, {"runs": [by_id[r.label] for r in others]})
        assert res.summary["complete"] is False
        # the rerun runs the lost one only and leaves the finished runs as they were
        client.wait_for_workers(2, timeout=60)
        res2 = run_sweep(p, out, executor="dask", scheduler=c.scheduler_address, progress=False, render=False)
        assert res2.executed == 1 and res2.exit_code == 0 and res2.summary["complete"] is True
        assert all(r["status"] == "ok" for r in res2.summary["runs"])
        assert {r.key: (out / "runs" / f"{r.key}.json").stat().st_mtime_ns for r in others} == killed["stamps"]
        _whole(out, res2.summary)
    finally:
        ENGINE_MODULES.pop("slow", None)


# --------------------------------------------------------------------------- controlled scenarios (closed loop)

TRACKING = """
name = "tracking"
scenarios = ["rover-tracking"]
engines = ["mujoco"]
integrators = {mujoco = ["euler"]}
steps = [1e-3]
durations = [0.5]
"""


def test_controlled_keys_hold_the_control_period_and_uncontrolled_keys_do_not(monkeypatch):
    from redham.harness.sweep import content_hash, key_fields
    from redham.scenarios import get_scenario
    from redham.scenarios.tracking import tracking_setup

    # an uncontrolled scenario's fields (and so its keys, which hash nothing else) have no control entry
    for name in ("spacecraft6dof", "rover"):
        f = key_fields(get_scenario(name), 0.2, "mujoco", "euler", 1e-3)
        assert not any("control" in k for k in f), f
    sc = get_scenario("rover-tracking")
    setup = tracking_setup(sc)
    f = key_fields(sc, 0.5, "mujoco", "euler", 1e-3)
    assert f["control_dt"] == setup.control_dt
    monkeypatch.setattr(setup, "control_dt", 2 * setup.control_dt)     # another control period: another key
    f2 = key_fields(sc, 0.5, "mujoco", "euler", 1e-3)
    assert f2["control_dt"] == 2 * f["control_dt"] and content_hash(f2) != content_hash(f)


@pytest.mark.crosscheck
@pytest.mark.parametrize("scenario", ["spacecraft6dof-tracking", "rover-tracking"])
def test_seeds_of_a_controlled_scenario_are_refused(tmp_path, capsys, scenario):
    _engines_or_skip("mujoco")
    p = _write(tmp_path, f'scenarios = ["{scenario}"]\nengines = ["mujoco"]\nseeds = [0, 1]\n')
    assert cli.main(["sweep", str(p), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"controlled scenario {scenario!r}" in err and "seeds = [0]" in err, err
    assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def tracking_sweep(tmp_path_factory):
    """rover-tracking for 0.5 s, closed-loop references and one MuJoCo closed loop: (file, folder, SweepResult)."""
    _engines_or_skip("mujoco")
    d = tmp_path_factory.mktemp("tracking")
    p = _write(d, TRACKING)
    t0 = time.monotonic()
    res = run_sweep(p, d / "out", workers=2, progress=False, render=False)
    print(f"tracking sweep of {len(res.summary['runs'])} runs: {time.monotonic() - t0:.1f} s")
    return p, d / "out", res


@pytest.mark.crosscheck
def test_controlled_scenario_sweeps_closed_loop(tracking_sweep):
    import pandas as pd

    from redham.scenarios.tracking import tracking_setup
    p, out, res = tracking_sweep
    s = res.summary
    assert res.exit_code == 0 and res.executed == 2 and s["complete"] is True
    assert [r["engine"] for r in s["runs"]] == ["reference-reduced", "reference-full", "mujoco"]
    assert [r["status"] for r in s["runs"]] == ["ok"] * 3
    _whole(out, s)
    setup = tracking_setup(res.plan.cases[0].scenario)
    assert s["control"]["control_dt"] == setup.control_dt and s["cases"][0]["control"] == s["control"]
    for r in s["runs"]:          # controlled_metrics for every run: tracking figures, energy drift null
        m = r["metrics"]
        assert m["energy_drift_rel"] is None
        assert m["tracking_error_final"] > 0 and m["tracking_decay_rate_designed"] == setup.designed_rate
        assert "tracking_decay_rate" in m       # None here: 0.5 s ends before the fit window starts
    eng = s["runs"][2]
    assert eng["metrics"]["control_dt_s"] == setup.control_dt
    # the controller acts: the engine's tracking error falls
    ts = pd.read_parquet(out / "runs" / f"{eng['key']}.ts.parquet")
    err = ts["tracking_error"].to_numpy()
    assert err[-1] == pytest.approx(eng["metrics"]["tracking_error_final"], rel=1e-12)
    assert err[-1] < 0.5 * err[0]
    # ... and the engine follows the closed-loop reference (9.5e-4 m measured; the same engine run
    # open-loop, redham.harness.runner.engine_run, is 0.92 m away from it)
    assert eng["metrics"]["com_error_max_m"] < 1e-2


@pytest.mark.crosscheck
def test_controlled_rerun_skips_finished_runs(tracking_sweep):
    p, out, res0 = tracking_sweep
    stamps = {f.name: f.stat().st_mtime_ns for f in (out / "runs").iterdir()}
    res = run_sweep(p, out, workers=2, progress=False, render=False)
    assert res.executed == 0 and res.skipped == 3 and res.stale == 0 and res.exit_code == 0
    assert {f.name: f.stat().st_mtime_ns for f in (out / "runs").iterdir()} == stamps
    assert _runs_without_timing(res.summary) == _runs_without_timing(res0.summary)


@pytest.mark.parametrize("where, fragment", [("FILE", "is an existing file, not a folder"),
                                             ("/proc/x", "cannot be written")])
def test_an_unusable_out_folder_is_refused_before_any_run(tmp_path, capsys, where, fragment):
    p = _write(tmp_path, "scenarios = [\"free-body\"]\nengines = [\"reference-full\"]\ndurations = [0.05]")
    (tmp_path / "FILE").write_text("")
    out = str(tmp_path / "FILE") if where == "FILE" else where
    assert cli.main(["sweep", str(p), "--out", out]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0], err
