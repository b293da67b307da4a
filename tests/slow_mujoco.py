"""MuJoCo's semi-implicit Euler sleeping before every step, so a sweep test can kill the worker running it.

Registered with redham.engines.base.register_engine; the sweep ships the module name
to its workers (this directory is on their sys.path).
"""
from __future__ import annotations

import time

SLOW_STEP_S = 0.25


class _SlowSim:
    def __init__(self, sim):
        self._sim = sim

    def __getattr__(self, name):
        return getattr(self._sim, name)

    def advance(self, steps, tau=None):
        time.sleep(SLOW_STEP_S * steps)
        self._sim.advance(steps, tau)


class SlowMujoco:
    name = "slow"

    def __init__(self):
        from redham.engines.mujoco import ADAPTER
        self._base = ADAPTER

    def version(self) -> str:
        return self._base.version() + "+slow"

    def integrators(self):
        return {"euler": self._base.integrators()["euler"]}

    def default_configs(self):
        return [("euler", 0.01)]

    def joint_support(self):
        return self._base.joint_support()

    def contact_support(self, integrator):
        return self._base.contact_support(integrator)

    def build(self, model, integrator, dt, contact=None):
        return _SlowSim(self._base.build(model, integrator, dt, contact))


ADAPTER = SlowMujoco()
