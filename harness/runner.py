"""Runs: one (scenario, engine, integrator, step, duration), its samples and its metrics."""
from __future__ import annotations

import os
import platform
import shutil
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from redham.engines.base import ENGINE_MODULES, EngineBroken, EngineUnavailable, Unsupported, get_engine
from redham.reduction import kernels
from redham.reduction.chaplygin import simulate_chaplygin
from redham.reduction.constrained import simulate_constrained
from redham.reduction.integrate import Trajectory, sample_times, simulate_full
from redham.reduction.model import kinematics, metric
from redham.reduction.reduced import simulate_reduced
from redham.reduction.symmetry import check_gravity_invariant, first_joint_algebra
from redham.scenarios import Scenario
from redham.version import __version__

from . import metrics, results
from .budgets import budget_for, budget_provenance, budget_version_note, within
from .engine_loop import EngineFault, sample_engine, sample_engine_batch


@dataclass
class RunOutput:
    """What one run produced, in engine-neutral form (docs/design.md), before metrics."""

    id: str
    engine: str
    engine_version: str
    integrator: str | None
    dt: float | None
    status: str = "ok"                       # ok | unsupported | failed
    reason: str | None = None
    t: np.ndarray | None = None
    com: np.ndarray | None = None            # (S, N, 3)
    quat: np.ndarray | None = None           # (S, N, 4)
    energy: np.ndarray | None = None         # reference-computed from the normalised state
    momentum: np.ndarray | None = None       # (S, 6) reference-computed
    native_energy: np.ndarray | None = None
    native_momentum: np.ndarray | None = None
    wall_time_s: float | None = None         # engines: their stepping only; references: the whole integration
    harness_time_s: float | None = None      # engines: redham's own time in the sampling loop
    kernel_load_s: float | None = None       # the compiled kernels' compile or cache load, before the clock
    series: dict = field(default_factory=dict)   # further per-sample quantities (slip, tracking, ...)


def redham_version() -> str:
    return __version__


def load_kernels() -> float:
    """The reference's compiled kernels loaded in this process before a run's clock starts, compiled first
    where numba's cache lacks them (saying so on stderr: a first run after installing); the seconds it
    took, 0 where this process had loaded them already (:func:`redham.reduction.kernels.load_kernels`)."""
    return kernels.load_kernels(lambda s: print(f"redham: compiling the reference's kernels, once per install: "
                                                 f"~{s:.0f} s", file=sys.stderr, flush=True))


def _from_trajectory(run_id: str, engine: str, integrator: str, tr: Trajectory, wall: float,
                     load: float) -> RunOutput:
    return RunOutput(run_id, engine, redham_version(), integrator, None, t=tr.t, com=tr.com, quat=tr.quat,
                     energy=tr.energy, momentum=tr.momentum, wall_time_s=wall, kernel_load_s=load,
                     series={"recharts": len(tr.recharts)})


def scenario_constraint(sc: Scenario):
    """The nonholonomic constraint forms of a scenario, or None for a holonomic one."""
    return None if sc.constraints is None else sc.constraints(D=sc.model.D)


def _with_violation(out: RunOutput, tr) -> RunOutput:
    viol = getattr(tr, "violation", None)
    if viol is not None:
        out.series["constraint_violation"] = np.asarray(viol)
    return out


def run_reference_full(sc: Scenario, duration: float | None = None) -> tuple[RunOutput, Trajectory]:
    """Full-order Hamilton's equations 001 (2.8), or with multipliers 002 (3.14) for a nonholonomic scenario."""
    T = sc.duration if duration is None else duration
    load = load_kernels()
    t0 = time.perf_counter()
    constraint = scenario_constraint(sc)
    if constraint is None:
        tr = simulate_full(sc.model, sc.q0, sc.v0, T, sc.sample_dt)
    else:
        tr = simulate_constrained(sc.model, constraint, sc.q0, sc.v0, T, sc.sample_dt)
    out = _from_trajectory("reference-full", "reference-full", "dop853", tr, time.perf_counter() - t0, load)
    return _with_violation(out, tr), tr


def scenario_scales(sc: Scenario, tr: Trajectory) -> dict:
    """docs/design.md scales from the reference trajectory."""
    kinetic = np.array([0.5 * v @ metric(sc.model, q, c) @ v for q, v, c in zip(tr.q, tr.v, tr.centers)])
    kin0 = kinematics(sc.model, sc.q0)
    m = sc.model.total_mass
    # rotational inertia of the whole system about its COM at t = 0
    mc = sc.model.masses @ kin0.g[:, :3, 3]
    c = mc / m
    I_O = np.einsum("iab->ab", kin0.I_s)[3:, 3:]
    I_C = I_O - m * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
    out = metrics.scales(tr.energy[0], kinetic, m, I_C)
    out["conserved"] = conserved_momentum(sc)
    return out


def conserved_momentum(sc: Scenario) -> dict:
    """The momentum components conserved by the first-joint symmetry (generators of Lie(Q_1), world
    frame, as 6-vectors to pair with the spatial momentum), split into pure translations and the rest."""
    if scenario_constraint(sc) is not None:
        return {"linear": [], "angular": []}
    try:
        b = first_joint_algebra(sc.model)
        check_gravity_invariant(sc.model, b)
    except ValueError:
        return {"linear": [], "angular": []}
    lin = [c for c in b.T if not np.any(c[3:])]
    ang = [c for c in b.T if np.any(c[3:])]
    return {"linear": [c.tolist() for c in lin], "angular": [c.tolist() for c in ang]}


def run_metrics(run: RunOutput, truth: RunOutput, sc_scales: dict) -> dict:
    """The metrics of docs/design.md for one run against the truth (a metric that does not apply is None).

    The per-sample quantities go into ``run.series`` (timeseries.parquet); every registered metric
    that summarises one of them is computed from it (:data:`redham.harness.metrics.METRICS`).
    """
    if run.status != "ok":
        return {}
    run.series.update(metrics.drift_series(run.energy, run.momentum, sc_scales))
    run.series.update(metrics.native_series(run.native_energy, run.native_momentum, run.energy, sc_scales))
    if truth is not None and truth is not run:
        run.series["com_error_m"], run.series["orientation_error_rad"] = metrics.trajectory_errors(
            run.com, run.quat, truth.com, truth.quat)
    out = {k: None for k, m in metrics.METRICS.items() if m.core}
    out.update(metrics.series_metrics(run.series))
    out["wall_time_s"] = run.wall_time_s
    out["harness_time_s"] = run.harness_time_s
    out["kernel_load_s"] = run.kernel_load_s
    out["realtime_factor"] = float(run.t[-1] / run.wall_time_s) if run.wall_time_s else None
    return out


def run_reference_reduced(sc: Scenario, duration: float | None = None):
    """The reduced reference, or an ``unsupported`` run with the reason (e.g. a fixed base)."""
    T = sc.duration if duration is None else duration
    load = load_kernels()
    t0 = time.perf_counter()
    constraint = scenario_constraint(sc)
    try:
        if constraint is None:
            tr, system, extra = simulate_reduced(sc.model, sc.q0, sc.v0, T, sc.sample_dt)
        else:                                   # Chaplygin reduction (paper 002 Thm 2)
            tr, system, extra = simulate_chaplygin(sc.model, constraint, sc.q0, sc.v0, T, sc.sample_dt)
    except ValueError as e:
        return RunOutput("reference-reduced", "reference-reduced", redham_version(), "dop853", None,
                         status="unsupported", reason=str(e)), None, None
    out = _from_trajectory("reference-reduced", "reference-reduced", "dop853", tr, time.perf_counter() - t0, load)
    out.series["H_reduced"] = extra["H_reduced"]
    return _with_violation(out, tr), tr, system


def run_id(engine: str, integrator: str | None, dt: float | None) -> str:
    return engine if integrator is None or engine.startswith("reference") else f"{engine}-{integrator}-{dt:g}"


@dataclass
class EngineStart:
    """An engine run's simulation and what its loop needs (:func:`start_engine_run`)."""

    sim: object
    base: dict                   # id, engine, engine_version, integrator, dt: the RunOutput fields
    constraint: object | None    # the scenario's rolling-constraint forms (slip is measured on them)
    contact: dict | None         # the wheel-ground contact the adapter was built with

    def close(self) -> None:
        """Release the engine; a failure to close must not replace the run's own outcome."""
        try:
            self.sim.close()
        except Exception:
            pass

    def attach_slip(self, out: "RunOutput", slip: np.ndarray | None,
                    departure: np.ndarray | None = None) -> "RunOutput":
        """Per-wheel slip columns (omega_a(qdot) from the engine's state), their max as
        ``constraint_violation``, the base's departure columns (height, roll, pitch off the
        reference's plane) where the engine's base is free, and the contact model's description
        as the run's reason."""
        if slip is not None:
            for col, a in (self.contact or {}).get("slip_series", {}).items():
                out.series[col] = slip[:, a]
            out.series["constraint_violation"] = np.abs(slip).max(axis=1)
            out.reason = self.sim.contact_note
        if departure is not None:
            for col, a in (self.contact or {}).get("departure_series", {}).items():
                out.series[col] = departure[:, a]
        return out


def start_engine_run(sc: Scenario, engine: str, integrator: str, dt: float,
                     periods: tuple[tuple[str, float], ...] = ()) -> EngineStart | RunOutput:
    """Build one engine run's simulation, or the RunOutput that ends it before it starts.

    Ends it as ``unsupported`` (engine not installed, a nonholonomic scenario on an adapter
    without a contact model, a joint the engine cannot represent) or ``failed`` (a step that does
    not divide the sample interval or one of ``periods``, given as (name, seconds)).
    """
    rid = run_id(engine, integrator, dt)
    try:
        adapter = get_engine(engine)
    except EngineUnavailable as e:         # EngineBroken (installed, the adapter failed to load) fails the run
        return RunOutput(rid, engine, "unavailable", integrator, dt,
                         status="failed" if isinstance(e, EngineBroken) else "unsupported", reason=str(e))
    base = dict(id=rid, engine=engine, engine_version=adapter.version(), integrator=integrator, dt=dt)
    for name, period in (("the sample interval", sc.sample_dt), *periods):
        n = int(round(period / dt))
        if n < 1 or abs(n * dt - period) > 1e-9 * period:
            return RunOutput(**base, status="failed", reason=f"step {dt:g} s does not divide {name} {period:g} s")
    constraint = scenario_constraint(sc)
    contact = None
    if constraint is not None:             # engines have no ideal rolling constraint: wheels on a ground plane
        why = adapter.contact_support(integrator) if sc.contact is not None else "the scenario describes no contact"
        if why:
            return RunOutput(**base, status="unsupported", reason=why)
        contact = sc.contact()
    try:
        sim = adapter.build(sc.model, integrator, dt, contact=contact)
    except Unsupported as e:
        return RunOutput(**base, status="unsupported", reason=str(e))
    return EngineStart(sim, base, constraint, contact)


def engine_run(sc: Scenario, engine: str, integrator: str, dt: float, duration: float) -> RunOutput:
    """One engine run from the scenario's initial state, sampled on the scenario's grid.

    Meant to execute inside a worker process (:mod:`redham.harness.parallel`): an
    engine exception, a NaN or an unrepresentable joint becomes the run's
    status and reason.  Energy and momentum are computed twice, by the
    reference from the engine's normalised state and natively by the engine
    (:func:`redham.harness.engine_loop.sample_engine`).
    """
    start = start_engine_run(sc, engine, integrator, dt)
    if isinstance(start, RunOutput):
        return start
    load = load_kernels()          # the reference's energy of each sample is a compiled kernel's (harness time)
    try:
        smp = sample_engine(start.sim, sc, sample_times(duration, sc.sample_dt), dt, start.constraint)
    except EngineFault as e:
        return RunOutput(**start.base, status="failed", reason=str(e))
    finally:
        start.close()
    return start.attach_slip(RunOutput(**start.base, t=smp.t, com=smp.com, quat=smp.quat, energy=smp.energy,
                                       momentum=smp.momentum, native_energy=smp.native_energy,
                                       native_momentum=smp.native_momentum, wall_time_s=smp.wall_time_s,
                                       harness_time_s=smp.harness_time_s, kernel_load_s=load), smp.slip,
                             smp.departure)


def engine_run_batch(scs: list[Scenario], engine: str, integrator: str, dt: float, duration: float,
                     ids: list[str]) -> list[RunOutput]:
    """One engine run per scenario of ``scs`` (one model, several initial states), run ids ``ids``.

    A simulation with ``batch(n)`` (engines/mujoco_warp.py) steps them all in one batched simulation
    (:func:`redham.harness.engine_loop.sample_engine_batch`); any other loops over them with
    :func:`engine_run`.  Open loop only (no contact, no control)."""
    start = start_engine_run(scs[0], engine, integrator, dt)
    if isinstance(start, RunOutput):
        return [replace(start, id=i) for i in ids]
    if not hasattr(start.sim, "batch"):
        start.close()
        return [replace(engine_run(sc, engine, integrator, dt, duration), id=i) for sc, i in zip(scs, ids)]
    batch = start.sim.batch(len(scs))
    try:
        got = sample_engine_batch(batch, scs, sample_times(duration, scs[0].sample_dt), dt)
    finally:
        batch.close()
    runs = []
    for smp, i in zip(got, ids):
        base = {**start.base, "id": i}
        if isinstance(smp, EngineFault):
            runs.append(RunOutput(**base, status="failed", reason=str(smp)))
            continue
        runs.append(RunOutput(**base, t=smp.t, com=smp.com, quat=smp.quat, energy=smp.energy,
                              momentum=smp.momentum, native_energy=smp.native_energy,
                              native_momentum=smp.native_momentum, wall_time_s=smp.wall_time_s,
                              harness_time_s=smp.harness_time_s))
    return runs


# --------------------------------------------------------------------------- a whole scenario

def _timeseries(run: RunOutput):
    cols = {"run": run.id, "t": run.t}
    for k, v in run.series.items():
        if isinstance(v, np.ndarray) and v.shape == run.t.shape:
            cols[k] = v
    return pd.DataFrame(cols)


def model_summary(model) -> dict:
    """summary.json's ``model`` section: degrees of freedom, gravity (m/s^2, world), body names,
    joints with type and dof."""
    return {"dof": model.D, "gravity": np.asarray(model.gravity, float).tolist(),
            "bodies": [b.name for b in model.bodies],
            "joints": [{"name": j.name, "type": j.type.name, "dof": j.type.dof} for j in model.joints]}


def summary_entry(sc: Scenario, run: RunOutput, metrics_: dict, duration: float) -> dict:
    budget = (budget_for(sc.name, run.engine, run.integrator, run.dt, duration, metrics_.get("control_dt_s"))
              if run.status == "ok" else None)
    return {"id": run.id, "scenario": sc.name, "engine": run.engine, "engine_version": run.engine_version,
            "integrator": run.integrator, "dt": run.dt, "budget": budget,
            "budget_source": budget_provenance(sc.name, run.engine, run.integrator) if budget else None,
            "budget_note": budget_version_note(sc.name, run.engine, run.integrator, run.engine_version)
            if budget else None,
            "within_budget": within(budget, metrics_) if run.status == "ok" else None,
            "status": run.status, "reason": run.reason, "metrics": metrics_}


def fixed_base_reduced() -> RunOutput:
    """``reference-reduced`` on a fixed base: unsupported, with the reason (reference-full is the truth)."""
    return RunOutput("reference-reduced", "reference-reduced", redham_version(), "dop853", None,
                     status="unsupported",
                     reason="a fixed base has no first-joint symmetry (docs/design.md); reference-full is the truth")


def summary_document(scenario: str, command: str, description: str, runs: list[dict], expected: list[str],
                     engines: list[str], missing: list[str] | None = None, **sections) -> dict:
    """summary.json (docs/design.md §6.1), the one builder of it for run, validate and sweep.

    ``expected`` lists the ids of every planned run: ``complete`` is true only when each has an
    entry, and ``missing_runs`` names those that have none (an interrupted or crashed run), unless
    the caller knows better (``missing``: a sweep's runs without a stored result).
    ``engines`` (the engines planned, references aside) are the ones whose versions and joint
    support are recorded.  ``sections`` are the scenario's (duration, sample_dt, model, initial_state, momentum, scales,
    control, ...), in the order given.
    """
    if missing is None:
        have = {r["id"] for r in runs}
        missing = [e for e in expected if e not in have]
    return {"redham_version": redham_version(), "scenario": scenario, "command": command,
            "description": description, "complete": not missing, "expected_runs": list(expected),
            "missing_runs": missing, **sections, "versions": versions(engines), "machine": machine(),
            "joint_support": joint_support_matrix(engines), "timing": dict(metrics.TIMING), "runs": runs}


def initial_state(sc: Scenario) -> dict:
    """summary.json's ``initial_state``: the state every run starts from, in the reference's charts, and
    where a robot's scenario records it, how it was chosen (``seed``, ``how``, ``kinetic_energy_J``, ...)."""
    return {"q": np.asarray(sc.q0, float), "v": np.asarray(sc.v0, float),
            "coordinates": list(sc.model.coordinate_names), **sc.params.get("initial_state", {})}


PARTS = ".parts"      # a result folder's per-run tables while its runs finish (:func:`write_run_tables`)


def write_run_tables(out, k: int, run: RunOutput, sc: Scenario) -> None:
    """Write the trajectory and time-series rows of the ``k``-th planned run, if ok, once, into
    ``out/.parts``; :func:`write_result_folder` joins them."""
    if run.status != "ok":
        return
    bodies = [b.name for b in sc.model.bodies]
    results.write_parquet(Path(out) / PARTS / f"{k:05d}.traj.parquet",
                          results.trajectory_frame(run.id, run.t, bodies, run.com, run.quat))
    results.write_parquet(Path(out) / PARTS / f"{k:05d}.ts.parquet", _timeseries(run))


def write_result_folder(out, summary: dict, parts: list[int], sc: Scenario) -> dict:
    """Write trajectories.parquet and timeseries.parquet, joined from the tables of the runs ``parts``
    (their plan positions, in order) that :func:`write_run_tables` wrote, then summary.json, each
    atomically; returns the summary."""
    out = Path(out)
    have = [k for k in parts if all((out / PARTS / f"{k:05d}.{t}.parquet").exists() for t in ("traj", "ts"))]
    N = len(sc.model.bodies)
    # before the first ok run (e.g. an unsupported reference written first) the tables are empty, with columns
    traj = [pd.read_parquet(out / PARTS / f"{k:05d}.traj.parquet") for k in have] or [
        results.trajectory_frame("", np.empty(0), [b.name for b in sc.model.bodies], np.empty((0, N, 3)),
                                 np.empty((0, N, 4)))]
    ts = [pd.read_parquet(out / PARTS / f"{k:05d}.ts.parquet") for k in have] or [
        pd.DataFrame({"run": pd.Series(dtype=str), "t": pd.Series(dtype=float)})]
    results.write_parquet(out / "trajectories.parquet", pd.concat(traj, ignore_index=True))
    results.write_parquet(out / "timeseries.parquet", pd.concat(ts, ignore_index=True))
    results.write_json(out / "summary.json", summary)
    return summary


def drop_run_tables(out) -> None:
    """Remove the per-run tables once the folder's files are joined from them."""
    shutil.rmtree(Path(out) / PARTS, ignore_errors=True)


def versions(engines=None) -> dict:
    """redham's version and each engine's (all registered ones, or those named): an engine is imported
    only when it is named, so a reference-only run loads none."""
    out = {"redham": redham_version()}
    for name in sorted(ENGINE_MODULES if engines is None else engines):
        try:
            out[name] = get_engine(name).version()
        except EngineUnavailable as e:
            out[name] = f"unavailable ({e})"
    return out


def joint_support_matrix(engines=None) -> dict:
    """How each engine (all registered ones, or those named) represents every joint type."""
    out = {}
    for name in sorted(ENGINE_MODULES if engines is None else engines):
        try:
            sup = get_engine(name).joint_support()
        except EngineUnavailable as e:
            out[name] = {"unavailable": str(e)}
            continue
        out[name] = {jt: (s.mode if not s.detail else f"{s.mode}: {s.detail}") for jt, s in sup.items()}
    return out


def machine() -> dict:
    return {"platform": platform.platform(), "cpu": platform.processor() or platform.machine(),
            "python": platform.python_version(), "cores": os.cpu_count()}
