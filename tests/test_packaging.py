"""What a user of the installed distribution relies on: data that ships, loud failures, result files
(result folders: tests/test_result_folders.py)."""
from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from redham.harness import budgets
from redham.harness.inputs import BadInput, parse_engines, parse_integrator_option
from redham.harness.results import atomic_write

REPO = Path(__file__).resolve().parents[1]


def test_missing_budget_file_is_an_error(monkeypatch, tmp_path):
    """A missing budgets.json must not read as 'no budget' (every within_budget null, exit 0)."""
    monkeypatch.setattr(budgets, "BUDGET_FILE", tmp_path / "budgets.json")
    budgets.load_budgets.cache_clear()
    try:
        with pytest.raises(budgets.BudgetFileMissing, match="installation is incomplete"):
            budgets.budget_for("free-body", "mujoco", "rk4", 1e-3, 1.0)
    finally:
        budgets.load_budgets.cache_clear()


def test_budgets_ship_inside_the_package():
    """The file the code reads sits in the import package (the wheel's package data)."""
    assert budgets.BUDGET_FILE.parent == Path(budgets.__file__).parent
    assert budgets.load_budgets()["budgets"]


@pytest.mark.parametrize("umask,mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_result_files_follow_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        atomic_write(tmp_path / "summary.json", lambda tmp: Path(tmp).write_text("{}"))
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "summary.json").stat().st_mode) == mode


def test_engine_names():
    assert parse_engines("MuJoCo, reference-full") == (["reference-full"], ["mujoco"])
    for bad, msg in ((",", "names no engine"), ("mujoco,MUJOCO", "more than once"), ("bullet", "unknown engine")):
        with pytest.raises(BadInput, match=msg):
            parse_engines(bad)


def test_integrator_option():
    assert parse_integrator_option(None) is None
    assert parse_integrator_option("rk4") == ["rk4"]
    assert parse_integrator_option("mujoco=rk4,drake=rk3,mujoco=euler") == {"mujoco": ["rk4", "euler"],
                                                                           "drake": ["rk3"]}
    for bad in ("rk4,drake=rk3", "=rk4", "mujoco=", ","):
        with pytest.raises(BadInput):
            parse_integrator_option(bad)


def test_budget_version_note(monkeypatch):
    key, entry = next((k, e) for k, e in budgets.load_budgets()["budgets"].items() if e.get("engine_version"))
    scenario, engine, integrator = key.split("/")
    assert budgets.budget_version_note(scenario, engine, integrator, entry["engine_version"]) is None
    note = budgets.budget_version_note(scenario, engine, integrator, "99.0")
    assert f"measured with {engine} {entry['engine_version']}; this run used 99.0" in note


def test_no_file_refers_outside_the_repository():
    """The product documents itself: no shipped or committed text points at the developers' brief."""
    bad, needle = [], "../" + "shared"
    for p in REPO.rglob("*"):
        rel = p.relative_to(REPO)
        if rel.parts[0] in (".git", ".venv") or "__pycache__" in rel.parts or not p.is_file():
            continue
        if p.suffix in (".py", ".md", ".toml", ".json", ".txt", "") and needle in p.read_text(errors="ignore"):
            bad.append(str(rel))
    assert not bad, bad
