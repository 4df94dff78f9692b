"""The simulated chair's WHEEL_VELOCITY mode (a MotorCommand whose set-points are wheel
speeds in rad/s): the driver's own speed loop turns each target into a voltage, back-EMF
feed-forward k N = 0.12 V s/rad x 32 = 3.84 V s/rad plus a proportional term of 4.0 V per
rad/s of speed error, clamped to the 24 V supply. Survivors of the mutation run: no test
drove the plant in this mode."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from .test_plant_drain_values import _Rig

MS = 1_000_000
BRAKE, WHEEL_VELOCITY = 0, 2  # MotorCommand Mode values (docs/protocol.md)
FEED_FORWARD_V_PER_RADPS = 3.84
GAIN_V_PER_RADPS = 4.0


@pytest.fixture
def rig() -> Iterator[_Rig]:
    r = _Rig()
    yield r
    r.close()


def _expected(target: float, omega: float) -> float:
    return FEED_FORWARD_V_PER_RADPS * target + GAIN_V_PER_RADPS * (target - omega)


def test_wheel_velocity_targets_at_rest_give_feed_forward_plus_gain(rig: _Rig) -> None:
    rig.command(BRAKE, 0.0, 0.0)
    rig.node._tick(0)
    rig.command(WHEEL_VELOCITY, 2.0, -1.0)
    rig.node._tick(10 * MS)
    left, right = rig.node._volts
    assert left == pytest.approx(15.68, abs=1e-9)  # 3.84 x 2 + 4 x (2 - 0)
    assert right == pytest.approx(-7.84, abs=1e-9)  # 3.84 x -1 + 4 x (-1 - 0)


def test_wheel_velocity_loop_acts_on_the_speed_error_of_a_turning_wheel(rig: _Rig) -> None:
    rig.command(BRAKE, 0.0, 0.0)
    rig.node._tick(0)
    rig.command(WHEEL_VELOCITY, 2.0, -1.0)
    rig.node._tick(10 * MS)
    rig.command(WHEEL_VELOCITY, 2.0, -1.0)
    rig.node._tick(20 * MS)
    st = rig.node.state
    # the wheels are turning now (driven for 10 ms), each in its target's direction
    assert st.omega_left_radps > 0.05 and st.omega_right_radps < -0.05
    left, right = rig.node._volts
    assert left == pytest.approx(_expected(2.0, st.omega_left_radps), abs=1e-9)
    assert right == pytest.approx(_expected(-1.0, st.omega_right_radps), abs=1e-9)
    # less than at rest: the proportional term shrinks as the wheel catches up
    assert 7.68 < left < 15.68 and -7.84 < right < -3.84


def test_wheel_velocity_voltage_is_clamped_to_the_24_v_supply(rig: _Rig) -> None:
    rig.command(BRAKE, 0.0, 0.0)
    rig.node._tick(0)
    rig.command(WHEEL_VELOCITY, 5.0, -5.0)  # 3.84 x 5 + 4 x 5 = 39.2 V wanted
    rig.node._tick(10 * MS)
    assert rig.node._volts == (24.0, -24.0)
