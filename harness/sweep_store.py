"""The result folder's per-run store: ``DIR/runs/<key>.json`` and, for a run that is ok, its two parquet files.

The json is the run's record: its summary entry, its key and match key, and ``final`` (False for
a run the execution machinery lost: stored so that the summary shows it, retried by the next
sweep).  It is written last and every file atomically, so a run is either whole or absent
(:mod:`redham.harness.sweep` says what that gives a sweep).
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

from . import results
from .folders import sha256
from .runner import RunOutput, _timeseries, summary_entry
from .sweep_plan import SCHEMA, RunSpec

def failed_run(spec: RunSpec, reason: str) -> RunOutput:
    """A run of ``spec`` that did not produce samples, with the one-line ``reason``."""
    return RunOutput(spec.label, spec.engine, spec.engine_version, spec.integrator, spec.dt, status="failed",
                     reason=reason)


def run_record(spec: RunSpec, run: RunOutput, metrics: dict, final: bool, redham_version: str,
               extra: dict | None = None) -> dict:
    """The json of a run: its summary entry in the sweep's form (case, seed, keys, the client's redham
    version) under ``entry``, and whether it is ``final``; ``extra`` adds top-level sections."""
    entry = summary_entry(spec.case.scenario, run, metrics, spec.case.duration)
    entry.update(id=spec.label, case=spec.case.label, seed=spec.case.seed, duration=spec.case.duration,
                 sample_dt=spec.case.scenario.sample_dt, key=spec.key, match_key=spec.match_key,
                 redham_version=redham_version)
    rec = {"schema": SCHEMA, "key": spec.key, "match_key": spec.match_key, "label": spec.label,
           "case": spec.case.label, "final": final, "entry": entry}
    if extra:
        rec.update(extra)
    return rec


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
        if rec["entry"]["status"] == "ok" and not self._intact(key, rec):
            self._set_aside(key)
            return None
        self.records[key] = rec
        return rec

    def _intact(self, key: str, rec: dict) -> bool:
        """Both parquet files of an ok run are there with the SHA-256 its record holds (a half-written or
        damaged file is not a result)."""
        want = rec.get("sha256") or {}
        for name, path in (("traj", self.traj_path(key)), ("ts", self.ts_path(key))):
            try:
                if sha256(path) != want.get(name):
                    return False
            except OSError:
                return False
        return True

    def _set_aside(self, key: str) -> None:
        """Move a damaged run's files to ``runs/corrupt/`` (kept for a look, never read) so it is redone."""
        aside = self.dir / "corrupt"
        aside.mkdir(exist_ok=True)
        stamp = time.strftime("%Y%m%dT%H%M%S")
        for path in (self._json(key), self.traj_path(key), self.ts_path(key)):
            if path.exists():
                path.replace(aside / f"{path.name}.{stamp}")

    def done(self, key: str) -> bool:
        """Finished for good (a rerun skips it); a machinery failure is stored but not done."""
        rec = self.load(key)
        return rec is not None and bool(rec.get("final"))

    def write(self, rec: dict, traj=None, ts=None) -> None:
        key = rec["key"]
        if traj is not None:
            results.write_parquet(self.traj_path(key), traj)
            results.write_parquet(self.ts_path(key), ts)
            rec = {**rec, "sha256": {"traj": sha256(self.traj_path(key)), "ts": sha256(self.ts_path(key))}}
        results.write_json(self._json(key), rec)
        self.records[key] = json.loads(json.dumps(results._jsonable(rec)))

    def write_run(self, spec: RunSpec, run: RunOutput, metrics: dict, final: bool, redham_version: str,
                  extra: dict | None = None) -> None:
        """:func:`run_record` of ``run`` as the run of ``spec``, with its trajectory and time series if ok.

        ``metrics`` must be computed first: they add the per-sample series the time series holds.
        """
        run.id = spec.label
        rec = run_record(spec, run, metrics, final, redham_version, extra)
        if run.status != "ok":
            self.write(rec)
            return
        bodies = [b.name for b in spec.case.scenario.model.bodies]
        self.write(rec, results.trajectory_frame(spec.label, run.t, bodies, run.com, run.quat), _timeseries(run))

    def trajectory(self, key: str, n_bodies: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t, com (S, N, 3), quat (S, N, 4)) of a stored run (rows are sample-major, bodies in model order)."""
        return results.trajectory_arrays(pd.read_parquet(self.traj_path(key)), n_bodies)
