"""The simulated chair: two DC motors with inductance, gearboxes, wheels and the chair body.

Pure code: numbers in, numbers out, explicit ``dt_s``, no I/O, no clock. The equations and
the reasons behind each modelling choice are in ``docs/plant.md``.

Generalised coordinates are the two wheel angles (left, right). Per wheel j:

    L di_j/dt = u_j - R i_j - k N Omega_j                 (armature, back-EMF on the motor shaft)
    M(r) dOmega/dt = N k i - c Omega - F_rr r_j tanh(Omega_j / w0)   (per-wheel torques)
    M(r) = G^T diag(m, I_z) G + (J_w + N^2 J_m) I,  [v, omega] = G [Omega_L, Omega_R]

The pose integrates the *contact* speeds (1 - s_j) r_j Omega_j, so slip changes where the chair
goes but not how the wheels spin (slip is kept out of the mass matrix; see docs/plant.md).

The inner RK4 uses plain floats and ``math`` (no numpy, no dataclass per stage): it is the hot
loop of every simulation and must stay well under 50 microseconds per sub-step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields

from afc_embedded.control.types import Pose

__all__ = [
    "ChairParams",
    "EffectsFn",
    "PlantState",
    "WheelEffects",
    "body_rates_from_wheels",
    "encoder_counts",
    "initial_state",
    "kinetic_energy_J",
    "nominal_effects",
    "steady_state_wheel_speed",
    "step",
    "true_body_rates",
]

# Fields that may be zero (a frictionless or noiseless chair is a legitimate test case);
# every other numeric field must be strictly positive.
_MAY_BE_ZERO = frozenset(
    {
        "rotor_inertia_kgm2",
        "wheel_inertia_kgm2",
        "viscous_friction_Nms_per_rad",
        "rolling_resistance_coeff",
        "gyro_noise_radps",
    }
)


@dataclass(frozen=True, slots=True)
class ChairParams:
    """Nominal chair, shared with the controller team (docs/plant.md, 'Parameters').

    ``current_limit_A = None`` disables the driver's current limit. ``substep_s`` is the
    fixed RK4 sub-step; it must resolve the electrical time constant L/R (at most half of it).
    """

    wheel_radius_m: float = 0.30
    half_track_m: float = 0.30
    mass_kg: float = 120.0
    yaw_inertia_kgm2: float = 15.0
    motor_resistance_ohm: float = 0.25
    motor_inductance_H: float = 1.0e-3
    motor_constant_Nm_per_A: float = 0.12  # = back-EMF constant in V s/rad
    gear_ratio: float = 32.0
    rotor_inertia_kgm2: float = 2.0e-4
    wheel_inertia_kgm2: float = 0.3
    viscous_friction_Nms_per_rad: float = 0.5  # at the wheel
    rolling_resistance_coeff: float = 0.015
    rolling_sign_scale_radps: float = 0.05  # tanh(Omega / this) smooths sign(Omega)
    gravity_mps2: float = 9.81
    supply_voltage_V: float = 24.0
    current_limit_A: float | None = 60.0
    encoder_counts_per_rev: int = 32768
    gyro_noise_radps: float = 0.002
    substep_s: float = 1.0e-3

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None and f.name == "current_limit_A":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"ChairParams.{f.name}: expected a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"ChairParams.{f.name}: expected a finite number, got {value!r}")
            if f.name in _MAY_BE_ZERO:
                if value < 0.0:
                    raise ValueError(f"ChairParams.{f.name}: expected >= 0, got {value!r}")
            elif value <= 0.0:
                raise ValueError(f"ChairParams.{f.name}: expected > 0, got {value!r}")
        if not isinstance(self.encoder_counts_per_rev, int):
            raise ValueError(
                "ChairParams.encoder_counts_per_rev: expected an integer, "
                f"got {self.encoder_counts_per_rev!r}"
            )
        tau_e = self.motor_inductance_H / self.motor_resistance_ohm
        if self.substep_s > 0.5 * tau_e:
            raise ValueError(
                f"ChairParams.substep_s: {self.substep_s} s does not resolve L/R = {tau_e} s "
                f"(expected <= {0.5 * tau_e} s)"
            )

    @property
    def electrical_time_constant_s(self) -> float:
        return self.motor_inductance_H / self.motor_resistance_ohm

    @property
    def reflected_wheel_inertia_kgm2(self) -> float:
        """J_w + N^2 J_m: wheel plus rotor seen at the wheel through the gearbox."""
        return self.wheel_inertia_kgm2 + self.gear_ratio**2 * self.rotor_inertia_kgm2

    @property
    def rolling_force_per_wheel_N(self) -> float:
        """Rolling-resistance force per drive wheel: c_rr times half the weight."""
        return self.rolling_resistance_coeff * self.mass_kg * self.gravity_mps2 * 0.5


@dataclass(frozen=True, slots=True)
class WheelEffects:
    """What the physical faults do to each wheel: effective rolling radius, slip, blocking.

    ``slip_*`` is the longitudinal slip ratio s in [0, 1): the contact point moves at
    (1 - s) r Omega. ``blocked_*`` holds the wheel at rest (wheel jammed, or a test that
    needs the wheel held while the motor is driven).
    """

    radius_left_m: float
    radius_right_m: float
    slip_left: float = 0.0
    slip_right: float = 0.0
    blocked_left: bool = False
    blocked_right: bool = False

    def __post_init__(self) -> None:
        for name in ("radius_left_m", "radius_right_m"):
            r = getattr(self, name)
            if not (math.isfinite(r) and r > 0.0):
                raise ValueError(f"WheelEffects.{name}: expected a finite radius > 0, got {r!r}")
        for name in ("slip_left", "slip_right"):
            s = getattr(self, name)
            if not (math.isfinite(s) and 0.0 <= s < 1.0):
                raise ValueError(f"WheelEffects.{name}: expected 0 <= slip < 1, got {s!r}")


def nominal_effects(params: ChairParams) -> WheelEffects:
    """Fault-free wheels: nominal radius, no slip, nothing blocked."""
    return WheelEffects(params.wheel_radius_m, params.wheel_radius_m)


@dataclass(frozen=True, slots=True)
class PlantState:
    """Full plant state. Angles are cumulative (never wrapped); heading is not wrapped either
    (wrap it where it is reported: the integration must stay continuous)."""

    t_s: float
    i_left_A: float
    i_right_A: float
    omega_left_radps: float
    omega_right_radps: float
    theta_left_rad: float
    theta_right_rad: float
    x_m: float
    y_m: float
    phi_rad: float

    @property
    def pose(self) -> Pose:
        return Pose(self.x_m, self.y_m, self.phi_rad)


EffectsFn = Callable[[float, PlantState], WheelEffects]
"""Effects as a function of (t_s, state): evaluated at the start of every RK4 sub-step."""


def initial_state(pose: Pose | None = None, t_s: float = 0.0) -> PlantState:
    """The chair at rest at ``pose`` (origin, heading 0 by default), currents zero."""
    p = pose if pose is not None else Pose(0.0, 0.0, 0.0)
    for name, value in (("x_m", p.x_m), ("y_m", p.y_m), ("phi_rad", p.phi_rad), ("t_s", t_s)):
        if not math.isfinite(value):
            raise ValueError(f"initial_state: {name} must be finite, got {value!r}")
    return PlantState(t_s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, p.x_m, p.y_m, p.phi_rad)


def body_rates_from_wheels(
    params: ChairParams, omega_lr: tuple[float, float], effects: WheelEffects
) -> tuple[float, float]:
    """(v, omega) of the body from wheel speeds, using contact speeds (1 - s) r Omega."""
    vl = (1.0 - effects.slip_left) * effects.radius_left_m * omega_lr[0]
    vr = (1.0 - effects.slip_right) * effects.radius_right_m * omega_lr[1]
    return 0.5 * (vl + vr), (vr - vl) / (2.0 * params.half_track_m)


def true_body_rates(
    params: ChairParams, state: PlantState, effects: WheelEffects
) -> tuple[float, float]:
    """Ground-truth (v_mps, omega_radps) of the chair body (what an ideal gyro would see)."""
    return body_rates_from_wheels(
        params, (state.omega_left_radps, state.omega_right_radps), effects
    )


def encoder_counts(params: ChairParams, state: PlantState) -> tuple[int, int]:
    """Cumulative encoder counts (left, right) of the TRUE wheel rotation, floor-quantised.

    Not wrapped: the CAN layer wraps at 2^24. Counts rotation, not distance, so a flat tyre
    or slip is invisible here (that is what makes the controller's odometry drift).
    """
    scale = params.encoder_counts_per_rev / (2.0 * math.pi)
    return math.floor(state.theta_left_rad * scale), math.floor(state.theta_right_rad * scale)


def kinetic_energy_J(params: ChairParams, state: PlantState, effects: WheelEffects) -> float:
    """Mechanical kinetic energy (body translation, yaw, wheels and rotors); no-slip G."""
    rl, rr = effects.radius_left_m, effects.radius_right_m
    wl, wr = state.omega_left_radps, state.omega_right_radps
    v = 0.5 * (rl * wl + rr * wr)
    w = (rr * wr - rl * wl) / (2.0 * params.half_track_m)
    return 0.5 * (
        params.mass_kg * v * v
        + params.yaw_inertia_kgm2 * w * w
        + params.reflected_wheel_inertia_kgm2 * (wl * wl + wr * wr)
    )


def steady_state_wheel_speed(
    params: ChairParams, voltage_V: float, radius_m: float | None = None
) -> float:
    """Steady wheel speed (rad/s) for a constant voltage on both wheels (straight run).

    Solves k N (u - k N Omega) / R = c Omega + F_rr r tanh(Omega / w0) by bisection; the
    supply clamp and current limit apply (current at steady state is (u - kN Omega)/R).
    Useful as a feed-forward reference; the tests check it independently.
    """
    if not math.isfinite(voltage_V):
        raise ValueError(f"voltage_V must be finite, got {voltage_V!r}")
    r = params.wheel_radius_m if radius_m is None else radius_m
    u = max(-params.supply_voltage_V, min(params.supply_voltage_V, voltage_V))
    kn = params.motor_constant_Nm_per_A * params.gear_ratio
    res = params.motor_resistance_ohm
    ilim = math.inf if params.current_limit_A is None else params.current_limit_A
    f_rr = params.rolling_force_per_wheel_N * r
    c = params.viscous_friction_Nms_per_rad
    w0 = params.rolling_sign_scale_radps

    def net_torque(w: float) -> float:
        i = max(-ilim, min(ilim, (u - kn * w) / res))
        return kn * i - c * w - f_rr * math.tanh(w / w0)  # N k i = kn i

    lo, hi = -u / kn - 1.0, u / kn + 1.0
    if lo > hi:
        lo, hi = hi, lo
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if net_torque(mid) > 0.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


_Deriv = Callable[
    [float, float, float, float, float], tuple[float, float, float, float, float, float, float]
]


def _make_deriv(
    *,
    kn: float,
    res: float,
    inv_l: float,
    vmax: float,
    u_l_cmd: float,
    u_r_cmd: float,
    r_ilim: float,
    c_visc: float,
    inv_w0: float,
    frl: float,
    frr: float,
    a11: float,
    a12: float,
    a21: float,
    a22: float,
    cl: float,
    cr: float,
    inv_2b: float,
) -> _Deriv:
    """The state derivative with the coefficients of one sub-step bound in a closure.

    Returns (di_l, di_r, dOmega_l, dOmega_r, dx, dy, dphi); theta' = Omega is done by the
    caller. Rebuilt only when the wheel effects change, so the hot path is one call per stage.
    """
    tanh, cos, sin = math.tanh, math.cos, math.sin

    def deriv(
        il: float, ir: float, wl: float, wr: float, phi: float
    ) -> tuple[float, float, float, float, float, float, float]:
        emf_l = kn * wl
        emf_r = kn * wr
        # Driver: the current limit is a voltage window around the back-EMF, so
        # di/dt <= R (I_lim - i) / L and |i| cannot cross the limit; then the supply clamp.
        ul = emf_l - r_ilim if u_l_cmd < emf_l - r_ilim else u_l_cmd
        ul = emf_l + r_ilim if ul > emf_l + r_ilim else ul
        ul = -vmax if ul < -vmax else (vmax if ul > vmax else ul)
        ur = emf_r - r_ilim if u_r_cmd < emf_r - r_ilim else u_r_cmd
        ur = emf_r + r_ilim if ur > emf_r + r_ilim else ur
        ur = -vmax if ur < -vmax else (vmax if ur > vmax else ur)
        tl = kn * il - c_visc * wl - frl * tanh(wl * inv_w0)  # N k i - viscous - rolling
        tr = kn * ir - c_visc * wr - frr * tanh(wr * inv_w0)
        vcl = cl * wl  # half contact speeds
        vcr = cr * wr
        v = vcl + vcr
        return (
            (ul - res * il - emf_l) * inv_l,
            (ur - res * ir - emf_r) * inv_l,
            a11 * tl + a12 * tr,
            a21 * tl + a22 * tr,
            v * cos(phi),
            v * sin(phi),
            (vcr - vcl) * 2.0 * inv_2b,
        )

    return deriv


def step(
    params: ChairParams,
    state: PlantState,
    voltages_lr: tuple[float, float],
    effects: WheelEffects | EffectsFn,
    dt_s: float,
) -> PlantState:
    """Integrate ``dt_s`` with fixed RK4 sub-steps of at most ``params.substep_s``.

    ``voltages_lr`` are the commanded armature voltages; the driver clamps them to the
    supply and, if ``params.current_limit_A`` is set, limits the voltage so that
    |i| never exceeds the limit. ``effects`` is either fixed for the whole step or a
    function of (t_s, state) evaluated at the start of each sub-step (a bump that follows
    the shaft angle needs that). Voltages are held constant over the step (zero-order hold).
    Raises ValueError on non-finite voltages or a negative / non-finite ``dt_s``.
    """
    if not (math.isfinite(dt_s) and dt_s >= 0.0):
        raise ValueError(f"step: dt_s must be finite and >= 0, got {dt_s!r}")
    u_l_cmd, u_r_cmd = float(voltages_lr[0]), float(voltages_lr[1])
    if not (math.isfinite(u_l_cmd) and math.isfinite(u_r_cmd)):
        raise ValueError(f"step: voltages must be finite, got {voltages_lr!r}")
    if dt_s == 0.0:
        return state

    vmax = params.supply_voltage_V
    u_l_cmd = -vmax if u_l_cmd < -vmax else (vmax if u_l_cmd > vmax else u_l_cmd)
    u_r_cmd = -vmax if u_r_cmd < -vmax else (vmax if u_r_cmd > vmax else u_r_cmd)

    n = max(1, math.ceil(dt_s / params.substep_s - 1e-9))
    h = dt_s / n

    # Constants hoisted out of the hot loop.
    res = params.motor_resistance_ohm
    inv_l = 1.0 / params.motor_inductance_H
    kn = params.motor_constant_Nm_per_A * params.gear_ratio  # back-EMF V s/rad at the wheel
    ilim = params.current_limit_A
    r_ilim = math.inf if ilim is None else res * ilim
    c_visc = params.viscous_friction_Nms_per_rad
    f_rr = params.rolling_force_per_wheel_N
    inv_w0 = 1.0 / params.rolling_sign_scale_radps
    m = params.mass_kg
    iz = params.yaw_inertia_kgm2
    jw = params.reflected_wheel_inertia_kgm2
    inv_2b = 1.0 / (2.0 * params.half_track_m)
    iz_4b2 = iz * inv_2b * inv_2b

    t0 = state.t_s
    il, ir = state.i_left_A, state.i_right_A
    wl, wr = state.omega_left_radps, state.omega_right_radps
    thl, thr = state.theta_left_rad, state.theta_right_rad
    x, y, phi = state.x_m, state.y_m, state.phi_rad

    fixed: WheelEffects | None = None
    fn: EffectsFn | None = None
    if isinstance(effects, WheelEffects):
        fixed = effects
    else:
        fn = effects
    eff_prev: WheelEffects | None = None
    # Values that depend only on the effects; recomputed when the effects change.
    bl = br = False
    deriv: _Deriv  # bound on the first sub-step (eff_prev starts as None)

    for k in range(n):
        if fn is None:
            assert fixed is not None
            eff = fixed
        else:
            tk = t0 + k * h
            eff = fn(tk, PlantState(tk, il, ir, wl, wr, thl, thr, x, y, phi))
        if eff is not eff_prev:
            eff_prev = eff
            rl, rr = eff.radius_left_m, eff.radius_right_m
            cl = (1.0 - eff.slip_left) * rl * 0.5  # contact speed / 2 per unit Omega
            cr = (1.0 - eff.slip_right) * rr * 0.5
            bl, br = eff.blocked_left, eff.blocked_right
            # M = G^T diag(m, Iz) G + J I with G = [[rl/2, rr/2], [-rl/2b, rr/2b]].
            m11 = 0.25 * m * rl * rl + iz_4b2 * rl * rl + jw
            m22 = 0.25 * m * rr * rr + iz_4b2 * rr * rr + jw
            m12 = 0.25 * m * rl * rr - iz_4b2 * rl * rr
            if bl and br:
                a11 = a12 = a21 = a22 = 0.0
            elif bl:  # left held: the constraint torque absorbs the coupling
                a11 = a12 = a21 = 0.0
                a22 = 1.0 / m22
            elif br:
                a12 = a21 = a22 = 0.0
                a11 = 1.0 / m11
            else:
                inv_det = 1.0 / (m11 * m22 - m12 * m12)
                a11, a22 = m22 * inv_det, m11 * inv_det
                a12 = a21 = -m12 * inv_det
            deriv = _make_deriv(
                kn=kn, res=res, inv_l=inv_l, vmax=vmax, u_l_cmd=u_l_cmd, u_r_cmd=u_r_cmd,
                r_ilim=r_ilim, c_visc=c_visc, inv_w0=inv_w0, frl=f_rr * rl, frr=f_rr * rr,
                a11=a11, a12=a12, a21=a21, a22=a22, cl=cl, cr=cr, inv_2b=inv_2b,
            )  # fmt: skip
        if bl:
            wl = 0.0
        if br:
            wr = 0.0

        h2 = 0.5 * h
        k1 = deriv(il, ir, wl, wr, phi)
        k2 = deriv(
            il + h2 * k1[0], ir + h2 * k1[1], wl + h2 * k1[2], wr + h2 * k1[3], phi + h2 * k1[6]
        )
        k3 = deriv(
            il + h2 * k2[0], ir + h2 * k2[1], wl + h2 * k2[2], wr + h2 * k2[3], phi + h2 * k2[6]
        )
        k4 = deriv(il + h * k3[0], ir + h * k3[1], wl + h * k3[2], wr + h * k3[3], phi + h * k3[6])
        h6 = h / 6.0
        # Wheel angles integrate the wheel speeds, whose stage values are known.
        wl1 = wl + h2 * k1[2]
        wr1 = wr + h2 * k1[3]
        wl2 = wl + h2 * k2[2]
        wr2 = wr + h2 * k2[3]
        wl3 = wl + h * k3[2]
        wr3 = wr + h * k3[3]
        thl += h6 * (wl + 2.0 * wl1 + 2.0 * wl2 + wl3)
        thr += h6 * (wr + 2.0 * wr1 + 2.0 * wr2 + wr3)
        il += h6 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
        ir += h6 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
        wl += h6 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
        wr += h6 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
        x += h6 * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
        y += h6 * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5])
        phi += h6 * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6])
        if bl:
            wl = 0.0
        if br:
            wr = 0.0

    # Snap time to the nanosecond so that 100 steps of 0.01 s land on 1.0 s exactly (fault
    # onsets compare against t_s; float drift would delay them by a step).
    t1 = round((t0 + dt_s) * 1e9) / 1e9
    return PlantState(t1, il, ir, wl, wr, thl, thr, x, y, phi)
