"""An open loop that records the engine's raw state and decodes it after the run gives the samples of
the loop that reads every sample as it passes.

The oracle is the engine itself read in the run: the same simulation type, built afresh, once behind
a wrapper without ``raw_state`` (the per-sample path a plugin engine takes) and once as it is.
"""
from __future__ import annotations

import numpy as np
import pytest

from redham.engines.base import EngineUnavailable, get_engine
from redham.harness.engine_loop import sample_engine
from redham.harness.runner import RunOutput, start_engine_run
from redham.reduction.integrate import sample_times
from redham.scenarios import get_scenario

pytestmark = pytest.mark.crosscheck     # every test here builds an engine

FIELDS = ("com", "quat", "energy", "momentum", "native_energy", "native_momentum", "slip", "departure")

#: engine -> (integrator, whether restoring its raw state is bit-exact).  PyBullet's reset calls
#: recompute the link frames from the joint values, so its decoded samples agree to float64 round-off.
CASES = {"mujoco": ("euler", True), "dart": ("semi-implicit-euler", True), "drake": ("discrete", True),
         "pybullet": ("euler", False)}


class _PerSampleReads:
    """The simulation with its raw-state methods hidden: the loop reads it at every sample."""

    def __init__(self, sim):
        self._sim = sim

    def __getattr__(self, name):
        if name in ("raw_state", "restore_raw"):
            raise AttributeError(name)
        return getattr(self._sim, name)


def _samples(sc, engine, integrator, ts, hide_raw: bool):
    start = start_engine_run(sc, engine, integrator, 1e-3)
    if isinstance(start, RunOutput):
        pytest.skip(f"{engine} {integrator} on {sc.name}: {start.status}, {start.reason}")
    try:
        return sample_engine(_PerSampleReads(start.sim) if hide_raw else start.sim, sc, ts, 1e-3, start.constraint)
    finally:
        start.close()


@pytest.mark.parametrize("scenario", ["spacecraft6dof", "rover"])
@pytest.mark.parametrize("engine", sorted(CASES))
def test_decoded_samples_are_the_per_sample_reads(engine, scenario):
    try:
        get_engine(engine)
    except EngineUnavailable as e:
        pytest.skip(str(e))
    integrator, exact = CASES[engine]
    sc = get_scenario(scenario)
    ts = sample_times(0.2, sc.sample_dt)
    read, decoded = _samples(sc, engine, integrator, ts, True), _samples(sc, engine, integrator, ts, False)
    assert decoded.decode_time_s > 0.0 and read.decode_time_s == 0.0     # the two paths were taken
    for f in FIELDS:
        a, b = getattr(read, f), getattr(decoded, f)
        assert (a is None) == (b is None), f
        if a is None:
            continue
        if exact:
            np.testing.assert_array_equal(b, a, err_msg=f)
        else:
            # float64 round-off of quantities of size ~|a|: 1e3 ulps covers the link frames recomputed
            # through a chain of a few bodies (measured: 1.4e-14 on momenta of size ~10)
            np.testing.assert_allclose(b, a, rtol=0, atol=1e3 * np.finfo(float).eps * (1 + np.nanmax(np.abs(a))),
                                       err_msg=f)
