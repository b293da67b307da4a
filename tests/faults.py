"""Damaged engines: one realistic defect of relative size eps injected through the engine's own API (issue 30).

The instrument of ``benchmarks/detection.py`` and ``tests/test_detection.py``: what a verdict catches is
measured by running it on engines known to be wrong by a known amount.  Each damaged engine is the real
adapter with one parameter of the engine's own model changed after the adapter built it, so the defect
sits where a release's regression or a user's leftover setting would: in the engine, not in redham.

Selecting them (a plugin, docs/engines.md "Adding an engine")::

    PYTHONPATH=tests REDHAM_PLUGINS=faults REDHAM_FAULTS=mujoco~damping~1e-4,pybullet~clock~1e-2 \\
        redham validate ROBOT --engines mujoco,pybullet

``REDHAM_FAULTS`` is a comma list of ``ENGINE~DEFECT~SIZE``.  Each named engine is replaced, under its own
name, by the damaged one (so its committed budgets apply, as to a new release of it), with the version
string ``<release>+DEFECT~SIZE``; at most one defect per engine.  Size 0 is the undamaged engine through
the same wrapper (the control: the wrapper itself changes nothing).  Worker processes import this module
too (they load ``REDHAM_PLUGINS``) and read the same variable, so a damaged engine runs everywhere the
real one does.  The toy Hamiltonian engine, ``hamiltonian`` (:class:`HamiltonianAdapter`), is registered
on import, undamaged unless ``REDHAM_FAULTS`` names it.

Defects (:data:`DEFECTS`; eps is the size; the scales are the reference model's, so that one eps means the
same on every engine):

- ``damping``: viscous damping ``c = eps * k * 1 s^-1`` on every joint coordinate except a free base's,
  ``k`` the mean diagonal of the metric K(q = 0) over those coordinates (001 (2.5)): a damping torque eps
  of the inertial torque at a rate of 1 rad/s per second.  MuJoCo ``dof_damping`` with its damper flag
  enabled; PyBullet ``changeDynamics(jointDamping)``; DART ``Joint.setDampingCoefficient``; Drake
  ``Joint.SetDampingVector`` (a context parameter).
- ``friction``: MuJoCo only, ``dof_frictionloss = eps * k * 1 s^-2`` (dry friction) with its flag enabled.
- ``clock``: the engine's own time step ``dt (1 + eps)`` while the harness believes ``dt`` (MuJoCo
  ``opt.timestep``, PyBullet ``setTimeStep``, DART ``World.setTimeStep``, Drake's discrete ``time_step``
  or the continuous integrators' maximum step, all set at build): the engine's clock runs fast by eps.
- ``gravity``: the engine's gravity ``g (1 + eps)`` (MuJoCo ``opt.gravity``, PyBullet ``setGravity``, DART
  ``World.setGravity``, Drake's ``UniformGravityFieldElement``).  Nothing to see without gravity.
- ``inertia``: MuJoCo only, ``body_inertia`` (principal moments) of the body with the largest rotational
  inertia times ``(1 + eps)``, its mass and COM untouched.
- ``coriolis``: the toy engine only, the velocity-dependent part of Hamilton's ``pdot``, ``dT/dq|_v``
  (001 (2.8)), times ``(1 + eps)``: Coriolis and gyroscopic terms off, the mass matrix exact.
"""
from __future__ import annotations

import importlib
import os
import sys
import types
from dataclasses import dataclass

import numpy as np

from redham.engines.base import ENGINE_MODULES, Integrator, JointSupport, Unsupported, register_engine
from redham.reduction.constrained import velocity_gradients
from redham.reduction.joints import JOINT_TYPES
from redham.reduction.model import (hamiltonian, kinematics, kinetic_gradient, legendre, link_poses, metric,
                                    metric_from_kinematics, potential_gradient, spatial_momentum)

ENV_VAR = "REDHAM_FAULTS"
TOY = "hamiltonian"

#: defect -> the engines whose own API carries it
DEFECTS: dict[str, tuple[str, ...]] = {
    "damping": ("mujoco", "pybullet", "dart", "drake"),
    "clock": ("mujoco", "pybullet", "dart", "drake"),
    "gravity": ("mujoco", "pybullet", "dart", "drake"),
    "friction": ("mujoco",),
    "inertia": ("mujoco",),
    "coriolis": (TOY,),
}


@dataclass(frozen=True)
class Fault:
    engine: str
    defect: str
    size: float

    @property
    def name(self) -> str:
        return f"{self.engine}~{self.defect}~{self.size:g}"


def parse(spec: str) -> Fault:
    """``ENGINE~DEFECT~SIZE`` -> :class:`Fault`; ValueError (one line) for anything else."""
    parts = spec.strip().split("~")
    if len(parts) != 3:
        raise ValueError(f"{ENV_VAR}: {spec!r} is not ENGINE~DEFECT~SIZE")
    engine, defect, size = parts[0].lower(), parts[1].lower(), parts[2]
    if defect not in DEFECTS:
        raise ValueError(f"{ENV_VAR}: unknown defect {defect!r}; known: {', '.join(DEFECTS)}")
    if engine not in DEFECTS[defect]:
        raise ValueError(f"{ENV_VAR}: {defect} is injected into {', '.join(DEFECTS[defect])} only, not {engine!r}")
    try:
        eps = float(size)
    except ValueError:
        raise ValueError(f"{ENV_VAR}: size {size!r} of {spec!r} is not a number") from None
    if not (np.isfinite(eps) and 0 <= eps < 1):
        raise ValueError(f"{ENV_VAR}: size {size!r} of {spec!r} must be in [0, 1)")
    return Fault(engine, defect, eps)


def faults_from_env() -> dict[str, Fault]:
    """engine -> its fault, from ``REDHAM_FAULTS``."""
    out: dict[str, Fault] = {}
    for spec in filter(None, (s.strip() for s in os.environ.get(ENV_VAR, "").split(","))):
        f = parse(spec)
        if f.engine in out:
            raise ValueError(f"{ENV_VAR}: two defects for {f.engine} ({out[f.engine].name}, {f.name}); one per engine")
        out[f.engine] = f
    return out


# --------------------------------------------------------------------------- the scales (reference model)

def _internal_coords(model) -> np.ndarray:
    """The coordinates of every joint but a free base's (a free joint has no joint damping in any engine)."""
    free = np.zeros(model.D, bool)
    for i, j in enumerate(model.joints):
        if j.type.name == "free":
            free[model.coords(i)] = True
    return ~free


def inertia_scale(model) -> float:
    """``k``: the mean diagonal of K(q = 0) over the internal coordinates (kg m^2, or kg for a prismatic one)."""
    inner = _internal_coords(model)
    if not inner.any():
        raise Unsupported("faults: the model has no joint to damp (a single free body)")
    return float(np.mean(np.diag(metric(model, np.zeros(model.D)))[inner]))


def heaviest_rotor(model) -> int:
    """The body whose rotational inertia (trace) is the largest: where the inertia defect goes."""
    return int(np.argmax([np.trace(np.asarray(b.inertia, float)) for b in model.bodies]))


# --------------------------------------------------------------------------- injection, per engine

def _mujoco(sim, model, f: Fault) -> None:
    import mujoco
    m, eps = sim.m, f.size
    if f.defect in ("damping", "friction"):
        dofs = np.ones(m.nv, bool)
        for j in range(m.njnt):
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
                dofs[m.jnt_dofadr[j]:m.jnt_dofadr[j] + 6] = False
        k = inertia_scale(model)
        if f.defect == "damping":
            m.dof_damping[dofs] = eps * k                       # 1 s^-1: see the module docstring
            m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_DAMPER)
        else:
            m.dof_frictionloss[dofs] = eps * k                  # 1 s^-2
            m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS)
    elif f.defect == "gravity":
        m.opt.gravity[:] = m.opt.gravity * (1 + eps)
    elif f.defect == "inertia":
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, model.bodies[heaviest_rotor(model)].name)
        m.body_inertia[b] *= 1 + eps


def _pybullet(sim, model, f: Fault) -> None:
    import pybullet
    c, eps = sim.cid, f.size
    if f.defect == "damping":
        k = inertia_scale(model)
        for tree in sim._trees:
            for link in tree.links:                             # the moving joints; a free base is the base
                pybullet.changeDynamics(tree.bid, link, jointDamping=eps * k, physicsClientId=c)
    elif f.defect == "gravity":
        pybullet.setGravity(*(np.asarray(model.gravity, float) * (1 + eps)), physicsClientId=c)


def _dart(sim, model, f: Fault) -> None:
    eps = f.size
    if f.defect == "damping":
        k = inertia_scale(model)
        for djs in sim.seg_joints:
            for dj in djs:
                if dj.getType() != "FreeJoint":
                    for i in range(dj.getNumDofs()):
                        dj.setDampingCoefficient(i, eps * k)
    elif f.defect == "gravity":
        sim.world.setGravity(np.asarray(model.gravity, float) * (1 + eps))


def _drake(sim, model, f: Fault) -> None:
    eps = f.size
    if f.defect == "damping":
        k = inertia_scale(model)
        for djs in sim.seg_joints:
            for dj in djs:
                if dj.type_name() != "quaternion_floating":
                    dj.SetDampingVector(sim.context, np.full(dj.num_velocities(), eps * k))
    elif f.defect == "gravity":
        sim.plant.mutable_gravity_field().set_gravity_vector(np.asarray(model.gravity, float) * (1 + eps))


def _toy(sim, model, f: Fault) -> None:
    sim.coriolis_error = f.size


_INJECT = {"mujoco": _mujoco, "pybullet": _pybullet, "dart": _dart, "drake": _drake, TOY: _toy}


class WrappedAdapter:
    """A real adapter (``base``) under its own name, every Protocol call forwarded but ``build`` (the
    subclass's: the base's build, then the damage) and ``version`` (the base's release + ``suffix``)."""

    def __init__(self, name: str, base, suffix: str):
        self.name, self._base, self._suffix = name, base, suffix

    def version(self) -> str:
        return f"{self._base.version()}+{self._suffix}"

    def integrators(self):
        return self._base.integrators()

    def default_configs(self):
        return self._base.default_configs()

    def joint_support(self):
        return self._base.joint_support()

    def contact_support(self, integrator):
        return self._base.contact_support(integrator)


class DamagedAdapter(WrappedAdapter):
    """The real adapter of ``fault.engine``, whose simulations carry the fault."""

    def __init__(self, fault: Fault, base):
        super().__init__(fault.engine, base, f"{fault.defect}~{fault.size:g}")
        self.fault = fault

    def build(self, model, integrator, dt, contact=None):
        f = self.fault
        if f.defect == "clock":                       # the engine's own step is set at build, by every engine
            return self._base.build(model, integrator, dt * (1 + f.size), contact)
        sim = self._base.build(model, integrator, dt, contact)
        _INJECT[f.engine](sim, model, f)
        return sim


# --------------------------------------------------------------------------- the toy Hamiltonian engine

class HamiltonianSimulation:
    """Hamilton's equations 001 (2.8) of the reference model in its own charts, ``pdot`` with its
    velocity-dependent part ``dT/dq|_v`` scaled by ``1 + coriolis_error``, stepped in (q, v) with
    ``qddot = K^-1 (pdot - Kdot v)``: semi-implicit Euler (``v`` first, then ``q`` with the new ``v``, as
    the first-order engines step) or classical RK4.  Mass matrix, energy and momentum are the
    reference's own, exactly."""

    contact_note = None

    def __init__(self, model, integrator: str, dt: float, coriolis_error: float = 0.0):
        self.model, self.integrator, self.dt, self.coriolis_error = model, integrator, float(dt), coriolis_error
        self.q, self.v = np.zeros(model.D), np.zeros(model.D)

    def _qddot(self, q, v, tau) -> np.ndarray:
        kin = kinematics(self.model, q)
        pdot = (1 + self.coriolis_error) * kinetic_gradient(self.model, kin, v) - potential_gradient(self.model, kin)
        if tau is not None:
            pdot = pdot + tau
        _, kdot_v = velocity_gradients(self.model, kin, v)
        return np.linalg.solve(metric_from_kinematics(self.model, kin), pdot - kdot_v)

    def set_state(self, q, v) -> None:
        self.q, self.v = np.array(q, float), np.array(v, float)

    def get_state(self):
        return self.q.copy(), self.v.copy()

    def link_poses(self) -> np.ndarray:
        return link_poses(self.model, kinematics(self.model, self.q))

    def com_positions(self) -> np.ndarray:
        return kinematics(self.model, self.q).g[:, :3, 3].copy()

    def advance(self, steps: int, tau=None) -> None:
        h, f = self.dt, self._qddot
        for _ in range(steps):
            q, v = self.q, self.v
            if self.integrator == "semi-implicit-euler":
                self.v = v + h * f(q, v, tau)
                self.q = q + h * self.v
                continue
            a1 = f(q, v, tau)
            v2 = v + h / 2 * a1
            a2 = f(q + h / 2 * v, v2, tau)
            v3 = v + h / 2 * a2
            a3 = f(q + h / 2 * v2, v3, tau)
            v4 = v + h * a3
            a4 = f(q + h * v3, v4, tau)
            self.q = q + h / 6 * (v + 2 * v2 + 2 * v3 + v4)
            self.v = v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)

    def mass_matrix(self) -> np.ndarray:
        return metric(self.model, self.q)

    def accelerations(self, tau=None) -> np.ndarray:
        return self._qddot(self.q, self.v, tau)

    def energy(self) -> float:
        return float(hamiltonian(self.model, self.q, legendre(self.model, self.q, self.v)))

    def momentum(self) -> np.ndarray:
        return spatial_momentum(self.model, self.q, self.v)

    def close(self) -> None:
        pass


class HamiltonianAdapter:
    name = TOY

    def version(self) -> str:
        return "0.1"

    def integrators(self) -> dict[str, Integrator]:
        return {"semi-implicit-euler": Integrator("semi-implicit-euler", 1, True, 1e-3,
                                                  "semi-implicit Euler on the reference's Hamilton equations"),
                "rk4": Integrator("rk4", 4, True, 1e-3, "classical RK4 on the reference's Hamilton equations")}

    def default_configs(self) -> list[tuple[str, float]]:
        return [("semi-implicit-euler", 1e-3), ("rk4", 1e-3)]

    def joint_support(self) -> dict[str, JointSupport]:
        return {name: JointSupport("native") for name in JOINT_TYPES}

    def contact_support(self, integrator: str) -> str | None:
        return f"{TOY}: no contact model"

    def build(self, model, integrator: str, dt: float, contact: dict | None = None) -> HamiltonianSimulation:
        if contact is not None:
            raise Unsupported(self.contact_support(integrator))
        return HamiltonianSimulation(model, integrator, dt)


# --------------------------------------------------------------------------- registration

def _register(engine: str, adapter) -> None:
    """``engine`` -> a module of its own whose ``ADAPTER`` is ``adapter()``, made on first use (the registry
    imports one ``ADAPTER`` per module, on the engine's first request, so an engine that is not installed
    or fails to load fails there, as the real one does, and importing this plugin loads no engine)."""
    name = f"{__name__}.{engine}"
    mod = types.ModuleType(name, f"the {engine} engine of {__name__}")

    def __getattr__(attr):
        if attr != "ADAPTER":
            raise AttributeError(attr)
        mod.ADAPTER = adapter()
        return mod.ADAPTER

    mod.__getattr__ = __getattr__
    sys.modules[name] = mod
    register_engine(engine, name)


def register() -> None:
    """Register the toy engine and every damaged engine ``REDHAM_FAULTS`` names, over the real one."""
    faults = faults_from_env()
    for engine, f in faults.items():
        if engine != TOY:
            module = ENGINE_MODULES[engine]
            if module.startswith(f"{__name__}."):       # registered already (this module imported again)
                continue
            _register(engine, lambda f=f, module=module: DamagedAdapter(f, importlib.import_module(module).ADAPTER))
    toy = faults.get(TOY)
    _register(TOY, HamiltonianAdapter if toy is None else lambda: DamagedAdapter(toy, HamiltonianAdapter()))


# Loaded as a plugin (named in REDHAM_PLUGINS) it registers its engines; imported by a test for its names and
# parsers it registers nothing, so the session's registry (and every test parametrised over it) stays as it was.
if __name__ in (m.strip() for m in os.environ.get("REDHAM_PLUGINS", "").split(",")):
    register()
