"""This project's own DBC: ``MotorCommand`` out, ``WheelEncoders`` in (the default drive)."""

from __future__ import annotations

import can

from afc_embedded.drives.base import DriveAdapter, DriveCommandTick, WheelSample
from afc_embedded.protocol.codec import WheelchairCodec

MODE_BRAKE, MODE_VOLTAGE = 0, 1


class AfcDrive(DriveAdapter):
    """The motor drivers speak ``dbc/afc_wheelchair.dbc``: voltage set-points, E2E-protected
    encoder counts whose counter gives the sample interval."""

    kind = "afc"
    velocity_setpoints = False
    consumed = ("WheelEncoders", "PlantStatus")

    def __init__(self, codec: WheelchairCodec) -> None:
        self.codec = codec
        self.feedback_period_s = codec.cycle_time_s("WheelEncoders")
        self._last_counter: int | None = None
        self._samples: list[WheelSample] = []

    def on_decoded(self, name: str, signals: dict[str, float], now_ns: int) -> bool:
        if name != "WheelEncoders":
            return False
        counter = int(signals["E2E_Counter"])
        # The sample interval comes from the sender's counter, not our receive time: receive
        # jitter across processes must not become speed noise.
        steps = 1 if self._last_counter is None else (counter - self._last_counter) % 16
        self._last_counter = counter
        counts = (int(signals["LeftCount"]), int(signals["RightCount"]))
        self._samples.append(WheelSample(counts, 1 if steps < 1 else steps))  # max(steps, 1)
        return True

    def feedback_ids(self) -> list[int]:
        return [self.codec.frame_id("WheelEncoders")]

    def take_samples(self) -> list[WheelSample]:
        out, self._samples = self._samples, []
        return out

    def commands(self, tick: DriveCommandTick) -> list[can.Message]:
        mode = MODE_BRAKE if tick.brake else MODE_VOLTAGE
        return [
            self.codec.encode(
                "MotorCommand",
                {"Mode": mode, "LeftSetpoint": tick.left, "RightSetpoint": tick.right},
            )
        ]

    def shutdown(self) -> list[can.Message]:
        return [
            self.codec.encode(
                "MotorCommand", {"Mode": MODE_BRAKE, "LeftSetpoint": 0.0, "RightSetpoint": 0.0}
            )
        ]
