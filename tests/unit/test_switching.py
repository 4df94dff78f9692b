"""Live-switch plumbing: ControllerSelect values, the S:LAW option, the supervisor's script,
and the bumpless hand-over of the cascade state."""

from __future__ import annotations

import pytest

from afc_embedded.config import ControllerConfig
from afc_embedded.control.registry import build_law
from afc_embedded.control.types import Measured, Pose, ReferenceSample, WheelSpeeds
from afc_embedded.runtime.supervisor_node import SupervisorScript
from afc_embedded.runtime.switching import parse_switch, requested_law


def test_controller_select_values() -> None:
    assert requested_law(0, "antifragile") is None  # KEEP
    assert requested_law(1, "antifragile") is None  # the running law
    assert requested_law(2, "antifragile") == "robust"
    assert requested_law(3, "antifragile") == "adaptive"
    assert requested_law(4, "robust") == "resilient"
    assert requested_law(9, "robust") is None  # not a law: keep


def test_parse_switch() -> None:
    assert parse_switch("30:adaptive") == (30.0, 3)
    assert parse_switch("0.5:ANTIFRAGILE") == (0.5, 1)
    for bad in ("30", "x:robust", "-1:robust", "30:pid", "nan:robust"):
        with pytest.raises(ValueError, match="S:LAW"):
            parse_switch(bad)


def test_supervisor_script_sends_the_last_due_switch() -> None:
    s = SupervisorScript(switches=((10.0, 3), (20.0, 1)))
    assert [s.controller_select(t) for t in (0.0, 9.99, 10.0, 15.0, 20.0, 99.0)] == [
        0,
        0,
        3,
        3,
        1,
        1,
    ]


@pytest.mark.parametrize("to", ["robust", "adaptive", "resilient"])
def test_engage_from_keeps_targets_pids_and_limiter(to: str) -> None:
    cfg = ControllerConfig()
    a, b = build_law(cfg, "antifragile"), build_law(cfg, to)
    ref = ReferenceSample(0.0, 0.0, 0.0, 0.0, 0.4, 0.2)
    meas = Measured(Pose(0.0, 0.0, 0.0), 0.4, 0.2)
    wheels = WheelSpeeds(1.1, 1.5)
    s = a.initial_state()
    for _ in range(23):
        s, _, _ = a.step(s, ref, meas, wheels)
    t = b.engage_from(s)
    assert (t.targets, t.body, t.limiter, t.left, t.right, t.ticks) == (
        s.targets,
        s.body,
        s.limiter,
        s.left,
        s.right,
        s.ticks,
    )
    # the next outer step moves each wheel target by at most one period's allowed change:
    # (1.5 m/s^2 * 0.05 s + 0.30 m * 4 rad/s^2 * 0.05 s) / 0.30 m = 0.45 rad/s
    while t.ticks % b.n_outer:
        t, _, _ = b.step(t, ref, meas, wheels)
    t2, _, _ = b.step(t, ref, meas, wheels)
    assert abs(t2.targets.left_radps - t.targets.left_radps) <= 0.45 + 1e-9
    assert abs(t2.targets.right_radps - t.targets.right_radps) <= 0.45 + 1e-9
