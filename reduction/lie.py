"""Pure kernels for SO(3) and SE(3) on numpy arrays.

Conventions (paper 001 §6, docs/design.md):

* An element of SE(3) is a 4x4 homogeneous matrix ``g = [[R, p], [0, 1]]``.
* A twist ``xi = (v, w)`` is linear first; the basis E1..E3 are translations and
  E4..E6 rotations about X, Y, Z, so ``hat(xi) = [[w^, v], [0, 0]]``.
* ``Ad_g = [[R, p^ R], [0, R]]``, ``ad_xi = [[w^, v^], [0, w^]]`` and
  ``[xi, eta] = ad_xi eta`` is the matrix commutator of the hats.
* Duals (momenta, wrenches) are (force, moment); ``Ad*_g = Ad_g^T``.

Every function accepts leading batch dimensions where it says ``(..., n)``.
Closed forms whose coefficients lose precision near zero angle switch to
their Taylor series below one threshold, :data:`SMALL_ANGLE`; the series are
kept to the theta**8 term, so their truncation error there is below 1e-17.
"""
from __future__ import annotations

import math

import numpy as np

#: Angle (rad) below which every closed form is replaced by its Taylor series.
#: Above it, the worst-conditioned coefficient used here ((2 phi - 3 sin phi +
#: phi cos phi) / (2 phi^5)) still has relative error < 1e-10 and enters
#: multiplied by phi^4, so every result is accurate to float64 round-off on both sides.
SMALL_ANGLE = 0.1


# --------------------------------------------------------------------------- so(3)

# On the small arrays of a multibody evaluation numpy's cost is per call, not per element, so the
# linear and bilinear maps below are written as one matrix product with a constant table
# (every entry 0 or +-1, so the result is the formula's, exactly or to round-off of a signed sum).
_HAT3 = np.array([[[0, 0, 0], [0, 0, -1], [0, 1, 0]],
                  [[0, 0, 1], [0, 0, 0], [-1, 0, 0]],
                  [[0, -1, 0], [1, 0, 0], [0, 0, 0]]], dtype=float).reshape(3, 9)   # row j: hat(e_j)


def _table_of(f, n: int) -> np.ndarray:
    """The matrix M (n*n, m) with ``f(x, y) = (x y^T).ravel() @ M`` for a bilinear f of two n-vectors."""
    E = np.eye(n)
    return np.array([f(E[i], E[j]) for i in range(n) for j in range(n)], dtype=float)


def _bilinear(x: np.ndarray, y: np.ndarray, table: np.ndarray) -> np.ndarray:
    """A bilinear map over the last axes (leading axes broadcast) from its :func:`_table_of`."""
    outer = x[..., :, None] * y[..., None, :]
    return outer.reshape(outer.shape[:-2] + (table.shape[0],)) @ table


def hat3(w: np.ndarray) -> np.ndarray:
    """The skew matrix ``w^`` with ``w^ u = w x u``; ``(..., 3) -> (..., 3, 3)``."""
    w = np.asarray(w, dtype=float)
    return (w @ _HAT3).reshape(w.shape[:-1] + (3, 3))


def vee3(W: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hat3` (the skew part of ``W``); ``(..., 3, 3) -> (..., 3)``."""
    W = np.asarray(W, dtype=float)
    return 0.5 * np.stack([W[..., 2, 1] - W[..., 1, 2],
                           W[..., 0, 2] - W[..., 2, 0],
                           W[..., 1, 0] - W[..., 0, 1]], axis=-1)


def _by_angle(theta, series, closed):
    """A coefficient of the rotation angle: ``series(t^2)`` below :data:`SMALL_ANGLE`, ``closed(t, sin, cos)`` above.

    A single angle is evaluated on Python floats (as a 0-d array each operation would be a
    numpy call); a batch through ``np.where``.
    """
    if np.ndim(theta) == 0:
        t = float(theta)
        return np.float64(series(t * t) if t < SMALL_ANGLE else closed(t, math.sin, math.cos))
    t = np.asarray(theta, dtype=float)
    small = t < SMALL_ANGLE
    ts = np.where(small, 1.0, t)  # avoids 0/0 in the branch that is discarded
    return np.where(small, series(t * t), closed(ts, np.sin, np.cos))


def _coefficients(theta: np.ndarray):
    """A = sin t / t, B = (1 - cos t) / t^2, C = (t - sin t) / t^3, with series near 0."""
    return (_by_angle(theta, lambda t2: 1 - t2 / 6 * (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72))),
                      lambda t, sin, cos: sin(t) / t),
            _by_angle(theta, lambda t2: 0.5 * (1 - t2 / 12 * (1 - t2 / 30 * (1 - t2 / 56 * (1 - t2 / 90)))),
                      lambda t, sin, cos: (1 - cos(t)) / t**2),
            _by_angle(theta, lambda t2: (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72 * (1 - t2 / 110)))) / 6,
                      lambda t, sin, cos: (t - sin(t)) / t**3))


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula ``exp(w^) = I + A w^ + B w^2``; ``(..., 3) -> (..., 3, 3)``."""
    w = np.asarray(w, dtype=float)
    A, B, _ = _coefficients(np.linalg.norm(w, axis=-1))
    W = hat3(w)
    return np.eye(3) + A[..., None, None] * W + B[..., None, None] * (W @ W)


def _quaternion_outer(R):
    """``4 q q^T`` of the unit quaternion of a rotation R, which is linear in R (plus a constant)."""
    (a, b, c), (d, e, f), (g, h, i) = R
    return np.array([[1 + a + e + i, h - f, c - g, d - b],
                     [h - f, 1 + a - e - i, b + d, c + g],
                     [c - g, b + d, 1 - a + e - i, f + h],
                     [d - b, c + g, f + h, 1 - a - e + i]])


_QUAT_CONST = _quaternion_outer(np.zeros((3, 3))).ravel()
_QUAT_TABLE = np.array([_quaternion_outer(E.reshape(3, 3)).ravel() for E in np.eye(9)]) - _QUAT_CONST
_QUAT_PIVOTS = np.array([[1, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [1, 0, 1, 0],
                         [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [1, 0, 0, 1]], dtype=float)   # (tr R, R00, R11, R22)


def rotation_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix (Shepperd's method).

    Row k of ``4 q q^T`` is ``4 q_k q``; Shepperd divides the row whose pivot is largest (chosen
    among tr R, R00, R11, R22) by ``2 sqrt(4 q_k^2)``.  Batched without branches: all four rows
    are one product with a constant table.
    """
    R = np.asarray(R, dtype=float)
    batch = R.shape[:-2]
    r = R.reshape(-1, 9)
    M = (r @ _QUAT_TABLE + _QUAT_CONST).reshape(-1, 4, 4)
    n, k = np.arange(len(r)), (r @ _QUAT_PIVOTS).argmax(axis=1)
    q = M[n, k] / (2 * np.sqrt(M[n, k, k]))[:, None]
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(batch + (4,))


def quaternion_to_rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion (w, x, y, z) (normalised first), of one or of a batch (..., 4).

    One quaternion is converted in Python floats: the engine adapters convert one at a time, per state
    read, where numpy's fixed cost per operation is most of the work."""
    q = np.asarray(q, dtype=float)
    if q.shape == (4,):
        rows = _quaternion_rows(*(q / math.sqrt(q @ q)).tolist())
        return np.array(rows)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    rows = _quaternion_rows(q[..., 0], q[..., 1], q[..., 2], q[..., 3])
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def _quaternion_rows(w, x, y, z):
    """The rows of the rotation of the unit quaternion (w, x, y, z), of floats or of arrays alike."""
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector ``w`` with ``exp(w^) = R`` and ``|w| <= pi``.

    Computed from the quaternion as ``w = 2 atan2(|v|, qw) v / |v|``, which is
    accurate at every angle, near 0 and near pi alike (an arccos of the trace
    is not: it cannot resolve angles below ~1.5e-8 rad).
    """
    q = rotation_to_quaternion(R)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    small = s < 1e-8
    ratio = np.where(small, 2.0 / np.where(q[..., 0] == 0, 1.0, q[..., 0]),
                     2 * np.arctan2(s, q[..., 0]) / np.where(small, 1.0, s))
    return ratio[..., None] * v


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Angle of a rotation, ``2 atan2(|v|, |w|)`` of its quaternion (docs/design.md metric)."""
    q = rotation_to_quaternion(R)
    return 2 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def so3_left_jacobian(w: np.ndarray) -> np.ndarray:
    """``J_l(w) = int_0^1 exp(s w^) ds = I + B w^ + C w^2`` (so(3) part of Theta)."""
    w = np.asarray(w, dtype=float)
    _, B, C = _coefficients(np.linalg.norm(w, axis=-1))
    W = hat3(w)
    return np.eye(3) + B[..., None, None] * W + C[..., None, None] * (W @ W)


def so3_left_jacobian_inv(w: np.ndarray) -> np.ndarray:
    """Inverse of :func:`so3_left_jacobian`: ``I - w^/2 + D w^2``, D = (1 - A/(2B)) / t^2."""
    w = np.asarray(w, dtype=float)
    D = _by_angle(np.linalg.norm(w, axis=-1), lambda t2: 1 / 12 + t2 / 720 + t2 * t2 / 30240 + t2**3 / 1209600,
                  lambda t, sin, cos: (1 - (sin(t) / t) / (2 * (1 - cos(t)) / t**2)) / t**2)
    W = hat3(w)
    return np.eye(3) - 0.5 * W + D[..., None, None] * (W @ W)


# --------------------------------------------------------------------------- se(3)

def hat6(xi: np.ndarray) -> np.ndarray:
    """``(v, w) -> [[w^, v], [0, 0]]``; ``(..., 6) -> (..., 4, 4)``."""
    xi = np.asarray(xi, dtype=float)
    out = np.zeros(xi.shape[:-1] + (4, 4))
    out[..., :3, :3] = hat3(xi[..., 3:])
    out[..., :3, 3] = xi[..., :3]
    return out


def vee6(X: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hat6`; ``(..., 4, 4) -> (..., 6)``."""
    X = np.asarray(X, dtype=float)
    return np.concatenate([X[..., :3, 3], vee3(X[..., :3, :3])], axis=-1)


def se3(R: np.ndarray | None = None, p: np.ndarray | None = None) -> np.ndarray:
    """The homogeneous matrix of rotation ``R`` and translation ``p``."""
    g = np.eye(4)
    if R is not None:
        g[:3, :3] = R
    if p is not None:
        g[:3, 3] = p
    return g


def se3_inv(g: np.ndarray) -> np.ndarray:
    """``g^-1 = [[R^T, -R^T p], [0, 1]]``; ``(..., 4, 4)``."""
    g = np.asarray(g, dtype=float)
    out = np.zeros_like(g)
    Rt = np.swapaxes(g[..., :3, :3], -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, g[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def _barfoot_Q(xi: np.ndarray) -> np.ndarray:
    """Upper-right block of the SE(3) left Jacobian (Barfoot, State Estimation, eq. 7.86)."""
    rho, phi = xi[..., :3], xi[..., 3:]
    t = np.linalg.norm(phi, axis=-1)
    c1 = _by_angle(t, lambda t2: (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72 * (1 - t2 / 110)))) / 6,
                   lambda t, sin, cos: (t - sin(t)) / t**3)
    c2 = _by_angle(t, lambda t2: 1 / 24 - t2 / 720 + t2**2 / 40320 - t2**3 / 3628800 + t2**4 / 479001600,
                   lambda t, sin, cos: (t**2 / 2 + cos(t) - 1) / t**4)
    c3 = _by_angle(t, lambda t2: 1 / 120 - t2 / 2520 + t2**2 / 120960 - t2**3 / 9979200,
                   lambda t, sin, cos: (2 * t - 3 * sin(t) + t * cos(t)) / (2 * t**5))
    P, F = hat3(rho), hat3(phi)
    FP, PF = F @ P, P @ F
    FPF = FP @ F
    return (0.5 * P + c1[..., None, None] * (FP + PF + FPF)
            + c2[..., None, None] * (F @ FP + PF @ F - 3 * FPF)
            + c3[..., None, None] * (FPF @ F + F @ FPF))


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """``exp(hat(v, w)) = [[exp(w^), J_l(w) v], [0, 1]]``; ``(..., 6) -> (..., 4, 4)``."""
    xi = np.asarray(xi, dtype=float)
    A, B, C = _coefficients(np.linalg.norm(xi[..., 3:], axis=-1))
    W = hat3(xi[..., 3:])
    W2 = W @ W
    out = np.zeros(xi.shape[:-1] + (4, 4))
    out[..., :3, :3] = np.eye(3) + A[..., None, None] * W + B[..., None, None] * W2
    J = np.eye(3) + B[..., None, None] * W + C[..., None, None] * W2
    out[..., :3, 3] = np.einsum("...ij,...j->...i", J, xi[..., :3])
    out[..., 3, 3] = 1.0
    return out


class FixedTwists:
    """``exp(t_k xi_k)`` and ``Ad_{g_k^-1} xi_k`` for fixed twists ``xi_k = (v_k, w_k)`` (rows of ``(n, 6)``).

    A joint chart's factors are one-parameter subgroups whose generators are
    fixed, so both maps are precomputed per generator into a table that turns
    an evaluation into one batched product.

    Exponential.  With ``s = |w|``, ``u = w / s``, ``K = u^`` and ``phi = s t``,
    Rodrigues' formula and the translation ``J_l(t w) t v`` of :func:`se3_exp`
    split along the axis into

        R = I + sin(phi) K + 2 sin^2(phi/2) K^2,
        p = t (u.v) u + 2 sin^2(phi/2) K v / s - sin(phi) K^2 v / s,

    (``-K^2 v`` is the part of v normal to the axis: a screw along its own
    axis has none, a rotation about an axis off the origin does).  For a
    translation (``w = 0``) it is ``R = I, p = t v``, the same formula with
    ``K = 0`` and ``(u.v) u`` read as v.  So one table per generator holds
    every case, the 1/s is absorbed into it (no 0/0, no small-angle branch),
    and each coefficient keeps its relative precision at small phi
    (``1 - cos phi`` is evaluated as ``2 sin^2(phi/2)``).

    Transport.  ``Ad_{g^-1} xi = (R^T (v + w^ p), R^T w)`` for ``g = (R, p)`` is
    bilinear in R and ``q = (p, 1)``, so it is one :func:`_rigid_table` per generator.
    """

    def __init__(self, xi: np.ndarray):
        xi = np.asarray(xi, dtype=float).reshape(-1, 6)
        n = len(xi)
        v, w = xi[:, :3], xi[:, 3:]
        s = np.linalg.norm(w, axis=1)
        inv_s = np.divide(1.0, s, out=np.zeros_like(s), where=s > 0)
        K = hat3(w * inv_s[:, None])
        K2 = K @ K
        Kv, K2v = (K @ v[:, :, None])[:, :, 0], (K2 @ v[:, :, None])[:, :, 0]
        # exp_table[:, j] multiplies the j-th coefficient (sin phi, sin^2(phi/2), t, 1)
        exp_table = np.zeros((n, 4, 4, 4))
        exp_table[:, 0, :3, :3] = K
        exp_table[:, 0, :3, 3] = -K2v * inv_s[:, None]
        exp_table[:, 1, :3, :3] = 2 * K2
        exp_table[:, 1, :3, 3] = 2 * Kv * inv_s[:, None]
        exp_table[:, 2, :3, 3] = v + K2v
        exp_table[:, 3] = np.eye(4)
        self._exp_table = exp_table.reshape(n, 4, 16)
        self._frequencies = np.stack([s, 0.5 * s], axis=1)     # phi and phi/2 per unit t
        self._ones = np.ones((n, 1))
        # Ad_{g^-1} xi_k: the rigid table of Ad_inv (36, 6, 6) applied to xi_k, per generator (n, 36, 6)
        self._transport_table = (_AD_INV.reshape(36, 6, 6) @ xi.T).transpose(2, 0, 1).copy()

    def exp(self, t: np.ndarray) -> np.ndarray:
        """``exp(t_k xi_k)`` for ``t`` of shape ``(n,)``; returns ``(n, 4, 4)``."""
        t = np.asarray(t, dtype=float)[:, None]
        sines = np.sin(t * self._frequencies)                  # (sin phi, sin(phi/2))
        np.square(sines[:, 1], out=sines[:, 1])
        coeff = np.concatenate([sines, t, self._ones], axis=1)
        return (coeff[:, None, :] @ self._exp_table).reshape(-1, 4, 4)

    def Ad_inv(self, g: np.ndarray) -> np.ndarray:
        """``Ad_{g_k^-1} xi_k`` for rigid motions ``g`` of shape ``(n, 4, 4)``; returns ``(n, 6)``."""
        return _rigid_bilinear(g[:, None], self._transport_table)[:, 0]


def se3_log(g: np.ndarray) -> np.ndarray:
    """Twist ``(v, w)`` with ``exp = g`` and ``|w| <= pi``: ``w = log R``, ``v = J_l(w)^-1 p``."""
    g = np.asarray(g, dtype=float)
    w = so3_log(g[..., :3, :3])
    v = np.einsum("...ij,...j->...i", so3_left_jacobian_inv(w), g[..., :3, 3])
    return np.concatenate([v, w], axis=-1)


def _rigid_table(f) -> np.ndarray:
    """The matrix M (36, m) with ``f(R, q) = (R q^T).ravel() @ M`` for f bilinear in R (3x3) and q (4,).

    Maps of a rigid motion ``g = [[R, p], [0, 1]]`` that are bilinear in R and ``q = (p, 1)``
    (the last column of g) are then one outer product and one matrix product.
    """
    E9, E4 = np.eye(9), np.eye(4)
    return np.array([np.ravel(f(E9[a].reshape(3, 3), E4[m])) for a in range(9) for m in range(4)])


def _rigid_bilinear(g: np.ndarray, table: np.ndarray) -> np.ndarray:
    """Apply a :func:`_rigid_table` to rigid motions ``g`` (..., 4, 4); returns (..., m)."""
    outer = g[..., :3, :3, None] * g[..., None, None, :, 3]             # R[k, j] q[m]
    return outer.reshape(g.shape[:-2] + (36,)) @ table


def _Ad_of(R, q):
    out = np.zeros((6, 6))
    out[:3, :3] = out[3:, 3:] = q[3] * R
    out[:3, 3:] = hat3(q[:3]) @ R
    return out


def _Ad_inv_of(R, q):
    out = np.zeros((6, 6))
    out[:3, :3] = out[3:, 3:] = q[3] * R.T
    out[:3, 3:] = -R.T @ hat3(q[:3])
    return out


_AD, _AD_INV = _rigid_table(_Ad_of), _rigid_table(_Ad_inv_of)


def Ad(g: np.ndarray) -> np.ndarray:
    """Adjoint ``Ad_g = [[R, p^ R], [0, R]]`` acting on linear-first twists; ``(..., 6, 6)``."""
    g = np.asarray(g, dtype=float)
    return _rigid_bilinear(g, _AD).reshape(g.shape[:-2] + (6, 6))


def Ad_inv(g: np.ndarray) -> np.ndarray:
    """``Ad_{g^-1} = [[R^T, -R^T p^], [0, R^T]]`` without forming ``g^-1``."""
    g = np.asarray(g, dtype=float)
    return _rigid_bilinear(g, _AD_INV).reshape(g.shape[:-2] + (6, 6))


def ad(xi: np.ndarray) -> np.ndarray:
    """``ad_xi = [[w^, v^], [0, w^]]``, so ``ad_xi eta = [xi, eta]``; ``(..., 6, 6)``."""
    xi = np.asarray(xi, dtype=float)
    out = np.zeros(xi.shape[:-1] + (6, 6))
    W = hat3(xi[..., 3:])
    out[..., :3, :3] = W
    out[..., 3:, 3:] = W
    out[..., :3, 3:] = hat3(xi[..., :3])
    return out


_CROSS = _table_of(np.cross, 3)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis, batched (numpy's ``cross`` costs ~40 us per call on small arrays)."""
    return _bilinear(np.asarray(a, dtype=float), np.asarray(b, dtype=float), _CROSS)


_BRACKET = _table_of(lambda x, y: ad(x) @ y, 6)
_COAD = _table_of(lambda x, y: ad(x).T @ y, 6)


def bracket(xi: np.ndarray, eta: np.ndarray) -> np.ndarray:
    """Lie bracket ``[xi, eta] = (w1 x v2 - w2 x v1, w1 x w2)``, batched."""
    return _bilinear(np.asarray(xi, dtype=float), np.asarray(eta, dtype=float), _BRACKET)


def Ad_inv_apply(g: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """``Ad_{g^-1} xi = (R^T (v - p x w), R^T w)`` without forming a 6x6 matrix; batched over g and xi."""
    xi = np.asarray(xi, dtype=float)
    R, p = g[..., :3, :3], g[..., :3, 3]
    v, w = xi[..., :3], xi[..., 3:]
    u = np.concatenate([v - cross(p, w), w], axis=-1)
    Rtu = u.reshape(u.shape[:-1] + (2, 3)) @ R                          # rows (R^T (v - p x w), R^T w)
    return Rtu.reshape(Rtu.shape[:-2] + (6,))


def coad_bracket(xi: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """``ad*_xi mu = ad_xi^T mu = -(w x f, v x f + w x n)`` for xi = (v, w) and a covector mu = (force f, moment n)."""
    return _bilinear(np.asarray(xi, dtype=float), np.asarray(mu, dtype=float), _COAD)


def se3_left_jacobian(xi: np.ndarray) -> np.ndarray:
    """Theta of paper 002 §4.1: ``int_0^1 Ad_{exp(s xi)} ds = [[J_l(w), Q], [0, J_l(w)]]``.

    It is the right-trivialised tangent of exp: ``d exp(xi) exp(xi)^-1 = Theta(xi) dxi``;
    the left-trivialised one, ``exp(xi)^-1 d exp(xi)``, is ``Theta(-xi)``.
    """
    xi = np.asarray(xi, dtype=float)
    J = so3_left_jacobian(xi[..., 3:])
    out = np.zeros(xi.shape[:-1] + (6, 6))
    out[..., :3, :3] = J
    out[..., 3:, 3:] = J
    out[..., :3, 3:] = _barfoot_Q(xi)
    return out


def se3_left_jacobian_inv(xi: np.ndarray) -> np.ndarray:
    """Inverse of Theta: ``[[J^-1, -J^-1 Q J^-1], [0, J^-1]]``."""
    xi = np.asarray(xi, dtype=float)
    Ji = so3_left_jacobian_inv(xi[..., 3:])
    out = np.zeros(xi.shape[:-1] + (6, 6))
    out[..., :3, :3] = Ji
    out[..., 3:, 3:] = Ji
    out[..., :3, 3:] = -Ji @ _barfoot_Q(xi) @ Ji
    return out


# --------------------------------------------------------------------------- Euler charts

def axis_rotation(axis: str, angle: float) -> np.ndarray:
    """``R_X``, ``R_Y`` or ``R_Z`` of an angle (right-handed)."""
    w = np.zeros(3)
    w["XYZ".index(axis.upper())] = angle
    return so3_exp(w)
