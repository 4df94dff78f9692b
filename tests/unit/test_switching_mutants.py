"""The switch monitor's and the S:LAW option's documented values, pinned for their survivors.

Each switch is reported with its time, and the largest per-tick change of either wheel
target (rad/s) and either motor voltage (V) in the ``window`` ticks after it (the tick
before the switch starts that window) and in the same number of ticks before it. ``S`` in
``--switch-at S:LAW`` is any number of seconds >= 0; a bad option names every law.
"""

from __future__ import annotations

import pytest

from afc_embedded.control.types import WheelSpeeds
from afc_embedded.runtime.switching import SwitchMonitor, parse_switch, requested_law


def _feed(m: SwitchMonitor, rows: list[tuple[float, float, float, float]]) -> None:
    for left, right, vl, vr in rows:
        m.observe(WheelSpeeds(left, right), (vl, vr))


def test_the_switch_is_reported_at_its_time() -> None:
    m = SwitchMonitor(window=3)
    _feed(m, [(0.0, 0.0, 0.0, 0.0)] * 4)
    m.switched(12.5, "antifragile", "adaptive")
    ev = m.events[0]
    assert (ev.t_s, ev.from_law, ev.to_law) == (12.5, "antifragile", "adaptive")


def test_steps_before_the_switch_are_not_counted_after_it() -> None:
    m = SwitchMonitor(window=3)
    # A 1.0 rad/s and 2.0 V step two ticks before the switch, flat from then on.
    _feed(m, [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), (1.0, 1.0, 2.0, 2.0)])
    _feed(m, [(1.0, 1.0, 2.0, 2.0)])  # the tick before the switch
    m.switched(1.0, "antifragile", "robust")
    _feed(m, [(1.1, 1.1, 2.3, 2.3), (1.1, 1.1, 2.3, 2.3), (1.1, 1.1, 2.3, 2.3)])
    ev = m.events[0]
    assert ev.max_target_step_before == pytest.approx(1.0)
    assert ev.max_volt_step_before == pytest.approx(2.0)
    # After: only the step from the tick before the switch into the first tick after it.
    assert ev.max_target_step_after == pytest.approx(0.1)
    assert ev.max_volt_step_after == pytest.approx(0.3)


def test_a_step_between_the_last_two_ticks_before_the_switch_is_not_after_it() -> None:
    m = SwitchMonitor(window=2)
    _feed(m, [(0.0, 0.0, 0.0, 0.0), (0.5, 0.5, 4.0, 4.0)])  # the step is the last before
    m.switched(2.0, "robust", "adaptive")
    _feed(m, [(0.5, 0.5, 4.0, 4.0), (0.5, 0.5, 4.0, 4.0)])
    ev = m.events[0]
    assert ev.max_target_step_before == pytest.approx(0.5)
    assert ev.max_target_step_after == 0.0
    assert ev.max_volt_step_after == 0.0


@pytest.mark.parametrize("column", [0, 1, 2, 3])
def test_each_wheel_and_each_voltage_counts(column: int) -> None:
    m = SwitchMonitor(window=2)
    _feed(m, [(0.0, 0.0, 0.0, 0.0)])
    m.switched(1.0, "antifragile", "resilient")
    row = [0.0, 0.0, 0.0, 0.0]
    row[column] = 0.25
    _feed(m, [(row[0], row[1], row[2], row[3])] * 2)
    ev = m.events[0]
    target, volt = (0.25, 0.0) if column < 2 else (0.0, 0.25)
    assert (ev.max_target_step_after, ev.max_volt_step_after) == (target, volt)


def test_a_switch_at_zero_seconds_is_accepted() -> None:
    assert parse_switch("0:robust") == (0.0, 2)  # ControllerSelect 2 = ROBUST
    assert parse_switch("0.0:adaptive") == (0.0, 3)


def test_a_bad_switch_names_every_law() -> None:
    with pytest.raises(ValueError) as e:
        parse_switch("30:pid")
    assert "LAW one of antifragile, robust, adaptive, resilient, got '30:pid'" in str(e.value)


def test_only_the_last_window_ticks_count_before_a_switch() -> None:
    m = SwitchMonitor(window=2)
    # A 1.0 rad/s and 3.0 V step early in the run, then five flat ticks.
    _feed(m, [(0.0, 0.0, 0.0, 0.0), (1.0, 1.0, 3.0, 3.0)] + [(1.0, 1.0, 3.0, 3.0)] * 5)
    m.switched(5.0, "antifragile", "robust")
    ev = m.events[0]
    assert (ev.max_target_step_before, ev.max_volt_step_before) == (0.0, 0.0)


def test_a_step_window_ticks_before_the_switch_still_counts() -> None:
    m = SwitchMonitor(window=2)
    # The step is the earlier of the last two per-tick changes before the switch.
    _feed(
        m, [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), (1.0, 1.0, 3.0, 3.0), (1.0, 1.0, 3.0, 3.0)]
    )
    m.switched(4.0, "antifragile", "robust")
    ev = m.events[0]
    assert (ev.max_target_step_before, ev.max_volt_step_before) == (1.0, 3.0)


def test_controller_select_1_switches_back_to_antifragile() -> None:
    # ControllerSelect 1 = ANTIFRAGILE (e.g. --switch-at 45:antifragile after another law).
    assert requested_law(1, "robust") == "antifragile"
    assert requested_law(1, "adaptive") == "antifragile"
