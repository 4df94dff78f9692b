"""The nodes as separate processes on a kernel ``vcan0``, checked with can-utils (issue #3).

The nodes run as separate processes on SocketCAN: ``afc-sim-plant --bus vcan0``,
``afc-controller --bus vcan0`` and ``afc-supervisor --bus vcan0 --periodic kernel`` (the kernel's
broadcast manager sends the 16-frame E2E counter cycle of DriveCommand), each the console
script's ``main(argv)`` in a process forked from the TESTER with its imports done
(``forked.py``: under TCG the imports alone take 30-50 s per start). ``candump -L``
(Debian's can-utils, an independent peer) records the bus; ``cansend`` and
``cangen`` inject frames; ``kill -9`` takes nodes down. This process is the TESTER: live, it reads
only ControllerStatus and PlantStatus (through kernel receive filters) to sequence the scenario;
every figure and assertion comes from the candump recordings afterwards (SimTruth, MotorCommand,
...), or from the status frames the nodes put on the bus.

Run (one VM boot for the whole tier; the normal pytest run skips this without vcan0)::

    scripts/vcan-run --timeout 1500 -- .venv/bin/python -m pytest -m socketcan tests/socketcan \
        -s -p no:cacheprovider

Two scenarios, each run once by a module-scoped fixture, each judged by several tests:

``circuit``
    plant + controller up and DISARMED; forged frames (``cansend``: wrong CRC, wrong length,
    a remote frame, a replayed counter, unknown and extended ids) while disarmed; then the
    supervisor arms the controller, which drives the tier's route (``artemic-opening.csv``:
    the first six waypoints of the ARTEMIC circuit, 18.7 s x K of wall time), with a
    ``cangen`` flood on an id nobody consumes 3 s into it. Judged: (a) tracking
    RMSE from SimTruth against ReferenceState, (b) the periods of every cyclic frame against
    the DBC's GenMsgCycleTime, (c) ``cantools decode`` of the candump -L log, (d) rejection and
    counting of the forged frames, the chair never moving meanwhile, and the flood.
``kills``
    (e) ``kill -9`` of the controller while driving: the plant stops on its own command timeout;
    a restarted controller stays braked with the run switch still held, until a re-arm (a new
    supervisor: release, then press). (f) ``kill -9`` of the plant while driving: the controller
    goes to SAFE_STOP; a re-arm without data does nothing; a restarted plant (at the pose where
    the chair stopped) with the run switch still held does nothing; a re-arm then drives.

Timing in the VM (QEMU/TCG, 2 vCPUs, Python 13-16x slower than on the host): the nodes run the
DEFAULT configuration (no ``--config``, the plant's default ``--command-timeout``), all slowed
down by the same time scale K (``--time-scale K``; the kernel-timed DriveCommand too). K is
measured in the VM before the nodes start (``tests/socketcan/calibrate.py``, the session
fixture ``time_scale``: each node may need at most 40 % of a vCPU) and printed. Every
expectation below is the documented default stated literally, times K: encoder and gyro
watchdogs 30 ms x K, DriveCommand watchdog 100 ms x K, the plant's command timeout 50 ms x K
(then latched until a BRAKE), overrun budget 3 activations, E2E MaxDeltaCounter 2, the DBC
cycle times x K. Latencies measured from the candump recording get a stated slack of
``SLACK_S`` (0.3 s of wall time, not scaled: the VM's scheduling, not the nodes' timing).
Every measured figure is printed (run with ``-s``); set ``AFC_VCAN_ARTIFACTS=DIR`` to keep the
recordings, node logs and a JSON report there.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import shutil
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from afc_embedded.planning.trajectory import from_waypoints_file
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.lifecycle import NodeState
from tests.socketcan.vcan_runner import (
    ID_CTL_STATUS,
    ID_DRIVE,
    ID_ENC,
    ID_GYRO,
    ID_MOTOR,
    ID_PLANT_STATUS,
    ID_REF,
    ID_TRUTH,
    MODE_BRAKE,
    MODE_VOLTAGE,
    NODE_START_TIMEOUT_S,
    REPO,
    STATE_TIMEOUT_STOP,
    Frame,
    Rig,
    bcm_ops,
    cansend,
    ctl_states,
    displacement,
    frame_text,
    gap_summary,
    late_sensor_frames,
    motor_modes,
    of_id,
    parse_candump_log,
    periods,
    proc_net_can,
    raw,
    run_scenario,
    score,
    speed_at,
    stall_summary,
    standstill_since,
    truth_pose,
)

pytestmark = [pytest.mark.socketcan, pytest.mark.slow]

CYCLIC = (
    "DriveCommand",
    "MotorCommand",
    "WheelEncoders",
    "ImuYawRate",
    "SimTruth",
    "ReferenceState",
    "PlantStatus",
    "ControllerStatus",
    "TrackingState",
)
# The documented defaults (README "Safety behaviour", docs/safety.md), in node time: the
# tier runs the default configuration, so in wall time each is x K.
SAFETY = {
    "encoder_timeout_s": 0.030,
    "gyro_timeout_s": 0.030,
    "drive_timeout_s": 0.100,
}
PLANT_COMMAND_TIMEOUT_S = 0.050  # afc-sim-plant's default --command-timeout
OVERRUN_BUDGET = 3
MAX_DELTA_COUNTER = 2  # safety.e2e_max_delta_counter
SLACK_S = 0.3  # wall-time slack of latencies measured in the VM (scheduling, not scaled)
FLOOD_ID, FLOOD_N = 0x7A0, 2000
# The tier's route: the opening of ARTEMIC (see the file); its duration from the planner.
ROUTE = Path(__file__).with_name("artemic-opening.csv")
ROUTE_S = from_waypoints_file(ROUTE).duration_s
HOLD_S = 2.0  # the controller's hold at the end of a trajectory

FIGURES: dict[str, Any] = {}  # everything measured, printed at the end of the module


def say(text: str) -> None:
    print(text, flush=True)


def _out_dir(tmp_path_factory: pytest.TempPathFactory, name: str) -> Path:
    # The VM's own /tmp: the recordings are written at ~600 lines/s, which over the shared
    # (9p) working directory would cost the VM a good part of its CPU.
    return tmp_path_factory.mktemp(name)


def _keep(out: Path, report: dict[str, Any]) -> None:
    (out / "report.json").write_text(json.dumps(report, indent=1, sort_keys=True, default=str))
    keep = os.environ.get("AFC_VCAN_ARTIFACTS")
    if keep:
        dest = Path(keep) / out.name
        shutil.copytree(out, dest, dirs_exist_ok=True)
        say(f"  artifacts: {dest}")
    else:
        say(f"  artifacts (in the VM's /tmp unless AFC_VCAN_ARTIFACTS is set): {out}")


@pytest.fixture(scope="module", autouse=True)
def _print_figures() -> Iterator[None]:
    t0 = time.monotonic()
    yield
    FIGURES["module_wall_s"] = round(time.monotonic() - t0, 1)
    with contextlib.suppress(OSError, ValueError):
        FIGURES["vm_uptime_s"] = float(Path("/proc/uptime").read_text().split()[0])
    say("\n===== socketcan node tier: measured figures =====")
    say(json.dumps(FIGURES, indent=1, sort_keys=True, default=str))


# =========================================================================== scenario 1
def _counts(rig: Rig, since: float) -> tuple[int, int]:
    """(ControllerStatus.E2EErrors, PlantStatus.CommandErrors) from status frames sent after
    `since` plus two status periods and a half (x K: the frames were drained by then)."""
    after = since + rig.s(0.25)
    rig.wait_ctl(NodeState.DISARMED, 30.0, since=after)
    p = rig.wait_plant(lambda _p: True, 30.0, since=after, what="a status frame")
    c = rig.mon.last_ctl(after)
    assert c is not None
    return c.e2e_errors, p.command_errors


def _inject(rig: Rig) -> dict[str, Any]:
    """Forged frames while DISARMED (no supervisor on the bus yet). Returns counts per step."""
    codec = WheelchairCodec.from_dbc()  # a private sender: encodes with the DBC's E2E
    steps: dict[str, Any] = {}
    base = _counts(rig, rig.mark("inject start"))
    steps["baseline"] = base

    def step(name: str, frames: list[str]) -> None:
        for f in frames:
            cansend(f)
        e2e, cmd = _counts(rig, rig.mark(f"sent {name}"))
        prev = steps["_last"]
        steps[name] = {
            "frames": frames,
            "controller_e2e_delta": e2e - prev[0],
            "plant_command_errors_delta": cmd - prev[1],
        }
        steps["_last"] = (e2e, cmd)

    steps["_last"] = base
    # Unknown ids, and DriveCommand's id as an extended frame: the kernel filters of both
    # nodes drop them (no node counts them; the recording has them).
    step("unknown ids", ["7A1#DEADBEEF", "123#0011223344556677", "00000010#0000010000000000"])

    # DriveCommand "run" frames with a wrong CRC (a valid frame, CRC byte inverted).
    bad = []
    for k in range(5):
        m = codec.encode(
            "DriveCommand", {"RunRequest": 1, "StopRequest": 0, "TrajectorySelect": 0}, counter=k
        )
        d = bytearray(m.data)
        d[0] ^= 0xFF
        bad.append(frame_text(ID_DRIVE, bytes(d)))
    step("DriveCommand wrong CRC", bad)

    valid = codec.encode(
        "DriveCommand", {"RunRequest": 1, "StopRequest": 0, "TrajectorySelect": 0}, counter=7
    )
    step(
        "DriveCommand wrong length",
        [frame_text(ID_DRIVE, bytes(valid.data[:n])) for n in (7, 4, 1)],
    )
    step("DriveCommand remote frame", ["010#R"])

    # Replayed counter: one valid DriveCommand (run released, counter 15: the kernel-timed
    # supervisor's cycle starts at 0, which then follows in sequence), then its exact line
    # from the candump -L recording, three times: REPEATED, counted, never used.
    seed = codec.encode(
        "DriveCommand", {"RunRequest": 0, "StopRequest": 0, "TrajectorySelect": 0}, counter=15
    )
    seed_text = frame_text(ID_DRIVE, bytes(seed.data))
    step("DriveCommand seed (valid, accepted)", [seed_text])
    line = next(f.line for f in reversed(rig.recorded()) if f.line.endswith(seed_text))
    replay = line.split()[2]
    step("DriveCommand replayed x3", [replay] * 3)

    # MotorCommand VOLTAGE 12 V on both wheels with a wrong CRC, then with a wrong length.
    bad = []
    for k in range(5):
        m = codec.encode(
            "MotorCommand",
            {"Mode": MODE_VOLTAGE, "LeftSetpoint": 12.0, "RightSetpoint": 12.0},
            counter=k,
        )
        d = bytearray(m.data)
        d[0] ^= 0xFF
        bad.append(frame_text(ID_MOTOR, bytes(d)))
    step("MotorCommand wrong CRC", bad)
    m = codec.encode(
        "MotorCommand",
        {"Mode": MODE_VOLTAGE, "LeftSetpoint": 12.0, "RightSetpoint": 12.0},
        counter=3,
    )
    step("MotorCommand wrong length", [frame_text(ID_MOTOR, bytes(m.data[:n])) for n in (7, 6, 2)])
    # The controller's own last MotorCommand (BRAKE), from the recording, sent again three
    # times: whatever the plant's counter is by then, each replay costs at least one rejected
    # frame (the replay itself, or the genuine frame it displaced).
    last = next(f for f in reversed(rig.recorded()) if f.can_id == ID_MOTOR)
    step("MotorCommand replayed x3", [last.line.split()[2]] * 3)
    rig.mark("inject end")
    steps.pop("_last")
    return steps


@pytest.fixture(scope="module")
def circuit(
    tmp_path_factory: pytest.TempPathFactory, can_utils_session: None, time_scale: float
) -> dict[str, Any]:
    return run_scenario(
        "the route", lambda n: _circuit(_out_dir(tmp_path_factory, f"circuit{n}"), time_scale)
    )


def _circuit(out: Path, time_scale: float) -> dict[str, Any]:
    r: dict[str, Any] = {"out": str(out), "k": time_scale}
    FIGURES["time_scale"] = time_scale
    t_begin = time.monotonic()
    with Rig(out, time_scale) as rig:
        rig.start_plant()
        rig.start_controller(route=ROUTE)
        rig.wait_ctl(NodeState.DISARMED, NODE_START_TIMEOUT_S)
        rig.wait_plant(lambda _p: True, NODE_START_TIMEOUT_S, rig.marks["recording"], "status")
        rig.realtime()
        r["nodes_up_s"] = round(time.monotonic() - t_begin, 1)
        r["rcvlist_fil"] = proc_net_can("rcvlist_fil")
        r["injection"] = _inject(rig)
        e2e_after_inject = rig.mon.last_ctl()
        rig.start_supervisor()
        rig.wait_ctl(NodeState.RUNNING, NODE_START_TIMEOUT_S, since=rig.marks["inject end"])
        t_run = rig.mark("running")
        r["bcm_ops"] = bcm_ops()
        rig.mon.settle(rig.s(3.0))  # the flood comes while the chair drives the route
        rig.mark("flood start")
        flood = subprocess.run(
            ["cangen", rig.channel, "-I", f"{FLOOD_ID:X}", "-g", "1", "-n", str(FLOOD_N)],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
        rig.mark("flood end")
        r["cangen_rc"], r["cangen_err"] = flood.returncode, flood.stderr[-500:]
        top = subprocess.run(
            ["top", "-b", "-n", "1", "-w", "160"],
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        r["top"] = "\n".join(top.stdout.splitlines()[:16])

        def done() -> bool:
            s = rig.mon.last_ctl(t_run)
            return s is not None and s.state is not NodeState.RUNNING

        rig.mon.wait(done, rig.s(ROUTE_S + HOLD_S) + 120.0)
        rig.mark("stopped")
        rig.mon.settle(1.0)
        last = rig.mon.last_ctl()
        r["final_state"] = [last.state.name, last.reason.name] if last else None
        r["e2e_after_inject"] = e2e_after_inject.e2e_errors if e2e_after_inject else None
        r["e2e_at_end"] = last.e2e_errors if last else None
        r["overruns_at_end"] = last.overruns if last else None
        r["monitor_rejected"] = rig.mon.rejected
        r["cpu_s"] = rig.cpu()
        rig.stop_all()
        r["nodes"] = rig.node_report()
        r["summaries"] = rig.summaries()
        r["tails"] = rig.tails()
    # Every timing trip on the route is unexpected: void if a witnessed stall explains it.
    rig.void_if_explained(t_run, rig.marks["stopped"])
    r["marks"] = rig.marks
    r["scenario_wall_s"] = round(time.monotonic() - t_begin, 1)
    r["stalls"] = stall_summary(t_run, rig.marks["stopped"])
    frames = parse_candump_log(rig.log_path)
    r["frames"] = frames
    refs = of_id(frames, ID_REF)
    if refs:
        r["tracking_window"] = (refs[0].ts, refs[-1].ts)
        r["score"] = score(frames, route=from_waypoints_file(ROUTE))
        r["periods"] = periods(frames, CYCLIC, refs[0].ts, refs[-1].ts)
        m = rig.marks
        r["periods_flood"] = periods(
            frames, ("MotorCommand", "WheelEncoders"), m["flood start"], m["flood end"] + 0.5
        )
        r["periods"] = {n: _node_ms(st, time_scale) for n, st in r["periods"].items()}
        r["periods_flood"] = {n: _node_ms(st, time_scale) for n, st in r["periods_flood"].items()}
    _report_circuit(r)
    _keep(out, {k: v for k, v in r.items() if k != "frames"})
    return r


def _node_ms(st: dict[str, Any], k: float) -> dict[str, Any]:
    """Period figures (wall ms, from candump) with their node-time equivalents (/ K)."""
    out = dict(st)
    for key in ("mean_ms", "std_ms", "min_ms", "p99_ms", "worst_gap_ms"):
        if key in st:
            out[f"node_{key}"] = st[key] / k
    return out


def _report_circuit(r: dict[str, Any]) -> None:
    say(
        f"\n--- circuit scenario (time scale K = {r['k']:g}): {r['scenario_wall_s']} s wall, "
        f"nodes up after {r['nodes_up_s']} s"
    )
    sc = r.get("score", {})
    if sc:
        say(
            f"tracking vs SimTruth: RMSE position {sc['rmse_position_m']:.4f} m (x_e "
            f"{sc['rmse_x_e_m']:.4f}, y_e {sc['rmse_y_e_m']:.4f}), heading "
            f"{sc['rmse_heading_rad']:.4f} rad, max position error "
            f"{sc['max_position_error_m']:.4f} m, {sc['samples']} samples, reference to "
            f"t={sc['ref_time_end_s']} s"
        )
    if "path_rms_m" in sc:
        say(
            f"path (cross-track) error RMS {sc['path_rms_m']:.4f} m, max {sc['path_max_m']:.4f} m;"
            f" end pose error {sc['end_position_error_m']:.4f} m, "
            f"{sc['end_heading_error_rad']:.4f} rad"
        )
    say(f"final controller state {r['final_state']}, overruns {r['overruns_at_end']}")
    say(f"scheduling: { {n: v['policy'] for n, v in r['nodes'].items()} }")
    say(f"CPU seconds per process: {r['cpu_s']}\ntop while RUNNING:\n{r.get('top', '')}")
    say("frame periods below in wall ms (x K); 'node' figures are / K")
    for name, st in r.get("periods", {}).items():
        say(f"period {name:16s} {gap_summary(st)}; node mean {st.get('node_mean_ms', 0):.2f} ms")
    for name, st in r.get("periods_flood", {}).items():
        say(f"during the flood: {name:16s} {gap_summary(st)}")
    for k, v in r["injection"].items():
        say(f"inject {k}: {v}")
    say(f"E2EErrors after injection {r['e2e_after_inject']}, at the end {r['e2e_at_end']}")
    for s in r["summaries"].values():
        say(f"  {s}")
    FIGURES["circuit"] = {
        "wall_s": r["scenario_wall_s"],
        "nodes_up_s": r["nodes_up_s"],
        "score": sc,
        "final_state": r["final_state"],
        "overruns": r["overruns_at_end"],
        "periods": {
            n: {k: (round(v, 3) if isinstance(v, float) else v) for k, v in st.items()}
            for n, st in r.get("periods", {}).items()
        },
        "periods_flood": r.get("periods_flood"),
        "injection": {k: v for k, v in r["injection"].items() if k != "baseline"},
        "e2e_after_inject": r["e2e_after_inject"],
        "e2e_at_end": r["e2e_at_end"],
        "summaries": r["summaries"],
        "cpu_s": r["cpu_s"],
        "top": r.get("top", "").splitlines()[:4],
    }


@pytest.mark.timeout(2400)  # the first test of the module runs the circuit fixture
def test_nodes_use_kernel_filters_and_the_broadcast_manager(circuit: dict[str, Any]) -> None:
    fil = circuit["rcvlist_fil"]
    say(f"\n/proc/net/can/rcvlist_fil with both nodes up:\n{fil}")
    # 11-bit filters (mask 0x7FF plus CAN_EFF_FLAG: extended frames do not match) for exactly
    # the ids each node consumes: controller 010 030 031 040, plant 020 710.
    rows = {ln.split()[1] for ln in fil.splitlines() if ln.strip().startswith("vcan0")}
    assert {"010", "020", "030", "031", "040", "710"} <= rows, fil
    assert "800007ff" in fil
    ops = circuit["bcm_ops"]
    say(f"/proc/net/can-bcm while RUNNING: {ops}")
    # The supervisor's DriveCommand: one tx_op of 16 frames (the E2E counter cycle), every
    # 20 ms x K (the kernel prints t2 in microseconds).
    t2 = f"t2={round(20000 * circuit['k'])} "
    assert any("[16]" in t and t2 in t for t in ops.values()), (t2, ops)


def test_circuit_runs_k_times_slower_and_tracks(circuit: dict[str, Any]) -> None:
    assert all(v["exit_code"] == 0 for v in circuit["nodes"].values()), circuit["tails"]
    # The whole route, K times slower than real time, with no safety stop on the way:
    # ReferenceState from t=0 to the end of the trajectory and its hold, then
    # DISARMED/TRAJECTORY_DONE.
    assert circuit["final_state"] == ["DISARMED", "TRAJECTORY_DONE"], circuit["tails"]
    states = {s for _, s, _ in ctl_states(circuit["frames"])}
    assert "SAFE_STOP" not in states and "FAULT" not in states
    sc = circuit["score"]
    k = circuit["k"]
    t0, t1 = circuit["tracking_window"]
    assert sc["ref_time_end_s"] >= ROUTE_S  # node time (RefTime)
    assert ROUTE_S * k <= t1 - t0 <= (ROUTE_S + HOLD_S + 1.0) * k  # wall time: K times slower
    assert sc["samples"] >= 0.5 * (ROUTE_S + HOLD_S) / 0.010
    # Scored from SimTruth. The chair follows the circuit's path and ends where it ends:
    assert sc["path_rms_m"] <= 0.10, sc
    assert sc["end_position_error_m"] <= 0.10, sc
    assert sc["end_heading_error_rad"] <= 0.15, sc
    # The time-synchronous RMSE (SimTruth against the ReferenceState of the same instant),
    # with the host's bounds (tests/integration/test_two_process.py). The plant's physics
    # follow the wall clock even when the VM makes it miss activations (sim_plant.node
    # integrates every period since its last activation), so the chair cannot fall behind
    # the reference in time merely because the simulator was slow.
    enc = circuit["periods"]["WheelEncoders"]["mean_ms"]
    FIGURES["wheel_encoders_mean_period_ms"] = round(enc, 3)
    say(
        f"\nWheelEncoders every {enc:.2f} ms on average (DBC: 10 ms); time-synchronous RMSE "
        f"{sc['rmse_position_m']:.4f} m / {sc['rmse_heading_rad']:.4f} rad"
    )
    assert sc["rmse_position_m"] <= 0.05, sc
    assert sc["rmse_heading_rad"] <= 0.10, sc


def _gaps_the_watcher_saw(
    frames: list[Frame],
    stream: int,
    watcher: int,
    window: tuple[float, float],
    limit_s: float,
    period_s: float,
) -> tuple[list[tuple[float, float]], int]:
    """Gaps of ``stream`` longer than ``limit_s`` (wall) in ``window`` that the node
    watching it lived through: it sent a ``watcher`` frame (each tick sends one, every
    ``period_s``) when the data was older than ``limit_s`` plus half a tick (the margin for
    candump's timestamps against the node's own clock). Also how many
    longer gaps there were in all. A gap with the watcher silent from ``limit_s`` on is
    the whole VM stalled: neither node ran, and the watcher found fresh data when it ran
    again. A gap the watcher lived through must have stopped it: the test rules it out."""
    t0, t1 = window
    ts = [f.ts for f in of_id(frames, stream, t0, t1)]
    wts = [f.ts for f in of_id(frames, watcher, t0, t1)]
    seen, longer = [], 0
    for a, b in itertools.pairwise(ts):
        if b - a < limit_s:
            continue
        longer += 1
        if any(a + limit_s + 0.5 * period_s < w < b for w in wts):
            seen.append((a, b))
    return seen, longer


def test_frame_periods_vs_dbc(circuit: dict[str, Any]) -> None:
    p = circuit["periods"]
    k = circuit["k"]
    # Wall-time periods from candump: the DBC cycle times x K.
    # Kernel-timed (broadcast manager, its period x K): DriveCommand holds 20 ms x K within
    # 10 % (the BCM re-arms its timer on expiry; under TCG each expiry comes a little late).
    d = p["DriveCommand"]
    assert abs(d["mean_ms"] - 20.0 * k) <= 2.0 * k, d
    assert d["worst_gap_ms"] < 1e3 * SAFETY["drive_timeout_s"] * k, d
    # User-space streams: no gap the watching node lived through reached its default
    # watchdog, x K (else it would have stopped, as it must; a gap in which the whole VM
    # stalled, the watcher silent too, is counted and printed), and the slower status
    # frames keep their DBC mean x K.
    frames, window, tick = circuit["frames"], circuit["tracking_window"], 0.010 * k
    watched = (
        ("WheelEncoders", ID_ENC, ID_MOTOR, SAFETY["encoder_timeout_s"] * k),
        ("ImuYawRate", ID_GYRO, ID_MOTOR, SAFETY["gyro_timeout_s"] * k),
        ("MotorCommand", ID_MOTOR, ID_ENC, PLANT_COMMAND_TIMEOUT_S * k),
    )
    for name, can_id, watcher, limit in watched:
        seen, longer = _gaps_the_watcher_saw(frames, can_id, watcher, window, limit, tick)
        say(f"{name}: {longer} gap(s) over {limit * 1e3:.0f} ms, all whole-VM stalls: {not seen}")
        FIGURES[f"{name}_gaps_over_watchdog"] = longer
        assert not seen, (name, seen, p[name])
    for name in ("ControllerStatus", "PlantStatus"):
        assert abs(p[name]["mean_ms"] - 100.0 * k) <= 10.0 * k, (name, p[name])
    assert abs(p["TrackingState"]["mean_ms"] - 50.0 * k) <= 5.0 * k, p["TrackingState"]
    # The 10 ms streams: a node that cannot start an activation in time loses it (counted as
    # an overrun, ControllerStatus.Overruns) and stays on its 10 ms x K grid, so it never
    # sends faster than the DBC cycle on average; how much slower is the VM's figure.
    lost = {}
    for name in ("MotorCommand", "WheelEncoders", "ImuYawRate", "SimTruth", "ReferenceState"):
        assert p[name]["mean_ms"] >= (10.0 - 0.2) * k, (name, p[name])
        lost[name] = round(1.0 - 10.0 * k / p[name]["mean_ms"], 3)
    say(f"\nshare of 10 ms activations lost in the VM: {lost}")
    FIGURES["lost_activation_share"] = lost


@pytest.mark.timeout(900)
def test_candump_log_decodes_with_cantools(circuit: dict[str, Any]) -> None:
    log = Path(circuit["out"]) / "candump-L.log"
    dbc = REPO / "dbc" / "afc_wheelchair.dbc"
    t0 = time.monotonic()
    with log.open("rb") as f:
        res = subprocess.run(
            [*_cantools(), "decode", "--single-line", str(dbc)],
            stdin=f,
            capture_output=True,
            timeout=800,
            check=False,
        )
    took = time.monotonic() - t0
    assert res.returncode == 0, res.stderr[-2000:]
    lines = res.stdout.decode(errors="replace").splitlines()
    names: Counter[str] = Counter()
    unknown: Counter[str] = Counter()
    wrong_size: Counter[str] = Counter()
    for ln in lines:
        head, _, tail = ln.partition(" :: ")
        frame_id = head.split()[-1].split("#")[0] if head.split() else ""
        if tail.startswith("Unknown frame id"):
            unknown[frame_id] += 1
        elif tail.startswith("Wrong data size"):
            wrong_size[frame_id] += 1
        else:
            names[tail.split("(", 1)[0]] += 1
    say(
        f"\ncantools decode of {len(lines)} lines in {took:.1f} s: {dict(names)}; not in the "
        f"DBC: {dict(unknown)}; wrong size: {dict(wrong_size)}"
    )
    FIGURES["cantools_decode"] = {
        "lines": len(lines),
        "s": round(took, 1),
        "messages": dict(names),
        "unknown": dict(unknown),
        "wrong_size": dict(wrong_size),
    }
    assert len(lines) == len(log.read_text(errors="replace").splitlines())
    # Every frame on a DBC id decodes. The only ids that do not are the ones the TESTER made
    # up (the recorders' probe 7FF, the injected 7A1 and 123, the flood 7A0), and the only
    # frames of the wrong size are the injected ones (3 + 1 remote DriveCommand, 3
    # MotorCommand). Note: cantools decodes the extended frame 00000010 as DriveCommand (it
    # does not look at the IDE bit); the nodes' kernel filters drop it.
    assert set(unknown) <= {"7FF", "7A1", "123", f"{FLOOD_ID:03X}"}, unknown
    assert unknown[f"{FLOOD_ID:03X}"] == FLOOD_N
    assert wrong_size == {"010": 4, "020": 3}, wrong_size
    for name in CYCLIC:
        assert names[name] > 0, name
    assert sum(names.values()) + sum(unknown.values()) + sum(wrong_size.values()) == len(lines)


def _cantools() -> list[str]:
    exe = Path(sys.executable).with_name("cantools")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "cantools"]


def test_injected_frames_are_rejected_counted_and_never_move_the_chair(
    circuit: dict[str, Any],
) -> None:
    inj = circuit["injection"]
    assert inj["baseline"] == (0, 0), inj["baseline"]
    exact = {
        "unknown ids": (0, 0),
        "DriveCommand wrong CRC": (5, 0),
        "DriveCommand wrong length": (3, 0),
        "DriveCommand remote frame": (1, 0),
        "DriveCommand seed (valid, accepted)": (0, 0),
        "DriveCommand replayed x3": (3, 0),
        "MotorCommand wrong CRC": (0, 5),
        "MotorCommand wrong length": (0, 3),
    }
    m, frames, k = circuit["marks"], circuit["frames"], circuit["k"]
    # The plant's counters (the controller's +1 MotorCommand counter) are exact; the
    # controller's may in addition count what a late plant caused (late_sensor_frames).
    prev_t = m["inject start"]
    for name, (e2e, cmd) in exact.items():
        t = m[f"sent {name}"]
        # up to the status frame the delta was read from (_counts: +0.25 s, +2 periods)
        late = late_sensor_frames(frames, prev_t, t + 0.45 * k, MAX_DELTA_COUNTER, 0.010 * k)
        prev_t = t
        got = (inj[name]["controller_e2e_delta"], inj[name]["plant_command_errors_delta"])
        assert got[1] == cmd, (name, got)
        assert e2e <= got[0] <= e2e + late, (name, got, late)
    rep = inj["MotorCommand replayed x3"]
    assert rep["controller_e2e_delta"] == 0
    assert 1 <= rep["plant_command_errors_delta"] <= 6, rep
    # While the forged frames came: the controller never armed and only braked, the plant's
    # driver never left BRAKED, and the chair did not move by one SimTruth LSB (10 um).
    t0, t1 = m["inject start"], m["inject end"] + 0.5 * k
    assert {s for _, s, _ in ctl_states(frames, t0, t1)} == {"DISARMED"}
    forged = frozenset(f for step in inj.values() if isinstance(step, dict) for f in step["frames"])
    assert set(motor_modes(frames, t0, t1, exclude=forged)) == {MODE_BRAKE}
    assert {int(raw(f)["DriverState"]) for f in of_id(frames, ID_PLANT_STATUS, t0, t1)} == {3}
    assert displacement(frames, t0, t1) < 1e-5
    # The E2E counter cycle the kernel sends afterwards follows the seed in sequence: not one
    # more rejected frame during the whole run.
    after = circuit["e2e_after_inject"]
    late = late_sensor_frames(frames, m["inject end"], math.inf, MAX_DELTA_COUNTER, 0.010 * k)
    say(f"\nsensor frames later than the E2E window after the injection: {late}")
    FIGURES["late_sensor_frames_after_injection"] = late
    assert 12 <= after <= 12 + late_sensor_frames(frames, m["inject start"], m["inject end"],
                                                  MAX_DELTA_COUNTER, 0.010 * k)  # fmt: skip
    assert after <= circuit["e2e_at_end"] <= after + late


def test_cangen_flood_does_not_stop_the_loop(circuit: dict[str, Any]) -> None:
    assert circuit["cangen_rc"] == 0, circuit["cangen_err"]
    m, frames, k = circuit["marks"], circuit["frames"], circuit["k"]
    flood = of_id(frames, FLOOD_ID)
    assert len(flood) == FLOOD_N
    t0, t1 = flood[0].ts, flood[-1].ts
    say(f"\ncangen flood: {FLOOD_N} frames in {t1 - t0:.2f} s")
    FIGURES["flood_s"] = round(t1 - t0, 2)
    # The controller kept RUNNING through it and the plant kept getting commands.
    assert {s for _, s, _ in ctl_states(frames, t0, t1 + 0.5 * k)} == {"RUNNING"}
    assert set(motor_modes(frames, t0, t1)) == {MODE_VOLTAGE}
    fp = circuit["periods_flood"]
    window, tick = (t0, t1 + 0.5), 0.010 * k
    for can_id, watcher, limit in (
        (ID_MOTOR, ID_ENC, PLANT_COMMAND_TIMEOUT_S * k),
        (ID_ENC, ID_MOTOR, SAFETY["encoder_timeout_s"] * k),
    ):
        seen, _ = _gaps_the_watcher_saw(frames, can_id, watcher, window, limit, tick)
        assert not seen, (hex(can_id), seen, fp)
    assert m["flood end"] < m["stopped"]


# =========================================================================== scenario 2
def _drive(rig: Rig, seconds: float) -> None:
    rig.mon.settle(rig.s(seconds))
    s = rig.mon.last_ctl()
    assert s is not None and s.state is NodeState.RUNNING, f"not RUNNING: {s}\n{rig.tails()}"


def _rearm(rig: Rig, tag: str) -> None:
    """A new supervisor: SIGINT the old one (it sends a stop request), start another, which
    streams the run request released, then pressed (--arm-after)."""
    for p in rig.live("afc-supervisor"):
        p.stop()
    rig.mark(f"rearm {tag}")
    rig.start_supervisor()


@pytest.fixture(scope="module")
def kills(
    tmp_path_factory: pytest.TempPathFactory, can_utils_session: None, time_scale: float
) -> dict[str, Any]:
    # A stall-voided run shows as a failed _drive/wait_ctl inside the Rig (Rig.__exit__).
    return run_scenario(
        "the kills", lambda n: _kills(_out_dir(tmp_path_factory, f"kills{n}"), time_scale)
    )


def _kills(out: Path, time_scale: float) -> dict[str, Any]:
    r: dict[str, Any] = {"out": str(out), "k": time_scale}
    t_begin = time.monotonic()
    with Rig(out, time_scale) as rig:
        rig.start_plant()
        ctl = rig.start_controller()
        rig.wait_ctl(NodeState.DISARMED, NODE_START_TIMEOUT_S)
        rig.wait_plant(lambda _p: True, NODE_START_TIMEOUT_S, rig.marks["recording"], "status")
        rig.realtime()
        rig.start_supervisor()
        rig.wait_ctl(NodeState.RUNNING, NODE_START_TIMEOUT_S)
        _drive(rig, 3.0)

        # (e) kill -9 of the controller while it drives.
        t_kill = rig.kill9(ctl)
        rig.wait_plant(
            lambda p: p.driver_state == STATE_TIMEOUT_STOP,
            rig.s(10.0),
            t_kill,
            "COMMAND_TIMEOUT_STOP",
        )
        rig.mon.settle(rig.s(2.5))  # the chair coasts to a stop under the driver's brake
        rig.mon.new_sender("ControllerStatus")
        ctl2 = rig.start_controller()
        rig.wait_ctl(NodeState.DISARMED, NODE_START_TIMEOUT_S, since=ctl2.started)
        rig.realtime()
        rig.mark("controller#2 disarmed")
        rig.mon.settle(rig.s(2.0))  # the run switch is still held: it must not arm
        rig.mark("controller#2 held")
        _rearm(rig, "1")
        rig.wait_ctl(NodeState.RUNNING, NODE_START_TIMEOUT_S, since=rig.marks["rearm 1"])
        rig.mark("controller#2 running")
        _drive(rig, 3.0)

        # (f) kill -9 of the plant while the chair drives.
        plant = rig.live("afc-sim-plant")[0]
        t_kill = rig.kill9(plant)
        rig.wait_ctl(NodeState.SAFE_STOP, rig.s(10.0), since=t_kill)
        rig.mark("plant dead: safe stop")
        # A re-arm without data: release and press, with the plant still dead.
        _rearm(rig, "2 (plant dead)")
        sup = rig.live("afc-supervisor")[-1]
        ok = rig.mon.wait(_supervisor_streaming, NODE_START_TIMEOUT_S)
        r["rearm_without_data_supervisor_up"] = ok
        rig.mon.settle(rig.s(2.0 + 1.0))  # past --arm-after: released, then pressed
        rig.mark("rearm without data done")
        rest = truth_pose(next(f for f in reversed(rig.recorded()) if f.can_id == ID_TRUTH))
        r["rest_pose"] = rest
        rig.mon.new_sender("PlantStatus")
        plant2 = rig.start_plant(start=rest)
        rig.wait_plant(lambda _p: True, NODE_START_TIMEOUT_S, plant2.started, "a status frame")
        rig.realtime()
        rig.mark("plant#2 up")
        rig.mon.settle(rig.s(2.0))  # valid data again, the run switch still held: SAFE_STOP stays
        rig.mark("plant#2 held")
        _rearm(rig, "3")
        rig.wait_ctl(NodeState.DISARMED, NODE_START_TIMEOUT_S, since=rig.marks["rearm 3"])
        rig.mark("disarmed after rearm 3")
        rig.wait_ctl(NodeState.RUNNING, rig.s(30.0), since=rig.marks["rearm 3"])
        rig.mark("running after rearm 3")
        _drive(rig, 3.0)
        rig.mark("end")
        r["cpu_s"] = rig.cpu()
        r["supervisor_pid_rearm2"] = sup.pid
        rig.stop_all()
        r["nodes"] = rig.node_report()
        r["summaries"] = rig.summaries()
        r["tails"] = rig.tails()
    r["marks"] = rig.marks
    r["scenario_wall_s"] = round(time.monotonic() - t_begin, 1)
    frames = parse_candump_log(rig.log_path)
    r["frames"] = frames
    _analyse_kills(r, frames, time_scale)
    _keep(out, {k: v for k, v in r.items() if k != "frames"})
    return r


def _supervisor_streaming() -> bool:
    """A broadcast-manager op of 16 frames: a supervisor's DriveCommand cycle is on the bus."""
    return any("[16]" in t for t in bcm_ops().values())


def _node_speed(frames: list[Frame], t: float, scale: float) -> float:
    """Chair speed in node time (m per node second) over the 0.2 node seconds before t."""
    return speed_at(frames, t, 0.2 * scale) * scale


def _analyse_kills(r: dict[str, Any], frames: list[Frame], scale: float) -> None:
    m = r["marks"]
    a: dict[str, Any] = {}
    # (e) from the controller's last MotorCommand to the plant's timeout stop and standstill.
    k = m["kill -9 afc-controller"]
    # The controller's last frame: the last MotorCommand before the restart (a frame may
    # still go out between the TESTER's mark and the SIGKILL landing).
    last_cmd = of_id(frames, ID_MOTOR, -math.inf, m["start afc-controller#2"])[-1]
    a["last_command_mode"] = int(raw(last_cmd)["Mode"])
    a["speed_at_kill_mps"] = _node_speed(frames, last_cmd.ts, scale)
    a["last_command_after_kill_mark_s"] = last_cmd.ts - k
    st = [
        f
        for f in of_id(frames, ID_PLANT_STATUS, last_cmd.ts, m["start afc-controller#2"])
        if int(raw(f)["DriverState"]) == STATE_TIMEOUT_STOP
    ]
    a["plant_timeout_status_after_s"] = st[0].ts - last_cmd.ts if st else None
    still = standstill_since(frames, last_cmd.ts, m["start afc-controller#2"])
    a["standstill_after_s"] = still - last_cmd.ts if still is not None else None
    # The restarted controller, run switch held: states, commands, chair.
    t0, t1 = m["start afc-controller#2"], m["controller#2 held"]
    a["ctl2_states_held"] = sorted({s for _, s, _ in ctl_states(frames, t0, t1)})
    a["ctl2_modes_held"] = sorted(set(motor_modes(frames, t0, t1)))
    a["ctl2_motor_commands_held"] = len(of_id(frames, ID_MOTOR, t0, t1))
    a["ctl2_displacement_held_m"] = displacement(
        frames, m["kill -9 afc-controller"] + 2.0 * scale, t1
    )
    a["ctl2_moved_after_rearm_m"] = displacement(
        frames, m["controller#2 running"], m["kill -9 afc-sim-plant"]
    )
    # (f) from the plant's last WheelEncoders to the controller's SAFE_STOP and first BRAKE.
    k = m["kill -9 afc-sim-plant"]
    last_enc = of_id(frames, ID_ENC, -math.inf, k)[-1]
    a["speed_at_plant_kill_mps"] = _node_speed(frames, last_enc.ts, scale)
    stops = [
        (ts, s, why) for ts, s, why in ctl_states(frames, last_enc.ts, math.inf) if s == "SAFE_STOP"
    ]
    a["safe_stop_reason"] = stops[0][2] if stops else None
    a["safe_stop_status_after_s"] = stops[0][0] - last_enc.ts if stops else None
    brakes = [f for f in of_id(frames, ID_MOTOR, last_enc.ts) if int(raw(f)["Mode"]) == MODE_BRAKE]
    a["first_brake_after_s"] = brakes[0].ts - last_enc.ts if brakes else None
    a["voltage_commands_after_first_brake"] = sum(
        1
        for mode in motor_modes(frames, brakes[0].ts if brakes else math.inf, m["rearm 3"])
        if mode != MODE_BRAKE
    )
    t0, t1 = m["plant dead: safe stop"], m["rearm 3"]
    a["states_until_rearm3"] = sorted({s for _, s, _ in ctl_states(frames, t0, t1)})
    a["modes_until_rearm3"] = sorted(set(motor_modes(frames, t0, t1)))
    a["plant2_displacement_held_m"] = displacement(frames, m["plant#2 up"], t1)
    seq = [s for _, s, _ in ctl_states(frames, m["rearm 3"], m["end"])]
    a["states_after_rearm3"] = [s for i, s in enumerate(seq) if i == 0 or s != seq[i - 1]]
    a["plant2_moved_after_rearm_m"] = displacement(frames, m["running after rearm 3"], m["end"])
    a["restart_pose"] = r["rest_pose"]
    p2 = of_id(frames, ID_TRUTH, m["start afc-sim-plant#2"])
    a["plant2_first_truth"] = truth_pose(p2[0]) if p2 else None
    a["controller_status_frames_seen"] = len(of_id(frames, ID_CTL_STATUS))
    r["analysis"] = a
    say(f"\n--- kill scenario (time scale K = {scale:g}): {r['scenario_wall_s']} s wall")
    for key, v in a.items():
        say(f"  {key}: {v}")
    for s in r["summaries"].values():
        say(f"  {s}")
    FIGURES["kills"] = {
        "wall_s": r["scenario_wall_s"],
        "k": scale,
        **a,
        "summaries": r["summaries"],
    }


@pytest.mark.timeout(2400)  # the first test that needs it runs the kills fixture
def test_controller_kill9_plant_stops_by_its_own_timeout(kills: dict[str, Any]) -> None:
    a, k = kills["analysis"], kills["k"]
    assert a["last_command_mode"] == MODE_VOLTAGE  # killed while driving
    assert a["speed_at_kill_mps"] > 0.05
    assert a["last_command_after_kill_mark_s"] <= SLACK_S  # the kill took at once
    # The plant brakes on its own default watchdog, 50 ms x K: not before it (it counts from
    # the drain of the last command, which is after its send), and within it plus one plant
    # tick (10 ms) and one PlantStatus period (100 ms), all x K, plus the slack.
    t = a["plant_timeout_status_after_s"]
    assert t is not None
    assert 0.050 * k - 0.005 <= t <= (0.050 + 0.010 + 0.100) * k + SLACK_S, t
    assert a["standstill_after_s"] is not None
    assert a["standstill_after_s"] <= t + 2.0 * k


def test_restarted_controller_does_not_move_until_rearmed(kills: dict[str, Any]) -> None:
    a = kills["analysis"]
    assert a["ctl2_states_held"] in (["DISARMED"], ["DISARMED", "INIT"]), a
    assert a["ctl2_modes_held"] == [MODE_BRAKE]
    assert a["ctl2_motor_commands_held"] > 50
    assert a["ctl2_displacement_held_m"] < 1e-5
    assert a["ctl2_moved_after_rearm_m"] > 0.05


def test_plant_kill9_controller_safe_stops(kills: dict[str, Any]) -> None:
    a, k = kills["analysis"], kills["k"]
    assert a["speed_at_plant_kill_mps"] > 0.05
    assert a["safe_stop_reason"] in ("ENCODER_STALE", "GYRO_STALE"), a
    # Found by the default sensor watchdog, 30 ms x K: not before it, and within it plus two
    # control ticks (20 ms) x K, plus the slack; the status frame (every 100 ms x K) may
    # add one period.
    fb = a["first_brake_after_s"]
    assert fb is not None
    assert 0.030 * k - 0.005 <= fb <= (0.030 + 0.020) * k + SLACK_S, fb
    assert a["safe_stop_status_after_s"] <= fb + 0.100 * k + SLACK_S
    assert a["voltage_commands_after_first_brake"] == 0


def test_plant_restart_no_motion_until_valid_data_and_rearm(kills: dict[str, Any]) -> None:
    a = kills["analysis"]
    assert kills["rearm_without_data_supervisor_up"]
    # Re-armed with the plant dead, then the plant back with the switch still held: latched.
    assert a["states_until_rearm3"] == ["SAFE_STOP"], a
    assert a["modes_until_rearm3"] == [MODE_BRAKE]
    assert a["plant2_displacement_held_m"] < 1e-5
    # The restarted plant starts where the chair stood.
    assert a["plant2_first_truth"] is not None
    assert math.dist(a["plant2_first_truth"][:2], a["restart_pose"][:2]) < 1e-3
    # Then a re-arm with valid data: released (DISARMED), pressed (RUNNING), and it drives.
    assert a["states_after_rearm3"][:3] == ["SAFE_STOP", "DISARMED", "RUNNING"], a
    assert a["plant2_moved_after_rearm_m"] > 0.02
    # Killed nodes report -9; every node the runner stopped exited 0 on SIGINT.
    codes = {n: v["exit_code"] for n, v in kills["nodes"].items()}
    assert codes["afc-controller"] == -9 and codes["afc-sim-plant"] == -9, codes
    assert all(c == 0 for n, c in codes.items() if n not in ("afc-controller", "afc-sim-plant"))


def test_tier_runs_the_default_configuration_scaled(circuit: dict[str, Any]) -> None:
    # The safety timing this module's bounds rely on is the documented default, and the
    # nodes are given nothing else (no --config, no --command-timeout): only --time-scale
    # (and the controller its route, a waypoints file).
    from afc_embedded.config import ControllerConfig
    from sim_plant.cli import build_parser

    s = ControllerConfig().safety
    assert (s.encoder_timeout_s, s.gyro_timeout_s, s.drive_timeout_s) == (
        SAFETY["encoder_timeout_s"],
        SAFETY["gyro_timeout_s"],
        SAFETY["drive_timeout_s"],
    )
    assert s.overrun_budget == OVERRUN_BUDGET
    assert s.e2e_max_delta_counter == MAX_DELTA_COUNTER
    assert build_parser().parse_args([]).command_timeout == PLANT_COMMAND_TIMEOUT_S
    for name, node in circuit["nodes"].items():
        argv = node["argv"]
        assert "--config" not in argv and "--command-timeout" not in argv, (name, argv)
        assert not {"--rate", "--outer-rate", "--controller"} & set(argv), (name, argv)
        assert argv[argv.index("--time-scale") + 1] == f"{circuit['k']:g}", (name, argv)
