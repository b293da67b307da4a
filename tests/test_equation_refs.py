"""Every citation of the papers names its paper (docs/design.md: "paper 001 (5.29)", "paper 002 (2.7)").

The two papers number their equations independently and the numbers collide (paper 001 (2.8) is
Hamilton's equations in coordinates, paper 002 (2.8) the Chaplygin assumption), so a bare
equation number is ambiguous.  This test scans the tracked ``.py`` and ``.md`` files of the
project (README.md and the folders in ``SCANNED``; new files not yet added count too) and fails on

* an equation number in parentheses, ``(N.M)`` (also ``(N.M with ...``, ``(N.M-N.M)``), and an
  unparenthesised ``eq. N.M`` / ``equation N.M`` for the papers' sections N = 2..6,
* a theorem, lemma, corollary, proposition, remark, definition, table or figure number,

unless ``001`` or ``002`` occurs in the ``WINDOW`` characters before it (line breaks count, so a
citation may wrap: ``paper 001`` ending one line and the number opening the next).
Write ``001 (5.29)``, ``paper 002 (2.7)``, ``001 Thm 5.4``, ``002 Theorem 3``, ``001 Table 2``;
in a range or a list each number needs its own prefix unless it stays inside the window
(``002 (6.41)-(6.44)`` passes; in a longer list repeat the prefix).

Not checked: section signs (the docs cite their own sections, ``docs/design.md §2.7``; a paper
section is still written ``001 §6``); a parenthesis right after a name (a call such as
``sqrt(5.25)``); a parenthesised number followed by a comma and another number (a tuple such as
``(2.5, 3.0)``); ``N.M`` followed by another digit, point or exponent (``(3.2.7``, ``(2.5e-3)``).
``EXCEPTIONS`` lists the remaining matches that are not references to the papers, by file and
by the exact text at the match; an exception that no longer matches anything fails too.

Standard library only (runs with ``--noconftest``).
"""
from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCANNED = ("reduction", "engines", "scenarios", "harness", "reports", "tests", "benchmarks", "docs", "redham")
TOP_LEVEL = ("README.md",)
SKIP_DIRS = {".venv", ".git", "__pycache__", ".pytest_cache", "results", "node_modules"}
SUFFIXES = (".py", ".md")

#: How far before a reference the paper (001 or 002) may stand.
WINDOW = 12
PAPER = re.compile(r"00[12]")

REFERENCE_PATTERNS = {
    # "(N.M)", "(N.M with ...", "(N.M-N.M)": an equation number opening a parenthesis,
    # not a call argument, not a tuple, not a longer number or a version.
    "equation": re.compile(r"(?<![\w.])\([1-9]\.[1-9]\d?(?![\d.eE])(?!\s*,\s*[-+]?\d)"),
    # "eq. N.M", "equation N.M", "eqs. N.M": the papers' equations are numbered in sections 2..6.
    "equation (word)": re.compile(r"\b(?:[Ee]qs?\.?|[Ee]quations?)\s*[2-6]\.[1-9]"),
    "theorem": re.compile(r"\b(?:Theorems?|Thms?\.?|Lemmas?|Corollar(?:y|ies)|Cor\.|Propositions?|Props?\.?"
                          r"|Remarks?|Definitions?)\s*[1-9]"),
    "table or figure": re.compile(r"\b(?:Tables?|Figs?\.|Figures?)\s*[1-9]"),
}


def unbreak(sample: str) -> str:
    """A "|" breaks the numbers this file writes on purpose (so that it passes its own scan)."""
    return sample.replace("|", "")


#: Matches that are not references to the papers: {file: [(exact text at the match, why)]}.
EXCEPTIONS: dict[str, list[tuple[str, str]]] = {
    "scenarios/free_body.py": [(unbreak("(4|.5 deg"), "an angle, 4.5 degrees")],
    "tests/test_report.py": [(unbreak('(1|.25)", "(-4)")]'), "a joint's rendered coordinate, 1.25 rad")],
}


def project_files() -> list[Path]:
    """The .py and .md files under SCANNED and TOP_LEVEL that git tracks or would add (not ignored);
    a directory walk outside a git checkout."""
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z", "--cached", "--others", "--exclude-standard",
                              "--", *SCANNED, *TOP_LEVEL],
                             capture_output=True, text=True, check=True).stdout
        names = [n for n in out.split("\0") if n]
    except (OSError, subprocess.CalledProcessError):
        names = []
    if not names:
        for top in TOP_LEVEL:
            if (ROOT / top).is_file():
                names.append(top)
        for folder in SCANNED:
            for dirpath, dirnames, filenames in os.walk(ROOT / folder):
                dirnames[:] = [d for d in dirnames if d not in SKIP_DIRS]
                names += [os.path.relpath(os.path.join(dirpath, f), ROOT) for f in filenames]
    parts = lambda n: set(Path(n).parts)                                          # noqa: E731
    return sorted(ROOT / n for n in names
                  if n.endswith(SUFFIXES) and not parts(n) & SKIP_DIRS and (ROOT / n).is_file())


def unattributed(text: str, allowed: tuple[str, ...] = ()) -> list[tuple[int, str, str]]:
    """(line, kind, text) of every reference in ``text`` with no 001/002 in the WINDOW characters before it.

    ``allowed``: exact texts at a match that are exempt (see EXCEPTIONS).
    """
    found = []
    for kind, rx in REFERENCE_PATTERNS.items():
        for m in rx.finditer(text):
            if PAPER.search(text[max(0, m.start() - WINDOW):m.start()]):
                continue
            if any(text.startswith(a, m.start()) for a in allowed):
                continue
            line = text.count("\n", 0, m.start()) + 1
            found.append((line, kind, text[m.start():m.start() + 40].split("\n")[0]))
    return sorted(found)


def test_scan_covers_the_project():
    names = {p.relative_to(ROOT).as_posix() for p in project_files()}
    assert "tests/test_equation_refs.py" in names
    assert "README.md" in names
    assert any(n.startswith("reduction/") for n in names) and any(n.startswith("docs/") for n in names)
    assert not any(".venv/" in n or n.startswith(".git/") for n in names)


def test_every_paper_reference_names_its_paper():
    problems = []
    for path in project_files():
        rel = path.relative_to(ROOT).as_posix()
        text = path.read_text(encoding="utf-8")
        allowed = tuple(a for a, _ in EXCEPTIONS.get(rel, ()))
        problems += [f"{rel}:{line}: {kind} reference {snippet!r} without 001/002 before it"
                     for line, kind, snippet in unattributed(text, allowed)]
    assert not problems, ("cite the paper, e.g. '001 (5.29)', 'paper 002 (2.7)', '002 Thm 3' "
                          "(tests/test_equation_refs.py):\n" + "\n".join(problems))


def test_exceptions_are_still_needed():
    stale = []
    for rel, entries in EXCEPTIONS.items():
        path = ROOT / rel
        text = path.read_text(encoding="utf-8") if path.is_file() else ""
        hits = {m.start() for rx in REFERENCE_PATTERNS.values() for m in rx.finditer(text)}
        stale += [f"{rel}: {a!r}" for a, _ in entries if not any(text.startswith(a, s) for s in hits)]
    assert not stale, "exceptions that match nothing any more:\n" + "\n".join(stale)


@pytest.mark.parametrize("text", [
    "see (5|.29)",
    "(5|.29)",
    "eq. (2|.7)",
    "the reduced equations (2|.7) of the first reduction",
    "integrate (2|.11), reconstruct",
    "xi = -A^ q^' (5|.32 with G the base group)",
    "the AP2 conditions (5|.42-5.46)",
    "002 (4.22), (4.24), (4|.27)",
    "001\n\n\n\n\n\n\n\n\n\n\n\n(3|.22)",
    "equation 5|.29",
    "eqs. 5|.35",
    "by Theorem |5.4",
    "Thm |3 gives",
    "Lemma |5.3",
    "Prop. |5.6",
    "Prop |5.6",
    "Corollary |3.2",
    "Remark |8",
    "recomputes Table |2",
    "Fig. |2",
])
def test_unattributed_references_are_caught(text):
    assert unattributed(unbreak(text)), unbreak(text)


@pytest.mark.parametrize("text", [
    "see 001 (5.29)",
    "paper 002 (2.7)",
    "Hamilton's equations (paper 001 (2.8))",
    "002 (6.41)-(6.44)",
    "002 (6.41)–(6.44)",
    "002 (4.26)/(6.45)",
    "002 (4.22), (4.24)",
    "(002 (3.15); o_i an offset)",
    "after 002 (2.9)",
    "paper 001\n  (4.25)",
    "001 Thm 5.4, 002 Theorem 3, 001 Lemma 5.2, 001 Prop. 5.6, 002 Remark 8, 001 Table 2, 001 Fig. 2",
    "np.sqrt(5.25)",
    "gravity=(0.3, -1.0, -9.81)",
    "(2.5, 3.0)",
    "(2.0 * dt, 1.0)",
    "PyBullet (3.2.7, measured)",
    "(2.5e-10)",
    "Barfoot, State Estimation, eq. 7.86",
    "docs/design.md §2.7",
])
def test_attributed_references_and_plain_numbers_pass(text):
    assert not unattributed(text), unattributed(text)


def test_a_file_citing_a_bare_equation_fails(tmp_path):
    f = tmp_path / "module.py"
    f.write_text(unbreak('"""The connection, see (5|.29)."""\n'), encoding="utf-8")
    assert unattributed(f.read_text(encoding="utf-8")) == [(1, "equation", unbreak('(5|.29)."""'))]
