"""The first-joint symmetry (paper 001 Thm 5.1): momentum map, isotropy algebra, sections, 001 Table 2.

G = Q_1 acts on Q by left translation of the first joint's element.  Its Lie
algebra, in world coordinates, is ``g = Ad_{r_1,0} Lie(Y_1)``, spanned by the
columns of a 6 x k basis ``b``; an element is written by its coefficients in
``b``.  The momentum map 001 (5.27) is the system's spatial momentum about the
world origin restricted to g, ``mu_g = b^T Pi`` (docs/design.md: mu = [0 mu1 0 mu2
0 0] means linear momentum mu1 along Y0 and angular momentum mu2 about X0).
"""
from __future__ import annotations


import numpy as np

from . import joints as J
from . import lie
from .model import MultibodyModel

#: Singular values of xi -> ad*_xi mu below KERNEL_TOL * |mu| are its kernel (the
#: isotropy algebra), above RANGE_TOL * |mu| its range; a singular value between
#: the two means mu is near a non-regular value and the reduction refuses.
KERNEL_TOL = 1e-10
RANGE_TOL = 1e-6
#: A generator joins the section's complement only if the orbit velocities of the chosen ones keep
#: their smallest singular value at or above this fraction of the KKS matrix's largest (see
#: :func:`complement`): the section's KKS block is then at worst ~1/0.1^2 = 100x worse conditioned
#: than the orbit form itself, instead of arbitrarily badly.  The paper's complement for 001 §6
#: passes with its weakest generator at 0.24.
COMPLEMENT_CONDITION = 0.1


def first_joint_algebra(model: MultibodyModel) -> np.ndarray:
    """Basis b (6, k) of Lie(Q_1) in world coordinates; refuses if Q_1 is not a subgroup or not the only root."""
    roots = [j.name for j in model.joints if j.parent < 0]
    if len(roots) != 1:
        raise ValueError(f"the first-joint symmetry needs a single joint to the ground, found {roots}")
    j = model.joints[0]
    if j.type.dof == 0:
        raise ValueError(f"first joint {j.name!r} is fixed: there is no first-joint symmetry")
    if not j.type.is_subgroup:
        raise ValueError(f"first joint {j.name!r} ({j.type.name}) is not a displacement subgroup; "
                         "001 Theorem 5.1 needs Q_1 to be a Lie group")
    return model.Ad_r0[0] @ j.type.basis.T


def coords_in(b: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Coefficients of the twist(s) xi (6,) or (6, n) in the basis b (exact for xi in span b)."""
    return np.linalg.lstsq(b, xi, rcond=None)[0]


def structure_constants(b: np.ndarray) -> np.ndarray:
    """c[a, b_, :] = coefficients of [b_a, b_b] in b (the algebra must be closed)."""
    k = b.shape[1]
    br = lie.bracket(b.T[:, None, :], b.T[None, :, :])          # (k, k, 6)
    c = coords_in(b, br.reshape(-1, 6).T).T.reshape(k, k, k)
    return c


def check_gravity_invariant(model: MultibodyModel, b: np.ndarray) -> None:
    """The potential 001 (4.24) must be Q_1-invariant: every generator's rotation parallel to g, translation normal to it."""
    g = model.gravity
    if not np.any(g):
        return
    for col in b.T:
        v, w = col[:3], col[3:]
        if np.linalg.norm(np.cross(w, g)) > 1e-12 * np.linalg.norm(g) * max(1, np.linalg.norm(w)) or \
                abs(v @ g) > 1e-12 * np.linalg.norm(g) * max(1, np.linalg.norm(v)):
            raise ValueError(f"gravity {g.tolist()} breaks the symmetry of the first joint "
                             f"{model.joints[0].name!r} (generator {np.round(col, 6).tolist()})")


def isotropy_algebra(b: np.ndarray, mu_g: np.ndarray) -> np.ndarray:
    """Coefficients (k, k_mu) of a basis of g_mu = {xi : mu([xi, zeta]) = 0 for all zeta in g}.

    One SVD of the matrix C[a, b_] = mu([b_a, b_b]) (docs/design.md, "Isotropy
    algebra").  Raises ValueError when a singular value falls between the
    kernel and range tolerances: mu is then (near) a non-regular value and the
    isotropy dimension is not determined.
    """
    c = structure_constants(b)
    C = np.einsum("abc,c->ab", c, mu_g)
    scale = max(np.linalg.norm(mu_g), 1e-300)
    U, s, Vt = np.linalg.svd(C)
    ambiguous = (s > KERNEL_TOL * scale) & (s < RANGE_TOL * scale)
    if np.any(ambiguous):
        raise ValueError(f"momentum {np.round(mu_g, 12).tolist()} is near a non-regular value: ad*_xi mu has "
                         f"singular values {s.tolist()} between {KERNEL_TOL:g} and {RANGE_TOL:g} of |mu|")
    if not np.any(mu_g):
        return np.eye(b.shape[1])
    return Vt[s <= KERNEL_TOL * scale].T


def complement(b: np.ndarray, iso: np.ndarray, kks: np.ndarray | None = None) -> np.ndarray:
    """Coefficients of a complement C~ of g_mu in g, chosen greedily from the basis b in order.

    For the free joint this picks from E1..E6 (translations first), e.g.
    {E1, E3, E4, E6} for mu = [0 mu1 0 mu2 0 0], the complement of 001 §6.

    Given the KKS matrix ``kks`` (``C_ab = mu([b_a, b_b])``, whose kernel is g_mu), a generator is
    taken only if it keeps the section well conditioned: the orbit velocities ``C e`` of the chosen
    generators (``ad*_e mu``, the columns the KKS block Gamma_11 is made of) must keep their
    smallest singular value at or above :data:`COMPLEMENT_CONDITION` of C's largest.  A generator
    that is merely not *in* g_mu can be arbitrarily close to it (the racecar's linear momentum has
    a vertical part 5e-9 of its size, so E1 and E2 together come within 5e-9 of the isotropy
    translation), and the section then has a KKS block of condition number ~1e8: its coordinates
    race and the integrator crawls.  When no remaining generator passes, the best one is taken.
    """
    k = b.shape[1]
    if kks is not None:
        return _conditioned_complement(np.asarray(kks, float), k - iso.shape[1])
    chosen = [iso[:, i] for i in range(iso.shape[1])]
    out = []
    for a in range(k):
        e = np.zeros(k)
        e[a] = 1.0
        trial = np.stack(chosen + [e], axis=1)
        if np.linalg.matrix_rank(trial, tol=1e-9) == trial.shape[1]:
            chosen.append(e)
            out.append(e)
    return np.stack(out, axis=1) if out else np.zeros((k, 0))


def _conditioned_complement(C: np.ndarray, n: int) -> np.ndarray:
    """``n`` basis generators, in basis order where they pass the conditioning rule of :func:`complement`."""
    k = C.shape[0]
    if n == 0:
        return np.zeros((k, 0))
    floor = COMPLEMENT_CONDITION * np.linalg.svd(C, compute_uv=False)[0]
    chosen: list[int] = []
    while len(chosen) < n:
        rest = [a for a in range(k) if a not in chosen]
        smin = [np.linalg.svd(C[:, chosen + [a]], compute_uv=False)[-1] for a in rest]
        passing = [a for a, s in zip(rest, smin) if s >= floor]
        chosen.append(passing[0] if passing else rest[int(np.argmax(smin))])
    return np.eye(k)[:, sorted(chosen)]


def section_chart(b: np.ndarray, comp: np.ndarray) -> J.JointType:
    """The section chi_mu as a product of exponentials of the complement, translations first:
    ``chi(q~_1) = exp(x E1) exp(z E3) exp(thX E4) exp(thZ E6)`` in 001 §6."""
    twists = (b @ comp).T
    order = sorted(range(len(twists)), key=lambda i: np.linalg.norm(twists[i][3:]) > 1e-12)
    names = []
    for i in order:
        t = twists[i]
        hit = [a for a in range(6) if np.allclose(t, np.eye(6)[a])]
        names.append(["x", "y", "z", "thX", "thY", "thZ"][hit[0]] if hit else f"c{i}")
    return J.JointType("section", (J.Subgroup("C~", twists[order], tuple(names)),))


# --------------------------------------------------------------------------- 001 Table 2

def classify(basis: np.ndarray) -> str:
    """Name the connected subgroup of SE(3) spanned by the twists (6, m) (001 Table 1, up to conjugation)."""
    m = basis.shape[1] if basis.ndim == 2 else 0
    if m == 0:
        return "{e}"
    Q, _ = np.linalg.qr(basis)
    rot_rank = np.linalg.matrix_rank(Q[3:], tol=1e-9)
    abelian = all(np.linalg.norm(lie.bracket(Q[:, i], Q[:, j])) < 1e-9 for i in range(m) for j in range(m))
    if m == 6:
        return "SE(3)"
    if rot_rank == 0:
        return {1: "R", 2: "R^2", 3: "R^3"}[m]
    if rot_rank == 3:
        return "SO(3)" if m == 3 else "?"
    # exactly one rotation direction w
    w_dir = Q[3:, np.argmax(np.linalg.norm(Q[3:], axis=0))]
    w_dir = w_dir / np.linalg.norm(w_dir)
    # the pure translations of the algebra: null space of its rotational part
    _, s, Vt = np.linalg.svd(Q[3:])
    null = Vt[np.sum(s > 1e-9):].T
    T = Q[:3] @ null                        # translation directions (3, m - 1)
    along = T.shape[1] and np.linalg.norm(T.T @ w_dir) > 1e-9
    # pitch of the rotating generator after removing translations in the algebra
    gen = Q @ Vt[0]
    v, w = gen[:3], gen[3:]
    if T.shape[1]:
        v = v - T @ np.linalg.lstsq(T, v, rcond=None)[0]
    pitch = (v @ w) / (w @ w)
    if m == 1:
        return "SO(2)" if abs(pitch) < 1e-9 else "H_p"
    if m == 2:
        return "SO(2)xR" if along else "?"
    if m == 3:
        if not abelian and not along:
            return "SE(2)" if abs(pitch) < 1e-9 else "H_pxR^2"
        return "?"
    if m == 4:
        return "SE(2)xR"
    return "?"


MOMENTUM_CLASSES = ("mu_v != 0, mu_w != 0", "mu_w != 0, mu_v = 0", "mu_w = 0, mu_v != 0", "mu_v = mu_w = 0")


def table2(rng: np.random.Generator | None = None) -> dict[str, dict[str, str]]:
    """G_mu (by name and dimension) for every displacement subgroup as Q_1 and each momentum class.

    Generic directions are drawn for the linear part mu_v and the angular part
    mu_w of a momentum in se(3)*, restricted to Lie(Q_1).
    """
    rng = np.random.default_rng(2015) if rng is None else rng
    groups = {"SE(3)": J.free(), "SE(2)xR": J.planar_prismatic(), "SE(2)": J.planar(), "SO(3)": J.spherical(),
              "R^3": J.prismatic3(), "H_pxR^2": J.helical_planar(), "SO(2)xR": J.cylindrical(),
              "R^2": J.prismatic2(), "SO(2)": J.revolute(), "R": J.prismatic(), "H_p": J.helical()}
    mv, mw = rng.normal(size=3), rng.normal(size=3)
    mus = [np.r_[mv, mw], np.r_[0 * mv, mw], np.r_[mv, 0 * mw], np.zeros(6)]
    out = {}
    for name, jt in groups.items():
        b = jt.basis.T
        row = {}
        for cls, mu in zip(MOMENTUM_CLASSES, mus):
            iso = isotropy_algebra(b, b.T @ mu)
            row[cls] = f"{classify(b @ iso)} (dim {iso.shape[1]})"
        out[name] = row
    return out


def format_table2(table: dict[str, dict[str, str]]) -> str:
    w = max(len(k) for k in table) + 2
    head = "Q_1".ljust(w) + "".join(c.ljust(24) for c in MOMENTUM_CLASSES)
    lines = [head, "-" * len(head)]
    for name, row in table.items():
        lines.append(name.ljust(w) + "".join(row[c].ljust(24) for c in MOMENTUM_CLASSES))
    return "\n".join(lines)
