"""``--drive`` and ``--node-ids``: the options every command that reaches the drives shares."""

from __future__ import annotations

import argparse
from dataclasses import replace

from afc_embedded.config import ControllerConfig
from afc_embedded.drives import DRIVE_KINDS
from afc_embedded.errors import AfcError

DRIVE_HELP = (
    "motor drive protocol: afc (this project's DBC, MotorCommand/WheelEncoders; default), "
    "odrive (ODrive CANSimple, one node id per wheel), cia402 (CANopen CiA 402 drives); "
    "default: [drive] kind of the configuration, else afc"
)


def add_drive_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("motor drives")
    g.add_argument("--drive", choices=DRIVE_KINDS, default=None, help=DRIVE_HELP)
    g.add_argument(
        "--node-ids",
        metavar="L,R",
        type=parse_node_ids,
        default=None,
        help="CAN node ids of the left and right drive (default: odrive 3,4; cia402 1,2)",
    )


def parse_node_ids(text: str) -> tuple[int, int]:
    parts = text.split(",")
    try:
        ids = tuple(int(p, 0) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected L,R integers, got {text!r}") from None
    if len(ids) != 2:
        raise argparse.ArgumentTypeError(f"expected two node ids L,R, got {text!r}")
    return ids[0], ids[1]


def apply_drive_arguments(cfg: ControllerConfig, args: argparse.Namespace) -> ControllerConfig:
    """The configuration with --drive/--node-ids applied (validated)."""
    if args.drive is None and args.node_ids is None:
        return cfg
    drive = cfg.drive
    if args.drive is not None:
        drive = replace(drive, kind=args.drive)
    if args.node_ids is not None:
        if drive.kind == "afc":
            raise AfcError("--node-ids: the afc drive has no node ids; use --drive odrive|cia402")
        drive = replace(drive, node_ids=args.node_ids)
    return replace(cfg, drive=drive).validate("command line")
