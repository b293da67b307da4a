"""Tolerance budgets: committed data from measured convergence studies, never recomputed by the tests.

``harness/budgets.json`` holds, per (scenario, engine, integrator), the constant
C and order p fitted to the COM error against the reference, e = C dt^p, from
a convergence study (``benchmarks/convergence.py``), the
safety factor applied, and when and how it was measured.  The bound a run is
held to is ``safety * C * dt^p`` on ``com_error_max_m``.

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

BUDGET_FILE = Path(__file__).with_name("budgets.json")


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
    return {"com_error_max_m": entry["safety"] * entry["C"] * dt ** entry["p"]}


def budget_provenance(scenario: str, engine: str, integrator: str | None) -> dict | None:
    """Where a run's budget comes from: C, p, the safety factor and how it was measured."""
    entry = load_budgets().get("budgets", {}).get(budget_key(scenario, engine, integrator or ""))
    if entry is None:
        return None
    if entry.get("kind") == "closed-loop":
        return {k: entry.get(k) for k in ("safety", "rate_tolerance", "horizons", "source")}
    if "horizons" in entry:
        return {k: entry.get(k) for k in ("safety", "horizons", "source")}
    return {k: entry.get(k) for k in ("C", "p", "safety", "duration", "source")}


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
