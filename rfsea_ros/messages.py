"""Messages <-> core values: one JointState is one :class:`JointSample`.

The functions read messages by field name only, so they serve rclpy messages
(nodes) and rosbags messages (offline tools) alike; building messages takes
the message classes as arguments for the same reason.  Nothing here imports
rclpy.  Topic names and the frame are in :mod:`rfsea_ros.contract`.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

from rfsea_core.errors import SampleRejected

from .contract import FRAME_ID, join_stamp, joint_names, split_stamp


def stamp_to_ns(stamp: Any) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return join_stamp(stamp.sec, stamp.nanosec)


class JointSample(NamedTuple):
    """One axis sample in SI units, from a JointState."""

    stamp_ns: int
    motor_angle: float  # theta_m, rad
    spring_deformation: float  # x_s, m
    motor_torque: float  # tau_m applied from this stamp on, N m


def parse_joint_state(msg: Any, axis: str) -> JointSample:
    """Read a ``/stage/<axis>/joint_states`` message.

    Raises :class:`SampleRejected` with reason ``wrong_names``,
    ``missing_position``, ``missing_effort`` or ``not_finite``.
    """
    return joint_sample(
        axis, stamp_to_ns(msg.header.stamp), list(msg.name), msg.position, msg.effort
    )


def joint_sample(
    axis: str, stamp_ns: int, names: list[str], position: Any, effort: Any
) -> JointSample:
    """The checks of one axis's joint state, whatever it was decoded from.

    The fields may come from a message object or straight from CDR.
    """
    expected = joint_names(axis)
    if names[:2] != expected:
        raise SampleRejected("wrong_names", f"joint names {names} are not {expected}")
    if len(position) < 2:
        raise SampleRejected("missing_position", f"position has {len(position)} values, needs 2")
    if len(effort) < 1:
        raise SampleRejected("missing_effort", "effort is empty: the motor torque is needed")
    sample = JointSample(stamp_ns, float(position[0]), float(position[1]), float(effort[0]))
    if not (
        math.isfinite(sample.motor_angle)
        and math.isfinite(sample.spring_deformation)
        and math.isfinite(sample.motor_torque)
    ):
        raise SampleRejected("not_finite", "joint state has a NaN or infinite value")
    return sample


def force_vector(
    axis: str | None, force: float, *, other: dict[str, float] | None = None
) -> tuple[float, float, float]:
    """(x, y, z) force components: ``force`` in the axis's component, or several axes."""
    values = {"x": 0.0, "y": 0.0, "z": 0.0}
    if axis is not None:
        values[axis] = float(force)
    for name, value in (other or {}).items():
        values[name] = float(value)
    return values["x"], values["y"], values["z"]


def make_wrench_stamped(types: Any, stamp_ns: int, force_xyz: tuple[float, float, float]) -> Any:
    """A WrenchStamped in frame ``stage``.

    ``types`` has WrenchStamped, Header, Time, Wrench, Vector3.
    """
    sec, nanosec = split_stamp(stamp_ns)
    header = types.Header(stamp=types.Time(sec=sec, nanosec=nanosec), frame_id=FRAME_ID)
    wrench = types.Wrench(
        force=types.Vector3(x=force_xyz[0], y=force_xyz[1], z=force_xyz[2]),
        torque=types.Vector3(x=0.0, y=0.0, z=0.0),
    )
    return types.WrenchStamped(header=header, wrench=wrench)


def make_joint_state(
    types: Any,
    axis: str,
    stamp_ns: int,
    motor_angle: float,
    spring_deformation: float,
    motor_torque: float,
    spring_stiffness: float,
    array: Any = list,
) -> Any:
    """A ``/stage/<axis>/joint_states`` message per the contract (velocity empty).

    ``array`` builds the float arrays (``list`` for rclpy, a numpy constructor for rosbags).
    """
    sec, nanosec = split_stamp(stamp_ns)
    header = types.Header(stamp=types.Time(sec=sec, nanosec=nanosec), frame_id=FRAME_ID)
    return types.JointState(
        header=header,
        name=joint_names(axis),
        position=array([motor_angle, spring_deformation]),
        velocity=array([]),
        effort=array([motor_torque, spring_stiffness * spring_deformation]),
    )
