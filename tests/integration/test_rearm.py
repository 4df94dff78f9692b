"""Re-arming mid-route resumes at the nearest reference point ahead of the chair: it never
drives back to the start, and its speed stays within the planned maximum (lock-step)."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest

from afc_embedded.runtime.lifecycle import NodeState
from sim_plant.model import true_body_rates

from .conftest import Rig

RigFactory = Callable[..., Rig]


def _true_speed(rig: Rig) -> float:
    s = rig.plant.state
    v, _ = true_body_rates(rig.plant.params, s, rig.plant.faults.effects(s.t_s, s))
    return abs(v)


@pytest.mark.parametrize("stop_at_s", [8.0, 24.0, 47.0])
def test_rearm_mid_route_resumes_ahead_within_the_planned_speed(
    rig_factory: RigFactory, stop_at_s: float
) -> None:
    rig = rig_factory(record=False)
    traj = rig.provider.default
    v_plan = traj.v_max_mps
    rig.arm()
    rig.run_for(stop_at_s)
    rig.supervisor.run = False
    rig.run_for(1.5)  # controlled stop, then DISARMED
    assert rig.state() is NodeState.DISARMED and _true_speed(rig) < 0.01
    here = rig.plant.state
    start = traj.start_pose
    d_start = math.hypot(here.x_m - start.x_m, here.y_m - start.y_m)
    assert d_start > 0.5  # far from the start: re-arming there used to drive back
    peak = [0.0]
    rig.supervisor.run = True
    assert rig.run_until(lambda: rig.state() is NodeState.RUNNING, 0.5)
    clock = rig.controller._ref_clock
    # Resumed at the chair, not at the start.
    ref0 = traj.sample(clock.tau0_s)
    assert math.hypot(ref0.x_m - here.x_m, ref0.y_m - here.y_m) < 0.1
    assert clock.tau0_s > 0.8 * stop_at_s

    def watch(_t: int) -> None:
        peak[0] = max(peak[0], _true_speed(rig))

    rig.run_for(8.0, on_tick=watch)
    assert rig.state() is NodeState.RUNNING
    assert peak[0] <= 1.2 * v_plan, (peak[0], v_plan)
    # It went on along the route: close to where the reference is now.
    ref = rig.controller.last_reference
    assert ref is not None and ref.t_s > clock.tau0_s + 4.0
    s = rig.plant.state
    assert math.hypot(ref.x_m - s.x_m, ref.y_m - s.y_m) < 0.1


def test_armed_away_from_the_path_speed_stays_bounded(rig_factory: RigFactory) -> None:
    """Put down 0.3 m beside the start, facing along it: the reference resumes at the
    nearest point ahead and the chair joins it without exceeding the planned speed."""
    rig = rig_factory(record=False)
    traj = rig.provider.default
    s0 = traj.start_pose
    off = (0.3 * -math.sin(s0.phi_rad), 0.3 * math.cos(s0.phi_rad))
    st = rig.plant.state
    rig.plant.state = type(st)(st.t_s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, s0.x_m + off[0],
                               s0.y_m + off[1], s0.phi_rad)  # fmt: skip
    from afc_embedded.control.types import Pose
    from afc_embedded.estimation.odometry import OdometryState

    rig.controller.odometry = OdometryState(Pose(s0.x_m + off[0], s0.y_m + off[1], s0.phi_rad))
    peak = [0.0]
    rig.arm()
    rig.run_for(10.0, on_tick=lambda _t: peak.__setitem__(0, max(peak[0], _true_speed(rig))))
    assert rig.state() is NodeState.RUNNING
    assert peak[0] <= 1.2 * traj.v_max_mps, peak[0]
