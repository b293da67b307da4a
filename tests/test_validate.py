"""`redham validate`: refused inputs (exit 2, one line, nothing written) and robots nobody here wrote."""
import json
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
                 "--joint-rates", "1.0", "--base-twist", "0", "0", "0.1", "0.2", "0", "0", "--out", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["runs"][0]["status"] == "ok"


@pytest.mark.crosscheck
def test_fixed_base_has_no_reduced_reference(tmp_path):
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(_urdf(*TWO))
    out = tmp_path / "out"
    assert main(["validate", str(urdf), "--base", "fixed", "--engines", "reference-reduced,reference-full",
                 "--joint-rates", "1.0", "--duration", "0.2", "--out", str(out)]) == 0
    runs = {r["id"]: r for r in json.loads((out / "summary.json").read_text())["runs"]}
    assert runs["reference-reduced"]["status"] == "unsupported"
    assert "fixed base has no first-joint symmetry" in runs["reference-reduced"]["reason"]
    assert runs["reference-full"]["status"] == "ok"


@pytest.mark.crosscheck
def test_planar_base_keeps_the_symmetry(tmp_path):
    urdf = tmp_path / "cart.urdf"
    urdf.write_text(_urdf(*TWO))
    out = tmp_path / "out"
    assert main(["validate", str(urdf), "--base", "planar", "--engines", "reference-reduced,reference-full",
                 "--joint-rates", "1.0", "--base-twist", "0.1", "0", "0", "0", "0", "0.3", "--duration", "0.3",
                 "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    runs = {r["id"]: r for r in s["runs"]}
    assert runs["reference-reduced"]["status"] == "ok"
    # reduced vs full on the planar base under gravity -Z (DOP853 1e-12 both)
    assert runs["reference-full"]["metrics"]["com_error_max_m"] <= 1e-8
    assert s["momentum"]["isotropy_dim"] == 1      # non-zero in-plane linear momentum: G_mu = R


ROBOTS = {
    "kuka_iiwa": ("kuka_iiwa/model_free_base.urdf", ["0.1", "0.2", "0.3", "0.4", "0.5", "0.6", "0.7"]),
    "r2d2": ("r2d2.urdf", ["0.1", "0.2", "0.3", "0.4", "0.5", "0.6", "0.7", "0.05"]),   # continuous + prismatic + fixed
}


@pytest.mark.crosscheck
@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_pybullet_data_robots_validate_on_all_four_engines(robot, tmp_path, capsys):
    rel, positions = ROBOTS[robot]
    rates = ["0.5", "-0.4"] * 4
    out = tmp_path / "out"
    code = main(["validate", str(_data(rel)), "--joint-positions", *positions, "--joint-rates",
                 *rates[:len(positions)], "--base-twist", "0.1", "0", "0", "0", "0.2", "0.1", "--duration", "0.3",
                 "--out", str(out)])
    s = json.loads((out / "summary.json").read_text())
    assert set(s["verdicts"]) == {"drake", "mujoco", "dart", "pybullet"}
    assert {e: v["verdict"] for e, v in s["verdicts"].items()} == dict.fromkeys(s["verdicts"], "pass"), s["verdicts"]
    assert code == 0
    assert (out / "report.html").exists() and "verdicts" in (out / "report.html").read_text()
