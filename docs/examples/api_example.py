"""The docs/api.md example, as a user runs it: ``python docs/examples/api_example.py``.

A torque-free body in MuJoCo's RK4 against the reference, a robot shipped with PyBullet validated on
MuJoCo, a report and a comparison.  redham runs every simulation in spawned worker processes, which
import this script again: the calls sit under ``if __name__ == "__main__":`` (without it, redham.run and
redham.validate refuse in one line instead of starting workers).
"""
import tempfile
from pathlib import Path

import pybullet_data

import redham


def main() -> None:
    work = Path(tempfile.mkdtemp())
    print("redham", redham.__version__)

    # A registered scenario on one engine.
    sc = redham.get_scenario("free-body")
    refs, runs = redham.plan("reference-full,mujoco", integrator="mujoco=rk4")
    print("plan:", refs, runs)
    s = redham.run(sc, engines="reference-full,mujoco", integrator="mujoco=rk4", duration=0.5,
                   out=work / "free-body")
    for r in s["runs"]:
        m = r["metrics"]
        print(f"{r['id']:<22} {r['status']:<6} within budget: {r['within_budget']}, "
              f"COM error {m['com_error_max_m']:.1e} m, energy drift {m['energy_drift_rel']:.1e}")
    mujoco_run = next(r for r in s["runs"] if r["engine"] == "mujoco")
    assert mujoco_run["within_budget"] is True

    # A robot file: its reference model, then a validation with motion on a fixed base.
    urdf = Path(pybullet_data.getDataPath()) / "kuka_iiwa" / "model.urdf"
    model = redham.load_robot(urdf, base="fixed")
    print(f"{urdf.name}: {model.D} coordinates, bodies {[b.name for b in model.bodies]}")
    v = redham.validate(urdf, base="fixed", joint_rates=[0.5, -0.4, 0.3, 0.6, -0.2, 0.4, 0.1],
                        duration=0.2, engines="reference-full,mujoco", integrator="mujoco=rk4",
                        out=work / "kuka")
    print("verdict:", v["verdicts"]["mujoco"]["verdict"], "-", v["verdicts"]["mujoco"]["line"])

    # Reports and comparisons read result folders alone.
    print("report:", redham.report(work / "free-body"))
    c = redham.compare(work / "free-body", work / "free-body")
    assert not c.regressions

    # Unusable input is refused before any work, with one line.
    try:
        redham.run(sc, engines="mujoco,mujoco", out=work / "twice")
    except redham.BadInput as e:
        print("refused:", e)


if __name__ == "__main__":
    main()
