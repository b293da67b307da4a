"""The measurement the rover's contact parameters are chosen from: each engine's contact parameter swept.

    .venv/bin/python benchmarks/rover_contact_sweep.py [--duration 1]

For each engine, the rover (free base on the ground plane, engines/free_base.py) runs open loop
at dt = 1e-3 with one contact parameter set to each value of :data:`SWEEPS` (the others at the
adapter's chosen values); printed per run: the base's departure from the reference's plane (max
|z|, |roll|, |pitch|), the slip max (lateral and per wheel) and the COM error max against
reference-reduced, and the stepping's wall time as a ratio to the sweep's first value (one
process, one run each: a rough guide, not a benchmark).  The adapters' module constants are set
in this process only; the values the adapters keep are the ones docs/engines.md justifies from
this table.
"""
import argparse
import importlib
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from redham.harness.runner import (engine_run, run_metrics, run_reference_full, run_reference_reduced,  # noqa: E402
                                   scenario_scales)
from redham.scenarios import get_scenario  # noqa: E402

DT = 1e-3
#: engine -> (integrator, adapter module, constant, values); None is the engine's default (rigid or unset).
SWEEPS = [
    ("mujoco", "euler", "redham.engines.mujoco", "MUJOCO_TIMECONST_STEPS", [2.0, 5.0, 20.0]),
    ("drake", "discrete", "redham.engines.drake", "DRAKE_STIFFNESS", [2e6, 2e7, 2e8, 2e9]),
    ("drake", "discrete", "redham.engines.drake", "DRAKE_APPROXIMATION", ["sap", "lagged", "similar"]),
    ("pybullet", "euler", "redham.engines.pybullet", "PYBULLET_STIFFNESS", [1e6, 1e7, 1e8, 1e9, 1e10]),
    ("dart", "semi-implicit-euler", "redham.engines.dart", "DART_COLLISION_DETECTOR", ["dart", "fcl", "bullet"]),
]
COLUMNS = ("base_height_departure_max_m", "base_roll_max_rad", "base_pitch_max_rad", "constraint_violation_max",
           "com_error_max_m")
HEADERS = ("|z| max (m)", "|roll| (rad)", "|pitch| (rad)", "slip max (m/s)", "COM err (m)", "step cost (x)")


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=1.0, help="simulated seconds per run (default 1)")
    ap.add_argument("--engines", default=None, help="comma list of engines to sweep (default: all four)")
    args = ap.parse_args(argv)
    sc = get_scenario("rover")
    reduced, _, _ = run_reference_reduced(sc, args.duration)
    _, tr_full = run_reference_full(sc, args.duration)
    scales = scenario_scales(sc, tr_full)
    print(f"rover, {args.duration:g} s, dt = {DT:g} s")
    print(f"{'engine':<10} {'parameter':<26} {'value':>8} " + " ".join(f"{h:>15}" for h in HEADERS)
          + "  slip lateral / left / right")
    only = None if args.engines is None else set(args.engines.split(","))
    for engine, integrator, module, name, values in SWEEPS:
        if only is not None and engine not in only:
            continue
        mod = importlib.import_module(module)
        chosen = getattr(mod, name)
        cost0 = None              # the stepping time of the sweep's first value: costs are ratios to it
        for value in values:
            setattr(mod, name, value)
            try:
                run = engine_run(sc, engine, integrator, DT, args.duration)
            finally:
                setattr(mod, name, chosen)
            mark = "*" if value == chosen else " "
            if run.status != "ok":
                print(f"{engine:<10} {name:<26} {value!s:>8}{mark} {run.status}: {run.reason}")
                continue
            m = run_metrics(run, reduced, scales)
            slip = " / ".join(f"{np.abs(run.series[c]).max():.2e}"
                              for c in ("slip_lateral", "slip_wheel_left", "slip_wheel_right"))
            if cost0 is None:
                cost0 = run.wall_time_s
            print(f"{engine:<10} {name:<26} {value!s:>8}{mark} " + " ".join(f"{m[k]:>15.3e}" for k in COLUMNS)
                  + f" {run.wall_time_s / cost0:>15.2f}  {slip}")
    print("* the adapter's value")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
