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

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from redham.reduction import lie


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
    read_time_s: float = 0.0           # the part of harness_time_s spent reading at the instants, during the run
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


#: Samples per finiteness check of the recorded raw states: one test over the block instead of one per
#: sample (numpy's fixed cost per call is most of it); a block that is not finite is searched for its first
#: bad row, so the fault keeps its sample's time.
CHECK_BLOCK = 16


def _check_rows(raw: np.ndarray, lo: int, hi: int, instants: list[int], dt: float) -> None:
    """EngineFault at the first row of ``raw[lo:hi]`` with a NaN or an inf, with its instant's time."""
    finite = np.isfinite(raw[lo:hi])
    if not finite.all():
        bad = lo + int(np.flatnonzero(~finite.all(axis=1))[0])
        raise EngineFault(f"the engine returned a non-finite state at t = {instants[bad] * dt:.6g} s")


def _record_raw(sim, record, instants: list[int], dt: float) -> tuple[np.ndarray, float, float]:
    """Step over ``instants`` recording the raw state at each into one array (a row per instant):
    (raw states, the engine's stepping time, the recording's own time).  ``record(row)`` copies the
    engine's arrays into ``row`` and raises FloatingPointError if the engine warned; finiteness is
    checked per :data:`CHECK_BLOCK` rows, so a NaN fails the run at its own sample, at most that many
    samples later."""
    t_start = time.perf_counter()
    wall, n_prev, advance, clock = 0.0, 0, sim.advance, time.perf_counter
    n, k, checked, raw = 0, 0, 0, None
    try:
        first = record(None)
        raw = np.empty((len(instants), first.size))
        for k, n in enumerate(instants):
            if n > n_prev:
                t0 = clock()
                advance(n - n_prev, None)
                wall += clock() - t0
                n_prev = n
            record(raw[k])
            if k - checked == CHECK_BLOCK - 1:
                _check_rows(raw, checked, k + 1, instants, dt)
                checked = k + 1
        _check_rows(raw, checked, len(raw), instants, dt)
    except EngineFault:
        raise
    except Exception as e:
        if raw is not None:                 # a NaN the engine then failed on: the fault is the NaN's
            _check_rows(raw, checked, k, instants, dt)
        if isinstance(e, FloatingPointError):
            raise EngineFault(f"the engine returned a non-finite state at t = {n * dt:.6g} s: {e}") from e
        raise EngineFault(f"{type(e).__name__} at t <= {n * dt:.4g} s: {e}") from e
    return raw, wall, time.perf_counter() - t_start - wall


def _decode_samples(sim, sc, rows: "_Rows", raw: np.ndarray, ts: np.ndarray, constraint) -> None:
    """Every recorded raw state put back into the engine and read as a sample, in order, from the
    run's initial state (an adapter continues its angle branches from the state it decoded last)."""
    sim.set_state(sc.q0, sc.v0)
    s = 0
    try:
        for s, x in enumerate(raw):
            sim.restore_raw(x)
            _read_sample(sim, sc.model, rows, s, _read_state(sim, ts[s]), constraint)
            _check_sample(rows, s, ts)
    except EngineFault:
        raise
    except Exception as e:
        raise EngineFault(f"{type(e).__name__} decoding the sample at t = {ts[s]:.4g} s: {e}") from e


def sample_engine(sim, sc, ts: np.ndarray, dt: float, constraint=None, control: Control | None = None) -> Samples:
    """Step ``sim`` (already built) from the scenario's initial state over the sample times ``ts``.

    Open loop on a simulation with ``raw_state`` (engines/base.py), the run records only the engine's
    raw state per sample (:func:`_record_raw`), and decodes the samples after the last step
    (:func:`_decode_samples`); a closed loop, or a simulation without ``raw_state``, reads every
    sample as it passes.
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
    wall, s, tau, n_prev, t_read, t_decode = 0.0, 0, None, 0, 0.0, 0.0
    advance = sim.advance
    sim.set_state(sc.q0, sc.v0)
    n = 0
    try:
        if record is not None:
            raw, wall, t_read = _record_raw(sim, record, instants, dt)
            t0 = time.perf_counter()
            _decode_samples(sim, sc, rows, raw, ts, constraint)
            t_decode = time.perf_counter() - t0
        else:
            for n in instants:
                if n > n_prev:
                    t0 = time.perf_counter()
                    advance(n - n_prev, tau)
                    wall += time.perf_counter() - t0
                    n_prev = n
                t1 = time.perf_counter()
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
                t_read += time.perf_counter() - t1
    except EngineFault:
        raise
    except Exception as e:
        raise EngineFault(f"{type(e).__name__} at t <= {n * dt:.4g} s: {e}") from e
    return Samples(ts, rows.com, rows.quat, rows.energy, rows.momentum,
                   None if np.isnan(rows.native_energy).all() else rows.native_energy,
                   None if np.isnan(rows.native_momentum).all() else rows.native_momentum, rows.slip, wall,
                   time.perf_counter() - t_loop - wall, rows.departure, t_read, t_decode)


class _Rows:
    """The per-sample arrays of :class:`Samples`, filled one sample at a time; the link orientations as
    rotation matrices, turned into quaternions in one batch at the end (:attr:`quat`)."""

    def __init__(self, S: int, N: int, constraints: int | None, departure: bool):
        self.com, self.rotation = np.empty((S, N, 3)), np.empty((S, N, 3, 3))
        self.energy, self.momentum = np.empty(S), np.empty((S, 6))
        self.native_energy, self.native_momentum = np.full(S, np.nan), np.full((S, 6), np.nan)
        self.slip = np.full((S, constraints), np.nan) if constraints is not None else None
        self.departure = np.full((S, 3), np.nan) if departure else None

    @property
    def quat(self) -> np.ndarray:
        return lie.rotation_to_quaternion(self.rotation)


def _read_sample(sim, model, rows: _Rows, s: int, state, constraint) -> None:
    """Sample ``s`` of the simulation's current state ``(q, v)`` (already read) into ``rows``.

    The reference's energy and momentum of the engine's state come from the compiled kernel that
    reports the references' own samples (reduction/compiled.py ``state_outputs``): 1/2 v.K v + V and
    sum_i I_s V_i, as :func:`redham.reduction.model.kinetic_energy` and ``spatial_momentum`` (tested
    equal to round-off)."""
    q, v = state
    rows.com[s], rows.rotation[s] = sim.com_positions(), sim.link_poses()[:, :3, :3]
    _, _, _, rows.energy[s], rows.momentum[s] = model.compiled.outputs(q, v, False)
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


def sample_engine_batch(batch, scs: list, ts: np.ndarray, dt: float) -> list[Samples | EngineFault]:
    """Step a batched simulation (``adapter.build_batch``: ``n`` worlds, one call advances all) from each
    scenario's initial state over ``ts``, open loop; one :class:`Samples` per world, or the world's
    :class:`EngineFault`.

    The run records every world's raw state at each sample (``batch.raw_states()``); after the last step
    each world's rows are decoded through ``batch.decoder`` as a single-world run's are
    (:func:`_decode_samples`).  ``wall_time_s`` of each world is the batch's stepping time divided by
    the number of worlds (the cost per world of the batched call); ``harness_time_s`` is each world's
    decoding plus its share of the recording."""
    model = scs[0].model
    n, S = batch.n, len(ts)
    instants = np.rint(ts / dt).astype(int)
    t_loop = time.perf_counter()
    batch.set_states(np.stack([sc.q0 for sc in scs]), np.stack([sc.v0 for sc in scs]))
    raw = None
    wall, n_prev = 0.0, 0
    for k, step in enumerate(instants):
        if step > n_prev:
            t0 = time.perf_counter()
            batch.advance(int(step - n_prev))
            wall += time.perf_counter() - t0
            n_prev = int(step)
        row = batch.raw_states()
        if raw is None:
            raw = np.empty((n, S, row.shape[1]))
        raw[:, k] = row
    t_record = time.perf_counter() - t_loop - wall
    out: list[Samples | EngineFault] = []
    sim = batch.decoder
    for w, sc in enumerate(scs):
        t0 = time.perf_counter()
        rows = _Rows(S, model.N, None, False)
        try:
            _check_rows(raw[w], 0, S, list(instants), dt)
            _decode_samples(sim, sc, rows, raw[w], ts, None)
        except EngineFault as e:
            out.append(e)
            continue
        t_decode = time.perf_counter() - t0
        out.append(Samples(ts, rows.com, rows.quat, rows.energy, rows.momentum,
                           None if np.isnan(rows.native_energy).all() else rows.native_energy,
                           None if np.isnan(rows.native_momentum).all() else rows.native_momentum, None,
                           wall / n, t_record / n + t_decode, None, t_record / n, t_decode))
    return out
