"""The codec's compiled bit packing against cantools' own encode/decode, bit for bit."""

from __future__ import annotations

import random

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
