"""Cost of the fault-diagnosis bank per control tick (budget: 100 us median on this machine).

Run: ``.venv/bin/python -m benchmarks.bench_diagnosis`` (``--quick`` for a short run). The
bank is fed a synthetic drive (a chair weaving at about 0.5 m/s, encoder counts and a noisy
gyro at 100 Hz, a flat left tyre from half-way) one tick at a time, exactly as the controller
node calls it, and each ``step`` is timed with ``perf_counter_ns``. It prints the median,
mean, 99th percentile and maximum per tick, and the cost of the ticks that run the filter
update (one in ``rows_per_update``), whose mean is what the bank costs the loop on average.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import random
import statistics
import time
from typing import Any

from afc_embedded.estimation.diagnosis import BankParams, DiagnosisBank

__all__ = ["run"]


def _drive(n: int, seed: int = 1) -> list[tuple[tuple[int, int], float]]:
    """Encoder counts and gyro rates of a weaving drive, flat left tyre from n/2."""
    rng = random.Random(seed)
    p = BankParams()
    dt = p.control_period_s
    cpr = p.counts_per_rev
    th_l = th_r = 0.0
    out = []
    for k in range(n):
        t = k * dt
        v = 0.5 + 0.1 * math.sin(0.3 * t)
        w = 0.6 * math.sin(0.5 * t)
        r_l = p.wheel_radius_m - (
            0.04 * (1 - math.exp(-(t - n * dt / 2) / 5.0)) if k > n // 2 else 0
        )
        r_r = p.wheel_radius_m
        om_l = (v - p.half_track_m * w) / r_l
        om_r = (v + p.half_track_m * w) / r_r
        th_l += om_l * dt
        th_r += om_r * dt
        yaw = (r_r * om_r - r_l * om_l) / (2 * p.half_track_m) + rng.gauss(0.0, 0.002)
        counts = (math.floor(th_l * cpr / (2 * math.pi)), math.floor(th_r * cpr / (2 * math.pi)))
        out.append(((counts[0] % (1 << 24), counts[1] % (1 << 24)), yaw))
    return out


def run(quick: bool = False) -> dict[str, Any]:
    """Time the bank tick by tick; figures in microseconds."""
    n = 3000 if quick else 20000
    data = _drive(n)
    bank = DiagnosisBank()
    every = bank.p.rows_per_update
    ticks: list[float] = []
    for counts, yaw in data[:200]:  # warm-up (numpy, filterpy first calls)
        bank.step(counts, yaw)
    bank = DiagnosisBank()
    for counts, yaw in data:
        t0 = time.perf_counter_ns()
        bank.step(counts, yaw)
        ticks.append((time.perf_counter_ns() - t0) / 1e3)
    med = statistics.median(ticks)
    updates = [c for c in ticks if c > 3.0 * med] or ticks
    ticks_sorted = sorted(ticks)
    out: dict[str, Any] = {
        "ticks": n,
        "rows_per_update": every,
        "tick_median_us": statistics.median(ticks),
        "tick_mean_us": statistics.fmean(ticks),
        "tick_p99_us": ticks_sorted[int(0.99 * (n - 1))],
        "tick_max_us": ticks_sorted[-1],
        "update_ticks": len(updates),
        "update_median_us": statistics.median(updates),
        # One cycle of ``rows_per_update`` ticks at the medians, per tick: the CPU the bank
        # takes on average when the machine does not stall (the mean includes stalls).
        "cycle_median_per_tick_us": (
            (every - 1) * statistics.median(ticks) + statistics.median(updates)
        )
        / every,
        "final_hypothesis": bank.output.hypothesis.value,
        "budget_median_us": 100.0,
        "python": platform.python_version(),
        "load_average_1min": os.getloadavg()[0],
    }
    report(out)
    return out


def report(r: dict[str, Any]) -> None:
    print(
        f"diagnosis bank, python {r['python']}, {r['ticks']} ticks, one update per "
        f"{r['rows_per_update']} ticks"
    )
    print(
        f"  per tick:   median {r['tick_median_us']:7.1f} us   mean {r['tick_mean_us']:7.1f} us   "
        f"p99 {r['tick_p99_us']:7.1f} us   max {r['tick_max_us']:7.1f} us"
    )
    print(f"  per update: median {r['update_median_us']:7.1f} us over {r['update_ticks']} updates")
    print(
        f"  per tick over one {r['rows_per_update']}-tick cycle at the medians: "
        f"{r['cycle_median_per_tick_us']:7.1f} us"
    )
    ok = "within" if r["tick_median_us"] <= r["budget_median_us"] else "OVER"
    print(
        f"  budget: {r['budget_median_us']:.0f} us median per tick: {ok}; "
        f"final hypothesis {r['final_hypothesis']}"
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--quick", action="store_true", help="3000 ticks instead of 20000")
    run(ap.parse_args(argv).quick)


if __name__ == "__main__":
    main()
