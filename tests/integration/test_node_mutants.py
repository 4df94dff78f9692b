"""Closed-loop tests written for surviving mutants of ``ControllerNode``: each pins a
behaviour docs/safety.md promises, with the documented value stated here. Lock-step."""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Callable
from typing import Any

import can
import pytest

from afc_embedded.config import ControllerConfig, GeometryConfig
from afc_embedded.control.types import LawStatus
from afc_embedded.runtime.lifecycle import NodeState, StopReason
from sim_plant.model import ChairParams

from . import conftest
from .conftest import T_NS, DropNext, Rig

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


# ------------------------------------------- section 3 and the DBC: the reference on the bus
def test_reference_state_every_tick_while_running_from_t0_at_the_start(
    rig_factory: RigFactory,
) -> None:
    """Armed at the trajectory's start, the reference runs from t = 0 (section 3), and the
    node sends it as ``ReferenceState`` every 10 ms while RUNNING (docs/protocol.md): RefTime
    is the time since arming, to the signal's 0.01 s resolution."""
    rig = rig_factory()
    t0 = rig.now_ns
    rig.arm()
    t_arm = rig.now_ns
    rig.run_for(1.0)
    assert rig.state() is NodeState.RUNNING
    refs = [f for f in rig.recorder.of("ReferenceState") if f.t_ns > t0]
    assert refs, "no ReferenceState while RUNNING"
    assert refs[0].t_ns >= t_arm - T_NS  # none before arming
    # One per 10 ms control tick, from the arming tick to the last one run.
    assert [f.t_ns - refs[0].t_ns for f in refs] == [k * T_NS for k in range(len(refs))]
    assert refs[-1].t_ns == rig.now_ns
    for f in refs:
        ref_time = float(rig.recorder.raw_signals(f)["RefTime"])
        assert ref_time == pytest.approx((f.t_ns - refs[0].t_ns) / 1e9, abs=0.006), f.t_ns
    # Only while RUNNING: none after a stop, though the node still knows its last reference.
    rig.supervisor.stop = True
    assert rig.run_until(lambda: rig.state() is not NodeState.RUNNING, 0.05)
    t_stop = rig.now_ns
    rig.run_for(0.5)
    assert rig.controller.last_reference is not None
    assert [f for f in rig.recorder.of("ReferenceState") if f.t_ns > t_stop] == []


# ------------------------------------------------------ W9: a timeout reported after arming
def test_a_timeout_reported_before_arming_does_not_stop_the_run(rig_factory: RigFactory) -> None:
    """W9 stops on a command timeout the plant reports *after* we armed. A TIMEOUT status
    received before arming (our commands were lost while disarmed, then came back and the
    plant's latch was cleared by our BRAKE frames) is old news: with no newer status (the
    stream then stops; a stale status alone is no stop) it must not stop the run, even while
    it is still within the status port's 0.5 s freshness."""
    rig = rig_factory()
    rig.run_for(0.5)
    assert rig.state() is NodeState.DISARMED
    mid = rig.controller.codec.frame_id("MotorCommand")
    sid = rig.controller.codec.frame_id("PlantStatus")
    rig.ctrl_proxy.drop = lambda m: m.arbitration_id == mid  # our commands lost
    status = rig.controller.plant_status
    assert rig.run_until(lambda: int(status.values.get("DriverState", 0)) == 1, 0.3)
    rx_ns = status.rx_ns
    assert rx_ns == rig.now_ns  # the TIMEOUT status was received in this very tick
    rig.plant_proxy.drop = lambda m: m.arbitration_id == sid  # no newer status
    rig.ctrl_proxy.drop = None  # our BRAKE frames reach the plant again
    rig.supervisor.run = True
    assert rig.run_until(lambda: rig.state() is NodeState.RUNNING, 0.15)
    t_arm = rig.now_ns
    assert t_arm > rx_ns
    assert rx_ns + 500 * 10**6 - t_arm > 300 * 10**6 + T_NS  # fresh beyond arming + 0.3 s
    # Past the 0.3 s after arming, while the old status is still fresh (0.5 s).
    assert rig.run_until(lambda: not status.fresh(rig.now_ns), 0.5)
    assert rig.state() is NodeState.RUNNING, rig.controller.lifecycle


def test_a_timeout_status_received_in_the_arming_tick_is_not_after_arming(
    rig_factory: RigFactory,
) -> None:
    """The boundary of the test above: the plant's TIMEOUT status that the node drains in
    its arming tick was sent 5 ms before it (PlantStatus at T/2), while our BRAKE frame of
    the tick before was already on its way and clears the plant's latch. It was reported
    before we armed: with no newer status it must not stop the run (W9)."""
    # Plant 10 ms late: its status (sent at T/2) reaches the controller on a 20 ms tick,
    # where DriveCommand frames (every 20 ms) arrive too, so arming can fall on it.
    rig = rig_factory(plant_offset_ns=T_NS)
    rig.run_for(0.5)
    assert rig.state() is NodeState.DISARMED
    mid = rig.controller.codec.frame_id("MotorCommand")
    sid = rig.controller.codec.frame_id("PlantStatus")
    rig.ctrl_proxy.drop = lambda m: m.arbitration_id == mid
    status = rig.controller.plant_status
    assert rig.run_until(lambda: int(status.values.get("DriverState", 0)) == 1, 0.3)
    r_ns = rig.now_ns  # a TIMEOUT status received in this tick; the next one at +100 ms
    assert status.rx_ns == r_ns
    rig.run_for(0.045)
    rig.supervisor.run = True  # RUN frames at +60, +80, +100 ms: armed at +100 ms
    rig.run_for(0.035)  # up to +80 ms: our commands still lost
    rig.ctrl_proxy.drop = None  # the BRAKE of +90 ms reaches the plant at +100 ms
    rig.run_for(0.02)
    assert rig.now_ns == r_ns + 100 * 10**6
    assert rig.state() is NodeState.RUNNING
    assert rig.controller._arm_ns == r_ns + 100 * 10**6
    assert status.rx_ns == rig.controller._arm_ns  # drained in the arming tick ...
    assert int(status.values["DriverState"]) == 1  # ... and it says TIMEOUT
    rig.plant_proxy.drop = lambda m: m.arbitration_id == sid  # no newer status
    assert rig.run_until(lambda: not status.fresh(rig.now_ns), 0.5)
    assert rig.state() is NodeState.RUNNING, rig.controller.lifecycle
    assert rig.plant.driver_state == 0  # the plant drives (STATE_OK): its latch was cleared


# ---------------------------------------------------- F6: a law that returns NaN or Inf
@pytest.mark.parametrize("bad", [math.nan, math.inf])
@pytest.mark.parametrize("wheel", [0, 1])
def test_law_returning_a_non_finite_volt_on_one_wheel_stops(
    rig_factory: RigFactory, monkeypatch: pytest.MonkeyPatch, wheel: int, bad: float
) -> None:
    """F6: a law that returns NaN or Inf (here on one wheel, with a status that says
    finite) -> SAFE_STOP / NOT_FINITE, counted once, every following command BRAKE. The
    stand-in law takes the node's real arguments (it returns, it does not raise)."""
    rig = rig_factory()
    _cruise(rig)
    real = rig.controller.cascade.step
    calls = [0]

    def step(*a: Any) -> Any:
        s, volts, _ = real(*a)
        calls[0] += 1
        return s, ((bad, volts[1]) if wheel == 0 else (volts[0], bad)), LawStatus()

    monkeypatch.setattr(rig.controller.cascade, "step", step)
    t_bad = rig.now_ns
    rig.run_for(0.5)
    assert calls[0] == 1  # returned once; then the node stopped calling the law
    lc = rig.controller.lifecycle
    assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.NOT_FINITE)
    assert rig.controller.counters.not_finite == 1
    after = rig.commands_after(t_bad)
    assert len(after) == 50
    assert all(c.zero for c in after), [c for c in after if not c.zero][:3]


# ------------------------------------------- docs/controllers/adaptive.md: fallbacks counted
def test_law_fallbacks_are_counted_and_saturate_at_15_on_the_bus(
    rig_factory: RigFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each step with ``LawStatus.fallback`` set is counted by the node (the exact count in
    ``law_fallbacks``); ``ControllerStatus.LawFallbacks`` carries it, saturating at 15."""
    rig = rig_factory()
    _cruise(rig)
    assert rig.controller.counters.law_fallbacks == 0
    real = rig.controller.cascade.step
    left = [0]

    def step(*a: Any) -> Any:
        s, volts, status = real(*a)
        if left[0] > 0:
            left[0] -= 1
            status = LawStatus(finite=status.finite, fallback=True)
        return s, volts, status

    monkeypatch.setattr(rig.controller.cascade, "step", step)

    def last_on_bus() -> int:
        return int(
            rig.recorder.raw_signals(rig.recorder.of("ControllerStatus")[-1])["LawFallbacks"]
        )

    left[0] = 3
    rig.run_for(0.3)  # ControllerStatus every 100 ms
    assert rig.controller.counters.law_fallbacks == 3
    assert last_on_bus() == 3
    left[0] = 20
    rig.run_for(0.5)
    assert rig.controller.counters.law_fallbacks == 23
    assert last_on_bus() == 15
    assert rig.state() is NodeState.RUNNING


# ------------------------------------------------- docs/hil.md: the configured encoder scale
def test_the_configured_encoder_resolution_is_used_by_the_odometry(
    rig_factory: RigFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``geometry.encoder_counts_per_rev`` is the controller's wheel-count resolution
    (docs/hil.md): a chair whose encoders give 8192 counts per revolution, configured so,
    is seen where it is. The node's pose belief follows the true pose within 2 cm."""
    monkeypatch.setattr(conftest, "ChairParams", lambda: ChairParams(encoder_counts_per_rev=8192))
    cfg = ControllerConfig(geometry=GeometryConfig(encoder_counts_per_rev=8192))
    rig = rig_factory(cfg=cfg)
    assert rig.plant.params.encoder_counts_per_rev == 8192
    s0 = rig.plant.state
    x0, y0 = s0.x_m, s0.y_m
    rig.arm()
    rig.run_for(3.0)
    assert rig.state() is NodeState.RUNNING
    s, p = rig.plant.state, rig.controller.odometry.pose
    assert math.hypot(s.x_m - x0, s.y_m - y0) > 0.3  # it drove
    assert math.hypot(p.x_m - s.x_m, p.y_m - s.y_m) < 0.02, (p, s)


# ------------------------------------------ docs/protocol.md: counters saturate at the sender
def test_status_counters_saturate_at_the_sender(
    rig_factory: RigFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``E2EErrors`` (16 bits) and ``Overruns`` (8 bits) saturate: the sender clamps them to
    65535 and 255 (strict encoding would refuse a larger value), below that they are exact."""
    rig = rig_factory()
    rig.run_for(0.3)
    node = rig.controller
    counts = {"e2e": 1234, "overruns": 200}
    monkeypatch.setattr(node.codec, "e2e_error_count", lambda: counts["e2e"])
    monkeypatch.setattr(node.scheduler, "overruns", lambda: counts["overruns"])

    def last_status() -> tuple[int, int, float]:
        f = rig.recorder.of("ControllerStatus")[-1]
        assert f.t_ns > rig.now_ns - 100 * 10**6  # sent in the last 100 ms cycle
        s = rig.recorder.raw_signals(f)
        return int(s["E2EErrors"]), int(s["Overruns"]), f.t_ns

    rig.run_for(0.2)
    assert last_status()[:2] == (1234, 200)
    counts.update(e2e=70_000, overruns=300)
    t0 = rig.now_ns
    rig.run_for(0.2)
    e2e, overruns, t = last_status()
    assert t > t0
    assert (e2e, overruns) == (65535, 255)


# ------------------------------------------------- W11: 3 consecutive overrunning ticks
def _lose_before_next_tick(rig: Rig, lost: int) -> None:
    """``lost`` activations counted as missed by the scheduler, then one control tick."""
    rig.controller.scheduler.task("control").stats.overruns += lost
    rig.run_for(0.01)


def test_one_lost_activation_on_each_of_3_consecutive_ticks_trips(rig_factory: RigFactory) -> None:
    """W11: the budget is 3 consecutive overruns; ticks that each lose one activation add
    up: two such ticks in a row are tolerated, the third trips (OVERRUN)."""
    rig = rig_factory()
    rig.arm()
    rig.run_for(1.0)
    _lose_before_next_tick(rig, 1)
    _lose_before_next_tick(rig, 1)
    assert rig.state() is NodeState.RUNNING
    _lose_before_next_tick(rig, 1)
    lc = rig.controller.lifecycle
    assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.OVERRUN)


def test_overruns_separated_by_a_good_tick_do_not_add_up(rig_factory: RigFactory) -> None:
    """W11: only *consecutive* overruns count: 2 lost, one tick on time, 2 lost again (and
    again) is within the budget of 3."""
    rig = rig_factory()
    rig.arm()
    rig.run_for(1.0)
    for _ in range(3):
        _lose_before_next_tick(rig, 2)
        rig.run_for(0.01)  # a tick on time
    rig.run_for(0.05)
    assert rig.state() is NodeState.RUNNING, rig.controller.lifecycle


# ----------------------------------- docs/controllers/README.md: the live switch's figures
def _largest_steps(h: list[tuple[float, float, float, float]]) -> tuple[float, float]:
    """Largest per-tick change of a wheel target (rad/s) and of a motor voltage (V)."""
    dt = max(max(abs(b[0] - a[0]), abs(b[1] - a[1])) for a, b in itertools.pairwise(h))
    dv = max(max(abs(b[2] - a[2]), abs(b[3] - a[3])) for a, b in itertools.pairwise(h))
    return dt, dv


def test_live_switch_figures_cover_100_ms_either_side(
    rig_factory: RigFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A live switch reports the largest per-tick change of a wheel set-point and of a motor
    voltage in the 100 ms (10 ticks) after the switch and in the 100 ms before it
    (docs/controllers/README.md): measured here from the node's own per-tick targets and
    volts, and available once the 10th tick after the switch has run."""
    rig = rig_factory(record=False)
    rig.arm()
    rig.run_for(3.0)
    node = rig.controller
    real = rig.supervisor.codec.encode
    select = [0]

    def encode(name: str, values: dict[str, float | int], **kw: Any) -> can.Message:
        if name == "DriveCommand":
            values = {**values, "ControllerSelect": select[0]}
        return real(name, values, **kw)

    monkeypatch.setattr(rig.supervisor.codec, "encode", encode)
    hist: list[tuple[float, float, float, float]] = []

    def tick() -> None:
        rig.run_for(0.01)
        t = node.cascade_state.targets
        hist.append((t.left_radps, t.right_radps, *node.last_volts))

    for _ in range(15):
        tick()
    select[0] = 2  # ROBUST (ControllerSelect = ActiveController + 1)
    while node.active_law == "antifragile":
        tick()
        assert len(hist) < 20, "no switch"
    k = len(hist) - 1  # the switch tick
    assert rig.state() is NodeState.RUNNING
    (ev,) = node.switch_monitor.events
    assert (ev.from_law, ev.to_law) == ("antifragile", "robust")
    for _ in range(8):  # ticks 2..9 after the switch: the 100 ms are not over
        tick()
    assert ev.max_target_step_after == 0.0 and ev.max_volt_step_after == 0.0
    tick()  # the 10th
    after = _largest_steps(hist[k - 1 : k + 10])  # from the tick before the switch
    before = _largest_steps(hist[k - 11 : k])
    assert after[0] > 0.0 and before[0] > 0.0
    assert (ev.max_target_step_after, ev.max_volt_step_after) == pytest.approx(after, abs=1e-12)
    assert (ev.max_target_step_before, ev.max_volt_step_before) == pytest.approx(before, abs=1e-12)


# --------------------------------------- S1 / W7: a controller started on a live bus
def test_controller_started_on_a_live_bus_comes_up_braked(rig_factory: RigFactory) -> None:
    """S1 and W7 (a restarted controller): a controller whose first tick comes 25 ms after
    the plant started sending finds three encoder frames waiting; it comes up as always:
    INIT, then DISARMED on fresh data, brake commands only."""
    rig = rig_factory()
    for t in rig.controller.scheduler.tasks:
        t.offset_ns += 25 * 10**6
    first: list[int] = []
    real_drain = rig.controller._drain

    def drain(now_ns: int) -> None:
        real_drain(now_ns)
        if not first:
            first.append(rig.controller.counters.frames_received)

    rig.controller._drain = drain  # type: ignore[method-assign]
    rig.run_for(0.5)
    assert first and first[0] >= 3  # the waiting frames, drained by the first tick
    assert rig.state() is NodeState.DISARMED
    cmds = rig.recorder.motor_commands()
    assert len(cmds) >= 45 and all(c.zero for c in cmds)


# ------------------------------------------------- F7: one log line, armed or not
def test_bus_down_before_the_first_arming_is_logged_once(
    rig_factory: RigFactory, caplog: pytest.LogCaptureFixture
) -> None:
    """F7: send raises / bus down -> exactly one log line, no traceback; also before the
    node was ever armed (nothing to stop then, but the operator must be told once)."""
    rig = rig_factory()
    rig.run_for(0.3)
    assert rig.state() is NodeState.DISARMED
    with caplog.at_level(logging.DEBUG):
        rig.ctrl_proxy.fail_send = True
        rig.run_for(0.5)
    bus_lines = [r for r in caplog.records if "bus error" in r.getMessage()]
    assert len(bus_lines) == 1, [r.getMessage() for r in caplog.records]
    assert all(r.exc_info is None and r.exc_text is None for r in caplog.records)
    assert rig.controller.counters.send_errors >= 50
    assert rig.state() is NodeState.DISARMED


# ------------------------------------ docs/protocol.md: NO_NEW_DATA widens the E2E window
@pytest.mark.parametrize("name", ["WheelEncoders", "ImuYawRate"])
def test_the_first_sensor_frame_after_4_lost_is_some_lost_not_wrong_sequence(
    rig_factory: RigFactory, name: str
) -> None:
    """docs/protocol.md: every control cycle without a sensor frame widens that stream's
    E2E window by one (NO_NEW_DATA), so after k lost frames the next one, which jumps k+1,
    is OK_SOME_LOST, not WRONG_SEQUENCE: no E2E error, and its data is used. Here k = 4,
    beyond the MaxDeltaCounter of 2 (DISARMED: no watchdog stop to confuse the count)."""
    from afc_embedded.protocol.codec import FrameClass

    rig = rig_factory()
    rig.run_for(0.5)
    assert rig.state() is NodeState.DISARMED
    codec = rig.controller.codec
    fid = codec.frame_id(name)
    drop = DropNext(fid, 4)
    some_lost = codec.counters[(name, FrameClass.OK_SOME_LOST)]
    rig.plant_proxy.drop = drop
    rig.run_for(0.2)
    assert drop.left == 0 and rig.plant_proxy.dropped_of(name) == 4
    assert codec.counters[(name, FrameClass.WRONG_SEQUENCE)] == 0
    assert codec.counters[(name, FrameClass.OK_SOME_LOST)] == some_lost + 1
    assert codec.e2e_error_count() == 0


@pytest.mark.parametrize("name", ["WheelEncoders", "ImuYawRate"])
def test_a_sensor_frame_jumping_3_without_a_silent_cycle_is_wrong_sequence(
    rig_factory: RigFactory, monkeypatch: pytest.MonkeyPatch, name: str
) -> None:
    """docs/protocol.md: the window grows only on cycles *without* a frame. A frame whose
    counter jumps by 3 while every cycle brought a frame exceeds the MaxDeltaCounter of 2:
    WRONG_SEQUENCE (rejected and counted), not OK_SOME_LOST."""
    from afc_embedded.protocol.codec import FrameClass

    rig = rig_factory()
    rig.run_for(0.5)
    plant_codec = rig.plant.codec
    real = plant_codec.encode
    jump = [False]
    forced: list[tuple[int, int]] = []  # (previous counter, forced counter)

    def encode(n: str, values: Any, **kw: Any) -> can.Message:
        if n == name and jump[0]:
            jump[0] = False
            last = rig.plant_proxy.log_of(name)[-1].msg.data[1] & 0x0F
            forced.append((last, (last + 3) % 16))
            return real(n, values, counter=(last + 3) % 16)
        return real(n, values, **kw)

    monkeypatch.setattr(plant_codec, "encode", encode)
    codec = rig.controller.codec
    wrong = codec.counters[(name, FrameClass.WRONG_SEQUENCE)]
    some_lost = codec.counters[(name, FrameClass.OK_SOME_LOST)]
    errors = codec.e2e_error_count()
    jump[0] = True
    while jump[0]:
        rig.run_for(0.01)  # the plant sends it; the controller's tick at that instant drains it
    assert rig.plant_proxy.log_of(name)[-1].msg.data[1] & 0x0F == forced[0][1]
    assert rig.plant_proxy.dropped_of(name) == 0  # every cycle brought a frame
    assert codec.counters[(name, FrameClass.WRONG_SEQUENCE)] == wrong + 1
    assert codec.counters[(name, FrameClass.OK_SOME_LOST)] == some_lost
    assert codec.e2e_error_count() == errors + 1


# --------------------------- W4 / W8: the first sample after a gap is a reference, not a jump
def test_encoder_samples_after_a_stale_gap_are_not_judged_implausible(
    rig_factory: RigFactory,
) -> None:
    """3 lost encoder frames while driving at over 1 rad/s stop the chair (W4,
    ENCODER_STALE). The first sample after the gap is a new reference, not a displacement
    (W8): the plausibility monitor judges nothing from it, so the healthy encoder is not
    called implausible when the following samples show the wheels still turning."""
    rig = rig_factory()
    rig.arm()
    rig.run_for(4.0)
    assert rig.wheel_speed() > 1.0
    fid = rig.controller.codec.frame_id("WheelEncoders")
    drop = DropNext(fid, 3)
    rig.plant_proxy.drop = drop
    rig.run_for(0.3)
    lc = rig.controller.lifecycle
    assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.ENCODER_STALE)
    assert drop.left == 0 and rig.controller.encoders.fresh(rig.now_ns)
    assert rig.controller.counters.plausibility == 0


# ---------------------------------------- docs/diagnosis.md: the gyro blended into the heading
def test_the_bank_s_gyro_rate_is_blended_into_the_heading_at_half_weight(
    rig_factory: RigFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Fault compensation on (the default): the odometry's heading increment is
    (1 - w) x encoders + w x (bias-corrected gyro) x dt with w = 0.5 (docs/diagnosis.md).
    With the chair at rest (encoders: no turn) and the bank's gyro rate held at 1 rad/s,
    the heading belief turns at 0.5 rad/s."""
    rig = rig_factory()
    rig.run_for(0.3)
    node = rig.controller
    assert node.cfg.fault_compensation
    monkeypatch.setattr(node.diagnosis, "yaw_rate", lambda gyro: 1.0)
    phi0 = node.odometry.pose.phi_rad
    rig.run_for(0.2)  # 20 encoder samples of 10 ms
    assert rig.wheel_speed() == 0.0
    assert node.odometry.pose.phi_rad - phi0 == pytest.approx(
        0.5 * 1.0 * 0.2, abs=0.006
    )  # +- one sample


# ------------------------------------------- section 2: the end of the trajectory ends the run
@pytest.mark.parametrize("armed_after_s", [0.0, 5.0])
def test_the_run_lasts_until_the_reference_reaches_the_route_s_end(
    rig_factory: RigFactory, monkeypatch: pytest.MonkeyPatch, armed_after_s: float
) -> None:
    """The end of the trajectory stops the run (TRAJECTORY_DONE, section 2), not before:
    with the route cut to its first second, the node is RUNNING for at least that second
    of reference time, then disarms with TRAJECTORY_DONE. Armed 5 s after power-up too:
    the end is measured from the arming."""
    rig = rig_factory()
    rig.run_for(armed_after_s)
    rig.arm()
    node = rig.controller
    monkeypatch.setattr(node.trajectory, "duration_s", 1.0)
    states = []
    while node.last_reference is None or node.last_reference.t_s < 1.0:
        rig.run_for(0.01)
        states.append(rig.state())
        assert len(states) < 200
    assert set(states) == {NodeState.RUNNING}
    assert rig.run_until(lambda: rig.state() is not NodeState.RUNNING, 5.0)
    lc = node.lifecycle
    assert (lc.state, lc.reason) == (NodeState.DISARMED, StopReason.TRAJECTORY_DONE)


# ---------------------------------------------------- S1: INIT until BOTH sensors are fresh
@pytest.mark.parametrize("missing", ["ImuYawRate", "WheelEncoders"])
def test_init_waits_for_both_encoder_and_gyro_data(rig_factory: RigFactory, missing: str) -> None:
    """S1: INIT until encoder *and* gyro data are fresh, brake commands meanwhile: with one
    of the two streams absent from power-up, the node never leaves INIT."""
    rig = rig_factory()
    fid = rig.plant.codec.frame_id(missing)
    rig.plant_proxy.drop = lambda m: m.arbitration_id == fid
    rig.run_for(0.5)
    assert rig.state() is NodeState.INIT
    cmds = rig.recorder.motor_commands()
    assert len(cmds) >= 45 and all(c.zero for c in cmds)


# ------------------------------ W1 / R2: after a brake-at-once stop, nothing but BRAKE
def test_release_right_after_an_encoder_stale_stop_sends_nothing_but_brake(
    rig_factory: RigFactory,
) -> None:
    """W1: an ENCODER_STALE stop brakes at once and nothing non-zero follows, even when the
    frames come back; here the run switch is also released at once, so the node goes
    DISARMED (60 ms debounce) while the braked wheels still turn: still only BRAKE."""
    rig = rig_factory()
    rig.arm()
    rig.run_for(4.0)
    assert rig.wheel_speed() > 1.0
    fid = rig.controller.codec.frame_id("WheelEncoders")
    drop = DropNext(fid, 3)
    rig.plant_proxy.drop = drop
    assert rig.run_until(lambda: rig.state() is not NodeState.RUNNING, 0.1)
    assert rig.controller.lifecycle.reason is StopReason.ENCODER_STALE
    t_stop = rig.now_ns
    rig.supervisor.run = False
    assert rig.run_until(lambda: rig.state() is NodeState.DISARMED, 0.2)
    assert rig.wheel_speed() > 0.1  # still turning when the node disarms
    rig.run_for(0.3)
    after = rig.commands_after(t_stop)
    assert len(after) >= 30 and all(c.zero for c in after), [c for c in after if not c.zero][:3]


# ----------------------------------- S11: a drive command the codec refuses is NOT_FINITE
def test_a_drive_command_the_codec_refuses_stops_the_run_as_not_finite(
    rig_factory: RigFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The strict encode refusing this tick's drive command (raised while sending, after
    the tick's lifecycle step) stops the run on the next tick, reported as NOT_FINITE."""
    from afc_embedded.protocol.errors import EncodeError

    rig = rig_factory()
    _cruise(rig)
    drv = rig.controller.drive_if
    real = drv.commands
    failed = [0]

    def commands(tick: Any) -> list[can.Message]:
        if not failed[0]:
            failed[0] += 1
            raise EncodeError("MotorCommand.LeftVoltage is not finite: nan")
        return real(tick)

    monkeypatch.setattr(drv, "commands", commands)
    rig.run_for(0.2)
    assert failed[0] == 1
    lc = rig.controller.lifecycle
    assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.NOT_FINITE)
