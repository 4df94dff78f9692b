"""End to end on the virtual bus, lock-step: the full circuits tracked, and no start before
an explicit arm (docs/safety.md, S2)."""

from __future__ import annotations

import math

import pytest

from afc_embedded.config import ControllerConfig
from afc_embedded.runtime.lifecycle import NodeState, StopReason
from afc_embedded.runtime.supervisor_node import SupervisorScript
from sim_plant.harness import ClosedLoop, LoopOptions

from .conftest import MODE_BRAKE, Recorder, assert_commands_sane, new_channel, virtual_bus


@pytest.mark.parametrize("trajectory", ["artemic", "figure-eight"])
def test_fault_free_circuit_is_tracked(trajectory: str) -> None:
    ch = new_channel()
    loop = ClosedLoop(LoopOptions(controller=ControllerConfig(trajectory=trajectory)), channel=ch)
    from afc_embedded.protocol.codec import WheelchairCodec

    rec = Recorder(virtual_bus(ch), WheelchairCodec.from_dbc(), loop.clock)
    loop.executor.schedulers.append(rec.scheduler)
    try:
        result = loop.run()
    finally:
        loop.close()
        rec.bus.shutdown()
    r = result.report
    n = len(loop.scorer.log.errors)
    pos = math.sqrt(sum(e[0] ** 2 + e[1] ** 2 for e in loop.scorer.log.errors) / n)
    head = math.sqrt(sum(e[2] ** 2 for e in loop.scorer.log.errors) / n)
    # Scored over the whole trajectory (one ReferenceState per 10 ms while RUNNING).
    assert n >= 0.95 * loop.trajectory.duration_s / 0.01
    assert pos <= 0.05, r
    assert head <= 0.10, r
    assert loop.controller.lifecycle.state is NodeState.DISARMED
    assert loop.controller.lifecycle.reason is StopReason.TRAJECTORY_DONE
    assert r["e2e_errors"] == 0
    assert loop.controller.codec.e2e_error_count() == 0
    assert loop.plant.codec.e2e_error_count() == 0
    assert r["overruns"] == 0
    assert loop.controller.counters.send_errors == 0
    assert loop.plant.counters.command_timeouts == 0
    cmds = rec.motor_commands()
    assert_commands_sane(cmds)
    # The loop really drove, and ended braked.
    assert sum(c.nonzero for c in cmds) > 0.9 * loop.trajectory.duration_s / 0.01
    assert cmds[-1].mode == MODE_BRAKE


def test_no_movement_before_arming_then_arms_on_fresh_edge() -> None:
    """Run request already active at power-up: never armed; release + press: armed."""
    from afc_embedded.protocol.codec import WheelchairCodec

    ch = new_channel()
    loop = ClosedLoop(LoopOptions(arm_at_s=0.0, duration_s=3.0), channel=ch)
    rec = Recorder(virtual_bus(ch), WheelchairCodec.from_dbc(), loop.clock)
    loop.executor.schedulers.append(rec.scheduler)
    start = loop.plant.state.pose
    states: set[NodeState] = set()
    try:
        loop.executor.run(
            until_ns=3_000_000_000, on_tick=lambda _t: states.add(loop.controller.lifecycle.state)
        )
        assert states <= {NodeState.INIT, NodeState.DISARMED}, states
        assert loop.controller.lifecycle.state is NodeState.DISARMED
        cmds = rec.motor_commands()
        assert len(cmds) >= 290
        assert all(c.zero for c in cmds)
        assert loop.controller.counters.nonzero_commands == 0
        assert loop.plant.state.pose == start  # not a micrometre
        assert loop.plant.state.omega_left_radps == 0.0
        # The supervisor saw drive frames the whole time: this is not a stale-link artefact.
        assert loop.controller.drive.fresh(loop.clock.now_ns())
        assert loop.controller.drive.values["RunRequest"] == 1
        # Release at 3.2 s, press again at 3.5 s (script times count from supervisor start).
        loop.supervisor.script = SupervisorScript(arm_at_s=3.5)
        loop.executor.run(until_ns=3_300_000_000)
        assert loop.controller.lifecycle.state is NodeState.DISARMED
        loop.executor.run(until_ns=4_500_000_000)
        assert loop.controller.lifecycle.state is NodeState.RUNNING  # type: ignore[comparison-overlap]
        assert loop.controller.counters.nonzero_commands > 0
        assert loop.plant.state.pose != start
    finally:
        loop.close()
        rec.bus.shutdown()
