"""Pure kernels for SO(3) and SE(3) on numpy arrays.

Conventions (paper 001 §6, DESIGN.md):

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

import numpy as np

#: Angle (rad) below which every closed form is replaced by its Taylor series.
#: Above it, the worst-conditioned coefficient used here ((2 phi - 3 sin phi +
#: phi cos phi) / (2 phi^5)) still has relative error < 1e-10 and enters
#: multiplied by phi^4, so every result is accurate to float64 round-off on both sides.
SMALL_ANGLE = 0.1


# --------------------------------------------------------------------------- so(3)

def hat3(w: np.ndarray) -> np.ndarray:
    """The skew matrix ``w^`` with ``w^ u = w x u``; ``(..., 3) -> (..., 3, 3)``."""
    w = np.asarray(w, dtype=float)
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def vee3(W: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hat3` (the skew part of ``W``); ``(..., 3, 3) -> (..., 3)``."""
    W = np.asarray(W, dtype=float)
    return 0.5 * np.stack([W[..., 2, 1] - W[..., 1, 2],
                           W[..., 0, 2] - W[..., 2, 0],
                           W[..., 1, 0] - W[..., 0, 1]], axis=-1)


def _coefficients(theta: np.ndarray):
    """A = sin t / t, B = (1 - cos t) / t^2, C = (t - sin t) / t^3, with series near 0."""
    t = np.asarray(theta, dtype=float)
    small = t < SMALL_ANGLE
    t2 = t * t
    ts = np.where(small, 1.0, t)  # avoids 0/0 in the branch that is discarded
    A = np.where(small, 1 - t2 / 6 * (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72))), np.sin(ts) / ts)
    B = np.where(small, 0.5 * (1 - t2 / 12 * (1 - t2 / 30 * (1 - t2 / 56 * (1 - t2 / 90)))),
                 (1 - np.cos(ts)) / ts**2)
    C = np.where(small, (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72 * (1 - t2 / 110)))) / 6,
                 (ts - np.sin(ts)) / ts**3)
    return A, B, C


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula ``exp(w^) = I + A w^ + B w^2``; ``(..., 3) -> (..., 3, 3)``."""
    w = np.asarray(w, dtype=float)
    A, B, _ = _coefficients(np.linalg.norm(w, axis=-1))
    W = hat3(w)
    return np.eye(3) + A[..., None, None] * W + B[..., None, None] * (W @ W)


def rotation_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    batch = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    q = np.empty((R.shape[0], 4))
    tr = np.trace(R, axis1=1, axis2=2)
    diag = np.stack([R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    choice = np.argmax(np.concatenate([tr[:, None], diag], axis=1), axis=1)
    for k in range(4):
        m = choice == k
        if not np.any(m):
            continue
        r = R[m]
        if k == 0:
            s = 2 * np.sqrt(1 + tr[m])
            q[m] = np.stack([s / 4, (r[:, 2, 1] - r[:, 1, 2]) / s,
                             (r[:, 0, 2] - r[:, 2, 0]) / s, (r[:, 1, 0] - r[:, 0, 1]) / s], 1)
        else:
            i = k - 1
            j, l = (i + 1) % 3, (i + 2) % 3
            s = 2 * np.sqrt(1 + r[:, i, i] - r[:, j, j] - r[:, l, l])
            qq = np.empty((r.shape[0], 4))
            qq[:, 0] = (r[:, l, j] - r[:, j, l]) / s
            qq[:, 1 + i] = s / 4
            qq[:, 1 + j] = (r[:, j, i] + r[:, i, j]) / s
            qq[:, 1 + l] = (r[:, l, i] + r[:, i, l]) / s
            q[m] = qq
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(batch + (4,))


def quaternion_to_rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion (w, x, y, z) (normalised first)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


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
    """Angle of a rotation, ``2 atan2(|v|, |w|)`` of its quaternion (DESIGN.md metric)."""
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
    t = np.linalg.norm(w, axis=-1)
    A, B, _ = _coefficients(t)
    t2 = t * t
    small = t < SMALL_ANGLE
    ts2 = np.where(small, 1.0, t2)
    D = np.where(small, 1 / 12 + t2 / 720 + t2 * t2 / 30240 + t2**3 / 1209600,
                 (1 - A / (2 * B)) / ts2)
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
    small = t < SMALL_ANGLE
    t2 = t * t
    ts = np.where(small, 1.0, t)
    c1 = np.where(small, (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72 * (1 - t2 / 110)))) / 6,
                  (ts - np.sin(ts)) / ts**3)
    c2 = np.where(small, 1 / 24 - t2 / 720 + t2**2 / 40320 - t2**3 / 3628800 + t2**4 / 479001600,
                  (ts**2 / 2 + np.cos(ts) - 1) / ts**4)
    c3 = np.where(small, 1 / 120 - t2 / 2520 + t2**2 / 120960 - t2**3 / 9979200,
                  (2 * ts - 3 * np.sin(ts) + ts * np.cos(ts)) / (2 * ts**5))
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


_EYE4 = np.eye(4)


class OneParameterExps:
    """``exp(t_k xi_k)`` of fixed twists ``xi_k = (v_k, w_k)`` (rows of ``(n, 6)``) for varying ``t``.

    A joint chart's factors are one-parameter subgroups whose generators are
    fixed, so everything but the angle is precomputed.  With ``s = |w|``,
    ``K = (w / s)^`` and ``phi = s t`` (Rodrigues, and ``J_l(t w) t v`` for the
    translation, see :func:`se3_exp`):

        R = I + sin(phi) K + (1 - cos phi) K^2,
        p = t v + (1 - cos phi) K v / s + (phi - sin phi) K^2 v / s,

    and for a translation (``w = 0``) ``R = I, p = t v``, which is the same with
    ``K = 0``.  This holds for every generator (a screw along its own axis has
    ``K v = 0``, a rotation about an axis off the origin does not) and every t:
    the 1/s is absorbed into the precomputed vectors, so there is no 0/0 and
    no small-angle branch.  ``1 - cos phi`` is evaluated as ``2 sin^2(phi/2)``,
    which keeps its relative precision at small phi; ``phi - sin phi`` loses
    relative precision there but enters multiplied by ``K^2 v / s``, so its
    absolute error stays at round-off of ``p``.
    """

    def __init__(self, xi: np.ndarray):
        xi = np.asarray(xi, dtype=float).reshape(-1, 6)
        v, w = xi[:, :3], xi[:, 3:]
        s = np.linalg.norm(w, axis=1)
        inv_s = np.divide(1.0, s, out=np.zeros_like(s), where=s > 0)
        K = hat3(w * inv_s[:, None])
        K2 = K @ K
        # table[:, j] is the 4x4 matrix multiplying the j-th coefficient (sin phi, 1 - cos phi, t, phi - sin phi)
        table = np.zeros((len(xi), 4, 4, 4))
        table[:, 0, :3, :3] = K
        table[:, 1, :3, :3] = K2
        table[:, 1, :3, 3] = np.einsum("nij,nj->ni", K, v) * inv_s[:, None]
        table[:, 2, :3, 3] = v
        table[:, 3, :3, 3] = np.einsum("nij,nj->ni", K2, v) * inv_s[:, None]
        self.rate = s
        self._table = table.reshape(len(xi), 4, 16)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """``exp(t_k xi_k)`` for ``t`` of shape ``(n,)``; returns ``(n, 4, 4)``."""
        t = np.asarray(t, dtype=float)
        phi = self.rate * t
        sin_phi = np.sin(phi)
        coeff = np.empty((len(t), 1, 4))
        coeff[:, 0, 0] = sin_phi
        coeff[:, 0, 1] = 2 * np.sin(0.5 * phi) ** 2
        coeff[:, 0, 2] = t
        coeff[:, 0, 3] = phi - sin_phi
        return (coeff @ self._table).reshape(len(t), 4, 4) + _EYE4


def se3_log(g: np.ndarray) -> np.ndarray:
    """Twist ``(v, w)`` with ``exp = g`` and ``|w| <= pi``: ``w = log R``, ``v = J_l(w)^-1 p``."""
    g = np.asarray(g, dtype=float)
    w = so3_log(g[..., :3, :3])
    v = np.einsum("...ij,...j->...i", so3_left_jacobian_inv(w), g[..., :3, 3])
    return np.concatenate([v, w], axis=-1)


def Ad(g: np.ndarray) -> np.ndarray:
    """Adjoint ``Ad_g = [[R, p^ R], [0, R]]`` acting on linear-first twists; ``(..., 6, 6)``."""
    g = np.asarray(g, dtype=float)
    R, p = g[..., :3, :3], g[..., :3, 3]
    out = np.zeros(g.shape[:-2] + (6, 6))
    out[..., :3, :3] = R
    out[..., 3:, 3:] = R
    out[..., :3, 3:] = hat3(p) @ R
    return out


def Ad_inv(g: np.ndarray) -> np.ndarray:
    """``Ad_{g^-1} = [[R^T, -R^T p^], [0, R^T]]`` without forming ``g^-1``."""
    g = np.asarray(g, dtype=float)
    Rt = np.swapaxes(g[..., :3, :3], -1, -2)
    out = np.zeros(g.shape[:-2] + (6, 6))
    out[..., :3, :3] = Rt
    out[..., 3:, 3:] = Rt
    out[..., :3, 3:] = -Rt @ hat3(g[..., :3, 3])
    return out


def ad(xi: np.ndarray) -> np.ndarray:
    """``ad_xi = [[w^, v^], [0, w^]]``, so ``ad_xi eta = [xi, eta]``; ``(..., 6, 6)``."""
    xi = np.asarray(xi, dtype=float)
    out = np.zeros(xi.shape[:-1] + (6, 6))
    W = hat3(xi[..., 3:])
    out[..., :3, :3] = W
    out[..., 3:, 3:] = W
    out[..., :3, 3:] = hat3(xi[..., :3])
    return out


#: Index permutations (1, 2, 0) and (2, 0, 1): ``(a x b)_i = a_{i+1} b_{i+2} - a_{i+2} b_{i+1}`` (indices mod 3).
_NEXT, _PREV = np.array([1, 2, 0]), np.array([2, 0, 1])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis (numpy's ``cross`` has a large per-call overhead on small arrays)."""
    return a[..., _NEXT] * b[..., _PREV] - a[..., _PREV] * b[..., _NEXT]


# [xi, eta] = (w1 x v2 + v1 x w2, w1 x w2) is three cross products of 3-vectors taken from xi = (v1, w1)
# and eta = (v2, w2); these indices pick (a_{i+1}, a_{i+2}) and (b_{i+1}, b_{i+2}) of all three pairs at once.
_BR_LEFT = np.array([3, 4, 5, 0, 1, 2, 3, 4, 5])     # (w1, v1, w1) in xi
_BR_RIGHT = np.array([0, 1, 2, 3, 4, 5, 3, 4, 5])    # (v2, w2, w2) in eta
_BR_L1, _BR_L2 = (_BR_LEFT.reshape(3, 3)[:, perm].ravel() for perm in (_NEXT, _PREV))
_BR_R1, _BR_R2 = (_BR_RIGHT.reshape(3, 3)[:, perm].ravel() for perm in (_NEXT, _PREV))


def bracket(xi: np.ndarray, eta: np.ndarray) -> np.ndarray:
    """Lie bracket ``[xi, eta] = (w1 x v2 - w2 x v1, w1 x w2)``, batched."""
    xi, eta = np.asarray(xi, dtype=float), np.asarray(eta, dtype=float)
    c = xi[..., _BR_L1] * eta[..., _BR_R2] - xi[..., _BR_L2] * eta[..., _BR_R1]   # (w1 x v2, v1 x w2, w1 x w2)
    return np.concatenate([c[..., 0:3] + c[..., 3:6], c[..., 6:9]], axis=-1)


def Ad_apply(g: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """``Ad_g xi = (R v + p x R w, R w)`` without forming a 6x6 matrix; batched over g and xi."""
    xi = np.asarray(xi, dtype=float)
    R, p = g[..., :3, :3], g[..., :3, 3]
    Ru = xi.reshape(xi.shape[:-1] + (2, 3)) @ np.swapaxes(R, -1, -2)   # rows (R v, R w)
    Rw = Ru[..., 1, :]
    return np.concatenate([Ru[..., 0, :] + cross(p, Rw), Rw], axis=-1)


def Ad_inv_apply(g: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """``Ad_{g^-1} xi = (R^T (v - p x w), R^T w)`` without forming a 6x6 matrix; batched over g and xi."""
    xi = np.asarray(xi, dtype=float)
    R, p = g[..., :3, :3], g[..., :3, 3]
    v, w = xi[..., :3], xi[..., 3:]
    u = np.concatenate([v - cross(p, w), w], axis=-1)
    Rtu = u.reshape(u.shape[:-1] + (2, 3)) @ R                          # rows (R^T (v - p x w), R^T w)
    return Rtu.reshape(Rtu.shape[:-2] + (6,))


def coad_bracket(xi: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """``ad*_xi mu = ad_xi^T mu`` for a covector mu = (force, moment)."""
    return np.einsum("...ji,...j->...i", ad(xi), mu)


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
