"""Fixed-rate scheduling on absolute deadlines.

Each task's k-th deadline is ``start + offset + k * period``: the deadline moves forward by
whole periods, never by "now + period", so lateness does not accumulate as drift. A task
that finds its next deadline already past counts the missed activations as overruns and
skips to the next future deadline (it never runs a burst of catch-up cycles, which would
feed stale data to the motors).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from afc_embedded.runtime.clock import Clock, SimulatedClock

TaskFn = Callable[[int], None]


@dataclass
class TaskStats:
    """What a task measured about itself: activations, overruns, period and cost."""

    runs: int = 0
    overruns: int = 0
    last_start_ns: int | None = None
    period_sum_ns: int = 0
    period_min_ns: int | None = None
    period_max_ns: int | None = None
    exec_last_ns: int = 0
    exec_max_ns: int = 0
    exec_sum_ns: int = 0

    @property
    def period_mean_s(self) -> float:
        n = self.runs - 1
        return self.period_sum_ns / n / 1e9 if n > 0 else 0.0

    @property
    def exec_mean_s(self) -> float:
        return self.exec_sum_ns / self.runs / 1e9 if self.runs else 0.0


@dataclass
class PeriodicTask:
    """A callback run every ``period_ns``; it receives the time it was started at."""

    name: str
    period_ns: int
    fn: TaskFn
    offset_ns: int = 0
    next_deadline_ns: int = 0
    stats: TaskStats = field(default_factory=TaskStats)

    def __post_init__(self) -> None:
        if self.period_ns <= 0:
            raise ValueError(f"task {self.name!r}: period_ns must be > 0, got {self.period_ns}")


class FixedRateScheduler:
    """Runs a node's periodic tasks on absolute deadlines of one clock.

    Execution cost is measured with ``perf_counter_ns`` (CPU cost is real even in
    lock-step); deadlines and periods use the scheduler's clock.
    """

    def __init__(self, name: str, tasks: Sequence[PeriodicTask]) -> None:
        names = [t.name for t in tasks]
        if len(set(names)) != len(names):
            raise ValueError(f"scheduler {name!r}: duplicate task names {names}")
        self.name = name
        self.tasks = list(tasks)
        self._started = False

    def start(self, now_ns: int) -> None:
        for t in self.tasks:
            t.next_deadline_ns = now_ns + t.offset_ns
        self._started = True

    @property
    def started(self) -> bool:
        return self._started

    def next_deadline_ns(self) -> int:
        return min(t.next_deadline_ns for t in self.tasks)

    def run_due(self, clock: Clock) -> int:
        """Run every task whose deadline has come, in deadline order. Returns how many ran."""
        now = clock.now_ns()
        # Decide what is due first (usually one task), sort only that: no per-call sort of
        # every task on the hot path.
        due = [t for t in self.tasks if t.next_deadline_ns <= now]
        if len(due) > 1:
            due.sort(key=lambda t: t.next_deadline_ns)
        for task in due:
            self._run(task, clock)
        return len(due)

    @staticmethod
    def _run(task: PeriodicTask, clock: Clock) -> None:
        start = clock.now_ns()
        st = task.stats
        if st.last_start_ns is not None:
            p = start - st.last_start_ns
            st.period_sum_ns += p
            st.period_min_ns = p if st.period_min_ns is None else min(st.period_min_ns, p)
            st.period_max_ns = p if st.period_max_ns is None else max(st.period_max_ns, p)
        st.last_start_ns = start
        c0 = time.perf_counter_ns()
        task.fn(start)
        cost = time.perf_counter_ns() - c0
        st.runs += 1
        st.exec_last_ns = cost
        st.exec_max_ns = max(st.exec_max_ns, cost)
        st.exec_sum_ns += cost
        # Advance on the absolute grid; count every activation that is already lost.
        nxt = task.next_deadline_ns + task.period_ns
        end = clock.now_ns()
        if nxt <= end:
            missed = (end - nxt) // task.period_ns + 1
            st.overruns += missed
            nxt += missed * task.period_ns
        task.next_deadline_ns = nxt

    def task(self, name: str) -> PeriodicTask:
        for t in self.tasks:
            if t.name == name:
                return t
        raise KeyError(name)

    def overruns(self) -> int:
        return sum(t.stats.overruns for t in self.tasks)


class Executor:
    """Drives one or more schedulers on one clock.

    With a ``SimulatedClock`` this is lock-step: the clock jumps to the earliest deadline
    and every due task runs, schedulers in the order given (so a plant listed before the
    controller publishes before the controller reads, as on a real bus with zero latency).
    With a ``MonotonicClock`` the very same loop paces the nodes by the wall.
    """

    def __init__(self, clock: Clock, schedulers: Sequence[FixedRateScheduler]) -> None:
        if not schedulers:
            raise ValueError("Executor needs at least one scheduler")
        self.clock = clock
        self.schedulers = list(schedulers)

    def run(
        self,
        until_ns: int | None = None,
        should_stop: Callable[[], bool] | None = None,
        on_tick: Callable[[int], None] | None = None,
    ) -> None:
        """Run until ``until_ns`` (clock time), or until ``should_stop()`` returns True."""
        now = self.clock.now_ns()
        for s in self.schedulers:
            if not s.started:
                s.start(now)
        while True:
            if should_stop is not None and should_stop():
                return
            deadline = min(s.next_deadline_ns() for s in self.schedulers)
            if until_ns is not None and deadline > until_ns:
                self.clock.sleep_until(until_ns)
                return
            self.clock.sleep_until(deadline)
            for s in self.schedulers:
                s.run_due(self.clock)
            if on_tick is not None:
                on_tick(self.clock.now_ns())

    @property
    def lockstep(self) -> bool:
        return isinstance(self.clock, SimulatedClock)
