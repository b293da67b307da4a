"""Result folders redham owns: a manifest of what it wrote, a lock while it writes, new results staged.

The rules (docs/design.md §6, "Ownership"):

- A folder of ``redham run``, ``validate`` or ``sweep`` holds ``.redham-manifest.json``: its ``kind``
  and every file redham wrote there with its SHA-256.  A file is redham's when the manifest lists it
  with the hash it has now, and it is a regular file (never a symbolic link, a folder, a device or a
  FIFO).  ``--force`` replaces or removes those files and nothing else; a listed file whose hash no
  longer matches was changed by its user and is kept (said in one line).  Any other file in the way
  of a result (a user's ``summary.json``, a folder named ``report.html``, the robot file) refuses the
  command before any work, with or without ``--force``.
- ``run`` and ``validate`` write into a staging folder inside the result folder
  (``DIR/.redham-staging-*``, so on the same file system as its files, even when DIR is a mount
  point), and move the new files in when the command ends: complete, or interrupted (Ctrl-C,
  SIGTERM: ``complete: false`` and its report).  A command that fails (an error, a failed reference,
  a full disk) discards the staging folder and leaves the old results as they were.  The swap moves
  file by file (a user's files stay where they are), with the manifest naming the incoming files
  as ``pending`` first, so a kill -9 in the middle still leaves every file recognisably redham's.
- While a command writes a folder it holds an advisory lock (``fcntl.flock`` on ``DIR/.redham-lock``):
  exclusive for ``run``, ``validate``, ``report`` and ``compare``, shared for ``sweep`` (several sweep
  clients may add runs to one folder).  A second writer is refused in one line.
- ``report -o`` and ``compare -o`` replace only a regular file that carries redham's page marker
  (:data:`PAGE_MARKER`, in every page redham writes): never a folder, a symbolic link, a device, a
  FIFO, a result folder's data or an input.  The folders they make for a new path are removed again
  if the command fails.
"""
from __future__ import annotations

import errno
import fcntl
import json
import os
import shutil
import signal
import stat
import sys
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from redham.scenarios.provenance import sha256

from .inputs import BadInput, usable_path
from .results import atomic_write

MANIFEST = ".redham-manifest.json"
LOCK = ".redham-lock"
STAGING_PREFIX = ".redham-staging-"
DATA_FILES = ("summary.json", "trajectories.parquet", "timeseries.parquet")
#: the files a run or validate folder gets besides the asset (whose name the caller adds)
RESULT_FILES = (*DATA_FILES, "report.html")
#: carried in the <head> of every page redham writes (reports/page.py): what ``-o`` may replace
PAGE_MARKER = b'<meta name="generator" content="redham">'
_MARKER_BYTES = 4096          # the marker is in the head, well inside the first 4 KB of a page
_CANNOT_WRITE = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS)


@dataclass
class Manifest:
    """``.redham-manifest.json``: the folder's kind (run, validate or sweep) and the files redham wrote,
    name -> SHA-256; ``pending``: the files of a swap under way (redham's too, until the swap ends)."""

    kind: str
    files: dict[str, str] = field(default_factory=dict)
    pending: dict[str, str] = field(default_factory=dict)

    def write(self, folder: Path) -> None:
        atomic_write(Path(folder) / MANIFEST, lambda tmp: Path(tmp).write_text(json.dumps(
            {"redham_manifest": 1, "kind": self.kind, "files": self.files, "pending": self.pending}, indent=1)))


def read_manifest(folder) -> Manifest | None:
    """The folder's manifest, or None when it has none (or one redham cannot read: then nothing there is
    known to be redham's)."""
    p = Path(folder) / MANIFEST
    try:
        if not stat.S_ISREG(os.lstat(p).st_mode):
            return None
        d = json.loads(p.read_text())
        m = Manifest(d["kind"], dict(d["files"]), dict(d.get("pending", {})))
    except (OSError, ValueError, KeyError, TypeError):
        return None
    # names of files in the folder itself, never a path leading out of it
    ok = lambda x: isinstance(x, dict) and all(isinstance(k, str) and isinstance(v, str) and k not in ("", ".", "..")
                                               and os.path.basename(k) == k for k, v in x.items())
    return m if ok(m.files) and ok(m.pending) and isinstance(m.kind, str) else None


def _kind_of(st: os.stat_result) -> str | None:
    """What a path is, when it is not a regular file (None for a regular file)."""
    if stat.S_ISREG(st.st_mode):
        return None
    if stat.S_ISLNK(st.st_mode):
        return "a symbolic link"
    if stat.S_ISDIR(st.st_mode):
        return "a folder"
    return "a FIFO" if stat.S_ISFIFO(st.st_mode) else "a device or socket"


def not_redhams(path: Path, manifest: Manifest | None) -> str | None:
    """Why the existing ``path`` is not a file redham wrote into its folder (None: it is, unchanged)."""
    what = _kind_of(os.lstat(path))
    if what:
        return f"is {what}"
    name = path.name
    if manifest is None or (name not in manifest.files and name not in manifest.pending):
        return "is not redham's (no manifest of the folder lists it)"
    return None if sha256(path) in (manifest.files.get(name), manifest.pending.get(name)) else \
        "was changed since redham wrote it"


def _page(path: Path) -> str | None:
    """Why the existing ``path`` may not be replaced by a page (None: a regular file redham's page marker)."""
    what = _kind_of(os.lstat(path))
    if what:
        return f"is {what}"
    with open(path, "rb") as f:
        head = f.read(_MARKER_BYTES)
    return None if PAGE_MARKER in head else "is not a page redham wrote"


# --------------------------------------------------------------------------- locks and new folders

@contextmanager
def _parents(folder: Path, what: str):
    """Make ``folder`` and its missing parents; remove those made again (if empty) when the block raises."""
    missing, made = [], []
    p = Path(folder)
    while not os.path.lexists(p):
        missing.append(p)
        p = p.parent
    for d in reversed(missing):
        try:
            d.mkdir()
            made.insert(0, d)
        except FileExistsError:         # another command made it meanwhile: not ours to remove
            continue
        except OSError as e:
            for m in made:
                m.rmdir()
            raise BadInput(f"{what} {folder} cannot be written: {e.strerror}") from None
    try:
        yield made
    except BaseException:
        for d in made:                 # deepest first
            try:
                d.rmdir()
            except OSError:
                break
        raise


def _writable_dir(folder: Path, what: str) -> None:
    """BadInput unless ``folder``, or the nearest of its parents that exists, is a folder redham can write."""
    p = Path(folder)
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    if not p.is_dir():
        raise BadInput(f"{what} {folder}: {p} is an existing file, not a folder")
    if not os.access(p, os.W_OK | os.X_OK):
        raise BadInput(f"{what} {folder} cannot be written: permission denied on {p}")


_held: set[str] = set()       # the folders this process holds the lock of


@contextmanager
def locked(folder: Path, shared: bool = False, what: str = "--out"):
    """Hold the advisory lock of ``folder`` (exclusive, or ``shared`` for sweeps); BadInput when another
    redham command holds it.  The lock file is removed on release when no one else holds it.  A folder
    this process already holds (a sweep rendering its report) is not locked again."""
    key = os.path.realpath(folder)
    if key in _held:
        yield
        return
    path = Path(folder) / LOCK
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)
        except OSError as e:
            raise BadInput(f"{what} {folder} cannot be written: {e.strerror}") from None
        try:
            fcntl.flock(fd, (fcntl.LOCK_SH if shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise BadInput(f"{what} {folder} is being written by another redham command (pid {holder}); wait for "
                           f"it to end or choose another {what}") from None
        try:                            # the file we locked is still the one at the path (not unlinked meanwhile)
            same = os.fstat(fd).st_ino == os.lstat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.pwrite(fd, str(os.getpid()).encode(), 0)
    _held.add(key)
    try:
        yield
    finally:
        _held.discard(key)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            os.unlink(path)             # before the unlock: a waiting opener then sees another inode and retries
        except OSError:                 # a sweep client still holds it, or it is gone: leave it
            pass
        os.close(fd)


@contextmanager
def signals_held():
    """SIGINT and SIGTERM wait while the block runs (a swap is not cut in half), then arrive."""
    held = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


# --------------------------------------------------------------------------- run and validate folders

def _check_replace(out: Path, force: bool, names: tuple[str, ...]) -> Manifest | None:
    """Refuse, before any work, a folder whose files would be lost; returns its manifest."""
    m = read_manifest(out)
    if m is not None and m.kind == "sweep":
        raise BadInput(f"--out {out} is a folder of redham sweep; run and validate write their own folders, "
                       f"choose another --out")
    for name in names:
        p = out / name
        if os.path.lexists(p):
            why = not_redhams(p, m)
            if why:
                raise BadInput(f"--out {out}: {name} there {why}; redham keeps it, so move it away or choose "
                               f"another --out")
    held = [n for n in names if os.path.lexists(out / n)] + [n for n in (m.files if m else {}) if n not in names
                                                             and os.path.lexists(out / n)]
    if held and not force:
        raise BadInput(f"--out {out} already holds a result ({', '.join(held)}); pass --force to replace "
                       f"redham's files in it, or choose another --out")
    return m


def _staged_files(stage: Path) -> dict[str, str]:
    return {p.name: sha256(p) for p in sorted(stage.iterdir()) if p.is_file() and not p.is_symlink()}


def _swap(out: Path, stage: Path, old: Manifest | None, kind: str) -> None:
    """Move the staged files into ``out`` over redham's old ones, remove redham's other old files
    (unchanged ones only), and record the new manifest."""
    new = _staged_files(stage)
    for name, digest in new.items():    # what appeared in the way since the start (a user's file) is kept
        p = out / name
        if not os.path.lexists(p) or (not _kind_of(os.lstat(p)) and sha256(p) == digest):
            continue
        why = not_redhams(p, old)
        if why:
            keep = out / f"redham-new-results-{time.strftime('%Y%m%dT%H%M%S')}"
            os.rename(stage, keep)
            raise BadInput(f"--out {out}: {name} there {why} (it appeared while the command ran); the new "
                           f"results are in {keep}")
    files = dict(old.files) if old else {}
    Manifest(kind, files, new).write(out)          # first: a kill -9 during the moves leaves all of them redham's
    kept = []
    with signals_held():
        for name in sorted(new, key=lambda n: (n == "summary.json", n == "report.html")):   # the data first
            os.replace(stage / name, out / name)
        for name in files:
            p = out / name
            if name in new or not os.path.lexists(p):
                continue
            why = not_redhams(p, old)
            if why:
                kept.append((name, why))
            else:
                p.unlink()
        Manifest(kind, new).write(out)
        shutil.rmtree(stage, ignore_errors=True)
    for name, why in kept:
        print(f"redham: note: kept {out / name}, an old result file: it {why}", file=sys.stderr)


@contextmanager
def new_results(out, force: bool, kind: str, names: tuple[str, ...] = RESULT_FILES,
                render: Callable[[Path], object] | None = None):
    """The staging folder a ``run`` or ``validate`` writes into, swapped into ``out`` when the block ends.

    Checked before any work: ``out`` is (or can be made as) a folder redham can write, no other
    command holds it, and none of ``names`` there is a file that is not redham's; a folder holding
    redham's results needs ``force``.  On a KeyboardInterrupt the staged results (if any run finished)
    get their report (``render``) and are swapped in, and the interrupt carries ``result_folder``; on
    any other exception the staging folder is discarded (a full disk: BadInput, one line).  The
    folders this made are removed again when nothing was swapped into them.
    """
    out = Path(out)
    existed = os.path.lexists(out)
    if existed and not out.is_dir():
        raise BadInput(f"--out {out} is an existing file, not a folder")
    _writable_dir(out, "--out")
    try:
        with _parents(out, "--out"), locked(out):
            old = _check_replace(out, force, names)
            for p in out.glob(STAGING_PREFIX + "*"):         # of a command killed before its swap
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p, ignore_errors=True)
            stage = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=out))
            try:
                try:
                    yield stage
                except KeyboardInterrupt as e:
                    with signals_held():
                        if (stage / "summary.json").is_file():
                            if render is not None and not (stage / "report.html").exists():
                                render(stage)
                            _swap(out, stage, old, kind)
                            e.result_folder = str(out)
                    raise
                _swap(out, stage, old, kind)
            finally:
                shutil.rmtree(stage, ignore_errors=True)
    except OSError as e:
        if e.errno in _CANNOT_WRITE:
            raise BadInput(f"--out {out}: cannot write the results ({e.strerror}); " +
                           ("the folder is as it was before the command" if existed else "nothing was left there")) \
                from None
        raise


# --------------------------------------------------------------------------- sweep folders

@contextmanager
def sweep_folder(out):
    """A sweep's folder, shared-locked while the block runs: refused when it holds another kind of result
    or files in the way; made with a ``sweep`` manifest, and removed again if the block raises before it
    stored a run (an unreachable scheduler leaves no empty folder)."""
    out = Path(out)
    if os.path.lexists(out) and not out.is_dir():
        raise BadInput(f"--out {out} is an existing file, not a folder")
    _writable_dir(out, "--out")
    with _parents(out, "--out") as made, locked(out, shared=True):
        m = read_manifest(out)
        if m is not None and m.kind != "sweep":
            raise BadInput(f"--out {out} holds a result of redham {m.kind}, not a sweep; choose "
                           f"another --out")
        if m is None:
            for name in (*RESULT_FILES, "runs"):
                if os.path.lexists(out / name):
                    raise BadInput(f"--out {out}: {name} there is not redham's (no manifest of a sweep lists it); "
                                   f"choose another --out")
            Manifest("sweep").write(out)
        try:
            yield out
        except BaseException as e:
            if (out / "runs").exists():
                if isinstance(e, KeyboardInterrupt):
                    e.result_folder = str(out)           # its runs/ keeps what finished; the next sweep resumes
            elif made:
                (out / MANIFEST).unlink(missing_ok=True)
            raise


# --------------------------------------------------------------------------- pages (-o)

def check_page(path, what: str = "-o") -> Path:
    """Before any work: ``path`` is a file a page may be written to (absent, or a regular file holding a
    page redham wrote), in a folder that exists or can be made, and can be written."""
    p = usable_path(path, what)             # a name over the system's limit, a symlink loop: one line
    if os.path.lexists(p):
        why = _page(p)
        if why:
            raise BadInput(f"{what} {p} {why}; redham replaces only a page it wrote, give another file name")
    _writable_dir(p.parent, what)
    return p


def result_path(folder) -> Path:
    """The folder a staging folder's results are swapped into (any other folder: itself), e.g. for the
    name a report shows."""
    p = Path(folder)
    return p.parent if p.name.startswith(STAGING_PREFIX) else p


def check_asset(path: Path) -> Path:
    """A file a page loads (plotly.js), rewritten when missing or different: BadInput when something other
    than a regular file holds its name (a copy of a public library is never a user's data)."""
    what = _kind_of(os.lstat(path)) if os.path.lexists(path) else None
    if what:
        raise BadInput(f"{path} is {what}; redham writes the page's copy of plotly.js there, so move it away")
    return path


def write_page(path, text_of: Callable[[Path], str], assets: tuple[str, ...] = ()) -> Path:
    """Write the page ``text_of(folder)`` (which may write ``assets`` beside it) to ``path`` after
    :func:`check_page`; in a folder with a manifest under its lock, recording the page and its assets.
    Folders made for it are removed again if writing fails (a full disk: BadInput)."""
    p = check_page(path)
    try:
        with _parents(p.parent, "-o"):
            m = read_manifest(p.parent)
            if m is None:
                text = text_of(p.parent)
                atomic_write(p, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
                return p
            with locked(p.parent, what="-o"):
                check_page(p)          # under the lock, as it is now
                text = text_of(p.parent)
                atomic_write(p, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
                m = read_manifest(p.parent) or m
                for name in (p.name, *assets):
                    if (p.parent / name).is_file():
                        m.files[name] = sha256(p.parent / name)
                m.write(p.parent)
    except OSError as e:
        if e.errno in _CANNOT_WRITE and result_path(p.parent) == p.parent:   # a staging folder's: new_results says it
            raise BadInput(f"-o {p}: cannot write it ({e.strerror}); nothing was written") from None
        raise
    return p
