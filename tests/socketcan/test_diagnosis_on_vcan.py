"""A flat tyre injected with ``cansend`` into the running nodes on ``vcan0``, named by the
controller's diagnosis bank on the bus (issue #8).

``afc-sim-plant``, ``afc-controller`` (the default configuration, at the tier's K) and
``afc-supervisor`` run as separate processes on SocketCAN. Once the chair has driven for
12 s (the bank has settled), Debian's ``cansend`` puts one ``FaultInject`` frame on the bus
(FLAT_TYRE, LEFT, 0.04 m, now, for good). ``candump -L`` records everything; afterwards the
``FaultDiagnosis`` frames are decoded with cantools from the DBC alone, and the test asks
that the controller names FLAT_LEFT within 5 s of the injection and holds it.

Run inside the tier (the normal pytest run skips it without ``vcan0``)::

    scripts/vcan-run --timeout 1500 -- .venv/bin/python -m pytest -m socketcan \
        tests/socketcan/test_diagnosis_on_vcan.py -s -p no:cacheprovider
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import pytest

from afc_embedded.runtime.lifecycle import NodeState
from tests.socketcan.vcan_runner import (
    NODE_START_TIMEOUT_S,
    Rig,
    cansend,
    ctl_states,
    dbc,
    frame_text,
    parse_candump_log,
    run_scenario,
    stall_summary,
)

pytestmark = [pytest.mark.socketcan, pytest.mark.slow]

DRIVE_BEFORE_S = 6.0  # node time; the bank settles after about 3 s of driving: twice that
WATCH_AFTER_S = 8.0  # node time
FLAT_DELAY_LIMIT_S = 5.0  # the figure for a flat tyre


@pytest.fixture(scope="module")
def injected(
    tmp_path_factory: pytest.TempPathFactory, can_utils_session: None, time_scale: float
) -> dict[str, Any]:
    return run_scenario(
        "the flat tyre",
        lambda n: _injected(Path(tmp_path_factory.mktemp(f"diagnosis{n}")), time_scale),
    )


def _injected(out: Path, time_scale: float) -> dict[str, Any]:
    db = dbc()
    inject = db.get_message_by_name("FaultInject")
    data = inject.encode(
        {
            "FaultType": "FLAT_TYRE",
            "Wheel": "LEFT",
            "ClearAll": 0,
            "Amplitude": 0.04,
            "Onset": 0.0,
            "Duration": 0.0,
        }
    )
    # Every node runs K times slower (the tier's time scale): node-time figures are
    # wall-clock figures / K.
    k = time_scale
    r: dict[str, Any] = {"k": k}
    with Rig(out, k) as rig:
        rig.start_plant()
        rig.start_controller()
        rig.wait_ctl(NodeState.DISARMED, NODE_START_TIMEOUT_S)
        rig.realtime()
        rig.start_supervisor()
        rig.wait_ctl(NodeState.RUNNING, NODE_START_TIMEOUT_S)
        t_run = rig.mark("running")
        rig.mon.settle(DRIVE_BEFORE_S * k)
        r["t_inject"] = rig.mark("inject")
        cansend(frame_text(inject.frame_id, bytes(data)))
        rig.mon.settle(WATCH_AFTER_S * k)
        rig.mark("end")
        rig.stop_all()
    # A timing trip while the chair drives is unexpected: void if a witnessed stall explains it.
    rig.void_if_explained(t_run, rig.marks["end"])
    frames = parse_candump_log(rig.log_path)
    diag = db.get_message_by_name("FaultDiagnosis")
    r["diagnosis"] = [
        (f.ts, diag.decode(f.data, decode_choices=True))
        for f in frames
        if f.can_id == diag.frame_id and f.ts >= r["t_inject"]
    ]
    r["injects_seen"] = sum(1 for f in frames if f.can_id == inject.frame_id)
    # What a failure needs to be read from CI's output alone (the VM's files are gone).
    r["states"] = ctl_states(frames, r["t_inject"])
    r["stalls"] = stall_summary(r["t_inject"], rig.marks["end"])
    r["tails"] = rig.tails()
    return r


def _explain(r: dict[str, Any]) -> str:
    """The verdicts after the injection (node seconds, each change once), the controller's
    states, the stall witness and the nodes' logs."""
    t0, k = r["t_inject"], r["k"]
    lines, last = [], None
    for t, s in r["diagnosis"]:
        key = str(s["Hypothesis"])
        if key != last:
            lines.append(
                f"  +{(t - t0) / k:6.2f} s {key} p={s['Probability']:.2f} "
                f"r=({s['RadiusLeft']:.3f}, {s['RadiusRight']:.3f})"
            )
            last = key
    states, prev = [], None
    for t, st, why in r["states"]:
        if (st, why) != prev:
            states.append(f"  +{(t - t0) / k:6.2f} s {st}/{why}")
            prev = (st, why)
    return "\n".join(
        ["verdicts:", *lines, "controller:", *states, r["stalls"], "logs:", r["tails"]]
    )


@pytest.mark.timeout(1800)  # the first test of the module runs the K-times-slower fixture
def test_cansend_flat_tyre_is_named_flat_left_within_5_s(injected: dict[str, Any]) -> None:
    assert injected["injects_seen"] == 1
    d = injected["diagnosis"]
    assert d, "no FaultDiagnosis frame after the injection"
    names = [str(s["Hypothesis"]) for _, s in d]
    assert names[-1] == "FLAT_LEFT", _explain(injected)
    k = len(names) - 1
    while k > 0 and names[k - 1] == "FLAT_LEFT":
        k -= 1
    delay = (d[k][0] - injected["t_inject"]) / injected["k"]  # node time
    print(
        f"\nvcan: FLAT_LEFT named {delay:.2f} s (node time, K {injected['k']:g}) after cansend "
        f"(limit {FLAT_DELAY_LIMIT_S} s)"
    )
    assert delay <= FLAT_DELAY_LIMIT_S, _explain(injected)
    assert d[-1][1]["RadiusLeft"] < 0.29, _explain(injected)


def test_fault_diagnosis_period_on_vcan(injected: dict[str, Any]) -> None:
    ts = [t for t, _ in injected["diagnosis"]]
    gaps = sorted((b - a) / injected["k"] for a, b in itertools.pairwise(ts))  # node time
    median = gaps[len(gaps) // 2]
    print(f"vcan: FaultDiagnosis median period {median * 1e3:.1f} ms over {len(ts)} frames")
    assert abs(median - 0.100) <= 0.010
