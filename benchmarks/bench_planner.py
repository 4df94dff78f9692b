"""Planner benchmark: build time, sample() time, and the figures of each built-in circuit.

Run: ``.venv/bin/python benchmarks/bench_planner.py`` (from the repository root). Prints, for
each built-in with the antifragile option off and on: length, duration, v_max, |omega|max,
the worst per-segment comfort figure a_w, the curvature figures of merit (max |kappa|, max
|dkappa/ds| over whole segments and in their end zones, max |dkappa/dt|), max |omega'|
and the largest jump of omega' between two table rows (at segment joins).
"""

from __future__ import annotations

import argparse
import os
import platform
import random
import statistics
import time

import numpy as np

from afc_embedded.planning import BUILTIN_NAMES, PlannerParams, Trajectory
from afc_embedded.planning.waypoints import builtin_waypoints


def build_time_s(name: str, params: PlannerParams, repeats: int) -> tuple[float, Trajectory]:
    """Best-of-``repeats`` wall time to plan a built-in (uncached: Trajectory directly)."""
    best = float("inf")
    traj: Trajectory | None = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        traj = Trajectory(builtin_waypoints(name), params, name)
        best = min(best, time.perf_counter() - t0)
    assert traj is not None
    return best, traj


def sample_time_us(traj: Trajectory, calls: int) -> tuple[float, float]:
    """Median and 99th percentile of the per-call time of sample(), in microseconds."""
    rng = random.Random(1)
    times = [rng.uniform(-1.0, traj.duration_s + 1.0) for _ in range(calls)]
    sample = traj.sample
    per_batch: list[float] = []
    batch = 1000
    for k in range(0, calls, batch):
        chunk = times[k : k + batch]
        t0 = time.perf_counter_ns()
        for t in chunk:
            sample(t)
        per_batch.append((time.perf_counter_ns() - t0) / len(chunk) / 1000.0)
    per_batch.sort()
    return statistics.median(per_batch), per_batch[int(0.99 * (len(per_batch) - 1))]


def figures(traj: Trajectory) -> dict[str, float]:
    arr = traj.as_arrays()
    return {
        "length_m": traj.length_m,
        "duration_s": traj.duration_s,
        "v_max_mps": traj.v_max_mps,
        "omega_max_radps": traj.omega_max_radps,
        "a_w_max_mps2": traj.a_w_max_mps2,
        "kappa_max_1pm": float(np.abs(arr.kappa).max()),
        "dkappa_ds_max_1pm2": max(s.dkappa_ds_max_1pm2 for s in traj.segments),
        "end_dkappa_ds_max_1pm2": max(s.end_dkappa_ds_max_1pm2 for s in traj.segments),
        "dkappa_dt_max_1pms": float(np.abs(arr.dkappa).max()),
        "alpha_max_radps2": float(np.abs(arr.alpha).max()),
        "alpha_jump_max_radps2": float(np.abs(np.diff(arr.alpha)).max()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--calls", type=int, default=200_000, help="sample() calls to time")
    ap.add_argument("--repeats", type=int, default=5, help="builds to time (best of)")
    args = ap.parse_args()
    cpu = platform.processor() or platform.machine()
    print(f"machine: {cpu}, {os.cpu_count()} CPUs, Python {platform.python_version()}")
    rows: list[tuple[str, dict[str, float]]] = []
    for name in BUILTIN_NAMES:
        for af in (False, True):
            label = f"{name} antifragile={'on' if af else 'off'}"
            build_s, traj = build_time_s(name, PlannerParams(antifragile=af), args.repeats)
            med, p99 = sample_time_us(traj, args.calls)
            print(
                f"{label:32s} build {build_s * 1e3:7.1f} ms  sample() median {med:5.2f} us "
                f"p99 {p99:5.2f} us  ({len(traj.as_arrays().t)} table rows)"
            )
            rows.append((label, figures(traj)))
    print()
    keys = list(rows[0][1])
    print(f"{'':24s}" + "".join(f"{label:>34s}" for label, _ in rows))
    for k in keys:
        print(f"{k:24s}" + "".join(f"{fig[k]:34.4f}" for _, fig in rows))


if __name__ == "__main__":
    main()
