"""Watchdogs across nodes: a dead controller cannot leave the chair driving (the plant's own
command timeout), and a dead plant stops the controller; restarts need a fresh arm
(docs/safety.md, W7 and W8)."""

from __future__ import annotations

from collections.abc import Callable

from afc_embedded.control.types import Pose
from afc_embedded.runtime.lifecycle import NodeState, StopReason
from sim_plant.node import STATE_OK, STATE_TIMEOUT

from .conftest import T_NS, Rig

RigFactory = Callable[..., Rig]


def _add_controller(rig: Rig) -> None:
    """Start a fresh controller node (own bus, codec, state) on the same channel."""
    proxy, node = rig.new_controller()
    rig.ctrl_proxy, rig.controller = proxy, node
    rig.executor.schedulers.insert(2, node.scheduler)


def test_dead_controller_plant_brakes_within_its_timeout(rig_factory: RigFactory) -> None:
    rig = rig_factory()
    rig.arm()
    rig.run_for(2.0)
    assert rig.wheel_speed() > 0.5 and rig.plant.driver_state == STATE_OK
    old = rig.controller
    last_cmd = rig.ctrl_proxy.log_of("MotorCommand")[-1]
    assert rig.recorder.raw_signals(last_cmd)["Mode"] == 1  # killed while driving
    rig.executor.schedulers.remove(old.scheduler)  # the process is gone
    samples: list[tuple[int, int]] = []
    rig.run_for(0.2, on_tick=lambda t: samples.append((t, rig.plant.driver_state)))
    t_stop = next(t for t, s in samples if s == STATE_TIMEOUT)
    # The plant drains the last command one period after it was sent (lock-step order).
    assert t_stop - last_cmd.t_ns <= int(rig.plant.timeout_ns) + T_NS
    assert t_stop - (last_cmd.t_ns + T_NS) >= rig.plant.timeout_ns  # not before, either
    assert all(s == STATE_TIMEOUT for t, s in samples if t >= t_stop)
    assert rig.plant.counters.command_timeouts == 1
    rig.run_for(2.0)
    assert rig.wheel_speed() < 0.01


def test_restarted_controller_does_not_move_until_rearmed(rig_factory: RigFactory) -> None:
    rig = rig_factory()
    rig.arm()
    rig.run_for(2.0)
    rig.executor.schedulers.remove(rig.controller.scheduler)
    rig.run_for(2.0)  # plant timed out; the chair has stopped; the run switch is still held
    assert rig.supervisor.run
    _add_controller(rig)
    rest = rig.plant.state.pose
    t_new = rig.now_ns
    states: set[NodeState] = set()
    rig.run_for(2.0, on_tick=lambda _t: states.add(rig.state()))
    assert states <= {NodeState.INIT, NodeState.DISARMED}
    assert rig.controller.counters.nonzero_commands == 0
    cmds = [f for f in rig.ctrl_proxy.log_of("MotorCommand") if f.t_ns >= t_new]
    assert len(cmds) >= 190
    assert all(rig.recorder.raw_signals(f)["Mode"] == 0 for f in cmds)
    p = rig.plant.state.pose
    assert abs(p.x_m - rest.x_m) < 1e-4 and abs(p.y_m - rest.y_m) < 1e-4
    # The new controller's BRAKE frames cleared the plant's latched timeout.
    assert rig.plant.driver_state != STATE_TIMEOUT
    rig.arm()
    rig.run_for(3.0)
    assert rig.state() is NodeState.RUNNING
    assert rig.controller.counters.nonzero_commands > 0
    assert rig.wheel_speed() > 0.1


def test_resumed_stale_controller_cannot_restart_a_timed_out_plant(rig_factory: RigFactory) -> None:
    """A controller that froze while RUNNING and comes back still thinks it is driving:
    the plant's timeout stop stays latched because it never sends BRAKE first."""
    rig = rig_factory()
    rig.arm()
    rig.run_for(2.0)
    ctrl = rig.controller.scheduler
    rig.executor.schedulers.remove(ctrl)
    rig.run_for(1.0)
    rest = rig.plant.state.pose
    rig.executor.schedulers.insert(2, ctrl)
    rig.run_for(0.05)
    p = rig.plant.state.pose
    assert abs(p.x_m - rest.x_m) < 1e-4 and abs(p.y_m - rest.y_m) < 1e-4
    rig.run_for(1.0)
    # It then notices (stale backlog, plant reports the timeout) and stops itself.
    assert rig.state() in (NodeState.SAFE_STOP, NodeState.FAULT)


def test_plant_killed_and_restarted(rig_factory: RigFactory) -> None:
    rig = rig_factory()
    rig.arm()
    rig.run_for(2.0)
    assert rig.wheel_speed() > 0.5
    last_enc = rig.plant_proxy.log_of("WheelEncoders")[-1].t_ns
    rig.executor.schedulers.remove(rig.plant.scheduler)
    rig.run_for(0.1)
    lc = rig.controller.lifecycle
    assert lc.state is NodeState.SAFE_STOP and lc.reason is StopReason.ENCODER_STALE
    first_zero = next(c for c in rig.commands_after(last_enc) if c.zero)
    assert first_zero.t_ns - last_enc <= 4 * T_NS
    rig.run_for(1.0)
    belief_before = rig.controller.odometry.pose
    # Restart: a new plant node at the same place, at rest, its encoder counts from zero.
    s = rig.plant.state
    old_proxy = rig.plant_proxy
    proxy, plant = rig._new_plant((), 0)
    plant.state = type(plant.state)(
        plant.state.t_s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, s.x_m, s.y_m, s.phi_rad
    )
    rig.replace_plant(plant)
    rig.plant_proxy = proxy
    old_proxy.shutdown()
    t_restart = rig.now_ns
    rest = Pose(s.x_m, s.y_m, s.phi_rad)
    rig.run_for(2.0)
    # Valid data again, run switch still held: latched, braking, the chair stays put.
    assert rig.controller.encoders.fresh(rig.now_ns)
    assert rig.state() in (NodeState.SAFE_STOP, NodeState.FAULT)
    after = rig.commands_after(first_zero.t_ns)
    assert after and all(c.zero for c in after)
    p = rig.plant.state.pose
    assert abs(p.x_m - rest.x_m) < 1e-6 and abs(p.y_m - rest.y_m) < 1e-6
    # The restarted encoders count from zero: the first sample is a new reference, so the
    # controller's belief of where the chair is does not jump.
    b = rig.controller.odometry.pose
    assert abs(b.x_m - belief_before.x_m) < 1e-3 and abs(b.y_m - belief_before.y_m) < 1e-3
    assert rig.plant.counters.ticks > 150
    assert t_restart < rig.now_ns
    rig.arm(max_s=0.5)
    rig.run_for(3.0)
    assert rig.state() is NodeState.RUNNING
    assert rig.wheel_speed() > 0.05
