"""Controlled reduced systems (paper 002 (3.20)/(3.21)) and the reference closed loop of 002 Theorem 3.

A *plant* wraps a reduced system with its output group and control directions, checks CON2,
CON4 and CON7 once, and offers: the reduction map from a full state ``(q, v)`` in the model's
charts, the input-output linearized form 002 (5.39) at a reduced state, the reduced vector field
with inputs, chart events, and the reconstruction of the full state.

* :class:`HolonomicPlant` (symplectic reduction at mu, 002 Theorem 1): the integrated state is
  ``(q~_1, qbar, pbar, zeta)`` with ``q_1 = q1_ref exp(b zeta)`` (reconstruction 002 (3.18)); the
  input enters ``pbar' = ... + U_s u`` (a generalised force on the shape is conjugate to qbar,
  and the G-invariant ``K1s^T nu`` part of the shape momentum depends on the configuration only).
* :class:`ChaplyginPlant` (002 Theorem 2): the state is ``(q^, p^, theta_G)``; the input enters as
  ``hl_q^T U u`` (:meth:`redham.reduction.chaplygin.ChaplyginSystem.reduced_force`).

The reference closed loop (:func:`simulate_tracking`) integrates, in one DOP853 system, the
controlled plant, the *reference motion* that generates the desired trajectory (the same plant
from another initial state at the same momentum, driven open-loop by smooth inputs: so gamma is
feasible by construction, CON3), and the dissipation ``int v_e^T K_D v_e dt``.  gamma, gamma^-1
gamma' and d/dt(gamma^-1 gamma') are the reference motion's output, output velocity and 002 (5.39)
at its own input, so the control is evaluated continuously inside the right-hand side with an
exactly consistent desired trajectory; then ``V_L(t) + int_0^t v_e^T K_D v_e = V_L(0)`` up to the
integrator's error.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp

from . import lie
from .chaplygin import ChaplyginSystem
from .constrained import constrained_rhs
from .control import IOForm, OutputGroup, TrackingController, chaplygin_io, check_inputs, holonomic_io
from .integrate import (ATOL, RECHART_BELOW, RTOL, euler_events, finish_trajectory, integrate_segments, recenter,
                        recenter_chart, sample_times)
from .model import (hamilton_rhs, joint_values, kinematics, legendre, legendre_inverse, link_poses,
                    metric_from_kinematics, potential, spatial_momentum)
from .reduced import RECONSTRUCTION_RECENTER, SECTION_RECHART_BELOW, ReducedSystem, reduce_state


@dataclass(frozen=True)
class OpenLoopInput:
    """Smooth open-loop inputs ``u(t) = offset + amplitude * sin(omega t + phase)`` (per input)."""

    amplitude: tuple
    omega: tuple
    phase: tuple = ()
    offset: tuple = ()

    def __call__(self, t: float, theta=None, theta_dot=None) -> np.ndarray:
        a, w = np.asarray(self.amplitude, float), np.asarray(self.omega, float)
        ph = np.asarray(self.phase, float) if self.phase else np.zeros_like(a)
        b = np.asarray(self.offset, float) if self.offset else np.zeros_like(a)
        return b + a * np.sin(w * t + ph)


@dataclass(frozen=True)
class JointServo:
    """Inputs of a reference motion: a joint-space servo of the actuated coordinates to a smooth path,

        u = M (w^2 (theta_ref - theta) + 2 w (theta_ref' - theta')) + f(theta),
        theta_ref(t) = theta0 + rate t + amplitude sin(omega t + phase),

    with M a constant inertia (the reduced metric at the nominal state, so every mode is near
    critically damped at the bandwidth w) and f an optional feed-forward (gravity compensation).
    It is evaluated on the reference motion's own state, so the motion it produces is a motion of
    the actual system (same momentum, internal forces only, constraints respected): its output is
    a feasible desired trajectory (CON3) that stays near the smooth joint path, away from
    singular configurations.
    """

    theta0: tuple
    amplitude: tuple
    omega: tuple
    phase: tuple
    inertia: tuple               # M, nested tuples (n_c x n_c)
    bandwidth: float
    rate: tuple = ()
    feedforward: Callable[[np.ndarray], np.ndarray] | None = None   # theta -> extra input (a module-level
                                                                     # function keeps the servo picklable)

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        a, w, ph = (np.asarray(x, float) for x in (self.amplitude, self.omega, self.phase))
        c = np.asarray(self.rate, float) if self.rate else np.zeros_like(a)
        return (np.asarray(self.theta0, float) + c * t + a * np.sin(w * t + ph), c + a * w * np.cos(w * t + ph))

    def __call__(self, t: float, theta, theta_dot) -> np.ndarray:
        th, thd = self.reference(t)
        w = self.bandwidth
        u = np.asarray(self.inertia, float) @ (w * w * (th - theta) + 2 * w * (thd - theta_dot))
        if self.feedforward is not None:
            u = u + self.feedforward(np.asarray(theta, float))
        return u


@dataclass
class Chart:
    """The charts in force for one integrated subsystem (re-centred by events)."""

    center: np.ndarray = field(default_factory=lambda: np.eye(4))   # section centre (holonomic)
    centers: dict = field(default_factory=dict)                      # shape chart centres
    q1_ref: np.ndarray = field(default_factory=lambda: np.eye(4))   # reconstruction base point

    def copy(self) -> "Chart":
        return Chart(self.center.copy(), dict(self.centers), self.q1_ref.copy())


@dataclass
class FullState:
    """A reconstructed full state: COM positions, link poses, energy, momentum, base body velocity."""

    com: np.ndarray
    link: np.ndarray
    energy: float
    momentum: np.ndarray
    violation: float = float("nan")      # max_a |omega_a(qdot)| (constrained plants)


# --------------------------------------------------------------------------- the holonomic plant

class HolonomicPlant:
    """A controlled holonomic system with symmetry at momentum mu 002 (3.20): reduced system, output, inputs.

    ``mu_g`` is the momentum in the coefficients of the first joint's algebra basis (as
    :func:`redham.reduction.reduced.reduce_state` computes it).  ``U`` (D, n_c) are the control
    directions in the model's coordinates.
    """

    kind = "holonomic"

    def __init__(self, model, mu_g, output: OutputGroup, U):
        self.model = model
        self.sys = ReducedSystem(model, mu_g)
        self.out = output
        k = self.sys.k
        gens = np.zeros((model.D, k))
        gens[:k] = np.eye(k)        # Q_1 acts on the root's coordinates only, transitively (001 Thm 5.1)
        self.U = check_inputs(model, U, gens, output.dim, "Q_1")
        self.U_red = self.U[k:]
        n1, ns = self.sys.n1, self.sys.ns
        self.n_state = n1 + 2 * ns + k
        self.sl_q1, self.sl_s, self.sl_p, self.sl_z = (slice(0, n1), slice(n1, n1 + ns),
                                                     slice(n1 + ns, n1 + 2 * ns), slice(n1 + 2 * ns, self.n_state))

    @classmethod
    def from_state(cls, model, q, v, output, U):
        """The plant at the momentum of the full state ``(q, v)``."""
        sys, _, _, _ = reduce_state(model, q, v)
        return cls(model, sys.mu, output, U)

    # ------------------------------------------------------------------ reduction map
    def reduce(self, q, v, centers=None) -> tuple[np.ndarray, Chart]:
        """(q, v) in the model's charts -> reduced state, with the section centred at the current q_1.

        ``q~_1 = 0`` and ``h = e`` there; ``pbar = (Kss - K1s^T A) qbar'`` (the map of
        :func:`redham.reduction.reduced.reduce_state`, at this plant's mu).
        """
        model, sys, k = self.model, self.sys, self.sys.k
        q, v = np.asarray(q, float), np.asarray(v, float)
        ys, _ = joint_values(model, q, centers)
        r0 = model.joints[0].pose
        q1 = r0 @ ys[0] @ lie.se3_inv(r0)
        qbar = q[k:].copy()
        kin = sys.shape_kinematics(qbar, centers)
        K = metric_from_kinematics(model, kin)
        A = np.linalg.solve(K[:k, :k], K[:k, k:])
        pbar = (K[k:, k:] - K[:k, k:].T @ A) @ v[k:]
        z = np.concatenate([np.zeros(sys.n1), qbar, pbar, np.zeros(k)])
        return z, Chart(q1.copy(), dict(centers or {}), q1.copy())

    def q1_world(self, z, chart: Chart) -> np.ndarray:
        return chart.q1_ref @ lie.se3_exp(self.sys.b @ z[self.sl_z])

    def io(self, z, chart: Chart) -> IOForm:
        return holonomic_io(self.sys, self.out, z[self.sl_q1], z[self.sl_s], z[self.sl_p], self.q1_world(z, chart),
                            self.U_red, chart.centers, chart.center)

    def actuated_state(self, z, io: IOForm) -> tuple[np.ndarray, np.ndarray]:
        """``(U^T q, U^T qdot)``: the actuated coordinates and their rates (for reference-motion servos)."""
        return self.U_red.T @ z[self.sl_s], self.U_red.T @ io.tau[self.sys.k:]

    def rhs(self, z, chart: Chart, io: IOForm, u) -> np.ndarray:
        """002 (3.20) with the input: q~_1' and qbar' from 002 (5.35)-(5.36), pbar' = pcheck + U_s u, zeta' from 002 (3.18)."""
        sys, tm = self.sys, io.terms
        zeta = z[self.sl_z]
        zeta_dot = sys.bpinv @ lie.se3_left_jacobian_inv(-(sys.b @ zeta)) @ (sys.b @ tm.xi_b)
        return np.concatenate([tm.qt1_dot, tm.w, tm.pbar_dot + self.U_red @ np.asarray(u, float), zeta_dot])

    # ------------------------------------------------------------------ charts
    def events(self, offset: int, chart_of):
        """Chart events of this subsystem (its state at ``z[offset:offset + n_state]``) and their handlers."""
        model, sys = self.model, self.sys
        out = []
        for i, j in enumerate(model.joints):
            if i == 0:
                continue
            for fac, _, sing in j.type.singular_coordinates:
                a = offset + self.sl_s.start + model.start[i] - sys.k + sing
                out.append((lambda t, z, a=a: abs(np.cos(z[a])) - RECHART_BELOW,
                            lambda z, o=offset, i=i, fac=fac: self._recenter_shape(z, o, chart_of(), i, fac)))
        sq = self.sl_q1
        out.append((lambda t, z, o=offset: sys.section_quality(z[o + sq.start:o + sq.stop]) - SECTION_RECHART_BELOW,
                    lambda z, o=offset: self._recenter_section(z, o, chart_of())))
        sz = self.sl_z
        out.append((lambda t, z, o=offset: RECONSTRUCTION_RECENTER - np.linalg.norm(z[o + sz.start:o + sz.stop]),
                    lambda z, o=offset: self._recenter_reconstruction(z, o, chart_of())))
        return out

    def _sub(self, z, o):
        return z[o:o + self.n_state]

    def _recenter_shape(self, z, o, chart: Chart, joint: int, factor: int):
        """Re-centre an Euler chart of the shape: same pose and shape velocity, new pbar."""
        sys, k = self.sys, self.sys.k
        s = self._sub(z, o).copy()
        w = sys.terms(s[self.sl_q1], s[self.sl_s], s[self.sl_p], chart.centers, chart.center).w
        qf, vf = np.concatenate([np.zeros(k), s[self.sl_s]]), np.concatenate([np.zeros(k), w])
        q_new, v_new, chart.centers = recenter_chart(self.model, qf, vf, chart.centers, joint, factor)
        kin = sys.shape_kinematics(q_new[k:], chart.centers)
        K = metric_from_kinematics(self.model, kin)
        A = np.linalg.solve(K[:k, :k], K[:k, k:])
        s[self.sl_s], s[self.sl_p] = q_new[k:], (K[k:, k:] - K[:k, k:].T @ A) @ v_new[k:]
        z = z.copy()
        z[o:o + self.n_state] = s
        return z

    def _recenter_section(self, z, o, chart: Chart):
        chi, _, _ = self.sys.section_at(z[o + self.sl_q1.start:o + self.sl_q1.stop], chart.center)
        chart.center = chi
        z = z.copy()
        z[o + self.sl_q1.start:o + self.sl_q1.stop] = 0.0
        return z

    def _recenter_reconstruction(self, z, o, chart: Chart):
        chart.q1_ref = self.q1_world(self._sub(z, o), chart)
        z = z.copy()
        z[o + self.sl_z.start:o + self.sl_z.stop] = 0.0
        return z

    # ------------------------------------------------------------------ reconstruction
    def full_state(self, z, chart: Chart, io: IOForm | None = None) -> FullState:
        io = self.io(z, chart) if io is None else io
        model, sys = self.model, self.sys
        kin = sys.shape_kinematics(z[self.sl_s], chart.centers, self.q1_world(z, chart))
        v = io.tau
        K = metric_from_kinematics(model, kin)
        return FullState(kin.g[:, :3, 3].copy(), link_poses(model, kin), 0.5 * float(v @ K @ v)
                         + potential(model, None, kin=kin), spatial_momentum(model, None, v, kin=kin))


# --------------------------------------------------------------------------- the Chaplygin plant

class ChaplyginPlant:
    """A controlled Chaplygin system 002 (3.21): reduced system, output, inputs; state (q^, p^, theta_G)."""

    kind = "chaplygin"

    def __init__(self, model, constraint, output: OutputGroup, U, group_dim=None, samples=()):
        self.model = model
        self.sys = ChaplyginSystem(model, constraint, group_dim, samples=samples)
        self.out = output
        k, n = self.sys.k, self.sys.n
        self.U = check_inputs(model, U, self.sys.generators(np.zeros(model.D)), output.dim, "G")
        self.n_state = 2 * n + k
        self.sl_s, self.sl_p, self.sl_g = slice(0, n), slice(n, 2 * n), slice(2 * n, self.n_state)

    def reduce(self, q, v, centers=None) -> tuple[np.ndarray, Chart]:
        """(q, v) -> (q^, p^ = FL^ q^', theta_G) (the map of :meth:`ChaplyginSystem.reduce_state`)."""
        q, v = np.asarray(q, float), np.asarray(v, float)
        k = self.sys.k
        return np.concatenate([q[k:], self.sys.legendre(q[k:]) @ v[k:], q[:k]]), Chart()

    def io(self, z, chart: Chart) -> IOForm:
        q = np.concatenate([z[self.sl_g], z[self.sl_s]])
        U_red = self.sys.distribution(q).T @ self.U
        return chaplygin_io(self.sys, self.out, z[self.sl_g], z[self.sl_s], z[self.sl_p], U_red)

    def actuated_state(self, z, io: IOForm) -> tuple[np.ndarray, np.ndarray]:
        q = np.concatenate([z[self.sl_g], z[self.sl_s]])
        return self.U.T @ q, self.U[self.sys.k:].T @ io.terms.qdot

    def rhs(self, z, chart: Chart, io: IOForm, u) -> np.ndarray:
        tm = io.terms
        return np.concatenate([tm.qdot, tm.pdot + io.U_red @ np.asarray(u, float),
                               self.sys.group_rates(z[self.sl_g], tm.xi)])

    def events(self, offset: int, chart_of):
        return []

    def full_state(self, z, chart: Chart, io: IOForm | None = None) -> FullState:
        io = self.io(z, chart) if io is None else io
        model = self.model
        q, v = self.sys.full_state(z[self.sl_g], z[self.sl_s], io.terms.qdot)
        kin = kinematics(model, q)
        K = metric_from_kinematics(model, kin)
        return FullState(kin.g[:, :3, 3].copy(), link_poses(model, kin),
                         0.5 * float(v @ K @ v) + potential(model, None, kin=kin),
                         spatial_momentum(model, None, v, kin=kin),
                         float(np.max(np.abs(self.sys.constraint.violation(q, v)))))


# --------------------------------------------------------------------------- the reference closed loop

@dataclass
class TrackingRun:
    """Samples of a closed-loop run (reference or engine) and of its desired trajectory."""

    t: np.ndarray
    tracking_error: np.ndarray       # |r - gamma| (m) for position outputs, sqrt(2 E_r) with the report metric otherwise
    lyapunov: np.ndarray             # V_L 002 (6.46)
    dissipation: np.ndarray          # int_0^t v_e^T K_D v_e (reference only; NaN elsewhere)
    inputs: np.ndarray               # u (S, n_c)
    error_coords: np.ndarray         # exp^-1(r^-1 gamma) (S, n_o)
    velocity_error: np.ndarray       # v_e (S, n_o)
    com: np.ndarray
    quat: np.ndarray
    energy: np.ndarray
    momentum: np.ndarray
    desired_inputs: np.ndarray | None = None
    recharts: list = field(default_factory=list)
    conditioning: np.ndarray | None = None  # sigma_min / sigma_max of B: (S, 2) controlled, desired
    violation: np.ndarray | None = None     # max_a |omega_a(qdot)| per sample (constrained plants)


def report_metric(out: OutputGroup, length: float = 1.0) -> np.ndarray:
    """The metric of the reported tracking error: identity on translations (m) and length^2 on
    rotations (rad), so sqrt(2 E_r) = sqrt(|rho|^2 + length^2 |phi|^2) in metres for
    exp^-1(r_e) = (rho, phi); on position outputs it is |r - gamma|."""
    W = np.zeros(out.dim)
    for f, sl in zip(out.factors, out.slices):
        if f.dim == 6:
            W[sl] = [1, 1, 1, length**2, length**2, length**2]
        elif type(f).__name__ == "_Orientation":
            W[sl] = length**2
        else:
            W[sl] = 1.0
    return np.diag(W)


def tracking_error(out: OutputGroup, z_err: np.ndarray, W: np.ndarray) -> float:
    """sqrt(2 E_r) of 002 (4.22) with the metric W (``report_metric``)."""
    return float(np.sqrt(z_err @ W @ z_err))


def simulate_tracking(plant, ctl: TrackingController, q0, v0, qd0, vd0, u_d, duration: float,
                      sample_dt: float = 0.01, rtol: float = RTOL, atol: float = ATOL, ff_sign: float = -1.0,
                      report_length: float = 1.0) -> TrackingRun:
    """Integrate the controlled plant from (q0, v0) tracking the reference motion from (qd0, vd0) under ``u_d``.

    Both start states must have the plant's momentum (CON6); the reduced states are centred at
    their own first-joint elements.  ``ff_sign = +1`` uses the feed-forward as printed in 002 (6.44)
    (tests of the print only).
    """
    z_c, ch_c = plant.reduce(q0, v0)
    z_d, ch_d = plant.reduce(qd0, vd0)
    n = plant.n_state
    st = {"c": ch_c, "d": ch_d}
    W = report_metric(plant.out, report_length)

    def parts(t, z):
        ioc = plant.io(z[:n], st["c"])
        iod = plant.io(z[n:2 * n], st["d"])
        ud = np.asarray(u_d(t, *plant.actuated_state(z[n:2 * n], iod)), float)
        dxi_g = iod.output_acceleration(ud)
        u = ctl.inputs(ioc, iod.r, iod.xi, dxi_g, ff_sign)
        return ioc, iod, ud, dxi_g, u

    def rhs(t, z):
        ioc, iod, ud, dxi_g, u = parts(t, z)
        ve = ctl.velocity_error(ioc.r, ioc.xi, iod.r, iod.xi)
        return np.concatenate([plant.rhs(z[:n], st["c"], ioc, u), plant.rhs(z[n:2 * n], st["d"], iod, ud),
                               [float(ve @ ctl.K_D @ ve)]])

    evs = plant.events(0, lambda: st["c"]) + plant.events(n, lambda: st["d"])
    events = [e for e, _ in evs]
    recharts = []

    def on_event(hit, t, z):
        recharts.append((t, hit))
        return evs[hit][1](np.asarray(z, float))

    ts = sample_times(duration, sample_dt)
    z0 = np.concatenate([z_c, z_d, [0.0]])
    out, snaps, _ = integrate_segments(rhs, z0, ts, events, on_event,
                                       lambda: (st["c"].copy(), st["d"].copy()), rtol, atol)
    S = len(ts)
    res = dict(err=np.empty(S), V=np.empty(S), u=np.empty((S, plant.U.shape[1])), ud=np.empty((S, plant.U.shape[1])),
               z=np.empty((S, plant.out.dim)), ve=np.empty((S, plant.out.dim)), com=np.empty((S, plant.model.N, 3)),
               quat=np.empty((S, plant.model.N, 4)), E=np.empty(S), P=np.empty((S, 6)), c=np.empty((S, 2)),
               w=np.empty(S))
    for s in range(S):
        st["c"], st["d"] = snaps[s]
        ioc, iod, ud, dxi_g, u = parts(ts[s], out[s])
        _, zerr = ctl.error(ioc.r, iod.r)
        res["z"][s], res["err"][s] = zerr, tracking_error(plant.out, zerr, W)
        res["ve"][s] = ctl.velocity_error(ioc.r, ioc.xi, iod.r, iod.xi)
        res["V"][s] = ctl.lyapunov(ioc.r, ioc.xi, iod.r, iod.xi)
        res["u"][s], res["ud"][s] = u, ud
        for col, io in enumerate((ioc, iod)):
            sv = np.linalg.svd(io.B, compute_uv=False)
            res["c"][s, col] = sv[-1] / sv[0]
        fs = plant.full_state(out[s, :n], st["c"], ioc)
        res["com"][s], res["quat"][s] = fs.com, lie.rotation_to_quaternion(fs.link[:, :3, :3])
        res["E"][s], res["P"][s], res["w"][s] = fs.energy, fs.momentum, fs.violation
    return TrackingRun(ts, res["err"], res["V"], out[:, -1], res["u"], res["z"], res["ve"], res["com"], res["quat"],
                       res["E"], res["P"], res["ud"], recharts, res["c"],
                       None if plant.kind == "holonomic" else res["w"])


# --------------------------------------------------------------------------- the desired trajectory for engines

class DesiredTrajectory:
    """The reference motion integrated alone (dense output), evaluated at any time: (gamma, gamma^-1 gamma',
    d/dt(gamma^-1 gamma')) -- what an engine's sampled control loop reads."""

    def __init__(self, plant, qd0, vd0, u_d, duration: float, rtol: float = RTOL, atol: float = ATOL):
        self.plant, self.u_d = plant, u_d
        z0, self.chart = plant.reduce(qd0, vd0)

        def rhs(t, z):
            io = plant.io(z, self.chart)
            return plant.rhs(z, self.chart, io, u_d(t, *plant.actuated_state(z, io)))

        evs = [e for e, _ in plant.events(0, lambda: self.chart)]
        for e in evs:
            e.terminal, e.direction = True, -1
        sol = solve_ivp(rhs, (0.0, duration), z0, method="DOP853", rtol=rtol, atol=atol, dense_output=True,
                        events=evs or None)
        if sol.status != 0:
            raise ValueError(f"the reference motion reaches a chart boundary at t = {sol.t[-1]:.4g} s; "
                             "choose a reference motion that stays inside one chart")
        self.sol = sol
        self.duration = duration

    def at(self, t: float):
        """``(gamma, gamma^-1 gamma', d/dt(gamma^-1 gamma'), u_d)`` at time t."""
        z = self.sol.sol(min(max(t, 0.0), self.duration))
        io = self.plant.io(z, self.chart)
        ud = np.asarray(self.u_d(t, *self.plant.actuated_state(z, io)), float)
        return io.r, io.xi, io.output_acceleration(ud), ud


# --------------------------------------------------------------------------- the full-order closed loop

def simulate_tracking_full(plant, ctl: TrackingController, q0, v0, qd0, vd0, u_d, duration: float,
                           sample_dt: float = 0.01, constraint=None, rtol: float = RTOL, atol: float = ATOL,
                           report_length: float = 1.0):
    """The same closed loop with the controlled system in full order: 001 (2.8) with ``tau = U u``, or
    002 (3.14) with multipliers when ``constraint`` is given; the controller reads the full state
    through the plant's reduction map (as an engine loop does, but continuously).

    Returns ``(TrackingRun, Trajectory)``: the run's samples and the full-order trajectory
    (charts, momenta) of the controlled system.
    """
    model, D = plant.model, plant.model.D
    z_d, ch_d = plant.reduce(qd0, vd0)
    n = plant.n_state
    st = {"centers": {}, "d": ch_d}
    W = report_metric(plant.out, report_length)

    def control(t, q, v, zd):
        zr, ch = plant.reduce(q, v, st["centers"])
        ioc = plant.io(zr, ch)
        iod = plant.io(zd, st["d"])
        ud = np.asarray(u_d(t, *plant.actuated_state(zd, iod)), float)
        u = ctl.inputs(ioc, iod.r, iod.xi, iod.output_acceleration(ud))
        return ioc, iod, ud, u

    def rhs(t, z):
        q, p, zd = z[:D], z[D:2 * D], z[2 * D:2 * D + n]
        box = {}

        def tau(v):
            box["io"] = control(t, q, v, zd)
            return plant.U @ box["io"][3]
        if constraint is None:
            v = legendre_inverse(model, q, p, st["centers"])
            qd, pd = hamilton_rhs(model, q, p, st["centers"], tau(v))
        else:
            qd, pd, _ = constrained_rhs(model, constraint, q, p, tau)
        ioc, iod, ud, u = box["io"]
        ve = ctl.velocity_error(ioc.r, ioc.xi, iod.r, iod.xi)
        return np.concatenate([qd, pd, plant.rhs(zd, st["d"], iod, ud), [float(ve @ ctl.K_D @ ve)]])

    events, handlers = [], []
    if constraint is None:
        evs, targets = euler_events(model)
        for e, (i, fac, a) in zip(evs, targets):
            def h(z, i=i, fac=fac):
                z = z.copy()
                z[:D], z[D:2 * D], st["centers"] = recenter(model, z[:D], z[D:2 * D], st["centers"], i, fac)
                return z
            events.append(e)
            handlers.append(h)
    for e, h in plant.events(2 * D, lambda: st["d"]):
        events.append(e)
        handlers.append(h)
    ts = sample_times(duration, sample_dt)
    z0 = np.concatenate([np.asarray(q0, float), legendre(model, q0, v0), z_d, [0.0]])
    out, snaps, _ = integrate_segments(rhs, z0, ts, events, lambda k, t, z: handlers[k](np.asarray(z, float)),
                                       lambda: (dict(st["centers"]), st["d"].copy()), rtol, atol)
    S = len(ts)
    tr = finish_trajectory(model, ts, out[:, :D], out[:, D:2 * D], [c for c, _ in snaps])
    err, V, us, uds = np.empty(S), np.empty(S), np.empty((S, plant.U.shape[1])), np.empty((S, plant.U.shape[1]))
    zs, ves = np.empty((S, plant.out.dim)), np.empty((S, plant.out.dim))
    for s in range(S):
        st["centers"], st["d"] = snaps[s]
        ioc, iod, ud, u = control(ts[s], tr.q[s], tr.v[s], out[s, 2 * D:2 * D + n])
        _, zs[s] = ctl.error(ioc.r, iod.r)
        err[s] = tracking_error(plant.out, zs[s], W)
        ves[s] = ctl.velocity_error(ioc.r, ioc.xi, iod.r, iod.xi)
        V[s] = ctl.lyapunov(ioc.r, ioc.xi, iod.r, iod.xi)
        us[s], uds[s] = u, ud
    viol = (None if constraint is None else
            np.array([np.max(np.abs(constraint.violation(q, v))) for q, v in zip(tr.q, tr.v)]))
    run = TrackingRun(ts, err, V, out[:, -1], us, zs, ves, tr.com, tr.quat, tr.energy, tr.momentum, uds,
                      list(tr.recharts), violation=viol)
    return run, tr
