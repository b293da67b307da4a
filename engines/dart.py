"""DART adapter: a dartpy Skeleton built through its API from the reference model.

Frames (engines/convert.py): DART body node ``B_i`` carries the frame of its
joint ``J_i``.  A reference joint becomes one DART joint (*native*) or a chain
of DART joints through massless body nodes (*composed*); each link of the
chain, a *segment*, moves a subset of the reference chart's coordinates, and
the product of the segments' displacements is the joint's ``y_i(theta)``
exactly (the chart is a product of exponentials).  A segment's DART joint
has ``T_ParentBodyToJoint = P G`` and ``T_ChildBodyToJoint = G`` (``P`` the
joint's placement in its parent for the first segment, identity after), so
that its relative transform is ``G^-1 y_s G``.  engines/charts.py plans the
chain; universal joints, the translational joints and the DART classes and
notes are decided here.

Segment kinds and state maps (``y_s = (R, p)``, ``w_s = (v, w)`` the
segment's twist in its moving frame, linear first; DART twists are angular
first):

* 1-d.o.f. (``RevoluteJoint``, ``PrismaticJoint``, ``ScrewJoint``) from one
  chart row ``xi = (v, w)``: axis ``w/|w|`` through ``w x v / |w|^2``, pitch
  ``h = w.v / |w|^2`` metres per radian (DART's ``setPitch`` is per
  revolution, measured: ``2 pi h``, same sign), or a translation along ``v``;
  DART coordinate = ``|w| theta`` (or ``|v| theta``);
* ``TranslationalJoint2D``, ``TranslationalJoint``, ``PlanarJoint`` (all on
  their XY plane / axes, rotated onto the reference's by ``G``) and
  ``UniversalJoint`` (any two axes): DART's coordinates are the reference's.
  (``TranslationalJoint2D.setArbitraryPlane`` is not used: in dartpy 6.20 it
  moves the transform onto the new plane but leaves the relative Jacobian on
  XY, so mass matrix and dynamics disagree with the kinematics.);
* ``BallJoint`` for an SO(3) Euler factor: rotation vector ``log R``, velocity
  the child-frame angular velocity ``w``;
* ``FreeJoint`` for a free joint: ``(log R, p)`` of ``X_FM``, but velocity
  ``(R_P R w, R_P R v)`` — angular first, both expressed in the *parent body*
  frame, not in the joint frame F (``R_P`` is the rotation of
  ``T_ParentBodyToJoint``; for a root joint that is the world).  Measured on
  dartpy 6.20 and as in DART's FreeJoint.cpp: ``getRelativeJacobian() =
  diag(T^T, T^T)`` with ``T`` the rotation of the whole parent-to-child
  transform (with ``T_ChildBodyToJoint = I``, which this adapter uses).

``u_dart = B thetadot`` with ``B`` block-diagonal over segments: the mass
matrix maps as ``B^T M B``, generalised forces as ``tau_dart = B^-T tau``,
and accelerations back through the exact derivative of the map (Maurer-Cartan;
the loops are engines/charts.py's, shared with engines/drake.py, the ball and
free conventions above this adapter's ``_Codec``).

Everything not in the reference is off: gravity is ``model.gravity``
(DART's default is -9.81 z), zero damping, springs and Coulomb friction, no
limit enforcement, no shapes.  DART warns loudly about the zero-mass
intermediate nodes; the warnings are silenced around those calls only (the
conformance tests check that the composed chains reproduce the reference).
"""
from __future__ import annotations

import importlib.metadata

import dartpy as dart
import numpy as np

from redham.engines import charts, convert
from redham.engines.base import Integrator, JointSupport
from redham.engines.free_base import PlanarView, floating_model
from redham.engines.quiet import silenced
from redham.reduction import lie
from redham.reduction.joints import JointType
from redham.reduction.model import MultibodyModel

I4 = np.eye(4)
_I3 = np.eye(3)

#: Segment kind (engines/charts.py, plus DART's translational ones) -> DART joint class.
_DART_CLASS = {"revolute": "RevoluteJoint", "prismatic": "PrismaticJoint", "screw": "ScrewJoint",
               "planar": "PlanarJoint", "universal": "UniversalJoint", "ball": "BallJoint", "free": "FreeJoint",
               "translational2": "TranslationalJoint2D", "translational3": "TranslationalJoint", "weld": "WeldJoint"}
_CREATE = {"revolute": "createRevoluteJointAndBodyNodePair", "prismatic": "createPrismaticJointAndBodyNodePair",
           "screw": "createScrewJointAndBodyNodePair", "planar": "createPlanarJointAndBodyNodePair",
           "universal": "createUniversalJointAndBodyNodePair", "ball": "createBallJointAndBodyNodePair",
           "free": "createFreeJointAndBodyNodePair", "translational2": "createTranslationalJoint2DAndBodyNodePair",
           "translational3": "createTranslationalJointAndBodyNodePair", "weld": "createWeldJointAndBodyNodePair"}


# --------------------------------------------------------------------------- segments

def _universal(rows: np.ndarray) -> charts.Segment | None:
    """Any two non-parallel unit axes: one UniversalJoint with those axes."""
    if (np.allclose(np.linalg.norm(rows[:, 3:], axis=1), 1.0, rtol=0, atol=1e-15)
            and np.linalg.norm(np.cross(rows[0, 3:], rows[1, 3:])) > 1e-6):
        return charts.Segment("universal", (0, 1), axes=(rows[0, 3:], rows[1, 3:]))
    return None


def _orthonormal_translations(rows: np.ndarray) -> bool:
    return not np.any(rows[:, 3:]) and np.allclose(rows[:, :3] @ rows[:, :3].T, np.eye(len(rows)), rtol=0, atol=1e-14)


def _split(b: np.ndarray, start: int) -> list[charts.Segment]:
    """A factor's rows: right-handed orthonormal translation triples and orthonormal pairs as one
    TranslationalJoint / TranslationalJoint2D, every other row its own 1-d.o.f. joint."""
    segs: list[charts.Segment] = []
    k, dim = 0, b.shape[0]
    while k < dim:
        if k + 3 <= dim and _orthonormal_translations(b[k:k + 3]) and np.linalg.det(b[k:k + 3, :3]) > 0:
            C = b[k:k + 3, :3].T               # columns: the three translation directions
            segs.append(charts.Segment("translational3", tuple(range(start + k, start + k + 3)), lie.se3(R=C)))
            k += 3
        elif k + 2 <= dim and _orthonormal_translations(b[k:k + 2]):
            # XY plane rotated onto (t1, t2): setArbitraryPlane is broken in dartpy 6.20 (module docstring).
            t1, t2 = b[k, :3], b[k + 1, :3]
            C = np.stack([t1, t2, np.cross(t1, t2)], axis=1)
            segs.append(charts.Segment("translational2", (start + k, start + k + 1), lie.se3(R=C)))
            k += 2
        else:
            segs.append(charts.one_dof(start + k, b[k]))
            k += 1
    return segs


def _plan(jt: JointType) -> list[charts.Segment]:
    """The chain of DART joints that represents ``jt`` exactly (empty for a weld)."""
    return charts.plan(jt, universal=_universal, split=_split)


_NOTES = {"screw": "setPitch = 2 pi x pitch (m per revolution), same sign",
          "ball": "rotation vector log R, child-frame angular velocity",
          "free": "(log R, p) of X_FM; velocity (w, v_origin) in the parent body frame"}


def _describe(segs: list[charts.Segment]) -> JointSupport:
    return charts.describe(segs, _DART_CLASS, _NOTES, ("body node", "body nodes"))


class _Codec:
    """DART's ball and free segments (module docstring): positions ``log R`` (and ``p``); a ball's velocity
    is the child-frame ``w``, a free joint's ``(R_P R w, R_P R v)`` with ``R_P = sl.ctx``, the rotation of
    its ``T_ParentBodyToJoint``."""

    @staticmethod
    def positions(sl, y):
        if sl.seg.kind == "ball":
            return lie.so3_log(y[:3, :3])
        return np.concatenate([lie.so3_log(y[:3, :3]), y[:3, 3]])

    @staticmethod
    def displacement(sl, qe):
        return lie.so3_exp(qe[:3]), (None if sl.seg.kind == "ball" else qe[3:6])

    @staticmethod
    def velocity_frame(sl, R):
        return _I3 if sl.seg.kind == "ball" else sl.ctx @ R


_CODEC = _Codec()


# --------------------------------------------------------------------------- wheel-ground contact
#
# Engines have no ideal rolling constraint: the rover's base is free and its wheels and caster run in
# contact with the ground (docs/engines.md, "The rover's wheel-ground contact"; engines/free_base.py), the
# scenario's contact description (redham.scenarios.rover.rover_contact) says where.

#: DART's own contact: rigid (an LCP on velocities, Dantzig's boxed solver) with a box friction cone per
#: contact, the friction coefficient of a pair the smaller of its two shapes' (ContactConstraint), so a
#: caster of friction 0 is frictionless whatever the ground's.  Rigid contact has no stiffness to tune.
#: The ground is a static box whose top face is the plane (a half-space in effect: 1 m thick, 100 m wide).
DART_GROUND_SIZE = (100.0, 100.0, 1.0)
#: The collision detector: DART's own (primitive sphere-box).  Measured on the rover, 1 s at dt = 1e-3
#: (benchmarks/rover_contact_sweep.py): DART's, FCL's and Bullet's give the same departure (14 nm, 7.5e-9
#: and 1.4e-8 rad) and slip to 3e-9 m/s; DART's own is kept, as the issue asks for DART's own contact.
DART_COLLISION_DETECTOR = "dart"


def _dart_sphere(node, name: str, radius: float, pos, friction: float) -> None:
    sn = node.createShapeNode(dart.dynamics.SphereShape(float(radius)), name)
    sn.setRelativeTranslation(np.asarray(pos, float))
    sn.createCollisionAspect()
    sn.createDynamicsAspect()
    sn.getDynamicsAspect().setFrictionCoeff(float(friction))
    sn.getDynamicsAspect().setRestitutionCoeff(0.0)


def dart_add_contact(sim) -> None:
    """A collision sphere per wheel at its centre, the caster sphere on the base, and the ground box."""
    c = sim.contact
    mu = float(c["friction"])
    for w in c["wheels"]:
        i = sim.model.body_index(w["body"])
        _dart_sphere(sim.nodes[i], f"wheel_{w['body']}", w["radius"], sim.place[i].com_in_body[:3, 3], mu)
    cs = c["caster"]
    _dart_sphere(sim.nodes[sim.model.body_index(cs["body"])], "caster", cs["radius"], cs["position"],
                 float(cs["friction"]))
    ground = dart.dynamics.Skeleton("ground")
    joint, node = ground.createWeldJointAndBodyNodePair(None)
    joint.setTransformFromParentBodyNode(dart.math.Isometry3(
        lie.se3(p=(0.0, 0.0, float(c["ground_z"]) - DART_GROUND_SIZE[2] / 2))))
    sn = node.createShapeNode(dart.dynamics.BoxShape(np.array(DART_GROUND_SIZE)), "ground")
    sn.createCollisionAspect()
    sn.createDynamicsAspect()
    sn.getDynamicsAspect().setFrictionCoeff(mu)
    sn.getDynamicsAspect().setRestitutionCoeff(0.0)
    ground.setMobile(False)
    sim.world.addSkeleton(ground)
    detector = {"dart": dart.collision.DARTCollisionDetector, "fcl": dart.collision.FCLCollisionDetector,
                "bullet": dart.collision.BulletCollisionDetector}[DART_COLLISION_DETECTOR]()
    sim.world.getConstraintSolver().setCollisionDetector(detector)
    sim.ground = ground
    sim.contact_note = (
        f"wheel-ground contact (engines/dart.py): free base on a static ground box; wheels are collision "
        f"spheres r = b, friction mu = {mu:g}; caster a sphere r = {cs['radius']:g} m, friction "
        f"{cs['friction']:g}; DART's rigid LCP contact (boxed Dantzig), {DART_COLLISION_DETECTOR} collision "
        f"detector; the contact carries the weight (no preload)")


# --------------------------------------------------------------------------- adapter

class DartAdapter:
    name = "dart"

    def version(self) -> str:
        return importlib.metadata.version("dartpy")

    def integrators(self) -> dict[str, Integrator]:
        return {"semi-implicit-euler": Integrator(
            "semi-implicit-euler", 1, True, 1e-3,
            "World.step: v += dt a(q, v), then q advanced with the new v on the joint's group; "
            "dartpy 6.20 exposes no other integrator")}

    def default_configs(self) -> list[tuple[str, float]]:
        return [("semi-implicit-euler", 1e-3)]

    def joint_support(self) -> dict[str, JointSupport]:
        return charts.support_table(lambda name, jt: _describe(_plan(jt)))

    def contact_support(self, integrator: str) -> str | None:
        """DART's one integrator realises the rover's wheel-ground contact (a free base on a ground box)."""
        return None

    def build(self, model: MultibodyModel, integrator: str, dt: float,
              contact: dict | None = None) -> "DartSimulation":
        if integrator not in self.integrators():
            raise ValueError(f"dart: unknown integrator {integrator!r}; known: {', '.join(self.integrators())}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dart: step must be positive, got {dt}")
        if contact is None:
            return DartSimulation(model, integrator, float(dt))
        return PlanarView(DartSimulation(floating_model(model), integrator, float(dt), contact), model)


class DartSimulation:
    """One DART world holding one skeleton of one reference model."""

    def __init__(self, model: MultibodyModel, integrator: str, dt: float, contact: dict | None = None):
        self.model, self.integrator, self.dt = model, integrator, dt
        self.contact = contact              # wheel-ground contact (dart_add_contact), None: no shapes
        self.contact_note: str | None = None
        self.place = convert.placements(model)
        self.plans = [_plan(j.type) for j in model.joints]
        self.world = dart.simulation.World()
        self.world.setGravity(np.asarray(model.gravity, float))
        self.world.setTimeStep(dt)
        skel = dart.dynamics.Skeleton(model.name)
        self.nodes = []
        self.seg_joints: list[list] = []
        for i, (jnt, body, segs) in enumerate(zip(model.joints, model.bodies, self.plans)):
            inboard = None if jnt.parent < 0 else self.nodes[jnt.parent]
            P = self.place[i].joint_in_parent
            djs = []
            if not segs:
                dj, node = getattr(skel, _CREATE["weld"])(inboard)
                dj.setTransformFromParentBodyNode(dart.math.Isometry3(P))
                dj.setName(jnt.name)
            for k, s in enumerate(segs):
                dj, node = getattr(skel, _CREATE[s.kind])(inboard)
                dj.setTransformFromParentBodyNode(dart.math.Isometry3(P @ s.G))
                dj.setTransformFromChildBodyNode(dart.math.Isometry3(s.G))
                self._configure(dj, s)
                dj.setName(jnt.name if len(segs) == 1 else f"{jnt.name}__{k}")
                djs.append(dj)
                if k < len(segs) - 1:
                    node.setName(f"{body.name}__massless{k}")
                    with silenced(2):   # DART's C++ warnings about the deliberately massless node
                        node.setInertia(dart.dynamics.Inertia(0.0, np.zeros(3), np.zeros((3, 3))))
                inboard, P = node, I4
            node.setName(body.name)
            c = self.place[i].com_in_body
            node.setInertia(dart.dynamics.Inertia(body.mass, c[:3, 3], c[:3, :3] @ np.asarray(body.inertia, float)
                                                  @ c[:3, :3].T))
            node.setGravityMode(True)
            self.nodes.append(node)
            self.seg_joints.append(djs)
        self.world.addSkeleton(skel)
        self.skel = skel
        if contact is not None:
            dart_add_contact(self)
        self.slots = []
        for i, segs in enumerate(self.plans):
            for s, dj in zip(segs, self.seg_joints[i]):
                o = dj.getIndexInSkeleton(0)
                self.slots.append(charts.Slot(s, o, o, model.start[i] + np.array(s.cols, dtype=int),
                                              dj.getTransformFromParentBodyNode().matrix()[:3, :3]))
        self.n = skel.getNumDofs()
        if self.n != model.D:
            raise RuntimeError(f"dart: skeleton has {self.n} d.o.f. for a model with {model.D} coordinates")
        for i, node in enumerate(self.nodes):
            if node.getName() != model.bodies[i].name:
                raise RuntimeError(f"dart: body node {node.getName()!r} should be {model.bodies[i].name!r}")
        self.k = 0
        self._ref: tuple[np.ndarray, np.ndarray] | None = None
        self._poses: np.ndarray | None = None
        self._guess: np.ndarray | None = None
        self._state_dependent = charts.state_dependent(self.slots, model.D)
        self.set_state(np.zeros(model.D), np.zeros(model.D))

    @staticmethod
    def _configure(dj, s: charts.Segment) -> None:
        if s.kind in ("revolute", "prismatic", "screw"):
            dj.setAxis(s.axes[0])
        if s.kind == "screw":
            dj.setPitch(2 * np.pi * s.pitch)
        elif s.kind == "universal":
            dj.setAxis1(s.axes[0])
            dj.setAxis2(s.axes[1])
        elif s.kind in ("translational2", "planar"):
            dj.setXYPlane()
        dj.setLimitEnforcement(False)
        for d in range(dj.getNumDofs()):
            dj.setDampingCoefficient(d, 0.0)
            dj.setSpringStiffness(d, 0.0)
            dj.setCoulombFriction(d, 0.0)
            dj.setPositionLowerLimit(d, -np.inf)
            dj.setPositionUpperLimit(d, np.inf)
            dj.setVelocityLowerLimit(d, -np.inf)
            dj.setVelocityUpperLimit(d, np.inf)
            dj.setForceLowerLimit(d, -np.inf)
            dj.setForceUpperLimit(d, np.inf)

    # ---------------------------------------------------------------- state
    def set_state(self, q: np.ndarray, v: np.ndarray) -> None:
        q, v = np.asarray(q, float), np.asarray(v, float)
        if q.shape != (self.model.D,) or v.shape != (self.model.D,):
            raise ValueError(f"dart: state must have {self.model.D} coordinates and velocities")
        qe, ue = charts.engine_state(self.slots, _CODEC, q, v, self.n, self.n)
        self.skel.setPositions(qe)
        self.skel.setVelocities(ue)
        self._ref = self._poses = None    # the next reads decode the engine's state (an honest round trip)
        self._guess = q.copy()

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The state in reference coordinates; FloatingPointError if DART's is not finite."""
        if self._ref is None:
            qe, ue = self.skel.getPositions(), self.skel.getVelocities()
            if not (np.all(np.isfinite(qe)) and np.all(np.isfinite(ue))):
                raise FloatingPointError(f"dart ({self.integrator}, dt={self.dt:g}): non-finite state at "
                                         f"t = {self.k * self.dt:g}")
            q, v = charts.reference_state(self.slots, _CODEC, qe, ue, self.model.D, self._guess)
            self._ref = (q, v)
            self._guess = q.copy()
        return self._ref[0].copy(), self._ref[1].copy()

    def raw_state(self, out: np.ndarray | None = None) -> np.ndarray:
        """DART's positions and velocities, copied into ``out`` (or a new array; the loop checks them)."""
        if out is None:
            return np.concatenate((self.skel.getPositions(), self.skel.getVelocities()))
        out[:self.n] = self.skel.getPositions()
        out[self.n:] = self.skel.getVelocities()
        return out

    def restore_raw(self, raw: np.ndarray) -> None:
        self.skel.setPositions(raw[:self.n])
        self.skel.setVelocities(raw[self.n:])
        self._ref = self._poses = None

    def velocity_map(self) -> np.ndarray:
        """``B`` with ``u_dart = B thetadot`` at the current state (rows in DART's d.o.f. order)."""
        q, _ = self.get_state()
        return charts.velocity_map(self.slots, _CODEC, q, self.n, self.model.D)

    # ---------------------------------------------------------------- outputs
    def _body_poses(self) -> np.ndarray:
        """The nodes' world transforms, read once per state (a sample's poses and momentum share them:
        DART's getter costs 4 us a node); every call that changes the state clears them."""
        if self._poses is None:
            self._poses = np.stack([n.getWorldTransform().matrix() for n in self.nodes])
        return self._poses

    def link_poses(self) -> np.ndarray:
        return np.stack([X @ p.link_in_body for X, p in zip(self._body_poses(), self.place)])

    def com_positions(self) -> np.ndarray:
        return np.stack([n.getCOM() for n in self.nodes])

    def mass_matrix(self) -> np.ndarray:
        B = self.velocity_map()
        return B.T @ self.skel.getMassMatrix() @ B

    def _engine_tau(self, tau) -> np.ndarray:
        if tau is None:
            return np.zeros(self.n)
        tau = np.asarray(tau, float)
        if tau.shape != (self.model.D,):
            raise ValueError(f"dart: tau must have {self.model.D} entries")
        return np.linalg.solve(self.velocity_map().T, tau)

    def accelerations(self, tau=None) -> np.ndarray:
        """Reference qddot from DART's forward dynamics (``Skeleton.computeForwardDynamics``)."""
        q, v = self.get_state()
        self.skel.setForces(self._engine_tau(tau))
        try:
            self.skel.computeForwardDynamics()
            udot = self.skel.getAccelerations()
        finally:
            self.skel.setForces(np.zeros(self.n))
        return charts.reference_accelerations(self.slots, _CODEC, q, v, udot, self.model.D)

    def energy(self) -> float:
        return float(self.skel.computeKineticEnergy() + self.skel.computePotentialEnergy())

    def momentum(self) -> np.ndarray:
        """Sum over body nodes of DART's own momenta (body coordinates, about the node origin), moved to
        world coordinates about the world origin."""
        X = self._body_poses()        # the massless nodes carry no momentum
        R, p = X[:, :3, :3], X[:, :3, 3]
        lin = np.einsum("nij,nj->ni", R, [n.getLinearMomentum() for n in self.nodes])
        ang = np.einsum("nij,nj->ni", R, [n.getAngularMomentum() for n in self.nodes])
        return np.concatenate([lin.sum(axis=0), (ang + np.cross(p, lin)).sum(axis=0)])

    # ---------------------------------------------------------------- stepping
    def advance(self, steps: int, tau=None) -> None:
        """``steps`` calls of ``World.step`` with ``tau`` held (DART has no multi-step call and clears
        the forces after each step, so they are set before each; their image is recomputed only where
        it changes with the state, on a ball or free segment)."""
        skel, world = self.skel, self.world
        try:
            if tau is None:
                skel.setForces(np.zeros(self.n))
                for _ in range(steps):
                    world.step()
            elif not np.any(np.asarray(tau)[self._state_dependent]):
                f = self._engine_tau(tau)
                for _ in range(steps):
                    skel.setForces(f)
                    world.step()
            else:
                for _ in range(steps):
                    skel.setForces(self._engine_tau(tau))
                    world.step()
                    self._ref = None          # _engine_tau decodes the state it maps through
        finally:
            self.k += steps
            self._ref = self._poses = None

    def close(self) -> None:
        if self.world is not None:
            self.world.removeAllSkeletons()
        self.world = self.skel = None


ADAPTER = DartAdapter()
