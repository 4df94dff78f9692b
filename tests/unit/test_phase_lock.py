"""The sensor-synchronous phase lock converges to its lead and keeps the rate."""

from __future__ import annotations

import can

from afc_embedded.runtime.phase_lock import PhaseLock
from afc_embedded.runtime.scheduler import PeriodicTask

P = 10_000_000


def test_tick_phase_converges_to_half_a_ms_after_the_frames() -> None:
    now = [0]
    ran: list[int] = []
    task = PeriodicTask("control", P, ran.append)
    lock = PhaseLock(task, [0x30], lambda: now[0], lead_s=0.0005, wall_now_ns=lambda: now[0])
    task.next_deadline_ns = 0
    arrival_phase = 3_000_000  # frames arrive 3 ms into each 10 ms period
    k_frame = 0
    for _ in range(200):
        t = task.next_deadline_ns
        while k_frame * P + arrival_phase <= t:  # frames that arrived before this tick
            lock.tap(
                can.Message(arbitration_id=0x30, timestamp=(k_frame * P + arrival_phase) / 1e9)
            )
            k_frame += 1
        now[0] = t
        task.fn(t)
        task.next_deadline_ns += P  # what the scheduler does after the tick
    phase = ran[-1] % P
    assert abs(phase - 3_500_000) < 50_000  # locked: 0.5 ms after the frame
    periods = [b - a for a, b in zip(ran[-50:], ran[-49:], strict=False)]
    assert all(abs(p - P) < 50_000 for p in periods)  # the rate is unchanged once locked
