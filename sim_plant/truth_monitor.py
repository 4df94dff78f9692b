"""Ground-truth figures of a closed-loop run that the controller itself cannot see.

Watched every executor tick by the harness: the chair's true top speed (from the plant's
state and its wheel effects, not from the encoders, which may lie) and the delay from the
first scenario fault's onset to the controller stopping (leaving RUNNING for any reason
but the end of the route; None when it did not stop).
"""

from __future__ import annotations

from typing import Any

from afc_embedded.runtime.controller_node import ControllerNode
from afc_embedded.runtime.lifecycle import NodeState, StopReason
from sim_plant.model import true_body_rates
from sim_plant.node import PlantNode


class TruthMonitor:
    def __init__(self, plant: PlantNode, controller: ControllerNode) -> None:
        self.plant = plant
        self.controller = controller
        self.max_true_speed_mps = 0.0
        self.stop_t_s: float | None = None  # plant time the controller left RUNNING
        self._was_running = False

    def tick(self) -> None:
        st = self.plant.state
        v, _ = true_body_rates(self.plant.params, st, self.plant.faults.effects(st.t_s, st))
        self.max_true_speed_mps = max(self.max_true_speed_mps, abs(v))
        lc = self.controller.lifecycle
        running = lc.state is NodeState.RUNNING
        # A stop, not the normal end of the route (TRAJECTORY_DONE has no stop delay).
        if self._was_running and not running and lc.reason is not StopReason.TRAJECTORY_DONE:
            onset = self.fault_onset_s()
            if self.stop_t_s is None and (onset is None or st.t_s >= onset):
                self.stop_t_s = st.t_s
        self._was_running = running

    def fault_onset_s(self) -> float | None:
        """Plant time of the first scenario fault (onsets count from the start of motion)."""
        started = self.plant._motion_started_s
        faults = self.plant._scenario_faults
        if started is None or not faults:
            return None
        return started + min(f.onset_s for f in faults)

    def report(self) -> dict[str, Any]:
        onset = self.fault_onset_s()
        delay = None
        if onset is not None and self.stop_t_s is not None:
            delay = self.stop_t_s - onset
        return {
            "max_true_speed_mps": self.max_true_speed_mps,
            "fault_onset_s": onset,
            "stop_delay_s": delay,
        }
