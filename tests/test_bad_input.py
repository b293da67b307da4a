"""Hostile and careless input: every case exits as docs/design.md says, in one line, before any work.

Each case is a command line; the contract is exit status 2, exactly one line on stderr naming
the input and the rule, no traceback, and no result folder left behind.  The interrupt and
orphan tests (crosscheck: they run engines) check that a stopped run keeps what finished, says
what is missing, and leaves no process behind.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from redham.harness.cli import main

REPO = Path(__file__).resolve().parents[1]
URDF = str(REPO / "tests" / "data" / "merged_root.urdf")
BAD = 2

#: (id, arguments with OUT for the output folder, a phrase the one line must hold)
CASES = [
    ("duration-nan", ["run", "free-body", "--duration", "nan"], "--duration must be finite"),
    ("duration-inf", ["run", "free-body", "--duration", "inf"], "--duration must be finite"),
    ("duration-huge", ["run", "free-body", "--engines", "reference-full", "--duration", "1e9"],
     "at most 1000000 samples"),
    ("duration-negative", ["run", "free-body", "--duration", "-1"], "--duration must be positive"),
    ("duration-not-whole-steps", ["run", "free-body", "--engines", "mujoco", "--integrator", "rk4",
                                  "--duration", "0.5005"], "not a whole number of steps of 0.001 s"),
    ("dt-not-dividing", ["run", "free-body", "--dt", "0.003"], "does not divide the 0.01 s sample interval"),
    ("dt-zero", ["run", "free-body", "--dt", "0"], "--dt must be positive"),
    ("dt-negative", ["run", "free-body", "--dt", "-1"], "--dt must be positive"),
    ("dt-nan", ["run", "free-body", "--dt", "nan"], "--dt must be finite"),
    ("dt-tiny", ["run", "free-body", "--dt", "1e-300"], "--dt must be in [1e-06, 0.01]"),
    ("dt-half-not-dividing", ["validate", URDF, "--dt", "0.004"], "validate also runs fixed-step integrators at "
     "dt/2 and dt/4 = 0.002, 0.001 s) does not divide the 0.01 s sample interval; the step and its half and quarter "
     "must divide it (use e.g. 0.0025 s)"),
    ("validate-at-rest-nothing-moves", ["validate", URDF, "--at-rest"], "nothing moves: the initial state is at "
     "rest (kinetic energy 0) in zero gravity"),
    ("validate-seed-negative", ["validate", URDF, "--seed", "-1"], "--seed must be a whole number >= 0"),
    ("validate-seed-with-a-state", ["validate", URDF, "--seed", "3", "--joint-rates", "1"],
     "--seed draws the default excitation, which a given state (--joint-rates) replaces"),
    ("validate-at-rest-with-a-state", ["validate", URDF, "--at-rest", "--joint-rates", "1"],
     "--at-rest starts from rest; it cannot be combined with --joint-rates"),
    ("validate-dt-zero", ["validate", URDF, "--dt", "0"], "--dt must be positive"),
    ("workers-zero", ["run", "free-body", "--workers", "0"], "--workers must be a whole number"),
    ("workers-negative", ["run", "free-body", "--workers", "-1"], "--workers must be a whole number"),
    ("engines-duplicate", ["run", "free-body", "--engines", "mujoco,mujoco"], "more than once"),
    ("engines-duplicate-case", ["run", "free-body", "--engines", "mujoco,MUJOCO"], "more than once"),
    ("engines-empty", ["run", "free-body", "--engines", ","], "names no engine"),
    ("engines-unknown", ["run", "free-body", "--engines", "bullet"], "unknown engine 'bullet'"),
    ("integrator-unknown", ["run", "free-body", "--integrator", "mujoco=rk9"], "has no integrator 'rk9'"),
    ("integrator-mixed", ["run", "free-body", "--integrator", "rk4,drake=rk3"], "mixes NAME and ENGINE=NAME"),
    ("scenario-unknown", ["run", "free-bod"], "unknown scenario"),
    ("control-dt-uncontrolled", ["run", "free-body", "--control-dt", "0.01"], "controlled scenarios only"),
    ("control-dt-not-multiple", ["run", "rover-tracking", "--control-dt", "0.0015"], "not a whole number of steps"),
    ("out-is-a-file", ["run", "free-body", "--engines", "reference-full", "--out", "FILE"],
     "is an existing file, not a folder"),
    ("out-unwritable", ["run", "free-body", "--engines", "reference-full", "--out", "/proc/x"], "cannot be written"),
    ("joint-positions-nan", ["validate", URDF, "--joint-positions", "nan"], "--joint-positions: value 1 is nan"),
    ("joint-positions-inf", ["validate", URDF, "--joint-positions", "inf"], "--joint-positions: value 1 is inf"),
    ("joint-rates-nan", ["validate", URDF, "--joint-rates", "nan"], "--joint-rates: value 1 is nan"),
    ("joint-rates-huge", ["validate", URDF, "--joint-rates", "1e200"], "at most 10000 in size"),
    ("base-twist-nan", ["validate", URDF, "--base-twist", "nan", "0", "0", "0", "0", "0"], "--base-twist"),
    ("gravity-nan", ["validate", URDF, "--gravity", "0", "nan", "0"], "--gravity: value 2 is nan"),
    ("gravity-huge", ["validate", URDF, "--gravity", "0", "0", "1e9"], "--gravity: value 3"),
    ("validate-duration-nan", ["validate", URDF, "--duration", "nan"], "--duration must be finite"),
    ("validate-duration-huge", ["validate", URDF, "--engines", "reference-full", "--duration", "1e9"],
     "at most 1000000 samples"),
    ("urdf-missing", ["validate", "/nonexistent/robot.urdf"], "robot.urdf"),
    ("urdf-is-a-folder", ["validate", str(REPO / "tests")], "tests"),
    ("report-not-a-result", ["report", str(REPO / "tests")], "summary.json"),
    ("report-output-is-a-folder", ["report", "RESULT", "-o", str(REPO / "tests")], "is a folder"),
    ("compare-not-a-result", ["compare", str(REPO / "tests"), str(REPO / "tests")], "summary.json"),
    ("compare-output-is-a-folder", ["compare", "RESULT", "RESULT", "-o", str(REPO / "tests")], "is a folder"),
    ("compare-rtol-nan", ["compare", "RESULT", "RESULT", "--rtol", "nan"], "--rtol must be"),
    # paths that are not regular files are refused before anything opens them, saying what they are
    ("robot-fifo", ["validate", "FIFO"], "is a FIFO (named pipe), not a regular file"),
    ("robot-device", ["validate", "/dev/zero"], "/dev/zero is a character device, not a regular file"),
    ("robot-symlink-loop", ["validate", "LOOP"], "is a loop of symbolic links"),
    ("robot-long-name", ["validate", "LONG.urdf"], "a component of 305 bytes; at most 255"),
    ("robot-under-a-file", ["validate", "FILE/robot.urdf"], "is under a path component that is a file"),
    ("report-long-name", ["report", "LONG"], "a component of 300 bytes"),
    ("report-output-long-name", ["report", "RESULT", "-o", "LONG.html"], "a component of 305 bytes"),
    ("compare-long-name", ["compare", "RESULT", "LONG"], "a component of 300 bytes"),
    ("run-out-long-name", ["run", "free-body", "--engines", "reference-full", "--out", "LONG"],
     "a component of 300 bytes"),
    ("validate-out-long-name", ["validate", URDF, "--engines", "reference-full", "--out", "LONG"],
     "a component of 300 bytes"),
    ("sweep-fifo", ["sweep", "FIFO"], "sweep file TMP/fifo.urdf is a FIFO"),
    ("sweep-long-name", ["sweep", "LONG.toml"], "a component of 305 bytes"),
    # a rest pose a float64 product of lengths cannot hold: refused at import, before any work
    ("robot-far-away", ["validate", "FAR"], "far.urdf (URDF): body 'b': its COM frame is at (1e+308 0 0) m; a "
     "rest pose must be finite and within 1e+06 m of the world origin"),
    # opt-ins are named as the options the user typed, not the parameters behind them
    ("opt-in-names-the-option", ["validate", "MJCF", "--lenient-xml", "--mimic-independent"],
     "robot.xml (MJCF): --mimic-independent, --lenient-xml apply to URDF files only"),
]


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    """A small valid result folder (the references only: no engine) for report/compare cases."""
    out = tmp_path_factory.mktemp("res") / "r"
    r = subprocess.run([sys.executable, "-m", "redham", "run", "free-body", "--engines", "reference-full",
                        "--duration", "0.05", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 1 and "nothing was judged" in r.stdout, r.stderr     # the references alone judge nothing
    return out


#: a URDF whose second link's COM is 1e308 m away: every number parses, the first squared length overflows
FAR_URDF = ('<robot name="r"><link name="a"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" '
            'ixz="0" iyz="0"/></inertial></link><link name="b"><inertial><origin xyz="1e308 0 0"/><mass value="1"/>'
            '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link><joint name="j" '
            'type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint></robot>')

#: cases whose rule is about an engine's configuration: planning them asks the engine (crosscheck)
NEEDS_ENGINE = {"duration-not-whole-steps", "dt-not-dividing", "dt-half-not-dividing", "integrator-unknown",
                "control-dt-not-multiple"}


@pytest.mark.parametrize("case", [pytest.param(c, marks=pytest.mark.crosscheck) if c[0] in NEEDS_ENGINE else c
                                  for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_refused_in_one_line(case, tmp_path, result, capsys, monkeypatch):
    """In process, through the command line's own entry point: an exception escaping ``main`` (a
    traceback for the user) fails the test as surely as in a subprocess."""
    _, args, phrase = case
    monkeypatch.chdir(tmp_path)
    (tmp_path / "FILE").write_text("")
    os.mkfifo(tmp_path / "fifo.urdf")
    (tmp_path / "loop").symlink_to(tmp_path / "loop")
    (tmp_path / "far.urdf").write_text(FAR_URDF)
    (tmp_path / "robot.xml").write_text("<mujoco><worldbody/></mujoco>")
    paths = {"FILE": "FILE", "FIFO": "fifo.urdf", "LOOP": "loop", "FAR": "far.urdf", "MJCF": "robot.xml",
             "LONG": "a" * 300, "LONG.urdf": "a" * 300 + ".urdf", "LONG.html": "a" * 300 + ".html",
             "LONG.toml": "a" * 300 + ".toml", "FILE/robot.urdf": "FILE/robot.urdf"}
    args = [str(tmp_path / paths[a]) if a in paths else str(result) if a == "RESULT" else a for a in args]
    phrase = phrase.replace("TMP", str(tmp_path))
    out = tmp_path / "out"
    if args[0] in ("run", "validate") and "--out" not in args:
        args += ["--out", str(out)]
    code = main(args)
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == BAD, (code, lines)
    assert len(lines) == 1 and lines[0].startswith("redham: "), lines
    assert phrase in lines[0], lines
    assert not out.exists(), "a refused command left a result folder"


def test_a_refusal_from_the_installed_command_is_one_line(tmp_path):
    """The same contract through ``python -m redham`` (a fresh process: nothing of the test's state)."""
    r = subprocess.run([sys.executable, "-m", "redham", "run", "free-body", "--duration", "nan", "--out",
                        str(tmp_path / "out")], capture_output=True, text=True, timeout=300)
    assert r.returncode == BAD and r.stderr.strip().splitlines() == ["redham: --duration must be finite, got nan"]


def test_a_broken_pipe_is_quiet():
    """``redham list | head -1``: the reader leaves; no traceback."""
    p = subprocess.run(f"{sys.executable} -m redham list | head -1", shell=True, capture_output=True, text=True,
                       timeout=300)
    assert p.stdout.startswith("scenarios:") and "Traceback" not in p.stderr, p.stderr


# --------------------------------------------------------------------------- interrupted runs

def _tagged(tag: str) -> list[int]:
    """PIDs of live processes whose environment carries ``tag`` (the run and every worker it spawned)."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if tag.encode() in (d / "environ").read_bytes() and (d / "stat").read_text().split()[2] != "Z":
                    pids.append(int(d.name))
            except OSError:
                continue
    return pids


def _start(tmp_path, tag: str):
    env = {**os.environ, "REDHAM_TEST_TAG": tag}
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "redham", "run", "spacecraft6dof", "--engines", "all",
                          "--out", str(out)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    # the references have run (in workers) and written their tables into the staging folder; the engines'
    # workers are busy
    while not (list(out.glob(".redham-staging-*/.parts/*")) and len(_tagged(tag)) >= 3) \
            and time.monotonic() - t0 < 300:
        time.sleep(0.2)
    return p, out


@pytest.mark.crosscheck
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_run_keeps_what_finished_and_says_what_is_missing(tmp_path, sig):
    tag = f"redham-test-{uuid.uuid4()}"
    p, out = _start(tmp_path, tag)
    seen = len(_tagged(tag))
    assert seen >= 3, f"expected the run and its workers, saw {seen} processes"
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == (130 if sig == signal.SIGINT else 143), err
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("redham: interrupted")
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] is False and s["missing_runs"], s["missing_runs"]
    assert {r["id"] for r in s["runs"]}.isdisjoint(s["missing_runs"])
    assert (out / "report.html").exists()
    time.sleep(1.0)
    left = _tagged(tag)
    print(f"{sig.name}: {seen} processes of the run before the signal, {len(left)} after; "
          f"{len(s['runs'])} runs kept, {len(s['missing_runs'])} missing")
    assert left == [], "processes of the interrupted run are still alive"


@pytest.mark.crosscheck
def test_workers_die_with_a_killed_parent(tmp_path):
    """SIGKILL of the run leaves no worker running (the kernel's parent-death signal, and a watchdog)."""
    tag = f"redham-test-{uuid.uuid4()}"
    p, _ = _start(tmp_path, tag)
    before = _tagged(tag)
    assert len(before) >= 3, before
    p.kill()
    p.wait(timeout=60)
    t0 = time.monotonic()
    while _tagged(tag) and time.monotonic() - t0 < 10:
        time.sleep(0.2)
    print(f"SIGKILL: {len(before)} processes of the run before, {len(_tagged(tag))} after "
          f"{time.monotonic() - t0:.1f} s")
    assert _tagged(tag) == [], f"{len(_tagged(tag))} of {len(before)} processes outlived the killed run"


# --------------------------------------------------------------------------- what engines cannot take

def _chain(n: int, root: str = "revolute", name: str = "b"):
    import numpy as np
    from redham.reduction import joints as J, lie
    from redham.reduction.model import Body, Joint, MultibodyModel
    bodies = [Body(f"{name}{i}", 1.0, np.eye(3) * 0.01, lie.se3_exp(np.array([0, 0, 0.1 * i, 0, 0, 0])))
              for i in range(n)]
    joints = [Joint(f"j{i}", J.joint_type(root if i == 0 else "revolute"), i - 1, i,
                    lie.se3_exp(np.array([0, 0, 0.1 * i, 0, 0, 0]))) for i in range(n)]
    return MultibodyModel(bodies, joints, name="chain")


@pytest.mark.crosscheck
def test_pybullet_takes_names_xml_would_break():
    """Legal URDF names holding &, quotes and angle brackets reach PyBullet escaped, and the state
    round-trips (before, the generated URDF broke and the verdict blamed PyBullet)."""
    import numpy as np
    from redham.engines.base import get_engine
    model = _chain(3, "free", name='a&b"<c>\'')
    sim = get_engine("pybullet").build(model, "euler", 1e-3)
    q = np.linspace(0.1, 0.4, model.D)
    sim.set_state(q, np.zeros(model.D))
    np.testing.assert_allclose(sim.get_state()[0], q, rtol=0, atol=1e-12)    # float64 round trip
    sim.close()


@pytest.mark.crosscheck
def test_pybullet_size_limit_is_unsupported_with_the_reason():
    from redham.engines.base import Unsupported, get_engine
    ad = get_engine("pybullet")
    ad.build(_chain(121), "euler", 1e-3).close()             # at the limit: runs
    with pytest.raises(Unsupported, match="122 joint position coordinates in one multibody"):
        ad.build(_chain(122), "euler", 1e-3)


# --------------------------------------------------------------------------- robot files

INERTIAL = '<inertial><mass value="{m}"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>'


def _urdf(mass="1", name="a"):
    return (f'<robot name="r"><link name="{name}">{INERTIAL.format(m=mass)}</link><link name="b">'
            f'{INERTIAL.format(m=1)}</link><joint name="j" type="revolute"><parent link="{name}"/>'
            '<child link="b"/><axis xyz="0 0 1"/></joint></robot>')


@pytest.mark.parametrize("text,phrase", [
    (_urdf(mass="1_0"), "<mass value> = '1_0' is not a list of numbers"),
    (_urdf(mass="nan"), "is not a list of numbers"),
    (_urdf(mass="1e400"), "finite"),
    ("<robot", "not well-formed XML"),
    ("<urdf/>", "the root element is <urdf>"),
], ids=["underscore-digits", "nan-mass", "overflowing-mass", "truncated", "wrong-root"])
def test_unusable_robot_files_are_one_line(tmp_path, capsys, text, phrase):
    f = tmp_path / "robot.urdf"
    f.write_text(text)
    assert main(["validate", str(f), "--out", str(tmp_path / "out")]) == BAD
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "robot.urdf" in lines[0] and phrase in lines[0], lines
    assert not (tmp_path / "out").exists()


def test_inline_xml_is_not_a_path(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["validate", _urdf()]) == BAD
    assert "does not exist; give a URDF, MJCF or SDF file" in capsys.readouterr().err


@pytest.mark.parametrize("encoding", ["ISO-8859-1", "UTF-16"])
def test_declared_encodings_are_read(tmp_path, encoding):
    from redham.reduction.urdf import read_urdf
    text = f'<?xml version="1.0" encoding="{encoding}"?>\n' + _urdf(name="bras-é")
    f = tmp_path / "robot.urdf"
    f.write_bytes(text.encode(encoding.lower().replace("iso-8859-1", "latin-1")))
    assert "bras-é" in read_urdf(f).links


def test_a_robot_at_rest_has_no_zero_over_zero():
    """All scales 0 (nothing moves, no potential): the relative drifts are absent, never NaN."""
    import numpy as np
    from redham.harness.metrics import drift_series
    sc = {"energy": 0.0, "linear_momentum": 0.0, "angular_momentum": 0.0}
    with np.errstate(all="raise"):
        assert drift_series(np.zeros(5), np.zeros((5, 6)), sc) == {}


def test_compare_refuses_damaged_metrics(tmp_path, result, capsys):
    import shutil
    bad = tmp_path / "bad"
    shutil.copytree(result, bad)
    s = json.loads((bad / "summary.json").read_text())
    s["runs"][0]["metrics"] = "energy 1e-3"
    (bad / "summary.json").write_text(json.dumps(s))
    assert main(["compare", str(result), str(bad)]) == BAD
    assert "summary.runs[0].metrics is a string, not a table" in capsys.readouterr().err


# --------------------------------------------------------------------------- determinism

TIMING = {"wall_time_s", "harness_time_s", "realtime_factor", "control_wall_time_s", "kernel_load_s"}


def _untimed(x):
    if isinstance(x, dict):
        return {k: _untimed(v) for k, v in x.items() if k not in TIMING and k != "command"}
    if isinstance(x, list):
        return [_untimed(v) for v in x]
    return x


@pytest.mark.crosscheck
def test_identical_inputs_give_identical_files(tmp_path):
    """Runs in plan order whatever order the workers finish in: the same command twice gives the same
    summary.json (timing aside) and byte-identical parquet files."""
    outs = []
    for k in range(2):
        out = tmp_path / f"r{k}"
        assert main(["run", "free-body", "--engines", "pybullet,mujoco,reference-full", "--duration", "0.2",
                     "--workers", "2", "--out", str(out)]) == 0
        outs.append(out)
    a, b = (json.loads((o / "summary.json").read_text()) for o in outs)
    assert [r["id"] for r in a["runs"]] == a["expected_runs"] == ["reference-full", "pybullet-euler-0.001",
                                                                  "mujoco-euler-0.001", "mujoco-implicitfast-0.001",
                                                                  "mujoco-rk4-0.001"]
    assert _untimed(a) == _untimed(b)
    for name in ("trajectories.parquet", "timeseries.parquet"):
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name


@pytest.mark.crosscheck
def test_the_last_sample_is_at_the_true_final_time(tmp_path):
    """A duration that is a whole number of steps but not of samples (0.505 s at dt 1e-3, samples every
    0.01 s): the engine's last sample and the reference's are both at 0.505 s, so MuJoCo RK4 agrees to
    its own accuracy (2.4e-12 m at 0.5 s, issue 15), not to the 1e-4 m of a sample at the wrong time."""
    out = tmp_path / "out"
    assert main(["run", "free-body", "--engines", "reference-full,mujoco", "--integrator", "rk4",
                 "--duration", "0.505", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    run = next(r for r in s["runs"] if r["engine"] == "mujoco")
    import pandas as pd
    t = pd.read_parquet(out / "trajectories.parquet").groupby("run")["t"].max()
    assert t.to_dict() == {"reference-full": 0.505, "mujoco-rk4-0.001": 0.505}
    assert run["metrics"]["com_error_max_m"] < 1e-9, run["metrics"]["com_error_max_m"]


def test_the_report_of_an_incomplete_folder_says_so(tmp_path):
    from redham.reports.html import render_report
    s = {"scenario": "free-body", "complete": False, "expected_runs": ["reference-full", "mujoco-rk4-0.001"],
         "missing_runs": ["mujoco-rk4-0.001"],
         "runs": [{"id": "reference-full", "engine": "reference-full", "status": "ok", "within_budget": None,
                   "integrator": "dop853", "dt": None, "metrics": {}, "reason": None, "budget": None}]}
    (tmp_path / "summary.json").write_text(json.dumps(s))
    text = render_report(tmp_path).read_text()
    assert "INCOMPLETE: 1 planned run(s) have no result (the run was interrupted or crashed): mujoco-rk4-0.001" in text
    s["complete"], s["missing_runs"] = True, []
    (tmp_path / "summary.json").write_text(json.dumps(s))
    assert "INCOMPLETE" not in render_report(tmp_path).read_text()


@pytest.mark.crosscheck
def test_an_interrupt_before_any_result_leaves_no_folder(tmp_path):
    """Ctrl-C while the references run: nothing finished, so no result folder is left behind."""
    tag = f"redham-test-{uuid.uuid4()}"
    env = {**os.environ, "REDHAM_TEST_TAG": tag}
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "redham", "run", "kuka-free", "--engines", "all", "--out", str(out)],
                         env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    while len(_tagged(tag)) < 3 and time.monotonic() - t0 < 300:     # the run and its reference workers
        time.sleep(0.2)
    assert not (out / "summary.json").exists()
    p.send_signal(signal.SIGINT)
    p.communicate(timeout=120)
    assert p.returncode == 130 and not out.exists()
    time.sleep(1.0)
    assert _tagged(tag) == []


# --------------------------------------------------------------------------- issue 27: sweeps, folders, plugins, API

def _one_line_refusal(capsys, code, phrase):
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == BAD, (code, lines)
    assert len(lines) == 1 and lines[0].startswith("redham: ") and "Traceback" not in lines[0], lines
    assert phrase in lines[0], lines


_SWEEP = 'scenarios = ["free-body"]\nengines = ["reference-full"]\n'


@pytest.mark.parametrize("text, phrase", [
    # 1000 seeds x 100 durations, each instance with its two references: counted, never expanded
    (_SWEEP + f"seeds = {list(range(1000))}\ndurations = {[round(0.01 * k, 2) for k in range(1, 101)]}\n",
     "the sweep plans 2e+05 runs (1e+05 scenario instances"),
    ('name = "a\\nb"\n' + _SWEEP, "`name` must be a non-empty string without '/', newlines or control characters"),
    (_SWEEP + "seeds = [1]\nperturbation = 1e300\n", "`perturbation` must be in [0, 10000], got 1e+300"),
    (_SWEEP + "seeds = [1]\nperturbation = 9000\n", "seed 1's initial"),      # 9000 N(0, 1) leaves the 1e4 bound
    ('engines = ["reference-full"]\n[[urdf]]\npath = "fifo.urdf"\n', "urdf #1 (fifo.urdf): robot file"),
    ('engines = ["reference-full"]\n[[urdf]]\npath = "fifo.urdf"\nname = "x\\ty"\n', "urdf #1 (fifo.urdf)"),
], ids=["10^5-instances", "newline-in-name", "perturbation-1e300", "perturbation-leaves-the-bound", "fifo-robot",
        "fifo-before-name"])
def test_sweeps_refuse_before_any_work(tmp_path, capsys, text, phrase):
    os.mkfifo(tmp_path / "fifo.urdf")
    (tmp_path / "s.toml").write_text(text)
    t0 = time.monotonic()
    _one_line_refusal(capsys, main(["sweep", str(tmp_path / "s.toml"), "--out", str(tmp_path / "out")]), phrase)
    assert time.monotonic() - t0 < 30 and not (tmp_path / "out").exists()


def _damaged(result, tmp_path, edit):
    bad = tmp_path / "bad"
    import shutil
    shutil.copytree(result, bad)
    s = json.loads((bad / "summary.json").read_text())
    text = edit(s)
    (bad / "summary.json").write_text(text if isinstance(text, str) else json.dumps(s))
    return bad


@pytest.mark.parametrize("edit, phrase", [
    (lambda s: '{"runs": [], "model": ' + "[" * 100000 + "]" * 100000 + "}", "nests deeper than 32 levels"),
    (lambda s: s.update(model="a robot"), "summary.model is a string, not a table"),
    (lambda s: s.update(scales=[1.0, 2.0]), "summary.scales is a list, not a table"),
    (lambda s: s.update(verdicts={"mujoco": "pass"}), "summary.verdicts['mujoco'] is a string, not a table"),
    (lambda s: s["runs"][0].update(status=["ok"]), "summary.runs[0].status is a list, not a string"),
    (lambda s: s["runs"][0].update(metrics="energy 1e-3"), "summary.runs[0].metrics is a string, not a table"),
], ids=["deep", "model-string", "scales-list", "verdict-string", "status-list", "metrics-string"])
@pytest.mark.parametrize("command", ["report", "compare"])
def test_a_hand_edited_summary_is_refused_in_one_line(tmp_path, result, capsys, edit, phrase, command):
    bad = _damaged(result, tmp_path, edit)
    args = ["report", str(bad)] if command == "report" else ["compare", str(result), str(bad)]
    _one_line_refusal(capsys, main(args + ["-o", str(tmp_path / "x.html")]), phrase)
    assert not (tmp_path / "x.html").exists()


PLUGINS = {
    "exits_0": ("import sys\nsys.exit(0)\n", "plugin module 'exits_0' called sys.exit(0) while it was imported"),
    "exits_3": ("import sys\nsys.exit(3)\n", "called sys.exit(3)"),
    "os_exits": ("import os\nos._exit(7)\n", "called os._exit(7) while it was imported"),
    "interrupts": ("raise KeyboardInterrupt\n", "raised KeyboardInterrupt while it was imported (no Ctrl-C"),
    "two_lines": ("raise RuntimeError('first\\nsecond')\n", "failed to import: RuntimeError: first (and 1 more line)"),
    "hangs": ("import time\ntime.sleep(1e6)\n", "loading the plugins (REDHAM_PLUGINS) did not finish within 1 s "
              "(--timeout)"),
}


@pytest.mark.parametrize("name", sorted(PLUGINS))
def test_a_plugin_that_misbehaves_at_import_is_refused_in_one_line(tmp_path, capsys, monkeypatch, name):
    """sys.exit(0) made validate exit 0 with no word, os._exit(7) exit 7, a plugin's own KeyboardInterrupt was
    reported as SIGINT, and a plugin that hangs hung every command."""
    from redham.reduction import plugins
    text, phrase = PLUGINS[name]
    (tmp_path / f"{name}.py").write_text(text)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("REDHAM_PLUGINS", name)
    monkeypatch.setattr(plugins, "_loaded", False)
    code = main(["validate", URDF, "--engines", "reference-full", "--timeout", "1", "--out", str(tmp_path / "out")])
    _one_line_refusal(capsys, code, phrase)
    assert not (tmp_path / "out").exists() and os._exit.__module__ == "posix"


def test_a_real_ctrl_c_while_plugins_load_stays_an_interrupt(tmp_path, capsys, monkeypatch):
    from redham.reduction import plugins
    (tmp_path / "slow.py").write_text("import os, signal, time\nos.kill(os.getpid(), signal.SIGINT)\ntime.sleep(5)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("REDHAM_PLUGINS", "slow")
    monkeypatch.setattr(plugins, "_loaded", False)
    assert main(["list"]) == 130
    assert "interrupted (SIGINT)" in capsys.readouterr().err


def test_the_robot_import_is_bounded_by_the_timeout(tmp_path, capsys, monkeypatch):
    """An import that blocks (a FIFO among its files, a slow parser) ends at --timeout with one line."""
    import redham.api
    monkeypatch.setattr(redham.api, "robot_file_scenario", lambda *a, **k: time.sleep(1e6))
    t0 = time.monotonic()
    code = main(["validate", URDF, "--engines", "reference-full", "--timeout", "1", "--out", str(tmp_path / "out")])
    _one_line_refusal(capsys, code, "did not finish within 1 s (--timeout)")
    assert time.monotonic() - t0 < 10


def test_a_usage_error_is_one_line(capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", "free-body", "--bogus"])
    assert e.value.code == BAD
    assert capsys.readouterr().err.strip().splitlines() == [
        "redham: unrecognized arguments: --bogus (see `redham --help`)"]
    with pytest.raises(SystemExit) as e:
        main(["validate"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == BAD and lines == ["redham: the following arguments are required: robot "
                                             "(see `redham validate --help`)"], lines


def _api_cases(result):
    import redham
    nan = float("nan")
    run = lambda **k: redham.run("free-body", engines="reference-full", duration=0.05, **k)  # noqa: E731
    val = lambda **k: redham.validate(URDF, engines="reference-full", duration=0.05, **k)  # noqa: E731
    return [
        ("scenario-none", lambda: redham.run(None), "a scenario is a name"),
        ("robot-none", lambda: redham.load_robot(None), "robot file must be a path"),
        ("robot-bytes", lambda: redham.robot_scenario(URDF.encode()), "robot file must be a path"),
        ("gravity-down", lambda: val(gravity="down"), "--gravity must be a list of numbers"),
        ("gravity-nan", lambda: val(gravity=[nan, 0, 0]), "--gravity: value 1 is nan"),
        ("gravity-two", lambda: redham.robot_scenario(URDF, gravity=[1, 2]), "--gravity needs 3 values, got 2"),
        ("base-int", lambda: redham.load_robot(URDF, base=5), "--base must be one of free, fixed, planar"),
        ("out-int", lambda: run(out=5), "--out must be a path"),
        ("integrator-int-key", lambda: redham.plan("mujoco", integrator={5: "rk4"}), "must be a table engine name"),
        ("compare-rtol-string", lambda: redham.compare(result, result, rtol="x"), "--rtol must be a number"),
        ("duration-nan", lambda: redham.run("free-body", engines="reference-full", duration=nan),
         "--duration must be finite"),
        ("duration-negative", lambda: redham.validate(URDF, duration=-1), "--duration must be positive"),
        ("plan-dt-negative", lambda: redham.plan("reference-full", dt=-1), "--dt must be positive"),
        ("force-string", lambda: run(force="no", out=result), "--force must be True or False, got 'no'"),
        ("at-rest-string", lambda: redham.robot_scenario(URDF, at_rest="yes"), "--at-rest must be True or False"),
        ("joint-rates-huge", lambda: redham.robot_scenario(URDF, joint_rates=[1e200, 0, 0]),
         "--joint-rates: value 1 is 1e+200"),
        ("command-int", lambda: run(command=5), "command must be a string"),
        ("report-none", lambda: redham.report(None), "result folder must be a path"),
    ]


API_CASES = ["scenario-none", "robot-none", "robot-bytes", "gravity-down", "gravity-nan", "gravity-two", "base-int",
             "out-int", "integrator-int-key", "compare-rtol-string", "duration-nan", "duration-negative",
             "plan-dt-negative", "force-string", "at-rest-string", "joint-rates-huge", "command-int", "report-none"]


@pytest.mark.parametrize("name", API_CASES)
def test_the_api_refuses_what_the_command_line_refuses(result, name):
    """Each call raised AttributeError or TypeError, or ran (gravity=[1, 2], force="no" deleting results, a
    joint rate of 1e200 that hung the run): BadInput now, with the command line's one line, before any work."""
    import redham
    cases = {n: (call, phrase) for n, call, phrase in _api_cases(result)}
    assert sorted(cases) == sorted(API_CASES)
    call, phrase = cases[name]
    before = (result / "summary.json").read_bytes()
    with pytest.raises(redham.BadInput) as e:
        call()
    assert phrase in str(e.value) and "\n" not in str(e.value), str(e.value)
    assert (result / "summary.json").read_bytes() == before, "a refused call changed a result folder"


@pytest.mark.crosscheck
def test_a_nan_in_mjcf_is_refused_and_mujoco_writes_no_log(tmp_path, capsys, monkeypatch):
    """MuJoCo replaced mass="nan" by a density-derived mass, printed a warning to the terminal and appended it
    to MUJOCO_LOG.TXT in the working folder."""
    monkeypatch.chdir(tmp_path)
    f = tmp_path / "nan.xml"
    f.write_text('<mujoco><worldbody><body name="a"><joint type="hinge" axis="0 0 1"/><geom type="sphere" '
                 'size="0.1" mass="nan"/></body></worldbody></mujoco>')
    code = main(["validate", str(f), "--engines", "reference-full", "--out", str(tmp_path / "out")])
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == BAD and len(lines) == 1 and "nan.xml (MJCF): MuJoCo" in lines[0] and "'NaN'" in lines[0], lines
    assert "WARNING" not in out and sorted(p.name for p in tmp_path.iterdir()) == ["nan.xml"]


@pytest.mark.crosscheck
def test_a_deprecation_warning_of_mujoco_is_stated_not_refused(tmp_path):
    """Refusing every compile warning refused dm_control's cheetah and gymnasium's half_cheetah for MuJoCo 4.0.1's
    "settotalmass is deprecated", which MuJoCo still applies: the model is the file's, and the warning a note."""
    import numpy as np
    from redham.scenarios.robot_files import load_robot_file
    f = tmp_path / "total.xml"
    f.write_text('<mujoco><compiler settotalmass="3"/><worldbody><body name="a"><joint type="hinge" axis="0 0 1"/>'
                 '<geom type="sphere" size="0.1" pos="0.2 0 0"/></body></worldbody></mujoco>')
    imp = load_robot_file(f, base="fixed")
    assert any("settotalmass" in n and "deprecated" in n for n in imp.notes), imp.notes
    np.testing.assert_allclose(imp.model.total_mass, 3.0, rtol=1e-12)      # the attribute applied, as MuJoCo does


@pytest.mark.crosscheck
def test_ros_package_path_at_the_root_is_not_crawled(tmp_path, monkeypatch):
    """ROS_PACKAGE_PATH=/ made Drake crawl /proc and fail every SDF with "Too many levels of symbolic links";
    a file that names no package searches no folder, and a package it names is found on the path."""
    from redham.scenarios.robot_files import load_robot_file
    arm = REPO / "tests" / "data" / "formats" / "arm3.sdf"
    monkeypatch.setenv("ROS_PACKAGE_PATH", "/")
    direct = load_robot_file(arm).model
    pkg = tmp_path / "ros" / "src" / "mypkg"
    pkg.mkdir(parents=True)
    (pkg / "package.xml").write_text('<?xml version="1.0"?><package format="2"><name>mypkg</name></package>')
    (pkg / "arm3.sdf").write_text(arm.read_text())
    outer = tmp_path / "elsewhere" / "outer.sdf"
    outer.parent.mkdir()
    outer.write_text('<?xml version="1.0"?><sdf version="1.9"><model name="outer"><include>'
                     '<uri>package://mypkg/arm3.sdf</uri><name>arm</name></include></model></sdf>')
    monkeypatch.setenv("ROS_PACKAGE_PATH", f"{tmp_path / 'nothing'}:{tmp_path / 'ros'}")
    assert [b.name for b in load_robot_file(outer).model.bodies] == [b.name for b in direct.bodies]


def test_an_entry_point_plugin_that_exits_is_refused_in_one_line(tmp_path, capsys, monkeypatch):
    """The same guard for a joint type declared as an entry point (a distribution's redham.joint_types)."""
    from redham.reduction import plugins
    dist = tmp_path / "fake_plugin-0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-plugin\nVersion: 0\n")
    (dist / "entry_points.txt").write_text("[redham.joint_types]\nbad = exits_at_import:factory\n")
    (tmp_path / "exits_at_import.py").write_text("import sys\nsys.exit(3)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(plugins, "_loaded", False)
    _one_line_refusal(capsys, main(["list"]), "entry point bad = 'exits_at_import:factory' (redham.joint_types): "
                                              "its module called sys.exit(3) while it was imported")


@pytest.mark.parametrize("body, phrase", [("import sys\nsys.exit(0)\n", "called sys.exit(0) while it was imported"),
                                          ("import os\nos._exit(7)\n", "called os._exit(7) while it was imported")])
def test_an_engine_adapter_that_exits_at_import_is_a_broken_engine(tmp_path, capsys, monkeypatch, body, phrase):
    """An engine plugin's adapter module that calls sys.exit(0) at import ended the command with status 0 and no
    word (get_engine imported it unguarded): now the engine is broken, said in one line; no engine is loaded."""
    from redham.engines import base
    (tmp_path / "exiting_adapter.py").write_text(body)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(base, "ENGINE_MODULES", {**base.ENGINE_MODULES, "exiter": "exiting_adapter"})
    monkeypatch.setattr(base, "_cache", {})
    monkeypatch.delenv("REDHAM_FORBID_ENGINES", raising=False)
    with pytest.raises(base.EngineBroken, match=re.escape(f"exiter: the adapter {phrase}")):
        base.get_engine("exiter")
    assert os._exit.__module__ == "posix"


@pytest.mark.crosscheck
def test_a_diverging_mujoco_run_writes_nothing_in_the_working_folder(tmp_path, monkeypatch):
    """MuJoCo's own warning handler appended "Nan, Inf or huge value in QACC" to MUJOCO_LOG.TXT in the working
    folder; the run still fails with the reason (the adapter reads the warning counters)."""
    import numpy as np
    from redham.engines.base import get_engine
    monkeypatch.chdir(tmp_path)
    from redham.scenarios.robot_files import load_robot_file
    model = load_robot_file(REPO / "tests" / "data" / "formats" / "arm3.urdf", base="fixed").model
    sim = get_engine("mujoco").build(model, "euler", 1e-2)
    sim.set_state(np.zeros(model.D), np.full(model.D, 1e4))     # the state bound: Euler at 0.01 s diverges (t = 20 s)
    with pytest.raises(FloatingPointError, match="MuJoCo"):
        for _ in range(200):
            sim.advance(10)
            sim.get_state()
    sim.close()
    assert list(tmp_path.iterdir()) == []


def test_the_import_bound_keeps_an_alarm_already_set():
    """bounded() arms SIGALRM; an alarm set before (pytest-timeout's, a caller's) is set again for what is left."""
    import signal
    from redham.harness.inputs import bounded
    fired = []
    outer = signal.getitimer(signal.ITIMER_REAL)              # pytest-timeout's own, put back after
    previous = signal.signal(signal.SIGALRM, lambda s, f: fired.append(s))
    try:
        signal.setitimer(signal.ITIMER_REAL, 30.0)
        with bounded(5.0, "nothing"):
            pass
        left = signal.getitimer(signal.ITIMER_REAL)[0]
        assert 25.0 < left <= 30.0, left
    finally:
        signal.signal(signal.SIGALRM, previous)
        signal.setitimer(signal.ITIMER_REAL, *outer)
    assert fired == []
