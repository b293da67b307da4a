"""Tolerance budgets: committed data from measured convergence studies, never recomputed by the tests.

``harness/budgets.json`` holds, per (scenario, engine, integrator), a convergence study
(``benchmarks/convergence.py``) of the run at each studied step, and two kinds of bound drawn from it:

* at a studied step (``points``): every metric the scenario exercises -- COM and orientation error,
  energy and momentum drift, the engine-native drifts -- each bounded by :func:`regression_limit` of its
  measured value, with the widths of :func:`widths` (the file states them and why).  It applies to the
  studied horizon or a shorter one (every bounded metric is a maximum over the samples).
* at any other step: the COM error only, ``safety * C * dt^p`` (the constant C and order p fitted to
  ``e = C dt^p``), a coarse bound between studied steps.

Contact runs (the rover's free base on a ground plane, docs/engines.md) have no
nominal convergence order: their entries carry ``horizons``, a list of
``{duration, dt, bounds}`` whose bounds are measured maxima times the entry's
``safety`` on ``constraint_violation_max`` (the slip, m/s), ``com_error_max_m``
and the base's departure from the plane (``base_height_departure_max_m``,
``base_roll_max_rad``, ``base_pitch_max_rad``), at the measured step only, from
the shortest measured horizon that covers the run (benchmarks/rover_contact.py
writes them).

Closed-loop runs (controlled scenarios, harness/closed_loop.py) have entries of
``kind: "closed-loop"`` whose ``horizons`` hold the bounds measured at one
(duration, dt, control_dt) by benchmarks/tracking_budgets.py: the final tracking
error, the COM error against the reference closed loop and, with contact, the
slip and the base's departure from the plane (measured times ``safety``), and a lower bound on the fitted decay rate
(measured times ``1 - rate_tolerance``).  They apply at exactly that horizon,
step and control period: the final error of a shorter or longer run is another
number.

A budget maps a metric name to its upper bound; a key ending in ``_min`` is a
lower bound on the metric named without the suffix.
"""
from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

from .order_fit import FLOOR_FACTOR

BUDGET_FILE = Path(__file__).with_name("budgets.json")


# --------------------------------------------------------------------------- what a regression is

#: Relative width of a fixed-step run's metrics.  Fixed-step runs repeat bit for bit on one machine, and were
#: bit-identical across the newest engine releases and Python 3.11 -> 3.12 (docs/engine-versions.md); between
#: the budgets of 2026-12-13 and those of 2026-12-24 (redham's reference and adapters changed in between) the
#: COM errors at 177 studied steps above 1e4 x the reference floor moved by at most 1.2e-6 relative, all within
#: the floor term below.  The platform (CPU, BLAS, compiler) was not measured: 1e-6 is the headroom left for it
#: over the measured spread; with it the budgets fail every injected first-order defect down to 1e-6 on
#: kuka-free and spacecraft6dof (docs/detection.md).
FIXED_STEP_RTOL = 1e-6
#: Relative width of an error-controlled run's metrics: its error is set by the accepted-step sequence, which
#: a round-off-level change of its inputs moves; between the same two sets of studies Drake rk3's COM error
#: moved by up to 21 % (kuka-free, dt = 0.002 s), its orientation error by 21 %.  1.0 (a doubling) is ~5x that.
ERROR_CONTROLLED_RTOL = 1.0
#: Absolute width of a relative drift (energy over S_E, momentum over S_P, S_L): the float64 floor of a drift
#: of O(1) sums (~1e-16 per operation) far below it; also compare's default for a metric without a floor.
DRIFT_ATOL = 1e-12
#: Why, in one sentence (written into budgets.json beside the widths).
WIDTH_REASON = ("bound = measured + max(atol, rtol x measured) (harness/budgets.py regression_limit, the rule "
                "redham compare applies too); rtol 1e-6 for a fixed-step run (bit-identical across the measured "
                "engine releases and Pythons; 1.2e-6 relative the largest move across redham's own changes, "
                "within the floor term; the rest headroom for platforms not measured), 1.0 for an "
                "error-controlled one (moved by up to 21 % across redham's changes); atol FLOOR_FACTOR (100) x "
                "the reference's floor for the COM error (m), the same over the system's size for the "
                "orientation error (rad), 1e-12 for a relative drift")


def regression_limit(baseline: float, rtol: float, atol: float, better: str = "lower") -> float:
    """The worst value of a metric that is not a regression from ``baseline``: ``baseline + max(atol, rtol
    |baseline|)`` (``better == "higher"``: minus).  The one rule: the budget writer bounds a measured value by
    it, and ``redham compare`` judges a new run against its baseline by it."""
    w = max(atol, rtol * abs(baseline))
    return baseline + w if better == "lower" else baseline - w


def widths(metrics: list[str], fixed_step: bool, floor_m: float | None, size_m: float | None) -> dict[str, dict]:
    """``{metric: {"rtol", "atol"}}`` of a run (see the constants above)."""
    out = {}
    for m in metrics:
        if m == "com_error_max_m" and floor_m:
            atol = FLOOR_FACTOR * floor_m
        elif m == "orientation_error_max_rad" and floor_m and size_m:
            atol = FLOOR_FACTOR * floor_m / size_m
        else:
            atol = DRIFT_ATOL
        out[m] = {"rtol": FIXED_STEP_RTOL if fixed_step else ERROR_CONTROLLED_RTOL, "atol": atol}
    return out


class BudgetFileMissing(RuntimeError):
    """The committed budgets are not where the installed package keeps them: a broken install."""


@lru_cache(maxsize=1)
def load_budgets() -> dict:
    """The committed budgets.  A missing or unreadable file is an error, never an empty dict: without
    it every ``within_budget`` would be null and a run would look clean while nothing was checked."""
    try:
        return json.loads(BUDGET_FILE.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise BudgetFileMissing(f"redham's committed budgets cannot be read from {BUDGET_FILE} ({e}); "
                                f"the installation is incomplete: reinstall redham") from None


def budget_key(scenario: str, engine: str, integrator: str) -> str:
    return f"{scenario}/{engine}/{integrator}"


def _same(a: float | None, b: float | None) -> bool:
    return a is not None and b is not None and abs(a - b) <= 1e-9 * abs(b)


def budget_for(scenario: str, engine: str, integrator: str | None, dt: float | None, duration: float,
               control_dt: float | None = None) -> dict | None:
    """The committed budget of a run, or None when none was measured for it.

    An open-loop budget applies to the horizon it was measured at or shorter (errors grow with
    time); a closed-loop one at its measured horizon, step and control period only.
    """
    if integrator is None or dt is None:
        return None
    entry = load_budgets().get("budgets", {}).get(budget_key(scenario, engine, integrator))
    if entry is not None and entry.get("kind") == "closed-loop":
        fits = [h for h in entry["horizons"] if _same(duration, h["duration"]) and _same(dt, h["dt"])
                and _same(control_dt, h["control_dt"])]
        return dict(fits[0]["bounds"]) if fits else None
    if entry is not None and "horizons" in entry:          # a contact run: measured bounds, no order
        fits = [h for h in entry["horizons"] if duration <= h["duration"] + 1e-9
                and abs(dt - h["dt"]) <= 1e-9 * h["dt"]]
        if not fits:
            return None
        h = min(fits, key=lambda h: h["duration"])
        return dict(h["bounds"])
    if entry is None or duration > entry["duration"] + 1e-9:
        return None
    at = [p for p in entry.get("points", []) if _same(dt, p["dt"])]
    if at:
        return dict(at[0]["bounds"])
    return {"com_error_max_m": entry["safety"] * entry["C"] * dt ** entry["p"]}


def budget_provenance(scenario: str, engine: str, integrator: str | None) -> dict | None:
    """Where a run's budget comes from: C, p, the safety factor and how it was measured."""
    entry = load_budgets().get("budgets", {}).get(budget_key(scenario, engine, integrator or ""))
    if entry is None:
        return None
    if "horizons" in entry:        # contact and closed loop: bounds = measured x safety (decay rate x (1 - tol))
        keys = ("safety", "rate_tolerance", "horizons", "source") if entry.get("kind") == "closed-loop" else \
            ("safety", "horizons", "source")
        return {**{k: entry.get(k) for k in keys}, "widths": _measured_times_widths(entry)}
    return {k: entry.get(k) for k in ("C", "p", "safety", "duration", "widths", "width_reason", "source")
            if k in entry}


def _measured_times_widths(entry: dict) -> dict[str, dict]:
    """The widths under which :func:`regression_limit` of a measured value is its contact or closed-loop bound
    (measured x safety: rtol = safety - 1; a decay rate's lower bound, measured x (1 - rate_tolerance)),
    so that ``redham compare`` judges these runs by their budgets' rule too."""
    out = {}
    for h in entry["horizons"]:
        for key in h["bounds"]:
            metric, lower = bounded_metric(key)
            out[metric] = {"rtol": entry["rate_tolerance"] if lower else entry["safety"] - 1.0, "atol": 0.0}
    return out


def budget_version_note(scenario: str, engine: str, integrator: str | None, engine_version: str | None) -> str | None:
    """A sentence when the run's engine release differs from the one its budget was measured with
    (the budget still applies; a difference outside it is then a finding about the release)."""
    entry = load_budgets().get("budgets", {}).get(budget_key(scenario, engine, integrator or ""))
    measured = entry.get("engine_version") if entry else None
    if not measured or not engine_version or engine_version == measured:
        return None
    return (f"budget measured with {engine} {measured}; this run used {engine_version} "
            f"(docs/engine-versions.md: what changed between releases)")


def bounded_metric(key: str) -> tuple[str, bool]:
    """(metric name, is a lower bound) of a budget key."""
    return (key[:-4], True) if key.endswith("_min") else (key, False)


def within(budget: dict | None, metrics: dict) -> bool | None:
    """Every bound of the budget is met by its metric (None if a metric is missing)."""
    if not budget:
        return None
    named = [(bounded_metric(k), bound) for k, bound in budget.items()]
    if any(metrics.get(m) is None for (m, _), _ in named):
        return None
    return all(metrics[m] >= bound if lower else metrics[m] <= bound for (m, lower), bound in named)
