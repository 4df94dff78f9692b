"""Clocks: a monotonic real-time clock, a slowed-down one (testing aid), and a simulated clock.

Nodes never read time themselves: they are given a clock, so the same node code runs
paced by the wall (real time) or jumped from deadline to deadline (lock-step).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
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


class ScaledClock:
    """Real time slowed down K times: node time advances 1 s per K s of monotonic time.

    A testing aid for emulators and slow boards, never for a real chair. Every period,
    watchdog, timeout, ramp and integration step a node derives from its clock stretches by
    K in wall time, and every decision the node makes in node time stays the same. Node
    time starts at the monotonic time of construction, so the two agree at the start.
    ``wall_ns`` and ``sleep`` are the real time source and sleep (tests pass fakes).
    """

    def __init__(
        self,
        scale: float,
        wall_ns: Callable[[], int] = time.monotonic_ns,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (math.isfinite(scale) and scale >= 1.0):
            raise ValueError(f"ScaledClock: scale must be a finite number >= 1, got {scale!r}")
        self.scale = float(scale)
        self._wall_ns = wall_ns
        self._sleep = sleep
        self._origin_ns = wall_ns()

    def now_ns(self) -> int:
        return self._origin_ns + int((self._wall_ns() - self._origin_ns) / self.scale)

    def wall_at(self, node_ns: int) -> int:
        """The monotonic (wall) time at which this clock reads ``node_ns``."""
        return self._origin_ns + math.ceil((node_ns - self._origin_ns) * self.scale)

    def sleep_until(self, deadline_ns: int) -> None:
        remaining = self.wall_at(deadline_ns) - self._wall_ns()
        if remaining > 0:
            self._sleep(remaining / 1e9)
