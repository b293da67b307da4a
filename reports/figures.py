"""The report's plotly figures: time series, engine-native conservation, slip, tracking, inputs, convergence, speed.

Conventions of the plots: one colour per engine everywhere (:func:`redham.reports.runs.engine_colour`), one line
dash per run of the same engine, time in seconds, log axes for quantities that span decades. On a log axis a
value at or below :data:`LOG_FLOOR` (exact zeros included) is drawn at the floor and the caption says how many
were. Long series are thinned to at most :data:`MAX_POINTS` samples per trace, keeping each bucket's largest
value so peaks survive, and written as float32 (:data:`PLOT_DTYPE`; hovers show 3 or 4 digits).

Curves one cannot tell apart (:func:`_coinciding`: within :data:`COINCIDE` of the panel's height of each other
at nearly every sample, e.g. four first-order runs of one scheme) each carry a marker symbol of their own, staggered along the line so
every one shows; the legend says "identical to <run>" and the caption names each group (:class:`_Traces`).

Each column of timeseries.parquet with a registered meaning (:func:`registered_column`: the per-sample
quantities of :data:`redham.harness.metrics.SERIES`, ``slip_<component>`` and ``input_<k>``) is plotted when
present and has a finite value; a missing one reads "not measured". A column of no registered meaning is never
plotted: the page names it in a note (:func:`unregistered_columns`).

Controlled scenarios (``summary["control"]``, harness/closed_loop.py): the tracking error and V_L are drawn per
run on log axes with the designed rate as a dashed guide. Contact slip (``slip_<component>``) is drawn as |slip|
on a log axis, one panel per component; beside it, a free base's departure from the plane (height, roll, pitch).

Every figure is written with ``include_plotlyjs=False``: the page (:mod:`redham.reports.page`) carries plotly.js.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from redham.harness.metrics import SERIES, metric_label

from .fmt import _e, _finite, _sci
from .load import _control_info, _designed_rate, _fit_window
from .runs import _Palette, _Runs, engine_order_key, engine_styles, study_order_key

LOG_FLOOR = 1e-17          # below double round-off of any relative figure: drawn at the floor
MAX_POINTS = 2000          # per trace; enough for a screen-wide plot
PLOT_DTYPE = np.float32    # the time series as written into the page: half the bytes of float64
SLIP_PREFIX = "slip_"      # slip_<component>: slip speed of that contact row (m/s), signed
SLIP_TITLE = "|slip| at the contact point (m/s)"
INPUT_PREFIX = "input_"    # input_<k>: the k-th control input u_k (a generalised force), signed
GUIDE_COLOUR = "#e7298a"   # the designed-rate guide lines: a colour no engine has
TIME_TITLE = "time t (s)"
COINCIDE = 0.004           # curves closer than this fraction of a panel's height coincide on screen (a line's width)
COINCIDE_APART = 0.02      # ... at all but this fraction of their samples
NATIVE_MARKER = "circle-open"      # engine-native conservation lines
COINCIDE_SYMBOLS = ["square-open", "diamond-open", "triangle-up-open", "x-thin-open", "star-open", "hexagon-open",
                    "cross-thin-open", "pentagon-open", "asterisk-open", "hourglass-open"]


def _thin(t: np.ndarray, y: np.ndarray, n: int = MAX_POINTS, keep_max: bool = True):
    """At most n points: bucket maxima of |y| (log plots) or a plain stride (signed series)."""
    if len(t) <= n:
        return t, y
    if not keep_max:
        idx = np.unique(np.linspace(0, len(t) - 1, n).astype(int))
        return t[idx], y[idx]
    edges = np.linspace(0, len(t), n + 1).astype(int)
    idx = [a + int(np.nanargmax(y[a:b])) if np.isfinite(y[a:b]).any() else a
           for a, b in zip(edges[:-1], edges[1:]) if b > a]
    idx = np.asarray(idx)
    return t[idx], y[idx]


@dataclass
class _Fig:
    id: str
    title: str
    html: str              # plotly div (empty when not measured)
    caption: str = ""


LEGEND_ROW_PX = 900        # a legend row under the panels: the figure's width at a 1024 px window, about
LEGEND_ROW_HEIGHT = 21


def _layout(fig, title: str, height: int = 420) -> None:
    """The common layout: the title, white template, and the legend under the panels in rows, so the panels
    keep the page's width (at 1024 px a legend beside them took 40% of it). The figure is made taller by the
    rows the legend needs at a 1024 px window; plotly makes room for it under the axes."""
    names = [str(t.name) for t in fig.data if t.showlegend is not False and t.name]
    rows = max(1, -(-int(sum(48 + 6.2 * len(n) for n in names)) // LEGEND_ROW_PX))
    fig.update_layout(title=dict(text=title, x=0.01, xanchor="left", font=dict(size=15)),
                      template="plotly_white", height=height + LEGEND_ROW_HEIGHT * rows + 20,
                      margin=dict(l=70, r=20, t=50, b=40), hovermode="closest",
                      legend=dict(font=dict(size=11), orientation="h", x=0, xanchor="left", y=-0.12, yanchor="top"))


def _fig_html(fig, div_id: str) -> str:
    return fig.to_html(full_html=False, include_plotlyjs=False, div_id=div_id,
                       config={"displaylogo": False, "responsive": True})


@dataclass
class _XY:
    """A line to compare with others (:func:`_coinciding`): samples t, y (finite; y > 0 on a log axis)."""

    t: np.ndarray
    y: np.ndarray
    label: str = ""
    data: dict | None = None       # what its figure needs to draw it


@dataclass
class _Curve:
    """One run's samples of one column in one panel, ready to draw (finite, in time order, |y| on a log axis)."""

    rid: str
    key: str               # legend key: the run, plus a kind ("|native") where a panel draws two per run
    row: int
    col: int
    panel: str             # the panel's title, for the caption
    t: np.ndarray
    y: np.ndarray
    log: bool
    name: str              # the legend name
    kind: str              # said after the run id of a panel that draws two curves per run, " (engine-native)"
    markers: str | None = None     # a marker symbol the curve always carries (engine-native lines)
    opacity: float = 1.0


def _coinciding(curves: list, log: bool) -> list[list]:
    """Groups of curves one cannot tell apart on the panel: on their common samples (all of the shorter
    curve's) they differ by more than :data:`COINCIDE` of the panel's height (decades on a log axis) at no more
    than :data:`COINCIDE_APART` of them (where a curve rises steeply two nearly equal curves are apart by more
    at a sample or two, yet drawn on top of each other);
    each group in drawing order, first its leader. ``curves`` have ``t``, ``y`` (:class:`_XY`, :class:`_Curve`)."""
    def val(c):
        return np.log10(c.y) if log else c.y
    vals = [val(c) for c in curves if len(c.y)]
    if len(vals) < 2:
        return []
    allv = np.concatenate(vals)
    span = float(allv.max() - allv.min())
    tol = COINCIDE * span if span > 0 else 0.0
    groups: list[list] = []
    for c in curves:
        for g in groups:
            lead = g[0]
            common, ia, ib = np.intersect1d(np.round(lead.t, 9), np.round(c.t, 9), return_indices=True)
            if len(common) >= 2 and len(common) == min(len(lead.t), len(c.t)) and \
                    float(np.mean(np.abs(val(lead)[ia] - val(c)[ib]) > tol)) <= COINCIDE_APART:
                g.append(c)
                break
        else:
            groups.append([c])
    return [g for g in groups if len(g) > 1]


def _coincide_note(groups: list[tuple[str, str]], panels: list[str]) -> str:
    """The caption sentence naming the coinciding curves: groups = [(panel title, the group's runs in words)], in
    order; a group found in several panels is named once, with them (or "every panel")."""
    if not groups:
        return ""
    where: dict[str, list[str]] = {}
    for panel, labels in groups:
        where.setdefault(labels, []).append(panel)
    parts = []
    for labels, ps in where.items():
        ps = [p for p in dict.fromkeys(ps) if p]
        at = "" if not ps else " (every panel)" if len(panels) > 1 and set(ps) >= set(panels) else \
            f" ({_and(ps)})"
        parts.append(labels + at)
    return (f"Curves that coincide on screen (within {COINCIDE:.1%} of the panel's height at "
            f"{1 - COINCIDE_APART:.0%} of their samples or more) carry a marker symbol per run, staggered so that "
            f"each shows: {'; '.join(parts)}. ")


def _and(names: list[str]) -> str:
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


class _Traces:
    """The run traces of one figure, added panel by panel and drawn together.

    A run whose curve coincides with another run's in some panel (:func:`_coinciding`) gets a marker symbol
    of its own, in every panel of the figure and so in the legend; the legend adds "identical to <run>" when
    it coincides with the same run in every panel it is drawn in, and the caption names every group.
    """

    MARKS = 20             # markers along a line, whatever its length

    def __init__(self, df, runs: _Runs):
        self.df, self.runs = df, runs
        self.curves: list[_Curve] = []
        self.floored = 0
        self._by_run = {str(rid): sub for rid, sub in df.groupby(df["run"].astype(str), sort=False)} \
            if df is not None else {}

    def add(self, column: str, log: bool, row: int = 1, col: int = 1, panel: str = "", name_suffix: str = "",
            kind: str = "", markers: str | None = None, opacity: float = 1.0,
            run_suffix: dict | None = None) -> int:
        """One curve per run of ``column`` in panel (row, col); return how many runs have one.

        ``run_suffix`` (run id -> text) is appended to that run's legend name, after ``name_suffix``.
        """
        added = 0
        for rid in self.runs.ordered(self._by_run):
            sub = self._by_run[rid]
            if column not in sub:
                continue
            y = pd.to_numeric(sub[column], errors="coerce").to_numpy(dtype=float)
            t = pd.to_numeric(sub["t"], errors="coerce").to_numpy(dtype=float)
            ok = np.isfinite(y) & np.isfinite(t)
            if not ok.any():
                continue
            t, y = t[ok], y[ok]
            order = np.argsort(t, kind="stable")
            t, y = t[order], y[order]
            if log:
                y = np.abs(y)
                self.floored += int((y <= LOG_FLOOR).sum())
                y = np.maximum(y, LOG_FLOOR)
            name = rid + name_suffix + (run_suffix or {}).get(rid, "")
            self.curves.append(_Curve(rid, rid + kind, row, col, panel, t, y, log, name, name_suffix,
                                      markers, opacity))
            added += 1
        return added

    def draw(self, fig) -> str:
        """Add the traces to ``fig``; return the caption sentence on coinciding curves ("" if none)."""
        panels: dict[tuple, list[_Curve]] = {}
        for c in self.curves:
            panels.setdefault((c.row, c.col, c.key[len(c.rid):]), []).append(c)
        groups = [g for cs in panels.values() for g in _coinciding(cs, cs[0].log)]
        marked = list(dict.fromkeys(c.key for g in groups for c in g))
        symbol = {k: COINCIDE_SYMBOLS[j % len(COINCIDE_SYMBOLS)] for j, k in enumerate(marked)}
        phase = {k: j / len(marked) for j, k in enumerate(marked)}
        leaders: dict[str, set] = {}        # key -> the leaders it coincides with, one per panel it is drawn in
        for g in groups:
            for c in g[1:]:
                leaders.setdefault(c.key, set()).add(g[0].rid)
        drawn: dict[str, int] = {}
        for c in self.curves:
            drawn[c.key] = drawn.get(c.key, 0) + 1
        in_groups: dict[str, int] = {}
        for g in groups:
            for c in g[1:]:
                in_groups[c.key] = in_groups.get(c.key, 0) + 1
        shown: set = set()
        # the legend by run, then by kind (a run's reference-computed and engine-native lines side by side)
        order = list(self.runs.info)
        kinds = list(dict.fromkeys(c.key[len(c.rid):] for c in self.curves))
        rank = {c.key: 10 * (order.index(c.rid) if c.rid in order else len(order)) + kinds.index(c.key[len(c.rid):])
                for c in self.curves}
        # plain dicts added in one call: a go.Scatter and an add_trace each per curve cost ~5 ms in plotly's
        # validation, a report's seconds; the figure validates the dicts once (the same JSON)
        data, rows, cols = [], [], []
        for c in self.curves:
            sym = c.markers or symbol.get(c.key)
            same = leaders.get(c.key, set())
            note = (f" (identical to {next(iter(same))})" if len(same) == 1 and in_groups.get(c.key) == drawn[c.key]
                    else "")
            t, y = _thin(c.t, c.y, keep_max=c.log)
            t, y = t.astype(PLOT_DTYPE), y.astype(PLOT_DTYPE)      # 7 digits: the page shows 3 or 4
            line = dict(color=self.runs.colour(c.rid), dash=self.runs.dash[c.rid], width=1.8)
            if sym and c.key not in shown:      # the legend entry: a trace of no points, its marker at full size
                data.append(dict(type="scatter", x=[None], y=[None], mode="lines+markers", name=c.name + note,
                                 legendgroup=c.key, legendrank=rank[c.key], opacity=c.opacity, line=line,
                                 hoverinfo="skip", marker=dict(symbol=sym, size=8, color=self.runs.colour(c.rid))))
                rows.append(c.row)
                cols.append(c.col)
                shown.add(c.key)
            tr = dict(type="scatter", x=t, y=y, mode="lines", name=c.name + note, legendgroup=c.key,
                      legendrank=rank[c.key], showlegend=c.key not in shown, opacity=c.opacity, line=line,
                      hovertemplate=f"{_e(c.name)}<br>t = %{{x:.4g}} s<br>%{{y:.3e}}<extra></extra>")
            shown.add(c.key)
            if sym:     # size 0 hides the samples between markers
                every = max(1, len(t) // self.MARKS)
                off = int(phase.get(c.key, 0.0) * every)
                tr.update(mode="lines+markers", marker=dict(
                    symbol=sym, color=self.runs.colour(c.rid), line=dict(width=1.5, color=self.runs.colour(c.rid)),
                    size=[8 if i % every == off else 0 for i in range(len(t))]))
            data.append(tr)
            rows.append(c.row)
            cols.append(c.col)
        if data:
            fig.add_traces(data, rows=rows, cols=cols)
        return _coincide_note([(g[0].panel, _and([c.rid for c in g]) + g[0].kind) for g in groups],
                              list(dict.fromkeys(c.panel for c in self.curves)))


def _floor_note(floored: int) -> str:
    if not floored:
        return ""
    return (f"Log axis: {floored} value(s) at or below {LOG_FLOOR:.0e} (exact zeros included) are drawn at "
            f"{LOG_FLOOR:.0e} so the axis can show them.")


def _has(df, col) -> bool:
    return df is not None and col in df and pd.to_numeric(df[col], errors="coerce").notna().any()


def _panel_figure(fig_id, title, df, runs, panels, log_default=True, height=420) -> _Fig | None:
    """Side-by-side panels sharing the time axis; panels = [(column, subplot title, log)]."""
    panels = [p for p in panels if _has(df, p[0])]
    if not panels:
        return None
    fig = make_subplots(rows=1, cols=len(panels), subplot_titles=[p[1] for p in panels] if len(panels) > 1 else None,
                        horizontal_spacing=0.1 if len(panels) > 1 else 0.0)
    traces = _Traces(df, runs)
    for k, (column, name, log) in enumerate(panels, start=1):
        traces.add(column, log, row=1, col=k, panel=name if len(panels) > 1 else "")
        fig.update_xaxes(title_text=TIME_TITLE, row=1, col=k)
        axis = SERIES[column].axis if column in SERIES else column
        fig.update_yaxes(title_text=axis, type="log" if log else "linear",
                         exponentformat="power", row=1, col=k)
    same = traces.draw(fig)
    _layout(fig, title, height)
    return _Fig(fig_id, title, _fig_html(fig, fig_id), same + _floor_note(traces.floored))


def _native_figure(df, runs) -> _Fig | None:
    """Engine-native against reference-computed conservation, per quantity, for runs with both."""
    quantities = [("energy_error_rel", "energy"), ("momentum_linear_error_rel", "linear momentum"),
                  ("momentum_angular_error_rel", "angular momentum")]
    quantities = [(q, n) for q, n in quantities if _has(df, "native_" + q)]
    if not quantities:
        return None
    native_runs = set()
    for q, _ in quantities:
        native_runs |= set(df.loc[pd.to_numeric(df["native_" + q], errors="coerce").notna(), "run"].astype(str))
    sub = df[df["run"].astype(str).isin(native_runs)]
    fig = make_subplots(rows=1, cols=len(quantities), subplot_titles=[n for _, n in quantities],
                        horizontal_spacing=0.08)
    traces = _Traces(sub, runs)
    for k, (q, name) in enumerate(quantities, start=1):
        if q in sub:
            traces.add(q, True, row=1, col=k, panel=name, name_suffix=" (reference-computed)", kind="|ref")
        traces.add("native_" + q, True, row=1, col=k, panel=name, name_suffix=" (engine-native)", kind="|native",
                   markers=NATIVE_MARKER, opacity=0.75)
        fig.update_xaxes(title_text=TIME_TITLE, row=1, col=k)
        fig.update_yaxes(title_text=SERIES[q].axis, type="log", exponentformat="power", row=1, col=k)
    same = traces.draw(fig)
    title = "Engine-native vs reference-computed conservation"
    _layout(fig, title, 440)
    cap = ("Lines without open circles: energy and momentum computed by the reference from the engine's normalized "
           "state; lines with open circles: the engine's own API (same colour and dash per run). Disagreement "
           "between them is a finding about the adapter, not noise. " + same + _floor_note(traces.floored))
    return _Fig("fig-native", title, _fig_html(fig, "fig-native"), cap)


def _slip_title(column: str) -> str:
    return column[len(SLIP_PREFIX):].replace("_", " ")


def _slip_figure(df, runs) -> _Fig | None:
    """|slip| per contact component, one panel each on its own log axis (rolling slip ~1e-8 m/s and
    sliding ~1e-4 m/s differ by decades; a shared linear axis would show the first as zero)."""
    cols = [c for c in (df.columns if df is not None else []) if str(c).startswith(SLIP_PREFIX) and _has(df, c)]
    if not cols:
        return None
    fig = make_subplots(rows=1, cols=len(cols), subplot_titles=[_slip_title(c) for c in cols],
                        horizontal_spacing=0.07)
    traces = _Traces(df, runs)
    below_initial = below_later = 0
    t_all = pd.to_numeric(df["t"], errors="coerce").to_numpy(dtype=float)
    first = pd.Series(t_all).groupby(df["run"].astype(str).to_numpy()).transform("min").to_numpy() == t_all
    for k, c in enumerate(cols, start=1):
        traces.add(c, True, row=1, col=k, panel=_slip_title(c))
        fig.update_xaxes(title_text=TIME_TITLE, row=1, col=k)
        fig.update_yaxes(type="log", exponentformat="power", row=1, col=k)
        # The axis spans the samples after each run's first: the initial state rolls without slipping, so its
        # slip is round-off (or an exact zero) and would spend most of the axis on one sample per run.
        y = np.abs(pd.to_numeric(df[c], errors="coerce").to_numpy(dtype=float))
        later = np.isfinite(y) & ~first & (y > LOG_FLOOR)
        if later.any():
            lo, hi = float(np.log10(y[later].min())) - 0.3, float(np.log10(np.nanmax(y))) + 0.3
            fig.update_yaxes(range=[lo, hi], row=1, col=k)
            off = np.isfinite(y) & (np.maximum(y, LOG_FLOOR) < 10 ** lo)
            below_initial += int((off & first).sum())
            below_later += int((off & ~first).sum())
    same = traces.draw(fig)
    fig.update_yaxes(title_text=SLIP_TITLE, row=1, col=1)
    title = "Slip at the wheel-ground contact over time (one panel per component)"
    _layout(fig, title, 400)
    no_slip = [rid for rid in runs.ordered(df["run"].unique())
               if not any(_has(df[df["run"].astype(str) == rid], c) for c in cols)]
    cap = ("Log axes of |slip| (the sign is dropped), each panel scaled to its own component: the velocity of the "
           "contact point along the wheel axle (lateral) and along the rolling direction of each wheel, zero for "
           "rolling without slipping. " + same)
    if below_initial or below_later:
        cap += (f"Each axis spans the samples after a run's first: {below_initial + below_later} sample(s) lie "
                "below it" + (f" ({below_initial} of them at a run's first sample, the initial state)"
                              if below_initial else "") + ", where the line leaves the bottom edge. ")
    if no_slip:
        cap += f"No slip series for {', '.join(no_slip)} (the ideal rolling constraint holds by construction). "
    return _Fig("fig-slip", title, _fig_html(fig, "fig-slip"), cap + _floor_note(traces.floored))


def _departure_figure(df, runs) -> _Fig | None:
    """The free base's height, roll and pitch off the reference's plane, drawn after the slip: together they
    say how well an engine's contact realises rolling on the plane.  Log axes of the magnitudes, as for the
    slip: the engines' departures differ by decades (rigid contact ~1e-8, compliant ~1e-6)."""
    if df is None or "t" not in df:
        return None
    # every run starts on the plane: its first sample is an exact zero, which a log axis would stretch to the floor
    t = pd.to_numeric(df["t"], errors="coerce")
    later = t.to_numpy() != t.groupby(df["run"].astype(str).to_numpy()).transform("min").to_numpy()
    f = _panel_figure("fig-departure", "Departure of the base from the plane over time", df[later], runs,
                      [("base_height_m", "|height z| (m)", True), ("base_roll_rad", "|roll| (rad)", True),
                       ("base_pitch_rad", "|pitch| (rad)", True)], height=400)
    if f is not None:
        f.caption = ("The engine model's base is free and the ground carries it through contact; the reference "
                     "holds it on the plane (height, roll and pitch zero). Log axes of the magnitudes (the sign is "
                     "dropped; the height, the axle midpoint's, is negative where the contact's compliance lets "
                     "the base sink; every run starts on the plane, at zero: that first sample is not drawn). " + f.caption)
    return f


def _anchor_run(summary: dict, df, runs: _Runs, column: str) -> str | None:
    """The run the designed-rate guide passes through: the truth of the summary, else a reference, else the first."""
    have = [rid for rid in runs.ordered(df["run"].unique()) if _has(df[df["run"].astype(str) == rid], column)]
    for rid in ((summary.get("momentum") or {}).get("truth"), "reference-reduced", "reference-full"):
        if rid in have:
            return rid
    return have[0] if have else None


def _tracking_figure(df, runs: _Runs, summary: dict) -> _Fig | None:
    """Tracking error and V_L per run on log axes, with the designed rate drawn as a dashed guide.

    The guide is ``e_a(t0) exp(-rate (t - t0))`` through the anchor run a (:func:`_anchor_run`) at the start t0
    of the rate-fit window; on the V_L panel ``V_a(t0) exp(-2 rate (t - t0))`` (V_L is quadratic in the errors).
    """
    panels = [(c, n) for c, n in (("tracking_error", "tracking error"), ("lyapunov", "Lyapunov function V_L"))
              if _has(df, c)]
    if not panels:
        return None
    rate = _designed_rate(summary)
    t0, t1 = _fit_window(summary)
    t_all = pd.to_numeric(df["t"], errors="coerce")
    t_end = float(t_all.max()) if t_all.notna().any() else None
    fig = make_subplots(rows=1, cols=len(panels), subplot_titles=[n for _, n in panels] if len(panels) > 1 else None,
                        horizontal_spacing=0.1 if len(panels) > 1 else 0.0)
    traces = _Traces(df, runs)
    fitted = {rid: _finite((r.get("metrics") or {}).get("tracking_decay_rate")) for rid, r in runs.info.items()}
    guide_from = None
    guides = []
    for k, (column, name) in enumerate(panels, start=1):
        traces.add(column, True, row=1, col=k, panel=name if len(panels) > 1 else "",
                   run_suffix={rid: f" (fit {v:.3g}/s)" for rid, v in fitted.items() if v is not None})
        fig.update_xaxes(title_text=TIME_TITLE, row=1, col=k)
        fig.update_yaxes(title_text=SERIES[column].axis, type="log", exponentformat="power", row=1, col=k)
        if t0 is not None and t_end is not None and (t1 or t_end) > t0:
            note = dict(annotation_text="rate-fit window", annotation_position="top left",
                        annotation_font=dict(size=11, color="#555")) if k == 1 else {}
            fig.add_vrect(x0=t0, x1=t1 or t_end, row=1, col=k, fillcolor="#9aa5b1", opacity=0.12, line_width=0,
                          layer="below", **note)
        anchor = _anchor_run(summary, df, runs, column)
        if rate is None or anchor is None or t_end is None:
            continue
        sub = df[df["run"].astype(str) == anchor]
        ts = pd.to_numeric(sub["t"], errors="coerce").to_numpy(dtype=float)
        ys = np.abs(pd.to_numeric(sub[column], errors="coerce").to_numpy(dtype=float))
        ok = np.isfinite(ts) & np.isfinite(ys) & (ys > LOG_FLOOR)
        if ok.sum() < 2:
            continue
        ts, ys = ts[ok], ys[ok]
        order = np.argsort(ts)
        ts, ys = ts[order], ys[order]
        ta = t0 if t0 is not None and ts[0] <= t0 <= ts[-1] else float(ts[0])
        ya = float(np.exp(np.interp(ta, ts, np.log(ys))))
        r = rate * (2 if column == "lyapunov" else 1)
        tg = np.linspace(ta, t_end, 50)
        sym = "V" if column == "lyapunov" else "e"
        label = (f"designed rate {rate:.3g}/s: {sym}(t0)·exp(−{'2·' if column == 'lyapunov' else ''}{rate:.3g}(t−t0))")
        guides.append((go.Scatter(x=tg, y=ya * np.exp(-r * (tg - ta)), mode="lines", legendgroup="guide",
                                  name=f"designed rate {rate:.3g}/s (dashed; 2× on V_L)", showlegend=guide_from is None,
                                  line=dict(color=GUIDE_COLOUR, dash="dash", width=2), opacity=0.85,
                                  hovertemplate=f"{_e(label)}<br>t = %{{x:.4g}} s<br>%{{y:.3e}}<extra></extra>"), k))
        guide_from = (anchor, ta)
    same = traces.draw(fig)
    for g, k in guides:         # over the runs' lines
        fig.add_trace(g, row=1, col=k)
    title = "Output tracking: error and Lyapunov function (log axes)"
    _layout(fig, title, 440)
    cap = ("One line per run; the legend gives each run's fitted decay rate (minus the least-squares slope of "
           "log(tracking error) over the shaded rate-fit window). ")
    if guide_from is not None:
        cap += (f"Dashed: the designed rate {rate:.3g}/s (slowest real part of the designed roots) through "
                f"{guide_from[0]} at t0 = {guide_from[1]:.3g} s; on the V_L panel twice that rate, since V_L is "
                "quadratic in the errors. A run whose line runs parallel to the dashed one decays at the designed "
                "rate. ")
    elif rate is None:
        cap += "No designed rate recorded (summary.json has no control section), so no guide line. "
    cap += ("Tracking error: |r − γ| (m) for a position output; for an SE(3) or SO(3) output "
            "√(|ρ|² + L²|φ|²) with (ρ, φ) = exp⁻¹(r⁻¹γ) and L the report length, a radian counted as L metres. ")
    return _Fig("fig-tracking", title, _fig_html(fig, "fig-tracking"), cap + same + _floor_note(traces.floored))


def _input_columns(df) -> list[str]:
    cols = [c for c in (df.columns if df is not None else [])
            if str(c).startswith(INPUT_PREFIX) and registered_column(c) and _has(df, c)]
    return sorted(cols, key=lambda c: int(str(c)[len(INPUT_PREFIX):]))


def _inputs_figure(df, runs: _Runs, summary: dict) -> _Fig | None:
    """The control inputs u_k (one panel each, linear: they are signed) and the references' dissipation."""
    panels = [(c, f"u_{str(c)[len(INPUT_PREFIX):]}") for c in _input_columns(df)]
    if _has(df, "dissipation"):
        panels.append(("dissipation", "dissipation ∫₀ᵗ v_eᵀ K_D v_e dt"))
    if not panels:
        return None
    ncol = min(4, len(panels))
    nrow = -(-len(panels) // ncol)
    fig = make_subplots(rows=nrow, cols=ncol, subplot_titles=[n for _, n in panels], horizontal_spacing=0.06,
                        vertical_spacing=0.16 if nrow > 1 else 0.0)
    traces = _Traces(df, runs)
    for j, (column, name) in enumerate(panels):
        row, col = j // ncol + 1, j % ncol + 1
        traces.add(column, False, row=row, col=col, panel=name)
        fig.update_xaxes(title_text=TIME_TITLE if row == nrow or j + ncol >= len(panels) else None, row=row, col=col)
        fig.update_yaxes(exponentformat="power", row=row, col=col)
    same = traces.draw(fig)
    title = "Control inputs u(t)" + (" and dissipation" if _has(df, "dissipation") else "")
    _layout(fig, title, 130 + 270 * nrow)
    inputs = _control_info(summary).get("inputs")
    cap = ("Linear axes: each input is a generalised force on its joint coordinate (signed)"
           + (f"; inputs: {inputs}" if inputs else "") + ". Engines hold each input over a control period "
           "(steps), the references evaluate it continuously. " + same)
    if _has(df, "dissipation"):
        cap += ("Dissipation ∫₀ᵗ v_eᵀ K_D v_e dt is recorded for the references only; V_L(t) plus it equals V_L(0) "
                "up to the integrator's error.")
    return _Fig("fig-inputs", title, _fig_html(fig, "fig-inputs"), cap)


def _floored_markers(fig, x, y_raw, colour, name):
    """Points at or below the floor: an open down-triangle at the floor (the line skips them)."""
    low = np.abs(y_raw) <= LOG_FLOOR
    if low.any():
        fig.add_trace(go.Scatter(x=x[low], y=np.full(int(low.sum()), LOG_FLOOR), mode="markers", showlegend=False,
                                 legendgroup=name, marker=dict(symbol="triangle-down-open", size=11, color=colour),
                                 hovertemplate=f"{_e(name)}<br>at or below {LOG_FLOOR:.0e}<extra></extra>"))
    return int(low.sum())


def _convergence_figure(summary, palette: _Palette) -> _Fig | None:
    conv = summary.get("convergence")
    if not isinstance(conv, list) or not conv:
        return None
    fig = go.Figure()
    metrics_used = set()
    floored = 0
    conv = sorted((c for c in conv if isinstance(c, dict)), key=study_order_key)
    lines: list[_XY] = []
    for c, (dash, marker) in zip(conv, engine_styles([str(c.get("engine")) for c in conv])):
        dts = [_finite(x) for x in c.get("dts") or []]
        errs = [_finite(x) for x in c.get("errors") or []]
        pts = [(d, e) for d, e in zip(dts, errs) if d is not None and d > 0 and e is not None]
        if not pts:
            continue
        metrics_used.add(str(c.get("metric", "com_error_max_m")))
        d, e_raw = map(np.asarray, zip(*pts))
        e = np.where(np.abs(e_raw) <= LOG_FLOOR, np.nan, np.abs(e_raw))    # floored: a triangle, no line
        p = _finite(c.get("fitted_order"))
        nominal = c.get("nominal_order")
        slope = f"slope {p:.2f}" if p is not None else "slope not measurable"
        if nominal is not None:
            slope += f", nominal {nominal}"
        label = f"{c.get('engine')} {c.get('integrator', '')}"
        ok = np.isfinite(e)
        lines.append(_XY(d[ok], e[ok], label, dict(c=c, d=d, e=e, e_raw=e_raw, dash=dash, marker=marker,
                                                   name=f"{label}: {slope}")))
    groups = _coinciding(lines, True)
    nested = {id(x): k for g in groups for k, x in enumerate(g)}       # k-th of its group: a larger open marker
    leader = {id(x): g[0].label for g in groups for x in g[1:]}
    for x in lines:
        c, engine, k = x.data["c"], str(x.data["c"].get("engine")), nested.get(id(x))
        name = x.data["name"] + (f" (identical to {leader[id(x)]})" if id(x) in leader else "")
        fig.add_trace(go.Scatter(
            x=x.data["d"], y=x.data["e"], mode="lines+markers", name=name, legendgroup=name,
            line=dict(color=palette(engine), dash=x.data["dash"], width=1.8),
            marker=dict(symbol=x.data["marker"] + ("" if k is None else "-open"), size=8 + 4 * (k or 0),
                        color=palette(engine), line=dict(width=1.5, color=palette(engine))),
            hovertemplate=f"{_e(engine)} {_e(c.get('integrator'))}<br>dt = %{{x:.3g}} s<br>error %{{y:.3e}}<extra></extra>"))
        floored += _floored_markers(fig, x.data["d"], x.data["e_raw"], palette(engine), name)
    same = ("" if not groups else "Studies that coincide on screen are drawn with nested open markers: "
            + "; ".join(_and([x.label for x in g]) for g in groups) + ". ")
    if not fig.data:
        return None
    metric = metrics_used.pop() if len(metrics_used) == 1 else "error"
    fig.update_xaxes(title_text="step dt (s)", type="log", exponentformat="power")
    fig.update_yaxes(title_text=metric_label(metric), type="log", exponentformat="power")
    title = "Convergence: error vs step (log–log)"
    _layout(fig, title, 460)
    cap = ("Slope = fitted order of log(error) against log(dt), over steps whose errors lie well above the "
           "reference's own error and below instability (docs/design.md); see the table below for each fit's note. "
           + same + _floor_note(floored) + (" They are marked with open down-triangles." if floored else ""))
    return _Fig("fig-convergence", title, _fig_html(fig, "fig-convergence"), cap)


def _speed_figure(summary, palette: _Palette) -> _Fig | None:
    sa = summary.get("speed_accuracy")
    if not isinstance(sa, list) or not sa:
        return None
    groups: dict[tuple, list] = {}
    for s in sa:
        if not isinstance(s, dict):
            continue
        x, y = _finite(s.get("wall_time_per_sim_s")), _finite(s.get("com_error_max_m"))
        if x is None or y is None or x <= 0:
            continue
        groups.setdefault((str(s.get("engine")), str(s.get("integrator"))), []).append((x, y, s.get("dt")))
    if not groups:
        return None
    fig = go.Figure()
    floored = 0
    keys = sorted(groups, key=lambda k: (engine_order_key(k[0]), k[1]))
    for (engine, integ), (dash, marker) in zip(keys, engine_styles([e for e, _ in keys])):
        pts = sorted(groups[(engine, integ)], key=lambda p: p[0])
        x = np.array([p[0] for p in pts])
        y_raw = np.array([p[1] for p in pts])
        y = np.where(np.abs(y_raw) <= LOG_FLOOR, np.nan, np.abs(y_raw))    # floored: a triangle, no line
        fig.add_trace(go.Scatter(
            x=x, y=y, mode="lines+markers", name=f"{engine} {integ}", legendgroup=f"{engine} {integ}",
            text=[f"dt = {_sci(p[2])} s" for p in pts],
            line=dict(color=palette(engine), dash=dash, width=1.2),
            marker=dict(symbol=marker, size=9, color=palette(engine)),
            hovertemplate=f"{_e(engine)} {_e(integ)}<br>%{{text}}<br>wall %{{x:.3g}} s per sim s<br>COM error %{{y:.3e}} m<extra></extra>"))
        floored += _floored_markers(fig, x, y_raw, palette(engine), f"{engine} {integ}")
    fig.update_xaxes(title_text="engine stepping wall time per simulated second (s/s)", type="log",
                     exponentformat="power")
    fig.update_yaxes(title_text="COM error max vs reference (m)", type="log", exponentformat="power")
    title = "Speed vs accuracy (log–log; lower left is better)"
    _layout(fig, title, 460)
    return _Fig("fig-speed-accuracy", title, _fig_html(fig, "fig-speed-accuracy"),
                "One point per (engine, integrator, dt); hover for the step. The wall time is the engine's "
                "stepping only (redham's own time excluded, see the run table). " + _floor_note(floored)
                + (" They are marked with open down-triangles." if floored else ""))


def _timeseries_figures(df, runs, summary: dict | None = None) -> tuple[list[_Fig], list[str], list[str]]:
    """All per-sample plots present in the timeseries; also the names of the ones not measured and the
    columns not plotted (:func:`unregistered_columns`)."""
    summary = summary or {}
    figs: list[_Fig] = []
    missing: list[str] = []

    def add(f, name):
        (figs.append(f) if f is not None else missing.append(name))

    add(_panel_figure("fig-energy", "Relative energy error vs time", df, runs,
                      [("energy_error_rel", "energy (reference-computed)", True)]), "energy error")
    add(_panel_figure("fig-momentum", "Momentum error vs time", df, runs,
                      [("momentum_linear_error_rel", "linear momentum", True),
                       ("momentum_angular_error_rel", "angular momentum about the world origin", True)]),
        "momentum error")
    add(_panel_figure("fig-trajectory", "Trajectory error vs the reference", df, runs,
                      [("com_error_m", "COM position", True), ("orientation_error_rad", "link orientation", True)]),
        "COM and orientation error")
    add(_native_figure(df, runs), "engine-native conservation")
    f = _panel_figure("fig-constraint", "Nonholonomic constraint violation vs time", df, runs,
                      [("constraint_violation", "constraint residual", True)])
    if f is not None and any(str(c).startswith(SLIP_PREFIX) for c in df.columns):
        f.caption = ("The residual of the ideal rolling constraint evaluated on each run's state; for an engine with "
                     "wheel-ground contact it is the largest |slip| component of the plot below. " + f.caption)
    add(f, "constraint violation")
    add(_slip_figure(df, runs), "wheel slip")
    f = _departure_figure(df, runs)
    if f is not None:           # only a free base departs from the plane: its absence is not "not measured"
        figs.append(f)
    add(_tracking_figure(df, runs, summary), "tracking error and Lyapunov function")
    f = _inputs_figure(df, runs, summary)
    if f is not None:           # only controlled runs have inputs: their absence is not "not measured"
        figs.append(f)
    if _control_info(summary):      # a controlled scenario: its tracking leads the time series
        lead = {"fig-tracking": 0, "fig-inputs": 1}
        figs.sort(key=lambda f: lead.get(f.id, len(lead)))
    return figs, missing, unregistered_columns(df)


def registered_column(column) -> bool:
    """A per-sample quantity with a registered meaning: :data:`SERIES`, ``slip_<component>``, ``input_<k>``."""
    c = str(column)
    return c in SERIES or c.startswith(SLIP_PREFIX) or (c.startswith(INPUT_PREFIX) and c[len(INPUT_PREFIX):].isdigit())


def unregistered_columns(df) -> list[str]:
    """The columns of a timeseries with no registered meaning: never plotted, named in a note instead."""
    return [str(c) for c in df.columns if c not in ("run", "t") and not registered_column(c)]
