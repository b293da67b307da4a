"""MuJoCo adapter: a reference model as an ``MjSpec``, states in the reference's charts.

Engine model.  Body B_i is a MuJoCo body whose frame is J_i's joint frame
(engines/convert.py); its inertial frame is the COM frame turned to the
principal axes of ``J_i`` (numpy's ``eigh``, so MuJoCo receives a diagonal
inertia and does no diagonalisation of its own).  No geoms, no contacts
(except for a nonholonomic scenario's wheel-ground contact, ``build(...,
contact=...)``: the base free (engines/free_base.py), a sphere geom per wheel
and a frictionless caster sphere on a ground plane, see mujoco_add_contact
below);
gravity is the model's; damping, armature, frictionloss and springs are 0 and
no joint is limited; inertia is never taken from geoms, ``balanceinertia`` is
off (a body MuJoCo rejects, e.g. for A + B < C, is ``Unsupported`` with
MuJoCo's message).

Joints.  MuJoCo applies the joints of one body in their order, each about the
body frame as already moved by the previous ones (``mj_kinematics``): the body
pose is ``X_0 E_1(q_1) E_2(q_2) ...``.  A reference chart ``y(theta) =
exp(theta_1 xi_1) ... exp(theta_d xi_d)`` is therefore reproduced exactly by
one MuJoCo joint per exponential, in chart order, all in one body: a twist
``(v, 0)`` is a slide along ``v``, a twist ``(p x a, a)`` a hinge about ``a``
through ``p``, and a whole Euler-angle SO(3) factor one ball joint (its
quaternion is the Euler product; the engine itself has no chart singularity).
A twist with ``v . w != 0`` (a screw) has no MuJoCo joint: helical joints are
``Unsupported`` (an equality constraint between a hinge and a slide is not
the reduced dynamics of a joint).  A free joint on a root body is MuJoCo's
free joint; elsewhere (MuJoCo allows free joints only under the world) it is
three slides and a ball.

MuJoCo 4.0.1 specifics.  Joint ``damping`` and ``stiffness`` are polynomial
coefficient vectors (a, b, c) in ``MjSpec``; ``mj_fullM`` takes ``(m, d, dst)``;
free joints have an ``align`` attribute (set false: aligning would move the body
frame to the inertial frame and change what ``qpos`` means); ``autoreset`` is
disabled so that a divergence raises here instead of silently resetting the
data; the energy flag is on for ``d.energy``.  Under the ``discrete`` integrator
``qacc`` is the step map ``(v+ - v)/h``, so :meth:`MujocoSimulation.accelerations`
evaluates ``mj_forward`` with a continuous-time integrator selected.

Velocities.  MuJoCo's ``qvel`` is ``u = B(theta) thetadot`` with ``B``
block-diagonal: the scale of each hinge/slide twist, the left-trivialised
tangent ``T_f`` of each Euler factor (a ball's ``qvel`` is its angular velocity
in the child frame), and for the native free joint ``u = (R_0 (xdot, ydot,
zdot), T_f thetadot_angles)`` (linear velocity of the body origin in world,
angular velocity in the body frame).  ``Bdot thetadot`` follows from the
Maurer-Cartan structure of the charts (reduction/joints.py), exactly.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from redham.reduction import lie
from redham.reduction.joints import JointType, Subgroup
from redham.reduction.model import MultibodyModel

from . import charts, convert
from .base import Integrator, JointSupport, Unsupported
from .free_base import PlanarView, floating_model

# MuJoCo's default warning handler prints the warning and appends it to MUJOCO_LOG.TXT in the working folder
# (the user's): a diverging run left a file there.  The adapter reads mjData's warning counters itself
# (``_check``), naming each warning in the run's failure, so the text has nowhere else to go.
mujoco.set_mju_user_warning(lambda text: None)

#: Relative size below which a twist component counts as zero when classifying
#: a chart's exponentials (slide / hinge / screw); basis twists are O(1).
_AXIS_TOL = 1e-12

_INTEGRATORS = {
    "euler": (mujoco.mjtIntegrator.mjINT_EULER,
              Integrator("euler", 1, True, 1e-3, "semi-implicit Euler (MuJoCo's default); no joint damping, "
                                                 "so no implicit damping term")),
    "rk4": (mujoco.mjtIntegrator.mjINT_RK4,
            Integrator("rk4", 4, True, 1e-3, "classical RK4; since 4.0.0 fourth order for ball/free "
                                             "orientations too (RKMK correction)")),
    "implicit": (mujoco.mjtIntegrator.mjINT_IMPLICIT,
                 Integrator("implicit", 1, True, 1e-3, "implicit in velocity, all force derivatives incl. RNE")),
    "implicitfast": (mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
                     Integrator("implicitfast", 1, True, 1e-3, "implicit in velocity without RNE derivatives "
                                                               "(gyroscopic terms kept for standalone free bodies)")),
    "discrete": (mujoco.mjtIntegrator.mjINT_DISCRETE,
                 Integrator("discrete", 1, True, 1e-3, "new in 4.0: constraint solve and implicit update in one "
                                                       "metric; qacc is the step map (v+ - v)/h")),
}


_WARNING_NAMES = ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_INERTIA")
_WARNINGS = np.array([int(getattr(mujoco.mjtWarning, n)) for n in _WARNING_NAMES])

# --------------------------------------------------------------------------- joints

@dataclass
class _Element:
    """One MuJoCo joint: ``kind`` in hinge/slide/ball/free, the reference coordinates it carries."""

    kind: str
    coord: int                  # first reference coordinate (global index)
    ncoord: int
    axis: np.ndarray | None = None
    pos: np.ndarray | None = None
    scale: float = 1.0          # qpos = scale * theta for hinge/slide
    factor: Subgroup | None = None
    euler: charts.EulerChart | None = None
    name: str = ""
    qadr: int = -1
    dadr: int = -1

    def twist(self) -> np.ndarray:
        """Unit-rate body twist of a hinge/slide in the body frame, linear first."""
        if self.kind == "slide":
            return np.concatenate([self.axis, np.zeros(3)])
        return np.concatenate([np.cross(self.pos, self.axis), self.axis])


def decompose(jt: JointType, *, root: bool, first_coord: int = 0) -> list[_Element]:
    """MuJoCo joints reproducing ``jt``'s chart exactly, in order; raises ``Unsupported`` if none does."""
    fs = jt.factors
    if root and charts.is_free_euler(jt):
        return [_Element("free", first_coord, 6, factor=fs[1], euler=charts.EulerChart(fs[1]))]
    out: list[_Element] = []
    c = first_coord
    for f in jt.factors:
        if charts.is_euler_factor(f):
            out.append(_Element("ball", c, 3, factor=f, euler=charts.EulerChart(f)))
            c += 3
            continue
        for xi in f.basis:
            v, w = xi[:3], xi[3:]
            nw, nv = np.linalg.norm(w), np.linalg.norm(v)
            if nw < _AXIS_TOL:
                out.append(_Element("slide", c, 1, axis=v / nv, pos=np.zeros(3), scale=nv))
            elif abs(v @ w) < _AXIS_TOL * max(1.0, nv) * nw:
                a = w / nw
                out.append(_Element("hinge", c, 1, axis=a, pos=np.cross(a, v / nw), scale=nw))
            else:
                raise Unsupported(f"{jt.name} joint: its chart has a screw motion (twist {xi.tolist()}, "
                                  f"pitch {v @ w / nw**2:.6g} m/rad); MuJoCo has no helical joint, and a "
                                  "hinge-slide equality constraint is not the joint's reduced dynamics")
            c += 1
    return out


def _describe(name: str, jt: JointType) -> JointSupport:
    els = decompose(jt, root=True)
    if not els:
        return JointSupport("native", "a body without joints (welded to its parent)")
    if len(els) == 1 and els[0].kind == "free":
        return JointSupport("native", "free joint on a root body; elsewhere composed in one body as "
                                      "3 slides then a ball (MuJoCo allows free joints only under the world)")
    if len(els) == 1:
        return JointSupport("native", els[0].kind)
    return JointSupport("composed", "one body with joints " + " then ".join(e.kind for e in els)
                        + " (successive transforms about the moving body frame = the chart's "
                          "product of exponentials, exactly)")


# --------------------------------------------------------------------------- simulation

class MujocoSimulation:
    """One ``MjModel``/``MjData`` pair of a reference model; every quantity in reference coordinates."""

    def __init__(self, model: MultibodyModel, integrator: str, dt: float, contact: dict | None = None):
        self.model = model
        self.contact = contact              # wheel-ground contact (below), None: no geoms
        self.contact_note: str | None = None
        self.integrator = integrator
        self.dt = float(dt)
        self._place = convert.placements(model)
        self._elements: list[list[_Element]] = []
        for i, j in enumerate(model.joints):
            self._elements.append(decompose(j.type, root=j.parent < 0, first_coord=int(model.start[i])))
        self.m = self._compile()
        self.d = mujoco.MjData(self.m)
        self._qpos, self._qvel, self._warning = self.d.qpos, self.d.qvel, self.d.warning   # views, cached
        self._warning_bytes = memoryview(self._warning.number)   # the counts' buffer: the getter costs µs a call
        self._warnings_seen = self._warning_bytes.tobytes()
        self._nq = self.m.nq
        if self.m.nv != model.D:
            raise RuntimeError(f"MuJoCo model has nv = {self.m.nv}, the reference D = {model.D}")
        for els in self._elements:
            for e in els:
                jid = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, e.name)
                e.qadr, e.dadr = int(self.m.jnt_qposadr[jid]), int(self.m.jnt_dofadr[jid])
        # The state read without per-joint loops for hinges and slides (index arrays); balls and free
        # joints, a few per model, one by one.
        flat = [(model.joints[i].pose, e) for i, els in enumerate(self._elements) for e in els]
        scalar = [e for _, e in flat if e.kind in ("hinge", "slide")]
        self._scalar_coord = np.array([e.coord for e in scalar], int)
        self._scalar_qadr = np.array([e.qadr for e in scalar], int)
        self._scalar_dadr = np.array([e.dadr for e in scalar], int)
        self._scalar_scale = np.array([e.scale for e in scalar], float)
        self._rotational = [(r0, e) for r0, e in flat if e.kind in ("ball", "free")]
        #: coordinates whose engine force ``B^-T tau`` changes with the state (an Euler chart's tangent)
        self._state_dependent = np.zeros(model.D, bool)
        for _, e in self._rotational:
            self._state_dependent[e.coord:e.coord + e.ncoord] = True
        self._bid = np.array([mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, b.name) for b in model.bodies])
        self._link_in_body = np.stack([p.link_in_body for p in self._place])
        self._q_last = np.zeros(model.D)
        self._fresh = False
        self.set_state(np.zeros(model.D), np.zeros(model.D))

    # ---------------------------------------------------------------- build
    def _compile(self) -> mujoco.MjModel:
        model = self.model
        spec = mujoco.MjSpec()
        spec.modelname = model.name
        c = spec.compiler
        c.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
        c.balanceinertia = False
        c.fusestatic = False
        c.alignfree = False
        c.boundmass = 0.0
        c.boundinertia = 0.0
        c.autolimits = False
        o = spec.option
        o.timestep = self.dt
        o.gravity = model.gravity
        o.integrator = _INTEGRATORS[self.integrator][0]
        o.disableflags = int(mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_LIMIT
                             | mujoco.mjtDisableBit.mjDSBL_AUTORESET | mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS
                             | mujoco.mjtDisableBit.mjDSBL_SPRING | mujoco.mjtDisableBit.mjDSBL_DAMPER)
        o.enableflags = int(mujoco.mjtEnableBit.mjENBL_ENERGY)
        bodies = []
        for i, (b, j) in enumerate(zip(model.bodies, model.joints)):
            parent = spec.worldbody if j.parent < 0 else bodies[j.parent]
            pl = self._place[i]
            mb = parent.add_body(name=b.name)
            mb.pos = pl.joint_in_parent[:3, 3]
            mb.quat = lie.rotation_to_quaternion(pl.joint_in_parent[:3, :3])
            ev, Q = np.linalg.eigh(np.asarray(b.inertia, float))
            if np.linalg.det(Q) < 0:
                Q[:, 0] *= -1.0
            mb.explicitinertial = True
            mb.mass = float(b.mass)
            mb.ipos = pl.com_in_body[:3, 3]
            mb.iquat = lie.rotation_to_quaternion(pl.com_in_body[:3, :3] @ Q)
            mb.inertia = ev
            for k, e in enumerate(self._elements[i]):
                e.name = f"{j.name}#{k}"
                if e.kind == "free":
                    mj = mb.add_freejoint(name=e.name)
                    mj.align = mujoco.mjtAlignFree.mjALIGNFREE_FALSE
                else:
                    mj = mb.add_joint(name=e.name)
                    mj.type = {"hinge": mujoco.mjtJoint.mjJNT_HINGE, "slide": mujoco.mjtJoint.mjJNT_SLIDE,
                               "ball": mujoco.mjtJoint.mjJNT_BALL}[e.kind]
                    if e.kind != "ball":
                        mj.axis = e.axis
                        mj.pos = e.pos
                    mj.ref = 0.0
                mj.limited = mujoco.mjtLimited.mjLIMITED_FALSE
                mj.damping = np.zeros(3)     # 4.0: damping is a polynomial (a, b, c)
                mj.armature = 0.0
                mj.frictionloss = 0.0
                mj.stiffness = np.zeros(3)
            bodies.append(mb)
        if self.contact is not None:
            mujoco_add_contact(self, spec, bodies)
        try:
            return spec.compile()
        except Exception as err:  # MuJoCo's compiler rejects the model: say which body and why
            raise Unsupported(f"MuJoCo rejects the model: {err}") from err

    # ---------------------------------------------------------------- conventions
    def _B(self, q: np.ndarray, v: np.ndarray | None = None):
        """``B`` with ``qvel = B thetadot`` at ``q``, and (if ``v`` given) ``Bdot thetadot``."""
        D = self.model.D
        B = np.zeros((D, D))
        Bdv = np.zeros(D)
        for i, els in enumerate(self._elements):
            r0 = self.model.joints[i].pose
            for e in els:
                c, a = e.coord, e.dadr
                if e.kind in ("hinge", "slide"):
                    B[a, c] = e.scale
                    continue
                off = 3 if e.kind == "free" else 0
                if e.kind == "free":
                    B[a:a + 3, c:c + 3] = r0[:3, :3]
                _, T = e.euler.tangent(q[c + off:c + off + 3])
                B[a + off:a + off + 3, c + off:c + off + 3] = T
                if v is not None:
                    Bdv[a + off:a + off + 3] = e.euler.rate(T, v[c + off:c + off + 3])
        return B, Bdv

    def _forward(self) -> None:
        if not self._fresh:
            mujoco.mj_forward(self.m, self.d)
            self._check("mj_forward")
            self._fresh = True

    def _check(self, where: str) -> None:
        d = self.d
        if not np.isfinite(self._qvel).all() or not np.isfinite(self._qpos).all():
            raise FloatingPointError(f"MuJoCo: non-finite state after {where} at t = {d.time:.6g}")
        number = self._warning.number
        if number[_WARNINGS].any():
            bad = [n for n, k in zip(_WARNING_NAMES, _WARNINGS) if number[k]]
            raise FloatingPointError(f"MuJoCo raised {', '.join(bad)} during {where} at t = {d.time:.6g}")

    def _decode(self) -> tuple[np.ndarray, np.ndarray]:
        """Reference ``(q, v)`` from qpos/qvel: ``v = B^-1 qvel`` block by block.

        Hinge and slide values are the chart's coordinates times their scale (vectorised);
        Euler angles come from the ball's quaternion (closed form, then Newton from the last
        known angles, which keeps them on a continuous branch).
        """
        qpos, qvel = self._qpos, self._qvel
        q, v = self._q_last.copy(), np.empty(self.model.D)
        q[self._scalar_coord] = qpos[self._scalar_qadr] / self._scalar_scale
        v[self._scalar_coord] = qvel[self._scalar_dadr] / self._scalar_scale
        for r0, e in self._rotational:
            c, a, u = e.coord, e.qadr, e.dadr
            if e.kind == "free":
                R0 = r0[:3, :3]
                q[c:c + 3] = R0.T @ (qpos[a:a + 3] - r0[:3, 3])
                v[c:c + 3] = R0.T @ qvel[u:u + 3]
                R = R0.T @ lie.quaternion_to_rotation(qpos[a + 3:a + 7])
                c, u = c + 3, u + 3
            else:
                R = lie.quaternion_to_rotation(qpos[a:a + 4])
            q[c:c + 3], v[c:c + 3] = e.euler.decode(R, qvel[u:u + 3], q[c:c + 3])
        self._q_last = q
        return q.copy(), v

    def _q_fast(self) -> np.ndarray:
        return self._decode()[0]

    # ---------------------------------------------------------------- Protocol
    def set_state(self, q: np.ndarray, v: np.ndarray) -> None:
        q = np.asarray(q, float).copy()
        v = np.asarray(v, float)
        self.model.check_chart(q)
        d = self.d
        for i, els in enumerate(self._elements):
            r0 = self.model.joints[i].pose
            for e in els:
                c = e.coord
                if e.kind in ("hinge", "slide"):
                    d.qpos[e.qadr] = e.scale * q[c]
                elif e.kind == "ball":
                    R = e.euler.tangent(q[c:c + 3])[0]
                    d.qpos[e.qadr:e.qadr + 4] = lie.rotation_to_quaternion(R)
                else:
                    R = e.euler.tangent(q[c + 3:c + 6])[0]
                    d.qpos[e.qadr:e.qadr + 3] = r0[:3, 3] + r0[:3, :3] @ q[c:c + 3]
                    d.qpos[e.qadr + 3:e.qadr + 7] = lie.rotation_to_quaternion(r0[:3, :3] @ R)
        B, _ = self._B(q)
        d.qvel[:] = B @ v
        d.qfrc_applied[:] = 0.0
        d.qacc_warmstart[:] = 0.0
        self._q_last = q
        self._fresh = False

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The state in reference coordinates; FloatingPointError if it is not finite or MuJoCo warned."""
        self._check("mj_step")
        return self._decode()

    def raw_state(self, out: np.ndarray | None = None) -> np.ndarray:
        """qpos and qvel, copied into ``out`` (or a new array); FloatingPointError if MuJoCo warned.

        The warning counts are compared as bytes with those last found harmless: 0.2 us, where any
        numpy reduction over them costs over 1 us, a tenth of what an Euler step takes here."""
        if self._warning_bytes.tobytes() != self._warnings_seen:
            self._check("mj_step")
            self._warnings_seen = self._warning_bytes.tobytes()
        if out is None:
            return np.concatenate((self._qpos, self._qvel))
        nq = self._nq
        out[:nq] = self._qpos
        out[nq:] = self._qvel
        return out

    def restore_raw(self, raw: np.ndarray) -> None:
        nq = self._nq
        self._qpos[:], self._qvel[:] = raw[:nq], raw[nq:]
        self._fresh = False

    def link_poses(self) -> np.ndarray:
        self._forward()
        d = self.d
        X = np.zeros((self.model.N, 4, 4))
        X[:, :3, :3] = d.xmat[self._bid].reshape(-1, 3, 3)
        X[:, :3, 3] = d.xpos[self._bid]
        X[:, 3, 3] = 1.0
        return X @ self._link_in_body

    def com_positions(self) -> np.ndarray:
        self._forward()
        return self.d.xipos[self._bid].copy()

    def _tau_engine(self, q: np.ndarray, tau) -> np.ndarray:
        """``tau_engine`` with ``tau_ref = B^T tau_engine`` (power is coordinate-free)."""
        if tau is None:
            return np.zeros(self.model.D)
        B, _ = self._B(q)
        return np.linalg.solve(B.T, np.asarray(tau, float))

    def advance(self, steps: int, tau: np.ndarray | None = None) -> None:
        """``steps`` steps with ``tau`` held: one ``mj_step(m, d, steps)`` unless ``tau`` acts on an Euler
        chart's coordinates, whose engine force ``B^-T tau`` changes with the state (then step by step)."""
        d = self.d
        try:
            if tau is None or not np.any(np.asarray(tau)[self._state_dependent]):
                d.qfrc_applied[:] = 0.0 if tau is None else self._tau_engine(self._q_fast(), tau)
                mujoco.mj_step(self.m, d, steps)
            else:
                for _ in range(steps):
                    d.qfrc_applied[:] = self._tau_engine(self._q_fast(), tau)
                    mujoco.mj_step(self.m, d)
        except Exception as err:
            raise RuntimeError(f"MuJoCo mj_step failed at t = {d.time:.6g}: {err}") from err
        self._fresh = False

    def mass_matrix(self) -> np.ndarray:
        q = self._q_fast()
        self._forward()
        M = np.zeros((self.m.nv, self.m.nv))
        mujoco.mj_fullM(self.m, self.d, M)
        B, _ = self._B(q)
        return B.T @ M @ B

    def accelerations(self, tau: np.ndarray | None = None) -> np.ndarray:
        """Reference ``thetaddot = B^-1 (qacc - Bdot thetadot)``, qacc from ``mj_forward``.

        ``mj_forward`` runs with the Euler integrator selected so that ``qacc`` is the
        continuous-time acceleration (under ``discrete`` it would be the step map).
        """
        q = self._q_fast()
        B, _ = self._B(q)
        v = np.linalg.solve(B, self._qvel)
        B, Bdv = self._B(q, v)
        d = self.d
        saved_frc = d.qfrc_applied.copy()
        saved_int = self.m.opt.integrator
        try:
            d.qfrc_applied[:] = self._tau_engine(q, tau)
            self.m.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
            mujoco.mj_forward(self.m, d)
            self._check("mj_forward")
            qacc = d.qacc.copy()
        finally:
            self.m.opt.integrator = saved_int
            d.qfrc_applied[:] = saved_frc
            self._fresh = False
        return np.linalg.solve(B, qacc - Bdv)

    def energy(self) -> float:
        self._forward()
        return float(self.d.energy[0] + self.d.energy[1])

    def momentum(self) -> np.ndarray:
        """``mj_subtreeVel`` of the world body: P = m x subtree COM velocity, L_O = L_com + c x P."""
        self._forward()
        mujoco.mj_subtreeVel(self.m, self.d)
        d = self.d
        P = self.m.body_subtreemass[0] * d.subtree_linvel[0]
        L = d.subtree_angmom[0] + lie.cross(d.subtree_com[0], P)
        return np.concatenate([P, L])

    def close(self) -> None:
        self.d = None
        self.m = None


# --------------------------------------------------------------------------- wheel-ground contact
#
# Engines have no ideal rolling constraint: the rover's wheels run in frictional contact with a ground
# plane (docs/engines.md, "The rover's wheel-ground contact"), the scenario's contact description
# (redham.scenarios.rover.rover_contact) says where and how hard.


#: MuJoCo's contact parameters (solref time constant and damping ratio, solimp), constant over depth.
#: Chosen by measurement on the rover, 1 s at dt = 1e-3 (benchmarks/rover_contact_sweep.py, docs/engines.md
#: §7): the time constant 2 dt is the smallest MuJoCo accepts without its safety clamp, and the stiffest
#: is best on every figure: from 20 dt to 2 dt the base's height departure falls 73 -> 0.74 um (the
#: settling transient; it rests ~4 nm deep), roll and pitch 8.5e-7 -> 1e-8 rad and the slip
#: 5.9e-4 -> 6.5e-5 m/s.  Impedance 0.9999 (the documented maximum), critical damping.
MUJOCO_TIMECONST_STEPS = 2.0
MUJOCO_DAMPRATIO = 1.0
MUJOCO_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)


def _mujoco_sphere(parent, name, radius, pos, friction, solref, caster=False):
    g = parent.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_SPHERE)
    g.size = [float(radius), 0.0, 0.0]
    g.pos = np.asarray(pos, float)
    g.contype, g.conaffinity = 1, 0          # the spheres touch the ground only, never each other
    # the caster's higher priority makes its condim and friction the pair's: condim 1 (normal only) when
    # frictionless, else its own sliding friction
    g.condim, g.priority = (1 if caster and friction == 0 else 3), (1 if caster else 0)
    g.friction = [float(friction), 0.0, 0.0]
    g.solref, g.solimp = solref, MUJOCO_SOLIMP
    g.margin = 0.0
    g.mass = 0.0


def mujoco_add_contact(sim, spec, bodies) -> None:
    """Add the ground plane, a sphere per wheel and the caster sphere to ``spec`` (before compiling)."""
    c = sim.contact
    mu = float(c["friction"])
    o = spec.option
    o.disableflags = int(o.disableflags) & ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    o.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    o.solver = mujoco.mjtSolver.mjSOL_NEWTON
    o.iterations = 100
    o.tolerance = 1e-12
    solref = (MUJOCO_TIMECONST_STEPS * sim.dt, MUJOCO_DAMPRATIO)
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
        _mujoco_sphere(bodies[i], f"wheel_{w['body']}", w["radius"], sim._place[i].com_in_body[:3, 3], mu, solref)
    cs = c["caster"]
    i = sim.model.body_index(cs["body"])
    _mujoco_sphere(bodies[i], "caster", cs["radius"], cs["position"], float(cs["friction"]), solref, caster=True)
    sim.contact_note = (
        f"wheel-ground contact (engines/mujoco.py): free base on a plane; wheels are spheres r = b, condim 3, "
        f"mu = {mu:g}, elliptic cone; caster a sphere r = {cs['radius']:g} m, friction {cs['friction']:g} (condim 1 "
        f"when 0: frictionless); Newton "
        f"solver, solref ({solref[0]:g} s, {MUJOCO_DAMPRATIO:g}) = {MUJOCO_TIMECONST_STEPS:g} dt, solimp dmax = "
        f"{MUJOCO_SOLIMP[1]:g}; the contact carries the weight (no preload)")


class MujocoAdapter:
    name = "mujoco"

    def version(self) -> str:
        return mujoco.__version__

    def integrators(self) -> dict[str, Integrator]:
        return {k: v[1] for k, v in _INTEGRATORS.items()}

    def default_configs(self) -> list[tuple[str, float]]:
        return [("euler", 1e-3), ("implicitfast", 1e-3), ("rk4", 1e-3)]

    def joint_support(self) -> dict[str, JointSupport]:
        return charts.support_table(_describe)

    def contact_support(self, integrator: str) -> str | None:
        """Every integrator realises the rover's wheel-ground contact (a free base on a plane)."""
        return None

    def build(self, model: MultibodyModel, integrator: str, dt: float,
              contact: dict | None = None) -> MujocoSimulation:
        key = integrator.lower()
        if key not in _INTEGRATORS:
            raise ValueError(f"unknown MuJoCo integrator {integrator!r}; known: {', '.join(_INTEGRATORS)}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"MuJoCo needs a positive fixed step, got dt = {dt}")
        if contact is None:
            return MujocoSimulation(model, key, dt)
        return PlanarView(MujocoSimulation(floating_model(model), key, dt, contact), model)


ADAPTER = MujocoAdapter()
