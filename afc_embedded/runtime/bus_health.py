"""The CAN controller's own health: error frames, bus-off, error-passive, a full TX queue.

SocketCAN reports the CAN controller's state as error frames (python-can sets the error
filter ``CAN_RAW_ERR_FILTER`` to all classes unless told otherwise); other interfaces may
report some of them. Reaction, documented in ``docs/hil.md``:
- **bus-off** or **error-passive** (ours, RX or TX): stop now (``BUS_ERROR``). Leaving the
  stop needs the run request released and pressed again (the latched safe stop); the
  interface's ``restart-ms`` decides whether the kernel restarts the controller by itself
  (``restart-ms 0``, the recommended setting, means only an explicit ``ip link`` restart);
- **error warning**, protocol violations, lost arbitration, a missing ACK, a restart: counted
  and logged, no stop (the data streams' own timeouts stop the chair if frames stop);
- **ENOBUFS** (the transmit queue is full): a send failure, counted; the chair stops when the
  drive command of ``ENOBUFS_TICKS`` consecutive control ticks (3, i.e. 30 ms at 100 Hz)
  could not be sent. Any other send failure stops at once.
"""

from __future__ import annotations

import errno
import logging
from collections import Counter
from dataclasses import dataclass, field

import can

log = logging.getLogger("afc.bus")

# linux/can/error.h: error classes in the id, controller state details in data[1].
CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_LOSTARB = 0x002
CAN_ERR_CRTL = 0x004
CAN_ERR_PROT = 0x008
CAN_ERR_TRX = 0x010
CAN_ERR_ACK = 0x020
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CRTL_RX_WARNING = 0x04
CAN_ERR_CRTL_TX_WARNING = 0x08
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_RX_OVERFLOW = 0x01
CAN_ERR_CRTL_TX_OVERFLOW = 0x02

ENOBUFS_TICKS = 3


def is_enobufs(e: BaseException) -> bool:
    code = getattr(e, "errno", None) or getattr(e, "error_code", None)
    return code == errno.ENOBUFS or "No buffer space" in str(e)


@dataclass
class BusHealth:
    error_frames: Counter[str] = field(default_factory=Counter)
    enobufs: int = 0
    state: str = "ERROR_ACTIVE"
    _fail_ticks: int = 0
    _last_fail_tick: int | None = None
    _trip: str | None = None

    def on_error_frame(self, msg: can.Message) -> None:
        cls = msg.arbitration_id & 0x1FFFFFFF
        data = bytes(msg.data) + bytes(8)
        if cls & CAN_ERR_BUSOFF:
            self._note("bus-off")
            self.state = "BUS_OFF"
            self._trip = "bus-off"
        if cls & CAN_ERR_CRTL:
            d1 = data[1]
            if d1 & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
                self._note("error-passive")
                self.state = "ERROR_PASSIVE"
                self._trip = self._trip or "error-passive"
            if d1 & (CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING):
                self._note("error-warning")
                if self.state == "ERROR_ACTIVE":
                    self.state = "ERROR_WARNING"
            if d1 & (CAN_ERR_CRTL_RX_OVERFLOW | CAN_ERR_CRTL_TX_OVERFLOW):
                self._note("controller-overflow")
        for bit, name in (
            (CAN_ERR_TX_TIMEOUT, "tx-timeout"),
            (CAN_ERR_LOSTARB, "lost-arbitration"),
            (CAN_ERR_PROT, "protocol"),
            (CAN_ERR_TRX, "transceiver"),
            (CAN_ERR_ACK, "no-ack"),
            (CAN_ERR_BUSERROR, "bus-error"),
        ):
            if cls & bit:
                self._note(name)
        if cls & CAN_ERR_RESTARTED:
            self._note("restarted")
            self.state = "ERROR_ACTIVE"

    def _note(self, name: str) -> None:
        if self.error_frames[name] == 0:
            log.warning("CAN error frame: %s", name)
        self.error_frames[name] += 1

    def take_trip(self) -> str | None:
        """A reason to stop now (bus-off, error-passive), once per event."""
        t, self._trip = self._trip, None
        return t

    def send_failed(self, e: BaseException, tick: int, command: bool) -> bool:
        """Count a failed send (``command``: a drive command frame); True: stop now.

        The streak counts control ticks in which at least one command frame could not be
        queued; a tick without such a failure ends it. A frame that did go out in the same
        tick does not: with two command frames per tick (one per ODrive axis), a queue that
        always refuses the second one must still stop the chair.
        """
        if not is_enobufs(e):
            return True
        self.enobufs += 1
        if not command:
            return False
        if self._last_fail_tick != tick:
            consecutive = self._last_fail_tick is not None and tick - self._last_fail_tick <= 1
            self._fail_ticks = self._fail_ticks + 1 if consecutive else 1
            self._last_fail_tick = tick
        return self._fail_ticks >= ENOBUFS_TICKS
