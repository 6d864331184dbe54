"""Reading test bags back, independently of the code under test (plain rosbags)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore


def read_all(path: Path) -> dict[str, list]:
    """{topic: [(log_time, msg), ...]} for every message of a bag."""
    out: dict[str, list] = defaultdict(list)
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, timestamp, rawdata in reader.messages():
            out[connection.topic].append(
                (timestamp, reader.deserialize(rawdata, connection.msgtype))
            )
    return dict(out)


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
