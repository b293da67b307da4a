"""Open-chain multibody systems with displacement-subgroup joints (paper 001 §§3-4).

Notation.  Bodies B_1..B_N (B_0 is the inertial frame), joint J_i connects B_i
to its parent.  ``r_{i,0}`` is the world pose of J_i's frame at q = 0 and
``r_cm,i`` the world pose of B_i's centre-of-mass frame at q = 0.  Joint J_i's
relative configuration group is the conjugate ``Q_i = r_{i,0} Y_i r_{i,0}^-1``
of its joint-frame subgroup, so with ``X_i = q_1 ... q_i`` (product along the
path from B_0) the COM frame of B_i is at ``F_i(q) = X_i r_cm,i`` 001 (3.22).

Frames in names: ``S`` (6, D) holds the *spatial* (world-frame, about the
world origin) twist of each joint coordinate, ``S[:, a] = Ad_{X_j} T_j[:, c]``;
``V`` (N, 6) the spatial twists of the bodies; ``I_s`` (N, 6, 6) the body
inertias in world coordinates about the origin; ``Pi`` (N, 6) the spatial
momentum of the subtree rooted at each body, (force, moment) about the
origin.  Twists are linear first (docs/design.md).

The metric is assembled as in composite-rigid-body form, which equals
``K = T_q(L_{F^-1} F)^T h T_q(L_{F^-1} F)`` of 001 (4.23) term by term:
``K_ab = S_a^T I^c_k S_b`` with ``I^c_k`` the composite inertia of the deeper
of the two joints' subtrees.  The gradient of the kinetic energy at fixed
velocity uses the Maurer-Cartan structure of the charts (see
:mod:`redham.reduction.joints`): for coordinate ``a`` of joint ``k``,

    dT/dtheta_a = Pi_k . [U_a, S_a],   U_a = V_parent(k) + sum_{l < c} S_l thetadot_l,

where the sum runs over the coordinates of joint k that precede a in its
chart.  This is exact and costs O(D) after the kinematics.

Evaluation cost.  Every quantity above is a sum over the tree, so the model
precomputes the tree as 0/1 matrices (which body moves with which coordinate,
which coordinates precede which) and evaluates each sum as one matrix product;
the only loop is the product of 4x4 poses along the tree in
:func:`kinematics`, one ``dot`` per body.  On these small arrays numpy's cost
is per call, not per element, so the number of numpy calls is what the code
minimises.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg
from scipy.linalg import lapack

from . import lie
from .compiled import CompiledTree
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
        """``h_i = [[m I3, 0], [0, J]]`` at the COM frame (docs/design.md)."""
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


def lumped_inertia(parts: list[tuple[float, np.ndarray, np.ndarray]], axes: np.ndarray):
    """Mass, COM frame and inertia of rigidly joined parts ``(mass, world COM frame, inertia)``,
    the inertia about the combined COM in a frame with rotation ``axes`` (parallel-axis sum)."""
    m = sum(p[0] for p in parts)
    c = sum(mk * F[:3, 3] for mk, F, _ in parts) / m
    Jc = np.zeros((3, 3))
    for mk, F, Jk in parts:
        Rk = axes.T @ F[:3, :3]
        d = axes.T @ (F[:3, 3] - c)
        Jc += Rk @ Jk @ Rk.T + mk * (d @ d * np.eye(3) - np.outer(d, d))
    return m, lie.se3(axes, c), 0.5 * (Jc + Jc.T)


@dataclass
class Kinematics:
    """Everything position-dependent that the metric and its gradient need, at one configuration."""

    y: np.ndarray        # (N, 4, 4) joint-frame displacements y_i(theta_i)
    X: np.ndarray        # (N, 4, 4) X_i = q_1 ... q_i along the path
    g: np.ndarray        # (N, 4, 4) COM frames F_i(q) = X_i r_cm,i
    S: np.ndarray        # (6, D) spatial twist per coordinate
    T: np.ndarray        # (6, D) left-trivialised tangent maps T_{q_i}(L_{q_i^-1} o iota_i), conjugated frame
    I_s: np.ndarray      # (N, 6, 6) spatial inertias about the world origin


#: the largest |translation| of a rest pose (m): 1000 km, far beyond any mechanism, and far inside what the
#: squares and products of lengths in the metric hold (a file's ``pos="1e308 0 0"`` overflows them)
MAX_PLACEMENT_M = 1e6


def validate_placement(who: str, what: str, pose) -> None:
    """Raise ``ValueError`` naming ``who`` if a rest pose (a world pose at q = 0) is not a finite 4x4
    transform within :data:`MAX_PLACEMENT_M` of the world origin."""
    t = np.asarray(pose, float)
    if t.shape != (4, 4) or not np.isfinite(t).all() or np.abs(t[:3, 3]).max() > MAX_PLACEMENT_M:
        at = " ".join(f"{v:g}" for v in t[:3, 3]) if t.shape == (4, 4) else f"shape {t.shape}"
        raise ValueError(f"{who}: its {what} is at ({at}) m; a rest pose must be finite and within "
                         f"{MAX_PLACEMENT_M:g} m of the world origin")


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
        for b in bodies:                        # before any product of lengths can overflow
            validate_placement(f"body {b.name!r}", "COM frame", b.com_pose)
            if b.link_pose is not None:
                validate_placement(f"body {b.name!r}", "link frame", b.link_pose)
        for j in joints:
            validate_placement(f"joint {j.name!r}", "frame", j.pose)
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
        self.generators = lie.FixedTwists(self.basis)             # exp(q_a xi_a) per coordinate, in closed form
        # Ph (001 Corollary 3.2): Ph[i, j] = 1 if the path from B_0 to B_{i} crosses J_{j}.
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
        self._precompute_evaluation()

    def _precompute_evaluation(self) -> None:
        """Constant arrays of the evaluation path (:func:`joint_values` to :func:`hamilton_rhs`)."""
        n, k = self.N, self.joint_of_coord
        self._parents = self.parent.tolist()
        self._one_coordinate = np.array([i for i, j in enumerate(self.joints) if j.type.dof == 1], int)
        self._many_coordinates = tuple(i for i, j in enumerate(self.joints) if j.type.dof > 1)
        self._identity_poses = np.tile(np.eye(4), (n, 1, 1))
        # r_{parent,0}^-1 r_{i,0}: joint i's rest frame seen from its parent's (the world's for a root),
        # so that the joint frame in the world is  X_parent r_{i,0} y_i = (parent's joint frame) r_rel y_i.
        self._rest_from_parent = np.stack([self.r0[i] if p < 0 else self.r0_inv[p] @ self.r0[i]
                                           for i, p in enumerate(self._parents)]) if n else np.zeros((0, 4, 4))
        self._joint_to_com = self.r0_inv @ self.r_cm       # F_i = X_i r_cm,i = (X_i r_{i,0}) r_{i,0}^-1 r_cm,i
        # _moves[i, a] = 1 if coordinate a moves body i (its joint is on B_i's path): V = _moves s,
        # and the momentum of the subtree that coordinate a carries is _moves^T (I_s V).
        self._moves = self.Ph[:, k]
        # _before[a, b] = 1 if coordinate b is on joint(a)'s path strictly before a: U_a = _before s.
        same_joint = k[:, None] == k[None, :]
        self._before = (self._mask_strict_T | (same_joint & np.tri(self.D, k=-1, dtype=bool))).astype(float)
        # The metric's masks as factors: K_ab takes I^c of joint(b) where joint(a) is on b's path (incl),
        # of joint(a) where joint(b) is strictly on a's path (strict_T), and is zero otherwise.
        self._incl, self._strict_T = self._mask_incl.astype(float), self._mask_strict_T.astype(float)
        self._has_gravity = bool(np.any(self.gravity))
        self._Ad_r0_of_coord = self.Ad_r0[k]
        # Pseudo-inertia of each body in its joint's moving frame (see _spatial_inertias)
        pseudo_com = np.zeros((n, 4, 4))
        J = np.array([np.asarray(b.inertia, float) for b in self.bodies]).reshape(n, 3, 3)
        pseudo_com[:, :3, :3] = 0.5 * np.trace(J, axis1=1, axis2=2)[:, None, None] * np.eye(3) - J
        pseudo_com[:, 3, 3] = self.masses
        self._pseudo_inertia = self._joint_to_com @ pseudo_com @ self._joint_to_com.swapaxes(-1, -2)
        self._gravity_force = self.m_sub[k, None] * self.gravity   # (D, 3): the force on each coordinate's subtree

    @cached_property
    def compiled(self) -> CompiledTree:
        """The compiled kernels of the evaluation path on this model (built, and numba loaded, at first use)."""
        return CompiledTree(self)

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


def _joint_arrays(model: MultibodyModel, q: np.ndarray, centers: Centers | None = None, replaced: tuple = ()):
    """All joints' ``y_i(theta_i)`` stacked (N, 4, 4) and their tangent maps ``T^Y`` side by side (6, D).

    A one-coordinate joint without a centre needs no chart evaluation: ``y = exp(theta xi)`` and
    ``T^Y = xi`` (Ad of the empty suffix product); every other joint goes through
    :meth:`JointType.evaluate` on the shared exponentials, except the ``replaced`` joints, whose
    values the caller overwrites.
    """
    exps = model.generators.exp(np.asarray(q, float))
    Y = model._identity_poses.copy()
    Y[model._one_coordinate] = exps[model.start[model._one_coordinate]]
    T = model.basis.T.copy()
    by_joint: dict[int, dict] = {}
    for (i, factor), c in (centers or {}).items():
        by_joint.setdefault(i, {})[factor] = c
    for i in sorted((set(model._many_coordinates) | by_joint.keys()) - set(replaced)):
        sl = model.coords(i)
        Y[i], T[:, sl] = model.joints[i].type.evaluate(q[sl], by_joint.get(i), exps[sl])
    return Y, T


def joint_values(model: MultibodyModel, q: np.ndarray, centers: Centers | None = None):
    """Per joint, ``y_i(theta_i)`` in the joint frame and its tangent map ``T^Y_i`` (6, d_i)."""
    Y, T = _joint_arrays(model, q, centers)
    return list(Y), [T[:, model.coords(i)] for i in range(model.N)]


def kinematics(model: MultibodyModel, q: np.ndarray, centers: Centers | None = None,
               values=None) -> Kinematics:
    """Forward kinematics of the whole tree at ``q`` (``values`` overrides :func:`joint_values`)."""
    if values is None:
        return kinematics_of_joints(model, *_joint_arrays(model, q, centers))
    ys, Ts = values
    return kinematics_of_joints(model, np.stack(ys) if model.N else np.zeros((0, 4, 4)),
                                np.concatenate(Ts, axis=1) if model.D else np.zeros((6, 0)))


def kinematics_of_joints(model: MultibodyModel, Y: np.ndarray, T: np.ndarray) -> Kinematics:
    """Forward kinematics from the joint values ``Y`` (N, 4, 4) and tangent maps ``T`` (6, D).

    The world pose of joint i's moving frame is ``W_i = X_parent r_{i,0} y_i = W_parent (r_{parent,0}^-1
    r_{i,0}) y_i``: one 4x4 product per body along the tree; ``X_i = W_i r_{i,0}^-1``, ``F_i = W_i
    r_{i,0}^-1 r_cm,i``, ``S = Ad_{W_i} T^Y`` and the inertias are batched.
    """
    local = model._rest_from_parent @ Y
    frames: list[np.ndarray] = []
    for c, p in zip(local, model._parents):
        frames.append(c if p < 0 else frames[p].dot(c))
    joint_world = np.array(frames) if model.N else np.zeros((0, 4, 4))
    Tt = T.T[:, :, None]
    S = (lie.Ad(joint_world)[model.joint_of_coord] @ Tt)[:, :, 0].T
    T_conj = (model._Ad_r0_of_coord @ Tt)[:, :, 0].T
    return Kinematics(Y, joint_world @ model.r0_inv, joint_world @ model._joint_to_com, S, T_conj,
                      _spatial_inertias(model, joint_world))


def _pseudo_to_spatial(P: np.ndarray) -> np.ndarray:
    """The spatial inertia ``[[m I, -(mc)^], [(mc)^, tr(Sigma) I - Sigma]]`` of ``P = [[Sigma, mc], [mc^T, m]]``."""
    P = 0.5 * (P + P.T)
    I = np.zeros((6, 6))
    I[:3, :3] = P[3, 3] * np.eye(3)
    I[:3, 3:] = -lie.hat3(P[:3, 3])
    I[3:, :3] = lie.hat3(P[:3, 3])
    I[3:, 3:] = np.trace(P[:3, :3]) * np.eye(3) - P[:3, :3]
    return I


#: ``_pseudo_to_spatial`` as a (16, 36) matrix acting on flattened 4x4 matrices.
_PSEUDO_TO_SPATIAL = np.array([_pseudo_to_spatial(E.reshape(4, 4)).ravel() for E in np.eye(16)])


def _spatial_inertias(model: MultibodyModel, joint_world: np.ndarray) -> np.ndarray:
    """``I_s = Ad_{F^-1}^T h Ad_{F^-1}`` (N, 6, 6) of every body, through its pseudo-inertia.

    The pseudo-inertia ``P = int [x; 1][x; 1]^T dm = [[Sigma, m c], [m c^T, m]]`` of a body moves
    by congruence: it is precomputed in the joint's moving frame and ``P_world = W P W^T`` (two
    products) with W the world pose of that frame.  The spatial inertia about the origin
    is linear in it: ``[[m I, -(m c)^], [(m c)^, tr(Sigma) I - Sigma]]``, which is
    ``[[m I, -m c^], [m c^, R J R^T - m c^ c^]]`` for ``Sigma = R (tr(J)/2 I - J) R^T + m c c^T``.
    """
    P = joint_world @ model._pseudo_inertia @ joint_world.swapaxes(-1, -2)
    return (P.reshape(-1, 16) @ _PSEUDO_TO_SPATIAL).reshape(-1, 6, 6)


def composite_inertias(model: MultibodyModel, kin: Kinematics) -> np.ndarray:
    """``I^c_k = sum over the subtree of B_k of I_s`` (N, 6, 6)."""
    return (model.Ph.T @ kin.I_s.reshape(model.N, 36)).reshape(model.N, 6, 6)


def _coordinate_composites(model: MultibodyModel, kin: Kinematics) -> np.ndarray:
    """``I^c_{joint(a)}`` (D, 6, 6): the composite inertia that coordinate a moves."""
    return (model._moves.T @ kin.I_s.reshape(model.N, 36)).reshape(model.D, 6, 6)


def metric_from_kinematics(model: MultibodyModel, kin: Kinematics) -> np.ndarray:
    """The kinetic energy metric K(q) = FL_q 001 (4.23) in the chart's coordinates (D, D)."""
    St = kin.S.T
    W = (_coordinate_composites(model, kin) @ St[:, :, None])[:, :, 0]    # W[b] = I^c_{joint(b)} S_b
    StW = St @ W.T
    return StW * model._incl + StW.T * model._strict_T


def metric(model: MultibodyModel, q: np.ndarray, centers: Centers | None = None) -> np.ndarray:
    """K(q) of 001 (4.23)."""
    return metric_from_kinematics(model, kinematics(model, q, centers))


def potential(model: MultibodyModel, q: np.ndarray, centers: Centers | None = None, kin: Kinematics | None = None) -> float:
    """Gravity potential 001 (4.24): ``V = -sum_i m_i <g, p_cm,i>``."""
    kin = kinematics(model, q, centers) if kin is None else kin
    return float(-model.masses @ (kin.g[:, :3, 3] @ model.gravity))


def body_twists(model: MultibodyModel, kin: Kinematics, v: np.ndarray) -> np.ndarray:
    """Spatial twists (N, 6) of the bodies for coordinate velocities ``v``."""
    return model._moves @ (kin.S * v).T


def spatial_momentum(model: MultibodyModel, q: np.ndarray, v: np.ndarray, centers: Centers | None = None,
                     kin: Kinematics | None = None) -> np.ndarray:
    """Total spatial momentum in the inertial frame about its origin, (linear, angular)."""
    kin = kinematics(model, q, centers) if kin is None else kin
    V = body_twists(model, kin, v)
    return np.einsum("iab,ib->a", kin.I_s, V)


def com_body_twists(model: MultibodyModel, kin: Kinematics, v: np.ndarray) -> np.ndarray:
    """Body twists of each COM frame, ``F_i^-1 dF_i`` (N, 6): the argument of h_i in 001 (4.23)."""
    return np.einsum("iab,ib->ia", lie.Ad_inv(kin.g), body_twists(model, kin, v))


def kinetic_energy(model: MultibodyModel, q, v, centers: Centers | None = None, kin: Kinematics | None = None) -> float:
    kin = kinematics(model, q, centers) if kin is None else kin
    Vb = com_body_twists(model, kin, v)
    return 0.5 * float(np.einsum("ia,iab,ib->", Vb, model.h, Vb))


def _cholesky(M: np.ndarray) -> np.ndarray:
    """Upper Cholesky factor of a symmetric matrix by LAPACK's potrf; ``LinAlgError`` if not positive definite.

    Called directly: ``scipy.linalg.cho_factor`` / ``cho_solve`` spend ~20 us each on argument
    checks, more than the factorisation of these small matrices.  A NaN reaches a pivot and
    fails like a non-positive one.
    """
    c, info = lapack.dpotrf(M)
    if info != 0:
        raise np.linalg.LinAlgError("matrix is not positive definite")
    return c


def _cho_solve(c: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``M^-1 b`` from the upper factor ``c`` of :func:`_cholesky` (b of shape (n,) or (n, m))."""
    if c.shape[0] == 0:                 # potrs refuses an empty system (a free body has no shape)
        return np.zeros(np.shape(b))
    return lapack.dpotrs(c, b)[0]


def _cho(model: MultibodyModel, K: np.ndarray, q: np.ndarray):
    """``(factor, lower)`` of K as ``scipy.linalg.cho_factor`` returns it; refuses a singular chart by name."""
    try:
        return _cholesky(K), False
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
    return _cho_solve(_cho(model, K, q)[0], np.asarray(p, float))


def hamiltonian(model: MultibodyModel, q, p, centers: Centers | None = None) -> float:
    """H(q, p) = 1/2 p^T K(q)^-1 p + V(q)  001 (4.25)."""
    kin = kinematics(model, q, centers)
    K = metric_from_kinematics(model, kin)
    v = _cho_solve(_cho(model, K, q)[0], np.asarray(p, float))
    return 0.5 * float(np.asarray(p, float) @ v) + potential(model, q, kin=kin)


def _gradient_factors(model: MultibodyModel, kin: Kinematics, Z: np.ndarray):
    """For velocity columns Z (D, n): ``Pi_k(z)`` and ``[U_a(z), S_a]`` at every coordinate a, (D, 6, n) and (D, n, 6).

    With the per-coordinate spatial twists ``s_a = S_a z_a``: body twists ``V = _moves s``, the
    momentum of the subtree each coordinate carries ``Pi = _moves^T (I_s V)``, and ``U = _before s``
    (module docstring).  The n columns ride along in the trailing axis, so each sum over the tree
    is one matrix product whatever n is.
    """
    D, N, n = model.D, model.N, Z.shape[1]
    St = kin.S.T
    s = St[:, :, None] * Z[:, None, :]                                    # (D, 6, n)
    V = (model._moves @ s.reshape(D, 6 * n)).reshape(N, 6, n)
    Pi = (model._moves.T @ (kin.I_s @ V).reshape(N, 6 * n)).reshape(D, 6, n)
    U = (model._before @ s.reshape(D, 6 * n)).reshape(D, 6, n)
    return Pi, lie.bracket(U.swapaxes(1, 2), St[:, None, :])


def _momentum_jacobians(model: MultibodyModel, kin: Kinematics, Pi: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``G[u, a, b] = d(K(q) x_u)_b / dq_a`` (u, D, D) from the gradient factors of columns x_u.

    Linear in the other argument, the polarised gradient is ``d(x^T K y)/dq_a = sum_b G[a, b] y_b`` with

        Pi_k(x) . [U_a(y), S_a] = sum_b before[a, b] (c_a . S_b) y_b,    c_a = -ad*_{S_a} Pi_k(x),
        Pi_k(y) . [U_a(x), S_a] = sum_b (B_a . I^c S_b) y_b,             B_a = [U_a(x), S_a],

    where ``I^c`` is the composite inertia of the deeper of the two joints (zero if neither
    is on the other's path), the same assembly as the metric's.
    """
    St = kin.S.T
    Ic = _coordinate_composites(model, kin)
    W = (Ic @ St[:, :, None])[:, :, 0]                                   # W[b] = I^c_{joint(b)} S_b
    c = -lie.coad_bracket(St[:, None, :], Pi.swapaxes(1, 2))             # (D, u, 6)
    IcB = Ic @ B.swapaxes(1, 2)                                           # (D, 6, u): I^c_{joint(a)} B_a
    G = model._before * (c.swapaxes(0, 1) @ kin.S)
    G += model._incl * (B.swapaxes(0, 1) @ W.T)
    G += model._strict_T * (IcB.transpose(2, 0, 1) @ kin.S)
    return G


def momentum_jacobian(model: MultibodyModel, kin: Kinematics, x: np.ndarray) -> np.ndarray:
    """``G[a, b] = d(K(q) x)_b / dq_a`` at fixed x (D, D), so that ``d(x^T K y)/dq = G y`` for every y."""
    return _momentum_jacobians(model, kin, *_gradient_factors(model, kin, np.asarray(x, float)[:, None]))[0]


def _distinct_columns(X: np.ndarray):
    """The distinct columns of X and, per column of X, the index of its distinct column."""
    U, inverse = np.unique(X, axis=1, return_inverse=True)
    return U, inverse.reshape(-1)


def kinetic_gradient_bilinear(model: MultibodyModel, kin: Kinematics, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """``d/dq_a (x_n^T K(q) y_n)`` for column pairs of X, Y (D, n); returns (D, n).

    Polarisation of the quadratic form below:
    ``d(x^T K y)/dq_a = Pi_k(x) . [U_a(y), S_a] + Pi_k(y) . [U_a(x), S_a]``, evaluated as
    ``G_x y`` with the momentum Jacobian G_x of each distinct column x (:func:`momentum_jacobian`).
    Callers pair a few vectors with many (dK along every shape direction contracted with one
    velocity), so the form, being symmetric, is applied from whichever side has fewer distinct columns.
    """
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    (Ux, ix), (Uy, iy) = _distinct_columns(X), _distinct_columns(Y)
    if Uy.shape[1] < Ux.shape[1]:
        X, Y, Ux, ix = Y, X, Uy, iy
    G = _momentum_jacobians(model, kin, *_gradient_factors(model, kin, Ux))
    return np.einsum("nab,bn->an", G[ix], Y)


def kinetic_gradient(model: MultibodyModel, kin: Kinematics, v: np.ndarray) -> np.ndarray:
    """``dT/dq`` at fixed coordinate velocity: ``Pi_k . [U_a, S_a]`` (module docstring)."""
    Pi, B = _gradient_factors(model, kin, np.asarray(v, float)[:, None])
    return np.einsum("ai,ai->a", Pi[:, :, 0], B[:, 0])


def potential_gradient(model: MultibodyModel, kin: Kinematics) -> np.ndarray:
    """``dV/dq``: minus the subtree's gravity wrench paired with each coordinate's spatial twist.

    The wrench on coordinate a's subtree is ``(m_sub g, c_a x g)`` with ``c_a`` the sum of
    ``m_i p_cm,i`` over the bodies it moves.
    """
    if not model._has_gravity:
        return np.zeros(model.D)
    mc = model._moves.T @ (model.masses[:, None] * kin.g[:, :3, 3])
    wrench = np.concatenate([model._gravity_force, lie.cross(mc, model.gravity)], axis=1)
    return -np.einsum("ai,ai->a", wrench, kin.S.T)


def hamilton_rhs(model: MultibodyModel, q, p, centers: Centers | None = None, tau=None):
    """Hamilton's equations 001 (2.8): ``qdot = dH/dp = K^-1 p``, ``pdot = -dH/dq (+ tau)``.

    ``-dH/dq = dT/dq|_v - dV/dq`` with ``v = K^-1 p`` (the Legendre identity
    ``dH/dq|_p = -dL/dq|_v``); both gradients are exact.
    """
    kin = kinematics(model, q, centers)
    K = metric_from_kinematics(model, kin)
    v = _cho_solve(_cho(model, K, q)[0], np.asarray(p, float))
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
    """J_q of 001 §4 (6N x 6N): block (i, j) = Ad_{(q_{j+1} ... q_i)^-1} = Ad_{X_i^-1 X_j} if J_j is on B_i's path."""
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
