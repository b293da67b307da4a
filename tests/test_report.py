"""reports/: report.html from a manufactured result folder, in plain HTML and in headless Chromium."""
from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from redham.harness.metrics import TIMING
from redham.reports.html import LOG_FLOOR, NotAResultFolder, render_report

REPO = Path(__file__).resolve().parents[1]

# Every figure the manufactured folder feeds (the report's stable div ids).
ALL_FIGURES = ["fig-energy", "fig-momentum", "fig-trajectory", "fig-native", "fig-constraint", "fig-slip",
               "fig-tracking", "fig-inputs", "fig-convergence", "fig-speed-accuracy"]

# The controlled-scenario section of the fixture (the shape harness/closed_loop.py writes).
CONTROL = {"output": "R^2: rover COM (x, y)", "inputs": "wheels J2, J3", "roots": [[-2.0, -8.0], [-2.0, -9.0]],
           "designed_rate": 2.0, "K_P": [16.0, 18.0], "K_D": [10.0, 11.0], "control_dt": 0.01,
           "fit_window_s": [0.5, None], "report_length_m": 1.0}
CONTACT_BUDGET = {"tracking_error_final": 7.5e-4, "tracking_decay_rate_min": 1.9, "constraint_violation_max": 1.3e-3}

UNSUPPORTED_REASON = ("pybullet has no unactuated spherical joint: its spherical joint is motorised "
                      "and would inject torque at J2")
FAILED_REASON = "DART's state went non-finite at t = 0.42 s (J2 Euler chart singular under its 'ode' integrator)"


def _run(rid, engine, integrator, dt, status="ok", reason=None, within=None, budget=None, scale=1.0):
    ok = status == "ok"
    metrics = {} if not ok else {
        "energy_drift_rel": 3e-9 * scale, "momentum_linear_drift_rel": 2e-15 * scale,
        "momentum_angular_drift_rel": 4e-14 * scale,
        "com_error_max_m": None if engine == "reference-reduced" else 5e-7 * scale,
        "orientation_error_max_rad": None if engine == "reference-reduced" else 8e-7 * scale,
        "wall_time_s": 0.8 * (1 + scale), "realtime_factor": 2.5 / (1 + scale),
        "constraint_violation_max": 1e-10 * scale, "tracking_error_final": 2e-4 * scale,
        "tracking_decay_rate": 1.9 if engine.startswith("reference") else 1.7, "tracking_decay_rate_designed": 2.0}
    return {"id": rid, "scenario": "fixture", "engine": engine, "engine_version": "x.y", "integrator": integrator,
            "dt": dt, "budget": budget, "within_budget": within, "status": status, "reason": reason,
            "metrics": metrics}


def make_result_folder(d: Path, timeseries: bool = True, sections: bool = True) -> dict:
    """Manufacture a realistic result folder: runs of every status, a timeseries, optional sections."""
    d.mkdir(parents=True, exist_ok=True)
    runs = [
        _run("reference-reduced", "reference-reduced", "dop853", None, scale=1e-3),
        _run("reference-full", "reference-full", "dop853", None, scale=2e-3),
        _run("mujoco-rk4-0.001", "mujoco", "rk4", 1e-3, within=True, budget={"com_error_max_m": 1e-5}),
        _run("mujoco-euler-0.001", "mujoco", "euler", 1e-3, within=False, budget={"com_error_max_m": 1e-5}, scale=300),
        _run("drake-runge_kutta3-0.001", "drake", "runge_kutta3", 1e-3, within=True,
             budget=CONTACT_BUDGET, scale=10),
        _run("pybullet-default-0.001", "pybullet", "default", 1e-3, status="unsupported", reason=UNSUPPORTED_REASON),
        _run("dart-ode-0.001", "dart", "ode", 1e-3, status="failed", reason=FAILED_REASON),
    ]
    summary = {
        "redham_version": "0.1.0", "scenario": "fixture",
        "command": "redham run fixture --engines all --duration 2 --out results/fixture",
        "model": {"dof": 12, "bodies": ["B1", "B2", "B3", "B4", "B5"],
                  "joints": [{"name": "J1", "type": "free", "dof": 6}, {"name": "J2", "type": "spherical", "dof": 3},
                             {"name": "J3", "type": "revolute", "dof": 1}]},
        "momentum": {"mu": [0.0, 5.0, 0.0, 20.0, 0.0, 0.0], "isotropy_dim": 2},
        "scales": {"energy": 3.72, "linear_momentum": 62.1, "angular_momentum": 69.5},
        "runs": runs,
    }
    if sections:
        summary["timing"] = dict(TIMING)
        summary["control"] = dict(CONTROL)
        dts = [4e-3, 2e-3, 1e-3, 5e-4]
        summary["convergence"] = [
            {"engine": "mujoco", "integrator": "rk4", "dts": dts, "errors": [2.1 * h ** 4 for h in dts],
             "fitted_order": 3.98, "order_note": "fitted over 4 steps", "nominal_order": 4},
            {"engine": "mujoco", "integrator": "euler", "dts": dts, "errors": [0.9 * h for h in dts],
             "fitted_order": 1.01, "order_note": "fitted over 4 steps", "nominal_order": 1},
            {"engine": "drake", "integrator": "runge_kutta3", "dts": dts, "errors": [3e-12, 2e-12, 0.0, None],
             "fitted_order": None, "order_note": "not measurable: errors at the reference's own error",
             "nominal_order": 3},
        ]
        summary["speed_accuracy"] = [
            {"engine": e, "integrator": i, "dt": h, "wall_time_per_sim_s": w * 1e-3 / h, "com_error_max_m": c * h ** p}
            for e, i, w, c, p in [("mujoco", "rk4", 0.05, 2.0, 4), ("mujoco", "euler", 0.02, 0.9, 1),
                                  ("drake", "runge_kutta3", 0.4, 5.0, 3)]
            for h in dts]
        summary["joint_support"] = {
            "mujoco": {"free": "native", "spherical": "native", "revolute": "native", "universal": "composed: two hinges in one body"},
            "drake": {"free": "native", "spherical": "native", "revolute": "native", "universal": "native"},
            "pybullet": {"free": "native", "spherical": "unsupported: only a motorised spherical joint",
                         "revolute": "native", "universal": "composed: two revolute joints through a massless link"},
            "dart": {"free": "native", "spherical": "native", "revolute": "native"},
        }
        summary["versions"] = {"redham": "0.1.0", "mujoco": "4.0.1", "drake": "1.51.1", "pybullet": "3.2.7",
                               "dart": "6.20.0"}
        summary["machine"] = {"platform": "Linux-6.1-x86_64-with-glibc2.36", "cpu": "AMD EPYC 7B13",
                              "cores": 2, "python": "3.11.2"}
    (d / "summary.json").write_text(json.dumps(summary, indent=2))
    if timeseries:
        t = np.round(np.arange(0, 201) * 0.01, 10)
        rng = np.random.default_rng(0)
        frames = []
        for r in runs:
            if r["status"] != "ok":
                continue
            s = {"reference-reduced": 1e-3, "reference-full": 2e-3}.get(r["id"], 1.0)
            s *= {"mujoco-euler-0.001": 300, "drake-runge_kutta3-0.001": 10}.get(r["id"], 1.0)
            noise = 1 + 0.3 * rng.random(len(t))
            f = {"run": r["id"], "t": t,
                 "energy_error_rel": 1e-9 * s * t * noise,           # exact zero at t = 0: drawn at the floor
                 "momentum_linear_error_rel": 1e-15 * s * noise,
                 "momentum_angular_error_rel": 2e-14 * s * np.sqrt(t) * noise,
                 "com_error_m": 2e-7 * s * t ** 2 * noise, "orientation_error_rad": 3e-7 * s * t ** 2 * noise,
                 "constraint_violation": 1e-11 * s * noise,
                 "slip_lateral": 6e-4 * s * np.cos(t),       # sliding, decades above the rolling slip
                 "slip_wheel_left": 1e-8 * s * np.sin(3 * t), "slip_wheel_right": -1e-8 * s * np.cos(2 * t),
                 "tracking_error": 0.1 * np.exp(-2 * t) + 1e-8 * s, "lyapunov": 0.5 * np.exp(-4 * t) + 1e-12 * s,
                 "input_0": -2 * np.exp(-3 * t), "input_1": np.sin(t),
                 "dissipation": (0.5 - 0.5 * np.exp(-4 * t)) if r["engine"].startswith("reference")
                 else np.full(len(t), np.nan)}
            if r["engine"] == "reference-reduced":
                f["com_error_m"] = f["orientation_error_rad"] = np.full(len(t), np.nan)
            native = r["engine"] in ("mujoco", "drake")
            for q in ("energy_error_rel", "momentum_linear_error_rel", "momentum_angular_error_rel"):
                f["native_" + q] = f[q] * 3.0 if native else np.full(len(t), np.nan)
            frames.append(pd.DataFrame(f))
        pd.concat(frames, ignore_index=True).to_parquet(d / "timeseries.parquet", index=False)
    return summary


@pytest.fixture
def result_folder(tmp_path) -> Path:
    d = tmp_path / "result"
    make_result_folder(d)
    return d


REPORT_BYTES = 600_000     # the fixture's report.html without plotly.js (it was 5.3 MB with plotly.js inlined)


def test_html_works_offline_with_one_shared_plotly(result_folder):
    from plotly.offline import get_plotlyjs, get_plotlyjs_version

    from redham.reports.html import PLOTLY_ASSET
    out = render_report(result_folder)
    assert out == result_folder / "report.html"
    text = out.read_text(encoding="utf-8")
    assert out.stat().st_size < REPORT_BYTES, out.stat().st_size
    assert "plotly.js v" not in text and get_plotlyjs()[:2000] not in text, "plotly.js is not inlined"
    assert PLOTLY_ASSET == f"plotly-{get_plotlyjs_version()}.min.js"
    srcs = re.findall(r"<script[^>]*\bsrc\s*=\s*\"([^\"]*)\"", text, re.I)
    assert srcs == [PLOTLY_ASSET], "one script, plotly.js, by a path relative to the page"
    assert not re.search(r"(https?:)?//[^\s\"'<>]*(cdn|plot\.ly|jsdelivr|unpkg)", text, re.I), "no CDN"
    assert not re.search(r"<link[^>]*\bhref\s*=\s*[\"']?\s*(https?:)?//", text, re.I), "no external stylesheet"
    asset = result_folder / PLOTLY_ASSET
    assert asset.read_bytes() == get_plotlyjs().encode("utf-8")
    # one copy per folder: a second report reuses it; a damaged copy is replaced
    render_report(result_folder, result_folder / "again.html")
    assert [p.name for p in result_folder.glob("plotly*.js")] == [PLOTLY_ASSET]
    asset.write_bytes(b"x" * asset.stat().st_size)
    render_report(result_folder)
    assert asset.read_bytes() == get_plotlyjs().encode("utf-8")
    elsewhere = render_report(result_folder, result_folder.parent / "elsewhere" / "r.html")
    assert (elsewhere.parent / PLOTLY_ASSET).is_file(), "the copy goes beside the page it serves"
    for fid in ALL_FIGURES:
        assert f'id="{fid}"' in text, fid
    assert "redham run fixture --engines all --duration 2 --out results/fixture" in text
    assert "drawn at" in text and f"{LOG_FLOOR:.0e}" in text     # the zero at t = 0 is clipped, and said so


def test_missing_sections_read_not_measured(tmp_path):
    d = tmp_path / "bare"
    make_result_folder(d, timeseries=False, sections=False)
    text = render_report(d, tmp_path / "elsewhere" / "r.html").read_text(encoding="utf-8")
    for what in ("Time series: not measured", "Convergence: not measured", "Speed vs accuracy: not measured",
                 "Joint support: not measured", "Machine: not recorded"):
        assert what in text, what
    assert 'class="plotly-graph-div"' not in text
    assert "mujoco" in text and "x.y" in text     # engine versions fall back to the runs' engine_version


def test_not_a_result_folder_raises(tmp_path):
    with pytest.raises(NotAResultFolder):
        render_report(tmp_path)
    (tmp_path / "summary.json").write_text("{not json")
    with pytest.raises(NotAResultFolder):
        render_report(tmp_path)
    (tmp_path / "summary.json").write_text(json.dumps({"scenario": "x"}))
    with pytest.raises(NotAResultFolder):
        render_report(tmp_path)


def _redham(*args):
    return subprocess.run([sys.executable, "-m", "redham.harness.cli", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=120)


@pytest.mark.parametrize("kind", ["empty", "missing", "garbage"])
def test_cli_report_exit_2_on_non_result(tmp_path, kind):
    d = tmp_path / "d"
    if kind != "missing":
        d.mkdir()
    if kind == "garbage":
        (d / "summary.json").write_bytes(b"\x00\xff not json")
    p = _redham("report", str(d))
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert str(d) in lines[0]


def test_cli_report_writes(result_folder, tmp_path):
    p = _redham("report", str(result_folder))
    assert p.returncode == 0, p.stderr
    assert 10_000 < (result_folder / "report.html").stat().st_size < REPORT_BYTES
    out = tmp_path / "x" / "custom.html"
    p = _redham("report", str(result_folder), "-o", str(out))
    assert p.returncode == 0, p.stderr
    assert out.is_file()


def _chromium() -> str | None:
    for c in ("/usr/bin/chromium", "/usr/lib/chromium/chromium", shutil.which("chromium"),
              shutil.which("chromium-browser")):
        if c and Path(c).is_file():
            return c
    return None


def test_report_in_headless_chromium(result_folder, tmp_path):
    from redham.reports.html import PLOTLY_ASSET
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    exe = _chromium()
    if exe is None:
        pytest.skip("no Chromium found (/usr/bin/chromium; apt-get install chromium)")
    summary = json.loads((result_folder / "summary.json").read_text())
    render_report(result_folder)
    # the folder still works once zipped and unpacked elsewhere (plotly.js is found beside the page)
    archive = shutil.make_archive(str(tmp_path / "zipped"), "zip", result_folder)
    shutil.rmtree(result_folder)
    shutil.unpack_archive(archive, tmp_path / "unzipped")
    out = tmp_path / "unzipped" / "report.html"
    console_errors, page_errors = [], []
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=exe, headless=True, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.on("console", lambda m: console_errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: page_errors.append(str(e)))
            page.goto(out.as_uri(), wait_until="load")
            page.wait_for_function(
                "() => { const d = [...document.querySelectorAll('.plotly-graph-div')];"
                " return d.length > 0 && d.every(x => x.querySelector('.main-svg')); }", timeout=60_000)
            rendered = page.eval_on_selector_all(
                ".plotly-graph-div", "ds => ds.filter(d => d.querySelector('.main-svg')).map(d => d.id)")
            assert sorted(rendered) == sorted(ALL_FIGURES)
            for fid in ALL_FIGURES:    # a trace was drawn in each figure, not only axes
                assert page.locator(f"#{fid} .scatterlayer .trace").count() > 0, fid
            for r in summary["runs"]:
                row = page.locator(f'#run-table tr[data-run="{r["id"]}"]')
                assert row.count() == 1, r["id"]
                assert row.is_visible()
                assert r["status"] in row.inner_text()
                if r["status"] != "ok":
                    reason = page.locator(f'#run-table tr[data-reason-for="{r["id"]}"]')
                    assert reason.is_visible(), r["id"]
                    assert r["reason"] in reason.inner_text()
            assert page.locator("#no-plotly").count() == 0
            shot = tmp_path / "report.png"
            page.screenshot(path=str(shot), full_page=True)
            print(f"screenshot: {shot}")
            errors = console_errors + page_errors
            # report.html copied without its plotly.js: a visible note instead of empty figures
            (out.parent / PLOTLY_ASSET).unlink()
            page.reload(wait_until="load")
            assert page.locator("#no-plotly").is_visible() and "copy or move the whole folder" in \
                page.locator("#no-plotly").inner_text()
        finally:
            browser.close()
    assert not errors, errors
    assert shot.stat().st_size > 10_000


def test_thinning_keeps_peaks():
    from redham.reports.html import MAX_POINTS, _thin
    t = np.linspace(0.0, 100.0, 50_001)
    y = np.full_like(t, 1e-12)
    y[31_337] = 1e-3
    tt, yy = _thin(t, y)
    assert len(tt) <= MAX_POINTS and yy.max() == 1e-3 and tt[np.argmax(yy)] == t[31_337]
    assert tt[0] == 0.0


# ---------------------------------------------------------------------------------------------
# controlled scenarios and contact runs: the figures' JSON, the control section, budgets

def _decode(v):
    """A plotly JSON array: a list, or a typed array {"dtype", "bdata"} (plotly >= 6 for numpy arrays)."""
    if isinstance(v, dict) and "bdata" in v:
        import base64
        return np.frombuffer(base64.b64decode(v["bdata"]), dtype=np.dtype(v["dtype"]))
    return np.asarray(v, dtype=float)


def _figure_json(text: str, fid: str) -> tuple[list, dict]:
    """(data, layout) of the figure with div id `fid`, parsed from its Plotly.newPlot call in the page."""
    m = re.search(r'Plotly\.newPlot\(\s*"' + re.escape(fid) + r'",\s*', text)
    assert m, fid
    dec = json.JSONDecoder()
    data, end = dec.raw_decode(text, m.end())
    layout, _ = dec.raw_decode(text, re.compile(r",\s*").match(text, end).end())
    return data, layout


def test_tracking_figure_log_axes_and_designed_rate(result_folder):
    text = render_report(result_folder).read_text(encoding="utf-8")
    data, layout = _figure_json(text, "fig-tracking")
    assert layout["yaxis"]["type"] == "log" and layout["yaxis2"]["type"] == "log"    # error, V_L
    assert {"tracking error", "Lyapunov function V_L"} <= {a["text"] for a in layout["annotations"]}
    runs = [d for d in data if "designed rate" not in d["name"]]
    assert {d["name"].split(" (fit")[0] for d in runs if d.get("yaxis", "y") == "y"} == \
        {"reference-reduced", "reference-full", "mujoco-rk4-0.001", "mujoco-euler-0.001", "drake-runge_kutta3-0.001"}
    assert any(d["name"].startswith("mujoco-rk4-0.001 (fit 1.7/s)") for d in runs)    # each run's fitted rate
    guides = [d for d in data if "designed rate" in d["name"]]
    assert len(guides) == 2 and all(g["line"]["dash"] == "dash" for g in guides)
    for g in guides:    # e(t0) exp(-rate (t - t0)) through the truth run at t0; V_L decays at twice the rate
        x, y = _decode(g["x"]), _decode(g["y"])
        slope = np.polyfit(x, np.log(y), 1)[0]
        assert slope == pytest.approx(-2.0 * (2 if g.get("yaxis") == "y2" else 1), rel=1e-9)
        assert x[0] == pytest.approx(CONTROL["fit_window_s"][0])
        e0 = 0.1 * np.exp(-2 * 0.5) + 1e-8 * 1e-3 if g.get("yaxis", "y") == "y" else 0.5 * np.exp(-2.0) + 1e-15
        assert y[0] == pytest.approx(e0, rel=1e-3)
    shapes = layout.get("shapes", [])
    assert any(sh.get("x0") == 0.5 for sh in shapes), "the rate-fit window is shaded"
    assert "designed rate 2/s" in text


def test_slip_one_log_panel_per_component(result_folder):
    text = render_report(result_folder).read_text(encoding="utf-8")
    data, layout = _figure_json(text, "fig-slip")
    titles = [a["text"] for a in layout["annotations"]]
    assert titles == ["lateral", "wheel left", "wheel right"]
    for ax in ("yaxis", "yaxis2", "yaxis3"):
        assert layout[ax]["type"] == "log", ax
    assert "matches" not in layout["yaxis2"], "each component on its own axis"
    lateral = [_decode(d["y"]) for d in data if d.get("yaxis", "y") == "y"]
    left = [_decode(d["y"]) for d in data if d.get("yaxis") == "y2"]
    assert len(left) == len(lateral) and all(a.max() > 1e4 * b.max() for a, b in zip(lateral, left))  # decades apart
    assert min(y.min() for y in lateral + left) > 0                        # |slip| on a log axis
    lo, hi = layout["yaxis2"]["range"]       # the axis spans every sample after the first, up to the largest
    assert 10 ** lo < min(y[1:].min() for y in left) and 10 ** hi > max(y.max() for y in left)


def test_control_section_states_zero_order_hold(result_folder):
    text = render_report(result_folder).read_text(encoding="utf-8")
    assert 'id="control-section"' in text and 'href="#control"' in text
    zoh = re.search(r'<p class="zoh" id="control-zoh">(.*?)</p>', text, re.S).group(1)
    assert "continuously inside the right-hand side" in zoh
    assert "zero-order hold" in zoh and "<code>control_dt</code> = 0.01 s" in zoh
    assert "10 engine steps of 0.001 s per period" in zoh
    gains = re.search(r'<table class="runs" id="control-gains">(.*?)</table>', text, re.S).group(1)
    for v in ("16", "18", "10", "11", "-2, -8", "-2, -9"):
        assert f">{v}<" in gains, v
    info = re.search(r'<table class="kv" id="control-info">(.*?)</table>', text, re.S).group(1)
    assert "2 1/s (slowest real part of the designed roots)" in info
    assert "[0.5 s, end of the run]" in info and CONTROL["output"] in info


def test_run_table_says_what_the_timed_region_holds(result_folder, tmp_path):
    """The caption states summary.json's timing definitions; a folder without them states none."""
    text = render_report(result_folder).read_text(encoding="utf-8")
    caption = html.unescape(re.search(r'</table></div>(?:<ol class="runnotes".*?</ol>)?<p class="caption">(.*?)</p>',
                                      text, re.S).group(1))
    assert "wall time, engine stepping (s): engines: the engine's stepping only" in caption, caption
    assert "redham's own time in the loop (s): engines: redham's own time" in caption, caption
    assert "Simulation.advance" in caption
    bare = tmp_path / "bare"
    make_result_folder(bare, timeseries=False, sections=False)
    assert "Simulation.advance" not in render_report(bare).read_text(encoding="utf-8")


def test_uncontrolled_folder_has_no_control_section(tmp_path):
    d = tmp_path / "bare"
    make_result_folder(d, timeseries=False, sections=False)
    text = render_report(d).read_text(encoding="utf-8")
    assert 'id="control-section"' not in text and 'href="#control"' not in text
    assert "zero-order hold" not in text


def test_budget_text_lower_bounds():
    from redham.reports.html import _budget_text
    assert _budget_text(CONTACT_BUDGET) == ("final tracking error ≤ 7.5e-04 m; fitted decay rate ≥ 1.9 1/s; "
                                            "slip / constraint violation ≤ 1.3e-03 m/s")
    assert _budget_text({"com_error_max_m": 1e-5}) == "COM error vs reference ≤ 1.0e-05 m"
    assert _budget_text({"some_metric_min": 3e-7}) == "some metric ≥ 3.0e-07"      # unknown keys read as words
    assert _budget_text(None) == ""
    # redham validate's budget (harness/validate.py): within when either bound holds
    assert _budget_text({"order_min": 3.5, "pose_error_floor_m": 1.2e-10}, {"pose_error_max_m": 3e-6,
                                                                             "convergence_order": 3.98}) == (
        "convergence order of the pose error from dt to dt/2 ≥ 3.5 (measured 3.98) or "
        "pose error vs reference (COM, and orientation x the radius of gyration) ≤ 1.2e-10 m "
        "(100 x the reference's measured floor; measured 3.0e-06 m)")


def test_badges_read_as_words(tmp_path):
    d = tmp_path / "validated"
    summary = make_result_folder(d, timeseries=False, sections=False)
    summary["runs"][2]["budget"] = {"order_min": 3.5, "pose_error_floor_m": 1.2e-10}
    summary["runs"][2]["metrics"]["convergence_order"] = 3.98
    summary["verdicts"] = {"mujoco": {"verdict": "pass", "line": "mass matrix matches"},
                           "dart": {"verdict": "fail", "line": "failed"}}
    (d / "summary.json").write_text(json.dumps(summary))
    text = render_report(d).read_text(encoding="utf-8")
    table = re.search(r'<table class="runs" id="run-table">(.*?)</table>', text, re.S).group(1)
    badges = re.findall(r'<span class="badge [a-z]+"(?: title="([^"]*)")?>([^<]*)</span>', table)
    words = {w for _, w in badges}
    assert words == {"ok", "unsupported", "failed", "within budget", "outside budget", "not assessed"}, words
    for internal in ("pose_error_floor_m", "order_min", "pose_error_max_m", "no budget", ">pass<", ">fail<"):
        assert internal not in table, internal
    assert all(title for title, w in badges if w.endswith("budget") or w == "not assessed")
    assert ("pose error vs reference (COM, and orientation x the radius of gyration) ≤ 1.2e-10 m (100 x the "
            "reference&#x27;s measured floor)") in table
    verdicts = re.search(r'<ul class="verdicts">(.*?)</ul>', text, re.S).group(1)
    assert ">validation passed<" in verdicts and ">validation failed<" in verdicts


def test_run_table_tracking_columns(result_folder):
    text = render_report(result_folder).read_text(encoding="utf-8")
    table = re.search(r'<table class="runs" id="run-table">(.*?)</table>', text, re.S).group(1)
    for head in ("error final", "decay rate fitted", "designed"):
        assert f"<th>{head}<br>" in table, head
    row = re.search(r'<tr class="run status-ok" data-run="drake-runge_kutta3-0.001".*?</tr>', table, re.S).group(0)
    assert "decay rate ≥ 1.9 1/s" in row and "final tracking error ≤ 7.5e-04 m" in row
    assert "<td class=num>2.0e-03</td>" in row            # tracking_error_final = 2e-4 * scale 10
    assert "<td class=num>1.7</td><td class=num>2</td>" in row   # fitted, designed


def test_inputs_figure_and_no_unknown_input_panels(result_folder):
    text = render_report(result_folder).read_text(encoding="utf-8")
    data, layout = _figure_json(text, "fig-inputs")
    assert [a["text"] for a in layout["annotations"]][:2] == ["u_0", "u_1"]
    assert 'id="unplotted"' not in text, "input_k and dissipation are registered columns"


# ---------------------------------------------------------------------------------------------
# issue 19: identical curves, undocumented columns, run order, model header, page size

def _small_folder(d: Path, runs: list[dict], series: dict[str, dict[str, np.ndarray]], **extra) -> Path:
    """A result folder of `runs` whose timeseries holds `series` (run id -> column -> values, t = 0 .. 2 s)."""
    d.mkdir(parents=True, exist_ok=True)
    summary = {"redham_version": "0.2.0", "scenario": "fixture", "runs": runs, **extra}
    (d / "summary.json").write_text(json.dumps(summary))
    t = np.round(np.arange(0, 201) * 0.01, 10)
    frames = [pd.DataFrame({"run": rid, "t": t, **cols}) for rid, cols in series.items()]
    pd.concat(frames, ignore_index=True).to_parquet(d / "timeseries.parquet", index=False)
    return d


def test_identical_curves_get_a_marker_each_and_a_note(tmp_path):
    t = np.arange(0, 201) * 0.01
    first_order = 1e-3 * t + 1e-9                      # four first-order runs drawing the same curve
    ids = ["dart-semi-implicit-euler-0.001", "mujoco-euler-0.001", "mujoco-implicitfast-0.001",
           "pybullet-euler-0.001"]
    runs = [_run("reference-full", "reference-full", "dop853", None)] + \
        [_run(i, i.split("-")[0], i.split("-", 1)[1].rsplit("-", 1)[0], 1e-3) for i in ids]
    series = {"reference-full": {"energy_error_rel": 1e-13 * (1 + t)}}
    for k, i in enumerate(ids):      # the last differs by 1e-6 relative: visually identical all the same
        series[i] = {"energy_error_rel": first_order * (1 + 1e-6 * k)}
    text = render_report(_small_folder(tmp_path / "same", runs, series)).read_text(encoding="utf-8")
    data, _ = _figure_json(text, "fig-energy")
    by_run = {d["name"].split(" (")[0]: d for d in data if d["x"] != [None]}       # the curves ...
    legend = {d["name"].split(" (")[0]: d for d in data if d.get("showlegend", True)}     # ... and the legend
    assert set(by_run) == set(legend) == {"reference-full", *ids}
    for i in ids:       # each legend entry shows its run's marker at full size
        assert legend[i]["marker"]["symbol"] == by_run[i]["marker"]["symbol"] and legend[i]["marker"]["size"] == 8
    assert "markers" not in by_run["reference-full"]["mode"], "a curve of its own needs no marker"
    symbols = [by_run[i]["marker"]["symbol"] for i in ids]
    assert all("markers" in by_run[i]["mode"] for i in ids) and len(set(symbols)) == 4, symbols
    sizes = [np.asarray(by_run[i]["marker"]["size"]) for i in ids]   # staggered: no two markers on one sample
    assert all(not ((a > 0) & (b > 0)).any() for k, a in enumerate(sizes) for b in sizes[k + 1:])
    for i in ids[1:]:
        assert legend[i]["name"] == f"{i} (identical to {ids[0]})"
    caption = re.search(r'data-figure="fig-energy".*?<p class="caption">(.*?)</p>', text, re.S).group(1)
    assert "coincide" in caption and all(i in caption for i in ids) and "reference-full" not in caption


def test_unregistered_columns_are_named_not_plotted(tmp_path):
    t = np.arange(0, 201) * 0.01
    runs = [_run("reference-full", "reference-full", "dop853", None), _run("mujoco-rk4-0.001", "mujoco", "rk4", 1e-3)]
    series = {rid: {"energy_error_rel": 1e-12 * (k + 1) * (1 + t), "H_reduced": 3.7 + 1e-9 * t,
                    "mystery_x": np.exp(t) * (k + 1), "input_extra": t, "slip_lateral": 1e-6 * (1 + t)}
              for k, rid in enumerate(["reference-full", "mujoco-rk4-0.001"])}
    text = render_report(_small_folder(tmp_path / "cols", runs, series)).read_text(encoding="utf-8")
    figures = re.findall(r'<div class="figure" data-figure="([^"]+)"', text)
    assert figures == ["fig-energy", "fig-slip"], figures
    assert "Further per-sample quantities" not in text
    plotted = json.dumps([_figure_json(text, f)[0] for f in figures])
    for c in ("H_reduced", "mystery_x", "input_extra"):
        assert c not in plotted, c
    note = re.search(r'<p class="missing" id="unplotted">(.*?)</p>', text, re.S).group(1)
    assert "Not plotted" in note and "no registered meaning" in note
    assert [c for c in ("H_reduced", "mystery_x", "input_extra", "energy_error_rel", "slip_lateral")
            if f"<code>{c}</code>" in note] == ["H_reduced", "mystery_x", "input_extra"]


ORDER = ["reference-reduced", "reference-full", "dart-ode-0.001", "drake-runge_kutta3-0.001", "mujoco-euler-0.001",
         "mujoco-rk4-0.002", "mujoco-rk4-0.001", "pybullet-default-0.001"]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_run_order_does_not_depend_on_the_summary(tmp_path, seed):
    d = tmp_path / "shuffled"
    summary = make_result_folder(d)
    rng = np.random.default_rng(seed)
    runs = summary["runs"] + [_run("mujoco-rk4-0.002", "mujoco", "rk4", 2e-3, within=True,
                                   budget={"com_error_max_m": 1e-5})]
    summary["runs"] = [runs[k] for k in (rng.permutation(len(runs)) if seed else range(len(runs))[::-1])]
    summary["verdicts"] = {e: {"verdict": "pass", "line": f"{e} line"}
                           for e in rng.permutation(["pybullet", "dart", "mujoco", "drake"])}
    summary["convergence"] = [summary["convergence"][k] for k in rng.permutation(len(summary["convergence"]))]
    (d / "summary.json").write_text(json.dumps(summary))
    df = pd.read_parquet(d / "timeseries.parquet")
    df = pd.concat([df, df[df["run"] == "mujoco-rk4-0.001"].assign(run="mujoco-rk4-0.002")])
    df.sample(frac=1.0, random_state=seed).to_parquet(d / "timeseries.parquet", index=False)
    text = render_report(d).read_text(encoding="utf-8")
    assert re.findall(r'<tr class="run [^"]*" data-run="([^"]+)"', text) == ORDER
    data, _ = _figure_json(text, "fig-energy")
    legend = [t["name"].split(" (")[0] for t in data if t.get("showlegend", True)]
    assert legend == [r for r in ORDER if r not in ("pybullet-default-0.001", "dart-ode-0.001")]
    verdicts = re.search(r'<ul class="verdicts">(.*?)</ul>', text, re.S).group(1)
    assert re.findall(r"<b>([a-z]+)</b>", verdicts) == ["dart", "drake", "mujoco", "pybullet"]
    conv = re.search(r'<table class="runs" id="convergence-table">(.*?)</table>', text, re.S).group(1)
    assert re.findall(r"<tr><td>([a-z]+)</td><td>([a-z_0-9]+)</td>", conv) == \
        [("drake", "runge_kutta3"), ("mujoco", "euler"), ("mujoco", "rk4")]


def test_header_states_gravity_and_initial_state(tmp_path):
    d = tmp_path / "state"
    summary = make_result_folder(d, timeseries=False, sections=False)
    text = render_report(d).read_text(encoding="utf-8")
    header = re.search(r'<table class="kv" id="header">(.*?)</table>\s*<h2', text, re.S).group(1)
    assert re.search(r"<th>gravity</th><td[^>]*>.*not recorded", header)
    assert re.search(r"<th>initial state</th><td>.*not recorded", header)
    q = [0.1, -0.2, 0.3, 0.01, 0.02, 0.03, 0.5, 0.0, -0.5, 1.25]           # J1 free (6), J2 spherical (3), J3 (1)
    v = [0.0, 0.0, 0.0, 0.4, 0.0, 0.0, 1.0, 2.0, 3.0, -4.0]
    summary["model"]["gravity"] = [0.0, 0.0, -9.81]
    summary["initial_state"] = {"q": q, "v": v, "seed": 7, "how": "seeded generic state: every body moves"}
    (d / "summary.json").write_text(json.dumps(summary))
    text = render_report(d).read_text(encoding="utf-8")
    assert '<td id="gravity">g = (0, 0, -9.81) m/s² in the world frame (|g| = 9.81 m/s²)</td>' in text
    state = re.search(r'<table class="state" id="initial-state">(.*?)</table>', text, re.S).group(1)
    rows = re.findall(r"<tr><td>([^<]*)</td><td>([^<]*)</td><td>([^<]*)</td></tr>", state)
    assert rows == [("J1 (free)", "(0.1, -0.2, 0.3, 0.01, 0.02, 0.03)", "(0, 0, 0, 0.4, 0, 0)"),
                    ("J2 (spherical)", "(0.5, 0, -0.5)", "(1, 2, 3)"), ("J3 (revolute)", "(1.25)", "(-4)")]
    assert "seeded generic state: every body moves; seed 7" in text
    summary["model"]["gravity"] = [0, 0, 0]
    summary["initial_state"] = {"q": q[:4], "v": v[:4]}           # lengths that do not match the joints
    (d / "summary.json").write_text(json.dumps(summary))
    text = render_report(d).read_text(encoding="utf-8")
    assert '<td id="gravity">none: g = (0, 0, 0) m/s²</td>' in text
    assert "<tr><td>all joints</td><td>(0.1, -0.2, 0.3, 0.01)</td><td>(0, 0, 0, 0.4)</td></tr>" in text


def test_notes_of_ok_runs_are_listed_once_under_the_table(tmp_path):
    d = tmp_path / "notes"
    summary = make_result_folder(d, timeseries=False, sections=False)
    contact = "wheel-ground contact (engines/contact.py): spheres r = b on a plane"
    for r in summary["runs"]:
        if r["engine"] == "mujoco":
            r["reason"] = contact
    (d / "summary.json").write_text(json.dumps(summary))
    text = render_report(d).read_text(encoding="utf-8")
    notes = re.search(r'<ol class="runnotes" id="run-notes">(.*?)</ol>', text, re.S).group(1)
    assert notes.count(contact) == 1 and "mujoco-euler-0.001, mujoco-rk4-0.001" in notes
    assert 'data-reason-for="mujoco-rk4-0.001"' not in text and 'data-reason-for="dart-ode-0.001"' in text
    assert text.count('<a href="#run-note-1">1</a>') == 2
