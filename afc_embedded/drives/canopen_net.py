"""The ``canopen`` stack driven by a node's own tick: no threads, so lock-step stays exact.

``canopen.Network`` normally owns a python-can ``Notifier`` thread (receive) and uses the
bus's ``send_periodic`` (heartbeat producer, SYNC, cyclic PDOs), both on the wall clock. Here
the node keeps its one receive loop and its clock instead:

- received frames are fed to canopen by the node's drain (:meth:`ClockedNetwork.feed`);
- every frame canopen sends (NMT, PDO, SDO, heartbeat, EMCY) lands in an outbox that the node
  sends on its own bus, so send errors, the frame log and ``--dry-run`` treat them like any
  other frame;
- canopen's periodic services get a task that :meth:`ClockedNetwork.poll` sends when due
  on the node's clock.
All protocol handling (NMT, PDO packing, heartbeat, EMCY, SDO) stays canopen's.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import can
import canopen

EDS_PATH = Path(__file__).resolve().parent / "data" / "afc-cia402-drive.eds"


class _Outbox:
    """Stands in for canopen's bus: collects what canopen sends."""

    def __init__(self) -> None:
        self.msgs: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.msgs.append(msg)


class ClockedTask:
    """What canopen's ``send_periodic`` returns: ``stop()`` and ``update(data)``."""

    def __init__(self, net: ClockedNetwork, can_id: int, data: bytes, period_s: float) -> None:
        self.net = net
        self.can_id = can_id
        self.data = data
        self.period_ns = max(1, round(period_s * 1e9))
        self.next_ns: int | None = None

    def stop(self) -> None:
        if self in self.net.tasks:
            self.net.tasks.remove(self)

    def update(self, data: Any) -> None:
        self.data = bytes(data or b"")


class ClockedNetwork(canopen.Network):  # type: ignore[misc]
    def __init__(self) -> None:
        self.outbox = _Outbox()
        super().__init__(bus=self.outbox)
        self.tasks: list[ClockedTask] = []
        self.now_ns = 0

    def send_periodic(  # canopen calls this for heartbeat, SYNC and cyclic PDOs
        self, can_id: int, data: Any, period: float, remote: bool = False
    ) -> ClockedTask:
        task = ClockedTask(self, can_id, bytes(data or b""), period)
        self.tasks.append(task)
        return task

    def feed(self, msg: can.Message, now_ns: int) -> bool:
        """Hand a received frame to canopen; True when canopen listens to its id."""
        if msg.is_error_frame or msg.is_extended_id:
            return False
        if msg.arbitration_id not in self.subscribers:
            return False
        self.now_ns = now_ns
        self.notify(msg.arbitration_id, bytearray(msg.data), now_ns / 1e9)
        return True

    def poll(self, now_ns: int) -> None:
        """Send the periodic services that are due (first activation: now)."""
        self.now_ns = now_ns
        for t in list(self.tasks):
            if t.next_ns is None or now_ns >= t.next_ns:
                base = now_ns if t.next_ns is None else t.next_ns
                t.next_ns = base + t.period_ns
                if t.next_ns <= now_ns:  # a stall: no burst of catch-up frames
                    t.next_ns = now_ns + t.period_ns
                self.send_message(t.can_id, t.data)

    def take(self) -> list[can.Message]:
        out, self.outbox.msgs = self.outbox.msgs, []
        return out


def load_od(node_id: int, eds: str | Path | None = None) -> canopen.ObjectDictionary:
    return canopen.import_od(str(eds or EDS_PATH), node_id)


def heartbeat_od(producer_ms: int) -> canopen.ObjectDictionary:
    """The smallest dictionary a heartbeat-producing node needs (the controller's own)."""
    from canopen.objectdictionary import UNSIGNED16, ODVariable

    od = canopen.ObjectDictionary()
    var = ODVariable("Producer heartbeat time", 0x1017)
    var.data_type = UNSIGNED16
    var.access_type = "rw"
    var.default = producer_ms
    od.add_object(var)
    return od
