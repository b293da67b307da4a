"""Open-chain multibody systems with displacement-subgroup joints (paper 001 §§3-4).

Notation.  Bodies B_1..B_N (B_0 is the inertial frame), joint J_i connects B_i
to its parent.  ``r_{i,0}`` is the world pose of J_i's frame at q = 0 and
``r_cm,i`` the world pose of B_i's centre-of-mass frame at q = 0.  Joint J_i's
relative configuration group is the conjugate ``Q_i = r_{i,0} Y_i r_{i,0}^-1``
of its joint-frame subgroup, so with ``X_i = q_1 ... q_i`` (product along the
path from B_0) the COM frame of B_i is at ``F_i(q) = X_i r_cm,i`` (3.22).

Frames in names: ``S`` (6, D) holds the *spatial* (world-frame, about the
world origin) twist of each joint coordinate, ``S[:, a] = Ad_{X_j} T_j[:, c]``;
``V`` (N, 6) the spatial twists of the bodies; ``I_s`` (N, 6, 6) the body
inertias in world coordinates about the origin; ``Pi`` (N, 6) the spatial
momentum of the subtree rooted at each body, (force, moment) about the
origin.  Twists are linear first (DESIGN.md).

The metric is assembled as in composite-rigid-body form, which equals
``K = T_q(L_{F^-1} F)^T h T_q(L_{F^-1} F)`` of (4.23) term by term:
``K_ab = S_a^T I^c_k S_b`` with ``I^c_k`` the composite inertia of the deeper
of the two joints' subtrees.  The gradient of the kinetic energy at fixed
velocity uses the Maurer-Cartan structure of the charts (see
:mod:`reduction.joints`): for coordinate ``a`` of joint ``k``,

    dT/dtheta_a = Pi_k . [U_a, S_a],   U_a = V_parent(k) + sum_{l < c} S_l thetadot_l,

where the sum runs over the coordinates of joint k that precede a in its
chart.  This is exact and costs O(D) after the kinematics.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from . import lie
from .joints import JointType

#: |cos| of an Euler chart's middle angle below which the chart is treated as
#: singular and evaluation refuses (the metric's condition number grows as
#: 1/cos^2, so 1e-6 is already a condition number ~1e12 on top of the body's own).
CHART_SINGULAR = 1e-6


@dataclass(frozen=True)
class Body:
    """A rigid body: mass, rotational inertia ``J`` about its COM in its COM frame, and rest poses."""

    name: str
    mass: float
    inertia: np.ndarray
    com_pose: np.ndarray          # r_cm,i: world pose of the COM frame at q = 0
    link_pose: np.ndarray | None = None  # world pose of the (URDF) link frame at q = 0; COM frame if None

    def spatial_metric(self) -> np.ndarray:
        """``h_i = [[m I3, 0], [0, J]]`` at the COM frame (DESIGN.md)."""
        h = np.zeros((6, 6))
        h[:3, :3] = self.mass * np.eye(3)
        h[3:, 3:] = self.inertia
        return h


@dataclass(frozen=True)
class Joint:
    """Joint J_i between ``parent`` (a body index, -1 for the inertial frame) and ``child``."""

    name: str
    type: JointType
    parent: int
    child: int
    pose: np.ndarray              # r_{i,0}: world pose of the joint frame at q = 0


def validate_inertia(name: str, mass: float, J: np.ndarray) -> None:
    """Raise ``ValueError`` naming the body if its mass or inertia is not physical."""
    if not np.isfinite(mass) or mass <= 0:
        raise ValueError(f"body {name!r}: mass must be positive, got {mass}")
    J = np.asarray(J, float)
    if J.shape != (3, 3) or not np.all(np.isfinite(J)):
        raise ValueError(f"body {name!r}: inertia must be a finite 3x3 matrix")
    if not np.allclose(J, J.T, rtol=0, atol=1e-12 * max(1.0, np.abs(J).max())):
        raise ValueError(f"body {name!r}: inertia is not symmetric")
    ev = np.linalg.eigvalsh(J)
    if ev[0] <= 0:
        raise ValueError(f"body {name!r}: inertia is not positive definite (eigenvalues {ev.tolist()})")
    a, b, c = ev
    if a + b < c * (1 - 1e-9):
        raise ValueError(f"body {name!r}: inertia violates the triangle inequality "
                         f"({a:.6g} + {b:.6g} < {c:.6g})")


@dataclass
class Kinematics:
    """Everything position-dependent that the metric and its gradient need, at one configuration."""

    y: np.ndarray        # (N, 4, 4) joint-frame displacements y_i(theta_i)
    X: np.ndarray        # (N, 4, 4) X_i = q_1 ... q_i along the path
    g: np.ndarray        # (N, 4, 4) COM frames F_i(q) = X_i r_cm,i
    S: np.ndarray        # (6, D) spatial twist per coordinate
    T: np.ndarray        # (6, D) left-trivialised tangent maps T_{q_i}(L_{q_i^-1} o iota_i), conjugated frame
    I_s: np.ndarray      # (N, 6, 6) spatial inertias about the world origin


class MultibodyModel:
    """An immutable open-chain multibody system: topology as flat arrays, bodies, joints, gravity."""

    def __init__(self, bodies: list[Body], joints: list[Joint], gravity=(0.0, 0.0, 0.0), name: str = "model"):
        self.name = name
        n = len(bodies)
        if len(joints) != n:
            raise ValueError(f"an open chain of {n} bodies needs {n} joints, got {len(joints)}")
        names = [b.name for b in bodies]
        if len(set(names)) != n:
            raise ValueError(f"body names are not unique: {names}")
        for b in bodies:
            validate_inertia(b.name, b.mass, b.inertia)
        by_child: dict[int, Joint] = {}
        for j in joints:
            if not (0 <= j.child < n):
                raise ValueError(f"joint {j.name!r}: child index {j.child} is not a body")
            if not (-1 <= j.parent < n):
                raise ValueError(f"joint {j.name!r}: parent index {j.parent} is not a body")
            if j.child in by_child:
                raise ValueError(f"body {bodies[j.child].name!r} has two parent joints "
                                 f"({by_child[j.child].name!r}, {j.name!r}): the topology is not a tree")
            by_child[j.child] = j
        # Topological order (the paper's labelling): parents before children; detect cycles.
        # Picking the first ready body each time keeps an order that is already topological.
        order, placed = [], {-1}
        while len(order) < n:
            ready = next((i for i in range(n) if i not in placed and by_child[i].parent in placed), None)
            if ready is None:
                stuck = [bodies[i].name for i in range(n) if i not in placed]
                raise ValueError(f"bodies {stuck} are not connected to the ground by a tree (cycle or missing parent)")
            order.append(ready)
            placed.add(ready)
        new = {old: k for k, old in enumerate(order)}
        self.bodies: tuple[Body, ...] = tuple(bodies[i] for i in order)
        self.joints: tuple[Joint, ...] = tuple(
            Joint(by_child[i].name, by_child[i].type, -1 if by_child[i].parent < 0 else new[by_child[i].parent],
                  new[i], np.asarray(by_child[i].pose, float)) for i in order)
        self.gravity = np.asarray(gravity, float)
        self.N = n
        self.parent = np.array([j.parent for j in self.joints])
        dofs = [j.type.dof for j in self.joints]
        self.dof_of = np.array(dofs)
        self.start = np.concatenate([[0], np.cumsum(dofs)[:-1]]).astype(int) if n else np.zeros(0, int)
        self.D = int(sum(dofs))
        self.joint_of_coord = np.repeat(np.arange(n), dofs)
        self.basis = (np.concatenate([j.type.basis for j in self.joints], axis=0) if self.D else np.zeros((0, 6)))
        self.exponentials = lie.OneParameterExps(self.basis)       # q -> exp(q_a xi_a) per coordinate
        # Ph (Corollary 3.2): Ph[i, j] = 1 if the path from B_0 to B_{i} crosses J_{j}.
        Ph = np.zeros((n, n))
        for i in range(n):
            k = i
            while k >= 0:
                Ph[i, k] = 1.0
                k = self.parent[k]
        self.Ph = Ph
        anc = Ph.T.astype(bool)  # anc[j, i]: joint j is on the path to body i (j ancestor-or-equal of i)
        ja, jb = self.joint_of_coord[:, None], self.joint_of_coord[None, :]
        self._mask_incl = anc[ja, jb]
        self._mask_strict_T = (anc & ~np.eye(n, dtype=bool))[jb, ja]
        self.masses = np.array([b.mass for b in self.bodies])
        self.h = np.stack([b.spatial_metric() for b in self.bodies]) if n else np.zeros((0, 6, 6))
        self.r_cm = np.stack([np.asarray(b.com_pose, float) for b in self.bodies]) if n else np.zeros((0, 4, 4))
        self.link_pose = np.stack([np.asarray(b.com_pose if b.link_pose is None else b.link_pose, float)
                                   for b in self.bodies]) if n else np.zeros((0, 4, 4))
        self.r0 = np.stack([j.pose for j in self.joints]) if n else np.zeros((0, 4, 4))
        self.r0_inv = lie.se3_inv(self.r0)
        self.Ad_r0 = lie.Ad(self.r0)
        self.m_sub = Ph.T @ self.masses
        self.total_mass = float(self.masses.sum())
        self.coordinate_names = tuple(f"{j.name}.{c}" for j in self.joints for c in j.type.coordinates)

    # ------------------------------------------------------------------ topology (paper 001 §3.3)
    @property
    def GM(self) -> np.ndarray:
        """Incidence matrix GM (N x (N+1)): row i has -1 at the parent column and +1 at B_i."""
        G = np.zeros((self.N, self.N + 1))
        for i, p in enumerate(self.parent):
            G[i, p + 1] -= 1.0
            G[i, i + 1] += 1.0
        return G

    def coords(self, joint: int) -> slice:
        return slice(self.start[joint], self.start[joint] + self.dof_of[joint])

    def body_index(self, name: str) -> int:
        for i, b in enumerate(self.bodies):
            if b.name == name:
                return i
        raise ValueError(f"no body named {name!r}; bodies: {[b.name for b in self.bodies]}")

    def joint_index(self, name: str) -> int:
        for i, j in enumerate(self.joints):
            if j.name == name:
                return i
        raise ValueError(f"no joint named {name!r}; joints: {[j.name for j in self.joints]}")

    def check_chart(self, q: np.ndarray) -> None:
        """Raise ``ValueError`` naming joint and coordinate if an Euler chart is at its singular set."""
        for i, j in enumerate(self.joints):
            th = q[self.coords(i)]
            for k, start, sing in j.type.singular_coordinates:
                if abs(np.cos(th[sing])) < CHART_SINGULAR:
                    raise ValueError(f"joint {j.name!r}: chart singular at coordinate "
                                     f"{j.type.coordinates[sing]!r} = {th[sing]:.6g} (|cos| < {CHART_SINGULAR})")


Centers = dict  # {(joint index, factor index): 4x4 centre element of that factor}


def joint_values(model: MultibodyModel, q: np.ndarray, centers: Centers | None = None):
    """Per joint, ``y_i(theta_i)`` in the joint frame and its tangent map ``T^Y_i`` (6, d_i)."""
    q = np.asarray(q, float)
    exps = model.exponentials(q)
    ys, Ts = [], []
    for i, j in enumerate(model.joints):
        sl = model.coords(i)
        c = {k: v for (jj, k), v in centers.items() if jj == i} if centers else None
        y, T = j.type.evaluate(q[sl], c, exps[sl])
        ys.append(y)
        Ts.append(T)
    return ys, Ts


def kinematics(model: MultibodyModel, q: np.ndarray, centers: Centers | None = None,
               values=None) -> Kinematics:
    """Forward kinematics of the whole tree at ``q`` (``values`` overrides :func:`joint_values`)."""
    ys, Ts = joint_values(model, q, centers) if values is None else values
    n = model.N
    X = np.empty((n, 4, 4))
    joint_world = np.empty((n, 4, 4))
    for i, p in enumerate(model.parent):
        jw = model.r0[i] @ ys[i]                       # X_i r_{i,0} = X_parent r_{i,0} y_i
        joint_world[i] = jw if p < 0 else X[p] @ jw
        X[i] = joint_world[i] @ model.r0_inv[i]
    Tcat = np.concatenate(Ts, axis=1) if model.D else np.zeros((6, 0))
    k = model.joint_of_coord
    S = np.einsum("aij,ja->ia", lie.Ad(joint_world)[k], Tcat)
    T = np.einsum("aij,ja->ia", model.Ad_r0[k], Tcat)
    g = X @ model.r_cm
    Adgi = lie.Ad_inv(g)
    I_s = np.swapaxes(Adgi, -1, -2) @ model.h @ Adgi
    return Kinematics(np.stack(ys) if n else np.zeros((0, 4, 4)), X, g, S, T, I_s)


def composite_inertias(model: MultibodyModel, kin: Kinematics) -> np.ndarray:
    """``I^c_k = sum over the subtree of B_k of I_s`` (N, 6, 6)."""
    return np.einsum("ik,iab->kab", model.Ph, kin.I_s)


def metric_from_kinematics(model: MultibodyModel, kin: Kinematics) -> np.ndarray:
    """The kinetic energy metric K(q) = FL_q (4.23) in the chart's coordinates (D, D)."""
    Ic = composite_inertias(model, kin)
    W = np.einsum("bij,jb->ib", Ic[model.joint_of_coord], kin.S)     # W[:, b] = I^c_{joint(b)} S_b
    StW = kin.S.T @ W
    return np.where(model._mask_incl, StW, 0.0) + np.where(model._mask_strict_T, StW.T, 0.0)


def metric(model: MultibodyModel, q: np.ndarray, centers: Centers | None = None) -> np.ndarray:
    """K(q) of (4.23)."""
    return metric_from_kinematics(model, kinematics(model, q, centers))


def potential(model: MultibodyModel, q: np.ndarray, centers: Centers | None = None, kin: Kinematics | None = None) -> float:
    """Gravity potential (4.24): ``V = -sum_i m_i <g, p_cm,i>``."""
    kin = kinematics(model, q, centers) if kin is None else kin
    return float(-model.masses @ (kin.g[:, :3, 3] @ model.gravity))


def body_twists(model: MultibodyModel, kin: Kinematics, v: np.ndarray) -> np.ndarray:
    """Spatial twists (N, 6) of the bodies for coordinate velocities ``v``."""
    contrib = np.zeros((model.N, 6))
    np.add.at(contrib, model.joint_of_coord, (kin.S * v).T)
    return model.Ph @ contrib


def spatial_momentum(model: MultibodyModel, q: np.ndarray, v: np.ndarray, centers: Centers | None = None,
                     kin: Kinematics | None = None) -> np.ndarray:
    """Total spatial momentum in the inertial frame about its origin, (linear, angular)."""
    kin = kinematics(model, q, centers) if kin is None else kin
    V = body_twists(model, kin, v)
    return np.einsum("iab,ib->a", kin.I_s, V)


def com_body_twists(model: MultibodyModel, kin: Kinematics, v: np.ndarray) -> np.ndarray:
    """Body twists of each COM frame, ``F_i^-1 dF_i`` (N, 6): the argument of h_i in (4.23)."""
    return np.einsum("iab,ib->ia", lie.Ad_inv(kin.g), body_twists(model, kin, v))


def kinetic_energy(model: MultibodyModel, q, v, centers: Centers | None = None) -> float:
    kin = kinematics(model, q, centers)
    Vb = com_body_twists(model, kin, v)
    return 0.5 * float(np.einsum("ia,iab,ib->", Vb, model.h, Vb))


def _cho(model: MultibodyModel, K: np.ndarray, q: np.ndarray):
    try:
        return scipy.linalg.cho_factor(K)
    except np.linalg.LinAlgError:
        model.check_chart(q)
        raise ValueError(f"the metric of {model.name!r} is not positive definite at this configuration") from None


def legendre(model: MultibodyModel, q, v, centers: Centers | None = None) -> np.ndarray:
    """FL_q: velocities to momenta, ``p = K(q) v``."""
    return metric(model, q, centers) @ np.asarray(v, float)


def legendre_inverse(model: MultibodyModel, q, p, centers: Centers | None = None) -> np.ndarray:
    """FL_q^-1: momenta to velocities, ``v = K(q)^-1 p`` (refuses at a chart singularity)."""
    model.check_chart(np.asarray(q, float))
    K = metric(model, q, centers)
    return scipy.linalg.cho_solve(_cho(model, K, q), np.asarray(p, float))


def hamiltonian(model: MultibodyModel, q, p, centers: Centers | None = None) -> float:
    """H(q, p) = 1/2 p^T K(q)^-1 p + V(q)  (4.25)."""
    kin = kinematics(model, q, centers)
    K = metric_from_kinematics(model, kin)
    v = scipy.linalg.cho_solve(_cho(model, K, q), np.asarray(p, float))
    return 0.5 * float(np.asarray(p, float) @ v) + potential(model, q, kin=kin)


def _partial_velocities(model: MultibodyModel, kin: Kinematics, X: np.ndarray):
    """For velocity columns X (D, n): body twists V (n, N, 6), subtree momenta Pi (n, N, 6), U_a (n, D, 6)."""
    s = np.einsum("ia,an->nai", kin.S, X)                        # per-coordinate spatial twists
    contrib = np.zeros((X.shape[1], model.N, 6))
    np.add.at(contrib, (slice(None), model.joint_of_coord), s)
    V = np.einsum("ij,njk->nik", model.Ph, contrib)
    Pi = np.einsum("ji,njk->nik", model.Ph, np.einsum("iab,nib->nia", kin.I_s, V))
    k = model.joint_of_coord
    cums = np.cumsum(s, axis=1) - s                              # exclusive prefix sums over coordinates
    within = cums - cums[:, model.start[k]]                      # ... restricted to the coordinate's joint
    par = model.parent[k]
    Vpar = np.where((par >= 0)[None, :, None], V[:, np.maximum(par, 0)], 0.0)
    return V, Pi, Vpar + within


def kinetic_gradient_bilinear(model: MultibodyModel, kin: Kinematics, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """``d/dq_a (x_n^T K(q) y_n)`` for column pairs of X, Y (D, n); returns (D, n).

    Polarisation of the quadratic form below:
    ``d(x^T K y)/dq_a = Pi_k(x) . [U_a(y), S_a] + Pi_k(y) . [U_a(x), S_a]``.
    """
    _, Pix, Ux = _partial_velocities(model, kin, X)
    _, Piy, Uy = _partial_velocities(model, kin, Y)
    k = model.joint_of_coord
    St = kin.S.T[None]
    return (np.einsum("nai,nai->an", Pix[:, k], lie.bracket(Uy, St))
            + np.einsum("nai,nai->an", Piy[:, k], lie.bracket(Ux, St)))


def kinetic_gradient(model: MultibodyModel, kin: Kinematics, v: np.ndarray) -> np.ndarray:
    """``dT/dq`` at fixed coordinate velocity: ``Pi_k . [U_a, S_a]`` (module docstring)."""
    _, Pi, U = _partial_velocities(model, kin, np.asarray(v, float)[:, None])
    return np.einsum("ai,ai->a", Pi[0, model.joint_of_coord], lie.bracket(U[0], kin.S.T))


def potential_gradient(model: MultibodyModel, kin: Kinematics) -> np.ndarray:
    """``dV/dq``: minus the subtree's gravity wrench paired with each coordinate's spatial twist."""
    if not np.any(model.gravity):
        return np.zeros(model.D)
    mc = model.Ph.T @ (model.masses[:, None] * kin.g[:, :3, 3])      # sum over subtree of m_i p_cm,i
    k = model.joint_of_coord
    force = model.m_sub[k, None] * model.gravity                      # (D, 3)
    moment = np.cross(mc[k], model.gravity)
    return -(np.einsum("ai,ia->a", force, kin.S[:3]) + np.einsum("ai,ia->a", moment, kin.S[3:]))


def hamilton_rhs(model: MultibodyModel, q, p, centers: Centers | None = None, tau=None):
    """Hamilton's equations (2.8): ``qdot = dH/dp = K^-1 p``, ``pdot = -dH/dq (+ tau)``.

    ``-dH/dq = dT/dq|_v - dV/dq`` with ``v = K^-1 p`` (the Legendre identity
    ``dH/dq|_p = -dL/dq|_v``); both gradients are exact.
    """
    kin = kinematics(model, q, centers)
    K = metric_from_kinematics(model, kin)
    v = scipy.linalg.cho_solve(_cho(model, K, q), np.asarray(p, float))
    pdot = kinetic_gradient(model, kin, v) - potential_gradient(model, kin)
    if tau is not None:
        pdot = pdot + tau
    return v, pdot


def hamiltonian_gradient(model: MultibodyModel, q, p, centers: Centers | None = None):
    """``(dH/dq, dH/dp)``."""
    v, pdot = hamilton_rhs(model, q, p, centers)
    return -pdot, v


# ------------------------------------------------------------------ the paper's block matrices

def block_J(model: MultibodyModel, kin: Kinematics) -> np.ndarray:
    """J_q of §4 (6N x 6N): block (i, j) = Ad_{(q_{j+1} ... q_i)^-1} = Ad_{X_i^-1 X_j} if J_j is on B_i's path."""
    n = model.N
    J = np.zeros((6 * n, 6 * n))
    for i in range(n):
        for j in range(n):
            if model.Ph[i, j]:
                J[6 * i:6 * i + 6, 6 * j:6 * j + 6] = lie.Ad(lie.se3_inv(kin.X[i]) @ kin.X[j])
    return J


def body_jacobian(model: MultibodyModel, kin: Kinematics) -> np.ndarray:
    """``T_q(L_{F(q)^-1} o F) = diag(Ad_{r_cm,i}^-1) J_q diag(T_{q_i}(L_{q_i^-1} o iota_i))`` (6N, D)."""
    n = model.N
    Tdiag = np.zeros((6 * n, model.D))
    for i in range(n):
        Tdiag[6 * i:6 * i + 6, model.coords(i)] = kin.T[:, model.coords(i)]
    Adr = scipy.linalg.block_diag(*[lie.Ad_inv(r) for r in model.r_cm])
    return Adr @ block_J(model, kin) @ Tdiag


def link_poses(model: MultibodyModel, kin: Kinematics) -> np.ndarray:
    """World poses (N, 4, 4) of the link frames (URDF link frames; COM frames where none was given)."""
    return kin.X @ model.link_pose
