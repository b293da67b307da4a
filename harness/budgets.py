"""Tolerance budgets: committed data from measured convergence studies, never recomputed by the tests.

``harness/budgets.json`` holds, per (scenario, engine, integrator), the constant
C and order p fitted to the COM error against the reference, e = C dt^p, from
a convergence study (``redham-budgets`` / ``benchmarks/convergence.py``), the
safety factor applied, and when and how it was measured.  The bound a run is
held to is ``safety * C * dt^p`` on ``com_error_max_m``.

Contact runs (the rover's wheels on a ground plane, engines/contact.py) have no
nominal convergence order: their entries carry ``horizons``, a list of
``{duration, dt, slip_max, com_error_max_m}`` (measured maxima times the entry's
``safety``), and the bound is on ``constraint_violation_max`` (the slip, m/s)
and ``com_error_max_m`` at the measured step only, from the shortest measured
horizon that covers the run (benchmarks/rover_contact.py writes them).
"""
from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

BUDGET_FILE = Path(__file__).with_name("budgets.json")


@lru_cache(maxsize=1)
def load_budgets() -> dict:
    if not BUDGET_FILE.exists():
        return {}
    return json.loads(BUDGET_FILE.read_text())


def budget_key(scenario: str, engine: str, integrator: str) -> str:
    return f"{scenario}/{engine}/{integrator}"


def budget_for(scenario: str, engine: str, integrator: str | None, dt: float | None, duration: float) -> dict | None:
    """The committed budget of a run, or None when none was measured for it.

    A budget applies to the horizon it was measured at or shorter (errors grow with time).
    """
    if integrator is None or dt is None:
        return None
    entry = load_budgets().get("budgets", {}).get(budget_key(scenario, engine, integrator))
    if entry is not None and "horizons" in entry:          # a contact run: measured bounds, no order
        fits = [h for h in entry["horizons"] if duration <= h["duration"] + 1e-9
                and abs(dt - h["dt"]) <= 1e-9 * h["dt"]]
        if not fits:
            return None
        h = min(fits, key=lambda h: h["duration"])
        return {"constraint_violation_max": h["slip_max"], "com_error_max_m": h["com_error_max_m"]}
    if entry is None or duration > entry["duration"] + 1e-9:
        return None
    return {"com_error_max_m": entry["safety"] * entry["C"] * dt ** entry["p"]}


def budget_provenance(scenario: str, engine: str, integrator: str | None) -> dict | None:
    """Where a run's budget comes from: C, p, the safety factor and how it was measured."""
    entry = load_budgets().get("budgets", {}).get(budget_key(scenario, engine, integrator or ""))
    if entry is None:
        return None
    if "horizons" in entry:
        return {k: entry.get(k) for k in ("safety", "horizons", "source")}
    return {k: entry.get(k) for k in ("C", "p", "safety", "duration", "source")}


def within(budget: dict | None, metrics: dict) -> bool | None:
    """Every key of the budget is met by the metric of the same name (None if a metric is missing)."""
    if not budget or any(metrics.get(k) is None for k in budget):
        return None
    return all(metrics[k] <= bound for k, bound in budget.items())
