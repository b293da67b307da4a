"""MuJoCo whose clock runs fast, for the limit test of `redham validate` (issue 30).

One engine, ``mujoco-fast-clock`` (registered on import, so ``REDHAM_PLUGINS=fast_clock_mujoco`` runs it in the
worker processes): MuJoCo's semi-implicit Euler built with a time step (1 + CLOCK) x the dt asked for, as an
adapter that converts the step wrongly would be.  Its dynamics are exact (the conformance checks pass) and its
error still halves with the step, so a two-point order test passes it; its dt -> 0 limit is the reference's
trajectory at (1 + CLOCK) t, which the limit test sees.
"""
from __future__ import annotations

from mujoco_variant import MujocoVariant, SimWrapper

from redham.engines.base import register_engine

NAME = "mujoco-fast-clock"
CLOCK = 1e-4


class _FastClock(MujocoVariant):
    def build(self, model, integrator, dt, contact=None):
        return SimWrapper(self._base.build(model, self._runs[integrator], dt * (1 + CLOCK), contact), integrator)


ADAPTER = _FastClock(NAME, "+fast-clock", {"euler": "euler"}, [("euler", 1e-3)], SimWrapper)
register_engine(NAME, __name__)
