"""The limit test of `redham validate` (harness/order_fit.py limit_test, issue 30): Richardson's extrapolation of an
engine's own runs at h, h/2, h/4 to h -> 0, checked against analytic trajectories, engine-free."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from redham.harness.order_fit import LIMIT_SAFETY, limit_test, pose_norm, richardson_limit
from redham.harness.validate import EPS, MOTION_FACTOR, _references_disagree, pose_deviation

H = 1e-2
T = np.linspace(0.0, 1.0, 101)                  # 100 sample intervals


def _devs(f, h=H):
    """Deviations (S, 1, 6) of three 'runs' x(h), x(h/2), x(h/4) whose COM x-offset from the truth is f(t, h)."""
    out = []
    for k in (1, 2, 4):
        d = np.zeros((len(T), 1, 6))
        d[:, 0, 0] = f(T, h / k)
        out.append(d)
    return out


MOTION = T.copy()               # the reference moved t metres by time t
RESOLUTION = 1e-12              # float64 round-off x 100, a typical validate value


def test_richardson_removes_the_leading_term_and_estimates_the_next_exactly():
    """x(h) = x0 + a h + b h^2: the extrapolated limit of (h/2, h/4) is x0 - b h^2 / 8 (algebra), and the
    next-order estimate is exactly that remainder."""
    x0, a, b = 0.3, 2.0, -5.0
    xs = [x0 + a * (H / k) + b * (H / k) ** 2 for k in (1, 2, 4)]
    L, E = richardson_limit(*map(np.array, xs), 1)
    np.testing.assert_allclose(L, x0 - b * H ** 2 / 8, rtol=0, atol=1e-16)      # float64 round-off of O(1) values
    np.testing.assert_allclose(L - x0, -E, rtol=1e-9)


def test_a_correct_first_order_run_passes_and_states_its_power():
    r = limit_test(*_devs(lambda t, h: 3 * h * t + h ** 2 * t ** 2), 1, RESOLUTION, MOTION, 1e-8)
    assert r.outcome == "pass" and r.samples == len(T), r
    assert abs(r.order - 1) < 0.5
    # the remainder of the extrapolation is b (h/2)^2 / 2 at t = 1 (b = 1; test above), and the estimate is it
    np.testing.assert_allclose([r.limit_m, r.estimate_m], [H ** 2 / 8] * 2, rtol=1e-6)
    assert r.bias_power_m < 3 * H * 1.0 / 100           # far below the discretisation error itself (3e-2 m)


@pytest.mark.parametrize("bias", [1e-3, 1e-4])
def test_a_bias_that_does_not_vanish_with_the_step_fails_far_below_the_discretisation_error(bias):
    """A first-order run (error 3e-2 m at h) with a dt-independent bias growing like a clock defect, b t: the
    two-point order test sees order ~1 and passes; the limit sits b off the reference and fails."""
    f = lambda t, h: 3 * h * t + h ** 2 * t ** 2 + bias * t   # noqa: E731
    r = limit_test(*_devs(f), 1, RESOLUTION, MOTION, 1e-8)
    assert r.outcome == "fail", r
    np.testing.assert_allclose(r.limit_m, bias, atol=r.estimate_m * 1.001, rtol=0)  # the bias, to the estimate
    assert r.bias_power_m < bias                                # and it was above the stated power


def test_competing_first_and_second_order_terms_are_extrapolated_and_their_estimate_covers_the_rest():
    """A small first-order coefficient (observed order 1.9 here; the reacher's first-order engines over 0.05 s
    measure 2.3): the extrapolation removes a h exactly and the estimate is b h^2 / 8, L's remainder, so it
    passes; a bias of 10x the stated power on top fails."""
    f = lambda t, h: 0.1 * h * t + 100 * h ** 2 * t   # noqa: E731
    r = limit_test(*_devs(f), 1, RESOLUTION, MOTION, 1e-8)
    assert r.outcome == "pass" and 1.5 < r.order < 2.5, r
    np.testing.assert_allclose(r.limit_m, 100 * H ** 2 / 8, rtol=1e-6)
    biased = limit_test(*_devs(lambda t, h: f(t, h) + 10 * r.bias_power_m * t), 1, RESOLUTION, MOTION, 1e-8)
    assert biased.outcome == "fail", biased


def test_the_estimate_bounds_a_pure_higher_order_remainder_within_the_safety_factor():
    """For x(h) = x0 + c h^q (no h^p term), |L - x0| / |E| is below LIMIT_SAFETY wherever the order check accepts
    q > p (the docstring of ORDER_TOL): 3.0 at q -> p, 1 at q = p + 1."""
    for p in (1, 2, 4):
        for q in np.linspace(p + 0.01, p + 1 + 0.5, 20):
            L, E = richardson_limit(*(np.array([(H / k) ** q]) for k in (1, 2, 4)), p)
            assert abs(L[0]) <= LIMIT_SAFETY * abs(E[0]), (p, q, L, E)


def test_a_bias_on_a_step_independent_run_fails_and_none_passes():
    """A high-order engine at the floor: the three runs agree to round-off; its limit is its run."""
    noise = lambda t, h: 1e-15 * np.sin(1e3 * t / h)      # noqa: E731
    assert limit_test(*_devs(noise), 4, RESOLUTION, MOTION, 1e-8).outcome == "pass"
    r = limit_test(*_devs(lambda t, h: noise(t, h) + 1e-9 * t), 4, RESOLUTION, MOTION, 1e-8)
    assert r.outcome == "fail" and r.order is None and "step-independent" in r.note, r


def test_a_saturated_error_is_not_judged_on_the_whole_horizon_but_on_the_asymptotic_start():
    """An error that saturates (a chaotic system's: exp growth to the size of the motion) after t = 0.3: the
    whole horizon and its half are not asymptotic; the first quarter is, and is judged (and says so)."""
    f = lambda t, h: np.minimum(0.1 * h * np.expm1(10 * t), 0.5 * t)   # noqa: E731
    r = limit_test(*_devs(f), 1, RESOLUTION, MOTION, 1e-8)
    assert r.outcome == "pass" and r.samples == 26, r                  # samples 0 .. 25: 0.25 s
    assert [n for n, _ in r.tried] == [101, 51], r.tried


#: Offsets of the three runs (at h, h/2, h/4) that follow no power of h: 0.2 t then 0.15 t, observed order 0.42.
ERRATIC = {1: 0.30, 2: 0.10, 4: 0.25}


def test_never_asymptotic_is_inconclusive_not_fail():
    r = limit_test(*_devs(lambda t, h: ERRATIC[round(H / h)] * t * 1e-3), 1, RESOLUTION, MOTION, 1e-8)
    assert r.outcome == "inconclusive" and len(r.tried) == 4, r
    assert all("observed order 0.42, outside [0.5, 2.5]" in why for _, why in r.tried)


def test_an_error_large_against_the_motion_is_not_asymptotic():
    """Order 1 exactly, but the error at h is 20 % of the motion: nonlinear effects are not small."""
    r = limit_test(*_devs(lambda t, h: 20 * h * t), 1, RESOLUTION, MOTION, 1e-8)
    assert r.outcome == "inconclusive" and "exceeds 0.1 of the motion" in r.tried[0][1], r


def test_a_horizon_that_barely_moves_stops_the_search():
    r = limit_test(*_devs(lambda t, h: ERRATIC[round(H / h)] * t * 1e-3), 1, RESOLUTION, MOTION, 0.3)
    assert r.outcome == "inconclusive" and "below 3.0e-01 m" in r.tried[-1][1], r


def test_symplectic_euler_of_an_oscillator_extrapolates_to_the_exact_solution_and_catches_a_fast_clock():
    """An independent oracle: x'' = -x by symplectic Euler, exact solution cos t.  A correct integrator's limit
    is cos t within the estimate; one whose clock runs 1e-5 fast (it advances h (1 + 1e-5) per step of h)
    converges to cos((1 + 1e-5) t), a bias of ~1e-5 m, which fails although its error at h is 1e-2 m."""
    def run(h, clock=1.0):
        x, v, out = 1.0, 0.0, []
        steps = int(round(0.01 / h))
        for _ in T:
            out.append(x)
            for _ in range(steps):
                v -= clock * h * x
                x += clock * h * v
        return np.array(out)

    def devs(clock):
        out = []
        for k in (1, 2, 4):
            d = np.zeros((len(T), 1, 6))
            d[:, 0, 0] = run(H / 4 / k, clock) - np.cos(T)
            out.append(d)
        return out
    ok = limit_test(*devs(1.0), 1, RESOLUTION, 1 - np.cos(T), 1e-8)
    assert ok.outcome == "pass", ok
    fast = limit_test(*devs(1 + 1e-5), 1, RESOLUTION, 1 - np.cos(T), 1e-8)
    assert fast.outcome == "fail" and fast.bias_power_m < 1e-5 < fast.change_m, fast


def test_pose_deviation_is_the_com_offset_and_rho_times_the_rotation_vector():
    """A rotation of 1e-3 rad about z and a COM offset (0, 2e-3, 0) against the identity at the origin: the
    deviation is (0, 2e-3, 0, 0, 0, rho 1e-3), and its pose norm the larger part."""
    rho = 0.5
    half = 0.5e-3                               # the quaternion of a rotation by 1e-3 rad about z, written out
    run = (np.array([[[0.0, 2e-3, 0.0]]]), np.array([[[np.cos(half), 0, 0, np.sin(half)]]]))
    ref = (np.zeros((1, 1, 3)), np.array([[[1.0, 0, 0, 0]]]))
    d = pose_deviation(run, ref, rho)
    np.testing.assert_allclose(d[0, 0], [0, 2e-3, 0, 0, 0, rho * 1e-3], rtol=0, atol=1e-15)   # float64 round-off
    np.testing.assert_allclose(pose_norm(d), [[2e-3]], rtol=1e-12)


def _floor(motion, parts, size=1.0, rho=0.1):
    floor = max(parts.values())
    return {"floor_m": floor, "parts_m": parts, "motion_m": motion, "size_m": size, "rho_m": rho,
            "motion_min_m": MOTION_FACTOR * max(floor, EPS * size)}


def test_references_that_disagree_are_said_to_and_a_still_reference_is_not():
    """Issue 27's 240-body chain: it moved 1.3 m but the references disagree by 2e-4 m, so 1e4 x the floor
    exceeds the motion; that is the references' doing, not a state without motion."""
    chain = _floor(1.3, {"reference-reduced vs reference-full": 2e-4,
                         "reference-full vs reference-full at 1e-13": 1e-9})
    why = _references_disagree(chain)
    assert why and "the references disagree (reference-reduced vs reference-full: 2.0e-04 m)" in why
    assert "shorten --duration" in why
    assert _references_disagree(_floor(1e-13, {"reference-full vs reference-full at 1e-13": 1e-16})) is None


# --------------------------------------------------------------------------- through the engines

def _kuka() -> str:
    import pybullet_data
    return str(Path(pybullet_data.getDataPath()) / "kuka_iiwa" / "model_for_sdf.urdf")


@pytest.mark.crosscheck
def test_a_fast_clock_on_a_first_order_engine_fails_and_the_correct_engine_passes(tmp_path):
    """tests/fast_clock_mujoco.py: MuJoCo euler (first order) whose clock runs 1e-4 fast, on the KUKA fixed base
    under gravity.  Its error halves with the step (order 1.00, what the two-point test passed); its dt -> 0
    limit is 7.7e-5 m off the reference (measured), beyond the limit test's 1.5e-6 m (the two-point test it
    replaced passed it: pose error 1.7e-3 m, order 0.95).  Undamaged MuJoCo euler in the same run passes."""
    out = tmp_path / "out"
    env = {**os.environ, "REDHAM_PLUGINS": "fast_clock_mujoco", "PYTHONPATH": str(Path(__file__).parent)}
    r = subprocess.run([sys.executable, "-m", "redham", "validate", _kuka(), "--base", "fixed", "--engines",
                        "mujoco-fast-clock,mujoco", "--integrator", "mujoco-fast-clock=euler,mujoco=euler",
                        "--duration", "0.3", "--out", str(out)], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 1, r.stdout + r.stderr
    s = json.loads((out / "summary.json").read_text())
    v = s["verdicts"]
    assert v["mujoco-fast-clock"]["verdict"] == "fail" and v["mujoco"]["verdict"] == "pass", v
    runs = {x["id"]: x for x in s["runs"]}
    fast, good = runs["mujoco-fast-clock-euler-0.001"], runs["mujoco-euler-0.001"]
    assert abs(fast["limit_test"]["order"] - 1) < 0.1          # converges at its order: to the wrong limit
    assert fast["limit_test"]["limit_m"] > 10 * fast["limit_test"]["allowed_m"]
    # the power it states is below the bias it caught, and the same for the undamaged engine
    assert v["mujoco"]["power"]["bias_m"] < fast["limit_test"]["limit_m"]
    assert good["within_budget"] is True and fast["within_budget"] is False
    assert all(runs[p]["within_budget"] is False for p in fast["budget_source"]["paired_runs"])
    assert "would have caught" in r.stdout and "a bias >= " in v["mujoco"]["line"]
    report = (out / "report.html").read_text()
    assert "validation failed" in report and "would have caught" in report


def test_a_fixed_base_with_only_the_reduced_reference_is_refused_in_one_line(tmp_path, capsys):
    """Issue 27: `--base fixed --engines reference-reduced` raised ValueError (no reference to measure a floor
    against) and wrote a folder with complete: true and no verdicts.  Since issue 26 a fixed base reduces where
    its first joint is a symmetry; gravity across the kuka's vertical first axis makes it none."""
    from redham.harness.cli import main
    out = tmp_path / "out"
    assert main(["validate", _kuka(), "--base", "fixed", "--gravity", "9.81", "0", "0", "--engines",
                 "reference-reduced", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no reduced reference" in err[0] and "Traceback" not in err[0], err
    assert not out.exists()


# --------------------------------------------------------------------------- the verdicts, engine-free

def _summary(cases: dict, motion_m: float = 1.0):
    """A validate summary of engines (name -> deviation f(t, h) of the COM x, or "failed-half") on one body,
    the truth moving along x at 1 m/s, its trajectories, and conformance dicts that pass."""
    com = np.zeros((len(T), 1, 3))
    com[:, 0, 0] = T
    quat = np.tile([1.0, 0, 0, 0], (len(T), 1, 1))
    runs = [{"id": "reference-full", "engine": "reference-full", "integrator": "dop853", "dt": None, "status": "ok"}]
    trajectories = {}
    trajectories["reference-full"] = (com, quat)
    for e, f in cases.items():
        for k in (1, 2, 4):
            h = 1e-3 / k
            run = {"id": f"{e}-euler-{h:g}", "engine": e, "integrator": "euler", "dt": h, "status": "ok",
                   "metrics": {"com_error_max_m": 0.0, "orientation_error_max_rad": 0.0}}
            if f == "failed-half" and k == 2:
                run.update(status="failed", reason="TypeError: the adapter's step() got an unexpected argument")
            elif f == "blown-coarse" and k == 1:
                run.update(status="failed", reason="the engine returned a non-finite state at t = 0.5 s")
            else:
                c = com.copy()
                c[:, 0, 0] += 3 * h * 10 * T if isinstance(f, str) else f(T, h * 10)
                trajectories[run["id"]] = (c, quat)
            runs.append(run)
    floor = {"floor_m": 1e-14, "parts_m": {"reference-full vs reference-full at 1e-13": 1e-14}, "rho_m": 0.1,
             "size_m": 1.0, "motion_m": motion_m, "motion_min_m": 1e-10}
    summary = {"runs": runs, "reference_floor": floor, "duration": 1.0, "sample_dt": 0.01,
               "momentum": {"truth": "reference-full"}}
    conformance = [{"engine": e, "status": "ok", "reason": None, "states": 5, "passed": True,
                    "checks": {"mass matrix": {"value": 1e-15, "bound": 1e-8, "passed": True, "how": "test"}},
                    "accel_power_rel": 1e-10, "step_power_rel": 1e-6, "notes": []} for e in cases]
    return summary, conformance, trajectories


@pytest.fixture
def first_order(monkeypatch):
    """Every engine's "euler" is fixed-step of order 1 and computes in float64 (no engine is loaded)."""
    from redham.engines.base import Integrator
    from redham.harness import validate
    monkeypatch.setattr(validate, "_fixed_step", lambda e, i: Integrator(i, 1, True, 1e-3, ""))
    monkeypatch.setattr(validate, "engine_eps", lambda e: validate.EPS)


def test_verdicts_follow_the_limit_tests_and_state_their_power(first_order):
    from redham.harness.results import exit_status
    from redham.harness.validate import assess
    good = lambda t, h: 3 * h * t + h ** 2 * t ** 2            # noqa: E731   (h here is 10 x the engine's dt)
    cases = {"good": good, "biased": lambda t, h: good(t, h) + 1e-4 * t, "broken": "failed-half",
             "erratic": lambda t, h: ERRATIC[round(1e-2 / h)] * t * 1e-3, "unstable": "blown-coarse"}
    summary, conformance, trajectories = _summary(cases)
    v = assess(summary, conformance, trajectories)["verdicts"]
    assert {e: x["verdict"] for e, x in v.items()} == {"good": "pass", "biased": "fail", "broken": "fail",
                                                        "erratic": "inconclusive", "unstable": "inconclusive"}, v
    # a blow-up at the coarse step is the integrator's instability or a defect: not a fail, and it says so
    assert "the dt run failed (the engine returned a non-finite state" in v["unstable"]["line"]
    assert "run a smaller --dt (e.g. 0.00025)" in v["unstable"]["line"]
    runs = {r["id"]: r for r in summary["runs"]}
    assert [runs[f"good-euler-{h:g}"]["within_budget"] for h in (1e-3, 5e-4, 2.5e-4)] == [True] * 3
    assert [runs[f"broken-euler-{h:g}"]["within_budget"] for h in (1e-3, 5e-4, 2.5e-4)] == [False] * 3
    assert [runs[f"erratic-euler-{h:g}"]["within_budget"] for h in (1e-3, 5e-4, 2.5e-4)] == [None] * 3
    assert v["good"]["power"]["bias_m"] == runs["good-euler-0.001"]["limit_test"]["bias_power_m"] < 1e-4
    assert v["good"]["line"].startswith("would have caught ") and "a bias >= " in v["good"]["line"]
    assert "run --dt 0.00025" in v["erratic"]["line"] and v["erratic"]["power"]["bias_m"] is None
    assert "the dt/2 run failed" in v["broken"]["line"]
    assert exit_status({"runs": [], "verdicts": {"erratic": v["erratic"]}}) == 1     # inconclusive exits 1


def test_a_reference_that_barely_moved_is_vacuous_but_a_conformance_mismatch_still_fails(first_order):
    from redham.harness.validate import assess
    summary, conformance, trajectories = _summary({"good": lambda t, h: 3 * h * t, "bad": lambda t, h: 3 * h * t})
    summary["reference_floor"].update(motion_m=1e-13, motion_min_m=1e-10)
    conformance[1].update(passed=False, checks={"mass matrix": {"value": 1e-3, "bound": 1e-8, "passed": False,
                                                                "how": "test"}})
    v = assess(summary, conformance, trajectories)["verdicts"]
    assert v["good"]["verdict"] == "vacuous" and "nothing was tested" in v["good"]["line"], v
    assert "no trajectory bias (nothing moved)" in v["good"]["power"]["words"]
    assert v["bad"]["verdict"] == "fail", v
