"""Integrator-free dynamics conformance: each engine against the reference at random states (issue 30).

At ``CONFORMANCE_STATES`` random states (q, v) in the reference's charts and random generalised
forces tau, under the model's gravity, with the engine's own model built from the reference's:

- **mass matrix**: ``Simulation.mass_matrix()`` against the metric K(q) (001 (2.5)),
  ``||M - K||_F / ||K||_F`` (issue 4's bound).
- **accelerations**: ``Simulation.accelerations(tau)`` against the reference's
  ``qddot = K^-1 (pdot - Kdot v)``, ``pdot`` from Hamilton's equations 001 (2.8)
  (:func:`redham.reduction.model.hamilton_rhs`) and ``Kdot v`` exact
  (:func:`redham.reduction.constrained.velocity_gradients`).  The error is measured in the
  metric's norm ``|x|_K = sqrt(x^T K x)``, the one norm in which coordinates of different units
  (m, rad) compare: ``|a_e - a|_K / |a|_K``.  This sees damping, friction, gravity, inertia,
  velocity-term (Coriolis, gyroscopic) and force-mapping defects whatever the integrator.
- **step consistency**: for each integrator run, one engine step from (q, v) with tau at
  steps h, h/2, h/4 (a simulation built per step, since engines fix their step at build),
  ``D(h) = (x(h) - x(0)) / h`` Richardson-extrapolated to h -> 0 against the vector field
  (v, qddot).  Whatever the integrator's order, a consistent one-step method has
  ``D(h) = f + O(h)``; an engine clock off by eps gives ``(1 + eps) f``, a state-handling defect
  (a wrong chart, a velocity stored in the wrong frame) a deviation that does not vanish with h.
  Forward dynamics cannot see either.  An error-controlled integrator (Drake rk3, rk5) given the
  maximum step h takes that one step wherever its error estimate is below its tolerance, which at
  these h (local error ~ (w h)^4 ~ 1e-13) it is: its step map is then a fixed-step one, and where it
  subdivides its result is only closer to the flow.  Measured: 1.2e-11 .. 1.4e-10 for Drake rk3 and
  rk5 on free-body, kuka-free and spacecraft6dof, as for its fixed-step schemes; a clock 1e-4 fast
  gives 1.0e-4.  (validate's limit test does not assess error-controlled integrators: this probe is
  what sees their clock.)
- **energy** and **momentum**: the engine's own ``energy()`` and ``momentum()`` at the state
  against the reference's ``T + V`` and spatial momentum about the world origin, where the engine
  has an API (``None``: not checked).  PyBullet has none; its adapter's values are redham's own
  sums over PyBullet's link states, masses and inertias, and are labelled so.

Each check's result is ``{"value", "bound", "passed", "how"}``.  The power of the conformance
is the smallest relative error it would certainly have caught, the bound plus what correct
arithmetic already left there (``accel_power_rel``, ``step_power_rel``).
"""
from __future__ import annotations

import numpy as np

from redham.engines.base import EngineBroken, EngineUnavailable, Unsupported, get_engine
from redham.reduction.constrained import velocity_gradients
from redham.reduction.model import (hamilton_rhs, hamiltonian, kinematics, metric_from_kinematics,
                                    spatial_momentum)

CONFORMANCE_STATES = 5
EPS = float(np.finfo(float).eps)

#: issue 4: ||M_engine - M_ref||_F / ||M_ref||_F.  Engines assemble M in float64 (~1e3 flops per
#: entry, relative round-off ~1e-15); 1e-8 leaves room for the adapters' coordinate maps.
MASS_MATRIX_TOL = 1e-8
#: The accelerations' bound is ACCEL_FACTOR x eps x cond(K): solving K a = f backward-stably (Cholesky,
#: articulated-body recursions) leaves a relative error <= c eps cond(K) in the K-norm, c ~ 2 D for D
#: coordinates, on each side.  Measured on kuka-free, spacecraft6dof and pybullet_data's KUKA (fixed
#: base, gravity) on all four engines: error / (eps cond(K)) <= 0.03 (docs/engines.md §10); 100 is
#: 3000x that and covers c for D <= 50.
ACCEL_FACTOR = 100.0
#: Step-consistency probe: steps h, h/2, h/4 with h = STEP_H0 / w, w the largest state's fastest rate
#: (max |v_i|, |a|_K / |v|_K, 1/s).  The Richardson residual is O((w h)^3): measured 1.1e-10 for MuJoCo rk4
#: on spacecraft6dof at 5e-4 (8x per halving of h); the round-off of (x(h) - x(0)) / h, ~15 eps |x| / h
#: after the extrapolation's weights, is ~1e-11 for |x| ~ 1 and takes over below h ~ 2.5e-4.  DART's
#: semi-implicit Euler on free joints deviates from a polynomial in h above h ~ 1e-3 (1.8e-7 at 4e-3,
#: 5.8e-8 at 1e-3, 1.4e-11 at 5e-4), so 5e-4 and not 1e-3.
STEP_H0 = 5e-4
#: Bound of the step consistency (relative, K-norm, position and velocity parts apart): far above
#: both terms above and the engines' measured agreement (<= 6e-10 on every registered scenario, all four
#: engines, docs/engines.md §10), far below the 1e-4 defects it must catch.
STEP_TOL = 1e-6
#: Native energy against T + V (relative to T + |V|) and momentum against the reference's (relative to
#: the Cauchy-Schwarz bound of each part, sqrt(2 T m_tot) and sqrt(2 T sum_i (m_i |p_i|^2 + lambda_max J_i))):
#: float64 sums over the bodies, the engine's own kinematics included.
NATIVE_TOL = 1e-9
#: An engine computing in arithmetic coarser than float64 (an adapter's ``float_eps``: MuJoCo Warp's float32,
#: eps = 1.2e-7) is judged at its own precision, the bounds above kept as floors:
#: * mass matrix: each entry is a sum along the chain of at most D composite-inertia terms, relative round-off
#:   <= D eps (Higham, Accuracy and Stability, §4.2), x ROUNDOFF_FACTOR for the products inside each term
#:   (measured 2.7-3.2 eps32 on kuka-free and spacecraft6dof);
#: * accelerations: ACCEL_FACTOR eps cond(K) with the engine's eps (the backward-stable solve above);
#: * native energy and momentum: sums over the N bodies, N eps x ROUNDOFF_FACTOR;
#: * step consistency: its Richardson residual c (w h)^3 (c ~ 1, measured 0.88 above) and its round-off
#:   15 eps / (w h) balance at w h = (15 eps)^(1/4) (0.037 for float32), where each is (15 eps)^(3/4); the
#:   probe steps there and its bound is 2 x ROUNDOFF_FACTOR x (15 eps)^(3/4) (1e-3 for float32).  A float32
#:   engine's clock is thus resolved to ~1e-3, its forces to ACCEL_FACTOR eps32 cond(K): that is its power.
ROUNDOFF_FACTOR = 10.0


def reference_accelerations(model, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(qddot, K)``: ``qddot = K^-1 (pdot - Kdot v)`` from Hamilton's equations 001 (2.8), exact."""
    kin = kinematics(model, q)
    K = metric_from_kinematics(model, kin)
    _, pdot = hamilton_rhs(model, q, K @ v, tau=tau)
    _, kdot_v = velocity_gradients(model, kin, v)
    return np.linalg.solve(K, pdot - kdot_v), K


def _knorm(K: np.ndarray, x: np.ndarray) -> float:
    return float(np.sqrt(max(x @ K @ x, 0.0)))


def random_states(model, n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """n states (q, v, tau): q uniform in +-0.5 (Euler middle angles stay clear of +-pi/2), v normal,
    tau = K(q) w with w normal, so that the applied force's accelerations are as large as the rest."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = rng.uniform(-0.5, 0.5, model.D)
        v = rng.normal(size=model.D)
        K = metric_from_kinematics(model, kinematics(model, q))
        out.append((q, v, K @ rng.normal(size=model.D)))
    return out


def _integrators(adapter, configs) -> tuple[str, list[str]]:
    """The integrator whose build serves the state checks (the first configured) and the ones the step
    probe runs (every configured integrator the engine offers, fixed-step or error-controlled, module
    docstring), each once, in configuration order."""
    names = list(dict.fromkeys(i for i, _ in configs))
    info = adapter.integrators()
    return names[0], [i for i in names if i in info]


def _step_rate(K: np.ndarray, v: np.ndarray, a: np.ndarray) -> float:
    """A state's fastest rate (1/s): the largest coordinate rate, the acceleration's K-norm over the
    velocity's, and 1/s."""
    return max(1.0, float(np.abs(v).max()), _knorm(K, a) / max(_knorm(K, v), 1e-300))


def _step_derivatives(adapter, model, integrator: str, states, h0: float) -> list[list[np.ndarray]]:
    """Per state, ``D(h) = (x(h) - x(0)) / h`` of one engine step at h0, h0/2, h0/4 (x = (q, v)), one
    simulation built per step (engines fix their step at build) and stepped once from each state."""
    out = [[] for _ in states]
    for step in (h0, h0 / 2, h0 / 4):
        sim = adapter.build(model, integrator, step)
        try:
            for ds, (q, v, tau) in zip(out, states):
                sim.set_state(q, v)
                sim.advance(1, tau)
                q1, v1 = sim.get_state()
                ds.append(np.concatenate([(q1 - q) / step, (v1 - v) / step]))
        finally:
            sim.close()
    return out


def richardson(d_h: np.ndarray, d_h2: np.ndarray, d_h4: np.ndarray) -> np.ndarray:
    """The h -> 0 limit of ``D(h) = f + c1 h + c2 h^2 + O(h^3)`` from h, h/2, h/4:
    ``(8 D(h/4) - 6 D(h/2) + D(h)) / 3``, leaving ``c3 h^3 / 8``."""
    return (8 * d_h4 - 6 * d_h2 + d_h) / 3


def _check(value: float, bound: float, how: str) -> dict:
    return {"value": float(value), "bound": float(bound), "passed": bool(value <= bound), "how": how}


def _momentum_scales(model, q, T: float) -> tuple[float, float]:
    """Cauchy-Schwarz bounds of |P| and |L_O| at kinetic energy T: ``sqrt(2 T m_tot)`` and
    ``sqrt(2 T sum_i (m_i |p_i|^2 + lambda_max(J_i)))``, p_i the COM positions."""
    p = kinematics(model, q).g[:, :3, 3]
    lever = sum(b.mass * float(pi @ pi) + float(np.linalg.eigvalsh(b.inertia).max())
                for b, pi in zip(model.bodies, p))
    return float(np.sqrt(2 * T * model.total_mass)), float(np.sqrt(2 * T * lever))


def _result(engine: str, status: str, reason: str | None, checks: dict | None = None,
            accel_power: float | None = None, step_power: float | None = None, states: int = 0,
            notes: list[str] | None = None) -> dict:
    checks = checks or {}
    return {"engine": engine, "status": status, "reason": reason, "states": states,
            "passed": status == "ok" and all(c["passed"] for c in checks.values()),
            "checks": checks, "accel_power_rel": accel_power, "step_power_rel": step_power, "notes": notes or []}


def conformance_run(model, engine: str, configs=None, n_states: int = CONFORMANCE_STATES, seed: int = 0) -> dict:
    """Every check of the module docstring for one engine (runs in a worker).

    ``configs`` are the (integrator, dt) pairs the caller runs (default: the engine's defaults): the
    state checks use the first one's build, the step probe every integrator among them.
    Returns the conformance dict (``engine``, ``status`` "ok" | "unsupported" | "failed", ``reason``,
    ``passed``, ``checks``, ``accel_power_rel``, ``step_power_rel``, ``states``).
    """
    try:
        adapter = get_engine(engine)
    except EngineBroken as e:
        return _result(engine, "failed", str(e))
    except EngineUnavailable as e:
        return _result(engine, "unsupported", str(e))
    eps = float(getattr(adapter, "float_eps", EPS))
    configs = list(configs or adapter.default_configs())
    first, probed = _integrators(adapter, configs)
    states = random_states(model, n_states, seed)
    refs = [reference_accelerations(model, q, v, tau) for q, v, tau in states]
    try:
        sim = adapter.build(model, first, dict(configs)[first])
    except Unsupported as e:
        return _result(engine, "unsupported", str(e))
    checks: dict[str, dict] = {}
    notes: list[str] = []
    try:
        try:
            checks.update(_state_checks(sim, model, states, refs, eps))
        finally:
            sim.close()
        rates = [_step_rate(K, v, a) for (_, v, _), (a, K) in zip(states, refs)]
        if eps > EPS:        # coarser arithmetic: the step where residual and round-off balance (ROUNDOFF_FACTOR)
            h0, step_tol = (15 * eps) ** 0.25 / max(rates), max(STEP_TOL, 2 * ROUNDOFF_FACTOR * (15 * eps) ** 0.75)
        else:
            h0, step_tol = STEP_H0 / max(rates), STEP_TOL
        for integ in probed:
            try:
                checks[f"step consistency {integ}"] = _step_check(adapter, model, integ, states, refs, h0, step_tol)
            except Unsupported as e:        # this integrator cannot build the model: its runs say so too
                notes.append(f"step consistency {integ} not run: {e}")
    except Exception as e:        # an engine call that raises is the engine's failure, with its line
        return _result(engine, "failed", f"conformance: {type(e).__name__}: {e}", checks, states=n_states)
    step = [c for k, c in checks.items() if k.startswith("step consistency")]
    step_power = max((c["bound"] + c["value"] for c in step), default=None)
    acc = checks.get("accelerations")
    if acc is None:
        notes.append("no forward-dynamics call: the accelerations are judged through the step consistency only"
                     if step else "no forward-dynamics call and no integrator probed: the accelerations are "
                                  "not judged")
    accel_power = acc["bound"] + acc["value"] if acc is not None else step_power
    return _result(engine, "ok", None, checks, accel_power, step_power, n_states, notes)


def _state_checks(sim, model, states, refs, eps: float = EPS) -> dict[str, dict]:
    """Mass matrix, accelerations, energy and momentum of one simulation at each state; ``eps`` the engine's
    unit round-off (float64's unless its adapter says otherwise, see ROUNDOFF_FACTOR)."""
    mm, acc, cond, en, mo = [], [], [], [], []
    offers_accelerations = True
    for (q, v, tau), (a, K) in zip(states, refs):
        sim.set_state(q, v)
        mm.append(float(np.linalg.norm(sim.mass_matrix() - K) / np.linalg.norm(K)))
        cond.append(float(np.linalg.cond(K)))
        if offers_accelerations:
            try:
                a_e = np.asarray(sim.accelerations(tau), float)
            except Unsupported:
                offers_accelerations = False
            else:
                acc.append(_knorm(K, a_e - a) / _knorm(K, a))
        sim.set_state(q, v)
        E, mom = sim.energy(), sim.momentum()
        T = 0.5 * float(v @ K @ v)
        if E is not None:
            H = hamiltonian(model, q, K @ v)
            en.append(abs(float(E) - H) / (T + abs(H - T)))
        if mom is not None:
            ref = spatial_momentum(model, q, v)
            sp, sl = _momentum_scales(model, q, T)
            mom = np.asarray(mom, float)
            mo.append(max(float(np.linalg.norm(mom[:3] - ref[:3])) / sp, float(np.linalg.norm(mom[3:] - ref[3:])) / sl))
    n = len(states)
    native_tol = max(NATIVE_TOL, ROUNDOFF_FACTOR * model.N * eps)
    out = {"mass matrix": _check(max(mm), max(MASS_MATRIX_TOL, ROUNDOFF_FACTOR * model.D * eps),
                                 f"||M - K||_F / ||K||_F at {n} states, M from "
                                 + getattr(sim, "mass_matrix_source", "the engine's mass matrix"))}
    if acc:
        how = getattr(sim, "accelerations_source", "the engine's forward dynamics")
        out["accelerations"] = _check(max(acc), ACCEL_FACTOR * eps * max(cond),
                                      f"|a - a_ref|_K / |a_ref|_K at {n} states and random forces under gravity, a "
                                      f"from {how}; bound {ACCEL_FACTOR:g} eps cond(K), cond(K) <= {max(cond):.1e}")
    source = getattr(sim, "energy_source", "the engine's own")
    if en:
        out["energy"] = _check(max(en), native_tol, f"|E - (T + V)| / (T + |V|), E {source}")
    if mo:
        out["momentum"] = _check(max(mo), native_tol, f"spatial momentum about the world origin, {source}, "
                                                      f"relative to its Cauchy-Schwarz bound")
    return out


def _step_check(adapter, model, integ: str, states, refs, h0: float, bound: float = STEP_TOL) -> dict:
    """One step at h0, h0/2, h0/4 from each state, Richardson-extrapolated, against (v, qddot)."""
    worst = 0.0
    D = model.D
    for (q, v, tau), (a, K), ds in zip(states, refs, _step_derivatives(adapter, model, integ, states, h0)):
        lim = richardson(*ds)
        worst = max(worst, _knorm(K, lim[:D] - v) / _knorm(K, v), _knorm(K, lim[D:] - a) / _knorm(K, a))
    return _check(worst, bound, f"one step at h = {h0:.2g}, h/2, h/4, (x(h) - x(0)) / h Richardson-extrapolated "
                                   f"to h -> 0 against (v, qddot), K-norm, positions and velocities apart")


def describe(c: dict) -> str:
    """The one-line head of a verdict: each check's worst value and bound (the step consistency's worst
    over the integrators), the checks that failed named, and the number of states."""
    if c["status"] != "ok":
        return f"conformance {c['status']}: {c.get('reason') or 'no reason given'}"
    parts, step = [], {k[len("step consistency "):]: v for k, v in c["checks"].items()
                       if k.startswith("step consistency ")}
    for name, k in c["checks"].items():
        if not name.startswith("step consistency "):
            parts.append(f"{name} {k['value']:.1e} (bound {k['bound']:.0e})" + ("" if k["passed"] else " FAILS"))
    if step:
        worst = max(step.values(), key=lambda k: k["value"] / k["bound"])
        failed = [i for i, k in step.items() if not k["passed"]]
        parts.append(f"step consistency {worst['value']:.1e} (bound {worst['bound']:.0e}, {len(step)} integrator"
                     f"{'s' if len(step) > 1 else ''})" + (f" FAILS for {', '.join(failed)}" if failed else ""))
    return ", ".join(parts) + f" at {c['states']} states" + "".join(f"; {n}" for n in c.get("notes") or [])
