"""`WheelchairCodec`: the only code that knows frame ids, layouts and E2E protection.

Built once from the DBC (``dbc/afc_wheelchair.dbc``, packaged as
``afc_embedded/protocol/data/afc_wheelchair.dbc`` in a wheel). Encoding is strict and raises
:class:`EncodeError`; decoding never raises and classifies every frame (:class:`FrameClass`),
counting each class per message in :attr:`WheelchairCodec.counters`.
"""

from __future__ import annotations

import collections
import enum
import functools
import importlib.resources
import math
import operator
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, NamedTuple, cast

import can
import cantools
from can.typechecking import CanFilter
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage

from afc_embedded.protocol.e2e import (
    MAX_DELTA_LIMIT,
    E2EReceiver,
    E2ESender,
    E2EStatus,
    parse_data_id_list,
)
from afc_embedded.protocol.errors import DbcError, EncodeError, UnknownMessageError
from afc_embedded.protocol.packer import (
    ACCEPT_ENUM,
    ACCEPT_FLOAT,
    ACCEPT_INT,
    EncodeRule,
    FastDecoder,
    FastEncoder,
    FastPacker,
)

__all__ = [
    "ACCEPTED_CLASSES",
    "DBC_FILENAME",
    "E2E_COUNTER_SIGNAL",
    "E2E_CRC_SIGNAL",
    "EXPECTED_MESSAGES",
    "PROTECTED_MESSAGES",
    "UNKNOWN_NAME",
    "Decoded",
    "FrameClass",
    "SignalValue",
    "WheelchairCodec",
    "default_dbc_location",
]

DBC_FILENAME = "afc_wheelchair.dbc"
E2E_CRC_SIGNAL = "E2E_CRC"
E2E_COUNTER_SIGNAL = "E2E_Counter"
DATA_ID_ATTRIBUTE = "E2EDataIDList"
SEND_TYPE_ATTRIBUTE = "GenMsgSendType"
CYCLE_TIME_ATTRIBUTE = "GenMsgCycleTime"
UNKNOWN_NAME = "<unknown>"
FRAME_LENGTH = 8
STANDARD_ID_MASK = 0x7FF

#: Message names fixed by the protocol (docs/protocol.md); code refers to them.
EXPECTED_MESSAGES: frozenset[str] = frozenset(
    {
        "DriveCommand",
        "MotorCommand",
        "WheelEncoders",
        "ImuYawRate",
        "PlantStatus",
        "ControllerStatus",
        "TrackingState",
        "FaultDiagnosis",
        "ReferenceState",
        "SimTruth",
        "FaultInject",
    }
)
#: Safety-relevant messages: a DBC that drops their E2E protection is rejected, not trusted.
PROTECTED_MESSAGES: frozenset[str] = frozenset(
    {
        "DriveCommand",
        "MotorCommand",
        "WheelEncoders",
        "ImuYawRate",
        "PlantStatus",
        "ControllerStatus",
    }
)

SignalValue = float | int


class FrameClass(enum.Enum):
    """What a received frame (or a silent cycle) was."""

    # Members are singletons: identity hashing gives the same dict and set behaviour as
    # Enum's name hash, without a Python-level call on every counter update.
    __hash__ = object.__hash__

    OK = "OK"
    OK_SOME_LOST = "OK_SOME_LOST"
    REPEATED = "REPEATED"
    WRONG_SEQUENCE = "WRONG_SEQUENCE"
    WRONG_CRC = "WRONG_CRC"
    WRONG_LENGTH = "WRONG_LENGTH"
    UNKNOWN_ID = "UNKNOWN_ID"
    # Layout-valid but unusable: multiplexor or enum value not defined, value outside the
    # signal's [min, max] (a correct sender cannot produce it: its encoder is strict).
    DECODE_ERROR = "DECODE_ERROR"
    NOT_FINITE = "NOT_FINITE"
    ERROR_FRAME = "ERROR_FRAME"
    REMOTE_FRAME = "REMOTE_FRAME"
    # Not a frame: a cycle checked with no new frame (`WheelchairCodec.check_no_data`).
    NO_NEW_DATA = "NO_NEW_DATA"


ACCEPTED_CLASSES: frozenset[FrameClass] = frozenset({FrameClass.OK, FrameClass.OK_SOME_LOST})
# Rejected frames that count as E2E errors when they carry a protected id.
_E2E_ERROR_CLASSES: frozenset[FrameClass] = frozenset(
    {
        FrameClass.REPEATED,
        FrameClass.WRONG_SEQUENCE,
        FrameClass.WRONG_CRC,
        FrameClass.WRONG_LENGTH,
        FrameClass.DECODE_ERROR,
        FrameClass.NOT_FINITE,
        FrameClass.REMOTE_FRAME,
    }
)
_FROM_E2E: dict[E2EStatus, FrameClass] = {s: FrameClass[s.name] for s in E2EStatus}
# The receive path's members as module names: on Python 3.11 ``Enum.MEMBER`` goes through
# EnumType.__getattr__ (about 70 ns), a module global does not (about 7 ns).
_E2E_OK, _E2E_OK_SOME_LOST = E2EStatus.OK, E2EStatus.OK_SOME_LOST
_FRAME_OK, _FRAME_OK_SOME_LOST = FrameClass.OK, FrameClass.OK_SOME_LOST
_E2E_SIGNALS = frozenset({E2E_CRC_SIGNAL, E2E_COUNTER_SIGNAL})


class Decoded(NamedTuple):
    """One classified frame. ``signals`` is empty unless ``accepted``; it holds every signal
    of the frame (for protected messages including ``E2E_CRC`` and ``E2E_Counter``) as plain
    ``int`` (integer and enum signals) or ``float``. Immutable; a named tuple rather than a
    frozen dataclass because one is built for every received frame of every node (0.35 us
    against 0.8-1.0 us to build, on this project's machine)."""

    name: str | None
    frame_class: FrameClass
    accepted: bool
    signals: dict[str, SignalValue]
    timestamp: float = 0.0
    counter: int | None = None  # E2E alive counter of an accepted protected frame


class _Signal:
    """Precomputed facts about one signal (built once; used on every encode/decode)."""

    __slots__ = (
        "choices",
        "decode_hi",
        "decode_lo",
        "encode_hi",
        "encode_lo",
        "is_integer",
        "labels",
        "maximum",
        "minimum",
        "name",
        "pages",
        "scale",
    )

    def __init__(self, source: str, message: DbcMessage, signal: Any) -> None:
        self.name: str = signal.name
        if signal.minimum is None or signal.maximum is None:
            raise DbcError(source, f"{message.name}.{signal.name} has no [min|max] range")
        self.minimum = float(signal.minimum)
        self.maximum = float(signal.maximum)
        conversion = signal.conversion
        self.scale = abs(float(conversion.scale))
        self.is_integer: bool = (
            not conversion.is_float
            and float(conversion.scale) == 1.0
            and float(conversion.offset) == 0.0
        )
        choices = signal.choices
        self.choices: dict[int, str] | None = (
            {int(k): str(v) for k, v in choices.items()} if choices else None
        )
        self.labels: dict[str, int] | None = (
            {v: k for k, v in self.choices.items()} if self.choices else None
        )
        # cantools' own strict tolerance for encoding; half an LSB for decoded values, which
        # are exact multiples of the scale up to float rounding.
        self.encode_lo = self.minimum - self.scale * 1e-6
        self.encode_hi = self.maximum + self.scale * 1e-6
        self.decode_lo = self.minimum - self.scale * 0.5
        self.decode_hi = self.maximum + self.scale * 0.5
        ids = signal.multiplexer_ids
        self.pages: frozenset[int] | None = frozenset(ids) if ids else None


class _Message:
    """Precomputed facts and E2E state of one message."""

    __slots__ = (
        "cycle_time_s",
        "data_id_list",
        "dbc",
        "defaults",
        "fast_decode",
        "fast_encode",
        "frame_id",
        "multiplexer",
        "name",
        "packer",
        "page_signals",
        "plain_signals",
        "protected",
        "receiver",
        "sender",
        "signals",
    )

    def __init__(
        self,
        source: str,
        dbc: DbcMessage,
        *,
        max_delta_counter: int,
        sync_frames: int,
        widen_on_no_data: bool,
    ) -> None:
        self.name: str = dbc.name
        self.frame_id: int = dbc.frame_id
        self.dbc = dbc
        # Integer shifts instead of cantools' bitstruct path where exact (packer.py).
        self.packer: FastPacker | None = FastPacker.build(dbc)
        attributes = dbc.dbc.attributes if dbc.dbc is not None else {}
        self.signals: dict[str, _Signal] = {s.name: _Signal(source, dbc, s) for s in dbc.signals}
        if self.packer is not None:  # the receive path's checks, made in the unpacking pass
            self.packer.set_limits(
                {
                    n: (
                        sig.is_integer,
                        frozenset(sig.choices) if sig.choices is not None else None,
                        sig.decode_lo,
                        sig.decode_hi,
                    )
                    for n, sig in self.signals.items()
                }
            )
        self.multiplexer: str | None = next((s.name for s in dbc.signals if s.is_multiplexer), None)
        self.plain_signals: frozenset[str] = frozenset(
            n
            for n, s in self.signals.items()
            if s.pages is None and n not in (E2E_CRC_SIGNAL, E2E_COUNTER_SIGNAL)
        )
        # Signals whose DBC declares a GenSigStartValue may be left out by a sender: they
        # take that value (a signal added later, e.g. DriveCommand.ControllerSelect = KEEP,
        # does not break existing senders). Every other signal stays mandatory.
        self.defaults: dict[str, float] = {
            s.name: s.raw_initial * s.scale + s.offset
            for s in dbc.signals
            if s.raw_initial is not None and s.name in self.plain_signals
        }
        pages: dict[int, set[str]] = {}
        for sig in self.signals.values():
            for page in sig.pages or ():
                pages.setdefault(page, set()).add(sig.name)
        self.page_signals: dict[int, frozenset[str]] = {k: frozenset(v) for k, v in pages.items()}
        # The packer's compiled forms (packer.py): the good path of encode and decode.
        self.fast_decode: FastDecoder | None = None
        self.fast_encode: FastEncoder | None = None
        if self.packer is not None:
            self.fast_decode = self.packer.compile_decoder()
            rules = _encode_rules(self.signals, self.plain_signals)
            if rules is not None:
                e2e = frozenset(self.signals) - self.plain_signals
                self.fast_encode = self.packer.compile_encoder(rules, e2e)

        send_type = _enum_attribute(dbc, SEND_TYPE_ATTRIBUTE, "Cyclic")
        cycle = attributes.get(CYCLE_TIME_ATTRIBUTE)
        cycle_ms = int(cycle.value) if cycle is not None else 0
        if send_type == "Cyclic":
            if cycle_ms <= 0:
                raise DbcError(source, f"cyclic message {self.name} has no GenMsgCycleTime")
            self.cycle_time_s: float | None = cycle_ms / 1000.0
        else:
            self.cycle_time_s = None

        id_list = attributes.get(DATA_ID_ATTRIBUTE)
        text = str(id_list.value) if id_list is not None else ""
        self.protected = bool(text)
        self.sender: E2ESender | None = None
        self.receiver: E2EReceiver | None = None
        self.data_id_list: bytes | None = None
        if self.protected:
            try:
                data_id_list = parse_data_id_list(text)
            except ValueError as exc:
                raise DbcError(source, f"{self.name}: {exc}") from None
            _check_e2e_layout(source, dbc)
            self.data_id_list = data_id_list
            self.sender = E2ESender(data_id_list)
            self.receiver = E2EReceiver(
                data_id_list,
                max_delta_counter,
                sync_frames=sync_frames,
                widen_on_no_data=widen_on_no_data,
            )


def _enum_attribute(dbc: DbcMessage, name: str, default: str) -> str:
    """An ENUM message attribute as its label (cantools keeps the index)."""
    if dbc.dbc is None:
        return default
    attr = dbc.dbc.attributes.get(name)
    if attr is None:
        return default
    choices = getattr(attr.definition, "choices", None)
    value = attr.value
    if choices and isinstance(value, int) and 0 <= value < len(choices):
        return str(choices[value])
    return str(value)


def _check_e2e_layout(source: str, dbc: DbcMessage) -> None:
    """Profile 2 needs the CRC in byte 0 and the counter in the low nibble of byte 1."""
    expected = {E2E_CRC_SIGNAL: (0, 8), E2E_COUNTER_SIGNAL: (8, 4)}
    for name, (start, length) in expected.items():
        try:
            sig = dbc.get_signal_by_name(name)
        except KeyError:
            raise DbcError(source, f"protected message {dbc.name} lacks signal {name}") from None
        if (
            sig.start != start
            or sig.length != length
            or sig.byte_order != "little_endian"
            or sig.is_signed
            or sig.multiplexer_ids
        ):
            raise DbcError(
                source,
                f"{dbc.name}.{name} must be unsigned Intel {start}|{length}, not multiplexed",
            )


def default_dbc_location() -> str:
    """Where :meth:`WheelchairCodec.from_dbc` looks when given no path."""
    label, _ = _default_dbc_text(read=False)
    return label


def _default_dbc_text(*, read: bool = True) -> tuple[str, str]:
    # In a wheel the DBC is package data; in a checkout it lives in <repo>/dbc/.
    try:
        packaged = importlib.resources.files("afc_embedded.protocol") / "data" / DBC_FILENAME
        if packaged.is_file():
            return str(packaged), packaged.read_text(encoding="utf-8") if read else ""
    except (ModuleNotFoundError, OSError):
        pass
    checkout = Path(__file__).resolve().parents[2] / "dbc" / DBC_FILENAME
    if not read:
        return str(checkout), ""
    return str(checkout), _read_text(checkout)


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DbcError(str(path), "file not found") from None
    except UnicodeDecodeError as exc:
        raise DbcError(str(path), f"not UTF-8 text ({exc.reason})") from None
    except OSError as exc:
        raise DbcError(str(path), f"cannot read ({exc.strerror or exc})") from None


def _load(source: str, text: str) -> Database:
    try:
        db = cantools.database.load_string(text, database_format="dbc", strict=True)
    except Exception as exc:  # cantools raises several unrelated types for bad input
        detail = " ".join(str(exc).split()) or type(exc).__name__
        raise DbcError(source, f"not a valid DBC file: {detail}") from None
    if not isinstance(db, Database):
        raise DbcError(source, "not a CAN database")
    return db


@functools.cache
def _contract() -> dict[str, frozenset[str]]:
    """The packaged DBC's messages and their signals: what the nodes read and write."""
    source, text = _default_dbc_text()
    return {m.name: frozenset(s.name for s in m.signals) for m in _load(source, text).messages}


def _missing_signals(db: Database) -> list[str]:
    """``Message.Signal`` of the packaged contract that ``db`` lacks (messages it has)."""
    have = {m.name: {s.name for s in m.signals} for m in db.messages}
    return [
        f"{name}.{sig}"
        for name, signals in sorted(_contract().items())
        if name in have
        for sig in sorted(signals - have[name])
    ]


class WheelchairCodec:
    """Encode and decode every frame of the wheelchair bus, with E2E protection.

    One sender counter and one receiver state per protected message, per instance: give each
    node its own codec.
    """

    def __init__(
        self,
        database: Database,
        *,
        source: str = "<database>",
        max_delta_counter: int = 2,
        sync_frames: int = 0,
        widen_on_no_data: bool = True,
    ) -> None:
        if not 1 <= max_delta_counter <= MAX_DELTA_LIMIT:
            raise ValueError(f"max_delta_counter must be 1..{MAX_DELTA_LIMIT}")
        self.source = source
        self.database = database
        self._by_name: dict[str, _Message] = {}
        self._by_id: dict[int, _Message] = {}
        seen_lists: dict[bytes, str] = {}
        for dbc in sorted(database.messages, key=lambda m: m.frame_id):
            if dbc.is_extended_frame or dbc.frame_id > STANDARD_ID_MASK:
                raise DbcError(source, f"{dbc.name} must use an 11-bit id")
            if dbc.length != FRAME_LENGTH:
                raise DbcError(source, f"{dbc.name} must have {FRAME_LENGTH} bytes")
            if dbc.frame_id in self._by_id:
                raise DbcError(source, f"{dbc.name} reuses id 0x{dbc.frame_id:03X}")
            msg = _Message(
                source,
                dbc,
                max_delta_counter=max_delta_counter,
                sync_frames=sync_frames,
                widen_on_no_data=widen_on_no_data,
            )
            ids = msg.data_id_list
            if ids is not None:
                if ids in seen_lists:
                    raise DbcError(
                        source, f"{dbc.name} and {seen_lists[ids]} share an E2EDataIDList"
                    )
                seen_lists[ids] = dbc.name
            self._by_name[msg.name] = msg
            self._by_id[msg.frame_id] = msg
        missing = sorted(EXPECTED_MESSAGES - self._by_name.keys())
        if missing:
            raise DbcError(source, f"missing messages: {', '.join(missing)}")
        # Another DBC may move ids, scale or time frames, but not drop a signal the nodes
        # use: a missing DriverState or StopRequest would read as 0 (driver OK, no stop).
        lost = _missing_signals(database)
        if lost:
            raise DbcError(source, f"missing signals: {', '.join(lost)}")
        unprotected = sorted(n for n in PROTECTED_MESSAGES if not self._by_name[n].protected)
        if unprotected:
            raise DbcError(source, f"no E2EDataIDList on: {', '.join(unprotected)}")
        self.counters: collections.Counter[tuple[str, FrameClass]] = collections.Counter()
        self._e2e_errors = 0

    @classmethod
    def from_dbc(
        cls,
        path: str | Path | None = None,
        *,
        max_delta_counter: int = 2,
        sync_frames: int = 0,
        widen_on_no_data: bool = True,
    ) -> WheelchairCodec:
        """Load a DBC file (``None``: the packaged one). Raises :class:`DbcError`."""
        if path is None:
            source, text = _default_dbc_text()
        else:
            source = str(path)
            text = _read_text(Path(path))
        return cls(
            _load(source, text),
            source=source,
            max_delta_counter=max_delta_counter,
            sync_frames=sync_frames,
            widen_on_no_data=widen_on_no_data,
        )

    # ----------------------------------------------------------------- lookups
    def _message(self, name: str) -> _Message:
        try:
            return self._by_name[name]
        except KeyError:
            raise UnknownMessageError(f"unknown message {name!r}") from None

    def message_names(self) -> tuple[str, ...]:
        """All message names, in id order."""
        return tuple(self._by_name)

    def frame_id(self, name: str) -> int:
        return self._message(name).frame_id

    def foreign_ids(self, consumed: Iterable[str]) -> frozenset[int]:
        """The ids of the DBC's messages that a node consuming ``consumed`` must not decode.

        A node skips these before decode, so another node's protected frames (or its own,
        which udp_multicast echoes back) never touch its E2E receiver state or counts.
        Unknown ids are not in the set: they are still classified and counted.
        """
        mine = {self._message(n).frame_id for n in consumed}
        return frozenset(i for i in self._by_id if i not in mine)

    def is_protected(self, name: str) -> bool:
        return self._message(name).protected

    def is_cyclic(self, name: str) -> bool:
        return self._message(name).cycle_time_s is not None

    def cycle_time_s(self, name: str) -> float:
        """Nominal period of a cyclic message; ``ValueError`` for event-sent ones."""
        cycle = self._message(name).cycle_time_s
        if cycle is None:
            raise ValueError(f"{name} is sent on event and has no cycle time")
        return cycle

    def signal_names(self, name: str) -> tuple[str, ...]:
        """The caller-visible signals of a message (E2E signals excluded)."""
        return tuple(
            s for s in self._message(name).signals if s not in (E2E_CRC_SIGNAL, E2E_COUNTER_SIGNAL)
        )

    def signal_range(self, name: str, signal: str) -> tuple[float, float]:
        """``(minimum, maximum)`` of a signal, in physical units."""
        sig = self._signal(name, signal)
        return sig.minimum, sig.maximum

    def choices(self, name: str, signal: str) -> Mapping[int, str]:
        """Value table of an enum signal (empty mapping for non-enum signals)."""
        return dict(self._signal(name, signal).choices or {})

    def _signal(self, name: str, signal: str) -> _Signal:
        try:
            return self._message(name).signals[signal]
        except KeyError:
            raise UnknownMessageError(f"{name} has no signal {signal!r}") from None

    def receive_filters(self, names: Iterable[str]) -> list[CanFilter]:
        """python-can ``can_filters`` matching exactly these messages' 11-bit ids."""
        return [
            CanFilter(can_id=self._message(n).frame_id, can_mask=STANDARD_ID_MASK, extended=False)
            for n in names
        ]

    # ----------------------------------------------------------------- encode
    def encode(
        self,
        name: str,
        signals: Mapping[str, float | int | str],
        *,
        counter: int | None = None,
    ) -> can.Message:
        """Encode one frame, strictly.

        Every signal of the message (for a multiplexed message: the multiplexor and the
        signals of its page) except those with a DBC start value (GenSigStartValue) must be
        given, finite, in range; enum signals take an ``int`` or
        their label. Protected messages get the next sender counter and their CRC; ``counter``
        forces a counter (replay/skip tests) without advancing the sender's own sequence.
        """
        msg = self._by_name.get(name)
        if msg is None:
            raise EncodeError(f"unknown message {name!r}")
        fast = msg.fast_encode
        if fast is not None and counter is None:
            # Every signal given, each a number in range that needs no conversion: the
            # compiled packer; anything else (None) takes the checking path below.
            raw = fast(signals)
            if raw is not None:
                payload = FramePayload(raw)
                if msg.sender is not None:
                    msg.sender.protect(payload)
                return _frame(msg.frame_id, payload)
        values: dict[str, int | float] = {}
        sig_specs = msg.signals
        for key, value in signals.items():
            sig = sig_specs.get(key)
            if sig is None:
                raise EncodeError(f"{name} has no signal {key!r}")
            if key in _E2E_SIGNALS:
                raise EncodeError(f"{name}.{key} is set by the codec, not the caller")
            # The common case without a call: a number that _physical would return as it
            # is (in range implies finite). Everything else goes through _physical.
            kind = type(value)
            if (
                (kind is float and not sig.is_integer) or (kind is int and sig.choices is None)
            ) and sig.encode_lo <= value <= sig.encode_hi:  # type: ignore[operator]
                values[key] = value  # type: ignore[assignment]
                continue
            values[key] = _physical(name, sig, value)

        required = msg.plain_signals
        if msg.multiplexer is not None and msg.multiplexer in values:
            page = int(values[msg.multiplexer])
            if page not in msg.page_signals:
                raise EncodeError(f"{name}.{msg.multiplexer} has no page {page}")
            required = required | msg.page_signals[page]
        for key, default in msg.defaults.items():
            if key not in values:
                values[key] = default
        if values.keys() != required:  # the exact complaint only when something is wrong
            missing = sorted(required - values.keys())
            if missing:
                raise EncodeError(f"{name}: missing signals {', '.join(missing)}")
            extra = sorted(values.keys() - required)
            raise EncodeError(f"{name}: signals not on this page: {', '.join(extra)}")

        if msg.protected:
            values[E2E_CRC_SIGNAL] = 0
            values[E2E_COUNTER_SIGNAL] = 0
        elif counter is not None:
            raise EncodeError(f"{name} is not E2E-protected; counter= does not apply")
        try:
            # strict=False: every check cantools' strict mode makes (known and complete
            # signals, the page's signals, [min, max] with cantools' own tolerance, labels) is
            # made above with the same rules, once; strict=True would repeat it per frame.
            packer = msg.packer
            payload = FramePayload(
                packer.encode(values)
                if packer is not None
                else msg.dbc.encode(values, scaling=True, padding=False, strict=False)
            )
        except Exception as exc:  # cantools' EncodeError and ValueError/KeyError variants
            raise EncodeError(f"{name}: {exc}") from exc
        if msg.sender is not None:
            if counter is not None and not (isinstance(counter, int) and 0 <= counter <= 15):
                raise EncodeError(f"{name}: E2E counter must be 0..15, got {counter!r}")
            msg.sender.protect(payload, counter)
        return _frame(msg.frame_id, payload)

    # ----------------------------------------------------------------- decode
    def _reject(self, spec: _Message | None, frame_class: FrameClass, ts: float) -> Decoded:
        if spec is None:
            self.counters[(UNKNOWN_NAME, frame_class)] += 1
            return Decoded(None, frame_class, False, {}, ts)
        self.counters[(spec.name, frame_class)] += 1
        if spec.protected and frame_class in _E2E_ERROR_CLASSES:
            self._e2e_errors += 1
        return Decoded(spec.name, frame_class, False, {}, ts)

    def decode(self, msg: can.Message) -> Decoded:
        """Classify and decode one received frame. Never raises."""
        # One function, not a wrapper around a second one: it runs for every frame.
        try:
            ts = msg.timestamp
            if msg.is_error_frame:
                return self._reject(None, FrameClass.ERROR_FRAME, ts)
            spec = None if msg.is_extended_id else self._by_id.get(msg.arbitration_id)
            if spec is None:
                return self._reject(None, FrameClass.UNKNOWN_ID, ts)
            if msg.is_remote_frame:
                return self._reject(spec, FrameClass.REMOTE_FRAME, ts)
            data = msg.data
            if data is None or len(data) != FRAME_LENGTH:
                return self._reject(spec, FrameClass.WRONG_LENGTH, ts)
            counter: int | None = None
            receiver = spec.receiver
            if receiver is not None:
                status = receiver.check(data)
                if status is _E2E_OK:
                    frame_class = _FRAME_OK
                elif status is _E2E_OK_SOME_LOST:
                    frame_class = _FRAME_OK_SOME_LOST
                else:
                    return self._reject(spec, _FROM_E2E[status], ts)
                counter = data[1] & 0x0F
            else:
                frame_class = _FRAME_OK
            fast = spec.fast_decode
            try:
                if fast is not None:
                    # One pass: unpack, scale, then the same checks as below (set_limits).
                    checked = fast(data)
                    if checked is None:
                        return self._reject(spec, FrameClass.DECODE_ERROR, ts)
                    self.counters[(spec.name, frame_class)] += 1
                    return Decoded(spec.name, frame_class, True, checked, ts, counter)
                # decode_simple: no container branch; data is a bytearray, which cantools reads.
                raw = spec.dbc.decode_simple(cast(bytes, data), decode_choices=False, scaling=True)
            except Exception:
                return self._reject(spec, FrameClass.DECODE_ERROR, ts)

            # cantools returns a fresh dict: its values are replaced in place (no second dict).
            signals = cast(dict[str, SignalValue], raw)
            sig_specs = spec.signals
            isfinite = math.isfinite
            for key, value in raw.items():
                sig = sig_specs[key]
                if sig.is_integer:
                    number: SignalValue = int(value)  # type: ignore[arg-type]
                    if sig.choices is not None and number not in sig.choices:
                        return self._reject(spec, FrameClass.DECODE_ERROR, ts)
                else:
                    number = float(value)  # type: ignore[arg-type]
                    if not isfinite(number):
                        return self._reject(spec, FrameClass.NOT_FINITE, ts)
                if not sig.decode_lo <= number <= sig.decode_hi:
                    return self._reject(spec, FrameClass.DECODE_ERROR, ts)
                signals[key] = number
            self.counters[(spec.name, frame_class)] += 1
            return Decoded(spec.name, frame_class, True, signals, ts, counter)
        except Exception:  # a malformed can.Message object must not stop the loop
            return self._reject(None, FrameClass.DECODE_ERROR, 0.0)

    # ----------------------------------------------------------------- E2E state
    def check_no_data(self, name: str) -> FrameClass:
        """Tell the receiver of ``name`` that a cycle passed without a frame of it.

        Counted as ``NO_NEW_DATA``. Widens the accepted counter gap (see ``e2e.py``).
        """
        msg = self._message(name)
        if msg.receiver is not None:
            msg.receiver.check_no_data()
        self.counters[(name, FrameClass.NO_NEW_DATA)] += 1
        return FrameClass.NO_NEW_DATA

    def reset_receivers(self, names: Iterable[str] | None = None) -> None:
        """Forget the received sequence (all messages, or ``names``): the next good frame of
        each is accepted as a first frame."""
        targets = self._by_name.values() if names is None else map(self._message, names)
        for msg in targets:
            if msg.receiver is not None:
                msg.receiver.reset()

    def e2e_error_count(self) -> int:
        """Rejected frames on protected ids since construction (all rejected classes)."""
        return self._e2e_errors


def _encode_rules(
    signals: Mapping[str, _Signal], plain: frozenset[str]
) -> dict[str, EncodeRule] | None:
    """What the compiled encoder may take as it is, per signal: the inline rule of
    ``encode`` (a float or an int for a scaled signal, an int for an integer one) and an int
    of the value table for an enum; None if a signal fits none (a scaled enum)."""
    rules: dict[str, EncodeRule] = {}
    for name in plain:
        sig = signals[name]
        if sig.choices is not None:
            if not sig.is_integer:
                return None
            rules[name] = (ACCEPT_ENUM, frozenset(sig.choices), sig.encode_lo, sig.encode_hi)
        else:
            accept = ACCEPT_INT if sig.is_integer else ACCEPT_FLOAT
            rules[name] = (accept, None, sig.encode_lo, sig.encode_hi)
    return rules


def _physical(message: str, sig: _Signal, value: object) -> int | float:
    """Validate one caller value and return the number cantools will encode."""
    number: int | float
    kind = type(value)
    if kind is float or kind is int:  # the common case, first: no isinstance chain
        number = value  # type: ignore[assignment]
    elif isinstance(value, str):
        if sig.labels is None:
            raise EncodeError(f"{message}.{sig.name} is not an enum; got label {value!r}")
        try:
            number = sig.labels[value]
        except KeyError:
            raise EncodeError(
                f"{message}.{sig.name}: unknown label {value!r} (one of {', '.join(sig.labels)})"
            ) from None
    elif isinstance(value, bool):
        number = int(value)
    elif isinstance(value, (int, float)):
        number = value
    else:
        try:
            number = operator.index(value)  # type: ignore[arg-type]  # numpy integers
        except TypeError:
            try:
                number = float(value)  # type: ignore[arg-type]  # numpy floats, Decimal, ...
            except (TypeError, ValueError):
                raise EncodeError(
                    f"{message}.{sig.name}: expected a number, got {value!r}"
                ) from None
    if isinstance(number, float):
        if not math.isfinite(number):
            raise EncodeError(f"{message}.{sig.name} is not finite: {number}")
        if sig.is_integer:
            if not number.is_integer():
                raise EncodeError(f"{message}.{sig.name} takes integers, got {number}")
            number = int(number)
    if sig.choices is not None and sig.is_integer and number not in sig.choices:
        raise EncodeError(f"{message}.{sig.name}: {number} is not one of {sorted(sig.choices)}")
    if not sig.encode_lo <= number <= sig.encode_hi:
        raise EncodeError(
            f"{message}.{sig.name} = {number} out of range [{sig.minimum:g}, {sig.maximum:g}]"
        )
    return number


_new_message = can.Message.__new__


def _frame(frame_id: int, payload: FramePayload) -> can.Message:
    """``can.Message(arbitration_id=frame_id, is_extended_id=False, dlc=8, data=payload)``
    with every slot set directly, as its ``__init__`` sets them (check=False): calling a
    class with keyword arguments builds a dict and goes through two generic calls, which
    cost more than the encoding. ``tests/unit/test_codec_frame.py`` compares the two."""
    m = _new_message(can.Message)
    m.timestamp = 0.0
    m.arbitration_id = frame_id
    m.is_extended_id = False
    m.is_remote_frame = False
    m.is_error_frame = False
    m.channel = None
    m.is_fd = False
    m.is_rx = True
    m.bitrate_switch = False
    m.error_state_indicator = False
    m.data = payload
    m.dlc = FRAME_LENGTH
    return m


class FramePayload(bytearray):
    """An encoded payload: a ``bytearray`` that copies itself directly.

    python-can's ``virtual`` bus deep-copies every frame once per receiving bus; a plain
    bytearray's deep copy goes through the generic reduce protocol (several microseconds per
    copy, on every frame of every node). The copy is the same bytes, as a plain bytearray.
    """

    __slots__ = ()

    def __deepcopy__(self, memo: object) -> bytearray:
        return bytearray(self)
