"""The closed loop in one process: plant, supervisor, controller and a scorer on python-can's
in-process ``virtual`` bus, each node with its own bus handle and codec, as on a real bus.

Lock-step (simulated clock, as fast as the CPU allows, deterministic) by default; real time
with ``realtime=True``. The node code is the same in both.
"""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from afc_embedded.config import ControllerConfig
from afc_embedded.drives.factory import build_drive
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.clock import Clock, MonotonicClock, SimulatedClock
from afc_embedded.runtime.controller_node import CONSUMED as CONTROLLER_CONSUMED
from afc_embedded.runtime.controller_node import ControllerNode
from afc_embedded.runtime.lifecycle import NodeState, StopReason
from afc_embedded.runtime.scheduler import Executor
from afc_embedded.runtime.scorer import SCORED, TruthScorer
from afc_embedded.runtime.supervisor_node import SupervisorNode, SupervisorScript
from afc_embedded.runtime.trajectories import TrajectoryProvider
from sim_plant import model
from sim_plant.diagnosis_score import diagnosis_report
from sim_plant.drives import build_plant
from sim_plant.fast_virtual import FastVirtualBus
from sim_plant.node import CONSUMED as PLANT_CONSUMED
from sim_plant.node import PlantNode
from sim_plant.recording import BusRecorder
from sim_plant.scenario import load_scenario
from sim_plant.switch_report import law_report
from sim_plant.truth_monitor import TruthMonitor

_channels = itertools.count()


@dataclass(frozen=True)
class LoopOptions:
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    scenario: str = "fault-free"
    seed: int = 0
    realtime: bool = False
    arm_at_s: float = 0.5
    # None: until the trajectory is done (plus its end hold), with a safety margin.
    duration_s: float | None = None
    dbc: str | None = None
    plant_params: model.ChairParams = field(default_factory=model.ChairParams)
    # Live law switches the supervisor asks for: (seconds, ControllerSelect value).
    switches: tuple[tuple[float, int], ...] = ()
    # A CAN log file (.blf, .asc, ...) to record the whole bus to (sim_plant/recording.py).
    record: str | None = None


@dataclass
class LoopResult:
    report: dict[str, Any]
    wall_time_s: float


class ClosedLoop:
    def __init__(self, opts: LoopOptions, channel: str | None = None) -> None:
        self.opts = opts
        # Everything that can be wrong with the input fails here, before any bus exists.
        codecs = [WheelchairCodec.from_dbc(opts.dbc) for _ in range(4)]
        codecs[2] = WheelchairCodec.from_dbc(
            opts.dbc, max_delta_counter=opts.controller.safety.e2e_max_delta_counter
        )
        provider = TrajectoryProvider(opts.controller)
        self.trajectory = provider.default
        scenario = load_scenario(opts.scenario)
        self.scenario = scenario
        self.clock: Clock = MonotonicClock() if opts.realtime else SimulatedClock()
        ch = channel or f"afc-loop-{os.getpid()}-{next(_channels)}"
        drive = opts.controller.drive
        drive_if = build_drive(opts.controller, codecs[2])
        # Each bus accepts what the node's kernel filters accept when it runs as a process
        # (the command lines open their buses with them): the plant its commands (its own
        # protocol's frames for a CiA 402 or ODrive drive: unfiltered, as its command line),
        # the joystick module nothing, the controller its inputs and its drive's protocol,
        # the scorer what it scores. So a frame is copied only for the nodes that read it.
        ids = codecs[0].frame_id
        accepts: list[frozenset[int] | None] = [
            frozenset(ids(n) for n in PLANT_CONSUMED) if drive.kind == "afc" else None,
            frozenset(),
            # A recorded run logs the whole bus through the controller's frame tap.
            None
            if opts.record
            else frozenset([*(ids(n) for n in CONTROLLER_CONSUMED), *drive_if.receive_ids()]),
            frozenset(ids(n) for n in SCORED),
        ]
        self.buses = [
            FastVirtualBus(channel=ch, receive_own_messages=False, accept_ids=a) for a in accepts
        ]
        seed = opts.seed if opts.seed else (scenario.seed or 0)
        chair = scenario.chair_params(opts.plant_params)  # the scenario's true geometry
        self.plant: PlantNode = build_plant(
            drive.kind,
            self.buses[0],
            codecs[0],
            chair,
            scenario.fault_set(chair),
            seed=seed,
            initial_pose=self.trajectory.start_pose,
            node_ids=drive.node_ids,
        )
        self.supervisor = SupervisorNode(
            self.buses[1],
            codecs[1],
            SupervisorScript(arm_at_s=opts.arm_at_s, switches=opts.switches),
        )
        self.controller = ControllerNode(
            self.buses[2],
            codecs[2],
            opts.controller,
            self.clock,
            provider,
            drive=drive_if,
        )
        self.scorer = TruthScorer(self.buses[3], codecs[3], scored_only=True)
        self.truth = TruthMonitor(self.plant, self.controller)
        # Order matters in lock-step at equal deadlines: the plant publishes, the supervisor
        # speaks, the controller reads both and commands, the scorer sees all of this tick.
        self.executor = Executor(
            self.clock,
            [
                self.plant.scheduler,
                self.supervisor.scheduler,
                self.controller.scheduler,
                self.scorer.scheduler,
            ],
        )
        self.recorder: BusRecorder | None = None
        if opts.record:
            self.recorder = BusRecorder(opts.record, self.clock)
            self.controller.frame_tap = self.recorder.tap

    def finished(self) -> bool:
        lc = self.controller.lifecycle
        return lc.state is NodeState.DISARMED and lc.reason is StopReason.TRAJECTORY_DONE

    def run(self, progress: Callable[[float], None] | None = None) -> LoopResult:
        o = self.opts
        horizon = o.duration_s
        if horizon is None:
            horizon = o.arm_at_s + self.trajectory.duration_s + o.controller.safety.end_hold_s + 2.0
        t0 = self.clock.now_ns()
        w0 = time.perf_counter()
        stop_when_done = o.duration_s is None

        def on_tick(now_ns: int) -> None:
            self.truth.tick()
            if progress is not None:
                progress((now_ns - t0) / 1e9)

        try:
            self.executor.run(
                until_ns=t0 + int(horizon * 1e9),
                should_stop=self.finished if stop_when_done else None,
                on_tick=on_tick,
            )
        finally:
            self.controller.shutdown()
            if self.recorder is not None:
                self.recorder.close()
        wall = time.perf_counter() - w0
        return LoopResult(self.report((self.clock.now_ns() - t0) / 1e9, wall), wall)

    def report(self, duration_s: float, wall_s: float) -> dict[str, Any]:
        c = self.controller
        rm = self.scorer.log.rmse()
        stats = c.scheduler.task("control").stats
        sent = (
            c.counters.frames_sent + self.plant.counters.frames_sent + self.supervisor.frames_sent
        )
        e2e = c.codec.e2e_error_count() + self.plant.codec.e2e_error_count()
        return {
            **rm,
            "duration_s": duration_s,
            "wall_time_s": wall_s,
            "frames_sent": sent,
            "frames_received": c.counters.frames_received,
            "e2e_errors": e2e,
            "overruns": c.scheduler.overruns(),
            "samples_scored": len(self.scorer.log.errors),
            "controller": self.opts.controller.controller,
            "drive": self.opts.controller.drive.kind,
            "trajectory": self.opts.controller.trajectory,
            "trajectory_duration_s": self.trajectory.duration_s,
            "scenario": self.opts.scenario,
            "seed": self.opts.seed,
            "mode": "realtime" if self.opts.realtime else "lockstep",
            "final_state": c.lifecycle.state.name,
            "stop_reason": c.lifecycle.reason.name,
            "control_period_mean_ms": stats.period_mean_s * 1e3,
            "control_exec_mean_ms": stats.exec_mean_s * 1e3,
            "control_exec_max_ms": stats.exec_max_ns / 1e6,
            "plant_command_timeouts": self.plant.counters.command_timeouts,
            **law_report(c),
            "plausibility_trips": c.counters.plausibility,
            **self.truth.report(),
            "diagnosis": diagnosis_report(c, self.plant, duration_s),
        }

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
        for b in self.buses:
            b.shutdown()
