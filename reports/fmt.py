"""Small text helpers of the report: HTML escaping and number formats."""
from __future__ import annotations

import html

import numpy as np

from redham.harness.metrics import METRICS


def _e(x) -> str:
    return html.escape("" if x is None else str(x))


def _sci(x, digits: int = 2) -> str:
    if x is None or isinstance(x, bool):
        return "—"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return _e(x)
    if not np.isfinite(v):
        return _e(str(v))
    return f"{v:.{digits}e}"


def _order_one(key: str) -> bool:
    """An O(1) figure (a rate, a time), shown with 3 significant digits rather than in e-notation."""
    return key in METRICS and METRICS[key].order_one


def _gn(x, digits: int) -> str:
    """``digits`` significant digits, "—" for a missing or non-finite value."""
    v = _finite(x)
    return "—" if v is None else f"{v:.{digits}g}"


def _g3(x) -> str:
    return _gn(x, 3)


def _finite(x) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) else None
