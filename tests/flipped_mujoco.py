"""MuJoCo with a broken adapter convention, for `redham validate`'s regression tests.

One engine, ``mujoco-flipped`` (registered on import, so ``REDHAM_PLUGINS=flipped_mujoco`` runs it in the
worker processes): MuJoCo whose ``set_state`` hands the engine the *last* coordinate's rate with the wrong
sign, as an adapter that reads one joint axis the wrong way round would.  Its mass matrix is right (the
conformance check passes), so only the runs can catch it: the error is the size of the motion and does not
shrink with the step.
"""
from __future__ import annotations

import numpy as np

from redham.engines.base import register_engine

NAME = "mujoco-flipped"


class _FlippedSim:
    def __init__(self, sim):
        self._sim = sim

    def __getattr__(self, name):
        return getattr(self._sim, name)

    def set_state(self, q, v):
        v = np.array(v, float)
        v[-1] = -v[-1]
        self._sim.set_state(q, v)


class FlippedMujoco:
    name = NAME

    def __init__(self):
        from redham.engines.mujoco import ADAPTER
        self._base = ADAPTER

    def version(self) -> str:
        return self._base.version() + "+flipped-axis"

    def integrators(self):
        return {"rk4": self._base.integrators()["rk4"]}

    def default_configs(self):
        return [("rk4", 1e-3)]

    def joint_support(self):
        return self._base.joint_support()

    def contact_support(self, integrator):
        return self._base.contact_support(integrator)

    def build(self, model, integrator, dt, contact=None):
        return _FlippedSim(self._base.build(model, integrator, dt, contact))


ADAPTER = FlippedMujoco()
register_engine(NAME, __name__)
