"""Shared fixtures: the case-study system, randomized trees over the joint registry, tolerances."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

# The worked example of docs/joint_types.md registers itself on import, as a user's plugin module
# does, so every registry-parametrised test below exercises it too; plugins the user names in
# REDHAM_PLUGINS or declares as entry points are loaded as the command line loads them.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "docs" / "examples"))
import skew_universal  # noqa: E402,F401
from redham.reduction.plugins import load_plugins  # noqa: E402

load_plugins()

from redham.reduction import joints as J  # noqa: E402
from redham.reduction import lie  # noqa: E402
from redham.reduction.model import Body, Joint, MultibodyModel  # noqa: E402


def random_inertia(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    """A general (non-diagonal) rotational inertia satisfying the triangle inequality strictly."""
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    d = rng.uniform(1.0, 2.0, 3) * scale     # max/min < 2 keeps a + b > c
    return Q @ np.diag(d) @ Q.T


def random_pose(rng: np.random.Generator, spread: float = 0.5) -> np.ndarray:
    return lie.se3_exp(rng.normal(size=6) * spread)


def random_tree(rng: np.random.Generator, joint_types: list[str], root: str = "free",
                gravity=(0.0, 0.0, 0.0), name: str = "random-tree") -> MultibodyModel:
    """A free-floating (or ``root``-mounted) tree with one body per joint type, random branching,
    random joint frames and COM frames, and non-diagonal inertias."""
    types = [root] + list(joint_types)
    bodies, joints = [], []
    for i, t in enumerate(types):
        parent = -1 if i == 0 else int(rng.integers(0, i))
        bodies.append(Body(f"b{i}", float(rng.uniform(0.5, 3.0)), random_inertia(rng, 0.1), random_pose(rng)))
        joints.append(Joint(f"j{i}_{t}", J.joint_type(t), parent, i, random_pose(rng)))
    return MultibodyModel(bodies, joints, gravity=gravity, name=name)


ALL_JOINT_TYPES = sorted(t for t in J.JOINT_TYPES if t not in ("fixed",))


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


@pytest.fixture
def spacecraft():
    from redham.scenarios.spacecraft import spacecraft_model
    return spacecraft_model()


def rel_norm(a, b) -> float:
    """Norm-wise relative difference ``||a - b|| / ||b||`` (elementwise rtol fails on structural zeros)."""
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b))
