"""``rfsea replay``: run an estimator over a recorded bag, offline.

Reads ``/stage/<a>/joint_states`` of each axis present, estimates the external
force with any observer of :data:`rfsea_core.OBSERVER_KINDS` (the smoother
included, since the whole record is there, on disk), and writes a new bag with every
input message plus, per input joint state, ``/stage/<a>/external_force`` and
``/stage/<a>/spring_force`` with the same header stamp, and
``/stage/external_force`` once per distinct stamp (see :func:`combined_slots`).

Joint states that cannot be used (NaN or absurd values, missing effort, wrong
names, readings the innovation gate rejects) still get their output messages,
repeating the last good estimate and spring force; before the first good one,
and for stamps that are not after the previous output's (duplicates, out of
order), there is no output.  So no output holds a NaN and every output topic's
stamps increase.  The report counts each kind and names stamp jumps.

Everything that can be checked is checked before the bag is read: the output
path (see :class:`rfsea_ros.bag.writer.BagOutput`), the storage, the parameter
file and the observer settings.

Memory is bounded by a chunk of samples, not by the bag (an hour at 1 kHz on two
axes is 7.2 M joint states): the bag is scanned once into column files in the
output's temporary directory (:func:`~.reader.scan_stage_bag`, :mod:`~.spool`);
each axis's median interval, estimates and outputs are computed from them a
chunk at a time (:func:`estimate_axis`; the smoother's forward pass is kept on
disk and smoothed backwards); the combined topic and the RMS figures merge
stamp-ordered streams; and a second read of the bag copies every message with
the estimates inserted, as raw CDR (:mod:`rfsea_ros.cdr`).  The result is what
one batch ``run`` of the core over the whole arrays gives, exactly.
"""

from __future__ import annotations

import errno
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

import numpy as np
from numpy.typing import NDArray

import rfsea_core
from rfsea_core.errors import InputError, ParameterError
from rfsea_core.evaluation import SETTLE_S
from rfsea_core.fixed_lag import FixedLagSmoother
from rfsea_core.kalman import FORCE, RtsSmoother, smooth_backward
from rfsea_core.observers import run_streaming
from rfsea_ros.bag.errors import BagError

from ..cdr import WrenchStampedEncoder
from ..contract import Topics
from ..messages import force_vector
from . import spool as _spool
from .progress import Reporter, silent
from .reader import AxisScan, BagReader, ScannedBag, scan_stage_bag, stage_axes
from .spool import RecordFile, StepStore
from .writer import BagOutput, BagWriter, storage_plugin

WRENCH = "geometry_msgs/msg/WrenchStamped"

#: The errors of a write that found no room: a full disk, a quota, a file-size limit.
DISK_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


@dataclass
class AxisEstimate:
    """One axis's replay: what was counted, and its outputs on disk (one record per joint state).

    ``outputs`` holds, per input joint state, the stamp, the estimate and the
    spring force to write and whether to write them (:data:`OUTPUT`).
    """

    axis: str
    samples: int
    written: int
    dt: float
    observer: str
    rejected: dict[str, int] = field(default_factory=dict)
    jumps: list[str] = field(default_factory=list)
    outputs: RecordFile | None = field(default=None, repr=False)
    first_stamp: int = 0


@dataclass
class ReplayReport:
    """What a replay did, for the summary table."""

    input: Path
    output: Path
    observer: str
    axes: dict[str, AxisEstimate]
    replaced_topics: list[str] = field(default_factory=list)
    errors_against: dict[str, dict[str, tuple[float, float, int]]] = field(default_factory=dict)

    def table(self) -> str:
        """A plain-text summary of the replay, under 100 columns.

        Samples and rejections per axis, stamp jumps, then the RMS errors of the spring force
        and of the estimate against each reference.
        """
        lines = [
            f"replay (observer {self.observer})",
            f"  input:  {self.input}",
            f"  output: {self.output}",
            f"{'axis':<6}{'samples':>9}{'rejected':>10}{'no output':>11}{'dt [ms]':>9}",
        ]
        for axis, est in self.axes.items():
            silent = est.samples - est.written
            lines.append(
                f"{axis:<6}{est.samples:>9}{sum(est.rejected.values()):>10}{silent:>11}"
                f"{est.dt * 1e3:>9.3f}"
            )
            if est.rejected:
                reasons = ", ".join(f"{k} {v}" for k, v in sorted(est.rejected.items()))
                lines.append(f"      rejected: {reasons} (outputs repeat the last good estimate)")
            for jump in est.jumps:
                lines.append(f"      {jump}")
        rows = []
        for axis, per_axis in self.errors_against.items():
            shared: dict[tuple[float, float, int], list[str]] = {}
            for ref, values in sorted(per_axis.items()):
                shared.setdefault(values, []).append(ref)  # equal figures (a noiseless load
            for values, refs in shared.items():  # cell is the applied force): one row
                rows.append((axis, " = ".join(refs), values))
        if rows:
            lines.append(
                f"{'RMS error [N], after ' + format(SETTLE_S, 'g') + ' s':<30}"
                f"{'spring force':>14}{'estimate':>11}{'samples':>9}"
            )
            for axis, ref, (spring_rms, estimate_rms, count) in rows:
                lines.append(
                    f"{axis + ' vs ' + ref:<30}{spring_rms:>14.3f}{estimate_rms:>11.3f}{count:>9}"
                )
        if self.replaced_topics:
            lines.append("replaced topics already in the input: " + ", ".join(self.replaced_topics))
        return "\n".join(lines)


#: What the replay writes per input joint state (``written`` False: nothing for it).
OUTPUT = np.dtype(
    [
        ("stamp", "<i8"),
        ("force", "<f8"),
        ("spring", "<f8"),
        ("written", "?"),
        ("sequence", "<i8"),
    ]
)

#: Where ``/stage/external_force`` goes: after the joint state ``index`` of an axis, at
#: ``stamp``, with each axis's latest written estimate (x, y) at that stamp.
SLOT = np.dtype([("index", "<i8"), ("stamp", "<i8"), ("x", "<f8"), ("y", "<f8")])


def nominal_interval(stamps_ns: NDArray[np.int64]) -> float:
    """Median sample interval in seconds (rounded to 1 us), of increasing stamps."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    return nominal_interval_of_chunks(lambda: iter([stamps]))


def nominal_interval_of_chunks(chunks: Callable[[], Iterator[NDArray[np.int64]]]) -> float:
    """:func:`nominal_interval` of stamps that come in chunks (``chunks()`` starts them afresh).

    The exact median of the intervals (numpy's: the mean of the two middle ones
    for an even count) in two passes, with memory bounded by the number of
    distinct intervals in microseconds and in nanoseconds within one microsecond,
    not by the count: first the microsecond bins of the two middle intervals,
    then the intervals in those bins.
    """

    def intervals() -> Iterator[NDArray[np.int64]]:
        previous: NDArray[np.int64] = np.zeros(0, dtype=np.int64)
        for chunk in chunks():
            joined = np.concatenate([previous, chunk])
            if joined.size >= 2:
                yield np.diff(joined)
            previous = joined[-1:] if joined.size else previous

    bins: dict[int, int] = {}
    for steps in intervals():
        for value, n in zip(*np.unique(steps // 1000, return_counts=True)):
            bins[int(value)] = bins.get(int(value), 0) + int(n)
    count = sum(bins.values())
    if count < 1:
        raise InputError("need at least two joint states to know the sample interval")
    ranks = ((count - 1) // 2, count // 2)
    wanted: dict[int, int] = {}  # rank -> its bin
    seen = 0
    for value in sorted(bins):
        for rank in ranks:
            if seen <= rank < seen + bins[value]:
                wanted[rank] = value
        seen += bins[value]
    exact: dict[int, int] = {}
    below = {b: sum(n for v, n in bins.items() if v < b) for b in set(wanted.values())}
    for steps in intervals():
        inside = steps[np.isin(steps // 1000, list(below))]
        for value, n in zip(*np.unique(inside, return_counts=True)):
            exact[int(value)] = exact.get(int(value), 0) + int(n)
    middle = []
    for rank in ranks:
        seen = below[wanted[rank]]
        for value in sorted(v for v in exact if v // 1000 == wanted[rank]):
            if rank < seen + exact[value]:
                middle.append(value)
                break
            seen += exact[value]
    median = (float(middle[0]) + float(middle[1])) / 2.0
    return max(round(median / 1000.0), 1) * 1e-6


class _Outputs:
    """What each joint state writes: its own values if good, else the last good ones.

    Nothing is written before the first good sample or for a stamp not after the
    last written one.  Carries its state from one chunk to the next.
    """

    def __init__(self, outputs: RecordFile) -> None:
        self.outputs = outputs
        self.last_force = self.last_spring = math.nan
        self.last_stamp: int | None = None
        self.written = 0

    def add(
        self,
        samples: NDArray[Any],
        good: NDArray[np.bool_],
        estimate: NDArray[np.float64],
        spring: NDArray[np.float64],
    ) -> None:
        """Decide the outputs of one chunk of samples (and keep them)."""
        last_force, last_spring, last_stamp = self.last_force, self.last_spring, self.last_stamp
        append = self.outputs.append
        nan = math.nan
        for stamp, ok, value, spring_force, sequence in zip(
            samples["stamp"].tolist(),
            good.tolist(),
            estimate.tolist(),
            spring.tolist(),
            samples["sequence"].tolist(),
        ):
            if ok:
                last_force, last_spring = value, spring_force
            if last_force != last_force or (last_stamp is not None and stamp <= last_stamp):
                append((stamp, nan, nan, False, sequence))
                continue
            append((stamp, last_force, last_spring, True, sequence))
            last_stamp = stamp
            self.written += 1
        self.last_force, self.last_spring, self.last_stamp = last_force, last_spring, last_stamp


def estimate_axis(
    scan: AxisScan,
    params: rfsea_core.ActuatorParams,
    observer: str,
    settings: Mapping[str, Any] | None,
    spool: Path,
    progress: Reporter | None = None,
    reset_after_s: float = 0.25,
) -> AxisEstimate:
    """Run an observer over one axis's scanned samples, a chunk at a time (module docstring).

    The observer is the core's streaming object, fed chunk after chunk with
    :func:`rfsea_core.observers.run_streaming` (the loop of its batch ``run``):
    the same estimates as one ``run_detailed`` over the whole record.  The
    smoother records its forward pass on disk (:class:`~.spool.StepStore`) and
    runs the backward pass over it, last step first.
    """
    if scan.valid_count < 2:
        reasons = ", ".join(f"{k} {v}" for k, v in sorted(scan.rejected.items())) or "none"
        raise BagError(
            f"axis {scan.axis}: fewer than two usable joint states "
            f"({scan.size} messages; rejected: {reasons})"
        )

    def valid_stamps() -> Iterator[NDArray[np.int64]]:
        for chunk in scan.samples.chunks():
            yield chunk["stamp"][chunk["valid"]]

    dt = nominal_interval_of_chunks(valid_stamps)
    obs = rfsea_core.make_observer(observer, params, dt, **dict(settings or {}))
    smoother = isinstance(obs, RtsSmoother)
    lagged = obs if isinstance(obs, FixedLagSmoother) else None
    two_passes = smoother or lagged is not None
    forward: Any = obs.forward if isinstance(obs, RtsSmoother) else obs
    store = StepStore(spool, f"{scan.axis}.forward", forward.design.n_states) if smoother else None
    emitted = RecordFile(spool / f"{scan.axis}.smoothed", SMOOTHED) if lagged else None
    goods = RecordFile(spool / f"{scan.axis}.good", np.dtype([("good", "?")]))
    outputs = RecordFile(spool / f"{scan.axis}.outputs", OUTPUT)
    decide = _Outputs(outputs)
    report = (progress or silent)(f"estimating {scan.axis}", scan.size * (2 if two_passes else 1))
    done = gated = 0
    forward.reset()
    if smoother:
        forward.recorder = store
    try:
        for chunk in scan.samples.chunks():
            valid = chunk["valid"]
            rows = chunk[valid]
            columns = np.column_stack(
                [rows["motor_angle"], rows["spring_deformation"], rows["motor_torque"]]
            )
            if lagged is not None and emitted is not None:
                accepted, completed = lagged.update_many(columns, rows["stamp"])
                _append_smoothed(emitted, completed)
            else:
                record = run_streaming(
                    forward.update, columns, rows["stamp"], lambda: forward.estimate_std
                )
                accepted = record.accepted
            gated += int((~accepted).sum())
            good = np.zeros(chunk.size, dtype=bool)
            good[np.flatnonzero(valid)[accepted]] = True
            if two_passes:
                goods.extend(good.view([("good", "?")]))
            else:
                estimate = np.full(chunk.size, np.nan)
                estimate[valid] = record.force
                decide.add(
                    chunk, good, estimate, params.spring_stiffness * chunk["spring_deformation"]
                )
            done += chunk.size
            report.update(done)
        if lagged is not None and emitted is not None:  # the end: the pending samples'
            _append_smoothed(emitted, lagged.flush())
    finally:
        if smoother:
            forward.recorder = None
    smoothed = None
    if store is not None:
        smoothed = _smooth_on_disk(forward, store, spool / f"{scan.axis}.smoothed")
    elif emitted is not None:
        smoothed = emitted
    if smoothed is not None:
        # every accepted sample has one smoothed estimate, in order; a rejected one repeats
        # the previous estimate (as the core's batch run_detailed)
        offset = 0
        for chunk, good_chunk in zip(scan.samples.chunks(), goods.chunks()):
            good = good_chunk["good"]
            estimate = np.full(chunk.size, np.nan)
            taken = int(good.sum())
            estimate[good] = smoothed.read(offset, offset + taken)["force"]
            offset += taken
            decide.add(chunk, good, estimate, params.spring_stiffness * chunk["spring_deformation"])
            done += chunk.size
            report.update(done)
        smoothed.close()
    if store is not None:
        store.close()
    goods.close()
    report.close()
    outputs.flush()
    rejected = dict(scan.rejected)
    if gated:
        rejected["outlier"] = rejected.get("outlier", 0) + gated
    return AxisEstimate(
        scan.axis,
        scan.size,
        decide.written,
        dt,
        observer,
        rejected,
        stamp_jumps(scan),
        outputs,
        scan.first_stamp(),
    )


#: A smoothed estimate on disk.
SMOOTHED = np.dtype([("force", "<f8")])


def _append_smoothed(emitted: RecordFile, estimates: list[Any]) -> None:
    for estimate in estimates:
        emitted.append((estimate.force,))


def _smooth_on_disk(forward: Any, store: StepStore, path: Path) -> RecordFile:
    """The smoothed force of every recorded step, in forward order, in a file.

    The backward pass reads the steps last first and yields the states last
    first; they are written back to their places a chunk at a time.
    """
    smoothed = RecordFile(path, SMOOTHED)
    end = len(store)
    block: list[float] = []
    for state in smooth_backward(forward, store.backward()):
        block.append(float(state[FORCE]))
        if len(block) == _spool.CHUNK:
            smoothed.write_at(end - len(block), np.array(block[::-1]).view([("force", "<f8")]))
            end -= len(block)
            block = []
    if block:
        smoothed.write_at(end - len(block), np.array(block[::-1]).view([("force", "<f8")]))
    return smoothed


def stamp_jumps(scan: AxisScan) -> list[str]:
    """Lines naming every jump of an axis's stamps longer than the reset interval.

    Jumps forward and back are both named.
    """
    lines = []
    for k, step in scan.jump_steps:
        seconds = step * 1e-9
        if seconds > 0:
            lines.append(
                f"stamps jump forward by {seconds:.3f} s after joint state {k} "
                "(the observer restarted)"
            )
        else:
            stamp = int(scan.samples.read(k, k + 1)["stamp"][0])
            later = sum(
                int((chunk["stamp"] <= stamp).sum()) for chunk in _chunks_from(scan.samples, k + 1)
            )
            lines.append(
                f"stamps jump back by {-seconds:.3f} s after joint state {k}: the {later} joint "
                "states before the previous stamp have no output (two recordings in one bag?)"
            )
    return lines


def _chunks_from(table: RecordFile, start: int) -> Iterator[NDArray[Any]]:
    size = _spool.CHUNK
    for first in range(start, len(table), size):
        yield table.read(first, first + size)


def _written_rows(est: AxisEstimate) -> Iterator[tuple[int, int, int, float, float]]:
    """(stamp, sequence, index, estimate, spring force) of each written joint state of an axis."""
    assert est.outputs is not None
    index = 0
    for chunk in est.outputs.chunks():
        written = np.flatnonzero(chunk["written"])
        yield from zip(
            chunk["stamp"][written].tolist(),
            chunk["sequence"][written].tolist(),
            (written + index).tolist(),
            chunk["force"][written].tolist(),
            chunk["spring"][written].tolist(),
        )
        index += chunk.size


def combined_slots(
    estimates: Mapping[str, AxisEstimate], spool: Path, progress: Reporter | None = None
) -> dict[str, RecordFile]:
    """Where to write ``/stage/external_force``: after the last written joint state of each stamp.

    Returns per axis the :data:`SLOT` records (in the axis's order) of the
    joint states after which the combined message of their stamp is written;
    it carries each axis's estimate at that stamp or the latest one before it.
    Each axis's written stamps increase (see :class:`_Outputs`), so the axes
    merge by stamp like sorted lists, holding one row of each.
    """
    slots = {axis: RecordFile(spool / f"{axis}.slots", SLOT) for axis in estimates}
    streams = {axis: _written_rows(est) for axis, est in estimates.items()}
    heads = {axis: next(stream, None) for axis, stream in streams.items()}
    latest = {axis: math.nan for axis in estimates}
    report = (progress or silent)("combining", sum(est.written for est in estimates.values()))
    done = next_report = 0
    while True:
        current = [head for head in heads.values() if head is not None]
        if not current:
            break
        if done >= next_report:
            report.update(done)
            next_report = done + 4096
        stamp = min(head[0] for head in current)
        last_axis, last_row = "", (0, -1, 0, 0.0, 0.0)
        for axis, head in heads.items():
            if head is not None and head[0] == stamp:
                latest[axis] = head[3]
                done += 1
                if head[1] > last_row[1]:
                    last_axis, last_row = axis, head
                heads[axis] = next(streams[axis], None)
        x, y, _ = force_vector(None, 0.0, other=latest)
        slots[last_axis].append((last_row[2], stamp, x, y))
    report.update(done)
    report.close()
    for table in slots.values():
        table.flush()
    return slots


class _Cursor:
    """The rows of a record file one at a time, as tuples, read a chunk at a time."""

    def __init__(self, table: RecordFile) -> None:
        self._rows: Iterator[tuple[Any, ...]] = (
            row for chunk in table.chunks() for row in chunk.tolist()
        )
        self.head: tuple[Any, ...] | None = next(self._rows, None)

    def next(self) -> tuple[Any, ...]:
        """The current row; the cursor moves to the next."""
        row = self.head
        assert row is not None
        self.head = next(self._rows, None)
        return row


def replay(
    input_bag: str | Path,
    output_bag: str | Path,
    *,
    observer: str = "kalman",
    params_file: str | Path | None = None,
    settings: Mapping[str, Any] | None = None,
    overwrite: bool = False,
    storage: str = "mcap",
    topics: Topics | None = None,
    progress: Reporter | None = None,
) -> ReplayReport:
    """Estimate the external force over a bag and write the result bag.

    ``topics`` names the bag's topics where they are not the contract's
    (:class:`rfsea_ros.contract.Topics`); the outputs are written under the
    same namespace.  See the module docstring.  An error of the system while
    writing (a full disk) is a :class:`BagError` naming the output, and leaves
    nothing behind.
    """
    input_bag, output_bag = Path(input_bag).expanduser(), Path(output_bag).expanduser()
    if observer not in rfsea_core.OBSERVER_KINDS:
        raise ParameterError(
            f"unknown observer {observer!r}; choose one of {', '.join(rfsea_core.OBSERVER_KINDS)}"
        )
    destination = BagOutput(output_bag, overwrite=overwrite, inputs=(input_bag,))
    storage_plugin(storage)
    axes = stage_axes(input_bag, topics)
    params = {axis: rfsea_core.load_params(params_file, axis) for axis in axes}
    for axis in axes:  # the settings, checked with the default interval before the bag is read
        rfsea_core.make_observer(observer, params[axis], 1e-3, **dict(settings or {}))
    try:
        with destination as temporary:
            spool = temporary.parent / "spool"
            spool.mkdir()
            bag = scan_stage_bag(input_bag, spool, topics=topics, progress=progress)
            try:
                estimates = {
                    axis: estimate_axis(scan, params[axis], observer, settings, spool, progress)
                    for axis, scan in bag.axes.items()
                }
                slots = combined_slots(estimates, spool, progress)
                replaced = _write_output(bag, estimates, slots, temporary, storage, progress)
                errors = reference_errors(bag, estimates)
            finally:
                bag.close()
    except OSError as err:
        if err.errno not in DISK_FULL:
            raise  # the command line says it in one line, with the file it concerns
        raise BagError(
            f"cannot write {output_bag}: {err.strerror or err}; nothing was written"
            + (", the old output is as it was" if overwrite and output_bag.exists() else "")
        ) from err
    for est in estimates.values():
        est.outputs = None  # its file went with the temporary directory
    report = ReplayReport(input_bag, output_bag, observer, estimates, replaced)
    report.errors_against = errors
    return report


def _write_output(
    bag: ScannedBag,
    estimates: Mapping[str, AxisEstimate],
    slots: Mapping[str, RecordFile],
    path: Path,
    storage: str,
    progress: Reporter | None,
) -> list[str]:
    """Every input message, each written joint state's outputs after it, in the input's order."""
    topics = bag.topics
    produced = {topics.external_force(None)}
    for axis in estimates:
        produced |= {topics.external_force(axis), topics.spring_force(axis)}
    encoder = WrenchStampedEncoder()
    with BagReader(bag.path) as reader:
        connections = reader.connections
        replaced = sorted({c.topic for c in connections if c.topic in produced})
        joint_topics = {topics.joint_states(axis): axis for axis in estimates}
        outputs = {axis: _Cursor(est.outputs) for axis, est in estimates.items() if est.outputs}
        slot_cursors = {axis: _Cursor(table) for axis, table in slots.items()}
        counters = {axis: 0 for axis in estimates}
        estimate_topics = {axis: topics.external_force(axis) for axis in estimates}
        spring_topics = {axis: topics.spring_force(axis) for axis in estimates}
        combined_topic = topics.external_force(None)
        last_combined = -1
        with BagWriter(path, storage) as writer:
            for connection in connections:
                if connection.topic not in produced and not writer.has_topic(connection.topic):
                    qos = getattr(connection.ext, "offered_qos_profiles", ())
                    writer.add_topic(
                        connection.topic, connection.msgtype, typestore=reader.typestore, qos=qos
                    )
            for topic in sorted(produced):
                writer.add_topic(topic, WRENCH)
            write = writer.write_raw
            for connection, timestamp, rawdata in reader.messages(
                progress=progress, label="writing"
            ):
                topic = connection.topic
                if topic in replaced:
                    continue
                write(topic, timestamp, rawdata)
                joint_axis = joint_topics.get(topic)
                if joint_axis is None:
                    continue
                axis = joint_axis
                k = counters[axis]
                counters[axis] = k + 1
                stamp, force, spring, written, _ = outputs[axis].next()
                if not written:
                    continue
                write(
                    estimate_topics[axis],
                    timestamp,
                    encoder.encode(stamp, *force_vector(axis, force)),
                )
                write(
                    spring_topics[axis],
                    timestamp,
                    encoder.encode(stamp, *force_vector(axis, spring)),
                )
                slot = slot_cursors[axis].head
                if slot is not None and slot[0] == k:
                    slot_cursors[axis].next()
                    _, _, x, y = slot
                    if stamp > last_combined and math.isfinite(x) and math.isfinite(y):
                        last_combined = stamp
                        write(combined_topic, timestamp, encoder.encode(stamp, x, y))
    return replaced


def _reference_table(table: RecordFile) -> Iterator[tuple[int, float, float]]:
    """(stamp, x, y) of a reference topic by increasing stamp, the last message of a stamp.

    Recorded references come in stamp order and are streamed; the rare bag whose
    reference stamps go back is sorted in memory (its stamps and forces only).
    """
    ordered = True
    previous = None
    for chunk in table.chunks():
        stamps = chunk["stamp"]
        if stamps.size and (
            (previous is not None and stamps[0] < previous) or bool((np.diff(stamps) < 0).any())
        ):
            ordered = False
            break
        if stamps.size:
            previous = int(stamps[-1])
    if ordered:
        rows: Iterator[tuple[int, float, float]] = (
            row for chunk in table.chunks() for row in chunk.tolist()
        )
    else:
        everything = table.read(0, len(table))
        order = np.argsort(everything["stamp"], kind="stable")
        rows = iter(everything[order].tolist())
    head = next(rows, None)
    while head is not None:
        following = next(rows, None)
        if following is None or following[0] != head[0]:
            yield head
        head = following


def reference_errors(
    bag: ScannedBag, estimates: Mapping[str, AxisEstimate]
) -> dict[str, dict[str, tuple[float, float, int]]]:
    """RMS of (spring force - reference) and (estimate - reference) per axis.

    References are the load cell (``/stage/<a>/load_cell``) and, in simulated
    bags, the applied force (``/stage/applied_force``), matched by stamp.  The
    first :data:`~rfsea_core.evaluation.SETTLE_S` of each axis (the observer's
    start-up) is left out, as in every RMS figure of the package.  Each axis's
    written stamps increase, and so do the references' (:func:`_reference_table`):
    the two are merged, holding one row of each.
    """
    out: dict[str, dict[str, tuple[float, float, int]]] = {}
    for axis, est in estimates.items():
        settled_from = est.first_stamp + int(SETTLE_S * 1e9)
        for topic, label in (
            (bag.topics.load_cell(axis), "load cell"),
            (bag.topics.applied_force, "applied"),
        ):
            table = bag.references.get(topic)
            if table is None or not len(table):
                continue
            component = 1 if axis == "x" else 2
            spring_sum = estimate_sum = 0.0
            count = 0
            references = _reference_table(table)
            reference = next(references, None)
            for stamp, _, _, force, spring in _written_rows(est):
                while reference is not None and reference[0] < stamp:
                    reference = next(references, None)
                if reference is None:
                    break
                if reference[0] != stamp or stamp < settled_from or not math.isfinite(force):
                    continue
                value = reference[component]
                spring_sum += (spring - value) ** 2
                estimate_sum += (force - value) ** 2
                count += 1
            if count:
                out.setdefault(axis, {})[label] = (
                    math.sqrt(spring_sum / count),
                    math.sqrt(estimate_sum / count),
                    count,
                )
    return out
