"""Small closed-loop tuning harness for the ANTIFRAGILE laws (pure, deterministic).

Not the project's plant (``sim_plant`` is): a reduced chair used by the unit tests and by
the tuning procedure in docs/controllers/antifragile.md.

- Body: unicycle (paper eq. 1) driven by the two wheel speeds (eq. 18 inverse).
- Wheels: reduced DC motor per wheel at the wheel shaft,
      M Omega' = -(N^2 k^2/R + c) Omega + (N k/R) u            (L -> 0, paper eq. 6-7)
  with the chair's mass and yaw inertia coupling the wheels through the 2x2 inertia matrix
      M = J' I + (m r^2/4) [[1, 1], [1, 1]] + (I_z r^2/(4 b^2)) [[1, -1], [-1, 1]],
      J' = J_w + N^2 J_m.
  Optionally the inductance is kept (L i' = u - R i - N k Omega) to check that the
  controller, designed on the reduced model, survives the unreduced one.
- Sensors: encoder counts of the true wheel angle (``counts_per_rev``), differenced every
  inner tick; the controller sees them ``delay_ticks`` ticks late (CAN). Odometry
  integrates those speeds with the nominal r, b.
- Node schedule: inner PID every ``dt_inner`` (10 ms), outer loop every ``outer_every``
  ticks (5 -> 50 ms), wheel set-points by eq. 18, ZOH voltages.

``mode="ideal"`` instead applies (v_c, omega_c) exactly to a unicycle at the outer rate,
with exact measurements: the setting in which eq. 17's V' <= 0 is checked.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from afc_embedded.control.antifragile import AntifragileOuterLoop, AntifragileState
from afc_embedded.control.inner_pid import PidState, SingularPerturbationPid
from afc_embedded.control.kinematics import tracking_errors, wheel_setpoints
from afc_embedded.control.types import (
    BodyCommand,
    LawStatus,
    Measured,
    Pose,
    ReferenceSample,
)

RefFn = Callable[[float], ReferenceSample]
ORIGIN = Pose(0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class ChairModel:
    """Nominal chair shared with the plant team (SI units)."""

    r: float = 0.30
    b: float = 0.30
    m: float = 120.0
    i_z: float = 15.0
    res: float = 0.25
    ind: float = 1.0e-3
    k: float = 0.12
    n: float = 32.0
    j_m: float = 2.0e-4
    j_w: float = 0.3
    c_visc: float = 0.5
    v_supply: float = 24.0
    counts_per_rev: int = 32768
    coupled: bool = True
    with_inductance: bool = False

    @property
    def j_prime(self) -> float:
        return self.j_w + self.n**2 * self.j_m

    @property
    def m_diag(self) -> float:
        if not self.coupled:
            return self.j_prime + self.m * self.r**2 / 4.0
        return self.j_prime + self.m * self.r**2 / 4.0 + self.i_z * self.r**2 / (4.0 * self.b**2)

    @property
    def m_off(self) -> float:
        if not self.coupled:
            return 0.0
        return self.m * self.r**2 / 4.0 - self.i_z * self.r**2 / (4.0 * self.b**2)

    @property
    def damping(self) -> float:
        """N^2 k^2 / R + c: back-EMF plus viscous, at the wheel (N m s/rad)."""
        return self.n**2 * self.k**2 / self.res + self.c_visc

    @property
    def torque_per_volt(self) -> float:
        """N k / R (N m / V) on the reduced model."""
        return self.n * self.k / self.res


@dataclass(frozen=True, slots=True)
class PlantState:
    w_l: float = 0.0
    w_r: float = 0.0
    th_l: float = 0.0
    th_r: float = 0.0
    i_l: float = 0.0
    i_r: float = 0.0
    x: float = 0.0
    y: float = 0.0
    phi: float = 0.0


def _derivs(p: ChairModel, s: tuple[float, ...], u_l: float, u_r: float) -> tuple[float, ...]:
    w_l, w_r, _, _, i_l, i_r, _, _, phi = s
    nk = p.n * p.k
    if p.with_inductance:
        t_l = nk * i_l - p.c_visc * w_l
        t_r = nk * i_r - p.c_visc * w_r
        di_l = (u_l - p.res * i_l - nk * w_l) / p.ind
        di_r = (u_r - p.res * i_r - nk * w_r) / p.ind
    else:
        t_l = p.torque_per_volt * u_l - p.damping * w_l
        t_r = p.torque_per_volt * u_r - p.damping * w_r
        di_l = di_r = 0.0
    a, c = p.m_diag, p.m_off
    det = a * a - c * c
    dw_l = (a * t_l - c * t_r) / det
    dw_r = (-c * t_l + a * t_r) / det
    v = 0.5 * p.r * (w_l + w_r)
    om = 0.5 * p.r * (w_r - w_l) / p.b
    return (dw_l, dw_r, w_l, w_r, di_l, di_r, v * math.cos(phi), v * math.sin(phi), om)


def plant_step(
    p: ChairModel, st: PlantState, u_l: float, u_r: float, dt: float, *, substeps: int = 10
) -> PlantState:
    """RK4 over ``dt`` with voltages held (clamped to the supply)."""
    u_l = min(max(u_l, -p.v_supply), p.v_supply)
    u_r = min(max(u_r, -p.v_supply), p.v_supply)
    s: tuple[float, ...] = (st.w_l, st.w_r, st.th_l, st.th_r, st.i_l, st.i_r, st.x, st.y, st.phi)
    h = dt / substeps
    for _ in range(substeps):
        k1 = _derivs(p, s, u_l, u_r)
        k2 = _derivs(p, tuple(a + 0.5 * h * b for a, b in zip(s, k1, strict=True)), u_l, u_r)
        k3 = _derivs(p, tuple(a + 0.5 * h * b for a, b in zip(s, k2, strict=True)), u_l, u_r)
        k4 = _derivs(p, tuple(a + h * b for a, b in zip(s, k3, strict=True)), u_l, u_r)
        s = tuple(
            a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
            for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4, strict=True)
        )
    return PlantState(*s)


def encoder_count(p: ChairModel, angle_rad: float) -> int:
    return math.floor(angle_rad * p.counts_per_rev / (2.0 * math.pi))


# --- references -------------------------------------------------------------------------


def _smoothstep(x: float) -> tuple[float, float]:
    """3x^2 - 2x^3 on [0, 1] and its derivative."""
    if x <= 0.0:
        return 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0
    return x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x)


@dataclass(frozen=True, slots=True)
class TabulatedReference:
    """A reference integrated on a fine grid from analytic v_d(t), kappa(t)."""

    dt: float
    rows: tuple[tuple[float, ...], ...]  # t, x, y, phi, v, w, a, alpha, kappa, dkappa

    def __call__(self, t: float) -> ReferenceSample:
        i = min(max(round(t / self.dt), 0), len(self.rows) - 1)
        return ReferenceSample(*self.rows[i])


def make_reference(
    speed: Callable[[float], tuple[float, float]],
    curvature: Callable[[float], tuple[float, float]],
    duration_s: float,
    dt: float = 0.002,
    start: Pose = ORIGIN,
) -> TabulatedReference:
    """speed(t) -> (v, a), curvature(t) -> (kappa, dkappa/dt); omega = kappa v."""
    rows: list[tuple[float, ...]] = []
    x, y, phi = start.x_m, start.y_m, start.phi_rad
    n = round(duration_s / dt) + 1
    for i in range(n):
        t = i * dt
        v, a = speed(t)
        kap, dkap = curvature(t)
        w = kap * v
        alpha = dkap * v + kap * a
        rows.append((t, x, y, phi, v, w, a, alpha, kap, dkap))
        # midpoint step for the pose
        vm, _ = speed(t + 0.5 * dt)
        km, _ = curvature(t + 0.5 * dt)
        phim = phi + 0.5 * dt * w
        x += dt * vm * math.cos(phim)
        y += dt * vm * math.sin(phim)
        phi += dt * km * vm
    return TabulatedReference(dt, tuple(rows))


def ramped_speed(v0: float, ramp_s: float) -> Callable[[float], tuple[float, float]]:
    def f(t: float) -> tuple[float, float]:
        if ramp_s <= 0.0:
            return v0, 0.0  # already moving at t = 0
        g, dg = _smoothstep(t / ramp_s)
        return v0 * g, v0 * dg / ramp_s

    return f


def circle_reference(
    radius_m: float = 2.0, v_mps: float = 0.8, duration_s: float = 30.0, ramp_s: float = 2.0
) -> TabulatedReference:
    """Counter-clockwise circle (negative radius: clockwise), speed ramped from rest."""
    kap = 1.0 / radius_m
    return make_reference(ramped_speed(v_mps, ramp_s), lambda t: (kap, 0.0), duration_s)


def curvy_reference(
    kappa_max: float = 1.0,
    period_s: float = 8.0,
    v_mps: float = 0.8,
    duration_s: float = 32.0,
    ramp_s: float = 2.0,
) -> TabulatedReference:
    """Slalom: kappa(t) = kappa_max sin(2 pi t / period), entering and leaving bends."""
    om = 2.0 * math.pi / period_s

    def curv(t: float) -> tuple[float, float]:
        return kappa_max * math.sin(om * t), kappa_max * om * math.cos(om * t)

    return make_reference(ramped_speed(v_mps, ramp_s), curv, duration_s)


def mirrored(ref: RefFn) -> RefFn:
    """The reference reflected in the x axis (y -> -y, phi -> -phi, rates and kappa flip)."""

    def f(t: float) -> ReferenceSample:
        s = ref(t)
        return ReferenceSample(
            s.t_s,
            s.x_m,
            -s.y_m,
            -s.phi_rad,
            s.v_mps,
            -s.omega_radps,
            s.a_mps2,
            -s.alpha_radps2,
            -s.kappa_1pm,
            -s.dkappa_dt_1pms,
        )

    return f


# --- closed loop ------------------------------------------------------------------------


@dataclass(slots=True)
class Trace:
    t: list[float] = field(default_factory=list)
    x_e: list[float] = field(default_factory=list)
    y_e: list[float] = field(default_factory=list)
    phi_e: list[float] = field(default_factory=list)
    v_c: list[float] = field(default_factory=list)
    w_c: list[float] = field(default_factory=list)
    V: list[float] = field(default_factory=list)
    regime: list[str] = field(default_factory=list)
    clamped: int = 0
    finite: bool = True
    u_max_abs: float = 0.0
    wheel_err: list[float] = field(default_factory=list)

    def rmse(self, t_from: float = 0.0) -> tuple[float, float, float]:
        idx = [i for i, t in enumerate(self.t) if t >= t_from]
        n = max(len(idx), 1)
        return (
            math.sqrt(sum(self.x_e[i] ** 2 for i in idx) / n),
            math.sqrt(sum(self.y_e[i] ** 2 for i in idx) / n),
            math.sqrt(sum(self.phi_e[i] ** 2 for i in idx) / n),
        )

    def omega_total_variation(self) -> float:
        return sum(abs(b - a) for a, b in zip(self.w_c, self.w_c[1:], strict=False))


def simulate(
    outer: AntifragileOuterLoop,
    pid: SingularPerturbationPid,
    ref: RefFn,
    duration_s: float,
    *,
    chair: ChairModel | None = None,
    offset: Pose = ORIGIN,
    mode: str = "motor",
    dt_inner: float = 0.01,
    outer_every: int = 5,
    delay_ticks: int = 1,
    start_at_ref_speed: bool = False,
) -> Trace:
    """Run the loop; errors are scored against the plant's truth at every outer step."""
    p = chair if chair is not None else ChairModel()
    r0 = ref(0.0)
    # start pose: reference start displaced by ``offset`` expressed in the reference frame
    c0, s0 = math.cos(r0.phi_rad), math.sin(r0.phi_rad)
    x0 = r0.x_m + c0 * offset.x_m - s0 * offset.y_m
    y0 = r0.y_m + s0 * offset.x_m + c0 * offset.y_m
    ph0 = r0.phi_rad + offset.phi_rad
    v_init = r0.v_mps if start_at_ref_speed else 0.0
    w_init = r0.omega_radps if start_at_ref_speed else 0.0
    tr = Trace()
    ostate: AntifragileState = outer.initial_state(v_init)
    dt_outer = dt_inner * outer_every

    if mode == "ideal":
        x, y, ph, v, w = x0, y0, ph0, v_init, w_init
        n_out = round(duration_s / dt_outer)
        for k in range(n_out):
            t = k * dt_outer
            rs = ref(t)
            meas = Measured(Pose(x, y, ph), v, w)
            ostate, cmd, st = outer.step(ostate, rs, meas, dt_outer)
            _record(tr, t, rs, Pose(x, y, ph), cmd=cmd, st=st)
            v, w = cmd.v_mps, cmd.omega_radps
            # exact unicycle over the period with constant (v, w)
            if abs(w) > 1e-9:
                x += v / w * (math.sin(ph + w * dt_outer) - math.sin(ph))
                y -= v / w * (math.cos(ph + w * dt_outer) - math.cos(ph))
            else:
                x += v * dt_outer * math.cos(ph)
                y += v * dt_outer * math.sin(ph)
            ph += w * dt_outer
        return tr

    wl0 = (v_init - p.b * w_init) / p.r
    wr0 = (v_init + p.b * w_init) / p.r
    plant = PlantState(w_l=wl0, w_r=wr0, x=x0, y=y0, phi=ph0)
    if p.with_inductance:
        nk = p.n * p.k
        # steady currents for the initial speeds (torque balances viscous friction)
        plant = PlantState(
            wl0, wr0, 0.0, 0.0, p.c_visc * wl0 / nk, p.c_visc * wr0 / nk, x0, y0, ph0
        )
    cnt_hist: list[tuple[int, int]] = [(encoder_count(p, 0.0), encoder_count(p, 0.0))]
    # a sample of counts is taken at each tick; the controller sees it delay_ticks late
    prev_seen = cnt_hist[0]
    odo = Pose(x0, y0, ph0)
    meas_wl, meas_wr = wl0, wr0
    pl_state: PidState = pid.initial_state()
    pr_state: PidState = pid.initial_state()
    set_l, set_r = wl0, wr0
    cmd = BodyCommand(v_init, w_init)
    n_ticks = round(duration_s / dt_inner)
    two_pi = 2.0 * math.pi
    for k in range(n_ticks):
        t = k * dt_inner
        # 1. measurements (delayed, quantised)
        idx = max(len(cnt_hist) - 1 - delay_ticks, 0)
        seen = cnt_hist[idx]
        if k > delay_ticks:
            meas_wl = (seen[0] - prev_seen[0]) * two_pi / p.counts_per_rev / dt_inner
            meas_wr = (seen[1] - prev_seen[1]) * two_pi / p.counts_per_rev / dt_inner
        prev_seen = seen
        # 2. odometry with the nominal geometry (midpoint)
        v_m = 0.5 * p.r * (meas_wl + meas_wr)
        w_m = 0.5 * p.r * (meas_wr - meas_wl) / p.b
        if k > delay_ticks:
            phm = odo.phi_rad + 0.5 * dt_inner * w_m
            odo = Pose(
                odo.x_m + dt_inner * v_m * math.cos(phm),
                odo.y_m + dt_inner * v_m * math.sin(phm),
                odo.phi_rad + dt_inner * w_m,
            )
        # 3. outer loop
        if k % outer_every == 0:
            rs = ref(t)
            ostate, cmd, st = outer.step(ostate, rs, Measured(odo, v_m, w_m), dt_outer)
            _record(tr, t, rs, Pose(plant.x, plant.y, plant.phi), cmd=cmd, st=st)
            ws = wheel_setpoints(cmd, p.r, p.b)
            set_l, set_r = ws.left_radps, ws.right_radps
        # 4. inner loop
        pl_state, u_l, sl = pid.step(pl_state, set_l, meas_wl, dt_inner)
        pr_state, u_r, sr = pid.step(pr_state, set_r, meas_wr, dt_inner)
        tr.clamped += sl.clamped + sr.clamped
        tr.finite = tr.finite and sl.finite and sr.finite
        tr.u_max_abs = max(tr.u_max_abs, abs(u_l), abs(u_r))
        tr.wheel_err.append(0.5 * (abs(set_l - plant.w_l) + abs(set_r - plant.w_r)))
        # 5. plant over one tick, then sample the encoders
        plant = plant_step(p, plant, u_l, u_r, dt_inner)
        cnt_hist.append((encoder_count(p, plant.th_l), encoder_count(p, plant.th_r)))
    return tr


def _record(
    tr: Trace, t: float, rs: ReferenceSample, truth: Pose, *, cmd: BodyCommand, st: LawStatus
) -> None:
    x_e, y_e, phi_e = tracking_errors(rs.pose, truth)
    tr.t.append(t)
    tr.x_e.append(x_e)
    tr.y_e.append(y_e)
    tr.phi_e.append(phi_e)
    tr.v_c.append(cmd.v_mps)
    tr.w_c.append(cmd.omega_radps)
    tr.V.append(st.values.get("V", math.nan))
    tr.regime.append(st.regime)
    tr.clamped += st.clamped
    tr.finite = tr.finite and st.finite


# --- wheel-speed loop alone -------------------------------------------------------------


def wheel_step_response(
    pid: SingularPerturbationPid,
    target_radps: float,
    duration_s: float,
    *,
    j_eff: float,
    chair: ChairModel | None = None,
    dt: float = 0.01,
    delay_ticks: int = 1,
    quantise: bool = True,
    load_nm: float = 0.0,
) -> tuple[list[float], list[float], list[float], int]:
    """One wheel, reduced model with inertia ``j_eff``: (t, Omega, u, clamp count)."""
    p = chair if chair is not None else ChairModel()
    w = th = 0.0
    st = pid.initial_state()
    counts = [0]
    prev = 0
    meas = 0.0
    ts: list[float] = []
    ws: list[float] = []
    us: list[float] = []
    nclamp = 0
    sub = 10
    h = dt / sub
    for k in range(round(duration_s / dt)):
        seen = counts[max(len(counts) - 1 - delay_ticks, 0)]
        if quantise:
            if k > delay_ticks:
                meas = (seen - prev) * 2.0 * math.pi / p.counts_per_rev / dt
            prev = seen
        st, u, s = pid.step(st, target_radps, meas, dt)
        nclamp += s.clamped
        for _ in range(sub):  # exact enough: a = damping/J ~ 10 1/s, h = 1 ms
            dw = (p.torque_per_volt * u - p.damping * w - load_nm) / j_eff
            w += h * dw
            th += h * w
        if quantise:
            counts.append(encoder_count(p, th))
        else:
            meas = w  # exact, undelayed
        ts.append((k + 1) * dt)
        ws.append(w)
        us.append(u)
    return ts, ws, us, nclamp
