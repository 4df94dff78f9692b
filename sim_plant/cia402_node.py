"""Two simulated CiA 402 drives (CANopen, profile velocity mode) in front of the same chair.

Each drive is a ``canopen.LocalNode`` with the object dictionary of the shipped EDS
(``afc_embedded/drives/data/afc-cia402-drive.eds``): canopen handles its NMT slave state,
its heartbeat producer (0x1017, 100 ms), its SDO server, the PDO packing and EMCY; this
module adds what a drive's firmware does with the objects:
- the CiA 402 power state machine driven by the controlword (RPDO1), shown in the
  statusword (TPDO1, every tick, with the position actual value): the drive starts in
  SWITCH ON DISABLED and drives its wheel only in OPERATION ENABLED;
- PDOs are used only in NMT OPERATIONAL (an RPDO before that is ignored, no TPDO is sent);
- profile velocity: the target velocity (motor rpm) is ramped at the profile acceleration
  (0x6083, rpm/s) and followed by a PI speed loop; QUICK STOP ACTIVE ramps to zero at the
  quick-stop deceleration (0x6085) and then goes to SWITCH ON DISABLED (option code 2);
- the heartbeat consumer (0x1016): once the controller's heartbeat has been seen, a gap of
  the consumer time is a communication fault (abort connection option 1): EMCY 0x8130, FAULT,
  the wheel is no longer driven. A fault reset (rising edge of controlword bit 7) clears it.
In every state but OPERATION ENABLED and QUICK STOP ACTIVE the drive applies 0 V (in this
model the motor then brakes through its winding).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import can
import canopen

from afc_embedded.control.types import Pose
from afc_embedded.drives.canopen_net import ClockedNetwork, load_od
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.receive import drain
from sim_plant import model
from sim_plant.drive_loop import speed_loop_volts
from sim_plant.faults import FaultSet
from sim_plant.node import STATE_BRAKED, STATE_FAULT, STATE_OK, PlantNode

log = logging.getLogger("afc.plant.cia402")

SOD, RTSO, SO, OE, QSA, FAULT = (
    "SWITCH ON DISABLED", "READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED",
    "QUICK STOP ACTIVE", "FAULT",
)  # fmt: skip
STATUSWORD = {SOD: 0x0040, RTSO: 0x0021, SO: 0x0033, OE: 0x0037, QSA: 0x0017, FAULT: 0x0008}
REMOTE_BIT = 0x0200
EMCY_HEARTBEAT = 0x8130
RPM_TO_RADPS = 2.0 * math.pi / 60.0


@dataclass
class SimDrive:
    local: canopen.LocalNode
    direction: int
    state: str = SOD
    cw_prev: int = 0
    target_rpm: int = 0
    ramp_radps: float = 0.0  # the profiled set-point at the wheel
    integral_V: float = 0.0
    master_hb_ns: int | None = None
    consumer_ns: int = 0
    consumer_trips: int = 0

    @property
    def operational(self) -> bool:
        return str(self.local.nmt.state) == "OPERATIONAL"


class Cia402PlantNode(PlantNode):
    """``afc-sim-plant --drive cia402``: the chair behind two CiA 402 drives."""

    def __init__(
        self,
        bus: can.BusABC,
        codec: WheelchairCodec,
        params: model.ChairParams,
        faults: FaultSet,
        seed: int = 0,
        initial_pose: Pose | None = None,
        command_timeout_s: float = 0.05,
        node_ids: tuple[int, int] = (1, 2),
        direction: tuple[int, int] = (1, -1),
        counts_per_motor_rev: int = 4096,
        kp_V_per_radps: float = 4.0,
        ki_V_per_rad: float = 40.0,
    ) -> None:
        super().__init__(
            bus, codec, params, faults, seed, initial_pose, command_timeout_s=command_timeout_s
        )
        self.net = ClockedNetwork()
        self._cpm = counts_per_motor_rev
        self._kp, self._ki = kp_V_per_radps, ki_V_per_rad
        self.drives: list[SimDrive] = []
        consumer_ms = max(1, round(command_timeout_s * 1000))
        for nid, d in zip(node_ids, direction, strict=True):
            local = canopen.LocalNode(nid, load_od(nid))
            self.net.create_node(local)
            # The consumer time is this drive's setting (like --command-timeout for the afc
            # drivers): written to its own dictionary, not over the bus.
            master = (int(local.sdo[0x1016][1].raw) >> 16) & 0x7F
            local.sdo[0x1016][1].raw = (master << 16) | consumer_ms
            local.tpdo.read(from_od=True)
            local.rpdo.read(from_od=True)
            drive = SimDrive(local, d, consumer_ns=consumer_ms * 1_000_000)
            self.drives.append(drive)
            local.rpdo[1].add_callback(lambda m, drive=drive: self._on_rpdo(drive, m))
            local.add_write_callback(
                lambda index, subindex, od, data, drive=drive: self._on_sdo_write(
                    drive, index, subindex, data
                )
            )
            self.net.subscribe(0x700 + master, lambda *_a, drive=drive: self._on_master(drive))
        self._accel = float(self.drives[0].local.sdo[0x6083].raw) * RPM_TO_RADPS / params.gear_ratio
        self._qs_decel = (
            float(self.drives[0].local.sdo[0x6085].raw) * RPM_TO_RADPS / params.gear_ratio
        )
        self.heartbeat_silent = False  # tests kill the drives' heartbeat alone with this
        self.driver_state = STATE_BRAKED
        self._booted = False
        self._now_ns = 0

    # ----------------------------------------------------------------- CANopen in
    def _on_sdo_write(self, d: SimDrive, index: int, subindex: int, data: bytes) -> None:
        """A consumer time written by SDO (``--sdo-setup``) takes effect, as on a drive."""
        if index == 0x1016 and subindex == 1 and len(data) >= 4:
            ms = int.from_bytes(data[:2], "little")
            if ms > 0:
                d.consumer_ns = ms * 1_000_000

    def _on_master(self, d: SimDrive) -> None:
        d.master_hb_ns = self._now_ns

    def _on_rpdo(self, d: SimDrive, m: Any) -> None:
        if not d.operational:
            return  # PDOs are valid only in NMT OPERATIONAL
        cw = int(m["Controlword"].raw)
        d.target_rpm = int(m["Target velocity"].raw)
        rising_reset = bool(cw & 0x80) and not d.cw_prev & 0x80
        d.cw_prev = cw
        s = d.state
        if s == FAULT:
            if rising_reset:
                d.state = SOD
            return
        if cw & 0x02 == 0:  # disable voltage
            d.state = SOD
        elif cw & 0x06 == 0x02:  # quick stop (bit 2 is active low)
            d.state = QSA if s == OE else (SOD if s in (RTSO, SO) else s)
        elif cw & 0x87 == 0x06:  # shutdown
            if s in (SOD, SO, OE):
                d.state = RTSO
        elif cw & 0x8F == 0x07:  # switch on / disable operation
            if s in (RTSO, OE):
                d.state = SO
        elif cw & 0x8F == 0x0F and s in (SO, QSA):  # enable operation
            d.state = OE
        if d.state != OE and s == OE:
            log.info("plant: CiA 402 node %d left OPERATION ENABLED (%s)", d.local.id, d.state)

    def _drain_frames(self, now_ns: int) -> bool:
        self._now_ns = now_ns
        got = drain(
            self.bus,
            self.codec,
            self._foreign,
            self.counters,
            self.frame_tap,
            lambda m: self.net.feed(m, now_ns),
        )
        for dec in got.accepted:
            if dec.name == "FaultInject":
                self._inject(dec.signals)
        if got.error is not None:
            log.error("plant: receive failed: %s", got.error)
        return False

    # ----------------------------------------------------------------- the drives
    def _driver(self, now_ns: int) -> tuple[float, float]:
        if not self._booted:
            self._booted = True
            for d in self.drives:
                d.local.nmt.send_command(0x81)  # power-on: boot-up message
                d.local.nmt.send_command(0x80)  # PRE-OPERATIONAL; canopen starts 0x1017
        out = []
        omegas = (self.state.omega_left_radps, self.state.omega_right_radps)
        dt = self._dt_s
        for d, omega in zip(self.drives, omegas, strict=True):
            seen = d.master_hb_ns
            if seen is not None and now_ns - seen >= d.consumer_ns:
                d.master_hb_ns = None  # re-armed by the next heartbeat
                d.consumer_trips += 1
                self.counters.command_timeouts += 1
                if d.state != FAULT:
                    log.warning("plant: CiA 402 node %d: controller heartbeat lost", d.local.id)
                    d.state = FAULT
                    d.local.emcy.send(EMCY_HEARTBEAT, 0x11)
            if d.state == OE:
                target = d.direction * d.target_rpm * RPM_TO_RADPS / self.params.gear_ratio
                d.ramp_radps = _toward(d.ramp_radps, target, self._accel * dt)
            elif d.state == QSA:
                d.ramp_radps = _toward(d.ramp_radps, 0.0, self._qs_decel * dt)
                if d.ramp_radps == 0.0 and abs(omega) < 0.05:
                    d.state = SOD
            if d.state in (OE, QSA):
                if self._motion_started_s is None:
                    self._start_scenario_clock()
                u, d.integral_V = speed_loop_volts(
                    self.params, d.ramp_radps, omega, d.integral_V, self._kp, self._ki, dt
                )
                out.append(u)
            else:
                d.ramp_radps, d.integral_V = 0.0, 0.0
                out.append(0.0)
        states = {d.state for d in self.drives}
        self.driver_state = (
            STATE_FAULT if FAULT in states else STATE_OK if states == {OE} else STATE_BRAKED
        )
        return out[0], out[1]

    # ----------------------------------------------------------------- frames out
    def _publish(self, now_ns: int) -> None:
        self._flush_pending(now_ns)
        st = self.state
        counts, self.sensor = self.faults.read_encoders(st, self.sensor, self.rng)
        if self._k is not None and self._k % 10 == 0:
            self._send_tpdo2()
        self._send_canopen(now_ns, "PlantStatus")
        if counts is not None:
            cpr, g = self.params.encoder_counts_per_rev, self.params.gear_ratio
            for d, c in zip(self.drives, counts, strict=True):
                if not d.operational:
                    continue
                pdo = d.local.tpdo[1]
                pdo["Statusword"].raw = STATUSWORD[d.state] | REMOTE_BIT
                pos = round(d.direction * c / cpr * g * self._cpm)
                pdo["Position actual value"].raw = (pos + 2**31) % 2**32 - 2**31
                pdo.transmit()
            self._send_canopen(now_ns, "WheelEncoders")
        self.net.poll(now_ns)  # canopen's heartbeat producers
        if self.heartbeat_silent:
            self.net.take()
        else:
            self._send_canopen(now_ns, "PlantStatus")
        grid_counter = (self._k or 0) % 16
        effects = self.faults.effects(st.t_s, st)
        rate, self.sensor = self.faults.read_gyro(st, effects, self.sensor, self.rng)
        self._emit(
            now_ns, "ImuYawRate", {"YawRate": max(-3.2, min(3.2, rate))}, counter=grid_counter
        )
        self._emit(
            now_ns,
            "SimTruth",
            {
                "TruthX": max(-32.0, min(32.0, st.x_m)),
                "TruthY": max(-32.0, min(32.0, st.y_m)),
                "TruthHeading": _wrap(st.phi_rad),
            },
        )

    def _send_tpdo2(self) -> None:
        g = self.params.gear_ratio
        omegas = (self.state.omega_left_radps, self.state.omega_right_radps)
        for d, w in zip(self.drives, omegas, strict=True):
            if not d.operational:
                continue
            pdo = d.local.tpdo[2]
            pdo["Velocity actual value"].raw = round(d.direction * w * g / RPM_TO_RADPS)
            pdo["Modes of operation display"].raw = 3
            pdo.transmit()

    def _send_canopen(self, now_ns: int, fault_class: str) -> None:
        """canopen's outbox onto the bus, through the scenario's bus faults for that class."""
        for msg in self.net.take():
            self._emit_msg(now_ns, fault_class, msg)

    def _send_status(self, now_ns: int) -> None:
        """No PlantStatus on a CANopen chair: the drives' heartbeats and EMCY say it."""


def _toward(x: float, target: float, step: float) -> float:
    return target if abs(target - x) <= step else x + math.copysign(step, target - x)


def _wrap(a: float) -> float:
    w = math.remainder(a, 2.0 * math.pi)
    return max(-3.1415, min(3.1415, w)) if abs(w) > 3.1415 else w
