"""Diagnostics: one DiagnosticStatus per concern, on /diagnostics, with the node's clock."""

from __future__ import annotations

from typing import Any, Mapping

from .transport import data_publisher


def diagnostic_status(
    name: str, hardware_id: str, level: int, message: str, values: Mapping[str, Any]
) -> Any:
    """A diagnostic_msgs/DiagnosticStatus; ``values`` become its key-value pairs, as strings."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    return DiagnosticStatus(
        level=bytes([level]),
        name=name,
        message=message,
        hardware_id=hardware_id,
        values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()],
    )


OK, WARN, ERROR, STALE = 0, 1, 2, 3


class DiagnosticsPublisher:
    """Publishes DiagnosticStatus lists on ``/diagnostics``, stamped with the node's clock."""

    def __init__(self, node: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self._node = node
        self._array = DiagnosticArray
        self.publisher = data_publisher(node, DiagnosticArray, "/diagnostics", 10)

    def publish(self, statuses: list[Any]) -> None:
        """Publish ``statuses`` as one DiagnosticArray, stamped now."""
        array = self._array(status=statuses)
        array.header.stamp = self._node.get_clock().now().to_msg()
        self.publisher.publish(array)
