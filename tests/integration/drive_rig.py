"""A lock-step closed loop with a chosen drive kind, steppable tick by tick, with a recorder
that keeps every frame on the bus (for the drive-adapter safety tests)."""

from __future__ import annotations

import itertools
import os
from dataclasses import replace

import can

from afc_embedded.config import ControllerConfig
from afc_embedded.drives.config import DriveConfig
from afc_embedded.drives.factory import build_drive
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.clock import SimulatedClock
from afc_embedded.runtime.controller_node import ControllerNode
from afc_embedded.runtime.lifecycle import NodeState
from afc_embedded.runtime.trajectories import TrajectoryProvider
from sim_plant.harness import ClosedLoop, LoopOptions

T_NS = 10_000_000
_channels = itertools.count()


class DriveRig:
    def __init__(self, kind: str, arm_at_s: float = 0.5, **drive: object) -> None:
        self.channel = f"afc-drv-{os.getpid()}-{next(_channels)}"
        cfg = replace(ControllerConfig(), drive=DriveConfig(kind=kind, **drive)).validate()  # type: ignore[arg-type]
        self.cfg = cfg
        self.loop = ClosedLoop(LoopOptions(controller=cfg, arm_at_s=arm_at_s), self.channel)
        self.recorder = can.Bus(interface="virtual", channel=self.channel)
        self.frames: list[tuple[int, can.Message]] = []
        self.extra_buses: list[can.BusABC] = []
        assert isinstance(self.loop.clock, SimulatedClock)
        self.clock = self.loop.clock

    @property
    def controller(self) -> ControllerNode:
        return self.loop.controller

    @property
    def now_ns(self) -> int:
        return self.clock.now_ns()

    def _record(self) -> None:
        while (m := self.recorder.recv(timeout=0.0)) is not None:
            self.frames.append((self.now_ns, m))

    def step(self) -> None:
        """One control period."""
        self.loop.executor.run(until_ns=self.now_ns + T_NS)
        self._record()

    def run_until(self, t_s: float) -> None:
        while self.now_ns < int(t_s * 1e9):
            self.step()

    def run_for(self, dt_s: float) -> None:
        self.run_until(self.now_ns / 1e9 + dt_s)

    def state(self) -> NodeState:
        return self.controller.lifecycle.state

    def kill_controller(self) -> None:
        self.loop.executor.schedulers.remove(self.controller.scheduler)

    def restart_controller(self) -> ControllerNode:
        codec = WheelchairCodec.from_dbc()
        bus = can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False)
        self.extra_buses.append(bus)
        node = ControllerNode(
            bus, codec, self.cfg, self.clock, TrajectoryProvider(self.cfg),
            drive=build_drive(self.cfg, codec),
        )  # fmt: skip
        self.loop.controller = node
        self.loop.executor.schedulers.insert(2, node.scheduler)
        return node

    def wheel_speed(self) -> float:
        st = self.loop.plant.state
        return max(abs(st.omega_left_radps), abs(st.omega_right_radps))

    def close(self) -> None:
        self.loop.close()
        self.recorder.shutdown()
        for b in self.extra_buses:
            b.shutdown()
