"""Full-order integration of Hamilton's equations 001 (2.8): the ``reference-full`` engine.

scipy's DOP853 at tight tolerances integrates ``(q, p)`` in the joints'
charts.  An Euler chart that nears its singular set (|cos| of the middle angle
below :data:`RECHART_BELOW`) stops the integration by an event; the chart is
re-centred there (the current value of that factor becomes its centre and the
angles restart at zero, see :mod:`redham.reduction.joints`), the momentum is carried
over through the Legendre map, and the integration continues.  Results are
sampled on a fixed grid by the integrator's dense output.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from . import lie
from .model import (MultibodyModel, _cho, hamilton_rhs, joint_values, kinematics, legendre, legendre_inverse,
                    link_poses, metric, spatial_momentum)

#: |cos(middle Euler angle)| at which a chart is re-centred: 0.3 is 72.5 deg,
#: far enough from the singular set that the metric's conditioning is at most
#: ~11x worse than at the centre, near enough that re-centring is rare.
RECHART_BELOW = 0.3

#: DOP853 tolerances of the reference (relative and absolute, per component).
RTOL = 1e-12
ATOL = 1e-12


@dataclass
class Trajectory:
    """Samples of a reference run: times, chart coordinates (with the centres in force), poses."""

    t: np.ndarray                      # (S,)
    q: np.ndarray                      # (S, D) coordinates in the chart in force at that sample
    v: np.ndarray                      # (S, D)
    p: np.ndarray                      # (S, D)
    centers: list                      # per sample, the centres dict in force
    com: np.ndarray                    # (S, N, 3) COM positions in world
    quat: np.ndarray                   # (S, N, 4) link-frame orientation (w, x, y, z), w >= 0
    link: np.ndarray                   # (S, N, 4, 4) link-frame world poses
    energy: np.ndarray                 # (S,)
    momentum: np.ndarray               # (S, 6) spatial momentum (linear, angular) about the world origin
    recharts: list = field(default_factory=list)  # (t, joint name, coordinate) of each re-centring


def sample_times(duration: float, sample_dt: float) -> np.ndarray:
    """The fixed sampling grid, always including 0 and the final time."""
    n = int(np.floor(duration / sample_dt + 1e-9))
    t = np.arange(n + 1) * sample_dt
    if duration - t[-1] > 1e-12:
        t = np.append(t, duration)
    return t


def state_outputs(model: MultibodyModel, q, v, centers):
    """COM positions, link quaternions, link poses, momentum of one state."""
    kin = kinematics(model, q, centers)
    L = link_poses(model, kin)
    return (kin.g[:, :3, 3].copy(), lie.rotation_to_quaternion(L[:, :3, :3]), L,
            spatial_momentum(model, q, v, kin=kin))


def recenter_chart(model: MultibodyModel, q: np.ndarray, v: np.ndarray, centers: dict, joint: int, factor: int):
    """Move the centre of ``factor`` of ``joint`` to the current value; restart its angles at zero.

    The joint's twist in its own frame, ``T^Y theta_dot``, is the same before
    and after (the pose does not change), which fixes the new rates.
    Returns ``(q_new, v_new, centers_new)``.
    """
    ys, Ts = joint_values(model, q, centers)
    jt = model.joints[joint].type
    sl = model.coords(joint)
    start = sum(f.dim for f in jt.factors[:factor])
    fsl = slice(sl.start + start, sl.start + start + jt.factors[factor].dim)
    c = centers.get((joint, factor), np.eye(4))
    for e in lie.se3_exp(q[fsl, None] * model.basis[fsl]):
        c = c @ e
    new_centers = dict(centers)
    new_centers[(joint, factor)] = c
    q_new = q.copy()
    q_new[fsl] = 0.0
    _, Ts_new = joint_values(model, q_new, new_centers)
    v_new = v.copy()
    v_new[sl] = np.linalg.lstsq(Ts_new[joint], Ts[joint] @ v[sl], rcond=None)[0]
    return q_new, v_new, new_centers


def recenter(model: MultibodyModel, q: np.ndarray, p: np.ndarray, centers: dict, joint: int, factor: int):
    """:func:`recenter_chart` for a full-order state ``(q, p)``: momenta carried by the Legendre map."""
    v = legendre_inverse(model, q, p, centers)
    q_new, v_new, new_centers = recenter_chart(model, q, v, centers, joint, factor)
    return q_new, legendre(model, q_new, v_new, new_centers), new_centers


def integrate_segments(rhs, z0, ts, events, on_event, snapshot, rtol: float = RTOL, atol: float = ATOL):
    """DOP853 from ``z0`` over the grid ``ts``, restarting after every chart event.

    ``events`` are functions ``f(t, z)`` whose downward zero crossing stops the
    integration; ``on_event(k, t, z)`` re-charts (updating whatever state
    ``rhs``, ``events`` and ``snapshot`` close over) and returns the new ``z``.
    ``snapshot()`` is recorded with every sample: the chart in force there.
    Returns the samples (len(ts), len(z)), the snapshots and the event log.
    """
    for ev in events:
        ev.terminal, ev.direction = True, -1
    out = np.empty((len(ts), len(z0)))
    snaps = [None] * len(ts)
    out[0], snaps[0] = z0, snapshot()
    filled, t0, z = 1, ts[0], np.asarray(z0, float)
    log, step = [], None
    while filled < len(ts):
        sol = solve_ivp(rhs, (t0, ts[-1]), z, method="DOP853", rtol=rtol, atol=atol, dense_output=True,
                        events=events or None, first_step=step)
        if sol.status == -1:
            raise RuntimeError(f"reference integration failed at t = {sol.t[-1]:.6g}: {sol.message}")
        t_end = sol.t[-1]
        while filled < len(ts) and ts[filled] <= t_end + 1e-12:
            out[filled] = sol.sol(ts[filled]) if ts[filled] < t_end else sol.y[:, -1]
            snaps[filled] = snapshot()
            filled += 1
        if sol.status != 1:
            break
        hit = next(n for n, te in enumerate(sol.t_events) if len(te))
        if t_end <= t0 and log and log[-1][1] == hit:
            raise RuntimeError(f"chart event {hit} repeats at t = {t_end:.6g} without progress")
        z = on_event(hit, t_end, sol.y[:, -1])
        log.append((t_end, hit))
        # The motion goes on smoothly through a re-chart: the step before the event is the next segment's
        # first (instead of DOP853's estimate from scratch and the ramp up from it).
        step = min(sol.t[-2] - sol.t[-3], ts[-1] - t_end) if len(sol.t) > 2 else 0.0
        step = step if step > 0 else None
        t0 = t_end
    return out, snaps, log


def euler_events(model: MultibodyModel, offset: int = 0, skip_joints=()):
    """One event per Euler-chart factor: |cos(middle angle)| falls below RECHART_BELOW.

    Returns ``(events, targets)`` with targets ``(joint, factor, coordinate index in z)``.
    """
    events, targets = [], []
    for i, j in enumerate(model.joints):
        if i in skip_joints:
            continue
        for k, _, sing in j.type.singular_coordinates:
            a = offset + model.start[i] + sing
            events.append(lambda t, z, a=a: abs(np.cos(z[a])) - RECHART_BELOW)
            targets.append((i, k, a))
    return events, targets


def compiled_hamilton_rhs(model: MultibodyModel, q, p, centers=None, tau=None):
    """:func:`redham.reduction.model.hamilton_rhs` by its compiled kernel; where the metric is not
    positive definite, the numpy form raises the error that names the singular chart."""
    out = model.compiled.hamilton_rhs(q, p, centers, tau)
    return hamilton_rhs(model, q, p, centers, tau) if out is None else out


def simulate_full(model: MultibodyModel, q0, v0, duration: float, sample_dt: float = 0.01,
                  rtol: float = RTOL, atol: float = ATOL, tau=None) -> Trajectory:
    """Integrate Hamilton's equations from ``(q0, v0)``; sample every ``sample_dt``.

    ``tau(t, q, v)`` optionally returns generalised forces (the controlled runs of issue 7).
    """
    D = model.D
    state = {"centers": {}}
    ts = sample_times(duration, sample_dt)
    recharts = []

    def rhs(t, z):
        c = state["centers"]
        v, pdot = compiled_hamilton_rhs(model, z[:D], z[D:], c, None if tau is None else tau(t, z[:D], None))
        return np.concatenate([v, pdot])

    events, targets = euler_events(model)

    def on_event(hit, t, z):
        i, k, a = targets[hit]
        q, p, state["centers"] = recenter(model, z[:D], z[D:], state["centers"], i, k)
        recharts.append((t, model.joints[i].name, model.coordinate_names[a]))
        return np.concatenate([q, p])

    z0 = np.concatenate([np.asarray(q0, float), legendre(model, q0, v0)])
    out, snaps, _ = integrate_segments(rhs, z0, ts, events, on_event, lambda: dict(state["centers"]), rtol, atol)
    return finish_trajectory(model, ts, out[:, :D], out[:, D:], snaps, recharts)


def finish_trajectory(model: MultibodyModel, ts, qs, ps, cs, recharts=()) -> Trajectory:
    """Evaluate velocities, poses, energy and momentum at every sample.

    One compiled kinematics pass per sample serves all of them
    (:func:`redham.reduction.compiled.state_outputs`; in numpy forms ``legendre_inverse``,
    ``state_outputs`` and ``hamiltonian``); the quaternions are converted in one batch.
    """
    S, N = len(ts), model.N
    vs = np.empty_like(qs)
    com, link = np.empty((S, N, 3)), np.empty((S, N, 4, 4))
    energy, mom = np.empty(S), np.empty((S, 6))
    for s in range(S):
        q, p = qs[s], ps[s]
        model.check_chart(q)
        out = model.compiled.outputs(q, p, True, cs[s])
        if out is None:                                   # the numpy form names what is singular
            _cho(model, metric(model, q, cs[s]), q)
        vs[s], com[s], link[s], energy[s], mom[s] = out
    quat = lie.rotation_to_quaternion(link[:, :, :3, :3])
    return Trajectory(np.asarray(ts), qs, vs, ps, list(cs), com, quat, link, energy, mom, list(recharts))
