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

``accept_ids`` does what a SocketCAN node's kernel filters do (the real nodes open their
buses with them): a frame with another standard id is never queued for this bus, so the
sender copies a frame only for the buses that consume it and the receiver never reads the
rest. Error frames are always delivered (on SocketCAN they pass the error mask, not the id
filters). A frame queued by a plain ``virtual`` bus, which does not know the filter, is
skipped on receive instead. Without ``accept_ids`` every frame is delivered, as before.
"""

from __future__ import annotations

import queue
import time
from collections.abc import Collection
from typing import Any

import can
from can.interfaces.virtual import VirtualBus, channels_lock

__all__ = ["FastVirtualBus", "receiver_copy"]


_new_message = can.Message.__new__


def receiver_copy(msg: can.Message, timestamp: float, channel: object, is_rx: bool) -> can.Message:
    """What ``VirtualBus.send`` hands one receiver, built without ``deepcopy``: every slot
    of :class:`can.Message` set directly (what its ``__init__`` does with ``check=False``,
    without the keyword-argument call; ``tests/unit/test_fast_virtual.py`` compares them)."""
    m = _new_message(can.Message)
    m.timestamp = timestamp
    m.arbitration_id = msg.arbitration_id
    m.is_extended_id = msg.is_extended_id
    m.is_remote_frame = msg.is_remote_frame
    m.is_error_frame = msg.is_error_frame
    m.channel = channel  # type: ignore[assignment]
    m.dlc = msg.dlc
    m.data = bytearray(msg.data)
    m.is_fd = msg.is_fd
    m.is_rx = is_rx
    m.bitrate_switch = msg.bitrate_switch
    m.error_state_indicator = msg.error_state_indicator
    return m


class _RxQueue(queue.SimpleQueue):  # type: ignore[type-arg]
    """A receive queue that knows which standard ids its bus accepts (None: all)."""

    def __init__(self, accept: frozenset[int] | None) -> None:
        super().__init__()
        self.accept = accept


def _accepted(accept: frozenset[int] | None, msg: can.Message) -> bool:
    return (
        accept is None
        or msg.is_error_frame
        or (not msg.is_extended_id and msg.arbitration_id in accept)
    )


class FastVirtualBus(VirtualBus):
    """A ``virtual`` bus whose ``send`` copies frames cheaply; same semantics otherwise."""

    def __init__(
        self,
        channel: Any = None,
        receive_own_messages: bool = False,
        rx_queue_size: int = 0,
        accept_ids: Collection[int] | None = None,
        **kwargs: Any,
    ) -> None:
        if accept_ids is not None and rx_queue_size != 0:  # before joining the channel
            raise ValueError("accept_ids needs the unbounded receive queue (rx_queue_size=0)")
        super().__init__(
            channel=channel,
            receive_own_messages=receive_own_messages,
            rx_queue_size=rx_queue_size,
            **kwargs,
        )
        self._accept = None if accept_ids is None else frozenset(accept_ids)
        if rx_queue_size == 0:  # unbounded: a SimpleQueue has the same put/get behaviour
            fast = _RxQueue(self._accept)
            with channels_lock:
                i = next(i for i, q in enumerate(self.channel) if q is self.queue)
                self.channel[i] = fast  # type: ignore[call-overload]
                self.queue = fast  # type: ignore[assignment]

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if timeout is not None and timeout <= 0:
            if not self._open:
                self._check_if_open()  # raises, with python-can's own error
            accept = self._accept
            get = self.queue.get_nowait
            while True:
                try:
                    msg = get()
                except queue.Empty:
                    return None
                if (  # _accepted, inline: this runs for every frame of every node
                    accept is None
                    or msg.is_error_frame
                    or (not msg.is_extended_id and msg.arbitration_id in accept)
                ):  # else: as if never queued
                    if self._filters is None:
                        return msg
                    return msg if self._matches_filters(msg) else None
        return super().recv(timeout)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            self._check_if_open()  # raises, with python-can's own error
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        all_sent = True
        own = self.queue
        # _accepted, inline: error frames always pass, extended ids never pass a filter
        err, ext, fid = msg.is_error_frame, msg.is_extended_id, msg.arbitration_id
        queues: list[Any] = self.channel  # python-can's queues and ours (_RxQueue)
        for bus_queue in queues:
            if bus_queue is own and not self.receive_own_messages:
                continue
            fast = isinstance(bus_queue, _RxQueue)
            accept = bus_queue.accept if fast else None
            if accept is not None and not err and (ext or fid not in accept):
                continue  # that bus's kernel filter would drop it
            m = receiver_copy(msg, timestamp, self.channel_id, bus_queue is not own)
            if fast:
                bus_queue.put(m)  # a SimpleQueue never blocks nor fills up
                continue
            try:
                bus_queue.put(m, block=True, timeout=timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if timeout is not None and timeout <= 0:
            self._check_if_open()
            accept = self._accept
            while True:
                try:
                    msg = self.queue.get_nowait()
                except queue.Empty:
                    return None, False
                if accept is None or _accepted(accept, msg):
                    return msg, False
        if self._accept is not None:
            # A blocking read past frames this bus does not accept: wait for the next
            # accepted one within the timeout, as a kernel-filtered socket would.
            deadline = time.monotonic() + timeout if timeout is not None else None
            while True:
                left = None if deadline is None else max(0.0, deadline - time.monotonic())
                got, filtered = super()._recv_internal(left)
                if got is None or _accepted(self._accept, got):
                    return got, filtered
                if left == 0.0:  # out of time: what is already queued, without waiting
                    return self._recv_internal(0.0)
        return super()._recv_internal(timeout)
