"""``--time-scale K``'s documented behaviour, pinned where mutation testing found it unchecked.

README ("Slower than real time") and the docstrings of ``afc_embedded/runtime/time_scale.py``:
K is a finite number from 1 to 100, default 1, on all three commands; the option is a testing
aid, never for a real chair, and K != 1 is refused unless the bus, as python-can resolves it
from the arguments, its configuration file and CAN_INTERFACE/CAN_CHANNEL, is the ``virtual``
or ``udp_multicast`` interface or a SocketCAN ``vcan*`` channel.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import pytest

from afc_embedded.cli import controller as controller_cli
from afc_embedded.cli import supervisor as supervisor_cli
from afc_embedded.errors import AfcError
from afc_embedded.runtime.time_scale import (
    add_time_scale_argument,
    check_time_scale,
    resolved_bus,
    time_scale,
)
from sim_plant import cli as plant_cli

PARSERS: list[Callable[[], argparse.ArgumentParser]] = [
    controller_cli.build_parser,
    plant_cli.build_parser,
    supervisor_cli.build_parser,
]


@pytest.mark.parametrize(("text", "k"), [("1", 1.0), ("1.0", 1.0), ("1.5", 1.5), ("100", 100.0)])
def test_k_from_1_to_100_inclusive_is_accepted(text: str, k: float) -> None:
    assert time_scale(text) == k


@pytest.mark.parametrize("text", ["0.999", "100.5"])
def test_k_just_outside_1_to_100_is_refused(text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError):
        time_scale(text)


@pytest.mark.parametrize("build", PARSERS)
def test_default_time_scale_is_one_on_all_three_commands(
    build: Callable[[], argparse.ArgumentParser],
) -> None:
    assert build().parse_args([]).time_scale == 1.0


def test_default_time_scale_is_one() -> None:
    p = argparse.ArgumentParser()
    add_time_scale_argument(p)
    assert p.parse_args([]).time_scale == 1.0
    assert p.parse_args(["--time-scale", "3"]).time_scale == 3.0


def test_help_says_it_is_a_testing_aid_never_for_a_real_chair() -> None:
    p = argparse.ArgumentParser()
    add_time_scale_argument(p)
    text = " ".join(p.format_help().split()).lower()
    assert "testing aid, never for a real chair" in text
    assert "default 1" in text


@pytest.fixture
def clean_can_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> pytest.MonkeyPatch:
    """No python-can configuration from the environment or a ~/.canrc."""
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    return monkeypatch


def test_the_arguments_win_over_can_interface_and_can_channel(
    clean_can_env: pytest.MonkeyPatch,
) -> None:
    # -i virtual given while the environment names a real SocketCAN channel: python-can
    # opens the virtual bus, so K != 1 is allowed.
    clean_can_env.setenv("CAN_INTERFACE", "socketcan")
    clean_can_env.setenv("CAN_CHANNEL", "can0")
    kw = {"interface": "virtual", "channel": "x"}
    assert resolved_bus(kw) == ("virtual", "x")
    check_time_scale(3.0, kw)


def test_a_real_channel_in_the_arguments_is_refused_whatever_the_environment_says(
    clean_can_env: pytest.MonkeyPatch,
) -> None:
    # -i socketcan -c can0 (possibly a chair) while CAN_INTERFACE says virtual: refused.
    clean_can_env.setenv("CAN_INTERFACE", "virtual")
    kw = {"interface": "socketcan", "channel": "can0"}
    assert resolved_bus(kw) == ("socketcan", "can0")
    with pytest.raises(AfcError, match="refused"):
        check_time_scale(3.0, kw)


@pytest.mark.parametrize(
    "kw",
    [
        {"interface": "virtual", "channel": "x"},
        {"interface": "udp_multicast", "channel": "239.74.163.2"},
        {"interface": "socketcan", "channel": "vcan0"},
    ],
)
def test_a_simulated_bus_is_allowed_when_python_can_cannot_resolve_its_configuration(
    clean_can_env: pytest.MonkeyPatch, kw: dict[str, str]
) -> None:
    # A bad value elsewhere in python-can's configuration (a non-numeric port) makes its
    # resolution fail: the bus named by the arguments is then what counts.
    clean_can_env.setenv("CAN_CONFIG", '{"port": "abc"}')
    assert resolved_bus(kw) == (kw["interface"], kw["channel"])
    check_time_scale(3.0, kw)


def test_a_real_bus_is_refused_when_python_can_cannot_resolve_its_configuration(
    clean_can_env: pytest.MonkeyPatch,
) -> None:
    clean_can_env.setenv("CAN_CONFIG", '{"port": "abc"}')
    with pytest.raises(AfcError, match="refused"):
        check_time_scale(3.0, {"interface": "socketcan", "channel": "can0"})
