"""The controller and a simulated ODrive / CiA 402 drive pair as separate processes on a
kernel ``vcan0`` (issue #10), recorded by ``candump`` (Debian's can-utils).

Per drive kind: ``afc-sim-plant --drive KIND`` and ``afc-controller --drive KIND`` start, then
an ``afc-supervisor`` arms the controller. Judged from the recording: until the supervisor
arms, no enable request is on the bus, the drives report not enabled and the chair does not
move; after arming the drives report enabled, their heartbeats stay fresh (no DRIVE_LOST) and
the chair moves; ``kill -9`` of the controller while driving makes the drives stop by
themselves, and stay stopped (latched): the ODrive axis watchdog falls to IDLE with
WATCHDOG_TIMER_EXPIRED, the CiA 402 heartbeat consumer goes to FAULT and sends EMCY 0x8130.

Timing, as in ``test_nodes_on_vcan.py``: every node runs the DEFAULT configuration (no
``--config``, the plant's default ``--command-timeout``) at the tier's time scale K
(``--time-scale K``, K measured in the VM for that drive kind's nodes by the session fixture
``drive_time_scale``, never below the tier's ``time_scale``), so every
expectation is the documented default stated literally, in node time, times K in wall time:
drive heartbeat timeout 0.300 s (DRIVE_LOST), drive enable timeout 0.500 s, the simulated
drive's own watchdog 0.050 s (the plant's default command timeout) checked per 10 ms plant
tick, ODrive heartbeat 100 ms, CiA 402 TPDO1 10 ms. Latencies measured from the recording get
``SLACK_S`` (0.3 s of wall time, not scaled: the VM's scheduling, not the nodes' timing).
The scenario is short in node time (2 s disarmed, 3 s driving, 2 s after the kill): its wall
time is K times that, plus the nodes' start-up.

Run through the VM (see docs/socketcan.md)::

    scripts/vcan-run --timeout 1500 -- .venv/bin/python -m pytest -m socketcan \
        tests/socketcan/test_drives_on_vcan.py -s -p no:cacheprovider
"""

from __future__ import annotations

import itertools
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from afc_embedded.runtime.lifecycle import NodeState
from tests.socketcan.vcan_runner import (
    ID_CTL_STATUS,
    NODE_START_TIMEOUT_S,
    Frame,
    Rig,
    ctl_states,
    displacement,
    of_id,
    parse_candump_log,
    run_scenario,
    stall_summary,
)

pytestmark = [pytest.mark.socketcan, pytest.mark.slow]

# The documented defaults (docs/drives.md), in node time: x K in wall time.
HEARTBEAT_TIMEOUT_S = 0.300  # [drive] heartbeat_timeout_s: older drive heartbeat = DRIVE_LOST
ENABLE_TIMEOUT_S = 0.500  # [drive] enable_timeout_s
DRIVE_WATCHDOG_S = 0.050  # afc-sim-plant's default --command-timeout (the drives' watchdog)
PLANT_TICK_S = 0.010  # the simulated drive checks its watchdog once per tick
SLACK_S = 0.3  # wall-time slack of latencies measured in the VM (scheduling, not scaled)
DISARMED_S, DRIVE_S, AFTER_KILL_S = 2.0, 3.0, 2.0  # node time of the scenario's phases

# Per kind, the frames as the drives' protocols define them (docs/drives.md; node ids are
# the defaults: ODrive 3, 4; CiA 402 1, 2).
ODRIVE_HEARTBEAT = (0x061, 0x081)  # Heartbeat (cmd 0x01): Axis_Error u32, Axis_State u8
ODRIVE_SET_STATE = (0x067, 0x087)  # Set_Axis_State (cmd 0x07)
ODRIVE_INPUT_VEL = (0x06D, 0x08D)  # Set_Input_Vel (cmd 0x0D): what feeds the axis watchdog
ODRIVE_CLOSED_LOOP, ODRIVE_IDLE = 8, 1
ODRIVE_WATCHDOG_EXPIRED = 0x0100_0000  # AxisError WATCHDOG_TIMER_EXPIRED
CIA_TPDO1 = (0x181, 0x182)  # statusword, position actual value (10 ms)
CIA_RPDO1 = (0x201, 0x202)  # controlword, target velocity
CIA_HEARTBEAT = (0x701, 0x702)  # the drives' heartbeats (100 ms)
CIA_EMCY = (0x081, 0x082)
CIA_CONTROLLER_HEARTBEAT = 0x77F  # node 127: what the drives' heartbeat consumers watch
STATUS_PERIOD_S = {"odrive": 0.100, "cia402": 0.010}  # the frame that shows the stop

FIGURES: dict[str, Any] = {}


def say(text: str) -> None:
    print(text, flush=True)


def _is_enable(kind: str, f: Frame) -> bool:
    if kind == "odrive":  # Set_Axis_State(CLOSED_LOOP_CONTROL)
        return f.can_id in ODRIVE_SET_STATE and len(f.data) >= 4 and f.data[0] == 8
    return f.can_id in CIA_RPDO1 and len(f.data) >= 1 and f.data[0] & 0x8F == 0x0F


def _status_ids(kind: str) -> tuple[int, int]:
    return ODRIVE_HEARTBEAT if kind == "odrive" else CIA_TPDO1


def _heartbeat_ids(kind: str) -> tuple[int, int]:
    return ODRIVE_HEARTBEAT if kind == "odrive" else CIA_HEARTBEAT


def _enabled(kind: str, f: Frame) -> bool:
    """One status frame (of _status_ids) says: the drive is enabled."""
    if kind == "odrive":
        return len(f.data) >= 5 and f.data[4] == ODRIVE_CLOSED_LOOP
    return len(f.data) >= 2 and (f.data[0] & 0x6F) == 0x27  # OPERATION ENABLED


def _stopped(kind: str, f: Frame) -> bool:
    """One status frame says: the drive stopped by its own watchdog (and latched it)."""
    if kind == "odrive":
        err = int.from_bytes(f.data[0:4], "little")
        return len(f.data) >= 5 and f.data[4] == ODRIVE_IDLE and bool(err & ODRIVE_WATCHDOG_EXPIRED)
    return len(f.data) >= 1 and (f.data[0] & 0x4F) == 0x08  # FAULT


def _wait_recorded(rig: Rig, pred: Callable[[Frame], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if any(pred(f) for f in rig.recorded()):
            return
        rig.mon.settle(1.0)
    raise AssertionError(f"{what} not recorded within {timeout_s} s\n{rig.tails()}")


def _worst_gap(frames: list[Frame], can_id: int, t0: float, t1: float) -> float:
    ts = [f.ts for f in of_id(frames, can_id, t0, t1)]
    edges = [t0, *ts, t1]
    return max(b - a for a, b in itertools.pairwise(edges))


def _run(kind: str, out: Path, k: float) -> dict[str, Any]:
    r: dict[str, Any] = {"kind": kind, "k": k}
    t_begin = time.monotonic()
    with Rig(out, k) as rig:
        rig.start_plant(drive=kind)
        ctl = rig.start_controller(drive=kind)
        rig.wait_ctl(NodeState.DISARMED, NODE_START_TIMEOUT_S)
        ids = _status_ids(kind)
        _wait_recorded(rig, lambda f: f.can_id in ids, NODE_START_TIMEOUT_S, "drive status")
        rig.realtime()
        r["nodes_up_s"] = round(time.monotonic() - t_begin, 1)
        rig.mark("disarmed")
        rig.mon.settle(rig.s(DISARMED_S))
        t_sup = rig.mark("supervisor")
        rig.start_supervisor()
        rig.wait_ctl(NodeState.RUNNING, NODE_START_TIMEOUT_S, since=t_sup)
        t_run = rig.mark("running")
        rig.mon.settle(rig.s(DRIVE_S))
        last = rig.mon.last_ctl()
        r["state_before_kill"] = [last.state.name, last.reason.name] if last else None
        t_kill = rig.kill9(ctl)
        rig.mon.settle(rig.s(AFTER_KILL_S))
        t_end = rig.mark("end")
        rig.stop_all()
        why = ("ERROR", "WARNING", "overrun", "implausible")
        r["controller_log"] = [ln for ln in ctl.text().splitlines() if any(w in ln for w in why)][
            -12:
        ]
        r["summaries"] = rig.summaries()
        r["tails"] = rig.tails()
    # A timing trip while the chair drives is unexpected: void if a witnessed stall explains it.
    rig.void_if_explained(t_run, t_kill)
    r["marks"] = rig.marks
    r["wall_s"] = round(time.monotonic() - t_begin, 1)
    r["stalls"] = stall_summary(t_run, t_kill)
    frames = parse_candump_log(rig.log_path)
    t_rec = rig.marks["recording"]

    # Before arming.
    before = [f for f in frames if t_rec <= f.ts < t_sup]
    r["enable_requests_before_arming"] = sum(1 for f in before if _is_enable(kind, f))
    st = [_enabled(kind, f) for f in before if f.can_id in ids]
    r["status_frames_before_arming"] = len(st)
    r["enabled_status_before_arming"] = sum(st)
    r["displacement_before_arming_m"] = displacement(frames, t_rec, t_sup)

    # Driving: enabled from the enable timeout after RUNNING on, until the kill.
    t_on = t_run + ENABLE_TIMEOUT_S * k + SLACK_S
    during = [f for f in frames if t_on <= f.ts <= t_kill and f.can_id in ids]
    r["status_frames_driving"] = len(during)
    r["not_enabled_status_driving"] = sum(1 for f in during if not _enabled(kind, f))
    r["displacement_driving_m"] = displacement(frames, t_run, t_kill)
    r["ctl_states_driving"] = sorted({s for _, s, _ in ctl_states(frames, t_run, t_kill)})
    r["heartbeat_worst_gap_s"] = {
        f"0x{i:03X}": _worst_gap(frames, i, t_run, t_kill) for i in _heartbeat_ids(kind)
    }

    # After kill -9: from the controller's last frame that feeds the drives' watchdog.
    feed = ODRIVE_INPUT_VEL if kind == "odrive" else (CIA_CONTROLLER_HEARTBEAT,)
    last_feed = max(f.ts for f in frames if f.can_id in feed and f.ts <= t_end)
    r["last_feed_after_kill_mark_s"] = last_feed - t_kill
    mine = {ID_CTL_STATUS, *feed}  # frames only the controller sends
    r["controller_frames_after_kill"] = sum(
        1 for f in frames if f.can_id in mine and f.ts > t_kill + SLACK_S
    )
    r["stop_after_s"] = {}
    r["status_after_stop_not_stopped"] = {}
    for i in ids:
        after = of_id(frames, i, last_feed, t_end)
        first = next((f for f in after if _stopped(kind, f)), None)
        r["stop_after_s"][f"0x{i:03X}"] = first.ts - last_feed if first else None
        r["status_after_stop_not_stopped"][f"0x{i:03X}"] = (
            sum(1 for f in after if f.ts >= first.ts and not _stopped(kind, f)) if first else None
        )
    if kind == "cia402":
        emcy = [f for f in frames if f.can_id in CIA_EMCY and f.ts >= last_feed]
        r["emcy_after_kill"] = [(f"0x{f.can_id:03X}", f.data.hex()) for f in emcy]
        first_emcy = {i: next((f.ts for f in emcy if f.can_id == i), None) for i in CIA_EMCY}
        r["emcy_after_s"] = {
            f"0x{i:03X}": (t - last_feed if t is not None else None) for i, t in first_emcy.items()
        }
    FIGURES[kind] = {key: v for key, v in r.items() if key not in ("tails", "marks")}
    say(f"\n--- {kind} drives on vcan0 (time scale K = {k:g}): {r['wall_s']} s wall")
    say(json.dumps(FIGURES[kind], indent=1, sort_keys=True, default=str))
    return r


@pytest.mark.timeout(1200)
@pytest.mark.parametrize("kind", ["odrive", "cia402"])
def test_drive_kind_on_vcan(
    kind: str, tmp_path: Path, can_utils_session: None, drive_time_scale: Callable[[str], float]
) -> None:
    k = drive_time_scale(kind)
    r = run_scenario(f"the {kind} drives", lambda n: _run(kind, tmp_path / f"{kind}{n}", k))
    tails = r["tails"]
    # Before arming: no enable request, the drives say not enabled, the chair stands.
    assert r["enable_requests_before_arming"] == 0, tails
    assert r["status_frames_before_arming"] > 0, tails
    assert r["enabled_status_before_arming"] == 0, tails
    assert r["displacement_before_arming_m"] < 1e-3, r["displacement_before_arming_m"]
    # Armed: enabled within 0.500 s x K, and the chair moves.
    assert r["state_before_kill"] == ["RUNNING", "NONE"], (r["state_before_kill"], tails)
    assert r["ctl_states_driving"] == ["RUNNING"], r["ctl_states_driving"]
    assert r["status_frames_driving"] > 0, tails
    assert r["not_enabled_status_driving"] == 0, tails
    assert r["displacement_driving_m"] > 0.05, r["displacement_driving_m"]
    # The drives' heartbeats never aged past the 0.300 s x K of DRIVE_LOST.
    for i, gap in r["heartbeat_worst_gap_s"].items():
        assert gap < HEARTBEAT_TIMEOUT_S * k, (i, gap)
    # kill -9 of the controller: its frames stop at once ...
    assert r["last_feed_after_kill_mark_s"] <= SLACK_S, r["last_feed_after_kill_mark_s"]
    assert r["controller_frames_after_kill"] == 0
    # ... and each drive stops by its own watchdog, 0.050 s x K after the last frame that
    # fed it: not before (it counts from the drain of that frame), and within it plus one
    # plant tick and one period of the status frame that shows it, all x K, plus the slack.
    hi = (DRIVE_WATCHDOG_S + PLANT_TICK_S + STATUS_PERIOD_S[kind]) * k + SLACK_S
    for i, t in r["stop_after_s"].items():
        assert t is not None, f"drive {i} did not stop by itself\n{tails}"
        assert DRIVE_WATCHDOG_S * k - 0.005 <= t <= hi, (i, t, hi)
    # The stop is latched: no status frame afterwards says otherwise (nobody re-arms).
    assert all(n == 0 for n in r["status_after_stop_not_stopped"].values()), r
    if kind == "cia402":
        # Each drive's heartbeat consumer sent EMCY 0x8130 (heartbeat lost), and only that.
        assert all(t is not None for t in r["emcy_after_s"].values()), r["emcy_after_kill"]
        assert all(d.startswith("3081") for _, d in r["emcy_after_kill"]), r["emcy_after_kill"]
        for i, t in r["emcy_after_s"].items():
            assert DRIVE_WATCHDOG_S * k - 0.005 <= t <= hi, (i, t, hi)
