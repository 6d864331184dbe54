"""``rfsea identify`` and ``rfsea tune``: a stage's parameters and observer from its own bags.

``identify`` reads a bag with the motor-torque moving the drive, load free
(the calibration excitation, a multisine of any period, a chirp, PRBS),
estimates the frequency responses, fits Jm, Bm, Ml, Bl, Ms, Bs, Ks
(:mod:`rfsea_core.identification`: periodic estimates for a periodic
torque; windowed ones refined by a time-domain fit otherwise), checks the
fit in the time domain, and writes a parameter file in the contract's
layout, a table and a figure.  ``tune`` picks the default observer's
``force_bandwidth_hz`` from a bag with a load cell and an external force.
"""

from __future__ import annotations

import math
import os
import tempfile
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

import rfsea_core
from rfsea_core import identification as ident
from rfsea_core.command_guard import DriveLimits
from rfsea_core.errors import InputError, ParameterError, RfseaError
from rfsea_core.kalman import DEFAULT_FORCE_BANDWIDTH_HZ
from rfsea_core.params import PARAMETER_DOCS, ActuatorParams, read_parameter_file

from ..bag.reader import AxisRecord, StageBag, read_stage_bag
from ..contract import Topics

#: Thesis symbols accepted by ``--fix`` besides the parameter names.
FIX_ALIASES = {symbol.lower(): name for name, symbol in ident.SYMBOLS.items()}

#: Largest share of the samples that may be missing (lost or rejected) before a bag is refused.
MAX_MISSING_SHARE = 0.005
#: Longest run of missing samples that is filled in (linear encoders, held torque).
MAX_GAP_SAMPLES = 5


@dataclass(frozen=True)
class UniformRecord:
    """One axis of a bag on a uniform time grid, SI units."""

    axis: str
    dt: float
    motor_torque: NDArray[np.float64]
    motor_angle: NDArray[np.float64]
    spring_deformation: NDArray[np.float64]
    load_cell: NDArray[np.float64] | None
    filled: int


def parse_fixed(values: Sequence[str]) -> dict[str, float]:
    """``--fix NAME=VALUE`` options as {parameter name: value}; names or thesis symbols."""
    fixed: dict[str, float] = {}
    for text in values:
        name, equals, number = text.partition("=")
        name = name.strip()
        name = FIX_ALIASES.get(name.lower(), name)
        if not equals or name not in ident.IDENTIFIED:
            raise ParameterError(
                f"--fix takes NAME=VALUE with NAME one of {', '.join(ident.IDENTIFIED)} "
                f"(or {', '.join(ident.SYMBOLS.values())}), got {text!r}"
            )
        try:
            value = float(number)
        except ValueError:
            raise ParameterError(f"--fix {name}: {number!r} is not a number") from None
        if not (math.isfinite(value) and value > 0.0):
            raise ParameterError(f"--fix {name}: the value must be > 0, got {number!r}")
        fixed[name] = value
    return fixed


def uniform_record(bag: StageBag, axis: str) -> UniformRecord:
    """An axis's joint states (and load cell) on the uniform grid of its sample interval.

    Short runs of lost or rejected samples (up to :data:`MAX_GAP_SAMPLES`) are
    filled (encoders linearly, torque held); more refuses the bag, since the
    frequency responses need a uniform record.
    """
    record: AxisRecord = bag.records[axis]
    valid = record.valid
    stamps = record.stamps_ns[valid]
    if stamps.size < 10:
        raise InputError(
            f"axis {axis}: {stamps.size} usable joint states; a calibration needs more"
        )
    steps = np.diff(stamps)
    dt_ns = int(np.median(steps))
    if dt_ns <= 0:
        raise InputError(f"axis {axis}: the joint states' stamps do not increase")
    index = np.rint((stamps - stamps[0]) / dt_ns).astype(np.int64)
    if np.any(np.abs((stamps - stamps[0]) - index * dt_ns) > 0.25 * dt_ns):
        raise InputError(
            f"axis {axis}: the joint states are not sampled at a fixed interval "
            f"({dt_ns * 1e-6:g} ms); identification needs a uniformly sampled record"
        )
    count = int(index[-1]) + 1
    missing = count - index.size
    gaps = np.diff(index) - 1
    if missing > MAX_MISSING_SHARE * count or (gaps.size and int(gaps.max()) > MAX_GAP_SAMPLES):
        raise InputError(
            f"axis {axis}: {missing} of {count} samples are missing (longest gap "
            f"{int(gaps.max()) if gaps.size else 0} samples); record the calibration without "
            "losses (the drivers' joint states straight into the bag)"
        )
    grid = np.arange(count)
    angle = np.interp(grid, index, record.motor_angle[valid])
    deformation = np.interp(grid, index, record.spring_deformation[valid])
    held = np.searchsorted(index, grid, side="right") - 1
    torque = record.motor_torque[valid][held]
    load_cell = None
    reference = bag.references.get(bag.topics.load_cell(axis))
    if reference:
        forces = np.array(
            [reference.get(int(stamp), {}).get(axis, np.nan) for stamp in stamps], dtype=float
        )
        if np.all(np.isfinite(forces)):
            load_cell = np.interp(grid, index, forces)
    return UniformRecord(axis, dt_ns * 1e-9, torque, angle, deformation, load_cell, int(missing))


@dataclass(frozen=True)
class AxisIdentification:
    """Everything ``rfsea identify`` found for one axis."""

    axis: str
    record: UniformRecord
    response: ident.FrequencyResponse
    result: ident.Identification
    nominal: ActuatorParams
    check: ident.TimeDomainCheck
    nominal_check: ident.TimeDomainCheck


def identify_axis(
    record: UniformRecord,
    nominal: ActuatorParams,
    *,
    fixed: Mapping[str, float],
    travel_m: float,
    period_s: float,
    fade_in_s: float,
) -> AxisIdentification:
    """Check a record, identify it (:func:`~rfsea_core.identification.identify_record`), check.

    A periodic record (the calibration excitation, or a multisine of any
    period) is fitted to its periodic frequency responses; any other (a chirp,
    PRBS, an experiment with the drive moving) to windowed estimates, refined
    by the time-domain fit.  The fit is then checked in the time domain.

    Raises
    ------
    InputError
        Clipped torque, a travel hit, too short a record or too little
        excitation, with what to change in the run (or what is missing).
    """
    try:
        ident.check_calibration_record(
            record.motor_torque,
            record.motor_angle,
            record.spring_deformation,
            nominal.transmission_ratio,
            travel_m=travel_m,
        )
        found = ident.identify_record(
            record.motor_torque,
            record.motor_angle,
            record.spring_deformation,
            record.dt,
            nominal,
            fixed,
            period_s=period_s,
            fade_in_s=fade_in_s,
        )
    except InputError as err:
        # what is missing, and for a run that is no calibration run, what it is
        not_calibration = not_a_calibration_run(record)
        if not not_calibration:
            raise
        # advice on a calibration excitation's amplitude is no advice for another run
        missing = str(err).split("; raise the excitation")[0]
        raise InputError(f"{missing}; {not_calibration}") from None
    response, result, settle = found.response, found.result, found.settle_s
    arguments = (record.motor_torque, record.motor_angle, record.spring_deformation, record.dt)
    check = ident.time_domain_check(result.params, *arguments, settle_s=settle)
    nominal_check = ident.time_domain_check(nominal, *arguments, settle_s=settle)
    return AxisIdentification(record.axis, record, response, result, nominal, check, nominal_check)


#: Peak load-cell force, N, above which the load was not free (a hand, a spring, a stop held it).
FREE_LOAD_MAX_N = 5.0
#: Share of the torque's power in its :data:`TONE_BINS` strongest spectral lines that makes it
#: one tone (a drive such as the thesis's 2 A at 8 Hz), not a broadband excitation.
SINGLE_TONE_SHARE = 0.9
TONE_BINS = 8


def not_a_calibration_run(record: UniformRecord) -> str | None:
    """Why ``record`` is no calibration run (a held load, a one-tone or no torque), or None.

    A calibration run (motor-torque excitation over a band, load free) is what
    identification needs; a multisine, a chirp or a PRBS spreads its power
    over many lines, a drive such as the thesis's 2 A at 8 Hz puts it in one.
    """
    reasons = []
    if record.load_cell is not None and record.load_cell.size:
        peak = float(np.max(np.abs(record.load_cell)))
        if peak > FREE_LOAD_MAX_N:
            reasons.append(f"its load cell reads up to {peak:.0f} N, so the load was not free")
    torque = record.motor_torque - np.mean(record.motor_torque)
    if not np.any(torque):
        reasons.append("its motor torque is constant")
    else:
        power = np.abs(np.fft.rfft(torque * np.hanning(torque.size))) ** 2
        strongest = np.sort(power)[::-1][:TONE_BINS]
        if float(np.sum(strongest)) >= SINGLE_TONE_SHARE * float(np.sum(power)):
            frequency = float(np.argmax(power)) / (torque.size * record.dt)
            reasons.append(
                f"its motor torque is one tone ({frequency:.3g} Hz, a drive), no broadband "
                "excitation"
            )
    if not reasons:
        return None
    return (
        "this is not a calibration run: "
        + " and ".join(reasons)
        + "; identification needs the motor torque excited over a band with the load free "
        "(rfsea simulate calibration, or torque_profile -p excitation:=calibration on the stage)"
    )


def measured_response(
    record: UniformRecord, *, period_s: float, fade_in_s: float
) -> ident.FrequencyResponse:
    """The frequency responses of a record as identify measures them (``rfsea analyze --bag``).

    Periodic estimates if the torque repeats every ``period_s`` (or another
    period found in it), else windowed ones.
    """
    u = record.motor_torque
    period: float | None = period_s
    if not ident.is_periodic(u, record.dt, period_s, fade_in_s + period_s):
        period = ident.detect_period(u, record.dt, settle_s=fade_in_s)
    arguments = (u, record.motor_angle, record.spring_deformation, record.dt)
    if period is None:
        return ident.windowed_frequency_response(*arguments)
    return ident.estimate_frequency_response(
        *arguments, segment_s=period, settle_s=fade_in_s + period
    )


def identification_table(found: AxisIdentification) -> str:
    """The identified values with their uncertainty and Table 1's, as text."""
    table1 = ActuatorParams()
    result = found.result
    response = found.response
    band = f"{response.frequencies_hz[0]:g}-{response.frequencies_hz[-1]:g} Hz"
    if result.method == "time-domain fit":
        how = (
            f"not periodic: windowed estimates ({result.lines} coherent lines {band}, "
            f"{response.segments} Hann windows) refined by a time-domain fit of both encoders, "
            f"residual RMS {result.residual_rms:.2f} of their noise"
        )
    else:
        how = (
            f"periodic: {result.lines} lines {band}, {response.segments} periods averaged, "
            f"weighted residual RMS {result.residual_rms:.2f}"
        )
    lines = [
        f"axis {found.axis}: {how}",
        f"{'parameter':<18}{'':>4}{'identified':>13}{'+- 1 sigma':>13}{'(%)':>9}"
        f"{'Table 1':>13}  unit",
    ]
    lines.append("-" * (len(lines[1]) + 10))
    for name in ident.IDENTIFIED:
        value = getattr(result.params, name)
        std = result.std[name]
        if name in result.fixed:
            spread, percent = "fixed", ""
        else:
            spread, percent = f"{std:.3g}", f"{100 * std / value:.3f}"
        unit = PARAMETER_DOCS[name].rsplit(", ", 1)[-1]
        lines.append(
            f"{name:<18}{ident.SYMBOLS[name]:>4}{value:>13.6g}{spread:>13}{percent:>9}"
            f"{getattr(table1, name):>13.6g}  {unit}"
        )
    lines.append(
        f"given: Nm = {result.params.transmission_ratio:g} rad/m, the torque scale of the "
        f"recorded effort (Kt = {result.params.torque_constant:g} N m/A): a Kt off by a factor "
        "k puts every value off by the same factor"
    )
    c, n = found.check, found.nominal_check
    lines.append(
        "time-domain check (the bag's torque through the model, fit % of the encoders): "
        f"identified motor angle {c.motor_angle_fit:.1f} %, spring deformation "
        f"{c.spring_deformation_fit:.1f} %; with the starting parameters {n.motor_angle_fit:.1f} "
        f"% and {n.spring_deformation_fit:.1f} %"
    )
    if c.motor_angle_fit < 90.0 or c.spring_deformation_fit < 80.0:
        lines.append(
            "warning: the fitted model reproduces the encoders poorly: the stage may hold "
            "dynamics the model lacks (friction, backlash, a second mode); look at the figure"
        )
    return "\n".join(textwrap.fill(line, 100, subsequent_indent="  ") for line in lines)


def parameter_file_text(
    params_by_axis: Mapping[str, ActuatorParams],
    notes: Mapping[str, str],
    header: Sequence[str],
    std_by_axis: Mapping[str, Mapping[str, float]],
) -> str:
    """A ROS 2 parameter file (``/**: ros__parameters:``) with one block per axis."""
    lines = [f"# {line}" for line in header]
    lines += ["/**:", "  ros__parameters:"]
    for axis, params in params_by_axis.items():
        lines.append(f"    {axis}:  # {notes[axis]}")
        std = std_by_axis.get(axis, {})
        for name, doc in PARAMETER_DOCS.items():
            value = float(getattr(params, name))
            comment = doc
            if name in std and std[name] > 0.0:
                text = repr(float(f"{value:.7g}"))  # identified: 7 digits are plenty
                comment += f", +- {100 * std[name] / value:.2g} % (1 sigma)"
            else:
                text = repr(value)  # given: exactly as given
            lines.append(f"      {f'{name}: {text}':<44}# {comment}")
    return "\n".join(lines) + "\n"


def check_output(path: Path, *, overwrite: bool, inputs: Sequence[Path] = ()) -> Path:
    """``path`` as a parameter file to write: not a directory, new unless ``overwrite``.

    It may not be, or lie inside, any of ``inputs`` (the bag, the ``--params``
    file), symlinks resolved; an existing file is replaced only with
    ``overwrite`` and only if it is a ROS 2 parameter file (never another
    file).  Called before any work, and again just before writing.
    """
    path = Path(path).expanduser()
    if path.is_dir():
        raise RfseaError(f"output {path} is a directory; give a file name (params.yaml)")
    resolved = path.resolve()
    for source in inputs:
        source = Path(source).expanduser().resolve()
        if resolved == source or source in resolved.parents:
            raise RfseaError(
                f"output {path} is or lies inside the input {source}; write it elsewhere"
            )
    if path.exists():
        if not overwrite:
            raise RfseaError(f"output {path} exists; pass --overwrite to replace it")
        if not _is_parameter_file(path):
            raise RfseaError(
                f"output {path} exists and is not a ROS 2 parameter file; refusing to replace it"
            )
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise RfseaError(f"cannot write {path}: directory {directory} does not exist")
    return path


def _is_parameter_file(path: Path) -> bool:
    """Whether ``path`` reads as a ROS 2 parameter file with at least one section."""
    try:
        return bool(read_parameter_file(path))
    except RfseaError:
        return False


def write_parameter_file(
    path: Path, text: str, *, overwrite: bool, axes: Sequence[str], inputs: Sequence[Path] = ()
) -> Path:
    """Write ``text`` to ``path`` whole or not at all, after checking ``load_params`` reads it.

    An existing file is replaced only with ``overwrite``; the text goes to a
    temporary file beside it first, is read back with
    :func:`rfsea_core.load_params` for every axis, and only then takes its place.
    """
    path = check_output(path, overwrite=overwrite, inputs=inputs)
    directory = path.parent if str(path.parent) else Path(".")
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=directory)
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as stream:
            stream.write(text)
        for axis in axes:
            rfsea_core.load_params(temporary, axis)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return path


def tuning_table(curve: ident.TuningCurve, axis: str, default_hz: float = 20.0) -> str:
    """The RMS error over the force bandwidth, and the best value, as text."""
    lines = [
        f"axis {axis}: default observer (kalman), RMS error against the load cell over "
        "force_bandwidth_hz",
        f"{'force_bandwidth_hz':>20}{'RMS error N':>14}",
    ]
    for bandwidth, error in zip(curve.force_bandwidth_hz, curve.rms_error):
        mark = "  <- least" if bandwidth == curve.best_hz else ""
        lines.append(f"{bandwidth:>20.3g}{error:>14.4f}{mark}")
    lines.append(
        f"best: force_bandwidth_hz {curve.best_hz:.3g} Hz (RMS {curve.best_rms:.4f} N; the "
        f"default is {default_hz:g} Hz); to use it:"
    )
    text = "\n".join(textwrap.fill(line, 100, subsequent_indent="  ") for line in lines)
    # the commands on lines of their own, never broken: they are to be copied
    return (
        f"{text}\n  rfsea replay BAG -o OUTPUT --force-bandwidth-hz {curve.best_hz:.3g}"
        f"\n  --ros-args -p force_bandwidth_hz:={curve.best_hz:.3g}  (force_estimator, "
        "actuator_driver)"
    )


def tune_record(record: UniformRecord, params: ActuatorParams) -> ident.TuningCurve:
    """The tuning curve of one axis (InputError without a load cell that reads a force)."""
    if record.load_cell is None:
        raise InputError(
            f"axis {record.axis}: the bag has no load cell ({record.axis} load_cell topic): "
            "tuning needs a run with a load cell on the load and an external force"
        )
    return ident.tune_force_bandwidth(
        params,
        record.motor_angle,
        record.spring_deformation,
        record.motor_torque,
        record.load_cell,
        record.dt,
    )


def read_axes(path: Path, axes: Sequence[str] | None, topics: Topics) -> tuple[StageBag, list[str]]:
    """The bag and the axes to work on (all in the bag unless ``axes``)."""
    bag = read_stage_bag(path, topics=topics)
    present = list(bag.records)
    if axes:
        absent = [a for a in axes if a not in present]
        if absent:
            raise InputError(
                f"{path}: no joint states of axis {', '.join(absent)} (the bag has "
                f"{', '.join(present)})"
            )
        return bag, list(axes)
    return bag, present


def default_travel(params_file: Path | None, axis: str) -> float:
    """The load travel the drive allows (``<axis>.limits.travel_limit`` of a file, or default)."""
    if params_file is not None:
        merged = read_parameter_file(params_file)
        limits = merged.get(axis, {}).get("limits", {})
        if isinstance(limits, Mapping) and "travel_limit" in limits:
            return DriveLimits(travel_limit=limits["travel_limit"]).travel_limit
    return DriveLimits().travel_limit


def frf_figure(found: AxisIdentification, path: Path) -> Path:
    """Measured FRFs with the fitted model's and Table 1's (the thesis's Figs. 6-8 from data)."""
    from .plots import _pyplot, _save

    plt = _pyplot()
    response, dt = found.response, found.response.dt
    f = response.frequencies_hz
    dense = np.geomspace(f[0] / 1.5, min(f[-1] * 1.5, 0.45 / dt), 600)
    nm = found.result.params.transmission_ratio
    s_meas, s_dense = 2j * np.pi * f, 2j * np.pi * dense

    def rows(
        motor: NDArray[np.complex128], spring: NDArray[np.complex128], s: NDArray[np.complex128]
    ) -> tuple[NDArray[np.complex128], ...]:
        return s * motor, spring, spring + motor / nm

    measured = rows(response.motor_angle_per_torque, response.spring_deformation_per_torque, s_meas)
    models = {
        "identified": rows(*ident.sampled_response(found.result.params, dense, dt), s_dense),
        "Table 1": rows(*ident.sampled_response(ActuatorParams(), dense, dt), s_dense),
    }
    coherence = (
        response.motor_angle_coherence,
        response.spring_deformation_coherence,
        np.minimum(response.motor_angle_coherence, response.spring_deformation_coherence),
    )
    titles = (
        ("motor velocity / torque", "rad/s / N m", "Fig. 6"),
        ("spring deformation / torque", "m / N m", "Fig. 7"),
        ("load position / torque", "m / N m", "Fig. 8"),
    )
    fig, axes = plt.subplots(3, 2, figsize=(11, 10.5), sharex=True)
    styles = {
        "identified": {"color": "tab:blue", "lw": 1.6},
        "Table 1": {"color": "0.5", "lw": 1.0, "ls": "--"},
    }
    for row, (name, unit, figure) in enumerate(titles):
        for label, curves in models.items():
            h = curves[row]
            axes[row, 0].loglog(dense, np.abs(h), label=label, **styles[label])
            axes[row, 1].semilogx(dense, np.degrees(np.angle(h)), label=label, **styles[label])
        h = measured[row]
        points = axes[row, 0].scatter(
            f,
            np.abs(h),
            c=coherence[row],
            cmap="viridis_r",
            vmin=0.8,
            vmax=1.0,
            s=12,
            zorder=5,
            label="measured (colour: coherence)",
        )
        axes[row, 1].scatter(
            f,
            np.degrees(np.angle(h)),
            c=coherence[row],
            cmap="viridis_r",
            vmin=0.8,
            vmax=1.0,
            s=12,
            zorder=5,
        )
        axes[row, 0].set_title(f"{name} [{unit}]: magnitude ({figure})", fontsize=9)
        axes[row, 1].set_title(f"{name}: phase [deg] ({figure})", fontsize=9)
        for ax in axes[row]:
            ax.grid(True, which="both", alpha=0.3)
    fig.colorbar(points, ax=axes[:, 1], shrink=0.5, label="coherence")
    for ax in axes[-1]:
        ax.set_xlabel("frequency [Hz]")
    axes[0, 0].legend(loc="lower left")
    fig.suptitle(
        f"axis {found.axis}: measured frequency responses, identified model and Table 1 "
        f"(sampled at {1 / dt:g} Hz)"
    )
    return _save(fig, path)


def identify_bag(
    bag_path: Path,
    output: Path,
    *,
    params_file: Path | None = None,
    axes: Sequence[str] | None = None,
    fixed: Mapping[str, float] | None = None,
    travel_m: float | None = None,
    period_s: float = 2.0,
    fade_in_s: float = 1.0,
    topics: Topics | None = None,
    overwrite: bool = False,
    plot: bool = True,
    echo: Callable[[str], None] = print,
) -> dict[str, AxisIdentification]:
    """``rfsea identify``: fit the axes of a calibration bag and write the parameter file.

    The output is checked before the bag is read; each axis's table and
    tuning note, and the files written, go to ``echo``.  Axes not identified
    are copied from ``params_file`` (Table 1 without one).  Returns what was
    found per axis (``rfsea batch identify`` sums it up).
    """
    inputs = [bag_path] + ([params_file] if params_file is not None else [])
    output = check_output(output, overwrite=overwrite, inputs=inputs)
    bag, axes = read_axes(bag_path, axes, topics or Topics())
    base = str(params_file) if params_file is not None else "Table 1"
    nominal = {axis: rfsea_core.load_params(params_file, axis) for axis in ("x", "y")}
    found = {}
    for axis in axes:
        record = uniform_record(bag, axis)
        travel = travel_m if travel_m is not None else default_travel(params_file, axis)
        try:
            found[axis] = identify_axis(
                record,
                nominal[axis],
                fixed=fixed or {},
                travel_m=travel,
                period_s=period_s,
                fade_in_s=fade_in_s,
            )
        except InputError as err:
            raise InputError(f"axis {axis}: {err}") from None
    for axis, result in found.items():
        echo(identification_table(result))
        echo(tuning_note(result.record, result.result.params, output))
    params = {axis: found[axis].result.params if axis in found else nominal[axis] for axis in "xy"}
    notes = {
        axis: (
            f"identified from {bag_path.name}"
            + (f", fixed {', '.join(found[axis].result.fixed)}" if found[axis].result.fixed else "")
            if axis in found
            else f"not identified: copied from {base}"
        )
        for axis in "xy"
    }
    header = [
        f"rfsea identify {bag_path.name}: Jm, Bm, Ml, Bl, Ms, Bs, Ks fitted to the bag's "
        "frequency responses;",
        f"transmission ratio, torque constant and encoder quanta as given ({base}).",
        "ROS 2 parameter-file layout: --ros-args --params-file, rfsea replay --params.",
    ]
    text = parameter_file_text(
        params, notes, header, {axis: found[axis].result.std for axis in found}
    )
    written = write_parameter_file(output, text, overwrite=overwrite, axes="xy", inputs=inputs)
    echo(f"wrote {written}")
    if plot:
        for axis, result in found.items():
            figure = output.with_name(f"{output.stem}_{axis}_frf.png")
            echo(f"wrote {frf_figure(result, figure)}")
    return found


def tuning_note(record: UniformRecord, params: ActuatorParams, output: Path) -> str:
    """The tuning curve if the bag's load cell reads a force, else what tuning would need."""
    if record.load_cell is None:
        return textwrap.fill(
            f"observer tuning: the bag has no load cell for axis {record.axis}; with a run that "
            "has one and an external force, 'rfsea tune BAG --params PARAMS.yaml' picks "
            "force_bandwidth_hz",
            100,
        )
    try:
        return tuning_table(tune_record(record, params), record.axis)
    except InputError as err:
        return textwrap.fill(
            f"observer tuning: {err}; run 'rfsea tune BAG --params {output}' on such a "
            f"run (the default force_bandwidth_hz is {DEFAULT_FORCE_BANDWIDTH_HZ:g} Hz until then)",
            100,
        )
