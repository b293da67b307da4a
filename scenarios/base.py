"""The scenario type and the registry of scenarios by name."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from redham.reduction.model import MultibodyModel


@dataclass(frozen=True)
class Scenario:
    """A model and an initial state ``(q0, v0)`` in the reference's charts, plus run settings.

    The callables are module-level functions, so a scenario pickles into worker processes by
    reference and the mathematics (:mod:`redham.reduction`) never names a scenario module.
    """

    name: str
    description: str
    model: MultibodyModel
    q0: np.ndarray
    v0: np.ndarray
    duration: float = 2.0
    sample_dt: float = 0.01
    params: dict = field(default_factory=dict)      # descriptive figures (the papers' parameters, seeds)
    #: nonholonomic constraint forms, ``constraints(D=model.D)``; None for a holonomic system
    constraints: Callable | None = None
    #: the wheel-ground contact the engines realise the constraints with (a description dict)
    contact: Callable[[], dict] | None = None
    #: a controlled scenario's tracking setup (paper 002 Thm 3), ``tracking()``; None: uncontrolled
    tracking: Callable | None = None


SCENARIOS: dict[str, Callable[[], Scenario]] = {}


def register_scenario(name: str, factory: Callable[[], Scenario]) -> None:
    SCENARIOS[name.lower()] = factory


def get_scenario(name: str) -> Scenario:
    """Build a registered scenario by name (any case)."""
    try:
        return SCENARIOS[name.lower()]()
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; known scenarios: {', '.join(sorted(SCENARIOS))}") from None
