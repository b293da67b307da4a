"""``redham sweep``: a declarative TOML sweep expanded into runs keyed by content, on a local pool or Dask.

The pieces: :mod:`redham.harness.sweep_plan` reads the sweep file (its schema is that module's
docstring) into a :class:`Plan` of runs, each keyed by content (:func:`run_key`);
:mod:`redham.harness.sweep_store` keeps the runs in the result folder;
:mod:`redham.harness.sweep_exec` holds the tasks that run in workers and the two executors.  This
module runs a plan into a folder (:func:`run_sweep`, :class:`SweepRun`), rebuilds its summary and
is the ``redham sweep`` command; it re-exports the names of the other three that callers use.

A controlled scenario (``Scenario.tracking``, :mod:`redham.scenarios.tracking`) runs closed-loop as
``redham run`` does (:mod:`redham.harness.closed_loop`): its references are the reduced and full closed
loops, each engine run is :func:`redham.harness.closed_loop.closed_loop_run` at the setup's default
control period, and every run of it is measured with
:func:`redham.harness.closed_loop.controlled_metrics` (energy drift null, the tracking metrics added).
Its keys hold that control period, and it refuses seeds > 0 (:mod:`redham.harness.sweep_plan`).

The result folder::

    DIR/runs/<key>.json            one per run, written last: the run's summary entry (its commit mark)
    DIR/runs/<key>.traj.parquet    its trajectory, written before the json (runs with status ok)
    DIR/runs/<key>.ts.parquet      its time series
    DIR/summary.json, trajectories.parquet, timeseries.parquet, report.html
                                   rebuilt from runs/ for the runs of this sweep, in sweep order
    DIR/.redham-manifest.json      kind "sweep" (run and validate refuse the folder, and a sweep
                                   refuses theirs: :mod:`redham.harness.folders`)

Each file is written atomically (:mod:`redham.harness.results`), so a run is either
whole or absent, and several processes (pool workers, Dask workers reporting
to one client, several clients sharing a folder) can add runs to one folder
without losing any.  A rerun of the sweep skips every run whose json is
there; an interrupted sweep therefore resumes.  The package version does
not change with every edit, so each run also records the fingerprint of the
source that made it (:func:`source_fingerprint`), and a sweep says how many
of the runs it skipped were made by other source than the current one (use
a fresh folder, or bump the version, to redo them).  The summary takes each
run's metrics from its json and its budget and verdict from the budgets of
the day (committed data that may change after a run was cached).  Reference runs (both
references of a scenario instance run as one task) are cached the same way,
keyed with the redham version as their engine version.

What is kept: a run that ended ``ok``, ``unsupported``, or ``failed`` inside
the engine (an exception, a non-finite state: a result of that
configuration).  What the next sweep retries: a failure of the execution
machinery (a worker that died or timed out, a lost Dask worker, a worker whose
engine or redham version differs from the client's).  Such a run is in the
summary as ``failed`` with that reason until a sweep completes it.

Executors (:mod:`redham.harness.sweep_exec`): ``local``, the crash-isolated pool, or ``dask``.
Results come back to the client, which computes the metrics from the stored reference trajectory
and writes every file, so workers need no shared filesystem and both executors give the same
numbers.
"""
from __future__ import annotations

import hashlib
import os
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from redham.reports.html import render_report
from redham.scenarios.tracking import tracking_setup

from . import inputs, results
from .folders import sweep_folder
from .closed_loop import control_summary, controlled_metrics
from .metrics import METRICS
from .printing import judgement_lines, run_lines
from .runner import RunOutput, initial_state, model_summary, run_metrics, summary_document, summary_entry
from .sweep_exec import LostTask, dask_executor, engine_task, local_executor, references_task
from .sweep_plan import (DEFAULT_PERTURBATION, REFERENCE_INTEGRATOR, SCHEMA, Case, Plan, RunSpec, SweepInputError,
                         content_hash, control_period, is_controlled, key_fields, load_sweep, model_description,
                         run_key, source_fingerprint)
from .sweep_store import RunStore, failed_run, run_record

__all__ = ["DEFAULT_PERTURBATION", "REFERENCE_INTEGRATOR", "SCHEMA", "TIMING_KEYS", "Case", "Plan", "RunSpec",
           "RunStore", "SweepInputError", "SweepResult", "SweepRun", "content_hash", "control_period",
           "engine_task", "key_fields", "load_sweep", "model_description", "references_task", "run_key",
           "run_sweep", "source_fingerprint", "sweep_command"]

TIMING_KEYS = tuple(k for k, m in METRICS.items() if m.timing)
_RETRIED = " (not kept: the next sweep retries it)"


# --------------------------------------------------------------------------- the sweep

@dataclass
class SweepResult:
    summary: dict
    out: Path
    executed: int                 # tasks run by this invocation (one task makes both references of a case)
    skipped: int                  # runs found finished in the folder
    stale: int                    # ... of which made by other source than the current (source_fingerprint)
    exit_code: int = 0
    plan: Plan | None = field(default=None, repr=False)


@dataclass
class _Task:
    """One task of an invocation: both references of a case, or one engine run."""

    call: tuple                   # (function, args), run in a worker
    label: str
    key: str
    priority: int
    target: Case | RunSpec


class SweepRun:
    """One invocation of a sweep into its result folder, and what it has learnt so far.

    The executors report each task when it ends, in any order.  An engine run is measured against
    its case's truth, so a result that comes back before its case's references is held until they
    are stored, or lost (then the run is stored as lost too: nothing to measure it against).
    """

    def __init__(self, plan: Plan, out: Path, executor: str, command: str | None):
        self.plan, self.out, self.executor, self.command = plan, out, executor, command
        self.store = RunStore(out)
        self.truths: dict[str, tuple[RunOutput, dict]] = {}      # case label -> (truth, scales)
        self.held: dict[str, list[tuple[RunSpec, object]]] = {}  # case label -> engine results waiting
        self.lost_refs: dict[str, str] = {}                      # case label -> why its references are missing
        self.source = source_fingerprint()
        self.tasks: list[_Task] = []
        self.skipped = self.stale = 0
        self._summary_at = 0.0

    def measure(self, case: Case, run: RunOutput, truth: RunOutput, scales: dict) -> dict:
        """run_metrics, or for a controlled scenario controlled_metrics (pops the run's tracking metrics)."""
        return (controlled_metrics if is_controlled(case.scenario) else run_metrics)(run, truth, scales)

    def load_truth(self, case: Case) -> bool:
        """Read the truth of ``case`` from its stored references; False if they are not both final."""
        red, full = self.plan.references(case)
        rr, rf = self.store.load(red.key), self.store.load(full.key)
        if rr is None or rf is None or not rf.get("final"):
            return False
        spec = red if rr["entry"]["status"] == "ok" else full
        t, com, quat = self.store.trajectory(spec.key, case.scenario.model.N)
        self.truths[case.label] = (RunOutput(spec.label, spec.engine, self.plan.redham_version, REFERENCE_INTEGRATOR,
                                             None, t=t, com=com, quat=quat), rf["case_info"]["scales"])
        return True

    def _not_kept(self, spec: RunSpec, res) -> str | None:
        """Why an engine result must be retried by the next sweep, or None to keep it."""
        rv = self.plan.redham_version
        if spec.case.label in self.lost_refs:
            return f"no reference to measure it against: {self.lost_refs[spec.case.label]}"
        if isinstance(res, LostTask):
            return res.reason
        if res["redham_version"] != rv:
            return f"the worker runs redham {res['redham_version']}, the client {rv}"
        if res["run"].engine_version != spec.engine_version:
            return f"the worker's {spec.engine} is {res['run'].engine_version}, the client's {spec.engine_version}"
        return None

    def finish_engine(self, spec: RunSpec, res) -> None:
        """Store one engine run's result (or its loss), measured against its case's truth if ok."""
        why = self._not_kept(spec, res)
        run, final = (res["run"], True) if why is None else (failed_run(spec, why + _RETRIED), False)
        metrics = {}
        if run.status == "ok":
            truth, scales = self.truths[spec.case.label]
            metrics = self.measure(spec.case, run, truth, scales)
        source = None if isinstance(res, LostTask) else res["redham_source"]
        self.store.write_run(spec, run, metrics, final, self.plan.redham_version, {"redham_source": source})

    def finish_references(self, case: Case, res) -> None:
        """Store both references of ``case`` (or their loss), then the engine runs held for them."""
        red, full = self.plan.references(case)
        rv = self.plan.redham_version
        if isinstance(res, LostTask):
            self.lost_refs[case.label] = res.reason
            for spec in (red, full):
                self.store.write_run(spec, failed_run(spec, res.reason + _RETRIED), {}, False, rv)
        else:
            runs = {"reference-reduced": res["reduced"], "reference-full": res["full"]}
            truth = runs["reference-reduced"] if runs["reference-reduced"].status == "ok" else runs["reference-full"]
            info = {"case_info": {
                "model": model_summary(case.scenario.model), "initial_state": initial_state(case.scenario),
                "momentum": {"mu": res["mu"], "isotropy_dim": res["isotropy_dim"], "truth": truth.engine},
                "scales": res["scales"]}, "redham_source": res["redham_source"]}
            if is_controlled(case.scenario):
                info["case_info"]["control"] = control_summary(tracking_setup(case.scenario))
            # reference-full last: its json completes the pair (load_truth needs both)
            for spec in (red, full):
                run = runs[spec.engine]
                self.store.write_run(spec, run, self.measure(case, run, truth, res["scales"]), True, rv, info)
            self.load_truth(case)
        for spec, res_e in self.held.pop(case.label, []):
            self.finish_engine(spec, res_e)

    def _skip(self, *specs: RunSpec) -> None:
        self.skipped += len(specs)
        self.stale += sum(self.store.load(s.key).get("redham_source") != self.source for s in specs)

    def _pending(self) -> list[_Task]:
        """The tasks left to do; the runs found finished count as skipped."""
        tasks = []
        for case in self.plan.cases:
            red, full = self.plan.references(case)
            if self.store.done(red.key) and self.store.done(full.key) and self.load_truth(case):
                self._skip(red, full)
            else:          # scheduled first (Dask): every engine run of the case waits for them
                tasks.append(_Task((references_task, (case.scenario, case.duration, case.fixed_base)),
                                   f"{case.label}/references", f"{red.key}-refs", 10, case))
        for spec in self.plan.runs:
            if spec.reference:
                continue
            if self.store.done(spec.key):
                self._skip(spec)
                continue
            tasks.append(_Task((engine_task, (spec.case.scenario, spec.engine, spec.engine_module, spec.integrator,
                                              spec.dt, spec.case.duration)), spec.label, spec.key, 0, spec))
        return tasks

    def on_done(self, k: int, res) -> None:
        """The executors' callback: the result of ``self.tasks[k]`` (a :class:`LostTask` if lost)."""
        target = self.tasks[k].target
        refs = isinstance(target, Case)
        try:
            if refs:
                self.finish_references(target, res)
            elif target.case.label in self.truths or target.case.label in self.lost_refs:
                self.finish_engine(target, res)
            else:
                self.held.setdefault(target.case.label, []).append((target, res))
        except Exception as e:   # noqa: BLE001 - a harness bug on one result must not end a long sweep
            msg = str(e).splitlines()[0] if str(e) else ""
            why = LostTask(f"harness error on its result: {type(e).__name__}: {msg}")
            if refs:
                self.finish_references(target, why)
            else:
                self.finish_engine(target, why)
        if time.monotonic() - self._summary_at > 2.0:      # a summary in progress, at most every 2 s
            self.write_summary(final=False)
            self._summary_at = time.monotonic()

    def run(self, scheduler: str | None, workers: int, timeout: float, progress: bool) -> dict:
        """Run what is left of the plan on the executor; return the final summary."""
        self.tasks = self._pending()
        if self.tasks:         # (files create their folders: an unreachable scheduler leaves no empty one)
            calls = [t.call for t in self.tasks]
            labels, keys = [t.label for t in self.tasks], [t.key for t in self.tasks]
            if self.executor == "local":
                local_executor(calls, labels, keys, self.on_done, workers, timeout, progress)
            else:
                dask_executor(calls, labels, keys, self.on_done, scheduler, workers, progress,
                              [t.priority for t in self.tasks])
        for label, pending in list(self.held.items()):     # references never came back (should not happen)
            self.lost_refs[label] = "its references did not finish"
            for spec, res in pending:
                self.finish_engine(spec, res)
        return self.write_summary(final=True)

    def write_summary(self, final: bool) -> dict:
        """summary.json from runs/ for this sweep's runs (and, when final, the aggregated parquet files)."""
        plan, store = self.plan, self.store
        entries, cases, ok_keys = [], [], []
        for case in plan.cases:
            red, full = plan.references(case)
            rf = store.load(full.key)
            info = rf.get("case_info", {}) if rf else {}
            cases.append({"case": case.label, "scenario": case.scenario.name, "seed": case.seed,
                          "duration": case.duration, "sample_dt": case.scenario.sample_dt,
                          "model_hash": case.model_hash, **info})
        for spec in plan.runs:
            rec = store.load(spec.key)
            if rec is None:
                if not final:
                    continue
                r = failed_run(spec, "no result: the sweep ended before this run finished")
                entries.append(run_record(spec, r, {}, False, plan.redham_version)["entry"])
                continue
            entries.append(_rebudget(spec, rec["entry"]))
            if rec["entry"]["status"] == "ok":
                ok_keys.append(spec.key)
        scen = sorted({c.scenario.name for c in plan.cases})
        sections = {"redham_source": source_fingerprint(),
                    "sweep": {"name": plan.name, "file": str(plan.path),
                              "sha256": hashlib.sha256(plan.text.encode()).hexdigest(), "executor": self.executor}}
        if len(cases) == 1:        # the report header of a single-scenario result
            sections.update(duration=cases[0]["duration"], sample_dt=cases[0]["sample_dt"],
                            **{k: cases[0][k] for k in ("model", "initial_state", "momentum", "scales", "control")
                               if k in cases[0]})
        summary = summary_document(
            scen[0] if len(scen) == 1 else f"sweep:{plan.name}", self.command or f"redham sweep {plan.path}",
            f"sweep {plan.name}: {len(plan.cases)} scenario instance(s), {len(plan.runs)} run(s)", entries,
            [s.label for s in plan.runs],
            list(dict.fromkeys(s.engine for s in plan.runs if not s.engine.startswith("reference"))),
            missing=[s.label for s in plan.runs if not store.done(s.key)],
            **sections, cases=cases)
        if final:
            traj = [pd.read_parquet(store.traj_path(k)) for k in ok_keys]
            ts = [pd.read_parquet(store.ts_path(k)) for k in ok_keys]
            if traj:
                results.write_parquet(self.out / "trajectories.parquet", pd.concat(traj, ignore_index=True))
                results.write_parquet(self.out / "timeseries.parquet", pd.concat(ts, ignore_index=True))
        results.write_json(self.out / "summary.json", summary)
        return summary


def _rebudget(spec: RunSpec, stored: dict) -> dict:
    """A stored entry in the current summary_entry form, budget and verdict from the budgets of now
    (a budget is committed data that may change after the run was cached; the metrics do not)."""
    run = RunOutput(stored["id"], stored["engine"], stored["engine_version"], stored["integrator"], stored["dt"],
                    status=stored["status"], reason=stored["reason"])
    fresh = summary_entry(spec.case.scenario, run, stored["metrics"], spec.case.duration)
    return {**stored, **fresh, "metrics": stored["metrics"]}


def run_sweep(path, out, executor: str = "local", scheduler: str | None = None, workers: int | None = None,
              timeout: float = 600.0, command: str | None = None, progress: bool = True,
              render: bool = True) -> SweepResult:
    """Run every unfinished run of the sweep file ``path`` into the folder ``out``; rebuild its summary."""
    plan = load_sweep(path, timeout)
    if executor not in ("local", "dask"):
        raise SweepInputError(f"unknown executor {executor!r}; use local or dask")
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise SweepInputError(f"--workers must be at least 1, got {workers}")
    # after the file is read: a refused sweep leaves no folder, nor does one that stores no run
    with sweep_folder(out) as out:
        sweep = SweepRun(plan, out, executor, command)
        summary = sweep.run(scheduler, workers, timeout, progress)
        if render:
            render_report(out)
    return SweepResult(summary, out, len(sweep.tasks), sweep.skipped, sweep.stale,
                       results.exit_status(summary, unjudged_fails=False), plan)


# --------------------------------------------------------------------------- command line

def sweep_command(args) -> int:
    """``redham sweep`` (redham.harness.cli): run, print one line per run, return the docs/design.md exit status."""
    executor = args.executor or ("dask" if args.scheduler else "local")
    if executor == "local" and args.scheduler:
        raise SweepInputError("--scheduler needs --executor dask")
    if args.workers is not None:
        inputs.workers(args.workers)
    inputs.number("--timeout", args.timeout, lo=1.0, hi=inputs.MAX_TIMEOUT_S)
    out = Path(args.out or f"results/sweep-{Path(args.sweep).stem}")
    command = "redham " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    t0 = time.monotonic()
    res = run_sweep(args.sweep, out, executor=executor, scheduler=args.scheduler, workers=args.workers,
                    timeout=args.timeout, command=command)
    s = res.summary
    print(f"sweep {s['sweep']['name']}: {len(s['runs'])} run(s) in {len(s['cases'])} scenario instance(s); "
          f"{res.executed} task(s) executed, {res.skipped} run(s) already in {out}/runs "
          f"({time.monotonic() - t0:.1f} s, executor {executor})")
    if res.stale:
        print(f"  note: {res.stale} of the runs already there were made by other redham source than the "
              f"current {s['redham_source']}; a fresh --out redoes them")
    for line in run_lines(s["runs"], id_width=52, reasons="failed"):
        print(line)
    written = [f for f in ("summary.json", "trajectories.parquet", "timeseries.parquet", "report.html")
               if (out / f).exists()]
    print(f"wrote {out}/{', '.join(written)}")
    for line in judgement_lines(s, unjudged_fails=False):
        print(line)
    return res.exit_code
