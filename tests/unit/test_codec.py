"""WheelchairCodec: strict encoding, never-raising classified decoding, E2E, lookups."""

from __future__ import annotations

import math
import random
from itertools import combinations
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from afc_embedded.protocol import (
    ACCEPTED_CLASSES,
    PROTECTED_MESSAGES,
    UNKNOWN_NAME,
    DbcError,
    EncodeError,
    FrameClass,
    UnknownMessageError,
    WheelchairCodec,
)
from afc_embedded.protocol import codec as codec_module
from afc_embedded.protocol.e2e import parse_data_id_list, protect

DBC_PATH = Path(__file__).resolve().parents[2] / "dbc" / "afc_wheelchair.dbc"
DBC_TEXT = DBC_PATH.read_text(encoding="utf-8")
BASE = WheelchairCodec.from_dbc(DBC_PATH)  # read-only use: lookups and layouts

# (message, page): one entry per message, one per page of a multiplexed message.
LAYOUTS: list[tuple[str, int | None]] = []
for _name in BASE.message_names():
    _dbc = BASE.database.get_message_by_name(_name)
    _mux = [s for s in _dbc.signals if s.is_multiplexer]
    if _mux:
        LAYOUTS += [(_name, page) for page in sorted(_mux[0].choices or {})]
    else:
        LAYOUTS.append((_name, None))


def data_id_list(name: str) -> bytes:
    specifics = BASE.database.get_message_by_name(name).dbc
    assert specifics is not None
    return parse_data_id_list(str(specifics.attributes["E2EDataIDList"].value))


def fresh() -> WheelchairCodec:
    return WheelchairCodec.from_dbc(DBC_PATH)


ROUND_TRIP = fresh()


def layout_signals(name: str, page: int | None) -> list[str]:
    dbc = BASE.database.get_message_by_name(name)
    out = []
    for sig in dbc.signals:
        if sig.name in ("E2E_CRC", "E2E_Counter"):
            continue
        if sig.multiplexer_ids and page not in sig.multiplexer_ids:
            continue
        out.append(sig.name)
    return out


def scale_of(name: str, signal: str) -> float:
    sig = BASE.database.get_message_by_name(name).get_signal_by_name(signal)
    return abs(float(sig.conversion.scale))


def is_integer_signal(name: str, signal: str) -> bool:
    sig = BASE.database.get_message_by_name(name).get_signal_by_name(signal)
    return sig.conversion.scale == 1 and sig.conversion.offset == 0 and not sig.is_float


def value_strategy(name: str, signal: str, page: int | None) -> st.SearchStrategy[Any]:
    dbc_sig = BASE.database.get_message_by_name(name).get_signal_by_name(signal)
    if dbc_sig.is_multiplexer:
        return st.just(page)
    choices = BASE.choices(name, signal)
    if choices:
        return st.sampled_from(sorted(choices))
    lo, hi = BASE.signal_range(name, signal)
    if is_integer_signal(name, signal):
        return st.integers(int(lo), int(hi))
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def nominal(name: str, page: int | None = None) -> dict[str, float | int | str]:
    """A valid signal set: each signal at the middle of its range (or first enum value)."""
    out: dict[str, float | int | str] = {}
    for sig in layout_signals(name, page):
        dbc_sig = BASE.database.get_message_by_name(name).get_signal_by_name(sig)
        choices = BASE.choices(name, sig)
        if dbc_sig.is_multiplexer:
            out[sig] = page if page is not None else 0
        elif choices:
            out[sig] = min(choices)
        else:
            lo, hi = BASE.signal_range(name, sig)
            mid = (lo + hi) / 2
            out[sig] = round(mid) if is_integer_signal(name, sig) else mid
    return out


def std(frame_id: int, data: bytes | None, **kwargs: Any) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, **kwargs)


# --------------------------------------------------------------------------- round trip
@pytest.mark.parametrize(("name", "page"), LAYOUTS, ids=[f"{n}-{p}" for n, p in LAYOUTS])
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_round_trip_within_one_lsb(name: str, page: int | None, data: st.DataObject) -> None:
    codec = ROUND_TRIP  # shared: each example encodes then decodes, so counters stay in step
    values = {
        s: data.draw(value_strategy(name, s, page), label=s) for s in layout_signals(name, page)
    }
    msg = codec.encode(name, values)
    assert msg.arbitration_id == codec.frame_id(name)
    assert not msg.is_extended_id
    assert msg.dlc == 8 and len(msg.data) == 8
    decoded = codec.decode(msg)
    assert decoded.frame_class is FrameClass.OK
    assert decoded.accepted and decoded.name == name
    e2e = {"E2E_CRC", "E2E_Counter"} if codec.is_protected(name) else set()
    assert set(decoded.signals) == set(values) | e2e
    for sig, sent in values.items():
        got = decoded.signals[sig]
        if is_integer_signal(name, sig):
            assert type(got) is int and got == sent, sig
        else:
            assert type(got) is float, sig
            assert abs(got - sent) <= scale_of(name, sig), (sig, sent, got)


def test_round_trip_at_range_edges() -> None:
    codec = fresh()
    for name, page in LAYOUTS:
        for pick in (0, 1):
            values = nominal(name, page)
            for sig in values:
                if BASE.choices(name, sig) or sig == "Page":
                    continue
                values[sig] = BASE.signal_range(name, sig)[pick]
            decoded = codec.decode(codec.encode(name, values))
            assert decoded.accepted, (name, values, decoded)
            for sig, sent in values.items():
                assert abs(float(decoded.signals[sig]) - float(sent)) <= scale_of(name, sig)


def test_enum_labels_equal_ints_and_decode_as_int() -> None:
    a, b = fresh(), fresh()
    by_label = a.encode("MotorCommand", {"Mode": "VOLTAGE", "LeftSetpoint": 1, "RightSetpoint": 2})
    by_int = b.encode("MotorCommand", {"Mode": 1, "LeftSetpoint": 1, "RightSetpoint": 2})
    assert by_label.data == by_int.data
    decoded = a.decode(by_label)
    assert type(decoded.signals["Mode"]) is int and decoded.signals["Mode"] == 1
    page = a.encode("TrackingState", {"Page": "ERRORS", "XError": 1, "YError": 2,
                                      "HeadingError": 0.5})  # fmt: skip
    assert a.decode(page).signals["Page"] == 1


def test_bool_and_numpy_values_accepted() -> None:
    codec = fresh()
    msg = codec.encode("DriveCommand", {"RunRequest": True, "StopRequest": False,
                                        "TrajectorySelect": 2})  # fmt: skip
    signals = codec.decode(msg).signals
    assert {k: signals[k] for k in ("RunRequest", "StopRequest", "TrajectorySelect")} == {
        "RunRequest": 1,
        "StopRequest": 0,
        "TrajectorySelect": 2,
    }
    # Laws compute with numpy; its float32/int64 scalars are not float/int subclasses.
    msg = codec.encode("ImuYawRate", {"YawRate": np.float32(0.25)})  # type: ignore[dict-item]
    assert codec.decode(msg).signals["YawRate"] == pytest.approx(0.25)
    counts = {"LeftCount": np.int64(7), "RightCount": np.uint32(9)}
    msg = codec.encode("WheelEncoders", counts)  # type: ignore[arg-type]
    signals = codec.decode(msg).signals
    assert (signals["LeftCount"], signals["RightCount"]) == (7, 9)


# --------------------------------------------------------------------------- strict encoding
def _scaled_signals() -> list[tuple[str, int | None, str]]:
    return [
        (n, p, s)
        for n, p in LAYOUTS
        for s in layout_signals(n, p)
        if not BASE.choices(n, s) and s != "Page"
    ]


@pytest.mark.parametrize(("name", "page", "signal"), _scaled_signals())
def test_non_finite_and_out_of_range_rejected(name: str, page: int | None, signal: str) -> None:
    codec = fresh()
    lo, hi = codec.signal_range(name, signal)
    lsb = scale_of(name, signal)
    for bad in (math.nan, math.inf, -math.inf, hi + 2 * lsb, lo - 2 * lsb, hi + 1e6):
        values = nominal(name, page)
        values[signal] = bad
        with pytest.raises(EncodeError):
            codec.encode(name, values)


# Signals the DBC gives a GenSigStartValue: a sender may leave them out.
OPTIONAL_SIGNALS = {("DriveCommand", "ControllerSelect")}


def test_signal_with_start_value_may_be_left_out() -> None:
    codec = fresh()
    values = nominal("DriveCommand", None)
    del values["ControllerSelect"]
    db: Any = BASE.database
    left_out = db.decode_message(
        "DriveCommand", codec.encode("DriveCommand", values).data, decode_choices=False
    )
    given = db.decode_message(
        "DriveCommand",
        codec.encode("DriveCommand", {**values, "ControllerSelect": 3}).data,
        decode_choices=False,
    )
    assert int(left_out["ControllerSelect"]) == 0  # KEEP
    assert int(given["ControllerSelect"]) == 3


@pytest.mark.parametrize(("name", "page"), LAYOUTS)
def test_missing_and_unknown_signals_rejected(name: str, page: int | None) -> None:
    codec = fresh()
    for sig in layout_signals(name, page):
        values = nominal(name, page)
        del values[sig]
        if (name, sig) in OPTIONAL_SIGNALS:
            continue  # DBC start value: test_signal_with_start_value_may_be_left_out
        with pytest.raises(EncodeError):
            codec.encode(name, values)
    with pytest.raises(EncodeError, match="no signal"):
        codec.encode(name, {**nominal(name, page), "Bogus": 1})
    if codec.is_protected(name):
        for e2e in ("E2E_CRC", "E2E_Counter"):
            with pytest.raises(EncodeError, match="set by the codec"):
                codec.encode(name, {**nominal(name, page), e2e: 0})


def test_other_encode_errors() -> None:
    codec = fresh()
    with pytest.raises(EncodeError, match="unknown message"):
        codec.encode("NoSuchMessage", {})
    ok = {"Mode": 0, "LeftSetpoint": 0, "RightSetpoint": 0}
    bad_values: list[dict[str, Any]] = [
        {**ok, "Mode": "TURBO"},  # unknown label
        {**ok, "Mode": 3},  # in the 4-bit range, not in the value table
        {**ok, "Mode": 1.5},  # non-integral enum
        {**ok, "LeftSetpoint": "FAST"},  # label on a non-enum signal
        {**ok, "LeftSetpoint": None},  # not a number
        {**ok, "LeftSetpoint": [1.0]},
    ]
    for values in bad_values:
        with pytest.raises(EncodeError):
            codec.encode("MotorCommand", values)
    with pytest.raises(EncodeError):  # hypothesis value 7 is not defined
        codec.encode("FaultDiagnosis", {"Hypothesis": 7, "Probability": 0.5,
                                        "RadiusLeft": 0.3, "RadiusRight": 0.3})  # fmt: skip
    with pytest.raises(EncodeError):  # counts are integers
        codec.encode("WheelEncoders", {"LeftCount": 1.5, "RightCount": 0})
    with pytest.raises(EncodeError):  # uint24: the sender wraps, the codec does not
        codec.encode("WheelEncoders", {"LeftCount": 2**24, "RightCount": 0})
    with pytest.raises(EncodeError):  # page signals of the other page
        codec.encode("TrackingState", {"Page": 0, "XError": 0, "YError": 0, "HeadingError": 0})
    with pytest.raises(EncodeError):
        codec.encode("TrackingState", {"Page": 0, "PoseX": 0, "PoseY": 0, "Heading": 0,
                                       "XError": 0})  # fmt: skip
    with pytest.raises(EncodeError):  # undefined page
        codec.encode("TrackingState", {"Page": 2, "PoseX": 0, "PoseY": 0, "Heading": 0})
    with pytest.raises(EncodeError, match="not E2E-protected"):
        codec.encode("SimTruth", {"TruthX": 0, "TruthY": 0, "TruthHeading": 0}, counter=1)
    for counter in (-1, 16):
        with pytest.raises(EncodeError):
            codec.encode("MotorCommand", ok, counter=counter)
    assert issubclass(EncodeError, ValueError)


def test_failed_encode_does_not_advance_the_counter() -> None:
    codec = fresh()
    ok = {"Mode": 0, "LeftSetpoint": 0, "RightSetpoint": 0}
    first = codec.encode("MotorCommand", ok)
    with pytest.raises(EncodeError):
        codec.encode("MotorCommand", {**ok, "LeftSetpoint": math.nan})
    second = codec.encode("MotorCommand", ok)
    assert (second.data[1] & 0xF) == ((first.data[1] & 0xF) + 1) % 16


# --------------------------------------------------------------------------- E2E via codec
def test_sender_counter_per_message_and_forced_counter() -> None:
    codec = fresh()
    ok = {"Mode": 0, "LeftSetpoint": 0, "RightSetpoint": 0}
    counters = [codec.encode("MotorCommand", ok).data[1] & 0xF for _ in range(18)]
    assert counters == [i % 16 for i in range(18)]
    yaw = codec.encode("ImuYawRate", {"YawRate": 0}).data[1] & 0xF
    assert yaw == 0  # independent sequence per message
    forced = codec.encode("MotorCommand", ok, counter=9)
    assert forced.data[1] & 0xF == 9
    assert codec.encode("MotorCommand", ok).data[1] & 0xF == 18 % 16


def test_receiver_classes_through_decode() -> None:
    tx, rx = fresh(), fresh()
    ok = {"Mode": 1, "LeftSetpoint": 0.5, "RightSetpoint": 0.5}

    def send(counter: int) -> FrameClass:
        return rx.decode(tx.encode("MotorCommand", ok, counter=counter)).frame_class

    corrupted = tx.encode("MotorCommand", ok, counter=4)
    corrupted.data[5] ^= 0x10
    assert [
        send(0),
        send(1),
        send(1),
        send(3),
        send(7),
        send(8),
        rx.decode(corrupted).frame_class,
        rx.check_no_data("MotorCommand"),
    ] == [
        FrameClass.OK,
        FrameClass.OK,
        FrameClass.REPEATED,
        FrameClass.OK_SOME_LOST,
        FrameClass.WRONG_SEQUENCE,
        FrameClass.OK,
        FrameClass.WRONG_CRC,
        FrameClass.NO_NEW_DATA,
    ]
    c = rx.counters
    assert c[("MotorCommand", FrameClass.OK)] == 3
    assert c[("MotorCommand", FrameClass.REPEATED)] == 1
    assert c[("MotorCommand", FrameClass.OK_SOME_LOST)] == 1
    assert c[("MotorCommand", FrameClass.WRONG_SEQUENCE)] == 1
    assert c[("MotorCommand", FrameClass.WRONG_CRC)] == 1
    assert c[("MotorCommand", FrameClass.NO_NEW_DATA)] == 1
    assert rx.e2e_error_count() == 3
    rx.reset_receivers(["MotorCommand"])
    assert send(12) is FrameClass.OK  # first frame after a reset


def test_decode_accepts_only_ok_classes_and_fills_counter() -> None:
    tx, rx = fresh(), fresh()
    msg = tx.encode("WheelEncoders", {"LeftCount": 5, "RightCount": 7}, counter=3)
    first = rx.decode(msg)
    assert first.accepted and first.counter == 3
    assert first.signals == {
        "E2E_CRC": msg.data[0],
        "E2E_Counter": 3,
        "LeftCount": 5,
        "RightCount": 7,
    }
    again = rx.decode(msg)
    assert not again.accepted and again.signals == {} and again.counter is None
    assert {FrameClass.OK, FrameClass.OK_SOME_LOST} == ACCEPTED_CLASSES


def test_replayed_log_after_silence_is_not_fresh() -> None:
    tx, rx = fresh(), fresh()
    ok = {"LeftCount": 1, "RightCount": 1}
    log = [tx.encode("WheelEncoders", ok) for _ in range(4)]
    for m in log:
        assert rx.decode(m).accepted
    # The same four frames again, straight after: only the first is out of sequence.
    assert [rx.decode(m).frame_class for m in log] == [
        FrameClass.WRONG_SEQUENCE,  # counter 0 after 3
        FrameClass.OK,  # re-synced (the node's re-arm latch must still hold the chair)
        FrameClass.OK,
        FrameClass.OK,
    ]


# --------------------------------------------------------------------------- bad frames
def test_error_remote_unknown_and_wrong_length_are_classified() -> None:
    codec = fresh()
    motor = codec.frame_id("MotorCommand")
    track = codec.frame_id("TrackingState")
    cases: list[tuple[can.Message, str | None, FrameClass]] = [
        (can.Message(is_error_frame=True, arbitration_id=motor, is_extended_id=False),
         None, FrameClass.ERROR_FRAME),
        (std(motor, None, is_remote_frame=True, dlc=8), "MotorCommand", FrameClass.REMOTE_FRAME),
        (std(0x123, bytes(8)), None, FrameClass.UNKNOWN_ID),
        (can.Message(arbitration_id=motor, data=bytes(8), is_extended_id=True),
         None, FrameClass.UNKNOWN_ID),  # same number, 29-bit: a different frame
        (std(track, bytes([0, 1, 2])), "TrackingState", FrameClass.WRONG_LENGTH),
        (std(track, b""), "TrackingState", FrameClass.WRONG_LENGTH),
        (can.Message(arbitration_id=track, data=bytes(12), is_extended_id=False, is_fd=True),
         "TrackingState", FrameClass.WRONG_LENGTH),
        (std(track, bytes([7]) + bytes(7)), "TrackingState", FrameClass.DECODE_ERROR),
        (std(motor, bytes(8)), "MotorCommand", FrameClass.WRONG_CRC),
    ]  # fmt: skip
    for length in range(8):
        cases.append((std(motor, bytes(length)), "MotorCommand", FrameClass.WRONG_LENGTH))
    for msg, name, frame_class in cases:
        decoded = codec.decode(msg)
        assert (decoded.name, decoded.frame_class, decoded.accepted) == (name, frame_class, False)
        assert decoded.signals == {}
    assert codec.counters[(UNKNOWN_NAME, FrameClass.UNKNOWN_ID)] == 2
    assert codec.counters[(UNKNOWN_NAME, FrameClass.ERROR_FRAME)] == 1
    assert codec.counters[("MotorCommand", FrameClass.WRONG_LENGTH)] == 8
    # remote + 8 wrong lengths + CRC on MotorCommand; TrackingState is not protected
    assert codec.e2e_error_count() == 10


def test_out_of_range_and_undefined_enum_values_rejected_on_decode() -> None:
    codec = fresh()
    yaw_id, diag_id = codec.frame_id("ImuYawRate"), codec.frame_id("FaultDiagnosis")
    # Unprotected FaultDiagnosis with Hypothesis 7 (no label) and with Probability > 1.
    assert codec.decode(std(diag_id, bytes([7]) + bytes(7))).frame_class is FrameClass.DECODE_ERROR
    over = (10001).to_bytes(2, "little")
    assert codec.decode(std(diag_id, bytes([0]) + over + bytes(5))).frame_class is (
        FrameClass.DECODE_ERROR
    )
    # A protected frame with a good CRC but YawRate raw 32767 (3.2767 rad/s > 3.2).
    tx = fresh()
    msg = tx.encode("ImuYawRate", {"YawRate": 0.0})
    msg.data[2:4] = (32767).to_bytes(2, "little")
    protect(msg.data, data_id_list("ImuYawRate"), 0)
    assert msg.arbitration_id == yaw_id
    assert codec.decode(msg).frame_class is FrameClass.DECODE_ERROR


def test_non_finite_float_signal_classified(tmp_path: Path) -> None:
    # No signal of the real DBC is IEEE float; add one to a copy to exercise the check.
    extra = (
        'BO_ 1795 FloatProbe: 8 TESTER\n SG_ Value : 0|32@1- (1,0) [-1E+030|1E+030] "" PLANT\n\n'
    )
    text = DBC_TEXT.replace("\nCM_ ", "\n" + extra + "CM_ ", 1)
    text += 'BA_ "GenMsgSendType" BO_ 1795 1;\nSIG_VALTYPE_ 1795 Value : 1;\n'
    path = tmp_path / "float.dbc"
    path.write_text(text, encoding="utf-8")
    codec = WheelchairCodec.from_dbc(path)
    nan = std(1795, bytes.fromhex("0000C07F") + bytes(4))
    inf = std(1795, bytes.fromhex("0000807F") + bytes(4))
    one = std(1795, bytes.fromhex("0000803F") + bytes(4))
    assert codec.decode(nan).frame_class is FrameClass.NOT_FINITE
    assert codec.decode(inf).frame_class is FrameClass.NOT_FINITE
    assert codec.decode(one).signals == {"Value": 1.0}
    with pytest.raises(EncodeError):
        codec.encode("FloatProbe", {"Value": math.inf})


@st.composite
def any_frame(draw: st.DrawFn) -> can.Message:
    known = st.sampled_from([BASE.frame_id(n) for n in BASE.message_names()])
    frame_id = draw(st.one_of(known, st.integers(0, 0x1FFFFFFF)))
    extended = draw(st.booleans())
    return can.Message(
        arbitration_id=frame_id if extended else frame_id & 0x7FF,
        is_extended_id=extended,
        data=draw(st.binary(min_size=0, max_size=64)),
        is_remote_frame=draw(st.booleans()),
        is_error_frame=draw(st.booleans()),
        is_fd=draw(st.booleans()),
        check=False,
    )


@settings(max_examples=300, deadline=None)
@given(msg=any_frame())
def test_decode_never_raises(msg: can.Message) -> None:
    decoded = BASE.decode(msg)
    assert isinstance(decoded.frame_class, FrameClass)
    assert decoded.accepted == (decoded.frame_class in ACCEPTED_CLASSES)


def test_decode_survives_a_broken_message_object() -> None:
    class Broken:
        @property
        def is_error_frame(self) -> bool:
            raise RuntimeError("driver bug")

    decoded = BASE.decode(Broken())  # type: ignore[arg-type]
    assert decoded.frame_class is FrameClass.DECODE_ERROR and not decoded.accepted


# --------------------------------------------------------------------------- flips and noise
def _flip(data: bytearray, bits: tuple[int, ...]) -> bytearray:
    out = bytearray(data)
    for bit in bits:
        out[bit // 8] ^= 1 << (bit % 8)
    return out


@pytest.mark.parametrize("name", sorted(PROTECTED_MESSAGES))
def test_bit_flips_of_a_protected_frame_rejected(name: str) -> None:
    """Through the codec: the genuine frame (counter 2) right after its predecessor, then each
    flipped copy. All 1- and 2-bit flips; every 3-bit flip for MotorCommand (the frame that
    moves the chair), a 4000-sample of them for the others (test_e2e.py covers all counters
    and all 3-bit flips at the E2E layer)."""
    tx, rx = fresh(), fresh()
    page = 0 if name == "TrackingState" else None
    previous = tx.encode(name, nominal(name, page), counter=1)
    genuine = tx.encode(name, nominal(name, page), counter=2)
    flips: list[tuple[int, ...]] = [(b,) for b in range(64)]
    flips += list(combinations(range(64), 2))
    triples = list(combinations(range(64), 3))
    flips += triples if name == "MotorCommand" else random.Random(1).sample(triples, 4000)
    accepted = []
    for bits in flips:
        rx.reset_receivers([name])
        assert rx.decode(previous).accepted
        flipped = std(genuine.arbitration_id, bytes(_flip(genuine.data, bits)))
        if rx.decode(flipped).accepted:
            accepted.append(bits)
    assert accepted == []
    rx.reset_receivers([name])
    assert rx.decode(previous).accepted and rx.decode(genuine).accepted


# Fraction of random payloads whose signals all decode in range (no E2E bits).
def _valid_fraction(name: str) -> float:
    dbc = BASE.database.get_message_by_name(name)
    fraction = 1.0
    for sig in dbc.signals:
        if sig.name in ("E2E_CRC", "E2E_Counter"):
            continue
        choices = BASE.choices(name, sig.name)
        n_raw = 2**sig.length
        if choices:
            valid = len(choices)
        else:
            lo, hi = BASE.signal_range(name, sig.name)
            scale = abs(float(sig.conversion.scale))
            valid = round((hi - lo) / scale) + 1
        fraction *= min(valid, n_raw) / n_raw
    return fraction


RANDOM_FRAMES_PER_ID = 20_000


def _random_frames(
    codec: WheelchairCodec, name: str, rng: random.Random, count: int
) -> tuple[int, int, float]:
    """Send ``count`` random payloads; return (CRC passes, accepted, expected accepted)."""
    frame_id = codec.frame_id(name)
    crc_pass = accepted = 0
    for _ in range(count):
        decoded = codec.decode(std(frame_id, rng.randbytes(8)))
        if decoded.frame_class is not FrameClass.WRONG_CRC:
            crc_pass += 1
        accepted += decoded.accepted
    # First CRC-valid frame is accepted as "first frame" (no counter reference yet), every
    # later one has a uniformly random counter delta: P(delta in 1..MaxDelta=2) = 2/16.
    expected = (min(crc_pass, 1) + max(crc_pass - 1, 0) * 2 / 16) * _valid_fraction(name)
    return crc_pass, accepted, expected


def test_random_payloads_on_protected_ids_accepted_only_at_crc8_times_counter_rate() -> None:
    rng = random.Random(20240611)
    codec = fresh()
    total = crc_total = accepted_total = 0
    expected_total = 0.0
    for name in sorted(PROTECTED_MESSAGES):
        crc_pass, accepted, expected = _random_frames(codec, name, rng, RANDOM_FRAMES_PER_ID)
        # CRC8: 1/256 of random payloads pass; binomial sd = sqrt(n p (1-p)) ~ 8.8 here.
        n, p = RANDOM_FRAMES_PER_ID, 1 / 256
        assert abs(crc_pass - n * p) < 5 * math.sqrt(n * p * (1 - p)), (name, crc_pass)
        total += RANDOM_FRAMES_PER_ID
        crc_total += crc_pass
        accepted_total += accepted
        expected_total += expected
    # Accepted count ~ Poisson(expected_total ~ 7): allow 5 sd plus one for the slack.
    assert abs(accepted_total - expected_total) <= 5 * math.sqrt(expected_total) + 1, (
        accepted_total,
        expected_total,
    )
    assert accepted_total / total < 1e-3  # far below CRC8 alone (1/256 = 3.9e-3)
    assert codec.e2e_error_count() == total - accepted_total


# --------------------------------------------------------------------------- lookups
def test_lookups() -> None:
    codec = BASE
    assert codec.message_names()[0] == "DriveCommand"
    assert len(codec.message_names()) == 11
    assert codec.frame_id("MotorCommand") == 0x020
    assert codec.cycle_time_s("MotorCommand") == pytest.approx(0.010)
    assert codec.cycle_time_s("DriveCommand") == pytest.approx(0.020)
    assert codec.cycle_time_s("TrackingState") == pytest.approx(0.050)
    assert codec.is_cyclic("PlantStatus") and not codec.is_cyclic("FaultInject")
    with pytest.raises(ValueError, match="event"):
        codec.cycle_time_s("FaultInject")
    assert {n for n in codec.message_names() if codec.is_protected(n)} == PROTECTED_MESSAGES
    assert codec.signal_names("WheelEncoders") == ("LeftCount", "RightCount")
    assert codec.choices("MotorCommand", "Mode") == {0: "BRAKE", 1: "VOLTAGE", 2: "WHEEL_VELOCITY"}
    assert codec.choices("MotorCommand", "LeftSetpoint") == {}
    for lookup in (codec.frame_id, codec.is_protected, codec.cycle_time_s):
        with pytest.raises(UnknownMessageError):
            lookup("Nope")
    with pytest.raises(KeyError):  # UnknownMessageError is a KeyError
        codec.frame_id("Nope")
    with pytest.raises(UnknownMessageError):
        codec.signal_range("MotorCommand", "Nope")


def test_receive_filters_on_a_virtual_bus() -> None:
    codec = fresh()
    filters = codec.receive_filters(["WheelEncoders", "ImuYawRate"])
    assert filters == [
        {"can_id": 0x030, "can_mask": 0x7FF, "extended": False},
        {"can_id": 0x031, "can_mask": 0x7FF, "extended": False},
    ]
    channel = f"afc-test-filters-{random.getrandbits(32)}"
    with can.Bus(interface="virtual", channel=channel, can_filters=filters) as rx_bus, \
            can.Bus(interface="virtual", channel=channel) as tx_bus:  # fmt: skip
        tx_bus.send(codec.encode("MotorCommand", nominal("MotorCommand")))
        tx_bus.send(can.Message(arbitration_id=0x030, data=bytes(8), is_extended_id=True))
        tx_bus.send(codec.encode("WheelEncoders", nominal("WheelEncoders")))
        tx_bus.send(codec.encode("ImuYawRate", nominal("ImuYawRate")))
        got = []
        while (msg := rx_bus.recv(timeout=0.2)) is not None:
            got.append((msg.arbitration_id, msg.is_extended_id))
    assert got == [(0x030, False), (0x031, False)]


# --------------------------------------------------------------------------- DBC loading
def test_default_dbc_is_found_in_a_checkout() -> None:
    codec = WheelchairCodec.from_dbc()
    assert Path(codec.source) == DBC_PATH
    assert codec_module.default_dbc_location() == str(DBC_PATH)


def test_packaged_dbc_takes_precedence(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    data = tmp_path / "data"
    data.mkdir()
    (data / "afc_wheelchair.dbc").write_text(DBC_TEXT, encoding="utf-8")
    monkeypatch.setattr("importlib.resources.files", lambda _pkg: tmp_path)
    codec = WheelchairCodec.from_dbc()
    assert codec.source == str(data / "afc_wheelchair.dbc")


def _broken(tmp_path: Path, text: str) -> str:
    path = tmp_path / "broken.dbc"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(DbcError) as info:
        WheelchairCodec.from_dbc(path)
    message = str(info.value)
    assert message.startswith(str(path)), message
    assert info.value.path == str(path)
    return message


@pytest.mark.parametrize(("signal", "message"), [("DriverState", "PlantStatus"),
                                                  ("StopRequest", "DriveCommand")])  # fmt: skip
def test_a_dbc_without_a_signal_the_nodes_read_is_refused(
    tmp_path: Path, signal: str, message: str
) -> None:
    """Read through ``.get(name, 0)``, a missing DriverState would say "driver OK" and a
    missing StopRequest "no stop" for ever (found by review): such a file is refused."""
    text = "\n".join(line for line in DBC_TEXT.splitlines() if signal not in line)
    WheelchairCodec.from_dbc()  # the packaged file is the contract
    assert f"missing signals: {message}.{signal}" in _broken(tmp_path, text)


def test_dbc_errors_name_the_file_and_problem(tmp_path: Path) -> None:
    missing = tmp_path / "absent.dbc"
    with pytest.raises(DbcError, match=r"absent\.dbc: file not found"):
        WheelchairCodec.from_dbc(missing)
    assert "not a valid DBC" in _broken(tmp_path, "this is not a dbc\nBO_ x y z\n")
    no_inject = DBC_TEXT.replace("BO_ 1808 FaultInject: 8 TESTER", "BO_ 1808 FaultPoke: 8 TESTER")
    assert "missing messages: FaultInject" in _broken(tmp_path, no_inject)
    unprotected = "\n".join(
        line for line in DBC_TEXT.splitlines() if not line.startswith('BA_ "E2EDataIDList" BO_ 32')
    )
    assert "no E2EDataIDList on: MotorCommand" in _broken(tmp_path, unprotected)
    short = DBC_TEXT.replace('BO_ 32 "178288E2', 'BO_ 32 "78288E2')
    assert "32 hex digits" in _broken(tmp_path, short)
    twin = DBC_TEXT.replace("178288E2ACE1BDF35A872580B853BFDA", "3C6C5BAB2FB3C0AC6E08BF8317BBDA25")
    assert "share an E2EDataIDList" in _broken(tmp_path, twin)
    no_cycle = DBC_TEXT.replace('BA_ "GenMsgCycleTime" BO_ 32 10;', "")
    assert "MotorCommand has no GenMsgCycleTime" in _broken(tmp_path, no_cycle)
    moved_crc = DBC_TEXT.replace(
        ' SG_ E2E_Counter : 8|4@1+ (1,0) [0|15] "" PLANT\n SG_ Mode',
        ' SG_ E2E_Counter : 12|4@1+ (1,0) [0|15] "" PLANT\n SG_ Mode',
    )
    assert "E2E_Counter must be unsigned Intel 8|4" in _broken(tmp_path, moved_crc)
    extended = DBC_TEXT.replace("BO_ 1792 SimTruth", "BO_ 2147485440 SimTruth")
    assert "11-bit" in _broken(tmp_path, extended)


def test_foreign_ids_are_the_other_messages() -> None:
    codec = WheelchairCodec.from_dbc()
    consumed = ("WheelEncoders", "ImuYawRate", "DriveCommand", "PlantStatus")
    foreign = codec.foreign_ids(consumed)
    assert {codec.frame_id(n) for n in consumed}.isdisjoint(foreign)
    assert foreign | {codec.frame_id(n) for n in consumed} == {
        codec.frame_id(n) for n in codec.message_names()
    }
