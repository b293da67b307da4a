"""A wheeled vehicle as a user builds it in an engine: the reference's planar base joint made free.

The reference holds a rover's base on a planar joint (x, y, yaw), the ideal of
rolling on flat ground.  In an engine the base is free and the ground carries
it through contact, so the base can sink into the ground, roll and pitch.
:func:`floating_model` is the engine's model: the same bodies and joints, the
root planar joint replaced by a free joint at the same frame with the Euler
order ZYX, whose coordinates are ``(x, y, z, yaw, pitch, roll)``
(``R = R_Z(yaw) R_Y(pitch) R_X(roll)``).  With that order the heading of the
base's X axis in the ground plane is the yaw coordinate exactly, so the planar
state is a choice of coordinates, not an approximation:

* engine -> reference (:meth:`PlanarView.get_state`): ``(x, y, yaw)`` and their
  rates, the other joints unchanged; ``(z, roll, pitch)`` are the departure
  from the plane (:meth:`PlanarView.base_departure`), zero in the reference;
* reference -> engine (:meth:`PlanarView.set_state`, generalised forces): the
  planar state on the plane, ``z = roll = pitch = 0`` and their rates zero.

The adapters' contact sections build the engine's simulation of the floating
model and wrap it in a :class:`PlanarView`, which the harness samples like any
simulation of the reference model.
"""
from __future__ import annotations

import numpy as np

from redham.reduction import joints as J
from redham.reduction.model import Joint, MultibodyModel

#: The free joint's Euler order: (yaw, pitch, roll) = R_Z R_Y R_X, the vehicle convention.
FREE_ORDER = "ZYX"
#: Positions of (x, y, yaw) and of (z, roll, pitch) among the free joint's six coordinates.
PLANAR_COORDS = (0, 1, 3)
DEPARTURE_COORDS = (2, 5, 4)


def floating_model(model: MultibodyModel) -> MultibodyModel:
    """``model`` with its root planar joint replaced by a free joint (order ZYX) at the same frame."""
    root = model.joints[0]
    if root.parent != -1 or root.type.name != "planar":
        raise ValueError(f"{model.name}: a floating base needs a planar root joint, got {root.type.name!r}")
    joints = [Joint(root.name, J.free(FREE_ORDER), -1, root.child, root.pose), *model.joints[1:]]
    return MultibodyModel(list(model.bodies), joints, gravity=model.gravity, name=f"{model.name}-free-base")


def _index_maps(D: int) -> tuple[np.ndarray, np.ndarray]:
    """Engine coordinates of the reference's (x, y, yaw, rest) and of the departure (z, roll, pitch)."""
    planar = np.array([*PLANAR_COORDS, *range(6, D + 3)])
    return planar, np.array(DEPARTURE_COORDS)


class PlanarView:
    """An engine simulation of :func:`floating_model` seen in the reference model's coordinates."""

    def __init__(self, sim, model: MultibodyModel):
        self.sim, self.model = sim, model
        self._planar, self._departure = _index_maps(model.D)
        self._D = model.D + 3
        self._engine_q: np.ndarray | None = None   # the engine coordinates get_state last read, until the state changes

    @property
    def contact_note(self) -> str | None:
        return self.sim.contact_note

    def lift(self, x: np.ndarray) -> np.ndarray:
        """A reference-coordinate vector (state or generalised force) on the plane, in engine coordinates."""
        out = np.zeros(self._D)
        out[self._planar] = x
        return out

    def set_state(self, q: np.ndarray, v: np.ndarray) -> None:
        q, v = np.asarray(q, float), np.asarray(v, float)
        if q.shape != (self.model.D,) or v.shape != (self.model.D,):
            raise ValueError(f"{self.model.name}: state must have {self.model.D} coordinates and velocities")
        self._engine_q = None
        self.sim.set_state(self.lift(q), self.lift(v))

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        q, v = self.sim.get_state()
        self._engine_q = q
        return q[self._planar], v[self._planar]

    def base_departure(self) -> np.ndarray:
        """(z, roll, pitch) of the base: its height above the reference's plane (m) and its tilt (rad), from
        the state :meth:`get_state` decoded (a sample reads both; the engine decodes it once)."""
        if self._engine_q is None:
            self._engine_q = self.sim.get_state()[0]
        return self._engine_q[self._departure]

    def __getattr__(self, name):
        """The wrapped simulation's optional ``raw_state``, where it has it (the raw state is the engine's
        own, free base included), and its descriptions of what its mass matrix, accelerations and energy are."""
        if name in ("raw_state", "mass_matrix_source", "accelerations_source", "energy_source"):
            return getattr(self.sim, name)
        raise AttributeError(name)

    def restore_raw(self, raw: np.ndarray) -> None:
        """The wrapped simulation's (called only where it has ``raw_state``)."""
        self._engine_q = None
        self.sim.restore_raw(raw)

    def advance(self, steps: int, tau: np.ndarray | None = None) -> None:
        self._engine_q = None
        self.sim.advance(steps, None if tau is None else self.lift(np.asarray(tau, float)))

    def link_poses(self) -> np.ndarray:
        return self.sim.link_poses()

    def com_positions(self) -> np.ndarray:
        return self.sim.com_positions()

    def energy(self) -> float | None:
        return self.sim.energy()

    def momentum(self) -> np.ndarray | None:
        return self.sim.momentum()

    def close(self) -> None:
        self.sim.close()
