"""Engine conformance: every registered engine against the reference, on the 001 §6 spacecraft and random trees.

Parametrised over ``redham.engines.base.ENGINE_MODULES``.  An engine is skipped, with
the reason, only when its adapter module does not exist yet or the engine's own
package is not installed (``get_engine`` raises ``EngineUnavailable``); an
adapter that fails to load for any other reason (``EngineBroken``: an installed
engine whose API changed), or disagrees with the reference, fails.

Forward dynamics.  The engine side is ``Simulation.accelerations(tau)``: the
engine's forward dynamics mapped to reference coordinates by the adapter
(exactly, ``qddot = B^-1 (udot - Bdot thetadot)``).  The reference side is
``qddot = K^-1 (pdot - Kdot v)`` with ``pdot = tau + dT/dq - dV/dq`` exact from
``hamilton_rhs``; only ``Kdot v`` is taken by finite differences (allowed in
tests), central and Richardson-extrapolated, which is what limits the
tolerance below.
"""
from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from conftest import random_tree, rel_norm
from redham.engines.base import (ENGINE_MODULES, EngineAdapter, EngineBroken, EngineUnavailable, Integrator,
                                 Unsupported, get_engine)
from redham.reduction import joints as J
from redham.reduction.model import (Joint, MultibodyModel, hamilton_rhs, hamiltonian, kinematics, legendre, link_poses, metric,
                             spatial_momentum)

pytestmark = pytest.mark.crosscheck     # every test here builds or imports an engine

# ------------------------------------------------------------------ tolerances (each says why)
#: Engines assemble M in float64 (~1e3 flops per entry, relative round-off ~1e-15); the map B^T M B
#: adds O(1e-15).  1e-8 is issue 4's bound.
MASS_MATRIX_RTOL = 1e-8
#: Kdot v by Richardson-extrapolated central differences with |h v| ~ 1e-4: truncation O(h^4) ~ 1e-16,
#: round-off ~ eps / h ~ 1e-12, amplified by cond(K) (<= ~1e4 for these models).  Measured ~1e-10.
ACCEL_RTOL = 1e-7
#: set/get and forward kinematics repeat the same arithmetic up to chart_inverse's Newton tolerance
#: (1e-13 on the residual) and a few rotations: absolute, for O(1) coordinates and poses.
STATE_ATOL = 1e-11
#: Native energy / momentum against the reference at one state: float64 sums over a few bodies.
NATIVE_RTOL = 1e-9
#: Conservation smoke test: sanity only.  First-order schemes drift ~1e-3 in 2 s at dt = 1e-3
#: (docs/engines.md); anything near 0.1 is broken, not inaccurate.
DRIFT_SANITY = 1e-1
#: "One step with tau minus one step without, over dt" equals K^-1 tau up to O(dt): the response to tau
#: evolves within the step (measured ~35/s x dt on these models for Drake's RK schemes, ~1/s x dt for
#: semi-implicit Euler).  At dt = 1e-5 that is <= 4e-4; a wrong force map is an O(1) error.
STEP_FORCE_DT = 1e-5
STEP_FORCE_RTOL = 1e-2

N_MASS_STATES = 20
N_ACCEL_STATES = 10
ENGINES = sorted(ENGINE_MODULES)
MODELS = ["spacecraft", "tree-free", "tree-fixed", "tree-params", "free-below-body"]
#: Models that go beyond what joint_support() promises (non-default parameters; a free joint that is not
#: the root): an engine may decline them with Unsupported, and is then skipped for them, with the reason.
MAY_DECLINE = ("tree-params", "free-below-body")


# ------------------------------------------------------------------ engines and models

def _adapter_or_skip(name: str) -> EngineAdapter:
    module = ENGINE_MODULES[name]
    if importlib.util.find_spec(module) is None:
        pytest.skip(f"{name}: adapter module {module} does not exist yet")
    try:
        return get_engine(name)
    except EngineBroken:      # installed, but the adapter fails to load: a failure, never a skip
        raise
    except EngineUnavailable as e:     # only the engine's own package missing (redham.engines.base)
        pytest.skip(f"{name}: {e}")


@pytest.fixture(params=ENGINES, scope="module")
def adapter(request) -> EngineAdapter:
    return _adapter_or_skip(request.param)


def _supported(adapter: EngineAdapter) -> list[str]:
    return sorted(t for t, s in adapter.joint_support().items() if s.mode in ("native", "composed"))


def _random_unit(rng: np.random.Generator) -> tuple[float, float, float]:
    v = rng.normal(size=3)
    return tuple(v / np.linalg.norm(v))


def _random_params(t: str, rng: np.random.Generator) -> dict:
    """Non-default parameters for the registered types that take them (others: defaults)."""
    order = lambda: "".join(rng.permutation(list("XYZ")))  # noqa: E731
    return {"revolute": lambda: {"axis": _random_unit(rng)}, "prismatic": lambda: {"axis": _random_unit(rng)},
            "cylindrical": lambda: {"axis": _random_unit(rng)},
            "helical": lambda: {"axis": _random_unit(rng), "pitch": float(rng.uniform(-0.3, 0.3))},
            "prismatic2": lambda: {"normal": _random_unit(rng)}, "spherical": lambda: {"order": order()},
            "free": lambda: {"order": order()}, "ball_bearing": lambda: {"order": order()},
            "helical_planar": lambda: {"pitch": float(rng.uniform(-0.3, 0.3))},
            "universal": lambda: {"axis1": _random_unit(rng), "axis2": _random_unit(rng)},
            }.get(t, dict)()


def _model(name: str, adapter: EngineAdapter):
    """The 001 §6 spacecraft, or a random tree of every joint type the engine represents, under gravity
    (``tree-params``: with random axes, pitches, Euler orders and non-orthogonal universal axes;
    ``free-below-body``: a free joint between two moving bodies)."""
    if name == "spacecraft":
        from redham.scenarios.spacecraft import spacecraft_model
        return spacecraft_model()
    supported = _supported(adapter)
    root = "free" if "free" in supported else "fixed"
    types = [t for t in supported if t != "free"]
    gravity = (0.4, -1.1, -9.81)
    if name == "free-below-body":
        if "free" not in supported:
            pytest.skip(f"{adapter.name} does not represent free joints")
        return random_tree(np.random.default_rng(5), ["revolute", "free", "free"], root=root, gravity=gravity,
                           name=name)
    if name == "tree-free":
        return random_tree(np.random.default_rng(1), types, root=root, gravity=gravity, name=name)
    if name == "tree-fixed":
        return random_tree(np.random.default_rng(2), types, root="fixed", gravity=gravity, name=name)
    rng = np.random.default_rng(4)
    base = random_tree(rng, types, root=root, gravity=gravity, name=name)
    joints = [Joint(j.name, J.joint_type(j.type.name, **_random_params(j.type.name, rng)), j.parent, j.child, j.pose)
              for j in base.joints]
    return MultibodyModel(list(base.bodies), joints, gravity=gravity, name=name)


def _random_state(model, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A generic state well inside every Euler chart (|middle angle| <= 1 rad)."""
    return rng.uniform(-1.0, 1.0, model.D), rng.normal(size=model.D)


@pytest.fixture
def build(adapter):
    """``build(model, integrator=None, dt=None)``: a Simulation (default config by default), closed at teardown."""
    sims = []

    def _build(model, integrator=None, dt=None):
        if integrator is None:
            integrator, dt = adapter.default_configs()[0]
        try:
            sim = adapter.build(model, integrator, dt)
        except EngineUnavailable as e:
            pytest.skip(f"{adapter.name}: {e}")
        except Unsupported as e:
            if model.name not in MAY_DECLINE:   # the other models use only what joint_support() offers
                raise
            pytest.skip(f"{adapter.name} declines {model.name}: {e}")
        sims.append(sim)
        return sim

    yield _build
    for s in sims:
        s.close()


def _configs(adapter) -> list[tuple[str, float]]:
    """The engine's default configurations, one per integrator (mass matrix and dynamics can depend on it)."""
    out = {}
    for integ, dt in adapter.default_configs():
        out.setdefault(integ, dt)
    return list(out.items())


def reference_qddot(model, q, v, tau, h: float = 1e-4) -> np.ndarray:
    """``K^-1 (pdot - Kdot v)``; ``pdot`` exact, ``Kdot v`` by Richardson-extrapolated central differences."""
    _, pdot = hamilton_rhs(model, q, legendre(model, q, v), tau=tau)
    h = h / max(1.0, np.abs(v).max())

    def central(hh):
        return (metric(model, q + hh * v) - metric(model, q - hh * v)) / (2 * hh)

    Kdot = (4 * central(h / 2) - central(h)) / 3
    return np.linalg.solve(metric(model, q), pdot - Kdot @ v)


# ------------------------------------------------------------------ the protocol itself

def test_adapter_protocol(adapter):
    assert isinstance(adapter, EngineAdapter)
    assert isinstance(adapter.version(), str) and adapter.version()
    integs = adapter.integrators()
    assert integs, f"{adapter.name}: no integrators"
    for name, it in integs.items():
        assert isinstance(it, Integrator) and it.name == name and it.order >= 1, (adapter.name, name, it)
    configs = adapter.default_configs()
    assert configs, f"{adapter.name}: no default configuration"
    for integ, dt in configs:
        assert integ in integs and dt > 0, (adapter.name, integ, dt)
    support = adapter.joint_support()
    assert set(support) == set(J.JOINT_TYPES), f"{adapter.name}: joint_support must cover every registered type"
    for t, s in support.items():
        assert s.mode in ("native", "composed", "unsupported"), (adapter.name, t, s)
        if s.mode != "native":
            assert s.detail, f"{adapter.name}: {t} is {s.mode} without saying how or why"


def test_unsupported_joint_raises(adapter):
    missing = [t for t, s in adapter.joint_support().items() if s.mode == "unsupported"]
    if not missing:
        pytest.skip(f"{adapter.name} represents every registered joint type")
    integ, dt = adapter.default_configs()[0]
    for t in missing:
        model = random_tree(np.random.default_rng(3), [t], root="fixed", name=f"needs-{t}")
        with pytest.raises(Unsupported):
            adapter.build(model, integ, dt)


# ------------------------------------------------------------------ structure

@pytest.mark.parametrize("model_name", MODELS)
def test_mass_matrix(adapter, build, model_name):
    model = _model(model_name, adapter)
    worst = 0.0
    for integ, dt in _configs(adapter):
        sim = build(model, integ, dt)
        rng = np.random.default_rng(10)
        for _ in range(N_MASS_STATES):
            q, v = _random_state(model, rng)
            sim.set_state(q, v)
            err = rel_norm(sim.mass_matrix(), metric(model, q))
            worst = max(worst, err)
            assert err <= MASS_MATRIX_RTOL, f"{adapter.name}/{integ} {model_name}: mass matrix off by {err:.3g}"
    print(f"\n{adapter.name} {model_name}: max mass-matrix deviation {worst:.2e}")


@pytest.mark.parametrize("model_name", MODELS)
def test_forward_dynamics(adapter, build, model_name):
    model = _model(model_name, adapter)
    worst = 0.0
    for integ, dt in _configs(adapter):
        sim = build(model, integ, dt)
        rng = np.random.default_rng(11)
        for k in range(N_ACCEL_STATES):
            q, v = _random_state(model, rng)
            tau = None if k == 0 else rng.normal(size=model.D) * 5.0
            sim.set_state(q, v)
            err = rel_norm(sim.accelerations(tau), reference_qddot(model, q, v, tau))
            worst = max(worst, err)
            assert err <= ACCEL_RTOL, f"{adapter.name}/{integ} {model_name}: accelerations off by {err:.3g}"
    print(f"\n{adapter.name} {model_name}: max acceleration deviation {worst:.2e}")


@pytest.mark.parametrize("model_name", MODELS)
def test_state_round_trip_and_kinematics(adapter, build, model_name):
    model = _model(model_name, adapter)
    sim = build(model)
    rng = np.random.default_rng(12)
    for _ in range(5):
        q, v = _random_state(model, rng)
        sim.set_state(q, v)
        q2, v2 = sim.get_state()
        np.testing.assert_allclose(q2, q, rtol=0, atol=STATE_ATOL, err_msg=f"{adapter.name}: get_state q")
        np.testing.assert_allclose(v2, v, rtol=0, atol=STATE_ATOL, err_msg=f"{adapter.name}: get_state v")
        kin = kinematics(model, q)
        np.testing.assert_allclose(sim.link_poses(), link_poses(model, kin), rtol=0, atol=STATE_ATOL,
                                   err_msg=f"{adapter.name}: link poses")
        np.testing.assert_allclose(sim.com_positions(), kin.g[:, :3, 3], rtol=0, atol=STATE_ATOL,
                                   err_msg=f"{adapter.name}: COM positions")
    # After engine steps the adapter decodes a state it did not set: the reference's kinematics of that
    # state must reproduce the engine's own poses, and setting it back must change nothing.
    for _ in range(5):
        sim.advance(1)
    q, v = sim.get_state()
    poses, coms = sim.link_poses(), sim.com_positions()
    kin = kinematics(model, q)
    np.testing.assert_allclose(poses, link_poses(model, kin), rtol=0, atol=STATE_ATOL,
                               err_msg=f"{adapter.name}: link poses of the decoded state after steps")
    np.testing.assert_allclose(coms, kin.g[:, :3, 3], rtol=0, atol=STATE_ATOL,
                               err_msg=f"{adapter.name}: COM positions of the decoded state after steps")
    sim.set_state(q, v)
    np.testing.assert_allclose(sim.link_poses(), poses, rtol=0, atol=STATE_ATOL,
                               err_msg=f"{adapter.name}: set_state(get_state()) moved the bodies")
    q3, v3 = sim.get_state()
    np.testing.assert_allclose(np.concatenate([q3, v3]), np.concatenate([q, v]), rtol=0, atol=STATE_ATOL,
                               err_msg=f"{adapter.name}: set_state(get_state()) round trip")


@pytest.mark.parametrize("model_name", MODELS)
def test_native_energy_and_momentum(adapter, build, model_name):
    model = _model(model_name, adapter)
    sim = build(model)
    rng = np.random.default_rng(13)
    for _ in range(5):
        q, v = _random_state(model, rng)
        sim.set_state(q, v)
        E = sim.energy()
        if E is not None:
            H = hamiltonian(model, q, legendre(model, q, v))
            assert abs(E - H) <= NATIVE_RTOL * max(1.0, abs(H)), f"{adapter.name}: energy {E} vs reference {H}"
        P = sim.momentum()
        if P is not None:
            err = rel_norm(P, spatial_momentum(model, q, v))
            assert err <= NATIVE_RTOL, f"{adapter.name}: spatial momentum off by {err:.3g} (order: linear, angular)"


@pytest.mark.parametrize("model_name", ["spacecraft", "tree-free"])
def test_step_applies_generalised_forces(adapter, build, model_name):
    """One step with tau minus one step without, over dt, is K^-1 tau to O(dt) — whatever the scheme."""
    model = _model(model_name, adapter)
    integ, dt = adapter.default_configs()[0][0], STEP_FORCE_DT
    rng = np.random.default_rng(14)
    q, v = _random_state(model, rng)
    dv_want = rng.normal(size=model.D)                # O(1) velocity change per unit time
    tau = metric(model, q) @ dv_want
    after = []
    for t in (None, tau):
        sim = build(model, integ, dt)
        sim.set_state(q, v)
        sim.advance(1, t)
        after.append(sim.get_state()[1])
    err = rel_norm((after[1] - after[0]) / dt, dv_want)
    assert err <= STEP_FORCE_RTOL, f"{adapter.name}/{integ}: step(tau) changes v by the wrong amount ({err:.3g})"


#: advance(n) against n advance(1): the same step sequence, so float64 round-off of O(1) states over
#: ADVANCE_STEPS steps (the chunked calls may only differ in when the input's image is computed).
ADVANCE_ATOL = 1e-12
ADVANCE_STEPS = 20


@pytest.mark.parametrize("forces", ["none", "on hinges", "on the ball's Euler angles"])
def test_advance_takes_the_same_steps_in_one_call(adapter, build, forces):
    """``advance(10, tau)`` twice is ``advance(1, tau)`` 20 times, for every fixed-step default configuration:
    the native multi-step call and the input held over the call change nothing but round-off."""
    from redham.scenarios.spacecraft import spacecraft_model
    model = spacecraft_model()                      # free base (6), spherical J2 (6:9), revolute J3..J5 (9:12)
    rng = np.random.default_rng(15)
    q, v = _random_state(model, rng)
    tau = None
    if forces != "none":
        tau = np.zeros(model.D)
        cols = slice(9, 12) if forces == "on hinges" else slice(6, 9)
        tau[cols] = rng.normal(size=3)
    fixed = [(i, dt) for i, dt in adapter.default_configs() if adapter.integrators()[i].fixed_step]
    if not fixed:
        pytest.skip(f"{adapter.name}: no fixed-step default configuration")
    for integ, dt in fixed:
        states = []
        for chunk in (ADVANCE_STEPS // 2, 1):
            sim = build(model, integ, dt)
            sim.set_state(q, v)
            for _ in range(ADVANCE_STEPS // chunk):
                sim.advance(chunk, tau)
            states.append(np.concatenate(sim.get_state()))
        np.testing.assert_allclose(states[0], states[1], rtol=0, atol=ADVANCE_ATOL,
                                   err_msg=f"{adapter.name}/{integ}: advance({ADVANCE_STEPS // 2}) twice vs "
                                           f"advance(1) {ADVANCE_STEPS} times, forces {forces}")


# ------------------------------------------------------------------ conservation smoke test

def test_conservation_smoke(adapter, build):
    """001 §6 at non-zero momentum, 2 s at the engine's recommended configuration: finite, sane drift."""
    from redham.scenarios.spacecraft import spacecraft6dof
    sc = spacecraft6dof()
    model = sc.model
    integ, dt = adapter.default_configs()[0]
    sim = build(model, integ, dt)
    sim.set_state(sc.q0, sc.v0)
    n = int(round(sc.duration / dt))
    every = max(1, int(round(0.05 / dt)))      # 40 samples: the reference-side decode costs ~10 ms each

    def ref_values():
        q, v = sim.get_state()
        return hamiltonian(model, q, legendre(model, q, v)), spatial_momentum(model, q, v)

    H0, M0 = ref_values()
    E0, N0 = sim.energy(), sim.momentum()
    ref_drift = np.zeros(3)
    nat_drift = np.zeros(3)
    for k in range(1, n + 1):
        sim.advance(1)
        if k % every and k != n:
            continue
        H, M = ref_values()
        ref_drift = np.maximum(ref_drift, [abs(H - H0) / abs(H0), np.linalg.norm(M[:3] - M0[:3]) / np.linalg.norm(M0[:3]),
                                           np.linalg.norm(M[3:] - M0[3:]) / np.linalg.norm(M0[3:])])
        if E0 is not None:
            nat_drift[0] = max(nat_drift[0], abs(sim.energy() - E0) / abs(E0))
        if N0 is not None:
            N = sim.momentum()
            nat_drift[1:] = np.maximum(nat_drift[1:], [np.linalg.norm(N[:3] - N0[:3]) / np.linalg.norm(N0[:3]),
                                                       np.linalg.norm(N[3:] - N0[3:]) / np.linalg.norm(N0[3:])])
    print(f"\n{adapter.name} {integ} dt={dt:g}, {sc.duration:g} s: drift (energy, linear, angular) "
          f"reference-from-state {ref_drift[0]:.2e} {ref_drift[1]:.2e} {ref_drift[2]:.2e}; "
          f"engine-native {nat_drift[0]:.2e} {nat_drift[1]:.2e} {nat_drift[2]:.2e}")
    for what, d in (("reference-from-state", ref_drift), ("engine-native", nat_drift)):
        assert np.all(np.isfinite(d)) and np.all(d < DRIFT_SANITY), f"{adapter.name}/{integ}: {what} drift {d}"
