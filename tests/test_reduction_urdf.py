"""The reduced reference on URDF trees against Pinocchio-based full-order integration.

The URDF is loaded on both sides (our importer and Pinocchio's), mounted on a
free base (initial momentum whatever the state gives, so G_mu is generally
SO(2) x R: the general case of 001 Theorem 5.4).  Pinocchio's side integrates
``v' = aba(q, v)`` with DOP853 at rtol = atol = 1e-12 in the tangent chart
``q = integrate(q_ref, delta)`` re-centred at every sample, so nothing of our
code enters its trajectory; the two must agree to 1e-8 m (issue 3) after 1 s.
"""
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from scipy.integrate import solve_ivp  # noqa: E402

from redham.reduction.reduced import reduce_state, simulate_reduced  # noqa: E402
from redham.reduction.urdf import load_urdf  # noqa: E402
from redham.scenarios.urdf_robot import urdf_scenario  # noqa: E402

import pinocchio_oracle as po  # noqa: E402

DATA = Path(__file__).parent / "data"


def _kuka():
    import pybullet_data
    return Path(pybullet_data.getDataPath()) / "kuka_iiwa" / "model_free_base.urdf"


URDFS = {"branched_oblique": lambda: DATA / "branched_oblique.urdf", "kuka_free_base": _kuka}


def pinocchio_trajectory(side: po.PinSide, q_pin0, v_pin0, ts):
    """COM of every Pinocchio joint's body at the sample times, by DOP853 on v' = aba."""
    m, d = side.model, side.data
    q_ref, v = q_pin0.copy(), v_pin0.copy()
    out = []

    def rhs(t, z):
        delta, vv = z[:m.nv], z[m.nv:]
        q = pin.integrate(m, q_ref, delta)
        Jd = pin.dIntegrate(m, q_ref, delta, pin.ArgumentPosition.ARG1)   # d q / d delta (tangent coords)
        return np.concatenate([np.linalg.solve(Jd, vv), pin.aba(m, d, q, vv, np.zeros(m.nv))])

    def coms(q):
        pin.forwardKinematics(m, d, q)
        return np.array([d.oMi[j].act(m.inertias[j].lever) for j in side.jid])

    out.append(coms(q_ref))
    for t0, t1 in zip(ts[:-1], ts[1:]):
        sol = solve_ivp(rhs, (t0, t1), np.concatenate([np.zeros(m.nv), v]), method="DOP853", rtol=1e-12, atol=1e-12)
        q_ref = pin.integrate(m, q_ref, sol.y[:m.nv, -1])
        v = sol.y[m.nv:, -1]
        out.append(coms(q_ref))
    return np.array(out)


@pytest.mark.parametrize("name", sorted(URDFS))
def test_reduced_reference_matches_pinocchio_full_order(name, rng):
    path = URDFS[name]()
    model = load_urdf(path, base="free")
    side = po.from_urdf(model, path)
    q0 = np.zeros(model.D)
    q0[6:] = rng.uniform(-0.8, 0.8, model.D - 6)
    v0 = np.concatenate([rng.normal(size=6) * 0.3, rng.normal(size=model.D - 6)])
    tr, system, _ = simulate_reduced(model, q0, v0, 1.0, sample_dt=0.1)
    assert system.iso.shape[1] == 2          # generic momentum of a free base: G_mu ~ SO(2) x R
    q_pin = po.configuration(side, model, q0)
    v_pin = po.velocity_map(side, model, q0, q_pin) @ v0
    com_pin = pinocchio_trajectory(side, q_pin, v_pin, tr.t)
    err = np.linalg.norm(tr.com - com_pin, axis=-1).max()
    print(f"{name}: max COM difference reduced reference vs Pinocchio full order over 1 s: {err:.3e} m")
    assert err <= 1e-8


def test_racecar_reduced_reference_is_well_conditioned_and_matches_pinocchio():
    """Issue 14's racecar: its linear momentum is horizontal but for a 5e-9 vertical part, so E1 and E2
    of the free joint together come within 5e-9 of g_mu.  A section built on both had a KKS block
    of condition ~1e8 and crawled; the complement must avoid them and stay exact.

    The bound is issue 14's agreement goal, 1e-11 m; DOP853 at 1e-12 on both sides measures 5e-13.
    """
    import pybullet_data
    path = Path(pybullet_data.getDataPath()) / "racecar" / "racecar.urdf"
    sc = urdf_scenario(path, base="free", joint_rates=[1, 2, 3, 4, 5, 6], base_twist=[1, 0, 0, 0, 0, 0.5])
    system = reduce_state(sc.model, sc.q0, sc.v0)[0]
    G11 = system._G11(np.zeros(system.n1))
    # the orbit form itself has singular values 5.93, 5.92 (x2): a well-chosen section stays within
    # the 1/COMPLEMENT_CONDITION^2 = 100 of the rule; the old choice was at 2e8
    assert np.linalg.cond(G11) <= 100
    tr, system, _ = simulate_reduced(sc.model, sc.q0, sc.v0, 1.0, sample_dt=0.1)
    side = po.from_urdf(sc.model, path)
    q_pin = po.configuration(side, sc.model, sc.q0)
    v_pin = po.velocity_map(side, sc.model, sc.q0, q_pin) @ sc.v0
    com_pin = pinocchio_trajectory(side, q_pin, v_pin, tr.t)
    err = np.linalg.norm(tr.com - com_pin, axis=-1).max()
    print(f"racecar: max COM difference reduced reference vs Pinocchio full order over 1 s: {err:.3e} m")
    assert err <= 1e-11
