"""The diagnosis bank's figures over the built-in scenarios: ``scripts/diagnosis-report``.

For every built-in scenario (or those given) and every seed: one closed-loop run of the
ANTIFRAGILE controller with fault compensation on, and, for the RMSE table, one more with
it off (the paper's Table 1 conditions). Prints, as Markdown:

1. the confusion matrix: each scenario's final decision, counted over the seeds;
2. detection delay (onset to the stable correct decision): median and worst per scenario,
   and the number of runs without a correct decision;
3. false decisions (decisions for a fault that is not there), summed over the seeds;
4. position RMSE against ground truth with and without compensation (seed 1), and the
   fault-free seeds' RMSE with compensation (median, worst).

Runs go to a process pool (``--jobs``); a progress bar shows them. ``--json`` keeps every run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path
from typing import Any

from tqdm import tqdm

from afc_embedded.config import ControllerConfig
from afc_embedded.estimation.hypotheses import FILTERED, Hypothesis
from sim_plant.scenario import builtin_names

LABELS = [h.value for h in FILTERED] + [Hypothesis.UNAVAILABLE.value]


def run_one(scenario: str, seed: int, compensation: bool) -> dict[str, Any]:
    """One closed-loop run; the report's figures that the tables need."""
    import logging

    logging.disable(logging.WARNING)
    from sim_plant.harness import ClosedLoop, LoopOptions

    cfg = replace(ControllerConfig(), fault_compensation=compensation)
    loop = ClosedLoop(LoopOptions(controller=cfg, scenario=scenario, seed=seed))
    try:
        r = loop.run().report
    finally:
        loop.close()
    return {
        "scenario": scenario,
        "seed": seed,
        "compensation": compensation,
        "rmse_position_m": r["rmse_position_m"],
        "final_state": r["final_state"],
        "stop_reason": r["stop_reason"],
        "diagnosis": r["diagnosis"],
    }


def _fmt(x: float | None, unit: str = "") -> str:
    return "-" if x is None else f"{x:.2f}{unit}"


def tables(runs: list[dict[str, Any]], scenarios: list[str], rmse_seed: int) -> str:
    out: list[str] = []
    comp = [r for r in runs if r["compensation"]]
    out.append("### Confusion matrix (final decision, compensation on)\n")
    out.append("| scenario | " + " | ".join(LABELS) + " |")
    out.append("|---|" + "---|" * len(LABELS))
    for s in scenarios:
        c = Counter(r["diagnosis"]["hypothesis"] for r in comp if r["scenario"] == s)
        out.append(f"| {s} | " + " | ".join(str(c.get(lab, 0) or ".") for lab in LABELS) + " |")
    out.append("\n### Detection delay and false decisions (compensation on)\n")
    out.append("| scenario | runs | delay median | delay worst | no correct decision | "
               "false decisions |")  # fmt: skip
    out.append("|---|---|---|---|---|---|")
    for s in scenarios:
        rs = [r for r in comp if r["scenario"] == s]
        if not rs:
            continue
        expects_tyre = any(e not in ("gyro-bias",) for e in rs[0]["diagnosis"]["expected"])
        delays = [r["diagnosis"]["delay_s"] for r in rs if r["diagnosis"]["delay_s"] is not None]
        missing = len(rs) - len(delays) if expects_tyre else 0
        false = sum(int(r["diagnosis"]["false_decisions"]) for r in rs)
        med = statistics.median(delays) if delays else None
        worst = max(delays) if delays else None
        out.append(
            f"| {s} | {len(rs)} | {_fmt(med, ' s')} | {_fmt(worst, ' s')} | "
            f"{missing if expects_tyre else '-'} | {false} |"
        )
    out.append(f"\n### Position RMSE against ground truth (seed {rmse_seed})\n")
    out.append("| scenario | compensation on | compensation off (Table 1 conditions) |")
    out.append("|---|---|---|")
    for s in scenarios:
        on = [
            r for r in runs if r["scenario"] == s and r["seed"] == rmse_seed and r["compensation"]
        ]
        off = [
            r
            for r in runs
            if r["scenario"] == s and r["seed"] == rmse_seed and not r["compensation"]
        ]
        a = f"{on[0]['rmse_position_m']:.4f} m" if on else "-"
        b = f"{off[0]['rmse_position_m']:.4f} m" if off else "-"
        stop = on[0]["stop_reason"] if on else ""
        note = "" if stop in ("TRAJECTORY_DONE", "") else f" (stopped: {stop})"
        out.append(f"| {s} | {a}{note} | {b} |")
    ff = [r["rmse_position_m"] for r in comp if r["scenario"] == "fault-free"]
    if ff:
        out.append(
            f"\nfault-free over {len(ff)} seeds, compensation on: RMSE median "
            f"{statistics.median(ff):.4f} m, worst {max(ff):.4f} m"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="diagnosis-report",
        description="Confusion matrix, detection delays, false decisions and RMSE with and "
        "without fault compensation, over the built-in scenarios and several seeds.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  scripts/diagnosis-report --seeds 10 --jobs 2 --json diag.json\n"
        "  scripts/diagnosis-report --scenario flat-left --scenario bump-right --seeds 3",
    )
    ap.add_argument("--seeds", type=int, default=10, help="seeds 1..N per scenario (10)")
    ap.add_argument("--scenario", action="append", help="only this built-in (repeatable)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (2)")
    ap.add_argument("--json", metavar="PATH", help="write every run's figures as JSON")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    names = builtin_names()
    scenarios = args.scenario or names
    bad = [s for s in scenarios if s not in names]
    if bad or args.seeds < 1 or args.jobs < 1:
        print(
            f"diagnosis-report: unknown scenario(s) {bad} (built-ins: {', '.join(names)})"
            if bad
            else "diagnosis-report: --seeds and --jobs must be >= 1",
            file=sys.stderr,
        )
        return 2
    rmse_seed = 1
    jobs = [(s, k, True) for s in scenarios for k in range(1, args.seeds + 1)]
    jobs += [(s, rmse_seed, False) for s in scenarios]
    runs: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futs = [pool.submit(run_one, *j) for j in jobs]
        for f in tqdm(
            as_completed(futs),
            total=len(futs),
            unit="run",
            desc="diagnosis-report",
            disable=args.no_progress,
            file=sys.stderr,
        ):
            runs.append(f.result())
    runs.sort(key=lambda r: (r["scenario"], r["seed"], not r["compensation"]))
    print(tables(runs, scenarios, rmse_seed))
    if args.json:
        Path(args.json).write_text(json.dumps(runs, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
