"""Ctrl-C while driving: the node sends BRAKE and its final state says it stopped."""

from __future__ import annotations

from afc_embedded.runtime.lifecycle import NodeState, StopReason

from .conftest import Rig


def test_shutdown_while_running_reports_the_stop(rig: Rig) -> None:
    rig.arm()
    rig.run_for(1.0)
    assert rig.state() is NodeState.RUNNING
    n = rig.ctrl_proxy.sent_of("MotorCommand")
    rig.controller.shutdown()
    lc = rig.controller.lifecycle
    assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.STOP_REQUEST)
    sent = rig.ctrl_proxy.log_of("MotorCommand")
    assert len(sent) == n + 3
    assert all(rig.recorder.decode_raw(f.msg)["Mode"] == 0 for f in sent[-3:])


def test_shutdown_while_disarmed_keeps_the_state(rig: Rig) -> None:
    rig.run_for(0.3)
    assert rig.state() is NodeState.DISARMED
    rig.controller.shutdown()
    assert rig.controller.lifecycle.state is NodeState.DISARMED
