"""The scheduler's exact figures: what counts as due, what counts as an overrun, and the
period and cost statistics the controller's overrun budget and status frame read."""

from __future__ import annotations

import types

import pytest

from afc_embedded.runtime.clock import SimulatedClock
from afc_embedded.runtime.scheduler import FixedRateScheduler, PeriodicTask

MS = 1_000_000


def _noop(now_ns: int) -> None:
    return None


@pytest.mark.parametrize("period", [0, -1, -10 * MS])
def test_a_period_must_be_positive(period: int) -> None:
    with pytest.raises(ValueError, match="period_ns must be > 0"):
        PeriodicTask("t", period, _noop)


def test_a_one_nanosecond_period_is_accepted() -> None:
    assert PeriodicTask("t", 1, _noop).period_ns == 1


def test_name_tasks_and_started_flag() -> None:
    a, b = PeriodicTask("a", 10 * MS, _noop), PeriodicTask("b", 20 * MS, _noop, offset_ns=5 * MS)
    s = FixedRateScheduler("node", [a, b])
    assert s.name == "node" and s.tasks == [a, b]
    assert not s.started
    s.start(100 * MS)
    assert s.started
    assert (a.next_deadline_ns, b.next_deadline_ns) == (100 * MS, 105 * MS)
    assert s.next_deadline_ns() == 100 * MS
    assert s.task("b") is b
    with pytest.raises(KeyError, match="'c'"):
        s.task("c")


def test_a_task_due_exactly_now_runs_and_the_count_is_returned() -> None:
    clock = SimulatedClock(0)
    ran: list[str] = []
    a = PeriodicTask("a", 10 * MS, lambda n: ran.append("a"))
    b = PeriodicTask("b", 10 * MS, lambda n: ran.append("b"), offset_ns=1)
    s = FixedRateScheduler("n", [a, b])
    s.start(0)
    assert s.run_due(clock) == 1 and ran == ["a"]  # b is 1 ns in the future
    clock.advance(1)
    assert s.run_due(clock) == 1 and ran == ["a", "b"]
    assert s.run_due(clock) == 0


def test_due_tasks_run_in_deadline_order_whatever_the_list_order() -> None:
    clock = SimulatedClock(0)
    ran: list[str] = []
    late = PeriodicTask("late", 10 * MS, lambda n: ran.append("late"), offset_ns=3 * MS)
    early = PeriodicTask("early", 10 * MS, lambda n: ran.append("early"), offset_ns=1 * MS)
    s = FixedRateScheduler("n", [late, early])
    s.start(0)
    clock.advance(5 * MS)
    assert s.run_due(clock) == 2
    assert ran == ["early", "late"]


def test_period_statistics_from_the_start_times() -> None:
    clock = SimulatedClock(0)
    t = PeriodicTask("t", 10 * MS, _noop)
    s = FixedRateScheduler("n", [t])
    s.start(0)
    for at in (0, 12 * MS, 20 * MS, 30 * MS):  # periods 12, 8, 10 ms: the last is no extreme
        clock.sleep_until(at)
        s.run_due(clock)
    st = t.stats
    assert st.runs == 4 and st.last_start_ns == 30 * MS
    assert st.period_sum_ns == 30 * MS
    assert (st.period_min_ns, st.period_max_ns) == (8 * MS, 12 * MS)
    assert st.period_mean_s == pytest.approx(0.010)
    assert st.overruns == 0


def test_cost_statistics_come_from_the_performance_counter(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # The scheduler's own view of the performance counter (only its module is patched).
    readings = iter([0, 300, 1_000, 1_100, 2_000, 2_700])  # costs 300, 100, 700 ns
    fake = types.SimpleNamespace(perf_counter_ns=lambda: next(readings))
    monkeypatch.setattr("afc_embedded.runtime.scheduler.time", fake)
    clock = SimulatedClock(0)
    t = PeriodicTask("t", 10 * MS, _noop)
    s = FixedRateScheduler("n", [t])
    s.start(0)
    for k in range(3):
        clock.sleep_until(k * 10 * MS)
        s.run_due(clock)
    st = t.stats
    assert (st.exec_last_ns, st.exec_max_ns, st.exec_sum_ns) == (700, 700, 1_100)
    assert st.exec_mean_s == pytest.approx(1_100 / 3 / 1e9)


def test_each_lost_activation_is_one_overrun_and_the_grid_is_kept() -> None:
    clock = SimulatedClock(0)

    def slow(now_ns: int) -> None:
        clock.advance(25 * MS)  # the activations at 10 and 20 ms are lost

    t = PeriodicTask("t", 10 * MS, slow)
    s = FixedRateScheduler("n", [t])
    s.start(0)
    s.run_due(clock)
    assert t.stats.overruns == 2
    assert t.next_deadline_ns == 30 * MS  # the next one on the grid, not 25 + 10 ms
    assert s.overruns() == 2
    # The count accumulates: the node's overrun budget reads its growth per tick.
    clock.sleep_until(30 * MS)
    s.run_due(clock)  # ends at 55 ms: 40 and 50 lost
    assert t.stats.overruns == 4 and t.next_deadline_ns == 60 * MS


def test_a_tick_just_inside_its_period_is_no_overrun() -> None:
    clock = SimulatedClock(0)
    t = PeriodicTask("t", 10 * MS, lambda n: clock.advance(10 * MS - 1))
    s = FixedRateScheduler("n", [t])
    s.start(0)
    s.run_due(clock)
    assert t.stats.overruns == 0 and t.next_deadline_ns == 10 * MS


def test_overruns_of_all_tasks_add_up() -> None:
    clock = SimulatedClock(0)
    a = PeriodicTask("a", 10 * MS, lambda n: clock.advance(15 * MS))
    b = PeriodicTask("b", 100 * MS, _noop, offset_ns=50 * MS)
    s = FixedRateScheduler("n", [a, b])
    s.start(0)
    s.run_due(clock)
    assert (a.stats.overruns, b.stats.overruns, s.overruns()) == (1, 0, 1)
