"""Crosscheck: every engine against the reference on the crosscheck scenarios, judged by committed data.

Parametrised over scenario x engine (``redham.harness.convergence.CROSSCHECK_SCENARIOS`` x
``redham.engines.base.ENGINE_MODULES``), on a 1 s horizon, for each of the engine's
default configurations (``default_configs()``):

* budget: the run at its default step has a COM error within its committed
  budget from ``harness/budgets.json`` (the 2 s study's measured value within the
  widths of docs/convergence.md, by ``benchmarks/convergence.py``; a budget holds
  for shorter horizons).  The table is read, never recomputed here;
* order: a sweep of at most 4 steps (the largest steps of the committed
  study's fit window, or of its sweep where the study found the order not
  measurable) gives a fitted order within :data:`ORDER_ATOL` of the nominal
  order; where the committed study says "not measurable", this sweep must say
  so too, for the same documented reason (its code);
* conservation: the engine-native energy and momentum (where the engine has
  them) and the reference-computed ones from the engine's own state give the
  same drifts;
* unsupported: a run the adapter declines has a reason, and only where its
  ``joint_support()`` says a joint of the scenario is unsupported;
* kuka-free: no engine damps (the URDF's damping 0.5 N m s/rad is gone).

All runs of a scenario (its references included) go through one pool of
crash-isolated workers (:func:`redham.harness.convergence.run_studies`), once per
session (a module-scoped cache).
"""
from __future__ import annotations

import functools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from redham.engines.base import ENGINE_MODULES, EngineUnavailable, get_engine
from redham.harness import convergence as cv
from redham.harness.budgets import budget_for, budget_key, load_budgets
from redham.scenarios import get_scenario

pytestmark = pytest.mark.crosscheck

#: Horizon of every crosscheck run (s); the committed budgets were measured at 2 s and hold for shorter runs.
HORIZON = 1.0
#: At most this many steps per convergence sweep in CI.
MAX_SWEEP = 4
#: |fitted - nominal| allowed (issue 5).  The committed 2 s studies fit within 0.03 of nominal (kuka-free's
#: first-order schemes: 0.972, the most distant), so 0.5 fails only a real change of order.
ORDER_ATOL = 0.5
#: Native minus reference-computed energy (relative to S_E) and momentum (to S_P, S_L) at every sample, and
#: the difference of the drifts they give: both evaluate the same engine state in float64, one through the
#: engine's API.  Measured on these runs: <= 1.6e-13 (free-body angular momentum, S_L = 0.05 kg m^2/s);
#: everything else <= 2e-14.  1e-11 leaves 60x.
NATIVE_VS_REFERENCE_ATOL = 1e-11

ENGINES = sorted(ENGINE_MODULES)
SCENARIOS = list(cv.CROSSCHECK_SCENARIOS)
_CACHE: dict[str, dict] = {}


def committed(scenario: str, engine: str, integrator: str) -> dict:
    entry = load_budgets().get("budgets", {}).get(budget_key(scenario, engine, integrator))
    assert entry is not None, (f"no committed budget for {budget_key(scenario, engine, integrator)}: run "
                               f"benchmarks/convergence.py and commit harness/budgets.json")
    return entry


def ci_steps(entry: dict) -> list[float]:
    """At most MAX_SWEEP steps: the largest of the committed fit window (they lie furthest above the
    reference floor, which matters more at 1 s than at 2 s), or of the committed sweep when the order was
    not measurable (so the same limitation shows)."""
    pool = entry["window_dts"] if entry["order_code"] == "measured" else entry["dts"]
    return sorted(float(d) for d in pool)[-MAX_SWEEP:]


def _scenario_runs(name: str) -> dict:
    """References and every engine's default-configuration sweeps and budget runs of one scenario."""
    if name in _CACHE:
        if isinstance(_CACHE[name], Exception):
            raise _CACHE[name]              # a broken scenario costs its runs once, not once per test
        return _CACHE[name]
    try:
        _CACHE[name] = _run_scenario(name)
    except Exception as e:
        _CACHE[name] = e
        raise
    return _CACHE[name]


def _run_scenario(name: str) -> dict:
    sc = get_scenario(name)
    plan, keys = [], []
    for engine in ENGINES:
        try:
            ad = get_engine(engine)
        except EngineUnavailable:
            continue
        unsupported = load_budgets().get("convergence_unsupported", {})
        for integ, dt0 in ad.default_configs():
            key = budget_key(name, engine, integ)
            if key in unsupported:                       # committed as unsupported: one run must say so again
                plan.append((engine, integ, [dt0]))
                keys.append((engine, integ, "unsupported"))
                continue
            steps = ci_steps(committed(name, engine, integ))
            plan.append((engine, integ, steps))
            keys.append((engine, integ, "sweep"))
            if not any(abs(s - dt0) <= 1e-12 * dt0 for s in steps):
                plan.append((engine, integ, [dt0]))
                keys.append((engine, integ, "budget"))
    refs, studies = cv.run_studies(sc, plan, HORIZON, workers=2)
    out = {"refs": refs, "studies": {}, "budget_runs": {}}
    for (engine, integ, kind), study in zip(keys, studies):
        out["studies"].setdefault(engine, {})
        if kind in ("sweep", "unsupported"):
            out["studies"][engine][integ] = study
        for r in study["runs"]:
            dt0 = dict(get_engine(engine).default_configs())[integ]
            if abs(r["dt"] - dt0) <= 1e-12 * dt0:
                out["budget_runs"].setdefault(engine, {})[integ] = r
    return out


@pytest.fixture(scope="module")
def runs():
    return _scenario_runs


def _adapter(engine: str):
    try:
        return get_engine(engine)
    except EngineUnavailable as e:
        pytest.skip(f"{engine}: {e}")


def _supported(name: str, engine: str) -> tuple[bool, list[str]]:
    """Whether the adapter's joint_support() represents every joint of the scenario (and what it lacks)."""
    sup = _adapter(engine).joint_support()
    lacking = sorted({j.type.name for j in get_scenario(name).model.joints
                      if sup.get(j.type.name) is not None and sup[j.type.name].mode == "unsupported"})
    return not lacking, lacking


# --------------------------------------------------------------------------- budgets

@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_default_configurations_within_committed_budget(runs, scenario, engine):
    ad = _adapter(engine)
    res = runs(scenario)
    ok_any = False
    for integ, dt0 in ad.default_configs():
        run = res["budget_runs"].get(engine, {}).get(integ)
        assert run is not None, f"{engine} {integ}: no run at the default step {dt0}"
        if run["status"] == "unsupported":
            assert run["reason"], f"{engine} {integ}: unsupported without a reason"
            continue
        assert run["status"] == "ok", f"{engine} {integ} dt={dt0}: {run['status']}: {run['reason']}"
        budget = budget_for(scenario, engine, integ, dt0, HORIZON)
        assert budget is not None, f"{budget_key(scenario, engine, integ)}: no committed budget for {HORIZON} s"
        assert run["com_error_max_m"] <= budget["com_error_max_m"], (
            f"{engine} {integ} dt={dt0}: COM error {run['com_error_max_m']:.3e} m exceeds the committed budget "
            f"{budget['com_error_max_m']:.3e} m (harness/budgets.json)")
        ok_any = True
    if not ok_any:
        assert not _supported(scenario, engine)[0], f"{engine}: every run unsupported on {scenario}"


# --------------------------------------------------------------------------- convergence order

@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_convergence_order_matches_nominal_or_is_not_measurable_as_committed(runs, scenario, engine):
    ad = _adapter(engine)
    res = runs(scenario)
    failures = []
    for integ, _ in ad.default_configs():
        study = res["studies"][engine][integ]
        if study["order_code"] == "unsupported":
            continue                                   # asserted by the unsupported test below
        entry = committed(scenario, engine, integ)
        nominal = ad.integrators()[integ].order
        assert len(study["dts"]) <= MAX_SWEEP
        if entry["order_code"] == "measured":
            if study["order_code"] != "measured":
                failures.append(f"{integ}: committed order {entry['fitted_order']:.3f}, but now "
                                f"{study['order_note']}")
            elif abs(study["fitted_order"] - nominal) > ORDER_ATOL:
                failures.append(f"{integ}: fitted order {study['fitted_order']:.3f} over dt = {study['dts']} "
                                f"(errors {study['errors']}) is not within {ORDER_ATOL} of nominal {nominal}")
        elif study["order_code"] != entry["order_code"]:
            failures.append(f"{integ}: committed as not measurable ({entry['order_code']}: {entry['order_note']}), "
                            f"now {study['order_code']}: {study['order_note']}")
        else:
            assert study["fitted_order"] is None and study["order_note"].startswith("not measurable")
    assert not failures, f"{scenario}/{engine}: " + "; ".join(failures)


# --------------------------------------------------------------------------- conservation, native vs reference

@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_native_and_reference_conservation_figures_agree(runs, scenario, engine):
    ad = _adapter(engine)
    res = runs(scenario)
    checked = 0
    for integ, _ in ad.default_configs():
        for r in res["studies"][engine][integ]["runs"]:
            if r["status"] != "ok":
                continue
            where = f"{engine} {integ} dt={r['dt']:g}"
            for q in ("energy", "momentum_linear", "momentum_angular"):
                native, ref = r[f"native_{q}_drift_rel"], r[f"{q}_drift_rel"]
                if native is None:
                    continue                        # the engine has no native value (allowed: PyBullet's may be None)
                np.testing.assert_allclose(native, ref, rtol=0, atol=NATIVE_VS_REFERENCE_ATOL,
                                           err_msg=f"{where}: native vs reference {q} drift")
                checked += 1
            for q in ("energy", "momentum_linear", "momentum_angular"):
                d = r.get(f"native_minus_reference_{q}_rel")
                if d is not None:
                    assert d <= NATIVE_VS_REFERENCE_ATOL, f"{where}: native - reference {q} = {d:.3e} (rel)"
    if _supported(scenario, engine)[0]:
        assert checked or engine == "pybullet", f"{engine}: no native conservation figures on {scenario}"


# --------------------------------------------------------------------------- unsupported

@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_unsupported_only_where_joint_support_says_so_and_with_a_reason(runs, scenario, engine):
    ad = _adapter(engine)
    supported, lacking = _supported(scenario, engine)
    res = runs(scenario)
    for integ, _ in ad.default_configs():
        for r in res["studies"][engine][integ]["runs"]:
            if supported:
                assert r["status"] != "unsupported", f"{engine} {integ}: declined {scenario}: {r['reason']}"
            else:
                assert r["status"] == "unsupported", (f"{engine} lacks {lacking} but ran {scenario} "
                                                      f"({r['status']})")
                assert r["reason"] and len(r["reason"]) > 20, f"{engine}: unsupported without a reason"
                assert any(t in r["reason"] for t in lacking), f"{engine}: reason names no lacking joint: " \
                                                               f"{r['reason']}"


# --------------------------------------------------------------------------- kuka-free: no damping anywhere

@functools.lru_cache(maxsize=1)
def _kuka_damping_loss() -> float:
    """Energy (J) the URDF's 0.5 N m s/rad joint damping would dissipate along the reference over HORIZON."""
    from redham.reduction.integrate import simulate_full
    sc = get_scenario("kuka-free")
    tr = simulate_full(sc.model, sc.q0, sc.v0, HORIZON, sc.sample_dt)
    power = 0.5 * np.sum(tr.v[:, 6:] ** 2, axis=1)
    return float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(tr.t)))


@pytest.mark.parametrize("engine", ENGINES)
def test_kuka_free_engines_do_not_damp(runs, engine):
    """The URDF's joint damping (0.5 N m s/rad) would remove ``c sum_j qdot_j^2`` of power: integrated along
    the reference trajectory that is a large fraction of the energy scale.  Every engine's energy drift
    (native and reference-computed) must stay below 1 % of that, so no engine damps."""
    _adapter(engine)
    res = runs("kuka-free")
    dissipated = _kuka_damping_loss() / res["refs"].scales["energy"]
    assert dissipated > 0.1                          # damping would be plain to see
    for integ, _ in get_engine(engine).default_configs():
        for r in res["studies"][engine][integ]["runs"]:
            assert r["status"] == "ok", f"{engine} {integ}: {r['reason']}"
            for d in (r["energy_drift_rel"], r["native_energy_drift_rel"]):
                if d is not None:
                    assert d < 0.01 * dissipated, (f"{engine} {integ} dt={r['dt']:g}: energy drift {d:.3e} is "
                                                   f"not << the {dissipated:.3f} URDF damping would cause")


# --------------------------------------------------------------------------- result folders

def test_redham_run_convergence_writes_the_sections(tmp_path):
    """`redham run --convergence`: summary.json gains convergence and speed_accuracy, the report plots them."""
    out = tmp_path / "res"
    cmd = [sys.executable, "-m", "redham.harness.cli", "run", "free-body-axisymmetric", "--engines", "mujoco",
           "--integrator", "euler", "--duration", "0.2", "--convergence", "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=Path(__file__).parent.parent)
    assert proc.returncode in (0, 1), proc.stderr[-2000:]
    s = json.loads((out / "summary.json").read_text())
    (conv,) = s["convergence"]
    assert conv["engine"] == "mujoco" and conv["integrator"] == "euler" and conv["nominal_order"] == 1
    assert len(conv["dts"]) == len(conv["errors"]) >= 3
    assert conv["order_code"] == "measured" and abs(conv["fitted_order"] - 1.0) <= ORDER_ATOL
    assert {r["dt"] for r in s["speed_accuracy"]} == set(conv["dts"])
    assert all(r["wall_time_per_sim_s"] > 0 and r["com_error_max_m"] > 0 for r in s["speed_accuracy"])
    html = (out / "report.html").read_text()
    assert 'id="fig-convergence"' in html and 'id="fig-speed-accuracy"' in html
