"""Closed-loop tests written for surviving mutants of ``ControllerNode``: each pins a
behaviour docs/safety.md promises, with the documented value stated here. Lock-step."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import can
import pytest

from afc_embedded.runtime.lifecycle import NodeState, StopReason

from .conftest import T_NS, Rig

RigFactory = Callable[..., Rig]
MODE_VOLTAGE = 1
DECEL = 1.0  # m/s^2, the documented safe_stop_decel_mps2
MARGIN_S = 0.3  # s, the documented stop_ramp_margin_s
WHEEL_RADIUS_M = 0.30  # the documented wheel radius (R4: r = 0.30 m)


def _cruise(rig: Rig) -> None:
    """Arm and drive until the wheels turn well above the 0.1 rad/s standstill threshold."""
    rig.arm()
    rig.run_for(2.0)
    assert rig.state() is NodeState.RUNNING
    assert rig.wheel_speed() > 0.5


# ------------------------------------------------------------- F6: NaN from the stop ramp
@pytest.mark.parametrize("wheel", [0, 1])
def test_nan_from_the_inner_loop_on_one_wheel_brakes_the_ramp_for_good(
    rig_factory: RigFactory, monkeypatch: pytest.MonkeyPatch, wheel: int
) -> None:
    """F6 and R2: a non-finite set-point from the stop ramp's inner loop (here on one wheel
    only, once) is counted once, and from then on nothing but BRAKE goes out, even though
    the inner loop gives finite volts again."""
    rig = rig_factory()
    _cruise(rig)
    rig.supervisor.stop = True
    assert rig.run_until(lambda: rig.controller._ramp is not None, 0.1)
    rig.run_for(0.05)  # a few ramp ticks on the real inner loop
    assert rig.recorder.motor_commands()[-1].mode == MODE_VOLTAGE
    real_hold = rig.controller.cascade.hold
    calls = [0]

    def hold_once_nan(s: Any, targets: Any, wheels: Any) -> Any:
        s, volts = real_hold(s, targets, wheels)
        calls[0] += 1
        if calls[0] == 1:
            volts = (math.nan, volts[1]) if wheel == 0 else (volts[0], math.nan)
        return s, volts

    monkeypatch.setattr(rig.controller.cascade, "hold", hold_once_nan)
    t_bad = rig.now_ns
    rig.run_for(0.5)
    assert calls[0] >= 1
    after = rig.commands_after(t_bad)
    assert len(after) == 50
    assert all(c.zero for c in after), [c for c in after if not c.zero][:3]
    assert rig.controller.counters.not_finite == 1


# ------------------------------------------------------- section 2: a bus error ramps too
def _inject_bus_off(rig: Rig) -> None:
    rig.tester.send(
        can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8), dlc=8)
    )  # CAN_ERR_BUSOFF


def test_bus_error_while_moving_is_one_controlled_stop(rig_factory: RigFactory) -> None:
    """Section 2: a bus error leaves the encoders valid, so it is a controlled stop: the
    targets fall from the measured wheel speeds at 1.0 m/s^2 under the inner loop (VOLTAGE
    commands), then BRAKE at standstill (0.1 rad/s) or at v0 / 1.0 + 0.3 s."""
    rig = rig_factory()
    _cruise(rig)
    w0 = max(
        abs(rig.controller.odometry.wheel_left_radps),
        abs(rig.controller.odometry.wheel_right_radps),
    )
    t_stop = rig.now_ns
    _inject_bus_off(rig)
    assert rig.run_until(lambda: rig.state() is not NodeState.RUNNING, 0.05)
    lc = rig.controller.lifecycle
    assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.BUS_ERROR)
    rig.run_for(w0 * WHEEL_RADIUS_M / DECEL + MARGIN_S + 0.2)
    cmds = rig.commands_after(t_stop)
    first_brake = next(i for i, c in enumerate(cmds) if c.zero)
    ramp = cmds[:first_brake]
    # The ramp lasts about w0 r / decel (here > 100 ms): VOLTAGE all the way, not a brake.
    ramp_s = (cmds[first_brake].t_ns - t_stop) / 1e9
    assert ramp_s >= 0.8 * w0 * WHEEL_RADIUS_M / DECEL, ramp_s
    assert all(c.mode == MODE_VOLTAGE for c in ramp)
    assert ramp_s <= w0 * WHEEL_RADIUS_M / DECEL + MARGIN_S + 2 * T_NS / 1e9
    assert all(c.zero for c in cmds[first_brake:])
    assert rig.wheel_speed() < 0.1
