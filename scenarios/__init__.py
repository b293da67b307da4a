"""The systems redham simulates: each is a model plus initial state, momentum, duration and output choice."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from redham.reduction.model import MultibodyModel


@dataclass(frozen=True)
class Scenario:
    """A model and an initial state ``(q0, v0)`` in the reference's charts, plus run settings."""

    name: str
    description: str
    model: MultibodyModel
    q0: np.ndarray
    v0: np.ndarray
    duration: float = 2.0
    sample_dt: float = 0.01
    params: dict = field(default_factory=dict)


SCENARIOS: dict[str, Callable[[], Scenario]] = {}


def register_scenario(name: str, factory: Callable[[], Scenario]) -> None:
    SCENARIOS[name.lower()] = factory


def get_scenario(name: str) -> Scenario:
    """Build a registered scenario by name (any case)."""
    try:
        return SCENARIOS[name.lower()]()
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; known scenarios: {', '.join(sorted(SCENARIOS))}") from None


from . import planar, spacecraft  # noqa: E402,F401  (each registers itself)
from . import rover  # noqa: E402,F401  (registers itself)
from . import free_body  # noqa: E402,F401  (registers itself)
from . import joint_zoo  # noqa: E402,F401  (registers itself)
from . import kuka_free  # noqa: E402,F401  (registers itself)
from . import tracking  # noqa: E402,F401  (registers itself: spacecraft6dof-tracking, rover-tracking)
