"""Helpers of the socketcan node tier: node processes, can-utils, a bus monitor, log analysis.

Used by ``tests/socketcan/test_nodes_on_vcan.py``. Everything the tests judge comes from the
bus: the nodes run as their console scripts' ``main(argv)`` (``afc-sim-plant``,
``afc-controller``, ``afc-supervisor --periodic kernel``), each in its own process forked from
the TESTER (``forked.py``), on ``vcan0``, ``candump`` (Debian's can-utils) records
the traffic, and the TESTER (this process) reads only ControllerStatus and PlantStatus live,
through a kernel-filtered python-can socket, to sequence the scenario. Tracking, frame periods
and stop times are computed afterwards from the candump recordings.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import re
import shutil
import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, TypeVar, cast

import can
import cantools
from cantools.database.can import Database

from afc_embedded.planning.trajectory import Trajectory
from afc_embedded.protocol.codec import WheelchairCodec, default_dbc_location
from afc_embedded.runtime.lifecycle import NodeState, StopReason
from afc_embedded.runtime.scorer import TruthScorer
from tests.cli_helpers import script_argv
from tests.integration.two_process_runner import _die_with_parent, cpu_seconds, period_stats
from tests.socketcan.forked import ForkedNode, fork_node
from tests.socketcan.stall_watch import MIN_GAP_S

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
CHANNEL = "vcan0"
SUPERVISOR_ARM_AFTER_S = 1.0  # node time (x K in wall time)
NODES = ("afc-sim-plant", "afc-controller")
RT_PRIORITY = 20  # SCHED_FIFO priority of the nodes once they are up
STATE_TIMEOUT_STOP = 1  # PlantStatus.DriverState COMMAND_TIMEOUT_STOP
MODE_BRAKE, MODE_VOLTAGE = 0, 1
# Start-up of a Python node in the VM: 5-7 s per heavy import, two or three nodes at once,
# several times that on a busy host.
NODE_START_TIMEOUT_S = 300.0

ID_DRIVE, ID_MOTOR, ID_ENC, ID_GYRO = 0x010, 0x020, 0x030, 0x031
ID_PLANT_STATUS, ID_CTL_STATUS, ID_TRACKING, ID_REF, ID_TRUTH = 0x040, 0x041, 0x100, 0x120, 0x700


# --------------------------------------------------------------------------- frames on file
@dataclass(frozen=True, slots=True)
class Frame:
    ts: float  # kernel receive time of candump's socket (CLOCK_REALTIME), s
    can_id: int
    data: bytes
    line: str  # as candump printed it (-L: replayable by cansend after the interface)


_LOG_RE = re.compile(r"^\((\d+\.\d+)\)\s+(\S+)\s+([0-9A-Fa-f]{1,8})#([0-9A-Fa-f]*)\s*$")


def parse_candump_log(path: Path) -> list[Frame]:
    """A ``candump -L`` file: ``(1700000000.123456) vcan0 030#4B01...``. Remote/error frames
    and lines that are not frames are skipped."""
    out: list[Frame] = []
    for line in path.read_text(errors="replace").splitlines():
        m = _LOG_RE.match(line)
        if m:
            out.append(Frame(float(m[1]), int(m[3], 16), bytes.fromhex(m[4]), line))
    return out


def frame_text(can_id: int, data: bytes) -> str:
    """cansend's ``ID#DATA`` for a standard frame."""
    return f"{can_id:03X}#{data.hex().upper()}"


_DB: Database | None = None


def dbc() -> Database:
    """The project's DBC as cantools loads it (no E2E: for reading a recording)."""
    global _DB  # noqa: PLW0603
    if _DB is None:
        _DB = cast(Database, cantools.database.load_file(default_dbc_location()))
    return _DB


def raw(frame: Frame) -> dict[str, Any]:
    """Signals of one recorded frame, decoded by cantools from the DBC alone."""
    return dict(
        cast(dict[str, Any], dbc().decode_message(frame.can_id, frame.data, decode_choices=False))
    )


def of_id(
    frames: Sequence[Frame], can_id: int, t0: float = -math.inf, t1: float = math.inf
) -> list[Frame]:
    return [f for f in frames if f.can_id == can_id and t0 <= f.ts <= t1]


# --------------------------------------------------------------------------- analysis
def late_sensor_frames(
    frames: Sequence[Frame], t0: float, t1: float, max_delta_counter: int, cycle_s: float = 0.010
) -> int:
    """Sensor frames (WheelEncoders, ImuYawRate) in [t0, t1] that arrived more than the E2E
    window after the previous frame of their stream.

    The plant's E2E counters follow its 10 ms grid, so a plant that the VM makes late skips
    counter values. A jump the receiver's window (MaxDeltaCounter, widened per idle tick)
    covers is OK-SOME-LOST; only a frame later than ``max_delta_counter`` periods can be a
    counted WRONG-SEQUENCE (or alias). Each such frame causes at most one error: this is the
    bound on E2E errors that the VM, not an injected frame, can cause.
    """
    limit = (max_delta_counter - 0.5) * cycle_s  # half a period of send jitter
    n = 0
    for fid in (ID_ENC, ID_GYRO):
        stream = [f for f in frames if f.can_id == fid]
        for a, b in itertools.pairwise(stream):
            if t0 <= b.ts <= t1 and b.ts - a.ts > limit:
                n += 1
    return n


def periods(
    frames: Sequence[Frame], names: Sequence[str], t0: float, t1: float
) -> dict[str, dict[str, Any]]:
    """Per message: gaps between consecutive frames in [t0, t1] against GenMsgCycleTime."""
    codec = WheelchairCodec.from_dbc()
    out: dict[str, dict[str, Any]] = {}
    for name in names:
        fid = codec.frame_id(name)
        sel = of_id(frames, fid, t0, t1)
        if name == "TrackingState":  # two pages per cycle: time the POSE page
            sel = [f for f in sel if f.data[:1] == b"\x00"]
        nominal = codec.cycle_time_s(name)
        st = period_stats([f.ts for f in sel], nominal)
        st["dbc_ms"] = nominal * 1e3
        out[name] = st
    return out


def score(
    frames: Sequence[Frame],
    t0: float = -math.inf,
    t1: float = math.inf,
    route: Trajectory | None = None,
) -> dict[str, Any]:
    """TruthScorer (SimTruth against ReferenceState) over a recording, in bus order; the
    cross-track figures against ``route`` (default: the ARTEMIC circuit)."""
    codec = WheelchairCodec.from_dbc()
    wanted = {ID_TRUTH, ID_REF}
    msgs = [
        can.Message(timestamp=f.ts, arbitration_id=f.can_id, data=f.data, is_extended_id=False)
        for f in frames
        if f.can_id in wanted and t0 <= f.ts <= t1
    ]

    class Replay:
        def __init__(self) -> None:
            self._it = iter(msgs)

        def recv(self, timeout: float | None = None) -> can.Message | None:
            return next(self._it, None)

    scorer = TruthScorer(cast(can.BusABC, Replay()), codec)
    scorer.poll()
    r: dict[str, Any] = dict(scorer.log.rmse())
    r["samples"] = len(scorer.log.errors)
    r["ref_time_end_s"] = scorer.log.t_s[-1] if scorer.log.t_s else None
    if scorer.log.errors:
        r["max_position_error_m"] = max(math.hypot(e[0], e[1]) for e in scorer.log.errors)
        r.update(path_error(scorer.log.truth, route))
    return r


def path_error(
    truth: Sequence[tuple[float, float, float]], route: Trajectory | None = None
) -> dict[str, float]:
    """Cross-track error: distance of each scored SimTruth pose from the circuit's path (the
    planner's trajectory sampled every 5 ms), whatever the time. Unlike the time-synchronous
    RMSE it does not grow when the chair runs behind the reference's clock."""
    import numpy as np

    from afc_embedded.planning import builtin

    traj = route if route is not None else builtin("artemic")
    ts = np.arange(0.0, traj.duration_s, 0.005)
    path = np.array([(p.x_m, p.y_m) for p in (traj.sample(float(t)).pose for t in ts)])
    pts = np.array([(x, y) for x, y, _ in truth])
    d = np.empty(len(pts))
    for i in range(0, len(pts), 256):
        chunk = pts[i : i + 256]
        dist = np.hypot(path[None, :, 0] - chunk[:, None, 0], path[None, :, 1] - chunk[:, None, 1])
        d[i : i + 256] = dist.min(axis=1)
    end = traj.sample(traj.duration_s).pose
    x, y, phi = truth[-1]
    return {
        "path_rms_m": float(np.sqrt(np.mean(d**2))),
        "path_max_m": float(d.max()),
        "end_position_error_m": math.hypot(x - end.x_m, y - end.y_m),
        "end_heading_error_rad": abs(math.remainder(phi - end.phi_rad, math.tau)),
    }


def truth_pose(f: Frame) -> tuple[float, float, float]:
    s = raw(f)
    return float(s["TruthX"]), float(s["TruthY"]), float(s["TruthHeading"])


def displacement(frames: Sequence[Frame], t0: float, t1: float) -> float:
    """Largest distance of SimTruth in [t0, t1] from its first pose there (m)."""
    sel = of_id(frames, ID_TRUTH, t0, t1)
    if not sel:
        return math.nan
    x0, y0, _ = truth_pose(sel[0])
    return max(math.hypot(x - x0, y - y0) for x, y, _ in map(truth_pose, sel))


def standstill_since(
    frames: Sequence[Frame], t0: float, t1: float, tol_m: float = 5e-4, tol_rad: float = 1e-3
) -> float | None:
    """The first SimTruth time in [t0, t1] from which the pose stays within tol of its value
    at t1 (the chair stands still from then on); None if no SimTruth there."""
    sel = of_id(frames, ID_TRUTH, t0, t1)
    if not sel:
        return None
    xr, yr, pr = truth_pose(sel[-1])
    since = sel[-1].ts
    for f in reversed(sel):
        x, y, p = truth_pose(f)
        if math.hypot(x - xr, y - yr) > tol_m or abs(math.remainder(p - pr, math.tau)) > tol_rad:
            break
        since = f.ts
    return since


def speed_at(frames: Sequence[Frame], t: float, window_s: float = 0.2) -> float:
    """Chair speed from SimTruth over the window_s before t (m/s)."""
    sel = of_id(frames, ID_TRUTH, t - window_s, t)
    if len(sel) < 2:
        return math.nan
    (x0, y0, _), (x1, y1, _) = truth_pose(sel[0]), truth_pose(sel[-1])
    return math.hypot(x1 - x0, y1 - y0) / max(sel[-1].ts - sel[0].ts, 1e-9)


def ctl_states(
    frames: Sequence[Frame], t0: float = -math.inf, t1: float = math.inf
) -> list[tuple[float, str, str]]:
    return [
        (f.ts, NodeState(int(s["NodeState"])).name, StopReason(int(s["StopReason"])).name)
        for f in of_id(frames, ID_CTL_STATUS, t0, t1)
        for s in [raw(f)]
    ]


def motor_modes(
    frames: Sequence[Frame],
    t0: float = -math.inf,
    t1: float = math.inf,
    exclude: frozenset[str] = frozenset(),
) -> list[int]:
    """Mode of every MotorCommand in [t0, t1], less the frames the TESTER forged (by their
    ``ID#DATA``) and any of the wrong length."""
    return [
        int(raw(f)["Mode"])
        for f in of_id(frames, ID_MOTOR, t0, t1)
        if len(f.data) == 8 and f.line.split()[-1] not in exclude
    ]


def gap_summary(st: dict[str, Any]) -> str:
    if "mean_ms" not in st:
        return f"n={st.get('frames', 0)} (too few frames)"
    return (
        f"n={st['frames']} mean {st['mean_ms']:.2f} ms (DBC {st['dbc_ms']:.0f}) std "
        f"{st['std_ms']:.2f} min {st['min_ms']:.2f} p99 {st['p99_ms']:.2f} worst gap "
        f"{st['worst_gap_ms']:.1f} ms; gaps >1.5x {st['gaps_over_1_5x']}, >2x {st['gaps_over_2x']}"
    )


# --------------------------------------------------------------------------- stalls
# The stall witness (stall_watch.py): one per session, started by the conftest, at a
# SCHED_FIFO priority above the nodes', so that only a stall of the whole VM (or of the host
# under it) delays it.
STALL_WITNESS_PRIORITY = RT_PRIORITY + 10
STALL_LOG = Path("/tmp/afc-vcan-stalls.log")  # the VM's own /tmp
# What a node stops for when its inputs or its own ticks come too late: the reasons that a
# stall of the whole machine can cause. (A stuck encoder, a NaN, a stop request cannot.)
TIMING_REASONS = frozenset(
    {
        StopReason.DRIVE_COMMAND_LOST,
        StopReason.ENCODER_STALE,
        StopReason.GYRO_STALE,
        StopReason.OVERRUN,
        StopReason.DRIVE_LOST,
        StopReason.PLANT_FAULT,
    }
)
# A witnessed stall explains a timing trip when it is at least two control periods long
# (x K; a sensor watchdog of 3 periods trips on a stall of about 2 periods plus the one in
# flight) and ends at most STALL_BEFORE_TRIP_S x K before the stop shows on the bus (the
# longest of the timing watchdogs is the drives' 0.300 s heartbeat).
STALL_MIN_PERIODS = 2
CONTROL_PERIOD_S = 0.010
STALL_BEFORE_TRIP_S = 0.5
# How often a scenario may run: a run that a witnessed stall voided is repeated, with a new
# recording and new node processes; a run that fails otherwise fails at once.
SCENARIO_ATTEMPTS = 3
T = TypeVar("T")


def start_stall_witness() -> subprocess.Popen[bytes]:
    """Start the stall witness (``stall_watch.py``), writing to STALL_LOG; returns once it
    has written its header line."""
    path = STALL_LOG
    p = subprocess.Popen(
        [
            sys.executable,
            "-I",
            "-S",
            str(HERE / "stall_watch.py"),
            str(path),
            str(STALL_WITNESS_PRIORITY),
        ],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        preexec_fn=_die_with_parent,  # noqa: PLW1509
    )
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and p.poll() is None:
        with contextlib.suppress(OSError):
            if path.read_text().startswith("#"):
                break
        time.sleep(0.1)
    return p


def vm_stalls(
    t0: float = -math.inf, t1: float = math.inf, min_s: float = 0.0, path: Path | None = None
) -> list[tuple[float, float]]:
    """The witnessed stalls ``(end, length)`` in seconds, CLOCK_REALTIME, that ended in
    ``[t0, t1]`` and lasted at least ``min_s`` (from ``path``, by default STALL_LOG)."""
    try:
        lines = (path or STALL_LOG).read_text().splitlines()
    except OSError:
        return []
    out = []
    for ln in lines:
        if ln.startswith("#"):
            continue
        parts = ln.split()
        if len(parts) == 2:
            end, gap = float(parts[0]), float(parts[1])
            if t0 <= end <= t1 and gap >= min_s:
                out.append((end, gap))
    return out


def stall_summary(t0: float = -math.inf, t1: float = math.inf) -> str:
    st = vm_stalls(t0, t1)
    late = f"later than {MIN_GAP_S * 1000:.0f} ms"  # what the witness logs at all
    if not st:
        return f"the stall witness saw no wake-up {late}"
    n100 = sum(1 for _, g in st if g >= 0.100)
    worst = max(g for _, g in st)
    return (
        f"the stall witness saw {len(st)} wake-ups {late}, {n100} of at least "
        f"100 ms, the longest {worst * 1000:.0f} ms"
    )


class VoidedByStallError(Exception):
    """A scenario's run that a stall of the whole VM explains: it says nothing about the
    nodes, and runs again (``run_scenario``)."""


def timing_trip_explained(
    frames: Sequence[Frame], k: float, t0: float = -math.inf, t1: float = math.inf
) -> str | None:
    """If the controller stopped on a timing reason in ``[t0, t1]`` right after a witnessed
    stall long enough to cause it, say so; otherwise None (no trip, or the nodes' own)."""
    min_s = STALL_MIN_PERIODS * CONTROL_PERIOD_S * k
    was = None
    for ts, state, reason in ctl_states(frames, t0, t1):
        entered = state == NodeState.SAFE_STOP.name and was != state
        was = state
        if not entered or StopReason[reason] not in TIMING_REASONS:
            continue
        st = vm_stalls(ts - STALL_BEFORE_TRIP_S * k, ts + 0.1, min_s)
        if not st:
            continue  # this trip is not the machine's; a later one may be
        end, gap = max(st, key=lambda s: s[1])
        return (
            f"SAFE_STOP/{reason} at {ts:.3f}, {ts - end:.3f} s after the VM stood still for "
            f"{gap * 1000:.0f} ms (>= {STALL_MIN_PERIODS} periods x K = {min_s * 1000:.0f} ms)"
        )
    return None


def run_scenario(what: str, attempt: Callable[[int], T]) -> T:
    """``attempt(n)`` for n = 1, 2, ...: the first run that is not voided by a witnessed
    stall (``VoidedByStallError``) counts; after SCENARIO_ATTEMPTS voided runs the scenario fails,
    naming each stall. Every void is printed (CI's output shows how often it happens)."""
    voids: list[str] = []
    for n in range(1, SCENARIO_ATTEMPTS + 1):
        try:
            return attempt(n)
        except VoidedByStallError as v:
            voids.append(str(v))
            print(f"\n*** {what}: run {n} voided by a stall of the VM: {v}", flush=True)
    raise AssertionError(f"{what}: all {SCENARIO_ATTEMPTS} runs voided by VM stalls: {voids}")


# --------------------------------------------------------------------------- processes
@dataclass
class Proc:
    name: str
    argv: list[str]
    popen: subprocess.Popen[bytes] | ForkedNode
    log_path: Path
    log_file: IO[bytes]
    started: float  # time.time()
    exit_code: int | None = None
    killed: bool = False
    policy: str = "SCHED_OTHER"  # set by Rig.realtime()

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None

    def signal(self, sig: signal.Signals) -> None:
        if self.alive():
            os.kill(self.popen.pid, sig)  # only ever our own child, by pid

    def stop(self, timeout_s: float = 20.0) -> int:
        """SIGINT (the node brakes and exits 0), SIGKILL if it does not go in time."""
        self.signal(signal.SIGINT)
        return self.wait(timeout_s)

    def wait(self, timeout_s: float) -> int:
        try:
            self.exit_code = self.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.killed = True
            self.popen.kill()
            self.exit_code = self.popen.wait()
        self.log_file.close()
        return self.exit_code

    def cpu_s(self) -> float | None:
        """User + system CPU seconds so far (None once the process is gone)."""
        return cpu_seconds(self.popen.pid) if self.alive() else None

    def text(self) -> str:
        with contextlib.suppress(OSError):
            return self.log_path.read_text(errors="replace")
        return ""

    def tail(self, n: int = 15) -> str:
        return "\n".join(f"    {ln}" for ln in self.text().splitlines()[-n:])


def spawn(name: str, argv: list[str], log_path: Path, script: str | None = None) -> Proc:
    """Start ``argv``; a node's console script ``script`` (with ``argv`` = its path and its
    arguments) is started as its ``main()`` in a forked child of the TESTER instead
    (``forked.py``: the same code and argv without 30-50 s of imports under TCG)."""
    f = log_path.open("wb")
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("MPLBACKEND", "Agg")
    p: subprocess.Popen[bytes] | ForkedNode
    if script is not None:
        p = fork_node(script, argv[1:], f, REPO, env)
    else:
        # preexec_fn is safe: the TESTER starts no threads. A dying TESTER takes its
        # children along.
        p = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=f,
            stderr=subprocess.STDOUT,
            env=env,
            cwd=str(REPO),
            preexec_fn=_die_with_parent,  # noqa: PLW1509
        )
    if name.startswith(("plant", "controller")):
        # The nodes under test get a larger CFS share than the TESTER, candump and pytest in
        # the slow VM (root there; ignored where not permitted).
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, p.pid, -10)
    return Proc(name, argv, p, log_path, f, time.time())


def cansend(frame: str, channel: str = CHANNEL) -> None:
    subprocess.run(["cansend", channel, frame], check=True, timeout=60, capture_output=True)


# --------------------------------------------------------------------------- the live view
@dataclass
class Status:
    ts: float
    state: NodeState
    reason: StopReason
    e2e_errors: int
    overruns: int


@dataclass
class PlantView:
    ts: float
    driver_state: int
    command_errors: int


class Monitor:
    """ControllerStatus and PlantStatus (10 Hz each), through kernel receive filters."""

    def __init__(self, channel: str) -> None:
        self.codec = WheelchairCodec.from_dbc()
        self.bus = can.Bus(
            interface="socketcan",
            channel=channel,
            can_filters=self.codec.receive_filters(["ControllerStatus", "PlantStatus"]),
        )
        self.ctl: list[Status] = []
        self.plant: list[PlantView] = []
        self.rejected = 0

    def poll(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            msg = self.bus.recv(timeout=max(0.0, left))
            if msg is None:
                return
            d = self.codec.decode(msg)
            if not d.accepted:
                self.rejected += 1
            elif d.name == "ControllerStatus":
                s = d.signals
                self.ctl.append(
                    Status(
                        msg.timestamp,
                        NodeState(int(s["NodeState"])),
                        StopReason(int(s["StopReason"])),
                        int(s["E2EErrors"]),
                        int(s["Overruns"]),
                    )
                )
            elif d.name == "PlantStatus":
                s = d.signals
                self.plant.append(
                    PlantView(msg.timestamp, int(s["DriverState"]), int(s["CommandErrors"]))
                )
            if left <= 0:
                return

    def new_sender(self, name: str) -> None:
        """A node was restarted: its E2E counter starts afresh."""
        self.codec.reset_receivers([name])

    def last_ctl(self, since: float = -math.inf) -> Status | None:
        sel = [s for s in self.ctl if s.ts >= since]
        return sel[-1] if sel else None

    def last_plant(self, since: float = -math.inf) -> PlantView | None:
        sel = [p for p in self.plant if p.ts >= since]
        return sel[-1] if sel else None

    def wait(self, pred: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not pred():
            if time.monotonic() >= deadline:
                return False
            self.poll(0.05)
        return True

    def settle(self, seconds: float) -> None:
        """Keep reading for this long (status frames queue in the socket meanwhile anyway)."""
        self.poll(seconds)

    def close(self) -> None:
        self.bus.shutdown()


# --------------------------------------------------------------------------- the rig
@dataclass
class Rig:
    """candump recorders, the monitor and the node processes of one scenario."""

    out: Path
    time_scale: float = 1.0  # --time-scale K of every node
    channel: str = CHANNEL
    procs: list[Proc] = field(default_factory=list)
    marks: dict[str, float] = field(default_factory=dict)
    monitor: Monitor | None = None
    _dumps: list[Proc] = field(default_factory=list)
    _count: dict[str, int] = field(default_factory=dict)

    # One recorder (candump -L: replayable, with kernel timestamps), writing to a file on
    # the VM's own /tmp (the shared working directory is 9p: writing there costs the VM much
    # CPU time). It is line-buffered (stdbuf), so the TESTER can read back what has been
    # captured so far (a frame to replay, the last pose).
    @property
    def log_path(self) -> Path:
        return self.out / "candump-L.log"

    def __enter__(self) -> Rig:
        self.out.mkdir(parents=True, exist_ok=True)
        stdbuf = shutil.which("stdbuf")
        pre = [stdbuf, "-oL"] if stdbuf else []
        f = self.log_path.open("wb")
        p = subprocess.Popen(
            [*pre, "candump", "-L", self.channel],
            stdin=subprocess.DEVNULL,
            stdout=f,
            stderr=subprocess.DEVNULL,
            preexec_fn=_die_with_parent,  # noqa: PLW1509
        )
        self._dumps.append(Proc("candump -L", p.args, p, self.log_path, f, time.time()))  # type: ignore[arg-type]
        self.monitor = Monitor(self.channel)
        # The recorder is bound once a probe frame (an id no node uses) shows in its file.
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            cansend("7FF#00", self.channel)
            time.sleep(0.2)
            if "7FF#00" in self.log_path.read_text():
                break
        else:
            raise RuntimeError("candump did not start recording within 60 s")
        self.mark("recording")
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *_: object) -> None:
        self.stop_all()
        if exc_type is not None and issubclass(exc_type, AssertionError):
            # A scenario that failed while it ran: void if a witnessed stall explains a trip.
            self.void_if_explained(self.marks.get("recording", -math.inf), time.time())

    def void_if_explained(self, t0: float, t1: float) -> None:
        """Raise VoidedByStallError if the controller stopped on a timing reason in ``[t0, t1]``
        right after a witnessed stall of the VM (``timing_trip_explained``)."""
        why = timing_trip_explained(parse_candump_log(self.log_path), self.time_scale, t0, t1)
        if why is not None:
            raise VoidedByStallError(why)

    @property
    def mon(self) -> Monitor:
        assert self.monitor is not None
        return self.monitor

    def mark(self, name: str) -> float:
        t = time.time()
        self.marks[name] = t
        return t

    def _start(self, name: str, args: list[str]) -> Proc:
        k = self._count.get(name, 0) + 1
        self._count[name] = k
        label = name if k == 1 else f"{name}#{k}"
        p = spawn(label, [*script_argv(name), *args], self.out / f"{label}.log", script=name)
        self.procs.append(p)
        self.mark(f"start {label}")
        return p

    def s(self, node_s: float) -> float:
        """Wall seconds of ``node_s`` seconds of node time (x K)."""
        return node_s * self.time_scale

    def _scale(self) -> list[str]:
        return ["--time-scale", f"{self.time_scale:g}"]

    def start_plant(
        self, start: tuple[float, float, float] | None = None, drive: str | None = None
    ) -> Proc:
        # The default command watchdog (50 ms, x K). A 2 ms RK4 sub-step (the coarsest that
        # resolves L/R; the model rejects more) halves the physics' cost in the slow VM.
        args = ["--bus", self.channel, "--substep", "0.002", *self._scale()]
        if drive is not None:
            args += ["--drive", drive]
        if start is not None:
            args += ["--start", ",".join(f"{v:.5f}" for v in start)]
        return self._start("afc-sim-plant", args)

    def start_controller(self, drive: str | None = None, route: Path | None = None) -> Proc:
        # The default configuration (no configuration file): no widened safety value. A
        # route (a waypoints file) replaces the default circuit, nothing else.
        args = ["--bus", self.channel, *self._scale()]
        if drive is not None:
            args += ["--drive", drive]
        if route is not None:
            args += ["--trajectory", "waypoints", "--waypoints", str(route)]
        return self._start("afc-controller", args)

    def start_supervisor(self) -> Proc:
        args = ["--bus", self.channel, "--periodic", "kernel", *self._scale()]
        args += ["--arm-after", str(SUPERVISOR_ARM_AFTER_S)]
        return self._start("afc-supervisor", args)

    def realtime(self) -> None:
        """Move every live plant and controller that is up to SCHED_FIFO (root in the VM).

        Called once a node is on the bus, never while it imports (a FIFO import would starve
        the rest of the VM for a minute). In the VM the nodes then win the vCPUs over
        candump, the TESTER and the cansend/cangen processes, as a controller on a chair
        would own its CPU; the host's own scheduling of the VM stays what it is.
        """
        for p in self.procs:
            if p.policy == "SCHED_OTHER" and p.alive() and p.name.startswith(NODES):
                try:
                    os.sched_setscheduler(p.pid, os.SCHED_FIFO, os.sched_param(RT_PRIORITY))
                    p.policy = f"SCHED_FIFO {RT_PRIORITY}"
                except OSError as e:
                    p.policy = f"SCHED_OTHER ({e.strerror})"

    def kill9(self, p: Proc) -> float:
        t = self.mark(f"kill -9 {p.name}")
        p.signal(signal.SIGKILL)
        p.wait(10.0)
        return t

    def live(self, name: str) -> list[Proc]:
        return [p for p in self.procs if p.name.split("#")[0] == name and p.alive()]

    def wait_ctl(
        self,
        state: NodeState,
        timeout_s: float,
        since: float = -math.inf,
        reason: StopReason | None = None,
    ) -> Status:
        def hit() -> bool:
            s = self.mon.last_ctl(since)
            return s is not None and s.state is state and (reason is None or s.reason is reason)

        if not self.mon.wait(hit, timeout_s):
            raise AssertionError(
                f"controller not {state.name}{'/' + reason.name if reason else ''} within "
                f"{timeout_s} s (last: {self.mon.last_ctl()})\n{self.tails()}"
            )
        s = self.mon.last_ctl(since)
        assert s is not None
        return s

    def wait_plant(
        self, pred: Callable[[PlantView], bool], timeout_s: float, since: float, what: str
    ) -> PlantView:
        def hit() -> bool:
            p = self.mon.last_plant(since)
            return p is not None and pred(p)

        if not self.mon.wait(hit, timeout_s):
            raise AssertionError(
                f"plant: {what} not seen within {timeout_s} s (last: {self.mon.last_plant()})"
                f"\n{self.tails()}"
            )
        p = self.mon.last_plant(since)
        assert p is not None
        return p

    def recorded(self) -> list[Frame]:
        """What candump -L has written so far (line-buffered: complete up to now)."""
        return parse_candump_log(self.log_path)

    def tails(self) -> str:
        return "\n".join(f"  {p.name} (pid {p.pid}):\n{p.tail()}" for p in self.procs)

    def stop_all(self) -> None:
        """The controller first (it brakes while the plant still listens), then the rest."""
        order = sorted(self.procs, key=lambda p: not p.name.startswith("afc-controller"))
        for p in order:
            if p.exit_code is None:
                p.stop(20.0)
        time.sleep(0.3)  # the last frames reach the recorders
        for d in self._dumps:
            if d.exit_code is None:
                d.stop(10.0)
        if self.monitor is not None:
            self.monitor.close()
            self.monitor = None

    def summaries(self) -> dict[str, str]:
        out = {}
        for p in self.procs:
            lines = [
                ln for ln in p.text().splitlines() if ln.startswith(p.name.split("#")[0] + ":")
            ]
            out[p.name] = lines[-1] if lines else ""
        return out

    def cpu(self) -> dict[str, float | None]:
        return {p.name: p.cpu_s() for p in [*self.procs, *self._dumps]}

    def node_report(self) -> dict[str, Any]:
        return {
            p.name: {
                "pid": p.pid,
                "exit_code": p.exit_code,
                "killed_by_runner": p.killed,
                "argv": p.argv,
                "policy": p.policy,
            }
            for p in self.procs
        }


def proc_net_can(name: str) -> str:
    with contextlib.suppress(OSError):
        return Path("/proc/net/can", name).read_text()
    return ""


def bcm_ops() -> dict[str, str]:
    d = Path("/proc/net/can-bcm")
    if not d.is_dir():
        return {}
    return {p.name: p.read_text() for p in d.iterdir()}


def fmt(x: float | None, unit: str = "s", digits: int = 3) -> str:
    return (
        "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f} {unit}"
    )


def pairwise_gaps(ts: Sequence[float]) -> list[float]:
    return [b - a for a, b in itertools.pairwise(ts)]


def mean_or_nan(xs: Sequence[float]) -> float:
    return statistics.fmean(xs) if xs else math.nan


def chunks(xs: Sequence[Frame], n: int) -> Iterator[Sequence[Frame]]:
    for i in range(0, len(xs), n):
        yield xs[i : i + n]
