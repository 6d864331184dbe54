"""A probe node that records what the graph publishes, and publishes test inputs."""

from __future__ import annotations

import threading
from collections import defaultdict
from typing import Any

from rclpy.node import Node

from rfsea_ros.ros.transport import sensor_qos


def stamp_ns(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class Probe(Node):
    """Subscribes to topics and keeps every message (thread-safe lists)."""

    def __init__(self, name: str = "test_probe") -> None:
        super().__init__(name)
        self.messages: dict[str, list[Any]] = defaultdict(list)
        self._lock = threading.Lock()

    def record(self, topic: str, msg_type: Any, depth: int = 1000) -> None:
        def store(msg: Any) -> None:
            with self._lock:
                self.messages[topic].append(msg)

        self.create_subscription(msg_type, topic, store, sensor_qos(depth))

    def get(self, topic: str) -> list[Any]:
        with self._lock:
            return list(self.messages[topic])

    def count(self, topic: str) -> int:
        with self._lock:
            return len(self.messages[topic])
