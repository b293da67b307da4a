"""MuJoCo going wrong mid-run, as an engine release can, for the robustness tests.

One engine, ``mujoco-faulty`` (redham.engines.base.register_engine(name, "faulty_mujoco")), whose
"integrators" name the fault: ``nan`` (MuJoCo's semi-implicit Euler, then a NaN velocity from
step :data:`FAIL_AT_STEP` on, in the state read and in the raw state an open loop records) and
``segfault`` (the process dies by SIGSEGV in the engine call that reaches that step).
:func:`closed_loop_in_worker` registers it inside a spawned worker before running the loop there,
as a sweep ships its engine modules.
"""
from __future__ import annotations

import os
import signal

import numpy as np
from mujoco_variant import MujocoVariant, SimWrapper

NAME = "mujoco-faulty"
FAIL_AT_STEP = 150          # 0.15 s at dt = 1e-3: after several control periods


class _FaultySim(SimWrapper):
    """``self._integrator`` names the fault."""

    def __init__(self, sim, integrator: str):
        super().__init__(sim, integrator)
        self._steps = 0

    def advance(self, steps, tau=None):
        if self._integrator == "segfault" and self._steps < FAIL_AT_STEP <= self._steps + steps:
            os.kill(os.getpid(), signal.SIGSEGV)
        self._steps += steps
        self._sim.advance(steps, tau)

    def get_state(self):
        q, v = self._sim.get_state()
        if self._integrator == "nan" and self._steps >= FAIL_AT_STEP:
            v = np.full_like(v, np.nan)
        return q, v

    def raw_state(self, out=None):
        raw = self._sim.raw_state(out)
        if self._integrator == "nan" and self._steps >= FAIL_AT_STEP:
            raw[:] = np.nan
        return raw


ADAPTER = MujocoVariant(NAME, "+faulty", {"nan": "euler", "segfault": "euler"},
                        [("nan", 1e-3), ("segfault", 1e-3)], _FaultySim)


def closed_loop_in_worker(scenario: str, engine: str, integrator: str, dt: float, duration: float):
    """Register this module's engine in this process, then run ``engine``'s closed loop of ``scenario``."""
    from redham.engines.base import register_engine
    from redham.harness.closed_loop import closed_loop_run
    from redham.scenarios import get_scenario
    register_engine(NAME, __name__)
    return closed_loop_run(get_scenario(scenario), engine, integrator, dt, duration)
