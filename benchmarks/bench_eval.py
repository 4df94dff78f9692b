"""One seed of afc-eval's Table 1: the wall time of each run, through the pool, the
simulated-to-wall ratio, the cost of recording the bus, and the whole 4 x 5 table
extrapolated from the controllers this build has. Prints figures; asserts nothing.

    python benchmarks/bench_eval.py [--jobs 2]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

from sim_plant.evaluation.controllers import available_controllers
from sim_plant.evaluation.runs import RunSpec, run_one
from sim_plant.evaluation.table1 import run_table1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--jobs", type=int, default=None, help="pool size (default: all cores)")
    args = ap.parse_args()
    ctrls = list(available_controllers())
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, load average {os.getloadavg()[0]:.1f}"
    )
    with tempfile.TemporaryDirectory() as d:
        # Recording on and off, one run each, in this process.
        for rec in (None, str(Path(d) / "r.blf")):
            t0 = time.perf_counter()
            r = run_one(RunSpec(ctrls[0], "flat-left", 0, {}, None, rec))
            wall = time.perf_counter() - t0
            print(
                f"one run, {'recorded' if rec else 'not recorded'}: {wall:.2f} s wall, "
                f"{r['duration_s']:.1f} s simulated, ratio {r['duration_s'] / wall:.1f}"
            )
        t0 = time.perf_counter()
        data, _ = run_table1(Path(d), ctrls, 1, False, jobs=args.jobs, progress=False)
        wall = time.perf_counter() - t0
    t = data["timing"]
    print(
        f"table1, one seed, {len(ctrls)} controller(s) x 5 scenarios: {wall:.1f} s wall "
        f"({t['runs']} runs on {t['workers']} workers, recorded), sim-to-wall "
        f"{t['sim_to_wall']:.1f}"
    )
    print(
        f"the runs' CPU time {t['cpu_s']:.1f} s ({t['cpu_s'] / t['runs']:.2f} s per run); "
        f"wall / (CPU per worker) = {t['wall_to_cpu_per_worker']:.2f} (1.0 on an idle machine)"
    )
    print(data["timing_text"].splitlines()[-1])
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
