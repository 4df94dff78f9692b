"""Smoke tests of the SocketCAN tier: python-can and can-utils on a real ``vcan0``.

Only python-can and Debian's can-utils are used here (none of the project's code), so a failure
means the tier itself is broken, not the nodes. Skipped without ``vcan0``; run with

    scripts/vcan-run -- .venv/bin/python -m pytest -m socketcan tests/socketcan -s

Bounds are generous on purpose: under QEMU/TCG Python runs tens of times slower than on the host.
"""

from __future__ import annotations

import itertools
import statistics
import subprocess
import time
from collections.abc import Iterator

import can
import pytest

pytestmark = pytest.mark.socketcan

RECV_TIMEOUT = 5.0  # s, per frame; TCG is slow


@pytest.fixture
def pair(vcan_channel: str) -> Iterator[tuple[can.BusABC, can.BusABC]]:
    """Two independent raw CAN sockets on vcan0 (a sender and a receiver)."""
    tx = can.Bus(interface="socketcan", channel=vcan_channel)
    rx = can.Bus(interface="socketcan", channel=vcan_channel)
    try:
        yield tx, rx
    finally:
        tx.shutdown()
        rx.shutdown()


def _recv_id(bus: can.BusABC, arbitration_id: int, timeout: float = RECV_TIMEOUT) -> can.Message:
    """The next frame with this id (other traffic on vcan0 is skipped)."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        msg = bus.recv(timeout=left)
        if msg is not None and msg.arbitration_id == arbitration_id:
            return msg
    raise AssertionError(f"no frame 0x{arbitration_id:X} within {timeout} s")


def test_python_can_send_recv(pair: tuple[can.BusABC, can.BusABC]) -> None:
    tx, rx = pair
    sent = can.Message(arbitration_id=0x321, data=bytes(range(8)), is_extended_id=False)
    tx.send(sent)
    got = _recv_id(rx, 0x321)
    assert bytes(got.data) == bytes(range(8))
    assert got.dlc == 8
    assert not got.is_extended_id
    assert got.channel == "vcan0"
    assert got.timestamp > 0  # kernel receive timestamp


def test_python_can_receives_cansend(vcan_channel: str, can_utils: None) -> None:
    with can.Bus(interface="socketcan", channel=vcan_channel) as rx:
        subprocess.run(["cansend", vcan_channel, "1A5#CAFEF00D"], check=True, timeout=30)
        got = _recv_id(rx, 0x1A5)
    assert bytes(got.data) == bytes.fromhex("CAFEF00D")


def test_candump_sees_python_can_frame(vcan_channel: str, can_utils: None) -> None:
    # candump -n 1 exits after the first frame it sees. We do not know when its socket is
    # bound, so send once every 100 ms until it has seen one (or 30 s pass).
    dump = subprocess.Popen(
        ["candump", "-L", "-n", "1", f"{vcan_channel},7E5:7FF"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        with can.Bus(interface="socketcan", channel=vcan_channel) as tx:
            deadline = time.monotonic() + 30.0
            while dump.poll() is None and time.monotonic() < deadline:
                tx.send(
                    can.Message(
                        arbitration_id=0x7E5, data=b"\xde\xad\xbe\xef", is_extended_id=False
                    )
                )
                time.sleep(0.1)
        out, err = dump.communicate(timeout=10)
    finally:
        if dump.poll() is None:
            dump.kill()
            dump.wait()
    assert dump.returncode == 0, err
    # -L: "(1700000000.123456) vcan0 7E5#DEADBEEF"
    fields = out.split()
    assert fields[1:] == ["vcan0", "7E5#DEADBEEF"], out


def test_kernel_filter_drops_non_matching_id(vcan_channel: str) -> None:
    filters = [{"can_id": 0x123, "can_mask": 0x7FF, "extended": False}]
    with (
        can.Bus(interface="socketcan", channel=vcan_channel, can_filters=filters) as rx,
        can.Bus(interface="socketcan", channel=vcan_channel) as tx,
    ):
        tx.send(can.Message(arbitration_id=0x124, data=b"\x01", is_extended_id=False))
        tx.send(can.Message(arbitration_id=0x123, data=b"\x02", is_extended_id=False))
        tx.send(can.Message(arbitration_id=0x124, data=b"\x03", is_extended_id=False))
        # _recv_internal is below python-can's software filtering: whatever it returns came
        # through the socket, so 0x124 never showing up there means the kernel dropped it.
        seen: list[int] = []
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            msg, already_filtered = rx._recv_internal(timeout=0.5)
            if msg is None:
                break
            assert already_filtered, "python-can did not install the filter in the kernel"
            seen.append(msg.arbitration_id)
    assert seen == [0x123], [hex(i) for i in seen]


def test_send_periodic_uses_bcm_at_about_the_period(
    pair: tuple[can.BusABC, can.BusABC],
) -> None:
    tx, rx = pair
    period, duration = 0.010, 2.0
    msg = can.Message(arbitration_id=0x0F1, data=b"\x00" * 8, is_extended_id=False)
    task = tx.send_periodic(msg, period)
    try:
        # The socketcan interface hands periodic frames to the kernel's broadcast manager.
        assert type(task).__module__.startswith("can.interfaces.socketcan"), type(task)
        stamps: list[float] = []
        deadline = time.monotonic() + duration
        while time.monotonic() < deadline:
            got = rx.recv(timeout=0.5)
            if got is not None and got.arbitration_id == 0x0F1:
                stamps.append(got.timestamp)
    finally:
        task.stop()
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    assert len(gaps) >= 10, f"only {len(stamps)} frames in {duration} s"
    mean, worst = statistics.fmean(gaps), max(gaps)
    print(
        f"\nsend_periodic {period * 1e3:.0f} ms via {type(task).__name__}: {len(stamps)} frames "
        f"in {duration} s, mean gap {mean * 1e3:.2f} ms, worst {worst * 1e3:.2f} ms, "
        f"min {min(gaps) * 1e3:.2f} ms, stdev {statistics.pstdev(gaps) * 1e3:.2f} ms"
    )
    assert 0.5 * period <= mean <= 2.0 * period
    assert worst < 20 * period
    assert len(stamps) >= 0.5 * duration / period
