"""The report page: the sections in order, inside one HTML document with the styles and plotly.js.

plotly.js (the full bundle of the installed plotly package, ~4.8 MB: the package ships no partial bundle) is
carried once per page, never fetched from a CDN, so the page opens offline. A report written into a folder
(:func:`redham.reports.html.render_report`) references one shared copy beside it, ``plotly-<version>.min.js``
(:func:`plotly_asset`: written once, checked by size and SHA-256, rewritten when it differs), by a relative
path, so the folder can be moved or zipped and every report in it loads the same copy; a page built without
a folder (:func:`page` with no ``plotly_src``, e.g. ``redham compare``'s diff.html) inlines plotly.js instead.
Every figure is written with ``include_plotlyjs=False``.
"""
from __future__ import annotations

import hashlib
import json
from functools import lru_cache
from pathlib import Path

from plotly.offline import get_plotlyjs, get_plotlyjs_version

from redham.harness.folders import PAGE_MARKER, check_asset
from redham.harness.results import atomic_write

from .figures import _convergence_figure, _Fig, _speed_figure, _timeseries_figures
from .fmt import _e
from .load import Result, _control_info
from .runs import _EXTRA_COLOURS, _Runs, engine_order_key
from .style import CSS
from .tables import (_conformance_table, _control_section, _convergence_table, _header, _joint_support, _machine,
                     _run_table, _verdict, _versions)


def render_html(res: Result, plotly_src: str | None = None) -> str:
    """The report page of a loaded result folder: plotly.js inline, or loaded from ``plotly_src`` (:func:`page`)."""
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
    parts += [_header(s), '<h2 id="runs">Runs</h2>', _verdict(s), _run_table(s, palette), _conformance_table(s)]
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
    return page(title, "\n".join(parts), plotly_src)


def _unplotted_note(columns: list[str]) -> str:
    """Columns of timeseries.parquet the report does not plot, because nothing says what they mean."""
    names = ", ".join(f"<code>{_e(c)}</code>" for c in columns)
    one = len(columns) == 1
    return (f'<p class="missing" id="unplotted">Not plotted: column{"" if one else "s"} {names} of timeseries.parquet '
            f'ha{"s" if one else "ve"} no registered meaning (the per-sample quantities of harness/metrics.py '
            "<code>SERIES</code>, <code>slip_&lt;component&gt;</code> and <code>input_&lt;k&gt;</code> are "
            "plotted).</p>")


PLOTLY_ASSET = f"plotly-{get_plotlyjs_version()}.min.js"     # beside the reports of a folder


@lru_cache(maxsize=1)
def _plotly_js() -> bytes:
    return get_plotlyjs().encode("utf-8")


def plotly_asset(folder) -> str:
    """Make sure ``folder`` holds this plotly's :data:`PLOTLY_ASSET` (same size and SHA-256, else it is rewritten,
    atomically); return the path to reference it by from a page in ``folder``."""
    js = _plotly_js()
    path = check_asset(Path(folder) / PLOTLY_ASSET)
    if not (path.is_file() and path.stat().st_size == len(js)
            and hashlib.sha256(path.read_bytes()).digest() == hashlib.sha256(js).digest()):
        atomic_write(path, lambda tmp: Path(tmp).write_bytes(js))
    return PLOTLY_ASSET


def _missing_plotly(src: str) -> str:
    """A visible note, instead of empty figures, when the page was copied without its plotly.js."""
    msg = (f"The figures need {src}, which is written beside this report: copy or move the whole folder, "
           "not report.html alone.")
    return ('<script>if (typeof Plotly === "undefined") { document.addEventListener("DOMContentLoaded", function () {'
            ' var n = document.createElement("div"); n.className = "notes"; n.id = "no-plotly";'
            f' n.textContent = {json.dumps(msg)}; document.querySelector("main").prepend(n); }}); }}</script>')


def page(title: str, body: str, plotly_src: str | None = None) -> str:
    """An HTML document: this module's styles, plotly.js once, ``body`` in <main>.

    plotly.js is inlined (a self-contained page), or, with ``plotly_src`` (a relative path from
    :func:`plotly_asset`), loaded from that file. ``title`` is inserted as HTML (escape it first);
    ``redham compare``'s diff report uses it too.
    """
    js = (f'<script type="text/javascript">{get_plotlyjs()}</script>' if plotly_src is None else
          f'<script type="text/javascript" charset="utf-8" src="{_e(plotly_src)}"></script>'
          + _missing_plotly(plotly_src))
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">" + PAGE_MARKER.decode() +
            f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"><title>{title}</title>"
            f"<style>{CSS}</style>\n{js}\n</head>"
            f"<body><main>\n{body}\n</main></body></html>\n")
