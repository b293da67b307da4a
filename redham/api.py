"""redham's Python API: load a robot, get a scenario, run, validate, report, compare.

The command line (:mod:`redham.harness.cli`) is a thin layer over these
functions: every check of the input happens here, before any work starts, and
raises :class:`~redham.harness.inputs.BadInput` (a ``ValueError``) with a
one-line message.  ``docs/api.md`` has a worked example.
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

from redham.harness import folders, inputs
from redham.harness.compare import CompareInputError, compare as _compare
from redham.harness.execute import execute
from redham.harness.inputs import BadInput, engine_configs, parse_engines, parse_integrator_option
from redham.harness.validate import nothing_moves, plan_for, validate as _validate
from redham.reduction.symmetry import check_gravity_invariant, first_joint_algebra
from redham.reports.html import PLOTLY_ASSET, NotAResultFolder, render_report
from redham.scenarios import SCENARIOS, Scenario, get_scenario as _get_scenario
from redham.scenarios.tracking import tracking_setup
from redham.scenarios.robot_files import ImportOptions, load_robot_file, robot_file_scenario


def _is_main_guard(stmt: ast.stmt) -> bool:
    """``if __name__ == "__main__":`` (either operand order)."""
    if not isinstance(stmt, ast.If) or not isinstance(stmt.test, ast.Compare) or len(stmt.test.ops) != 1:
        return False
    sides = [stmt.test.left, *stmt.test.comparators]
    return isinstance(stmt.test.ops[0], ast.Eq) and {getattr(x, "id", getattr(x, "value", None)) for x in sides} \
        == {"__name__", "__main__"}


def _outside_main_guard(what: str) -> None:
    """Refuse, in one line, a call that would start workers from a script's top level outside the main guard.

    The workers are spawned (:mod:`redham.harness.parallel`) and Python's spawn imports the main script again
    in each (``multiprocessing.spawn``; a ``-m`` package's ``__main__``, ``-c`` and interactive sessions are
    not re-imported), so an unguarded call would run again in every worker and fail there."""
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    path = spec.origin if spec is not None else getattr(main, "__file__", None)
    if main is None or not path or not str(path).endswith(".py") or (spec is not None and
                                                                      spec.name.endswith("__main__")):
        return
    frame = sys._getframe(1)
    while frame is not None and not (frame.f_globals is vars(main) and frame.f_code.co_name == "<module>"):
        frame = frame.f_back
    if frame is None:
        return
    try:
        tree = ast.parse(Path(path).read_text(encoding="utf-8"))
    except (OSError, SyntaxError, UnicodeError):
        return
    line = frame.f_lineno
    stmt = next((st for st in tree.body if st.lineno <= line <= (st.end_lineno or st.lineno)), None)
    if stmt is not None and not _is_main_guard(stmt):
        raise BadInput(f"redham.{what} is called at the top level of {Path(path).name}:{line}; redham's worker "
                       f"processes are spawned and import the script again, so put the calls under "
                       f"`if __name__ == \"__main__\":` (docs/api.md)")


def list_scenarios() -> list[str]:
    """The names of the registered scenarios (``redham list`` prints them with their descriptions)."""
    return sorted(SCENARIOS)


def get_scenario(name: str) -> Scenario:
    """A registered scenario by name (any case): model, initial state, duration, momentum."""
    if not isinstance(name, str):
        raise BadInput(f"a scenario is a name (a string, `redham list` shows them) or a Scenario, got {name!r}")
    try:
        return _get_scenario(name)
    except ValueError as e:
        raise BadInput(str(e)) from None


def _robot_file(path) -> Path:
    """The robot file, refused before anything opens it unless it is a regular file (inputs.regular_file)."""
    try:
        return inputs.regular_file(path, "robot file")
    except BadInput as e:
        raise BadInput(f"{e}; give a URDF, MJCF or SDF file") from None


def _import_options(base, gravity) -> tuple[str, object]:
    """The base and gravity of an import, checked as the command line checks them."""
    return None if base is None else inputs.choice("--base", base, ("free", "fixed", "planar")), \
        inputs.vector("--gravity", gravity, 3, bound=inputs.MAX_GRAVITY)


def _options(options) -> ImportOptions:
    """The import options, each an on/off flag (checked as the command line's)."""
    if options is None:
        return ImportOptions()
    if not isinstance(options, ImportOptions):
        raise BadInput(f"options must be a redham.ImportOptions, got {type(options).__name__}")
    for name, v in vars(options).items():
        inputs.flag(f"--{name.replace('_', '-')}", v)
    return options


def load_robot(path, base: str | None = None, gravity=None, options: ImportOptions | None = None):
    """The reference :class:`~redham.reduction.model.MultibodyModel` of a URDF, MJCF or SDF file
    (the format by content and extension, ``redham.scenarios.robot_files``).

    ``base`` None takes the file's base (a root welded to the world or a free joint in the file), else
    ``free``; ``free`` (a free joint at the root, zero gravity unless ``gravity``), ``planar`` (moves in the
    world XY plane) or ``fixed`` (welded) replace it (``redham validate --help``).  ``options``: the
    import options for vendor files (:class:`ImportOptions`, the command line's).
    """
    path = _robot_file(path)
    base, gravity = _import_options(base, gravity)
    try:
        return load_robot_file(path, base=base, gravity=gravity, options=_options(options)).model
    except (ValueError, OSError) as e:
        raise BadInput(str(e).splitlines()[0]) from None


def robot_scenario(path, base: str | None = None, joint_positions=None, joint_rates=None, base_twist=None,
                   duration: float = 1.0, gravity=None, seed: int | None = None, at_rest: bool = False,
                   options: ImportOptions | None = None, ignore_limits: bool = False) -> Scenario:
    """A scenario of a robot file with the ``redham validate`` initial-state convention
    (``docs/design.md``): joint values in the file's joint order and coordinates, the base twist in the base
    frame; with none given, the default excitation drawn with ``seed`` (default 0) and kept inside the file's
    joint limits over ``duration`` (unless ``ignore_limits``), or rest (``at_rest``).  ``options`` are the
    import options (:class:`ImportOptions`); ``params["changes"]`` lists what they did, ``params["base"]``
    the base and its gravity with their sources."""
    path = _robot_file(path)
    base, gravity = _import_options(base, gravity)
    seed = inputs.seed(seed)
    duration = inputs.number("--duration", duration, positive=True)
    flags = {k: inputs.flag(f"--{k.replace('_', '-')}", v) for k, v in
             (("at_rest", at_rest), ("ignore_limits", ignore_limits))}
    options = _options(options)
    try:
        return robot_file_scenario(path, base=base, joint_positions=inputs.vector("--joint-positions", joint_positions),
                                   joint_rates=inputs.vector("--joint-rates", joint_rates),
                                   base_twist=inputs.vector("--base-twist", base_twist, 6), duration=duration,
                                   gravity=gravity, seed=seed, at_rest=flags["at_rest"], options=options,
                                   ignore_limits=flags["ignore_limits"])
    except (ValueError, OSError) as e:
        raise BadInput(str(e).splitlines()[0]) from None


def plan(engines="all", integrator=None, dt: float | None = None) -> tuple[list[str], list]:
    """(references, [(engine, (integrator, dt))]) for the engines named (a comma list, a list or ``all``).

    ``integrator`` is None (each engine's defaults), a name or list of names,
    a dict engine -> name(s), or the command line's ``mujoco=rk4,drake=rk3``;
    ``dt`` replaces every configuration's step.
    """
    if dt is not None:
        inputs.number("--dt", dt, lo=inputs.MIN_STEP_S, hi=inputs.SAMPLE_DT)
    references, names, configs = _configurations(engines, integrator, dt)
    return references, [(e, c) for e in names for c in configs[e]]


def _configurations(engines, integrator, dt: float | None) -> tuple[list[str], list[str], dict[str, list]]:
    """(references, engines, engine -> [(integrator, dt)]): the one reading of the engine and integrator
    choices for run and validate (the forms of :func:`plan`)."""
    references, names = parse_engines(engines)
    spec = parse_integrator_option(integrator) if isinstance(integrator, str) else integrator
    if isinstance(spec, dict):
        spec = {e: [v] if isinstance(v, str) else v for e, v in spec.items()}
    configs = engine_configs(names, spec, [dt] if dt is not None else None)
    return references, names, {e: c[2] for e, c in configs.items()}


def _command(command) -> str | None:
    """The command line a summary records: a string, or None for the API call's own description."""
    if command is not None and not isinstance(command, str):
        raise BadInput(f"command must be a string (the command line the summary records), got {command!r}")
    return command


def _scenario(scenario) -> Scenario:
    return scenario if isinstance(scenario, Scenario) else get_scenario(scenario)


def run(scenario, engines="all", integrator=None, dt: float | None = None, duration: float | None = None,
        out=None, force: bool = False, workers: int = 2, control_dt: float | None = None,
        convergence: bool = False, report: bool = True, timeout: float = 600.0, command: str | None = None) -> dict:
    """Run a scenario (a name or a :class:`Scenario`) in the references and the engines; returns
    the summary written to ``out/summary.json`` (default ``results/<scenario>``), plus ``out``, the folder.

    Every input is checked before any work (:mod:`redham.harness.inputs`); a non-empty result
    folder is refused unless ``force``.
    """
    _outside_main_guard("run")
    sc = _scenario(scenario)
    force = inputs.flag("--force", force)
    command = _command(command)
    for name, v in (("--convergence", convergence), ("report", report)):
        inputs.flag(name, v)
    out = None if out is None else inputs.usable_path(out, "--out")
    T = sc.duration if duration is None else inputs.number("--duration", duration, positive=True)
    if dt is not None:
        inputs.number("--dt", dt, lo=inputs.MIN_STEP_S, hi=sc.sample_dt)
    n_workers = inputs.workers(workers)
    timeout = inputs.number("--timeout", timeout, lo=1.0, hi=inputs.MAX_TIMEOUT_S)
    if control_dt is not None:
        if sc.tracking is None:
            raise BadInput(f"--control-dt applies to controlled scenarios only (their names end in -tracking); "
                           f"{sc.name!r} has no controller")
        inputs.number("--control-dt", control_dt, lo=inputs.MIN_STEP_S, hi=T)
    references, runs = plan(engines, integrator, dt)
    steps = sorted({d for _, (_, d) in runs})
    inputs.check_steps(steps, sc.sample_dt, T)
    if sc.tracking is not None:
        period = control_dt if control_dt is not None else tracking_setup(sc).control_dt
        for d in steps:
            if not inputs.divides(d, period):
                raise BadInput(f"the control period {period:g} s is not a whole number of steps of {d:g} s")
    out = Path(out if out is not None else Path("results") / sc.name.replace(":", "-"))
    with _result_folder(out, force, "run", report) as stage:
        summary = execute(sc, references, runs, stage, command or f"redham.run({sc.name!r})", duration=T,
                          workers=n_workers, convergence=convergence, control_dt=control_dt, render=report,
                          timeout=timeout)
    return {**summary, "out": str(out)}


def _result_folder(out: Path, force: bool, kind: str, report: bool = True):
    """The staging folder the results are written into, swapped into ``out`` at the end
    (:func:`redham.harness.folders.new_results`)."""
    return folders.new_results(out, force, kind, (*folders.RESULT_FILES, PLOTLY_ASSET) if report
                               else folders.DATA_FILES, render_report if report else None)


def validate(robot, base: str | None = None, joint_positions=None, joint_rates=None, base_twist=None,
             duration: float = 1.0, gravity=None, engines="all", integrator=None, dt: float | None = None,
             out=None, force: bool = False, workers: int = 2, timeout: float = 600.0,
             command: str | None = None, seed: int | None = None, at_rest: bool = False,
             options: ImportOptions | None = None, ignore_limits: bool = False) -> dict:
    """Validate a robot file on the engines against the reference; returns the summary with its
    ``verdicts`` (one per engine), also written to ``out`` (default ``results/<robot stem>``).

    Fixed-step integrators run at ``dt``, ``dt / 2`` and ``dt / 4`` (the limit test): each must divide
    the 0.01 s sample interval and the duration.  Without a given state the robot starts from the default
    excitation (``seed``), kept inside the file's joint limits (the duration may be cut, which the summary's
    ``initial_state`` says); a state in which nothing can move (``at_rest`` in zero gravity) is refused.
    ``base``, ``options`` and ``ignore_limits`` are those of :func:`robot_scenario`.  reference-reduced runs
    wherever the first-joint symmetry holds, whatever base stated the system.
    """
    _outside_main_guard("validate")
    T = inputs.number("--duration", duration, positive=True)
    inputs.check_steps([], inputs.SAMPLE_DT, T)    # the sample count, before the limits check runs the excitation
    if dt is not None:
        inputs.number("--dt", dt, lo=4 * inputs.MIN_STEP_S, hi=inputs.SAMPLE_DT)      # run down to dt / 4
    n_workers = inputs.workers(workers)
    timeout = inputs.number("--timeout", timeout, lo=1.0, hi=inputs.MAX_TIMEOUT_S)
    force = inputs.flag("--force", force)
    command = _command(command)
    out = None if out is None else inputs.usable_path(out, "--out")
    with inputs.bounded(timeout, f"the import of {robot}"):
        sc = robot_scenario(robot, base=base, joint_positions=joint_positions, joint_rates=joint_rates,
                            base_twist=base_twist, duration=T, gravity=gravity, seed=seed, at_rest=at_rest,
                            options=options, ignore_limits=ignore_limits)
    still = nothing_moves(sc)
    if still:
        raise BadInput(still)
    references, names, configs = _configurations(engines, integrator, dt)
    if references == ["reference-reduced"] and not names:
        why = _no_reduction(sc.model)
        if why:
            raise BadInput(f"--engines reference-reduced: {why}, so there is no reduced reference; name "
                           f"reference-full or an engine")
    planned = plan_for(names, configs.__getitem__)
    steps = sorted({d for e in names for _, d in configs[e]})
    halved = [d for d in steps if any(abs(h - d / 2) <= 1e-15 for _, (_, h) in planned)]
    inputs.check_steps(steps, sc.sample_dt, sc.duration, halves=halved)
    out = Path(out if out is not None else Path("results") / sc.name.split(":", 1)[1])
    with _result_folder(out, force, "validate") as stage:
        summary = _validate(sc, [*references, *names], references, configs.__getitem__, stage,
                            command or f"redham.validate({str(robot)!r})", workers=n_workers, timeout=timeout)
    return {**summary, "out": str(out)}


def _no_reduction(model) -> str | None:
    """Why the first joint is no symmetry of the model (paper 001 §4: a subgroup, gravity-invariant), or None."""
    try:
        check_gravity_invariant(model, first_joint_algebra(model))
    except ValueError as e:
        return str(e)
    return None


def report(result_dir, out=None) -> Path:
    """Render ``report.html`` (or ``out``) from a result folder alone; returns the written path."""
    result_dir = inputs.existing_folder(result_dir, "result folder")
    try:
        return render_report(result_dir, None if out is None else inputs.as_path(out, "-o"))
    except NotAResultFolder as e:
        raise BadInput(str(e)) from None


def compare(baseline_dir, new_dir, rtol: float | None = None, atol: float | None = None):
    """Compare two result folders run by run: a :class:`~redham.harness.compare.Comparison` whose
    ``regressions`` list what got worse (``write_diff`` renders it)."""
    baseline_dir, new_dir = (inputs.existing_folder(d, "result folder") for d in (baseline_dir, new_dir))
    try:
        return _compare(baseline_dir, new_dir, rtol=rtol, atol=atol)
    except CompareInputError as e:
        raise BadInput(str(e)) from None
