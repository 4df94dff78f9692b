"""A flat tyre named early and held to the end of the route: the filters that do not
explain it must not wander off and take the verdict away later.

On ``flat-right``, seed 5, the bank named the flat 0.96 s after the onset; the tyre then
went on losing air under the held verdict, and a ``bump-left`` filter explained the rest of
the loss by a gyro zero of its own (-39 mrad/s). It was adopted 27 s after the verdict:
three false decisions, the stable verdict only 42 s after the onset, 0.36 m position RMSE
with compensation on. The documented limits: a stable correct verdict within 5 s of the
onset, no false decision, at most 0.10 m RMSE with compensation on a single-fault scenario.
"""

from __future__ import annotations

import logging
from dataclasses import replace

import pytest

from afc_embedded.config import ControllerConfig
from sim_plant.harness import ClosedLoop, LoopOptions


@pytest.mark.parametrize("seed", [5])
def test_flat_right_stays_named_to_the_end_of_the_route(seed: int) -> None:
    logging.disable(logging.WARNING)
    try:
        cfg = replace(ControllerConfig(), fault_compensation=True)
        loop = ClosedLoop(LoopOptions(controller=cfg, scenario="flat-right", seed=seed))
        try:
            report = loop.run().report
        finally:
            loop.close()
    finally:
        logging.disable(logging.NOTSET)
    d = report["diagnosis"]
    assert report["final_state"] == "DISARMED"
    assert d["hypothesis"] == "flat-right", d
    assert d["false_decisions"] == 0, d
    assert d["delay_s"] is not None and d["delay_s"] <= 5.0, d
    assert report["rmse_position_m"] <= 0.10, report["rmse_position_m"]
