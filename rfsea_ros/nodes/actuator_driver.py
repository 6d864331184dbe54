"""actuator_driver: one RFSEA axis, from encoder counts and motor current to the ROS contract.

A lifecycle node.  Configured (inactive or active) it publishes
``/stage/<a>/joint_states`` for every hardware sample: position
``[theta_m rad, x_s m]`` from the counts, effort ``[tau_m, Ks * x_s]`` with
tau_m = Kt * actual current.  Only when active does it apply
``/stage/<a>/torque_command`` (N m) to the motor, within the torque and
current limits, behind a command watchdog on the steady clock and a travel
check on the load position; inactive, the current command is zero.
Commands are kept one deep and a command published longer ago than the
watchdog timeout (its source stalled, a flooded transport held it, or this
node stalled) is dropped, never applied late.

With ``observer`` set to an observer (``kalman``, ``lfo``, ...) it also
estimates the external force in its sampling loop, where every sample and
the torque applied over it are known, and publishes
``/stage/<a>/external_force``, ``/stage/<a>/spring_force`` and
``/stage/<a>/external_force_std`` as ``force_estimator`` does (run
``force_estimator -p source:=drivers`` for the combined topic and the tare).
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any, NamedTuple

from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import Node as LifecycleNode
from rclpy.lifecycle import State, TransitionCallbackReturn

from rfsea_core.command_guard import CommandGuard, GuardedCommand
from rfsea_core.encoders import EncoderGeometry
from rfsea_core.errors import RfseaError
from rfsea_core.params import ActuatorParams

from ..canopen.settings import SETTINGS as CANOPEN_SETTINGS
from ..contract import (
    FRAME_ID,
    force_bias_topic,
    joint_names,
    joint_states_topic,
    torque_command_topic,
)
from ..messages import JointSample
from ..ros.cdr import decode_float64
from ..ros.dataloop import DataLoop
from ..ros.diagnostics import ERROR, OK, WARN, DiagnosticsPublisher, diagnostic_status
from ..ros.estimation import (
    OFFLINE_ONLY,
    STREAMING_OBSERVERS,
    AxisEstimation,
    EstimatorSettings,
    estimator_setting_table,
    estimator_settings,
)
from ..ros.executable import print_help, spin_node, wants_help
from ..ros.parameters import (
    Setting,
    axis_help_rows,
    axis_name,
    axis_params,
    current_values,
    declare_axis_parameters,
    declare_settings,
    drive_limits,
    encoder_geometry,
    help_rows,
    number,
    reject_unknown_overrides,
)
from ..ros.transport import JointStatePublisher, command_qos, latched_qos, sensor_qos
from . import parameter_names
from .backends import ActuatorBackend, EncoderReading, backend_class, make_backend

SUMMARY = __doc__.split("\n\n", 1)[1]

#: The driver's own parameters (the per-axis blocks come on top: Table 1, encoder, limits).
SETTINGS = (
    Setting(
        "axis",
        "x",
        "axis this driver runs, x or y; -p axis:=y also names the node actuator_driver_y "
        "(with the axis only in a parameter file, name it too: -r __node:=actuator_driver_y)",
        dynamic_typing=True,
    ),
    Setting("backend", "sim", "hardware backend: sim, canopen, or package.module:ClassName"),
    Setting("autostart", False, "configure and activate on start (simulation; not for hardware)"),
    Setting("diagnostics_period_s", 1.0, "diagnostics period, s"),
    Setting(
        "observer",
        "none",
        "estimate the external force in the sampling loop with this observer (none: do not)",
        choices=("none", *STREAMING_OBSERVERS),
        note=OFFLINE_ONLY,
    ),
    *estimator_setting_table(read_only=True),
    *CANOPEN_SETTINGS,
)

_NO_COMMAND = GuardedCommand(0.0, 0.0, False, False, False)


class _Configuration(NamedTuple):
    """What configuring needs, validated from the parameters."""

    params: ActuatorParams
    geometry: EncoderGeometry
    guard: CommandGuard
    diagnostics_period_s: float
    estimation: EstimatorSettings | None


class ActuatorDriver(LifecycleNode):
    """Driver of one axis (parameter ``axis``).

    The hardware is a :mod:`rfsea_ros.nodes.backends` backend.  ``backend`` (an
    :class:`ActuatorBackend` object) overrides the ``backend`` parameter: the
    one-process ``stage`` hands its drivers the plant itself.
    """

    def __init__(
        self,
        *,
        axis: str | None = None,
        node_name: str | None = None,
        backend: ActuatorBackend | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(node_name or "actuator_driver", **kwargs)
        declare_settings(self, SETTINGS, defaults={"axis": axis or "x"})
        self.axis = axis_name(self.get_parameter("axis").value)
        declare_axis_parameters(self, self.axis, encoder=True, limits=True)
        reject_unknown_overrides(self, parameter_names())
        if backend is None:
            backend_class(self.get_parameter("backend").value)  # a bad name fails here, at start
        self._validated(current_values(self))  # and so does a bad parameter (all are read-only)
        self._backend_object = backend
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._backend: ActuatorBackend | None = None
        self._lock = (
            threading.RLock()
        )  # the data loop and the executor share the guard and the backend
        self.estimation: AxisEstimation | None = None
        self._active = False
        self._reset_counters()
        if self.get_parameter("autostart").value:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise RfseaError(
                    f"axis {self.axis}: autostart failed to configure (see the log above)"
                )
            self.trigger_activate()

    # -- lifecycle -----------------------------------------------------------
    def _validated(self, values: dict[str, Any]) -> "_Configuration":
        """The driver's configuration from parameter values; ParameterError naming a bad one."""
        params = axis_params(values, self.axis)
        observer = values["observer"]
        return _Configuration(
            params,
            encoder_geometry(values, self.axis),
            CommandGuard(drive_limits(values, self.axis), params.torque_constant),
            number(values["diagnostics_period_s"], "diagnostics_period_s", positive=True),
            None if observer == "none" else estimator_settings(values, params),
        )

    def on_configure(self, state: State) -> TransitionCallbackReturn:
        """Check the parameters, then open the hardware, the publishers and the data loop.

        A bad parameter is logged and fails the transition.
        """
        values = current_values(self)
        try:
            config = self._validated(values)
            backend = self._backend_object or make_backend(values["backend"], values)
        except RfseaError as err:
            self.get_logger().error(f"configure failed: {err}")
            return TransitionCallbackReturn.FAILURE
        self.params, self.geometry, self.guard = config.params, config.geometry, config.guard
        period, estimator_settings_ = config.diagnostics_period_s, config.estimation
        if not self.geometry.matches(self.params):
            self.get_logger().warning(
                f"encoder geometry gives {self.geometry.motor_angle_per_count:.6g} rad and "
                f"{self.geometry.spring_deformation_per_count:.6g} m per count, "
                f"but the observers assume {self.params.motor_angle_quantum:.6g} rad and "
                f"{self.params.spring_deformation_quantum:.6g} m"
            )
        from geometry_msgs.msg import WrenchStamped
        from std_msgs.msg import Float64

        loop = DataLoop(self)
        self._joint_pub = JointStatePublisher(
            loop.node,
            self.resolve_topic_name(joint_states_topic(self.axis)),
            joint_names(self.axis),
            sensor_qos(),
            frame_id=FRAME_ID,
        )
        self._diagnostics = DiagnosticsPublisher(self)
        loop.subscribe(
            Float64,
            torque_command_topic(self.axis),
            self._on_torque_command,
            command_qos(),
            with_info=True,
        )
        self._bias_sub = None
        if estimator_settings_ is not None:
            self.estimation = AxisEstimation(
                loop.node, self.axis, estimator_settings_, self.resolve_topic_name
            )
            self._bias_sub = self.create_subscription(
                WrenchStamped, force_bias_topic(self.axis), self._on_bias, latched_qos()
            )
        self._zero_position: float | None = None
        self._load_position = 0.0
        self._last_command = _NO_COMMAND
        self._reset_counters()
        self._backend_fault: str | None = None
        try:
            backend.open(loop, self.axis, self._on_reading)
        except RfseaError as err:
            self.get_logger().error(f"configure failed: {err}")
            if self._bias_sub is not None:
                self.destroy_subscription(self._bias_sub)
            self.destroy_publisher(self._diagnostics.publisher)
            self.estimation = None
            loop.destroy()
            return TransitionCallbackReturn.FAILURE
        self._backend = backend
        loop.every(min(self.guard.limits.watchdog_timeout_s / 2, 0.05), self._enforce)
        self._loop = loop
        loop.start()
        self._diag_timer = self.create_timer(period, self._publish_diagnostics, clock=self._steady)
        estimating = f", observer {estimator_settings_.observer}" if estimator_settings_ else ""
        source = values["backend"] if backend.description == "custom" else backend.description
        self.get_logger().info(f"axis {self.axis} configured (backend {source}{estimating})")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        """Start applying torque commands (zero torque until the first one arrives)."""
        try:
            if self._backend is not None:
                self._backend.enable()
        except RfseaError as err:
            self.get_logger().error(f"activate failed: {err}")
            return TransitionCallbackReturn.FAILURE
        with self._lock:
            self.guard.reset(now_s=self._steady_s())  # no command within the timeout: zero torque
            self._commands_since_activation = 0
            self._active = True
        self.get_logger().info(f"axis {self.axis} active: torque commands are applied")
        return super().on_activate(state)

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        """Stop applying torque commands and write zero current."""
        with self._lock:
            self._active = False
            self.guard.reset()
            self._write(_NO_COMMAND)
            if self._backend is not None:
                self._backend.disable()
        self.get_logger().info(f"axis {self.axis} inactive: zero torque")
        return super().on_deactivate(state)

    def on_cleanup(self, state: State) -> TransitionCallbackReturn:
        """Zero current, close the hardware, stop the data loop and drop what configure made."""
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: State) -> TransitionCallbackReturn:
        """Stop applying commands and tear down as :meth:`on_cleanup` does."""
        self._active = False
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: State) -> TransitionCallbackReturn:
        """Stop applying commands and tear down as :meth:`on_cleanup` does."""
        self._active = False
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        """Zero current and close the hardware before the node goes (also on Ctrl-C and SIGTERM)."""
        self._active = False
        self._teardown()
        super().destroy_node()

    def _teardown(self) -> None:
        if self._backend is None:
            return
        self._loop.stop()  # no reading or command is handled after this
        with self._lock:
            self._active = False
            backend, self._backend = self._backend, None
            backend.write_current(0.0)
        # outside the lock: a reading in progress on the bus library's thread can finish (it
        # sees no backend), so that closing, which waits on that thread, cannot deadlock
        backend.close()
        self.destroy_timer(self._diag_timer)
        if self._bias_sub is not None:
            self.destroy_subscription(self._bias_sub)
        self.destroy_publisher(self._diagnostics.publisher)
        self.estimation = None
        self._loop.destroy()

    # -- data path -----------------------------------------------------------
    def _on_torque_command(self, raw: bytes, info: dict[str, Any]) -> None:
        """A torque command, applied from when it was sent.

        One older than the watchdog timeout is dropped.
        """
        with self._lock:
            if not self._active:
                self._commands_while_inactive += 1
                return
            now = self._steady_s()
            age = command_age_s(info, time.time_ns())
            if age > self.guard.limits.watchdog_timeout_s:
                self._stale_commands += 1
                return
            try:
                torque = decode_float64(raw)
            except RfseaError:
                self._malformed_commands += 1
                return
            self._commands += 1
            self._commands_since_activation += 1
            self._saturations += self.guard.command(torque, now - age)

    def _on_bias(self, msg: Any) -> None:
        if self.estimation is not None:
            value = getattr(msg.wrench.force, self.axis)
            self.estimation.bias = value if value == value else 0.0

    def _on_reading(self, reading: EncoderReading) -> None:
        motor_angle, spring_deformation = self.geometry.to_si(
            reading.motor_counts, reading.spring_counts
        )
        load_position = spring_deformation + motor_angle / self.params.transmission_ratio
        if self._zero_position is None:
            self._zero_position = load_position
        self._load_position = load_position - self._zero_position
        self._readings += 1
        torque = self.params.torque_constant * reading.motor_current
        self._joint_pub.publish(
            reading.stamp_ns,
            [motor_angle, spring_deformation],
            [torque, self.params.spring_stiffness * spring_deformation],
        )
        estimation = self.estimation
        if estimation is not None:
            estimation.on_sample(
                JointSample(reading.stamp_ns, motor_angle, spring_deformation, torque)
            )
        self._enforce()

    def _enforce(self) -> None:
        """Write the guarded command (on each sample and every half watchdog timeout)."""
        with self._lock:
            if self._backend is None:
                return
            fault = self._backend.fault()
            if fault != self._backend_fault:
                self._backend_fault = fault
                if fault is not None:
                    self.get_logger().error(f"axis {self.axis}: {fault}: zero current")
            if not self._active or fault is not None:
                command = _NO_COMMAND
            else:
                command = self.guard.apply(self._steady_s(), self._load_position)
                self._log_transitions(command)
            self._write(command)

    def _log_transitions(self, command: GuardedCommand) -> None:
        last = self._last_command
        if command.watchdog_expired and not last.watchdog_expired:
            self._watchdog_trips += 1
            if self._commands_since_activation:
                self.get_logger().error(
                    f"axis {self.axis}: no torque command for "
                    f"{self.guard.limits.watchdog_timeout_s} s: torque set to zero"
                )
            else:
                self.get_logger().info(
                    f"axis {self.axis}: waiting for the first torque command (zero torque)"
                )
        elif last.watchdog_expired and not command.watchdog_expired:
            self.get_logger().info(f"axis {self.axis}: torque commands arriving")
        if command.travel_blocked and not last.travel_blocked:
            self.get_logger().warning(
                f"axis {self.axis}: load at {self._load_position:+.4f} m, past the "
                f"travel limit; torque pushing further out is refused"
            )

    def _write(self, command: GuardedCommand) -> None:
        self._last_command = command
        if self._backend is not None:
            self._backend.write_current(command.current)

    def _steady_s(self) -> float:
        return self._steady.now().nanoseconds * 1e-9

    # -- diagnostics -----------------------------------------------------------
    def _reset_counters(self) -> None:
        self._readings = self._commands = self._commands_while_inactive = 0
        self._saturations = self._watchdog_trips = self._stale_commands = (
            self._malformed_commands
        ) = 0
        self._commands_since_activation = 0
        self._diag_readings = 0
        self._diag_time = time.monotonic()

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        rate = (self._readings - self._diag_readings) / max(now - self._diag_time, 1e-9)
        self._diag_readings, self._diag_time = self._readings, now
        command = self._last_command
        if self._backend_fault is not None:
            level, message = ERROR, f"hardware fault: {self._backend_fault} (zero current)"
        elif self._active and command.watchdog_expired and self._commands_since_activation:
            level, message = ERROR, "torque commands stopped: watchdog holds zero torque"
        elif self._active and command.watchdog_expired:
            level, message = OK, "active, waiting for torque commands (zero torque)"
        elif command.travel_blocked:
            level, message = WARN, "load past its travel limit"
        elif command.saturated:
            level, message = WARN, "torque command saturated"
        elif rate == 0.0:
            level, message = WARN, "no encoder readings"
        else:
            level, message = OK, "active" if self._active else "inactive (zero torque)"
        status = diagnostic_status(
            f"rfsea actuator {self.axis}",
            f"rfsea_{self.axis}",
            level,
            message,
            {
                "state": "active" if self._active else "inactive",
                "reading_rate_hz": f"{rate:.1f}",
                "applied_torque_nm": f"{command.torque:.5f}",
                "current_a": f"{command.current:.4f}",
                "load_position_m": f"{self._load_position:.5f}",
                "saturations": self._saturations,
                "watchdog_trips": self._watchdog_trips,
                "commands": self._commands,
                "stale_commands_dropped": self._stale_commands,
                "malformed_commands": self._malformed_commands,
                "commands_ignored_inactive": self._commands_while_inactive,
            },
        )
        statuses = [status]
        if self.estimation is not None:
            level, message, values = self.estimation.status()
            statuses.append(
                diagnostic_status(
                    f"rfsea force_estimator {self.axis}",
                    f"rfsea_{self.axis}",
                    level,
                    message,
                    values,
                )
            )
        self._diagnostics.publish(statuses)


def command_age_s(info: dict[str, Any], now_ns: int) -> float:
    """How long ago a command was published, s (from its message info; 0 if unknown).

    The publisher's source timestamp counts, not the reception time: a
    flooded transport holds commands for seconds before they are received.
    A source clock ahead of ours (another machine) falls back on the
    reception time; command sources on other machines need clocks in sync
    within the watchdog timeout.
    """
    age = 0.0
    for key in ("source_timestamp", "received_timestamp"):
        stamp = info.get(key, 0)
        if stamp and now_ns >= stamp:
            age = max(age, (now_ns - stamp) * 1e-9)
            break
    return age


def main(argv: list[str] | None = None) -> int:
    """The ``actuator_driver`` executable: ``--help``, or the driver spun until stopped.

    Returns the exit status.
    """
    argv = list(sys.argv if argv is None else argv)
    if wants_help(argv):
        rows = help_rows(SETTINGS) + axis_help_rows(encoder=True, limits=True)
        print_help("actuator_driver", SUMMARY, rows)
        return 0
    axis = axis_from_arguments(argv)
    return spin_node(
        lambda: ActuatorDriver(axis=axis, node_name=f"actuator_driver_{axis or 'x'}"), argv
    )


def axis_from_arguments(argv: list[str]) -> str | None:
    """The ``axis:=...`` given with ``-p`` after ``--ros-args``, to name the node per axis."""
    for before, token in zip(argv, argv[1:]):
        if before in ("-p", "--param") and token.startswith("axis:="):
            value = token.split(":=", 1)[1].strip("'\"")
            return "y" if value.lower() in ("y", "true", "yes", "on") else value
    return None


if __name__ == "__main__":
    sys.exit(main())
