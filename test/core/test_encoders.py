"""EncoderGeometry: counts <-> SI through the encoders' resolution and drivetrain."""

from __future__ import annotations

import math

import pytest

from rfsea_core import ActuatorParams, ParameterError
from rfsea_core.encoders import EncoderGeometry


def test_default_geometry_gives_the_thesis_quanta():
    geometry = EncoderGeometry()
    # 5000-line quadrature encoder: 2 pi / 20000 rad; 13 bits behind a 4:1 gear on a 52 mm pulley
    assert geometry.motor_angle_per_count == pytest.approx(2 * math.pi / 20000, rel=1e-15)
    assert geometry.spring_deformation_per_count == pytest.approx(
        2 * math.pi * 0.052 / (8192 * 4), rel=1e-15
    )
    assert geometry.matches(ActuatorParams())
    assert not geometry.matches(ActuatorParams(spring_deformation_quantum=9.78e-7))


def test_counts_and_si_round_trip():
    geometry = EncoderGeometry()
    angle, deformation = geometry.to_si(12345, -678)
    assert geometry.to_counts(angle, deformation) == (12345, -678)
    assert geometry.to_counts(angle + 0.4 * geometry.motor_angle_per_count, deformation) == (
        12345,
        -678,
    )


@pytest.mark.parametrize(
    "field, value",
    [
        ("motor_counts_per_rev", 0),
        ("motor_counts_per_rev", 1.5),
        ("spring_counts_per_rev", True),
        ("spring_gear_ratio", -4.0),
        ("spring_pulley_radius", math.nan),
    ],
)
def test_bad_geometry_is_refused_by_name(field, value):
    with pytest.raises(ParameterError, match=field):
        EncoderGeometry(**{field: value})
