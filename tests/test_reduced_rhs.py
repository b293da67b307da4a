"""The reduced reference's one-kernel vector field equals its numpy forms (issue 29).

:meth:`redham.reduction.reduced.ReducedSystem.rhs` (the compiled ``reduced_rhs``: section, tree terms,
the k x k algebra of 002 (2.7) and the reconstruction rate of 002 (3.18) in one call) against
:meth:`ReducedSystem.terms` with ``compiled=False`` (the numpy forms of reduction/model.py, the
specification) and the reconstruction rate by :func:`redham.reduction.lie.se3_left_jacobian_inv`.
"""
from __future__ import annotations

import numpy as np
import pytest
from conftest import random_tree
from test_fast_paths import COMPILED_ROUNDOFF, EPS, _relative, factor_centres

from redham.reduction import lie
from redham.reduction.reduced import reduce_state
from redham.scenarios import get_scenario


def _cond(M: np.ndarray) -> float:
    """The condition number of a solve, 1 for an empty one (a free body has no shape, g_mu = g no section)."""
    return float(np.linalg.cond(M)) if M.size else 1.0


def _system(which: str, rng):
    if which == "tree":
        model = random_tree(rng, ["revolute", "spherical", "prismatic", "universal"])
        return model, rng.uniform(-0.5, 0.5, model.D), rng.normal(size=model.D)
    sc = get_scenario(which)
    return sc.model, sc.q0, sc.v0


@pytest.mark.parametrize("which", ["spacecraft6dof", "planar-space-robot", "free-body", "tree"])
def test_reduced_rhs_equals_the_numpy_forms(which, rng):
    model, q0, v0 = _system(which, rng)
    system, q1, qbar, pbar = reduce_state(model, q0, v0)
    n1, ns, k = system.n1, system.ns, system.k
    centres = {(i, f): factor_centres(j.type, rng)[f] for i, j in enumerate(model.joints) if i
               for f, _, _ in j.type.singular_coordinates}
    for c in ({}, centres):
        qt1 = rng.uniform(-0.3, 0.3, n1)
        zeta = 0.3 * rng.normal(size=k)
        z = np.concatenate([qt1, qbar, pbar, zeta])
        fast = system.rhs(z, c, q1)
        ref = system.terms(qt1, qbar, pbar, c, q1, compiled=False)
        b = system.b
        zeta_dot = system.bpinv @ lie.se3_left_jacobian_inv(-(b @ zeta)) @ (b @ ref.xi_b)
        # float64 round-off after the solves with K11, Kbar (w) and Gamma_11 (q~_1'), as
        # test_fast_paths.test_compiled_reduced_terms_equal_the_numpy_form bounds them
        tol = COMPILED_ROUNDOFF + EPS * _cond(ref.K11) * _cond(ref.Kbar) * _cond(ref.G11)
        for name, got, want in (("qt1_dot", fast[:n1], ref.qt1_dot), ("qbar_dot", fast[n1:n1 + ns], ref.w),
                                ("pbar_dot", fast[n1 + ns:n1 + 2 * ns], ref.pbar_dot),
                                ("zeta_dot", fast[n1 + 2 * ns:], zeta_dot)):
            if want.size:
                assert _relative(got, want) <= tol, name


def test_section_quality_equals_the_numpy_form(rng):
    """The re-centring event's smallest singular value of Gamma_11 (compiled) against numpy's SVD of the
    numpy form of the block (:meth:`ReducedSystem.section_at` with ``compiled=False``)."""
    sc = get_scenario("spacecraft6dof")
    system = reduce_state(sc.model, sc.q0, sc.v0)[0]
    for scale in (0.0, 0.3, 1.2):
        qt1 = scale * rng.uniform(-1, 1, system.n1)
        _, _, zs = system.section_at(qt1, np.eye(4), compiled=False)
        want = np.linalg.svd(zs.T @ system._c_mu @ zs, compute_uv=False).min() / system.G11_smin0
        # float64 round-off through the section's products of exponentials and one 4 x 4 SVD
        np.testing.assert_allclose(system.section_quality(qt1), want, rtol=1e-12, atol=1e-14)
