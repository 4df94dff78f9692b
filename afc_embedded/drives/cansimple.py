"""ODrive CANSimple frames from ``dbc/odrive-cansimple.dbc``: the only code that knows their
ids and layouts. A frame's id is ``(node_id << 5) | command_id``; the DBC holds node 0."""

from __future__ import annotations

import importlib.resources
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import can
import cantools
from cantools.database.can import Database

from afc_embedded.protocol.errors import DbcError, EncodeError

DBC_FILENAME = "odrive-cansimple.dbc"
NODE_SHIFT = 5
COMMAND_MASK = 0x1F
MAX_NODE_ID = 0x3F

AXIS_IDLE = 1
AXIS_CLOSED_LOOP = 8
CONTROL_VELOCITY = 2
INPUT_PASSTHROUGH = 1
ERROR_WATCHDOG_EXPIRED = 0x0100_0000
ERROR_ESTOP_REQUESTED = 0x0200_0000


@dataclass(frozen=True, slots=True)
class SimpleFrame:
    node_id: int
    name: str
    signals: dict[str, float]


def _dbc_text() -> tuple[str, str]:
    try:
        packaged = importlib.resources.files("afc_embedded.protocol") / "data" / DBC_FILENAME
        if packaged.is_file():
            return str(packaged), packaged.read_text(encoding="utf-8")
    except (ModuleNotFoundError, OSError):
        pass
    path = Path(__file__).resolve().parents[2] / "dbc" / DBC_FILENAME
    try:
        return str(path), path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DbcError(str(path), "file not found") from None


class CanSimpleCodec:
    """Encode and decode CANSimple frames of any node id, from the DBC."""

    def __init__(self, db: Database, where: str) -> None:
        self.db = db
        self.where = where
        self._by_command = {m.frame_id: m for m in db.messages}
        for m in db.messages:
            if m.frame_id > COMMAND_MASK:
                raise DbcError(where, f"{m.name}: id 0x{m.frame_id:x} is not a command id 0..31")

    @classmethod
    def from_dbc(cls, path: str | Path | None = None) -> CanSimpleCodec:
        if path is None:
            where, text = _dbc_text()
        else:
            where = str(path)
            try:
                text = Path(path).read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError) as e:
                raise DbcError(where, f"cannot read: {e}") from None
        try:
            db = cantools.database.load_string(text, database_format="dbc", strict=True)
        except Exception as e:  # cantools raises several types for a bad file
            raise DbcError(where, f"not a valid DBC: {e}") from None
        if not isinstance(db, Database):
            raise DbcError(where, "not a CAN database")
        return cls(db, where)

    def command_id(self, name: str) -> int:
        return int(self.db.get_message_by_name(name).frame_id)

    def frame_id(self, name: str, node_id: int) -> int:
        return (node_id << NODE_SHIFT) | self.command_id(name)

    def cycle_time_s(self, name: str) -> float:
        ct = self.db.get_message_by_name(name).cycle_time
        return (ct or 0) / 1000.0

    def node_ids_used(self, node_id: int) -> range:
        """Every frame id a CANSimple node owns (its 32 command slots)."""
        return range(node_id << NODE_SHIFT, (node_id + 1) << NODE_SHIFT)

    def encode(
        self, name: str, node_id: int, signals: Mapping[str, float] | None = None
    ) -> can.Message:
        if not 0 <= node_id <= MAX_NODE_ID:
            raise EncodeError(f"{name}: node id {node_id} outside 0..{MAX_NODE_ID}")
        m = self.db.get_message_by_name(name)
        values = dict(signals or {})
        for k, v in values.items():
            if not math.isfinite(float(v)):
                raise EncodeError(f"{name}.{k}: not finite ({v!r})")
        try:
            data = m.encode(values, strict=True) if m.signals else b""
        except Exception as e:  # cantools: missing signal, out of range
            raise EncodeError(f"{name}: {e}") from None
        return can.Message(
            arbitration_id=(node_id << NODE_SHIFT) | m.frame_id,
            is_extended_id=False,
            data=data,
            dlc=m.length,
        )

    def decode(self, msg: can.Message) -> SimpleFrame | None:
        """None for extended, remote, error or unknown frames, or a bad length."""
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            return None
        m = self._by_command.get(msg.arbitration_id & COMMAND_MASK)
        if m is None or len(msg.data) < m.length:
            return None
        try:
            sig = m.decode(bytes(msg.data[: m.length]), decode_choices=False) if m.signals else {}
        except Exception:
            return None
        if not isinstance(sig, dict):
            return None
        values = {k: float(v) for k, v in sig.items() if isinstance(v, (int, float))}
        if not all(math.isfinite(v) for v in values.values()):
            return None
        return SimpleFrame(msg.arbitration_id >> NODE_SHIFT, m.name, values)
