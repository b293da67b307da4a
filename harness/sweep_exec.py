"""What a sweep runs in its workers, and the executors that get it there: a local pool or Dask.

Executors: ``local`` is :func:`redham.harness.parallel.run_tasks` (crash isolation, a per-run
timeout); ``dask`` submits the same task functions to a ``dask.distributed`` scheduler (or a
LocalCluster it starts).  Either calls ``on_done(k, result)`` on the client for every task as it
ends, with a :class:`LostTask` where the machinery lost it.  Results come back to the client,
which computes the metrics and writes every file, so workers need no shared filesystem.
"""
from __future__ import annotations

import uuid
from dataclasses import dataclass

import numpy as np

from redham.engines.base import ENGINE_MODULES, register_engine
from redham.scenarios import Scenario
from redham.scenarios.tracking import tracking_setup

from .closed_loop import closed_loop_run, reference_closed_loop
from .parallel import TaskFailure, _Progress, run_tasks
from .runner import (engine_run, fixed_base_reduced, redham_version, run_reference_full, run_reference_reduced,
                     scenario_scales)
from .sweep_plan import SweepInputError, is_controlled, source_fingerprint

# --------------------------------------------------------------------------- tasks (run in workers)

def references_task(sc: Scenario, duration: float, fixed_base: bool) -> dict:
    """Both references of one scenario instance, the docs/design.md scales and the momentum at t = 0
    (for a controlled scenario the reduced and full closed loops, as ``redham run``)."""
    if is_controlled(sc):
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
    if is_controlled(sc):         # the closed loop at the setup's default control period (as in the key)
        run = closed_loop_run(sc, engine, integrator, dt, duration)
    else:
        run = engine_run(sc, engine, integrator, dt, duration)
    return {"run": run, "redham_version": redham_version(), "redham_source": source_fingerprint()}


# --------------------------------------------------------------------------- executors

@dataclass
class LostTask:
    """A task the execution machinery lost (retried by the next sweep)."""

    reason: str


def local_executor(tasks, labels, keys, on_done, workers: int, timeout: float, progress: bool) -> None:
    """``tasks`` ((function, args) each) on the crash-isolated pool; ``keys`` are not needed there."""

    def done(k, res):
        on_done(k, LostTask(res.reason) if isinstance(res, TaskFailure) else res)
    run_tasks(tasks, workers=workers, timeout=timeout, on_done=done, labels=labels, progress=progress)


def dask_executor(tasks, labels, keys, on_done, scheduler: str | None, workers: int, progress: bool,
                   priorities: list[int]) -> None:
    """``tasks`` on the scheduler at ``scheduler`` (or a LocalCluster of ``workers`` processes), one
    Dask key per run key; a higher priority is scheduled first."""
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
                res = LostTask(f"dask: {type(e).__name__}: {msg}".strip().rstrip(":"))
            fut.release()
            bar.update(labels[k])
            on_done(k, res)
    finally:
        bar.close()
        client.close()
        if cluster is not None:
            cluster.close()
