"""User-registered joint types, loaded from entry points and from modules named in REDHAM_PLUGINS.

Two documented ways to add a joint type (see ``docs/joint_types.md``) -- and, the same way, an
engine (``docs/engines.md``: a module named in ``REDHAM_PLUGINS`` may register anything):

* a registration call, ``redham.reduction.joints.register_joint_type(name, factory)``,
  in a module that the user names in the environment variable
  ``REDHAM_PLUGINS`` (comma-separated module names), or imports themselves;
* an entry point of the installed distribution in the group
  ``redham.joint_types`` whose name is the joint type's name and whose value
  is the factory (``name = "package.module:factory"``).

Both are loaded once by :func:`load_plugins`, which the command line and the
test suite call first, so a registered type is exercised by every test that
is parametrised over the registry and is usable in ``redham validate``.
"""
from __future__ import annotations

import importlib
import os
import signal
import threading
from importlib.metadata import entry_points

from .joints import JOINT_TYPES, register_joint_type

ENTRY_POINT_GROUP = "redham.joint_types"
ENV_VAR = "REDHAM_PLUGINS"
_loaded = False


class _PluginExit(BaseException):
    """``os._exit`` called by a plugin while it is imported (it would end the process with no word).  A
    BaseException, as SystemExit is, so that no ``except Exception`` on the way (the plugin's own, the engine
    registry's) takes it for an error of the module."""


def _exit_instead(status=0):
    raise _PluginExit(status)


def guarded_import(load) -> tuple[object, str | None]:
    """``load()`` (the import of a plugin module, or an entry point's load): (what it returned, None), else
    (None, what the plugin did, in one line).

    A plugin's own error is the user's input: an exception, ``sys.exit`` and ``os._exit`` (replaced
    while the module imports, so the process does not end with the plugin's status and no word) are
    said as what the plugin did, and so is a KeyboardInterrupt it raises itself.  A real Ctrl-C or
    SIGTERM (seen on its way to its handler) stays an interrupt.
    """
    interrupted, previous = [], {}
    if threading.current_thread() is threading.main_thread():
        # a signal whose Python handler raises (SIGINT's default, the command line's SIGTERM) is recorded
        # on its way, so that its KeyboardInterrupt is told from one the plugin raises itself
        for sig in (signal.SIGINT, signal.SIGTERM):
            handler = signal.getsignal(sig)
            if callable(handler):
                def recording(signum, frame, handler=handler):
                    interrupted.append(signum)
                    handler(signum, frame)
                previous[sig] = signal.signal(sig, recording)
    real_exit, os._exit = os._exit, _exit_instead
    try:
        return load(), None
    except _PluginExit as e:
        return None, f"called os._exit({e.args[0]!r}) while it was imported"
    except SystemExit as e:
        return None, f"called sys.exit({e.code!r}) while it was imported"
    except KeyboardInterrupt:
        if interrupted:
            raise
        return None, "raised KeyboardInterrupt while it was imported (no Ctrl-C was pressed)"
    except Exception as e:
        lines = str(e).strip().splitlines()
        more = f" (and {len(lines) - 1} more line{'s' if len(lines) > 2 else ''})" if len(lines) > 1 else ""
        return None, f"failed to import: {type(e).__name__}" + (f": {lines[0]}{more}" if lines else "")
    finally:
        os._exit = real_exit
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def load_plugins() -> list[str]:
    """Register every plugin joint type; returns the names that were added. Idempotent."""
    global _loaded
    if _loaded:
        return []
    before = set(JOINT_TYPES)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        factory, failure = guarded_import(ep.load)
        if failure:
            raise ValueError(f"entry point {ep.name} = {ep.value!r} ({ENTRY_POINT_GROUP}): its module {failure}")
        register_joint_type(ep.name, factory)
    for mod in filter(None, (m.strip() for m in os.environ.get(ENV_VAR, "").split(","))):
        _, failure = guarded_import(lambda: importlib.import_module(mod))
        if failure:
            raise ValueError(f"{ENV_VAR}: plugin module {mod!r} {failure}")
    _loaded = True
    return sorted(set(JOINT_TYPES) - before)
