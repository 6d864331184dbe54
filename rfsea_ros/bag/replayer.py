"""``rfsea replay``: run an estimator over a recorded bag, offline.

Reads ``/stage/<a>/joint_states`` of each axis present, estimates the external
force with any observer of :data:`rfsea_core.OBSERVER_KINDS` (the smoother
included, since the whole record is there), and writes a new bag with every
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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

import rfsea_core
from rfsea_core.errors import InputError, ParameterError
from rfsea_core.evaluation import SETTLE_S
from rfsea_ros.bag.errors import BagError

from ..contract import Topics
from ..messages import force_vector, make_wrench_stamped
from .progress import Reporter, silent
from .reader import (
    AxisRecord,
    StageBag,
    iterate_raw,
    read_stage_bag,
    reader_connections,
    stage_axes,
)
from .writer import BagOutput, BagWriter, storage_plugin

WRENCH = "geometry_msgs/msg/WrenchStamped"


@dataclass
class AxisEstimate:
    """One axis's estimates, per input joint state: what to write, and whether to write it."""

    axis: str
    record: AxisRecord
    external_force: NDArray[np.float64]
    spring_force: NDArray[np.float64]
    written: NDArray[np.bool_]
    dt: float
    observer: str
    rejected: dict[str, int] = field(default_factory=dict)
    jumps: list[str] = field(default_factory=list)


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
            silent = int(est.record.size - est.written.sum())
            lines.append(
                f"{axis:<6}{est.record.size:>9}{sum(est.rejected.values()):>10}{silent:>11}"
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


def nominal_interval(stamps_ns: NDArray[np.int64]) -> float:
    """Median sample interval in seconds (rounded to 1 us)."""
    if stamps_ns.size < 2:
        raise InputError("need at least two joint states to know the sample interval")
    median = float(np.median(np.diff(stamps_ns)))
    return max(round(median / 1000.0), 1) * 1e-6


def estimate_axis(
    record: AxisRecord,
    params: rfsea_core.ActuatorParams,
    observer: str,
    settings: Mapping[str, Any] | None = None,
    reset_after_s: float = 0.25,
) -> AxisEstimate:
    """Run an observer over one axis and decide each joint state's outputs (module docstring)."""
    valid = record.valid
    if valid.sum() < 2:
        reasons = ", ".join(f"{k} {v}" for k, v in sorted(record.rejected.items())) or "none"
        raise BagError(
            f"axis {record.axis}: fewer than two usable joint states "
            f"({record.size} messages; rejected: {reasons})"
        )
    stamps = record.stamps_ns[valid]
    dt = nominal_interval(stamps)
    obs = rfsea_core.make_observer(observer, params, dt, **dict(settings or {}))
    detailed = obs.run_detailed(
        record.motor_angle[valid],
        record.spring_deformation[valid],
        record.motor_torque[valid],
        stamps_ns=stamps,
    )
    rejected = dict(record.rejected)
    gated = int((~detailed.accepted).sum())
    if gated:
        rejected["outlier"] = rejected.get("outlier", 0) + gated
    good = np.zeros(record.size, dtype=bool)
    good[np.flatnonzero(valid)[detailed.accepted]] = True
    estimate = np.full(record.size, np.nan)
    estimate[valid] = detailed.force
    spring_all = params.spring_stiffness * record.spring_deformation
    force, spring, written = _outputs(record.stamps_ns, good, estimate, spring_all)
    return AxisEstimate(
        record.axis,
        record,
        force,
        spring,
        written,
        dt,
        observer,
        rejected,
        stamp_jumps(record, int(reset_after_s * 1e9)),
    )


def _outputs(
    stamps: NDArray[np.int64],
    good: NDArray[np.bool_],
    estimate: NDArray[np.float64],
    spring: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """What each joint state writes: its own values if good, else the last good ones.

    Nothing is written before the first good sample or for a stamp not after the last written
    one.
    """
    force_out, spring_out = np.full(stamps.size, np.nan), np.full(stamps.size, np.nan)
    written = np.zeros(stamps.size, dtype=bool)
    last_force = last_spring = math.nan
    last_stamp = None
    for k, (stamp, ok) in enumerate(zip(stamps.tolist(), good.tolist())):
        if ok:
            last_force, last_spring = float(estimate[k]), float(spring[k])
        if math.isnan(last_force) or (last_stamp is not None and stamp <= last_stamp):
            continue
        force_out[k], spring_out[k], written[k] = last_force, last_spring, True
        last_stamp = stamp
    return force_out, spring_out, written


def stamp_jumps(record: AxisRecord, reset_after_ns: int) -> list[str]:
    """Lines naming every jump of an axis's stamps longer than ``reset_after_ns``.

    Jumps forward and back are both named.
    """
    lines = []
    steps = np.diff(record.stamps_ns)
    for k in np.flatnonzero(np.abs(steps) > reset_after_ns).tolist():
        seconds = steps[k] * 1e-9
        if seconds > 0:
            lines.append(
                f"stamps jump forward by {seconds:.3f} s after joint state {k} "
                "(the observer restarted)"
            )
        else:
            later = int((record.stamps_ns[k + 1 :] <= record.stamps_ns[k]).sum())
            lines.append(
                f"stamps jump back by {-seconds:.3f} s after joint state {k}: the {later} joint "
                "states before the previous stamp have no output (two recordings in one bag?)"
            )
    return lines


def combined_slots(estimates: Mapping[str, AxisEstimate]) -> dict[tuple[str, int], int]:
    """Where to write ``/stage/external_force``: after the last written joint state of each stamp.

    Returns ``{(axis, index): stamp_ns}`` for the joint state after which the
    combined message of that stamp is written; it carries each axis's
    estimate at that stamp or the latest one before it.
    """
    last: dict[int, tuple[int, str, int]] = {}
    for axis, est in estimates.items():
        record = est.record
        for k in np.flatnonzero(est.written).tolist():
            stamp, sequence = int(record.stamps_ns[k]), int(record.sequence[k])
            if stamp not in last or sequence > last[stamp][0]:
                last[stamp] = (sequence, axis, k)
    return {(axis, k): stamp for stamp, (_, axis, k) in last.items()}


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
    same namespace.  See the module docstring.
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
    bag = read_stage_bag(input_bag, topics=topics, progress=progress)
    estimates = {
        axis: estimate_axis(record, params[axis], observer, settings)
        for axis, record in bag.records.items()
    }
    with destination as temporary:
        replaced = _write_output(bag, estimates, temporary, storage, progress)
    report = ReplayReport(input_bag, output_bag, observer, estimates, replaced)
    report.errors_against = reference_errors(bag, estimates)
    return report


def _write_output(
    bag: StageBag,
    estimates: Mapping[str, AxisEstimate],
    path: Path,
    storage: str,
    progress: Reporter | None,
) -> list[str]:
    topics = bag.topics
    produced = {topics.external_force(None)}
    for axis in estimates:
        produced |= {topics.external_force(axis), topics.spring_force(axis)}
    connections, input_types = reader_connections(bag.path)
    replaced = sorted({c.topic for c in connections if c.topic in produced})
    slots = combined_slots(estimates)
    at_stamp = {axis: _estimate_at_stamp(est) for axis, est in estimates.items()}
    joint_topics = {topics.joint_states(axis): axis for axis in estimates}
    counters = {axis: 0 for axis in estimates}
    last_combined = -1
    report = (progress or silent)("writing", bag.message_count)
    with BagWriter(path, storage) as writer:
        for connection in connections:
            if connection.topic not in produced and not writer.has_topic(connection.topic):
                qos = getattr(connection.ext, "offered_qos_profiles", ())
                writer.add_topic(
                    connection.topic, connection.msgtype, typestore=input_types, qos=qos
                )
        for topic in sorted(produced):
            writer.add_topic(topic, WRENCH)
        types = writer.types
        written = 0
        for connection, timestamp, rawdata in iterate_raw(bag.path):
            written += 1
            if written % 5000 == 0:
                report.update(written)
            if connection.topic in replaced:
                continue
            writer.write_raw(connection.topic, timestamp, rawdata)
            joint_axis = joint_topics.get(connection.topic)
            if joint_axis is None:
                continue
            axis = joint_axis
            k = counters[axis]
            counters[axis] += 1
            est = estimates[axis]
            if not est.written[k]:
                continue
            stamp = int(est.record.stamps_ns[k])
            writer.write(
                topics.external_force(axis),
                timestamp,
                make_wrench_stamped(types, stamp, force_vector(axis, float(est.external_force[k]))),
            )
            writer.write(
                topics.spring_force(axis),
                timestamp,
                make_wrench_stamped(types, stamp, force_vector(axis, float(est.spring_force[k]))),
            )
            if (axis, k) in slots and stamp > last_combined:
                combined = {a: lookup(stamp) for a, lookup in at_stamp.items()}
                if all(math.isfinite(v) for v in combined.values()):
                    last_combined = stamp
                    writer.write(
                        topics.external_force(None),
                        timestamp,
                        make_wrench_stamped(types, stamp, force_vector(None, 0.0, other=combined)),
                    )
    report.update(bag.message_count)
    report.close()
    return replaced


def _estimate_at_stamp(est: AxisEstimate) -> Any:
    """Stamp -> the axis's written estimate at that stamp or the latest before it (NaN if none)."""
    stamps = est.record.stamps_ns[est.written]  # increasing: see _outputs
    values = est.external_force[est.written]

    def lookup(stamp_ns: int) -> float:
        k = int(np.searchsorted(stamps, stamp_ns, side="right")) - 1
        return float(values[k]) if k >= 0 else float("nan")

    return lookup


def reference_errors(
    bag: StageBag, estimates: Mapping[str, AxisEstimate]
) -> dict[str, dict[str, tuple[float, float, int]]]:
    """RMS of (spring force - reference) and (estimate - reference) per axis.

    References are the load cell (``/stage/<a>/load_cell``) and, in simulated
    bags, the applied force (``/stage/applied_force``), matched by stamp.  The
    first :data:`~rfsea_core.evaluation.SETTLE_S` of each axis (the observer's
    start-up) is left out, as in every RMS figure of the package.
    """
    out: dict[str, dict[str, tuple[float, float, int]]] = {}
    for axis, est in estimates.items():
        settled_from = int(est.record.stamps_ns[0]) + int(SETTLE_S * 1e9)
        for topic, label in (
            (bag.topics.load_cell(axis), "load cell"),
            (bag.topics.applied_force, "applied"),
        ):
            table = bag.references.get(topic)
            if not table:
                continue
            stamps = est.record.stamps_ns.tolist()
            pairs = [
                (k, table[s][axis])
                for k, s in enumerate(stamps)
                if s in table and axis in table[s] and est.written[k] and s >= settled_from
            ]
            if not pairs:
                continue
            index = np.array([k for k, _ in pairs])
            reference = np.array([v for _, v in pairs])
            estimate = est.external_force[index]
            keep = np.isfinite(estimate)
            spring_rms = float(
                np.sqrt(np.mean((est.spring_force[index][keep] - reference[keep]) ** 2))
            )
            estimate_rms = float(np.sqrt(np.mean((estimate[keep] - reference[keep]) ** 2)))
            out.setdefault(axis, {})[label] = (spring_rms, estimate_rms, int(keep.sum()))
    return out
