"""The closed loop in lock-step: how much faster than real time, and what each node's tick
costs. Prints figures; asserts nothing (timing belongs here, not in unit tests).

    python benchmarks/bench_loop.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

from sim_plant.harness import ClosedLoop, LoopOptions


def one_run() -> dict[str, float]:
    loop = ClosedLoop(LoopOptions())
    t0 = time.perf_counter()
    result = loop.run()
    wall = time.perf_counter() - t0
    out = {
        "sim_s": result.report["duration_s"],
        "wall_s": wall,
        "speedup": result.report["duration_s"] / wall,
        "rmse_position_m": result.report["rmse_position_m"],
    }
    nodes = {
        "plant": loop.plant.scheduler,
        "controller": loop.controller.scheduler,
        "supervisor": loop.supervisor.scheduler,
        "scorer": loop.scorer.scheduler,
    }
    for name, sched in nodes.items():
        t = sched.tasks[0]
        out[f"{name}_tick_mean_us"] = t.stats.exec_mean_s * 1e6
        out[f"{name}_tick_max_us"] = t.stats.exec_max_ns / 1e3
    loop.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    runs = [one_run() for _ in range(args.repeat)]
    machine = platform.processor() or platform.machine()
    print(f"machine: {machine}, Python {platform.python_version()}, {args.repeat} runs of the "
          "fault-free ARTEMIC circuit")  # fmt: skip
    for key in runs[0]:
        vals = [r[key] for r in runs]
        print(f"  {key:28s} median {statistics.median(vals):10.3f}   min {min(vals):10.3f}   "
              f"max {max(vals):10.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
