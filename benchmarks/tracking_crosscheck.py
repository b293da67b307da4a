"""Measure the engines' closed loops on spacecraft6dof-tracking (the data behind the crosscheck budgets).

    .venv/bin/python benchmarks/tracking_crosscheck.py [--duration 2.0] [--control-dt 0.01] [--out tests/data/tracking_crosscheck.json]

Runs every installed engine's default configurations with harness.closed_loop.closed_loop_run at
the given horizon and control period (zero-order hold), plus the reference-reduced closed loop,
and writes the final tracking error, the fitted decay rate and the designed rate per run, with
the date, the machine and the versions.  tests/test_control.py::test_engine_closed_loop reads the
file; its budgets are stated there as multiples of these measured values.
"""
from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="spacecraft6dof-tracking")
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--control-dt", type=float, default=0.01)
    ap.add_argument("--out", default="tests/data/tracking_crosscheck.json")
    args = ap.parse_args()
    from engines.base import ENGINE_MODULES, EngineUnavailable, get_engine
    from harness.closed_loop import closed_loop_run, reference_closed_loop
    from scenarios import get_scenario
    sc = get_scenario(args.scenario)
    t0 = time.perf_counter()
    ref, _, _ = reference_closed_loop(sc, args.duration, "reduced")
    runs = {"reference-reduced": {k: ref.series["_tracking_metrics"][k] for k in
                                  ("tracking_error_final", "tracking_decay_rate", "tracking_decay_rate_designed")}}
    runs["reference-reduced"]["tracking_error_initial"] = float(ref.series["tracking_error"][0])
    versions = {}
    for name in sorted(ENGINE_MODULES):
        try:
            ad = get_engine(name)
        except EngineUnavailable as e:
            versions[name] = f"unavailable ({e})"
            continue
        versions[name] = ad.version()
        for integ, dt in ad.default_configs():
            r = closed_loop_run(sc, name, integ, dt, args.duration, args.control_dt)
            entry = {"engine": name, "integrator": integ, "dt": dt, "status": r.status, "reason": r.reason}
            if r.status == "ok":
                m = r.series["_tracking_metrics"]
                entry.update({k: m[k] for k in ("tracking_error_final", "tracking_decay_rate",
                                                "tracking_decay_rate_designed")})
                entry["tracking_error_initial"] = float(r.series["tracking_error"][0])
            runs[r.id] = entry
            print(r.id, entry, flush=True)
    data = {"scenario": sc.name, "duration_s": args.duration, "control_dt_s": args.control_dt,
            "measured": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "command": "benchmarks/tracking_crosscheck.py " + " ".join(sys.argv[1:]),
            "machine": {"platform": platform.platform(), "python": platform.python_version()},
            "versions": versions, "wall_s": round(time.perf_counter() - t0, 1), "runs": runs}
    Path(args.out).write_text(json.dumps(data, indent=2) + "\n")
    print(json.dumps(runs, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
