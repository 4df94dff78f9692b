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

import math
from collections.abc import Callable, Mapping
from typing import Any

from cantools.database.can import Message as DbcMessage
from cantools.database.conversion import (
    IdentityConversion,
    LinearConversion,
    NamedSignalConversion,
)

PAYLOAD_BYTES = 8

# How the encoder may take a caller's value as it is (the codec's rules; anything else
# goes through the codec's general, checking path): a float signal takes a float or an int,
# an integer signal an int, an enum signal an int of its value table.
ACCEPT_FLOAT, ACCEPT_INT, ACCEPT_ENUM = "float", "int", "enum"
EncodeRule = tuple[str, frozenset[int] | None, float, float]  # (accept, values, lo, hi)
FastEncoder = Callable[[Mapping[str, Any]], bytes | None]
FastDecoder = Callable[[bytes | bytearray], dict[str, int | float] | None]


# Per signal, what a decoded value may be: (integer, allowed values or None, lowest, highest).
Limits = tuple[bool, frozenset[int] | None, float, float]

# How a field's raw integer and its physical value relate (cantools' conversion classes).
_IDENTITY, _LINEAR, _OTHER = 0, 1, 2


def _kind(conv: Any) -> tuple[int, Any]:
    """The conversion that does the work (a choices wrapper delegates) and its kind.

    The formulas inlined for the first two kinds are cantools' own (``IdentityConversion``:
    the raw value, rounded to encode; ``LinearConversion``: ``raw * scale + offset`` and
    ``round((value - offset) / scale)``); every other class keeps its method calls.
    ``tests/unit/test_packer.py`` holds them to cantools, bit for bit.
    """
    inner = getattr(conv, "_conversion", None) if type(conv) is NamedSignalConversion else None
    target = inner if inner is not None else conv
    if type(target) is IdentityConversion and not target.is_float:
        return _IDENTITY, target
    if type(target) is LinearConversion and not target.is_float:
        return _LINEAR, target
    return _OTHER, conv


class FastPacker:
    """``encode(raw-able values) -> bytes`` and ``decode(payload) -> dict`` for one message."""

    __slots__ = ("_checked", "_fields", "names")

    def __init__(self, fields: list[tuple[str, int, int, int, Any]]) -> None:
        # (name, start bit, mask, sign bit (0: unsigned), kind, scale, offset, conversion)
        rows = []
        for name, start, mask, sign, conv in fields:
            kind, target = _kind(conv)
            scale = getattr(target, "scale", 1)
            offset = getattr(target, "offset", 0)
            rows.append((name, start, mask, sign, kind, scale, offset, conv))
        self._fields = tuple(rows)
        self.names = frozenset(f[0] for f in fields)
        self._checked: tuple[tuple[Any, ...], ...] | None = None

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
            for raw in (lo_raw, hi_raw):
                # A scale so large that a raw value overflows: cantools' path and the
                # codec's NOT_FINITE / DECODE_ERROR handling stay.
                try:
                    if not math.isfinite(float(conv.raw_to_scaled(raw, False))):  # type: ignore[arg-type]
                        return None
                except OverflowError:
                    return None
            sign = 1 << (s.length - 1) if s.is_signed else 0
            fields.append((s.name, s.start, mask, sign, conv))
        return cls(fields)

    def encode(self, values: dict[str, int | float]) -> bytes:
        """``values`` holds every signal of the message, already validated for range."""
        word = 0
        for name, start, mask, _sign, kind, scale, offset, conv in self._fields:
            value = values[name]
            if kind == _IDENTITY:
                raw = round(value)
            elif kind == _LINEAR:
                raw = round((value - offset) / scale)
            else:
                raw = int(conv.numeric_scaled_to_raw(value))
            word |= (raw & mask) << start
        return word.to_bytes(PAYLOAD_BYTES, "little")

    def decode(self, data: bytes | bytearray) -> dict[str, Any]:
        """Every signal, scaled (as cantools' ``decode_simple(..., decode_choices=False)``)."""
        word = int.from_bytes(data, "little")
        out: dict[str, Any] = {}
        for name, start, mask, sign, kind, scale, offset, conv in self._fields:
            raw = (word >> start) & mask
            if sign and raw & sign:
                raw -= mask + 1
            if kind == _IDENTITY:
                out[name] = raw
            elif kind == _LINEAR:
                out[name] = raw * scale + offset
            else:
                out[name] = conv.raw_to_scaled(raw, False)
        return out

    def set_limits(self, limits: dict[str, Limits]) -> None:
        """What :meth:`decode_checked` accepts, per signal: (integer, allowed values or None,
        lowest, highest). Given once by the codec, which owns these rules."""
        self._checked = tuple(f + limits[f[0]] for f in self._fields)

    # ------------------------------------------------------- compiled, straight-line forms
    # The same packing as encode/decode_checked, unrolled into one generated function per
    # message: no loop, no tuple unpacking, constants bound at compile time. The tick sends
    # and receives a few frames every 10 ms, and these loops were a large part of it.
    # tests/unit/test_packer.py holds the compiled forms to the loops and to cantools.

    def compile_encoder(
        self, rules: Mapping[str, EncodeRule], zero: frozenset[str]
    ) -> FastEncoder | None:
        """A function ``values -> payload`` for a caller's dict holding exactly the signals
        of ``rules``, each acceptable as it is; it returns None for anything else (a
        missing, extra or defaulted signal, another type, out of range, NaN), so that the
        caller's general path decides, with its own error. ``zero``: signals packed as 0
        (the E2E fields, written by the protection afterwards)."""
        env: dict[str, Any] = {}
        fetch, checks, packs = [], [], []
        names = [f[0] for f in self._fields]
        if set(names) != set(rules) | zero or set(rules) & zero:
            return None
        for i, (name, start, mask, _sign, kind, scale, offset, _conv) in enumerate(self._fields):
            if name in zero:
                continue
            if kind not in (_IDENTITY, _LINEAR):
                return None
            accept, allowed, lo, hi = rules[name]
            env.update(
                {f"L{i}": lo, f"H{i}": hi, f"A{i}": allowed, f"K{i}": scale, f"O{i}": offset}
            )
            fetch.append(f"        v{i} = values[{name!r}]")
            if accept == ACCEPT_FLOAT:
                bad_type = f"(type(v{i}) is not float and type(v{i}) is not int)"
            elif accept == ACCEPT_INT:
                bad_type = f"type(v{i}) is not int"
            elif accept == ACCEPT_ENUM and allowed is not None:
                bad_type = f"type(v{i}) is not int or v{i} not in A{i}"
            else:
                return None
            checks.append(f"    if {bad_type} or not L{i} <= v{i} <= H{i}:\n        return None")
            raw = f"round(v{i})" if kind == _IDENTITY else f"round((v{i} - O{i}) / K{i})"
            packs.append(f"(({raw} & {mask}) << {start})")
        src = "\n".join(
            [
                "def encode(values):",
                f"    if len(values) != {len(rules)}:",
                "        return None",
                "    try:",
                *fetch,
                "    except KeyError:",
                "        return None",
                *checks,
                f"    return ({' | '.join(packs) or '0'}).to_bytes({PAYLOAD_BYTES}, 'little')",
            ]
        )
        exec(compile(src, f"<packer encode {sorted(rules)}>", "exec"), env)
        fn: FastEncoder = env["encode"]
        return fn

    def compile_decoder(self) -> FastDecoder:
        """:meth:`decode_checked` as one straight-line function (after :meth:`set_limits`)."""
        checked = self._checked
        assert checked is not None, "set_limits first"
        env: dict[str, Any] = {"_from": int.from_bytes}
        lines = ["def decode(data):", "    w = _from(data, 'little')"]
        out = []
        for i, row in enumerate(checked):
            name, start, mask, sign, kind, scale, offset, conv, integer, allowed, lo, hi = row
            env.update({f"L{i}": lo, f"H{i}": hi, f"A{i}": allowed, f"K{i}": scale})
            env.update({f"O{i}": offset, f"C{i}": conv})
            lines.append(f"    r = (w >> {start}) & {mask}")
            if sign:
                lines.append(f"    if r & {sign}:\n        r -= {mask + 1}")
            if kind == _IDENTITY:
                value = "r"
            elif kind == _LINEAR:
                value = f"r * K{i} + O{i}"
            else:
                value = f"C{i}.raw_to_scaled(r, False)"
            lines.append(f"    v{i} = {'int' if integer else 'float'}({value})")
            if integer and allowed is not None:
                lines.append(f"    if v{i} not in A{i}:\n        return None")
            lines.append(f"    if not L{i} <= v{i} <= H{i}:\n        return None")
            out.append(f"{name!r}: v{i}")
        lines.append("    return {" + ", ".join(out) + "}")
        exec(compile("\n".join(lines), "<packer decode>", "exec"), env)
        fn: FastDecoder = env["decode"]
        return fn

    def decode_checked(self, data: bytes | bytearray) -> dict[str, int | float] | None:
        """:meth:`decode`, then each value as ``int`` (integer signals) or ``float``, or None
        if one is outside its limits: one pass over the fields, for the receive path."""
        checked = self._checked
        assert checked is not None, "set_limits first"
        word = int.from_bytes(data, "little")
        out: dict[str, int | float] = {}
        for name, start, mask, sign, kind, scale, offset, conv, integer, allowed, lo, hi in checked:
            raw = (word >> start) & mask
            if sign and raw & sign:
                raw -= mask + 1
            value: int | float
            if kind == _IDENTITY:
                value = raw
            elif kind == _LINEAR:
                value = raw * scale + offset
            else:
                value = conv.raw_to_scaled(raw, False)
            if integer:
                value = int(value)
                if allowed is not None and value not in allowed:
                    return None
            else:
                value = float(value)  # finite: build() refuses scales that overflow
            if not lo <= value <= hi:
                return None
            out[name] = value
        return out
