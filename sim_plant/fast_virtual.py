"""python-can's in-process ``virtual`` bus with a cheaper frame copy, for the closed loop.

:class:`can.interfaces.virtual.VirtualBus` gives each receiver its own copy of a sent frame
through ``copy.deepcopy``, which costs more than encoding the frame: in a lock-step run it
was the largest single cost outside the node code. :class:`FastVirtualBus` builds the same
copy directly (a new :class:`can.Message` with its own ``bytearray``, the sender's
``timestamp`` rule, ``channel`` and ``is_rx`` set as python-can sets them), keeps an
unbounded receive queue as a C ``queue.SimpleQueue`` (python-can's is a locked
``queue.Queue``), and reads a ``timeout=0`` receive without the blocking path (the same
result as ``BusABC.recv``: the next frame if it passes the filters, else ``None``; only its
level-9 debug log line is left out). Everything else is python-can's: the channel registry
is shared, so a plain ``can.Bus(interface="virtual", channel=...)`` on the same channel
sends to and receives from these buses as before.
"""

from __future__ import annotations

import queue
import time
from typing import Any

import can
from can.interfaces.virtual import VirtualBus, channels_lock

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

    def __init__(
        self,
        channel: Any = None,
        receive_own_messages: bool = False,
        rx_queue_size: int = 0,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            channel=channel,
            receive_own_messages=receive_own_messages,
            rx_queue_size=rx_queue_size,
            **kwargs,
        )
        if rx_queue_size == 0:  # unbounded: a SimpleQueue has the same put/get behaviour
            fast: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
            with channels_lock:
                i = next(i for i, q in enumerate(self.channel) if q is self.queue)
                self.channel[i] = fast  # type: ignore[call-overload]
                self.queue = fast  # type: ignore[assignment]

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if timeout is not None and timeout <= 0:
            self._check_if_open()
            try:
                msg = self.queue.get_nowait()
            except queue.Empty:
                return None
            return msg if self._matches_filters(msg) else None
        return super().recv(timeout)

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
