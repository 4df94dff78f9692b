"""The phase lock's documented behaviour, pinned where mutation testing found it unchecked.

``--sensor-sync`` (module docstring of ``afc_embedded/runtime/phase_lock.py``, docs/hil.md):
the control tick is phased to run 0.5 ms after each encoder frame arrives; a tap sees the
receive timestamp (wall clock) of each feedback frame only; after each tick the newest
frame's age at the tick's deadline is compared with the lead, the next deadline moves by
``gain`` times the wrapped phase error, at most a quarter period per tick; deadlines still
advance by whole periods. A tick more than 0.2 ms off its target phase counts as not locked
(``corrections``: the "within +-0.2 ms of its target phase in only 5 361 of 27 821 ticks"
figure of docs/hil.md).
"""

from __future__ import annotations

import itertools

import can
import pytest

from afc_embedded.runtime.phase_lock import PhaseLock, chain_taps
from afc_embedded.runtime.scheduler import PeriodicTask

FEEDBACK = 0x30
OTHER = 0x31
WALL_OFFSET_NS = 1_797_000_000_000_000_000  # wall clock in December 2026 (ns since 1970)
NODE_START_NS = 5_000_000_000  # a monotonic clock 5 s after boot


def _frame(timestamp_s: float, arbitration_id: int = FEEDBACK, error: bool = False) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, timestamp=timestamp_s, is_error_frame=error)


def _run(
    period_ns: int, arrival_phase_ns: int, ticks: int = 300, **lock_kw: float
) -> tuple[list[int], PhaseLock]:
    """A task on a monotonic node clock, frames stamped by the wall clock (as python-can
    does), one frame per period arriving ``arrival_phase_ns`` into it; each tick sees the
    frames that arrived before its deadline. Returns the tick start times and the lock."""
    now = [NODE_START_NS]
    ran: list[int] = []
    task = PeriodicTask("control", period_ns, ran.append)
    lock = PhaseLock(
        task,
        [FEEDBACK],
        lambda: now[0],
        wall_now_ns=lambda: now[0] + WALL_OFFSET_NS,
        **lock_kw,
    )
    task.next_deadline_ns = NODE_START_NS
    k = 0
    for _ in range(ticks):
        t = task.next_deadline_ns
        while NODE_START_NS + k * period_ns + arrival_phase_ns <= t:
            arrival = NODE_START_NS + k * period_ns + arrival_phase_ns
            lock.tap(_frame((arrival + WALL_OFFSET_NS) / 1e9))
            k += 1
        now[0] = t
        task.fn(t)
        task.next_deadline_ns += period_ns  # what the scheduler does after the tick
    return ran, lock


def _lead_of(ran_ns: int, period_ns: int, arrival_phase_ns: int) -> int:
    """How long after the newest frame's arrival a tick ran."""
    return (ran_ns - NODE_START_NS - arrival_phase_ns) % period_ns


@pytest.mark.parametrize("period_ns", [10_000_000, 6_000_000])
def test_default_lead_is_half_a_ms_on_separate_wall_and_node_clocks(period_ns: int) -> None:
    # Frames stamped on the wall clock (1.8e18 ns), ticks on a monotonic clock (5e9 ns):
    # the default lock still runs each tick 0.5 ms after the frame, at any control period.
    arrival = 3_000_000
    ran, _ = _run(period_ns, arrival)
    assert _lead_of(ran[0], period_ns, arrival) == period_ns - arrival  # started far off
    for r in ran[-50:]:
        assert abs(_lead_of(r, period_ns, arrival) - 500_000) < 50_000
    periods = [b - a for a, b in zip(ran[-50:], ran[-49:], strict=False)]
    assert all(abs(p - period_ns) < 50_000 for p in periods)  # the rate is unchanged


def test_default_lock_slides_a_little_per_period_never_past_the_target() -> None:
    # Frames 8.5 ms into each period: every tick starts 1.5 ms after the newest frame, 1 ms
    # behind its target. Each correction is a fraction of the error, so the lead shrinks
    # towards 0.5 ms from above and never jumps past it.
    period = 10_000_000
    arrival = 8_500_000
    ran, _ = _run(period, arrival, ticks=100)
    errors = [_lead_of(r, period, arrival) - 500_000 for r in ran]
    assert abs(errors[0] - 1_000_000) < 1_000  # (wall timestamps are floats: < 1 us)
    assert all(e > -1_000 for e in errors), errors  # never past the target
    assert all(b <= a + 1_000 for a, b in itertools.pairwise(errors)), errors
    assert abs(errors[-1]) < 5_000


# ------------------------------------------------------------------ one tick, exact ages
P = 10_000_000
FRAME_S = 1.0  # the newest frame's wall timestamp: 1.0 s is exact in binary
FRAME_NS = 1_000_000_000


def _one_tick(
    age_ns: int | None,
    taps: tuple[can.Message, ...] = (),
    lead_s: float = 0.0005,
    gain: float = 0.3,
) -> tuple[PhaseLock, int, int]:
    """One tick whose deadline is ``age_ns`` after a feedback frame (node clock = wall
    clock here); ``taps`` are seen after that frame. Returns the lock, the deadline shift
    (> 0: the next tick runs earlier) and the next deadline itself."""
    deadline = FRAME_NS + (age_ns if age_ns is not None else 0)
    task = PeriodicTask("control", P, lambda _t: None)
    lock = PhaseLock(
        task, [FEEDBACK], lambda: deadline, lead_s=lead_s, gain=gain, wall_now_ns=lambda: deadline
    )
    if age_ns is not None:
        lock.tap(_frame(FRAME_S))
    for m in taps:
        lock.tap(m)
    task.next_deadline_ns = deadline
    task.fn(deadline)
    return lock, deadline - task.next_deadline_ns, task.next_deadline_ns


def test_an_old_frame_moves_the_next_tick_earlier_by_gain_times_the_error() -> None:
    # Frame 3 ms old at the deadline, lead 0.5 ms: error +2.5 ms, gain 0.3: 0.75 ms earlier.
    lock, shift, _ = _one_tick(3_000_000)
    assert lock.last_error_ns == 2_500_000
    assert shift == 750_000
    # A frame that just arrived (0.1 ms): error -0.4 ms, the next tick 0.12 ms later.
    lock, shift, _ = _one_tick(100_000)
    assert lock.last_error_ns == -400_000
    assert shift == -120_000


def test_no_feedback_frame_yet_nothing_is_locked_or_counted() -> None:
    lock, shift, _ = _one_tick(None)
    assert shift == 0
    assert lock.last_error_ns == 0
    assert lock.corrections == 0


@pytest.mark.parametrize("age_ns", [-P, 2 * P, 2 * P + P // 2])
def test_no_recent_frame_window_edges_and_beyond_are_not_locked_to(age_ns: int) -> None:
    # Only a frame whose age is strictly between -1 and 2 periods is one to lock to; at
    # either edge or older, nothing moves and nothing is counted.
    lock, shift, _ = _one_tick(age_ns)
    assert shift == 0
    assert lock.corrections == 0


@pytest.mark.parametrize(("age_ns", "shift_ns"), [(-P + 1, 150_000), (2 * P - 1, 150_000)])
def test_just_inside_the_window_the_lock_corrects(age_ns: int, shift_ns: int) -> None:
    # age -P + 1 / 2P - 1: wrapped error -0.5 ms + 1 ns (and -0.5 ms - 1 ns) -> about 0.15 ms later.
    _, shift, _ = _one_tick(age_ns)
    assert abs(shift + shift_ns) <= 1


@pytest.mark.parametrize(("age_ns", "shift_ns"), [(4_500_000, 2_500_000), (-3_500_000, -2_500_000)])
def test_a_correction_is_at_most_a_quarter_period_and_whole_ns(age_ns: int, shift_ns: int) -> None:
    # gain 1: an error of +-4 ms would move the deadline 4 ms; it is held to P/4 = 2.5 ms,
    # and deadlines stay whole nanoseconds (PeriodicTask.next_deadline_ns: int).
    lock, shift, nxt = _one_tick(age_ns, gain=1.0)
    assert abs(lock.last_error_ns) == 4_000_000
    assert shift == shift_ns
    assert type(nxt) is int


@pytest.mark.parametrize(("error_ns", "counted"), [(200_000, 0), (200_001, 1), (-200_000, 0)])
def test_within_0_2_ms_is_locked_outside_is_counted(error_ns: int, counted: int) -> None:
    lock, _, _ = _one_tick(500_000 + error_ns)
    assert lock.last_error_ns == error_ns
    assert lock.corrections == counted


def test_every_unlocked_tick_counts_once() -> None:
    now = [0]
    task = PeriodicTask("control", P, lambda _t: None)
    lock = PhaseLock(task, [FEEDBACK], lambda: now[0], wall_now_ns=lambda: now[0])
    for k in range(1, 4):  # three ticks, each 1 ms off (frame 1.5 ms old at the deadline)
        lock.tap(_frame(float(k)))
        now[0] = k * FRAME_NS + 1_500_000
        task.next_deadline_ns = now[0]
        task.fn(now[0])
    assert lock.corrections == 3


@pytest.mark.parametrize(
    "ignored",
    [
        _frame(1.0025, OTHER),  # another id (a command, a status frame)
        _frame(1.0025, error=True),  # an error frame, even with a feedback id
        _frame(0.0),  # a feedback frame without a receive timestamp
    ],
    ids=["other-id", "error-frame", "no-timestamp"],
)
def test_only_timestamped_feedback_frames_are_locked_to(ignored: can.Message) -> None:
    # The feedback frame is 3 ms old at the deadline (0.75 ms earlier); the ignored frame,
    # seen after it, would have said 0.5 ms (no move) or nothing recent at all.
    lock, shift, _ = _one_tick(3_000_000, taps=(ignored,))
    assert lock.last_error_ns == 2_500_000
    assert shift == 750_000


@pytest.mark.parametrize(("age_ns", "error_ns"), [(3_000_000, 2_500_000), (100_000, -400_000)])
def test_phase_error_is_age_minus_lead_to_the_ns_on_an_odd_period(
    age_ns: int, error_ns: int
) -> None:
    # An odd period in ns (1/75 s = 13 333 333 ns): the error is still exactly the frame's
    # age minus the 0.5 ms lead, a whole number of ns, and the shift 0.3 times it.
    period = 13_333_333
    deadline = FRAME_NS + age_ns
    task = PeriodicTask("control", period, lambda _t: None)
    lock = PhaseLock(task, [FEEDBACK], lambda: deadline, wall_now_ns=lambda: deadline)
    lock.tap(_frame(FRAME_S))
    task.next_deadline_ns = deadline
    task.fn(deadline)
    assert lock.last_error_ns == error_ns
    assert type(lock.last_error_ns) is int
    assert deadline - task.next_deadline_ns == int(0.3 * error_ns)


# ------------------------------------------------ the two defects the triage found, fixed
def _task(period_ns: int) -> PeriodicTask:
    return PeriodicTask("control", period_ns, lambda _t: None)


@pytest.mark.parametrize("lead_us", [65, 1, 999, 12345, 99_999])
def test_the_lead_is_rounded_to_the_nanosecond(lead_us: int) -> None:
    # int(65e-6 * 1e9) is 64 999: a whole-microsecond lead must be that many microseconds.
    lock = PhaseLock(_task(P), [FEEDBACK], lambda: 0, lead_s=lead_us * 1e-6, wall_now_ns=lambda: 0)
    assert lock.lead_ns == lead_us * 1000


@pytest.mark.parametrize("age_frac", [0.05, 0.3, 0.45, 0.55, 0.7, 0.95])
def test_a_correction_is_at_most_a_quarter_period_both_ways_on_an_odd_period(
    age_frac: float,
) -> None:
    # P = 13 333 333 ns (75 Hz): a quarter is 3 333 333 ns either way; the floor of -P/4
    # allowed 3 333 334 ns towards later.
    period = 13_333_333
    deadline = FRAME_NS + round(age_frac * period)
    task = _task(period)
    lock = PhaseLock(task, [FEEDBACK], lambda: deadline, gain=1.0, wall_now_ns=lambda: deadline)
    lock.tap(_frame(FRAME_S))
    task.next_deadline_ns = deadline
    task.fn(deadline)
    shift = deadline - task.next_deadline_ns
    assert abs(shift) <= 3_333_333, (age_frac, shift, lock.last_error_ns)


# ------------------------------------------- chain_taps: --sensor-sync with --log (one tap)
def test_chain_taps_skips_absent_taps_and_calls_the_rest_in_order() -> None:
    seen: list[tuple[str, can.Message]] = []

    def a(m: can.Message) -> None:
        seen.append(("a", m))

    def b(m: can.Message) -> None:
        seen.append(("b", m))

    assert chain_taps() is None
    assert chain_taps(None, None) is None
    assert chain_taps(None, a) is a  # one live tap: itself, no wrapper
    assert chain_taps(b, None) is b
    both = chain_taps(a, None, b)
    assert both is not None
    msg = can.Message(arbitration_id=0x101, data=bytes(8), is_extended_id=False)
    both(msg)
    assert seen == [("a", msg), ("b", msg)]
