"""The systems redham simulates: each is a model plus initial state, momentum, duration and output choice.

:mod:`redham.scenarios.base` defines :class:`Scenario` and the registry; importing this package
registers every built-in scenario.
"""
from __future__ import annotations

from .base import SCENARIOS, Scenario, get_scenario, register_scenario

from . import planar, spacecraft  # noqa: E402,F401  (each registers itself)
from . import rover  # noqa: E402,F401  (registers itself)
from . import free_body  # noqa: E402,F401  (registers itself)
from . import joint_zoo  # noqa: E402,F401  (registers itself)
from . import kuka_free  # noqa: E402,F401  (registers itself)
from . import tracking  # noqa: E402,F401  (registers itself: spacecraft6dof-tracking, rover-tracking)

__all__ = ["SCENARIOS", "Scenario", "get_scenario", "register_scenario"]
