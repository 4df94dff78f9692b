"""The fixed-rate scheduler on the simulated clock: deadlines, ordering, overruns."""

from __future__ import annotations

from afc_embedded.runtime.clock import SimulatedClock
from afc_embedded.runtime.scheduler import Executor, FixedRateScheduler, PeriodicTask

MS = 1_000_000


def test_tasks_run_on_an_absolute_grid() -> None:
    clock = SimulatedClock()
    starts: list[int] = []
    sched = FixedRateScheduler("s", [PeriodicTask("t", 10 * MS, starts.append)])
    Executor(clock, [sched]).run(until_ns=100 * MS)
    assert starts == [k * 10 * MS for k in range(11)]
    st = sched.task("t").stats
    assert st.runs == 11
    assert st.overruns == 0
    assert st.period_min_ns == st.period_max_ns == 10 * MS
    assert abs(st.period_mean_s - 0.010) < 1e-12


def test_two_rates_and_offsets_interleave_in_deadline_order() -> None:
    clock = SimulatedClock()
    seen: list[tuple[str, int]] = []
    fast = PeriodicTask("fast", 10 * MS, lambda t: seen.append(("fast", t)))
    slow = PeriodicTask("slow", 50 * MS, lambda t: seen.append(("slow", t)), offset_ns=5 * MS)
    sched = FixedRateScheduler("s", [slow, fast])
    Executor(clock, [sched]).run(until_ns=60 * MS)
    assert [n for n, _ in seen].count("fast") == 7
    assert ("slow", 5 * MS) in seen and ("slow", 55 * MS) in seen
    times = [t for _, t in seen]
    assert times == sorted(times)


def test_schedulers_run_in_the_given_order_at_equal_deadlines() -> None:
    clock = SimulatedClock()
    order: list[str] = []
    a = FixedRateScheduler("a", [PeriodicTask("a", 10 * MS, lambda t: order.append("a"))])
    b = FixedRateScheduler("b", [PeriodicTask("b", 10 * MS, lambda t: order.append("b"))])
    Executor(clock, [a, b]).run(until_ns=20 * MS)
    assert order == ["a", "b"] * 3


def test_a_stall_counts_missed_activations_and_skips_them() -> None:
    clock = SimulatedClock()
    starts: list[int] = []

    def fn(t: int) -> None:
        starts.append(t)
        if t == 20 * MS:
            clock.advance(35 * MS)  # the loop stalls for 3.5 periods

    sched = FixedRateScheduler("s", [PeriodicTask("t", 10 * MS, fn)])
    Executor(clock, [sched]).run(until_ns=100 * MS)
    # Deadlines 30, 40 and 50 ms are lost; the next activation is the next future one.
    assert sched.task("t").stats.overruns == 3
    assert 60 * MS in starts
    assert all(t not in starts for t in (30 * MS, 40 * MS, 50 * MS))
    # No catch-up burst: every start is on the 10 ms grid.
    assert all(t % (10 * MS) == 0 for t in starts)


def test_should_stop_ends_the_run() -> None:
    clock = SimulatedClock()
    count = [0]

    def fn(t: int) -> None:
        count[0] += 1

    sched = FixedRateScheduler("s", [PeriodicTask("t", 10 * MS, fn)])
    Executor(clock, [sched]).run(should_stop=lambda: count[0] >= 5)
    assert count[0] == 5


def test_duplicate_task_names_are_rejected() -> None:
    import pytest

    with pytest.raises(ValueError, match="duplicate"):
        FixedRateScheduler("s", [PeriodicTask("t", MS, print), PeriodicTask("t", MS, print)])
    with pytest.raises(ValueError, match="period"):
        PeriodicTask("t", 0, print)
