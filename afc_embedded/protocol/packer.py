"""Bit packing of one DBC message's signals, compiled once from cantools' own description.

The layout (start bit, length, signedness) and the scaling (each signal's cantools
``conversion``: ``numeric_scaled_to_raw`` / ``raw_to_scaled``) come from the parsed DBC, so the
DBC stays the single source of truth; only the packing of the raw integers into the payload
is done here, with integer shifts on the little-endian payload word instead of cantools'
general bitstruct path (two pack/unpack calls per frame, built for any byte order and for
multiplexed and container messages). That is the control tick's hottest code.

Used only for messages where it is exact: every signal Intel (little-endian) and integer-raw,
not multiplexed, the payload 8 bytes long, every signal's [min, max] representable in its bits.
Every other message keeps cantools' own ``encode``/``decode_simple``. ``tests/unit/
test_packer.py`` checks it against cantools, bit for bit, on every message it accepts.
"""

from __future__ import annotations

from typing import Any

from cantools.database.can import Message as DbcMessage

PAYLOAD_BYTES = 8


class FastPacker:
    """``encode(raw-able values) -> bytes`` and ``decode(payload) -> dict`` for one message."""

    __slots__ = ("_fields", "names")

    def __init__(self, fields: list[tuple[str, int, int, int, Any]]) -> None:
        # (name, start bit, mask, sign bit (0: unsigned), conversion)
        self._fields = tuple(fields)
        self.names = frozenset(f[0] for f in fields)

    @classmethod
    def build(cls, dbc: DbcMessage) -> FastPacker | None:
        """The packer of ``dbc``, or None where cantools' general path must stay."""
        if dbc.is_multiplexed() or dbc.length != PAYLOAD_BYTES or dbc.is_container:
            return None
        fields = []
        for s in dbc.signals:
            conv = s.conversion
            if s.byte_order != "little_endian" or conv.is_float or s.multiplexer_ids:
                return None
            mask = (1 << s.length) - 1
            lo_raw, hi_raw = (-(1 << (s.length - 1)), mask >> 1) if s.is_signed else (0, mask)
            if s.minimum is None or s.maximum is None:
                return None
            for bound in (s.minimum, s.maximum):
                raw = conv.numeric_scaled_to_raw(bound)
                if not lo_raw <= raw <= hi_raw:
                    return None  # a range the bits cannot hold: cantools raises, keep it
            sign = 1 << (s.length - 1) if s.is_signed else 0
            fields.append((s.name, s.start, mask, sign, conv))
        return cls(fields)

    def encode(self, values: dict[str, int | float]) -> bytes:
        """``values`` holds every signal of the message, already validated for range."""
        word = 0
        for name, start, mask, _sign, conv in self._fields:
            word |= (int(conv.numeric_scaled_to_raw(values[name])) & mask) << start
        return word.to_bytes(PAYLOAD_BYTES, "little")

    def decode(self, data: bytes | bytearray) -> dict[str, Any]:
        """Every signal, scaled (as cantools' ``decode_simple(..., decode_choices=False)``)."""
        word = int.from_bytes(data, "little")
        out: dict[str, Any] = {}
        for name, start, mask, sign, conv in self._fields:
            raw = (word >> start) & mask
            if sign and raw & sign:
                raw -= mask + 1
            out[name] = conv.raw_to_scaled(raw, False)
        return out
