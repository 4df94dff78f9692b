"""An input port: the newest accepted value, its arrival time on the node's clock, and how
many updates it has had; fresh while younger than its timeout (30 ms for the sensor
streams: a frame 29.999 ms old counts, one 30 ms old does not)."""

from __future__ import annotations

import math

import pytest

from afc_embedded.runtime.ports import Port

MS = 1_000_000


def test_a_new_port_is_empty_and_never_fresh() -> None:
    p = Port(30 * MS)
    assert p.values == {} and p.rx_ns is None and p.updates == 0
    assert not p.fresh(0)
    assert math.isinf(p.age_s(10 * MS))


def test_put_keeps_the_values_the_time_and_counts_each_update() -> None:
    p = Port(30 * MS)
    first = {"YawRate": 0.25}
    p.put(first, 5 * MS)
    assert p.values is first and p.rx_ns == 5 * MS and p.updates == 1
    second = {"YawRate": -0.5}
    p.put(second, 15 * MS)
    assert p.values == {"YawRate": -0.5} and p.rx_ns == 15 * MS and p.updates == 2
    p.put(second, 15 * MS)  # a repeated put still counts
    assert p.updates == 3


def test_fresh_until_the_age_reaches_30_ms() -> None:
    p = Port(30 * MS)
    p.put({"x": 1.0}, 100 * MS)
    assert p.fresh(100 * MS)
    assert p.fresh(130 * MS - 1)
    assert not p.fresh(130 * MS)
    assert not p.fresh(200 * MS)
    assert p.age_s(125 * MS) == pytest.approx(0.025, abs=1e-12)


def test_clear_forgets_the_value_and_the_time_but_not_the_count() -> None:
    p = Port(30 * MS)
    p.put({"x": 1.0}, 0)
    p.clear()
    assert p.values == {} and p.rx_ns is None and not p.fresh(0)
    assert p.updates == 1
