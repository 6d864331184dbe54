"""Reading and writing rosbag2 bags of the stage with ``rosbags``.

Bags are read with :class:`rosbags.highlevel.AnyReader` (sqlite3 and mcap,
message definitions from the bag or the Jazzy typestore) and written with
:class:`rosbags.rosbag2.Writer` (mcap by default).  Errors of the library are
translated into :class:`rfsea_core.BagError` with a one-line reason.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Iterator

import numpy as np
from numpy.typing import NDArray

from rfsea_core.errors import BagError, SampleRejected

from .progress import Progress
from .conversions import (AXES, APPLIED_FORCE_TOPIC, joint_states_topic, load_cell_topic,
                          parse_joint_state, stamp_to_ns)

STORAGES = ("mcap", "sqlite3")


def jazzy_typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def message_types(typestore: Any) -> SimpleNamespace:
    """The message classes the conversions need, from a rosbags typestore."""
    t = typestore.types
    return SimpleNamespace(
        Time=t["builtin_interfaces/msg/Time"], Header=t["std_msgs/msg/Header"],
        Vector3=t["geometry_msgs/msg/Vector3"], Wrench=t["geometry_msgs/msg/Wrench"],
        WrenchStamped=t["geometry_msgs/msg/WrenchStamped"], JointState=t["sensor_msgs/msg/JointState"])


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
    except Exception as err:   # corrupt metadata or data: the library raises many unrelated types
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
    rejected: dict[str, int] = field(default_factory=dict)
    sequence: NDArray[np.int64] | None = None   # position among all joint states of the bag

    @property
    def size(self) -> int:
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
                kind = "duplicate_stamp" if sample.stamp_ns == last_valid_stamp else "stamp_out_of_order"
                raise SampleRejected(kind, "stamp does not increase")
        except SampleRejected as err:
            rejected[err.reason] = rejected.get(err.reason, 0) + 1
            continue
        values[k] = sample.motor_angle, sample.spring_deformation, sample.motor_torque
        valid[k] = True
        last_valid_stamp = sample.stamp_ns
    order = np.arange(n) if sequence is None else np.asarray(sequence, dtype=np.int64)
    return AxisRecord(axis, stamps, values[:, 0], values[:, 1], values[:, 2], valid, rejected, order)


@dataclass
class StageBag:
    """The parts of a stage bag the estimators need.

    ``axis_order`` lists, for every message of the bag in order, which joint
    state it is (``(axis, index)``) or None; ``references`` maps a force topic
    (load cell, applied force) to ``{stamp_ns: force per axis}``.
    """

    path: Path
    topics: dict[str, str]
    records: dict[str, AxisRecord]
    references: dict[str, dict[int, dict[str, float]]]
    message_count: int


def stage_axes(path: str | Path) -> list[str]:
    """The axes whose joint states a bag holds (from its metadata), or BagError saying what it holds."""
    reader = open_reader(path)
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
    finally:
        reader.close()
    axes = [a for a in AXES if joint_states_topic(a) in topics]
    if not axes:
        listing = ", ".join(sorted(topics)) or "none"
        raise BagError(f"{path}: no {joint_states_topic('<axis>')} topic (axis x or y); topics in the bag: {listing}")
    for axis in axes:
        topic = joint_states_topic(axis)
        if topics[topic] != "sensor_msgs/msg/JointState":
            raise BagError(f"{path}: {topic} has type {topics[topic]}, expected sensor_msgs/msg/JointState")
    return axes


def read_stage_bag(path: str | Path, *, quiet: bool = True) -> StageBag:
    """Read the joint states (and reference forces) of every axis present in a bag."""
    reader = open_reader(path)
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
        wanted = {joint_states_topic(a): a for a in AXES}
        present = [t for t in wanted if t in topics]
        if not present:
            listing = ", ".join(sorted(topics)) or "none"
            raise BagError(f"{path}: no {joint_states_topic('<axis>')} topic (axis x or y); "
                           f"topics in the bag: {listing}")
        for topic in present:
            if topics[topic] != "sensor_msgs/msg/JointState":
                raise BagError(f"{path}: {topic} has type {topics[topic]}, expected sensor_msgs/msg/JointState")
        reference_topics = {load_cell_topic(a): a for a in AXES}
        reference_topics[APPLIED_FORCE_TOPIC] = None
        reference_topics = {t: a for t, a in reference_topics.items()
                            if topics.get(t) == "geometry_msgs/msg/WrenchStamped"}
        joint_messages: dict[str, list[Any]] = {wanted[t]: [] for t in present}
        sequences: dict[str, list[int]] = {wanted[t]: [] for t in present}
        joint_count = 0
        references: dict[str, dict[int, dict[str, float]]] = {t: {} for t in reference_topics}
        total = sum(c.msgcount for c in reader.connections)
        progress = Progress("reading", total, quiet=quiet)
        count = 0
        connections = [c for c in reader.connections if c.topic in wanted or c.topic in reference_topics]
        for connection, _, rawdata in reader.messages(connections=connections):
            msg = _deserialize(reader, rawdata, connection, path)
            if connection.topic in wanted:
                joint_messages[wanted[connection.topic]].append(msg)
                sequences[wanted[connection.topic]].append(joint_count)
                joint_count += 1
            else:
                force = msg.wrench.force
                axis = reference_topics[connection.topic]
                values = {"x": force.x, "y": force.y} if axis is None else {axis: getattr(force, axis)}
                references[connection.topic][stamp_to_ns(msg.header.stamp)] = values
            count += 1
            if count % 2000 == 0:
                progress.update(count)
        progress.update(total)
        progress.close()
        message_count = total
    finally:
        reader.close()
    records = {axis: collect_axis(axis, msgs, sequences[axis]) for axis, msgs in joint_messages.items()}
    return StageBag(Path(path), topics, records, references, message_count)


def _deserialize(reader: Any, rawdata: bytes, connection: Any, path: Any) -> Any:
    try:
        return reader.deserialize(rawdata, connection.msgtype)
    except Exception as err:  # the library raises several unrelated types on corrupt data
        raise BagError(f"{path}: cannot decode a message on {connection.topic}: {err}") from err


def storage_plugin(name: str) -> Any:
    from rosbags.rosbag2 import StoragePlugin
    if name not in STORAGES:
        raise BagError(f"unknown storage {name!r}; choose one of {', '.join(STORAGES)}")
    return StoragePlugin.MCAP if name == "mcap" else StoragePlugin.SQLITE3


#: What a rosbag2 bag directory may hold (metadata, data files and their sqlite side files).
BAG_FILE_SUFFIXES = (".mcap", ".db3", ".db3-shm", ".db3-wal", ".zstd", ".yaml")


def is_bag_directory(path: Path) -> bool:
    """A directory holding ``metadata.yaml`` and nothing but bag files."""
    if not path.is_dir() or path.is_symlink() or not (path / "metadata.yaml").is_file():
        return False
    return all(entry.is_file() and entry.name.endswith(BAG_FILE_SUFFIXES) for entry in path.iterdir())


class BagOutput:
    """Where a new bag goes, checked before any work and written so that nothing is ever half done.

    On construction (no side effects): the output must not be, contain or lie
    inside any input (symlinks resolved); an existing output is replaced only
    with ``overwrite`` and only if it is a bag (never a directory of anything
    else, nor a file); its directory must exist and be writable.  Used as a
    context manager it yields a hidden temporary bag path beside the output
    (``.<name>.rfsea-partial-<pid>/<name>``); on success the data file is
    named as rosbag2 names it (``<name>_0.mcap``) and the bag moves into place
    (an old one is replaced only then); on any failure, an interrupt
    included, the temporary goes and an old output is left as it was.
    """

    def __init__(self, output: str | Path, *, overwrite: bool, inputs: tuple[Path, ...] = ()) -> None:
        output = Path(output).expanduser()
        if output.name in ("", ".", ".."):
            raise BagError(f"output {output} names no bag directory; give a new directory name")
        resolved = output.resolve()
        for source in inputs:
            source = Path(source).expanduser().resolve()
            if resolved == source:
                raise BagError(f"output {output} is the input bag; choose another output path")
            if source in resolved.parents:
                raise BagError(f"output {output} lies inside the input bag {source}; choose a path outside it")
            if resolved in source.parents:
                raise BagError(f"output {output} contains the input bag {source}; choose another output path")
        if output.exists() or output.is_symlink():
            if not overwrite:
                raise BagError(f"output {output} exists; pass --overwrite to replace it")
            if not is_bag_directory(output):
                raise BagError(f"output {output} exists and is not a bag; refusing to replace it")
        parent = output.parent
        if not parent.is_dir():
            raise BagError(f"output directory {parent} does not exist")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise BagError(f"output directory {parent} is not writable")
        self.output = output
        self._partial = parent / f".{output.name}.rfsea-partial-{os.getpid()}"
        self.path = self._partial / output.name

    def __enter__(self) -> Path:
        _remove_stale_partials(self.output)
        if self._partial.exists():
            shutil.rmtree(self._partial)
        try:
            self._partial.mkdir()
        except OSError as err:
            raise BagError(f"cannot write in {self.output.parent}: {err.strerror}") from err
        return self.path

    def __exit__(self, exc_type: Any, exc: Any, traceback: Any) -> None:
        try:
            if exc_type is None:
                _name_data_files_as_rosbag2(self.path)
                self._move_into_place()
        finally:
            if self._partial.exists():
                shutil.rmtree(self._partial, ignore_errors=True)

    def _move_into_place(self) -> None:
        output = self.output
        if output.exists() or output.is_symlink():
            old = output.parent / f".{output.name}.rfsea-old-{os.getpid()}"
            if old.exists():
                shutil.rmtree(old)
            output.rename(old)
            self.path.rename(output)
            shutil.rmtree(old) if old.is_dir() else old.unlink()
        else:
            self.path.rename(output)


def _remove_stale_partials(output: Path) -> None:
    """Temporaries of earlier runs on this output whose process is gone (killed with -9)."""
    for entry in output.parent.glob(f".{output.name}.rfsea-partial-*"):
        pid = entry.name.rsplit("-", 1)[-1]
        if pid.isdigit() and int(pid) != os.getpid() and not _process_alive(int(pid)):
            shutil.rmtree(entry, ignore_errors=True)


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _name_data_files_as_rosbag2(bag: Path) -> None:
    """``<name>.mcap`` (what rosbags writes) -> ``<name>_0.mcap`` (what rosbag2 writes), metadata too."""
    metadata = bag / "metadata.yaml"
    text = metadata.read_text(encoding="utf-8")
    for suffix in (".mcap", ".db3"):
        written = bag / f"{bag.name}{suffix}"
        if written.exists():
            renamed = f"{bag.name}_0{suffix}"
            written.rename(bag / renamed)
            text = text.replace(f" {written.name}\n", f" {renamed}\n")
    metadata.write_text(text, encoding="utf-8")


class BagWriter:
    """A rosbag2 writer for stage topics, with typed helpers and translated errors."""

    def __init__(self, path: Path, storage: str = "mcap") -> None:
        from rosbags.rosbag2 import Writer, WriterError

        self._writer_error = WriterError
        self.typestore = jazzy_typestore()
        self.types = message_types(self.typestore)
        try:
            self._writer = Writer(path, version=9, storage_plugin=storage_plugin(storage))
            self._writer.open()
        except WriterError as err:
            raise BagError(f"cannot create bag {path}: {err}") from err
        self._connections: dict[str, Any] = {}

    def add_topic(self, topic: str, msgtype: str, *, typestore: Any = None, qos: Any = ()) -> None:
        try:
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=typestore or self.typestore, offered_qos_profiles=qos)
        except self._writer_error as err:
            raise BagError(f"cannot add topic {topic}: {err}") from err

    def has_topic(self, topic: str) -> bool:
        return topic in self._connections

    def write(self, topic: str, timestamp_ns: int, msg: Any) -> None:
        msgtype = self._connections[topic].msgtype
        self._writer.write(self._connections[topic], timestamp_ns,
                           self.typestore.serialize_cdr(msg, msgtype))

    def write_raw(self, topic: str, timestamp_ns: int, rawdata: bytes | memoryview) -> None:
        self._writer.write(self._connections[topic], timestamp_ns, rawdata)

    def close(self) -> None:
        self._writer.close()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def iterate_raw(path: str | Path) -> Iterator[tuple[Any, int, bytes]]:
    """Every message of a bag as (connection, log time ns, raw CDR), in time order."""
    reader = open_reader(path)
    try:
        yield from reader.messages()
    finally:
        reader.close()


def reader_connections(path: str | Path) -> tuple[list[Any], Any]:
    """The connections of a bag and the reader's typestore (for copying topics)."""
    reader = open_reader(path)
    try:
        return list(reader.connections), reader.typestore
    finally:
        reader.close()
