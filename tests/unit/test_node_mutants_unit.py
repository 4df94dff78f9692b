"""Unit-level tests written for surviving mutants of ``ControllerNode`` (the node built on a
virtual bus, no loop run): each pins a behaviour the docs promise."""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterator

import can
import pytest

from afc_embedded.config import ControllerConfig
from afc_embedded.control.cascade import TrackingCascade
from afc_embedded.control.registry import LAWS, build_cascade
from afc_embedded.control.types import Measured, Pose, WheelSpeeds
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.clock import SimulatedClock
from afc_embedded.runtime.controller_node import ControllerNode
from afc_embedded.runtime.trajectories import TrajectoryProvider

_channels = itertools.count()
# The MPC's own wall-clock budget can make a step a fallback on a loaded machine
# (docs/controllers/adaptive.md); a budget of 1 s makes its steps deterministic.
CFG = ControllerConfig(law_params={"adaptive": {"solve_budget_s": 1.0}})


@pytest.fixture
def node() -> Iterator[ControllerNode]:
    bus = can.Bus(interface="virtual", channel=f"afc-unit-{os.getpid()}-{next(_channels)}")
    try:
        yield ControllerNode(
            bus, WheelchairCodec.from_dbc(), CFG, SimulatedClock(), TrajectoryProvider(CFG)
        )
    finally:
        bus.shutdown()


def _first_step(c: TrackingCascade, node: ControllerNode) -> tuple[float, float]:
    """One control step from the law's initial state, 5 cm beside the reference at 5 s."""
    ref = node.trajectory.sample(5.0)
    meas = Measured(Pose(ref.x_m, ref.y_m + 0.05, ref.phi_rad + 0.1), 0.2, 0.0)
    _, volts, _ = c.step(c.initial_state(), ref, meas, WheelSpeeds(0.6, 0.7))
    return float(volts[0]), float(volts[1])


def test_every_registered_law_is_the_one_a_live_switch_selects(node: ControllerNode) -> None:
    """``ControllerSelect`` names the control law to run (the DBC; docs/controllers): the
    node's law for each name behaves as that law built on its own, and the four laws do not
    all behave alike (so a table holding one law four times would fail)."""
    assert set(node.laws) == set(LAWS) == {"antifragile", "robust", "adaptive", "resilient"}
    outputs = {}
    for name in LAWS:
        outputs[name] = _first_step(node.laws[name], node)
        assert outputs[name] == _first_step(build_cascade(CFG, name), node), name
    assert len(set(outputs.values())) == len(outputs), outputs  # each law its own


@pytest.mark.parametrize("steps", [1, 2])
def test_a_frozen_wheel_at_1_5_radps_is_an_acceleration_also_for_inexact_intervals(
    steps: int,
) -> None:
    """P11 through the node: feedback without a sequence number (an inexact interval, as
    behind a velocity drive) gets the one other interval it may span, no more: a wheel at
    about 1.5 rad/s whose counts freeze is still beyond the 60 rad/s^2 bound, whether its
    interval is inferred as one period or two."""
    from afc_embedded.drives.base import WheelSample
    from sim_plant.harness import ClosedLoop, LoopOptions

    loop = ClosedLoop(LoopOptions(duration_s=0.1))
    try:
        node = loop.controller
        ms = 1_000_000
        c = 80  # counts per 10 ms: 80 x 2 pi / 32768 / 0.01 s = 1.53 rad/s
        for t, counts in [(0, 0), (10, c), (20, 2 * c), (30, 3 * c)]:
            node._on_encoders(WheelSample((counts, counts), 1, exact=False), t * ms)
        assert node.counters.plausibility == 0  # steady 1.53 rad/s: fine
        t_frozen = 30 + 10 * steps
        node._on_encoders(WheelSample((3 * c, 3 * c), steps, exact=False), t_frozen * ms)
        assert node.counters.plausibility == 1
        # Each implausible sample counts (the demo report's plausibility_trips): a jump of
        # two periods' counts in one (0 to 3 rad/s) is the second.
        node._on_encoders(WheelSample((5 * c, 5 * c), 1, exact=False), (t_frozen + 10) * ms)
        assert node.counters.plausibility == 2
    finally:
        loop.close()
