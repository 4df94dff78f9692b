"""The ``[drive]`` section of the controller configuration (frozen, validated)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from afc_embedded.errors import ConfigError

# Default CAN node ids per drive kind. ODrive ids 0..2 collide with this project's own frames
# (a CANSimple node owns ids node*32 .. node*32+31; DriveCommand is 0x010, ImuYawRate 0x031,
# ControllerStatus 0x041), so the defaults start at 3.
DEFAULT_NODE_IDS = {"afc": (0, 0), "odrive": (3, 4), "cia402": (1, 2)}


@dataclass(frozen=True, slots=True)
class DriveConfig:
    """How the controller talks to the motor drives.

    ``direction``: +1 where a positive drive velocity turns that wheel forward, -1 where the
    motor is mounted mirrored (usually the right one). ``gear_ratio``: motor revolutions per
    wheel revolution. ``counts_per_motor_rev``: the drive's position unit per motor revolution
    (CiA 402 position actual value; ODrive reports revolutions and ignores it).
    """

    kind: str = "afc"
    node_ids: tuple[int, int] | None = None
    direction: tuple[int, int] = (1, -1)
    gear_ratio: float = 32.0
    counts_per_motor_rev: int = 4096
    # A drive heartbeat older than this while running is a lost drive: safe stop.
    heartbeat_timeout_s: float = 0.300
    # After arming, the drives must report enabled (closed loop / operation enabled) by then.
    enable_timeout_s: float = 0.500
    # The chair has a gyro sending ImuYawRate. False: a chair without one (docs/drives.md).
    gyro: bool = True

    def resolved_node_ids(self) -> tuple[int, int]:
        return self.node_ids if self.node_ids is not None else DEFAULT_NODE_IDS[self.kind]

    def validate(self, where: str) -> DriveConfig:
        from afc_embedded.drives import DRIVE_KINDS

        if self.kind not in DRIVE_KINDS:
            raise ConfigError(
                f"{where}: drive.kind: unknown {self.kind!r}; expected one of "
                f"{', '.join(DRIVE_KINDS)}"
            )
        ids = self.node_ids
        if ids is not None:
            top = 63 if self.kind == "odrive" else 127
            ok = (
                isinstance(ids, (tuple, list))
                and len(ids) == 2
                and all(isinstance(i, int) and not isinstance(i, bool) for i in ids)
                and all(1 <= i <= top for i in ids)
                and ids[0] != ids[1]
            )
            if not ok:
                raise ConfigError(
                    f"{where}: drive.node_ids: expected two different integers in 1..{top} "
                    f"(left, right), got {ids!r}"
                )
        d = self.direction
        if not (isinstance(d, (tuple, list)) and len(d) == 2 and all(v in (1, -1) for v in d)):
            raise ConfigError(f"{where}: drive.direction: expected [+-1, +-1], got {d!r}")
        for name, v, lo, hi in (
            ("gear_ratio", self.gear_ratio, 0.0, 1000.0),
            ("heartbeat_timeout_s", self.heartbeat_timeout_s, 0.0, 2.0),
            ("enable_timeout_s", self.enable_timeout_s, 0.0, 5.0),
        ):
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            if not ok or not lo < float(v) <= hi:
                raise ConfigError(
                    f"{where}: drive.{name}: expected a finite number > {lo} and <= {hi}, got {v!r}"
                )
        if not isinstance(self.gyro, bool):
            raise ConfigError(f"{where}: drive.gyro: expected true or false, got {self.gyro!r}")
        c = self.counts_per_motor_rev
        if not isinstance(c, int) or isinstance(c, bool) or c <= 0:
            raise ConfigError(
                f"{where}: drive.counts_per_motor_rev: expected an integer > 0, got {c!r}"
            )
        return self


def drive_from_table(where: str, data: object) -> DriveConfig:
    """Build a DriveConfig from a TOML ``[drive]`` table (lists become tuples)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: [drive]: expected a table, got {type(data).__name__}")
    known = {"kind", "node_ids", "direction", "gear_ratio", "counts_per_motor_rev",
             "heartbeat_timeout_s", "enable_timeout_s", "gyro"}  # fmt: skip
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(
            f"{where}: [drive]: unknown key(s) {', '.join(unknown)}; expected "
            f"{', '.join(sorted(known))}"
        )
    values = dict(data)
    for k in ("node_ids", "direction"):
        if isinstance(values.get(k), list):
            values[k] = tuple(values[k])
    return DriveConfig(**values).validate(where)
