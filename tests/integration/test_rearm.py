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


PLAN_MARGIN = 1.05  # docs/safety.md A5: commanded speed <= the planned top speed x 1.05
TRUE_MARGIN = 1.2  # A1, A2: the true speed under 1.2 x the planned top speed


def _put_down(rig: Rig, along_m: float, aside_m: float) -> None:
    """The chair at rest at the start, moved ``along_m`` along its heading and ``aside_m``
    to its left, facing the route's way (the plant and the odometry agree)."""
    from afc_embedded.control.types import Pose
    from afc_embedded.estimation.odometry import OdometryState

    s0 = rig.provider.default.start_pose
    c, sn = math.cos(s0.phi_rad), math.sin(s0.phi_rad)
    x = s0.x_m + along_m * c - aside_m * sn
    y = s0.y_m + along_m * sn + aside_m * c
    st = rig.plant.state
    rig.plant.state = type(st)(st.t_s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, x, y, s0.phi_rad)
    rig.controller.odometry = OdometryState(Pose(x, y, s0.phi_rad))


@pytest.mark.parametrize(
    ("along_m", "aside_m"), [(0.0, 0.3), (0.0, 0.5), (0.0, 1.0), (0.0, -0.7), (-0.5, 0.5)]
)
def test_armed_away_from_the_path_joins_it_within_the_planned_speed(
    rig_factory: RigFactory, along_m: float, aside_m: float
) -> None:
    """A2, A5: put down beside or behind the start, facing along the route: the reference
    resumes at the nearest point ahead, the commanded body speed stays within 1.05 x the
    planned top speed and the chair's true speed under 1.2 x, and the chair joins the path."""
    rig = rig_factory(record=False)
    v_plan = rig.provider.default.v_max_mps
    _put_down(rig, along_m, aside_m)
    true_peak, cmd_peak = [0.0], [0.0]

    def watch(_t: int) -> None:
        true_peak[0] = max(true_peak[0], _true_speed(rig))
        cmd_peak[0] = max(cmd_peak[0], abs(rig.controller.cascade_state.body.v_mps))

    rig.arm()
    rig.run_for(15.0, on_tick=watch)
    assert rig.state() is NodeState.RUNNING
    assert cmd_peak[0] <= PLAN_MARGIN * v_plan + 1e-9, (cmd_peak[0], v_plan)
    assert true_peak[0] <= TRUE_MARGIN * v_plan, (true_peak[0], v_plan)
    ref = rig.controller.last_reference
    assert ref is not None
    s = rig.plant.state
    assert math.hypot(ref.x_m - s.x_m, ref.y_m - s.y_m) < 0.1  # on the path by now


def test_rearmed_after_being_pushed_off_the_path_joins_within_the_planned_speed(
    rig_factory: RigFactory,
) -> None:
    """Stopped 24 s into the circuit, pushed 0.6 m to the side, re-armed."""
    rig = rig_factory(record=False)
    v_plan = rig.provider.default.v_max_mps
    rig.arm()
    rig.run_for(24.0)
    rig.supervisor.run = False
    rig.run_for(1.5)
    assert rig.state() is NodeState.DISARMED
    st = rig.plant.state
    x = st.x_m - 0.6 * math.sin(st.phi_rad)
    y = st.y_m + 0.6 * math.cos(st.phi_rad)
    rig.plant.state = type(st)(st.t_s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, x, y, st.phi_rad)
    from afc_embedded.control.types import Pose
    from afc_embedded.estimation.odometry import OdometryState

    rig.controller.odometry = OdometryState(Pose(x, y, st.phi_rad))
    true_peak, cmd_peak = [0.0], [0.0]

    def watch(_t: int) -> None:
        true_peak[0] = max(true_peak[0], _true_speed(rig))
        cmd_peak[0] = max(cmd_peak[0], abs(rig.controller.cascade_state.body.v_mps))

    rig.supervisor.run = True
    rig.run_for(12.0, on_tick=watch)
    assert rig.state() is NodeState.RUNNING
    assert cmd_peak[0] <= PLAN_MARGIN * v_plan + 1e-9, (cmd_peak[0], v_plan)
    assert true_peak[0] <= TRUE_MARGIN * v_plan, (true_peak[0], v_plan)
