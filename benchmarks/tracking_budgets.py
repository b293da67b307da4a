"""Budgets of the engines' closed loops on the controlled scenarios, from measured result folders; merges them into harness/budgets.json.

    .venv/bin/redham run spacecraft6dof-tracking --out /tmp/trk-sc
    .venv/bin/redham run spacecraft6dof-tracking --dt 5e-4 --out /tmp/trk-sc-half
    .venv/bin/redham run rover-tracking --out /tmp/trk-rv
    .venv/bin/redham run rover-tracking --dt 5e-4 --out /tmp/trk-rv-half
    .venv/bin/python benchmarks/tracking_budgets.py /tmp/trk-sc /tmp/trk-rv --half-step /tmp/trk-sc-half /tmp/trk-rv-half

A closed loop at a fixed control period (zero-order hold) has no nominal convergence order in
the engine's step: its final tracking error and its COM error against the reference closed loop
are set mostly by the hold (harness/closed_loop.py).  So the budget of each (scenario, engine,
integrator) is measured at the scenario's horizon, the default step and control period: the
final tracking error, the COM error max against reference-reduced and, with contact, the slip
max and the free base's departure from the plane (height, roll, pitch), times :data:`SAFETY`;
and the fitted decay rate times ``1 - RATE_TOLERANCE`` as a lower
bound.  The ``--half-step`` folders (the same runs at half the step) measure how much of each
figure is the engine's own discretisation; that sensitivity is recorded with the entry and is
what the factors are chosen against.  Other entries of the file are kept.
"""
import argparse
import datetime
import json
import shlex
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from redham.harness.budgets import BUDGET_FILE  # noqa: E402
from redham.harness import results  # noqa: E402

#: The runs repeat bit for bit on this machine with the pinned engines, so the factor covers
#: platform-level floating-point differences, not noise.  Halving the engine step (measured
#: 2026-12-13, recorded per entry as ``half_step_change``) moves the final tracking error by <= 18%
#: and the COM error by <= 6%: the hold, not the engine, sets them.  The slip halves (the contact's
#: compliance scales with the step, docs/engines.md).  The rover's base departure from the plane
#: (measured 2026-12-17) moves by up to 99% (MuJoCo's contact time constant is 2 dt): it is the
#: contact's compliance at that step, bounded at that step only.  2 passes an engine change of several
#: times its own discretisation error and fails one that doubles the loop's error, the slip or the departure.
SAFETY = 2.0
#: Halving the step moves the fitted rate by <= 5.4% (measured, as above); a loop decaying more than
#: 20% slower than measured is a regression.
RATE_TOLERANCE = 0.2
#: Upper-bounded metrics (with contact: the slip and the free base's departure from the plane).
UPPER = ("tracking_error_final", "com_error_max_m", "constraint_violation_max", "base_height_departure_max_m",
         "base_roll_max_rad", "base_pitch_max_rad")
METRICS = (*UPPER, "tracking_decay_rate")


def _runs(folder: Path) -> tuple[dict, dict]:
    summary = json.loads((folder / "summary.json").read_text())
    runs = {(r["engine"], r["integrator"]): r for r in summary["runs"]
            if r["status"] == "ok" and not r["engine"].startswith("reference")}
    return summary, runs


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", help="result folders of redham run <controlled scenario>")
    ap.add_argument("--half-step", nargs="*", default=[], help="the same runs at half the step")
    args = ap.parse_args(argv)
    date = datetime.date.today().isoformat()
    doc = json.loads(BUDGET_FILE.read_text()) if BUDGET_FILE.exists() else {}
    budgets = doc.setdefault("budgets", {})
    half = {}
    for folder in args.half_step:
        summary, runs = _runs(Path(folder))
        half.update({(summary["scenario"], *k): r for k, r in runs.items()})
    commands = []
    for folder in args.folders:
        summary, runs = _runs(Path(folder))
        sc = summary["scenario"]
        if "control" not in summary:
            raise SystemExit(f"{folder}: {sc} is not a controlled scenario")
        commands.append((sc, summary["command"]))
        for (engine, integrator), run in sorted(runs.items()):
            m = run["metrics"]
            measured = {k: m[k] for k in METRICS if m.get(k) is not None}
            bounds = {k: SAFETY * measured[k] for k in UPPER if k in measured}
            if "tracking_decay_rate" in measured:
                bounds["tracking_decay_rate_min"] = (1 - RATE_TOLERANCE) * measured["tracking_decay_rate"]
            h = half.get((sc, engine, integrator))
            change = None if h is None else {
                k: abs(h["metrics"][k] - measured[k]) / abs(measured[k]) for k in measured
                if h["metrics"].get(k) is not None and measured[k]}
            key = f"{sc}/{engine}/{integrator}"
            budgets[key] = {
                "kind": "closed-loop", "safety": SAFETY, "rate_tolerance": RATE_TOLERANCE, "date": date,
                "horizons": [{"duration": summary["duration"], "dt": run["dt"], "control_dt": m["control_dt_s"],
                              "bounds": bounds, "measured": measured, "half_step_change": change,
                              "engine_version": run["engine_version"], "note": run["reason"]}],
                "source": (f"measured {date} with `{summary['command']}` (benchmarks/tracking_budgets.py): the "
                           f"closed loop's final tracking error, COM error against reference-reduced, slip and "
                           f"departure times "
                           f"{SAFETY:g}, and its fitted decay rate times {1 - RATE_TOLERANCE:g} as a lower bound, "
                           f"at the measured horizon, step and control period (zero-order hold)")}
            print(f"{key:<48} " + "  ".join(f"{k} {v:.3g}" for k, v in measured.items())
                  + ("" if change is None else "  | half step: " + " ".join(f"{v:.1%}" for v in change.values())))
    doc["budgets"] = dict(sorted(budgets.items()))
    doc.setdefault("contact_measured", {})
    # per scenario, so measuring one scenario keeps the provenance of the others
    provenance = doc.setdefault("closed_loop_measured", {})
    for scenario, command in commands:
        provenance[scenario] = {"date": date, "run": command, "safety": SAFETY, "rate_tolerance": RATE_TOLERANCE,
                                "command": "python " + " ".join(shlex.quote(a) for a in sys.argv)}
    results.write_json(BUDGET_FILE, doc)
    print(f"wrote {BUDGET_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
