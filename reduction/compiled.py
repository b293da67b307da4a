"""Compiled kernels of the reference's hot path: the tree's kinematics, metric, exact gradients, solves.

The kernels implement the equations of :mod:`redham.reduction.model` (whose numpy forms stay the
readable specification and the tests' oracle) as loops over the tree, one call per right-hand
side: the cost of the numpy forms on these small arrays is per call, not per element, and a
right-hand side made of ~60 numpy calls spends most of its time between them.

* :func:`full_rhs` is :func:`redham.reduction.model.hamilton_rhs`, 001 (2.8): chart, kinematics,
  the metric 001 (4.23), ``v = K^-1 p`` by Cholesky, ``pdot = dT/dq|_v - dV/dq``.
* :func:`reduced_core` is the tree-sized part of :meth:`redham.reduction.reduced.ReducedSystem.terms`,
  the reduced Hamiltonian 001 (5.36) and the shape blocks of 002 (2.7); :func:`section_terms` the
  section and ``Ad*_chi mu``; the k x k algebra that joins them stays in numpy there.
* :func:`reconstruction_rate` is the reconstruction 002 (3.18) in exponential coordinates, and
  :func:`state_outputs` what a reference reports per sample (poses, energy, momentum);
  :func:`euler_inverse` the inverse of one Euler factor's chart, which the engine adapters decode
  every ball and free joint through (engines/charts.py ``EulerChart``).

Data layout.  A chart is a sequence of elements per joint (:mod:`redham.reduction.joints`): each
factor's centre, if any, then its exponentials.  ``seq_coord[s]`` is the coordinate whose
exponential element ``s`` is, or -1 for a constant (a centre, stored in ``seq_const[s]``);
joint i's elements are ``seq_start[i]:seq_start[i + 1]``.  Twists are linear first; ``S`` is
(D, 6) here (row per coordinate), the transpose of the model's (6, D).

Compilation is lazy (at a kernel's first call) and cached on disk by numba (``cache=True``) next
to this file or, where that is not writable, in numba's user-wide cache directory (``NUMBA_CACHE_DIR``
where set); where no cache location is writable at all the kernels are compiled in memory at each
first use.  :func:`load_kernels` does it for every kernel at once, so that a run can start its clock
after it: compiling from an empty cache takes seconds, loading from the cache a fraction of one.
"""
from __future__ import annotations

import os
import time
from contextlib import contextmanager

import numpy as np

try:                 # the compile lock (POSIX); elsewhere processes may compile side by side
    import fcntl
except ImportError:
    fcntl = None

#: The kernels by name: :func:`_compile` turns each into a numba dispatcher.
_KERNELS: list[str] = []


def _jit(fn):
    """Mark ``fn`` as a kernel; it stays plain Python until :func:`_compile` (importing numba costs
    ~0.6 s, which a process that never integrates a reference should not pay)."""
    _KERNELS.append(fn.__name__)
    return fn


def _compile() -> None:
    """Replace every kernel by ``numba.njit(cache=True)`` of it (without the on-disk cache where no
    cache location is writable); idempotent.  Each is compiled, or loaded from the cache, at its
    first call."""
    import numba
    g = globals()
    for name in _KERNELS:
        if isinstance(g[name], numba.core.dispatcher.Dispatcher):
            continue
        try:
            g[name] = numba.njit(cache=True)(g[name])
        except RuntimeError:                   # "cannot cache function ...: no locator available"
            g[name] = numba.njit(g[name])


#: The kernels Python calls (the others are compiled into them); the cache holds these or nothing.
_ENTRY_POINTS = ("full_rhs", "reduced_rhs", "reduced_samples", "section_kks_smin", "reduced_core", "section_terms", "state_outputs", "reconstruction_rate",
                 "euler_inverse")
#: Compiling every kernel from an empty cache: 27 s of CPU (89 s wall) on the development machine (2 cores
#: shared with other work, numba 0.68), measured with an empty NUMBA_CACHE_DIR; loading them from the cache
#: about 1 s there.
COMPILE_ESTIMATE_S = 25.0


def kernels_cached() -> bool | None:
    """Whether numba's on-disk cache holds every entry point compiled from this source (None: the kernels
    have no cache location).  Numba 0.68's cache index, which is stamped with the source's modification time."""
    _compile()
    try:
        return all(globals()[name]._cache._cache_file._load_index() for name in _ENTRY_POINTS)
    except AttributeError:                  # numba's NullCache: compiled in memory, nothing on disk
        return None


@contextmanager
def cache_lock():
    """One process compiles at a time: the others wait, then load what it cached (worker processes started
    together would otherwise each compile every kernel, on the same cores)."""
    if fcntl is None:
        yield
        return
    try:
        path = globals()["full_rhs"]._cache.cache_path
        os.makedirs(path, exist_ok=True)
        f = open(os.path.join(path, "redham-compile.lock"), "a")
    except (AttributeError, OSError):    # no cache location
        yield
        return
    with f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


# ---------------------------------------------------------------------------- small SE(3) algebra

@_jit
def _mat4(A, B, out):
    for i in range(4):
        for j in range(4):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j] + A[i, 3] * B[3, j]


@_jit
def _copy4(A, out):
    for i in range(4):
        for j in range(4):
            out[i, j] = A[i, j]


@_jit
def _ad_inv_apply(g, xi, out):
    """``Ad_{g^-1} xi = (R^T (v + w x p), R^T w)`` (docs/design.md §2.1)."""
    v0 = xi[0] + xi[4] * g[2, 3] - xi[5] * g[1, 3]
    v1 = xi[1] + xi[5] * g[0, 3] - xi[3] * g[2, 3]
    v2 = xi[2] + xi[3] * g[1, 3] - xi[4] * g[0, 3]
    for i in range(3):
        out[i] = g[0, i] * v0 + g[1, i] * v1 + g[2, i] * v2
        out[3 + i] = g[0, i] * xi[3] + g[1, i] * xi[4] + g[2, i] * xi[5]


@_jit
def _ad_apply(g, xi, out):
    """``Ad_g xi = (R v + p x R w, R w)``."""
    rw = np.empty(3)
    for i in range(3):
        rw[i] = g[i, 0] * xi[3] + g[i, 1] * xi[4] + g[i, 2] * xi[5]
    p = g[:3, 3]
    out[0] = g[0, 0] * xi[0] + g[0, 1] * xi[1] + g[0, 2] * xi[2] + p[1] * rw[2] - p[2] * rw[1]
    out[1] = g[1, 0] * xi[0] + g[1, 1] * xi[1] + g[1, 2] * xi[2] + p[2] * rw[0] - p[0] * rw[2]
    out[2] = g[2, 0] * xi[0] + g[2, 1] * xi[1] + g[2, 2] * xi[2] + p[0] * rw[1] - p[1] * rw[0]
    out[3], out[4], out[5] = rw[0], rw[1], rw[2]


@_jit
def _bracket(x, y, out):
    """``[x, y] = ad_x y = (w_x x v_y + v_x x w_y, w_x x w_y)``."""
    out[0] = x[4] * y[2] - x[5] * y[1] + x[1] * y[5] - x[2] * y[4]
    out[1] = x[5] * y[0] - x[3] * y[2] + x[2] * y[3] - x[0] * y[5]
    out[2] = x[3] * y[1] - x[4] * y[0] + x[0] * y[4] - x[1] * y[3]
    out[3] = x[4] * y[5] - x[5] * y[4]
    out[4] = x[5] * y[3] - x[3] * y[5]
    out[5] = x[3] * y[4] - x[4] * y[3]


@_jit
def _mat6_vec(M, x, out):
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += M[i, j] * x[j]
        out[i] = acc


# ---------------------------------------------------------------------------- kinematics

@_jit
def _chart(q, exp_table, frequencies, basis, seq_coord, seq_const, seq_start, Y, T):
    """Every joint's ``y_i(theta_i)`` (N, 4, 4) and tangent map ``T^Y`` (rows per coordinate, (D, 6)).

    ``exp(t xi) = sin(phi) E0 + sin^2(phi/2) E1 + t E2 + E3`` from the generator's table
    (:class:`redham.reduction.lie.FixedTwists`), and with the suffix products ``P_k`` of the
    joint's sequence, ``y = P_0`` and ``T[:, l] = Ad_{P_{k+1}^-1} xi_l`` (:mod:`redham.reduction.joints`).
    """
    N = Y.shape[0]
    suffix = np.empty((4, 4))
    nxt = np.empty((4, 4))
    g = np.empty((4, 4))
    for i in range(N):
        for r in range(4):
            for c in range(4):
                suffix[r, c] = 1.0 if r == c else 0.0
        for s in range(seq_start[i + 1] - 1, seq_start[i] - 1, -1):
            a = seq_coord[s]
            if a < 0:
                _copy4(seq_const[s], g)
            else:
                _ad_inv_apply(suffix, basis[a], T[a])
                t = q[a]
                s0 = np.sin(t * frequencies[a, 0])
                s1 = np.sin(t * frequencies[a, 1])
                c0, c1 = s0, s1 * s1
                for r in range(4):
                    for c in range(4):
                        g[r, c] = (c0 * exp_table[a, 0, 4 * r + c] + c1 * exp_table[a, 1, 4 * r + c]
                                   + t * exp_table[a, 2, 4 * r + c] + exp_table[a, 3, 4 * r + c])
            _mat4(g, suffix, nxt)
            _copy4(nxt, suffix)
        _copy4(suffix, Y[i])


@_jit
def _tree_kinematics(Y, T, parents, rest_from_parent, joint_to_com, pseudo_inertia, joint_of_coord, S, I_s, com, W):
    """World frames ``W_i = W_parent r_rel,i y_i``, ``S_a = Ad_{W_i} T^Y_a``, ``I_s`` and COM positions.

    ``I_s`` from the pseudo-inertia ``P = W P_0 W^T = [[Sigma, m c], [m c^T, m]]`` as
    ``[[m I, -(m c)^], [(m c)^, tr(Sigma) I - Sigma]]`` (:func:`redham.reduction.model._spatial_inertias`).
    """
    N = Y.shape[0]
    local = np.empty((4, 4))
    tmp = np.empty((4, 4))
    P = np.empty((4, 4))
    for i in range(N):
        _mat4(rest_from_parent[i], Y[i], local)
        if parents[i] < 0:
            _copy4(local, W[i])
        else:
            _mat4(W[parents[i]], local, W[i])
        _mat4(W[i], joint_to_com[i], tmp)
        com[i, 0], com[i, 1], com[i, 2] = tmp[0, 3], tmp[1, 3], tmp[2, 3]
        _mat4(W[i], pseudo_inertia[i], tmp)
        for r in range(4):
            for c in range(4):
                P[r, c] = (tmp[r, 0] * W[i, c, 0] + tmp[r, 1] * W[i, c, 1] + tmp[r, 2] * W[i, c, 2]
                           + tmp[r, 3] * W[i, c, 3])
        m = P[3, 3]
        mc0, mc1, mc2 = 0.5 * (P[0, 3] + P[3, 0]), 0.5 * (P[1, 3] + P[3, 1]), 0.5 * (P[2, 3] + P[3, 2])
        tr = P[0, 0] + P[1, 1] + P[2, 2]
        I = I_s[i]
        for r in range(6):
            for c in range(6):
                I[r, c] = 0.0
        I[0, 0] = I[1, 1] = I[2, 2] = m
        I[0, 4], I[0, 5], I[1, 3], I[1, 5], I[2, 3], I[2, 4] = mc2, -mc1, -mc2, mc0, mc1, -mc0
        I[3, 1], I[3, 2], I[4, 0], I[4, 2], I[5, 0], I[5, 1] = -mc2, mc1, mc2, -mc0, -mc1, mc0
        for r in range(3):
            for c in range(3):
                I[3 + r, 3 + c] = (tr if r == c else 0.0) - 0.5 * (P[r, c] + P[c, r])
    for a in range(T.shape[0]):
        _ad_apply(W[joint_of_coord[a]], T[a], S[a])


@_jit
def _tree_at(q, Y0, T1, exp_table, frequencies, basis, seq_coord, seq_const, seq_start, parents, rest_from_parent,
             joint_to_com, pseudo_inertia, joint_of_coord):
    """The tree's kinematics at chart coordinates ``q``: ``(S, I_s, com, W)`` of :func:`_tree_kinematics`.

    Where ``T1`` (6, k) has columns, joint 1 is not the chart's: it sits at ``Y0`` (joint frame) with
    base tangent ``T1`` (the section of the reduced reference, 001 Lemma 5.2); ``q[:k]`` is then unused.
    """
    N, D = parents.shape[0], q.shape[0]
    Y = np.empty((N, 4, 4))
    T = np.empty((D, 6))
    _chart(q, exp_table, frequencies, basis, seq_coord, seq_const, seq_start, Y, T)
    k = T1.shape[1]
    if k:
        _copy4(Y0, Y[0])
        for a in range(k):
            for r in range(6):
                T[a, r] = T1[r, a]
    S = np.empty((D, 6))
    I_s = np.empty((N, 6, 6))
    com = np.empty((N, 3))
    W = np.empty((N, 4, 4))
    _tree_kinematics(Y, T, parents, rest_from_parent, joint_to_com, pseudo_inertia, joint_of_coord, S, I_s, com, W)
    return S, I_s, com, W


#: joint 1 as the chart has it (no section): the arguments of :func:`_tree_at` for the full order
_NO_SECTION_POSE = np.eye(4)
_NO_SECTION_TANGENT = np.empty((6, 0))


@_jit
def _composites(I_s, parents):
    """``I^c_k``: the sum of ``I_s`` over the subtree of B_k (parents precede children)."""
    N = I_s.shape[0]
    Ic = np.empty((N, 6, 6))
    for i in range(N):
        for r in range(6):
            for c in range(6):
                Ic[i, r, c] = I_s[i, r, c]
    for i in range(N - 1, -1, -1):
        if parents[i] >= 0:
            for r in range(6):
                for c in range(6):
                    Ic[parents[i], r, c] += Ic[i, r, c]
    return Ic


@_jit
def _metric(S, Ic, joint_of_coord, incl, strict_T):
    """001 (4.23) in composite form: ``K_ab = S_a . I^c S_b`` with I^c of the deeper joint (model.py)."""
    D = S.shape[0]
    Wc = np.empty((D, 6))
    for b in range(D):
        _mat6_vec(Ic[joint_of_coord[b]], S[b], Wc[b])
    K = np.zeros((D, D))
    for a in range(D):
        for b in range(D):
            if incl[a, b]:
                acc = 0.0
                for r in range(6):
                    acc += S[a, r] * Wc[b, r]
                K[a, b] += acc
            if strict_T[a, b]:
                acc = 0.0
                for r in range(6):
                    acc += S[b, r] * Wc[a, r]
                K[a, b] += acc
    return K, Wc


@_jit
def _cholesky(M):
    """Lower Cholesky factor of M (``ok`` False if a pivot is not positive, NaN included)."""
    n = M.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = M[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return L, False
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            acc = M[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
    return L, True


@_jit
def _cho_solve(L, B):
    """``M^-1 B`` for B (n, m) from the lower factor of M."""
    n, m = B.shape
    X = np.empty((n, m))
    for i in range(n):
        for c in range(m):
            X[i, c] = B[i, c]
    for c in range(m):
        for i in range(n):
            acc = X[i, c]
            for k in range(i):
                acc -= L[i, k] * X[k, c]
            X[i, c] = acc / L[i, i]
        for i in range(n - 1, -1, -1):
            acc = X[i, c]
            for k in range(i + 1, n):
                acc -= L[k, i] * X[k, c]
            X[i, c] = acc / L[i, i]
    return X


@_jit
def _gradient_factors(S, I_s, Z, parents, joint_of_coord, start, dof):
    """For velocity columns Z (D, n): subtree momenta ``Pi`` (D, n, 6) and ``B_a = [U_a, S_a]`` (D, n, 6).

    ``V_i = V_parent + sum over joint i's coordinates of S_a z_a``, the subtree momentum of joint k
    ``Pi_k = sum over its subtree of I_s V`` and ``U_a = V_parent(k) + sum_{l < a in joint k} S_l z_l``
    (:func:`redham.reduction.model._gradient_factors`).
    """
    D, n = Z.shape
    N = I_s.shape[0]
    Pi = np.empty((D, n, 6))
    B = np.empty((D, n, 6))
    V = np.zeros((N, n, 6))
    h = np.empty((N, n, 6))
    for i in range(N):
        for c in range(n):
            if parents[i] >= 0:
                for r in range(6):
                    V[i, c, r] = V[parents[i], c, r]
            for a in range(start[i], start[i] + dof[i]):
                _bracket(V[i, c], S[a], B[a, c])
                for r in range(6):
                    V[i, c, r] += S[a, r] * Z[a, c]
            _mat6_vec(I_s[i], V[i, c], h[i, c])
    for i in range(N - 1, -1, -1):
        if parents[i] >= 0:
            for c in range(n):
                for r in range(6):
                    h[parents[i], c, r] += h[i, c, r]
    for a in range(D):
        for c in range(n):
            for r in range(6):
                Pi[a, c, r] = h[joint_of_coord[a], c, r]
    return Pi, B


@_jit
def _kinetic_gradient(Pi, B, col):
    """``dT/dq_a = Pi_k(z) . [U_a(z), S_a]`` of column ``col``."""
    D = Pi.shape[0]
    out = np.empty(D)
    for a in range(D):
        acc = 0.0
        for r in range(6):
            acc += Pi[a, col, r] * B[a, col, r]
        out[a] = acc
    return out


@_jit
def _potential(masses, com, gravity):
    """001 (4.24): ``V = -sum_i m_i <g, p_cm,i>``."""
    V = 0.0
    for i in range(masses.shape[0]):
        V -= masses[i] * (com[i, 0] * gravity[0] + com[i, 1] * gravity[1] + com[i, 2] * gravity[2])
    return V


@_jit
def _potential_gradient(S, masses, com, gravity, parents, joint_of_coord, m_sub):
    """``dV/dq_a = -(m_sub g, c_a x g) . S_a``, c_a the sum of ``m_i p_cm,i`` over the subtree it moves."""
    N, D = masses.shape[0], S.shape[0]
    mc = np.empty((N, 3))
    for i in range(N):
        for r in range(3):
            mc[i, r] = masses[i] * com[i, r]
    for i in range(N - 1, -1, -1):
        if parents[i] >= 0:
            for r in range(3):
                mc[parents[i], r] += mc[i, r]
    out = np.empty(D)
    for a in range(D):
        c = mc[joint_of_coord[a]]
        m = m_sub[a]
        tx = c[1] * gravity[2] - c[2] * gravity[1]
        ty = c[2] * gravity[0] - c[0] * gravity[2]
        tz = c[0] * gravity[1] - c[1] * gravity[0]
        out[a] = -(m * (gravity[0] * S[a, 0] + gravity[1] * S[a, 1] + gravity[2] * S[a, 2])
                   + tx * S[a, 3] + ty * S[a, 4] + tz * S[a, 5])
    return out


# ---------------------------------------------------------------------------- right-hand sides

@_jit
def full_rhs(q, p, tau, exp_table, frequencies, basis, seq_coord, seq_const, seq_start, parents, rest_from_parent,
             joint_to_com, pseudo_inertia, joint_of_coord, start, dof, incl, strict_T, masses, gravity, m_sub):
    """Hamilton's equations 001 (2.8): ``qdot = K^-1 p``, ``pdot = dT/dq|_v - dV/dq + tau``.

    Returns ``(v, pdot, ok)``; ``ok`` is False where K is not positive definite (the caller
    names the singular chart).
    """
    D = q.shape[0]
    S, I_s, com, _ = _tree_at(q, _NO_SECTION_POSE, _NO_SECTION_TANGENT, exp_table, frequencies, basis, seq_coord,
                              seq_const, seq_start, parents, rest_from_parent, joint_to_com, pseudo_inertia,
                              joint_of_coord)
    K, _ = _metric(S, _composites(I_s, parents), joint_of_coord, incl, strict_T)
    L, ok = _cholesky(K)
    v = np.zeros((D, 1))
    pdot = np.zeros(D)
    if not ok:
        return v[:, 0], pdot, False
    for a in range(D):
        v[a, 0] = p[a]
    v = _cho_solve(L, v)
    Pi, B = _gradient_factors(S, I_s, v, parents, joint_of_coord, start, dof)
    dT = _kinetic_gradient(Pi, B, 0)
    dV = _potential_gradient(S, masses, com, gravity, parents, joint_of_coord, m_sub)
    for a in range(D):
        pdot[a] = dT[a] - dV[a] + tau[a]
    return v[:, 0], pdot, True


@_jit
def _block(M, r0, r1, c0, c1):
    """``M[r0:r1, c0:c1]`` as a new C-ordered array."""
    out = np.empty((r1 - r0, c1 - c0))
    for i in range(r1 - r0):
        for j in range(c1 - c0):
            out[i, j] = M[r0 + i, c0 + j]
    return out


@_jit
def reduced_core(qbar, Y0, T1, m, pbar, exp_table, frequencies, basis, seq_coord, seq_const, seq_start, parents,
                 rest_from_parent, joint_to_com, pseudo_inertia, joint_of_coord, start, dof, incl, strict_T, before,
                 masses, gravity, m_sub, gradients):
    """The tree-sized terms of the reduced equations at ``q_1 = Y0`` (joint frame) with base tangent ``T1``.

    With the metric blocks of 001 Lemma 5.2, ``A = K11^-1 K1s`` 001 (5.29), ``Kbar = Kss - K1s^T A``,
    ``nu = K11^-1 m``, ``w = Kbar^-1 pbar``: the reduced Hamiltonian 001 (5.36) in amended form
    ``H~ = 1/2 pbar.w + 1/2 m.nu + V``, its shape gradient ``dH~/dqbar = -dT/dq(Vh) - dT/dq(Vn) + dV/dq``
    at the horizontal velocity ``Vh = (-A w, w)`` and ``Vn = (nu, 0)``, and
    ``Gamma_ss = beta - beta^T`` with ``beta_kl = (d(Vn^T K)/dq)_k . hl(e_l)`` (reduced.py).
    Returns ``(K, A, Kbar, nu, w, H, dHs, Gss, ok)``; ``ok`` False if K11 or Kbar is not positive definite.
    Without ``gradients`` (a sample's state, not its rate) ``dHs`` and ``Gss`` are left zero.
    """
    k = T1.shape[1]
    ns = qbar.shape[0]
    D = k + ns
    q = np.zeros(D)
    for a in range(ns):
        q[k + a] = qbar[a]
    S, I_s, com, _ = _tree_at(q, Y0, T1, exp_table, frequencies, basis, seq_coord, seq_const, seq_start, parents,
                              rest_from_parent, joint_to_com, pseudo_inertia, joint_of_coord)
    Ic = _composites(I_s, parents)
    K, Wc = _metric(S, Ic, joint_of_coord, incl, strict_T)
    A = np.zeros((k, ns))
    Kbar = np.zeros((ns, ns))
    nu = np.zeros((k, 1))
    w = np.zeros((ns, 1))
    dHs = np.zeros(ns)
    Gss = np.zeros((ns, ns))
    L11, ok = _cholesky(_block(K, 0, k, 0, k))
    if not ok:
        return K, A, Kbar, nu[:, 0], w[:, 0], 0.0, dHs, Gss, False
    A = _cho_solve(L11, _block(K, 0, k, k, D))
    for i in range(ns):
        for j in range(ns):
            acc = K[k + i, k + j]
            for r in range(k):
                acc -= K[r, k + i] * A[r, j]
            Kbar[i, j] = acc
    for r in range(k):
        nu[r, 0] = m[r]
    nu = _cho_solve(L11, nu)
    Lb, ok = _cholesky(Kbar)
    if not ok:
        return K, A, Kbar, nu[:, 0], w[:, 0], 0.0, dHs, Gss, False
    for i in range(ns):
        w[i, 0] = pbar[i]
    w = _cho_solve(Lb, w)
    H = _potential(masses, com, gravity)
    for i in range(ns):
        H += 0.5 * pbar[i] * w[i, 0]
    for r in range(k):
        H += 0.5 * m[r] * nu[r, 0]
    if not gradients:
        return K, A, Kbar, nu[:, 0], w[:, 0], H, dHs, Gss, True
    Z = np.zeros((D, 2))
    for r in range(k):
        acc = 0.0
        for i in range(ns):
            acc += A[r, i] * w[i, 0]
        Z[r, 0] = -acc
        Z[r, 1] = nu[r, 0]
    for i in range(ns):
        Z[k + i, 0] = w[i, 0]
    Pi, B = _gradient_factors(S, I_s, Z, parents, joint_of_coord, start, dof)
    dV = _potential_gradient(S, masses, com, gravity, parents, joint_of_coord, m_sub)
    dT_h, dT_n = _kinetic_gradient(Pi, B, 0), _kinetic_gradient(Pi, B, 1)
    for i in range(ns):
        dHs[i] = -dT_h[k + i] - dT_n[k + i] + dV[k + i]
    G = _momentum_jacobian(S, Ic, Wc, Pi, B, 1, k, joint_of_coord, incl, strict_T, before)   # the shape rows
    beta = np.empty((ns, ns))
    for i in range(ns):
        for j in range(ns):
            acc = G[i, k + j]
            for r in range(k):
                acc -= G[i, r] * A[r, j]
            beta[i, j] = acc
    for i in range(ns):
        for j in range(ns):
            Gss[i, j] = beta[i, j] - beta[j, i]
    return K, A, Kbar, nu[:, 0], w[:, 0], H, dHs, Gss, True


@_jit
def _momentum_jacobian(S, Ic, Wc, Pi, B, col, row0, joint_of_coord, incl, strict_T, before):
    """``G[a - row0, b] = d(K x)_b / dq_a`` for ``a >= row0``, of column ``col``
    (:func:`redham.reduction.model._momentum_jacobians`):
    ``before[a, b] (c_a . S_b) + incl[a, b] (B_a . I^c S_b) + strict_T[a, b] (I^c_{joint(a)} B_a . S_b)``
    with ``c_a = -ad*_{S_a} Pi_k = (w_a x f, v_a x f + w_a x n)`` for ``Pi_k = (f, n)``."""
    D = S.shape[0]
    c = np.empty((D, 6))
    IcB = np.empty((D, 6))
    for a in range(row0, D):
        s, f = S[a], Pi[a, col]
        c[a, 0] = s[4] * f[2] - s[5] * f[1]
        c[a, 1] = s[5] * f[0] - s[3] * f[2]
        c[a, 2] = s[3] * f[1] - s[4] * f[0]
        c[a, 3] = s[1] * f[2] - s[2] * f[1] + s[4] * f[5] - s[5] * f[4]
        c[a, 4] = s[2] * f[0] - s[0] * f[2] + s[5] * f[3] - s[3] * f[5]
        c[a, 5] = s[0] * f[1] - s[1] * f[0] + s[3] * f[4] - s[4] * f[3]
        _mat6_vec(Ic[joint_of_coord[a]], B[a, col], IcB[a])
    G = np.zeros((D - row0, D))
    for a in range(row0, D):
        for b in range(D):
            acc = 0.0
            if before[a, b]:
                for r in range(6):
                    acc += c[a, r] * S[b, r]
            if incl[a, b]:
                for r in range(6):
                    acc += B[a, col, r] * Wc[b, r]
            if strict_T[a, b]:
                for r in range(6):
                    acc += IcB[a, r] * S[b, r]
            G[a - row0, b] = acc
    return G


@_jit
def section_terms(qt1, center, exp_table, frequencies, basis, seq_coord, seq_const, seq_start, b, bpinv, mu_world):
    """The section ``chi = chi0(q~_1) c`` (a product of exponentials, :func:`_chart` of one joint),
    its tangents in b-coordinates ``Z^b = b^+ Ad_{c^-1} T`` and ``Z^s = b^+ Ad_{chi0} T``, and
    ``m = Ad*_chi mu`` in b-coordinates, ``m_a = mu . Ad_chi b_a`` (reduced.py).
    """
    n1, k = qt1.shape[0], b.shape[1]
    chi0 = np.empty((1, 4, 4))
    T = np.empty((n1, 6))
    _chart(qt1, exp_table, frequencies, basis, seq_coord, seq_const, seq_start, chi0, T)
    chi = np.empty((4, 4))
    _mat4(chi0[0], center, chi)
    zb = np.zeros((k, n1))
    zs = np.zeros((k, n1))
    tb = np.empty(6)
    ts = np.empty(6)
    for l in range(n1):
        _ad_inv_apply(center, T[l], tb)
        _ad_apply(chi0[0], T[l], ts)
        for a in range(k):
            for r in range(6):
                zb[a, l] += bpinv[a, r] * tb[r]
                zs[a, l] += bpinv[a, r] * ts[r]
    m = np.empty(k)
    col = np.empty(6)
    moved = np.empty(6)
    for a in range(k):
        for r in range(6):
            col[r] = b[r, a]
        _ad_apply(chi, col, moved)
        acc = 0.0
        for r in range(6):
            acc += mu_world[r] * moved[r]
        m[a] = acc
    return chi, zb, zs, m


@_jit
def reduced_rhs(z, n1, center, s_exp_table, s_frequencies, s_basis, s_coord, s_const, s_start, b, bpinv, mu_world, c,
                c_mu, T1, small_angle, exp_table, frequencies, basis, seq_coord, seq_const, seq_start, parents,
                rest_from_parent, joint_to_com, pseudo_inertia, joint_of_coord, start, dof, incl, strict_T, before,
                masses, gravity, m_sub):
    """The vector field of the reduced reference's state ``z = (q~_1, qbar, pbar, zeta)`` in one call: 002 (2.7)
    from :func:`section_terms` and :func:`reduced_core` joined by the k x k algebra of
    :meth:`redham.reduction.reduced.ReducedSystem.terms` (``dH~/dq~_1 = Z^b^T <m, [., nu]>``,
    ``Gamma_11 = Z^s^T <mu, [., .]> Z^s``, ``Gamma_1s = Z^b^T <m, [., A]>``), and the reconstruction 002 (3.18)
    of ``zeta`` (:func:`reconstruction_rate`) at ``xi_b = nu - A qbar'``.  ``c[i, j, a]`` are the structure
    constants on b, ``c_mu = c . mu``.  Returns ``(zdot, ok)``; ``ok`` False if K11 or Kbar is not positive
    definite.
    """
    k = b.shape[1]
    ns = (z.shape[0] - n1 - k) // 2
    o_p, o_z = n1 + ns, n1 + 2 * ns
    chi, zb, zs, m = section_terms(z[:n1], center, s_exp_table, s_frequencies, s_basis, s_coord, s_const, s_start,
                                   b, bpinv, mu_world)
    _, A, _, nu, w, _, dHs, Gss, ok = reduced_core(z[n1:o_p], _NO_SECTION_POSE, T1, m, z[o_p:o_z], exp_table,
                                                    frequencies, basis, seq_coord, seq_const, seq_start, parents,
                                                    rest_from_parent, joint_to_com, pseudo_inertia, joint_of_coord,
                                                    start, dof, incl, strict_T, before, masses, gravity, m_sub,
                                                    True)
    zdot = np.zeros(z.shape[0])
    if not ok:
        return zdot, False
    c_m = np.zeros((k, k))
    for i in range(k):
        for j in range(k):
            for a in range(k):
                c_m[i, j] += c[i, j, a] * m[a]
    G1s = _tmm(zb, _mm(c_m, A))
    qt1_dot = np.linalg.solve(_tmm(zs, _mm(c_mu, zs)), _tmv(zb, _mv(c_m, nu)) - _mv(G1s, w)) if n1 else np.zeros(0)
    zdot[:n1] = qt1_dot
    zdot[n1:o_p] = w
    zdot[o_p:o_z] = -dHs - _tmv(G1s, qt1_dot) - _tmv(Gss, w)
    zdot[o_z:] = reconstruction_rate(z[o_z:], nu - _mv(A, w), b, bpinv, small_angle)
    return zdot, True


# The products of the reduced algebra by loops: its blocks are k x k, k x ns, n1 x k (k <= 6), where a BLAS
# call's own overhead (~0.4 us through numba's ``@``) is most of the product's cost.

@_jit
def _mm(A, B):
    """``A B``."""
    n, m, p = A.shape[0], A.shape[1], B.shape[1]
    out = np.zeros((n, p))
    for i in range(n):
        for l in range(m):
            a = A[i, l]
            for j in range(p):
                out[i, j] += a * B[l, j]
    return out


@_jit
def _tmm(A, B):
    """``A^T B``."""
    m, n, p = A.shape[0], A.shape[1], B.shape[1]
    out = np.zeros((n, p))
    for l in range(m):
        for i in range(n):
            a = A[l, i]
            for j in range(p):
                out[i, j] += a * B[l, j]
    return out


@_jit
def _mv(A, x):
    """``A x``."""
    out = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            out[i] += A[i, j] * x[j]
    return out


@_jit
def _tmv(A, x):
    """``A^T x``."""
    out = np.zeros(A.shape[1])
    for l in range(A.shape[0]):
        for i in range(A.shape[1]):
            out[i] += A[l, i] * x[l]
    return out


@_jit
def section_kks_smin(qt1, s_exp_table, s_frequencies, s_basis, s_coord, s_const, s_start, b, bpinv, mu_world, c_mu):
    """The smallest singular value of the KKS block ``Gamma_11 = Z^s^T <mu, [., .]> Z^s`` at ``q~_1``
    (:func:`section_terms`; ``Z^s`` does not depend on the section's centre)."""
    _, _, zs, _ = section_terms(qt1, _NO_SECTION_POSE, s_exp_table, s_frequencies, s_basis, s_coord, s_const,
                                s_start, b, bpinv, mu_world)
    return np.linalg.svd(zs.T @ c_mu @ zs)[1].min()


@_jit
def reduced_samples(Z, n1, section_centers, Y0s, s_exp_table, s_frequencies, s_basis, s_coord, s_const, s_start, b,
                    bpinv, mu_world, T1, exp_table, frequencies, basis, seq_coord, seq_const, seq_start, parents,
                    rest_from_parent, joint_to_com, pseudo_inertia, joint_of_coord, start, dof, incl, strict_T,
                    before, masses, gravity, m_sub, joint_to_link):
    """The reconstructed samples of the reduced reference, one row of ``Z = (q~_1, qbar, pbar, zeta)`` each with
    the section's centre ``section_centers[s]`` and joint 1 at ``Y0s[s]`` (its joint frame), in one chart of the
    shape: the base velocity ``xi_b = nu - A qbar'`` and ``qbar' = w`` (:func:`reduced_core`), ``H~``, ``chi``
    (:func:`section_terms`) and what :func:`state_outputs` reports of the reconstructed state.
    Returns ``(xi_b, w, H, chi, com, link, energy, momentum, bad)``; ``bad`` is the first row where K11 or Kbar
    is not positive definite (the rows from it on are not filled), or -1.
    """
    S, k, N = Z.shape[0], b.shape[1], parents.shape[0]
    ns = (Z.shape[1] - n1 - k) // 2
    xi, W, H, chi = np.zeros((S, k)), np.zeros((S, ns)), np.zeros(S), np.zeros((S, 4, 4))
    com, link, energy, mom = np.zeros((S, N, 3)), np.zeros((S, N, 4, 4)), np.zeros(S), np.zeros((S, 6))
    q, v = np.zeros(k + ns), np.zeros(k + ns)
    for s in range(S):
        z = Z[s]
        chi[s], _, _, m = section_terms(z[:n1], section_centers[s], s_exp_table, s_frequencies, s_basis, s_coord,
                                        s_const, s_start, b, bpinv, mu_world)
        _, A, _, nu, w, H[s], _, _, ok = reduced_core(z[n1:n1 + ns], _NO_SECTION_POSE, T1, m, z[n1 + ns:n1 + 2 * ns],
                                                       exp_table, frequencies, basis, seq_coord, seq_const, seq_start,
                                                       parents, rest_from_parent, joint_to_com, pseudo_inertia,
                                                       joint_of_coord, start, dof, incl, strict_T, before, masses,
                                                       gravity, m_sub, False)
        if not ok:
            return xi, W, H, chi, com, link, energy, mom, s
        xi[s] = nu - _mv(A, w)
        W[s] = w
        q[k:], v[:k], v[k:] = z[n1:n1 + ns], xi[s], w
        _, com[s], link[s], energy[s], mom[s], _ = state_outputs(q, v, False, Y0s[s], T1, exp_table, frequencies,
                                                                 basis, seq_coord, seq_const, seq_start, parents,
                                                                 rest_from_parent, joint_to_com, pseudo_inertia,
                                                                 joint_of_coord, start, dof, incl, strict_T,
                                                                 masses, gravity, m_sub, joint_to_link)
    return xi, W, H, chi, com, link, energy, mom, -1


@_jit
def state_outputs(q, x, momenta, Y0, T1, exp_table, frequencies, basis, seq_coord, seq_const, seq_start, parents,
                  rest_from_parent, joint_to_com, pseudo_inertia, joint_of_coord, start, dof, incl, strict_T, masses,
                  gravity, m_sub, joint_to_link):
    """What a reference reports at one state: velocities, COM positions, link poses, energy, momentum.

    With ``momenta`` ``x`` is p and ``v = K^-1 p``; otherwise ``x`` is v.  Where ``T1`` has columns,
    joint 1 is at ``Y0`` with base tangent ``T1`` (the reconstructed state of the reduced reference).
    Energy ``1/2 p.v + V`` from momenta, else ``1/2 sum_i V_i . I_s V_i + V`` (001 (4.25): the same
    ``1/2 v.K v`` without forming K), momentum ``sum_i I_s V_i`` about the world origin, with ``V_i``
    the spatial twists; link poses ``W_i r_{i,0}^-1 (link pose at rest)``.
    Returns ``(v, com, link, energy, momentum, ok)``; ``ok`` False where K is not positive definite
    (momenta only: from velocities K is not formed).
    """
    N, D = parents.shape[0], q.shape[0]
    S, I_s, com, W = _tree_at(q, Y0, T1, exp_table, frequencies, basis, seq_coord, seq_const, seq_start, parents,
                              rest_from_parent, joint_to_com, pseudo_inertia, joint_of_coord)
    link = np.empty((N, 4, 4))
    for i in range(N):
        _mat4(W[i], joint_to_link[i], link[i])
    v = np.empty((D, 1))
    for a in range(D):
        v[a, 0] = x[a]
    energy = _potential(masses, com, gravity)
    if momenta:
        K, _ = _metric(S, _composites(I_s, parents), joint_of_coord, incl, strict_T)
        L, ok = _cholesky(K)
        if not ok:
            return v[:, 0], com, link, 0.0, np.zeros(6), False
        v = _cho_solve(L, v)
        for a in range(D):
            energy += 0.5 * x[a] * v[a, 0]
    momentum = np.zeros(6)
    V = np.zeros((N, 6))
    h = np.empty(6)
    for i in range(N):
        if parents[i] >= 0:
            for r in range(6):
                V[i, r] = V[parents[i], r]
        for a in range(start[i], start[i] + dof[i]):
            for r in range(6):
                V[i, r] += S[a, r] * v[a, 0]
        _mat6_vec(I_s[i], V[i], h)
        for r in range(6):
            momentum[r] += h[r]
            if not momenta:
                energy += 0.5 * V[i, r] * h[r]
    return v[:, 0], com, link, energy, momentum, True


@_jit
def _mat3(A, B):
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
    return out


@_jit
def _hat3(x0, x1, x2):
    out = np.zeros((3, 3))
    out[0, 1], out[0, 2], out[1, 0], out[1, 2], out[2, 0], out[2, 1] = -x2, x1, x2, -x0, -x1, x0
    return out


@_jit
def reconstruction_rate(zeta, xi_b, b, bpinv, small_angle):
    """``zeta' = b^+ Theta(-b zeta)^-1 b xi_b``: the reconstruction 002 (3.18) ``q_1' = q_1 xi_b`` in the
    exponential coordinates ``q_1 = q1_ref exp(b zeta)``, with ``Theta^-1 = [[J^-1, -J^-1 Q J^-1], [0, J^-1]]``
    (:func:`redham.reduction.lie.se3_left_jacobian_inv`, the same series below ``small_angle``)."""
    k = zeta.shape[0]
    x = np.zeros(6)
    y = np.zeros(6)
    for r in range(6):
        for a in range(k):
            x[r] -= b[r, a] * zeta[a]
            y[r] += b[r, a] * xi_b[a]
    t = np.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5])
    t2 = t * t
    if t < small_angle:
        D = 1 / 12 + t2 / 720 + t2 * t2 / 30240 + t2 ** 3 / 1209600
        c1 = (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72 * (1 - t2 / 110)))) / 6
        c2 = 1 / 24 - t2 / 720 + t2 ** 2 / 40320 - t2 ** 3 / 3628800 + t2 ** 4 / 479001600
        c3 = 1 / 120 - t2 / 2520 + t2 ** 2 / 120960 - t2 ** 3 / 9979200
    else:
        sn, cs = np.sin(t), np.cos(t)
        D = (1 - (sn / t) / (2 * (1 - cs) / t ** 2)) / t ** 2
        c1 = (t - sn) / t ** 3
        c2 = (t ** 2 / 2 + cs - 1) / t ** 4
        c3 = (2 * t - 3 * sn + t * cs) / (2 * t ** 5)
    P, F = _hat3(x[0], x[1], x[2]), _hat3(x[3], x[4], x[5])
    F2 = _mat3(F, F)
    FP, PF = _mat3(F, P), _mat3(P, F)
    FPF = _mat3(FP, F)
    FFP, PFF, FPFF, FFPF = _mat3(F, FP), _mat3(PF, F), _mat3(FPF, F), _mat3(F, FPF)
    Ji = np.empty((3, 3))
    Q = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            Ji[i, j] = (1.0 if i == j else 0.0) - 0.5 * F[i, j] + D * F2[i, j]
            Q[i, j] = (0.5 * P[i, j] + c1 * (FP[i, j] + PF[i, j] + FPF[i, j])
                       + c2 * (FFP[i, j] + PFF[i, j] - 3 * FPF[i, j]) + c3 * (FPFF[i, j] + FFPF[i, j]))
    JQJ = _mat3(_mat3(Ji, Q), Ji)
    u = np.zeros(6)
    for i in range(3):
        for j in range(3):
            u[i] += Ji[i, j] * y[j] - JQJ[i, j] * y[3 + j]
            u[3 + i] += Ji[i, j] * y[3 + j]
    out = np.zeros(k)
    for a in range(k):
        for r in range(6):
            out[a] += bpinv[a, r] * u[r]
    return out


@_jit
def _axis_rotation(a, t):
    """Rodrigues' rotation about the unit axis ``a`` by ``t``."""
    c, s = np.cos(t), np.sin(t)
    k = 1.0 - c
    x, y, z = a[0], a[1], a[2]
    out = np.empty((3, 3))
    out[0, 0], out[0, 1], out[0, 2] = c + k * x * x, k * x * y - s * z, k * x * z + s * y
    out[1, 0], out[1, 1], out[1, 2] = k * x * y + s * z, c + k * y * y, k * y * z - s * x
    out[2, 0], out[2, 1], out[2, 2] = k * x * z - s * y, k * y * z + s * x, c + k * z * z
    return out


@_jit
def _euler_tangent(axes, th):
    """``R = R_{a0}(t0) R_{a1}(t1) R_{a2}(t2)`` and ``T`` with body angular velocity ``T thetadot``:
    column l is ``(R_{l+1}..R_2)^T a_l``."""
    R1, R2, R3 = _axis_rotation(axes[0], th[0]), _axis_rotation(axes[1], th[1]), _axis_rotation(axes[2], th[2])
    R23 = R2 @ R3
    T = np.empty((3, 3))
    T[:, 0], T[:, 1], T[:, 2] = R23.T @ axes[0], R3.T @ axes[1], axes[2]
    return R1 @ R23, T


@_jit
def euler_inverse(axes, ijk, R, omega, guess):
    """Angles ``theta`` of ``R`` in the Euler chart ``R = R_{a0}(t0) R_{a1}(t1) R_{a2}(t2)`` on the branch
    nearest ``guess``, and the rates ``thetadot = T^-1 omega`` of the body angular velocity ``omega``
    there (the inverse of the chart of :mod:`redham.reduction.joints` for one SO(3) Euler factor, as
    ``chart_inverse`` with a guess, and of its tangent map).

    For a canonical sequence, ``ijk = (i, j, k, s)`` (the axis indices, ``s = +1`` for a cyclic order,
    else -1; ``i < 0``: none) gives the closed form ``b = asin(s R_ik)``, ``a = atan2(-s R_jk, R_kk)``,
    ``c = atan2(-s R_ij, R_ii)`` (``joints.euler_angles``) and its twin ``(a + pi, pi - b, c + pi)``,
    each moved by whole turns to the guess; the nearer is kept.  Newton's method on the group,
    ``theta += T^-1 log(R(theta)^T R)``, then polishes it (or, without a closed form, starts from the
    guess) until the residual is below 1e-15 rad.
    """
    th = guess.copy()
    if ijk[0] >= 0:
        i, j, k, s = ijk[0], ijk[1], ijk[2], float(ijk[3])
        sin_b = s * R[i, k]
        b = np.arcsin(min(1.0, max(-1.0, sin_b))) if sin_b == sin_b else np.nan
        a = np.arctan2(-s * R[j, k], R[k, k])
        c = np.arctan2(-s * R[i, j], R[i, i])
        gap = np.inf
        for twin in range(2):
            cand = np.array([a, b, c]) if twin == 0 else np.array([a + np.pi, np.pi - b, c + np.pi])
            d = 0.0
            for r in range(3):
                cand[r] += 2.0 * np.pi * round((guess[r] - cand[r]) / (2.0 * np.pi))
                d = max(d, abs(cand[r] - guess[r]))
            if d < gap:
                th, gap = cand, d
    for _ in range(20):
        Rt, T = _euler_tangent(axes, th)
        E = Rt.T @ R
        res = 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
        ns = np.sqrt(res @ res)
        if ns > 1e-300:             # log of E: the skew part's axis times the angle
            res *= np.arctan2(ns, 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)) / ns
        if np.sqrt(res @ res) < 1e-15:
            return th, np.linalg.solve(T, omega)
        th = th + np.linalg.solve(T, res)
    return th, np.linalg.solve(_euler_tangent(axes, th)[1], omega)


# ---------------------------------------------------------------------------- the model's arrays

def compiled_kernel(name: str):
    """The kernel ``name`` compiled (:func:`_compile`)."""
    _compile()
    return globals()[name]


def _owned(a, dtype=None) -> np.ndarray:
    """A C-ordered writable copy: numba types an array by its layout and its read-only flag, so the arrays a
    model hands the kernels must not vary in either from model to model (each variant is another compile)."""
    return np.array(a, dtype=dtype, order="C")


#: Chart sequences with centres kept per tree (re-centring makes a new one rarely; a run has few).
_SEQUENCE_CACHE_SIZE = 64


class CompiledTree:
    """A model's constant arrays in the kernels' layout, and the kernels called on them."""

    def __init__(self, model):
        _compile()
        D, N = model.D, model.N
        self.D, self.N = D, N
        self._factors = [[f.dim for f in j.type.factors] for j in model.joints]
        gen = model.generators
        self._constants = tuple(_owned(a) for a in (
            gen._exp_table.reshape(D, 4, 16), gen._frequencies.reshape(D, 2), model.basis.reshape(D, 6)))
        self._tree = tuple(_owned(a) for a in (
            model.parent.astype(np.int64), model._rest_from_parent.reshape(N, 4, 4),
            model._joint_to_com.reshape(N, 4, 4), model._pseudo_inertia.reshape(N, 4, 4),
            model.joint_of_coord.astype(np.int64), model.start.astype(np.int64), model.dof_of.astype(np.int64),
            model._mask_incl.astype(np.bool_), model._mask_strict_T.astype(np.bool_)))
        self._before = _owned(model._before.astype(np.bool_))
        self._mass = tuple(_owned(a, dtype=float) for a in (
            model.masses, model.gravity, model.m_sub[model.joint_of_coord]))
        self._sequences = {(): self._sequence({})}
        self._no_force = np.zeros(D)
        self._no_base = (np.eye(4), np.zeros((6, 0)))
        self._joint_to_link = _owned((model.r0_inv @ model.link_pose).reshape(N, 4, 4))

    def _sequence(self, centers: dict):
        """``(seq_coord, seq_const, seq_start)`` of the chart with ``centers`` {(joint, factor): element}."""
        coord, const, start, a = [], [], [0], 0
        for i, dims in enumerate(self._factors):
            for f, dim in enumerate(dims):
                if (i, f) in centers:
                    coord.append(-1)
                    const.append(np.asarray(centers[(i, f)], float))
                for _ in range(dim):
                    coord.append(a)
                    const.append(np.zeros((4, 4)))
                    a += 1
            start.append(len(coord))
        return (np.array(coord, np.int64), np.array(const, float).reshape(len(coord), 4, 4),
                np.array(start, np.int64))

    def sequence(self, centers) -> tuple:
        if not centers:
            return self._sequences[()]
        key = tuple(sorted((i, f, c.tobytes()) for (i, f), c in centers.items()))
        seq = self._sequences.get(key)
        if seq is None:
            if len(self._sequences) > _SEQUENCE_CACHE_SIZE:
                self._sequences = {(): self._sequences[()]}
            seq = self._sequences[key] = self._sequence(centers)
        return seq

    def hamilton_rhs(self, q, p, centers=None, tau=None):
        """:func:`full_rhs`: ``(v, pdot)``, or ``None`` where the metric is not positive definite."""
        force = self._no_force if tau is None else np.asarray(tau, float)
        v, pdot, ok = full_rhs(np.asarray(q, float), np.asarray(p, float), force, *self._constants,
                               *self.sequence(centers), *self._tree, *self._mass)
        return (v, pdot) if ok else None

    def outputs(self, q, x, momenta: bool, centers=None, base=None):
        """:func:`state_outputs`: ``(v, com, link, energy, momentum)``, or ``None`` from momenta where K is
        not positive definite; ``base = (Y0, T1)`` places joint 1 (the reduced reference's reconstruction)."""
        Y0, T1 = self._no_base if base is None else base
        out = state_outputs(np.asarray(q, float), np.asarray(x, float), momenta, np.ascontiguousarray(Y0, float),
                            T1, *self._constants, *self.sequence(centers), *self._tree, *self._mass,
                            self._joint_to_link)
        return out[:-1] if out[-1] else None

    def reduced_core(self, qbar, Y0, T1, m, pbar, centers=None):
        """:func:`reduced_core`: ``(K, A, Kbar, nu, w, H, dHs, Gss)``, or ``None`` where K11 or Kbar is not
        positive definite."""
        out = reduced_core(np.asarray(qbar, float), np.ascontiguousarray(Y0, float), T1, np.asarray(m, float),
                           np.asarray(pbar, float), *self._constants, *self.sequence(centers), *self._tree,
                           self._before, *self._mass, True)
        return out[:-1] if out[-1] else None


class CompiledReduced:
    """A reduced system's section chart, momentum and algebra in the layout of :func:`section_terms` and
    :func:`reduced_rhs`, on the arrays of its model's :class:`CompiledTree`."""

    def __init__(self, tree: CompiledTree, section, b, bpinv, mu_world, c, c_mu, T1, small_angle: float):
        _compile()
        n1 = section.dof
        self.n1, self._tree = n1, tree
        if n1:
            gen = section.generators
            arrays = (gen._exp_table.reshape(n1, 4, 16), gen._frequencies.reshape(n1, 2), section.basis.reshape(n1, 6))
        else:                              # g_mu is all of g: no section coordinates, chi is its centre
            arrays = (np.zeros((0, 4, 16)), np.zeros((0, 2)), np.zeros((0, 6)))
        self._arrays = tuple(_owned(a, dtype=float) for a in arrays)
        self._sequence = (np.arange(n1, dtype=np.int64), np.zeros((n1, 4, 4)), np.array([0, n1], np.int64))
        self._algebra = tuple(_owned(a, dtype=float) for a in (b, bpinv, mu_world))
        self._rest = tuple(_owned(a, dtype=float) for a in (c, c_mu, T1)) + (float(small_angle),)
        # reduced_rhs's arguments before and after the shape chart's (made once: a right-hand side is ~10 us)
        self._rhs_head = self._arrays + self._sequence + self._algebra + self._rest + tree._constants
        self._rhs_tail = tree._tree + (tree._before,) + tree._mass

    def terms(self, qt1, center):
        """``(chi, Z^b, Z^s, m)`` at ``q~_1`` with the section's centre ``center``."""
        return section_terms(np.ascontiguousarray(qt1, float), np.ascontiguousarray(center, dtype=float),
                             *self._arrays, *self._sequence, *self._algebra)

    def kks_smin(self, qt1) -> float:
        """:func:`section_kks_smin` at ``q~_1``."""
        return section_kks_smin(np.ascontiguousarray(qt1, float), *self._arrays, *self._sequence, *self._algebra,
                                self._rest[1])

    def samples(self, Z, centers, section_centers, Y0s):
        """:func:`reduced_samples` of the rows of ``Z`` in one chart of the shape (``centers``)."""
        tree = self._tree
        return reduced_samples(np.ascontiguousarray(Z, float), self.n1, np.ascontiguousarray(section_centers, float),
                               np.ascontiguousarray(Y0s, float), *self._arrays, *self._sequence, *self._algebra,
                               self._rest[2], *tree._constants, *tree.sequence(centers), *tree._tree, tree._before,
                               *tree._mass, tree._joint_to_link)

    def rhs(self, z, centers, center):
        """:func:`reduced_rhs`: ``zdot``, or ``None`` where K11 or Kbar is not positive definite."""
        zdot, ok = reduced_rhs(np.ascontiguousarray(z, float), self.n1, np.ascontiguousarray(center, dtype=float),
                               *self._rhs_head, *self._tree.sequence(centers), *self._rhs_tail)
        return zdot if ok else None
