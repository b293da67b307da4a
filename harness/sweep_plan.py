"""The sweep file and what it expands to: the TOML schema, the plan of runs, and the content keys.

The sweep file (read with :mod:`tomllib`; docs/sweeps.md has a full example)::

    name = "nightly"                       # optional; default the file's stem
    scenarios = ["spacecraft6dof"]         # registered scenarios (redham list)
    engines = ["pybullet", "mujoco"]       # or "all"; the two references always run
    integrators = ["euler", "rk4"]         # optional; each engine runs those it offers.  Or a table
                                           #   {mujoco = ["rk4"], pybullet = "default"}; omitted: defaults
    steps = [1e-3, 5e-4]                   # optional; omitted: each integrator's default step
    durations = [0.2]                      # optional; omitted: each scenario's own duration
    seeds = [0, 1, 2]                      # optional; 0 is the scenario's own initial state, n > 0 adds
    perturbation = 0.05                    #   perturbation * N(0, 1) (numpy default_rng(n)) to every q0, v0

    [[urdf]]                               # robot files (URDF, MJCF or SDF: the format is read from the
    path = "robots/arm.urdf"               #   file), the redham validate initial-state convention; the
                                           #   path is relative to the sweep file
    base = "free"                          # free | fixed | planar
    joint_positions = [0.1, -0.2]          # optional: joint_rates, base_twist, gravity, duration, name

Every run is identified by a content hash (:func:`run_key`) of the scenario
name, the model (:func:`model_description`), the initial state, the sample
interval, the engine and its version, the integrator, the step, the
duration and the redham version.  Floats enter the hash at 12 significant
digits with |x| < 1e-13 taken as 0, so round-off in how a model was built
(say, an eigendecomposition on another machine) does not change a key.  The
*match key* is the same hash without the two versions; ``redham compare``
lines runs up by it, so an engine upgrade meets its own baseline.

The keys of a controlled scenario's runs (``Scenario.tracking``, paper 002 Thm 3) also hold the
control period its closed loops run at (``control_dt``); an uncontrolled scenario's keys have no
such field.  Seeds > 0 are refused for it: the controller is designed at the scenario's momentum
and desired trajectory, which a velocity perturbation would change.

The package version does not change with every edit, so each run also records the fingerprint of
the source that made it (:func:`source_fingerprint`): provenance, not part of the key.
"""
from __future__ import annotations

import hashlib
import json
import math
import tomllib
from contextlib import nullcontext
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

# `import redham.x`, not `from redham import x`: redham's __getattr__ answers the name `scenarios` by
# importing redham.api, which imports this module through harness.compare (a cycle in a fresh worker).
import redham.engines
import redham.reduction
import redham.scenarios
from redham.scenarios import Scenario, get_scenario
from redham.scenarios.robot_files import robot_file_scenario
from redham.scenarios.tracking import tracking_setup

from . import inputs
from .inputs import BadInput, engine_configs, parse_engines
from .runner import redham_version, run_id

SCHEMA = 1
DEFAULT_PERTURBATION = 0.05
#: the most runs a sweep may plan (the two references of each instance count as two): 10^5 runs at the ~1 s
#: a short run takes is more than a day on a workstation's cores; the product of the lists is counted before
#: any run is expanded, so a mistyped sweep of 10^9 points is refused at once
MAX_SWEEP_RUNS = 100_000
REFERENCE_INTEGRATOR = "dop853"
_SIG_DIGITS = 12
_ZERO = 1e-13
_TOP_KEYS = {"name", "scenarios", "urdf", "engines", "integrators", "steps", "durations", "seeds", "perturbation"}
_URDF_KEYS = {"path", "name", "base", "joint_positions", "joint_rates", "base_twist", "gravity", "duration"}


class SweepInputError(BadInput):
    """A sweep file or option that cannot be used; ``str(e)`` is one line (``redham sweep`` exits 2)."""


# --------------------------------------------------------------------------- content hashes

def _canon(x):
    """JSON-ready form with floats as fixed-precision strings (see the module docstring)."""
    if isinstance(x, dict):
        return {str(k): _canon(v) for k, v in sorted(x.items(), key=lambda kv: str(kv[0]))}
    if isinstance(x, (list, tuple)):
        return [_canon(v) for v in x]
    if isinstance(x, np.ndarray):
        return _canon(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        if not math.isfinite(v):
            return repr(v)
        return "0" if abs(v) < _ZERO else format(v, f".{_SIG_DIGITS}g")
    if x is None or isinstance(x, str):
        return x
    return repr(x)


def content_hash(obj) -> str:
    """SHA-256 (first 24 hex digits) of the canonical JSON of ``obj``."""
    text = json.dumps(_canon(obj), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def model_description(model) -> dict:
    """Everything of a MultibodyModel that its dynamics depend on, plus its body and joint names."""
    return {
        "gravity": model.gravity,
        "bodies": [{"name": b.name, "mass": b.mass, "inertia": np.asarray(b.inertia, float),
                    "com_pose": np.asarray(b.com_pose, float),
                    "link_pose": None if b.link_pose is None else np.asarray(b.link_pose, float)}
                   for b in model.bodies],
        "joints": [{"name": j.name, "type": j.type.name, "factors": [f.name for f in j.type.factors],
                    "basis": j.type.basis, "params": j.type.params, "parent": int(j.parent),
                    "child": int(j.child), "pose": np.asarray(j.pose, float)} for j in model.joints],
    }


def is_controlled(sc: Scenario) -> bool:
    """A controlled scenario (paper 002 Thm 3): runs closed-loop (:mod:`redham.harness.closed_loop`)."""
    return sc.tracking is not None


def control_period(sc: Scenario) -> float:
    """The control period a sweep's closed loops of ``sc`` run at: the setup's default."""
    return float(tracking_setup(sc).control_dt)


def key_fields(sc: Scenario, duration: float, engine: str, integrator: str | None, dt: float | None,
               model_hash: str | None = None) -> dict:
    """The version-free identity of a run: what ``redham compare`` matches on.

    A controlled scenario's runs also carry the control period (``control_dt``); an uncontrolled
    scenario's fields have no such entry, so its keys are those of before closed loops were swept.
    """
    f = {"schema": SCHEMA, "scenario": sc.name,
         "model": model_hash or content_hash(model_description(sc.model)),
         "q0": np.asarray(sc.q0, float), "v0": np.asarray(sc.v0, float), "sample_dt": sc.sample_dt,
         "engine": engine, "integrator": integrator, "dt": dt, "duration": duration}
    if is_controlled(sc):
        f["control_dt"] = control_period(sc)
    return f


def source_fingerprint() -> str:
    """redham's version plus a hash of the source that results depend on: every file of reduction/,
    engines/ and scenarios/, and harness/runner.py, metrics.py (the metrics) and closed_loop.py
    (the closed loops and metrics of controlled scenarios).

    Provenance, not part of the key: a key with it would make every edit anywhere in those
    folders redo a whole sweep, and race with edits made while a sweep runs.
    """
    h = hashlib.sha256()
    for root in (Path(redham.reduction.__file__).parent, Path(redham.engines.__file__).parent,
                 Path(redham.scenarios.__file__).parent):
        for f in sorted(root.rglob("*")):
            if f.is_file() and "__pycache__" not in f.parts and f.suffix != ".pyc":
                h.update(f"{root.name}/{f.relative_to(root).as_posix()}".encode() + b"\0" + f.read_bytes())
    for name in ("runner.py", "metrics.py", "closed_loop.py"):
        h.update(f"harness/{name}".encode() + b"\0" + Path(__file__).with_name(name).read_bytes())
    return f"{redham_version()}+src.{h.hexdigest()[:12]}"


def run_key(fields: dict, engine_version: str, redham_version: str) -> tuple[str, str]:
    """(key, match_key): the content hash with and without the engine and redham versions."""
    return (content_hash({**fields, "engine_version": engine_version, "redham_version": redham_version}),
            content_hash(fields))


# --------------------------------------------------------------------------- the plan

@dataclass
class Case:
    """One scenario instance: a model, an initial state (seed) and a duration."""

    label: str
    scenario: Scenario
    seed: int
    duration: float
    fixed_base: bool
    model_hash: str


@dataclass
class RunSpec:
    """One run of the plan; for ``reference-full`` and ``reference-reduced`` one task makes both."""

    case: Case
    engine: str
    engine_version: str
    engine_module: str | None
    integrator: str | None
    dt: float | None
    key: str
    match_key: str
    label: str

    @property
    def reference(self) -> bool:
        return self.engine.startswith("reference")


@dataclass
class Plan:
    name: str
    path: Path
    text: str
    cases: list[Case]
    runs: list[RunSpec]                 # per case: reference-reduced, reference-full, then the engine runs
    redham_version: str

    def references(self, case: Case) -> tuple[RunSpec, RunSpec]:
        red, full = (r for r in self.runs if r.case is case and r.reference)
        return red, full


def _numbers(d: dict, key: str, default, positive: bool = True, integer: bool = False) -> list | None:
    if key not in d:
        return default
    v = d[key]
    items = v if isinstance(v, list) else [v]
    kind = "integers" if integer else "numbers"
    ok = all(isinstance(x, int) and not isinstance(x, bool) if integer else
             isinstance(x, (int, float)) and not isinstance(x, bool) for x in items)
    if not ok or not items:
        raise SweepInputError(f"`{key}` must be a non-empty list of {kind}, got {v!r}")
    for x in items:
        if integer and x < 0:
            raise SweepInputError(f"`{key}` must be non-negative, got {x}")
        if not integer and (not math.isfinite(x) or (positive and x <= 0)):
            raise SweepInputError(f"`{key}` must be positive and finite, got {x}")
    out = [int(x) if integer else float(x) for x in items]
    return list(dict.fromkeys(out))


#: the lengths and bounds of a [[urdf]] entry's vectors (the command line's, harness/inputs.py)
_VECTOR_RULES = {"base_twist": (6, inputs.MAX_STATE), "gravity": (3, inputs.MAX_GRAVITY),
                 "joint_positions": (None, inputs.MAX_STATE), "joint_rates": (None, inputs.MAX_STATE)}


def _vector(t: dict, key: str, where: str):
    if key not in t:
        return None
    v = t[key]
    if not isinstance(v, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        raise SweepInputError(f"{where}: `{key}` must be a list of numbers, got {v!r}")
    n, bound = _VECTOR_RULES[key]
    try:
        return inputs.vector(f"`{key}`", v, n, bound).tolist()
    except BadInput as e:
        raise SweepInputError(f"{where}: {e}") from None


def _label(name, what: str) -> str:
    """A sweep or case name: a non-empty one-line string without '/' (it names files and progress lines)."""
    if not isinstance(name, str) or not name or "/" in name or not name.isprintable():
        raise SweepInputError(f"{what} must be a non-empty string without '/', newlines or control characters, "
                              f"got {name!r}")
    return name


def _seeded(sc: Scenario, seed: int, amplitude: float) -> Scenario:
    if seed == 0:
        return sc
    if is_controlled(sc):
        raise SweepInputError(f"seeds > 0 perturb the initial velocity, which would change the momentum of the "
                              f"controlled scenario {sc.name!r} (its controller is designed at the scenario's "
                              f"momentum and desired trajectory); use seeds = [0] for it")
    if sc.constraints is not None:
        raise SweepInputError(f"seeds > 0 perturb the initial velocity, which would violate the constraints of "
                              f"scenario {sc.name!r}; use seeds = [0] for it")
    rng = np.random.default_rng(seed)
    q0 = np.asarray(sc.q0, float) + amplitude * rng.standard_normal(sc.model.D)
    v0 = np.asarray(sc.v0, float) + amplitude * rng.standard_normal(sc.model.D)
    try:                                     # the command line's bound on an initial state
        inputs.vector(f"seed {seed}'s initial positions", q0)
        inputs.vector(f"seed {seed}'s initial velocities", v0)
    except BadInput as e:
        raise SweepInputError(f"scenario {sc.name!r}: {e} (lower `perturbation`)") from None
    try:
        sc.model.check_chart(q0)
    except ValueError as e:
        raise SweepInputError(f"seed {seed} puts scenario {sc.name!r} on a chart singularity: "
                              f"{str(e).splitlines()[0]}") from None
    return replace(sc, q0=q0, v0=v0, params={**sc.params, "seed": seed, "perturbation": amplitude})


def _sources(doc: dict, base_dir: Path, timeout: float | None = None) -> list[tuple[str, Scenario, bool, float | None]]:
    """(label stem, scenario, fixed base?, the source's own duration or None) per scenario and URDF;
    each robot file is checked before it is opened and its import bounded by ``timeout`` (s) if given."""
    out = []
    names = doc.get("scenarios", [])
    if isinstance(names, str):
        names = [names]
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise SweepInputError(f"`scenarios` must be a list of scenario names, got {names!r}")
    for n in names:
        try:
            sc = get_scenario(n)
        except ValueError as e:
            raise SweepInputError(str(e)) from None
        out.append((sc.name, sc, False, None))
    urdfs = doc.get("urdf", [])
    if isinstance(urdfs, dict):
        urdfs = [urdfs]
    if not isinstance(urdfs, list) or not all(isinstance(u, dict) for u in urdfs):
        raise SweepInputError("`urdf` must be an array of tables ([[urdf]] with a `path`)")
    for k, u in enumerate(urdfs):
        where = f"urdf #{k + 1}"
        unknown = set(u) - _URDF_KEYS
        if unknown:
            raise SweepInputError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}; "
                                  f"known: {', '.join(sorted(_URDF_KEYS))}")
        if not isinstance(u.get("path"), str):
            raise SweepInputError(f"{where}: needs `path`, the robot file (relative to the sweep file)")
        path = (base_dir / u["path"]).resolve() if not Path(u["path"]).is_absolute() else Path(u["path"])
        try:
            inputs.regular_file(path, "robot file")
        except BadInput as e:
            raise SweepInputError(f"{where} ({u['path']}): {e}") from None
        base = u.get("base", "free")
        if base not in ("free", "fixed", "planar"):
            raise SweepInputError(f"{where}: `base` must be free, fixed or planar, got {base!r}")
        own = _numbers(u, "duration", None)
        state = {k: _vector(u, k, where) for k in ("joint_positions", "joint_rates", "base_twist", "gravity")}
        if "name" in u:
            _label(u["name"], f"{where}: `name`")
        try:
            with inputs.bounded(timeout, f"{where}: the import of {u['path']}") if timeout else nullcontext():
                sc = robot_file_scenario(path, base=base, duration=own[0] if own else 1.0, **state)
        except BadInput as e:
            raise SweepInputError(str(e)) from None
        except (ValueError, OSError) as e:
            raise SweepInputError(f"{where} ({u['path']}): {str(e).splitlines()[0]}") from None
        label = u.get("name", sc.name)
        out.append((label, sc, base == "fixed", sc.duration))
    if not out:
        raise SweepInputError("the sweep names no `scenarios` and no [[urdf]]: nothing to run")
    return out


def _engines(doc: dict) -> list[str]:
    v = doc.get("engines", "all")
    return parse_engines([v] if isinstance(v, str) else v, "`engines`")[1]


def _configs(engines: list[str], doc: dict, steps: list[float] | None) -> dict[str, tuple[str, str | None, list]]:
    """engine -> (version, module, [(integrator, dt)]); an unavailable engine keeps its runs (unsupported)."""
    return engine_configs(engines, doc.get("integrators"), steps, where="`integrators`")


def load_sweep(path, timeout: float | None = None) -> Plan:
    """Read and expand a sweep file; :class:`SweepInputError` with one line for anything unusable.
    ``timeout`` (s) bounds each robot file's import (``redham sweep --timeout``)."""
    try:
        p = inputs.regular_file(path, "sweep file")
    except BadInput as e:
        raise SweepInputError(str(e)) from None
    try:
        text = p.read_text()
        doc = tomllib.loads(text)
    except (OSError, UnicodeDecodeError) as e:
        raise SweepInputError(f"{p}: unreadable: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise SweepInputError(f"{p}: not valid TOML: {str(e).splitlines()[0]}") from None
    unknown = set(doc) - _TOP_KEYS
    if unknown:
        raise SweepInputError(f"{p}: unknown key(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(_TOP_KEYS))}")
    name = doc.get("name", p.stem)
    try:
        _label(name, "`name`")
        sources = _sources(doc, p.parent, timeout)
        engines = _engines(doc)
        steps = _numbers(doc, "steps", None)
        for dt in steps or []:
            inputs.number("`steps`", dt, lo=inputs.MIN_STEP_S)
        durations = _numbers(doc, "durations", None)
        for _, sc0, _, own in sources:
            for T in durations or [own or sc0.duration]:
                inputs.check_steps([], sc0.sample_dt, T)          # the sample count, before any engine
        seeds = _numbers(doc, "seeds", [0], integer=True)
        amp = _numbers(doc, "perturbation", [DEFAULT_PERTURBATION], positive=False)
        if len(amp) != 1:
            raise SweepInputError(f"`perturbation` must be one number, got {doc['perturbation']!r}")
        inputs.number("`perturbation`", amp[0], lo=0.0, hi=inputs.MAX_STATE)
        configs = _configs(engines, doc, steps)
        n_cases = sum(len(durations or [own or sc0.duration]) for _, sc0, _, own in sources) * len(seeds)
        n_runs = n_cases * (2 + sum(len(cfg) for _, _, cfg in configs.values()))
        if n_runs > MAX_SWEEP_RUNS:
            raise SweepInputError(f"the sweep plans {n_runs:.3g} runs ({n_cases:.3g} scenario instances, each with "
                                  f"its two references and the engine runs); at most {MAX_SWEEP_RUNS} are allowed: "
                                  f"shorten its lists or split it")
    except BadInput as e:           # SweepInputError included
        raise SweepInputError(f"{p}: {e}") from None
    rv = redham_version()
    cases, runs, labels = [], [], {}
    for stem, sc0, fixed, own in sources:
        for T in (durations or [own or sc0.duration]):
            for seed in seeds:
                try:
                    sc = _seeded(sc0, seed, amp[0])
                except SweepInputError as e:
                    raise SweepInputError(f"{p}: {e}") from None
                label = f"{stem}{f'~s{seed}' if seed else ''}@{T:g}s"
                mh = content_hash(model_description(sc.model))
                case = Case(label, sc, seed, T, fixed, mh)
                ref_fields = key_fields(sc, T, "reference-reduced", REFERENCE_INTEGRATOR, None, mh)
                ident = content_hash(ref_fields)
                if label in labels:
                    if labels[label] == ident:
                        continue        # the same scenario instance listed twice
                    raise SweepInputError(f"{p}: two different scenario instances are both labelled {label!r}; "
                                          "give the [[urdf]] entries distinct `name`s")
                labels[label] = ident
                cases.append(case)
                for ref in ("reference-reduced", "reference-full"):
                    f = key_fields(sc, T, ref, REFERENCE_INTEGRATOR, None, mh)
                    k, mk = run_key(f, rv, rv)
                    runs.append(RunSpec(case, ref, rv, None, REFERENCE_INTEGRATOR, None, k, mk, f"{label}/{ref}"))
                for e, (version, module, cfg) in configs.items():
                    for integ, dt in cfg:
                        try:
                            inputs.check_steps([dt], sc.sample_dt, T, what=f"step ({e} {integ})")
                        except BadInput as err:
                            raise SweepInputError(f"{p}: {label}: {err}") from None
                        f = key_fields(sc, T, e, integ, dt, mh)
                        k, mk = run_key(f, version, rv)
                        runs.append(RunSpec(case, e, version, module, integ, dt, k, mk,
                                            f"{label}/{run_id(e, integ, dt)}"))
    return Plan(name, p, text, cases, runs, rv)

