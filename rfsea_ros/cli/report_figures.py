"""The figures (PNG, the style of :mod:`.plots`) and the summary (markdown) of ``rfsea report``.

Every curve is a decimated min/max envelope (:class:`.report_stats.MinMaxDecimator`):
each bucket's smallest and largest value, drawn as a band once a bucket holds more than one
sample, so peaks stay visible however long the bag.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from rfsea_core.evaluation import SETTLE_S

from .plots import LEGEND, TRUTH_STYLE, _pyplot, _save
from .report import CHANNELS, MAX_LAG_S, MOTION_CUTOFF_HZ, AxisReport, Report

#: The figures' colours of the estimates (spring grey, estimate blue, smoothed purple, as plots.py).
STYLE = {
    "spring": ("spring force Ks*xs", "0.55", 1.2),
    "estimate": ("estimate (external_force)", "tab:blue", 1.6),
    "smoothed": ("fixed-lag smoothed (external_force_smoothed)", "tab:purple", 1.2),
}


def _draw(ax: Any, axis: AxisReport, name: str, **style: Any) -> None:
    """One channel: its line while every sample is kept, else its min/max band.

    A band is a polygon of 2 x buckets vertices, cheap to draw however many samples each
    bucket holds (a zig-zag line through every minimum and maximum would cover the band with
    strokes, and its drawing cost grows with the samples' spread).
    """
    times, low, high = axis.decimator.envelope()
    column = CHANNELS.index(name)
    if axis.decimator.width == 1:
        ax.plot(times, low[:, column], **style)
        return
    color = style.get("color", "black")
    ax.fill_between(
        times,
        low[:, column],
        high[:, column],
        step="post",
        facecolor=color,
        edgecolor=color,
        alpha=0.55,
        lw=0.4,
        label=style.get("label"),
        zorder=style.get("zorder", 2),
    )


def _shade_start_up(ax: Any) -> None:
    ax.axvspan(0.0, SETTLE_S, color="0.92", zorder=0, lw=0)


def forces_figure(axis: AxisReport, path: Path) -> Path:
    """Reference, spring force and estimates over time; below, each estimate's error."""
    plt = _pyplot()
    rows = 2 if axis.has_reference else 1
    fig, axes = plt.subplots(
        rows, 1, figsize=(14, 4.5 * rows), sharex=True, layout="constrained", squeeze=False
    )
    force_ax = axes[0][0]
    _shade_start_up(force_ax)
    kinds = [k for k in STYLE if k in axis.present]
    for kind in kinds:
        label, color, width = STYLE[kind]
        summary = axis.errors[kind].summary()
        if axis.has_reference:
            label = f"{label} (RMS {summary.rms:.2f} N)"
        _draw(force_ax, axis, kind, color=color, lw=width, label=label)
    if axis.has_reference:
        _draw(force_ax, axis, "reference", label=axis.reference_name, **TRUTH_STYLE)
    force_ax.set_ylabel("force [N]")
    force_ax.set_title(
        f"axis {axis.axis}: external force estimates against the "
        f"{axis.reference_name or 'spring force (no reference in the bag)'}"
    )
    force_ax.legend(**LEGEND)
    if axis.has_reference:
        error_ax = axes[1][0]
        _shade_start_up(error_ax)
        for kind in kinds:
            label, color, width = STYLE[kind]
            _draw(error_ax, axis, f"error_{kind}", color=color, lw=0.9, label=label)
        error_ax.axhline(0.0, color="black", lw=0.6)
        error_ax.set_ylabel("error against the reference [N]")
        error_ax.legend(**LEGEND)
    axes[-1][0].set_xlabel(
        f"time [s] (shaded: the first {SETTLE_S:g} s, left out of the figures of merit)"
    )
    return _save(fig, path)


def gap_figure(axis: AxisReport, path: Path) -> Path:
    """Load velocity and acceleration, and the spring-force gap against Bl v + Ml a (eq. 12)."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(14, 10), sharex=True, layout="constrained")
    p = axis.params
    for ax, name, label in (
        (axes[0], "velocity", "load velocity [m/s]"),
        (axes[1], "acceleration", "load acceleration [m/s$^2$]"),
    ):
        _shade_start_up(ax)
        _draw(ax, axis, name, color="tab:green", lw=1.0)
        ax.set_ylabel(label)
    gap_ax = axes[2]
    _shade_start_up(gap_ax)
    _draw(gap_ax, axis, "gap", color="black", lw=1.4, label="reference - spring force (filtered)")
    _draw(gap_ax, axis, "reaction", color="tab:red", lw=1.0, ls="--", label="Bl v + Ml a")
    _draw(
        gap_ax,
        axis,
        "damping_term",
        color="tab:orange",
        lw=0.8,
        label=f"Bl v (Bl = {p.load_damping:g} N s/m)",
    )
    _draw(
        gap_ax,
        axis,
        "inertia_term",
        color="tab:cyan",
        lw=0.8,
        label=f"Ml a (Ml = {p.load_mass:g} kg)",
    )
    gap_ax.set_ylabel("force [N]")
    gap_ax.legend(**LEGEND)
    gap_ax.set_xlabel(
        "time [s]; velocity and acceleration from the load position x_s + theta_m/Nm, "
        "all low-passed alike"
    )
    axes[0].set_title(
        f"axis {axis.axis}: what the spring does not feel, the load's reaction (eq. 12)"
    )
    return _save(fig, path)


def lag_figure(report: Report, path: Path) -> Path | None:
    """Each estimate's cross-correlation with the reference, per axis, with the peak marked."""
    curves = {a: r.lags() for a, r in report.axes.items() if r.has_reference}
    if not any(curves.values()):
        return None
    plt = _pyplot()
    fig, axes = plt.subplots(
        1, len(curves), figsize=(7 * len(curves), 4.5), layout="constrained", squeeze=False
    )
    for ax, (axis, lags) in zip(axes[0], curves.items()):
        dt_ms = (report.axes[axis].dt or 1e-3) * 1e3
        for kind, estimate in lags.items():
            label, color, _ = STYLE[kind]
            ax.plot(estimate.lags * dt_ms, estimate.curve, color=color, lw=1.2)
            ax.plot(
                [estimate.lag_samples * dt_ms],
                [estimate.correlation],
                "o",
                color=color,
                label=f"{label}: {estimate.lag_samples * dt_ms:+.1f} ms",
            )
        ax.axvline(0.0, color="black", lw=0.6)
        ax.set_xlabel("lag behind the reference [ms]")
        ax.set_ylabel("correlation with the reference")
        ax.set_title(f"axis {axis}")
        ax.legend(loc="lower center", fontsize=8)
    return _save(fig, path)


def write_figures(report: Report, directory: Path) -> list[str]:
    """Every figure of the report into ``directory``; their file names."""
    names = []
    for axis, axis_report in report.axes.items():
        if axis_report.rows == 0:
            continue
        forces_figure(axis_report, directory / f"forces_{axis}.png")
        names.append(f"forces_{axis}.png")
        if axis_report.has_reference and axis_report.motion is not None:
            gap_figure(axis_report, directory / f"gap_{axis}.png")
            names.append(f"gap_{axis}.png")
    if lag_figure(report, directory / "lag.png") is not None:
        names.append("lag.png")
    return names


def _number(value: float, digits: int = 3) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _percent(fraction: float) -> str:
    return "-" if not math.isfinite(fraction) else f"{100 * fraction:.1f} %"


def summary_text(report: Report) -> str:
    """The one-page summary, markdown."""
    lines = [f"# rfsea report: {report.bag.name}", ""]
    lines.append(f"Bag: `{report.bag}`")
    for axis, r in report.axes.items():
        duration = (
            (r.last_stamp - r.first_stamp) * 1e-9
            if r.first_stamp is not None and r.last_stamp is not None
            else 0.0
        )
        rate = f", {1.0 / r.dt:.0f} Hz" if r.dt else ""
        lines.append(
            f"- axis {axis}: {r.rows} joint states over {duration:.2f} s{rate}; reference: "
            f"{r.reference_name or 'none'}"
        )
    lines += ["", f"## Errors against the reference (after the first {SETTLE_S:g} s)", ""]
    lines.append(
        "| axis | estimate | RMS [N] | mean [N] | peak [N] | peak at [s] | lag [ms] | samples |"
    )
    lines.append("|---|---|---:|---:|---:|---:|---:|---:|")
    any_reference = False
    for axis, r in report.axes.items():
        if not r.has_reference:
            continue
        any_reference = True
        lags = r.lags()
        dt_ms = (r.dt or math.nan) * 1e3
        for kind in STYLE:
            if kind not in r.present:
                continue
            s = r.errors[kind].summary()
            lag = lags[kind].lag_samples * dt_ms if kind in lags else math.nan
            lines.append(
                f"| {axis} | {kind} | {_number(s.rms)} | {_number(s.mean)} | {_number(s.peak)} "
                f"| {_number(s.peak_time_s)} | {_number(lag, 1)} | {s.samples} |"
            )
    if not any_reference:
        lines.append("| - | no reference force in the bag | | | | | | |")
    lines += [
        "",
        "Lag: where the cross-correlation with the reference peaks (> 0: the estimate is late; "
        f"within +-{1e3 * MAX_LAG_S:g} ms).",
        "",
        "## The spring-force gap (eq. 12)",
        "",
        "Reference minus spring force against the load's reaction Bl v + Ml a, v and a from the "
        "load position x_s + theta_m/Nm, all low-passed alike "
        f"({MOTION_CUTOFF_HZ:g} Hz), after {2 * SETTLE_S:g} s:",
        "",
        "| axis | gap RMS [N] | Bl v RMS [N] | Ml a RMS [N] | gap - (Bl v + Ml a) RMS [N] "
        "| also - (Ms a_s + Bs v_s) [N] | explained |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for axis, r in report.axes.items():
        if not r.has_reference:
            continue
        gap, left = r.gap.summary().rms, r.gap_left.summary().rms
        explained = 1.0 - (left / gap) ** 2 if gap and math.isfinite(gap) and gap > 0 else math.nan
        lines.append(
            f"| {axis} | {_number(gap)} | {_number(r.damping_term.summary().rms)} | "
            f"{_number(r.inertia_term.summary().rms)} | {_number(left)} | "
            f"{_number(r.gap_left_all.summary().rms)} | {_percent(explained)} |"
        )
    lines += ["", "## Figures", ""]
    lines += [f"- [{name}]({name})" for name in report.files]
    if report.notes:
        lines += ["", "## Notes", ""]
        lines += [f"- {note}" for note in report.notes]
    return "\n".join(lines) + "\n"


def write_summary(report: Report, directory: Path) -> str:
    """``summary.md`` into ``directory``; its file name."""
    (directory / "summary.md").write_text(summary_text(report), encoding="utf-8")
    return "summary.md"
