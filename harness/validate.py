"""The `redham validate` pipeline: import -> per-engine conformance -> references -> engines -> verdicts.

A robot nobody has studied has no committed budget, so validate measures one, the limit test
(docs/convergence.md "The limit test"; :func:`redham.harness.order_fit.limit_test`): each fixed-step
configuration runs at dt, dt/2 and dt/4 (:data:`LIMIT_STEPS`), its pose deviations from the reference are
Richardson-extrapolated to the engine's own dt -> 0 limit, and that limit must agree with the reference within
3 x the next-order estimate plus ROUNDOFF_FACTOR x the floor (the larger of the reference's measured floor and
the engine's own round-off: float64's, float32's for MuJoCo Warp).  A defect that does not vanish with the step (a clock, a state-handling slip, a
wrong force) then fails on a first-order engine as on a fourth-order one, while the integrator's own error never
fails.  Steps that are not asymptotic over the whole horizon are judged over the longest asymptotic prefix (T/2,
T/4, T/8), said in the line; none: ``inconclusive``, with what to run.  Error-controlled integrators have no
such expansion and are reported, not assessed.  Before any run, each engine's dynamics are checked against the
reference at random states, integrator-free (:mod:`redham.harness.conformance`: mass matrix, accelerations,
one-step consistency, native energy and momentum).  Every verdict
states its power (:func:`power_of`): the smallest acceleration error and trajectory bias it would have caught.

The pose error of a run is the larger of its COM error and its orientation error times the system's radius of
gyration ``rho = S_L / S_P`` (docs/design.md §4.1), in metres: a single free body's COM moves uniformly whatever
the engine does, its rotation is what tests the dynamics.

The reference's floor is measured, never assumed: the larger pose distance of every reference in the folder
from a full-order run 10x tighter (rtol = atol = 1e-13), and of the two references from each other
(:func:`measured_floor`), at least the engine's own round-off over its steps (:func:`roundoff_floor`; float64's,
float32's for MuJoCo Warp).
A validation whose reference moved less than MOTION_FACTOR times that floor tested nothing: its verdicts are
``vacuous`` (below MOTION_FACTOR times the float64 resolution of its positions, ``eps L``: nothing moved) or
``inconclusive`` (above it: the references disagree, :func:`_references_disagree`), and the exit status is 1.
"""
from __future__ import annotations

import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd

from redham.engines.base import EngineUnavailable, get_engine
from redham.reduction import lie
from redham.reduction.model import kinematics, kinetic_energy, potential_gradient
from redham.reports.html import render_report
from redham.scenarios import Scenario

from . import metrics, results
from .convergence import reference_run
from .conformance import describe
from .execute import ReferenceFailed, conformance_results, conformance_tasks, execute
from .folders import signals_held
from .order_fit import limit_test
from .parallel import TaskFailure, run_tasks, shared_workers

#: The steps of the limit test, dt / k (harness/order_fit.py limit_test).
LIMIT_STEPS = (1, 2, 4)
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


def plan_for(engines: list[str], configs) -> list[tuple[str, tuple[str, float]]]:
    """Every configuration at dt and, for fixed-step integrators, at dt / 2 and dt / 4 (the limit test)."""
    plan = []
    for e in engines:
        for integ, dt in configs(e):
            plan.append((e, (integ, dt)))
            if _fixed_step(e, integ) is not None:
                plan += [(e, (integ, dt / k)) for k in LIMIT_STEPS[1:]]
    return plan


def _fixed_step(engine: str, integrator: str):
    """The engine's Integrator record of a fixed-step integrator, else None (error-controlled, or unknown)."""
    try:
        info = get_engine(engine).integrators().get(integrator)
    except EngineUnavailable:
        return None
    return info if info is not None and info.fixed_step else None


# --------------------------------------------------------------------------- the floor and the motion

def gyration_radius(scales: dict) -> float:
    """rho = S_L / S_P (docs/design.md §4.1), the length that turns an angle into metres; 0 at rest."""
    sp = scales.get("linear_momentum") or 0.0
    return float(scales["angular_momentum"] / sp) if sp > 0 else 0.0


def pose_distance(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray], rho: float) -> float:
    """max over samples and bodies of the COM distance and rho x the orientation angle, of (com, quat) pairs."""
    return float(_pose_distances(a, b, rho).max())


def _pose_distances(a, b, rho: float) -> np.ndarray:
    """Per sample, :func:`pose_distance` over the bodies."""
    ce, oe = metrics.trajectory_errors(a[0], a[1], b[0], b[1])
    return np.maximum(ce, rho * oe)


def pose_deviation(run: tuple[np.ndarray, np.ndarray], ref: tuple[np.ndarray, np.ndarray], rho: float) -> np.ndarray:
    """(S, N, 6): per sample and body, the COM's offset from the reference's and rho x the rotation vector of
    R_ref^T R (:func:`redham.reduction.lie.so3_log`), both in m.  Smooth in the step wherever the run is, so its
    Richardson extrapolation is the run's own (harness/order_fit.py, the limit test); its :func:`pose_norm` is the
    pose error."""
    R, Rr = lie.quaternion_to_rotation(run[1]), lie.quaternion_to_rotation(ref[1])
    return np.concatenate([run[0] - ref[0], rho * lie.so3_log(np.swapaxes(Rr, -1, -2) @ R)], axis=-1)


def _stored(out: Path, n_bodies: int, names=None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(com, quat) of each run stored in the folder's trajectories.parquet (those of ``names``, or all)."""
    df = pd.read_parquet(Path(out) / "trajectories.parquet")
    got = {}
    for name, rows in df.groupby("run", sort=False):
        if names is None or name in names:
            _, com, quat = results.trajectory_arrays(rows, n_bodies)
            got[str(name)] = (com, quat)
    return got


REFERENCES = ("reference-reduced", "reference-full")


def measured_floor(out: Path, summary: dict, tight) -> dict:
    """summary.json's ``reference_floor``: the reference's floor (m), how it was measured, and how far the
    reference moved (the motion of the 10x tighter run: max over samples and bodies of the COM displacement
    and rho x the rotation from t = 0)."""
    rho = gyration_radius(summary["scales"])
    stored = _stored(out, len(summary["model"]["bodies"]), REFERENCES)
    if not stored:
        raise ReferenceFailed("no reference trajectory is in the folder (" + "; ".join(
            f"{r['id']} {r['status']}: {r.get('reason')}" for r in summary["runs"] if r["id"] in REFERENCES)
            + "), so the reference's floor cannot be measured and no engine can be judged")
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
            "motion_min_m": MOTION_FACTOR * max(floor, _resolution(size, rho))}


def _resolution(size: float, rho: float, eps: float = EPS) -> float:
    """The resolution of the positions carried in arithmetic of unit round-off ``eps`` (float64's unless given),
    eps L (L: the larger of the system's size and rho)."""
    return eps * max(size, rho)


def engine_eps(engine: str) -> float:
    """The unit round-off of an engine's arithmetic: its adapter's ``float_eps`` (MuJoCo Warp: float32's),
    float64's for the others."""
    try:
        return float(getattr(get_engine(engine), "float_eps", EPS))
    except EngineUnavailable:
        return EPS


def roundoff_floor(floor: dict, duration: float, h: float, eps: float = EPS) -> float:
    """The larger of the measured floor and an engine's own round-off over its steps at its finest step h:
    ``(T / h) eps L``, eps the engine's unit round-off (:func:`engine_eps`), L the largest COM distance from the
    origin (the size of the numbers carried)."""
    return max(floor["floor_m"], duration / h * _resolution(floor["size_m"], floor["rho_m"], eps))


# --------------------------------------------------------------------------- verdicts

def _pose_error(m: dict, rho: float) -> float | None:
    ce, oe = m.get("com_error_max_m"), m.get("orientation_error_max_rad")
    if ce is None:
        return None
    return float(max(ce, rho * oe)) if oe is not None else float(ce)


def _limit_of(r: dict, partners: list[dict], info, summary: dict, runs: dict, ref, motion) -> tuple[str, str]:
    """The limit test of one fixed-step configuration (its runs at dt, dt/2, dt/4), written into the dt run's
    ``budget``, ``metrics`` and ``limit_test`` and every partner's ``within_budget``; returns (outcome, note)."""
    floor, rho, T = summary["reference_floor"], summary["reference_floor"]["rho_m"], summary["duration"]
    label = f"{r['integrator']}@{r['dt']:g}"
    unfinished = _unfinished(r, partners, runs)
    if unfinished:
        for x in [r, *partners]:
            x["within_budget"] = False if unfinished[0] == "fail" else None
        return unfinished[0], f"{label}: {unfinished[1]}"
    resolution = ROUNDOFF_FACTOR * roundoff_floor(floor, T, r["dt"] / LIMIT_STEPS[-1], engine_eps(r["engine"]))
    devs = [pose_deviation(runs[x["id"]], ref, rho) for x in [r, *partners]]
    test = limit_test(*devs, info.order, resolution, motion, floor["motion_min_m"])
    horizon = (test.samples - 1) * summary["sample_dt"]
    r["metrics"]["limit_distance_m"] = test.limit_m
    if test.order is not None:
        r["metrics"]["convergence_order"] = test.order
    r["limit_test"] = {**asdict(test), "horizon_s": horizon, "steps": [x["dt"] for x in [r, *partners]],
                       "resolution_m": resolution, "nominal_order": info.order}
    if test.outcome != "inconclusive":
        r["budget"] = {"limit_distance_m": test.allowed_m}
        r["budget_source"] = {"rule": LIMIT_RULE, "paired_runs": [x["id"] for x in partners],
                              "nominal_order": info.order, "reference_floor_m": floor["floor_m"],
                              "horizon_s": horizon}
    for x in [r, *partners]:
        x["within_budget"] = None if test.outcome == "inconclusive" else test.outcome == "pass"
    shorter = horizon < T - 1e-9
    over = f" over the first {horizon:g} s of {T:g} s ({test.tried[-1][1]} over more)" if shorter and \
        test.outcome != "inconclusive" else ""
    if test.outcome == "inconclusive":
        finest = r["dt"] / LIMIT_STEPS[-1]
        return "inconclusive", (f"{label} not resolved, the steps are not asymptotic ({test.note}); to resolve it, "
                                f"run --dt {finest:g} (steps {finest:g} .. {finest / 4:g} s) or a shorter --duration")
    return test.outcome, f"{label}{over}: {test.note}"


def _blew_up(run: dict) -> bool:
    """The run failed with a non-finite state (as harness/convergence.py reads an instability)."""
    return run["status"] == "failed" and "non-finite" in (run.get("reason") or "")


def _unfinished(r: dict, partners: list[dict], runs: dict) -> tuple[str, str] | None:
    """(outcome, why) of a configuration some of whose runs did not finish, else None: ``unsupported`` when none
    ran; ``inconclusive`` when those that did not finish blew up (a non-finite state: at a step too large for the
    integrator's stability, its own error, or from a defect: the runs cannot tell which); ``fail`` when one
    failed otherwise (an engine error, a crash, a timeout)."""
    trio = [r, *partners]
    bad = [x for x in trio if x["status"] != "ok" or x["id"] not in runs]
    if not bad:
        return None
    names = ["dt"] + [f"dt/{k}" for k in LIMIT_STEPS[1:]]
    why = "; ".join(f"the {n} run {x['status']}" + (f" ({x['reason']})" if x.get("reason") else "")
                    for n, x in zip(names, trio) if x in bad)
    if all(x["status"] == "unsupported" for x in trio):
        return "unsupported", why
    if any(x["status"] == "failed" and not _blew_up(x) for x in bad):
        return "fail", why
    finest = r["dt"] / LIMIT_STEPS[-1]
    return "inconclusive", (f"not resolved: {why}; a blow-up is the integrator's instability at that step or a "
                            f"defect, which these runs cannot tell apart: run a smaller --dt (e.g. {finest:g})")


#: budget_source["rule"] of a fixed-step configuration (harness/order_fit.py limit_test).
LIMIT_RULE = ("measured by validate: the Richardson-extrapolated dt -> 0 limit of the runs at dt, dt/2, dt/4 must "
              "lie within 3 x its next-order error estimate + 100 x the reference's floor (or the engine's "
              "round-off) of the reference, over the longest asymptotic horizon")


def assess(summary: dict, conformance: list[dict], runs: dict[str, tuple[np.ndarray, np.ndarray]]) -> dict:
    """The limit test of every fixed-step configuration, budgets, within_budget and a one-line verdict with its
    power per engine, in place; returns the summary.

    ``runs``: (com, quat) per run id of the folder (:func:`_stored`), the references among them.  Reads
    ``summary["reference_floor"]`` (:func:`measured_floor`)."""
    floor = summary["reference_floor"]
    rho = floor["rho_m"]
    truth = summary["momentum"]["truth"]
    ref = runs.get(truth) or next(runs[k] for k in REFERENCES if k in runs)
    motion = _pose_distances(ref, (np.broadcast_to(ref[0][:1], ref[0].shape),
                                   np.broadcast_to(ref[1][:1], ref[1].shape)), rho)
    by_key = {(r["engine"], r["integrator"], r["dt"]): r for r in summary["runs"]}
    notes: dict[str, list[str]] = {}
    tests: dict[str, list[tuple[str, dict | None]]] = {}
    judged: set[str] = set()            # the runs of fixed-step configurations: judged by their limit test
    for r in summary["runs"]:
        e = r["engine"]
        if e.startswith("reference"):
            continue
        if r["status"] == "ok":
            r["metrics"]["pose_error_max_m"] = _pose_error(r["metrics"], rho)
        info = _fixed_step(e, r["integrator"])
        if info is None:
            if r["status"] != "ok":
                continue
            r["within_budget"] = None
            notes.setdefault(e, []).append(f"{r['integrator']}@{r['dt']:g} error-controlled, not assessed "
                                           f"(pose error {r['metrics']['pose_error_max_m']:.1e} m)")
            continue
        partners = [by_key.get((e, r["integrator"], r["dt"] / k)) for k in LIMIT_STEPS[1:]]
        if any(p is None for p in partners):      # this run is a dt/2 or dt/4 partner of another
            continue
        judged.update(x["id"] for x in [r, *partners])
        outcome, note = _limit_of(r, partners, info, summary, runs, ref, motion)
        notes.setdefault(e, []).append(note)
        tests.setdefault(e, []).append((outcome, r.get("limit_test")))     # None: a partner run did not finish
    verdicts = {}
    untested = None
    if floor["motion_m"] < floor["motion_min_m"]:
        disagree = _references_disagree(floor)
        untested = (("inconclusive", disagree, "the references disagree") if disagree else
                    ("vacuous", f"nothing was tested: the reference moved {floor['motion_m']:.1e} m, below "
                                f"{MOTION_FACTOR:g} x its floor ({floor['motion_min_m']:.1e} m); give a state with "
                                f"motion (drop --at-rest, --joint-rates, --base-twist or --gravity)", "nothing moved"))
    for c in conformance:
        e = c["engine"]
        verdicts[e] = _verdict(c, [r for r in summary["runs"] if r["engine"] == e], notes.get(e, []),
                               tests.get(e, []), summary["duration"], untested, judged)
    summary["verdicts"] = verdicts
    summary["conformance"] = conformance
    return summary


def _references_disagree(floor: dict) -> str | None:
    """Why nothing can be judged when the reference moved enough to be tested against its float64 resolution but
    not against its measured floor: the references disagree (issue 27's 240-body chain); None otherwise."""
    if floor["motion_m"] < MOTION_FACTOR * _resolution(floor["size_m"], floor["rho_m"]):
        return None
    name, worst = max(floor["parts_m"].items(), key=lambda kv: kv[1])
    return (f"not resolved: the references disagree ({name}: {worst:.1e} m), so the reference's floor is "
            f"{floor['floor_m']:.1e} m and its motion, {floor['motion_m']:.1e} m, is less than {MOTION_FACTOR:g} x "
            f"that: no engine error can be told from the reference's own; shorten --duration (the references' "
            f"disagreement grows with time)")


def power_of(c: dict, tests: list[tuple[str, dict]], duration: float, no_bias: str | None = None) -> dict:
    """A verdict's power: the smallest relative acceleration error the conformance would have caught (its
    ``accel_power_rel``) and the smallest trajectory bias (m) a limit test would have caught (the smallest over
    the engine's resolved configurations, over its horizon; none, and ``no_bias`` says why, when nothing was
    resolved), and the words."""
    accel = c.get("accel_power_rel") if c.get("status") == "ok" else None
    resolved = [t for o, t in tests if o in ("pass", "fail") and t] if no_bias is None else []
    best = min(resolved, key=lambda t: t["bias_power_m"]) if resolved else None
    bias, horizon = (best["bias_power_m"], best["horizon_s"]) if best else (None, None)
    if bias is not None:
        bias_words = f"a bias >= {bias:.0e} m" + (f" (over the first {horizon:g} s)" if horizon < duration - 1e-9
                                                   else "")
    else:
        bias_words = f"no trajectory bias ({no_bias or 'no fixed-step configuration resolved'})"
    accel_words = (f"an acceleration error >= {accel:.0e}" if accel is not None else
                   "no acceleration error (not probed)")
    return {"accel_rel": accel, "bias_m": bias, "bias_horizon_s": horizon,
            "words": f"would have caught {accel_words} and {bias_words}"}


def _verdict(c: dict, mine: list[dict], notes: list[str], tests: list[tuple[str, dict]], duration: float,
             untested: tuple[str, str, str] | None = None, judged: set[str] = frozenset()) -> dict:
    """One engine's verdict, line and power.  ``untested``: (verdict, line, why no bias) when the reference's
    motion tested nothing (vacuous, or the references disagree); a conformance mismatch fails regardless.  A
    failed run fails the verdict unless it is one of the ``judged`` runs, whose limit test's outcome counts."""
    if c["status"] != "ok":
        word = c["status"] if c["status"] == "unsupported" else "fail"
        return {"verdict": word, "line": c.get("reason") or "",
                "power": power_of(c, [], duration, "the engine was not run" if word == "unsupported" else
                                  "the conformance did not finish")}
    head = describe(c)
    if not c["passed"]:
        return {"verdict": "fail", "line": head, "power": power_of(c, tests, duration)}
    if untested:
        power = power_of(c, tests, duration, untested[2])
        return {"verdict": untested[0], "line": f"{power['words']}; {untested[1]}", "power": power}
    power = power_of(c, tests, duration)
    outcomes = {o for o, _ in tests}
    failed = any(r["status"] == "failed" and r["id"] not in judged for r in mine) or "fail" in outcomes
    extra = notes + [f"{r['id']} {r['status']}: {r['reason']}" for r in mine
                     if r["status"] != "ok" and r["id"] not in judged]
    verdict = "fail" if failed else "inconclusive" if "inconclusive" in outcomes else "pass"
    return {"verdict": verdict, "line": "; ".join([power["words"], head] + extra), "power": power}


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
    plan = plan_for(engine_names, configs)
    names, tasks = conformance_tasks(sc.model, plan)
    res = run_tasks(tasks + [(reference_run, (sc, sc.duration, "full-tight"))], workers=workers, timeout=timeout,
                    labels=[f"{e} conformance" for e in names] + ["reference-full at 1e-13 (the floor)"])
    conformance = conformance_results(names, res[:-1])
    if isinstance(res[-1], TaskFailure):
        raise ReferenceFailed(f"the 10x tighter reference-full failed ({res[-1].reason}); the reference's floor "
                              f"cannot be measured, so no engine can be judged")
    summary = execute(sc, references, plan, out, command, workers=workers, render=False, fixed_base=fixed_base,
                      timeout=timeout, conformance=conformance)
    # Every run is in the folder and its summary says complete: a Ctrl-C from here until the verdicts are
    # written would swap in a complete folder without them, so the signals wait (well under a second).
    with signals_held():
        summary["reference_floor"] = measured_floor(Path(out), summary, res[-1][0])
        # the floor's run is in no table: its process's kernel load (a first run's compile, often) is said here
        summary["reference_floor"]["kernel_load_s"] = res[-1][0].kernel_load_s
        # the robot file's format, what its import stripped (notes) and what the opt-ins changed
        summary["import"] = {**sc.params.get("import", {}), "changes": list(sc.params.get("changes", []))}
        if isinstance(sc.params.get("base"), dict):    # kind, from the file or an option, gravity and its source
            summary["base"] = sc.params["base"]
        assess(summary, conformance, _stored(Path(out), len(summary["model"]["bodies"])))
        results.write_json(Path(out) / "summary.json", summary)
    render_report(out)
    return summary
