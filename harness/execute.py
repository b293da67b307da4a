"""A whole scenario: its references, every planned engine run in worker processes, the result folder.

:func:`execute` is the path of ``redham run`` and ``redham validate``.  An
uncontrolled scenario runs ``reference-full`` (001 (2.8), or 002 (3.14) with
constraints) and ``reference-reduced`` (001 Thm 5.4 / 002 Thm 2) in this
process, checks each engine's dynamics against the reference at random states
(:mod:`redham.harness.conformance`, summary.json ``conformance``) and runs
each engine open-loop (:func:`redham.harness.runner.engine_run`);
a controlled one (002 Thm 3) runs the closed loops of
:mod:`redham.harness.closed_loop`.  Each finished run's tables are written
once; the folder's files are joined from them at the end, its runs in plan
order (references first, then the plan), or on an interrupt, which leaves
what finished and says what is missing (``complete``, ``missing_runs``).
"""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

from redham.reports.html import render_report
from redham.scenarios import Scenario
from redham.scenarios.tracking import tracking_setup

from .conformance import conformance_run
from .closed_loop import closed_loop_run, control_summary, controlled_metrics, reference_closed_loop
from .convergence import result_sections, system_size
from .folders import signals_held
from .parallel import TaskFailure, run_tasks, shared_workers
from .runner import (RunOutput, engine_run, fixed_base_reduced, initial_state, model_summary, run_id, run_metrics,
                     run_reference_full, run_reference_reduced, scenario_scales, summary_document, summary_entry,
                     drop_run_tables, write_result_folder, write_run_tables)

REFERENCE_ORDER = ("reference-reduced", "reference-full")


class ResultFolder:
    """The runs of one result folder in plan order.

    :meth:`put` records a finished run and writes its two tables once, into ``out/.parts``
    (:func:`redham.harness.runner.write_run_tables`); :meth:`write` joins them into the folder's
    files with summary.json, at the end or on an interrupt, so the work per run does not grow with
    the number of runs.  ``out`` is the staging folder of :func:`redham.harness.folders.new_results`
    when the command line or the API runs it.
    """

    def __init__(self, out, sc: Scenario, command: str, expected: list[str], engines: list[str], sections: dict,
                 metrics_of):
        self.out, self.sc, self.command, self.expected, self.engines = Path(out), sc, command, expected, engines
        self.sections, self.metrics_of, self.duration = sections, metrics_of, sections["duration"]
        self.done: dict[str, tuple[RunOutput, dict]] = {}

    def put(self, run: RunOutput) -> None:
        """Record a finished run: its tables written and its entry kept as one step, SIGINT and SIGTERM held
        meanwhile, so an interrupt finds every recorded run with its tables and no table without its run."""
        entry = summary_entry(self.sc, run, self.metrics_of(run), self.duration)
        with signals_held():
            write_run_tables(self.out, self.expected.index(run.id), run, self.sc)
            self.done[run.id] = (run, entry)

    def write(self) -> dict:
        order = [k for k in self.expected if k in self.done]
        summary = summary_document(self.sc.name, self.command, self.sc.description,
                                   [self.done[k][1] for k in order], self.expected, self.engines, **self.sections)
        return write_result_folder(self.out, summary, [self.expected.index(k) for k in order], self.sc)

    @contextmanager
    def kept_on_interrupt(self, render: bool):
        """On Ctrl-C or SIGTERM (KeyboardInterrupt): the folder as it stands, ``complete: false`` with
        the missing runs, and its report (``render``), then the interrupt goes on.  Nothing is written
        when no run had finished."""
        try:
            yield
        except KeyboardInterrupt:
            with signals_held():
                if self.done:
                    self.write()
                    if render:
                        render_report(self.out)
            raise

    def run_plan(self, plan, tasks, workers: int, timeout: float) -> None:
        """Each planned engine task in a worker process; a crash or hang fails only its own run."""
        labels = [run_id(e, i, dt) for e, (i, dt) in plan]

        def on_done(k: int, res) -> None:
            if isinstance(res, TaskFailure):
                e, (i, dt) = plan[k]
                res = RunOutput(labels[k], e, "unknown", i, dt, status="failed", reason=res.reason)
            self.put(res)

        if tasks:
            run_tasks(tasks, workers=workers, on_done=on_done, labels=labels, timeout=timeout)


class ReferenceFailed(RuntimeError):
    """reference-full did not finish: there is nothing to measure the engines against."""


def reference_task(sc: Scenario, T: float, kind: str, fixed_base: bool = False):
    """One reference of a scenario, in a worker (under the engines' timeout, with their progress):
    ``full`` -> (run, scales, momentum at t = 0); ``reduced`` -> (run, isotropy dimension)."""
    if sc.tracking is not None:
        run, _, tr = reference_closed_loop(sc, T, kind)
        if kind == "full":
            return run, scenario_scales(sc, tr), tr.momentum[0]
        setup = tracking_setup(sc)
        return run, int(setup.plant.sys.iso.shape[1]) if setup.plant.kind == "holonomic" else None
    if kind == "full":
        run, tr = run_reference_full(sc, T)
        return run, scenario_scales(sc, tr), tr.momentum[0]
    if fixed_base:
        return fixed_base_reduced(), None
    run, _, system = run_reference_reduced(sc, T)
    return run, int(system.iso.shape[1]) if hasattr(system, "iso") else None


def _references(sc: Scenario, T: float, fixed_base: bool, workers: int, timeout: float):
    """Both references side by side in worker processes: (reduced, full, scales, mu, isotropy dim)."""
    res = run_tasks([(reference_task, (sc, T, "reduced", fixed_base)), (reference_task, (sc, T, "full"))],
                    workers=min(2, workers), timeout=timeout, labels=list(REFERENCE_ORDER))
    red, full = res
    if isinstance(full, TaskFailure):
        raise ReferenceFailed(f"reference-full failed ({full.reason}); there is nothing to measure the engines "
                              f"against")
    if isinstance(red, TaskFailure):
        red = (RunOutput("reference-reduced", "reference-reduced", full[0].engine_version, "dop853", None,
                         status="failed", reason=red.reason), None)
    return red[0], full[0], full[1], full[2], red[1]


def _engines(plan) -> list[str]:
    return list(dict.fromkeys(e for e, _ in plan))


def conformance_tasks(model, plan) -> tuple[list[str], list[tuple]]:
    """The planned engines and one :func:`~redham.harness.conformance.conformance_run` task per engine,
    over the configurations the plan runs it with (its step probe covers each fixed-step integrator)."""
    engines = _engines(plan)
    return engines, [(conformance_run, (model, e, [c for f, c in plan if f == e])) for e in engines]


def conformance_results(engines: list[str], res: list) -> list[dict]:
    """The conformance of each engine, a worker that died or hung being that engine's failed conformance."""
    return [c if not isinstance(c, TaskFailure) else
            {"engine": e, "status": "failed", "reason": f"conformance: {c.reason}", "passed": False, "checks": {},
             "accel_power_rel": None, "step_power_rel": None, "states": 0, "notes": []}
            for e, c in zip(engines, res)]


def _conformance(sc: Scenario, plan, workers: int, timeout: float) -> list[dict]:
    """summary.json's ``conformance``: every planned engine's, in worker processes."""
    engines, tasks = conformance_tasks(sc.model, plan)
    if not tasks:
        return []
    return conformance_results(engines, run_tasks(tasks, workers=workers, timeout=timeout,
                                                  labels=[f"{e} conformance" for e in engines]))


def _kept(references: list[str], runs) -> list[RunOutput]:
    """The reference runs a folder shows: those named, or both when none is."""
    return [r for name, r in zip(REFERENCE_ORDER, runs) if name in references or not references]


@shared_workers()
def execute(sc: Scenario, references: list[str], plan: list[tuple[str, tuple[str, float]]], out, command: str,
            duration: float | None = None, workers: int = 2, render: bool = True, fixed_base: bool = False,
            convergence: bool = False, control_dt: float | None = None, timeout: float = 600.0,
            conformance: list[dict] | None = None) -> dict:
    """Run the references and every planned engine configuration; write the result folder as runs finish.

    Returns the summary (also written to ``out/summary.json``).  ``convergence`` adds a
    convergence study of every planned (engine, integrator) and the ``convergence`` and
    ``speed_accuracy`` sections (:mod:`redham.harness.convergence`).  A controlled scenario runs
    closed loops, the engines' at ``control_dt`` (default: the scenario's control period).  Every
    run, the references included, runs in a worker under ``timeout`` seconds.  ``conformance``, when
    given, is the engines' conformance already measured (validate measures it beside its floor).
    """
    T = sc.duration if duration is None else duration
    if sc.tracking is not None:
        return _execute_controlled(sc, references, plan, out, command, T, workers, render, control_dt, timeout,
                                   conformance)
    if control_dt is not None:
        raise ValueError(f"scenario {sc.name!r} is not controlled: a control period does not apply")
    reduced, full, scales, mu, iso = _references(sc, T, fixed_base, workers, timeout)
    truth = reduced if reduced.status == "ok" else full
    refs = _kept(references, (reduced, full))
    sections = {"duration": T, "sample_dt": sc.sample_dt, "model": model_summary(sc.model),
                "initial_state": initial_state(sc),
                "momentum": {"mu": mu, "truth": truth.engine, "isotropy_dim": iso}, "scales": scales,
                "conformance": conformance if conformance is not None else _conformance(sc, plan, workers, timeout)}
    folder = ResultFolder(out, sc, command, [r.id for r in refs] + [run_id(e, i, dt) for e, (i, dt) in plan],
                          _engines(plan), sections, lambda r: run_metrics(r, truth, scales))
    with folder.kept_on_interrupt(render):
        for r in refs:
            folder.put(r)
        folder.run_plan(plan, [(engine_run, (sc, e, i, dt, T)) for e, (i, dt) in plan], workers, timeout)
        if convergence and plan:
            sections.update(result_sections(sc, sorted({(e, i) for e, (i, _) in plan}), T, truth, full, scales,
                                            system_size(sc, full, scales), workers=workers))
    return _finish(folder, render)


def _execute_controlled(sc: Scenario, references: list[str], plan, out, command: str, T: float, workers: int,
                        render: bool, control_dt: float | None, timeout: float, conformance: list[dict] | None) -> dict:
    """:func:`execute` for a controlled scenario: closed-loop references and engine loops."""
    reduced, full, scales, mu, iso = _references(sc, T, False, workers, timeout)
    refs = _kept(references, (reduced, full))
    sections = {"duration": T, "sample_dt": sc.sample_dt, "model": model_summary(sc.model),
                "initial_state": initial_state(sc),
                "momentum": {"mu": mu, "truth": reduced.engine, "isotropy_dim": iso},
                "control": control_summary(tracking_setup(sc), control_dt), "scales": scales,
                "conformance": conformance if conformance is not None else _conformance(sc, plan, workers, timeout)}
    folder = ResultFolder(out, sc, command, [r.id for r in refs] + [run_id(e, i, dt) for e, (i, dt) in plan],
                          _engines(plan), sections, lambda r: controlled_metrics(r, reduced, scales))
    with folder.kept_on_interrupt(render):
        for r in refs:
            folder.put(r)
        folder.run_plan(plan, [(closed_loop_run, (sc, e, i, dt, T, control_dt)) for e, (i, dt) in plan], workers,
                        timeout)
    return _finish(folder, render)


def _finish(folder: ResultFolder, render: bool) -> dict:
    """The last write of a result folder, then its report.html (``render``); returns the summary."""
    with folder.kept_on_interrupt(render):
        summary = folder.write()
        if render:
            render_report(folder.out)
    drop_run_tables(folder.out)
    return summary
