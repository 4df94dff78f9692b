"""afc-eval's statistics: the paper's rank rule, the 95 % interval, the curvature probe."""

from __future__ import annotations

import math

import pytest

from sim_plant.evaluation import paper
from sim_plant.evaluation.stats import curvature, mean_ci95, rank, verdict


def test_rank_rule_reproduces_the_papers_printed_ranks() -> None:
    # The paper's own Table 1 is a hand-made table whose ranks are printed: the rule "order
    # of the mean over the five columns" must give them back for all three errors.
    for err, rows in paper.TABLE1.items():
        means = {c: sum(vals) / 5 for c, (vals, _) in rows.items()}
        assert rank(means) == {c: r for c, (_, r) in rows.items()}, err


def test_rank_ties_share_the_better_rank_and_nan_gets_none() -> None:
    got = rank({"a": 0.2, "b": 0.1, "c": 0.2, "d": 0.5, "e": math.nan})
    assert got == {"b": 1, "a": 2, "c": 2, "d": 4, "e": None}


def test_rank_on_a_hand_made_table() -> None:
    # Mean over five columns: p = 0.3, q = 0.26, r = 1.0 (q's worst column is p's best).
    table = {
        "p": [0.1, 0.2, 0.3, 0.4, 0.5],
        "q": [0.9, 0.1, 0.1, 0.1, 0.1],
        "r": [1.0, 1.0, 1.0, 1.0, 1.0],
    }
    assert rank({k: sum(v) / 5 for k, v in table.items()}) == {"q": 1, "p": 2, "r": 3}


def test_ci95_against_a_hand_calculation() -> None:
    # n = 4, mean 2.5, s = sqrt(5/3) = 1.290994, t(0.975, 3) = 3.182446,
    # half-width = 3.182446 * 1.290994 / 2 = 2.054260.
    m, lo, hi = mean_ci95([1.0, 2.0, 3.0, 4.0])
    assert m == pytest.approx(2.5)
    assert lo == pytest.approx(2.5 - 2.054260, abs=1e-5)
    assert hi == pytest.approx(2.5 + 2.054260, abs=1e-5)


def test_ci95_two_values_and_one_value() -> None:
    # n = 2: t(0.975, 1) = 12.706205, s = 0.141421, half = 12.706205 * 0.141421 / 1.414214.
    m, _lo, hi = mean_ci95([1.0, 1.2])
    assert m == pytest.approx(1.1)
    assert hi - m == pytest.approx(1.2706205, abs=1e-5)
    m1, lo1, hi1 = mean_ci95([0.7])
    assert m1 == 0.7 and math.isnan(lo1) and math.isnan(hi1)


def test_curvature_of_convex_linear_and_concave_responses() -> None:
    a = [0.0, 1.0, 2.0, 3.0]
    assert curvature(a, [x * x for x in a]) == pytest.approx([1.0, 1.0])
    assert curvature(a, [2 * x + 1 for x in a]) == pytest.approx([0.0, 0.0])
    assert all(h < 0 for h in curvature(a, [math.sqrt(x) for x in a]))


def test_curvature_rejects_uneven_or_short_grids() -> None:
    with pytest.raises(ValueError, match="evenly spaced"):
        curvature([0.0, 1.0, 3.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="at least 3"):
        curvature([0.0, 1.0], [0.0, 0.0])


def test_verdict() -> None:
    assert verdict(0.1, 0.05, 0.15, scale=1.0) == "fragile"
    assert verdict(-0.1, -0.15, -0.05, scale=1.0) == "antifragile"
    assert verdict(0.1, -0.05, 0.25, scale=1.0) == "robust"  # interval holds zero
    assert verdict(0.005, 0.004, 0.006, scale=1.0) == "robust"  # within 1 % of the error
    assert verdict(0.1, math.nan, math.nan, scale=1.0) == "fragile"  # one seed: the sign
