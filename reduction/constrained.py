"""Linear nonholonomic constraints and the constrained full-order reference (paper 002 (3.14)).

Constraint forms.  ``f`` linearly independent 1-forms ``omega_a`` on Q are the
rows of ``W(q)`` (f, D) in the model's coordinates, ``omega_a(qdot) = W(q)[a]
@ qdot``; the distribution is ``D_q = ker W(q)``.  Their derivative ``dW(q)``
(f, D, D), ``dW[a, i, k] = d W_ai / d q_k``, must be supplied exactly
(analytic); it gives ``Wdot qdot`` below and the connection's derivative in
:mod:`redham.reduction.chaplygin`.

Hamilton's equations with multipliers 002 (3.14).  The paper writes
``[Omega_can](qdot, pdot) = (dH/dq - sum_a kappa_a omega_a + sum_i u_i U_i, dH/dp)``
with ``[Omega_can] = [[0, -id], [id, 0]]``, i.e.

    qdot = K(q)^-1 p,    pdot = -dH/dq + W^T kappa - u,    W(q) qdot = 0.

Here ``tau`` is the generalised force (``pdot = ... + tau``, as in
:func:`redham.reduction.model.hamilton_rhs`), so the paper's input is ``u = -tau``;
``lam`` is the paper's ``kappa``.

Index reduction.  Differentiating ``W(q) K(q)^-1 p = 0`` once along the flow,
with ``d/dt (K^-1 p) = K^-1 (pdot - Kdot qdot)``, eliminates the multipliers
exactly:

    (W K^-1 W^T) lam = -W K^-1 (f_free - Kdot qdot) - Wdot qdot,    f_free = -dH/dq + tau,

with ``(Wdot qdot)_a = sum_ik dW[a, i, k] qdot_k qdot_i`` and ``(Kdot qdot)_i =
sum_a qdot_a d/dq_a (e_i^T K qdot)`` from
:func:`redham.reduction.model.kinetic_gradient_bilinear` (exact, :func:`velocity_gradients`).  The constraint
``W qdot = 0`` is then an invariant of the integrated flow; it is imposed only
at the initial state and drifts only by the integrator's error (measured
max |omega_a(qdot)| = 4e-13 for the 002 §7 rover over 5 s at rtol = atol = 1e-12,
so neither projection nor Baumgarte stabilisation is used).  The constraint forces do
no work (``qdot . W^T lam = 0``), so H is conserved without inputs.

Charts.  The forms are written in the model's coordinates, so charts are not
re-centred here; a run that reaches an Euler chart's singular set stops with
the model's error naming the joint.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.linalg

from .integrate import ATOL, RTOL, Trajectory, finish_trajectory, integrate_segments, sample_times
from .model import (MultibodyModel, _cho, kinematics, kinetic_gradient_bilinear, legendre, metric_from_kinematics,
                    potential_gradient)


@dataclass(frozen=True)
class ConstraintForms:
    """Constraint 1-forms ``omega_a`` as rows of ``W(q)`` (f, D), with their exact derivative.

    ``dW(q)[a, i, k] = d W_ai / d q_k``.  ``names`` label the forms (reports).
    """

    W: Callable[[np.ndarray], np.ndarray]
    dW: Callable[[np.ndarray], np.ndarray]
    names: tuple[str, ...] = ()

    def count(self, D: int) -> int:
        return int(np.asarray(self.W(np.zeros(D))).shape[0])

    def violation(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``omega_a(qdot)`` for each form."""
        return np.asarray(self.W(np.asarray(q, float)), float) @ np.asarray(v, float)


@dataclass
class ConstrainedTrajectory(Trajectory):
    """A :class:`Trajectory` with ``violation[s] = max_a |omega_a(qdot)|`` at every sample."""

    violation: np.ndarray | None = None

    @property
    def violation_max(self) -> float:
        return float(np.max(self.violation))


def check_initial_velocity(constraint: ConstraintForms, q0, v0, tol: float = 1e-12) -> None:
    """Refuse an initial velocity that does not satisfy the constraints (to round-off, relative)."""
    q0, v0 = np.asarray(q0, float), np.asarray(v0, float)
    W = np.asarray(constraint.W(q0), float)
    r = W @ v0
    scale = max(np.linalg.norm(W, 2) * np.linalg.norm(v0), 1e-300)
    if np.linalg.norm(r) > tol * scale:
        names = constraint.names or tuple(f"omega_{a + 1}" for a in range(len(r)))
        worst = int(np.argmax(np.abs(r)))
        raise ValueError(f"the initial velocity violates the constraints: {names[worst]}(qdot) = {r[worst]:.3e} "
                         f"(|W qdot| = {np.linalg.norm(r):.3e}, relative {np.linalg.norm(r) / scale:.3e} > {tol:g})")


def velocity_gradients(model: MultibodyModel, kin, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(dT/dq at fixed qdot, Kdot qdot)``, exact, from one call of the bilinear gradient.

    Columns ``(e_i, qdot)`` give ``M[a, i] = d (K qdot)_i / dq_a``, so ``Kdot qdot = M^T qdot``;
    the column ``(qdot, qdot)`` gives ``d (qdot^T K qdot) / dq = 2 dT/dq``.
    """
    D = model.D
    X = np.column_stack([np.eye(D), v])
    G = kinetic_gradient_bilinear(model, kin, X, np.repeat(v[:, None], D + 1, axis=1))
    return 0.5 * G[:, D], G[:, :D].T @ v


def constrained_rhs(model: MultibodyModel, constraint: ConstraintForms, q, p, tau=None):
    """``(qdot, pdot, lam)`` of 002 (3.14) with the multipliers eliminated (module docstring).

    ``tau`` is None, a generalised force (D,), or a function of the velocity
    ``qdot`` returning one (so that a feedback law sees the current velocity).
    """
    q, p = np.asarray(q, float), np.asarray(p, float)
    kin = kinematics(model, q)
    K = metric_from_kinematics(model, kin)
    cho = _cho(model, K, q)
    v = scipy.linalg.cho_solve(cho, p)
    dT, kdot_v = velocity_gradients(model, kin, v)
    f = dT - potential_gradient(model, kin)
    if tau is not None:
        f = f + np.asarray(tau(v) if callable(tau) else tau, float)
    W = np.asarray(constraint.W(q), float)
    dW = np.asarray(constraint.dW(q), float)
    wdot_v = np.einsum("aik,k,i->a", dW, v, v)
    KiWt = scipy.linalg.cho_solve(cho, W.T)
    rhs = -(KiWt.T @ (f - kdot_v)) - wdot_v
    lam = np.linalg.solve(W @ KiWt, rhs)
    return v, f + W.T @ lam, lam


def simulate_constrained(model: MultibodyModel, constraint: ConstraintForms, q0, v0, duration: float,
                         sample_dt: float = 0.01, tau=None, rtol: float = RTOL,
                         atol: float = ATOL) -> ConstrainedTrajectory:
    """Integrate 002 (3.14) from ``(q0, v0)`` (which must satisfy the constraints) with DOP853; sample every ``sample_dt``.

    ``tau(t, q, v)`` optionally returns generalised forces (D,).  The result
    carries ``violation`` (per sample, ``max_a |omega_a(qdot)|``).
    """
    D = model.D
    q0, v0 = np.asarray(q0, float), np.asarray(v0, float)
    check_initial_velocity(constraint, q0, v0)

    def rhs(t, z):
        q, p = z[:D], z[D:]
        v, pdot, _ = constrained_rhs(model, constraint, q, p, None if tau is None else (lambda v: tau(t, q, v)))
        return np.concatenate([v, pdot])

    ts = sample_times(duration, sample_dt)
    z0 = np.concatenate([q0, legendre(model, q0, v0)])
    out, _, _ = integrate_segments(rhs, z0, ts, [], None, dict, rtol, atol)
    tr = finish_trajectory(model, ts, out[:, :D], out[:, D:], [{} for _ in ts])
    viol = np.array([np.max(np.abs(constraint.violation(q, v))) for q, v in zip(tr.q, tr.v)])
    return ConstrainedTrajectory(**vars(tr), violation=viol)
