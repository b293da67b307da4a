"""Shared fixtures: the case-study system, randomized trees over the joint registry, tolerances;
the ``crosscheck`` marker, enforced.

Every test that loads an engine (Drake, PyBullet, MuJoCo, DART) -- in this process or in a
subprocess or worker it starts -- carries ``@pytest.mark.crosscheck`` (or its module's
``pytestmark``), so ``pytest -m "not crosscheck"`` runs no engine at all.  Enforced two ways:

* every test without the marker runs with ``REDHAM_FORBID_ENGINES=1`` in the environment, which
  subprocesses and workers inherit; ``redham.engines.base.get_engine`` then raises RuntimeError
  naming the engine.  A session that deselects crosscheck sets it from the start (collection too).
* a test without the marker fails if an engine package (``pydrake``, ``pybullet``, ``mujoco``,
  ``dartpy``) appears in ``sys.modules`` during it (an adapter imported without get_engine); a
  session whose selected tests carry no crosscheck marker fails if any is imported at all.
"""
from __future__ import annotations

import os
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

# --------------------------------------------------------------------------- the crosscheck marker, enforced

#: The engines' own packages (``pybullet_data``, robot files only, is not one).
ENGINE_PACKAGES = ("pydrake", "pybullet", "mujoco", "dartpy", "mujoco_warp", "warp")
#: Read by redham.engines.base.get_engine, which refuses every engine while it is set.
FORBID_ENGINES = "REDHAM_FORBID_ENGINES"
_ENGINES_BEFORE = pytest.StashKey[frozenset]()
_ENGINE_FREE_SESSION = pytest.StashKey[bool]()
_ENGINES_IMPORTED = pytest.StashKey[frozenset]()


def _engine_packages_loaded() -> frozenset:
    return frozenset(m.partition(".")[0] for m in sys.modules if m.partition(".")[0] in ENGINE_PACKAGES)


def engines_forbidden() -> bool:
    """Engines may not load now: for a crosscheck test's parametrisation that asks the engines for
    their configurations at collection, which under ``-m "not crosscheck"`` must not happen."""
    return bool(os.environ.get(FORBID_ENGINES))


def _crosscheck(item) -> bool:
    return item.get_closest_marker("crosscheck") is not None


def pytest_configure(config):
    if "not crosscheck" in (config.option.markexpr or ""):     # forbid from the start: collection included
        os.environ[FORBID_ENGINES] = "1"


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Setup, call and teardown of a test without the crosscheck marker run with engines forbidden."""
    old = os.environ.get(FORBID_ENGINES)
    if _crosscheck(item):
        os.environ.pop(FORBID_ENGINES, None)
    else:
        os.environ[FORBID_ENGINES] = "1"
    item.stash[_ENGINES_BEFORE] = _engine_packages_loaded()
    try:
        return (yield)
    finally:
        if old is None:
            os.environ.pop(FORBID_ENGINES, None)
        else:
            os.environ[FORBID_ENGINES] = old


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    """Fail a test without the crosscheck marker that imported an engine package (its setup included)."""
    result = yield
    new = _engine_packages_loaded() - item.stash.get(_ENGINES_BEFORE, frozenset())
    if new and not _crosscheck(item):
        pytest.fail(f"imported {', '.join(sorted(new))} without the crosscheck marker: mark the test "
                    "@pytest.mark.crosscheck (tests/conftest.py)", pytrace=False)
    return result


def pytest_collection_finish(session):
    session.stash[_ENGINE_FREE_SESSION] = not any(_crosscheck(i) for i in session.items)


def pytest_sessionfinish(session, exitstatus):
    """A session that selected no crosscheck test must not have imported an engine, not even at collection."""
    loaded = _engine_packages_loaded()
    if session.stash.get(_ENGINE_FREE_SESSION, False) and session.items and loaded:
        session.config.stash[_ENGINES_IMPORTED] = loaded
        if session.exitstatus == pytest.ExitCode.OK:
            session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    loaded = config.stash.get(_ENGINES_IMPORTED, None)
    if loaded:
        terminalreporter.write_sep("=", "engines imported without the crosscheck marker", red=True)
        terminalreporter.write_line(f"{', '.join(sorted(loaded))} imported in a session that selected no crosscheck "
                                    "test (at collection, or by a test without the marker): exit status 1")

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
