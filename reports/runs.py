"""The runs of a report: their order, one colour per engine (the same in every plot), one line dash per run of
an engine.

Every per-run listing of the report (the run table, the legends, the verdicts, the convergence and joint-support
tables) is in one order, whatever the order of the runs in summary.json (:func:`run_order_key`): the references
first (reference-reduced, reference-full, then any other ``reference-*``), then the engines alphabetically, then
the integrators alphabetically, then the step dt from the largest down (a run without a step first), then the
run id.
"""
from __future__ import annotations

import math

REFERENCES = ("reference-reduced", "reference-full")

ENGINE_COLOURS = {
    "reference-reduced": "#111111",
    "reference-full": "#8c8c8c",
    "drake": "#1f77b4",
    "pybullet": "#ff7f0e",
    "mujoco": "#2ca02c",
    "dart": "#d62728",
}
_EXTRA_COLOURS = ["#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf", "#7f3c8d"]
_DASHES = ["solid", "dash", "dot", "dashdot", "longdash", "longdashdot"]
_MARKERS = ["circle", "square", "diamond", "triangle-up", "x", "star"]


class _Palette:
    """One colour per engine, the same in every plot of a report."""

    def __init__(self, engines):
        self.map = dict(ENGINE_COLOURS)
        extra = iter(_EXTRA_COLOURS * 10)
        for e in engines:
            if e not in self.map:
                self.map[e] = next(extra)

    def __call__(self, engine: str) -> str:
        return self.map.get(engine, "#7f7f7f")


def engine_colour(engine: str) -> str:
    """The fixed colour of a known engine (others get one from a fallback palette per report)."""
    return ENGINE_COLOURS.get(engine, "#7f7f7f")


def engine_styles(engines: list[str]) -> list[tuple[str, str]]:
    """(line dash, marker symbol) of each of a list of series, given each one's engine: the k-th series of an
    engine gets the k-th dash and marker (its colour is the engine's)."""
    seen: dict[str, int] = {}
    out = []
    for e in engines:
        k = seen.get(e, 0)
        seen[e] = k + 1
        out.append((_DASHES[k % len(_DASHES)], _MARKERS[k % len(_MARKERS)]))
    return out


def study_order_key(entry: dict) -> tuple:
    """The order of per-(engine, integrator) listings (convergence, speed vs accuracy): as :func:`run_order_key`."""
    return (engine_order_key(entry.get("engine")), str(entry.get("integrator") or ""))


def engine_order_key(engine) -> tuple:
    """The references in :data:`REFERENCES` order, any other reference, then the engines alphabetically."""
    e = str(engine)
    if e in REFERENCES:
        return (0, str(REFERENCES.index(e)), e)
    return (1 if e.startswith("reference") else 2, e.lower(), e)


def _dt_key(dt) -> tuple:
    try:
        v = float(dt)
    except (TypeError, ValueError):
        return (0, 0.0)
    return (1, -v) if math.isfinite(v) else (0, 0.0)


def run_order_key(run: dict) -> tuple:
    """A run's place in every per-run listing: engine (:func:`engine_order_key`), integrator, dt descending, id."""
    return (engine_order_key(run.get("engine")), str(run.get("integrator") or ""), _dt_key(run.get("dt")),
            str(run.get("id")))


def sorted_runs(runs) -> list[dict]:
    """The run entries (dicts) of ``runs`` in :func:`run_order_key` order."""
    return sorted((r for r in runs if isinstance(r, dict)), key=run_order_key)


class _Runs:
    """Run id -> engine, line style, legend label; in :func:`run_order_key` order."""

    def __init__(self, summary: dict, extra_ids=()):
        entries = {str(r["id"]): r for r in summary.get("runs", []) if isinstance(r, dict) and r.get("id") is not None}
        for rid in extra_ids:
            entries.setdefault(str(rid), {"id": str(rid), "engine": str(rid), "status": "ok"})
        self.info: dict[str, dict] = {str(r["id"]): r for r in sorted_runs(entries.values())}
        engines = [str(r.get("engine")) for r in self.info.values()]
        self.palette = _Palette(engines)
        self.dash = {rid: dash for rid, (dash, _) in zip(self.info, engine_styles(engines))}

    def engine(self, rid: str) -> str:
        return str(self.info.get(rid, {}).get("engine", rid))

    def colour(self, rid: str) -> str:
        return self.palette(self.engine(rid))

    def ordered(self, ids) -> list[str]:
        ids = set(map(str, ids))
        return [r for r in self.info if r in ids]
