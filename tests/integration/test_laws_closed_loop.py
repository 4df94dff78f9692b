"""Every law tracks the fault-free circuit through the full CAN stack (plant, supervisor,
controller and scorer on the virtual bus); the MPC respects every constraint on every step of
a run; a live switch ANTIFRAGILE -> ADAPTIVE shows no step in the set-points."""

from __future__ import annotations

import itertools
from dataclasses import replace
from typing import Any

import pytest

from afc_embedded.config import ControllerConfig
from sim_plant.harness import ClosedLoop, LoopOptions

pytestmark = pytest.mark.slow

# fault-free bounds of the project's acceptance: position RMSE (m), heading RMSE (rad)
BOUNDS = {
    "antifragile": (0.05, 0.10),
    "robust": (0.05, 0.10),
    "adaptive": (0.05, 0.10),
    "resilient": (0.30, None),
}


def run(opts: LoopOptions, hook: Any = None) -> dict[str, Any]:
    loop = ClosedLoop(opts)
    try:
        if hook is not None:
            hook(loop)
        return loop.run().report
    finally:
        loop.close()


@pytest.mark.parametrize("name", list(BOUNDS))
def test_law_tracks_the_fault_free_circuit(name: str) -> None:
    r = run(LoopOptions(controller=ControllerConfig(controller=name)))
    pos, head = BOUNDS[name]
    assert r["final_state"] == "DISARMED" and r["stop_reason"] == "TRAJECTORY_DONE"
    assert r["rmse_position_m"] <= pos
    if head is not None:
        assert r["rmse_heading_rad"] <= head
    assert r["samples_scored"] > 6000


def test_mpc_respects_every_constraint_on_every_step() -> None:
    cfg = ControllerConfig(controller="adaptive")
    applied: list[tuple[float, float]] = []

    def hook(loop: ClosedLoop) -> None:
        law: Any = loop.controller.laws["adaptive"].outer
        step = law.step

        def recording(s: Any, ref: Any, meas: Any, dt: float) -> Any:
            out = step(s, ref, meas, dt)
            applied.append((out[1].v_mps, out[1].omega_radps))
            return out

        law.step = recording

    run(LoopOptions(controller=cfg, duration_s=30.0), hook)
    # fallbacks (solver past its time budget on a loaded machine) are projected too
    assert len(applied) > 500
    # defaults: v in [0, 1.7] m/s, |omega| <= 2 rad/s, |dv| <= 1.5 m/s^2 * 0.05 s,
    # |d omega| <= 4 rad/s^2 * 0.05 s per outer step
    for v, w in applied:
        assert 0.0 <= v <= 1.7 and abs(w) <= 2.0
    for (v0, w0), (v1, w1) in itertools.pairwise(applied):
        assert abs(v1 - v0) <= 0.075 + 1e-12
        assert abs(w1 - w0) <= 0.2 + 1e-12


def test_live_switch_is_bumpless_and_still_tracks() -> None:
    # ControllerSelect 3 = ADAPTIVE, at 30 s
    r = run(LoopOptions(controller=ControllerConfig(), switches=((30.0, 3),)))
    (ev,) = r["law_switches"]
    assert (ev["from"], ev["to"]) == ("antifragile", "adaptive")
    assert r["active_controller"] == "adaptive"
    print(
        f"largest wheel set-point change per tick at the switch: "
        f"{ev['max_target_step_after_radps']:.4f} rad/s "
        f"(before it: {ev['max_target_step_before_radps']:.4f}); motor voltage "
        f"{ev['max_volt_step_after_v']:.3f} V (before: {ev['max_volt_step_before_v']:.3f})"
    )
    # one outer period's largest allowed change of a wheel target under the shared limits:
    # (1.5 m/s^2 * 0.05 s + 0.30 m * 4 rad/s^2 * 0.05 s) / 0.30 m = 0.45 rad/s
    assert ev["max_target_step_after_radps"] <= 0.45
    # and no larger than the normal change of the periods just before the switch, with margin
    assert ev["max_target_step_after_radps"] <= 2.0 * ev["max_target_step_before_radps"] + 0.02
    assert r["rmse_position_m"] <= 0.05


def test_unknown_section_key_is_an_error() -> None:
    from afc_embedded.errors import ConfigError

    cfg = replace(ControllerConfig(), law_params={"adaptive": {"horizn": 10}})
    with pytest.raises(ConfigError, match="horizn"):
        cfg.validate()
