"""Reading a result folder: summary.json (required), timeseries.parquet (optional), and the summary's sections.

The report reads only what docs/design.md puts in a result folder:

- ``summary.json`` (required): ``runs`` and, when present, ``scales``, ``model``, ``momentum``,
  ``command``, ``control``, ``convergence``, ``speed_accuracy``, ``joint_support``, ``versions``, ``machine``.
- ``timeseries.parquet`` (optional): columns ``run``, ``t`` and any subset of
  :data:`redham.harness.metrics.SERIES`, ``slip_<component>`` and ``input_<k>``.

A missing or unreadable optional file is a note on the page (:attr:`Result.notes`), never a failure.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from .fmt import _finite
from .runs import sorted_runs


class NotAResultFolder(Exception):
    """The folder has no readable summary.json with a runs list (``redham report`` exits 2)."""


@dataclass
class Result:
    """A result folder as read from disk."""

    path: Path
    summary: dict
    timeseries: pd.DataFrame | None = None
    notes: list[str] = field(default_factory=list)    # problems met while reading optional files


def load_result(result_dir) -> Result:
    """Read summary.json (required) and timeseries.parquet (optional) of a result folder."""
    d = Path(result_dir)
    if not d.is_dir():
        why = "it is a file, not a directory" if d.exists() else "no such directory"
        raise NotAResultFolder(f"{d} is not a result folder: {why}")
    sj = d / "summary.json"
    if not sj.is_file():
        raise NotAResultFolder(f"{d} is not a result folder: it has no summary.json")
    try:
        summary = json.loads(sj.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise NotAResultFolder(f"{sj} is unreadable: {str(e).splitlines()[0]}") from None
    if not isinstance(summary, dict) or not isinstance(summary.get("runs"), list):
        raise NotAResultFolder(f"{sj} is not a redham summary: it has no 'runs' list")
    res = Result(d, summary)
    ts = d / "timeseries.parquet"
    if ts.is_file():
        try:
            df = pd.read_parquet(ts)
            missing = {"run", "t"} - set(df.columns)
            if missing:
                res.notes.append(f"timeseries.parquet lacks column(s) {', '.join(sorted(missing))}; time series not shown")
            else:
                res.timeseries = df
        except Exception as e:  # noqa: BLE001 - any unreadable optional file is a note, not a failure
            res.notes.append(f"timeseries.parquet is unreadable ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})")
    return res


def _control_info(summary: dict) -> dict:
    c = summary.get("control")
    return c if isinstance(c, dict) else {}


def _designed_rate(summary: dict) -> float | None:
    rate = _finite(_control_info(summary).get("designed_rate"))
    if rate is None:
        rates = {_finite((r.get("metrics") or {}).get("tracking_decay_rate_designed"))
                 for r in summary.get("runs", []) if isinstance(r, dict)} - {None}
        rate = rates.pop() if len(rates) == 1 else None
    return rate if rate is not None and rate > 0 else None


def _fit_window(summary: dict) -> tuple[float | None, float | None]:
    w = _control_info(summary).get("fit_window_s")
    if not isinstance(w, (list, tuple)) or not w:
        for r in sorted_runs(summary.get("runs", [])):
            w = (r.get("metrics") or {}).get("tracking_fit_window_s")
            if isinstance(w, (list, tuple)) and w:
                break
        else:
            return None, None
    return _finite(w[0]), (_finite(w[1]) if len(w) > 1 else None)
