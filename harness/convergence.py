"""Convergence studies (docs/design.md): COM error against the reference over a step sweep, fitted order, speed vs accuracy.

A study of one (scenario, engine, integrator) runs the engine from the
scenario's initial state at a log-spaced set of steps that divide the
scenario's sample interval (:func:`sweep_steps`), measures the maximum COM
error against the truth (``reference-reduced`` where the reduction applies,
else ``reference-full``) and fits the order p of ``e = C dt^p``
(:func:`fit_order`) over a window of at least :data:`MIN_STEPS` consecutive
steps whose errors are

* at least :data:`FLOOR_FACTOR` times the reference's own error, measured as
  the COM disagreement of ``reference-full`` with ``reference-reduced`` over
  the same horizon (:func:`reference_floor`), so the reference contributes at
  most 1 % of every error fitted; and
* below the onset of instability: the smallest step at which the error exceeds
  :data:`SIZE_FRACTION` of the system's size, a run blows up (a non-finite
  state), or the error grows between two consecutive steps faster than the
  nominal order allows (local slope above ``nominal + GROWTH_MARGIN``);
* for an error-controlled integrator (``dt`` is only its largest step), below
  the step from which the error stops following dt (local slope under
  ``nominal - GROWTH_MARGIN`` between errors >= :data:`PLATEAU_FLOOR_FACTOR` x
  the floor): there the accuracy target, not dt, sets it.  Such a plateau
  is the reason given even where the floor alone would also prevent a fit.

The reference's own error is estimated as the larger COM distance of the
truth from ``reference-full`` at the reference tolerance (rtol = atol =
1e-12) and at a tolerance 10x tighter.  The first alone (the reduced-vs-full
disagreement) understates it: on spacecraft6dof the two 1e-12 references
agree to 6.9e-13 m but both lie 2.3e-12 m from the 1e-13 run (which agrees
with a 1e-14 run to 3e-13 m), and converged engine runs (MuJoCo RK4, Drake
RK5) sit at that 2.3e-12 m from the reduced reference too: the two 1e-12
references share most of their error.

Otherwise the order is *not measurable* and the study says why, with one of
the codes of :data:`CODES`.  The same runs give the speed–accuracy table
(wall time per simulated second, stepping only, against the COM error).

Everything runs through :func:`redham.harness.parallel.run_tasks` (crash-isolated
worker processes, a progress bar on a terminal), so a calling script needs an
``if __name__ == "__main__":`` guard.  ``python -m redham.harness.convergence`` is
the budget study of ``benchmarks/convergence.py`` (see :func:`main`).
"""
from __future__ import annotations

import argparse
import datetime
import json
import math
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from redham.engines.base import ENGINE_MODULES, EngineUnavailable, get_engine
from redham.reduction.integrate import ATOL, RTOL, simulate_full
from redham.scenarios import Scenario, get_scenario

from . import metrics, results
from .budgets import BUDGET_FILE, budget_key, load_budgets
from .parallel import TaskFailure, run_tasks
from .runner import (RunOutput, engine_run, machine, redham_version, run_id, run_metrics, run_reference_full,
                     run_reference_reduced, scenario_scales, versions)

#: Errors fitted lie at least this factor above the reference's own error (it then biases them by <= 1 %).
FLOOR_FACTOR = 100.0
#: An error above this fraction of the system's size is not "converging", whatever its slope.
SIZE_FRACTION = 0.1
#: Between two consecutive steps, a local slope above nominal + this margin is growth faster than the
#: nominal order predicts: the start of instability.  One order of margin leaves room for the
#: pre-asymptotic wobble of a convergent method (measured local slopes stay within ~0.3 of the fit).
GROWTH_MARGIN = 1.0
#: The plateau of an error-controlled integrator is judged on errors at least this factor above the floor:
#: a floor contamination of <= 10 % moves a local slope by < 0.15, far less than the drop of one order
#: that marks the plateau, so it shows even where fewer than 3 steps reach FLOOR_FACTOR x the floor.
PLATEAU_FLOOR_FACTOR = 10.0
#: The fewest consecutive usable steps a fitted order rests on (docs/design.md).
MIN_STEPS = 3

#: Outcome of a fit: ``measured`` or why the order is not measurable.
CODES = {
    "measured": "the order was fitted",
    "reference-floor": f"fewer than {MIN_STEPS} steps have errors >= {FLOOR_FACTOR:g} x the reference's own error",
    "unstable": f"instability leaves fewer than {MIN_STEPS} usable steps above the reference floor",
    "error-controlled": (f"the error stops following the (maximum) step before {MIN_STEPS} usable steps: the "
                         "controller's accuracy target sets it"),
    "failed": f"fewer than {MIN_STEPS} runs finished",
    "unsupported": "the engine cannot represent the scenario",
}


# --------------------------------------------------------------------------- steps and fits

def sweep_steps(sample_dt: float, dt_max: float, dt_min: float, count: int) -> list[float]:
    """About ``count`` log-spaced steps in [dt_min, dt_max], each ``sample_dt / n`` for an integer n (ascending).

    Steps must divide the sample interval (the harness samples every run on
    the same grid), so n is rounded; duplicates after rounding are dropped.
    """
    n_lo = max(1, math.ceil(sample_dt / dt_max - 1e-9))
    n_hi = max(n_lo, math.floor(sample_dt / dt_min + 1e-9))
    ns = sorted({int(round(n)) for n in np.geomspace(n_lo, n_hi, count)}, reverse=True)
    return [sample_dt / n for n in ns]


#: Divisors n of the sample interval (dt = sample_dt / n) of a full study.  First- and second-order and
#: error-controlled schemes: the 1-2-5 series to sample_dt / 50 (their errors stay far above the floor).
#: Higher orders: every n to 10 (dt >= 1e-3 at sample_dt = 0.01), because their errors reach the
#: reference floor (~1e-12 m) near dt = 1e-3 and the fit needs several steps above 100x it.
LOW_ORDER_DIVISORS = (1, 2, 5, 10, 20, 50)
HIGH_ORDER_DIVISORS = (1, 2, 3, 4, 5, 6, 8, 10)


def default_sweep(sample_dt: float, nominal_order: int, fixed_step: bool = True) -> list[float]:
    """The steps of a full study of an integrator (ascending); see the divisor tables above."""
    ns = HIGH_ORDER_DIVISORS if (fixed_step and nominal_order >= 3) else LOW_ORDER_DIVISORS
    return [sample_dt / n for n in sorted(ns, reverse=True)]


@dataclass
class OrderFit:
    """The fitted order (None if not measurable), its constant, the window used, a code and a sentence."""

    order: float | None
    C: float | None
    window_dts: list[float]
    code: str
    note: str
    onset_dt: float | None = None
    onset_kind: str | None = None        # "unstable" or "accuracy-limited" (an error-controlled plateau)


def fit_order(dts, errors, nominal_order: float, floor: float, size: float, ok=None,
              blown_up=None, error_controlled: bool = False) -> OrderFit:
    """Fit log(error) = log(C) + p log(dt) over the usable window (module docstring).

    ``ok[k]`` says run k finished (its error is meaningful); ``blown_up[k]``
    that it failed with a non-finite state (an instability);
    ``error_controlled`` that dt is the largest step of an error-controlled
    integrator.  Steps need not be sorted.
    """
    dts = np.asarray(dts, float)
    errors = np.asarray(errors, float)
    n = len(dts)
    ok = np.ones(n, bool) if ok is None else np.asarray(ok, bool) & np.isfinite(errors)
    blown_up = np.zeros(n, bool) if blown_up is None else np.asarray(blown_up, bool)
    order = np.argsort(dts)
    thr = FLOOR_FACTOR * floor
    onset, onset_why, prev, limited = None, "", None, False
    for k in order:
        if blown_up[k]:
            onset, onset_why = dts[k], f"the run at dt = {dts[k]:.3g} s blew up"
            break
        if not ok[k]:
            continue
        if errors[k] > SIZE_FRACTION * size:
            onset, onset_why = dts[k], (f"the error at dt = {dts[k]:.3g} s, {errors[k]:.3g} m, exceeds "
                                        f"{SIZE_FRACTION:g} of the system size ({size:.3g} m)")
            break
        s = (math.log(errors[k] / errors[prev]) / math.log(dts[k] / dts[prev])
             if prev is not None and errors[prev] > 0 and errors[k] > 0 else None)
        if s is not None and errors[prev] >= thr and errors[k] >= thr and s > nominal_order + GROWTH_MARGIN:
            onset, onset_why = dts[k], (f"the error grows with slope {s:.2f} from dt = {dts[prev]:.3g} to "
                                        f"{dts[k]:.3g} s, faster than order {nominal_order} + {GROWTH_MARGIN:g}")
            break
        if s is not None and error_controlled and min(errors[prev], errors[k]) >= PLATEAU_FLOOR_FACTOR * floor:
            if s < nominal_order - GROWTH_MARGIN:
                onset, onset_why = dts[k], (f"error-controlled: the error grows with slope {s:.2f} only from "
                                            f"dt = {dts[prev]:.3g} to {dts[k]:.3g} s; the accuracy target, not "
                                            f"dt, sets it")
                limited = True
                break
        prev = k
    above = ok & (errors >= thr)
    usable = above & (dts < onset if onset is not None else True)
    # the longest run of consecutive usable steps (in ascending dt)
    best: list[int] = []
    cur: list[int] = []
    for k in order:
        if usable[k]:
            cur.append(int(k))
            if len(cur) > len(best):
                best = list(cur)
        else:
            cur = []
    kind = None if onset is None else ("accuracy-limited" if limited else "unstable")
    onset_note = "" if onset is None else (f"; {onset_why}" if limited else
                                           f"; unstable from dt = {onset:.3g} s ({onset_why})")
    if len(best) >= MIN_STEPS:
        x, y = np.log(dts[best]), np.log(errors[best])
        p, logc = np.polyfit(x, y, 1)
        w = sorted(float(d) for d in dts[best])
        return OrderFit(float(p), float(math.exp(logc)), w, "measured",
                        f"fitted over dt = {w[0]:.3g} .. {w[-1]:.3g} s ({len(best)} steps, errors >= "
                        f"{FLOOR_FACTOR:g} x the reference's {floor:.2g} m)" + onset_note, onset, kind)
    n_ok = int(ok.sum())
    if n_ok < MIN_STEPS:
        return OrderFit(None, None, [], "failed", f"not measurable: only {n_ok} of {n} runs finished" + onset_note,
                        onset, kind)
    if limited:
        return OrderFit(None, None, [], "error-controlled",
                        f"not measurable: {len(best)} consecutive usable steps before the error stops following dt"
                        + onset_note, onset, kind)
    if int(above.sum()) < MIN_STEPS:
        return OrderFit(None, None, [], "reference-floor",
                        f"not measurable: only {int(above.sum())} of {n} steps have COM errors >= {FLOOR_FACTOR:g} x "
                        f"the reference's own error ({floor:.2g} m); the engine is as accurate as the reference "
                        f"there" + onset_note, onset, kind)
    return OrderFit(None, None, [], "unstable",
                    f"not measurable: {len(best)} consecutive usable steps below the onset of instability"
                    + onset_note, onset, kind)


# --------------------------------------------------------------------------- references

def system_size(sc: Scenario, tr, scales: dict | None = None) -> float:
    """The system's size (m): the larger of its radius of gyration about the COM (rho of docs/design.md's S_L)
    and the largest distance of a body COM from the system COM, at t = 0."""
    s = scenario_scales(sc, tr) if scales is None else scales
    rho = s["angular_momentum"] / s["linear_momentum"] if s["linear_momentum"] > 0 else 0.0
    c = tr.com[0]
    m = sc.model.masses
    cm = m @ c / m.sum()
    return float(max(rho, np.linalg.norm(c - cm, axis=1).max()))


@dataclass
class References:
    """The truth of a scenario over a horizon, the reference's own error and the scales."""

    scenario: str
    duration: float
    truth: RunOutput
    full: RunOutput
    floor: float
    floor_how: str
    size: float
    scales: dict = field(default_factory=dict)


def _reference_task(sc: Scenario, duration: float, which: str):
    if which == "full":
        out, tr = run_reference_full(sc, duration)
        scales = scenario_scales(sc, tr)
        return out, {"size": system_size(sc, tr, scales), "scales": scales}
    if which == "full-tight":
        tr = simulate_full(sc.model, sc.q0, sc.v0, duration, sc.sample_dt, rtol=RTOL / 10, atol=ATOL / 10)
        return RunOutput("reference-full-tight", "reference-full", "", "dop853", None, t=tr.t, com=tr.com,
                         quat=tr.quat, energy=tr.energy, momentum=tr.momentum), None
    out, _, _ = run_reference_reduced(sc, duration)
    return out, None


def reference_floor(truth: RunOutput, other: RunOutput) -> float:
    """Max COM disagreement of two reference runs (the estimate of the reference's own error)."""
    ce, _ = metrics.trajectory_errors(other.com, other.quat, truth.com, truth.quat)
    return float(ce.max())


REFERENCE_KINDS = ("reduced", "full", "full-tight")


def reference_tasks(sc: Scenario, duration: float) -> tuple[list, list[str]]:
    """The worker tasks of :func:`compute_references` (to share a pool with engine runs)."""
    return ([(_reference_task, (sc, duration, k)) for k in REFERENCE_KINDS],
            [f"{sc.name} reference-{k}" for k in REFERENCE_KINDS])


def assemble_references(sc: Scenario, duration: float, results: list) -> References:
    """References from the results of :func:`reference_tasks`: the truth and the reference floor, the
    larger COM distance of the truth from reference-full and from the 10x tighter run (module docstring)."""
    for k, r in zip(REFERENCE_KINDS, results):
        if isinstance(r, TaskFailure):
            raise RuntimeError(f"{sc.name}: reference ({k}) failed: {r.reason}")
    (reduced, _), (full, extra), (tight, _) = results
    if reduced.status == "ok":
        truth = reduced
        floor = max(reference_floor(reduced, full), reference_floor(reduced, tight))
        how = ("max over samples and bodies of the COM distance of reference-reduced from reference-full at "
               "rtol = atol = 1e-12 and at 1e-13, the larger")
    else:
        truth, floor = full, reference_floor(full, tight)
        how = (f"reference-reduced {reduced.status} ({reduced.reason}); COM distance of reference-full at "
               "rtol = atol = 1e-12 from 1e-13")
    return References(sc.name, duration, truth, full, floor, how, extra["size"], extra["scales"])


def compute_references(sc: Scenario, duration: float, workers: int = 2, progress: bool = True) -> References:
    """Both references and a 10x tighter full-order run, in parallel workers, and the reference floor."""
    tasks, labels = reference_tasks(sc, duration)
    return assemble_references(sc, duration, run_tasks(tasks, workers=workers, labels=labels, progress=progress))


# --------------------------------------------------------------------------- studies

def _native_drifts(run: RunOutput, scales: dict) -> dict:
    """Drifts of the engine-native energy and momentum, on the same definitions (and conserved
    components) as the reference-computed ones of :func:`redham.harness.runner.run_metrics`."""
    out = {"native_energy_drift_rel": None, "native_momentum_linear_drift_rel": None,
           "native_momentum_angular_drift_rel": None}
    if run.native_energy is not None:
        e = run.native_energy
        out["native_energy_drift_rel"] = float(np.nanmax(np.abs(e - e[0])) / scales["energy"])
    if run.native_momentum is not None:
        d = metrics.drift_series(np.zeros(len(run.native_momentum)), run.native_momentum, scales)
        for k, name in (("momentum_linear_error_rel", "native_momentum_linear_drift_rel"),
                        ("momentum_angular_error_rel", "native_momentum_angular_drift_rel")):
            if k in d:
                out[name] = float(np.nanmax(d[k]))
    return out


def run_record(run: RunOutput, refs: References) -> dict:
    """What a study keeps of one run: status, metrics against the truth, native and reference drifts."""
    rec = {"id": run.id, "engine": run.engine, "engine_version": run.engine_version, "integrator": run.integrator,
           "dt": run.dt, "status": run.status, "reason": run.reason}
    if run.status == "ok":
        m = run_metrics(run, refs.truth, refs.scales)
        rec.update({k: m.get(k) for k in ("com_error_max_m", "orientation_error_max_rad", "energy_drift_rel",
                                          "momentum_linear_drift_rel", "momentum_angular_drift_rel", "wall_time_s")})
        rec.update(_native_drifts(run, refs.scales))
        if run.native_energy is not None:
            rec["native_minus_reference_energy_rel"] = float(
                np.nanmax(np.abs(run.native_energy - run.energy)) / refs.scales["energy"])
        if run.native_momentum is not None:
            d = run.native_momentum - run.momentum
            rec["native_minus_reference_momentum_linear_rel"] = float(
                np.nanmax(np.linalg.norm(d[:, :3], axis=1)) / refs.scales["linear_momentum"])
            rec["native_minus_reference_momentum_angular_rel"] = float(
                np.nanmax(np.linalg.norm(d[:, 3:], axis=1)) / refs.scales["angular_momentum"])
    return rec


def study_from_records(engine: str, integrator: str, nominal_order: int, fixed_step: bool, records: list[dict],
                       refs: References) -> dict:
    """The convergence entry (the summary.json ``convergence`` shape, plus the fit's details)."""
    records = sorted(records, key=lambda r: r["dt"])
    dts = [r["dt"] for r in records]
    errs = [r.get("com_error_max_m") if r["status"] == "ok" else None for r in records]
    ok = [r["status"] == "ok" for r in records]
    blown = [r["status"] == "failed" and "non-finite" in (r["reason"] or "") for r in records]
    if records and all(r["status"] == "unsupported" for r in records):
        fit = OrderFit(None, None, [], "unsupported", "not measurable: " + (records[0]["reason"] or "unsupported"))
    else:
        fit = fit_order(dts, [np.nan if e is None else e for e in errs], nominal_order, refs.floor, refs.size, ok,
                        blown, error_controlled=fixed_step is False)
    return {"engine": engine, "integrator": integrator, "metric": "com_error_max_m", "dts": dts, "errors": errs,
            "orientation_errors": [r.get("orientation_error_max_rad") for r in records],
            "statuses": [r["status"] for r in records], "reasons": [r["reason"] for r in records],
            "wall_time_s": [r.get("wall_time_s") for r in records],
            "fitted_order": fit.order, "C": fit.C, "window_dts": fit.window_dts, "order_code": fit.code,
            "order_note": fit.note, "onset_dt": fit.onset_dt, "onset_kind": fit.onset_kind,
            "nominal_order": nominal_order,
            "fixed_step": fixed_step, "duration": refs.duration, "reference_floor_m": refs.floor,
            "reference_floor_how": refs.floor_how, "system_size_m": refs.size,
            "engine_version": next((r["engine_version"] for r in records if r["status"] == "ok"), None),
            "runs": records}


def refit(study: dict) -> dict:
    """A study re-fitted from its stored runs (e.g. after a change of the fitting rules), no engine run."""
    refs = References(study.get("scenario", ""), study["duration"], None, None, study["reference_floor_m"],
                      study["reference_floor_how"], study["system_size_m"])
    out = study_from_records(study["engine"], study["integrator"], study["nominal_order"], study["fixed_step"],
                             study["runs"], refs)
    return {**study, **out}


def speed_accuracy(study: dict) -> list[dict]:
    """Speed–accuracy rows of a study: wall time per simulated second (stepping only) against COM error."""
    rows = []
    for r in study["runs"]:
        if r["status"] == "ok" and r.get("wall_time_s") is not None:
            rows.append({"engine": study["engine"], "integrator": study["integrator"], "dt": r["dt"],
                         "wall_time_per_sim_s": r["wall_time_s"] / study["duration"],
                         "com_error_max_m": r["com_error_max_m"]})
    return rows


def run_studies(sc: Scenario, configs: list[tuple[str, str, list[float]]], duration: float,
                refs: References | None = None, workers: int = 2, progress: bool = True,
                timeout: float = 600.0) -> tuple[References, list[dict]]:
    """Studies of ``configs`` = [(engine, integrator, steps), ...] on one scenario, all runs in one pool
    (with the references' runs unless ``refs`` is given).

    Returns the references and one study dict per config (see :func:`study_from_records`).
    """
    tasks, labels = reference_tasks(sc, duration) if refs is None else ([], [])
    n_ref = len(tasks)
    where = []
    for c, (engine, integ, dts) in enumerate(configs):
        for dt in dts:
            tasks.append((engine_run, (sc, engine, integ, float(dt), duration)))
            labels.append(f"{sc.name} {run_id(engine, integ, dt)}")
            where.append(c)
    records: list[list[dict]] = [[] for _ in configs]
    results = run_tasks(tasks, workers=workers, labels=labels, progress=progress, timeout=timeout)
    if refs is None:
        refs = assemble_references(sc, duration, results[:n_ref])
    for (fn, args), c, res in zip(tasks[n_ref:], where, results[n_ref:]):
        if isinstance(res, TaskFailure):
            _, engine, integ, dt, _ = args
            res = RunOutput(run_id(engine, integ, dt), engine, "unknown", integ, dt, status="failed",
                            reason=res.reason)
        records[c].append(run_record(res, refs))
    studies = []
    for (engine, integ, _), recs in zip(configs, records):
        try:
            info = get_engine(engine).integrators()[integ]
            nominal, fixed = info.order, info.fixed_step
        except (EngineUnavailable, KeyError):
            nominal, fixed = None, None
        studies.append(study_from_records(engine, integ, nominal, fixed, recs, refs))
    return refs, studies


# --------------------------------------------------------------------------- result folders (redham run --convergence)

def study_steps(scenario: str, engine: str, integrator: str, sample_dt: float, nominal: int,
                fixed_step: bool) -> list[float]:
    """The committed study's steps for this configuration (harness/budgets.json), else :func:`default_sweep`."""
    entry = load_budgets().get("budgets", {}).get(budget_key(scenario, engine, integrator))
    if entry and entry.get("dts"):
        return sorted(float(d) for d in entry["dts"])
    return default_sweep(sample_dt, nominal, fixed_step)


def result_sections(sc: Scenario, configs: list[tuple[str, str]], duration: float, truth: RunOutput,
                    full: RunOutput, scales: dict, size: float, workers: int = 2) -> dict:
    """The ``convergence`` and ``speed_accuracy`` sections of summary.json for the planned configurations.

    ``truth``/``full`` are the references :func:`redham.harness.execute.execute` already ran; the floor adds the
    10x tighter full-order run (:func:`compute_references`).
    """
    (tight, _), = run_tasks([(_reference_task, (sc, duration, "full-tight"))], workers=1,
                            labels=[f"{sc.name} reference-full-tight"])
    floor = max(reference_floor(truth, full) if truth is not full else 0.0, reference_floor(truth, tight))
    refs = References(sc.name, duration, truth, full, floor,
                      f"max COM distance of {truth.engine} from reference-full at rtol = atol = 1e-12 and 1e-13",
                      size, scales)
    plan = []
    for engine, integ in configs:
        try:
            info = get_engine(engine).integrators()[integ]
            steps = study_steps(sc.name, engine, integ, sc.sample_dt, info.order, info.fixed_step)
        except (EngineUnavailable, KeyError):
            steps = default_sweep(sc.sample_dt, 1)
        plan.append((engine, integ, steps))
    _, studies = run_studies(sc, plan, duration, refs=refs, workers=workers)
    conv = [{k: v for k, v in s.items() if k != "runs"} for s in studies]
    return {"convergence": conv, "speed_accuracy": [row for s in studies for row in speed_accuracy(s)],
            "convergence_reference": {"floor_m": floor, "how": refs.floor_how, "system_size_m": size,
                                      "floor_factor": FLOOR_FACTOR, "size_fraction": SIZE_FRACTION,
                                      "growth_margin": GROWTH_MARGIN}}


# --------------------------------------------------------------------------- budgets (benchmarks/convergence.py)

#: Safety factor of every committed budget.  Each budget is an envelope of errors measured on this machine
#: with pinned engine versions, so the factor is not for noise in those numbers (fixed-step runs repeat
#: bit for bit); it absorbs what the study did not sample: steps between and around the studied ones,
#: other horizons up to the studied one, and platform-level floating-point differences (other BLAS, CPU).
#: 10 is one order of magnitude: a change that loses one order of accuracy at a given step fails the
#: budget; a change of order (e.g. a first-order path in a second-order scheme) is caught sooner by the
#: crosscheck's convergence-order test.
SAFETY = 10.0

#: The crosscheck scenarios (at least these four, the brief of issue 5).
CROSSCHECK_SCENARIOS = ("spacecraft6dof", "joint-zoo", "free-body", "kuka-free")


def envelope(dts, errors, p_fixed: float | None, p_max: float, dt_ref: float) -> tuple[float, float]:
    """``(C, p)`` with ``C dt_k^p >= e_k`` at every given step.

    With ``p_fixed`` the slope is given (the fitted order) and C is the smallest constant that covers
    every step; otherwise p in [0, p_max] (steps of 0.01) is the one whose covering C gives the smallest
    bound at ``dt_ref`` (the integrator's default step).
    """
    d, e = np.asarray(dts, float), np.asarray(errors, float)
    if p_fixed is not None:
        return float(np.max(e / d ** p_fixed)), float(p_fixed)
    best = None
    for p in np.round(np.arange(0.0, p_max + 1e-9, 0.01), 2):
        C = float(np.max(e / d ** p))
        bound = C * dt_ref ** p
        if best is None or bound < best[0] * (1 - 1e-12):
            best = (bound, C, float(p))
    return best[1], best[2]


def budget_entry(study: dict, default_dt: float, date: str, redham_version: str) -> dict | None:
    """The budgets.json entry of a study, or None when no run finished (unsupported or failed)."""
    unstable_from = study["onset_dt"] if study.get("onset_kind", "unstable") == "unstable" else None
    pts = [(r["dt"], r["com_error_max_m"]) for r in study["runs"] if r["status"] == "ok"
           and r.get("com_error_max_m") is not None and (unstable_from is None or r["dt"] < unstable_from)]
    if not pts:
        return None
    dts, errs = map(list, zip(*sorted(pts)))
    rng = f"dt = {dts[0]:.3g} .. {dts[-1]:.3g} s"
    if study["order_code"] == "measured":
        C, p = envelope(dts, errs, study["fitted_order"], 0, default_dt)
        source = (f"convergence study {date}, {study['duration']:g} s: order {p:.3f} fitted "
                  f"({study['order_note']}); C fitted {study['C']:.4g}, raised to {C:.4g} so that C dt^p covers "
                  f"the measured COM error at every studied step ({rng}, floor-dominated steps included); "
                  f"safety {SAFETY:g}")
    else:
        C, p = envelope(dts, errs, None, float(study["nominal_order"] or 0), default_dt)
        source = (f"convergence study {date}, {study['duration']:g} s: order not measurable "
                  f"({study['order_code']}: {study['order_note']}); budget = the measured COM errors at the "
                  f"studied steps ({rng}): C dt^p, p in [0, nominal] chosen as the smallest power-law envelope "
                  f"of them at dt = {default_dt:g} s; safety {SAFETY:g}")
    return {"C": C, "p": p, "safety": SAFETY, "duration": study["duration"], "dts": study["dts"],
            "errors": study["errors"], "dt_range": [dts[0], dts[-1]],
            "fitted_order": study["fitted_order"], "C_fit": study["C"], "order_code": study["order_code"],
            "order_note": study["order_note"], "window_dts": study["window_dts"],
            "nominal_order": study["nominal_order"], "fixed_step": study["fixed_step"],
            "reference_floor_m": study["reference_floor_m"], "system_size_m": study["system_size_m"],
            "orientation_errors": study["orientation_errors"], "wall_time_s": study["wall_time_s"],
            "date": date, "engine_version": study["engine_version"], "redham_version": redham_version,
            "source": source}


def _store(budgets: dict, unsupported: dict, key: str, entry: dict | None, s: dict, date: str) -> None:
    """File a study's budget entry, or (no run finished) its reason under ``unsupported``; print a line."""
    if entry is None:
        budgets.pop(key, None)
        if s["order_code"] == "unsupported":
            unsupported[key] = {"reason": next((r for r in s["reasons"] if r), None), "date": date}
        else:
            unsupported.pop(key, None)
            print(f"{key}: no budget, every run {s['order_code']}: {next((r for r in s['reasons'] if r), '')}")
    else:
        budgets[key] = entry
        unsupported.pop(key, None)
    p = s["fitted_order"]
    print(f"{key:<45} nominal {s['nominal_order']}  fitted {'-' if p is None else f'{p:.3f}':>6}  "
          f"{s['order_code']:<16} " + ("" if entry is None else f"C {entry['C']:.3g} p {entry['p']:.2f}"))


def _git(*args: str) -> str | None:
    try:
        return subprocess.run(["git", *args], cwd=Path(__file__).resolve().parent.parent, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
    except Exception:
        return None


def main(argv=None) -> int:
    """Run the budget studies and write harness/budgets.json (merged into an existing file)."""



    ap = argparse.ArgumentParser(prog="python -m redham.harness.convergence", description=main.__doc__)
    ap.add_argument("--scenarios", default=",".join(CROSSCHECK_SCENARIOS))
    ap.add_argument("--engines", default=",".join(sorted(ENGINE_MODULES)))
    ap.add_argument("--integrators", choices=["all", "default"], default="all",
                    help="every integrator of each engine (default) or its default configurations only")
    ap.add_argument("--duration", type=float, default=2.0, help="horizon of the studies (s), default 2")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(BUDGET_FILE), help="budget file to write (default harness/budgets.json)")
    ap.add_argument("--raw", help="also write every study with its runs to this JSON file")
    ap.add_argument("--refit", metavar="RAW.json",
                    help="no engine runs: re-fit the studies stored by an earlier --raw and rewrite the budgets")
    args = ap.parse_args(argv)

    date = datetime.date.today().isoformat()
    command = "python " + " ".join(shlex.quote(a) for a in sys.argv)
    rv = redham_version()
    out = Path(args.out)
    doc = json.loads(out.read_text()) if out.exists() else {}
    budgets = doc.get("budgets", {})
    unsupported = doc.get("convergence_unsupported", {})
    studies_meta = doc.get("convergence_studies", {})
    raw = []
    t_start = time.time()
    stored = json.loads(Path(args.refit).read_text()) if args.refit else None
    for name in [s.strip() for s in args.scenarios.split(",") if s.strip()]:
        if stored is not None:
            kept = [refit(s) for s in stored if s["scenario"] == name]
            if not kept:
                continue
            for s in kept:
                key = f"{name}/{s['engine']}/{s['integrator']}"
                entry = budget_entry(s, get_engine(s["engine"]).integrators()[s["integrator"]].default_dt,
                                     s.get("date") or budgets.get(key, {}).get("date") or date, rv)
                _store(budgets, unsupported, key, entry, s, date)
                raw.append(s)
            continue
        sc = get_scenario(name)
        plan = []
        for engine in [e.strip() for e in args.engines.split(",") if e.strip()]:
            try:
                ad = get_engine(engine)
            except EngineUnavailable as e:
                print(f"{name}: {engine} unavailable: {e}", file=sys.stderr)
                continue
            integs = ad.integrators()
            names = list(integs) if args.integrators == "all" else [i for i, _ in ad.default_configs()]
            for i in names:
                plan.append((engine, i, default_sweep(sc.sample_dt, integs[i].order, integs[i].fixed_step)))
        t0 = time.time()
        refs, studies = run_studies(sc, plan, args.duration, workers=args.workers)
        changes = _git("status", "--porcelain", "--", "reduction", "engines", "scenarios", "harness")
        studies_meta[name] = {"date": date, "command": command, "duration": args.duration,
                              "reference_floor_m": refs.floor, "reference_floor_how": refs.floor_how,
                              "system_size_m": refs.size, "wall_time_s": round(time.time() - t0, 1),
                              "redham_version": rv, "git_commit": _git("rev-parse", "HEAD"),
                              "uncommitted_source_changes": changes.splitlines() if changes else [],
                              "versions": versions(), "machine": machine()}
        for s, (engine, integ, _) in zip(studies, plan):
            key = f"{name}/{engine}/{integ}"
            default_dt = get_engine(engine).integrators()[integ].default_dt
            s = {"scenario": name, "date": date, **s}
            _store(budgets, unsupported, key, budget_entry(s, default_dt, date, rv), s, date)
            raw.append(s)
    mine = {
        "convergence_about": ("Tolerance budgets of com_error_max_m = safety * C * dt^p per scenario/engine/integrator, from "
                  "convergence studies (harness/convergence.py; benchmarks/convergence.py writes this file). "
                  "Tests and reports read it; they never recompute it."),
        "convergence_measured": {"last_written": date, "last_command": command,
                     "method": ("each engine from the scenario's initial state at every step of the sweep "
                                "(steps divide the 0.01 s sample interval), COM error max over bodies and "
                                "samples against the reduced reference; order fitted over >= 3 consecutive "
                                f"steps with errors >= {FLOOR_FACTOR:g} x the reference floor and below "
                                "instability (harness/convergence.py); runs in 2 parallel worker processes on "
                                "a shared 2-core machine (wall times are indicative); per scenario under "
                                "'convergence_studies': when, by which command, on which commit, engine versions"),
                     "wall_time_s": round(time.time() - t_start, 1)},
        "convergence_safety": SAFETY,
        "convergence_safety_reason": ("one order of magnitude over an envelope of measured errors: covers steps between and "
                          "around the studied ones, shorter horizons and platform-level floating-point "
                          "differences; a change losing an order of accuracy fails it (see SAFETY in "
                          "harness/convergence.py)"),
        "convergence_studies": studies_meta,
        "budgets": dict(sorted(budgets.items())),
        "convergence_unsupported": dict(sorted(unsupported.items())),
    }
    doc.update(mine)              # other keys and other writers' entries (e.g. the rover's contact budgets) stay
    doc.setdefault("about", mine["convergence_about"])
    results.write_json(out, doc)
    if args.raw:
        results.write_json(Path(args.raw), raw)
    print(f"wrote {out} ({len(budgets)} budgets, {len(unsupported)} unsupported) in {time.time() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
