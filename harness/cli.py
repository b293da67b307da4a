"""The ``redham`` command line (DESIGN.md contract): list, run, validate, report, sweep, compare."""
from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

import numpy as np
import pandas as pd

EXIT_OK, EXIT_OUT_OF_BUDGET, EXIT_BAD_INPUT = 0, 1, 2


class BadInput(Exception):
    """Input that cannot be used: exit 2 with a one-line message, no traceback."""


def _engines_arg(text: str | None, default: list[str]) -> list[str]:
    from engines.base import ENGINE_MODULES
    from .runner import REFERENCE_ENGINES
    if not text:
        return default
    names = [e.strip().lower() for e in text.split(",") if e.strip()]
    if names == ["all"]:
        return list(REFERENCE_ENGINES) + sorted(ENGINE_MODULES)
    known = set(REFERENCE_ENGINES) | set(ENGINE_MODULES)
    for n in names:
        if n not in known:
            raise BadInput(f"unknown engine {n!r}; known engines: {', '.join(sorted(known))}")
    return names


def cmd_list(args) -> int:
    from engines.base import available_engines
    from reduction.joints import JOINT_TYPES, joint_type
    from scenarios import SCENARIOS
    print("scenarios:")
    for name in sorted(SCENARIOS):
        print(f"  {name}")
    print("engines:")
    print("  reference-reduced   reduced Hamiltonian equations (paper 001 Thm 5.4 / paper 002 Thm 1)")
    print("  reference-full      Hamilton's equations in full order, DOP853 rtol=atol=1e-12")
    for name, why in sorted(available_engines().items()):
        print(f"  {name:<19} {'available' if why is None else 'unavailable: ' + why}")
    print("joint types:")
    for name in sorted(JOINT_TYPES):
        jt = joint_type(name)
        print(f"  {name:<17} dof {jt.dof}  {' x '.join(f.name for f in jt.factors) or '{e}'}")
    return EXIT_OK


def cmd_run(args) -> int:
    from scenarios import get_scenario
    from . import results
    from .runner import run_metrics, run_reference_full, redham_version, scenario_scales
    try:
        sc = get_scenario(args.scenario)
    except ValueError as e:
        raise BadInput(str(e)) from None
    engines = _engines_arg(args.engines, ["reference-full"])
    out = Path(args.out or f"results/{sc.name}")
    runs = []
    full, tr = run_reference_full(sc, args.duration)
    runs.append(full)
    truth = full
    sc_scales = scenario_scales(sc, tr)
    summary_runs = []
    for r in runs:
        m = run_metrics(r, truth, sc_scales)
        summary_runs.append({"id": r.id, "scenario": sc.name, "engine": r.engine, "engine_version": r.engine_version,
                             "integrator": r.integrator, "dt": r.dt, "budget": None, "within_budget": None,
                             "status": r.status, "reason": r.reason, "metrics": m})
    mu = tr.momentum[0]
    summary = {"redham_version": redham_version(), "scenario": sc.name,
               "command": "redham " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
               "model": {"dof": sc.model.D, "bodies": [b.name for b in sc.model.bodies],
                         "joints": [{"name": j.name, "type": j.type.name, "dof": j.type.dof} for j in sc.model.joints]},
               "momentum": {"mu": mu, "isotropy_dim": None},
               "scales": sc_scales, "runs": summary_runs}
    results.write_json(out / "summary.json", summary)
    frames = [results.trajectory_frame(r.id, r.t, [b.name for b in sc.model.bodies], r.com, r.quat)
              for r in runs if r.status == "ok"]
    results.write_parquet(out / "trajectories.parquet", pd.concat(frames, ignore_index=True))
    print(f"{sc.name}: {sc.description}")
    print(f"momentum mu (linear, angular) = {np.array2string(mu, precision=6)}")
    print(f"energy H(0) = {tr.energy[0]:.12g} J")
    for r in summary_runs:
        m = r["metrics"]
        print(f"  {r['id']:<24} {r['status']:<8} energy drift {m['energy_drift_rel']:.2e}  "
              f"linear momentum drift {m['momentum_linear_drift_rel']:.2e}  "
              f"angular momentum drift {m['momentum_angular_drift_rel']:.2e}  wall {m['wall_time_s']:.2f} s")
    print(f"wrote {out}/summary.json and trajectories.parquet")
    return EXIT_OK


def cmd_report(args) -> int:
    from reports.html import NotAResultFolder, render_report
    try:
        out = render_report(args.dir, args.output)
    except NotAResultFolder as e:
        raise BadInput(str(e)) from None
    print(f"wrote {out}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="redham", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="scenarios, engines (and why one is unavailable), joint types")
    r = sub.add_parser("run", help="run a scenario on engines and write a result folder")
    r.add_argument("scenario")
    r.add_argument("--engines")
    r.add_argument("--integrator")
    r.add_argument("--dt", type=float)
    r.add_argument("--duration", type=float)
    r.add_argument("--out")
    rep = sub.add_parser("report", help="render report.html from a result folder alone")
    rep.add_argument("dir", help="result folder (holds summary.json)")
    rep.add_argument("-o", "--output", help="output HTML file (default DIR/report.html)")
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return {"list": cmd_list, "run": cmd_run, "report": cmd_report}[args.command](args)
    except BadInput as e:
        print(f"redham: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
