"""torque_profile: a scripted motor-torque command, to excite the stage.

Publishes ``/stage/<a>/torque_command`` (N m) at ``rate_hz``: a sinusoidal
motor current of ``current_amplitude_a`` at ``frequency_hz`` times the axis's
torque constant; the thesis's Sec. 4.3 drive is 2 A at 8 Hz.  Stands in for
a controller in demos and tests.
"""

from __future__ import annotations

import math
import sys
from typing import Any

from rclpy.node import Node
from std_msgs.msg import Float64

from rfsea_core.errors import ParameterError

from ..contract import torque_command_topic
from ..ros.cdr import encode_float64
from ..ros.dataloop import DataLoop
from ..ros.executable import node_main
from ..ros.parameters import (
    Setting,
    axis_help_rows,
    axis_list,
    axis_params,
    current_values,
    declare_axis_parameters,
    declare_settings,
    help_rows,
    number,
    reject_unknown_overrides,
)
from ..ros.transport import command_qos
from . import parameter_names

SUMMARY = __doc__.split("\n\n", 1)[1]

#: The node's parameters (with the per-axis Table 1 blocks, for the torque constant).
SETTINGS = (
    Setting("axes", ["x", "y"], "axes to drive", dynamic_typing=True),
    Setting("rate_hz", 1000.0, "command rate, Hz"),
    Setting("current_amplitude_a", 2.0, "motor current amplitude, A (torque = Kt * current)"),
    Setting("frequency_hz", 8.0, "drive frequency, Hz"),
)


class TorqueProfile(Node):
    """The ``torque_profile`` node: a sinusoidal torque command on each axis, at ``rate_hz``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("torque_profile", **kwargs)
        declare_settings(self, SETTINGS)
        self.axes = axis_list(self.get_parameter("axes").value)
        for axis in self.axes:
            declare_axis_parameters(self, axis)
        reject_unknown_overrides(self, parameter_names())
        values = current_values(self)
        rate = number(values["rate_hz"], "rate_hz", positive=True)
        current = number(values["current_amplitude_a"], "current_amplitude_a", minimum=0.0)
        frequency = number(values["frequency_hz"], "frequency_hz", minimum=0.0)
        if frequency >= 0.5 * rate:
            raise ParameterError(
                f"parameter 'frequency_hz' ({frequency:g} Hz) must be below half of rate_hz "
                f"({rate:g} Hz)"
            )
        self._amplitude = {a: current * axis_params(values, a).torque_constant for a in self.axes}
        self._omega = 2.0 * math.pi * frequency
        self.loop = DataLoop(self)
        self._pubs = {
            a: self.loop.publisher(Float64, torque_command_topic(a), command_qos())
            for a in self.axes
        }
        self._start = self.get_clock().now().nanoseconds
        self.loop.every(1.0 / rate, self._tick)
        self.loop.start()

    def destroy_node(self) -> None:
        """Destroy the data loop (its thread and companion node), then the node."""
        self.loop.destroy()
        super().destroy_node()

    def _tick(self) -> None:
        t = (self.get_clock().now().nanoseconds - self._start) * 1e-9
        s = math.sin(self._omega * t)
        for axis, pub in self._pubs.items():
            pub.publish(encode_float64(self._amplitude[axis] * s))


def main(argv: list[str] | None = None) -> int:
    """The ``torque_profile`` executable: ``--help``, or the node spun until stopped.

    Returns the exit status.
    """
    return node_main(
        "torque_profile", SUMMARY, help_rows(SETTINGS) + axis_help_rows(), TorqueProfile, argv
    )


if __name__ == "__main__":
    sys.exit(main())
