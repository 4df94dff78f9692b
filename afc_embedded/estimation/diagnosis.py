"""The fault-diagnosis filter bank: one Kalman filter per hypothesis, encoders in, gyro as
the measurement, posterior probabilities out (pure: numbers in, numbers out, explicit dt).

Every filter is the chair's yaw kinematics, with the parameters of one hypothesis free:

    omega_gyro = (r_R(theta_R) Omega_R - r_L(theta_L) Omega_L) / (2 b) + b_g + noise
    r_j(theta) = r_j + c_j cos(N theta_j) + s_j sin(N theta_j)      (an eccentric shaft: bump)

with wheel speeds Omega_j and angles theta_j from the encoders, b the nominal half-track and
N the motor-shaft turns per wheel turn. The state (the same seven numbers in every filter) is

    x = [r_L, r_R, c_L, s_L, c_R, s_R, b_g]

and the measurement is linear in it, so each filter is a linear Kalman filter (filterpy's
``KalmanFilter``, Joseph-form update) whose H row is built from the encoders every tick. The
hypotheses differ only in which parameters may move and how fast (Q) and which may be
non-zero at all (P0); ``docs/diagnosis.md`` gives every matrix and the reason for it.

The bank updates every ``rows_per_update`` ticks with that many rows at once (one per
tick): the filters' cost is paid once per outer-loop period, the bump's 10 Hz signal is not
averaged away. Mode probabilities follow a Markov switching model in the log domain (no
underflow), with a floor so that no hypothesis can be ruled out for good.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
from filterpy.kalman import KalmanFilter

from afc_embedded.estimation.hypotheses import FILTERED, Hypothesis
from afc_embedded.estimation.odometry import wrapped_delta

__all__ = ["STATE_NAMES", "BankOutput", "BankParams", "DiagnosisBank"]

STATE_NAMES = ("r_left", "r_right", "c_left", "s_left", "c_right", "s_right", "gyro_bias")
_RL, _RR, _CL, _SL, _CR, _SR, _BG = range(7)
_LOG_2PI = math.log(2.0 * math.pi)
# A span of counts within this fraction of the control period is one period (float sums).
_SPAN_TOLERANCE = 1e-6


@dataclass(frozen=True, slots=True)
class BankParams:
    """Everything the bank knows about the chair and its own tuning (SI units)."""

    wheel_radius_m: float = 0.30
    half_track_m: float = 0.30
    counts_per_rev: int = 32768
    count_modulus: int = 1 << 24
    # Motor-shaft turns per wheel turn (the gearbox): the harmonic of an eccentric shaft.
    shaft_turns_per_wheel_turn: float = 32.0
    control_period_s: float = 0.010
    rows_per_update: int = 10
    # Measurement noise per row: gyro white noise and the quantisation of the encoder speed.
    gyro_noise_radps: float = 0.002
    speed_noise_radps: float = 0.006
    # Initial uncertainty: the radii (calibration), the bias, a bump's harmonic amplitudes.
    radius_sigma0_m: float = 0.01
    bias_sigma0_radps: float = 0.01
    bump_sigma0_m: float = 0.01
    # Process noise, as random-walk rates (sigma per sqrt(second)).
    radius_drift_m: float = 1.0e-5  # a healthy tyre: fixed, once calibrated
    radius_flat_m: float = 5.0e-3  # a tyre losing air: 4 cm over about 5 s
    radius_bump_m: float = 2.0e-3  # the bump's mean raise (half its amplitude)
    bump_walk_m: float = 1.0e-3
    bias_drift_radps: float = 2.0e-4
    # The gyro's zero is one quantity that every hypothesis shares: a fault filter's
    # estimate of it stays within this of the calibration's (state projection).
    bias_spread_radps: float = 2.0e-3
    # A yaw residual that changes by more than ``jump_sigma`` sigmas from one tick to the
    # next is a step: the bias (every filter) and the wheel filters' own radius are learnt
    # anew, their variances grown by these squared. A step above ``max_jump_radps`` is
    # neither (a stuck or jumping sensor): the gate drops what follows.
    jump_sigma: float = 6.0
    bias_rezero_radps: float = 0.1
    radius_step_m: float = 0.05
    max_jump_radps: float = 0.3
    # After a step the filters contest it this long before the nominal one may impose its
    # explanation on the others (a bias explains any step at first; a radius needs time).
    step_contest_s: float = 3.0
    # Markov switching: probability per second of leaving a hypothesis; probability floor.
    switch_rate_per_s: float = 0.02
    probability_floor: float = 1.0e-4
    # A row whose normalised innovation exceeds this in EVERY filter is a sensor lie: dropped.
    gate_sigma: float = 6.0
    # Decision with hysteresis: a hypothesis takes over when its probability stays above
    # ``decide_probability`` for ``dwell_s``; until then the previous decision stands.
    decide_probability: float = 0.9
    dwell_s: float = 0.5
    # The verdict, against the calibration: a shaft harmonic of at least this peak-to-peak
    # radius change is a bump, a radius this much below calibration a flat, a gyro zero
    # moved this much a gyro bias.
    bump_min_m: float = 0.005
    flat_min_m: float = 0.005
    # Seconds of driving before any decision: the calibration of the radii settles first.
    settle_s: float = 3.0
    # Rows only count while the chair moves: at rest they tell nothing about the radii.
    min_wheel_speed_radps: float = 0.2
    # Seconds of consecutive gated rows after which the verdict is UNAVAILABLE, and seconds
    # of agreeing sensors before the bank judges again.
    unavailable_after_s: float = 0.2
    sensor_recover_s: float = 3.0
    # Wheel speeds above this are a lying encoder (the node's plausibility limit).
    max_wheel_speed_radps: float = 8.0
    # Fault compensation: the share of the bias-corrected gyro in the odometry's heading
    # increment (the rest from the encoders with the estimated geometry), 0 < w <= 1.
    gyro_heading_weight: float = 0.5

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"diagnosis.{f.name}: expected a finite number, got {v!r}")
            if v <= 0:
                raise ValueError(f"diagnosis.{f.name}: expected a number > 0, got {v!r}")
        if not isinstance(self.rows_per_update, int) or not 1 <= self.rows_per_update <= 50:
            raise ValueError(
                "diagnosis.rows_per_update: expected an integer 1..50, "
                f"got {self.rows_per_update!r}"
            )
        if not self.gyro_heading_weight <= 1.0:
            raise ValueError(
                "diagnosis.gyro_heading_weight: expected 0 < w <= 1, "
                f"got {self.gyro_heading_weight!r}"
            )
        if not 0.5 < self.decide_probability < 1.0:
            raise ValueError(
                "diagnosis.decide_probability: expected 0.5 < p < 1, "
                f"got {self.decide_probability!r}"
            )
        if not self.probability_floor < 1.0 / len(FILTERED):
            raise ValueError("diagnosis.probability_floor: expected < 1 / number of hypotheses")


@dataclass(frozen=True, slots=True)
class BankOutput:
    """The bank's view after one tick. Radii are in metres as seen with the nominal track."""

    hypothesis: Hypothesis
    probability: float
    probabilities: tuple[float, ...]
    radius_left_m: float
    radius_right_m: float
    gyro_bias_radps: float
    bump_left_m: float = 0.0
    bump_right_m: float = 0.0
    rows_used: int = 0
    rows_gated: int = 0
    moving: bool = False
    # False until the bank has driven ``settle_s``: its radii are not yet worth using.
    settled: bool = False


@dataclass
class _History:
    """The last three encoder angles and gyro rates: rows use a centred wheel speed."""

    theta: list[tuple[float, float]] = field(default_factory=list)
    gyro: list[float] = field(default_factory=list)


class DiagnosisBank:
    """The bank. ``step`` once per control tick with the newest samples (None: none came)."""

    def __init__(self, p: BankParams | None = None) -> None:
        self.p = p = p or BankParams()
        self.hypotheses = FILTERED
        self._n = len(FILTERED)
        self._filters = [self._make_filter(h) for h in FILTERED]
        self._log_mu = np.full(self._n, -math.log(self._n))
        self._mu = np.full(self._n, 1.0 / self._n)
        self._window_s = p.rows_per_update * p.control_period_s
        leave = min(0.5, p.switch_rate_per_s * self._window_s)
        m = np.full((self._n, self._n), leave / (self._n - 1))
        np.fill_diagonal(m, 1.0 - leave)
        # Rows are "from", columns "to": mu_prior[j] = sum_i mu[i] M[i, j].
        self._log_m = np.log(m)
        self._k_scale = 2.0 * math.pi / p.counts_per_rev
        # Noise of one row: the gyro's, and both wheel speeds' quantisation seen in yaw.
        self._var_r = p.gyro_noise_radps**2 + (p.speed_noise_radps * p.wheel_radius_m) ** 2 / (
            2.0 * p.half_track_m**2
        )
        self._last_counts: tuple[int, int] | None = None
        self._theta = (0.0, 0.0)
        self._hist = _History()
        self._rows_h: list[list[float]] = []
        self._rows_z: list[float] = []
        self._decision = Hypothesis.NOMINAL
        self._candidate = Hypothesis.NOMINAL
        self._candidate_s = 0.0
        self._gated_run = 0
        self.rows_used = 0
        self.rows_gated = 0
        self._moving = False
        self._moving_s = 0.0
        self._index = {h: k for k, h in enumerate(FILTERED)}
        self._prev_row: tuple[np.ndarray, float] | None = None
        self.jumps = 0
        self._since_step_s = math.inf
        self._hold_s = 0.0
        self._keep = [np.diag((np.diag(kf.P) > 0.0).astype(float)) for kf in self._filters]
        # The nominal filter's process noise: its own, or, while a flat verdict holds, with
        # that flat's radius freedom (a flat tyre goes on losing air after it is named).
        self._q_nominal = {
            Hypothesis.FLAT_LEFT: self._flat_q(_RL),
            Hypothesis.FLAT_RIGHT: self._flat_q(_RR),
        }
        self._q_nominal_own = self._filters[0].Q.copy()
        self._calibration = self._filters[0].x[:, 0].copy()
        self._adopted_probability = 0.0
        self.adoptions = 0
        self.anomalies = 0
        self._out = self._output()

    # ------------------------------------------------------------------ construction
    def _make_filter(self, h: Hypothesis) -> KalmanFilter:
        p = self.p
        kf = KalmanFilter(dim_x=7, dim_z=p.rows_per_update)
        kf.x = np.array([[p.wheel_radius_m], [p.wheel_radius_m], [0.0], [0.0], [0.0], [0.0], [0.0]])
        kf.F = np.eye(7)
        p0 = np.zeros(7)
        p0[_RL] = p0[_RR] = p.radius_sigma0_m**2
        p0[_BG] = p.bias_sigma0_radps**2
        q = np.zeros(7)
        q[_RL] = q[_RR] = p.radius_drift_m**2
        q[_BG] = p.bias_drift_radps**2
        if h is Hypothesis.FLAT_LEFT:
            q[_RL] = p.radius_flat_m**2
        elif h is Hypothesis.FLAT_RIGHT:
            q[_RR] = p.radius_flat_m**2
        elif h is Hypothesis.BUMP_LEFT:
            q[_RL] = p.radius_bump_m**2
            p0[_CL] = p0[_SL] = p.bump_sigma0_m**2
            q[_CL] = q[_SL] = p.bump_walk_m**2
        elif h is Hypothesis.BUMP_RIGHT:
            q[_RR] = p.radius_bump_m**2
            p0[_CR] = p0[_SR] = p.bump_sigma0_m**2
            q[_CR] = q[_SR] = p.bump_walk_m**2
        kf.P = np.diag(p0)
        # Q is a rate: scaled to the update interval (random walk: variance grows with t).
        kf.Q = np.diag(q) * (p.rows_per_update * p.control_period_s)
        return kf

    def _flat_q(self, i_r: int) -> np.ndarray:
        """The nominal filter's Q with the flat filter's radius rate on wheel ``i_r``."""
        flat = Hypothesis.FLAT_LEFT if i_r == _RL else Hypothesis.FLAT_RIGHT
        q: np.ndarray = np.array(self._filters[0].Q, dtype=float)
        q[i_r, i_r] = self._filters[self._index[flat]].Q[i_r, i_r]
        return q

    # ------------------------------------------------------------------ the tick
    def step(
        self,
        counts: tuple[int, int] | None,
        yaw_rate_radps: float | None,
        span_s: float | None = None,
    ) -> BankOutput:
        """One control tick: the newest encoder counts and gyro rate, or None if none came.

        ``span_s``: the seconds the counts span since the previous ones (None: one control
        period). A row needs three samples one control period apart and the gyro of the
        middle one. Counts over any other span (a tick a period late drains two periods of
        frames at once) only move the wheel angles on, and they, a missing or a non-finite
        sample break the row history: no row across a gap. (A missing sample also drops the
        reference counts, so the angle it would have moved is lost.) Without this, 1.9 % of
        ticks a period late named tyre faults on a fault-free chair.
        """
        p = self.p
        period = p.control_period_s
        span = period if span_s is None else span_s
        advanced = counts is not None and self._advance(counts, span)
        ok = (
            advanced
            and abs(span - period) <= _SPAN_TOLERANCE * period
            and yaw_rate_radps is not None
            and math.isfinite(yaw_rate_radps)
        )
        if not ok:
            self._hist = _History()
            if counts is None:
                self._last_counts = None
            return self._out
        assert yaw_rate_radps is not None
        h = self._hist
        h.theta.append(self._theta)
        h.gyro.append(yaw_rate_radps)
        if len(h.theta) > 3:
            del h.theta[0]
            del h.gyro[0]
        if len(h.theta) == 3:
            self._add_row()
        if len(self._rows_z) >= p.rows_per_update:
            self._update()
        return self._out

    def sensor_anomaly(self) -> BankOutput:
        """The node's encoder plausibility monitor rejected this tick's sample (a stuck,
        jumping, reversed or too fast encoder): the bank takes its word. The verdict is
        UNAVAILABLE, the rows not yet used are dropped, the filters learn nothing, and the
        bank judges again only after the sensors have agreed for ``sensor_recover_s`` of
        driving, exactly as after its own gate trips. So the bank never names a tyre fault
        while the monitor says an encoder lies.
        """
        self._hist = _History()
        self._rows_h.clear()
        self._rows_z.clear()
        self._prev_row = None
        self._hold_s = self.p.sensor_recover_s
        self._decision = Hypothesis.UNAVAILABLE
        self._candidate, self._candidate_s = Hypothesis.NOMINAL, 0.0
        self.anomalies += 1
        self._out = self._output()
        return self._out

    def _advance(self, counts: tuple[int, int], span_s: float) -> bool:
        p = self.p
        if self._last_counts is None:
            self._last_counts = counts
            return True
        dl = wrapped_delta(counts[0], self._last_counts[0], p.count_modulus) * self._k_scale
        dr = wrapped_delta(counts[1], self._last_counts[1], p.count_modulus) * self._k_scale
        self._last_counts = counts
        period = p.control_period_s
        lim = p.max_wheel_speed_radps * (period if period > span_s else span_s)  # max()
        if abs(dl) > lim or abs(dr) > lim:
            # The encoder check of the node rejects this sample too: never a row from it.
            self.rows_gated += 1
            return False
        self._theta = (self._theta[0] + dl, self._theta[1] + dr)
        return True

    def _add_row(self) -> None:
        p = self.p
        (l0, r0), (l1, r1), (l2, r2) = self._hist.theta
        inv = 1.0 / (2.0 * p.control_period_s)
        wl = (l2 - l0) * inv  # centred: the speed at the middle sample, where the gyro is
        wr = (r2 - r0) * inv
        al, ar = abs(wl), abs(wr)
        self._moving = (ar if ar > al else al) >= p.min_wheel_speed_radps  # max(), written out
        n = p.shaft_turns_per_wheel_turn
        k = 1.0 / (2.0 * p.half_track_m)
        al, ar = n * l1, n * r1
        row = [
            -wl * k,
            wr * k,
            -wl * k * math.cos(al),
            -wl * k * math.sin(al),
            wr * k * math.cos(ar),
            wr * k * math.sin(ar),
            1.0,
        ]
        self._rows_h.append(row)
        self._rows_z.append(self._hist.gyro[1])

    def _update(self) -> None:
        p = self.p
        h_all = np.array(self._rows_h)
        z_all = np.array(self._rows_z).reshape(-1, 1)
        self._rows_h.clear()
        self._rows_z.clear()
        if not self._moving:
            # At rest the gyro reads its own bias, and every filter sees it alike: each
            # learns it (that is what separates a bias from a radius difference when the
            # chair drives straight), but no hypothesis gains or loses probability.
            # Only the bias column: a creeping wheel tells nothing reliable about its radius.
            r = np.eye(len(z_all)) * p.gyro_noise_radps**2
            h_bias = np.zeros_like(h_all)
            h_bias[:, _BG] = 1.0
            for kf in self._filters:
                kf.P = kf.P + kf.Q
                kf.update(z_all, R=r, H=h_bias)
            self._out = self._output()
            return
        # Predict: F = I (the parameters persist), so the prior is P + Q with x unchanged;
        # done in place, which is filterpy's predict without its two 7x7 products by I.
        self._filters[0].Q = self._q_nominal.get(self._decision, self._q_nominal_own)
        for kf in self._filters:
            kf.P = kf.P + kf.Q
        # A jump of the yaw residual from one tick to the next is no tyre (a tyre deflates
        # over seconds): it is the gyro's zero moving. Every filter then learns the bias
        # anew from this window on, so that no hypothesis gains from it.
        prev_row = self._prev_row
        self._prev_row = (h_all[-1], float(z_all[-1, 0]))
        h_j = h_all if prev_row is None else np.vstack([prev_row[0][None, :], h_all])
        z_j = z_all[:, 0] if prev_row is None else np.concatenate([[prev_row[1]], z_all[:, 0]])
        nu0 = z_j - h_j @ self._filters[0].x[:, 0]
        step = np.abs(np.diff(nu0))
        jumps = np.flatnonzero(step > p.jump_sigma * math.sqrt(2.0 * self._var_r))
        if len(jumps) and self._moving_s >= p.settle_s:
            first = int(jumps[0])
            if step[first] <= p.max_jump_radps:
                # Rows from the jump on only: those before it belong to the old state.
                self.jumps += 1
                k = first + (0 if prev_row is not None else 1)
                h_all, z_all = h_all[k:], z_all[k:]
                self._open_step()
                self._since_step_s = 0.0
            # A larger jump is no bias and no tyre: the gate below drops what follows.
        # Gate: a row no filter can explain (a spike, a stuck encoder, a gyro jump) is a
        # sensor fault, not a tyre fault; it is dropped before any filter learns from it.
        var_r = self._var_r
        xs = np.stack([kf.x[:, 0] for kf in self._filters])  # (filters, 7)
        ps = np.stack([kf.P for kf in self._filters])  # (filters, 7, 7)
        nu = z_all[:, 0][None, :] - xs @ h_all.T  # (filters, rows)
        var = np.einsum("ij,fjk,ik->fi", h_all, ps, h_all) + var_r
        best = np.min(np.abs(nu) / np.sqrt(var), axis=0)
        keep = best <= p.gate_sigma
        n_bad = int(np.count_nonzero(~keep))
        self.rows_gated += n_bad
        self._gated_run = self._gated_run + n_bad if n_bad else 0
        if self._gated_run * p.control_period_s >= p.unavailable_after_s:
            self._hold_s = p.sensor_recover_s
        elif self._hold_s > 0.0:
            self._hold_s = p.sensor_recover_s if n_bad else self._hold_s - self._window_s
        if self._hold_s > 0.0:
            # A lying sensor (stuck, jumping, a gyro gone wild): no verdict, and the filters
            # are frozen, learning nothing from it, until the sensors agree again for
            # ``sensor_recover_s``.
            self._decision = Hypothesis.UNAVAILABLE
            self._candidate, self._candidate_s = Hypothesis.NOMINAL, 0.0
            self._out = self._output()
            return
        if not keep.any():
            self._decide(0.0)
            self._out = self._output()
            return
        hk, zk = h_all[keep], z_all[keep]
        r = np.eye(len(zk)) * var_r
        for kf in self._filters:
            kf.update(zk, R=r, H=hk)  # filterpy: Joseph-form covariance update
        if self._moving_s >= p.settle_s:
            self._project()
        ys = np.stack([kf.y[:, 0] for kf in self._filters])
        sis = np.stack([kf.SI for kf in self._filters])
        _, logdet = np.linalg.slogdet(np.stack([kf.S for kf in self._filters]))
        quad = np.einsum("fi,fij,fj->f", ys, sis, ys)
        loglik = -0.5 * (quad + logdet + len(zk) * _LOG_2PI)
        self.rows_used += len(zk)
        self._moving_s += self._window_s
        # Markov switching, then Bayes, in logs: log mu_j += log sum_i mu_i M_ij + loglik_j.
        prior = np.logaddexp.reduce(self._log_mu[:, None] + self._log_m, axis=0)
        post = prior + loglik
        post -= np.logaddexp.reduce(post)
        mu = np.maximum(np.exp(post), p.probability_floor)
        mu /= mu.sum()
        self._mu = mu
        self._log_mu = np.log(mu)
        self._since_step_s += self._window_s
        if mu[0] >= p.decide_probability and self._since_step_s >= p.step_contest_s:
            self._resync()
        self._decide(self._window_s)
        self._out = self._output()

    def _decide(self, dt_s: float) -> None:
        """Adopt a change when one hypothesis leads for ``dwell_s``, then judge the state.

        The filters detect what is changing NOW (a flat tyre losing air, a bias stepping). A
        change is adopted when one filter's probability stays above ``decide_probability``
        for ``dwell_s``: every filter restarts from that filter's state (the new normal),
        so that the tight nominal filter explains the data again and nothing flaps. The
        verdict is what the adopted state says against the calibration learnt while settling:
        a harmonic on a wheel is a bump, a lost radius a flat, a moved gyro zero a bias.
        """
        p = self.p
        if self._moving_s < p.settle_s:
            self._calibration = self._filters[0].x[:, 0].copy()
            return
        i = int(np.argmax(self._mu))
        top, prob = self.hypotheses[i], float(self._mu[i])
        if top is Hypothesis.NOMINAL or prob < p.decide_probability:
            self._candidate, self._candidate_s = Hypothesis.NOMINAL, 0.0
        else:
            if top is self._candidate:
                self._candidate_s += dt_s
            else:
                self._candidate, self._candidate_s = top, dt_s
            if self._candidate_s >= p.dwell_s - 1e-9:
                self._adopt(i, prob)
                self._decision = top if self._holds(top) else self._verdict()
                return
        # Between adoptions the verdict is re-judged only while the nominal filter explains
        # the data (it leads): during a change it is the one filter that is wrong.
        if self._mu[0] >= p.decide_probability and not self._holds(self._decision):
            self._decision = self._verdict()

    def _open_step(self) -> None:
        """A step in the yaw residual: the gyro's zero may have moved (the nominal filter
        re-learns its bias) or a wheel's rolling radius may have stepped (a slip starting or
        ending, a tyre giving way: each wheel filter re-learns its own radius). Each filter
        gets one new freedom, and the data that follow decide: a bias does not scale with the
        wheel's speed, a radius does.
        """
        p = self.p
        for h, kf in zip(self.hypotheses, self._filters, strict=True):
            if h is Hypothesis.NOMINAL:
                kf.P[_BG, _BG] += p.bias_rezero_radps**2
            elif h in (Hypothesis.FLAT_LEFT, Hypothesis.BUMP_LEFT):
                kf.P[_RL, _RL] += p.radius_step_m**2
            elif h in (Hypothesis.FLAT_RIGHT, Hypothesis.BUMP_RIGHT):
                kf.P[_RR, _RR] += p.radius_step_m**2

    def _project(self) -> None:
        """The hypotheses' physics as constraints on the estimate (state projection): a flat
        tyre only loses radius, a bump only raises it. Without this a flat LEFT tyre is
        explained, while the chair's turn rate stays put, just as well by a RIGHT radius
        that grows."""
        cal = self._calibration
        for h, i_r in (
            (Hypothesis.FLAT_LEFT, _RL),
            (Hypothesis.FLAT_RIGHT, _RR),
            (Hypothesis.BUMP_LEFT, _RL),
            (Hypothesis.BUMP_RIGHT, _RR),
        ):
            x = self._filters[self._index[h]].x
            if h in (Hypothesis.FLAT_LEFT, Hypothesis.FLAT_RIGHT):
                x[i_r, 0] = min(float(x[i_r, 0]), float(cal[i_r]))
            else:
                # An eccentric shaft raises the mean radius by half its peak-to-peak swing:
                # a raise the harmonic does not carry is no bump.
                c, sn = (_CL, _SL) if i_r == _RL else (_CR, _SR)
                top = float(cal[i_r]) + math.hypot(float(x[c, 0]), float(x[sn, 0])) + 1e-3
                x[i_r, 0] = min(max(float(x[i_r, 0]), float(cal[i_r])), top)
        # A tyre hypothesis is about a wheel, not about the gyro: no fault filter may
        # explain what its own freedom cannot follow (a tyre that goes on deflating under a
        # held verdict) by a gyro zero of its own. On flat-right, seed 5, a bump-left filter
        # did, to -39 mrad/s, and was adopted 27 s after the verdict. The reference is the
        # calibration, not the nominal filter, which is the one filter that is wrong while
        # a fault sets in. Not while a step is contested: a bias and a radius compete then.
        if self._since_step_s < self.p.step_contest_s:
            return
        b0, spread = float(cal[_BG]), self.p.bias_spread_radps
        for kf in self._filters[1:]:
            kf.x[_BG, 0] = min(max(float(kf.x[_BG, 0]), b0 - spread), b0 + spread)

    def _copy_from(self, i: int) -> None:
        """Every other filter restarts from filter ``i``'s state and covariance."""
        src = self._filters[i]
        for j, kf in enumerate(self._filters):
            if j == i:
                continue
            kf.x = src.x.copy()
            # Keep each filter's own structure: a pinned parameter stays pinned (P = 0).
            keep = self._keep[j]
            kf.P = keep @ src.P @ keep

    def _resync(self) -> None:
        """While NOMINAL clearly leads, the fault filters start over from it each update.

        This is the interacting-multiple-model mixing in the limit where one mode holds all
        the probability. Without it a fault filter drifts along the direction its own freedom
        leaves unobserved (a flat-right filter's LEFT radius is then pinned by nothing but
        its prior) and, if it is adopted later, takes everyone with it.
        """
        self._copy_from(0)
        if self._decision is Hypothesis.NOMINAL:
            # The calibration follows the nominal filter while nothing is wrong.
            self._calibration = self._filters[0].x[:, 0].copy()

    def _adopt(self, i: int, prob: float) -> None:
        self._copy_from(i)
        self._mu = np.full(self._n, (1.0 - 0.5) / (self._n - 1))
        self._mu[0] = 0.5
        self._log_mu = np.log(self._mu)
        self._candidate, self._candidate_s = Hypothesis.NOMINAL, 0.0
        self._adopted_probability = prob
        self.adoptions += 1

    def _deviations(self) -> dict[Hypothesis, float]:
        """How far the adopted state is from calibration, per hypothesis, as a fraction of
        that hypothesis's threshold (>= 1: the hypothesis holds)."""
        p = self.p
        x = self._filters[0].x[:, 0]
        cal = self._calibration
        return {
            Hypothesis.BUMP_LEFT: 2.0 * math.hypot(float(x[_CL]), float(x[_SL])) / p.bump_min_m,
            Hypothesis.BUMP_RIGHT: 2.0 * math.hypot(float(x[_CR]), float(x[_SR])) / p.bump_min_m,
            Hypothesis.FLAT_LEFT: float(cal[_RL] - x[_RL]) / p.flat_min_m,
            Hypothesis.FLAT_RIGHT: float(cal[_RR] - x[_RR]) / p.flat_min_m,
        }

    def _holds(self, h: Hypothesis) -> bool:
        if h is Hypothesis.NOMINAL:
            return max(self._deviations().values()) < 1.0
        if h is Hypothesis.UNAVAILABLE:
            return False
        return self._deviations()[h] >= 1.0

    def _verdict(self) -> Hypothesis:
        """Without a fresh adoption: a bump before a flat, else nominal."""
        dev = self._deviations()
        for pair in (
            (Hypothesis.BUMP_LEFT, Hypothesis.BUMP_RIGHT),
            (Hypothesis.FLAT_LEFT, Hypothesis.FLAT_RIGHT),
        ):
            a, b = pair
            if max(dev[a], dev[b]) >= 1.0:
                return a if dev[a] >= dev[b] else b
        return Hypothesis.NOMINAL

    # ------------------------------------------------------------------ outputs
    def _output(self) -> BankOutput:
        mu = self._mu
        # The estimate: the leading filter while it leads clearly, else the (adopted) nominal.
        i = int(np.argmax(mu))
        lead = mu[i] >= 0.5 and self._moving_s >= self.p.settle_s
        src = self._filters[i] if lead else self._filters[0]
        est = [float(v) for v in src.x[:, 0]]
        if not lead and self._moving_s < self.p.settle_s:
            # Not settled: the radii are not estimated yet; report the nominal ones.
            est[_RL] = est[_RR] = self.p.wheel_radius_m
        d = self._decision
        if d is Hypothesis.NOMINAL:
            prob = float(mu[0])
        elif d is Hypothesis.UNAVAILABLE:
            prob = 0.0
        else:
            prob = self._adopted_probability
        return BankOutput(
            hypothesis=d,
            probability=prob,
            probabilities=tuple(float(m) for m in mu),
            radius_left_m=est[_RL],
            radius_right_m=est[_RR],
            gyro_bias_radps=est[_BG],
            bump_left_m=2.0 * math.hypot(est[_CL], est[_SL]),
            bump_right_m=2.0 * math.hypot(est[_CR], est[_SR]),
            rows_used=self.rows_used,
            rows_gated=self.rows_gated,
            moving=self._moving,
            settled=self._moving_s >= self.p.settle_s,
        )

    @property
    def output(self) -> BankOutput:
        return self._out
