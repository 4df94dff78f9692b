"""Scoring the diagnosis bank against the plant's ground truth (the TESTER's side).

What the bank should say about a fault, by type and wheel: a flat tyre is ``flat-<wheel>``,
a bump ``bump-<wheel>``, a slip ``flat-<wheel>`` (to the gyro a slipping wheel rolls on a
smaller radius, and the compensation treats it so), a gyro bias ``gyro-bias`` or
``nominal``. Sensor and bus faults other than the gyro's have no tyre verdict: ``nominal``
or ``unavailable`` are right for them, anything else is a false decision.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from sim_plant.faults import FaultSpec, FaultType, Wheel

__all__ = ["effective_radii", "expected_label", "score_diagnosis"]

# Seconds after a fault ends during which a verdict still counts as explained by it.
GRACE_S = 5.0


def expected_label(f: FaultSpec) -> str | None:
    """The verdict a fault should produce, or None when it has no tyre verdict."""
    if f.type in (FaultType.FLAT, FaultType.SLIP, FaultType.BUMP) and f.wheel is not Wheel.BOTH:
        kind = "bump" if f.type is FaultType.BUMP else "flat"
        side = "left" if f.wheel is Wheel.LEFT else "right"
        return f"{kind}-{side}"
    if f.type is FaultType.GYRO_BIAS:
        return "gyro-bias"
    return None


def effective_radii(
    faults: Sequence[FaultSpec], base: tuple[float, float], t_s: float
) -> tuple[float, float]:
    """Each wheel's effective rolling radius at ``t_s``: a flat's loss so far, a bump's mean
    raise (half its amplitude), a slip's (1 - s) on the contact speed."""
    r = [base[0], base[1]]
    for f in faults:
        if not f.active(t_s) or f.wheel is None:
            continue
        sides = [i for i, on in enumerate((f.wheel.has_left(), f.wheel.has_right())) if on]
        for i in sides:
            if f.type is FaultType.FLAT:
                r[i] -= f.amplitude * (1.0 - math.exp(-(t_s - f.onset_s) / f.tau_s))
            elif f.type is FaultType.BUMP:
                r[i] += 0.5 * f.amplitude
    for f in faults:
        if f.active(t_s) and f.type is FaultType.SLIP and f.wheel is not None:
            if f.wheel.has_left():
                r[0] *= 1.0 - f.amplitude
            if f.wheel.has_right():
                r[1] *= 1.0 - f.amplitude
    return r[0], r[1]


def score_diagnosis(
    t_s: Sequence[float],
    decisions: Sequence[str],
    faults: Sequence[FaultSpec],
    final_radii: tuple[float, float],
    true_radii: tuple[float, float],
    end_s: float,
) -> dict[str, Any]:
    """The report's ``diagnosis`` block from the bank's trace and the faults (absolute onsets).

    ``delay_s``: from the first tyre fault's onset to the verdict that names it and holds
    until that fault ends (or the run ends); None without a tyre fault or a right verdict.
    ``false_decisions``: verdicts, taken up, that no fault active within ``GRACE_S`` explains.
    """
    labelled = [(f, expected_label(f)) for f in faults]
    tyre = sorted(
        (f for f, lab in labelled if lab is not None and lab != "gyro-bias"),
        key=lambda f: f.onset_s,
    )
    false = 0
    prev = "nominal"
    for t, d in zip(t_s, decisions, strict=True):
        if d != prev and d not in ("nominal", "unavailable"):
            ok = any(
                lab == d
                and f.onset_s <= t
                and (f.duration_s == 0.0 or t < f.onset_s + f.duration_s + GRACE_S)
                for f, lab in labelled
            )
            false += 0 if ok else 1
        prev = d
    delay: float | None = None
    if tyre:
        f = tyre[0]
        want = expected_label(f)
        end = end_s if f.duration_s == 0.0 else min(end_s, f.onset_s + f.duration_s)
        start: float | None = None
        for t, d in zip(t_s, decisions, strict=True):
            if t < f.onset_s:
                continue
            if t >= end:
                break
            start = (t if start is None else start) if d == want else None
        delay = None if start is None else start - f.onset_s
    return {
        "hypothesis": decisions[-1] if decisions else "nominal",
        "delay_s": delay,
        "false_decisions": false,
        "radius_error_m": {
            "left": final_radii[0] - true_radii[0],
            "right": final_radii[1] - true_radii[1],
        },
        "expected": [lab for _, lab in labelled if lab is not None],
        "onsets_s": [f.onset_s for f, lab in labelled if lab is not None],
    }


def diagnosis_report(controller: Any, plant: Any, end_s: float) -> dict[str, Any]:
    """``score_diagnosis`` for a finished closed loop (a ControllerNode and a PlantNode that
    shared one clock from t = 0)."""
    task = controller.diagnosis
    tr = task.trace
    faults = plant.faults.faults
    base = plant.faults.base_radii
    t_end = plant.t_s
    out = score_diagnosis(
        tr.t_s if tr is not None else [],
        tr.decisions if tr is not None else [],
        faults,
        task.radii(),
        effective_radii(faults, base, t_end),
        end_s,
    )
    out["compensation"] = task.compensate
    return out
