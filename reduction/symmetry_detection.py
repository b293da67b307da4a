"""Further symmetries of a multibody system (paper 001 §5.1: AP1, AP2, 001 Prop. 5.6, the right action).

Detection.  Every joint group is written in the world frame at q = 0,
``Lie(Q_i) = Ad_{r_i,0} Lie(Y_i)`` (6 x d_i); ``X_p`` is the displacement
``q_1 ... q_p`` of joint i's parent body p (so ``X_p = X_{i-1}`` on a chain).
A detected algebra is returned as a :class:`SymmetryAlgebra` (a basis in that
frame and its dimension).  All conditions are linear in the generator, so each
algebra is the null space of a stacked matrix, one block per random sample:

* AP1 (001 §5.1.1): ``Lie(G_i) = cap_X Ad_X Lie(Q_i)`` over the reachable X_p, i.e.
  the xi in Lie(Q_i) with ``(1 - P_L) Ad_{X^-1} xi = 0`` at every sample.
* AP2 001 (5.42)/(5.43), the left action ``q_i -> n q_i``: moving n along varpi
  moves the subtree of joint i in the world by ``Ad_{X_p} varpi`` and leaves the
  joint velocities (left-trivialised) alone, so the derivative of the kinetic
  energy is 001 (5.43) written in the world frame,
  ``dT/deps = -Pi_sub . [Ad_{X_p} varpi, V_p]``, with Pi_sub the subtree's spatial
  momentum and V_p the parent's spatial twist.  For fixed q this is a quadratic
  form in the velocity; its matrix for every generator is stacked exactly, so
  the random samples are over q only.  With ``potential=True`` the gravity
  wrench of the subtree must also annihilate ``Ad_{X_p} varpi`` (invariance of
  the potential 001 (4.24), needed for a symmetry of H).
* 001 Proposition 5.6 (sufficient): ``[Ad_{X_p} varpi, V_p] = 0`` for every reachable
  V_p; for a child of B_1 this is exactly ``ad_varpi tau_1 = 0`` for all
  tau_1 in Lie(Q_1), independent of q.
* 001 (5.44)-(5.46), the right action ``q_i0 -> q_i0 g`` on an extremity B_i0:
  ``tau^T h'' ad_rho tau = 0`` for every admissible body twist ``tau = X_i0^-1 dX_i0``,
  with ``h'' = Ad*_{r_cm}^-1 h Ad_{r_cm}^-1`` the body's metric on such twists.

How many samples.  For a candidate generator xi the residual of each
condition is a real-analytic function of q (products of sines, cosines and
displacements).  If it is not identically zero it vanishes only on a
measure-zero set, so a random sample removes xi with probability 1.  Stacking
therefore shrinks the candidate space strictly at every sample until it
reaches the true algebra, which takes at most d_i samples; the default
:data:`SAMPLES` = 12 >= 2 * 6 gives that bound twice over, and the margin
keeps the smallest non-zero singular value of the stack far from the
null-space threshold (a sample near a special configuration only weakens one
block).  A singular value between :data:`NULL_TOL` and :data:`RANGE_TOL` (of the
sample-normalised stack) means a nearly-symmetric system and raises.

Where this differs from, or makes precise, the printed text (derived, then checked numerically):

* AP1's ``G_1 x ... x G_N`` does not act as a direct product: its element p_i
  moves the subtree of joint i by p_i in the world, i.e. ``q_i -> X^-1 p_i X q_i``,
  which commutes with G_1 only where p_i centralises Q_1.  G_i is normalised by
  Q_1 (the group generated is a semidirect product), and it descends to the first-
  reduced space as the left translation that 001 §5.2 assumes only in the 001 Prop. 5.6
  case.  The disc-cart shows the gap: AP1 gives all of SE(2), AP2 only SO(2).
* 001 (5.43) sums over i = 2..N for a chain; on a tree the sum runs over the
  subtree of the joint (bodies elsewhere do not move).

The second reduction by a detected group is :mod:`redham.reduction.second_reduction`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import joints as J
from . import lie
from .model import MultibodyModel, kinematics
from .symmetry import classify

#: Random configurations per detected algebra (see the module docstring: d_i <= 6 suffice almost surely).
SAMPLES = 12
#: Singular values of the sample-normalised condition stack below NULL_TOL * sqrt(samples) are its
#: null space (round-off of O(1) products is ~1e-15); above RANGE_TOL * sqrt(samples) they are
#: violations; between the two the system is nearly symmetric and detection refuses.
NULL_TOL = 1e-9
RANGE_TOL = 1e-6


@dataclass(frozen=True)
class SymmetryAlgebra:
    """A detected symmetry algebra of joint ``joint``: ``basis`` (6, dim) in the world frame at q = 0."""

    approach: str
    joint: int
    basis: np.ndarray
    samples: int
    singular_values: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def dim(self) -> int:
        return self.basis.shape[1]

    @property
    def name(self) -> str:
        """The subgroup's type up to conjugation (001 Table 1), e.g. 'R', 'SE(2)', '{e}'."""
        return classify(self.basis)

    @property
    def is_subalgebra(self) -> bool:
        return J.algebra_is_closed(self.basis.T, tol=1e-8)

    def in_joint_frame(self, model: MultibodyModel) -> np.ndarray:
        """The basis as twists of the joint frame (Lie(Y_j)), ``Ad_{r_j,0}^-1`` of the world form."""
        return lie.Ad_inv(model.joints[self.joint].pose) @ self.basis


def length_scale(model: MultibodyModel) -> float:
    """A length that makes rotational and translational twist components commensurate (m)."""
    pts = np.concatenate([model.r_cm[:, :3, 3], model.r0[:, :3, 3]])
    gyr = np.sqrt(np.array([np.trace(b.inertia) / b.mass for b in model.bodies]))
    return float(max(np.abs(pts).max(), gyr.max(), 1e-3))


def _scaling(ell: float) -> np.ndarray:
    """``D = diag(1/ell, 1/ell, 1/ell, 1, 1, 1)``: twists (v/ell, w) have commensurate entries."""
    return np.diag([1 / ell] * 3 + [1.0] * 3)


def random_configuration(model: MultibodyModel, rng: np.random.Generator, ell: float | None = None) -> np.ndarray:
    """Generic coordinates: angles in [-pi, pi] (the middle Euler angle in [-1.2, 1.2]), displacements in [-ell, ell]."""
    ell = length_scale(model) if ell is None else ell
    q = np.empty(model.D)
    for a in range(model.D):
        rot = np.linalg.norm(model.basis[a, 3:]) > 0
        q[a] = rng.uniform(-np.pi, np.pi) if rot else rng.uniform(-ell, ell)
    for i, j in enumerate(model.joints):
        for _, _, sing in j.type.singular_coordinates:
            q[model.start[i] + sing] = rng.uniform(-1.2, 1.2)
    return q


def joint_algebra(model: MultibodyModel, i: int) -> np.ndarray:
    """``Lie(Q_i) = Ad_{r_i,0} Lie(Y_i)`` (6, d_i), world frame at q = 0."""
    return model.Ad_r0[i] @ model.joints[i].type.basis.T


def _body_jacobians(model: MultibodyModel, kin) -> np.ndarray:
    """Spatial Jacobians (N, 6, D): body b's spatial twist is ``Jac[b] v``."""
    on_path = model.Ph[:, model.joint_of_coord]                     # (N, D)
    return on_path[:, None, :] * kin.S[None, :, :]


def _null_space(blocks: list[np.ndarray], cand: np.ndarray, approach: str, joint: int, samples: int,
                D_l: np.ndarray) -> SymmetryAlgebra:
    """The common null space of the stacked blocks, mapped back through ``cand`` (6, d).

    Every block is already divided by the physical scale of its condition (so
    a condition that holds exactly stays at round-off level, ~1e-15).
    """
    d = cand.shape[1]
    Dinv = np.linalg.inv(D_l)
    if d == 0:
        return SymmetryAlgebra(approach, joint, np.zeros((6, 0)), samples)
    if not blocks:
        return SymmetryAlgebra(approach, joint, _tidy(Dinv @ cand), samples)
    M = np.vstack(blocks)
    _, s, Vt = np.linalg.svd(M, full_matrices=True)
    s_full = np.concatenate([s, np.zeros(d - len(s))]) if len(s) < d else s
    scale = np.sqrt(len(blocks))
    amb = (s_full > NULL_TOL * scale) & (s_full < RANGE_TOL * scale)
    if np.any(amb):
        raise ValueError(f"{approach} for joint {joint}: singular values {s_full.tolist()} fall between "
                         f"{NULL_TOL:g} and {RANGE_TOL:g} (x sqrt(samples)): the system is nearly symmetric "
                         "and the symmetry algebra is not determined")
    null = Vt[s_full <= NULL_TOL * scale].T                         # (d, k) coefficients
    return SymmetryAlgebra(approach, joint, _tidy(Dinv @ cand @ null), samples, s_full)


def _safe(x: float) -> float:
    return x if x > 1e-300 else 1.0


def _tidy(basis: np.ndarray) -> np.ndarray:
    """A readable basis of the same span: reduced row-echelon form of the transposed basis."""
    if basis.shape[1] == 0:
        return basis
    B = basis.T.copy()
    r, rows = 0, B.shape[0]
    for c in range(6):
        if r == rows:
            break
        piv = r + np.argmax(np.abs(B[r:, c]))
        if abs(B[piv, c]) < 1e-10:
            continue
        B[[r, piv]] = B[[piv, r]]
        B[r] /= B[r, c]
        for k in range(rows):
            if k != r:
                B[k] -= B[k, c] * B[r]
        r += 1
    B[np.abs(B) < 1e-13] = 0.0
    return B.T


def _candidate(model: MultibodyModel, i: int, D_l: np.ndarray) -> np.ndarray:
    """Orthonormal basis (scaled coordinates) of Lie(Q_i)."""
    L = joint_algebra(model, i)
    if L.shape[1] == 0:
        return np.zeros((6, 0))
    Q, _ = np.linalg.qr(D_l @ L)
    return Q


def require_subgroup(model: MultibodyModel, i: int) -> None:
    """Refuse a joint that is not a displacement subgroup: the symmetries of 001 §5.1 are subgroups of its Q_i."""
    jt = model.joints[i].type
    if jt.dof and not jt.is_subgroup:
        raise ValueError(f"joint {model.joints[i].name!r} ({jt.name}) is not a displacement subgroup; "
                         "the symmetry subgroups of 001 §5.1 are subgroups of a joint group Q_i")


def ap1_algebra(model: MultibodyModel, i: int, samples: int = SAMPLES, seed: int = 0) -> SymmetryAlgebra:
    """AP1: ``Lie(G_i) = cap over reachable X_p of Ad_{X_p} Lie(Q_i)`` (G_1 = Q_1)."""
    require_subgroup(model, i)
    ell = length_scale(model)
    D_l = _scaling(ell)
    cand = _candidate(model, i, D_l)
    p = model.parent[i]
    if p < 0:
        return SymmetryAlgebra("AP1", i, _tidy(np.linalg.inv(D_l) @ cand), 0)
    rng = np.random.default_rng(seed)
    P_perp = np.eye(6) - cand @ cand.T
    Dinv = np.linalg.inv(D_l)
    blocks = []
    for _ in range(samples):
        kin = kinematics(model, random_configuration(model, rng, ell))
        blocks.append(P_perp @ D_l @ lie.Ad_inv(kin.X[p]) @ Dinv @ cand)
    return _null_space(blocks, cand, "AP1", i, samples, D_l)


def _ap2_blocks(model: MultibodyModel, i: int, kin, cand_world: np.ndarray, potential_rows: bool):
    """Per generator, the symmetric matrix of v -> Pi_sub(v) . [Ad_{X_p} varpi, V_p(v)] (upper triangle),
    divided by |P| |J_p| |Ad_{X_p} varpi| (the size the condition has when it fails); with the
    potential, one more row ``W_sub . Ad_{X_p} varpi / (|W_sub| |Ad_{X_p} varpi|)``."""
    p = model.parent[i]
    Jac = _body_jacobians(model, kin)
    sub = model.Ph[:, i] > 0
    P = np.einsum("bij,bjk->ik", kin.I_s[sub], Jac[sub])             # Pi_sub = P v
    Jp = Jac[p]
    ws = lie.Ad(kin.X[p]) @ cand_world                               # spatial generators
    iu = np.triu_indices(model.D)
    cols = []
    for a in range(ws.shape[1]):
        M = P.T @ lie.ad(ws[:, a]) @ Jp
        cols.append((M + M.T)[iu])
    block = np.stack(cols, axis=1) / _safe(np.linalg.norm(P) * np.linalg.norm(Jp) * np.linalg.norm(ws))
    if potential_rows and np.any(model.gravity):
        g = model.gravity
        msub = model.masses[sub].sum()
        mc = (model.masses[sub, None] * kin.g[sub, :3, 3]).sum(axis=0)
        W = np.concatenate([msub * g, np.cross(mc, g)])
        block = np.vstack([block, (W @ ws)[None] / _safe(np.linalg.norm(W) * np.linalg.norm(ws))])
    return block


def ap2_algebra(model: MultibodyModel, i: int, samples: int = SAMPLES, seed: int = 0,
                potential: bool = False) -> SymmetryAlgebra:
    """AP2 001 (5.42)/(5.43): the generators of ``q_i -> n q_i`` that leave K (and, if asked, V) invariant."""
    require_subgroup(model, i)
    ell = length_scale(model)
    D_l = _scaling(ell)
    cand = _candidate(model, i, D_l)
    if model.parent[i] < 0:
        return SymmetryAlgebra("AP2", i, _tidy(np.linalg.inv(D_l) @ cand), 0)
    rng = np.random.default_rng(seed)
    cw = np.linalg.inv(D_l) @ cand
    blocks = [_ap2_blocks(model, i, kinematics(model, random_configuration(model, rng, ell)), cw, potential)
              for _ in range(samples)]
    return _null_space(blocks, cand, "AP2+V" if potential else "AP2", i, samples, D_l)


def ap2_residual(model: MultibodyModel, i: int, basis_world: np.ndarray, samples: int = 4, seed: int = 1,
                 potential: bool = True) -> float:
    """Largest scaled violation of the AP2 conditions (with the potential) by the given generators."""
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(samples):
        kin = kinematics(model, random_configuration(model, rng))
        for col in np.asarray(basis_world, float).T:
            worst = max(worst, float(np.abs(_ap2_blocks(model, i, kin, col[:, None], potential)).max()))
    return worst


def prop56_algebra(model: MultibodyModel, i: int, samples: int = SAMPLES, seed: int = 0) -> SymmetryAlgebra:
    """001 Proposition 5.6's sufficient condition ``[Ad_{X_p} varpi, V_p] = 0`` (= ad_varpi tau_1 = 0 below B_1)."""
    require_subgroup(model, i)
    ell = length_scale(model)
    D_l = _scaling(ell)
    Dinv = np.linalg.inv(D_l)
    cand = _candidate(model, i, D_l)
    p = model.parent[i]
    if p < 0:
        return SymmetryAlgebra("001 Prop 5.6", i, _tidy(Dinv @ cand), 0)
    rng = np.random.default_rng(seed)
    blocks = []
    n = samples if model.parent[p] >= 0 else 1                       # below B_1 the condition is q-independent
    for _ in range(n):
        kin = kinematics(model, random_configuration(model, rng, ell))
        ws = lie.Ad(kin.X[p]) @ Dinv @ cand
        for u in _body_jacobians(model, kin)[p].T:
            nu_ = np.linalg.norm(D_l @ u)
            if nu_ > 1e-300:
                blocks.append(D_l @ lie.ad(u / nu_) @ ws / _safe(np.linalg.norm(D_l @ ws)))
    return _null_space(blocks, cand, "001 Prop 5.6", i, n, D_l)


def right_action_algebra(model: MultibodyModel, i: int, samples: int = SAMPLES, seed: int = 0,
                         potential: bool = False) -> SymmetryAlgebra:
    """001 (5.44)-(5.46): generators rho of ``q_i -> q_i exp(rho)`` on an extremity B_i that leave K (and V) invariant."""
    require_subgroup(model, i)
    if np.any(model.Ph[:, i][np.arange(model.N) != i]):
        raise ValueError(f"body {model.bodies[i].name!r} is not an extremity: 001 (5.44) needs a leaf of the tree")
    ell = length_scale(model)
    D_l = _scaling(ell)
    Dinv = np.linalg.inv(D_l)
    cand = _candidate(model, i, D_l)
    cw = Dinv @ cand
    Ai = lie.Ad_inv(model.r_cm[i])
    hpp = Ai.T @ model.h[i] @ Ai                                     # metric on X_i^-1 dX_i
    rng = np.random.default_rng(seed)
    iu = np.triu_indices(model.D)
    blocks = []
    for _ in range(samples):
        kin = kinematics(model, random_configuration(model, rng, ell))
        Jb = lie.Ad_inv(kin.X[i]) @ _body_jacobians(model, kin)[i]   # admissible body twists
        cols = []
        for a in range(cw.shape[1]):
            M = Jb.T @ hpp @ lie.ad(cw[:, a]) @ Jb
            cols.append((M + M.T)[iu])
        blk = np.stack(cols, axis=1) / _safe(np.linalg.norm(Jb) ** 2 * np.linalg.norm(hpp) * np.linalg.norm(cw))
        if potential and np.any(model.gravity):
            pc = model.r_cm[i][:3, 3]
            vel = np.stack([kin.X[i][:3, :3] @ (c[:3] + np.cross(c[3:], pc)) for c in cw.T], axis=1)
            row = model.gravity @ vel
            blk = np.vstack([blk, row[None] / _safe(np.linalg.norm(model.gravity) * np.linalg.norm(vel))])
        blocks.append(blk)
    return _null_space(blocks, cand, "right 001 (5.46)", i, samples, D_l)


def detect_symmetries(model: MultibodyModel, samples: int = SAMPLES, seed: int = 0) -> dict[int, dict[str, SymmetryAlgebra]]:
    """For every joint that is a subgroup: AP1, AP2 (metric), AP2 with the potential, 001 Prop. 5.6,
    and for an extremity the right action 001 (5.46).  Joints that are not subgroups are left out."""
    out = {}
    for i, j in enumerate(model.joints):
        if j.type.dof == 0 or not j.type.is_subgroup:
            continue
        row = {"AP1": ap1_algebra(model, i, samples, seed), "AP2": ap2_algebra(model, i, samples, seed),
               "AP2+V": ap2_algebra(model, i, samples, seed, potential=True),
               "001 Prop 5.6": prop56_algebra(model, i, samples, seed)}
        if not np.any(np.delete(model.Ph[:, i], i)):
            row["right 001 (5.46)"] = right_action_algebra(model, i, samples, seed)
        out[i] = row
    return out


def format_symmetries(model: MultibodyModel, found: dict[int, dict[str, SymmetryAlgebra]]) -> str:
    lines = []
    for i, row in found.items():
        cells = ", ".join(f"{k}: {a.name} (dim {a.dim})" for k, a in row.items())
        lines.append(f"{model.joints[i].name} [{model.joints[i].type.name}]  {cells}")
    return "\n".join(lines)
