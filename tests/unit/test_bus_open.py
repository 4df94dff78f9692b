"""Opening the CAN bus from the command line: ``--bus`` shorthand, filters, one-line errors."""

from __future__ import annotations

import argparse
from typing import Any

import can
import pytest

from afc_embedded.errors import BusOpenError
from afc_embedded.runtime.bus import add_bus_arguments, bus_kwargs, describe, open_bus


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_bus_arguments(p)
    return p.parse_args(list(argv))


def test_bus_shorthand_means_socketcan_on_that_interface() -> None:
    assert bus_kwargs(_args("--bus", "vcan0")) == {"interface": "socketcan", "channel": "vcan0"}
    # -i socketcan beside --bus says the same thing twice: accepted
    assert bus_kwargs(_args("--bus", "can0", "-i", "socketcan")) == {
        "interface": "socketcan",
        "channel": "can0",
    }


def test_bus_shorthand_with_another_interface_is_refused_by_name() -> None:
    with pytest.raises(BusOpenError, match=r"--bus vcan0 means SocketCAN.*-i virtual"):
        bus_kwargs(_args("--bus", "vcan0", "-i", "virtual"))


def test_interface_channel_and_bitrate_pass_through_and_defaults_stay_unset() -> None:
    assert bus_kwargs(_args()) == {}  # python-can's config file / environment decide
    assert bus_kwargs(_args("-i", "virtual")) == {"interface": "virtual"}
    assert bus_kwargs(_args("-c", "x")) == {"channel": "x"}
    assert bus_kwargs(_args("-i", "udp_multicast", "-c", "ch", "-b", "500000")) == {
        "interface": "udp_multicast",
        "channel": "ch",
        "bitrate": 500000,
    }
    assert bus_kwargs(_args("--bus", "can0", "-b", "250000"))["bitrate"] == 250000


def test_open_bus_gives_kernel_filters_to_socketcan_only(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[dict[str, Any]] = []

    def fake_bus(**kw: Any) -> str:
        seen.append(kw)
        return "bus"

    monkeypatch.setattr(can, "Bus", fake_bus)
    filters = [{"can_id": 0x101, "can_mask": 0x7FF, "extended": False}]
    kw = {"interface": "socketcan", "channel": "vcan0"}
    assert open_bus(kw, filters) == "bus"  # type: ignore[comparison-overlap]
    assert seen[-1] == {**kw, "can_filters": filters}
    assert kw == {"interface": "socketcan", "channel": "vcan0"}  # the caller's dict unchanged
    open_bus({"interface": "virtual", "channel": "t"}, filters)
    assert "can_filters" not in seen[-1]  # software filters would end a timeout-0 read early
    open_bus({"interface": "socketcan", "channel": "vcan0"}, [])
    assert "can_filters" not in seen[-1]


def test_open_bus_works_on_the_virtual_bus() -> None:
    bus = open_bus({"interface": "virtual", "channel": "test_bus_open_virtual"})
    try:
        assert isinstance(bus, can.BusABC)
    finally:
        bus.shutdown()


@pytest.mark.parametrize(
    ("exc", "hint"),
    [
        (OSError(97, "Address family not supported by protocol"), "this kernel has no SocketCAN"),
        (OSError(19, "No such device"), "vcan7 does not exist: sudo modprobe vcan"),
        (OSError("Address family not supported by protocol"), "this kernel has no SocketCAN"),
        (OSError("No such device"), "vcan7 does not exist"),
    ],
)
def test_socketcan_failures_name_the_bus_and_say_what_to_do(
    monkeypatch: pytest.MonkeyPatch, exc: OSError, hint: str
) -> None:
    def fail(**kw: Any) -> None:
        raise exc

    monkeypatch.setattr(can, "Bus", fail)
    with pytest.raises(BusOpenError) as info:
        open_bus({"interface": "socketcan", "channel": "vcan7"})
    text = str(info.value)
    assert text.startswith("cannot open CAN bus (interface=socketcan, channel=vcan7): ")
    assert hint in text
    assert info.value.__cause__ is None and info.value.__suppress_context__


@pytest.mark.parametrize(
    "exc", [can.CanError("x"), ValueError("x"), ImportError("x"), NotImplementedError("x")]
)
def test_other_open_failures_are_one_line_errors_without_a_socketcan_hint(
    monkeypatch: pytest.MonkeyPatch, exc: Exception
) -> None:
    def fail(**kw: Any) -> None:
        raise exc

    monkeypatch.setattr(can, "Bus", fail)
    with pytest.raises(BusOpenError, match=r"^cannot open CAN bus \(interface=pcan\): x$"):
        open_bus({"interface": "pcan"})
    with pytest.raises(BusOpenError, match=r"^cannot open CAN bus \(python-can defaults\): x$"):
        open_bus({})
    # SocketCAN, but an errno with no known remedy: no hint
    monkeypatch.setattr(can, "Bus", lambda **kw: (_ for _ in ()).throw(OSError(1, "denied")))
    with pytest.raises(BusOpenError, match=r"\): \[Errno 1\] denied$"):
        open_bus({"interface": "socketcan", "channel": "can0"})


def test_describe_names_every_setting_or_the_defaults() -> None:
    assert describe({"interface": "socketcan", "channel": "vcan0"}) == (
        "interface=socketcan channel=vcan0"
    )
    assert describe({}) == "python-can defaults"
