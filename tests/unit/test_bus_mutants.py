"""Opening the bus: the ``--help`` text of the bus options, and the SocketCAN hints of a
failed open (bus.py: "one-line errors"). Each test kills mutants that survived the run."""

from __future__ import annotations

import argparse
from typing import Any

import can
import pytest

from afc_embedded.errors import BusOpenError
from afc_embedded.runtime.bus import add_bus_arguments, open_bus

NO_SOCKETCAN = (
    "; this kernel has no SocketCAN: run through scripts/vcan-run, or use "
    "-i virtual / -i udp_multicast"
)


def _no_vcan(ch: str) -> str:
    return (
        f"; {ch} does not exist: sudo modprobe vcan && sudo ip link add dev {ch} type vcan"
        f" && sudo ip link set up {ch}"
    )


def _failing_bus(monkeypatch: pytest.MonkeyPatch, exc: Exception) -> None:
    def fail(**kw: Any) -> None:
        raise exc

    monkeypatch.setattr(can, "Bus", fail)


def test_help_names_the_group_and_teaches_every_bus_option() -> None:
    p = argparse.ArgumentParser(prog="afc-controller")
    add_bus_arguments(p)
    text = p.format_help()
    assert "CAN bus (python-can conventions):" in text.splitlines()
    flat = " ".join(text.split())  # argparse wraps to the terminal width
    for expected in (
        "--bus IFACE SocketCAN network interface, e.g. vcan0 or can0 "
        "(same as -i socketcan -c IFACE)",
        " python-can interface name: socketcan, virtual, udp_multicast, pcan, kvaser, slcan, "
        "... (default: python-can config / $CAN_INTERFACE)",
        " channel of that interface (default: python-can config / $CAN_CHANNEL)",
        " bit rate in bit/s, where the interface sets it",
    ):
        assert expected in flat


@pytest.mark.parametrize(
    ("exc", "hint"),
    [
        # the errno alone decides: a strerror in another language still gets the hint
        (OSError(97, "Adressfamilie wird nicht unterstuetzt"), NO_SOCKETCAN),
        (OSError(19, "Kein passendes Geraet gefunden"), _no_vcan("can1")),
        (OSError(98, "Address already in use"), ""),
        (OSError(20, "Not a directory"), ""),
    ],
)
def test_socketcan_hint_follows_the_errno(
    monkeypatch: pytest.MonkeyPatch, exc: OSError, hint: str
) -> None:
    _failing_bus(monkeypatch, exc)
    with pytest.raises(BusOpenError) as info:
        open_bus({"interface": "socketcan", "channel": "can1"})
    assert str(info.value) == (
        f"cannot open CAN bus (interface=socketcan, channel=can1): {exc}{hint}"
    )


def test_hint_without_a_channel_names_vcan0(monkeypatch: pytest.MonkeyPatch) -> None:
    _failing_bus(monkeypatch, OSError(19, "No such device"))
    with pytest.raises(BusOpenError) as info:
        open_bus({"interface": "socketcan"})  # the channel from python-can's config
    assert str(info.value).endswith(_no_vcan("vcan0"))


@pytest.mark.parametrize("exc", [ValueError("bad bitrate"), can.CanInitializationError("x")])
def test_socketcan_failure_without_an_errno_is_still_a_one_line_error(
    monkeypatch: pytest.MonkeyPatch, exc: Exception
) -> None:
    _failing_bus(monkeypatch, exc)
    with pytest.raises(BusOpenError) as info:
        open_bus({"interface": "socketcan", "channel": "vcan0"})
    assert str(info.value) == f"cannot open CAN bus (interface=socketcan, channel=vcan0): {exc}"
