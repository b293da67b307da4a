"""Further symmetries (paper 001 §5.1) and the second reduction (001 §5.2, Thm 5.7).

Detection is checked against what the geometry says (centralisers of Q_1,
the inertia-dependent rotor of 001 (5.42), the AP1 intersection that is larger
than the AP2 algebra) and against finite differences of the kinetic energy
under the action.  The decisive test is the one of the first reduction:
reduce twice, integrate, reconstruct n and then q_1, and compare with the
full-order integration from the same state.  Both sides are DOP853 at
rtol = atol = 1e-12 (redham.reduction.integrate); measured agreement over 5 s is
~1e-11 m and ~1e-10 rad, so issue 3's 1e-8 bounds have two orders of margin.
"""
import numpy as np
import pytest

from redham.harness.metrics import trajectory_errors
from redham.reduction import joints as J
from redham.reduction import lie
from redham.reduction.integrate import simulate_full
from redham.reduction.model import Body, Joint, MultibodyModel, kinematics, kinetic_energy, metric
from redham.reduction.reduced import ReducedSystem, reduce_state
from redham.reduction.second_reduction import (SecondSymmetry, ap1_algebra, ap2_algebra, detect_symmetries,
                                        reduce_twice, right_action_algebra, simulate_twice_reduced)
from redham.scenarios.commuting import disc_cart, elevator_robot, gantry, mast_model, mast_robot
from redham.scenarios.planar import planar_space_robot
from redham.scenarios.spacecraft import spacecraft6dof

DURATION = 5.0            # issue 3: >= 5 s
COM_TOL = 1e-8            # m, issue 3 acceptance
ANGLE_TOL = 1e-8          # rad, issue 3 acceptance
CONSERVATION_TOL = 1e-10  # relative, issue 3 acceptance (DOP853 at 1e-12: measured ~1e-12)
#: float64 round-off of the exact closed forms (~1e3 operations on O(1) numbers)
ROUNDOFF = 1e-11
#: central differences at h = 1e-6: truncation ~h^2 |f'''| ~ 1e-12, round-off ~1e-16 |f| / h ~ 1e-10
FD_H, FD_TOL = 1e-6, 1e-7

E = np.eye(6)
DISC_N = E[[5]].T                          # rotations of the cart about the disc's axis (joint frame)

#: name -> (scenario, second-symmetry joint, N basis or None for the whole joint, (n1, n2), N_theta dim)
CASES = {
    "mast (SE(2) base, N = R)": (mast_robot, "mast_slide", None, (2, 0), 1),
    "elevator (R base, N = SE(2), N_theta = R)": (elevator_robot, "carriage_planar", None, (0, 2), 1),
    "disc-cart (SO(2) base, N = SO(2) in SE(2), gravity)": (disc_cart, "cart_planar", DISC_N, (0, 0), 1),
}


def _rel(x, scale):
    return float(np.max(np.abs(x)) / scale)


# =========================================================================== detection (001 §5.1)

def rotor_model(offset: float = 0.0) -> MultibodyModel:
    """An SE(2) base (gravity normal to the plane) carrying a rotor on a vertical axis and a hinged arm.

    The rotor's COM is on its axis (``offset`` moves it off); its inertia is
    tilted, so only the planar kinetic energy makes the rotor's angle cyclic.
    """
    at = lambda x, y, z: lie.se3(p=(x, y, z))  # noqa: E731
    R = lie.axis_rotation("X", 0.3) @ lie.axis_rotation("Y", -0.2)
    bodies = [Body("base", 20.0, np.diag([1.0, 1.3, 2.0]), at(0, 0, 0)),
              Body("rotor", 2.0, R @ np.diag([0.02, 0.03, 0.04]) @ R.T, lie.se3(R, (0.2 + offset, 0.1, 0.05))),
              Body("arm", 3.0, np.diag([0.05, 0.01, 0.05]), at(-0.2, 0.25, 0.1))]
    joints = [Joint("base_planar", J.planar(), -1, 0, np.eye(4)),
              Joint("rotor_axis", J.revolute((0, 0, 1)), 0, 1, at(0.2, 0.1, 0.0)),
              Joint("arm_hinge", J.revolute((1, 0, 0)), 0, 2, at(-0.2, 0.0, 0.1))]
    return MultibodyModel(bodies, joints, gravity=(0, 0, -9.81), name="rotor-on-planar-base")


def _same_span(a, b):
    if a.shape[1] != b.shape[1]:
        return False
    return np.linalg.matrix_rank(np.column_stack([a, b]), tol=1e-9) == a.shape[1]


#: expected dims per joint name: (AP1, AP2, AP2 with V, 001 Prop 5.6)
EXPECTED = {
    "mast-robot": {"mast_slide": (1, 1, 1, 1), "shoulder": (0, 0, 0, 0), "elbow": (0, 0, 0, 0)},
    "elevator-robot": {"carriage_planar": (3, 3, 3, 3), "shoulder": (0, 0, 0, 0), "elbow": (0, 0, 0, 0)},
    # AP1's intersection of the conjugates of SE(2) by the disc's rotations is all of SE(2),
    # but only the rotation about the disc's axis commutes with Q_1 (AP2 = 001 Prop 5.6 = SO(2))
    "disc-cart": {"cart_planar": (3, 1, 1, 1), "shoulder": (0, 0, 0, 0), "elbow": (0, 0, 0, 0)},
}


@pytest.mark.parametrize("factory", [mast_robot, elevator_robot, disc_cart], ids=lambda f: f.__name__)
def test_detection_on_the_commuting_systems(factory):
    sc = factory()
    found = detect_symmetries(sc.model)
    for jname, dims in EXPECTED[sc.model.name].items():
        row = found[sc.model.joint_index(jname)]
        got = tuple(row[k].dim for k in ("AP1", "AP2", "AP2+V", "001 Prop 5.6"))
        assert got == dims, (jname, got)
        assert all(a.is_subalgebra for a in row.values())
    j = sc.model.joint_index(sc.params["second_symmetry_joint"])
    n_world = found[j]["AP2+V"].basis
    want = {"mast-robot": E[[2]].T,                        # translation along Z (the plane's normal)
            "elevator-robot": E[[0, 1, 5]].T,              # SE(2) of the XY plane at the carriage's height
            "disc-cart": lie.Ad(sc.model.joints[j].pose) @ DISC_N}[sc.model.name]
    assert _same_span(n_world, want)
    assert found[j]["AP2+V"].name == {"mast-robot": "R", "elevator-robot": "SE(2)", "disc-cart": "SO(2)"}[sc.model.name]
    SecondSymmetry(sc.model, j, found[j]["AP2+V"].in_joint_frame(sc.model))   # the detected N is usable as is


@pytest.mark.parametrize("factory", [planar_space_robot, spacecraft6dof], ids=lambda f: f.__name__)
def test_a_generic_system_has_no_extra_symmetry(factory):
    """Revolute and spherical arm joints on an SE(2) or SE(3) base: every approach returns {e}."""
    sc = factory()
    found = detect_symmetries(sc.model)
    for i, row in found.items():
        if i == 0:
            assert row["AP1"].dim == sc.model.joints[0].type.dof       # G_1 = Q_1
            continue
        for approach, alg in row.items():
            assert alg.dim == 0 and alg.name == "{e}", (sc.model.joints[i].name, approach)


def test_rotor_symmetry_is_inertia_dependent():
    """001 (5.42) is wider than 001 Prop. 5.6: a rotor with its COM on its axis is cyclic without commuting with SE(2).

    The revolute joint about the plane's normal does not commute with SE(2)
    (AP1 and 001 Prop. 5.6 give {e}); 001 (5.42) finds SO(2) because the rotor's
    subtree has its COM on the axis, and 001 (5.46) finds the same as a right action
    on the extremity.  A millimetre off the axis, both are gone; a micrometre
    off, detection refuses to decide.
    """
    m = rotor_model()
    i = m.joint_index("rotor_axis")
    found = detect_symmetries(m)[i]
    assert (found["AP1"].dim, found["001 Prop 5.6"].dim, found["AP2"].dim, found["AP2+V"].dim,
            found["right 001 (5.46)"].dim) == (0, 0, 1, 1, 1)
    assert found["AP2"].name == "SO(2)"
    off = rotor_model(1e-3)
    assert ap2_algebra(off, i).dim == 0 and right_action_algebra(off, i).dim == 0
    with pytest.raises(ValueError, match="nearly symmetric"):
        ap2_algebra(rotor_model(1e-6), i)


def _act_left(model, q, v, i, xi_joint, eps):
    """q_i -> exp(eps xi) q_i (joint frame), keeping every joint's body velocity (the action of 001 (5.42))."""
    sl = model.coords(i)
    jt = model.joints[i].type
    y, T = jt.evaluate(q[sl])
    tau = T @ v[sl]
    th = J.chart_inverse(jt, lie.se3_exp(eps * xi_joint) @ y, guess=q[sl])
    _, T2 = jt.evaluate(th)
    q2, v2 = q.copy(), v.copy()
    q2[sl], v2[sl] = th, np.linalg.lstsq(T2, tau, rcond=None)[0]
    return q2, v2


def test_ap2_against_finite_differences_of_the_kinetic_energy(rng):
    """d/deps T(exp(eps varpi) q_2) vanishes for the detected varpi and not for the rest of se(2) (disc-cart)."""
    sc = disc_cart()
    m, i = sc.model, sc.model.joint_index("cart_planar")
    alg = ap2_algebra(m, i)
    varpi = alg.in_joint_frame(m)[:, 0]
    for _ in range(3):
        q = rng.uniform(-1, 1, m.D)
        v = rng.normal(size=m.D)
        T0 = kinetic_energy(m, q, v)
        d = {}
        for name, xi in [("N", varpi), ("E1", E[0]), ("E2", E[1])]:
            qp, vp = _act_left(m, q, v, i, xi, FD_H)
            qm, vm = _act_left(m, q, v, i, xi, -FD_H)
            d[name] = (kinetic_energy(m, qp, vp) - kinetic_energy(m, qm, vm)) / (2 * FD_H) / T0
        assert abs(d["N"]) < FD_TOL
        assert abs(d["E1"]) > 1e-4 and abs(d["E2"]) > 1e-4


def test_ap1_conjugates_stay_in_the_joint_group(rng):
    """For the AP1 algebra of the cart, X^-1 exp(xi) X is reachable by the cart's joint for every disc angle."""
    sc = disc_cart()
    m, i = sc.model, sc.model.joint_index("cart_planar")
    alg = ap1_algebra(m, i)
    r0 = m.joints[i].pose
    for _ in range(3):
        X = kinematics(m, rng.uniform(-3, 3, m.D)).X[0]
        for xi in alg.basis.T:
            g = lie.se3_inv(X) @ lie.se3_exp(0.7 * xi) @ X                   # world frame at q = 0
            J.chart_inverse(m.joints[i].type, lie.se3_inv(r0) @ g @ r0)     # raises if not in Q_2
    with pytest.raises(ValueError, match="cannot reach"):                   # a shoulder rotation is not
        J.chart_inverse(m.joints[i].type, lie.se3_exp(0.7 * E[3]))


# =========================================================================== the assumptions of 001 §5.2

def _n_field(model, qbar, j, xi):
    """The generator of q_j -> exp(eps xi) q_j on the shape, in chart coordinates (zero off joint j)."""
    k = model.dof_of[0]
    sl = model.coords(j)
    y, T = model.joints[j].type.evaluate(qbar[sl.start - k:sl.stop - k])
    X = np.zeros(len(qbar))
    X[sl.start - k:sl.stop - k] = np.linalg.lstsq(T, lie.Ad_inv(y) @ xi, rcond=None)[0]
    return X


def _gamma(system: ReducedSystem, x, qbar, center):
    tm = system.terms(x, qbar, np.zeros(system.ns), center=center)
    return system.omega_matrix(tm)[:system.n1 + system.ns, :system.n1 + system.ns]


@pytest.mark.parametrize("factory, jname, xi", [(mast_robot, "mast_slide", E[2]),
                                                  (elevator_robot, "carriage_planar", E[5]),
                                                  (elevator_robot, "carriage_planar", E[0])],
                         ids=["mast", "elevator-yaw", "elevator-x"])
def test_E_mu_is_basic(factory, jname, xi, rng):
    """001 §5.2: i_zeta E_mu = 0 and L_zeta E_mu = 0 for the first-reduced 2-form, in the original charts.

    L_X E_ij = X^k d_k E_ij + E_kj d_i X^k + E_ik d_j X^k with both derivatives
    by central differences.  (For the elevator E_mu vanishes identically: a
    translation group's connection is the gradient of the COM height.)
    """
    sc = factory()
    sys1, q1, qbar0, _ = reduce_state(sc.model, sc.q0, sc.v0)
    j, n1, ns = sc.model.joint_index(jname), sys1.n1, sys1.ns
    for _ in range(2):
        x = rng.uniform(-0.3, 0.3, n1)
        qbar = qbar0 + rng.uniform(-0.3, 0.3, ns)
        G = _gamma(sys1, x, qbar, q1)
        scale = max(np.abs(G).max(), 1.0)
        X = np.concatenate([np.zeros(n1), _n_field(sc.model, qbar, j, xi)])
        assert _rel(G.T @ X, scale) <= ROUNDOFF                             # i_zeta E_mu = 0
        z = np.concatenate([x, qbar])
        dG, dX = [], []
        for e in np.eye(n1 + ns):
            zp, zm = z + FD_H * e, z - FD_H * e
            dG.append((_gamma(sys1, zp[:n1], zp[n1:], q1) - _gamma(sys1, zm[:n1], zm[n1:], q1)) / (2 * FD_H))
            dX.append((_n_field(sc.model, zp[n1:], j, xi) - _n_field(sc.model, zm[n1:], j, xi)) / (2 * FD_H))
        dG = np.array(dG)                                                  # dG[k] = d Gamma / d z_k
        dX = np.concatenate([np.zeros((n1 + ns, n1)), np.array(dX)], axis=1)  # dX[i, k] = d X^k / d z_i
        LX = np.einsum("k,kij->ij", X, dG) + dX @ G + G @ dX.T
        assert _rel(LX, scale) <= FD_TOL                                   # L_zeta E_mu = 0


@pytest.mark.parametrize("factory, jname, xi", [(mast_robot, "mast_slide", E[2]),
                                                  (elevator_robot, "carriage_planar", E[5]),
                                                  (disc_cart, "cart_planar", E[5])],
                         ids=["mast", "elevator", "disc"])
def test_first_reduced_hamiltonian_is_N_invariant(factory, jname, xi, rng):
    """H~(q~_1, n q_j, pbar') = H~(q~_1, q_j, pbar) with pbar' the cotangent lift (left-trivialised momentum kept)."""
    sc = factory()
    sys1, q1, qbar0, pbar0 = reduce_state(sc.model, sc.q0, sc.v0)
    j, k = sc.model.joint_index(jname), sys1.k
    sl = slice(sc.model.start[j] - k, sc.model.start[j] - k + sc.model.dof_of[j])
    jt = sc.model.joints[j].type
    for _ in range(2):
        x = rng.uniform(-0.3, 0.3, sys1.n1)
        qbar = qbar0 + rng.uniform(-0.3, 0.3, sys1.ns)
        pbar = pbar0 + rng.normal(size=sys1.ns)
        y, T = jt.evaluate(qbar[sl])
        th = J.chart_inverse(jt, lie.se3_exp(rng.uniform(0.3, 1.0) * xi) @ y, guess=qbar[sl])
        _, T2 = jt.evaluate(th)
        qbar2, pbar2 = qbar.copy(), pbar.copy()
        qbar2[sl] = th
        pbar2[sl] = T2.T @ np.linalg.lstsq(T.T, pbar[sl], rcond=None)[0]
        H1 = sys1.terms(x, qbar, pbar, center=q1).H
        H2 = sys1.terms(x, qbar2, pbar2, center=q1).H
        assert abs(H2 - H1) <= ROUNDOFF * abs(H1)


def test_non_basic_E_mu_is_refused():
    """At mu != 0 the disc-cart's E_mu is not basic (the cart's spin carries position-dependent angular
    momentum), and neither is the rotor's; the second reduction of 001 §5.2 refuses both."""
    sc = disc_cart(mu=2.0)
    with pytest.raises(ValueError, match="not basic"):
        reduce_twice(sc.model, sc.q0, sc.v0, "cart_planar", DISC_N)
    m = rotor_model()
    q0, v0 = np.array([0.1, 0.2, 0.3, 0.4, 0.5]), np.array([0.3, -0.2, 0.5, 2.0, 0.7])
    with pytest.raises(ValueError, match="not basic"):
        reduce_twice(m, q0, v0, "rotor_axis")


def test_a_joint_without_the_symmetry_is_refused():
    sc = planar_space_robot()
    with pytest.raises(ValueError, match="not a symmetry of K and V"):
        SecondSymmetry(sc.model, "joint1")
    with pytest.raises(ValueError, match="not a subgroup of joint"):
        SecondSymmetry(disc_cart().model, "cart_planar", E[[3]].T)


# =========================================================================== the twice-reduced objects

def _random_point(system, state, rng):
    return (rng.uniform(-0.3, 0.3, system.n1), rng.uniform(-0.3, 0.3, system.n2),
            state["r"] + rng.uniform(-0.3, 0.3, system.nh), state["p"] + rng.normal(size=system.nh))


@pytest.mark.parametrize("name", sorted(CASES))
def test_twice_reduced_hamiltonian_is_the_first_at_the_section(name, rng):
    """H^(q~_1, q~_2, r, p^) = H~(q~_1, (n = e, r), pbar) with pbar_N = m2, pbar_r = p^ + A~^T m2, and the
    velocities agree: eta' and r' are the first-reduced shape velocities, xi_b the same base velocity."""
    factory, jname, nb, _, _ = CASES[name]
    sc = factory()
    system, state = reduce_twice(sc.model, sc.q0, sc.v0, jname, nb)
    for _ in range(2):
        qt1, qt2, r, p = _random_point(system, state, rng)
        tm = system.terms(qt1, qt2, r, p, center1=state["q1"], center2=state["n"])
        pbar = np.zeros(system.ns)
        pbar[system.idxJ], pbar[system.idxH] = tm.m2, p + tm.At.T @ tm.m2
        tm1 = system.sys1.terms(qt1, system.shape_vector(r), pbar, center=state["q1"])
        assert abs(tm.H - tm1.H) <= ROUNDOFF * abs(tm1.H)
        np.testing.assert_allclose(tm1.w[system.idxJ], tm.eta_dot, atol=ROUNDOFF * np.abs(tm1.w).max())
        np.testing.assert_allclose(tm1.w[system.idxH], tm.w, atol=ROUNDOFF * np.abs(tm1.w).max())
        np.testing.assert_allclose(tm1.xi_b, tm.xi_b, atol=ROUNDOFF * np.abs(tm1.xi_b).max())
        if system.n1:
            np.testing.assert_allclose(tm1.qt1_dot, tm.qt1_dot, atol=ROUNDOFF * np.abs(tm.qt1_dot).max())


@pytest.mark.parametrize("name", sorted(CASES))
def test_twice_reduced_vector_field_is_omega_inverse_of_the_gradient(name, rng):
    """The equations are [Omega^]^-1 dH^, with dH^ by central differences of H^ 001 (5.47).

    This checks the exact gradient of H^ and the assembly of the equations; the
    2-form itself (shared by both sides here) is checked by the next test.
    """
    factory, jname, nb, _, _ = CASES[name]
    sc = factory()
    system, state = reduce_twice(sc.model, sc.q0, sc.v0, jname, nb)
    n1, n2, nh = system.n1, system.n2, system.nh
    z = np.concatenate(_random_point(system, state, rng))
    c = dict(center1=state["q1"], center2=state["n"])
    Hf = lambda zz: system.terms(zz[:n1], zz[n1:n1 + n2], zz[n1 + n2:n1 + n2 + nh], zz[n1 + n2 + nh:], **c).H  # noqa
    h = 1e-5   # central differences: truncation ~1e-10 |d3H|, round-off ~1e-16 |H| / h
    grad = np.array([(Hf(z + h * e) - Hf(z - h * e)) / (2 * h) for e in np.eye(len(z))])
    tm = system.terms(z[:n1], z[n1:n1 + n2], z[n1 + n2:n1 + n2 + nh], z[n1 + n2 + nh:], **c)
    ours = np.concatenate([tm.qt1_dot, tm.qt2_dot, tm.w, tm.p_dot])
    zdot = np.linalg.solve(system.omega_matrix(tm), grad)
    np.testing.assert_allclose(ours, zdot, atol=FD_TOL * np.abs(ours).max())


def test_E_theta_is_the_exterior_derivative_of_the_pulled_back_connection(rng):
    """E_theta (closed form 001 (5.37) with Kbar) = d(sigma2* alpha_theta), a_k = <m2, Z2^b dq~_2 + A~ dr>, by differences.

    Checked on the elevator, where N = SE(2) and the KKS block G22 is non-trivial.
    """
    sc = elevator_robot()
    system, state = reduce_twice(sc.model, sc.q0, sc.v0, "carriage_planar")
    n2, nh = system.n2, system.nh
    qt2, r = rng.uniform(-0.3, 0.3, n2), state["r"] + rng.uniform(-0.3, 0.3, nh)

    def a(zz):
        tm = system.terms(np.zeros(0), zz[:n2], zz[n2:], state["p"], center2=state["n"])
        _, zb2, _ = system._section2(zz[:n2], state["n"])
        return np.concatenate([tm.m2 @ zb2, tm.m2 @ tm.At])

    z = np.concatenate([qt2, r])
    Jac = np.array([(a(z + FD_H * e) - a(z - FD_H * e)) / (2 * FD_H) for e in np.eye(len(z))]).T
    Gamma = Jac.T - Jac                                                      # d a_j/dz_i - d a_i/dz_j
    tm = system.terms(np.zeros(0), qt2, r, state["p"], center2=state["n"])
    Grr1 = system.sys1.terms(np.zeros(0), system.shape_vector(r), np.zeros(system.ns)).Gss[
        np.ix_(system.idxH, system.idxH)]
    closed = np.block([[tm.G22, tm.G2r], [-tm.G2r.T, tm.Grr - Grr1]])
    np.testing.assert_allclose(closed, Gamma, atol=FD_TOL * np.abs(closed).max())
    assert np.abs(tm.G22).max() > 1e-3                                       # the KKS block is really there


def test_second_isotropy():
    """N_theta: the elevator's theta has a linear part, so N_theta = R along it (001 Table 2's SE(2) row);
    the abelian N of the mast and the disc are their own isotropy."""
    sc = elevator_robot()
    system, _ = reduce_twice(sc.model, sc.q0, sc.v0, "carriage_planar")
    iso = system.sym.bN @ system.iso2
    assert iso.shape[1] == 1 and np.allclose(iso[3:], 0)                   # a translation...
    lin = system.theta[:2]                                                  # ... along theta's linear part
    assert abs(iso[0, 0] * lin[1] - iso[1, 0] * lin[0]) <= 1e-12 * np.linalg.norm(lin)
    for factory, jname, nb in [(mast_robot, "mast_slide", None), (disc_cart, "cart_planar", DISC_N)]:
        s = factory()
        assert reduce_twice(s.model, s.q0, s.v0, jname, nb)[0].n2 == 0


# =========================================================================== the decisive test

@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    factory, jname, nb, dims, iso_dim = CASES[request.param]
    sc = factory()
    full = simulate_full(sc.model, sc.q0, sc.v0, DURATION, sample_dt=0.05)
    red, system, extra = simulate_twice_reduced(sc.model, sc.q0, sc.v0, DURATION, jname, nb, sample_dt=0.05)
    return request.param, sc, full, red, system, extra, dims, iso_dim


def test_twice_reduced_reconstruction_equals_full_order(case):
    name, sc, full, red, system, extra, dims, iso_dim = case
    com_err, ang_err = trajectory_errors(red.com, red.quat, full.com, full.quat)
    print(f"{name}: max COM error {com_err.max():.3e} m, max orientation error {ang_err.max():.3e} rad, "
          f"(n1, n2, nh) = {(system.n1, system.n2, system.nh)}, recharts {red.recharts}")
    assert (system.n1, system.n2) == dims and system.iso2.shape[1] == iso_dim
    assert com_err.max() <= COM_TOL
    assert ang_err.max() <= ANGLE_TOL


def test_twice_reduced_hamiltonian_and_both_momenta_are_conserved(case):
    name, sc, full, red, system, extra, dims, iso_dim = case
    model = sc.model
    T_max = 0.5 * max(v @ metric(model, q, c) @ v for q, v, c in zip(full.q, full.v, full.centers))
    S_E = max(abs(full.energy[0]), T_max)
    S_P = np.sqrt(2 * model.total_mass * T_max)
    size = max(1.0, np.abs(kinematics(model, sc.q0).g[:, :3, 3]).max())
    H = extra["H_hat"]
    dH = np.abs(H - H[0]).max() / S_E
    dmu = np.abs(extra["mu"] - system.mu).max() / (S_P * size)             # angular parts carry a length
    dth = np.abs(extra["theta_full"] - system.theta).max() / (S_P * size)
    print(f"{name}: H^ drift {dH:.2e}, mu drift {dmu:.2e}, theta drift {dth:.2e} (relative)")
    assert dH <= CONSERVATION_TOL
    np.testing.assert_allclose(H[0], full.energy[0], rtol=1e-12)           # the same Hamiltonian value
    assert np.abs(red.energy - H[0]).max() / S_E <= CONSERVATION_TOL      # H of the reconstructed state
    assert dmu <= CONSERVATION_TOL
    assert dth <= CONSERVATION_TOL
    assert extra["h_outside_G_mu"].max() <= 1e-9 and extra["h_outside_N_theta"].max() <= 1e-9


def test_shape_euler_chart_is_recentred():
    """A spherical wrist in the twice-reduced shape: its chart is re-centred at the same instants as in full order.

    The mast robot with its elbow replaced by a spherical joint, spun fast enough to
    reach |cos(thetaY)| = 0.3 twice within 1 s (measured: at 0.12 s and 0.57 s).
    """
    base = mast_model()
    joints = list(base.joints)
    joints[3] = Joint("wrist", J.spherical("XYZ"), 2, 3, joints[3].pose)
    m = MultibodyModel(list(base.bodies), joints, gravity=(0, 0, 0), name="mast-wrist")
    sc = mast_robot()
    q0 = np.concatenate([sc.q0[:5], [0.3, 1.0, -0.4]])
    v0 = np.concatenate([sc.v0[:5], [2.0, 2.5, -1.5]])
    full = simulate_full(m, q0, v0, 1.0, sample_dt=0.05)
    red, system, extra = simulate_twice_reduced(m, q0, v0, 1.0, "mast_slide", sample_dt=0.05)
    assert [r[1:] for r in red.recharts] == [("wrist", "wrist.thetaY")] * 2 == [r[1:] for r in full.recharts]
    com_err, ang_err = trajectory_errors(red.com, red.quat, full.com, full.quat)
    assert com_err.max() <= COM_TOL and ang_err.max() <= ANGLE_TOL
    H = extra["H_hat"]
    assert np.abs(H - H[0]).max() / abs(H[0]) <= CONSERVATION_TOL


def test_gantry_momentum_maps_differ_by_the_constant_shift():
    """Basic E_mu with non-horizontal generators: theta(full) = theta(first-reduced) + Ad*_{n^-1} (A^T m)_N.

    For the gantry A zeta = m_sub / m_tot along the rail, so the rail component of the
    trolley's momentum is shifted by mu m_sub / m_tot; both are conserved and the
    reconstruction (1 s, the pendulum makes longer runs costly) matches full order.
    """
    sc = gantry()
    full = simulate_full(sc.model, sc.q0, sc.v0, 1.0, sample_dt=0.05)
    red, system, extra = simulate_twice_reduced(sc.model, sc.q0, sc.v0, 1.0, "trolley_xy", sample_dt=0.05)
    com_err, ang_err = trajectory_errors(red.com, red.quat, full.com, full.quat)
    assert com_err.max() <= COM_TOL and ang_err.max() <= ANGLE_TOL
    m_sub = sc.model.masses[1:].sum()
    rail = np.argmax(np.abs(system.sym.bN[0]))                              # the N generator along X
    shift = np.zeros(2)
    shift[rail] = system.mu[0] * m_sub / sc.model.total_mass * np.sign(system.sym.bN[0, rail])
    np.testing.assert_allclose(extra["theta_full"], np.tile(system.theta + shift, (len(red.t), 1)),
                               atol=CONSERVATION_TOL * np.abs(system.theta + shift).max())
    assert abs(shift[rail]) > 1.0                                           # the shift is not negligible


def test_paper_K_tilde_and_Kbar_agree_on_a_basic_N():
    """001 §5.2's locked inertia uses K~ (the metric of Q/G_mu); the amended H^ needs Kbar.  Where E_mu is basic
    they agree on N even when the N generators carry G-momentum: on an SE(2) x R base with a vertical
    mast, A zeta != 0 (the momentum maps differ) but lies in g_mu, so K~_NN = Kbar_NN.  And the
    reduction reproduces full order there (1 s: G_mu = R^2, two orbit coordinates)."""
    base = mast_model()
    joints = list(base.joints)
    joints[0] = Joint("base", J.planar_prismatic(), -1, 0, np.eye(4))
    m = MultibodyModel(list(base.bodies), joints, gravity=(0, 0, 0), name="se2xr-mast")
    sc = mast_robot()
    q0 = np.concatenate([sc.q0[:2], [0.02], sc.q0[2:]])
    v0 = np.concatenate([sc.v0[:2], [0.4], sc.v0[2:]])
    system, state = reduce_twice(m, q0, v0, "mast_slide")
    assert system.n1 == 2 and system.sys1.iso.shape[1] == 2
    tm1 = system.sys1.terms(np.zeros(2), state["qbar2"], state["pbar2"], center=state["q1"])
    Kt = system.sys1.reduced_metric(np.zeros(2), state["qbar2"], center=state["q1"])
    iJ = system.idxJ
    assert np.abs(tm1.A[:, iJ]).max() > 0.1                                 # generators carry G-momentum
    np.testing.assert_allclose(Kt[np.ix_(2 + iJ, 2 + iJ)], tm1.Kbar[np.ix_(iJ, iJ)], rtol=ROUNDOFF)
    full = simulate_full(m, q0, v0, 1.0, sample_dt=0.05)
    red, _, extra = simulate_twice_reduced(m, q0, v0, 1.0, "mast_slide", sample_dt=0.05)
    com_err, ang_err = trajectory_errors(red.com, red.quat, full.com, full.quat)
    assert com_err.max() <= COM_TOL and ang_err.max() <= ANGLE_TOL
    assert abs(extra["theta_full"][0, 0] - system.theta[0]) > 1.0           # the constant shift <mu, A zeta>
    assert np.abs(extra["theta_full"] - extra["theta_full"][0]).max() <= CONSERVATION_TOL * abs(system.theta[0])
