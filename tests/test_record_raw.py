"""The open loop's raw recording (harness/engine_loop.py ``_record_raw``) without an engine: a NaN or an
inf fails the run at the sample where it appears, whichever row of a finiteness block that is, also
when the engine then raises; an engine's own warning fails it at its instant."""
from __future__ import annotations

import numpy as np
import pytest

from redham.harness.engine_loop import CHECK_BLOCK, EngineFault, _record_raw

DT = 1e-3
INSTANTS = list(range(0, 601, 10))          # 61 samples of a 0.6 s run at a 0.01 s interval


class _Sim:
    """A state that goes bad from step ``bad_from`` on (``value``), and optionally raises then."""

    def __init__(self, bad_from: int | None = None, value: float = np.nan, raise_after: int | None = None,
                 warn_at: int | None = None):
        self.k, self.bad_from, self.value, self.raise_after, self.warn_at = 0, bad_from, value, raise_after, warn_at

    def advance(self, steps, tau=None):
        if self.raise_after is not None and self.k + steps > self.raise_after:
            raise RuntimeError("the solver diverged")
        self.k += steps

    def raw_state(self, out=None):
        if self.warn_at is not None and self.k >= self.warn_at:
            raise FloatingPointError("the engine warned")
        x = np.full(5, float(self.k)) if out is None else out
        x[:] = float(self.k)
        if self.bad_from is not None and self.k >= self.bad_from:
            x[3] = self.value
        return x


def test_a_clean_run_records_every_sample():
    sim = _Sim()
    raw, _, _ = _record_raw(sim, sim.raw_state, INSTANTS, DT)
    np.testing.assert_array_equal(raw[:, 0], INSTANTS)      # exact: the fake state is the step count


@pytest.mark.parametrize("row", [0, 1, CHECK_BLOCK - 1, CHECK_BLOCK, CHECK_BLOCK + 5, len(INSTANTS) - 1])
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_a_non_finite_state_fails_at_its_own_sample(row, value):
    sim = _Sim(bad_from=INSTANTS[row], value=value)
    with pytest.raises(EngineFault, match=f"non-finite state at t = {INSTANTS[row] * DT:.6g} s$"):
        _record_raw(sim, sim.raw_state, INSTANTS, DT)


def test_a_nan_the_engine_then_fails_on_keeps_the_nans_time():
    sim = _Sim(bad_from=INSTANTS[3], raise_after=INSTANTS[7])
    with pytest.raises(EngineFault, match=f"non-finite state at t = {INSTANTS[3] * DT:.6g} s$"):
        _record_raw(sim, sim.raw_state, INSTANTS, DT)


def test_an_engine_error_without_a_nan_names_its_instant():
    sim = _Sim(raise_after=INSTANTS[7])
    with pytest.raises(EngineFault, match=f"RuntimeError at t <= {INSTANTS[8] * DT:.4g} s: the solver diverged"):
        _record_raw(sim, sim.raw_state, INSTANTS, DT)


def test_an_engine_warning_fails_at_its_instant():
    sim = _Sim(warn_at=INSTANTS[20])
    with pytest.raises(EngineFault, match=f"non-finite state at t = {INSTANTS[20] * DT:.6g} s: the engine warned"):
        _record_raw(sim, sim.raw_state, INSTANTS, DT)


def test_huge_finite_states_are_not_faults():
    """1e308 in a column is no fault (a sum over the block would overflow it to inf)."""
    sim = _Sim(bad_from=0, value=1e308)
    raw, _, _ = _record_raw(sim, sim.raw_state, INSTANTS, DT)
    assert np.all(raw[:, 3] == 1e308)
