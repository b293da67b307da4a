"""The integrator-free dynamics conformance (redham.harness.conformance) and honest unavailability (issue 30).

Every registered scenario on every engine must conform, with a power far below the 1e-4 defects of
issue 30; MuJoCo damaged by 1e-4 (tests/damaged_mujoco.py: damping, gravity, clock) offering only
first-order integrators must not; an installed engine whose adapter fails to load is a failed run,
exit 1, never ``unsupported``.  The oracle of the conformance is the reference's own equations; the
oracle of these tests is the defect put in the engine's own model.
"""
from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from redham.engines import base
from redham.engines.base import ENGINE_MODULES, EngineBroken, EngineUnavailable, get_engine, register_engine
from redham.harness.cli import main
from redham.harness.conformance import conformance_run, describe, reference_accelerations
from redham.reduction.model import hamilton_rhs, metric
from redham.scenarios import SCENARIOS, get_scenario

pytestmark = pytest.mark.crosscheck     # every test here builds or imports an engine

HERE = Path(__file__).parent
ENGINES = sorted(ENGINE_MODULES)        # the built-in engines (plugins register later, on import)
#: issue 30: defects of relative size 1e-4 must be caught, so every correct engine's conformance must resolve
#: less: 1e-5 (the step bound 1e-6 plus what correct engines leave) is a factor 10 below.
POWER_MAX = 1e-5


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_every_engine_conforms_on_every_scenario(scenario, engine):
    c = conformance_run(get_scenario(scenario).model, engine)
    if c["status"] == "unsupported":
        pytest.skip(c["reason"])
    assert c["status"] == "ok" and c["passed"], describe(c)
    assert c["accel_power_rel"] < POWER_MAX and c["step_power_rel"] < POWER_MAX, describe(c)


def test_reference_accelerations_match_a_finite_difference_of_the_momentum():
    """``qddot`` from the exact ``Kdot v`` against ``K^-1 (pdot - (K(q + h v) - K(q - h v)) / 2h v)``:
    central differences with |h v| ~ 1e-5 leave O(h^2) ~ 1e-10 and round-off eps / h ~ 1e-11."""
    model = get_scenario("kuka-free").model
    rng = np.random.default_rng(3)
    q, v, tau = rng.uniform(-0.5, 0.5, model.D), rng.normal(size=model.D), rng.normal(size=model.D)
    a, K = reference_accelerations(model, q, v, tau)
    _, pdot = hamilton_rhs(model, q, K @ v, tau=tau)
    h = 1e-5 / np.abs(v).max()
    kdot = (metric(model, q + h * v) - metric(model, q - h * v)) / (2 * h)
    np.testing.assert_allclose(a, np.linalg.solve(K, pdot - kdot @ v), rtol=1e-7, atol=1e-8)


@pytest.fixture(scope="module")
def kuka():
    """pybullet_data's KUKA iiwa on a fixed base under gravity, the issue's robot."""
    import pybullet_data
    from redham.scenarios.robot_files import robot_file_scenario
    return robot_file_scenario(Path(pybullet_data.getDataPath()) / "kuka_iiwa" / "model.urdf", base="fixed").model


@pytest.fixture(scope="module")
def damaged():
    sys.path.insert(0, str(HERE))
    mod = importlib.import_module("damaged_mujoco")
    yield mod
    ENGINE_MODULES.pop(mod.NAME, None)
    base._cache.pop(mod.NAME, None)


@pytest.mark.parametrize("integrator", ["euler", "implicitfast"])
@pytest.mark.parametrize("defect", ["damping", "gravity", "clock"])
def test_a_1e4_defect_on_a_first_order_integrator_fails_the_conformance(kuka, damaged, defect, integrator):
    """The trajectory test cannot see these (issue 30: 0 of 4 caught); forward dynamics sees damping and
    gravity, only the step consistency sees the clock."""
    c = conformance_run(kuka, damaged.NAME, [(f"{defect}-{integrator}", 1e-3)])
    assert c["status"] == "ok" and not c["passed"], describe(c)
    checks = c["checks"]
    assert not checks[f"step consistency {defect}-{integrator}"]["passed"], describe(c)
    assert checks["accelerations"]["passed"] is (defect == "clock"), describe(c)
    assert checks["mass matrix"]["passed"], describe(c)


def _redham(*args, plugins: str, tmp_path: Path):
    env = {**os.environ, "REDHAM_PLUGINS": plugins, "PYTHONPATH": str(HERE)}
    return subprocess.run([sys.executable, "-m", "redham", *args], env=env, capture_output=True, text=True,
                          timeout=600, cwd=tmp_path)


def test_an_installed_engine_whose_api_changed_fails_the_run_with_its_line(tmp_path):
    """tests/drifted_mujoco.py removes ``mujoco.mjtIntegrator``: MuJoCo is installed, so its runs and its
    conformance fail with the exception's line and the exit status is 1, while DART runs."""
    out = tmp_path / "out"
    r = _redham("run", "free-body", "--engines", "mujoco,dart", "--duration", "0.05", "--out", str(out),
                plugins="drifted_mujoco", tmp_path=tmp_path)
    assert r.returncode == 1, r.stdout + r.stderr
    line = "AttributeError: module 'mujoco' has no attribute 'mjtIntegrator'"
    assert line in r.stdout and "Traceback" not in r.stdout + r.stderr
    s = json.loads((out / "summary.json").read_text())
    status = {r["engine"]: r["status"] for r in s["runs"]}
    assert status["mujoco"] == "failed" and status["dart"] == "ok", status
    conf = {c["engine"]: c for c in s["conformance"]}
    assert conf["mujoco"]["status"] == "failed" and line in conf["mujoco"]["reason"]
    assert conf["dart"]["passed"]


def test_an_engine_that_is_not_installed_is_unsupported_and_judged_nowhere(tmp_path):
    """tests/uninstalled_dart.py hides dartpy: DART's runs and conformance are unsupported, MuJoCo's are judged,
    and the exit status is MuJoCo's (0): the rule for ``--engines all`` on a machine without an engine."""
    out = tmp_path / "out"
    r = _redham("run", "free-body", "--engines", "mujoco,dart", "--duration", "0.05", "--out", str(out),
                plugins="uninstalled_dart", tmp_path=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.loads((out / "summary.json").read_text())
    dart = [x for x in s["runs"] + s["conformance"] if x["engine"] == "dart"]
    assert dart and all(x["status"] == "unsupported" and "dart: not installed" in x["reason"] for x in dart), dart


def test_only_a_missing_package_makes_an_engine_unavailable(tmp_path, monkeypatch):
    """A plugin adapter whose own package is absent is unavailable; one that raises anything else, or
    misses a module of redham, is broken."""
    monkeypatch.syspath_prepend(str(tmp_path))
    (tmp_path / "absent_engine.py").write_text("import no_such_engine_package\n")
    (tmp_path / "drifted_engine.py").write_text("import numpy\nnumpy.no_such_attribute\n")
    (tmp_path / "stale_engine.py").write_text("import redham.engines.no_such_module\n")
    cases = {"absent": ("absent_engine", "no_such_engine_package", EngineUnavailable),
             "drifted": ("drifted_engine", None, EngineBroken),
             "stale": ("stale_engine", None, EngineBroken),
             "declared": ("absent_engine", "some_other_package", EngineBroken)}
    try:
        for name, (module, package, expected) in cases.items():
            register_engine(f"x-{name}", module, package)
            with pytest.raises(EngineUnavailable) as e:
                get_engine(f"x-{name}")
            assert type(e.value) is expected, (name, e.value)
    finally:
        for name in cases:
            ENGINE_MODULES.pop(f"x-{name}", None)
            base.ENGINE_PACKAGES.pop(f"x-{name}", None)
            base._cache.pop(f"x-{name}", None)


def test_a_run_that_judges_nothing_exits_1(tmp_path, capsys):
    """The references alone have no budget and no verdict: the terminal says nothing was judged."""
    assert main(["run", "free-body", "--engines", "reference-full", "--duration", "0.05", "--out",
                 str(tmp_path / "out")]) == 1
    assert "nothing was judged: exit status 1" in capsys.readouterr().out
