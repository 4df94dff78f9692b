"""The simulated chair behind the drive protocol a run asks for (``--drive``)."""

from __future__ import annotations

import can

from afc_embedded.control.types import Pose
from afc_embedded.drives.config import DEFAULT_NODE_IDS
from afc_embedded.protocol.codec import WheelchairCodec
from sim_plant import model
from sim_plant.faults import FaultSet
from sim_plant.node import PlantNode

SIM_DIRECTION = (1, -1)  # the simulated right motor is mounted mirrored, as on most chairs


def build_plant(
    kind: str,
    bus: can.BusABC,
    codec: WheelchairCodec,
    params: model.ChairParams,
    faults: FaultSet,
    seed: int = 0,
    initial_pose: Pose | None = None,
    command_timeout_s: float = 0.05,
    node_ids: tuple[int, int] | None = None,
) -> PlantNode:
    ids = node_ids or DEFAULT_NODE_IDS.get(kind, (0, 0))
    if kind == "afc":
        return PlantNode(
            bus, codec, params, faults, seed, initial_pose, command_timeout_s=command_timeout_s
        )
    if kind == "odrive":
        from sim_plant.odrive_node import OdrivePlantNode

        return OdrivePlantNode(
            bus, codec, params, faults, seed, initial_pose, command_timeout_s, ids, SIM_DIRECTION
        )
    if kind == "cia402":
        from sim_plant.cia402_node import Cia402PlantNode

        return Cia402PlantNode(
            bus, codec, params, faults, seed, initial_pose, command_timeout_s, ids, SIM_DIRECTION
        )
    raise ValueError(f"--drive: unknown {kind!r}; expected afc, odrive or cia402")
