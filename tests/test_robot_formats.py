"""Robots in MJCF (through MuJoCo's compiler) and SDF (through Drake's parser), against the engines themselves.

Oracles: MuJoCo's own mass matrix (``mj_fullM``) and Drake's (``CalcMassMatrix``) of the file as each engine
reads it; the same robot written in URDF, MJCF and SDF (tests/data/formats/, and Drake's shipped Acrobot);
and the file simulated directly by its own engine with no redham code in between.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from redham.harness.cli import main
from redham.reduction.integrate import simulate_full
from redham.reduction.model import metric, potential
from redham.scenarios.robot_files import detect_format, load_robot_file, robot_file_scenario

FORMATS = Path(__file__).parent / "data" / "formats"
BAD = 2


def _pybullet_mjcf(name: str) -> Path:
    import pybullet_data
    return Path(pybullet_data.getDataPath()) / "mjcf" / name


def _drake_example(rel: str) -> Path:
    import pydrake
    return Path(pydrake.__file__).parent / "share" / "drake" / "examples" / rel


# --------------------------------------------------------------------------- format detection

@pytest.mark.parametrize("name, text, fmt", [
    ("a.urdf", "<robot name='r'/>", "URDF"),
    ("a.xml", "<mujoco/>", "MJCF"),
    ("a.sdf", "<sdf version='1.9'/>", "SDF"),
    ("a.xml", "<robot name='r'/>", "URDF"),        # the content decides over the extension
    ("model", "<sdf version='1.9'/>", "SDF"),      # no extension: the content
    ("a.xml", "<mujoco><worldbody>", "MJCF"),      # not well-formed: the extension
    ("a.sdf", "", "SDF"),
])
def test_format_by_content_then_extension(tmp_path, name, text, fmt):
    f = tmp_path / name
    f.write_text(text)
    assert detect_format(f) == fmt


def test_a_urdf_scenario_is_named_after_its_format_and_stem():
    sc = robot_file_scenario(FORMATS / "arm3.urdf", joint_rates=[0.1, 0.2, 0.3])
    assert sc.name == "urdf:arm3" and sc.params["import"]["format"] == "URDF"
    assert sc.params["import"]["notes"] == ["damping or friction on 1 joint removed: the reference is conservative",
                                            "limits on 2 joints removed: the reference has no joint limits"]


def test_a_file_of_no_format_is_refused_naming_the_formats(tmp_path):
    f = tmp_path / "robot.txt"
    f.write_text("<scene/>")
    with pytest.raises(ValueError, match=r"robot.txt: not a robot file: its root element is <scene>.*MJCF"):
        detect_format(f)


# --------------------------------------------------------------------------- malformed files: exit 2, one line

MALFORMED = {
    "URDF not XML": ("robot.urdf", "<robot><link", "robot.urdf (URDF): not well-formed XML"),
    "URDF no mass": ("robot.urdf", "<robot name='r'><link name='a'><inertial/></link></robot>",
                     "robot.urdf (URDF): link 'a': <inertial> has no <mass>"),
    "MJCF not XML": ("robot.xml", "<mujoco><worldbody><body>", "robot.xml (MJCF): MuJoCo"),
    "MJCF bad attribute": ("robot.xml", "<mujoco><worldbody><body><joint type='hinge' axis='0 0'/>"
                                        "<geom size='0.1'/></body></worldbody></mujoco>", "robot.xml (MJCF): MuJoCo"),
    "MJCF massless": ("robot.xml", "<mujoco><worldbody><body><joint/></body></worldbody></mujoco>",
                      "mass and inertia of moving bodies"),
    "MJCF equality": ("robot.xml", "<mujoco><worldbody><body name='a'><joint name='j1'/><geom size='0.1'/>"
                                   "<body name='b'><joint name='j2'/><geom size='0.1'/></body></body></worldbody>"
                                   "<equality><joint joint1='j1' joint2='j2'/></equality></mujoco>",
                      "robot.xml (MJCF): 1 equality constraint"),
    "SDF not XML": ("robot.sdf", "<sdf version='1.9'><model", "robot.sdf (SDF): Drake"),
    "SDF missing child": ("robot.sdf", "<sdf version='1.9'><model name='m'><link name='a'/><joint name='j' "
                                       "type='revolute'><parent>a</parent><child>ghost</child><axis><xyz>0 0 1</xyz>"
                                       "</axis></joint></model></sdf>", "robot.sdf (SDF): Drake"),
}


@pytest.mark.crosscheck
@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_file_exits_2_with_one_line_naming_the_format(case, tmp_path, capsys):
    name, text, needle = MALFORMED[case]
    f = tmp_path / name
    f.write_text(text)
    out = tmp_path / "out"
    code = main(["validate", str(f), "--engines", "reference-full", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == BAD
    assert len(err) == 1 and needle in err[0] and "Traceback" not in err[0], err
    assert not out.exists()


# --------------------------------------------------------------------------- the engines' own mass matrices

def _mujoco_mass_matrix(m, qpos):
    import mujoco
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return M - np.diag(m.dof_armature)          # armature is stripped on import (a stated policy)


@pytest.mark.crosscheck
@pytest.mark.parametrize("robot", ["humanoid.xml", "reacher.xml", "pusher.xml", "inverted_double_pendulum.xml",
                                   "ant.xml"])
def test_mjcf_metric_is_mujocos_mass_matrix_at_its_own_qpos(robot):
    """redham's coordinates are MuJoCo's qpos for hinge and slide joints, in the file's order: the metric
    at q equals MuJoCo's mass matrix at qpos = q (the base welded, as MuJoCo has a jointless top body)."""
    import mujoco
    path = _pybullet_mjcf(robot)
    model = load_robot_file(path, base="fixed").model
    m = mujoco.MjModel.from_xml_path(str(path))
    assert model.D == m.nv == m.nq
    rng = np.random.default_rng(3)
    for _ in range(4):
        q = rng.uniform(-1.0, 1.0, m.nq)
        M = _mujoco_mass_matrix(m, q)
        # round-off of two O(N) recursions on float64 (measured 1e-14 relative on the humanoid)
        assert np.linalg.norm(metric(model, q) - M) <= 1e-12 * np.linalg.norm(M)


@pytest.mark.crosscheck
@pytest.mark.parametrize("robot", ["acrobot/Acrobot.sdf", "multibody/cart_pole/cart_pole.sdf"])
def test_sdf_metric_is_drakes_mass_matrix_at_its_own_q(robot):
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant
    path = _drake_example(robot)
    model = load_robot_file(path, base="fixed").model
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(path))
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    assert model.D == plant.num_velocities()
    rng = np.random.default_rng(4)
    for _ in range(4):
        q = rng.uniform(-1.0, 1.0, model.D)
        plant.SetPositions(ctx, q)
        M = plant.CalcMassMatrix(ctx)
        assert np.linalg.norm(metric(model, q) - M) <= 1e-12 * np.linalg.norm(M)     # float64 round-off


# --------------------------------------------------------------------------- same robot, different formats

def _acrobot_urdf_with_world(tmp_path) -> Path:
    """Drake's Acrobot.urdf names a parent link ``world`` it does not declare (Drake's parser supplies it);
    redham's URDF reader wants it declared, so the copy declares it and changes nothing else."""
    text = _drake_example("acrobot/Acrobot.urdf").read_text()
    f = tmp_path / "Acrobot.urdf"
    f.write_text(text.replace('<robot name="Acrobot">', '<robot name="Acrobot"><link name="world"/>', 1))
    return f


PAIRS = {
    "arm3 (free base)": (["arm3.urdf", "arm3.xml", "arm3.sdf"], "free"),
    "arm3 (fixed base)": (["arm3.urdf", "arm3.xml", "arm3.sdf"], "fixed"),
    "zoo: ball, universal": (["zoo.urdf", "zoo.xml", "zoo.sdf"], "fixed"),
    "screw": (["screw.urdf", "screw.sdf"], "fixed"),
    "Acrobot (Drake's URDF and SDF)": (["acrobot"], "fixed"),
}


def _pair_files(case, tmp_path) -> list[Path]:
    names, _ = PAIRS[case]
    if names == ["acrobot"]:
        return [_acrobot_urdf_with_world(tmp_path), _drake_example("acrobot/Acrobot.sdf")]
    return [FORMATS / n for n in names]


def cross_format_disagreement(files: list[Path], base: str, states: int = 10, seed: int = 0) -> dict:
    """Largest relative metric and potential disagreement among the files' models at random states."""
    models = [load_robot_file(f, base=base).model for f in files]
    first = models[0]
    assert all(m.D == first.D and m.N == first.N for m in models)
    assert all(np.array_equal(m.gravity, first.gravity) for m in models)
    rng = np.random.default_rng(seed)
    worst_K = worst_V = 0.0
    for _ in range(states):
        q = rng.uniform(-1.0, 1.0, first.D)
        K0, V0 = metric(first, q), potential(first, q)
        for m in models[1:]:
            worst_K = max(worst_K, float(np.linalg.norm(metric(m, q) - K0) / np.linalg.norm(K0)))
            worst_V = max(worst_V, abs(potential(m, q) - V0) / max(1.0, abs(V0)))
    return {"metric": worst_K, "potential": worst_V}


@pytest.mark.crosscheck
@pytest.mark.parametrize("case", sorted(PAIRS))
def test_the_same_robot_in_each_format_imports_to_the_same_model(case, tmp_path):
    files = _pair_files(case, tmp_path)
    gap = cross_format_disagreement(files, PAIRS[case][1])
    # the bound; what remains is the round-off of each parser's trigonometry (measured ~1e-15)
    assert gap["metric"] <= 1e-12 and gap["potential"] <= 1e-12, gap


# --------------------------------------------------------------------------- stripped features are stated

@pytest.mark.crosscheck
def test_every_stripped_feature_of_the_humanoid_is_stated_in_terminal_and_summary(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["validate", str(_pybullet_mjcf("humanoid.xml")), "--base", "fixed", "--engines", "reference-full",
                 "--duration", "0.02", "--joint-rates", *["0.1"] * 21, "--out", str(out)])
    printed = capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert code == 1 and summary["import"]["format"] == "MJCF"   # 1: the reference alone judges nothing and summary["scenario"] == "mjcf:humanoid"
    notes = summary["import"]["notes"]
    for feature in ("damping", "armature", "spring", "limits", "actuators", "contacts"):
        line = next(n for n in notes if feature in n)
        assert f"MJCF import: {line}" in printed
    assert "armature 0.0006 to 0.02 on 21 dofs removed: rotor inertia is not part of the reference" in notes
    assert "Imported from" in (out / "report.html").read_text()


# --------------------------------------------------------------------------- the file in its own engine

@pytest.mark.crosscheck
def test_humanoid_reference_matches_the_file_in_mujoco_rk4():
    """MuJoCo simulates humanoid.xml itself (torso welded, as MuJoCo reads a jointless top body) with what
    the import strips switched off through MuJoCo's own options; RK4 at 1e-4 s against reference-full."""
    import mujoco
    path, T = _pybullet_mjcf("humanoid.xml"), 0.2
    rates = np.linspace(-1.0, 1.0, 21)
    sc = robot_file_scenario(path, base="fixed", joint_rates=rates, duration=T)
    tr = simulate_full(sc.model, sc.q0, sc.v0, T, sc.sample_dt)

    m = mujoco.MjModel.from_xml_path(str(path))
    off = mujoco.mjtDisableBit
    m.opt.disableflags |= (off.mjDSBL_CONTACT | off.mjDSBL_LIMIT | off.mjDSBL_ACTUATION | off.mjDSBL_DAMPER
                           | off.mjDSBL_SPRING | off.mjDSBL_FRICTIONLOSS)
    m.dof_armature[:] = 0.0
    m.opt.integrator, m.opt.timestep = mujoco.mjtIntegrator.mjINT_RK4, 1e-4
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = 0.0, rates
    mujoco.mj_forward(m, d)
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b.name) for b in sc.model.bodies]
    worst = float(np.abs(d.xipos[ids] - tr.com[0]).max())
    for s in range(1, len(tr.t)):
        while d.time < tr.t[s] - 1e-9:
            mujoco.mj_step(m, d)
        worst = max(worst, float(np.abs(d.xipos[ids] - tr.com[s]).max()))
    # the bound; measured 1.7e-11 m (1.1e-9 at 4e-4 s, shrinking with the step)
    assert worst <= 1e-8, worst


@pytest.mark.crosscheck
@pytest.mark.parametrize("robot, rates", [("acrobot/Acrobot.sdf", [2.0, -3.0]),
                                          ("multibody/cart_pole/cart_pole.sdf", [0.5, 2.0])])
def test_sdf_reference_matches_the_file_in_drakes_continuous_plant(robot, rates):
    """Drake simulates the file itself (continuous plant, error-controlled integrator at 1e-13 accuracy),
    its joint damping set to zero through Drake's own API and no actuation; against reference-full."""
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.systems.analysis import Simulator
    path, T = _drake_example(robot), 0.5
    sc = robot_file_scenario(path, base="fixed", joint_rates=rates, duration=T)
    tr = simulate_full(sc.model, sc.q0, sc.v0, T, sc.sample_dt)

    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(path))
    plant.Finalize()
    sim = Simulator(plant)
    ctx = sim.get_mutable_context()
    for i in plant.GetJointIndices():
        j = plant.get_joint(i)
        if j.num_velocities():
            j.SetDampingVector(ctx, np.zeros(j.num_velocities()))
    plant.get_actuation_input_port().FixValue(ctx, np.zeros(plant.num_actuators()))
    plant.SetPositions(ctx, np.zeros(plant.num_positions()))
    plant.SetVelocities(ctx, np.asarray(rates, float))
    sim.get_mutable_integrator().set_target_accuracy(1e-13)
    sim.Initialize()
    bodies = [plant.GetBodyByName(b.name) for b in sc.model.bodies]
    worst = 0.0
    for s, t in enumerate(tr.t):
        sim.AdvanceTo(t)
        com = [plant.EvalBodyPoseInWorld(ctx, b).multiply(b.default_spatial_inertia().get_com()) for b in bodies]
        worst = max(worst, float(np.abs(np.array(com) - tr.com[s]).max()))
    # the bound; measured 7e-13 m (Acrobot) and 1.4e-12 m (cart-pole)
    assert worst <= 1e-8, worst


# --------------------------------------------------------------------------- validate with motion

@pytest.mark.crosscheck
@pytest.mark.parametrize("robot, args, unsupported", [
    ("mjcf:reacher.xml", ["--joint-rates", "1", "-2", "0.5", "0.3"], {}),
    ("mjcf:inverted_double_pendulum.xml", ["--joint-rates", "0.3", "1", "-1"], {}),
    ("sdf:acrobot/Acrobot.sdf", ["--joint-rates", "2", "-3"], {}),
    # the cart's inertia is 1e-20 kg m^2 (the file says it does not matter): below MuJoCo's mjMINVAL
    ("sdf:multibody/cart_pole/cart_pole.sdf", ["--joint-rates", "0.5", "2"], {"mujoco": "mjMINVAL"}),
])
def test_validate_passes_shipped_robots_on_every_engine(robot, args, unsupported, tmp_path, capsys):
    kind, rel = robot.split(":", 1)
    path = _pybullet_mjcf(rel) if kind == "mjcf" else _drake_example(rel)
    out = tmp_path / "out"
    code = main(["validate", str(path), "--duration", "0.05", "--out", str(out), *args])
    summary = json.loads((out / "summary.json").read_text())
    verdicts = {e: v["verdict"] for e, v in summary["verdicts"].items()}
    assert code == 0, summary["verdicts"]
    assert {e for e, v in verdicts.items() if v != "pass"} == set(unsupported), summary["verdicts"]
    for e, why in unsupported.items():
        assert verdicts[e] == "unsupported" and why in summary["verdicts"][e]["line"]
    assert summary["import"]["format"] == kind.upper()
    moved = np.abs(np.asarray(summary["initial_state"]["v"], float)).max()
    assert moved > 0


def _mujoco_state(model, m, q, v, h=1e-6):
    """MuJoCo's qpos and qvel of the reference state (q, v), whose q = 0 is the file's pose qpos0: hinges and
    slides q + ref; a ball's quaternion from redham's Euler angles (R_X R_Y R_Z: scipy's intrinsic 'XYZ'), a
    free joint's position and quaternion (R_Y R_X R_Z: 'YXZ') composed with its body's file pose; angular
    velocities in the body frame from central differences of the rotation."""
    from scipy.spatial.transform import Rotation
    qpos, qvel = [], []
    for j, c in zip(model.joints, model.start):
        kind = j.type.name
        k = len(qpos)                       # MuJoCo's qpos address of this joint (the same joint order)
        if kind not in ("spherical", "free"):
            qpos += list(q[c:c + j.type.dof] + m.qpos0[k:k + j.type.dof])
            qvel += list(v[c:c + j.type.dof])
            continue
        a = c + (3 if kind == "free" else 0)
        order = "YXZ" if kind == "free" else "XYZ"
        R = lambda t: Rotation.from_euler(order, q[a:a + 3] + t * v[a:a + 3]).as_matrix()   # noqa: E731
        W = R(0.0).T @ (R(h) - R(-h)) / (2 * h)
        if kind == "free":                  # the joint frame is the body's file pose (p0, R0)
            w0, x0, y0, z0 = m.qpos0[k + 3:k + 7]
            R0 = Rotation.from_quat([x0, y0, z0, w0]).as_matrix()
            x, y, z, w = Rotation.from_matrix(R0 @ R(0.0)).as_quat()
            qpos += list(m.qpos0[k:k + 3] + R0 @ q[c:c + 3]) + [w, x, y, z]
            qvel += list(R0 @ v[c:c + 3]) + [W[2, 1], W[0, 2], W[1, 0]]
        else:
            x, y, z, w = Rotation.from_euler(order, q[a:a + 3]).as_quat()
            qpos += [w, x, y, z]
            qvel += [W[2, 1], W[0, 2], W[1, 0]]
    assert len(qpos) == m.nq and len(qvel) == m.nv
    return np.array(qpos), np.array(qvel)


@pytest.mark.crosscheck
@pytest.mark.parametrize("path", [FORMATS / "zoo.xml", FORMATS / "ref_hinge.xml", "capsule_fromtoX.xml",
                                  "cylinder_fromtoY.xml", "striker.xml"], ids=str)
def test_mjcf_kinematics_and_energies_are_mujocos_in_its_own_chart(path):
    """Ball, free, slide and hinge joints (with a ref), fromto capsules and cylinders, density: MuJoCo's COM
    positions, kinetic and potential energy at the reference's state in MuJoCo's own chart."""
    import mujoco
    from redham.reduction.model import kinematics
    path = path if isinstance(path, Path) else _pybullet_mjcf(path)
    m = mujoco.MjModel.from_xml_path(str(path))
    # MuJoCo's own system: its jointless top-level bodies welded, a free joint the file's free base, its gravity
    model = load_robot_file(path, base=None if mujoco.mjtJoint.mjJNT_FREE in m.jnt_type else "fixed",
                            gravity=m.opt.gravity).model
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    d = mujoco.MjData(m)
    # a body without joints moves with its parent: the reference's body is the cluster, its COM the cluster's
    head = {0: 0}
    for b in range(1, m.nbody):
        head[b] = b if m.body_jntnum[b] else head[m.body_parentid[b]]
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b.name) for b in model.bodies]
    ids = [i if i >= 0 else int(b.name.removeprefix("body")) for i, b in zip(ids, model.bodies)]  # unnamed: body<k>
    members = [[b for b in range(1, m.nbody) if head[b] == i] for i in ids]
    rng = np.random.default_rng(5)
    for _ in range(4):
        q, v = rng.uniform(-1.0, 1.0, model.D), rng.normal(size=model.D)
        d.qpos[:], d.qvel[:] = _mujoco_state(model, m, q, v)
        mujoco.mj_forward(m, d)
        K = metric(model, q)
        T = 0.5 * v @ K @ v + 0.5 * float(np.sum(m.dof_armature * d.qvel ** 2))   # MuJoCo counts armature
        # central differences: O(h^2) ~ 1e-12 relative, plus their round-off ~1e-16 / h = 1e-10
        assert abs(d.energy[1] - T) <= 1e-8 * T
        assert abs(d.energy[0] - potential(model, q)) <= 1e-12 * max(1.0, abs(d.energy[0]))   # float64 round-off
        com = kinematics(model, q).g[:, :3, 3]
        mj_com = np.array([m.body_mass[g] @ d.xipos[g] / m.body_mass[g].sum() for g in members])
        assert np.abs(com - mj_com).max() <= 1e-12 * max(1.0, np.abs(com).max())       # float64 round-off


PACKAGE_XML = ('<?xml version="1.0"?><package format="2"><name>{name}</name><version>0.0.1</version>'
               '<description>test</description><maintainer email="a@b.c">a</maintainer><license>MIT</license>'
               '</package>')
INCLUDING = ('<?xml version="1.0"?><sdf version="1.9"><model name="outer"><include><uri>{uri}</uri>'
             '<name>arm</name></include></model></sdf>')


@pytest.mark.crosscheck
@pytest.mark.parametrize("scheme", ["package", "model"])
def test_sdf_includes_resolve_through_the_package_above_the_file(scheme, tmp_path):
    """``package://`` and ``model://`` URIs as Drake resolves them: the package.xml above the including file."""
    pkg = tmp_path / "mypkg"
    (pkg / "models").mkdir(parents=True)
    (pkg / "package.xml").write_text(PACKAGE_XML.format(name="mypkg"))
    (pkg / "models" / "arm3.sdf").write_text((FORMATS / "arm3.sdf").read_text())
    outer = pkg / "models" / "outer.sdf"
    outer.write_text(INCLUDING.format(uri=f"{scheme}://mypkg/models/arm3.sdf"))
    included, direct = load_robot_file(outer).model, load_robot_file(FORMATS / "arm3.sdf").model
    q = np.random.default_rng(6).uniform(-1.0, 1.0, direct.D)
    assert [b.name for b in included.bodies] == [b.name for b in direct.bodies]
    assert np.array_equal(metric(included, q), metric(direct, q))      # the same file, parsed the same way


@pytest.mark.crosscheck
def test_an_unknown_package_is_refused_in_one_line(tmp_path, capsys):
    outer = tmp_path / "outer.sdf"
    outer.write_text(INCLUDING.format(uri="package://nowhere/arm3.sdf"))
    assert main(["validate", str(outer), "--engines", "reference-full", "--out", str(tmp_path / "out")]) == BAD
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "outer.sdf (SDF): Drake" in err[0] and "nowhere" in err[0], err
