"""bag_player: plays a recorded bag into the graph, with /clock.

Publishes every message of ``bag`` (mcap or sqlite3; or only ``topics``) at
its recorded pace times ``rate``, as the recorded bytes (no re-encoding), and
``/clock`` with the bag's time when ``publish_clock`` is true, so that nodes
started with ``use_sim_time:=true`` (e.g. force_estimator) process the
recording as if it were live.  Exits when the bag ends unless ``loop``.
"""

from __future__ import annotations

import importlib
import sys
import time
from typing import Any

from rclpy.node import Node

from rfsea_core.errors import ParameterError
from rfsea_ros.bag.errors import BagError

from ..bag.reader import open_reader
from ..ros.executable import node_main
from ..ros.parameters import Setting, declare_settings, help_rows, number, reject_unknown_overrides
from ..ros.transport import data_publisher, latched_qos, sensor_qos
from . import parameter_names

SUMMARY = __doc__.split("\n\n", 1)[1]

#: The player's parameters.
SETTINGS = (
    Setting("bag", "", "bag to play, the directory of a rosbag2 bag (required)"),
    Setting("rate", 1.0, "playback speed, times the recorded pace"),
    Setting("loop", False, "start again at the end"),
    Setting("publish_clock", True, "publish /clock with the bag's time"),
    Setting("topics", [""], "topics to play (empty: all)", dynamic_typing=True),
    Setting(
        "wait_for_subscribers",
        0,
        "before playing, wait until every joint_states topic played (every topic if none) "
        "has this many subscribers (0: start at once)",
    ),
    Setting("wait_timeout_s", 10.0, "longest wait for subscribers, s"),
)


def message_class(msgtype: str) -> Any:
    """The rclpy class of ``pkg/msg/Name``, or None if that package is not installed."""
    package, _, name = msgtype.partition("/msg/")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError):
        return None


class BagPlayer(Node):
    """The ``bag_player`` node: a bag's recorded messages, played at their pace times ``rate``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("bag_player", **kwargs)
        declare_settings(self, SETTINGS)
        reject_unknown_overrides(self, parameter_names())
        path = self.get_parameter("bag").value
        self.rate = number(self.get_parameter("rate").value, "rate", positive=True)
        if not path:
            raise ParameterError("parameter 'bag' is required: --ros-args -p bag:=PATH")
        self.loop = bool(self.get_parameter("loop").value)
        topics = self.get_parameter("topics").value or []  # `topics:=[]` arrives untyped: None
        if not isinstance(topics, (list, tuple)) or not all(isinstance(t, str) for t in topics):
            raise ParameterError(
                f"parameter 'topics' must be a list of topic names, got {topics!r}"
            )
        wanted = {t for t in topics if t}
        self._reader = open_reader(path)
        self._connections = [c for c in self._reader.connections if not wanted or c.topic in wanted]
        missing = wanted - {c.topic for c in self._connections}
        if missing:
            raise BagError(f"{path}: no topic(s) {', '.join(sorted(missing))} in the bag")
        self._topic_publishers: dict[str, Any] = {}
        for connection in self._connections:
            cls = message_class(connection.msgtype)
            if cls is None:
                self.get_logger().warning(
                    f"skipping {connection.topic}: type {connection.msgtype} not installed"
                )
                continue
            if connection.topic not in self._topic_publishers:
                # latched topics (transient local when recorded: biases, settings) stay latched
                latched = any(
                    getattr(getattr(q, "durability", None), "value", None) == 1
                    for q in getattr(connection.ext, "offered_qos_profiles", ()) or ()
                )
                qos = latched_qos() if latched else sensor_qos()
                self._topic_publishers[connection.topic] = data_publisher(
                    self, cls, connection.topic, qos
                )
        if not self._topic_publishers:
            raise BagError(f"{path}: nothing to play")
        self._clock_pub = None
        if self.get_parameter("publish_clock").value:
            from rosgraph_msgs.msg import Clock

            self._clock_pub = data_publisher(self, Clock, "/clock", 10)
            self._clock_msg = Clock()
        self.played = 0
        self.finished = False
        wanted_subscribers = self.get_parameter("wait_for_subscribers").value
        if wanted_subscribers < 0:
            raise ParameterError(
                f"parameter 'wait_for_subscribers' must be >= 0, got {wanted_subscribers}"
            )
        self._wanted_subscribers = wanted_subscribers
        timeout = number(self.get_parameter("wait_timeout_s").value, "wait_timeout_s", minimum=0.0)
        self._wait_deadline = time.monotonic() + timeout
        self._playing = False
        self.create_timer(0.001, self._tick)
        self.get_logger().info(
            f"playing {path} ({sum(c.msgcount for c in self._connections)} messages) "
            f"at rate {self.rate:g}"
        )

    def _start_playback(self) -> None:
        self._messages = self._reader.messages(connections=self._connections)
        self._pending = next(self._messages, None)
        self._bag_start = self._pending[1] if self._pending else 0
        self._wall_start = time.monotonic()

    def _ready(self) -> bool:
        watched = [p for t, p in self._topic_publishers.items() if t.endswith("/joint_states")]
        counts = [p.get_subscription_count() for p in watched or self._topic_publishers.values()]
        if min(counts) >= self._wanted_subscribers:
            return True
        if time.monotonic() > self._wait_deadline:
            self.get_logger().warning(f"playing without all subscribers (counts {counts})")
            return True
        return False

    def _tick(self) -> None:
        if self.finished:
            return
        if not self._playing:
            if not self._ready():
                return
            self._playing = True
            self._start_playback()
        bag_now = self._bag_start + int((time.monotonic() - self._wall_start) * self.rate * 1e9)
        if self._clock_pub is not None:
            self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(
                bag_now, 1_000_000_000
            )
            self._clock_pub.publish(self._clock_msg)
        while self._pending is not None and self._pending[1] <= bag_now:
            connection, _, rawdata = self._pending
            publisher = self._topic_publishers.get(connection.topic)
            if publisher is not None:
                publisher.publish(bytes(rawdata))
                self.played += 1
            self._pending = next(self._messages, None)
        if self._pending is None:
            if self.loop:
                self._start_playback()
            else:
                self.finished = True
                self.get_logger().info(f"bag finished: {self.played} messages played")

    def destroy_node(self) -> None:
        """Close the bag, then destroy the node."""
        self._reader.close()
        super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    """The ``bag_player`` executable: ``--help``, or the bag played until it ends or is stopped.

    Returns the exit status.
    """
    return node_main(
        "bag_player",
        SUMMARY,
        help_rows(SETTINGS),
        BagPlayer,
        argv,
        until=lambda node: node.finished,
    )


if __name__ == "__main__":
    sys.exit(main())
