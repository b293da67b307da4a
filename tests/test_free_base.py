"""The floating counterpart of a planar-based model (engines/free_base.py), checked by the reference's kinematics."""
from __future__ import annotations

import numpy as np
import pytest

from redham.engines.free_base import PlanarView, floating_model
from redham.reduction.model import kinematics
from redham.scenarios.rover import rover_model, rover_state
from redham.scenarios.spacecraft import spacecraft_model

#: Float64 round-off of products of a few rotation matrices with entries O(1).
ROUNDOFF = 1e-14


class _Recorder:
    """A simulation of the floating model that keeps the state it is given (no engine)."""

    contact_note = "recorded"

    def __init__(self, D):
        self.q, self.v, self.tau = np.zeros(D), np.zeros(D), None

    def set_state(self, q, v):
        self.q, self.v = np.array(q), np.array(v)

    def get_state(self):
        return self.q.copy(), self.v.copy()

    def advance(self, steps, tau=None):
        self.tau = tau


def test_lifted_state_has_the_planar_models_body_poses():
    planar = rover_model()
    free = floating_model(planar)
    assert free.D == planar.D + 3 and [j.type.name for j in free.joints][1:] == [j.type.name for j in planar.joints][1:]
    q, v = rover_state()
    view = PlanarView(_Recorder(free.D), planar)
    view.set_state(q, v)
    g_planar, g_free = kinematics(planar, q).g, kinematics(free, view.sim.q).g
    assert np.abs(g_free - g_planar).max() <= ROUNDOFF
    q_back, v_back = view.get_state()
    assert np.array_equal(q_back, q) and np.array_equal(v_back, v)
    assert np.array_equal(view.base_departure(), np.zeros(3))


def test_yaw_coordinate_is_the_heading_under_roll_and_pitch():
    planar = rover_model()
    free = floating_model(planar)
    rec = _Recorder(free.D)
    view = PlanarView(rec, planar)
    q, _ = rover_state()
    rec.q = view.lift(q)
    rec.q[[2, 4, 5]] = -3e-3, 0.2, -0.15          # z, pitch, roll
    R = kinematics(free, rec.q).g[0, :3, :3]        # B1's COM frame, parallel to its joint frame
    assert np.arctan2(R[1, 0], R[0, 0]) == pytest.approx(q[2], abs=ROUNDOFF)
    assert np.arctan2(R[2, 1], R[2, 2]) == pytest.approx(-0.15, abs=ROUNDOFF)   # roll about the body X
    assert view.base_departure() == pytest.approx([-3e-3, -0.15, 0.2], abs=0)
    assert np.array_equal(view.get_state()[0], q)


def test_generalised_forces_reach_the_same_coordinates():
    planar = rover_model()
    view = PlanarView(_Recorder(planar.D + 3), planar)
    tau = np.arange(1.0, planar.D + 1)
    view.advance(1, tau)
    assert np.array_equal(view.sim.tau[[0, 1, 3, *range(6, planar.D + 3)]], tau)
    assert np.array_equal(view.sim.tau[[2, 4, 5]], np.zeros(3))
    with pytest.raises(ValueError, match="8 coordinates"):
        view.set_state(np.zeros(3), np.zeros(3))


def test_a_model_without_a_planar_root_is_refused():
    with pytest.raises(ValueError, match="planar root joint"):
        floating_model(spacecraft_model())
