"""``afc-eval cascade``: the paper's Fig. 10, cascaded faults (slip, flat tyre, bump, then
fault-free), the Euclidean position error over time for each controller in one PNG, and
the RMSE per phase.

Each run is recorded; the phases and their RMSE come from the recorded log (its stamps are
the plant's simulated time, on which the scenario's onsets are defined).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sim_plant.evaluation.common import add_pool_options, fmt, out_dir, write_json
from sim_plant.evaluation.controllers import (
    PAPER_CONTROLLERS,
    available_controllers,
    build_config,
    check_controllers,
)
from sim_plant.evaluation.logread import read_run
from sim_plant.evaluation.mpl import pyplot
from sim_plant.evaluation.runs import RunSpec, run_specs, versions
from sim_plant.scenario import Scenario, load_scenario

HELP = "the paper's Fig. 10: position error under cascaded faults, RMSE per phase"
EPILOG = """\
examples:
  afc-eval cascade --out results/              every controller of this build
  afc-eval cascade --out results/ --scenario my-cascade.toml

Writes cascade.png (position error over time, the phases shaded), cascade.md and
cascade.json (RMSE of x_e, y_e, phi_e and position per phase and controller), and the runs'
logs in runs/. The phases are the scenario's fault windows: for the built-in `cascade`,
slip 10-28 s, flat tyre 28-46 s, bump 46-62 s on the left wheel, fault-free before and after.
"""


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "cascade",
        help=HELP,
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--scenario", default="cascade", help="scenario (default: cascade)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument(
        "--controllers",
        nargs="+",
        metavar="NAME",
        help=f"default: all of this build (the paper's: {', '.join(PAPER_CONTROLLERS)})",
    )
    add_pool_options(p)
    p.set_defaults(func=main)


def phases(scenario: Scenario, end_s: float) -> list[tuple[str, float, float]]:
    """(label, start, end) windows: each fault's window, and fault-free between them."""
    windows = sorted(
        (f.onset_s, f.onset_s + f.duration_s if f.duration_s > 0 else end_s, f.type.value)
        for f in scenario.faults
    )
    out: list[tuple[str, float, float]] = []
    t = 0.0
    for start, stop, name in windows:
        if start >= end_s:
            break
        if start > t + 1e-9:
            out.append(("fault-free", t, start))
        out.append((name, max(start, t), min(stop, end_s)))
        t = max(t, min(stop, end_s))
    if t < end_s - 1e-9:
        out.append(("fault-free", t, end_s))
    return [p for p in out if p[2] > p[1]]


def _rmse(a: Any) -> float:
    return float(math.sqrt(np.mean(np.square(a)))) if len(a) else math.nan


def phase_rmse(t: Any, errors: Any, windows: Sequence[tuple[str, float, float]]) -> list[Any]:
    rows = []
    for label, start, stop in windows:
        sel = (t >= start) & (t < stop)
        e = errors[sel]
        rows.append(
            {
                "phase": label,
                "start_s": start,
                "end_s": stop,
                "samples": int(sel.sum()),
                "x_e": _rmse(e[:, 0]) if len(e) else math.nan,
                "y_e": _rmse(e[:, 1]) if len(e) else math.nan,
                "phi_e": _rmse(e[:, 2]) if len(e) else math.nan,
                "position": _rmse(np.hypot(e[:, 0], e[:, 1])) if len(e) else math.nan,
            }
        )
    return rows


def run_cascade(
    out: Path,
    controllers: Sequence[str],
    scenario: str = "cascade",
    seed: int = 0,
    duration_s: float | None = None,
    jobs: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    for c in controllers:
        build_config(c, {}, where="cascade")
    sc = load_scenario(scenario)
    specs = [
        RunSpec(c, scenario, seed, {}, duration_s, str(out / "runs" / f"{c}-cascade-s{seed}.blf"))
        for c in controllers
    ]
    run = run_specs(specs, jobs=jobs, desc="cascade", progress=progress)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(12, 4.5), constrained_layout=True)
    per: dict[str, Any] = {}
    end = 0.0
    for spec, res in zip(specs, run.results, strict=True):
        rec = read_run(str(spec.record))
        t = np.asarray(rec.truth_t_s) - rec.t0()
        e = np.asarray(rec.truth_log.errors) if rec.truth_log.errors else np.zeros((0, 3))
        end = max(end, float(res["duration_s"]))
        ax.plot(t, np.hypot(e[:, 0], e[:, 1]), lw=1.0, label=spec.controller)
        per[spec.controller] = {"t": t, "e": e, "result": res}
    windows = phases(sc, end)
    for i, (label, start, stop) in enumerate(windows):
        if label != "fault-free":
            ax.axvspan(start, stop, color=f"C{i % 10}", alpha=0.08, lw=0)
        ax.text(
            (start + stop) / 2,
            1.0,
            label,
            transform=ax.get_xaxis_transform(),
            ha="center",
            va="bottom",
            fontsize=8,
        )
    ax.set_title(
        f"cascaded faults ({scenario}, seed {seed}): position error vs ground truth",
        fontsize=10,
        pad=14,
    )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("Euclidean position error [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    png = out / "cascade.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    table = {c: phase_rmse(d["t"], d["e"], windows) for c, d in per.items()}
    data = {
        "scenario": scenario,
        "seed": seed,
        "controllers": list(controllers),
        "phases": [list(w) for w in windows],
        "rmse_per_phase": table,
        "rmse_whole_run": {c: d["result"]["rmse"] for c, d in per.items()},
        "timing": run.timing(),
        "versions": versions(),
    }
    write_json(out / "cascade.json", data)
    text = format_cascade(data)
    (out / "cascade.md").write_text(text + "\n")
    data["text"] = text
    data["png"] = str(png)
    return data


def format_cascade(data: dict[str, Any]) -> str:
    lines = [
        "| controller | phase | window [s] | x_e [m] | y_e [m] | phi_e [rad] | position [m] |",
        "|---|---|---|---|---|---|---|",
    ]
    for c, rows in data["rmse_per_phase"].items():
        for r in rows:
            lines.append(
                f"| {c} | {r['phase']} | {r['start_s']:.0f}-{r['end_s']:.0f} | {fmt(r['x_e'])} | "
                f"{fmt(r['y_e'])} | {fmt(r['phi_e'])} | {fmt(r['position'])} |"
            )
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    controllers = check_controllers(args.controllers or list(available_controllers()))
    out = out_dir(args.out)
    data = run_cascade(
        out,
        controllers,
        args.scenario,
        args.seed,
        args.duration,
        args.jobs,
        progress=not args.no_progress,
    )
    print(data["text"])
    t = data["timing"]
    print(f"{t['runs']} runs in {t['wall_s']:.1f} s wall, simulated-to-wall {t['sim_to_wall']:.1f}")
    print(f"wrote {data['png']}, {out / 'cascade.md'}, {out / 'cascade.json'}")
    return 0
