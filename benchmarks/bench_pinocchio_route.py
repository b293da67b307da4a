"""The references end to end against the Pinocchio route a user would pick instead, on the same motion.

Motion: the ``kuka-free`` scenario (the KUKA iiwa of pybullet_data on a free base, zero gravity,
its joint rates and base twist) over 5 s, sampled every 0.01 s.

* **Pinocchio route** (integration only): the same URDF read by Pinocchio on a FreeFlyer, its
  ``aba`` integrated on the Lie group by scipy's DOP853 at the references' rtol = atol = 1e-12:
  the state is ``(delta, v)`` with ``q = integrate(q_ref, delta)``, ``delta' = dIntegrate^-1 v``,
  re-centred (``q_ref <- q``, ``delta <- 0``) when ``|delta|`` passes 1, dense output at the samples.
* ``reference-full`` and ``reference-reduced``: :func:`simulate_full` and :func:`simulate_reduced`,
  end to end (integration, re-centring, and every body's pose, energy and momentum at every
  sample, which the Pinocchio route does not compute).

Printed in one run: CPU time (min over ``--repeat`` runs, after :func:`load_kernels` has compiled or
loaded the kernels), the ratios to the Pinocchio route, the number of right-hand-side evaluations
during the integration (the reduced reference's reconstruction of the samples is one further
kernel call per chart of the shape), and the agreement of the final COM of every body between the
three.  The kernels' load (compile, or load from numba's on-disk cache) is printed apart.

    .venv/bin/python benchmarks/bench_pinocchio_route.py [--duration 5] [--repeat 3]
"""
from __future__ import annotations

import argparse
import functools
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import pinocchio_oracle as po  # noqa: E402

from redham.reduction import integrate, reduced  # noqa: E402
from redham.reduction.kernels import load_kernels  # noqa: E402
from redham.reduction.integrate import ATOL, RTOL, sample_times, simulate_full  # noqa: E402
from redham.reduction.model import hamilton_rhs  # noqa: E402
from redham.reduction.reduced import simulate_reduced  # noqa: E402
from redham.scenarios.kuka_free import kuka_free, urdf_path  # noqa: E402

#: Re-centre the Pinocchio route's tangent chart beyond this norm (as the reduced reference's
#: reconstruction coordinates, reduced.RECONSTRUCTION_RECENTER).
RECENTER = 1.0


def pinocchio_route(side, q0, v0, ts):
    """DOP853 on ``(delta, v)`` of Pinocchio's ABA; returns the COM of every body at ``ts[-1]`` and the RHS count."""
    import pinocchio as pin

    m, d = side.model, side.data
    zero = np.zeros(m.nv)
    calls = [0]
    state = {"q_ref": q0.copy()}

    def rhs(t, z):
        calls[0] += 1
        delta, v = z[:m.nv], z[m.nv:]
        q = pin.integrate(m, state["q_ref"], delta)
        Jd = pin.dIntegrate(m, state["q_ref"], delta, pin.ArgumentPosition.ARG1)
        return np.concatenate([np.linalg.solve(Jd, v), pin.aba(m, d, q, v, zero)])

    def too_far(t, z):
        return RECENTER - np.linalg.norm(z[:m.nv])
    too_far.terminal, too_far.direction = True, -1

    t0, z = ts[0], np.concatenate([zero, v0])
    while True:
        sol = solve_ivp(rhs, (t0, ts[-1]), z, method="DOP853", rtol=RTOL, atol=ATOL, events=too_far,
                        t_eval=ts[ts >= t0])
        if sol.status != 1:
            z = sol.y[:, -1]
            break
        z = sol.y_events[0][0]
        state["q_ref"] = pin.integrate(m, state["q_ref"], z[:m.nv])
        z = np.concatenate([zero, z[m.nv:]])
        t0 = sol.t_events[0][0]
    q = pin.integrate(m, state["q_ref"], z[:m.nv])
    pin.forwardKinematics(m, d, q)
    return np.array([d.oMi[j].act(m.inertias[j].lever) for j in side.jid]), calls[0]


def counted(fn):
    """``fn`` with a call counter (the references' right-hand sides)."""
    def wrapper(*a, **k):
        wrapper.calls += 1
        return fn(*a, **k)
    wrapper.calls = 0
    return wrapper


def timed(fn, repeat: int):
    """``(seconds, result)`` of ``fn``: the minimum over ``repeat`` runs of this process's CPU time, which
    other load on a shared machine does not inflate as it does wall time (every route is single-threaded)."""
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.process_time()
        out = fn()
        best = min(best, time.process_time() - t0)
    return best, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--repeat", type=int, default=3, help="runs per route (the minimum CPU time is reported)")
    ap.add_argument("--numpy", action="store_true",
                    help="run the references' right-hand sides in their numpy forms (the specification) instead "
                         "of the compiled kernels; the outputs per sample and the reconstruction rate stay compiled")
    args = ap.parse_args(argv)
    if args.numpy:
        integrate.compiled_hamilton_rhs = hamilton_rhs
        reduced.ReducedSystem.rhs = functools.partialmethod(reduced.ReducedSystem.rhs, compiled=False)

    sc = kuka_free()
    model, q0, v0, T = sc.model, sc.q0, sc.v0, args.duration
    ts = sample_times(T, sc.sample_dt)

    load = load_kernels()

    side = po.from_urdf(model, str(urdf_path()))
    q_pin = po.configuration(side, model, q0)
    v_pin = po.velocity_map(side, model, q0, q_pin) @ v0
    t_pin, (com_pin, n_pin) = timed(lambda: pinocchio_route(side, q_pin, v_pin, ts), args.repeat)

    integrate.compiled_hamilton_rhs = counted(integrate.compiled_hamilton_rhs)
    t_full, full = timed(lambda: simulate_full(model, q0, v0, T, sc.sample_dt), args.repeat)
    n_full = integrate.compiled_hamilton_rhs.calls // args.repeat
    reduced.ReducedSystem.rhs = counted(reduced.ReducedSystem.rhs)
    t_red, (red, _, _) = timed(lambda: simulate_reduced(model, q0, v0, T, sc.sample_dt), args.repeat)
    n_red = reduced.ReducedSystem.rhs.calls // args.repeat

    print(f"{'numpy forms' if args.numpy else 'compiled kernels'}: "
          f"{T:g} s of {sc.name} ({model.D} coordinates), DOP853 at rtol = atol = {RTOL:g}, "
          f"CPU time min over {args.repeat} runs")
    print(f"{'route':<32}{'CPU s':>9}{'x Pinocchio':>13}{'RHS calls':>11}{'realtime x':>12}")
    for name, t, n in (("Pinocchio ABA + DOP853 (Lie group)", t_pin, n_pin), ("reference-full", t_full, n_full),
                       ("reference-reduced", t_red, n_red)):
        print(f"{name:<32}{t:>9.3f}{t / t_pin:>13.2f}{n:>11d}{T / t:>12.1f}")
    err = lambda a, b: np.linalg.norm(a - b, axis=-1).max()
    print(f"final COM of every body: reference-full vs Pinocchio {err(full.com[-1], com_pin):.1e} m, "
          f"reference-reduced vs reference-full {err(red.com[-1], full.com[-1]):.1e} m "
          f"(over the whole run {err(red.com, full.com):.1e} m)")
    print(f"the compiled kernels' load in this process, before any clock (compile, or load from the cache): "
          f"{load:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
