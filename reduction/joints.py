"""Joint types: displacement subgroups of SE(3) (paper 001 Table 1) and their products (001 §3.2.1).

A joint type is an ordered product of *factor subgroups* ``Y_1 ... Y_n``; each
factor is a connected subgroup of SE(3) given by an ordered basis of its Lie
algebra, expressed in the joint frame.  Every chart is a product of
exponentials: with the joint's concatenated basis ``xi_1 .. xi_d``,

    y(theta) = exp(theta_1 xi_1) exp(theta_2 xi_2) ... exp(theta_d xi_d),

so ``theta = 0`` means the joint frame and its child's frame coincide.  For a
factor whose chart can be singular (SO(3) with Euler angles) a constant
*centre* ``c`` of that factor is inserted before its exponentials, ``c
exp(..) exp(..) exp(..)``: the reference re-centres a chart that nears its
singular set by absorbing the current value into ``c`` and restarting the
angles at zero (see :mod:`redham.reduction.integrate`).

The left-trivialised tangent map ``T_q(L_{q^-1} o iota)`` of such a chart has
the closed form (column l, with ``P_l`` the product of every factor after
``exp(theta_l xi_l)``)

    T[:, l] = Ad_{P_l^-1} xi_l,      d T[:, l] / d theta_m = [T[:, l], T[:, m]] (m > l), 0 (m <= l),

which is the Maurer-Cartan equation of the chart; the multibody model uses it
for exact derivatives.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable

import numpy as np

from . import lie

E = np.eye(6)  # E[k] is the basis twist E_{k+1} of paper 001 §6 (linear first)
_EYE4 = np.eye(4)


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n < 1e-12:
        raise ValueError(f"joint axis {v.tolist()} has zero length")
    return v / n


def _perpendicular_pair(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing ``n`` to a right-handed orthonormal frame (t1, t2, n)."""
    helper = np.eye(3)[np.argmin(np.abs(n))]
    t1 = _unit(np.cross(helper, n))
    return t1, np.cross(n, t1)


def twist(v=(0, 0, 0), w=(0, 0, 0)) -> np.ndarray:
    return np.concatenate([np.asarray(v, float), np.asarray(w, float)])


@dataclass(frozen=True)
class Subgroup:
    """A connected Lie subgroup of SE(3) with an ordered basis of its algebra (rows, ``(k, 6)``).

    ``singular_coordinate`` is the index (within this factor) of the angle at
    which the product-of-exponentials chart loses rank (the middle Euler
    angle of SO(3)), or None where the chart is global.
    """

    name: str
    basis: np.ndarray
    coordinates: tuple[str, ...]
    singular_coordinate: int | None = None

    @property
    def dim(self) -> int:
        return self.basis.shape[0]


@dataclass(frozen=True)
class JointType:
    """An ordered product of factor subgroups, its chart and its tangent map.

    ``is_subgroup`` says whether the product itself is a subgroup (a
    displacement subgroup of 001 Table 1); the universal joint, for instance, is
    a product of two SO(2) that is not.
    """

    name: str
    factors: tuple[Subgroup, ...]
    params: dict = field(default_factory=dict)

    # The derived quantities below are cached on the (frozen, immutable) instance: the
    # multibody model reads them on every evaluation.  Arrays are returned read-only.
    @cached_property
    def dof(self) -> int:
        return sum(f.dim for f in self.factors)

    @cached_property
    def basis(self) -> np.ndarray:
        """Concatenated basis ``(dof, 6)`` of all factors, in chart order."""
        basis = np.concatenate([f.basis for f in self.factors], axis=0) if self.factors else np.zeros((0, 6))
        basis.setflags(write=False)
        return basis

    @cached_property
    def generators(self) -> lie.FixedTwists:
        """The basis rows as fixed twists: ``exp(theta_l xi_l)`` and ``Ad_{g^-1} xi_l`` in closed form."""
        return lie.FixedTwists(self.basis)

    @cached_property
    def coordinates(self) -> tuple[str, ...]:
        return tuple(c for f in self.factors for c in f.coordinates)

    @cached_property
    def is_subgroup(self) -> bool:
        return algebra_is_closed(self.basis)

    @cached_property
    def singular_coordinates(self) -> tuple[tuple[int, int, int], ...]:
        """``(factor index, first coordinate of the factor, singular coordinate)`` per singular factor."""
        out, start = [], 0
        for k, f in enumerate(self.factors):
            if f.singular_coordinate is not None:
                out.append((k, start, start + f.singular_coordinate))
            start += f.dim
        return tuple(out)

    def evaluate(self, theta: np.ndarray, centers: dict[int, np.ndarray] | None = None,
                 exps: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The joint-frame pose ``y(theta)`` (4x4) and the left-trivialised tangent map ``T`` (6, dof).

        ``centers`` maps a factor index to its constant centre element;
        ``exps`` may pass precomputed ``exp(theta_l xi_l)`` (dof, 4, 4).

        With the chart written as a sequence ``g_0 g_1 ... g_{n-1}`` of group
        elements (each factor's centre, if any, then its exponentials), the
        suffix products ``P_k = g_k ... g_{n-1}`` give ``y = P_0`` and column l
        ``T[:, l] = Ad_{P_{k+1}^-1} xi_l`` where ``g_k = exp(theta_l xi_l)``.
        """
        basis = self.basis
        if basis.shape[0] == 0:
            return np.eye(4), np.zeros((6, 0))
        if exps is None:
            exps = self.generators.exp(theta)
        # ``after``: per coordinate, the index in seq of the element after its exponential
        seq, after = self._sequence(exps, centers) if centers else (list(exps), slice(1, None))
        if len(seq) == 1:
            return seq[0], basis.T.copy()
        suffix = [_EYE4, seq[-1]]
        for g in reversed(seq[:-1]):
            suffix.append(g.dot(suffix[-1]))
        suffix = np.array(suffix[::-1])  # suffix[k] = P_k, suffix[n] = I
        return suffix[0], self.generators.Ad_inv(suffix[after]).T

    def _sequence(self, exps: np.ndarray, centers: dict[int, np.ndarray]):
        """The chart's elements in order (each factor's centre, if any, then its exponentials) and,
        per coordinate, the index of the element after its exponential."""
        seq: list[np.ndarray] = []
        after: list[int] = []
        l = 0
        for k, f in enumerate(self.factors):
            if k in centers:
                seq.append(centers[k])
            for _ in range(f.dim):
                seq.append(exps[l])
                after.append(len(seq))
                l += 1
        return seq, after

    def chart_quality(self, theta: np.ndarray) -> dict[int, float]:
        """For each factor whose chart can be singular: ``|cos|`` of its singular angle.

        For the product-of-exponentials chart of SO(3) with three distinct
        axes, ``sqrt(det(T^T T))`` of that factor's three columns equals the
        cosine of the middle angle (whatever the centre); 0 means singular.
        """
        return {k: abs(np.cos(theta[sing])) for k, _, sing in self.singular_coordinates}


def euler_angles(R: np.ndarray, order: str) -> np.ndarray:
    """Angles (a, b, c) with ``R = R_order[0](a) R_order[1](b) R_order[2](c)``, middle angle in [-pi/2, pi/2].

    With (i, j, k) the axis indices and s = +1 for a cyclic order (XYZ, YZX,
    ZXY), -1 otherwise: ``b = asin(s R_ik)``, ``a = atan2(-s R_jk, R_kk)``,
    ``c = atan2(-s R_ij, R_ii)``.
    """
    i, j, k = ("XYZ".index(a) for a in order.upper())
    s = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    sin_b = s * float(R[i, k])          # scalars: numpy's ufuncs cost microseconds each on them
    b = math.asin(min(1.0, max(-1.0, sin_b))) if sin_b == sin_b else math.nan     # a NaN stays a NaN
    a = math.atan2(-s * float(R[j, k]), float(R[k, k]))
    c = math.atan2(-s * float(R[i, j]), float(R[i, i]))
    return np.array([a, b, c])


def chart_inverse(jt: JointType, y: np.ndarray, guess: np.ndarray | None = None,
                  centers: dict[int, np.ndarray] | None = None, tol: float = 1e-13) -> np.ndarray:
    """Coordinates ``theta`` with ``y(theta) = y`` (4x4 in the joint frame).

    Newton's method on the group, ``theta += T^+ log(y(theta)^-1 y)`` with the
    exact tangent map, started from ``guess`` (the previous value, which keeps
    angles continuous along a trajectory) or, without one, from closed-form
    values of each factor: angles of a single rotation from its rotation
    vector, Euler angles in closed form, translations by projection.  Raises
    ``ValueError`` if ``y`` is not reachable by the joint.
    """
    d = jt.dof
    if d == 0:
        return np.zeros(0)
    if guess is None:
        guess = np.zeros(d)
        R, pos = y[:3, :3], y[:3, 3]
        start = 0
        for k, f in enumerate(jt.factors):
            Rk = R if not centers or k not in centers else centers[k][:3, :3].T @ R
            w = np.array([b[3:] for b in f.basis])
            if f.singular_coordinate is not None:
                guess[start:start + 3] = euler_angles(Rk, f.name[f.name.index("[") + 1:-1])
            else:
                rv = lie.so3_log(Rk)
                for l in range(f.dim):
                    if np.linalg.norm(w[l]) > 0:
                        guess[start + l] = w[l] @ rv / (w[l] @ w[l])
                    else:
                        guess[start + l] = f.basis[l, :3] @ pos / (f.basis[l, :3] @ f.basis[l, :3])
            start += f.dim
    theta = np.asarray(guess, float).copy()
    for _ in range(60):
        yt, T = jt.evaluate(theta, centers)
        r = lie.se3_log(lie.se3_inv(yt) @ y)
        if np.linalg.norm(r) < tol:
            return theta
        step, *_ = np.linalg.lstsq(T, r, rcond=None)
        theta = theta + step
    yt, T = jt.evaluate(theta, centers)
    res = np.linalg.norm(lie.se3_log(lie.se3_inv(yt) @ y))
    if res > 1e-9:
        raise ValueError(f"{jt.name} joint cannot reach this pose (residual {res:.3g})")
    return theta


def algebra_is_closed(basis: np.ndarray, tol: float = 1e-10) -> bool:
    """Whether span(basis) is closed under the bracket (a Lie subalgebra)."""
    basis = np.asarray(basis, float)
    if basis.shape[0] <= 1:
        return True
    Q, _ = np.linalg.qr(basis.T)
    for a in basis:
        for b in basis:
            c = lie.bracket(a, b)
            if np.linalg.norm(c - Q @ (Q.T @ c)) > tol * max(1.0, np.linalg.norm(c)):
                return False
    return True


# --------------------------------------------------------------------------- factor subgroups

def so2(axis=(0, 0, 1), name="SO(2)") -> Subgroup:
    return Subgroup(name, twist(w=_unit(axis))[None], ("angle",))


def r1(axis=(0, 0, 1), name="R") -> Subgroup:
    return Subgroup(name, twist(v=_unit(axis))[None], ("displacement",))


def helical_group(axis=(0, 0, 1), pitch=0.1) -> Subgroup:
    """``H_p``: rotation about ``axis`` by theta with translation ``pitch * theta`` along it."""
    a = _unit(axis)
    return Subgroup("H_p", twist(v=pitch * a, w=a)[None], ("angle",))


def r2(normal=(0, 0, 1)) -> Subgroup:
    t1, t2 = _perpendicular_pair(_unit(normal))
    return Subgroup("R^2", np.stack([twist(v=t1), twist(v=t2)]), ("u", "v"))


def r3() -> Subgroup:
    return Subgroup("R^3", E[:3].copy(), ("x", "y", "z"))


def so3_euler(order: str = "XYZ") -> Subgroup:
    """SO(3) with the chart ``R_a(t1) R_b(t2) R_c(t3)`` for ``order = 'abc'`` (three distinct axes)."""
    order = order.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise ValueError(f"Euler sequence {order!r} must use each of X, Y, Z once")
    basis = np.stack([E[3 + "XYZ".index(a)] for a in order])
    return Subgroup(f"SO(3)[{order}]", basis, tuple(f"theta{a}" for a in order), singular_coordinate=1)


# --------------------------------------------------------------------------- joint types (001 Table 1)

def fixed() -> JointType:
    return JointType("fixed", ())


def revolute(axis=(0, 0, 1)) -> JointType:
    return JointType("revolute", (so2(axis),), {"axis": tuple(_unit(axis))})


def prismatic(axis=(0, 0, 1)) -> JointType:
    return JointType("prismatic", (r1(axis),), {"axis": tuple(_unit(axis))})


def helical(axis=(0, 0, 1), pitch: float = 0.1) -> JointType:
    """Screw joint; ``pitch`` in metres per radian (Drake's screw pitch is per revolution)."""
    return JointType("helical", (helical_group(axis, pitch),), {"axis": tuple(_unit(axis)), "pitch": float(pitch)})


def cylindrical(axis=(0, 0, 1)) -> JointType:
    """SO(2) x R with aligned axes (001 Table 1 note d): coordinates (angle, displacement)."""
    a = _unit(axis)
    return JointType("cylindrical", (Subgroup("SO(2)xR", np.stack([twist(w=a), twist(v=a)]), ("angle", "displacement")),),
                     {"axis": tuple(a)})


def prismatic2(normal=(0, 0, 1)) -> JointType:
    return JointType("prismatic2", (r2(normal),), {"normal": tuple(_unit(normal))})


def planar() -> JointType:
    """SE(2) in the joint frame's XY plane: ``exp(x E1) exp(y E2) exp(yaw E6)`` = (R_Z(yaw), (x, y, 0))."""
    return JointType("planar", (Subgroup("SE(2)", E[[0, 1, 5]].copy(), ("x", "y", "yaw")),))


def spherical(order: str = "XYZ") -> JointType:
    return JointType("spherical", (so3_euler(order),), {"order": order.upper()})


def prismatic3() -> JointType:
    return JointType("prismatic3", (r3(),))


def helical_planar(pitch: float = 0.1) -> JointType:
    """H_p x R^2: translations in the XY plane and a screw about Z (001 Table 1 note c)."""
    return JointType("helical_planar", (Subgroup("H_pxR^2", np.stack([E[0], E[1], twist(v=(0, 0, pitch), w=(0, 0, 1))]),
                                                 ("x", "y", "angle")),), {"pitch": float(pitch)})


def planar_prismatic() -> JointType:
    """SE(2) x R: planar motion in XY plus translation along Z (001 Table 1 note b)."""
    return JointType("planar_prismatic", (Subgroup("SE(2)xR", E[[0, 1, 2, 5]].copy(), ("x", "y", "z", "yaw")),))


def free(order: str = "YXZ") -> JointType:
    """SE(3) as R^3 then SO(3): ``(R_a R_b R_c, (x, y, z))`` (paper 001 §6 uses order YXZ).

    Coordinates are (x, y, z, then the three angles in chart order); the
    translation is the joint frame's origin in the parent frame.
    """
    return JointType("free", (r3(), so3_euler(order)), {"order": order.upper()})


def universal(axis1=(1, 0, 0), axis2=(0, 1, 0)) -> JointType:
    """Product of two SO(2) (001 §3.2.1): ``R_{axis1}(t1) R_{axis2}(t2)``; not itself a subgroup."""
    return JointType("universal", (so2(axis1, "SO(2)_1"), so2(axis2, "SO(2)_2")),
                     {"axis1": tuple(_unit(axis1)), "axis2": tuple(_unit(axis2))})


def ball_bearing(order: str = "XYZ") -> JointType:
    """R^2 x SO(3) (001 §3.2.1): in-plane translation then a spherical rotation."""
    return JointType("ball_bearing", (r2(), so3_euler(order)), {"order": order.upper()})


#: Registry of joint types: name -> factory taking the type's parameters.
JOINT_TYPES: dict[str, Callable[..., JointType]] = {}


def register_joint_type(name: str, factory: Callable[..., JointType]) -> None:
    """Register a joint type (a factory returning a :class:`JointType`) under ``name``.

    The factory's joint must be a product of subgroups (every factor's
    algebra closed under the bracket); this is checked at registration with
    the default parameters, and every parametrised test exercises it.
    """
    jt = factory()
    for f in jt.factors:
        if not algebra_is_closed(f.basis):
            raise ValueError(f"joint type {name!r}: factor {f.name!r} is not a subgroup (its algebra is not closed)")
    JOINT_TYPES[name.lower()] = factory


def joint_type(name: str, **params) -> JointType:
    """Build a registered joint type by name (any case)."""
    try:
        factory = JOINT_TYPES[name.lower()]
    except KeyError:
        raise ValueError(f"unknown joint type {name!r}; known types: {', '.join(sorted(JOINT_TYPES))}") from None
    return factory(**params)


for _name, _factory in [("fixed", fixed), ("revolute", revolute), ("prismatic", prismatic), ("helical", helical),
                        ("cylindrical", cylindrical), ("prismatic2", prismatic2), ("planar", planar),
                        ("spherical", spherical), ("prismatic3", prismatic3), ("helical_planar", helical_planar),
                        ("planar_prismatic", planar_prismatic), ("free", free), ("universal", universal),
                        ("ball_bearing", ball_bearing)]:
    register_joint_type(_name, _factory)
