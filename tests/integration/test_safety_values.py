"""Each documented safety value, stated literally (docs/safety.md): changing the code's
constant must fail one of these tests. Lock-step on the simulated clock."""

from __future__ import annotations

import random
import time
from collections.abc import Callable
from typing import Any

import can
import pytest

from afc_embedded.control.types import LawStatus
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.clock import MonotonicClock
from afc_embedded.runtime.lifecycle import NodeState, StopReason
from afc_embedded.runtime.scheduler import FixedRateScheduler, PeriodicTask
from sim_plant.model import ChairParams
from sim_plant.node import STATE_FAULT, STATE_TIMEOUT, PlantNode
from sim_plant.scenario import load_scenario

from .conftest import T_NS, Rig

RigFactory = Callable[..., Rig]
MS = 1_000_000
RUN: dict[str, float | int] = {"RunRequest": 1, "StopRequest": 0, "TrajectorySelect": 0}
RELEASE: dict[str, float | int] = {"RunRequest": 0, "StopRequest": 0, "TrajectorySelect": 0}


def _drop(rig: Rig, name: str) -> None:
    fid = rig.plant.codec.frame_id(name)
    rig.plant_proxy.drop = lambda m: m.arbitration_id == fid


def _stop_latency_ns(rig: Rig, name: str, reason: StopReason) -> int:
    """Drop ``name`` from the plant from now on; time from its last frame to the trip."""
    _drop(rig, name)
    last = rig.plant_proxy.log_of(name)[-1].t_ns
    assert rig.run_until(lambda: rig.state() is not NodeState.RUNNING, 0.5)
    assert rig.controller.lifecycle.reason is reason, rig.controller.lifecycle
    return rig.now_ns - last


# ------------------------------------------------------------------ arming debounce: 3 frames
def _silent_released(rig: Rig) -> int:
    rig.supervisor.run = False
    rig.run_for(0.2)
    assert rig.state() is NodeState.DISARMED
    rig.supervisor.silent = True
    probe = rig.supervisor.codec.encode("DriveCommand", RELEASE)
    return ((probe.data[1] & 0x0F) + 1) % 16


def test_arming_needs_exactly_3_agreeing_frames(rig_factory: RigFactory) -> None:
    rig = rig_factory()
    counter = _silent_released(rig)
    for k in range(2):
        rig.send("DriveCommand", RUN, counter=(counter + k) % 16)
        rig.run_for(0.02)
    assert rig.state() is NodeState.DISARMED  # 2 frames: not yet
    rig.send("DriveCommand", RUN, counter=(counter + 2) % 16)
    rig.run_for(0.02)
    assert rig.state() is NodeState.RUNNING  # the 3rd frame arms


def test_returning_drive_stream_starts_unconfirmed(rig_factory: RigFactory) -> None:
    """Release confirmed, stream lost, stream back with the switch pressed: the old
    confirmed release must not count, so the chair does not arm without a new release."""
    rig = rig_factory()
    counter = _silent_released(rig)  # release confirmed by the supervisor's stream
    rig.run_for(0.3)  # DriveCommand stale (100 ms)
    assert not rig.controller.drive.fresh(rig.now_ns)
    for k in range(20):
        rig.send("DriveCommand", RUN, counter=(counter + k) % 16)
        rig.run_for(0.02)
    assert rig.state() is NodeState.DISARMED
    assert rig.controller.counters.nonzero_commands == 0


# ------------------------------------------------------------------ watchdogs: 30 / 30 / 100 ms
def test_encoder_watchdog_is_30_ms(rig_factory: RigFactory) -> None:
    rig = rig_factory()
    rig.arm()
    rig.run_for(1.0)
    lat = _stop_latency_ns(rig, "WheelEncoders", StopReason.ENCODER_STALE)
    assert 30 * MS <= lat <= 30 * MS + 10 * MS


def test_gyro_watchdog_is_30_ms(rig_factory: RigFactory) -> None:
    rig = rig_factory()
    rig.arm()
    rig.run_for(1.0)
    lat = _stop_latency_ns(rig, "ImuYawRate", StopReason.GYRO_STALE)
    assert 30 * MS <= lat <= 30 * MS + 10 * MS


def test_drive_command_watchdog_is_100_ms(rig_factory: RigFactory) -> None:
    rig = rig_factory()
    rig.arm()
    rig.run_for(1.0)
    rig.supervisor.silent = True
    sup = rig.supervisor.codec.frame_id("DriveCommand")
    last = max(f.t_ns for f in rig.recorder.frames if f.msg.arbitration_id == sup)
    assert rig.run_until(lambda: rig.state() is not NodeState.RUNNING, 0.5)
    assert rig.controller.lifecycle.reason is StopReason.DRIVE_COMMAND_LOST
    lat = rig.now_ns - last
    assert 100 * MS <= lat <= 100 * MS + 10 * MS


# ------------------------------------------------------------------ overrun budget: 3
def _stall(rig: Rig, stall_ns: int) -> None:
    task = rig.controller.scheduler.task("control")
    orig = task.fn
    fired = [False]

    def stalled(now_ns: int) -> None:
        orig(now_ns)
        if not fired[0]:
            fired[0] = True
            rig.clock.advance(stall_ns)

    task.fn = stalled


@pytest.mark.parametrize(("lost", "trips"), [(2, False), (3, True)])
def test_overrun_budget_is_3(rig_factory: RigFactory, lost: int, trips: bool) -> None:
    """``lost`` activations counted as missed by the scheduler before one tick (the sensors
    stay fresh, so only the overrun budget decides)."""
    rig = rig_factory()
    rig.arm()
    rig.run_for(1.0)
    rig.controller.scheduler.task("control").stats.overruns += lost
    rig.run_for(0.05)
    lc = rig.controller.lifecycle
    if trips:
        assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.OVERRUN)
    else:
        assert lc.state is NodeState.RUNNING, lc


def test_a_real_stall_of_3_periods_trips(rig_factory: RigFactory) -> None:
    rig = rig_factory()
    rig.arm()
    rig.run_for(1.0)
    _stall(rig, 3 * T_NS + T_NS // 2)
    rig.run_for(0.1)
    assert rig.controller.scheduler.task("control").stats.overruns == 3
    assert rig.state() is NodeState.SAFE_STOP


# ------------------------------------------------------------------ the law's status flag
def test_law_status_not_finite_stops_even_with_finite_volts(
    rig_factory: RigFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    rig = rig_factory()
    rig.arm()
    rig.run_for(1.0)
    real = rig.controller.cascade.step

    def step(*a: Any) -> Any:
        s, volts, _ = real(*a)
        return s, volts, LawStatus(finite=False)

    monkeypatch.setattr(rig.controller.cascade, "step", step)
    t_bad = rig.now_ns
    rig.run_for(0.05)
    lc = rig.controller.lifecycle
    assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.NOT_FINITE)
    assert rig.controller.counters.not_finite == 1
    assert all(c.zero for c in rig.commands_after(t_bad))


# ------------------------------------------------------------------ plant: 50 ms, latched
def _plant_alone() -> tuple[PlantNode, can.BusABC, can.BusABC, WheelchairCodec]:
    ch = f"plant-alone-{random.random()}"
    bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    peer = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    p = ChairParams()
    # The default command timeout: no command_timeout_s argument.
    node = PlantNode(bus, WheelchairCodec.from_dbc(), p, load_scenario("fault-free").fault_set(p))
    return node, bus, peer, WheelchairCodec.from_dbc()


def _cmd(peer: can.BusABC, tx: WheelchairCodec, mode: int, volts: float) -> None:
    peer.send(
        tx.encode("MotorCommand", {"Mode": mode, "LeftSetpoint": volts, "RightSetpoint": volts})
    )


def test_plant_command_timeout_is_50_ms_and_latched_until_brake() -> None:
    node, bus, peer, tx = _plant_alone()
    try:
        _cmd(peer, tx, 0, 0.0)  # BRAKE clears the power-up latch
        node._tick(0)
        for t in range(10, 200, 10):
            _cmd(peer, tx, 1, 12.0)
            node._tick(t * MS)
        assert node._volts == (12.0, 12.0)
        last_cmd_ms = 190
        t = last_cmd_ms
        while node.driver_state != STATE_TIMEOUT:
            t += 10
            node._tick(t * MS)
        # Stale once the command's age reaches 50 ms.
        assert t - last_cmd_ms == 50
        assert node._volts == (0.0, 0.0)
        # Latched: fresh VOLTAGE commands do not drive again ...
        for _ in range(10):
            t += 10
            _cmd(peer, tx, 1, 12.0)
            node._tick(t * MS)
            assert node._volts == (0.0, 0.0)
            assert node.driver_state == STATE_TIMEOUT
        # ... until a valid BRAKE command has been seen.
        t += 10
        _cmd(peer, tx, 0, 0.0)
        node._tick(t * MS)
        t += 10
        _cmd(peer, tx, 1, 12.0)
        node._tick(t * MS)
        assert node._volts == (12.0, 12.0)
    finally:
        bus.shutdown()
        peer.shutdown()


# ------------------------------------------------------------------ PLANT_FAULT
def test_driver_fault_stops_the_controller_with_plant_fault() -> None:
    from sim_plant.harness import ClosedLoop, LoopOptions

    loop = ClosedLoop(LoopOptions(scenario="driver-fault"))
    try:
        r = loop.run().report
    finally:
        loop.close()
    assert (r["final_state"], r["stop_reason"]) == ("FAULT", "PLANT_FAULT"), r
    assert loop.plant.driver_state == STATE_FAULT
    # PlantStatus goes out every 100 ms: the stop follows the onset within one status cycle
    # plus one control period.
    assert 0.0 <= r["stop_delay_s"] <= 0.1 + 0.01 + 1e-9, r


def test_plant_timeout_reported_after_arming_stops_the_controller(rig_factory: RigFactory) -> None:
    """Our commands stop arriving at the plant (it reports COMMAND_TIMEOUT_STOP) while the
    controller's own sensors are fine: the controller must stop too."""
    rig = rig_factory()
    rig.arm()
    rig.run_for(1.0)
    mid = rig.controller.codec.frame_id("MotorCommand")
    rig.ctrl_proxy.drop = lambda m: m.arbitration_id == mid
    assert rig.run_until(lambda: rig.state() is not NodeState.RUNNING, 0.5)
    lc = rig.controller.lifecycle
    assert (lc.state, lc.reason) == (NodeState.FAULT, StopReason.PLANT_FAULT)


# ------------------------------------------------------------------ wall clock steps
def test_monotonic_clock_ignores_a_wall_clock_step(monkeypatch: pytest.MonkeyPatch) -> None:
    step_ns = [0]
    real_time, real_time_ns = time.time, time.time_ns
    monkeypatch.setattr(time, "time", lambda: real_time() + step_ns[0] / 1e9)
    monkeypatch.setattr(time, "time_ns", lambda: real_time_ns() + step_ns[0])

    class WallClock:  # what the real clock must not be
        def now_ns(self) -> int:
            return time.time_ns()

    mono, wall = MonotonicClock(), WallClock()
    m0, w0 = mono.now_ns(), wall.now_ns()
    step_ns[0] = 3600 * 10**9  # the wall clock jumps one hour forward
    m1, w1 = mono.now_ns(), wall.now_ns()
    assert w1 - w0 >= 3600 * 10**9  # the patch works: a wall clock sees the hour
    assert 0 <= m1 - m0 < 10**9  # the monotonic clock does not
    step_ns[0] = -3600 * 10**9  # and back, one hour behind
    m2 = mono.now_ns()
    assert 0 <= m2 - m1 < 10**9
    t0 = mono.now_ns()
    mono.sleep_until(t0 + 2 * MS)
    assert 2 * MS <= mono.now_ns() - t0 < 10**9


# ------------------------------------------------------------------ jitter +-0.5 T
class JitterBus:
    """Delays each plant frame by a random 0..T: with the plant's own T/2 offset that is
    +-0.5 T around the nominal instant. Frames keep their order, as on one CAN bus."""

    def __init__(self, rig: Rig, seed: int) -> None:
        self.inner = rig.plant_proxy.inner
        self.rig = rig
        self.rnd = random.Random(seed)
        self.queue: list[tuple[int, can.Message]] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        due = self.rig.now_ns + self.rnd.randrange(0, T_NS)
        if self.queue:
            due = max(due, self.queue[-1][0])
        self.queue.append((due, msg))

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.inner.recv(timeout)

    def release(self, now_ns: int) -> None:
        while self.queue and self.queue[0][0] <= now_ns:
            self.inner.send(self.queue.pop(0)[1])


def test_jitter_of_half_a_period_against_default_watchdogs(rig_factory: RigFactory) -> None:
    rig = rig_factory(plant_offset_ns=T_NS // 2)
    jb = JitterBus(rig, 5)
    rig.plant_proxy.inner = jb  # type: ignore[assignment]
    sched = FixedRateScheduler("jitter", [PeriodicTask("release", MS, jb.release)])
    rig.executor.schedulers.insert(1, sched)
    rig.arm()
    states: set[NodeState] = set()
    rig.run_for(10.0, on_tick=lambda _t: states.add(rig.state()))
    assert states == {NodeState.RUNNING}, rig.controller.lifecycle
    assert rig.wheel_speed() > 0.5


# ------------------------------------------------------------------ TrajectorySelect
def test_trajectory_select_does_not_act_before_arming(rig_factory: RigFactory) -> None:
    rig = rig_factory()
    rig.supervisor.run = False
    rig.run_for(0.3)
    default = rig.controller.trajectory
    rest = rig.plant.state.pose
    rig.supervisor.select = 2  # figure-eight, while disarmed
    rig.run_for(1.0)
    assert rig.controller.trajectory is default
    assert rig.state() is NodeState.DISARMED
    assert rig.controller.counters.nonzero_commands == 0
    p = rig.plant.state.pose
    assert (p.x_m, p.y_m) == (rest.x_m, rest.y_m)
    rig.supervisor.run = True
    assert rig.run_until(lambda: rig.state() is NodeState.RUNNING, 0.5)
    assert rig.controller.trajectory.name == "figure-eight"
    # A select change while RUNNING does not switch the route under the chair either.
    rig.supervisor.select = 1
    rig.run_for(0.5)
    assert rig.controller.trajectory.name == "figure-eight"


def test_blocked_wheel_at_start_is_a_plant_fault(rig_factory: RigFactory) -> None:
    """A wheel jammed before the start: the inner loop pushes current into the stalled motor,
    the driver's overcurrent protection reports FAULT, the controller stops (PLANT_FAULT)."""
    from sim_plant.faults import FaultSpec, FaultType, Wheel

    rig = rig_factory(faults=[FaultSpec(type=FaultType.BLOCKED, wheel=Wheel.LEFT)], record=False)
    rig.arm()
    assert rig.run_until(lambda: rig.state() is not NodeState.RUNNING, 5.0)
    lc = rig.controller.lifecycle
    assert rig.plant.driver_state == STATE_FAULT
    assert (lc.state, lc.reason) == (NodeState.FAULT, StopReason.PLANT_FAULT), lc


def test_stale_plant_status_alone_is_not_a_stop(rig_factory: RigFactory) -> None:
    """PlantStatus (10 Hz) missing while the sensors are fine: the encoder and gyro
    watchdogs cover a dead plant, so a lost status stream alone does not stop the chair."""
    rig = rig_factory(record=False)
    rig.arm()
    rig.run_for(0.5)
    _drop(rig, "PlantStatus")
    rig.run_for(2.0)
    assert not rig.controller.plant_status.fresh(rig.now_ns)
    assert rig.state() is NodeState.RUNNING
