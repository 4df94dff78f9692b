"""``afc-demo``: controller, plant and supervisor in one process on python-can's virtual bus.

The embedded default: the ANTIFRAGILE controller tracks the ARTEMIC circuit on the simulated
chair, lock-step (as fast as the CPU allows, deterministic) unless ``--realtime``. It prints
a short report, and writes a PNG plot and, with ``--json``, the same report as JSON.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from tqdm import tqdm

from afc_embedded import __version__
from afc_embedded.cli.common import OneLineParser, fail, positive_float, setup_logging
from afc_embedded.cli.drive_args import add_drive_arguments, apply_drive_arguments
from afc_embedded.cli.law_report import law_lines
from afc_embedded.cli.supervisor import switch_spec
from afc_embedded.config import CONTROLLERS, ControllerConfig, load_config
from afc_embedded.errors import AfcError
from afc_embedded.plotting_diagnosis import DiagnosisPanel

PROG = "afc-demo"

EPILOG = """\
examples:
  afc-demo                                  fault-free ARTEMIC circuit, lock-step, afc-demo.png
  afc-demo --scenario flat-left --json out.json
  afc-demo --realtime                       the same, paced by the wall clock (about 70 s)
  afc-demo --drive odrive                   the chair behind two simulated ODrive axes
  afc-demo --drive cia402                   the chair behind two simulated CiA 402 drives
  afc-demo --scenario my-faults.toml --seed 3 --plot run.png

The report's RMSE figures compare the reference with the plant's ground truth (SimTruth),
not with the controller's own odometry, so faults that fool the odometry show up.
"""


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog=PROG,
        description=__doc__.splitlines()[0] if __doc__ else None,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--controller", choices=CONTROLLERS, default="antifragile")
    p.add_argument("--trajectory", default="artemic", help="artemic (default) or figure-eight")
    p.add_argument(
        "--waypoints",
        metavar="FILE",
        help="track your own route: CSV (x,y,theta per line) or TOML waypoints file",
    )
    p.add_argument(
        "--scale",
        type=positive_float,
        default=1.0,
        help="scale factor of the built-in trajectory (default 1.0)",
    )
    p.add_argument(
        "--scenario",
        default="fault-free",
        help="fault scenario, a built-in name or a TOML file (default fault-free; "
        "built-ins: see docs/plant.md)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed for sensor noise and bus faults")
    p.add_argument("--config", metavar="TOML", help="controller configuration file")
    p.add_argument(
        "--fault-compensation",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="feed the diagnosis bank's radii and track into odometry and eq. 18 and the gyro "
        "into the heading (default: on, or the config's fault_compensation); "
        "--no-fault-compensation gives the paper's Table 1 conditions",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="pace the loop by the wall clock instead of lock-step",
    )
    p.add_argument(
        "--duration",
        type=positive_float,
        metavar="S",
        help="simulated seconds to run (default: until the trajectory is done)",
    )
    p.add_argument("--json", metavar="PATH", help="write the report as JSON to PATH")
    p.add_argument(
        "--plot",
        metavar="PNG",
        default="afc-demo.png",
        help="where to write the plot (default afc-demo.png)",
    )
    p.add_argument(
        "--switch-at",
        action="append",
        default=[],
        type=switch_spec,
        metavar="S:LAW",
        help="switch the control law live after S seconds (bumpless, through "
        "DriveCommand.ControllerSelect), e.g. --switch-at 30:adaptive; repeatable",
    )
    p.add_argument("--no-plot", action="store_true", help="do not write a plot")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--dbc", metavar="FILE", help="DBC contract (default: the packaged one)")
    add_drive_arguments(p)
    p.add_argument("-q", "--quiet", action="store_true", help="print only the report")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    return p


def format_report(r: dict[str, Any]) -> str:
    lines = [
        f"afc-demo: {r['controller']} on {r['trajectory']}, scenario {r['scenario']}, "
        f"{r.get('drive', 'afc')} drive, "
        f"{r['mode']}, {r['duration_s']:.1f} s simulated in {r['wall_time_s']:.1f} s",
        f"  RMSE vs ground truth: x_e {r['rmse_x_e_m']:.4f} m   y_e {r['rmse_y_e_m']:.4f} m   "
        f"phi_e {r['rmse_phi_e_rad']:.4f} rad",
        f"                        position {r['rmse_position_m']:.4f} m   heading "
        f"{r['rmse_heading_rad']:.4f} rad   ({r['samples_scored']} samples)",
        f"  frames sent {r['frames_sent']}, received by the controller {r['frames_received']}, "
        f"E2E errors {r['e2e_errors']}, overruns {r['overruns']}",
        f"  control loop: period {r['control_period_mean_ms']:.3f} ms, cost mean "
        f"{r['control_exec_mean_ms']:.3f} ms / max {r['control_exec_max_ms']:.3f} ms; "
        f"final state {r['final_state']} ({r['stop_reason']})",
        *law_lines(r),
    ]
    if "diagnosis" in r:
        lines.append(format_diagnosis(r["diagnosis"]))
    return "\n".join(lines)


def format_diagnosis(d: dict[str, Any]) -> str:
    delay = "-" if d["delay_s"] is None else f"{d['delay_s']:.2f} s"
    err = d["radius_error_m"]
    comp = "on" if d.get("compensation") else "off"
    return (
        f"  diagnosis: {d['hypothesis']} (onset to stable decision {delay}, false decisions "
        f"{d['false_decisions']}); radius error L {err['left'] * 1e3:+.1f} mm "
        f"R {err['right'] * 1e3:+.1f} mm; fault compensation {comp}"
    )


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(0, quiet=True)
    # Imported here so that --help stays fast.
    from sim_plant.harness import ClosedLoop, LoopOptions

    try:
        cfg = load_config(args.config) if args.config else ControllerConfig()
        cfg = replace(
            cfg,
            controller=args.controller,
            trajectory="waypoints" if args.waypoints else args.trajectory,
            waypoints_file=args.waypoints,
            trajectory_scale=args.scale,
            fault_compensation=(
                cfg.fault_compensation
                if args.fault_compensation is None
                else args.fault_compensation
            ),
        ).validate("command line")
        cfg = apply_drive_arguments(cfg, args)
        loop = ClosedLoop(
            LoopOptions(
                controller=cfg,
                scenario=args.scenario,
                seed=args.seed,
                realtime=args.realtime,
                duration_s=args.duration,
                dbc=args.dbc,
                switches=tuple(sorted(args.switch_at)),
            )
        )
    except (AfcError, ValueError, OSError) as e:
        fail(PROG, str(e))
    horizon = args.duration or (0.5 + loop.trajectory.duration_s + cfg.safety.end_hold_s)
    bar = (
        None
        if args.no_progress or args.quiet
        else tqdm(
            total=round(horizon, 1),
            unit="sim s",
            desc="afc-demo",
            file=sys.stderr,
            bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]",
        )
    )
    last = [0.0]

    def progress(t: float) -> None:
        if bar is not None and t - last[0] >= 0.5:
            bar.update(min(t, horizon) - last[0])
            last[0] = min(t, horizon)

    try:
        result = loop.run(progress)
    except KeyboardInterrupt:
        loop.close()
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    finally:
        if bar is not None:
            bar.update(max(0.0, bar.total - last[0]))
            bar.close()
    report = result.report
    print(format_report(report))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
    if not args.no_plot and loop.scorer.log.errors:
        from afc_embedded.plotting import plot_run

        lg = loop.scorer.log
        arr = loop.trajectory.as_arrays()
        reference = list(zip(arr.x.tolist(), arr.y.tolist(), arr.phi.tolist(), strict=True))
        out = plot_run(
            args.plot,
            lg.t_s,
            reference,
            lg.truth,
            lg.errors,
            f"{report['controller']} / {report['trajectory']} / {report['scenario']}",
            f"position RMSE {report['rmse_position_m']:.4f} m, heading RMSE "
            f"{report['rmse_heading_rad']:.4f} rad",
            diagnosis=diagnosis_panel(loop, report),
        )
        print(f"  plot: {out}")
    loop.close()
    bad = not math.isfinite(report["rmse_position_m"])
    if bad:
        logging.getLogger("afc").error("no tracking samples were scored")
    return 1 if bad else 0


def diagnosis_panel(loop: Any, report: dict[str, Any]) -> DiagnosisPanel | None:
    """The bank's probabilities over time for the plot, with the faults' onsets marked."""
    tr = loop.controller.diagnosis.trace
    if tr is None or not tr.t_s:
        return None
    names = [h.value for h in loop.controller.diagnosis.bank.hypotheses]
    d = report.get("diagnosis", {})
    onsets = list(zip(d.get("onsets_s", []), d.get("expected", []), strict=False))
    return DiagnosisPanel(tr.t_s, tr.probabilities, names, tr.decisions, onsets)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
