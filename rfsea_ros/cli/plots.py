"""Figures of the model and of estimation runs, written as PNG (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, NamedTuple

import numpy as np
from numpy.typing import NDArray

from rfsea_core.evaluation import LABELS, SETTLE_S, LoadMotion
from rfsea_core.identification import FrequencyResponse
from rfsea_core.model import load_position_per_torque, transfer_functions
from rfsea_core.params import ActuatorParams

#: One colour per estimate, the same in every figure.
COLORS = {
    "truth": "black",
    "spring": "0.55",
    "lfo_thesis": "tab:orange",
    "lfo": "tab:green",
    "kalman_thesis": "tab:red",
    "kalman": "tab:blue",
    "smoother": "tab:purple",
}

#: The estimates of the estimation figures' top panel (the comparison that matters), the rest below.
LEADING = ("spring", "kalman", "smoother")

#: The order of the estimates in every legend and in the drawing (later ones on top): that of
#: :data:`COLORS`, roughly from the largest error to the smallest.  Unknown kinds come last.
ORDER = tuple(kind for kind in COLORS if kind != "truth")

#: Line widths: the default Kalman estimate is drawn wide under the smoother, so that where the
#: two coincide (within 0.01 N) both stay visible; the truth is a thin dashed line on top of all.
WIDTHS = {"kalman": 4.0, "smoother": 1.8}
WIDTH = 1.2
TRUTH_STYLE = {"color": COLORS["truth"], "ls": (0, (4, 3)), "lw": 0.9, "zorder": 20}

#: A force panel's y range: the true force's range, widened by this fraction of its span on
#: each side at most; a curve outside that range is clipped and drawn thin and behind.
FORCE_MARGIN = 0.5

#: The lowest RMS error the error panel shows, N (a floor for the log scale).
ERROR_FLOOR = 1e-4

#: Legends outside the axes, to the right, where they hide no data.
LEGEND = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "borderaxespad": 0.0}


def _pyplot() -> Any:
    """Matplotlib's pyplot on the Agg backend, with the figures' common style."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update(
        {
            "figure.dpi": 110,
            "axes.grid": True,
            "grid.alpha": 0.3,
            "axes.titlesize": 10,
            "axes.labelsize": 9,
            "legend.fontsize": 8,
            "legend.framealpha": 0.9,
            "xtick.labelsize": 8,
            "ytick.labelsize": 8,
        }
    )
    return plt


def bode_figure(
    params: ActuatorParams,
    path: str | Path,
    *,
    f_min: float = 0.5,
    f_max: float = 500.0,
    measured: FrequencyResponse | None = None,
) -> Path:
    """Bode plots of eq. (14), RFSEA and FSEA (the model curves of the thesis's Figs. 6-8).

    From the motor torque to motor velocity, spring deformation and load position.
    ``measured`` (a calibration run's frequency responses) is drawn over them
    as points, as the thesis's Figs. 6-8 draw the measured FRF: filled where
    the coherence reaches 0.9, hollow below.  The load position's response is
    x_s + theta_m / Nm of the measured two (a small difference of two
    quantized signals above the resonance, hence its scatter there).  Sampled
    data lag the continuous model by the hold's half sample (7 deg at 40 Hz at
    1 kHz), which the phase panels show as they are.
    """
    plt = _pyplot()
    f = np.logspace(np.log10(f_min), np.log10(f_max), 800)
    s = 2j * np.pi * f
    curves = {}
    for label, p in (("RFSEA", params), ("FSEA (Ms = Bs = 0)", params.as_fsea())):
        tf = transfer_functions(p, f)
        curves[label] = (
            s * tf.motor_angle_per_torque,
            tf.spring_deformation_per_torque,
            tf.load_position_per_torque,
        )
    titles = (
        ("motor velocity / torque", "rad/s / N m", "Fig. 6"),
        ("spring deformation / torque", "m / N m", "Fig. 7"),
        ("load position / torque", "m / N m", "Fig. 8"),
    )
    fig, axes = plt.subplots(3, 2, figsize=(11, 10.5), sharex=True)
    for row, (name, unit, figure) in enumerate(titles):
        for label, responses in curves.items():
            h = responses[row]
            axes[row, 0].semilogx(f, 20 * np.log10(np.abs(h)), label=label)
            axes[row, 1].semilogx(f, np.degrees(np.unwrap(np.angle(h))), label=label)
        if measured is not None:
            _measured_points(axes[row], measured, row, params.transmission_ratio, f, curves)
        axes[row, 0].set_title(f"{name} [{unit}]: magnitude  ({figure})", fontsize=9)
        axes[row, 1].set_title(f"{name}: phase  ({figure})", fontsize=9)
        axes[row, 0].set_ylabel("magnitude [dB]")
        axes[row, 1].set_ylabel("phase [deg]")
        for ax in axes[row]:
            ax.grid(True, which="both", alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("frequency [Hz]")
    title = "RFSEA model, eq. (14), Table 1 parameters"
    if measured is not None:
        title += "; points: measured (sampled: half a sample of phase lag)"
    fig.suptitle(title, y=0.995)
    # one legend for all six panels, between the title and the panels
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(
        handles,
        labels,
        loc="upper center",
        bbox_to_anchor=(0.5, 0.968),
        ncol=len(labels),
        fontsize=9,
        title="curves in all six panels:",
        title_fontsize=8,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return _save(fig, path)


def _measured_points(
    axes: Any,
    measured: FrequencyResponse,
    row: int,
    transmission_ratio: float,
    model_f: NDArray[np.float64],
    curves: Mapping[str, tuple[NDArray[np.complex128], ...]],
) -> None:
    """One Bode row's measured points (magnitude, phase on the model's branch)."""
    f = measured.frequencies_hz
    s = 2j * np.pi * f
    angle, deformation = measured.motor_angle_per_torque, measured.spring_deformation_per_torque
    h = (s * angle, deformation, deformation + angle / transmission_ratio)[row]
    coherence = (
        measured.motor_angle_coherence,
        measured.spring_deformation_coherence,
        np.minimum(measured.motor_angle_coherence, measured.spring_deformation_coherence),
    )[row]
    # the measured phase on the model's branch: the nearest multiple of 360 deg to it
    model = next(iter(curves.values()))[row]
    model_phase = np.interp(f, model_f, np.degrees(np.unwrap(np.angle(model))))
    phase = np.degrees(np.angle(h))
    phase += 360.0 * np.round((model_phase - phase) / 360.0)
    good = coherence >= 0.9
    for mask, style in ((good, {"mfc": "black"}), (~good, {"mfc": "none"})):
        if np.any(mask):
            label = "measured (coherence >= 0.9)" if style["mfc"] == "black" else "measured, < 0.9"
            axes[0].semilogx(
                f[mask],
                20 * np.log10(np.abs(h[mask])),
                "o",
                ms=3,
                mec="black",
                label=label,
                **style,
            )
            axes[1].semilogx(f[mask], phase[mask], "o", ms=3, mec="black", label=label, **style)


def pole_zero_figure(params: ActuatorParams, path: str | Path) -> Path:
    """Poles and zeros of x_l / tau_m (eqs. 19-23) for RFSEA and FSEA (the thesis's Fig. 9).

    Linear axes (every root lies within a few tens of 1/s of the imaginary
    axis); RFSEA and FSEA share the poles at s = 0 and on the real axis, so
    their markers differ in shape and size and both stay visible, and each
    shared pole is labelled with an arrow.  The values are listed under the map.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 6.5), layout="constrained")
    lines = []
    styles = {"RFSEA": dict(marker="x", ms=12, mew=2.2), "FSEA": dict(marker="+", ms=17, mew=1.6)}
    poles = {}
    for label, p, color in (("RFSEA", params, "tab:blue"), ("FSEA", params.as_fsea(), "tab:red")):
        pz = load_position_per_torque(p)
        poles[label] = pz.poles
        ax.plot(
            pz.poles.real,
            pz.poles.imag,
            ls="none",
            color=color,
            label=f"{label} poles",
            **styles[label],
        )
        if pz.zeros.size:
            ax.plot(
                pz.zeros.real,
                pz.zeros.imag,
                "o",
                mfc="none",
                color=color,
                ms=11,
                mew=2,
                ls="none",
                label=f"{label} zeros",
            )
        roots = ", ".join(filter(None, (_root(r) for r in pz.poles)))
        zeros = ", ".join(filter(None, (_root(r) for r in pz.zeros))) or "none finite"
        lines.append(f"{label}: poles {roots}; zeros {zeros}")
    ax.axvline(0, color="k", lw=0.6)
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlabel("real part [1/s]")
    ax.set_ylabel("imaginary part [rad/s]")
    ax.set_title(r"$x_l\,/\,\tau_m$: pole-zero map (thesis Fig. 9)")
    ax.margins(x=0.15, y=0.08)
    # the poles RFSEA and FSEA share: their markers lie on top of each other, so say what is there
    shared = [s for s in poles["RFSEA"] if s.imag >= 0 and np.min(np.abs(poles["FSEA"] - s)) < 1e-6]
    left, right = ax.get_xlim()
    for s in shared:
        on_right = s.real > (left + right) / 2
        ax.annotate(
            f"s = {_root(s)}: one pole of RFSEA\nand one of FSEA (markers overlap)",
            xy=(s.real, s.imag),
            xytext=(-14 if on_right else 14, 46),
            textcoords="offset points",
            ha="right" if on_right else "left",
            fontsize=8,
            bbox=dict(boxstyle="round,pad=0.3", fc="white", ec="0.6", alpha=0.95),
            arrowprops=dict(arrowstyle="->", color="0.2", lw=0.9, shrinkB=7),
        )
    ax.legend(**LEGEND)
    fig.get_layout_engine().set(rect=(0, 0.07, 1, 0.93))
    fig.text(0.02, 0.01, "\n".join(lines), fontsize=7.5, family="monospace", va="bottom")
    return _save(fig, path)


def _root(value: complex) -> str:
    """A root as text: -4.12 +- 63.17j, or a real number."""
    if abs(value.imag) < 1e-9:
        return f"{value.real:.3g}"
    if value.imag < 0:
        return ""
    return f"{value.real:.3g} +- {value.imag:.4g}j"


def estimation_figure(
    times: NDArray[np.float64],
    truth: NDArray[np.float64],
    estimates: Mapping[str, NDArray[np.float64]],
    rms: Mapping[str, float],
    title: str,
    path: str | Path,
) -> Path:
    """True force against the estimates (as the thesis's Figs. 11-14), with their errors below.

    Top: the true force, the spring force, the default Kalman estimate and
    the smoother; middle: the thesis's observers and the full load force
    observer; bottom: each estimate's running RMS error over 0.1 s on a log
    scale, so that errors of 0.05 N and 50 N can be read on one axis.  The
    truth is a thin dashed black line on top of the estimates; the Kalman
    estimate is drawn wide under the smoother, so both stay visible where they
    coincide.  A force panel shows the true force's range with a margin
    (:data:`FORCE_MARGIN`); an estimate beyond it is clipped, drawn thin and
    behind, and says so in the legend.  Colours, panels and the legends' order
    are the same in every figure (:data:`COLORS`, :data:`LEADING`, :data:`ORDER`);
    the legends are outside the axes, to the right.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(
        3,
        1,
        figsize=(14, 10),
        sharex=True,
        layout="constrained",
        gridspec_kw={"height_ratios": [3, 3, 2.4]},
    )
    kinds = _ordered(estimates)
    groups = ([k for k in kinds if k in LEADING], [k for k in kinds if k not in LEADING])
    settle = times[0] + SETTLE_S
    for ax in axes:
        ax.axvspan(times[0], settle, color="0.92", zorder=0, lw=0)
    for ax, group in zip(axes[:2], groups):
        low, high = _force_limits(truth, [estimates[k] for k in group])
        (truth_line,) = ax.plot(times, truth, label="true external force", **TRUTH_STYLE)
        handles = [truth_line]
        # wider lines drawn first, then larger errors first, so that each stays visible
        # around the ones on top of it (the legend keeps the fixed order)
        drawn = sorted(group, key=lambda k: (-WIDTHS.get(k, WIDTH), -rms[k]))
        for kind in group:
            values = estimates[kind]
            clipped = bool(np.any(values < low) or np.any(values > high))
            label = LABELS.get(kind, kind)
            (line,) = ax.plot(
                times,
                values,
                color=COLORS.get(kind),
                # a clipped (noisy) estimate thin, faint and behind the others
                lw=0.5 if clipped else WIDTHS.get(kind, WIDTH),
                alpha=0.45 if clipped else 1.0,
                zorder=1 if clipped else 2 + drawn.index(kind),
                label=(
                    f"{label} (clipped, RMS {rms[kind]:.2f} N)"
                    if clipped
                    else f"{label} (RMS {rms[kind]:.2f} N)"
                ),
            )
            handles.append(line)
        ax.set_ylim(low, high)
        ax.set_ylabel("force [N]")
        ax.legend(handles=handles, **LEGEND)
    axes[0].set_title(title)
    error_ax = axes[2]
    dt = float(times[1] - times[0]) if times.size > 1 else 1e-3
    window = max(1, int(round(0.1 / dt)))
    errors = {kind: _running_rms(estimates[kind] - truth, window) for kind in kinds}
    low, high = _error_limits(times, errors, settle)
    # from the first full window on (before it, the RMS is over fewer samples and falls
    # towards 0 at t = 0), and no lower than the axis's floor
    shown = slice(min(window, times.size) - 1, None)
    for kind in kinds:
        error_ax.semilogy(
            times[shown],
            np.maximum(errors[kind][shown], low),
            lw=1.0,
            color=COLORS.get(kind),
            label=LABELS.get(kind, kind),
        )
    error_ax.set_ylim(low, high)
    error_ax.set_ylabel("RMS error over 0.1 s [N]")
    error_ax.set_xlabel("time [s] (shaded: start-up, left out of the RMS figures)")
    error_ax.legend(**LEGEND)
    error_ax.set_xlim(times[0], times[-1])
    return _save(fig, path)


class ZeroForceRun(NamedTuple):
    """One zero-force run for :func:`zero_force_figure`."""

    title: str
    times: NDArray[np.float64]
    load_cell: NDArray[np.float64]
    estimates: Mapping[str, NDArray[np.float64]]  # "spring", "lfo", "kalman"
    motion: LoadMotion
    instant_s: float  # the instant the thesis explains (peak velocity or acceleration)


def zero_force_figure(runs: list[ZeroForceRun], title: str, path: str | Path) -> Path:
    """Force estimation under zero-force control (as the thesis's Figs. 17-18), runs side by side.

    Per run (a column): top, the load cell, the spring force, the load
    force observer and the Kalman estimate; middle, the gap between load cell
    and spring force against its explanation by eq. (12), Bl v and Ml a (and
    their sum with the spring carriage's own terms); bottom, the load's velocity
    and acceleration.  A vertical line marks the instant the thesis explains.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(
        3,
        len(runs),
        figsize=(7 * len(runs), 9),
        sharex="col",
        squeeze=False,
        layout="constrained",
        gridspec_kw={"height_ratios": [3, 2.4, 2]},
    )
    for column, run in enumerate(runs):
        force_ax, gap_ax, motion_ax = axes[:, column]
        for ax in axes[:, column]:
            ax.axvline(run.instant_s, color="0.4", lw=0.8, ls=":")
        force_ax.plot(run.times, run.load_cell, label="load cell", **TRUTH_STYLE)
        for kind in ("spring", "lfo", "kalman"):
            force_ax.plot(
                run.times,
                run.estimates[kind],
                color=COLORS[kind],
                lw=WIDTHS.get(kind, WIDTH) if kind != "kalman" else 2.0,
                label=LABELS.get(kind, kind),
            )
        force_ax.set_title(run.title)
        force_ax.set_ylabel("force [N]")
        m = run.motion
        gap_ax.plot(run.times, m.gap, color="black", lw=1.4, label="load cell - spring force")
        gap_ax.plot(run.times, m.damping_force, color="tab:olive", label="Bl v")
        gap_ax.plot(run.times, m.inertia_force, color="tab:cyan", label="Ml a")
        gap_ax.plot(
            run.times,
            m.damping_force + m.inertia_force + m.carriage_force,
            color="tab:pink",
            ls="--",
            label="Ml a + Bl v + Ms a_s + Bs v_s (eq. 12)",
        )
        gap_ax.set_ylabel("force [N]")
        motion_ax.plot(run.times, m.velocity, color="tab:brown", label="load velocity [m/s]")
        accel_ax = motion_ax.twinx()
        accel_ax.plot(
            run.times, m.acceleration, color="tab:gray", lw=0.9, label="load acceleration [m/s²]"
        )
        motion_ax.set_ylabel("velocity [m/s]")
        accel_ax.set_ylabel("acceleration [m/s²]")
        motion_ax.set_xlabel("time [s]")
        if column == len(runs) - 1:
            force_ax.legend(**LEGEND)
            gap_ax.legend(**LEGEND)
            handles = motion_ax.get_lines()[1:] + accel_ax.get_lines()
            motion_ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.12, 1.0))
        motion_ax.set_xlim(run.times[0], run.times[-1])
    fig.suptitle(title)
    return _save(fig, path)


def _ordered(estimates: Mapping[str, object]) -> list[str]:
    """The kinds of ``estimates`` in :data:`ORDER`, unknown ones after, in their given order."""
    known = [kind for kind in ORDER if kind in estimates]
    return known + [kind for kind in estimates if kind not in ORDER]


def _force_limits(
    truth: NDArray[np.float64], curves: list[NDArray[np.float64]]
) -> tuple[float, float]:
    """A force panel's y limits, around the true force.

    The truth's range and that of every curve that stays within it widened by
    :data:`FORCE_MARGIN` of the truth's span (curves beyond that are clipped), plus 5 %.
    """
    low, high = float(np.min(truth)), float(np.max(truth))
    span = max(high - low, 1e-9)
    allowed = (low - FORCE_MARGIN * span, high + FORCE_MARGIN * span)
    for values in curves:
        c_low, c_high = float(np.min(values)), float(np.max(values))
        if allowed[0] <= c_low and c_high <= allowed[1]:
            low, high = min(low, c_low), max(high, c_high)
    pad = 0.05 * (high - low)
    return max(low - pad, allowed[0]), min(high + pad, allowed[1])


def _error_limits(
    times: NDArray[np.float64], errors: Mapping[str, NDArray[np.float64]], settle: float
) -> tuple[float, float]:
    """The error panel's log limits, from the data after the start-up.

    From half the lowest 1st percentile (at least :data:`ERROR_FLOOR`) to twice the highest value.
    """
    after = times >= settle
    if not np.any(after):
        after = np.ones_like(times, dtype=bool)
    lows, highs = [], []
    for values in errors.values():
        positive = values[after][values[after] > 0]
        if positive.size:
            lows.append(float(np.percentile(positive, 1)))
            highs.append(float(np.max(positive)))
    if not lows:
        return ERROR_FLOOR, 1.0
    low = max(0.5 * min(lows), ERROR_FLOOR)
    return low, max(2.0 * max(highs), 10 * low)


def _running_rms(error: NDArray[np.float64], window: int) -> NDArray[np.float64]:
    """The RMS of ``error`` over the last ``window`` samples (fewer at the start)."""
    squares = np.concatenate([[0.0], np.cumsum(np.asarray(error, dtype=float) ** 2)])
    counts = np.minimum(np.arange(1, error.size + 1), window)
    index = np.arange(1, error.size + 1)
    sums = np.maximum(squares[index] - squares[index - counts], 0.0)  # no rounding below 0
    rms: NDArray[np.float64] = np.sqrt(sums / counts)
    return rms


def _save(fig: Any, path: str | Path) -> Path:
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
