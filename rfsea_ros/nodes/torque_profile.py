"""torque_profile: a scripted motor-torque command, to excite the stage.

Publishes ``/stage/<a>/torque_command`` (N m) at ``rate_hz``.  ``excitation:=sine``
(the default): a sinusoidal motor current of ``current_amplitude_a`` at
``frequency_hz`` times the axis's torque constant; the thesis's Sec. 4.3
drive is 2 A at 8 Hz.  ``excitation:=calibration``: the identification
excitation of ``rfsea identify`` (``rfsea_core.identification.calibration_excitation``,
the same function as ``rfsea simulate calibration``), a periodic multisine
designed per axis from its parameters so that its peak stays at
``calibration.torque_fraction`` of the drive's limit (``<axis>.limits.*``)
and the load within its travel; record the joint states while it runs and
give the bag to ``rfsea identify``.  Stands in for a controller in demos
and tests.
"""

from __future__ import annotations

import math
import sys
from typing import Any

from rclpy.node import Node
from std_msgs.msg import Float64

from rfsea_core.errors import ParameterError
from rfsea_core.identification import CalibrationExcitation, calibration_excitation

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
    drive_limits,
    help_rows,
    number,
    reject_unknown_overrides,
)
from ..ros.transport import command_qos
from . import parameter_names

SUMMARY = __doc__.split("\n\n", 1)[1]

#: The node's parameters (with the per-axis Table 1 and limits blocks, for the torque
#: constant and, with the calibration profile, the drive's limits and the travel).
SETTINGS = (
    Setting("axes", ["x", "y"], "axes to drive", dynamic_typing=True),
    Setting("rate_hz", 1000.0, "command rate, Hz"),
    Setting(
        "excitation",
        "sine",
        "sine: current_amplitude_a at frequency_hz; calibration: the rfsea identify multisine",
        choices=("sine", "calibration"),
    ),
    Setting("current_amplitude_a", 2.0, "sine: motor current amplitude, A (torque = Kt * current)"),
    Setting("frequency_hz", 8.0, "sine: drive frequency, Hz"),
    Setting(
        "calibration.torque_fraction",
        0.8,
        "calibration: peak torque as a fraction of the drive's limit (min of limits.torque_limit "
        "and limits.current_limit * Kt)",
    ),
    Setting("calibration.period_s", 2.0, "calibration: period of the multisine, s"),
    Setting("calibration.min_frequency_hz", 0.5, "calibration: lowest line, Hz"),
    Setting("calibration.max_frequency_hz", 40.0, "calibration: highest line, Hz"),
    Setting("calibration.fade_in_s", 1.0, "calibration: raised-cosine fade-in, s"),
)


class TorqueProfile(Node):
    """The ``torque_profile`` node: a sinusoidal torque command on each axis, at ``rate_hz``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("torque_profile", **kwargs)
        declare_settings(self, SETTINGS)
        self.axes = axis_list(self.get_parameter("axes").value)
        for axis in self.axes:
            declare_axis_parameters(self, axis, limits=True)
        reject_unknown_overrides(self, parameter_names())
        values = current_values(self)
        rate = number(values["rate_hz"], "rate_hz", positive=True)
        current = number(values["current_amplitude_a"], "current_amplitude_a", minimum=0.0)
        frequency = number(values["frequency_hz"], "frequency_hz", minimum=0.0)
        self.excitation = str(values["excitation"])
        highest = (
            number(values["calibration.max_frequency_hz"], "calibration.max_frequency_hz")
            if self.excitation == "calibration"
            else frequency
        )
        name = (
            "calibration.max_frequency_hz" if self.excitation == "calibration" else "frequency_hz"
        )
        if highest >= 0.5 * rate:
            raise ParameterError(
                f"parameter '{name}' ({highest:g} Hz) must be below half of rate_hz ({rate:g} Hz)"
            )
        self._amplitude = {a: current * axis_params(values, a).torque_constant for a in self.axes}
        self._omega = 2.0 * math.pi * frequency
        self.excitations: dict[str, CalibrationExcitation] = {}
        if self.excitation == "calibration":
            self.excitations = {a: calibration_of(values, a) for a in self.axes}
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
        if self.excitations:
            for axis, pub in self._pubs.items():
                pub.publish(encode_float64(float(self.excitations[axis](t))))
            return
        s = math.sin(self._omega * t)
        for axis, pub in self._pubs.items():
            pub.publish(encode_float64(self._amplitude[axis] * s))


def calibration_of(values: dict[str, Any], axis: str) -> CalibrationExcitation:
    """The calibration excitation of an axis from the node's parameter values."""
    params = axis_params(values, axis)
    limits = drive_limits(values, axis)
    settings = {
        key: number(values[f"calibration.{key}"], f"calibration.{key}", positive=True)
        for key in ("torque_fraction", "period_s", "min_frequency_hz", "max_frequency_hz")
    }
    return calibration_excitation(
        params,
        limits.max_torque(params.torque_constant),
        limits.travel_limit,
        torque_fraction=settings["torque_fraction"],
        period_s=settings["period_s"],
        min_frequency_hz=settings["min_frequency_hz"],
        max_frequency_hz=settings["max_frequency_hz"],
        fade_in_s=number(values["calibration.fade_in_s"], "calibration.fade_in_s", minimum=0.0),
    )


def main(argv: list[str] | None = None) -> int:
    """The ``torque_profile`` executable: ``--help``, or the node spun until stopped.

    Returns the exit status.
    """
    return node_main(
        "torque_profile",
        SUMMARY,
        help_rows(SETTINGS) + axis_help_rows(limits=True),
        TorqueProfile,
        argv,
    )


if __name__ == "__main__":
    sys.exit(main())
