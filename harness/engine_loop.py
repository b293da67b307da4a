"""The one sampling loop of an engine run, open loop or closed loop.

The engine steps from the scenario's initial state on its fixed step ``dt``.
The loop stops at the *instants* it must read the state: every sample of the
scenario's grid and, in a closed loop, every control instant (a whole number
of steps apart, the input held in between: zero-order hold).  Between two
instants it makes one call, ``sim.advance(steps, tau)``: the adapter hands the
whole interval to the engine (one native multi-step call where the engine has
one, otherwise a tight loop of its step call).  Only that call is timed
(``wall_time_s``, the engine's stepping); everything else the loop does is
redham's own time (``harness_time_s``).  At every instant the state read back
must be finite and the engine must not have warned, so a NaN fails the run at
the first instant after it appears, with that instant's time.

Open loop, the run itself records at a sample only the engine's raw state
(``sim.raw_state()``: its own position and velocity arrays, copied, and its
warnings checked) and whether it is finite; after the last step every
recorded state is put back into the engine (``sim.restore_raw``) and read as
below (``decode_time_s``, part of ``harness_time_s``).  A closed loop reads
the state at every control instant for its controller, and a simulation
without ``raw_state`` (a plugin's) is read at every sample as it passes.

At a sample the loop records, in the reference's conventions: COM positions
and link orientations, the energy and the momentum computed by the reference
from the normalised state (one kinematics evaluation for both), the engine's
own energy and momentum where it has them, and the slip of the rolling
constraints where the scenario has them; a simulation with a free base
standing in for the reference's planar one (engines/free_base.py) also gives
the base's departure from the plane.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from redham.reduction import lie
from redham.reduction.model import kinematics, kinetic_energy, potential, spatial_momentum


class Control(Protocol):
    """A controller closing the loop around an engine (harness/closed_loop.py)."""

    period_steps: int                  # control period / dt

    def observe(self, q: np.ndarray, v: np.ndarray, t: float) -> None: ...   # the state at an instant
    def inputs(self) -> np.ndarray: ...          # generalised forces for the coming period (reference coords)
    def record(self, s: int) -> None: ...        # the closed-loop quantities of sample s


@dataclass
class Samples:
    """What the loop recorded, one row per sample."""

    t: np.ndarray
    com: np.ndarray                    # (S, N, 3)
    quat: np.ndarray                   # (S, N, 4)
    energy: np.ndarray                 # (S,)
    momentum: np.ndarray               # (S, 6)
    native_energy: np.ndarray | None
    native_momentum: np.ndarray | None
    slip: np.ndarray | None            # (S, constraints)
    wall_time_s: float                 # the engine's stepping: the advance calls only
    harness_time_s: float              # the rest of the loop: reads, conversions, checks, the controller
    departure: np.ndarray | None = None    # (S, 3): the base's (z, roll, pitch) off the plane, if free
    decode_time_s: float = 0.0         # the part of harness_time_s spent decoding the raw states after the run


class EngineFault(RuntimeError):
    """The engine failed or returned a non-finite state; ``str(e)`` says what and when."""


def _read_state(sim, t: float) -> tuple[np.ndarray, np.ndarray]:
    """The normalised state at ``t``; the engine's non-finite state or warning is an EngineFault at ``t``."""
    try:
        q, v = sim.get_state()
    except FloatingPointError as e:
        raise EngineFault(f"the engine returned a non-finite state at t = {t:.6g} s: {e}") from e
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
        raise EngineFault(f"the engine returned a non-finite state at t = {t:.6g} s")
    return q, v


def _raw_fault(raw: np.ndarray, ones: np.ndarray) -> bool:
    """Whether a recorded engine state holds a NaN or an inf: one dot product, which propagates both
    (a finite state overflows it only beyond 1e308 / size, itself no state of a run)."""
    return not math.isfinite(raw @ ones)


def sample_engine(sim, sc, ts: np.ndarray, dt: float, constraint=None, control: Control | None = None) -> Samples:
    """Step ``sim`` (already built) from the scenario's initial state over the sample times ``ts``.

    Open loop on a simulation with ``raw_state`` (engines/base.py), the run records only the engine's
    raw state per sample, and decodes the samples after the last step (:func:`_decode_samples`); a
    closed loop, or a simulation without ``raw_state``, reads every sample as it passes.
    """
    t_loop = time.perf_counter()
    model = sc.model
    S, N = len(ts), model.N
    sample_step = np.rint(ts / dt).astype(int)
    every = control.period_steps if control is not None else None
    instants = sorted(set(sample_step.tolist()) | (set(range(0, int(sample_step[-1]) + 1, every)) if every else set()))
    rows = _Rows(S, N, constraint.count(model.D) if constraint is not None else None,
                 getattr(sim, "base_departure", None) is not None)
    record = getattr(sim, "raw_state", None) if control is None else None
    raw: list[np.ndarray] = []
    wall, s, tau, n_prev = 0.0, 0, None, 0
    advance = sim.advance
    sim.set_state(sc.q0, sc.v0)
    n = 0
    try:
        if record is not None:
            ones = None
            for n in instants:
                if n > n_prev:
                    t0 = time.perf_counter()
                    advance(n - n_prev, None)
                    wall += time.perf_counter() - t0
                    n_prev = n
                try:
                    x = record()
                except FloatingPointError as e:
                    raise EngineFault(f"the engine returned a non-finite state at t = {n * dt:.6g} s: {e}") from e
                if ones is None:
                    ones = np.ones(len(x))
                if _raw_fault(x, ones):
                    raise EngineFault(f"the engine returned a non-finite state at t = {n * dt:.6g} s")
                raw.append(x)
            n, t_decode = 0, time.perf_counter()
            sim.set_state(sc.q0, sc.v0)          # the decoding starts from the run's start, as the run did
            for s, x in enumerate(raw):
                n = sample_step[s]
                sim.restore_raw(x)
                _read_sample(sim, model, rows, s, _read_state(sim, n * dt), constraint)
                _check_sample(rows, s, ts)
            t_decode = time.perf_counter() - t_decode
        else:
            t_decode = 0.0
            for n in instants:
                if n > n_prev:
                    t0 = time.perf_counter()
                    advance(n - n_prev, tau)
                    wall += time.perf_counter() - t0
                    n_prev = n
                q, v = _read_state(sim, n * dt)
                if control is not None:
                    control.observe(q, v, n * dt)
                    if n % every == 0:
                        tau = control.inputs()
                if s < S and n == sample_step[s]:
                    _read_sample(sim, model, rows, s, (q, v), constraint)
                    if control is not None:
                        control.record(s)
                    _check_sample(rows, s, ts)
                    s += 1
    except EngineFault:
        raise
    except Exception as e:
        raise EngineFault(f"{type(e).__name__} at t <= {n * dt:.4g} s: {e}") from e
    return Samples(ts, rows.com, rows.quat, rows.energy, rows.momentum,
                   None if np.isnan(rows.native_energy).all() else rows.native_energy,
                   None if np.isnan(rows.native_momentum).all() else rows.native_momentum, rows.slip, wall,
                   time.perf_counter() - t_loop - wall, rows.departure, t_decode)


class _Rows:
    """The per-sample arrays of :class:`Samples`, filled one sample at a time."""

    def __init__(self, S: int, N: int, constraints: int | None, departure: bool):
        self.com, self.quat = np.empty((S, N, 3)), np.empty((S, N, 4))
        self.energy, self.momentum = np.empty(S), np.empty((S, 6))
        self.native_energy, self.native_momentum = np.full(S, np.nan), np.full((S, 6), np.nan)
        self.slip = np.full((S, constraints), np.nan) if constraints is not None else None
        self.departure = np.full((S, 3), np.nan) if departure else None


def _read_sample(sim, model, rows: _Rows, s: int, state, constraint) -> None:
    """Sample ``s`` of the simulation's current state ``(q, v)`` (already read) into ``rows``."""
    q, v = state
    rows.com[s], rows.quat[s] = sim.com_positions(), lie.rotation_to_quaternion(sim.link_poses()[:, :3, :3])
    kin = kinematics(model, q)
    rows.energy[s] = kinetic_energy(model, q, v, kin=kin) + potential(model, q, kin=kin)
    rows.momentum[s] = spatial_momentum(model, q, v, kin=kin)
    if rows.slip is not None:
        rows.slip[s] = constraint.violation(q, v)
    if rows.departure is not None:
        rows.departure[s] = sim.base_departure()
    e_n, m_n = sim.energy(), sim.momentum()
    if e_n is not None:
        rows.native_energy[s] = e_n
    if m_n is not None:
        rows.native_momentum[s] = m_n


def _check_sample(rows: _Rows, s: int, ts: np.ndarray) -> None:
    if not (np.all(np.isfinite(rows.com[s])) and np.isfinite(rows.energy[s])):
        raise EngineFault(f"non-finite state at t = {ts[s]:.6g} s")
