"""Symplectic reduction at a momentum value mu (paper 001 §5, Thm 5.4; paper 002 §2.1, Thm 1).

Coordinates.  The first joint's element is ``q_1 = h chi(q~_1)`` with h in
G_mu and ``chi`` a section of Q_1 -> G_mu\\Q_1 (:func:`redham.reduction.symmetry.section_chart`,
a product of exponentials of a complement C~ of g_mu, right-multiplied by a
centre c so that it can be re-centred); the shape is ``qbar`` (joints 2..N in
their charts) with momenta ``pbar``.  Base velocities are written in the
coefficients of the basis b of g = Lie(Q_1) (world frame).

With ``Kbar`` the metric at ``q_1 = e`` in (left-trivialised base, shape)
coordinates (001 Lemma 5.2), blocks ``K11, K1s, Kss``, the connection
``A = K11^-1 K1s`` (001 (5.29)), ``m = Ad*_chi mu`` and ``nu = K11^-1 m``, the
reduced Hamiltonian 001 (5.36) / 002 (2.6) takes the amended-potential form

    H~(q~_1, qbar, pbar) = 1/2 pbar^T (Kss - K1s^T A)^-1 pbar + 1/2 m^T K11^-1 m + V,

(the cross term of 001 (5.36) vanishes because (0, pbar) annihilates vertical
vectors and FL^-1 of (m, A^T m) is the vertical (nu, 0)).  The 2-form is
``Omega_can - E_mu`` with ``E_mu = d(sigma* alpha_mu)``, sigma(q~) = (chi(q~_1), qbar):
its coefficients Gamma_ij = d a_j / d q~_i - d a_i / d q~_j (docs/design.md) are,
with ``Z^s`` / ``Z^b`` the right / left-trivialised tangents of chi,

    Gamma_(1i,1j) = <mu, [Z^s_i, Z^s_j]>          (Maurer-Cartan of chi; the KKS form on the orbit)
    Gamma_(1i,sl) = <m, [Z^b_i, A_l]>
    Gamma_(sk,sl) = beta_kl - beta_lk,  beta_kl = <m, dA_l/dqbar_k> = (nu, 0)^T (dK/dqbar_k) hl(e_l),

and the equations 002 (2.7) are  qbar' = dH~/dpbar;  Gamma_11 q~_1' = dH~/dq~_1 - Gamma_1s qbar';
pbar' = -dH~/dqbar - Gamma_1s^T q~_1' - Gamma_ss^T qbar'.  Every derivative is exact: the
shape derivatives of K come from :func:`redham.reduction.model.kinetic_gradient_bilinear`, the
q~_1 derivatives from ``d m / d q~_1j = ad*_{Z^b_j} m``.  Reconstruction (paper 002
(3.18)) integrates ``q_1' = q_1 xi_b`` with the base body velocity ``xi_b = nu - A qbar'``,
which is G-invariant and so computed at sigma(q~).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from . import lie
from .compiled import CompiledReduced, compiled_kernel
from .integrate import ATOL, RTOL, Trajectory, euler_events, integrate_segments, recenter_chart, sample_times
from .model import (MultibodyModel, _cho_solve, _cholesky, _gradient_factors, _joint_arrays, _momentum_jacobians,
                    joint_values, kinematics, kinematics_of_joints, kinetic_gradient_bilinear, metric_from_kinematics,
                    potential, potential_gradient, spatial_momentum)
from .symmetry import (check_gravity_invariant, complement, first_joint_algebra, isotropy_algebra, section_chart,
                       structure_constants)

#: The section is re-centred when the smallest singular value of its KKS block
#: Gamma_11 falls below this fraction of its value at the section's centre.
SECTION_RECHART_BELOW = 0.3
#: The reconstruction's exponential coordinates are re-centred beyond this norm.
RECONSTRUCTION_RECENTER = 1.0
#: A momentum component below this fraction of the state's momentum scale
#: (sqrt(2 m_tot T), times the system's size for angular components) is round-off:
#: forming mu from ~D products of O(1) terms leaves ~1e-15 of the scale.
MOMENTUM_ROUNDOFF = 1e-12
_IDENTITY = np.eye(4)


def _solve(M: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``M^-1 b`` by LAPACK's gesv, as ``np.linalg.solve`` does it without its ~20 us of wrapping."""
    _, _, x, info = lapack.dgesv(M, b)
    if info != 0:
        raise np.linalg.LinAlgError("Singular matrix")
    return x


@dataclass
class ReducedTerms:
    """Everything the reduced right-hand side computes at one point (for tests and reports)."""

    H: float
    K11: np.ndarray
    K1s: np.ndarray
    A: np.ndarray
    Kbar: np.ndarray
    m: np.ndarray
    nu: np.ndarray
    w: np.ndarray
    dH1: np.ndarray
    dHs: np.ndarray
    G11: np.ndarray
    G1s: np.ndarray
    Gss: np.ndarray
    xi_b: np.ndarray
    qt1_dot: np.ndarray
    pbar_dot: np.ndarray


class ReducedSystem:
    """The reduced Hamiltonian system of a model at momentum ``mu_g`` (coefficients of mu on g)."""

    def __init__(self, model: MultibodyModel, mu_g: np.ndarray):
        self.model = model
        self.b = first_joint_algebra(model)
        check_gravity_invariant(model, self.b)
        self.k = self.b.shape[1]
        self.mu = np.asarray(mu_g, float)
        self.iso = isotropy_algebra(self.b, self.mu)
        self.c = structure_constants(self.b)
        self._c_mu = self.c @ self.mu                              # <mu, [b_i, b_j]>: the KKS form on g
        self.comp = complement(self.b, self.iso, self._c_mu)
        self.section = section_chart(self.b, self.comp)
        self.n1 = self.comp.shape[1]
        self.ns = model.D - self.k
        self.T1 = lie.Ad_inv(model.joints[0].pose) @ self.b     # joint-1 tangent for b-coordinate velocities
        self.bpinv = np.linalg.pinv(self.b)
        self._mu_world = self.bpinv.T @ self.mu                    # mu on se(3): Ad_coords(g)^T mu = b^T Ad_g^T mu_w
        self._compiled = CompiledReduced(model.compiled, self.section, self.b, self.bpinv, self._mu_world, self.c,
                                         self._c_mu, self.T1, lie.SMALL_ANGLE)
        G0 = self._G11(np.zeros(self.n1))
        self.G11_smin0 = np.linalg.svd(G0, compute_uv=False).min() if self.n1 else 1.0

    # ------------------------------------------------------------------ Lie algebra in b-coordinates
    def bracket(self, x, y):
        return np.einsum("ija,i...,j...->a...", self.c, x, y)

    def Ad_coords(self, g: np.ndarray) -> np.ndarray:
        """Ad_g restricted to g, in b-coordinates (k, k)."""
        return self.bpinv @ lie.Ad(g) @ self.b

    def section_at(self, qt1, center, compiled: bool = True):
        """chi = chi0(q~_1) c, its left-trivialised (Z^b) and right-trivialised (Z^s) tangents in b-coords
        (by :func:`redham.reduction.compiled.section_terms`, or with ``compiled=False`` the numpy form)."""
        if compiled and self.n1:
            return self._compiled.terms(qt1, center)[:3]
        chi0, T = self.section.evaluate(np.asarray(qt1, float))
        chi = chi0 @ center
        zb = self.bpinv @ (lie.Ad_inv(center) @ T)
        zs = self.bpinv @ (lie.Ad(chi0) @ T)
        return chi, zb, zs

    def _G11(self, qt1):
        """The KKS block Gamma_11 = Z^s^T <mu, [., .]> Z^s at ``q~_1`` (section centre at the identity)."""
        _, _, zs = self.section_at(qt1, _IDENTITY)
        return zs.T @ self._c_mu @ zs

    def section_quality(self, qt1) -> float:
        """The smallest singular value of the KKS block Gamma_11 at ``q~_1``, relative to the centre's (by the
        compiled :func:`redham.reduction.compiled.section_kks_smin`)."""
        if not self.n1:
            return 1.0
        return self._compiled.kks_smin(qt1) / self.G11_smin0

    # ------------------------------------------------------------------ shape kinematics at q_1 = e
    def shape_kinematics(self, qbar, centers=None, q1: np.ndarray | None = None):
        """Kinematics with joint 1 at ``q1`` (world element; identity by default), base velocities in b-coords."""
        model = self.model
        q = np.concatenate([np.zeros(self.k), np.asarray(qbar, float)])
        Y, T = _joint_arrays(model, q, centers, replaced=(0,))
        r0 = model.joints[0].pose
        Y[0] = np.eye(4) if q1 is None else lie.se3_inv(r0) @ q1 @ r0
        T[:, :self.k] = self.T1
        return kinematics_of_joints(model, Y, T)

    # ------------------------------------------------------------------ the reduced vector field
    def terms(self, qt1, qbar, pbar, centers=None, center=np.eye(4), compiled: bool = True) -> ReducedTerms:
        """The reduced vector field 002 (2.7) and everything it is made of at one point.

        The tree-sized part (the metric blocks, H~, dH~/dqbar, Gamma_ss) comes from the compiled
        kernel :func:`redham.reduction.compiled.reduced_core`, or with ``compiled=False`` from the
        numpy forms of :mod:`redham.reduction.model` (the specification the tests hold it to).
        """
        k = self.k
        if compiled and self.n1:
            chi, zb, zs, m = self._compiled.terms(qt1, center)
        else:
            chi, zb, zs = self.section_at(qt1, center, compiled)
            m = self.b.T @ (lie.Ad(chi).T @ self._mu_world)          # Ad_coords(chi)^T mu
        core = self.model.compiled.reduced_core(qbar, _IDENTITY, self.T1, m, pbar, centers) if compiled else None
        if core is None:                       # the numpy forms also name a singular chart
            core = self._core(qbar, pbar, m, centers)
        K, A, Kbar, nu, w, H, dHs, Gss = core
        c_m = self.c @ m                                               # <m, [b_i, b_j]>
        dH1 = zb.T @ (c_m @ nu)
        G11 = zs.T @ self._c_mu @ zs
        G1s = zb.T @ c_m @ A
        qt1_dot = _solve(G11, dH1 - G1s @ w) if self.n1 else np.zeros(0)
        pbar_dot = -dHs - G1s.T @ qt1_dot - Gss.T @ w
        return ReducedTerms(H, K[:k, :k], K[:k, k:], A, Kbar, m, nu, w, dH1, dHs, G11, G1s, Gss, nu - A @ w,
                            qt1_dot, pbar_dot)

    def rhs(self, z, centers=None, center=np.eye(4), compiled: bool = True) -> np.ndarray:
        """The vector field of ``z = (q~_1, qbar, pbar, zeta)``: 002 (2.7) and the reconstruction rate of ``zeta``
        (``q_1 = q1_ref exp(b zeta)``, :func:`simulate_reduced`), by the one kernel
        :func:`redham.reduction.compiled.reduced_rhs`; with ``compiled=False``, or where the kernel finds K11
        or Kbar not positive definite, by :meth:`terms` in numpy forms (which name a singular chart)."""
        zdot = self._compiled.rhs(z, centers, center) if compiled else None
        if zdot is not None:
            return zdot
        n1, ns = self.n1, self.ns
        tm = self.terms(z[:n1], z[n1:n1 + ns], z[n1 + ns:n1 + 2 * ns], centers, center, compiled=False)
        zeta_dot = compiled_kernel("reconstruction_rate")(np.ascontiguousarray(z[n1 + 2 * ns:]), tm.xi_b, self.b,
                                                          self.bpinv, lie.SMALL_ANGLE)
        return np.concatenate([tm.qt1_dot, tm.w, tm.pbar_dot, zeta_dot])

    def _core(self, qbar, pbar, m, centers):
        """The numpy form of :func:`redham.reduction.compiled.reduced_core`: ``(K, A, Kbar, nu, w, H, dHs, Gss)``."""
        k, model = self.k, self.model
        kin = self.shape_kinematics(qbar, centers)
        K = metric_from_kinematics(model, kin)
        K11, K1s, Kss = K[:k, :k], K[:k, k:], K[k:, k:]
        c11 = _cholesky(K11)
        A = _cho_solve(c11, K1s)
        Kbar = Kss - K1s.T @ A
        nu = _cho_solve(c11, m)
        try:
            w = _cho_solve(_cholesky(Kbar), pbar)
        except np.linalg.LinAlgError:
            model.check_chart(np.concatenate([np.zeros(k), qbar]))
            raise ValueError("the reduced metric is not positive definite here") from None
        H = 0.5 * pbar @ w + 0.5 * m @ nu + potential(model, None, kin=kin)
        # Shape derivatives of K, all from one pass over the tree at the velocities Vh (horizontal,
        # the shape motion) and Vn = (nu, 0): dT/dq at each, and the momentum Jacobian G of Vn,
        # whose rows contracted with the horizontal lifts hl(e_l) = (-A e_l, e_l) give
        # beta_kl = d(Vn^T K hl(e_l)) / dqbar_k.
        Z = np.zeros((model.D, 2))                                     # columns Vh, Vn
        Z[:k, 0], Z[k:, 0], Z[:k, 1] = -A @ w, w, nu
        Pi, B = _gradient_factors(model, kin, Z)
        dT = np.einsum("ain,ani->an", Pi[k:], B[k:])
        dHs = -dT[:, 0] - dT[:, 1] + potential_gradient(model, kin)[k:]
        G = _momentum_jacobians(model, kin, Pi[:, :, 1:], B[:, 1:])[0]
        beta = G[k:, k:] - G[k:, :k] @ A
        return K, A, Kbar, nu, w, H, dHs, beta - beta.T

    def reduced_metric(self, qt1, qbar, centers=None, center=np.eye(4)) -> np.ndarray:
        """K~ of 001 Theorem 5.4 in (q~_1, qbar) coordinates: K on the G_mu-horizontal lift of (q~_1', qbar').

        In (G_mu body velocity, q~_1', qbar') coordinates at h = e the metric is
        P^T K P with P mapping them to (base body velocity, shape); K~ is the
        Schur complement that removes the G_mu directions.
        """
        k = self.k
        kin = self.shape_kinematics(qbar, centers)
        K = metric_from_kinematics(self.model, kin)
        chi, zb, _ = self.section_at(qt1, center)
        # base body velocity = Ad_chi^-1 (eta) + Z^b q~_1'  for eta in g_mu (right-translated)
        P = np.zeros((self.model.D, self.iso.shape[1] + self.n1 + self.ns))
        kmu = self.iso.shape[1]
        P[:k, :kmu] = np.linalg.solve(self.Ad_coords(chi), self.iso)
        P[:k, kmu:kmu + self.n1] = zb
        P[k:, kmu + self.n1:] = np.eye(self.ns)
        M = P.T @ K @ P
        if kmu == 0:
            return M
        return M[kmu:, kmu:] - M[kmu:, :kmu] @ np.linalg.solve(M[:kmu, :kmu], M[:kmu, kmu:])

    def omega_matrix(self, tm: ReducedTerms) -> np.ndarray:
        """[Omega~] of 002 (2.7): [[G11, G1s, 0], [-G1s^T, Gss, -id], [0, id, 0]] on (q~_1, qbar, pbar).

        The reduced vector field is ``[Omega~]^-1 (dH~/dq~_1, dH~/dqbar, dH~/dpbar)``.
        """
        n1, ns = self.n1, self.ns
        O = np.zeros((n1 + 2 * ns, n1 + 2 * ns))
        O[:n1, :n1], O[:n1, n1:n1 + ns] = tm.G11, tm.G1s
        O[n1:n1 + ns, :n1], O[n1:n1 + ns, n1:n1 + ns] = -tm.G1s.T, tm.Gss
        O[n1:n1 + ns, n1 + ns:] = -np.eye(ns)
        O[n1 + ns:, n1:n1 + ns] = np.eye(ns)
        return O

    def upsilon(self, qt1, qbar, centers=None, center=np.eye(4)) -> np.ndarray:
        """Upsilon of 002 (2.5) (= E_mu of 001 (5.37)) by its printed closed form, on (q~_1, qbar) pairs.

        Upsilon_ij = F.(dA_j/dqbar_i - dA_i/dqbar_j - [A_i, A_j]) on shape pairs plus
        mu.[H_i, H_j] on all pairs, with F = Ad*_chi mu, H = -A^mu + [T R_chi  Ad_chi A] and
        A^mu the G_mu connection 001 (5.32).  The derivative of A is formed explicitly,
        ``dA = K11^-1 (dK1s - dK11 A)``, with dK from the exact bilinear gradient.
        (The implementation of the equations uses the equivalent Gamma of docs/design.md;
        the tests check that both agree.)
        """
        k, ns, n1, model = self.k, self.ns, self.n1, self.model
        kin = self.shape_kinematics(qbar, centers)
        K = metric_from_kinematics(model, kin)
        K11, K1s = K[:k, :k], K[:k, k:]
        A = np.linalg.solve(K11, K1s)
        chi, zb, zs = self.section_at(qt1, center)
        F = self.Ad_coords(chi).T @ self.mu
        # dK[a, b, s] = d K_ab / d qbar_s for base rows a
        E = np.eye(model.D)
        X = np.repeat(E[:, :k], model.D, axis=1)
        Y = np.tile(E, (1, k))
        dK = kinetic_gradient_bilinear(model, kin, X, Y)[k:].reshape(ns, k, model.D).transpose(1, 2, 0)
        dA = np.linalg.solve(K11, (dK[:, k:, :] - np.einsum("abs,bl->als", dK[:, :k, :], A)).reshape(k, -1))
        dA = dA.reshape(k, ns, ns)                          # dA[:, l, s] = d A_l / d qbar_s
        brAA = self.bracket(A[:, :, None] * np.ones((1, 1, ns)), A[:, None, :] * np.ones((1, ns, 1)))
        shape = np.einsum("a,ajk->kj", F, dA) - np.einsum("a,ajk->jk", F, dA) - np.einsum("a,ajk->jk", F, brAA)
        # G_mu connection A^mu in (q~_1, qbar) directions, as g-coefficients of its g_mu part
        kmu = self.iso.shape[1]
        P = np.zeros((model.D, kmu + n1 + ns))
        P[:k, :kmu] = np.linalg.solve(self.Ad_coords(chi), self.iso)
        P[:k, kmu:kmu + n1] = zb
        P[k:, kmu + n1:] = np.eye(ns)
        M = P.T @ K @ P
        Amu = np.linalg.solve(M[:kmu, :kmu], M[:kmu, kmu:]) if kmu else np.zeros((0, n1 + ns))
        H = -self.iso @ Amu + np.concatenate([zs, self.Ad_coords(chi) @ A], axis=1)
        U = np.einsum("a,ija,ip,jq->pq", self.mu, self.c, H, H)
        U[n1:, n1:] += shape
        return U

    # ------------------------------------------------------------------ from and to the full state
    def momentum_of(self, q, v) -> np.ndarray:
        """mu_g = b^T Pi of a full state."""
        return self.b.T @ spatial_momentum(self.model, q, v)


def reduce_state(model: MultibodyModel, q, v):
    """The reduced system at the state's own momentum, and its reduced initial state.

    Returns ``(system, q1, qbar, pbar)``: the section is centred at the
    current q_1 (so q~_1 = 0 and h = e there).
    """
    b = first_joint_algebra(model)
    mu_g = b.T @ spatial_momentum(model, q, v)
    # Components at round-off level of the state's own momentum scale are zero: a momentum
    # that is zero in exact arithmetic (e.g. mu = 0 by construction) arrives as ~1e-15.
    kin = kinematics(model, q)
    T = 0.5 * float(np.asarray(v) @ metric_from_kinematics(model, kin) @ np.asarray(v))
    S_P = np.sqrt(2 * model.total_mass * max(T, 1e-300))
    size = max(1.0, float(np.abs(kin.g[:, :3, 3]).max()))
    scale = S_P * (np.linalg.norm(b[:3], axis=0) + size * np.linalg.norm(b[3:], axis=0))
    mu_g = np.where(np.abs(mu_g) <= MOMENTUM_ROUNDOFF * scale, 0.0, mu_g)
    sys = ReducedSystem(model, mu_g)
    k = sys.k
    ys, Ts = joint_values(model, q)
    r0 = model.joints[0].pose
    q1 = r0 @ ys[0] @ lie.se3_inv(r0)
    qbar = np.asarray(q, float)[k:].copy()
    kin = sys.shape_kinematics(qbar)
    K = metric_from_kinematics(model, kin)
    w = np.asarray(v, float)[k:]
    A = np.linalg.solve(K[:k, :k], K[:k, k:])
    pbar = (K[k:, k:] - K[:k, k:].T @ A) @ w
    return sys, q1, qbar, pbar


def simulate_reduced(model: MultibodyModel, q0, v0, duration: float, sample_dt: float = 0.01,
                     rtol: float = RTOL, atol: float = ATOL) -> tuple[Trajectory, ReducedSystem, dict]:
    """Reduce at the initial state's momentum, integrate 002 (2.7), reconstruct every body's trajectory.

    The state integrated is ``(q~_1, qbar, pbar, zeta)`` with ``q_1 = q1_ref exp(b zeta)``.
    Re-centring: the section when its KKS block degenerates, each Euler chart
    of the shape near its singular set, and the reconstruction coordinates
    beyond RECONSTRUCTION_RECENTER.  Returns the trajectory (energy = H~,
    momentum recomputed from the reconstructed full state), the system and a
    record of the reduced series (H~, section quality, G_mu membership of h).
    """
    sys, q1_0, qbar0, pbar0 = reduce_state(model, q0, v0)
    n1, ns, k = sys.n1, sys.ns, sys.k
    st = {"center": q1_0.copy(), "centers": {}, "q1_ref": q1_0.copy()}
    o_s, o_p, o_z = n1, n1 + ns, n1 + 2 * ns

    def rhs(t, z):
        return sys.rhs(z, st["centers"], st["center"])

    shape_events, targets = euler_events(model, offset=n1 - k, skip_joints=(0,))
    events = list(shape_events)
    events.append(lambda t, z: sys.section_quality(z[:n1]) - SECTION_RECHART_BELOW)
    events.append(lambda t, z: RECONSTRUCTION_RECENTER - np.linalg.norm(z[o_z:]))
    recharts = []

    def on_event(hit, t, z):
        z = z.copy()
        if hit < len(targets):                       # an Euler chart of the shape
            i, fac, a = targets[hit]
            z[o_s:o_p], z[o_p:o_z], st["centers"] = _recenter_shape(sys, z[:n1], z[o_s:o_p], z[o_p:o_z],
                                                                     st["centers"], st["center"], i, fac)
            recharts.append((t, model.joints[i].name, model.coordinate_names[a - (n1 - k)]))
        elif hit == len(targets):                    # the section
            chi, _, _ = sys.section_at(z[:n1], st["center"])
            st["center"] = chi
            z[:n1] = 0.0
            recharts.append((t, "section", "q~_1"))
        else:                                        # reconstruction coordinates
            st["q1_ref"] = st["q1_ref"] @ lie.se3_exp(sys.b @ z[o_z:])
            z[o_z:] = 0.0
        return z

    def snapshot():
        return {"centers": dict(st["centers"]), "center": st["center"].copy(), "q1_ref": st["q1_ref"].copy()}

    ts = sample_times(duration, sample_dt)
    z0 = np.concatenate([np.zeros(n1), qbar0, pbar0, np.zeros(k)])
    out, snaps, _ = integrate_segments(rhs, z0, ts, events, on_event, snapshot, rtol, atol)
    return _reconstruct(sys, ts, out, snaps, recharts)


def _recenter_shape(sys: ReducedSystem, qt1, qbar, pbar, centers, center, joint, factor):
    """Re-centre an Euler chart of a shape joint: same pose and shape velocity, new reduced momentum."""
    k = sys.k
    w = sys.terms(qt1, qbar, pbar, centers, center).w
    q_full = np.concatenate([np.zeros(k), qbar])
    v_full = np.concatenate([np.zeros(k), w])
    q_new, v_new, new_centers = recenter_chart(sys.model, q_full, v_full, centers, joint, factor)
    kin = sys.shape_kinematics(q_new[k:], new_centers)
    K = metric_from_kinematics(sys.model, kin)
    A = np.linalg.solve(K[:k, :k], K[:k, k:])
    Kbar = K[k:, k:] - K[:k, k:].T @ A
    return q_new[k:], Kbar @ v_new[k:], new_centers


def _reconstruct(sys: ReducedSystem, ts, out, snaps, recharts):
    """Every body's pose, the energy and momentum of the reconstructed state, and the G_mu check, per sample.

    The samples in one chart of the shape go to the compiled :func:`redham.reduction.compiled.reduced_samples`
    in one call (:meth:`ReducedSystem.terms` and :func:`redham.reduction.compiled.state_outputs` per row);
    the group operations on q_1 (its exponential, and the log of ``h = q_1 chi^-1``) are batched over all the
    samples: each is one numpy call whatever their number.
    """
    model = sys.model
    n1, ns, k = sys.n1, sys.ns, sys.k
    S, N = len(ts), model.N
    com, link = np.empty((S, N, 3)), np.empty((S, N, 4, 4))
    energy, mom = np.empty(S), np.empty((S, 6))
    qs, vs = np.empty((S, model.D)), np.empty((S, model.D))
    H_red = np.empty(S)
    chis = np.empty((S, 4, 4))
    P = sys.iso @ np.linalg.pinv(sys.iso) if sys.iso.shape[1] else np.zeros((k, k))   # projector onto g_mu
    q1s = np.array([sn["q1_ref"] for sn in snaps]) @ lie.se3_exp(out[:, n1 + 2 * ns:] @ sys.b.T)
    r0 = model.joints[0].pose
    Y0s = lie.se3_inv(r0) @ q1s @ r0                                   # joint 1's element in its joint frame
    section_centers = np.array([sn["center"] for sn in snaps])
    charts = [model.compiled.sequence(sn["centers"]) for sn in snaps]     # one object per chart of the shape
    s = 0
    while s < S:                                  # runs of samples in one chart of the shape
        e = s + 1
        while e < S and charts[e] is charts[s]:
            e += 1
        got = sys._compiled.samples(out[s:e], snaps[s]["centers"], section_centers[s:e], Y0s[s:e])
        bad = got[-1]
        if bad >= 0:                              # the numpy forms name the singular chart
            z = out[s + bad]
            sys.terms(z[:n1], z[n1:n1 + ns], z[n1 + ns:n1 + 2 * ns], snaps[s + bad]["centers"],
                      snaps[s + bad]["center"], compiled=False)
            raise ValueError(f"the reduced metric is not positive definite at t = {ts[s + bad]:.6g}")
        vs[s:e, :k], vs[s:e, k:], H_red[s:e], chis[s:e], com[s:e], link[s:e], energy[s:e], mom[s:e] = got[:-1]
        s = e
    qs[:, :k], qs[:, k:] = np.nan, out[:, n1:n1 + ns]
    # h = q_1 chi(q~_1)^-1 must lie in G_mu: its log's component outside g_mu
    eta = lie.se3_log(q1s @ lie.se3_inv(chis)) @ sys.bpinv.T
    iso_residual = np.linalg.norm(eta - eta @ P.T, axis=1)
    quat = lie.rotation_to_quaternion(link[:, :, :3, :3])
    tr = Trajectory(np.asarray(ts), qs, vs, out[:, n1 + ns:n1 + 2 * ns], [sn["centers"] for sn in snaps],
                    com, quat, link, energy, mom, list(recharts))
    return tr, sys, {"H_reduced": H_red, "h_outside_G_mu": iso_residual, "reduced_state": out}
