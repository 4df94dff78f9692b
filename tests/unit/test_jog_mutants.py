"""The bounds, stops and verdicts of ``afc-controller --check --jog`` (``runtime/jog.py``), tick
by tick against a scripted drive, with the values of docs/hil.md and the module docstring:
each wheel in turn (left first), armed for that wheel only, driven forward at 1.0 rad/s for
1.5 s, stopped by the controlled stop (the set-point ramps to zero at
``safety.safe_stop_decel_mps2``, 1.0 m/s2 at 0.30 m radius by default, then BRAKE); the jog ends
at once on a measured wheel speed over 2.5 rad/s, a wheel turning more than 3.0 rad, no wheel
feedback for ``safety.encoder_timeout_s`` (0.030 s), a drive fault, drives not enabled within
``drive.enable_timeout_s`` (0.500 s), a stop request on ``DriveCommand``, or Ctrl-C; measured
over 0.5 s to 1.5 s of the run. These pin what the lock-step tests (integration/test_jog_check.py)
leave open: the exact timing of each phase and which stop (ramp or BRAKE) each abort takes.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import cast

import can
import pytest

from afc_embedded.config import ControllerConfig
from afc_embedded.drives.base import (
    COUNT_MODULUS,
    DriveAdapter,
    DriveCommandTick,
    DriveHealth,
    WheelSample,
)
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.bringup import Verdict
from afc_embedded.runtime.clock import SimulatedClock
from afc_embedded.runtime.jog import JogCheck, WheelResult, wheel_verdict
from afc_embedded.runtime.lifecycle import NodeState, StopReason

TICK_NS = 10_000_000  # the default control period, 0.010 s
VOLTS_PER_RADPS = 2.0  # the open-loop constant handed to an afc-kind jog
START_ID = 0x003  # the scripted drive's start frame (the NMT start of a CANopen drive)
COMMAND_ID = 0x002  # the scripted drive's command frame, one per tick
DRIVE_FRAME_ID = 0x001  # a frame of the drive's own protocol (not in the DBC)


def s(t_s: float) -> int:
    return round(t_s * 1e9)


class ScriptedDrive(DriveAdapter):
    """Two wheels that follow the set-points while enabled (with an optional lag), encoders
    that read ``gain`` x the wheel (and ``couple`` x the left wheel on the right encoder), and
    switches for feedback, enabling, disabling and faults. Like the real adapters, ``fault``
    reports only for a RUNNING node."""

    def __init__(self, kind: str = "odrive", cpr: int = 32768) -> None:
        self.kind = kind
        self.velocity_setpoints = kind != "afc"
        self.consumed = ("WheelEncoders",)
        self.cpr = cpr
        self.gain = [1.0, 1.0]
        self.couple = 0.0
        self.lag_s = 0.0
        self.feedback: Callable[[int], bool] = lambda _now: True
        self.feedback_only_enabled = False
        self.never_enable = False
        self.disable_after_s = 0.0
        self.never_disable = False
        self.fault_at_ns: int | None = None
        self.enabled = False
        self._emitted_ns: int | None = None
        self._disarmed_ns: int | None = None
        self.speed = [0.0, 0.0]
        self.angle = [0.0, 0.0]
        self.ticks: list[DriveCommandTick] = []
        self.samples: list[WheelSample] = []
        self.intercepted: list[tuple[int, int]] = []
        self.decoded: list[tuple[str, int]] = []

    def intercept(self, msg: can.Message, now_ns: int) -> bool:
        self.intercepted.append((msg.arbitration_id, now_ns))
        return msg.arbitration_id == DRIVE_FRAME_ID

    def on_decoded(self, name: str, signals: dict[str, float], now_ns: int) -> bool:
        self.decoded.append((name, now_ns))
        return name == "WheelEncoders"

    def take_samples(self) -> list[WheelSample]:
        out, self.samples = self.samples, []
        return out

    def start(self) -> list[can.Message]:
        return [can.Message(arbitration_id=START_ID, data=b"\x01", is_extended_id=False)]

    def fault(self, now_ns: int, state: NodeState) -> StopReason:
        if state is not NodeState.RUNNING:
            return StopReason.NONE
        late = self.fault_at_ns is not None and now_ns >= self.fault_at_ns
        return StopReason.DRIVE_LOST if late else StopReason.NONE

    def health(self, now_ns: int) -> list[DriveHealth]:
        return [DriveHealth(w, i + 1, True, self.enabled, "", 0) for i, w in enumerate(("l", "r"))]

    def commands(self, tick: DriveCommandTick) -> list[can.Message]:
        self.ticks.append(tick)
        armed = tick.state in (NodeState.RUNNING, NodeState.SAFE_STOP) and not tick.brake
        if armed:
            self._disarmed_ns = None
            self.enabled = self.enabled or not self.never_enable
        else:
            if self._disarmed_ns is None:
                self._disarmed_ns = tick.now_ns
            held = (tick.now_ns - self._disarmed_ns) / 1e9 >= self.disable_after_s
            if self.enabled and held and not self.never_disable:
                self.enabled = False
        scale = 1.0 if self.velocity_setpoints else 1.0 / VOLTS_PER_RADPS
        targets = (tick.left * scale, tick.right * scale)
        dt = TICK_NS / 1e9
        for i in (0, 1):
            goal = targets[i] if self.enabled else 0.0
            if not self.enabled or self.lag_s <= 0.0:
                self.speed[i] = goal
            else:
                self.speed[i] += (goal - self.speed[i]) * min(1.0, dt / self.lag_s)
            self.angle[i] += self.speed[i] * dt
        if self.feedback(tick.now_ns) and (self.enabled or not self.feedback_only_enabled):
            k = self.cpr / (2.0 * math.pi)
            left = self.gain[0] * self.angle[0]
            right = self.gain[1] * self.angle[1] + self.couple * self.angle[0]
            counts = (round(left * k) % COUNT_MODULUS, round(right * k) % COUNT_MODULUS)
            # The feedback periods since the last sample, as the real adapters infer them.
            last = self._emitted_ns
            steps = 1 if last is None else max(1, round((tick.now_ns - last) / TICK_NS))
            self._emitted_ns = tick.now_ns
            self.samples.append(WheelSample(counts, steps))
        return [can.Message(arbitration_id=COMMAND_ID, data=b"\x00", is_extended_id=False)]


class FakeBus:
    """Frames queued for a given tick; everything sent, in order."""

    def __init__(self, clock: SimulatedClock) -> None:
        self.clock = clock
        self.queued: list[tuple[int, can.Message]] = []
        self.sent: list[tuple[int, int]] = []

    def recv(self, timeout: float | None = None) -> can.Message | None:
        now = self.clock.now_ns()
        for i, (t, m) in enumerate(self.queued):
            if t <= now:
                del self.queued[i]
                return m
        return None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append((self.clock.now_ns(), msg.arbitration_id))


@dataclass
class Tick:
    t_ns: int
    state: NodeState
    brake: bool
    left: float
    right: float


class Rig:
    def __init__(
        self,
        drive: ScriptedDrive,
        cfg: ControllerConfig | None = None,
        abort_at_s: float | None = None,
    ) -> None:
        self.drive = drive
        self.cfg = cfg if cfg is not None else ControllerConfig()
        self.clock = SimulatedClock()
        self.bus = FakeBus(self.clock)
        self.sender = WheelchairCodec.from_dbc()  # the joystick module's and the plant's
        abort = None
        if abort_at_s is not None:
            at = s(abort_at_s)
            abort = lambda: self.clock.now_ns() >= at  # noqa: E731
        self.jog = JogCheck(
            cast(can.BusABC, self.bus),
            WheelchairCodec.from_dbc(),
            drive,
            self.cfg,
            self.clock,
            VOLTS_PER_RADPS,
            abort,
        )

    def queue(self, t_s: float, name: str, signals: dict[str, float | int | str]) -> None:
        self.bus.queued.append((s(t_s), self.sender.encode(name, signals)))

    def queue_raw(self, t_s: float, arbitration_id: int) -> None:
        msg = can.Message(arbitration_id=arbitration_id, data=b"\x00" * 8, is_extended_id=False)
        self.bus.queued.append((s(t_s), msg))

    def run(self, max_s: float = 20.0) -> list[Tick]:
        sched = self.jog.scheduler
        sched.start(0)
        while not self.jog.done and self.clock.now_ns() < s(max_s):
            self.clock.sleep_until(sched.next_deadline_ns())
            sched.run_due(self.clock)
        assert self.jog.done, "the jog must end by itself"
        return [Tick(t.now_ns, t.state, t.brake, t.left, t.right) for t in self.drive.ticks]

    def verdicts(self) -> dict[str, Verdict]:
        return {v.item: v for v in self.jog.verdicts()}


def runs(ticks: list[Tick]) -> list[tuple[str, int, int]]:
    """The ticks as (kind, first tick time, number of ticks) runs of the same kind: "brake"
    (DISARMED + BRAKE), "enable" (RUNNING, zero targets), "run L"/"run R" (RUNNING, a target on
    that wheel), "ramp" (SAFE_STOP, not braked), or "other"."""

    def kind(t: Tick) -> str:
        if t.state is NodeState.DISARMED and t.brake:
            return "brake"
        if t.state is NodeState.RUNNING and not t.brake:
            if t.left == 0.0 and t.right == 0.0:
                return "enable"
            if t.right == 0.0:
                return "run L"
            if t.left == 0.0:
                return "run R"
        if t.state is NodeState.SAFE_STOP and not t.brake:
            return "ramp"
        return "other"

    out: list[tuple[str, int, int]] = []
    for t in ticks:
        k = kind(t)
        if out and out[-1][0] == k:
            out[-1] = (k, out[-1][1], out[-1][2] + 1)
        else:
            out.append((k, t.t_ns, 1))
    return out


def kinds(ticks: list[Tick]) -> list[str]:
    return [k for k, _, _ in runs(ticks)]


# ----------------------------------------------------------------------------- the sequence
def test_healthy_jog_timing_phase_by_phase() -> None:
    rig = Rig(ScriptedDrive("odrive"))
    ticks = rig.run()
    r = runs(ticks)
    assert [k for k, _, _ in r] == [
        "brake", "enable", "run L", "ramp", "brake", "enable", "run R", "ramp", "brake"
    ]  # fmt: skip
    # 0.3 s of BRAKE frames before the first wheel, as from a stopped node.
    assert r[0] == ("brake", 0, 30)
    # Armed (target 0) until the drives report enabled: here one tick.
    assert r[1] == ("enable", s(0.30), 1)
    # 1.0 rad/s on the left wheel only, for exactly 1.5 s (150 ticks of 0.010 s).
    assert r[2] == ("run L", s(0.31), 150)
    assert all(t.left == 1.0 for t in ticks if s(0.31) <= t.t_ns < s(1.81))
    # Then the controlled stop: SAFE_STOP, no BRAKE, the set-point ramps down from 1.0 rad/s
    # at 1.0 m/s2 / 0.30 m = 3.33 rad/s2 (0.0333 rad/s per tick) to zero, the other wheel at 0.
    ramp = [t for t in ticks if r[3][1] <= t.t_ns < r[3][1] + r[3][2] * TICK_NS]
    assert ramp[0].t_ns == s(1.81)
    assert ramp[0].left == pytest.approx(1.0)
    for a, b in itertools.pairwise(ramp):
        assert b.left == pytest.approx(max(0.0, a.left - 1.0 / 0.30 * 0.010), abs=1e-9)
    assert len(ramp) == 30  # 1.0 rad/s at 3.33 rad/s2: 0.3 s, BRAKE when the target is zero
    assert all(t.right == 0.0 for t in ramp)
    # BRAKE/disable for 0.3 s between the wheels (30 ticks, and the tick that starts the next
    # wheel), then the right wheel the same way.
    assert r[4][0] == "brake" and r[4][2] == 31
    assert r[6][2] == 150
    right_ramp = [t for t in ticks if r[7][1] <= t.t_ns < r[7][1] + r[7][2] * TICK_NS]
    assert right_ramp[0].right == pytest.approx(1.0)
    assert all(t.left == 0.0 for t in right_ramp)
    v = rig.verdicts()
    assert v["encoder left (jog)"].ok and v["encoder right (jog)"].ok
    assert v["encoder left (jog)"].text.startswith("forward, ")
    assert "32768 configured (" in v["encoder left (jog)"].text


def test_measurement_window_is_half_a_second_to_one_and_a_half() -> None:
    rig = Rig(ScriptedDrive("odrive"))
    rig.run()
    for res in rig.jog.results:
        # 100 samples of 0.010 s: from 0.5 s (exclusive) to 1.5 s of the run.
        assert res.window_s == pytest.approx(1.00, abs=1e-9)
        assert res.measured_radps == pytest.approx(1.0, abs=1e-3)


def test_start_frames_go_out_once_before_the_first_command() -> None:
    rig = Rig(ScriptedDrive("cia402"))
    rig.run()
    first = [i for t, i in rig.bus.sent if t == 0]
    assert first == [START_ID, COMMAND_ID]
    assert [i for _, i in rig.bus.sent].count(START_ID) == 1


# ----------------------------------------------------------------------------- the stops
def test_ctrl_c_during_the_run_ramps_from_that_tick() -> None:
    rig = Rig(ScriptedDrive("odrive"), abort_at_s=1.00)
    ticks = rig.run()
    r = runs(ticks)
    assert kinds(ticks) == ["brake", "enable", "run L", "ramp", "brake"]
    assert r[2] == ("run L", s(0.31), 69)  # the last run tick at 0.99 s
    ramp = [t for t in ticks if t.state is NodeState.SAFE_STOP]
    assert ramp[0].t_ns == s(1.00) and ramp[0].left == pytest.approx(1.0)  # from the set-point
    v = rig.verdicts()
    assert v["encoder left (jog)"].text == "jog ended: interrupted"
    assert not v["encoder left (jog)"].ok
    assert v["encoder right (jog)"].text.startswith("not jogged")
    assert not v["encoder right (jog)"].ok


def test_ctrl_c_before_the_first_wheel_brakes_without_arming() -> None:
    rig = Rig(ScriptedDrive("odrive"), abort_at_s=0.10)
    ticks = rig.run()
    assert kinds(ticks) == ["brake"]
    assert rig.verdicts()["encoder left (jog)"].text == "jog ended: interrupted"


def test_ctrl_c_at_rest_on_the_first_feedback_brakes_at_once() -> None:
    # Feedback only from enabled drives: the first sample comes in with the interrupt; the
    # wheels are at rest and the ramp from zero ends in the same tick.
    drive = ScriptedDrive("odrive")
    drive.feedback_only_enabled = True
    rig = Rig(drive, abort_at_s=0.31)
    ticks = rig.run()
    assert kinds(ticks) == ["brake", "enable", "brake"]
    assert runs(ticks)[2][1] == s(0.31)


def test_ctrl_c_without_any_feedback_brakes_instead_of_ramping() -> None:
    # A velocity drive that never enabled and sent no feedback: no feedback is due yet, but
    # the ramp has nothing to trust, so Ctrl-C brakes at once.
    drive = ScriptedDrive("odrive")
    drive.never_enable = True
    drive.feedback = lambda _now: False
    rig = Rig(drive, abort_at_s=0.50)
    ticks = rig.run()
    assert kinds(ticks) == ["brake", "enable", "brake"]
    assert runs(ticks)[2][1] == s(0.50)
    assert rig.verdicts()["encoder left (jog)"].text == "jog ended: interrupted"


def test_stop_request_on_drive_command_ramps_from_that_tick() -> None:
    rig = Rig(ScriptedDrive("odrive"))
    rig.queue(1.00, "WheelEncoders", {"LeftCount": 0, "RightCount": 0})  # used by the drive
    rig.queue(1.00, "DriveCommand", {"RunRequest": 0, "StopRequest": 1, "TrajectorySelect": 0})
    ticks = rig.run()
    assert kinds(ticks) == ["brake", "enable", "run L", "ramp", "brake"]
    assert next(t for t in ticks if t.state is NodeState.SAFE_STOP).t_ns == s(1.00)
    assert rig.verdicts()["encoder left (jog)"].text == "jog ended: stop request on DriveCommand"
    assert ("WheelEncoders", s(1.00)) in rig.drive.decoded  # with the tick's time


def test_drive_command_without_stop_request_does_not_stop() -> None:
    rig = Rig(ScriptedDrive("odrive"))
    rig.queue(1.00, "DriveCommand", {"RunRequest": 1, "StopRequest": 0, "TrajectorySelect": 0})
    rig.run()
    assert all(v.ok for v in rig.jog.verdicts())


def test_drive_frames_go_to_the_adapter_with_the_tick_time() -> None:
    rig = Rig(ScriptedDrive("odrive"))
    rig.queue_raw(1.00, DRIVE_FRAME_ID)
    rig.run()
    assert rig.drive.intercepted == [(DRIVE_FRAME_ID, s(1.00))]


def test_drive_fault_ramps_at_once() -> None:
    drive = ScriptedDrive("odrive")
    drive.fault_at_ns = s(1.00)
    ticks = Rig(drive).run()
    assert kinds(ticks) == ["brake", "enable", "run L", "ramp", "brake"]
    assert next(t for t in ticks if t.state is NodeState.SAFE_STOP).t_ns == s(1.00)


def test_overspeed_over_2_5_radps_brakes_at_once() -> None:
    drive = ScriptedDrive("odrive")
    drive.gain = [3.0, 1.0]  # the left encoder reads 3.0 rad/s at 1.0 rad/s
    rig = Rig(drive)
    ticks = rig.run()
    assert kinds(ticks) == ["brake", "enable", "run L", "brake"]
    assert runs(ticks)[2] == ("run L", s(0.31), 1)  # its first sample ends it: BRAKE, no ramp
    text = rig.verdicts()["encoder left (jog)"].text
    assert text.startswith("jog ended: wheel speed ") and text.endswith(" rad/s over 2.5")


def test_travel_over_3_rad_ends_the_run_with_the_controlled_stop() -> None:
    drive = ScriptedDrive("odrive")
    drive.gain = [2.4, 1.0]  # 2.4 rad/s measured (under 2.5): 3.0 rad after 1.25 s
    rig = Rig(drive)
    ticks = rig.run()
    assert kinds(ticks) == ["brake", "enable", "run L", "ramp", "brake"]
    run_ticks = runs(ticks)[2][2]
    assert 120 <= run_ticks <= 130  # not the full 150
    text = rig.verdicts()["encoder left (jog)"].text
    assert text.startswith("jog ended: wheel turned 3.0") and text.endswith(" rad, over 3")


def test_two_lost_feedback_frames_do_not_end_the_jog() -> None:
    drive = ScriptedDrive("odrive")
    drive.feedback = lambda now: not s(1.00) <= now < s(1.02)
    rig = Rig(drive)
    rig.run()
    assert all(v.ok for v in rig.jog.verdicts()), [v.line() for v in rig.jog.verdicts()]


@pytest.mark.parametrize("kind", ["odrive", "afc"])
def test_lost_feedback_during_the_run_brakes_within_40_ms(kind: str) -> None:
    drive = ScriptedDrive(kind)
    drive.feedback = lambda now: now < s(1.00)  # the last sample is read at 1.00 s
    rig = Rig(drive)
    ticks = rig.run()
    assert kinds(ticks) == ["brake", "enable", "run L", "brake"]
    assert s(1.03) <= runs(ticks)[3][1] <= s(1.04)
    assert rig.verdicts()["encoder left (jog)"].text == "jog ended: no wheel feedback for 0.03 s"


def test_lost_feedback_during_the_ramp_brakes_with_zero_setpoints() -> None:
    drive = ScriptedDrive("odrive")
    drive.feedback = lambda now: now < s(1.85)  # in the left wheel's ramp (from 1.81 s)
    rig = Rig(drive)
    ticks = rig.run()
    assert kinds(ticks) == ["brake", "enable", "run L", "ramp", "brake"]
    # The ramp itself needs the feedback: without it the jog brakes at once, within the
    # same 40 ms as in the run (not at the ramp's end, 0.5 s later).
    assert runs(ticks)[4][1] <= s(1.89)
    assert all(t.left == 0.0 and t.right == 0.0 for t in ticks if t.brake)


def test_afc_without_any_feedback_never_gets_a_setpoint() -> None:
    drive = ScriptedDrive("afc")
    drive.feedback = lambda _now: False
    rig = Rig(drive)
    ticks = rig.run()
    assert all(t.left == 0.0 and t.right == 0.0 for t in ticks)
    assert kinds(ticks) == ["brake", "enable", "brake"]  # the first tick due, 0.31 s: BRAKE
    assert runs(ticks)[1] == ("enable", s(0.30), 1)
    assert rig.verdicts()["encoder left (jog)"].text == "jog ended: no wheel feedback for 0.03 s"


def test_velocity_drive_gets_its_feedback_only_once_enabled() -> None:
    # ODrive/CiA 402: no feedback is due before the drives are enabled.
    drive = ScriptedDrive("odrive")
    drive.feedback_only_enabled = True
    rig = Rig(drive)
    rig.run()
    assert all(v.ok for v in rig.jog.verdicts()), [v.line() for v in rig.jog.verdicts()]


def test_drives_not_enabled_in_0_5_s_end_the_jog() -> None:
    drive = ScriptedDrive("odrive")
    drive.never_enable = True
    drive.feedback = lambda _now: False  # a velocity drive that is not enabled sends nothing
    rig = Rig(drive)
    ticks = rig.run()
    assert kinds(ticks) == ["brake", "enable", "brake"]
    assert runs(ticks)[1] == ("enable", s(0.30), 50)  # 0.500 s armed at zero, then BRAKE
    assert rig.verdicts()["encoder left (jog)"].text == "jog ended: drives not enabled in time"


def test_brake_holds_until_the_drives_show_disabled() -> None:
    drive = ScriptedDrive("odrive")
    drive.disable_after_s = 0.5
    rig = Rig(drive)
    ticks = rig.run()
    r = runs(ticks)
    assert r[4][0] == "brake" and r[4][2] == 52  # 0.3 s, then until the drives show it
    assert rig.jog.results[0].window_s == pytest.approx(1.00, abs=1e-9)


def test_brake_waits_at_most_one_second_more_for_a_drive_that_stays_enabled() -> None:
    drive = ScriptedDrive("odrive")
    drive.never_disable = True
    rig = Rig(drive)
    ticks = rig.run()
    r = runs(ticks)
    assert r[4][0] == "brake" and r[4][2] == 131  # BRAKE_S 0.3 s + 1.0 s, then on
    assert rig.jog.results[0].window_s == pytest.approx(1.00, abs=1e-9)


def test_ramp_waits_for_the_jogged_wheel_to_stand_still() -> None:
    drive = ScriptedDrive("odrive")
    drive.lag_s = 0.1  # the wheel follows the set-point 0.1 s late
    ticks = Rig(drive).run()
    ramp = [t for t in ticks if t.state is NodeState.SAFE_STOP and t.t_ns < s(3.0)]
    at_zero = [t for t in ramp if t.left == 0.0]
    assert len(at_zero) >= 5  # held at zero targets until the wheel stopped turning


# ----------------------------------------------------------------------------- the verdicts
def test_swapped_encoders_are_named() -> None:
    drive = ScriptedDrive("odrive")
    drive.couple = 1.0  # the right encoder sees the left wheel too
    rig = Rig(drive)
    rig.run()
    left = rig.verdicts()["encoder left (jog)"]
    assert not left.ok
    assert left.text.startswith("the right encoder moved too (+1.")
    assert left.text.endswith("wheels or node ids swapped?")


def test_jog_speed_follows_a_lower_wheel_limit() -> None:
    cfg = ControllerConfig()
    cfg = replace(cfg, safety=replace(cfg.safety, max_wheel_target_radps=0.4)).validate()
    rig = Rig(ScriptedDrive("odrive"), cfg)
    ticks = rig.run()
    assert max(t.left for t in ticks) == 0.4
    left = rig.verdicts()["encoder left (jog)"]
    assert left.ok, left.line()
    assert left.text.startswith("forward, ")
    assert "32768 configured (" in left.text
    assert left.text.endswith("commanded +0.40 rad/s, measured +0.40 rad/s")


def _result(**kw: float | str) -> WheelResult:
    base: dict[str, float | str] = {"window_rad": 1.0, "window_s": 1.0, "jogged_rad": 1.6}
    base.update(kw)
    return WheelResult("left", 1.0, **base)  # type: ignore[arg-type]


def test_an_aborted_wheel_fails() -> None:
    v = wheel_verdict(_result(abort="interrupted"), 32768)
    assert (v.ok, v.text) == (False, "jog ended: interrupted")


def test_a_full_one_second_window_is_measured() -> None:
    v = wheel_verdict(_result(window_s=1.0), 32768)
    assert v.ok, v.line()


@pytest.mark.parametrize(("other_rad", "ok"), [(0.3, True), (0.4, True), (0.41, False)])
def test_the_other_wheel_may_turn_a_quarter_of_the_jogged_one(other_rad: float, ok: bool) -> None:
    v = wheel_verdict(_result(other_rad=other_rad, jogged_rad=1.6), 32768)
    assert v.ok is ok, v.line()


@pytest.mark.parametrize("kind", ["odrive", "afc"])
def test_lost_feedback_ends_the_jog_when_it_is_30_ms_old_as_in_the_node(kind: str) -> None:
    # The jog uses the node's rule (docs/safety.md W4: encoder_timeout_s 0.030 s, stale at
    # that age: 2 lost 10 ms frames do not trip, the 3rd does). The last sample is read at
    # 1.00 s: the brake comes on the tick at 1.03 s, not a frame later.
    drive = ScriptedDrive(kind)
    drive.feedback = lambda now: now < s(1.00)
    rig = Rig(drive)
    ticks = rig.run()
    assert kinds(ticks) == ["brake", "enable", "run L", "brake"]
    assert runs(ticks)[3][1] == s(1.03)


@pytest.mark.parametrize(("abort_s", "ramped"), [(1.02, True), (1.03, False)])
def test_a_stop_ramps_only_on_feedback_younger_than_30_ms(abort_s: float, ramped: bool) -> None:
    # Ctrl-C while the last sample (read at 1.00 s) is 20 ms old: the controlled stop; at
    # 30 ms old the feedback is stale (W4's rule) and the stop brakes at once.
    drive = ScriptedDrive("odrive")
    drive.feedback = lambda now: now < s(1.00)
    rig = Rig(drive, abort_at_s=abort_s)
    ticks = rig.run()
    want = (
        ["brake", "enable", "run L", "ramp", "brake"]
        if ramped
        else ["brake", "enable", "run L", "brake"]
    )
    assert kinds(ticks) == want
