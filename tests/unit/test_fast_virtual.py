"""FastVirtualBus hands each receiver what python-can's VirtualBus would, only cheaper;
BusRecorder's tap leaves the node's frame as it was."""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import can
import pytest

from afc_embedded.runtime.clock import SimulatedClock
from sim_plant.fast_virtual import FastVirtualBus
from sim_plant.recording import BusRecorder

_n = itertools.count()

SLOTS = (
    "arbitration_id",
    "is_extended_id",
    "is_remote_frame",
    "is_error_frame",
    "channel",
    "dlc",
    "data",
    "is_fd",
    "is_rx",
    "bitrate_switch",
    "error_state_indicator",
)


def _channel() -> str:
    return f"fast-virtual-{os.getpid()}-{next(_n)}"


def _received(sender_cls: type[can.BusABC], msg: can.Message) -> can.Message:
    ch = _channel()
    tx = sender_cls(channel=ch, receive_own_messages=False)
    rx = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    try:
        tx.send(msg)
        got = rx.recv(timeout=1.0)
        assert got is not None
        return got
    finally:
        tx.shutdown()
        rx.shutdown()


@pytest.mark.parametrize(
    "msg",
    [
        can.Message(arbitration_id=0x123, is_extended_id=False, data=[1, 2, 3, 4, 5, 6, 7, 8]),
        can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, dlc=2, data=[9, 10]),
        can.Message(arbitration_id=0x7FF, is_extended_id=False, is_remote_frame=True, dlc=0),
        can.Message(
            arbitration_id=0x10,
            is_fd=True,
            bitrate_switch=True,
            error_state_indicator=True,
            is_extended_id=False,
            data=bytes(range(12)),
        ),
    ],
)
def test_receiver_copy_matches_python_cans_virtual_bus(msg: can.Message) -> None:
    theirs = _received(can.interfaces.virtual.VirtualBus, msg)
    ours = _received(FastVirtualBus, msg)
    for slot in SLOTS:
        a, b = getattr(theirs, slot), getattr(ours, slot)
        if slot == "channel":  # each run has its own channel name
            assert isinstance(b, str) and b.startswith("fast-virtual-")
        else:
            assert a == b, slot
    assert type(ours.data) is type(theirs.data)
    assert ours.is_rx is True


def test_receivers_get_their_own_copy_of_the_data() -> None:
    ch = _channel()
    tx = FastVirtualBus(channel=ch, receive_own_messages=False)
    rx1 = FastVirtualBus(channel=ch, receive_own_messages=False)
    rx2 = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    try:
        msg = can.Message(arbitration_id=0x42, is_extended_id=False, data=[1, 2])
        tx.send(msg)
        msg.data[0] = 99  # the sender reuses its frame
        a, b = rx1.recv(timeout=0.0), rx2.recv(timeout=1.0)
        assert a is not None and b is not None
        assert a is not b and a.data is not b.data
        assert list(a.data) == [1, 2] and list(b.data) == [1, 2]
        a.data[1] = 77
        assert list(b.data) == [1, 2]
        assert tx.recv(timeout=0.0) is None  # not its own frame
    finally:
        for bus in (tx, rx1, rx2):
            bus.shutdown()


def test_plain_virtual_bus_on_the_same_channel_reaches_it() -> None:
    ch = _channel()
    fast = FastVirtualBus(channel=ch, receive_own_messages=False)
    plain = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    try:
        assert fast.recv(timeout=0.0) is None
        plain.send(can.Message(arbitration_id=0x55, is_extended_id=False, data=[5]))
        got = fast.recv(timeout=0.0)
        assert got is not None and got.arbitration_id == 0x55 and list(got.data) == [5]
        assert fast.recv(timeout=0.0) is None
    finally:
        fast.shutdown()
        plain.shutdown()


def test_closed_bus_refuses_send_and_receive() -> None:
    bus = FastVirtualBus(channel=_channel(), receive_own_messages=False)
    bus.shutdown()
    with pytest.raises(can.CanOperationError):
        bus.send(can.Message(arbitration_id=1, is_extended_id=False))
    with pytest.raises(can.CanOperationError):
        bus.recv(timeout=0.0)


def test_recorder_tap_stamps_the_log_and_gives_the_frame_back(tmp_path: Path) -> None:
    clock = SimulatedClock(start_ns=2_500_000_000)  # 2.5 s of simulated time
    rec = BusRecorder(tmp_path / "run.blf", clock)
    msg = can.Message(
        timestamp=123.0, arbitration_id=0x321, is_extended_id=False, data=[7, 8], is_rx=True
    )
    rec.tap(msg)
    clock.advance(750_000_000)
    rec.tap(msg)
    rec.close()
    assert msg.timestamp == 123.0
    assert list(msg.data) == [7, 8]
    logged = list(can.LogReader(str(tmp_path / "run.blf")))
    assert [m.arbitration_id for m in logged] == [0x321, 0x321]
    assert all(list(m.data) == [7, 8] for m in logged)
    # The log's time axis is the simulated clock's, not the frame's own timestamp.
    assert logged[1].timestamp - logged[0].timestamp == pytest.approx(0.75, abs=1e-6)


def _reads_with_filter(cls: type[can.BusABC]) -> list[int | None]:
    ch = _channel()
    tx = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    rx = cls(
        channel=ch,
        receive_own_messages=False,
        can_filters=[{"can_id": 0x20, "can_mask": 0x7FF, "extended": False}],
    )
    try:
        for i in (0x10, 0x20, 0x20):
            tx.send(can.Message(arbitration_id=i, is_extended_id=False, data=[i]))
        out: list[int | None] = []
        for _ in range(4):
            m = rx.recv(timeout=0.0)
            out.append(None if m is None else m.arbitration_id)
        return out
    finally:
        tx.shutdown()
        rx.shutdown()


def test_timeout_zero_read_with_filters_is_python_cans() -> None:
    # A non-matching frame ends a timeout=0 read with None and is consumed, as in BusABC.
    theirs = _reads_with_filter(can.interfaces.virtual.VirtualBus)
    assert theirs == [None, 0x20, 0x20, None]
    assert _reads_with_filter(FastVirtualBus) == theirs


def test_blocking_read_waits_for_a_frame_from_another_thread() -> None:
    import threading

    ch = _channel()
    rx = FastVirtualBus(channel=ch, receive_own_messages=False)
    tx = FastVirtualBus(channel=ch, receive_own_messages=False)
    try:
        t = threading.Timer(
            0.05, tx.send, [can.Message(arbitration_id=7, is_extended_id=False, data=[1])]
        )
        t.start()
        m = rx.recv(timeout=5.0)
        t.join()
        assert m is not None and m.arbitration_id == 7
        assert rx.recv(timeout=0.01) is None
    finally:
        rx.shutdown()
        tx.shutdown()


# --------------------------------------------------------------- accept_ids: kernel-like filter
def _frame(i: int, **kw: bool) -> can.Message:
    return can.Message(arbitration_id=i, is_extended_id=False, data=[i & 0xFF], **kw)


def test_accept_ids_queues_only_those_ids_and_error_frames() -> None:
    ch = _channel()
    tx = FastVirtualBus(channel=ch, receive_own_messages=False)
    rx = FastVirtualBus(channel=ch, receive_own_messages=False, accept_ids=[0x20])
    everyone = FastVirtualBus(channel=ch, receive_own_messages=False)
    try:
        for i in (0x10, 0x20, 0x30, 0x20):
            tx.send(_frame(i))
        tx.send(_frame(0x7F, is_error_frame=True))
        tx.send(can.Message(arbitration_id=0x20, is_extended_id=True, data=[1]))
        assert rx.queue.qsize() == 3  # never queued: 0x10, 0x30 and the extended 0x20
        got = [rx.recv(timeout=0.0) for _ in range(4)]
        assert [(m.arbitration_id, m.is_error_frame) for m in got if m is not None] == [
            (0x20, False),
            (0x20, False),
            (0x7F, True),
        ]
        assert got[3] is None
        # A bus without accept_ids still gets every frame.
        n = 0
        while everyone.recv(timeout=0.0) is not None:
            n += 1
        assert n == 6
    finally:
        for bus in (tx, rx, everyone):
            bus.shutdown()


def test_accept_ids_skips_a_plain_senders_frame_without_ending_the_read() -> None:
    # A plain virtual bus queues everything; the filtered bus reads past the others to the
    # next accepted frame, as a kernel-filtered socket never sees them.
    ch = _channel()
    plain = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    rx = FastVirtualBus(channel=ch, receive_own_messages=False, accept_ids={0x20})
    try:
        for i in (0x10, 0x11, 0x20):
            plain.send(_frame(i))
        m = rx.recv(timeout=0.0)
        assert m is not None and m.arbitration_id == 0x20
        assert rx.recv(timeout=0.0) is None
        plain.send(_frame(0x10))
        assert rx.recv(timeout=0.05) is None  # a blocking read does not return it either
        # ... and reads past it to an accepted frame queued behind, however short the wait.
        plain.send(_frame(0x10))
        plain.send(_frame(0x20))
        m = rx.recv(timeout=1e-7)
        assert m is not None and m.arbitration_id == 0x20
    finally:
        plain.shutdown()
        rx.shutdown()


def test_accept_ids_blocking_read_without_timeout_waits_for_an_accepted_frame() -> None:
    import threading

    ch = _channel()
    plain = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    rx = FastVirtualBus(channel=ch, receive_own_messages=False, accept_ids={0x20})
    try:

        def later() -> None:
            plain.send(_frame(0x10))
            plain.send(_frame(0x20))

        t = threading.Timer(0.05, later)
        t.start()
        m = rx.recv(timeout=None)
        t.join()
        assert m is not None and m.arbitration_id == 0x20
    finally:
        plain.shutdown()
        rx.shutdown()


def test_accept_ids_needs_the_unbounded_queue_and_a_refused_bus_leaves_nothing() -> None:
    from can.interfaces.virtual import channels

    ch = _channel()
    with pytest.raises(ValueError, match="rx_queue_size"):
        FastVirtualBus(channel=ch, rx_queue_size=10, accept_ids=[1])
    assert ch not in channels  # no half-built bus left on the channel


def test_the_closed_loops_buses_accept_what_the_command_lines_filters_accept() -> None:
    # The in-process loop stands for the nodes' processes: each bus accepts exactly the ids
    # of the kernel filters that node's command line opens its bus with.
    from afc_embedded.config import ControllerConfig
    from afc_embedded.drives.factory import build_drive, drive_filters
    from afc_embedded.protocol.codec import WheelchairCodec
    from afc_embedded.runtime.controller_node import CONSUMED
    from sim_plant.harness import ClosedLoop, LoopOptions
    from sim_plant.node import CONSUMED as PLANT_CONSUMED

    codec = WheelchairCodec.from_dbc()
    for kind in ("afc", "odrive", "cia402"):
        cfg = ControllerConfig()
        if kind != "afc":
            from dataclasses import replace

            cfg = replace(cfg, drive=replace(cfg.drive, kind=kind))
        loop = ClosedLoop(LoopOptions(controller=cfg, duration_s=0.1))
        try:
            plant_bus, joystick_bus, controller_bus, _ = loop.buses
            filters = codec.receive_filters(CONSUMED) + drive_filters(build_drive(cfg, codec))
            assert controller_bus._accept == frozenset(f["can_id"] for f in filters)
            assert joystick_bus._accept == frozenset()  # its command line: can_filters=[]
            if kind == "afc":
                plant = frozenset(f["can_id"] for f in codec.receive_filters(PLANT_CONSUMED))
                assert plant_bus._accept == plant
            else:
                assert plant_bus._accept is None  # a simulated drive's own protocol
        finally:
            loop.close()


def test_a_recorded_loop_logs_the_whole_bus(tmp_path: Path) -> None:
    # With --log the controller's frame tap writes the log: its bus then reads every frame
    # (the plant's truth too), so the log holds what a bus monitor would.
    from sim_plant.harness import ClosedLoop, LoopOptions

    loop = ClosedLoop(LoopOptions(duration_s=0.1, record=str(tmp_path / "run.blf")))
    try:
        assert loop.buses[2]._accept is None
    finally:
        loop.close()
    loop = ClosedLoop(LoopOptions(duration_s=0.1))
    try:
        assert loop.buses[2]._accept is not None
    finally:
        loop.close()
