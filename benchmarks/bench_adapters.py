"""What redham's engine loop costs on top of the engines it drives.

For every engine's default configurations on ``spacecraft6dof`` and ``kuka-free`` (open loop, the
scenario's initial state, ``--duration`` simulated seconds), in one run, minimum over repeats:

* ``raw``: the engine stepping the same number of steps through its own Python API, one call per
  step, on the adapter's engine model (MuJoCo ``mj_step(m, d)``, PyBullet ``stepSimulation``,
  DART ``World.step``, Drake ``Simulator.AdvanceTo`` of the next step's time); no redham code;
* ``raw/interval``: the same calls one sample interval at a time with the engine's state getters
  (``floor`` below) in between, untimed: what the engine's stepping costs when it is interrupted at
  every sample as in a run, the floor of the timed region;
* ``timed``: redham's timed region (``wall_time_s`` of :func:`redham.harness.engine_loop.sample_engine`);
* ``overhead``: ``timed / raw - 1``;
* ``read``: the loop's per-sample cost during the run, outside the timed region (the engine's raw
  state copied, its warnings and finiteness checked), and its ratio to the raw stepping of one sample
  interval (the issue's goal: at most 0.10 on spacecraft6dof at dt = 1e-3);
* ``floor``: the engine's own getters of the state a read copies, nothing copied, converted or
  checked (MuJoCo a copy of ``qpos`` and ``qvel``, PyBullet ``getBasePositionAndOrientation``,
  ``getBaseVelocity`` and ``getJointStatesMultiDof``, DART ``getPositions`` and ``getVelocities``,
  Drake ``GetPositionsAndVelocities``), timed where a run reads, after each interval of the
  ``raw/interval`` loop (the engine's caches as the stepping left them), and its ratio to the raw
  stepping of one interval: what the read cannot go below through the engine's Python API;
* ``decode``: per sample, the decoding after the run (``decode_time_s``: each raw state put back into
  the engine, then state normalisation, link poses, COMs, the reference's and the engine's energy and
  momentum).  ``read + decode`` is the whole of ``harness_time_s`` per sample.

Then the KUKA on a free base stepped *directly* from its URDF, with no redham model, by MuJoCo
(``MjSpec`` from the URDF, a free joint added to the root, contacts off) and by PyBullet
(``loadURDF``, damping and motors off) for the scenario's 2 s, against the ``wall_time_s`` redham
reports for the same run (``engine_run``).

    .venv/bin/python benchmarks/bench_adapters.py [--repeat 5] [--duration 0.5]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from redham.engines.base import EngineUnavailable, get_engine  # noqa: E402
from redham.harness.engine_loop import sample_engine  # noqa: E402
from redham.harness.runner import engine_run, start_engine_run  # noqa: E402
from redham.reduction.integrate import sample_times  # noqa: E402
from redham.scenarios import get_scenario  # noqa: E402
from redham.scenarios.kuka_free import urdf_path  # noqa: E402

ENGINES = ("mujoco", "pybullet", "dart", "drake")
SCENARIOS = ("spacecraft6dof", "kuka-free")


def raw_stepper(engine: str, sim):
    """``steps -> None``: the engine's own single-step call ``steps`` times on the adapter's engine model."""
    if engine == "mujoco":
        import mujoco
        m, d = sim.m, sim.d
        return lambda steps: [mujoco.mj_step(m, d) for _ in range(steps)]
    if engine == "pybullet":
        import pybullet
        cid = sim.cid
        return lambda steps: [pybullet.stepSimulation(physicsClientId=cid) for _ in range(steps)]
    if engine == "dart":
        world = sim.world
        return lambda steps: [world.step() for _ in range(steps)]
    if engine == "drake":
        simulator, context, dt = sim.simulator, sim.simulator.get_context(), sim.dt

        def advance(steps):
            t0 = context.get_time()
            for k in range(1, steps + 1):
                simulator.AdvanceTo(t0 + k * dt)
        return advance
    raise ValueError(engine)


def state_getters(engine: str, sim):
    """``() -> None``: the engine's own calls for the state :meth:`raw_state` copies (the read's floor)."""
    if engine == "mujoco":
        qpos, qvel = sim.d.qpos, sim.d.qvel
        return lambda: (qpos.copy(), qvel.copy())
    if engine == "pybullet":
        import pybullet
        cid, trees = sim.cid, sim._trees

        def calls():
            for tree in trees:
                if not tree.fixed_base:
                    pybullet.getBasePositionAndOrientation(tree.bid, physicsClientId=cid)
                    pybullet.getBaseVelocity(tree.bid, physicsClientId=cid)
                if tree.links:
                    pybullet.getJointStatesMultiDof(tree.bid, tree.links, physicsClientId=cid)
        return calls
    if engine == "dart":
        skel = sim.skel
        return lambda: (skel.getPositions(), skel.getVelocities())
    if engine == "drake":
        plant, context = sim.plant, sim.context
        return lambda: plant.GetPositionsAndVelocities(context)
    raise ValueError(engine)


def restart(engine: str, sim, sc) -> None:
    """The scenario's initial state, and Drake's clock back where the adapter left it after raw stepping."""
    if engine == "drake":
        sim.simulator.get_mutable_context().SetTime(sim.k * sim.dt)
        sim._ref = None                     # the adapter's cached decoding of the state it last stepped to
    sim.set_state(sc.q0, sc.v0)




def measure(sc, engine: str, integrator: str, dt: float, duration: float, repeat: int) -> dict:
    start = start_engine_run(sc, engine, integrator, dt)
    sim = start.sim
    ts = sample_times(duration, sc.sample_dt)
    steps = int(round(ts[-1] / dt))
    per_sample = int(round(sc.sample_dt / dt))
    raw_step, getters = raw_stepper(engine, sim), state_getters(engine, sim)
    raw, chunked, timed, read, decode, floor = np.inf, np.inf, np.inf, np.inf, np.inf, np.inf
    try:
        for _ in range(repeat):        # interleaved, so a slow spell of the machine hits all three
            restart(engine, sim, sc)
            t0 = time.perf_counter()
            raw_step(steps)
            raw = min(raw, time.perf_counter() - t0)
            restart(engine, sim, sc)
            wall, got = 0.0, 0.0
            for _ in range(steps // per_sample):
                t0 = time.perf_counter()
                raw_step(per_sample)
                t1 = time.perf_counter()
                getters()
                wall, got = wall + t1 - t0, got + time.perf_counter() - t1
            chunked = min(chunked, wall)
            floor = min(floor, got / (steps // per_sample))
            restart(engine, sim, sc)
            smp = sample_engine(sim, sc, ts, dt, start.constraint)
            timed = min(timed, smp.wall_time_s)
            read = min(read, smp.read_time_s / len(ts))
            decode = min(decode, smp.decode_time_s / len(ts))
    finally:
        start.close()
    interval = raw / steps * per_sample
    return {"raw": raw, "chunked": chunked, "timed": timed, "steps": steps, "read": read, "decode": decode,
            "read_ratio": read / interval, "floor": floor, "floor_ratio": floor / interval}


def mujoco_direct(duration: float, dt: float, repeat: int) -> float:
    """MuJoCo stepping the KUKA URDF itself (free joint on the root, zero gravity, contacts off)."""
    import mujoco
    spec = mujoco.MjSpec.from_file(str(urdf_path()))
    spec.worldbody.first_body().add_freejoint()
    spec.option.timestep = dt
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.disableflags = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    m = spec.compile()
    m.dof_damping[:] = 0.0
    d = mujoco.MjData(m)
    steps = int(round(duration / dt))
    best = np.inf
    for _ in range(repeat):
        mujoco.mj_resetData(m, d)
        t0 = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(m, d)
        best = min(best, time.perf_counter() - t0)
    return best


def pybullet_direct(duration: float, dt: float, repeat: int) -> float:
    """PyBullet stepping the KUKA URDF itself (floating base, zero gravity, damping and motors off)."""
    import pybullet
    cid = pybullet.connect(pybullet.DIRECT)
    try:
        bid = pybullet.loadURDF(str(urdf_path()), useFixedBase=False, physicsClientId=cid)
        pybullet.setGravity(0, 0, 0, physicsClientId=cid)
        pybullet.setTimeStep(dt, physicsClientId=cid)
        n = pybullet.getNumJoints(bid, physicsClientId=cid)
        for k in range(-1, n):
            pybullet.changeDynamics(bid, k, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                                    physicsClientId=cid)
        pybullet.setJointMotorControlArray(bid, list(range(n)), pybullet.VELOCITY_CONTROL, forces=[0.0] * n,
                                           physicsClientId=cid)
        sid = pybullet.saveState(physicsClientId=cid)
        steps = int(round(duration / dt))
        best = np.inf
        for _ in range(repeat):
            pybullet.restoreState(sid, physicsClientId=cid)
            t0 = time.perf_counter()
            for _ in range(steps):
                pybullet.stepSimulation(physicsClientId=cid)
            best = min(best, time.perf_counter() - t0)
        return best
    finally:
        pybullet.disconnect(physicsClientId=cid)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--duration", type=float, default=0.5, help="simulated seconds per timed run")
    args = ap.parse_args(argv)
    print(f"open loop, {args.duration:g} s simulated, min over {args.repeat} repeats; us/step = time / steps.\n"
          "raw: the engine's own step call in one loop; raw/interval: the same calls one sample interval at a "
          "time, the run's raw-state read between (untimed);\ntimed: redham's timed region (wall_time_s); overhead: "
          "timed / raw - 1; read: the run's per-sample cost outside the timed region, and its ratio to raw "
          "stepping of one interval;\nfloor: the engine's own getters of that state alone, and its ratio; decode: per sample, the decoding of the recorded states after the run")
    print(f"{'scenario':16s} {'engine':9s} {'integrator':26s} {'raw us/step':>11s} {'raw/interval':>12s} "
          f"{'timed us/step':>13s} {'overhead':>9s} {'read us/sample':>14s} {'read/raw interval':>17s} "
          f"{'floor us':>8s} {'floor/raw interval':>18s} {'decode us/sample':>16s}")
    for name in SCENARIOS:
        sc = get_scenario(name)
        for engine in ENGINES:
            try:
                configs = get_engine(engine).default_configs()
            except EngineUnavailable as e:
                print(f"{name:16s} {engine:9s} unavailable: {e}")
                continue
            for integrator, dt in configs:
                r = measure(sc, engine, integrator, dt, args.duration, args.repeat)
                us = 1e6 / r["steps"]
                print(f"{name:16s} {engine:9s} {integrator + f' dt={dt:g}':26s} {r['raw'] * us:11.2f} "
                      f"{r['chunked'] * us:12.2f} {r['timed'] * us:13.2f} {r['timed'] / r['raw'] - 1:9.1%} "
                      f"{r['read'] * 1e6:14.1f} {r['read_ratio']:17.3f} {r['floor'] * 1e6:8.1f} "
                      f"{r['floor_ratio']:18.3f} {r['decode'] * 1e6:16.1f}")
    sc = get_scenario("kuka-free")
    print(f"\nkuka-free, {sc.duration:g} s at dt = 1e-3: redham's reported wall_time_s against the engine stepping "
          "the URDF directly (min over repeats)")
    for engine, direct in (("mujoco", mujoco_direct), ("pybullet", pybullet_direct)):
        reported = min(engine_run(sc, engine, "euler", 1e-3, sc.duration).wall_time_s for _ in range(args.repeat))
        own = direct(sc.duration, 1e-3, args.repeat)
        print(f"{engine:9s} reported wall_time_s {reported:.4f} s, direct {own:.4f} s, ratio {reported / own:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
