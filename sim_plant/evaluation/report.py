"""``afc-eval report``: regenerate docs/results.md (and its plots) with one command.

It runs table1, one recorded run re-plotted from its log, cascade, ablation and a sweep,
and writes the page: the tables, the plots, where this project agrees with the paper and
where it does not, and why. Nothing is tuned to the paper's digits.
"""

from __future__ import annotations

import argparse
import math
import shutil
from typing import Any

from sim_plant.evaluation import paper
from sim_plant.evaluation.ablation import ABLATIONS, run_ablation, switch_names, write_doc
from sim_plant.evaluation.cascade import run_cascade
from sim_plant.evaluation.common import fmt, out_dir, positive_int
from sim_plant.evaluation.controllers import (
    PAPER_CONTROLLERS,
    UnavailableError,
    available_controllers,
)
from sim_plant.evaluation.logread import read_run
from sim_plant.evaluation.plot import plot_recorded
from sim_plant.evaluation.runs import ERRORS, dask_client
from sim_plant.evaluation.sweep import Grid, format_sweep, parse_amplitudes, run_sweep
from sim_plant.evaluation.table1 import run_table1

HELP = "regenerate docs/results.md: every table and plot, compared with the paper"
EPILOG = """\
examples:
  afc-eval report --out docs/            writes docs/results.md and docs/results/*.png,
                                         and the ablation block of
                                         docs/controllers/antifragile.md
  afc-eval report --out /tmp/r --seeds 3 --work /tmp/r-work

The raw outputs (logs, JSON, results.jsonl) go to --work (default: afc-eval-work/ in the
current directory, not part of the docs); the sweep there resumes if interrupted.
"""

SWEEP_AMPLITUDES = "0:0.04:5"
SWEEP_ONSETS = (10.0, 20.0, 30.0)


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "report",
        help=HELP,
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, metavar="DIR", help="docs directory (results.md)")
    p.add_argument("--work", default="afc-eval-work", metavar="DIR", help="raw outputs")
    p.add_argument(
        "--seeds",
        type=positive_int,
        default=1,
        metavar="N",
        help="table1 seeds (default 1, as docs/results.md; N adds the mean and the 95 %% "
        "interval over seeds 0..N-1)",
    )
    p.add_argument("-j", "--jobs", type=positive_int, help="local pool size (default: all)")
    p.add_argument("--dask", metavar="ADDRESS", help="run the sweep on this Dask scheduler")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=main)


def compare(t1: dict[str, Any]) -> list[str]:
    """Where this project's Table 1 agrees with the paper's and where not, from the numbers."""
    rows = [r for r in t1["rows"] if r["conditions"] == "paper"]
    ranks = [r for r in t1["ranks"] if r["conditions"] == "paper"]
    ctrls = t1["controllers"]
    out: list[str] = []

    def cell(c: str, sc: str, err: str) -> float:
        return float(
            next(
                r["rmse"]
                for r in rows
                if r["controller"] == c and r["scenario"] == sc and r["error"] == err
            )
        )

    for c in ctrls:
        if c not in PAPER_CONTROLLERS:
            continue
        ff = {e: cell(c, "fault-free", e) for e in ERRORS}
        pp = {e: paper.paper_rmse(e, c, "fault-free") or math.nan for e in ERRORS}
        out.append(
            f"- **{c}, fault-free**: x_e {fmt(ff['x_e'])} m, y_e {fmt(ff['y_e'])} m, phi_e "
            f"{fmt(ff['phi_e'])} rad here; the paper prints {fmt(pp['x_e'])} m, "
            f"{fmt(pp['y_e'])} m, {fmt(pp['phi_e'])} rad. "
            + (
                "Same order of magnitude for the position errors."
                if all(0.1 <= ff[e] / pp[e] <= 10 for e in ("x_e", "y_e") if pp[e] > 0)
                else "Not the same order of magnitude."
            )
        )
        faulted = paper.SCENARIOS[1:]
        worst = {
            e: faulted[max(range(4), key=[cell(c, s, e) for s in faulted].__getitem__)]
            for e in ERRORS
        }
        pworst = {
            e: faulted[
                max(range(4), key=[paper.paper_rmse(e, c, s) or 0.0 for s in faulted].__getitem__)
            ]
            for e in ERRORS
        }
        agree = [e for e in ERRORS if worst[e] == pworst[e]]
        out.append(
            f"- **{c}, worst fault per error**: here "
            + ", ".join(f"{e}: {worst[e]}" for e in ERRORS)
            + "; in the paper "
            + ", ".join(f"{e}: {pworst[e]}" for e in ERRORS)
            + f". {len(agree)} of 3 agree."
        )
        bumps = sum(cell(c, s, "x_e") for s in ("bump-left", "bump-right"))
        flats = sum(cell(c, s, "x_e") for s in ("flat-left", "flat-right"))
        pb = sum(paper.paper_rmse("x_e", c, s) or 0.0 for s in ("bump-left", "bump-right"))
        pf = sum(paper.paper_rmse("x_e", c, s) or 0.0 for s in ("flat-left", "flat-right"))
        out.append(
            f"- **{c}, bumps against flats (x_e)**: the paper's bumps cost {pb / pf:.1f} times "
            f"its flats; here {bumps / flats:.2f} times."
        )
    if len(ctrls) >= 2:
        for e in ERRORS:
            ours = {r["controller"]: r["rank"] for r in ranks if r["error"] == e}
            theirs = {c: paper.paper_rank(e, c) for c in ours}
            order = sorted(ours, key=lambda c: ours[c] or 99)
            porder = sorted((c for c in ours if theirs[c]), key=lambda c: theirs[c] or 99)
            out.append(
                f"- **rank order of {e}**: here {' < '.join(order)}; the paper's among the same "
                f"controllers {' < '.join(porder)} ({'agrees' if order == porder else 'differs'})."
            )
        diffs = {
            c: [cell(c, s, "x_e") - cell(c, "fault-free", "x_e") for s in paper.SCENARIOS[1:]]
            for c in ctrls
        }
        spread = max(
            max(d[i] for d in diffs.values()) - min(d[i] for d in diffs.values()) for i in range(4)
        )
        out.append(
            "- **the paper's faulted x_e columns** are the fault-free value plus a "
            "controller-independent offset to four decimals. Here the faulted minus fault-free "
            f"x_e differs between controllers by up to {spread:.4f} m: "
            + (
                "also nearly controller-independent."
                if spread < 1e-3
                else "the controllers differ, as one would expect of different laws."
            )
        )
    else:
        out.append(
            "- **ranks**: with one controller in this build the rank is 1 of 1 and says "
            "nothing; the paper's ranks are shown beside it for when the other laws are in."
        )
    widths = [r["ci_high"] - r["ci_low"] for r in rows if r["n_seeds"] > 1]
    if widths and max(widths) < 1e-12:
        out.append(
            "- **seeds**: every 95 % interval has zero width. The seed changes only the plant's "
            "sensor noise (gyro noise, random encoder faults), and these runs do not depend "
            "on it, so each run is the same to the last digit. The interval is "
            "reported as measured, not widened."
        )
    return out


WHY = """\
Why the figures differ from the paper's:

- **The faults fool the odometry.** The controller keeps the nominal wheel radius (no fault
  compensation under the paper's conditions), so a flat tyre makes it believe it drove
  farther than it did; the error is scored against the plant's ground truth (SimTruth), which
  the controller never sees. The controller's own view of its error (TrackingState) stays
  small while the truth drifts: see the plot of a recorded run below.
- **A different chair and a different bump.** This project's chair has r = 0.30 m and a track
  of 0.60 m, with DC motors, a gearbox and the chair's inertia; the paper does not give its
  robot's model. The bump here follows the motor shaft (up to 1.5 cm once per shaft turn),
  a fast periodic disturbance that averages out over a turn; a flat tyre is a steady radius
  loss, which integrates into a heading drift: compare the bumps-against-flats ratio above
  with the paper's.
- **The paper's faulted x_e columns look like a controller-independent offset** (faulted minus
  fault-free is the same for three controllers to four decimals). This project does not try
  to reproduce that: its numbers are what the closed loop gives.
"""


def main(args: argparse.Namespace) -> int:
    docs = out_dir(args.out)
    work = out_dir(args.work)
    assets = out_dir(str(docs / "results"))
    progress = not args.no_progress
    ctrls = list(available_controllers())
    cmd = "afc-eval report --out " + args.out

    t1, t1_text = run_table1(
        work / "table1",
        ctrls,
        args.seeds,
        False,
        jobs=args.jobs,
        progress=progress,
        command=f"afc-eval table1 --seeds {args.seeds}",
    )
    pngs = []
    for sc in ("fault-free", "flat-left"):
        log = work / "table1" / "runs" / f"{ctrls[0]}-{sc}-s0.blf"
        png = assets / f"run-{ctrls[0]}-{sc}.png"
        plot_recorded(read_run(log), png)
        pngs.append((sc, png))
    casc = run_cascade(work / "cascade", ctrls, jobs=args.jobs, progress=progress)
    shutil.copyfile(casc["png"], assets / "cascade.png")
    try:
        abl = run_ablation(work / "ablation", jobs=args.jobs, progress=progress)
        abl_text = abl["text"]
        page = docs / "controllers" / "antifragile.md"
        if page.is_file():  # the ANTIFRAGILE page's ablation table, from the same runs
            write_doc(page, abl, f"{cmd} (its ablation step: afc-eval ablation --out DIR)")
    except UnavailableError as e:
        abl_text = f"Not run: {e}."
    grid = Grid(
        "flat", "left", parse_amplitudes(SWEEP_AMPLITUDES), SWEEP_ONSETS, (0.0,), tuple(ctrls), (0,)
    )
    client = dask_client(args.dask) if args.dask else None
    try:
        sw = run_sweep(work / "sweep", grid, jobs=args.jobs, client=client, progress=progress)
    finally:
        if client is not None:
            client.close()
    shutil.copyfile(work / "sweep" / "sweep.png", assets / "sweep.png")

    timing = t1["timing"]
    lines = [
        "# Results: the paper's Table 1 and Fig. 10 regenerated, and beyond",
        "",
        f"Generated by `{cmd}` (this whole page, its tables and its plots; the raw outputs, "
        "logs and JSON, go to its `--work` directory). How each figure is computed: "
        "[evaluation.md](evaluation.md). Every run is the whole node code (codec, E2E, "
        "scheduler, controller, plant) on python-can's virtual bus in lock-step, scored "
        "against the plant's ground truth. Controllers in this build: " + ", ".join(ctrls) + ".",
        "",
        "## Table 1",
        "",
        f"Command: `afc-eval table1 --out DIR --seeds {args.seeds}` (seeds "
        f"{t1['seeds']}; the paper's conditions: no fault compensation). Cells: the mean over "
        "seeds (± the half-width of the 95 % Student-t interval). Rank: the paper's rule, the "
        "order of the mean over the five columns, among the controllers of this build.",
        "",
        t1_text,
        "",
        "## Where this project agrees with the paper, and where not",
        "",
        *compare(t1),
        "",
        WHY,
        "## One run, re-plotted from its bus log alone",
        "",
        "Command: `afc-eval plot RUN.blf` on the logs that `afc-eval table1` records (the "
        "path against the reference, the errors against the ground truth and the controller's "
        "own, v and omega and their rates, the motor set-points, the diagnosis).",
        "",
        *[f"![{sc}](results/{p.name})" for sc, p in pngs],
        "",
        "## Fig. 10: cascaded faults",
        "",
        "Command: `afc-eval cascade --out DIR` (slip, flat tyre, bump on the left wheel, then "
        "fault-free; RMSE per phase).",
        "",
        "![cascade](results/cascade.png)",
        "",
        casc["text"],
        "",
        "## Ablation of ANTIFRAGILE",
        "",
        "Command: `afc-eval ablation --out DIR`. The variants and their switches: "
        + "; ".join(f"{k}: {', '.join(switch_names(v)) or 'none'}" for k, v in ABLATIONS.items())
        + ".",
        "",
        abl_text,
        "",
        "## Antifragility probe: a sweep of the flat tyre",
        "",
        f"Command: `afc-eval sweep --out DIR --fault flat --wheel left --amplitudes "
        f"{SWEEP_AMPLITUDES} --onsets {','.join(f'{o:g}' for o in SWEEP_ONSETS)}`. The "
        "curvature H(A, dA) = (E(A + dA) + E(A - dA))/2 - E(A) of the position RMSE E over the "
        "amplitude A: positive means the harm accelerates with the fault's size (fragile), "
        "negative that it decelerates (antifragile), about zero that it grows linearly or not "
        "at all (robust, within 1 % of the mean error).",
        "",
        "![sweep](results/sweep.png)",
        "",
        format_sweep(sw),
        "",
        "Read the verdict with care: it describes the shape of the closed loop's error "
        "response to this fault, which depends on the fault (a flat tyre's drift, which no "
        "law here sees without compensation) as much as on the law. It separates the laws "
        "only when they are compared on the same grid.",
        "",
        "## Timing",
        "",
        f"Table 1: {timing['runs']} runs on {timing['workers']} worker(s) in "
        f"{timing['wall_s']:.1f} s wall, simulated-to-wall ratio {timing['sim_to_wall']:.1f}, "
        f"{timing['run_wall_mean_s']:.2f} s per run. " + t1["timing_text"].splitlines()[-1],
        "",
    ]
    (docs / "results.md").write_text("\n".join(lines))
    print(f"wrote {docs / 'results.md'} and {assets}/")
    return 0
