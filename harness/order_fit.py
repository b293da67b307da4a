"""The order fit of a convergence study (docs/convergence.md): the steps studied, the fitted order of
``e = C dt^p`` and the power-law envelope a budget is drawn from.

:func:`fit_order` fits the order p over a window of at least :data:`MIN_STEPS`
consecutive steps whose errors are

* at least :data:`FLOOR_FACTOR` times the reference's own error (the floor,
  :func:`redham.harness.convergence.reference_floor`), so the reference
  contributes at most 1 % of every error fitted; and
* below the onset of instability: the smallest step at which the error exceeds
  :data:`SIZE_FRACTION` of the system's size, a run blows up (a non-finite
  state), or the error grows between two consecutive steps faster than the
  nominal order allows (local slope above ``nominal + GROWTH_MARGIN``);
* for an error-controlled integrator (``dt`` is only its largest step), below
  the step from which the error stops following dt (local slope under
  ``nominal - GROWTH_MARGIN`` between errors >= :data:`PLATEAU_FLOOR_FACTOR` x
  the floor): there the accuracy target, not dt, sets it.  Such a plateau
  is the reason given even where the floor alone would also prevent a fit.

Otherwise the order is *not measurable* and the fit says why, with one of the
codes of :data:`CODES`.  Nothing here runs an engine: the studies that feed it
are :mod:`redham.harness.convergence`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Errors fitted lie at least this factor above the reference's own error (it then biases them by <= 1 %).
FLOOR_FACTOR = 100.0
#: An error above this fraction of the system's size is not "converging", whatever its slope.
SIZE_FRACTION = 0.1
#: Between two consecutive steps, a local slope above nominal + this margin is growth faster than the
#: nominal order predicts: the start of instability.  One order of margin leaves room for the
#: pre-asymptotic wobble of a convergent method (measured local slopes stay within ~0.3 of the fit).
GROWTH_MARGIN = 1.0
#: The plateau of an error-controlled integrator is judged on errors at least this factor above the floor:
#: a floor contamination of <= 10 % moves a local slope by < 0.15, far less than the drop of one order
#: that marks the plateau, so it shows even where fewer than 3 steps reach FLOOR_FACTOR x the floor.
PLATEAU_FLOOR_FACTOR = 10.0
#: The fewest consecutive usable steps a fitted order rests on (docs/design.md).
MIN_STEPS = 3

#: Outcome of a fit: ``measured`` or why the order is not measurable.
CODES = {
    "measured": "the order was fitted",
    "reference-floor": f"fewer than {MIN_STEPS} steps have errors >= {FLOOR_FACTOR:g} x the reference's own error",
    "unstable": f"instability leaves fewer than {MIN_STEPS} usable steps above the reference floor",
    "error-controlled": (f"the error stops following the (maximum) step before {MIN_STEPS} usable steps: the "
                         "controller's accuracy target sets it"),
    "failed": f"fewer than {MIN_STEPS} runs finished",
    "unsupported": "the engine cannot represent the scenario",
}


def sweep_steps(sample_dt: float, dt_max: float, dt_min: float, count: int) -> list[float]:
    """About ``count`` log-spaced steps in [dt_min, dt_max], each ``sample_dt / n`` for an integer n (ascending).

    Steps must divide the sample interval (the harness samples every run on
    the same grid), so n is rounded; duplicates after rounding are dropped.
    """
    n_lo = max(1, math.ceil(sample_dt / dt_max - 1e-9))
    n_hi = max(n_lo, math.floor(sample_dt / dt_min + 1e-9))
    ns = sorted({int(round(n)) for n in np.geomspace(n_lo, n_hi, count)}, reverse=True)
    return [sample_dt / n for n in ns]


#: Divisors n of the sample interval (dt = sample_dt / n) of a full study.  First- and second-order and
#: error-controlled schemes: the 1-2-5 series to sample_dt / 50 (their errors stay far above the floor).
#: Higher orders: every n to 10 (dt >= 1e-3 at sample_dt = 0.01), because their errors reach the
#: reference floor (~1e-12 m) near dt = 1e-3 and the fit needs several steps above 100x it.
LOW_ORDER_DIVISORS = (1, 2, 5, 10, 20, 50)
HIGH_ORDER_DIVISORS = (1, 2, 3, 4, 5, 6, 8, 10)


def default_sweep(sample_dt: float, nominal_order: int, fixed_step: bool = True) -> list[float]:
    """The steps of a full study of an integrator (ascending); see the divisor tables above."""
    ns = HIGH_ORDER_DIVISORS if (fixed_step and nominal_order >= 3) else LOW_ORDER_DIVISORS
    return [sample_dt / n for n in sorted(ns, reverse=True)]


@dataclass
class OrderFit:
    """The fitted order (None if not measurable), its constant, the window used, a code and a sentence."""

    order: float | None
    C: float | None
    window_dts: list[float]
    code: str
    note: str
    onset_dt: float | None = None
    onset_kind: str | None = None        # "unstable" or "accuracy-limited" (an error-controlled plateau)


def fit_order(dts, errors, nominal_order: float, floor: float, size: float, ok=None,
              blown_up=None, error_controlled: bool = False) -> OrderFit:
    """Fit log(error) = log(C) + p log(dt) over the usable window (module docstring).

    ``ok[k]`` says run k finished (its error is meaningful); ``blown_up[k]``
    that it failed with a non-finite state (an instability);
    ``error_controlled`` that dt is the largest step of an error-controlled
    integrator.  Steps need not be sorted.
    """
    dts = np.asarray(dts, float)
    errors = np.asarray(errors, float)
    n = len(dts)
    ok = np.ones(n, bool) if ok is None else np.asarray(ok, bool) & np.isfinite(errors)
    blown_up = np.zeros(n, bool) if blown_up is None else np.asarray(blown_up, bool)
    order = np.argsort(dts)
    thr = FLOOR_FACTOR * floor
    onset, onset_why, prev, limited = None, "", None, False
    for k in order:
        if blown_up[k]:
            onset, onset_why = dts[k], f"the run at dt = {dts[k]:.3g} s blew up"
            break
        if not ok[k]:
            continue
        if errors[k] > SIZE_FRACTION * size:
            onset, onset_why = dts[k], (f"the error at dt = {dts[k]:.3g} s, {errors[k]:.3g} m, exceeds "
                                        f"{SIZE_FRACTION:g} of the system size ({size:.3g} m)")
            break
        s = (math.log(errors[k] / errors[prev]) / math.log(dts[k] / dts[prev])
             if prev is not None and errors[prev] > 0 and errors[k] > 0 else None)
        if s is not None and errors[prev] >= thr and errors[k] >= thr and s > nominal_order + GROWTH_MARGIN:
            onset, onset_why = dts[k], (f"the error grows with slope {s:.2f} from dt = {dts[prev]:.3g} to "
                                        f"{dts[k]:.3g} s, faster than order {nominal_order} + {GROWTH_MARGIN:g}")
            break
        if s is not None and error_controlled and min(errors[prev], errors[k]) >= PLATEAU_FLOOR_FACTOR * floor:
            if s < nominal_order - GROWTH_MARGIN:
                onset, onset_why = dts[k], (f"error-controlled: the error grows with slope {s:.2f} only from "
                                            f"dt = {dts[prev]:.3g} to {dts[k]:.3g} s; the accuracy target, not "
                                            f"dt, sets it")
                limited = True
                break
        prev = k
    above = ok & (errors >= thr)
    usable = above & (dts < onset if onset is not None else True)
    # the longest run of consecutive usable steps (in ascending dt)
    best: list[int] = []
    cur: list[int] = []
    for k in order:
        if usable[k]:
            cur.append(int(k))
            if len(cur) > len(best):
                best = list(cur)
        else:
            cur = []
    kind = None if onset is None else ("accuracy-limited" if limited else "unstable")
    onset_note = "" if onset is None else (f"; {onset_why}" if limited else
                                           f"; unstable from dt = {onset:.3g} s ({onset_why})")
    if len(best) >= MIN_STEPS:
        x, y = np.log(dts[best]), np.log(errors[best])
        p, logc = np.polyfit(x, y, 1)
        w = sorted(float(d) for d in dts[best])
        return OrderFit(float(p), float(math.exp(logc)), w, "measured",
                        f"fitted over dt = {w[0]:.3g} .. {w[-1]:.3g} s ({len(best)} steps, errors >= "
                        f"{FLOOR_FACTOR:g} x the reference's {floor:.2g} m)" + onset_note, onset, kind)
    n_ok = int(ok.sum())
    if n_ok < MIN_STEPS:
        return OrderFit(None, None, [], "failed", f"not measurable: only {n_ok} of {n} runs finished" + onset_note,
                        onset, kind)
    if limited:
        return OrderFit(None, None, [], "error-controlled",
                        f"not measurable: {len(best)} consecutive usable steps before the error stops following dt"
                        + onset_note, onset, kind)
    if int(above.sum()) < MIN_STEPS:
        return OrderFit(None, None, [], "reference-floor",
                        f"not measurable: only {int(above.sum())} of {n} steps have COM errors >= {FLOOR_FACTOR:g} x "
                        f"the reference's own error ({floor:.2g} m); the engine is as accurate as the reference "
                        f"there" + onset_note, onset, kind)
    return OrderFit(None, None, [], "unstable",
                    f"not measurable: {len(best)} consecutive usable steps below the onset of instability"
                    + onset_note, onset, kind)


def envelope(dts, errors, p_fixed: float | None, p_max: float, dt_ref: float) -> tuple[float, float]:
    """``(C, p)`` with ``C dt_k^p >= e_k`` at every given step.

    With ``p_fixed`` the slope is given (the fitted order) and C is the smallest constant that covers
    every step; otherwise p in [0, p_max] (steps of 0.01) is the one whose covering C gives the smallest
    bound at ``dt_ref`` (the integrator's default step).
    """
    d, e = np.asarray(dts, float), np.asarray(errors, float)
    if p_fixed is not None:
        return float(np.max(e / d ** p_fixed)), float(p_fixed)
    best = None
    for p in np.round(np.arange(0.0, p_max + 1e-9, 0.01), 2):
        C = float(np.max(e / d ** p))
        bound = C * dt_ref ** p
        if best is None or bound < best[0] * (1 - 1e-12):
            best = (bound, C, float(p))
    return best[1], best[2]
