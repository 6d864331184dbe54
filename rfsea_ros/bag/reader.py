"""Reading rosbag2 bags of the stage (sqlite3 and mcap): the one reader of every bag tool.

- :class:`BagReader` opens a bag (:class:`rosbags.highlevel.AnyReader`,
  message definitions from the bag or the Jazzy typestore) and streams its raw
  messages; every error of the library, whatever its type and wherever in the
  bag, becomes a one-line :class:`~rfsea_ros.bag.errors.BagError` naming the file.
- :func:`stage_layout` finds the joint-state and reference topics.
- :func:`stage_messages` is the sample iterator: each joint state decoded
  from its CDR bytes by :mod:`rfsea_ros.cdr` (rosbags' strict deserializer
  refuses what rclpy publishers send, so what ``ros2 bag record`` stores:
  "CDR message size mismatch") and checked as the live estimator checks it.
- :func:`read_stage_bag` (in memory: identify, tune, analyze) and
  :func:`scan_stage_bag` (to column files: the streaming replay) collect it;
  ``rfsea report`` consumes it as it comes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Collection, Iterator, Mapping, NamedTuple

import numpy as np
from numpy.typing import NDArray

from rfsea_core.errors import SampleRejected

from ..contract import AXES, Topics
from ..messages import joint_sample
from .errors import BagError
from .progress import Reporter, silent
from .spool import RecordFile

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"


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


class BagReader:
    """One opened bag: its connections, and passes over its raw messages.

    The one way the bag tools read a bag (replay, report, identify, tune,
    analyze, the bag player): :class:`rosbags.highlevel.AnyReader` underneath
    (sqlite3 and mcap), and every error of the library, on opening or in the
    middle of the data, as a one-line :class:`BagError` naming the file.  The
    messages stay CDR bytes: :func:`stage_messages` decodes the stage's with
    :mod:`rfsea_ros.cdr`, which takes what rclpy publishers (``ros2 bag
    record``) store as well as what rosbags writes.  Each pass
    (:meth:`messages`) streams: memory does not grow with the bag.
    """

    def __init__(self, path: str | Path) -> None:
        from rosbags.highlevel import AnyReader, AnyReaderError

        self.path = Path(path).expanduser()
        if not self.path.exists():
            raise BagError(f"input bag not found: {self.path}")
        try:
            reader = AnyReader([self.path], default_typestore=jazzy_typestore())
            reader.open()
        except AnyReaderError as err:
            raise BagError(f"cannot read bag {self.path}: {_one_line(err)}") from err
        except Exception as err:  # corrupt metadata or data: many unrelated types
            raise BagError(
                f"cannot read bag {self.path}: {type(err).__name__}: {_one_line(err)}"
            ) from err
        self._reader = reader
        self.connections: list[Any] = list(reader.connections)
        self.typestore = reader.typestore
        self.types = topic_types(self.path, self.connections)

    @property
    def message_count(self) -> int:
        """The messages of every connection, as the metadata counts them."""
        return sum(c.msgcount for c in self.connections)

    def connections_of(self, topics: Collection[str]) -> list[Any]:
        """The connections of ``topics``."""
        return [c for c in self.connections if c.topic in topics]

    def messages(
        self,
        connections: list[Any] | None = None,
        *,
        progress: Reporter | None = None,
        label: str = "reading",
    ) -> Iterator[tuple[Any, int, bytes]]:
        """(connection, log time ns, CDR bytes) of ``connections`` (default all), in log order.

        An error of the library in the data (a truncated file, a corrupt
        chunk) is a BagError naming the file.  ``progress`` counts the messages.
        """
        chosen = self.connections if connections is None else connections
        total = sum(c.msgcount for c in chosen)
        report = (progress or silent)(label, total)
        count = 0
        try:
            for item in self._reader.messages(connections=chosen):
                count += 1
                if not count & 4095:
                    report.update(count)
                yield item
            report.update(max(count, total))
        except (BagError, KeyboardInterrupt, InterruptedError):
            raise
        except Exception as err:  # the library raises many unrelated types
            raise BagError(
                f"cannot read bag {self.path}: {type(err).__name__}: {_one_line(err)}"
            ) from err
        finally:
            report.close()

    def close(self) -> None:
        """Close the bag's files."""
        self._reader.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


def open_reader(path: str | Path) -> BagReader:
    """An opened :class:`BagReader`, or BagError saying why not."""
    return BagReader(path)


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return text if len(text) <= 200 else text[:197] + "..."


def topic_types(path: str | Path, connections: Any) -> dict[str, str]:
    """{topic: message type} of a bag's connections.

    A topic recorded with messages of two types (two publishers that disagree, a bag
    merged from two recordings) maps to both, joined by ", "; the tools refuse it if it
    is one they read, naming both types (:func:`stage_layout`): its samples cannot all
    be what the contract says, and estimating over only some of them would hide the others.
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
        raise BagError(f"{path}: no joint states: no topic {looked_for}{hint}")
    for topic in present:
        _check_single_type(path, types, topic)
        if types[topic] != JOINT_STATE:
            raise BagError(f"{path}: {topic} has type {types[topic]}, expected {JOINT_STATE}")
    return present


@dataclass(frozen=True)
class StageLayout:
    """Where a stage bag keeps what the tools read.

    ``joint_states`` maps each axis's joint-state topic to its axis;
    ``references`` each reference force topic present (the load cells, to
    their axis, and the simulation's applied force, to None).
    """

    joint_states: dict[str, str]
    references: dict[str, str | None]

    @property
    def axes(self) -> list[str]:
        """The axes with joint states, in the contract's order."""
        return [a for a in AXES if a in self.joint_states.values()]


def stage_layout(bag: BagReader, topics: Topics) -> StageLayout:
    """The joint-state and reference topics of a bag (BagError if it has no joint states).

    A contract topic recorded with two types is refused naming both, as is a
    joint-state topic of another type than JointState.
    """
    joint_states = _joint_state_topics(bag.path, bag.types, topics)
    candidates: dict[str, str | None] = {topics.load_cell(a): a for a in AXES}
    candidates[topics.applied_force] = None
    for topic in candidates:
        _check_single_type(bag.path, bag.types, topic)
    references = {t: a for t, a in candidates.items() if bag.types.get(t) == WRENCH_STAMPED}
    return StageLayout(joint_states, references)


class JointRecord(NamedTuple):
    """One joint state of a bag, decoded and checked (:func:`stage_messages`).

    ``sequence`` is its position among all the joint states read; ``stamp`` its
    header stamp (0 and ``stamped`` False for bytes that are no joint state);
    the three values are the sample's in SI units when it is usable, else the
    recorded positions where there are two (NaN otherwise) and a NaN torque;
    ``rejected`` is None for a usable sample, else the reason (those of
    :func:`rfsea_ros.messages.parse_joint_state`, ``malformed``, and
    ``duplicate_stamp`` / ``stamp_out_of_order`` for a stamp not after the
    axis's previous usable one).
    """

    axis: str
    sequence: int
    stamp: int
    stamped: bool
    motor_angle: float
    spring_deformation: float
    motor_torque: float
    rejected: str | None
    log_time: int

    def sample(self) -> tuple[int, float, float, float, bool, int]:
        """The row a column store keeps of it (:data:`SAMPLE`'s fields, in order)."""
        return (
            self.stamp,
            self.motor_angle,
            self.spring_deformation,
            self.motor_torque,
            self.rejected is None,
            self.sequence,
        )


class ForceRecord(NamedTuple):
    """One WrenchStamped of a bag: its topic, stamp and force (x, y, z) in N.

    ``rejected`` is ``malformed`` (and the force NaN) for bytes that are no WrenchStamped.
    """

    topic: str
    stamp: int
    force: tuple[float, float, float]
    rejected: str | None
    log_time: int


_NO_FORCE = (math.nan, math.nan, math.nan)


def stage_messages(
    bag: BagReader,
    joint_states: Mapping[str, str],
    forces: Collection[str] = (),
    *,
    progress: Reporter | None = None,
) -> Iterator[JointRecord | ForceRecord]:
    """The one sample iterator of the bag tools: the stage's messages of a bag, in log order.

    ``joint_states`` maps joint-state topics to their axis; ``forces`` names
    the WrenchStamped topics wanted.  Each message is decoded from its CDR
    bytes (:mod:`rfsea_ros.cdr`: what rclpy publishers and rosbags both
    write) and checked as the live estimator checks it; nothing is dropped:
    a message that cannot be used comes with its reason.  One pass, a message
    at a time.
    """
    from ..cdr import decode_joint_state, decode_wrench_stamped

    connections = bag.connections_of({*joint_states, *forces})
    last_valid: dict[str, int | None] = {axis: None for axis in joint_states.values()}
    nan = math.nan
    sequence = 0
    for connection, log_time, rawdata in bag.messages(connections, progress=progress):
        topic = connection.topic
        axis = joint_states.get(topic)
        if axis is None:
            try:
                stamp, force = decode_wrench_stamped(rawdata)
            except SampleRejected as err:
                yield ForceRecord(topic, 0, _NO_FORCE, err.reason, log_time)
                continue
            yield ForceRecord(topic, stamp, force, None, log_time)
            continue
        stamp = 0
        stamped = False
        angle = deformation = torque = nan
        reason: str | None = None
        try:
            stamp, names, position, effort = decode_joint_state(rawdata)
            stamped = True
            if len(position) >= 2:
                angle, deformation = position[0], position[1]
            sample = joint_sample(
                axis, stamp, [n.decode(errors="replace") for n in names], position, effort
            )
            previous = last_valid[axis]
            if previous is not None and stamp <= previous:
                reason = "duplicate_stamp" if stamp == previous else "stamp_out_of_order"
            else:
                angle, deformation, torque = (
                    sample.motor_angle,
                    sample.spring_deformation,
                    sample.motor_torque,
                )
                last_valid[axis] = stamp
        except SampleRejected as err:
            reason = err.reason
        yield JointRecord(
            axis, sequence, stamp, stamped, angle, deformation, torque, reason, log_time
        )
        sequence += 1


def stage_axes(path: str | Path, topics: Topics | None = None) -> list[str]:
    """The axes whose joint states a bag holds (from its metadata; BagError if none)."""
    with BagReader(path) as bag:
        return list(_joint_state_topics(bag.path, bag.types, topics or Topics()).values())


@dataclass
class AxisRecord:
    """Every joint state of one axis in a bag, in bag order, parsed to SI units.

    Rejected samples keep their slot (so outputs stay one per input) with
    ``valid`` False and the reason counted in ``rejected``.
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


def read_stage_bag(
    path: str | Path, *, topics: Topics | None = None, progress: Reporter | None = None
) -> StageBag:
    """Read the joint states (and reference forces) of every axis present in a bag, in memory.

    For bags that fit in memory (identification, tuning, scripts, tests);
    ``rfsea replay`` streams instead (:func:`scan_stage_bag`).  Both read
    with :func:`stage_messages`.
    """
    topics = topics or Topics()
    with BagReader(path) as bag:
        layout = stage_layout(bag, topics)
        columns: dict[str, list[tuple[int, float, float, float, bool, int]]] = {
            axis: [] for axis in layout.joint_states.values()
        }
        rejected: dict[str, dict[str, int]] = {axis: {} for axis in columns}
        references: dict[str, dict[int, dict[str, float]]] = {t: {} for t in layout.references}
        for record in stage_messages(
            bag, layout.joint_states, layout.references, progress=progress
        ):
            if isinstance(record, ForceRecord):
                if record.rejected is None:
                    axis_of = layout.references[record.topic]
                    fx, fy, _ = record.force
                    references[record.topic][record.stamp] = (
                        {"x": fx, "y": fy}
                        if axis_of is None
                        else {axis_of: (fx, fy)[AXES.index(axis_of)]}
                    )
                continue
            if record.rejected is not None:
                counts = rejected[record.axis]
                counts[record.rejected] = counts.get(record.rejected, 0) + 1
            columns[record.axis].append(record.sample())
        message_count = bag.message_count
        types = dict(bag.types)
    records = {}
    for axis in layout.axes:
        table = np.array(columns[axis], dtype=SAMPLE)
        records[axis] = AxisRecord(
            axis,
            table["stamp"].copy(),
            table["motor_angle"].copy(),
            table["spring_deformation"].copy(),
            table["motor_torque"].copy(),
            table["valid"].copy(),
            table["sequence"].copy(),
            rejected[axis],
        )
    return StageBag(Path(path), types, records, references, message_count, topics)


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

    The samples of :func:`stage_messages` (the live nodes' decoder and
    checks): a joint state that cannot be decoded is a rejected sample
    (``malformed``, no stamp: it gets no output) like any other, not the end
    of the replay.  Memory: a chunk of records, whatever the bag's length.
    """
    topics = topics or Topics()
    with BagReader(path) as bag:
        layout = stage_layout(bag, topics)
        scans = {
            axis: AxisScan(axis, RecordFile(spool / f"{axis}.samples", SAMPLE))
            for axis in layout.joint_states.values()
        }
        references = {
            topic: RecordFile(spool / f"reference{index}", REFERENCE)
            for index, topic in enumerate(layout.references)
        }
        last_stamp: dict[str, int | None] = {axis: None for axis in scans}
        last_index = {axis: 0 for axis in scans}
        for record in stage_messages(
            bag, layout.joint_states, layout.references, progress=progress
        ):
            if isinstance(record, ForceRecord):
                if record.rejected is None:  # (the output copies it all the same)
                    references[record.topic].append((record.stamp, *record.force[:2]))
                continue
            axis, stamp = record.axis, record.stamp
            scan = scans[axis]
            if record.rejected is None:
                scan.valid_count += 1
            else:
                scan.rejected[record.rejected] = scan.rejected.get(record.rejected, 0) + 1
            if record.stamped:  # (bytes that are no joint state have no stamp: they jump nowhere)
                before = last_stamp[axis]
                if before is not None and abs(stamp - before) > reset_after_ns:
                    scan.jump_steps.append((last_index[axis], stamp - before))
                last_stamp[axis], last_index[axis] = stamp, len(scan.samples)
            scan.samples.append(record.sample())
        message_count = bag.message_count
        types = dict(bag.types)
    for table in (*(s.samples for s in scans.values()), *references.values()):
        table.flush()
    return ScannedBag(
        Path(path), types, scans, references, dict(layout.references), message_count, topics
    )
