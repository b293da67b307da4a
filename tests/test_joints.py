"""Every registered joint type: subgroup closure of its factors, tangent map vs its chart, chart inverse."""
import numpy as np
import pytest

from redham.reduction import joints as J
from redham.reduction import lie

TYPES = sorted(J.JOINT_TYPES)


@pytest.fixture(params=TYPES)
def jtype(request):
    return J.joint_type(request.param)


def test_factor_algebras_are_closed(jtype):
    for f in jtype.factors:
        assert J.algebra_is_closed(f.basis), f"{jtype.name}: factor {f.name} is not a subalgebra"
        assert np.linalg.matrix_rank(f.basis) == f.dim


def test_products_that_are_not_subgroups_are_detected():
    assert not J.universal().is_subgroup          # SO(2) x SO(2) about perpendicular axes
    assert J.free().is_subgroup and J.planar().is_subgroup and J.helical_planar().is_subgroup
    assert not J.algebra_is_closed(np.stack([J.E[3], J.E[4]]))   # so(3) minus a generator


def test_tangent_map_matches_chart_differences(jtype, rng):
    """T[:, l] = vee(y^-1 dy/dtheta_l), by central differences (truncation ~h^2, round-off ~1e-16/h)."""
    h = 1e-6
    for _ in range(5):
        th = rng.uniform(-1.2, 1.2, jtype.dof)
        y, T = jtype.evaluate(th)
        yinv = lie.se3_inv(y)
        for l in range(jtype.dof):
            e = np.zeros(jtype.dof)
            e[l] = h
            fd = lie.vee6(yinv @ (jtype.evaluate(th + e)[0] - jtype.evaluate(th - e)[0]) / (2 * h))
            np.testing.assert_allclose(T[:, l], fd, atol=1e-8, err_msg=f"{jtype.name} column {l}")


def test_tangent_map_derivative_is_maurer_cartan(jtype, rng):
    """dT_l/dtheta_m = [T_l, T_m] for m > l and 0 otherwise (used by the model's exact gradient)."""
    h = 1e-6
    th = rng.uniform(-1.0, 1.0, jtype.dof)
    _, T = jtype.evaluate(th)
    for m in range(jtype.dof):
        e = np.zeros(jtype.dof)
        e[m] = h
        dT = (jtype.evaluate(th + e)[1] - jtype.evaluate(th - e)[1]) / (2 * h)
        for l in range(jtype.dof):
            want = lie.bracket(T[:, l], T[:, m]) if m > l else np.zeros(6)
            np.testing.assert_allclose(dT[:, l], want, atol=1e-8)


def test_centres_leave_the_tangent_map_of_their_factor_unchanged(rng):
    jt = J.free("YXZ")
    th = rng.uniform(-1, 1, 6)
    c = {1: lie.se3(R=lie.so3_exp(rng.normal(size=3)))}
    y0, T0 = jt.evaluate(th)
    y1, T1 = jt.evaluate(th, c)
    np.testing.assert_allclose(T1[:, 3:], T0[:, 3:], atol=1e-14)
    np.testing.assert_allclose(y1[:3, :3], c[1][:3, :3] @ y0[:3, :3], atol=1e-14)


def test_chart_inverse(jtype, rng):
    for _ in range(10):
        th = rng.uniform(-1.4, 1.4, jtype.dof)
        y, _ = jtype.evaluate(th)
        th2 = J.chart_inverse(jtype, y)
        np.testing.assert_allclose(jtype.evaluate(th2)[0], y, atol=1e-11)


@pytest.mark.parametrize("order", ["XYZ", "YXZ", "ZYX", "ZXY", "XZY", "YZX"])
def test_euler_angles_closed_form(order, rng):
    ang = rng.uniform(-1.4, 1.4, 3)
    R = lie.axis_rotation(order[0], ang[0]) @ lie.axis_rotation(order[1], ang[1]) @ lie.axis_rotation(order[2], ang[2])
    np.testing.assert_allclose(J.euler_angles(R, order), ang, atol=1e-12)


def test_euler_chart_quality_is_cosine_of_middle_angle(rng):
    jt = J.spherical("XYZ")
    th = np.array([0.3, 1.2, -0.4])
    _, T = jt.evaluate(th)
    W = T[3:]
    np.testing.assert_allclose(np.sqrt(np.linalg.det(W.T @ W)), abs(np.cos(th[1])), atol=1e-14)
    assert jt.chart_quality(th) == {0: pytest.approx(abs(np.cos(1.2)))}


def test_unknown_joint_type_names_the_known_ones():
    with pytest.raises(ValueError, match="unknown joint type 'screwy'.*revolute"):
        J.joint_type("screwy")


def test_zero_axis_is_refused():
    with pytest.raises(ValueError, match="zero length"):
        J.revolute((0, 0, 0))
