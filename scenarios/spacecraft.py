"""The case study of paper 001 §6: a spacecraft carrying a 6-d.o.f. manipulator, zero gravity.

Topology (001 Fig. 2): B1 spacecraft on a free joint (chart R_Y R_X R_Z, coordinates
x, y, z, thY, thX, thZ); B2 on a spherical joint at (0, l1, 0) (chart
R_X R_Y R_Z); B3 on a revolute joint about X at (0, l1 + l2, 0); B4 and B5 on
revolute joints about X at (+-c, l1 + l2 + l3, 0).  COM frames: B1 at the
origin, B2 and B3 at their links' midpoints, B4 and B5 at l4 and l5 beyond
their joints.  All frames are parallel to the inertial frame at q = 0; the
links' symmetry axis is Y (so j_x = j_z).

Numbers (SI): a 500 kg spacecraft (principal inertia 400, 350, 450 kg m^2,
roughly a 2.2 x 1.8 x 2.0 m box) with a 1.0 m mounting offset, an 8 kg upper
arm of 0.6 m, a 6 kg forearm of 0.5 m and two 2 kg gripper fingers 0.4 m long
(COM 0.2 m out) set 0.1 m either side of the wrist axis.  Link inertias are
solid rods (radius 5, 4, 2 cm): j_x = j_z = m (l^2/12 + r^2/4), j_y = m r^2/2.

The momentum is mu = [0 mu1 0 mu2 0 0] (linear momentum mu1 along Y0,
angular momentum mu2 about X0), realised by solving for the base twist
given the arm's joint rates.
"""
from __future__ import annotations

import numpy as np

from redham.reduction import joints as J, lie
from redham.reduction.model import Body, Joint, MultibodyModel, kinematics, spatial_momentum

from .base import Scenario, register_scenario

PARAMS = dict(l1=1.0, l2=0.6, l3=0.5, l4=0.2, l5=0.2, c=0.1,
              m1=500.0, m2=8.0, m3=6.0, m4=2.0, m5=2.0,
              J1=(400.0, 350.0, 450.0), r2=0.05, r3=0.04, r4=0.02, r5=0.02)


def _rod(m: float, length: float, r: float) -> np.ndarray:
    jx = m * (length**2 / 12 + r**2 / 4)
    return np.diag([jx, m * r**2 / 2, jx])


def spacecraft_model(p: dict = PARAMS) -> MultibodyModel:
    """The 001 §6 system with the documented parameters (``p`` overrides them)."""
    l1, l2, l3, l4, l5, c = (p[k] for k in ("l1", "l2", "l3", "l4", "l5", "c"))
    L3 = l1 + l2 + l3
    at = lambda x, y, z: lie.se3(p=(x, y, z))  # noqa: E731
    bodies = [
        Body("B1", p["m1"], np.diag(p["J1"]), at(0, 0, 0)),
        Body("B2", p["m2"], _rod(p["m2"], l2, p["r2"]), at(0, l1 + l2 / 2, 0)),
        Body("B3", p["m3"], _rod(p["m3"], l3, p["r3"]), at(0, l1 + l2 + l3 / 2, 0)),
        Body("B4", p["m4"], _rod(p["m4"], 2 * l4, p["r4"]), at(c, L3 + l4, 0)),
        Body("B5", p["m5"], _rod(p["m5"], 2 * l5, p["r5"]), at(-c, L3 + l5, 0)),
    ]
    joints = [
        Joint("J1", J.free("YXZ"), -1, 0, at(0, 0, 0)),
        Joint("J2", J.spherical("XYZ"), 0, 1, at(0, l1, 0)),
        Joint("J3", J.revolute((1, 0, 0)), 1, 2, at(0, l1 + l2, 0)),
        Joint("J4", J.revolute((1, 0, 0)), 2, 3, at(c, L3, 0)),
        Joint("J5", J.revolute((1, 0, 0)), 2, 4, at(-c, L3, 0)),
    ]
    return MultibodyModel(bodies, joints, gravity=(0, 0, 0), name="spacecraft6dof")


def base_rates_for_momentum(model: MultibodyModel, q: np.ndarray, shape_rates: np.ndarray,
                            mu: np.ndarray, base_dof: int = 6) -> np.ndarray:
    """Full coordinate velocity whose total spatial momentum is ``mu``, given the shape rates.

    The momentum is linear in the velocity, ``Pi = A_base vb + A_shape vs``;
    with the base a free joint, ``A_base`` is the 6x6 locked inertia
    composed with the base chart's tangent map and is invertible.
    """
    kin = kinematics(model, q)
    cols = np.stack([spatial_momentum(model, q, e, kin=kin) for e in np.eye(model.D)], axis=1)
    vs = np.asarray(shape_rates, float)
    vb = np.linalg.solve(cols[:, :base_dof], np.asarray(mu, float) - cols[:, base_dof:] @ vs)
    return np.concatenate([vb, vs])


def spacecraft6dof(mu1: float = 5.0, mu2: float = 20.0, mu=None) -> Scenario:
    """seed-001 §6 at mu = [0 mu1 0 mu2 0 0] with the arm swinging (2 s by default)."""
    model = spacecraft_model()
    mu = np.array([0.0, mu1, 0.0, mu2, 0.0, 0.0]) if mu is None else np.asarray(mu, float)
    q0 = np.zeros(model.D)
    q0[:6] = [0.1, -0.2, 0.05, 0.2, -0.1, 0.3]
    q0[6:] = [0.3, -0.2, 0.4, 0.6, 0.2, -0.3]
    shape_rates = np.array([0.4, -0.3, 0.5, 0.8, 0.6, -0.7])
    v0 = base_rates_for_momentum(model, q0, shape_rates, mu)
    return Scenario("spacecraft6dof", "paper 001 §6: spacecraft with a spherical + 3 revolute arm, "
                    "mu = [0 mu1 0 mu2 0 0]", model, q0, v0, duration=2.0, params={"mu": mu.tolist(), **PARAMS})


register_scenario("spacecraft6dof", spacecraft6dof)
