"""Cost of the reference's metric and full-order right-hand side against Pinocchio on the same systems.

Systems: the paper 001 §6 spacecraft and free-floating chains of N = 2, 4, 8,
16, 32 bodies (a free base and N - 1 revolute joints about X, Y, X, ...; rod
links 0.3 m long along Z).  Each is built directly as a
:class:`~redham.reduction.model.MultibodyModel` and, joint for joint, through
Pinocchio's API (FreeFlyer, Spherical, RX/RY — what its URDF parser makes of
the same axes).

Timed per call (``timeit`` on CPU time, min over repeats of the mean over an
auto-ranged number of calls): our ``metric``, the full-order RHS (kinematics,
metric, Cholesky solve, exact gradients) in its numpy form ``hamilton_rhs``
(``rhs_numpy``) and as the reference integrates it, by the compiled kernel
(``rhs``, :func:`~redham.reduction.integrate.compiled_hamilton_rhs`), against
Pinocchio's ``crba``, ``aba`` and ``computeABADerivatives``; ratios
ours/Pinocchio; and the growth exponent in N of every column (least-squares
slope of log time against log N over the chains).

    .venv/bin/python benchmarks/bench_metric.py [--repeat 7] [--profile]
"""
from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import time
import timeit
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from redham.reduction import joints as J  # noqa: E402
from redham.reduction import lie  # noqa: E402
from redham.reduction.integrate import compiled_hamilton_rhs  # noqa: E402
from redham.reduction.model import Body, Joint, MultibodyModel, hamilton_rhs, joint_values, metric  # noqa: E402
from redham.scenarios.spacecraft import spacecraft_model  # noqa: E402

CHAIN_SIZES = (2, 4, 8, 16, 32)
LINK = 0.3


def chain_model(n: int) -> MultibodyModel:
    """A free base and ``n - 1`` revolute joints about X, Y, X, ... at the links' ends (rods along Z)."""
    bodies, joints = [], []
    for i in range(n):
        z0 = i * LINK
        m = 1.0 if i else 5.0
        rod = np.diag([m * LINK**2 / 12 + 1e-3, m * LINK**2 / 12 + 2e-3, 2e-3])
        bodies.append(Body(f"link{i}", m, rod, lie.se3(p=(0, 0, z0 + LINK / 2))))
        jt = J.free("YXZ") if i == 0 else J.revolute((1, 0, 0) if i % 2 else (0, 1, 0))
        joints.append(Joint(f"j{i}", jt, i - 1, i, lie.se3(p=(0, 0, z0))))
    return MultibodyModel(bodies, joints, name=f"chain{n}")


def pinocchio_model(ref: MultibodyModel):
    """The same system through Pinocchio's API (joint frame = our joint frame, inertia in it)."""
    import pinocchio as pin

    # Pinocchio's CRBA assumes every subtree occupies a contiguous range of joints (depth-first
    # labelling); the chains and the spacecraft are labelled so, which this checks.
    size = np.ones(ref.N, int)
    for i in range(ref.N - 1, 0, -1):
        if ref.parent[i] >= 0:
            size[ref.parent[i]] += size[i]
    for i in range(ref.N):
        assert all(ref.Ph[k, i] for k in range(i, i + size[i])), "model is not labelled depth-first"
    pm = pin.Model()
    pm.gravity = pin.Motion(np.asarray(ref.gravity, float), np.zeros(3))
    for i, jnt in enumerate(ref.joints):
        t = jnt.type
        if t.name == "free":
            jm = pin.JointModelFreeFlyer()
        elif t.name == "spherical":
            jm = pin.JointModelSpherical()
        elif t.name == "revolute":
            axis = np.asarray(t.params["axis"])
            jm = ({0: pin.JointModelRX, 1: pin.JointModelRY, 2: pin.JointModelRZ}[int(np.argmax(np.abs(axis)))]()
                  if np.isclose(np.abs(axis).max(), 1.0) and axis.max() > 0 else pin.JointModelRevoluteUnaligned(axis))
        else:
            raise NotImplementedError(t.name)
        parent_pose = np.eye(4) if jnt.parent < 0 else ref.joints[jnt.parent].pose
        X = lie.se3_inv(parent_pose) @ jnt.pose
        k = pm.addJoint(int(jnt.parent) + 1, jm, pin.SE3(X[:3, :3].copy(), X[:3, 3].copy()), jnt.name)
        c = lie.se3_inv(jnt.pose) @ ref.r_cm[i]
        b = ref.bodies[i]
        pm.appendBodyToJoint(k, pin.Inertia(b.mass, c[:3, 3].copy(), c[:3, :3] @ b.inertia @ c[:3, :3].T),
                             pin.SE3.Identity())
    return pm


def pinocchio_state(ref: MultibodyModel, pm, q: np.ndarray, v: np.ndarray):
    """Pinocchio's (q, v) for our chart state: quaternions, body-frame twists (FreeFlyer, Spherical)."""
    import pinocchio as pin

    ys, Ts = joint_values(ref, q)
    qp, vp = [], []
    for i, jnt in enumerate(ref.joints):
        y, w = ys[i], Ts[i] @ v[ref.coords(i)]
        if jnt.type.name == "free":
            qp += [y[:3, 3], pin.Quaternion(y[:3, :3]).coeffs()]
            vp.append(w)
        elif jnt.type.name == "spherical":
            qp.append(pin.Quaternion(y[:3, :3]).coeffs())
            vp.append(w[3:])
        else:
            qp.append(q[ref.coords(i)])
            vp.append(v[ref.coords(i)])
    return np.concatenate(qp), np.concatenate(vp)


def per_call_us(fn, repeat: int) -> float:
    """Microseconds per call: min over ``repeat`` runs of an auto-ranged number of calls.

    The clock is this process's CPU time (``time.process_time``), not wall time, so other load on
    the machine (a shared 2-core box) does not inflate the figures; every timed call is
    single-threaded, so CPU time is the call's own cost.
    """
    t = timeit.Timer(fn, timer=time.process_time)
    number, _ = t.autorange()
    return min(t.repeat(repeat=repeat, number=number)) / number * 1e6


def measure(ref: MultibodyModel, repeat: int, rng: np.random.Generator) -> dict:
    q = rng.uniform(-0.8, 0.8, ref.D)
    v = rng.normal(size=ref.D)
    p = metric(ref, q) @ v
    ref.compiled.hamilton_rhs(q, p)                     # compile, or load from the cache, before timing
    row = {"metric": per_call_us(lambda: metric(ref, q), repeat),
           "rhs_numpy": per_call_us(lambda: hamilton_rhs(ref, q, p), repeat),
           "rhs": per_call_us(lambda: compiled_hamilton_rhs(ref, q, p), repeat)}
    try:
        import pinocchio as pin
    except ImportError:
        return row
    pm = pinocchio_model(ref)
    pd = pm.createData()
    qp, vp = pinocchio_state(ref, pm, q, v)
    tau = np.zeros(pm.nv)
    # Same system on both sides: K = B^T M B with v_pin = B v (linear in v, so B column by column).
    B = np.stack([pinocchio_state(ref, pm, q, e)[1] for e in np.eye(ref.D)], axis=1)
    M = pin.crba(pm, pd, qp)
    M = np.triu(M) + np.triu(M, 1).T
    K = metric(ref, q)
    row["dev"] = float(np.linalg.norm(K - B.T @ M @ B) / np.linalg.norm(K))
    row["crba"] = per_call_us(lambda: pin.crba(pm, pd, qp), repeat)
    row["aba"] = per_call_us(lambda: pin.aba(pm, pd, qp, vp, tau), repeat)
    row["aba_deriv"] = per_call_us(lambda: pin.computeABADerivatives(pm, pd, qp, vp, tau), repeat)
    return row


def growth_exponent(ns, ts) -> float:
    """Least-squares slope of log t against log N."""
    return float(np.polyfit(np.log(ns), np.log(ts), 1)[0])


def profile_rhs(ref: MultibodyModel, calls: int = 300, top: int = 18) -> str:
    rng = np.random.default_rng(0)
    q = rng.uniform(-0.8, 0.8, ref.D)
    p = metric(ref, q) @ rng.normal(size=ref.D)
    pr = cProfile.Profile()
    pr.enable()
    for _ in range(calls):
        hamilton_rhs(ref, q, p)
    pr.disable()
    s = io.StringIO()
    s.write(f"cProfile of {calls} calls of hamilton_rhs on {ref.name} (D = {ref.D})\n")
    pstats.Stats(pr, stream=s).sort_stats("cumulative").print_stats(top)
    pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(top)
    return s.getvalue()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7, help="timeit repeats (the minimum is reported)")
    ap.add_argument("--profile", action="store_true", help="cProfile hamilton_rhs on the largest chain")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(20261213)
    systems = [("spacecraft 001 §6", spacecraft_model())] + [(f"chain N={n}", chain_model(n)) for n in CHAIN_SIZES]
    rows = []
    for label, ref in systems:
        rows.append((label, ref, measure(ref, args.repeat, rng)))
    have_pin = "crba" in rows[0][2]

    cols = ["metric", "rhs_numpy", "rhs"] + (["crba", "aba", "aba_deriv"] if have_pin else [])
    head = f"{'system':<15}{'N':>4}{'D':>4}" + "".join(f"{c:>12}" for c in cols)
    if have_pin:
        head += f"{'metric/crba':>13}{'rhs/aba':>10}{'rhs/abaD':>10}"
    print("per-call time in microseconds (min over repeats)")
    print(head)
    print("-" * len(head))
    for label, ref, r in rows:
        line = f"{label:<15}{ref.N:>4}{ref.D:>4}" + "".join(f"{r[c]:>12.1f}" for c in cols)
        if have_pin:
            line += f"{r['metric'] / r['crba']:>13.0f}{r['rhs'] / r['aba']:>10.0f}{r['rhs'] / r['aba_deriv']:>10.1f}"
        print(line)
    if have_pin:
        print(f"(||K - B^T M_crba B|| / ||K|| <= {max(r['dev'] for _, _, r in rows):.1e} on every system)")
    chains = [(ref.N, r) for label, ref, r in rows if label.startswith("chain")]
    ns = np.array([n for n, _ in chains], float)
    print("-" * len(head))
    print(f"{'growth N^k':<23}" + "".join(f"{growth_exponent(ns, [r[c] for _, r in chains]):>12.2f}" for c in cols))
    if not have_pin:
        print("(pinocchio not installed: Pinocchio columns omitted)")
    if args.profile:
        print()
        print(profile_rhs(chain_model(CHAIN_SIZES[-1])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
