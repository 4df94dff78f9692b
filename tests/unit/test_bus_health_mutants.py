"""The CAN controller's health (docs/hil.md, "CAN faults and how the controller reacts"):
which send failures are ENOBUFS, the 3-tick ENOBUFS streak, and which bytes of an error
frame are read. Each test here kills a mutant that survived the mutation run."""

from __future__ import annotations

import errno
import logging

import can
import pytest

from afc_embedded.runtime.bus_health import BusHealth, is_enobufs


def _error_frame(cls: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=cls, is_error_frame=True, data=data, dlc=len(data))


# ----------------------------------------------------------------- which failures are ENOBUFS
@pytest.mark.parametrize(
    "exc",
    [
        # python-can's SocketCAN send: the errno travels as CanError.error_code
        can.CanOperationError("Failed to transmit", errno.ENOBUFS),
        # a plain socket error whose text is not the English strerror
        OSError(errno.ENOBUFS, "Kein Pufferplatz verfuegbar"),
    ],
)
def test_enobufs_is_known_by_its_code_and_stops_only_on_the_3rd_tick(exc: Exception) -> None:
    assert is_enobufs(exc)
    h = BusHealth()
    # a full transmit queue: a stop when the drive command of 3 consecutive ticks failed
    assert [h.send_failed(exc, tick, command=True) for tick in (1, 2, 3)] == [False, False, True]
    assert h.enobufs == 3


@pytest.mark.parametrize("exc", [ValueError("bad frame"), OSError("no errno"), can.CanError("x")])
def test_a_send_failure_without_any_code_is_not_enobufs_and_stops_at_once(exc: Exception) -> None:
    assert not is_enobufs(exc)
    assert BusHealth().send_failed(exc, 1, command=True) is True  # any other failure: stop now


def test_a_tick_without_a_refused_command_ends_the_enobufs_streak() -> None:
    full = OSError(errno.ENOBUFS, "No buffer space available")
    h = BusHealth()
    assert not h.send_failed(full, 10, command=True)
    assert not h.send_failed(full, 11, command=True)
    # tick 12: every command frame went out; the streak is over
    assert not h.send_failed(full, 13, command=True)  # 1 of 3, not 3 of 3
    assert not h.send_failed(full, 14, command=True)  # 2
    assert h.send_failed(full, 15, command=True)  # 3 consecutive ticks: stop


# ----------------------------------------------------------------- error frames
def test_error_passive_stops_with_its_name_and_is_counted_once() -> None:
    h = BusHealth()
    h.on_error_frame(_error_frame(0x004, bytes([0, 0x20, 0, 0, 0, 0, 0, 0])))  # TX passive
    assert h.take_trip() == "error-passive"  # the reason in the one-line bus error log
    assert h.state == "ERROR_PASSIVE"
    assert h.error_frames == {"error-passive": 1}  # not also a controller overflow
    assert h.take_trip() is None  # once per event


def test_controller_overflow_is_counted_and_logged_without_a_stop(
    caplog: pytest.LogCaptureFixture,
) -> None:
    h = BusHealth()
    with caplog.at_level(logging.WARNING, logger="afc.bus"):
        h.on_error_frame(_error_frame(0x004, bytes([0, 0x01, 0, 0, 0, 0, 0, 0])))  # RX overflow
    assert h.error_frames == {"controller-overflow": 1}
    assert "CAN error frame: controller-overflow" in caplog.text
    assert h.take_trip() is None
    assert h.state == "ERROR_ACTIVE"


def test_data_1_is_read_as_controller_state_only_in_a_controller_problem_frame() -> None:
    # linux/can/error.h: data[1] holds the controller's state only with class CAN_ERR_CRTL
    # (0x004). A lost-arbitration frame (0x002) is counted, no stop, whatever its bytes.
    h = BusHealth()
    h.on_error_frame(_error_frame(0x002, bytes([5, 0x30, 0, 0, 0, 0, 0, 0])))
    assert h.take_trip() is None
    assert h.state == "ERROR_ACTIVE"
    assert h.error_frames == {"lost-arbitration": 1}
    # A warning-looking data[1] in a protocol-violation frame (0x008) is no warning either.
    h.on_error_frame(_error_frame(0x008, bytes([0, 0x0C, 0x08, 0, 0, 0, 0, 0])))
    assert h.state == "ERROR_ACTIVE"
    assert h.error_frames == {"lost-arbitration": 1, "protocol": 1}


# linux/can/error.h classes (in the id) and the kind each is counted and reported under
KINDS = [
    (0x001, "tx-timeout"),
    (0x002, "lost-arbitration"),
    (0x008, "protocol"),
    (0x010, "transceiver"),
    (0x020, "no-ack"),
    (0x080, "bus-error"),
    (0x100, "restarted"),
]


@pytest.mark.parametrize(("cls", "kind"), KINDS)
def test_each_error_frame_is_counted_under_its_kind_and_logged_once(
    cls: int, kind: str, caplog: pytest.LogCaptureFixture
) -> None:
    # docs/hil.md: counted and logged once per kind, no stop
    h = BusHealth()
    with caplog.at_level(logging.WARNING, logger="afc.bus"):
        for _ in range(3):
            h.on_error_frame(_error_frame(cls, bytes(8)))
    assert dict(h.error_frames) == {kind: 3}
    assert [r.getMessage() for r in caplog.records] == [f"CAN error frame: {kind}"]
    assert h.take_trip() is None


def test_bus_off_is_a_trip_named_bus_off_once() -> None:
    h = BusHealth()
    h.on_error_frame(_error_frame(0x040, bytes(8)))
    h.on_error_frame(_error_frame(0x040, bytes(8)))
    assert h.error_frames["bus-off"] == 2
    assert h.state == "BUS_OFF"
    assert h.take_trip() == "bus-off"
    assert h.take_trip() is None  # once per event


def test_a_controller_restart_returns_the_state_to_error_active() -> None:
    # bus-off, then the kernel's restart (restart-ms or ip link): the reported state is the
    # CAN controller's again, ERROR_ACTIVE; the trip already taken stays taken.
    h = BusHealth()
    h.on_error_frame(_error_frame(0x040, bytes(8)))
    assert h.state == "BUS_OFF"
    h.on_error_frame(_error_frame(0x100, bytes(8)))
    assert h.state == "ERROR_ACTIVE"
