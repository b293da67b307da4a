"""Closed-loop runs of controlled scenarios (paper 002 Theorem 3): the reference loops and the engines' sampled loop.

* ``reference-reduced``: the reduced equations with the control evaluated continuously inside the
  right-hand side (:func:`redham.reduction.control_sim.simulate_tracking`), reconstructed.
* ``reference-full``: the full-order equations 001 (2.8) / 002 (3.14) with ``tau = U u``, the controller
  reading the full state through the reduction map (:func:`redham.reduction.control_sim.simulate_tracking_full`).
* an engine (:func:`closed_loop_run`): a fixed control rate with zero-order hold -- engine state
  -> ``get_state`` -> reduced state (:meth:`plant.reduce`, at the scenario's momentum) -> control
  -> generalised forces ``U u`` -> ``advance(control_dt / dt, tau)``, the whole period in one call.  The controller
  sees only what the adapter reads; the desired trajectory is the reference motion integrated by
  the reference (dense output), sampled at the control instants.

Definitions (summary.json metrics and timeseries columns):

* ``tracking_error``: ``|r - gamma|`` (m) for a position output; for an output with an SE(3) or
  SO(3) factor ``sqrt(2 E_r)`` with E_r of 002 (4.22) under the report metric ``diag(1, 1, 1, L^2,
  L^2, L^2)`` (L = the setup's ``report_length``, 1 m), i.e. ``sqrt(|rho|^2 + L^2 |phi|^2)`` for
  exp^-1(r^-1 gamma) = (rho, phi) -- metres, a radian counted as L metres.
* ``lyapunov``: V_L of 002 (6.46) with the controller's K_P and I (identity).
* ``tracking_error_final``: the last sample.
* ``tracking_decay_rate``: minus the least-squares slope of log(tracking_error) against t over the
  window [t0, T] with ``t0 = 4 / min_channels(|s_fast| - |s_slow|)`` (every channel's fast mode
  has decayed by e^-4 relative to its slow mode) and T the run's end, skipping samples below
  ERROR_FLOOR; ``tracking_decay_rate_designed`` is the slowest real part of the designed roots.
* ``energy_drift_rel`` is null (the inputs do work); momentum drifts apply (the inputs are internal
  forces, CON2), and for the rover the ground's constraint forces change the momentum anyway.
"""
from __future__ import annotations

import time
from functools import lru_cache

import numpy as np

from redham.reduction.control_sim import (DesiredTrajectory, TrackingRun, report_metric, simulate_tracking,
                                          simulate_tracking_full, tracking_error)
from redham.reduction.integrate import sample_times
from redham.scenarios.tracking import setup_of, tracking_setup

from .engine_loop import EngineFault, sample_engine
from .runner import RunOutput, redham_version, run_metrics, scenario_constraint, start_engine_run

#: Samples of the tracking error below this (m) are left out of the rate fit: they are at the
#: level of the reference's own integration error (DOP853 at rtol = atol = 1e-10 on states O(1)).
ERROR_FLOOR = 1e-9
#: Reference tolerances of the closed loops (DOP853): 1e-10 keeps V_L + dissipation constant to
#: ~1e-10 relative (measured) at a fraction of the cost of 1e-12.
CLOSED_LOOP_RTOL = 1e-10


def decay_rate(t: np.ndarray, err: np.ndarray, window: tuple) -> float | None:
    """Minus the slope of log(err) on [window[0], window[1] or the end] (samples >= ERROR_FLOOR)."""
    t, err = np.asarray(t, float), np.asarray(err, float)
    t1 = t[-1] if window[1] is None else window[1]
    m = (t >= window[0] - 1e-12) & (t <= t1 + 1e-12) & (err >= ERROR_FLOOR) & np.isfinite(err)
    if m.sum() < 5:
        return None
    slope = np.polyfit(t[m], np.log(err[m]), 1)[0]
    return float(-slope)


def tracking_metrics(run: TrackingRun, setup) -> dict:
    return {"tracking_error_final": float(run.tracking_error[-1]),
            "tracking_decay_rate": decay_rate(run.t, run.tracking_error, setup.fit_window),
            "tracking_decay_rate_designed": float(setup.designed_rate),
            "tracking_fit_window_s": [float(setup.fit_window[0]), None if setup.fit_window[1] is None
                                      else float(setup.fit_window[1])]}


def _series(run: TrackingRun) -> dict:
    out = {"tracking_error": run.tracking_error, "lyapunov": run.lyapunov}
    if np.all(np.isfinite(run.dissipation)):
        out["dissipation"] = run.dissipation
    for k in range(run.inputs.shape[1]):
        out[f"input_{k}"] = run.inputs[:, k]
    if run.violation is not None:
        out["constraint_violation"] = run.violation
    return out


def _output(base: dict, run: TrackingRun, setup, wall, extra=None, native=(None, None), harness=None) -> RunOutput:
    """A closed loop's RunOutput; ``native`` is the engine's own (energy, momentum) samples, if any,
    ``harness`` redham's own time in an engine's sampling loop."""
    out = RunOutput(**base, t=run.t, com=run.com, quat=run.quat, energy=run.energy, momentum=run.momentum,
                    native_energy=native[0], native_momentum=native[1], wall_time_s=wall, harness_time_s=harness,
                    series=_series(run))
    out.series["_tracking_metrics"] = {**tracking_metrics(run, setup), **(extra or {})}
    return out


def reference_closed_loop(sc, duration: float | None = None, kind: str = "reduced"):
    """``reference-reduced`` or ``reference-full`` closed loop of a controlled scenario: (RunOutput, run, trajectory)."""
    setup = tracking_setup(sc)
    T = sc.duration if duration is None else duration
    args = (setup.plant, setup.controller, sc.q0, sc.v0, setup.qd0, setup.vd0, setup.u_d, T, sc.sample_dt)
    t0 = time.perf_counter()
    if kind == "reduced":
        run = simulate_tracking(*args, rtol=CLOSED_LOOP_RTOL, atol=CLOSED_LOOP_RTOL, report_length=setup.report_length)
        tr = None
    else:
        run, tr = simulate_tracking_full(*args, constraint=scenario_constraint(sc), rtol=CLOSED_LOOP_RTOL,
                                         atol=CLOSED_LOOP_RTOL, report_length=setup.report_length)
    name = f"reference-{kind}"
    base = dict(id=name, engine=name, engine_version=redham_version(), integrator="dop853", dt=None)
    return _output(base, run, setup, time.perf_counter() - t0), run, tr


@lru_cache(maxsize=4)
def _desired(make_setup, duration: float) -> DesiredTrajectory:
    """The desired trajectory of a tracking setup over ``duration``, integrated once per process."""
    setup = setup_of(make_setup)
    return DesiredTrajectory(setup.plant, setup.qd0, setup.vd0, setup.u_d, duration,
                             rtol=CLOSED_LOOP_RTOL, atol=CLOSED_LOOP_RTOL)


class _HeldControl:
    """The controller of a setup on an engine's state, held over each control period (engine_loop.Control)."""

    def __init__(self, setup, desired: DesiredTrajectory, period_steps: int, samples: int):
        self.setup, self.desired, self.period_steps = setup, desired, period_steps
        plant = setup.plant
        self.W = report_metric(plant.out, setup.report_length)
        self.err, self.V = np.empty(samples), np.empty(samples)
        self.us = np.empty((samples, plant.U.shape[1]))
        self.zs, self.ves = np.empty((samples, plant.out.dim)), np.empty((samples, plant.out.dim))
        self.wall = 0.0
        self.u = None

    def observe(self, q, v, t) -> None:
        t0 = time.perf_counter()
        self.io = self.setup.plant.io(*self.setup.plant.reduce(q, v))
        self.goal = self.desired.at(t)[:3]
        self.wall += time.perf_counter() - t0

    def inputs(self) -> np.ndarray:
        t0 = time.perf_counter()
        self.u = self.setup.controller.inputs(self.io, *self.goal)
        tau = self.setup.plant.U @ self.u
        self.wall += time.perf_counter() - t0
        return tau

    def record(self, s: int) -> None:
        ctl, io, (gamma, xi_g, _) = self.setup.controller, self.io, self.goal
        _, self.zs[s] = ctl.error(io.r, gamma)
        self.err[s] = tracking_error(self.setup.plant.out, self.zs[s], self.W)
        self.ves[s] = ctl.velocity_error(io.r, io.xi, gamma, xi_g)
        self.V[s] = ctl.lyapunov(io.r, io.xi, gamma, xi_g)
        self.us[s] = self.u
        if not np.isfinite(self.err[s]):
            raise FloatingPointError("non-finite tracking error")


def closed_loop_run(sc, engine: str, integrator: str, dt: float, duration: float,
                    control_dt: float | None = None) -> RunOutput:
    """One engine's closed loop at a fixed control rate with zero-order hold (module docstring).

    Meant to run inside a worker process: an engine exception, a NaN, a singular decoupling
    matrix or an unrepresentable joint becomes the run's status and reason.  ``wall_time_s`` is
    the engine's stepping only (a whole control period per call, the input held); the controller's
    time is reported as ``control_wall_time_s``, and is part of ``harness_time_s``.
    """

    setup = tracking_setup(sc)
    control_dt = setup.control_dt if control_dt is None else control_dt
    start = start_engine_run(sc, engine, integrator, dt, (("the control period", control_dt),))
    if isinstance(start, RunOutput):
        return start
    ts = sample_times(duration, sc.sample_dt)
    try:
        ctl = _HeldControl(setup, _desired(sc.tracking, float(duration)),
                           int(round(control_dt / dt)), len(ts))
        smp = sample_engine(start.sim, sc, ts, dt, start.constraint, ctl)
    except Exception as e:          # the run's outcome, never the worker's crash
        return RunOutput(**start.base, status="failed", reason=str(e) if isinstance(e, EngineFault)
                         else f"{type(e).__name__}: {e}")
    finally:
        start.close()
    run = TrackingRun(ts, ctl.err, ctl.V, np.full(len(ts), np.nan), ctl.us, ctl.zs, ctl.ves, smp.com, smp.quat,
                      smp.energy, smp.momentum)
    return start.attach_slip(_output(start.base, run, setup, smp.wall_time_s,
                                     {"control_dt_s": float(control_dt), "control_wall_time_s": float(ctl.wall)},
                                     (smp.native_energy, smp.native_momentum), smp.harness_time_s), smp.slip,
                             smp.departure)


def control_summary(setup, control_dt: float | None = None) -> dict:
    """summary.json's ``control`` section: output, inputs, gains, roots, designed rate, the engines'
    control period (``control_dt``, default the setup's) and the rate-fit window."""
    return {"output": setup.notes.get("output"), "inputs": setup.notes.get("inputs"),
            "roots": setup.roots.tolist(), "designed_rate": setup.designed_rate,
            "K_P": np.diag(setup.controller.K_P).tolist(), "K_D": np.diag(setup.controller.K_D).tolist(),
            "control_dt": float(setup.control_dt if control_dt is None else control_dt),
            "fit_window_s": list(setup.fit_window), "report_length_m": setup.report_length}


def controlled_metrics(run: RunOutput, truth: RunOutput | None, sc_scales: dict) -> dict:
    """runner.run_metrics with the energy drift null (inputs do work) plus the tracking metrics."""
    extra = run.series.pop("_tracking_metrics", None)
    out = run_metrics(run, truth, sc_scales)
    if run.status == "ok":          # the inputs do work: no energy is conserved, its drift means nothing
        out["energy_drift_rel"] = None
        run.series.pop("energy_error_rel", None)
        run.series.pop("native_energy_error_rel", None)
        out.update(extra or {})
    return out
