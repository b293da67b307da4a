"""PyBullet adapter: a reference model as generated URDF, states in the reference's charts.

Engine model.  Every tree of the model (bodies under one root joint) is one
PyBullet multibody loaded from a generated URDF with
``URDF_USE_INERTIA_FROM_FILE | URDF_MAINTAIN_LINK_ORDER`` into a private
``DIRECT`` client.  A URDF link frame is the body frame of engines/convert.py
(the joint frame); its ``<inertial>`` frame is the COM frame turned to the
principal axes of ``J_i`` (numpy's ``eigh``), with a diagonal tensor, so
PyBullet's own diagonalisation is the identity (checked at build).  A root
free joint is PyBullet's floating base; any other root joint hangs from a
massless, fixed ``world`` base link.  No collision or visual shapes; gravity is
the model's; linear, angular and joint damping are 0 for the base and every
link; every velocity motor is switched off (force 0, the multi-d.o.f. call for
spherical joints); the joint-speed clamp is raised; revolute joints are
``continuous`` and prismatic limits are empty (lower > upper), so no limit
constraint exists.

PyBullet's conventions (3.2.7, measured; see the module's conformance notes):

* base pose and velocity are those of the base *inertial* frame: position and
  orientation of the COM principal frame, COM velocity and angular velocity in
  world (``getBaseVelocity``);
* a spherical joint's quaternion and rate are expressed in the child's
  *inertial* frame: with ``Ib`` the inertial frame's rotation in the link
  frame, ``Q = Ib^T R_y Ib`` and ``u = Ib^T omega`` (omega in the link frame);
  its torque is the dual of that rate;
* ``calculateMassMatrix`` orders the base first as ``[omega, v_COM]`` in the
  base inertial frame (angular first), then the joints in link order; it takes
  3 numbers per spherical joint and validates no length;
* ``calculateMassMatrix`` is wrong as soon as a spherical joint's motion is
  coupled to a moving parent (free base, or a joint above it): its inverse-
  dynamics tree drops the joint's offset from the parent.  The forward dynamics
  (Featherstone) are right.  For such models :meth:`mass_matrix` therefore
  measures the inertia PyBullet actually simulates with, from the velocity
  response of one step to unit generalised impulses, and says so in
  ``mass_matrix_source``; ``calculate_mass_matrix_raw`` keeps the API's value;
* PyBullet's URDF ``planar`` joint is not usable: it drops the child's COM
  offset, exposes 2 of its 3 coordinates, ``computeDofCount`` returns -2 and
  ``calculateMassMatrix`` does not implement it.  Unsupported.
* the step is semi-implicit Euler and its velocity update is exactly linear in
  the step: ``u+ = u + h a(q, u)`` in the API's velocity coordinates.

Velocities.  The API's velocity of joint i is ``u_i = E_i(y_i) w_i`` with
``w_i`` the joint twist of engines/convert.py: ``E = [[R, -R c^], [0, R]]``
for the base (R the body-frame rotation, c the COM in the body frame),
``[0, Ib^T]`` for a spherical joint, the rate itself for revolute and
prismatic joints.  Accelerations use ``udot = E wdot + Edot w`` and ``wdot = T
thetaddot + Tdot thetadot`` (Maurer-Cartan, reduction/joints.py), exactly.
"""
from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

import pybullet
import pybullet_data  # noqa: F401  (installed with pybullet; imported so a broken install shows here)

from reduction import lie
from reduction.joints import JOINT_TYPES, JointType, Subgroup, euler_angles, joint_type
from reduction.model import MultibodyModel, joint_values

from . import convert
from .base import Integrator, JointSupport, Unsupported

#: Relative size below which a twist component counts as zero when classifying a joint.
_AXIS_TOL = 1e-12

#: Joint-speed clamp PyBullet applies (default 100 rad/s); raised far beyond any scenario.
_MAX_JOINT_VELOCITY = 1e10

_WORLD = "__redham_world__"

#: Step (s) of the probing steps behind accelerations() and the measured mass matrix.  PyBullet's
#: velocity update is exactly linear in the step (u+ = u + h a(q, u), measured to 1e-13 from h = 1e-6
#: to 1e-2), so a long probe only lowers the round-off of (u+ - u)/h; the state is restored after.
_PROBE_STEP = 1.0

_INTEGRATORS = {
    "euler": Integrator("euler", 1, True, 1e-3, "PyBullet's only scheme: semi-implicit Euler, fixed step "
                                                 "(velocity update exactly linear in the step)"),
}


# --------------------------------------------------------------------------- chart helpers

def _axis_rotation(a: np.ndarray, t: float) -> np.ndarray:
    """Rodrigues' rotation about the unit axis ``a`` by ``t`` (scalar arithmetic, no batching)."""
    c, s = np.cos(t), np.sin(t)
    x, y, z = a
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return c * np.eye(3) + s * K + (1.0 - c) * np.outer(a, a)


class _Euler:
    """An Euler-angle SO(3) factor ``R = R_{a1}(t1) R_{a2}(t2) R_{a3}(t3)`` (axes in the moving frame).

    The chart of reduction/joints.py in scalar closed forms (its batched kernels are
    too slow to call per step).
    """

    def __init__(self, f: Subgroup):
        self.axes = np.array(f.basis[:, 3:], float)
        name = f.name
        self.order = name[name.index("[") + 1:-1] if "[" in name else None
        if self.order is None or not np.allclose(self.axes, np.eye(3)[["XYZ".index(c) for c in self.order]]):
            self.order = None

    def tangent(self, th: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``R`` and ``T`` (3x3) with body angular velocity ``omega = T thetadot``."""
        R1, R2, R3 = (_axis_rotation(a, t) for a, t in zip(self.axes, th))
        T = np.column_stack([(R2 @ R3).T @ self.axes[0], R3.T @ self.axes[1], self.axes[2]])
        return R1 @ R2 @ R3, T

    def inverse(self, R: np.ndarray, guess: np.ndarray) -> np.ndarray:
        """Angles of ``R`` on the branch nearest ``guess`` (closed form, 2 pi unwrapping, Newton polish)."""
        guess = np.asarray(guess, float)
        th = guess.copy()
        if self.order is not None:
            a, b, c = euler_angles(R, self.order)
            best = None
            for cand in (np.array([a, b, c]), np.array([a + np.pi, np.pi - b, c + np.pi])):
                cand = cand + 2 * np.pi * np.round((guess - cand) / (2 * np.pi))
                if best is None or np.abs(cand - guess).max() < np.abs(best - guess).max():
                    best = cand
            th = best
        for _ in range(20):
            Rt, T = self.tangent(th)
            E = Rt.T @ R
            s = 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
            ns = np.linalg.norm(s)
            ang = np.arctan2(ns, 0.5 * (np.trace(E) - 1.0))
            r = s * (ang / ns) if ns > 1e-300 else s
            if np.linalg.norm(r) < 1e-15:
                break
            th = th + np.linalg.solve(T, r)
        return th


def _tangent_rate(T: np.ndarray, thetadot: np.ndarray) -> np.ndarray:
    """``Tdot thetadot = sum_{l<m} [T_l, T_m] thetadot_l thetadot_m`` (Maurer-Cartan, reduction/joints.py)."""
    out = np.zeros(6)
    for l in range(T.shape[1] - 1):
        if thetadot[l] != 0.0:
            out += thetadot[l] * lie.bracket(T[:, l], T[:, l + 1:] @ thetadot[l + 1:])
    return out


def _is_euler_factor(f: Subgroup) -> bool:
    return f.singular_coordinate is not None and f.dim == 3 and np.allclose(f.basis[:, :3], 0.0)


def classify(jt: JointType, root: bool) -> tuple[str, np.ndarray | None]:
    """PyBullet's joint for ``jt``: (kind, axis); raises ``Unsupported`` with the reason."""
    fs = jt.factors
    if jt.dof == 0:
        return "fixed", None
    if len(fs) == 2 and fs[0].dim == 3 and np.allclose(fs[0].basis, np.eye(6)[:3]) and _is_euler_factor(fs[1]):
        if root:
            return "base", None
        raise Unsupported(f"{jt.name} joint below another body: PyBullet's only 6-d.o.f. joint is the floating "
                          "base, and composing it through massless links is not PyBullet's documented model")
    if len(fs) == 1 and _is_euler_factor(fs[0]):
        return "spherical", None
    if jt.dof == 1:
        v, w = jt.basis[0, :3], jt.basis[0, 3:]
        nv, nw = np.linalg.norm(v), np.linalg.norm(w)
        if nw < _AXIS_TOL:
            if abs(nv - 1.0) > 1e-12:
                raise Unsupported(f"{jt.name} joint: a non-unit slide twist has no URDF prismatic joint")
            return "prismatic", v
        if nv < _AXIS_TOL * nw:
            if abs(nw - 1.0) > 1e-12:
                raise Unsupported(f"{jt.name} joint: a non-unit rotation twist has no URDF revolute joint")
            return "revolute", w
        raise Unsupported(f"{jt.name} joint: twist {jt.basis[0].tolist()} is a screw or an off-origin axis; "
                          "PyBullet has no helical joint")
    if jt.name == "planar":
        raise Unsupported("planar joint: PyBullet 3.2.7's URDF planar joint drops the child's COM offset, exposes "
                          "2 of its 3 coordinates, computeDofCount returns -2 and calculateMassMatrix does not "
                          "implement it; composing it through massless links is not PyBullet's documented model")
    raise Unsupported(f"{jt.name} joint ({' x '.join(f.name for f in fs)}): no single PyBullet joint; a chain of "
                      "massless intermediate links is refused (PyBullet treats mass 0 specially only for the "
                      "base, and a tiny mass would approximate the model)")


def _support() -> dict[str, JointSupport]:
    out = {}
    for name in JOINT_TYPES:
        try:
            kind, _ = classify(joint_type(name), root=True)
        except Unsupported as e:
            out[name] = JointSupport("unsupported", str(e))
            continue
        detail = {"fixed": "URDF fixed joint (a link of its own, not merged)",
                  "base": "the floating base, on a root body only; below another body unsupported",
                  "spherical": "URDF spherical joint (quaternion and rate in the child's inertial frame); "
                               "calculateMassMatrix is wrong with it, the mass matrix is measured from the dynamics",
                  "revolute": "URDF continuous joint", "prismatic": "URDF prismatic joint, limits empty"}[kind]
        out[name] = JointSupport("native", detail)
    return out


# --------------------------------------------------------------------------- URDF

def _f(x) -> str:
    return repr(float(x))


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF angles with ``R = R_z(yaw) R_y(pitch) R_x(roll)``."""
    pitch = np.arcsin(np.clip(-R[2, 0], -1.0, 1.0))
    return float(np.arctan2(R[2, 1], R[2, 2])), float(pitch), float(np.arctan2(R[1, 0], R[0, 0]))


def _origin(T: np.ndarray) -> str:
    r, p, y = _rpy(T[:3, :3])
    x = T[:3, 3]
    return f'<origin xyz="{_f(x[0])} {_f(x[1])} {_f(x[2])}" rpy="{_f(r)} {_f(p)} {_f(y)}"/>'


def _xyzw(q_wxyz: np.ndarray) -> list[float]:
    return [float(q_wxyz[1]), float(q_wxyz[2]), float(q_wxyz[3]), float(q_wxyz[0])]


def _rot_xyzw(q) -> np.ndarray:
    return lie.quaternion_to_rotation(np.array([q[3], q[0], q[1], q[2]]))


@dataclass
class _PbJoint:
    """Reference joint i as PyBullet sees it."""

    i: int
    kind: str                   # base, fixed, revolute, prismatic, spherical
    tree: int
    link: int = -1              # PyBullet link index (-1: the base)
    axis: np.ndarray | None = None
    euler: _Euler | None = None
    Ib: np.ndarray | None = None        # child's inertial (principal COM) frame in its body frame
    u: slice = field(default_factory=lambda: slice(0, 0))   # columns in the tree's API velocity vector (= mass-matrix order)
    nu: int = 0


@dataclass
class _Tree:
    bodies: list[int]
    fixed_base: bool
    bid: int = -1
    nu: int = 0
    joints: list[_PbJoint] = field(default_factory=list)
    links: list[int] = field(default_factory=list)      # PyBullet indices of the moving links


# --------------------------------------------------------------------------- simulation

class PybulletSimulation:
    """One private DIRECT client holding one multibody per tree of the model."""

    def __init__(self, model: MultibodyModel, integrator: str, dt: float):
        self.model = model
        self.integrator = integrator
        self.dt = float(dt)
        self._place = convert.placements(model)
        self._joints: list[_PbJoint] = []
        roots = [i for i, j in enumerate(model.joints) if j.parent < 0]
        tree_of = np.empty(model.N, int)
        for i, j in enumerate(model.joints):
            tree_of[i] = roots.index(i) if j.parent < 0 else tree_of[j.parent]
        self._trees = [_Tree([i for i in range(model.N) if tree_of[i] == t], False) for t in range(len(roots))]
        for i, j in enumerate(model.joints):
            kind, axis = classify(j.type, root=j.parent < 0)
            ev, Q = np.linalg.eigh(np.asarray(model.bodies[i].inertia, float))
            if np.linalg.det(Q) < 0:
                Q[:, 0] *= -1.0
            Ib = self._place[i].com_in_body.copy()
            Ib[:3, :3] = Ib[:3, :3] @ Q
            pj = _PbJoint(i, kind, int(tree_of[i]), axis=axis, Ib=Ib,
                          euler=_Euler(j.type.factors[-1]) if kind in ("base", "spherical") else None)
            self._joints.append(pj)
            self._trees[pj.tree].joints.append(pj)
        self._principal = [np.linalg.eigh(np.asarray(b.inertia, float))[0] for b in model.bodies]
        self._spherical = any(pj.kind == "spherical" for pj in self._joints)
        self._dyn: list = [None] * model.N
        self.cid = pybullet.connect(pybullet.DIRECT)
        if self.cid < 0:
            raise RuntimeError("PyBullet: cannot open a DIRECT client")
        try:
            self._setup()
        except Exception:
            self.close()
            raise
        self._link_in_body = np.stack([p.link_in_body for p in self._place])
        self._q_last = np.zeros(model.D)
        self.set_state(np.zeros(model.D), np.zeros(model.D))

    # ---------------------------------------------------------------- build
    def _urdf(self, tree: _Tree) -> str:
        model = self.model
        lines = [f'<robot name="{model.name}_tree{self._trees.index(tree)}">']
        root = tree.bodies[0]
        tree.fixed_base = self._joints[root].kind != "base"
        if tree.fixed_base:
            lines.append(f'<link name="{_WORLD}"><inertial><mass value="0"/>'
                         '<inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial></link>')
        for i in tree.bodies:
            b, ev, I = model.bodies[i], self._principal[i], self._joints[i].Ib
            lines.append(f'<link name="{b.name}"><inertial>{_origin(I)}<mass value="{_f(b.mass)}"/>'
                         f'<inertia ixx="{_f(ev[0])}" iyy="{_f(ev[1])}" izz="{_f(ev[2])}" '
                         'ixy="0" ixz="0" iyz="0"/></inertial></link>')
        for i in tree.bodies:
            pj, j = self._joints[i], model.joints[i]
            if pj.kind == "base":
                continue
            parent = _WORLD if j.parent < 0 else model.bodies[j.parent].name
            urdf_type = {"revolute": "continuous", "prismatic": "prismatic", "spherical": "spherical",
                         "fixed": "fixed"}[pj.kind]
            extra = ""
            if pj.kind == "spherical":
                extra += '<axis xyz="0 0 1"/>'   # unused by PyBullet; present so urdfdom does not warn
            if pj.axis is not None:
                a = pj.axis
                extra += f'<axis xyz="{_f(a[0])} {_f(a[1])} {_f(a[2])}"/>'
            if pj.kind == "prismatic":
                extra += '<limit lower="1" upper="-1" effort="0" velocity="0"/>'   # empty range: no limit
            lines.append(f'<joint name="{j.name}" type="{urdf_type}"><parent link="{parent}"/>'
                         f'<child link="{model.bodies[i].name}"/>{_origin(self._place[i].joint_in_parent)}'
                         f'{extra}</joint>')
        lines.append("</robot>")
        return "\n".join(lines)

    def _setup(self) -> None:
        c = self.cid
        pybullet.resetSimulation(physicsClientId=c)
        pybullet.setGravity(*map(float, self.model.gravity), physicsClientId=c)
        pybullet.setTimeStep(self.dt, physicsClientId=c)
        pybullet.setPhysicsEngineParameter(numSubSteps=0, physicsClientId=c)
        flags = pybullet.URDF_USE_INERTIA_FROM_FILE | pybullet.URDF_MAINTAIN_LINK_ORDER
        for tree in self._trees:
            text = self._urdf(tree)
            fd, path = tempfile.mkstemp(suffix=".urdf", prefix="redham_")
            try:
                with os.fdopen(fd, "w") as fh:
                    fh.write(text)
                tree.bid = pybullet.loadURDF(path, flags=flags, useFixedBase=tree.fixed_base, physicsClientId=c)
            finally:
                os.unlink(path)
            if tree.bid < 0:
                raise RuntimeError(f"PyBullet could not load the generated URDF of {self.model.name!r}")
            self._index_tree(tree)
            self._switch_off(tree)

    def _index_tree(self, tree: _Tree) -> None:
        c, bid, model = self.cid, tree.bid, self.model
        by_name = {}
        for k in range(pybullet.getNumJoints(bid, physicsClientId=c)):
            info = pybullet.getJointInfo(bid, k, physicsClientId=c)
            by_name[info[12].decode()] = (k, info[2], info[4])
        off = 0 if tree.fixed_base else 6
        for i in tree.bodies:
            pj = self._joints[i]
            if pj.kind == "base":
                pj.link, pj.u, pj.nu = -1, slice(0, 6), 6
                continue
            k, jtype, uidx = by_name[model.bodies[i].name]
            want = {"revolute": pybullet.JOINT_REVOLUTE, "prismatic": pybullet.JOINT_PRISMATIC,
                    "spherical": pybullet.JOINT_SPHERICAL, "fixed": pybullet.JOINT_FIXED}[pj.kind]
            if jtype != want:
                raise RuntimeError(f"PyBullet loaded joint {model.joints[i].name!r} as type {jtype}, not {want}")
            pj.link = k
            pj.nu = {"revolute": 1, "prismatic": 1, "spherical": 3, "fixed": 0}[pj.kind]
            start = uidx - 6 + off
            pj.u = slice(start, start + pj.nu)
        tree.links = [self._joints[i].link for i in tree.bodies if self._joints[i].nu and self._joints[i].link >= 0]
        tree.nu = off + sum(self._joints[i].nu for i in tree.bodies if self._joints[i].kind != "base")
        # PyBullet must have kept the principal inertial frames and diagonals exactly.
        for i in tree.bodies:
            pj = self._joints[i]
            info = pybullet.getDynamicsInfo(bid, pj.link, physicsClientId=c)
            R = _rot_xyzw(info[4])
            self._dyn[i] = (float(info[0]), np.array(info[2], float))   # PyBullet's own mass and inertia
            if (abs(info[0] - model.bodies[i].mass) > 1e-12 * model.bodies[i].mass
                    or np.abs(np.array(info[2]) - self._principal[i]).max() > 1e-12 * self._principal[i].max()
                    or np.abs(np.array(info[3]) - pj.Ib[:3, 3]).max() > 1e-12
                    or np.abs(R - pj.Ib[:3, :3]).max() > 1e-12):
                raise RuntimeError(f"PyBullet changed the inertia of body {model.bodies[i].name!r} on loading")

    def _switch_off(self, tree: _Tree) -> None:
        c, bid = self.cid, tree.bid
        for k in range(-1, pybullet.getNumJoints(bid, physicsClientId=c)):
            pybullet.changeDynamics(bid, k, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                                    maxJointVelocity=_MAX_JOINT_VELOCITY, physicsClientId=c)
        for i in tree.bodies:
            pj = self._joints[i]
            if pj.kind in ("revolute", "prismatic"):
                pybullet.setJointMotorControl2(bid, pj.link, pybullet.VELOCITY_CONTROL, targetVelocity=0.0,
                                               force=0.0, physicsClientId=c)
            elif pj.kind == "spherical":
                pybullet.setJointMotorControlMultiDof(bid, pj.link, pybullet.POSITION_CONTROL,
                                                      targetPosition=[0.0, 0.0, 0.0, 1.0],
                                                      targetVelocity=[0.0, 0.0, 0.0], positionGain=0.0,
                                                      velocityGain=0.0, force=[0.0, 0.0, 0.0], physicsClientId=c)

    # ---------------------------------------------------------------- conventions
    def _E(self, pj: _PbJoint, y: np.ndarray, w: np.ndarray | None = None):
        """``u = E w`` (API velocity of joint i from its twist) and, with ``w``, ``Edot w``."""
        if pj.kind in ("revolute", "prismatic"):
            return (np.concatenate([pj.axis, np.zeros(3)]) if pj.kind == "prismatic"
                    else np.concatenate([np.zeros(3), pj.axis]))[None, :], np.zeros(1)
        if pj.kind == "spherical":
            E = np.zeros((3, 6))
            E[:, 3:] = pj.Ib[:3, :3].T
            return E, np.zeros(3)
        R = (self.model.joints[pj.i].pose @ y)[:3, :3]
        c = pj.Ib[:3, 3]
        E = np.zeros((6, 6))
        E[:3, :3] = R
        E[:3, 3:] = -R @ lie.hat3(c)
        E[3:, 3:] = R
        if w is None:
            return E, None
        vb, wb = w[:3], w[3:]
        Edw = np.concatenate([R @ np.cross(wb, vb + np.cross(wb, c)), np.zeros(3)])
        return E, Edw

    def _joint_q(self, pj: _PbJoint, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint i's displacement and tangent map ``T`` at reference q (fast closed forms)."""
        sl = self.model.coords(pj.i)
        th = q[sl]
        if pj.kind == "fixed":
            return np.eye(4), np.zeros((6, 0))
        if pj.kind == "revolute":
            return lie.se3(_axis_rotation(pj.axis, th[0])), np.concatenate([np.zeros(3), pj.axis])[:, None]
        if pj.kind == "prismatic":
            return lie.se3(p=pj.axis * th[0]), np.concatenate([pj.axis, np.zeros(3)])[:, None]
        if pj.kind == "spherical":
            R, Ta = pj.euler.tangent(th)
            T = np.zeros((6, 3))
            T[3:] = Ta
            return lie.se3(R), T
        R, Ta = pj.euler.tangent(th[3:])
        T = np.zeros((6, 6))
        T[:3, :3] = R.T          # w = (R^T pdot, omega) for y = (R, p)
        T[3:, 3:] = Ta
        return lie.se3(R, th[:3]), T

    def _maps(self, q: np.ndarray, v: np.ndarray | None = None):
        """Per tree: ``B`` (API velocities = B thetadot) and, with v, ``Bdot thetadot`` = Edot w + E Tdot thetadot."""
        out = []
        for tree in self._trees:
            B = np.zeros((tree.nu, self.model.D))
            bdv = np.zeros(tree.nu)
            for i in tree.bodies:
                pj = self._joints[i]
                if pj.nu == 0:
                    continue
                sl = self.model.coords(i)
                y, T = self._joint_q(pj, q)
                w = None if v is None else T @ v[sl]
                E, Edw = self._E(pj, y, w)
                B[pj.u, sl] = E @ T
                if v is not None:
                    bdv[pj.u] = Edw + E @ _tangent_rate(T, v[sl])
            out.append((B, bdv))
        return out

    def _B(self, q: np.ndarray) -> np.ndarray:
        return np.concatenate([B for B, _ in self._maps(q)], axis=0)

    # ---------------------------------------------------------------- engine state
    def _read(self):
        """The API state: per joint (position data, velocity u) and the concatenated u of every tree."""
        c = self.cid
        pos, us = {}, []
        for tree in self._trees:
            u = np.zeros(tree.nu)
            for i in tree.bodies:
                pj = self._joints[i]
                if pj.kind == "base":
                    bp, bo = pybullet.getBasePositionAndOrientation(tree.bid, physicsClientId=c)
                    lv, av = pybullet.getBaseVelocity(tree.bid, physicsClientId=c)
                    pos[i] = (np.array(bp), np.array(bo))
                    u[0:3], u[3:6] = lv, av
                elif pj.kind in ("revolute", "prismatic"):
                    s = pybullet.getJointState(tree.bid, pj.link, physicsClientId=c)
                    pos[i] = s[0]
                    u[pj.u] = s[1]
                elif pj.kind == "spherical":
                    s = pybullet.getJointStateMultiDof(tree.bid, pj.link, physicsClientId=c)
                    pos[i] = np.array(s[0])
                    u[pj.u] = s[1]
                else:
                    pos[i] = None
            us.append(u)
        return pos, us

    def _engine_joints(self, pos, us):
        """Joint displacements ``y_i`` and twists ``w_i`` from the API state."""
        ys, ws = [None] * self.model.N, [None] * self.model.N
        for tree, u in zip(self._trees, us):
            for i in tree.bodies:
                pj = self._joints[i]
                if pj.kind == "fixed":
                    ys[i], ws[i] = np.eye(4), np.zeros(6)
                elif pj.kind == "revolute":
                    ys[i] = lie.se3(_axis_rotation(pj.axis, pos[i]))
                    ws[i] = np.concatenate([np.zeros(3), pj.axis * u[pj.u][0]])
                elif pj.kind == "prismatic":
                    ys[i] = lie.se3(p=pj.axis * pos[i])
                    ws[i] = np.concatenate([pj.axis * u[pj.u][0], np.zeros(3)])
                elif pj.kind == "spherical":
                    Ib = pj.Ib[:3, :3]
                    ys[i] = lie.se3(Ib @ _rot_xyzw(pos[i]) @ Ib.T)
                    ws[i] = np.concatenate([np.zeros(3), Ib @ u[pj.u]])
                else:
                    W = lie.se3(_rot_xyzw(pos[i][1]), pos[i][0])           # base inertial frame in world
                    X = W @ lie.se3_inv(pj.Ib)                              # body frame in world
                    ys[i] = lie.se3_inv(self.model.joints[i].pose) @ X
                    E, _ = self._E(pj, ys[i])
                    ws[i] = np.linalg.solve(E, u[pj.u])
        return ys, ws

    def _q_fast(self, pos) -> np.ndarray:
        """Reference coordinates from the API positions in closed form (for maps inside a step)."""
        q = self._q_last.copy()
        for pj in self._joints:
            sl = self.model.coords(pj.i)
            if pj.kind in ("revolute", "prismatic"):
                q[sl] = pos[pj.i]
            elif pj.kind == "spherical":
                Ib = pj.Ib[:3, :3]
                q[sl] = pj.euler.inverse(Ib @ _rot_xyzw(pos[pj.i]) @ Ib.T, q[sl])
            elif pj.kind == "base":
                W = lie.se3(_rot_xyzw(pos[pj.i][1]), pos[pj.i][0])
                y = lie.se3_inv(self.model.joints[pj.i].pose) @ W @ lie.se3_inv(pj.Ib)
                q[sl.start:sl.start + 3] = y[:3, 3]
                q[sl.start + 3:sl.stop] = pj.euler.inverse(y[:3, :3], q[sl.start + 3:sl.stop])
        self._q_last = q
        return q

    def _check(self, where: str) -> None:
        """Raise if any position or velocity PyBullet holds is not finite (a NaN or inf survives the sums)."""
        c, total = self.cid, 0.0
        for tree in self._trees:
            if not tree.fixed_base:
                bp, bo = pybullet.getBasePositionAndOrientation(tree.bid, physicsClientId=c)
                lv, av = pybullet.getBaseVelocity(tree.bid, physicsClientId=c)
                total += sum(bp) + sum(bo) + sum(lv) + sum(av)
            if tree.links:
                for s in pybullet.getJointStatesMultiDof(tree.bid, tree.links, physicsClientId=c):
                    total += sum(s[0]) + sum(s[1])
        if not math.isfinite(total):
            raise FloatingPointError(f"PyBullet: non-finite state after {where}")

    # ---------------------------------------------------------------- Protocol
    def set_state(self, q: np.ndarray, v: np.ndarray) -> None:
        q = np.asarray(q, float).copy()
        v = np.asarray(v, float)
        self.model.check_chart(q)
        c = self.cid
        maps = self._maps(q)
        for tree, (B, _) in zip(self._trees, maps):
            u = B @ v
            for i in tree.bodies:
                pj = self._joints[i]
                y, _ = self._joint_q(pj, q)
                if pj.kind == "base":
                    W = self.model.joints[i].pose @ y @ pj.Ib
                    pybullet.resetBasePositionAndOrientation(tree.bid, W[:3, 3].tolist(),
                                                             _xyzw(lie.rotation_to_quaternion(W[:3, :3])),
                                                             physicsClientId=c)
                    pybullet.resetBaseVelocity(tree.bid, u[0:3].tolist(), u[3:6].tolist(), physicsClientId=c)
                elif pj.kind in ("revolute", "prismatic"):
                    pybullet.resetJointState(tree.bid, pj.link, float(q[self.model.coords(i)][0]),
                                             float(u[pj.u][0]), physicsClientId=c)
                elif pj.kind == "spherical":
                    Ib = pj.Ib[:3, :3]
                    Qj = Ib.T @ y[:3, :3] @ Ib
                    pybullet.resetJointStateMultiDof(tree.bid, pj.link, _xyzw(lie.rotation_to_quaternion(Qj)),
                                                     u[pj.u].tolist(), physicsClientId=c)
        self._q_last = q

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        pos, us = self._read()
        ys, ws = self._engine_joints(pos, us)
        q, v = convert.coordinates_from_joint_poses(self.model, ys, ws, guess=self._q_last)
        self._q_last = q
        return q, v

    def _link_states(self):
        """Per body: (COM position, COM-frame quaternion xyzw, COM velocity, angular velocity), world."""
        c, out = self.cid, [None] * self.model.N
        for tree in self._trees:
            links = [self._joints[i].link for i in tree.bodies if self._joints[i].link >= 0]
            states = dict(zip(links, pybullet.getLinkStates(tree.bid, links, computeLinkVelocity=1,
                                                            computeForwardKinematics=1, physicsClientId=c)
                              if links else []))
            for i in tree.bodies:
                pj = self._joints[i]
                if pj.link < 0:
                    bp, bo = pybullet.getBasePositionAndOrientation(tree.bid, physicsClientId=c)
                    lv, av = pybullet.getBaseVelocity(tree.bid, physicsClientId=c)
                    out[i] = (bp, bo, lv, av)
                else:
                    s = states[pj.link]
                    out[i] = (s[0], s[1], s[6], s[7])
        return out

    def link_poses(self) -> np.ndarray:
        out = np.zeros((self.model.N, 4, 4))
        for i, (p, o, _, _) in enumerate(self._link_states()):
            W = lie.se3(_rot_xyzw(o), np.array(p))               # COM principal frame, world
            out[i] = W @ lie.se3_inv(self._joints[i].Ib) @ self._link_in_body[i]
        return out

    def com_positions(self) -> np.ndarray:
        return np.array([s[0] for s in self._link_states()], float)

    def _apply(self, q: np.ndarray, tau) -> None:
        """Generalised forces in reference coordinates -> PyBullet's duals of its API velocities (one step)."""
        if tau is None:
            return
        c = self.cid
        tau = np.asarray(tau, float)
        B = self._B(q)
        f = np.linalg.lstsq(B.T, tau, rcond=None)[0]    # tau_ref = B^T f; B is square and invertible
        r = 0
        for tree in self._trees:
            fu = f[r:r + tree.nu]
            r += tree.nu
            for i in tree.bodies:
                pj = self._joints[i]
                if pj.kind == "base":
                    bp, _ = pybullet.getBasePositionAndOrientation(tree.bid, physicsClientId=c)
                    pybullet.applyExternalForce(tree.bid, -1, fu[0:3].tolist(), list(bp), pybullet.WORLD_FRAME,
                                                physicsClientId=c)
                    pybullet.applyExternalTorque(tree.bid, -1, fu[3:6].tolist(), pybullet.WORLD_FRAME,
                                                 physicsClientId=c)
                elif pj.kind in ("revolute", "prismatic"):
                    pybullet.setJointMotorControl2(tree.bid, pj.link, pybullet.TORQUE_CONTROL,
                                                   force=float(fu[pj.u][0]), physicsClientId=c)
                elif pj.kind == "spherical":
                    pybullet.setJointMotorControlMultiDof(tree.bid, pj.link, pybullet.TORQUE_CONTROL,
                                                          force=fu[pj.u].tolist(), physicsClientId=c)

    def step(self, tau: np.ndarray | None = None) -> None:
        if tau is not None:
            pos, _ = self._read()
            self._apply(self._q_fast(pos), tau)
        try:
            pybullet.stepSimulation(physicsClientId=self.cid)
        except pybullet.error as err:
            raise RuntimeError(f"PyBullet stepSimulation failed: {err}") from err
        self._check("stepSimulation")

    def _probe(self, q: np.ndarray, fu_list, h: float):
        """API velocity change per unit step of each generalised-force vector (restores the state)."""
        c = self.cid
        sid = pybullet.saveState(physicsClientId=c)
        try:
            _, u0 = self._read()
            pybullet.setTimeStep(h, physicsClientId=c)
            out = []
            for tau in fu_list:
                pybullet.restoreState(sid, physicsClientId=c)
                self._apply(q, tau)
                pybullet.stepSimulation(physicsClientId=c)
                _, u1 = self._read()
                out.append(np.concatenate([(a - b) / h for a, b in zip(u1, u0)]))
                if not np.isfinite(out[-1]).all():
                    raise FloatingPointError("PyBullet: non-finite velocities in a probing step")
        finally:
            pybullet.setTimeStep(self.dt, physicsClientId=c)
            pybullet.restoreState(sid, physicsClientId=c)
            pybullet.removeState(sid, physicsClientId=c)
        return out

    def accelerations(self, tau: np.ndarray | None = None) -> np.ndarray:
        """Reference ``thetaddot`` from one probing step: PyBullet's velocity update is ``u+ = u + h a``
        exactly (semi-implicit Euler, measured linear in h), so ``a = (u+ - u)/h``; then
        ``thetaddot = B^-1 (a - Bdot thetadot)``.  The state is restored afterwards."""
        pos, us = self._read()
        q = self._q_fast(pos)
        B = self._B(q)
        v = np.linalg.solve(B, np.concatenate(us))
        bdv = np.concatenate([b for _, b in self._maps(q, v)])
        (a,) = self._probe(q, [tau], _PROBE_STEP)
        return np.linalg.solve(B, a - bdv)

    @property
    def mass_matrix_source(self) -> str:
        return ("forward dynamics (unit generalised impulses through one step): calculateMassMatrix is wrong "
                "with spherical joints in PyBullet 3.2.7" if self._spherical else "calculateMassMatrix")

    def calculate_mass_matrix_raw(self) -> list[np.ndarray]:
        """PyBullet's ``calculateMassMatrix`` per tree, in its own coordinates (3 numbers per spherical joint)."""
        pos, _ = self._read()
        out = []
        for tree in self._trees:
            obj = []
            for i in tree.bodies:
                pj = self._joints[i]
                if pj.kind in ("revolute", "prismatic"):
                    obj.append(float(pos[i]))
                elif pj.kind == "spherical":
                    obj += list(map(float, pos[i][:3]))
            out.append(np.array(pybullet.calculateMassMatrix(tree.bid, obj, physicsClientId=self.cid))
                       if tree.nu else np.zeros((0, 0)))
        return out

    def mass_matrix(self) -> np.ndarray:
        pos, _ = self._read()
        q = self._q_fast(pos)
        if self._spherical:
            # M^-1 e_k h = u+(e_k) - u+(0): the velocity update is linear in the applied force.
            D = self.model.D
            B = self._B(q)
            fs = [np.zeros(D)] + [B.T @ e for e in np.eye(B.shape[0])]    # unit API forces, as tau_ref
            res = self._probe(q, fs, _PROBE_STEP)
            Minv = np.column_stack([r - res[0] for r in res[1:]])
            M = np.linalg.inv(0.5 * (Minv + Minv.T))
            return B.T @ M @ B
        Ms = self.calculate_mass_matrix_raw()
        blocks = []
        for tree, (B, _) in zip(self._trees, self._maps(q)):
            if tree.nu == 0:
                continue
            P = np.eye(tree.nu)
            if not tree.fixed_base:
                pj = self._joints[tree.bodies[0]]
                # mass-matrix base coordinates [omega_I, v_I] in the base inertial frame from the API's
                # [v_COM_W, omega_W]: both are the inertial frame's twist, rotated by R_I^T and swapped.
                bp, bo = pybullet.getBasePositionAndOrientation(tree.bid, physicsClientId=self.cid)
                RI = _rot_xyzw(bo)
                P[:6, :6] = 0.0
                P[0:3, 3:6] = RI.T
                P[3:6, 0:3] = RI.T
            blocks.append((B, P @ B, Ms[self._trees.index(tree)]))
        return sum(Bm.T @ M @ Bm for _, Bm, M in blocks)

    def _energy_terms(self):
        states = self._link_states()
        T = V = 0.0
        P = np.zeros(3)
        L = np.zeros(3)
        g = self.model.gravity
        for i, (p, o, lv, av) in enumerate(states):
            m, Id = self._dyn[i]
            R = _rot_xyzw(o)
            p, lv, av = np.array(p), np.array(lv), np.array(av)
            Iw = R @ np.diag(Id) @ R.T
            T += 0.5 * m * lv @ lv + 0.5 * av @ Iw @ av
            V -= m * g @ p
            P += m * lv
            L += np.cross(p, m * lv) + Iw @ av
        return T, V, P, L

    def energy(self) -> float:
        """Sum over links of 1/2 m |v_COM|^2 + 1/2 w^T I w - m g.p_COM from getLinkState/getDynamicsInfo
        (PyBullet has no energy API)."""
        T, V, _, _ = self._energy_terms()
        return T + V

    def momentum(self) -> np.ndarray:
        """Sum over links of (m v_COM, p_COM x m v_COM + I w) about the world origin (getAngularMomentum is
        not used: it omits terms)."""
        _, _, P, L = self._energy_terms()
        return np.concatenate([P, L])

    def close(self) -> None:
        if getattr(self, "cid", -1) >= 0:
            try:
                pybullet.disconnect(physicsClientId=self.cid)
            except pybullet.error:
                pass
            self.cid = -1


class PybulletAdapter:
    name = "pybullet"

    def version(self) -> str:
        from importlib.metadata import version
        try:
            return version("pybullet")
        except Exception:  # metadata missing: the API version is all PyBullet says about itself
            return f"api {pybullet.getAPIVersion()}"

    def integrators(self) -> dict[str, Integrator]:
        return dict(_INTEGRATORS)

    def default_configs(self) -> list[tuple[str, float]]:
        return [("euler", 1e-3)]

    def joint_support(self) -> dict[str, JointSupport]:
        return _support()

    def build(self, model: MultibodyModel, integrator: str, dt: float) -> PybulletSimulation:
        key = integrator.lower()
        if key not in _INTEGRATORS:
            raise ValueError(f"unknown PyBullet integrator {integrator!r}; known: {', '.join(_INTEGRATORS)}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"PyBullet needs a positive fixed step, got dt = {dt}")
        return PybulletSimulation(model, key, dt)


ADAPTER = PybulletAdapter()
