"""Every NOT_FINITE stop is counted, also the second one of a session (re-armed)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from afc_embedded.control.types import LawStatus
from afc_embedded.runtime.lifecycle import NodeState, StopReason

from .conftest import Rig

RigFactory = Callable[..., Rig]


def test_each_not_finite_stop_counts_once(
    rig_factory: RigFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    rig = rig_factory()
    cascade = rig.controller.cascade
    real = cascade.step
    bad = [False]

    def step(*a: Any) -> Any:
        s, volts, status = real(*a)
        return s, volts, LawStatus(finite=False) if bad[0] else status

    monkeypatch.setattr(cascade, "step", step)
    for n in (1, 2):
        rig.arm()
        rig.run_for(0.5)
        bad[0] = True
        rig.run_for(0.05)
        lc = rig.controller.lifecycle
        assert (lc.state, lc.reason) == (NodeState.SAFE_STOP, StopReason.NOT_FINITE)
        assert rig.controller.counters.not_finite == n
        bad[0] = False
        rig.run_for(0.5)  # the stop brakes at once; re-armed next round
