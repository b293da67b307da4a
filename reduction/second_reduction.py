"""The second reduction (paper 001 §5.2, Thm 5.7) by a further symmetry N of a shape joint.

The further symmetries themselves (001 §5.1: AP1, AP2, 001 Prop. 5.6) are
found by :mod:`redham.reduction.symmetry_detection`; its detectors stay
importable from here.

The group N acts on the first-reduced space ``(q~_1, qbar, pbar)`` of
:mod:`redham.reduction.reduced` by left translation of joint j, ``q_j -> n q_j``;
N is a subgroup of Q_j (default: all of it).  Joint j is re-charted as
``y_j = n s(c)`` with ``s`` a product of exponentials of a complement S of
Lie(N) in Lie(Y_j) (empty when N = Q_j); in the chart
``exp(eta . zeta) s(c)`` at eta = 0 the eta-velocities are the body velocity
``n^-1 n'`` of n, so by N-invariance everything is evaluated at n = e.  The
shape splits into the N part (eta, n_N coordinates) and the twice-reduced shape
``r = (c, other joints)`` with momenta ``p^``.  With ``Kbar`` the first-reduced
kinetic metric (the Schur complement of K at q_1 = e, n = e), blocks
``K_NN, K_Nr, K_rr``,

    A~ = K_NN^-1 K_Nr                         (mechanical connection of N, the analogue of 001 (5.29))
    K^ = K_rr - K_Nr^T A~                     (the metric of 001 Thm 5.7 on A~-horizontal lifts)
    m2 = Ad*_{chi2} theta,  nu2 = K_NN^-1 m2   (theta: the value of the N momentum map)
    H^ = 1/2 p^^T K^^-1 p^ + 1/2 m2^T K_NN^-1 m2 + 1/2 m^T K11^-1 m + V       (001 (5.47), amended form)

where ``n = h chi2(q~_2)`` with h in N_theta and chi2 a section of N -> N/N_theta.
The 2-form is ``Omega^_can - E^_mu - E_theta``: E^_mu is the first-reduced
Gamma restricted to (q~_1, r) (the basic 2-form projected) and E_theta has the
first reduction's closed form with (mu, K) replaced by (theta, Kbar):

    G22 = <theta, [Z2^s_i, Z2^s_j]>,  G2r = <m2, [Z2^b_i, A~_l]>,
    Grr^(2) = beta2 - beta2^T,  beta2_kl = <m2, dA~_l/dr_k> = (nu2, 0)^T dKbar_k (-A~_l, e_l),

and every shape derivative of Kbar comes from the exact bilinear gradient of K
through ``x^T dKbar y = (L x)^T dK (L y)``, ``L = [-A; I]`` the G-horizontal lift.
The equations, in z = (q~_1, q~_2, r, p^):

    r' = K^^-1 p^ =: w^
    G11 q~_1' = dH^/dq~_1 - G1r w^,      G22 q~_2' = dH^/dq~_2 - G2r w^
    p^' = -dH^/dr - G1r^T q~_1' - G2r^T q~_2' - (Grr^(1) + Grr^(2))^T w^.

Reconstruction, both steps: the body velocity of n is ``nu2 - A~ w^`` (N-invariant,
so computed at chi2) and ``n' = n (nu2 - A~ w^)`` is integrated first; then the
base body velocity ``xi_b = nu - A (eta', w^)`` and ``q_1' = q_1 xi_b``.

Assumptions checked at construction (refusing otherwise): Q_j and N are
subgroups; K and V are invariant under N (the AP2 conditions with the
potential, at random samples); E_mu is basic, ``i_zeta E_mu = 0`` (the eta
rows and columns of the first-reduced Gamma vanish), which with dE_mu = 0 and
the invariance gives ``L_zeta E_mu = 0``.  Under these, the N momentum map of
the first-reduced system is ``theta = Ad*_{n^-1} pi``, pi the eta-part of pbar;
the full system's N momentum is ``Ad*_{n^-1} (pi + (A^T m)_N)``, which differs
from it by the constant ``<mu, A zeta>`` (zero when the generators of N carry
no G-momentum, as for the mast and the elevator; mu m_sub/m_tot for the gantry).

Where this differs from, or makes precise, the printed text (derived, then checked numerically):

* 001 §5.2 builds the locked inertia with the Legendre map of K~ (the metric of
  Q/G_mu), while on ``[T pi V]^0`` the kinetic part of H~ is ``1/2 pbar^T Kbar^-1 pbar``.
  They agree on N because E_mu is basic: ``<m, [Z^b_i, A zeta]> = 0`` for the
  complement (and for g_mu automatically) puts A zeta in the isotropy algebra of
  m, so the G-horizontal lift of zeta is G_mu-horizontal too (checked on an
  SE(2) x R base with a vertical mast, where A zeta != 0 lies in g_mu).
* E_mu being basic is a real restriction: for the paper's own examples with
  rotations about a shared axis (a cart on a rotating disc; "a planar cart with a
  rotary joint orthogonal to it" read as a rotor with its COM on the axis) it
  holds only at mu = 0, since the N motion carries G-momentum that depends on
  the shape.  The reduction refuses such systems instead of using pbar . zeta,
  which is not conserved there.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from . import joints as J
from . import lie
from .integrate import ATOL, RECHART_BELOW, RTOL, Trajectory, integrate_segments, recenter_chart, sample_times
from .model import (Joint, MultibodyModel, joint_values, kinematics, kinetic_gradient_bilinear, link_poses,
                    metric_from_kinematics, potential, potential_gradient, spatial_momentum)
from .reduced import (MOMENTUM_ROUNDOFF, RECONSTRUCTION_RECENTER, SECTION_RECHART_BELOW, ReducedSystem,
                      reduce_state)
from .symmetry import complement, coords_in, isotropy_algebra, section_chart, structure_constants
from .symmetry_detection import ap2_residual, random_configuration, require_subgroup
# the detectors were part of this module; the tests still import them from it
from .symmetry_detection import (SymmetryAlgebra, ap1_algebra, ap2_algebra, detect_symmetries,  # noqa: F401
                                 format_symmetries, prop56_algebra, right_action_algebra)

#: Relative size of the eta rows/columns of the first-reduced Gamma, or of the AP2 residual of
#: N, above which the second reduction refuses (exact formulas: round-off is ~1e-14).
ASSUMPTION_TOL = 1e-9


class SecondSymmetry:
    """N ⊂ Q_j acting by left translation on joint j, with joint j re-charted as ``y_j = n s(c)``.

    ``n_basis`` (6, n_N) are twists of joint j's frame (Lie(Y_j)), e.g. a detected
    algebra's :meth:`SymmetryAlgebra.in_joint_frame`; the default is all of Lie(Y_j).  Refuses unless K and V are N-invariant (AP2 with the
    potential, at random samples).
    """

    def __init__(self, model: MultibodyModel, joint: int | str, n_basis: np.ndarray | None = None):
        j = model.joint_index(joint) if isinstance(joint, str) else int(joint)
        if j <= 0 or j >= model.N:
            raise ValueError(f"the second symmetry acts on a shape joint (index 1..{model.N - 1}), got {joint!r}")
        jt = model.joints[j].type
        require_subgroup(model, j)
        Yb = jt.basis.T
        bN = Yb.copy() if n_basis is None else np.asarray(n_basis, float).reshape(6, -1)
        if bN.shape[1] == 0:
            raise ValueError("the second symmetry group N is trivial")
        if np.linalg.matrix_rank(np.column_stack([Yb, bN]), tol=1e-9) > Yb.shape[1]:
            raise ValueError(f"N is not a subgroup of joint {model.joints[j].name!r}: its generators leave Lie(Y_j)")
        if not J.algebra_is_closed(bN.T):
            raise ValueError("the generators of N do not span a Lie subalgebra")
        self.model, self.j, self.bN, self.nN = model, j, bN, bN.shape[1]
        comp = complement(Yb, coords_in(Yb, bN))
        self.bS = Yb @ comp
        self.nS = self.bS.shape[1]
        names_N = tuple(f"eta{a}" for a in range(self.nN))
        names_S = tuple(f"c{a}" for a in range(self.nS))
        factors = (J.Subgroup("N", bN.T.copy(), names_N),)
        if self.nS:
            factors += (J.Subgroup("N\\Q", self.bS.T.copy(), names_S),)
        self.joint_type = J.JointType(f"{jt.name}[N s(c)]", factors)
        joints = [Joint(jn.name, self.joint_type if i == j else jn.type, jn.parent, jn.child, jn.pose)
                  for i, jn in enumerate(model.joints)]
        self.model2 = MultibodyModel(list(model.bodies), joints, gravity=model.gravity, name=f"{model.name}[N on {model.joints[j].name}]")
        res = ap2_residual(model, j, model.Ad_r0[j] @ bN, potential=True)
        if res > ASSUMPTION_TOL:
            raise ValueError(f"N on joint {model.joints[j].name!r} is not a symmetry of K and V "
                             f"(AP2 residual {res:.3g} of the joint's own scale)")
        self.ap2_residual = res
        k = model.dof_of[0]
        sl = model.coords(j)
        self.idxJ = np.arange(sl.start, sl.start + self.nN) - k                 # eta within the shape
        self.idxH = np.setdiff1d(np.arange(model.D - k), self.idxJ)              # twice-reduced shape r
        self.cN = structure_constants(bN)
        self.bNpinv = np.linalg.pinv(bN)

    def Ad_coords(self, g: np.ndarray) -> np.ndarray:
        """Ad_g restricted to Lie(N), in N-coordinates (joint frame)."""
        return self.bNpinv @ lie.Ad(g) @ self.bN

    def split(self, y: np.ndarray, guess: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``y = n s(c)``: the N element n (4x4, joint frame) and the coordinates c."""
        if not self.nS:
            return y.copy(), np.zeros(0)
        th = J.chart_inverse(self.joint_type, y, guess=guess)
        s, _ = self.joint_type.evaluate(np.concatenate([np.zeros(self.nN), th[self.nN:]]))
        return y @ lie.se3_inv(s), th[self.nN:]


@dataclass
class TwiceReducedTerms:
    """Everything the twice-reduced right-hand side computes at one point (for tests and reports)."""

    H: float
    m: np.ndarray          # Ad*_chi mu (first stage)
    nu: np.ndarray
    A: np.ndarray          # first-stage connection K11^-1 K1s (k, ns)
    Kbar: np.ndarray
    m2: np.ndarray         # Ad*_chi2 theta
    nu2: np.ndarray
    At: np.ndarray         # A~ = K_NN^-1 K_Nr (n_N, n_r)
    Khat: np.ndarray
    w: np.ndarray          # r' = K^^-1 p^
    dH1: np.ndarray
    dH2: np.ndarray
    dHr: np.ndarray
    G11: np.ndarray
    G1r: np.ndarray
    G22: np.ndarray
    G2r: np.ndarray
    Grr: np.ndarray
    eta_dot: np.ndarray    # body velocity of n
    xi_b: np.ndarray       # base body velocity (b-coordinates)
    qt1_dot: np.ndarray
    qt2_dot: np.ndarray
    p_dot: np.ndarray


class TwiceReducedSystem:
    """The reduced system at mu, reduced again by N at theta (001 Thm 5.7)."""

    def __init__(self, sym: SecondSymmetry, mu_g: np.ndarray, theta: np.ndarray, check_basic: bool = True):
        self.sym = sym
        self.model = sym.model2
        self.sys1 = ReducedSystem(sym.model2, mu_g)
        self.mu = self.sys1.mu
        self.k, self.ns, self.n1 = self.sys1.k, self.sys1.ns, self.sys1.n1
        self.idxJ, self.idxH, self.nN = sym.idxJ, sym.idxH, sym.nN
        self.nh = len(self.idxH)
        self.theta = np.asarray(theta, float)
        self.iso2 = isotropy_algebra(sym.bN, self.theta)
        self.comp2 = complement(sym.bN, self.iso2)
        self.section2 = section_chart(sym.bN, self.comp2)
        self.n2 = self.comp2.shape[1]
        G0 = self._G22(np.zeros(self.n2))
        self.G22_smin0 = np.linalg.svd(G0, compute_uv=False).min() if self.n2 else 1.0
        if check_basic:
            self.basic_residual = self._check_basic()

    # ------------------------------------------------------------------ N in its own coordinates
    def bracket2(self, x, y):
        return np.einsum("ija,i...,j...->a...", self.sym.cN, x, y)

    def _section2(self, qt2, center):
        chi0, T = self.section2.evaluate(np.asarray(qt2, float))
        chi = chi0 @ center
        zb = self.sym.bNpinv @ (lie.Ad_inv(center) @ T)
        zs = self.sym.bNpinv @ (lie.Ad(chi0) @ T)
        return chi, zb, zs

    def _G22(self, qt2):
        _, _, zs = self._section2(qt2, np.eye(4))
        return np.einsum("a,ija,ip,jq->pq", self.theta, self.sym.cN, zs, zs)

    def section2_quality(self, qt2) -> float:
        if not self.n2:
            return 1.0
        return np.linalg.svd(self._G22(qt2), compute_uv=False).min() / self.G22_smin0

    def shape_vector(self, r) -> np.ndarray:
        """Shape coordinates of model2 with n = e (eta = 0) and the twice-reduced shape r."""
        qbar = np.zeros(self.ns)
        qbar[self.idxH] = r
        return qbar

    def _check_basic(self, samples: int = 3, seed: int = 2) -> float:
        """max |Gamma[:, eta]| / max |Gamma| of the first-reduced 2-form at random points (i_zeta E_mu = 0).

        At eta = 0 the coordinate vector of eta_a is the generator zeta_a of the
        left action (module docstring), so the eta columns of Gamma are i_zeta E_mu.
        """
        rng = np.random.default_rng(seed)
        worst = 0.0
        for _ in range(samples):
            qbar = random_configuration(self.model, rng)[self.k:]
            qbar[self.idxJ] = 0.0
            tm = self.sys1.terms(rng.uniform(-0.5, 0.5, self.n1), qbar, np.zeros(self.ns))
            G = np.concatenate([tm.G1s, tm.Gss], axis=0)
            # Gamma ~ m dA: |m| (1 + |A|) floors the scale where E_mu vanishes identically (round-off/round-off)
            scale = max(np.abs(G).max(), np.abs(tm.G11).max() if self.n1 else 0.0,
                        np.abs(tm.m).max() * max(1.0, np.abs(tm.A).max()) if tm.m.size else 0.0)
            if scale > 0:
                worst = max(worst, float(np.abs(G[:, self.idxJ]).max() / scale))
        if worst > ASSUMPTION_TOL:
            raise ValueError(f"E_mu is not basic for N on joint {self.sym.model.joints[self.sym.j].name!r}: "
                             f"i_zeta E_mu is {worst:.3g} of |E_mu| (paper 001 §5.2 assumes it vanishes); "
                             "the N momentum map of the first-reduced system would need the shift <mu, A zeta>")
        return worst

    # ------------------------------------------------------------------ the twice-reduced vector field
    def terms(self, qt1, qt2, r, p, centers=None, center1=np.eye(4), center2=np.eye(4)) -> TwiceReducedTerms:
        model, k, ns = self.model, self.k, self.ns
        iJ, iH, nh = self.idxJ, self.idxH, self.nh
        s1 = self.sys1
        kin = s1.shape_kinematics(self.shape_vector(r), centers)
        K = metric_from_kinematics(model, kin)
        K11, K1s, Kss = K[:k, :k], K[:k, k:], K[k:, k:]
        c11 = scipy.linalg.cho_factor(K11)
        A = scipy.linalg.cho_solve(c11, K1s)
        Kbar = Kss - K1s.T @ A
        chi, zb, zs = s1.section_at(qt1, center1)
        m = s1.Ad_coords(chi).T @ self.mu
        nu = scipy.linalg.cho_solve(c11, m)
        # second stage
        KNN, KNr, Krr = Kbar[np.ix_(iJ, iJ)], Kbar[np.ix_(iJ, iH)], Kbar[np.ix_(iH, iH)]
        cNN = scipy.linalg.cho_factor(KNN)
        At = scipy.linalg.cho_solve(cNN, KNr)
        Khat = Krr - KNr.T @ At
        chi2, zb2, zs2 = self._section2(qt2, center2)
        m2 = self.sym.Ad_coords(chi2).T @ self.theta
        nu2 = scipy.linalg.cho_solve(cNN, m2)
        try:
            w = scipy.linalg.cho_solve(scipy.linalg.cho_factor(Khat), p)
        except np.linalg.LinAlgError:
            model.check_chart(np.concatenate([np.zeros(k), self.shape_vector(r)]))
            raise ValueError("the twice-reduced metric is not positive definite here") from None
        H = 0.5 * p @ w + 0.5 * m2 @ nu2 + 0.5 * m @ nu + potential(model, None, kin=kin)
        # exact shape derivatives through dKbar = L^T dK L
        L = np.concatenate([-A, np.eye(ns)], axis=0)                  # (D, ns)
        sh_h = np.zeros(ns)
        sh_h[iJ], sh_h[iH] = -At @ w, w
        sh_n = np.zeros(ns)
        sh_n[iJ] = nu2
        HL2 = np.zeros((ns, nh))
        HL2[iJ], HL2[iH] = -At, np.eye(nh)
        Vn1 = np.concatenate([nu, np.zeros(ns)])
        Lh, Ln = L @ sh_h, L @ sh_n
        X = np.column_stack([Lh, Ln, Vn1, np.repeat(Vn1[:, None], nh, axis=1), np.repeat(Ln[:, None], nh, axis=1)])
        Y = np.column_stack([Lh, Ln, Vn1, L[:, iH], L @ HL2])
        bil = kinetic_gradient_bilinear(model, kin, X, Y)[k + iH]      # rows: r coordinates
        dHr = -0.5 * (bil[:, 0] + bil[:, 1] + bil[:, 2]) + potential_gradient(model, kin)[k + iH]
        beta1, beta2 = bil[:, 3:3 + nh], bil[:, 3 + nh:]
        Grr = (beta1 - beta1.T) + (beta2 - beta2.T)
        # first-stage blocks on (q~_1, r)
        n1, n2 = self.n1, self.n2
        c1 = s1.c
        dH1 = m @ s1.bracket(zb, nu[:, None] * np.ones((1, n1))) if n1 else np.zeros(0)
        G11 = np.einsum("a,ija,ip,jq->pq", self.mu, c1, zs, zs)
        G1s = np.einsum("a,ija,ip,jq->pq", m, c1, zb, A)
        G1r = G1s[:, iH]
        # second-stage blocks on (q~_2, r)
        cN = self.sym.cN
        dH2 = m2 @ self.bracket2(zb2, nu2[:, None] * np.ones((1, n2))) if n2 else np.zeros(0)
        G22 = np.einsum("a,ija,ip,jq->pq", self.theta, cN, zs2, zs2)
        G2r = np.einsum("a,ija,ip,jq->pq", m2, cN, zb2, At)
        qt1_dot = np.linalg.solve(G11, dH1 - G1r @ w) if n1 else np.zeros(0)
        qt2_dot = np.linalg.solve(G22, dH2 - G2r @ w) if n2 else np.zeros(0)
        p_dot = -dHr - G1r.T @ qt1_dot - G2r.T @ qt2_dot - Grr.T @ w
        eta_dot = nu2 - At @ w
        wfull = np.zeros(ns)
        wfull[iJ], wfull[iH] = eta_dot, w
        xi_b = nu - A @ wfull
        return TwiceReducedTerms(H, m, nu, A, Kbar, m2, nu2, At, Khat, w, dH1, dH2, dHr, G11, G1r, G22, G2r, Grr,
                                 eta_dot, xi_b, qt1_dot, qt2_dot, p_dot)

    def omega_matrix(self, tm: TwiceReducedTerms) -> np.ndarray:
        """[Omega^] on z = (q~_1, q~_2, r, p^): the vector field is ``[Omega^]^-1 dH^``."""
        n1, n2, nh = self.n1, self.n2, self.nh
        n = n1 + n2 + 2 * nh
        O = np.zeros((n, n))
        a, b, c = slice(0, n1), slice(n1, n1 + n2), slice(n1 + n2, n1 + n2 + nh)
        O[a, a], O[a, c] = tm.G11, tm.G1r
        O[b, b], O[b, c] = tm.G22, tm.G2r
        O[c, a], O[c, b], O[c, c] = -tm.G1r.T, -tm.G2r.T, tm.Grr
        O[c, n1 + n2 + nh:] = -np.eye(nh)
        O[n1 + n2 + nh:, c] = np.eye(nh)
        return O

    def momentum_of(self, q2_full: np.ndarray, v2_full: np.ndarray, n: np.ndarray) -> np.ndarray:
        """Full-system N momentum ``Ad*_{n^-1} (K v)_eta`` of a model2 state at q_1 = e, n = e plus the element n."""
        kin = self.sys1.shape_kinematics(q2_full[self.k:])
        K = metric_from_kinematics(self.model, kin)
        pi = (K @ v2_full)[self.k + self.idxJ]
        return np.linalg.solve(self.sym.Ad_coords(n).T, pi)

    def kinematics_at(self, q1: np.ndarray, n: np.ndarray, r, centers=None):
        """Kinematics of model2 with joint 1 at q1 (world), joint j at ``n s(c)`` (n in the joint frame)."""
        model, k = self.model, self.k
        q = np.concatenate([np.zeros(k), self.shape_vector(r)])
        ys, Ts = joint_values(model, q, centers)
        r0 = model.joints[0].pose
        ys[0] = lie.se3_inv(r0) @ q1 @ r0
        Ts[0] = self.sys1.T1
        ys[self.sym.j] = n @ ys[self.sym.j]
        return kinematics(model, q, values=(ys, Ts))


def _roundoff(values: np.ndarray, basis: np.ndarray, S_P: float, size: float) -> np.ndarray:
    """Zero the components at round-off level of the momentum scale (as :func:`redham.reduction.reduced.reduce_state`)."""
    scale = S_P * (np.linalg.norm(basis[:3], axis=0) + size * np.linalg.norm(basis[3:], axis=0))
    return np.where(np.abs(values) <= MOMENTUM_ROUNDOFF * scale, 0.0, values)


def reduce_twice(model: MultibodyModel, q0, v0, joint: int | str, n_basis: np.ndarray | None = None,
                 check_basic: bool = True):
    """Both reductions at the state's own momenta.

    Returns ``(system, state)`` with ``state`` holding the centres (q_1 and n at
    the initial state, so q~_1 = q~_2 = 0), the twice-reduced shape r and its
    momentum p^, and the first-reduced quantities for tests.
    """
    q0, v0 = np.asarray(q0, float), np.asarray(v0, float)
    sym = SecondSymmetry(model, joint, n_basis)
    sys1o, q1_0, qbar0, pbar0 = reduce_state(model, q0, v0)
    j, k = sym.j, sys1o.k
    sl = model.coords(j)
    y0, T0 = model.joints[j].type.evaluate(q0[sl])
    n0, c0 = sym.split(y0)
    _, T2 = sym.joint_type.evaluate(np.concatenate([np.zeros(sym.nN), c0]))
    vj = np.linalg.lstsq(T2, T0 @ v0[sl], rcond=None)[0]              # (eta', c') from the joint's body twist
    qbar2, w2 = qbar0.copy(), v0[k:].copy()
    a = sl.start - k
    qbar2[a:a + sym.nN + sym.nS] = np.concatenate([np.zeros(sym.nN), c0])
    w2[a:a + sym.nN + sym.nS] = vj
    # first-reduced momenta in model2 at q_1 = e, n = e; theta = Ad*_{n^-1} pi
    tmp = ReducedSystem(sym.model2, sys1o.mu)
    kin = tmp.shape_kinematics(qbar2)
    K = metric_from_kinematics(sym.model2, kin)
    Kbar = K[k:, k:] - K[:k, k:].T @ np.linalg.solve(K[:k, :k], K[:k, k:])
    pi = (Kbar @ w2)[sym.idxJ]
    theta = np.linalg.solve(sym.Ad_coords(n0).T, pi)
    T = 0.5 * float(v0 @ metric_from_kinematics(model, kinematics(model, q0)) @ v0)
    S_P = np.sqrt(2 * model.total_mass * max(T, 1e-300))
    kin0 = kinematics(model, q0)
    size = max(1.0, float(np.abs(kin0.g[:, :3, 3]).max()))
    Xw = kin0.X[model.parent[j]] @ model.joints[j].pose                # the joint frame in the world
    theta = _roundoff(theta, lie.Ad(Xw) @ sym.bN, S_P, size)
    system = TwiceReducedSystem(sym, sys1o.mu, theta, check_basic=check_basic)
    Khat = Kbar[np.ix_(sym.idxH, sym.idxH)] - Kbar[np.ix_(sym.idxJ, sym.idxH)].T @ np.linalg.solve(
        Kbar[np.ix_(sym.idxJ, sym.idxJ)], Kbar[np.ix_(sym.idxJ, sym.idxH)])
    r0 = qbar2[sym.idxH]
    p0 = Khat @ w2[sym.idxH]
    state = {"q1": q1_0, "n": n0, "r": r0, "p": p0, "qbar2": qbar2, "w2": w2, "pbar2": Kbar @ w2}
    return system, state


def simulate_twice_reduced(model: MultibodyModel, q0, v0, duration: float, joint: int | str,
                           n_basis: np.ndarray | None = None, sample_dt: float = 0.01,
                           rtol: float = RTOL, atol: float = ATOL):
    """Reduce twice, integrate the twice-reduced equations, reconstruct n and then q_1, every body's trajectory.

    The integrated state is ``(q~_1, q~_2, r, p^, zeta_1, zeta_2)`` with
    ``q_1 = q1_ref exp(b zeta_1)`` and ``n = n_ref exp(b_N zeta_2)``.  Re-centred:
    both sections when their KKS blocks degenerate, every Euler chart of r, and
    both reconstruction coordinates beyond RECONSTRUCTION_RECENTER.  Returns
    ``(trajectory, system, extra)``; ``extra`` has the series of H^, of theta
    (first-reduced and full), of mu, and of the G_mu / N_theta membership of
    the two group elements h.
    """
    sys, st0 = reduce_twice(model, q0, v0, joint, n_basis)
    model2, k, nN = sys.model, sys.k, sys.nN
    n1, n2, nh = sys.n1, sys.n2, sys.nh
    o2, o_r, o_p, o_z1, o_z2 = n1, n1 + n2, n1 + n2 + nh, n1 + n2 + 2 * nh, n1 + n2 + 2 * nh + k
    st = {"centers": {}, "center1": st0["q1"].copy(), "center2": st0["n"].copy(),
          "q1_ref": st0["q1"].copy(), "n_ref": st0["n"].copy()}
    b, bN = sys.sys1.b, sys.sym.bN

    def rhs(t, z):
        tm = sys.terms(z[:n1], z[o2:o_r], z[o_r:o_p], z[o_p:o_z1], st["centers"], st["center1"], st["center2"])
        z1, z2 = z[o_z1:o_z2], z[o_z2:]
        z1_dot = sys.sys1.bpinv @ lie.se3_left_jacobian_inv(-(b @ z1)) @ (b @ tm.xi_b)
        z2_dot = sys.sym.bNpinv @ lie.se3_left_jacobian_inv(-(bN @ z2)) @ (bN @ tm.eta_dot)
        return np.concatenate([tm.qt1_dot, tm.qt2_dot, tm.w, tm.p_dot, z1_dot, z2_dot])

    # Euler charts of r (joints other than 0 and j), then the sections, then the reconstructions
    events, targets = [], []
    for i, jn in enumerate(model2.joints):
        if i in (0, sys.sym.j):
            continue
        for fac, _, sing in jn.type.singular_coordinates:
            pos = int(np.searchsorted(sys.idxH, model2.start[i] + sing - k))
            events.append(lambda t, z, a=o_r + pos: abs(np.cos(z[a])) - RECHART_BELOW)
            targets.append((i, fac, model2.start[i] + sing))
    events.append(lambda t, z: sys.sys1.section_quality(z[:n1]) - SECTION_RECHART_BELOW)
    events.append(lambda t, z: sys.section2_quality(z[o2:o_r]) - SECTION_RECHART_BELOW)
    events.append(lambda t, z: RECONSTRUCTION_RECENTER - np.linalg.norm(z[o_z1:o_z2]))
    events.append(lambda t, z: RECONSTRUCTION_RECENTER - np.linalg.norm(z[o_z2:]))
    nt = len(targets)
    recharts = []

    def on_event(hit, t, z):
        z = z.copy()
        if hit < nt:
            i, fac, a = targets[hit]
            tm = sys.terms(z[:n1], z[o2:o_r], z[o_r:o_p], z[o_p:o_z1], st["centers"], st["center1"], st["center2"])
            q_full = np.concatenate([np.zeros(k), sys.shape_vector(z[o_r:o_p])])
            v_full = np.zeros(model2.D)
            v_full[k + sys.idxJ], v_full[k + sys.idxH] = tm.eta_dot, tm.w
            q_new, v_new, st["centers"] = recenter_chart(model2, q_full, v_full, st["centers"], i, fac)
            z[o_r:o_p] = q_new[k + sys.idxH]
            Khat = sys.terms(z[:n1], z[o2:o_r], z[o_r:o_p], z[o_p:o_z1], st["centers"], st["center1"],
                             st["center2"]).Khat
            z[o_p:o_z1] = Khat @ v_new[k + sys.idxH]
            recharts.append((t, model2.joints[i].name, model2.coordinate_names[a]))
        elif hit == nt:
            st["center1"] = sys.sys1.section_at(z[:n1], st["center1"])[0]
            z[:n1] = 0.0
            recharts.append((t, "section", "q~_1"))
        elif hit == nt + 1:
            st["center2"] = sys._section2(z[o2:o_r], st["center2"])[0]
            z[o2:o_r] = 0.0
            recharts.append((t, "section2", "q~_2"))
        elif hit == nt + 2:
            st["q1_ref"] = st["q1_ref"] @ lie.se3_exp(b @ z[o_z1:o_z2])
            z[o_z1:o_z2] = 0.0
        else:
            st["n_ref"] = st["n_ref"] @ lie.se3_exp(bN @ z[o_z2:])
            z[o_z2:] = 0.0
        return z

    def snapshot():
        return {key: (dict(val) if isinstance(val, dict) else val.copy()) for key, val in st.items()}

    ts = sample_times(duration, sample_dt)
    z0 = np.concatenate([np.zeros(n1 + n2), st0["r"], st0["p"], np.zeros(k + nN)])
    out, snaps, _ = integrate_segments(rhs, z0, ts, events, on_event, snapshot, rtol, atol)
    return _reconstruct(sys, ts, out, snaps, recharts)


def _reconstruct(sys: TwiceReducedSystem, ts, out, snaps, recharts):
    model2, k, nN = sys.model, sys.k, sys.nN
    n1, n2, nh = sys.n1, sys.n2, sys.nh
    o2, o_r, o_p, o_z1, o_z2 = n1, n1 + n2, n1 + n2 + nh, n1 + n2 + 2 * nh, n1 + n2 + 2 * nh + k
    S, N = len(ts), model2.N
    com, quat, link = np.empty((S, N, 3)), np.empty((S, N, 4)), np.empty((S, N, 4, 4))
    energy, mom = np.empty(S), np.empty((S, 6))
    H_hat, theta_full = np.empty(S), np.empty((S, nN))
    h1_res, h2_res = np.empty(S), np.empty(S)
    qs, vs = np.full((S, model2.D), np.nan), np.full((S, model2.D), np.nan)
    P1 = sys.sys1.iso @ np.linalg.pinv(sys.sys1.iso) if sys.sys1.iso.shape[1] else np.zeros((k, k))
    P2 = sys.iso2 @ np.linalg.pinv(sys.iso2) if sys.iso2.shape[1] else np.zeros((nN, nN))
    for s in range(S):
        z, sn = out[s], snaps[s]
        qt1, qt2, r, p = z[:n1], z[o2:o_r], z[o_r:o_p], z[o_p:o_z1]
        tm = sys.terms(qt1, qt2, r, p, sn["centers"], sn["center1"], sn["center2"])
        q1 = sn["q1_ref"] @ lie.se3_exp(sys.sys1.b @ z[o_z1:o_z2])
        n = sn["n_ref"] @ lie.se3_exp(sys.sym.bN @ z[o_z2:])
        kin = sys.kinematics_at(q1, n, r, sn["centers"])
        L = link_poses(model2, kin)
        com[s], quat[s], link[s] = kin.g[:, :3, 3], lie.rotation_to_quaternion(L[:, :3, :3]), L
        v = np.zeros(model2.D)
        v[:k], v[k + sys.idxJ], v[k + sys.idxH] = tm.xi_b, tm.eta_dot, tm.w
        K = metric_from_kinematics(model2, kin)
        energy[s] = 0.5 * v @ K @ v + potential(model2, None, kin=kin)
        mom[s] = spatial_momentum(model2, None, v, kin=kin)
        H_hat[s] = tm.H
        pi = (K @ v)[k + sys.idxJ]                                   # left-trivialised: invariant under q_1
        theta_full[s] = np.linalg.solve(sys.sym.Ad_coords(n).T, pi)
        qs[s, k + sys.idxH], vs[s, :k], vs[s, k + sys.idxJ], vs[s, k + sys.idxH] = r, tm.xi_b, tm.eta_dot, tm.w
        chi1 = sys.sys1.section_at(qt1, sn["center1"])[0]
        e1 = sys.sys1.bpinv @ lie.se3_log(q1 @ lie.se3_inv(chi1))
        h1_res[s] = np.linalg.norm(e1 - P1 @ e1)
        chi2 = sys._section2(qt2, sn["center2"])[0]
        e2 = sys.sym.bNpinv @ lie.se3_log(n @ lie.se3_inv(chi2))
        h2_res[s] = np.linalg.norm(e2 - P2 @ e2)
    tr = Trajectory(np.asarray(ts), qs, vs, out[:, o_p:o_z1], [sn["centers"] for sn in snaps],
                    com, quat, link, energy, mom, list(recharts))
    extra = {"H_hat": H_hat, "theta_full": theta_full, "mu": mom @ sys.sys1.b, "h_outside_G_mu": h1_res,
             "h_outside_N_theta": h2_res, "reduced_state": out}
    return tr, sys, extra
