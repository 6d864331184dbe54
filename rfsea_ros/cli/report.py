"""``rfsea report BAG -o DIR``: the figures and the one-page summary of a (replayed) bag.

One pass over the bag's messages, in bounded memory (:mod:`.report_stats`):
per axis the joint states (the rows), the spring force, the estimates
(``external_force`` and, if recorded, ``external_force_smoothed``) and the
reference: the load cell, or the simulation's applied force where there is
no load cell.  Messages are joined by stamp (the contract stamps every output
with its joint state's stamp; a smoothed estimate arrives up to
:data:`HOLD_S` later); rows leave the join window in stamp order and go, a
chunk at a time, through the statistics and the plot decimators.

Written into DIR (made if missing; an existing report is replaced only with
``--overwrite``, and only if it is one; the input bag is never written):

- ``forces_<a>.png``: reference, spring force and estimates over time, and
  each estimate's error (as the thesis's Figs. 11-18);
- ``gap_<a>.png``: load velocity and acceleration, and the gap between
  reference and spring force against ``Bl v + Ml a`` (eq. 12: the load's
  reaction, which the spring does not feel: ~Bl v in a slow push, ~Ml a in
  a fast one);
- ``lag.png``: each estimate's cross-correlation with the reference and its peak (the lag);
- ``summary.md``: RMS, mean and peak errors per axis and estimate, lags, the gap's explanation.

Without a reference the error figures are left out and the summary says so;
a bag with joint states only gives the spring force (and says to replay it first).
"""

from __future__ import annotations

import math
import os
import shutil
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

import rfsea_core
from rfsea_core.evaluation import SETTLE_S

from ..bag.errors import BagError
from ..bag.progress import Reporter, silent
from ..bag.reader import BagReader, JointRecord, stage_layout, stage_messages
from ..bag.writer import (
    check_parent_writable,
    checked_output_path,
    move_into_place,
    start_partial,
)
from ..contract import AXES, Topics
from .report_stats import (
    CrossCorrelation,
    ErrorStatistics,
    ErrorSummary,
    LagEstimate,
    LoadMotion,
    MinMaxDecimator,
)

#: How long a row waits in the join window for messages with its stamp, s (a smoothed
#: estimate arrives its lag later; the live smoother's lag is at most 1 s).
HOLD_S = 1.5

#: Rows per chunk of the statistics.
CHUNK = 4096

#: Buckets of the plots' min/max decimation (each figure line has at most twice as many).
PLOT_BINS = 2000

#: Largest lag the cross-correlation looks at, s.
MAX_LAG_S = 0.15

#: Low-pass of the load motion and the gap, Hz.
MOTION_CUTOFF_HZ = 20.0

#: The estimates a report knows, their labels and colours (the figures' style, plots.py).
ESTIMATES = {
    "spring": ("spring force Ks*xs", "0.55"),
    "estimate": ("estimate (external_force)", "tab:blue"),
    "smoothed": ("fixed-lag smoothed (external_force_smoothed)", "tab:purple"),
}

#: The columns of a joined row.
ANGLE, DEFORMATION, SPRING, ESTIMATE, SMOOTHED, REFERENCE = range(6)
ROW_COLUMNS = 6

#: The decimated channels of an axis.
CHANNELS = (
    "reference",
    "spring",
    "estimate",
    "smoothed",
    "error_spring",
    "error_estimate",
    "error_smoothed",
    "velocity",
    "acceleration",
    "gap",
    "damping_term",
    "inertia_term",
    "reaction",
)

#: What a report directory may hold (anything else: it is not a report, refuse to replace it).
REPORT_SUFFIXES = (".png", ".md")


# -- the output directory ---------------------------------------------------------------------


class ReportOutput:
    """Where a report goes, checked before any work; written whole or not at all.

    The rules of :class:`rfsea_ros.bag.writer.BagOutput` for a directory of
    figures: not the input bag, not inside it, not containing it (symlinks
    resolved); an existing non-empty directory only with ``overwrite`` and
    only if it holds nothing but a report's files; its parent must exist and
    be writable.  As a context manager it yields a hidden temporary directory
    beside the output that replaces it on success and goes on failure.
    """

    def __init__(
        self, output: str | Path, *, overwrite: bool, inputs: tuple[Path, ...] = ()
    ) -> None:
        output = checked_output_path(output, inputs, "directory")
        if output.exists() or output.is_symlink():
            if not output.is_dir() or output.is_symlink():
                raise BagError(f"output {output} exists and is not a directory")
            entries = list(output.iterdir())
            if entries and not overwrite:
                raise BagError(f"output {output} exists; pass --overwrite to replace it")
            if any(not (e.is_file() and e.name.endswith(REPORT_SUFFIXES)) for e in entries):
                raise BagError(
                    f"output {output} holds other files than a report's; refusing to replace it"
                )
        check_parent_writable(output)
        self.output = output
        self._partial = output.parent / f".{output.name}.rfsea-partial-{os.getpid()}"

    def __enter__(self) -> Path:
        start_partial(self._partial, self.output)
        return self._partial

    def __exit__(self, exc_type: Any, exc: Any, traceback: Any) -> None:
        try:
            if exc_type is None:
                move_into_place(self._partial, self.output)
        finally:
            if self._partial.exists():
                shutil.rmtree(self._partial, ignore_errors=True)


# -- the join ----------------------------------------------------------------------------------


class RowJoin:
    """One axis's messages joined by stamp, released in stamp order after :data:`HOLD_S`.

    The joint states make the rows; a wrench whose stamp has no joint state
    (yet) waits too and is dropped when the window passes it.  Bounded: the
    rows of ``hold_ns`` of stream (and as many orphans).
    """

    def __init__(self, hold_ns: int) -> None:
        self.hold_ns = hold_ns
        self._rows: dict[int, list[float]] = {}
        self._joints: deque[int] = deque()
        self._newest = -1
        self.out_of_order = 0
        self.orphans = 0
        self.since_release = 0  # joint states since the last release

    def _row(self, stamp: int) -> list[float]:
        row = self._rows.get(stamp)
        if row is None:
            row = self._rows[stamp] = [math.nan] * ROW_COLUMNS
        return row

    def joint(self, stamp: int, angle: float, deformation: float) -> None:
        """A joint state: a row."""
        if stamp <= self._newest:
            self.out_of_order += 1
            return
        row = self._row(stamp)
        row[ANGLE], row[DEFORMATION] = angle, deformation
        self._joints.append(stamp)
        self._newest = stamp
        self.since_release += 1

    def value(self, stamp: int, column: int, value: float) -> None:
        """A wrench's value for the row of ``stamp``."""
        if self._joints and stamp < self._joints[0]:
            return  # its row has left already (or never was)
        self._row(stamp)[column] = value

    def release(self, final: bool = False) -> tuple[list[int], list[list[float]]]:
        """The rows older than the window (all with ``final``), oldest first."""
        self.since_release = 0
        stamps: list[int] = []
        rows: list[list[float]] = []
        limit = self._newest - self.hold_ns
        joints, pending = self._joints, self._rows
        while joints and (final or joints[0] < limit):
            stamp = joints.popleft()
            stamps.append(stamp)
            rows.append(pending.pop(stamp))
        if len(pending) > 2 * len(joints) + CHUNK:  # wrenches whose joint state never came
            first = joints[0] if joints else self._newest + 1
            stale = [s for s in pending if s < first]
            for s in stale:
                del pending[s]
            self.orphans += len(stale)
        if final:
            self.orphans += len(pending)
            pending.clear()
        return stamps, rows


# -- the statistics of one axis --------------------------------------------------------------


@dataclass
class AxisReport:
    """Everything the figures and the summary of one axis need (bounded)."""

    axis: str
    params: rfsea_core.ActuatorParams
    present: set[str]  # estimates and reference present in the bag
    reference_name: str | None
    bins: int = PLOT_BINS
    spring_topic: bool = False  # Ks x_s recorded on its topic (else computed from x_s)
    rows: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    first_stamp: int | None = None
    last_stamp: int | None = None
    dt: float | None = None
    decimator: MinMaxDecimator = field(init=False)
    errors: dict[str, ErrorStatistics] = field(init=False)
    correlations: dict[str, CrossCorrelation] = field(init=False)
    gap: ErrorStatistics = field(init=False)
    gap_left: ErrorStatistics = field(init=False)
    gap_left_all: ErrorStatistics = field(init=False)
    damping_term: ErrorStatistics = field(init=False)
    inertia_term: ErrorStatistics = field(init=False)
    motion: LoadMotion | None = None

    def __post_init__(self) -> None:
        self.decimator = MinMaxDecimator(len(CHANNELS), self.bins)
        self.errors = {k: ErrorStatistics() for k in ESTIMATES}
        self.correlations = {}
        for name in ("gap", "gap_left", "gap_left_all", "damping_term", "inertia_term"):
            setattr(self, name, ErrorStatistics())

    @property
    def has_reference(self) -> bool:
        """Whether the bag has a reference force for this axis."""
        return self.reference_name is not None

    def add(self, stamps: list[int], rows: list[list[float]]) -> None:
        """One chunk of joined rows, in stamp order."""
        if not stamps:
            return
        stamp_array = np.asarray(stamps, dtype=np.int64)
        if self.first_stamp is None:
            self.first_stamp = int(stamp_array[0])
        if self.dt is None and stamp_array.size > 1:
            self.dt = float(np.median(np.diff(stamp_array))) * 1e-9
            max_lag = max(1, int(round(MAX_LAG_S / self.dt)))
            self.correlations = {k: CrossCorrelation(max_lag) for k in ESTIMATES}
            self.motion = LoadMotion(self.dt, MOTION_CUTOFF_HZ)
        self.last_stamp = int(stamp_array[-1])
        self.rows += len(stamps)
        data = np.asarray(rows, dtype=float)
        times = (stamp_array - self.first_stamp) * 1e-9
        p = self.params
        if not self.spring_topic:
            data[:, SPRING] = p.spring_stiffness * data[:, DEFORMATION]
        reference = data[:, REFERENCE]
        values = {"spring": data[:, SPRING], "estimate": data[:, ESTIMATE]}
        values["smoothed"] = data[:, SMOOTHED]
        settled = times >= SETTLE_S
        nan = np.full(times.size, np.nan)
        errors = {k: v - reference for k, v in values.items()}
        if self.has_reference:
            for kind, error in errors.items():
                if kind in self.present:
                    self.errors[kind].add(times[settled], error[settled])
                    if kind in self.correlations:
                        self.correlations[kind].add(
                            np.where(settled, reference, np.nan),
                            np.where(settled, values[kind], np.nan),
                        )
        velocity = acceleration = gap = damping = inertia = nan
        if self.motion is not None:
            load_position = data[:, DEFORMATION] + data[:, ANGLE] / p.transmission_ratio
            gap_raw = reference - values["spring"] if self.has_reference else nan
            velocity, acceleration, gap, spring_v, spring_a = self.motion.add(
                times, load_position, gap_raw, data[:, DEFORMATION]
            )
            damping = p.load_damping * velocity
            inertia = p.load_mass * acceleration
            spring_part = p.spring_mass * spring_a + p.spring_damping * spring_v
            if self.has_reference:
                steady = times >= 2 * SETTLE_S  # the filter's start-up too
                self.gap.add(times[steady], gap[steady])
                self.gap_left.add(times[steady], (gap - damping - inertia)[steady])
                self.gap_left_all.add(
                    times[steady], (gap - damping - inertia - spring_part)[steady]
                )
                self.damping_term.add(times[steady], damping[steady])
                self.inertia_term.add(times[steady], inertia[steady])
            else:
                gap = nan
        channels = np.column_stack(
            [
                reference,
                values["spring"],
                values["estimate"],
                values["smoothed"],
                errors["spring"],
                errors["estimate"],
                errors["smoothed"],
                velocity,
                acceleration,
                gap,
                damping,
                inertia,
                damping + inertia,
            ]
        )
        self.decimator.add(times, channels)

    def lags(self) -> dict[str, LagEstimate]:
        """Each present estimate's cross-correlation peak with the reference."""
        out = {}
        for kind, correlation in self.correlations.items():
            if kind in self.present and self.has_reference:
                estimate = correlation.estimate()
                if estimate is not None:
                    out[kind] = estimate
        return out


@dataclass
class Report:
    """What ``rfsea report`` found and wrote: per axis its statistics, and the files."""

    bag: Path
    output: Path
    axes: dict[str, AxisReport]
    files: list[str]
    notes: list[str]

    def error(self, axis: str, kind: str) -> ErrorSummary:
        """RMS/mean/peak error of an estimate on an axis (NaN figures if absent)."""
        return self.axes[axis].errors[kind].summary()


# -- the pass over the bag ---------------------------------------------------------------------


def report(
    bag: str | Path,
    output: str | Path,
    *,
    params: Mapping[str, rfsea_core.ActuatorParams] | None = None,
    params_file: str | Path | None = None,
    topics: Topics | None = None,
    overwrite: bool = False,
    bins: int = PLOT_BINS,
    progress: Reporter = silent,
) -> Report:
    """Read ``bag`` once and write the report into ``output`` (see the module docstring).

    The axes' parameters (Bl, Ml, Ks... for the gap) are ``params``, else those of the axes in
    the bag from ``params_file``, else Table 1.
    """
    bag = Path(bag).expanduser()
    topics = topics or Topics()
    target = ReportOutput(output, overwrite=overwrite, inputs=(bag,))
    with BagReader(bag) as reader:
        layout = stage_layout(reader, topics)
        by_topic = {c.topic: c for c in reader.connections}
        axes = layout.axes
        if params is None:
            params = {a: rfsea_core.load_params(params_file, a) for a in axes}
        routes: dict[str, tuple[str, str, int]] = {}  # topic -> (kind, axis, column)
        reports: dict[str, AxisReport] = {}
        notes: list[str] = []
        applied = topics.applied_force in by_topic
        for axis in axes:
            ns = topics.namespace
            wanted = {
                topics.spring_force(axis): ("spring", SPRING),
                topics.external_force(axis): ("estimate", ESTIMATE),
                f"{ns}/{axis}/external_force_smoothed": ("smoothed", SMOOTHED),
                topics.load_cell(axis): ("load cell", REFERENCE),
            }
            present = set()
            for topic, (kind, column) in wanted.items():
                if topic in by_topic:
                    routes[topic] = (kind, axis, column)
                    present.add(kind)
            reference = None
            if "load cell" in present:
                reference = f"load cell ({topics.load_cell(axis)})"
            elif applied:
                reference = f"applied force ({topics.applied_force})"
            present.discard("load cell")
            spring_topic = "spring" in present
            present.add("spring")
            if axis not in params:
                raise BagError(f"no parameters for axis {axis}")
            reports[axis] = AxisReport(
                axis, params[axis], present, reference, bins, spring_topic=spring_topic
            )
            if "estimate" not in present:
                notes.append(
                    f"axis {axis}: no estimates in the bag (spring force only); run "
                    f"'rfsea replay {bag} -o OUT' and report OUT"
                )
            if reference is None:
                notes.append(
                    f"axis {axis}: no load cell ({topics.load_cell(axis)}) and no applied force: "
                    "no errors, lags or gap figures"
                )
            elif "load cell" not in reference:
                notes.append(f"axis {axis}: no load cell; the reference is the {reference}")
        forces = set(routes) | ({topics.applied_force} if applied else set())
        joins = {a: RowJoin(int(HOLD_S * 1e9)) for a in axes}
        for record in stage_messages(reader, layout.joint_states, forces, progress=progress):
            if isinstance(record, JointRecord):
                axis = record.axis
                if record.rejected is not None:
                    counts = reports[axis].rejected
                    counts[record.rejected] = counts.get(record.rejected, 0) + 1
                    continue
                join = joins[axis]
                join.joint(record.stamp, record.motor_angle, record.spring_deformation)
                if join.since_release >= CHUNK:
                    reports[axis].add(*join.release())
                continue
            topic = record.topic
            if record.rejected is not None:
                axis = routes.get(topic, ("", "?", 0))[1]
                if axis in reports:
                    counts = reports[axis].rejected
                    counts[record.rejected] = counts.get(record.rejected, 0) + 1
                continue
            if topic == topics.applied_force:
                for axis in axes:
                    if "load cell" not in (reports[axis].reference_name or ""):
                        joins[axis].value(record.stamp, REFERENCE, record.force[AXES.index(axis)])
                continue
            kind, axis, column = routes[topic]
            joins[axis].value(record.stamp, column, record.force[AXES.index(axis)])
    for axis in axes:
        stamps, rows = joins[axis].release(final=True)
        reports[axis].add(stamps, rows)
        if joins[axis].out_of_order:
            notes.append(
                f"axis {axis}: {joins[axis].out_of_order} joint states out of order left out"
            )
        if reports[axis].rejected:
            reasons = ", ".join(f"{k} {v}" for k, v in sorted(reports[axis].rejected.items()))
            notes.append(f"axis {axis}: messages rejected: {reasons}")
    with target as directory:
        from .report_figures import write_figures, write_summary

        result = Report(bag, target.output, reports, [], notes)
        result.files = write_figures(result, directory)
        result.files.append(write_summary(result, directory))
    return result
