#!/usr/bin/env python3
"""Cost of the 1 kHz path's message handling: our CDR codec against the maintained ones (a script).

Per message, best of several runs, all in one process:

- decode a JointState into (stamp, motor angle, spring deformation, torque):
  ``rfsea_ros.ros.cdr.JointStateDecoder`` (with the joint-name checks), rosbags'
  ``typestore.deserialize_cdr`` and rclpy's ``deserialize_message`` (each then reading
  the fields);
- encode a WrenchStamped from (stamp, force): ``WrenchStampedEncoder``, rosbags'
  ``serialize_cdr`` and rclpy's ``serialize_message`` (each building the message first).

Run:  .venv/bin/python scripts/benchmark_cdr.py [--messages 20000]
"""

from __future__ import annotations

import argparse
import time
from typing import Any, Callable


def best_per_call(function: Callable[[], Any], calls: int, repeats: int = 5) -> float:
    """Best-of-``repeats`` seconds per call of ``function`` over ``calls`` calls."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            function()
        best = min(best, (time.perf_counter() - start) / calls)
    return best


def main() -> None:
    """Time each codec and print the table."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--messages", type=int, default=20000)
    args = parser.parse_args()

    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import deserialize_message, serialize_message
    from rosbags.typesys import Stores, get_typestore
    from sensor_msgs.msg import JointState

    from rfsea_ros.ros.cdr import JointStateDecoder, WrenchStampedEncoder

    typestore = get_typestore(Stores.ROS2_JAZZY)
    rb = typestore.types
    stamp, force = 1_767_225_600_123_000_000, 12.5
    # the input of all three: rosbags' encoding, which rclpy reads as well (rclpy's own carries
    # padding at the end that rosbags refuses)
    import numpy as np

    raw = bytes(
        typestore.serialize_cdr(
            rb["sensor_msgs/msg/JointState"](
                header=rb["std_msgs/msg/Header"](
                    stamp=rb["builtin_interfaces/msg/Time"](sec=1_767_225_600, nanosec=123_000_000),
                    frame_id="stage",
                ),
                name=["x_motor", "x_spring"],
                position=np.array([0.123, 4.5e-5]),
                velocity=np.array([], dtype=np.float64),
                effort=np.array([0.01, 6.3]),
            ),
            "sensor_msgs/msg/JointState",
        )
    )
    assert list(deserialize_message(raw, JointState).position) == [0.123, 4.5e-5]

    decoder = JointStateDecoder("x")

    def ours_decode() -> Any:
        return decoder.decode(raw)

    def rosbags_decode() -> Any:
        msg = typestore.deserialize_cdr(raw, "sensor_msgs/msg/JointState")
        return (
            msg.header.stamp.sec,
            msg.header.stamp.nanosec,
            list(msg.name),
            float(msg.position[0]),
            float(msg.position[1]),
            float(msg.effort[0]),
        )

    def rclpy_decode() -> Any:
        msg = deserialize_message(raw, JointState)
        return (
            msg.header.stamp.sec,
            msg.header.stamp.nanosec,
            list(msg.name),
            msg.position[0],
            msg.position[1],
            msg.effort[0],
        )

    encoder = WrenchStampedEncoder()

    def ours_encode() -> bytes:
        return encoder.encode(stamp, force, 0.0, 0.0)

    def rosbags_encode() -> Any:
        sec, nanosec = divmod(stamp, 1_000_000_000)
        header = rb["std_msgs/msg/Header"](
            stamp=rb["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id="stage"
        )
        vector = rb["geometry_msgs/msg/Vector3"]
        wrench = rb["geometry_msgs/msg/Wrench"](
            force=vector(x=force, y=0.0, z=0.0), torque=vector(x=0.0, y=0.0, z=0.0)
        )
        message = rb["geometry_msgs/msg/WrenchStamped"](header=header, wrench=wrench)
        return typestore.serialize_cdr(message, "geometry_msgs/msg/WrenchStamped")

    def rclpy_encode() -> Any:
        message = WrenchStamped()
        message.header.frame_id = "stage"
        message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        message.wrench.force.x = force
        return serialize_message(message)

    # they agree before they are timed: ours and rosbags' byte for byte; rclpy's differ only in
    # the padding it leaves uninitialized, and it reads ours back as the same message
    assert ours_encode() == bytes(rosbags_encode())
    assert deserialize_message(ours_encode(), WrenchStamped) == deserialize_message(
        rclpy_encode(), WrenchStamped
    )
    ours = ours_decode()
    assert ours.stamp_ns == stamp and (ours.motor_angle, ours.spring_deformation) == (0.123, 4.5e-5)

    rows = []
    for label, function in (
        ("decode JointState: ours", ours_decode),
        ("decode JointState: rosbags", rosbags_decode),
        ("decode JointState: rclpy", rclpy_decode),
        ("encode WrenchStamped: ours", ours_encode),
        ("encode WrenchStamped: rosbags", rosbags_encode),
        ("encode WrenchStamped: rclpy", rclpy_encode),
    ):
        rows.append((label, best_per_call(function, args.messages)))
    print(f"Per message, best of 5 runs of {args.messages} (one process)")
    for label, seconds in rows:
        kind = label.split(":")[0]
        ours_cost = next(s for lab, s in rows if lab == f"{kind}: ours")
        print(f"  {label:<32}{seconds * 1e6:8.2f} us   {seconds / ours_cost:5.1f}x ours")
    decode, encode = rows[0][1], rows[3][1]
    best_other = min(rows[1][1], rows[2][1]) + 3 * min(rows[4][1], rows[5][1])
    print(
        f"  per sample on the estimator's path (1 decode, 3 encodes): ours "
        f"{(decode + 3 * encode) * 1e6:.1f} us, the best maintained ones "
        f"{best_other * 1e6:.1f} us; "
        f"at 2 x 1 kHz that is {2000 * (decode + 3 * encode) * 100:.1f} % of a core against "
        f"{2000 * best_other * 100:.1f} %"
    )


if __name__ == "__main__":
    main()
