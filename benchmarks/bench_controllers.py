"""Step time of every registered law, of one whole control tick, and the naive MPC.

Per controller: the median and 99th percentile of one outer step (the law alone, on inputs
sampled along the circuit with small tracking errors) and of one whole control tick of the
controller node (drain the bus, supervise, law, encode, send) in the closed loop on the
virtual bus. For ADAPTIVE, the same MPC problem built and solved the naive way (cvxpy,
rebuilt every step, as teaching code does) and the speed ratio.

    python -m benchmarks --only bench_controllers      (or: python benchmarks/bench_controllers.py)
"""

from __future__ import annotations

import math
import statistics
import time
from typing import Any

import numpy as np

from afc_embedded.config import ControllerConfig
from afc_embedded.control.adaptive import AdaptiveMpc
from afc_embedded.control.registry import LAWS, build_law
from afc_embedded.control.types import Measured, Pose, ReferenceSample
from afc_embedded.runtime.trajectories import TrajectoryProvider
from sim_plant.harness import ClosedLoop, LoopOptions

# budgets on the project's 2-core machine (median / p99 of one outer step, seconds)
BUDGETS: dict[str, tuple[float, float | None]] = {
    "antifragile": (20e-6, None),
    "robust": (20e-6, None),
    "resilient": (20e-6, None),
    "adaptive": (0.5e-3, 2e-3),
}
NAIVE_RATIO_GOAL = 50.0
# The whole control tick (drain, supervise, law, encode, send), median, on the virtual bus.
TICK_BUDGET_S = 100e-6


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, math.ceil(q * len(s)) - 1)]


def _inputs(n: int) -> list[tuple[ReferenceSample, Measured]]:
    traj = TrajectoryProvider(ControllerConfig()).default
    out = []
    for k in range(n):
        t = (k * 0.05) % traj.duration_s
        ref = traj.sample(t)
        e = 0.02 * math.sin(0.7 * k)
        meas = Measured(
            Pose(ref.x_m + e, ref.y_m - 0.5 * e, ref.phi_rad + 0.5 * e),
            ref.v_mps * (1.0 + 0.1 * e),
            ref.omega_radps + e,
        )
        out.append((ref, meas))
    return out


def outer_step_times(
    name: str, inputs: list[tuple[ReferenceSample, Measured]]
) -> tuple[list[float], list[float]]:
    """Wall time and this thread's CPU time of each step (CPU time leaves out preemption)."""
    law: Any = build_law(ControllerConfig(controller=name)).outer
    s = law.initial_state()
    wall, cpu = [], []
    clock, tclock = time.perf_counter_ns, time.thread_time_ns
    for ref, meas in inputs:
        c0 = tclock()
        t0 = clock()
        s, _, _ = law.step(s, ref, meas, 0.05)
        t1 = clock()
        cpu.append((tclock() - c0) * 1e-9)
        wall.append((t1 - t0) * 1e-9)
    return wall, cpu


def tick_times(name: str, seconds: float, refs: list[float] | None = None) -> list[float]:
    """Each control tick's wall time; ``refs`` gets a reference loop every REF_EVERY ticks."""
    loop = ClosedLoop(LoopOptions(controller=ControllerConfig(controller=name), duration_s=seconds))
    node = loop.controller
    tick = node._control_tick
    times: list[float] = []
    clock = time.perf_counter_ns

    def timed(now_ns: int) -> None:
        t0 = clock()
        tick(now_ns)
        times.append((clock() - t0) * 1e-9)
        if refs is not None and len(times) % REF_EVERY == 0:
            refs.append(reference_loop_s())

    node._control_task.fn = timed
    try:
        loop.run()
    finally:
        loop.close()
    return times[int(1.0 / 0.01) :]  # skip the arming second


REF_LOOP_N = 2_000  # the reference loop: about 80 us on this machine, comparable to a tick
REF_EVERY = 25  # ticks between two reference loops (run outside the timed tick)


def _reference_work(n: int = REF_LOOP_N) -> int:
    total = 0
    for i in range(n):
        total += i * i
    return total


def reference_loop_s() -> float:
    """One run of a fixed pure-Python loop: this shared machine's speed at the moment.

    The same code's tick varies with it: a slow minute makes both slower by the same
    factor (thread CPU time varies alike, so it is the host, not preemption). The tick
    median over the median of these loops, run between the ticks of the same run, tells
    the code's cost from the machine's speed."""
    t0 = time.perf_counter_ns()
    _reference_work()
    return (time.perf_counter_ns() - t0) * 1e-9


def naive_mpc_times(inputs: list[tuple[ReferenceSample, Measured]], n_steps: int) -> list[float]:
    """The same LTV MPC, built from scratch in cvxpy and solved (OSQP) at every step."""
    import importlib

    cp: Any = importlib.import_module("cvxpy")  # optional: the [bench] extra

    law = AdaptiveMpc()
    p, T, n = law.params, law.T, law.n
    times = []
    u_prev = np.zeros(2)
    for ref, meas in inputs[:n_steps]:
        t0 = time.perf_counter()
        cd, sd = math.cos(ref.phi_rad), math.sin(ref.phi_rad)
        dx, dy = meas.pose.x_m - ref.x_m, meas.pose.y_m - ref.y_m
        e0 = np.array([cd * dx + sd * dy, -sd * dx + cd * dy, meas.pose.phi_rad - ref.phi_rad])
        e = cp.Variable((3, n + 1))
        du = cp.Variable((2, n))
        q_y = p.q_y * (1.0 + p.c_y * abs(e0[1]))
        cost = 0
        cons = [e[:, 0] == e0]
        u_last: Any = u_prev
        for k in range(n):
            v_d = ref.v_mps + ref.a_mps2 * k * T
            w_d = ref.omega_radps + ref.alpha_radps2 * k * T
            a = np.array([[1, T * w_d, 0], [-T * w_d, 1, T * v_d], [0, 0, 1]])
            b = np.array([[T, 0], [0, 0], [0, T]])
            cons.append(e[:, k + 1] == a @ e[:, k] + b @ du[:, k])
            u = du[:, k] + np.array([v_d, w_d])
            cons += [
                u[0] >= p.v_min_mps,
                u[0] <= p.v_max_mps,
                cp.abs(u[1]) <= p.omega_max_radps,
                cp.abs(u[0] - u_last[0]) <= p.accel_max_mps2 * T,
                cp.abs(u[1] - u_last[1]) <= p.alpha_max_radps2 * T,
            ]
            u_last = u
            w = p.terminal_factor if k == n - 1 else 1.0
            cost += w * (
                p.q_x * cp.square(e[0, k + 1])
                + q_y * cp.square(e[1, k + 1])
                + p.q_phi * cp.square(e[2, k + 1])
            )
            cost += p.r_v * cp.square(du[0, k]) + p.r_omega * cp.square(du[1, k])
        prob = cp.Problem(cp.Minimize(cost), cons)
        prob.solve(solver=cp.OSQP, eps_abs=p.eps, eps_rel=p.eps)
        if du.value is not None:
            u_prev = du.value[:, 0] + np.array([ref.v_mps, ref.omega_radps])
        times.append(time.perf_counter() - t0)
    return times


def run(quick: bool) -> dict[str, Any]:
    n_outer = 400 if quick else 4000
    tick_s = 8.0 if quick else 30.0
    inputs = _inputs(n_outer)
    out: dict[str, Any] = {"controllers": {}}
    print(f"{'controller':12s} {'outer step median':>18s} {'p99':>10s}   budget       "
          f"{'control tick median':>20s} {'p99':>10s}   tick budget")  # fmt: skip
    for name in LAWS:
        ts, cpu = outer_step_times(name, inputs)
        refs: list[float] = []
        tk = tick_times(name, tick_s, refs)
        ref = statistics.median(refs)
        med, p99 = statistics.median(ts), _pct(ts, 0.99)
        tmed, tp99 = statistics.median(tk), _pct(tk, 0.99)
        b_med, b_p99 = BUDGETS.get(name, (math.inf, None))
        ok = med <= b_med and (b_p99 is None or p99 <= b_p99)
        budget = f"<= {b_med * 1e6:.0f} us" + (f", p99 <= {b_p99 * 1e6:.0f}" if b_p99 else "")
        print(
            f"{name:12s} {med * 1e6:15.1f} us {p99 * 1e6:7.1f} us   {budget:18s} "
            f"{'ok' if ok else 'MISSED':6s} {tmed * 1e6:12.1f} us {tp99 * 1e6:7.1f} us   "
            f"<= {TICK_BUDGET_S * 1e6:.0f} us {'ok' if tmed <= TICK_BUDGET_S else 'MISSED'}"
        )
        print(
            f"{'':12s} thread CPU time (no preemption): median "
            f"{statistics.median(cpu) * 1e6:.1f} us, p99 {_pct(cpu, 0.99) * 1e6:.1f} us"
        )
        print(
            f"{'':12s} machine speed: reference loop median {ref * 1e6:.1f} us "
            f"({min(refs) * 1e6:.1f}-{max(refs) * 1e6:.1f}, {len(refs)} between the ticks); "
            f"tick median / reference = {tmed / ref:.3f}"
        )
        out["controllers"][name] = {
            "outer_step_median_s": med,
            "outer_step_p99_s": p99,
            "outer_step_cpu_median_s": statistics.median(cpu),
            "outer_step_cpu_p99_s": _pct(cpu, 0.99),
            "outer_steps": len(ts),
            "tick_median_s": tmed,
            "tick_p99_s": tp99,
            "ticks": len(tk),
            "reference_loop_median_s": ref,
            "tick_median_over_reference": tmed / ref,
            "tick_budget_median_s": TICK_BUDGET_S,
            "tick_within_budget": tmed <= TICK_BUDGET_S,
            "budget_median_s": b_med,
            "budget_p99_s": b_p99,
            "within_budget": ok,
        }
    try:
        naive = naive_mpc_times(inputs, 10 if quick else 60)
    except ImportError:
        print("naive MPC: cvxpy not installed (pip install -e '.[bench]')")
        out["naive_mpc"] = None
        return out
    nmed = statistics.median(naive)
    ratio = nmed / out["controllers"]["adaptive"]["outer_step_median_s"]
    verdict = "ok" if ratio >= NAIVE_RATIO_GOAL else "MISSED"
    print(
        f"naive MPC (cvxpy, rebuilt every step, horizon {AdaptiveMpc().n}): median "
        f"{nmed * 1e3:.2f} ms, p99 {_pct(naive, 0.99) * 1e3:.2f} ms; ADAPTIVE is {ratio:.0f}x "
        f"faster (goal >= {NAIVE_RATIO_GOAL:.0f}x: {verdict})"
    )
    out["naive_mpc"] = {
        "median_s": nmed,
        "p99_s": _pct(naive, 0.99),
        "steps": len(naive),
        "ratio": ratio,
        "goal_ratio": NAIVE_RATIO_GOAL,
    }
    return out


if __name__ == "__main__":
    run(quick=False)
