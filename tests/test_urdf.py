"""URDF import: what ``load_urdf`` builds, and every input it must refuse with a message naming the problem."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from redham.reduction import lie
from redham.reduction.model import body_twists, com_body_twists, kinematics, validate_inertia
from redham.reduction.link_tree import REPAIR_MARGIN, nearest_valid_inertia, triangle_violation
from redham.reduction.urdf import import_urdf, load_urdf, rpy_to_rotation
from redham.scenarios.urdf_robot import (ANGLE_RANGE, LENGTH_RANGE, LINEAR_RATE_RANGE, MOVING_BODY_MIN, RATE_RANGE,
                                         urdf_scenario)

DATA = Path(__file__).parent / "data"
#: Quantities computed by the same few float64 operations on both sides: round-off only.
EXACT = 1e-13


def _link(name, mass=1.0, inertia="0.1 0 0 0.1 0 0.1", xyz="0 0 0", rpy="0 0 0"):
    ixx, ixy, ixz, iyy, iyz, izz = inertia.split()
    return (f'<link name="{name}"><inertial><origin xyz="{xyz}" rpy="{rpy}"/><mass value="{mass}"/>'
            f'<inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" iyz="{iyz}" izz="{izz}"/>'
            f'</inertial></link>')


def _joint(name, parent, child, jtype="revolute", xyz="0 0 0", rpy="0 0 0", axis="0 0 1"):
    ax = "" if axis is None else f'<axis xyz="{axis}"/>'
    return (f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}" rpy="{rpy}"/>{ax}</joint>')


def _robot(*parts, name="r"):
    return f'<?xml version="1.0"?><robot name="{name}">{"".join(parts)}</robot>'


def _kuka(name):
    pybullet_data = pytest.importorskip("pybullet_data")
    path = Path(pybullet_data.getDataPath()) / "kuka_iiwa" / name
    if not path.exists():
        pytest.skip(f"{path} is not shipped by this pybullet_data")
    return path


ARM = _robot(_link("base"), _joint("j1", "base", "arm"), _link("arm"))

REFUSED = {
    "unparseable XML": (ARM[:-12], ["not well-formed XML"]),
    "not a robot": ("<model/>", ["not <robot>"]),
    "zero-mass moving link": (_robot(_link("base"), _joint("j1", "base", "arm"), _link("arm", mass=0)),
                              ["'arm'", "zero mass"]),
    "negative mass": (_robot(_link("base"), _joint("j1", "base", "arm"), _link("arm", mass=-1)),
                      ["'arm'", "negative mass"]),
    "massless cluster": (_robot(_link("base"), _joint("j1", "base", "arm"), '<link name="arm"/>',
                                _joint("f", "arm", "tip", "fixed"), '<link name="tip"/>'),
                         ["'arm'", "zero mass", "'tip'"]),
    "mass 0 with inertia, alone": (_robot(_link("base"), _joint("j0", "base", "arm"), _link("arm", mass=0),
                                          _joint("j1", "base", "x"), _link("x")),
                                   ["'arm'", "zero mass"]),
    "two parents": (_robot(_link("a"), _link("b"), _link("c"), _joint("j1", "a", "b"), _joint("j2", "b", "c"),
                           _joint("j3", "a", "c")), ["'c'", "two parents"]),
    "cycle through the root": (_robot(_link("a"), _link("b"), _joint("j1", "a", "b"), _joint("j2", "b", "a")),
                               ["cycle"]),
    "cycle apart from the root": (_robot(_link("a"), _link("b"), _link("c"), _joint("j1", "a", "b"),
                                         _joint("j2", "c", "b2"), _link("b2"), _joint("j3", "b2", "c")),
                                  ["cycle", "'b2'", "'c'"]),
    "self loop": (_robot(_link("a"), _joint("j1", "a", "a")), ["'j1'", "cycle"]),
    "missing child link": (_robot(_link("base"), _joint("j1", "base", "ghost")), ["'j1'", "child link 'ghost'"]),
    "missing parent link": (_robot(_link("arm"), _joint("j1", "ghost", "arm")), ["'j1'", "parent link 'ghost'"]),
    "two roots": (_robot(_link("a"), _link("b")), ["several root links", "'a'", "'b'"]),
    "inertia not positive definite": (_robot(_link("base"), _joint("j1", "base", "arm"),
                                             _link("arm", inertia="0.1 0.2 0 0.1 0 0.1")),
                                      ["link 'arm'", "not positive definite"]),
    "triangle inequality": (_robot(_link("base"), _joint("j1", "base", "arm"), _link("arm", inertia="0.1 0 0 0.1 0 0.3")),
                            ["link 'arm'", "triangle inequality"]),
    "bad inertia of a merged link": (_robot(_link("base"), _joint("j1", "base", "arm"), _link("arm"),
                                            _joint("f", "arm", "tip", "fixed"), _link("tip", inertia="1 0 0 1 0 -1")),
                                     ["link 'tip'", "not positive definite"]),
    "unknown joint type": (_robot(_link("base"), _joint("j1", "base", "arm", "hinge"), _link("arm")),
                           ["'j1'", "unknown type 'hinge'"]),
    "planar joint with a zero axis": (_robot(_link("base"), _joint("j1", "base", "arm", "planar", axis="0 0 0"),
                                             _link("arm")), ["'j1'", "zero axis"]),
    "zero axis": (_robot(_link("base"), _joint("j1", "base", "arm", axis="0 0 0"), _link("arm")),
                  ["'j1'", "zero axis"]),
    "axis with two numbers": (_robot(_link("base"), _joint("j1", "base", "arm", axis="0 1"), _link("arm")),
                              ["'j1'", "<axis xyz>", "needs 3"]),
    "origin not numbers": (_robot(_link("base"), _joint("j1", "base", "arm", xyz="a b c"), _link("arm")),
                           ["'j1'", "<origin xyz>"]),
    "missing mass": (_robot(_link("base"), _joint("j1", "base", "arm"),
                            '<link name="arm"><inertial><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>'
                            '</inertial></link>'), ["'arm'", "no <mass>"]),
    "missing inertia": (_robot(_link("base"), _joint("j1", "base", "arm"),
                               '<link name="arm"><inertial><mass value="1"/></inertial></link>'),
                        ["'arm'", "no <inertia>"]),
    "missing inertia entry": (_robot(_link("base"), _joint("j1", "base", "arm"),
                                     '<link name="arm"><inertial><mass value="1"/>'
                                     '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0"/></inertial></link>'),
                              ["'arm'", "<inertia izz> is missing"]),
    "duplicate link": (_robot(_link("a"), _link("a")), ["'a'", "defined twice"]),
    "mimic joint": (_robot(_link("base"), _joint("j1", "base", "arm"), _link("arm"),
                           _joint("j2", "arm", "b", axis="1 0 0").replace("</joint>", '<mimic joint="j1"/></joint>'),
                           _link("b")), ["'j2'", "<mimic>"]),
}


@pytest.mark.parametrize("source, expected", list(REFUSED.values()), ids=list(REFUSED))
def test_refused_inputs_name_the_problem(source, expected):
    with pytest.raises(ValueError) as err:
        load_urdf(source)
    for fragment in expected:
        assert fragment in str(err.value), str(err.value)


def test_nothing_moves_with_a_fixed_base():
    src = _robot(_link("base"), _joint("f", "base", "arm", "fixed"), _link("arm"))
    load_urdf(src)   # a free base moves
    with pytest.raises(ValueError, match="nothing moves"):
        load_urdf(src, base="fixed")


def test_unknown_base_and_unreadable_file():
    with pytest.raises(ValueError, match="base must be"):
        load_urdf(ARM, base="planar-ish")
    with pytest.raises(ValueError, match="no_such.urdf: cannot read"):
        load_urdf(DATA / "no_such.urdf")


def test_kuka_with_massless_root_is_refused_naming_the_link():
    """pybullet_data's ``kuka_iiwa/model.urdf`` gives its base mass 0 (PyBullet's 'static')."""
    path = _kuka("model.urdf")
    with pytest.raises(ValueError, match=r"model\.urdf: link 'lbr_iiwa_link_0' has zero mass"):
        load_urdf(path)
    m = load_urdf(path, base="fixed")          # welded to the world, its mass does not matter
    assert m.N == 7 and m.D == 7 and (m.parent == np.arange(-1, 6)).all()
    np.testing.assert_array_equal(m.gravity, [0, 0, -9.81])


def test_kuka_free_base_loads():
    m = load_urdf(_kuka("model_free_base.urdf"))
    assert [b.name for b in m.bodies] == [f"lbr_iiwa_link_{k}" for k in range(8)]
    assert [j.name for j in m.joints] == ["root_joint"] + [f"lbr_iiwa_joint_{k}" for k in range(1, 8)]
    assert m.D == 13 and m.joints[0].type.name == "free"
    np.testing.assert_array_equal(m.gravity, 0.0)
    assert m.total_mass == pytest.approx(17.6, rel=1e-15)


def test_rpy_is_the_urdf_fixed_axis_convention():
    """Against the closed form of R_Z(y) R_Y(p) R_X(r) written out entry by entry (URDF/ROS)."""
    r, p, y = 0.3, -0.7, 1.1
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                  [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                  [-sp, cp * sr, cp * cr]])
    np.testing.assert_allclose(rpy_to_rotation((r, p, y)), R, rtol=0, atol=EXACT)
    np.testing.assert_allclose(rpy_to_rotation((np.pi / 2, 0, 0)) @ [0, 1, 0], [0, 0, 1], rtol=0, atol=EXACT)


def test_single_link_keeps_its_inertial_frame():
    J = "0.3 0.02 -0.01 0.25 0.03 0.35"
    m = load_urdf(_robot(_link("base", mass=2.5, inertia=J, xyz="0.1 -0.2 0.3", rpy="0.3 -0.2 0.5")),
                  free_chart="XYZ")
    (b,) = m.bodies
    v = [float(x) for x in J.split()]
    np.testing.assert_array_equal(b.inertia, [[v[0], v[1], v[2]], [v[1], v[3], v[4]], [v[2], v[4], v[5]]])
    np.testing.assert_allclose(b.com_pose, lie.se3(rpy_to_rotation((0.3, -0.2, 0.5)), (0.1, -0.2, 0.3)),
                               rtol=0, atol=EXACT)
    np.testing.assert_array_equal(b.link_pose, np.eye(4))
    np.testing.assert_array_equal(m.joints[0].pose, np.eye(4))
    assert m.coordinate_names == tuple(f"root_joint.{c}" for c in ("x", "y", "z", "thetaX", "thetaY", "thetaZ"))


def test_joint_frames_axes_and_coordinate_order():
    m = load_urdf(DATA / "branched_oblique.urdf")
    assert [j.name for j in m.joints] == ["root_joint", "shoulder", "elbow", "slide", "left_hip", "left_knee"]
    assert [b.name for b in m.bodies] == ["base", "upper", "fore", "slider", "left", "left_tip"]
    assert m.D == 11
    shoulder = m.joints[m.joint_index("shoulder")]
    np.testing.assert_allclose(shoulder.type.params["axis"], np.array([1, 2, -0.5]) / np.sqrt(5.25), rtol=0, atol=EXACT)
    np.testing.assert_allclose(shoulder.pose, lie.se3(rpy_to_rotation((0.1, 0.2, -0.3)), (0.1, 0.2, 0.3)),
                               rtol=0, atol=EXACT)
    assert m.joints[m.joint_index("slide")].type.name == "prismatic"
    assert m.joints[m.joint_index("elbow")].type.name == "revolute"     # continuous
    # The slide's parent is the 'tool' link, merged into 'fore': its joint frame chains through tool_mount.
    X_upper = lie.se3(rpy_to_rotation((0.1, 0.2, -0.3)), (0.1, 0.2, 0.3))
    X_fore = X_upper @ lie.se3(rpy_to_rotation((0.5, 0, 0.2)), (0, 0.3, 0))
    X_tool = X_fore @ lie.se3(rpy_to_rotation((-0.3, 0.4, 0.9)), (0.01, 0.25, 0.03))
    X_slider = X_tool @ lie.se3(rpy_to_rotation((0.2, -0.1, 0.4)), (0, 0.05, 0.04))
    slide = m.joints[m.joint_index("slide")]
    assert m.bodies[slide.parent].name == "fore"
    np.testing.assert_allclose(slide.pose, X_slider, rtol=0, atol=EXACT)
    np.testing.assert_allclose(m.bodies[m.body_index("fore")].link_pose, X_fore, rtol=0, atol=EXACT)


def test_fixed_joints_merge_mass_com_and_inertia():
    """The merged body moves like its parts welded together: its kinetic energy for any rigid twist is
    the sum of the parts' ``m |v_c|^2 / 2 + w^T J w / 2``, each part in its own inertial frame."""
    m = load_urdf(DATA / "merged_root.urdf")
    assert [b.name for b in m.bodies] == ["footprint", "carriage", "hand"]
    carriage = m.bodies[1]
    assert carriage.mass == pytest.approx(1.6, rel=1e-15)
    # Parts of the carriage cluster at q = 0: (mass, world inertial frame, inertia in it).
    X_carriage = lie.se3(rpy_to_rotation((0, 0, 0.3)), (0, 0, 0.4)) @ lie.se3(p=(0.1, 0, 0.3))
    X_plate = X_carriage @ lie.se3(rpy_to_rotation((0.7, 0, -0.2)), (0.05, 0.1, 0))
    parts = [(1.0, X_carriage, np.diag([0.01, 0.012, 0.008])),
             (0.6, X_plate @ lie.se3(rpy_to_rotation((0, 0.4, 0)), (0, 0.02, 0.01)),
              np.array([[0.004, 0.0005, 0], [0.0005, 0.003, 0], [0, 0, 0.005]]))]
    com = sum(mk * F[:3, 3] for mk, F, _ in parts) / 1.6
    np.testing.assert_allclose(carriage.com_pose[:3, 3], com, rtol=0, atol=EXACT)
    np.testing.assert_allclose(carriage.link_pose, X_carriage, rtol=0, atol=EXACT)
    rng = np.random.default_rng(0)
    kin = kinematics(m, np.zeros(m.D))
    for _ in range(5):
        v = rng.normal(size=m.D)                # base, lift and wrist all moving
        V = body_twists(m, kin, v)[1]           # spatial twist of the carriage (world, about the origin)
        vel, w = V[:3], V[3:]
        expected = sum(0.5 * mk * np.sum((vel + np.cross(w, F[:3, 3])) ** 2)
                       + 0.5 * (F[:3, :3].T @ w) @ Jk @ (F[:3, :3].T @ w) for mk, F, Jk in parts)
        Vb = com_body_twists(m, kin, v)[1]
        assert 0.5 * Vb @ m.h[1] @ Vb == pytest.approx(expected, rel=EXACT)
    # A rigid twist of the whole base cluster: footprint (massless) + torso.
    torso_F = lie.se3(rpy_to_rotation((0, 0, 0.3)), (0, 0, 0.4)) @ lie.se3(rpy_to_rotation((0.1, 0.2, 0.3)),
                                                                           (0.02, 0.01, 0.1))
    Jt = np.array([[0.20, 0.01, 0.005], [0.01, 0.25, -0.01], [0.005, -0.01, 0.15]])
    np.testing.assert_allclose(m.bodies[0].com_pose, torso_F, rtol=0, atol=EXACT)   # one massive part: its frame
    np.testing.assert_array_equal(m.bodies[0].inertia, Jt)


def test_general_merge_inertia_parallel_axis():
    """Two massive links welded with a rotated offset: inertia about the combined COM in the head's axes."""
    src = _robot(_link("a", mass=2.0, inertia="0.2 0.01 0 0.3 0.02 0.25", xyz="0.1 0 0", rpy="0.2 0 0"),
                 _joint("f", "a", "b", "fixed", xyz="0 0.5 0", rpy="0 0 0.6"),
                 _link("b", mass=1.0, inertia="0.05 0 0.01 0.04 0 0.06", xyz="0 0.1 0.2", rpy="0 0.3 0"))
    (body,) = load_urdf(src).bodies
    Fa = lie.se3(rpy_to_rotation((0.2, 0, 0)), (0.1, 0, 0))
    Fb = lie.se3(rpy_to_rotation((0, 0, 0.6)), (0, 0.5, 0)) @ lie.se3(rpy_to_rotation((0, 0.3, 0)), (0, 0.1, 0.2))
    Ja = np.array([[0.2, 0.01, 0], [0.01, 0.3, 0.02], [0, 0.02, 0.25]])
    Jb = np.array([[0.05, 0, 0.01], [0, 0.04, 0], [0.01, 0, 0.06]])
    c = (2.0 * Fa[:3, 3] + 1.0 * Fb[:3, 3]) / 3.0
    # Independent: second moments of the parts about c, world axes (head 'a' link frame = world here).
    expected = np.zeros((3, 3))
    for mk, F, Jk in ((2.0, Fa, Ja), (1.0, Fb, Jb)):
        d = F[:3, 3] - c
        expected += F[:3, :3] @ Jk @ F[:3, :3].T + mk * (np.eye(3) * (d @ d) - np.outer(d, d))
    assert body.mass == 3.0
    np.testing.assert_allclose(body.com_pose, lie.se3(p=c), rtol=0, atol=EXACT)
    np.testing.assert_allclose(body.inertia, expected, rtol=0, atol=EXACT)


def test_fixed_base_drops_the_root_cluster():
    m = load_urdf(DATA / "merged_root.urdf", base="fixed")
    assert [b.name for b in m.bodies] == ["carriage", "hand"]
    assert m.parent.tolist() == [-1, 0] and m.D == 2
    lift = m.joints[0]
    np.testing.assert_allclose(lift.pose, lie.se3(rpy_to_rotation((0, 0, 0.3)), (0, 0, 0.4)) @ lie.se3(p=(0.1, 0, 0.3)),
                               rtol=0, atol=EXACT)
    np.testing.assert_array_equal(load_urdf(DATA / "merged_root.urdf", base="fixed", gravity=(0, 0, 0)).gravity, 0)


def test_string_and_file_give_the_same_model():
    path = DATA / "branched_oblique.urdf"
    a, b = load_urdf(path), load_urdf(path.read_text())
    q = np.random.default_rng(1).uniform(-1, 1, a.D)
    np.testing.assert_array_equal(kinematics(a, q).g, kinematics(b, q).g)


def test_joints_listed_before_their_parents():
    """URDF order that is not topological: the model orders parents first (documented)."""
    src = _robot(_link("base"), _link("a"), _link("b"), _joint("jb", "a", "b", axis="1 0 0"), _joint("ja", "base", "a"))
    m = load_urdf(src, base="fixed")
    assert [j.name for j in m.joints] == ["ja", "jb"]
    assert m.parent.tolist() == [-1, 0]


def test_massless_leaf_merged_and_dynamics_ignored():
    src = _robot(_link("base"), _joint("j1", "base", "arm").replace("</joint>", '<dynamics damping="0.3" friction="1"/></joint>'),
                 _link("arm"), _joint("f", "arm", "sensor", "fixed"), '<link name="sensor"/>')
    m = load_urdf(src)
    assert [b.name for b in m.bodies] == ["base", "arm"] and m.total_mass == 2.0


def test_floating_joint_under_a_world_link_is_the_free_base(rng):
    """ROS convention: a massless root named 'world' is the ground; a floating joint gives the free base."""
    from redham.reduction.model import metric
    arm = (_link("base", 2.0, "0.3 0.01 0 0.2 0.02 0.25", xyz="0.1 0 0"),
           _joint("j1", "base", "arm", xyz="0 0.2 0", axis="1 0 0"), _link("arm"))
    free = load_urdf(_robot(*arm), base="free")
    world = load_urdf(_robot(_link("world", mass=0.0, inertia="0 0 0 0 0 0"),
                             _joint("float", "world", "base", "floating"), *arm), base="free")
    assert [j.type.name for j in world.joints] == ["free", "revolute"]
    assert not np.any(world.gravity)
    for _ in range(3):
        q = rng.uniform(-1, 1, free.D)
        np.testing.assert_allclose(metric(world, q), metric(free, q), atol=1e-14)


def test_planar_joint_moves_in_the_plane_normal_to_its_axis(rng):
    from redham.reduction.model import kinematics
    m = load_urdf(_robot(_link("base"), _joint("p", "base", "arm", "planar", xyz="0 0 1", axis="1 0 0"),
                         _link("arm", xyz="0.2 0 0")), base="fixed")
    assert m.joints[0].type.name == "planar"
    q = np.array([0.3, -0.4, 0.7])
    moved = kinematics(m, q).g[0, :3, 3] - kinematics(m, np.zeros(3)).g[0, :3, 3]
    assert abs(moved[0]) < 1e-14          # no motion along the axis (the plane's normal)
    assert np.linalg.norm(moved) > 0.1


def test_planar_base_keeps_the_first_joint_symmetry():
    from redham.reduction.symmetry import check_gravity_invariant, first_joint_algebra
    m = load_urdf(_robot(_link("base"), _joint("j1", "base", "arm"), _link("arm")), base="planar")
    assert m.joints[0].type.name == "planar"
    np.testing.assert_allclose(m.gravity, [0, 0, -9.81])
    check_gravity_invariant(m, first_joint_algebra(m))      # gravity normal to the plane: no error


# --------------------------------------------------------------------------- vendor realities (opt-ins)

def _vendor(rel: str) -> Path:
    pybullet_data = pytest.importorskip("pybullet_data")
    path = Path(pybullet_data.getDataPath()) / rel
    if not path.exists():
        pytest.skip(f"{path} is not shipped by this pybullet_data")
    return path


def test_nearest_valid_inertia_reaches_the_spectral_lower_bound(rng):
    """Any symmetric Y with eigenvalues obeying A + B >= C is at least the distance of the eigenvalue vector
    from that half-space away (Hoffman-Wielandt: ||X - Y||_F >= ||lambda(X) - lambda(Y)||), i.e.
    (C - A - B) / sqrt(3); the repair reaches that bound, so it is the nearest, and is valid."""
    for _ in range(20):
        U = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        a, b = rng.uniform(0.1, 1.0, 2)
        c = (a + b) * rng.uniform(1.001, 1.05)
        X = U @ np.diag([a, b, c]) @ U.T
        Y = nearest_valid_inertia(X)
        validate_inertia("repaired", 1.0, Y)
        # the bound, plus the repair's margin (REPAIR_MARGIN of C) and float64 round-off
        assert abs(np.linalg.norm(Y - X) - (c - a - b) / np.sqrt(3)) <= REPAIR_MARGIN * c + 1e-13
        assert triangle_violation(Y) <= -0.5 * REPAIR_MARGIN       # strictly inside, for the engines' own tests
        assert np.allclose(np.linalg.eigh(Y)[1] @ np.diag(np.linalg.eigvalsh(Y)) @ np.linalg.eigh(Y)[1].T, Y)


def test_repair_inertia_is_an_opt_in_that_states_each_change():
    path = _vendor("mini_cheetah/mini_cheetah.urdf")
    with pytest.raises(ValueError, match=r"thigh_fr'.*by 4\.21%.*--repair-inertia replaces it"):
        import_urdf(path)
    got = import_urdf(path, repair_inertia=True)
    assert len(got.changes) == 4 and all("inertia repaired" in c and "axes kept" in c for c in got.changes)
    assert {c.split("'")[1] for c in got.changes} == {"thigh_fr", "thigh_fl", "thigh_hr", "thigh_hl"}


def test_repair_inertia_refuses_what_is_no_rounding():
    with pytest.raises(ValueError, match=r"'neck'.*by 80\.00%.*up to 5%; this one is no rounding"):
        import_urdf(_vendor("spherical_joint_limit.urdf"), repair_inertia=True)
    # xarm6: link2 (0.74 %) is repaired, link3 (13 %) is not a rounding
    with pytest.raises(ValueError, match=r"'link3'.*by 13\.46%.*no rounding"):
        import_urdf(_vendor("xarm/xarm6_robot.urdf"), repair_inertia=True)
    with pytest.raises(ValueError, match=r"'link2'.*by 0\.74%.*--repair-inertia replaces it"):
        import_urdf(_vendor("xarm/xarm6_robot.urdf"))


def test_mimic_joints_refused_with_advice_or_independent():
    path = _vendor("franka_panda/panda.urdf")
    with pytest.raises(ValueError, match=r"'panda_finger_joint2': <mimic> couples it to joint "
                                         r"'panda_finger_joint1'.*--mimic-independent.*1 more d\.o\.f\."):
        import_urdf(path, base="fixed", repair_inertia=True)
    got = import_urdf(path, base="fixed", repair_inertia=True, mimic="independent")
    assert got.model.D == 9                     # 7 arm joints and both fingers, each its own coordinate
    assert any("panda_finger_joint2" in c and "independent joint" in c for c in got.changes)
    # panda_link8 (mass 0, a placeholder inertia) merges into the physical panda_link7: nothing to repair
    assert not any("panda_link8" in c for c in got.changes)


def test_lenient_xml_is_an_opt_in_and_says_what_to_fix():
    doc = _robot(_link("base"), _joint("j1", "base", "arm"), _link("arm"))
    with pytest.raises(ValueError, match=r"declaration is not at the start of the file \(3 whitespace character"
                                         r"\(s\) before it\): delete them, or pass --lenient-xml"):
        import_urdf("\n\n " + doc)
    with pytest.raises(ValueError, match=r"ends in 2 NUL byte\(s\) after the document.*--lenient-xml"):
        import_urdf(doc + "\r\n\0\0")
    got = import_urdf("\n\n " + doc + "\r\n\0\0", lenient_xml=True)
    assert got.model.D == 7 and len(got.changes) == 2
    assert "removed 3 whitespace" in got.changes[0] and "removed 2 NUL" in got.changes[1]
    humanoid = _vendor("humanoid/humanoid.urdf")
    with pytest.raises(ValueError, match=r"humanoid\.urdf: the file ends in 1 NUL byte"):
        import_urdf(humanoid)
    assert import_urdf(humanoid, lenient_xml=True).changes == ("humanoid.urdf: removed 1 NUL byte(s) at the end "
                                                                "of the file",)
    with pytest.raises(ValueError, match=r"biped2d_pybullet\.urdf: the XML declaration is not at the start"):
        import_urdf(_vendor("biped/biped2d_pybullet.urdf"))


def test_an_undefined_world_parent_is_the_world():
    """Drake's files hang a robot from a ``world`` link they do not define."""
    m = load_urdf(_robot(_joint("weld", "world", "base", "fixed"), _link("base"), _joint("j1", "base", "arm"),
                         _link("arm")))
    assert m.D == 1 and [b.name for b in m.bodies] == ["arm"]


# --------------------------------------------------------------------------- the default excitation

def test_default_excitation_is_seeded_moves_every_body_and_respects_limits():
    path = DATA / "merged_root.urdf"
    a, b, c = urdf_scenario(path), urdf_scenario(path, seed=0), urdf_scenario(path, seed=1)
    assert np.array_equal(a.q0, b.q0) and np.array_equal(a.v0, b.v0)
    assert not np.array_equal(a.v0, c.v0)
    model = a.model
    rec = a.params["initial_state"]
    assert rec["seed"] == 0 and rec["every_body_moves"] and rec["kinetic_energy_J"] > 0
    speeds = np.linalg.norm(com_body_twists(model, kinematics(model, a.q0), a.v0), axis=1)
    assert speeds.min() >= MOVING_BODY_MIN and rec["slowest_body_twist_norm"] == pytest.approx(speeds.min())
    names = model.coordinate_names
    assert np.all(a.q0[:6] == 0)                               # the base at the world identity
    assert 0.0 <= a.q0[names.index("lift.displacement")] <= LENGTH_RANGE                  # inside the file's <limit lower="0" upper="0.5">
    angular = np.concatenate([np.any(j.type.basis[:, 3:] != 0, axis=1) for j in model.joints])
    assert np.all(np.abs(a.q0[6:][angular[6:]]) <= ANGLE_RANGE)
    mags = np.abs(a.v0)
    assert np.all((mags[angular] >= RATE_RANGE[0]) & (mags[angular] <= RATE_RANGE[1]))
    assert np.all((mags[~angular] >= LINEAR_RATE_RANGE[0]) & (mags[~angular] <= LINEAR_RATE_RANGE[1]))


def test_at_rest_and_a_given_state_are_not_drawn():
    path = DATA / "merged_root.urdf"
    rest = urdf_scenario(path, at_rest=True)
    assert not rest.q0.any() and not rest.v0.any() and rest.params["initial_state"]["how"] == "at rest (--at-rest)"
    n = rest.model.D - 6
    given = urdf_scenario(path, joint_rates=[0.1] * n)
    assert given.params["initial_state"]["seed"] is None and "given (--joint-rates" in given.params["initial_state"]["how"]
