"""Wheel-ground contact for nonholonomic scenarios: how each engine realises a rolling constraint.

Engines have no ideal rolling constraint, so the rover of paper 002 §7 runs in
them with its wheels in frictional contact with a ground plane; the slip the
harness then measures (``omega_a(qdot)`` from the engine's state) is how well
the engine's contact model realises the nonholonomic constraint.  The
contact is described by the scenario (``scenarios.rover.rover_contact``: wheel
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
