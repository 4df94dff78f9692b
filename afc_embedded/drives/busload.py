"""Bus load of each drive mode at 250, 500 and 1000 kbit/s, with worst-case bit stuffing.

Frame sizes and cycle times come from the contracts: this project's DBC, the CANSimple DBC
and the CiA 402 EDS (PDO mappings and event timers). A classic CAN data frame with an 11-bit
id and n data bytes has 44 + 8n bits from SOF to EOF plus a 3-bit interframe space; of
those, the 34 + 8n bits from SOF to the CRC are subject to stuffing, at worst one stuff bit
per 4 bits after the first: floor((34 + 8n - 1) / 4). So 8 bytes take 135 bits at worst.

Run ``python -m afc_embedded.drives.busload`` to print the table (Markdown).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any

BITRATES = (250_000, 500_000, 1_000_000)


def frame_bits_worst(dlc: int) -> int:
    """Bits on the wire for a standard-id data frame of ``dlc`` bytes, worst-case stuffing."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"dlc: expected 0..8, got {dlc}")
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


@dataclass(frozen=True)
class Load:
    name: str
    dlc: int
    period_s: float
    copies: int = 1

    @property
    def bits_per_s(self) -> float:
        return self.copies * frame_bits_worst(self.dlc) / self.period_s


def common_frames() -> list[Load]:
    """This project's frames that are on the bus whatever the drive (SimTruth excluded: it
    exists only in simulation)."""
    from afc_embedded.protocol.codec import WheelchairCodec

    c = WheelchairCodec.from_dbc()
    out = [Load(n, 8, c.cycle_time_s(n)) for n in
           ("DriveCommand", "ImuYawRate", "ControllerStatus", "ReferenceState")]  # fmt: skip
    out.append(Load("TrackingState (2 pages)", 8, c.cycle_time_s("TrackingState"), 2))
    return out


def drive_frames(kind: str) -> list[Load]:
    if kind == "afc":
        from afc_embedded.protocol.codec import WheelchairCodec

        c = WheelchairCodec.from_dbc()
        return [
            Load(n, 8, c.cycle_time_s(n)) for n in ("MotorCommand", "WheelEncoders", "PlantStatus")
        ]
    if kind == "odrive":
        from afc_embedded.drives.cansimple import CanSimpleCodec

        s = CanSimpleCodec.from_dbc()
        return [
            Load(f"{n} x2", s.db.get_message_by_name(n).length, s.cycle_time_s(n), 2)
            for n in ("Set_Input_Vel", "Get_Encoder_Estimates", "Heartbeat")
        ]
    if kind == "cia402":
        import canopen

        from afc_embedded.drives.canopen_net import load_od
        from afc_embedded.drives.cia402 import CONTROLLER_HEARTBEAT_MS

        node = canopen.RemoteNode(1, load_od(1))
        canopen.Network().add_node(node)
        node.tpdo.read(from_od=True)
        node.rpdo.read(from_od=True)

        def dlc(m: Any) -> int:
            return int(sum(v.length for v in m)) // 8

        hb_ms = float(node.object_dictionary[0x1017].default)
        return [
            Load("RPDO1 controlword+target x2", dlc(node.rpdo[1]), 0.010, 2),
            Load(
                "TPDO1 statusword+position x2",
                dlc(node.tpdo[1]),
                node.tpdo[1].event_timer / 1000,
                2,
            ),
            Load("TPDO2 velocity+mode x2", dlc(node.tpdo[2]), node.tpdo[2].event_timer / 1000, 2),
            Load("drive heartbeat x2", 1, hb_ms / 1000, 2),
            Load("controller heartbeat", 1, CONTROLLER_HEARTBEAT_MS / 1000),
        ]
    raise ValueError(f"unknown drive kind {kind!r}")


def table() -> str:
    common = common_frames()
    base = sum(f.bits_per_s for f in common)
    lines = [
        "| drive mode | frames/s | bit/s (worst case) | 250 kbit/s | 500 kbit/s | 1000 kbit/s |",
        "|---|---|---|---|---|---|",
    ]
    for kind in ("afc", "odrive", "cia402"):
        frames = common + drive_frames(kind)
        fps = sum(f.copies / f.period_s for f in frames)
        bps = base + sum(f.bits_per_s for f in drive_frames(kind))
        loads = " | ".join(f"{100 * bps / br:.1f} %" for br in BITRATES)
        lines.append(f"| {kind} | {fps:.0f} | {bps:,.0f} | {loads} |")
    lines.append("")
    lines.append("Frames counted (all modes): " + _describe(common))
    for kind in ("afc", "odrive", "cia402"):
        lines.append(f"{kind}: " + _describe(drive_frames(kind)))
    return "\n".join(lines)


def _describe(frames: list[Load]) -> str:
    return ", ".join(f"{f.name} {f.dlc} B / {f.period_s * 1e3:.0f} ms" for f in frames)


def main() -> int:
    print(table())
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
