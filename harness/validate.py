"""The `redham validate` pipeline: import -> per-engine conformance -> references -> engines -> verdicts.

A robot nobody has studied has no committed budget, so validate measures one:
each fixed-step configuration runs at its step ``dt`` and at ``dt / 2``, and
the run is within budget when its COM error against the reference converges
at the integrator's nominal order, ``log2(e(dt) / e(dt/2)) >= p - 0.5``
(ORDER_TOL), or when ``e(dt)`` is already at the reference's own level (100x
the reduced-vs-full disagreement).  A convention bug in an adapter shows as
an error that does not shrink with the step.  Error-controlled integrators
have no such scaling and are reported, not assessed.  Before any run, each
engine's own mass matrix is compared with the reference metric at
CONFORMANCE_STATES random states (issue 4's bound, 1e-8 norm-wise).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from redham.engines.base import EngineUnavailable, Unsupported, get_engine
from redham.reduction.model import metric
from redham.reports.html import render_report
from redham.scenarios import Scenario

from . import results
from .execute import execute
from .parallel import TaskFailure, run_tasks

CONFORMANCE_STATES = 5
MASS_MATRIX_TOL = 1e-8      # issue 4: ||M_engine - M_ref|| / ||M_ref||
ORDER_TOL = 0.5             # issue 5: measured order within 0.5 of nominal
ROUNDOFF_FACTOR = 100.0     # errors below 100x the reference's self-consistency are round-off


def conformance_run(model, engine: str, n_states: int = CONFORMANCE_STATES, seed: int = 0) -> dict:
    """The engine's mass matrix against the reference metric at random states (runs in a worker)."""
    try:
        adapter = get_engine(engine)
    except EngineUnavailable as e:
        return {"engine": engine, "status": "unsupported", "reason": str(e)}
    integrator, dt = adapter.default_configs()[0]
    try:
        sim = adapter.build(model, integrator, dt)
    except Unsupported as e:
        return {"engine": engine, "status": "unsupported", "reason": str(e)}
    rng = np.random.default_rng(seed)
    worst = 0.0
    try:
        for _ in range(n_states):
            q = rng.uniform(-0.5, 0.5, model.D)     # Euler middle angles stay clear of +-pi/2
            v = rng.normal(size=model.D)
            sim.set_state(q, v)
            K = metric(model, q)
            worst = max(worst, float(np.linalg.norm(sim.mass_matrix() - K) / np.linalg.norm(K)))
    except Exception as e:
        return {"engine": engine, "status": "failed", "reason": f"{type(e).__name__}: {e}"}
    finally:
        sim.close()
    return {"engine": engine, "status": "ok", "states": n_states, "mass_matrix_rel_max": worst,
            "passed": worst <= MASS_MATRIX_TOL}


def plan_for(engines: list[str], configs) -> list[tuple[str, tuple[str, float]]]:
    """Every configuration at dt and, for fixed-step integrators, at dt / 2 (the order check)."""
    plan = []
    for e in engines:
        for integ, dt in configs(e):
            plan.append((e, (integ, dt)))
            try:
                info = get_engine(e).integrators().get(integ)
            except EngineUnavailable:
                info = None
            if info is not None and info.fixed_step:
                plan.append((e, (integ, dt / 2)))
    return plan


def assess(summary: dict, conformance: list[dict]) -> dict:
    """Budgets, within_budget and a one-line verdict per engine, in place; returns the summary."""
    runs = summary["runs"]
    by_key = {(r["engine"], r["integrator"], r["dt"]): r for r in runs}
    ref = {r["engine"]: r for r in runs if r["engine"].startswith("reference")}
    self_err = (ref.get("reference-full", {}).get("metrics") or {}).get("com_error_max_m")
    floor = ROUNDOFF_FACTOR * (self_err if self_err else 1e-12)
    notes: dict[str, list[str]] = {}
    for r in runs:
        e = r["engine"]
        if e.startswith("reference") or r["status"] != "ok":
            continue
        try:
            info = get_engine(e).integrators().get(r["integrator"])
        except EngineUnavailable:
            info = None
        half = by_key.get((e, r["integrator"], r["dt"] / 2)) if r["dt"] else None
        if info is None or not info.fixed_step:
            r["within_budget"] = None
            notes.setdefault(e, []).append(f"{r['integrator']}@{r['dt']:g} error-controlled, not assessed "
                                           f"(COM error {r['metrics']['com_error_max_m']:.1e} m)")
            continue
        if half is None:          # this run is the dt/2 partner of another
            continue
        e1 = r["metrics"]["com_error_max_m"]
        e2 = (half.get("metrics") or {}).get("com_error_max_m") if half["status"] == "ok" else None
        r["budget"] = {"order_min": info.order - ORDER_TOL, "com_error_floor_m": floor}
        r["budget_source"] = {"rule": "measured by validate: COM error at dt and dt/2 must converge at the "
                                      "nominal order (or lie at the reference's round-off level)",
                              "paired_run": half["id"], "nominal_order": info.order}
        if e1 <= floor:
            r["within_budget"] = True
            notes.setdefault(e, []).append(f"{r['integrator']}@{r['dt']:g} at round-off ({e1:.1e} m)")
        elif e2 is None:
            r["within_budget"] = False
            notes.setdefault(e, []).append(f"{r['integrator']}@{r['dt']:g}: the dt/2 run {half['status']}")
        else:
            order = float(np.log2(e1 / e2)) if e2 > 0 else float("inf")
            r["metrics"]["convergence_order"] = order
            r["within_budget"] = bool(order >= info.order - ORDER_TOL)
            notes.setdefault(e, []).append(f"{r['integrator']}@{r['dt']:g} COM error {e1:.1e} m, order "
                                           f"{order:.2f} (nominal {info.order})")
        half["within_budget"] = r["within_budget"]
    verdicts = {}
    for c in conformance:
        e = c["engine"]
        mine = [r for r in runs if r["engine"] == e]
        if c["status"] != "ok":
            verdicts[e] = {"verdict": c["status"] if c["status"] == "unsupported" else "fail",
                           "line": c.get("reason", "")}
            continue
        head = f"mass matrix matches the reference to {c['mass_matrix_rel_max']:.1e} at {c['states']} states"
        if not c["passed"]:
            verdicts[e] = {"verdict": "fail", "line": head + f" (bound {MASS_MATRIX_TOL:g})"}
            continue
        failed = [r for r in mine if r["status"] == "failed" or r["within_budget"] is False]
        extra = notes.get(e, []) + [f"{r['id']} {r['status']}: {r['reason']}" for r in mine if r["status"] != "ok"]
        verdicts[e] = {"verdict": "fail" if failed else "pass", "line": "; ".join([head] + extra)}
    summary["verdicts"] = verdicts
    summary["conformance"] = conformance
    return summary


def validate(sc: Scenario, engines: list[str], references: list[str], configs, out, command: str,
             workers: int = 2, fixed_base: bool = False, timeout: float = 600.0) -> dict:
    engine_names = [e for e in engines if not e.startswith("reference")]
    conf = run_tasks([(conformance_run, (sc.model, e)) for e in engine_names], workers=workers,
                     labels=[f"{e} conformance" for e in engine_names], timeout=timeout)
    conformance = [c if not isinstance(c, TaskFailure) else {"engine": e, "status": "failed", "reason": c.reason}
                   for e, c in zip(engine_names, conf)]
    summary = execute(sc, references, plan_for(engine_names, configs), out, command, workers=workers,
                      render=False, fixed_base=fixed_base, timeout=timeout)
    assess(summary, conformance)
    if "import" in sc.params:        # the robot file's format and what its import stripped
        summary["import"] = sc.params["import"]
    results.write_json(Path(out) / "summary.json", summary)
    render_report(out)
    return summary
