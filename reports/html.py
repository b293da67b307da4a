"""report.html from a result folder alone: run table, plots, joint support, versions, machine, command.

The entry point of :mod:`redham.reports`; the work is split by job:

- :mod:`.load` reads a result folder (:func:`load_result`, :class:`Result`, :class:`NotAResultFolder`);
- :mod:`.figures` draws the plotly figures, :mod:`.tables` the HTML tables, :mod:`.runs` holds the run
  order, colours and line styles;
- :mod:`.style` is the stylesheet and :mod:`.page` assembles the page (:func:`render_html`, :func:`page`).

The names other modules use (harness/, redham/api.py, tests/) are re-exported here.
"""
from __future__ import annotations

from pathlib import Path

from redham.harness.folders import result_path, write_page

from .figures import LOG_FLOOR, MAX_POINTS, _panel_figure, _thin
from .load import NotAResultFolder, Result, load_result
from .page import PLOTLY_ASSET, page, plotly_asset, render_html
from .runs import _Runs, engine_colour
from .tables import _budget_text

__all__ = ["LOG_FLOOR", "MAX_POINTS", "NotAResultFolder", "PLOTLY_ASSET", "Result", "_Runs", "_budget_text",
           "_panel_figure", "_thin", "engine_colour", "load_result", "page", "plotly_asset", "render_html",
           "render_report"]


def render_report(result_dir, out_path=None) -> Path:
    """Render `result_dir`'s report.html (or `out_path`) from the folder alone; return the written path.

    The page loads plotly.js from one shared copy beside it (:func:`plotly_asset`, :data:`PLOTLY_ASSET`), written
    there if missing or different. Raises :class:`NotAResultFolder` when the folder has no readable summary.json
    with a runs list.  The page replaces only a page redham wrote, and is recorded in the manifest of a
    result folder (:func:`redham.harness.folders.write_page`); the report of a staging folder names the
    folder it goes to.
    """
    res = load_result(result_dir)
    out = Path(out_path) if out_path is not None else res.path / "report.html"
    res.path = result_path(res.path)
    return write_page(out, lambda folder: render_html(res, plotly_asset(folder)), (PLOTLY_ASSET,))
