"""The evaluation fast paths against the general definitions they replace, to round-off.

* ``lie.FixedTwists``: closed-form exponentials of fixed generators against ``lie.se3_exp``, and
  their transport ``Ad_{g^-1} xi`` against ``vee(g^-1 xi^ g)``;
* ``JointType.evaluate`` (suffix products, batched transport) against a product of
  ``lie.se3_exp`` with the tangent map by matrix inverses, for every registered joint type,
  with and without centres;
* the model's ``joint_values`` (no chart evaluation for one-coordinate joints, shared
  exponentials) against ``JointType.evaluate`` joint by joint;
* the kinematics' spatial twists and pseudo-inertia route to ``I_s`` against their definitions,
  the momentum Jacobian against the polarised gradient, and the constant-table kernels of
  ``lie`` against the formulas.
"""
import numpy as np
import pytest
from conftest import ALL_JOINT_TYPES, random_inertia, random_pose, random_tree

from redham.reduction import joints as J, lie
from redham.reduction.compiled import compiled_kernel
from redham.reduction.integrate import compiled_hamilton_rhs
from redham.reduction.model import (Body, Joint, MultibodyModel, _gradient_factors, hamilton_rhs, joint_values,
                                    kinematics, kinetic_gradient, kinetic_gradient_bilinear, link_poses, metric,
                             metric_from_kinematics, momentum_jacobian, potential, spatial_momentum)
from redham.reduction.reduced import reduce_state
from redham.scenarios.spacecraft import spacecraft6dof

TYPES = sorted(J.JOINT_TYPES)
# float64 round-off through a few 4x4 products and trig evaluations of O(1) arguments
ROUNDOFF = 1e-13
# the same through a tree of chained products, adjoints and inertias (as tests/test_model.py)
TREE_ROUNDOFF = 1e-12
# angles on both sides of lie.SMALL_ANGLE, down to zero and up to several turns
SCALES = [0.0, 1e-12, 1e-8, 1e-4, 0.05, 0.0999999, 0.1000001, 0.5, 1.0, 3.0, 10.0]


@pytest.fixture(params=TYPES)
def jtype(request):
    return J.joint_type(request.param)


def reference_chart(jt: J.JointType, theta, centers=None):
    """``y = c_1 exp(theta_1 xi_1) ...`` by se3_exp and ``T[:, l] = vee(P_l^-1 xi_l^ P_l)`` by matrix inverses."""
    seq, at = [], []
    l = 0
    for k, f in enumerate(jt.factors):
        if centers and k in centers:
            seq.append(centers[k])
        for row in f.basis:
            at.append(len(seq))
            seq.append(lie.se3_exp(theta[l] * row))
            l += 1
    y = np.eye(4)
    for g in seq:
        y = y @ g
    T = np.zeros((6, jt.dof))
    for l, (pos, row) in enumerate(zip(at, jt.basis)):
        P = np.eye(4)
        for g in seq[pos + 1:]:
            P = P @ g
        T[:, l] = lie.vee6(np.linalg.inv(P) @ lie.hat6(row) @ P)
    return y, T


def factor_centres(jt: J.JointType, rng) -> dict:
    """A centre for every factor: an element of that factor's own subgroup."""
    out = {}
    for k, f in enumerate(jt.factors):
        c = np.eye(4)
        for row in f.basis:
            c = c @ lie.se3_exp(rng.uniform(-2, 2) * row)
        out[k] = c
    return out


def test_closed_form_exponentials_equal_se3_exp_for_every_joint_type(jtype, rng):
    for scale in SCALES:
        th = rng.normal(size=jtype.dof) * scale
        np.testing.assert_allclose(jtype.generators.exp(th), lie.se3_exp(th[:, None] * jtype.basis),
                                   rtol=0, atol=ROUNDOFF * max(1.0, scale), err_msg=f"{jtype.name}, scale {scale}")


def test_closed_form_exponentials_of_general_twists(rng):
    """Off-axis rotations, screws of any pitch, non-unit rotation rates, pure translations."""
    xi = rng.normal(size=(40, 6))
    xi[:10, 3:] = 0.0                                                  # translations
    xi[10:20, :3] = rng.normal(size=(10, 1)) * xi[10:20, 3:]           # screws along their own axis
    xi[20:30, 3:] *= 1e-3                                              # slow rotations about far axes
    gens = lie.FixedTwists(xi)
    for scale in SCALES:
        t = rng.normal(size=len(xi)) * scale
        ref = lie.se3_exp(t[:, None] * xi)
        np.testing.assert_allclose(gens.exp(t), ref, rtol=0, atol=ROUNDOFF * max(1.0, np.abs(ref).max()),
                                   err_msg=f"scale {scale}")


def test_transport_equals_conjugation(rng):
    xi = rng.normal(size=(30, 6))
    xi[:5, 3:] = 0.0
    g = lie.se3_exp(rng.normal(size=(30, 6)) * 2)
    want = lie.vee6(np.linalg.inv(g) @ lie.hat6(xi) @ g)
    np.testing.assert_allclose(lie.FixedTwists(xi).Ad_inv(g), want, rtol=0, atol=ROUNDOFF)
    np.testing.assert_allclose(lie.Ad_inv_apply(g, xi), want, rtol=0, atol=ROUNDOFF)


def test_evaluate_equals_the_product_of_exponentials(jtype, rng):
    for spread in (1e-9, 0.3, 1.5):
        th = rng.uniform(-1, 1, jtype.dof) * spread
        y, T = jtype.evaluate(th)
        y_ref, T_ref = reference_chart(jtype, th)
        np.testing.assert_allclose(y, y_ref, rtol=0, atol=ROUNDOFF, err_msg=jtype.name)
        np.testing.assert_allclose(T, T_ref, rtol=0, atol=ROUNDOFF, err_msg=jtype.name)


def test_evaluate_with_centres_equals_the_product_of_exponentials(jtype, rng):
    th = rng.uniform(-1.2, 1.2, jtype.dof)
    centres = factor_centres(jtype, rng)
    for chosen in [centres] + [{k: c} for k, c in centres.items()]:
        y, T = jtype.evaluate(th, chosen)
        y_ref, T_ref = reference_chart(jtype, th, chosen)
        np.testing.assert_allclose(y, y_ref, rtol=0, atol=ROUNDOFF, err_msg=f"{jtype.name} centres {list(chosen)}")
        np.testing.assert_allclose(T, T_ref, rtol=0, atol=ROUNDOFF, err_msg=f"{jtype.name} centres {list(chosen)}")


def test_evaluate_accepts_the_exponentials_it_would_compute(jtype, rng):
    th = rng.uniform(-1, 1, jtype.dof)
    exps = lie.se3_exp(th[:, None] * jtype.basis)
    y, T = jtype.evaluate(th, exps=exps)
    y0, T0 = jtype.evaluate(th)
    np.testing.assert_allclose(y, y0, rtol=0, atol=ROUNDOFF)
    np.testing.assert_allclose(T, T0, rtol=0, atol=ROUNDOFF)


@pytest.fixture
def tree(rng):
    """Every joint type once (fixed joints included) below a free base, with gravity."""
    return random_tree(rng, ALL_JOINT_TYPES + ["fixed", "revolute", "fixed"], gravity=(0.3, -0.2, -9.81))


def tree_centres(model: MultibodyModel, rng) -> dict:
    """Centres on every singular factor, and on the factor of one one-coordinate joint."""
    out = {}
    for i, j in enumerate(model.joints):
        for k, _, _ in j.type.singular_coordinates:
            out[(i, k)] = factor_centres(j.type, rng)[k]
    one = next(i for i, j in enumerate(model.joints) if j.type.dof == 1)
    out[(one, 0)] = factor_centres(model.joints[one].type, rng)[0]
    return out


def test_joint_values_equal_evaluate_joint_by_joint(tree, rng):
    q = rng.uniform(-1, 1, tree.D)
    for centres in ({}, tree_centres(tree, rng)):
        ys, Ts = joint_values(tree, q, centres)
        for i, j in enumerate(tree.joints):
            c = {k: v for (jj, k), v in centres.items() if jj == i}
            y, T = j.type.evaluate(q[tree.coords(i)], c or None)
            y_ref, T_ref = reference_chart(j.type, q[tree.coords(i)], c)
            np.testing.assert_allclose(ys[i], y, rtol=0, atol=ROUNDOFF, err_msg=j.name)
            np.testing.assert_allclose(Ts[i], T, rtol=0, atol=ROUNDOFF, err_msg=j.name)
            np.testing.assert_allclose(ys[i], y_ref, rtol=0, atol=ROUNDOFF, err_msg=j.name)
            np.testing.assert_allclose(Ts[i], T_ref, rtol=0, atol=ROUNDOFF, err_msg=j.name)


def test_kinematics_equal_their_definitions(tree, rng):
    """X_i = q_1 ... q_i along the path, S = Ad_{X_i r_i0} T^Y, I_s = Ad_{F^-1}^T h Ad_{F^-1}."""
    q = rng.uniform(-1, 1, tree.D)
    centres = tree_centres(tree, rng)
    kin = kinematics(tree, q, centres)
    ys, Ts = joint_values(tree, q, centres)
    X = []
    for i, j in enumerate(tree.joints):
        qi = j.pose @ ys[i] @ np.linalg.inv(j.pose)
        X.append(qi if j.parent < 0 else X[j.parent] @ qi)
    for i, j in enumerate(tree.joints):
        np.testing.assert_allclose(kin.X[i], X[i], rtol=0, atol=TREE_ROUNDOFF, err_msg=j.name)
        F = X[i] @ tree.r_cm[i]
        np.testing.assert_allclose(kin.g[i], F, rtol=0, atol=TREE_ROUNDOFF, err_msg=j.name)
        A = np.linalg.inv(lie.Ad(F))
        I_ref = A.T @ tree.bodies[i].spatial_metric() @ A
        np.testing.assert_allclose(kin.I_s[i], I_ref, rtol=0, atol=TREE_ROUNDOFF * np.abs(I_ref).max(), err_msg=j.name)
        sl = tree.coords(i)
        np.testing.assert_allclose(kin.S[:, sl], lie.Ad(X[i] @ j.pose) @ Ts[i], rtol=0, atol=TREE_ROUNDOFF)
        np.testing.assert_allclose(kin.T[:, sl], lie.Ad(j.pose) @ Ts[i], rtol=0, atol=TREE_ROUNDOFF)


def test_momentum_jacobian_is_the_polarised_gradient(tree, rng):
    q = rng.uniform(-1, 1, tree.D)
    kin = kinematics(tree, q)
    X, Y = rng.normal(size=(tree.D, 3)), rng.normal(size=(tree.D, 3))
    Pi, B = _gradient_factors(tree, kin, np.concatenate([X, Y], axis=1))
    polarised = (np.einsum("ain,ani->an", Pi[:, :, :3], B[:, 3:]) + np.einsum("ain,ani->an", Pi[:, :, 3:], B[:, :3]))
    scale = np.abs(polarised).max()
    G = np.stack([momentum_jacobian(tree, kin, x) @ y for x, y in zip(X.T, Y.T)], axis=1)
    np.testing.assert_allclose(G, polarised, rtol=0, atol=TREE_ROUNDOFF * scale)
    np.testing.assert_allclose(kinetic_gradient_bilinear(tree, kin, X, Y), polarised,
                               rtol=0, atol=TREE_ROUNDOFF * scale)
    # the side with fewer distinct columns is the one differentiated; either gives the same
    Xr = np.repeat(X[:, :1], 5, axis=1)
    Yr = rng.normal(size=(tree.D, 5))
    np.testing.assert_allclose(kinetic_gradient_bilinear(tree, kin, Xr, Yr),
                               kinetic_gradient_bilinear(tree, kin, Yr, Xr), rtol=0, atol=TREE_ROUNDOFF * scale)
    v = X[:, 0]
    np.testing.assert_allclose(kinetic_gradient_bilinear(tree, kin, v[:, None], v[:, None])[:, 0],
                               2 * kinetic_gradient(tree, kin, v), rtol=0, atol=TREE_ROUNDOFF * scale)


def test_table_kernels_equal_their_formulas(rng):
    a, b = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    np.testing.assert_allclose(lie.cross(a, b), np.cross(a, b), rtol=0, atol=ROUNDOFF)
    x, y, z = a[0]
    np.testing.assert_array_equal(lie.hat3(a)[0], [[0, -z, y], [z, 0, -x], [-y, x, 0]])   # exact entries
    xi, eta = rng.normal(size=(7, 6)), rng.normal(size=(7, 6))
    np.testing.assert_allclose(lie.bracket(xi, eta), (lie.ad(xi) @ eta[:, :, None])[:, :, 0], rtol=0, atol=ROUNDOFF)
    np.testing.assert_allclose(lie.coad_bracket(xi, eta), (np.swapaxes(lie.ad(xi), 1, 2) @ eta[:, :, None])[:, :, 0],
                               rtol=0, atol=ROUNDOFF)
    g = lie.se3_exp(rng.normal(size=(7, 6)))
    R, p = g[:, :3, :3], g[:, :3, 3]
    Ad = np.zeros((7, 6, 6))
    Ad[:, :3, :3] = Ad[:, 3:, 3:] = R
    Ad[:, :3, 3:] = lie.hat3(p) @ R
    np.testing.assert_allclose(lie.Ad(g), Ad, rtol=0, atol=ROUNDOFF)
    np.testing.assert_allclose(lie.Ad_inv(g), np.linalg.inv(Ad), rtol=0, atol=ROUNDOFF)


def test_quaternions_of_rotations_near_half_turns(rng):
    """Every pivot of Shepperd's method is taken: angles near 0 and pi about random and principal axes."""
    axes = np.concatenate([np.eye(3), rng.normal(size=(30, 3))])
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    for angle in (0.0, 1e-9, 1.0, np.pi - 1e-6, np.pi):
        R = lie.so3_exp(axes * angle)
        q = lie.rotation_to_quaternion(R)
        assert np.all(q[:, 0] >= 0)
        np.testing.assert_allclose(lie.quaternion_to_rotation(q), R, rtol=0, atol=ROUNDOFF)


def test_a_single_free_body_has_an_empty_shape(rng):
    """D = 6 and no shape: the reduced system solves empty systems (LAPACK refuses them)."""
    from redham.reduction.reduced import reduce_state

    body = Body("b", 2.0, random_inertia(rng), random_pose(rng))
    model = MultibodyModel([body], [Joint("j", J.free(), -1, 0, random_pose(rng))])
    q, v = rng.uniform(-1, 1, 6), rng.normal(size=6)
    qdot, _ = hamilton_rhs(model, q, metric(model, q) @ v)
    np.testing.assert_allclose(qdot, v, rtol=1e-12)
    sys_, q1, qbar, pbar = reduce_state(model, q, v)
    tm = sys_.terms(np.zeros(sys_.n1), qbar, pbar, None, q1)
    assert tm.w.shape == (0,) and tm.pbar_dot.shape == (0,) and np.all(np.isfinite(tm.xi_b))


# The compiled kernels (reduction/compiled.py) against the numpy forms they implement.  Both sum
# the same products in different orders (round-off of a few 4x4 and 6x6 products, 1e-13); what
# comes out of a solve carries the backward-stable solve's bound on top, eps x the condition
# number of the matrices solved with (measured: 1.5e-13 at cond(K) = 7e3 on the random trees).
COMPILED_ROUNDOFF = 1e-13
EPS = np.finfo(float).eps


def _relative(x, ref) -> float:
    return float(np.abs(np.asarray(x) - ref).max() / max(np.abs(ref).max(), 1e-300))


def test_compiled_hamilton_rhs_equals_the_numpy_form(tree, rng):
    for centres in ({}, tree_centres(tree, rng)):
        q, p, tau = rng.uniform(-1, 1, tree.D), rng.normal(size=tree.D), rng.normal(size=tree.D)
        tol = COMPILED_ROUNDOFF + EPS * np.linalg.cond(metric(tree, q, centres))
        for force in (None, tau):
            v, pdot = compiled_hamilton_rhs(tree, q, p, centres, force)
            v_ref, pdot_ref = hamilton_rhs(tree, q, p, centres, force)
            assert _relative(v, v_ref) <= tol
            assert _relative(pdot, pdot_ref) <= tol


def test_compiled_hamilton_rhs_refuses_a_singular_chart_by_name():
    m = MultibodyModel([Body("b", 1.0, np.diag([1.0, 2.0, 3.0]), np.eye(4))],
                       [Joint("j", J.free("YXZ"), -1, 0, np.eye(4))])
    q = np.zeros(6)
    q[4] = np.pi / 2                          # the middle Euler angle: the chart loses rank
    with pytest.raises(ValueError, match="chart singular"):
        compiled_hamilton_rhs(m, q, np.ones(6))


@pytest.mark.parametrize("which", ["spacecraft", "tree"])
def test_compiled_reduced_terms_equal_the_numpy_form(which, rng):
    if which == "spacecraft":
        sc = spacecraft6dof()
        model, q0, v0 = sc.model, sc.q0, sc.v0
    else:
        model = random_tree(rng, ["revolute", "spherical", "prismatic", "universal"])
        q0, v0 = rng.uniform(-0.5, 0.5, model.D), rng.normal(size=model.D)
    system, q1, qbar, pbar = reduce_state(model, q0, v0)
    centres = {(i, k): factor_centres(j.type, rng)[k] for i, j in enumerate(model.joints) if i
               for k, _, _ in j.type.singular_coordinates}
    for c in ({}, centres):
        qt1 = rng.uniform(-0.3, 0.3, system.n1)
        fast = system.terms(qt1, qbar, pbar, c, q1)
        ref = system.terms(qt1, qbar, pbar, c, q1, compiled=False)
        for name in ("K11", "K1s", "m", "G11"):              # no solve on the way
            assert _relative(getattr(fast, name), getattr(ref, name)) <= COMPILED_ROUNDOFF, name
        # after the solves with K11, Kbar (w) and Gamma_11 (q~_1')
        tol = COMPILED_ROUNDOFF + EPS * np.linalg.cond(ref.K11) * np.linalg.cond(ref.Kbar) * np.linalg.cond(ref.G11)
        for name in ("H", "A", "Kbar", "nu", "w", "dH1", "dHs", "G1s", "Gss", "xi_b", "qt1_dot", "pbar_dot"):
            assert _relative(getattr(fast, name), getattr(ref, name)) <= tol, name


@pytest.mark.parametrize("angle", [0.0, 1e-9, 0.0999999, 0.1000001, 0.7, 3.0])
def test_compiled_reconstruction_rate_equals_the_numpy_form(angle, rng):
    """``b^+ Theta(-b zeta)^-1 b xi`` on both sides of lie.SMALL_ANGLE, for a free and a planar first joint."""
    for jt in (J.free("YXZ"), J.planar()):
        b = lie.Ad(random_pose(rng)) @ jt.basis.T
        bpinv = np.linalg.pinv(b)
        axis = rng.normal(size=3)
        zeta = bpinv @ np.concatenate([rng.normal(size=3), angle * axis / np.linalg.norm(axis)])
        xi = rng.normal(size=b.shape[1])
        ref = bpinv @ lie.se3_left_jacobian_inv(-(b @ zeta)) @ (b @ xi)
        fast = compiled_kernel("reconstruction_rate")(zeta, xi, b, bpinv, lie.SMALL_ANGLE)
        assert _relative(fast, ref) <= COMPILED_ROUNDOFF


def test_compiled_state_outputs_equal_the_numpy_forms(tree, rng):
    """Velocities, COMs, link poses, energy and momentum of a state, from momenta and from velocities."""
    for centres in ({}, tree_centres(tree, rng)):
        q, v = rng.uniform(-1, 1, tree.D), rng.normal(size=tree.D)
        K = metric(tree, q, centres)
        p = K @ v
        kin = kinematics(tree, q, centres)
        energy = 0.5 * v @ K @ v + potential(tree, q, centres, kin=kin)
        for x, momenta in ((p, True), (v, False)):
            vv, com, link, E, mom = tree.compiled.outputs(q, x, momenta, centres)
            tol = COMPILED_ROUNDOFF + (EPS * np.linalg.cond(K) if momenta else 0.0)   # v from a solve
            assert _relative(vv, v) <= tol
            assert _relative(com, kin.g[:, :3, 3]) <= COMPILED_ROUNDOFF
            assert _relative(link, link_poses(tree, kin)) <= COMPILED_ROUNDOFF
            assert abs(E - energy) <= tol * max(abs(energy), 0.5 * v @ K @ v)
            assert _relative(mom, spatial_momentum(tree, q, v, centres, kin=kin)) <= tol


def test_compiled_outputs_place_the_first_joint_as_the_reduced_reference_does(rng):
    sc = spacecraft6dof()
    system, q1, qbar, pbar = reduce_state(sc.model, sc.q0, sc.v0)
    v = rng.normal(size=sc.model.D)
    r0 = sc.model.joints[0].pose
    kin = system.shape_kinematics(qbar, None, q1)
    _, com, link, E, mom = sc.model.compiled.outputs(np.concatenate([np.zeros(system.k), qbar]), v, False, None,
                                                     (lie.se3_inv(r0) @ q1 @ r0, system.T1))
    K = metric_from_kinematics(sc.model, kin)
    assert _relative(com, kin.g[:, :3, 3]) <= COMPILED_ROUNDOFF
    assert _relative(link, link_poses(sc.model, kin)) <= COMPILED_ROUNDOFF
    assert abs(E - 0.5 * v @ K @ v) <= COMPILED_ROUNDOFF * 0.5 * v @ K @ v      # zero gravity
    assert _relative(mom, spatial_momentum(sc.model, None, v, kin=kin)) <= COMPILED_ROUNDOFF


# --------------------------------------------------------------------------- the engines' Euler decoding

def _euler_charts():
    """Every registered Euler factor (canonical axis sequences: closed form, then Newton) and one with
    rotated axes (no closed form: Newton from the guess alone)."""
    from types import SimpleNamespace

    from redham.engines.charts import EulerChart, is_euler_factor
    out = [EulerChart(f) for n in TYPES for f in J.joint_type(n).factors if is_euler_factor(f)]
    Q = lie.so3_exp(np.array([0.3, -0.5, 0.2]))
    out.append(EulerChart(SimpleNamespace(basis=np.hstack([np.zeros((3, 3)), np.eye(3) @ Q.T]), name="SO(3)")))
    assert out[-1].order is None and all(c.order for c in out[:-1])
    return out


@pytest.mark.parametrize("chart", _euler_charts(), ids=lambda c: c.order or "rotated-axes")
def test_euler_decode_inverts_the_chart_and_keeps_the_branch(chart):
    """``EulerChart.decode`` (the compiled ``euler_inverse``) against the chart's own forward map
    (``EulerChart.tangent``: R(theta) and T(theta) by Rodrigues in numpy): the angles and the rates
    ``T^-1 omega`` come back from a guess near them, with whole turns added to the guess kept, and,
    for a closed form, from a guess far off on the same branch, and near the singular middle angle."""
    rng = np.random.default_rng(7)
    for k in range(200):
        th = rng.uniform(-np.pi, np.pi, 3)
        th[1] = rng.uniform(-1.5, 1.5) if k % 4 else np.pi / 2 - 10.0 ** -rng.uniform(2, 5)
        thd = rng.normal(size=3)
        R, T = chart.tangent(th)
        turns = 2 * np.pi * rng.integers(-2, 3, 3)
        guess = th + turns + (rng.normal(scale=0.05, size=3) if chart.order or k % 4 else 1e-6)
        got, rate = chart.decode(R, T @ thd, guess)
        # the middle angle's distance from the singularity amplifies round-off in the others and the rates
        cond = 1.0 / abs(np.cos(th[1]))
        np.testing.assert_allclose(got, th + turns, rtol=0, atol=ROUNDOFF * cond)
        np.testing.assert_allclose(rate, thd, rtol=0, atol=ROUNDOFF * cond ** 2 * (1 + np.abs(thd).max()))
        if chart.order:
            far = chart.decode(R, T @ thd, th + turns + rng.uniform(-0.8, 0.8, 3))[0]
            np.testing.assert_allclose(far, th + turns, rtol=0, atol=ROUNDOFF * cond)
