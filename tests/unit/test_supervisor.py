"""The scripted supervisor: the arming edge, and kernel-style periodic sending whose E2E
counter runs on seamlessly when the request changes."""

from __future__ import annotations

import time

import can

from afc_embedded.protocol.codec import FrameClass, WheelchairCodec
from afc_embedded.runtime.clock import SimulatedClock
from afc_embedded.runtime.scheduler import Executor
from afc_embedded.runtime.supervisor_node import SupervisorNode, SupervisorScript


def test_script_holds_the_request_inactive_then_raises_it() -> None:
    s = SupervisorScript(arm_at_s=0.5, release_at_s=2.0, stop_at_s=3.0)
    assert [s.run_request(t) for t in (0.0, 0.49, 0.5, 1.9, 2.0)] == [
        False, False, True, True, False,
    ]  # fmt: skip
    assert not s.stop_request(2.9) and s.stop_request(3.0)


def test_counter_cycle_is_sixteen_consecutive_ok_frames() -> None:
    bus = can.Bus(interface="virtual", channel="sup-cycle", receive_own_messages=False)
    try:
        node = SupervisorNode(bus, WheelchairCodec.from_dbc(), SupervisorScript())
        rx = WheelchairCodec.from_dbc()
        frames = node.counter_cycle((1, 0, 0)) * 2
        classes = [rx.decode(m).frame_class for m in frames]
        assert classes == [FrameClass.OK] * 32
    finally:
        bus.shutdown()


def test_lockstep_stream_arms_after_the_edge() -> None:
    ch = "sup-lockstep"
    tx = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    rx = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    try:
        node = SupervisorNode(tx, WheelchairCodec.from_dbc(), SupervisorScript(arm_at_s=0.1))
        Executor(SimulatedClock(), [node.scheduler]).run(until_ns=200_000_000)
        codec = WheelchairCodec.from_dbc()
        runs = []
        while (m := rx.recv(timeout=0.0)) is not None:
            d = codec.decode(m)
            assert d.frame_class is FrameClass.OK
            runs.append(d.signals["RunRequest"])
        assert runs == [0] * 5 + [1] * 6  # 20 ms cycle: t = 0..80 ms off, 100..200 ms on
    finally:
        tx.shutdown()
        rx.shutdown()


def test_periodic_task_mode_keeps_the_counter_running_across_a_change() -> None:
    ch = "sup-periodic"
    tx = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    rx = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    node = SupervisorNode(tx, WheelchairCodec.from_dbc(), SupervisorScript(arm_at_s=0.15),
                          kernel_periodic=True)  # fmt: skip
    try:
        from afc_embedded.runtime.clock import MonotonicClock

        clock = MonotonicClock()
        Executor(clock, [node.scheduler]).run(until_ns=clock.now_ns() + 400_000_000)
    finally:
        node.shutdown()
        time.sleep(0.05)
    codec = WheelchairCodec.from_dbc()
    seen = []
    while (m := rx.recv(timeout=0.0)) is not None:
        d = codec.decode(m)
        seen.append((d.frame_class, d.signals.get("RunRequest"), d.signals.get("StopRequest")))
    tx.shutdown()
    rx.shutdown()
    # The last 3 frames are the shutdown's stop request (3 consecutive counters, since the
    # kernel stopped anywhere in its cycle); every periodic frame before them is OK, and
    # the stop gets through.
    periodic, stop = seen[:-3], seen[-3:]
    assert len(periodic) >= 10
    assert all(c is FrameClass.OK for c, _, _ in periodic), periodic
    assert (FrameClass.OK, 0, 0) in periodic and (FrameClass.OK, 1, 0) in periodic
    accepted = [s for c, _, s in stop if c in (FrameClass.OK, FrameClass.OK_SOME_LOST)]
    assert accepted and all(s == 1 for s in accepted), stop
