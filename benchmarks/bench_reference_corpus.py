"""The two references on every free-base robot of the corpus (docs/robots.md): speed, load and agreement.

For each robot file of :func:`robot_corpus.corpus` that imports on a free base (with the opt-in its
refusal names, as the corpus does), both references integrate ``--duration`` seconds from the default
excitation (seed 0), each robot in a fresh worker process, as ``redham validate`` runs them:

* **kernel load**: the compiled kernels' compile or cache load in that process
  (:func:`redham.reduction.kernels.load_kernels`), before any clock, as summary.json's ``kernel_load_s``;
* **reduced / full**: the CPU time of ``reference-reduced`` (001 Thm 5.4 in the form 002 (2.7),
  reconstructed: every body's pose, energy and momentum per sample) and of ``reference-full``
  (Hamilton's equations, the same outputs), the minimum over ``--repeat`` runs (CPU time, which other
  load on a shared machine inflates less than wall time), and their ratio;
* the realtime factor of each (simulated seconds per CPU second) and their disagreement, the largest
  distance between the two references' body COMs over the run (the reference's own error).

    .venv/bin/python benchmarks/bench_reference_corpus.py [--duration 1] [--repeat 3] [--out docs/reference-timing.md]

With ``--out`` the table is written there as markdown (the committed docs/reference-timing.md).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from robot_corpus import OPT_INS, _opt_in_for, corpus

import redham
from redham.harness.parallel import TaskFailure, run_tasks
from redham.reduction.kernels import load_kernels
from redham.reduction.integrate import simulate_full
from redham.reduction.reduced import simulate_reduced

_KWARG = {"--repair-inertia": "repair_inertia", "--mimic-independent": "mimic_independent",
          "--lenient-xml": "lenient_xml", "--drop-equality": "drop_equality"}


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


def cpu_min(f, repeat: int):
    """``(seconds, result)``: the minimum CPU time of ``f()`` over ``repeat`` runs."""
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.process_time()
        out = f()
        best = min(best, time.process_time() - t0)
    return best, out


def bench_robot(path: Path, duration: float, repeat: int) -> dict:
    """One free-base robot in its worker: the load, both references' CPU times, their disagreement."""
    sc, opts = free_scenario(path, duration)
    load = load_kernels()
    m, q0, v0 = sc.model, sc.q0, sc.v0
    try:
        t_red, (red, _, _) = cpu_min(lambda: simulate_reduced(m, q0, v0, duration, sc.sample_dt), repeat)
    except ValueError as e:
        return {"D": m.D, "opts": opts, "load": load, "refused": str(e).splitlines()[0]}
    t_full, full = cpu_min(lambda: simulate_full(m, q0, v0, duration, sc.sample_dt), repeat)
    return {"D": m.D, "opts": opts, "load": load, "reduced": t_red, "full": t_full,
            "err": float(np.max(np.linalg.norm(red.com - full.com, axis=-1)))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--repeat", type=int, default=3, help="runs per reference (the minimum CPU time is reported)")
    ap.add_argument("--out", type=Path, help="write the table there as markdown")
    args = ap.parse_args(argv)
    T, started, t0 = args.duration, datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), time.monotonic()
    lines, timed = [], []
    head = ("| robot | d.o.f. | options | kernel load (s) | reduced CPU (s) | full CPU (s) | reduced / full | "
            "reduced realtime x | full realtime x | max COM distance (m) |\n|---|---|---|---|---|---|---|---|---|---|")
    print(head, flush=True)
    for r in corpus():
        sc, _ = free_scenario(r.path, T)
        if isinstance(sc, str) or sc.model.joints[0].type.name != "free":
            continue                        # refused (docs/robots.md says why), or held by the file's own joints
        # a fresh worker per robot: its kernel load is the one a validation of that robot pays
        res, = run_tasks([(bench_robot, (r.path, T, args.repeat))], workers=1, labels=[r.name], progress=False)
        if isinstance(res, TaskFailure):
            line = f"| {r.name} | | | | failed: {res.reason} | | | | | |"
        else:
            opts = " ".join("--" + o.replace("_", "-") for o in res["opts"])
            line = f"| {r.name} | {res['D']} | {opts} | {res['load']:.2f} | "
            if "refused" in res:
                line += f"refused: {res['refused']} | | | | | |"
            else:
                timed.append((r.name, res))
                line += (f"{res['reduced']:.3f} | {res['full']:.3f} | {res['reduced'] / res['full']:.2f} | "
                         f"{T / res['reduced']:.1f} | {T / res['full']:.1f} | {res['err']:.1e} |")
        lines.append(line)
        print(line, flush=True)
    ratios = [res["reduced"] / res["full"] for _, res in timed]
    loads = [res["load"] for _, res in timed]
    slower = [name for (name, _), x in zip(timed, ratios) if x > 1]
    summary = (f"{len(timed)} free-base robots, {T:g} s each, CPU time min of {args.repeat}: reduced / full "
               f"median {np.median(ratios):.2f}, largest {max(ratios):.2f}; reference-reduced slower than "
               f"reference-full on {len(slower)}" + (f" ({', '.join(slower)})" if 0 < len(slower) <= 8 else "")
               + f"; kernel load in a fresh worker "
               f"median {np.median(loads):.2f} s, largest {max(loads):.2f} s")
    print(summary)
    if args.out:
        args.out.write_text(
            "# Reference timings on the robot corpus\n\n"
            f"Written by `benchmarks/bench_reference_corpus.py --duration {T:g} --repeat {args.repeat}` (do not edit "
            f"by hand), {started}, {time.monotonic() - t0:.0f} s in all, on a machine of {os.cpu_count()} cores "
            "shared with other work. Every robot of docs/robots.md that imports on a free base, from its default "
            "excitation (seed 0), in a fresh worker process. *kernel load*: the compiled kernels' cache load in that "
            "process before any clock, summary.json's `kernel_load_s` (docs/design.md §4.2), which the references' "
            "`wall_time_s` excludes. *reduced*, *full*: the CPU time of each reference over the run (integration and "
            "every sample's poses, energy and momentum), the minimum of the repeats. *max COM distance*: the two "
            "references' disagreement, the reference's own error. The reduced route against Pinocchio's ABA on "
            "the same motion: `benchmarks/bench_pinocchio_route.py`.\n\n"
            f"**{summary}.**\n\n{head}\n" + "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
