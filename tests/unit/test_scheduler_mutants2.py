"""Overrun counting at the exact period boundary (mutation run): a tick that lasts n whole
periods loses n activations, n = 1 included (a 100 ms stall counts 10 at T = 10 ms)."""

from __future__ import annotations

import pytest

from afc_embedded.runtime.clock import SimulatedClock
from afc_embedded.runtime.scheduler import FixedRateScheduler, PeriodicTask

MS = 1_000_000


@pytest.mark.parametrize(("stall_ms", "lost"), [(10, 1), (20, 2), (30, 3), (100, 10)])
def test_a_stall_of_whole_periods_loses_that_many_activations(stall_ms: int, lost: int) -> None:
    clock = SimulatedClock(0)
    t = PeriodicTask("t", 10 * MS, lambda n: clock.advance(stall_ms * MS))
    s = FixedRateScheduler("n", [t])
    s.start(0)
    s.run_due(clock)
    assert t.stats.overruns == lost
    assert t.next_deadline_ns == (stall_ms + 10) * MS  # the grid kept
