"""A user-registered joint type (docs/joint_types.md's worked example) end to end."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from redham.reduction import joints as J

ROOT = Path(__file__).resolve().parents[1]
REDHAM = Path(sys.executable).with_name("redham")

URDF = """<robot name="skewbot">
  <link name="base"><inertial><mass value="3"/><inertia ixx="0.05" iyy="0.06" izz="0.07" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="hip" type="skew_universal"><origin xyz="0 0 0.2" rpy="0.1 0 0"/><parent link="base"/><child link="leg"/></joint>
  <link name="leg"><inertial><origin xyz="0 0 0.15"/><mass value="1"/><inertia ixx="0.01" iyy="0.012" izz="0.004" ixy="0.001" ixz="0" iyz="0"/></inertial></link>
  <joint name="knee" type="revolute"><origin xyz="0 0 0.3"/><axis xyz="0 1 0"/><parent link="leg"/><child link="shin"/><limit effort="1" velocity="1" lower="-1" upper="1"/></joint>
  <link name="shin"><inertial><origin xyz="0 0 0.1"/><mass value="0.5"/><inertia ixx="0.004" iyy="0.004" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>
</robot>"""


def _env():
    env = dict(os.environ)
    env["REDHAM_PLUGINS"] = "skew_universal"
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "docs" / "examples"), env.get("PYTHONPATH")]))
    return env


def test_the_example_is_registered_and_is_a_product_of_subgroups():
    jt = J.joint_type("skew_universal")
    assert jt.dof == 2 and not jt.is_subgroup
    assert all(J.algebra_is_closed(f.basis) for f in jt.factors)
    np.testing.assert_allclose(jt.basis[1, 3:], [0.5, np.sqrt(3) / 2, 0], atol=1e-15)


@pytest.mark.crosscheck
def test_redham_list_shows_it_for_every_engine():
    out = subprocess.run([str(REDHAM), "list"], env=_env(), capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    line = next(ln for ln in out.stdout.splitlines() if ln.strip().startswith("skew_universal"))
    assert "SO(2)_1 x SO(2)_2" in line


@pytest.mark.crosscheck
@pytest.mark.parametrize("engines", ["reference-reduced,reference-full,mujoco"])
def test_validate_runs_a_urdf_that_uses_it(tmp_path, engines):
    urdf = tmp_path / "skewbot.urdf"
    urdf.write_text(URDF)
    out_dir = tmp_path / "out"
    res = subprocess.run([str(REDHAM), "validate", str(urdf), "--joint-positions", "0.2", "-0.3", "0.4",
                          "--joint-rates", "0.5", "0.4", "-0.6", "--base-twist", "0", "0", "0", "0.1", "0", "0",
                          "--duration", "0.5", "--engines", engines, "--out", str(out_dir)],
                         env=_env(), capture_output=True, text=True, timeout=300)
    assert res.returncode in (0, 1), res.stderr
    summary = json.loads((out_dir / "summary.json").read_text())
    assert [j["type"] for j in summary["model"]["joints"]] == ["free", "skew_universal", "revolute"]
    runs = {r["id"]: r for r in summary["runs"]}
    assert runs["reference-reduced"]["status"] == "ok"
    # the reduced reference against full order on the user's joint type (DOP853 1e-12 both)
    assert runs["reference-full"]["metrics"]["com_error_max_m"] <= 1e-8
    mj = [r for r in summary["runs"] if r["engine"] == "mujoco"]
    assert mj and all(r["status"] == "ok" for r in mj), [r["reason"] for r in mj]
