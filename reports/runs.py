"""The runs of a report: one colour per engine (the same in every plot), one line dash per run of an engine."""
from __future__ import annotations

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


class _Runs:
    """Run id -> engine, line style, legend label; order as in summary.json."""

    def __init__(self, summary: dict, extra_ids=()):
        self.info: dict[str, dict] = {}
        for r in summary.get("runs", []):
            if isinstance(r, dict) and r.get("id") is not None:
                self.info[str(r["id"])] = r
        for rid in extra_ids:
            self.info.setdefault(str(rid), {"id": str(rid), "engine": str(rid), "status": "ok"})
        self.palette = _Palette([str(r.get("engine")) for r in self.info.values()])
        self.dash: dict[str, str] = {}
        seen: dict[str, int] = {}
        for rid, r in self.info.items():
            k = seen.get(str(r.get("engine")), 0)
            self.dash[rid] = _DASHES[k % len(_DASHES)]
            seen[str(r.get("engine"))] = k + 1

    def engine(self, rid: str) -> str:
        return str(self.info.get(rid, {}).get("engine", rid))

    def colour(self, rid: str) -> str:
        return self.palette(self.engine(rid))

    def ordered(self, ids) -> list[str]:
        ids = set(map(str, ids))
        return [r for r in self.info if r in ids]
