"""A small lock-step rig: a real ControllerNode and a real PlantNode on one python-can
``virtual`` channel, a supervisor the test drives by hand, and a recorder that keeps every
frame on the bus with its simulated time.

The plant's and the controller's buses are wrapped in a :class:`BusProxy`, so a test can
drop, count or forge frames one by one, or make ``send`` raise. Everything runs on one
:class:`SimulatedClock`: results are deterministic and no test looks at wall time.
"""

from __future__ import annotations

import itertools
import math
import os
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, cast

import can
import pytest

from afc_embedded.config import ControllerConfig
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.clock import Clock, SimulatedClock
from afc_embedded.runtime.controller_node import ControllerNode
from afc_embedded.runtime.lifecycle import NodeState
from afc_embedded.runtime.scheduler import Executor, FixedRateScheduler, PeriodicTask
from afc_embedded.runtime.trajectories import TrajectoryProvider
from sim_plant.faults import FaultSet, FaultSpec
from sim_plant.model import ChairParams
from sim_plant.node import PlantNode

T_NS = 10_000_000  # the control period, 10 ms
MODE_BRAKE = 0

_channels = itertools.count()


def new_channel() -> str:
    return f"afc-it-{os.getpid()}-{next(_channels)}"


def virtual_bus(channel: str) -> can.BusABC:
    return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)


@dataclass(frozen=True)
class Frame:
    t_ns: int
    msg: can.Message


class BusProxy:
    """Stands in for a node's bus: optional drop filter, per-id send counts, failing send."""

    def __init__(
        self, inner: can.BusABC, codec: WheelchairCodec, clock: SimulatedClock | None = None
    ) -> None:
        self.inner = inner
        self.codec = codec
        self.clock = clock  # when set, every frame sent is kept in ``log`` with its time
        self.drop: Callable[[can.Message], bool] | None = None
        self.fail_send = False
        self.fail_recv = False
        self.sent: Counter[int] = Counter()
        self.dropped: Counter[int] = Counter()
        self.log: list[Frame] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.fail_send:
            raise can.CanError("injected: bus down")
        if self.drop is not None and self.drop(msg):
            self.dropped[msg.arbitration_id] += 1
            return
        self.inner.send(msg, timeout)
        self.sent[msg.arbitration_id] += 1
        if self.clock is not None:
            self.log.append(Frame(self.clock.now_ns(), msg))

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if self.fail_recv:
            raise can.CanError("injected: receive failed")
        return self.inner.recv(timeout)

    def log_of(self, name: str) -> list[Frame]:
        fid = self.codec.frame_id(name)
        return [f for f in self.log if f.msg.arbitration_id == fid]

    def shutdown(self) -> None:
        self.inner.shutdown()

    def sent_of(self, name: str) -> int:
        return self.sent[self.codec.frame_id(name)]

    def dropped_of(self, name: str) -> int:
        return self.dropped[self.codec.frame_id(name)]


class ManualSupervisor:
    """The joystick module, driven by the test: ``run``/``stop`` are the switch positions."""

    def __init__(self, bus: can.BusABC, codec: WheelchairCodec) -> None:
        self.bus = bus
        self.codec = codec
        self.run = False
        self.stop = False
        self.silent = False
        self.select = 0
        # Buses nobody reads (this one, the tester's): emptied every tick so the virtual
        # bus's queues stay small on long runs.
        self.drain: list[can.BusABC] = [bus]
        period = int(codec.cycle_time_s("DriveCommand") * 1e9)
        self.scheduler = FixedRateScheduler(
            "supervisor", [PeriodicTask("drive", period, self._tick)]
        )

    def _tick(self, now_ns: int) -> None:
        for b in self.drain:
            while b.recv(timeout=0.0) is not None:
                pass
        if self.silent:
            return
        self.bus.send(
            self.codec.encode(
                "DriveCommand",
                {
                    "RunRequest": int(self.run),
                    "StopRequest": int(self.stop),
                    "TrajectorySelect": self.select,
                },
            )
        )


@dataclass(frozen=True)
class MotorCmd:
    t_ns: int
    mode: int
    left: float
    right: float

    @property
    def zero(self) -> bool:
        return self.mode == MODE_BRAKE and self.left == 0.0 and self.right == 0.0

    @property
    def nonzero(self) -> bool:
        return self.left != 0.0 or self.right != 0.0


class Recorder:
    """Listens only. Polls every 5 ms (after every node at equal times), so each frame is
    stamped with the simulated time it was sent at (control at 0, status tasks at T/2)."""

    def __init__(self, bus: can.BusABC, codec: WheelchairCodec, clock: Clock) -> None:
        self.bus = bus
        self.codec = codec
        self.clock = clock
        self.frames: list[Frame] = []
        self.scheduler = FixedRateScheduler("recorder", [PeriodicTask("rec", T_NS // 2, self.poll)])

    def poll(self, now_ns: int = 0) -> None:
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            self.frames.append(Frame(self.clock.now_ns(), msg))

    def of(self, name: str) -> list[Frame]:
        fid = self.codec.frame_id(name)
        return [f for f in self.frames if f.msg.arbitration_id == fid and not f.msg.is_error_frame]

    def raw_signals(self, frame: Frame) -> dict[str, Any]:
        """Layout decode, no E2E state: what is physically on the wire."""
        return self.decode_raw(frame.msg)

    def decode_raw(self, msg: can.Message) -> dict[str, Any]:
        db_msg = self.codec.database.get_message_by_frame_id(msg.arbitration_id)
        out = db_msg.decode(bytes(msg.data), decode_choices=False, scaling=True)
        return dict(cast(Mapping[str, Any], out))

    def motor_commands(self) -> list[MotorCmd]:
        out = []
        for f in self.of("MotorCommand"):
            s = self.raw_signals(f)
            out.append(
                MotorCmd(
                    f.t_ns, int(s["Mode"]), float(s["LeftSetpoint"]), float(s["RightSetpoint"])
                )
            )
        return out


class Rig:
    """Plant + manual supervisor + controller + recorder, lock-step on one simulated clock."""

    def __init__(
        self,
        *,
        faults: Sequence[FaultSpec] = (),
        seed: int = 0,
        cfg: ControllerConfig | None = None,
        plant_offset_ns: int = 0,
        command_timeout_s: float = 0.05,
        record: bool = True,
    ) -> None:
        self.cfg = cfg or ControllerConfig()
        self._record = record
        self.channel = new_channel()
        self.clock = SimulatedClock()
        self.params = ChairParams()
        self.provider = TrajectoryProvider(self.cfg)
        self._buses: list[can.BusABC] = []
        self.plant_proxy, self.plant = self._new_plant(faults, seed, command_timeout_s, record)
        if plant_offset_ns:
            for t in self.plant.scheduler.tasks:
                t.offset_ns += plant_offset_ns
        self.supervisor = ManualSupervisor(self._bus(), WheelchairCodec.from_dbc())
        self.ctrl_proxy, self.controller = self.new_controller()
        self.tester_codec = WheelchairCodec.from_dbc()
        self.tester = self._bus()
        self.recorder = Recorder(self._bus(), WheelchairCodec.from_dbc(), self.clock)
        scheds = [self.plant.scheduler, self.supervisor.scheduler, self.controller.scheduler]
        if record:
            scheds.append(self.recorder.scheduler)
        else:
            self.supervisor.drain.append(self.recorder.bus)
        self.supervisor.drain.append(self.tester)
        self.executor = Executor(self.clock, scheds)

    def _bus(self) -> can.BusABC:
        b = virtual_bus(self.channel)
        self._buses.append(b)
        return b

    def _new_plant(
        self,
        faults: Sequence[FaultSpec],
        seed: int,
        command_timeout_s: float = 0.05,
        record_plant: bool = True,
    ) -> tuple[BusProxy, PlantNode]:
        codec = WheelchairCodec.from_dbc()
        proxy = BusProxy(self._bus(), codec, self.clock if record_plant else None)
        plant = PlantNode(
            cast(can.BusABC, proxy),
            codec,
            self.params,
            FaultSet(self.params, tuple(faults), seed),
            seed=seed,
            initial_pose=self.provider.default.start_pose,
            command_timeout_s=command_timeout_s,
        )
        return proxy, plant

    def new_controller(self) -> tuple[BusProxy, ControllerNode]:
        codec = WheelchairCodec.from_dbc()
        proxy = BusProxy(self._bus(), codec, self.clock if self._record else None)
        node = ControllerNode(cast(can.BusABC, proxy), codec, self.cfg, self.clock, self.provider)
        return proxy, node

    def replace_plant(self, new: PlantNode) -> None:
        """Put ``new`` where the plant runs (first, if the old one was already removed)."""
        scheds = self.executor.schedulers
        if self.plant.scheduler in scheds:
            scheds[scheds.index(self.plant.scheduler)] = new.scheduler
        else:
            scheds.insert(0, new.scheduler)
        self.plant = new

    # ------------------------------------------------------------------ running
    @property
    def now_ns(self) -> int:
        return self.clock.now_ns()

    def state(self) -> NodeState:
        return self.controller.lifecycle.state

    def run_for(self, seconds: float, on_tick: Callable[[int], None] | None = None) -> None:
        self.executor.run(until_ns=self.now_ns + round(seconds * 1e9), on_tick=on_tick)

    def run_until(
        self, pred: Callable[[], bool], max_s: float, on_tick: Callable[[int], None] | None = None
    ) -> bool:
        self.executor.run(
            until_ns=self.now_ns + round(max_s * 1e9), should_stop=pred, on_tick=on_tick
        )
        return pred()

    def arm(self, max_s: float = 0.5) -> None:
        """Release, then press the run switch; returns once the controller is RUNNING."""
        self.supervisor.run = False
        self.supervisor.stop = False
        self.run_for(0.1)
        self.supervisor.run = True
        assert self.run_until(lambda: self.state() is NodeState.RUNNING, max_s), self.state()

    def send(self, name: str, values: dict[str, float | int], counter: int | None = None) -> None:
        self.tester.send(self.tester_codec.encode(name, values, counter=counter))

    def commands_after(self, t_ns: int) -> list[MotorCmd]:
        return [c for c in self.recorder.motor_commands() if c.t_ns > t_ns]

    def wheel_speed(self) -> float:
        s = self.plant.state
        return max(abs(s.omega_left_radps), abs(s.omega_right_radps))

    def close(self) -> None:
        for b in self._buses:
            b.shutdown()


def decoded_sends(rig: Rig, send: Callable[[], None], name: str) -> list[dict[str, Any]]:
    """Call ``send`` (one of the node's send steps); the ``name`` frames it put on the bus,
    decoded with cantools from the DBC."""
    node = rig.controller
    sent: list[can.Message] = []
    real_send = node.bus.send

    def capture(msg: can.Message, timeout: float | None = None) -> None:
        sent.append(msg)
        real_send(msg, timeout)

    node.bus.send = capture  # type: ignore[method-assign]
    try:
        send()
    finally:
        node.bus.send = real_send  # type: ignore[method-assign]
    fid = node.codec.frame_id(name)
    return [rig.recorder.decode_raw(m) for m in sent if m.arbitration_id == fid]


def assert_commands_sane(cmds: Sequence[MotorCmd]) -> None:
    """Every MotorCommand on the bus: a known mode, finite, within the 24 V supply."""
    for c in cmds:
        assert c.mode in (0, 1, 2), c
        assert math.isfinite(c.left) and math.isfinite(c.right), c
        assert abs(c.left) <= 24.0 and abs(c.right) <= 24.0, c
        if c.mode == MODE_BRAKE:
            assert c.left == 0.0 and c.right == 0.0, c


@pytest.fixture
def rig_factory() -> Iterator[Callable[..., Rig]]:
    rigs: list[Rig] = []

    def make(**kw: Any) -> Rig:
        r = Rig(**kw)
        rigs.append(r)
        return r

    yield make
    for r in rigs:
        r.close()


@pytest.fixture
def rig(rig_factory: Callable[..., Rig]) -> Rig:
    return rig_factory()


# ---------------------------------------------------------------------- trials (also used by
# benchmarks/bench_safety_trials.py)
@dataclass(frozen=True)
class SilenceTrial:
    latency_ns: int  # first zero MotorCommand after the last good encoder frame
    nonzero_after: int  # non-zero MotorCommands after that first zero (must be 0)
    moving_before: bool  # the chair was really driving when the encoders went silent
    reason: str


def encoder_silence_trial(
    onset_s: float, plant_offset_ns: int, *, silence_s: float = 0.3, after_s: float = 0.5
) -> SilenceTrial:
    """Arm, drive ``onset_s``, silence WheelEncoders for ``silence_s``, then let them return
    (the run switch stays pressed) and watch the commands for ``after_s`` more."""
    rig = Rig(plant_offset_ns=plant_offset_ns)
    try:
        rig.arm()
        rig.run_for(onset_s)
        enc_id = rig.plant.codec.frame_id("WheelEncoders")
        rig.plant_proxy.drop = lambda m: m.arbitration_id == enc_id
        rig.run_for(silence_s)
        rig.plant_proxy.drop = None
        rig.run_for(after_s)
        last_good = max(
            f.t_ns
            for f in rig.plant_proxy.log_of("WheelEncoders")
            if f.t_ns < rig.now_ns - round(after_s * 1e9)
        )
        cmds = rig.commands_after(last_good)
        first_zero = next(c for c in cmds if c.zero)
        nonzero_after = sum(c.nonzero for c in cmds if c.t_ns >= first_zero.t_ns)
        before = [c for c in rig.recorder.motor_commands() if c.t_ns <= last_good]
        return SilenceTrial(
            first_zero.t_ns - last_good,
            nonzero_after,
            any(c.nonzero for c in before[-5:]),
            rig.controller.lifecycle.reason.name,
        )
    finally:
        rig.close()


class DropNext:
    """A proxy's ``drop`` filter: drops the next ``n`` frames with id ``frame_id``, then
    none; ``left`` is how many are still to be dropped."""

    def __init__(self, frame_id: int, n: int) -> None:
        self.frame_id, self.left = frame_id, n

    def __call__(self, m: can.Message) -> bool:
        if m.arbitration_id == self.frame_id and self.left > 0:
            self.left -= 1
            return True
        return False


@dataclass(frozen=True)
class LossTrial:
    tripped: bool
    reason: str
    some_lost: int  # OK_SOME_LOST frames counted by the controller's E2E receiver
    wrong_sequence: int


def lost_frames_trial(n_lost: int, onset_s: float, plant_offset_ns: int) -> LossTrial:
    """Drop exactly ``n_lost`` consecutive WheelEncoders frames mid-run."""
    from afc_embedded.protocol.codec import FrameClass

    rig = Rig(plant_offset_ns=plant_offset_ns, record=False)
    try:
        rig.arm()
        rig.run_for(onset_s)
        rig.plant_proxy.drop = DropNext(rig.plant.codec.frame_id("WheelEncoders"), n_lost)
        rig.run_for(0.3)
        lc = rig.controller.lifecycle
        c = rig.controller.codec.counters
        return LossTrial(
            lc.state is not NodeState.RUNNING,
            lc.reason.name,
            c[("WheelEncoders", FrameClass.OK_SOME_LOST)],
            c[("WheelEncoders", FrameClass.WRONG_SEQUENCE)],
        )
    finally:
        rig.close()
