"""MuJoCo Warp (engine ``mujoco-warp``, float32) against C MuJoCo and the reference, judged by float32's floor.

Skipped, with the reason, where the optional extra is not installed (``pip install redham[warp]``).
On a machine without CUDA it runs on warp's CPU device; its first call compiles warp's kernels
(about a minute of CPU), which warp caches on disk for later runs.

The float32 floor used throughout: MuJoCo Warp stores its state in float32 after every step, so each
step perturbs each state component by up to ``eps32 |x|`` (the rounding of the stored value and of its
increment); without growth of perturbations over a short horizon, ``N`` steps move the state at most
``N eps32 max|x|`` from an exact-arithmetic run of the same scheme.  C MuJoCo runs that scheme in
float64 (round-off 5e8 times smaller), so ``N eps32 max|x|`` bounds the two engines' difference.
Measured: 0.017-0.056 of it after 200 steps on the three scenarios below.
"""
from __future__ import annotations

import numpy as np
import pytest

from redham.engines.base import EngineUnavailable, get_engine
from redham.reduction.model import metric
from redham.scenarios import get_scenario

pytestmark = pytest.mark.crosscheck

EPS32 = float(np.finfo(np.float32).eps)
SCENARIOS = ("free-body", "spacecraft6dof", "kuka-free")
STEPS = 200


@pytest.fixture(scope="module")
def warp_adapter():
    try:
        return get_engine("mujoco-warp")
    except EngineUnavailable as e:
        pytest.skip(f"mujoco-warp unavailable ({e}); pip install redham[warp]")


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_steps_agree_with_c_mujoco_to_float32_floor(warp_adapter, scenario, integrator):
    sc = get_scenario(scenario)
    w = warp_adapter.build(sc.model, integrator, 1e-3)
    c = get_engine("mujoco").build(sc.model, integrator, 1e-3)
    try:
        for s in (w, c):
            s.set_state(sc.q0, sc.v0)
            s.advance(STEPS)
        rw, rc = w.raw_state(), c.raw_state()
        floor = STEPS * EPS32 * float(np.abs(rc).max())
        diff = float(np.abs(rw - rc).max())
        assert diff <= floor, f"{scenario}/{integrator}: warp - C MuJoCo = {diff:.3g} > N eps32 |x| = {floor:.3g}"
        # the difference is float32's, not zero: the engine really steps on the device in float32
        assert diff > STEPS * np.finfo(float).eps * float(np.abs(rc).max())
    finally:
        w.close()
        c.close()


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_dynamics_at_float32_resolution(warp_adapter, scenario):
    """Mass matrix, forward dynamics and energy of MuJoCo Warp against the reference metric and C MuJoCo.

    Bounds from float32's round-off: an entry of M (composite-rigid-body sums over at most N = 8
    bodies) and the energy are sums of O(N) float32 products, relative error <= N eps32 times the
    sum's condition (Higham, Accuracy and Stability, §4.2): 1e2 eps32.  qacc solves M qacc = tau - c
    in float32, which loses up to cond(M) eps32 relative (Higham's perturbation bound, his §7.1), times 10 for the
    factorisation's growth."""
    sc = get_scenario(scenario)
    w = warp_adapter.build(sc.model, "rk4", 1e-3)
    c = get_engine("mujoco").build(sc.model, "rk4", 1e-3)
    rng = np.random.default_rng(3)
    try:
        for _ in range(3):
            q = rng.uniform(-0.5, 0.5, sc.model.D)
            v = rng.normal(size=sc.model.D)
            tau = rng.normal(size=sc.model.D)
            for s in (w, c):
                s.set_state(q, v)
            K = metric(sc.model, q)
            assert np.linalg.norm(w.mass_matrix() - K) / np.linalg.norm(K) <= 1e2 * EPS32
            aw, ac = w.accelerations(tau), c.accelerations(tau)
            cond = np.linalg.cond(K)
            assert np.linalg.norm(aw - ac) / np.linalg.norm(ac) <= 10 * cond * EPS32
            assert abs(w.energy() - c.energy()) <= 1e2 * EPS32 * max(abs(c.energy()), 1.0)
    finally:
        w.close()
        c.close()


def test_version_names_the_device_and_precision(warp_adapter):
    from redham.engines import mujoco_warp
    assert warp_adapter.version().endswith(f", {mujoco_warp.DEVICE})")
    assert warp_adapter.float_eps == EPS32
