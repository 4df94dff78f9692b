"""python-can's in-process ``virtual`` bus with a cheaper frame copy, for the closed loop.

:class:`can.interfaces.virtual.VirtualBus` gives each receiver its own copy of a sent frame
through ``copy.deepcopy``, which costs more than encoding the frame: in a lock-step run it
was the largest single cost outside the node code. :class:`FastVirtualBus` builds the same
copy directly (a new :class:`can.Message` with its own ``bytearray``, the sender's
``timestamp`` rule, ``channel`` and ``is_rx`` set as python-can sets them) and reads a
``timeout=0`` receive without the blocking path. Everything else is python-can's: the
channel registry is shared, so a plain ``can.Bus(interface="virtual", channel=...)`` on
the same channel sends to and receives from these buses as before.
"""

from __future__ import annotations

import queue
import time

import can
from can.interfaces.virtual import VirtualBus

__all__ = ["FastVirtualBus", "receiver_copy"]


def receiver_copy(msg: can.Message, timestamp: float, channel: object, is_rx: bool) -> can.Message:
    """What ``VirtualBus.send`` hands one receiver, built without ``deepcopy``."""
    return can.Message(
        timestamp=timestamp,
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id,
        is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame,
        channel=channel,  # type: ignore[arg-type]
        dlc=msg.dlc,
        data=bytearray(msg.data),
        is_fd=msg.is_fd,
        is_rx=is_rx,
        bitrate_switch=msg.bitrate_switch,
        error_state_indicator=msg.error_state_indicator,
        check=False,
    )


class FastVirtualBus(VirtualBus):
    """A ``virtual`` bus whose ``send`` copies frames cheaply; same semantics otherwise."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        all_sent = True
        for bus_queue in self.channel:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            m = receiver_copy(msg, timestamp, self.channel_id, bus_queue is not self.queue)
            try:
                bus_queue.put(m, block=True, timeout=timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if timeout is not None and timeout <= 0:
            self._check_if_open()
            try:
                return self.queue.get_nowait(), False
            except queue.Empty:
                return None, False
        return super()._recv_internal(timeout)
