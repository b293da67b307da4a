"""The committed tolerance budgets, ``harness/budgets.json``, drawn from convergence studies (docs/convergence.md).

At each studied step a budget bounds every metric the run exercises by :func:`redham.harness.budgets.regression_limit`
of its measured value (``points``); between steps it holds the COM error to ``safety * C * dt^p``.
:func:`budget_entry` draws one from a study of :mod:`redham.harness.convergence`;
:class:`BudgetFile` files the entries of a command's studies into the file,
keeping every key and entry other writers put there (the rover's contact
budgets, ``benchmarks/rover_contact.py``), and writes it.  The command,
``python -m redham.harness.convergence`` (:func:`redham.harness.convergence.main`),
runs the studies and hands them here: this module imports nothing that runs
one, so the studies can name it without a cycle.
"""
from __future__ import annotations

import datetime
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

from redham.engines.base import get_engine

from . import results
from .budgets import WIDTH_REASON, budget_key, regression_limit, widths
from .metrics import METRICS
from .order_fit import FLOOR_FACTOR, envelope
from .runner import machine, redham_version, versions

#: Safety factor of the COM envelope ``C dt^p``, the bound at steps that were not studied (at a studied step
#: every metric has its measured bound, ``points``).  It absorbs what the study did not sample: steps between
#: and around the studied ones, where the fitted power law is not exact.  10 is one order of magnitude: a
#: change that loses one order of accuracy at such a step fails it.
SAFETY = 10.0
#: The metrics a studied step bounds where its run measured them: every judged, machine-independent metric
#: of the registry that a study records (harness/convergence.py run_record).
POINT_METRICS = tuple(k for k, m in METRICS.items() if m.better == "lower" and not m.timing)

#: The crosscheck scenarios (at least these four, the brief of issue 5).
CROSSCHECK_SCENARIOS = ("spacecraft6dof", "joint-zoo", "free-body", "kuka-free")

#: What the file's convergence keys say about themselves (written into it).
ABOUT = ("Tolerance budgets per scenario/engine/integrator: at each studied step (points) every metric the run "
         "measured, bounded by measured + max(atol, rtol x measured) (widths, width_reason); between studied steps "
         "com_error_max_m <= safety * C * dt^p; from convergence studies (harness/convergence.py; benchmarks/convergence.py writes this file). "
         "Tests and reports read it; they never recompute it.")
METHOD = ("each engine from the scenario's initial state at every step of the sweep "
          "(steps divide the 0.01 s sample interval), COM error max over bodies and "
          "samples against the reduced reference; order fitted over >= 3 consecutive "
          f"steps with errors >= {FLOOR_FACTOR:g} x the reference floor and below "
          "instability (harness/convergence.py); runs in 2 parallel worker processes on "
          "a shared 2-core machine (wall times are indicative); per scenario under "
          "'convergence_studies': when, by which command, on which commit, engine versions")
SAFETY_REASON = ("the COM envelope between studied steps only: one order of magnitude over a power law fitted "
                 "to the measured errors, for the steps between and around the studied ones; a change losing "
                 "an order of accuracy fails it (see SAFETY in harness/budget_writer.py); at a studied step the "
                 "measured bounds apply (width_reason)")


# --------------------------------------------------------------------------- one budget

def budget_entry(study: dict, default_dt: float, date: str, redham_version: str) -> dict | None:
    """The budgets.json entry of a study, or None when no run finished (unsupported or failed)."""
    dts, errs = _covered_errors(study)
    if not dts:
        return None
    C, p, source = _bound(study, dts, errs, default_dt, date)
    w = widths(list(POINT_METRICS), bool(study["fixed_step"]), study["reference_floor_m"], study["system_size_m"])
    points = _points(study, w)
    bounded = {m for pt in points for m in pt["bounds"]}
    return {"C": C, "p": p, "safety": SAFETY, "duration": study["duration"], "points": points,
            "widths": {m: w[m] for m in POINT_METRICS if m in bounded}, "width_reason": WIDTH_REASON,
            "dts": study["dts"],
            "errors": study["errors"], "dt_range": [dts[0], dts[-1]],
            "fitted_order": study["fitted_order"], "C_fit": study["C"], "order_code": study["order_code"],
            "order_note": study["order_note"], "window_dts": study["window_dts"],
            "nominal_order": study["nominal_order"], "fixed_step": study["fixed_step"],
            "reference_floor_m": study["reference_floor_m"], "system_size_m": study["system_size_m"],
            "orientation_errors": study["orientation_errors"], "wall_time_s": study["wall_time_s"],
            "date": date, "engine_version": study["engine_version"], "redham_version": redham_version,
            "source": source}


def _points(study: dict, w: dict) -> list[dict]:
    """Per finished run of the study: its step, measured metrics and their bounds."""
    out = []
    for r in sorted(study["runs"], key=lambda r: r["dt"]):
        measured = {m: r[m] for m in POINT_METRICS if r.get(m) is not None} if r["status"] == "ok" else {}
        if measured:
            out.append({"dt": r["dt"], "measured": measured,
                        "bounds": {m: regression_limit(v, w[m]["rtol"], w[m]["atol"]) for m, v in measured.items()}})
    return out


def _covered_errors(study: dict) -> tuple[list[float], list[float]]:
    """The steps and COM errors a budget must cover, ascending in dt: every finished run, except from the
    onset of instability on (an accuracy-limited plateau is not an instability: it stays covered)."""
    unstable_from = study["onset_dt"] if study.get("onset_kind", "unstable") == "unstable" else None
    pts = sorted((r["dt"], r["com_error_max_m"]) for r in study["runs"] if r["status"] == "ok"
                 and r.get("com_error_max_m") is not None and (unstable_from is None or r["dt"] < unstable_from))
    return [d for d, _ in pts], [e for _, e in pts]


def _bound(study: dict, dts: list[float], errs: list[float], default_dt: float, date: str) -> tuple[float, float, str]:
    """``(C, p, source)``: the fitted order with its constant raised to cover every error where the order is
    measured, else the smallest power-law envelope at the default step; ``source`` says which."""
    rng = f"dt = {dts[0]:.3g} .. {dts[-1]:.3g} s"
    if study["order_code"] == "measured":
        C, p = envelope(dts, errs, study["fitted_order"], 0, default_dt)
        return C, p, (f"convergence study {date}, {study['duration']:g} s: order {p:.3f} fitted "
                      f"({study['order_note']}); C fitted {study['C']:.4g}, raised to {C:.4g} so that C dt^p "
                      f"covers the measured COM error at every studied step ({rng}, floor-dominated steps "
                      f"included); safety {SAFETY:g} between studied steps; at a studied step every metric is "
                      f"bounded by its measured value (points, widths)")
    C, p = envelope(dts, errs, None, float(study["nominal_order"] or 0), default_dt)
    return C, p, (f"convergence study {date}, {study['duration']:g} s: order not measurable "
                  f"({study['order_code']}: {study['order_note']}); budget = the measured COM errors at the "
                  f"studied steps ({rng}): C dt^p, p in [0, nominal] chosen as the smallest power-law envelope "
                  f"of them at dt = {default_dt:g} s; safety {SAFETY:g} between studied steps; at a studied step "
                  f"every metric is bounded by its measured value (points, widths)")


def _first_reason(study: dict) -> str | None:
    return next((r for r in study["reasons"] if r), None)


def _summary_line(key: str, study: dict, entry: dict | None) -> str:
    p = study["fitted_order"]
    return (f"{key:<45} nominal {study['nominal_order']}  fitted {'-' if p is None else f'{p:.3f}':>6}  "
            f"{study['order_code']:<16} " + ("" if entry is None else f"C {entry['C']:.3g} p {entry['p']:.2f}"))


# --------------------------------------------------------------------------- the file

def _git(*args: str) -> str | None:
    try:
        return subprocess.run(["git", *args], cwd=Path(__file__).resolve().parent.parent, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
    except Exception:
        return None


class BudgetFile:
    """A budget file as one command rewrites it: its budgets, the configurations an engine cannot represent
    and each scenario's study record, over whatever else the file already holds."""

    def __init__(self, path: Path):
        self.path = path
        self.date = datetime.date.today().isoformat()
        self.command = "python " + " ".join(shlex.quote(a) for a in sys.argv)
        self.redham_version = redham_version()
        self.doc = json.loads(path.read_text()) if path.exists() else {}
        self.budgets = self.doc.get("budgets", {})
        self.unsupported = self.doc.get("convergence_unsupported", {})
        self.studies = self.doc.get("convergence_studies", {})
        self.filed: list[dict] = []           # every study filed, runs included (--raw)
        self.started = time.time()

    def record_studies(self, scenario: str, refs, duration: float, wall_time_s: float) -> None:
        """Under ``convergence_studies``: when, by which command, on which commit and machine the studies of
        ``scenario`` ran, and their references ``refs`` (:class:`redham.harness.convergence.References`)."""
        changes = _git("status", "--porcelain", "--", "reduction", "engines", "scenarios", "harness")
        self.studies[scenario] = {
            "date": self.date, "command": self.command, "duration": duration,
            "reference_floor_m": refs.floor, "reference_floor_how": refs.floor_how, "system_size_m": refs.size,
            "wall_time_s": round(wall_time_s, 1), "redham_version": self.redham_version,
            "git_commit": _git("rev-parse", "HEAD"),
            "uncommitted_source_changes": changes.splitlines() if changes else [],
            "versions": versions(), "machine": machine()}

    def file(self, study: dict) -> None:
        """File a study (with its ``scenario``): its budget entry, or why it has none; print a line."""
        key = budget_key(study["scenario"], study["engine"], study["integrator"])
        default_dt = get_engine(study["engine"]).integrators()[study["integrator"]].default_dt
        # a re-fit keeps the date its runs were measured on
        date = study.get("date") or self.budgets.get(key, {}).get("date") or self.date
        entry = budget_entry(study, default_dt, date, self.redham_version)
        if entry is None:
            self._no_budget(key, study)
        else:
            self.budgets[key] = entry
            self.unsupported.pop(key, None)
        print(_summary_line(key, study, entry))
        self.filed.append(study)

    def _no_budget(self, key: str, study: dict) -> None:
        """No run finished: an engine that cannot represent the scenario is listed with its reason; one whose
        runs all failed only loses its budget (the failure is printed, not committed)."""
        self.budgets.pop(key, None)
        if study["order_code"] == "unsupported":
            self.unsupported[key] = {"reason": _first_reason(study), "date": self.date}
        else:
            self.unsupported.pop(key, None)
            print(f"{key}: no budget, every run {study['order_code']}: {_first_reason(study) or ''}")

    def write(self, raw: Path | None = None) -> None:
        """Write the file (and, with ``raw``, every study filed) and say so."""
        # only the convergence keys are replaced: other writers' keys and entries stay
        self.doc.update(self._convergence_keys())
        self.doc.setdefault("about", ABOUT)
        results.write_json(self.path, self.doc)
        if raw is not None:
            results.write_json(raw, self.filed)
        print(f"wrote {self.path} ({len(self.budgets)} budgets, {len(self.unsupported)} unsupported) in "
              f"{time.time() - self.started:.0f} s")

    def _convergence_keys(self) -> dict:
        return {
            "convergence_about": ABOUT,
            "convergence_measured": {"last_written": self.date, "last_command": self.command, "method": METHOD,
                                     "wall_time_s": round(time.time() - self.started, 1)},
            "convergence_safety": SAFETY,
            "convergence_safety_reason": SAFETY_REASON,
            "convergence_studies": self.studies,
            "budgets": dict(sorted(self.budgets.items())),
            "convergence_unsupported": dict(sorted(self.unsupported.items())),
        }
