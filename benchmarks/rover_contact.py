"""Budgets of the rover's wheel-ground contact runs from measured result folders; merges them into harness/budgets.json.

    .venv/bin/redham run rover --engines all --out /tmp/rover               (5 s, the scenario's horizon)
    .venv/bin/redham run rover --engines all --duration 1 --out /tmp/rover1  (1 s, the crosscheck tests')
    .venv/bin/python benchmarks/rover_contact.py /tmp/rover /tmp/rover1

Contact runs have no nominal convergence order (docs/engines.md, the rover's contact), so the
budget of each (engine, integrator) is, at the measured step and horizon, its measured slip max
(max over samples of max_a |omega_a(qdot)|, m/s), COM error max against reference-reduced and
the base's departure from the reference's plane (max |z|, |roll|, |pitch| of the free base),
times :data:`SAFETY`.  Per-wheel slip maxima are recorded alongside.  Other entries of the file
are kept; those of an engine these folders ran are replaced, so a configuration of it that no
longer runs loses its entry.
"""
import datetime
import json
import shlex
import sys
from pathlib import Path

import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from redham.harness.budgets import BUDGET_FILE  # noqa: E402
from redham.harness import results  # noqa: E402

#: The runs repeat bit for bit on this machine with the pinned engines; the factor covers platform-level
#: floating-point differences (other BLAS/CPU) and sample-grid effects, not noise.  2 keeps a change that
#: doubles an engine's slip or deviation visible.
SAFETY = 2.0
SLIP_COLUMNS = ("slip_lateral", "slip_wheel_left", "slip_wheel_right")
#: The metrics a contact run is held to (harness/metrics.py).
BOUNDED = ("constraint_violation_max", "com_error_max_m", "base_height_departure_max_m", "base_roll_max_rad",
           "base_pitch_max_rad")


def main(folders: list[str]) -> int:
    date = datetime.date.today().isoformat()
    doc = json.loads(BUDGET_FILE.read_text()) if BUDGET_FILE.exists() else {}
    budgets = doc.setdefault("budgets", {})
    new: dict[str, list] = {}
    measured = set()               # (scenario, engine) pairs these folders ran
    for folder in folders:
        folder = Path(folder)
        summary = json.loads((folder / "summary.json").read_text())
        ts = pd.read_parquet(folder / "timeseries.parquet")
        for run in summary["runs"]:
            if run["engine"].startswith("reference"):
                continue
            measured.add((summary["scenario"], run["engine"]))
            if run["status"] != "ok":
                continue
            m = run["metrics"]
            rows = ts[ts["run"] == run["id"]]
            slip = {c: float(rows[c].abs().max()) for c in SLIP_COLUMNS if c in rows}
            key = f"{summary['scenario']}/{run['engine']}/{run['integrator']}"
            new.setdefault(key, []).append({
                "duration": summary["duration"], "dt": run["dt"],
                "bounds": {k: SAFETY * m[k] for k in BOUNDED},
                "measured": {**{k: m[k] for k in BOUNDED}, "orientation_error_max_rad": m["orientation_error_max_rad"],
                             "slip_max_per_wheel": slip, "engine_version": run["engine_version"],
                             "command": summary["command"]},
                "contact": run["reason"]})
    for key in [k for k, v in budgets.items() if v.get("kind") == "contact" and tuple(k.split("/")[:2]) in measured]:
        del budgets[key]
    for key, horizons in new.items():
        budgets[key] = {
            "kind": "contact", "safety": SAFETY, "horizons": sorted(horizons, key=lambda h: h["duration"]),
            "date": date,
            "source": (f"measured {date} with `{'; '.join(sorted({h['measured']['command'] for h in horizons}))}` "
                       f"(benchmarks/rover_contact.py): wheel-ground contact runs have no convergence order, so "
                       f"the budget is the measured slip max (max_a |omega_a(qdot)| over samples), COM error "
                       f"max against reference-reduced and the free base's departure from the plane (height, "
                       f"roll, pitch) at the measured step and horizon, times {SAFETY:g}")}
        for h in horizons:
            print(f"{key:<32} {h['duration']:g} s  " + "  ".join(f"{k} {h['measured'][k]:.3g}" for k in BOUNDED))
    doc["budgets"] = dict(sorted(budgets.items()))
    doc.setdefault("about", "Tolerance budgets per scenario/engine/integrator (harness/budgets.py); tests and "
                            "reports read this file, they never recompute it.")
    doc.setdefault("contact_measured", {})["rover"] = {
        "date": date, "command": "python " + " ".join(shlex.quote(a) for a in sys.argv), "safety": SAFETY}
    results.write_json(BUDGET_FILE, doc)
    print(f"wrote {BUDGET_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
