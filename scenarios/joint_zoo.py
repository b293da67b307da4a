"""A free-floating tree with every registered joint type (except ``fixed``) at least once, zero gravity.

``fixed`` is left out because a URDF welds merge into their parent body
(:mod:`redham.reduction.urdf`); every other type of :data:`redham.reduction.joints.JOINT_TYPES`
appears once, including the products of subgroups (``universal`` = SO(2) x
SO(2), ``ball_bearing`` = R^2 x SO(3), ``free`` = R^3 x SO(3) at the root).
Engines that cannot represent a joint (MuJoCo and PyBullet have no helical
joint) report the whole scenario ``unsupported`` with the reason; that is
the adapters' job.

Tree (``TREE``: body, parent, joint type and parameters, joint position in
the parent's COM frame at q = 0 (all frames start parallel to the world),
COM offset from the joint, mass, box half-extents):

    hub (free, chart YXZ)                      6 kg, 0.5 x 0.4 x 0.3 m box
    +- arm      revolute about z               1.5 kg     +- slider  prismatic along x   1.0 kg
    |                                                     |  +- screw  helical x, 0.05 m/rad 0.6 kg
    +- sleeve   cylindrical about y            1.2 kg     +- cardan  universal (x, y)    0.8 kg
    |                                                        +- ball   spherical XYZ     0.5 kg
    +- skate    prismatic2, normal z           1.0 kg     +- puck    planar              0.7 kg
    +- gantry   prismatic3                     1.1 kg     +- drill   helical_planar, 0.04 m/rad 0.6 kg
    +- stage    planar_prismatic               0.9 kg     +- bearing ball_bearing XYZ    0.5 kg

13 bodies, 36 coordinates, 16.4 kg.  Inertias are solid boxes of the given
half-extents ``(a, b, c)``: ``m (b^2 + c^2) / 3`` etc. (for full sides 2a, 2b, 2c).

Initial state: the hub at (0.1, -0.2, 0.05) m with angles (0.2, -0.1, 0.3) rad;
every shape coordinate at ``0.3 sin(k + 1)`` (rad or 0.1 x that in m for a
translation), its rate ``0.6 cos(1.7 k + 0.5)`` (rad/s, or 0.1 x that in m/s); the
hub's chart rates ``(0.3, -0.2, 0.1, 0.25, -0.2, 0.3)``.  Angles stay well
inside the Euler charts' regular sets and prismatic coordinates move a few cm
over the 2 s horizon.  The hub's linear rates are large enough that the
reduced reference's section is well conditioned at the start: with (0.05, -0.04,
0.03) m/s the smallest singular value of its KKS block is 5e-4 (0.72 with
these) and DOP853 needs 80 s for the first 0.1 s.
"""
from __future__ import annotations

import numpy as np

from redham.reduction import joints as J, lie
from redham.reduction.model import Body, Joint, MultibodyModel

from .base import Scenario, register_scenario

#: (body, parent, joint type, joint params, joint position in the parent COM frame, COM offset from the
#: joint, mass, box half-extents).  The hub's joint is at the world origin.
TREE = [
    ("hub", None, "free", {"order": "YXZ"}, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 6.0, (0.25, 0.20, 0.15)),
    ("arm", "hub", "revolute", {"axis": (0, 0, 1)}, (0.25, 0.0, 0.0), (0.15, 0.0, 0.0), 1.5, (0.15, 0.03, 0.03)),
    ("slider", "arm", "prismatic", {"axis": (1, 0, 0)}, (0.15, 0.0, 0.0), (0.08, 0.0, 0.0), 1.0, (0.08, 0.025, 0.025)),
    ("screw", "slider", "helical", {"axis": (1, 0, 0), "pitch": 0.05}, (0.08, 0.0, 0.0), (0.05, 0.0, 0.0), 0.6,
     (0.05, 0.02, 0.02)),
    ("sleeve", "hub", "cylindrical", {"axis": (0, 1, 0)}, (0.0, 0.20, 0.0), (0.0, 0.12, 0.0), 1.2, (0.03, 0.12, 0.03)),
    ("cardan", "sleeve", "universal", {"axis1": (1, 0, 0), "axis2": (0, 1, 0)}, (0.0, 0.12, 0.0), (0.0, 0.0, 0.10),
     0.8, (0.02, 0.02, 0.10)),
    ("ball", "cardan", "spherical", {"order": "XYZ"}, (0.0, 0.0, 0.10), (0.0, 0.0, 0.06), 0.5, (0.04, 0.03, 0.06)),
    ("skate", "hub", "prismatic2", {"normal": (0, 0, 1)}, (0.0, 0.0, 0.15), (0.0, 0.0, 0.04), 1.0, (0.08, 0.06, 0.04)),
    ("puck", "skate", "planar", {}, (0.0, 0.0, 0.04), (0.05, 0.0, 0.02), 0.7, (0.05, 0.05, 0.02)),
    ("gantry", "hub", "prismatic3", {}, (-0.25, 0.0, 0.0), (-0.06, 0.0, 0.0), 1.1, (0.06, 0.05, 0.05)),
    ("drill", "gantry", "helical_planar", {"pitch": 0.04}, (-0.06, 0.0, 0.0), (0.0, 0.0, -0.05), 0.6,
     (0.02, 0.02, 0.05)),
    ("stage", "hub", "planar_prismatic", {}, (0.0, -0.20, 0.0), (0.0, -0.05, 0.0), 0.9, (0.06, 0.05, 0.04)),
    ("bearing", "stage", "ball_bearing", {"order": "XYZ"}, (0.0, -0.05, 0.0), (0.0, -0.04, 0.0), 0.5,
     (0.03, 0.04, 0.03)),
]

HUB_Q0 = np.array([0.1, -0.2, 0.05, 0.2, -0.1, 0.3])
HUB_V0 = np.array([0.3, -0.2, 0.1, 0.25, -0.2, 0.3])


def _box(m: float, half) -> np.ndarray:
    a, b, c = half
    return m / 3.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


def joint_zoo_model() -> MultibodyModel:
    """The documented tree; COM and joint frames parallel to the world at q = 0."""
    index = {name: k for k, (name, *_rest) in enumerate(TREE)}
    com_world: dict[str, np.ndarray] = {}
    bodies, joints = [], []
    for k, (name, parent, jt, params, at, off, m, half) in enumerate(TREE):
        base = np.zeros(3) if parent is None else com_world[parent]
        joint_pos = base + np.asarray(at, float)
        com_world[name] = joint_pos + np.asarray(off, float)
        bodies.append(Body(name, m, _box(m, half), lie.se3(p=com_world[name])))
        joints.append(Joint(f"{name}_{jt}", J.joint_type(jt, **params), -1 if parent is None else index[parent], k,
                            lie.se3(p=joint_pos)))
    return MultibodyModel(bodies, joints, gravity=(0.0, 0.0, 0.0), name="joint-zoo")


def joint_zoo_state(model: MultibodyModel) -> tuple[np.ndarray, np.ndarray]:
    """The documented initial state: hub pose and rates, then a fixed pattern over the shape coordinates."""
    q0, v0 = np.zeros(model.D), np.zeros(model.D)
    q0[:6], v0[:6] = HUB_Q0, HUB_V0
    for a in range(6, model.D):
        k = a - 6
        translational = np.linalg.norm(model.basis[a, 3:]) == 0.0
        scale = 0.1 if translational else 1.0
        q0[a] = scale * 0.3 * np.sin(k + 1.0)
        v0[a] = scale * 0.6 * np.cos(1.7 * k + 0.5)
    return q0, v0


def joint_zoo() -> Scenario:
    model = joint_zoo_model()
    q0, v0 = joint_zoo_state(model)
    types = sorted({j.type.name for j in model.joints})
    return Scenario("joint-zoo", "free-floating tree with one joint of every registered type but fixed "
                    f"({', '.join(types)}), zero gravity", model, q0, v0, duration=2.0,
                    params={"joint_types": types})


register_scenario("joint-zoo", joint_zoo)
