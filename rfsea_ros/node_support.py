"""What every rfsea_ros node shares: message classes, QoS, parameters, diagnostics, main().

Parameters follow one pattern: declared up front with a descriptor (text and
unit); run-time changes go through :class:`ValidatedParameters`, which builds
the core objects from the candidate values first and refuses the change with
the core's reason if that fails, so a node never runs on invalid settings.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from types import SimpleNamespace
from typing import Any, Callable, Iterable, Mapping, Sequence

from rfsea_core.errors import ParameterError, RfseaError
from rfsea_core.hardware import DriveLimits, EncoderGeometry
from rfsea_core.params import PARAMETER_DOCS, ActuatorParams, params_from_mapping

#: Descriptions of the encoder-geometry and drive-limit parameters.
ENCODER_DOCS = {
    "motor_counts_per_rev": "motor encoder counts per motor revolution",
    "spring_counts_per_rev": "spring encoder counts per encoder revolution",
    "spring_gear_ratio": "spur gear ratio between spring pulley and spring encoder",
    "spring_pulley_radius": "pitch radius of the spring timing pulley, m",
}
LIMIT_DOCS = {
    "torque_limit": "largest motor torque magnitude applied, N m",
    "current_limit": "largest motor current magnitude commanded, A",
    "watchdog_timeout_s": "no torque command for this long (steady clock) -> zero torque, s",
    "travel_limit": "largest load travel from the start position, m",
}


def message_types() -> SimpleNamespace:
    """The rclpy message classes the conversions build (same field names as rosbags')."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import Vector3, Wrench, WrenchStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header
    return SimpleNamespace(Time=Time, Header=Header, Vector3=Vector3, Wrench=Wrench,
                           WrenchStamped=WrenchStamped, JointState=JointState)


def sensor_qos(depth: int = 1000) -> Any:
    """Reliable, keep-last QoS deep enough for a second of 1 kHz data (rides out executor hiccups)."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)


def data_publisher(node: Any, msg_type: Any, topic: str, qos: Any) -> Any:
    """A publisher without QoS-event handlers.

    rclpy adds a default event handler to every publisher and subscription,
    and each one is a waitable the executor re-adds to its wait set on every
    cycle; on a node with a dozen topics at 1 kHz that overhead alone decides
    whether it keeps up.
    """
    from rclpy.event_handler import PublisherEventCallbacks
    return node.create_publisher(msg_type, topic, qos,
                                 event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))


def data_subscription(node: Any, msg_type: Any, topic: str, callback: Any, qos: Any, *, raw: bool = False) -> Any:
    """A subscription without QoS-event handlers (see :func:`data_publisher`); ``raw``: callback gets CDR bytes."""
    from rclpy.event_handler import SubscriptionEventCallbacks
    return node.create_subscription(msg_type, topic, callback, qos, raw=raw,
                                    event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))


def command_qos() -> Any:
    """Reliable, keep-last 1: a command superseded before it was taken is dropped, never applied late.

    (A deep queue of commands would be applied one by one after their source
    died, each refreshing the watchdog: seconds of stale torque.)
    """
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)


def command_qos() -> Any:
    """Reliable, keep-last 1: a command superseded before it was taken is dropped, never applied late.

    (A deep queue of commands would be applied one by one after their source
    died, each refreshing the watchdog: seconds of stale torque.)
    """
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)


#: The rclpy release whose internal ``Subscription.handle.take_message`` :func:`drain` was checked
#: against (Jazzy); ``test/ros/test_drain.py`` fails loudly if the internal changes.
DRAIN_CHECKED_WITH_RCLPY = "7.1"


def drain(handlers: Sequence[tuple[Callable[[Any], None], Any]], limit: int = 1000) -> int:
    """Take whatever is queued on these raw subscriptions, in turn, and hand it to its handler.

    An rclpy executor takes one message per subscription per wait cycle, and
    a cycle (rebuilding the wait set) costs more than an estimate; taking the
    queued messages here lets a backlog clear at the speed of the estimator,
    not of the executor, with the axes in turn so that neither waits behind
    the other.  This is the one use of rclpy's internal
    ``subscription.handle.take_message`` (checked with rclpy
    :data:`DRAIN_CHECKED_WITH_RCLPY`).  Returns how many messages it took.
    """
    taken_total = 0
    for _ in range(limit):
        took = False
        for handler, subscription in handlers:
            with subscription.handle:
                taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
            if taken is not None:
                took = True
                taken_total += 1
                handler(taken[0])
        if not took:
            break
    return taken_total


def latched_qos() -> Any:
    """Transient-local depth 1: late subscribers get the last value (biases, settings)."""
    from rclpy.qos import DurabilityPolicy, QoSProfile
    return QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _descriptor(text: str, *, read_only: bool = False, dynamic_typing: bool = False) -> Any:
    from rcl_interfaces.msg import ParameterDescriptor
    return ParameterDescriptor(description=text, read_only=read_only, dynamic_typing=dynamic_typing)


def declare(node: Any, name: str, default: Any, text: str, *, read_only: bool = False,
            dynamic_typing: bool = False) -> None:
    """Declare a parameter with its description.

    Numbers are declared with dynamic typing, so that ``-p rate_hz:=1000``
    (an integer to YAML) is accepted for a double; the node's own validation
    then checks the value (:func:`number`).
    """
    dynamic = dynamic_typing or isinstance(default, float)
    node.declare_parameter(name, default, _descriptor(text, read_only=read_only, dynamic_typing=dynamic))


def number(value: Any, name: str, *, minimum: float | None = None, positive: bool = False) -> float:
    """A finite float from a parameter value, or ParameterError naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(f"parameter '{name}' must be a finite number, got {value!r}")
    if positive and not value > 0:
        raise ParameterError(f"parameter '{name}' must be > 0, got {value!r}")
    if minimum is not None and value < minimum:
        raise ParameterError(f"parameter '{name}' must be >= {minimum:g}, got {value!r}")
    return float(value)


def axis_list(value: Any, parameter: str = "axes") -> list[str]:
    """A list of distinct axes from a parameter value (see :func:`axis_name` for YAML's ``y``)."""
    if not isinstance(value, (list, tuple)) or not value:
        raise ParameterError(f"parameter '{parameter}' must list x and/or y, got {value!r}")
    axes = [axis_name(v, parameter) for v in value]
    if len(set(axes)) != len(axes):
        raise ParameterError(f"parameter '{parameter}' lists an axis twice: {axes}")
    return axes


def axis_name(value: Any, parameter: str = "axis") -> str:
    """``x`` or ``y`` from a parameter value.

    YAML 1.1, which rcl and launch use to type ``-p axis:=y`` and parameter
    files, reads a bare ``y`` as the boolean true; that is taken as ``y``.
    """
    if value is True:
        return "y"
    if isinstance(value, str) and value.strip().lower() in ("x", "y"):
        return value.strip().lower()
    raise ParameterError(f"parameter '{parameter}' must be 'x' or 'y', got {value!r}")


def declare_axis_parameters(node: Any, axis: str, *, encoder: bool = False, limits: bool = False,
                            read_only: bool = True) -> None:
    """Declare ``<axis>.<name>`` for every actuator parameter (and optional sub-blocks).

    Read-only unless the node applies changes at run time (the estimator does).
    """
    defaults = ActuatorParams()
    for name, text in PARAMETER_DOCS.items():
        declare(node, f"{axis}.{name}", getattr(defaults, name), f"axis {axis}: {text}", read_only=read_only)
    if encoder:
        geometry = EncoderGeometry()
        for name, text in ENCODER_DOCS.items():
            declare(node, f"{axis}.encoder.{name}", getattr(geometry, name), f"axis {axis}: {text}",
                    read_only=True)
    if limits:
        drive = DriveLimits()
        for name, text in LIMIT_DOCS.items():
            declare(node, f"{axis}.limits.{name}", getattr(drive, name), f"axis {axis}: {text}",
                    read_only=True)


def current_values(node: Any) -> dict[str, Any]:
    """Every declared parameter's value by name."""
    return {name: param.value for name, param in node.get_parameters_by_prefix("").items()}


def axis_params(values: Mapping[str, Any], axis: str) -> ActuatorParams:
    """ActuatorParams of one axis from flat parameter values (``x.load_mass`` ...)."""
    prefix = f"{axis}."
    block = {k[len(prefix):]: v for k, v in values.items()
             if k.startswith(prefix) and k[len(prefix):] in PARAMETER_DOCS}
    return params_from_mapping(block, where=f"axis '{axis}'")


def _block(values: Mapping[str, Any], prefix: str, cls: type) -> Any:
    fields = {f.name for f in dataclasses.fields(cls)}
    return cls(**{k[len(prefix):]: v for k, v in values.items()
                  if k.startswith(prefix) and k[len(prefix):] in fields})


def encoder_geometry(values: Mapping[str, Any], axis: str) -> EncoderGeometry:
    return _block(values, f"{axis}.encoder.", EncoderGeometry)


def drive_limits(values: Mapping[str, Any], axis: str) -> DriveLimits:
    return _block(values, f"{axis}.limits.", DriveLimits)


class ValidatedParameters:
    """Mixin: run-time parameter changes are validated by building the node's settings.

    A node defines ``build_settings(values) -> settings`` (raising
    :class:`RfseaError` on bad values) and ``apply_settings(settings)``.  A
    change that does not build is refused with the reason.
    """

    def enable_parameter_validation(self) -> None:
        self._pending_settings = None
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

    def _validate_parameters(self, parameters: Sequence[Any]) -> Any:
        from rcl_interfaces.msg import SetParametersResult
        values = current_values(self)
        values.update({p.name: p.value for p in parameters})
        try:
            self._pending_settings = self.build_settings(values)
        except RfseaError as err:
            self._pending_settings = None
            return SetParametersResult(successful=False, reason=str(err))
        except (TypeError, ValueError) as err:
            self._pending_settings = None
            return SetParametersResult(successful=False, reason=f"invalid value: {err}")
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: Sequence[Any]) -> None:
        if self._pending_settings is not None:
            settings, self._pending_settings = self._pending_settings, None
            self.apply_settings(settings)


def diagnostic_status(name: str, hardware_id: str, level: int, message: str,
                      values: Mapping[str, Any]) -> Any:
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    return DiagnosticStatus(level=bytes([level]), name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])


OK, WARN, ERROR, STALE = 0, 1, 2, 3


class DiagnosticsPublisher:
    """Publishes DiagnosticStatus lists on ``/diagnostics``, stamped with the node's clock."""

    def __init__(self, node: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        self._node = node
        self._array = DiagnosticArray
        self.publisher = data_publisher(node, DiagnosticArray, "/diagnostics", 10)

    def publish(self, statuses: list[Any]) -> None:
        array = self._array(status=statuses)
        array.header.stamp = self._node.get_clock().now().to_msg()
        self.publisher.publish(array)


def wants_help(argv: Sequence[str]) -> bool:
    """``--help``/``-h`` given before any ``--ros-args``."""
    before_ros = list(argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:])
    return "--help" in before_ros or "-h" in before_ros


def print_help(executable: str, summary: str, parameters: Iterable[tuple[str, str]]) -> None:
    print(f"usage: ros2 run rfsea_ros {executable} [--ros-args -p NAME:=VALUE | --params-file FILE]\n")
    print(summary.strip() + "\n")
    print("parameters:")
    for name, text in parameters:
        print(f"  {name:<34} {text}")


def user_errors() -> tuple[type, ...]:
    """Exceptions that mean a user's mistake (a bad parameter), to report in one line."""
    from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                                  ParameterException, ParameterUninitializedException)
    return (RfseaError, InvalidParameterTypeException, InvalidParameterValueException,
            ParameterUninitializedException, ParameterException)


class StopSignals:
    """SIGINT and SIGTERM set :attr:`requested` instead of raising, while in the ``with`` block.

    A ``KeyboardInterrupt`` raised from a signal handler can land inside some
    object's ``__del__`` (an rclpy Future's, say), where Python prints
    "Exception ignored" and drops it: the process then outlives the signal.
    A flag that the spin loop polls cannot be lost.
    """

    def __init__(self) -> None:
        self.requested: str | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> "StopSignals":
        import signal
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._request)
        return self

    def _request(self, signum: int, frame: Any) -> None:
        import signal
        self.requested = signal.Signals(signum).name

    def __exit__(self, *exc: object) -> None:
        import signal
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def spin_node(make_node: Callable[[], Any], argv: Sequence[str] | None = None, *,
              until: Callable[[Any], bool] | None = None) -> int:
    """rclpy.init, build the node, spin until Ctrl-C, SIGTERM or ``until(node)``; clean up; exit status.

    Ctrl-C and SIGTERM are handled here (:class:`StopSignals`), not by rclpy,
    so that the context is still valid while the node is destroyed: a
    driver's last act is to command zero current, which needs a working
    publisher.  A node's data loop (:mod:`rfsea_ros.dataloop`) runs on its own
    thread and is stopped by the node's ``destroy_node``.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    with StopSignals() as stop:
        rclpy.init(args=list(sys.argv if argv is None else argv), signal_handler_options=SignalHandlerOptions.NO)
        node = None
        executor = SingleThreadedExecutor()
        try:
            node = make_node()
            executor.add_node(node)
            while rclpy.ok() and not stop.requested and not (until is not None and until(node)):
                executor.spin_once(timeout_sec=0.05)   # returns often enough for a stop to be seen
            if until is not None and not stop.requested:
                time.sleep(0.2)                         # let the last messages leave
        except KeyboardInterrupt:
            pass
        except user_errors() as err:
            print(f"error: {err}", file=sys.stderr)
            return 1
        finally:
            executor.shutdown(timeout_sec=2.0)
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
    return 0


class WrenchPublisher:
    """Publishes WrenchStamped in frame ``stage``, serialized directly (:mod:`rfsea_ros.cdr`)."""

    def __init__(self, node: Any, topic: str, qos: Any) -> None:
        from geometry_msgs.msg import WrenchStamped
        from .cdr import WrenchStampedEncoder
        self.publisher = data_publisher(node, WrenchStamped, topic, qos)
        self._encode = WrenchStampedEncoder().encode

    def publish(self, stamp_ns: int, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> None:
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
    """Publishes JointState with fixed joint names (two positions, two efforts), serialized directly."""

    def __init__(self, node: Any, topic: str, names: list[str], qos: Any, frame_id: str = "") -> None:
        from sensor_msgs.msg import JointState
        from .cdr import JointStateEncoder
        self.publisher = data_publisher(node, JointState, topic, qos)
        self._encode = JointStateEncoder(names, frame_id).encode

    def publish(self, stamp_ns: int, position: tuple[float, float], effort: tuple[float, float]) -> None:
        self.publisher.publish(self._encode(stamp_ns, position, effort))
