"""``redham sweep``: a declarative TOML sweep expanded into runs keyed by content, on a local pool or Dask.

The sweep file (read with :mod:`tomllib`; docs/sweeps.md has a full example)::

    name = "nightly"                       # optional; default the file's stem
    scenarios = ["spacecraft6dof"]         # registered scenarios (redham list)
    engines = ["pybullet", "mujoco"]       # or "all"; the two references always run
    integrators = ["euler", "rk4"]         # optional; each engine runs those it offers.  Or a table
                                           #   {mujoco = ["rk4"], pybullet = "default"}; omitted: defaults
    steps = [1e-3, 5e-4]                   # optional; omitted: each integrator's default step
    durations = [0.2]                      # optional; omitted: each scenario's own duration
    seeds = [0, 1, 2]                      # optional; 0 is the scenario's own initial state, n > 0 adds
    perturbation = 0.05                    #   perturbation * N(0, 1) (numpy default_rng(n)) to every q0, v0

    [[urdf]]                               # URDF robots, the redham validate initial-state convention
    path = "robots/arm.urdf"               # relative to the sweep file
    base = "free"                          # free | fixed | planar
    joint_positions = [0.1, -0.2]          # optional: joint_rates, base_twist, gravity, duration, name

Every run is identified by a content hash (:func:`run_key`) of the scenario
name, the model (:func:`model_description`), the initial state, the sample
interval, the engine and its version, the integrator, the step, the
duration and the redham version.  Floats enter the hash at 12 significant
digits with |x| < 1e-13 taken as 0, so round-off in how a model was built
(say, an eigendecomposition on another machine) does not change a key.  The
*match key* is the same hash without the two versions; ``redham compare``
lines runs up by it, so an engine upgrade meets its own baseline.

A controlled scenario (``Scenario.tracking``, :mod:`redham.scenarios.tracking`) runs closed-loop as
``redham run`` does (:mod:`redham.harness.closed_loop`): its references are the reduced and full closed
loops, each engine run is :func:`redham.harness.closed_loop.closed_loop_run` at the setup's default
control period, and every run of it is measured with
:func:`redham.harness.closed_loop.controlled_metrics` (energy drift null, the tracking metrics added).
The keys of its runs also hold that control period (``control_dt``); an uncontrolled scenario's
keys have no such field.  Seeds > 0 are refused for it: the controller is designed at the
scenario's momentum and desired trajectory, which a velocity perturbation would change.

The result folder::

    DIR/runs/<key>.json            one per run, written last: the run's summary entry (its commit mark)
    DIR/runs/<key>.traj.parquet    its trajectory, written before the json (runs with status ok)
    DIR/runs/<key>.ts.parquet      its time series
    DIR/summary.json, trajectories.parquet, timeseries.parquet, report.html
                                   rebuilt from runs/ for the runs of this sweep, in sweep order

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

Executors: ``local`` is :func:`redham.harness.parallel.run_tasks` (crash isolation,
a per-run timeout); ``dask`` submits the same task functions to a
``dask.distributed`` scheduler (or a LocalCluster it starts).  Results come
back to the client, which computes the metrics and writes every file, so
workers need no shared filesystem.  Metrics are computed on the client from
the stored reference trajectory either way, so both executors give the same
numbers.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import shlex
import sys
import time
import tomllib
import uuid
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

# `import redham.x`, not `from redham import x`: redham's __getattr__ answers the name `scenarios` by
# importing redham.api, which imports this module through harness.compare (a cycle in a fresh worker).
import redham.engines
import redham.reduction
import redham.scenarios
from redham.engines.base import ENGINE_MODULES, register_engine
from redham.reports.html import render_report
from redham.scenarios import Scenario, get_scenario
from redham.scenarios.tracking import tracking_setup
from redham.scenarios.urdf_robot import urdf_scenario

from . import results
from .closed_loop import closed_loop_run, control_summary, controlled_metrics, reference_closed_loop
from .inputs import BadInput, engine_configs, parse_engines
from .metrics import METRICS
from .parallel import TaskFailure, _Progress, run_tasks
from .printing import run_lines
from .runner import (RunOutput, _timeseries, engine_run, fixed_base_reduced, initial_state, model_summary,
                     redham_version, run_id, run_metrics, run_reference_full, run_reference_reduced, scenario_scales,
                     summary_document, summary_entry)

SCHEMA = 1
TIMING_KEYS = tuple(k for k, m in METRICS.items() if m.timing)
DEFAULT_PERTURBATION = 0.05
REFERENCE_INTEGRATOR = "dop853"
_SIG_DIGITS = 12
_ZERO = 1e-13
_TOP_KEYS = {"name", "scenarios", "urdf", "engines", "integrators", "steps", "durations", "seeds", "perturbation"}
_URDF_KEYS = {"path", "name", "base", "joint_positions", "joint_rates", "base_twist", "gravity", "duration"}


class SweepInputError(BadInput):
    """A sweep file or option that cannot be used; ``str(e)`` is one line (``redham sweep`` exits 2)."""


# --------------------------------------------------------------------------- content hashes

def _canon(x):
    """JSON-ready form with floats as fixed-precision strings (see the module docstring)."""
    if isinstance(x, dict):
        return {str(k): _canon(v) for k, v in sorted(x.items(), key=lambda kv: str(kv[0]))}
    if isinstance(x, (list, tuple)):
        return [_canon(v) for v in x]
    if isinstance(x, np.ndarray):
        return _canon(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        if not math.isfinite(v):
            return repr(v)
        return "0" if abs(v) < _ZERO else format(v, f".{_SIG_DIGITS}g")
    if x is None or isinstance(x, str):
        return x
    return repr(x)


def content_hash(obj) -> str:
    """SHA-256 (first 24 hex digits) of the canonical JSON of ``obj``."""
    text = json.dumps(_canon(obj), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def model_description(model) -> dict:
    """Everything of a MultibodyModel that its dynamics depend on, plus its body and joint names."""
    return {
        "gravity": model.gravity,
        "bodies": [{"name": b.name, "mass": b.mass, "inertia": np.asarray(b.inertia, float),
                    "com_pose": np.asarray(b.com_pose, float),
                    "link_pose": None if b.link_pose is None else np.asarray(b.link_pose, float)}
                   for b in model.bodies],
        "joints": [{"name": j.name, "type": j.type.name, "factors": [f.name for f in j.type.factors],
                    "basis": j.type.basis, "params": j.type.params, "parent": int(j.parent),
                    "child": int(j.child), "pose": np.asarray(j.pose, float)} for j in model.joints],
    }


def _controlled(sc: Scenario) -> bool:
    """A controlled scenario (paper 002 Thm 3): runs closed-loop (:mod:`redham.harness.closed_loop`)."""
    return sc.tracking is not None


def control_period(sc: Scenario) -> float:
    """The control period a sweep's closed loops of ``sc`` run at: the setup's default."""
    return float(tracking_setup(sc).control_dt)


def key_fields(sc: Scenario, duration: float, engine: str, integrator: str | None, dt: float | None,
               model_hash: str | None = None) -> dict:
    """The version-free identity of a run: what ``redham compare`` matches on.

    A controlled scenario's runs also carry the control period (``control_dt``); an uncontrolled
    scenario's fields have no such entry, so its keys are those of before closed loops were swept.
    """
    f = {"schema": SCHEMA, "scenario": sc.name,
         "model": model_hash or content_hash(model_description(sc.model)),
         "q0": np.asarray(sc.q0, float), "v0": np.asarray(sc.v0, float), "sample_dt": sc.sample_dt,
         "engine": engine, "integrator": integrator, "dt": dt, "duration": duration}
    if _controlled(sc):
        f["control_dt"] = control_period(sc)
    return f


def source_fingerprint() -> str:
    """redham's version plus a hash of the source that results depend on: every file of reduction/,
    engines/ and scenarios/, and harness/runner.py, metrics.py (the metrics) and closed_loop.py
    (the closed loops and metrics of controlled scenarios).

    Provenance, not part of the key: a key with it would make every edit anywhere in those
    folders redo a whole sweep, and race with edits made while a sweep runs.
    """
    h = hashlib.sha256()
    for root in (Path(redham.reduction.__file__).parent, Path(redham.engines.__file__).parent,
                 Path(redham.scenarios.__file__).parent):
        for f in sorted(root.rglob("*")):
            if f.is_file() and "__pycache__" not in f.parts and f.suffix != ".pyc":
                h.update(f"{root.name}/{f.relative_to(root).as_posix()}".encode() + b"\0" + f.read_bytes())
    for name in ("runner.py", "metrics.py", "closed_loop.py"):
        h.update(f"harness/{name}".encode() + b"\0" + Path(__file__).with_name(name).read_bytes())
    return f"{redham_version()}+src.{h.hexdigest()[:12]}"


def run_key(fields: dict, engine_version: str, redham_version: str) -> tuple[str, str]:
    """(key, match_key): the content hash with and without the engine and redham versions."""
    return (content_hash({**fields, "engine_version": engine_version, "redham_version": redham_version}),
            content_hash(fields))


# --------------------------------------------------------------------------- the plan

@dataclass
class Case:
    """One scenario instance: a model, an initial state (seed) and a duration."""

    label: str
    scenario: Scenario
    seed: int
    duration: float
    fixed_base: bool
    model_hash: str


@dataclass
class RunSpec:
    """One run of the plan; for ``reference-full`` and ``reference-reduced`` one task makes both."""

    case: Case
    engine: str
    engine_version: str
    engine_module: str | None
    integrator: str | None
    dt: float | None
    key: str
    match_key: str
    label: str

    @property
    def reference(self) -> bool:
        return self.engine.startswith("reference")


@dataclass
class Plan:
    name: str
    path: Path
    text: str
    cases: list[Case]
    runs: list[RunSpec]                 # per case: reference-reduced, reference-full, then the engine runs
    redham_version: str

    def references(self, case: Case) -> tuple[RunSpec, RunSpec]:
        red, full = (r for r in self.runs if r.case is case and r.reference)
        return red, full


def _numbers(d: dict, key: str, default, positive: bool = True, integer: bool = False) -> list | None:
    if key not in d:
        return default
    v = d[key]
    items = v if isinstance(v, list) else [v]
    kind = "integers" if integer else "numbers"
    ok = all(isinstance(x, int) and not isinstance(x, bool) if integer else
             isinstance(x, (int, float)) and not isinstance(x, bool) for x in items)
    if not ok or not items:
        raise SweepInputError(f"`{key}` must be a non-empty list of {kind}, got {v!r}")
    for x in items:
        if integer and x < 0:
            raise SweepInputError(f"`{key}` must be non-negative, got {x}")
        if not integer and (not math.isfinite(x) or (positive and x <= 0)):
            raise SweepInputError(f"`{key}` must be positive and finite, got {x}")
    out = [int(x) if integer else float(x) for x in items]
    return list(dict.fromkeys(out))


def _vector(t: dict, key: str, where: str):
    if key not in t:
        return None
    v = t[key]
    if not isinstance(v, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        raise SweepInputError(f"{where}: `{key}` must be a list of numbers, got {v!r}")
    return [float(x) for x in v]


def _seeded(sc: Scenario, seed: int, amplitude: float) -> Scenario:
    if seed == 0:
        return sc
    if _controlled(sc):
        raise SweepInputError(f"seeds > 0 perturb the initial velocity, which would change the momentum of the "
                              f"controlled scenario {sc.name!r} (its controller is designed at the scenario's "
                              f"momentum and desired trajectory); use seeds = [0] for it")
    if sc.constraints is not None:
        raise SweepInputError(f"seeds > 0 perturb the initial velocity, which would violate the constraints of "
                              f"scenario {sc.name!r}; use seeds = [0] for it")
    rng = np.random.default_rng(seed)
    q0 = np.asarray(sc.q0, float) + amplitude * rng.standard_normal(sc.model.D)
    v0 = np.asarray(sc.v0, float) + amplitude * rng.standard_normal(sc.model.D)
    try:
        sc.model.check_chart(q0)
    except ValueError as e:
        raise SweepInputError(f"seed {seed} puts scenario {sc.name!r} on a chart singularity: "
                              f"{str(e).splitlines()[0]}") from None
    return replace(sc, q0=q0, v0=v0, params={**sc.params, "seed": seed, "perturbation": amplitude})


def _sources(doc: dict, base_dir: Path) -> list[tuple[str, Scenario, bool, float | None]]:
    """(label stem, scenario, fixed base?, the source's own duration or None) per scenario and URDF."""
    out = []
    names = doc.get("scenarios", [])
    if isinstance(names, str):
        names = [names]
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise SweepInputError(f"`scenarios` must be a list of scenario names, got {names!r}")
    for n in names:
        try:
            sc = get_scenario(n)
        except ValueError as e:
            raise SweepInputError(str(e)) from None
        out.append((sc.name, sc, False, None))
    urdfs = doc.get("urdf", [])
    if isinstance(urdfs, dict):
        urdfs = [urdfs]
    if not isinstance(urdfs, list) or not all(isinstance(u, dict) for u in urdfs):
        raise SweepInputError("`urdf` must be an array of tables ([[urdf]] with a `path`)")
    for k, u in enumerate(urdfs):
        where = f"urdf #{k + 1}"
        unknown = set(u) - _URDF_KEYS
        if unknown:
            raise SweepInputError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}; "
                                  f"known: {', '.join(sorted(_URDF_KEYS))}")
        if not isinstance(u.get("path"), str):
            raise SweepInputError(f"{where}: needs `path`, the URDF file (relative to the sweep file)")
        path = (base_dir / u["path"]).resolve() if not Path(u["path"]).is_absolute() else Path(u["path"])
        base = u.get("base", "free")
        if base not in ("free", "fixed", "planar"):
            raise SweepInputError(f"{where}: `base` must be free, fixed or planar, got {base!r}")
        own = _numbers(u, "duration", None)
        try:
            sc = urdf_scenario(path, base=base, joint_positions=_vector(u, "joint_positions", where),
                               joint_rates=_vector(u, "joint_rates", where),
                               base_twist=_vector(u, "base_twist", where),
                               duration=own[0] if own else 1.0, gravity=_vector(u, "gravity", where))
        except (ValueError, OSError) as e:
            raise SweepInputError(f"{where} ({u['path']}): {str(e).splitlines()[0]}") from None
        label = u.get("name", sc.name)
        if not isinstance(label, str) or not label or "/" in label:
            raise SweepInputError(f"{where}: `name` must be a non-empty string without '/', got {label!r}")
        out.append((label, sc, base == "fixed", sc.duration))
    if not out:
        raise SweepInputError("the sweep names no `scenarios` and no [[urdf]]: nothing to run")
    return out


def _engines(doc: dict) -> list[str]:
    v = doc.get("engines", "all")
    return parse_engines([v] if isinstance(v, str) else v, "`engines`")[1]


def _configs(engines: list[str], doc: dict, steps: list[float] | None) -> dict[str, tuple[str, str | None, list]]:
    """engine -> (version, module, [(integrator, dt)]); an unavailable engine keeps its runs (unsupported)."""
    return engine_configs(engines, doc.get("integrators"), steps, where="`integrators`")


def load_sweep(path) -> Plan:
    """Read and expand a sweep file; :class:`SweepInputError` with one line for anything unusable."""
    p = Path(path)
    if not p.is_file():
        raise SweepInputError(f"{p}: no such file" if not p.exists() else f"{p} is not a file")
    try:
        text = p.read_text()
        doc = tomllib.loads(text)
    except (OSError, UnicodeDecodeError) as e:
        raise SweepInputError(f"{p}: unreadable: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise SweepInputError(f"{p}: not valid TOML: {str(e).splitlines()[0]}") from None
    unknown = set(doc) - _TOP_KEYS
    if unknown:
        raise SweepInputError(f"{p}: unknown key(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(_TOP_KEYS))}")
    name = doc.get("name", p.stem)
    if not isinstance(name, str) or not name:
        raise SweepInputError(f"`name` must be a non-empty string, got {name!r}")
    try:
        sources = _sources(doc, p.parent)
        engines = _engines(doc)
        steps = _numbers(doc, "steps", None)
        durations = _numbers(doc, "durations", None)
        seeds = _numbers(doc, "seeds", [0], integer=True)
        amp = _numbers(doc, "perturbation", [DEFAULT_PERTURBATION], positive=False)
        if len(amp) != 1 or amp[0] < 0:
            raise SweepInputError(f"`perturbation` must be one non-negative number, got {doc['perturbation']!r}")
        configs = _configs(engines, doc, steps)
    except SweepInputError as e:
        raise SweepInputError(f"{p}: {e}") from None
    rv = redham_version()
    cases, runs, labels = [], [], {}
    for stem, sc0, fixed, own in sources:
        for T in (durations or [own or sc0.duration]):
            for seed in seeds:
                try:
                    sc = _seeded(sc0, seed, amp[0])
                except SweepInputError as e:
                    raise SweepInputError(f"{p}: {e}") from None
                label = f"{stem}{f'~s{seed}' if seed else ''}@{T:g}s"
                mh = content_hash(model_description(sc.model))
                case = Case(label, sc, seed, T, fixed, mh)
                ref_fields = key_fields(sc, T, "reference-reduced", REFERENCE_INTEGRATOR, None, mh)
                ident = content_hash(ref_fields)
                if label in labels:
                    if labels[label] == ident:
                        continue        # the same scenario instance listed twice
                    raise SweepInputError(f"{p}: two different scenario instances are both labelled {label!r}; "
                                          "give the [[urdf]] entries distinct `name`s")
                labels[label] = ident
                cases.append(case)
                for ref in ("reference-reduced", "reference-full"):
                    f = key_fields(sc, T, ref, REFERENCE_INTEGRATOR, None, mh)
                    k, mk = run_key(f, rv, rv)
                    runs.append(RunSpec(case, ref, rv, None, REFERENCE_INTEGRATOR, None, k, mk, f"{label}/{ref}"))
                for e, (version, module, cfg) in configs.items():
                    for integ, dt in cfg:
                        n = round(sc.sample_dt / dt)
                        if n < 1 or abs(n * dt - sc.sample_dt) > 1e-9 * sc.sample_dt:
                            raise SweepInputError(f"{p}: step {dt:g} s ({e} {integ}) does not divide the sample "
                                                  f"interval {sc.sample_dt:g} s of {label}")
                        f = key_fields(sc, T, e, integ, dt, mh)
                        k, mk = run_key(f, version, rv)
                        runs.append(RunSpec(case, e, version, module, integ, dt, k, mk,
                                            f"{label}/{run_id(e, integ, dt)}"))
    return Plan(name, p, text, cases, runs, rv)


# --------------------------------------------------------------------------- tasks (run in workers)

def references_task(sc: Scenario, duration: float, fixed_base: bool) -> dict:
    """Both references of one scenario instance, the docs/design.md scales and the momentum at t = 0
    (for a controlled scenario the reduced and full closed loops, as ``redham run``)."""
    if _controlled(sc):
        setup = tracking_setup(sc)
        full, _, tr_full = reference_closed_loop(sc, duration, "full")
        reduced, _, _ = reference_closed_loop(sc, duration, "reduced")
        return {"reduced": reduced, "full": full, "scales": scenario_scales(sc, tr_full),
                "mu": np.asarray(tr_full.momentum[0], float),
                "isotropy_dim": int(setup.plant.sys.iso.shape[1]) if setup.plant.kind == "holonomic" else None,
                "redham_version": redham_version(), "redham_source": source_fingerprint()}
    full, tr_full = run_reference_full(sc, duration)
    if fixed_base:
        reduced, system = fixed_base_reduced(), None
    else:
        reduced, _, system = run_reference_reduced(sc, duration)
    return {"reduced": reduced, "full": full, "scales": scenario_scales(sc, tr_full),
            "mu": np.asarray(tr_full.momentum[0], float),
            "isotropy_dim": int(system.iso.shape[1]) if hasattr(system, "iso") else None,
            "redham_version": redham_version(), "redham_source": source_fingerprint()}


def engine_task(sc: Scenario, engine: str, module: str | None, integrator: str, dt: float, duration: float) -> dict:
    """One engine run; ``module`` is the client's registry entry for the engine (so a plugin engine
    registered with :func:`redham.engines.base.register_engine` on the client runs on every worker)."""
    if module is not None and ENGINE_MODULES.get(engine) != module:
        register_engine(engine, module)
    if _controlled(sc):            # the closed loop at the setup's default control period (as in the key)
        run = closed_loop_run(sc, engine, integrator, dt, duration)
    else:
        run = engine_run(sc, engine, integrator, dt, duration)
    return {"run": run, "redham_version": redham_version(), "redham_source": source_fingerprint()}


# --------------------------------------------------------------------------- the run store

class RunStore:
    """``DIR/runs/<key>.{json,traj.parquet,ts.parquet}``: a run is there iff its json is (written last)."""

    def __init__(self, out: Path):
        self.dir = Path(out) / "runs"
        self.records: dict[str, dict] = {}

    def _json(self, key: str) -> Path:
        return self.dir / f"{key}.json"

    def traj_path(self, key: str) -> Path:
        return self.dir / f"{key}.traj.parquet"

    def ts_path(self, key: str) -> Path:
        return self.dir / f"{key}.ts.parquet"

    def load(self, key: str) -> dict | None:
        """The stored record of a run, or None if absent, unreadable or incomplete."""
        if key in self.records:
            return self.records[key]
        try:
            rec = json.loads(self._json(key).read_text())
        except (OSError, ValueError):
            return None
        if not isinstance(rec, dict) or rec.get("schema") != SCHEMA or rec.get("key") != key:
            return None
        if rec["entry"]["status"] == "ok" and not (self.traj_path(key).is_file() and self.ts_path(key).is_file()):
            return None
        self.records[key] = rec
        return rec

    def done(self, key: str) -> bool:
        """Finished for good (a rerun skips it); a machinery failure is stored but not done."""
        rec = self.load(key)
        return rec is not None and bool(rec.get("final"))

    def write(self, rec: dict, traj=None, ts=None) -> None:
        key = rec["key"]
        if traj is not None:
            results.write_parquet(self.traj_path(key), traj)
        if ts is not None:
            results.write_parquet(self.ts_path(key), ts)
        results.write_json(self._json(key), rec)
        self.records[key] = json.loads(json.dumps(results._jsonable(rec)))

    def trajectory(self, key: str, n_bodies: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t, com (S, N, 3), quat (S, N, 4)) of a stored run (rows are sample-major, bodies in model order)."""
        return results.trajectory_arrays(pd.read_parquet(self.traj_path(key)), n_bodies)


# --------------------------------------------------------------------------- executors

@dataclass
class _Failure:
    """A task the execution machinery lost (retried by the next sweep)."""

    reason: str


def _local_executor(tasks, labels, keys, on_done, workers: int, timeout: float, progress: bool) -> None:

    def done(k, res):
        on_done(k, _Failure(res.reason) if isinstance(res, TaskFailure) else res)
    run_tasks(tasks, workers=workers, timeout=timeout, on_done=done, labels=labels, progress=progress)


def _dask_executor(tasks, labels, keys, on_done, scheduler: str | None, workers: int, progress: bool,
                   priorities: list[int]) -> None:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise SweepInputError("--executor dask needs dask.distributed: pip install 'redham[dask]'") from None
    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as e:
            raise SweepInputError(f"cannot reach the dask scheduler at {scheduler}: "
                                  f"{str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None)
        client = Client(cluster)
    bar = _Progress(len(tasks), enabled=progress)
    nonce = uuid.uuid4().hex[:8]     # a resubmitted key must not meet the scheduler's memory of an old failure
    try:
        futures = {}
        for k, ((fn, args), key, prio) in enumerate(zip(tasks, keys, priorities)):
            futures[client.submit(fn, *args, key=f"redham-{key}-{nonce}", priority=prio, pure=False)] = k
        for fut in as_completed(list(futures)):
            k = futures[fut]
            try:
                res = fut.result()
            except Exception as e:   # noqa: BLE001 - KilledWorker, a lost connection, a task exception
                msg = str(e).splitlines()[0] if str(e) else ""
                res = _Failure(f"dask: {type(e).__name__}: {msg}".strip().rstrip(":"))
            fut.release()
            bar.update(labels[k])
            on_done(k, res)
    finally:
        bar.close()
        client.close()
        if cluster is not None:
            cluster.close()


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


def _entry(spec: RunSpec, run, metrics: dict) -> dict:
    e = summary_entry(spec.case.scenario, run, metrics, spec.case.duration)
    e.update(id=spec.label, case=spec.case.label, seed=spec.case.seed, duration=spec.case.duration,
             sample_dt=spec.case.scenario.sample_dt, key=spec.key, match_key=spec.match_key,
             redham_version=None)
    return e


def _record(spec: RunSpec, entry: dict, final: bool, redham_version: str, extra: dict | None = None) -> dict:
    entry["redham_version"] = redham_version
    rec = {"schema": SCHEMA, "key": spec.key, "match_key": spec.match_key, "label": spec.label,
           "case": spec.case.label, "final": final, "entry": entry}
    if extra:
        rec.update(extra)
    return rec


def _failed_run(spec: RunSpec, reason: str):
    return RunOutput(run_id(spec.engine, spec.integrator, spec.dt), spec.engine, spec.engine_version,
                     spec.integrator, spec.dt, status="failed", reason=reason)


def run_sweep(path, out, executor: str = "local", scheduler: str | None = None, workers: int | None = None,
              timeout: float = 600.0, command: str | None = None, progress: bool = True,
              render: bool = True) -> SweepResult:
    """Run every unfinished run of the sweep file ``path`` into the folder ``out``; rebuild its summary."""
    plan = load_sweep(path)
    if executor not in ("local", "dask"):
        raise SweepInputError(f"unknown executor {executor!r}; use local or dask")
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise SweepInputError(f"--workers must be at least 1, got {workers}")
    out = Path(out)
    store = RunStore(out)
    rv = plan.redham_version
    truths: dict[str, tuple] = {}          # case label -> (truth RunOutput, scales)
    held: dict[str, list] = {}             # case label -> engine results waiting for their references
    lost_refs: dict[str, str] = {}         # case label -> why its references are missing

    def metrics_of(case: Case, run, truth, scales) -> dict:
        """run_metrics, or for a controlled scenario controlled_metrics (pops the run's tracking metrics)."""
        return (controlled_metrics if _controlled(case.scenario) else run_metrics)(run, truth, scales)

    def load_truth(case: Case) -> bool:
        red, full = plan.references(case)
        rr, rf = store.load(red.key), store.load(full.key)
        if rr is None or rf is None or not rf.get("final"):
            return False
        spec, rec = (red, rr) if rr["entry"]["status"] == "ok" else (full, rf)
        t, com, quat = store.trajectory(spec.key, case.scenario.model.N)
        truths[case.label] = (RunOutput(spec.label, spec.engine, rv, REFERENCE_INTEGRATOR, None, t=t, com=com,
                                        quat=quat), rf["case_info"]["scales"])
        return True

    def finish_engine(spec: RunSpec, res) -> None:
        case = spec.case
        src = {"redham_source": None if isinstance(res, _Failure) else res["redham_source"]}
        if isinstance(res, _Failure):
            run, final = _failed_run(spec, f"{res.reason} (not kept: the next sweep retries it)"), False
        else:
            run, final = res["run"], True
            why = None
            if res["redham_version"] != rv:
                why = f"the worker runs redham {res['redham_version']}, the client {rv}"
            elif run.engine_version != spec.engine_version:
                why = f"the worker's {spec.engine} is {run.engine_version}, the client's {spec.engine_version}"
            if why:
                run, final = _failed_run(spec, f"{why} (not kept: the next sweep retries it)"), False
        if case.label in lost_refs:
            run = _failed_run(spec, f"no reference to measure it against: {lost_refs[case.label]} "
                                    "(not kept: the next sweep retries it)")
            final = False
        run.id = spec.label
        if run.status == "ok":
            truth, scales = truths[case.label]
            m = metrics_of(case, run, truth, scales)
            bodies = [b.name for b in case.scenario.model.bodies]
            store.write(_record(spec, _entry(spec, run, m), final, rv, src),
                        results.trajectory_frame(spec.label, run.t, bodies, run.com, run.quat),
                        _timeseries(run))
        else:
            store.write(_record(spec, _entry(spec, run, {}), final, rv, src))

    def finish_references(case: Case, res) -> None:
        red, full = plan.references(case)
        if isinstance(res, _Failure):
            lost_refs[case.label] = res.reason
            for spec in (red, full):
                r = _failed_run(spec, f"{res.reason} (not kept: the next sweep retries it)")
                r.id = spec.label
                store.write(_record(spec, _entry(spec, r, {}), False, rv))
        else:
            runs = {"reference-reduced": res["reduced"], "reference-full": res["full"]}
            truth = runs["reference-reduced"] if runs["reference-reduced"].status == "ok" else runs["reference-full"]
            info = {"case_info": {
                "model": model_summary(case.scenario.model), "initial_state": initial_state(case.scenario),
                "momentum": {"mu": res["mu"], "isotropy_dim": res["isotropy_dim"], "truth": truth.engine},
                "scales": res["scales"]}, "redham_source": res["redham_source"]}
            if _controlled(case.scenario):
                info["case_info"]["control"] = control_summary(tracking_setup(case.scenario))
            bodies = [b.name for b in case.scenario.model.bodies]
            # reference-full last: its json completes the pair (load_truth needs both)
            for spec in (red, full):
                r = runs[spec.engine]
                m = metrics_of(case, r, truth, res["scales"])
                r.id = spec.label
                if r.status == "ok":
                    store.write(_record(spec, _entry(spec, r, m), True, rv, info),
                                results.trajectory_frame(spec.label, r.t, bodies, r.com, r.quat),
                                _timeseries(r))
                else:
                    store.write(_record(spec, _entry(spec, r, m), True, rv, info))
            load_truth(case)
        for spec, res_e in held.pop(case.label, []):
            finish_engine(spec, res_e)

    # What is left to do.
    tasks, labels, keys, kinds, prios = [], [], [], [], []
    skipped, stale, source = 0, 0, source_fingerprint()

    def skip(*specs) -> None:
        nonlocal skipped, stale
        skipped += len(specs)
        stale += sum(store.load(s.key).get("redham_source") != source for s in specs)

    for case in plan.cases:
        red, full = plan.references(case)
        if store.done(red.key) and store.done(full.key) and load_truth(case):
            skip(red, full)
        else:
            tasks.append((references_task, (case.scenario, case.duration, case.fixed_base)))
            labels.append(f"{case.label}/references")
            keys.append(f"{red.key}-refs")
            kinds.append(("refs", case))
            prios.append(10)
    for spec in plan.runs:
        if spec.reference:
            continue
        if store.done(spec.key):
            skip(spec)
            continue
        tasks.append((engine_task, (spec.case.scenario, spec.engine, spec.engine_module, spec.integrator,
                                    spec.dt, spec.case.duration)))
        labels.append(spec.label)
        keys.append(spec.key)
        kinds.append(("run", spec))
        prios.append(0)

    last_write = [0.0]

    def on_done(k: int, res) -> None:
        kind, obj = kinds[k]
        try:
            if kind == "refs":
                finish_references(obj, res)
            elif obj.case.label in truths or obj.case.label in lost_refs:
                finish_engine(obj, res)
            else:
                held.setdefault(obj.case.label, []).append((obj, res))
        except Exception as e:   # noqa: BLE001 - a harness bug on one result must not end a long sweep
            why = _Failure(f"harness error on its result: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
            if kind == "refs":
                finish_references(obj, why)
            else:
                finish_engine(obj, why)
        if time.monotonic() - last_write[0] > 2.0:      # a summary in progress, at most every 2 s
            _write_summary(plan, store, out, command, executor, final=False)
            last_write[0] = time.monotonic()

    if tasks:              # (files create their folders: an unreachable scheduler leaves no empty one)
        if executor == "local":
            _local_executor(tasks, labels, keys, on_done, workers, timeout, progress)
        else:
            _dask_executor(tasks, labels, keys, on_done, scheduler, workers, progress, prios)
    for label, pending in list(held.items()):     # references never came back (should not happen)
        lost_refs[label] = "its references did not finish"
        for spec, res in pending:
            finish_engine(spec, res)
    summary = _write_summary(plan, store, out, command, executor, final=True)
    if render:
        render_report(out)
    return SweepResult(summary, out, len(tasks), skipped, stale, results.exit_status(summary), plan)


def _rebudget(spec: RunSpec, stored: dict) -> dict:
    """A stored entry in the current summary_entry form, budget and verdict from the budgets of now
    (a budget is committed data that may change after the run was cached; the metrics do not)."""
    run = RunOutput(stored["id"], stored["engine"], stored["engine_version"], stored["integrator"], stored["dt"],
                    status=stored["status"], reason=stored["reason"])
    fresh = summary_entry(spec.case.scenario, run, stored["metrics"], spec.case.duration)
    return {**stored, **fresh, "metrics": stored["metrics"]}


def _write_summary(plan: Plan, store: RunStore, out: Path, command: str | None, executor: str, final: bool) -> dict:
    """summary.json from runs/ for this sweep's runs (and, when final, the aggregated parquet files)."""
    entries, cases, ok_keys = [], [], []
    for case in plan.cases:
        red, full = plan.references(case)
        rf = store.load(full.key)
        info = rf.get("case_info", {}) if rf else {}
        cases.append({"case": case.label, "scenario": case.scenario.name, "seed": case.seed,
                      "duration": case.duration, "sample_dt": case.scenario.sample_dt, "model_hash": case.model_hash,
                      **info})
    for spec in plan.runs:
        rec = store.load(spec.key)
        if rec is None:
            if not final:
                continue
            r = _failed_run(spec, "no result: the sweep ended before this run finished")
            r.id = spec.label
            entries.append(_record(spec, _entry(spec, r, {}), False, plan.redham_version)["entry"])
            continue
        entries.append(_rebudget(spec, rec["entry"]))
        if rec["entry"]["status"] == "ok":
            ok_keys.append(spec.key)
    scen = sorted({c.scenario.name for c in plan.cases})
    sections = {"redham_source": source_fingerprint(),
                "sweep": {"name": plan.name, "file": str(plan.path),
                          "sha256": hashlib.sha256(plan.text.encode()).hexdigest(), "executor": executor}}
    if len(cases) == 1:        # the report header of a single-scenario result
        sections.update(duration=cases[0]["duration"], sample_dt=cases[0]["sample_dt"],
                        **{k: cases[0][k] for k in ("model", "initial_state", "momentum", "scales", "control")
                           if k in cases[0]})
    summary = summary_document(
        scen[0] if len(scen) == 1 else f"sweep:{plan.name}", command or f"redham sweep {plan.path}",
        f"sweep {plan.name}: {len(plan.cases)} scenario instance(s), {len(plan.runs)} run(s)", entries,
        [s.label for s in plan.runs], missing=[s.label for s in plan.runs if not store.done(s.key)],
        **sections, cases=cases)
    if final:
        traj = [pd.read_parquet(store.traj_path(k)) for k in ok_keys]
        ts = [pd.read_parquet(store.ts_path(k)) for k in ok_keys]
        if traj:
            results.write_parquet(out / "trajectories.parquet", pd.concat(traj, ignore_index=True))
            results.write_parquet(out / "timeseries.parquet", pd.concat(ts, ignore_index=True))
    results.write_json(out / "summary.json", summary)
    return summary


# --------------------------------------------------------------------------- command line

def sweep_command(args) -> int:
    """``redham sweep`` (redham.harness.cli): run, print one line per run, return the docs/design.md exit status."""
    executor = args.executor or ("dask" if args.scheduler else "local")
    if executor == "local" and args.scheduler:
        raise SweepInputError("--scheduler needs --executor dask")
    if args.workers is not None and args.workers < 1:
        raise SweepInputError(f"--workers must be at least 1, got {args.workers}")
    if not (args.timeout > 0):
        raise SweepInputError(f"--timeout must be positive, got {args.timeout}")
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
    print(f"wrote {out}/summary.json, trajectories.parquet, timeseries.parquet, report.html")
    return res.exit_code
