"""Symplectic reduction: reduce, integrate, reconstruct, and compare with full-order integration.

The decisive test (docs/design.md): from the same initial state, the reduced
equations 002 (2.7) integrated and reconstructed must give every body's COM and
orientation as the full-order Hamilton's equations 001 (2.8) do.  Both are DOP853
at rtol = atol = 1e-12; their measured disagreement over 5 s is ~1e-12 m, so
the issue's bound of 1e-8 m / 1e-8 rad has four orders of margin.
"""
import zlib

import numpy as np
import pytest

from redham.harness.metrics import trajectory_errors
from redham.reduction import lie
from redham.reduction.integrate import simulate_full
from redham.reduction.joints import JOINT_TYPES
from redham.reduction.model import kinematics, metric
from redham.reduction.reduced import ReducedSystem, reduce_state, simulate_reduced
from redham.reduction.symmetry import isotropy_algebra
from redham.scenarios.planar import planar_space_robot
from redham.scenarios.spacecraft import spacecraft6dof

from conftest import random_tree

DURATION = 5.0            # the issue asks for >= 5 s
COM_TOL = 1e-8            # m, issue 3 acceptance
ANGLE_TOL = 1e-8          # rad, issue 3 acceptance
CONSERVATION_TOL = 1e-10  # relative, issue 3 acceptance (DOP853 at 1e-12: measured ~1e-11)


def _tree_case(root: str, seed: int):
    def make():
        rng = np.random.default_rng(seed)
        m = random_tree(rng, ["revolute", "spherical", "prismatic", "universal"], root=root, name=f"{root}-root tree")
        q0 = rng.uniform(-0.5, 0.5, m.D)
        v0 = rng.normal(size=m.D) * 0.5
        return m, q0, v0
    return make


def _scenario_case(factory, **kw):
    def make():
        sc = factory(**kw)
        return sc.model, sc.q0, sc.v0
    return make


CASES = {
    "spacecraft-mu=[0 mu1 0 mu2 0 0]": (_scenario_case(spacecraft6dof), 2),
    "spacecraft-mu=0": (_scenario_case(spacecraft6dof, mu=np.zeros(6)), 6),
    "spacecraft-generic-mu": (_scenario_case(spacecraft6dof, mu=np.array([1.5, 5.0, -2.0, 20.0, -3.0, 4.0])), 2),
    "planar-SE(2)-angular-only": (_scenario_case(planar_space_robot, linear=(0.0, 0.0), angular=3.0), 3),
    "planar-SE(2)-with-linear": (_scenario_case(planar_space_robot, linear=(2.0, -1.0), angular=3.0), 1),
    "SO(3)-root": (_tree_case("spherical", 11), 1),
    "cylindrical-root": (_tree_case("cylindrical", 12), 2),
    "SE(2)xR-root": (_tree_case("planar_prismatic", 13), None),
    "H_pxR^2-root": (_tree_case("helical_planar", 14), None),
    "R^3-root": (_tree_case("prismatic3", 15), 3),
}


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    make, iso_dim = CASES[request.param]
    model, q0, v0 = make()
    full = simulate_full(model, q0, v0, DURATION, sample_dt=0.05)
    red, system, extra = simulate_reduced(model, q0, v0, DURATION, sample_dt=0.05)
    return request.param, model, q0, v0, full, red, system, extra, iso_dim


def test_reduced_reconstruction_equals_full_order(case):
    name, model, q0, v0, full, red, system, extra, _ = case
    com_err, ang_err = trajectory_errors(red.com, red.quat, full.com, full.quat)
    print(f"{name}: max COM error {com_err.max():.3e} m, max orientation error {ang_err.max():.3e} rad, "
          f"recharts {red.recharts}")
    assert com_err.max() <= COM_TOL
    assert ang_err.max() <= ANGLE_TOL


def test_reduced_hamiltonian_and_momentum_are_conserved(case):
    name, model, q0, v0, full, red, system, extra, _ = case
    T_max = 0.5 * max(v @ metric(model, q, c) @ v for q, v, c in zip(full.q, full.v, full.centers))
    S_E = max(abs(full.energy[0]), T_max)
    S_P = np.sqrt(2 * model.total_mass * T_max)
    H = extra["H_reduced"]
    assert np.abs(H - H[0]).max() / S_E <= CONSERVATION_TOL
    np.testing.assert_allclose(H[0], full.energy[0], rtol=1e-12)        # same Hamiltonian value
    # The momentum map of the reconstructed state: mu on g is conserved (scaled by S_P; the
    # angular components carry a length, so they are scaled by S_P times the system's size too).
    mu_t = red.momentum @ system.b
    mu0 = system.mu
    size = max(1.0, np.abs(kinematics(model, q0).g[:, :3, 3]).max())
    assert np.abs(mu_t - mu0).max() / (S_P * size) <= CONSERVATION_TOL
    # h = q_1 chi(q~_1)^-1 stays in G_mu
    assert extra["h_outside_G_mu"].max() <= 1e-9


def test_isotropy_dimension(case):
    name, model, q0, v0, full, red, system, extra, iso_dim = case
    if iso_dim is not None:
        assert system.iso.shape[1] == iso_dim


def test_case_study_isotropy_is_the_papers():
    """G_mu of 001 §6 is spanned by E2 and (mu2/mu1) E1 + E5; the complement is {E1, E3, E4, E6}."""
    mu1, mu2 = 5.0, 20.0
    sc = spacecraft6dof(mu1, mu2)
    sys_, q1, qbar, pbar = reduce_state(sc.model, sc.q0, sc.v0)
    iso6 = sys_.b @ sys_.iso
    want = np.stack([np.eye(6)[1], (mu2 / mu1) * np.eye(6)[0] + np.eye(6)[4]], axis=1)
    # same span: projecting the paper's generators onto ours loses nothing
    P = iso6 @ np.linalg.pinv(iso6)
    np.testing.assert_allclose(P @ want, want, atol=1e-12)
    comp6 = sys_.b @ sys_.comp
    np.testing.assert_allclose(comp6, np.eye(6)[:, [0, 2, 3, 5]], atol=0)
    assert sys_.section.coordinates == ("x", "z", "thX", "thZ")
    assert sys_.n1 + sys_.ns == 10      # (x, z, thX, thZ, psiX, psiY, psiZ, psi1, psi2, psi3)


def test_reduced_metric_is_positive_definite(rng):
    sc = spacecraft6dof()
    sys_, q1, qbar, pbar = reduce_state(sc.model, sc.q0, sc.v0)
    for _ in range(5):
        Kt = sys_.reduced_metric(rng.uniform(-0.5, 0.5, sys_.n1), qbar + rng.uniform(-0.5, 0.5, sys_.ns),
                                 center=q1)
        np.testing.assert_allclose(Kt, Kt.T, atol=1e-10)
        assert np.linalg.eigvalsh(Kt).min() > 0


def test_non_regular_momentum_is_refused():
    """A linear momentum 1e-8 of the angular one sits between 'zero' and 'non-zero' for ad*."""
    b = np.eye(6)
    with pytest.raises(ValueError, match="non-regular"):
        isotropy_algebra(b, np.array([0.0, 1e-8, 0.0, 1.0, 0.0, 0.0]))


def test_gravity_breaking_the_symmetry_is_refused(spacecraft):
    from redham.reduction.model import MultibodyModel
    m = MultibodyModel(list(spacecraft.bodies), list(spacecraft.joints), gravity=(0, 0, -9.81))
    with pytest.raises(ValueError, match="breaks the symmetry"):
        ReducedSystem(m, np.ones(6))


# --------------------------------------------------------------------------- the printed closed forms

@pytest.mark.parametrize("mu", [None, np.array([1.5, 5.0, -2.0, 20.0, -3.0, 4.0])])
def test_upsilon_of_2_5_equals_the_exterior_derivative_form(mu, rng):
    """Upsilon 002 (2.5) / E_mu 001 (5.37) by its printed closed form equals Gamma = d(sigma* alpha_mu)."""
    sc = spacecraft6dof() if mu is None else spacecraft6dof(mu=mu)
    sys_, q1, qbar, pbar = reduce_state(sc.model, sc.q0, sc.v0)
    for _ in range(3):
        qt1 = rng.uniform(-0.4, 0.4, sys_.n1)
        qb = qbar + rng.uniform(-0.3, 0.3, sys_.ns)
        tm = sys_.terms(qt1, qb, pbar, center=q1)
        U = sys_.upsilon(qt1, qb, center=q1)
        G = sys_.omega_matrix(tm)[:sys_.n1 + sys_.ns, :sys_.n1 + sys_.ns]
        np.testing.assert_allclose(U, -U.T, atol=1e-12 * np.abs(U).max())
        # float64 round-off through K^-1 and the bilinear gradient; entries are O(|mu| l)
        np.testing.assert_allclose(U, G, atol=1e-9 * np.abs(G).max())


def test_reduced_vector_field_is_omega_inverse_of_the_gradient(rng):
    """002 (2.7): the vector field equals [Omega~]^-1 dH~, with dH~ by central differences of H~ 001 (5.36)."""
    sc = spacecraft6dof()
    sys_, q1, qbar, pbar = reduce_state(sc.model, sc.q0, sc.v0)
    qt1 = rng.uniform(-0.3, 0.3, sys_.n1)
    z = np.concatenate([qt1, qbar, pbar])
    n1, ns = sys_.n1, sys_.ns
    Hf = lambda zz: sys_.terms(zz[:n1], zz[n1:n1 + ns], zz[n1 + ns:], center=q1).H  # noqa: E731
    h = 1e-5
    grad = np.array([(Hf(z + h * e) - Hf(z - h * e)) / (2 * h) for e in np.eye(len(z))])
    tm = sys_.terms(qt1, qbar, pbar, center=q1)
    zdot = np.linalg.solve(sys_.omega_matrix(tm), grad)
    ours = np.concatenate([tm.qt1_dot, tm.w, tm.pbar_dot])
    # central differences at h = 1e-5: truncation ~1e-10 |d3H|, round-off ~1e-16 |H| cond / h
    np.testing.assert_allclose(ours, zdot, atol=1e-7 * np.abs(ours).max())


def test_reduced_hamiltonian_equals_H_at_the_section(rng):
    """docs/design.md's independent form: H~(q~, pbar) = H(sigma(q~), p) with p = alpha_mu(sigma) + (0, pbar)."""
    from redham.reduction.model import metric_from_kinematics
    sc = spacecraft6dof()
    sys_, q1, qbar, pbar = reduce_state(sc.model, sc.q0, sc.v0)
    qt1 = rng.uniform(-0.3, 0.3, sys_.n1)
    tm = sys_.terms(qt1, qbar, pbar, center=q1)
    chi, _, _ = sys_.section_at(qt1, q1)
    K = metric_from_kinematics(sc.model, sys_.shape_kinematics(qbar, None, chi))
    # alpha_mu in (left-trivialised base, shape) coordinates at sigma: (m, A^T m); plus (0, pbar)
    p = np.concatenate([tm.m, tm.A.T @ tm.m + pbar])
    np.testing.assert_allclose(tm.H, 0.5 * p @ np.linalg.solve(K, p), rtol=1e-12)


def test_case_study_Ad_transpose_mu_of_6_48(rng):
    """Ad^T_(e_mu, q~_1) mu printed after 001 (6.48), for chi = (R_X(thX) R_Z(thZ), (x, 0, z))."""
    mu1, mu2 = 5.0, 20.0
    sc = spacecraft6dof(mu1, mu2)
    sys_, q1, qbar, pbar = reduce_state(sc.model, sc.q0, sc.v0)
    x, z, tX, tZ = rng.uniform(-0.5, 0.5, 4)
    chi, _, _ = sys_.section_at(np.array([x, z, tX, tZ]), np.eye(4))
    R = lie.axis_rotation("X", tX) @ lie.axis_rotation("Z", tZ)
    np.testing.assert_allclose(chi, lie.se3(R, [x, 0, z]), atol=1e-14)
    printed = np.zeros((6, 6))
    printed[:3, :3] = R.T
    printed[3:, :3] = -R.T @ lie.hat3([x, 0, z])
    printed[3:, 3:] = R.T
    mu = np.array([0, mu1, 0, mu2, 0, 0])
    np.testing.assert_allclose(lie.Ad(chi).T @ mu, printed @ mu, atol=1e-12)
    np.testing.assert_allclose(sys_.b @ (sys_.Ad_coords(chi).T @ (sys_.b.T @ mu)), printed @ mu, atol=1e-12)


def test_table2_by_computation():
    """Cells the printed 001 Table 2 states unambiguously; the SO(3) row is decided by computation.

    The extraction shifted the SO(3) row's cells: the printed row reads
    '-, -, SO(2), SO(3)'.  The momentum map of an SO(3) first joint is the
    angular momentum about its centre only, so the isotropy is SO(2) whenever
    mu_w != 0 and SO(3) when mu_w = 0: (SO(2), SO(2), SO(3), SO(3)).  For SE(2) x R
    the footnote-b entry is R^2 for generic mu_v and SE(2) x R when mu_v is along
    the rotation axis (checked separately below).
    """
    from redham.reduction.symmetry import MOMENTUM_CLASSES as C, table2
    t = {g: {c: v.split(" (")[0] for c, v in row.items()} for g, row in table2().items()}
    printed = {
        "SE(3)": ["SO(2)xR", "SE(2)xR", "SO(2)xR", "SE(3)"],
        "SE(2)": ["R", "SE(2)", "R", "SE(2)"],
        "H_pxR^2": ["R", "H_pxR^2", "R", "H_pxR^2"],
        "SO(2)xR": ["SO(2)xR"] * 4,
        "SO(2)": ["SO(2)"] * 4, "R": ["R"] * 4, "H_p": ["H_p"] * 4,
        "R^3": ["R^3"] * 4, "R^2": ["R^2"] * 4,
        "SE(2)xR": ["R^2", "SE(2)xR", "R^2", "SE(2)xR"],
        "SO(3)": ["SO(2)", "SO(2)", "SO(3)", "SO(3)"],
    }
    for g, cells in printed.items():
        assert [t[g][c] for c in C] == cells, g
    from redham.reduction import joints as J
    b = J.planar_prismatic().basis.T
    iso = isotropy_algebra(b, b.T @ np.array([0, 0, 2.0, 0, 0, 0]))   # mu_v along the rotation axis Z
    assert iso.shape[1] == 4


@pytest.mark.parametrize("jtype", [t for t in sorted(JOINT_TYPES)
                                   if t not in ("fixed", "free")])
def test_every_registered_joint_type_reduces_exactly(jtype):
    """Each registered type (built-in or a user's) as a shape joint of a free-floating tree."""
    rng = np.random.default_rng(zlib.crc32(jtype.encode()))
    model = random_tree(rng, [jtype, "revolute"], root="free", name=f"{jtype} tree")
    q0 = rng.uniform(-0.5, 0.5, model.D)
    v0 = rng.normal(size=model.D) * 0.5
    full = simulate_full(model, q0, v0, 0.5, sample_dt=0.05)
    red, _, _ = simulate_reduced(model, q0, v0, 0.5, sample_dt=0.05)
    com_err, ang_err = trajectory_errors(red.com, red.quat, full.com, full.quat)
    assert com_err.max() <= COM_TOL and ang_err.max() <= ANGLE_TOL


def test_section_recentring_keeps_the_reduced_run_exact():
    """An SO(3) first joint: G_mu = SO(2) and the section charts the coadjoint orbit, a sphere, which
    no single chart covers, so this tumbling run re-centres it (three times in 2 s at the default
    threshold); the run must still equal full order."""
    rng = np.random.default_rng(21)
    model = random_tree(rng, ["revolute", "prismatic"], root="spherical", name="tumbling SO(3) root")
    q0 = rng.uniform(-0.3, 0.3, model.D)
    v0 = np.concatenate([[3.0, -2.0, 2.5], rng.normal(size=model.D - 3)])
    full = simulate_full(model, q0, v0, 2.0, sample_dt=0.05)
    red, system, _ = simulate_reduced(model, q0, v0, 2.0, sample_dt=0.05)
    assert system.iso.shape[1] == 1
    n_section = sum(1 for _, joint, _ in red.recharts if joint == "section")
    assert n_section >= 2, red.recharts
    com_err, ang_err = trajectory_errors(red.com, red.quat, full.com, full.quat)
    assert com_err.max() <= COM_TOL and ang_err.max() <= ANGLE_TOL
