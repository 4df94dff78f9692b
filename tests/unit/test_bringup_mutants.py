"""The listen-only bring-up report of ``afc-controller --check`` (``runtime/bringup.py``,
docs/hil.md section 3): each stream's measured rate against its cycle time (OK within +-20 %),
"none, as expected" for the PDOs of CANopen drives not yet started, each drive's heartbeat and
state, which must be not enabled; a FAIL line makes the command exit 1."""

from __future__ import annotations

import can
import pytest

from afc_embedded.drives.base import DriveAdapter, DriveCommandTick, DriveHealth, WheelSample
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.bringup import FrameCounter, Stream, Verdict, rate_verdict, report

TPDO1 = 0x183  # a CANopen drive's TPDO1 (node 3)


class SilentDrive(DriveAdapter):
    """A drive whose TPDO1 cannot come before the NMT start, with one heartbeat, not enabled."""

    def take_samples(self) -> list[WheelSample]:
        return []

    def commands(self, tick: DriveCommandTick) -> list[can.Message]:
        return []

    def streams(self) -> dict[int, tuple[str, float]]:
        return {TPDO1: ("TPDO1 node 3", 0.010)}

    def silent_until_started(self) -> dict[int, str]:
        return {TPDO1: "node 3 is NMT PRE-OPERATIONAL: no PDOs before NMT start"}

    def health(self, now_ns: int) -> list[DriveHealth]:
        return [DriveHealth("left", 3, True, False, "SWITCH ON DISABLED", 0)]


# DriveCommand: a 20 ms cycle (50/s); 5 s of listening.
DRIVE_COMMAND = Stream(0x010, "DriveCommand", 0.020)


@pytest.mark.parametrize(
    ("count", "ok"),
    [
        (250, True),  # 50/s: nominal
        (201, True),  # 40.2/s: within 20 %
        (299, True),  # 59.8/s
        (125, False),  # 25/s: half the rate
        (190, False),  # 38/s: 24 % slow
        (310, False),  # 62/s: 24 % fast
        (500, False),  # 100/s: twice the rate
    ],
)
def test_a_stream_rate_is_ok_within_20_percent_of_its_cycle(count: int, ok: bool) -> None:
    v = rate_verdict(DRIVE_COMMAND, count, 5.0)
    assert v.ok is ok, v.line()
    assert f"{count / 5.0:.1f}/s against 50.0/s nominal" in v.text


@pytest.mark.parametrize(("count", "ok"), [(5, True), (2, False), (9, False)])
def test_a_one_second_stream_is_judged_by_its_rate_too(count: int, ok: bool) -> None:
    v = rate_verdict(Stream(0x703, "heartbeat node 3", 1.0), count, 5.0)
    assert v.ok is ok, v.line()


def test_a_stream_without_a_cycle_time_only_needs_to_be_there() -> None:
    # A CANopen drive whose producer heartbeat time is 0: no nominal rate.
    stream = Stream(0x703, "heartbeat node 3", 0.0)
    assert rate_verdict(stream, 12, 5.0).ok
    silent = rate_verdict(stream, 0, 5.0)
    assert not silent.ok
    assert silent.text.startswith("no frames in 5.0 s")


def _report() -> dict[str, Verdict]:
    codec = WheelchairCodec.from_dbc()
    return {v.item: v for v in report(codec, SilentDrive(), FrameCounter(), 5.0, 0)}


def test_pdos_before_the_nmt_start_are_none_as_expected() -> None:
    v = _report()["TPDO1 node 3 (0x183)"]
    assert v.ok
    assert v.text.startswith("none, as expected")


def test_a_drive_heartbeat_reports_its_state_not_enabled() -> None:
    v = _report()["drive left (node 3)"]
    assert v.ok
    assert v.text == "heartbeat, not enabled: SWITCH ON DISABLED"
