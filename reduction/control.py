"""Output tracking in the reduced phase space (paper 002 §§3-6): output groups, error function,
input-output linearization, inverse dynamics and the feed-forward PD law of 002 Theorem 3.

Output manifold (002 §3.1, CON5).  Each extremity is a body frame ``FK_i(q) = X_i r_cm,i o_i``
(002 (3.15); ``o_i`` an optional fixed offset in the COM frame) and contributes one factor of
the output group R, a Lie subgroup of P_e = SE(3) x ... x SE(3):

* ``pose``: R_i = SE(3) itself, element the 4x4 pose, algebra coordinates the body twist (v, w);
* ``position``: R_i = the translations along k orthonormal world directions P (k x 3), an abelian
  subgroup; the projection is ``r_i(R, p) = P p`` and ``E_i (v, w) = P R v`` 002 (5.29).

Algebra coordinates are concatenated over the factors (``n_o`` in all).  Error, Theta, Ad and ad
act factor by factor (block-diagonal); on an abelian factor exp^-1, Theta and Ad are the identity
and ad is zero, so r_e = gamma - r (002 §7).

Error function 002 (4.22) with the metric K_P on the output algebra: ``E_r(r, gamma) = 1/2 z^T K_P z``,
``z = exp^-1(r^-1 gamma)``.  Its differentials, left-trivialised (derived; they agree with 002 (4.24)
once Theta is read as the *left*-trivialised tangent of exp, see below):

    T*_e L_gamma d_2E = Theta^-T K_P z,      T*_e L_r d_1E = -Ad*_{r_e^-1} Theta^-T K_P z,
    Theta := Theta(r_e) = exp(z)^-1 d exp(z) = int_0^1 Ad_{exp(-s z)} ds = lie.se3_left_jacobian(-z).

Print versus derivation: 002 §4.1 defines Theta(r_e) = int_0^1 Ad_{exp(s z)} ds and, in the same
breath, T exp = T L_{exp} Theta.  These are incompatible: int Ad_{exp(s z)} is the *right*-
trivialised tangent (lie.se3_left_jacobian(z)).  002 (4.24), the compatibility 002 (4.27) and 002 Lemma 1
hold with the left-trivialised one, which is what is used here (checked in tests/test_control.py).

Transport 002 (4.25), left-trivialised: ``r^-1 Gamma_(r, gamma)(gamma eta) = Ad_{r_e} eta``; the
velocity error 002 (4.26)/(6.45) is ``v_e = r^-1 r' - Ad_{r_e}(gamma^-1 gamma')``.

Input-output linearization (002 §5).  In the reduced coordinates ``(q_check, p_check)`` (holonomic:
``(q~_1, qbar; pbar)``, Chaplygin: ``(q^; p^)``) the left-trivialised velocity
``tau_check = (xi_b, qbar')`` (002 (5.31)/(5.32); base body velocity in the coefficients of the
root's algebra basis, then the shape's chart rates) and the output velocity
``r^-1 r' = j_q tau_check`` 002 (5.30), so along the flow

    d/dt (r^-1 r') = (dj/dq (T_e L_q tau)) tau + j (dtau/dq_check q_check' + dtau/dp_check p_check')     002 (5.39)

with ``q_check' = qcheck(q_check, p_check)`` 002 (5.35)-(5.38) and ``p_check' = pcheck + U_red u``:
``pcheck`` is the reduced vector field's momentum part at zero input and ``U_red`` the reduced
control directions (002 Remark 8; the paper's reduced input is ``u_check = -U_red u`` because 002 (5.33)
writes ``pbar' = ... - u_bar``).  Every term is exact: dj/dq from the Maurer-Cartan structure
(``dS_a/dt = [U_a, S_a]``, the same structure as :mod:`redham.reduction.model`), d tau / d q_check from
``dK/dt`` by :func:`redham.reduction.model.kinetic_gradient_bilinear` and ``d(Ad*_chi mu)/dt =
ad*_{Z^b q~_1'} Ad*_chi mu``.  Inverse dynamics 002 (5.40) solves ``drift + B u = nu`` for u, with
``drift`` the input-free part and ``B = j (dtau/dp) U_red`` the decoupling matrix (n_o x n_c,
square by CON7).

Control law (002 Theorem 3, 002 (6.41)-(6.44)) with ``I`` the Lyapunov metric (identity by default):

    nu    = nu_P + nu_D + nu_FF,
    nu_P  = -I^-1 T*_e L_r d_1E = I^-1 Ad*_{r_e^-1} Theta^-T K_P z,      nu_D = -I^-1 K_D v_e,
    nu_FF = -ad_{r^-1 r'} Ad_{r_e}(gamma^-1 gamma') + Ad_{r_e} d/dt(gamma^-1 gamma').

Print versus derivation: 002 (6.44) prints ``+ad_{r^-1 r'} Ad_{r_e}(gamma^-1 gamma')``.  With the
bracket ad_x y = [x, y] (the matrix commutator, lie.ad) one has
``d/dt Ad_{r_e} eta = -ad_{r^-1 r'} Ad_{r_e} eta + Ad_{r_e} eta'`` (write Ad_{r_e} eta =
r^-1 (gamma eta gamma^-1) r and differentiate), so ``v_e' = nu_PD`` -- the step the proof of
002 Theorem 3 takes -- needs the minus sign; with the printed sign the Lyapunov function 002 (6.46),
``V_L = E_r + 1/2 |v_e|_I^2``, is not monotone (tests).  With the minus sign
``dV_L/dt = -v_e^T K_D v_e`` exactly.  Near r_e = e the closed loop is, per channel of diagonal
gains, ``z'' + K_D z' + K_P z = 0``; for an abelian output it is exactly that (002 §7).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from . import lie
from .model import MultibodyModel, Kinematics, body_twists, kinematics, kinetic_gradient_bilinear

#: Decoupling matrices whose reciprocal condition number falls below this are refused: the
#: configuration is at (or numerically at) a singularity of j_q (002 Remark 6), where 002 (5.40) has no
#: unique solution and the computed input would be dominated by round-off amplified ~1/rcond.
DECOUPLING_RCOND = 1e-10


# --------------------------------------------------------------------------- the output group

class _Pose:
    """R_i = SE(3): element the 4x4 pose, algebra coordinates the body twist (v, w)."""

    abelian = False

    def __init__(self, e):
        self.dim = 6

    def element(self, g):
        return g

    def error(self, a, b):                       # a^-1 b
        return lie.se3_inv(a) @ b

    def log(self, x):
        return lie.se3_log(x)

    def exp_right(self, a, xi):
        return a @ lie.se3_exp(xi)

    def Ad(self, x):
        return lie.Ad(x)

    def ad(self, xi):
        return lie.ad(xi)

    def theta(self, z):                          # left-trivialised tangent of exp (module docstring)
        return lie.se3_left_jacobian(-z)

    def theta_inv(self, z):
        return lie.se3_left_jacobian_inv(-z)

    def algebra_basis(self):
        return np.eye(6)

    def project(self, g, J, xi_b, bias_b):       # E_i of 002 (5.29): identity
        return J, xi_b, bias_b


class _Orientation(_Pose):
    """R_i = SO(3) = {(R, 0)} in SE(3), projection (R, p) -> R, E_i (v, w) = w."""

    def __init__(self, e):
        self.dim = 3

    def element(self, g):
        return g[:3, :3].copy()

    def error(self, a, b):
        return a.T @ b

    def log(self, x):
        return lie.so3_log(x)

    def exp_right(self, a, xi):
        return a @ lie.so3_exp(xi)

    def Ad(self, x):
        return np.asarray(x, float)

    def ad(self, xi):
        return lie.hat3(xi)

    def theta(self, z):
        return lie.so3_left_jacobian(-z)

    def theta_inv(self, z):
        return lie.so3_left_jacobian_inv(-z)

    def algebra_basis(self):
        return np.vstack([np.zeros((3, 3)), np.eye(3)])

    def project(self, g, J, xi_b, bias_b):
        return J[3:], xi_b[3:], bias_b[3:]


class _Position:
    """R_i = translations along k orthonormal world directions P (abelian): r_i = P p, E_i (v, w) = P R v."""

    abelian = True

    def __init__(self, e):
        self.P = np.asarray(e.axes, float).reshape(-1, 3)
        self.dim = self.P.shape[0]

    def element(self, g):
        return self.P @ g[:3, 3]

    def error(self, a, b):
        return np.asarray(b, float) - np.asarray(a, float)

    def log(self, x):
        return np.asarray(x, float)

    def exp_right(self, a, xi):
        return np.asarray(a, float) + xi

    def Ad(self, x):
        return np.eye(self.dim)

    def ad(self, xi):
        return np.zeros((self.dim, self.dim))

    def theta(self, z):
        return np.eye(self.dim)

    def theta_inv(self, z):
        return np.eye(self.dim)

    def algebra_basis(self):
        return np.vstack([self.P.T, np.zeros((3, self.dim))])

    def project(self, g, J, xi_b, bias_b):
        PR = self.P @ g[:3, :3]
        return PR @ J[:3], PR @ xi_b[:3], PR @ (lie.cross(xi_b[3:], xi_b[:3]) + bias_b[:3])


OUTPUT_KINDS = {"pose": _Pose, "orientation": _Orientation, "position": _Position}


@dataclass(frozen=True)
class Extremity:
    """One factor of the output: a body frame and the subgroup of SE(3) whose motion is controlled.

    ``kind``: ``"pose"`` (all of SE(3)), ``"orientation"`` (SO(3) = {(R, 0)}, projection
    (R, p) -> R) or ``"position"`` (translations along the orthonormal rows of ``axes``, world
    directions).  ``offset`` is the frame in the body's COM frame (identity by default).
    """

    body: str
    kind: str = "pose"
    axes: tuple = ()
    offset: tuple | None = None

    def offset_matrix(self) -> np.ndarray:
        return np.eye(4) if self.offset is None else np.asarray(self.offset, float)


def _factor(model: MultibodyModel, e: Extremity):
    model.body_index(e.body)
    if e.kind not in OUTPUT_KINDS:
        raise ValueError(f"output of body {e.body!r}: unknown kind {e.kind!r}; kinds: {', '.join(OUTPUT_KINDS)}")
    if e.kind == "position":
        P = np.asarray(e.axes, float).reshape(-1, 3)
        if P.shape[0] == 0 or P.shape[0] > 3 or not np.allclose(P @ P.T, np.eye(P.shape[0]), atol=1e-12):
            raise ValueError(f"position output of body {e.body!r}: axes must be 1 to 3 orthonormal world "
                             f"directions, got {P.tolist()}")
    return OUTPUT_KINDS[e.kind](e)


class OutputGroup:
    """The output manifold R = R_1 x ... x R_ne, a Lie subgroup of P_e (CON5), and its group operations.

    An element is a tuple with one entry per factor (a 4x4 pose, a 3x3 rotation or a k-vector).
    Algebra elements and covectors are concatenated arrays of length ``dim`` (= n_o); the
    operators are block-diagonal over the factors.
    """

    def __init__(self, model: MultibodyModel, extremities):
        self.model = model
        self.extremities = tuple(extremities)
        if not self.extremities:
            raise ValueError("the output needs at least one extremity")
        self.factors = [_factor(model, e) for e in self.extremities]
        self.bodies = [model.body_index(e.body) for e in self.extremities]
        dims = [f.dim for f in self.factors]
        self.dim = int(sum(dims))
        self.slices = [slice(int(s), int(s + d)) for s, d in zip(np.cumsum([0] + dims[:-1]), dims)]
        self.abelian = all(f.abelian for f in self.factors)
        self.check_subgroup()

    def check_subgroup(self) -> None:
        """CON5: each factor's algebra is closed under the bracket of se(3) (so R is a Lie subgroup)."""
        for e, f in zip(self.extremities, self.factors):
            B = f.algebra_basis()
            br = lie.bracket(B.T[:, None, :], B.T[None, :, :]).reshape(-1, 6).T
            resid = br - B @ np.linalg.lstsq(B, br, rcond=None)[0]
            if np.linalg.norm(resid) > 1e-12 * max(1.0, np.linalg.norm(br)):
                raise ValueError(f"CON5: the output of body {e.body!r} is not a Lie subgroup of SE(3) "
                                 f"(its algebra is not closed under the bracket)")

    # ------------------------------------------------------------------ group operations, factor-wise
    def error_element(self, r, gamma) -> tuple:
        """The output pose error r_e = r^-1 gamma 002 (4.22)."""
        return tuple(f.error(a, b) for f, a, b in zip(self.factors, r, gamma))

    def log(self, r_e) -> np.ndarray:
        """exp^-1(r_e) in algebra coordinates."""
        return np.concatenate([f.log(x) for f, x in zip(self.factors, r_e)])

    def exp_right(self, r, xi) -> tuple:
        """``r exp(xi)``."""
        return tuple(f.exp_right(a, xi[sl]) for f, a, sl in zip(self.factors, r, self.slices))

    def _blocks(self, name, args) -> np.ndarray:
        out = np.zeros((self.dim, self.dim))
        for f, sl, a in zip(self.factors, self.slices, args):
            out[sl, sl] = getattr(f, name)(a)
        return out

    def Ad(self, r_e) -> np.ndarray:
        return self._blocks("Ad", r_e)

    def ad(self, xi) -> np.ndarray:
        return self._blocks("ad", [xi[sl] for sl in self.slices])

    def theta(self, z) -> np.ndarray:
        """Theta(r_e) of 002 (4.24): the left-trivialised tangent of exp at z = exp^-1(r_e)."""
        return self._blocks("theta", [z[sl] for sl in self.slices])

    def theta_inv(self, z) -> np.ndarray:
        return self._blocks("theta_inv", [z[sl] for sl in self.slices])


# --------------------------------------------------------------------------- kinematics of the extremities

@dataclass
class OutputKinematics:
    """Forward kinematics 002 (3.15) and the Jacobians 002 (5.29)-(5.30) at one configuration and velocity.

    ``j`` maps tau_check (D,) to the output velocity r^-1 r' (n_o,); ``bias`` is
    ``(dj/dq (T_e L_q tau)) tau``, the output acceleration at zero d tau / dt.
    """

    r: tuple
    j: np.ndarray
    xi: np.ndarray
    bias: np.ndarray
    J_body: list          # per extremity: body Jacobian J_i^0 (6, D), the paper's J_q before E_q


def coordinate_accelerations(model: MultibodyModel, kin: Kinematics, tau: np.ndarray, n_group: int) -> np.ndarray:
    """``[U_a, S_a] tau_a`` per coordinate (D, 6): the spatial twist derivatives at fixed tau.

    ``dS_a/dt = [U_a, S_a]`` with ``U_a`` the spatial twist of the frame that coordinate a moves
    relative to (the parent body plus the coordinates of the same joint before a, the
    Maurer-Cartan structure of the product-of-exponentials chart).  The first ``n_group``
    coordinates of the root are left-trivialised velocities of a group (S_a = Ad_g X_a): their
    S_a evolve by ``[V_G, S_a]`` and contribute ``[V_G, V_G] = 0``, so they are zero here.
    """
    S = kin.S
    s = (S * tau).T                                              # (D, 6) per-coordinate spatial twists
    V = body_twists(model, kin, tau)                             # (N, 6)
    k = model.joint_of_coord
    cums = np.cumsum(s, axis=0) - s
    within = cums - cums[model.start[k]]
    par = model.parent[k]
    U = np.where((par >= 0)[:, None], V[np.maximum(par, 0)], 0.0) + within
    acc = lie.bracket(U, S.T) * tau[:, None]
    acc[:n_group] = 0.0
    return acc


def output_kinematics(out: OutputGroup, kin0: Kinematics, tau: np.ndarray, n_group: int,
                      world: np.ndarray) -> OutputKinematics:
    """FK, j_q, r^-1 r' and the bias (dj/dq tau) tau of every extremity.

    ``kin0`` is evaluated with the symmetry group at its identity (the Jacobians are
    G-invariant, 002 §5) and ``world`` is the world element of the root's G factor, so that the
    world poses are ``world @ kin0.g``.
    """
    model = out.model
    acc = coordinate_accelerations(model, kin0, tau, n_group)
    path = model.Ph[:, model.joint_of_coord]                      # (N, D): coordinate a on B_i's path
    rs, js, xis, biases, Jb = [], [], [], [], []
    for e, f, i in zip(out.extremities, out.factors, out.bodies):
        g0 = kin0.g[i] @ e.offset_matrix()
        Adgi = lie.Ad_inv(g0)
        J = Adgi @ (kin0.S * path[i])                             # J_i^0 (6, D)
        xi_b = J @ tau
        bias_b = Adgi @ (path[i] @ acc)                           # body-frame derivative at fixed tau
        gw = world @ g0
        j_i, xi_i, bias_i = f.project(gw, J, xi_b, bias_b)
        Jb.append(J)
        rs.append(f.element(gw))
        js.append(j_i)
        xis.append(xi_i)
        biases.append(bias_i)
    return OutputKinematics(tuple(rs), np.vstack(js), np.concatenate(xis), np.concatenate(biases), Jb)


# --------------------------------------------------------------------------- the input-output linearized form

@dataclass
class IOForm:
    """The input-output linearized form 002 (5.39) at one reduced state.

    ``d/dt (r^-1 r') = drift + B u`` for original inputs u (generalised-force magnitudes along
    the control directions U, so the force on Q is ``U u``).
    """

    r: tuple                 # the output FK(q) 002 (3.16)
    xi: np.ndarray           # r^-1 r' = j tau_check 002 (5.30)
    j: np.ndarray            # j_q (n_o, D) 002 (5.29)
    tau: np.ndarray          # tau_check (D,) 002 (5.31)/(5.32)
    dtau_dp: np.ndarray      # d tau_check / d p_check (D, n_p)
    dtau_dq_qdot: np.ndarray  # (d tau_check / d q_check) qcheck (D,)
    qcheck: np.ndarray       # q_check' at the state 002 (5.35)-(5.38)
    pcheck: np.ndarray       # p_check' at zero input 002 (5.39)
    bias: np.ndarray         # (dj/dq (T_e L_q tau)) tau (n_o,)
    U_red: np.ndarray        # reduced control directions (n_p, n_c): p_check' = pcheck + U_red u
    terms: object = None     # the reduced system's terms at the state

    @property
    def drift(self) -> np.ndarray:
        """The input-free part of 002 (5.39)."""
        return self.bias + self.j @ (self.dtau_dq_qdot + self.dtau_dp @ self.pcheck)

    @property
    def B(self) -> np.ndarray:
        """The decoupling matrix ``j (d tau / d p_check) U_red`` (n_o, n_c)."""
        return self.j @ self.dtau_dp @ self.U_red

    def output_acceleration(self, u) -> np.ndarray:
        """d/dt (r^-1 r') for inputs u 002 (5.39)."""
        return self.drift + self.B @ np.asarray(u, float)

    def paper_input(self, u) -> np.ndarray:
        """The paper's reduced input u_check = -U_red u (the sign of 002 (5.33)/(5.34))."""
        return -self.U_red @ np.asarray(u, float)


def _Kdot_products(model, kin0, rate_rows: slice, rate: np.ndarray, ys: list[np.ndarray]) -> list[np.ndarray]:
    """``Kdot y = sum_a rate_a dK/dq_a y`` for each y, differentiating along the coordinates ``rate_rows``."""
    D = model.D
    X = np.tile(np.eye(D), (1, len(ys)))
    Y = np.concatenate([np.repeat(y[:, None], D, axis=1) for y in ys], axis=1)
    G = kinetic_gradient_bilinear(model, kin0, X, Y)[rate_rows]   # G[a, n D + i] = d (K y_n)_i / d q_a
    Gr = rate @ G
    return [Gr[n * D:(n + 1) * D] for n in range(len(ys))]


def holonomic_io(sys, out: OutputGroup, qt1, qbar, pbar, q1_world, U_red, centers=None,
                 center=np.eye(4)) -> IOForm:
    """002 (5.39) for the symplectically reduced system ``sys`` (:class:`redham.reduction.reduced.ReducedSystem`).

    The state is ``(q~_1, qbar, pbar)`` with the section's centre ``center`` and the shape charts'
    ``centers``; ``q1_world`` is the first joint's world element (for FK; the Jacobians are
    Q_1-invariant).  tau_check = (xi_b, qbar') with xi_b = K11^-1 Ad*_chi mu - A qbar' 002 (5.31).
    """
    model, k, ns = sys.model, sys.k, sys.ns
    tm = sys.terms(qt1, qbar, pbar, centers, center)
    kin0 = sys.shape_kinematics(qbar, centers)
    w, A = tm.w, tm.A
    tau = np.concatenate([tm.xi_b, w])
    Kbar_inv = np.linalg.inv(tm.Kbar)
    dtau_dp = np.vstack([-A @ Kbar_inv, Kbar_inv])
    # d tau / d q_check along q_check' = (q~_1', qbar') at fixed pbar
    if sys.n1:
        _, T = sys.section.evaluate(np.asarray(qt1, float))
        zeta = sys.bpinv @ (lie.Ad_inv(center) @ T) @ tm.qt1_dot   # chi^-1 chi' in b-coordinates
    else:
        zeta = np.zeros(k)
    m_dot = np.einsum("ija,i,a->j", sys.c, zeta, tm.m)            # ad*_zeta m
    u_h = np.concatenate([-A @ w, w])
    n0 = np.concatenate([tm.nu, np.zeros(ns)])
    Kd_h, Kd_n = _Kdot_products(model, kin0, slice(k, None), w, [u_h, n0])
    K11_cho = scipy.linalg.cho_factor(tm.K11)
    nu_dot = scipy.linalg.cho_solve(K11_cho, m_dot - Kd_n[:k])
    Adot_w = scipy.linalg.cho_solve(K11_cho, Kd_h[:k])
    w_dot = -Kbar_inv @ (Kd_h[k:] - tm.K1s.T @ Adot_w)
    dtau_dq_qdot = np.concatenate([nu_dot - Adot_w - A @ w_dot, w_dot])
    ok = output_kinematics(out, kin0, tau, k, q1_world)
    return IOForm(ok.r, ok.xi, ok.j, tau, dtau_dp, dtau_dq_qdot, np.concatenate([tm.qt1_dot, w]), tm.pbar_dot,
                  ok.bias, np.asarray(U_red, float), tm)


def chaplygin_io(csys, out: OutputGroup, thG, qhat, phat, U_red) -> IOForm:
    """002 (5.39) for the Chaplygin-reduced system ``csys`` (:class:`redham.reduction.chaplygin.ChaplyginSystem`).

    tau_check = (xi, q^') with xi = -A^ q^' (002 (5.32) with G = the group of the root's leading
    factors) and q^' = FL^-1 p^ 002 (5.37); d tau / d q^ at fixed p^ uses the exact dA^ and dK/dt.
    """
    model, k, n = csys.model, csys.k, csys.n
    tm = csys.terms(qhat, phat)
    kin0 = kinematics(model, csys.lift(qhat))
    A, qd = tm.A, tm.qdot
    C = np.vstack([-A, np.eye(n)])
    FL_inv = np.linalg.inv(tm.FL)
    tau = np.concatenate([tm.xi, qd])
    dtau_dp = C @ FL_inv
    Adot = np.einsum("aij,j->ai", tm.dA, qd)                      # d A^ / dt
    u = C @ qd
    (Kd_u,) = _Kdot_products(model, kin0, slice(k, None), qd, [u])
    Ku = tm.K @ u
    Cdot_q = np.concatenate([-Adot @ qd, np.zeros(n)])
    FLdot_q = -Adot.T @ Ku[:k] + C.T @ Kd_u + C.T @ (tm.K @ Cdot_q)       # (C'^T K C + C^T K' C + C^T K C') q^'
    qdd = -FL_inv @ FLdot_q
    dtau_dq_qdot = np.concatenate([-Adot @ qd - A @ qdd, qdd])
    g, _ = csys.group_element(np.asarray(thG, float))
    r0 = model.joints[0].pose
    ok = output_kinematics(out, kin0, tau, k, r0 @ g @ lie.se3_inv(r0))
    return IOForm(ok.r, ok.xi, ok.j, tau, dtau_dp, dtau_dq_qdot, qd, tm.pdot, ok.bias, np.asarray(U_red, float), tm)


# --------------------------------------------------------------------------- inputs and the CON checks

def check_inputs(model: MultibodyModel, U: np.ndarray, generators: np.ndarray, n_o: int, group: str) -> np.ndarray:
    """CON2, CON4 and CON7 for control directions U (D, n_c) (columns: generalised-force directions).

    ``generators`` (D, dim G) are the infinitesimal generators xi_Q of the symmetry at a
    configuration; CON2 asks U_i(xi_Q) = 0.  Raises ValueError naming the violated condition.
    """
    U = np.atleast_2d(np.asarray(U, float))
    D = model.D
    if U.shape[0] != D:
        raise ValueError(f"control directions must have one row per coordinate ({D}), got shape {U.shape}")
    n_c = U.shape[1]
    if n_c == 0 or np.linalg.matrix_rank(U, tol=1e-10 * max(1.0, np.abs(U).max())) < n_c:
        raise ValueError(f"the {n_c} control directions are not linearly independent")
    overlap = U.T @ generators
    if np.linalg.norm(overlap) > 1e-12 * max(1.0, np.linalg.norm(U)) * max(1.0, np.linalg.norm(generators)):
        bad = int(np.argmax(np.linalg.norm(overlap, axis=1)))
        raise ValueError(f"CON2: control input {bad} acts along the orbits of the symmetry {group} "
                         f"(U_i(xi_Q) = {np.round(overlap[bad], 12).tolist()} != 0): the first joint must be unactuated")
    if not (D >= n_c >= n_o):
        raise ValueError(f"CON4: need dim Q = {D} >= n_c = {n_c} >= n_o = {n_o}"
                         + (": fewer independent inputs than output dimensions" if n_c < n_o else ""))
    if n_c != n_o:
        raise ValueError(f"CON7: the output dimension n_o = {n_o} must equal the number of inputs n_c = {n_c} "
                         f"(002 Remark 5: with n_o < n_c the inverse dynamics 002 (5.40) has no unique solution)")
    return U


def actuated(model: MultibodyModel, coordinates) -> np.ndarray:
    """Control directions U (D, n_c): one unit generalised force per named coordinate (``"J2.thetaX"``)
    or per joint name (all of that joint's coordinates)."""
    cols = []
    for name in coordinates:
        if name in model.coordinate_names:
            cols.append(model.coordinate_names.index(name))
        else:
            sl = model.coords(model.joint_index(name))
            cols.extend(range(sl.start, sl.stop))
    U = np.zeros((model.D, len(cols)))
    U[cols, np.arange(len(cols))] = 1.0
    return U


# --------------------------------------------------------------------------- the controller of 002 Theorem 3

def gains_from_roots(roots) -> tuple[np.ndarray, np.ndarray, float]:
    """Diagonal K_P, K_D placing each channel's closed-loop roots (s1, s2) (z'' + kd z' + kp z = 0).

    Returns ``(K_P, K_D, designed_rate)`` with the designed rate the slowest real part over all
    channels, ``min |Re s|``.  Real roots must be distinct (no critical damping) and negative.
    """
    roots = np.asarray(roots, complex).reshape(-1, 2)
    kp, kd = [], []
    for s1, s2 in roots:
        if s1.real >= 0 or s2.real >= 0:
            raise ValueError(f"closed-loop roots {s1}, {s2} are not in the open left half-plane")
        if abs(s1 - s2) < 1e-9 * max(abs(s1), 1.0):
            raise ValueError(f"closed-loop roots {s1}, {s2} coincide (critically damped)")
        if abs((s1 + s2).imag) > 1e-12 or abs((s1 * s2).imag) > 1e-12:
            raise ValueError(f"closed-loop roots {s1}, {s2} are not a real or conjugate pair")
        kp.append((s1 * s2).real)
        kd.append(-(s1 + s2).real)
    return np.diag(kp), np.diag(kd), float(np.min(np.abs(roots.real)))


class TrackingController:
    """The feed-forward PD law of 002 Theorem 3 on an output group, with gains K_P, K_D and metric I."""

    def __init__(self, out: OutputGroup, K_P, K_D, I=None):
        self.out = out
        n = out.dim
        self.K_P, self.K_D = np.asarray(K_P, float), np.asarray(K_D, float)
        self.I = np.eye(n) if I is None else np.asarray(I, float)
        for name, M in (("K_P", self.K_P), ("K_D", self.K_D), ("I", self.I)):
            if M.shape != (n, n) or not np.allclose(M, M.T) or np.linalg.eigvalsh(M)[0] <= 0:
                raise ValueError(f"{name} must be a symmetric positive-definite {n}x{n} matrix")
        self.I_inv = np.linalg.inv(self.I)

    # ------------------------------------------------------------------ 002 (4.22)-(4.26)
    def error(self, r, gamma) -> tuple[tuple, np.ndarray]:
        r_e = self.out.error_element(r, gamma)
        return r_e, self.out.log(r_e)

    def error_function(self, r, gamma) -> float:
        """E_r 002 (4.22) with the metric K_P."""
        _, z = self.error(r, gamma)
        return 0.5 * float(z @ self.K_P @ z)

    def d1E(self, r, gamma) -> np.ndarray:
        """``T*_e L_r d_1 E_r(r, gamma) = -Ad*_{r_e^-1} Theta^-T K_P z``."""
        r_e, z = self.error(r, gamma)
        return -(self.out.theta_inv(z) @ np.linalg.inv(self.out.Ad(r_e))).T @ (self.K_P @ z)

    def d2E(self, r, gamma) -> np.ndarray:
        """``T*_e L_gamma d_2 E_r(r, gamma) = Theta^-T K_P z`` 002 (4.24)."""
        _, z = self.error(r, gamma)
        return self.out.theta_inv(z).T @ (self.K_P @ z)

    def transport(self, r, gamma) -> np.ndarray:
        """Gamma_(r, gamma) 002 (4.25), left-trivialised at both ends: gamma^-1 gamma' -> r^-1 Gamma(gamma')."""
        return self.out.Ad(self.out.error_element(r, gamma))

    def velocity_error(self, r, xi_r, gamma, xi_g) -> np.ndarray:
        """v_e = r^-1 r' - Ad_{r_e}(gamma^-1 gamma') 002 (4.26)/(6.45)."""
        return np.asarray(xi_r, float) - self.transport(r, gamma) @ np.asarray(xi_g, float)

    def lyapunov(self, r, xi_r, gamma, xi_g) -> float:
        """V_L = E_r + 1/2 |v_e|_I^2 002 (6.46)."""
        ve = self.velocity_error(r, xi_r, gamma, xi_g)
        return self.error_function(r, gamma) + 0.5 * float(ve @ self.I @ ve)

    # ------------------------------------------------------------------ 002 (6.42)-(6.44)
    def nu(self, r, xi_r, gamma, xi_g, dxi_g, ff_sign: float = -1.0) -> np.ndarray:
        """nu = nu_P + nu_D + nu_FF.  ``ff_sign = +1`` reproduces the printed 002 (6.44) (tests only)."""
        Ad = self.transport(r, gamma)
        ve = np.asarray(xi_r, float) - Ad @ xi_g
        nu_P = -self.I_inv @ self.d1E(r, gamma)
        nu_D = -self.I_inv @ (self.K_D @ ve)
        Adxi = Ad @ xi_g
        nu_FF = ff_sign * (self.out.ad(np.asarray(xi_r, float)) @ Adxi) + Ad @ dxi_g
        return nu_P + nu_D + nu_FF

    def inputs(self, io: IOForm, gamma, xi_g, dxi_g, ff_sign: float = -1.0) -> np.ndarray:
        """The original inputs u 002 (6.41) lifted by 002 Remark 8: the solution of ``drift + B u = nu``."""
        nu = self.nu(io.r, io.xi, gamma, xi_g, dxi_g, ff_sign)
        return inverse_dynamics(io, nu)


def inverse_dynamics(io: IOForm, target: np.ndarray) -> np.ndarray:
    """Solve 002 (5.40): the inputs u with ``d/dt (r^-1 r') = target``; refuses a singular decoupling matrix."""
    B = io.B
    if B.shape[0] != B.shape[1]:
        raise ValueError(f"CON7: the decoupling matrix is {B.shape[0]}x{B.shape[1]}, not square")
    lu = scipy.linalg.lu_factor(B)
    s = np.linalg.svd(B, compute_uv=False)
    if s[-1] < DECOUPLING_RCOND * s[0]:
        raise ValueError(f"the decoupling matrix j dtau/dp U is singular here (singular values {s.tolist()}): "
                         "the configuration is at a singularity of j_q or the trajectory is infeasible (CON3)")
    return scipy.linalg.lu_solve(lu, np.asarray(target, float) - io.drift)
