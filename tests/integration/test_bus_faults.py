"""Real CAN faults as SocketCAN reports them: error frames (bus-off, error-passive, warnings)
and a full transmit queue (ENOBUFS), injected into the lock-step loop."""

from __future__ import annotations

import errno
from collections.abc import Iterator
from typing import Any, cast

import can
import pytest

from afc_embedded.runtime.lifecycle import NodeState, StopReason

from .drive_rig import DriveRig


@pytest.fixture
def rig() -> Iterator[DriveRig]:
    r = DriveRig("afc", arm_at_s=0.5)
    yield r
    r.close()


def inject(rig: DriveRig, can_id: int, data: bytes = bytes(8)) -> None:
    rig.recorder.send(can.Message(arbitration_id=can_id, is_error_frame=True, data=data, dlc=8))


class FullQueue:
    """The controller's bus, refusing the next ``ticks`` control ticks' sends with ENOBUFS."""

    def __init__(self, inner: can.BusABC) -> None:
        self.inner = inner
        self.refuse = False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.refuse:
            raise can.CanOperationError("Failed to transmit: No buffer space available",
                                        errno.ENOBUFS)  # fmt: skip
        self.inner.send(msg, timeout)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def test_bus_off_error_frame_stops_at_once(rig: DriveRig) -> None:
    rig.run_until(2.0)
    assert rig.state() is NodeState.RUNNING
    inject(rig, 0x040)  # CAN_ERR_BUSOFF
    rig.step()
    rig.step()
    assert rig.state() is NodeState.SAFE_STOP
    assert rig.controller.lifecycle.reason is StopReason.BUS_ERROR
    assert rig.controller.bus_health.state == "BUS_OFF"


def test_error_passive_stops(rig: DriveRig) -> None:
    rig.run_until(2.0)
    inject(rig, 0x004, bytes([0, 0x20, 0, 0, 0, 0, 0, 0]))  # CRTL, TX_PASSIVE
    rig.step()
    rig.step()
    assert rig.controller.lifecycle.reason is StopReason.BUS_ERROR
    assert rig.controller.bus_health.error_frames["error-passive"] == 1


def test_error_warning_is_counted_without_a_stop(rig: DriveRig) -> None:
    rig.run_until(2.0)
    inject(rig, 0x004, bytes([0, 0x08, 0, 0, 0, 0, 0, 0]))  # CRTL, TX_WARNING
    inject(rig, 0x088)  # protocol violation + bus error
    rig.run_for(0.5)
    assert rig.state() is NodeState.RUNNING
    h = rig.controller.bus_health
    assert h.error_frames["error-warning"] == 1 and h.error_frames["protocol"] == 1
    assert h.state == "ERROR_WARNING"


def test_short_enobufs_burst_is_counted_not_a_stop(rig: DriveRig) -> None:
    rig.run_until(2.0)
    node = rig.controller
    q = FullQueue(node.bus)
    node.bus = cast(can.BusABC, q)
    t0 = node.counters.ticks
    q.refuse = True
    while node.counters.ticks < t0 + 2:  # 2 control ticks (20 ms) with a full queue
        rig.loop.executor.run(until_ns=rig.now_ns + 1_000_000)
    q.refuse = False
    rig.run_for(0.5)
    assert rig.state() is NodeState.RUNNING
    assert node.bus_health.enobufs >= 2 and node.counters.send_errors >= 2


def test_persistent_enobufs_stops_after_3_ticks(rig: DriveRig) -> None:
    rig.run_until(2.0)
    node = rig.controller
    q = FullQueue(node.bus)
    node.bus = cast(can.BusABC, q)
    t0 = node.counters.ticks
    q.refuse = True
    while rig.state() is NodeState.RUNNING and node.counters.ticks < t0 + 20:
        rig.loop.executor.run(until_ns=rig.now_ns + 1_000_000)
    # 3 consecutive control ticks (30 ms) of refused sends: the documented budget.
    assert node.counters.ticks - t0 == 3
    assert node.lifecycle.reason is StopReason.BUS_ERROR


def test_other_send_failure_stops_at_once(rig: DriveRig) -> None:
    rig.run_until(2.0)
    node = rig.controller

    class Down(FullQueue):
        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            raise can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN)

    node.bus = cast(can.BusABC, Down(node.bus))
    rig.step()
    assert node.lifecycle.reason is StopReason.BUS_ERROR
