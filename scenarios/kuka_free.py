"""The KUKA LBR iiwa of ``pybullet_data`` (``kuka_iiwa/model_free_base.urdf``) on a free base, zero gravity.

Loaded by :func:`redham.reduction.urdf.load_urdf` with ``base='free'`` (the root
link ``lbr_iiwa_link_0`` on a free joint, chart YXZ, at the world identity):
8 bodies, 13 coordinates.  The file gives every joint ``<dynamics
damping="0.5"/>``; the reference is conservative and reads no dynamics, and
to make that explicit the scenario strips the ``<dynamics>`` elements before
loading (:func:`urdf_text`).  The adapters build their engine models from the
reference model, never from the file, with zero damping (checked by
``tests/test_crosscheck.py``: the native and reference energies of every
engine stay within the integrator's drift).

Initial state (the ``redham validate`` convention, docs/design.md): joint positions
``JOINT_POSITIONS`` (rad, inside the URDF limits), joint rates
``JOINT_RATES`` (rad/s, at most 1.2, below the URDF's 10 rad/s limit) and the
base link's body twist ``BASE_TWIST`` (linear m/s, then angular rad/s, in the
base link frame).  Limits and effort are not modelled (nothing acts).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from redham.reduction.urdf import load_urdf

from .base import Scenario, register_scenario

JOINT_POSITIONS = np.array([0.3, 0.6, -0.4, -1.2, 0.5, 0.8, -0.3])
JOINT_RATES = np.array([0.5, -0.4, 0.6, 0.8, -0.7, 0.9, 1.2])
BASE_TWIST = np.array([0.05, -0.02, 0.03, 0.10, -0.20, 0.15])


def urdf_path() -> Path:
    try:
        import pybullet_data          # the robot file ships with PyBullet, an optional engine
    except ImportError:
        raise ValueError("scenario kuka-free reads its URDF from PyBullet's robot data, and PyBullet is not "
                         "installed (pip install pybullet)") from None
    return Path(pybullet_data.getDataPath()) / "kuka_iiwa" / "model_free_base.urdf"


def urdf_text() -> str:
    """The URDF with every joint's ``<dynamics>`` (damping 0.5, friction) removed."""
    root = ET.parse(urdf_path()).getroot()
    for joint in root.iter("joint"):
        for dyn in joint.findall("dynamics"):
            joint.remove(dyn)
    return ET.tostring(root, encoding="unicode")


def kuka_free() -> Scenario:
    model = load_urdf(urdf_text(), base="free")
    if model.D != 13:
        raise ValueError(f"kuka-free: expected 13 coordinates (free base + 7 joints), got {model.D}")
    jt = model.joints[0].type
    q0 = np.concatenate([np.zeros(6), JOINT_POSITIONS])
    _, T = jt.evaluate(q0[:6])
    v0 = np.concatenate([np.linalg.solve(T, BASE_TWIST), JOINT_RATES])
    return Scenario("kuka-free", "KUKA iiwa (pybullet_data model_free_base.urdf) on a free base, zero gravity, "
                    "URDF joint damping removed", model, q0, v0, duration=2.0,
                    params={"urdf": "pybullet_data/kuka_iiwa/model_free_base.urdf",
                            "joint_positions": JOINT_POSITIONS.tolist(), "joint_rates": JOINT_RATES.tolist(),
                            "base_twist": BASE_TWIST.tolist(), "urdf_joint_damping": "removed (file: 0.5)"})


register_scenario("kuka-free", kuka_free)
