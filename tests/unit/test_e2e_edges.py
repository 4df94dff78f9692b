"""E2E edge cases found by mutation testing: the shortest payload, and a reset receiver."""

from __future__ import annotations

import pytest

from afc_embedded.protocol.e2e import (
    E2EReceiver,
    E2EStatus,
    crc_ok,
    parse_data_id_list,
    protect,
)
from afc_embedded.runtime.clock import SimulatedClock

DID = parse_data_id_list("178288E2ACE1BDF35A872580B853BFDA")


def _frame(counter: int, n: int = 8) -> bytes:
    buf = bytearray(n)
    protect(buf, DID, counter)
    return bytes(buf)


def test_the_shortest_protected_payload_is_two_bytes() -> None:
    good = _frame(3, 2)
    assert crc_ok(good, DID)
    assert E2EReceiver(DID).check(good) is E2EStatus.OK
    assert not crc_ok(good[:1], DID)
    assert E2EReceiver(DID).check(good[:1]) is E2EStatus.WRONG_CRC


def test_reset_restores_the_window_and_accepts_the_next_sequence() -> None:
    rx = E2EReceiver(DID, max_delta_counter=2, sync_frames=2)
    for c in (0, 1, 9):  # 9: a jump, WRONG_SEQUENCE, resync pending
        rx.check(_frame(c))
    rx.check_no_data()
    rx.reset()
    assert rx.window == 2 and rx.last_counter is None and not rx.synchronised
    assert rx.check(_frame(5)) is E2EStatus.OK  # the first frame after a reset
    assert rx.check(_frame(6)) is E2EStatus.OK  # no resync frames left over
    assert rx.check(_frame(8)) is E2EStatus.OK_SOME_LOST


def test_simulated_clock_advances_by_zero_and_refuses_negative() -> None:
    clk = SimulatedClock(5)
    clk.advance(0)
    assert clk.now_ns() == 5
    clk.advance(7)
    assert clk.now_ns() == 12
    with pytest.raises(ValueError, match="dt_ns must be >= 0"):
        clk.advance(-1)
