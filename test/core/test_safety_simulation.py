"""The hand-held axis with sensor faults: the safety layer stops it before the hand is hurt.

Physical bounds: ISO/TS 15066 allows 140 N of quasi-static contact force on a
hand, and the stage has 0.1 m of travel.  After a protective stop (category 0)
the drive must apply no torque at all.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rfsea_core import ActuatorParams, ParameterError, make_controller
from rfsea_core import interaction as ia
from rfsea_core.safety_simulation import FAULTS, STALL_FAULT, FaultRun, simulate_fault

P = ActuatorParams()
HOLD = ia.HandCoupling(2000.0, 50.0)
TORQUE_LIMIT = 0.068
HAND_LIMIT_N = 140.0
TRAVEL_M = 0.1
FAULT_S = 1.0
SLOW = ia.hand_motion("slow_oscillation")


def run(fault: str | None, duration_s: float = 2.0) -> FaultRun:
    controller = make_controller("spring", P, 1e-3, torque_limit=TORQUE_LIMIT)
    motion = SLOW._replace(duration_s=duration_s)
    return simulate_fault(
        P, controller, motion, HOLD, fault, fault_s=FAULT_S, travel_limit_m=TRAVEL_M
    )


def within_physical_bounds(result: FaultRun) -> None:
    assert result.peak_hand_force() < HAND_LIMIT_N
    assert np.abs(result.load_position).max() < TRAVEL_M
    assert np.all(np.abs(result.torque) <= TORQUE_LIMIT)


def test_without_a_fault_the_axis_never_stops() -> None:
    result = run(None, SLOW.duration_s)
    assert math.isnan(result.stop_s) and result.cause == ""
    assert result.t[-1] == pytest.approx(SLOW.duration_s - 1e-3)
    # the controller does work: torque flows and the hand moves the load its +-2 cm
    assert np.abs(result.torque).max() > 0.1 * TORQUE_LIMIT
    assert result.last_torque_s() > SLOW.duration_s - 0.1
    assert np.abs(result.load_position).max() > 0.01
    within_physical_bounds(result)


@pytest.mark.parametrize(
    ("fault", "cause"),
    [
        ("stamps_frozen", "stamps"),
        ("motor_encoder_stuck", "encoders"),
        ("motor_encoder_sign", "encoders"),
        (STALL_FAULT, "no accepted sample"),
    ],
)
def test_a_fault_stops_within_a_quarter_second_and_the_torque_stays_off(
    fault: str, cause: str
) -> None:
    duration = 2.2 if fault == STALL_FAULT else 1.8  # the stall's burst comes at 2.0 s
    result = run(fault, duration)
    assert FAULT_S <= result.stop_s <= FAULT_S + 0.25, result.cause
    assert cause in result.cause
    after = result.t >= result.stop_s
    assert after.sum() > 300  # a good part of the run is after the stop
    assert np.all(result.torque[after] == 0.0)
    assert result.last_torque_s() < result.stop_s
    assert np.any(result.torque[result.t < FAULT_S] != 0.0)  # it was working before
    within_physical_bounds(result)


def test_an_unknown_fault_is_refused() -> None:
    controller = make_controller("spring", P, 1e-3, torque_limit=TORQUE_LIMIT)
    with pytest.raises(ParameterError, match="unknown fault 'encoder_on_fire'"):
        simulate_fault(P, controller, SLOW, HOLD, "encoder_on_fire")


def test_the_named_faults_are_the_documented_ones() -> None:
    assert {"stamps_frozen", "motor_encoder_stuck", "motor_encoder_sign"} <= set(FAULTS)
    assert STALL_FAULT not in FAULTS


@pytest.mark.parametrize(
    "fault", ["spring_encoder_stuck", "spring_encoder_sign", "stamps_backwards"]
)
def test_the_other_faults_keep_the_hand_safe(fault: str) -> None:
    result = run(fault, 1.8)
    within_physical_bounds(result)
    if not math.isnan(result.stop_s):  # a stop, if any, is a category 0 stop
        assert result.stop_s >= FAULT_S
        assert np.all(result.torque[result.t >= result.stop_s] == 0.0)
