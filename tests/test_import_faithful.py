"""A model that differs from the file is refused or stated, never silent (issue 27, docs/design.md §5.3).

Small hostile robot files built in tmp_path: SDF inertias Drake would replace, SDF <mimic>, SDFormat's default
inertials, MJCF gravity flags, mocap bodies and contact pairs, SDF includes of other files, Drake's bookkeeping
actuators, a URDF named .xml behind whitespace, broken URDF mimic couplings, and the files an import reads:
recorded with their hashes, refused when not regular, named when outside the robot's folder.
"""
from __future__ import annotations

import hashlib
import json
import os
import struct
import subprocess
import sys

import numpy as np
import pytest

from redham.harness.cli import main
from redham.reduction.urdf import import_urdf
from redham.scenarios.robot_files import ImportOptions, detect_format, load_robot_file, robot_file_scenario

BAD = 2


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _one_line_refusal(path, match: str, **kw) -> str:
    """The import's refusal: one line, naming the file and format."""
    with pytest.raises(ValueError) as e:
        load_robot_file(path, **kw)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{path.name} ("), msg
    assert match in msg, msg
    return msg


# --------------------------------------------------------------------------- SDF

_INERTIA = "<inertial><mass>{m}</mass><inertia><ixx>{a}</ixx><iyy>{b}</iyy><izz>{c}</izz></inertia></inertial>"


def _sdf(tmp_path, base_inertial=_INERTIA.format(m=1, a=0.1, b=0.1, c=0.1), axis_extra="", name="robot.sdf",
         model="m", version="1.9", joint_extra=""):
    f = tmp_path / name
    f.write_text(f"""<?xml version="1.0"?>
<sdf version="{version}"><model name="{model}">
 <link name="base">{base_inertial}</link>
 <link name="l1">{_INERTIA.format(m=1, a=0.1, b=0.1, c=0.1)}</link>
 <link name="l2">{_INERTIA.format(m=1, a=0.1, b=0.1, c=0.1)}</link>
 <joint name="j1" type="revolute"><parent>base</parent><child>l1</child><axis><xyz>0 0 1</xyz></axis></joint>
 <joint name="j2" type="revolute"><parent>l1</parent><child>l2</child><axis><xyz>1 0 0</xyz>{axis_extra}</axis>
 {joint_extra}</joint>
</model></sdf>
""")
    return f


@pytest.mark.crosscheck
@pytest.mark.parametrize("m, a, b, c, what", [(-2, 1, 1, 1, "negative mass"), ("nan", 1, 1, 1, "NaN mass"),
                                              (1, -1, 1, 1, "negative moment"),
                                              (1, 1, 1, 3, "triangle inequality")])
def test_sdf_inertia_drake_would_replace_is_refused(tmp_path, m, a, b, c, what):
    """Drake puts its default inertia (mass 1) in the place of each; URDF and MJCF refuse the same input."""
    f = _sdf(tmp_path, _INERTIA.format(m=m, a=a, b=b, c=c))
    _one_line_refusal(f, "link 'base': invalid <inertial>")


@pytest.mark.crosscheck
def test_sdf_negative_mass_exits_2_in_one_line(tmp_path, capsys):
    f = _sdf(tmp_path, _INERTIA.format(m=-2, a=1, b=1, c=1))
    code = main(["validate", str(f), "--engines", "reference-full", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == BAD and len(err) == 1 and "robot.sdf (SDF): link 'base': invalid <inertial>" in err[0], err
    assert not (tmp_path / "out").exists()


_DRAKE_MIMIC = '<drake:mimic joint="j1" multiplier="2" offset="0"/>'


@pytest.mark.crosscheck
@pytest.mark.parametrize("mimic, drake_mimic, xmlns", [
    ('<mimic joint="j1"><multiplier>2</multiplier><offset>0</offset></mimic>', "", ""),
    ("", _DRAKE_MIMIC, ""), ("", _DRAKE_MIMIC, ' xmlns:drake="http://drake.mit.edu"')])
def test_sdf_mimic_is_refused(tmp_path, mimic, drake_mimic, xmlns):
    """SDF 1.11's <mimic>: Drake's continuous plant drops the coupling (the joints would move independently);
    Drake's own <drake:mimic>, with its namespace declared or not, is refused the same way."""
    f = _sdf(tmp_path, axis_extra=mimic, joint_extra=drake_mimic, version="1.11")
    f.write_text(f.read_text().replace('<sdf version="1.11">', f'<sdf version="1.11"{xmlns}>'))
    _one_line_refusal(f, "joint 'j2': <mimic> couples it to joint 'j1'")


@pytest.mark.crosscheck
@pytest.mark.parametrize("inertial", ["", "<inertial><mass>2</mass></inertial>"])
def test_sdf_default_inertial_is_stated_with_the_values_drake_used(tmp_path, inertial):
    imp = load_robot_file(_sdf(tmp_path, inertial), base="fixed")
    notes = [n for n in imp.notes if n.startswith("SDFormat's defaults stand in where the file gives none: ")]
    assert len(notes) == 1, imp.notes
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(tmp_path / "robot.sdf"))
    body = plant.GetBodyByName("base")
    # the note's values are the ones Drake used: mass 1 where <mass> is absent, I = diag(1, 1, 1) without <inertia>
    assert notes[0].endswith("mass 1 kg and ixx = iyy = izz = 1 kg m^2, no products for 1 link without <inertial> "
                             "('base')" if inertial == "" else
                             "ixx = iyy = izz = 1 kg m^2, no products for 1 link without <inertia> ('base')"), notes
    assert body.default_mass() == (1.0 if inertial == "" else 2.0)
    np.testing.assert_array_equal(body.default_rotational_inertia().CopyToFullMatrix3(), np.eye(3))


@pytest.mark.crosscheck
def test_sdf_actuators_are_stated_where_the_file_speaks_of_effort(tmp_path):
    """Drake actuates every joint whose <effort> is not 0; a file that names no <effort> has no actuator of
    its own, one that marks a joint unactuated (<effort>0</effort>) means the others (Drake's Acrobot.sdf)."""
    plain = load_robot_file(_sdf(tmp_path), base="fixed")
    assert not [n for n in plain.notes if "actuator" in n], plain.notes
    for effort, n in (("5", "2 actuators"), ("0", "1 actuator")):
        imp = load_robot_file(_sdf(tmp_path, axis_extra=f"<limit><effort>{effort}</effort></limit>"), base="fixed")
        assert f"{n} (Drake actuates each joint whose <effort> is not 0) removed: validate runs unforced" \
            in imp.notes, imp.notes


@pytest.mark.crosscheck
@pytest.mark.parametrize("text, what", [("hello", "not well-formed XML"), ("<scene/>", "root element is <scene>")])
def test_sdf_include_of_a_file_of_no_robot_format_is_refused(tmp_path, text, what):
    """Drake drops such an include without a word (the robot then silently lacks that model)."""
    (tmp_path / "part.txt").write_text(text)
    arm = _sdf(tmp_path, name="arm.sdf")
    world = tmp_path / "world.sdf"
    world.write_text(f'<?xml version="1.0"?><sdf version="1.9"><world name="w"><include><uri>{arm}</uri></include>'
                     f'<include><uri>file://{tmp_path / "part.txt"}</uri></include></world></sdf>')
    msg = _one_line_refusal(world, f"<include> 'file://{tmp_path / 'part.txt'}'")
    assert what in msg and "not an SDF, URDF or MJCF file" in msg


@pytest.mark.crosscheck
def test_sdf_include_of_an_mjcf_file_is_refused_before_drake_reads_it(tmp_path):
    """Drake's own MJCF reader is not MuJoCo's compiler, and Drake 1.51 aborts the whole process (a failed
    DRAKE_DEMAND, exit 1, no message of redham's) on an MJCF file with a model name included in an SDF world."""
    (tmp_path / "arm.xml").write_text('<mujoco model="arm"><worldbody><body name="a"><joint name="j" type="hinge"/>'
                                      '<geom size=".1" mass="1"/></body></worldbody></mujoco>')
    world = tmp_path / "world.sdf"
    world.write_text(f'<sdf version="1.9"><world name="w"><include><uri>file://{tmp_path / "arm.xml"}</uri>'
                     f'</include></world></sdf>')
    msg = _one_line_refusal(world, "is an MJCF file, which Drake would read with its own MJCF parser")
    assert msg.endswith("validate the MJCF file by itself"), msg


# --------------------------------------------------------------------------- MJCF

_PENDULUM = """<mujoco>{head}<worldbody>{bodies}
  <body name="a" pos="0 0 2"><joint name="j" type="hinge" axis="1 0 0"/>
    <geom size=".1" pos="0 0 -0.5" mass="1" contype="0" conaffinity="0"/></body>
</worldbody>{tail}</mujoco>"""


def _mjcf(tmp_path, head="", bodies="", tail="", name="robot.xml"):
    f = tmp_path / name
    f.write_text(_PENDULUM.format(head=head, bodies=bodies, tail=tail))
    return f


@pytest.mark.crosscheck
def test_mjcf_disabled_gravity_is_the_models_on_a_fixed_base(tmp_path):
    import mujoco
    f = _mjcf(tmp_path, head='<option><flag gravity="disable"/></option>')
    imp = load_robot_file(f, base="fixed")
    # MuJoCo's own reading: at rest at q = 0.3 the pendulum does not accelerate (round-off only)
    m = mujoco.MjModel.from_xml_path(str(f))
    d = mujoco.MjData(m)
    d.qpos[0] = 0.3
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.qacc, 0.0, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(imp.model.gravity, np.zeros(3))
    assert any(n.startswith('the file disables gravity (<flag gravity="disable"/>') for n in imp.notes), imp.notes
    with_gravity = load_robot_file(_mjcf(tmp_path, name="plain.xml"), base="fixed")
    np.testing.assert_array_equal(with_gravity.model.gravity, [0, 0, -9.81])


@pytest.mark.crosscheck
def test_mjcf_mocap_body_is_welded_as_mujoco_holds_it(tmp_path):
    """A top-level jointless body is the robot's base on --base free, but a mocap one stays where MuJoCo keeps it."""
    import mujoco
    f = tmp_path / "hand.xml"
    f.write_text('<mujoco><worldbody><body name="hand" mocap="true" pos="0 0 1"><geom size=".1" mass="1"/>'
                 '<body name="finger" pos="0 0 -0.5"><joint name="j" type="hinge" axis="1 0 0"/>'
                 '<geom size=".1" mass="1" contype="0" conaffinity="0"/></body></body></worldbody></mujoco>')
    imp = load_robot_file(f, base="free")
    assert sum(j.type.dof for j in imp.model.joints) == mujoco.MjModel.from_xml_path(str(f)).nv == 1
    assert any(n.startswith("mocap body 'hand' welded to the world") for n in imp.notes), imp.notes


@pytest.mark.crosscheck
def test_mjcf_contact_pair_is_stated(tmp_path):
    f = _mjcf(tmp_path, bodies='<geom name="floor" type="plane" size="1 1 1" contype="0" conaffinity="0"/>',
              tail='<contact><pair geom1="floor" geom2="ball"/></contact>')
    f.write_text(f.read_text().replace('<geom size=".1"', '<geom name="ball" size=".1"'))
    imp = load_robot_file(f, base="fixed")
    assert "1 contact pair (<contact><pair>) removed: validate runs in free space" in imp.notes


# --------------------------------------------------------------------------- URDF

_URDF = ('<robot name="r"><link name="a"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" '
         'ixz="0" iyz="0"/></inertial></link>'
         '<link name="b"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/>'
         '</inertial></link><joint name="j" type="continuous"><parent link="a"/><child link="b"/></joint></robot>')


@pytest.mark.parametrize("lead", ['  \n<?xml version="1.0"?>\n', '\n\t<?xml version="1.0"?>\n<!-- exported -->\n',
                                  '\r\n<?xml version="1.0" encoding="utf-8"?>\r\n<!-- c -->\r\n'])
def test_a_urdf_named_xml_behind_whitespace_is_urdf(tmp_path, lead):
    """Not MJCF (whose URDF reader would lose the base link): the root element decides, though whitespace
    before the XML declaration makes the document ill-formed (redham's URDF reader then asks for --lenient-xml)."""
    f = tmp_path / "robot.xml"
    f.write_text(lead + _URDF, encoding="utf-8")
    assert detect_format(f) == "URDF"
    imp = load_robot_file(f, base="fixed", options=ImportOptions(lenient_xml=True))
    assert imp.format == "URDF" and [b.name for b in imp.model.bodies] == ["b"]   # link 'a' is the welded base


def _mimic_urdf(couplings: dict[str, str]) -> str:
    links = "".join(f'<link name="{n}"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" '
                    f'ixz="0" iyz="0"/></inertial></link>' for n in ("a", "b", "c", "d"))
    joints = "".join(f'<joint name="{j}" type="revolute"><parent link="{p}"/><child link="{c}"/>'
                     f'<limit lower="-1" upper="1" effort="1" velocity="1"/>'
                     + (f'<mimic joint="{couplings[j]}"/>' if j in couplings else "") + "</joint>"
                     for j, p, c in (("j1", "a", "b"), ("j2", "b", "c"), ("j3", "c", "d")))
    return f'<robot name="r">{links}{joints}</robot>'


@pytest.mark.parametrize("couplings, match", [
    ({"j2": "ghost"}, "joint 'j2': <mimic> couples it to joint 'ghost', which does not exist"),
    ({"j2": "j2"}, "joint 'j2': <mimic> couples it to itself"),
    ({"j2": "j3", "j3": "j2"}, "<mimic> couplings form a cycle (j2 -> j3 -> j2)"),
    ({"j1": "j2", "j2": "j3", "j3": "j1"}, "<mimic> couplings form a cycle (j1 -> j2 -> j3 -> j1)"),
])
def test_mimic_independent_refuses_a_coupling_to_no_coordinate(couplings, match):
    with pytest.raises(ValueError) as e:
        import_urdf(_mimic_urdf(couplings), base="fixed", mimic="independent")
    assert match in str(e.value) and "\n" not in str(e.value), str(e.value)
    ok = import_urdf(_mimic_urdf({"j2": "j1", "j3": "j2"}), base="fixed", mimic="independent")
    assert len(ok.changes) == 2                     # a chain of couplings is no cycle: each is stated


# --------------------------------------------------------------------------- the files an import reads

def _binary_stl(path) -> None:
    """A unit tetrahedron, binary STL (MuJoCo reads binary STL)."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    faces = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
    data = b"\0" * 80 + struct.pack("<I", len(faces))
    for f in faces:
        data += struct.pack("<12fH", 0, 0, 0, *v[f[0]], *v[f[1]], *v[f[2]], 0)
    path.write_bytes(data)


@pytest.mark.crosscheck
def test_mjcf_files_read_are_recorded_and_those_outside_named(tmp_path):
    robot, common, meshes = tmp_path / "robot", tmp_path / "common", tmp_path / "meshes"
    for d in (robot, common, meshes):
        d.mkdir()
    (common / "part.xml").write_text('<mujoco><worldbody><body name="b" pos="0 0 -1"><joint name="k" '
                                     'type="hinge"/><geom size=".1" mass="1" contype="0" conaffinity="0"/></body>'
                                     '</worldbody></mujoco>')
    _binary_stl(meshes / "tet.stl")
    (robot / "local.xml").write_text('<mujoco><asset><mesh name="tet" file="tet.stl"/></asset></mujoco>')
    (robot / "finger.xml").write_text('<mujoco><worldbody><body name="f"><joint name="fj" type="hinge"/>'
                                      '<geom size=".1" mass="1" contype="0" conaffinity="0"/></body></worldbody>'
                                      '</mujoco>')
    f = _mjcf(robot, head='<compiler meshdir="../meshes"/><include file="local.xml"/>'
                          '<include file="../common/part.xml"/><asset><model name="fm" file="finger.xml"/></asset>')
    f.write_text(f.read_text().replace('<geom size=".1" pos="0 0 -0.5"', '<attach model="fm" body="f" prefix="x_"/>'
                                       '<geom size=".1" pos="0 0 -0.5"'))
    sc = robot_file_scenario(f, base="fixed", joint_rates=[0.1, 0.2, 0.3])
    files = sc.params["import"]["files"]
    expected = [f, robot / "local.xml", common / "part.xml", robot / "finger.xml", meshes / "tet.stl"]
    assert [r["path"] for r in files] == [str(p.resolve()) for p in expected]
    assert [r["sha256"] for r in files] == [_sha(p) for p in expected]
    assert [r["bytes"] for r in files] == [p.stat().st_size for p in expected]
    outside = [n for n in sc.params["import"]["notes"] if "outside the robot's folder" in n]
    assert len(outside) == 1 and outside[0].startswith(f"read 2 files outside the robot's folder {robot}: "), outside
    assert str(common / "part.xml") in outside[0] and str(meshes / "tet.stl") in outside[0]
    inside = robot_file_scenario(_mjcf(robot, name="alone.xml"), base="fixed", joint_rates=[0.1])
    assert not [n for n in inside.params["import"]["notes"] if "outside" in n]


@pytest.mark.crosscheck
def test_sdf_includes_read_are_recorded_relative_and_file_uri(tmp_path, monkeypatch):
    """SDFormat looks a relative <uri> up in the working directory (not the including file's folder)."""
    robot, models = tmp_path / "robot", tmp_path / "models"
    monkeypatch.chdir(robot.parent)
    robot.mkdir()
    models.mkdir()
    arm = _sdf(models, name="arm.sdf", model="arm")
    other = _sdf(models, name="other.sdf", model="other")
    world = robot / "world.sdf"
    world.write_text(f'<?xml version="1.0"?><sdf version="1.9"><world name="w">'
                     f'<include><uri>models/arm.sdf</uri></include>'
                     f'<include><uri>file://{other}</uri><name>other</name></include></world></sdf>')
    imp = load_robot_file(world, base="fixed")
    assert [r["path"] for r in imp.files] == [str(world), str(arm), str(other)]
    assert [r["sha256"] for r in imp.files] == [_sha(world), _sha(arm), _sha(other)]
    assert any(n.startswith(f"read 2 files outside the robot's folder {robot}: ") for n in imp.notes), imp.notes


@pytest.mark.crosscheck
def test_an_sdf_model_folder_include_records_its_model_config(tmp_path):
    """A <uri> naming a folder: SDFormat reads its model.config, then the model file that names (the highest
    SDF version listed)."""
    folder = tmp_path / "arm"
    folder.mkdir()
    arm = _sdf(folder, name="arm_v2.sdf", model="arm")
    _sdf(folder, name="arm_v1.sdf", model="arm_old").write_text("not read")
    (folder / "model.config").write_text('<?xml version="1.0"?><model><name>arm</name><sdf version="1.6">arm_v1.sdf'
                                         '</sdf><sdf version="1.9">arm_v2.sdf</sdf></model>')
    world = tmp_path / "world.sdf"
    world.write_text(f'<sdf version="1.9"><world name="w"><include><uri>file://{folder}</uri></include></world></sdf>')
    imp = load_robot_file(world, base="fixed")
    assert [r["path"] for r in imp.files] == [str(world), str(folder / "model.config"), str(arm)]
    assert [b.name for b in imp.model.bodies] == ["l1", "l2"]


@pytest.mark.crosscheck
@pytest.mark.timeout(300)
@pytest.mark.parametrize("fmt, kind", [("MJCF", "fifo"), ("SDF", "fifo"), ("MJCF", "device")])
def test_an_included_fifo_or_device_is_refused_before_it_is_opened(tmp_path, fmt, kind):
    """A FIFO would block the parser for ever and /dev/zero feed it without end: refused from os.stat."""
    target = tmp_path / ("part.xml" if fmt == "MJCF" else "part.sdf")
    if kind == "fifo":
        os.mkfifo(target)
    else:
        target.symlink_to("/dev/zero")
    if fmt == "MJCF":
        f = _mjcf(tmp_path, head='<include file="part.xml"/>')
    else:
        f = tmp_path / "world.sdf"
        f.write_text(f'<sdf version="1.9"><world name="w"><include><uri>file://{target}</uri></include></world></sdf>')
    r = subprocess.run([sys.executable, "-m", "redham", "validate", str(f), "--engines", "reference-full",
                        "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    err = r.stderr.strip().splitlines()
    what = "a FIFO (named pipe)" if kind == "fifo" else "a character device"
    assert r.returncode == BAD and len(err) == 1 and "Traceback" not in r.stderr, r.stderr
    assert f"included file {target} is {what}, not a regular file" in err[0], err


@pytest.mark.crosscheck
def test_listing_the_mjcf_files_adds_no_mujoco_warning(tmp_path, capfd):
    """read_files parses the file once more (MjSpec) to find its assets; MuJoCo's warnings are the compile's."""
    from redham.scenarios.mjcf_robot import read_files
    f = _mjcf(tmp_path, bodies='<body name="n" pos="nan 0 0"><geom size=".1"/></body>')
    assert read_files(f) == [f]
    assert capfd.readouterr().err == ""


@pytest.mark.crosscheck
def test_validate_writes_the_files_read_into_summary_json(tmp_path, capsys):
    robot, common = tmp_path / "robot", tmp_path / "common"
    robot.mkdir()
    common.mkdir()
    (common / "opt.xml").write_text('<mujoco><option timestep="0.002"/></mujoco>')
    f = _mjcf(robot, head='<include file="../common/opt.xml"/>')
    out = tmp_path / "out"
    code = main(["validate", str(f), "--base", "fixed", "--engines", "reference-full", "--duration", "0.02",
                 "--joint-rates", "0.5", "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 1 and "nothing was judged" in printed        # the reference alone judges nothing
    files = json.loads((out / "summary.json").read_text())["import"]["files"]
    assert files == [{"path": str(p.resolve()), "sha256": _sha(p), "bytes": p.stat().st_size}
                     for p in (f, common / "opt.xml")]
    assert f"MJCF import: read 1 file outside the robot's folder {robot}: {common / 'opt.xml'}" in printed
