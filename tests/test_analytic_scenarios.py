"""The issue-5 scenarios against their own oracles: free bodies (closed forms, invariants), joint zoo, KUKA.

No engine runs here (those are in tests/test_crosscheck.py); the reference
full-order integration is checked against analytic solutions that share no
code with it.
"""
from __future__ import annotations

import numpy as np
import pytest

from redham.reduction import joints as J
from redham.reduction import lie
from redham.reduction.integrate import simulate_full
from redham.reduction.model import kinetic_energy, spatial_momentum
from redham.reduction.urdf import load_urdf, rpy_to_rotation
from redham.scenarios import SCENARIOS, get_scenario
from redham.scenarios import free_body as fb
from redham.scenarios import kuka_free

#: DOP853 at rtol = atol = 1e-12 over 1-2 s of a body spinning at 8-12 rad/s: measured agreement with the
#: closed forms is ~1e-11 (rotation entries, COM in m) and 7e-9 rad/s on the elliptic rates (the flip
#: amplifies phase errors near the separatrix); these tolerances are ~10x those.
ROTATION_ATOL = 1e-9
RATE_ATOL = 1e-7
#: Invariants at t = 0: the same quantities by two formulas in float64 (a handful of products).
INVARIANT_RTOL = 1e-12


@pytest.fixture(scope="module")
def racket():
    sc = get_scenario("free-body")
    return sc, simulate_full(sc.model, sc.q0, sc.v0, 1.0, sc.sample_dt)


def _principal_rates(tr, inv, p):
    """w(t) in the principal frame from the trajectory: I^-1 R_c^T L_c, L_c = L_O - c x P."""
    R_c = lie.quaternion_to_rotation(tr.quat[:, 0]) @ rpy_to_rotation(fb.COM_RPY)
    L_c = inv["angular_momentum"] - np.cross(tr.com[:, 0], inv["linear_momentum"])
    return np.einsum("sji,sj->si", R_c, L_c) / np.asarray(p["inertia"])


def test_registered():
    for name in ("free-body", "free-body-axisymmetric", "joint-zoo", "kuka-free"):
        assert name in SCENARIOS


def test_free_body_invariants_are_the_reference_energy_and_momentum(racket):
    sc, tr = racket
    inv = fb.invariants()
    np.testing.assert_allclose(tr.energy[0], inv["energy"], rtol=INVARIANT_RTOL, err_msg="energy")
    np.testing.assert_allclose(tr.momentum[0], np.concatenate([inv["linear_momentum"], inv["angular_momentum"]]),
                               rtol=INVARIANT_RTOL, atol=1e-14, err_msg="spatial momentum about O")


def test_free_body_follows_the_elliptic_solution_and_flips_within_the_horizon(racket):
    sc, tr = racket
    w = _principal_rates(tr, fb.invariants(), fb.ASYMMETRIC)
    np.testing.assert_allclose(w, fb.elliptic_rates(tr.t), rtol=0, atol=RATE_ATOL, err_msg="w(t) vs Jacobi")
    flips = fb.flip_times(1.0)
    assert len(flips) == 1 and 0.5 < flips[0] < 1.0
    assert w[0, 1] > 11.9 and w[-1, 1] < -10.0                     # about +axis 2, then about -axis 2
    crossing = tr.t[1:][np.diff(np.sign(w[:, 1])) != 0]
    np.testing.assert_allclose(crossing, flips, atol=sc.sample_dt, err_msg="flip time (sample resolution)")


def test_axisymmetric_body_follows_the_closed_form():
    sc = get_scenario("free-body-axisymmetric")
    tr = simulate_full(sc.model, sc.q0, sc.v0, 2.0, sc.sample_dt)
    sol = fb.axisymmetric_solution(tr.t)
    np.testing.assert_allclose(lie.quaternion_to_rotation(tr.quat[:, 0]), sol["R_link"], atol=ROTATION_ATOL,
                               err_msg="link orientation")
    np.testing.assert_allclose(tr.com[:, 0], sol["com"], atol=ROTATION_ATOL, err_msg="COM")
    np.testing.assert_allclose(tr.link[:, 0, :3, 3], sol["link_origin"], atol=ROTATION_ATOL, err_msg="link origin")
    # rates: w = (a sin(Om t + phi), a cos(Om t + phi), w3) recovered from the closed-form orientation
    inv = fb.invariants(fb.AXISYMMETRIC)
    w = _principal_rates(tr, inv, fb.AXISYMMETRIC)
    np.testing.assert_allclose(w, sol["w"], atol=RATE_ATOL, err_msg="body rates")


def test_axisymmetric_closed_form_satisfies_its_own_kinematics():
    """Independent of any integrator: R_c^T dR_c/dt (central differences) is the closed-form w."""
    t, h = np.array([0.3, 1.1, 1.7]), 1e-5
    R = fb.axisymmetric_solution(t)["R_com"]
    dR = (fb.axisymmetric_solution(t + h)["R_com"] - fb.axisymmetric_solution(t - h)["R_com"]) / (2 * h)
    W = np.swapaxes(R, 1, 2) @ dR
    w = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=1)
    np.testing.assert_allclose(w, fb.axisymmetric_solution(t)["w"], atol=1e-8, err_msg="R^T R' = hat(w)")


def test_free_body_initial_state_is_the_documented_one():
    for name, p in (("free-body", fb.ASYMMETRIC), ("free-body-axisymmetric", fb.AXISYMMETRIC)):
        sc = get_scenario(name)
        P = spatial_momentum(sc.model, sc.q0, sc.v0)
        np.testing.assert_allclose(P[:3], p["mass"] * fb.V_COM, rtol=INVARIANT_RTOL, err_msg=f"{name} P")
        np.testing.assert_allclose(kinetic_energy(sc.model, sc.q0, sc.v0), fb.invariants(p)["energy"],
                                   rtol=INVARIANT_RTOL, err_msg=f"{name} energy")


def test_joint_zoo_uses_every_registered_joint_type_but_fixed():
    sc = get_scenario("joint-zoo")
    used = {j.type.name for j in sc.model.joints}
    builtin = {n for n, f in J.JOINT_TYPES.items() if f.__module__ == J.__name__}   # not plugins (conftest)
    assert len(builtin) == 14 and used == builtin - {"fixed"}
    assert sc.model.joints[0].type.name == "free" and sc.model.parent[0] == -1      # free-floating
    assert sc.model.N == 13 and sc.model.D == 36
    products = {j.type.name for j in sc.model.joints if len(j.type.factors) > 1}
    assert {"universal", "ball_bearing", "free"} <= products
    np.testing.assert_allclose(sc.model.total_mass, 16.4, rtol=1e-12, err_msg="documented masses")
    np.testing.assert_allclose(sc.model.gravity, 0.0)


def test_kuka_free_is_the_urdf_without_damping_on_a_free_base():
    sc = get_scenario("kuka-free")
    text = kuka_free.urdf_text()
    assert "<dynamics" not in text and "damping" not in text
    assert 'damping="0.5"' in kuka_free.urdf_path().read_text()          # the file itself damps
    original = load_urdf(kuka_free.urdf_path(), base="free")                # the reference ignores it anyway
    assert [b.name for b in sc.model.bodies] == [b.name for b in original.bodies]
    for a, b in zip(sc.model.bodies, original.bodies):
        np.testing.assert_allclose(a.inertia, b.inertia, rtol=0, atol=0)
        np.testing.assert_allclose(a.com_pose, b.com_pose, rtol=0, atol=0)
    assert sc.model.D == 13 and np.all(sc.model.gravity == 0)
    np.testing.assert_allclose(sc.q0[6:], kuka_free.JOINT_POSITIONS)
    np.testing.assert_allclose(sc.v0[6:], kuka_free.JOINT_RATES)
    _, T = sc.model.joints[0].type.evaluate(sc.q0[:6])
    np.testing.assert_allclose(T @ sc.v0[:6], kuka_free.BASE_TWIST, atol=1e-15, err_msg="base body twist")
