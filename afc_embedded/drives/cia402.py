"""CANopen drives with the CiA 402 profile, in profile velocity mode, through ``canopen``.

Mode: **profile velocity** (modes of operation 3). The drive runs its own speed loop and
applies each target velocity as it arrives in RPDO1 (transmission type 255, event-driven),
so no SYNC producer is needed and the controller's period jitter does not enter the drive's
interpolator. Cyclic synchronous velocity (mode 9) would need a SYNC from this process at a
steady period, which Python cannot promise (about 1 ms of jitter at 25 ms is reported), and
its interpolation amplifies that jitter.

Object dictionary and PDO mapping: the shipped EDS ``afc-cia402-drive.eds`` (RPDO1:
controlword + target velocity; TPDO1: statusword + position actual value, every 10 ms;
TPDO2: velocity actual value + mode display, every 100 ms; heartbeat 100 ms; heartbeat
consumer of node 127). The controller reads the mapping from the EDS (``from_od``); a real
drive must be configured to match it (vendor tool or DCF).

Sequence (the drives are never in OPERATION ENABLED before arming, and leave it on every
stop):
- start: the controller's own heartbeat (node 127, 20 ms) starts; NMT OPERATIONAL for both
  drives (before any power state machine command); controlword SHUTDOWN, target 0;
- arm (node RUNNING): the controlword walks the power state machine one step per tick:
  FAULT -> fault reset (rising edge of bit 7) -> SWITCH ON DISABLED -> shutdown -> READY TO
  SWITCH ON -> switch on -> SWITCHED ON -> enable operation -> OPERATION ENABLED; from QUICK
  STOP ACTIVE through disable voltage (never straight back to enabled);
- run: target velocity (motor rpm) every tick in RPDO1;
- stop: once the node's stop reached BRAKE, SHUTDOWN (READY TO SWITCH ON); a node FAULT sends
  QUICK STOP (the drive decelerates on its quick-stop ramp).
- health: a drive heartbeat older than ``drive.heartbeat_timeout_s`` is a lost drive
  (``DRIVE_LOST``); a FAULT statusword (once the drive has been enabled since arming: a
  fault from before is what the enable sequence resets), or not OPERATION ENABLED
  ``drive.enable_timeout_s`` after arming, is a drive fault (``PLANT_FAULT``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import can
import canopen
from canopen.profiles.p402 import State402

from afc_embedded.drives.base import (
    DriveAdapter,
    DriveCommandTick,
    DriveHealth,
    FeedbackSamples,
    WheelSample,
    wheel_counts,
)
from afc_embedded.drives.canopen_net import ClockedNetwork, heartbeat_od, load_od
from afc_embedded.drives.config import DriveConfig
from afc_embedded.errors import ConfigError
from afc_embedded.runtime.lifecycle import NodeState, StopReason

log = logging.getLogger("afc.drive.cia402")

CONTROLLER_NODE_ID = 0x7F
CONTROLLER_HEARTBEAT_MS = 20
NMT_OPERATIONAL = 5
NMT_REPEAT_NS = 100_000_000
FAULT_RESET_BIT = 0x80
OPERATION_ENABLED = "OPERATION ENABLED"
# canopen's controlword codes, as ints here (canopen is treated as untyped).
CW_ENABLE: int = State402.CW_OPERATION_ENABLED
CW_SHUTDOWN: int = State402.CW_SHUTDOWN
CW_SWITCH_ON: int = State402.CW_SWITCH_ON
CW_QUICK_STOP: int = State402.CW_QUICK_STOP
CW_DISABLE_VOLTAGE: int = State402.CW_DISABLE_VOLTAGE
CW_FAULT_RESET: int = State402.CW_SWITCH_ON_DISABLED


def state_of(statusword: int | None) -> str:
    """The CiA 402 power state a statusword shows (canopen's masks)."""
    if statusword is None:
        return "UNKNOWN"
    for name, (mask, value) in State402.SW_MASK.items():
        if statusword & mask == value:
            return str(name)
    return "UNKNOWN"


def node_frame_ids(node_id: int) -> list[int]:
    """The predefined-connection-set ids of one CANopen node (EMCY, PDOs, SDO, heartbeat)."""
    return [0x080 + node_id, 0x180 + node_id, 0x200 + node_id, 0x280 + node_id,
            0x580 + node_id, 0x600 + node_id, 0x700 + node_id]  # fmt: skip


@dataclass
class _Drive:
    node: canopen.RemoteNode
    direction: int
    hb_ns: int | None = None
    nmt_state: int | None = None
    statusword: int | None = None
    position: int | None = None
    new_position: bool = False
    velocity_rpm: int = 0
    emcy_code: int = 0
    cw_last: int = 0
    nmt_request_ns: int | None = None
    enabled_since_arm: bool = False

    @property
    def state(self) -> str:
        return state_of(self.statusword) if self.statusword is not None else "NO STATUSWORD YET"


class Cia402Drive(DriveAdapter):
    kind = "cia402"
    velocity_setpoints = True
    consumed = ()

    def __init__(
        self,
        cfg: DriveConfig,
        counts_per_wheel_rev: int,
        reserved_ids: frozenset[int] = frozenset(),
        eds: str | None = None,
    ) -> None:
        self.cfg = cfg
        self.cpr = counts_per_wheel_rev
        ids = cfg.resolved_node_ids()
        for nid in (*ids, CONTROLLER_NODE_ID):
            clash = sorted(set(node_frame_ids(nid)) & reserved_ids)
            if clash:
                raise ConfigError(
                    f"drive.node_ids: CANopen node {nid} uses id(s) "
                    f"{', '.join(f'0x{i:03x}' for i in clash)} of this project's frames; "
                    "choose other node ids"
                )
        if CONTROLLER_NODE_ID in ids:
            raise ConfigError(f"drive.node_ids: {CONTROLLER_NODE_ID} is the controller's own id")
        self.net = ClockedNetwork()
        self.drives: list[_Drive] = []
        for i, (nid, direction) in enumerate(zip(ids, cfg.direction, strict=True)):
            node = canopen.RemoteNode(nid, load_od(nid, eds))
            self.net.add_node(node)
            node.tpdo.read(from_od=True)
            node.rpdo.read(from_od=True)
            d = _Drive(node, direction)
            self.drives.append(d)
            node.tpdo[1].add_callback(lambda m, i=i: self._on_tpdo1(i, m))
            node.tpdo[2].add_callback(lambda m, i=i: self._on_tpdo2(i, m))
            node.nmt.add_heartbeat_callback(lambda st, i=i: self._on_heartbeat(i, st))
            node.emcy.add_callback(lambda err, i=i: self._on_emcy(i, err))
        self.me = canopen.LocalNode(CONTROLLER_NODE_ID, heartbeat_od(CONTROLLER_HEARTBEAT_MS))
        self.net.create_node(self.me)
        self.feedback_period_s = (self.drives[0].node.tpdo[1].event_timer or 10) / 1000.0
        self._hb_timeout_ns = int(cfg.heartbeat_timeout_s * 1e9)
        self._enable_timeout_ns = int(cfg.enable_timeout_s * 1e9)
        self._now_ns = 0
        self._samples = FeedbackSamples(self.feedback_period_s)
        self._armed_ns: int | None = None
        self._rpm_per_radps = cfg.gear_ratio * 60.0 / (2.0 * math.pi)

    # ----------------------------------------------------------------- feedback
    def receive_ids(self) -> list[int]:
        out = []
        for d in self.drives:
            n = d.node.id
            out += [0x080 + n, 0x180 + n, 0x280 + n, 0x580 + n, 0x700 + n]
        return out

    def streams(self) -> dict[int, tuple[str, float]]:
        out = {}
        for d in self.drives:
            n, t = d.node.id, d.node.tpdo
            out[0x700 + n] = (f"heartbeat node {n}", float(d.node.sdo[0x1017].od.default) / 1000)
            out[t[1].cob_id] = (f"TPDO1 node {n}", (t[1].event_timer or 10) / 1000.0)
            out[t[2].cob_id] = (f"TPDO2 node {n}", (t[2].event_timer or 100) / 1000.0)
        return out

    def silent_until_started(self) -> dict[int, str]:
        out = {}
        for d in self.drives:
            if d.nmt_state != NMT_OPERATIONAL:
                why = f"node {d.node.id} is NMT {d.nmt_state}: no PDOs before NMT start"
                out[d.node.tpdo[1].cob_id] = why
                out[d.node.tpdo[2].cob_id] = why
        return out

    def intercept(self, msg: can.Message, now_ns: int) -> bool:
        self._now_ns = now_ns
        return self.net.feed(msg, now_ns)

    def _on_heartbeat(self, i: int, state: int) -> None:
        d = self.drives[i]
        d.hb_ns = self._now_ns
        d.nmt_state = state

    def _on_emcy(self, i: int, err: Any) -> None:
        d = self.drives[i]
        d.emcy_code = int(err.code)
        if d.emcy_code:
            log.error("CiA 402 node %d: EMCY 0x%04x", d.node.id, d.emcy_code)

    def _on_tpdo1(self, i: int, m: Any) -> None:
        d = self.drives[i]
        d.statusword = int(m["Statusword"].raw)
        if self._armed_ns is not None and d.state == OPERATION_ENABLED:
            d.enabled_since_arm = True
        d.position = int(m["Position actual value"].raw)
        d.new_position = True
        left, right = self.drives
        if not (left.new_position and right.new_position):
            return
        assert left.position is not None and right.position is not None
        g, cpm = self.cfg.gear_ratio, self.cfg.counts_per_motor_rev
        counts = (
            wheel_counts(left.position / cpm, left.direction, g, self.cpr),
            wheel_counts(right.position / cpm, right.direction, g, self.cpr),
        )
        left.new_position = right.new_position = False
        self._samples.add(counts, self._now_ns)

    def _on_tpdo2(self, i: int, m: Any) -> None:
        self.drives[i].velocity_rpm = int(m["Velocity actual value"].raw)

    def feedback_ids(self) -> list[int]:
        return [int(d.node.tpdo[1].cob_id) for d in self.drives]

    def take_samples(self) -> list[WheelSample]:
        return self._samples.take()

    # ----------------------------------------------------------------- health
    def _alive(self, d: _Drive, now_ns: int) -> bool:
        return d.hb_ns is not None and now_ns - d.hb_ns < self._hb_timeout_ns

    def fault(self, now_ns: int, state: NodeState) -> StopReason:
        if state is not NodeState.RUNNING:
            return StopReason.NONE
        if not all(self._alive(d, now_ns) for d in self.drives):
            return StopReason.DRIVE_LOST
        late = self._armed_ns is not None and now_ns - self._armed_ns >= self._enable_timeout_ns
        for d in self.drives:
            # A fault from before this arm is what the enable sequence resets: it counts once
            # the drive has been enabled since arming, or when the enable window is over.
            if d.state in ("FAULT", "FAULT REACTION ACTIVE") and (d.enabled_since_arm or late):
                return StopReason.PLANT_FAULT
        if late and any(d.state != OPERATION_ENABLED for d in self.drives):
            return StopReason.PLANT_FAULT
        return StopReason.NONE

    def health(self, now_ns: int) -> list[DriveHealth]:
        return [
            DriveHealth(
                side,
                d.node.id,
                self._alive(d, now_ns),
                d.state == OPERATION_ENABLED,
                f"{d.state} (NMT {d.nmt_state})",
                d.emcy_code,
            )
            for side, d in zip(("left", "right"), self.drives, strict=True)
        ]

    # ----------------------------------------------------------------- commands
    def start(self) -> list[can.Message]:
        # canopen's own heartbeat producer: PRE-OPERATIONAL starts it, then OPERATIONAL.
        self.me.nmt.send_command(0x80)
        self.me.nmt.state = "OPERATIONAL"
        for d in self.drives:
            d.node.nmt.state = "OPERATIONAL"  # NMT first, the power state machine after
            self._rpdo(d, CW_SHUTDOWN, 0)
        return self.net.take()

    def _rpdo(self, d: _Drive, controlword: int, target_rpm: int) -> None:
        pdo = d.node.rpdo[1]
        pdo["Controlword"].raw = controlword
        pdo["Target velocity"].raw = target_rpm
        pdo.transmit()
        d.cw_last = controlword

    def _enable_step(self, d: _Drive) -> int:
        """The controlword that moves this drive one step toward OPERATION ENABLED."""
        s = d.state
        if s in (OPERATION_ENABLED, "SWITCHED ON"):
            return CW_ENABLE
        if s == "READY TO SWITCH ON":
            return CW_SWITCH_ON
        if s == "SWITCH ON DISABLED":
            return CW_SHUTDOWN
        if s == "FAULT":
            # Fault reset acts on the rising edge of bit 7: alternate 0 and 0x80.
            return 0 if d.cw_last & FAULT_RESET_BIT else CW_FAULT_RESET
        # QUICK STOP ACTIVE (not straight back to enabled), NOT READY, unknown: disable voltage.
        return CW_DISABLE_VOLTAGE

    def commands(self, tick: DriveCommandTick) -> list[can.Message]:
        now = tick.now_ns
        running = tick.state is NodeState.RUNNING
        if running and self._armed_ns is None:
            self._armed_ns = now
            for d in self.drives:
                d.enabled_since_arm = False
        elif not running:
            self._armed_ns = None
        self.net.poll(now)  # the controller's heartbeat
        for d in self.drives:
            if d.nmt_state not in (None, NMT_OPERATIONAL) and (
                d.nmt_request_ns is None or now - d.nmt_request_ns >= NMT_REPEAT_NS
            ):
                d.nmt_request_ns = now  # a drive that rebooted is started again
                d.node.nmt.state = "OPERATIONAL"
        ramping = tick.state is NodeState.SAFE_STOP and not tick.brake
        for d, w in zip(self.drives, (tick.left, tick.right), strict=True):
            if running and not tick.brake:
                cw = self._enable_step(d)
            elif ramping and d.state == OPERATION_ENABLED:
                cw = CW_ENABLE
            elif tick.state is NodeState.FAULT:
                cw = CW_QUICK_STOP
            else:
                cw = CW_SHUTDOWN
            rpm = 0 if tick.brake else round(d.direction * w * self._rpm_per_radps)
            self._rpdo(d, cw, max(-(2**31), min(2**31 - 1, rpm)))
        return self.net.take()

    def shutdown(self) -> list[can.Message]:
        for d in self.drives:
            self._rpdo(d, CW_SHUTDOWN, 0)
        return self.net.take()
