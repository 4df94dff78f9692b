"""Clocks: a monotonic real-time clock and a simulated clock with the same interface.

Nodes never read time themselves: they are given a clock, so the same node code runs
paced by the wall (real time) or jumped from deadline to deadline (lock-step).
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    """Time source for a node or an executor. Nanoseconds, monotonic."""

    def now_ns(self) -> int:
        """Current time in ns on this clock's monotonic time base."""
        ...

    def sleep_until(self, deadline_ns: int) -> None:
        """Block (real time) or jump (simulated) until ``deadline_ns``."""
        ...


class MonotonicClock:
    """Real time from ``time.monotonic_ns``: immune to wall-clock steps (NTP, manual set)."""

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def sleep_until(self, deadline_ns: int) -> None:
        remaining = deadline_ns - time.monotonic_ns()
        if remaining > 0:
            time.sleep(remaining / 1e9)


class SimulatedClock:
    """Simulated time that only moves when an executor tells it to: deterministic runs."""

    def __init__(self, start_ns: int = 0) -> None:
        self._t_ns = start_ns

    def now_ns(self) -> int:
        return self._t_ns

    def sleep_until(self, deadline_ns: int) -> None:
        # Time never goes backwards, even if asked to "sleep" to a past deadline.
        self._t_ns = max(self._t_ns, deadline_ns)

    def advance(self, dt_ns: int) -> None:
        if dt_ns < 0:
            raise ValueError(f"SimulatedClock.advance: dt_ns must be >= 0, got {dt_ns}")
        self._t_ns += dt_ns
