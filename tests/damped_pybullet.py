"""PyBullet with PyBullet's default damping left on, for the compare tests (redham.engines.base.register_engine).

The adapter switches off PyBullet's default damping (linear and angular 0.04
per link, btMultiBody's defaults); this engine turns it back on after the
build, under a version string of its own: a stand-in for an engine release
that regresses.  The sweep ships the module name to its workers, so it runs in
spawned and Dask worker processes alike (this directory is on their sys.path).
"""
from __future__ import annotations

from faults import WrappedAdapter    # importing it registers nothing (it is a plugin only when named)

PYBULLET_DEFAULT_DAMPING = 0.04


class DampedPybullet(WrappedAdapter):
    def __init__(self):
        from redham.engines.pybullet import ADAPTER
        super().__init__("pybullet", ADAPTER, "default-damping")

    def build(self, model, integrator, dt, contact=None):
        import pybullet
        sim = self._base.build(model, integrator, dt, contact)
        for tree in sim._trees:
            for k in range(-1, pybullet.getNumJoints(tree.bid, physicsClientId=sim.cid)):
                pybullet.changeDynamics(tree.bid, k, linearDamping=PYBULLET_DEFAULT_DAMPING,
                                        angularDamping=PYBULLET_DEFAULT_DAMPING, physicsClientId=sim.cid)
        return sim


ADAPTER = DampedPybullet()
