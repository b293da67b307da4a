"""A new engine is one file plus one registration (docs/engines.md): the toy plugin, end to end.

The plugin module (tests/toy_engine.py) is named in REDHAM_PLUGINS, as a user would, and runs
through the command line in worker processes like the built-in engines.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from redham.engines.base import EngineAdapter, Simulation

HERE = Path(__file__).resolve().parent


def _redham(*args, cwd, plugins="toy_engine"):
    env = {**os.environ, "REDHAM_PLUGINS": plugins, "PYTHONPATH": str(HERE)}
    return subprocess.run([sys.executable, "-m", "redham", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=600)


def test_the_toy_meets_the_protocol(monkeypatch):
    """In process; the toy's registration is undone after, so no later test runs it as "all"."""
    from redham.engines import base
    from redham.scenarios import get_scenario
    monkeypatch.setattr(base, "ENGINE_MODULES", dict(base.ENGINE_MODULES))
    monkeypatch.setattr(base, "_cache", dict(base._cache))
    sys.modules.pop("toy_engine", None)
    import toy_engine
    assert "toy" in base.ENGINE_MODULES
    assert isinstance(toy_engine.ADAPTER, EngineAdapter)
    sc = get_scenario("free-body-axisymmetric")
    assert isinstance(toy_engine.ADAPTER.build(sc.model, "rk4", 1e-3), Simulation)


@pytest.mark.crosscheck
def test_a_plugin_engine_runs_in_the_workers(tmp_path):
    """``redham run --engines toy``: the worker processes load the plugin and the run is checked."""
    r = _redham("run", "free-body-axisymmetric", "--engines", "reference-full,toy", "--duration", "0.2",
                "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    runs = {x["id"]: x for x in json.loads((tmp_path / "out" / "summary.json").read_text())["runs"]}
    toy = runs["toy-rk4-0.001"]
    assert toy["status"] == "ok" and toy["engine_version"] == "0.1", toy
    # RK4 at 1e-3 s on a 0.2 s top: the error is the reference's own (~1e-12 m), not the toy's
    assert toy["metrics"]["com_error_max_m"] < 1e-9
    assert toy["within_budget"] is None          # no committed budget: not assessed, and said so


@pytest.mark.crosscheck
def test_validate_measures_a_plugin_engines_order(tmp_path):
    """validate runs dt and dt/2 and fits the toy's order (4); the verdict is a pass."""
    import pybullet_data
    urdf = Path(pybullet_data.getDataPath()) / "kuka_iiwa" / "model.urdf"
    r = _redham("validate", str(urdf), "--base", "fixed", "--engines", "reference-full,toy", "--duration", "0.2",
                "--joint-rates", "0.5", "-0.4", "0.3", "0.6", "-0.2", "0.4", "0.1", "--dt", "0.005",
                "--out", str(tmp_path / "v"), cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    verdict = json.loads((tmp_path / "v" / "summary.json").read_text())["verdicts"]["toy"]
    assert verdict["verdict"] == "pass", verdict


def test_a_plugin_that_fails_to_import_is_one_line(tmp_path):
    (tmp_path / "broken_plugin.py").write_text("raise RuntimeError('the vendor SDK is missing')\n")
    env = {**os.environ, "REDHAM_PLUGINS": "broken_plugin", "PYTHONPATH": str(tmp_path)}
    r = subprocess.run([sys.executable, "-m", "redham", "list"], cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == ["redham: REDHAM_PLUGINS: plugin module 'broken_plugin' failed to "
                                             "import: RuntimeError: the vendor SDK is missing"]
