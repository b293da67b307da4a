"""Wheel-ground contact for nonholonomic scenarios: how each engine realises a rolling constraint.

Engines have no ideal rolling constraint, so the rover of paper 002 §7 runs in
them with its wheels in frictional contact with a ground plane; the slip the
harness then measures (``omega_a(qdot)`` from the engine's state) is how well
the engine's contact model realises the nonholonomic constraint.  The
contact is described by the scenario (``redham.scenarios.rover.rover_contact``: wheel
bodies, radius b, ground height, friction, normal load), never guessed here.

The model is the reference model unchanged: the base on its planar joint at
the axle height (it plays a frictionless caster, holding the base up and
upright), the wheels on their revolute joints.  Each wheel's collision shape
is a sphere of radius b at its centre: a single contact point at the bottom
of the wheel, as in the paper (a cylinder's line contact across the wheel's
width would resist the wheel's pivoting when the rover turns, which the ideal
constraint does not).  Friction is sliding (Coulomb) only, rolling and
spinning friction 0.

Normal load.  The planar joint fixes the wheels' height: no coordinate moves a
wheel vertically, the contact normal's Jacobian is zero and the weight is
carried by the joint, not by the ground.  A rigid (complementarity) contact
would then push with no force at all, and a downward force on a wheel would
also go into the joint.  The normal force therefore comes from each engine's
contact compliance through a penetration preload: the plane is lifted by a
depth ``delta`` above z = -b, chosen so that each wheel's normal force is the
scenario's ``normal_load_N`` (m_tot g / 2, what a free rover resting on two
wheels puts on each).  The penetration is constant along the run (the wheels
stay upright at a fixed height), so the normal force is constant too.  Every
adapter reports the depth and the resulting force in its run's ``reason``.
"""
from __future__ import annotations

import numpy as np


def wheel_indices(model, contact: dict) -> list[int]:
    return [model.body_index(w["body"]) for w in contact["wheels"]]


# --------------------------------------------------------------------------- MuJoCo

#: MuJoCo's stiffest contact (measured on the rover: the lateral slip is ~ v theta' dt, first order in the
#: step, from the friction frame fixed at the step's start while the base turns; the rolling slip is ~ dt^2;
#: neither changes with impratio 10..1000 or 20 noslip iterations, so those are left at MuJoCo's defaults): impedance 0.9999 (the documented maximum, kept constant over depth so
#: force is linear in the preload), solref time constant 2 dt (the smallest MuJoCo accepts without
#: disabling its safety clamp), critical damping; elliptic friction cone; the Newton solver.
MUJOCO_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
MUJOCO_NOSLIP_ITERATIONS = 0


def mujoco_add_contact(sim, spec, bodies) -> None:
    """Add the ground plane and a sphere per wheel to ``spec`` (before compiling) and enable contact."""
    import mujoco
    c = sim.contact
    mu = float(c["friction"])
    o = spec.option
    o.disableflags = int(o.disableflags) & ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    o.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    o.solver = mujoco.mjtSolver.mjSOL_NEWTON
    o.iterations = 100
    o.tolerance = 1e-12
    o.noslip_iterations = MUJOCO_NOSLIP_ITERATIONS
    solref = (2.0 * sim.dt, 1.0)
    g = spec.worldbody.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE)
    g.size = [0.0, 0.0, 1.0]
    g.pos = [0.0, 0.0, float(c["ground_z"])]
    g.contype, g.conaffinity = 0, 1
    g.condim = 3
    g.friction = [mu, 0.0, 0.0]
    g.solref, g.solimp = solref, MUJOCO_SOLIMP
    g.margin = 0.0
    for w in c["wheels"]:
        i = sim.model.body_index(w["body"])
        wg = bodies[i].add_geom(name=f"wheel_{w['body']}", type=mujoco.mjtGeom.mjGEOM_SPHERE)
        wg.size = [float(w["radius"]), 0.0, 0.0]
        wg.pos = sim._place[i].com_in_body[:3, 3]
        wg.contype, wg.conaffinity = 1, 0          # wheels touch the ground only, never each other
        wg.condim = 3
        wg.friction = [mu, 0.0, 0.0]
        wg.solref, wg.solimp = solref, MUJOCO_SOLIMP
        wg.margin = 0.0
        wg.mass = 0.0
    sim._solref = solref


def _mujoco_normal_forces(sim) -> np.ndarray:
    import mujoco
    m, d = sim.m, sim.d
    mujoco.mj_forward(m, d)
    sim._fresh = False
    f6 = np.zeros(6)
    out = []
    for k in range(d.ncon):
        mujoco.mj_contactForce(m, d, k, f6)
        out.append(f6[0])
    return np.array(out)


def mujoco_calibrate(sim, delta0: float = 1e-4) -> None:
    """Lift the plane by the depth that gives each wheel the scenario's normal load (force is linear in it)."""
    import mujoco
    c = sim.contact
    gid = mujoco.mj_name2id(sim.m, mujoco.mjtObj.mjOBJ_GEOM, "ground")
    z0 = float(c["ground_z"])
    sim.m.geom_pos[gid, 2] = z0 + delta0
    f0 = _mujoco_normal_forces(sim)
    if len(f0) != len(c["wheels"]) or not np.all(f0 > 0):
        raise RuntimeError(f"MuJoCo wheel-ground calibration: {len(f0)} contacts with normal forces {f0}")
    delta = delta0 * float(c["normal_load_N"]) / float(np.mean(f0))
    sim.m.geom_pos[gid, 2] = z0 + delta
    f = _mujoco_normal_forces(sim)
    sim.contact_depth_m, sim.contact_normal_N = delta, f
    sim.contact_note = (
        f"wheel-ground contact (engines/contact.py): spheres r = b on a plane, condim 3, mu = {c['friction']:g}, "
        f"elliptic cone, Newton solver, solref ({sim._solref[0]:g} s, 1) = 2 dt, solimp dmax = "
        f"{MUJOCO_SOLIMP[1]:g}, noslip iterations {MUJOCO_NOSLIP_ITERATIONS}; the planar joint carries the weight, "
        f"so the normal force is a preload: plane lifted {delta * 1e3:.4g} mm into the wheels, "
        f"normal force {', '.join(f'{x:.4g}' for x in f)} N (target m_tot g / 2 = {c['normal_load_N']:.4g} N)")


# --------------------------------------------------------------------------- PyBullet

#: PyBullet contact stiffness (N/m) and damping (N s/m) of the wheels (``changeDynamics``), which turn
#: the wheel-ground contact into Bullet's soft contact (ERP = h k / (h k + d), CFM = 1 / (h k + d)); with
#: the normal Jacobian zero, the normal force is k x (depth - contactSlop) whatever the step.  Without
#: them (Bullet's rigid contact) the normal impulse of a zero-Jacobian row is 0 and there is no friction.
#: Measured on the rover (5 s, dt 1e-3): k = 1e5 .. 1e8 and d = 0 .. 1e4, 200 or 1000 solver iterations
#: give the same slip to 1e-15 (friction rows are rigid velocity constraints; only the normal is soft).
PYBULLET_STIFFNESS = 1e8
PYBULLET_DAMPING = 1e4
PYBULLET_SOLVER_ITERATIONS = 200


def pybullet_collision(sim, i: int) -> str:
    """The URDF ``<collision>`` of body i: a sphere of radius b at the wheel centre, or nothing."""
    for w in sim.contact["wheels"]:
        if w["body"] == sim.model.bodies[i].name:
            p = sim._place[i].com_in_body[:3, 3]
            return (f'<collision><origin xyz="{p[0]!r} {p[1]!r} {p[2]!r}" rpy="0 0 0"/>'
                    f'<geometry><sphere radius="{float(w["radius"])!r}"/></geometry></collision>')
    return ""


def _pybullet_wheel_links(sim):
    out = []
    for w in sim.contact["wheels"]:
        i = sim.model.body_index(w["body"])
        out.append((sim._trees[sim._tree_of[i]].bid, int(sim._body_link[i])))
    return out


def pybullet_add_ground(sim) -> None:
    """A static ground plane lifted by the preload depth, the wheels' friction and soft-contact parameters."""
    import pybullet
    c, con = sim.cid, sim.contact
    mu, k, d = float(con["friction"]), PYBULLET_STIFFNESS, PYBULLET_DAMPING
    delta = float(con["normal_load_N"]) / k
    shape = pybullet.createCollisionShape(pybullet.GEOM_PLANE, physicsClientId=c)
    sim.ground = pybullet.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape,
                                          basePosition=[0.0, 0.0, float(con["ground_z"]) + delta],
                                          physicsClientId=c)
    # Bullet multiplies the two bodies' friction coefficients: the plane's 1 leaves the wheels' mu
    pybullet.changeDynamics(sim.ground, -1, lateralFriction=1.0, rollingFriction=0.0, spinningFriction=0.0,
                            restitution=0.0, physicsClientId=c)
    for bid, link in _pybullet_wheel_links(sim):
        pybullet.changeDynamics(bid, link, lateralFriction=mu, rollingFriction=0.0, spinningFriction=0.0,
                                restitution=0.0, contactStiffness=k, contactDamping=d, physicsClientId=c)
    # contactSlop (default 1e-5 m) is subtracted from the depth: 0, so the preload is k x depth exactly
    pybullet.setPhysicsEngineParameter(numSolverIterations=PYBULLET_SOLVER_ITERATIONS, contactSlop=0.0,
                                       physicsClientId=c)
    sim.contact_depth_m = delta
    sim.contact_note = (
        f"wheel-ground contact (engines/contact.py): collision spheres r = b on a static plane, lateral friction "
        f"mu = {mu:g}, rolling and spinning friction 0, soft contact k = {k:g} N/m, d = {d:g} N s/m, "
        f"{PYBULLET_SOLVER_ITERATIONS} solver iterations; the planar joint carries the weight, so the normal "
        f"force is a preload: plane lifted {delta * 1e3:.4g} mm into the wheels, k x depth = "
        f"{con['normal_load_N']:.4g} N per wheel (m_tot g / 2)")


def pybullet_normal_forces(sim) -> np.ndarray:
    """Normal force (N) of every wheel-ground contact point of the last step."""
    import pybullet
    return np.array([p[9] for p in pybullet.getContactPoints(bodyA=sim.ground, physicsClientId=sim.cid)])


# --------------------------------------------------------------------------- Drake

#: Drake point contact (sphere on half-space): stiffness of each of the two geometries (Drake combines
#: them in series, k = k1 k2 / (k1 + k2), so the pair's stiffness is half of it), no Hunt-Crossley
#: dissipation (the normal never moves), discrete contact approximation and stiction tolerance.
#: Measured on the rover (5 s, dt 1e-3): sap, lagged and tamsi give the same slip to 0.3 % (lateral
#: 9.3e-5 m/s, rolling 2.0e-5 m/s) and COM error; SAP, Drake's convex solver, is kept.
DRAKE_STIFFNESS = 2e7
DRAKE_APPROXIMATION = "sap"
DRAKE_STICTION_TOLERANCE = 1e-4


def drake_plant(sim, dt: float):
    """A discrete MultibodyPlant with a SceneGraph in a diagram builder, point contact."""
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, ContactModel
    from pydrake.systems.framework import DiagramBuilder
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=dt)
    plant.set_contact_model(ContactModel.kPoint)
    plant.set_discrete_contact_approximation(_drake_approximation())
    plant.set_stiction_tolerance(DRAKE_STICTION_TOLERANCE)
    return builder, plant


def _drake_approximation():
    from pydrake.multibody.plant import DiscreteContactApproximation as A
    return {"sap": A.kSap, "tamsi": A.kTamsi, "lagged": A.kLagged, "similar": A.kSimilar}[DRAKE_APPROXIMATION]


def drake_add_contact(sim, plant) -> None:
    """A sphere per wheel at its centre and the half-space z = ground_z + delta (before Finalize)."""
    from pydrake.geometry import HalfSpace, ProximityProperties, Sphere, AddContactMaterial
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction
    con = sim.contact
    mu = float(con["friction"])
    k_pair = DRAKE_STIFFNESS / 2.0
    delta = float(con["normal_load_N"]) / k_pair

    def props():
        p = ProximityProperties()
        AddContactMaterial(dissipation=0.0, point_stiffness=DRAKE_STIFFNESS, friction=CoulombFriction(mu, mu),
                           properties=p)
        p.AddProperty("material", "relaxation_time", 0.0)
        return p

    X_WG = RigidTransform(HalfSpace.MakePose(np.array([0.0, 0.0, 1.0]),
                                             np.array([0.0, 0.0, float(con["ground_z"]) + delta])))
    plant.RegisterCollisionGeometry(plant.world_body(), X_WG, HalfSpace(), "ground", props())
    for w in con["wheels"]:
        i = sim.model.body_index(w["body"])
        X_BG = RigidTransform(sim.place[i].com_in_body[:3, 3])
        plant.RegisterCollisionGeometry(sim.bodies[i], X_BG,
                                        Sphere(float(w["radius"])), f"wheel_{w['body']}", props())
    sim.contact_depth_m = delta
    sim.contact_note = (
        f"wheel-ground contact (engines/contact.py): discrete plant, {DRAKE_APPROXIMATION} contact approximation, "
        f"point contact of spheres r = b on a half-space, Coulomb mu = {mu:g}, point stiffness "
        f"{DRAKE_STIFFNESS:g} N/m per geometry ({k_pair:g} N/m the pair), no dissipation, stiction tolerance "
        f"{DRAKE_STICTION_TOLERANCE:g} m/s; the planar joint carries the weight, so the normal force is a "
        f"preload: half-space lifted {delta * 1e3:.4g} mm into the wheels, k x depth = "
        f"{con['normal_load_N']:.4g} N per wheel (m_tot g / 2)")


def drake_normal_forces(sim) -> np.ndarray:
    res = sim.plant.get_contact_results_output_port().Eval(sim.context)
    return np.array([res.point_pair_contact_info(k).contact_force()[2]
                     for k in range(res.num_point_pair_contacts())])
