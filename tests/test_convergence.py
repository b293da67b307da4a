"""The order-fitting logic of harness/convergence.py on synthetic error data (no engines).

Each case manufactures errors of a known law: a clean power law, one that
sinks into a round-off floor, one with an unstable tail, an error-controlled
plateau; the fit must find the law where the rules of docs/design.md allow it and
say "not measurable", with the right code, where they do not.
"""
from __future__ import annotations

import numpy as np
import pytest

from redham.harness import convergence as cv

#: np.polyfit on exact power-law data recovers the slope to round-off (~1e-14); 1e-10 leaves room.
EXACT_FIT_ATOL = 1e-10
SIZE = 1.0                          # system size (m) of the synthetic cases
DTS = [0.01 / n for n in (1, 2, 5, 10, 20, 50)]


def test_clean_second_order_line_is_fitted_exactly_over_every_step():
    e = [3.0 * d**2 for d in DTS]
    fit = cv.fit_order(DTS, e, nominal_order=2, floor=1e-14, size=SIZE)
    assert fit.code == "measured"
    np.testing.assert_allclose(fit.order, 2.0, atol=EXACT_FIT_ATOL, err_msg="fitted order")
    np.testing.assert_allclose(fit.C, 3.0, rtol=1e-9, err_msg="fitted constant")
    np.testing.assert_allclose(fit.window_dts, sorted(DTS), rtol=1e-15, err_msg="window")
    assert fit.onset_dt is None


def test_unsorted_steps_give_the_same_fit():
    order = [3, 0, 5, 1, 4, 2]
    d = [DTS[k] for k in order]
    fit = cv.fit_order(d, [3.0 * x**2 for x in d], nominal_order=2, floor=1e-14, size=SIZE)
    np.testing.assert_allclose(fit.order, 2.0, atol=EXACT_FIT_ATOL)


def test_round_off_floor_steps_are_left_out_of_the_fit():
    """e = 70 dt^4 + 1e-12: steps whose error is below 100 x the 1e-12 floor are excluded; the rest are
    fitted (the floor biases them by <= 1 %, so the slope stays within 0.05 of 4)."""
    dts = [0.01 / n for n in (1, 2, 3, 4, 5, 6, 8, 10)]
    e = np.array([70.0 * d**4 + 1e-12 for d in dts])     # 7e-7 .. 8e-11
    fit = cv.fit_order(dts, e, nominal_order=4, floor=1e-12, size=SIZE)
    assert fit.code == "measured"
    assert min(fit.window_dts) >= min(d for d, x in zip(dts, e) if x >= 100e-12)
    assert all(x >= 100e-12 for d, x in zip(dts, e) if d in fit.window_dts)
    np.testing.assert_allclose(fit.order, 4.0, atol=0.05, err_msg="order above the floor")


def test_everything_at_the_floor_is_not_measurable_for_that_reason():
    e = [2.3e-12 + 1e-15 * k for k in range(len(DTS))]
    fit = cv.fit_order(DTS, e, nominal_order=5, floor=2.3e-12, size=SIZE)
    assert fit.order is None and fit.code == "reference-floor"
    assert "not measurable" in fit.note and "reference" in fit.note


def test_two_steps_above_the_floor_are_not_enough():
    dts = [0.01, 0.005, 0.0025, 0.00125]
    e = [1e-8, 6e-10, 1e-11, 1e-12]            # only the first two are >= 100 x 1e-12
    fit = cv.fit_order(dts, e, nominal_order=4, floor=1e-12, size=SIZE)
    assert fit.code == "reference-floor"


def test_unstable_tail_is_cut_at_its_onset():
    """First order up to dt = 2e-3, then the error explodes (slope >> 1 + margin): the fit uses the
    stable steps only and reports where instability begins."""
    dts = [1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2]
    e = [0.5 * d for d in dts[:5]] + [0.5 * 5e-3 * 40.0, 0.5 * 1e-2 * 4000.0]
    fit = cv.fit_order(dts, e, nominal_order=1, floor=1e-14, size=SIZE)
    assert fit.code == "measured"
    np.testing.assert_allclose(fit.order, 1.0, atol=EXACT_FIT_ATOL)
    assert fit.onset_dt == 5e-3 and max(fit.window_dts) == 2e-3
    assert "unstable from dt = 0.005" in fit.note


def test_error_beyond_a_tenth_of_the_system_size_is_instability_whatever_its_slope():
    e = [20.0 * d for d in DTS]                # first order, but 0.2 m = 0.2 x the size at dt = 1e-2
    fit = cv.fit_order(DTS, e, nominal_order=1, floor=1e-14, size=SIZE)
    assert fit.code == "measured" and fit.onset_dt == 0.01 and max(fit.window_dts) == 0.005
    assert "system size" in fit.note
    np.testing.assert_allclose(fit.order, 1.0, atol=EXACT_FIT_ATOL)


def test_instability_that_leaves_two_steps_is_not_measurable():
    dts = [1e-3, 2e-3, 5e-3, 1e-2]
    e = [1e-6, 4e-6, 1e-2, 5.0]
    fit = cv.fit_order(dts, e, nominal_order=2, floor=1e-14, size=SIZE)
    assert fit.order is None and fit.code == "unstable"


def test_a_run_that_blew_up_marks_the_onset():
    dts = [1e-4, 2e-4, 5e-4, 1e-3, 2e-3]
    e = [0.5 * d for d in dts[:4]] + [np.nan]
    ok = [True, True, True, True, False]
    fit = cv.fit_order(dts, e, 1, 1e-14, SIZE, ok=ok, blown_up=[False] * 4 + [True])
    assert fit.code == "measured" and fit.onset_dt == 2e-3
    np.testing.assert_allclose(fit.order, 1.0, atol=EXACT_FIT_ATOL)


def test_error_controlled_plateau_is_not_the_order():
    """dt is a maximum step: the error follows dt^3 until the controller takes over, then stays flat."""
    e = [min(2.0 * d**3, 2.5e-10) for d in DTS]   # 2 dt^3 reaches 2.5e-10 at dt = 5e-4: two steps below
    fit = cv.fit_order(DTS, e, nominal_order=3, floor=1e-15, size=SIZE, error_controlled=True)
    assert fit.code == "error-controlled" and fit.order is None
    assert "accuracy target" in fit.note
    # the same data from a fixed-step integrator is not excused: it fits a (wrong) low order
    fixed = cv.fit_order(DTS, e, nominal_order=3, floor=1e-15, size=SIZE)
    assert fixed.code == "measured" and fixed.order < 2.0


def test_error_controlled_plateau_is_the_reason_even_below_100x_the_floor():
    """A plateau at 80x the floor: too low for a fit, but it is the controller, not the floor, that stops
    the error from following dt, and that is the reason given."""
    e = [min(1e-2 * d**2, 1.6e-10) * (1 + 0.01 * k) for k, d in enumerate(DTS)]
    fit = cv.fit_order(DTS, e, nominal_order=3, floor=2e-12, size=SIZE, error_controlled=True)
    assert fit.code == "error-controlled", fit.note
    fixed = cv.fit_order(DTS, e, nominal_order=3, floor=2e-12, size=SIZE)
    assert fixed.code == "reference-floor"


def test_error_controlled_with_three_steps_below_the_plateau_is_measured_there():
    e = [min(2.0 * d**3, 2e-9) for d in DTS]      # plateau from dt = 2e-3
    fit = cv.fit_order(DTS, e, nominal_order=3, floor=1e-15, size=SIZE, error_controlled=True)
    assert fit.code == "measured" and max(fit.window_dts) == 1e-3
    np.testing.assert_allclose(fit.order, 3.0, atol=EXACT_FIT_ATOL)


def test_sweep_steps_divide_the_sample_interval_and_are_log_spaced():
    steps = cv.sweep_steps(0.01, 0.01, 1e-4, 9)
    assert steps == sorted(steps) and len(set(steps)) == len(steps)
    n = [0.01 / s for s in steps]
    np.testing.assert_allclose(n, np.round(n), rtol=0, atol=1e-9, err_msg="0.01 / dt is an integer")
    ratios = np.diff(np.log(steps))
    assert ratios.max() / ratios.min() < 2.5          # roughly even in log dt after rounding n


@pytest.mark.parametrize("order,fixed", [(1, True), (2, True), (4, True), (5, True), (3, False)])
def test_default_sweeps_divide_the_sample_interval_and_include_the_default_step(order, fixed):
    steps = cv.default_sweep(0.01, order, fixed)
    n = [0.01 / s for s in steps]
    np.testing.assert_allclose(n, np.round(n), rtol=0, atol=1e-9)
    assert any(abs(s - 1e-3) < 1e-15 for s in steps) and max(steps) == 0.01


def test_envelope_covers_every_point():
    dts = [0.01, 0.005, 0.002, 0.001]
    e = [6.7e-9, 4.2e-10, 1e-11, 2.3e-12]
    C, p = cv.envelope(dts, e, 4.0, 0, 1e-3)
    assert p == 4.0 and all(C * d**p >= x * (1 - 1e-12) for d, x in zip(dts, e))
    C2, p2 = cv.envelope(dts, e, None, 4.0, 1e-3)
    assert all(C2 * d**p2 >= x * (1 - 1e-12) for d, x in zip(dts, e))
    # the free slope's bound at the default step is the tightest possible: the measured error there
    np.testing.assert_allclose(C2 * 1e-3**p2, 2.3e-12, rtol=1e-9)
