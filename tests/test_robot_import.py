"""Robots as people ship them (issue 26): merged links judged as merged bodies, one base rule for every
format, MJCF joint refs, dropped equality constraints, every refusal in one message, and the default
excitation inside the file's joint limits.  Oracles: Pinocchio's URDF import (merged bodies), MuJoCo's own
kinematics and mass matrix (refs), and the full reference run from the scenario's state (limits)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from redham.reduction.integrate import simulate_full
from redham.reduction.model import kinematics, metric
from redham.reduction.urdf import import_urdf
from redham.scenarios.robot_files import ImportOptions, load_robot_file, robot_file_scenario

pin = pytest.importorskip("pinocchio")
sys.path.insert(0, str(Path(__file__).parent))
import pinocchio_oracle as po  # noqa: E402

#: example-robot-data (installed with --no-deps next to the benchmark, never a redham dependency)
ERD = Path(sys.prefix) / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages" / \
    "cmeel.prefix" / "share" / "example-robot-data" / "robots"

#: The URDFs of example-robot-data refused before issue 26 (a point mass or a massless frame judged before
#: merging) that the merge accepts: each is checked against Pinocchio's merged bodies below.
NEWLY_ACCEPTED = ["allegro_hand_description/urdf/allegro_left_hand.urdf",
                  "allegro_hand_description/urdf/allegro_right_hand.urdf",
                  "anymal_b_simple_description/robots/anymal-kinova.urdf",
                  "anymal_b_simple_description/robots/anymal.urdf", "anymal_c_simple_description/urdf/anymal.urdf",
                  "b1_description/urdf/b1-z1.urdf", "b1_description/urdf/b1.urdf", "bolt_description/robots/bolt.urdf",
                  "finger_edu_description/robots/finger_edu.urdf", "go1_description/urdf/go1.urdf",
                  "hyq_description/robots/hyq_no_sensors.urdf", "quadruped_description/urdf/quadruped.urdf",
                  "so_arm_description/urdf/so101.urdf", "talos_data/robots/talos_left_arm.urdf",
                  "talos_data/robots/talos_reduced.urdf", "talos_data/robots/talos_reduced_box.urdf",
                  "talos_data/robots/talos_reduced_corrected.urdf", "tiago_description/robots/tiago.urdf",
                  "tiago_description/robots/tiago_dual.urdf", "tiago_description/robots/tiago_no_hand.urdf"]


def _inertial(mass, ixx=0.0, iyy=0.0, izz=0.0, xyz="0 0 0"):
    return (f'<inertial><origin xyz="{xyz}"/><mass value="{mass}"/><inertia ixx="{ixx}" iyy="{iyy}" izz="{izz}" '
            f'ixy="0" ixz="0" iyz="0"/></inertial>')


_LIMIT = '<limit lower="-3" upper="3" effort="1" velocity="1"/>'     # Pinocchio requires one on a revolute


def _joint(name, parent, child, jtype="revolute", xyz="0 0 0", axis="0 0 1"):
    return (f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}" rpy="0.1 0.2 0.3"/><axis xyz="{axis}"/>{_LIMIT if jtype == "revolute" else ""}'
            '</joint>')


#: an arm whose links carry a point mass (inertia 0) and a massless sensor frame on fixed joints
MERGED = ('<robot name="merged">'
          f'<link name="base">{_inertial(2.0, 0.02, 0.03, 0.04)}</link>'
          f'{_joint("j1", "base", "arm", xyz="0 0 0.1")}<link name="arm">{_inertial(1.0, 0.01, 0.01, 0.015)}</link>'
          f'{_joint("f1", "arm", "tip", "fixed", xyz="0.3 0 0")}<link name="tip">{_inertial(0.5, xyz="0.01 0 0")}'
          f'</link>{_joint("f2", "tip", "camera", "fixed", xyz="0 0.05 0")}<link name="camera"/>'
          f'{_joint("j2", "arm", "hand", xyz="0.2 0.1 0", axis="0 1 0")}<link name="hand">'
          f'{_inertial(0.3, 0.001, 0.002, 0.002, xyz="0 0 0.02")}</link></robot>')


def _pinocchio_bodies_agree(model, path: Path, free: bool) -> float:
    """The largest difference of mass, COM and inertia (joint frame) of each body against Pinocchio's."""
    side = po.from_urdf(model, str(path), free_base=free)
    worst = 0.0
    for i, (b, jt) in enumerate(zip(model.bodies, model.joints)):
        ours = np.linalg.inv(model.joints[i].pose) @ b.com_pose          # the COM frame in the joint frame
        lever, inertia = ours[:3, 3], ours[:3, :3] @ b.inertia @ ours[:3, :3].T
        theirs = side.model.inertias[side.jid[i]]
        scale = max(1.0, b.mass)
        worst = max(worst, abs(theirs.mass - b.mass) / scale, np.abs(theirs.lever - lever).max(),
                    np.abs(theirs.inertia - inertia).max() / max(1.0, np.abs(inertia).max()))
    return worst


def test_point_masses_and_massless_frames_merge_into_physical_bodies_as_pinocchio_merges_them(tmp_path):
    path = tmp_path / "merged.urdf"
    path.write_text(MERGED)
    got = import_urdf(path)
    assert [b.name for b in got.model.bodies] == ["base", "arm", "hand"] and not got.changes
    # Pinocchio's URDF import appends each fixed-joint link's inertia to its parent joint's body
    assert _pinocchio_bodies_agree(got.model, path, free=True) <= 1e-12     # float64 round-off of the sums


@pytest.mark.skipif(not ERD.is_dir(), reason="example-robot-data is not installed (pip install --no-deps)")
@pytest.mark.parametrize("rel", NEWLY_ACCEPTED, ids=lambda r: Path(r).stem)
def test_newly_accepted_vendor_urdfs_have_pinocchios_merged_bodies(rel):
    got = import_urdf(ERD / rel)
    assert _pinocchio_bodies_agree(got.model, ERD / rel, free=got.base["kind"] == "free") <= 1e-12   # round-off


def test_a_body_that_is_not_physical_after_merging_names_link_body_and_remedy(tmp_path):
    path = tmp_path / "bad.urdf"
    # a point mass alone on its hinge, and a 2.9 % triangle-inequality violation merged with a massless frame
    path.write_text('<robot name="bad">'
                    f'<link name="base">{_inertial(1.0, 0.1, 0.1, 0.1)}</link>'
                    f'{_joint("j1", "base", "bead")}<link name="bead">{_inertial(0.2)}</link>'
                    f'{_joint("j2", "base", "plate")}<link name="plate">{_inertial(1.0, 0.1, 0.1, 0.206)}</link>'
                    f'{_joint("f", "plate", "frame", "fixed")}<link name="frame"/></robot>')
    with pytest.raises(ValueError) as err:
        import_urdf(path)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("bad.urdf: 2 problems: (1) ")
    assert "link 'bead': inertia is not positive definite" in msg and "edit the file" in msg
    assert "body 'plate' (links ['plate', 'frame'] merged by fixed joints)" in msg and "by 2.91%" in msg
    assert "--repair-inertia replaces it" in msg
    with pytest.raises(ValueError, match="bead"):          # the repair does not touch what it cannot repair
        import_urdf(path, repair_inertia=True)


def test_a_world_link_welds_the_robot_and_base_fixed_states_the_same_system(tmp_path):
    path = tmp_path / "welded.urdf"
    path.write_text(MERGED.replace('<link name="base">', '<link name="world"/><joint name="w" type="fixed">'
                                   '<parent link="world"/><child link="base"/><origin xyz="0 0 1"/></joint>'
                                   '<link name="base">'))
    stated, asked = import_urdf(path), import_urdf(path, base="fixed")
    assert stated.base["kind"] == asked.base["kind"] == "fixed" and stated.base["from"] == "file"
    assert stated.model.D == 2 and list(stated.model.gravity) == [0.0, 0.0, -9.81]
    assert "URDF states no gravity" in stated.base["gravity_from"]
    q = np.array([0.3, -0.4])
    np.testing.assert_array_equal(metric(stated.model, q), metric(asked.model, q))     # the same model
    held = import_urdf(path, base="free")                 # a weld stands: the file's statement, said so
    assert held.base["kind"] == "fixed" and "--base free does not apply" in held.base["how"]


_MJCF_REF = """<mujoco><compiler angle="radian"/><option gravity="0 0 -9.81"/><worldbody>
<body name="torso" pos="0 0 1.2"><joint name="rootx" type="slide" axis="1 0 0" ref="0.3"/>
<joint name="rootz" type="slide" axis="0 0 1" ref="1.25"/><joint name="rooty" type="hinge" axis="0 1 0" ref="0.4"
 pos="0 0 0.1"/><geom type="capsule" fromto="0 0 0 0 0 0.4" size="0.05"/>
<body name="thigh" pos="0 0 -0.05"><joint name="hip" type="hinge" axis="0 -1 0" ref="-0.7" range="-2 0.5"/>
<geom type="capsule" fromto="0 0 0 0.1 0 -0.4" size="0.04"/></body></body>
<body name="ball" pos="1 0 2"><freejoint name="ballfree"/><geom type="sphere" size="0.1" pos="0.05 0 0"/></body>
</worldbody><equality><joint joint1="hip" joint2="rooty"/></equality></mujoco>"""


@pytest.mark.crosscheck
def test_mjcf_refs_are_exact_and_equality_is_dropped_only_when_asked(tmp_path):
    import mujoco
    path = tmp_path / "ref.xml"
    path.write_text(_MJCF_REF)
    with pytest.raises(ValueError, match=r"1 equality constraint.*--drop-equality"):
        load_robot_file(path)
    imp = load_robot_file(path, options=ImportOptions(drop_equality=True))
    assert any("dropped (--drop-equality)" in n for n in imp.notes)
    # the file states no free base (rootx, rootz, rooty hold the torso): fixed, the file's gravity
    assert imp.base["kind"] == "fixed" and imp.base["from"] == "file" and list(imp.model.gravity) == [0, 0, -9.81]
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(3)
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b.name) for b in imp.model.bodies]
    refs = np.zeros(imp.model.D)
    for a, x in imp.offsets.items():
        refs[a] = x
    np.testing.assert_array_equal(refs[:4], [0.3, 1.25, 0.4, -0.7])
    for _ in range(3):
        q = rng.uniform(-0.5, 0.5, imp.model.D)
        q[4:] = 0.0      # the ball's free joint at its file pose (its Euler chart is not MuJoCo's quaternion)
        d.qpos[:4] = q[:4] + refs[:4]                             # MuJoCo's qpos = q + ref
        d.qpos[4:] = m.qpos0[4:]
        mujoco.mj_forward(m, d)
        com = kinematics(imp.model, q).g[:, :3, 3]
        np.testing.assert_allclose(com, d.xipos[ids], rtol=0, atol=1e-12)                # float64 round-off
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        np.testing.assert_allclose(metric(imp.model, q)[:4, :4], M[:4, :4], rtol=0, atol=1e-12)   # round-off
    # the initial state in the file's coordinates
    sc = robot_file_scenario(path, joint_positions=[0.3, 1.25, 0.4, -0.7, 0, 0, 0, 0, 0, 0],
                             options=ImportOptions(drop_equality=True))
    assert not sc.q0[:4].any() and sc.params["initial_state"]["q0_file"][:4] == [0.3, 1.25, 0.4, -0.7]


def test_a_free_joint_in_the_file_is_a_free_base_at_its_pose_without_gravity(tmp_path):
    path = tmp_path / "ball.xml"
    path.write_text('<mujoco><option gravity="0 0 -9.81"/><worldbody><body name="ball" pos="1 2 3" euler="0 0 30">'
                    '<freejoint/><geom type="box" size="0.1 0.2 0.3"/><body name="arm" pos="0.2 0 0">'
                    '<joint name="h" type="hinge" axis="0 0 1"/><geom type="sphere" size="0.05" pos="0.1 0 0"/>'
                    '</body></body></worldbody></mujoco>')
    sc = robot_file_scenario(path)
    base = sc.params["base"]
    assert base["kind"] == "free" and base["from"] == "file" and not np.any(sc.model.gravity)
    assert base["start"] == "the base at its pose in the file" and "free-floating" in base["gravity_from"]
    assert not sc.q0[:6].any()                             # the base starts where the file puts it
    assert "the base at its pose in the file" in sc.params["initial_state"]["how"]
    np.testing.assert_allclose(kinematics(sc.model, sc.q0).g[0][:3, 3], [1, 2, 3], rtol=0, atol=1e-15)  # the COM
    welded = load_robot_file(path, base="fixed")          # --base fixed welds the file's free joint, stated
    assert welded.model.D == 1 and any("replaced: --base fixed" in c for c in welded.changes)
    assert list(welded.model.gravity) == [0, 0, -9.81]


def test_every_refusal_of_a_file_comes_in_one_message(tmp_path):
    path = tmp_path / "two.urdf"
    path.write_text('<robot name="two">'
                    f'<link name="base">{_inertial(1.0, 0.1, 0.1, 0.1)}</link>'
                    f'{_joint("j1", "base", "a")}<link name="a"/>'
                    f'{_joint("j2", "base", "b")}<link name="b">{_inertial(1.0, 0.1, 0.1, 0.1)}</link>'
                    '<joint name="j3" type="revolute"><parent link="base"/><child link="c"/><axis xyz="0 0 1"/>'
                    f'<mimic joint="j2"/></joint><link name="c">{_inertial(1.0, 0.1, 0.1, 0.1)}</link></robot>')
    with pytest.raises(ValueError) as err:
        import_urdf(path)
    msg = str(err.value)
    assert "2 problems" in msg and "<mimic>" in msg and "link 'a' has zero mass" in msg


def test_the_default_excitation_stays_inside_the_joint_limits_unless_ignored(tmp_path):
    path = tmp_path / "limited.urdf"
    # a long pendulum under gravity whose hinge may swing +-0.6 rad and a slider of +-2 cm
    path.write_text('<robot name="limited">'
                    f'<link name="world"/><joint name="w" type="fixed"><parent link="world"/><child link="base"/>'
                    f'</joint><link name="base">{_inertial(1.0, 0.1, 0.1, 0.1)}</link>'
                    '<joint name="hinge" type="revolute"><parent link="base"/><child link="rod"/><axis xyz="1 0 0"/>'
                    '<limit lower="-0.6" upper="0.6" effort="1" velocity="1"/></joint>'
                    f'<link name="rod">{_inertial(1.0, 0.05, 0.05, 0.01, xyz="0 0 -0.5")}</link>'
                    '<joint name="slide" type="prismatic"><parent link="rod"/><child link="bead"/><axis xyz="0 0 1"/>'
                    '<limit lower="-0.02" upper="0.02" effort="1" velocity="1"/></joint>'
                    f'<link name="bead">{_inertial(0.2, 0.001, 0.001, 0.001)}</link></robot>')
    lo, hi = np.array([-0.6, -0.02]), np.array([0.6, 0.02])
    free_run = robot_file_scenario(path, duration=1.0, ignore_limits=True)
    tr = simulate_full(free_run.model, free_run.q0, free_run.v0, 1.0)
    assert (tr.q < lo).any() or (tr.q > hi).any()          # as drawn, the bead leaves its 2 cm
    sc = robot_file_scenario(path, duration=1.0)
    rec = sc.params["initial_state"]["limits"]
    assert rec["checked"] == 2 and "kept inside the file's joint limits" in sc.params["initial_state"]["how"]
    tr = simulate_full(sc.model, sc.q0, sc.v0, sc.duration)    # the default tolerance, not the check's own
    assert (tr.q >= lo).all() and (tr.q <= hi).all()
    assert sc.duration == rec["duration_s"] and 0 < sc.duration <= 1.0


def test_import_options_reach_the_api_and_wrong_ones_are_named(tmp_path):
    import redham
    from redham.harness.inputs import BadInput
    path = tmp_path / "ref.xml"
    path.write_text(_MJCF_REF)
    assert redham.load_robot(path, options=redham.ImportOptions(drop_equality=True)).D == 10
    with pytest.raises(BadInput, match=r"--mimic-independent applies to URDF files only"):
        redham.load_robot(path, options=redham.ImportOptions(mimic_independent=True))


@pytest.mark.crosscheck
def test_pybullet_places_a_hinge_off_the_joint_origin_at_its_axis_point(tmp_path):
    """A body with a slide, a slide and a hinge whose anchor is off the first joint's (the product joint's
    rooty is a rotation about a line through (0, 0, 0.1)): PyBullet's mass matrix and COM positions are the
    reference's at random states."""
    from redham.engines.base import get_engine
    path = tmp_path / "ref.xml"
    path.write_text(_MJCF_REF)
    model = load_robot_file(path, options=ImportOptions(drop_equality=True)).model
    adapter = get_engine("pybullet")
    sim = adapter.build(model, *adapter.default_configs()[0])
    rng = np.random.default_rng(4)
    try:
        for _ in range(3):
            q, v = rng.uniform(-0.5, 0.5, model.D), rng.normal(size=model.D)
            sim.set_state(q, v)
            K = metric(model, q)
            # issue 4's conformance bound is 1e-8; measured 4e-16: Featherstone's massless links are exact
            np.testing.assert_allclose(sim.mass_matrix(), K, rtol=0, atol=1e-12 * np.abs(K).max())
            np.testing.assert_allclose(sim.com_positions(), kinematics(model, q).g[:, :3, 3], rtol=0, atol=1e-12)
    finally:
        sim.close()


def test_an_unguarded_script_is_refused_in_one_line_before_any_worker(tmp_path):
    """Spawned workers import the main script again: redham.run at a script's top level says so at once."""
    import subprocess
    script = tmp_path / "unguarded.py"
    script.write_text("import redham\n\nredham.run('free-body', engines='reference-full', out='out')\n")
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 1 and not (tmp_path / "out").exists()
    assert done.stderr.strip().splitlines()[-1].endswith(
        "redham.run is called at the top level of unguarded.py:3; redham's worker processes are spawned and import "
        "the script again, so put the calls under `if __name__ == \"__main__\":` (docs/api.md)")


@pytest.mark.crosscheck
def test_pybullet_urdf_angles_round_trip_to_round_off_near_the_gimbal_lock():
    """The adapter writes each frame as URDF rpy: 1.8e-9 rad from pitch = pi/2 (ur5_gripper's wrist) the old
    arcsin-and-snap lost 1.8e-9 of the matrix, and PyBullet's mass matrix followed (1.2e-9 off)."""
    from redham.engines.pybullet import _rpy
    from redham.reduction.urdf import rpy_to_rotation
    rng = np.random.default_rng(7)
    for k in range(2000):
        r, y = rng.uniform(-np.pi, np.pi, 2)
        near_lock = np.sign(rng.normal()) * (np.pi / 2 - 10.0 ** rng.uniform(-17, -1))
        p = rng.uniform(-np.pi / 2, np.pi / 2) if k % 2 else near_lock
        R = rpy_to_rotation((r, p, y))
        # float64 round-off of a product of three rotations (measured 6.7e-16 worst over 20000 draws)
        np.testing.assert_allclose(rpy_to_rotation(_rpy(R)), R, rtol=0, atol=4e-15)
