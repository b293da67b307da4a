"""The public API (``import redham``, docs/api.md) and the command line's packaging surface."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

import redham
from redham.harness.cli import build_parser

REPO = Path(__file__).resolve().parents[1]


def _python(code: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=600)


def test_import_redham_loads_no_engine(tmp_path):
    """``import redham`` is cheap: the API resolves on first use and no engine is imported."""
    r = _python("import sys, redham; f = redham.run; "
                "print(sorted(m for m in sys.modules if m.split('.')[0] in "
                "('pydrake', 'pybullet', 'mujoco', 'dartpy')))", tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


def test_version_everywhere(tmp_path):
    from importlib.metadata import version
    want = f"redham {version('redham')}"
    for cmd in ([sys.executable, "-m", "redham", "--version"], [str(Path(sys.executable).with_name("redham")),
                                                                  "--version"]):
        r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0 and r.stdout.strip() == want, (cmd, r.stdout, r.stderr)
    assert redham.__version__ == version("redham")


def test_unknown_attribute_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'nonexistent'"):
        redham.nonexistent  # noqa: B018


def _options(sub: str):
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return [a for a in action.choices[sub]._actions if a.option_strings and a.dest != "help"]


@pytest.mark.parametrize("sub", ["run", "validate", "report", "sweep", "compare"])
def test_every_option_states_its_default(sub):
    """Every option of every --help says what happens when it is not given."""
    missing = [a.option_strings[0] for a in _options(sub)
               if not a.help or not re.search(r"default|implies", a.help)]
    assert not missing, f"redham {sub}: options without a stated default: {missing}"


@pytest.mark.parametrize("sub,option,unit", [("run", "--dt", "seconds"), ("run", "--duration", "seconds"),
                                             ("validate", "--base-twist", "m/s"), ("validate", "--gravity", "m/s^2"),
                                             ("run", "--engines", "comma list"), ("run", "--integrator", "mujoco=rk4")])
def test_help_gives_units_and_forms(sub, option, unit):
    a = next(a for a in _options(sub) if option in a.option_strings)
    assert unit in a.help
    if option == "--dt":
        assert "divide the 0.01 s sample interval" in a.help


@pytest.mark.crosscheck
def test_api_example_runs_as_documented(tmp_path):
    """docs/examples/api_example.py, the example of docs/api.md, run as a user runs a script (MuJoCo and the
    references, in spawned workers that import the script again)."""
    r = subprocess.run([sys.executable, str(REPO / "docs" / "examples" / "api_example.py")], cwd=tmp_path,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "mujoco-rk4-0.001" in r.stdout and "within budget: True" in r.stdout
    assert re.search(r"verdict: pass", r.stdout), r.stdout
    assert "refused: --engines names 'mujoco' more than once" in r.stdout
