"""The references' reported times exclude the compiled kernels' compilation (issue 29).

On an empty numba cache (a fresh ``NUMBA_CACHE_DIR``, as after an install) the first reference run of a
process compiles every kernel; it must do so before its clock starts, report the seconds apart as
``kernel_load_s``, and say on stderr that it is compiling.  The runs go in a subprocess: numba reads
``NUMBA_CACHE_DIR`` once, at import, and this process has its kernels loaded already.

One small system (the spacecraft of paper 001 §6) over 0.05 s: compiling is the cost (~10 s of CPU), the
runs themselves take milliseconds.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

#: Run in a fresh interpreter: every numba compile is recorded with whether a reference's integration (the
#: timed region: simulate_full / simulate_reduced as the runner calls them) was running at the time.
SCRIPT = r"""
import json, sys
from numba.core import event
from redham.harness import runner
from redham.scenarios import get_scenario

timed, compiles = [False], []

def timed_region(fn):
    def wrapper(*a, **k):
        timed[0] = True
        try:
            return fn(*a, **k)
        finally:
            timed[0] = False
    return wrapper

runner.simulate_full = timed_region(runner.simulate_full)
runner.simulate_reduced = timed_region(runner.simulate_reduced)

class Listener(event.Listener):
    def on_start(self, ev):
        compiles.append(timed[0])
    def on_end(self, ev):
        pass

sc = get_scenario("spacecraft6dof")
with event.install_listener("numba:compile", Listener()):
    reduced = runner.run_reference_reduced(sc, 0.05)[0]
    full = runner.run_reference_full(sc, 0.05)[0]
json.dump({"compiles": len(compiles), "compiles_timed": sum(compiles),
           "runs": [{k: getattr(r, k) for k in ("status", "wall_time_s", "kernel_load_s")} for r in (reduced, full)]},
          sys.stdout)
"""


def test_reference_times_exclude_compilation_on_an_empty_cache(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    proc = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout)
    reduced, full = got["runs"]
    assert got["compiles"] > 0, "the cache was not empty: nothing was compiled, so nothing is tested"
    assert got["compiles_timed"] == 0, f"{got['compiles_timed']} kernels compiled inside a reference's clock"
    assert "compiling the reference's kernels, once per install" in proc.stderr
    assert reduced["status"] == full["status"] == "ok"
    # The first run of the process paid the compilation, apart; the second found the kernels loaded.
    assert reduced["kernel_load_s"] > 0 and full["kernel_load_s"] == 0.0
    # Compiling takes seconds (~10 s of CPU here); 0.05 s of this 13-coordinate system integrates in
    # milliseconds: a reported time that held the compilation would exceed the load itself.
    assert reduced["wall_time_s"] < reduced["kernel_load_s"]
    # The cache now holds the kernels: a second process loads them (no compile) and says nothing.
    proc = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    again = json.loads(proc.stdout)
    assert again["compiles"] == 0
    assert "compiling the reference's kernels" not in proc.stderr
