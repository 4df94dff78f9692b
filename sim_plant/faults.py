"""Fault models: physical (wheel effects), sensor (read-outs) and bus (what to do with a frame).

Pure code. Randomness comes from the caller (a ``random.Random`` or ``numpy.random.Generator``
for sensor noise) or, for frames, from a counter-based hash of (seed, message, time), so a
``FrameFaultPlan`` gives the same answer for the same question in any call order.

A fault is active for ``onset_s <= t < onset_s + duration_s`` (``duration_s == 0``: for good).
When it ends its effect stops at once (the cascade's "fault-free from 62 s" needs that).
What ``amplitude`` means depends on the type; see ``FaultType`` and docs/plant.md.
"""

from __future__ import annotations

import hashlib
import math
import random
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from enum import Enum, IntFlag

import numpy as np

from sim_plant.model import (
    ChairParams,
    PlantState,
    WheelEffects,
    encoder_counts,
    true_body_rates,
)

__all__ = [
    "DBC_FAULT_TYPES",
    "DEFAULT_AMPLITUDE",
    "DEFAULT_PROBABILITY",
    "FaultFlag",
    "FaultSet",
    "FaultSpec",
    "FaultType",
    "FrameAction",
    "FrameFaultPlan",
    "Rng",
    "SensorState",
    "Wheel",
]

Rng = random.Random | np.random.Generator


class FaultType(str, Enum):
    """Fault kinds. Amplitude meaning in brackets; ``probability`` is per reading / frame."""

    FLAT = "flat"  # radius loss in m (0.04: 0.30 -> 0.26), time constant tau_s
    BUMP = "bump"  # radius raise in m, up to a (0.015), period from the shaft or period_s
    SLIP = "slip"  # slip ratio s in [0, 1)
    BLOCKED = "blocked"  # wheel jammed at rest (amplitude unused)
    ENCODER_STUCK = "encoder_stuck"  # counts frozen at the last value before onset (unused)
    ENCODER_NOISE = "encoder_noise"  # sigma in counts, added to each reading
    ENCODER_SPIKE = "encoder_spike"  # jump of +-amplitude counts with `probability`
    ENCODER_DROPOUT = "encoder_dropout"  # reading missing (None) with `probability` (unused)
    GYRO_BIAS = "gyro_bias"  # bias in rad/s (may be negative)
    GYRO_NOISE = "gyro_noise"  # extra white-noise sigma in rad/s
    GYRO_STUCK = "gyro_stuck"  # rate frozen at the last value before onset (unused)
    FRAME_DROP = "frame_drop"  # frame not sent with `probability` (unused)
    FRAME_DELAY = "frame_delay"  # frame sent amplitude seconds late, with `probability`
    FRAME_DUPLICATE = "frame_duplicate"  # frame sent twice with `probability` (unused)
    FRAME_CORRUPT = "frame_corrupt"  # `bits` random payload bits flipped with `probability`
    NODE_SILENT = "node_silent"  # the plant sends nothing at all (amplitude unused)
    ENCODER_INVERTED = "encoder_inverted"  # counts run backwards from onset (unused)
    ENCODER_JUMP = "encoder_jump"  # counts offset by amplitude counts from onset
    DRIVER_FAULT = "driver_fault"  # the motor driver reports FAULT and brakes (unused)


PHYSICAL = frozenset({FaultType.FLAT, FaultType.BUMP, FaultType.SLIP, FaultType.BLOCKED})
ENCODER = frozenset(
    {
        FaultType.ENCODER_STUCK,
        FaultType.ENCODER_NOISE,
        FaultType.ENCODER_SPIKE,
        FaultType.ENCODER_DROPOUT,
        FaultType.ENCODER_INVERTED,
        FaultType.ENCODER_JUMP,
    }
)
GYRO = frozenset({FaultType.GYRO_BIAS, FaultType.GYRO_NOISE, FaultType.GYRO_STUCK})
BUS = frozenset(
    {
        FaultType.FRAME_DROP,
        FaultType.FRAME_DELAY,
        FaultType.FRAME_DUPLICATE,
        FaultType.FRAME_CORRUPT,
        FaultType.NODE_SILENT,
    }
)
# Types whose fault belongs to one wheel (or both).
WHEELED = PHYSICAL | ENCODER

# The paper's fault sizes (docs/plant.md); scenario files use them when amplitude is left out.
DEFAULT_AMPLITUDE: Mapping[FaultType, float] = {
    FaultType.FLAT: 0.04,
    FaultType.BUMP: 0.015,
    FaultType.SLIP: 0.15,
    FaultType.ENCODER_NOISE: 2.0,
    FaultType.ENCODER_SPIKE: 1000.0,
    FaultType.GYRO_BIAS: 0.05,
    FaultType.GYRO_NOISE: 0.02,
    FaultType.FRAME_DELAY: 0.005,
    FaultType.ENCODER_JUMP: 200.0,
}


# Default `probability` where 1.0 would make no sense (a spike on every reading is an offset).
DEFAULT_PROBABILITY: Mapping[FaultType, float] = {FaultType.ENCODER_SPIKE: 0.02}

# FaultInject.FaultType labels in the DBC (CLEAR, 0, is handled by the node).
DBC_FAULT_TYPES: Mapping[str, FaultType] = {
    "FLAT_TYRE": FaultType.FLAT,
    "BUMP": FaultType.BUMP,
    "SLIP": FaultType.SLIP,
    "ENCODER_STUCK": FaultType.ENCODER_STUCK,
    "ENCODER_NOISE": FaultType.ENCODER_NOISE,
    "ENCODER_SPIKE": FaultType.ENCODER_SPIKE,
    "ENCODER_DROPOUT": FaultType.ENCODER_DROPOUT,
    "GYRO_BIAS": FaultType.GYRO_BIAS,
    "FRAME_DROP": FaultType.FRAME_DROP,
    "FRAME_DELAY": FaultType.FRAME_DELAY,
    "FRAME_DUPLICATE": FaultType.FRAME_DUPLICATE,
    "FRAME_CORRUPT": FaultType.FRAME_CORRUPT,
    "NODE_SILENT": FaultType.NODE_SILENT,
    "GYRO_NOISE": FaultType.GYRO_NOISE,
    "GYRO_STUCK": FaultType.GYRO_STUCK,
    "BLOCKED": FaultType.BLOCKED,
    "ENCODER_INVERTED": FaultType.ENCODER_INVERTED,
    "ENCODER_JUMP": FaultType.ENCODER_JUMP,
    "DRIVER_FAULT": FaultType.DRIVER_FAULT,
}
# Types that carry no size: over CAN their one Amplitude is the probability (0 = always).
_AMPLITUDE_IS_PROBABILITY = frozenset(
    {
        FaultType.ENCODER_DROPOUT,
        FaultType.FRAME_DROP,
        FaultType.FRAME_DUPLICATE,
        FaultType.FRAME_CORRUPT,
    }
)


class Wheel(str, Enum):
    LEFT = "left"
    RIGHT = "right"
    BOTH = "both"

    def has_left(self) -> bool:
        return self is not Wheel.RIGHT

    def has_right(self) -> bool:
        return self is not Wheel.LEFT


class FaultFlag(IntFlag):
    """``PlantStatus.ActiveFaults`` bits. Bit 8 (blocked wheel) is an addition to the brief."""

    FLAT_LEFT = 1 << 0
    FLAT_RIGHT = 1 << 1
    BUMP_LEFT = 1 << 2
    BUMP_RIGHT = 1 << 3
    SLIP = 1 << 4
    ENCODER = 1 << 5
    GYRO = 1 << 6
    BUS = 1 << 7
    BLOCKED = 1 << 8
    DRIVER = 1 << 9


def _finite(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")


@dataclass(frozen=True, slots=True, kw_only=True)
class FaultSpec:
    """One fault. Field errors raise ValueError naming the field and what was expected.

    ``wheel`` is required for physical and encoder faults and must be None otherwise.
    ``period_s`` (bump): None follows the motor shaft (wheel angle x gear ratio), else a fixed
    time period. ``tau_s``: flat-tyre time constant. ``message``: frame faults only, None =
    every message the plant sends. ``bits``: payload bits flipped per corrupted frame.
    """

    type: FaultType
    wheel: Wheel | None = None
    amplitude: float = 0.0  # see FaultType; scenarios fill DEFAULT_AMPLITUDE when absent
    onset_s: float = 0.0
    duration_s: float = 0.0
    probability: float = 1.0
    period_s: float | None = None
    tau_s: float = 5.0
    message: str | None = None
    bits: int = 1

    def __post_init__(self) -> None:
        if not isinstance(self.type, FaultType):
            raise ValueError(f"type: expected one of {[t.value for t in FaultType]}")
        for name in ("amplitude", "onset_s", "duration_s", "probability", "tau_s"):
            _finite(name, getattr(self, name))
        if self.type is not FaultType.GYRO_BIAS and self.amplitude < 0.0:
            raise ValueError(
                f"amplitude: expected >= 0 for {self.type.value}, got {self.amplitude}"
            )
        if self.type is FaultType.SLIP and not self.amplitude < 1.0:
            raise ValueError(f"amplitude: slip ratio must be < 1, got {self.amplitude}")
        if self.onset_s < 0.0:
            raise ValueError(f"onset_s: expected >= 0, got {self.onset_s}")
        if self.duration_s < 0.0:
            raise ValueError(f"duration_s: expected >= 0 (0 = permanent), got {self.duration_s}")
        if not 0.0 < self.probability <= 1.0:
            raise ValueError(f"probability: expected 0 < p <= 1, got {self.probability}")
        if self.tau_s <= 0.0:
            raise ValueError(f"tau_s: expected > 0, got {self.tau_s}")
        if self.period_s is not None:
            _finite("period_s", self.period_s)
            if self.period_s <= 0.0:
                raise ValueError(f"period_s: expected > 0, got {self.period_s}")
        if self.type in WHEELED:
            if not isinstance(self.wheel, Wheel):
                raise ValueError(f"wheel: expected left, right or both for {self.type.value}")
        elif self.wheel is not None:
            raise ValueError(f"wheel: not used by {self.type.value}, got {self.wheel!r}")
        if self.message is not None and self.type not in BUS:
            raise ValueError(f"message: only frame faults take a message, not {self.type.value}")
        if (
            isinstance(self.bits, bool)
            or not isinstance(self.bits, int)
            or not 1 <= self.bits <= 64
        ):
            raise ValueError(f"bits: expected an integer 1..64, got {self.bits!r}")

    @classmethod
    def from_inject(
        cls,
        type_label: str,
        wheel_label: str,
        amplitude: float,
        onset_s: float,
        duration_s: float,
    ) -> FaultSpec:
        """A fault from a decoded ``FaultInject`` frame (DBC enum labels, SI values).

        ``onset_s`` is absolute plant time: the node adds the frame's relative Onset to its
        clock. The wheel is ignored for types without one. Amplitude 0 takes the type's
        default size; for dropout/drop/duplicate/corrupt the amplitude is the probability.
        Raises ValueError (unknown label, bad value) like the constructor.
        """
        if type_label not in DBC_FAULT_TYPES:
            raise ValueError(f"type: unknown FaultInject type {type_label!r}")
        ftype = DBC_FAULT_TYPES[type_label]
        wheel = Wheel(wheel_label.lower()) if ftype in WHEELED else None
        probability = DEFAULT_PROBABILITY.get(ftype, 1.0)
        if ftype in _AMPLITUDE_IS_PROBABILITY:
            probability = amplitude if amplitude != 0.0 else 1.0
            amplitude = 0.0
        elif amplitude == 0.0:
            amplitude = DEFAULT_AMPLITUDE.get(ftype, 0.0)
        return cls(
            type=ftype,
            wheel=wheel,
            amplitude=amplitude,
            onset_s=onset_s,
            duration_s=duration_s,
            probability=probability,
        )

    def active(self, t_s: float) -> bool:
        if t_s < self.onset_s:
            return False
        return self.duration_s == 0.0 or t_s < self.onset_s + self.duration_s


@dataclass(frozen=True, slots=True)
class FrameAction:
    """What the node does with one frame. Nominal: send once, now, unchanged.

    ``flip_bits`` are payload bit indices, bit i = byte i // 8, bit i % 8 (LSB = 0), for an
    8-byte classic CAN payload; apply them after E2E protection so the receiver sees the damage.
    """

    drop: bool = False
    copies: int = 1
    delay_s: float = 0.0
    flip_bits: tuple[int, ...] = ()

    @property
    def nominal(self) -> bool:
        return not self.drop and self.copies == 1 and self.delay_s == 0.0 and not self.flip_bits


_SEND = FrameAction()


def _unit(seed: int, *key: object) -> float:
    """Uniform [0, 1) from a hash of (seed, key): order-independent, process-independent."""
    digest = hashlib.blake2b(repr((seed, *key)).encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") / 2.0**64


@dataclass(frozen=True, slots=True)
class FrameFaultPlan:
    """Bus faults as a pure function of (t_s, message name).

    Same seed and question -> same answer. ``t_s`` identifies the frame: pass the frame's
    scheduled send time (the decision key is t rounded to the microsecond).
    """

    faults: tuple[FaultSpec, ...] = ()
    seed: int = 0

    def action(self, t_s: float, message: str) -> FrameAction:
        t_us = round(t_s * 1e6)
        drop = False
        copies = 1
        delay = 0.0
        flips: list[int] = []
        for idx, f in enumerate(self.faults):
            if f.type not in BUS or not f.active(t_s):
                continue
            if f.type is FaultType.NODE_SILENT:
                return FrameAction(drop=True)
            if f.message is not None and f.message != message:
                continue
            if f.probability < 1.0 and _unit(self.seed, idx, message, t_us) >= f.probability:
                continue
            if f.type is FaultType.FRAME_DROP:
                drop = True
            elif f.type is FaultType.FRAME_DUPLICATE:
                copies = 2
            elif f.type is FaultType.FRAME_DELAY:
                delay = max(delay, f.amplitude)
            elif f.type is FaultType.FRAME_CORRUPT:
                # Distinct bits: a repeated index would cancel itself out.
                picked: set[int] = set()
                j = 0
                while len(picked) < f.bits:
                    picked.add(int(_unit(self.seed, idx, message, t_us, "bit", j) * 64))
                    j += 1
                flips.extend(sorted(picked))
        if drop:
            return FrameAction(drop=True)
        if copies == 1 and delay == 0.0 and not flips:
            return _SEND
        return FrameAction(copies=copies, delay_s=delay, flip_bits=tuple(flips))


@dataclass(frozen=True, slots=True)
class SensorState:
    """Memory the sensor faults need: the last good readings (for stuck sensors)."""

    last_counts: tuple[int, int] = (0, 0)
    last_gyro_radps: float = 0.0
    # The true counts behind ``last_counts`` (an inverted encoder runs off their deltas).
    last_true: tuple[int, int] | None = None


def _gauss(rng: Rng, sigma: float) -> float:
    if sigma == 0.0:
        return 0.0
    if isinstance(rng, random.Random):
        return rng.gauss(0.0, sigma)
    return float(rng.normal(0.0, sigma))


def _uniform(rng: Rng) -> float:
    return rng.random() if isinstance(rng, random.Random) else float(rng.random())


@dataclass(frozen=True, slots=True)
class FaultSet:
    """All faults of a run, combined. Immutable: ``with_fault``/``cleared`` return new sets.

    Combination rules: flat and bump add to the radius (r - loss + raise); slips compose as
    1 - (1 - s1)(1 - s2); encoder/gyro faults apply in list order; frame faults via
    ``FrameFaultPlan``.
    """

    params: ChairParams
    faults: tuple[FaultSpec, ...] = ()
    seed: int = 0
    # The wheels' true rolling radii (left, right) before any fault; None: both nominal.
    radii: tuple[float, float] | None = None
    _plan: FrameFaultPlan = field(init=False, repr=False, compare=False)
    _nominal: WheelEffects = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        r0 = self.params.wheel_radius_m
        base = self.radii if self.radii is not None else (r0, r0)
        for name, r in zip(("radii[0]", "radii[1]"), base, strict=True):
            if isinstance(r, bool) or not isinstance(r, (int, float)) or not 0.0 < r < 2.0:
                raise ValueError(f"{name}: expected a wheel radius 0 < r < 2 m, got {r!r}")
        for i, f in enumerate(self.faults):
            if not isinstance(f, FaultSpec):
                raise ValueError(f"fault[{i}]: expected a FaultSpec, got {f!r}")
            if f.type is FaultType.FLAT and f.amplitude >= min(base):
                raise ValueError(
                    f"fault[{i}].amplitude: flat-tyre loss {f.amplitude} m must be below the "
                    f"wheel radius {min(base)} m"
                )
        object.__setattr__(self, "_plan", FrameFaultPlan(self.faults, self.seed))
        object.__setattr__(self, "_nominal", WheelEffects(float(base[0]), float(base[1])))

    @property
    def base_radii(self) -> tuple[float, float]:
        """Each wheel's true rolling radius before any fault (left, right)."""
        return self._nominal.radius_left_m, self._nominal.radius_right_m

    def with_fault(self, spec: FaultSpec) -> FaultSet:
        return replace(self, faults=(*self.faults, spec))

    def cleared(self) -> FaultSet:
        return replace(self, faults=())

    # -- physical -----------------------------------------------------------------------
    def effects(self, t_s: float, state: PlantState) -> WheelEffects:
        """Wheel effects at (t_s, state); pass ``fault_set.effects`` to ``model.step``."""
        rl0, rr0 = self._nominal.radius_left_m, self._nominal.radius_right_m
        rl, rr = rl0, rr0
        keep_l = keep_r = 1.0  # products of (1 - s)
        bl = br = False
        for f in self.faults:
            if f.type not in PHYSICAL or not f.active(t_s):
                continue
            assert f.wheel is not None
            left, right = f.wheel.has_left(), f.wheel.has_right()
            if f.type is FaultType.FLAT:
                d = f.amplitude * (1.0 - math.exp(-(t_s - f.onset_s) / f.tau_s))
                rl -= d if left else 0.0
                rr -= d if right else 0.0
            elif f.type is FaultType.BUMP:
                if f.period_s is None:
                    # Eccentric motor shaft: one raise per shaft turn (wheel angle x N).
                    n = self.params.gear_ratio
                    rl += f.amplitude * 0.5 * (1.0 - math.cos(n * state.theta_left_rad)) * left
                    rr += f.amplitude * 0.5 * (1.0 - math.cos(n * state.theta_right_rad)) * right
                else:
                    ph = 2.0 * math.pi * (t_s - f.onset_s) / f.period_s
                    raise_m = f.amplitude * 0.5 * (1.0 - math.cos(ph))
                    rl += raise_m * left
                    rr += raise_m * right
            elif f.type is FaultType.SLIP:
                keep_l *= (1.0 - f.amplitude) if left else 1.0
                keep_r *= (1.0 - f.amplitude) if right else 1.0
            else:  # BLOCKED
                bl = bl or left
                br = br or right
        if rl == rl0 and rr == rr0 and keep_l == 1.0 and keep_r == 1.0 and not (bl or br):
            return self._nominal  # same object: step() then skips the mass-matrix update
        return WheelEffects(rl, rr, 1.0 - keep_l, 1.0 - keep_r, bl, br)

    # -- flags --------------------------------------------------------------------------
    def active_flags(self, t_s: float) -> int:
        """``PlantStatus.ActiveFaults`` bitfield at t_s (see ``FaultFlag``)."""
        flags = FaultFlag(0)
        for f in self.faults:
            if not f.active(t_s):
                continue
            left = f.wheel is not None and f.wheel.has_left()
            right = f.wheel is not None and f.wheel.has_right()
            if f.type is FaultType.FLAT:
                flags |= (FaultFlag.FLAT_LEFT if left else 0) | (
                    FaultFlag.FLAT_RIGHT if right else 0
                )
            elif f.type is FaultType.BUMP:
                flags |= (FaultFlag.BUMP_LEFT if left else 0) | (
                    FaultFlag.BUMP_RIGHT if right else 0
                )
            elif f.type is FaultType.SLIP:
                flags |= FaultFlag.SLIP
            elif f.type is FaultType.BLOCKED:
                flags |= FaultFlag.BLOCKED
            elif f.type in ENCODER:
                flags |= FaultFlag.ENCODER
            elif f.type in GYRO:
                flags |= FaultFlag.GYRO
            elif f.type is FaultType.DRIVER_FAULT:
                flags |= FaultFlag.DRIVER
            else:
                flags |= FaultFlag.BUS
        return int(flags)

    # -- sensors ------------------------------------------------------------------------
    def read_encoders(
        self, state: PlantState, sensor: SensorState, rng: Rng
    ) -> tuple[tuple[int, int] | None, SensorState]:
        """Encoder reading (left, right counts, unwrapped) or None when it dropped out.

        Returns the new ``SensorState``. A stuck wheel keeps the last reading reported
        before the fault; None means "no fresh reading this cycle" (send no frame).
        """
        true_l, true_r = encoder_counts(self.params, state)
        cl, cr = true_l, true_r
        t = state.t_s
        for f in self.faults:
            if f.type not in ENCODER or not f.active(t):
                continue
            assert f.wheel is not None
            left, right = f.wheel.has_left(), f.wheel.has_right()
            if f.type is FaultType.ENCODER_STUCK:
                cl = sensor.last_counts[0] if left else cl
                cr = sensor.last_counts[1] if right else cr
            elif f.type is FaultType.ENCODER_NOISE:
                cl += round(_gauss(rng, f.amplitude)) if left else 0
                cr += round(_gauss(rng, f.amplitude)) if right else 0
            elif f.type is FaultType.ENCODER_SPIKE:
                if _uniform(rng) < f.probability:
                    jump = round(f.amplitude) * (1 if _uniform(rng) < 0.5 else -1)
                    cl += jump if left else 0
                    cr += jump if right else 0
            elif f.type is FaultType.ENCODER_INVERTED:
                prev = sensor.last_true or (true_l, true_r)
                cl = sensor.last_counts[0] - (true_l - prev[0]) if left else cl
                cr = sensor.last_counts[1] - (true_r - prev[1]) if right else cr
            elif f.type is FaultType.ENCODER_JUMP:
                cl += round(f.amplitude) if left else 0
                cr += round(f.amplitude) if right else 0
            elif _uniform(rng) < f.probability:  # DROPOUT
                return None, sensor
        return (cl, cr), replace(sensor, last_counts=(cl, cr), last_true=(true_l, true_r))

    def driver_fault(self, t_s: float) -> bool:
        """True while a ``driver_fault`` is active: the driver reports FAULT and brakes."""
        return any(f.type is FaultType.DRIVER_FAULT and f.active(t_s) for f in self.faults)

    def read_gyro(
        self, state: PlantState, effects: WheelEffects, sensor: SensorState, rng: Rng
    ) -> tuple[float, SensorState]:
        """Gyro yaw rate: true body rate + white noise (params) + active gyro faults."""
        _, omega = true_body_rates(self.params, state, effects)
        rate = omega + _gauss(rng, self.params.gyro_noise_radps)
        for f in self.faults:
            if f.type not in GYRO or not f.active(state.t_s):
                continue
            if f.type is FaultType.GYRO_BIAS:
                rate += f.amplitude
            elif f.type is FaultType.GYRO_NOISE:
                rate += _gauss(rng, f.amplitude)
            else:  # STUCK
                rate = sensor.last_gyro_radps
        return rate, replace(sensor, last_gyro_radps=rate)

    # -- bus ----------------------------------------------------------------------------
    @property
    def frame_plan(self) -> FrameFaultPlan:
        return self._plan

    def frame_action(self, t_s: float, message: str) -> FrameAction:
        return self._plan.action(t_s, message)
