"""redham: physics engines checked against the reduced Hamiltonian equations of open-chain multibody systems.

The public API (``docs/api.md``)::

    import redham
    sc = redham.get_scenario("free-body")          # or redham.robot_scenario("arm.urdf", base="fixed")
    summary = redham.run(sc, engines="mujoco", duration=0.5, out="results/free-body")
    redham.report("results/free-body")
    redham.compare("results/baseline", "results/free-body")

The names are loaded on first use, so ``import redham`` stays cheap (the engines load only when a
run needs them).
"""
from __future__ import annotations

from redham.version import __version__

__all__ = ["__version__", "BadInput", "list_scenarios", "get_scenario", "load_robot", "robot_scenario", "plan", "run",
           "validate", "report", "compare", "ImportOptions"]


def __getattr__(name: str):      # the subpackages (redham.scenarios, ...) are not API names: no clash
    if name in __all__:
        from redham import api
        return getattr(api, name)
    raise AttributeError(f"module 'redham' has no attribute {name!r}")
