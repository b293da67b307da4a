"""Checks of what a user asks for, before any work starts: one parser for every command.

Anything unusable raises :class:`BadInput` with one line naming the input and
the rule; the command line turns it into exit status 2 with no traceback.
``redham run``, ``redham validate``, ``redham sweep`` and the Python API
(:mod:`redham.api`) all go through these functions.
"""
from __future__ import annotations

import math
import os
import signal
import stat
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from redham.engines.base import ENGINE_MODULES, EngineUnavailable, get_engine, optional_not_installed
from redham.scenarios import provenance

REFERENCE_ENGINES = ("reference-reduced", "reference-full")

class BadInput(ValueError):
    """Input that cannot be used: exit 2 with a one-line message, no traceback."""


# The ranges every number is checked against, before any work.  Each is far outside what a
# simulation of these systems uses and inside what the arithmetic and the memory can hold.
MIN_STEP_S = 1e-6             # a step below a microsecond: 1e4 engine steps per sample, hours per second
MAX_SAMPLES = 1_000_000       # samples of a run (10^4 s at 0.01 s): a run's arrays stay below ~1 GB
MAX_STATE = 1e4               # |q| (rad or m) and |qdot| (rad/s or m/s) of an initial state
MAX_GRAVITY = 1e3             # |g| (m/s^2): 100 g
MAX_WORKERS = 256
SAMPLE_DT = 0.01              # the sample interval of every scenario (docs/design.md): steps must divide it
MAX_TIMEOUT_S = 7 * 24 * 3600.0  # a week: a per-run timeout beyond it is no timeout
STEP_RTOL = 1e-9              # a step "divides" an interval when the quotient is an integer to this


def number(name: str, x, lo: float | None = None, hi: float | None = None, positive: bool = False) -> float:
    """``x`` as a finite float in [lo, hi] (and > 0 if ``positive``), else BadInput naming ``name``.
    A bool or a string is not a number (the Python API's callers pass numbers; the command line parses them)."""
    if isinstance(x, (bool, np.bool_, str, bytes)):
        raise BadInput(f"{name} must be a number, got {x!r}")
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise BadInput(f"{name} must be a number, got {x!r}") from None
    if not math.isfinite(v):
        raise BadInput(f"{name} must be finite, got {v}")
    if (positive or (lo is not None and lo > 0)) and not v > 0:
        raise BadInput(f"{name} must be positive, got {v:g}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        rng = f"at least {lo:g}" if hi is None else f"at most {hi:g}" if lo is None else f"in [{lo:g}, {hi:g}]"
        raise BadInput(f"{name} must be {rng}, got {v:g}")
    return v


def vector(name: str, values, n: int | None = None, bound: float = MAX_STATE) -> np.ndarray | None:
    """A finite vector (of ``n`` values when given) with every |entry| <= bound; None stays None."""
    if values is None:
        return None
    try:
        if isinstance(values, (str, bytes, dict)) or any(isinstance(v, (bool, str, bytes)) for v in values):
            raise TypeError
        a = np.asarray(values, dtype=float).ravel()
    except (TypeError, ValueError):
        raise BadInput(f"{name} must be a list of numbers, got {values!r}") from None
    if n is not None and a.size != n:
        raise BadInput(f"{name} needs {n} values, got {a.size}")
    bad = ~np.isfinite(a) | (np.abs(a) > bound)
    if bad.any():
        k = int(np.argmax(bad))
        raise BadInput(f"{name}: value {k + 1} is {a[k]:g}; every value must be finite and at most {bound:g} "
                       f"in size")
    return a


def divides(step: float, interval: float) -> bool:
    n = round(interval / step)
    return n >= 1 and abs(n * step - interval) <= STEP_RTOL * interval


def suggested_step(dt: float, interval: float) -> float:
    """The largest ``interval / n`` at most ``dt`` with n = 2^a 5^b: a step that divides the interval, and so
    do its half and quarter, with a short decimal form."""
    ns = sorted(2 ** a * 5 ** b for a in range(21) for b in range(9))
    return next(interval / n for n in ns if interval / n <= dt * (1 + STEP_RTOL))


def check_steps(steps: list[float], sample_dt: float, duration: float, what: str = "--dt",
                halves: tuple | list = ()) -> None:
    """Every fixed step must divide the sample interval and the duration (so the last sample is taken at
    the true final time), and the run must fit :data:`MAX_SAMPLES` samples.  A step in ``halves`` is also
    run at a half and a quarter of its size (``redham validate``'s limit test): they must divide both too."""
    if duration / sample_dt > MAX_SAMPLES:
        raise BadInput(f"--duration {duration:g} s is {duration / sample_dt:.3g} samples of {sample_dt:g} s; "
                       f"at most {MAX_SAMPLES} samples ({MAX_SAMPLES * sample_dt:g} s) are allowed")
    for dt in steps:
        runs = [dt, dt / 2, dt / 4] if dt in halves else [dt]
        also = (f" (validate also runs fixed-step integrators at dt/2 and dt/4 = {dt / 2:g}, {dt / 4:g} s)"
                if dt in halves else "")
        for d in runs:
            if not divides(d, sample_dt):
                which = f"{what} {dt:g} s" + (f"{also}: its {'half' if d == dt / 2 else 'quarter'} {d:g} s"
                                          if d != dt else also)
                raise BadInput(f"{which} does not divide the {sample_dt:g} s sample interval; the step"
                               f"{' and its half and quarter' if also else ''} must divide it (use e.g. "
                               f"{suggested_step(dt, sample_dt):g} s)")
            if not divides(d, duration):
                raise BadInput(f"--duration {duration:g} s is not a whole number of steps of {d:g} s{also}; the "
                               f"last sample must be at the true final time: use a multiple of {d:g} s")


def flag(name: str, x) -> bool:
    """An on/off option of the Python API: True or False only (``force="no"`` would count as true)."""
    if not isinstance(x, (bool, np.bool_)):
        raise BadInput(f"{name} must be True or False, got {x!r}")
    return bool(x)


def choice(name: str, x, options: tuple[str, ...]) -> str:
    if not isinstance(x, str) or x not in options:
        raise BadInput(f"{name} must be one of {', '.join(options)}, got {x!r}")
    return x


def workers(n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_WORKERS:
        raise BadInput(f"--workers must be a whole number from 1 to {MAX_WORKERS}, got {n!r}")
    return int(n)


def seed(n) -> int | None:
    """``--seed``: a whole number >= 0 (numpy's generators take no negative seed), or None."""
    if n is None:
        return None
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise BadInput(f"--seed must be a whole number >= 0, got {n!r}")
    return int(n)


def as_path(x, what: str) -> Path:
    """``x`` (a str or a path) as a Path; anything else (None, bytes, a number) is BadInput naming ``what``."""
    if isinstance(x, os.PathLike):
        x = os.fspath(x)
    if not isinstance(x, str) or not x:
        raise BadInput(f"{what} must be a path (a non-empty string), got {x!r}")
    if "\0" in x:
        raise BadInput(f"{what} {x!r} holds a NUL byte, which no path can")
    return Path(x)


def regular_file(x, what: str) -> Path:
    """``x`` as a regular file (a symbolic link to one is followed), checked by its status alone, before
    anything opens it (:func:`redham.scenarios.provenance.regular_file`, which the imports' checks of
    included files call too), as BadInput naming ``what``."""
    p = as_path(x, what)
    try:
        return provenance.regular_file(p, what)
    except ValueError as e:
        raise BadInput(str(e)) from None


def usable_path(x, what: str) -> Path:
    """``x`` as a path that exists or can be made: a missing file is fine, but a name over the system's
    limit, a symlink loop or a file where a folder should be is BadInput with :func:`regular_file`'s
    reasons (a command's output, before it writes)."""
    p = as_path(x, what)
    try:
        os.stat(p)
    except FileNotFoundError:
        pass
    except OSError as e:
        raise BadInput(f"{what} {p} {provenance.path_error(p, e)}") from None
    return p


def existing_folder(x, what: str) -> Path:
    """``x`` as an existing folder (a result folder to read), with :func:`regular_file`'s reasons."""
    p = as_path(x, what)
    try:
        st = os.stat(p)
    except OSError as e:
        raise BadInput(f"{what} {p} {provenance.path_error(p, e)}") from None
    if not stat.S_ISDIR(st.st_mode):
        raise BadInput(f"{what} {p} is {provenance.file_kind(st.st_mode) or 'a file'}, not a folder")
    return p


class _TimedOut(BaseException):
    """Raised by the alarm of :func:`bounded` (a BaseException: a plugin's ``except Exception`` must not
    swallow it)."""


@contextmanager
def bounded(seconds: float, what: str, limit: str = "--timeout"):
    """Bound the work inside to ``seconds`` of wall time: BadInput saying ``what`` did not finish, and
    that ``limit`` (the option that set the bound) is what stopped it.

    For work that reads user files or user code before any run starts (a robot import, the plugins), which
    a FIFO among the files or a plugin that hangs would otherwise block forever.  SIGALRM interrupts a
    blocking read (the call fails with EINTR) and Python code; it works in the main thread only, and so
    elsewhere (a caller's thread) the work runs unbounded as before.
    """
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "setitimer"):
        yield
        return
    fired = []

    def alarm(signum, frame):
        fired.append(True)
        raise _TimedOut()

    previous = signal.signal(signal.SIGALRM, alarm)
    t0 = time.monotonic()
    outer, interval = signal.setitimer(signal.ITIMER_REAL, seconds)   # an alarm already set (pytest-timeout's)
    try:
        yield
    except BaseException:
        if not fired:
            raise
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        if outer > 0:                   # set again for what is left of it (due already: at once)
            signal.setitimer(signal.ITIMER_REAL, max(outer - (time.monotonic() - t0), 1e-6), interval)
    if fired:
        raise BadInput(f"{what} did not finish within {seconds:g} s ({limit}); a file it reads may be a "
                       f"FIFO or a device, or code it runs may hang")


def parse_engines(names, where: str = "--engines") -> tuple[list[str], list[str]]:
    """(references, engines) named by ``names``: a comma list or a list of names, or ``all``.

    Case-insensitive; ``all`` means both references and every registered engine but an optional one that is
    not installed (engines/base.py ``OPTIONAL_ENGINES``: MuJoCo Warp).
    An unknown name, a duplicate or an empty list is refused.
    """
    if isinstance(names, str):
        names = names.split(",")
    if not isinstance(names, (list, tuple)) or not all(isinstance(n, str) for n in names):
        raise BadInput(f"{where} must be engine names (a comma list) or 'all', got {names!r}")
    names = [n.strip().lower() for n in names if n.strip()]
    if not names:
        raise BadInput(f"{where} names no engine; give a comma list (e.g. mujoco,drake) or 'all'")
    if names == ["all"]:
        return list(REFERENCE_ENGINES), sorted(e for e in ENGINE_MODULES if not optional_not_installed(e))
    known = set(REFERENCE_ENGINES) | set(ENGINE_MODULES)
    for n in names:
        if n not in known:
            raise BadInput(f"unknown engine {n!r} in {where}; known engines: {', '.join(sorted(known))} (or 'all')")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise BadInput(f"{where} names {dup[0]!r} more than once; name each engine once")
    return [n for n in names if n in REFERENCE_ENGINES], [n for n in names if n not in REFERENCE_ENGINES]


def parse_integrator_option(text: str | None) -> list[str] | dict[str, list[str]] | None:
    """``--integrator``: ``NAME[,NAME...]`` for every engine, or ``ENGINE=NAME[,ENGINE=NAME...]``
    per engine (an engine named twice runs both integrators); None for each engine's defaults."""
    if text is None:
        return None
    parts = [p.strip().lower() for p in text.split(",") if p.strip()]
    if not parts:
        raise BadInput("--integrator names no integrator; give NAME or ENGINE=NAME,...")
    pairs = [p for p in parts if "=" in p]
    if pairs and len(pairs) != len(parts):
        raise BadInput(f"--integrator {text!r} mixes NAME and ENGINE=NAME; use one form")
    if not pairs:
        return parts
    per: dict[str, list[str]] = {}
    for p in pairs:
        e, _, i = (s.strip() for s in p.partition("="))
        if not e or not i:
            raise BadInput(f"--integrator: {p!r} is not ENGINE=NAME")
        per.setdefault(e, []).append(i)
    return per


def engine_configs(engines: list[str], spec, steps: list[float] | None,
                   where: str = "--integrator") -> dict[str, tuple[str, str | None, list]]:
    """engine -> (version, module, [(integrator, dt)]).

    ``spec`` is None (each engine's default configurations), a list of
    integrator names (each engine runs those it offers; one offering none is
    refused) or a dict engine -> names.  ``steps`` replaces each
    configuration's step.  An unavailable engine keeps its runs, which are
    then reported ``unsupported`` with the reason.
    """
    table = isinstance(spec, dict)
    if table:
        if not all(isinstance(e, str) for e in spec):
            raise BadInput(f"{where} per engine must be a table engine name -> integrator(s), got {spec!r}")
        spec = {e.lower(): v for e, v in spec.items()}
        for e in spec:
            if e not in engines:
                raise BadInput(f"{where} names engine {e!r}, which is not run (engines: {', '.join(engines)})")

    def as_list(v, what):
        if v is None or v == "default":
            return None
        v = [v] if isinstance(v, str) else v
        if not isinstance(v, list) or not v or not all(isinstance(i, str) for i in v):
            raise BadInput(f"{what} must be a list of integrator names or \"default\", got {v!r}")
        return [i.lower() for i in v]

    flat = None if table else as_list(spec, where)
    out, offered_anywhere = {}, set()
    for e in engines:
        wanted = as_list(spec.get(e), f"{where} for {e}") if table else flat
        try:
            ad = get_engine(e)
        except EngineUnavailable:
            out[e] = ("unavailable", ENGINE_MODULES[e],
                      [(i, dt) for i in (wanted or ["default"]) for dt in (steps or [1e-3])])
            offered_anywhere |= set(wanted or [])
            continue
        offered = ad.integrators()
        if wanted is None:
            cfg = [(i, dt) for i, d in ad.default_configs() for dt in (steps or [d])]
        else:
            have = [i for i in wanted if i in offered]
            missing = [i for i in wanted if i not in offered]
            offered_anywhere |= set(have)
            if table and missing:
                raise BadInput(f"engine {e!r} has no integrator {missing[0]!r}; it offers {', '.join(offered)}")
            if not have:
                raise BadInput(f"engine {e!r} offers none of the integrators {', '.join(wanted)} (it offers "
                               f"{', '.join(offered)}); give them per engine, e.g. {e}={next(iter(offered))}")
            cfg = [(i, dt) for i in have for dt in (steps or [offered[i].default_dt])]
        out[e] = (ad.version(), ENGINE_MODULES[e], list(dict.fromkeys(cfg)))
    if flat is not None:
        for i in flat:
            if i not in offered_anywhere:
                raise BadInput(f"no engine run offers integrator {i!r}")
    return out
