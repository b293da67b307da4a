"""Chaplygin reduction (paper 002 §2.2, Theorem 2) and the constrained reference 002 (3.14) on the 002 §7 rover.

The printed pieces of 002 §7 are asserted where they agree with our derivation
(the distribution's spanning fields, A^_1, the single Upsilon dpsi1 ^ dpsi2
term, V, the joint elements, the reduced Legendre blocks); where the print
is damaged the test asserts the derivation and says what the print lost.
The decisive test: reduce, integrate 002 (2.11), reconstruct 002 (3.19) and compare
with 002 (3.14) integrated in full order from the same state.  Both are DOP853
at rtol = atol = 1e-12; their measured disagreement over 5 s is ~1e-12 m.
"""
import numpy as np
import pytest

from redham.harness.metrics import trajectory_errors
from redham.reduction import lie
from redham.reduction.chaplygin import ChaplyginSystem, simulate_chaplygin
from redham.reduction.constrained import (ConstraintForms, constrained_rhs, simulate_constrained, velocity_gradients)
from redham.reduction.model import (MultibodyModel, body_twists, kinematics, kinetic_energy, legendre, metric,
                             potential)
from redham.scenarios import get_scenario
from redham.scenarios.rover import (PARAMS, PHI1, PHI2, PHI3, PSI1, PSI2, THETA, paper_connection, paper_output,
                             paper_potential, rover_constraints, rover_model, rover_outputs, rover_state)

b, c = PARAMS["b"], PARAMS["c"]
l0, l1, l2, l3, l4 = (PARAMS[k] for k in ("l0", "l1", "l2", "l3", "l4"))
# float64 round-off through O(N) chained 4x4 products, 6x6 adjoints and 3x3 inverses
ROUNDOFF = 1e-12
# central differences at h = 1e-6: truncation ~h^2 |f'''| ~ 1e-12 |f|, round-off ~1e-16 |f| / h = 1e-10 |f|;
# applied relative to the largest entry compared (or 1), with a 1000x margin
FD_H, FD_TOL = 1e-6, 1e-7


def fd_tol(x) -> float:
    return FD_TOL * max(1.0, float(np.abs(x).max()))
DURATION = 5.0              # issue 6: over 5 s with the arm moving
COM_TOL = 1e-8              # m, issue 6 acceptance (measured 1.1e-12: both runs DOP853 at 1e-12)
ANGLE_TOL = 1e-8            # rad, same origin (measured 1.2e-11)
ENERGY_TOL = 1e-10          # relative to S_E (docs/design.md), issue 6 acceptance (measured ~3e-12 in both runs)
VIOLATION_TOL = 1e-9        # max_a |omega_a(qdot)|, issue 6 acceptance (measured ~4e-13 full, ~4e-16 reduced)


@pytest.fixture(scope="module")
def rover():
    model, C = rover_model(), rover_constraints()
    return model, C, ChaplyginSystem(model, C)


def random_q(rng):
    return rng.uniform(-1.5, 1.5, 8)


def joint_elements(model, q):
    kin = kinematics(model, q)
    return kin, [kin.X[i] if j.parent < 0 else lie.se3_inv(kin.X[j.parent]) @ kin.X[i]
                 for i, j in enumerate(model.joints)]


def fd(f, x, h=FD_H):
    """Central differences of f (array-valued) along each coordinate of x; last axis = coordinate."""
    cols = []
    for e in np.eye(len(x)):
        cols.append((np.asarray(f(x + h * e)) - np.asarray(f(x - h * e))) / (2 * h))
    return np.stack(cols, axis=-1)


# --------------------------------------------------------------------------- the 002 §7 model as printed

def test_joint_elements_and_com_frames_are_the_printed_ones(rover, rng):
    """q_1, q_2, q_4, q_5, q_6 and r_cm,i of 002 §7, and F(q) = (q1 r_cm1, q1 q2 r_cm2, ..., q1 q4 q5 q6 r_cm6).

    The print of q_4 lost its third row [0 0 1 0]; the first print of Q_1^0
    lost its translation column (the later Q_1 has it); both asserted here.
    """
    model, _, _ = rover
    a = l0 + l1
    for _ in range(3):
        q = random_q(rng)
        x, y, th, p1, p2, f1, f2, f3 = q
        kin, Q = joint_elements(model, q)
        Rz = lambda t: lie.axis_rotation("Z", t)  # noqa: E731
        Ry = lambda t: lie.axis_rotation("Y", t)  # noqa: E731
        Rx = lambda t: lie.axis_rotation("X", t)  # noqa: E731
        np.testing.assert_allclose(Q[0], lie.se3(Rz(th), [x, y, 0]), rtol=0, atol=ROUNDOFF, err_msg="q_1")
        np.testing.assert_allclose(Q[1], lie.se3(Ry(p1), [0, 0, 0]), rtol=0, atol=ROUNDOFF, err_msg="q_2")
        np.testing.assert_allclose(Q[2], lie.se3(Ry(p2), [0, 0, 0]), rtol=0, atol=ROUNDOFF, err_msg="q_3")
        np.testing.assert_allclose(Q[3], lie.se3(Rz(f1), [2 * a * np.sin(f1 / 2) ** 2, -a * np.sin(f1), 0]), rtol=0,
                                   atol=ROUNDOFF, err_msg="q_4")
        np.testing.assert_allclose(Q[4], lie.se3(Rx(f2), [0, 2 * l2 * np.sin(f2 / 2) ** 2, -l2 * np.sin(f2)]), rtol=0,
                                   atol=ROUNDOFF, err_msg="q_5")
        np.testing.assert_allclose(Q[5],
                                   lie.se3(Rx(f3), [0, 2 * (l2 + l3) * np.sin(f3 / 2) ** 2, -(l2 + l3) * np.sin(f3)]),
                                   rtol=0, atol=ROUNDOFF, err_msg="q_6")
        r = [lie.se3(p=p) for p in [(l0, 0, 0), (0, c, 0), (0, -c, 0), (a, l2 / 2, 0), (a, l2 + l3 / 2, 0),
                                     (a, l2 + l3 + l4, 0)]]
        np.testing.assert_allclose(model.r_cm, np.stack(r), rtol=0, atol=0, err_msg="r_cm,i")
        F = [Q[0] @ r[0], Q[0] @ Q[1] @ r[1], Q[0] @ Q[2] @ r[2], Q[0] @ Q[3] @ r[3], Q[0] @ Q[3] @ Q[4] @ r[4],
             Q[0] @ Q[3] @ Q[4] @ Q[5] @ r[5]]
        np.testing.assert_allclose(kin.g, np.stack(F), rtol=0, atol=ROUNDOFF, err_msg="F(q)")


def test_left_trivialised_tangents_are_the_printed_ones(rover, rng):
    """T_{q_i}(L_{q_i^-1} o iota_i) of 002 §7.

    Printed T_{q_1} is [[cos, -sin, 0, 0, 0], [sin, cos, 0, 0, 0], [0 0 0 0 0]]^T:
    rows lost an entry and the third column lost its 1 (the yaw rate is a
    body rotation about Z, E6).  T_{q_2}, T_{q_3} are printed with five
    entries; the later print T_{e_2} iota_2 = [0 0 0 0 1 0]^T is the right one.
    """
    model, _, _ = rover
    q = random_q(rng)
    th = q[THETA]
    kin = kinematics(model, q)
    T1 = np.zeros((6, 3))
    T1[:2, 0] = np.cos(th), -np.sin(th)
    T1[:2, 1] = np.sin(th), np.cos(th)
    T1[5, 2] = 1.0
    np.testing.assert_allclose(kin.T[:, :3], T1, rtol=0, atol=ROUNDOFF, err_msg="T_q1")
    want = {PSI1: [0, 0, 0, 0, 1, 0], PSI2: [0, 0, 0, 0, 1, 0], PHI1: [0, -l0 - l1, 0, 0, 0, 1],
            PHI2: [0, 0, -l2, 1, 0, 0], PHI3: [0, 0, -l2 - l3, 1, 0, 0]}
    for a, col in want.items():
        np.testing.assert_allclose(kin.T[:, a], col, rtol=0, atol=ROUNDOFF, err_msg=model.coordinate_names[a])


def test_potential_is_the_printed_V(rover, rng):
    """V = g (l4 m6 sin(phi2 + phi3) + l3 (m5/2 + m6) sin(phi2)): the print agrees with our derivation."""
    model, _, _ = rover
    for _ in range(5):
        q = random_q(rng) * 2
        np.testing.assert_allclose(potential(model, q), paper_potential(q), rtol=0, atol=ROUNDOFF * 10, err_msg="V")


def test_outputs_are_the_printed_forward_kinematics(rover, rng):
    """FK(q) = (x + l0 cos theta, y + l0 sin theta, p_E) against the model's COM frames of B1 and B6."""
    model, _, _ = rover
    for _ in range(5):
        q = random_q(rng)
        p1, p6 = rover_outputs(model, q)
        out = paper_output(q)
        np.testing.assert_allclose(p1, [out[0], out[1], 0.0], rtol=0, atol=ROUNDOFF, err_msg="r_cm,1")
        np.testing.assert_allclose(p6, out[2:], rtol=0, atol=ROUNDOFF, err_msg="r_cm,6")


# --------------------------------------------------------------------------- constraint forms

def test_constraint_forms_are_contact_point_velocities(rover, rng):
    """omega_1 = lateral (Y_1) velocity of either contact point; omega_2, omega_3 = forward (X_1)
    velocity of the contact points of B2 and B3 (their material points at the wheel's bottom, z = -b)."""
    model, C, _ = rover
    for _ in range(3):
        q = random_q(rng)
        kin = kinematics(model, q)
        th = q[THETA]
        X1, Y1 = np.array([np.cos(th), np.sin(th), 0]), np.array([-np.sin(th), np.cos(th), 0])
        Jc = {}
        for name in ("B2", "B3"):
            i = model.body_index(name)
            pc = kin.g[i, :3, 3] - np.array([0, 0, b])
            cols = [body_twists(model, kin, e)[i] for e in np.eye(model.D)]
            Jc[name] = np.stack([tw[:3] + np.cross(tw[3:], pc) for tw in cols], axis=1)   # (3, D)
        W = C.W(q)
        np.testing.assert_allclose(W[0], Y1 @ Jc["B2"], rtol=0, atol=ROUNDOFF, err_msg="omega_1 vs wheel B2")
        np.testing.assert_allclose(W[0], Y1 @ Jc["B3"], rtol=0, atol=ROUNDOFF, err_msg="omega_1 vs wheel B3")
        np.testing.assert_allclose(W[1], X1 @ Jc["B2"], rtol=0, atol=ROUNDOFF, err_msg="omega_2")
        np.testing.assert_allclose(W[2], X1 @ Jc["B3"], rtol=0, atol=ROUNDOFF, err_msg="omega_3")


def test_constraint_derivative_is_exact(rover, rng):
    _, C, _ = rover
    q = random_q(rng)
    np.testing.assert_allclose(C.dW(q), fd(C.W, q), rtol=0, atol=fd_tol(C.W(q)), err_msg="dW/dq")


def test_distribution_is_spanned_by_the_printed_fields(rover, rng):
    """D = span{d/dpsi1 + b/2 (cos d/dx + sin d/dy - 1/c d/dtheta), d/dpsi2 + b/2 (... + 1/c d/dtheta),
    d/dphi1, d/dphi2, d/dphi3}: our horizontal lifts of the shape coordinates are these fields."""
    model, C, sys = rover
    for _ in range(3):
        q = random_q(rng)
        th = q[THETA]
        want = np.zeros((8, 5))
        want[3:, :] = np.eye(5)
        want[:3, 0] = b / 2 * np.cos(th), b / 2 * np.sin(th), -b / (2 * c)
        want[:3, 1] = b / 2 * np.cos(th), b / 2 * np.sin(th), b / (2 * c)
        Dq = sys.distribution(q)
        np.testing.assert_allclose(Dq, want, rtol=0, atol=ROUNDOFF, err_msg="spanning fields of D")
        np.testing.assert_allclose(C.W(q) @ Dq, np.zeros((3, 5)), rtol=0, atol=ROUNDOFF, err_msg="omega(D)")


def test_group_action_is_the_printed_one(rover, rng):
    """Phi^_(x0, y0, theta0)(q) = (x cos th0 - y sin th0 + x0, x sin th0 + y cos th0 + y0, theta + th0, q^);
    D, K and V are invariant under it."""
    model, C, sys = rover
    q = random_q(rng)
    v = sys.distribution(q) @ rng.normal(size=5)
    x0, y0, t0 = 0.7, -0.4, 2.1
    h = lie.se3(lie.axis_rotation("Z", t0), [x0, y0, 0])
    q2, v2 = sys.act(h, q, v)
    x, y, th = q[:3]
    want = np.concatenate([[x * np.cos(t0) - y * np.sin(t0) + x0, x * np.sin(t0) + y * np.cos(t0) + y0, th + t0], q[3:]])
    q2[THETA] = want[THETA] + np.angle(np.exp(1j * (q2[THETA] - want[THETA])))  # same angle mod 2 pi
    np.testing.assert_allclose(q2, want, rtol=0, atol=ROUNDOFF, err_msg="Phi^(q)")
    np.testing.assert_allclose(C.W(q2) @ v2, np.zeros(3), rtol=0, atol=ROUNDOFF, err_msg="T Phi maps D to D")
    np.testing.assert_allclose(kinetic_energy(model, q2, v2), kinetic_energy(model, q, v), rtol=ROUNDOFF,
                               err_msg="K invariant")
    np.testing.assert_allclose(potential(model, q2), potential(model, q), rtol=0, atol=ROUNDOFF, err_msg="V invariant")


# --------------------------------------------------------------------------- the connection

def test_connection_A1_is_the_printed_one(rover, rng):
    """A^_q^ = [A^_1, 0_3x3] with A^_1 = [[-b/2, -b/2], [0, 0], [b/(2c), -b/(2c)]] acting on (psi1', psi2'),
    in the base body velocity coordinates (v_x, v_y, omega) (velocity of C along X_1, Y_1; yaw rate)."""
    model, C, sys = rover
    A1 = paper_connection()
    for _ in range(3):
        q = random_q(rng)
        A = sys.connection(q[3:])
        np.testing.assert_allclose(A, np.hstack([A1, np.zeros((3, 3))]), rtol=0, atol=ROUNDOFF, err_msg="A^")
        # 002 (3.19): the body velocity of B1 at C of any velocity in D is -A^_1 (psi1', psi2')
        v = sys.distribution(q) @ rng.normal(size=5)
        th = q[THETA]
        body = np.array([np.cos(th) * v[0] + np.sin(th) * v[1], -np.sin(th) * v[0] + np.cos(th) * v[1], v[2]])
        np.testing.assert_allclose(body, -A1 @ v[[PSI1, PSI2]], rtol=0, atol=ROUNDOFF, err_msg="002 (3.19)")


def test_principal_connection_is_the_printed_product(rover, rng):
    """A_q = Ad_g T_g L_g^-1 [id | A^] as printed (Ad_g = [[cos, -sin, y], [sin, cos, -x], [0, 0, 1]]);
    it annihilates D, is the identity on the generators, and is a combination of the omega_a
    (the identity Ad_g [T L_g^-1, A^] = sum omega_a E^_a after 002 (2.9)).  The print shows the 3x3
    zero block of A^_q^ as a single column."""
    model, C, sys = rover
    q = random_q(rng)
    x, y, th = q[:3]
    co, s = np.cos(th), np.sin(th)
    Adg = np.array([[co, -s, y], [s, co, -x], [0, 0, 1]])
    TL = np.array([[co, s, 0], [-s, co, 0], [0, 0, 1]])
    want = Adg @ np.hstack([TL, paper_connection(), np.zeros((3, 3))])
    Aq = sys.principal_connection(q)
    np.testing.assert_allclose(Aq, want, rtol=0, atol=ROUNDOFF, err_msg="A_q")
    np.testing.assert_allclose(Aq @ sys.distribution(q), np.zeros((3, 5)), rtol=0, atol=ROUNDOFF, err_msg="A_q(D)")
    np.testing.assert_allclose(Aq @ sys.generators(q), np.eye(3), rtol=0, atol=ROUNDOFF, err_msg="A_q(xi_Q)")
    W = C.W(q)
    np.testing.assert_allclose(Aq - Aq @ np.linalg.pinv(W) @ W, np.zeros((3, 8)), rtol=0, atol=ROUNDOFF,
                               err_msg="A_q in span(omega)")


# --------------------------------------------------------------------------- reduced Legendre map, 2-form

def _blocks(model, qhat):
    """Joint blocks of FL_q at (e_1, q^) in model coordinates: 1 = (x, y, theta), 2 = psi1, 3 = psi2, 4..6 arm."""
    K = metric(model, np.concatenate([np.zeros(3), qhat]))
    sl = {1: slice(0, 3), 2: slice(3, 4), 3: slice(4, 5), 4: slice(5, 6), 5: slice(6, 7), 6: slice(7, 8)}
    return lambda i, j: K[sl[i], sl[j]]


def test_reduced_legendre_map_is_the_printed_block_formula(rover, rng):
    """002 §7: K^_11 = A1^T K11 A1 - A1^T [K21; K31]^T - [K21; K31] A1 + [[K22, K23], [K32, K33]],
    K^_1j = -A1^T K_1(j+2) + [K_2(j+2); K_3(j+2)], and the arm block K^_ij = K_(i+2)(j+2)
    (printed "K^_ij = K_ij", an index slip: K_22 would be a wheel's block).  Also FL^ is the
    metric on horizontal lifts at any g (G-invariance)."""
    model, _, sys = rover
    A1 = paper_connection()
    qhat = random_q(rng)[3:]
    K = _blocks(model, qhat)
    K_w1 = np.vstack([K(2, 1), K(3, 1)])                               # [K21; K31] (2 x 3)
    Khat11 = A1.T @ K(1, 1) @ A1 - A1.T @ K_w1.T - K_w1 @ A1 + np.block([[K(2, 2), K(2, 3)], [K(3, 2), K(3, 3)]])
    Khat1j = np.hstack([-A1.T @ K(1, j + 2) + np.vstack([K(2, j + 2), K(3, j + 2)]) for j in (2, 3, 4)])
    Khat_arm = np.block([[K(i + 2, j + 2) for j in (2, 3, 4)] for i in (2, 3, 4)])
    want = np.block([[Khat11, Khat1j], [Khat1j.T, Khat_arm]])
    FL = sys.legendre(qhat)
    np.testing.assert_allclose(FL, want, rtol=0, atol=ROUNDOFF, err_msg="FL^")
    q = np.concatenate([rng.normal(size=3), qhat])
    w = rng.normal(size=5)
    np.testing.assert_allclose(0.5 * w @ FL @ w, kinetic_energy(model, q, sys.distribution(q) @ w), rtol=ROUNDOFF,
                               err_msg="1/2 w^T FL^ w = T(hl_q w)")


def test_upsilon_is_the_single_printed_term(rover, rng):
    """Omega^ = -dp^ ^ dq^ - Upsilon dpsi1 ^ dpsi2 with Upsilon = F . (0, b^2/(2c), 0) and
    F = p^T FL^-1 [-A1^T K11 + [K21; K31]; K41; K51; K61]; [Omega^]^-1 has the printed block form."""
    model, _, sys = rover
    for _ in range(3):
        qhat, phat = random_q(rng)[3:], rng.normal(size=5)
        tm = sys.terms(qhat, phat)
        K = _blocks(model, qhat)
        A1 = paper_connection()
        M = np.vstack([-A1.T @ K(1, 1) + np.vstack([K(2, 1), K(3, 1)]), K(4, 1), K(5, 1), K(6, 1)])
        F = phat @ np.linalg.solve(sys.legendre(qhat), M)
        np.testing.assert_allclose(tm.F, F, rtol=0, atol=ROUNDOFF, err_msg="F (body momentum)")
        U = np.zeros((5, 5))
        U[0, 1] = F @ np.array([0.0, b**2 / (2 * c), 0.0])
        U[1, 0] = -U[0, 1]
        assert abs(U[0, 1]) > 1e-3                                   # the test is not vacuous
        np.testing.assert_allclose(tm.Upsilon, U, rtol=0, atol=ROUNDOFF, err_msg="Upsilon")
        Oi = sys.omega_inverse(qhat, phat)
        want = np.block([[np.zeros((5, 5)), np.eye(5)], [-np.eye(5), U]])
        np.testing.assert_allclose(Oi, want, rtol=0, atol=ROUNDOFF, err_msg="[Omega^]^-1 of 002 §7")
        np.testing.assert_allclose(Oi @ sys.omega_matrix(qhat, phat), np.eye(10), rtol=0, atol=ROUNDOFF,
                                   err_msg="[Omega^]^-1 [Omega^]")


def test_reduced_vector_field_is_omega_inverse_of_dH(rover, rng):
    """002 (2.11) with dH^ by central differences of H^ 002 (2.10): (q^', p^') = [Omega^]^-1 (dH^/dq^, dH^/dp^)."""
    model, _, sys = rover
    qhat, phat = random_q(rng)[3:], rng.normal(size=5)
    z = np.concatenate([qhat, phat])
    grad = fd(lambda zz: sys.hamiltonian(zz[:5], zz[5:]), z)
    tm = sys.terms(qhat, phat)
    tol = fd_tol(grad)
    np.testing.assert_allclose(tm.dH, grad[:5], rtol=0, atol=tol, err_msg="dH^/dq^")
    np.testing.assert_allclose(tm.qdot, grad[5:], rtol=0, atol=tol, err_msg="dH^/dp^")
    np.testing.assert_allclose(np.concatenate([tm.qdot, tm.pdot]), sys.omega_inverse(qhat, phat) @ grad, rtol=0,
                               atol=tol * 10, err_msg="002 (2.11)")


# --------------------------------------------------------------------------- G = R^2: a shape-dependent connection

def _caster_rover():
    """The rover without omega_3 (wheel B3 slips freely) reduced by G = R^2 (translations): the shape
    includes theta, A^ depends on it, so this exercises dA^/dq^ (constant for the full rover)."""
    model, C = rover_model(), rover_constraints()
    C2 = ConstraintForms(lambda q: C.W(q)[:2], lambda q: C.dW(q)[:2], C.names[:2])
    q0, _ = rover_state()
    shape_rates = np.array([0.4, 3.0, -1.0, 0.8, -0.6, 1.0])          # theta', psi1', psi2', arm
    W = C2.W(q0)
    vG = -np.linalg.solve(W[:, :2], W[:, 2:] @ shape_rates)
    return model, C2, q0, np.concatenate([vG, shape_rates])


def test_connection_derivative_and_instantaneous_equations_match_full_order(rover, rng):
    """At random states in D, the reduced p^' equals d/dt (FL^ q^') of the full-order 002 (3.14) motion
    (d FL^/dt by central differences along q^'), for the rover (G = SE(2)) and the caster (G = R^2)."""
    model, C, sys = rover
    cm, C2, _, _ = _caster_rover()
    sys2 = ChaplyginSystem(cm, C2, group_dim=2)
    qh = random_q(rng)[2:]
    A, dA = sys2.connection(qh, derivative=True)
    np.testing.assert_allclose(dA, fd(sys2.connection, qh), rtol=0, atol=fd_tol(A), err_msg="dA^/dq^")
    assert np.abs(dA).max() > 0.1                                    # shape-dependent: the test is not vacuous
    for s, mdl, CC in ((sys, model, C), (sys2, cm, C2)):
        k = s.k
        q = np.concatenate([rng.normal(size=3)[:k], random_q(rng)[k:]])
        qd_hat = rng.normal(size=s.n)
        v = s.distribution(q) @ qd_hat
        p = legendre(mdl, q, v)
        _, pdot, _ = constrained_rhs(mdl, CC, q, p)
        kin = kinematics(mdl, q)
        qdd = np.linalg.solve(metric(mdl, q), pdot - velocity_gradients(mdl, kin, v)[1])
        phat = s.legendre(q[k:]) @ qd_hat
        dFL = fd(lambda x: s.legendre(x), q[k:]) @ qd_hat               # (n, n): d FL^ / dt
        want = dFL @ qd_hat + s.legendre(q[k:]) @ qdd[k:]
        np.testing.assert_allclose(s.terms(q[k:], phat).pdot, want, rtol=0, atol=fd_tol(want) * 10,
                                   err_msg=f"p^' (k = {k})")


# --------------------------------------------------------------------------- the decisive test

@pytest.fixture(scope="module")
def runs():
    sc = get_scenario("rover")
    C = rover_constraints()
    full = simulate_constrained(sc.model, C, sc.q0, sc.v0, sc.duration, sample_dt=0.05)
    red, sys, extra = simulate_chaplygin(sc.model, C, sc.q0, sc.v0, sc.duration, sample_dt=0.05)
    return sc, full, red, extra


def test_rover_scenario_is_registered_and_consistent(runs):
    sc, full, red, _ = runs
    assert sc.duration == DURATION
    np.testing.assert_allclose(rover_constraints().violation(sc.q0, sc.v0), np.zeros(3), rtol=0, atol=ROUNDOFF,
                               err_msg="omega(v0)")
    assert np.ptp(full.q[:, PHI2]) > 0.5 and np.ptp(full.q[:, PHI3]) > 0.5     # the arm moves
    assert np.ptp(full.q[:, THETA]) > 0.3 and np.ptp(full.q[:, 0]) > 0.1       # and the rover turns and drives


def test_chaplygin_reconstruction_equals_constrained_full_order(runs):
    sc, full, red, _ = runs
    com_err, ang_err = trajectory_errors(red.com, red.quat, full.com, full.quat)
    print(f"rover over {sc.duration} s: max COM error {com_err.max():.3e} m, "
          f"max orientation error {ang_err.max():.3e} rad")
    assert com_err.max() <= COM_TOL
    assert ang_err.max() <= ANGLE_TOL


def test_energy_is_conserved_and_constraints_hold(runs):
    sc, full, red, extra = runs
    T = np.array([kinetic_energy(sc.model, q, v) for q, v in zip(full.q, full.v)])
    S_E = max(abs(full.energy[0]), T.max())
    drifts = {"full H": np.abs(full.energy - full.energy[0]).max() / S_E,
              "reconstructed H": np.abs(red.energy - red.energy[0]).max() / S_E,
              "reduced H^": np.abs(extra["H_reduced"] - extra["H_reduced"][0]).max() / S_E}
    print({k: f"{v:.3e}" for k, v in drifts.items()},
          f"violation full {full.violation_max:.3e}, reduced {red.violation_max:.3e}")
    for name, d in drifts.items():
        assert d <= ENERGY_TOL, name
    np.testing.assert_allclose(extra["H_reduced"][0], full.energy[0], rtol=ROUNDOFF, err_msg="H^ = H on FL(D)")
    assert full.violation_max <= VIOLATION_TOL
    assert red.violation_max <= VIOLATION_TOL


def test_with_inputs_and_with_G_R2_reduced_equals_full_order():
    """Generalised forces (wheels, arm, and a push along the base: tau^ = hl^T tau) on the rover, and the
    caster rover reduced by R^2, each over 1 s: COMs agree to the same bound."""
    sc = get_scenario("rover")
    C = rover_constraints()

    def tau(t, q, v):
        out = np.zeros(8)
        out[[0, 3, 4, 5, 6, 7]] = [2.0 * np.cos(t), 0.3 * np.sin(3 * t), -0.2, 0.5 * np.cos(2 * t), 1.0, -0.4 * v[7]]
        return out

    cases = [(sc.model, C, sc.q0, sc.v0, tau, None)] + [(*_caster_rover(), None, 2)]
    for model, CC, q0, v0, tq, k in cases:
        full = simulate_constrained(model, CC, q0, v0, 1.0, sample_dt=0.1, tau=tq)
        red, _, _ = simulate_chaplygin(model, CC, q0, v0, 1.0, sample_dt=0.1, tau=tq, group_dim=k)
        com_err, _ = trajectory_errors(red.com, red.quat, full.com, full.quat)
        print(f"k = {k}, inputs {tq is not None}: max COM error {com_err.max():.3e} m, "
              f"violation {full.violation_max:.3e} / {red.violation_max:.3e}")
        assert com_err.max() <= COM_TOL
        assert full.violation_max <= VIOLATION_TOL and red.violation_max <= VIOLATION_TOL


# --------------------------------------------------------------------------- refusals

def _forms(rows):
    """Constraint forms from row functions of q (each returning a length-8 row), derivatives by hand."""
    C = rover_constraints()
    return ConstraintForms(lambda q: np.stack([r(q, C) for r, _ in rows]),
                           lambda q: np.stack([d(q, C) for _, d in rows]))


ROW = {
    "omega_1": (lambda q, C: C.W(q)[0], lambda q, C: C.dW(q)[0]),
    "omega_2": (lambda q, C: C.W(q)[1], lambda q, C: C.dW(q)[1]),
    "omega_3": (lambda q, C: C.W(q)[2], lambda q, C: C.dW(q)[2]),
    "dphi1": (lambda q, C: np.eye(8)[PHI1], lambda q, C: np.zeros((8, 8))),
    "dy": (lambda q, C: np.eye(8)[1], lambda q, C: np.zeros((8, 8))),
}


@pytest.mark.parametrize("rows, message", [
    (["omega_2", "omega_3", "dphi1"], r"\(2\.8\) fails.*do not determine the group velocities"),
    (["omega_2", "omega_3"], r"as many constraint forms as dim G: got 2 forms for dim G = 3.*cannot determine"),
    (["dy", "omega_2", "omega_3"], r"not invariant under G"),
    (["omega_1", "omega_2", "omega_2"], r"not linearly independent"),
])
def test_failing_chaplygin_assumptions_are_refused(rows, message):
    with pytest.raises(ValueError, match=message):
        ChaplyginSystem(rover_model(), _forms([ROW[r] for r in rows]))


def test_gravity_breaking_the_symmetry_and_bad_initial_velocity_are_refused():
    m = rover_model()
    tilted = MultibodyModel(list(m.bodies), list(m.joints), gravity=(0.0, 1.0, -9.81))
    with pytest.raises(ValueError, match="breaks the symmetry"):
        ChaplyginSystem(tilted, rover_constraints())
    q0, v0 = rover_state()
    v_bad = v0.copy()
    v_bad[1] += 0.01                                                 # lateral slip
    with pytest.raises(ValueError, match="violates the constraints"):
        simulate_constrained(m, rover_constraints(), q0, v_bad, 0.1)
    with pytest.raises(ValueError, match="violates the constraints"):
        simulate_chaplygin(m, rover_constraints(), q0, v_bad, 0.1)
