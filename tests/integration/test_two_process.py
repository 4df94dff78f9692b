"""The closed loop across OS processes, in real time, on python-can's udp_multicast bus.

``afc-sim-plant``, ``afc-controller`` and ``afc-supervisor`` run as separate processes on a
udp_multicast bus inside a private loopback-only network namespace (nothing leaves the
machine); the TESTER (``two_process_runner``) scores the run from the bus alone. The full
ARTEMIC circuit takes about 64 s plus arming and shutdown: about 70-80 s of wall time.

    .venv/bin/pytest -m netns tests/integration/test_two_process.py -s

Needs ``unshare --net`` (root, or unprivileged user namespaces) and iproute2 ``ip``. As root
the nodes are moved to SCHED_FIFO once they are up (AFC_NETNS_RT_PRIORITY=0: not). Even so
this shared 2-core host stalls processes for 20-37 ms often and up to 160 ms rarely, longer
than the default 3-period (30 ms) watchdogs and overrun budget, which then stop the chair
(correctly). The controller therefore runs with ``netns-controller.toml`` (400 ms sensor
watchdogs, overrun budget 40, MaxDeltaCounter 14; measured figures there) and the plant with
``--command-timeout 0.3``; the default 3T behaviour is verified exactly, in simulated time,
by test_safety.py, and across processes (scaled by K) by the socketcan tier. This test stays
at real time (no ``--time-scale``): docs/socketcan.md, "The netns tier and the time scale",
says why.

Findings on udp_multicast (python-can 4.x, Linux): a bus receives its OWN frames back
(IP_MULTICAST_LOOP is on; ``receive_own_messages=True`` raises NotImplementedError, the
looped-back frames arrive anyway, marked is_rx), every other bus in the group gets them too,
and there is no kernel filtering: each node receives all traffic, its own included, and
skips other nodes' messages (``codec.foreign_ids``) before decode.
"""

from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.integration.netns import netns_support, run_in_netns

pytestmark = [pytest.mark.netns, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
MODE_BRAKE, MODE_VOLTAGE = 0, 1
NOMINAL_PERIOD_MS = 10.0


def _rt_args() -> list[str]:
    # The nodes run SCHED_FIFO where permitted (root), as a controller on a chair would: on
    # a shared 2-core host a plant descheduled for > 30 ms (the encoder timeout) makes the
    # controller stop safely, which is right but not what this test is about. The report
    # says which policy each node got. AFC_NETNS_RT_PRIORITY=0 turns it off.
    return ["--rt-priority", os.environ.get("AFC_NETNS_RT_PRIORITY", "20")]


def _run(*args: str, timeout: float, save: Path) -> dict[str, Any]:
    sup = netns_support()
    if not sup.usable:
        why = f"no private network namespace for the udp_multicast bus: {sup.reason}"
        if os.environ.get("AFC_REQUIRE_NETNS") == "1":
            pytest.fail(f"AFC_REQUIRE_NETNS=1 but {why}")  # CI: must run, not skip
        pytest.skip(why)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH")) if p)
    env.setdefault("MPLBACKEND", "Agg")
    r = run_in_netns(
        [sys.executable, "-m", "tests.integration.two_process_runner", *_rt_args(), *args],
        timeout=timeout,
        cwd=str(REPO),
        env=env,
    )
    assert r.returncode == 0, f"runner failed ({r.returncode}):\n{r.stderr}\n{r.stdout}"
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"runner printed no JSON:\n{r.stdout}\n{r.stderr}"
    save.write_text(lines[-1] + "\n")
    report: dict[str, Any] = json.loads(lines[-1])
    return report


def _figures(title: str, r: dict[str, Any]) -> str:
    out = [f"--- {title}: wall {r['wall_time_s']:.1f} s, marks {r['marks_s']}"]
    if r.get("samples_scored"):
        out.append(
            f"RMSE vs SimTruth: position {r['rmse_position_m']:.4f} m "
            f"(x_e {r['rmse_x_e_m']:.4f}, y_e {r['rmse_y_e_m']:.4f}), heading "
            f"{r['rmse_heading_rad']:.4f} rad, {r['samples_scored']} samples"
        )
    for key in ("periods", "periods_tracking"):
        for name, p in r[key].items():
            if "mean_ms" in p:
                out.append(
                    f"{key} {name}: n={p['frames']} mean {p['mean_ms']:.3f} ms std "
                    f"{p['std_ms']:.3f} p99 {p['p99_ms']:.2f} worst gap "
                    f"{p['worst_gap_ms']:.2f} ms (>15 ms: {p['gaps_over_1_5x']}, "
                    f">20 ms: {p['gaps_over_2x']})"
                )
    out.append(f"ControllerStatus: {r['controller_status']}")
    out.append(
        f"TESTER E2E errors {r['scorer_e2e_errors']}, frames after a counter gap "
        f"{r['scorer_frames_after_a_gap']}"
    )
    out.append(f"exit codes {r['exit_codes']}, killed {r['killed']}; SIGINT {r['sigint']}")
    out.append(f"gaps > 20 ms [s after RUNNING, ms]: {r['big_gaps']}")
    out.append(
        f"scheduling {r['scheduling']}, node CPU s {r['cpu_s']}, runner CPU s "
        f"{r['runner_cpu_s']:.1f}, load {r['loadavg_start']} -> {r['loadavg_end']}, "
        f"{r['cpus']} CPUs"
    )
    out.append(f"udp_multicast: {r['udp_multicast']}")
    out += [f"  {s}" for s in r["summaries"].values()]
    return "\n".join(out)


@pytest.fixture(scope="module")
def full_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    save = tmp_path_factory.mktemp("two_process") / "full_run.json"
    r = _run("--timeout", "120", timeout=280, save=save)
    print("\n" + _figures("two-process ARTEMIC run", r) + f"\n  report: {save}")
    return r


@pytest.fixture(scope="module")
def interrupted_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    save = tmp_path_factory.mktemp("two_process") / "interrupted_run.json"
    r = _run("--interrupt-after-armed", "3", timeout=120, save=save)
    print("\n" + _figures("SIGINT while RUNNING", r) + f"\n  report: {save}")
    return r


def _summary_int(r: dict[str, Any], node: str, label: str) -> int:
    m = re.search(rf"{label} (\d+)", r["summaries"].get(node, ""))
    assert m, f"no '{label} N' in the {node} summary: {r['summaries'].get(node)!r}"
    return int(m.group(1))


@pytest.mark.timeout(300)
def test_all_nodes_exit_zero_after_sigint(full_run: dict[str, Any]) -> None:
    assert full_run["interfaces"] == ["lo"]
    assert full_run["killed"] == [], full_run["stderr_tail"]
    assert full_run["exit_codes"] == {
        "afc-sim-plant": 0,
        "afc-controller": 0,
        "afc-supervisor": 0,
    }, full_run["stderr_tail"]


def test_controller_armed_and_finished_the_trajectory(full_run: dict[str, Any]) -> None:
    assert full_run["armed"], full_run["stderr_tail"]
    assert full_run["trajectory_done"], (
        f"controller ended {full_run['final_controller_state']}, not DISARMED/TRAJECTORY_DONE; "
        f"gaps > 20 ms {full_run['big_gaps']}, scheduling {full_run['scheduling']}, "
        f"load {full_run['loadavg_end']}: {full_run['stderr_tail']['afc-controller']}"
    )
    assert full_run["final_controller_state"] == ["DISARMED", "TRAJECTORY_DONE"]
    assert "SAFE_STOP" not in full_run["states_seen"]
    assert "FAULT" not in full_run["states_seen"]


def test_tracking_rmse_against_ground_truth(full_run: dict[str, Any]) -> None:
    # ~64 s of RUNNING at 100 Hz: thousands of ReferenceState/SimTruth pairs.
    assert full_run["samples_scored"] > 5000
    assert full_run["rmse_position_m"] <= 0.05
    assert full_run["rmse_heading_rad"] <= 0.10


def test_no_e2e_errors(full_run: dict[str, Any]) -> None:
    assert full_run["controller_status"]["frames"] > 500
    assert full_run["controller_status"]["max_e2e_errors"] == 0
    assert _summary_int(full_run, "afc-controller", "E2E errors") == 0
    assert _summary_int(full_run, "afc-sim-plant", "E2E errors") == 0
    assert full_run["scorer_e2e_errors"] == 0


def test_motor_command_period(full_run: dict[str, Any]) -> None:
    p = full_run["periods"]["MotorCommand"]
    assert abs(p["mean_ms"] - NOMINAL_PERIOD_MS) <= 0.1 * NOMINAL_PERIOD_MS, p
    overruns = _summary_int(full_run, "afc-controller", "overruns")
    if overruns:  # reported, not failed: the 2-core host is shared
        print(
            f"\ncontroller overruns: {overruns} "
            f"(ControllerStatus max {full_run['controller_status']['max_overruns']})"
        )


def test_last_motor_commands_are_brake(full_run: dict[str, Any]) -> None:
    s = full_run["sigint"]
    assert s["motor_commands_after_sigint"] >= 3
    assert s["last_motor_modes"][-3:] == [MODE_BRAKE] * 3


@pytest.mark.timeout(150)
def test_sigint_while_running_brakes_and_exits_zero(interrupted_run: dict[str, Any]) -> None:
    r = interrupted_run
    assert r["armed"]
    assert all(code == 0 for code in r["exit_codes"].values()), r["stderr_tail"]
    assert r["killed"] == []
    s = r["sigint"]
    # The chair was being driven right up to the signal, and the controller's very last
    # frames on the bus are its shutdown BRAKE commands.
    assert MODE_VOLTAGE in s["modes_before_sigint_tail"]
    assert s["modes_after_sigint"][-3:] == [MODE_BRAKE] * 3
    assert s["last_motor_modes"][-3:] == [MODE_BRAKE] * 3
