"""--drive / --node-ids on the command lines: one clear line for bad input."""

from __future__ import annotations

import pytest

from afc_embedded.cli import controller
from sim_plant import demo


def _fails(main: object, argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as e:
        main(argv)  # type: ignore[operator]
    assert e.value.code == 2
    return capsys.readouterr().err.strip()


def test_colliding_odrive_node_id_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    err = _fails(controller.main, ["-i", "virtual", "--drive", "odrive", "--node-ids", "1,4"],
                 capsys)  # fmt: skip
    assert err.count("\n") == 0
    assert "afc-controller: error: drive.node_ids: ODrive node 1" in err and "0x031" in err


def test_bad_node_ids_text(capsys: pytest.CaptureFixture[str]) -> None:
    err = _fails(demo.main, ["--drive", "cia402", "--node-ids", "1"], capsys)
    assert "expected two node ids L,R" in err


def test_node_ids_without_a_drive_with_ids(capsys: pytest.CaptureFixture[str]) -> None:
    err = _fails(demo.main, ["--node-ids", "3,4"], capsys)
    assert "the afc drive has no node ids" in err


def test_cia402_node_id_16_collides_with_fault_inject(capsys: pytest.CaptureFixture[str]) -> None:
    err = _fails(controller.main, ["-i", "virtual", "--drive", "cia402", "--node-ids", "16,2"],
                 capsys)  # fmt: skip
    assert "CANopen node 16" in err and "0x710" in err
