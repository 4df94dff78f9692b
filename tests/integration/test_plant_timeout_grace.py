"""W9's timing: the controller stops with PLANT_FAULT on the plant's command-timeout
report (DriverState 1, COMMAND_TIMEOUT_STOP in the DBC) received after arming, but not in
the first 0.3 s after arming (three PlantStatus periods of 100 ms). A status sent before
arming can be that late on a loaded machine or a slow bus, and it must not trip the new
run; meanwhile the plant's own latched timeout (W6) already holds the wheels. Documented in
docs/safety.md (W9): the stop comes at the first control tick more than 0.3 s after arming.
"""

from __future__ import annotations

from collections.abc import Callable

from afc_embedded.runtime.lifecycle import NodeState, StopReason

from .conftest import Rig

RigFactory = Callable[..., Rig]

MS = 1_000_000
COMMAND_TIMEOUT_STOP = 1  # DriverState's value table in dbc/afc_wheelchair.dbc


def test_a_timeout_reported_within_0_3_s_of_arming_stops_at_the_first_tick_after_0_3_s(
    rig_factory: RigFactory,
) -> None:
    rig = rig_factory()
    rig.arm()
    t_arm = rig.controller._arm_ns
    assert t_arm == rig.now_ns
    mid = rig.controller.codec.frame_id("MotorCommand")
    rig.ctrl_proxy.drop = lambda m: m.arbitration_id == mid  # our commands lost from arming on
    status = rig.controller.plant_status

    def timeout_reported() -> bool:
        rx = status.rx_ns
        state = int(status.values.get("DriverState", 0))
        return rx is not None and rx > t_arm and state == COMMAND_TIMEOUT_STOP

    # The plant times out 50 ms after our last command and says so within a status period.
    assert rig.run_until(timeout_reported, 0.25)
    assert rig.now_ns - t_arm < 250 * MS
    assert rig.plant.driver_state == COMMAND_TIMEOUT_STOP  # the plant holds the wheels
    # Through the tick exactly 300 ms after arming: still RUNNING (the grace) ...
    rig.run_for((t_arm + 305 * MS - rig.now_ns) / 1e9)
    assert rig.state() is NodeState.RUNNING, rig.controller.lifecycle
    # ... and stopped by the next one, 310 ms after arming.
    rig.run_for(0.010)
    lc = rig.controller.lifecycle
    assert (lc.state, lc.reason) == (NodeState.FAULT, StopReason.PLANT_FAULT)


def test_the_grace_ends_1_ns_after_0_3_s_as_on_a_real_time_tick(rig_factory: RigFactory) -> None:
    """In real time a tick runs at whatever nanosecond the clock reads, not on the 10 ms grid:
    a tick 0.3 s + 1 ns after arming is "more than 0.3 s after arming" (found by review)."""
    rig = rig_factory()
    rig.arm()
    node = rig.controller
    arm = node._arm_ns
    status: dict[str, float] = {"E2E_CRC": 0, "E2E_Counter": 0, "DriverState": COMMAND_TIMEOUT_STOP,
              "ActiveFaults": 0, "CommandErrors": 0}  # fmt: skip
    node.plant_status.put(status, arm + 250 * MS)  # reported after arming
    assert not node._plant_refuses(arm + 300 * MS)
    assert node._plant_refuses(arm + 300 * MS + 1)
