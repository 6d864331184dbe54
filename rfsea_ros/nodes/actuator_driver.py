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

With ``controller`` set to ``spring`` or ``estimate`` it runs the zero-force
controller in the same loop (no DDS hop between the encoders and the
torque), enabled and disabled by ``/stage/zero_force/enable``
(``start_enabled:=true`` from the start); while it is enabled the axis takes
no torque command from anyone else.

The safety layer (:mod:`rfsea_core.safety`) sees every sample first and can
veto any controller: a latched protective stop (torque off) on a force, a
speed, the travel limit, a torque saturated too long, sensors that are not
plausible (stamps, stalls, bursts, the two encoders disagreeing, the
estimator refusing the readings) or a drive fault.  ``/stage/<a>/safety``
says the state and the cause; ``/stage/<a>/reset_stop`` clears a stop once
the axis is safe.  One command source per axis: the first publisher whose
commands arrive holds the axis until it falls silent for the watchdog
timeout; others are refused and named in the diagnostics.  On activation and
after a reset the torque ramps in from zero over ``activation_ramp_s``.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from typing import Any, NamedTuple

from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import Node as LifecycleNode
from rclpy.lifecycle import State, TransitionCallbackReturn

from rfsea_core.command_guard import CommandGuard, GuardedCommand
from rfsea_core.control import CONTROLLER_MODES, ZeroForceController
from rfsea_core.encoders import EncoderGeometry
from rfsea_core.errors import ParameterError, RfseaError
from rfsea_core.params import ActuatorParams
from rfsea_core.safety import SAFETY_DOCS, SafetyLimits, SafetyMonitor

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
from ..ros.lifecycle import guard_lifecycle_services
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
from ..ros.safety_status import ACTIVE, INACTIVE, STOPPED, safety_qos, safety_status, safety_topic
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
    Setting(
        "controller",
        "none",
        "run this zero-force controller in the sampling loop (none: take torque commands)",
        choices=("none", *CONTROLLER_MODES),
    ),
    Setting("start_enabled", False, "the in-driver controller is enabled from the start"),
    Setting("activation_ramp_s", 0.2, "on activation and after a reset, torque ramps in over, s"),
    *(
        Setting(f"safety.{name}", default, SAFETY_DOCS[name])
        for name, default in SafetyLimits().as_dict().items()
    ),
    *CANOPEN_SETTINGS,
)

#: How often the driver checks for stalled samples and writes its command without a sample, s.
TICK_S = 0.01

#: How often the driver looks in the graph for the publishers of its torque command topic, s.
SOURCES_CHECK_S = 0.1

#: A command from another stream looks the publishers up at most this often, s.
SOURCES_REFRESH_S = 0.02

#: A command whose publication sequence number is this far past the owner's is another source.
LEASE_SEQUENCE_WINDOW = 200

_NO_COMMAND = GuardedCommand(0.0, 0.0, False, False, False)


class _Configuration(NamedTuple):
    """What configuring needs, validated from the parameters."""

    params: ActuatorParams
    geometry: EncoderGeometry
    guard: CommandGuard
    diagnostics_period_s: float
    estimation: EstimatorSettings | None
    safety: SafetyLimits
    controller: ZeroForceController | None
    activation_ramp_s: float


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
        guard_lifecycle_services(self)  # an invalid transition is refused, never raised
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
        limits = {name: values[f"safety.{name}"] for name in SafetyLimits().as_dict()}
        try:
            safety = SafetyLimits(**limits)
        except TypeError as err:  # cannot happen: the names come from the dataclass
            raise ParameterError(f"safety parameters: {err}") from None
        travel = drive_limits(values, self.axis).travel_limit
        if safety.soft_limit_margin_m >= travel:
            raise ParameterError(
                f"parameter 'safety.soft_limit_margin_m' ({safety.soft_limit_margin_m:g} m) must "
                f"be smaller than {self.axis}.limits.travel_limit ({travel:g} m)"
            )
        controller = None
        if values["controller"] != "none":
            from .zero_force_controller import checked_controller

            dt = number(values["sample_interval_s"], "sample_interval_s", positive=True)
            controller = checked_controller(values["controller"], values, self.axis, dt, {})
        return _Configuration(
            params,
            encoder_geometry(values, self.axis),
            CommandGuard(drive_limits(values, self.axis), params.torque_constant),
            number(values["diagnostics_period_s"], "diagnostics_period_s", positive=True),
            None if observer == "none" else estimator_settings(values, params),
            safety,
            controller,
            number(values["activation_ramp_s"], "activation_ramp_s", minimum=0.0),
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
        self.monitor = SafetyMonitor(
            config.params,
            config.safety,
            self.guard.limits.travel_limit,
            self.guard.max_torque,
        )
        self.controller = config.controller
        self._ramp_s = config.activation_ramp_s
        self._controller_enabled = bool(values["start_enabled"]) and self.controller is not None
        if not self.geometry.matches(self.params):
            self.get_logger().warning(
                f"encoder geometry gives {self.geometry.motor_angle_per_count:.6g} rad and "
                f"{self.geometry.spring_deformation_per_count:.6g} m per count, "
                f"but the observers assume {self.params.motor_angle_quantum:.6g} rad and "
                f"{self.params.spring_deformation_quantum:.6g} m"
            )
        from diagnostic_msgs.msg import DiagnosticStatus
        from geometry_msgs.msg import WrenchStamped
        from std_msgs.msg import Float64
        from std_srvs.srv import SetBool, Trigger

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
        self._reported_torque = 0.0
        self._ramp_start_s: float | None = None
        self._lease_sequence: int | None = None
        self._lease_s = 0.0
        self._safety_state = ""
        self._reset_counters()
        self._safety_pub = self.create_publisher(
            DiagnosticStatus, safety_topic(self.axis), safety_qos()
        )
        self._driver_services = [
            self.create_service(Trigger, f"/stage/{self.axis}/reset_stop", self._on_reset_stop)
        ]
        if self.controller is not None:
            self._driver_services.append(
                self.create_service(SetBool, "/stage/zero_force/enable", self._on_enable)
            )
        clock = getattr(backend, "clock_s", None)
        self._backend_clock = clock if callable(clock) else None
        try:
            backend.open(loop, self.axis, self._on_reading)
        except RfseaError as err:
            self.get_logger().error(f"configure failed: {err}")
            if self._bias_sub is not None:
                self.destroy_subscription(self._bias_sub)
            for service in self._driver_services:
                self.destroy_service(service)
            self.destroy_publisher(self._safety_pub)
            self.destroy_publisher(self._diagnostics.publisher)
            self.estimation = None
            loop.destroy()
            return TransitionCallbackReturn.FAILURE
        self._backend = backend
        loop.every(TICK_S, self._on_tick)
        self._loop = loop
        loop.start()
        self._diag_timer = self.create_timer(period, self._publish_diagnostics, clock=self._steady)
        self._command_sources: list[str] = []
        self._last_foreign_s = self._sources_refreshed_s = -math.inf
        self._conflict = self._conflict_logged = False
        self._sources_timer = self.create_timer(
            SOURCES_CHECK_S, self._check_command_sources, clock=self._steady
        )
        estimating = f", observer {estimator_settings_.observer}" if estimator_settings_ else ""
        if self.controller is not None:
            state = "enabled" if self._controller_enabled else "disabled"
            estimating += f", {self.controller.mode} zero-force controller {state}"
        source = values["backend"] if backend.description == "custom" else backend.description
        self.get_logger().info(f"axis {self.axis} configured (backend {source}{estimating})")
        self._publish_safety()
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
            now = self._steady_s()
            self.guard.reset(now_s=now)  # no command within the timeout: zero torque
            self.monitor.arm(self._monitor_now())
            self._commands_since_activation = 0
            self._ramp_start_s = now
            self._lease_sequence = None
            if self.controller is not None:
                self.controller.engage()
            self._active = True
        self._publish_safety()
        self.get_logger().info(f"axis {self.axis} active: torque commands are applied")
        return super().on_activate(state)

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        """Stop applying torque commands and write zero current."""
        with self._lock:
            self._active = False
            self.guard.reset()
            self.monitor.disarm()
            self._write(_NO_COMMAND)
            if self.controller is not None:
                self.controller.engage()
            if self._backend is not None:
                self._backend.disable()
        self._publish_safety()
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
        self.destroy_timer(self._sources_timer)
        for service in self._driver_services:
            self.destroy_service(service)
        self.destroy_publisher(self._safety_pub)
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
            if self._controller_enabled:
                self._refused_commands += 1  # the in-driver controller owns the axis
                return
            continues = self._lease_allows(info.get("publication_sequence_number"), now)
            if not continues:
                self._last_foreign_s = now
                if now - self._sources_refreshed_s > SOURCES_REFRESH_S:
                    self._sources_refreshed_s = now  # who else publishes: ask the graph now
                    self._command_sources = self._command_publishers()
            two = self._two_sources(now)
            if two and not self._conflict:
                self.guard.reset(now_s=now)  # zero torque now, not at the watchdog
            self._conflict = two
            if not continues or two:
                # another stream, or two at once (they cannot be told apart): neither applied
                self._refused_commands += 1
                return
            self._commands += 1
            self._commands_since_activation += 1
            self._saturations += self.guard.command(torque, now - age)

    def _lease_allows(self, sequence: int | None, now_s: float) -> bool:
        """Whether a command continues the stream of the source that holds the axis.

        Messages carry no publisher identity here, but each publisher numbers
        its messages: the holder's numbers increase by one (more across lost
        messages); another source's stream does not continue them.  A holder
        silent for the watchdog timeout lets the axis go.
        """
        if sequence is None:
            return True  # the middleware does not number messages: no lease
        held = self._lease_sequence
        silent = now_s - self._lease_s > self.guard.limits.watchdog_timeout_s
        if held is None or silent or held < sequence <= held + LEASE_SEQUENCE_WINDOW:
            if held is None or silent:
                self._lease_holders += 1
            self._lease_sequence = sequence
            self._lease_s = now_s
            return True
        return False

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
        # a simulation stepped in this process: no sample is late however slow the machine
        arrival = self._monitor_now()
        with self._lock:
            applied = self._reported_torque  # what the drive applied since the last sample
            verdict = self.monitor.on_sample(
                reading.stamp_ns,
                arrival,
                motor_angle,
                spring_deformation,
                applied,
                self._load_position,
            )
        if not verdict.accepted:
            self._refused_samples += 1
            self._enforce()
            return
        self._reported_torque = torque
        self._joint_pub.publish(
            reading.stamp_ns,
            [motor_angle, spring_deformation],
            [torque, self.params.spring_stiffness * spring_deformation],
        )
        estimation = self.estimation
        if estimation is not None:
            estimate = estimation.on_sample(
                JointSample(reading.stamp_ns, motor_angle, spring_deformation, torque)
            )
            with self._lock:
                self.monitor.on_estimator_verdict(estimate is None)
                if estimate is not None:
                    self.monitor.on_external_force(estimate)
        controller = self.controller
        if controller is not None:
            with self._lock:
                commanding = self._controller_enabled and self._active
                commanding = commanding and not self.monitor.stopped
                command = controller.update(
                    motor_angle,
                    spring_deformation,
                    stamp_ns=reading.stamp_ns,
                    tau_applied=applied,
                )
                if commanding:
                    self._saturations += self.guard.command(command, self._steady_s())
                    self._commands += 1
                    self._commands_since_activation += 1
        self._enforce()

    def _on_tick(self) -> None:
        """The stall check and a drive fault, then the command (also without samples)."""
        with self._lock:
            if self._backend is None:
                return
            fault = self._backend_fault()
            if fault and self._active:
                self.monitor.trip(f"drive fault: {fault}")
            if self._active:
                self.monitor.on_tick(self._monitor_now())
        self._enforce()

    def _backend_fault(self) -> str | None:
        check = getattr(self._backend, "fault", None)
        return check() if callable(check) else None

    def _enforce(self) -> None:
        """Write the guarded command (on each sample and every tick); zero when stopped."""
        with self._lock:
            if self._backend is None:
                return
            now = self._steady_s()
            if not self._active:
                command = _NO_COMMAND
            else:
                command = self.guard.apply(now, self._load_position)
                self._log_transitions(command)
                if self.monitor.stopped or not self.monitor.sensing:
                    command = command._replace(torque=0.0, current=0.0)
                elif self._ramp_start_s is not None and self._ramp_s > 0.0:
                    share = (now - self._ramp_start_s) / self._ramp_s
                    if share >= 1.0:
                        self._ramp_start_s = None
                    else:
                        share = max(0.0, share)
                        command = command._replace(
                            torque=share * command.torque, current=share * command.current
                        )
            self._write(command)
            state = self._current_safety_state()
            changed = state != self._safety_state
            self._safety_state = state
        if changed:
            if state == STOPPED:
                self.get_logger().error(
                    f"axis {self.axis}: PROTECTIVE STOP, torque off: {self.monitor.cause}; "
                    f"/stage/{self.axis}/reset_stop clears it once the axis is safe"
                )
            self._publish_safety()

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

    def _monitor_now(self) -> float:
        """The safety monitor's clock: steady s, or the backend's (an in-process plant's time)."""
        clock = self._backend_clock
        return clock() if clock is not None else time.monotonic()

    def _steady_s(self) -> float:
        """The steady clock, s (the data loop's thread never touches the executor's clocks)."""
        return time.monotonic()

    # -- safety: services and state ------------------------------------------------
    def _on_reset_stop(self, request: Any, response: Any) -> Any:
        """``/stage/<a>/reset_stop``: clear a latched stop (and a drive fault) once it is safe."""
        with self._lock:
            if not self._active:
                response.success = False
                response.message = f"axis {self.axis} is not active: nothing to reset"
                return response
            was = self.monitor.cause
            reset_fault = getattr(self._backend, "reset_fault", None)
            if self._backend_fault() and callable(reset_fault) and not reset_fault():
                response.success = False
                response.message = f"axis {self.axis}: the drive's fault is not cleared yet"
                return response
            done, message = self.monitor.reset(self._monitor_now())
            if done and was:
                self._ramp_start_s = self._steady_s()  # from zero again
                self.guard.reset(now_s=self._steady_s())
                self._lease_sequence = None
                if self.controller is not None:
                    self.controller.engage()
        response.success = done
        response.message = f"axis {self.axis}: {message}"
        (self.get_logger().warning if done else self.get_logger().error)(response.message)
        self._publish_safety()
        return response

    def _on_enable(self, request: Any, response: Any) -> Any:
        """``/stage/zero_force/enable``: the in-driver controller on or off (bumpless)."""
        with self._lock:
            enable = bool(request.data)
            if enable and not self._controller_enabled and self.controller is not None:
                self.controller.engage()
                self.guard.reset(now_s=self._steady_s())
            self._controller_enabled = enable
        mode = self.controller.mode if self.controller is not None else "none"
        response.success = True
        response.message = (
            f"axis {self.axis}: {mode} zero-force control {'enabled' if enable else 'disabled'}"
        )
        self.get_logger().info(response.message)
        return response

    def _current_safety_state(self) -> str:
        if self.monitor.stopped:
            return STOPPED
        return ACTIVE if self._active else INACTIVE

    def _publish_safety(self) -> None:
        """``/stage/<a>/safety``: the state now (on every change and with the diagnostics)."""
        state = self._current_safety_state()
        if state == STOPPED:
            level, cause = ERROR, self.monitor.cause
        elif state == INACTIVE:
            level, cause = WARN, "the driver is not active (zero torque)"
        else:
            level, cause = OK, ""
        self._safety_pub.publish(
            safety_status(
                self.axis,
                state,
                cause,
                level,
                {
                    "stops": self.monitor.stops,
                    "command_owner": self._command_owner(),
                    "encoder_residual_n": f"{self.monitor.encoder_residual:.2f}",
                    "load_speed_mps": f"{self.monitor.load_speed:.4f}",
                    "saturated_s": f"{self.monitor.saturated_s:.3f}",
                    "learnt_torque_error": f"{self.monitor.torque_error[0]:+.3f}",
                    "learnt_motor_friction_nm": f"{self.monitor.torque_error[1]:+.5f}",
                },
            )
        )

    def _two_sources(self, now_s: float) -> bool:
        """Two publishers in the graph, and commands outside the holder's stream lately.

        Messages carry no publisher identity here, so when two sources
        publish, their streams cannot be told apart for sure (a faster one
        catches up with the holder's sequence numbers): the axis takes
        neither until one has been silent for the watchdog timeout, and the
        diagnostics name both.  A second publisher that stays silent (a
        disabled zero_force_controller) is no conflict.
        """
        recent = now_s - self._last_foreign_s < self.guard.limits.watchdog_timeout_s
        return recent and len(self._command_sources) > 1

    def _check_command_sources(self) -> None:
        """The publishers of the torque command topic, from the graph; log a conflict's changes."""
        sources = self._command_publishers()
        with self._lock:
            self._command_sources = sources
            conflict = self._active and self._two_sources(self._steady_s())
            was, self._conflict_logged = self._conflict_logged, conflict
        if conflict and not was:
            self.get_logger().error(
                f"axis {self.axis}: two torque command sources at once ({', '.join(sources)}): "
                "neither is applied (zero torque) until one stops"
            )
        elif was and not conflict:
            self.get_logger().warning(f"axis {self.axis}: one torque command source again")

    def _controller_values(self) -> dict[str, str]:
        """The in-driver controller's passivity observer and controller, for the diagnostics."""
        if self.controller is None:
            return {}
        status = self.controller.status
        return {
            "passivity_energy_j": f"{status.passivity_energy:.4f}",
            "passivity_dissipated_j": f"{status.passivity_dissipated:.4f}",
            "passivity_damping_nsm": f"{status.passivity_damping:.1f}",
            "controller_saturated": str(status.saturated),
        }

    def _command_owner(self) -> str:
        if self.controller is not None and self._controller_enabled:
            return f"{self.controller.mode} controller in this driver"
        if self._lease_sequence is None:
            return "none"
        publishers = self._command_sources  # the graph as the sources timer last saw it
        if not publishers:
            return "a publisher not yet seen in the graph"
        return publishers[0] if len(publishers) == 1 else "a publisher of " + ", ".join(publishers)

    def _command_publishers(self) -> list[str]:
        try:
            infos = self.get_publishers_info_by_topic(
                self.resolve_topic_name(torque_command_topic(self.axis))
            )
        except Exception:  # noqa: BLE001 - the graph is being torn down
            return []
        return sorted(f"{info.node_namespace.rstrip('/')}/{info.node_name}" for info in infos)

    # -- diagnostics -----------------------------------------------------------
    def _reset_counters(self) -> None:
        self._readings = self._commands = self._commands_while_inactive = 0
        self._saturations = self._watchdog_trips = self._stale_commands = (
            self._malformed_commands
        ) = 0
        self._commands_since_activation = 0
        self._refused_commands = self._refused_samples = self._lease_holders = 0
        self._refused_seen = 0
        self._diag_readings = 0
        self._diag_time = time.monotonic()

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        rate = (self._readings - self._diag_readings) / max(now - self._diag_time, 1e-9)
        self._diag_readings, self._diag_time = self._readings, now
        command = self._last_command
        publishers = self._command_sources
        refused_now = self._refused_commands - self._refused_seen
        self._refused_seen = self._refused_commands
        if self.monitor.stopped:
            level, message = ERROR, f"protective stop: {self.monitor.cause}"
        elif self._active and not self._controller_enabled and self._two_sources(self._steady_s()):
            level, message = (
                ERROR,
                (
                    f"two torque command sources ({', '.join(self._command_sources)}): "
                    "neither is applied (zero torque) until one stops"
                ),
            )
        elif refused_now and self._active:
            level, message = (
                WARN,
                (
                    f"commands from a second source refused ({refused_now}); the axis is held by "
                    f"{self._command_owner()}; publishers: {', '.join(publishers) or 'none'}"
                ),
            )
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
                "commands_refused_other_source": self._refused_commands,
                "command_owner": self._command_owner(),
                "command_publishers": ", ".join(publishers) or "none",
                "samples_refused": self._refused_samples,
                "safety_state": self._current_safety_state(),
                "safety_cause": self.monitor.cause,
                "protective_stops": self.monitor.stops,
                "encoder_residual_n": f"{self.monitor.encoder_residual:.2f}",
                "controller": self.controller.mode if self.controller else "none",
                "controller_enabled": self._controller_enabled,
                **self._controller_values(),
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
        self._publish_safety()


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
