"""The bus-load table's frame rates against the traffic the nodes really put on the bus."""

from __future__ import annotations

import pytest

from afc_embedded.drives.busload import common_frames, drive_frames

from .drive_rig import DriveRig

SIM_TRUTH = 0x700  # simulation only: not in the table


@pytest.mark.parametrize("kind", ["afc", "odrive", "cia402"])
def test_table_frames_per_second_match_the_running_loop(kind: str) -> None:
    rig = DriveRig(kind, arm_at_s=0.5)
    try:
        rig.run_until(4.0)
        window = [m for t, m in rig.frames if 2.0e9 <= t < 4.0e9 and m.arbitration_id != SIM_TRUTH]
    finally:
        rig.close()
    measured = len(window) / 2.0
    table = sum(f.copies / f.period_s for f in common_frames() + drive_frames(kind))
    # Event frames (state requests) are not in the table; they are rare once running.
    assert measured == pytest.approx(table, rel=0.02), (measured, table)
