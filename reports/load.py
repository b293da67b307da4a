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


# The shape of summary.json as the report and ``redham compare`` read it (docs/design.md §6), checked when a
# folder is read so that a hand-edited or damaged file is refused in one line instead of failing deep in the
# rendering.  A spec is a JSON type (a tuple of Python types), a dict of the fields that are read (each
# optional; other fields are not looked at), or ("list", spec) / ("table", spec) for a list or a name ->
# value table of spec.  null stands for absent everywhere: the report says "not recorded".
_NUM, _STR, _BOOL = (int, float), (str,), (bool,)
_NUMS = ("list", _NUM)
_RUN = {"id": _STR, "scenario": _STR, "engine": _STR, "engine_version": _STR, "integrator": _STR, "dt": _NUM,
        "status": _STR, "reason": _STR, "within_budget": _BOOL, "budget": (dict,), "budget_note": _STR,
        "metrics": (dict,), "match_key": _STR, "key": _STR, "seed": _NUM, "duration": _NUM}
SUMMARY_SCHEMA = {
    "runs": ("list", _RUN), "redham_version": _STR, "scenario": _STR, "command": _STR, "description": _STR,
    "complete": _BOOL, "expected_runs": ("list", _STR), "missing_runs": ("list", _STR), "duration": _NUM,
    "sample_dt": _NUM,
    "model": {"dof": _NUM, "gravity": _NUMS, "bodies": ("list", (str, dict)),
              "joints": ("list", {"name": _STR, "type": _STR, "dof": _NUM})},
    "initial_state": {"q": _NUMS, "v": _NUMS, "coordinates": ("list", _STR), "seed": _NUM, "how": _STR,
                      "kinetic_energy_J": _NUM},
    "momentum": {"mu": _NUMS, "isotropy_dim": _NUM},
    "scales": {"energy": _NUM, "linear_momentum": _NUM, "angular_momentum": _NUM},
    "versions": ("table", (str, int, float)), "machine": (dict,), "timing": (dict,),
    "joint_support": ("table", (dict,)), "control": (dict,),
    "reference_floor": {"floor_m": _NUM, "how": _STR, "motion_m": _NUM, "motion_how": _STR, "motion_min_m": _NUM},
    "import": {"format": _STR, "file": _STR, "notes": ("list", _STR), "changes": ("list", _STR)},
    "base": {"kind": _STR, "from": _STR, "how": _STR, "gravity": _NUMS, "gravity_from": _STR},
    "verdicts": ("table", {"verdict": _STR, "line": _STR}),
    "convergence": ("list", (dict,)), "speed_accuracy": ("list", (dict,)), "conformance": ("list", (dict,)),
}
MAX_DEPTH = 32      # nesting of summary.json: redham writes 5 levels (a sweep's, 6); json itself recurses


def _depth_over(x, limit: int) -> bool:
    """Whether ``x`` nests deeper than ``limit`` (iteratively: no recursion of its own)."""
    stack = [(x, 1)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, (dict, list)):
            if d > limit:
                return True
            stack.extend((c, d + 1) for c in (v.values() if isinstance(v, dict) else v))
    return False


_JSON_NAMES = {int: "number", float: "number", str: "string", bool: "true/false", dict: "table", list: "list"}


def _a(v) -> str:
    """The JSON kind of a value, with its article: "a string", "a list", "true/false"."""
    name = _JSON_NAMES.get(type(v), type(v).__name__)
    return name if name == "true/false" else f"a {name}"


def _shape_error(v, spec, where: str) -> str | None:
    """Where and how ``v`` departs from ``spec`` (see :data:`SUMMARY_SCHEMA`), or None."""
    if v is None:
        return None
    if isinstance(spec, tuple) and spec and spec[0] in ("list", "table"):
        kind, inner = spec
        if kind == "list" and not isinstance(v, list) or kind == "table" and not isinstance(v, dict):
            return f"{where} is {_a(v)}, not a {'list' if kind == 'list' else 'table'}"
        items = enumerate(v) if kind == "list" else v.items()
        return next((e for k, x in items if (e := _shape_error(x, inner, f"{where}[{k!r}]"))), None)
    if isinstance(spec, dict):
        if not isinstance(v, dict):
            return f"{where} is {_a(v)}, not a table"
        return next((e for k, sub in spec.items() if (e := _shape_error(v.get(k), sub, f"{where}.{k}"))), None)
    if not isinstance(v, spec) or (isinstance(v, bool) and bool not in spec):
        return f"{where} is {_a(v)}, not {' or '.join(dict.fromkeys(_a(t()) for t in spec))}"
    return None


def check_summary(summary, where: str) -> None:
    """Raise :class:`NotAResultFolder` (one line, naming the field) unless ``summary`` has the shape that
    :data:`SUMMARY_SCHEMA` states."""
    if not isinstance(summary, dict) or not isinstance(summary.get("runs"), list):
        raise NotAResultFolder(f"{where} is not a redham summary: it has no 'runs' list")
    if _depth_over(summary, MAX_DEPTH):
        raise NotAResultFolder(f"{where} nests deeper than {MAX_DEPTH} levels; redham writes 6 at most: the file "
                               f"was edited or damaged")
    problem = _shape_error(summary, SUMMARY_SCHEMA, "summary")
    if problem:
        raise NotAResultFolder(f"{where}: {problem}; the file was edited or damaged")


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
    except RecursionError:
        raise NotAResultFolder(f"{sj} nests deeper than {MAX_DEPTH} levels; redham writes 6 at most: the file "
                               f"was edited or damaged") from None
    check_summary(summary, str(sj))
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
