"""Throughput as batched engines' users measure it: simulated steps per second against the number of worlds.

One model (a scenario's reference model compiled by the MuJoCo adapter, so both engines step the
same ``MjModel``), ``--steps`` steps per world at dt = 1e-3 from the scenario's initial state:

* ``mujoco-warp``: one ``mujoco_warp.step`` call advances every world (``put_data(nworld=N)``);
  timed after one untimed warm-up step (kernel compile and load are outside the clock) and closed
  by ``warp.synchronize()``;
* ``mujoco (C, loop)``: C MuJoCo looping over N ``MjData``, ``mj_step(m, d, steps)`` each.

World-steps per second is ``N x steps / time``; the ratio column is MuJoCo Warp's over C MuJoCo's,
measured in the same run.  Each figure is the minimum over ``--repeat`` repeats (wall time).  The
device is warp's: CUDA where present (the card is named), else its CPU device.

    .venv/bin/python benchmarks/bench_batched.py [--scenario kuka-free] [--integrator rk4]
        [--worlds 1,4,16,64,256,1024,4096] [--steps 20] [--repeat 3]
"""
from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from redham.engines.base import get_engine  # noqa: E402
from redham.scenarios import get_scenario  # noqa: E402


def warp_rate(sim, n: int, steps: int, repeat: int) -> float:
    """World-steps per second of MuJoCo Warp with ``n`` worlds."""
    import mujoco_warp as mjw
    import warp as wp
    best = np.inf
    for _ in range(repeat):
        wd = mjw.put_data(sim.m, sim.d, nworld=n)
        mjw.step(sim.wm, wd)                # compile/load and first-touch outside the clock
        wp.synchronize()
        t0 = time.perf_counter()
        for _ in range(steps):
            mjw.step(sim.wm, wd)
        wp.synchronize()
        best = min(best, time.perf_counter() - t0)
        if not np.isfinite(wd.qpos.numpy()).all():
            raise FloatingPointError(f"MuJoCo Warp diverged with {n} worlds")
    return n * steps / best


def c_rate(sim, n: int, steps: int, repeat: int) -> float:
    """World-steps per second of C MuJoCo looping over ``n`` copies of the same data."""
    import mujoco
    best = np.inf
    for _ in range(repeat):
        datas = [mujoco.MjData(sim.m) for _ in range(n)]
        for d in datas:
            d.qpos[:], d.qvel[:] = sim.d.qpos, sim.d.qvel
        t0 = time.perf_counter()
        for d in datas:
            mujoco.mj_step(sim.m, d, steps)
        best = min(best, time.perf_counter() - t0)
    return n * steps / best


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="kuka-free")
    ap.add_argument("--integrator", default="rk4")
    ap.add_argument("--worlds", default="1,4,16,64,256,1024,4096")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    import warp as wp
    sc = get_scenario(args.scenario)
    warp_adapter = get_engine("mujoco-warp")
    sim = warp_adapter.build(sc.model, args.integrator, 1e-3)
    sim.set_state(sc.q0, sc.v0)
    device = wp.get_device()
    where = device.name if device.is_cuda else f"warp CPU device ({platform.processor() or platform.machine()})"
    print(f"{args.scenario} ({sc.model.N} bodies, nv = {sc.model.D}), {args.integrator} at dt = 1e-3, "
          f"{args.steps} steps per world, min of {args.repeat}; MuJoCo Warp {warp_adapter.version()} on {where}")
    print(f"{'worlds':>7} {'mujoco-warp (world-steps/s)':>28} {'mujoco C loop (world-steps/s)':>30} {'warp / C':>9}")
    for n in (int(x) for x in args.worlds.split(",")):
        w = warp_rate(sim, n, args.steps, args.repeat)
        c = c_rate(sim, n, args.steps, args.repeat)
        print(f"{n:>7} {w:>28.4g} {c:>30.4g} {w / c:>9.3g}", flush=True)


if __name__ == "__main__":
    main()
