"""The references' reported times exclude the compiled kernels' compilation (issue 29).

On an empty numba cache (a fresh ``NUMBA_CACHE_DIR``, as after an install) the first reference run of a
process compiles every kernel; it must do so before its clock starts, report the seconds apart as
``kernel_load_s``, and say on stderr that it is compiling.  The runs go in a subprocess: numba reads
``NUMBA_CACHE_DIR`` once, at import, and this process has its kernels loaded already.

Three small systems over 0.05 s (the spacecraft of paper 001 §6, a planar base, a cart on a slider with no
section coordinates), whose kernels' argument types differ in what a model hands them: compiling is the
cost (~25 s of CPU), the runs themselves take milliseconds.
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
import numpy as np
from numba.core import event
from redham.harness import runner
from redham.reduction import joints
from redham.reduction.model import Body, Joint, MultibodyModel
from redham.scenarios import Scenario, get_scenario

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

# A cart on a slider carrying a pendulum: its symmetry group is the slider's, all of it isotropy (no section
# coordinates), unlike the spacecraft's and the warm-up's free base.
at = np.eye(4)
at[2, 3] = -0.4
J = np.diag([0.01, 0.02, 0.03])
cart = MultibodyModel([Body("cart", 1.0, J, np.eye(4)), Body("pole", 0.3, J, at)],
                      [Joint("slider", joints.prismatic((1, 0, 0)), -1, 0, np.eye(4)),
                       Joint("hinge", joints.revolute((0, 1, 0)), 0, 1, np.eye(4))], gravity=(0, 0, -9.81))
runs = []
with event.install_listener("numba:compile", Listener()):
    for sc in (get_scenario("spacecraft6dof"), get_scenario("planar-space-robot"),
               Scenario("cart", "cart", cart, np.array([0.0, 0.3]), np.array([0.1, -0.5]), 0.05)):
        runs += [runner.run_reference_reduced(sc, 0.05)[0], runner.run_reference_full(sc, 0.05)[0]]
json.dump({"compiles": len(compiles), "compiles_timed": sum(compiles),
           "runs": [{k: getattr(r, k) for k in ("status", "wall_time_s", "kernel_load_s")} for r in runs]},
          sys.stdout)
"""


def test_reference_times_exclude_compilation_on_an_empty_cache(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    proc = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout)
    reduced = got["runs"][0]
    assert got["compiles"] > 0, "the cache was not empty: nothing was compiled, so nothing is tested"
    assert got["compiles_timed"] == 0, f"{got['compiles_timed']} kernels compiled inside a reference's clock"
    assert "compiling the reference's kernels, once per install" in proc.stderr
    assert [r["status"] for r in got["runs"]] == ["ok"] * 6
    # The first run of the process paid the compilation, apart; the others found the kernels loaded.
    assert reduced["kernel_load_s"] > 0 and [r["kernel_load_s"] for r in got["runs"][1:]] == [0.0] * 5
    # Compiling takes seconds (~25 s of CPU here); 0.05 s of this 13-coordinate system integrates in
    # milliseconds: a reported time that held the compilation would exceed the load itself.
    assert reduced["wall_time_s"] < reduced["kernel_load_s"]
    # The cache now holds the kernels: a second process loads them (no compile) and says nothing.
    proc = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    again = json.loads(proc.stdout)
    assert again["compiles"] == 0
    assert "compiling the reference's kernels" not in proc.stderr
