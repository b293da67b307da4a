"""A planar space robot (the Sreenath case of paper 001 §1.1.2): a three-link chain on an SE(2) base.

The base B1 moves on a planar (SE(2)) joint in the world XY plane; three
revolute joints about Z carry links B2..B4.  Gravity acts along -Z, normal to
the plane, so the potential is SE(2)-invariant (001 Thm 5.1 applies with G = SE(2)).

Numbers: a 40 kg base plate (0.8 m square, 0.1 m thick) with the arm mounted
0.4 m from its centre; links of 0.5, 0.4, 0.3 m and 4, 3, 2 kg (rods of 3 cm
radius).  The initial state has the arm folded at (0.6, -0.8, 0.5) rad and
swinging; the base rates are solved so that the linear momentum is
``linear`` (default zero, so only the angular momentum about Z is non-zero and
G_mu = G = SE(2)) and the angular momentum about the world Z axis is ``angular``.
"""
from __future__ import annotations

import numpy as np

from redham.reduction import joints as J, lie
from redham.reduction.model import Body, Joint, MultibodyModel, spatial_momentum

from .base import Scenario, register_scenario

LINKS = (0.5, 0.4, 0.3)
MASSES = (4.0, 3.0, 2.0)


def _rod_x(m, length, r=0.03):
    """A rod along its local X axis."""
    jt = m * (length**2 / 12 + r**2 / 4)
    return np.diag([m * r**2 / 2, jt, jt])


def planar_model(gravity=(0.0, 0.0, -9.81)) -> MultibodyModel:
    at = lambda x: lie.se3(p=(x, 0.0, 0.0))  # noqa: E731
    bodies = [Body("base", 40.0, np.diag([40 * (0.64 + 0.01) / 12, 40 * (0.64 + 0.01) / 12, 40 * 1.28 / 12]), at(0.0))]
    joints = [Joint("base_planar", J.planar(), -1, 0, np.eye(4))]
    x = 0.4
    for i, (L, m) in enumerate(zip(LINKS, MASSES)):
        bodies.append(Body(f"link{i + 1}", m, _rod_x(m, L), at(x + L / 2)))
        joints.append(Joint(f"joint{i + 1}", J.revolute((0, 0, 1)), i, i + 1, at(x)))
        x += L
    return MultibodyModel(bodies, joints, gravity=gravity, name="planar-space-robot")


def planar_state(model: MultibodyModel, linear=(0.0, 0.0), angular: float = 3.0):
    """q0, v0 with the given in-plane linear momentum and angular momentum about world Z."""
    q0 = np.array([0.1, -0.2, 0.3, 0.6, -0.8, 0.5])
    shape_rates = np.array([0.7, -0.5, 0.9])
    cols = np.stack([spatial_momentum(model, q0, e) for e in np.eye(model.D)], axis=1)
    rows = [0, 1, 5]                                      # Px, Py, Lz
    target = np.array([linear[0], linear[1], angular])
    vb = np.linalg.solve(cols[rows][:, :3], target - cols[rows][:, 3:] @ shape_rates)
    return q0, np.concatenate([vb, shape_rates])


def planar_space_robot(linear=(0.0, 0.0), angular: float = 3.0) -> Scenario:
    model = planar_model()
    q0, v0 = planar_state(model, linear, angular)
    return Scenario("planar-space-robot", "three-link planar chain on an SE(2) base, angular momentum about Z "
                    "(Sreenath), gravity normal to the plane", model, q0, v0, duration=2.0,
                    params={"linear_momentum": list(linear), "angular_momentum": angular})


register_scenario("planar-space-robot", planar_space_robot)
