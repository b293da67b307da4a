"""`redham validate`: refused inputs (exit 2, one line, nothing written) and robots nobody here wrote."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from redham.harness.cli import main

GOOD_LINK = '<link name="{n}"><inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>'


def _urdf(*parts) -> str:
    return '<robot name="t">' + "".join(parts) + "</robot>"


def _joint(name, parent, child, jtype="revolute"):
    return (f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
            f'<axis xyz="0 0 1"/></joint>')


def _link(n, mass="1", inertia='ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"'):
    return f'<link name="{n}"><inertial><mass value="{mass}"/><inertia {inertia}/></inertial></link>'


TWO = (_link("a"), _joint("j", "a", "b"), _link("b"))

REFUSED = {
    "not XML": ("<robot><link", [], "not well-formed XML"),
    "zero mass": (_urdf(_link("a"), _joint("j", "a", "b"), _link("b", mass="0")), [], "link 'b' has zero mass"),
    "negative mass": (_urdf(_link("a"), _joint("j", "a", "b"), _link("b", mass="-1")), [], "'b'"),
    "two parents": (_urdf(_link("a"), _link("c"), _joint("j1", "a", "b"), _joint("j2", "c", "b"), _link("b")), [],
                    "two parents"),
    "cycle": (_urdf(_link("a"), _link("b"), _joint("j1", "a", "b"), _joint("j2", "b", "a")), [], "cycle"),
    "missing child": (_urdf(_link("a"), _joint("j", "a", "ghost")), [], "'ghost' is not defined"),
    "missing parent": (_urdf(_link("b"), _joint("j", "ghost", "b")), [], "'ghost' is not defined"),
    "not positive definite": (_urdf(_link("a"), _joint("j", "a", "b"),
                                    _link("b", inertia='ixx="0.1" iyy="0.1" izz="-0.1" ixy="0" ixz="0" iyz="0"')), [],
                              "not positive definite"),
    "triangle inequality": (_urdf(_link("a"), _joint("j", "a", "b"),
                                  _link("b", inertia='ixx="0.1" iyy="0.1" izz="0.3" ixy="0" ixz="0" iyz="0"')), [],
                            "triangle inequality"),
    "unknown joint type": (_urdf(_link("a"), _joint("j", "a", "b", "hinge"), _link("b")), [], "unknown type 'hinge'"),
    "joint positions count": (_urdf(*TWO), ["--joint-positions", "0.1", "0.2"], "--joint-positions needs 1 values"),
    "joint rates count": (_urdf(*TWO), ["--joint-rates", "0.1", "0.2", "0.3"], "--joint-rates needs 1 values"),
}


@pytest.mark.parametrize("case", sorted(REFUSED))
def test_refused_input_exits_2_with_one_line_and_writes_nothing(case, tmp_path, capsys):
    text, extra, needle = REFUSED[case]
    urdf = tmp_path / "robot.urdf"
    urdf.write_text(text)
    out = tmp_path / "out"
    code = main(["validate", str(urdf), "--engines", "reference-full", "--out", str(out), *extra])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and needle in err[0] and "Traceback" not in err[0], err
    assert not out.exists()


def _data(rel: str) -> Path:
    import pybullet_data
    return Path(pybullet_data.getDataPath()) / rel


def test_kuka_with_a_massless_base_is_refused_naming_the_link(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["validate", str(_data("kuka_iiwa/model.urdf")), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "lbr_iiwa_link_0" in err[0] and "zero mass" in err[0]
    assert not out.exists()


# Crosscheck although they run the references only: a written result folder records every engine's version and
# joint support (redham.harness.runner.versions, joint_support_matrix), which imports all four engines.
@pytest.mark.crosscheck
def test_missing_meshes_do_not_matter(tmp_path):
    urdf = tmp_path / "meshy.urdf"
    urdf.write_text(_urdf(_link("a").replace("</link>", '<visual><geometry><mesh filename="nowhere.stl"/></geometry>'
                                                         '</visual></link>'), _joint("j", "a", "b"), _link("b")))
    out = tmp_path / "out"
    assert main(["validate", str(urdf), "--engines", "reference-reduced,reference-full", "--duration", "0.2",
                 "--joint-rates", "1.0", "--base-twist", "0", "0", "0.1", "0.2", "0", "0", "--out", str(out)]) == 1
    # exit 1: the references alone give no verdict (nothing judged)
    assert json.loads((out / "summary.json").read_text())["runs"][0]["status"] == "ok"


@pytest.mark.crosscheck
def test_a_fixed_base_is_reduced_where_the_first_joint_symmetry_holds(tmp_path):
    """A hinge about the gravity axis from a welded root: the first joint's SO(2) is a symmetry, so
    reference-reduced runs (issue 26); a hinge across gravity has none, and says so."""
    for axis, status in (("0 0 1", "ok"), ("1 0 0", "unsupported")):
        urdf = tmp_path / "arm.urdf"
        urdf.write_text(_urdf(*TWO).replace('xyz="0 0 1"', f'xyz="{axis}"'))
        out = tmp_path / f"out{status}"
        main(["validate", str(urdf), "--base", "fixed", "--engines", "reference-reduced,reference-full",
              "--joint-rates", "1.0", "--duration", "0.2", "--out", str(out)])
        summary = json.loads((out / "summary.json").read_text())
        runs = {r["id"]: r for r in summary["runs"]}
        assert runs["reference-reduced"]["status"] == status, runs["reference-reduced"]["reason"]
        assert runs["reference-full"]["status"] == "ok"
        assert summary["base"]["kind"] == "fixed" and summary["base"]["from"] == "option"
        assert 'id="base">fixed (option: --base fixed' in (out / "report.html").read_text()


@pytest.mark.crosscheck
def test_planar_base_keeps_the_symmetry(tmp_path):
    urdf = tmp_path / "cart.urdf"
    urdf.write_text(_urdf(*TWO))
    out = tmp_path / "out"
    assert main(["validate", str(urdf), "--base", "planar", "--engines", "reference-reduced,reference-full",
                 "--joint-rates", "1.0", "--base-twist", "0.1", "0", "0", "0", "0", "0.3", "--duration", "0.3",
                 "--out", str(out)]) == 1   # nothing judged
    s = json.loads((out / "summary.json").read_text())
    runs = {r["id"]: r for r in s["runs"]}
    assert runs["reference-reduced"]["status"] == "ok"
    # reduced vs full on the planar base under gravity -Z (DOP853 1e-12 both)
    assert runs["reference-full"]["metrics"]["com_error_max_m"] <= 1e-8
    assert s["momentum"]["isotropy_dim"] == 1      # non-zero in-plane linear momentum: G_mu = R


#: Robots of the corpus (docs/robots.md) validated from the default excitation, free and fixed: (file in
#: pybullet_data, base, opt-ins).  One fixed-step integrator per engine keeps each near 30 s.
ROBOTS = {
    "kuka_iiwa-free": ("kuka_iiwa/model_free_base.urdf", "free", []),
    "r2d2-free": ("r2d2.urdf", "free", []),                        # continuous + prismatic + fixed joints
    "a1-free": ("a1/a1.urdf", "free", []),
    "mini_cheetah-free": ("mini_cheetah/mini_cheetah.urdf", "free", ["--repair-inertia"]),
    "pendulum5-fixed": ("pendulum5.urdf", "fixed", []),
    "panda-fixed": ("franka_panda/panda.urdf", "fixed", ["--repair-inertia", "--mimic-independent"]),
}
ONE_EACH = "drake=rk5-fixed,mujoco=rk4,pybullet=euler,dart=semi-implicit-euler"


def _validated(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


@pytest.mark.crosscheck
@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_corpus_robots_validate_on_all_four_engines_with_motion(robot, tmp_path, capsys):
    rel, base, opt_ins = ROBOTS[robot]
    out = tmp_path / "out"
    code = main(["validate", str(_data(rel)), "--base", base, "--integrator", ONE_EACH, "--duration", "0.1",
                 "--out", str(out), *opt_ins])
    s = _validated(out)
    assert set(s["verdicts"]) == {"drake", "mujoco", "dart", "pybullet"}
    assert {e: v["verdict"] for e, v in s["verdicts"].items()} == dict.fromkeys(s["verdicts"], "pass"), s["verdicts"]
    assert code == 0
    st, floor = s["initial_state"], s["reference_floor"]
    assert st["seed"] == 0 and st["every_body_moves"] and st["kinetic_energy_J"] > 0
    assert floor["motion_m"] >= floor["motion_min_m"]            # it moved: not vacuous
    assert bool(s["import"]["changes"]) == bool(opt_ins)          # every opt-in's change is recorded
    report = (out / "report.html").read_text()
    assert "verdicts" in report and 'id="initial-state"' in report and 'id="reference-floor"' in report
    assert ("changes made on import" in report) == bool(opt_ins)


@pytest.mark.crosscheck
def test_kuka_fixed_base_passes_at_the_reference_floor_on_every_engine(tmp_path, capsys):
    """Issue 14: kuka_iiwa/model_for_sdf.urdf on a fixed base; Drake rk5-fixed and MuJoCo rk4 converge to the
    reference-full's own error, which is measured (a 10x tighter run), not assumed: no engine is blamed."""
    out = tmp_path / "out"
    code = main(["validate", str(_data("kuka_iiwa/model_for_sdf.urdf")), "--base", "fixed", "--duration", "0.3",
                 "--out", str(out)])
    err = capsys.readouterr().err
    s = _validated(out)
    assert {e: v["verdict"] for e, v in s["verdicts"].items()} == dict.fromkeys(s["verdicts"], "pass"), s["verdicts"]
    assert code == 0
    assert "rk5-fixed@0.001: limit" in s["verdicts"]["drake"]["line"]
    assert "step-independent at the floor" in s["verdicts"]["drake"]["line"]
    floor = s["reference_floor"]
    assert "vs reference-full at 1e-13" in floor["how"] and floor["floor_m"] > 0
    assert floor["motion_m"] >= floor["motion_min_m"]
    assert err.index("redham: initial state: default excitation") < err.index("redham: start")


@pytest.mark.crosscheck
def test_a_broken_adapter_convention_still_fails_on_the_kuka_fixed_base(tmp_path):
    """tests/flipped_mujoco.py hands MuJoCo one joint rate with the wrong sign: its mass matrix conforms, but one
    step from a state does not move it at the state's rates (the conformance's step consistency), and its error is
    the size of the motion and does not vanish with the step (its dt -> 0 limit is another trajectory), so the
    verdict fails (exit 1)."""
    out = tmp_path / "out"
    env = {**os.environ, "REDHAM_PLUGINS": "flipped_mujoco", "PYTHONPATH": str(Path(__file__).parent)}
    r = subprocess.run([sys.executable, "-m", "redham", "validate", str(_data("kuka_iiwa/model_for_sdf.urdf")),
                        "--base", "fixed", "--engines", "mujoco-flipped", "--duration", "0.2", "--out", str(out)],
                       env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 1, r.stdout + r.stderr
    s = _validated(out)
    v = s["verdicts"]["mujoco-flipped"]
    assert v["verdict"] == "fail" and "step consistency" in v["line"] and "FAILS for rk4" in v["line"], v
    # rk4's three runs agree to round-off (step-independent) and their common limit is another trajectory
    test = next(r for r in s["runs"] if r["id"] == "mujoco-flipped-rk4-0.001")["limit_test"]
    assert test["outcome"] == "fail" and test["limit_m"] > 1e6 * test["allowed_m"], test


@pytest.mark.crosscheck
def test_a_reference_that_barely_moves_is_vacuous_and_exits_1(tmp_path):
    """At rest under a gravity of 1e-12 m/s^2 the arm (COM 0.3 m off its axis) moves ~2e-15 m in 0.1 s: the
    pre-run check lets it through (a force acts), the measured motion is below 1e4 x the floor (or the
    positions' float64 resolution), and no engine may pass."""
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(_urdf(_link("a"), _joint("j", "a", "b").replace('xyz="0 0 1"', 'xyz="1 0 0"'),
                          _link("b").replace("<inertial>", '<inertial><origin xyz="0 0.3 0"/>')))
    out = tmp_path / "out"
    code = main(["validate", str(urdf), "--base", "fixed", "--at-rest", "--gravity", "0", "0", "-0.000000000001",  # argparse reads -1e-12 as an option
                 "--engines", "mujoco", "--integrator", "rk4", "--duration", "0.1", "--out", str(out)])
    s = _validated(out)
    assert s["verdicts"]["mujoco"]["verdict"] == "vacuous", s["verdicts"]
    assert "nothing was tested" in s["verdicts"]["mujoco"]["line"]
    assert code == 1
