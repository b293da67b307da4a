"""Systems with a second symmetry (paper 001 §5.1-5.2): a shape joint whose left action commutes with Q_1.

The centraliser of Q_1 in SE(3) is what 001 Proposition 5.6 offers: for Q_1 =
SE(2) (the plane XY) it is only the translation along Z, for Q_1 = R along Z
it is SE(2) x R, for a rotation about Z it is SO(2) x R about the same axis.
Each system below puts such a joint second, so that N = (that joint's group)
acts on the first-reduced space by left translation, and chooses the
remaining joints (axes off the plane, COMs off the axes, tilted inertias) so
that nothing else is symmetric.  They are not registered in the scenario
table (that table lives in ``scenarios/__init__.py``); tests build them
directly.

* :func:`mast_robot` - a free-floating SE(2) base (zero gravity: a telescoping
  mast normal to the plane would otherwise lift mass against gravity) with a
  prismatic mast along Z and a two-link arm on its top.  At a planar momentum
  with a linear part, G_mu = R (two orbit coordinates q~_1), and N = R (the
  mast) with N_theta = N.  E_mu is basic: moving the mast creates neither
  in-plane momentum nor angular momentum about a vertical axis.
* :func:`elevator_robot` - a base on a vertical slide (prismatic Z, zero
  gravity) carrying a planar carriage (SE(2)) and a two-link arm: G = G_mu = R,
  N = SE(2) and, at a momentum with a linear part, N_theta = R (two orbit
  coordinates q~_2).  E_mu is basic for the same reason (planar motions of the
  carriage create no vertical momentum).
* :func:`disc_cart` - paper 001's own example, "a planar cart moving on a
  rotating disc": a disc on a vertical revolute joint, a planar cart (SE(2)) on
  it and a two-link arm, gravity along -Z.  N = SO(2), the rotations of the
  cart about the disc's axis, a proper subgroup of the cart's SE(2) (the cart
  joint is re-charted as n s(c), c its position).  E_mu is basic only at
  mu = 0: spinning the cart about the axis carries angular momentum that
  depends on where the cart is, so at mu != 0 the reduction is refused.
* :func:`gantry` - a cart on a rail along X, a trolley on it moving in the
  horizontal plane (prismatic R^2) and a two-link pendulum, gravity along -Z:
  G = R, N = R^2, both abelian.  Moving the trolley along the rail does
  carry rail momentum (A zeta = m_sub / m_tot != 0), but a constant one, so E_mu
  is still basic and the first-reduced N momentum differs from the full
  system's by the constant <mu, A zeta>.
"""
from __future__ import annotations

import numpy as np

from redham.reduction import joints as J, lie
from redham.reduction.model import Body, Joint, MultibodyModel, kinematics, spatial_momentum

from .base import Scenario


def _inertia(diag, rpy) -> np.ndarray:
    """A principal inertia turned by roll-pitch-yaw (so that the COM frame's J is not diagonal)."""
    R = lie.axis_rotation("Z", rpy[2]) @ lie.axis_rotation("Y", rpy[1]) @ lie.axis_rotation("X", rpy[0])
    return R @ np.diag(diag) @ R.T


def _at(x, y, z) -> np.ndarray:
    return lie.se3(p=(x, y, z))


def _momentum_columns(model: MultibodyModel, q: np.ndarray) -> np.ndarray:
    kin = kinematics(model, q)
    return np.stack([spatial_momentum(model, q, e, kin=kin) for e in np.eye(model.D)], axis=1)


def mast_model() -> MultibodyModel:
    bodies = [
        Body("base", 30.0, _inertia([2.0, 2.6, 4.1], [0.0, 0.0, 0.3]), _at(0.0, 0.0, 0.0)),
        Body("mast", 4.0, _inertia([0.05, 0.06, 0.01], [0.1, -0.2, 0.0]), _at(0.25, 0.10, 0.35)),
        Body("upper", 3.0, _inertia([0.07, 0.01, 0.065], [0.2, 0.1, -0.3]), _at(0.27, 0.35, 0.62)),
        Body("fore", 2.0, _inertia([0.02, 0.035, 0.03], [-0.3, 0.2, 0.4]), _at(0.42, 0.63, 0.66)),
    ]
    joints = [
        Joint("base_planar", J.planar(), -1, 0, np.eye(4)),
        Joint("mast_slide", J.prismatic((0, 0, 1)), 0, 1, _at(0.25, 0.10, 0.05)),
        Joint("shoulder", J.revolute((1.0, 0.2, 0.0)), 1, 2, _at(0.25, 0.10, 0.60)),
        Joint("elbow", J.revolute((0.3, 0.1, 1.0)), 2, 3, _at(0.27, 0.60, 0.62)),
    ]
    return MultibodyModel(bodies, joints, gravity=(0.0, 0.0, 0.0), name="mast-robot")


def mast_robot(linear=(1.5, -0.8), angular: float = 2.0) -> Scenario:
    """The mast robot with in-plane linear momentum ``linear`` and angular momentum ``angular`` about Z."""
    model = mast_model()
    q0 = np.array([0.1, -0.2, 0.3, 0.05, 0.6, -0.8])
    shape_rates = np.array([0.3, 0.7, -0.9])
    cols = _momentum_columns(model, q0)
    rows = [0, 1, 5]
    vb = np.linalg.solve(cols[rows][:, :3], np.array([*linear, angular]) - cols[rows][:, 3:] @ shape_rates)
    return Scenario("mast-robot", "free-floating SE(2) base, prismatic mast along the plane's normal, "
                    "two-link arm; N = the mast's R", model, q0, np.concatenate([vb, shape_rates]),
                    duration=5.0, params={"linear_momentum": list(linear), "angular_momentum": angular,
                                          "second_symmetry_joint": "mast_slide"})


def elevator_model() -> MultibodyModel:
    bodies = [
        Body("slide", 20.0, _inertia([1.0, 1.2, 1.5], [0.0, 0.0, 0.0]), _at(0.0, 0.0, 0.0)),
        Body("carriage", 8.0, _inertia([0.20, 0.25, 0.35], [0.1, 0.0, 0.2]), _at(0.15, -0.10, 0.15)),
        Body("upper", 3.0, _inertia([0.07, 0.01, 0.065], [0.2, -0.1, 0.3]), _at(0.22, 0.25, 0.35)),
        Body("fore", 2.0, _inertia([0.02, 0.035, 0.03], [0.3, 0.2, -0.4]), _at(0.36, 0.55, 0.31)),
    ]
    joints = [
        Joint("slide_z", J.prismatic((0, 0, 1)), -1, 0, np.eye(4)),
        Joint("carriage_planar", J.planar(), 0, 1, _at(0.0, 0.0, 0.10)),
        Joint("shoulder", J.revolute((1.0, 0.0, 0.3)), 1, 2, _at(0.20, 0.00, 0.30)),
        Joint("elbow", J.revolute((0.0, 0.4, 1.0)), 2, 3, _at(0.20, 0.50, 0.30)),
    ]
    return MultibodyModel(bodies, joints, gravity=(0.0, 0.0, 0.0), name="elevator-robot")


def elevator_robot() -> Scenario:
    """The elevator robot with every joint moving; theta has a linear part, so N_theta = R."""
    model = elevator_model()
    q0 = np.array([0.1, 0.2, -0.1, 0.4, 0.5, -0.7])
    v0 = np.array([0.4, 0.3, -0.2, 0.8, 0.9, -0.6])
    return Scenario("elevator-robot", "vertical slide, planar carriage, two-link arm; N = the carriage's SE(2)",
                    model, q0, v0, duration=5.0, params={"second_symmetry_joint": "carriage_planar"})


def disc_model() -> MultibodyModel:
    """The disc, the cart on it, and a two-link arm hanging from the cart (through a slot at the rim)."""
    bodies = [
        Body("disc", 10.0, np.diag([0.6, 0.6, 1.2]), _at(0.0, 0.0, 0.0)),
        Body("cart", 5.0, _inertia([0.05, 0.08, 0.10], [0.0, 0.1, 0.3]), _at(0.30, 0.10, 0.10)),
        Body("upper", 2.0, _inertia([0.04, 0.045, 0.005], [0.1, 0.0, 0.2]), _at(0.31, 0.12, -0.15)),
        Body("fore", 1.0, _inertia([0.01, 0.002, 0.011], [0.2, -0.1, 0.1]), _at(0.30, 0.30, -0.42)),
    ]
    joints = [
        Joint("disc_axis", J.revolute((0, 0, 1)), -1, 0, np.eye(4)),
        Joint("cart_planar", J.planar(), 0, 1, _at(0.0, 0.0, 0.05)),
        Joint("shoulder", J.revolute((0.0, 1.0, 0.2)), 1, 2, _at(0.30, 0.10, 0.05)),
        Joint("elbow", J.revolute((1.0, 0.0, 0.1)), 2, 3, _at(0.30, 0.12, -0.40)),
    ]
    return MultibodyModel(bodies, joints, gravity=(0.0, 0.0, -9.81), name="disc-cart")


def disc_cart(mu: float = 0.0) -> Scenario:
    """The disc and cart with total angular momentum ``mu`` about the disc's axis (the disc's rate solves it)."""
    model = disc_model()
    q0 = np.array([0.2, 0.3, 0.1, -0.4, 0.3, -0.5])
    shape_rates = np.array([0.2, -0.3, 0.6, 0.4, -0.5])
    cols = _momentum_columns(model, q0)
    vb = (mu - cols[5, 1:] @ shape_rates) / cols[5, 0]
    return Scenario("disc-cart", "paper 001 §5.1: a planar cart with a two-link arm on a rotating disc, "
                    "gravity along -Z; N = SO(2) about the disc's axis", model, q0,
                    np.concatenate([[vb], shape_rates]), duration=5.0,
                    params={"mu": mu, "second_symmetry_joint": "cart_planar",
                            "second_symmetry_generator": [0, 0, 0, 0, 0, 1]})


def gantry_model() -> MultibodyModel:
    bodies = [
        Body("rail_cart", 15.0, _inertia([0.5, 0.7, 0.9], [0.0, 0.0, 0.2]), _at(0.0, 0.0, 0.0)),
        Body("trolley", 4.0, _inertia([0.05, 0.06, 0.08], [0.1, 0.0, 0.0]), _at(0.10, 0.05, 0.0)),
        Body("upper", 2.0, _inertia([0.04, 0.045, 0.005], [0.1, 0.0, 0.2]), _at(0.12, 0.07, -0.30)),
        Body("hook", 1.0, _inertia([0.01, 0.002, 0.011], [0.2, -0.1, 0.1]), _at(0.10, 0.25, -0.62)),
    ]
    joints = [
        Joint("rail", J.prismatic((1, 0, 0)), -1, 0, np.eye(4)),
        Joint("trolley_xy", J.prismatic2((0, 0, 1)), 0, 1, _at(0.0, 0.0, -0.05)),
        Joint("hinge1", J.revolute((0.1, 1.0, 0.0)), 1, 2, _at(0.10, 0.05, -0.05)),
        Joint("hinge2", J.revolute((1.0, 0.0, 0.2)), 2, 3, _at(0.12, 0.08, -0.60)),
    ]
    return MultibodyModel(bodies, joints, gravity=(0.0, 0.0, -9.81), name="gantry")


def gantry() -> Scenario:
    model = gantry_model()
    return Scenario("gantry", "rail cart, planar trolley, two-link pendulum, gravity along -Z; N = the trolley's R^2",
                    model, np.array([0.1, 0.2, -0.1, 0.4, -0.3]), np.array([0.5, -0.3, 0.4, 0.6, -0.5]),
                    duration=5.0, params={"second_symmetry_joint": "trolley_xy"})
