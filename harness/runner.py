"""Runs: one (scenario, engine, integrator, step, duration), its samples and its metrics."""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from reduction.integrate import Trajectory, sample_times, simulate_full
from reduction.model import composite_inertias, kinematics, metric
from scenarios import Scenario

from . import metrics

REFERENCE_ENGINES = ("reference-reduced", "reference-full")


@dataclass
class RunOutput:
    """What one run produced, in engine-neutral form (DESIGN.md), before metrics."""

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
    wall_time_s: float | None = None
    series: dict = field(default_factory=dict)   # further per-sample quantities (slip, tracking, ...)


def redham_version() -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("redham")
    except PackageNotFoundError:
        return "0+unknown"


def _from_trajectory(run_id: str, engine: str, integrator: str, tr: Trajectory, wall: float) -> RunOutput:
    return RunOutput(run_id, engine, redham_version(), integrator, None, t=tr.t, com=tr.com, quat=tr.quat,
                     energy=tr.energy, momentum=tr.momentum, wall_time_s=wall,
                     series={"recharts": len(tr.recharts)})


def run_reference_full(sc: Scenario, duration: float | None = None) -> tuple[RunOutput, Trajectory]:
    T = sc.duration if duration is None else duration
    t0 = time.perf_counter()
    tr = simulate_full(sc.model, sc.q0, sc.v0, T, sc.sample_dt)
    return _from_trajectory("reference-full", "reference-full", "dop853", tr, time.perf_counter() - t0), tr


def scenario_scales(sc: Scenario, tr: Trajectory) -> dict:
    """DESIGN.md scales from the reference trajectory."""
    kinetic = np.array([0.5 * v @ metric(sc.model, q, c) @ v for q, v, c in zip(tr.q, tr.v, tr.centers)])
    kin0 = kinematics(sc.model, sc.q0)
    Ic = composite_inertias(sc.model, kin0)[0] if sc.model.parent[0] == -1 else None
    m = sc.model.total_mass
    # rotational inertia of the whole system about its COM at t = 0
    mc = sc.model.masses @ kin0.g[:, :3, 3]
    c = mc / m
    I_O = np.einsum("iab->ab", kin0.I_s)[3:, 3:]
    I_C = I_O - m * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
    return metrics.scales(tr.energy[0], kinetic, m, I_C)


def run_metrics(run: RunOutput, truth: RunOutput, sc_scales: dict) -> dict:
    """The metrics of DESIGN.md for one run against the truth (a metric that does not apply is None)."""
    if run.status != "ok":
        return {}
    d = metrics.drift_series(run.energy, run.momentum, sc_scales)
    out = {"energy_drift_rel": float(d["energy_error_rel"].max()),
           "momentum_linear_drift_rel": float(d["momentum_linear_error_rel"].max()),
           "momentum_angular_drift_rel": float(d["momentum_angular_error_rel"].max()),
           "com_error_max_m": None, "orientation_error_max_rad": None,
           "wall_time_s": run.wall_time_s,
           "realtime_factor": (float(run.t[-1] / run.wall_time_s) if run.wall_time_s else None)}
    if truth is not None and truth is not run:
        ce, oe = metrics.trajectory_errors(run.com, run.quat, truth.com, truth.quat)
        out["com_error_max_m"] = float(ce.max())
        out["orientation_error_max_rad"] = float(oe.max())
        run.series["com_error_m"], run.series["orientation_error_rad"] = ce, oe
    run.series.update(d)
    return out
