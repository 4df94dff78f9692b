"""Behind a velocity drive (ODrive, CiA 402) the node sends wheel-speed targets, not volts:
the command-vs-motion check compares the commanded wheel speed with the measured one. A
stuck or sign-inverted encoder gives SAFE_STOP / ENCODER_IMPLAUSIBLE within 0.5 s of the
fault's onset, also without a gyro (where nothing else sees a slow wheel lie); the
fault-free circuit never trips it. Lock-step."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest

from afc_embedded.runtime import plausibility
from afc_embedded.runtime.lifecycle import NodeState, StopReason
from afc_embedded.runtime.plausibility import Verdict
from sim_plant.faults import FaultSpec, FaultType, Wheel
from sim_plant.model import true_body_rates

from .drive_rig import DriveRig
from .test_no_gyro_chair import _silence_gyro

KINDS = ("odrive", "cia402")
ARM_S = 0.5


def _true_speed(rig: DriveRig) -> float:
    p = rig.loop.plant
    v, _ = true_body_rates(p.params, p.state, p.faults.effects(p.state.t_s, p.state))
    return abs(v)


def _fault_at(rig: DriveRig, kind: FaultType, when: Callable[[], bool]) -> float:
    """Run until ``when()`` and inject the fault on the left encoder; the onset (plant
    time)."""
    rig.run_until(ARM_S + 0.1)
    assert rig.state() is NodeState.RUNNING
    while not when():
        rig.step()
    assert rig.state() is NodeState.RUNNING
    plant = rig.loop.plant
    onset = plant.state.t_s
    plant.faults = plant.faults.with_fault(FaultSpec(type=kind, wheel=Wheel.LEFT, onset_s=onset))
    return onset


@pytest.mark.parametrize("drive", KINDS)
@pytest.mark.parametrize("fault", [FaultType.ENCODER_STUCK, FaultType.ENCODER_INVERTED])
@pytest.mark.parametrize("onset_s", [0.8, 12.0])
def test_lying_encoder_behind_a_velocity_drive_stops_within_half_a_second(
    drive: str, fault: FaultType, onset_s: float
) -> None:
    rig = DriveRig(drive, arm_at_s=ARM_S)
    try:
        onset = _fault_at(rig, fault, lambda: rig.now_ns >= int((ARM_S + onset_s) * 1e9))
        peak = 0.0
        while rig.state() is NodeState.RUNNING and rig.loop.plant.state.t_s < onset + 1.0:
            rig.step()
            peak = max(peak, _true_speed(rig))
        lc = rig.controller.lifecycle
        assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.ENCODER_IMPLAUSIBLE)
        assert rig.loop.plant.state.t_s - onset <= 0.5
        assert peak < 0.5
    finally:
        rig.close()


@pytest.mark.parametrize("drive", KINDS)
@pytest.mark.parametrize("fault", [FaultType.ENCODER_STUCK, FaultType.ENCODER_INVERTED])
@pytest.mark.parametrize("creep_radps", [0.1, 0.2])
def test_without_a_gyro_the_command_vs_motion_check_is_what_stops_it(
    drive: str, fault: FaultType, creep_radps: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A chair without a gyro (``[drive] gyro = false``, no ImuYawRate on the bus), the
    fault while creeping (the left wheel at 0.1 or 0.2 rad/s, too slow for the acceleration
    bound): only the commanded-speed check can see it, STALLED for a stuck and REVERSED
    for an inverted encoder, within 0.5 s."""
    seen: list[Verdict] = []
    real = plausibility.check_sample

    def spy(*a: object) -> object:
        out = real(*a)  # type: ignore[arg-type]
        if out[1] is not Verdict.OK:
            seen.append(out[1])
        return out

    monkeypatch.setattr("afc_embedded.runtime.controller_node.check_sample", spy)
    rig = DriveRig(drive, arm_at_s=ARM_S, gyro=False)
    try:
        _silence_gyro(rig)
        o = rig.controller
        onset = _fault_at(rig, fault, lambda: o.odometry.wheel_left_radps >= creep_radps)
        while rig.state() is NodeState.RUNNING and rig.loop.plant.state.t_s < onset + 1.0:
            rig.step()
        assert rig.controller.lifecycle.reason is StopReason.ENCODER_IMPLAUSIBLE
        assert rig.loop.plant.state.t_s - onset <= 0.5
        want = Verdict.STALLED if fault is FaultType.ENCODER_STUCK else Verdict.REVERSED
        assert seen[:1] == [want], seen
    finally:
        rig.close()


@pytest.mark.parametrize("drive", KINDS)
def test_fault_free_circuit_with_a_velocity_drive_does_not_trip(drive: str, tmp_path: Path) -> None:
    from sim_plant.demo import main

    out = tmp_path / "r.json"
    assert main(["--drive", drive, "--json", str(out), "--no-plot", "-q"]) == 0
    r = json.loads(out.read_text())
    assert (r["final_state"], r["stop_reason"]) == ("DISARMED", "TRAJECTORY_DONE"), r
    assert r["plausibility_trips"] == 0
