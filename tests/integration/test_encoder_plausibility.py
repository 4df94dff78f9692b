"""A lying encoder stops the chair (ENCODER_IMPLAUSIBLE) within 0.5 s of the fault's onset;
faults of the chair itself (tyres, slip) never trip it; and in every built-in scenario the
chair's true speed stays within 1.2 x the planned maximum plus what a bump explains."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest

from afc_embedded.runtime.lifecycle import NodeState, StopReason
from sim_plant.faults import FaultSpec, FaultType, Wheel
from sim_plant.harness import ClosedLoop, LoopOptions
from sim_plant.model import true_body_rates
from sim_plant.scenario import builtin_names

from .conftest import Rig

RigFactory = Callable[..., Rig]
SENSOR = ("encoder-stuck", "encoder-inverted", "encoder-jump")
CHAIR = ("fault-free", "flat-left", "flat-right", "bump-left", "bump-right", "cascade")


def _run(scenario: str, seed: int = 0) -> dict[str, object]:
    loop = ClosedLoop(LoopOptions(scenario=scenario, seed=seed))
    try:
        r = loop.run().report
        r["v_plan"] = loop.trajectory.v_max_mps
        return r
    finally:
        loop.close()


@pytest.mark.parametrize("scenario", SENSOR)
def test_demo_json_reports_the_stop_delay_and_true_speed(scenario: str, tmp_path: Path) -> None:
    from sim_plant.demo import main

    out = tmp_path / "r.json"
    assert main(["--scenario", scenario, "--json", str(out), "--no-plot", "-q"]) == 0
    r = json.loads(out.read_text())
    assert (r["final_state"], r["stop_reason"]) == ("SAFE_STOP", "ENCODER_IMPLAUSIBLE"), r
    assert 0.0 <= r["stop_delay_s"] <= 0.5
    assert r["max_true_speed_mps"] < 0.5


@pytest.mark.parametrize("name", [n for n in builtin_names() if n not in SENSOR])
def test_every_builtin_scenario_keeps_the_true_speed_bounded(name: str) -> None:
    """(The three sensor-fault scenarios are checked through afc-demo above.)"""
    r = _run(name)
    bound = 1.2 * float(r["v_plan"]) * (0.30 + 0.015) / 0.30  # type: ignore[arg-type]
    assert float(r["max_true_speed_mps"]) < bound, (name, r["max_true_speed_mps"], bound)  # type: ignore[arg-type]
    if name in CHAIR:
        assert (r["final_state"], r["stop_reason"]) == ("DISARMED", "TRAJECTORY_DONE"), name
        assert r["plausibility_trips"] == 0, name


@pytest.mark.parametrize("scenario", ["flat-right", "cascade"])
def test_chair_faults_do_not_trip_plausibility_at_another_seed(scenario: str) -> None:
    """Seed 7 (gyro noise differs); benchmarks/bench_scenario_sweep.py runs 10 seeds."""
    r = _run(scenario, seed=7)
    assert r["stop_reason"] == "TRAJECTORY_DONE" and r["plausibility_trips"] == 0, r


def _true_speed(rig: Rig) -> float:
    s = rig.plant.state
    v, _ = true_body_rates(rig.plant.params, s, rig.plant.faults.effects(s.t_s, s))
    return abs(v)


@pytest.mark.parametrize("kind", [FaultType.ENCODER_STUCK, FaultType.ENCODER_INVERTED])
@pytest.mark.parametrize("wheel", [Wheel.LEFT, Wheel.RIGHT])
@pytest.mark.parametrize("onset_s", [0.8, 1.5, 12.0])
def test_stuck_or_inverted_encoder_stops_within_half_a_second(
    rig_factory: RigFactory, kind: FaultType, wheel: Wheel, onset_s: float
) -> None:
    """Also while slow (0.8 s after arming the chair creeps): the gyro and effort checks
    catch what the acceleration bound cannot."""
    rig = rig_factory(faults=[FaultSpec(type=kind, wheel=wheel, onset_s=onset_s)], record=False)
    rig.arm()
    t_arm = rig.plant.t_s
    rig.run_until(lambda: rig.plant.t_s >= t_arm + onset_s - 0.1, 30.0)
    onset = rig.plant.faults.faults[0].onset_s
    assert rig.state() is NodeState.RUNNING
    peak = [0.0]
    stopped = rig.run_until(
        lambda: rig.state() is not NodeState.RUNNING,
        1.0,
        on_tick=lambda _t: peak.__setitem__(0, max(peak[0], _true_speed(rig))),
    )
    assert stopped
    lc = rig.controller.lifecycle
    assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.ENCODER_IMPLAUSIBLE)
    assert rig.plant.t_s - onset <= 0.5
    assert peak[0] < 0.5
