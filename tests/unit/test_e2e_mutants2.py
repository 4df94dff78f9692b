"""E2E receiver after a reset (mutation run): once the first frame is accepted, the receiver
is synchronised, even if a resynchronisation was pending when it was reset."""

from __future__ import annotations

from afc_embedded.protocol.e2e import E2EReceiver, E2EStatus, parse_data_id_list, protect

DID = parse_data_id_list("178288E2ACE1BDF35A872580B853BFDA")


def _frame(counter: int) -> bytes:
    buf = bytearray(8)
    protect(buf, DID, counter)
    return bytes(buf)


def test_first_frame_after_a_reset_synchronises_the_receiver() -> None:
    rx = E2EReceiver(DID, max_delta_counter=2, sync_frames=2)
    for c in (0, 1, 9):  # 9: a jump, WRONG_SEQUENCE, 2 sync frames pending
        rx.check(_frame(c))
    assert not rx.synchronised
    rx.reset()
    assert rx.check(_frame(5)) is E2EStatus.OK
    assert rx.synchronised  # the next in-window frame is accepted ...
    assert rx.check(_frame(6)) is E2EStatus.OK  # ... as it is


def test_a_fresh_receiver_is_synchronised_after_its_first_frame() -> None:
    rx = E2EReceiver(DID)
    assert not rx.synchronised
    assert rx.check(_frame(3)) is E2EStatus.OK
    assert rx.synchronised
