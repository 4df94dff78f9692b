"""``afc-eval plot RUN``: re-plot a recorded run from its CAN log and the DBC alone.

Panels: the path against the reference (ReferenceState; the ground truth SimTruth when the
log has it, and the controller's own pose from TrackingState); x_e, y_e, phi_e over time
(against the ground truth when present, and the controller's own view); the reference and
actual v and omega with their rates; the motor set-points; and the diagnosis
(FaultDiagnosis) when the log has it.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from sim_plant.evaluation.common import fmt
from sim_plant.evaluation.logread import (
    RecordedRun,
    body_rates_from_encoders,
    body_rates_from_poses,
    derivative,
    read_run,
)
from sim_plant.evaluation.mpl import pyplot

HELP = "re-plot a recorded run (.blf/.asc log) from the log and the DBC alone"
EPILOG = """\
examples:
  afc-eval plot results/runs/antifragile-flat-left-s0.blf     writes ...-s0.png beside it
  afc-eval plot results/runs/antifragile-flat-left-s0.json    the same, by its sidecar
  afc-controller --bus vcan0 --log chair.asc ...; afc-eval plot chair.asc --out chair.png

A log without SimTruth (a real vcan0 or chair) has no ground truth: the plot says so and
shows the controller's own view (TrackingState and the encoders). The v and omega of the
encoders use the controller's nominal geometry (from the sidecar, else the defaults).
"""


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "plot",
        help=HELP,
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run", metavar="RUN", help="a CAN log (.blf, .asc, ...) or its .json sidecar")
    p.add_argument("--out", metavar="PNG", help="where to write the plot (default: RUN.png)")
    p.add_argument("--dbc", metavar="FILE", help="DBC contract (default: the packaged one)")
    p.set_defaults(func=main)


def _title(run: RecordedRun) -> str:
    s = run.sidecar
    if s:
        return f"{s.get('controller')} / {s.get('scenario')} / seed {s.get('seed')}"
    return run.log.name


def summary_text(run: RecordedRun) -> str:
    if run.has_truth and run.truth_log.errors:
        r = run.truth_rmse()
        return (
            f"RMSE vs ground truth (from the log): x_e {fmt(r['rmse_x_e_m'])} m, y_e "
            f"{fmt(r['rmse_y_e_m'])} m, phi_e {fmt(r['rmse_phi_e_rad'])} rad, position "
            f"{fmt(r['rmse_position_m'])} m ({len(run.truth_log.errors)} samples)"
        )
    return (
        "no SimTruth in this log (a real bus): no ground truth; the errors shown are the "
        "controller's own view (TrackingState)"
    )


def plot_recorded(run: RecordedRun, out: Path) -> Path:
    plt = pyplot()
    fig = plt.figure(figsize=(16, 10), constrained_layout=True)
    gs = fig.add_gridspec(4, 3, width_ratios=(1.3, 1, 1))
    t0 = run.t0()

    # Path.
    ax = fig.add_subplot(gs[0:3, 0])
    _, rx = run.series("ReferenceState", "RefX")
    _, ry = run.series("ReferenceState", "RefY")
    ax.plot(rx, ry, "k--", lw=1.2, label="reference (ReferenceState)")
    if run.has_truth:
        _, tx = run.series("SimTruth", "TruthX")
        _, ty = run.series("SimTruth", "TruthY")
        ax.plot(tx, ty, "C3", lw=1.3, label="chair, ground truth (SimTruth)")
    _, px = run.series("TrackingState.POSE", "PoseX")
    _, py = run.series("TrackingState.POSE", "PoseY")
    ax.plot(px, py, "C0", lw=0.9, alpha=0.8, label="controller's pose (TrackingState)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(_title(run), fontsize=10)

    # Diagnosis.
    ad = fig.add_subplot(gs[3, 0])
    th, hyp = run.series("FaultDiagnosis", "Hypothesis")
    if len(th):
        _, prob = run.series("FaultDiagnosis", "Probability")
        labels = run.choices.get(("FaultDiagnosis", "Hypothesis"), {})
        ad.step(th, hyp, "C1", where="post", label="hypothesis")
        ticks = sorted({int(h) for h in hyp})
        ad.set_yticks(ticks, [labels.get(h, str(h)) for h in ticks], fontsize=7)
        a2 = ad.twinx()
        a2.plot(th, prob, "C2", lw=0.8, label="probability")
        a2.set_ylim(0, 1.05)
        a2.set_ylabel("probability")
    else:
        ad.text(
            0.5,
            0.5,
            "no FaultDiagnosis frames in this log",
            ha="center",
            va="center",
            transform=ad.transAxes,
        )
        ad.set_yticks([])
    _shade_faults(run, ad)
    ad.set_title("diagnosis (FaultDiagnosis)", fontsize=9)
    ad.set_xlabel("time [s]")

    # Errors.
    names = (("XError", "x_e [m]"), ("YError", "y_e [m]"), ("HeadingError", "phi_e [rad]"))
    truth_t = np.asarray(run.truth_t_s) - t0
    truth_e = np.asarray(run.truth_log.errors) if run.truth_log.errors else np.zeros((0, 3))
    for i, (sig, unit) in enumerate(names):
        a = fig.add_subplot(gs[i, 1])
        if len(truth_e):
            a.plot(truth_t, truth_e[:, i], "C3", lw=1.0, label="vs ground truth")
        te, ve = run.series("TrackingState.ERRORS", sig)
        a.plot(te, ve, "C0", lw=0.8, alpha=0.8, label="controller's own")
        a.axhline(0.0, color="k", lw=0.5)
        _shade_faults(run, a)
        a.set_ylabel(unit)
        a.grid(True, alpha=0.3)
        if i == 0:
            a.legend(loc="best", fontsize=7)
            a.set_title("tracking errors", fontsize=9)

    # Motor set-points.
    am = fig.add_subplot(gs[3, 1])
    tm, left = run.series("MotorCommand", "LeftSetpoint")
    _, right = run.series("MotorCommand", "RightSetpoint")
    am.plot(tm, left, "C0", lw=0.7, label="left")
    am.plot(tm, right, "C1", lw=0.7, label="right")
    am.set_title("motor set-points (MotorCommand)", fontsize=9)
    am.set_xlabel("time [s]")
    am.grid(True, alpha=0.3)
    am.legend(loc="best", fontsize=7)

    # v, omega and their rates: reference, encoders (controller's view), ground truth.
    tr, rxs = run.series("ReferenceState", "RefX")
    _, rys = run.series("ReferenceState", "RefY")
    _, rph = run.series("ReferenceState", "RefHeading")
    ref_v, ref_w = body_rates_from_poses(tr, rxs, rys, rph)
    te, enc_v, enc_w = body_rates_from_encoders(run)
    curves: list[tuple[str, Any, Any, Any, str]] = [
        ("reference", tr, ref_v, ref_w, "k--"),
        ("encoders (controller's view)", te, enc_v, enc_w, "C0"),
    ]
    if run.has_truth:
        tt, tx = run.series("SimTruth", "TruthX")
        _, ty = run.series("SimTruth", "TruthY")
        _, tph = run.series("SimTruth", "TruthHeading")
        tv, tw = body_rates_from_poses(tt, tx, ty, tph)
        curves.append(("ground truth", tt, tv, tw, "C3"))
    tg, gyro = run.series("ImuYawRate", "YawRate")
    panels = (("v [m/s]", 0), ("dv/dt [m/s^2]", 0), ("omega [rad/s]", 1), ("domega/dt", 1))
    for i, (unit, which) in enumerate(panels):
        a = fig.add_subplot(gs[i, 2])
        for label, t, v, w, style in curves:
            y = v if which == 0 else w
            if i in (1, 3):
                y = derivative(t, y, 0.4)
            a.plot(t, y, style, lw=0.8, label=label)
        if i == 2 and len(tg):
            a.plot(tg, gyro, "C2", lw=0.6, alpha=0.6, label="gyro (ImuYawRate)")
        a.set_ylabel(unit)
        a.grid(True, alpha=0.3)
        if i in (0, 2):
            a.legend(loc="best", fontsize=7)
        if i == 3:
            a.set_xlabel("time [s]")
    fig.suptitle(summary_text(run), fontsize=9, family="monospace")
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def _shade_faults(run: RecordedRun, ax: Any) -> None:
    """Shade where the plant reports an active fault (PlantStatus.ActiveFaults != 0)."""
    t, f = run.series("PlantStatus", "ActiveFaults")
    if not len(t):
        return
    on = f != 0
    start = None
    for i, active in enumerate(on):
        if active and start is None:
            start = t[i]
        if (not active or i == len(on) - 1) and start is not None:
            ax.axvspan(start, t[i], color="C3", alpha=0.08, lw=0)
            start = None


def main(args: argparse.Namespace) -> int:
    run = read_run(args.run, args.dbc)
    out = Path(args.out) if args.out else run.log.with_suffix(".png")
    plot_recorded(run, out)
    print(f"{run.log}: {run.total_frames} frames, {run.unknown_frames} unknown to the DBC")
    print(f"  {summary_text(run)}")
    if run.sidecar and "report" in run.sidecar:
        rep = run.sidecar["report"]
        print(
            f"  the run's own report: position RMSE {fmt(rep.get('rmse_position_m'))} m "
            f"({rep.get('samples_scored')} samples)"
        )
    print(f"  plot: {out}")
    return 0
