"""Pinocchio as an outside oracle: the same multibody system built on both sides, and the maps between
the reference's chart coordinates and Pinocchio's configuration and velocity.

Frames.  Every reference joint J_i becomes one Pinocchio joint whose frame is
J_i's joint frame: its placement in the parent joint's frame is
``r_{p,0}^-1 r_{i,0}`` (world for a root) and its motion is the chart's
``y_i(theta_i)``; body B_i's inertia is attached in that frame,
``pin.Inertia(m, lever, I)`` with the COM frame ``c = r_{i,0}^-1 r_cm,i``,
``lever = c.p`` and ``I = c.R J c.R^T`` (Pinocchio's rotational inertia is
about the COM, in the joint frame's axes).

Velocities.  Pinocchio's joint velocity is a linear image of the joint's
twist in its own (child) frame: ``w = S(q) v_pin`` with ``S`` its motion
subspace in that frame.  Ours is ``w = T^Y(theta) thetadot``, so
``v_pin = S^+ T^Y thetadot =: B thetadot`` (exact where the two joints move
alike, which :func:`velocity_map` checks) and ``M_ours = B^T M_pin B``.
FreeFlyer: ``S = I6``, the root frame's body (v, w), so ``B = T^Y``;
Spherical: ``S = [0; I3]``, the child-frame angular velocity.

Two ways to build the Pinocchio side from a reference model:

* ``native``: Pinocchio's own joint for each type that has a one-to-one
  counterpart (FreeFlyer, Spherical, Translation, Planar, RevoluteUnaligned,
  PrismaticUnaligned, HelicalUnaligned, Universal); configurations are
  converted (quaternions, (cos, sin)) and B is as above.
* ``composite``: every joint as a ``JointModelComposite`` of one revolute,
  prismatic or helical joint per basis twist of our chart, so Pinocchio's
  configuration and velocity *are* our theta and thetadot (``B = I``) and
  Pinocchio computes the chart's tangent map itself: this checks ``T^Y`` too.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from redham.reduction import lie
from redham.reduction.model import MultibodyModel, joint_values, kinematics


@dataclass
class PinSide:
    """A Pinocchio model of a reference model and which Pinocchio joint carries each reference joint."""

    model: pin.Model
    data: pin.Data
    jid: list[int]            # Pinocchio joint id of reference joint i
    identity_chart: bool      # True when q_pin = theta and v_pin = thetadot (composite joints)

    def idx_q(self, i: int) -> slice:
        j = self.model.joints[self.jid[i]]
        return slice(j.idx_q, j.idx_q + j.nq)

    def idx_v(self, i: int) -> slice:
        j = self.model.joints[self.jid[i]]
        return slice(j.idx_v, j.idx_v + j.nv)


def native_joint(jt):
    p = jt.params
    return {
        "free": lambda: pin.JointModelFreeFlyer(),
        "spherical": lambda: pin.JointModelSpherical(),
        "prismatic3": lambda: pin.JointModelTranslation(),
        "planar": lambda: pin.JointModelPlanar(),
        "revolute": lambda: pin.JointModelRevoluteUnaligned(np.array(p.get("axis", (0, 0, 1)), float)),
        "prismatic": lambda: pin.JointModelPrismaticUnaligned(np.array(p.get("axis", (0, 0, 1)), float)),
        "helical": lambda: pin.JointModelHelicalUnaligned(np.array(p.get("axis", (0, 0, 1)), float),
                                                          float(p.get("pitch", 0.1))),
        "universal": lambda: pin.JointModelUniversal(np.array(p["axis1"], float), np.array(p["axis2"], float)),
    }.get(jt.name, lambda: None)()


#: Reference joint types with a one-to-one Pinocchio joint (see :func:`native_joint`).
NATIVE_TYPES = ("free", "spherical", "prismatic3", "planar", "revolute", "prismatic", "helical", "universal")


def composite_joint(jt):
    """One Pinocchio 1-d.o.f. joint per basis twist (v, w) of the chart, in chart order."""
    jc = pin.JointModelComposite()
    for xi in jt.basis:
        v, w = xi[:3], xi[3:]
        nv, nw = np.linalg.norm(v), np.linalg.norm(w)
        if nw < 1e-15:
            assert abs(nv - 1) < 1e-12, "prismatic basis twists are unit translations"
            jm = pin.JointModelPrismaticUnaligned(v.copy())
        elif nv < 1e-15:
            assert abs(nw - 1) < 1e-12
            jm = pin.JointModelRevoluteUnaligned(w.copy())
        else:
            pitch = float(v @ w)
            if np.linalg.norm(v - pitch * w) > 1e-12 or abs(nw - 1) > 1e-12:
                raise NotImplementedError(f"basis twist {xi} is not a screw about its own axis")
            jm = pin.JointModelHelicalUnaligned(w.copy(), pitch)
        jc.addJoint(jm, pin.SE3.Identity())
    return jc


def to_se3(g: np.ndarray) -> pin.SE3:
    return pin.SE3(np.array(g[:3, :3]), np.array(g[:3, 3]))


def build(ref: MultibodyModel, composite: bool = False) -> PinSide:
    """The Pinocchio model of ``ref`` joint by joint (native joints, or composites of 1-d.o.f. joints)."""
    pm = pin.Model()
    pm.gravity = pin.Motion(np.asarray(ref.gravity, float), np.zeros(3))
    jid = [0] * ref.N
    for i in depth_first(ref):
        jnt = ref.joints[i]
        jm = composite_joint(jnt.type) if composite else native_joint(jnt.type)
        if jm is None:
            raise NotImplementedError(f"no native Pinocchio joint for {jnt.type.name!r}")
        parent_pose = np.eye(4) if jnt.parent < 0 else ref.joints[jnt.parent].pose
        parent_id = 0 if jnt.parent < 0 else jid[jnt.parent]
        k = pm.addJoint(parent_id, jm, to_se3(lie.se3_inv(parent_pose) @ jnt.pose), jnt.name)
        c = lie.se3_inv(jnt.pose) @ ref.r_cm[i]
        body = ref.bodies[i]
        pm.appendBodyToJoint(k, pin.Inertia(body.mass, c[:3, 3].copy(), c[:3, :3] @ body.inertia @ c[:3, :3].T),
                             pin.SE3.Identity())
        jid[i] = k
    return PinSide(pm, pm.createData(), jid, composite)


def depth_first(ref: MultibodyModel) -> list[int]:
    """Our joints in depth-first order.  Pinocchio's CRBA assumes every subtree occupies a contiguous
    range of velocity indices (``nvSubtree``); joints added in breadth-first order silently give a
    wrong mass matrix (its kinetic energy stays right), so the model must be built depth-first."""
    children = {i: [] for i in range(-1, ref.N)}
    for i, p in enumerate(ref.parent):
        children[int(p)].append(i)
    order, stack = [], list(reversed(children[-1]))
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(reversed(children[i]))
    return order


def from_urdf(ref: MultibodyModel, path: str, free_base: bool = True) -> PinSide:
    """Pinocchio's own URDF import (FreeFlyer root) matched to ``ref`` by joint name."""
    pm = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer()) if free_base else pin.buildModelFromUrdf(str(path))
    pm.gravity = pin.Motion(np.asarray(ref.gravity, float), np.zeros(3))
    jid = []
    for jnt in ref.joints:
        k = pm.getJointId(jnt.name)
        if k >= pm.njoints:
            raise KeyError(f"Pinocchio has no joint named {jnt.name!r}: {list(pm.names)}")
        jid.append(k)
    return PinSide(pm, pm.createData(), jid, False)


def configuration(side: PinSide, ref: MultibodyModel, q: np.ndarray) -> np.ndarray:
    """Pinocchio's configuration of the reference state ``q`` (same joint displacements ``y_i``)."""
    q = np.asarray(q, float)
    if side.identity_chart:
        out = np.empty(side.model.nq)
        for i in range(ref.N):
            out[side.idx_q(i)] = q[ref.coords(i)]
        return out
    ys, _ = joint_values(ref, q)
    out = np.empty(side.model.nq)
    for i in range(ref.N):
        jm = side.model.joints[side.jid[i]]
        kind = jm.shortname()
        y, th = ys[i], q[ref.coords(i)]
        if kind == "JointModelFreeFlyer":
            val = np.concatenate([y[:3, 3], pin.Quaternion(y[:3, :3]).coeffs()])      # x y z, qx qy qz qw
        elif kind == "JointModelSpherical":
            val = pin.Quaternion(y[:3, :3]).coeffs()
        elif kind == "JointModelTranslation":
            val = y[:3, 3]
        elif kind == "JointModelPlanar":
            val = np.array([y[0, 3], y[1, 3], y[0, 0], y[1, 0]])                     # x, y, cos, sin
        elif jm.nq == 2 and jm.nv == 1:                                                # unbounded revolute
            val = np.array([np.cos(th[0]), np.sin(th[0])])
        elif jm.nq == jm.nv == len(th):
            val = th
        else:
            raise NotImplementedError(kind)
        out[side.idx_q(i)] = val
    return out


def check_poses(side: PinSide, ref: MultibodyModel, q: np.ndarray, q_pin: np.ndarray) -> float:
    """Largest difference between Pinocchio's joint frames and ours (``X_i r_{i,0}``) in world."""
    pin.forwardKinematics(side.model, side.data, q_pin)
    kin = kinematics(ref, q)
    return max(float(np.abs(side.data.oMi[side.jid[i]].homogeneous - kin.X[i] @ ref.joints[i].pose).max())
               for i in range(ref.N))


def motion_subspaces(side: PinSide, ref: MultibodyModel, q_pin: np.ndarray) -> list[np.ndarray]:
    """Per reference joint, Pinocchio's motion subspace ``S`` (6, nv_i) in the joint's own frame."""
    pin.computeJointJacobians(side.model, side.data, q_pin)
    out = []
    for i in range(ref.N):
        Jl = pin.getJointJacobian(side.model, side.data, side.jid[i], pin.ReferenceFrame.LOCAL)
        out.append(Jl[:, side.idx_v(i)])
    return out


def velocity_map(side: PinSide, ref: MultibodyModel, q: np.ndarray, q_pin: np.ndarray,
                 range_tol: float = 1e-12) -> np.ndarray:
    """``B`` (nv, D) with ``v_pin = B thetadot``; identity for composite joints."""
    B = np.zeros((side.model.nv, ref.D))
    if side.identity_chart:
        for i in range(ref.N):
            B[side.idx_v(i), ref.coords(i)] = np.eye(ref.dof_of[i])
        return B
    _, Ts = joint_values(ref, q)
    for i, S in enumerate(motion_subspaces(side, ref, q_pin)):
        Bi, *_ = np.linalg.lstsq(S, Ts[i], rcond=None)
        resid = np.abs(S @ Bi - Ts[i]).max()
        if resid > range_tol:
            raise AssertionError(f"joint {ref.joints[i].name!r}: our joint twists leave Pinocchio's motion "
                                 f"subspace (residual {resid:.3g})")
        B[side.idx_v(i), ref.coords(i)] = Bi
    return B


def mass_matrix(side: PinSide, q_pin: np.ndarray) -> np.ndarray:
    """Pinocchio's CRBA mass matrix, symmetrised from the upper triangle it fills."""
    M = pin.crba(side.model, side.data, q_pin)
    return np.triu(M) + np.triu(M, 1).T


def random_configuration(rng: np.random.Generator, ref: MultibodyModel, spread: float = 1.0) -> np.ndarray:
    """Chart coordinates uniform in [-spread, spread] (Euler middle angles stay clear of +-pi/2)."""
    return rng.uniform(-spread, spread, ref.D)
