"""Controlled scenarios (paper 002 §6, Theorem 3): output tracking on the spacecraft and on the rover.

Each scenario's ``tracking`` field is a module-level function (so the scenario stays picklable
for worker processes) building its :class:`TrackingSetup`: the plant
(reduced system, output group, control directions), the controller, the reference motion that
generates the desired trajectory, and the design figures.

Feasible desired trajectories (CON3).  The desired trajectory is the output of a *reference
motion of the actual system*: the same model, from a nominal state with the same momentum,
driven by a joint-space PD servo of the actuated coordinates to a smooth path
(:class:`redham.reduction.control_sim.JointServo`).  It is therefore in the image of FK, conserves the
momentum (the servo's forces are internal), satisfies the rolling constraints (rover), and the
path keeps it away from singular configurations (the decoupling matrix's smallest singular value
along it is checked in the tests).  The controlled system starts from a perturbed state with
the same momentum.

Gains.  Diagonal K_P, K_D placing each channel's roots of ``z'' + kd z' + kp z = 0`` at two
distinct real values (overdamped, not critically damped); the designed decay rate is the
slowest real part.  The Lyapunov metric I is the identity (as in paper 002 §6-§7).

spacecraft6dof-tracking -- why the arm is a serial wrist.  In the seed's tree (paper 001 §6) the
fingers B4 and B5 both hang from B3 on revolute joints about X, parallel to J3: every body's
path carries at most five joint coordinates (spherical, J3, one finger), so the SE(3) pose of
any single body has a sixth direction reachable only through the momentum-coupled reaction of
the base, and the decoupling matrix of 002 (5.40) has sigma_min / sigma_max ~ 1e-5 at the 001 §6 state
(measured: tests/test_control.py::test_seed_tree_pose_output_is_near_singular); the inverse
dynamics then asks ~1e4 N m per unit output acceleration and the closed loop runs into an exact
singularity within 0.5 s.  The tracking scenario therefore keeps the 001 §6 spacecraft, bodies,
masses, inertias, joint types (free base, spherical shoulder, three revolute joints) and
momentum, and re-arranges the last two revolute joints into a serial wrist: J4 about Z at the
end of the forearm B3, J5 about X at the end of B4 (each link 2 l4 = 2 l5 = 0.4 m long, COM at
its middle).  The end-effector is B5's COM frame, a 6-joint path with well-conditioned inputs
(sigma_min / sigma_max >= 5.9e-3 measured along the 2 s reference motion and closed loop).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from redham.reduction import joints as J, lie
from redham.reduction.control import Extremity, OutputGroup, TrackingController, actuated, gains_from_roots
from redham.reduction.control_sim import ChaplyginPlant, HolonomicPlant, JointServo
from redham.reduction.model import Body, Joint, MultibodyModel

from .base import Scenario, register_scenario
from .rover import PARAMS as ROVER_PARAMS, base_rates, rover_constraints, rover_contact, rover_model
from .spacecraft import PARAMS as SC_PARAMS, _rod, base_rates_for_momentum


@dataclass
class TrackingSetup:
    """Everything a closed loop needs: plant, controller, reference motion, design figures."""

    plant: object
    controller: TrackingController
    qd0: np.ndarray                      # reference motion's initial state (same momentum)
    vd0: np.ndarray
    u_d: object                          # reference motion's inputs u_d(t, theta, theta_dot)
    roots: np.ndarray                    # closed-loop roots per channel (n_o, 2)
    designed_rate: float                 # slowest real part of the roots (1/s)
    control_dt: float                    # default control period of the engine loop (s)
    fit_window: tuple                    # (start, end or None) of the decay-rate fit (s)
    report_length: float = 1.0           # metres per radian in the reported SE(3) tracking error
    notes: dict = field(default_factory=dict)


def fit_window_for(roots: np.ndarray) -> tuple[float, None]:
    """The decay-rate fit starts once every channel's fast mode has decayed by e^-4 relative to its
    slow mode: ``t0 = 4 / min over channels (|s_fast| - |s_slow|)``; it runs to the end of the run."""
    r = np.sort(np.abs(np.real(roots)), axis=1)
    return (float(4.0 / np.min(r[:, 1] - r[:, 0])), None)


# --------------------------------------------------------------------------- spacecraft, serial wrist

def spacecraft_wrist_model(p: dict = SC_PARAMS) -> MultibodyModel:
    """The 001 §6 spacecraft with the two revolute finger joints re-arranged into a serial wrist.

    B1..B3, J1..J3 exactly as :func:`redham.scenarios.spacecraft.spacecraft_model`; J4 revolute about Z at
    (0, L3, 0) (L3 = l1 + l2 + l3) carrying B4 (COM at L3 + l4); J5 revolute about X at
    (0, L3 + 2 l4, 0) on B4 carrying B5 (COM at L3 + 2 l4 + l5).  Masses and inertias of 001 §6.
    """
    l1, l2, l3, l4, l5 = (p[k] for k in ("l1", "l2", "l3", "l4", "l5"))
    L3, L4 = l1 + l2 + l3, l1 + l2 + l3 + 2 * l4
    at = lambda x, y, z: lie.se3(p=(x, y, z))  # noqa: E731
    bodies = [
        Body("B1", p["m1"], np.diag(p["J1"]), at(0, 0, 0)),
        Body("B2", p["m2"], _rod(p["m2"], l2, p["r2"]), at(0, l1 + l2 / 2, 0)),
        Body("B3", p["m3"], _rod(p["m3"], l3, p["r3"]), at(0, l1 + l2 + l3 / 2, 0)),
        Body("B4", p["m4"], _rod(p["m4"], 2 * l4, p["r4"]), at(0, L3 + l4, 0)),
        Body("B5", p["m5"], _rod(p["m5"], 2 * l5, p["r5"]), at(0, L4 + l5, 0)),
    ]
    joints = [
        Joint("J1", J.free("YXZ"), -1, 0, at(0, 0, 0)),
        Joint("J2", J.spherical("XYZ"), 0, 1, at(0, l1, 0)),
        Joint("J3", J.revolute((1, 0, 0)), 1, 2, at(0, l1 + l2, 0)),
        Joint("J4", J.revolute((0, 0, 1)), 2, 3, at(0, L3, 0)),
        Joint("J5", J.revolute((1, 0, 0)), 3, 4, at(0, L4, 0)),
    ]
    return MultibodyModel(bodies, joints, gravity=(0, 0, 0), name="spacecraft6dof-wrist")


SPACECRAFT = dict(
    mu=(0.0, 5.0, 0.0, 20.0, 0.0, 0.0),
    base0=(0.1, -0.2, 0.05, 0.2, -0.1, 0.3),           # the 001 §6 base pose (x, y, z, thY, thX, thZ)
    theta0=(0.3, -0.2, 0.4, 0.9, 0.5, -0.8),           # nominal arm (J2 XYZ, J3, J4, J5), away from singularities
    amplitude=(0.25, 0.2, 0.25, 0.25, 0.35, 0.35),     # reference path theta0 + a sin(w t + phase) (rad)
    omega=(1.1, 1.5, 0.9, 1.3, 1.7, 2.1),
    phase=(0.0, 1.0, 2.0, 0.5, 1.5, 2.5),
    servo_omega=4.0,                                   # reference servo bandwidth (rad/s), critically damped per joint
    d_base=(0.005, -0.005, 0.01, 0.01, -0.01, 0.005),   # perturbation of the controlled start: base pose
    d_theta=(0.03, -0.025, 0.025, -0.03, 0.025, 0.03),  # ... arm angles (rad)
    d_rates=(0.05, -0.05, 0.05, 0.05, -0.05, 0.05),     # ... arm rates (rad/s)
    roots_translation=(-4.0, -9.0),
    roots_rotation=(-4.0, -10.0),
    control_dt=0.01,
    duration=2.0,
)


def _path_start(s: dict) -> tuple[np.ndarray, np.ndarray]:
    """theta_ref(0) and theta_ref'(0) of the reference path (the reference motion starts on it)."""
    a, w, ph = (np.asarray(s[k], float) for k in ("amplitude", "omega", "phase"))
    c = np.asarray(s.get("rate", np.zeros_like(a)), float)
    return np.asarray(s["theta0"], float) + a * np.sin(ph), c + a * w * np.cos(ph)


def _servo(inertia: np.ndarray, s: dict, rate=(), feedforward=None) -> JointServo:
    """The reference servo with the reduced metric at the nominal state as its inertia."""
    return JointServo(tuple(s["theta0"]), tuple(s["amplitude"]), tuple(s["omega"]), tuple(s["phase"]),
                      tuple(map(tuple, np.asarray(inertia, float))), float(s["servo_omega"]), tuple(rate), feedforward)


def spacecraft_tracking_setup(s: dict = SPACECRAFT) -> TrackingSetup:
    model = spacecraft_wrist_model()
    mu = np.asarray(s["mu"], float)
    th0, rates0 = _path_start(s)
    qd0 = np.concatenate([s["base0"], th0])
    vd0 = base_rates_for_momentum(model, qd0, rates0, mu)
    out = OutputGroup(model, [Extremity("B5", "pose")])
    U = actuated(model, ["J2", "J3", "J4", "J5"])
    plant = HolonomicPlant.from_state(model, qd0, vd0, out, U)
    z, ch = plant.reduce(qd0, vd0)
    servo = _servo(plant.io(z, ch).terms.Kbar, s)
    roots = np.array([s["roots_translation"]] * 3 + [s["roots_rotation"]] * 3)
    K_P, K_D, rate = gains_from_roots(roots)
    ctl = TrackingController(out, K_P, K_D)
    return TrackingSetup(plant, ctl, qd0, vd0, servo, roots, rate, s["control_dt"], fit_window_for(roots),
                         notes={"output": "SE(3) pose of B5's COM frame (the hand)",
                                "inputs": "J2 (3 Euler-angle torques), J3, J4, J5",
                                "momentum": list(mu)})


def spacecraft_tracking_state(s: dict = SPACECRAFT):
    """The controlled system's initial state: the reference motion's start, perturbed, at the same momentum."""
    model = spacecraft_wrist_model()
    setup = spacecraft_tracking_setup(s)
    q0 = setup.qd0 + np.concatenate([s["d_base"], s["d_theta"]])
    v0 = base_rates_for_momentum(model, q0, setup.vd0[6:] + np.asarray(s["d_rates"]), np.asarray(s["mu"], float))
    return model, q0, v0


def spacecraft6dof_tracking() -> Scenario:
    model, q0, v0 = spacecraft_tracking_state()
    s = SPACECRAFT
    return Scenario("spacecraft6dof-tracking",
                    "paper 002 Thm 3 on the paper 001 §6 spacecraft (serial wrist): SE(3) pose of the hand "
                    "tracked with 6 arm inputs, free base unactuated, mu = [0 5 0 20 0 0]",
                    model, q0, v0, duration=s["duration"],
                    params=dict(s), tracking=spacecraft_tracking_setup)


# --------------------------------------------------------------------------- rover

ROVER = dict(
    theta0=(0.0, 0.0, 0.3, -0.6, 0.4),               # (psi1, psi2, phi1, phi2, phi3) nominal
    rate=(3.0, 2.0, 0.0, 0.0, 0.0),                   # wheels roll forward, turning (rad/s)
    amplitude=(0.6, 0.6, 0.3, 0.2, 0.3),
    omega=(1.3, 1.1, 1.2, 1.6, 1.9),
    phase=(0.0, 1.5, 0.5, 1.0, 2.0),
    servo_omega=4.0,
    base0=(0.3, -0.2, 0.4),                          # the rover scenario's (x, y, theta)
    d_base=(0.03, -0.02, 0.05),                       # perturbation of the controlled start
    d_theta=(0.0, 0.0, 0.05, -0.05, 0.06),
    d_rates=(0.3, -0.2, 0.1, -0.1, 0.1),
    roots=((-4.0, -8.0), (-4.0, -9.0), (-4.0, -10.0), (-4.0, -8.5), (-4.0, -9.5)),
    control_dt=0.01,
    duration=2.0,
)


def rover_tracking_setup(s: dict = ROVER) -> TrackingSetup:
    model = rover_model()
    th0, rates0 = _path_start(s)
    qd0 = np.concatenate([s["base0"], th0])
    vd0 = np.concatenate([base_rates(qd0, rates0[:2]), rates0])
    out = OutputGroup(model, [Extremity("B1", "position", ((1, 0, 0), (0, 1, 0))),
                              Extremity("B6", "position", ((1, 0, 0), (0, 1, 0), (0, 0, 1)))])
    U = actuated(model, ["J2", "J3", "J4", "J5", "J6"])
    plant = ChaplyginPlant(model, rover_constraints(D=model.D), out, U, samples=[qd0])
    servo = _servo(plant.sys.legendre(qd0[3:]), s, rate=s["rate"],
                   feedforward=rover_gravity_compensation)
    roots = np.asarray(s["roots"], float)
    K_P, K_D, rate = gains_from_roots(roots)
    ctl = TrackingController(out, K_P, K_D)
    return TrackingSetup(plant, ctl, qd0, vd0, servo, roots, rate, s["control_dt"], fit_window_for(roots),
                         notes={"output": "R^2 x R^3: rover COM (x, y) and end-effector COM (B6) position",
                                "inputs": "wheels J2, J3; arm J4, J5, J6"})


def rover_gravity_compensation(theta: np.ndarray) -> np.ndarray:
    """dV/dtheta on the actuated coordinates (psi1, psi2, phi1, phi2, phi3) from 002 §7's closed-form V
    (V depends on phi2, phi3 only), so the reference servo holds the arm against gravity."""
    P = ROVER_PARAMS
    f2, f3 = theta[3], theta[4]
    a = P["g"] * P["l4"] * P["m6"] * np.cos(f2 + f3)
    return np.array([0.0, 0.0, 0.0, a + P["g"] * P["l3"] * (P["m5"] / 2 + P["m6"]) * np.cos(f2), a])


def rover_tracking_state(s: dict = ROVER):
    model = rover_model()
    setup = rover_tracking_setup(s)
    q0 = setup.qd0 + np.concatenate([s["d_base"], s["d_theta"]])
    rates = setup.vd0[3:] + np.asarray(s["d_rates"])
    return model, q0, np.concatenate([base_rates(q0, rates[:2]), rates])


def rover_tracking() -> Scenario:
    model, q0, v0 = rover_tracking_state()
    s = ROVER
    return Scenario("rover-tracking", "paper 002 §7 / Thm 3: rover COM and end-effector position (abelian "
                    "output R^2 x R^3) tracked with 5 inputs (two wheels, three arm joints)",
                    model, q0, v0, duration=s["duration"],
                    params={"symmetry": "SE(2)", **s}, constraints=rover_constraints, contact=rover_contact,
                    tracking=rover_tracking_setup)


# --------------------------------------------------------------------------- lookup

@lru_cache(maxsize=8)
def setup_of(make) -> TrackingSetup:
    """``make()``, built once per process (a setup designs its gains and plant: worth keeping)."""
    return make()


def tracking_setup(sc: Scenario) -> TrackingSetup | None:
    """The scenario's tracking setup (None for an uncontrolled scenario); built once per process."""
    return None if sc.tracking is None else setup_of(sc.tracking)


register_scenario("spacecraft6dof-tracking", spacecraft6dof_tracking)
register_scenario("rover-tracking", rover_tracking)
