"""Pinocchio as an outside oracle for the metric, the kinematics and Hamilton's equations.

The reference's metric ``K(q)`` must equal Pinocchio's CRBA mass matrix after
the change of velocity coordinates ``v_pin = B thetadot`` (``K = B^T M_pin
B``, see ``tests/pinocchio_oracle.py``), for the paper's spacecraft, random
trees over the joint registry and URDFs read by both sides' own parsers.
"""
from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

import pinocchio_oracle as O  # noqa: E402  (needs pinocchio)
from conftest import ALL_JOINT_TYPES, random_tree, rel_norm  # noqa: E402

from redham.reduction import lie  # noqa: E402
from redham.reduction.model import (hamilton_rhs, joint_values, kinematics, kinetic_gradient, metric,  # noqa: E402
                             potential_gradient)
from redham.reduction.urdf import load_urdf  # noqa: E402
from redham.scenarios.spacecraft import spacecraft_model  # noqa: E402

#: Metric and pose agreement.  Both sides chain O(N) 4x4 products and 6x6
#: congruences in float64 (unit roundoff 1.1e-16) on well-scaled data, so the
#: errors are O(N) x round-off; measured <= 2e-15 here, 1e-10 leaves room
#: for larger trees without hiding any modelling error (those are O(1)).
METRIC_RTOL = 1e-10
POSE_ATOL = 1e-12
#: Quantities differentiated numerically (central differences, step 1e-6):
#: truncation ~ step^2 ~ 1e-12, cancellation ~ 1e-16 / step ~ 1e-10 relative;
#: measured <= 1e-9.  1e-7 still fails any wrong term by orders of magnitude.
FD_STEP = 1e-6
FD_RTOL = 1e-7
N_CONFIGS = 10

DATA = Path(__file__).parent / "data"
#: Reference joint types with one-to-one Pinocchio joints, for the native-joint trees.
NATIVE_TREE_TYPES = ["revolute", "prismatic", "helical", "spherical", "prismatic3", "planar", "universal",
                     "revolute", "spherical", "helical"]


def _kuka_free_base() -> Path:
    pybullet_data = pytest.importorskip("pybullet_data")
    path = Path(pybullet_data.getDataPath()) / "kuka_iiwa" / "model_free_base.urdf"
    if not path.exists():
        pytest.skip(f"{path} is not shipped by this pybullet_data")
    return path


URDFS = [pytest.param(DATA / "branched_oblique.urdf", id="branched_oblique"),
         pytest.param(DATA / "merged_root.urdf", id="merged_root"),
         pytest.param("kuka", id="kuka_iiwa_free_base")]


def _urdf_path(p) -> Path:
    return _kuka_free_base() if p == "kuka" else p


def _max_metric_deviation(ref, side, rng, n=N_CONFIGS) -> float:
    worst = 0.0
    for _ in range(n):
        q = O.random_configuration(rng, ref)
        q_pin = O.configuration(side, ref, q)
        assert O.check_poses(side, ref, q, q_pin) <= POSE_ATOL, "joint frames differ from Pinocchio's"
        B = O.velocity_map(side, ref, q, q_pin)
        worst = max(worst, rel_norm(metric(ref, q), B.T @ O.mass_matrix(side, q_pin) @ B))
    return worst


# ------------------------------------------------------------------ metric

@pytest.mark.parametrize("composite", [False, True], ids=["native", "composite"])
def test_spacecraft_metric_matches_crba(composite):
    ref = spacecraft_model()
    side = O.build(ref, composite)
    if not composite:
        kinds = [side.model.joints[k].shortname() for k in side.jid]
        assert kinds[:2] == ["JointModelFreeFlyer", "JointModelSpherical"]
    assert _max_metric_deviation(ref, side, np.random.default_rng(6)) <= METRIC_RTOL


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_random_tree_metric_matches_crba_native_joints(seed):
    rng = np.random.default_rng(seed)
    ref = random_tree(rng, NATIVE_TREE_TYPES)
    assert len(set(ref.parent.tolist())) > 2, "the tree should branch"
    side = O.build(ref, composite=False)
    assert _max_metric_deviation(ref, side, rng) <= METRIC_RTOL


@pytest.mark.parametrize("jtype", ALL_JOINT_TYPES)
def test_registry_metric_matches_crbacomposite_joints(jtype):
    """Every registered type, as the root and twice in a branched tree, as a Pinocchio composite of
    1-d.o.f. joints: Pinocchio then differentiates our chart itself (B = a permutation)."""
    rng = np.random.default_rng(zlib.crc32(jtype.encode()))
    ref = random_tree(rng, [jtype, "revolute", jtype, "spherical"], root=jtype)
    side = O.build(ref, composite=True)
    assert _max_metric_deviation(ref, side, rng) <= METRIC_RTOL


@pytest.mark.parametrize("urdf", URDFS)
def test_urdf_metric_matches_pinocchio_urdf_import(urdf):
    """Our ``load_urdf`` and ``pin.buildModelFromUrdf`` (FreeFlyer root) on the same file."""
    path = _urdf_path(urdf)
    ref = load_urdf(path)
    side = O.from_urdf(ref, path)
    assert ref.total_mass == pytest.approx(sum(I.mass for I in side.model.inertias), rel=1e-14)
    assert _max_metric_deviation(ref, side, np.random.default_rng(5)) <= METRIC_RTOL


def test_pinocchio_model_must_be_built_depth_first():
    """Why the oracle builds depth-first: Pinocchio's CRBA silently assumes it.  Joints added in
    breadth-first order give a mass matrix that is wrong by O(1) (its kinetic energy is right), so
    this would catch an oracle that stopped ordering its joints."""
    rng = np.random.default_rng(1)
    ref = random_tree(rng, ["revolute"] * 9)
    assert O.depth_first(ref) != list(range(ref.N)), "the labelling must not already be depth-first"
    pm = pin.Model()
    for i, jnt in enumerate(ref.joints):   # topological, not depth-first
        parent_pose = np.eye(4) if jnt.parent < 0 else ref.joints[jnt.parent].pose
        jm = O.composite_joint(jnt.type)
        k = pm.addJoint(int(jnt.parent) + 1, jm, O.to_se3(lie.se3_inv(parent_pose) @ jnt.pose), jnt.name)
        c = lie.se3_inv(jnt.pose) @ ref.r_cm[i]
        pm.appendBodyToJoint(k, pin.Inertia(ref.bodies[i].mass, c[:3, 3].copy(),
                                            c[:3, :3] @ ref.bodies[i].inertia @ c[:3, :3].T), pin.SE3.Identity())
    naive = O.PinSide(pm, pm.createData(), list(range(1, ref.N + 1)), True)
    q = O.random_configuration(rng, ref)
    q_pin = O.configuration(naive, ref, q)
    B = O.velocity_map(naive, ref, q, q_pin)
    assert rel_norm(metric(ref, q), B.T @ O.mass_matrix(naive, q_pin) @ B) > 1e-3
    assert _max_metric_deviation(ref, O.build(ref, True), rng, 1) <= METRIC_RTOL


# ------------------------------------------------------------------ velocity conventions

def _difference_map(side, ref, q):
    """``B`` by central differences of Pinocchio's own ``difference`` along our chart's coordinate lines."""
    B = np.empty((side.model.nv, ref.D))
    for a in range(ref.D):
        e = np.zeros(ref.D)
        e[a] = FD_STEP
        B[:, a] = pin.difference(side.model, O.configuration(side, ref, q - e),
                                 O.configuration(side, ref, q + e)) / (2 * FD_STEP)
    return B


@pytest.mark.parametrize("case", ["spacecraft", "native_tree", "branched_urdf", "kuka"])
def test_velocity_map_is_the_derivative_of_pinocchio_configuration(case):
    """``v_pin = B thetadot`` is what Pinocchio's own tangent (``difference``) says the converted
    configuration's rate is: this checks the FreeFlyer (body-frame (v, w) of the root link frame =
    our free joint's ``T^Y thetadot``), Spherical (child-frame angular velocity), Planar, Universal,
    unbounded-revolute (cos, sin) conventions and our tangent maps ``T^Y`` at once."""
    rng = np.random.default_rng(3)
    if case == "spacecraft":
        ref = spacecraft_model()
        side = O.build(ref)
    elif case == "native_tree":
        ref = random_tree(rng, NATIVE_TREE_TYPES)
        side = O.build(ref)
    else:
        path = DATA / "branched_oblique.urdf" if case == "branched_urdf" else _kuka_free_base()
        ref = load_urdf(path)
        side = O.from_urdf(ref, path)
    for _ in range(3):
        q = O.random_configuration(rng, ref)
        B = O.velocity_map(side, ref, q, O.configuration(side, ref, q))
        assert rel_norm(_difference_map(side, ref, q), B) <= FD_RTOL


def test_free_and_spherical_velocity_conventions():
    """FreeFlyer: S = I6, so B's root block is exactly our T^Y; Spherical: S = [0; I3]."""
    ref = spacecraft_model()
    side = O.build(ref)
    q = O.random_configuration(np.random.default_rng(2), ref)
    q_pin = O.configuration(side, ref, q)
    S = O.motion_subspaces(side, ref, q_pin)
    np.testing.assert_allclose(S[0], np.eye(6), rtol=0, atol=1e-15)
    np.testing.assert_allclose(S[1], np.eye(6)[:, 3:], rtol=0, atol=1e-15)
    _, Ts = joint_values(ref, q)
    B = O.velocity_map(side, ref, q, q_pin)
    np.testing.assert_allclose(B[side.idx_v(0), ref.coords(0)], Ts[0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(B[side.idx_v(1), ref.coords(1)], Ts[1][3:], rtol=0, atol=1e-15)


# ------------------------------------------------------------------ Hamilton's equations

def _composite_registry_tree(seed, gravity=(0.5, -1.0, -9.81)):
    ref = random_tree(np.random.default_rng(seed), ALL_JOINT_TYPES, gravity=gravity)
    return ref, O.build(ref, composite=True)


@pytest.mark.parametrize("case", ["registry_tree", "spacecraft", "kuka"])
def test_kinetic_gradient_matches_pinocchio_energy(case):
    """Our exact ``dT/dq`` at fixed chart velocity against central differences of Pinocchio's
    kinetic energy evaluated at ``(q_pin(theta), B(theta) thetadot)``."""
    rng = np.random.default_rng(8)
    if case == "registry_tree":
        ref, side = _composite_registry_tree(4)
    elif case == "spacecraft":
        ref = spacecraft_model()
        side = O.build(ref)
    else:
        path = _kuka_free_base()
        ref = load_urdf(path)
        side = O.from_urdf(ref, path)

    def energy(q, v):
        q_pin = O.configuration(side, ref, q)
        return pin.computeKineticEnergy(side.model, side.data, q_pin, O.velocity_map(side, ref, q, q_pin) @ v)

    for _ in range(3):
        q, v = O.random_configuration(rng, ref), rng.normal(size=ref.D)
        fd = np.array([(energy(q + e, v) - energy(q - e, v)) / (2 * FD_STEP) for e in FD_STEP * np.eye(ref.D)])
        assert rel_norm(kinetic_gradient(ref, kinematics(ref, q), v), fd) <= FD_RTOL


def test_potential_gradient_matches_pinocchio_gravity():
    """``dV/dq`` is exact on both sides: round-off tolerance (see METRIC_RTOL)."""
    ref, side = _composite_registry_tree(5)
    rng = np.random.default_rng(9)
    for _ in range(N_CONFIGS):
        q = O.random_configuration(rng, ref)
        q_pin = O.configuration(side, ref, q)
        B = O.velocity_map(side, ref, q, q_pin)
        g = pin.computeGeneralizedGravity(side.model, side.data, q_pin)
        assert rel_norm(potential_gradient(ref, kinematics(ref, q)), B.T @ g) <= METRIC_RTOL


@pytest.mark.parametrize("seed", [21, 22, 23])
def test_hamilton_rhs_matches_pinocchio_aba(seed):
    """``pdot`` of our ``hamilton_rhs`` against Pinocchio's forward dynamics.

    With composite joints (q_pin = theta, v_pin = P thetadot, P a permutation) the momentum is
    ``p = P^T M v_pin``, so along the motion ``pdot = P^T (Mdot v_pin + M a)`` with ``a`` from
    ``pin.aba`` (zero torque, gravity on) and ``Mdot v_pin`` by central differences of Pinocchio's
    CRBA along ``v_pin``.  (Pinocchio's ``computeCoriolisMatrix`` is not usable as an oracle here:
    for joints whose motion subspace depends on q, composites and Universal, its ``C v`` differs
    from RNEA's ``nle - g``; stack-of-tasks/pinocchio issue 2053.)
    """
    ref, side = _composite_registry_tree(seed)
    m, d = side.model, side.data
    rng = np.random.default_rng(seed)
    for _ in range(3):
        q, v = O.random_configuration(rng, ref), rng.normal(size=ref.D)
        q_pin = O.configuration(side, ref, q)
        P = O.velocity_map(side, ref, q, q_pin)
        v_pin = P @ v
        qdot, pdot = hamilton_rhs(ref, q, metric(ref, q) @ v)
        np.testing.assert_allclose(qdot, v, rtol=1e-10, atol=1e-12, err_msg="qdot = K^-1 p")
        a = pin.aba(m, d, q_pin, v_pin, np.zeros(m.nv))
        Mdot_v = (O.mass_matrix(side, pin.integrate(m, q_pin, FD_STEP * v_pin))
                  - O.mass_matrix(side, pin.integrate(m, q_pin, -FD_STEP * v_pin))) @ v_pin / (2 * FD_STEP)
        assert rel_norm(pdot, P.T @ (Mdot_v + O.mass_matrix(side, q_pin) @ a)) <= FD_RTOL
