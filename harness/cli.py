"""The ``redham`` command line (docs/design.md contract): list, run, validate, report, sweep, compare."""
from __future__ import annotations

import argparse
import os
import shlex
import signal
import sys
from pathlib import Path

import numpy as np

from redham import api
from redham.engines.base import ENGINE_MODULES, EngineBroken, EngineUnavailable, get_engine, load_user_plugins
from redham.reduction.joints import JOINT_TYPES, joint_type
from redham.reduction.plugins import ENV_VAR as PLUGINS_ENV_VAR
from redham.scenarios import SCENARIOS, get_scenario
from redham.version import __version__

from . import results
from .budgets import BudgetFileMissing, load_budgets
from .compare import CompareInputError, compare_command
from .execute import ReferenceFailed
from . import inputs
from .inputs import BadInput
from .printing import conformance_lines, judgement_lines, run_lines
from .sweep import sweep_command

EXIT_OK, EXIT_OUT_OF_BUDGET, EXIT_BAD_INPUT = 0, 1, 2
SAMPLE_DT = inputs.SAMPLE_DT
DEFAULT_TIMEOUT_S = 600.0


def _command() -> str:
    return "redham " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def cmd_list(args) -> int:
    print("scenarios:")
    for name in sorted(SCENARIOS):
        try:
            print(f"  {name:<28} {get_scenario(name).description}")
        except ValueError as e:                 # a scenario whose data an absent engine ships
            print(f"  {name:<28} unavailable: {e}")
    print("engines:")
    print("  reference-reduced   reduced Hamiltonian equations (paper 001 Thm 5.4 / paper 002 Thm 1), DOP853 1e-12")
    print("  reference-full      Hamilton's equations in full order (paper 001 (2.8)), DOP853 rtol = atol = 1e-12")
    supports = {}
    for name in sorted(ENGINE_MODULES):
        try:
            ad = get_engine(name)
        except EngineUnavailable as e:
            print(f"  {name:<19} {'BROKEN (its runs fail)' if isinstance(e, EngineBroken) else 'unavailable'}: {e}")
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


def cmd_run(args) -> int:
    summary = api.run(args.scenario, engines="all" if args.engines is None else args.engines,
                      integrator=args.integrator, dt=args.dt, duration=args.duration, out=args.out,
                      force=args.force, workers=args.workers, control_dt=args.control_dt,
                      convergence=args.convergence, timeout=args.timeout, command=_command())
    _print_summary(summary, Path(summary["out"]))
    for line in judgement_lines(summary):
        print(line)
    return results.exit_status(summary)


def _print_summary(summary: dict, out: Path, conformance: bool = True) -> None:
    """The runs' table, the engines' conformance (``validate`` heads each verdict with it instead) and the
    files written."""
    print(f"{summary['scenario']}: mu (linear, angular) = "
          f"{np.array2string(np.asarray(summary['momentum']['mu']), precision=6)}; "
          f"isotropy dim {summary['momentum']['isotropy_dim']}")
    for line in run_lines(summary["runs"]) + (conformance_lines(summary.get("conformance") or []) if conformance
                                              else []):
        print(line)
    for r in summary["runs"]:
        if r.get("budget_note"):
            print(f"redham: warning: {r['id']}: {r['budget_note']}", file=sys.stderr)
    print(f"wrote {out}/summary.json, trajectories.parquet, timeseries.parquet" +
          (", report.html" if (out / "report.html").exists() else ""))


def cmd_validate(args) -> int:
    summary = api.validate(args.robot, base=args.base, joint_positions=args.joint_positions,
                           joint_rates=args.joint_rates, base_twist=args.base_twist,
                           duration=args.duration if args.duration is not None else 1.0, gravity=args.gravity,
                           engines="all" if args.engines is None else args.engines,
                           integrator=args.integrator, dt=args.dt, out=args.out,
                           force=args.force, workers=args.workers, timeout=args.timeout, command=_command(),
                           seed=args.seed, at_rest=args.at_rest, ignore_limits=args.ignore_limits,
                           options=api.ImportOptions(args.repair_inertia, args.mimic_independent, args.lenient_xml,
                                                     args.drop_equality))
    _print_summary(summary, Path(summary["out"]), conformance=False)
    b = summary.get("base")
    if b:
        print(f"base: {b['kind']} ({b['from']}: {b['how']}); gravity {' '.join(f'{g:g}' for g in b['gravity'])} "
              f"m/s^2 ({b['gravity_from']})")
    imported = summary.get("import") or {}
    for note in imported.get("notes", []):
        print(f"{imported['format']} import: {note}")
    st = summary["initial_state"]
    print(f"initial state: {st.get('how')}" + (f"; seed {st['seed']}" if st.get("seed") is not None else "")
          + f"; kinetic energy {st.get('kinetic_energy_J', float('nan')):.3g} J")
    for c in imported.get("changes", []):
        print(f"changed on import: {c}")
    fl = summary["reference_floor"]
    print(f"reference floor {fl['floor_m']:.2e} m; the reference moved {fl['motion_m']:.2e} m "
          f"(at least {fl['motion_min_m']:.2e} m needed)")
    print("verdicts:")
    for e, v in summary["verdicts"].items():
        print(f"  {e:<10} {v['verdict'].upper():<11} {v['line']}")
    for line in judgement_lines(summary):
        print(line)
    return results.exit_status(summary)


def cmd_report(args) -> int:
    print(f"wrote {api.report(args.dir, args.output)}")
    return EXIT_OK


def cmd_sweep(args) -> int:
    return sweep_command(args)


def cmd_compare(args) -> int:
    try:
        return compare_command(args)
    except CompareInputError as e:
        raise BadInput(str(e)) from None


_ENGINES_HELP = ("engines to run: a comma list of names (reference-reduced, reference-full, drake, pybullet, "
                 "mujoco, dart, or a registered plugin) or 'all' (default: all; `redham list` shows them). With "
                 "'all', an engine whose package is not installed is listed as unsupported and judged nowhere "
                 "(it does not change the exit status), except an optional one (mujoco-warp, `pip install "
                 "redham[warp]`), which 'all' leaves out; an installed engine whose adapter fails to load fails "
                 "its runs (exit 1)")
_INTEGRATOR_HELP = ("integrator(s): NAME[,NAME] for every engine that offers it, or ENGINE=NAME[,ENGINE=NAME] per "
                    "engine, e.g. mujoco=rk4,drake=rk3 (default: each engine's default configurations, shown by "
                    "`redham list`)")
_DT_HELP = (f"fixed engine step in seconds; it must divide the {SAMPLE_DT:g} s sample interval and the duration, "
            "checked before any run (default: each integrator's own default step, shown by `redham list`)")
_OUT_HELP = "result folder (default results/%s); a folder already holding results is refused without --force"
_FORCE_HELP = ("replace the results already in --out: only the files redham wrote there (its manifest lists "
               "them) are replaced or removed, once the command has ended (default off)")
_WORKERS_HELP = "worker processes; each run, the references included, is crash-isolated in one (default 2)"
_TIMEOUT_HELP = ("seconds one run (a reference or an engine run) may take before it is failed; it also bounds the "
                 "robot import and the loading of plugins, refused (exit 2) if they take longer (default 600)")


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (docs/design.md: unusable input, exit 2) with a pointer
    to ``--help``, not argparse's usage block; its sub-command parsers are of this class too."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"redham: {message.splitlines()[0]} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="redham", description=__doc__.splitlines()[0],
                epilog="Exit status: 0 everything judged held and something was judged (a budget, "
                       "a verdict or an engine's conformance), 1 a run outside its budget or "
                       "failed, a conformance or verdict failed, or nothing was judged, "
                       "2 unusable input (one line, no traceback).")
    p.add_argument("--version", action="version", version=f"redham {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sub.add_parser("list", help="scenarios, engines (and why one is unavailable), integrators, joint types")
    r = sub.add_parser("run", help="run a scenario on engines and write a result folder with report.html")
    r.add_argument("scenario", help="a scenario name (`redham list` shows them), e.g. spacecraft6dof")
    r.add_argument("--engines", help=_ENGINES_HELP)
    r.add_argument("--integrator", help=_INTEGRATOR_HELP)
    r.add_argument("--dt", type=float, metavar="SECONDS", help=_DT_HELP)
    r.add_argument("--duration", type=float, metavar="SECONDS",
                   help="simulated time in seconds (default: the scenario's, `redham list`)")
    r.add_argument("--out", metavar="DIR", help=_OUT_HELP % "SCENARIO")
    r.add_argument("--force", action="store_true", help=_FORCE_HELP)
    r.add_argument("--workers", type=int, default=2, help=_WORKERS_HELP)
    r.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, metavar="SECONDS", help=_TIMEOUT_HELP)
    r.add_argument("--control-dt", type=float, metavar="SECONDS",
                   help="controlled scenarios only: the engines' control period in seconds (zero-order hold; "
                        "default the scenario's, 0.01 s); a multiple of --dt")
    r.add_argument("--convergence", action="store_true",
                   help="also run a step sweep per engine and integrator: convergence and speed-accuracy "
                        "sections in summary.json and the report (default off; minutes per engine)")
    v = sub.add_parser("validate", help="validate a robot (URDF, MJCF or SDF) on the engines against the reference")
    v.add_argument("robot", help="the robot's URDF, MJCF (MuJoCo) or SDF file; the format is read from the "
                                 "root element, else the extension")
    v.add_argument("--base", choices=["free", "fixed", "planar"],
                   help="free: the root on a free joint, zero gravity unless --gravity; planar: the root moves in "
                        "the world XY plane; fixed: the root welded to the world; fixed and planar bases take the "
                        "file's gravity (URDF states none: 0 0 -9.81). It replaces a file's free joint (stated), "
                        "never a weld or joints that hold the robot (hinges or slides to the world): those stand, "
                        "and the printed base line says so (default: the file's base where it states one, a root "
                        "welded to the world, e.g. by a 'world' link, fixed, a free joint in the file free at the "
                        "file's pose; else free)")
    v.add_argument("--joint-positions", type=float, nargs="+", metavar="Q",
                   help="initial joint coordinates (rad or m), one per coordinate of each movable joint in the "
                        "file's joint order and coordinates (MJCF: MuJoCo's qpos, ref included) (default all 0 when a "
                        "state is given, else the default excitation)")
    v.add_argument("--joint-rates", type=float, nargs="+", metavar="QDOT",
                   help="initial joint rates (rad/s or m/s), in the same order (default all 0 when a state is "
                        "given, else the default excitation, see --seed)")
    v.add_argument("--base-twist", type=float, nargs=6, metavar=("VX", "VY", "VZ", "WX", "WY", "WZ"),
                   help="initial body twist of the base link, linear (m/s) then angular (rad/s), in the base "
                        "link frame (default 0)")
    v.add_argument("--seed", type=int, metavar="N",
                   help="seed of the default excitation, the state drawn when no --joint-positions, --joint-rates "
                        "or --base-twist is given: joint positions uniform in +-0.5 rad / +-0.05 m (kept 10%% "
                        "of the range off the file's limits), every rate a random sign times 0.5-1 rad/s or "
                        "0.05-0.1 m/s, so every "
                        "body moves (default 0)")
    v.add_argument("--at-rest", action="store_true",
                   help="start from rest instead of the default excitation; a state in which nothing can move "
                        "(at rest in zero gravity) is refused (exit 2) (default off: the default excitation)")
    v.add_argument("--repair-inertia", action="store_true",
                   help="where a body (the links merged by fixed joints) is not physical: replace a link inertia "
                        "that violates the triangle inequality by at most 5%% by the nearest valid one (principal "
                        "axes kept) and drop a massless link's inertia, stating each change; larger violations "
                        "stay refused (default off: refused, naming this option)")
    v.add_argument("--mimic-independent", action="store_true",
                   help="treat <mimic> joints as independent joints (each its own d.o.f.; the coupling is not "
                        "simulated nor checked), stating each; default: refused")
    v.add_argument("--drop-equality", action="store_true",
                   help="MJCF: drop the equality constraints, stating each (the coupling is then neither simulated "
                        "nor checked); default: refused")
    v.add_argument("--ignore-limits", action="store_true",
                   help="let the default excitation leave the file's joint limits; default: its rates are halved "
                        "(at most 3 times), then the duration cut, until every joint stays inside its limits over "
                        "the duration (limits never enter the dynamics), stating what was done")
    v.add_argument("--lenient-xml", action="store_true",
                   help="read a file with whitespace before its XML declaration or NUL bytes after the document "
                        "(as PyBullet does), stating what was removed; default: refused, saying what to fix")
    v.add_argument("--duration", type=float, metavar="SECONDS", help="simulated time in seconds (default 1)")
    v.add_argument("--gravity", type=float, nargs=3, metavar=("GX", "GY", "GZ"),
                   help="gravity in m/s^2, world frame (default: 0 0 0 on a free base, whatever the file says; "
                        "else the file's, 0 0 -9.81 for URDF)")
    v.add_argument("--engines", help=_ENGINES_HELP)
    v.add_argument("--integrator", help=_INTEGRATOR_HELP)
    v.add_argument("--dt", type=float, metavar="SECONDS",
                   help=_DT_HELP + "; fixed-step integrators also run at dt/2 and dt/4, which must divide both too")
    v.add_argument("--out", metavar="DIR", help=_OUT_HELP % "ROBOT")
    v.add_argument("--force", action="store_true", help=_FORCE_HELP)
    v.add_argument("--workers", type=int, default=2, help=_WORKERS_HELP)
    v.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, metavar="SECONDS", help=_TIMEOUT_HELP)
    rep = sub.add_parser("report", help="render report.html from a result folder alone")
    rep.add_argument("dir", help="result folder (holds summary.json)")
    rep.add_argument("-o", "--output", metavar="FILE", help="output HTML file (default DIR/report.html)")
    sw = sub.add_parser("sweep", help="expand a declarative SWEEP.toml into runs; skip finished ones (docs/sweeps.md)")
    sw.add_argument("sweep", metavar="SWEEP.toml")
    sw.add_argument("--executor", choices=["local", "dask"],
                    help="local process pool (default), or a dask.distributed scheduler")
    sw.add_argument("--scheduler", metavar="ADDRESS",
                    help="dask scheduler address, e.g. tcp://host:8786 (implies --executor dask; "
                         "without it dask starts a LocalCluster)")
    sw.add_argument("--out", metavar="DIR",
                    help="result folder (default results/sweep-<SWEEP stem>); an existing sweep folder is resumed")
    sw.add_argument("--workers", type=int, help="local worker processes / LocalCluster workers (default: CPU count)")
    sw.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, metavar="SECONDS",
                    help="per-run timeout in seconds of the local executor (default 600)")
    cp = sub.add_parser("compare", help="compare two result folders run by run; exit 1 on a regression")
    cp.add_argument("baseline", metavar="BASELINE_DIR")
    cp.add_argument("new", metavar="NEW_DIR")
    cp.add_argument("-o", "--output", metavar="FILE", help="HTML diff report (default NEW_DIR/diff.html)")
    cp.add_argument("--rtol", type=float, default=None,
                    help="relative worsening of a metric counted as a regression (default: the run's budget's "
                         "width, 1e-6 for a fixed-step run, 1.0 for an error-controlled one; 1e-6 without a budget)")
    cp.add_argument("--atol", type=float, default=None,
                    help="absolute worsening below which a change is round-off (default: the run's budget's, "
                         "from the reference's floor; 1e-12 without a budget)")
    return p


class Terminated(KeyboardInterrupt):
    """SIGTERM, turned into an interrupt so that the run's folder is kept and its workers stopped."""


def _terminate(signum, frame):
    raise Terminated()


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return _dispatch(args)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _dispatch(args) -> int:
    try:
        timeout = getattr(args, "timeout", None)        # the commands without --timeout: its default bounds it
        limit = inputs.number("--timeout", timeout, lo=1.0, hi=inputs.MAX_TIMEOUT_S) if timeout is not None \
            else DEFAULT_TIMEOUT_S
        try:
            with inputs.bounded(limit, f"loading the plugins ({PLUGINS_ENV_VAR})",
                                "--timeout" if timeout is not None else "the default --timeout"):
                load_user_plugins()
        except ValueError as e:
            raise BadInput(str(e)) from None
        try:
            load_budgets()                 # a broken install is said before any work, in one line
        except BudgetFileMissing as e:
            raise BadInput(str(e)) from None
        return {"list": cmd_list, "run": cmd_run, "validate": cmd_validate, "report": cmd_report,
                "sweep": cmd_sweep, "compare": cmd_compare}[args.command](args)
    except BadInput as e:
        print(f"redham: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ReferenceFailed as e:
        print(f"redham: {e}", file=sys.stderr)
        return EXIT_OUT_OF_BUDGET
    except KeyboardInterrupt as e:
        name = "SIGTERM" if isinstance(e, Terminated) else "SIGINT"
        kept = getattr(e, "result_folder", None)     # set by harness.folders.new_results when it swapped one in
        print(f"redham: interrupted ({name}); " + (f"{kept} keeps the runs that finished and lists the missing "
              f"ones (complete: false)" if kept else "no run had finished, so no result was written"),
              file=sys.stderr)
        return 143 if isinstance(e, Terminated) else 130
    except BrokenPipeError:            # `redham list | head -1`: the reader left; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OUT_OF_BUDGET


if __name__ == "__main__":
    sys.exit(main())
