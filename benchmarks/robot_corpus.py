"""`redham validate` on every robot file shipped with the installed engines: the table of docs/robots.md.

Sources (:data:`SOURCES`): the URDFs of ``pybullet_data`` and its MJCF (``mjcf/``), the URDFs and SDFs
under ``share/drake`` of the pydrake install, and three collections installed next to redham, never as its
dependencies (``pip install --no-deps example-robot-data dm_control gymnasium``): example-robot-data's URDFs,
dm_control's suite and gymnasium's MuJoCo assets (MJCF).  Each file is validated with the default excitation (a seeded
state in which every body moves), on a free base, and also on a fixed base for arms (:func:`bases_for`); a
file whose own joints hold it to the world is validated once (*the file's* base: ``--base`` does not apply);
a file with several jointless roots is validated on a fixed base, as its engine welds them; a file refused
because of a vendor
reality is retried with the opt-in the refusal names (``--repair-inertia``, ``--mimic-independent``,
``--lenient-xml``), and the table says so.  Every validation is its own ``python -m redham validate``
process, so a crash or a hang costs one row.

Formats are pluggable: :data:`FORMATS` maps a format name to the file suffix and the command that
validates one file of it; :data:`SOURCES` lists (name, folder, format, sub-folder, how many files of a family
to take).  MJCF is compiled by MuJoCo, SDF parsed by Drake (:mod:`redham.scenarios.robot_files`); the table
lists what each import stripped (damping, actuators, contacts, ...) under the rows.

Refusals are classed by the one line of the refusal (:data:`REFUSALS`): *legitimate* (the file is
malformed, physically impossible, or has nothing that moves) or a *named redham limitation*.  A refusal
that matches no rule is listed as *unclassified*, which the table counts separately: the goal is none.

``pybullet_data/random_urdfs`` holds 1000 single-body objects made by one generator; every 100th is taken
(``--all-random`` takes all).

    nohup .venv/bin/python benchmarks/robot_corpus.py --duration 0.1 > corpus.log 2>&1 &

``--source`` and ``--only`` select robots; ``--section NAME`` writes the table as one marked section of
``--out`` and keeps the rest (docs/robots.md holds the collections of issue 26 so); ``--merge`` rewrites a
table from row files alone.

CPU-heavy (minutes per dozen robots): one validation at a time, ``--workers`` worker processes each.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from redham.scenarios.robot_files import load_robot_file

REPO = Path(__file__).resolve().parents[1]
ENGINES = ("dart", "drake", "mujoco", "pybullet")
OPT_INS = ("--repair-inertia", "--mimic-independent", "--lenient-xml", "--drop-equality")


@dataclass(frozen=True)
class Format:
    suffix: str
    command: tuple[str, ...]          # the redham command that validates one file of this format


FORMATS = {"urdf": Format(".urdf", ("validate",)), "mjcf": Format(".xml", ("validate",)),
           "sdf": Format(".sdf", ("validate",))}


def _pybullet_data() -> Path | None:
    try:
        import pybullet_data
    except ImportError:
        return None
    return Path(pybullet_data.getDataPath())


def _drake_share() -> Path | None:
    try:
        import pydrake
    except ImportError:
        return None
    return Path(pydrake.__file__).parent / "share" / "drake"


def _site(*parts: str):
    """A folder of a package installed next to redham (``pip install --no-deps``: robot files, never redham's
    dependencies), found without importing it."""
    import site
    for root in site.getsitepackages():
        folder = Path(root).joinpath(*parts)
        if folder.is_dir():
            return lambda: folder
    return lambda: None


#: (source name, folder finder, format, the sub-folder searched ("" the whole folder),
#: {sub-folder: take every n-th file of that family, 0: none})
SOURCES = [("pybullet_data", _pybullet_data, "urdf", "", {"random_urdfs": 100}),
           ("pybullet_data", _pybullet_data, "mjcf", "mjcf", {}),
           ("drake", _drake_share, "urdf", "", {}),
           ("drake", _drake_share, "sdf", "", {}),
           # pip install --no-deps example-robot-data dm_control gymnasium (issue 26)
           ("example-robot-data", _site("cmeel.prefix", "share", "example-robot-data", "robots"), "urdf", "", {}),
           ("dm_control", _site("dm_control", "suite"), "mjcf", "", {"common": 0}),     # common/: includes
           ("gymnasium", _site("gymnasium", "envs", "mujoco", "assets"), "mjcf", "", {})]


@dataclass(frozen=True)
class Robot:
    source: str
    root: Path
    path: Path
    format: str

    @property
    def name(self) -> str:
        return str(self.path.relative_to(self.root))


def corpus(all_random: bool = False) -> list[Robot]:
    robots = []
    for source, find, fmt, under, thinned in SOURCES:
        root = find()
        if root is None:
            continue
        files = sorted((root / under).rglob(f"*{FORMATS[fmt].suffix}"))
        for family, every in thinned.items():
            fam = [f for f in files if f.relative_to(root).parts[0] == family]
            keep = set() if every == 0 else set(fam if all_random else fam[::every])     # 0: none of them
            files = [f for f in files if f not in fam or f in keep]
        robots += [Robot(source, root, f, fmt) for f in files]
    return robots


# --------------------------------------------------------------------------- which bases

#: file-name words of manipulators and pendula, validated on a fixed base as well (their vendors weld them)
ARM_WORDS = ("kuka", "iiwa", "xarm", "panda", "pendulum", "acrobot", "twojointrobot", "cartpole")


def bases_for(robot: Robot, free: dict) -> list[str]:
    """``free`` (the default), plus ``fixed`` for arms that have a joint (a single body welded to the world
    has nothing to move); only ``fixed`` when the free base was refused because the root is massless
    (PyBullet's reading of a massless root: welded); only ``free`` when the file itself was refused
    (another base reads the same file).  ``free`` is the row of the free-base validation."""
    refusal = free.get("line") if free["status"] == "refused" else None
    if refusal and "zero mass" in refusal and ("is the root" in refusal or "a free base cannot be massless" in refusal):
        return ["fixed"]
    if refusal and "have no joint" in refusal and "--base fixed" in refusal:
        return ["fixed"]                  # several jointless roots (MJCF, SDF): their engine's examples weld them
    if refusal is None and "free" not in free.get("joint_types", []):
        return ["free"]                   # the file's own joints hold the robot: --base does not apply
    if refusal and not any(o in refusal for o in OPT_INS):
        return ["free"]
    jointed = refusal is not None or set(free.get("joint_types", [])) - {"free"}
    arm = any(w in robot.name.lower().replace("_", "") for w in ARM_WORDS)
    return ["free", "fixed"] if arm and jointed else ["free"]


# --------------------------------------------------------------------------- refusals

#: (pattern of the refusal's line, class, what the row says)
REFUSALS = [
    (r"not a list of numbers|needs \d+ finite numbers", "legitimate", "malformed number list (URDF numbers are "
     "space-separated; commas, extra values or unexpanded xacro substitutions are not URDF)"),
    (r"not well-formed XML", "legitimate", "not well-formed XML"),
    (r"no <link> elements", "legitimate", "no links (not a rigid-body robot: e.g. a deformable)"),
    (r"nothing moves: the root link .* every joint is fixed", "legitimate", "a static object: every joint is "
     "fixed, nothing to validate"),
    (r"violates the triangle inequality .*no rounding", "legitimate", "physically impossible inertia "
     "(triangle inequality violated beyond rounding)"),
    (r"<mimic> couples it to .*: fix the file|<mimic> couplings form a cycle", "legitimate", "a broken "
     "<mimic> (of a missing or fixed joint, of itself, or in a cycle)"),
    (r"has mass 0 but a non-zero inertia", "legitimate", "a massless link with an inertia (not a physical "
     "body)"),
    (r"a free base cannot be massless", "legitimate", "a massless root on a free base (PyBullet welds it: run "
                                                       "--base fixed)"),
    (r"has zero mass: the reference cannot represent a massless moving body", "limitation", "a massless moving "
     "body: the reference needs a positive mass per moving body"),
    (r"has zero mass and is the root", "legitimate", "a massless root on a free base (PyBullet welds it: run "
     "with --base fixed)"),
    (r"no first-joint symmetry|reference-full failed|timed out", "limitation", "a reference did not finish"),
    # MJCF is MuJoCo's format: a file the installed MuJoCo's compiler rejects is not valid MJCF for it
    (r"MuJoCo \S+ does not compile it: .*global coordinates no longer supported", "legitimate", "global "
     "coordinates (`<compiler coordinate=\"global\">`), removed from MJCF in MuJoCo 2.3.3: invalid for the "
     "installed MuJoCo (loading and saving it once in MuJoCo <= 2.3.3 converts it)"),
    (r"MuJoCo \S+ does not compile it: .*'[^']*' not found", "legitimate", "a reference to an element the file "
     "does not define (a material, a joint of a tendon): a broken file in any MuJoCo version"),
    (r"MuJoCo \S+ does not compile it: .*plane size\(3\) must be positive", "legitimate", "a plane geom whose "
     "third size (its grid spacing) is 0, e.g. no `size` given: the installed MuJoCo requires it positive"),
    (r"MuJoCo \S+ does not compile it: .*[Uu]nrecognized attribute", "legitimate", "an attribute that is not "
     "in the installed MuJoCo's MJCF schema (dropped from MJCF since the file was written)"),
    (r"MuJoCo \S+ does not compile it: .*(required attribute missing|attribute missing)", "legitimate",
     "an element lacks an attribute the installed MuJoCo's MJCF requires (e.g. `<inertial>` without `pos`)"),
    (r"MuJoCo \S+ does not compile it: .*invalid keyword: 'fixed'; Element 'joint'", "legitimate", "`<joint "
     "type=\"fixed\">`, which MJCF has never had (its joint types are free, ball, slide, hinge; a body without "
     "a joint is welded)"),
    (r"MuJoCo \S+ does not compile it", "legitimate", "MuJoCo's own compiler rejects the file"),
    (r"Drake \S+ does not parse it", "legitimate", "Drake's own SDF parser rejects the file"),
    (r"nothing moves: every link is welded to the world", "legitimate", "a static object: every link is "
     "welded to the world, nothing to validate"),
    (r"equality constraints? |constraint\(s\) \(couplers", "limitation", "equality constraints, couplers or "
     "gearboxes couple or close chains: the reference is an open chain"),
    (r"is a Drake \S+ joint, which redham does not map", "limitation", "a Drake joint type redham does not map"),
    (r"links have no joint .*--base fixed", "legitimate", "several jointless roots cannot share one free base "
     "(validated on a fixed base instead)"),
]


def _degenerate_inertia(line: str) -> bool:
    """A refused inertia whose smallest principal moment is zero to round-off (a point mass or a thin rod),
    not negative: a physical idealisation the reference cannot represent."""
    m = re.search(r"inertia is not positive definite \(eigenvalues \[([^\]]*)\]", line)
    if not m:
        return False
    ev = [float(x) for x in m.group(1).split(",")]
    return min(ev) >= -1e-12 * max(1e-300, max(abs(x) for x in ev))


def classify(line: str) -> tuple[str, str]:
    if _degenerate_inertia(line):
        return "limitation", ("a point mass or thin rod (a zero principal moment of inertia): the reference needs "
                              "a positive definite body inertia")
    if "inertia is not positive definite" in line:
        return "legitimate", "inertia with a negative principal moment (physically impossible)"
    for pattern, kind, what in REFUSALS:
        if re.search(pattern, line):
            return kind, what
    return "unclassified", line


def _opt_in_for(line: str) -> str | None:
    return next((o for o in OPT_INS if o in line and "no rounding" not in line), None)


# --------------------------------------------------------------------------- one validation

def validate(robot: Robot, base: str, duration: float, workers: int, timeout: float, opt_ins: tuple = ()) -> dict:
    """One ``redham validate`` process: the row of the table (verdicts, or the refusal)."""
    with tempfile.TemporaryDirectory(prefix="redham-corpus-") as tmp:
        out = Path(tmp) / "out"
        cmd = [sys.executable, "-m", "redham", *FORMATS[robot.format].command, str(robot.path), "--base", base,
               "--duration", f"{duration:g}", "--workers", str(workers), "--timeout", f"{timeout / 3:g}",
               "--out", str(out), *opt_ins]
        t0 = time.perf_counter()
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                               env={**os.environ, "REDHAM_PROGRESS": "0"})
        except subprocess.TimeoutExpired:
            return {"status": "refused", "line": f"timed out after {timeout:g} s", "wall_s": timeout}
        wall = time.perf_counter() - t0
        row = {"exit": p.returncode, "wall_s": wall, "options": list(opt_ins)}
        if (out / "summary.json").exists():
            s = json.loads((out / "summary.json").read_text())
            red = next((r for r in s["runs"] if r["id"] == "reference-reduced"), {})
            rtf = (red.get("metrics") or {}).get("realtime_factor")
            return {**row, "status": "validated", "dof": s["model"]["dof"],
                    "reduced": red.get("status", "—") + (f" {rtf:.2g}x" if rtf else ""),
                    "joint_types": sorted({j["type"] for j in s["model"]["joints"]}),
                    "verdicts": {e: v["verdict"] for e, v in s.get("verdicts", {}).items()},
                    "lines": {e: v["line"] for e, v in s.get("verdicts", {}).items()},
                    "floor_m": s["reference_floor"]["floor_m"], "motion_m": s["reference_floor"]["motion_m"],
                    "changes": s["import"]["changes"], "kinetic_energy_J": s["initial_state"].get("kinetic_energy_J")}
        err = [ln for ln in p.stderr.splitlines() if ln.startswith("redham: ") and not ln.startswith(
            ("redham: start", "redham: ok", "redham: done", "redham: failed", "redham: initial state",
             "redham:   ", "redham: changed"))]
        line = err[-1][len("redham: "):] if err else (p.stderr.strip().splitlines() or ["no output"])[-1]
        return {**row, "status": "refused", "line": line}


def rows_for(robot: Robot, duration: float, workers: int, timeout: float) -> list[dict]:
    """Every row of one robot: each base it is validated on, retried with a named opt-in where refused."""
    first = validate(robot, "free", duration, workers, timeout)
    rows = []
    for base in bases_for(robot, first):
        row = first if base == "free" else validate(robot, base, duration, workers, timeout)
        opt_ins: tuple = ()
        while row["status"] == "refused" and _opt_in_for(row["line"]) and len(opt_ins) < len(OPT_INS):
            opt_ins += (_opt_in_for(row["line"]),)
            row = {**validate(robot, base, duration, workers, timeout, opt_ins), "refused_first": row["line"]}
        rows.append({"robot": robot.name, "source": robot.source, "format": robot.format, "base": base, **row})
    return rows


# --------------------------------------------------------------------------- the table

def _base_cell(r: dict) -> str:
    """``the file's`` for a free-base row whose model has no free joint: the file's joints hold it to the world."""
    held = r["base"] == "free" and r["status"] == "validated" and "free" not in r["joint_types"]
    return "the file's" if held else r["base"]


def import_notes(rows: list[dict]) -> list[str]:
    """What the MJCF and SDF imports stripped, one line per validated file (read from the file again: the
    import is a parse, not a simulation)."""
    paths = {(r.source, r.name): r.path for r in corpus(all_random=True) if r.format != "urdf"}
    out = []
    for r in rows:
        path = paths.get((r["source"], r["robot"]))
        if path is None or r["status"] != "validated" or r["base"] == "fixed" and any(
                o["robot"] == r["robot"] and o["base"] == "free" and o["status"] == "validated" for o in rows):
            continue
        try:
            notes = load_robot_file(path, base=r["base"]).notes
        except ValueError as e:
            notes = (f"(not re-imported: {e})",)
        out.append(f"* {r['robot']} ({r['format'].upper()}): " + "; ".join(n.replace("|", "/") for n in notes))
    return out


#: The verdicts listed in full under the table (each exits 1).
BAD_VERDICTS = ("fail", "vacuous", "inconclusive")


def _cell(v: str | None) -> str:
    return {"pass": "pass", "fail": "**FAIL**", "vacuous": "**VACUOUS**", "inconclusive": "**INCONCLUSIVE**",
            "unsupported": "unsupported"}.get(v, "—")


def counts(rows: list[dict]) -> dict:
    c = {"validated": 0, "refused legitimately": 0, "refused for a redham limitation": 0, "unclassified": 0,
         "vacuous": 0, "engine verdicts": {}}
    for r in rows:
        if r["status"] == "validated":
            c["validated"] += 1
            c["vacuous"] += any(v == "vacuous" for v in r["verdicts"].values())
            for e, v in r["verdicts"].items():
                c["engine verdicts"].setdefault(v, 0)
                c["engine verdicts"][v] += 1
        else:
            kind = classify(r["line"])[0]
            c[{"legitimate": "refused legitimately", "limitation": "refused for a redham limitation"}.get(
                kind, "unclassified")] += 1
    return c


def _per_source(rows: list[dict], args) -> list[str]:
    """The scope of the run (``--source``, ``--only``) and the counts per source."""
    out = []
    if getattr(args, "source", None) or getattr(args, "only", None):
        out += [f"Rows of this run: sources {args.source or 'all'}" + (f"; only files whose path holds one of "
                f"`{args.only}`" if args.only else "") + ".", ""]
    for source in dict.fromkeys(r["source"] for r in rows):
        c = counts([r for r in rows if r["source"] == source])
        out.append(f"* {source}: {sum(r['source'] == source for r in rows)} rows; validated {c['validated']}, "
                   f"refused legitimately {c['refused legitimately']}, refused for a redham limitation "
                   f"{c['refused for a redham limitation']}, unclassified {c['unclassified']}; vacuous {c['vacuous']}")
    return out + [""]


def markdown(rows: list[dict], args, started: str, wall: float, not_run: list[str] = ()) -> str:
    c = counts(rows)
    ev = ", ".join(f"{k} {v}" for k, v in sorted(c["engine verdicts"].items()))
    head = [
        "# Robot corpus: `redham validate` on the robot files the engines ship",
        "",
        "Written by `benchmarks/robot_corpus.py` (do not edit by hand); "
        f"`--duration {args.duration:g}` s, default excitation (seed 0), "
        f"run {started}; {wall / 60:.0f} min of validations in all.  Sources: every URDF in the installed "
        "`pybullet_data` (its `random_urdfs`, 1000 single-body objects of one generator: every 100th) and every "
        "MJCF in its `mjcf/` (compiled by MuJoCo); every URDF and SDF (parsed by Drake) under `share/drake` of "
        "the pydrake install (this wheel ships examples only, no manipulation models); installed next to redham "
        "with `pip install --no-deps` (never its dependencies), every URDF of `example-robot-data`, every MJCF "
        "of `dm_control`'s suite and of `gymnasium`'s MuJoCo assets.  Each file is "
        "validated on a free base, arms also on a fixed base (a massless root, or several jointless roots, "
        "only on a fixed one); *the file's* base: the file's own joints hold the robot to the world, so "
        "`--base` does not apply.  A file refused for a vendor reality is retried with the opt-in its refusal "
        "names, shown under *options*.",
        "",
        f"**Rows: {len(rows)}. Validated {c['validated']}; refused legitimately {c['refused legitimately']}; "
        f"refused for a named redham limitation {c['refused for a redham limitation']}; unclassified "
        f"{c['unclassified']}. Vacuous validations: {c['vacuous']}.** Engine verdicts over the validated rows: "
        f"{ev}.",
        "",
        *([args.note, ""] if getattr(args, "note", None) else []),
        *_per_source(rows, args),
        "A verdict is `pass` when each fixed-step configuration's dt -> 0 limit (Richardson, from dt, dt/2, dt/4) "
        "agrees with the reference (docs/convergence.md, \"The limit test\"), `inconclusive` when its steps are not "
        "asymptotic on any horizon, `unsupported` when the engine cannot "
        "represent the model (reasons below), `vacuous` when the reference moved less than 10^4 x its floor (docs/design.md "
        "§5.3). *reference-reduced*: its status and realtime factor (`unsupported` where the first joint is no "
        "symmetry, e.g. a hinge across gravity), over a 0.1 s run on a shared machine, the compiled kernels' load "
        "apart (`kernel_load_s`); both references' timings on this corpus are docs/reference-timing.md. "
        "Wall time is the whole `redham validate` process.",
        "",
        "| robot | source | format | base | d.o.f. | joint types | options | " + " | ".join(ENGINES)
        + " | reference-reduced | wall (s) | refusal |",
        "|---|---|---|---|---|---|---|" + "---|" * len(ENGINES) + "---|---|---|",
    ]
    body = []
    for r in rows:
        opts = " ".join(r.get("options") or []) or ""
        if r["status"] == "validated":
            cells = [_cell(r["verdicts"].get(e)) for e in ENGINES]
            body.append(f"| {r['robot']} | {r['source']} | {r['format']} | {_base_cell(r)} | {r['dof']} | "
                        f"{', '.join(r['joint_types'])} | {opts} | " + " | ".join(cells)
                        + f" | {r['reduced']} | {r['wall_s']:.0f} | |")
        else:
            kind, what = classify(r["line"])
            body.append(f"| {r['robot']} | {r['source']} | {r['format']} | {r['base']} | — | — | {opts} | "
                        + " | ".join("—" for _ in ENGINES) + f" | — | {r['wall_s']:.0f} | {kind}: {what} "
                        f"(`{r['line'].replace('|', '/')[:220]}`) |")
    fails = [r for r in rows if r["status"] == "validated" and any(v in BAD_VERDICTS
                                                                    for v in r["verdicts"].values())]
    tail = ["", "## Failed, vacuous or inconclusive verdicts, in full", ""]
    for r in fails:
        for e, v in r["verdicts"].items():
            if v in BAD_VERDICTS:
                tail.append(f"* {r['robot']} ({r['base']}), {e}: {r['lines'][e]}")
    if not fails:
        tail.append("None.")
    tail += ["", "## Unsupported verdicts, with the engine's reason", ""]
    unsupported = [(r, e) for r in rows if r["status"] == "validated" for e, v in r["verdicts"].items()
                   if v == "unsupported"]
    tail += [f"* {r['robot']} ({r['base']}), {e}: {' '.join(r['lines'][e].split())[:300]}" for r, e in unsupported]
    if not unsupported:
        tail.append("None.")
    tail += ["", "## What the MJCF and SDF imports stripped", "",
             "The notes `redham validate` prints and stores (`summary.json` `import.notes`) for each validated "
             "MJCF and SDF file; the reference is a conservative open chain in free space.", ""]
    tail += import_notes(rows) or ["None validated."]
    if not_run:
        tail += ["", f"## Not run ({len(not_run)} files)", "",
                 "Files of the corpus this table has no row for (the run was stopped before them):", ""]
        tail += [f"* {n}" for n in not_run]
    return "\n".join(head + body + tail) + "\n"


def _write(path: Path, text: str, section: str | None) -> None:
    """The table into ``path``: the whole file, or (``section``) only the part between its markers, the rest of
    the file kept (a section is appended where the file has none)."""
    if not section:
        path.write_text(text)
        return
    begin, end = f"<!-- section {section}: written by benchmarks/robot_corpus.py -->", f"<!-- end {section} -->"
    body = "".join(("#" + ln if ln.startswith("#") else ln) + "\n" for ln in text.splitlines())   # one level down
    old = path.read_text() if path.exists() else ""
    block = f"{begin}\n{body}{end}\n"
    if begin in old and end in old:
        new = old[:old.index(begin)] + block + old[old.index(end) + len(end) + 1:]
    else:
        new = old.rstrip("\n") + "\n\n" + block
    path.write_text(new)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=0.1, help="simulated seconds per validation (default 0.1)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes of each validation (default 2)")
    ap.add_argument("--timeout", type=float, default=900.0,
                    help="seconds one validation may take (default 900); each of its runs gets a third of it")
    ap.add_argument("--only", help="validate only robots whose path contains one of these texts (a comma list)")
    ap.add_argument("--source", help="validate only the robots of these sources (a comma list, e.g. dm_control)")
    ap.add_argument("--all-random", action="store_true", help="all 1000 random_urdfs, not every 100th")
    ap.add_argument("--out", default=str(REPO / "docs" / "robots.md"), help="the table (default docs/robots.md)")
    ap.add_argument("--rows", help="also write the rows as JSON here")
    ap.add_argument("--note", help="a paragraph written under the table's heading")
    ap.add_argument("--section", metavar="NAME",
                    help="write the table as the section NAME of --out (between its markers), keeping the rest")
    ap.add_argument("--update", action="store_true",
                    help="read --rows first and redo only the robots --only selects, keeping the other rows")
    ap.add_argument("--part", metavar="K/N", help="only the K-th of N contiguous parts of the corpus (to run "
                                                   "parts side by side; --merge joins their rows)")
    ap.add_argument("--range", metavar="A:B", help="only the robots A to B-1 of the corpus order")
    ap.add_argument("--merge", nargs="+", metavar="ROWS.json",
                    help="write the table from these rows files alone (a later file's rows of a robot win)")
    args = ap.parse_args(argv)
    everything = [r for r in corpus(args.all_random) if not args.source or r.source in args.source.split(",")]
    order = {(r.source, r.name): i for i, r in enumerate(everything)}     # two sources may share a file name

    def key(row: dict) -> tuple[str, str]:
        return row["source"], row["robot"]

    if args.merge:
        by_robot: dict[tuple[str, str], list[dict]] = {}
        for f in args.merge:                  # a later file's rows of a robot replace an earlier file's
            fresh: dict[tuple[str, str], list[dict]] = {}
            for r in json.loads(Path(f).read_text()):
                fresh.setdefault(key(r), []).append(r)
            by_robot.update(fresh)
        robots = {(r.source, r.name): r for r in everything}
        for k, rs in by_robot.items():        # the rows of the bases the rule gives (it may have changed since)
            free = next((r for r in rs if r["base"] == "free"), None)
            if free is not None and k in robots:
                by_robot[k] = [r for r in rs if r["base"] in bases_for(robots[k], free)]
        rows = sorted((r for rs in by_robot.values() for r in rs), key=lambda r: order.get(key(r), -1))
        wall = sum(r["wall_s"] for r in rows)
        have = {key(r) for r in rows}
        merged = (f"from {len(args.merge)} row files (parts run side by side), merged "
                  f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
        _write(Path(args.out), markdown(rows, args, merged, wall, [f"{r.source}: {r.name}" for r in everything
                                                                    if (r.source, r.name) not in have]),
               args.section)
        if args.rows:
            Path(args.rows).write_text(json.dumps(rows, indent=1))
        print(json.dumps(counts(rows)))
        return 0
    robots = [r for r in everything if not args.only or any(o in r.name for o in args.only.split(","))]
    if args.part:
        k, n = (int(x) for x in args.part.split("/"))
        size = -(-len(robots) // n)
        robots = robots[(k - 1) * size:k * size]
    if args.range:
        a, b = (int(x) for x in args.range.split(":"))
        robots = robots[a:b]
    started, t0 = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), time.perf_counter()
    kept: list[dict] = json.loads(Path(args.rows).read_text()) if args.update else []
    redo = {(r.source, r.name) for r in robots}
    kept = [r for r in kept if (r["source"], r["robot"]) not in redo]
    done: list[dict] = []
    rows: list[dict] = []
    for k, robot in enumerate(robots, 1):
        new = rows_for(robot, args.duration, args.workers, args.timeout)
        done += new
        rows = sorted(kept + done, key=lambda r: order.get(key(r), -1))      # stable: free before fixed
        for r in new:
            print(f"[{k}/{len(robots)}] {r['robot']} ({r['base']}): {r['status']} "
                  f"{r.get('verdicts') or r.get('line')} {r['wall_s']:.0f} s", flush=True)
        _write(Path(args.out), markdown(rows, args, started, time.perf_counter() - t0), args.section)
        if args.rows:
            Path(args.rows).write_text(json.dumps(rows, indent=1))
    print(json.dumps(counts(rows)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
