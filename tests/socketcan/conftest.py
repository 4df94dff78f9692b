"""SocketCAN tier: tests marked ``socketcan`` need a real ``vcan0`` interface.

They are skipped, with a reason that says how to get one, when ``/sys/class/net/vcan0`` does not
exist (or is down). Run them through ``scripts/vcan-run``, which brings ``vcan0`` up natively or
boots a QEMU VM whose kernel has vcan:

    scripts/vcan-run -- .venv/bin/python -m pytest -m socketcan tests/socketcan

See docs/socketcan.md.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

VCAN = "vcan0"
_SYS = Path("/sys/class/net") / VCAN


def vcan_skip_reason() -> str | None:
    """Why socketcan tests cannot run here, or None when vcan0 is usable."""
    if not _SYS.exists():
        return f"no {VCAN}: run through scripts/vcan-run"
    try:
        state = (_SYS / "operstate").read_text().strip()
        flags = int((_SYS / "flags").read_text().strip(), 16)
    except (OSError, ValueError):
        return None
    if state == "down" or not flags & 0x1:  # IFF_UP
        return f"{VCAN} is down: ip link set up {VCAN} (or run through scripts/vcan-run)"
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    reason = vcan_skip_reason()
    if reason is None:
        return
    if os.environ.get("AFC_REQUIRE_SOCKETCAN") == "1":
        # CI sets this inside the VM: there a missing vcan0 is a failure, not a skip.
        raise pytest.UsageError(f"AFC_REQUIRE_SOCKETCAN=1 but {reason}")
    skip = pytest.mark.skip(reason=reason)
    for item in items:
        if item.get_closest_marker("socketcan") is not None:
            item.add_marker(skip)


@pytest.fixture
def vcan_channel() -> str:
    """The SocketCAN channel name of the tier (``vcan0``)."""
    return VCAN


@pytest.fixture
def can_utils() -> Iterator[None]:
    """Skip when Debian's can-utils (candump, cansend, cangen) are not installed."""
    missing = [t for t in ("candump", "cansend", "cangen") if shutil.which(t) is None]
    if missing:
        pytest.skip(f"can-utils missing ({', '.join(missing)}): apt-get install -y can-utils")
    yield


@pytest.fixture(scope="session")
def can_utils_session() -> Iterator[None]:
    """``can_utils`` for module- and session-scoped fixtures (the node scenarios); with
    AFC_REQUIRE_SOCKETCAN=1 (CI, in the VM) missing can-utils fail instead of skipping."""
    missing = [t for t in ("candump", "cansend", "cangen") if shutil.which(t) is None]
    if missing:
        why = f"can-utils missing ({', '.join(missing)}): apt-get install -y can-utils"
        if os.environ.get("AFC_REQUIRE_SOCKETCAN") == "1":
            pytest.fail(f"AFC_REQUIRE_SOCKETCAN=1 but {why}")
        pytest.skip(why)
    yield


@pytest.fixture(scope="session", autouse=True)
def stall_witness() -> Iterator[None]:
    """The session's stall witness (``stall_watch.py``, see ``vcan_runner.run_scenario``),
    from before the calibration to the end; what it saw is printed at the end."""
    if vcan_skip_reason() is not None:
        yield
        return
    from tests.socketcan.vcan_runner import stall_summary, start_stall_witness

    p = start_stall_witness()
    try:
        yield
    finally:
        p.terminate()
        p.wait(10)
        print(f"\nsocketcan tier: {stall_summary()}", flush=True)


@pytest.fixture(scope="session")
def time_scale() -> float:
    """The tier's time scale K, measured here (in the VM) before any node starts: see
    ``tests/socketcan/calibrate.py``. Printed, so CI's output shows it."""
    from tests.socketcan.calibrate import calibrate

    cal = calibrate(VCAN)
    print(f"\n{cal.line()}", flush=True)
    return cal.k


@pytest.fixture(scope="session")
def drive_time_scale(time_scale: float) -> Callable[[str], float]:
    """K for one drive kind (odrive, cia402): measured for that kind's nodes, as
    ``time_scale`` is for the afc drive's, and never below the tier's K. Printed."""
    from tests.socketcan.calibrate import calibrate

    chosen: dict[str, float] = {}

    def k_for(kind: str) -> float:
        if kind not in chosen:
            cal = calibrate(VCAN, kind)
            print(f"\n{cal.line()}", flush=True)
            chosen[kind] = cal.k if cal.overridden else max(cal.k, time_scale)
        return chosen[kind]

    return k_for
