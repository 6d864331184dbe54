"""force_estimator: the external force on each axis, live.

With ``source:=joint_states`` (the default) it subscribes
``/stage/<a>/joint_states`` and publishes, for every accepted sample and
stamped with its stamp, ``/stage/<a>/external_force`` (the estimate minus
the tare bias), ``/stage/<a>/spring_force`` (Ks * x_s, for comparison) and
``/stage/<a>/external_force_std`` (the estimate's standard deviation, N:
published when it changes by 5 % and once per diagnostics period; it grows
after lost samples and when the readings disagree with the model).  This is
the mode for recorded bags (``bag_player``) and for drivers of other makes.
With ``smoother_lag_s`` > 0 (Kalman observers) it also publishes
``/stage/<a>/external_force_smoothed``: the fixed-lag smoother's estimate of
the sample ``smoother_lag_s`` back, stamped with that sample's stamp (for
logging and analysis where a delay is acceptable; the last samples before
the stream stops wait for their future and are not published).

With ``source:=drivers`` the drivers estimate in their own sampling loop
(``actuator_driver -p observer:=kalman``: no sample is lost between the
encoders and the observer); this node then only combines their estimates
and offers the tare services.

Either way it publishes ``/stage/external_force`` (both axes, once every
axis has reached a stamp, each axis's estimate at that stamp).
``/stage/tare`` (std_srvs/Trigger) averages each axis's estimate over the
last ``tare_window_s`` and subtracts it from then on, provided the stage is
at rest (standard deviation below ``tare_max_std``) and no bias exceeds
``tare_max_bias_n`` (5 N: a larger one is more likely someone leaning on the
load than a bias; the answer says so and nothing changes);
``/stage/force_tare`` (std_srvs/Trigger) tares beyond that limit too, with a
warning in the log.  The biases are on ``/stage/<a>/force_bias`` (latched;
drivers that estimate apply them).  ``/stage/clear_tare`` removes them.

The observer and its settings are parameters and can be changed at run time
(``ros2 param set``): a change is validated by building the new observers
and refused with the reason if that fails; a valid change warms the new
observer on the last 0.5 s of samples before it takes over, so the estimate
does not jump.  Rejected samples (NaN, absurd values, wrong joint names,
duplicate or out-of-order stamps, readings the innovation gate refuses) are
counted in the diagnostics and get no output.

The 1 kHz data path runs on a :class:`rfsea_ros.ros.dataloop.DataLoop`: its
own thread and a companion node, ``<name>_data``, that no executor spins
(an rclpy executor costs several times the observer per message).
"""

from __future__ import annotations

import sys
import threading
from typing import Any, Mapping

from rclpy.node import Node

from rfsea_core.errors import RfseaError, SampleRejected
from rfsea_core.tare import TareRefused, TareWindow

from ..contract import external_force_topic, force_bias_topic, joint_states_topic
from ..ros.cdr import JointStateDecoder, decode_wrench_stamped
from ..ros.dataloop import DataLoop
from ..ros.diagnostics import ERROR, OK, WARN, DiagnosticsPublisher, diagnostic_status
from ..ros.estimation import (
    OFFLINE_ONLY,
    STREAMING_OBSERVERS,
    TARE_SETTINGS,
    AxisEstimation,
    Combiner,
    EstimatorSettings,
    estimator_setting_table,
    estimator_settings,
)
from ..ros.executable import node_main
from ..ros.parameters import (
    Setting,
    ValidatedParameters,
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
from ..ros.transport import WrenchPublisher, latched_qos, sensor_qos
from . import parameter_names

SUMMARY = __doc__.split("\n\n", 1)[1]
SOURCES = ("joint_states", "drivers")

#: The node's parameters (with source joint_states, the per-axis Table 1 blocks come on top).
SETTINGS = (
    Setting("axes", ["x", "y"], "axes to estimate", dynamic_typing=True),
    Setting(
        "source",
        "joint_states",
        "joint_states: estimate from /stage/<a>/joint_states; drivers: the drivers estimate, "
        "this node combines and tares",
        choices=SOURCES,
    ),
    Setting(
        "observer",
        "kalman",
        "observer (changeable at run time)",
        read_only=False,
        choices=STREAMING_OBSERVERS,
        note=OFFLINE_ONLY,
    ),
    *estimator_setting_table(read_only=False),
    *TARE_SETTINGS,
    Setting("diagnostics_period_s", 1.0, "diagnostics period, s"),
)

#: The services that tare: within ``tare_max_bias_n``, and regardless of it.
TARE_SERVICE, FORCE_TARE_SERVICE = "/stage/tare", "/stage/force_tare"


class ForceEstimator(ValidatedParameters, Node):
    """The ``force_estimator`` node; see the module docstring.

    ``subscribe=False`` leaves the inputs to in-process callers
    (:meth:`on_joint_state` / :meth:`on_axis_estimate`), as the one-process ``stage`` does.
    """

    def __init__(self, *, subscribe: bool = True, **kwargs: Any) -> None:
        super().__init__("force_estimator", **kwargs)
        declare_settings(self, SETTINGS)
        self.axes = axis_list(self.get_parameter("axes").value)
        self.source = self.get_parameter("source").value
        estimating = self.source == "joint_states"
        if estimating:
            for axis in self.axes:
                declare_axis_parameters(self, axis, read_only=False)  # validated at run time
        reject_unknown_overrides(self, parameter_names())
        self.settings = self.build_settings(current_values(self))
        self.enable_parameter_validation()

        self.loop = loop = DataLoop(self)
        self.data_node = loop.node
        data, resolve = loop.node, self.resolve_topic_name
        self._combined_pub = WrenchPublisher(
            data, resolve(external_force_topic(None)), sensor_qos()
        )
        self.combiner = Combiner(
            self.axes, lambda stamp, x, y: self._combined_pub.publish(stamp, x, y, 0.0)
        )
        self._bias_pubs = {
            a: WrenchPublisher(self, force_bias_topic(a), latched_qos()) for a in self.axes
        }
        self.biases = {a: 0.0 for a in self.axes}
        self.estimations: dict[str, AxisEstimation] = {}
        self._driver_tares: dict[str, TareWindow] = {}
        self._tare_lock = threading.Lock()
        if estimating:
            from sensor_msgs.msg import JointState

            for axis in self.axes:
                estimation = AxisEstimation(data, axis, self.settings[axis], resolve)
                estimation.listeners.append(
                    lambda a, stamp, force, spring, std: self.combiner.add(a, stamp, force)
                )
                self.estimations[axis] = estimation
                if subscribe:
                    decode = JointStateDecoder(axis).decode
                    loop.subscribe(
                        JointState,
                        joint_states_topic(axis),
                        lambda raw, a=axis, d=decode: self._on_raw_joint_state(a, d, raw),
                        sensor_qos(),
                    )
        else:
            from geometry_msgs.msg import WrenchStamped

            for axis in self.axes:
                self._driver_tares[axis] = self._tare_window()
                if subscribe:
                    loop.subscribe(
                        WrenchStamped,
                        external_force_topic(axis),
                        lambda raw, a=axis: self._on_raw_estimate(a, raw),
                        sensor_qos(),
                    )
        from std_srvs.srv import Trigger

        self.create_service(Trigger, TARE_SERVICE, lambda q, r: self._tare(r, force=False))
        self.create_service(Trigger, FORCE_TARE_SERVICE, lambda q, r: self._tare(r, force=True))
        self.create_service(Trigger, "/stage/clear_tare", self._on_clear_tare)
        self._diagnostics = DiagnosticsPublisher(self)
        self._received_estimates = {a: 0 for a in self.axes}
        self.create_timer(
            number(
                self.get_parameter("diagnostics_period_s").value,
                "diagnostics_period_s",
                positive=True,
            ),
            self._publish_diagnostics,
        )
        self._publish_biases(0)
        loop.start()  # last: its thread calls into everything set up above
        mode = (
            f"observer {self.settings[self.axes[0]].observer}"
            if estimating
            else "combining the drivers' estimates"
        )
        self.get_logger().info(f"{mode} on axes {', '.join(self.axes)}")

    def _tare_window(self) -> TareWindow:
        first = self.settings[self.axes[0]]
        return TareWindow(first.tare_samples, first.tare_max_std)

    # -- settings --------------------------------------------------------------
    def build_settings(self, values: Mapping[str, Any]) -> dict[str, EstimatorSettings]:
        """Per-axis settings from parameter values.

        A bad value raises ParameterError naming the parameter.
        """
        if self.source == "joint_states":
            return {
                axis: estimator_settings(values, axis_params(values, axis)) for axis in self.axes
            }
        from rfsea_core.params import ActuatorParams

        settings = estimator_settings(values, ActuatorParams())  # only the tare settings matter
        return {axis: settings for axis in self.axes}

    def apply_settings(self, settings: dict[str, EstimatorSettings]) -> None:
        """Hand each axis's estimation its new, validated settings.

        With source drivers, the tare windows start afresh if their settings changed.
        """
        previous, self.settings = self.settings, settings
        for axis, estimation in self.estimations.items():
            estimation.apply(settings[axis])
        if self._driver_tares and (
            settings[self.axes[0]].tare_samples,
            settings[self.axes[0]].tare_max_std,
        ) != (previous[self.axes[0]].tare_samples, previous[self.axes[0]].tare_max_std):
            self._driver_tares = {axis: self._tare_window() for axis in self.axes}
        first = settings[self.axes[0]]
        if self.estimations:
            self.get_logger().info(f"observer {first.observer} {dict(first.observer_options)}")

    def destroy_node(self) -> None:
        """Destroy the data loop (its thread and companion node), then the node."""
        self.loop.destroy()
        super().destroy_node()

    # -- data path ---------------------------------------------------------------
    def _on_raw_joint_state(self, axis: str, decode: Any, raw: bytes) -> None:
        estimation = self.estimations[axis]
        try:
            sample = decode(raw)
        except SampleRejected as err:
            estimation.stats.received += 1
            estimation.stats.window_received += 1
            estimation.stats.reject(err.reason)
            return
        estimation.on_sample(sample)

    def on_joint_state(self, axis: str, sample: Any) -> None:
        """One parsed joint state (in-process callers)."""
        self.estimations[axis].on_sample(sample)

    def _on_raw_estimate(self, axis: str, raw: bytes) -> None:
        try:
            stamp, force = decode_wrench_stamped(raw)
        except SampleRejected:
            return
        self.on_axis_estimate(axis, stamp, force[0] if axis == "x" else force[1])

    def on_axis_estimate(self, axis: str, stamp_ns: int, force: float) -> None:
        """One driver's estimate (source drivers): combine it and keep it for the tare."""
        self._received_estimates[axis] += 1
        with self._tare_lock:  # the data loop adds, the tare service reads
            self._driver_tares[axis].add(force)
        self.combiner.add(axis, stamp_ns, force)

    # -- tare --------------------------------------------------------------------
    def _new_bias(self, axis: str, force: bool) -> float:
        """The axis's new bias; RfseaError when refused (TareRefused: beyond the limit)."""
        if self.estimations:
            return self.estimations[axis].tare_bias(force=force)
        # the drivers' estimates have their current bias subtracted already
        limit = self.settings[axis].tare_max_bias_n
        with self._tare_lock:
            return self._driver_tares[axis].tare(
                limit, previous_bias_n=self.biases[axis], force=force
            )

    def _tare(self, response: Any, *, force: bool) -> Any:
        """``/stage/tare`` (``force`` false) and ``/stage/force_tare``: every axis or none."""
        biases: dict[str, float] = {}
        for axis in self.axes:
            try:
                biases[axis] = self._new_bias(axis, force)
            except TareRefused as err:
                response.success = False
                response.message = (
                    f"tare refused: axis {axis}: {err} Nothing changed; unload the stage, or "
                    f"call {FORCE_TARE_SERVICE} to tare anyway (the limit is tare_max_bias_n)"
                )
                self.get_logger().warning(response.message)
                return response
            except RfseaError as err:
                response.success, response.message = False, f"tare refused: axis {axis}: {err}"
                return response
        self._set_biases(biases)
        response.success = True
        response.message = "tared: " + ", ".join(f"{a} {b:+.3f} N" for a, b in biases.items())
        beyond = [a for a, b in biases.items() if abs(b) > self.settings[a].tare_max_bias_n]
        if force and beyond:
            limit = self.settings[beyond[0]].tare_max_bias_n
            response.message = (
                f"{response.message} (forced: beyond tare_max_bias_n = {limit:g} N on axis "
                f"{', '.join(beyond)}; once that load goes, every estimate is off by it)"
            )
            self.get_logger().warning(response.message)
        else:
            self.get_logger().info(response.message)
        return response

    def _on_clear_tare(self, request: Any, response: Any) -> Any:
        self._set_biases({a: 0.0 for a in self.axes})
        response.success, response.message = True, "tare cleared"
        return response

    def _set_biases(self, biases: dict[str, float]) -> None:
        self.biases = biases
        for axis, estimation in self.estimations.items():
            estimation.bias = biases[axis]
        with self._tare_lock:
            for window in self._driver_tares.values():
                window.clear()
        self._publish_biases(self.combiner.latest_stamp_ns)

    def _publish_biases(self, stamp_ns: int) -> None:
        stamp = max(stamp_ns, 0) or self.get_clock().now().nanoseconds
        for axis, bias in self.biases.items():
            self._bias_pubs[axis].publish_axis(stamp, axis, bias)

    # -- diagnostics ---------------------------------------------------------------
    def _best_effort_publishers(self, topic: str) -> list[str]:
        """Publishers of a topic whose best-effort QoS this reliable subscription cannot take.

        The QoS-event callbacks that would report it are off on the data path, see node_support.
        """
        from rclpy.qos import ReliabilityPolicy

        return [
            info.node_name or "?"
            for info in self.get_publishers_info_by_topic(self.resolve_topic_name(topic))
            if info.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
        ]

    def _publish_diagnostics(self) -> None:
        statuses = []
        for axis, estimation in self.estimations.items():
            level, message, values = estimation.status()
            best_effort = self._best_effort_publishers(joint_states_topic(axis))
            if values["input_rate_hz"] == "0.0" and best_effort:
                level, message = (
                    ERROR,
                    (
                        f"no joint states: {', '.join(best_effort)} publish best-effort, this "
                        "node subscribes reliable (QoS mismatch)"
                    ),
                )
            statuses.append(
                diagnostic_status(
                    f"rfsea force_estimator {axis}", f"rfsea_{axis}", level, message, values
                )
            )
        if not self.estimations:
            counts = dict(self._received_estimates)
            self._received_estimates = {a: 0 for a in self.axes}
            silent = [a for a, n in counts.items() if n == 0]
            level, message = (
                (WARN, f"no estimates from the driver of {', '.join(silent)}")
                if silent
                else (OK, "combining")
            )
            statuses.append(
                diagnostic_status(
                    "rfsea force_estimator",
                    "rfsea_stage",
                    level,
                    message,
                    {f"{a}_estimates": n for a, n in counts.items()},
                )
            )
        self._diagnostics.publish(statuses)


def main(argv: list[str] | None = None) -> int:
    """The ``force_estimator`` executable: ``--help``, or the node spun until stopped.

    Returns the exit status.
    """
    return node_main(
        "force_estimator", SUMMARY, help_rows(SETTINGS) + axis_help_rows(), ForceEstimator, argv
    )


if __name__ == "__main__":
    sys.exit(main())
