"""AUTOSAR E2E Profile 2: CRC, sender counter, receiver classification and resync."""

from __future__ import annotations

from itertools import combinations
from pathlib import Path

import cantools
import pytest
from cantools.database.can import Database
from e2e.crc import calculate_crc8_h2f
from hypothesis import given
from hypothesis import strategies as st

from afc_embedded.protocol.e2e import (
    ACCEPTED,
    MAX_DELTA_LIMIT,
    E2EReceiver,
    E2ESender,
    E2EStatus,
    compute_crc,
    counter_of,
    crc_ok,
    parse_data_id_list,
    protect,
)

DBC_PATH = Path(__file__).resolve().parents[2] / "dbc" / "afc_wheelchair.dbc"
DID = parse_data_id_list("178288E2ACE1BDF35A872580B853BFDA")
PAYLOAD = bytes.fromhex("00A0123456789ABC")  # high nibble of byte 1 is data


def _protected_lists() -> dict[str, bytes]:
    db = cantools.database.load_file(str(DBC_PATH))
    assert isinstance(db, Database)
    out: dict[str, bytes] = {}
    for msg in db.messages:
        assert msg.dbc is not None
        attr = msg.dbc.attributes.get("E2EDataIDList")
        if attr is not None and attr.value:
            out[msg.name] = parse_data_id_list(str(attr.value))
    return out


def _reference_crc8h2f(data: bytes) -> int:
    """Bitwise CRC8H2F (poly 0x2F, init 0xFF, xor-out 0xFF): an oracle independent of the
    autosar-e2e package."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def frame(counter: int, data_id_list: bytes = DID, payload: bytes = PAYLOAD) -> bytes:
    buf = bytearray(payload)
    protect(buf, data_id_list, counter)
    return bytes(buf)


# --------------------------------------------------------------------------- CRC and protect
def test_crc8h2f_check_value() -> None:
    # AUTOSAR SWS CRC Library: CRC8H2F("123456789") = 0xDF.
    assert calculate_crc8_h2f(b"123456789") == 0xDF
    assert _reference_crc8h2f(b"123456789") == 0xDF


@given(st.binary(min_size=8, max_size=8), st.integers(0, 15))
def test_protect_matches_independent_reference(payload: bytes, counter: int) -> None:
    buf = bytearray(payload)
    protect(buf, DID, counter)
    assert counter_of(buf) == counter
    assert buf[1] >> 4 == payload[1] >> 4  # data nibble kept
    assert buf[2:] == payload[2:]
    assert buf[0] == _reference_crc8h2f(bytes(buf[1:]) + bytes((DID[counter],)))
    assert buf[0] == compute_crc(buf, DID)
    assert crc_ok(buf, DID)


@given(st.binary(min_size=8, max_size=8), st.integers(0, 15), st.integers(0, 7), st.data())
def test_any_single_byte_error_fails_crc(
    payload: bytes, counter: int, index: int, data: st.DataObject
) -> None:
    buf = bytearray(frame(counter, payload=payload))
    buf[index] ^= data.draw(st.integers(1, 255))
    if index == 1 and counter_of(buf) != counter:
        return  # a counter change also changes the DataID byte: covered by the flip tests
    assert not crc_ok(buf, DID)


def test_protect_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError):
        protect(bytearray(8), DID, 16)
    with pytest.raises(ValueError):
        protect(bytearray(1), DID, 0)
    with pytest.raises(ValueError):
        E2EReceiver(b"\x00" * 15)
    with pytest.raises(ValueError):
        E2EReceiver(DID, max_delta_counter=0)
    with pytest.raises(ValueError):
        E2EReceiver(DID, max_delta_counter=MAX_DELTA_LIMIT + 1)
    with pytest.raises(ValueError):
        E2EReceiver(DID, sync_frames=-1)
    with pytest.raises(ValueError):
        E2ESender(DID, first_counter=16)
    assert not crc_ok(b"\x00", DID)


def test_parse_data_id_list() -> None:
    assert parse_data_id_list("000102030405060708090A0B0C0D0E0F") == bytes(range(16))
    assert parse_data_id_list(" 000102030405060708090a0b0c0d0e0f ") == bytes(range(16))
    for bad in ("", "00", "0" * 31, "0" * 34, "G" * 32):
        with pytest.raises(ValueError):
            parse_data_id_list(bad)


# --------------------------------------------------------------------------- sender
def test_sender_counts_and_wraps_and_forced_counter_does_not_advance() -> None:
    sender = E2ESender(DID, first_counter=14)
    used = []
    for _ in range(4):
        buf = bytearray(PAYLOAD)
        used.append(sender.protect(buf))
        assert crc_ok(buf, DID)
        assert counter_of(buf) == used[-1]
    assert used == [14, 15, 0, 1]
    buf = bytearray(PAYLOAD)
    assert sender.protect(buf, counter=9) == 9
    assert counter_of(buf) == 9
    assert sender.next_counter == 2


# --------------------------------------------------------------------------- receiver classes
def test_every_class_from_a_crafted_sequence() -> None:
    rx = E2EReceiver(DID)
    seen = [
        rx.check_no_data(),  # before any frame
        rx.check(frame(5)),  # first frame: OK whatever its counter
        rx.check(frame(6)),
        rx.check(frame(6)),  # duplicate
        rx.check(frame(8)),  # one lost
        rx.check(frame(12)),  # three lost: beyond MaxDeltaCounter 2
        rx.check(frame(13)),  # re-synced on the wrong-sequence frame
        rx.check(b"\x00" + frame(14)[1:]),  # corrupted CRC
        rx.check(frame(14)),  # the corrupted frame did not move the reference
    ]
    assert seen == [
        E2EStatus.NO_NEW_DATA,
        E2EStatus.OK,
        E2EStatus.OK,
        E2EStatus.REPEATED,
        E2EStatus.OK_SOME_LOST,
        E2EStatus.WRONG_SEQUENCE,
        E2EStatus.OK,
        E2EStatus.WRONG_CRC,
        E2EStatus.OK,
    ]
    assert set(seen) == set(E2EStatus)
    assert {E2EStatus.OK, E2EStatus.OK_SOME_LOST} == ACCEPTED


def test_counter_wraps_and_one_step_back_is_wrong_sequence() -> None:
    rx = E2EReceiver(DID)
    assert [rx.check(frame(c)) for c in (14, 15, 0, 1)] == [E2EStatus.OK] * 4
    assert rx.check(frame(0)) is E2EStatus.WRONG_SEQUENCE  # delta 15 = an older frame


@pytest.mark.parametrize("max_delta", [1, 2, 3, 14])
def test_delta_classification_for_every_delta(max_delta: int) -> None:
    for last in range(16):
        for delta in range(16):
            rx = E2EReceiver(DID, max_delta_counter=max_delta)
            assert rx.check(frame(last)) is E2EStatus.OK
            status = rx.check(frame((last + delta) % 16))
            if delta == 0:
                expected = E2EStatus.REPEATED
            elif delta == 1:
                expected = E2EStatus.OK
            elif delta <= max_delta:
                expected = E2EStatus.OK_SOME_LOST
            else:
                expected = E2EStatus.WRONG_SEQUENCE
            assert status is expected, (last, delta)


def test_repeated_and_wrong_crc_leave_state_unchanged() -> None:
    rx = E2EReceiver(DID)
    rx.check(frame(3))
    for _ in range(5):
        assert rx.check(frame(3)) is E2EStatus.REPEATED
        assert rx.check(bytes([frame(9)[0] ^ 1]) + frame(9)[1:]) is E2EStatus.WRONG_CRC
    assert rx.last_counter == 3
    assert rx.check(frame(4)) is E2EStatus.OK


def test_frame_from_another_message_fails_crc() -> None:
    lists = list(_protected_lists().values())
    for counter in range(16):
        rx = E2EReceiver(lists[0])
        assert rx.check(frame(counter, lists[1])) is E2EStatus.WRONG_CRC


# --------------------------------------------------------------------------- resync rule
def test_resync_on_next_frame_by_default() -> None:
    rx = E2EReceiver(DID)
    rx.check(frame(0))
    assert rx.check(frame(8)) is E2EStatus.WRONG_SEQUENCE
    assert rx.last_counter == 8  # the wrong-sequence frame becomes the reference
    assert rx.synchronised
    assert rx.check(frame(9)) is E2EStatus.OK


def test_resync_with_sync_frames_requires_a_run_of_in_sequence_frames() -> None:
    rx = E2EReceiver(DID, sync_frames=2)
    rx.check(frame(0))
    assert rx.check(frame(1)) is E2EStatus.OK
    assert rx.check(frame(9)) is E2EStatus.WRONG_SEQUENCE
    assert not rx.synchronised
    assert rx.check(frame(10)) is E2EStatus.WRONG_SEQUENCE  # 1st of 2 sync frames
    assert rx.check(frame(10)) is E2EStatus.REPEATED  # does not count towards sync
    assert rx.check(frame(3)) is E2EStatus.WRONG_SEQUENCE  # out of order: sync restarts
    assert rx.check(frame(4)) is E2EStatus.WRONG_SEQUENCE
    assert rx.check(frame(6)) is E2EStatus.WRONG_SEQUENCE  # in window: counts as a step
    assert rx.synchronised
    assert rx.check(frame(7)) is E2EStatus.OK


def test_reset_accepts_next_frame_as_first() -> None:
    rx = E2EReceiver(DID)
    rx.check(frame(0))
    rx.reset()
    assert rx.last_counter is None
    assert rx.check(frame(11)) is E2EStatus.OK


# --------------------------------------------------------------------------- window growth
def test_no_data_widens_window_until_next_accepted_frame() -> None:
    rx = E2EReceiver(DID)
    rx.check(frame(0))
    rx.check_no_data()
    rx.check_no_data()
    assert rx.window == 4
    # Two frames lost while the watchdog counted two silent cycles: not a sequence error.
    assert rx.check(frame(3)) is E2EStatus.OK_SOME_LOST
    assert rx.window == 2
    assert rx.check(frame(6)) is E2EStatus.WRONG_SEQUENCE


def test_window_growth_is_capped_and_can_be_disabled() -> None:
    rx = E2EReceiver(DID)
    rx.check(frame(0))
    for _ in range(40):
        assert rx.check_no_data() is E2EStatus.NO_NEW_DATA
    assert rx.window == MAX_DELTA_LIMIT
    assert rx.check(frame(15)) is E2EStatus.WRONG_SEQUENCE  # delta 15 never "some lost"

    fixed = E2EReceiver(DID, widen_on_no_data=False)
    fixed.check(frame(0))
    fixed.check_no_data()
    fixed.check_no_data()
    assert fixed.window == 2
    assert fixed.check(frame(3)) is E2EStatus.WRONG_SEQUENCE


def test_no_data_before_first_frame_does_not_widen() -> None:
    rx = E2EReceiver(DID)
    rx.check_no_data()
    assert rx.window == 2


# --------------------------------------------------------------------------- bit flips
def _flip_masks() -> list[int]:
    masks = []
    for k in (1, 2, 3):
        for bits in combinations(range(64), k):
            mask = 0
            for bit in bits:
                mask |= 1 << bit
            masks.append(mask)
    return masks


FLIP_MASKS = _flip_masks()


def _accepted_flips(data_id_list: bytes, counter: int) -> int:
    """How many 1-, 2-, 3-bit flips of the frame with ``counter`` a receiver accepts right
    after the genuine frame ``counter - 1``."""
    previous = frame((counter - 1) % 16, data_id_list)
    current = int.from_bytes(frame(counter, data_id_list), "little")

    def synced() -> E2EReceiver:
        rx = E2EReceiver(data_id_list)
        assert rx.check(previous) is E2EStatus.OK
        return rx

    rx = synced()
    accepted = 0
    for mask in FLIP_MASKS:
        status = rx.check((current ^ mask).to_bytes(8, "little"))
        if status is not E2EStatus.WRONG_CRC:  # state may have moved: start over
            accepted += status in ACCEPTED
            rx = synced()
    return accepted


def test_flip_mask_count() -> None:
    assert len(FLIP_MASKS) == 64 + 2016 + 41664


@pytest.mark.parametrize("name", sorted(_protected_lists()))
def test_every_1_2_3_bit_flip_rejected_for_every_counter(name: str) -> None:
    data_id_list = _protected_lists()[name]
    assert [_accepted_flips(data_id_list, c) for c in range(16)] == [0] * 16


def test_naive_data_id_list_lets_some_3_bit_flips_through() -> None:
    # Why the DBC's DataIDLists were chosen by search (docs/protocol.md): flipping counter
    # bits can turn counter c into c+1 (c=1 -> 2 is a 2-bit flip), which also swaps the
    # DataID byte under the CRC; for some lists one more flipped data bit then passes the CRC
    # *and* the counter check.
    naive = bytes.fromhex("00112233445566778899AABBCCDDEEFF")
    assert [_accepted_flips(naive, c) for c in (1, 5, 9, 13)] == [1, 1, 1, 1]
