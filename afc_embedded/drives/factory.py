"""Build the drive adapter a configuration names."""

from __future__ import annotations

from can.typechecking import CanFilter

from afc_embedded.config import ControllerConfig
from afc_embedded.drives.afc import AfcDrive
from afc_embedded.drives.base import DriveAdapter
from afc_embedded.protocol.codec import WheelchairCodec

# This project's frames a chair with third-party drives does not carry: the drives replace them.
REPLACED_BY_DRIVE = frozenset({"MotorCommand", "WheelEncoders", "PlantStatus"})


def reserved_ids(codec: WheelchairCodec) -> frozenset[int]:
    """Ids of this project's frames that stay on the bus whatever the drive is."""
    return frozenset(codec.frame_id(n) for n in codec.message_names() if n not in REPLACED_BY_DRIVE)


def build_drive(cfg: ControllerConfig, codec: WheelchairCodec) -> DriveAdapter:
    kind = cfg.drive.kind
    if kind == "afc":
        return AfcDrive(codec)
    if kind == "odrive":
        from afc_embedded.drives.odrive import OdriveDrive

        return OdriveDrive(
            cfg.drive, cfg.geometry.encoder_counts_per_rev, reserved_ids=reserved_ids(codec)
        )
    if kind == "cia402":
        from afc_embedded.drives.cia402 import Cia402Drive

        return Cia402Drive(
            cfg.drive, cfg.geometry.encoder_counts_per_rev, reserved_ids=reserved_ids(codec)
        )
    raise ValueError(f"drive.kind: unknown {kind!r}")


def drive_filters(drive: DriveAdapter) -> list[CanFilter]:
    """SocketCAN kernel filters for the frames of the drive's own protocol."""
    return [CanFilter(can_id=i, can_mask=0x7FF, extended=False) for i in drive.receive_ids()]
