"""CommandGuard and DriveLimits: limits, watchdog and travel check of the actuator driver."""

from __future__ import annotations

import math

import pytest

from rfsea_core import ParameterError
from rfsea_core.command_guard import CommandGuard, DriveLimits

KT = 0.0136


@pytest.mark.parametrize(
    "field", ["torque_limit", "current_limit", "watchdog_timeout_s", "travel_limit"]
)
@pytest.mark.parametrize("value", [0.0, -1.0, math.inf, "1"])
def test_bad_limits_are_refused_by_name(field, value):
    with pytest.raises(ParameterError, match=field):
        DriveLimits(**{field: value})


def guard(**limits):
    return CommandGuard(
        DriveLimits(
            **{
                "torque_limit": 0.1,
                "current_limit": 5.0,
                "watchdog_timeout_s": 0.1,
                "travel_limit": 0.1,
                **limits,
            }
        ),
        KT,
    )


def test_no_command_means_zero_torque_and_no_alarm_until_armed():
    g = guard()
    out = g.apply(now_s=10.0, load_position=0.0)
    assert (out.torque, out.current, out.watchdog_expired) == (0.0, 0.0, False)
    g.reset(now_s=10.0)  # activation arms the watchdog
    assert not g.apply(10.05, 0.0).watchdog_expired
    assert g.apply(10.2, 0.0).watchdog_expired


def test_commands_flow_until_the_watchdog_expires():
    g = guard()
    g.command(0.01, now_s=1.0)
    out = g.apply(1.05, 0.0)
    assert (
        out.torque == 0.01 and out.current == pytest.approx(0.01 / KT) and not out.watchdog_expired
    )
    out = g.apply(1.11, 0.0)
    assert out.torque == 0.0 and out.current == 0.0 and out.watchdog_expired


def test_the_smaller_of_torque_and_current_limit_applies():
    g = guard(torque_limit=0.1, current_limit=5.0)  # 5 A * 0.0136 = 0.068 N m < 0.1 N m
    assert g.max_torque == pytest.approx(5.0 * KT)
    assert g.command(1.0, 0.0)  # reported as saturating
    out = g.apply(0.0, 0.0)
    assert (
        out.saturated
        and out.torque == pytest.approx(5.0 * KT)
        and out.current == pytest.approx(5.0)
    )
    g.command(-1.0, 0.0)
    assert g.apply(0.0, 0.0).current == pytest.approx(-5.0)
    g = guard(torque_limit=0.01)
    assert not g.command(0.005, 0.0) and g.command(0.02, 0.0)
    assert g.apply(0.0, 0.0).torque == 0.01


def test_past_the_travel_limit_only_torque_back_in_is_applied():
    g = guard(travel_limit=0.05)
    g.command(0.01, 0.0)
    assert g.apply(0.0, 0.06).travel_blocked and g.apply(0.0, 0.06).torque == 0.0
    assert g.apply(0.0, -0.06).torque == 0.01  # pushing back towards the middle
    g.command(-0.01, 0.0)
    assert g.apply(0.0, -0.06).torque == 0.0 and g.apply(0.0, 0.06).torque == -0.01


def test_non_finite_command_is_zero_torque():
    g = guard()
    g.command(math.nan, 0.0)
    assert g.apply(0.0, 0.0).torque == 0.0


def test_guard_refuses_a_bad_torque_constant():
    with pytest.raises(ParameterError, match="torque_constant"):
        CommandGuard(DriveLimits(), 0.0)
