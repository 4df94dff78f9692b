"""``afc-controller --drive cia402 --sdo-setup``: configure the drives by SDO before the loop.

Writes, with canopen's SDO client and PDO ``save()``, what the controller expects of each
drive (the shipped EDS, ``afc-cia402-drive.eds``): NMT PRE-OPERATIONAL first; modes of
operation 0x6060 = 3 (profile velocity); producer heartbeat 0x1017; the heartbeat consumer
0x1016 sub 1 = controller node 127 with the given consumer time; abort connection option
0x6007 = 1 (fault on a lost controller); RPDO1, TPDO1 and TPDO2 communication and mapping
parameters. Real time only: SDO waits for each reply, so canopen's own receive thread (a
python-can ``Notifier``) runs for the duration of the setup, and is stopped before the
control loop takes the bus over.
"""

from __future__ import annotations

from pathlib import Path

import can
import canopen

from afc_embedded.drives.canopen_net import load_od
from afc_embedded.drives.cia402 import CONTROLLER_NODE_ID
from afc_embedded.errors import AfcError


def configure_drives(
    bus: can.BusABC,
    node_ids: tuple[int, int],
    consumer_ms: int = 50,
    eds: str | Path | None = None,
    response_timeout_s: float = 1.0,
) -> list[str]:
    """Configure both drives; one report line per drive. Raises AfcError naming the drive and
    the object that could not be written."""
    net = canopen.Network(bus)
    net.notifier = can.Notifier(bus, net.listeners, 0.05)
    lines = []
    try:
        for nid in node_ids:
            node = canopen.RemoteNode(nid, load_od(nid, eds))
            net.add_node(node)
            node.sdo.RESPONSE_TIMEOUT = response_timeout_s
            what = "NMT PRE-OPERATIONAL"
            try:
                node.nmt.state = "PRE-OPERATIONAL"
                what = "0x6060 modes of operation"
                node.sdo[0x6060].raw = 3
                what = "0x1017 producer heartbeat time"
                node.sdo[0x1017].raw = int(node.object_dictionary[0x1017].default)
                what = "0x1016 consumer heartbeat time"
                node.sdo[0x1016][1].raw = (CONTROLLER_NODE_ID << 16) | consumer_ms
                what = "0x6007 abort connection option"
                node.sdo[0x6007].raw = 1
                what = "TPDO mapping"
                node.tpdo.read(from_od=True)
                node.tpdo.save()
                what = "RPDO mapping"
                node.rpdo.read(from_od=True)
                node.rpdo.save()
            except (canopen.SdoCommunicationError, canopen.SdoAbortedError) as e:
                raise AfcError(f"CiA 402 node {nid}: SDO setup failed at {what}: {e}") from None
            lines.append(
                f"node {nid}: profile velocity, heartbeat consumer {consumer_ms} ms of node "
                f"{CONTROLLER_NODE_ID}, PDOs as in the EDS"
            )
    finally:
        net.notifier.stop()
    return lines
