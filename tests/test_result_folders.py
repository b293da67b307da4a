"""Result folders: nothing lost, nothing silently changed (issue 27, docs/design.md §6 "Ownership").

Every case runs the command line (``redham.harness.cli.main``) and checks its exit status, that it
said one line with no traceback, and, where data could be lost, that a user's folder hashes the same
before and after (:func:`tree`: every entry, hidden ones included, symbolic links not followed).
Engine-free where the rule allows it: the folders come from reference-only runs whose tasks run in
this process (:func:`serial`, the worker pool is not what is tested here), so the module stays cheap.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from redham.harness import execute, results, sweep, validate
from redham.harness.cli import main
from redham.harness.parallel import TaskFailure
from redham.harness.sweep_plan import SweepInputError

REPO = Path(__file__).resolve().parents[1]
URDF = REPO / "tests" / "data" / "merged_root.urdf"
RUN = ["run", "free-body", "--engines", "reference-full", "--duration", "0.1"]
# the names docs/design.md §6 gives (spelled out, so that this module also runs against code without them)
MANIFEST, LOCK, STAGING = ".redham-manifest.json", ".redham-lock", ".redham-staging-"
PAGE_MARKER = b'<meta name="generator" content="redham">'


def tree(d: Path) -> dict:
    """Every entry under ``d`` (``d`` itself a link or not): its kind and, for a file, its SHA-256."""
    out = {}
    for p in [d, *sorted(d.rglob("*"))] if d.is_dir() and not d.is_symlink() else [d]:
        st = os.lstat(p)
        key = str(p.relative_to(d.parent))
        if stat.S_ISLNK(st.st_mode):
            out[key] = "link -> " + os.readlink(p)
        elif stat.S_ISREG(st.st_mode):
            out[key] = hashlib.sha256(p.read_bytes()).hexdigest()
        else:
            out[key] = stat.S_IFMT(st.st_mode)
    return out


def serial_tasks(tasks, workers=2, timeout=600.0, on_done=None, labels=None, progress=True, fail=()):
    """:func:`redham.harness.parallel.run_tasks` in this process, one task after another; the tasks whose
    labels are in ``fail`` end as a timeout would."""
    res = []
    for k, (fn, args) in enumerate(tasks):
        r = TaskFailure("timed out after 1 s") if labels and labels[k] in fail else fn(*args)
        res.append(r)
        if on_done:
            on_done(k, r)
    return res


@pytest.fixture
def serial(monkeypatch):
    monkeypatch.setattr(execute, "run_tasks", serial_tasks)
    monkeypatch.setattr(validate, "run_tasks", serial_tasks)
    return monkeypatch


def cli(capsys, *args) -> tuple[int, str]:
    """Exit status and stderr of ``redham ARGS``, in this process."""
    capsys.readouterr()
    rc = main([str(a) for a in args])
    return rc, capsys.readouterr().err


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> Path:
    """A result folder of ``redham run`` (reference-only)."""
    out = tmp_path_factory.mktemp("made") / "res"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(execute, "run_tasks", serial_tasks)
        assert main([*RUN, "--out", str(out)]) == 1          # 1: the reference alone judges nothing
    return out


@pytest.fixture
def old(made, tmp_path) -> Path:
    """A copy of :func:`made` with a user's file in it."""
    d = tmp_path / "res"
    shutil.copytree(made, d)
    (d / "mine.txt").write_text("the user's notes")
    return d


def no_staging(d: Path) -> None:
    assert not list(d.glob(STAGING + "*")), "a staging folder was left behind"


# --------------------------------------------------------------------------- --force and ownership

@pytest.mark.crosscheck
def test_force_keeps_a_users_folder_named_report_html(tmp_path):
    """The project's pre-stop check: --force with a user's folder named report.html and a user's file."""
    d = tmp_path / "DIR"
    (d / "report.html").mkdir(parents=True)
    (d / "report.html" / "notes.txt").write_text("thesis")
    (d / "mine.txt").write_text("mine")
    before = tree(d)
    p = subprocess.run([sys.executable, "-m", "redham", "run", "free-body", "--engines", "mujoco", "--duration",
                        "0.1", "--out", str(d), "--force"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 2, p.stderr
    assert "report.html there is a folder" in one_line(p.stderr)
    assert tree(d) == before


@pytest.mark.parametrize("case", ["own-summary", "robot-named-report", "report-links-to-a-folder", "edited-summary"])
def test_force_never_removes_a_file_redham_did_not_write(capsys, tmp_path, made, case):
    d = tmp_path / "res"
    args = RUN
    if case == "edited-summary":                     # redham's file, changed by its user since
        shutil.copytree(made, d)
        (d / "summary.json").write_text((d / "summary.json").read_text().replace("free-body", "my edit"))
        want = "summary.json there was changed since redham wrote it"
    else:
        d.mkdir()
        if case == "own-summary":
            (d / "summary.json").write_text('{"mine": true}')
            want = "summary.json there is not redham's"
        elif case == "robot-named-report":
            shutil.copy(URDF, d / "report.html")
            args = ["validate", d / "report.html", "--engines", "reference-full"]
            want = "report.html there is not redham's"
        else:
            (tmp_path / "thesis").mkdir()
            (tmp_path / "thesis" / "thesis.tex").write_text("chapter 1")
            (d / "report.html").symlink_to(tmp_path / "thesis", target_is_directory=True)
            want = "report.html there is a symbolic link"
    before = tree(tmp_path)
    rc, err = cli(capsys, *args, "--out", d, "--force")
    assert rc == 2 and want in one_line(err)
    assert tree(tmp_path) == before


def test_force_replaces_redhams_files_only(capsys, serial, old):
    """The user's file stays; redham's old page is removed, one its user edited is kept (and said)."""
    assert cli(capsys, "compare", old, old)[0] == 0                 # a diff.html redham wrote, recorded
    assert cli(capsys, "report", old, "-o", old / "again.html")[0] == 0
    (old / "again.html").write_text((old / "again.html").read_text() + "<!-- my note -->")
    mine, edited, summary = (old / "mine.txt").read_bytes(), (old / "again.html").read_bytes(), \
        (old / "summary.json").read_bytes()
    rc, err = cli(capsys, *RUN, "--duration", "0.2", "--out", old, "--force")
    assert rc == 1, err                   # the reference alone judges nothing
    assert "kept " + str(old / "again.html") in err and "changed since redham wrote it" in err
    assert (old / "mine.txt").read_bytes() == mine and (old / "again.html").read_bytes() == edited
    assert not (old / "diff.html").exists()
    assert (old / "summary.json").read_bytes() != summary
    m = json.loads((old / MANIFEST).read_text())
    assert m["kind"] == "run" and m["pending"] == {}
    assert set(m["files"]) == {p.name for p in old.iterdir()} - {"mine.txt", "again.html", MANIFEST}
    no_staging(old)


# --------------------------------------------------------------------------- failed and interrupted commands

def _crash(*a, **k):
    raise RuntimeError("a bug in the report")


def _interrupt(*a, **k):
    raise KeyboardInterrupt


@pytest.mark.parametrize("where", ["old", "new"])
@pytest.mark.parametrize("failure", ["crash", "reference-timeout", "interrupt-before-any-run"])
def test_a_failed_command_leaves_the_folder_as_it_was(capsys, serial, old, tmp_path, failure, where):
    """The new results are discarded: an old folder hashes the same, a new one is not left behind."""
    d = old if where == "old" else tmp_path / "new" / "res"
    before = tree(tmp_path)
    args = [*RUN, "--duration", "0.2", "--out", d, "--force"]
    if failure == "crash":                          # after the runs: the report's rendering fails
        serial.setattr(execute, "render_report", _crash)
        with pytest.raises(RuntimeError, match="a bug in the report"):
            cli(capsys, *args)
    elif failure == "reference-timeout":
        serial.setattr(execute, "run_tasks", lambda *a, **k: serial_tasks(*a, **k, fail=("reference-full",)))
        rc, err = cli(capsys, *args)
        assert rc == 1 and "reference-full failed (timed out after 1 s)" in one_line(err)
    else:
        serial.setattr(execute, "_references", _interrupt)
        rc, err = cli(capsys, *args)
        assert rc == 130 and one_line(err) == ("redham: interrupted (SIGINT); no run had finished, so no result "
                                               "was written")
    assert tree(tmp_path) == before
    if where == "new":
        assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("command", ["run", pytest.param("validate", marks=pytest.mark.crosscheck)])
def test_an_interrupted_command_keeps_what_finished_with_its_report(capsys, serial, tmp_path, command):
    """Ctrl-C after the references: run and validate alike swap in ``complete: false`` with report.html."""
    puts = []
    put = execute.ResultFolder.put
    at = 2 if command == "run" else 3               # run: its two references; validate: and an engine run

    def put_then_interrupt(self, run):
        puts.append(run.id)
        if len(puts) == at:
            raise KeyboardInterrupt
        put(self, run)

    serial.setattr(execute.ResultFolder, "put", put_then_interrupt)
    d = tmp_path / "res"
    args = ([*RUN[:3], "reference-full,reference-reduced", *RUN[4:]] if command == "run" else
            ["validate", URDF, "--engines", "mujoco", "--integrator", "rk4", "--dt", "0.002", "--duration", "0.1"])
    rc, err = cli(capsys, *args, "--out", d)
    assert rc == 130
    assert err.strip().splitlines()[-1] == (f"redham: interrupted (SIGINT); {d} keeps the runs that finished and "
                                            f"lists the missing ones (complete: false)")
    s = json.loads((d / "summary.json").read_text())
    assert s["complete"] is False and [r["id"] for r in s["runs"]] == puts[:at - 1] and s["missing_runs"]
    assert (d / "report.html").is_file() and "INCOMPLETE" in (d / "report.html").read_text()
    assert set(json.loads((d / MANIFEST).read_text())["files"]) >= {"summary.json", "report.html"}
    no_staging(d)


def test_a_second_writer_is_refused(capsys, old):
    """While a command holds the folder's lock, run --force and report are refused in one line."""
    before = tree(old)
    fd = os.open(old / LOCK, os.O_RDWR | os.O_CREAT)
    os.write(fd, b"4242")
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        for args in ([*RUN, "--out", old, "--force"], ["report", old]):
            rc, err = cli(capsys, *args)
            assert rc == 2 and "is being written by another redham command (pid 4242)" in one_line(err)
    finally:
        os.close(fd)
    (old / LOCK).unlink()
    assert tree(old) == before


# --------------------------------------------------------------------------- report -o and compare -o

def _target(case: str, tmp_path: Path, made: Path) -> Path:
    if case == "summary.json":
        return made / "summary.json"
    p = tmp_path / "target"
    if case == "fifo":
        os.mkfifo(p)
    elif case == "device":                       # a stand-in for /dev/null: the same major, minor (1, 3)
        if os.geteuid() != 0:
            pytest.skip("making a device node needs root")
        os.mknod(p, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    elif case == "users-file":
        p.write_text("<html>my page</html>")
    elif case == "robot":
        shutil.copy(URDF, p)
    else:
        (tmp_path / "somewhere").mkdir()
        p.symlink_to(tmp_path / "somewhere", target_is_directory=True)
    return p


@pytest.mark.parametrize("command", ["report", "compare"])
@pytest.mark.parametrize("case", ["summary.json", "fifo", "device", "users-file", "robot", "link-to-a-folder"])
def test_output_replaces_only_a_page_redham_wrote(capsys, tmp_path, made, command, case):
    target = _target(case, tmp_path, made)
    before = tree(made), tree(tmp_path)
    rc, err = cli(capsys, command, *([made] if command == "report" else [made, made]), "-o", target)
    assert rc == 2 and "redham replaces only a page it wrote" in one_line(err)
    assert (tree(made), tree(tmp_path)) == before


def test_output_replaces_a_page_redham_wrote(capsys, tmp_path, made):
    target = tmp_path / "page.html"
    for _ in range(2):
        assert cli(capsys, "report", made, "-o", target)[0] == 0
    assert PAGE_MARKER in target.read_bytes()


@pytest.mark.parametrize("command", ["report", "compare"])
def test_a_refused_output_leaves_no_folders(capsys, tmp_path, command):
    (tmp_path / "empty").mkdir()
    rc, err = cli(capsys, command, *[tmp_path / "empty"] * (1 if command == "report" else 2),
                  "-o", tmp_path / "new" / "sub" / "x.html")
    assert rc == 2 and "not a result folder" in one_line(err)
    assert not (tmp_path / "new").exists()


# --------------------------------------------------------------------------- sweeps

SWEEP = """
name = "t"
scenarios = ["free-body"]
engines = ["mujoco"]
integrators = {mujoco = ["rk4"]}
durations = [0.1]
"""


def test_run_refuses_a_sweep_folder(capsys, tmp_path):
    d = tmp_path / "sw"
    (d / "runs").mkdir(parents=True)
    (d / MANIFEST).write_text(json.dumps({"redham_manifest": 1, "kind": "sweep", "files": {}}))
    before = tree(tmp_path)
    rc, err = cli(capsys, *RUN, "--out", d, "--force")
    assert rc == 2 and "is a folder of redham sweep" in one_line(err)
    assert tree(tmp_path) == before


@pytest.mark.crosscheck
def test_sweep_refuses_a_folder_of_run(capsys, tmp_path, old):
    (tmp_path / "s.toml").write_text(SWEEP)
    before = tree(old)
    rc, err = cli(capsys, "sweep", tmp_path / "s.toml", "--out", old)
    assert rc == 2 and "holds a result of redham run, not a sweep" in one_line(err)
    assert tree(old) == before


@pytest.mark.crosscheck
def test_a_sweep_that_stores_no_run_leaves_no_folder(capsys, tmp_path, monkeypatch):
    """An unreachable scheduler (its 20 s connection timeout stood in for by the executor's refusal)."""
    def unreachable(*a, **k):
        raise SweepInputError("cannot reach the dask scheduler at tcp://127.0.0.1:1: Timed out")

    monkeypatch.setattr(sweep, "dask_executor", unreachable)
    (tmp_path / "s.toml").write_text(SWEEP)
    rc, err = cli(capsys, "sweep", tmp_path / "s.toml", "--scheduler", "tcp://127.0.0.1:1", "--out",
                  tmp_path / "new" / "sw")
    assert rc == 2 and "cannot reach the dask scheduler" in one_line(err)
    assert not (tmp_path / "new").exists()


# --------------------------------------------------------------------------- a full disk

@pytest.fixture
def tmpfs(tmp_path):
    """A small tmpfs (root, with mount rights); unmounted after the test."""
    def mount(size: str) -> Path:
        d = tmp_path / f"tmpfs-{size}"
        d.mkdir()
        if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(d)],
                                               capture_output=True).returncode:
            pytest.skip("cannot mount a tmpfs here")
        mounted.append(d)
        return d
    mounted: list[Path] = []
    yield mount
    for d in mounted:
        subprocess.run(["umount", str(d)], check=True)


@pytest.mark.parametrize("size,old", [("300k", False), ("7m", True)], ids=["new-in-300k", "old-in-7m"])
def test_a_full_disk_leaves_the_folder_as_it_was(capsys, serial, tmpfs, made, size, old):
    """On a full file system: one line, no traceback, the old folder intact, never complete without report.

    300 KB holds no report's plotly.js, 4.8 MB; 7 MB holds one result folder but not a second beside it."""
    disk = tmpfs(size)
    d = disk / "res"
    if old:
        shutil.copytree(made, d)
    before = tree(disk)
    rc, err = cli(capsys, *RUN, "--duration", "0.2", "--out", d, "--force")
    assert rc == 2 and "cannot write the results (No space left on device); " + (
        "the folder is as it was before the command" if old else "nothing was left there") in one_line(err)
    assert tree(disk) == before


# --------------------------------------------------------------------------- the work per run

def test_each_run_is_written_once(capsys, serial, tmp_path):
    """summary.json is written once, at the end, not after every run (issue 25: quadratic in the runs)."""
    writes = []
    write_json = results.write_json
    serial.setattr(results, "write_json", lambda path, obj: (writes.append(Path(path).name), write_json(path, obj)))
    assert cli(capsys, *RUN[:3], "reference-full,reference-reduced", *RUN[4:], "--out", tmp_path / "res")[0] == 1
    assert writes.count("summary.json") == 1
