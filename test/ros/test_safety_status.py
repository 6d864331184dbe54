"""The /stage/<a>/safety message: built and read back, refused when malformed."""

from __future__ import annotations

import pytest
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from rfsea_core.errors import InputError
from rfsea_ros.ros.diagnostics import ERROR, OK
from rfsea_ros.ros.safety_status import (
    ACTIVE,
    STATES,
    STOPPED,
    safety_qos,
    safety_status,
    safety_topic,
    state_of,
)


@pytest.mark.parametrize("state", STATES)
def test_a_status_reads_back_as_its_state_and_cause(state):
    msg = safety_status("x", state, "force 120 N > 100 N", ERROR, {"torque_nm": 0.01})
    assert isinstance(msg, DiagnosticStatus)
    assert state_of(msg) == (state, "force 120 N > 100 N")
    assert msg.level == bytes([ERROR])
    assert msg.name == "rfsea safety x" and msg.hardware_id == "rfsea_x"
    assert msg.message == f"{state}: force 120 N > 100 N"
    assert [(kv.key, kv.value) for kv in msg.values] == [
        ("state", state),
        ("cause", "force 120 N > 100 N"),
        ("torque_nm", "0.01"),
    ]


def test_an_active_axis_without_cause():
    msg = safety_status("y", ACTIVE, "", OK, {})
    assert state_of(msg) == (ACTIVE, "") and msg.message == "active"


def test_topic_and_qos():
    assert safety_topic("y") == "/stage/y/safety"
    qos = safety_qos()
    assert qos.depth == 1
    assert qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.reliability == ReliabilityPolicy.RELIABLE


@pytest.mark.parametrize(
    "state, level, values, match",
    [
        ("halted", OK, {}, "safety state must be one of inactive, active, stopped"),
        (STOPPED, 7, {}, "safety level must be OK, WARN or ERROR"),
        (STOPPED, ERROR, {"cause": "x"}, "may not repeat cause"),
    ],
)
def test_bad_arguments_are_refused(state, level, values, match):
    with pytest.raises(InputError, match=match):
        safety_status("x", state, "", level, values)


@pytest.mark.parametrize(
    "values",
    [[], [KeyValue(key="state", value="running")], [KeyValue(key="cause", value="c")]],
)
def test_a_status_without_a_valid_state_is_refused(values):
    msg = DiagnosticStatus(name="rfsea safety x", values=values)
    with pytest.raises(InputError, match="has no valid state"):
        state_of(msg)
