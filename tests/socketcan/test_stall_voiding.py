"""The socketcan tier's rule for voiding a scenario run (``vcan_runner.run_scenario``),
checked on the host with made-up recordings: it decides what a CI run counts as a failure,
so it must be able to tell a stalled machine from a slow node.

The documented rule, stated here, not imported: a controller stop on a timing reason (stale
sensor, drive or command, overrun, plant fault) voids the run when the stall witness saw the
VM stand still for at least 2 control periods x K (2 x 10 ms x K) ending no more than
0.5 s x K before the stop appears on the bus, or 0.1 s after it; at most 3 runs.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from afc_embedded.runtime.lifecycle import NodeState, StopReason
from tests.socketcan import vcan_runner as vr

K = 6.0
T_TRIP = 1000.0


def _status(ts: float, state: NodeState, reason: StopReason) -> vr.Frame:
    msg = vr.dbc().get_message_by_name("ControllerStatus")
    data = msg.encode(
        {
            "E2E_CRC": 0,
            "E2E_Counter": 0,
            "NodeState": int(state),
            "ActiveController": 0,
            "StopReason": int(reason),
            "E2EErrors": 0,
            "Overruns": 0,
            "LawFallbacks": 0,
            "LastCycleTime": 0.0,
        }
    )
    return vr.Frame(ts, msg.frame_id, bytes(data), "")


def _trip_at(reason: StopReason, t: float = T_TRIP) -> list[vr.Frame]:
    run = [_status(t - 1.0 + 0.06 * i, NodeState.RUNNING, StopReason.NONE) for i in range(10)]
    stop = [_status(t + 0.06 * i, NodeState.SAFE_STOP, reason) for i in range(5)]
    return run + stop


def _log(tmp_path: Path, stalls: list[tuple[float, float]]) -> Path:
    p = tmp_path / "stalls.log"
    lines = ["# stall witness"] + [f"{end:.6f} {gap:.6f}" for end, gap in stalls]
    p.write_text("\n".join(lines) + "\n")
    return p


Witness = Callable[[list[tuple[float, float]]], None]


@pytest.fixture
def witness(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Witness:
    def use(stalls: list[tuple[float, float]]) -> None:
        monkeypatch.setattr(vr, "STALL_LOG", _log(tmp_path, stalls))

    return use


def explained(frames: list[vr.Frame]) -> str | None:
    return vr.timing_trip_explained(frames, K, -1e12, 1e12)


def test_an_overrun_right_after_a_long_stall_is_the_machines(witness: Witness) -> None:
    witness([(T_TRIP - 0.05, 0.200)])
    why = explained(_trip_at(StopReason.OVERRUN))
    assert why is not None and "OVERRUN" in why and "200 ms" in why


def test_a_stall_shorter_than_two_periods_x_k_explains_nothing(witness: Witness) -> None:
    witness([(T_TRIP - 0.05, 0.115)])  # 2 x 10 ms x 6 = 120 ms
    assert explained(_trip_at(StopReason.OVERRUN)) is None
    witness([(T_TRIP - 0.05, 0.121)])
    assert explained(_trip_at(StopReason.OVERRUN)) is not None


def test_a_stall_long_before_the_trip_explains_nothing(witness: Witness) -> None:
    witness([(T_TRIP - 0.5 * K - 0.05, 0.300)])  # ended 3.05 s before: outside 0.5 s x 6
    assert explained(_trip_at(StopReason.ENCODER_STALE)) is None
    witness([(T_TRIP - 0.5 * K + 0.05, 0.300)])
    assert explained(_trip_at(StopReason.ENCODER_STALE)) is not None


def test_a_stall_after_the_trip_explains_nothing(witness: Witness) -> None:
    witness([(T_TRIP + 0.2, 0.300)])
    assert explained(_trip_at(StopReason.OVERRUN)) is None


@pytest.mark.parametrize(
    "reason",
    [
        StopReason.DRIVE_COMMAND_LOST,
        StopReason.ENCODER_STALE,
        StopReason.GYRO_STALE,
        StopReason.OVERRUN,
        StopReason.DRIVE_LOST,
        StopReason.PLANT_FAULT,
    ],
)
def test_every_timing_reason_can_be_the_machines(witness: Witness, reason: StopReason) -> None:
    witness([(T_TRIP - 0.05, 0.300)])
    assert explained(_trip_at(reason)) is not None


@pytest.mark.parametrize(
    "reason",
    [
        StopReason.STOP_REQUEST,
        StopReason.NOT_FINITE,
        StopReason.BUS_ERROR,
        StopReason.PLAUSIBILITY,
        StopReason.TRAJECTORY_DONE,
        StopReason.ENCODER_IMPLAUSIBLE,
    ],
)
def test_a_stop_no_stall_can_cause_is_never_voided(witness: Witness, reason: StopReason) -> None:
    witness([(T_TRIP - 0.05, 0.300)])
    assert explained(_trip_at(reason)) is None


def test_no_trip_no_void(witness: Witness) -> None:
    witness([(T_TRIP - 0.05, 0.300)])
    frames = [_status(T_TRIP + 0.06 * i, NodeState.RUNNING, StopReason.NONE) for i in range(20)]
    assert explained(frames) is None


def test_a_later_explained_trip_is_found_past_an_unexplained_one(witness: Witness) -> None:
    # A plant killed on purpose (ENCODER_STALE, no stall), later a stall-caused OVERRUN.
    witness([(T_TRIP + 50.0 - 0.05, 0.250)])
    frames = _trip_at(StopReason.ENCODER_STALE) + _trip_at(StopReason.OVERRUN, T_TRIP + 50.0)
    why = explained(frames)
    assert why is not None and "OVERRUN" in why


def test_the_window_bounds_are_respected(witness: Witness) -> None:
    witness([(T_TRIP - 0.05, 0.300)])
    frames = _trip_at(StopReason.OVERRUN)
    assert vr.timing_trip_explained(frames, K, T_TRIP + 1.0, T_TRIP + 2.0) is None
    assert vr.timing_trip_explained(frames, K, T_TRIP - 2.0, T_TRIP + 0.01) is not None


def test_a_voided_run_runs_again_and_the_first_good_run_counts() -> None:
    runs: list[int] = []

    def attempt(n: int) -> int:
        runs.append(n)
        if n < 3:
            raise vr.VoidedByStallError(f"stall {n}")
        return 10 * n

    assert vr.run_scenario("x", attempt) == 30
    assert runs == [1, 2, 3]


def test_three_voided_runs_fail_and_name_each_stall() -> None:
    def attempt(n: int) -> int:
        raise vr.VoidedByStallError(f"stall {n}")

    with pytest.raises(AssertionError, match=r"stall 1.*stall 2.*stall 3"):
        vr.run_scenario("x", attempt)


def test_a_failure_that_is_not_a_void_is_not_retried() -> None:
    runs: list[int] = []

    def attempt(n: int) -> int:
        runs.append(n)
        raise AssertionError("the node was wrong")

    with pytest.raises(AssertionError, match="the node was wrong"):
        vr.run_scenario("x", attempt)
    assert runs == [1]


def test_the_witness_log_is_read_by_window_and_length(tmp_path: Path) -> None:
    p = _log(tmp_path, [(10.0, 0.04), (20.0, 0.15), (30.0, 0.25)])
    assert vr.vm_stalls(path=p) == [(10.0, 0.04), (20.0, 0.15), (30.0, 0.25)]
    assert vr.vm_stalls(15.0, 35.0, 0.2, path=p) == [(30.0, 0.25)]
    assert vr.vm_stalls(path=tmp_path / "missing.log") == []


def test_the_calibration_takes_witnessed_stall_time_out_of_an_activation() -> None:
    from tests.socketcan.calibrate import node_worst_s, stall_overlap_s

    # A stall (end 10.15, length 0.1) covering [10.05, 10.15] of an activation [10.0, 10.2].
    assert stall_overlap_s(10.0, 10.2, [(10.15, 0.1)]) == pytest.approx(0.1)
    assert stall_overlap_s(10.0, 10.2, [(10.05, 0.1)]) == pytest.approx(0.05)  # half inside
    assert stall_overlap_s(10.0, 10.2, [(9.9, 0.1)]) == 0.0  # before it
    acts = [(0.143, 10.0, 10.2), (0.040, 20.0, 20.04)]
    # Without a witnessed stall the 143 ms activation counts whole ...
    assert node_worst_s(acts, []) == pytest.approx(0.143)
    # ... with 120 ms of it witnessed, 23 ms are the node's, and the 40 ms one is the worst.
    assert node_worst_s(acts, [(10.17, 0.12)]) == pytest.approx(0.040)
    assert node_worst_s([], []) == 0.0
