"""Drive adapters: unit conversions against hand calculations, config validation, frames."""

from __future__ import annotations

import math

import pytest

from afc_embedded.config import ControllerConfig, load_config
from afc_embedded.drives.base import DriveCommandTick, motor_revs_per_s, steps_between, wheel_counts
from afc_embedded.drives.cansimple import CanSimpleCodec
from afc_embedded.drives.config import DriveConfig
from afc_embedded.drives.factory import build_drive, reserved_ids
from afc_embedded.drives.odrive import OdriveDrive
from afc_embedded.errors import ConfigError
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.lifecycle import NodeState


def test_wheel_speed_to_motor_revs_by_hand() -> None:
    # 1 rad/s at the wheel, gear 32: 32 rad/s at the motor = 32 / (2 pi) = 5.09296 rev/s.
    assert motor_revs_per_s(1.0, 1, 32.0) == pytest.approx(5.092958, abs=1e-6)
    assert motor_revs_per_s(1.0, -1, 32.0) == pytest.approx(-5.092958, abs=1e-6)


def test_motor_revs_to_wheel_counts_by_hand() -> None:
    # 32 motor revs through a 32:1 gear = 1 wheel rev = 32768 counts; mirrored: -32768 mod 2^24.
    assert wheel_counts(32.0, 1, 32.0, 32768) == 32768
    assert wheel_counts(32.0, -1, 32.0, 32768) == (1 << 24) - 32768
    assert wheel_counts(0.5, 1, 32.0, 32768) == 512


def test_steps_round_receive_jitter() -> None:
    assert steps_between(None, 5, 0.01) == 1
    assert steps_between(0, 13_000_000, 0.01) == 1
    assert steps_between(0, 17_000_000, 0.01) == 2
    assert steps_between(0, 1_000_000, 0.01) == 1


def test_odrive_node_ids_that_collide_with_our_frames_are_refused() -> None:
    codec = WheelchairCodec.from_dbc()
    with pytest.raises(ConfigError, match=r"node 1 .*0x031"):
        OdriveDrive(DriveConfig(kind="odrive", node_ids=(1, 4)), 32768,
                    reserved_ids=reserved_ids(codec))  # fmt: skip


def test_drive_section_validated_with_the_file_name(tmp_path: object) -> None:
    from pathlib import Path

    p = Path(str(tmp_path)) / "c.toml"
    p.write_text('[drive]\nkind = "odrive"\nnode_ids = [3, 3]\n')
    with pytest.raises(ConfigError, match=r"c.toml: drive.node_ids"):
        load_config(p)
    p.write_text('[drive]\nkind = "canbus"\n')
    with pytest.raises(ConfigError, match=r"drive.kind: unknown 'canbus'"):
        load_config(p)
    p.write_text('[drive]\nkind = "odrive"\nnode_ids = [5, 6]\ndirection = [-1, 1]\n')
    cfg = load_config(p)
    assert cfg.drive.node_ids == (5, 6) and cfg.drive.direction == (-1, 1)


def test_odrive_commands_by_hand() -> None:
    simple = CanSimpleCodec.from_dbc()
    cfg = ControllerConfig()
    from dataclasses import replace

    cfg = replace(cfg, drive=DriveConfig(kind="odrive")).validate()
    drv = build_drive(cfg, WheelchairCodec.from_dbc())
    start = [simple.decode(m) for m in drv.start()]
    assert [(f.node_id, f.name) for f in start if f] == [
        (3, "Set_Axis_State"), (3, "Set_Controller_Mode"),
        (4, "Set_Axis_State"), (4, "Set_Controller_Mode"),
    ]  # fmt: skip
    assert all(
        f.signals["Axis_Requested_State"] == 1 for f in start if f and f.name == "Set_Axis_State"
    )
    out = [
        simple.decode(m)
        for m in drv.commands(DriveCommandTick(NodeState.RUNNING, False, 2.0, 2.0, 0))
    ]
    names = [(f.node_id, f.name) for f in out if f]
    assert (3, "Set_Axis_State") in names and (4, "Set_Axis_State") in names
    vel = {f.node_id: f.signals["Input_Vel"] for f in out if f and f.name == "Set_Input_Vel"}
    # 2 rad/s, gear 32: 64 / (2 pi) = 10.18592 rev/s; the right motor is mirrored.
    assert vel[3] == pytest.approx(64 / (2 * math.pi), rel=1e-6)
    assert vel[4] == pytest.approx(-64 / (2 * math.pi), rel=1e-6)
    # Non-finite never reaches the bus.
    with pytest.raises(ValueError):
        drv.commands(DriveCommandTick(NodeState.RUNNING, False, math.nan, 0.0, 0))


def test_worst_case_frame_bits_by_hand() -> None:
    from afc_embedded.drives.busload import frame_bits_worst

    # 8 bytes: 47 + 64 = 111 bits, stuffable 34 + 64 = 98 bits -> floor(97 / 4) = 24: 135.
    assert frame_bits_worst(8) == 135
    # 1 byte (a heartbeat): 47 + 8 = 55, floor(41 / 4) = 10: 65.
    assert frame_bits_worst(1) == 65
    assert frame_bits_worst(0) == 55


def test_bus_load_table_rows() -> None:
    from afc_embedded.drives.busload import table

    rows = [r for r in table().splitlines() if r.startswith("| ") and "%" in r]
    assert [r.split("|")[1].strip() for r in rows] == ["afc", "odrive", "cia402"]
    # afc at 500 kbit/s: 510 frames/s of 8 bytes = 68 850 bit/s = 13.8 %.
    assert "| afc | 510 | 68,850 | 27.5 % | 13.8 % | 6.9 % |" in rows


def test_cia402_fault_from_before_the_arm_is_reset_not_a_trip() -> None:
    import struct

    import can

    from afc_embedded.drives.cia402 import Cia402Drive
    from afc_embedded.runtime.lifecycle import StopReason

    drv = Cia402Drive(DriveConfig(kind="cia402"), 32768)
    drv.start()

    def feed(now_ns: int, statusword: int) -> None:
        for n in (1, 2):
            drv.intercept(
                can.Message(arbitration_id=0x700 + n, is_extended_id=False, data=[5]), now_ns
            )
            tpdo = struct.pack("<Hi", statusword, 0)
            drv.intercept(
                can.Message(arbitration_id=0x180 + n, is_extended_id=False, data=tpdo), now_ns
            )

    feed(0, 0x0008)  # both drives in FAULT (their heartbeat consumer fired earlier)
    out = drv.commands(DriveCommandTick(NodeState.RUNNING, False, 0.0, 0.0, 0))
    assert any(m.arbitration_id == 0x201 and m.data[0] == 0x80 for m in out)  # fault reset
    feed(100_000_000, 0x0008)
    assert drv.fault(100_000_000, NodeState.RUNNING) is StopReason.NONE  # within 0.500 s
    feed(500_000_000, 0x0008)
    assert drv.fault(500_000_000, NodeState.RUNNING) is StopReason.PLANT_FAULT  # not cleared
