"""What the conservative reference does not have: one policy, one wording, for every robot format.

validate runs the conservative system in free space, so an import removes each of these features
and says so in one note, ``"<what> removed: <why>"`` (:func:`removed`).  The URDF reader
(``scenarios/robot_files.py``), the MJCF importer and the SDF importer all state it from here.
"""
from __future__ import annotations

import numpy as np

#: feature -> why the reference goes without it
STRIPPED = {
    "damping": "the reference is conservative",
    "armature": "rotor inertia is not part of the reference",
    "frictionloss": "dry friction is not part of the reference",
    "springs": "joint springs are not part of the reference",
    "limits": "the reference has no joint limits",
    "actuators": "validate runs unforced",
    "tendons": "tendon forces are not part of the reference",
    "contacts": "validate runs in free space",
    "gravcomp": "gravity compensation is not part of the reference",
    "fluid": "fluid forces are not part of the reference",
}


def plural(n: int, word: str) -> str:
    """``"1 joint"``, ``"3 joints"``."""
    return f"{n} {word}{'s' if n != 1 else ''}"


def amount(values) -> str:
    """The value, or its range where the values differ (``"0.01"``, ``"0.01 to 0.5"``)."""
    values = np.asarray(values, dtype=float)
    lo, hi = float(values.min()), float(values.max())
    return f"{lo:g}" if lo == hi else f"{lo:g} to {hi:g}"


def removed(what: str, feature: str) -> str:
    """The note of one stripped feature: ``"armature 0.01 on 8 dofs removed: rotor inertia is ..."``."""
    return f"{what} removed: {STRIPPED[feature]}"
