"""A scenario made from a robot file and the `redham validate` initial-state convention (docs/design.md).

A URDF here; MJCF and SDF through :mod:`redham.scenarios.robot_files`, which
calls :func:`model_scenario` on the model the engine's parser gave.

The base starts as the base rule says (:mod:`redham.reduction.link_tree`: a
mounted root link at the world identity, a file's free body at its pose in
the file); ``base_twist`` is the base link's body twist (linear, then
angular, in the base link frame); ``joint_positions`` / ``joint_rates`` give
one value per coordinate of each movable joint in the file's joint order, in
the file's coordinates.  A free base means zero gravity unless ``gravity``
says otherwise.

When none of the three is given the state is the *default excitation*, drawn
from ``numpy.random.default_rng(seed)`` so that every body moves
(:func:`default_excitation`): a validation from rest in zero gravity tests
nothing.  It is kept inside the file's joint limits over the duration
(:func:`within_limits`) unless ``ignore_limits``.  ``at_rest`` asks for rest
explicitly.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from redham.reduction.integrate import simulate_full
from redham.reduction.model import com_body_twists, joint_values, kinematics, kinetic_energy
from redham.reduction.urdf import import_urdf

from .base import Scenario

# The default excitation (docs/design.md §5.3).  Positions: uniform in +-ANGLE_RANGE rad / +-LENGTH_RANGE m
# (inside a joint's <limit> where the file gives one), wide enough to leave the symmetric zero pose and clear of
# the Euler charts' singular middle angle (pi/2).  Rates: a random sign times a magnitude uniform in
# RATE_RANGE rad/s (or LINEAR_RATE_RANGE m/s): bounded away from zero, so every joint moves.
ANGLE_RANGE = 0.5
LENGTH_RANGE = 0.05
RATE_RANGE = (0.5, 1.0)
LINEAR_RATE_RANGE = (0.05, 0.1)
#: a body moves when its COM twist (m/s, rad/s) has at least this norm; the draws give ~0.5
MOVING_BODY_MIN = 1e-3
_REDRAWS = 10

#: Within the limits: the default excitation is run in the full reference (LIMIT_RTOL: the limits are checked
#: to ~1e-6 of the motion, far finer than any limit margin matters) and, while a joint leaves the file's range,
#: its rates are halved, at most LIMIT_HALVINGS times; then the duration is cut to the last sample inside.
LIMIT_RTOL = 1e-8
LIMIT_HALVINGS = 3
#: Positions are drawn this share of a joint's range (at most a quarter of the drawn interval) away from its
#: limits (a1's calf, drawn 0.005 rad from its limit and moving towards it, left it within 0.05 s even at an
#: eighth of its rate)
LIMIT_MARGIN = 0.1


def excitation_how(start: str, base_moves: bool = True) -> str:
    """The default excitation in one sentence, the base's start as the base rule puts it."""
    base = ", the base's included" if base_moves else ""
    return (f"default excitation: {start}; each joint coordinate uniform in +-{ANGLE_RANGE:g} rad or "
            f"+-{LENGTH_RANGE:g} m (kept {LIMIT_MARGIN:.0%} of the range off the joint's limits); every "
            f"coordinate's rate{base}, a "
            f"random sign times a magnitude uniform in [{RATE_RANGE[0]:g}, {RATE_RANGE[1]:g}] rad/s or "
            f"[{LINEAR_RATE_RANGE[0]:g}, {LINEAR_RATE_RANGE[1]:g}] m/s; numpy default_rng(seed)")


EXCITATION_HOW = excitation_how("the base link frame at the world identity")


def _angular(model) -> np.ndarray:
    """Per coordinate: True where its generator rotates (an angle), False for a translation."""
    return np.concatenate([np.any(j.type.basis[:, 3:] != 0, axis=1) for j in model.joints])


def _position_range(angular: bool, limits) -> tuple[float, float]:
    r = ANGLE_RANGE if angular else LENGTH_RANGE
    if limits is None:
        return -r, r
    lo, hi = max(-r, limits[0]), min(r, limits[1])
    if lo >= hi:                                 # a limit range clear of zero: draw inside the limits
        lo, hi = limits
    margin = min(LIMIT_MARGIN * (limits[1] - limits[0]), 0.25 * (hi - lo))     # kept off an end that is a limit
    return lo + (margin if lo == limits[0] else 0.0), hi - (margin if hi == limits[1] else 0.0)


def _limit(model, limits: dict, i: int, a: int):
    """The range of coordinate ``a`` (of joint ``i``): a one-coordinate joint's by its name, a product
    joint's factor by the coordinate's name (MJCF)."""
    j = model.joints[i]
    return limits.get(j.name) if j.type.dof == 1 else limits.get(model.coordinate_names[a])


def default_excitation(model, nb: int, limits: dict, seed: int,
                       start: str = "the base link frame at the world identity") -> tuple[np.ndarray, np.ndarray, dict]:
    """(q0, v0, record) of the default excitation (module constants); the record states the draw, the
    kinetic energy and the slowest body.  Redraws (at most 10 times) while some body is at rest."""
    rng = np.random.default_rng(seed)
    angular = _angular(model)
    starts = np.cumsum([0] + [j.type.dof for j in model.joints])
    ranges = []
    for i, j in enumerate(model.joints):
        ranges += [_position_range(angular[a], _limit(model, limits, i, a)) for a in range(starts[i], starts[i + 1])]
    for _ in range(_REDRAWS):
        q0 = np.array([rng.uniform(lo, hi) for lo, hi in ranges])
        q0[:nb] = 0.0                                       # the base starts at the world identity
        mags = np.where(angular, rng.uniform(*RATE_RANGE, model.D), rng.uniform(*LINEAR_RATE_RANGE, model.D))
        v0 = rng.choice([-1.0, 1.0], model.D) * mags
        speeds = np.linalg.norm(com_body_twists(model, kinematics(model, q0), v0), axis=1)
        if speeds.min() >= MOVING_BODY_MIN:
            break
    k = int(np.argmin(speeds))
    return q0, v0, {"seed": int(seed), "how": excitation_how(start, nb > 0),
                    "kinetic_energy_J": kinetic_energy(model, q0, v0),
                    "slowest_body": model.bodies[k].name, "slowest_body_twist_norm": float(speeds[k]),
                    "every_body_moves": bool(speeds.min() >= MOVING_BODY_MIN)}


def within_limits(model, q0, v0, duration: float, sample_dt: float, limits: dict) -> tuple[np.ndarray, float, dict]:
    """(v0, duration, record): the default excitation kept inside the file's joint limits over the validated
    duration (LIMIT_RTOL, LIMIT_HALVINGS): rates halved, then the duration cut, each stated in the record,
    which also gives the largest excursion (coordinate, range reached, limits).  Limits stay out of the
    dynamics: this only chooses the state and the duration."""
    starts = np.cumsum([0] + [j.type.dof for j in model.joints])
    checked = [(a, lim) for i in range(len(model.joints)) for a in range(starts[i], starts[i + 1])
               if (lim := _limit(model, limits, i, a)) is not None]
    if not checked:
        return v0, duration, {"checked": 0}
    idx = np.array([a for a, _ in checked])
    lo, hi = np.array([lim[0] for _, lim in checked]), np.array([lim[1] for _, lim in checked])
    v, scale = np.array(v0, float), 1.0
    for halving in range(LIMIT_HALVINGS + 1):
        tr = simulate_full(model, q0, v, duration, sample_dt, rtol=LIMIT_RTOL, atol=LIMIT_RTOL * 1e-2)
        q = tr.q[:, idx]
        outside = np.maximum(lo - q, q - hi).max(axis=1) > 0       # per sample: some joint out of its range
        if not outside.any() or halving == LIMIT_HALVINGS:
            break
        v, scale = 0.5 * v, 0.5 * scale
    T, how = duration, []
    if scale < 1:
        how.append(f"rates scaled by {scale:g}")
    if outside.any():
        first = int(np.argmax(outside))
        T = max(1, first - 1) * sample_dt
        how.append(f"duration cut from {duration:g} s to {T:g} s (a joint leaves its range at "
                   f"{tr.t[first]:.3g} s)")
        q = q[:first]
    lo_q, hi_q = q.min(axis=0), q.max(axis=0)
    share = np.maximum((hi_q - lo_q) / (hi - lo), 0)
    k = int(np.argmax(share))
    return v, T, {"checked": len(checked), "how": "; ".join(how) or "inside the limits as drawn",
                  "rates_scale": scale, "duration_s": T,
                  "largest_excursion": {"coordinate": model.coordinate_names[idx[k]], "reached": [lo_q[k], hi_q[k]],
                                        "limits": [lo[k], hi[k]], "share_of_range": float(share[k])}}


def urdf_scenario(path, base: str | None = None, joint_positions=None, joint_rates=None, base_twist=None,
                  duration: float = 1.0, gravity=None, sample_dt: float = 0.01, seed: int | None = None,
                  at_rest: bool = False, repair_inertia: bool = False, mimic: str = "refuse",
                  lenient_xml: bool = False, ignore_limits: bool = False) -> Scenario:
    """Raises ValueError with a one-line message for anything unusable (URDF, counts, a state that is both
    given and asked at rest or drawn); the import opt-ins are :func:`redham.reduction.urdf.import_urdf`'s."""
    got = import_urdf(path, base=base, gravity=gravity, repair_inertia=repair_inertia, mimic=mimic,
                      lenient_xml=lenient_xml)
    return model_scenario(got.model, f"urdf:{Path(str(path)).stem}",
                          f"{path} on a {got.base['kind']} base ({got.base['how']})",
                          {"urdf": str(path), "base": got.base}, got.base, joint_positions, joint_rates, base_twist,
                          duration, sample_dt, seed=seed, at_rest=at_rest, limits=got.limits, changes=got.changes,
                          ignore_limits=ignore_limits)


def model_scenario(model, name: str, description: str, params: dict, base: dict, joint_positions=None,
                   joint_rates=None, base_twist=None, duration: float = 1.0, sample_dt: float = 0.01,
                   seed: int | None = None, at_rest: bool = False, limits: dict | None = None,
                   changes=(), offsets: dict | None = None, ignore_limits: bool = False) -> Scenario:
    """The validate initial-state convention on a robot model, whatever its file format: a given state,
    rest (``at_rest``) or the default excitation (``seed``, inside ``limits``: joint name -> (lower,
    upper), over the duration unless ``ignore_limits``, :func:`within_limits`).  ``base`` is the import's
    base record (:class:`redham.reduction.link_tree.Assembly`); ``offsets`` (coordinate index -> the file's
    value at q = 0) turn the file's coordinates of ``joint_positions`` into the model's.  ``params`` gains
    the state's provenance (``initial_state``) and the import's ``changes``."""
    nb = model.joints[0].type.dof if base.get("joint") == model.joints[0].name else 0
    n_joint = model.D - nb
    offset = np.zeros(model.D)
    for a, x in (offsets or {}).items():
        offset[a] = x
    given = [n for n, x in (("--joint-positions", joint_positions), ("--joint-rates", joint_rates),
                            ("--base-twist", base_twist)) if x is not None]
    if given and at_rest:
        raise ValueError(f"--at-rest starts from rest; it cannot be combined with {', '.join(given)}")
    if given and seed is not None:
        raise ValueError(f"--seed draws the default excitation, which a given state ({', '.join(given)}) replaces")
    if at_rest and seed is not None:
        raise ValueError("--seed draws the default excitation; --at-rest starts from rest instead")
    if not given and not at_rest:
        q0, v0, record = default_excitation(model, nb, limits or {}, 0 if seed is None else seed, base["start"])
        model.check_chart(q0)
        if not ignore_limits:
            v0, duration, record["limits"] = within_limits(model, q0, v0, duration, sample_dt, limits or {})
            if record["limits"].get("how", "inside the limits as drawn") != "inside the limits as drawn":
                record["how"] += f"; kept inside the file's joint limits: {record['limits']['how']}"
                record["kinetic_energy_J"] = kinetic_energy(model, q0, v0)
                record["slowest_body_twist_norm"] *= record["limits"]["rates_scale"]
        else:
            record["how"] += "; the file's joint limits ignored (--ignore-limits)"
        return _scenario(name, description, params, model, q0, v0, duration, sample_dt, record, changes, offset)
    jp = np.zeros(n_joint) if joint_positions is None else np.asarray(joint_positions, float) - offset[nb:]
    jr = np.zeros(n_joint) if joint_rates is None else np.asarray(joint_rates, float)
    for option, arr in (("--joint-positions", jp), ("--joint-rates", jr)):
        if arr.shape != (n_joint,):
            raise ValueError(f"{option} needs {n_joint} values (one per coordinate of each movable joint: "
                             f"{', '.join(model.coordinate_names[nb:])}), got {arr.size}")
    q0 = np.concatenate([np.zeros(nb), jp])
    v0 = np.concatenate([np.zeros(nb), jr])
    if base_twist is not None:
        tw = np.asarray(base_twist, float)
        if tw.shape != (6,):
            raise ValueError(f"--base-twist needs 6 values (vx vy vz wx wy wz), got {tw.size}")
        if not nb:
            raise ValueError("--base-twist applies to a free or planar base only")
        _, Ts = joint_values(model, q0)                 # the base joint's frame is the base link frame
        v0[:nb] = np.linalg.lstsq(Ts[0], tw, rcond=None)[0]
        if np.abs(Ts[0] @ v0[:nb] - tw).max() > 1e-12 * max(1.0, np.abs(tw).max()):
            raise ValueError("--base-twist leaves the planar base's plane: only vx, vy and wz may be non-zero")
    model.check_chart(q0)                  # a state on a chart's singular set: refused, naming the coordinate
    how = "at rest (--at-rest)" if at_rest else f"given ({', '.join(given)}; the rest 0)"
    record = {"seed": None, "how": how, "start": base["start"], "kinetic_energy_J": kinetic_energy(model, q0, v0)}
    return _scenario(name, description, params, model, q0, v0, duration, sample_dt, record, changes, offset)


def _scenario(name, description, params, model, q0, v0, duration, sample_dt, record, changes, offset) -> Scenario:
    if np.any(offset):                     # the file's coordinates (MJCF ref): q + offset
        record["q0_file"] = (q0 + offset).tolist()
    return Scenario(name, description, model, q0, v0, duration=duration, sample_dt=sample_dt,
                    params={**params, "initial_state": record, "changes": list(changes)})
