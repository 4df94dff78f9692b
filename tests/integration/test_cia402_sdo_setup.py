"""``--sdo-setup``: the CiA 402 configuration written by canopen's SDO client to the
simulated drives (canopen LocalNodes), in real time (SDO waits for each reply)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import can
import pytest

from afc_embedded.drives.cia402_setup import configure_drives
from afc_embedded.errors import AfcError
from afc_embedded.protocol.codec import WheelchairCodec
from afc_embedded.runtime.clock import MonotonicClock
from afc_embedded.runtime.scheduler import Executor
from sim_plant import model
from sim_plant.cia402_node import Cia402PlantNode
from sim_plant.scenario import load_scenario

pytestmark = pytest.mark.slow


@pytest.fixture
def plant_on(request: pytest.FixtureRequest) -> Iterator[tuple[str, Cia402PlantNode]]:
    ch = f"afc-sdo-{id(request)}-{time.monotonic_ns()}"
    bus = can.Bus(interface="virtual", channel=ch)
    params = model.ChairParams()
    faults = load_scenario("fault-free").fault_set(params)
    plant = Cia402PlantNode(bus, WheelchairCodec.from_dbc(), params, faults)
    stop = threading.Event()
    th = threading.Thread(
        target=lambda: Executor(MonotonicClock(), [plant.scheduler]).run(should_stop=stop.is_set)
    )
    th.start()
    try:
        yield ch, plant
    finally:
        stop.set()
        th.join(timeout=10)
        bus.shutdown()


def test_sdo_setup_writes_mode_heartbeat_consumer_and_pdos(
    plant_on: tuple[str, Cia402PlantNode],
) -> None:
    ch, plant = plant_on
    bus = can.Bus(interface="virtual", channel=ch)
    try:
        lines = configure_drives(bus, (1, 2), consumer_ms=80)
    finally:
        bus.shutdown()
    assert len(lines) == 2
    for d in plant.drives:
        store = d.local.data_store
        assert store[0x6060][0] == b"\x03"  # profile velocity
        assert store[0x1016][1] == (0x7F << 16 | 80).to_bytes(4, "little")
        assert store[0x6007][0] == b"\x01\x00"
        assert store[0x1A00][1] == (0x60410010).to_bytes(4, "little")  # statusword first
        assert store[0x1600][2] == (0x60FF0020).to_bytes(4, "little")  # target velocity
        assert d.consumer_ns == 80_000_000  # the written consumer time is in force
        assert str(d.local.nmt.state) == "PRE-OPERATIONAL"


def test_sdo_setup_names_a_drive_that_does_not_answer(
    plant_on: tuple[str, Cia402PlantNode],
) -> None:
    ch, _ = plant_on
    bus = can.Bus(interface="virtual", channel=ch)
    try:
        with pytest.raises(AfcError, match=r"CiA 402 node 5: SDO setup failed at 0x6060"):
            configure_drives(bus, (5, 6), response_timeout_s=0.2)
    finally:
        bus.shutdown()
