"""The controller's safety behaviour on the virtual bus, lock-step (docs/safety.md;
the many-trial versions are in benchmarks/bench_safety_trials.py)."""

from __future__ import annotations

import itertools
import logging
import math
import random
import time
from collections.abc import Callable
from typing import Any

import can
import pytest

from afc_embedded.config import ControllerConfig, SafetyConfig
from afc_embedded.control.types import LawStatus
from afc_embedded.protocol.codec import PROTECTED_MESSAGES, FrameClass, WheelchairCodec
from afc_embedded.runtime.clock import MonotonicClock
from afc_embedded.runtime.lifecycle import NodeState, StopReason
from afc_embedded.runtime.scheduler import FixedRateScheduler, PeriodicTask
from sim_plant.faults import FaultSpec, FaultType, Wheel

from .conftest import (
    T_NS,
    MotorCmd,
    Rig,
    assert_commands_sane,
    encoder_silence_trial,
    lost_frames_trial,
)

RigFactory = Callable[..., Rig]
ENC = "WheelEncoders"


def _injector(rig: Rig, fn: Callable[[int], None]) -> None:
    """A tester task run every tick after the plant and before the controller."""
    sched = FixedRateScheduler("tester", [PeriodicTask("inject", T_NS, fn)])
    rig.executor.schedulers.insert(rig.executor.schedulers.index(rig.controller.scheduler), sched)


def _motor(rig: Rig, msg: can.Message) -> tuple[int, float, float]:
    s = rig.recorder.decode_raw(msg)
    return int(s["Mode"]), float(s["LeftSetpoint"]), float(s["RightSetpoint"])


def _command_trace(rig: Rig) -> list[tuple[int, int, float, float]]:
    return [(c.t_ns, c.mode, c.left, c.right) for c in rig.recorder.motor_commands()]


# ------------------------------------------------------------------ 1. encoder silence
def test_encoder_silence_stops_within_3t_plus_one_period() -> None:
    rnd = random.Random(2024)
    trials = [
        encoder_silence_trial(rnd.uniform(0.2, 3.0), rnd.randrange(0, T_NS)) for _ in range(25)
    ]
    for tr in trials:
        assert tr.moving_before
        assert tr.reason == "ENCODER_STALE"
        assert 0 < tr.latency_ns <= 3 * T_NS + T_NS, tr
        # Encoders came back after 0.3 s with the run switch still pressed: still nothing.
        assert tr.nonzero_after == 0, tr


# ------------------------------------------------------------------ 2. consecutive losses
@pytest.mark.parametrize("offset_ns", [0, 2_500_000, 7_300_000, 9_900_000])
def test_two_lost_frames_do_not_trip_three_do(offset_ns: int) -> None:
    two = lost_frames_trial(2, 0.7, offset_ns)
    assert not two.tripped, two
    assert two.some_lost == 1 and two.wrong_sequence == 0, two
    three = lost_frames_trial(3, 0.7, offset_ns)
    assert three.tripped and three.reason == "ENCODER_STALE", three


# ------------------------------------------------------------------ 3. 1 % frame loss
def test_one_percent_encoder_loss_no_false_stop_and_lost_count_matches(
    rig_factory: RigFactory,
) -> None:
    rig = rig_factory(
        faults=[FaultSpec(type=FaultType.FRAME_DROP, probability=0.01, message=ENC)],
        seed=42,
        record=False,
    )
    counters: list[int] = []
    enc_id = rig.controller.codec.frame_id(ENC)
    rig.controller.frame_tap = lambda m: (
        counters.append(m.data[1] & 0x0F) if m.arbitration_id == enc_id else None
    )
    rig.arm()
    done = rig.run_until(lambda: rig.state() is not NodeState.RUNNING, 80.0)
    assert done
    lc = rig.controller.lifecycle
    assert (lc.state, lc.reason) == (NodeState.DISARMED, StopReason.TRAJECTORY_DONE)
    dropped = rig.plant.counters.frames_dropped
    # The plant drops before its bus: every tick not sent on the bus was dropped.
    assert dropped == rig.plant.counters.ticks - rig.plant_proxy.sent_of(ENC) >= 40
    gaps = [(b - a) % 16 - 1 for a, b in itertools.pairwise(counters)]
    c = rig.controller.codec.counters
    # Each lost frame shows up as a counter gap of an OK_SOME_LOST frame, and nowhere else.
    assert sum(gaps) == dropped
    assert c[(ENC, FrameClass.OK_SOME_LOST)] == sum(1 for g in gaps if g > 0)
    assert c[(ENC, FrameClass.WRONG_SEQUENCE)] == 0
    assert c[(ENC, FrameClass.OK)] + c[(ENC, FrameClass.OK_SOME_LOST)] == len(counters)


def test_builtin_frame_loss_scenario_circuit_no_false_stop() -> None:
    from sim_plant.harness import ClosedLoop, LoopOptions

    loop = ClosedLoop(LoopOptions(scenario="frame-loss-1pct"))
    try:
        r = loop.run().report
    finally:
        loop.close()
    assert (r["final_state"], r["stop_reason"]) == ("DISARMED", "TRAJECTORY_DONE"), r
    assert loop.plant.counters.frames_dropped > 100  # 1 % of ~20 000 plant frames
    assert r["rmse_position_m"] <= 0.05


# ------------------------------------------------------------------ 5. duplicates
def test_duplicated_frames_are_repeated_and_not_used(rig_factory: RigFactory) -> None:
    dup = rig_factory(faults=[FaultSpec(type=FaultType.FRAME_DUPLICATE, message=ENC)])
    ref = rig_factory()
    for r in (dup, ref):
        r.arm()
        r.run_for(3.0)
    c = dup.controller.codec.counters
    sent = dup.plant_proxy.sent_of(ENC)
    assert c[(ENC, FrameClass.REPEATED)] == sent // 2 == c[(ENC, FrameClass.OK)]
    assert dup.controller.encoders.updates == sent // 2
    # Odometry and every command exactly as without the duplicates: nothing double-counted.
    assert dup.controller.odometry == ref.controller.odometry
    assert _command_trace(dup) == _command_trace(ref)
    assert dup.state() is NodeState.RUNNING


# ------------------------------------------------------------------ 6. replay
def test_replayed_log_after_silence_does_not_move(rig_factory: RigFactory) -> None:
    rig = rig_factory()
    rig.arm()
    rig.run_for(1.0)
    t_rec = rig.now_ns
    rig.run_for(1.0)  # record one second of driving: run request active throughout
    ctrl_codec = rig.controller.codec
    ctrl_ids = {
        ctrl_codec.frame_id(n)
        for n in ("MotorCommand", "ControllerStatus", "TrackingState", "ReferenceState")
    }
    log = [
        f for f in rig.recorder.frames if f.t_ns >= t_rec and f.msg.arbitration_id not in ctrl_ids
    ]
    assert len(log) > 300
    # Silence: the plant and the supervisor die.
    rig.executor.schedulers.remove(rig.plant.scheduler)
    rig.supervisor.silent = True
    rig.run_for(0.5)
    assert rig.state() is NodeState.SAFE_STOP
    t_silence = rig.now_ns
    # Replay the recorded frames with their original spacing.
    queue = list(log)
    shift = rig.now_ns - log[0].t_ns

    def replay(now_ns: int) -> None:
        while queue and queue[0].t_ns + shift <= now_ns:
            rig.tester.send(queue.pop(0).msg)

    sched = FixedRateScheduler("replay", [PeriodicTask("replay", T_NS // 2, replay)])
    rig.executor.schedulers.insert(0, sched)
    rig.run_for(1.2)
    assert not queue
    assert (
        rig.controller.drive.updates > 0
        or ctrl_codec.counters[("DriveCommand", FrameClass.WRONG_SEQUENCE)] > 0
    )
    assert rig.state() is NodeState.SAFE_STOP
    after = rig.commands_after(t_silence)
    assert len(after) >= 100
    assert all(c.zero for c in after)


# ------------------------------------------------------------------ 7/8. garbage
def _flipped(msg: can.Message, bits: tuple[int, ...]) -> can.Message:
    data = bytearray(msg.data)
    for b in bits:
        data[b // 8] ^= 1 << (b % 8)
    return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False, dlc=8, data=data)


def test_every_1_2_3_bit_flip_of_protected_frames_is_rejected() -> None:
    tx = WheelchairCodec.from_dbc()
    values: dict[str, dict[str, float | int]] = {
        "WheelEncoders": {"LeftCount": 123456, "RightCount": 654321},
        "DriveCommand": {"RunRequest": 1, "StopRequest": 0, "TrajectorySelect": 1},
        "MotorCommand": {"Mode": 1, "LeftSetpoint": 3.5, "RightSetpoint": -2.25},
    }
    flips = [c for n in (1, 2, 3) for c in itertools.combinations(range(64), n)]
    assert len(flips) == 64 + 2016 + 41664
    crc_passed = 0
    for name, v in values.items():
        rx = WheelchairCodec.from_dbc()
        for counter in (1, 6, 11, 15):
            prime = tx.encode(name, v, counter=(counter - 1) % 16)
            good = tx.encode(name, v, counter=counter)
            rx.reset_receivers([name])
            rx.decode(prime)  # the receiver now expects `counter` (window 2)
            for bits in flips:
                d = rx.decode(_flipped(good, bits))
                assert not d.accepted, (name, counter, bits, d.frame_class)
                if d.frame_class is not FrameClass.WRONG_CRC:
                    # CRC passed (a flipped counter nibble picks another DataID byte) and
                    # the counter check caught it; it re-synced the receiver: re-prime.
                    crc_passed += 1
                    rx.reset_receivers([name])
                    rx.decode(prime)
            assert rx.decode(good).frame_class is FrameClass.OK
    # Reported figure: flips that only the counter check stopped (see the benchmark).
    assert crc_passed < 0.02 * len(flips) * 12


def test_corrupted_and_malformed_frames_are_not_acted_on(rig_factory: RigFactory) -> None:
    """Flipped protected frames, wrong DLC, unknown and extended ids, remote and error
    frames, and a flood, injected every tick into a running loop: not one decision changes."""
    rig = rig_factory()
    ref = rig_factory()
    rnd = random.Random(7)
    tx = WheelchairCodec.from_dbc()
    injected = {"flip": 0, "dlc": 0, "unknown": 0, "error": 0, "remote": 0}

    def garbage(now_ns: int) -> None:
        for name in ("WheelEncoders", "ImuYawRate", "DriveCommand"):
            last = rig.recorder.of(name) or rig.plant_proxy.log_of(name)
            if not last:
                continue
            m = last[-1].msg
            k = (m.data[1] & 0x0F) + 1
            raw = rig.recorder.decode_raw(m)
            vals = {s: v for s, v in raw.items() if not s.startswith("E2E_")}
            good = tx.encode(name, vals, counter=k % 16)
            for _ in range(20):
                bits = tuple(rnd.sample(range(64), rnd.randint(1, 3)))
                rig.tester.send(_flipped(good, bits))
                injected["flip"] += 1
            rig.tester.send(
                can.Message(
                    arbitration_id=m.arbitration_id,
                    is_extended_id=False,
                    data=bytes(good.data[: rnd.randint(0, 7)]),
                )
            )
            injected["dlc"] += 1
            rig.tester.send(
                can.Message(
                    arbitration_id=m.arbitration_id,
                    is_remote_frame=True,
                    is_extended_id=False,
                    dlc=8,
                )
            )
            injected["remote"] += 1
            rig.tester.send(
                can.Message(arbitration_id=m.arbitration_id, is_extended_id=True, data=good.data)
            )  # same number, 29-bit: not ours
            injected["unknown"] += 1
        for _ in range(60):  # flood of unknown ids
            rig.tester.send(
                can.Message(
                    arbitration_id=rnd.choice([0x001, 0x7FF, 0x123]),
                    is_extended_id=False,
                    data=rnd.randbytes(8),
                )
            )
            injected["unknown"] += 1
        rig.tester.send(can.Message(is_error_frame=True))
        injected["error"] += 1

    _injector(rig, garbage)
    _injector(ref, lambda _t: None)
    for r in (rig, ref):
        r.arm()
        r.run_for(3.0)
    assert rig.state() is NodeState.RUNNING
    assert _command_trace(rig) == _command_trace(ref)
    assert rig.controller.odometry == ref.controller.odometry
    c = rig.controller.codec.counters
    for name in ("WheelEncoders", "ImuYawRate", "DriveCommand"):
        # A flip in the counter nibble can pass the CRC (it selects another DataID byte);
        # the counter check rejects it (WRONG_SEQUENCE) and re-syncs on it, so the next
        # genuine frame is rejected too: at most one genuine frame per such pair is lost.
        ok = c[(name, FrameClass.OK)] + c[(name, FrameClass.OK_SOME_LOST)]
        ref_ok = ref.controller.codec.counters[(name, FrameClass.OK)]
        assert ref_ok - c[(name, FrameClass.WRONG_SEQUENCE)] // 2 <= ok <= ref_ok
    rejected = sum(
        n for (name, cls), n in c.items() if cls not in (FrameClass.OK, FrameClass.OK_SOME_LOST)
    )
    # Everything injected after arming was received and rejected (before: a few ticks more).
    assert rejected >= sum(injected.values()) * 0.9
    assert c[("<unknown>", FrameClass.ERROR_FRAME)] >= injected["error"] * 0.9
    assert rig.controller.counters.rx_backlog == 0
    st = rig.controller.scheduler.task("control").stats
    assert st.period_min_ns == st.period_max_ns == T_NS
    assert rig.controller.scheduler.overruns() == 0
    assert_commands_sane(rig.recorder.motor_commands())


def test_random_frames_on_protected_ids_no_exception_and_counted(rig_factory: RigFactory) -> None:
    """Random payloads on every protected id (both directions). An 8-bit CRC lets about
    1/256 through to the counter check, so acceptance is possible; the figure over 10^5
    frames is in the benchmark. Here: no exception, the period holds, every frame is
    classified, and nothing accepted produces an insane command."""
    rig = rig_factory()
    rnd = random.Random(11)
    ids = [rig.tester_codec.frame_id(n) for n in sorted(PROTECTED_MESSAGES)]
    sent = [0]

    def noise(now_ns: int) -> None:
        for _ in range(30):
            rig.tester.send(
                can.Message(
                    arbitration_id=rnd.choice(ids), is_extended_id=False, data=rnd.randbytes(8)
                )
            )
            sent[0] += 1

    rig.arm()
    _injector(rig, noise)
    rig.run_for(3.0)
    st = rig.controller.scheduler.task("control").stats
    assert st.period_min_ns == st.period_max_ns == T_NS
    assert sent[0] >= 30 * 300
    # The controller's own commands (the bus also carries the random MotorCommand ids).
    own = [MotorCmd(f.t_ns, *_motor(rig, f.msg)) for f in rig.ctrl_proxy.log_of("MotorCommand")]
    assert len(own) >= 300
    assert_commands_sane(own)
    total = sum(
        n
        for (_, cls), n in rig.controller.codec.counters.items()
        if cls is not FrameClass.NO_NEW_DATA
    )
    c = rig.controller.counters
    # The random MotorCommand/ControllerStatus/... ids are other nodes' messages: skipped
    # before decode, and counted as such; every other frame is classified.
    assert c.frames_foreign > 0
    assert total + c.frames_foreign == c.frames_received


# ------------------------------------------------------------------ 9. jumping encoders
@pytest.mark.parametrize("wheel", [Wheel.LEFT, Wheel.RIGHT])
def test_encoder_spike_faults_within_2t(rig_factory: RigFactory, wheel: Wheel) -> None:
    rig = rig_factory(
        faults=[
            FaultSpec(
                type=FaultType.ENCODER_SPIKE,
                wheel=wheel,
                amplitude=1000.0,
                probability=1.0,
                onset_s=1.0,
                duration_s=0.005,
            )
        ]
    )
    rig.arm()
    rig.run_for(2.0)
    frames = rig.plant_proxy.log_of(ENC)
    sigs = [rig.recorder.raw_signals(f) for f in frames]
    key = "LeftCount" if wheel is Wheel.LEFT else "RightCount"
    jumps = [
        f.t_ns
        for f, a, b in zip(frames[1:], sigs, sigs[1:], strict=False)
        if abs(b[key] - a[key]) > 500
    ]
    assert jumps, "the spike fault never fired"
    t_bad = jumps[0]
    lc = rig.controller.lifecycle
    assert (lc.state, lc.reason) == (NodeState.FAULT, StopReason.PLAUSIBILITY)
    first_zero = next(c for c in rig.commands_after(t_bad - 1) if c.zero)
    assert first_zero.t_ns - t_bad <= 2 * T_NS
    assert not any(c.nonzero for c in rig.commands_after(first_zero.t_ns))
    assert rig.controller.counters.plausibility >= 1


# ------------------------------------------------------------------ 10. a bad law
def _bad_step(kind: str) -> Callable[..., Any]:
    # The cascade's signature: (state, ref, meas, wheels, geometry). A stand-in with fewer
    # parameters would raise TypeError on every call and test the "raise" path three times.
    def step(s: Any, ref: Any, meas: Any, wheels: Any, geometry: Any = None) -> Any:
        if kind == "raise":
            raise ZeroDivisionError("injected")
        bad = math.nan if kind == "nan" else math.inf
        return s, (bad, 1.0), LawStatus()

    return step


@pytest.mark.parametrize("kind", ["nan", "inf", "raise"])
def test_law_nan_or_raise_gives_zero_commands(
    rig_factory: RigFactory,
    kind: str,
    caplog: pytest.LogCaptureFixture,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rig = rig_factory()
    rig.arm()
    rig.run_for(1.0)
    assert rig.wheel_speed() > 0.5
    t_bad = rig.now_ns
    monkeypatch.setattr(rig.controller.cascade, "step", _bad_step(kind))
    with caplog.at_level(logging.WARNING, logger="afc.controller"):
        rig.run_for(1.0)
    lc = rig.controller.lifecycle
    assert lc.state is NodeState.SAFE_STOP and lc.reason is StopReason.NOT_FINITE
    assert rig.controller.counters.not_finite == 1
    raised = [r for r in caplog.records if "control law raised" in r.getMessage()]
    # A NaN or Inf is found by the node's finite check, not by an exception in the law.
    assert len(raised) == (1 if kind == "raise" else 0), [r.getMessage() for r in raised]
    after = rig.commands_after(t_bad)
    assert len(after) == 100
    assert all(c.zero for c in after), [c for c in after if not c.zero][:3]
    assert_commands_sane(rig.recorder.motor_commands())


def test_law_raising_during_the_stop_ramp_does_not_crash(
    rig_factory: RigFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    rig = rig_factory()
    rig.arm()
    rig.run_for(1.0)

    def bad_hold(*_a: Any) -> Any:
        raise FloatingPointError("injected in hold")

    monkeypatch.setattr(rig.controller.cascade, "hold", bad_hold)
    t_stop = rig.now_ns
    rig.supervisor.stop = True
    rig.run_for(0.5)  # must not raise out of the executor
    assert rig.state() is NodeState.SAFE_STOP
    after = rig.commands_after(t_stop + 2 * T_NS * 2)
    assert after and all(c.zero for c in after)


# ------------------------------------------------------------------ 13. bus errors
def test_send_raises_safe_stop_one_log_line_no_traceback(
    rig_factory: RigFactory, caplog: pytest.LogCaptureFixture
) -> None:
    rig = rig_factory()
    rig.arm()
    rig.run_for(1.0)
    with caplog.at_level(logging.DEBUG):
        rig.ctrl_proxy.fail_send = True
        rig.run_for(0.5)
    lc = rig.controller.lifecycle
    assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.BUS_ERROR)
    bus_lines = [r for r in caplog.records if "bus error" in r.getMessage()]
    assert len(bus_lines) == 1, [r.getMessage() for r in caplog.records]
    assert all(r.exc_info is None and r.exc_text is None for r in caplog.records)
    assert rig.controller.counters.send_errors >= 50
    # The plant stops by itself meanwhile.
    assert rig.plant.counters.command_timeouts == 1
    # Bus back: still latched (switch held), nothing moves; re-arm is the only way out.
    rig.ctrl_proxy.fail_send = False
    t_back = rig.now_ns
    rig.run_for(1.0)
    assert rig.state() is NodeState.SAFE_STOP
    assert rig.wheel_speed() < 0.05
    assert all(c.zero for c in rig.commands_after(t_back + 5 * T_NS))
    n0 = rig.controller.counters.nonzero_commands
    rig.arm()
    # The re-armed reference restarts at rest behind the chair: it waits, then drives.
    rig.run_for(3.0)
    assert rig.state() is NodeState.RUNNING
    assert rig.controller.counters.nonzero_commands > n0
    assert rig.wheel_speed() > 0.1


def test_recv_raises_safe_stop(rig_factory: RigFactory) -> None:
    rig = rig_factory()
    rig.arm()
    rig.run_for(1.0)
    rig.ctrl_proxy.fail_recv = True
    rig.run_for(0.1)
    assert rig.controller.lifecycle.reason in (StopReason.BUS_ERROR, StopReason.ENCODER_STALE)
    assert rig.state() is NodeState.SAFE_STOP


# ------------------------------------------------------------------ 14. wall clock steps
def test_monotonic_clock_ignores_wall_clock_steps(monkeypatch: pytest.MonkeyPatch) -> None:
    real = time.time
    step = [0.0]

    def stepped() -> float:
        step[0] = -step[0] if step[0] else 3600.0
        return real() + step[0]

    monkeypatch.setattr(time, "time", stepped)
    clk = MonotonicClock()
    samples = [clk.now_ns() for _ in range(1000)]
    assert all(b >= a for a, b in itertools.pairwise(samples))
    assert samples[-1] - samples[0] < 10**9  # an hour step would be 3.6e12 ns
    t0 = clk.now_ns()
    clk.sleep_until(t0 + 1_000_000)
    assert clk.now_ns() >= t0 + 1_000_000


def test_timeouts_fire_in_lockstep_with_wall_clock_stepped(monkeypatch: pytest.MonkeyPatch) -> None:
    real = time.time
    flip = [1.0]

    def stepped() -> float:
        flip[0] = -flip[0]
        return real() + 3600.0 * flip[0]

    monkeypatch.setattr(time, "time", stepped)
    tr = encoder_silence_trial(1.0, 4_000_000)
    assert tr.moving_before and tr.reason == "ENCODER_STALE"
    assert 3 * T_NS <= tr.latency_ns <= 4 * T_NS
    assert tr.nonzero_after == 0


# ------------------------------------------------------------------ 15. a stall
def _stall_once(rig: Rig, stall_ns: int) -> None:
    task = rig.controller.scheduler.task("control")
    orig = task.fn
    fired = [False]

    def stalled(now_ns: int) -> None:
        orig(now_ns)
        if not fired[0]:
            fired[0] = True
            rig.clock.advance(stall_ns)

    task.fn = stalled


def test_100ms_stall_counts_overruns_and_stops(rig_factory: RigFactory) -> None:
    rig = rig_factory()
    rig.arm()
    rig.run_for(1.0)
    _stall_once(rig, 100_000_000)
    rig.run_for(0.2)
    ctrl = rig.controller
    assert ctrl.scheduler.task("control").stats.overruns == 10
    status = [rig.recorder.raw_signals(f) for f in rig.recorder.of("ControllerStatus")]
    assert status[-1]["Overruns"] >= 10
    # 10 lost activations in a row exceed the budget of 3: a safe stop, for that reason.
    assert (ctrl.lifecycle.state, ctrl.lifecycle.reason) == (
        NodeState.SAFE_STOP,
        StopReason.OVERRUN,
    )


def test_short_stall_within_budget_is_counted_not_tripped(rig_factory: RigFactory) -> None:
    rig = rig_factory()
    rig.arm()
    rig.run_for(1.0)
    _stall_once(rig, 15_000_000)  # one lost activation
    rig.run_for(0.3)
    assert rig.controller.scheduler.task("control").stats.overruns == 1
    assert rig.state() is NodeState.RUNNING


# ------------------------------------------------------------------ 16. stop request
def test_stop_request_ramps_at_configured_decel_then_brakes_latched(
    rig_factory: RigFactory,
) -> None:
    cfg = ControllerConfig(safety=SafetyConfig(safe_stop_decel_mps2=1.5))
    rig = rig_factory(cfg=cfg)
    rig.arm()
    rig.run_for(4.0)
    assert rig.wheel_speed() > 1.0
    targets: list[tuple[float, float]] = []
    speeds: list[float] = []

    def watch(_t: int) -> None:
        if rig.state() is NodeState.SAFE_STOP:
            t = rig.controller._stop_targets
            targets.append((t.left_radps, t.right_radps))
            speeds.append(rig.wheel_speed())

    t_stop = rig.now_ns
    rig.supervisor.stop = True
    rig.run_for(2.0, on_tick=watch)
    lc = rig.controller.lifecycle
    assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.STOP_REQUEST)
    step = 1.5 / cfg.geometry.wheel_radius_m * cfg.rates.control_period_s
    # Distinct per-tick target values (on_tick also fires between control ticks).
    seq = [targets[0]]
    for t in targets[1:]:
        if t != seq[-1]:
            seq.append(t)
    assert len(seq) > 10
    for a, b in itertools.pairwise(seq):
        for x, y in zip(a, b, strict=True):
            assert abs(y) <= abs(x)
            assert abs(x) - abs(y) == pytest.approx(step, abs=1e-9) or y == 0.0
    assert seq[-1] == (0.0, 0.0)
    cmds = rig.commands_after(t_stop)
    ramp = [c for c in cmds if c.mode == 1]
    assert len(ramp) >= 10  # a ramp, not an instant brake
    first_brake = next(c for c in cmds if c.zero)
    assert all(c.zero for c in cmds if c.t_ns >= first_brake.t_ns)
    assert rig.wheel_speed() < 0.1
    # The chair's own deceleration follows the ramp (within the inner loop's lag).
    # Latched: stop cleared but run still held -> stays stopped.
    rig.supervisor.stop = False
    rig.run_for(0.5)
    assert rig.state() is NodeState.SAFE_STOP
    rig.supervisor.run = False
    rig.run_for(0.2)
    assert rig.state() is NodeState.DISARMED
    rig.supervisor.run = True
    rig.run_for(0.2)
    assert rig.state() is NodeState.RUNNING


def test_unencodable_frame_trips_on_the_next_tick(
    rig_factory: RigFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A value the strict codec refuses (raised while sending, after the lifecycle step of
    its tick) must still trip the node: the trip may not be lost at the next tick."""
    from afc_embedded.protocol.errors import EncodeError

    rig = rig_factory()
    rig.arm()
    rig.run_for(1.0)
    codec = rig.controller.codec
    real = codec.encode
    failed = [0]

    def encode(name: str, values: Any, **kw: Any) -> can.Message:
        if name == "ControllerStatus" and not failed[0]:
            failed[0] += 1
            raise EncodeError("ControllerStatus.LastCycleTime is not finite: nan")
        return real(name, values, **kw)

    monkeypatch.setattr(codec, "encode", encode)
    rig.run_for(0.2)
    assert failed[0] == 1
    lc = rig.controller.lifecycle
    assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.NOT_FINITE)
