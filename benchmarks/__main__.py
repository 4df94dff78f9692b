"""All benchmarks behind one command: ``python -m benchmarks [--quick] [--json PATH]``.

Figures, not assertions: each section prints its figures and returns them; the budgets are
printed next to them with "ok" or "MISSED". Sections plug in through ``SECTIONS``: a
module listed there exposes ``run(quick: bool) -> dict`` (and may print as it goes).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

# Section modules, each with ``run(quick: bool) -> dict``. Add new sections here.
SECTIONS: list[str] = [
    "benchmarks.bench_controllers",
    "benchmarks.bench_diagnosis",
    "benchmarks.bench_realtime",
    "benchmarks.bench_tick_work",
]


def machine() -> dict[str, Any]:
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "system": platform.system(),
        "release": platform.release(),
        "machine": platform.machine(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "load_average": list(load),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks",
        description="Run every benchmark section and print its figures (median, p99) and "
        "budgets, plus the machine it ran on.",
    )
    p.add_argument("--quick", action="store_true", help="fewer samples (a smoke run)")
    p.add_argument("--json", metavar="PATH", help="also write every figure as JSON to PATH")
    p.add_argument(
        "--only",
        metavar="NAME",
        action="append",
        help="run only this section (module name without 'benchmarks.'); repeatable",
    )
    args = p.parse_args(argv)
    m = machine()
    print(
        f"machine: {m['processor']} x{m['cpu_count']}, {m['system']} {m['release']}, "
        f"{m['implementation']} {m['python']}, load average {m['load_average'][0]:.2f}"
    )
    out: dict[str, Any] = {"machine": m, "quick": args.quick, "sections": {}}
    for name in SECTIONS:
        short = name.rsplit(".", 1)[-1]
        if args.only and short not in args.only:
            continue
        print(f"\n== {short}")
        t0 = time.perf_counter()
        out["sections"][short] = importlib.import_module(name).run(args.quick)
        print(f"({short}: {time.perf_counter() - t0:.1f} s)")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2, sort_keys=True) + "\n")
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
