"""Drake adapter: a MultibodyPlant built through pydrake's API from the reference model.

Frames (engines/convert.py): Drake body ``B_i`` carries the frame of its joint
``J_i``.  A reference joint becomes one Drake joint (*native*) or a chain of
Drake joints through massless bodies (*composed*); each link of the chain, a
*segment*, moves a subset of the reference chart's coordinates, and the
product of the segments' displacements is the joint's ``y_i(theta)`` exactly
(the reference chart is a product of exponentials).  engines/charts.py plans
the chain; the universal joint and the Drake classes and notes are decided
here.  A segment's Drake joint
has its frame F on the inboard body at ``P G`` and its frame M on the
outboard body at ``G`` (``P`` the joint's placement in its parent for the
first segment, identity after), so that ``X_FM = G^-1 y_s G``; ``G`` aligns
the Drake joint's canonical axes with the segment's.

Segment kinds and their state maps (``y_s = (R, p)``, ``w_s = (v, w)`` the
segment's twist in its moving frame, linear first):

* 1-d.o.f. (``RevoluteJoint``, ``PrismaticJoint``, ``ScrewJoint``), from one
  row ``xi = (v, w)`` of the chart: axis ``w/|w|`` through ``p = w x v / |w|^2``
  with pitch ``h = w.v / |w|^2`` metres per radian (Drake's ``screw_pitch`` is
  per revolution: ``2 pi h``, same sign), or a translation along ``v``.  Drake
  coordinate = ``|w| theta`` (or ``|v| theta``);
* ``PlanarJoint`` (x, y, yaw) and ``UniversalJoint`` (orthogonal axes): the
  coordinates are the reference's;
* ``BallRpyJoint`` for an SO(3) Euler factor: angles from ``R`` (Drake's chart
  ``R_z R_y R_x``, singular at pitch = +-pi/2, is not the reference's),
  velocity ``w_FM_F = R w``;
* ``QuaternionFloatingJoint`` for a free joint: ``(quaternion(R), p)``,
  velocity ``(R w, R v)`` (angular first; ``R v`` is ``pdot``).

``u_engine = B thetadot`` with ``B`` block-diagonal over the segments, so the
mass matrix maps as ``B^T M B`` and generalised forces as
``tau_engine = B^-T tau``.  Accelerations go back through the exact
derivative of the map (no finite differences): with ``w_s = T_s thetadot``,
``T_s thetaddot = wdot_s - Tdot_s thetadot`` and ``Tdot_s thetadot =
sum_{l<m} thetadot_l thetadot_m [T_l, T_m]`` (Maurer-Cartan, reduction/joints.py).
The loops over segments are engines/charts.py's; the ball and free conventions
above are this adapter's ``_Codec``.

Everything not in the reference is off: gravity is ``model.gravity``, joints
are built with zero damping and without limits, no actuators (generalised
forces go through the applied-generalised-force port), no reflected inertia,
no geometry (except for a nonholonomic scenario's wheel-ground contact,
``build(..., contact=...)`` on the discrete plant: the base free
(engines/free_base.py), a sphere per wheel and a frictionless caster sphere
on a half-space, point contact, SAP; drake_add_contact).
"""
from __future__ import annotations

import importlib.metadata

import numpy as np
from pydrake.geometry import AddContactMaterial, HalfSpace, ProximityProperties, Sphere
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import (AddMultibodyPlantSceneGraph, ContactModel, CoulombFriction,
                                     DiscreteContactApproximation, MultibodyPlant)
from pydrake.multibody.tree import (BallRpyJoint, FixedOffsetFrame, PlanarJoint, PrismaticJoint,
                                    QuaternionFloatingJoint, RevoluteJoint, RotationalInertia, ScrewJoint,
                                    SpatialInertia, UniversalJoint, WeldJoint)
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder

from redham.engines import charts, convert
from redham.engines.base import Integrator, JointSupport, Unsupported
from redham.engines.free_base import PlanarView, floating_model
from redham.reduction import lie
from redham.reduction.joints import JointType
from redham.reduction.model import MultibodyModel

I4 = np.eye(4)
#: Target accuracy of the error-controlled integrators (Drake's relative, weighted local error).
ERROR_CONTROLLED_ACCURACY = 1e-8

#: Segment kind (engines/charts.py) -> Drake joint class.
_DRAKE_CLASS = {"revolute": "RevoluteJoint", "prismatic": "PrismaticJoint", "screw": "ScrewJoint",
                "planar": "PlanarJoint", "universal": "UniversalJoint", "ball": "BallRpyJoint",
                "free": "QuaternionFloatingJoint", "weld": "WeldJoint"}


# --------------------------------------------------------------------------- segments

def _universal(rows: np.ndarray) -> charts.Segment | None:
    """Orthogonal unit axes: one UniversalJoint, its canonical axes turned onto them; others are composed."""
    a1, a2 = rows[0, 3:] / np.linalg.norm(rows[0, 3:]), rows[1, 3:] / np.linalg.norm(rows[1, 3:])
    if abs(a1 @ a2) < 1e-14 and np.allclose(np.linalg.norm(rows[:, 3:], axis=1), 1.0, rtol=0, atol=1e-15):
        C = np.stack([a1, a2, np.cross(a1, a2)], axis=1)
        return charts.Segment("universal", (0, 1), lie.se3(R=C))
    return None


def _plan(jt: JointType) -> list[charts.Segment]:
    """The chain of Drake joints that represents ``jt`` exactly (empty for a weld)."""
    return charts.plan(jt, universal=_universal)


_NOTES = {"screw": "screw_pitch = 2 pi x pitch (m per revolution), same sign",
          "ball": "angles mapped through R (Drake's RPY chart R_z R_y R_x is singular at pitch +-pi/2)",
          "free": "(quaternion, p) and (w_F, pdot) mapped through (R, p)",
          "universal": "orthogonal axes, aligned by a constant rotation; other axes become two "
                       "RevoluteJoints through a massless body"}


def _describe(segs: list[charts.Segment]) -> JointSupport:
    return charts.describe(segs, _DRAKE_CLASS, _NOTES, ("body", "bodies"))


class _Codec:
    """Drake's ball and free segments (module docstring): ``BallRpyJoint`` angles from ``R``,
    ``QuaternionFloatingJoint`` ``(quaternion(R), p)``; velocities in F, ``(R w[, R v])``."""

    @staticmethod
    def positions(sl, y):
        R = y[:3, :3]
        if sl.seg.kind == "ball":
            return RollPitchYaw(RotationMatrix(R)).vector()
        return np.concatenate([lie.rotation_to_quaternion(R), y[:3, 3]])

    @staticmethod
    def displacement(sl, qe):
        if sl.seg.kind == "ball":
            return RollPitchYaw(qe[:3]).ToRotationMatrix().matrix(), None
        return lie.quaternion_to_rotation(qe[:4]), qe[4:7]

    @staticmethod
    def velocity_frame(sl, R):
        return R


_CODEC = _Codec()


# --------------------------------------------------------------------------- adapter

# --------------------------------------------------------------------------- wheel-ground contact
#
# Engines have no ideal rolling constraint: the rover's wheels run in frictional contact with a ground
# plane (docs/engines.md, "The rover's wheel-ground contact"), the scenario's contact description
# (redham.scenarios.rover.rover_contact) says where and how hard.


#: Drake point contact (spheres on a half-space) on the discrete plant with SAP: stiffness of each geometry
#: (Drake combines a pair's in series, k = k1 k2 / (k1 + k2), so the pair's is half of it), no
#: Hunt-Crossley dissipation (SAP's own damps the settling), stiction tolerance.  Chosen by measurement
#: on the rover, 1 s at dt = 1e-3 (benchmarks/rover_contact_sweep.py, docs/engines.md §7): from 2e6 to
#: 2e8 N/m the base's sinking falls 140 -> 1.7 um and the slip 1.0e-3 -> 6.6e-5 m/s; 2e9 changes neither
#: (SAP's near-rigid limit caps the effective stiffness at ~ m / dt^2) and costs 10 % more.  SAP, lagged
#: and similar agree to 0.2 % in slip and exactly in departure: SAP, Drake's convex solver, is kept.
DRAKE_STIFFNESS = 2e8
DRAKE_DISSIPATION = 0.0
DRAKE_APPROXIMATION = "sap"
DRAKE_STICTION_TOLERANCE = 1e-4


def drake_plant(sim, dt: float):
    """A discrete MultibodyPlant with a SceneGraph in a diagram builder, point contact."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=dt)
    plant.set_contact_model(ContactModel.kPoint)
    plant.set_discrete_contact_approximation(_drake_approximation())
    plant.set_stiction_tolerance(DRAKE_STICTION_TOLERANCE)
    return builder, plant


def _drake_approximation():
    """The chosen approximation only: Drake drops others between releases (Drake 1.58 has no kTamsi)."""
    return getattr(DiscreteContactApproximation, "k" + DRAKE_APPROXIMATION.capitalize())


def _drake_props(mu: float) -> ProximityProperties:
    p = ProximityProperties()
    AddContactMaterial(dissipation=DRAKE_DISSIPATION, point_stiffness=DRAKE_STIFFNESS,
                       friction=CoulombFriction(mu, mu), properties=p)
    p.AddProperty("material", "relaxation_time", 0.0)
    return p


def drake_add_contact(sim, plant) -> None:
    """A sphere per wheel at its centre, the caster sphere on the base, the half-space z = ground_z."""
    con = sim.contact
    mu = float(con["friction"])
    X_WG = RigidTransform(HalfSpace.MakePose(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, float(con["ground_z"])])))
    plant.RegisterCollisionGeometry(plant.world_body(), X_WG, HalfSpace(), "ground", _drake_props(mu))
    for w in con["wheels"]:
        i = sim.model.body_index(w["body"])
        X_BG = RigidTransform(sim.place[i].com_in_body[:3, 3])
        plant.RegisterCollisionGeometry(sim.bodies[i], X_BG, Sphere(float(w["radius"])), f"wheel_{w['body']}",
                                        _drake_props(mu))
    cs = con["caster"]
    # Drake combines a pair's friction as 2 mu1 mu2 / (mu1 + mu2): a caster of friction 0 is frictionless
    plant.RegisterCollisionGeometry(sim.bodies[sim.model.body_index(cs["body"])],
                                    RigidTransform(np.asarray(cs["position"], float)), Sphere(float(cs["radius"])),
                                    "caster", _drake_props(float(cs["friction"])))
    sim.contact_note = (
        f"wheel-ground contact (engines/drake.py): discrete plant, {DRAKE_APPROXIMATION} contact approximation, "
        f"free base; point contact of spheres on a half-space, wheels r = b with Coulomb mu = {mu:g}, caster "
        f"r = {cs['radius']:g} m with mu = {cs['friction']:g}; point stiffness {DRAKE_STIFFNESS:g} N/m per geometry "
        f"({DRAKE_STIFFNESS / 2:g} N/m the pair), dissipation {DRAKE_DISSIPATION:g} s/m, stiction tolerance "
        f"{DRAKE_STICTION_TOLERANCE:g} m/s; the contact carries the weight (no preload)")


class DrakeAdapter:
    name = "drake"

    def version(self) -> str:
        return importlib.metadata.version("drake")

    def integrators(self) -> dict[str, Integrator]:
        acc = f"error-controlled, target accuracy {ERROR_CONTROLLED_ACCURACY:g}, max step dt"
        return {
            "rk3": Integrator("rk3", 3, False, 1e-3, f"continuous plant, Drake runge_kutta3 ({acc})"),
            "rk5": Integrator("rk5", 5, False, 1e-3, f"continuous plant, Drake runge_kutta5 ({acc})"),
            "rk2-fixed": Integrator("rk2-fixed", 2, True, 1e-3,
                                    "continuous plant, Drake runge_kutta2 (fixed step only: no error estimate)"),
            "rk3-fixed": Integrator("rk3-fixed", 3, True, 1e-3, "continuous plant, Drake runge_kutta3, fixed step"),
            "rk5-fixed": Integrator("rk5-fixed", 5, True, 1e-3, "continuous plant, Drake runge_kutta5, fixed step"),
            "discrete": Integrator("discrete", 1, True, 1e-3,
                                   "discrete plant (time_step = dt): semi-implicit Euler without contact"),
        }

    def default_configs(self) -> list[tuple[str, float]]:
        return [("rk3", 1e-3), ("rk5-fixed", 1e-3), ("discrete", 1e-3)]

    def joint_support(self) -> dict[str, JointSupport]:
        return charts.support_table(lambda name, jt: _describe(_plan(jt)))

    def contact_support(self, integrator: str) -> str | None:
        """The rover's wheel-ground contact runs on the discrete plant only."""
        if integrator == "discrete":
            return None
        return ("drake: wheel-ground contact runs on the discrete plant only (integrator 'discrete'); the "
                "continuous plant's regularised friction is a stiff ODE")

    def build(self, model: MultibodyModel, integrator: str, dt: float,
              contact: dict | None = None) -> "DrakeSimulation":
        if integrator not in self.integrators():
            raise ValueError(f"drake: unknown integrator {integrator!r}; known: {', '.join(self.integrators())}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"drake: step must be positive, got {dt}")
        if contact is not None and self.contact_support(integrator):
            raise Unsupported(self.contact_support(integrator))
        if contact is None:
            return DrakeSimulation(model, integrator, float(dt))
        return PlanarView(DrakeSimulation(floating_model(model), integrator, float(dt), contact), model)


_SCHEME = {"rk2": "runge_kutta2", "rk3": "runge_kutta3", "rk5": "runge_kutta5"}


class DrakeSimulation:
    """One MultibodyPlant of one reference model, stepping with one integrator."""

    def __init__(self, model: MultibodyModel, integrator: str, dt: float, contact: dict | None = None):
        self.model, self.integrator, self.dt = model, integrator, dt
        self.contact = contact              # wheel-ground contact (below), None: no geometry
        self.contact_note: str | None = None
        self.place = convert.placements(model)
        self.plans = [_plan(j.type) for j in model.joints]
        discrete = integrator == "discrete"
        if contact is None:
            plant = MultibodyPlant(time_step=dt if discrete else 0.0)
        else:
            builder, plant = drake_plant(self, dt)
        plant.mutable_gravity_field().set_gravity_vector(np.asarray(model.gravity, float))
        self.bodies = []
        self.seg_joints: list[list] = []
        for i, (jnt, body, segs) in enumerate(zip(model.joints, model.bodies, self.plans)):
            inboard = plant.world_body() if jnt.parent < 0 else self.bodies[jnt.parent]
            P = self.place[i].joint_in_parent
            drake_joints = []
            if not segs:
                child = plant.AddRigidBody(body.name, self._inertia(i))
                plant.AddJoint(WeldJoint(jnt.name, inboard.body_frame(), child.body_frame(), RigidTransform(P)))
            for k, s in enumerate(segs):
                last = k == len(segs) - 1
                child = plant.AddRigidBody(body.name if last else f"{body.name}__massless{k}",
                                           self._inertia(i) if last else SpatialInertia.Zero())
                tag = jnt.name if len(segs) == 1 else f"{jnt.name}__{k}"
                F = plant.AddFrame(FixedOffsetFrame(f"{tag}__F", inboard.body_frame(), RigidTransform(P @ s.G)))
                M = plant.AddFrame(FixedOffsetFrame(f"{tag}__M", child.body_frame(), RigidTransform(s.G)))
                drake_joints.append(plant.AddJoint(self._joint(s, tag, F, M)))
                inboard, P = child, I4
            self.bodies.append(child)
            self.seg_joints.append(drake_joints)
        if contact is not None:
            drake_add_contact(self, plant)
        plant.Finalize()
        self.plant = plant
        self.slots = [charts.Slot(s, dj.position_start(), dj.velocity_start(),
                                  model.start[i] + np.array(s.cols, dtype=int))
                      for i, segs in enumerate(self.plans) for s, dj in zip(segs, self.seg_joints[i])]
        self.nq, self.nv = plant.num_positions(), plant.num_velocities()
        if self.nv != model.D:
            raise RuntimeError(f"drake: plant has {self.nv} velocities for a model with {model.D} coordinates")
        if contact is None:
            self.simulator = Simulator(plant)
            self.context = self.simulator.get_mutable_context()
        else:                               # plant and SceneGraph in a diagram; self.context is the plant's
            self.simulator = Simulator(builder.Build())
            self.context = plant.GetMyMutableContextFromRoot(self.simulator.get_mutable_context())
        self.tau_port = plant.get_applied_generalized_force_input_port()
        self._tau_e = np.zeros(self.nv)
        self.tau_port.FixValue(self.context, self._tau_e)
        if not discrete:
            scheme, _, mode = integrator.partition("-")
            integ = ResetIntegratorFromFlags(self.simulator, _SCHEME[scheme], dt)
            if mode == "fixed":
                integ.set_fixed_step_mode(True)
            else:
                integ.set_target_accuracy(ERROR_CONTROLLED_ACCURACY)
        self.k = 0
        self._ref: tuple[np.ndarray, np.ndarray] | None = None
        self._guess: np.ndarray | None = None
        self._state_dependent = charts.state_dependent(self.slots, model.D)
        self.set_state(np.zeros(model.D), np.zeros(model.D))

    # ---------------------------------------------------------------- construction helpers
    def _inertia(self, i: int) -> SpatialInertia:
        b = self.model.bodies[i]
        c = self.place[i].com_in_body
        I = c[:3, :3] @ np.asarray(b.inertia, float) @ c[:3, :3].T
        rot = RotationalInertia(I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2])
        return SpatialInertia.MakeFromCentralInertia(b.mass, c[:3, 3], rot)

    @staticmethod
    def _joint(s: charts.Segment, name: str, F, M):
        if s.kind == "revolute":
            return RevoluteJoint(name, F, M, s.axis, 0.0)
        if s.kind == "prismatic":
            return PrismaticJoint(name, F, M, s.axis, damping=0.0)
        if s.kind == "screw":
            return ScrewJoint(name, F, M, s.axis, 2 * np.pi * s.pitch, 0.0)
        if s.kind == "planar":
            return PlanarJoint(name, F, M, np.zeros(3))
        if s.kind == "universal":
            return UniversalJoint(name, F, M, 0.0)
        if s.kind == "ball":
            return BallRpyJoint(name, F, M, 0.0)
        if s.kind == "free":
            return QuaternionFloatingJoint(name, F, M, 0.0, 0.0)
        raise Unsupported(f"drake: no Drake joint for segment kind {s.kind!r}")

    # ---------------------------------------------------------------- state
    def set_state(self, q: np.ndarray, v: np.ndarray) -> None:
        q, v = np.asarray(q, float), np.asarray(v, float)
        if q.shape != (self.model.D,) or v.shape != (self.model.D,):
            raise ValueError(f"drake: state must have {self.model.D} coordinates and velocities")
        qe, ue = charts.engine_state(self.slots, _CODEC, q, v, self.nq, self.nv)
        self.plant.SetPositionsAndVelocities(self.context, np.concatenate([qe, ue]))
        self._ref = None          # the next get_state decodes the engine's state (an honest round trip)
        self._guess = q.copy()
        self.simulator.Initialize()

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The state in reference coordinates; FloatingPointError if Drake's is not finite."""
        if self._ref is None:
            x = self.plant.GetPositionsAndVelocities(self.context)
            if not np.all(np.isfinite(x)):
                raise FloatingPointError(f"drake ({self.integrator}, dt={self.dt:g}): non-finite state at "
                                         f"t = {self.k * self.dt:g}")
            q, v = charts.reference_state(self.slots, _CODEC, x[:self.nq], x[self.nq:], self.model.D, self._guess)
            self._ref = (q, v)
            self._guess = q.copy()
        return self._ref[0].copy(), self._ref[1].copy()

    def raw_state(self, out: np.ndarray | None = None) -> np.ndarray:
        """The plant's positions and velocities, copied into ``out`` (or a new array; the loop checks them)."""
        x = self.plant.GetPositionsAndVelocities(self.context)
        if out is None:
            return x
        out[:] = x
        return out

    def restore_raw(self, raw: np.ndarray) -> None:
        self.plant.SetPositionsAndVelocities(self.context, raw)
        self._ref = None

    def velocity_map(self) -> np.ndarray:
        """``B`` with ``u_drake = B thetadot`` at the current state (rows in Drake's velocity order)."""
        q, _ = self.get_state()
        return charts.velocity_map(self.slots, _CODEC, q, self.nv, self.model.D)

    # ---------------------------------------------------------------- outputs
    def _body_poses(self) -> np.ndarray:
        return np.stack([self.plant.EvalBodyPoseInWorld(self.context, b).GetAsMatrix4() for b in self.bodies])

    def link_poses(self) -> np.ndarray:
        return np.stack([X @ p.link_in_body for X, p in zip(self._body_poses(), self.place)])

    def com_positions(self) -> np.ndarray:
        return np.stack([(X @ p.com_in_body)[:3, 3] for X, p in zip(self._body_poses(), self.place)])

    def mass_matrix(self) -> np.ndarray:
        B = self.velocity_map()
        return B.T @ self.plant.CalcMassMatrix(self.context) @ B

    def _engine_tau(self, tau) -> np.ndarray:
        if tau is None:
            return np.zeros(self.nv)
        tau = np.asarray(tau, float)
        if tau.shape != (self.model.D,):
            raise ValueError(f"drake: tau must have {self.model.D} entries")
        return np.linalg.solve(self.velocity_map().T, tau)

    def _fix_tau(self, tau_e: np.ndarray) -> None:
        if not np.array_equal(tau_e, self._tau_e):
            self._tau_e = tau_e
            self.tau_port.FixValue(self.context, tau_e)

    def accelerations(self, tau=None) -> np.ndarray:
        """Reference qddot from Drake's forward dynamics (continuous: the plant's time derivatives,
        i.e. its articulated-body algorithm; discrete: ``M^-1 (tau + tau_g - C v)`` from Drake's terms)."""
        q, v = self.get_state()
        tau_e = self._engine_tau(tau)
        saved = self._tau_e
        self._fix_tau(tau_e)
        try:
            if self.integrator == "discrete":
                M = self.plant.CalcMassMatrix(self.context)
                rhs = tau_e + self.plant.CalcGravityGeneralizedForces(self.context) - self.plant.CalcBiasTerm(self.context)
                udot = np.linalg.solve(M, rhs)
            else:
                xdot = self.plant.EvalTimeDerivatives(self.context).CopyToVector()
                udot = xdot[self.nq:]
        finally:
            self._fix_tau(saved)
        return charts.reference_accelerations(self.slots, _CODEC, q, v, udot, self.model.D)

    def energy(self) -> float:
        return float(self.plant.CalcKineticEnergy(self.context) + self.plant.CalcPotentialEnergy(self.context))

    def momentum(self) -> np.ndarray:
        L = self.plant.CalcSpatialMomentumInWorldAboutPoint(self.context, np.zeros(3))
        return np.concatenate([L.translational(), L.rotational()])

    # ---------------------------------------------------------------- stepping
    def advance(self, steps: int, tau=None) -> None:
        """``steps`` steps with ``tau`` held: one ``AdvanceTo`` of the interval's end, unless ``tau`` acts
        on a ball or free segment, whose engine force changes with the state (then one per step).
        Error-controlled integrators take their own steps of at most ``dt`` inside the interval."""
        try:
            if tau is None or not np.any(np.asarray(tau)[self._state_dependent]):
                self._fix_tau(self._engine_tau(tau))
                self.k += steps
                self.simulator.AdvanceTo(self.k * self.dt)
            else:
                for _ in range(steps):
                    self._fix_tau(self._engine_tau(tau))
                    self.k += 1
                    self.simulator.AdvanceTo(self.k * self.dt)
                    self._ref = None          # _engine_tau decodes the state it maps through
        finally:
            self._ref = None

    def close(self) -> None:
        self.simulator = self.context = self.plant = None


ADAPTER = DrakeAdapter()
