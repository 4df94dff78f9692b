"""``--time-scale K``: the scaled clock, the command-line checks, and that a run K times
slower makes the same decisions with every safety time stretched by K in wall time."""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, cast

import can
import pytest

from afc_embedded.cli import controller as controller_cli
from afc_embedded.cli import supervisor as supervisor_cli
from afc_embedded.config import ControllerConfig
from afc_embedded.errors import AfcError
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.clock import ScaledClock
from afc_embedded.runtime.controller_node import ControllerNode
from afc_embedded.runtime.scheduler import Executor
from afc_embedded.runtime.supervisor_node import SupervisorNode, SupervisorScript
from afc_embedded.runtime.time_scale import check_time_scale, clock_for
from afc_embedded.runtime.trajectories import TrajectoryProvider
from sim_plant import cli as plant_cli
from sim_plant.model import ChairParams
from sim_plant.node import PlantNode
from sim_plant.scenario import load_scenario

_channels = itertools.count()


class FakeWall:
    """A monotonic wall clock that only moves when something sleeps on it."""

    def __init__(self, start_ns: int = 5_000_000_000) -> None:
        self.t_ns = start_ns
        self.sleeps: list[float] = []

    def now(self) -> int:
        return self.t_ns

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.t_ns += math.ceil(s * 1e9)


# ------------------------------------------------------------------ the clock
@pytest.mark.parametrize("k", [1.0, 2.0, 3.0, 2.5])
def test_scaled_clock_runs_k_times_slower(k: float) -> None:
    wall = FakeWall()
    clock = ScaledClock(k, wall.now, wall.sleep)
    t0 = clock.now_ns()
    assert t0 == wall.t_ns  # node time starts at the wall time
    wall.t_ns += 3_000_000_000  # 3 s of wall time ...
    assert clock.now_ns() - t0 == round(3_000_000_000 / k)  # ... are 3/K s of node time
    # Sleeping 10 ms of node time takes 10 ms x K of wall time and lands on the deadline.
    w = wall.t_ns
    deadline = clock.now_ns() + 10_000_000
    clock.sleep_until(deadline)
    assert wall.t_ns - w == pytest.approx(10_000_000 * k, abs=2)
    assert clock.now_ns() >= deadline - 1
    # A past deadline does not sleep.
    n = len(wall.sleeps)
    clock.sleep_until(deadline - 5_000_000)
    assert len(wall.sleeps) == n


def test_scaled_clock_is_monotonic_on_the_real_clock() -> None:
    clock = ScaledClock(3.0)
    ts = [clock.now_ns() for _ in range(1000)]
    assert all(b >= a for a, b in itertools.pairwise(ts))


@pytest.mark.parametrize("k", [0.5, 0.999, -1.0, math.nan, math.inf])
def test_scaled_clock_rejects_scales_below_one_and_non_finite(k: float) -> None:
    with pytest.raises(ValueError, match="scale"):
        ScaledClock(k)


def test_clock_for_one_is_plain_real_time() -> None:
    assert not isinstance(clock_for(1.0), ScaledClock)
    c = clock_for(2.0)
    assert isinstance(c, ScaledClock) and c.scale == 2.0


# ------------------------------------------------------------------ the command lines
MAINS = [controller_cli.main, plant_cli.main, supervisor_cli.main]


@pytest.mark.parametrize("main", MAINS)
@pytest.mark.parametrize("k", ["0.5", "0", "-2", "nan", "inf", "two", "101"])
def test_cli_rejects_bad_time_scale(
    main: object, k: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as e:
        main(["-i", "virtual", "-c", "x", "--time-scale", k, "--duration", "0.1"])  # type: ignore[operator]
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--time-scale" in err[0], err


@pytest.mark.parametrize("main", MAINS)
@pytest.mark.parametrize(
    "bus",
    [
        ["--bus", "can0"],
        ["-i", "socketcan", "-c", "slcan0"],
        ["-i", "pcan", "-c", "PCAN_USBBUS1"],
        ["-i", "kvaser", "-c", "0"],
        [],  # python-can's defaults: unknown, so possibly a chair
    ],
)
def test_cli_refuses_time_scale_on_a_bus_that_could_be_a_chair(
    main: object,
    bus: list[str],
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("CAN_INTERFACE", raising=False)
    monkeypatch.delenv("CAN_CHANNEL", raising=False)
    monkeypatch.setenv("CAN_CONFIG", "{}")
    opened: list[object] = []
    monkeypatch.setattr(can, "Bus", lambda *a, **kw: opened.append(kw))
    with pytest.raises(SystemExit) as e:
        main([*bus, "--time-scale", "2", "--duration", "0.1"])  # type: ignore[operator]
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "refused" in err[0] and "never on a real chair" in err[0], err
    assert opened == []  # refused before any bus was opened


@pytest.mark.parametrize(
    "kw",
    [
        {"interface": "virtual", "channel": "x"},
        {"interface": "udp_multicast", "channel": "239.74.163.2"},
        {"interface": "socketcan", "channel": "vcan0"},
        {"interface": "socketcan", "channel": "vcan17"},
    ],
)
def test_time_scale_allowed_on_simulated_buses(kw: dict[str, str]) -> None:
    check_time_scale(3.0, kw)


def test_time_scale_one_is_allowed_anywhere() -> None:
    check_time_scale(1.0, {"interface": "socketcan", "channel": "can0"})
    with pytest.raises(AfcError):
        check_time_scale(1.5, {"interface": "socketcan", "channel": "can0"})


def test_controller_warns_and_reports_the_scale(
    capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    rc = controller_cli.main(
        ["-i", "virtual", "-c", f"ts-{os.getpid()}", "--time-scale", "2.5", "--duration", "0.05"]
    )
    assert rc == 0
    warned = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any("time scale 2.5" in w and "never for a real chair" in w for w in warned), warned
    err = capsys.readouterr().err
    summary = [ln for ln in err.splitlines() if ln.startswith("afc-controller:")][-1]
    assert ", time scale 2.5, " in summary, summary


def test_kernel_periodic_drive_command_period_is_stretched() -> None:
    class PeriodicBus:
        def __init__(self) -> None:
            self.periods: list[float] = []

        def send_periodic(self, msgs: object, period: float) -> object:
            self.periods.append(period)
            return self

        def send(self, msg: object) -> None:
            pass

        def stop(self) -> None:
            pass

    bus = PeriodicBus()
    node = SupervisorNode(
        bus,  # type: ignore[arg-type]
        WheelchairCodec.from_dbc(),
        SupervisorScript(arm_at_s=0.0),
        kernel_periodic=True,
        time_scale=3.0,
    )
    node._tick(0)
    assert bus.periods == [pytest.approx(0.020 * 3.0)]  # DriveCommand's 20 ms, x K


# ------------------------------------------------------------------ same decisions, K slower
@dataclass
class Sent:
    node_ns: int
    wall_ns: int
    mode: int
    left: float
    right: float


@dataclass
class Recorder:
    """Stands in for the controller's bus: keeps each MotorCommand with both times."""

    inner: can.BusABC
    codec: WheelchairCodec
    clock: ScaledClock
    wall: FakeWall
    sent: list[Sent] = field(default_factory=list)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)
        if msg.arbitration_id == self.codec.frame_id("MotorCommand"):
            db_msg = self.codec.database.get_message_by_frame_id(msg.arbitration_id)
            d = cast(Mapping[str, Any], db_msg.decode(bytes(msg.data), decode_choices=False))
            self.sent.append(
                Sent(
                    self.clock.now_ns(),
                    self.wall.now(),
                    int(d["Mode"]),
                    float(d["LeftSetpoint"]),
                    float(d["RightSetpoint"]),
                )
            )

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.inner.recv(timeout)


@dataclass
class ScaledRun:
    sent: list[Sent]
    silenced_node_ns: int  # node time of the plant's last tick
    silenced_wall_ns: int
    final: tuple[str, str]


def _scaled_run(k: float) -> ScaledRun:
    """Plant, supervisor and controller on one ScaledClock(K) over a fake wall clock (so
    the run is exact): armed at 0.2 s, then the plant goes silent at 1.0 s of node time."""
    wall = FakeWall()
    clock = ScaledClock(k, wall.now, wall.sleep)
    ch = f"afc-ts-{os.getpid()}-{next(_channels)}"
    buses = [can.Bus(interface="virtual", channel=ch, receive_own_messages=False) for _ in "abc"]
    cfg = ControllerConfig()
    params = ChairParams()
    provider = TrajectoryProvider(cfg)
    plant = PlantNode(
        buses[0],
        WheelchairCodec.from_dbc(),
        params,
        load_scenario("fault-free").fault_set(params),
        initial_pose=provider.default.start_pose,
    )
    sup = SupervisorNode(buses[1], WheelchairCodec.from_dbc(), SupervisorScript(arm_at_s=0.2))
    codec = WheelchairCodec.from_dbc()
    rec = Recorder(buses[2], codec, clock, wall)
    ctl = ControllerNode(rec, codec, cfg, clock, provider)  # type: ignore[arg-type]
    ex = Executor(clock, [plant.scheduler, sup.scheduler, ctl.scheduler])
    t0 = clock.now_ns()
    silenced: list[tuple[int, int]] = []

    def on_tick(now_ns: int) -> None:
        if plant.scheduler in ex.schedulers and now_ns - t0 >= 1_000_000_000:
            ex.schedulers.remove(plant.scheduler)
            last = plant.scheduler.task("physics").stats.last_start_ns
            assert last is not None
            silenced.append((last, clock.wall_at(last)))

    try:
        ex.run(until_ns=t0 + 1_300_000_000, on_tick=on_tick)
    finally:
        for b in buses:
            b.shutdown()
    lc = ctl.lifecycle
    return ScaledRun(rec.sent, silenced[0][0], silenced[0][1], (lc.state.name, lc.reason.name))


@pytest.mark.parametrize("k", [2.0, 3.0])
def test_scaled_run_makes_the_same_decisions_and_trips_at_30ms_times_k(k: float) -> None:
    ref, run = _scaled_run(1.0), _scaled_run(k)
    # The same stop, for the same reason, after the same commands: only K times slower.
    assert ref.final == run.final == ("SAFE_STOP", "ENCODER_STALE")
    assert [(s.mode, s.left, s.right) for s in run.sent] == [
        (s.mode, s.left, s.right) for s in ref.sent
    ]
    assert [s.node_ns - run.sent[0].node_ns for s in run.sent] == [
        s.node_ns - ref.sent[0].node_ns for s in ref.sent
    ]
    assert any(s.mode == 1 and s.left != 0.0 for s in run.sent)  # it was driving
    # The encoder watchdog (default 30 ms = 3 periods): the first BRAKE after the plant's
    # last frame comes at 30 ms and within 30 ms + one 10 ms period of node time ...
    for r, scale in ((ref, 1.0), (run, k)):
        brake = next(s for s in r.sent if s.node_ns > r.silenced_node_ns and s.mode == 0)
        node_latency = brake.node_ns - r.silenced_node_ns
        assert 0.030e9 <= node_latency <= 0.030e9 + 0.010e9, node_latency
        # ... which is 30 ms x K (+ one period x K) of wall time.
        wall_latency = brake.wall_ns - r.silenced_wall_ns
        assert wall_latency == pytest.approx(node_latency * scale, abs=2)
        assert 0.030e9 * scale - 2 <= wall_latency <= (0.030e9 + 0.010e9) * scale + 2


# ------------------------------------------------------------------ the tier's choice of K
@pytest.mark.parametrize(
    ("cost_ms", "k"),
    [(0.3, 1.0), (4.0, 1.0), (4.1, 1.5), (6.0, 1.5), (21.14, 5.5), (40.0, 10.0), (40.1, 10.5)],
)
def test_socketcan_tier_picks_k_for_40_percent_of_a_vcpu(cost_ms: float, k: float) -> None:
    from tests.socketcan.calibrate import choose_k

    # K >= cost / (40 % x 10 ms), rounded up to a multiple of 0.5, never below 1.
    assert choose_k(cost_ms / 1e3) == k
