"""Left and right are mirror images everywhere in the diagnosis and the compensation.

On the ARTEMIC circuit the left-wheel faults are found later than the right-wheel ones and
used to leave a different position error. These tests pin down that the cause is not in the
code (a sign or an index that treats one wheel differently): the bank fed a drive and its
mirror image (wheels swapped, yaw negated) gives the mirrored verdict at the same tick and
the swapped radii; the odometry and eq. 18 with per-wheel radii are mirror-symmetric. The
asymmetry is the circuit's (docs/diagnosis.md, "Why left and right differ").
"""

from __future__ import annotations

import pytest

from afc_embedded.control.kinematics import wheel_setpoints_for
from afc_embedded.control.types import BodyCommand, Pose, WheelGeometry
from afc_embedded.estimation.diagnosis import DiagnosisBank
from afc_embedded.estimation.hypotheses import Hypothesis
from afc_embedded.estimation.odometry import OdometryParams, OdometryState, update_odometry
from tests.unit.test_diagnosis_bank import bump, drive, flat, no_fault

MIRROR = {
    Hypothesis.NOMINAL: Hypothesis.NOMINAL,
    Hypothesis.UNAVAILABLE: Hypothesis.UNAVAILABLE,
    Hypothesis.FLAT_LEFT: Hypothesis.FLAT_RIGHT,
    Hypothesis.FLAT_RIGHT: Hypothesis.FLAT_LEFT,
    Hypothesis.BUMP_LEFT: Hypothesis.BUMP_RIGHT,
    Hypothesis.BUMP_RIGHT: Hypothesis.BUMP_LEFT,
}


@pytest.mark.parametrize("fault", [flat, bump], ids=["flat", "bump"])
def test_the_bank_is_mirror_symmetric(fault: object) -> None:
    data = drive(30.0, fault, no_fault)  # type: ignore[arg-type]
    bank, mirror = DiagnosisBank(), DiagnosisBank()
    named: set[Hypothesis] = set()
    for (cl, cr), gyro, t in data:
        a = bank.step((cl, cr), gyro)
        b = mirror.step((cr, cl), -gyro)
        assert b.hypothesis is MIRROR[a.hypothesis], f"t = {t:.2f} s"
        named.add(a.hypothesis)
    a, b = bank.output, mirror.output
    assert a.radius_left_m == pytest.approx(b.radius_right_m, abs=1e-9)
    assert a.radius_right_m == pytest.approx(b.radius_left_m, abs=1e-9)
    assert a.gyro_bias_radps == pytest.approx(-b.gyro_bias_radps, abs=1e-9)
    assert a.probabilities[1] == pytest.approx(b.probabilities[2], abs=1e-6)  # flat L / R
    assert a.probabilities[3] == pytest.approx(b.probabilities[4], abs=1e-6)  # bump L / R
    # The drive did name the left fault (the mirror then named the right one).
    assert {Hypothesis.FLAT_LEFT, Hypothesis.BUMP_LEFT} & named


def test_odometry_and_eq18_are_mirror_symmetric() -> None:
    # Flat left (0.26 m) turning one way is flat right turning the other way.
    g, gm = WheelGeometry(0.26, 0.30, 0.30), WheelGeometry(0.30, 0.26, 0.30)
    start = OdometryState(Pose(0.0, 0.0, 0.0), counts=(0, 0))
    a = update_odometry(OdometryParams(), start, (12000, 16384), 1.0, g, 0.2, 0.5)
    b = update_odometry(OdometryParams(), start, (16384, 12000), 1.0, gm, -0.2, 0.5)
    assert a.pose.phi_rad == pytest.approx(-b.pose.phi_rad, abs=1e-12)
    assert a.pose.x_m == pytest.approx(b.pose.x_m, abs=1e-12)
    assert a.pose.y_m == pytest.approx(-b.pose.y_m, abs=1e-12)
    w = wheel_setpoints_for(BodyCommand(0.4, 0.5), g)
    wm = wheel_setpoints_for(BodyCommand(0.4, -0.5), gm)
    assert w.left_radps == pytest.approx(wm.right_radps, abs=1e-12)
    assert w.right_radps == pytest.approx(wm.left_radps, abs=1e-12)
