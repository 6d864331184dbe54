"""Reading rosbag2 bags of the stage with ``rosbags`` (sqlite3 and mcap).

Bags are read with :class:`rosbags.highlevel.AnyReader`, message definitions
from the bag or the Jazzy typestore.  Every error of the library, whatever
its type, becomes a one-line :class:`~rfsea_ros.bag.errors.BagError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

from rfsea_core.errors import SampleRejected

from ..contract import AXES, Topics
from ..messages import joint_sample, parse_joint_state, stamp_to_ns
from .errors import BagError
from .progress import Reporter, silent
from .spool import RecordFile


def jazzy_typestore() -> Any:
    """The rosbags typestore of the ROS 2 Jazzy message definitions."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def message_types(typestore: Any) -> SimpleNamespace:
    """The message classes the conversions need, from a rosbags typestore."""
    t = typestore.types
    return SimpleNamespace(
        Time=t["builtin_interfaces/msg/Time"],
        Header=t["std_msgs/msg/Header"],
        Vector3=t["geometry_msgs/msg/Vector3"],
        Wrench=t["geometry_msgs/msg/Wrench"],
        WrenchStamped=t["geometry_msgs/msg/WrenchStamped"],
        JointState=t["sensor_msgs/msg/JointState"],
    )


def open_reader(path: str | Path) -> Any:
    """An opened AnyReader, or BagError saying why not."""
    from rosbags.highlevel import AnyReader, AnyReaderError

    path = Path(path).expanduser()
    if not path.exists():
        raise BagError(f"input bag not found: {path}")
    try:
        reader = AnyReader([path], default_typestore=jazzy_typestore())
        reader.open()
    except AnyReaderError as err:
        raise BagError(f"cannot read bag {path}: {_one_line(err)}") from err
    except Exception as err:  # corrupt metadata or data: the library raises many unrelated types
        raise BagError(f"cannot read bag {path}: {type(err).__name__}: {_one_line(err)}") from err
    return reader


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return text if len(text) <= 200 else text[:197] + "..."


@dataclass
class AxisRecord:
    """Every joint state of one axis in a bag, in bag order, parsed to SI units.

    Rejected samples keep their slot (so outputs stay one per input) with
    ``valid`` False and the reason in ``rejected``.
    """

    axis: str
    stamps_ns: NDArray[np.int64]
    motor_angle: NDArray[np.float64]
    spring_deformation: NDArray[np.float64]
    motor_torque: NDArray[np.float64]
    valid: NDArray[np.bool_]
    sequence: NDArray[np.int64]  # position of each among all joint states of the bag
    rejected: dict[str, int] = field(default_factory=dict)

    @property
    def size(self) -> int:
        """The number of joint states, rejected ones included."""
        return int(self.stamps_ns.size)


def collect_axis(axis: str, messages: list[Any], sequence: list[int] | None = None) -> AxisRecord:
    """Parse the joint states of one axis; mark unusable ones and stamps that do not increase."""
    n = len(messages)
    stamps = np.zeros(n, dtype=np.int64)
    values = np.full((n, 3), np.nan)
    valid = np.zeros(n, dtype=bool)
    rejected: dict[str, int] = {}
    last_valid_stamp: int | None = None
    for k, msg in enumerate(messages):
        try:
            stamps[k] = stamp_to_ns(msg.header.stamp)
            if len(msg.position) >= 2:
                values[k, :2] = msg.position[0], msg.position[1]
            sample = parse_joint_state(msg, axis)
            if last_valid_stamp is not None and sample.stamp_ns <= last_valid_stamp:
                kind = (
                    "duplicate_stamp"
                    if sample.stamp_ns == last_valid_stamp
                    else "stamp_out_of_order"
                )
                raise SampleRejected(kind, "stamp does not increase")
        except SampleRejected as err:
            rejected[err.reason] = rejected.get(err.reason, 0) + 1
            continue
        values[k] = sample.motor_angle, sample.spring_deformation, sample.motor_torque
        valid[k] = True
        last_valid_stamp = sample.stamp_ns
    order = np.arange(n) if sequence is None else np.asarray(sequence, dtype=np.int64)
    return AxisRecord(
        axis, stamps, values[:, 0], values[:, 1], values[:, 2], valid, order, rejected
    )


@dataclass
class StageBag:
    """The parts of a stage bag the estimators need.

    ``types`` maps every topic of the bag to its message type; ``records``
    holds each axis's joint states; ``references`` maps a force topic (load
    cell, applied force) to ``{stamp_ns: force per axis}``; ``topics`` are the
    names the bag was read with.
    """

    path: Path
    types: dict[str, str]
    records: dict[str, AxisRecord]
    references: dict[str, dict[int, dict[str, float]]]
    message_count: int
    topics: Topics = field(default_factory=Topics)


def topic_types(path: str | Path, connections: Any) -> dict[str, str]:
    """{topic: message type} of a bag's connections.

    A topic recorded with messages of two types (two publishers that disagree, a bag
    merged from two recordings) is refused if it is one the tools read, naming both
    types: its samples cannot all be what the contract says, and estimating over
    only some of them would hide the others.
    """
    seen: dict[str, set[str]] = {}
    for connection in connections:
        seen.setdefault(connection.topic, set()).add(connection.msgtype)
    return {topic: ", ".join(sorted(kinds)) for topic, kinds in seen.items()}


def _check_single_type(path: str | Path, types: Mapping[str, str], topic: str) -> None:
    if ", " in types.get(topic, ""):
        raise BagError(
            f"{path}: {topic} holds messages of several types ({types[topic]}); "
            "a contract topic must have one type"
        )


def _joint_state_topics(
    path: str | Path, types: Mapping[str, str], topics: Topics
) -> dict[str, str]:
    """{topic: axis} of the axes' joint states in a bag (``types``: topic -> message type).

    Raises BagError naming what the bag holds when there are none, or when
    one has the wrong type.
    """
    wanted = {topics.joint_states(a): a for a in AXES}
    present = {t: a for t, a in wanted.items() if t in types}
    if not present:
        joint_states = sorted(
            t for t, kind in types.items() if kind == "sensor_msgs/msg/JointState"
        )
        hint = (
            f"; JointState topics in the bag: {', '.join(joint_states)} (name them with "
            "--joint-states AXIS=TOPIC, or --namespace)"
            if joint_states
            else f"; topics in the bag: {', '.join(sorted(types)) or 'none'}"
        )
        looked_for = " or ".join(f"{topic} ({axis})" for topic, axis in wanted.items())
        raise BagError(f"{path}: no joint-state topic {looked_for}{hint}")
    for topic in present:
        _check_single_type(path, types, topic)
        if types[topic] != "sensor_msgs/msg/JointState":
            raise BagError(
                f"{path}: {topic} has type {types[topic]}, expected sensor_msgs/msg/JointState"
            )
    return present


def stage_axes(path: str | Path, topics: Topics | None = None) -> list[str]:
    """The axes whose joint states a bag holds (from its metadata; BagError if none)."""
    reader = open_reader(path)
    try:
        types = topic_types(path, reader.connections)
    finally:
        reader.close()
    return list(_joint_state_topics(path, types, topics or Topics()).values())


def read_stage_bag(
    path: str | Path, *, topics: Topics | None = None, progress: Reporter | None = None
) -> StageBag:
    """Read the joint states (and reference forces) of every axis present in a bag, in memory.

    For bags that fit in memory (scripts, tests); ``rfsea replay`` streams
    instead (:func:`scan_stage_bag`).
    """
    topics = topics or Topics()
    reader = open_reader(path)
    try:
        types = topic_types(path, reader.connections)
        wanted = _joint_state_topics(path, types, topics)
        present = list(wanted)
        reference_topics: dict[str, str | None] = {topics.load_cell(a): a for a in AXES}
        reference_topics[topics.applied_force] = None
        reference_topics = {
            t: a
            for t, a in reference_topics.items()
            if types.get(t) == "geometry_msgs/msg/WrenchStamped"
        }
        joint_messages: dict[str, list[Any]] = {wanted[t]: [] for t in present}
        sequences: dict[str, list[int]] = {wanted[t]: [] for t in present}
        joint_count = 0
        references: dict[str, dict[int, dict[str, float]]] = {t: {} for t in reference_topics}
        total = sum(c.msgcount for c in reader.connections)
        report = (progress or silent)("reading", total)
        count = 0
        connections = [
            c for c in reader.connections if c.topic in wanted or c.topic in reference_topics
        ]
        for connection, _, rawdata in reader.messages(connections=connections):
            msg = _deserialize(reader, rawdata, connection, path)
            if connection.topic in wanted:
                joint_messages[wanted[connection.topic]].append(msg)
                sequences[wanted[connection.topic]].append(joint_count)
                joint_count += 1
            else:
                force = msg.wrench.force
                axis = reference_topics[connection.topic]
                values = (
                    {"x": force.x, "y": force.y} if axis is None else {axis: getattr(force, axis)}
                )
                references[connection.topic][stamp_to_ns(msg.header.stamp)] = values
            count += 1
            if count % 2000 == 0:
                report.update(count)
        report.update(total)
        report.close()
        message_count = total
    finally:
        reader.close()
    records = {
        axis: collect_axis(axis, msgs, sequences[axis]) for axis, msgs in joint_messages.items()
    }
    return StageBag(Path(path), types, records, references, message_count, topics)


def _deserialize(reader: Any, rawdata: bytes, connection: Any, path: Any) -> Any:
    try:
        return reader.deserialize(rawdata, connection.msgtype)
    except Exception as err:  # the library raises several unrelated types on corrupt data
        raise BagError(f"{path}: cannot decode a message on {connection.topic}: {err}") from err


# -- streaming: a bag scanned once into columns on disk ------------------------------------------

#: One joint state of an axis, as the scan keeps it (``sequence``: its position among all the
#: joint states of the bag; ``valid``: usable, with a stamp after the previous usable one).
SAMPLE = np.dtype(
    [
        ("stamp", "<i8"),
        ("motor_angle", "<f8"),
        ("spring_deformation", "<f8"),
        ("motor_torque", "<f8"),
        ("valid", "?"),
        ("sequence", "<i8"),
    ]
)

#: One reference force message (load cell, applied force): stamp and the x and y force.
REFERENCE = np.dtype([("stamp", "<i8"), ("x", "<f8"), ("y", "<f8")])


@dataclass
class AxisScan:
    """One axis's joint states, scanned: the samples on disk and what the scan counted.

    ``samples`` holds one :data:`SAMPLE` per joint state, in bag order, rejected
    ones included (``valid`` False, reason counted in ``rejected``); ``jumps``
    are (index, step ns) of every stamp step longer than the reset interval.
    """

    axis: str
    samples: RecordFile
    rejected: dict[str, int] = field(default_factory=dict)
    jump_steps: list[tuple[int, int]] = field(default_factory=list)
    valid_count: int = 0

    @property
    def size(self) -> int:
        """The number of joint states, rejected ones included."""
        return len(self.samples)

    def first_stamp(self) -> int:
        """The stamp of the first joint state (0 if it had none)."""
        return int(self.samples.read(0, 1)["stamp"][0]) if self.size else 0


@dataclass
class ScannedBag:
    """What :func:`scan_stage_bag` found: per axis, per reference topic, and the bag's layout."""

    path: Path
    types: dict[str, str]
    axes: dict[str, AxisScan]
    references: dict[str, RecordFile]
    reference_axes: dict[str, str | None]
    message_count: int
    topics: Topics

    def close(self) -> None:
        """Close the column files."""
        for scan in self.axes.values():
            scan.samples.close()
        for table in self.references.values():
            table.close()


def scan_stage_bag(
    path: str | Path,
    spool: Path,
    *,
    topics: Topics | None = None,
    reset_after_ns: int = 250_000_000,
    progress: Reporter | None = None,
) -> ScannedBag:
    """Read the joint states and reference forces of a bag once, into column files in ``spool``.

    The same checks as :func:`collect_axis` (names, NaN, missing effort, stamps
    that do not increase), on the CDR bytes (:mod:`rfsea_ros.cdr`, the live
    nodes' decoder): a joint state that cannot be decoded is a rejected sample
    (``malformed``, no stamp: it gets no output) like any other, not the end of
    the replay.  Memory: a chunk
    of records, whatever the bag's length.
    """
    from ..cdr import decode_joint_state, decode_wrench_stamped

    topics = topics or Topics()
    reader = open_reader(path)
    try:
        types = topic_types(path, reader.connections)
        wanted = _joint_state_topics(path, types, topics)
        reference_axes: dict[str, str | None] = {topics.load_cell(a): a for a in AXES}
        reference_axes[topics.applied_force] = None
        for topic in reference_axes:
            _check_single_type(path, types, topic)
        reference_axes = {
            t: a
            for t, a in reference_axes.items()
            if types.get(t) == "geometry_msgs/msg/WrenchStamped"
        }
        scans = {
            axis: AxisScan(axis, RecordFile(spool / f"{axis}.samples", SAMPLE))
            for axis in wanted.values()
        }
        references = {
            topic: RecordFile(spool / f"reference{index}", REFERENCE)
            for index, topic in enumerate(reference_axes)
        }
        connections = [
            c for c in reader.connections if c.topic in wanted or c.topic in reference_axes
        ]
        total = sum(c.msgcount for c in connections)
        report = (progress or silent)("reading", total)
        last_valid: dict[str, int | None] = {axis: None for axis in scans}
        last_stamp: dict[str, int | None] = {axis: None for axis in scans}
        last_index = {axis: 0 for axis in scans}
        sequence = count = 0
        nan = math.nan
        for connection, _, rawdata in reader.messages(connections=connections):
            count += 1
            if count % 4096 == 0:
                report.update(count)
            axis = wanted.get(connection.topic)
            if axis is None:
                try:
                    stamp, (fx, fy, _) = decode_wrench_stamped(rawdata)
                except SampleRejected:
                    continue  # not used for the RMS figures; still copied to the output
                references[connection.topic].append((stamp, fx, fy))
                continue
            scan = scans[axis]
            stamp = 0
            stamped = valid = False
            angle = deformation = torque = nan
            try:
                stamp, names, position, effort = decode_joint_state(rawdata)
                stamped = True
                if len(position) >= 2:
                    angle, deformation = position[0], position[1]
                sample = joint_sample(
                    axis, stamp, [n.decode(errors="replace") for n in names], position, effort
                )
                previous = last_valid[axis]
                if previous is not None and sample.stamp_ns <= previous:
                    kind = (
                        "duplicate_stamp" if sample.stamp_ns == previous else "stamp_out_of_order"
                    )
                    raise SampleRejected(kind, "stamp does not increase")
                angle, deformation, torque = (
                    sample.motor_angle,
                    sample.spring_deformation,
                    sample.motor_torque,
                )
                valid = True
                last_valid[axis] = stamp
                scan.valid_count += 1
            except SampleRejected as err:
                scan.rejected[err.reason] = scan.rejected.get(err.reason, 0) + 1
            before = last_stamp[axis]
            if stamped:  # (bytes that are no joint state have no stamp: they jump nowhere)
                if before is not None and abs(stamp - before) > reset_after_ns:
                    scan.jump_steps.append((last_index[axis], stamp - before))
                last_stamp[axis], last_index[axis] = stamp, len(scan.samples)
            scan.samples.append((stamp, angle, deformation, torque, valid, sequence))
            sequence += 1
        report.update(total)
        report.close()
        message_count = sum(c.msgcount for c in reader.connections)
    finally:
        reader.close()
    for table in (*(s.samples for s in scans.values()), *references.values()):
        table.flush()
    return ScannedBag(Path(path), types, scans, references, reference_axes, message_count, topics)
