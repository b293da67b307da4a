"""The MJCF and SDF part of the robot corpus: every MJCF in pybullet_data ``mjcf/`` and every SDF and URDF
in Drake's ``share/drake/examples``, imported and validated with motion on every engine.

    .venv/bin/python benchmarks/robot_corpus_formats.py [--duration 0.05] [--json corpus.json] [--only NAME ...]

Per robot: its format, d.o.f., joint types, the base it ran on (``the file's`` when the file hangs every
root from the world by its own joints), a verdict per engine (or the import's
refusal and its reason), the import notes (what was stripped) and the wall time of its validation.
The state: joint rates drawn from N(0, 0.5^2) per coordinate (seed 0) and, on a free base, a base
twist of 0.1 m/s and 0.3 rad/s magnitude, so every body moves (until the default seeded excitation
of `redham validate` lands, which this table will then use).  A robot refused on a free base because
several of its links have no joint is run with ``--base fixed``, as its engine's own examples weld
them.  Output: a markdown table (docs/robots.md's columns) on stdout and, with ``--json``, the rows.
"""
import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from redham import api  # noqa: E402
from redham.harness.inputs import BadInput  # noqa: E402
from redham.reduction.urdf import FREE_JOINT_NAME  # noqa: E402
from redham.scenarios.robot_files import detect_format, load_robot_file  # noqa: E402

RATE_SCALE = 0.5          # rad/s (or m/s) per joint coordinate: visible motion over a short run
BASE_TWIST = (0.1, 0.3)   # m/s, rad/s on a free base


def corpus() -> list[tuple[str, Path]]:
    import pybullet_data
    import pydrake
    mjcf = sorted((Path(pybullet_data.getDataPath()) / "mjcf").glob("*.xml"))
    examples = Path(pydrake.__file__).parent / "share" / "drake" / "examples"
    drake = sorted(p for p in examples.rglob("*") if p.suffix in (".sdf", ".urdf"))
    return ([(f"pybullet_data/mjcf/{p.name}", p) for p in mjcf]
            + [(f"drake/examples/{p.relative_to(examples)}", p) for p in drake])


def _state(model, rng) -> dict:
    mounted = model.joints[0].name.startswith(FREE_JOINT_NAME)
    nb = model.joints[0].type.dof if mounted else 0
    state = {"joint_rates": list(RATE_SCALE * rng.standard_normal(model.D - nb))} if model.D > nb else {}
    if mounted and nb == 6:
        v, w = rng.standard_normal(3), rng.standard_normal(3)
        state["base_twist"] = list(BASE_TWIST[0] * v / np.linalg.norm(v)) + list(BASE_TWIST[1] * w / np.linalg.norm(w))
    return state


def _import(path: Path):
    for base in ("free", "fixed"):
        try:
            return base, load_robot_file(path, base=base), None
        except ValueError as e:
            if base == "free" and "--base fixed" in str(e):
                continue
            return base, None, str(e)


def row(label: str, path: Path, duration: float, out: Path) -> dict:
    base, imp, refusal = _import(path)
    r = {"robot": label, "format": None, "base": base, "dof": None, "joint_types": None, "verdicts": {},
         "notes": [], "refusal": refusal, "wall_time_s": None}
    if imp is None:
        try:
            r["format"] = detect_format(path)
        except ValueError:
            pass
        return r
    m = imp.model
    if base != "fixed" and not m.joints[0].name.startswith(FREE_JOINT_NAME):
        r["base"] = "the file's"          # every root hangs from the world by its own joints: --base does not apply
    r.update(format=imp.format, dof=m.D, notes=list(imp.notes),
             joint_types=sorted({j.type.name for j in m.joints}))
    state = _state(m, np.random.default_rng(0))
    t0 = time.perf_counter()
    try:
        summary = api.validate(path, base=base, duration=duration, out=out, force=True, **state)
    except BadInput as e:
        r["refusal"] = str(e)
        return r
    r["wall_time_s"] = time.perf_counter() - t0
    r["verdicts"] = {e: (v["verdict"], v["line"]) for e, v in summary["verdicts"].items()}
    return r


def markdown(rows: list[dict]) -> str:
    engines = sorted({e for r in rows for e in r["verdicts"]}) or ["verdict"]
    head = ["robot", "format", "base", "dof", "joint types", *engines, "wall (s)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        if r["refusal"]:
            reason = "refused: " + r["refusal"].split(": ", 1)[-1].replace("|", "/")
            cells = [r["robot"], r["format"] or "?", r["base"], "-", "-", reason, *["-"] * (len(engines) - 1), "-"]
        else:
            cells = [r["robot"], r["format"], r["base"], str(r["dof"]), ", ".join(r["joint_types"]),
                     *(r["verdicts"].get(e, ("-", ""))[0] for e in engines), f"{r['wall_time_s']:.0f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=0.05, help="simulated seconds per robot (default 0.05)")
    ap.add_argument("--json", type=Path, help="also write the rows here")
    ap.add_argument("--only", nargs="+", help="robots whose label contains one of these")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, (label, path) in enumerate(corpus()):
            if args.only and not any(s in label for s in args.only):
                continue
            rows.append(row(label, path, args.duration, Path(tmp) / f"r{k}"))
            r = rows[-1]
            print(f"# {label}: {r['refusal'] or {e: v[0] for e, v in r['verdicts'].items()}}", file=sys.stderr)
            if args.json:                   # after every robot: a long corpus run interrupted keeps its rows
                args.json.write_text(json.dumps(rows, indent=1))
    print(markdown(rows))
    for r in rows:
        if r["notes"]:
            print(f"\n{r['robot']}: " + "; ".join(r["notes"]))
        for e, (verdict, line) in r["verdicts"].items():
            if verdict != "pass":
                print(f"\n{r['robot']} {e} {verdict}: {line.splitlines()[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
