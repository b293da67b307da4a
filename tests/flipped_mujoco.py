"""MuJoCo with a broken adapter convention, for `redham validate`'s regression tests.

One engine, ``mujoco-flipped`` (registered on import, so ``REDHAM_PLUGINS=flipped_mujoco`` runs it in the
worker processes): MuJoCo whose ``set_state`` hands the engine the *last* coordinate's rate with the wrong
sign, as an adapter that reads one joint axis the wrong way round would.  Its mass matrix is right; the
conformance's step consistency catches it (one step does not move the state at its rates), and so do the
runs (the error is the size of the motion and does not shrink with the step).
"""
from __future__ import annotations

import numpy as np

from mujoco_variant import MujocoVariant, SimWrapper

from redham.engines.base import register_engine

NAME = "mujoco-flipped"


class _FlippedSim(SimWrapper):
    def set_state(self, q, v):
        v = np.array(v, float)
        v[-1] = -v[-1]
        self._sim.set_state(q, v)


ADAPTER = MujocoVariant(NAME, "+flipped-axis", {"rk4": "rk4"}, [("rk4", 1e-3)], _FlippedSim)
register_engine(NAME, __name__)
