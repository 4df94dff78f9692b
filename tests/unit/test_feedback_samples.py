"""Intervals of counter-less drive feedback (ODrive, CiA 402): ``FeedbackSamples``.

A controller tick that was late drains the feedback frames that queued meanwhile all at
once, with the same receive time. Those frames came one feedback period apart, so each must
count as one period, not the first as the whole gap and the rest as one period each: that
made a constant wheel speed look like a halving and a doubling (a spurious acceleration).
"""

from __future__ import annotations

from afc_embedded.drives.base import FeedbackSamples, WheelSample

MS = 1_000_000


def test_on_time_samples_are_one_period_each() -> None:
    fs = FeedbackSamples(0.010)
    for k in range(3):
        fs.add((k, k), 10 * MS * k)
    assert [s.steps for s in fs.take()] == [1, 1, 1]


def test_backlog_of_one_tick_shares_the_gap() -> None:
    fs = FeedbackSamples(0.010)
    fs.add((0, 0), 0)
    assert fs.take() == [WheelSample((0, 0), 1, exact=False)]
    # The tick at 20 ms was late: frames of 10 ms and 20 ms both drained at 20 ms.
    fs.add((10, 10), 20 * MS)
    fs.add((20, 20), 20 * MS)
    assert [s.steps for s in fs.take()] == [1, 1]


def test_lost_frame_before_a_backlog_goes_to_the_first_sample() -> None:
    fs = FeedbackSamples(0.010)
    fs.add((0, 0), 0)
    fs.take()
    # 40 ms later, two samples at once: four periods, one of them for the second sample.
    fs.add((30, 30), 40 * MS)
    fs.add((40, 40), 40 * MS)
    assert [s.steps for s in fs.take()] == [3, 1]


def test_a_single_late_sample_keeps_the_whole_gap() -> None:
    fs = FeedbackSamples(0.010)
    fs.add((0, 0), 0)
    fs.add((30, 30), 30 * MS)
    assert [s.steps for s in fs.take()] == [1, 3]


def test_receive_time_intervals_are_marked_inexact() -> None:
    # Only a sender's sequence number makes an interval exact (this project's E2E counter).
    fs = FeedbackSamples(0.010)
    fs.add((0, 0), 0)
    fs.add((10, 10), 20 * MS)
    fs.add((20, 20), 20 * MS)
    assert [s.exact for s in fs.take()] == [False, False, False]
    assert WheelSample((0, 0)).exact
