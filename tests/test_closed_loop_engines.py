"""Crosscheck: the output-tracking controller (paper 002 Thm 3) in closed loop in every engine.

For each controlled scenario (``spacecraft6dof-tracking``, ``rover-tracking``) every engine's
default configurations run the loop of harness/closed_loop.py -- engine state -> adapter ->
reduced state -> control -> joint forces, held over each 10 ms control period -- through
``redham.harness.execute.execute``, the path of ``redham run``, in crash-isolated workers, once per
session.  Each run is held to

* closing the loop: the tracking error falls by at least :data:`CLOSES` over the 2 s horizon;
* its committed budget (harness/budgets.json, ``kind: "closed-loop"``, written by
  benchmarks/tracking_budgets.py): final tracking error, COM error against the reference closed
  loop and, on the rover, slip, with a lower bound on the fitted decay rate -- the summary's own
  ``within_budget``, which must be assessed (not null);
* the hold's order: with the control period halved, the COM error against the reference closed
  loop (whose control is continuous) falls at order 1 -- the zero-order hold is a first-order
  approximation of it -- within :data:`ORDER_ATOL`;

and an engine that cannot run a scenario says why, only where expected.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from conftest import engines_forbidden

from redham.engines.base import ENGINE_MODULES, EngineUnavailable, get_engine, register_engine
from redham.harness.budgets import budget_for, load_budgets, within
from redham.harness.closed_loop import closed_loop_run
from redham.harness.execute import execute
from redham.harness.metrics import trajectory_errors
from redham.harness.parallel import TaskFailure, run_tasks
from redham.harness.results import trajectory_arrays
from redham.harness.runner import engine_run
from redham.scenarios import get_scenario

SCENARIOS = ("spacecraft6dof-tracking", "rover-tracking")
ENGINES = sorted(ENGINE_MODULES)
#: "The loop closes": the error falls by this factor over 2 s.  The designed decay (rate 4 /s) alone
#: gives e^-8 ~ 3e3 and the reference loop 1.5e3; the engines' measured 100 Hz loops 190x
#: (spacecraft) and 490x - 710x (rover, all four engines, docs/tracking.md), their hold's error floor included.
CLOSES = 100.0
#: |fitted - nominal| of the hold's order, as for the integrators' orders (tests/test_crosscheck.py).
#: Measured 0.81-1.0: the engine's own step error, which does not shrink with the hold, lowers it.
ORDER_ATOL = 0.5
#: Where an engine cannot run a scenario, and the words its reason must contain.
UNSUPPORTED = {("rover-tracking", "drake", "rk3"): "discrete plant",
               ("rover-tracking", "drake", "rk5-fixed"): "discrete plant"}
#: With contact (the rover's free base on the ground): the slip and the base's departure from the plane.
CONTACT_BOUNDS = {"constraint_violation_max", "base_height_departure_max_m", "base_roll_max_rad", "base_pitch_max_rad"}

_CACHE: dict[tuple, dict] = {}


def _plan(engines=ENGINES, first_only: bool = False) -> list:
    plan = []
    for e in engines:
        try:
            configs = get_engine(e).default_configs()
        except EngineUnavailable:
            continue
        plan += [(e, c) for c in (configs[:1] if first_only else configs)]
    return plan


def _expected_unsupported(scenario: str, engine: str, integrator: str) -> str | None:
    return UNSUPPORTED.get((scenario, engine, integrator)) or UNSUPPORTED.get((scenario, engine))


def _folder(tmp_path_factory, scenario: str) -> dict:
    """summary.json, timeseries and the reference loop's trajectory of one ``execute`` of a controlled
    scenario: both references and every engine's default configurations at the scenario's control period."""
    if scenario not in _CACHE:
        sc = get_scenario(scenario)
        out = tmp_path_factory.mktemp(scenario.replace("-", "_"))
        summary = execute(sc, [], _plan(), out, "pytest", render=False)
        traj = pd.read_parquet(out / "trajectories.parquet")
        _, com, quat = trajectory_arrays(traj[traj["run"] == "reference-reduced"], sc.model.N)
        _CACHE[scenario] = {"summary": summary, "ts": pd.read_parquet(out / "timeseries.parquet"),
                            "runs": {(r["engine"], r["integrator"]): r for r in summary["runs"]},
                            "reference": (com, quat)}
    return _CACHE[scenario]


def _cases():
    if engines_forbidden():     # crosscheck deselected (tests/conftest.py): no engine loads to list cases not run
        yield pytest.param(None, None, None, id="engines-not-loaded")
        return
    for s in SCENARIOS:
        for e in ENGINES:
            try:
                configs = get_engine(e).default_configs()
            except EngineUnavailable:
                yield pytest.param(s, e, None, marks=pytest.mark.skip(reason=f"{e} unavailable"), id=f"{s}-{e}")
                continue
            for i, _ in configs:
                yield pytest.param(s, e, i, id=f"{s}-{e}-{i}")


@pytest.mark.crosscheck
@pytest.mark.parametrize("scenario,engine,integrator", list(_cases()))
def test_engine_closed_loop_within_committed_budget(tmp_path_factory, scenario, engine, integrator):
    f = _folder(tmp_path_factory, scenario)
    run = f["runs"][(engine, integrator)]
    why = _expected_unsupported(scenario, engine, integrator)
    if why:
        assert run["status"] == "unsupported" and why in (run["reason"] or ""), run
        return
    assert run["status"] == "ok", run["reason"]
    m = run["metrics"]
    err = f["ts"].loc[f["ts"]["run"] == run["id"], "tracking_error"].to_numpy()
    assert err[-1] == pytest.approx(m["tracking_error_final"], rel=1e-12)
    assert err[-1] <= err[0] / CLOSES, f"error {err[0]:.3g} -> {err[-1]:.3g}: the loop does not close"
    assert m["tracking_decay_rate_designed"] == f["summary"]["control"]["designed_rate"]
    assert m["control_dt_s"] == f["summary"]["control"]["control_dt"]
    assert run["budget"] is not None, f"no committed closed-loop budget for {scenario}/{engine}/{integrator}: " \
                                      "run benchmarks/tracking_budgets.py"
    keys = {"tracking_error_final", "com_error_max_m", "tracking_decay_rate_min"}
    assert set(run["budget"]) == keys | (CONTACT_BOUNDS if scenario == "rover-tracking" else set())
    assert run["within_budget"] is True, {k: (m[k.removesuffix("_min")], b) for k, b in run["budget"].items()}


@pytest.mark.crosscheck
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_references_close_the_loop(tmp_path_factory, scenario):
    """The two reference loops agree (they integrate 002 (2.7)/(2.11) and 001 (2.8) / 002 (3.14) with the same control)."""
    f = _folder(tmp_path_factory, scenario)
    red, full = f["runs"][("reference-reduced", "dop853")], f["runs"][("reference-full", "dop853")]
    assert red["status"] == full["status"] == "ok"
    # both DOP853 at rtol = atol = 1e-10 (redham.harness.closed_loop.CLOSED_LOOP_RTOL) over 2 s: measured 4e-11 m
    assert full["metrics"]["com_error_max_m"] < 1e-8
    assert red["metrics"]["tracking_error_final"] == pytest.approx(full["metrics"]["tracking_error_final"],
                                                                   rel=1e-4)


@pytest.mark.crosscheck
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_zero_order_hold_converges_to_the_continuous_loop(tmp_path_factory, scenario):
    """Halving the control period halves the engines' departure from the reference loop (order 1)."""
    coarse = _folder(tmp_path_factory, scenario)
    sc, control_dt = get_scenario(scenario), coarse["summary"]["control"]["control_dt"]
    firsts = {}
    for e, (i, dt) in _plan():
        if not _expected_unsupported(scenario, e, i):
            firsts.setdefault(e, (i, dt))
    fine = run_tasks([(closed_loop_run, (sc, e, i, dt, sc.duration, control_dt / 2)) for e, (i, dt) in firsts.items()],
                     progress=False)
    checked = []
    for (engine, (integrator, _)), r in zip(firsts.items(), fine):
        assert not isinstance(r, TaskFailure), r.reason
        assert r.status == "ok", r.reason
        e0 = coarse["runs"][(engine, integrator)]["metrics"]["com_error_max_m"]
        e1 = float(trajectory_errors(r.com, r.quat, *coarse["reference"])[0].max())
        order = math.log2(e0 / e1)
        checked.append((engine, integrator, e0, e1, order))
        assert abs(order - 1.0) <= ORDER_ATOL, f"{engine} {integrator}: {e0:.3g} -> {e1:.3g}, order {order:.2f}"
    assert checked, "no engine ran"
    print("\n".join(f"{scenario} {e} {i}: {a:.3e} -> {b:.3e} m, order {o:.2f}" for e, i, a, b, o in checked))


# --------------------------------------------------------------------------- budget mechanics (no engines)

def test_closed_loop_budget_holds_only_where_measured():
    entry = load_budgets()["budgets"]["rover-tracking/mujoco/euler"]
    h = entry["horizons"][0]
    args = ("rover-tracking", "mujoco", "euler")
    assert budget_for(*args, h["dt"], h["duration"], h["control_dt"]) == h["bounds"]
    assert budget_for(*args, h["dt"], h["duration"], h["control_dt"] / 2) is None
    assert budget_for(*args, h["dt"], h["duration"] / 2, h["control_dt"]) is None
    assert budget_for(*args, h["dt"] / 2, h["duration"], h["control_dt"]) is None
    assert budget_for(*args, h["dt"], h["duration"]) is None          # an open-loop run of the scenario


def test_within_reads_min_keys_as_lower_bounds():
    budget = {"tracking_error_final": 1e-3, "tracking_decay_rate_min": 2.0}
    assert within(budget, {"tracking_error_final": 5e-4, "tracking_decay_rate": 2.5}) is True
    assert within(budget, {"tracking_error_final": 5e-4, "tracking_decay_rate": 1.5}) is False
    assert within(budget, {"tracking_error_final": 2e-3, "tracking_decay_rate": 2.5}) is False
    assert within(budget, {"tracking_error_final": 5e-4}) is None
    assert within(budget, {"tracking_error_final": 5e-4, "tracking_decay_rate": None}) is None


def test_committed_closed_loop_budgets_are_measured_figures():
    """Every closed-loop entry's bounds are its measured figures times the stated factors."""
    entries = {k: v for k, v in load_budgets()["budgets"].items() if v.get("kind") == "closed-loop"}
    assert {k.split("/")[0] for k in entries} == set(SCENARIOS)
    for key, v in entries.items():
        for h in v["horizons"]:
            b, m = h["bounds"], h["measured"]
            for k in ("tracking_error_final", "com_error_max_m", "constraint_violation_max"):
                if k in b:
                    np.testing.assert_allclose(b[k], v["safety"] * m[k], rtol=1e-15, err_msg=key)
            np.testing.assert_allclose(b["tracking_decay_rate_min"],
                                       (1 - v["rate_tolerance"]) * m["tracking_decay_rate"], rtol=1e-15)


# --------------------------------------------------------------------------- command line

@pytest.mark.parametrize("args,words", [
    (["run", "spacecraft6dof", "--control-dt", "0.01"], "controlled scenarios only"),
    (["run", "rover-tracking", "--control-dt", "-0.01"], "must be positive"),
])
def test_cli_refuses_a_control_period_that_does_not_apply(tmp_path, capsys, args, words):
    from redham.harness.cli import main
    out = tmp_path / "out"
    assert main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert not out.exists()


@pytest.mark.crosscheck
def test_cli_control_period_reaches_the_engine_loop(tmp_path):
    """``redham run ... --control-dt`` holds the control over that period (and says so in summary.json)."""
    import json

    from redham.harness.cli import main
    out = tmp_path / "out"
    code = main(["run", "rover-tracking", "--engines", "mujoco", "--integrator", "euler", "--duration", "0.3",
                 "--control-dt", "0.005", "--out", str(out)])
    summary = json.loads((out / "summary.json").read_text())
    run = next(r for r in summary["runs"] if r["engine"] == "mujoco")
    assert run["status"] == "ok", run["reason"]
    assert summary["control"]["control_dt"] == run["metrics"]["control_dt_s"] == 0.005
    assert run["budget"] is None and code == 0      # no budget was measured at 0.3 s and 5 ms


# --------------------------------------------------------------------------- robustness

@pytest.mark.crosscheck
def test_an_engine_that_fails_mid_loop_fails_only_its_own_run():
    """A NaN state and a segfault inside the closed loop each fail their own run with the reason;
    the healthy engine's loop beside them in the same worker pool finishes."""
    import faulty_mujoco as F
    tasks = [(F.closed_loop_in_worker, ("rover-tracking", F.NAME, fault, 1e-3, 0.3)) for fault in ("nan", "segfault")]
    tasks.append((F.closed_loop_in_worker, ("rover-tracking", "mujoco", "euler", 1e-3, 0.3)))
    nan, segv, healthy = run_tasks(tasks, progress=False)
    assert nan.status == "failed" and "non-finite state at t = 0.15 s" in nan.reason, nan.reason
    assert isinstance(segv, TaskFailure) and "SIGSEGV" in segv.reason, segv
    assert healthy.status == "ok", healthy.reason
    assert healthy.series["tracking_error"][-1] < healthy.series["tracking_error"][0]


@pytest.mark.crosscheck
def test_a_nan_in_an_open_loop_fails_the_run_at_the_sample_it_appears():
    """The open loop records only the engine's raw state during the run: a NaN there still fails the
    run at the first sample after it appears (step 150 = 0.15 s), with that time."""
    import faulty_mujoco as F
    register_engine(F.NAME, "faulty_mujoco")
    try:
        out = engine_run(get_scenario("spacecraft6dof"), F.NAME, "nan", 1e-3, 0.3)
    finally:
        ENGINE_MODULES.pop(F.NAME, None)
    assert out.status == "failed" and "non-finite state at t = 0.15 s" in out.reason, out.reason
