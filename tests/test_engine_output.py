"""Adapters write nothing to the process's stdout or stderr while imported, described, built and stepped.

Engines' C code writes to file descriptors 1 and 2 directly (PyBullet's import
banner, DART's warnings about massless bodies), which would land in the
middle of ``redham list`` and in a user's terminal.  Each engine runs in a
fresh interpreter, since an import prints only once per process.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from redham.engines.base import ENGINE_MODULES

pytestmark = pytest.mark.crosscheck     # every test here builds or imports an engine

ROOT = Path(__file__).resolve().parents[1]

_SCRIPT = """
import sys
sys.path[:0] = [{root!r}, {tests!r}]
import numpy as np
from conftest import random_tree
from redham.engines.base import EngineUnavailable, get_engine
try:
    ad = get_engine({name!r})
except EngineUnavailable:
    raise SystemExit(77)
ad.version(); ad.integrators()
types = [t for t, s in ad.joint_support().items() if s.mode in ("native", "composed") and t != "free"]
model = random_tree(np.random.default_rng(0), types, root="free" if ad.joint_support()["free"].mode != "unsupported"
                    else "fixed", name="every-type")
for integ, dt in ad.default_configs():
    sim = ad.build(model, integ, dt)
    for _ in range(3):
        sim.advance(1, np.ones(model.D))
    sim.get_state(); sim.mass_matrix()
    sim.close()
"""


@pytest.mark.parametrize("name", sorted(ENGINE_MODULES))
def test_adapter_is_silent(name):
    script = _SCRIPT.format(root=str(ROOT), tests=str(ROOT / "tests"), name=name)
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, cwd=ROOT, timeout=600)
    if run.returncode == 77:
        pytest.skip(f"{name} is not available here")
    assert run.returncode == 0, run.stderr.decode(errors="replace")[-2000:]
    assert run.stdout == b"", f"{name} wrote to stdout: {run.stdout[:500]!r}"
    assert run.stderr == b"", f"{name} wrote to stderr: {run.stderr[:500]!r}"
