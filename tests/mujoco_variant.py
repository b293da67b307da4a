"""The engine half of the tests' deliberately misbehaving MuJoCo engines (faulty, slow, flipped).

Each is the MuJoCo adapter under another name, offering its own integrator names (each runs one of
MuJoCo's), whose simulations are wrapped by a :class:`SimWrapper` subclass that changes one behaviour.
"""
from __future__ import annotations


class SimWrapper:
    """A simulation that forwards everything to the wrapped one; subclasses override what they break."""

    def __init__(self, sim, integrator: str):
        self._sim, self._integrator = sim, integrator

    def __getattr__(self, name):
        return getattr(self._sim, name)


class MujocoVariant:
    """MuJoCo as engine ``name``: ``runs`` maps each integrator offered to the MuJoCo integrator it runs."""

    def __init__(self, name: str, suffix: str, runs: dict[str, str], defaults: list, wrapper: type[SimWrapper]):
        from redham.engines.mujoco import ADAPTER
        self.name, self._base, self._suffix = name, ADAPTER, suffix
        self._runs, self._defaults, self._wrapper = runs, defaults, wrapper

    def version(self) -> str:
        return self._base.version() + self._suffix

    def integrators(self):
        mujoco = self._base.integrators()
        return {mine: mujoco[theirs] for mine, theirs in self._runs.items()}

    def default_configs(self):
        return list(self._defaults)

    def joint_support(self):
        return self._base.joint_support()

    def contact_support(self, integrator):
        return self._base.contact_support(self._runs[integrator])

    def build(self, model, integrator, dt, contact=None):
        return self._wrapper(self._base.build(model, self._runs[integrator], dt, contact), integrator)
