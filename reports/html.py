"""report.html from a result folder alone: run table, plots, joint support, versions, machine, command.

The report reads only what docs/design.md puts in a result folder:

- ``summary.json`` (required): ``runs`` and, when present, ``scales``, ``model``, ``momentum``,
  ``command``, ``convergence``, ``speed_accuracy``, ``joint_support``, ``versions``, ``machine``.
- ``timeseries.parquet`` (optional): columns ``run``, ``t`` and any subset of :data:`SERIES`,
  ``slip_<component>`` and ``input_<k>``. Each column is plotted when present and has a finite
  value; a missing one reads "not measured"; a column of no known meaning is plotted under its
  own name.

Conventions of the plots: one colour per engine everywhere (:func:`engine_colour`), one line
dash per run of the same engine, time in seconds, log axes for quantities that span decades.
On a log axis a value at or below :data:`LOG_FLOOR` (exact zeros included) is drawn at the
floor and the caption says how many were. Long series are thinned to at most
:data:`MAX_POINTS` samples per trace, keeping each bucket's largest value so peaks survive.

Controlled scenarios (``summary["control"]``, harness/closed_loop.py): a Control section says how
the loop is closed (the references evaluate the control continuously inside the right-hand side,
the engines hold it over each control period, zero-order hold) and lists the gains, roots,
designed rate and rate-fit window; the tracking error and V_L are drawn per run on log axes with
the designed rate as a dashed guide. Contact slip (``slip_<component>``) is drawn as |slip| on a
log axis, one panel per component. A budget key ending in ``_min`` is a lower bound on the metric
named without the suffix (:func:`_budget_text`).

plotly.js is embedded once, inline, so the page opens offline; every figure is written with
``include_plotlyjs=False``.
"""
from __future__ import annotations

import html
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from redham.harness.metrics import METRICS, SERIES, metric_label
from redham.harness.results import atomic_write

LOG_FLOOR = 1e-17          # below double round-off of any relative figure: drawn at the floor
MAX_POINTS = 2000          # per trace; enough for a screen-wide plot

SLIP_PREFIX = "slip_"      # slip_<component>: slip speed of that contact row (m/s), signed
SLIP_TITLE = "|slip| at the contact point (m/s)"
INPUT_PREFIX = "input_"    # input_<k>: the k-th control input u_k (a generalised force), signed
GUIDE_COLOUR = "#e7298a"   # the designed-rate guide lines: a colour no engine has
TIME_TITLE = "time t (s)"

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


# ---------------------------------------------------------------------------------------------
# small helpers

def _e(x) -> str:
    return html.escape("" if x is None else str(x))


def _sci(x, digits: int = 2) -> str:
    if x is None or isinstance(x, bool):
        return "—"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return _e(x)
    if not np.isfinite(v):
        return _e(str(v))
    return f"{v:.{digits}e}"


def _order_one(key: str) -> bool:
    """An O(1) figure (a rate, a time), shown with 3 significant digits rather than in e-notation."""
    return key in METRICS and METRICS[key].order_one


def _g3(x) -> str:
    v = _finite(x)
    return "—" if v is None else f"{v:.3g}"


def _finite(x) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) else None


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


# ---------------------------------------------------------------------------------------------
# figures

@dataclass
class _Fig:
    id: str
    title: str
    html: str              # plotly div (empty when not measured)
    caption: str = ""


def _base_layout(title: str, height: int = 420) -> dict:
    return dict(title=dict(text=title, x=0.01, xanchor="left", font=dict(size=15)),
                template="plotly_white", height=height, margin=dict(l=70, r=20, t=50, b=55),
                legend=dict(font=dict(size=11), orientation="v", x=1.02, y=1, xanchor="left"),
                hovermode="closest")


def _fig_html(fig, div_id: str) -> str:
    return fig.to_html(full_html=False, include_plotlyjs=False, div_id=div_id,
                       config={"displaylogo": False, "responsive": True})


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


def _series_traces(df, runs: _Runs, column: str, log: bool, row=None, col=None, fig=None,
                   shown: set | None = None, name_suffix: str = "", legend_key: str = "",
                   markers: str | None = None, opacity: float = 1.0,
                   run_suffix: dict | None = None) -> tuple[int, int]:
    """Add one trace per run of `column`; return (traces added, samples drawn at the floor).

    ``run_suffix`` (run id -> text) is appended to that run's legend name, after ``name_suffix``.
    """
    import plotly.graph_objects as go
    added = floored = 0
    for rid in runs.ordered(df["run"].unique()):
        sub = df[df["run"].astype(str) == rid]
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
            floored += int((y <= LOG_FLOOR).sum())
            y = np.maximum(y, LOG_FLOOR)
        t, y = _thin(t, y, keep_max=log)
        key = rid + legend_key
        show = shown is None or key not in shown
        if shown is not None:
            shown.add(key)
        name = rid + name_suffix + (run_suffix or {}).get(rid, "")
        tr = go.Scatter(x=t, y=y, mode="lines", name=name, legendgroup=key, showlegend=show,
                        line=dict(color=runs.colour(rid), dash=runs.dash[rid], width=1.8), opacity=opacity,
                        hovertemplate=f"{_e(name)}<br>t = %{{x:.4g}} s<br>%{{y:.3e}}<extra></extra>")
        if markers:     # about 20 markers along the line, whatever its length (size 0 hides the rest)
            every = max(1, len(t) // 20)
            tr.update(mode="lines+markers", marker=dict(symbol=markers, color=runs.colour(rid),
                                                        size=[7 if i % every == 0 else 0 for i in range(len(t))]))
        if row is None:
            fig.add_trace(tr)
        else:
            fig.add_trace(tr, row=row, col=col)
        added += 1
    return added, floored


def _floor_note(floored: int) -> str:
    if not floored:
        return ""
    return (f"Log axis: {floored} value(s) at or below {LOG_FLOOR:.0e} (exact zeros included) are drawn at "
            f"{LOG_FLOOR:.0e} so the axis can show them.")


def _has(df, col) -> bool:
    return df is not None and col in df and pd.to_numeric(df[col], errors="coerce").notna().any()


def _panel_figure(fig_id, title, df, runs, panels, log_default=True, height=420) -> _Fig | None:
    """Side-by-side panels sharing the time axis; panels = [(column, subplot title, log)]."""
    from plotly.subplots import make_subplots
    panels = [p for p in panels if _has(df, p[0])]
    if not panels:
        return None
    fig = make_subplots(rows=1, cols=len(panels), subplot_titles=[p[1] for p in panels] if len(panels) > 1 else None,
                        horizontal_spacing=0.1 if len(panels) > 1 else 0.0)
    shown: set = set()
    floored = 0
    for k, (column, _, log) in enumerate(panels, start=1):
        _, f = _series_traces(df, runs, column, log, row=1, col=k, fig=fig, shown=shown)
        floored += f
        fig.update_xaxes(title_text=TIME_TITLE, row=1, col=k)
        axis = SERIES[column].axis if column in SERIES else column
        fig.update_yaxes(title_text=axis, type="log" if log else "linear",
                         exponentformat="power", row=1, col=k)
    fig.update_layout(**_base_layout(title, height))
    return _Fig(fig_id, title, _fig_html(fig, fig_id), _floor_note(floored))


def _native_figure(df, runs) -> _Fig | None:
    """Engine-native against reference-computed conservation, per quantity, for runs with both."""
    from plotly.subplots import make_subplots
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
    shown: set = set()
    floored = 0
    for k, (q, _) in enumerate(quantities, start=1):
        if q in sub:
            _, f = _series_traces(sub, runs, q, True, row=1, col=k, fig=fig, shown=shown,
                                  name_suffix=" (reference-computed)", legend_key="|ref")
            floored += f
        _, f = _series_traces(sub, runs, "native_" + q, True, row=1, col=k, fig=fig, shown=shown,
                              name_suffix=" (engine-native)", legend_key="|native", markers="circle-open",
                              opacity=0.75)
        floored += f
        fig.update_xaxes(title_text=TIME_TITLE, row=1, col=k)
        fig.update_yaxes(title_text=SERIES[q].axis, type="log", exponentformat="power", row=1, col=k)
    title = "Engine-native vs reference-computed conservation"
    fig.update_layout(**_base_layout(title, 440))
    cap = ("Plain lines: energy and momentum computed by the reference from the engine's normalized state; "
           "lines with open circles: the engine's own API (same colour and dash per run). Disagreement "
           "between them is a finding about the adapter, not noise. "
           + _floor_note(floored))
    return _Fig("fig-native", title, _fig_html(fig, "fig-native"), cap)


def _slip_figure(df, runs) -> _Fig | None:
    """|slip| per contact component, one panel each on its own log axis (rolling slip ~1e-8 m/s and
    sliding ~1e-4 m/s differ by decades; a shared linear axis would show the first as zero)."""
    from plotly.subplots import make_subplots
    cols = [c for c in (df.columns if df is not None else []) if str(c).startswith(SLIP_PREFIX) and _has(df, c)]
    if not cols:
        return None
    fig = make_subplots(rows=1, cols=len(cols), subplot_titles=[c[len(SLIP_PREFIX):].replace("_", " ") for c in cols],
                        horizontal_spacing=0.07)
    shown: set = set()
    floored = below_initial = below_later = 0
    t_all = pd.to_numeric(df["t"], errors="coerce").to_numpy(dtype=float)
    first = pd.Series(t_all).groupby(df["run"].astype(str).to_numpy()).transform("min").to_numpy() == t_all
    for k, c in enumerate(cols, start=1):
        _, f = _series_traces(df, runs, c, True, row=1, col=k, fig=fig, shown=shown)
        floored += f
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
    fig.update_yaxes(title_text=SLIP_TITLE, row=1, col=1)
    title = "Slip at the wheel-ground contact over time (one panel per component)"
    fig.update_layout(**_base_layout(title, 400))
    no_slip = [rid for rid in runs.ordered(df["run"].unique())
               if not any(_has(df[df["run"].astype(str) == rid], c) for c in cols)]
    cap = ("Log axes of |slip| (the sign is dropped), each panel scaled to its own component: the velocity of the "
           "contact point along the wheel axle (lateral) and along the rolling direction of each wheel, zero for "
           "rolling without slipping. ")
    if below_initial or below_later:
        cap += (f"Each axis spans the samples after a run's first: {below_initial + below_later} sample(s) lie "
                "below it" + (f" ({below_initial} of them at a run's first sample, the initial state)"
                              if below_initial else "") + ", where the line leaves the bottom edge. ")
    if no_slip:
        cap += f"No slip series for {', '.join(no_slip)} (the ideal rolling constraint holds by construction). "
    return _Fig("fig-slip", title, _fig_html(fig, "fig-slip"), cap + _floor_note(floored))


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
        for r in summary.get("runs", []):
            w = (r.get("metrics") or {}).get("tracking_fit_window_s") if isinstance(r, dict) else None
            if isinstance(w, (list, tuple)) and w:
                break
        else:
            return None, None
    return _finite(w[0]), (_finite(w[1]) if len(w) > 1 else None)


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
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots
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
    shown: set = set()
    floored = 0
    fitted = {rid: _finite((r.get("metrics") or {}).get("tracking_decay_rate")) for rid, r in runs.info.items()}
    guide_from = None
    for k, (column, _) in enumerate(panels, start=1):
        _, f = _series_traces(df, runs, column, True, row=1, col=k, fig=fig, shown=shown,
                              run_suffix={rid: f" (fit {v:.3g}/s)" for rid, v in fitted.items() if v is not None})
        floored += f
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
        fig.add_trace(go.Scatter(x=tg, y=ya * np.exp(-r * (tg - ta)), mode="lines", legendgroup="guide",
                                 name=f"designed rate {rate:.3g}/s (dashed; 2× on V_L)", showlegend=guide_from is None,
                                 line=dict(color=GUIDE_COLOUR, dash="dash", width=2), opacity=0.85,
                                 hovertemplate=f"{_e(label)}<br>t = %{{x:.4g}} s<br>%{{y:.3e}}<extra></extra>"),
                      row=1, col=k)
        guide_from = (anchor, ta)
    title = "Output tracking: error and Lyapunov function (log axes)"
    entries = sum(1 for tr in fig.data if tr.showlegend is not False)
    fig.update_layout(**_base_layout(title, max(440, 150 + 30 * entries)))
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
    return _Fig("fig-tracking", title, _fig_html(fig, "fig-tracking"), cap + _floor_note(floored))


def _input_columns(df) -> list[str]:
    cols = [c for c in (df.columns if df is not None else [])
            if str(c).startswith(INPUT_PREFIX) and str(c)[len(INPUT_PREFIX):].isdigit() and _has(df, c)]
    return sorted(cols, key=lambda c: int(str(c)[len(INPUT_PREFIX):]))


def _inputs_figure(df, runs: _Runs, summary: dict) -> _Fig | None:
    """The control inputs u_k (one panel each, linear: they are signed) and the references' dissipation."""
    from plotly.subplots import make_subplots
    panels = [(c, f"u_{str(c)[len(INPUT_PREFIX):]}") for c in _input_columns(df)]
    if _has(df, "dissipation"):
        panels.append(("dissipation", "dissipation ∫₀ᵗ v_eᵀ K_D v_e dt"))
    if not panels:
        return None
    ncol = min(4, len(panels))
    nrow = -(-len(panels) // ncol)
    fig = make_subplots(rows=nrow, cols=ncol, subplot_titles=[n for _, n in panels], horizontal_spacing=0.06,
                        vertical_spacing=0.16 if nrow > 1 else 0.0)
    shown: set = set()
    for j, (column, _) in enumerate(panels):
        row, col = j // ncol + 1, j % ncol + 1
        _series_traces(df, runs, column, False, row=row, col=col, fig=fig, shown=shown)
        fig.update_xaxes(title_text=TIME_TITLE if row == nrow or j + ncol >= len(panels) else None, row=row, col=col)
        fig.update_yaxes(exponentformat="power", row=row, col=col)
    title = "Control inputs u(t)" + (" and dissipation" if _has(df, "dissipation") else "")
    fig.update_layout(**_base_layout(title, 130 + 270 * nrow))
    inputs = _control_info(summary).get("inputs")
    cap = ("Linear axes: each input is a generalised force on its joint coordinate (signed)"
           + (f"; inputs: {inputs}" if inputs else "") + ". Engines hold each input over a control period "
           "(steps), the references evaluate it continuously. ")
    if _has(df, "dissipation"):
        cap += ("Dissipation ∫₀ᵗ v_eᵀ K_D v_e dt is recorded for the references only; V_L(t) plus it equals V_L(0) "
                "up to the integrator's error.")
    return _Fig("fig-inputs", title, _fig_html(fig, "fig-inputs"), cap)


def _floored_markers(fig, x, y_raw, colour, name):
    """Points at or below the floor: an open down-triangle at the floor (the line skips them)."""
    low = np.abs(y_raw) <= LOG_FLOOR
    if low.any():
        import plotly.graph_objects as go
        fig.add_trace(go.Scatter(x=x[low], y=np.full(int(low.sum()), LOG_FLOOR), mode="markers", showlegend=False,
                                 legendgroup=name, marker=dict(symbol="triangle-down-open", size=11, color=colour),
                                 hovertemplate=f"{_e(name)}<br>at or below {LOG_FLOOR:.0e}<extra></extra>"))
    return int(low.sum())


def _convergence_figure(summary, palette: _Palette) -> _Fig | None:
    import plotly.graph_objects as go
    conv = summary.get("convergence")
    if not isinstance(conv, list) or not conv:
        return None
    fig = go.Figure()
    metrics_used = set()
    floored = 0
    marker_cycle = ["circle", "square", "diamond", "triangle-up", "x", "star"]
    per_engine: dict[str, int] = {}
    for c in conv:
        if not isinstance(c, dict):
            continue
        dts = [_finite(x) for x in c.get("dts") or []]
        errs = [_finite(x) for x in c.get("errors") or []]
        pts = [(d, e) for d, e in zip(dts, errs) if d is not None and d > 0 and e is not None]
        if not pts:
            continue
        metrics_used.add(str(c.get("metric", "com_error_max_m")))
        d, e_raw = map(np.asarray, zip(*pts))
        e = np.where(np.abs(e_raw) <= LOG_FLOOR, np.nan, np.abs(e_raw))    # floored: a triangle, no line
        engine = str(c.get("engine"))
        k = per_engine.get(engine, 0)
        per_engine[engine] = k + 1
        p = _finite(c.get("fitted_order"))
        nominal = c.get("nominal_order")
        slope = f"slope {p:.2f}" if p is not None else "slope not measurable"
        if nominal is not None:
            slope += f", nominal {nominal}"
        name = f"{engine} {c.get('integrator', '')}: {slope}"
        fig.add_trace(go.Scatter(
            x=d, y=e, mode="lines+markers", name=name, legendgroup=name,
            line=dict(color=palette(engine), dash=_DASHES[k % len(_DASHES)], width=1.8),
            marker=dict(symbol=marker_cycle[k % len(marker_cycle)], size=8, color=palette(engine)),
            hovertemplate=f"{_e(engine)} {_e(c.get('integrator'))}<br>dt = %{{x:.3g}} s<br>error %{{y:.3e}}<extra></extra>"))
        floored += _floored_markers(fig, d, e_raw, palette(engine), name)
    if not fig.data:
        return None
    metric = metrics_used.pop() if len(metrics_used) == 1 else "error"
    fig.update_xaxes(title_text="step dt (s)", type="log", exponentformat="power")
    fig.update_yaxes(title_text=metric_label(metric), type="log", exponentformat="power")
    title = "Convergence: error vs step (log–log)"
    fig.update_layout(**_base_layout(title, 460))
    cap = ("Slope = fitted order of log(error) against log(dt), over steps whose errors lie well above the "
           "reference's own error and below instability (docs/design.md); see the table below for each fit's note. "
           + _floor_note(floored) + (" They are marked with open down-triangles." if floored else ""))
    return _Fig("fig-convergence", title, _fig_html(fig, "fig-convergence"), cap)


def _speed_figure(summary, palette: _Palette) -> _Fig | None:
    import plotly.graph_objects as go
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
    marker_cycle = ["circle", "square", "diamond", "triangle-up", "x", "star"]
    per_engine: dict[str, int] = {}
    for (engine, integ), pts in groups.items():
        pts.sort(key=lambda p: p[0])
        x = np.array([p[0] for p in pts])
        y_raw = np.array([p[1] for p in pts])
        y = np.where(np.abs(y_raw) <= LOG_FLOOR, np.nan, np.abs(y_raw))    # floored: a triangle, no line
        k = per_engine.get(engine, 0)
        per_engine[engine] = k + 1
        fig.add_trace(go.Scatter(
            x=x, y=y, mode="lines+markers", name=f"{engine} {integ}", legendgroup=f"{engine} {integ}",
            text=[f"dt = {_sci(p[2])} s" for p in pts],
            line=dict(color=palette(engine), dash=_DASHES[k % len(_DASHES)], width=1.2),
            marker=dict(symbol=marker_cycle[k % len(marker_cycle)], size=9, color=palette(engine)),
            hovertemplate=f"{_e(engine)} {_e(integ)}<br>%{{text}}<br>wall %{{x:.3g}} s per sim s<br>COM error %{{y:.3e}} m<extra></extra>"))
        floored += _floored_markers(fig, x, y_raw, palette(engine), f"{engine} {integ}")
    fig.update_xaxes(title_text="wall time per simulated second (s/s)", type="log", exponentformat="power")
    fig.update_yaxes(title_text="COM error max vs reference (m)", type="log", exponentformat="power")
    title = "Speed vs accuracy (log–log; lower left is better)"
    fig.update_layout(**_base_layout(title, 460))
    return _Fig("fig-speed-accuracy", title, _fig_html(fig, "fig-speed-accuracy"),
                "One point per (engine, integrator, dt); hover for the step. " + _floor_note(floored)
                + (" They are marked with open down-triangles." if floored else ""))


def _timeseries_figures(df, runs, summary: dict | None = None) -> tuple[list[_Fig], list[str]]:
    """All per-sample plots present in the timeseries; also the names of the ones not measured."""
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
    add(_tracking_figure(df, runs, summary), "tracking error and Lyapunov function")
    f = _inputs_figure(df, runs, summary)
    if f is not None:           # only controlled runs have inputs: their absence is not "not measured"
        figs.append(f)
    # Columns this module has no name for are still shown, titled by the column, so nothing is dropped.
    inputs = set(_input_columns(df))
    other = [c for c in df.columns if c not in SERIES and c not in ("run", "t") and c not in inputs
             and not str(c).startswith(SLIP_PREFIX) and _has(df, c)]
    for k in range(0, len(other), 2):
        panels = []
        for c in other[k:k + 2]:
            y = pd.to_numeric(df[c], errors="coerce").to_numpy(dtype=float)
            y = y[np.isfinite(y)]
            log = bool((y > 0).all() and y.max() > 100 * y.min())
            panels.append((c, str(c), log))
        f = _panel_figure(f"fig-other-{k // 2}", "Further per-sample quantities", df, runs, panels)
        if f is not None:
            f.caption = ("Columns of timeseries.parquet without a documented meaning, titled by their name; "
                         "log axis where all values are positive and span over two decades. " + f.caption)
            figs.append(f)
    if _control_info(summary):      # a controlled scenario: its tracking leads the time series
        lead = {"fig-tracking": 0, "fig-inputs": 1}
        figs.sort(key=lambda f: lead.get(f.id, len(lead)))
    return figs, missing


# ---------------------------------------------------------------------------------------------
# tables

def _badge(text: str, kind: str, title: str = "") -> str:
    t = f' title="{_e(title)}"' if title else ""
    return f'<span class="badge {kind}"{t}>{_e(text)}</span>'


def _status_badge(status) -> str:
    s = str(status)
    return _badge(s, {"ok": "good", "unsupported": "neutral", "failed": "bad"}.get(s, "neutral"))


MIN_SUFFIX = "_min"        # a budget key ending so is a LOWER bound on the metric named without it


def _budget_text(budget) -> str:
    """``name ≤ bound`` per key; a key ending in ``_min`` bounds the metric without the suffix from below."""
    return "; ".join(_budget_parts(budget)) or "no budget"


def _budget_parts(budget) -> list[str]:
    if not isinstance(budget, dict) or not budget:
        return []
    parts = []
    for k, v in budget.items():
        k = str(k)
        metric, op = (k[:-len(MIN_SUFFIX)], "≥") if k.endswith(MIN_SUFFIX) else (k, "≤")
        value = _g3(v) if _order_one(metric) and _finite(v) is not None else _sci(v, 1)
        parts.append(f"{metric_label(metric)} {op} {value}")
    return parts


def _budget_badge(run: dict) -> str:
    wb = run.get("within_budget")
    btext = _budget_text(run.get("budget")) + (f"; {run['budget_note']}" if run.get("budget_note") else "")
    if wb is True:
        return _badge("pass", "good", btext)
    if wb is False:
        return _badge("fail", "bad", btext)
    return _badge("not assessed", "neutral", btext)


def _run_table(summary: dict, palette: _Palette) -> str:
    runs = [r for r in summary.get("runs", []) if isinstance(r, dict)]
    if not runs:
        return '<p class="missing">No runs recorded.</p>'
    valued = {k for k in METRICS if any(_finite((r.get("metrics") or {}).get(k)) is not None for r in runs)}
    # A column no run has a value of is left out (and named in the caption), unless no run has any value at
    # all: then the core columns stay so the table still says what was not measured.
    present = [m for m in METRICS.values() if m.key in valued or (not valued and m.core)]
    left_out = [m.label for m in METRICS.values() if m.core and m not in present]
    fixed = ["run", "engine", "integrator", "dt<br><span class=unit>s</span>", "status", "within budget"]
    groups: list[list] = []
    for g in (m.group for m in present):
        if groups and groups[-1][0] == g:
            groups[-1][1] += 1
        else:
            groups.append([g, 1])
    head1 = "".join(f'<th rowspan="2">{h}</th>' for h in fixed) + \
        "".join(f'<th colspan="{n}" class="group">{_e(g)}</th>' for g, n in groups)
    head2 = "".join(f"<th>{_e(m.header)}<br><span class=unit>{_e(m.unit)}</span></th>" for m in present)
    ncol = len(fixed) + len(present)
    rows = []
    for r in runs:
        m = r.get("metrics") or {}
        eng = str(r.get("engine"))
        swatch = f'<span class="swatch" style="background:{palette(eng)}"></span>'
        cells = [f'<td class="runid">{_e(r.get("id"))}</td>', f'<td class="nowrap">{swatch}{_e(eng)}</td>',
                 f"<td>{_e(r.get('integrator') or '—')}</td>", f"<td class=num>{_sci(r.get('dt'), 1)}</td>",
                 f"<td>{_status_badge(r.get('status'))}</td>",
                 f"<td>{_budget_badge(r)}<div class=\"small budget\">"
                 f"{'<br>'.join(map(_e, _budget_parts(r.get('budget')))) or 'no budget'}</div></td>"]
        for k in (p.key for p in present):
            v = _g3(m.get(k)) if _order_one(k) else _sci(m.get(k), 1)
            cells.append(f"<td class=num>{v}</td>")
        status = str(r.get("status"))
        rows.append(f'<tr class="run status-{_e(status)}" data-run="{_e(r.get("id"))}" data-status="{_e(status)}">'
                    + "".join(cells) + "</tr>")
        if r.get("reason") or status != "ok":
            reason = r.get("reason") or "(no reason recorded)"
            rows.append(f'<tr class="reason status-{_e(status)}" data-reason-for="{_e(r.get("id"))}">'
                        f'<td colspan="{ncol}"><b>{_e(status)}</b> — {_e(reason)}</td></tr>')
    return ('<div class="tablewrap"><table class="runs" id="run-table"><thead>'
            f"<tr>{head1}</tr><tr>{head2}</tr></thead><tbody>" + "".join(rows) + "</tbody></table></div>"
            + '<p class="caption">Metrics as defined in docs/design.md: drifts are maxima over samples relative to the '
              'scales S_E, S_P, S_L above; errors vs the reference are maxima over bodies and samples; '
              '— means the metric does not apply to the run or was not measured. Hover a budget badge for its '
              'tolerance.' + (f" No run has a value of: {_e(', '.join(left_out))}, so those columns are left out."
                              if left_out else "") + "</p>")


def _verdict(summary: dict) -> str:
    runs = [r for r in summary.get("runs", []) if isinstance(r, dict)]
    count = lambda key, val: sum(1 for r in runs if r.get(key) == val)  # noqa: E731
    parts = [f"{len(runs)} run(s)", f"{count('status', 'ok')} ok", f"{count('status', 'unsupported')} unsupported",
             f"{count('status', 'failed')} failed"]
    if count("within_budget", True) or count("within_budget", False):
        parts += [f"{count('within_budget', True)} within budget", f"{count('within_budget', False)} outside budget"]
    else:
        parts.append("no run assessed against a budget")
    bad = count("status", "failed") + count("within_budget", False)
    kind = "bad" if bad else "good"
    out = f'<p class="verdict {kind}">' + " · ".join(parts) + "</p>"
    verdicts = summary.get("verdicts")
    if isinstance(verdicts, dict) and verdicts:
        rows = []
        for engine, v in verdicts.items():
            word = str(v.get("verdict", "?"))
            cls = {"pass": "good", "fail": "bad"}.get(word, "neutral")
            rows.append(f"<li>{_badge(word, cls)} <b>{_e(engine)}</b>: {_e(v.get('line', ''))}</li>")
        out += '<ul class="verdicts">' + "".join(rows) + "</ul>"
    return out


def _kv_table(d: dict, cls="kv") -> str:
    rows = "".join(f"<tr><th>{_e(k)}</th><td>{_e(v if not isinstance(v, (dict, list)) else json.dumps(v))}</td></tr>"
                   for k, v in d.items())
    return f'<table class="{cls}">{rows}</table>'


def _joint_support(summary: dict, palette: _Palette) -> str:
    js = summary.get("joint_support")
    if not isinstance(js, dict) or not js:
        return '<p class="missing">Joint support: not measured (summary.json has no joint_support section).</p>'
    used = [j.get("type") for j in (summary.get("model") or {}).get("joints", []) if isinstance(j, dict)]
    types = sorted({t for v in js.values() if isinstance(v, dict) for t in v},
                   key=lambda t: (t not in used, t))
    head = "".join(f'<th>{_e(t)}{"<sup title=used by this scenario>*</sup>" if t in used else ""}</th>' for t in types)
    rows = []
    for eng, sup in js.items():
        sup = sup if isinstance(sup, dict) else {}
        cells = []
        for t in types:
            v = sup.get(t)
            if v is None:
                cells.append('<td class="js-missing">not measured</td>')
                continue
            v = str(v)
            kind = "native" if v == "native" else "composed" if v.startswith("composed") else "unsupported" \
                if v.startswith("unsupported") else "other"
            cells.append(f'<td class="js-{kind}">{_e(v)}</td>')
        rows.append(f'<tr><th><span class="swatch" style="background:{palette(str(eng))}"></span>{_e(eng)}</th>'
                    + "".join(cells) + "</tr>")
    note = '<p class="caption">* joint type used by this scenario.</p>' if any(t in used for t in types) else ""
    return (f'<div class="tablewrap"><table class="matrix" id="joint-support"><thead><tr><th>engine</th>{head}</tr>'
            f'</thead><tbody>{"".join(rows)}</tbody></table></div>{note}')


def _versions(summary: dict) -> str:
    v = summary.get("versions")
    if isinstance(v, dict) and v:
        versions = dict(v)
    else:
        versions = {}
    if "redham" not in versions and summary.get("redham_version"):
        versions["redham"] = summary["redham_version"]
    derived = False
    for r in summary.get("runs", []):
        if isinstance(r, dict) and r.get("engine") and r.get("engine") not in versions and r.get("engine_version"):
            versions[r["engine"]] = r["engine_version"]
            derived = True
    if not versions:
        return '<p class="missing">Versions: not recorded.</p>'
    note = ('<p class="caption">Engine versions not in the versions section are taken from the runs.</p>'
            if derived and isinstance(v, dict) and v else "")
    return _kv_table(versions) + note


def _machine(summary: dict) -> str:
    m = summary.get("machine")
    if not isinstance(m, dict) or not m:
        return '<p class="missing">Machine: not recorded.</p>'
    return _kv_table(m)


def _convergence_table(summary: dict) -> str:
    conv = summary.get("convergence")
    if not isinstance(conv, list) or not conv:
        return ""
    rows = []
    for c in conv:
        if not isinstance(c, dict):
            continue
        p = _finite(c.get("fitted_order"))
        rows.append(f"<tr><td>{_e(c.get('engine'))}</td><td>{_e(c.get('integrator'))}</td>"
                    f"<td class=num>{', '.join(_sci(d, 1) for d in c.get('dts') or [])}</td>"
                    f"<td class=num>{'not measurable' if p is None else f'{p:.2f}'}</td>"
                    f"<td class=num>{_e(c.get('nominal_order', '—'))}</td><td>{_e(c.get('order_note') or '')}</td></tr>")
    return ('<div class="tablewrap"><table class="runs" id="convergence-table"><thead><tr><th>engine</th>'
            '<th>integrator</th><th>steps dt (s)</th><th>fitted order</th><th>nominal order</th><th>note</th>'
            '</tr></thead><tbody>' + "".join(rows) + "</tbody></table></div>")


def _header(summary: dict) -> str:
    model = summary.get("model") or {}
    mom = summary.get("momentum") or {}
    sc = summary.get("scales") or {}
    bits = []
    if model:
        joints = ", ".join(f"{j.get('name')} ({j.get('type')}, {j.get('dof')} dof)"
                           for j in model.get("joints", []) if isinstance(j, dict))
        bits.append(f"<tr><th>model</th><td>{_e(model.get('dof'))} dof; bodies {_e(', '.join(map(str, model.get('bodies', []))))}; "
                    f"joints {_e(joints)}</td></tr>")
    if mom.get("mu") is not None:
        mu = ", ".join(_sci(x, 3) for x in mom["mu"])
        iso = mom.get("isotropy_dim")
        bits.append(f"<tr><th>momentum μ (linear, angular)</th><td class=num>[{mu}]"
                    f"{'' if iso is None else f'; isotropy dimension {_e(iso)}'}</td></tr>")
    if sc:
        bits.append("<tr><th>scales</th><td class=num>"
                    f"S_E = {_sci(sc.get('energy'), 3)} J; S_P = {_sci(sc.get('linear_momentum'), 3)} kg·m/s; "
                    f"S_L = {_sci(sc.get('angular_momentum'), 3)} kg·m²/s</td></tr>")
    return '<table class="kv">' + "".join(bits) + "</table>" if bits else ""


def _control_section(summary: dict) -> str:
    """Controlled scenarios: how the loop is closed (continuous vs zero-order hold), gains, roots, rate, fit window."""
    c = _control_info(summary)
    if not c:
        return ""
    dt_c = _finite(c.get("control_dt"))
    period = f"{dt_c:.3g} s" if dt_c is not None else "(control period not recorded)"
    dts = sorted({d for d in (_finite(r.get("dt")) for r in summary.get("runs", []) if isinstance(r, dict))
                  if d and d > 0})
    per = ("; " + ", ".join(f"{round(dt_c / d)} engine step{'s' if round(dt_c / d) != 1 else ''} of {d:.3g} s"
                            for d in dts) + " per period") if dts and dt_c else ""
    own = sorted({v for v in (_finite((r.get("metrics") or {}).get("control_dt_s"))
                              for r in summary.get("runs", []) if isinstance(r, dict)) if v is not None}
                 - ({dt_c} if dt_c is not None else set()))
    if own:      # a run held its input over another period than the summary's (not written by redham run today)
        per += "; some runs record another control period: " + ", ".join(f"{v:.3g} s" for v in own)
    zoh = ("<p class=\"zoh\" id=\"control-zoh\"><b>How the loop is closed.</b> The references "
           "(reference-reduced, reference-full) evaluate the control continuously inside the right-hand side of "
           "the equations of motion. The engines read their state once per control period "
           f"<code>control_dt</code> = {_e(period)}, compute the control there and hold it constant over the "
           f"period (zero-order hold){_e(per)}. A gap between an engine's tracking and the references' therefore "
           "includes the effect of the hold as well as the engine's own integration error: held inputs leave an "
           "error floor, so an engine's error falls at the designed rate until it meets the floor, and the rate fitted "
           "over the window comes out lower. Halving the control period halves the engines' departure from the "
           "references (first order, checked by the crosscheck tests; docs/tracking.md).</p>")
    kp, kd, roots = c.get("K_P") or [], c.get("K_D") or [], c.get("roots") or []
    n = max(len(kp), len(kd), len(roots))
    rows = []
    for k in range(n):
        rk = roots[k] if k < len(roots) else None
        rtxt = ", ".join(_g3(x) for x in rk) if isinstance(rk, (list, tuple)) else _g3(rk)
        rows.append(f"<tr><td class=num>{k}</td><td class=num>{_g3(kp[k] if k < len(kp) else None)}</td>"
                    f"<td class=num>{_g3(kd[k] if k < len(kd) else None)}</td><td class=num>{rtxt}</td></tr>")
    gains = ('<div class="tablewrap"><table class="runs" id="control-gains"><thead><tr><th>output channel</th>'
             "<th>K_P<br><span class=unit>1/s²</span></th><th>K_D<br><span class=unit>1/s</span></th>"
             "<th>designed roots<br><span class=unit>1/s</span></th></tr></thead><tbody>"
             + "".join(rows) + "</tbody></table></div>") if n else ""
    rate = _designed_rate(summary)
    t0, t1 = _fit_window(summary)
    window = "not recorded" if t0 is None else f"[{t0:.3g} s, {'end of the run' if t1 is None else f'{t1:.3g} s'}]"
    kv = [("output", c.get("output")), ("inputs", c.get("inputs")),
          ("control period control_dt", period),
          ("designed decay rate", "not recorded" if rate is None else
           f"{rate:.3g} 1/s (slowest real part of the designed roots)"),
          ("rate-fit window", window + ": the fitted rate is minus the least-squares slope of log(tracking error) "
                                       "over it"),
          ("report length L", None if c.get("report_length_m") is None else
           f"{_g3(c.get('report_length_m'))} m (a radian of orientation error counts as L metres)")]
    kvt = ('<table class="kv" id="control-info">' + "".join(
        f"<tr><th>{_e(k)}</th><td>{_e(v)}</td></tr>" for k, v in kv if v is not None) + "</table>")
    known = {"output", "inputs", "control_dt", "designed_rate", "fit_window_s", "report_length_m", "K_P", "K_D", "roots"}
    rest = {k: v for k, v in c.items() if k not in known}
    return (zoh + kvt + gains + ('<p class="caption">Each output channel k is a second-order error system '
                                 's² + K_D s + K_P with the roots listed.</p>' if n else "")
            + (_kv_table(rest) if rest else ""))


_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,"DejaVu Sans",sans-serif;margin:0;color:#1b1b1b;background:#f6f7f9}
main{max-width:1560px;margin:0 auto;padding:16px 18px 60px}
h1{font-size:24px;margin:6px 0 2px} h2{font-size:19px;margin:30px 0 10px;border-bottom:1px solid #d9dce1;padding-bottom:4px}
h3{font-size:14px;margin:16px 0 6px;color:#333}
nav{font-size:13px;margin:6px 0 14px} nav a{margin-right:12px;color:#1f5fa8;text-decoration:none}
.sub{color:#555;margin:0 0 8px;font-size:14px}
table{border-collapse:collapse;font-size:12px;background:#fff}
th,td{border:1px solid #dde0e5;padding:4px 7px;vertical-align:top;text-align:left}
thead th{background:#eef1f5;font-weight:600;vertical-align:bottom} thead th.group{text-align:center;vertical-align:middle}
table.runs th, table.runs td{padding:4px 5px}
td.num{font-family:ui-monospace,"DejaVu Sans Mono",monospace;text-align:right;white-space:nowrap}
td.runid{font-family:ui-monospace,"DejaVu Sans Mono",monospace;white-space:nowrap}
.small{font-size:11px;color:#444;max-width:130px;margin-top:2px} .small.budget{max-width:none;white-space:nowrap} td.nowrap{white-space:nowrap}
.unit{font-weight:400;color:#666;font-size:11px}
.tablewrap{overflow-x:auto}
table.kv th{background:#eef1f5;width:220px} table.kv td{font-family:ui-monospace,"DejaVu Sans Mono",monospace}
tr.reason td{background:#fff8e6;color:#5a4300;font-size:13px;border-top:none}
tr.reason.status-failed td{background:#fdecec;color:#7a1010}
tr.run.status-unsupported td, tr.run.status-failed td{border-bottom:none}
.badge{display:inline-block;padding:1px 8px;border-radius:9px;font-size:12px;font-weight:600;white-space:nowrap}
.badge.good{background:#dff3e3;color:#17612a} .badge.bad{background:#fbdada;color:#8a1111}
.badge.neutral{background:#eceef1;color:#444}
.swatch{display:inline-block;width:11px;height:11px;border-radius:2px;margin-right:6px;vertical-align:-1px}
.verdict{font-weight:600;padding:6px 10px;border-radius:4px;display:inline-block;margin:4px 0 10px}
.verdict.good{background:#dff3e3;color:#17612a} .verdict.bad{background:#fbdada;color:#8a1111}
.figure{background:#fff;border:1px solid #dde0e5;border-radius:4px;margin:14px 0;padding:6px 8px}
.caption{font-size:12px;color:#555;margin:4px 2px 2px}
.missing{color:#6b6b6b;font-style:italic}
pre.cmd{background:#1f2430;color:#e6e6e6;padding:10px 12px;border-radius:4px;overflow-x:auto;font-size:13px}
table.matrix td{font-size:12px;max-width:260px}
td.js-native{background:#dff3e3} td.js-composed{background:#fff3d6} td.js-unsupported{background:#fbdada}
td.js-missing{color:#888;font-style:italic}
p.zoh{background:#eef4fb;border:1px solid #c9d9ee;padding:6px 10px;font-size:13px;max-width:1100px}
.notes{background:#fff8e6;border:1px solid #f0d9a0;padding:6px 10px;font-size:13px}
"""


def render_html(res: Result) -> str:
    """The report page of a loaded result folder, as one self-contained HTML string."""
    s = res.summary
    df = res.timeseries
    runs = _Runs(s, extra_ids=[] if df is None else df["run"].astype(str).unique())
    palette = runs.palette
    for section in ("convergence", "speed_accuracy"):
        for c in s.get(section) or []:
            if isinstance(c, dict) and c.get("engine") is not None and str(c["engine"]) not in palette.map:
                palette.map[str(c["engine"])] = _EXTRA_COLOURS[len(palette.map) % len(_EXTRA_COLOURS)]

    if df is not None:
        ts_figs, ts_missing = _timeseries_figures(df, runs, s)
    else:
        ts_figs, ts_missing = [], None
    conv = _convergence_figure(s, palette)
    speed = _speed_figure(s, palette)

    def fig_block(f: _Fig) -> str:
        cap = f'<p class="caption">{_e(f.caption)}</p>' if f.caption.strip() else ""
        return f'<div class="figure" data-figure="{f.id}">{f.html}{cap}</div>'

    title = f"redham report — {_e(s.get('scenario', res.path.name))}"
    parts = [f"<h1>{title}</h1>",
             f'<p class="sub">result folder <code>{_e(res.path.resolve().name)}</code>; redham '
             f"{_e(s.get('redham_version', 'version not recorded'))}</p>",
             '<nav><a href="#runs">Runs</a>' + ('<a href="#control">Control</a>' if _control_info(s) else "")
             + '<a href="#timeseries">Time series</a><a href="#convergence">Convergence</a>'
             '<a href="#speed">Speed vs accuracy</a><a href="#joints">Joint support</a>'
             '<a href="#provenance">Versions, machine, command</a></nav>']
    if res.notes:
        parts.append('<div class="notes">' + "<br>".join(_e(n) for n in res.notes) + "</div>")
    parts += [_header(s), '<h2 id="runs">Runs</h2>', _verdict(s), _run_table(s, palette)]
    control = _control_section(s)
    if control:
        parts += ['<h2 id="control">Control (closed-loop output tracking)</h2>',
                  f'<div class="control" id="control-section">{control}</div>']
    parts.append('<h2 id="timeseries">Time series</h2>')
    if ts_missing is None:
        parts.append('<p class="missing">Time series: not measured (this folder has no usable timeseries.parquet).</p>')
    else:
        parts += [fig_block(f) for f in ts_figs]
        if ts_missing:
            parts.append('<p class="missing">Not measured in this result: ' + _e(", ".join(ts_missing)) + ".</p>")
    parts.append('<h2 id="convergence">Convergence</h2>')
    parts.append(fig_block(conv) + _convergence_table(s) if conv else
                 '<p class="missing">Convergence: not measured (summary.json has no convergence section).</p>')
    parts.append('<h2 id="speed">Speed vs accuracy</h2>')
    parts.append(fig_block(speed) if speed else
                 '<p class="missing">Speed vs accuracy: not measured (summary.json has no speed_accuracy section).</p>')
    parts += ['<h2 id="joints">Joint support</h2>', _joint_support(s, palette),
              '<h2 id="provenance">Versions, machine, command</h2>', "<h3>Versions</h3>", _versions(s),
              "<h3>Machine</h3>", _machine(s), "<h3>Reproduce</h3>",
              (f'<pre class="cmd" id="command">{_e(s["command"])}</pre>' if s.get("command")
               else '<p class="missing">Command: not recorded.</p>')]
    return page(title, "\n".join(parts))


def page(title: str, body: str) -> str:
    """A self-contained HTML document: this module's styles and plotly.js inlined once, ``body`` in <main>.

    ``title`` is inserted as HTML (escape it first); ``redham compare``'s diff report uses it too.
    """
    from plotly.offline import get_plotlyjs
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"><title>{title}</title>"
            f"<style>{_CSS}</style>\n<script type=\"text/javascript\">{get_plotlyjs()}</script>\n</head>"
            f"<body><main>\n{body}\n</main></body></html>\n")


def render_report(result_dir, out_path=None) -> Path:
    """Render `result_dir`'s report.html (or `out_path`) from the folder alone; return the written path.

    Raises :class:`NotAResultFolder` when the folder has no readable summary.json with a runs list.
    """
    res = load_result(result_dir)
    out = Path(out_path) if out_path is not None else res.path / "report.html"
    text = render_html(res)
    atomic_write(out, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
    return out
