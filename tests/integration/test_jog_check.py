"""``afc-controller --check --jog``: the confirmed encoder jog, in lock-step, through each
simulated drive kind on the virtual bus (the listen-only phase first, as the CLI runs it)."""

from __future__ import annotations

import itertools
import os
from dataclasses import replace
from pathlib import Path
from typing import cast

import can
import pytest

from afc_embedded.cli import controller as cli
from afc_embedded.cli.check_args import CheckRequest, confirm_jog
from afc_embedded.cli.common import StopFlag
from afc_embedded.config import ControllerConfig
from afc_embedded.drives.config import DriveConfig
from afc_embedded.runtime.bringup import FrameCounter, Verdict, report
from afc_embedded.runtime.jog import JogCheck, jog_volts_per_radps
from afc_embedded.runtime.listen_only import ListenOnlyBus
from sim_plant import model
from sim_plant.harness import ClosedLoop, LoopOptions

KINDS = ["afc", "odrive", "cia402"]
_channels = itertools.count()

REVERSED_RIGHT = """\
description = "Right encoder wired reversed from the start of motion."
[[fault]]
type = "encoder_inverted"
wheel = "right"
onset_s = 0.0
duration_s = 0.0
"""


class JogRig:
    """The closed loop with a listen-only controller (never armed), then the jog in its place."""

    def __init__(
        self,
        kind: str,
        scenario: str = "fault-free",
        plant: model.ChairParams | None = None,
    ) -> None:
        cfg = replace(ControllerConfig(), drive=DriveConfig(kind=kind)).validate()
        self.cfg = cfg
        self.channel = f"afc-jog-{os.getpid()}-{next(_channels)}"
        opts = LoopOptions(controller=cfg, arm_at_s=1000.0, scenario=scenario)
        if plant is not None:
            opts = replace(opts, plant_params=plant)
        self.loop = ClosedLoop(opts, self.channel)
        self.recorder = can.Bus(interface="virtual", channel=self.channel)
        self.node = self.loop.controller
        self.inner = self.node.bus
        self.node.bus = cast(can.BusABC, ListenOnlyBus(self.inner))
        self.counter = FrameCounter()
        self.node.frame_tap = self.counter
        self.sent: list[can.Message] = []

    def listen(self, seconds: float = 1.0) -> list[Verdict]:
        self.loop.executor.run(until_ns=int(seconds * 1e9))
        return report(
            self.node.codec, self.node.drive_if, self.counter, seconds, self.loop.clock.now_ns()
        )

    def jog(self, should_abort: object = None) -> JogCheck:
        ex = self.loop.executor
        jog = JogCheck(
            self.inner,
            self.node.codec,
            self.node.drive_if,
            self.cfg,
            self.loop.clock,
            jog_volts_per_radps(self.cfg),
            should_abort,  # type: ignore[arg-type]
        )
        ex.schedulers[ex.schedulers.index(self.node.scheduler)] = jog.scheduler
        self.angle0 = self.wheel_angles()
        self.max_speed = 0.0

        def watch(_now: int) -> None:
            st = self.loop.plant.state
            self.max_speed = max(
                self.max_speed, abs(st.omega_left_radps), abs(st.omega_right_radps)
            )

        ex.run(
            until_ns=self.loop.clock.now_ns() + int(20e9),
            should_stop=lambda: jog.done,
            on_tick=watch,
        )
        jog.shutdown()
        ex.run(until_ns=self.loop.clock.now_ns() + int(0.3e9))  # the drives see the shutdown
        self.record()
        return jog

    def record(self) -> None:
        while (m := self.recorder.recv(timeout=0.0)) is not None:
            self.sent.append(m)

    def wheel_angles(self) -> tuple[float, float]:
        st = self.loop.plant.state
        return st.theta_left_rad, st.theta_right_rad

    def close(self) -> None:
        self.loop.close()
        self.recorder.shutdown()


def _by_item(verdicts: list[Verdict]) -> dict[str, Verdict]:
    return {v.item: v for v in verdicts}


@pytest.mark.parametrize("kind", KINDS)
def test_jog_on_a_healthy_chair_reports_both_wheels_forward(kind: str) -> None:
    rig = JogRig(kind)
    try:
        listen = rig.listen()
        assert all(v.ok for v in listen), [v.line() for v in listen if not v.ok]
        jog = rig.jog()
        v = _by_item(jog.verdicts())
        for wheel in ("left", "right"):
            line = v[f"encoder {wheel} (jog)"]
            assert line.ok, line.line()
            assert line.text.startswith("forward, ")
            assert "32768 configured" in line.text
        # Bounded: each wheel turned about 1.6 rad (documented), never more than 2 rad, and
        # stayed below the documented abort speed of 2.5 rad/s (a drive's speed loop may
        # overshoot the 1.0 rad/s step a little).
        a0, a1 = rig.angle0, rig.wheel_angles()
        for i in (0, 1):
            assert 1.2 < abs(a1[i] - a0[i]) < 2.0
        assert rig.max_speed < 2.5
        # Stopped and disarmed again: standstill, no drive enabled.
        st = rig.loop.plant.state
        assert max(abs(st.omega_left_radps), abs(st.omega_right_radps)) < 0.05
        assert not any(h.enabled for h in rig.node.drive_if.health(rig.loop.clock.now_ns()))
    finally:
        rig.close()


@pytest.mark.parametrize("kind", KINDS)
def test_jog_names_the_reversed_encoder(kind: str, tmp_path: Path) -> None:
    scenario = tmp_path / "reversed-right.toml"
    scenario.write_text(REVERSED_RIGHT)
    rig = JogRig(kind, scenario=str(scenario))
    try:
        rig.listen()
        v = _by_item(rig.jog().verdicts())
        assert v["encoder left (jog)"].ok, v["encoder left (jog)"].line()
        right = v["encoder right (jog)"]
        assert not right.ok
        assert right.text.startswith("REVERSED: ")
        assert "measured -" in right.text
        # The wheel itself turned forward, and the stop ramps from the set-point: the
        # reversed encoder never drove it back.
        assert 1.0 < rig.wheel_angles()[1] - rig.angle0[1] < 2.0
    finally:
        rig.close()


def test_jog_names_a_wrong_encoder_scale() -> None:
    # The encoder gives a quarter of the configured counts (x1 instead of x4 decoding).
    rig = JogRig("afc", plant=model.ChairParams(encoder_counts_per_rev=8192))
    try:
        rig.listen()
        v = _by_item(rig.jog().verdicts())
        for wheel in ("left", "right"):
            line = v[f"encoder {wheel} (jog)"]
            assert not line.ok
            assert line.text.startswith("SCALE off by -7")  # about -76 %
            assert "32768 configured" in line.text
    finally:
        rig.close()


def test_interrupted_jog_stops_and_reports_it() -> None:
    rig = JogRig("odrive")
    try:
        rig.listen()
        t_stop = rig.loop.clock.now_ns() + int(1.2e9)  # during the left wheel's run
        jog = rig.jog(should_abort=lambda: rig.loop.clock.now_ns() >= t_stop)
        v = _by_item(jog.verdicts())
        assert v["encoder left (jog)"].text == "jog ended: interrupted"
        assert v["encoder right (jog)"].text.startswith("not jogged")
        assert abs(rig.wheel_angles()[1] - rig.angle0[1]) < 0.05  # the right never moved
        st = rig.loop.plant.state
        assert abs(st.omega_left_radps) < 0.05
    finally:
        rig.close()


def test_jog_not_confirmed_sends_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    rig = JogRig("odrive")
    try:
        rig.listen()
        rig.record()
        before, angles = len(rig.sent), rig.wheel_angles()
        monkeypatch.setattr("builtins.input", lambda _prompt: "no")
        out = cli._jog(
            rig.node,
            rig.node.bus,
            rig.node.codec,
            rig.node.drive_if,
            rig.loop.clock,
            CheckRequest(1.0, jog=True, confirmed=False),
            StopFlag(),
            True,
        )
        rig.loop.executor.run(until_ns=rig.loop.clock.now_ns() + int(0.5e9))
        rig.record()
        assert [v.text for v in out] == ["not jogged: not confirmed"]
        assert not out[0].ok
        controller_frames = [m for m in rig.sent[before:] if m.arbitration_id >> 5 in (3, 4)]
        assert [m for m in controller_frames if m.arbitration_id & 0x1F in (0x07, 0x0D)] == []
        assert rig.wheel_angles() == angles  # not a tick of motion
    finally:
        rig.close()


def test_confirmation_needs_the_word_yes() -> None:
    assert confirm_jog(lambda _p: "yes") is True
    assert confirm_jog(lambda _p: " YES\n") is True
    assert confirm_jog(lambda _p: "y") is False
    assert confirm_jog(lambda _p: "") is False

    def eof(_p: str) -> str:
        raise EOFError

    assert confirm_jog(eof) is False


def test_cli_refuses_an_unconfirmed_jog_without_a_terminal(
    capsys: pytest.CaptureFixture[str],
) -> None:
    channel = f"afc-jog-cli-{os.getpid()}"
    recorder = can.Bus(interface="virtual", channel=channel)
    try:
        with pytest.raises(SystemExit) as e:
            cli.main(["-i", "virtual", "-c", channel, "--check", "0.2", "--jog"])
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert "--jog: needs a confirmation typed on a terminal" in err
        assert "--yes" in err
        assert recorder.recv(timeout=0.1) is None  # the bus was never even opened
    finally:
        recorder.shutdown()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--jog", "--yes"], "--jog: only with --check"),
        (["--check", "1", "--yes"], "--yes: only with --jog"),
        (["--check", "1", "--jog", "--yes", "--dry-run"], "not with --dry-run"),
    ],
)
def test_cli_rejects_bad_jog_combinations(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as e:
        cli.main(["-i", "virtual", "-c", f"afc-jog-bad-{os.getpid()}", *argv])
    assert e.value.code == 2
    assert message in capsys.readouterr().err
