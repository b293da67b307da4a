"""Crosscheck: how well each engine's contact realises the rover's rolling on the plane.

The engine model has a free base under gravity on a ground plane, wheels and a
frictionless caster in contact (engines/free_base.py, scenarios/rover.py).
Contact runs have no nominal convergence order, so they are held to committed
budgets from a measured study (harness/budgets.json, ``rover/<engine>/<integrator>``,
written by benchmarks/rover_contact.py: measured slip max, COM error max
against reference-reduced and the base's departure from the plane at dt = 1e-3,
times its stated safety factor 2).  Horizon 1 s: the budgets' shortest measured
horizon, so the file stays short.  The caster's frictionlessness is checked per
engine against energy conservation, with a frictional caster as the control.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from redham.harness.budgets import budget_for, within
from redham.harness.runner import engine_run, run_metrics, run_reference_reduced, scenario_scales, run_reference_full
from redham.scenarios import get_scenario
from redham.scenarios.rover import CONTACT_FRICTION, rover_contact

pytestmark = pytest.mark.crosscheck

HORIZON = 1.0
DT = 1e-3
CONTACT_CONFIGS = [("mujoco", "euler"), ("mujoco", "implicitfast"), ("mujoco", "rk4"), ("pybullet", "euler"),
                   ("drake", "discrete"), ("dart", "semi-implicit-euler")]
SLIP_COLUMNS = ("slip_lateral", "slip_wheel_left", "slip_wheel_right")
DEPARTURE_COLUMNS = ("base_height_m", "base_roll_rad", "base_pitch_rad")
BOUNDED = ("constraint_violation_max", "com_error_max_m", "base_height_departure_max_m", "base_roll_max_rad",
           "base_pitch_max_rad")
#: Free fall over the horizon, g T^2 / 2 = 4.9 m: a base the contact did not carry would fall this far.
#: The departure budgets are micrometres, so they cannot pass by accident of the budget's size.
FREE_FALL_M = 0.5 * 9.81 * HORIZON**2


def _adapter_or_skip(engine: str):
    from redham.engines.base import EngineUnavailable, get_engine
    try:
        return get_engine(engine)
    except EngineUnavailable as e:
        pytest.skip(f"{engine} unavailable: {e}")


@pytest.fixture(scope="module")
def rover_refs():
    sc = get_scenario("rover")
    reduced, _, _ = run_reference_reduced(sc, HORIZON)
    assert reduced.status == "ok", reduced.reason
    full, tr_full = run_reference_full(sc, HORIZON)
    return sc, reduced, scenario_scales(sc, tr_full)


@pytest.mark.parametrize("engine,integrator", CONTACT_CONFIGS, ids=[f"{e}-{i}" for e, i in CONTACT_CONFIGS])
def test_contact_run_within_committed_budget(rover_refs, engine, integrator):
    sc, reduced, scales = rover_refs
    _adapter_or_skip(engine)
    run = engine_run(sc, engine, integrator, DT, HORIZON)
    assert run.status == "ok", run.reason
    assert run.reason and "carries the weight" in run.reason, "the run must say how its normal load arises"
    m = run_metrics(run, reduced, scales)
    # slip per wheel: omega_a(qdot) from the engine's own state, signed, one column per constraint
    for col in SLIP_COLUMNS + DEPARTURE_COLUMNS:
        s = run.series[col]
        assert s.shape == run.t.shape and np.all(np.isfinite(s)), col
    per_wheel_max = max(np.abs(run.series[c]).max() for c in SLIP_COLUMNS)
    assert m["constraint_violation_max"] == pytest.approx(per_wheel_max, rel=1e-12)
    assert m["base_height_departure_max_m"] == pytest.approx(np.abs(run.series["base_height_m"]).max(), rel=1e-12)
    # the weight is on the ground, not in a joint: the base starts on the plane and settles by the contact's
    # compliance, which depresses it (a contact that pulled it down or let it fall would fail here)
    z = run.series["base_height_m"]
    assert abs(z[0]) <= 1e-12 and np.median(z[len(z) // 2:]) < 0.0     # 1e-12: the state round trip's round-off
    budget = budget_for("rover", engine, integrator, DT, HORIZON)
    assert budget is not None, f"no committed rover budget for {engine}/{integrator}"
    assert set(budget) == set(BOUNDED)
    assert budget["base_height_departure_max_m"] < 1e-3 * FREE_FALL_M
    for k in BOUNDED:
        assert m[k] <= budget[k], f"{k} {m[k]:.3e} > budget {budget[k]:.3e}"
    assert within(budget, m) is True


def _caster_with_the_wheels_friction() -> dict:
    contact = rover_contact()
    contact["caster"]["friction"] = CONTACT_FRICTION
    return contact


#: One configuration per engine: the caster's friction is the contact's, not the integrator's.
CASTER_CONFIGS = [("mujoco", "euler"), ("pybullet", "euler"), ("drake", "discrete"), ("dart", "semi-implicit-euler")]
#: Measured (1 s, dt = 1e-3): a caster with the wheels' friction slides sideways while the rover turns and
#: dissipates 0.67 - 0.68 J in every engine; with the frictionless caster the engine's own energy moves by 4.7e-3 J,
#: its first-order integrator's drift.  A tenth separates them by more than a decade on either side.
CASTER_DISSIPATION_RATIO = 0.1


@pytest.mark.parametrize("engine,integrator", CASTER_CONFIGS, ids=[e for e, _ in CASTER_CONFIGS])
def test_the_caster_is_frictionless(rover_refs, engine, integrator):
    """The ideal rover conserves energy (its constraint forces do no work, 002 §7 has no inputs here): the
    engine's own energy moves far less with the frictionless caster than with a frictional one."""
    sc, _, _ = rover_refs
    _adapter_or_skip(engine)
    drift = {}
    for name, s in (("frictionless", sc), ("frictional", replace(sc, contact=_caster_with_the_wheels_friction))):
        run = engine_run(s, engine, integrator, DT, HORIZON)
        assert run.status == "ok", run.reason
        drift[name] = np.ptp(run.native_energy)
    assert drift["frictionless"] < CASTER_DISSIPATION_RATIO * drift["frictional"], drift


def test_within_checks_every_budget_key():
    budget = {"constraint_violation_max": 1e-4, "com_error_max_m": 1e-3}
    assert within(budget, {"constraint_violation_max": 5e-5, "com_error_max_m": 5e-4}) is True
    assert within(budget, {"constraint_violation_max": 2e-4, "com_error_max_m": 5e-4}) is False
    assert within(budget, {"constraint_violation_max": 5e-5, "com_error_max_m": 2e-3}) is False
    assert within(budget, {"com_error_max_m": 5e-4}) is None


def test_contact_budget_holds_only_at_the_measured_step():
    assert budget_for("rover", "mujoco", "euler", DT, HORIZON) is not None
    assert budget_for("rover", "mujoco", "euler", 5e-4, HORIZON) is None
    assert budget_for("rover", "mujoco", "euler", DT, 10.0) is None


def test_drake_continuous_plant_says_why_it_has_no_contact(rover_refs):
    sc, _, _ = rover_refs
    _adapter_or_skip("drake")
    run = engine_run(sc, "drake", "rk3", DT, HORIZON)
    assert run.status == "unsupported"
    assert run.reason and "discrete plant" in run.reason
