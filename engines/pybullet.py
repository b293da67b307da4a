"""PyBullet adapter: a reference model as generated URDF, states in the reference's charts.

Engine model.  Every tree of the model (bodies under one root joint) is one
PyBullet multibody loaded from a generated URDF with
``URDF_USE_INERTIA_FROM_FILE | URDF_MAINTAIN_LINK_ORDER`` into a private
``DIRECT`` client.  A URDF link frame is the body frame of engines/convert.py
(the joint frame); its ``<inertial>`` frame is the COM frame turned to the
principal axes of ``J_i`` (numpy's ``eigh``), with a diagonal tensor, so
PyBullet's own diagonalisation is the identity (checked at build).  A root
free joint is PyBullet's floating base; any other root joint hangs from a
massless, fixed ``world`` base link.  No collision or visual shapes (except for
a nonholonomic scenario's wheel-ground contact, ``build(..., contact=...)``: the
base free (engines/free_base.py), a collision sphere per wheel and a frictionless
caster sphere on a ground plane, pybullet_add_ground);
gravity is
the model's; linear, angular and joint damping are 0 for the base and every
link; every motor is switched off (velocity motors with force 0; spherical
joints' multi-d.o.f. position motor with zero gains and force); the joint-speed
clamp is raised; revolute joints are ``continuous`` and prismatic limits are
empty (lower > upper), so no limit constraint exists.

Joints.  A chart ``y(theta) = exp(theta_1 xi_1) ... exp(theta_d xi_d)`` becomes a
chain of PyBullet joints, one per exponential (a slide a prismatic joint, a
rotation about an axis through the joint origin a revolute joint, a whole
Euler-angle SO(3) factor one spherical joint), through *massless* intermediate
links with identity inertial frames; the body's own link is the last.
PyBullet's Featherstone dynamics and ``calculateMassMatrix`` treat mass-0
links that are not the base exactly (measured: mass matrix to 2e-16 and
accelerations to 1e-13 for a universal joint; the conformance tests cover every
composed type).  Screws (helical joints) have no PyBullet joint: unsupported.

PyBullet's conventions (3.2.7, measured on this machine):

* base pose and velocity are those of the base *inertial* frame: position and
  orientation of the COM principal frame, COM velocity and angular velocity in
  world (``getBaseVelocity``);
* a spherical joint's quaternion and rate are expressed in the child's
  *inertial* frame: with ``Ib`` the inertial frame's rotation in the link
  frame, ``Q = Ib^T R Ib`` and ``u = Ib^T omega`` (omega in the link frame);
  its torque is the dual of that rate;
* ``calculateMassMatrix`` orders the base first as ``[omega, v_COM]`` in the
  base inertial frame (angular first), then the joints in link order; it takes
  3 numbers per spherical joint and validates no length;
* ``calculateMassMatrix`` is wrong for spherical joints: its inverse-dynamics
  tree drops the joint's offset from its parent (a 1 kg ball 1 m from a free
  base adds nothing to the base's yaw inertia).  The forward dynamics are right.
  For models with a spherical joint :meth:`mass_matrix` therefore measures the
  inertia PyBullet actually simulates with, from the velocity response of one
  step to unit generalised impulses, and says so in ``mass_matrix_source``;
  ``calculate_mass_matrix_raw`` keeps the API's value;
* PyBullet's own URDF ``planar`` joint is not used: it drops the child's COM
  offset, exposes 2 of its 3 coordinates, ``computeDofCount`` returns -2 and
  ``calculateMassMatrix`` does not implement it.  Planar joints are composed;
* the step is semi-implicit Euler and its velocity update is exactly linear in
  the step: ``u+ = u + h a(q, u)`` in the API's velocity coordinates (measured
  to 1e-13 from h = 1e-6 to 1e-2);
* the URDF importer silently zeroes an inertia tensor that fails its triangle
  test (the reference accepts A + B >= C up to 1e-9 relative): the loaded
  inertia is compared with the model's and such a body is ``Unsupported``;
* ``URDF_MAINTAIN_LINK_ORDER`` keeps the declared link order even when a child
  precedes its parent, which gives a multibody that silently ignores some joint
  torques: links are declared parents first;
* the inverse-dynamics trees behind ``calculateMassMatrix`` are cached by the
  multibody's address, so a body loaded after ``removeBody`` can reuse a stale
  tree: every Simulation has its own client and never removes bodies.
* the C extension writes ``pybullet build time: ...`` to stderr (fd 2, not
  stdout) at import: that line is dropped (engines/quiet.py).

Velocities.  PyBullet's velocity is ``u = B(theta) thetadot`` with ``B``
block-diagonal: the scale of each revolute/prismatic twist, ``Ib^T T_f`` for a
spherical joint (``T_f`` the Euler factor's body angular-velocity map), and
``E T`` for the floating base, ``E = [[R, -R c^], [0, R]]`` (R the body frame's
rotation, c the COM in the body frame) mapping the free joint's twist to
(COM velocity, angular velocity) in world.  ``Bdot thetadot`` follows from the
Maurer-Cartan structure of the charts (reduction/joints.py) and ``Edot``,
exactly; :meth:`accelerations` maps the step's ``(u+ - u)/h`` through them.
"""
from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from xml.sax.saxutils import quoteattr

import numpy as np

from .quiet import silenced

# PyBullet's C extension announces itself at import ("pybullet build time: ...", to stderr in 3.2.7):
# that line is dropped, anything else it writes goes through, and the descriptors are restored either way.
with silenced(1, 2, drop=b"pybullet build time:"):
    import pybullet

from redham.reduction import lie
from redham.reduction.joints import JointType
from redham.reduction.model import MultibodyModel

from . import charts, convert
from .base import Integrator, JointSupport, Unsupported
from .free_base import PlanarView, floating_model

#: Relative size below which a twist component counts as zero when classifying a joint.
_AXIS_TOL = 1e-12

#: Joint-speed clamp PyBullet applies (default 100 rad/s); raised far beyond any scenario.
_MAX_JOINT_VELOCITY = 1e10

#: Step (s) of the probing steps behind accelerations() and the measured mass matrix.  The velocity
#: update is exactly linear in the step, so a long probe only lowers the round-off of (u+ - u)/h;
#: positions move far during the probe, and the saved state is restored after it.
_PROBE_STEP = 1.0

_WORLD = "__redham_world__"

_INTEGRATORS = {
    "euler": Integrator("euler", 1, True, 1e-3, "PyBullet's only scheme: semi-implicit Euler, fixed step "
                                                 "(velocity update exactly linear in the step)"),
}


# --------------------------------------------------------------------------- joints

@dataclass
class _El:
    """One PyBullet joint carrying (part of) reference joint ``joint``: revolute, prismatic, spherical or base."""

    kind: str
    joint: int
    coord: int                       # first reference coordinate it carries
    axis: np.ndarray | None = None
    scale: float = 1.0               # PyBullet coordinate = scale * theta (revolute, prismatic)
    euler: charts.EulerChart | None = None   # spherical, base
    child: str = ""                  # URDF name of the link it moves
    Ib: np.ndarray = field(default_factory=lambda: np.eye(4))   # that link's inertial frame in its link frame
    tree: int = 0
    point: np.ndarray = field(default_factory=lambda: np.zeros(3))   # a revolute's axis point, joint frame
    link: int = -1                   # PyBullet joint/link index (-1: the base)
    u: slice = field(default_factory=lambda: slice(0, 0))        # its columns of the tree's velocity vector
    nu: int = 0


def decompose(jt: JointType, *, root: bool) -> list[tuple]:
    """PyBullet joints reproducing ``jt``'s chart exactly: (kind, ncoord, axis, scale, euler, point) in chart
    order; ``point`` (None: the origin) is where a revolute's axis crosses the joint frame, for a rotation
    about an axis off the joint origin (twist ``(p x w, w)``, ``p = w x v / |w|^2``), which the chain of
    massless links places there (:meth:`PybulletSimulation._urdf`).

    Raises ``Unsupported`` with the reason.
    """
    if jt.dof == 0:
        return []
    if charts.is_free_euler(jt) and root:
        return [("base", 6, None, 1.0, charts.EulerChart(jt.factors[1]), None)]
    out = []
    for f in jt.factors:
        if charts.is_euler_factor(f):
            out.append(("spherical", 3, None, 1.0, charts.EulerChart(f), None))
            continue
        for xi in f.basis:
            v, w = xi[:3], xi[3:]
            nv, nw = np.linalg.norm(v), np.linalg.norm(w)
            if nw < _AXIS_TOL:
                out.append(("prismatic", 1, v / nv, nv, None, None))
            elif nv < _AXIS_TOL * nw:
                out.append(("revolute", 1, w / nw, nw, None, None))
            elif abs(v @ w) < _AXIS_TOL * nv * nw:
                out.append(("revolute", 1, w / nw, nw, None, np.cross(w, v) / nw ** 2))
            else:
                raise Unsupported(f"{jt.name} joint: its chart has a screw motion (twist {xi.tolist()}, pitch "
                                  f"{v @ w / nw**2:.6g} m/rad); PyBullet has no helical joint")
    return out


def _describe(name: str, jt: JointType) -> JointSupport:
    spec = decompose(jt, root=True)
    kinds = [e[0] for e in spec]
    if not kinds:
        return JointSupport("native", "URDF fixed joint (a link of its own, not merged)")
    if kinds == ["base"]:
        return JointSupport("native", "the floating base on a root body; below another body composed as "
                                      "3 prismatic joints then a spherical one through massless links")
    if kinds == ["spherical"]:
        return JointSupport("native", "URDF spherical joint (quaternion and rate in the child's inertial "
                                      "frame); calculateMassMatrix is wrong with it, so the mass matrix is "
                                      "measured from the forward dynamics")
    if len(kinds) == 1:
        return JointSupport("native", {"revolute": "URDF continuous joint",
                                       "prismatic": "URDF prismatic joint with an empty limit range"}[kinds[0]])
    note = " (PyBullet's own planar joint is broken, see the module docstring)" if name == "planar" else ""
    off = " (a revolute off the joint origin: its link placed at the axis point)" if any(
        e[5] is not None for e in spec) else ""
    return JointSupport("composed", " then ".join(kinds) + " through massless intermediate links, "
                        "exact in PyBullet's Featherstone dynamics" + off + note)


# --------------------------------------------------------------------------- URDF

def _f(x) -> str:
    return repr(float(x))


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF angles with ``R = R_z(yaw) R_y(pitch) R_x(roll)``, round-tripping to float64 round-off everywhere.

    pitch = atan2(-R_20, |first column in XY|) (arcsin near +-1 loses half the digits); roll = atan2(R_21,
    R_22).  Near pitch = +-pi/2 the first column is small and only yaw -+ roll is well defined: yaw is then
    solved from the second column given roll, ``[R_01, R_11] = [[s sr, -cr], [cr, s sr]] [cy, sy]`` (exact for
    any pitch), so the matrix comes back to round-off (ur5_gripper's wrist, 1.8e-9 rad from the lock, came
    back 1.8e-9 off with the old snap to pi/2, and PyBullet's mass matrix 1.2e-9 off the reference).
    """
    c = float(np.hypot(R[0, 0], R[1, 0]))
    pitch = float(np.arctan2(-R[2, 0], c))
    roll = float(np.arctan2(R[2, 1], R[2, 2]))
    if c > 0.5:                               # far from the lock: yaw from the first column
        return roll, pitch, float(np.arctan2(R[1, 0], R[0, 0]))
    s, sr, cr = np.sin(pitch), np.sin(roll), np.cos(roll)
    cy, sy = np.linalg.solve(np.array([[s * sr, -cr], [cr, s * sr]]), np.array([R[0, 1], R[1, 1]]))
    return roll, pitch, float(np.arctan2(sy, cy))


def _principal_axes(J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments and a right-handed principal frame as close to the identity as possible.

    ``eigh`` orders the moments, which can rotate an already diagonal tensor by
    a quarter turn (and its URDF rpy onto pitch = +-pi/2); permuting the axes
    to the largest diagonal and making the diagonal positive keeps a diagonal
    tensor's frame the identity.
    """
    ev, Q = np.linalg.eigh(np.asarray(J, float))
    dominant = [int(np.argmax(np.abs(Q[:, k]))) for k in range(3)]   # the axis each eigenvector is nearest
    if len(set(dominant)) == 3:
        perm = np.argsort(dominant)
        ev, Q = ev[perm], Q[:, perm]
    Q = Q * np.where(np.diag(Q) < 0, -1.0, 1.0)
    if np.linalg.det(Q) < 0:
        Q[:, 0] *= -1.0
    return ev, Q


#: PyBullet's joint-state buffers hold 128 position coordinates per multibody, the base pose's 7
#: included (measured on 3.2.7: a chain of 121 revolute joints runs, 122 fail, on a fixed base and on
#: a free one alike; a spherical joint takes 4).  Beyond it state queries fail, so such a model is
#: reported unsupported with this reason instead.
MAX_JOINT_POSITIONS = 121


def _attr(name) -> str:
    """A name as a quoted XML attribute value: a legal URDF name may hold &, <, > or quotes."""
    return quoteattr(str(name))


def _origin(T: np.ndarray) -> str:
    r, p, y = _rpy(T[:3, :3])
    x = T[:3, 3]
    return f'<origin xyz="{_f(x[0])} {_f(x[1])} {_f(x[2])}" rpy="{_f(r)} {_f(p)} {_f(y)}"/>'


_MASSLESS = '<inertial><mass value="0"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial>'


def _xyzw(q_wxyz: np.ndarray) -> list[float]:
    return [float(q_wxyz[1]), float(q_wxyz[2]), float(q_wxyz[3]), float(q_wxyz[0])]


def _rot_xyzw(q) -> np.ndarray:
    return lie.quaternion_to_rotation(np.array([q[3], q[0], q[1], q[2]]))


@dataclass
class _Tree:
    bodies: list[int]
    fixed_base: bool = True
    bid: int = -1
    nu: int = 0
    els: list[_El] = field(default_factory=list)
    links: list[int] = field(default_factory=list)      # PyBullet indices of every moving joint


# --------------------------------------------------------------------------- simulation

class PybulletSimulation:
    """One private DIRECT client holding one multibody per tree of the model."""

    def __init__(self, model: MultibodyModel, integrator: str, dt: float, contact: dict | None = None):
        self.model = model
        self.contact = contact              # wheel-ground contact (below), None: no shapes
        self.contact_note: str | None = None
        self.integrator = integrator
        self.dt = float(dt)
        self._place = convert.placements(model)
        roots = [i for i, j in enumerate(model.joints) if j.parent < 0]
        self._tree_of = np.empty(model.N, int)
        for i, j in enumerate(model.joints):
            self._tree_of[i] = roots.index(i) if j.parent < 0 else self._tree_of[j.parent]
        self._trees = [_Tree([i for i in range(model.N) if self._tree_of[i] == t]) for t in range(len(roots))]
        # Principal COM frames, the chains of PyBullet joints per reference joint.
        self._principal, self._Ib = [], []
        for i, b in enumerate(model.bodies):
            ev, Q = _principal_axes(b.inertia)
            Ib = self._place[i].com_in_body.copy()
            Ib[:3, :3] = Ib[:3, :3] @ Q
            self._principal.append(ev)
            self._Ib.append(Ib)
        self._els: list[list[_El]] = []
        for i, j in enumerate(model.joints):
            spec = decompose(j.type, root=j.parent < 0)
            els, c = [], int(model.start[i])
            for k, (kind, n, axis, scale, euler, point) in enumerate(spec):
                last = k == len(spec) - 1
                els.append(_El(kind, i, c, axis, scale, euler,
                               child=model.bodies[i].name if last else f"{model.bodies[i].name}__{j.name}__{k}",
                               Ib=self._Ib[i] if last else np.eye(4), tree=int(self._tree_of[i]),
                               point=np.zeros(3) if point is None else point))
                c += n
            self._els.append(els)
            self._trees[self._tree_of[i]].els.extend(els)
        # PyBullet's link frame of body i: the reference joint-chain frame moved to its last axis point
        self._shift = [lie.se3(p=els[-1].point if els else np.zeros(3)) for els in self._els]
        self._spherical = any(e.kind == "spherical" for els in self._els for e in els)
        #: coordinates whose engine force ``B^-T tau`` changes with the state (an Euler chart's tangent)
        self._state_dependent = np.zeros(model.D, bool)
        for e in (e for els in self._els for e in els if e.kind in ("spherical", "base")):
            self._state_dependent[e.coord:e.coord + (3 if e.kind == "spherical" else 6)] = True
        self._body_link = np.full(model.N, -1)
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
        self._link_in_com = np.stack([lie.se3_inv(Ib) @ L for Ib, L in zip(self._Ib, self._link_in_body)])
        self._mass = np.array([m for m, _ in self._dyn])
        self._principal_moments = np.stack([Id for _, Id in self._dyn])
        self._q_last = np.zeros(model.D)
        self._links = None                  # _link_states of the current state, once read
        self._terms = None                  # (_links, _energy_terms of them)
        self.set_state(np.zeros(model.D), np.zeros(model.D))

    # ---------------------------------------------------------------- build
    def _urdf(self, t: int, tree: _Tree) -> str:
        model = self.model
        tree.fixed_base = not (self._els[tree.bodies[0]] and self._els[tree.bodies[0]][0].kind == "base")
        lines = [f'<robot name={_attr(f"{model.name}_tree{t}")}>']
        if tree.fixed_base:
            lines.append(f'<link name={_attr(_WORLD)}>{_MASSLESS}</link>')
        for i in tree.bodies:   # parents before children: URDF_MAINTAIN_LINK_ORDER keeps this order
            for e in self._els[i][:-1]:
                lines.append(f'<link name={_attr(e.child)}>{_MASSLESS}</link>')
            b, ev = model.bodies[i], self._principal[i]
            lines.append(f'<link name={_attr(b.name)}><inertial>{_origin(self._urdf_inertial(i))}'
                         f'<mass value="{_f(b.mass)}"/>'
                         f'<inertia ixx="{_f(ev[0])}" iyy="{_f(ev[1])}" izz="{_f(ev[2])}" '
                         'ixy="0" ixz="0" iyz="0"/></inertial>' + self._collision(i) + '</link>')
        for i in tree.bodies:
            j, els = model.joints[i], self._els[i]
            if els and els[0].kind == "base":
                continue
            parent = _WORLD if j.parent < 0 else model.bodies[j.parent].name
            origin = self._place[i].joint_in_parent if j.parent < 0 else \
                lie.se3_inv(self._shift[j.parent]) @ self._place[i].joint_in_parent
            if not els:
                lines.append(f'<joint name={_attr(j.name)} type="fixed"><parent link={_attr(parent)}/>'
                             f'<child link={_attr(model.bodies[i].name)}/>{_origin(origin)}</joint>')
                continue
            for k, e in enumerate(els):
                # exp(t xi) = T(p) R(t) T(-p) about a point p: each link frame sits at its joint's axis point
                at = lie.se3(p=e.point - (els[k - 1].point if k else np.zeros(3)))
                extra = ""
                if e.kind == "spherical":
                    extra = '<axis xyz="0 0 1"/>'   # unused by PyBullet; present so urdfdom does not warn
                else:
                    a = e.axis
                    extra = f'<axis xyz="{_f(a[0])} {_f(a[1])} {_f(a[2])}"/>'
                if e.kind == "prismatic":
                    extra += '<limit lower="1" upper="-1" effort="0" velocity="0"/>'   # empty range: no limit
                urdf_type = {"revolute": "continuous", "prismatic": "prismatic", "spherical": "spherical"}[e.kind]
                lines.append(f'<joint name={_attr(f"{j.name}__{k}")} type="{urdf_type}"><parent link={_attr(parent)}/>'
                             f'<child link={_attr(e.child)}/>{_origin((origin if k == 0 else np.eye(4)) @ at)}{extra}'
                             '</joint>')
                parent = e.child
        lines.append("</robot>")
        return "\n".join(lines)

    def _urdf_inertial(self, i: int) -> np.ndarray:
        """Body i's principal COM frame in its PyBullet link frame (``_shift``)."""
        return lie.se3_inv(self._shift[i]) @ self._Ib[i]

    def _collision(self, i: int) -> str:
        """A wheel's collision sphere (pybullet_collision) for a contact scenario, else nothing."""
        if self.contact is None:
            return ""
        return pybullet_collision(self, i)

    def _setup(self) -> None:
        c = self.cid
        pybullet.resetSimulation(physicsClientId=c)
        pybullet.setGravity(*map(float, self.model.gravity), physicsClientId=c)
        pybullet.setTimeStep(self.dt, physicsClientId=c)
        pybullet.setPhysicsEngineParameter(numSubSteps=0, physicsClientId=c)
        flags = pybullet.URDF_USE_INERTIA_FROM_FILE | pybullet.URDF_MAINTAIN_LINK_ORDER
        for t, tree in enumerate(self._trees):
            n_pos = sum(4 if e.kind == "spherical" else 1 for e in tree.els if e.kind != "base")
            if n_pos > MAX_JOINT_POSITIONS:
                raise Unsupported(f"pybullet: {self.model.name!r} has {n_pos} joint position coordinates in one "
                                  f"multibody; PyBullet's joint-state API holds at most {MAX_JOINT_POSITIONS} "
                                  f"(128 less the base pose's 7)")
            text = self._urdf(t, tree)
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
        if self.contact is not None:
            pybullet_add_ground(self)

    def _index_tree(self, tree: _Tree) -> None:
        c, bid, model = self.cid, tree.bid, self.model
        by_child = {}
        for k in range(pybullet.getNumJoints(bid, physicsClientId=c)):
            info = pybullet.getJointInfo(bid, k, physicsClientId=c)
            by_child[info[12].decode()] = (k, info[2], info[4])
        off = 0 if tree.fixed_base else 6
        want = {"revolute": pybullet.JOINT_REVOLUTE, "prismatic": pybullet.JOINT_PRISMATIC,
                "spherical": pybullet.JOINT_SPHERICAL}
        for e in tree.els:
            if e.kind == "base":
                e.link, e.u, e.nu = -1, slice(0, 6), 6
                continue
            k, jtype, uidx = by_child[e.child]
            if jtype != want[e.kind]:
                raise RuntimeError(f"PyBullet loaded the joint moving {e.child!r} as type {jtype}, not {e.kind}")
            e.link, e.nu = k, (3 if e.kind == "spherical" else 1)
            e.u = slice(uidx - 6 + off, uidx - 6 + off + e.nu)
        tree.links = sorted(e.link for e in tree.els if e.link >= 0)
        tree.nu = off + sum(e.nu for e in tree.els if e.kind != "base")
        for i in tree.bodies:
            if not (self._els[i] and self._els[i][0].kind == "base"):
                self._body_link[i] = by_child[model.bodies[i].name][0]
            # PyBullet must have kept the principal inertial frame and diagonal exactly.
            info = pybullet.getDynamicsInfo(bid, int(self._body_link[i]), physicsClientId=c)
            self._dyn[i] = (float(info[0]), np.array(info[2], float))   # PyBullet's own mass and inertia
            R, Ib, ev = _rot_xyzw(info[4]), self._urdf_inertial(i), self._principal[i]
            if (abs(info[0] - model.bodies[i].mass) > 1e-12 * model.bodies[i].mass
                    or np.abs(np.array(info[2]) - ev).max() > 1e-12 * ev.max()
                    or np.abs(np.array(info[3]) - Ib[:3, 3]).max() > 1e-12 or np.abs(R - Ib[:3, :3]).max() > 1e-12):
                raise Unsupported(f"PyBullet does not keep the inertia of body {model.bodies[i].name!r}: loaded "
                                  f"mass {info[0]}, principal moments {list(info[2])} for {model.bodies[i].mass}, "
                                  f"{ev.tolist()} (its URDF importer zeroes a tensor that fails its triangle test)")

    def _switch_off(self, tree: _Tree) -> None:
        c, bid = self.cid, tree.bid
        for k in range(-1, pybullet.getNumJoints(bid, physicsClientId=c)):
            pybullet.changeDynamics(bid, k, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                                    maxJointVelocity=_MAX_JOINT_VELOCITY, physicsClientId=c)
        for e in tree.els:
            if e.kind in ("revolute", "prismatic"):
                pybullet.setJointMotorControl2(bid, e.link, pybullet.VELOCITY_CONTROL, targetVelocity=0.0,
                                               force=0.0, physicsClientId=c)
            elif e.kind == "spherical":   # PyBullet refuses VELOCITY_CONTROL for multi-d.o.f. joints
                pybullet.setJointMotorControlMultiDof(bid, e.link, pybullet.POSITION_CONTROL,
                                                      targetPosition=[0.0, 0.0, 0.0, 1.0],
                                                      targetVelocity=[0.0, 0.0, 0.0], positionGain=0.0,
                                                      velocityGain=0.0, force=[0.0, 0.0, 0.0], physicsClientId=c)

    # ---------------------------------------------------------------- conventions
    def _base_E(self, e: _El, R: np.ndarray, w: np.ndarray | None = None):
        """Base: (COM velocity, angular velocity) in world = E w, w the free joint's twist; with w, Edot w."""
        c = e.Ib[:3, 3]
        E = np.zeros((6, 6))
        E[:3, :3] = R
        E[:3, 3:] = -R @ lie.hat3(c)
        E[3:, 3:] = R
        if w is None:
            return E, None
        vb, wb = w[:3], w[3:]
        return E, np.concatenate([R @ np.cross(wb, vb + np.cross(wb, c)), np.zeros(3)])

    def _base_chart(self, e: _El, th: np.ndarray):
        """Free chart ``y = (R, p)``, p = (x, y, z): y and the twist map T (w = (R^T pdot, omega))."""
        R, Ta = e.euler.tangent(th[3:])
        T = np.zeros((6, 6))
        T[:3, :3] = R.T
        T[3:, 3:] = Ta
        return lie.se3(R, th[:3]), T

    def _maps(self, q: np.ndarray, v: np.ndarray | None = None):
        """Per tree: ``B`` (PyBullet velocities = B thetadot) and, with v, ``Bdot thetadot``."""
        out = []
        for tree in self._trees:
            B = np.zeros((tree.nu, self.model.D))
            bdv = np.zeros(tree.nu)
            for e in tree.els:
                c = e.coord
                if e.kind in ("revolute", "prismatic"):
                    B[e.u, c] = e.scale
                elif e.kind == "spherical":
                    _, T = e.euler.tangent(q[c:c + 3])
                    B[e.u, c:c + 3] = e.Ib[:3, :3].T @ T
                    if v is not None:
                        bdv[e.u] = e.Ib[:3, :3].T @ e.euler.rate(T, v[c:c + 3])
                else:
                    y, T = self._base_chart(e, q[c:c + 6])
                    R = (self.model.joints[e.joint].pose @ y)[:3, :3]
                    w = None if v is None else T @ v[c:c + 6]
                    E, Edw = self._base_E(e, R, w)
                    B[e.u, c:c + 6] = E @ T
                    if v is not None:
                        Tdv = np.zeros(6)
                        Tdv[3:] = e.euler.rate(T[3:, 3:], v[c + 3:c + 6])
                        # d/dt of the translation column block R^T pdot: -omega x (R^T pdot)
                        Tdv[:3] = -np.cross(w[3:], w[:3])
                        bdv[e.u] = Edw + E @ Tdv
            out.append((B, bdv))
        return out

    def _B(self, q: np.ndarray) -> np.ndarray:
        return np.concatenate([B for B, _ in self._maps(q)], axis=0)

    # ---------------------------------------------------------------- engine state
    def _read(self):
        """PyBullet's state: per element its position data, and per tree the velocity vector."""
        c = self.cid
        pos, us = {}, []
        for tree in self._trees:
            u = np.zeros(tree.nu)
            states = dict(zip(tree.links, pybullet.getJointStatesMultiDof(tree.bid, tree.links, physicsClientId=c)
                              if tree.links else []))
            for e in tree.els:
                if e.kind == "base":
                    bp, bo = pybullet.getBasePositionAndOrientation(tree.bid, physicsClientId=c)
                    lv, av = pybullet.getBaseVelocity(tree.bid, physicsClientId=c)
                    pos[id(e)] = (np.array(bp), np.array(bo))
                    u[0:3], u[3:6] = lv, av
                else:
                    s = states[e.link]
                    pos[id(e)] = np.array(s[0], float)
                    u[e.u] = s[1]
            us.append(u)
        return pos, us

    def raw_state(self, out: np.ndarray | None = None) -> np.ndarray:
        """Per tree: the moving base's position, orientation (xyzw) and twist, then every moving joint's
        positions and velocities, as PyBullet returns them (three calls a tree), copied into ``out`` (or a
        new array).  The calls are the floor: PyBullet has no call returning a floating base's state."""
        c, flat = self.cid, []
        for tree in self._trees:
            if not tree.fixed_base:
                (p, o), (lv, av) = (pybullet.getBasePositionAndOrientation(tree.bid, physicsClientId=c),
                                    pybullet.getBaseVelocity(tree.bid, physicsClientId=c))
                flat += p
                flat += o
                flat += lv
                flat += av
            if tree.links:
                for pos, vel, _, _ in pybullet.getJointStatesMultiDof(tree.bid, tree.links, physicsClientId=c):
                    flat += pos
                    flat += vel
        if out is None:
            return np.array(flat)
        out[:] = flat
        return out

    def restore_raw(self, raw: np.ndarray) -> None:
        """The state :meth:`raw_state` read, put back through PyBullet's reset calls."""
        c, k = self.cid, 0
        for tree in self._trees:
            if not tree.fixed_base:
                pybullet.resetBasePositionAndOrientation(tree.bid, raw[k:k + 3].tolist(), raw[k + 3:k + 7].tolist(),
                                                         physicsClientId=c)
                pybullet.resetBaseVelocity(tree.bid, raw[k + 7:k + 10].tolist(), raw[k + 10:k + 13].tolist(),
                                           physicsClientId=c)
                k += 13
            sizes = {e.link: (4, 3) if e.kind == "spherical" else (1, 1) for e in tree.els if e.link >= 0}
            for link in tree.links:
                n_pos, n_vel = sizes[link]
                pybullet.resetJointStateMultiDof(tree.bid, link, raw[k:k + n_pos].tolist(),
                                                 raw[k + n_pos:k + n_pos + n_vel].tolist(), physicsClientId=c)
                k += n_pos + n_vel
        self._links = None

    def _q_fast(self, pos) -> np.ndarray:
        """Reference coordinates from PyBullet's positions in closed form (for the maps inside a step)."""
        q = self._q_last.copy()
        for els in self._els:
            for e in els:
                c = e.coord
                if e.kind in ("revolute", "prismatic"):
                    q[c] = pos[id(e)][0] / e.scale
                elif e.kind == "spherical":
                    Ib = e.Ib[:3, :3]
                    q[c:c + 3] = e.euler.inverse(Ib @ _rot_xyzw(pos[id(e)]) @ Ib.T, q[c:c + 3])
                else:
                    bp, bo = pos[id(e)]
                    y = (lie.se3_inv(self.model.joints[e.joint].pose) @ lie.se3(_rot_xyzw(bo), bp)
                         @ lie.se3_inv(e.Ib))
                    q[c:c + 3] = y[:3, 3]
                    q[c + 3:c + 6] = e.euler.inverse(y[:3, :3], q[c + 3:c + 6])
        self._q_last = q
        return q

    @staticmethod
    def _finite(pos, us) -> bool:
        """Whether every position and velocity read is finite (a NaN or inf survives the sum)."""
        total = sum(float(np.sum(u)) for u in us)
        for p in pos.values():
            total += float(np.sum(p[0]) + np.sum(p[1])) if isinstance(p, tuple) else float(np.sum(p))
        return math.isfinite(total)

    # ---------------------------------------------------------------- Protocol
    def set_state(self, q: np.ndarray, v: np.ndarray) -> None:
        q = np.asarray(q, float).copy()
        v = np.asarray(v, float)
        self.model.check_chart(q)
        c = self.cid
        for tree, (B, _) in zip(self._trees, self._maps(q)):
            u = B @ v
            for e in tree.els:
                k = e.coord
                if e.kind == "base":
                    y, _ = self._base_chart(e, q[k:k + 6])
                    W = self.model.joints[e.joint].pose @ y @ e.Ib
                    pybullet.resetBasePositionAndOrientation(tree.bid, W[:3, 3].tolist(),
                                                             _xyzw(lie.rotation_to_quaternion(W[:3, :3])),
                                                             physicsClientId=c)
                    pybullet.resetBaseVelocity(tree.bid, u[0:3].tolist(), u[3:6].tolist(), physicsClientId=c)
                elif e.kind == "spherical":
                    Ib = e.Ib[:3, :3]
                    R, _ = e.euler.tangent(q[k:k + 3])
                    pybullet.resetJointStateMultiDof(tree.bid, e.link, _xyzw(lie.rotation_to_quaternion(Ib.T @ R @ Ib)),
                                                     u[e.u].tolist(), physicsClientId=c)
                else:
                    pybullet.resetJointState(tree.bid, e.link, float(e.scale * q[k]), float(u[e.u][0]),
                                             physicsClientId=c)
        self._q_last = q
        self._links = None

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions in closed form (:meth:`_q_fast`), ``v = B(q)^-1 u``; FloatingPointError if not finite."""
        pos, us = self._read()
        if not self._finite(pos, us):
            raise FloatingPointError("PyBullet: non-finite state")
        q = self._q_fast(pos)
        return q.copy(), np.linalg.solve(self._B(q), np.concatenate(us))

    def _link_states(self):
        """Arrays over bodies: COM positions (N, 3), COM-frame rotations (N, 3, 3), COM velocities and
        angular velocities (N, 3), world; read once per state (a sample's poses, COMs, energy and
        momentum share them)."""
        if self._links is None:
            p, o, lv, av = (np.array(x, float) for x in zip(*self._read_link_states()))
            self._links = (p, lie.quaternion_to_rotation(o[:, [3, 0, 1, 2]]), lv, av)
        return self._links

    def _read_link_states(self):
        c, out = self.cid, [None] * self.model.N
        for tree in self._trees:
            links = [int(self._body_link[i]) for i in tree.bodies if self._body_link[i] >= 0]
            states = dict(zip(links, pybullet.getLinkStates(tree.bid, links, computeLinkVelocity=1,
                                                            computeForwardKinematics=1, physicsClientId=c)
                              if links else []))
            for i in tree.bodies:
                if self._body_link[i] < 0:
                    bp, bo = pybullet.getBasePositionAndOrientation(tree.bid, physicsClientId=c)
                    lv, av = pybullet.getBaseVelocity(tree.bid, physicsClientId=c)
                    out[i] = (bp, bo, lv, av)
                else:
                    s = states[int(self._body_link[i])]
                    out[i] = (s[0], s[1], s[6], s[7])
        return out

    def link_poses(self) -> np.ndarray:
        p, R, _, _ = self._link_states()
        W = np.zeros((self.model.N, 4, 4))                    # COM principal frames, world
        W[:, :3, :3], W[:, :3, 3], W[:, 3, 3] = R, p, 1.0
        return W @ self._link_in_com

    def com_positions(self) -> np.ndarray:
        return self._link_states()[0].copy()

    def _apply(self, q: np.ndarray, tau) -> None:
        """Generalised forces in reference coordinates -> duals of PyBullet's velocities, for one step."""
        if tau is not None:
            self._apply_force(self._engine_force(q, tau))

    def _engine_force(self, q: np.ndarray, tau) -> np.ndarray:
        """The duals ``f`` of PyBullet's velocities with ``tau_ref = B^T f``."""
        return np.linalg.solve(self._B(q).T, np.asarray(tau, float))

    def _apply_force(self, f: np.ndarray) -> None:
        """Apply ``f`` (:meth:`_engine_force`) for the next step: PyBullet clears it after each step."""
        c = self.cid
        r = 0
        for tree in self._trees:
            fu = f[r:r + tree.nu]
            r += tree.nu
            for e in tree.els:
                if e.kind == "base":   # dual of (COM velocity, angular velocity) in world: force at the COM, torque
                    bp, _ = pybullet.getBasePositionAndOrientation(tree.bid, physicsClientId=c)
                    pybullet.applyExternalForce(tree.bid, -1, fu[0:3].tolist(), list(bp), pybullet.WORLD_FRAME,
                                                physicsClientId=c)
                    pybullet.applyExternalTorque(tree.bid, -1, fu[3:6].tolist(), pybullet.WORLD_FRAME,
                                                 physicsClientId=c)
                elif e.kind == "spherical":
                    pybullet.setJointMotorControlMultiDof(tree.bid, e.link, pybullet.TORQUE_CONTROL,
                                                          force=fu[e.u].tolist(), physicsClientId=c)
                else:
                    pybullet.setJointMotorControl2(tree.bid, e.link, pybullet.TORQUE_CONTROL,
                                                   force=float(fu[e.u][0]), physicsClientId=c)

    def advance(self, steps: int, tau: np.ndarray | None = None) -> None:
        """``steps`` calls of ``stepSimulation`` with ``tau`` held (PyBullet has no multi-step call, and
        clears applied forces after each step, so they are re-applied before each; their image is
        recomputed only where it changes with the state, on an Euler chart's coordinates)."""
        c = self.cid
        try:
            if tau is None:
                for _ in range(steps):
                    pybullet.stepSimulation(physicsClientId=c)
            elif not np.any(np.asarray(tau)[self._state_dependent]):
                f = self._engine_force(self._q_fast(self._read()[0]), tau)
                for _ in range(steps):
                    self._apply_force(f)
                    pybullet.stepSimulation(physicsClientId=c)
            else:
                for _ in range(steps):
                    self._apply(self._q_fast(self._read()[0]), tau)
                    pybullet.stepSimulation(physicsClientId=c)
        except pybullet.error as err:
            raise RuntimeError(f"PyBullet stepSimulation failed: {err}") from err
        finally:
            self._links = None

    def _probe(self, q: np.ndarray, taus, h: float) -> list[np.ndarray]:
        """``(u+ - u)/h`` of one step of length h per generalised force in ``taus``; the state is restored."""
        c = self.cid
        sid = pybullet.saveState(physicsClientId=c)
        try:
            _, u0 = self._read()
            pybullet.setTimeStep(h, physicsClientId=c)
            out = []
            for tau in taus:
                pybullet.restoreState(sid, physicsClientId=c)
                self._apply(q, tau)
                pybullet.stepSimulation(physicsClientId=c)
                _, u1 = self._read()
                a = np.concatenate([(x - y) / h for x, y in zip(u1, u0)])
                if not np.isfinite(a).all():
                    raise FloatingPointError("PyBullet: non-finite velocities in a probing step")
                out.append(a)
        finally:
            pybullet.setTimeStep(self.dt, physicsClientId=c)
            pybullet.restoreState(sid, physicsClientId=c)
            pybullet.removeState(sid, physicsClientId=c)
            self._links = None
        return out

    def accelerations(self, tau: np.ndarray | None = None) -> np.ndarray:
        """Reference ``thetaddot = B^-1 (a - Bdot thetadot)``, ``a = (u+ - u)/h`` of one probing step.

        PyBullet has no forward-dynamics call; its step's velocity update is exactly
        ``u+ = u + h a(q, u)`` (semi-implicit Euler, measured linear in h), so one step of
        length :data:`_PROBE_STEP` from the current state, restored afterwards, gives ``a``.
        """
        pos, us = self._read()
        q = self._q_fast(pos)
        v = np.linalg.solve(self._B(q), np.concatenate(us))
        maps = self._maps(q, v)
        B = np.concatenate([m[0] for m in maps])
        bdv = np.concatenate([m[1] for m in maps])
        (a,) = self._probe(q, [tau], _PROBE_STEP)
        return np.linalg.solve(B, a - bdv)

    #: what accelerations() and energy() / momentum() are, for the conformance's report (PyBullet has no
    #: forward-dynamics call and no energy or momentum API)
    accelerations_source = ("a probing step: the velocity change of one semi-implicit Euler step of 1 s "
                            "from the state, restored afterwards (no forward-dynamics call in PyBullet)")
    energy_source = "redham's sums over PyBullet's link states, masses and inertias (no PyBullet API)"

    @property
    def mass_matrix_source(self) -> str:
        return ("forward dynamics (velocity response of one step to unit generalised impulses): "
                "calculateMassMatrix is wrong with spherical joints in PyBullet 3.2.7"
                if self._spherical else "calculateMassMatrix")

    def calculate_mass_matrix_raw(self) -> list[np.ndarray]:
        """PyBullet's ``calculateMassMatrix`` per tree in its own coordinates (3 numbers per spherical joint)."""
        pos, _ = self._read()
        out = []
        for tree in self._trees:
            obj = []
            for e in sorted((e for e in tree.els if e.link >= 0), key=lambda e: e.link):
                obj += list(map(float, pos[id(e)][:3])) if e.kind == "spherical" else [float(pos[id(e)][0])]
            out.append(np.array(pybullet.calculateMassMatrix(tree.bid, obj, physicsClientId=self.cid))
                       if tree.nu else np.zeros((0, 0)))
        return out

    def mass_matrix(self) -> np.ndarray:
        """PyBullet's mass matrix in reference coordinates, ``B^T M B``: ``calculateMassMatrix`` without
        spherical joints; with them, ``M^-1`` measured column by column as the velocity change of one step
        per unit generalised impulse (the step's velocity update is linear in the force)."""
        pos, _ = self._read()
        q = self._q_fast(pos)
        B = self._B(q)
        if self._spherical:
            taus = [np.zeros(self.model.D)] + [B.T @ e for e in np.eye(B.shape[0])]   # unit PyBullet forces
            res = self._probe(q, taus, _PROBE_STEP)
            Minv = np.column_stack([r - res[0] for r in res[1:]])
            return B.T @ np.linalg.inv(0.5 * (Minv + Minv.T)) @ B
        K = np.zeros((self.model.D, self.model.D))
        for tree, (Bt, _), M in zip(self._trees, self._maps(q), self.calculate_mass_matrix_raw()):
            if tree.nu == 0:
                continue
            P = np.eye(tree.nu)
            if not tree.fixed_base:
                # calculateMassMatrix's base coordinates [omega, v_COM] in the base inertial frame, from
                # PyBullet's (v_COM, omega) in world: rotate by R_I^T and swap.
                _, bo = pybullet.getBasePositionAndOrientation(tree.bid, physicsClientId=self.cid)
                RI = _rot_xyzw(bo)
                P[:6, :6] = 0.0
                P[0:3, 3:6] = RI.T
                P[3:6, 0:3] = RI.T
            Bm = P @ Bt
            K += Bm.T @ M @ Bm
        return K

    def _energy_terms(self):
        """(T, V, P, L) of the current state, computed once per state (energy and momentum share them)."""
        links = self._link_states()
        if self._terms is None or self._terms[0] is not links:
            self._terms = (links, self._energy_terms_of(*links))
        return self._terms[1]

    def _energy_terms_of(self, p, R, lv, av):
        m, Id = self._mass, self._principal_moments
        Iw_av = np.einsum("nij,nj->ni", R, Id * np.einsum("nji,nj->ni", R, av))    # R diag(I) R^T omega
        mv = m[:, None] * lv
        T = 0.5 * float(np.sum(mv * lv) + np.sum(av * Iw_av))
        V = -float(m @ (p @ self.model.gravity))
        return T, V, mv.sum(axis=0), (np.cross(p, mv) + Iw_av).sum(axis=0)

    def energy(self) -> float:
        """Sum over bodies of 1/2 m |v_COM|^2 + 1/2 w^T I w - m g.p_COM from getLinkState and PyBullet's
        masses and inertias (PyBullet has no energy API; massless links contribute nothing)."""
        T, V, _, _ = self._energy_terms()
        return T + V

    def momentum(self) -> np.ndarray:
        """Sum over bodies of (m v_COM, p_COM x m v_COM + I w) about the world origin (getAngularMomentum
        is not used: it omits terms)."""
        _, _, P, L = self._energy_terms()
        return np.concatenate([P, L])

    def close(self) -> None:
        if getattr(self, "cid", -1) >= 0:
            try:
                pybullet.disconnect(physicsClientId=self.cid)
            except pybullet.error:
                pass
            self.cid = -1


# --------------------------------------------------------------------------- wheel-ground contact
#
# Engines have no ideal rolling constraint: the rover's wheels run in frictional contact with a ground
# plane (docs/engines.md, "The rover's wheel-ground contact"), the scenario's contact description
# (redham.scenarios.rover.rover_contact) says where and how hard.


#: PyBullet contact stiffness (N/m) and damping (N s/m) of the wheels and the caster (``changeDynamics``),
#: which turn their contacts into Bullet's soft contact (ERP = h k / (h k + d), CFM = 1 / (h k + d)).
#: Chosen by measurement on the rover, 1 s at dt = 1e-3 (benchmarks/rover_contact_sweep.py, docs/engines.md
#: §7): the base sinks ~ m g / (3 k) (95 um at 1e6 N/m, 0.95 um at 1e8) while the slip stays ~1e-3 m/s
#: whatever k (Bullet's friction rows, not the normal's compliance, set it); above 1e8 the height still
#: falls as 1/k but the roll saturates at ~2.5e-7 rad and the slip rises 5 %, so 1e8 is kept.
PYBULLET_STIFFNESS = 1e8
PYBULLET_DAMPING = 1e4
PYBULLET_SOLVER_ITERATIONS = 200


def _pybullet_sphere(radius: float, pos) -> str:
    return (f'<collision><origin xyz="{float(pos[0])!r} {float(pos[1])!r} {float(pos[2])!r}" rpy="0 0 0"/>'
            f'<geometry><sphere radius="{float(radius)!r}"/></geometry></collision>')


def pybullet_collision(sim, i: int) -> str:
    """The URDF ``<collision>`` of body i: a wheel's sphere of radius b at its centre, the caster's sphere
    on the base, or nothing."""
    name = sim.model.bodies[i].name
    out = [_pybullet_sphere(w["radius"], sim._place[i].com_in_body[:3, 3])
           for w in sim.contact["wheels"] if w["body"] == name]
    cs = sim.contact["caster"]
    if cs["body"] == name:
        out.append(_pybullet_sphere(cs["radius"], cs["position"]))
    return "".join(out)


def _pybullet_link(sim, body: str):
    i = sim.model.body_index(body)
    return sim._trees[sim._tree_of[i]].bid, int(sim._body_link[i])


def pybullet_add_ground(sim) -> None:
    """A static ground plane, the wheels' friction, the caster's none, and their soft-contact parameters."""
    c, con = sim.cid, sim.contact
    mu, k, d = float(con["friction"]), PYBULLET_STIFFNESS, PYBULLET_DAMPING
    shape = pybullet.createCollisionShape(pybullet.GEOM_PLANE, physicsClientId=c)
    sim.ground = pybullet.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape,
                                          basePosition=[0.0, 0.0, float(con["ground_z"])], physicsClientId=c)
    # Bullet multiplies the two bodies' friction coefficients: the plane's 1 leaves the wheels' mu, and the
    # caster's 0 makes it frictionless
    pybullet.changeDynamics(sim.ground, -1, lateralFriction=1.0, rollingFriction=0.0, spinningFriction=0.0,
                            restitution=0.0, physicsClientId=c)
    cs = con["caster"]
    for body, f in [*((w["body"], mu) for w in con["wheels"]), (cs["body"], float(cs["friction"]))]:
        bid, link = _pybullet_link(sim, body)
        pybullet.changeDynamics(bid, link, lateralFriction=f, rollingFriction=0.0, spinningFriction=0.0,
                                restitution=0.0, contactStiffness=k, contactDamping=d, physicsClientId=c)
    # contactSlop (default 1e-5 m) is subtracted from the depth: 0, so the normal force is k x depth
    pybullet.setPhysicsEngineParameter(numSolverIterations=PYBULLET_SOLVER_ITERATIONS, contactSlop=0.0,
                                       physicsClientId=c)
    sim.contact_note = (
        f"wheel-ground contact (engines/pybullet.py): free base on a static plane; wheels are collision spheres "
        f"r = b, lateral friction mu = {mu:g}; caster a sphere r = {cs['radius']:g} m, friction "
        f"{cs['friction']:g}; rolling and spinning friction 0, soft contact k = {k:g} N/m, d = {d:g} N s/m, "
        f"{PYBULLET_SOLVER_ITERATIONS} solver iterations; the contact carries the weight (no preload)")


class PybulletAdapter:
    name = "pybullet"

    def version(self) -> str:
        try:
            return version("pybullet")
        except PackageNotFoundError:   # metadata missing: the API version is all PyBullet says about itself
            return f"api {pybullet.getAPIVersion()}"

    def integrators(self) -> dict[str, Integrator]:
        return dict(_INTEGRATORS)

    def default_configs(self) -> list[tuple[str, float]]:
        return [("euler", 1e-3)]

    def joint_support(self) -> dict[str, JointSupport]:
        return charts.support_table(_describe)

    def contact_support(self, integrator: str) -> str | None:
        """PyBullet's one integrator realises the rover's wheel-ground contact (a free base on a plane)."""
        return None

    def build(self, model: MultibodyModel, integrator: str, dt: float,
              contact: dict | None = None) -> PybulletSimulation:
        key = integrator.lower()
        if key not in _INTEGRATORS:
            raise ValueError(f"unknown PyBullet integrator {integrator!r}; known: {', '.join(_INTEGRATORS)}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"PyBullet needs a positive fixed step, got dt = {dt}")
        if contact is None:
            return PybulletSimulation(model, key, dt)
        return PlanarView(PybulletSimulation(floating_model(model), key, dt, contact), model)


ADAPTER = PybulletAdapter()
