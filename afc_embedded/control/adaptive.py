"""ADAPTIVE: linear time-varying MPC on the linearised error model (paper eq. 20, after
Kuehne, Lages & da Silva 2004 and Wang et al. 2019), solved with OSQP.

Model: the errors of eq. 2 e = (x_e, y_e, phi_e) (desired frame), inputs du = u - u_ref with
u = (v, omega). Linearising eq. 3 about e = 0, u = u_ref and sampling at the outer period T:
    e(k+1) = A(k) e(k) + B du(k),
    A(k) = I + T [[0, omega_d(k), 0], [-omega_d(k), 0, v_d(k)], [0, 0, 0]],
    B = T [[1, 0], [0, 0], [0, 1]]
The reference rates along the horizon come from the current reference sample and its
derivatives, v_d(k) = v_d + k T v_d', omega_d(k) = omega_d + k T omega_d' (the law sees one
reference sample per step, like every other law).
Cost (eq. 20): sum_{k=1..N} e_k' Q(k) e_k + sum_{k=0..N-1} du_k' R du_k, with the adaptive
lateral weight Q_y = q_y0 (1 + c_y |y_e|) raised with the current lateral error (Wang et al.
raise the weight when the vehicle leaves its path; this is our law, documented), and the
terminal step weighted ``terminal_factor`` times.
Constraints: box on u (v_min..v_max, +-omega_max) and on its rate of change per step
(accel * T), the first step counted from the last applied command.

Solver (condensed QP in du, 2N variables): OSQP set up once in ``__init__``; each step
updates P's values (same sparsity), q, l and u in place and warm-starts from the shifted
previous solution; the problem is never rebuilt. The applied command is projected onto the
box and rate constraints (OSQP's tolerance is 1e-4), so every applied command satisfies
them exactly.
Fallback, counted in ``LawStatus.fallback``: when OSQP does not report "solved" or its own
run time exceeds ``solve_budget_s`` (it is also given that as its time limit), the law
applies the next input of its last good plan (shifted by one step), projected onto the
constraints; with no plan left it applies the plain kinematic tracking law, projected too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from afc_embedded.control.tracking_law import KinematicTrackingLaw
from afc_embedded.control.types import BodyCommand, LawStatus, Measured, ReferenceSample

__all__ = ["AdaptiveMpc", "AdaptiveParams", "AdaptiveState"]


@dataclass(frozen=True, slots=True)
class AdaptiveParams:
    # weights tuned by scripts/tune-gains adaptive on the fault-free circuit (adaptive.md)
    horizon: int = 10
    q_x: float = 20.0
    q_y: float = 40.0
    q_phi: float = 4.0
    c_y: float = 40.0  # 1/m: Q_y doubles at 2.5 cm of lateral error
    r_v: float = 0.1
    r_omega: float = 0.025
    terminal_factor: float = 5.0
    v_max_mps: float = 1.7
    v_min_mps: float = 0.0
    omega_max_radps: float = 2.0
    accel_max_mps2: float = 1.5
    alpha_max_radps2: float = 4.0
    solve_budget_s: float = 0.010
    max_iter: int = 200
    eps: float = 1.0e-4

    def __post_init__(self) -> None:
        if not isinstance(self.horizon, int) or not 2 <= self.horizon <= 100:
            raise ValueError(
                f"AdaptiveParams.horizon must be an integer in 2..100, got {self.horizon!r}"
            )
        if not isinstance(self.max_iter, int) or self.max_iter < 10:
            raise ValueError(
                f"AdaptiveParams.max_iter must be an integer >= 10, got {self.max_iter!r}"
            )
        for name in (
            "q_x",
            "q_y",
            "q_phi",
            "r_v",
            "r_omega",
            "terminal_factor",
            "v_max_mps",
            "omega_max_radps",
            "accel_max_mps2",
            "alpha_max_radps2",
            "solve_budget_s",
            "eps",
        ):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"AdaptiveParams.{name} must be finite and > 0, got {value!r}")
        if not math.isfinite(self.c_y) or self.c_y < 0.0:
            raise ValueError(f"AdaptiveParams.c_y must be finite and >= 0, got {self.c_y!r}")
        if not math.isfinite(self.v_min_mps) or not -self.v_max_mps <= self.v_min_mps <= 0.0:
            raise ValueError(
                f"AdaptiveParams.v_min_mps must be in [-v_max_mps, 0], got {self.v_min_mps!r}"
            )


@dataclass(frozen=True, slots=True)
class AdaptiveState:
    """Last applied command and the remaining plan (absolute inputs) for the fallback."""

    v_prev: float = 0.0
    omega_prev: float = 0.0
    plan: tuple[float, ...] = ()  # (v_1, omega_1, v_2, omega_2, ...)
    primed: bool = False


_ZERO = BodyCommand(0.0, 0.0)


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


class AdaptiveMpc:
    """``step(state, ref, meas, dt_s) -> (state, BodyCommand, LawStatus)``.

    The OSQP workspace is owned by the instance and reused (warm start): the law's *outputs*
    are a function of its inputs and state up to the solver's tolerance and warm start.
    """

    def __init__(self, params: AdaptiveParams | None = None, outer_period_s: float = 0.05):
        # OSQP and scipy.sparse are imported here, not at the top: every node imports this
        # module (the config knows every law's parameters), and the two cost about 0.7 s of
        # start-up on a PC, 20-40 s under an emulator, for a law most runs never build.
        import osqp
        from scipy import sparse

        self._solved = int(osqp.SolverStatus.OSQP_SOLVED)
        self.params = p = params if params is not None else AdaptiveParams()
        if not (math.isfinite(outer_period_s) and outer_period_s > 0.0):
            raise ValueError(f"outer_period_s must be finite and > 0, got {outer_period_s!r}")
        self.T = T = outer_period_s
        n = p.horizon
        self.n = n
        self._fallback_law = KinematicTrackingLaw()
        nu = 2 * n
        # constant constraint matrix: box rows (identity), then rate rows (differences)
        eye = sparse.identity(nu, format="csc")
        diff = sparse.identity(nu, format="lil")
        for k in range(1, n):
            diff[2 * k, 2 * (k - 1)] = -1.0
            diff[2 * k + 1, 2 * (k - 1) + 1] = -1.0
        a_mat = sparse.vstack([eye, diff.tocsc()], format="csc")
        # dense upper-triangular pattern of P; its values are updated in place every step
        rows, cols = np.triu_indices(nu)
        order = np.lexsort((rows, cols))  # CSC order: by column, then row
        self._p_rows = rows[order]
        self._p_cols = cols[order]
        p0 = sparse.csc_matrix((np.ones(len(rows)), (self._p_rows, self._p_cols)), shape=(nu, nu))
        p0.sort_indices()
        self._box_lo = np.tile([p.v_min_mps, -p.omega_max_radps], n)
        self._box_hi = np.tile([p.v_max_mps, p.omega_max_radps], n)
        self._rate = np.tile([p.accel_max_mps2 * T, p.alpha_max_radps2 * T], n)
        self._R = np.tile([p.r_v, p.r_omega], n)
        self._diag = np.diag_indices(nu)
        self._l = np.zeros(2 * nu)
        self._u = np.zeros(2 * nu)
        self._solver = osqp.OSQP()
        self._solver.setup(
            p0 + sparse.identity(nu, format="csc"),
            np.zeros(nu),
            a_mat,
            np.concatenate([self._box_lo, -self._rate]),
            np.concatenate([self._box_hi, self._rate]),
            verbose=False,
            warm_starting=True,
            polishing=False,
            eps_abs=p.eps,
            eps_rel=p.eps,
            max_iter=p.max_iter,
            time_limit=p.solve_budget_s,
            check_termination=5,
        )
        self._gamma = np.zeros((3 * n, nu))
        self._phi = np.zeros((3 * n, 3))
        self._qbase = np.tile([p.q_x, 0.0, p.q_phi], n)
        self._qbase[-3:] *= p.terminal_factor
        self._qy_mask = np.tile([0.0, 1.0, 0.0], n)
        self._qy_mask[-3:] *= p.terminal_factor
        self._ks = np.arange(n) * T
        self.solves = 0

    # ------------------------------------------------------------------ state
    def initial_state(self) -> AdaptiveState:
        return AdaptiveState()

    def engage(self, body: BodyCommand) -> AdaptiveState:
        return AdaptiveState(body.v_mps, body.omega_radps, (), True)

    # ------------------------------------------------------------------ the QP
    def _prediction(self, v_d: np.ndarray, w_d: np.ndarray) -> None:
        """Phi (3N x 3) and Gamma (3N x 2N) of E = Phi e0 + Gamma dU, in place."""
        T, n = self.T, self.n
        gamma, phi = self._gamma, self._phi
        gamma.fill(0.0)
        a = np.eye(3)
        prev_g = np.zeros((3, 2 * n))
        prev_phi = np.eye(3)
        for k in range(n):
            a[0, 1] = T * w_d[k]
            a[1, 0] = -T * w_d[k]
            a[1, 2] = T * v_d[k]
            g = a @ prev_g
            g[0, 2 * k] += T
            g[2, 2 * k + 1] += T
            f = a @ prev_phi
            gamma[3 * k : 3 * k + 3] = g
            phi[3 * k : 3 * k + 3] = f
            prev_g, prev_phi = g, f

    def _project(self, v: float, w: float, state: AdaptiveState) -> tuple[float, float, int]:
        p, T = self.params, self.T
        v0, w0 = v, w
        if state.primed:
            dv, dw = p.accel_max_mps2 * T, p.alpha_max_radps2 * T
            v = _clip(v, state.v_prev - dv, state.v_prev + dv)
            w = _clip(w, state.omega_prev - dw, state.omega_prev + dw)
        v = _clip(v, p.v_min_mps, p.v_max_mps)
        w = _clip(w, -p.omega_max_radps, p.omega_max_radps)
        return v, w, int(v != v0) + int(w != w0)

    def step(
        self, state: AdaptiveState, ref: ReferenceSample, meas: Measured, dt_s: float
    ) -> tuple[AdaptiveState, BodyCommand, LawStatus]:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be finite and > 0, got {dt_s!r}")
        p, n = self.params, self.n
        pose = meas.pose
        cd, sd = math.cos(ref.phi_rad), math.sin(ref.phi_rad)
        dx, dy = pose.x_m - ref.x_m, pose.y_m - ref.y_m
        dphi = pose.phi_rad - ref.phi_rad
        if not (math.isfinite(dx) and math.isfinite(dy) and math.isfinite(dphi)):
            return AdaptiveState(), _ZERO, LawStatus(finite=False, regime="invalid")
        e0 = np.array([cd * dx + sd * dy, -sd * dx + cd * dy, math.remainder(dphi, 2 * math.pi)])
        ks = self._ks
        v_ref = ref.v_mps + ref.a_mps2 * ks
        w_ref = ref.omega_radps + ref.alpha_radps2 * ks
        if not (np.isfinite(v_ref).all() and np.isfinite(w_ref).all()):
            return AdaptiveState(), _ZERO, LawStatus(finite=False, regime="invalid")
        with np.errstate(all="ignore"):  # overflow is caught by the finiteness check below
            self._prediction(v_ref, w_ref)
            q_y = p.q_y * (1.0 + p.c_y * abs(float(e0[1])))
            qdiag = self._qbase + q_y * self._qy_mask
            gq = self._gamma.T * qdiag  # Gamma' Q
            hess = gq @ self._gamma
            hess[self._diag] += self._R
            grad = gq @ (self._phi @ e0)
        uref = np.empty(2 * n)
        uref[0::2] = v_ref
        uref[1::2] = w_ref
        if not (np.isfinite(hess).all() and np.isfinite(grad).all()):
            return AdaptiveState(), _ZERO, LawStatus(finite=False, regime="invalid")
        nu = 2 * n
        lo, hi = self._l, self._u
        lo[:nu] = self._box_lo - uref
        hi[:nu] = self._box_hi - uref
        # rate rows: u_k - u_{k-1} within +-rate; row 0 against the last applied command
        duref = np.empty(nu)
        duref[2:] = uref[2:] - uref[:-2]
        if state.primed:
            duref[0] = uref[0] - state.v_prev
            duref[1] = uref[1] - state.omega_prev
            lo[nu:] = -self._rate - duref
            hi[nu:] = self._rate - duref
        else:  # first step: no previous command to be rate-limited against
            duref[:2] = 0.0
            lo[nu:] = -self._rate - duref
            hi[nu:] = self._rate - duref
            lo[nu : nu + 2] = -1e30
            hi[nu : nu + 2] = 1e30
        self._solver.update(Px=hess[self._p_rows, self._p_cols], q=grad, l=lo, u=hi)
        res = self._solver.solve(raise_error=False)
        self.solves += 1
        info = res.info
        ok = (
            info.status_val == self._solved
            and info.run_time <= p.solve_budget_s
            and res.x is not None
            and np.isfinite(res.x).all()
        )
        fallback = not ok
        if ok:
            u_abs = res.x + uref
            v, w = float(u_abs[0]), float(u_abs[1])
            plan = tuple(u_abs[2:].tolist())
            # warm start of the next solve: the plan shifted by one step, in du of this step
            shifted = np.concatenate([res.x[2:], res.x[-2:]])
            self._solver.warm_start(x=shifted)
        elif state.plan:
            v, w = state.plan[0], state.plan[1]
            plan = state.plan[2:]
        else:
            cmd, _, good = self._fallback_law.command(ref, meas)
            v, w = (cmd.v_mps, cmd.omega_radps) if good else (0.0, 0.0)
            plan = ()
        v, w, clamped = self._project(v, w, state)
        status = LawStatus(
            clamped=clamped,
            regime="fallback" if fallback else "mpc",
            values={
                "x_e": float(e0[0]),
                "y_e": float(e0[1]),
                "phi_e": float(e0[2]),
                "q_y": q_y,
                "iterations": float(info.iter),
                "solve_time_s": float(info.run_time),
            },
            fallback=fallback,
        )
        return AdaptiveState(v, w, plan, True), BodyCommand(v, w), status
