"""A scenario made from a robot file and the `redham validate` initial-state convention (docs/design.md).

A URDF here; MJCF and SDF through :mod:`redham.scenarios.robot_files`, which
calls :func:`model_scenario` on the model the engine's parser gave.

The base link frame starts at the world identity; ``base_twist`` is the base
link's body twist (linear, then angular, in the base link frame);
``joint_positions`` / ``joint_rates`` give one value per coordinate of each
movable joint in the file's joint order.  A free base means zero gravity
unless ``gravity`` says otherwise.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from redham.reduction.model import joint_values
from redham.reduction.urdf import FREE_JOINT_NAME, load_urdf

from .base import Scenario


def urdf_scenario(path, base: str = "free", joint_positions=None, joint_rates=None, base_twist=None,
                  duration: float = 1.0, gravity=None, sample_dt: float = 0.01) -> Scenario:
    """Raises ValueError with a one-line message for anything unusable (URDF, counts)."""
    model = load_urdf(path, base=base, gravity=gravity)
    return model_scenario(model, f"urdf:{Path(str(path)).stem}", f"{path} on a {base} base",
                          {"urdf": str(path), "base": base}, base, joint_positions, joint_rates, base_twist,
                          duration, sample_dt)


def model_scenario(model, name: str, description: str, params: dict, base: str, joint_positions=None,
                   joint_rates=None, base_twist=None, duration: float = 1.0, sample_dt: float = 0.01) -> Scenario:
    """The validate initial-state convention on an imported robot model, whatever its file format."""
    mounted = base in ("free", "planar") and model.joints[0].name.startswith(FREE_JOINT_NAME)
    nb = model.joints[0].type.dof if mounted else 0
    n_joint = model.D - nb
    jp = np.zeros(n_joint) if joint_positions is None else np.asarray(joint_positions, float)
    jr = np.zeros(n_joint) if joint_rates is None else np.asarray(joint_rates, float)
    for option, arr in (("--joint-positions", jp), ("--joint-rates", jr)):
        if arr.shape != (n_joint,):
            raise ValueError(f"{option} needs {n_joint} values (one per coordinate of each movable joint: "
                             f"{', '.join(model.coordinate_names[nb:])}), got {arr.size}")
    q0 = np.concatenate([np.zeros(nb), jp])
    v0 = np.concatenate([np.zeros(nb), jr])
    if base_twist is not None:
        tw = np.asarray(base_twist, float)
        if tw.shape != (6,):
            raise ValueError(f"--base-twist needs 6 values (vx vy vz wx wy wz), got {tw.size}")
        if not mounted:
            raise ValueError("--base-twist applies to a free or planar base only")
        _, Ts = joint_values(model, q0)                 # the base joint's frame is the base link frame
        v0[:nb] = np.linalg.lstsq(Ts[0], tw, rcond=None)[0]
        if np.abs(Ts[0] @ v0[:nb] - tw).max() > 1e-12 * max(1.0, np.abs(tw).max()):
            raise ValueError("--base-twist leaves the planar base's plane: only vx, vy and wz may be non-zero")
    model.check_chart(q0)                  # a state on a chart's singular set: refused, naming the coordinate
    return Scenario(name, description, model, q0, v0, duration=duration, sample_dt=sample_dt, params=params)
