"""One node's bounded, non-blocking read of its receive queue, shared by every node."""

from __future__ import annotations

from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from typing import Protocol

import can

from afc_embedded.protocol.codec import Decoded, WheelchairCodec

# Frames read per activation at most, so a flood cannot hold a node past its period.
MAX_FRAMES_PER_TICK = 256
RECEIVE_ERRORS = (can.CanError, OSError, ValueError)


class RxCounters(Protocol):
    frames_received: int
    frames_foreign: int


@dataclass
class Drained:
    accepted: list[Decoded] = field(default_factory=list)
    error: Exception | None = None  # the receive failure that ended the read, if any
    full: bool = False  # MAX_FRAMES_PER_TICK read: frames may be left for the next tick


def drain(
    bus: can.BusABC,
    codec: WheelchairCodec,
    foreign: Collection[int],
    counters: RxCounters,
    tap: Callable[[can.Message], None] | None = None,
    intercept: Callable[[can.Message], bool] | None = None,
    on_error: Callable[[can.Message], None] | None = None,
) -> Drained:
    """Read what is queued now; return the accepted frames in arrival order.

    ``foreign`` (``codec.foreign_ids(CONSUMED)``) is skipped before decode, so other nodes'
    messages, and a node's own that udp_multicast echoes back, never touch this node's E2E
    receiver state: kernel filters exist only on SocketCAN, and python-can's software
    filter would end a ``recv(timeout=0.0)`` read at the first non-matching frame.
    ``intercept`` (a drive adapter's own protocol) sees each frame first; True consumes it.
    ``on_error`` sees each error frame instead of ``intercept`` (the frame is then still
    classified and counted by the codec).
    """
    out = Drained()
    for _ in range(MAX_FRAMES_PER_TICK):
        try:
            msg = bus.recv(timeout=0.0)
        except RECEIVE_ERRORS as e:
            out.error = e
            return out
        if msg is None:
            return out
        counters.frames_received += 1
        if tap is not None:
            tap(msg)
        if on_error is not None and msg.is_error_frame:
            on_error(msg)
        elif intercept is not None and intercept(msg):
            continue
        if msg.arbitration_id in foreign and not msg.is_error_frame:
            counters.frames_foreign += 1
            continue
        d = codec.decode(msg)
        if d.accepted and d.name is not None:
            out.accepted.append(d)
    out.full = True
    return out
