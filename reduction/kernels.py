"""The reference's compiled kernels loaded once per process, before any clock starts (issue 29).

Numba compiles a kernel at its first call, or loads it from its on-disk cache; whichever run first calls a
kernel would otherwise pay for that inside its timed region.  :func:`load_kernels` exercises every entry
point of :mod:`redham.reduction.compiled` at the argument types of its call sites, once per process.  It
lives above the kernels (it runs both references), so compiled.py imports nothing of the reference.
"""
from __future__ import annotations

import time

import numpy as np

from . import compiled, joints
from .integrate import simulate_full
from .model import Body, Joint, MultibodyModel
from .reduced import simulate_reduced

#: Seconds this process took to load the kernels (None: not yet loaded).
_loaded_in: float | None = None


def load_kernels(on_compile=None) -> float:
    """Compile, or load from the on-disk cache, every kernel at the argument types the references and the
    engine adapters call it with, once per process; returns the seconds this call took (0 once loaded).

    ``on_compile(seconds)`` is called first where the cache lacks them (a first run after installing, or
    after the source changed), with the expected duration.  The kernels are exercised by both references
    over 1 ms of a free body carrying a hinged one (every entry point, at the types of every call site).
    """
    global _loaded_in
    if _loaded_in is not None:
        return 0.0
    t0 = time.perf_counter()
    compiled._compile()
    with compiled.cache_lock():
        if on_compile is not None and compiled.kernels_cached() is False:
            on_compile(compiled.COMPILE_ESTIMATE_S)
        _exercise()
    _loaded_in = time.perf_counter() - t0
    return _loaded_in



def _exercise() -> None:
    """Both references over 1 ms of a free body with a hinged child, and one Euler-chart inverse."""
    at = np.eye(4)
    at[:3, 3] = (0.3, 0.0, 0.1)
    J = np.diag([0.02, 0.03, 0.04])
    model = MultibodyModel([Body("base", 1.0, J, np.eye(4)), Body("arm", 0.5, J, at)],
                           [Joint("free", joints.free(), -1, 0, np.eye(4)),
                            Joint("hinge", joints.revolute((0, 1, 0)), 0, 1, at)])
    q0, v0 = np.full(model.D, 0.1), np.linspace(0.2, 0.9, model.D)
    simulate_full(model, q0, v0, 1e-3, 1e-3)
    simulate_reduced(model, q0, v0, 1e-3, 1e-3)
    compiled.euler_inverse(np.eye(3), np.array([0, 1, 2, 1], np.int64), np.eye(3), np.zeros(3), np.zeros(3))
