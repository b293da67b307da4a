"""``redham compare BASELINE_DIR NEW_DIR``: run-by-run regressions between two result folders, and diff.html.

Runs are matched by their *match key* (harness/sweep_plan.py: the content hash of
scenario, model, initial state, sample interval, engine, integrator, step and
duration, without the engine and redham versions), so a new engine release
lines up with the baseline of the previous one.  A folder written by
``redham run``/``validate`` has no keys; if either side lacks them, runs are
matched by (scenario, seed, duration, engine, integrator, step) instead and the
report says so.

A *regression* (exit 1) is any of:

* a run whose status got worse (ok -> unsupported -> failed; a baseline run
  absent from the new folder counts as worse than failed);
* a run that is outside its budget now and was not in the baseline;
* a judged metric (one whose ``better`` direction the registry,
  :data:`redham.harness.metrics.METRICS`, gives) that got worse than
  :func:`redham.harness.budgets.regression_limit` of its baseline value, that is
  over its budget (a budget names the metric it bounds), or that the baseline
  measured and the new run does not.

That limit is the one rule of what a regression is: the committed budgets bound
a measured value by it too.  Its widths are the new run's budget's (the
``widths`` its ``budget_source`` states: ``rtol`` 1e-6 for a fixed-step run, 1.0
for an error-controlled one, ``atol`` from the reference's floor; see
harness/budgets.py for where they come from), else the fixed-step defaults
(``rtol`` 1e-6, ``atol`` 1e-12); ``--rtol``/``--atol`` replace them for every
metric.  Changes the other way beyond the same width are listed as
improvements.  Timing metrics depend on the machine and are shown, never judged.
"""
from __future__ import annotations

import html
import math
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from redham.reports.html import NotAResultFolder, _panel_figure, _Runs, load_result, page
from redham.reports.page import PLOTLY_ASSET, plotly_asset

from .budgets import DRIFT_ATOL, FIXED_STEP_RTOL, regression_limit
from .folders import check_page, write_page
from .inputs import number
from .metrics import METRICS, SERIES
from .sweep_plan import content_hash

#: widths of a metric whose run has no budget stating its own (harness/budgets.py)
DEFAULT_RTOL = FIXED_STEP_RTOL
DEFAULT_ATOL = DRIFT_ATOL
_STATUS_RANK = {"ok": 0, "unsupported": 1, "failed": 2, "absent": 3}
MAX_PLOTS = 40


class CompareInputError(ValueError):
    """Folders or options that cannot be compared; ``str(e)`` is one line (``redham compare`` exits 2)."""


@dataclass
class Side:
    path: Path
    summary: dict
    timeseries: object | None          # pandas DataFrame or None
    runs: dict[str, dict]              # match key -> run entry

    @property
    def missing(self) -> list[str]:
        """The planned runs this folder has no result of (an interrupted or crashed run), [] if whole."""
        if self.summary.get("complete", True) is not False:
            return []
        return [str(m) for m in self.summary.get("missing_runs") or []] or ["(not recorded which)"]


@dataclass
class Change:
    run: str                           # the new side's run id (the baseline's for a missing run)
    kind: str                          # status | budget | metric | missing | new
    what: str                          # metric name, or "status" / "budget"
    before: object
    after: object
    regression: bool
    note: str = ""


@dataclass
class Comparison:
    baseline: Side
    new: Side
    pairs: list[tuple[str, dict, dict]]          # (key, baseline entry, new entry), new folder's order
    changes: list[Change]
    matched_by: str                              # "content key" | "name"
    rtol: float | None                           # the user's, for every metric; None: each run's widths
    atol: float | None
    versions: dict[str, tuple[list[str], list[str]]] = field(default_factory=dict)

    @property
    def regressions(self) -> list[Change]:
        return [c for c in self.changes if c.regression]

    def moved(self) -> list[tuple[str, dict, dict]]:
        """Matched runs with a status change or a metric beyond the threshold, either way."""
        runs = {c.run for c in self.changes if c.kind in ("status", "budget", "metric")}
        return [p for p in self.pairs if p[2]["id"] in runs]


def _name_key(entry: dict, summary: dict) -> str:
    return content_hash({"scenario": entry.get("scenario", summary.get("scenario")), "seed": entry.get("seed") or 0,
                         "duration": entry.get("duration", summary.get("duration")), "engine": entry.get("engine"),
                         "integrator": entry.get("integrator"), "dt": entry.get("dt")})


def load_side(path) -> Side:
    try:
        res = load_result(path)
    except NotAResultFolder as e:
        raise CompareInputError(str(e)) from None
    runs = res.summary["runs"]                # its shape checked on reading (reports/load.py)
    for r in runs:
        if not isinstance(r.get("id"), str) or "status" not in r:
            raise CompareInputError(f"{res.path}/summary.json has a run without an id or a status")
    return Side(res.path, res.summary, res.timeseries, {str(i): r for i, r in enumerate(runs)})


def _keyed(side: Side, by_content: bool) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for r in side.runs.values():
        k = r["match_key"] if by_content else _name_key(r, side.summary)
        if k in out:
            raise CompareInputError(f"{side.path}: runs {out[k]['id']!r} and {r['id']!r} have the same identity "
                                    "(scenario, model, state, engine, integrator, step, duration)")
        out[k] = r
    return out


def _num(x) -> float | None:
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) else None


def _budget_bounds(entry: dict) -> dict[str, float]:
    b = entry.get("budget")
    if not isinstance(b, dict):
        return {}
    return {k: float(v) for k, v in b.items() if k in METRICS and METRICS[k].better == "lower" and _num(v) is not None}


def _widths(entry: dict, metric: str, rtol: float | None, atol: float | None) -> tuple[float, float]:
    """``(rtol, atol)`` of ``metric`` in the new run ``entry``: the user's, else its budget's, else the defaults."""
    w = ((entry.get("budget_source") or {}).get("widths") or {}).get(metric) or {}
    return (w.get("rtol", DEFAULT_RTOL) if rtol is None else rtol,
            w.get("atol", DEFAULT_ATOL) if atol is None else atol)


def compare(baseline_dir, new_dir, rtol: float | None = None, atol: float | None = None) -> Comparison:
    """Match the runs of two result folders and list every change (see the module docstring)."""
    rtol, atol = (None if v is None else number(name, v, lo=0.0) for name, v in (("--rtol", rtol), ("--atol", atol)))
    base, new = load_side(baseline_dir), load_side(new_dir)
    by_content = all("match_key" in r for s in (base, new) for r in s.runs.values())
    kb, kn = _keyed(base, by_content), _keyed(new, by_content)
    common = [k for k in kn if k in kb]
    if not common:
        raise CompareInputError(f"no run of {new.path} matches a run of {base.path} (different scenarios, models, "
                                "initial states, steps or durations)")
    changes: list[Change] = []
    pairs = [(k, kb[k], kn[k]) for k in common]
    for _, b, n in pairs:
        rid = n["id"]
        sb, sn = str(b.get("status")), str(n.get("status"))
        if sb != sn:
            worse = _STATUS_RANK.get(sn, 2) > _STATUS_RANK.get(sb, 2)
            changes.append(Change(rid, "status", "status", sb, sn, worse, n.get("reason") or ""))
        wb, wn = b.get("within_budget"), n.get("within_budget")
        if wn is False and wb is not False:
            changes.append(Change(rid, "budget", "budget", wb, wn, True, "outside its budget now"))
        elif wb is False and wn is True:
            changes.append(Change(rid, "budget", "budget", wb, wn, False, "within its budget now"))
        if sb != "ok" or sn != "ok":
            continue
        mb, mn = b.get("metrics") or {}, n.get("metrics") or {}
        bounds = _budget_bounds(n)
        for m in (k for k, d in METRICS.items() if d.better):
            vb, vn = _num(mb.get(m)), _num(mn.get(m))
            if vb is None and vn is None:
                continue
            if vb is None or vn is None:        # a figure that is no longer measured is a loss
                changes.append(Change(rid, "metric", m, vb, vn, vn is None,
                                      "measured in the new run only" if vb is None else "measured in the baseline only"))
                continue
            limit = abs(regression_limit(vb, *_widths(n, m, rtol, atol), METRICS[m].better) - vb)
            sign = 1.0 if METRICS[m].better == "lower" else -1.0
            worse, better = sign * (vn - vb) > limit, sign * (vb - vn) > limit
            over = m in bounds and vn > bounds[m]
            if worse or over:
                note = f"worse by more than {limit:.2g}" if worse else ""
                if over:
                    note = (note + "; " if note else "") + f"over its budget {bounds[m]:.2g}"
                changes.append(Change(rid, "metric", m, vb, vn, True, note))
            elif better:
                changes.append(Change(rid, "metric", m, vb, vn, False, f"better by more than {limit:.2g}"))
    if new.missing:                # an interrupted new folder is never passed off as whole
        changes.append(Change("(folder)", "missing", "complete", True, False, True,
                              f"the new folder is incomplete: no result for {', '.join(new.missing)}"))
    for k, b in kb.items():
        if k not in kn:
            changes.append(Change(b["id"], "missing", "status", str(b.get("status")), "absent", True,
                                  f"run of the baseline absent from {new.path.name}"))
    for k, n in kn.items():
        if k not in kb:
            changes.append(Change(n["id"], "new", "status", "absent", str(n.get("status")), False,
                                  "run not in the baseline"))
    versions: dict[str, tuple[list[str], list[str]]] = {}
    for side, idx in ((base, 0), (new, 1)):
        for r in side.runs.values():
            e = str(r.get("engine"))
            versions.setdefault(e, ([], []))
            v = str(r.get("engine_version"))
            if v not in versions[e][idx]:
                versions[e][idx].append(v)
        rv = side.summary.get("redham_version")
        versions.setdefault("redham", ([], []))
        if rv and str(rv) not in versions["redham"][idx]:
            versions["redham"][idx].append(str(rv))
    return Comparison(base, new, pairs, changes, "content key" if by_content else "name", rtol, atol, versions)


# --------------------------------------------------------------------------- text

def _threshold(c: Comparison) -> str:
    r = f"rtol {c.rtol:g}" if c.rtol is not None else "rtol of each run's budget"
    a = f"atol {c.atol:g}" if c.atol is not None else "atol of each run's budget"
    return (f"{r}, {a} (without a budget rtol {DEFAULT_RTOL:g}, atol {DEFAULT_ATOL:g})"
            if c.rtol is None or c.atol is None else f"{r}, {a}")


def _v(x) -> str:
    if isinstance(x, float):
        return f"{x:.3e}"
    return str(x)


def text_report(c: Comparison) -> list[str]:
    lines = [f"compare {c.baseline.path} -> {c.new.path}: {len(c.pairs)} run(s) matched by {c.matched_by}; "
             f"{_threshold(c)}"]
    vs = []
    for e, (b, n) in c.versions.items():
        vb, vn = ", ".join(b) or "(none)", ", ".join(n) or "(none)"
        vs.append(f"{e} {vb}" if vb == vn else f"{e} {vb} -> {vn}")
    lines.append("versions: " + "; ".join(vs))
    for side, name in ((c.baseline, "baseline"), (c.new, "new")):
        if side.missing:
            lines.append(f"  INCOMPLETE {name} folder {side.path}: {len(side.missing)} planned run(s) have no "
                         f"result: {', '.join(side.missing)}")
    for label, regression in (("REGRESSION", True), ("changed", False)):
        for ch in c.changes:
            if ch.regression == regression:
                lines.append(f"  {label:<10} {ch.run}: {ch.what} {_v(ch.before)} -> {_v(ch.after)}"
                             + (f" ({ch.note})" if ch.note else ""))
    n_reg = len({ch.run for ch in c.regressions})
    lines.append(f"{len(c.regressions)} regression(s) in {n_reg} run(s)" if c.regressions else "no regression")
    return lines


# --------------------------------------------------------------------------- HTML

def _e(x) -> str:
    return html.escape("" if x is None else str(x))


def _change_table(changes: list[Change], table_id: str) -> str:
    if not changes:
        return '<p class="missing">None.</p>'
    rows = []
    for ch in changes:
        rel = ""
        if isinstance(ch.before, float) and isinstance(ch.after, float) and ch.before:
            rel = f"{ch.after / ch.before:.3g}×"
        rows.append(f'<tr class="change {"regression" if ch.regression else "other"}" data-run="{_e(ch.run)}" '
                    f'data-what="{_e(ch.what)}"><td class="runid">{_e(ch.run)}</td><td>{_e(ch.what)}</td>'
                    f"<td class=num>{_e(_v(ch.before))}</td><td class=num>{_e(_v(ch.after))}</td>"
                    f"<td class=num>{_e(rel)}</td><td>{_e(ch.note)}</td></tr>")
    return (f'<div class="tablewrap"><table class="runs" id="{table_id}"><thead><tr><th>run</th><th>what</th>'
            "<th>baseline</th><th>new</th><th>new / baseline</th><th>note</th></tr></thead><tbody>"
            + "".join(rows) + "</tbody></table></div>")


def _versions_table(c: Comparison) -> str:
    rows = []
    for e, (b, n) in c.versions.items():
        changed = b != n
        rows.append(f"<tr><th>{_e(e)}</th><td>{_e(', '.join(b) or '—')}</td><td>{_e(', '.join(n) or '—')}</td>"
                    f"<td>{'changed' if changed else ''}</td></tr>")
    return ('<table class="kv" id="versions"><thead><tr><th>engine</th><th>baseline</th><th>new</th><th></th>'
            "</tr></thead><tbody>" + "".join(rows) + "</tbody></table>")


def _run_figures(k: int, b: dict, n: dict, c: Comparison) -> list:
    """Before/after time series of one moved run: the columns of its moved metrics (else COM and energy),
    three panels to a row."""
    moved = [ch.what for ch in c.changes if ch.run == n["id"] and ch.kind == "metric"]
    metrics = [m for m in dict.fromkeys(moved) if m in METRICS and METRICS[m].series] or ["com_error_max_m",
                                                                                          "energy_drift_rel"]
    before = f"baseline · {b.get('engine')} {b.get('engine_version')}"
    after = f"new · {n.get('engine')} {n.get('engine_version')}"
    frames = []
    for side, entry, name in ((c.baseline, b, before), (c.new, n, after)):
        df = side.timeseries
        if df is not None:
            sub = df[df["run"].astype(str) == entry["id"]].copy()
            sub["run"] = name
            frames.append(sub)
    if not frames:
        return []
    df = pd.concat(frames, ignore_index=True)
    runs = _Runs({"runs": [{"id": before, "engine": b.get("engine"), "status": b.get("status")},
                           {"id": after, "engine": n.get("engine"), "status": n.get("status")}]})
    panels = [(METRICS[m].series, METRICS[m].label, SERIES[METRICS[m].series].log) for m in metrics]
    figs = []
    for j in range(0, len(panels), 3):
        f = _panel_figure(f"fig-run-{k}-{j // 3}", n["id"] if j == 0 else f"{n['id']} (continued)", df, runs,
                          panels[j:j + 3], height=360)
        if f is not None:
            figs.append(f)
    return figs


def render_diff(c: Comparison, plotly_src: str | None = None) -> str:
    """diff.html's text; plotly.js inlined, or loaded from ``plotly_src`` (a path relative to the page)."""
    regs = [ch for ch in c.changes if ch.regression]
    others = [ch for ch in c.changes if not ch.regression and ch.kind in ("status", "budget", "metric")]
    unmatched = [ch for ch in c.changes if ch.kind in ("missing", "new")]
    verdict = (f'<p class="verdict bad">{len(regs)} regression(s) in {len({ch.run for ch in regs})} run(s)</p>'
               if regs else '<p class="verdict good">no regression</p>')
    parts = ["<h1>redham compare</h1>",
             f'<table class="kv"><tr><th>baseline</th><td>{_e(c.baseline.path)}</td></tr>'
             f"<tr><th>new</th><td>{_e(c.new.path)}</td></tr>"
             f"<tr><th>runs matched</th><td>{len(c.pairs)} by {_e(c.matched_by)}</td></tr>"
             f"<tr><th>threshold</th><td>a metric regresses when it is worse by more than max(atol, rtol × "
             f"|baseline|), {_e(_threshold(c))}, or over its budget</td></tr></table>",
             verdict, '<h2 id="versions-h">Versions</h2>', _versions_table(c),
             '<h2 id="regressions-h">Regressions</h2>', _change_table(regs, "regressions"),
             '<h2 id="changes-h">Improvements and other changes</h2>', _change_table(others, "changes"),
             '<h2 id="unmatched-h">Runs on one side only</h2>', _change_table(unmatched, "unmatched"),
             '<h2 id="plots">Before and after</h2>']
    moved = c.moved()
    if not moved:
        parts.append('<p class="missing">No run moved.</p>')
    for k, (_, b, n) in enumerate(moved[:MAX_PLOTS]):
        figs = _run_figures(k, b, n, c)
        if not figs:
            parts.append(f'<p class="missing">{_e(n["id"])}: neither folder has its time series.</p>')
        for f in figs:
            cap = f'<p class="caption">{_e(f.caption)}</p>' if f.caption.strip() else ""
            parts.append(f'<div class="figure" data-figure="{f.id}" data-run="{_e(n["id"])}">{f.html}'
                         '<p class="caption">Solid: baseline; dashed: new. Panel titles are the summary metrics '
                         'whose per-sample series is drawn (the metric is its maximum).</p>' + cap + "</div>")
    if len(moved) > MAX_PLOTS:
        parts.append(f'<p class="missing">{len(moved) - MAX_PLOTS} further moved run(s) not plotted.</p>')
    return page("redham compare", "\n".join(parts), plotly_src)


def write_diff(c: Comparison, out) -> Path:
    """diff.html at ``out``, with one shared plotly.js beside it as report.html has; it replaces only a page
    redham wrote (:func:`redham.harness.folders.write_page`)."""
    return write_page(out, lambda folder: render_diff(c, plotly_asset(folder)), (PLOTLY_ASSET,))


def compare_command(args) -> int:
    """``redham compare`` (redham.harness.cli): print the changes, write the diff report, 1 on a regression."""
    target = check_page(args.output or Path(args.new) / "diff.html")
    c = compare(args.baseline, args.new, rtol=args.rtol, atol=args.atol)
    for line in text_report(c):
        print(line)
    out = write_diff(c, target)
    print(f"wrote {out}")
    return 1 if c.regressions else 0
