"""MuJoCo Warp adapter: the MuJoCo adapter's compiled model, stepped by MuJoCo Warp in float32.

Engine model.  :class:`MujocoWarpSimulation` is a :class:`~redham.engines.mujoco.MujocoSimulation`:
the reference model becomes an ``MjModel`` exactly as for C MuJoCo (bodies, joints,
inertial frames, options, every convention of engines/mujoco.py), and
``mujoco_warp.put_model`` hands that compiled model to MuJoCo Warp.  Nothing of the
model is built twice, so a difference between the two engines is the stepping's,
not the conversion's.

What runs where.  Stepping (:meth:`advance`), forward dynamics
(:meth:`accelerations`), the mass matrix (:meth:`mass_matrix`, column by column
through ``mujoco_warp.mul_m``), energy (``d.energy`` of ``mujoco_warp.forward``) and
momentum (``mujoco_warp.subtree_vel``) are MuJoCo Warp's, in its float32 arrays with
a leading world axis.  The state is mirrored into the C ``MjData`` after every
call, in float64: the adapter's chart conversions (``qvel = B thetadot``), link
poses and COM positions then read that mirror with C MuJoCo's forward kinematics,
so the poses compared with the reference are float64 images of the float32 state
MuJoCo Warp carries.  Writing a state (``set_state``) rounds it to float32 when it
is next copied to the device: that rounding is part of the engine.

Precision.  The engine computes in float32 (``FLOAT_EPS`` = 2^-23 = 1.2e-7), so its
round-off floor is float32's, not float64's; the harness reads ``FLOAT_EPS`` from
the adapter wherever it scales a floor or a bound by the engine's precision.

Device.  CUDA when warp sees a device, else warp's CPU device (``device`` in
:meth:`MujocoWarpAdapter.version`).  The first call of a kernel compiles it
(about 10-30 s on a CPU for a step); warp caches the compiled modules on disk
(``warp.config.kernel_cache_dir``), so later processes load them.
"""
from __future__ import annotations

from importlib.metadata import version as _dist_version

import mujoco
import numpy as np

from .mujoco import _INTEGRATORS as _MUJOCO_INTEGRATORS
from .mujoco import ADAPTER as C_MUJOCO
from .mujoco import MujocoSimulation
from .base import Integrator, JointSupport, Unsupported
from .quiet import silenced

# warp prints a banner of several lines (version, devices, kernel cache) to stdout when it initialises,
# which would break the command line's output: the block's stdout is discarded, and on a machine
# without CUDA its stderr line saying so (the CPU device is used then; ``version()`` names it).
# mujoco_warp first: where the extra is not installed, its ModuleNotFoundError is what makes the engine
# unavailable (engines/base.py ENGINE_PACKAGES); warp missing under an installed mujoco_warp is a broken install.
with silenced(2, drop=b"Warp CUDA warning"), silenced(1):
    import mujoco_warp as mjw
    import warp as wp
    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING    # no per-module "load on device ... took N ms" lines
    wp.init()

#: float32 resolution: the unit round-off of every number MuJoCo Warp carries.
FLOAT_EPS = float(np.finfo(np.float32).eps)

#: MuJoCo Warp's integrators (mujoco_warp.IntegratorType), with C MuJoCo's enum values: put_model
#: carries ``opt.integrator`` over from the compiled MjModel.
_OFFERED = ("euler", "implicitfast", "rk4")

DEVICE = "cuda:0" if wp.is_cuda_available() else "cpu"
wp.set_device(DEVICE)


def _f32(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(x, float)[None, :], dtype=np.float32)


class MujocoWarpSimulation(MujocoSimulation):
    """One world of MuJoCo Warp on the MuJoCo adapter's compiled model; the C MjData mirrors its state."""

    def __init__(self, model, integrator: str, dt: float):
        super().__init__(model, integrator, dt)
        # MuJoCo Warp refuses the flag; it has no automatic reset to switch off (a diverging state stays
        # non-finite, which get_state reports).
        self.m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        try:
            self.wm = mjw.put_model(self.m)
            self.wd = mjw.put_data(self.m, self.d, nworld=1)
        except Exception as err:    # a model feature MuJoCo Warp does not implement
            raise Unsupported(f"MuJoCo Warp rejects the model: {type(err).__name__}: {err}") from err
        self._device_stale = True           # the C mirror holds a state the device does not have yet

    # ---------------------------------------------------------------- the mirror
    def _push(self, qfrc: np.ndarray | None = None) -> None:
        """The C mirror's state (and ``qfrc`` in engine coordinates) onto the device, rounded to float32."""
        wd, d = self.wd, self.d
        if self._device_stale:
            wd.qpos.assign(_f32(d.qpos))
            wd.qvel.assign(_f32(d.qvel))
            wd.time.assign(np.array([d.time], np.float32))
            wd.qacc_warmstart.zero_()
            self._device_stale = False
        wd.qfrc_applied.assign(_f32(np.zeros(self.m.nv) if qfrc is None else qfrc))

    def _pull(self) -> None:
        """The device's state into the C mirror (float64 copies of the float32 values)."""
        d, wd = self.d, self.wd
        d.qpos[:] = wd.qpos.numpy()[0]
        d.qvel[:] = wd.qvel.numpy()[0]
        d.time = float(wd.time.numpy()[0])
        self._fresh = False

    def set_state(self, q: np.ndarray, v: np.ndarray) -> None:
        super().set_state(q, v)
        self._device_stale = True

    def restore_raw(self, raw: np.ndarray) -> None:
        super().restore_raw(raw)
        self._device_stale = True

    # ---------------------------------------------------------------- Protocol
    def advance(self, steps: int, tau: np.ndarray | None = None) -> None:
        """``steps`` calls of ``mujoco_warp.step``; ``tau`` is mapped once (``B^-T tau``) unless it acts
        on an Euler chart's coordinates, whose engine image changes with the state (then per step)."""
        per_step = tau is not None and bool(np.any(np.asarray(tau)[self._state_dependent]))
        try:
            self._push(None if tau is None else self._tau_engine(self._q_fast(), tau))
            for _ in range(steps):
                if per_step:
                    self._pull()
                    self._push(self._tau_engine(self._q_fast(), tau))
                mjw.step(self.wm, self.wd)
            self._pull()
        except Exception as err:
            raise RuntimeError(f"MuJoCo Warp step failed at t = {self.d.time:.6g}: {err}") from err
        self._check("mujoco_warp.step")

    def _warp_forward(self, qfrc: np.ndarray | None = None) -> None:
        self._push(qfrc)
        mjw.forward(self.wm, self.wd)

    def mass_matrix(self) -> np.ndarray:
        """``B^T M B`` with M MuJoCo Warp's, column by column (``mul_m`` of the unit vectors)."""
        q = self._q_fast()
        self._warp_forward()
        nv = self.m.nv
        M = np.empty((nv, nv))
        vec = wp.zeros((1, nv), dtype=wp.float32)
        res = wp.zeros((1, nv), dtype=wp.float32)
        for k in range(nv):
            e = np.zeros((1, nv), np.float32)
            e[0, k] = 1.0
            vec.assign(e)
            mjw.mul_m(self.wm, self.wd, res, vec)
            M[:, k] = res.numpy()[0]
        B, _ = self._B(q)
        return B.T @ M @ B

    def accelerations(self, tau: np.ndarray | None = None) -> np.ndarray:
        """Reference ``thetaddot = B^-1 (qacc - Bdot thetadot)``, qacc from ``mujoco_warp.forward``
        (Euler selected, as for C MuJoCo, so that qacc is the continuous-time acceleration)."""
        q = self._q_fast()
        B, _ = self._B(q)
        v = np.linalg.solve(B, self._qvel)
        B, Bdv = self._B(q, v)
        saved = self.wm.opt.integrator
        try:
            self.wm.opt.integrator = int(_MUJOCO_INTEGRATORS["euler"][0])
            self._warp_forward(self._tau_engine(q, tau))
            qacc = self.wd.qacc.numpy()[0].astype(float)
        finally:
            self.wm.opt.integrator = saved
        if not np.isfinite(qacc).all():
            raise FloatingPointError("MuJoCo Warp: non-finite qacc from forward")
        return np.linalg.solve(B, qacc - Bdv)

    def energy(self) -> float:
        self._warp_forward()
        e = self.wd.energy.numpy()[0]
        return float(e[0] + e[1])

    def momentum(self) -> np.ndarray:
        """``subtree_vel`` of the world body: P = m x subtree COM velocity, L_O = L_com + c x P."""
        self._warp_forward()
        mjw.subtree_vel(self.wm, self.wd)
        wd = self.wd
        P = float(self.m.body_subtreemass[0]) * wd.subtree_linvel.numpy()[0, 0].astype(float)
        L = wd.subtree_angmom.numpy()[0, 0].astype(float) + np.cross(wd.subtree_com.numpy()[0, 0], P)
        return np.concatenate([P, L])

    def batch(self, n: int) -> "MujocoWarpBatch":
        """``n`` worlds of this simulation's model, stepped together, this simulation their decoder."""
        return MujocoWarpBatch(self, n)

    def close(self) -> None:
        self.wm = self.wd = None
        super().close()


class MujocoWarpBatch:
    """``n`` worlds of one model in one MuJoCo Warp ``Data``: one ``mujoco_warp.step`` advances them all.

    States go in and out in the reference's conventions through :attr:`decoder`, a single-world
    :class:`MujocoWarpSimulation` of the same compiled model: :meth:`set_states` encodes each world's
    ``(q, v)`` with it, :meth:`raw_states` returns every world's ``qpos, qvel`` row as
    :meth:`MujocoWarpSimulation.raw_state` would, and a row put back with ``decoder.restore_raw`` is read
    as that world's state (the harness decodes the worlds one by one after a batched run).
    """

    def __init__(self, decoder: MujocoWarpSimulation, n: int):
        self.decoder, self.n = decoder, int(n)
        self.wd = mjw.put_data(decoder.m, decoder.d, nworld=self.n)
        self._nq = decoder.m.nq

    def set_states(self, Q: np.ndarray, V: np.ndarray) -> None:
        dec = self.decoder
        rows = np.empty((self.n, dec.m.nq + dec.m.nv))
        for k in range(self.n):
            dec.set_state(Q[k], V[k])
            rows[k] = dec.raw_state()
        self.wd.qpos.assign(rows[:, :self._nq].astype(np.float32))
        self.wd.qvel.assign(rows[:, self._nq:].astype(np.float32))
        self.wd.time.zero_()
        self.wd.qacc_warmstart.zero_()
        self.wd.qfrc_applied.zero_()

    def advance(self, steps: int) -> None:
        try:
            for _ in range(steps):
                mjw.step(self.decoder.wm, self.wd)
        except Exception as err:
            raise RuntimeError(f"MuJoCo Warp batched step failed: {err}") from err

    def raw_states(self) -> np.ndarray:
        """(n, nq + nv): every world's qpos and qvel, float64 copies of the device's float32."""
        return np.concatenate((self.wd.qpos.numpy(), self.wd.qvel.numpy()), axis=1).astype(float)

    def close(self) -> None:
        self.wd = None
        self.decoder.close()


class MujocoWarpAdapter:
    name = "mujoco-warp"
    #: the unit round-off of the engine's arithmetic (float32), read by the harness's floors and bounds
    float_eps = FLOAT_EPS

    def version(self) -> str:
        return f"{_dist_version('mujoco-warp')} (warp {wp.__version__}, {DEVICE})"

    def integrators(self) -> dict[str, Integrator]:
        out = {}
        for k in _OFFERED:
            info = _MUJOCO_INTEGRATORS[k][1]
            out[k] = Integrator(k, info.order, info.fixed_step, info.default_dt, f"MuJoCo Warp, float32: {info.note}")
        return out

    def default_configs(self) -> list[tuple[str, float]]:
        return [("euler", 1e-3), ("rk4", 1e-3)]

    def joint_support(self) -> dict[str, JointSupport]:
        return C_MUJOCO.joint_support()

    def contact_support(self, integrator: str) -> str | None:
        return ("the rover's wheel-ground contact is not run on MuJoCo Warp: its contact solver departs from "
                "C MuJoCo's (mujoco_warp documentation), and no contact parameters were calibrated for it")

    def build(self, model, integrator: str, dt: float, contact: dict | None = None) -> MujocoWarpSimulation:
        key = integrator.lower()
        if key not in _OFFERED:
            raise ValueError(f"unknown MuJoCo Warp integrator {integrator!r}; known: {', '.join(_OFFERED)}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"MuJoCo Warp needs a positive fixed step, got dt = {dt}")
        if contact is not None:
            raise Unsupported(self.contact_support(key))
        return MujocoWarpSimulation(model, key, dt)

    def build_batch(self, model, integrator: str, dt: float, n: int) -> MujocoWarpBatch:
        """``n`` worlds of the model stepped in one call (``redham validate --states N``)."""
        return self.build(model, integrator, dt).batch(n)


ADAPTER = MujocoWarpAdapter()
