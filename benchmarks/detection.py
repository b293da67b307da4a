"""What the verdicts catch: injected defects through ``redham validate`` and ``redham run``; the table of docs/detection.md.

Each defect of :mod:`faults` (tests/faults.py: damping, clock, gravity, dry friction, one body's inertia,
the velocity terms) at each size is injected into every engine whose API carries it, on two classes of
configurations, and run through

- ``redham validate`` on pybullet_data's KUKA iiwa (``kuka_iiwa/model.urdf``, ``--base fixed``, gravity
  -9.81 m/s^2 along -z) and Unitree A1 (``a1/a1.urdf``, free base, validate's zero gravity);
- ``redham run kuka-free`` and ``redham run spacecraft6dof`` (the scenarios' 2 s, zero gravity).

The classes (:data:`CLASSES`): *first-order*, the configurations people run (PyBullet, DART, MuJoCo euler and
implicitfast, Drake discrete, the toy's semi-implicit Euler), and *higher-order* (MuJoCo rk4, Drake rk3 and
rk5, the toy's RK4).  One command runs every engine of a class at once, each with its own defect
(``REDHAM_FAULTS`` holds one per engine), so a (target, class, size) takes as many commands as MuJoCo has
defects.  For each engine the row records the verdict or exit and which check caught it
(:func:`caught_by`): a conformance check (mass matrix, accelerations, step consistency, energy/momentum),
the trajectory test (validate's order or limit test), a budget, a failed run.  A gravity defect where the
target has no gravity is *n/a*.  The undamaged engines (``REDHAM_FAULTS`` empty) run the same commands.

    .venv/bin/python benchmarks/detection.py [--sizes 1e-2,1e-4] [--targets kuka,a1] [--classes first-order]
                                             [--jobs 1] [--out results/detection] [--write docs/detection.md]

Bounded: (targets x classes x sizes x 5 + controls) commands of one to a few tens of seconds each, one at a
time by default, each with validate's/run's 2 worker processes (``--jobs 2`` doubles the load on a
2-core machine for little gain).  Rows are cached in ``--out``/rows.json: a re-run redoes only what is missing
(``--fresh`` redoes everything; ``--no-run`` only tables what is there).
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))        # faults.py lives with the tests' other damaged engines

from faults import DEFECTS, TOY  # noqa: E402

SIZES = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6)

CLASSES: dict[str, dict[str, tuple[str, ...]]] = {
    "first-order": {"mujoco": ("euler", "implicitfast"), "pybullet": ("euler",), "dart": ("semi-implicit-euler",),
                    "drake": ("discrete",), TOY: ("semi-implicit-euler",)},
    "higher-order": {"mujoco": ("rk4",), "drake": ("rk3", "rk5"), TOY: ("rk4",)},
}

#: engine -> its defects, in the order the rounds take them (the shared ones first, so that the later rounds
#: carry MuJoCo alone)
ENGINE_DEFECTS = {e: [d for d, es in DEFECTS.items() if e in es]
                  for e in ("mujoco", "pybullet", "dart", "drake", TOY)}
ROUNDS = max(len(d) for d in ENGINE_DEFECTS.values())


def _data(rel: str) -> str:
    import pybullet_data
    return str(Path(pybullet_data.getDataPath()) / rel)


def targets() -> dict[str, dict]:
    """name -> the command's kind and arguments, and whether its model has gravity."""
    return {
        "kuka": {"kind": "validate", "args": [_data("kuka_iiwa/model.urdf"), "--base", "fixed",
                                              "--gravity", "0", "0", "-9.81"], "gravity": True},
        "a1": {"kind": "validate", "args": [_data("a1/a1.urdf")], "gravity": False},
        "kuka-free": {"kind": "run", "args": ["kuka-free"], "gravity": False},
        "spacecraft6dof": {"kind": "run", "args": ["spacecraft6dof"], "gravity": False},
    }


# --------------------------------------------------------------------------- reading a result

_CHECK_NAMES = (("mass", "mass matrix"), ("accel", "accelerations"), ("step", "step consistency"),
                ("energy", "energy/momentum"), ("momentum", "energy/momentum"))


def _failed_checks(node, path: str = "") -> list[str]:
    """Every ``{"passed": False, ...}`` below ``node``, by the key path that leads to it."""
    out = []
    if isinstance(node, dict):
        if node.get("passed") is False and path:
            out.append(path)
        for k, v in node.items():
            out += _failed_checks(v, f"{path}.{k}" if path else str(k))
    elif isinstance(node, list):
        for v in node:
            out += _failed_checks(v, path)
    return out


def _check_name(path: str) -> str:
    low = path.lower()
    return next((name for key, name in _CHECK_NAMES if key in low), path)


def caught_by(summary: dict, engine: str, kind: str) -> tuple[str, list[str]]:
    """``(outcome, checks)`` of one engine in one result: validate's verdict or run's ``fail``/``pass``/
    ``not judged``, and the names of the checks that failed."""
    checks: list[str] = []
    for c in summary.get("conformance") or []:
        if c.get("engine") != engine:
            continue
        found = _failed_checks({k: v for k, v in c.items() if k != "passed"})
        if found:
            checks += [_check_name(p) for p in found]
        elif c.get("passed") is False:     # one check only (the mass matrix, before issue 30's conformance)
            checks.append("mass matrix" if "mass_matrix_rel_max" in c else "conformance")
        if c.get("status") not in (None, "ok", "unsupported"):
            checks.append(f"conformance {c['status']}")
    mine = [r for r in summary.get("runs", []) if r.get("engine") == engine]
    if any(r.get("within_budget") is False for r in mine):      # validate's budget is its trajectory test
        checks.append("trajectory" if kind == "validate" else "budget")
    if any(r.get("status") == "failed" for r in mine):
        checks.append("failed run")
    if kind == "validate":
        v = (summary.get("verdicts") or {}).get(engine, {})
        outcome = v.get("verdict", "missing")
        if outcome == "fail" and not checks:        # a verdict failed by nothing above: validate's own line
            checks.append("verdict")
        return outcome, sorted(set(checks))
    if checks:
        return "fail", sorted(set(checks))
    judged = any(r.get("within_budget") is not None for r in mine) or any(
        c.get("engine") == engine for c in summary.get("conformance") or [])
    return ("pass" if judged else "not judged"), []


# --------------------------------------------------------------------------- one command

def command(target: dict, engines: dict[str, tuple[str, ...]], out: Path) -> list[str]:
    integ = ",".join(f"{e}={i}" for e, its in engines.items() for i in its)
    return [sys.executable, "-m", "redham", target["kind"], *target["args"], "--engines", ",".join(engines),
            "--integrator", integ, "--out", str(out), "--force"]


def run_one(target_name: str, cls: str, size: float, faults: dict[str, str], timeout: float) -> list[dict]:
    """One command: the engines of ``cls`` with ``faults`` (engine -> defect, at ``size``); a row per engine."""
    target = targets()[target_name]
    engines = {e: CLASSES[cls][e] for e in (faults if faults else CLASSES[cls])}
    env = {**os.environ, "PYTHONPATH": str(ROOT / "tests"), "REDHAM_PLUGINS": "faults",
           "REDHAM_FAULTS": ",".join(f"{e}~{d}~{size:g}" for e, d in faults.items())}
    with tempfile.TemporaryDirectory(prefix="redham_detect_") as tmp:
        out = Path(tmp) / "out"
        t0 = time.time()
        try:
            p = subprocess.run(command(target, engines, out), env=env, capture_output=True, text=True,
                               timeout=timeout, cwd=ROOT)
            code, err = p.returncode, p.stderr.strip().splitlines()[-1:] if p.returncode not in (0, 1) else []
        except subprocess.TimeoutExpired:
            code, err = None, [f"timed out after {timeout:g} s"]
        wall = time.time() - t0
        summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    rows = []
    for e in engines:
        defect = faults.get(e, "none")
        outcome, checks = caught_by(summary, e, target["kind"]) if summary else ("error", [])
        rows.append({"target": target_name, "kind": target["kind"], "class": cls, "engine": e, "defect": defect,
                     "size": size if faults else 0.0, "outcome": outcome, "checks": checks, "exit": code,
                     "error": err[0] if err else None, "wall_s": round(wall, 1),
                     "caught": outcome == "fail"})
    return rows


def plan(target_names, classes, sizes) -> list[tuple[str, str, float, dict[str, str]]]:
    """Every command: per target, class and size, one per round of defects; then the undamaged engines."""
    gravity = {t: targets()[t]["gravity"] for t in target_names}
    jobs = []
    for t in target_names:
        for cls in classes:
            jobs.append((t, cls, 0.0, {}))
            for size in sizes:
                for r in range(ROUNDS):
                    faults = {e: ENGINE_DEFECTS[e][r] for e in CLASSES[cls] if r < len(ENGINE_DEFECTS[e])
                              and (gravity[t] or ENGINE_DEFECTS[e][r] != "gravity")}
                    if faults:
                        jobs.append((t, cls, size, faults))
    return jobs


def _key(job) -> str:
    t, cls, size, faults = job
    return f"{t}|{cls}|{size:g}|" + ",".join(f"{e}~{d}" for e, d in sorted(faults.items()))


# --------------------------------------------------------------------------- the table

_ABBREV = {"mass matrix": "M", "accelerations": "A", "step consistency": "S", "energy/momentum": "E",
           "trajectory": "T", "budget": "B", "failed run": "F", "verdict": "V"}


def _cell(row: dict | None, applies: bool) -> str:
    if row is None:
        return "·" if applies else "n/a"
    if row["caught"]:
        return "**" + "".join(_ABBREV.get(c, "?") for c in row["checks"]) + "**"
    return {"pass": "–", "not judged": "nj", "inconclusive": "inc"}.get(row["outcome"], row["outcome"])


def table(rows: list[dict], sizes) -> list[str]:
    """Markdown: per target, rows (class, engine, defect), columns sizes; then the undamaged engines."""
    lines = []
    by = {(r["target"], r["class"], r["engine"], r["defect"], r["size"]): r for r in rows}
    for t in dict.fromkeys(r["target"] for r in rows):
        kind = next(r["kind"] for r in rows if r["target"] == t)
        lines += [f"### {t} (`redham {kind}`)", "",
                  "| class | engine | defect | " + " | ".join(f"{s:g}" for s in sizes) + " |",
                  "|---|---|---|" + "---|" * len(sizes)]
        for cls in dict.fromkeys(r["class"] for r in rows if r["target"] == t):
            for e in CLASSES[cls]:
                for d in ENGINE_DEFECTS[e]:
                    cells = [by.get((t, cls, e, d, s)) for s in sizes]
                    applies = d != "gravity" or targets()[t]["gravity"]
                    lines.append(f"| {cls} | {e} | {d} | " + " | ".join(_cell(c, applies) for c in cells) + " |")
        lines.append("")
    lines += ["### Undamaged engines", "", "| target | class | engine | verdict / outcome | checks failed |",
              "|---|---|---|---|---|"]
    for r in rows:
        if r["defect"] == "none":
            lines.append(f"| {r['target']} | {r['class']} | {r['engine']} | {r['outcome']} | "
                         f"{', '.join(r['checks']) or '–'} |")
    return lines


def counts(rows: list[dict], size: float, cls: str) -> list[str]:
    """'caught k of n' per target at one size and class (n/a rows, i.e. not run, excluded)."""
    out = []
    for t in dict.fromkeys(r["target"] for r in rows):
        mine = [r for r in rows if r["target"] == t and r["class"] == cls and r["size"] == size and r["defect"] != "none"]
        if mine:
            out.append(f"- {t}, {cls}, size {size:g}: **{sum(r['caught'] for r in mine)} of {len(mine)}** caught")
    return out


def _git(*args) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True).stdout.strip()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(f"{s:g}" for s in SIZES))
    ap.add_argument("--targets", default=",".join(targets()))
    ap.add_argument("--classes", default=",".join(CLASSES))
    ap.add_argument("--jobs", type=int, default=1, help="commands at a time (each uses 2 workers); default 1")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per command (default 900)")
    ap.add_argument("--out", default=str(ROOT / "results" / "detection"))
    ap.add_argument("--fresh", action="store_true", help="ignore the rows cached in --out")
    ap.add_argument("--write", help="write the markdown table to this file")
    ap.add_argument("--no-run", action="store_true",
                    help="run nothing: table what --out holds (a command not run shows as ·)")
    args = ap.parse_args(argv)
    sizes = [float(s) for s in args.sizes.split(",")]
    names = [t for t in args.targets.split(",") if t]
    classes = [c for c in args.classes.split(",") if c]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cache_file = out / "rows.json"
    cache = {} if args.fresh or not cache_file.exists() else json.loads(cache_file.read_text())
    jobs = plan(names, classes, sizes)
    todo = [] if args.no_run else [j for j in jobs if _key(j) not in cache]
    print(f"{len(jobs)} commands, {len(todo)} to run", flush=True)
    t0 = time.time()

    def one(job):
        rows = run_one(*job, timeout=args.timeout)
        cache[_key(job)] = rows
        cache_file.write_text(json.dumps(cache, indent=1))
        for r in rows:
            print(f"{r['target']:<15} {r['class']:<13} {r['engine']:<12} {r['defect']:<9} {r['size']:<7g} "
                  f"{r['outcome']:<12} {','.join(r['checks']) or '-':<28} {r['wall_s']:6.1f} s"
                  + (f"  {r['error']}" if r["error"] else ""), flush=True)

    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        list(pool.map(one, todo))
    rows = [r for j in jobs if _key(j) in cache for r in cache[_key(j)]]
    wall = time.time() - t0
    lines = [f"Measured {datetime.date.today().isoformat()} at commit `{_git('rev-parse', '--short', 'HEAD')}`"
             + (" (with uncommitted changes)" if _git("status", "--porcelain", "--", "reduction", "engines", "harness",
                                                    "scenarios") else "")
             + f", {len(jobs)} commands in {wall:.0f} s ({len(todo)} run now), by",
             "", "```", "python benchmarks/detection.py " + " ".join(argv if argv is not None else sys.argv[1:]), "```", ""]
    for cls in classes:
        for s in sizes:
            lines += counts(rows, s, cls)
    lines += [""] + table(rows, sizes)
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        Path(args.write).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
