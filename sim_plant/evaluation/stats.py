"""The statistics the evaluation reports: mean and 95 % interval over seeds, the paper's
rank rule, and the Taleb-Douady curvature of an error response."""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence

__all__ = ["curvature", "mean_ci95", "rank", "verdict"]


def mean_ci95(values: Sequence[float]) -> tuple[float, float, float]:
    """(mean, low, high): the mean over seeds and its two-sided 95 % Student-t interval,
    mean +- t(0.975, n-1) * s / sqrt(n) with the sample standard deviation s (n - 1).
    With one value there is no interval: low and high are NaN."""
    n = len(values)
    if n == 0:
        return (math.nan, math.nan, math.nan)
    m = math.fsum(values) / n
    if n == 1:
        return (m, math.nan, math.nan)
    from scipy.stats import t as student_t

    s = math.sqrt(math.fsum((v - m) ** 2 for v in values) / (n - 1))
    half = float(student_t.ppf(0.975, n - 1)) * s / math.sqrt(n)
    return (m, m - half, m + half)


def rank(means: Mapping[str, float]) -> dict[str, int | None]:
    """The paper's rule: rank 1 for the smallest mean (over the five columns), ties share
    the better rank; a NaN mean (a failed run) gets no rank."""
    finite = [v for v in means.values() if math.isfinite(v)]
    return {
        k: (1 + sum(1 for w in finite if w < v)) if math.isfinite(v) else None
        for k, v in means.items()
    }


def curvature(amplitudes: Sequence[float], errors: Sequence[float]) -> list[float]:
    """Taleb-Douady heuristic at each interior point of an evenly spaced amplitude grid:
    H(A, dA) = (E(A + dA) + E(A - dA)) / 2 - E(A). Positive: the harm accelerates with the
    disturbance (fragile); negative: it decelerates (antifragile)."""
    if len(amplitudes) != len(errors):
        raise ValueError("curvature: amplitudes and errors differ in length")
    if len(amplitudes) < 3:
        raise ValueError("curvature: needs at least 3 amplitudes")
    steps = [b - a for a, b in itertools.pairwise(amplitudes)]
    if steps[0] <= 0 or any(abs(s - steps[0]) > 1e-6 * steps[0] for s in steps):
        raise ValueError("curvature: amplitudes must be increasing and evenly spaced")
    return [(errors[i + 1] + errors[i - 1]) / 2.0 - errors[i] for i in range(1, len(errors) - 1)]


def verdict(mean: float, low: float, high: float, scale: float, tol: float = 0.01) -> str:
    """fragile / robust / antifragile from the mean curvature and its 95 % interval.

    Robust when the curvature is within ``tol`` of the error scale (``scale``, the mean
    error), or when the interval contains zero; otherwise its sign decides. With no
    interval (one seed) the sign of the mean decides, beyond the tolerance.
    """
    if not math.isfinite(mean):
        return "unknown"
    if abs(mean) <= tol * abs(scale):
        return "robust"
    if math.isfinite(low) and math.isfinite(high) and low <= 0.0 <= high:
        return "robust"
    return "fragile" if mean > 0 else "antifragile"
