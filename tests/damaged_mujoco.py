"""MuJoCo with a realistic 1e-4 defect and only first-order integrators, for the conformance tests (issue 30).

One engine, ``mujoco-damaged`` (registered on import): its integrators name the defect and the MuJoCo
first-order integrator it runs, e.g. ``damping-euler``.  Each defect is of relative size
:data:`SIZE`, set in MuJoCo's own model after redham's adapter built it, as an engine release that
regressed would carry it:

- ``damping``: a leftover joint damping ``SIZE x diag(M(0))`` per second on every dof (``dof_damping``,
  the damper flag redham's adapter clears set again), a force SIZE of the inertial one at unit rates;
- ``gravity``: gravity scaled by ``1 + SIZE`` (``opt.gravity``);
- ``clock``: the engine's step ``SIZE`` long (``opt.timestep``): forward dynamics cannot see it.

Over a trajectory at dt = 1e-3 each is far below the first-order discretisation error; the conformance
catches each at once.  (The full fault-injection suite is benchmarks/detection.py.)
"""
from __future__ import annotations

import mujoco
import numpy as np
from mujoco_variant import MujocoVariant, SimWrapper

from redham.engines.base import register_engine

NAME = "mujoco-damaged"
SIZE = 1e-4
DEFECTS = ("damping", "gravity", "clock")
FIRST_ORDER = ("euler", "implicitfast")


class _DamagedSim(SimWrapper):
    def __init__(self, sim, integrator: str):
        super().__init__(sim, integrator)
        m, defect = sim.m, integrator.split("-")[0]
        if defect == "damping":
            M = np.zeros((m.nv, m.nv))
            d = mujoco.MjData(m)
            mujoco.mj_forward(m, d)
            mujoco.mj_fullM(m, d, M)
            m.dof_damping[:] = SIZE * np.diag(M)
            m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_DAMPER)     # redham's adapter disables it
        elif defect == "gravity":
            m.opt.gravity[:] = (1 + SIZE) * m.opt.gravity
        else:
            m.opt.timestep *= 1 + SIZE
        sim._fresh = False


ADAPTER = MujocoVariant(NAME, "+damaged", {f"{d}-{i}": i for d in DEFECTS for i in FIRST_ORDER},
                        [(f"{d}-{i}", 1e-3) for d in DEFECTS for i in FIRST_ORDER], _DamagedSim)
register_engine(NAME, __name__)
