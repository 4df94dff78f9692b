"""The bounded receive loop every node shares (``runtime/receive.py``), frame by frame.

The documented behaviour: at most 256 frames per activation, in arrival order; other nodes'
ids skipped before decode (error frames never); the tap sees every frame read; a drive
adapter's own protocol sees each frame first and may consume it; error frames go to the
bus-health callback instead (and are still classified by the codec); a receive failure ends
the read with the frames before it kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast

import can
import pytest

from afc_embedded.protocol.codec import UNKNOWN_NAME, FrameClass, WheelchairCodec
from afc_embedded.runtime.receive import Drained, drain


class _Bus:
    """recv(timeout=0) from a list; ``fail_at``: raise a CanError at that read."""

    def __init__(self, frames: list[can.Message], fail_at: int | None = None) -> None:
        self.frames = list(frames)
        self.reads = 0
        self.fail_at = fail_at

    def recv(self, timeout: float | None = None) -> can.Message | None:
        assert timeout == 0.0  # never blocks
        self.reads += 1
        if self.fail_at is not None and self.reads == self.fail_at:
            raise can.CanOperationError("bus gone")
        return self.frames.pop(0) if self.frames else None


@dataclass
class _Counters:
    frames_received: int = 0
    frames_foreign: int = 0


TX = WheelchairCodec.from_dbc()


def _drain(bus: _Bus, *args: Any) -> Drained:
    return drain(cast(can.BusABC, bus), *args)


def _gyro(rate: float) -> can.Message:
    return TX.encode("ImuYawRate", {"YawRate": rate})


def _truth() -> can.Message:  # a message the controller does not consume
    return TX.encode("SimTruth", {"TruthX": 1.0, "TruthY": 2.0, "TruthHeading": 0.5})


def _error_frame(arbitration_id: int) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, is_error_frame=True, is_extended_id=False)


def _rx() -> tuple[WheelchairCodec, frozenset[int]]:
    codec = WheelchairCodec.from_dbc()
    return codec, codec.foreign_ids(["ImuYawRate"])


def test_accepted_frames_in_arrival_order_and_every_read_counted() -> None:
    codec, foreign = _rx()
    frames = [_gyro(0.1), _gyro(0.2), _gyro(0.3)]
    c = _Counters()
    got = _drain(_Bus(frames), codec, foreign, c)
    assert [d.signals["YawRate"] for d in got.accepted] == pytest.approx([0.1, 0.2, 0.3], abs=1e-3)
    assert all(d.accepted and d.name == "ImuYawRate" for d in got.accepted)
    assert c.frames_received == 3 and c.frames_foreign == 0
    assert got.error is None and not got.full


def test_rejected_frames_are_not_returned() -> None:
    codec, foreign = _rx()
    good = _gyro(0.1)
    bad = _gyro(0.2)
    bad.data[0] ^= 0xFF  # CRC broken
    c = _Counters()
    got = _drain(_Bus([bad, good]), codec, foreign, c)
    assert len(got.accepted) == 1 and got.accepted[0].signals["YawRate"] == pytest.approx(
        0.1, abs=1e-3
    )
    assert codec.counters[("ImuYawRate", FrameClass.WRONG_CRC)] == 1
    assert c.frames_received == 2


def test_other_nodes_ids_are_skipped_before_decode() -> None:
    codec, foreign = _rx()
    c = _Counters()
    got = _drain(_Bus([_truth(), _gyro(0.1), _truth()]), codec, foreign, c)
    assert [d.name for d in got.accepted] == ["ImuYawRate"]
    assert c.frames_foreign == 2 and c.frames_received == 3
    # Never decoded: the codec has no count at all for SimTruth (its E2E state untouched).
    assert not any(name == "SimTruth" for name, _ in codec.counters)


def test_an_error_frame_with_a_foreign_id_is_still_classified() -> None:
    codec, _ = _rx()
    err = _error_frame(TX.frame_id("SimTruth"))
    foreign = frozenset({err.arbitration_id})
    c = _Counters()
    got = _drain(_Bus([err]), codec, foreign, c)
    assert got.accepted == []
    assert c.frames_foreign == 0
    assert codec.counters[(UNKNOWN_NAME, FrameClass.ERROR_FRAME)] == 1


def test_the_tap_sees_every_frame_read_even_foreign_and_consumed_ones() -> None:
    codec, foreign = _rx()
    seen: list[int] = []
    frames = [_truth(), _gyro(0.1), _error_frame(0x1)]
    _drain(_Bus(frames), codec, foreign, _Counters(), lambda m: seen.append(m.arbitration_id))
    assert seen == [f.arbitration_id for f in frames]


def test_intercept_sees_each_frame_first_and_true_consumes_it() -> None:
    codec, foreign = _rx()
    mine = can.Message(arbitration_id=0x701, is_extended_id=False, data=[5])  # a heartbeat
    looked: list[int] = []

    def intercept(m: can.Message) -> bool:
        looked.append(m.arbitration_id)
        return m.arbitration_id == 0x701

    c = _Counters()
    got = _drain(_Bus([mine, _gyro(0.1)]), codec, foreign, c, None, intercept)
    assert looked == [0x701, _gyro(0.0).arbitration_id]
    assert [d.name for d in got.accepted] == ["ImuYawRate"]
    # Consumed: neither decoded (no UNKNOWN_ID count) nor counted as foreign.
    assert codec.counters[(UNKNOWN_NAME, FrameClass.UNKNOWN_ID)] == 0
    assert c.frames_foreign == 0 and c.frames_received == 2


def test_without_intercept_an_unknown_id_is_decoded_and_counted() -> None:
    codec, foreign = _rx()
    mine = can.Message(arbitration_id=0x701, is_extended_id=False, data=[5])
    got = _drain(_Bus([mine]), codec, foreign, _Counters())
    assert got.accepted == []
    assert codec.counters[(UNKNOWN_NAME, FrameClass.UNKNOWN_ID)] == 1


def test_error_frames_go_to_on_error_not_to_intercept_and_are_still_counted() -> None:
    codec, foreign = _rx()
    errors: list[can.Message] = []
    looked: list[can.Message] = []
    err = _error_frame(0x4)

    def intercept(m: can.Message) -> bool:
        looked.append(m)
        return True  # would consume anything it is shown

    _drain(_Bus([err, _gyro(0.1)]), codec, foreign, _Counters(), None, intercept, errors.append)
    assert errors == [err]
    assert [m.is_error_frame for m in looked] == [False]  # only the gyro frame
    assert codec.counters[(UNKNOWN_NAME, FrameClass.ERROR_FRAME)] == 1


def test_on_error_alone_sees_error_frames_only() -> None:
    codec, foreign = _rx()
    errors: list[can.Message] = []
    err = _error_frame(0x4)
    got = _drain(
        _Bus([_gyro(0.1), err, _gyro(0.2)]), codec, foreign, _Counters(), None, None, errors.append
    )
    assert errors == [err]
    assert len(got.accepted) == 2


def test_without_on_error_intercept_sees_error_frames_too() -> None:
    # The jog and the simulated drives pass only ``intercept``: it gets every frame.
    codec, foreign = _rx()
    looked: list[bool] = []
    _drain(
        _Bus([_error_frame(0x4)]),
        codec,
        foreign,
        _Counters(),
        None,
        lambda m: bool(looked.append(m.is_error_frame)),  # type: ignore[func-returns-value]
    )
    assert looked == [True]


def test_a_receive_failure_ends_the_read_and_keeps_the_frames_before_it() -> None:
    codec, foreign = _rx()
    bus = _Bus([_gyro(0.1), _gyro(0.2), _gyro(0.3)], fail_at=3)
    c = _Counters()
    got = _drain(bus, codec, foreign, c)
    assert isinstance(got.error, can.CanError)
    assert len(got.accepted) == 2 and c.frames_received == 2
    assert not got.full
    assert bus.frames and bus.reads == 3  # the third frame was never read


@pytest.mark.parametrize("exc", [OSError(105, "No buffer space"), ValueError("bad frame")])
def test_os_and_value_errors_also_end_the_read(exc: Exception) -> None:
    codec, foreign = _rx()

    class Failing(_Bus):
        def recv(self, timeout: float | None = None) -> can.Message | None:
            raise exc

    got = _drain(Failing([]), codec, foreign, _Counters())
    assert got.error is exc and got.accepted == []


def test_at_most_256_frames_per_activation_and_the_rest_stays_queued() -> None:
    codec, foreign = _rx()
    frames = [_gyro(0.001 * (i % 100)) for i in range(300)]
    bus = _Bus(frames)
    c = _Counters()
    got = _drain(bus, codec, foreign, c)
    assert c.frames_received == 256
    assert got.full
    assert len(bus.frames) == 300 - 256
    got2 = _drain(bus, codec, foreign, c)
    assert not got2.full and c.frames_received == 300


def test_exactly_256_queued_frames_read_as_full() -> None:
    # The bound is on reads: 256 frames fill it even if the queue is then empty.
    codec, foreign = _rx()
    bus = _Bus([_gyro(0.0) for _ in range(256)])
    got = _drain(bus, codec, foreign, _Counters())
    assert got.full and bus.reads == 256
    bus255 = _Bus([_gyro(0.0) for _ in range(255)])
    got = _drain(bus255, codec, foreign, _Counters())
    assert not got.full and bus255.reads == 256  # 255 frames, then the empty read
