"""The case study of paper 002 §7: a two-wheeled differential rover carrying a 3-d.o.f. arm.

Topology (002 §7's joint graph): B1 the rover body on a planar joint (SE(2) in
the world XY plane, chart exp(x E1) exp(y E2) exp(theta E6), the paper's Q_1:
(x, y) is the axle midpoint C, theta the angle from X_0 to X_1); B2 and B3
the wheels on revolute joints about Y_1 at (0, +c, 0) and (0, -c, 0) (psi1,
psi2, the paper's Q_2^1, Q_3^1); the arm B4, B5, B6 on revolute joints about
Z at (l0 + l1, 0, 0) (phi1, Q_4^1), about X at (l0 + l1, l2, 0) (phi2, Q_5^4)
and about X at (l0 + l1, l2 + l3, 0) (phi3, Q_6^5).  All frames are parallel
to the inertial frame at q = 0 (r_{1,0}^0 = id).  COM frames (002 §7, r_cm,i):
B1 at (l0, 0, 0), the wheels at their centres, B4 at (l0 + l1, l2/2, 0), B5 at
(l0 + l1, l2 + l3/2, 0), B6 at (l0 + l1, l2 + l3 + l4, 0).  Coordinates in
model order: q = (x, y, theta, psi1, psi2, phi1, phi2, phi3), the paper's order.

The world origin is at the axle's height (the ground is the plane z = -b);
gravity is g = 9.81 along -Z_0 (the paper's potential field [0 0 g]), so
V = g (l4 m6 sin(phi2 + phi3) + l3 (m5/2 + m6) sin(phi2)) exactly (every
other COM stays at z = 0).  Ground contact of the arm is not modelled.

Numbers (SI): wheel radius b = 0.1 m, half axle c = 0.25 m (C to each
wheel's mid-plane, the paper's "distance between the point C and the
wheels"), l0 = 0.1 m (C to B1's COM), l1 = 0.15 m (B1's COM to the arm's
base J4), l2 = 0.2 m (turret link J4 -> J5), l3 = 0.4 m (J5 -> J6),
l4 = 0.2 m (J6 -> B6's COM).  B1: 20 kg box 0.6 x 0.4 x 0.2 m; wheels: 1 kg
discs of radius b, 4 cm wide; B4, B5, B6: 2.0, 1.5, 1.0 kg rods along Y of
length l2, l3, 2 l4 and radius 3, 2.5, 2 cm.  Principal axes are the frame
axes (the paper's diagonal (h_i)_e).

Constraints (002 §7): no lateral slip of C and rolling without slipping of both
wheels,

    omega_1 = -sin(theta) dx + cos(theta) dy,
    omega_2 =  cos(theta) dx + sin(theta) dy - c dtheta - b dpsi1,
    omega_3 =  cos(theta) dx + sin(theta) dy + c dtheta - b dpsi2,

which are the contact-point velocities along Y_1 and X_1 (a positive psi
turns a wheel about +Y_1, which rolls it forward along +X_1).  G = SE(2) = Q_1.
"""
from __future__ import annotations

import numpy as np

from redham.reduction import joints as J, lie
from redham.reduction.constrained import ConstraintForms
from redham.reduction.model import Body, Joint, MultibodyModel, kinematics

from .base import Scenario, register_scenario

PARAMS = dict(b=0.1, c=0.25, l0=0.1, l1=0.15, l2=0.2, l3=0.4, l4=0.2,
              m1=20.0, m2=1.0, m3=1.0, m4=2.0, m5=1.5, m6=1.0,
              box=(0.6, 0.4, 0.2), wheel_width=0.04, r4=0.03, r5=0.025, r6=0.02, g=9.81)

#: Indices of the coordinates in q (model order = the paper's order).
X, Y, THETA, PSI1, PSI2, PHI1, PHI2, PHI3 = range(8)


def _box(m, a, b, c):
    return np.diag([m * (b**2 + c**2) / 12, m * (a**2 + c**2) / 12, m * (a**2 + b**2) / 12])


def _disc_y(m, r, w):
    jt = m * (3 * r**2 + w**2) / 12
    return np.diag([jt, m * r**2 / 2, jt])


def _rod_y(m, length, r):
    jt = m * (length**2 / 12 + r**2 / 4)
    return np.diag([jt, m * r**2 / 2, jt])


def rover_model(p: dict = PARAMS) -> MultibodyModel:
    """The 002 §7 system with the documented parameters (``p`` overrides them)."""
    b, c, l0, l1, l2, l3, l4 = (p[k] for k in ("b", "c", "l0", "l1", "l2", "l3", "l4"))
    a = l0 + l1
    at = lambda x, y, z=0.0: lie.se3(p=(x, y, z))  # noqa: E731
    bodies = [
        Body("B1", p["m1"], _box(p["m1"], *p["box"]), at(l0, 0)),
        Body("B2", p["m2"], _disc_y(p["m2"], b, p["wheel_width"]), at(0, c)),
        Body("B3", p["m3"], _disc_y(p["m3"], b, p["wheel_width"]), at(0, -c)),
        Body("B4", p["m4"], _rod_y(p["m4"], l2, p["r4"]), at(a, l2 / 2)),
        Body("B5", p["m5"], _rod_y(p["m5"], l3, p["r5"]), at(a, l2 + l3 / 2)),
        Body("B6", p["m6"], _rod_y(p["m6"], 2 * l4, p["r6"]), at(a, l2 + l3 + l4)),
    ]
    joints = [
        Joint("J1", J.planar(), -1, 0, np.eye(4)),
        Joint("J2", J.revolute((0, 1, 0)), 0, 1, at(0, c)),
        Joint("J3", J.revolute((0, 1, 0)), 0, 2, at(0, -c)),
        Joint("J4", J.revolute((0, 0, 1)), 0, 3, at(a, 0)),
        Joint("J5", J.revolute((1, 0, 0)), 3, 4, at(a, l2)),
        Joint("J6", J.revolute((1, 0, 0)), 4, 5, at(a, l2 + l3)),
    ]
    return MultibodyModel(bodies, joints, gravity=(0, 0, -p["g"]), name="rover")


def rover_constraints(p: dict = PARAMS, D: int = 8) -> ConstraintForms:
    """omega_1..omega_3 of 002 §7 in closed form, with their exact derivative (only theta enters)."""
    b, c = p["b"], p["c"]

    def W(q):
        s, co = np.sin(q[THETA]), np.cos(q[THETA])
        out = np.zeros((3, D))
        out[0, [X, Y]] = -s, co
        out[1, [X, Y, THETA, PSI1]] = co, s, -c, -b
        out[2, [X, Y, THETA, PSI2]] = co, s, c, -b
        return out

    def dW(q):
        s, co = np.sin(q[THETA]), np.cos(q[THETA])
        out = np.zeros((3, D, D))
        out[0, [X, Y], THETA] = -co, -s
        out[1, [X, Y], THETA] = -s, co
        out[2, [X, Y], THETA] = -s, co
        return out

    return ConstraintForms(W, dW, ("omega_1 (no lateral slip)", "omega_2 (rolling, wheel B2)",
                                   "omega_3 (rolling, wheel B3)"))


def paper_connection(p: dict = PARAMS) -> np.ndarray:
    """A^_1 as printed in 002 §7: base body velocity (v_x, v_y, omega) = -A^_1 (psi1', psi2')."""
    b, c = p["b"], p["c"]
    return np.array([[-b / 2, -b / 2], [0.0, 0.0], [b / (2 * c), -b / (2 * c)]])


def base_rates(q, wheel_rates, p: dict = PARAMS) -> np.ndarray:
    """(x', y', theta') satisfying the constraints for the wheel rates (psi1', psi2'), by 002 (3.19)."""
    vx, vy, w = -paper_connection(p) @ np.asarray(wheel_rates, float)
    th = q[THETA]
    return np.array([np.cos(th) * vx - np.sin(th) * vy, np.sin(th) * vx + np.cos(th) * vy, w])


def rover_state(p: dict = PARAMS):
    """q0 and v0 (satisfying omega_a(v0) = 0): turning while the arm, hanging 69 deg below the
    horizontal, swings (a start nearer the horizontal makes the end link whip at ~16 rad/s and
    more than doubles the reference's cost for the same test)."""
    q0 = np.array([0.3, -0.2, 0.4, 0.0, 0.0, 0.3, -1.2, 0.3])
    shape_rates = np.array([3.0, 1.5, 0.8, -0.6, 1.0])          # psi1', psi2', phi1', phi2', phi3' (rad/s)
    v0 = np.concatenate([base_rates(q0, shape_rates[:2], p), shape_rates])
    return q0, v0


def rover_outputs(model: MultibodyModel, q) -> tuple[np.ndarray, np.ndarray]:
    """World positions of the COM of B1 (the rover) and of B6 (the end-effector), the 002 §7 outputs."""
    kin = kinematics(model, np.asarray(q, float))
    return kin.g[model.body_index("B1"), :3, 3].copy(), kin.g[model.body_index("B6"), :3, 3].copy()


def paper_output(q, p: dict = PARAMS) -> np.ndarray:
    """FK(q) of 002 §7 in closed form: (x + l0 cos theta, y + l0 sin theta, p_E) in R^2 x R^3.

    p_E is the COM of B6: J4 at (l0 + l1, 0, 0) in B1, the arm's reach along
    R_Z(phi1) R_X(.) Y; ``rho = l2 + l3 cos(phi2) + l4 cos(phi2 + phi3)``.
    """
    x, y, th, _, _, f1, f2, f3 = np.asarray(q, float)
    l0, l1, l2, l3, l4 = (p[k] for k in ("l0", "l1", "l2", "l3", "l4"))
    rho = l2 + l3 * np.cos(f2) + l4 * np.cos(f2 + f3)
    local = np.array([l0 + l1 - np.sin(f1) * rho, np.cos(f1) * rho, l3 * np.sin(f2) + l4 * np.sin(f2 + f3)])
    R = lie.axis_rotation("Z", th)
    pE = np.array([x, y, 0.0]) + R @ local
    return np.concatenate([[x + l0 * np.cos(th), y + l0 * np.sin(th)], pE])


def paper_potential(q, p: dict = PARAMS) -> float:
    """V of 002 §7 as printed: g (l4 m6 sin(phi2 + phi3) + l3 (m5/2 + m6) sin(phi2))."""
    f2, f3 = q[PHI2], q[PHI3]
    return p["g"] * (p["l4"] * p["m6"] * np.sin(f2 + f3) + p["l3"] * (p["m5"] / 2 + p["m6"]) * np.sin(f2))


#: Friction coefficient of the wheel-ground contact of the engine runs (rubber on concrete is ~1; high so
#: that sliding friction never limits the rolling: the needed tangential forces are < 10 % of mu f_n).
CONTACT_FRICTION = 1.5
#: The caster (engine model only): a frictionless ball of radius 5 cm under the front of the box (which
#: spans x in [-0.2, 0.4] m), at x = 0.35 m.  The rover's COM at q0 is at x = 0.106 m, y = 0.039 m, so the
#: caster carries ~30 % of the weight and the COM stays > 0.13 m inside the support triangle.
CASTER = dict(radius=0.05, x=0.35)


def rover_contact(p: dict = PARAMS) -> dict:
    """The rover as a user builds it in an engine (a plain, picklable dict the adapters read).

    The reference keeps the ideal: the base on its planar joint, the 002 §7 rolling constraints.  The
    engine model (engines/free_base.py) is what a user would build: the base joint is free and gravity
    pulls the rover onto the ground plane z = -b, which carries the whole weight through contact, with no
    preload and no calibration.  Three bodies touch the ground:

    * each wheel, as a sphere of radius b at its centre (a point contact at the bottom of the wheel, the
      paper's rolling contact; a cylinder's line contact across the 4 cm width would add a spin torque the
      ideal constraint does not have), Coulomb friction ``mu`` (sliding only: rolling and spinning friction
      0);
    * the caster, a frictionless sphere fixed to the base under the front of the box (:data:`CASTER`),
      touching the plane at q0 as the wheels do: it holds the base up without resisting any motion.

    At q0 the lowest points of all three spheres are on the plane (zero depth); each engine's contact then
    settles by its own compliance.  How well the engine's contact realises the plane is measured by the
    base's departure from it (height, roll, pitch; ``departure_series``) and the slip of the constraints.
    """
    b = p["b"]
    return {
        "base": "free", "ground_z": -b, "ground_normal": [0.0, 0.0, 1.0], "friction": CONTACT_FRICTION,
        "wheels": [{"body": "B2", "side": "left", "radius": b, "width": p["wheel_width"], "shape": "sphere",
                    "center": "com"},
                   {"body": "B3", "side": "right", "radius": b, "width": p["wheel_width"], "shape": "sphere",
                    "center": "com"}],
        # in the base's joint frame (the world at q = 0), lowest point on the plane z = -b
        "caster": {"body": "B1", "radius": CASTER["radius"], "friction": 0.0,
                   "position": [CASTER["x"], 0.0, -b + CASTER["radius"]]},
        # per-sample slip columns: omega_a(qdot) of rover_constraints(), signed, m/s
        "slip_series": {"slip_lateral": 0, "slip_wheel_left": 1, "slip_wheel_right": 2},
        # per-sample departure of the base from the reference's plane: (z (m), roll, pitch (rad)), signed
        "departure_series": {"base_height_m": 0, "base_roll_rad": 1, "base_pitch_rad": 2},
        "note": ("free base under gravity on the plane z = -b; wheels are spheres of radius b with Coulomb "
                 f"friction mu = {CONTACT_FRICTION:g}, a frictionless caster sphere of radius "
                 f"{CASTER['radius']:g} m at x = {CASTER['x']:g} m; the contact carries the weight (no preload)"),
    }


def rover(duration: float = 5.0) -> Scenario:
    """seed-002 §7: the rover turning while its arm swings under gravity, no inputs (5 s)."""
    model = rover_model()
    q0, v0 = rover_state()
    return Scenario("rover", "paper 002 §7: two-wheeled differential rover with a 3-d.o.f. arm, rolling "
                    "without slipping (Chaplygin, G = SE(2))", model, q0, v0, duration=duration,
                    params={**PARAMS, "symmetry": "SE(2)"}, constraints=rover_constraints, contact=rover_contact)


register_scenario("rover", rover)
