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
from importlib.metadata import entry_points

from .joints import JOINT_TYPES, register_joint_type

ENTRY_POINT_GROUP = "redham.joint_types"
ENV_VAR = "REDHAM_PLUGINS"
_loaded = False


def load_plugins() -> list[str]:
    """Register every plugin joint type; returns the names that were added. Idempotent."""
    global _loaded
    if _loaded:
        return []
    before = set(JOINT_TYPES)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        register_joint_type(ep.name, ep.load())
    for mod in filter(None, (m.strip() for m in os.environ.get(ENV_VAR, "").split(","))):
        try:
            importlib.import_module(mod)
        except Exception as e:              # a plugin's own error is the user's input, said in one line
            raise ValueError(f"{ENV_VAR}: plugin module {mod!r} failed to import: {type(e).__name__}: {e}") from None
    _loaded = True
    return sorted(set(JOINT_TYPES) - before)
