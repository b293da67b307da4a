"""Tests of the output-tracking controller (paper 002 §§3-6) and its closed loops.

Oracles: finite differences for every analytic derivative (error function, Theta, the Jacobians
and their derivative along the flow, d tau / d q_check), the printed block formula of J_q 002 (5.29)
and the rover's printed j_1^0 (002 §7), the reference motion's own input (inverse dynamics), the
full-order closed loop against the reduced one, and the analytic solution of
e'' + K_D e' + K_P e = 0 for the abelian output.

Tolerances (declared once):
* FD_*: central differences with step h have truncation error ~h^2 |f'''| and round-off
  ~eps |f| / h; at h = 1e-5 on O(1)-O(10) quantities both are ~1e-9, so 1e-7 is the bound.
* ROUNDOFF: identities evaluated in float64 on O(1)-O(100) quantities through ~1e3 operations.
* The closed loops run DOP853 at rtol = atol = 1e-10 (redham.harness.closed_loop.CLOSED_LOOP_RTOL);
  conserved combinations then hold to ~1e-10 relative, so 1e-8 is the bound (CONSERVED).
"""
from __future__ import annotations

import numpy as np
import pytest

from redham.reduction import lie
from redham.reduction.control import (Extremity, OutputGroup, TrackingController, actuated, gains_from_roots,
                               inverse_dynamics)
from redham.reduction.control_sim import HolonomicPlant, simulate_tracking, simulate_tracking_full

FD_H = 1e-5
FD_TOL = 1e-7
ROUNDOFF = 1e-11
CONSERVED = 1e-8
I3 = ((1, 0, 0), (0, 1, 0), (0, 0, 1))


@pytest.fixture(scope="module")
def sc_setup():
    from redham.scenarios import tracking as T
    return T.spacecraft_tracking_setup(), T.spacecraft_tracking_state()


@pytest.fixture(scope="module")
def rover_setup():
    from redham.scenarios import tracking as T
    return T.rover_tracking_setup(), T.rover_tracking_state()


def _mixed_group(model):
    """An output with all three factor kinds (pose, orientation, position) for the group tests."""
    return OutputGroup(model, [Extremity("B5", "pose"), Extremity("B3", "orientation"),
                               Extremity("B4", "position", ((1, 0, 0), (0, 0, 1)))])


def _random_element(out, rng):
    r = []
    for f in out.factors:
        g = lie.se3_exp(rng.normal(size=6) * 0.7)
        r.append(f.element(g))
    return tuple(r)


# --------------------------------------------------------------------------- 002 §4: error function, Theta, Gamma

def test_theta_is_the_left_trivialised_tangent_of_exp(rng):
    """exp(z)^-1 d exp(z) = Theta dz with Theta = se3_left_jacobian(-z) (what 002 (4.24) needs); the
    printed definition int_0^1 Ad_{exp(s z)} ds is the right-trivialised one (d exp(z) exp(z)^-1)."""
    for _ in range(5):
        z, dz = rng.normal(size=6), rng.normal(size=6)
        fd = lie.se3_log(lie.se3_inv(lie.se3_exp(z - FD_H * dz)) @ lie.se3_exp(z + FD_H * dz)) / (2 * FD_H)
        np.testing.assert_allclose(fd, lie.se3_left_jacobian(-z) @ dz, rtol=0, atol=FD_TOL,
                                   err_msg="left-trivialised dexp")
        fd_r = lie.se3_log(lie.se3_exp(z + FD_H * dz) @ lie.se3_inv(lie.se3_exp(z - FD_H * dz))) / (2 * FD_H)
        np.testing.assert_allclose(fd_r, lie.se3_left_jacobian(z) @ dz, rtol=0, atol=FD_TOL,
                                   err_msg="right-trivialised dexp = printed Theta")
        # the printed Theta is not the left-trivialised tangent for a generic z
        assert np.linalg.norm(lie.se3_left_jacobian(z) @ dz - fd) > 1e-2


def test_error_function_differentials_by_finite_differences(spacecraft_wrist, rng):
    """002 (4.22), 002 (4.24) and its d_1 counterpart, compatibility 002 (4.27) and 002 Lemma 1 (4.28)."""
    out = _mixed_group(spacecraft_wrist)
    K = np.diag(rng.uniform(0.5, 3.0, out.dim))
    ctl = TrackingController(out, K, np.eye(out.dim))
    for _ in range(4):
        r, g = _random_element(out, rng), _random_element(out, rng)
        eta = rng.normal(size=out.dim)
        E = lambda a, b: ctl.error_function(a, b)  # noqa: E731
        d1 = (E(out.exp_right(r, FD_H * eta), g) - E(out.exp_right(r, -FD_H * eta), g)) / (2 * FD_H)
        d2 = (E(r, out.exp_right(g, FD_H * eta)) - E(r, out.exp_right(g, -FD_H * eta))) / (2 * FD_H)
        assert abs(d1 - ctl.d1E(r, g) @ eta) < FD_TOL, "T*L_r d_1E"
        assert abs(d2 - ctl.d2E(r, g) @ eta) < FD_TOL, "T*L_gamma d_2E 002 (4.24)"
        # 002 (4.27) left-trivialised: d_2E = -Gamma^* d_1E with Gamma = Ad_{r_e}
        np.testing.assert_allclose(ctl.d2E(r, g), -ctl.transport(r, g).T @ ctl.d1E(r, g), rtol=0, atol=ROUNDOFF,
                                   err_msg="002 (4.27)")
        # 002 (4.24) with the printed Theta (right-trivialised) is wrong on the SE(3) factor
        r_e, z = ctl.error(r, g)
        sl = out.slices[0]
        printed = np.linalg.inv(lie.se3_left_jacobian(z[sl])).T @ (K[sl, sl] @ z[sl])
        assert np.linalg.norm(printed - ctl.d2E(r, g)[sl]) > 1e-3
        # 002 Lemma 1: dE/dt = <d_1E, V_e> along r(t) = r exp(t xi_r), gamma(t) = g exp(t xi_g)
        xr, xg = rng.normal(size=out.dim), rng.normal(size=out.dim)
        dE = (E(out.exp_right(r, FD_H * xr), out.exp_right(g, FD_H * xg))
              - E(out.exp_right(r, -FD_H * xr), out.exp_right(g, -FD_H * xg))) / (2 * FD_H)
        assert abs(dE - ctl.d1E(r, g) @ ctl.velocity_error(r, xr, g, xg)) < FD_TOL, "002 Lemma 1 (4.28)"


def test_transported_velocity_derivative_fixes_the_feedforward_sign(rng):
    """d/dt Ad_{r_e} xi_g = -ad_{r^-1 r'} Ad_{r_e} xi_g + Ad_{r_e} xi_g' for xi_g = gamma^-1 gamma' (so the ad
    term of 002 (6.44) needs a minus sign), by differences along r exp(s xi_r), gamma exp(s xi_g)."""
    out = OutputGroup(_wrist_model(), [Extremity("B5", "pose")])
    for _ in range(4):
        r, g = _random_element(out, rng), _random_element(out, rng)
        xr, xg, deta = (rng.normal(size=6) for _ in range(3))
        eta = xg                      # the transported velocity is the desired one, gamma^-1 gamma'

        def Ad_eta(s):
            rs, gs = out.exp_right(r, s * xr), out.exp_right(g, s * xg)
            return out.Ad(out.error_element(rs, gs)) @ (eta + s * deta)
        fd = (Ad_eta(FD_H) - Ad_eta(-FD_H)) / (2 * FD_H)
        Ad = out.Ad(out.error_element(r, g))
        np.testing.assert_allclose(fd, -lie.ad(xr) @ Ad @ eta + Ad @ deta, rtol=0, atol=FD_TOL,
                                   err_msg="d/dt Ad_{r_e} eta")
        assert np.linalg.norm(fd - (lie.ad(xr) @ Ad @ eta + Ad @ deta)) > 1e-3


# --------------------------------------------------------------------------- 002 §3, §5: FK, Jacobians, 002 (5.39)

def _wrist_model():
    from redham.scenarios.tracking import spacecraft_wrist_model
    return spacecraft_wrist_model()


@pytest.fixture(scope="module")
def spacecraft_wrist():
    return _wrist_model()


def _flow_fd(plant, z, chart, u):
    """Central differences of (r, r^-1 r', tau) along the controlled reduced vector field at z."""
    io = plant.io(z, chart)
    f = plant.rhs(z, chart, io, u)
    ip, im = plant.io(z + FD_H * f, chart), plant.io(z - FD_H * f, chart)
    xi_fd = plant.out.log(plant.out.error_element(im.r, ip.r)) / (2 * FD_H)
    return io, xi_fd, (ip.xi - im.xi) / (2 * FD_H), (ip.tau - im.tau) / (2 * FD_H)


@pytest.mark.parametrize("which", ["spacecraft", "rover"])
def test_io_linearized_form_by_finite_differences(which, sc_setup, rover_setup, rng):
    """002 (5.30): r^-1 r' = j tau_check; 002 (5.39): d/dt(j tau) = bias + j (dtau/dq qcheck + dtau/dp (pcheck + U u)),
    every term exact, against differences along the reduced flow with an arbitrary input."""
    setup, (_, q0, v0) = sc_setup if which == "spacecraft" else rover_setup
    plant = setup.plant
    if which == "spacecraft":          # exercise every factor kind on the holonomic plant
        out = OutputGroup(plant.model, [Extremity("B5", "orientation"), Extremity("B4", "position", I3)])
        plant = HolonomicPlant(plant.model, plant.sys.mu, out, plant.U)
    z, chart = plant.reduce(q0, v0)
    u = rng.normal(size=plant.U.shape[1])
    io, xi_fd, dxi_fd, dtau_fd = _flow_fd(plant, z, chart, u)
    np.testing.assert_allclose(xi_fd, io.xi, rtol=0, atol=FD_TOL, err_msg="r^-1 r' = j tau 002 (5.30)")
    np.testing.assert_allclose(dxi_fd, io.output_acceleration(u), rtol=0, atol=FD_TOL * 10, err_msg="002 (5.39)")
    np.testing.assert_allclose(dtau_fd, io.dtau_dq_qdot + io.dtau_dp @ (io.pcheck + io.U_red @ u), rtol=0,
                               atol=FD_TOL * 10, err_msg="tau_check'")
    np.testing.assert_allclose(dxi_fd - io.B @ u, io.drift, rtol=0, atol=FD_TOL * 10,
                               err_msg="input-free part of 002 (5.39)")


def test_section_velocity_term_equals_the_base_velocity_form(sc_setup):
    """d(Ad*_chi mu)/dt = ad*_{Z^b q~_1'} m (the section form used) equals ad*_{xi_b} m (G_mu-invariance),
    off the section's centre too."""
    setup, (_, q0, v0) = sc_setup
    plant = setup.plant
    z, chart = plant.reduce(q0, v0)
    z[plant.sl_q1] = [0.02, -0.03, 0.05, 0.04]
    io = plant.io(z, chart)
    sys, tm = plant.sys, io.terms
    _, T = sys.section.evaluate(z[plant.sl_q1])
    zeta = sys.bpinv @ (lie.Ad_inv(chart.center) @ T) @ tm.qt1_dot
    m_sec = np.einsum("ija,i,a->j", sys.c, zeta, tm.m)
    m_base = np.einsum("ija,i,a->j", sys.c, tm.xi_b, tm.m)
    np.testing.assert_allclose(m_sec, m_base, rtol=0, atol=ROUNDOFF * max(1, np.abs(m_base).max()), err_msg="m'")


def test_jacobian_is_the_printed_block_formula(sc_setup):
    """002 (5.29): J_i^0 = Ad_{r_cm^-1} [Ad_{(q_2..q_i0)^-1} T iota_1 ... T iota_i0], via model.block_J."""
    from redham.reduction.model import block_J
    setup, (_, q0, v0) = sc_setup
    plant = setup.plant
    z, chart = plant.reduce(q0, v0)
    io = plant.io(z, chart)
    model = plant.model
    kin = plant.sys.shape_kinematics(z[plant.sl_s])
    i = model.body_index("B5")
    Tdiag = np.zeros((6 * model.N, model.D))
    for jn in range(model.N):
        Tdiag[6 * jn:6 * jn + 6, model.coords(jn)] = kin.T[:, model.coords(jn)]
    printed = lie.Ad_inv(model.r_cm[i]) @ (block_J(model, kin) @ Tdiag)[6 * i:6 * i + 6]
    np.testing.assert_allclose(io.j, printed, rtol=0, atol=ROUNDOFF, err_msg="J_q of 002 (5.29)")


def test_rover_jacobian_is_the_printed_j1(rover_setup):
    """002 §7: j_1^0 = [[cos, -sin, -l0 sin], [sin, cos, l0 cos]] on tau_1 = (v_x, v_y, omega); the printed
    J_1^0 lost its last column: its third row is (0, l0, 0, 0, 0, 1)."""
    from redham.scenarios.rover import PARAMS
    setup, (_, q0, v0) = rover_setup
    plant = setup.plant
    z, chart = plant.reduce(q0, v0)
    io = plant.io(z, chart)
    th, l0 = q0[2], PARAMS["l0"]
    j1 = np.array([[np.cos(th), -np.sin(th), -l0 * np.sin(th)], [np.sin(th), np.cos(th), l0 * np.cos(th)]])
    np.testing.assert_allclose(io.j[:2, :3], j1, rtol=0, atol=ROUNDOFF, err_msg="printed j_1^0")
    np.testing.assert_allclose(io.j[:2, 3:], 0.0, rtol=0, atol=0.0, err_msg="j_1^0 has no shape columns")
    from redham.reduction.model import kinematics
    kin = kinematics(plant.model, plant.sys.lift(z[plant.sl_s]))
    J1 = lie.Ad_inv(kin.g[0]) @ kin.S[:, :3]
    np.testing.assert_allclose(J1.T, [[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, l0, 0, 0, 0, 1]], rtol=0,
                               atol=ROUNDOFF, err_msg="J_1^0")


# --------------------------------------------------------------------------- 002 (5.40), Theorem 3

@pytest.mark.parametrize("which", ["spacecraft", "rover"])
def test_inverse_dynamics_reproduces_the_reference_input(which, sc_setup, rover_setup):
    """On the reference motion's own state, 002 (5.40) with d/dt(gamma^-1 gamma') returns the input that
    generated it; the paper's reduced input u_check of 002 (5.40) is -U_red u (its sign convention)."""
    setup, _ = sc_setup if which == "spacecraft" else rover_setup
    plant = setup.plant
    z, chart = plant.reduce(setup.qd0, setup.vd0)
    z = z + 0.0
    io = plant.io(z, chart)
    ud = setup.u_d(0.3, *plant.actuated_state(z, io))
    target = io.output_acceleration(ud)
    np.testing.assert_allclose(inverse_dynamics(io, target), ud, rtol=0, atol=ROUNDOFF * 1e3 * max(1, np.abs(ud).max()),
                               err_msg="u")
    # 002 (5.40) as printed, in the reduced momentum space (U_red is the identity here)
    B = io.j @ io.dtau_dp
    u_check = np.linalg.solve(B, io.bias + io.j @ io.dtau_dq_qdot - target) + io.pcheck
    np.testing.assert_allclose(u_check, io.paper_input(ud), rtol=0, atol=1e-8 * max(1, np.abs(ud).max()),
                               err_msg="u_check of 002 (5.40)")


@pytest.mark.parametrize("ff_sign", [-1.0, +1.0])
def test_lyapunov_derivative_along_the_closed_loop(ff_sign, sc_setup):
    """dV_L/dt = -v_e^T K_D v_e along the closed loop with nu_FF as derived; the printed sign of the
    ad term in 002 (6.44) breaks it (differences of V_L along the joint vector field)."""
    setup, (_, q0, v0) = sc_setup
    plant, ctl = setup.plant, setup.controller
    zc, cc = plant.reduce(q0, v0)
    zd, cd = plant.reduce(setup.qd0, setup.vd0)
    t = 0.0

    def field(zc, zd, t):
        ioc, iod = plant.io(zc, cc), plant.io(zd, cd)
        ud = setup.u_d(t, *plant.actuated_state(zd, iod))
        u = ctl.inputs(ioc, iod.r, iod.xi, iod.output_acceleration(ud), ff_sign)
        return plant.rhs(zc, cc, ioc, u), plant.rhs(zd, cd, iod, ud), ioc, iod

    fc, fd, ioc, iod = field(zc, zd, t)

    def V(s):
        a, b = plant.io(zc + s * fc, cc), plant.io(zd + s * fd, cd)
        return ctl.lyapunov(a.r, a.xi, b.r, b.xi)
    dV = (V(FD_H) - V(-FD_H)) / (2 * FD_H)
    ve = ctl.velocity_error(ioc.r, ioc.xi, iod.r, iod.xi)
    expected = -ve @ ctl.K_D @ ve
    if ff_sign < 0:
        assert abs(dV - expected) < FD_TOL * 10 * max(1, abs(expected))
    else:
        assert abs(dV - expected) > 1e-3 * abs(expected)


# --------------------------------------------------------------------------- CON checks, gains

def test_con_checks_refuse_with_clear_errors(sc_setup, rover_setup):
    setup, _ = sc_setup
    plant = setup.plant
    model, mu = plant.model, plant.sys.mu
    pose = OutputGroup(model, [Extremity("B5")])
    U_base = actuated(model, ["J1.x", "J2", "J3", "J4"])
    with pytest.raises(ValueError, match="CON2"):
        HolonomicPlant(model, mu, pose, U_base)
    with pytest.raises(ValueError, match="CON4.*fewer independent inputs"):
        HolonomicPlant(model, mu, pose, actuated(model, ["J2", "J3"]))
    with pytest.raises(ValueError, match="CON7.*n_o = 3.*n_c = 6"):
        HolonomicPlant(model, mu, OutputGroup(model, [Extremity("B5", "position", I3)]), plant.U)
    with pytest.raises(ValueError, match="not linearly independent"):
        HolonomicPlant(model, mu, pose, np.hstack([plant.U[:, :5], plant.U[:, :1]]))
    with pytest.raises(ValueError, match="orthonormal"):
        OutputGroup(model, [Extremity("B5", "position", ((1, 0, 0), (1, 1, 0)))])
    with pytest.raises(ValueError, match="unknown kind"):
        OutputGroup(model, [Extremity("B5", "twist")])
    rsetup, _ = rover_setup
    from redham.reduction.control_sim import ChaplyginPlant
    from redham.scenarios.rover import rover_constraints
    rm = rsetup.plant.model
    with pytest.raises(ValueError, match="CON2"):
        ChaplyginPlant(rm, rover_constraints(), rsetup.plant.out, actuated(rm, ["J1.x", "J2", "J4", "J5", "J6"]))


def test_gains_from_roots():
    K_P, K_D, rate = gains_from_roots([(-4, -9), (-4, -10), (-2 + 1j, -2 - 1j)])
    np.testing.assert_allclose(np.diag(K_P), [36, 40, 5], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.diag(K_D), [13, 14, 4], rtol=0, atol=1e-12)
    assert rate == 2.0
    with pytest.raises(ValueError, match="critically damped"):
        gains_from_roots([(-3, -3)])
    with pytest.raises(ValueError, match="left half-plane"):
        gains_from_roots([(1, -3)])


def test_seed_tree_pose_output_is_near_singular():
    """Why spacecraft6dof-tracking uses a serial wrist: in the paper 001 §6 tree no body's path carries six
    joint coordinates, so every single body's SE(3) pose has a decoupling matrix with
    sigma_min / sigma_max ~ 1e-5 (measured 9e-6 for B4 at the 001 §6 state); the wrist variant's is ~1e-2."""
    from redham.scenarios import get_scenario
    from redham.scenarios import tracking as T
    sc = get_scenario("spacecraft6dof")
    U = actuated(sc.model, ["J2", "J3", "J4", "J5"])
    ratios = {}
    for body in ("B3", "B4", "B5"):
        plant = HolonomicPlant.from_state(sc.model, sc.q0, sc.v0, OutputGroup(sc.model, [Extremity(body)]), U)
        z, ch = plant.reduce(sc.q0, sc.v0)
        s = np.linalg.svd(plant.io(z, ch).B, compute_uv=False)
        ratios[body] = s[-1] / s[0]
    assert max(ratios.values()) < 1e-4, ratios
    setup = T.spacecraft_tracking_setup()
    z, ch = setup.plant.reduce(setup.qd0, setup.vd0)
    s = np.linalg.svd(setup.plant.io(z, ch).B, compute_uv=False)
    assert s[-1] / s[0] > 3e-3


# --------------------------------------------------------------------------- closed loops (reference)

@pytest.fixture(scope="module")
def se3_run(sc_setup):
    """The spacecraft6dof-tracking reference closed loop (2 s, DOP853 1e-10), shared by the acceptance tests."""
    from redham.harness.closed_loop import CLOSED_LOOP_RTOL
    setup, (_, q0, v0) = sc_setup
    return simulate_tracking(setup.plant, setup.controller, q0, v0, setup.qd0, setup.vd0, setup.u_d, 2.0,
                             rtol=CLOSED_LOOP_RTOL, atol=CLOSED_LOOP_RTOL, report_length=setup.report_length)


def test_se3_trajectories_stay_well_conditioned(se3_run):
    """CON3 / 002 Remark 6: the decoupling matrix stays invertible along the desired trajectory and the
    closed loop (sigma_min / sigma_max of B sampled every 10 ms; ~6e-3 at worst)."""
    assert se3_run.conditioning.min() > 3e-3, se3_run.conditioning.min(axis=0)


def test_se3_lyapunov_is_non_increasing(se3_run):
    """V_L 002 (6.46) never increases between samples beyond round-off (1e-12 V_L(0)), and
    V_L(t) + int v_e^T K_D v_e = V_L(0) to the integrator's accuracy (the exact dV_L/dt)."""
    V, D = se3_run.lyapunov, se3_run.dissipation
    assert np.all(np.diff(V) <= 1e-12 * V[0]), np.diff(V).max() / V[0]
    assert np.max(np.abs(V + D - V[0])) < CONSERVED * V[0]
    assert V[-1] < 1e-5 * V[0]


def test_se3_tracking_rate_and_final_error(se3_run, sc_setup):
    """Fitted decay rate within 10 % of the designed slowest real part; final tracking error <= 1e-4."""
    from redham.harness.closed_loop import decay_rate
    setup, _ = sc_setup
    rate = decay_rate(se3_run.t, se3_run.tracking_error, setup.fit_window)
    assert abs(rate - setup.designed_rate) <= 0.1 * setup.designed_rate, (rate, setup.designed_rate)
    assert se3_run.tracking_error[-1] <= 1e-4, se3_run.tracking_error[-1]
    assert se3_run.tracking_error[0] > 0.02          # the loop did correct a real initial error
    mom = se3_run.momentum
    assert np.abs(mom - mom[0]).max() < 1e-9 * np.abs(mom[0]).max()   # internal inputs keep mu


def test_rover_error_matches_the_analytic_solution(rover_setup):
    """Abelian output: every channel obeys e'' + kd e' + kp e = 0 exactly; the reference closed loop
    matches its analytic solution to <= 1e-6 m (measured ~1e-10), converges at the designed rate."""
    from redham.harness.closed_loop import CLOSED_LOOP_RTOL, decay_rate
    setup, (_, q0, v0) = rover_setup
    run = simulate_tracking(setup.plant, setup.controller, q0, v0, setup.qd0, setup.vd0, setup.u_d, 2.0,
                            rtol=CLOSED_LOOP_RTOL, atol=CLOSED_LOOP_RTOL)
    e0, de0 = -run.error_coords[0], run.velocity_error[0]        # e = r - gamma, e' = v_e
    t = run.t[:, None]
    s1, s2 = setup.roots[:, 0], setup.roots[:, 1]
    c1 = (de0 - s2 * e0) / (s1 - s2)
    c2 = (s1 * e0 - de0) / (s1 - s2)
    e = c1 * np.exp(s1 * t) + c2 * np.exp(s2 * t)
    assert np.abs(-run.error_coords - e).max() <= 1e-6
    assert run.tracking_error[-1] <= 1e-4
    rate = decay_rate(run.t, run.tracking_error, setup.fit_window)
    assert abs(rate - setup.designed_rate) <= 0.1 * setup.designed_rate
    assert np.all(np.diff(run.lyapunov) <= 1e-12 * run.lyapunov[0])
    assert run.violation.max() < 1e-12          # the reconstruction rolls without slipping 002 (3.19)


@pytest.mark.parametrize("which", ["spacecraft", "rover"])
def test_full_order_closed_loop_equals_the_reduced_one(which, sc_setup, rover_setup):
    """Reduce-control-reconstruct equals the full-order controlled system 001 (2.8) / 002 (3.14) with tau = U u
    (the reduced inputs enter pbar' additively / as hl^T tau): COM and tracking error agree to 1e-9 m
    over 0.2 s (measured ~1e-11)."""
    from redham.harness.closed_loop import CLOSED_LOOP_RTOL
    from redham.scenarios.rover import rover_constraints
    setup, (_, q0, v0) = sc_setup if which == "spacecraft" else rover_setup
    args = (setup.plant, setup.controller, q0, v0, setup.qd0, setup.vd0, setup.u_d, 0.2)
    red = simulate_tracking(*args, rtol=CLOSED_LOOP_RTOL, atol=CLOSED_LOOP_RTOL)
    full, _ = simulate_tracking_full(*args, constraint=None if which == "spacecraft" else rover_constraints(),
                                     rtol=CLOSED_LOOP_RTOL, atol=CLOSED_LOOP_RTOL)
    assert np.abs(red.com - full.com).max() < 1e-9
    assert np.abs(red.tracking_error - full.tracking_error).max() < 1e-9
    if full.violation is not None:              # 002 (3.14) with multipliers keeps the constraints to ~1e-13
        assert full.violation.max() < 1e-10
