"""The corpus script's rules (benchmarks/robot_corpus.py): how a refusal is classed and which bases a file gets.

The refusal lines are the ones the installed engines' parsers gave on pybullet_data's MJCF and Drake's SDFs
(docs/robots.md); none may fall through to *unclassified*.  No engine is loaded.
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

_SPEC = importlib.util.spec_from_file_location(
    "robot_corpus", Path(__file__).resolve().parents[1] / "benchmarks" / "robot_corpus.py")
corpus = importlib.util.module_from_spec(_SPEC)
sys.modules["robot_corpus"] = corpus        # its dataclasses look their module up
_SPEC.loader.exec_module(corpus)

MUJOCO = "MuJoCo 4.0.1 does not compile it: "


@pytest.mark.parametrize("line, kind, says", [
    ("hopper.xml (MJCF): " + MUJOCO + "XML Error: global coordinates no longer supported. To convert existing "
     "models, load and save them in MuJoCo 2.3.3 or older; Element 'compiler', line 2", "legitimate", "2.3.3"),
    ("humanoid_symmetric.xml (MJCF): " + MUJOCO + "Error: material 'geom' not found in geom 0; Element name "
     "'torso1', id 0, line 18", "legitimate", "does not define"),
    ("ground.xml (MJCF): " + MUJOCO + "Error: joint 'left_hip_y' not found in tendon 0, wrap 0; Element name "
     "'left_hip_y', id 0, line 30", "legitimate", "does not define"),
    ("ground_plane.xml (MJCF): " + MUJOCO + "Error: plane size(3) must be positive; Element name 'floor', id 0, "
     "line 3", "legitimate", "plane"),
    ("half_cheetah.xml (MJCF): " + MUJOCO + "XML Error: required attribute missing: 'pos'; Element 'inertial', "
     "line 61", "legitimate", "requires"),
    ("swimmer.xml (MJCF): " + MUJOCO + "XML Error: Schema violation: unrecognized attribute: 'collision'; Element "
     "'option', line 3", "legitimate", "schema"),
    ("humanoid_fixed.xml (MJCF): " + MUJOCO + "XML Error: invalid keyword: 'fixed'; Element 'joint', line 25",
     "legitimate", "never had"),
    ("warehouse.sdf (SDF): nothing moves: every link is welded to the world", "legitimate", "static"),
    ("loop.xml (MJCF): 1 equality constraint (weld0): equality constraints couple or close chains; the reference "
     "is an open chain; remove them to validate the open chain", "limitation", "open chain"),
    ("gears.sdf (SDF): 1 constraint(s) (couplers, gearbox joints or Drake constraints): they couple joints",
     "limitation", "open chain"),
])
def test_each_mjcf_and_sdf_refusal_is_classed(line, kind, says):
    got_kind, what = corpus.classify(line)
    assert (got_kind, says in what) == (kind, True), what


def _robot(name: str) -> corpus.Robot:
    return corpus.Robot("src", Path("/r"), Path("/r") / name, "mjcf")


def test_several_jointless_roots_are_validated_on_a_fixed_base_only():
    free = {"status": "refused", "line": "planar_gripper.sdf (SDF): 2 links have no joint (a, b): one free base "
                                         "only; weld them with --base fixed or give them joints"}
    assert corpus.bases_for(_robot("planar_gripper.sdf"), free) == ["fixed"]


def test_a_file_held_by_its_own_joints_gets_one_row_and_an_arm_on_a_free_base_two():
    held = {"status": "validated", "joint_types": ["prismatic", "revolute"]}
    floating = {"status": "validated", "joint_types": ["free", "revolute"]}
    assert corpus.bases_for(_robot("inverted_pendulum.xml"), held) == ["free"]
    assert corpus.bases_for(_robot("inverted_pendulum.xml"), floating) == ["free", "fixed"]
    assert corpus._base_cell({"base": "free", **held}) == "the file's"
    assert corpus._base_cell({"base": "free", **floating}) == "free"
