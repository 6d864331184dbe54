"""Figures of the model and of estimation runs, written as PNG (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

from rfsea_core.evaluation import LABELS, SETTLE_S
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
    params: ActuatorParams, path: str | Path, *, f_min: float = 0.5, f_max: float = 500.0
) -> Path:
    """Bode plots of eq. (14), RFSEA and FSEA (the model curves of the thesis's Figs. 6-8).

    From the motor torque to motor velocity, spring deformation and load position.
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
        "motor velocity / torque [rad/s / N m]  (Fig. 6)",
        "spring deformation / torque [m / N m]  (Fig. 7)",
        "load position / torque [m / N m]  (Fig. 8)",
    )
    fig, axes = plt.subplots(3, 2, figsize=(11, 10), sharex=True)
    for row, title in enumerate(titles):
        for label, responses in curves.items():
            h = responses[row]
            axes[row, 0].semilogx(f, 20 * np.log10(np.abs(h)), label=label)
            axes[row, 1].semilogx(f, np.degrees(np.unwrap(np.angle(h))), label=label)
        axes[row, 0].set_title(title, fontsize=9)
        axes[row, 0].set_ylabel("magnitude [dB]")
        axes[row, 1].set_ylabel("phase [deg]")
        for ax in axes[row]:
            ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("frequency [Hz]")
    fig.suptitle("RFSEA model, eq. (14), Table 1 parameters")
    fig.tight_layout()
    return _save(fig, path)


def pole_zero_figure(params: ActuatorParams, path: str | Path) -> Path:
    """Poles and zeros of x_l / tau_m (eqs. 19-23) for RFSEA and FSEA (the thesis's Fig. 9).

    Linear axes (every root lies within a few tens of 1/s of the imaginary
    axis); RFSEA and FSEA share the poles at s = 0 and on the real axis, so
    their markers differ in shape and size and both stay visible.  The
    values are listed under the map.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    lines = []
    styles = {"RFSEA": dict(marker="x", ms=12, mew=2.2), "FSEA": dict(marker="+", ms=17, mew=1.6)}
    for label, p, color in (("RFSEA", params, "tab:blue"), ("FSEA", params.as_fsea(), "tab:red")):
        pz = load_position_per_torque(p)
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
    ax.set_title("x_l / tau_m: pole-zero map (thesis Fig. 9)")
    ax.legend(loc="upper left")
    ax.margins(x=0.15, y=0.08)
    fig.text(0.02, 0.01, "\n".join(lines), fontsize=7.5, family="monospace", va="bottom")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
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

    Top: the true force, the spring force and the default Kalman estimate
    (drawn over the truth, in its own colour) with the smoother; middle:
    the thesis's observers and the full load force observer; bottom: each
    estimate's running RMS error over 0.1 s on a log scale, so that errors
    of 0.05 N and 50 N can be read on one axis.  Colours and panels are the
    same in every figure (:data:`COLORS`, :data:`LEADING`).
    """
    plt = _pyplot()
    fig, axes = plt.subplots(
        3, 1, figsize=(11, 10), sharex=True, gridspec_kw={"height_ratios": [3, 3, 2.4]}
    )
    groups = ([k for k in LEADING if k in estimates], [k for k in estimates if k not in LEADING])
    for panel, (ax, kinds) in enumerate(zip(axes[:2], groups)):
        if panel == 0:  # the truth as a band the leading estimates are drawn over
            ax.plot(
                times, truth, color=COLORS["truth"], lw=5, alpha=0.25, label="true external force"
            )
        # the largest error first, so that it hides none of the others
        for order, kind in enumerate(sorted(kinds, key=lambda k: -rms[k])):
            ax.plot(
                times,
                estimates[kind],
                lw=0.9,
                color=COLORS.get(kind),
                zorder=2 + order,
                label=f"{LABELS.get(kind, kind)} (RMS {rms[kind]:.2f} N)",
            )
        if panel == 1:  # among noisy estimates, the truth as a line on top
            ax.plot(times, truth, "k--", lw=1.4, zorder=10, label="true external force")
        ax.set_ylabel("force [N]")
        ax.legend(loc="upper right")
    axes[0].set_title(title)
    error_ax = axes[2]
    dt = float(times[1] - times[0]) if times.size > 1 else 1e-3
    window = max(1, int(round(0.1 / dt)))
    for kind in estimates:
        error_ax.semilogy(
            times,
            _running_rms(estimates[kind] - truth, window),
            lw=1.0,
            color=COLORS.get(kind),
            label=LABELS.get(kind, kind),
        )
    error_ax.axvspan(times[0], times[0] + SETTLE_S, color="0.92", zorder=0)
    low, high = error_ax.get_ylim()
    error_ax.set_ylim(low, high * 30)  # room above the curves for the legend
    error_ax.set_ylabel("RMS error over 0.1 s [N]")
    error_ax.set_xlabel("time [s] (shaded: start-up, left out of the RMS figures)")
    error_ax.legend(loc="upper right", ncol=3)
    fig.tight_layout()
    return _save(fig, path)


def _running_rms(error: NDArray[np.float64], window: int) -> NDArray[np.float64]:
    """The RMS of ``error`` over the last ``window`` samples (fewer at the start)."""
    squares = np.concatenate([[0.0], np.cumsum(np.asarray(error, dtype=float) ** 2)])
    counts = np.minimum(np.arange(1, error.size + 1), window)
    index = np.arange(1, error.size + 1)
    return np.sqrt((squares[index] - squares[index - counts]) / counts)


def _save(fig: Any, path: str | Path) -> Path:
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
