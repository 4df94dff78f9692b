"""The live-switch request and the set-point monitor around a switch, value by value
(survivors of the switching mutant run: no test reached ``SwitchMonitor.switched``)."""

from __future__ import annotations

import pytest

from afc_embedded.control.types import WheelSpeeds
from afc_embedded.runtime.switching import SwitchMonitor, parse_switch, requested_law


def test_select_1_asks_for_antifragile_when_another_law_runs() -> None:
    # ControllerSelect = ActiveController + 1: 1 is antifragile (value 0), not KEEP.
    assert requested_law(1, "robust") == "antifragile"


def test_a_switch_at_zero_seconds_is_accepted() -> None:
    assert parse_switch("0:robust") == (0.0, 2)


def _feed(m: SwitchMonitor, lefts: list[float], volts_left: list[float] | None = None) -> None:
    vl = volts_left if volts_left is not None else [0.0] * len(lefts)
    for left, v in zip(lefts, vl, strict=True):
        m.observe(WheelSpeeds(left, 0.0), (v, 0.0))


def test_the_step_before_a_switch_counts_the_last_window_ticks() -> None:
    # window 4: the 5 samples before the switch give 4 steps; a step 4 ticks back counts.
    m = SwitchMonitor(window=4)
    _feed(m, [0.0] * 6 + [1.0] * 4)
    m.switched(1.0, "antifragile", "robust")
    assert m.events[0].max_target_step_before == 1.0


def test_a_step_older_than_the_window_is_not_counted_before_the_switch() -> None:
    m = SwitchMonitor(window=4)
    _feed(m, [9.0] * 5 + [0.0] * 5, [7.0] * 5 + [0.0] * 5)
    m.switched(1.0, "antifragile", "robust")
    ev = m.events[0]
    assert ev.max_target_step_before == 0.0
    assert ev.max_volt_step_before == 0.0


def test_the_very_first_sample_leaves_the_history() -> None:
    m = SwitchMonitor(window=4)
    _feed(m, [9.0] + [0.0] * 20)
    m.switched(2.0, "antifragile", "robust")
    assert m.events[0].max_target_step_before == 0.0


def test_the_step_after_a_switch_is_stated_when_the_window_closes() -> None:
    m = SwitchMonitor(window=4)
    _feed(m, [0.0] * 6)
    m.switched(0.6, "antifragile", "adaptive")
    # a target step on the 2nd tick after, a left-voltage step on the 4th (the last)
    _feed(m, [0.0, 2.0, 2.0], [0.0, 0.0, 0.0])
    ev = m.events[0]
    assert (ev.max_target_step_after, ev.max_volt_step_after) == (0.0, 0.0)  # window open
    _feed(m, [5.0], [3.0])
    assert (ev.from_law, ev.to_law, ev.t_s) == ("antifragile", "adaptive", 0.6)
    assert ev.max_target_step_after == 3.0
    assert ev.max_volt_step_after == 3.0
    assert ev.max_target_step_before == 0.0


def test_each_switch_gets_its_own_after_step() -> None:
    m = SwitchMonitor(window=2)
    _feed(m, [0.0] * 4)
    m.switched(0.4, "antifragile", "robust")
    _feed(m, [1.0, 1.0])
    m.switched(0.6, "robust", "adaptive")
    _feed(m, [1.0, 1.5])
    m.switched(0.8, "adaptive", "resilient")
    _feed(m, [1.5, 4.0])
    assert [e.max_target_step_after for e in m.events] == [1.0, 0.5, 2.5]
    assert [e.max_target_step_before for e in m.events] == [0.0, 1.0, 0.5]


@pytest.mark.parametrize(("left", "right"), [(0.0, 4.0), (4.0, 0.0)])
def test_both_wheels_and_both_voltages_count(left: float, right: float) -> None:
    m = SwitchMonitor(window=2)
    m.observe(WheelSpeeds(0.0, 0.0), (0.0, 0.0))
    m.observe(WheelSpeeds(left, right), (left / 2, right / 2))
    m.switched(0.2, "antifragile", "robust")
    assert m.events[0].max_target_step_before == 4.0
    assert m.events[0].max_volt_step_before == 2.0


def test_a_step_just_before_the_switch_counts_before_and_not_after() -> None:
    m = SwitchMonitor(window=4)
    _feed(m, [0.0] * 6 + [0.0, 0.0, 5.0, 0.0])
    m.switched(1.0, "antifragile", "robust")
    _feed(m, [0.0] * 4)
    ev = m.events[0]
    assert (ev.max_target_step_before, ev.max_target_step_after) == (5.0, 0.0)


def test_steps_are_differences_of_the_same_signal_over_the_whole_window() -> None:
    # Constant, unequal set-points on every channel and one left-voltage step early in the
    # window: the targets did not step, the voltages stepped by 0.5 V.
    m = SwitchMonitor(window=3)
    for v_left in (2.0, 2.5, 2.5, 2.5):
        m.observe(WheelSpeeds(1.0, 3.0), (v_left, -1.0))
    m.switched(0.4, "antifragile", "robust")
    ev = m.events[0]
    assert ev.max_target_step_before == 0.0
    assert ev.max_volt_step_before == 0.5
