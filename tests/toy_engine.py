"""A toy engine plugin: the whole of what a new engine takes (docs/engines.md, "Adding an engine").

One file and one registration.  Name this module in ``REDHAM_PLUGINS`` (or declare it as an
entry point in the group ``redham.engines``) and ``redham run ... --engines toy`` runs it, in
worker processes like the built-in engines.  Its "engine" is classical fourth-order Runge-Kutta
on Hamilton's equations 001 (2.8) of the reference model in the reference's own charts, so it
needs no convention conversion at all; an engine with a model of its own converts its state
with ``redham.engines.convert`` and ``redham.engines.charts``, as the built-in adapters do.
It has no wheel-ground contact and represents every joint type the reference has.
"""
from __future__ import annotations

import numpy as np

from redham.engines.base import Integrator, JointSupport, Unsupported, register_engine
from redham.reduction.joints import JOINT_TYPES
from redham.reduction.model import (hamilton_rhs, hamiltonian, kinematics, legendre, legendre_inverse, link_poses,
                                    metric, spatial_momentum)

NAME = "toy"


class ToySimulation:
    contact_note = None

    def __init__(self, model, dt: float):
        self.model, self.dt = model, dt
        self.q, self.p = np.zeros(model.D), np.zeros(model.D)

    def set_state(self, q, v) -> None:
        self.q = np.array(q, float)
        self.p = legendre(self.model, self.q, np.asarray(v, float))

    def get_state(self):
        return self.q.copy(), legendre_inverse(self.model, self.q, self.p)

    def link_poses(self) -> np.ndarray:
        return link_poses(self.model, kinematics(self.model, self.q))

    def com_positions(self) -> np.ndarray:
        return kinematics(self.model, self.q).g[:, :3, 3].copy()          # the COM frames' origins

    def advance(self, steps: int, tau=None) -> None:
        for _ in range(steps):
            self._step(tau)

    def _step(self, tau) -> None:
        def f(q, p):
            return hamilton_rhs(self.model, q, p, tau=tau)
        h, q, p = self.dt, self.q, self.p
        k1 = f(q, p)
        k2 = f(q + h / 2 * k1[0], p + h / 2 * k1[1])
        k3 = f(q + h / 2 * k2[0], p + h / 2 * k2[1])
        k4 = f(q + h * k3[0], p + h * k3[1])
        self.q = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        self.p = p + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])

    def mass_matrix(self) -> np.ndarray:
        return metric(self.model, self.q)

    def accelerations(self, tau=None) -> np.ndarray:
        raise Unsupported("toy: no forward-dynamics query (the conformance then judges the accelerations "
                          "through the one-step consistency)")

    def energy(self) -> float:
        return float(hamiltonian(self.model, self.q, self.p))

    def momentum(self) -> np.ndarray:
        return spatial_momentum(self.model, self.q, legendre_inverse(self.model, self.q, self.p))

    def close(self) -> None:
        pass


class ToyAdapter:
    name = NAME

    def version(self) -> str:
        return "0.1"

    def integrators(self) -> dict[str, Integrator]:
        return {"rk4": Integrator("rk4", 4, True, 1e-3, "classical RK4 on the reference's Hamilton equations")}

    def default_configs(self) -> list[tuple[str, float]]:
        return [("rk4", 1e-3)]

    def joint_support(self) -> dict[str, JointSupport]:
        return {name: JointSupport("native") for name in JOINT_TYPES}

    def contact_support(self, integrator: str) -> str | None:
        return "toy: no contact model"

    def build(self, model, integrator: str, dt: float, contact: dict | None = None) -> ToySimulation:
        if contact is not None:
            raise Unsupported(self.contact_support(integrator))
        return ToySimulation(model, dt)


ADAPTER = ToyAdapter()
register_engine(NAME, __name__)
