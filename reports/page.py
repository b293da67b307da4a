"""The report page: the sections in order, inside one HTML document with the styles and plotly.js.

plotly.js is embedded once, inline, so the page opens offline; every figure is written with
``include_plotlyjs=False``.
"""
from __future__ import annotations

from plotly.offline import get_plotlyjs

from .figures import _convergence_figure, _Fig, _speed_figure, _timeseries_figures
from .fmt import _e
from .load import Result, _control_info
from .runs import _EXTRA_COLOURS, _Runs, engine_order_key
from .style import CSS
from .tables import (_control_section, _header, _joint_support, _machine, _run_table, _verdict, _versions,
                     _convergence_table)


def render_html(res: Result) -> str:
    """The report page of a loaded result folder, as one self-contained HTML string."""
    s = res.summary
    df = res.timeseries
    runs = _Runs(s, extra_ids=[] if df is None else df["run"].astype(str).unique())
    palette = runs.palette
    studied = {str(c["engine"]) for section in ("convergence", "speed_accuracy") for c in s.get(section) or []
               if isinstance(c, dict) and c.get("engine") is not None}
    for engine in sorted(studied - set(palette.map), key=engine_order_key):
        palette.map[engine] = _EXTRA_COLOURS[len(palette.map) % len(_EXTRA_COLOURS)]

    if df is not None:
        ts_figs, ts_missing, unplotted = _timeseries_figures(df, runs, s)
    else:
        ts_figs, ts_missing, unplotted = [], None, []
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
        if unplotted:
            parts.append(_unplotted_note(unplotted))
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


def _unplotted_note(columns: list[str]) -> str:
    """Columns of timeseries.parquet the report does not plot, because nothing says what they mean."""
    names = ", ".join(f"<code>{_e(c)}</code>" for c in columns)
    one = len(columns) == 1
    return (f'<p class="missing" id="unplotted">Not plotted: column{"" if one else "s"} {names} of timeseries.parquet '
            f'ha{"s" if one else "ve"} no registered meaning (the per-sample quantities of harness/metrics.py '
            "<code>SERIES</code>, <code>slip_&lt;component&gt;</code> and <code>input_&lt;k&gt;</code> are "
            "plotted).</p>")


def page(title: str, body: str) -> str:
    """A self-contained HTML document: this module's styles and plotly.js inlined once, ``body`` in <main>.

    ``title`` is inserted as HTML (escape it first); ``redham compare``'s diff report uses it too.
    """
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"><title>{title}</title>"
            f"<style>{CSS}</style>\n<script type=\"text/javascript\">{get_plotlyjs()}</script>\n</head>"
            f"<body><main>\n{body}\n</main></body></html>\n")
