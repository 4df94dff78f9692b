"""Sensor-synchronous control ticks (``afc-controller --sensor-sync``, real time only).

The control tick normally runs on its own 10 ms grid, at whatever phase the process started;
the newest encoder frame it reads is then anywhere from 0 to 10 ms old. With the phase lock
the tick's grid is slid, a little per period, until it runs ``lead_s`` after the encoder
frames arrive, so each command is computed from a frame that is ``lead_s`` old.

How: a tap sees every feedback frame's receive timestamp (python-can's ``msg.timestamp``, wall
clock); after each tick the age of the newest one at the tick's start is compared with the
lead, and the task's next deadline moves by ``gain`` times the (wrapped) phase error, at most a
quarter period per tick. Deadlines still advance by whole periods: the rate is unchanged, only
the phase moves. With a simulated clock (lock-step) there is nothing to lock to: refused.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Collection

import can

from afc_embedded.runtime.scheduler import PeriodicTask


class PhaseLock:
    def __init__(
        self,
        task: PeriodicTask,
        feedback_ids: Collection[int],
        clock_now_ns: Callable[[], int],
        lead_s: float = 0.0005,
        gain: float = 0.3,
        wall_now_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.task = task
        self.ids = frozenset(feedback_ids)
        self._now = clock_now_ns
        self._wall = wall_now_ns
        self.lead_ns = round(lead_s * 1e9)  # rounded: int() cut 65 us to 64 999 ns
        self.gain = gain
        self.newest_wall_ns: int | None = None
        self.last_error_ns = 0
        self.corrections = 0
        self._fn = task.fn
        task.fn = self._tick

    def tap(self, msg: can.Message) -> None:
        if msg.arbitration_id in self.ids and not msg.is_error_frame and msg.timestamp:
            self.newest_wall_ns = int(msg.timestamp * 1e9)

    def _tick(self, now_ns: int) -> None:
        self._fn(now_ns)
        if self.newest_wall_ns is None:
            return
        # The newest frame's age at this activation's deadline (not its late start: a stall
        # must not read as a phase error), on the node's clock.
        wall_to_node = self._now() - self._wall()
        age = self.task.next_deadline_ns - (self.newest_wall_ns + wall_to_node)
        p = self.task.period_ns
        if not -p < age < 2 * p:
            return  # no recent frame (a gap, a stall): nothing to lock to this period
        err = (age - self.lead_ns + p // 2) % p - p // 2  # in [-P/2, P/2)
        self.last_error_ns = err
        shift = max(
            -(p // 4), min(p // 4, int(self.gain * err))
        )  # -(p // 4): at most P/4 both ways
        # An old frame (err > 0): run earlier; a frame just arrived (err < 0): later.
        self.task.next_deadline_ns -= shift
        if abs(err) > 200_000:  # outside +-0.2 ms: not (yet) locked
            self.corrections += 1


def chain_taps(
    *taps: Callable[[can.Message], None] | None,
) -> Callable[[can.Message], None] | None:
    live = [t for t in taps if t is not None]
    if not live:
        return None
    if len(live) == 1:
        return live[0]

    def tap(msg: can.Message) -> None:
        for t in live:
            t(msg)

    return tap
