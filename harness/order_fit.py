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


# --------------------------------------------------------------------------- the limit test (issue 30)
#
# A fixed-step configuration run at h, h/2 and h/4 gives three trajectories x(h) = x0 + a h^p + b h^(p+1) + ...
# (the asymptotic expansion of a one-step method's global error).  Richardson's extrapolation of the two finest,
# ``L = x(h/4) + (x(h/4) - x(h/2)) / (2^p - 1)``, is x0 to O(h^(p+1)); the same of the two coarsest, ``Lc``, too,
# and ``|L - Lc| / (2^(p+1) - 1)`` estimates the next-order term left in L.  The engine's own dt -> 0 limit must
# then agree with the reference: a defect that does not vanish with dt (a clock, a state-handling slip, a wrong
# force) shows as a distance of L from the reference far beyond that estimate, whatever the integrator's order.

#: Safety factor on the next-order estimate: Roache's grid convergence index uses 3 for a study whose observed
#: order is not verified closely (P. J. Roache, J. Fluids Eng. 116 (1994) 405-413; 1.25 when it is); ours is
#: verified only to ORDER_TOL, so 3.  The measured ratio of a correct engine's |L - reference| to the estimate is
#: in docs/convergence.md ("The limit test").
LIMIT_SAFETY = 3.0
#: The observed order log2(|x(h) - x(h/2)| / |x(h/2) - x(h/4)|) must lie in [p - ORDER_TOL, p + 1 + ORDER_TOL] for
#: the steps to count as asymptotic (issue 5's tolerance on a measured order).  Above p the leading terms a h^p and
#: b h^(p+1) compete (a small a: the reacher's first-order engines measure 2.3); the extrapolation removes a h^p
#: exactly and, for a remainder of pure order q, |L - x0| / |E| is 3.0 at q -> p+, 1.0 at q = p + 1 and below 1
#: beyond (docs/convergence.md), within LIMIT_SAFETY.  Further above, higher terms or instability rule.
ORDER_TOL = 0.5
#: Shorter horizons tried (prefixes of the same runs, so they cost nothing) when the whole one is not asymptotic:
#: T / 2, T / 4, T / 8.  A chaotic system's discretisation error grows ~exponentially in time, so halving the
#: horizon shrinks it far more than halving the step would.
HORIZON_HALVINGS = 3
#: A horizon holds at least this many sample intervals (so that it is a trajectory, not a point).
MIN_HORIZON_SAMPLES = 2


def pose_norm(x: np.ndarray) -> np.ndarray:
    """The pose norm of deviations (..., 6) = (COM in m, rho x rotation vector in m): the larger of the two parts
    (docs/design.md §4.1, as the validate pose error)."""
    return np.maximum(np.linalg.norm(x[..., :3], axis=-1), np.linalg.norm(x[..., 3:], axis=-1))


def richardson_limit(x_h: np.ndarray, x_h2: np.ndarray, x_h4: np.ndarray, p: float):
    """``(L, E)``: the extrapolated h -> 0 limit of three trajectories at h, h/2, h/4 of a method of order p
    (arrays of the same shape) and, per element, the next-order estimate of L's remaining error (module notes)."""
    r = 2.0 ** p - 1.0
    L = x_h4 + (x_h4 - x_h2) / r
    Lc = x_h2 + (x_h2 - x_h) / r
    return L, (L - Lc) / (2.0 ** (p + 1) - 1.0)


@dataclass
class LimitTest:
    """The outcome of :func:`limit_test` over the horizon it settled on (all lengths in m)."""

    outcome: str                  # "pass" | "fail" | "inconclusive"
    samples: int                  # the horizon: samples 0 .. samples - 1 of the runs
    order: float | None           # observed order of the self-convergence (None: step-independent at the floor)
    change_m: float               # max |x(h) - x(h/2)|: the coarse run's discretisation error, to O(2^-p)
    limit_m: float                # max |L - reference|: the engine's extrapolated limit against the reference
    estimate_m: float             # max |E|: the next-order estimate of L's error
    allowed_m: float              # LIMIT_SAFETY x estimate + the resolution: a larger limit_m fails
    bias_power_m: float           # the smallest bias of the engine's limit the test would surely have caught
    note: str
    tried: list                   # (samples, why not asymptotic) of the longer horizons given up


def limit_test(dev_h: np.ndarray, dev_h2: np.ndarray, dev_h4: np.ndarray, nominal_order: float,
               resolution: float, motion: np.ndarray, motion_min: float) -> LimitTest:
    """The limit test of three runs at h, h/2, h/4, given as deviations from the reference (S, N, 6) in pose
    coordinates (COM in m, rho x rotation vector in m; :func:`pose_norm`).

    ``resolution`` (m) is what float64 leaves unresolved: ROUNDOFF_FACTOR x the larger of the reference's
    measured floor and the engine's round-off (harness/validate.py); ``motion[k]`` the reference's pose distance
    from its start at sample k; a horizon whose motion is below ``motion_min`` tests nothing.  The horizons are
    the whole run and its prefixes of 1/2, 1/4, 1/8 (:data:`HORIZON_HALVINGS`); the longest on which the steps
    are asymptotic is judged:

    * asymptotic: the finest change ``max |x(h/2) - x(h/4)|`` is within ``resolution`` (the trajectory no longer
      depends on the step: step-independent at the floor), or the observed order lies in [p - ORDER_TOL,
      p + 1 + ORDER_TOL] and the coarse run's error ``max |x(h) - x(h/2)| / (1 - 2^-p)`` is at most SIZE_FRACTION of the
      motion over the horizon;
    * pass when ``max |L| <= LIMIT_SAFETY max |E| + resolution``, else fail.

    None asymptotic: ``inconclusive``, with why for each horizon tried.  The power: the engine's limit may be
    off its computed L by LIMIT_SAFETY x the estimate and the reference off the truth by up to ``resolution``, so
    a bias of the engine's limit larger than ``allowed + LIMIT_SAFETY max |E| + resolution`` is surely caught.
    """
    S = dev_h.shape[0]
    L, E = richardson_limit(dev_h, dev_h2, dev_h4, nominal_order)
    dL, dE = pose_norm(L), pose_norm(E)
    d_c, d_f = pose_norm(dev_h - dev_h2), pose_norm(dev_h2 - dev_h4)
    tried = []
    for k in range(HORIZON_HALVINGS + 1):
        n = (S - 1) // 2 ** k + 1
        if n - 1 < MIN_HORIZON_SAMPLES:
            break
        change, fine, mot = float(d_c[:n].max()), float(d_f[:n].max()), float(motion[:n].max())
        if mot < motion_min:
            tried.append((n, f"the reference moved {mot:.1e} m, below {motion_min:.1e} m"))
            break
        at_floor = fine <= resolution
        order = None if at_floor else (float(np.log2(change / fine)) if fine > 0 else float("inf"))
        error = change / (1 - 2.0 ** -nominal_order)
        why = None
        if not at_floor and not nominal_order - ORDER_TOL <= order <= nominal_order + 1 + ORDER_TOL:
            why = (f"observed order {order:.2f}, outside [{nominal_order - ORDER_TOL:g}, "
                   f"{nominal_order + 1 + ORDER_TOL:g}]")
        elif not at_floor and error > SIZE_FRACTION * mot:
            why = f"the error at h, {error:.1e} m, exceeds {SIZE_FRACTION:g} of the motion ({mot:.1e} m)"
        if why:
            tried.append((n, why))
            continue
        lim, est = float(dL[:n].max()), float(dE[:n].max())
        allowed = LIMIT_SAFETY * est + resolution
        power = allowed + LIMIT_SAFETY * est + resolution       # the docstring's bound
        how = ("step-independent at the floor (change h/2 -> h/4 " f"{fine:.1e} m <= {resolution:.1e} m)"
               if at_floor else f"observed order {order:.2f}")
        note = (f"limit {lim:.1e} m from the reference, allowed {allowed:.1e} m (3 x the next-order estimate "
                f"{est:.1e} m + {resolution:.1e} m); {how}")
        return LimitTest("pass" if lim <= allowed else "fail", n, order, change, lim, est, allowed, power, note,
                         tried)
    return LimitTest("inconclusive", tried[-1][0] if tried else S, None, float(d_c.max()), float(dL.max()),
                     float(dE.max()), float("nan"), float("nan"),
                     "; ".join(f"over {n - 1} samples: {why}" for n, why in tried), tried)
