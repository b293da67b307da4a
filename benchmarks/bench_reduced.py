"""Cost of the reduced right-hand side against the full-order one and Pinocchio's ABA derivatives.

Systems: the paper 001 §6 spacecraft at mu = [0 mu1 0 mu2 0 0] and the
free-floating chains of ``bench_metric.py`` (N = 2 ... 32) at the generic
momentum of a random state (G_mu ~ SO(2) x R, the general case of 001 Thm 5.4).
Per call, in one run (CPU time, min over repeats): the reduced vector field
(``ReducedSystem.terms``: H~, its exact gradient, the 2-form blocks and the
solve of 002 (2.7)) in its numpy form (``numpy``) and by the compiled kernels
the reference integrates (``reduced``), the full-order RHS by its compiled
kernel (``compiled_hamilton_rhs``), Pinocchio's
``computeABADerivatives``; ratios; and growth exponents in N.

    .venv/bin/python benchmarks/bench_reduced.py [--repeat 5]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_metric import CHAIN_SIZES, chain_model, growth_exponent, per_call_us, pinocchio_model, pinocchio_state  # noqa: E402

from redham.reduction.integrate import compiled_hamilton_rhs  # noqa: E402
from redham.reduction.model import metric  # noqa: E402
from redham.reduction.reduced import reduce_state  # noqa: E402
from redham.scenarios.spacecraft import spacecraft6dof  # noqa: E402


def measure(model, q, v, repeat: int) -> dict:
    import pinocchio as pin
    sys_, q1, qbar, pbar = reduce_state(model, q, v)
    qt1 = np.zeros(sys_.n1)
    p = metric(model, q) @ v
    sys_.terms(qt1, qbar, pbar, None, q1)              # compile, or load from the cache, before timing
    model.compiled.hamilton_rhs(q, p)
    row = {"reduced_numpy": per_call_us(lambda: sys_.terms(qt1, qbar, pbar, None, q1, compiled=False), repeat),
           "reduced": per_call_us(lambda: sys_.terms(qt1, qbar, pbar, None, q1), repeat),
           "full": per_call_us(lambda: compiled_hamilton_rhs(model, q, p), repeat)}
    pm = pinocchio_model(model)
    pd = pm.createData()
    qp, vp = pinocchio_state(model, pm, q, v)
    tau = np.zeros(pm.nv)
    row["aba_deriv"] = per_call_us(lambda: pin.computeABADerivatives(pm, pd, qp, vp, tau), repeat)
    row["iso"] = sys_.iso.shape[1]
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(7)
    rows = []
    sc = spacecraft6dof()
    rows.append(("spacecraft6dof", sc.model.D, measure(sc.model, sc.q0, sc.v0, args.repeat)))
    for n in CHAIN_SIZES:
        m = chain_model(n)
        q = rng.uniform(-0.5, 0.5, m.D)
        v = rng.normal(size=m.D)
        rows.append((f"chain N={n}", m.D, measure(m, q, v, args.repeat)))
    print(f"{'system':<16} {'D':>3} {'dim G_mu':>8} {'numpy us':>9} {'reduced us':>11} {'full us':>9} "
          f"{'ABA-deriv us':>12} {'red/full':>9} {'red/ABAd':>9} {'full/ABAd':>9}")
    for name, D, r in rows:
        print(f"{name:<16} {D:>3} {r['iso']:>8} {r['reduced_numpy']:>9.1f} {r['reduced']:>11.1f} {r['full']:>9.1f} "
              f"{r['aba_deriv']:>12.1f} "
              f"{r['reduced'] / r['full']:>9.2f} {r['reduced'] / r['aba_deriv']:>9.1f} {r['full'] / r['aba_deriv']:>9.1f}")
    ns = np.array(CHAIN_SIZES, float)
    for key in ("reduced_numpy", "reduced", "full", "aba_deriv"):
        ts = np.array([r[key] for _, _, r in rows[1:]])
        print(f"growth exponent in N of {key:<13}: {growth_exponent(ns, ts):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
