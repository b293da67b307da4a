"""The engine Protocol and the registry of adapters.

An adapter turns a reference :class:`~redham.reduction.model.MultibodyModel` into an
engine's own model and hands back states in the reference's conventions
(docs/design.md): joint coordinates and velocities in the reference's charts,
link-frame world poses and COM world positions.  It does no mechanics of
its own beyond converting conventions.  Importing this module never imports
an engine: each adapter module is imported on first request, so a missing
engine makes only its own adapter unavailable, with the reason.

Unavailable means *not installed*: the adapter's import raised ModuleNotFoundError for the engine's
own package (:data:`ENGINE_PACKAGES`).  Anything else an adapter raises while loading (an installed
engine whose API changed: a renamed attribute, a failing shared library) is :class:`EngineBroken`,
which the harness turns into a ``failed`` run with the exception's line, never ``unsupported``.
"""
from __future__ import annotations

import importlib
import importlib.util
import os
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Protocol, runtime_checkable

import numpy as np

from redham.reduction.model import MultibodyModel
from redham.reduction.plugins import guarded_import, load_plugins


class EngineUnavailable(RuntimeError):
    """The engine cannot be used on this machine: its package is not installed (or, the subclass
    :class:`EngineBroken`, its adapter failed to load)."""


class EngineBroken(EngineUnavailable):
    """The engine's package is installed but its adapter failed to load (an engine release whose API
    changed): every run of it is ``failed`` with ``str(e)``, the exception's line, never ``unsupported``."""


class Unsupported(ValueError):
    """The model uses something the engine cannot represent; ``str(e)`` is the reason."""


@dataclass(frozen=True)
class Integrator:
    """An integrator an engine offers: its name, nominal order, fixed or error-controlled step."""

    name: str
    order: int
    fixed_step: bool = True
    default_dt: float = 1e-3
    note: str = ""


@dataclass
class JointSupport:
    """How an engine represents a joint type: ``native``, ``composed`` or ``unsupported`` (with the reason)."""

    mode: str
    detail: str = ""


@runtime_checkable
class Simulation(Protocol):
    """One engine instance of one model, stepping with one integrator and step."""

    #: how the wheel-ground contact was realised (parameters, calibration): the run's stated reason;
    #: None without contact
    contact_note: str | None

    def set_state(self, q: np.ndarray, v: np.ndarray) -> None: ...
    def get_state(self) -> tuple[np.ndarray, np.ndarray]: ...  # FloatingPointError: non-finite, or the engine warned
    def link_poses(self) -> np.ndarray: ...          # (N, 4, 4) world poses of the link frames
    def com_positions(self) -> np.ndarray: ...       # (N, 3) world COM positions

    def advance(self, steps: int, tau: np.ndarray | None = None) -> None:
        """``steps`` engine steps with ``tau`` (generalised forces, reference coordinates) held.

        This is the timed region (``wall_time_s``): one native multi-step call where the engine has
        one, otherwise a tight loop of its step call, and nothing else per step but re-applying
        ``tau`` where the engine clears forces after a step or their engine image changes with the
        state.  It reads and checks nothing: :meth:`get_state` raises for a state that went
        non-finite or an engine warning in the interval.
        """

    def mass_matrix(self) -> np.ndarray: ...         # engine's own, mapped to reference coordinates
    def accelerations(self, tau: np.ndarray | None = None) -> np.ndarray: ...  # reference-coordinate qddot
    def energy(self) -> float | None: ...            # engine-native, None where the engine has no API
    def momentum(self) -> np.ndarray | None: ...     # engine-native spatial momentum about the world origin
    def close(self) -> None: ...

    # Optional (harness/engine_loop.py reads a simulation without them at every sample as it passes):
    # an open loop records ``raw_state()`` per sample and, after the run, puts each back with
    # ``restore_raw`` before the reads above (docs/engines.md §8.1).
    # def raw_state(self) -> np.ndarray: the engine's own state, copied, one float array;
    #     FloatingPointError if the engine warned (the loop tests finiteness itself)
    # def restore_raw(self, raw: np.ndarray) -> None: that state back into the engine, exactly


@runtime_checkable
class EngineAdapter(Protocol):
    """An engine behind redham's conventions.  Everything the harness asks of an engine is here."""

    name: str

    def version(self) -> str: ...
    def integrators(self) -> dict[str, Integrator]: ...
    def default_configs(self) -> list[tuple[str, float]]: ...           # (integrator, dt) run by default
    def joint_support(self) -> dict[str, JointSupport]: ...             # joint type name -> how represented

    def contact_support(self, integrator: str) -> str | None:
        """None when the engine realises a scenario's wheel-ground contact (a description dict, see
        redham.scenarios.rover.rover_contact) with ``integrator``; otherwise the reason it does not."""

    def build(self, model: MultibodyModel, integrator: str, dt: float,
              contact: dict | None = None) -> Simulation:
        """The model in the engine, with the contact when given; raises :class:`Unsupported` with the
        reason for anything it cannot represent."""


#: engine name -> module that defines ``ADAPTER`` (imported on first use).
ENGINE_MODULES: dict[str, str] = {
    "drake": "redham.engines.drake",
    "pybullet": "redham.engines.pybullet",
    "mujoco": "redham.engines.mujoco",
    "dart": "redham.engines.dart",
    "mujoco-warp": "redham.engines.mujoco_warp",
}

#: engine name -> the top-level package whose absence makes it unavailable (not installed); a plugin
#: states its own with :func:`register_engine` (``package``).
ENGINE_PACKAGES: dict[str, str] = {"drake": "pydrake", "pybullet": "pybullet", "mujoco": "mujoco",
                                   "dart": "dartpy", "mujoco-warp": "mujoco_warp"}

#: Optional engines (an extra of the distribution, not a dependency) -> how to install them.  ``--engines all``
#: leaves out an optional engine whose package is not installed (harness/inputs.py): its absence is the normal
#: case, not a finding.  The four engines above are dependencies, so their absence is listed.
OPTIONAL_ENGINES: dict[str, str] = {"mujoco-warp": "pip install redham[warp]"}


def optional_not_installed(name: str) -> bool:
    """Whether ``name`` is an optional engine whose package is not installed (found without importing it)."""
    key = name.lower()
    return key in OPTIONAL_ENGINES and importlib.util.find_spec(ENGINE_PACKAGES[key]) is None


_cache: dict[str, EngineAdapter | EngineUnavailable] = {}


#: entry-point group of installed engine plugins: name = the engine's name, value = its module
ENTRY_POINT_GROUP = "redham.engines"


def register_engine(name: str, module: str, package: str | None = None) -> None:
    """Make ``module`` (which defines ``ADAPTER``) the engine ``name``; ``package`` is the top-level
    package the engine needs (its absence makes the engine unavailable rather than broken; default:
    any package outside redham and outside ``module``'s own)."""
    key = name.lower()
    ENGINE_MODULES[key] = module
    if package is not None:
        ENGINE_PACKAGES[key] = package
    _cache.pop(key, None)


def _not_installed(key: str, e: BaseException) -> bool:
    """Whether ``e``, raised importing engine ``key``'s adapter, says that the engine's own package is
    not installed (ModuleNotFoundError for it or one of its submodules)."""
    if not isinstance(e, ModuleNotFoundError) or not e.name:
        return False
    top = e.name.split(".")[0]
    if key in ENGINE_PACKAGES:
        return top == ENGINE_PACKAGES[key]
    return top not in ("redham", ENGINE_MODULES[key].split(".")[0])


def _load_failure(name: str, e: BaseException) -> EngineUnavailable:
    """The exception the registry keeps for an adapter that failed to import: unavailable when the
    engine's package is absent, else broken, with the exception's line and where it was raised."""
    if _not_installed(name.lower(), e):
        return EngineUnavailable(f"{name}: not installed ({type(e).__name__}: {e})")
    tb = e.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    where = f" at {tb.tb_frame.f_code.co_filename}:{tb.tb_lineno}" if tb is not None else ""
    return EngineBroken(f"{name}: the adapter failed to load{where}: {type(e).__name__}: {e}")


def load_user_plugins() -> None:
    """Register the user's plugins: joint types and engines from entry points and from the modules
    named in ``REDHAM_PLUGINS`` (:mod:`redham.reduction.plugins`).  The command line calls it first,
    and so does every worker process, so a plugin engine runs where the built-in ones run.
    Raises ValueError (one line) for a plugin that fails to load."""
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        register_engine(ep.name, ep.value)
    load_plugins()


def _adapter_or_error(module: str):
    """The module's ``ADAPTER``, or the exception its import raised (kept whole for :func:`_load_failure`)."""
    try:
        return importlib.import_module(module).ADAPTER
    except Exception as e:
        return e


def get_engine(name: str) -> EngineAdapter:
    """The adapter for ``name`` (any case); raises EngineUnavailable (not installed) or EngineBroken
    (installed, the adapter failed to load) with the reason, or ValueError.

    Raises RuntimeError, not EngineUnavailable, while ``REDHAM_FORBID_ENGINES`` is set: the test suite
    sets it for every test without the ``crosscheck`` marker (tests/conftest.py), and its subprocesses
    and workers inherit it, so ``pytest -m "not crosscheck"`` loads no engine anywhere.
    """
    key = name.lower()
    if key not in ENGINE_MODULES:
        raise ValueError(f"unknown engine {name!r}; known engines: {', '.join(sorted(ENGINE_MODULES))}")
    if os.environ.get("REDHAM_FORBID_ENGINES"):
        raise RuntimeError(f"engine {name!r} loaded by a test without the crosscheck marker "
                           "(REDHAM_FORBID_ENGINES is set; see tests/conftest.py)")
    if key not in _cache:
        # guarded: an adapter module (a plugin's above all) that calls sys.exit or os._exit while it imports
        # is a broken engine, said in one line, not the end of the command with the module's status
        got, exited = guarded_import(lambda: _adapter_or_error(ENGINE_MODULES[key]))
        if exited:
            _cache[key] = EngineBroken(f"{name}: the adapter {exited}")
        else:   # an exception is not fatal for the other engines; unavailable only when not installed
            _cache[key] = _load_failure(name, got) if isinstance(got, Exception) else got
    got = _cache[key]
    if isinstance(got, EngineUnavailable):
        raise got
    return got


def available_engines() -> dict[str, str | None]:
    """Every registered engine -> None if usable, else the reason it is not."""
    out = {}
    for name in ENGINE_MODULES:
        try:
            get_engine(name)
            out[name] = None
        except EngineUnavailable as e:
            out[name] = str(e)
    return out
