"""The direct CDR codec against rclpy's own serializer (the ground truth)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from rfsea_core.errors import SampleRejected
from rfsea_ros.messages import parse_joint_state
from rfsea_ros.ros.cdr import JointStateDecoder, WrenchStampedEncoder


@pytest.mark.parametrize("frame_id", ["stage", "", "a", "a_much_longer_frame_name"])
def test_encoded_wrench_is_what_rclpy_deserializes(frame_id):
    rng = np.random.default_rng(3)
    encoder = WrenchStampedEncoder(frame_id)
    for _ in range(50):
        stamp = int(rng.integers(0, 2**31 - 1)) * 1_000_000_000 + int(
            rng.integers(0, 1_000_000_000)
        )
        x, y, z = rng.normal(size=3) * 100
        msg = deserialize_message(encoder.encode(stamp, x, y, z), WrenchStamped)
        assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == stamp
        assert msg.header.frame_id == frame_id
        assert (msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z) == (x, y, z)
        assert (msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z) == (0.0, 0.0, 0.0)


def joint_state(names, position, velocity, effort, frame_id="stage", stamp=(12, 345)):
    msg = JointState(name=names, position=position, velocity=velocity, effort=effort)
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    return msg


CASES = [
    (["x_motor", "x_spring"], [1.0, 2.0], [], [3.0, 4.0], "stage"),
    (["x_motor", "x_spring"], [1.0, 2.0], [5.0, 6.0], [3.0, 4.0], ""),
    (["x_motor", "x_spring", "extra"], [1.0, 2.0, 9.0], [], [3.0, 4.0, 1.0], "abc"),
    (["x_motor", "x_spring"], [-1e300, 1e-300], [0.5], [0.25], "frame_1234567"),
]


@pytest.mark.parametrize("names,position,velocity,effort,frame", CASES)
def test_decoder_reads_what_rclpy_serializes(names, position, velocity, effort, frame):
    msg = joint_state(names, position, velocity, effort, frame)
    got = JointStateDecoder("x").decode(serialize_message(msg))
    assert got == parse_joint_state(msg, "x")


@pytest.mark.parametrize(
    "names,position,effort,reason",
    [
        (["y_motor", "y_spring"], [1.0, 2.0], [3.0], "wrong_names"),
        (["x_motor"], [1.0], [3.0], "wrong_names"),
        (["x_motor", "x_spring"], [1.0], [3.0], "missing_position"),
        (["x_motor", "x_spring"], [1.0, 2.0], [], "missing_effort"),
        (["x_motor", "x_spring"], [math.nan, 2.0], [3.0], "not_finite"),
        (["x_motor", "x_spring"], [1.0, 2.0], [math.inf], "not_finite"),
    ],
)
def test_decoder_rejects_like_the_message_parser(names, position, effort, reason):
    msg = joint_state(names, position, [], effort)
    with pytest.raises(SampleRejected) as decoded:
        JointStateDecoder("x").decode(serialize_message(msg))
    with pytest.raises(SampleRejected) as parsed:
        parse_joint_state(msg, "x")
    assert decoded.value.reason == parsed.value.reason == reason


def test_truncated_or_foreign_bytes_are_rejected_not_raised():
    data = serialize_message(joint_state(["x_motor", "x_spring"], [1.0, 2.0], [], [3.0, 4.0]))
    decoder = JointStateDecoder("x")
    for cut in (3, 10, 30, 60):
        with pytest.raises(SampleRejected, match="cannot decode|not little-endian") as err:
            decoder.decode(data[:cut])
        assert err.value.reason == "malformed"
    with pytest.raises(SampleRejected):
        decoder.decode(b"\x01\x00\x00\x00" + data[4:])  # big-endian marker


@pytest.mark.parametrize(
    "names,frame",
    [
        (["x_motor", "x_spring"], "stage"),
        (["y_motor_encoder", "y_spring_encoder"], ""),
        (["a", "bb", "ccc"], "f"),
    ],
)
def test_encoded_joint_state_is_what_rclpy_deserializes(names, frame):
    from rfsea_ros.ros.cdr import JointStateEncoder

    encoder = JointStateEncoder(names, frame)
    msg = deserialize_message(
        encoder.encode(1_234_000_000_567, (1.5, -2.5), (3.25, 4.0)), JointState
    )
    assert list(msg.name) == names and msg.header.frame_id == frame
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1234, 567)
    assert (
        list(msg.position) == [1.5, -2.5]
        and list(msg.velocity) == []
        and list(msg.effort) == [3.25, 4.0]
    )
