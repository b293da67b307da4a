"""The multibody model against the paper's printed matrices, finite differences and conservation laws."""
import numpy as np
import pytest

from redham.reduction import joints as J
from redham.reduction import lie
from redham.reduction.integrate import simulate_full
from redham.reduction.model import (Body, Joint, MultibodyModel, block_J, body_jacobian, hamiltonian,
                             hamiltonian_gradient, kinematics, legendre_inverse, metric, spatial_momentum)
from redham.scenarios.spacecraft import PARAMS, spacecraft6dof, spacecraft_model

from conftest import ALL_JOINT_TYPES, random_tree

# float64 round-off through O(N) chained 4x4 products and 6x6 adjoints
ROUNDOFF = 1e-12


def example_321() -> MultibodyModel:
    """Topology 001 (3.21): B0 -J1- B1 -J3- B3 -J4- B4 and B1 -J2- B2 (revolute joints, generic frames)."""
    rng = np.random.default_rng(321)
    pose = lambda: lie.se3_exp(rng.normal(size=6) * 0.5)  # noqa: E731
    bodies = [Body(f"B{i}", 1.0 + i, np.diag([1.0, 1.2, 1.5]), pose()) for i in range(1, 5)]
    parents = {0: -1, 1: 0, 2: 0, 3: 2}
    joints = [Joint(f"J{i + 1}", J.revolute(rng.normal(size=3)), parents[i], i, pose()) for i in range(4)]
    return MultibodyModel(bodies, joints)


def test_topology_matrices_of_example_321():
    m = example_321()
    GM = np.array([[-1, 1, 0, 0, 0], [0, -1, 1, 0, 0], [0, -1, 0, 1, 0], [0, 0, 0, -1, 1]])
    Ph = np.array([[1, 0, 0, 0], [1, 1, 0, 0], [1, 0, 1, 0], [1, 0, 1, 1]])
    np.testing.assert_array_equal(m.GM, GM)
    np.testing.assert_array_equal(m.Ph, Ph)
    # 001 Corollary 3.1 (i): the columns of GM sum to zero; 001 Corollary 3.2: Ph = inverse of GM without column B0.
    np.testing.assert_array_equal(GM.sum(axis=1), 0)
    np.testing.assert_allclose(np.linalg.inv(m.GM[:, 1:]), m.Ph, atol=1e-15)


def test_F_and_its_tangent_for_example_321(rng):
    """F(q) = (q1 r_cm1, q1 q2 r_cm2, q1 q3 r_cm3, q1 q3 q4 r_cm4) 001 (3.22); T(L_F^-1 F) by differences."""
    m = example_321()
    q = rng.uniform(-1, 1, m.D)
    kin = kinematics(m, q)
    Q = [lie.se3_inv(kin.X[j.parent]) @ kin.X[i] if j.parent >= 0 else kin.X[i] for i, j in enumerate(m.joints)]
    want = [Q[0] @ m.r_cm[0], Q[0] @ Q[1] @ m.r_cm[1], Q[0] @ Q[2] @ m.r_cm[2], Q[0] @ Q[2] @ Q[3] @ m.r_cm[3]]
    np.testing.assert_allclose(kin.g, np.stack(want), atol=ROUNDOFF)
    # each q_i lies in its conjugated subgroup Q_i = r_i0 exp(t xi) r_i0^-1
    for i, j in enumerate(m.joints):
        np.testing.assert_allclose(Q[i], j.pose @ lie.se3_exp(q[i] * j.type.basis[0]) @ lie.se3_inv(j.pose),
                                   atol=ROUNDOFF)
    # J_q block pattern printed after 001 (4.23) for 001 (3.21)
    Jq = block_J(m, kin)
    blk = lambda a, b: Jq[6 * a:6 * a + 6, 6 * b:6 * b + 6]  # noqa: E731
    inv = lie.se3_inv
    np.testing.assert_allclose(blk(1, 0), lie.Ad(inv(Q[1])), atol=ROUNDOFF)
    np.testing.assert_allclose(blk(2, 0), lie.Ad(inv(Q[2])), atol=ROUNDOFF)
    np.testing.assert_allclose(blk(3, 0), lie.Ad(inv(Q[2] @ Q[3])), atol=ROUNDOFF)
    np.testing.assert_allclose(blk(3, 2), lie.Ad(inv(Q[3])), atol=ROUNDOFF)
    for a, b in [(0, 1), (1, 2), (2, 1), (3, 1), (0, 3)]:
        np.testing.assert_array_equal(blk(a, b), 0)
    # T_q(L_{F^-1} F) column by column against central differences of F
    B = body_jacobian(m, kin)
    h = 1e-6
    for a in range(m.D):
        e = np.zeros(m.D)
        e[a] = h
        gp, gm = kinematics(m, q + e).g, kinematics(m, q - e).g
        fd = np.concatenate([lie.vee6(lie.se3_inv(kin.g[i]) @ (gp[i] - gm[i]) / (2 * h)) for i in range(m.N)])
        np.testing.assert_allclose(B[:, a], fd, atol=1e-8)   # central differences, h = 1e-6


# --------------------------------------------------------------------------- the 001 §6 system

def _joint_elements(m, q):
    kin = kinematics(m, q)
    return kin, [kin.X[i] if j.parent < 0 else lie.se3_inv(kin.X[j.parent]) @ kin.X[i] for i, j in enumerate(m.joints)]


def test_case_study_joint_elements_equal_the_printed_q_i(spacecraft, rng):
    """q_1 .. q_5 of 001 §6 as printed (these printed matrices are consistent with the joint definitions)."""
    m, p = spacecraft, PARAMS
    l1, l2, l3 = p["l1"], p["l2"], p["l3"]
    q = rng.uniform(-1, 1, m.D)
    x, y, z, tY, tX, tZ = q[:6]
    pX, pY, pZ, p1, p2, p3 = q[6:]
    _, Q = _joint_elements(m, q)
    Rx, Ry, Rz = (lambda a: lie.axis_rotation("X", a)), (lambda a: lie.axis_rotation("Y", a)), (lambda a: lie.axis_rotation("Z", a))
    np.testing.assert_allclose(Q[0], lie.se3(Ry(tY) @ Rx(tX) @ Rz(tZ), [x, y, z]), atol=ROUNDOFF)
    R = Rx(pX) @ Ry(pY) @ Rz(pZ)
    o = np.array([0, l1, 0])
    np.testing.assert_allclose(Q[1], lie.se3(R, o - R @ o), atol=ROUNDOFF)

    def rev(psi, L):
        g = np.eye(4)
        g[1:3, 1:3] = [[np.cos(psi), -np.sin(psi)], [np.sin(psi), np.cos(psi)]]
        g[1, 3], g[2, 3] = 2 * L * np.sin(psi / 2) ** 2, -L * np.sin(psi)
        return g
    np.testing.assert_allclose(Q[2], rev(p1, l1 + l2), atol=ROUNDOFF)
    np.testing.assert_allclose(Q[3], rev(p2, l1 + l2 + l3), atol=ROUNDOFF)
    np.testing.assert_allclose(Q[4], rev(p3, l1 + l2 + l3), atol=ROUNDOFF)


def test_case_study_tangent_maps_against_the_print(spacecraft, rng):
    """T_q1..T_q5 of 001 §6.

    T_q1 is printed correctly.  The printed T_q2 has its first column negated
    and the linear part of its third column negated; the printed T_q3..T_q5
    have the linear entry +(l1 + l2 [+ l3]) where the printed q_3..q_5 (checked
    above) differentiate to -(l1 + l2 [+ l3]).  Our columns are the
    derivatives of the printed q_i (checked against central differences in
    test_joints / test_F_...), so the test asserts our derivation and states
    exactly how the print differs.
    """
    m, p = spacecraft, PARAMS
    l1, L2, L3 = p["l1"], p["l1"] + p["l2"], p["l1"] + p["l2"] + p["l3"]
    for _ in range(10):
        q = rng.uniform(-1.2, 1.2, m.D)
        kin = kinematics(m, q)
        T = kin.T
        x, y, z, tY, tX, tZ = q[:6]
        pX, pY, pZ = q[6:9]
        R1 = lie.axis_rotation("Y", tY) @ lie.axis_rotation("X", tX) @ lie.axis_rotation("Z", tZ)
        T1 = np.zeros((6, 6))
        T1[:3, :3] = R1.T
        T1[3:, 3:] = [[np.cos(tZ), np.cos(tX) * np.sin(tZ), 0], [-np.sin(tZ), np.cos(tX) * np.cos(tZ), 0],
                      [0, -np.sin(tX), 1]]
        # our chart-ordered coordinates are (x, y, z, thY, thX, thZ); the print orders (x, y, z, thX, thY, thZ)
        np.testing.assert_allclose(T[:, [0, 1, 2, 4, 3, 5]], T1, atol=ROUNDOFF)
        cY, sY, cZ, sZ = np.cos(pY), np.sin(pY), np.cos(pZ), np.sin(pZ)
        printed_T2 = np.array([[-l1 * sY, 0, -l1], [0, 0, 0], [l1 * cY * cZ, -l1 * sZ, 0],
                               [-cY * cZ, sZ, 0], [cY * sZ, cZ, 0], [-sY, 0, 1]])
        corrected = printed_T2.copy()
        corrected[:, 0] *= -1
        corrected[:3, 2] *= -1
        np.testing.assert_allclose(T[:, 6:9], corrected, atol=ROUNDOFF)
        assert np.abs(T[:, 6:9] - printed_T2).max() > 0.1     # the print really differs
        for col, L in [(9, L2), (10, L3), (11, L3)]:
            np.testing.assert_allclose(T[:, col], [0, 0, -L, 1, 0, 0], atol=ROUNDOFF)


def test_case_study_block_J(spacecraft, rng):
    """J_q of 001 §6: row B4 is [Ad_(q2q3q4)^-1, Ad_(q3q4)^-1, Ad_q4^-1, id, 0], row B5 likewise with q5."""
    q = rng.uniform(-1, 1, spacecraft.D)
    kin, Q = _joint_elements(spacecraft, q)
    Jq = block_J(spacecraft, kin)
    inv = lie.se3_inv
    blk = lambda a, b: Jq[6 * a:6 * a + 6, 6 * b:6 * b + 6]  # noqa: E731
    np.testing.assert_allclose(blk(3, 0), lie.Ad(inv(Q[1] @ Q[2] @ Q[3])), atol=ROUNDOFF)
    np.testing.assert_allclose(blk(3, 1), lie.Ad(inv(Q[2] @ Q[3])), atol=ROUNDOFF)
    np.testing.assert_allclose(blk(4, 1), lie.Ad(inv(Q[2] @ Q[4])), atol=ROUNDOFF)
    np.testing.assert_allclose(blk(4, 2), lie.Ad(inv(Q[4])), atol=ROUNDOFF)
    np.testing.assert_array_equal(blk(4, 3), 0)
    np.testing.assert_array_equal(blk(3, 4), 0)


# --------------------------------------------------------------------------- symmetry and derivatives

def _left_act_first_joint(m, q, v, g):
    """Phi_g(q) = (g q_1, q_2, ...) in coordinates, with the tangent lift (left-trivialised rates fixed)."""
    jt = m.joints[0].type
    sl = m.coords(0)
    y, T = jt.evaluate(q[sl])
    r0 = m.joints[0].pose
    q1 = r0 @ y @ lie.se3_inv(r0)
    y_new = lie.se3_inv(r0) @ (g @ q1) @ r0
    q_new = q.copy()
    q_new[sl] = J.chart_inverse(jt, y_new, q[sl])
    _, T_new = jt.evaluate(q_new[sl])
    v_new = v.copy()
    v_new[sl] = np.linalg.solve(T_new, T @ v[sl])
    return q_new, v_new


@pytest.mark.parametrize("system", ["spacecraft", "tree"])
def test_theorem_5_1_metric_invariant_under_first_joint(system, rng):
    m = spacecraft_model() if system == "spacecraft" else random_tree(rng, ALL_JOINT_TYPES)
    for _ in range(5):
        q, v = rng.uniform(-0.8, 0.8, m.D), rng.normal(size=m.D)
        g = lie.se3_exp(rng.normal(size=6))
        q2, v2 = _left_act_first_joint(m, q, v, g)
        assert np.abs(q2[:6] - q[:6]).max() > 1e-2
        np.testing.assert_allclose(v2 @ metric(m, q2) @ v2, v @ metric(m, q) @ v, rtol=1e-12)


@pytest.mark.parametrize("gravity", [(0, 0, 0), (0.3, -1.0, -9.81)])
def test_hamiltonian_gradient_against_central_differences(gravity, rng):
    m = random_tree(rng, ALL_JOINT_TYPES, gravity=gravity)
    q, p = rng.uniform(-0.8, 0.8, m.D), rng.normal(size=m.D)
    dHq, dHp = hamiltonian_gradient(m, q, p)
    # Central differences at h = 1e-4: truncation ~h^2 |d3H| ~ 1e-8 |dH|; round-off ~ eps cond(K) |H| / h
    # ~ 1e-16 * 6e3 * 1e2 / 1e-4 ~ 1e-6 (this tree's K has condition number ~6e3; measured error 4e-7).
    h = 1e-4
    fd_q = np.array([(hamiltonian(m, q + h * e, p) - hamiltonian(m, q - h * e, p)) / (2 * h) for e in np.eye(m.D)])
    fd_p = np.array([(hamiltonian(m, q, p + h * e) - hamiltonian(m, q, p - h * e)) / (2 * h) for e in np.eye(m.D)])
    np.testing.assert_allclose(dHq, fd_q, atol=3e-6 * max(np.abs(fd_q).max(), 1.0))
    np.testing.assert_allclose(dHp, fd_p, atol=3e-6 * max(np.abs(fd_p).max(), 1.0))
    if not any(gravity):   # translation symmetry of a free-floating tree: dH/dx = 0 exactly
        np.testing.assert_allclose(dHq[:3], 0.0, atol=1e-12 * np.abs(dHq).max())


def test_momentum_is_the_spatial_momentum(spacecraft, rng):
    """Total momentum: linear = m_tot * COM velocity (independent check by differentiating the COM)."""
    q, v = rng.uniform(-1, 1, spacecraft.D), rng.normal(size=spacecraft.D)
    P = spatial_momentum(spacecraft, q, v)
    h = 1e-6
    com = lambda qq: (spacecraft.masses @ kinematics(spacecraft, qq).g[:, :3, 3])  # noqa: E731
    np.testing.assert_allclose(P[:3], (com(q + h * v) - com(q - h * v)) / (2 * h), rtol=1e-8)


def test_case_study_conserves_energy_and_momentum_over_10_s():
    sc = spacecraft6dof()
    tr = simulate_full(sc.model, sc.q0, sc.v0, 10.0, sample_dt=0.05)
    T_max = 0.5 * np.max([v @ metric(sc.model, q) @ v for q, v in zip(tr.q[::20], tr.v[::20])])
    S_E = max(abs(tr.energy[0]), T_max)
    S_P = np.sqrt(2 * sc.model.total_mass * T_max)
    np.testing.assert_allclose(tr.momentum[0], sc.params["mu"], atol=1e-12)
    # DOP853 at rtol = atol = 1e-12 over ~10^3 steps: measured ~1e-11
    assert np.abs(tr.energy - tr.energy[0]).max() / S_E <= 1e-10
    assert np.abs(tr.momentum[:, :3] - tr.momentum[0, :3]).max() / S_P <= 1e-10


# --------------------------------------------------------------------------- re-charting and an analytic solution

def test_torque_free_axisymmetric_body_matches_closed_form_through_chart_singularities():
    """An axisymmetric body (I1 = I2 != I3) spins with body rate w = (a sin(Om t), a cos(Om t), w3),
    Om = (I1 - I3) w3 / I1 (Euler's equations).  The run passes the Euler chart's singular set, so the
    integrator must re-centre and still follow the closed form."""
    I1, I3 = 2.0, 3.5
    body = Body("rotor", 1.0, np.diag([I1, I1, I3]), np.eye(4))
    m = MultibodyModel([body], [Joint("free", J.free("YXZ"), -1, 0, np.eye(4))])
    # Body rate (0, a, w3) with I1 a = I3 w3: the body Z axis cones at 45 deg about L, which is 45 deg
    # from world Y, so it passes through world Y: the middle angle of R_Y R_X R_Z reaches 90 deg.
    w3 = 2.0
    a = I3 * w3 / I1
    Om = (I1 - I3) * w3 / I1
    q0 = np.zeros(6)
    _, T = m.joints[0].type.evaluate(q0)
    v0 = np.linalg.solve(T, np.array([0, 0, 0, 0, a, w3]))
    tr = simulate_full(m, q0, v0, 6.0, sample_dt=0.1)
    assert tr.recharts, "the run was meant to cross the chart's singular set"
    for k in range(len(tr.t)):
        _, Tk = m.joints[0].type.evaluate(tr.q[k], {1: tr.centers[k][(0, 1)]} if (0, 1) in tr.centers[k] else None)
        w = Tk[3:] @ tr.v[k]
        t = tr.t[k]
        np.testing.assert_allclose(w, [a * np.sin(Om * t), a * np.cos(Om * t), w3], atol=1e-9)


# --------------------------------------------------------------------------- bad input

def _one_body(mass=1.0, inertia=np.eye(3)):
    return MultibodyModel([Body("b", mass, inertia, np.eye(4))], [Joint("j", J.free(), -1, 0, np.eye(4))])


@pytest.mark.parametrize("mass,inertia,msg", [
    (0.0, np.eye(3), "mass must be positive"),
    (-1.0, np.eye(3), "mass must be positive"),
    (1.0, np.diag([1.0, 1.0, -1.0]), "not positive definite"),
    (1.0, np.diag([1.0, 1.0, 3.0]), "triangle inequality"),
    (1.0, np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]), "not symmetric"),
])
def test_unphysical_bodies_are_refused(mass, inertia, msg):
    with pytest.raises(ValueError, match=f"body 'b'.*{msg}"):
        _one_body(mass, inertia)


def test_a_topology_that_is_not_a_tree_is_refused():
    b = [Body(n, 1.0, np.eye(3), np.eye(4)) for n in ("a", "b")]
    with pytest.raises(ValueError, match="two parent joints"):
        MultibodyModel(b, [Joint("j0", J.revolute(), -1, 0, np.eye(4)), Joint("j1", J.revolute(), -1, 0, np.eye(4))])
    with pytest.raises(ValueError, match="cycle"):
        MultibodyModel(b, [Joint("j0", J.revolute(), 1, 0, np.eye(4)), Joint("j1", J.revolute(), 0, 1, np.eye(4))])


def test_chart_singularity_is_named(spacecraft):
    q = np.zeros(spacecraft.D)
    q[4] = np.pi / 2           # thetaX, the middle angle of the free joint's R_Y R_X R_Z chart
    with pytest.raises(ValueError, match="joint 'J1'.*'thetaX'"):
        legendre_inverse(spacecraft, q, np.ones(spacecraft.D))
