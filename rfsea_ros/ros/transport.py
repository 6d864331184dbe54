"""Publishing and subscribing on the 1 kHz topics.

QoS of the contract, raw CDR, no event handlers.
"""

from __future__ import annotations

from typing import Any

from ..contract import COMMAND_QOS, LATCHED_QOS, SENSOR_QOS, QosSpec


def qos(spec: QosSpec) -> Any:
    """The rclpy QoSProfile of a contract QoS (keep-last history)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        depth=spec.depth,
        history=HistoryPolicy.KEEP_LAST,
        reliability=(
            ReliabilityPolicy.RELIABLE
            if spec.reliability == "reliable"
            else ReliabilityPolicy.BEST_EFFORT
        ),
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL
            if spec.durability == "transient_local"
            else DurabilityPolicy.VOLATILE
        ),
    )


def sensor_qos(depth: int = SENSOR_QOS.depth) -> Any:
    """:data:`rfsea_ros.contract.SENSOR_QOS` (a deeper or shallower queue with ``depth``)."""
    return qos(SENSOR_QOS._replace(depth=depth))


def command_qos() -> Any:
    """:data:`rfsea_ros.contract.COMMAND_QOS`: reliable, keep-last 1."""
    return qos(COMMAND_QOS)


def latched_qos() -> Any:
    """:data:`rfsea_ros.contract.LATCHED_QOS`: transient local, depth 1."""
    return qos(LATCHED_QOS)


def data_publisher(node: Any, msg_type: Any, topic: str, qos_profile: Any) -> Any:
    """A publisher without QoS-event handlers.

    rclpy adds a default event handler to every publisher and subscription,
    and each one is a waitable the executor re-adds to its wait set on every
    cycle; on a node with a dozen topics at 1 kHz that overhead alone decides
    whether it keeps up.
    """
    from rclpy.event_handler import PublisherEventCallbacks

    return node.create_publisher(
        msg_type,
        topic,
        qos_profile,
        event_callbacks=PublisherEventCallbacks(use_default_callbacks=False),
    )


def data_subscription(
    node: Any, msg_type: Any, topic: str, callback: Any, qos_profile: Any, *, raw: bool = False
) -> Any:
    """A subscription without QoS-event handlers (see :func:`data_publisher`).

    With ``raw``, the callback gets CDR bytes.
    """
    from rclpy.event_handler import SubscriptionEventCallbacks

    return node.create_subscription(
        msg_type,
        topic,
        callback,
        qos_profile,
        raw=raw,
        event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False),
    )


class WrenchPublisher:
    """Publishes WrenchStamped in frame ``stage``, serialized directly.

    The bytes come from :mod:`rfsea_ros.ros.cdr`.
    """

    def __init__(self, node: Any, topic: str, qos: Any) -> None:
        from geometry_msgs.msg import WrenchStamped

        from .cdr import WrenchStampedEncoder

        self.publisher = data_publisher(node, WrenchStamped, topic, qos)
        self._encode = WrenchStampedEncoder().encode

    def publish(self, stamp_ns: int, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> None:
        """Publish the force (x, y, z) stamped ``stamp_ns``."""
        self.publisher.publish(self._encode(stamp_ns, x, y, z))

    def publish_axis(self, stamp_ns: int, axis: str, value: float) -> None:
        """``value`` in the axis's component, the others zero."""
        if axis == "x":
            self.publisher.publish(self._encode(stamp_ns, value, 0.0, 0.0))
        elif axis == "y":
            self.publisher.publish(self._encode(stamp_ns, 0.0, value, 0.0))
        else:
            self.publisher.publish(self._encode(stamp_ns, 0.0, 0.0, value))


class JointStatePublisher:
    """Publishes JointState with fixed joint names, serialized directly.

    Two positions, two efforts.
    """

    def __init__(
        self, node: Any, topic: str, names: list[str], qos: Any, frame_id: str = ""
    ) -> None:
        from sensor_msgs.msg import JointState

        from .cdr import JointStateEncoder

        self.publisher = data_publisher(node, JointState, topic, qos)
        self._encode = JointStateEncoder(names, frame_id).encode

    def publish(
        self, stamp_ns: int, position: tuple[float, float], effort: tuple[float, float]
    ) -> None:
        """Publish two positions and two efforts stamped ``stamp_ns``."""
        self.publisher.publish(self._encode(stamp_ns, position, effort))
