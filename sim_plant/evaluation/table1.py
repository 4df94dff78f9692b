"""``afc-eval table1``: the paper's Table 1 through the whole node code, beside the paper's.

Every cell is one :class:`~sim_plant.harness.ClosedLoop` run (codec, E2E, scheduler,
controller, plant on the virtual bus, lock-step), scored against the plant's ground truth.
The rank follows the paper's rule: the order of the mean RMSE over the five columns.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sim_plant.evaluation import paper
from sim_plant.evaluation.common import add_pool_options, fmt, out_dir, positive_int, write_json
from sim_plant.evaluation.controllers import (
    PAPER_CONTROLLERS,
    UnavailableError,
    available_controllers,
    build_config,
    check_controllers,
)
from sim_plant.evaluation.runs import ERRORS, PoolRun, RunSpec, run_specs, versions
from sim_plant.evaluation.stats import mean_ci95, rank

HELP = "the paper's Table 1: controllers x 5 scenarios, RMSE of x_e, y_e, phi_e, ranked"
EPILOG = """\
examples:
  afc-eval table1 --out results/              one seed, every controller of this build
  afc-eval table1 --out results/ --seeds 5    mean and 95 % interval over seeds 0..4
  afc-eval table1 --out results/ --compensation   and the same table with fault
                                              compensation on, beside the paper's conditions
  afc-eval plot results/runs/antifragile-flat-left-s0.blf    re-plot one recorded run

Writes table1.md, table1.csv (one row per conditions, controller, scenario and error;
columns conditions,controller,scenario,error,rmse,ci_low,ci_high,n_seeds,paper_rmse),
table1.json, and each run's whole bus as runs/<controller>-<scenario>-s<seed>.blf with a
JSON sidecar. The paper's conditions are "paper" (no compensation). The rank is the
paper's rule: the order of the mean RMSE over the five columns (1 = best); it compares the
controllers of this build only, so with fewer than four it is not the paper's rank.
"""

#: The override that turns fault compensation on (the diagnosis issue's config switch).
COMPENSATION = {"fault_compensation": True}
CONDITIONS = {"paper": {}, "compensation": COMPENSATION}


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "table1",
        help=HELP,
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument(
        "--seeds", type=positive_int, default=1, metavar="N", help="seeds 0..N-1 (default 1)"
    )
    p.add_argument(
        "--compensation",
        action="store_true",
        help="add the same table with fault compensation on (fault_compensation = true)",
    )
    p.add_argument(
        "--controllers",
        nargs="+",
        metavar="NAME",
        help=f"controllers to run (default: all of this build; the paper's: "
        f"{', '.join(PAPER_CONTROLLERS)})",
    )
    p.add_argument("--no-record", action="store_true", help="do not record the runs' bus logs")
    add_pool_options(p)
    p.set_defaults(func=main)


def conditions_for(compensation: bool) -> list[str]:
    return ["paper", "compensation"] if compensation else ["paper"]


def build_specs(
    controllers: Sequence[str],
    seeds: Sequence[int],
    conditions: Sequence[str],
    duration_s: float | None = None,
    record_dir: Path | None = None,
) -> list[RunSpec]:
    specs = []
    for cond in conditions:
        for c in controllers:
            # Fail here, once, with one line, before any run: a law or switch not in the build.
            try:
                build_config(c, CONDITIONS[cond], where=f"table1 {cond}")
            except UnavailableError as e:
                if cond != "compensation" or "not a configuration key" not in str(e):
                    raise
                raise UnavailableError(
                    "fault compensation (--compensation) is not available in this build: "
                    "the configuration has no 'fault_compensation' key"
                ) from None
            for sc in paper.SCENARIOS:
                for seed in seeds:
                    rec = None
                    if record_dir is not None:
                        suffix = "" if cond == "paper" else f"-{cond}"
                        rec = str(record_dir / f"{c}-{sc}{suffix}-s{seed}.blf")
                    specs.append(RunSpec(c, sc, seed, CONDITIONS[cond], duration_s, rec, tag=cond))
    return specs


def summarize(
    results: Sequence[dict[str, Any]], controllers: Sequence[str], conditions: Sequence[str]
) -> dict[str, Any]:
    """Cells (mean and 95 % interval over seeds) and ranks, as plain JSON-able data."""
    rows: list[dict[str, Any]] = []
    ranks: list[dict[str, Any]] = []
    for cond in conditions:
        for err in ERRORS:
            means: dict[str, float] = {}
            for c in controllers:
                col_means = []
                for sc in paper.SCENARIOS:
                    vals = [
                        r["rmse"][err]
                        for r in results
                        if r["tag"] == cond and r["controller"] == c and r["scenario"] == sc
                    ]
                    m, lo, hi = mean_ci95(vals)
                    col_means.append(m)
                    rows.append(
                        {
                            "conditions": cond,
                            "controller": c,
                            "scenario": sc,
                            "error": err,
                            "rmse": m,
                            "ci_low": lo,
                            "ci_high": hi,
                            "n_seeds": len(vals),
                            "values": vals,
                            "paper_rmse": paper.paper_rmse(err, c, sc),
                        }
                    )
                means[c] = sum(col_means) / len(col_means) if col_means else math.nan
            for c, rk in rank(means).items():
                ranks.append(
                    {
                        "conditions": cond,
                        "controller": c,
                        "error": err,
                        "mean_over_scenarios": means[c],
                        "rank": rk,
                        "paper_rank": paper.paper_rank(err, c),
                    }
                )
    return {"rows": rows, "ranks": ranks}


def _cell(row: dict[str, Any]) -> str:
    s = fmt(row["rmse"])
    if row["n_seeds"] > 1 and math.isfinite(row["ci_high"]):
        s += f" ±{(row['ci_high'] - row['ci_low']) / 2:.4f}"
    return s


def format_tables(summary: dict[str, Any], controllers: Sequence[str]) -> str:
    """Markdown tables: this project's row and the paper's row for each controller."""
    unit = {"x_e": "m", "y_e": "m", "phi_e": "rad"}
    out: list[str] = []
    conds = sorted({r["conditions"] for r in summary["rows"]}, key=["paper", "compensation"].index)
    shown = [c for c in PAPER_CONTROLLERS if c in controllers] + [
        c for c in controllers if c not in PAPER_CONTROLLERS
    ]
    missing = [c for c in PAPER_CONTROLLERS if c not in controllers]
    for cond in conds or ["paper"]:
        title = "paper's conditions (no compensation)" if cond == "paper" else "compensation on"
        for err in ERRORS:
            out.append(f"RMSE of {err} [{unit[err]}], {title}:")
            out.append("")
            head = ["controller", *paper.SCENARIOS, "mean", "rank", "paper rank"]
            out.append("| " + " | ".join(head) + " |")
            out.append("|" + "---|" * len(head))
            for c in shown:
                cells = {
                    r["scenario"]: r
                    for r in summary["rows"]
                    if r["conditions"] == cond and r["controller"] == c and r["error"] == err
                }
                rk = next(
                    r
                    for r in summary["ranks"]
                    if r["conditions"] == cond and r["controller"] == c and r["error"] == err
                )
                vals = [_cell(cells[s]) for s in paper.SCENARIOS]
                out.append(
                    f"| {c} (this project) | "
                    + " | ".join(vals)
                    + f" | {fmt(rk['mean_over_scenarios'])} | {rk['rank'] or '-'} | |"
                )
                out.append(_paper_row(err, c))
            for c in missing:
                out.append(
                    f"| {c} (this project) | "
                    + " | ".join(["not in this build"] + [""] * 4)
                    + " | | | |"
                )
                out.append(_paper_row(err, c))
            out.append("")
    return "\n".join(out)


def _paper_row(err: str, c: str) -> str:
    row = paper.TABLE1[err].get(c)
    if row is None:
        return f"| {c} (paper) | " + " | ".join(["-"] * 5) + " | | | - |"
    vals, rk = row
    return (
        f"| {c} (paper) | "
        + " | ".join(fmt(v) for v in vals)
        + f" | {fmt(sum(vals) / len(vals))} | | {rk} |"
    )


def format_timing(run: PoolRun, n_controllers: int) -> str:
    t = run.timing()
    per_run = t["run_wall_mean_s"]
    through = t["wall_s"] / max(1, t["runs"])  # wall per run through the whole pool
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
    lines = [
        f"{t['runs']} runs on {t['workers']} worker(s) in {t['wall_s']:.1f} s wall: "
        f"{t['simulated_s']:.0f} s simulated, simulated-to-wall ratio {t['sim_to_wall']:.1f} "
        f"(load average {load:.1f} on {os.cpu_count()} cores at the end)",
        f"one run takes {per_run:.2f} s wall on average (max {t['run_wall_max_s']:.2f} s); "
        f"the runs took {t['cpu_s']:.1f} s CPU, so the wall time is "
        f"{t['wall_to_cpu_per_worker']:.2f} x the CPU time per worker (1.0 on an idle machine)",
    ]
    if n_controllers < 4:
        lines.append(
            f"extrapolated one seed of the whole 4 x 5 table: 20 runs x {through:.2f} s wall "
            f"per run through the pool = {20 * through:.0f} s (if the other laws cost what "
            "this one does)"
        )
    return "\n".join(lines)


def write_outputs(out: Path, summary: dict[str, Any], meta: dict[str, Any], text: str) -> None:
    (out / "table1.md").write_text(
        "# Table 1, regenerated\n\n"
        f"Command: `{meta['command']}`\n\n"
        f"Seeds: {meta['seeds']}. {meta['timing_text']}\n\n" + text + "\n"
    )
    cols = [
        "conditions",
        "controller",
        "scenario",
        "error",
        "rmse",
        "ci_low",
        "ci_high",
        "n_seeds",
        "paper_rmse",
    ]
    with (out / "table1.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in summary["rows"]:
            w.writerow({k: ("" if r[k] is None else r[k]) for k in cols})
    write_json(out / "table1.json", {**meta, **summary})


def run_table1(
    out: Path,
    controllers: Sequence[str],
    seeds: int,
    compensation: bool,
    duration_s: float | None = None,
    record: bool = True,
    jobs: int | None = None,
    progress: bool = True,
    command: str = "afc-eval table1",
) -> tuple[dict[str, Any], str]:
    """Run the table and write its files; return the summary and the printed text."""
    conds = conditions_for(compensation)
    seed_list = list(range(seeds))
    specs = build_specs(controllers, seed_list, conds, duration_s, out / "runs" if record else None)
    run = run_specs(specs, jobs=jobs, desc="table1", progress=progress)
    summary = summarize(run.results, controllers, conds)
    text = format_tables(summary, controllers)
    timing_text = format_timing(run, len(controllers))
    meta = {
        "command": command,
        "controllers": list(controllers),
        "scenarios": list(paper.SCENARIOS),
        "seeds": seed_list,
        "conditions": conds,
        "duration_s": duration_s,
        "timing": run.timing(),
        "timing_text": timing_text,
        "versions": versions(),
        "runs": run.results,
    }
    write_outputs(out, summary, meta, text)
    return {**meta, **summary}, text + "\n" + timing_text


def main(args: argparse.Namespace) -> int:
    controllers = check_controllers(args.controllers or list(available_controllers()))
    out = out_dir(args.out)
    _, text = run_table1(
        out,
        controllers,
        args.seeds,
        args.compensation,
        args.duration,
        record=not args.no_record,
        jobs=args.jobs,
        progress=not args.no_progress,
        command="afc-eval " + " ".join(args.argv),
    )
    print(text)
    print(f"wrote {out / 'table1.md'}, {out / 'table1.csv'}, {out / 'table1.json'}")
    return 0
