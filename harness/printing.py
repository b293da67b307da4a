"""The terminal summary of runs, shared by ``redham run``, ``validate`` and ``sweep``.

Its columns are the registered metrics that have a ``printed`` header
(:data:`redham.harness.metrics.METRICS`); any other judged metric a run has
follows on a line of its own, so nothing measured goes unprinted.
"""
from __future__ import annotations

from .metrics import METRICS

_BUDGET_WORD = {True: "pass", False: "FAIL", None: "-"}


def _fmt(x) -> str:
    return "-" if x is None else f"{x:.2e}"


def run_lines(runs: list[dict], id_width: int = 34, reasons: str = "all") -> list[str]:
    """One line per run (id, status, budget, the printed metrics), an indented line of its further
    metrics, and its reason (``reasons``: "all", or "failed" for failed runs only)."""
    cols = [m for m in METRICS.values() if m.printed]
    width = {m.key: max(9, len(m.printed)) for m in cols}
    lines = [f"  {'run':<{id_width}} {'status':<11} {'budget':<6} "
             + " ".join(f"{m.printed:>{width[m.key]}}" for m in cols)]
    for r in runs:
        m = r.get("metrics") or {}
        lines.append(f"  {r['id']:<{id_width}} {r['status']:<11} {_BUDGET_WORD[r.get('within_budget')]:<6} "
                     + " ".join(f"{_fmt(m.get(c.key)):>{width[c.key]}}" for c in cols))
        extra = [(METRICS[k].label, v) for k, v in m.items()
                 if k in METRICS and not METRICS[k].printed and not METRICS[k].timing and v is not None]
        if extra:
            lines.append("      " + ", ".join(f"{k} {v:.3g}" for k, v in extra))
        if r.get("reason") and (reasons == "all" or r["status"] == "failed"):
            lines.append(f"      reason: {r['reason']}")
    return lines
