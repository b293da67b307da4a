"""SE(3)/SO(3) kernels against definitions: matrix exponential, finite differences, identities."""
import numpy as np
import pytest
import scipy.linalg

from redham.reduction import lie

# float64 round-off through a few 4x4 products and trig evaluations
ROUNDOFF = 1e-13


@pytest.fixture(params=[0.0, 1e-9, 1e-5, 0.05, 0.0999999, 0.1000001, 1.0, 3.0, np.pi - 1e-7])
def twist(request, rng):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return np.concatenate([rng.normal(size=3), request.param * axis])


def test_hat_vee_inverse(rng):
    w = rng.normal(size=(5, 3))
    np.testing.assert_array_equal(lie.vee3(lie.hat3(w)), w)
    xi = rng.normal(size=(5, 6))
    np.testing.assert_array_equal(lie.vee6(lie.hat6(xi)), xi)
    u = rng.normal(size=3)
    np.testing.assert_allclose(lie.hat3(w[0]) @ u, np.cross(w[0], u), atol=ROUNDOFF)


def test_exp_matches_matrix_exponential(twist):
    np.testing.assert_allclose(lie.se3_exp(twist), scipy.linalg.expm(lie.hat6(twist)), atol=1e-12)


def test_log_inverts_exp(twist):
    g = lie.se3_exp(twist)
    np.testing.assert_allclose(lie.se3_log(g), twist, atol=1e-9 if np.pi - np.linalg.norm(twist[3:]) < 1e-6 else 1e-12)


def test_rotation_angle_resolves_tiny_angles():
    # arccos((tr R - 1)/2) would return 0 below ~1.5e-8; the quaternion form does not.
    for a in [1e-12, 1e-9, 3e-8, 1e-3]:
        R = lie.so3_exp(np.array([0.0, a, 0.0]))
        np.testing.assert_allclose(lie.rotation_angle(R), a, rtol=1e-10)


def test_quaternion_round_trip(rng):
    R = lie.so3_exp(rng.normal(size=(50, 3)) * 2)
    q = lie.rotation_to_quaternion(R)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(lie.quaternion_to_rotation(q), R, atol=ROUNDOFF)


def test_adjoint_identities(rng):
    g, h = lie.se3_exp(rng.normal(size=6)), lie.se3_exp(rng.normal(size=6))
    xi, eta = rng.normal(size=6), rng.normal(size=6)
    # Ad_g xi = vee(g xi^ g^-1)
    np.testing.assert_allclose(lie.Ad(g) @ xi, lie.vee6(g @ lie.hat6(xi) @ lie.se3_inv(g)), atol=ROUNDOFF)
    np.testing.assert_allclose(lie.Ad(g @ h), lie.Ad(g) @ lie.Ad(h), atol=ROUNDOFF)
    np.testing.assert_allclose(lie.Ad_inv(g), np.linalg.inv(lie.Ad(g)), atol=ROUNDOFF)
    # ad_xi eta = [xi, eta] = vee(xi^ eta^ - eta^ xi^)
    comm = lie.vee6(lie.hat6(xi) @ lie.hat6(eta) - lie.hat6(eta) @ lie.hat6(xi))
    np.testing.assert_allclose(lie.ad(xi) @ eta, comm, atol=ROUNDOFF)
    np.testing.assert_allclose(lie.bracket(xi, eta), comm, atol=ROUNDOFF)
    # Ad is a Lie algebra homomorphism
    np.testing.assert_allclose(lie.Ad(g) @ lie.bracket(xi, eta), lie.bracket(lie.Ad(g) @ xi, lie.Ad(g) @ eta),
                               atol=1e-12)


def test_theta_is_right_trivialised_tangent_of_exp(twist, rng):
    """Theta(xi) = int_0^1 Ad_exp(s xi) ds satisfies d exp(xi) exp(xi)^-1 = Theta(xi) dxi (central differences)."""
    h = 1e-6
    g_inv = lie.se3_inv(lie.se3_exp(twist))
    cols = [lie.vee6((lie.se3_exp(twist + h * e) - lie.se3_exp(twist - h * e)) / (2 * h) @ g_inv)
            for e in np.eye(6)]
    # central differences: truncation ~h^2 |xi|^3, round-off ~1e-16/h
    np.testing.assert_allclose(lie.se3_left_jacobian(twist), np.stack(cols, 1), atol=2e-9)
    # and equals the quadrature of its definition
    s = np.linspace(0, 1, 2001)
    quad = np.trapezoid(lie.Ad(lie.se3_exp(s[:, None] * twist)), s, axis=0)
    np.testing.assert_allclose(lie.se3_left_jacobian(twist), quad, atol=1e-6)  # trapezoid error ~ 1/n^2


def test_theta_inverse(twist):
    np.testing.assert_allclose(lie.se3_left_jacobian_inv(twist) @ lie.se3_left_jacobian(twist), np.eye(6), atol=1e-11)
    np.testing.assert_allclose(lie.so3_left_jacobian_inv(twist[3:]) @ lie.so3_left_jacobian(twist[3:]), np.eye(3),
                               atol=1e-12)


def test_small_angle_branch_is_continuous(rng):
    """Both sides of SMALL_ANGLE agree to round-off (the series and the closed form)."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    rho = rng.normal(size=3)
    lo, hi = (lie.SMALL_ANGLE * (1 - 1e-9)), (lie.SMALL_ANGLE * (1 + 1e-9))
    for f in (lie.se3_left_jacobian, lie.se3_left_jacobian_inv, lie.se3_exp):
        a, b = f(np.concatenate([rho, lo * axis])), f(np.concatenate([rho, hi * axis]))
        np.testing.assert_allclose(a, b, atol=1e-12)
