"""The topic contract of rfsea_ros, in one place: names, joints, frame, QoS.

Everything a node, a bag tool or a user's script needs to find the stage's
data (``../shared/CONTRACT.md`` is the prose of it).  Plain data: nothing
here imports rclpy, so the bag tools use it too; the nodes turn the QoS
specifications into rclpy profiles (:func:`rfsea_ros.ros.transport.qos`).
"""

from __future__ import annotations

from typing import Literal, Mapping, NamedTuple

from rfsea_core.errors import ParameterError
from rfsea_core.params import AXES as AXIS_NAMES

#: The stage's axes (defined in the core: its parameters are per axis).
AXES = AXIS_NAMES

#: Every topic lives under this namespace.
NAMESPACE = "/stage"

#: ``header.frame_id`` of every message the package publishes.
FRAME_ID = "stage"

NS_PER_S = 1_000_000_000


def joint_states_topic(axis: str) -> str:
    """sensor_msgs/JointState: ``[a_motor, a_spring]``; the stamp is the sample time.

    Position [theta_m rad, x_s m], effort [tau_m N m applied from this stamp on, Ks x_s N].
    """
    return f"{NAMESPACE}/{axis}/joint_states"


def torque_command_topic(axis: str) -> str:
    """std_msgs/Float64: motor torque command, N m."""
    return f"{NAMESPACE}/{axis}/torque_command"


def external_force_topic(axis: str | None = None) -> str:
    """geometry_msgs/WrenchStamped: the estimate of one axis (in its component), or of both.

    Both with ``axis=None``: ``/stage/external_force``.
    """
    return f"{NAMESPACE}/external_force" if axis is None else f"{NAMESPACE}/{axis}/external_force"


def spring_force_topic(axis: str) -> str:
    """geometry_msgs/WrenchStamped: Ks x_s, for comparison."""
    return f"{NAMESPACE}/{axis}/spring_force"


def smoothed_force_topic(axis: str) -> str:
    """geometry_msgs/WrenchStamped: fixed-lag smoothed estimate.

    Stamped with the sample it estimates.
    """
    return f"{NAMESPACE}/{axis}/external_force_smoothed"


def load_cell_topic(axis: str) -> str:
    """geometry_msgs/WrenchStamped: the reference force sensor on the load."""
    return f"{NAMESPACE}/{axis}/load_cell"


#: geometry_msgs/WrenchStamped: the external (human) force applied to the simulated stage.
APPLIED_FORCE_TOPIC = f"{NAMESPACE}/applied_force"


class Topics:
    """The stage's topic names where a lab's differ: another namespace, or topics named one by one.

    ``Topics()`` is the contract.  ``Topics(namespace="/robot/stage")`` moves
    every topic; ``joint_states={"x": "/robot/rfsea_x/joint_states"}`` (and
    ``load_cell``) name an axis's input topics one by one.  The methods have
    the names and arguments of this module's functions.
    """

    def __init__(
        self,
        namespace: str = NAMESPACE,
        *,
        joint_states: Mapping[str, str] | None = None,
        load_cell: Mapping[str, str] | None = None,
    ) -> None:
        for name, value in (
            ("namespace", namespace),
            *(
                (f"{axis} topic", topic)
                for axis, topic in {**(joint_states or {}), **(load_cell or {})}.items()
            ),
        ):
            if not (
                isinstance(value, str)
                and value.startswith("/")
                and value.strip("/")
                and " " not in value
            ):
                raise ParameterError(
                    f"{name} must be an absolute topic name like /robot/stage, got {value!r}"
                )
        for mapping in (joint_states or {}, load_cell or {}):
            unknown = set(mapping) - set(AXES)
            if unknown:
                raise ParameterError(
                    f"unknown axis {', '.join(sorted(unknown))}; the axes are x and y"
                )
        self.namespace = "/" + namespace.strip("/")
        self._joint_states = dict(joint_states or {})
        self._load_cell = dict(load_cell or {})

    def joint_states(self, axis: str) -> str:
        """An axis's joint-state topic."""
        return self._joint_states.get(axis, f"{self.namespace}/{axis}/joint_states")

    def load_cell(self, axis: str) -> str:
        """An axis's load-cell topic."""
        return self._load_cell.get(axis, f"{self.namespace}/{axis}/load_cell")

    def external_force(self, axis: str | None = None) -> str:
        """An axis's estimate topic, or both axes' (``axis=None``)."""
        return (
            f"{self.namespace}/external_force"
            if axis is None
            else f"{self.namespace}/{axis}/external_force"
        )

    def spring_force(self, axis: str) -> str:
        """An axis's spring-force topic."""
        return f"{self.namespace}/{axis}/spring_force"

    @property
    def applied_force(self) -> str:
        """The applied (human) force of a simulated stage."""
        return f"{self.namespace}/applied_force"

    def __repr__(self) -> str:
        return (
            f"Topics(namespace={self.namespace!r}, joint_states={self._joint_states!r}, "
            f"load_cell={self._load_cell!r})"
        )


# -- beyond the contract: what this package adds ------------------------------------------


def force_std_topic(axis: str) -> str:
    """geometry_msgs/WrenchStamped: the standard deviation of the axis's estimate, N."""
    return f"{NAMESPACE}/{axis}/external_force_std"


def force_bias_topic(axis: str) -> str:
    """geometry_msgs/WrenchStamped: the tare bias subtracted from the axis's estimate, N.

    Latched.
    """
    return f"{NAMESPACE}/{axis}/force_bias"


TARE_SERVICE = f"{NAMESPACE}/tare"
CLEAR_TARE_SERVICE = f"{NAMESPACE}/clear_tare"


def encoders_topic(axis: str) -> str:
    """The simulated hardware: sensor_msgs/JointState, the encoder counts of one axis.

    Name ``[a_motor_encoder, a_spring_encoder]``, position = counts, effort[0] = the actual
    motor current [A] applied from this stamp on.
    """
    return f"{NAMESPACE}/{axis}/hw/encoders"


def current_command_topic(axis: str) -> str:
    """The simulated hardware: std_msgs/Float64, motor current command, A."""
    return f"{NAMESPACE}/{axis}/hw/current_command"


def joint_names(axis: str) -> list[str]:
    """``[a_motor, a_spring]``: the joints of one axis's JointState."""
    return [f"{axis}_motor", f"{axis}_spring"]


def encoder_names(axis: str) -> list[str]:
    """``[a_motor_encoder, a_spring_encoder]``: the joints of one axis's encoder JointState."""
    return [f"{axis}_motor_encoder", f"{axis}_spring_encoder"]


# -- QoS ---------------------------------------------------------------------------------------


class QosSpec(NamedTuple):
    """A QoS profile as plain data (see :func:`rfsea_ros.ros.transport.qos`)."""

    depth: int
    reliability: Literal["reliable", "best_effort"] = "reliable"
    durability: Literal["volatile", "transient_local"] = "volatile"


#: Joint states, forces, encoders: reliable, keep-last, deep enough for a second at 1 kHz (a
#: subscriber that stalls briefly gets every sample; a best-effort one works too).
SENSOR_QOS = QosSpec(depth=1000)

#: Torque and current commands: reliable, keep-last 1.  A command superseded before it was
#: taken is dropped, never applied late (a deep queue of commands would be applied one by one
#: after their source died, each refreshing the watchdog: seconds of stale torque).
COMMAND_QOS = QosSpec(depth=1)

#: Values a late subscriber needs (biases): transient local, depth 1.
LATCHED_QOS = QosSpec(depth=1, durability="transient_local")


# -- stamps -------------------------------------------------------------------------------------


def join_stamp(sec: int, nanosec: int) -> int:
    """builtin_interfaces/Time fields -> integer nanoseconds."""
    return int(sec) * NS_PER_S + int(nanosec)


def split_stamp(stamp_ns: int) -> tuple[int, int]:
    """Integer nanoseconds -> (sec, nanosec) as builtin_interfaces/Time wants them."""
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    return sec, nanosec
