"""The two references on every free-base robot of the corpus (docs/robots.md): speed and agreement.

For each robot file of :func:`robot_corpus.corpus` that imports on a free base (with the opt-in its
refusal names, as the corpus does), both references integrate ``--duration`` seconds from the default
excitation (seed 0) in this one process, after a warm-up that loads the compiled kernels.  Printed per
robot: the realtime factor of ``reference-reduced`` (001 Thm 5.4 in the form 002 (2.7), reconstructed)
and of ``reference-full`` (Hamilton's equations), and their disagreement, the largest distance between
the two references' body COMs over the run (the reference's own error).  The corpus table's realtime
column cannot say this: it times a 0.1 s run in a fresh worker, mostly the kernels' loading.

    .venv/bin/python benchmarks/bench_reference_corpus.py --duration 1
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from robot_corpus import OPT_INS, _opt_in_for, corpus

import redham
from redham.reduction.integrate import simulate_full
from redham.reduction.reduced import simulate_reduced

_KWARG = {"--repair-inertia": "repair_inertia", "--mimic-independent": "mimic_independent",
          "--lenient-xml": "lenient_xml"}


def free_scenario(path, duration: float):
    """The free-base scenario of the file with the opt-ins its refusals name, or the last refusal."""
    opts: dict = {}
    while True:
        try:
            return redham.robot_scenario(path, duration=duration, options=redham.ImportOptions(**opts)), sorted(opts)
        except redham.BadInput as e:
            opt = _opt_in_for(str(e))
            if opt is None or _KWARG[opt] in opts or len(opts) == len(OPT_INS):
                return str(e), sorted(opts)
            opts[_KWARG[opt]] = True


def timed(f, *args):
    t0 = time.perf_counter()
    out = f(*args)
    return out, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=1.0)
    args = ap.parse_args(argv)
    T = args.duration
    robots = corpus()
    warm, _ = free_scenario(next(r.path for r in robots if r.path.name == "r2d2.urdf"), 0.05)
    simulate_reduced(warm.model, warm.q0, warm.v0, 0.05)
    simulate_full(warm.model, warm.q0, warm.v0, 0.05)
    print(f"{'robot':58s} {'D':>3s} {'reduced':>9s} {'full':>9s} {'|COM_r - COM_f|':>16s}")
    worst_rtf, worst_err, n = np.inf, 0.0, 0
    for r in robots:
        sc, opts = free_scenario(r.path, T)
        if isinstance(sc, str):
            continue                       # refused: the corpus table gives the reason
        if sc.model.joints[0].type.name != "free":
            continue                       # held by the file's own joints: no reduced reference
        try:
            (red, _, _), t_red = timed(simulate_reduced, sc.model, sc.q0, sc.v0, T)
        except ValueError as e:
            print(f"{r.name:58s} reduced refused: {str(e).splitlines()[0]}")
            continue
        full, t_full = timed(simulate_full, sc.model, sc.q0, sc.v0, T)
        err = float(np.max(np.linalg.norm(red.com - full.com, axis=-1)))
        n += 1
        worst_rtf, worst_err = min(worst_rtf, T / t_red), max(worst_err, err)
        note = f"  ({' '.join(opts)})" if opts else ""
        print(f"{r.name:58s} {sc.model.D:3d} {T / t_red:8.2f}x {T / t_full:8.2f}x {err:16.2e}{note}", flush=True)
    print(f"{n} free-base robots, {T:g} s each: slowest reference-reduced {worst_rtf:.2f}x realtime, "
          f"largest disagreement {worst_err:.2e} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
