"""The `redham validate` pipeline: import -> per-engine conformance -> references -> engines -> verdicts.

A robot nobody has studied has no committed budget, so validate measures one:
each fixed-step configuration runs at its step ``dt`` and at ``dt / 2``, and
the run is within budget when its pose error against the reference converges
at the integrator's nominal order, ``log2(e(dt) / e(dt/2)) >= p - 0.5``
(ORDER_TOL), or when ``e(dt)`` is at the reference's floor (within
ROUNDOFF_FACTOR of it).  A convention bug in an adapter shows as an error that
does not shrink with the step.  Error-controlled integrators have no such
scaling and are reported, not assessed.  Before any run, each engine's own
mass matrix is compared with the reference metric at CONFORMANCE_STATES
random states (issue 4's bound, 1e-8 norm-wise).

The pose error of a run is the larger of its COM error and its orientation
error times the system's radius of gyration ``rho = S_L / S_P``
(docs/design.md §4.1), in metres: a single free body's COM moves uniformly
whatever the engine does, its rotation is what tests the dynamics.

The reference's floor is measured, never assumed: the larger pose distance
of every reference in the folder from a full-order run 10x tighter
(rtol = atol = 1e-13), and of the two references from each other
(:func:`measured_floor`), at least the engine's own float64 round-off over its
steps (:func:`roundoff_floor`).  A validation whose reference moved less than
MOTION_FACTOR times that floor (or than MOTION_FACTOR times the float64
resolution of its positions, ``eps L``, where the two references agree
exactly) tested nothing: its verdicts are ``vacuous`` and the exit status is 1.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from redham.engines.base import EngineUnavailable, Unsupported, get_engine
from redham.reduction.model import kinematics, kinetic_energy, metric, potential_gradient
from redham.reports.html import render_report
from redham.scenarios import Scenario

from . import metrics, results
from .convergence import reference_run
from .execute import ReferenceFailed, execute
from .parallel import TaskFailure, run_tasks, shared_workers

CONFORMANCE_STATES = 5
MASS_MATRIX_TOL = 1e-8      # issue 4: ||M_engine - M_ref|| / ||M_ref||
ORDER_TOL = 0.5             # issue 5: measured order within 0.5 of nominal
ROUNDOFF_FACTOR = 100.0     # errors below 100x the reference's measured floor are the reference's, not the engine's
#: A run "at the floor" (error <= ROUNDOFF_FACTOR x floor) must still mean an error below 1 % of the motion, so the
#: reference must move at least 100 x ROUNDOFF_FACTOR x its floor; below that nothing was tested (``vacuous``).
MOTION_FACTOR = 100.0 * ROUNDOFF_FACTOR
#: At rest, a generalised gravity force below this fraction of m_tot |g| x 1 m is float64 round-off of an
#: equilibrium (an arm hanging straight down): nothing would move.
FORCE_ROUNDOFF = 1e-12
EPS = float(np.finfo(float).eps)


def nothing_moves(sc: Scenario) -> str | None:
    """Why the scenario cannot move at all (zero kinetic energy and no force at its initial state), or None."""
    model = sc.model
    if kinetic_energy(model, sc.q0, sc.v0) > 0:
        return None
    g = float(np.linalg.norm(model.gravity))
    force = float(np.abs(potential_gradient(model, kinematics(model, sc.q0))).max()) if model.D else 0.0
    if g > 0 and force > FORCE_ROUNDOFF * model.total_mass * g:
        return None
    why = "zero gravity" if g == 0 else "an equilibrium under gravity"
    return (f"nothing moves: the initial state is at rest (kinetic energy 0) in {why}, so every engine would "
            f"pass without being tested; drop --at-rest for the default excitation, or give --joint-rates, "
            f"--base-twist or --gravity")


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


# --------------------------------------------------------------------------- the floor and the motion

def gyration_radius(scales: dict) -> float:
    """rho = S_L / S_P (docs/design.md §4.1), the length that turns an angle into metres; 0 at rest."""
    sp = scales.get("linear_momentum") or 0.0
    return float(scales["angular_momentum"] / sp) if sp > 0 else 0.0


def pose_distance(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray], rho: float) -> float:
    """max over samples and bodies of the COM distance and rho x the orientation angle, of (com, quat) pairs."""
    ce, oe = metrics.trajectory_errors(a[0], a[1], b[0], b[1])
    return float(max(ce.max(), rho * oe.max()))


def _stored_references(out: Path, n_bodies: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(com, quat) of each reference run stored in the folder's trajectories.parquet."""
    df = pd.read_parquet(Path(out) / "trajectories.parquet")
    got = {}
    for name in ("reference-reduced", "reference-full"):
        rows = df[df["run"] == name]
        if len(rows):
            _, com, quat = results.trajectory_arrays(rows, n_bodies)
            got[name] = (com, quat)
    return got


def measured_floor(out: Path, summary: dict, tight) -> dict:
    """summary.json's ``reference_floor``: the reference's floor (m), how it was measured, and how far the
    reference moved (the motion of the 10x tighter run: max over samples and bodies of the COM displacement
    and rho x the rotation from t = 0)."""
    rho = gyration_radius(summary["scales"])
    stored = _stored_references(out, len(summary["model"]["bodies"]))
    tight_pose = (tight.com, tight.quat)
    parts = {f"{name} vs reference-full at 1e-13": pose_distance(p, tight_pose, rho) for name, p in stored.items()}
    if len(stored) == 2:
        parts["reference-reduced vs reference-full"] = pose_distance(stored["reference-reduced"],
                                                                     stored["reference-full"], rho)
    start = (np.broadcast_to(tight.com[:1], tight.com.shape), np.broadcast_to(tight.quat[:1], tight.quat.shape))
    floor = max(parts.values())
    how = ("max over samples and bodies of the pose distance (COM, and orientation x rho = "
           f"{rho:.3g} m) between " + "; ".join(f"{k} {v:.2e} m" for k, v in parts.items()) + "; the largest")
    size = float(np.linalg.norm(tight.com, axis=-1).max())
    return {"floor_m": floor, "how": how, "parts_m": parts, "rho_m": rho, "size_m": size,
            "motion_m": pose_distance((tight.com, tight.quat), start, rho),
            "motion_how": "max over samples and bodies of the COM displacement and rho x the rotation from t = 0",
            "motion_min_m": MOTION_FACTOR * max(floor, EPS * max(size, rho))}


def roundoff_floor(floor: dict, duration: float, dt: float) -> float:
    """The larger of the measured floor and an engine's own float64 round-off over its steps at dt / 2:
    ``(T / (dt/2)) eps L``, L the largest COM distance from the origin (the size of the numbers carried)."""
    return max(floor["floor_m"], duration / (dt / 2) * EPS * max(floor["size_m"], floor["rho_m"]))


# --------------------------------------------------------------------------- verdicts

def _pose_error(m: dict, rho: float) -> float | None:
    ce, oe = m.get("com_error_max_m"), m.get("orientation_error_max_rad")
    if ce is None:
        return None
    return float(max(ce, rho * oe)) if oe is not None else float(ce)


def assess(summary: dict, conformance: list[dict]) -> dict:
    """Budgets, within_budget and a one-line verdict per engine, in place; returns the summary.

    Reads ``summary["reference_floor"]`` (:func:`measured_floor`)."""
    runs = summary["runs"]
    floor = summary["reference_floor"]
    rho = floor["rho_m"]
    vacuous = floor["motion_m"] < floor["motion_min_m"]
    by_key = {(r["engine"], r["integrator"], r["dt"]): r for r in runs}
    notes: dict[str, list[str]] = {}
    for r in runs:
        e = r["engine"]
        if e.startswith("reference") or r["status"] != "ok":
            continue
        r["metrics"]["pose_error_max_m"] = _pose_error(r["metrics"], rho)
        try:
            info = get_engine(e).integrators().get(r["integrator"])
        except EngineUnavailable:
            info = None
        half = by_key.get((e, r["integrator"], r["dt"] / 2)) if r["dt"] else None
        if info is None or not info.fixed_step:
            r["within_budget"] = None
            notes.setdefault(e, []).append(f"{r['integrator']}@{r['dt']:g} error-controlled, not assessed "
                                           f"(pose error {r['metrics']['pose_error_max_m']:.1e} m)")
            continue
        if half is None:          # this run is the dt/2 partner of another
            continue
        e1 = r["metrics"]["pose_error_max_m"]
        e2 = _pose_error(half.get("metrics") or {}, rho) if half["status"] == "ok" else None
        if e2 is not None:
            half["metrics"]["pose_error_max_m"] = e2
        at_floor = ROUNDOFF_FACTOR * roundoff_floor(floor, summary["duration"], r["dt"])
        r["budget"] = {"order_min": info.order - ORDER_TOL, "pose_error_floor_m": at_floor}
        r["budget_source"] = {"rule": "measured by validate: the pose error at dt and dt/2 must converge at the "
                                      "nominal order, or lie within 100x the reference's measured floor",
                              "paired_run": half["id"], "nominal_order": info.order,
                              "reference_floor_m": floor["floor_m"]}
        if e1 <= at_floor:
            r["within_budget"] = True
            notes.setdefault(e, []).append(f"{r['integrator']}@{r['dt']:g} at the reference's floor (pose error "
                                           f"{e1:.1e} m <= 100 x {at_floor / ROUNDOFF_FACTOR:.1e} m)")
        elif e2 is None:
            r["within_budget"] = False
            notes.setdefault(e, []).append(f"{r['integrator']}@{r['dt']:g}: the dt/2 run {half['status']}")
        else:
            order = float(np.log2(e1 / e2)) if e2 > 0 else float("inf")
            r["metrics"]["convergence_order"] = order
            r["within_budget"] = bool(order >= info.order - ORDER_TOL)
            notes.setdefault(e, []).append(f"{r['integrator']}@{r['dt']:g} pose error {e1:.1e} m, order "
                                           f"{order:.2f} (nominal {info.order})")
        half["within_budget"] = r["within_budget"]
    verdicts = {}
    for c in conformance:
        e = c["engine"]
        verdicts[e] = _verdict(c, [r for r in runs if r["engine"] == e], notes.get(e, []))
        if vacuous and verdicts[e]["verdict"] in ("pass", "fail"):
            verdicts[e] = {"verdict": "vacuous",
                           "line": f"nothing was tested: the reference moved {floor['motion_m']:.1e} m, below "
                                   f"{MOTION_FACTOR:g} x its floor ({floor['motion_min_m']:.1e} m); give a state "
                                   f"with motion (drop --at-rest, --joint-rates, --base-twist or --gravity)"}
    summary["verdicts"] = verdicts
    summary["conformance"] = conformance
    return summary


def _verdict(c: dict, mine: list[dict], notes: list[str]) -> dict:
    if c["status"] != "ok":
        return {"verdict": c["status"] if c["status"] == "unsupported" else "fail", "line": c.get("reason", "")}
    head = f"mass matrix matches the reference to {c['mass_matrix_rel_max']:.1e} at {c['states']} states"
    if not c["passed"]:
        return {"verdict": "fail", "line": head + f" (bound {MASS_MATRIX_TOL:g})"}
    failed = [r for r in mine if r["status"] == "failed" or r["within_budget"] is False]
    extra = notes + [f"{r['id']} {r['status']}: {r['reason']}" for r in mine if r["status"] != "ok"]
    return {"verdict": "fail" if failed else "pass", "line": "; ".join([head] + extra)}


# --------------------------------------------------------------------------- the pipeline

def state_lines(sc: Scenario) -> list[str]:
    """The initial state and the import's changes, as validate prints them before the runs."""
    rec = sc.params.get("initial_state", {})
    names = sc.model.coordinate_names
    lines = [f"initial state: {rec.get('how', 'given')}" + (f"; seed {rec['seed']}" if rec.get("seed") is not None
                                                             else "")
             + f"; kinetic energy {rec.get('kinetic_energy_J', float('nan')):.3g} J"
             + (f"; slowest body {rec['slowest_body']} (COM twist norm {rec['slowest_body_twist_norm']:.3g})"
                if rec.get("slowest_body") else "")]
    lines.append("  q = " + ", ".join(f"{n} {x:.4g}" for n, x in zip(names, sc.q0)))
    lines.append("  v = " + ", ".join(f"{n} {x:.4g}" for n, x in zip(names, sc.v0)))
    lines += [f"changed on import: {c}" for c in sc.params.get("changes", [])]
    return lines


@shared_workers()
def validate(sc: Scenario, engines: list[str], references: list[str], configs, out, command: str,
             workers: int = 2, fixed_base: bool = False, timeout: float = 600.0) -> dict:
    for line in state_lines(sc):
        print(f"redham: {line}", file=sys.stderr, flush=True)
    engine_names = [e for e in engines if not e.startswith("reference")]
    tasks = [(conformance_run, (sc.model, e)) for e in engine_names] + [(reference_run, (sc, sc.duration, "full-tight"))]
    res = run_tasks(tasks, workers=workers, timeout=timeout,
                    labels=[f"{e} conformance" for e in engine_names] + ["reference-full at 1e-13 (the floor)"])
    conformance = [c if not isinstance(c, TaskFailure) else {"engine": e, "status": "failed", "reason": c.reason}
                   for e, c in zip(engine_names, res)]
    if isinstance(res[-1], TaskFailure):
        raise ReferenceFailed(f"the 10x tighter reference-full failed ({res[-1].reason}); the reference's floor "
                              f"cannot be measured, so no engine can be judged")
    summary = execute(sc, references, plan_for(engine_names, configs), out, command, workers=workers,
                      render=False, fixed_base=fixed_base, timeout=timeout)
    summary["reference_floor"] = measured_floor(Path(out), summary, res[-1][0])
    # the robot file's format, what its import stripped (notes) and what the opt-ins changed
    summary["import"] = {**sc.params.get("import", {}), "changes": list(sc.params.get("changes", []))}
    assess(summary, conformance)
    results.write_json(Path(out) / "summary.json", summary)
    render_report(out)
    return summary
