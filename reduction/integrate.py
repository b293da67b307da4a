"""Full-order integration of Hamilton's equations (2.8): the ``reference-full`` engine.

scipy's DOP853 at tight tolerances integrates ``(q, p)`` in the joints'
charts.  An Euler chart that nears its singular set (|cos| of the middle angle
below :data:`RECHART_BELOW`) stops the integration by an event; the chart is
re-centred there (the current value of that factor becomes its centre and the
angles restart at zero, see :mod:`reduction.joints`), the momentum is carried
over through the Legendre map, and the integration continues.  Results are
sampled on a fixed grid by the integrator's dense output.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from . import lie
from .model import (MultibodyModel, hamilton_rhs, hamiltonian, joint_values, kinematics, legendre,
                    legendre_inverse, link_poses, spatial_momentum)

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


def recenter(model: MultibodyModel, q: np.ndarray, p: np.ndarray, centers: dict, joint: int, factor: int):
    """Move the centre of ``factor`` of ``joint`` to the current value; restart its angles at zero.

    The joint's twist in its own frame, ``T^Y theta_dot``, is the same before
    and after (the pose does not change), which fixes the new rates; the new
    momenta follow from the Legendre map.
    """
    v = legendre_inverse(model, q, p, centers)
    ys, Ts = joint_values(model, q, centers)
    jt = model.joints[joint].type
    sl = model.coords(joint)
    start = sum(f.dim for f in jt.factors[:factor])
    fsl = slice(sl.start + start, sl.start + start + jt.factors[factor].dim)
    exps = lie.se3_exp(q[fsl, None] * model.basis[fsl])
    c = centers.get((joint, factor), np.eye(4))
    for e in exps:
        c = c @ e
    new_centers = dict(centers)
    new_centers[(joint, factor)] = c
    q_new = q.copy()
    q_new[fsl] = 0.0
    _, Ts_new = joint_values(model, q_new, new_centers)
    v_new = v.copy()
    v_new[sl] = np.linalg.lstsq(Ts_new[joint], Ts[joint] @ v[sl], rcond=None)[0]
    return q_new, legendre(model, q_new, v_new, new_centers), new_centers


def simulate_full(model: MultibodyModel, q0, v0, duration: float, sample_dt: float = 0.01,
                  rtol: float = RTOL, atol: float = ATOL, tau=None) -> Trajectory:
    """Integrate Hamilton's equations from ``(q0, v0)``; sample every ``sample_dt``.

    ``tau(t, q, v)`` optionally returns generalised forces (the controlled runs of issue 7).
    """
    D = model.D
    q, centers = np.asarray(q0, float).copy(), {}
    p = legendre(model, q, v0)
    ts = sample_times(duration, sample_dt)
    out_q, out_p, out_c = np.empty((len(ts), D)), np.empty((len(ts), D)), [None] * len(ts)
    recharts = []
    singular = [(i, k, model.start[i] + sing) for i, j in enumerate(model.joints)
                for k, _, sing in j.type.singular_coordinates]

    def rhs(t, z):
        v, pdot = hamilton_rhs(model, z[:D], z[D:], centers,
                               None if tau is None else tau(t, z[:D], None))
        return np.concatenate([v, pdot])

    events = []
    for (i, k, a) in singular:
        ev = (lambda t, z, a=a: abs(np.cos(z[a])) - RECHART_BELOW)
        ev.terminal = True
        ev.direction = -1
        events.append(ev)

    t0, filled = 0.0, 0
    while filled < len(ts):
        z0 = np.concatenate([q, p])
        if ts[filled] <= t0 + 1e-15 and filled == 0:
            out_q[0], out_p[0], out_c[0] = q, p, dict(centers)
            filled = 1
            if filled == len(ts):
                break
        sol = solve_ivp(rhs, (t0, ts[-1]), z0, method="DOP853", rtol=rtol, atol=atol, dense_output=True,
                        events=events or None)
        if sol.status == -1:
            raise RuntimeError(f"reference integration failed at t = {sol.t[-1]:.6g}: {sol.message}")
        t_end = sol.t[-1]
        while filled < len(ts) and ts[filled] <= t_end + 1e-12:
            z = sol.sol(ts[filled]) if ts[filled] < t_end else sol.y[:, -1]
            out_q[filled], out_p[filled], out_c[filled] = z[:D], z[D:], dict(centers)
            filled += 1
        if sol.status == 1:  # a chart event: re-centre and go on
            hit = next(n for n, te in enumerate(sol.t_events) if len(te))
            i, k, a = singular[hit]
            q, p = sol.y[:D, -1], sol.y[D:, -1]
            q, p, centers = recenter(model, q, p, centers, i, k)
            recharts.append((t_end, model.joints[i].name, model.coordinate_names[a]))
            t0 = t_end
        else:
            break
    return finish_trajectory(model, ts, out_q, out_p, out_c, recharts)


def finish_trajectory(model: MultibodyModel, ts, qs, ps, cs, recharts=()) -> Trajectory:
    """Evaluate velocities, poses, energy and momentum at every sample."""
    S, N = len(ts), model.N
    vs = np.empty_like(qs)
    com, quat, link = np.empty((S, N, 3)), np.empty((S, N, 4)), np.empty((S, N, 4, 4))
    energy, mom = np.empty(S), np.empty((S, 6))
    for s in range(S):
        vs[s] = legendre_inverse(model, qs[s], ps[s], cs[s])
        com[s], quat[s], link[s], mom[s] = state_outputs(model, qs[s], vs[s], cs[s])
        energy[s] = hamiltonian(model, qs[s], ps[s], cs[s])
    return Trajectory(np.asarray(ts), qs, vs, ps, list(cs), com, quat, link, energy, mom, list(recharts))
