"""Reference charts split into engine joints, shared by the adapters (pure functions of joint types).

Every reference chart is a product of exponentials (reduction/joints.py), so a
joint is represented exactly by a chain of engine joints, each moving a subset
of its coordinates.  This module holds what the adapters share about that
split; which engine class a piece becomes, and what the engine's notes say,
stay in each adapter.

Segments (Drake, DART: engines with native planar, universal, ball and free
joints).  A :class:`Segment` is one engine joint of a reference joint: a kind
(``revolute``, ``prismatic``, ``screw``, ``planar``, ``universal``, ``ball``,
``free`` or an adapter's own), the chart columns it moves, the constant frame
``G`` aligning the engine joint's canonical axes with the segment's, and for
``ball`` / ``free`` the reference chart its engine coordinates are decoded
through.  :func:`plan` makes the decisions the two adapters share and asks
each for its own (universal joints, other factors).  The state maps
(:func:`engine_state`, :func:`reference_state`, :func:`velocity_map`,
:func:`reference_accelerations`) run over the segments' :class:`Slot` in the
engine's vectors: exact segments are scaled reference coordinates; a ball or
free segment's positions are the adapter's (:class:`Codec`), decoded through
its rotation factor's :class:`EulerChart` (closed form, the state is read at
every sample), and its velocities are its twist in a frame the adapter names,
angular first.

Euler factors (MuJoCo, PyBullet: one engine joint per exponential, a ball for
a whole Euler factor).  :class:`EulerChart` is the chart of one SO(3) Euler
factor in scalar closed forms.  The reference's kernels
(``JointType.evaluate``, ``chart_inverse``, ``lie.so3_exp`` / ``so3_log``) are
batched and cost several times more per call, too much inside a step; this
inverts through the compiled kernel ``euler_inverse`` (``euler_angles``'
closed form, then Newton), and uses :func:`tangent_rate` for the rate and
``lie.cross`` (same bits as ``np.cross``, less overhead).

The two families detect an SO(3) factor differently (:func:`spans_so3`: by
geometry; :func:`is_euler_factor`: a flagged Euler chart); both agree on every
registered joint type, and each is kept as its adapters had it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from redham.engines.base import JointSupport, Unsupported
from redham.reduction import lie
from redham.reduction.compiled import compiled_kernel
from redham.reduction.joints import JOINT_TYPES, JointType, Subgroup, joint_type

E6 = np.eye(6)
I4 = np.eye(4)
#: A twist row's pitch below this (metres per radian) is a revolute joint, not a screw.
PITCH_ZERO = 1e-15


# --------------------------------------------------------------------------- joint support

def support_table(describe: Callable[[str, JointType], JointSupport]) -> dict[str, JointSupport]:
    """``describe(name, jt)`` for every registered joint type (default parameters), in registry order;
    a type whose description raises ``Unsupported`` is ``unsupported`` with that message as the reason."""
    out = {}
    for name in JOINT_TYPES:
        try:
            out[name] = describe(name, joint_type(name))
        except Unsupported as e:
            out[name] = JointSupport("unsupported", str(e))
    return out


# --------------------------------------------------------------------------- Maurer-Cartan

def tangent_rate(T: np.ndarray, thd: np.ndarray) -> np.ndarray:
    """``Tdot thetadot = sum_{l<m} thetadot_l thetadot_m [T_l, T_m]`` (Maurer-Cartan, reduction/joints.py).

    ``T`` is a chart's tangent map: (6, d) twists, or (3, d) angular velocities
    of an SO(3) chart, whose bracket is the cross product.
    """
    product = lie.cross if T.shape[0] == 3 else lie.bracket
    out = np.zeros(T.shape[0])
    for l in range(T.shape[1]):
        for m in range(l + 1, T.shape[1]):
            out += thd[l] * thd[m] * product(T[:, l], T[:, m])
    return out


# --------------------------------------------------------------------------- Euler factors

def axis_rotation(a: np.ndarray, t: float) -> np.ndarray:
    """Rodrigues' rotation about the unit axis ``a`` by ``t`` (scalar arithmetic, no batching)."""
    c, s = math.cos(t), math.sin(t)
    x, y, z = a.tolist() if isinstance(a, np.ndarray) else a
    k = 1.0 - c
    return np.array([[c + k * x * x, k * x * y - s * z, k * x * z + s * y],
                     [k * x * y + s * z, c + k * y * y, k * y * z - s * x],
                     [k * x * z - s * y, k * y * z + s * x, c + k * z * z]])


def is_euler_factor(f: Subgroup) -> bool:
    """A factor flagged as an Euler-angle chart (it has a singular coordinate) of three pure rotations."""
    return f.singular_coordinate is not None and f.dim == 3 and np.allclose(f.basis[:, :3], 0.0)


def is_free_euler(jt: JointType) -> bool:
    """R^3 (the canonical translations) then an Euler factor: a free joint."""
    fs = jt.factors
    return len(fs) == 2 and fs[0].dim == 3 and np.allclose(fs[0].basis, np.eye(6)[:3]) and is_euler_factor(fs[1])


class EulerChart:
    """An Euler-angle SO(3) factor ``R = R_{a1}(t1) R_{a2}(t2) R_{a3}(t3)`` (axes in the moving frame).

    The chart of reduction/joints.py in scalar closed forms (module docstring).
    """

    def __init__(self, f: Subgroup):
        self.axes = np.array(f.basis[:, 3:], float)
        name = f.name
        self.order = name[name.index("[") + 1:-1] if "[" in name else None
        if self.order is None or not np.allclose(self.axes, np.eye(3)[["XYZ".index(c) for c in self.order]]):
            self.order = None   # not a canonical sequence: inverse by Newton from the guess only
            self._ijk = np.array([-1, -1, -1, 0], dtype=np.int64)
        else:                   # joints.euler_angles' closed form: axis indices and the order's sign
            i, j, k = ("XYZ".index(c) for c in self.order.upper())
            self._ijk = np.array([i, j, k, 1 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1], np.int64)
        self._inverse = None

    def tangent(self, th: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``R`` and ``T`` (3x3) with body angular velocity ``omega = T thetadot``, column l = (R_{l+1}..R_3)^T a_l."""
        R1, R2, R3 = (axis_rotation(a, t) for a, t in zip(self.axes, th))
        R23 = R2 @ R3
        T = np.column_stack([R23.T @ self.axes[0], R3.T @ self.axes[1], self.axes[2]])
        return R1 @ R23, T

    #: ``Tdot thetadot`` of ``T`` from :meth:`tangent` (Maurer-Cartan).
    rate = staticmethod(tangent_rate)

    def inverse(self, R: np.ndarray, guess: np.ndarray) -> np.ndarray:
        """Angles of ``R`` on the branch nearest ``guess`` (closed form, 2 pi unwrapping, Newton polish)."""
        return self.decode(R, _NO_SPIN, guess)[0]

    def decode(self, R: np.ndarray, omega: np.ndarray, guess: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`inverse` and the rates ``T^-1 omega`` of the body angular velocity ``omega`` there:
        the compiled kernel :func:`redham.reduction.compiled.euler_inverse`, a few us a call where these
        steps in numpy took a hundred (every engine state read decodes its balls and free joints here)."""
        if self._inverse is None:
            self._inverse = compiled_kernel("euler_inverse")
        return self._inverse(self.axes, self._ijk, np.ascontiguousarray(R, dtype=float),
                             np.asarray(omega, dtype=float), np.asarray(guess, dtype=float))


_NO_SPIN = np.zeros(3)


# --------------------------------------------------------------------------- segments

@dataclass(frozen=True)
class Segment:
    """One engine joint of a reference joint (module docstring)."""

    kind: str                       # revolute, prismatic, screw, planar, universal, ball, free, or the adapter's
    cols: tuple[int, ...]           # which of the joint's own coordinates it moves
    G: np.ndarray = field(default_factory=lambda: I4)
    axes: tuple[np.ndarray, ...] = ()   # 1-d.o.f.: (axis,); an adapter's universal may carry (axis1, axis2)
    scale: float = 1.0              # engine coordinate = scale * reference coordinate (exact kinds)
    pitch: float = 0.0              # screw: metres per radian of the engine angle
    chart: JointType | None = None  # ball / free: the reference chart of these coordinates
    euler: EulerChart | None = None  # ball / free: its rotation factor, for the closed-form decoding

    @property
    def exact(self) -> bool:
        """Whether the engine's coordinates are (scaled) reference coordinates."""
        return self.kind not in ("ball", "free")

    @property
    def axis(self) -> np.ndarray:
        """The axis of a 1-d.o.f. segment."""
        return self.axes[0]


def one_dof(col: int, xi: np.ndarray) -> Segment:
    """The segment of one chart row ``xi = (v, w)``: a translation along ``v`` (scale ``|v|``), or a rotation
    about ``w/|w|`` through ``w x v / |w|^2`` (scale ``|w|``) with pitch ``w.v / |w|^2`` (a screw above
    :data:`PITCH_ZERO`)."""
    v, w = xi[:3], xi[3:]
    om = np.linalg.norm(w)
    if om == 0.0:
        s = np.linalg.norm(v)
        return Segment("prismatic", (col,), axes=(v / s,), scale=s)
    h = float(w @ v) / om**2
    G = lie.se3(p=np.cross(w, v) / om**2)
    if abs(h) <= PITCH_ZERO:
        return Segment("revolute", (col,), G, axes=(w / om,), scale=om)
    return Segment("screw", (col,), G, axes=(w / om,), scale=om, pitch=h)


def one_dof_each(basis: np.ndarray, start: int) -> list[Segment]:
    """A factor as one 1-d.o.f. segment per row (its chart coordinates from ``start``)."""
    return [one_dof(start + k, basis[k]) for k in range(basis.shape[0])]


def spans_so3(f: Subgroup) -> bool:
    """An SO(3) factor: three rotations about orthonormal axes through the origin."""
    if f.dim != 3 or np.any(f.basis[:, :3]):
        return False
    return np.allclose(f.basis[:, 3:] @ f.basis[:, 3:].T, np.eye(3), rtol=0, atol=1e-14)


def plan(jt: JointType, *, universal: Callable[[np.ndarray], Segment | None],
         split: Callable[[np.ndarray, int], list[Segment]] = one_dof_each) -> list[Segment]:
    """The chain of segments that represents ``jt`` exactly (empty for a weld).

    Shared: R^3 then an SO(3) factor is one ``free`` segment; an SO(3) factor a
    ``ball``; SE(2) a ``planar``; SE(2) x R a prismatic along z then a planar.
    The adapter's: ``universal(rows)`` for two rotations through the origin
    (the whole joint as one segment, or None to compose it), and
    ``split(basis, start)`` for every other factor.
    """
    F = jt.factors
    if jt.dof == 0:
        return []
    if len(F) == 2 and np.array_equal(F[0].basis, E6[:3]) and spans_so3(F[1]):
        return [Segment("free", tuple(range(6)), chart=jt, euler=EulerChart(F[1]))]
    rows = jt.basis
    if jt.dof == 2 and len(F) == 2 and not np.any(rows[:, :3]):
        seg = universal(rows)
        if seg is not None:
            return [seg]
    segs: list[Segment] = []
    start = 0
    for f in F:
        b = f.basis
        if spans_so3(f):
            segs.append(Segment("ball", tuple(range(start, start + 3)), chart=JointType("ball", (f,)),
                                euler=EulerChart(f)))
        elif f.dim == 3 and np.array_equal(b, E6[[0, 1, 5]]):
            segs.append(Segment("planar", (start, start + 1, start + 2)))
        elif f.dim == 4 and np.array_equal(b, E6[[0, 1, 2, 5]]):
            # exp(x E1) exp(y E2) exp(z E3) exp(yaw E6) = exp(z E3) * planar(x, y, yaw): E3 commutes with all.
            segs.append(one_dof(start + 2, b[2]))
            segs.append(Segment("planar", (start, start + 1, start + 3)))
        else:
            segs.extend(split(b, start))
        start += f.dim
    return segs


def describe(segs: list[Segment], classes: dict[str, str], notes: dict[str, str],
             massless: tuple[str, str]) -> JointSupport:
    """``native`` (one engine joint, ``classes["weld"]`` without d.o.f.) or ``composed`` (the chain through
    ``massless`` intermediate bodies, singular and plural), with the notes of the kinds it uses."""
    if not segs:
        return JointSupport("native", classes["weld"])
    names = [classes[s.kind] for s in segs]
    extra = sorted({notes[s.kind] for s in segs if s.kind in notes})
    tail = f" ({'; '.join(extra)})" if extra else ""
    if len(segs) == 1:
        return JointSupport("native", names[0] + tail)
    return JointSupport("composed", " + ".join(names) + f" through {len(segs) - 1} massless "
                        f"{massless[0] if len(segs) == 2 else massless[1]}" + tail)


# --------------------------------------------------------------------------- segment states

@dataclass(frozen=True)
class Slot:
    """A segment's place in the engine's state vectors: its first position and velocity index, the
    (absolute) reference coordinates it carries, and whatever constant the adapter's codec needs."""

    seg: Segment
    pq: int
    pv: int
    cols: np.ndarray
    ctx: object = None


class Codec(Protocol):
    """An adapter's ball and free segments, the kinds whose engine coordinates are not the reference's.

    Positions: ``positions(sl, y)`` are the engine's of the segment's displacement ``y``, and
    ``displacement(sl, qe)`` is their inverse as ``(R, p)`` (``p`` None for a ball; ``qe`` from the
    segment's first position on).
    Velocities: with ``Q = velocity_frame(sl, R)`` (``R`` the rotation of ``y``), the engine's are
    ``Q omega`` for a ball and ``(Q omega, Q v)`` for a free segment, ``w = (v, omega)`` its twist in
    its moving frame.  ``Q`` is ``C R`` with a constant ``C`` of the slot (a ball may also take a
    constant ``Q``): :func:`reference_accelerations` relies on ``Qdot = Q omega^``.
    """

    def positions(self, sl: Slot, y: np.ndarray) -> np.ndarray: ...
    def displacement(self, sl: Slot, qe: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]: ...
    def velocity_frame(self, sl: Slot, R: np.ndarray) -> np.ndarray: ...


def _engine_velocity(kind: str, Q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The engine's velocities of a segment's twist ``w = (v, omega)`` (or of the columns of its tangent
    map): ``Q omega`` (ball), ``(Q omega, Q v)`` (free)."""
    if kind == "ball":
        return Q @ w[3:]
    return np.concatenate([Q @ w[3:], Q @ w[:3]])


def _segment_twist(kind: str, Q: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Inverse of :func:`_engine_velocity` (``u`` from the segment's first velocity on)."""
    if kind == "ball":
        return np.concatenate([np.zeros(3), Q.T @ u[:3]])
    return np.concatenate([Q.T @ u[3:6], Q.T @ u[:3]])


def engine_state(slots: list[Slot], codec: Codec, q: np.ndarray, v: np.ndarray,
                 nq: int, nv: int) -> tuple[np.ndarray, np.ndarray]:
    """The engine's positions and velocities of reference ``(q, v)``."""
    qe, ue = np.zeros(nq), np.zeros(nv)
    for sl in slots:
        s, c = sl.seg, sl.cols
        if s.exact:
            qe[sl.pq:sl.pq + len(c)] = s.scale * q[c]
            ue[sl.pv:sl.pv + len(c)] = s.scale * v[c]
            continue
        y, T = s.chart.evaluate(q[c])
        pe = codec.positions(sl, y)
        ve = _engine_velocity(s.kind, codec.velocity_frame(sl, y[:3, :3]), T @ v[c])
        qe[sl.pq:sl.pq + len(pe)] = pe
        ue[sl.pv:sl.pv + len(ve)] = ve
    return qe, ue


def state_dependent(slots: list[Slot], D: int) -> np.ndarray:
    """Mask of the reference coordinates whose engine image (of velocities, and dually of forces)
    changes with the state: those of the ball and free segments."""
    mask = np.zeros(D, bool)
    for sl in slots:
        if not sl.seg.exact:
            mask[sl.cols] = True
    return mask


def reference_state(slots: list[Slot], codec: Codec, qe: np.ndarray, ue: np.ndarray, D: int,
                    guess: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Reference ``(q, v)`` of the engine's state; ``guess`` (the previous q) keeps the angles on a
    continuous branch.  A ball's or free segment's angles come from its rotation in closed form with a
    Newton polish, and its rates ``T^-1 omega`` (:meth:`EulerChart.decode`); a free
    segment's translation is ``p`` and its rate ``R v`` (the chart ``y = (R, p)``, ``w = (R^T pdot, omega)``)."""
    q, v = np.zeros(D), np.zeros(D)
    for sl in slots:
        s, c = sl.seg, sl.cols
        if s.exact:
            q[c] = qe[sl.pq:sl.pq + len(c)] / s.scale
            v[c] = ue[sl.pv:sl.pv + len(c)] / s.scale
            continue
        R, p = codec.displacement(sl, qe[sl.pq:])
        w = _segment_twist(s.kind, codec.velocity_frame(sl, R), ue[sl.pv:])
        ang = c if s.kind == "ball" else c[3:]
        q[ang], v[ang] = s.euler.decode(R, w[3:], np.zeros(3) if guess is None else guess[ang])
        if s.kind == "free":
            q[c[:3]], v[c[:3]] = p, R @ w[:3]
    return q, v


def velocity_map(slots: list[Slot], codec: Codec, q: np.ndarray, nv: int, D: int) -> np.ndarray:
    """``B`` with ``u_engine = B thetadot`` at ``q``, block-diagonal over the segments."""
    B = np.zeros((nv, D))
    for sl in slots:
        s, c = sl.seg, sl.cols
        if s.exact:
            B[sl.pv:sl.pv + len(c), c] = s.scale * np.eye(len(c))
            continue
        y, T = s.chart.evaluate(q[c])
        rows = _engine_velocity(s.kind, codec.velocity_frame(sl, y[:3, :3]), T)
        B[sl.pv:sl.pv + len(rows), c] = rows
    return B


def reference_accelerations(slots: list[Slot], codec: Codec, q: np.ndarray, v: np.ndarray,
                            udot: np.ndarray, D: int) -> np.ndarray:
    """Reference ``thetaddot`` from the engine's ``udot``, through the exact derivative of the map:
    ``T thetaddot = wdot - Tdot thetadot`` per segment (:func:`tangent_rate`), where for a free segment
    ``vdot = Q^T udot_v - omega x v`` since ``Qdot = Q omega^`` (for a ball the same term is
    ``omega x omega = 0``)."""
    a = np.zeros(D)
    for sl in slots:
        s, c = sl.seg, sl.cols
        if s.exact:
            a[c] = udot[sl.pv:sl.pv + len(c)] / s.scale
            continue
        y, T = s.chart.evaluate(q[c])
        w = T @ v[c]
        wdot = _segment_twist(s.kind, codec.velocity_frame(sl, y[:3, :3]), udot[sl.pv:])
        if s.kind == "free":
            wdot[:3] -= np.cross(w[3:], w[:3])
        a[c] = np.linalg.lstsq(T, wdot - tangent_rate(T, v[c]), rcond=None)[0]
    return a
