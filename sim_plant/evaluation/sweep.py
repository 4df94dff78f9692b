"""``afc-eval sweep``: one fault's amplitude x onset x duration, for chosen controllers.

Per cell (controller, amplitude, onset, duration, seed) one closed-loop run; per controller
the Taleb-Douady curvature of its error response to the amplitude,
H(A, dA) = (E(A + dA) + E(A - dA)) / 2 - E(A), with a 95 % interval over seeds, and a
verdict: fragile (H > 0: the harm accelerates), antifragile (H < 0), robust (neither).
Results are appended to results.jsonl as they come, so an interrupted sweep resumes where
it stopped when run again with the same --out.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim_plant.evaluation.common import (
    add_pool_options,
    fmt,
    out_dir,
    positive_int,
    write_json,
)
from sim_plant.evaluation.controllers import (
    PAPER_CONTROLLERS,
    available_controllers,
    build_config,
    check_controllers,
)
from sim_plant.evaluation.mpl import pyplot
from sim_plant.evaluation.runs import ERRORS, RunSpec, dask_client, run_specs, versions
from sim_plant.evaluation.stats import curvature, mean_ci95, verdict
from sim_plant.faults import FaultSpec, FaultType, Wheel

HELP = "sweep a fault's amplitude x onset x duration; curvature and a fragility verdict"
EPILOG = """\
examples:
  afc-eval sweep --out sweep/                      flat left tyre, 5 amplitudes x 3 onsets
  afc-eval sweep --out sweep/ --fault bump --wheel right --amplitudes 0:0.02:5 --seeds 3
  afc-eval sweep --out sweep/ --dask tcp://scheduler:8786     the same on a Dask cluster

Amplitudes: LO:HI:N (N evenly spaced values) or a comma list (evenly spaced, for the
curvature); amplitude 0 is the fault-free run. Onsets and durations are comma lists in
seconds of plant time (duration 0: the fault stays). Writes results.jsonl (one line per
run, appended as it comes: run the same command again to resume), sweep.json, sweep.md and
sweep.png (the metric per amplitude and onset, one panel per controller and duration).
--dask needs the optional extra: pip install 'afc[dask]'.
"""

PHYSICAL = ("flat", "bump", "slip")
METRICS = ("position", *ERRORS)


@dataclass(frozen=True)
class Grid:
    fault: str
    wheel: str
    amplitudes: tuple[float, ...]
    onsets: tuple[float, ...]
    durations: tuple[float, ...]
    controllers: tuple[str, ...]
    seeds: tuple[int, ...]
    duration_s: float | None = None

    def cell(self, c: str, a: float, o: float, d: float, s: int) -> dict[str, Any]:
        return {
            "controller": c,
            "fault": self.fault,
            "wheel": self.wheel,
            "amplitude": a,
            "onset_s": o,
            "fault_duration_s": d,
            "seed": s,
            "run_duration_s": self.duration_s,
        }

    def cells(self) -> list[dict[str, Any]]:
        return [
            self.cell(c, a, o, d, s)
            for c in self.controllers
            for d in self.durations
            for o in self.onsets
            for a in self.amplitudes
            for s in self.seeds
        ]


def cell_key(cell: dict[str, Any]) -> str:
    return json.dumps(cell, sort_keys=True)


def parse_amplitudes(text: str) -> tuple[float, ...]:
    try:
        if ":" in text:
            lo, hi, n = text.split(":")
            count = int(n)
            if count < 1:
                raise ValueError
            vals = np.linspace(float(lo), float(hi), count)
            return tuple(round(float(v), 9) for v in vals)
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected LO:HI:N or a comma list of numbers, got {text!r}"
        ) from None


def parse_list(text: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a comma list of numbers, got {text!r}"
        ) from None
    if any(not math.isfinite(v) or v < 0 for v in vals):
        raise argparse.ArgumentTypeError(f"expected finite numbers >= 0, got {text!r}")
    return vals


def scenario_text(cell: dict[str, Any]) -> str:
    """The TOML of one cell's scenario (checked by the plant's own FaultSpec first)."""
    a = float(cell["amplitude"])
    head = f'description = "afc-eval sweep cell: {cell["fault"]} {cell["wheel"]} amplitude {a}"\n'
    if a == 0.0:
        return head  # amplitude 0: the fault-free chair
    FaultSpec(
        type=FaultType(cell["fault"]),
        wheel=Wheel(cell["wheel"]),
        amplitude=a,
        onset_s=float(cell["onset_s"]),
        duration_s=float(cell["fault_duration_s"]),
    )
    return head + (
        "[[fault]]\n"
        f'type = "{cell["fault"]}"\n'
        f'wheel = "{cell["wheel"]}"\n'
        f"amplitude = {a!r}\n"
        f"onset_s = {float(cell['onset_s'])!r}\n"
        f"duration_s = {float(cell['fault_duration_s'])!r}\n"
    )


def read_done(path: Path) -> dict[str, dict[str, Any]]:
    """The finished cells of results.jsonl by key; a torn last line is ignored."""
    done: dict[str, dict[str, Any]] = {}
    if not path.is_file():
        return done
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
            done[cell_key(row["cell"])] = row
        except (ValueError, KeyError, TypeError):
            continue
    return done


def run_sweep(
    out: Path,
    grid: Grid,
    *,
    jobs: int | None = None,
    client: Any = None,
    progress: bool = True,
    metric: str = "position",
    on_result: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Run the cells not yet in ``out/results.jsonl``, appending each as it comes, then
    summarise every cell of the grid."""
    if len(grid.amplitudes) < 3:
        raise ValueError("sweep: the curvature needs at least 3 amplitudes")
    curvature(grid.amplitudes, [0.0] * len(grid.amplitudes))  # evenly spaced, or an error
    for c in grid.controllers:
        build_config(c, {}, where="sweep")
    scen_dir = out / "scenarios"
    scen_dir.mkdir(parents=True, exist_ok=True)
    results_path = out / "results.jsonl"
    done = read_done(results_path)
    todo, specs = [], []
    for cell in grid.cells():
        if cell_key(cell) in done:
            continue
        name = (
            f"{cell['fault']}-{cell['wheel']}-a{cell['amplitude']:g}-o{cell['onset_s']:g}"
            f"-d{cell['fault_duration_s']:g}.toml"
        )
        path = scen_dir / name
        if not path.is_file():
            path.write_text(scenario_text(cell))
        todo.append(cell)
        specs.append(RunSpec(cell["controller"], str(path), cell["seed"], {}, grid.duration_s))
    if done and todo:
        print(f"sweep: resuming, {len(done)} runs done, {len(todo)} to go")
    with results_path.open("a") as f:
        if results_path.stat().st_size and not results_path.read_bytes().endswith(b"\n"):
            f.write("\n")  # a torn last line (a run killed mid-write) stays on its own line

        def write(i: int, r: dict[str, Any]) -> None:
            row = {
                "cell": todo[i],
                "rmse": r["rmse"],
                "rmse_position_m": r["rmse_position_m"],
                "duration_s": r["duration_s"],
                "wall_time_s": r["wall_time_s"],
            }
            f.write(json.dumps(row, sort_keys=True) + "\n")
            f.flush()
            done[cell_key(todo[i])] = row
            if on_result is not None:
                on_result(row)

        run = (
            run_specs(
                specs, jobs=jobs, client=client, desc="sweep", progress=progress, on_result=write
            )
            if specs
            else None
        )
    summary = summarize(grid, done, metric)
    summary["timing"] = run.timing() if run else None
    summary["versions"] = versions()
    write_json(out / "sweep.json", summary)
    (out / "sweep.md").write_text(format_sweep(summary) + "\n")
    heatmap(out / "sweep.png", grid, done, metric)
    return summary


def metric_of(row: dict[str, Any], metric: str) -> float:
    return float(row["rmse_position_m"] if metric == "position" else row["rmse"][metric])


def summarize(grid: Grid, done: dict[str, dict[str, Any]], metric: str) -> dict[str, Any]:
    """Per controller: the curvature per seed (mean of H over every interior amplitude of
    every onset and duration), its mean and 95 % interval over seeds, and the verdict."""

    def response(c: str, o: float, d: float, s: int) -> list[float]:
        return [
            metric_of(done[cell_key(grid.cell(c, a, o, d, s))], metric) for a in grid.amplitudes
        ]

    per_controller: dict[str, Any] = {}
    for c in grid.controllers:
        errs: list[float] = []
        per_seed: list[float] = []
        for s in grid.seeds:
            hs: list[float] = []
            for d in grid.durations:
                for o in grid.onsets:
                    e = response(c, o, d, s)
                    errs.extend(e)
                    hs.extend(curvature(grid.amplitudes, e))
            per_seed.append(float(np.mean(hs)))
        curves = []
        for d in grid.durations:
            for o in grid.onsets:
                by_seed = [
                    float(np.mean(curvature(grid.amplitudes, response(c, o, d, s))))
                    for s in grid.seeds
                ]
                m, lo, hi = mean_ci95(by_seed)
                curves.append(
                    {
                        "onset_s": o,
                        "fault_duration_s": d,
                        "curvature": m,
                        "ci_low": lo,
                        "ci_high": hi,
                    }
                )
        m, lo, hi = mean_ci95(per_seed)
        scale = float(np.mean(errs))
        per_controller[c] = {
            "curvature": m,
            "ci_low": lo,
            "ci_high": hi,
            "per_seed": per_seed,
            "mean_error": scale,
            "verdict": verdict(m, lo, hi, scale),
            "per_onset_duration": curves,
        }
    cells_out = []
    for cell in grid.cells():
        row = done[cell_key(cell)]
        cells_out.append({**cell, "metric": metric_of(row, metric), "rmse": row["rmse"]})
    return {
        "grid": {
            "fault": grid.fault,
            "wheel": grid.wheel,
            "amplitudes": list(grid.amplitudes),
            "onsets_s": list(grid.onsets),
            "durations_s": list(grid.durations),
            "controllers": list(grid.controllers),
            "seeds": list(grid.seeds),
            "run_duration_s": grid.duration_s,
        },
        "metric": metric,
        "controllers": per_controller,
        "cells": cells_out,
    }


def format_sweep(s: dict[str, Any]) -> str:
    g = s["grid"]
    unit = "rad" if s["metric"] == "phi_e" else "m"
    lines = [
        f"Sweep of {g['fault']} on the {g['wheel']} wheel: amplitudes {g['amplitudes']}, onsets "
        f"{g['onsets_s']} s, durations {g['durations_s']} s (0 = stays), seeds {g['seeds']}; "
        f"metric: RMSE of {s['metric']} [{unit}].",
        "",
        "| controller | mean error | curvature H | 95 % interval | verdict |",
        "|---|---|---|---|---|",
    ]
    for c, r in s["controllers"].items():
        ci = (
            f"[{fmt(r['ci_low'], 5)}, {fmt(r['ci_high'], 5)}]"
            if math.isfinite(r["ci_low"])
            else "one seed: none"
        )
        lines.append(
            f"| {c} | {fmt(r['mean_error'])} | {fmt(r['curvature'], 5)} | {ci} | {r['verdict']} |"
        )
    lines += [
        "",
        "| controller | onset [s] | duration [s] | "
        + " | ".join(f"A={a:g}" for a in g["amplitudes"])
        + " |",
        "|---|---|---|" + "---|" * len(g["amplitudes"]),
    ]
    for c in g["controllers"]:
        for d in g["durations_s"]:
            for o in g["onsets_s"]:
                vals = []
                for a in g["amplitudes"]:
                    v = [
                        x["metric"]
                        for x in s["cells"]
                        if x["controller"] == c
                        and x["amplitude"] == a
                        and x["onset_s"] == o
                        and x["fault_duration_s"] == d
                    ]
                    vals.append(fmt(float(np.mean(v))))
                lines.append(f"| {c} | {o:g} | {d:g} | " + " | ".join(vals) + " |")
    return "\n".join(lines)


def heatmap(path: Path, grid: Grid, done: dict[str, dict[str, Any]], metric: str) -> None:
    plt = pyplot()
    nc, nd = len(grid.controllers), len(grid.durations)
    fig, axes = plt.subplots(
        nd, nc, figsize=(4.5 * nc + 1, 3.2 * nd + 0.6), squeeze=False, constrained_layout=True
    )
    for j, c in enumerate(grid.controllers):
        for i, d in enumerate(grid.durations):
            z = np.zeros((len(grid.onsets), len(grid.amplitudes)))
            for oi, o in enumerate(grid.onsets):
                for ai, a in enumerate(grid.amplitudes):
                    z[oi, ai] = np.mean(
                        [
                            metric_of(
                                done[
                                    cell_key(
                                        {
                                            "controller": c,
                                            "fault": grid.fault,
                                            "wheel": grid.wheel,
                                            "amplitude": a,
                                            "onset_s": o,
                                            "fault_duration_s": d,
                                            "seed": s,
                                            "run_duration_s": grid.duration_s,
                                        }
                                    )
                                ],
                                metric,
                            )
                            for s in grid.seeds
                        ]
                    )
            ax = axes[i][j]
            im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(
                range(len(grid.amplitudes)), [f"{a:g}" for a in grid.amplitudes], fontsize=7
            )
            ax.set_yticks(range(len(grid.onsets)), [f"{o:g}" for o in grid.onsets], fontsize=7)
            for oi in range(len(grid.onsets)):
                for ai in range(len(grid.amplitudes)):
                    ax.text(
                        ai, oi, f"{z[oi, ai]:.3f}", ha="center", va="center", fontsize=6, color="w"
                    )
            ax.set_xlabel(f"{grid.fault} amplitude")
            ax.set_ylabel("onset [s]")
            ax.set_title(f"{c}, duration {d:g} s" + (" (stays)" if d == 0 else ""), fontsize=9)
            fig.colorbar(im, ax=ax, label=f"RMSE {metric}")
    fig.savefig(path, dpi=100)
    plt.close(fig)


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "sweep",
        help=HELP,
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (resumable)")
    p.add_argument("--fault", choices=PHYSICAL, default="flat", help="fault type (default flat)")
    p.add_argument("--wheel", choices=("left", "right"), default="left", help="default left")
    p.add_argument(
        "--amplitudes",
        type=parse_amplitudes,
        default=parse_amplitudes("0:0.04:5"),
        metavar="LO:HI:N",
        help="fault amplitudes (default 0:0.04:5)",
    )
    p.add_argument(
        "--onsets",
        type=parse_list,
        default=(10.0, 20.0, 30.0),
        metavar="S,S,...",
        help="fault onsets in s (default 10,20,30)",
    )
    p.add_argument(
        "--durations",
        type=parse_list,
        default=(0.0,),
        metavar="S,S,...",
        help="fault durations in s, 0 = stays (default 0)",
    )
    p.add_argument(
        "--controllers",
        nargs="+",
        metavar="NAME",
        help=f"default: all of this build (the paper's: {', '.join(PAPER_CONTROLLERS)})",
    )
    p.add_argument("--seeds", type=positive_int, default=1, metavar="N", help="seeds 0..N-1")
    p.add_argument(
        "--metric",
        choices=METRICS,
        default="position",
        help="error whose curvature is judged (default: position RMSE)",
    )
    p.add_argument(
        "--dask",
        metavar="ADDRESS",
        help="run on the Dask scheduler at ADDRESS instead of the local pool",
    )
    add_pool_options(p)
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    controllers = check_controllers(args.controllers or list(available_controllers()))
    out = out_dir(args.out)
    grid = Grid(
        args.fault,
        args.wheel,
        tuple(args.amplitudes),
        tuple(args.onsets),
        tuple(args.durations),
        controllers,
        tuple(range(args.seeds)),
        args.duration,
    )
    client = dask_client(args.dask) if args.dask else None
    try:
        s = run_sweep(
            out,
            grid,
            jobs=args.jobs,
            client=client,
            progress=not args.no_progress,
            metric=args.metric,
        )
    finally:
        if client is not None:
            client.close()
    print(format_sweep(s))
    t = s["timing"]
    if t:
        print(
            f"{t['runs']} runs on {t['workers']} worker(s) in {t['wall_s']:.1f} s wall, "
            f"simulated-to-wall {t['sim_to_wall']:.1f}"
        )
    print(
        f"wrote {out / 'results.jsonl'}, {out / 'sweep.md'}, {out / 'sweep.json'}, "
        f"{out / 'sweep.png'}"
    )
    return 0


__all__ = ["Grid", "cell_key", "read_done", "run_sweep", "summarize"]
