"""``--time-scale K``: run a node K times slower than real time (a testing aid).

Emulators (QEMU/TCG) and slow boards cannot always hold the 100 Hz the chair needs. With
``--time-scale K`` a node runs on a ``ScaledClock``: every period, DBC cycle time, watchdog,
timeout, ramp and the plant's integration stretch by K in wall time, together, and every
decision is the same as at K = 1, only K times later. The documented safety timing is then
checked as "30 ms x K" instead of being widened by hand.

It is never for a real chair: a chair moves in real time. So K != 1 is refused, before any
bus is opened, unless the bus is one that cannot be a chair: python-can's in-process
``virtual`` bus, ``udp_multicast``, or a SocketCAN channel named ``vcan*``.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import can

from afc_embedded.errors import AfcError
from afc_embedded.runtime.clock import Clock, MonotonicClock, ScaledClock

# python-can interfaces that can never reach a real chair.
SIMULATED_INTERFACES = frozenset({"virtual", "udp_multicast"})
MAX_TIME_SCALE = 100.0


def time_scale(text: str) -> float:
    """argparse type of ``--time-scale``: a finite number, 1 <= K <= 100."""
    try:
        k = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 1, got {text!r}") from None
    if not math.isfinite(k) or not 1.0 <= k <= MAX_TIME_SCALE:
        raise argparse.ArgumentTypeError(
            f"expected a finite number from 1 to {MAX_TIME_SCALE:g}, got {text!r}"
        )
    return k


def add_time_scale_argument(p: argparse._ActionsContainer) -> None:
    p.add_argument(
        "--time-scale",
        type=time_scale,
        default=1.0,
        metavar="K",
        help="TESTING AID, never for a real chair: run K times slower than real time "
        "(K >= 1, default 1). Every period, cycle time, watchdog, timeout and the "
        "durations given in seconds stretch by K together; decisions stay the same. "
        "Refused unless the bus is -i virtual, -i udp_multicast or a vcan* SocketCAN channel",
    )


def resolved_bus(kw: dict[str, Any]) -> tuple[str | None, str | None]:
    """(interface, channel) as python-can would resolve them from the arguments, its
    configuration file and ``CAN_INTERFACE``/``CAN_CHANNEL``, without opening anything."""
    try:
        cfg = can.util.load_config(config=dict(kw))
    except (can.CanError, ValueError, OSError):
        return kw.get("interface"), kw.get("channel")
    iface, channel = cfg.get("interface"), cfg.get("channel")
    return (str(iface) if iface else None), (str(channel) if channel is not None else None)


def check_time_scale(k: float, kw: dict[str, Any]) -> None:
    """Refuse K != 1 on any bus that could be a real chair (raises AfcError)."""
    if k == 1.0:
        return
    iface, channel = resolved_bus(kw)
    if iface in SIMULATED_INTERFACES:
        return
    if iface == "socketcan" and channel is not None and channel.startswith("vcan"):
        return
    where = f"interface {iface or '(none)'}" + (f", channel {channel}" if channel else "")
    raise AfcError(
        f"--time-scale {k:g} is a testing aid and is refused on {where}: it is allowed only "
        "on -i virtual, -i udp_multicast or a SocketCAN vcan* channel, never on a real chair"
    )


def clock_for(k: float) -> Clock:
    """The node's clock: real time at K = 1, a ScaledClock otherwise."""
    return MonotonicClock() if k == 1.0 else ScaledClock(k)
