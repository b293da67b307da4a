"""The ``redham`` command line (DESIGN.md contract): list, run, validate, report, sweep, compare."""
from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

import numpy as np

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
    from engines.base import ENGINE_MODULES, EngineUnavailable, get_engine
    from reduction.joints import JOINT_TYPES, joint_type
    from scenarios import SCENARIOS, get_scenario
    print("scenarios:")
    for name in sorted(SCENARIOS):
        print(f"  {name:<28} {get_scenario(name).description}")
    print("engines:")
    print("  reference-reduced   reduced Hamiltonian equations (paper 001 Thm 5.4 / paper 002 Thm 1), DOP853 1e-12")
    print("  reference-full      Hamilton's equations in full order (2.8), DOP853 rtol = atol = 1e-12")
    supports = {}
    for name in sorted(ENGINE_MODULES):
        try:
            ad = get_engine(name)
        except EngineUnavailable as e:
            print(f"  {name:<19} unavailable: {e}")
            continue
        defaults = ", ".join(f"{i}@{dt:g}" for i, dt in ad.default_configs())
        print(f"  {name:<19} {ad.version()}; defaults {defaults}")
        for i in ad.integrators().values():
            print(f"      {i.name:<20} order {i.order}, {'fixed' if i.fixed_step else 'error-controlled'} step"
                  f"{'; ' + i.note if i.note else ''}")
        supports[name] = ad.joint_support()
    print("joint types (native / composed / unsupported per engine):")
    names = sorted(supports)
    print(f"  {'type':<17} {'dof':>3}  {'factors':<22} " + " ".join(f"{n:<11}" for n in names))
    for jt_name in sorted(JOINT_TYPES):
        jt = joint_type(jt_name)
        cells = " ".join(f"{supports[n][jt_name].mode if jt_name in supports[n] else '?':<11}" for n in names)
        print(f"  {jt_name:<17} {jt.dof:>3}  {' x '.join(f.name for f in jt.factors) or '{e}':<22} {cells}")
    for n in names:
        for jt_name, s in sorted(supports[n].items()):
            if s.mode == "unsupported":
                print(f"  {n} {jt_name}: unsupported: {s.detail}")
    return EXIT_OK


def _configs(engine: str, integrator: str | None, dt: float | None) -> list[tuple[str, float]]:
    """The (integrator, dt) pairs to run an engine with; BadInput for an integrator it lacks."""
    from engines.base import EngineUnavailable, get_engine
    try:
        adapter = get_engine(engine)
    except EngineUnavailable:
        return [(integrator or "default", dt or 1e-3)]
    if integrator is None:
        configs = adapter.default_configs()
        return [(i, dt or d) for i, d in configs]
    if integrator not in adapter.integrators():
        raise BadInput(f"engine {engine!r} has no integrator {integrator!r}; it offers "
                       f"{', '.join(adapter.integrators())}")
    return [(integrator, dt or adapter.integrators()[integrator].default_dt)]


def cmd_run(args) -> int:
    from scenarios import get_scenario
    from .runner import execute
    try:
        sc = get_scenario(args.scenario)
    except ValueError as e:
        raise BadInput(str(e)) from None
    if args.duration is not None and args.duration <= 0:
        raise BadInput(f"--duration must be positive, got {args.duration}")
    if args.dt is not None and args.dt <= 0:
        raise BadInput(f"--dt must be positive, got {args.dt}")
    if args.control_dt is not None:
        if not sc.params.get("tracking"):
            raise BadInput(f"--control-dt applies to controlled scenarios only (their names end in -tracking); "
                           f"{sc.name!r} has no controller")
        if args.control_dt <= 0:
            raise BadInput(f"--control-dt must be positive, got {args.control_dt}")
    engines = _engines_arg(args.engines or "all", [])
    plan = [(e, c) for e in engines if not e.startswith("reference") for c in _configs(e, args.integrator, args.dt)]
    out = Path(args.out or f"results/{sc.name}")
    command = "redham " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    summary = execute(sc, [e for e in engines if e.startswith("reference")], plan, out, command,
                      duration=args.duration, workers=args.workers, convergence=args.convergence,
                      control_dt=args.control_dt)
    _print_summary(summary, out)
    statuses = [(r["status"], r["within_budget"]) for r in summary["runs"]]
    bad = any(s == "failed" or w is False for s, w in statuses)
    return EXIT_OUT_OF_BUDGET if bad else EXIT_OK


def _fmt(x) -> str:
    return "-" if x is None else f"{x:.2e}"


def _print_summary(summary: dict, out: Path) -> None:
    print(f"{summary['scenario']}: mu (linear, angular) = "
          f"{np.array2string(np.asarray(summary['momentum']['mu']), precision=6)}; "
          f"isotropy dim {summary['momentum']['isotropy_dim']}")
    print(f"  {'run':<34} {'status':<11} {'budget':<6} {'COM err (m)':>11} {'orient (rad)':>12} "
          f"{'energy':>9} {'lin mom':>9} {'ang mom':>9} {'RTF':>7}")
    for r in summary["runs"]:
        m = r["metrics"] or {}
        wb = {True: "pass", False: "FAIL", None: "-"}[r["within_budget"]]
        print(f"  {r['id']:<34} {r['status']:<11} {wb:<6} {_fmt(m.get('com_error_max_m')):>11} "
              f"{_fmt(m.get('orientation_error_max_rad')):>12} {_fmt(m.get('energy_drift_rel')):>9} "
              f"{_fmt(m.get('momentum_linear_drift_rel')):>9} {_fmt(m.get('momentum_angular_drift_rel')):>9} "
              f"{_fmt(m.get('realtime_factor')):>7}")
        extra = [(k, m.get(k)) for k in ("constraint_violation_max", "tracking_error_final", "tracking_decay_rate",
                                         "tracking_decay_rate_designed") if m.get(k) is not None]
        if extra:
            print("      " + ", ".join(f"{k} {v:.3g}" for k, v in extra))
        if r["reason"]:
            print(f"      reason: {r['reason']}")
    print(f"wrote {out}/summary.json, trajectories.parquet, timeseries.parquet" +
          (", report.html" if (out / "report.html").exists() else ""))


def cmd_validate(args) -> int:
    from scenarios.urdf_robot import urdf_scenario
    from .validate import validate
    if args.duration is not None and args.duration <= 0:
        raise BadInput(f"--duration must be positive, got {args.duration}")
    try:
        sc = urdf_scenario(args.robot, base=args.base, joint_positions=args.joint_positions,
                           joint_rates=args.joint_rates, base_twist=args.base_twist,
                           duration=args.duration or 1.0, gravity=args.gravity)
    except (ValueError, OSError) as e:
        raise BadInput(str(e).splitlines()[0]) from None
    engines = _engines_arg(args.engines or "all", [])
    for e in engines:                       # unknown integrator names are input errors, before any run
        if not e.startswith("reference"):
            _configs(e, args.integrator, args.dt)
    out = Path(args.out or f"results/{sc.name.split(':', 1)[1]}")
    command = "redham " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    summary = validate(sc, engines, [e for e in engines if e.startswith("reference")],
                       lambda e: _configs(e, args.integrator, args.dt), out, command, workers=args.workers,
                       fixed_base=args.base == "fixed")
    _print_summary(summary, out)
    print("verdicts:")
    for e, v in summary["verdicts"].items():
        print(f"  {e:<10} {v['verdict'].upper():<11} {v['line']}")
    bad = any(r["status"] == "failed" or r["within_budget"] is False for r in summary["runs"])
    bad = bad or any(v["verdict"] == "fail" for v in summary["verdicts"].values())
    return EXIT_OUT_OF_BUDGET if bad else EXIT_OK


def cmd_report(args) -> int:
    from reports.html import NotAResultFolder, render_report
    try:
        out = render_report(args.dir, args.output)
    except NotAResultFolder as e:
        raise BadInput(str(e)) from None
    print(f"wrote {out}")
    return EXIT_OK


def cmd_sweep(args) -> int:
    from .sweep import SweepInputError, sweep_command
    try:
        return sweep_command(args)
    except SweepInputError as e:
        raise BadInput(str(e)) from None


def cmd_compare(args) -> int:
    from .compare import CompareInputError, compare_command
    try:
        return compare_command(args)
    except CompareInputError as e:
        raise BadInput(str(e)) from None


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
    r.add_argument("--workers", type=int, default=2, help="engine worker processes (default 2)")
    r.add_argument("--control-dt", type=float, metavar="SECONDS",
                   help="controlled scenarios: the engines' control period (zero-order hold; default the "
                        "scenario's, 0.01 s); a multiple of --dt")
    r.add_argument("--convergence", action="store_true",
                   help="also run a step sweep per engine/integrator: convergence and speed_accuracy in summary.json")
    v = sub.add_parser("validate", help="validate a URDF robot on the engines against the reference")
    v.add_argument("robot")
    v.add_argument("--base", choices=["free", "fixed", "planar"], default="free")
    v.add_argument("--joint-positions", type=float, nargs="+")
    v.add_argument("--joint-rates", type=float, nargs="+")
    v.add_argument("--base-twist", type=float, nargs=6, metavar=("VX", "VY", "VZ", "WX", "WY", "WZ"))
    v.add_argument("--duration", type=float)
    v.add_argument("--gravity", type=float, nargs=3, metavar=("GX", "GY", "GZ"))
    v.add_argument("--engines")
    v.add_argument("--integrator")
    v.add_argument("--dt", type=float)
    v.add_argument("--out")
    v.add_argument("--workers", type=int, default=2)
    rep = sub.add_parser("report", help="render report.html from a result folder alone")
    rep.add_argument("dir", help="result folder (holds summary.json)")
    rep.add_argument("-o", "--output", help="output HTML file (default DIR/report.html)")
    sw = sub.add_parser("sweep", help="expand a declarative SWEEP.toml into runs; skip finished ones (docs/sweeps.md)")
    sw.add_argument("sweep", metavar="SWEEP.toml")
    sw.add_argument("--executor", choices=["local", "dask"],
                    help="local process pool (default), or a dask.distributed scheduler")
    sw.add_argument("--scheduler", metavar="ADDRESS",
                    help="dask scheduler address, e.g. tcp://host:8786 (implies --executor dask; "
                         "without it dask starts a LocalCluster)")
    sw.add_argument("--out", help="result folder (default results/sweep-<SWEEP stem>)")
    sw.add_argument("--workers", type=int, help="local worker processes / LocalCluster workers (default: CPU count)")
    sw.add_argument("--timeout", type=float, default=600.0,
                    help="per-run timeout in seconds of the local executor (default 600)")
    cp = sub.add_parser("compare", help="compare two result folders run by run; exit 1 on a regression")
    cp.add_argument("baseline", metavar="BASELINE_DIR")
    cp.add_argument("new", metavar="NEW_DIR")
    cp.add_argument("-o", "--output", help="HTML diff report (default NEW_DIR/diff.html)")
    cp.add_argument("--rtol", type=float, default=None,
                    help="relative worsening of a metric counted as a regression (default 0.1)")
    cp.add_argument("--atol", type=float, default=None,
                    help="absolute worsening below which a change is round-off (default 1e-12)")
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        from reduction.plugins import load_plugins
        try:
            load_plugins()
        except ValueError as e:
            raise BadInput(str(e)) from None
        return {"list": cmd_list, "run": cmd_run, "validate": cmd_validate, "report": cmd_report,
                "sweep": cmd_sweep, "compare": cmd_compare}[args.command](args)
    except BadInput as e:
        print(f"redham: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
