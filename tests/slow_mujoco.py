"""MuJoCo's semi-implicit Euler sleeping before every step, so a sweep test can kill the worker running it.

Registered with redham.engines.base.register_engine; the sweep ships the module name
to its workers (this directory is on their sys.path).
"""
from __future__ import annotations

import time

from mujoco_variant import MujocoVariant, SimWrapper

SLOW_STEP_S = 0.25


class _SlowSim(SimWrapper):
    def advance(self, steps, tau=None):
        time.sleep(SLOW_STEP_S * steps)
        self._sim.advance(steps, tau)


ADAPTER = MujocoVariant("slow", "+slow", {"euler": "euler"}, [("euler", 0.01)], _SlowSim)
