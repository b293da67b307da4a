"""The terminal summary of runs, shared by ``redham run``, ``validate`` and ``sweep``.

Its columns are the registered metrics that have a ``printed`` header
(:data:`redham.harness.metrics.METRICS`); any other judged metric a run has
follows on a line of its own, so nothing measured goes unprinted.
"""
from __future__ import annotations

from .conformance import describe
from .metrics import METRICS
from .results import conformance_failed, exit_status, judgement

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


def conformance_lines(conformance: list[dict]) -> list[str]:
    """One line per engine: its conformance (PASS, FAIL, unsupported) and :func:`describe`'s head."""
    lines = ["conformance (integrator-free, at random states; docs/engines.md §10):"] if conformance else []
    for c in conformance:
        word = "FAIL" if conformance_failed(c) else ("pass" if c["status"] == "ok" else c["status"])
        lines.append(f"  {c['engine']:<12} {word:<11} {describe(c)}")
    return lines


def judgement_lines(summary: dict, unjudged_fails: bool = True) -> list[str]:
    """What was judged and what was not, and why the exit status is 1 where it is
    (``unjudged_fails``: as :func:`~redham.harness.results.exit_status`)."""
    j = judgement(summary)
    lines = [f"judged: {j['runs']} run(s) against a budget, {j['conformance']} engine conformance(s)"
             + (f", {j['verdicts']} verdict(s)" if "verdicts" in summary else "")]
    if j["not_judged"]:
        lines.append(f"not judged (no budget, no verdict): {len(j['not_judged'])} run(s): {', '.join(j['not_judged'])}")
    if unjudged_fails and not (j["runs"] or j["verdicts"] or j["conformance"]):
        lines.append("nothing was judged: exit status 1 (only the references ran, or engines that are not "
                     "installed or have no budget and no verdict: nothing was checked)")
    elif exit_status(summary, unjudged_fails):
        lines.append("exit status 1: " + "; ".join(_why_bad(summary)))
    return lines


def _runs(ids: list[str], what: str) -> list[str]:
    """``what`` of the runs ``ids``, named when few, counted (the first named) when many."""
    if len(ids) <= 3:
        return [f"{i} {what}" for i in ids]
    return [f"{len(ids)} runs {what} ({ids[0]}, ...)"]


def _why_bad(summary: dict) -> list[str]:
    why = _runs([r["id"] for r in summary["runs"] if r["status"] == "failed"], "failed")
    why += _runs([r["id"] for r in summary["runs"] if r.get("within_budget") is False], "outside the budget")
    why += [f"{c['engine']} conformance failed" for c in summary.get("conformance") or [] if conformance_failed(c)]
    why += [f"{e} verdict {v['verdict']}" for e, v in (summary.get("verdicts") or {}).items()
            if v["verdict"] in ("fail", "vacuous", "inconclusive")]
    return why
