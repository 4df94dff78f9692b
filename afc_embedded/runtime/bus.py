"""Opening a python-can bus the way python-can's own tools do, with one-line errors.

``--bus vcan0`` is shorthand for ``-i socketcan -c vcan0``. Without ``-i``/``-c`` python-can's
configuration file and the ``CAN_INTERFACE``/``CAN_CHANNEL`` environment variables decide.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from typing import Any

import can

from afc_embedded.errors import BusOpenError


def add_bus_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("CAN bus (python-can conventions)")
    g.add_argument(
        "--bus",
        metavar="IFACE",
        help="SocketCAN network interface, e.g. vcan0 or can0 (same as -i socketcan -c IFACE)",
    )
    g.add_argument(
        "-i",
        "--interface",
        help="python-can interface name: socketcan, virtual, "
        "udp_multicast, pcan, kvaser, slcan, ... (default: python-can config / $CAN_INTERFACE)",
    )
    g.add_argument(
        "-c",
        "--channel",
        help="channel of that interface (default: python-can config / $CAN_CHANNEL)",
    )
    g.add_argument(
        "-b", "--bitrate", type=int, help="bit rate in bit/s, where the interface sets it"
    )


def bus_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    kw: dict[str, Any] = {}
    if args.bus:
        if args.interface and args.interface != "socketcan":
            raise BusOpenError(
                f"--bus {args.bus} means SocketCAN; it cannot be combined with -i {args.interface}"
            )
        kw["interface"], kw["channel"] = "socketcan", args.bus
    else:
        if args.interface:
            kw["interface"] = args.interface
        if args.channel:
            kw["channel"] = args.channel
    if args.bitrate:
        kw["bitrate"] = args.bitrate
    return kw


def open_bus(
    kwargs: dict[str, Any], filters: Sequence[Mapping[str, Any]] | None = None
) -> can.BusABC:
    """Open the bus; on SocketCAN the receive filters go into the kernel."""
    kw = dict(kwargs)
    if kw.get("interface") == "socketcan" and filters:
        kw["can_filters"] = list(filters)
    try:
        bus = can.Bus(**kw)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as e:
        what = ", ".join(f"{k}={v}" for k, v in kwargs.items()) or "python-can defaults"
        raise BusOpenError(f"cannot open CAN bus ({what}): {e}{_hint(kw, e)}") from None
    return bus


def describe(kwargs: dict[str, Any]) -> str:
    return " ".join(f"{k}={v}" for k, v in kwargs.items()) or "python-can defaults"


def _hint(kw: dict[str, Any], e: Exception) -> str:
    """What to do about the two SocketCAN failures every new user meets."""
    if kw.get("interface") != "socketcan":
        return ""
    errno = getattr(e, "errno", None)
    text = str(e)
    if errno == 97 or "Address family not supported" in text:
        return ("; this kernel has no SocketCAN: run through scripts/vcan-run, or use "
                "-i virtual / -i udp_multicast")  # fmt: skip
    if errno == 19 or "No such device" in text:
        ch = kw.get("channel", "vcan0")
        return (f"; {ch} does not exist: sudo modprobe vcan && sudo ip link add dev {ch} "
                f"type vcan && sudo ip link set up {ch}")  # fmt: skip
    return ""
