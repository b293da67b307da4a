"""Metric definitions of docs/design.md: scales, conservation drifts, trajectory agreement, and the
registry of every metric and per-sample quantity (:data:`METRICS`, :data:`SERIES`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from redham.reduction import lie


def scales(energy0: float, kinetic: np.ndarray, total_mass: float, I_C: np.ndarray) -> dict:
    """S_E = max(|H(0)|, max T_ref); S_P = sqrt(2 m_tot T_max); S_L = S_P rho, rho = sqrt(tr I_C / (2 m_tot))."""
    T_max = float(np.max(kinetic))
    S_E = max(abs(float(energy0)), T_max)
    S_P = float(np.sqrt(2 * total_mass * T_max))
    rho = float(np.sqrt(np.trace(I_C) / (2 * total_mass)))
    return {"energy": S_E, "linear_momentum": S_P, "angular_momentum": S_P * rho}


def drift_series(energy: np.ndarray, momentum: np.ndarray, sc: dict) -> dict[str, np.ndarray]:
    """Per-sample relative errors: |H(t) - H(0)| / S_E, |P(t) - P(0)| / S_P, |L(t) - L(0)| / S_L.

    Only the conserved components count (``sc["conserved"]``: the generators of
    the first-joint symmetry paired with the spatial momentum, e.g. all six for
    a free base, (Px, Py, Lz) for a planar one); with none conserved (a fixed
    base, nonholonomic constraints) the momentum drifts are absent.  A zero scale (a system at rest
    with no potential energy) makes a relative drift meaningless: it is absent, not 0/0.
    """
    out = {"energy_error_rel": np.abs(energy - energy[0]) / sc["energy"]} if sc["energy"] > 0 else {}
    cons = sc.get("conserved", {"linear": np.eye(6)[:3].tolist(), "angular": np.eye(6)[3:].tolist()})
    for key, scale, name in (("linear", sc["linear_momentum"], "momentum_linear_error_rel"),
                             ("angular", sc["angular_momentum"], "momentum_angular_error_rel")):
        if cons.get(key) and scale > 0:
            P = momentum @ np.asarray(cons[key]).T
            out[name] = np.linalg.norm(P - P[0], axis=1) / scale
    return out


def native_series(native_energy, native_momentum, energy, sc: dict) -> dict[str, np.ndarray]:
    """The drifts of the engine's own energy and momentum (where its API has them), as drift_series."""
    out = {}
    if native_energy is not None and sc["energy"] > 0:
        out["native_energy_error_rel"] = np.abs(native_energy - native_energy[0]) / sc["energy"]
    if native_momentum is not None:
        nat = drift_series(native_energy if native_energy is not None else energy, native_momentum, sc)
        out.update({"native_" + k: v for k, v in nat.items() if k != "energy_error_rel"})
    return out


def trajectory_errors(com: np.ndarray, quat: np.ndarray, com_ref: np.ndarray, quat_ref: np.ndarray):
    """Per-sample max over bodies of the COM error (m) and the orientation error (rad).

    The orientation error is the angle of R_ref^T R, ``2 atan2(|v|, |w|)`` of the
    relative quaternion (an arccos form cannot resolve below ~1.5e-8 rad).
    """
    com_err = np.linalg.norm(com - com_ref, axis=-1).max(axis=-1)
    R = lie.quaternion_to_rotation(quat)
    Rr = lie.quaternion_to_rotation(quat_ref)
    rel = np.swapaxes(Rr, -1, -2) @ R
    ang = lie.rotation_angle(rel).max(axis=-1)
    return com_err, ang


# --------------------------------------------------------------------------- the registry
#
# Every metric and per-sample quantity redham reports is declared once here.  The runner computes
# each metric that summarises a series from that series; the run table, the badges, the axes of
# the report, `redham compare` and the terminal printouts read their names, units, formats and
# directions from these entries.  A new metric of an existing series is one entry.


@dataclass(frozen=True)
class Series:
    """A per-sample quantity: a column of timeseries.parquet."""

    column: str
    axis: str                 # the axis title, with its units
    log: bool = True          # spans decades: a log axis


@dataclass(frozen=True)
class Metric:
    """A per-run figure: a key of ``summary.json`` ``runs[].metrics``."""

    key: str
    label: str                # a readable name with its unit: badges, axes, compare, printouts
    group: str                # the run table's column group
    header: str               # the run table's (short) column header
    unit: str
    series: str | None = None     # the per-sample column this metric summarises ...
    reduce: str | None = None     # ... as its "max", "absmax" (of a signed series) or "final" value (the runner computes it)
    better: str | None = "lower"  # "lower", "higher", or None: not judged (timings, designed values)
    timing: bool = False          # machine-dependent: shown by compare, never judged
    order_one: bool = False       # an O(1) figure: 3 significant digits instead of e-notation
    core: bool = False            # a run-table column even when no run has a value ("not measured")
    printed: str | None = None    # its column header in the terminal summary, if it has one


SERIES: dict[str, Series] = {s.column: s for s in (
    Series("energy_error_rel", "|H(t) − H(0)| / S_E"),
    Series("momentum_linear_error_rel", "|P(t) − P(0)| / S_P"),
    Series("momentum_angular_error_rel", "|L_O(t) − L_O(0)| / S_L"),
    Series("com_error_m", "COM error vs reference, max over bodies (m)"),
    Series("orientation_error_rad", "orientation error vs reference, max over bodies (rad)"),
    Series("native_energy_error_rel", "|H(t) − H(0)| / S_E"),
    Series("native_momentum_linear_error_rel", "|P(t) − P(0)| / S_P"),
    Series("native_momentum_angular_error_rel", "|L_O(t) − L_O(0)| / S_L"),
    Series("constraint_violation", "constraint residual |A(q) q̇| (m/s)"),
    # a free base standing in for the reference's planar one (engines/free_base.py): its departure from the plane
    Series("base_height_m", "|base height z| off the plane (m)"),
    Series("base_roll_rad", "|base roll| (rad)"),
    Series("base_pitch_rad", "|base pitch| (rad)"),
    Series("tracking_error", "tracking error (m; a radian counts as L m)"),
    Series("lyapunov", "Lyapunov function V_L"),
    Series("dissipation", "∫₀ᵗ v_eᵀ K_D v_e dt", log=False),
)}

METRICS: dict[str, Metric] = {m.key: m for m in (
    Metric("energy_drift_rel", "energy drift |H − H(0)| / S_E", "max drift (relative)", "energy", "/ S_E",
           series="energy_error_rel", reduce="max", core=True, printed="energy"),
    Metric("momentum_linear_drift_rel", "linear momentum drift / S_P", "max drift (relative)", "linear", "/ S_P",
           series="momentum_linear_error_rel", reduce="max", core=True, printed="lin mom"),
    Metric("momentum_angular_drift_rel", "angular momentum drift / S_L", "max drift (relative)", "angular",
           "/ S_L", series="momentum_angular_error_rel", reduce="max", core=True, printed="ang mom"),
    Metric("native_energy_drift_rel", "engine-native energy drift / S_E", "engine-native drift", "energy",
           "/ S_E", series="native_energy_error_rel", reduce="max"),
    Metric("com_error_max_m", "COM error vs reference (m)", "max error vs reference", "COM", "m",
           series="com_error_m", reduce="max", core=True, printed="COM err (m)"),
    Metric("orientation_error_max_rad", "orientation error vs reference (rad)", "max error vs reference",
           "orient.", "rad", series="orientation_error_rad", reduce="max", core=True, printed="orient (rad)"),
    Metric("constraint_violation_max", "slip / constraint violation (m/s)", "constraints", "violation max",
           "m/s", series="constraint_violation", reduce="max"),
    Metric("base_height_departure_max_m", "base height departure from the plane (m)", "departure from the plane",
           "height", "m", series="base_height_m", reduce="absmax"),
    Metric("base_roll_max_rad", "base roll departure (rad)", "departure from the plane", "roll", "rad",
           series="base_roll_rad", reduce="absmax"),
    Metric("base_pitch_max_rad", "base pitch departure (rad)", "departure from the plane", "pitch", "rad",
           series="base_pitch_rad", reduce="absmax"),
    Metric("tracking_error_final", "final tracking error (m)", "tracking", "error final", "m",
           series="tracking_error", reduce="final"),
    Metric("tracking_decay_rate", "fitted decay rate (1/s)", "tracking", "decay rate fitted", "1/s",
           better="higher", order_one=True),
    Metric("tracking_decay_rate_designed", "designed decay rate (1/s)", "tracking", "designed", "1/s",
           better=None, order_one=True),
    Metric("wall_time_s", "wall time, engine stepping (s)", "cost", "wall time", "s", better=None, timing=True, order_one=True,
           core=True),
    Metric("harness_time_s", "redham's own time in the loop (s)", "cost", "harness time", "s", better=None, timing=True,
           order_one=True, core=True),
    Metric("realtime_factor", "realtime factor (sim s / wall s)", "cost", "realtime factor", "sim s / wall s",
           better=None, timing=True, order_one=True, core=True, printed="RTF"),
    Metric("kernel_load_s", "compiled kernels' load, before the clock (s)", "cost", "kernel load", "s",
           better=None, timing=True, order_one=True),
)}


#: summary.json's ``timing``: what an engine run's timings hold (docs/design.md, "The timed region").
TIMING = {
    "wall_time_s": "engines: the engine's stepping only, the timed region: per sample interval (in closed loops "
                   "per control period, the input held) one Simulation.advance call that hands the interval to "
                   "the engine (a native multi-step call where it has one: MuJoCo mj_step(m, d, n), Drake one "
                   "AdvanceTo; otherwise a tight loop of its step call), re-applying the input per step only where "
                   "the engine clears it or its engine image changes with the state; references: their whole "
                   "integration and reconstruction, the compiled kernels already loaded (kernel_load_s)",
    "harness_time_s": "engines: redham's own time in the sampling loop, outside the timed region: setting the "
                      "initial state, reading and normalising the state, link poses, COMs, the reference's and "
                      "the engine's energy and momentum, finiteness checks, and in closed loops the controller "
                      "(open loop, the engine's raw state is recorded during the run and decoded after it)",
    "realtime_factor": "simulated seconds per second of wall_time_s",
    "kernel_load_s": "the reference's compiled kernels (numba) compiled, on a first run after installing, or "
                     "loaded from numba's on-disk cache in the run's worker process before the run's clock "
                     "starts, so in neither wall_time_s nor harness_time_s; 0 where an earlier run in the same "
                     "process had loaded them (validate: the floor's 10x tighter run, in no table, gives its "
                     "process's as reference_floor.kernel_load_s)",
}


def metric_label(key: str) -> str:
    """A metric's readable name (its key, spaced, for one the registry does not know)."""
    m = METRICS.get(key)
    return m.label if m else key.replace("_", " ")


#: How a metric summarises its series (``Metric.reduce``).
REDUCERS = {"max": np.max, "absmax": lambda y: np.max(np.abs(y)), "final": lambda y: y[-1]}


def series_metrics(series: dict[str, np.ndarray]) -> dict[str, float]:
    """Every registered metric that summarises a per-sample quantity present in ``series``."""
    out = {}
    for m in METRICS.values():
        y = series.get(m.series) if m.series else None
        if isinstance(y, np.ndarray) and y.size:
            out[m.key] = float(REDUCERS[m.reduce](y))
    return out
