"""The codec's compiled bit packing against cantools' own encode/decode, bit for bit."""

from __future__ import annotations

import math
import random
from typing import Any

import cantools
import pytest

from afc_embedded.protocol.codec import WheelchairCodec, default_dbc_location
from afc_embedded.protocol.packer import FastPacker

DB = cantools.database.load_file(default_dbc_location())
assert isinstance(DB, cantools.database.can.Database)
PACKED = [m for m in DB.messages if FastPacker.build(m) is not None]


def test_every_cyclic_message_of_the_tick_is_packed() -> None:
    names = {m.name for m in PACKED}
    # The frames of every control tick, and the other plain messages.
    assert {"MotorCommand", "WheelEncoders", "ImuYawRate", "DriveCommand",
            "ReferenceState", "PlantStatus", "ControllerStatus"} <= names  # fmt: skip
    # Multiplexed: cantools' general path.
    assert "TrackingState" not in names


def _random_values(msg: cantools.database.can.Message, rng: random.Random) -> dict[str, float]:
    out: dict[str, float] = {}
    for s in msg.signals:
        conv = s.conversion
        if conv.choices:
            out[s.name] = rng.choice(sorted(int(k) for k in conv.choices))
            continue
        assert s.minimum is not None and s.maximum is not None
        lo, hi = float(s.minimum), float(s.maximum)
        pick = rng.random()
        v = lo if pick < 0.1 else hi if pick < 0.2 else rng.uniform(lo, hi)
        raw = round((v - conv.offset) / conv.scale)
        out[s.name] = raw * conv.scale + conv.offset if not isinstance(conv.scale, int) else raw
        out[s.name] = min(max(out[s.name], lo), hi)
    return out


@pytest.mark.parametrize("msg", PACKED, ids=lambda m: m.name)
def test_encode_matches_cantools(msg: cantools.database.can.Message) -> None:
    packer = FastPacker.build(msg)
    assert packer is not None
    rng = random.Random(msg.frame_id)
    for _ in range(300):
        values = _random_values(msg, rng)
        assert packer.encode(values) == msg.encode(values, scaling=True, padding=False)


@pytest.mark.parametrize("msg", PACKED, ids=lambda m: m.name)
def test_decode_matches_cantools_on_any_payload(msg: cantools.database.can.Message) -> None:
    packer = FastPacker.build(msg)
    assert packer is not None
    rng = random.Random(msg.frame_id + 1)
    for _ in range(300):
        data = bytes(rng.getrandbits(8) for _ in range(8))
        ours = packer.decode(data)
        theirs = msg.decode_simple(data, decode_choices=False, scaling=True)
        assert ours == theirs
        assert [type(v) for v in ours.values()] == [type(theirs[k]) for k in ours]


def test_codec_round_trip_through_the_packer() -> None:
    tx, rx = WheelchairCodec.from_dbc(), WheelchairCodec.from_dbc()
    m = tx.encode("ImuYawRate", {"YawRate": -1.2345})
    d = rx.decode(m)
    assert d.accepted
    assert d.signals["YawRate"] == pytest.approx(-1.2345, abs=1e-4)
    m = tx.encode("WheelEncoders", {"LeftCount": (1 << 24) - 1, "RightCount": 0})
    d = rx.decode(m)
    assert (d.signals["LeftCount"], d.signals["RightCount"]) == ((1 << 24) - 1, 0)


def test_a_scale_that_can_overflow_keeps_cantools_path() -> None:
    # raw 2 x 1e308 overflows a float (cantools keeps such a scale as an integer): the codec
    # must still see the value and reject the frame, so the packer refuses such a message
    # (a custom --dbc could hold one).
    dbc = """VERSION ""
BS_:
BU_: A B
BO_ 256 Huge: 8 A
 SG_ Big : 0|16@1+ (1e308,0) [0|1e308] "" B
"""
    db = cantools.database.load_string(dbc, "dbc")
    assert isinstance(db, cantools.database.can.Database)
    assert FastPacker.build(db.get_message_by_name("Huge")) is None
    inf = cantools.database.load_string(dbc.replace("(1e308,0)", "(1.5e308,0)"), "dbc")
    assert isinstance(inf, cantools.database.can.Database)
    assert FastPacker.build(inf.get_message_by_name("Huge")) is None
    sane = cantools.database.load_string(dbc.replace("1e308", "0.5"), "dbc")
    assert isinstance(sane, cantools.database.can.Database)
    assert FastPacker.build(sane.get_message_by_name("Huge")) is not None


# ------------------------------------------------ the compiled forms (one function a message)
def _codec_pair() -> tuple[WheelchairCodec, WheelchairCodec]:
    """Two codecs with the same sender counters; the second without the compiled encoder."""
    fast, slow = WheelchairCodec.from_dbc(), WheelchairCodec.from_dbc()
    for spec in slow._by_name.values():
        spec.fast_encode = None
    return fast, slow


def _caller_values(codec: WheelchairCodec, name: str, rng: random.Random) -> dict[str, Any]:
    msg = DB.get_message_by_name(name)  # type: ignore[union-attr]
    values = _random_values(msg, rng)
    return {k: values[k] for k in codec.signal_names(name)}


def _outcome(codec: WheelchairCodec, name: str, values: dict[str, Any]) -> object:
    try:
        return bytes(codec.encode(name, values).data)
    except ValueError as e:
        return (type(e), str(e))


PLAIN = [m.name for m in PACKED]


@pytest.mark.parametrize("name", PLAIN)
def test_the_compiled_encoder_gives_the_general_path_s_bytes(name: str) -> None:
    fast, slow = _codec_pair()
    assert fast._by_name[name].fast_encode is not None  # every plain message has one
    rng = random.Random(len(name))
    for _ in range(300):
        values = _caller_values(fast, name, rng)
        assert _outcome(fast, name, values) == _outcome(slow, name, values)


@pytest.mark.parametrize("name", PLAIN)
def test_the_compiled_encoder_leaves_every_odd_input_to_the_general_path(name: str) -> None:
    """Whatever the compiled form does not take as it is (a missing, extra or E2E signal, a
    bool, a label, NaN, out of range, a float for an integer signal, an int outside the
    value table), the codec answers exactly as without it: the same bytes or the same
    error."""
    import numpy as np

    fast, slow = _codec_pair()
    spec = fast._by_name[name]
    assert spec.fast_encode is not None
    rng = random.Random(7 + len(name))
    base = _caller_values(fast, name, rng)
    first = next(iter(base))
    cases: list[dict[str, Any]] = [
        {k: v for k, v in base.items() if k != first},
        {**base, "NoSuchSignal": 0},
    ]
    if spec.protected:
        cases.append({**base, "E2E_CRC": 0})
    for key, value in base.items():
        sig = spec.signals[key]
        odd: list[object] = [True, math.nan, math.inf, sig.maximum + 1.0, sig.minimum - 1.0,
                             np.float64(value), float(value), int(value), "label"]  # fmt: skip
        if sig.choices:
            odd += [max(sig.choices) + 1, next(iter(sig.choices.values()))]
            gaps = [
                v for v in range(int(sig.minimum), int(sig.maximum) + 1) if v not in sig.choices
            ]
            odd += gaps[:1]  # in range, not in the table
        cases += [{**base, key: v} for v in odd]
    for values in cases:
        assert _outcome(fast, name, values) == _outcome(slow, name, values), values
    # a forced counter (replay tests) takes the general path and the same bytes
    if spec.protected:
        a = fast.encode(name, base, counter=5)
        b = slow.encode(name, base, counter=5)
        assert bytes(a.data) == bytes(b.data)


@pytest.mark.parametrize("msg", PACKED, ids=lambda m: m.name)
def test_the_compiled_decoder_is_the_checked_loop(msg: cantools.database.can.Message) -> None:
    spec = WheelchairCodec.from_dbc()._by_name[msg.name]
    assert spec.packer is not None and spec.fast_decode is not None
    rng = random.Random(msg.frame_id + 2)
    rejected = 0
    for _ in range(2000):
        data = bytes(rng.getrandbits(8) for _ in range(8))
        ours, loop = spec.fast_decode(data), spec.packer.decode_checked(data)
        assert ours == loop
        if loop is None:
            rejected += 1
        else:
            assert ours is not None
            assert [type(v) for v in ours.values()] == [type(loop[k]) for k in loop]
            assert list(ours) == list(loop)
    if any(s.choices or s.maximum != _full(s) for s in msg.signals):
        assert rejected > 0  # the random payloads did reach the checks


def _full(s: cantools.database.can.Signal) -> float:
    """The largest physical value the signal's bits hold (unsigned, no table)."""
    return float(s.conversion.raw_to_scaled((1 << s.length) - 1, False))  # type: ignore[arg-type]
