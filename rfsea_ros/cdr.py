"""Direct CDR encoding of the messages on the 1 kHz path.

The data path reads ``sensor_msgs/JointState`` and writes
``geometry_msgs/WrenchStamped`` (and ``std_msgs/Float64`` commands) as raw
CDR: little-endian, XCDR1 as Fast DDS and Cyclone DDS use for ROS 2;
primitives aligned to their size relative to the start of the payload, after
the 4-byte encapsulation header; strings as a uint32 length (with the NUL)
and the bytes; sequences as a uint32 count and the elements.  The tests
check both directions against rclpy's serializer.

Why not a maintained codec (``scripts/benchmark_cdr.py``, one run here, per
message): decoding a JointState takes 7.7 us here, 13.0 us with rosbags'
``deserialize_cdr`` and 22.2 us with rclpy's ``deserialize_message``;
encoding a WrenchStamped 0.5 us, 8.2 us and 21.2 us.  A sample on the
estimator's path (one decode, three encodes) costs 9.2 us against 37.6 us
with the best of the others: at two axes and 1 kHz, 1.8 % of a core against
7.5 %, in each estimating process.  And rosbags refuses the JointStates that
rclpy publishers send ("CDR message size mismatch": rclpy pads the end).
"""

from __future__ import annotations

import struct

from rfsea_core.errors import SampleRejected

from .contract import FRAME_ID, join_stamp, split_stamp
from .messages import JointSample, joint_sample

_LITTLE_ENDIAN_CDR = b"\x00\x01\x00\x00"
_UINT32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) & ~(size - 1)


_FLOAT64 = struct.Struct("<d")


def encode_float64(value: float) -> bytes:
    """std_msgs/Float64 as CDR."""
    return _LITTLE_ENDIAN_CDR + _FLOAT64.pack(value)


def decode_float64(data: bytes) -> float:
    """The value of a CDR std_msgs/Float64; SampleRejected("malformed") if it is not one."""
    if data[:2] != b"\x00\x01" or len(data) < 12:
        raise SampleRejected("malformed", "not a little-endian CDR Float64")
    return float(_FLOAT64.unpack_from(data, 4)[0])


def decode_wrench_stamped(data: bytes) -> tuple[int, tuple[float, float, float]]:
    """(stamp_ns, force xyz) of a CDR WrenchStamped.

    SampleRejected("malformed") if it is not one.
    """
    if data[:2] != b"\x00\x01":
        raise SampleRejected("malformed", "not little-endian CDR")
    try:
        payload = memoryview(data)[4:]
        sec, nanosec = _TIME.unpack_from(payload, 0)
        (frame_length,) = _UINT32.unpack_from(payload, 8)
        offset = _align(12 + frame_length, 8)
        force = struct.unpack_from("<3d", payload, offset)
    except (struct.error, ValueError) as err:
        raise SampleRejected("malformed", f"cannot decode WrenchStamped: {err}") from None
    return join_stamp(sec, nanosec), force


class WrenchStampedEncoder:
    """Serializes WrenchStamped messages with a fixed frame id, force only (torque zero)."""

    def __init__(self, frame_id: str = FRAME_ID) -> None:
        frame = frame_id.encode() + b"\x00"
        head = 8 + 4 + len(frame)  # stamp, string length, string
        padding = _align(head, 8) - head
        self._struct = struct.Struct(f"<iII{len(frame)}s{padding}x6d")
        self._frame = frame

    def encode(self, stamp_ns: int, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> bytes:
        """A WrenchStamped of force (x, y, z) at ``stamp_ns``, as CDR."""
        sec, nanosec = split_stamp(stamp_ns)
        return _LITTLE_ENDIAN_CDR + self._struct.pack(
            sec, nanosec, len(self._frame), self._frame, x, y, z, 0.0, 0.0, 0.0
        )


class JointStateEncoder:
    """Serializes JointState messages with fixed joint names.

    Two positions, no velocity, two efforts.
    """

    def __init__(self, names: list[str], frame_id: str = FRAME_ID) -> None:
        body = bytearray()
        offset = 8  # payload offset after the stamp

        def put(raw: bytes, alignment: int) -> None:
            nonlocal offset
            padding = _align(offset, alignment) - offset
            body.extend(bytes(padding) + raw)
            offset += padding + len(raw)

        frame = frame_id.encode() + b"\x00"
        put(_UINT32.pack(len(frame)) + frame, 4)
        put(_UINT32.pack(len(names)), 4)
        for name in names:
            raw = name.encode() + b"\x00"
            put(_UINT32.pack(len(raw)) + raw, 4)
        put(_UINT32.pack(2), 4)  # position count
        self._prefix = bytes(body)
        position_pad = _align(offset, 8) - offset
        offset += position_pad + 16
        velocity_pad = _align(offset, 4) - offset  # velocity count 0, effort count 2
        offset += velocity_pad + 8
        effort_pad = _align(offset, 8) - offset
        self._tail = struct.Struct(f"<{position_pad}x2d{velocity_pad}xII{effort_pad}x2d")

    def encode(
        self, stamp_ns: int, position: tuple[float, float], effort: tuple[float, float]
    ) -> bytes:
        """A JointState with these positions and efforts at ``stamp_ns``, as CDR."""
        sec, nanosec = split_stamp(stamp_ns)
        return (
            _LITTLE_ENDIAN_CDR
            + _TIME.pack(sec, nanosec)
            + self._prefix
            + self._tail.pack(position[0], position[1], 0, 2, effort[0], effort[1])
        )


def decode_joint_state(
    data: bytes,
) -> tuple[int, list[bytes], tuple[float, ...], tuple[float, ...]]:
    """(stamp_ns, names, position, effort) of a CDR JointState.

    SampleRejected("malformed") if it is not one.
    """
    if data[:2] != b"\x00\x01":
        raise SampleRejected("malformed", "not little-endian CDR")
    try:
        return _decode_joint_state(memoryview(data)[4:])
    except (struct.error, IndexError, ValueError) as err:
        raise SampleRejected("malformed", f"cannot decode JointState: {err}") from None


def _decode_joint_state(
    payload: memoryview,
) -> tuple[int, list[bytes], tuple[float, ...], tuple[float, ...]]:
    sec, nanosec = _TIME.unpack_from(payload, 0)
    (frame_length,) = _UINT32.unpack_from(payload, 8)
    offset = _align(12 + frame_length, 4)
    (count,) = _UINT32.unpack_from(payload, offset)
    offset += 4
    names = []
    for _ in range(count):
        offset = _align(offset, 4)
        (length,) = _UINT32.unpack_from(payload, offset)
        names.append(bytes(payload[offset + 4 : offset + 3 + length]))
        offset += 4 + length
    position, offset = _float64_sequence(payload, offset)
    _, offset = _float64_sequence(payload, offset)  # velocity, unused
    effort, offset = _float64_sequence(payload, offset)
    return join_stamp(sec, nanosec), names, position, effort


class JointStateDecoder:
    """Reads one axis's ``/stage/<a>/joint_states`` from CDR into a :class:`JointSample`.

    Raises :class:`SampleRejected` with the reasons of
    :func:`rfsea_ros.messages.parse_joint_state`, and ``malformed`` for
    bytes that are not a little-endian CDR JointState.
    """

    def __init__(self, axis: str) -> None:
        self.axis = axis

    def decode(self, data: bytes) -> JointSample:
        """The checked sample of one CDR joint state (SampleRejected otherwise)."""
        stamp, names, position, effort = decode_joint_state(data)
        return joint_sample(
            self.axis, stamp, [n.decode(errors="replace") for n in names], position, effort
        )


def _float64_sequence(payload: memoryview, offset: int) -> tuple[tuple[float, ...], int]:
    offset = _align(offset, 4)
    (count,) = _UINT32.unpack_from(payload, offset)
    offset += 4
    if count == 0:
        return (), offset
    if count > (len(payload) - offset) // 8 + 1:
        raise ValueError(f"sequence of {count} doubles does not fit the message")
    offset = _align(offset, 8)
    values = struct.unpack_from(f"<{count}d", payload, offset)
    return values, offset + 8 * count
