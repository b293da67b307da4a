"""Convention conversions shared by the adapters (pure functions of the reference model).

Engine body frames.  Every adapter gives body B_i the frame of its joint J_i
(the joint frame at q = 0, ``r_{i,0}``, carried along by the motion), so that

* J_i's placement in its parent's body frame is ``r_{p,0}^-1 r_{i,0}`` (world for the root),
* J_i's motion in that frame is the chart's ``y_i(theta_i)``,
* B_i's COM sits at ``r_{i,0}^-1 r_cm,i`` and its link frame at ``r_{i,0}^-1 link_i`` in the body frame.

Joint velocities.  ``w_i = T^Y_i(theta_i) thetadot_i`` is J_i's twist in its
own (moving, child-side) frame, linear first; every engine's joint velocity is
a fixed linear image of it, and back.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from redham.reduction import lie
from redham.reduction.model import MultibodyModel, joint_values


@dataclass(frozen=True)
class Placement:
    """Constant frames of one body in the engine-body convention above (all 4x4)."""

    joint_in_parent: np.ndarray   # J_i's frame in the parent body's frame (world for the root)
    com_in_body: np.ndarray       # B_i's COM frame in its body frame
    link_in_body: np.ndarray      # B_i's link frame in its body frame


def placements(model: MultibodyModel) -> list[Placement]:
    out = []
    for i, j in enumerate(model.joints):
        r0 = j.pose
        parent = np.eye(4) if j.parent < 0 else model.joints[j.parent].pose
        inv = lie.se3_inv(r0)
        out.append(Placement(lie.se3_inv(parent) @ r0, inv @ model.r_cm[i], inv @ model.link_pose[i]))
    return out


def joint_twists(model: MultibodyModel, q: np.ndarray, v: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per joint: the displacement ``y_i`` in the joint frame and the twist ``w_i = T^Y_i thetadot_i``."""
    ys, Ts = joint_values(model, q)
    return ys, [Ts[i] @ v[model.coords(i)] for i in range(model.N)]


def velocity_map(model: MultibodyModel, q: np.ndarray, engine_twist_rows) -> np.ndarray:
    """The matrix ``B`` with ``u_engine = B thetadot`` at ``q``.

    ``engine_twist_rows(i, y_i)`` returns for joint i the matrix ``E_i`` with
    ``u_i = E_i w_i`` (the engine's joint velocity as a linear image of the
    joint-frame twist, possibly depending on the joint's pose).  Then the
    engine's mass matrix maps back as ``M_ref = B^T M_engine B``.
    """
    ys, Ts = joint_values(model, q)
    blocks = [engine_twist_rows(i, ys[i]) @ Ts[i] for i in range(model.N)]
    rows = sum(b.shape[0] for b in blocks)
    B = np.zeros((rows, model.D))
    r = 0
    for i, b in enumerate(blocks):
        B[r:r + b.shape[0], model.coords(i)] = b
        r += b.shape[0]
    return B
