"""One controlled stop for every stop cause that leaves the encoders valid: the configured
deceleration on the chair's TRUE speed (the plant's state), then BRAKE at standstill or at
the ramp's time bound. Lock-step."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import can
import pytest

from afc_embedded.runtime.lifecycle import NodeState, StopReason
from sim_plant.model import true_body_rates

from .conftest import T_NS, Rig

RigFactory = Callable[..., Rig]
DECEL = 1.0  # m/s^2, the documented default safe_stop_decel_mps2


@pytest.fixture
def rig(rig_factory: RigFactory) -> Rig:
    return rig_factory(record=False)  # long runs: no frame log


def _true_speed(rig: Rig) -> float:
    s = rig.plant.state
    v, _ = true_body_rates(rig.plant.params, s, rig.plant.faults.effects(s.t_s, s))
    return v


def _trace(rig: Rig, seconds: float) -> list[tuple[int, float, int]]:
    """(time, true speed, mode of the last MotorCommand sent) once per control period."""
    out: list[tuple[int, float, int]] = []
    last = [-1]
    mode = [1]
    mid = rig.controller.codec.frame_id("MotorCommand")

    def tap(m: can.Message) -> None:
        if m.arbitration_id == mid:
            mode[0] = int(rig.recorder.decode_raw(m)["Mode"])

    rig.controller.frame_tap = tap

    def watch(t: int) -> None:
        if t % T_NS == 0 and t != last[0]:
            last[0] = t
            out.append((t, _true_speed(rig), mode[0]))

    rig.run_for(seconds, on_tick=watch)
    return out


def _peak_decel(trace: list[tuple[int, float, int]], window: int = 5) -> float:
    """Largest mean deceleration over ``window`` periods (50 ms) while commands ramp."""
    peak = 0.0
    for i in range(len(trace) - window):
        (t0, v0, m0), (t1, v1, _) = trace[i], trace[i + window]
        if m0 == 1:  # VOLTAGE: the ramp itself, not the final brake from standstill
            peak = max(peak, (v0 - v1) / ((t1 - t0) / 1e9))
    return peak


def _at_full_speed(rig: Rig) -> None:
    """Drive the circuit to its fastest stretch (planned top speed 0.37 m/s, near 50 s)."""
    rig.arm()
    assert rig.run_until(lambda: _true_speed(rig) > 0.36, 60.0)


def _check_ramp(rig: Rig, trace: list[tuple[int, float, int]], t_stop: int) -> None:
    peak = _peak_decel(trace)
    assert peak <= DECEL * 1.10, f"true deceleration {peak:.3f} m/s^2"
    assert peak >= DECEL * 0.5, f"no ramp at all? {peak:.3f} m/s^2"
    first_brake = next(i for i, (_, _, m) in enumerate(trace) if m == 0)
    t_brake, v_brake, _ = trace[first_brake]
    v0 = trace[0][1]
    bound_ns = round((v0 / DECEL + 0.3) * 1e9)
    # BRAKE only at standstill (0.1 rad/s on the wheel is 0.03 m/s) or at the time bound.
    assert abs(v_brake) < 0.035 or t_brake - t_stop >= bound_ns, (v_brake, t_brake - t_stop)
    assert all(m == 0 for _, _, m in trace[first_brake:])
    # The ramp lasted about v0 / decel: not cut short.
    assert t_brake - t_stop >= 0.8 * v0 / DECEL * 1e9


def test_release_at_full_speed_ramps_at_the_configured_deceleration(rig: Rig) -> None:
    _at_full_speed(rig)
    t_stop = rig.now_ns
    rig.supervisor.run = False  # the normal way to stop a chair
    trace = _trace(rig, 1.5)
    # The debounced release took the node to DISARMED during the ramp: it did not cut it.
    assert rig.state() is NodeState.DISARMED
    _check_ramp(rig, trace, t_stop)
    assert abs(_true_speed(rig)) < 0.01


def test_stop_request_ramps_the_same_way(rig: Rig) -> None:
    _at_full_speed(rig)
    t_stop = rig.now_ns
    rig.supervisor.stop = True
    trace = _trace(rig, 1.5)
    lc = rig.controller.lifecycle
    assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.STOP_REQUEST)
    _check_ramp(rig, trace, t_stop)


def test_drive_stream_lost_ramps(rig: Rig) -> None:
    _at_full_speed(rig)
    rig.supervisor.silent = True
    t0 = rig.now_ns
    assert rig.run_until(lambda: rig.state() is not NodeState.RUNNING, 0.2)
    assert rig.controller.lifecycle.reason is StopReason.DRIVE_COMMAND_LOST
    trace = _trace(rig, 1.5)
    _check_ramp(rig, trace, trace[0][0] - T_NS)
    assert rig.now_ns > t0


def test_no_re_arm_while_the_ramp_runs(rig: Rig) -> None:
    _at_full_speed(rig)
    rig.supervisor.run = False
    rig.run_for(0.1)  # DISARMED (debounced release), ramp still running
    assert rig.state() is NodeState.DISARMED
    rig.supervisor.run = True
    rig.run_for(0.1)
    assert rig.state() is NodeState.DISARMED  # the chair is still moving: not yet
    assert rig.run_until(lambda: rig.state() is NodeState.RUNNING, 1.0)
    assert abs(_true_speed(rig)) < 0.05


def test_ramp_brakes_at_its_time_bound_whatever_the_encoders_say(
    rig: Rig, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An inner loop that keeps driving (as on a slope, or with a wrong encoder sign): the
    encoders never show a standstill, and the ramp must still end in BRAKE at
    v0 / decel + 0.3 s."""
    _at_full_speed(rig)

    def runaway_hold(s: Any, targets: Any, wheels: Any) -> Any:
        return s, (6.0, 6.0)

    monkeypatch.setattr(rig.controller.cascade, "hold", runaway_hold)
    v0 = _true_speed(rig)
    w0 = max(abs(rig.controller.odometry.wheel_left_radps),
             abs(rig.controller.odometry.wheel_right_radps))  # fmt: skip
    t_stop = rig.now_ns
    rig.supervisor.stop = True
    trace = _trace(rig, 2.0)
    first_brake = next(t for t, _, m in trace if m == 0)
    bound_ns = (w0 * 0.30 / DECEL + 0.3) * 1e9
    # The stop is seen with the next DriveCommand (20 ms period), and BRAKE goes out on the
    # first 10 ms tick at or past the bound: never before it, at most 20 + 10 ms after.
    late_ns = first_brake - t_stop - bound_ns
    assert -T_NS < late_ns <= 20_000_000 + T_NS, (first_brake - t_stop, bound_ns)
    assert v0 > 0.35


def test_trajectory_end_while_moving_is_a_controlled_stop(
    rig: Rig, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The end of the reference (here forced at full speed by a shortened duration and no
    end hold) disarms through the same ramp, not an instant brake."""
    _at_full_speed(rig)
    ctrl = rig.controller
    monkeypatch.setattr(ctrl.trajectory, "duration_s", 0.0)
    monkeypatch.setattr(
        ctrl, "cfg", replace(ctrl.cfg, safety=replace(ctrl.cfg.safety, end_hold_s=0.0))
    )
    t_stop = rig.now_ns
    trace = _trace(rig, 1.5)
    lc = ctrl.lifecycle
    assert (lc.state, lc.reason) == (NodeState.DISARMED, StopReason.TRAJECTORY_DONE)
    _check_ramp(rig, trace, t_stop)


def test_an_encoder_that_lies_during_the_ramp_ends_it_in_brake(rig: Rig) -> None:
    _at_full_speed(rig)
    rig.supervisor.stop = True
    rig.run_for(0.1)
    assert rig.controller._ramp is not None  # ramping
    # The right encoder freezes mid-ramp: its speed drops to 0 in one period.
    from sim_plant.faults import FaultSpec, FaultType, Wheel

    rig.plant.faults = rig.plant.faults.with_fault(
        FaultSpec(type=FaultType.ENCODER_STUCK, wheel=Wheel.RIGHT, onset_s=rig.plant.t_s)
    )
    trace = _trace(rig, 0.05)
    assert rig.controller._ramp is None
    assert trace[-1][2] == 0  # BRAKE
