"""The scripted supervisor's documented values, pinned for its mutation-test survivors.

DriveCommand goes out every 20 ms; StopRequest and ControllerSelect follow the script in
time; the summary counts the frames sent; kernel-timed sending (``--periodic kernel``) hands
the kernel a 16-frame cycle with counters 0..15, at 20 ms times ``--time-scale K``, and only
touches it when the request changes; on the way out the node releases the run switch and
requests a stop (TrajectorySelect KEEP = 0), and a failing bus never raises out of it.
"""

from __future__ import annotations

from typing import cast

import can
import pytest

from afc_embedded.protocol.codec import FrameClass, SignalValue, WheelchairCodec
from afc_embedded.runtime.clock import SimulatedClock
from afc_embedded.runtime.scheduler import Executor
from afc_embedded.runtime.supervisor_node import SupervisorNode, SupervisorScript


class _FakeTask:
    def __init__(self, stop_error: Exception | None = None) -> None:
        self.modified: list[list[can.Message]] = []
        self.stop_error = stop_error
        self.stopped = False

    def modify_data(self, frames: list[can.Message]) -> None:
        self.modified.append(frames)

    def stop(self) -> None:
        self.stopped = True
        if self.stop_error is not None:
            raise self.stop_error


class _FakeBus:
    """Records what the node sends; optionally refuses every plain send."""

    def __init__(self, send_error: Exception | None = None, task: _FakeTask | None = None):
        self.sent: list[can.Message] = []
        self.periodic: list[tuple[list[can.Message], float]] = []
        self.send_error = send_error
        self.task = task if task is not None else _FakeTask()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.send_error is not None:
            raise self.send_error
        self.sent.append(msg)

    def send_periodic(self, frames: list[can.Message], period: float) -> _FakeTask:
        self.periodic.append((frames, period))
        return self.task


def _node(
    bus: _FakeBus, script: SupervisorScript, kernel_periodic: bool = False, time_scale: float = 1.0
) -> SupervisorNode:
    codec = WheelchairCodec.from_dbc()
    return SupervisorNode(cast(can.BusABC, bus), codec, script, kernel_periodic, time_scale)


def _run_lockstep(
    script: SupervisorScript, channel: str
) -> tuple[SupervisorNode, list[dict[str, SignalValue]]]:
    tx = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    rx = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    try:
        node = SupervisorNode(tx, WheelchairCodec.from_dbc(), script)
        Executor(SimulatedClock(), [node.scheduler]).run(until_ns=200_000_000)
        codec = WheelchairCodec.from_dbc()
        out = []
        while (m := rx.recv(timeout=0.0)) is not None:
            d = codec.decode(m)
            assert d.frame_class is FrameClass.OK
            out.append(d.signals)
        return node, out
    finally:
        tx.shutdown()
        rx.shutdown()


def test_stop_request_goes_out_from_stop_at_s_on() -> None:
    script = SupervisorScript(arm_at_s=0.0, stop_at_s=0.1)
    _, frames = _run_lockstep(script, "supm-stop")
    # 20 ms cycle, t = 0..200 ms: 0..80 ms no stop, 100..200 ms stop.
    assert [f["StopRequest"] for f in frames] == [0] * 5 + [1] * 6


def test_controller_select_follows_the_switch_schedule() -> None:
    script = SupervisorScript(arm_at_s=0.0, switches=((0.1, 2), (0.16, 3)))
    _, frames = _run_lockstep(script, "supm-switch")
    # KEEP (0) before the first switch, then ROBUST (2) from 100 ms, ADAPTIVE (3) from 160 ms.
    assert [f["ControllerSelect"] for f in frames] == [0] * 5 + [2] * 3 + [3] * 3


def test_frames_sent_counts_each_frame_on_the_bus_once() -> None:
    node, frames = _run_lockstep(SupervisorScript(arm_at_s=0.1), "supm-count")
    assert len(frames) == 11  # t = 0, 20, ..., 200 ms
    assert node.frames_sent == 11


def test_frames_sent_is_zero_before_the_first_tick_and_counts_no_refused_frame() -> None:
    bus = _FakeBus(send_error=can.CanOperationError("refused"))
    node = _node(bus, SupervisorScript())
    assert node.frames_sent == 0
    node._tick(0)
    node._tick(20_000_000)
    assert node.frames_sent == 0
    assert node.send_errors == 2


def test_kernel_period_is_20_ms_by_default_and_stretched_by_the_time_scale() -> None:
    bus = _FakeBus()
    codec = WheelchairCodec.from_dbc()
    node = SupervisorNode(cast(can.BusABC, bus), codec, SupervisorScript(), kernel_periodic=True)
    node._tick(0)  # no time_scale given: the default is real time
    assert bus.periodic[0][1] == pytest.approx(0.020)
    bus3 = _FakeBus()
    _node(bus3, SupervisorScript(), kernel_periodic=True, time_scale=3.0)._tick(0)
    assert bus3.periodic[0][1] == pytest.approx(0.060)


def test_kernel_frames_are_touched_only_when_the_request_changes() -> None:
    bus = _FakeBus()
    node = _node(bus, SupervisorScript(arm_at_s=0.1), kernel_periodic=True)
    for k in range(5):  # 0..80 ms: the request stays inactive
        node._tick(k * 20_000_000)
    assert len(bus.periodic) == 1
    assert bus.task.modified == []
    for k in range(5, 10):  # 100..180 ms: it rises once, then stays
        node._tick(k * 20_000_000)
    assert len(bus.periodic) == 1
    assert len(bus.task.modified) == 1
    codec = WheelchairCodec.from_dbc()
    assert {codec.decode(m).signals["RunRequest"] for m in bus.task.modified[0]} == {1}


def test_counter_cycle_has_counters_0_to_15_whatever_the_sender_sequence() -> None:
    codec = WheelchairCodec.from_dbc()
    node = SupervisorNode(cast(can.BusABC, _FakeBus()), codec, SupervisorScript())
    # Advance the codec's own DriveCommand sequence by 3 frames first.
    for _ in range(3):
        codec.encode("DriveCommand", {"RunRequest": 0, "StopRequest": 0, "TrajectorySelect": 0})
    rx = WheelchairCodec.from_dbc()
    frames = node.counter_cycle((1, 0, 0, 0))
    assert [rx.decode(m).signals["E2E_Counter"] for m in frames] == list(range(16))
    # ...and the cycle does not advance that sequence: the next own frame has counter 3.
    nxt = codec.encode("DriveCommand", {"RunRequest": 0, "StopRequest": 0, "TrajectorySelect": 0})
    assert nxt.data[1] & 0x0F == 3


def test_shutdown_releases_run_requests_stop_and_keeps_the_trajectory() -> None:
    bus = _FakeBus()
    node = _node(bus, SupervisorScript(arm_at_s=0.0, trajectory_select=2))
    node._tick(0)
    node.shutdown()
    d = WheelchairCodec.from_dbc().decode(bus.sent[-1])
    assert d.name == "DriveCommand"
    assert d.signals["RunRequest"] == 0
    assert d.signals["StopRequest"] == 1
    assert d.signals["TrajectorySelect"] == 0  # KEEP


@pytest.mark.parametrize(
    "error", [can.CanOperationError("bcm gone"), OSError(19, "No such device")]
)
def test_shutdown_still_sends_the_stop_when_the_kernel_task_fails_to_stop(
    error: Exception,
) -> None:
    bus = _FakeBus(task=_FakeTask(stop_error=error))
    node = _node(bus, SupervisorScript(arm_at_s=0.0), kernel_periodic=True)
    node._tick(0)
    node.shutdown()  # must not raise
    assert bus.task.stopped
    d = WheelchairCodec.from_dbc().decode(bus.sent[-1])
    assert (d.signals["RunRequest"], d.signals["StopRequest"]) == (0, 1)


def test_a_second_shutdown_after_kernel_timed_sending_only_sends_the_stop_again() -> None:
    """shutdown() may be called twice (a signal handler and a finally): the kernel task is
    stopped once, the second call sends one plain stop request and raises nothing."""
    bus = _FakeBus()
    node = _node(bus, SupervisorScript(arm_at_s=0.0), kernel_periodic=True)
    node._tick(0)
    node.shutdown()
    first = len(bus.sent)
    bus.task.stop_error = AttributeError("stopped twice")  # a second stop() would raise
    node.shutdown()
    assert len(bus.sent) == first + 1
    d = WheelchairCodec.from_dbc().decode(bus.sent[-1])
    assert (d.signals["RunRequest"], d.signals["StopRequest"]) == (0, 1)


@pytest.mark.parametrize("last", [0, 4, 15])
def test_a_second_shutdown_s_stop_frame_follows_the_first_s_in_sequence(last: int) -> None:
    """The receiver saw the kernel's cycle up to counter ``last``, then both shutdowns'
    frames: the second call's frame is in sequence too (it was out of sequence, counter 0
    after 0, 1, 2: found by review)."""
    bus = _FakeBus()
    node = _node(bus, SupervisorScript(arm_at_s=0.0), kernel_periodic=True)
    node._tick(0)
    cycle = bus.periodic[0][0]
    rx = WheelchairCodec.from_dbc()
    for k in range(16 + last + 1):
        rx.decode(cycle[k % 16])
    node.shutdown()
    node.shutdown()
    assert len(bus.sent) == 4
    classes = [rx.decode(m).frame_class for m in bus.sent]
    assert classes[-1] in (FrameClass.OK, FrameClass.OK_SOME_LOST), classes


@pytest.mark.parametrize("error", [can.CanOperationError("bus off"), OSError(105, "ENOBUFS")])
def test_shutdown_does_not_raise_when_the_bus_refuses_the_stop(error: Exception) -> None:
    bus = _FakeBus(send_error=error)
    node = _node(bus, SupervisorScript())
    node.shutdown()  # must not raise
    assert bus.sent == []


# ------------------------------ the stop on the way out, after kernel-timed sending (fixed)
@pytest.mark.parametrize("sync_frames", [0, 1])
@pytest.mark.parametrize("last", range(16))
def test_the_stop_on_the_way_out_passes_the_e2e_check_wherever_the_kernel_stopped(
    last: int, sync_frames: int
) -> None:
    """The kernel sent the 16-frame cycle up to counter ``last``, then the node shuts down:
    a receiver that saw those frames accepts a StopRequest from the shutdown frames."""
    bus = _FakeBus()
    node = _node(bus, SupervisorScript(arm_at_s=0.0), kernel_periodic=True)
    node._tick(0)
    cycle = bus.periodic[0][0]
    rx = WheelchairCodec.from_dbc(sync_frames=sync_frames)
    for k in range(16 * 2 + last + 1):  # two full cycles, then up to ``last``
        assert rx.decode(cycle[k % 16]).accepted or k == 0
    node.shutdown()
    assert bus.task.stopped
    stops = [rx.decode(m) for m in bus.sent]
    assert any(d.accepted and d.signals["StopRequest"] == 1 for d in stops), stops
