"""Convergence studies (docs/convergence.md): COM error against the reference over a step sweep, fitted
order, speed vs accuracy, and the ``python -m redham.harness.convergence`` budget study.

A study of one (scenario, engine, integrator) runs the engine from the
scenario's initial state at a set of steps that divide the scenario's sample
interval (:func:`redham.harness.order_fit.default_sweep`), measures the maximum
COM error against the truth (``reference-reduced`` where the reduction
applies, else ``reference-full``) and fits the order p of ``e = C dt^p`` over
the steps whose errors are well above the reference's own error and below the
onset of instability (:func:`redham.harness.order_fit.fit_order`, whose module
states the rules).

The reference's own error, the floor, is estimated as the larger COM distance
of the truth from ``reference-full`` at the reference tolerance (rtol = atol =
1e-12) and at a tolerance 10x tighter.  The first alone (the reduced-vs-full
disagreement) understates it: on spacecraft6dof the two 1e-12 references
agree to 6.9e-13 m but both lie 2.3e-12 m from the 1e-13 run (which agrees
with a 1e-14 run to 3e-13 m), and converged engine runs (MuJoCo RK4, Drake
RK5) sit at that 2.3e-12 m from the reduced reference too: the two 1e-12
references share most of their error.

The same runs give the speed–accuracy table (wall time per simulated second,
stepping only, against the COM error).

Everything runs through :func:`redham.harness.parallel.run_tasks` (crash-isolated
worker processes, a progress bar on a terminal), so a calling script needs an
``if __name__ == "__main__":`` guard.  ``python -m redham.harness.convergence`` is
the budget study of ``benchmarks/convergence.py`` (see :func:`main`); the budget
file it writes is :mod:`redham.harness.budget_writer`.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from redham.engines.base import ENGINE_MODULES, EngineUnavailable, get_engine
from redham.reduction.integrate import ATOL, RTOL, simulate_full
from redham.scenarios import Scenario, get_scenario

from . import metrics
from .budget_writer import CROSSCHECK_SCENARIOS, BudgetFile
from .budget_writer import SAFETY  # noqa: F401  (docs and benchmarks name it here)
from .budgets import BUDGET_FILE, budget_key, load_budgets
from .order_fit import FLOOR_FACTOR, GROWTH_MARGIN, SIZE_FRACTION, OrderFit, default_sweep, fit_order
from .order_fit import envelope, sweep_steps  # noqa: F401  (the tests name them here)
from .parallel import TaskFailure, run_tasks
from .runner import (RunOutput, engine_run, load_kernels, run_id, run_metrics, run_reference_full,
                     run_reference_reduced, scenario_scales)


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


def reference_run(sc: Scenario, duration: float, which: str):
    """One reference run in a worker: ``full``, ``full-tight`` (rtol = atol 10x tighter) or ``reduced``."""
    if which == "full":
        out, tr = run_reference_full(sc, duration)
        scales = scenario_scales(sc, tr)
        return out, {"size": system_size(sc, tr, scales), "scales": scales}
    if which == "full-tight":
        load = load_kernels()               # outside the run, as the references' (this run is not timed)
        tr = simulate_full(sc.model, sc.q0, sc.v0, duration, sc.sample_dt, rtol=RTOL / 10, atol=ATOL / 10)
        return RunOutput("reference-full-tight", "reference-full", "", "dop853", None, t=tr.t, com=tr.com,
                         quat=tr.quat, energy=tr.energy, momentum=tr.momentum, kernel_load_s=load), None
    out, _, _ = run_reference_reduced(sc, duration)
    return out, None


def reference_floor(truth: RunOutput, other: RunOutput) -> float:
    """Max COM disagreement of two reference runs (the estimate of the reference's own error)."""
    ce, _ = metrics.trajectory_errors(other.com, other.quat, truth.com, truth.quat)
    return float(ce.max())


REFERENCE_KINDS = ("reduced", "full", "full-tight")


def reference_tasks(sc: Scenario, duration: float) -> tuple[list, list[str]]:
    """The worker tasks of :func:`compute_references` (to share a pool with engine runs)."""
    return ([(reference_run, (sc, duration, k)) for k in REFERENCE_KINDS],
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

#: The drifts a study keeps of the engine's own energy and momentum, by the registry's name of the
#: drift of the same reference-computed quantity.
NATIVE_DRIFTS = ("energy_drift_rel", "momentum_linear_drift_rel", "momentum_angular_drift_rel")


def _native_drifts(run: RunOutput, scales: dict) -> dict:
    """Drifts of the engine-native energy and momentum (None where the engine has none).

    Their series (:func:`redham.harness.metrics.native_series`) are the reference-computed ones with the
    engine's values, so each is summarised by the registered metric of its reference namesake, on the same
    conserved components."""
    native = metrics.native_series(run.native_energy, run.native_momentum, run.energy, scales)
    found = metrics.series_metrics({k.removeprefix("native_"): v for k, v in native.items()})
    return {f"native_{k}": found.get(k) for k in NATIVE_DRIFTS}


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
    (tight, _), = run_tasks([(reference_run, (sc, duration, "full-tight"))], workers=1,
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


# --------------------------------------------------------------------------- the budget study (benchmarks/convergence.py)
# The command is here rather than in budget_writer: it runs the studies of this module, which budget_writer
# must not import back (a cycle).

def main(argv=None) -> int:
    """Run the budget studies and write harness/budgets.json (merged into an existing file)."""
    args = _arguments(argv)
    budgets = BudgetFile(Path(args.out))
    stored = json.loads(Path(args.refit).read_text()) if args.refit else None
    for name in _names(args.scenarios):
        if stored is None:
            _measure(budgets, name, args)
        else:
            for s in [refit(s) for s in stored if s["scenario"] == name]:
                budgets.file(s)
    budgets.write(Path(args.raw) if args.raw else None)
    return 0


def _measure(budgets: BudgetFile, name: str, args: argparse.Namespace) -> None:
    """Study every planned configuration of scenario ``name`` and file the studies and their record."""
    sc = get_scenario(name)
    plan = _budget_plan(sc, _names(args.engines), args.integrators)
    t0 = time.time()
    refs, studies = run_studies(sc, plan, args.duration, workers=args.workers)
    budgets.record_studies(name, refs, args.duration, time.time() - t0)
    for s in studies:
        budgets.file({"scenario": name, "date": budgets.date, **s})


def _arguments(argv) -> argparse.Namespace:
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
    return ap.parse_args(argv)


def _names(csv: str) -> list[str]:
    return [s.strip() for s in csv.split(",") if s.strip()]


def _budget_plan(sc: Scenario, engines: list[str], integrators: str) -> list[tuple[str, str, list[float]]]:
    """Every integrator of each available engine (``integrators == "all"``) or its default configurations,
    at the full study's steps; an engine that cannot be imported is skipped with a line on stderr."""
    plan = []
    for engine in engines:
        try:
            ad = get_engine(engine)
        except EngineUnavailable as e:
            print(f"{sc.name}: {engine} unavailable: {e}", file=sys.stderr)
            continue
        integs = ad.integrators()
        names = list(integs) if integrators == "all" else [i for i, _ in ad.default_configs()]
        plan.extend((engine, i, default_sweep(sc.sample_dt, integs[i].order, integs[i].fixed_step)) for i in names)
    return plan


if __name__ == "__main__":
    sys.exit(main())
