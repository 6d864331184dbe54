"""Figures of the model and of estimation runs, written as PNG (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np
from numpy.typing import NDArray

from rfsea_core.evaluation import LABELS, SETTLE_S
from rfsea_core.model import load_position_per_torque, transfer_functions
from rfsea_core.params import ActuatorParams


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    """Poles and zeros of x_l / tau_m (eqs. 19-23) for RFSEA and FSEA (Fig. 9)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 6))
    for label, p, color in (("RFSEA", params, "tab:blue"), ("FSEA", params.as_fsea(), "tab:red")):
        pz = load_position_per_torque(p)
        ax.plot(
            pz.poles.real,
            pz.poles.imag,
            "x",
            color=color,
            markersize=10,
            mew=2,
            label=f"{label} poles ({pz.poles.size})",
        )
        if pz.zeros.size:
            ax.plot(
                pz.zeros.real,
                pz.zeros.imag,
                "o",
                mfc="none",
                color=color,
                markersize=10,
                mew=2,
                label=f"{label} zeros ({pz.zeros.size})",
            )
        else:
            ax.plot([], [], "o", mfc="none", color=color, label=f"{label}: no finite zeros")
    ax.axvline(0, color="k", lw=0.5)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xscale("symlog", linthresh=10)
    ax.set_xlabel("real part [1/s] (symlog)")
    ax.set_ylabel("imaginary part [rad/s]")
    ax.set_title("x_l / tau_m: pole-zero map (thesis Fig. 9)")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def estimation_figure(
    times: NDArray[np.float64],
    truth: NDArray[np.float64],
    estimates: Mapping[str, NDArray[np.float64]],
    rms: Mapping[str, float],
    title: str,
    path: str | Path,
) -> Path:
    """True force against the estimates (as the thesis's Figs. 11-14), with the errors below.

    The estimates are split over two panels, the better half (lowest RMS) on
    top, so a noisy estimate does not hide the others; the error panel is
    scaled to the spring force's error.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(
        3, 1, figsize=(11, 10), sharex=True, gridspec_kw={"height_ratios": [3, 3, 2]}
    )
    ranked = sorted(estimates, key=lambda kind: rms[kind])
    colors = {kind: f"C{i}" for i, kind in enumerate(estimates)}
    halves = (ranked[: (len(ranked) + 1) // 2], ranked[(len(ranked) + 1) // 2 :])
    for ax, kinds in zip(axes[:2], halves):
        for kind in reversed(kinds):  # best drawn last, on top
            ax.plot(
                times,
                estimates[kind],
                lw=0.8,
                color=colors[kind],
                label=f"{LABELS.get(kind, kind)}  (RMS {rms[kind]:.2f} N)",
            )
        ax.plot(times, truth, "k--", lw=1.5, label="true external force")
        ax.set_ylabel("force [N]")
        ax.legend(fontsize=8, loc="upper right")
    axes[0].set_title(title)
    error_ax = axes[2]
    for kind in reversed(ranked):
        error_ax.plot(
            times, estimates[kind] - truth, lw=0.8, color=colors[kind], label=LABELS.get(kind, kind)
        )
    error_ax.axvspan(times[0], times[0] + SETTLE_S, color="0.9")
    start = int(SETTLE_S / max(times[1] - times[0], 1e-12)) if times.size > 1 else 0
    reference = estimates.get("spring", next(iter(estimates.values())))
    limit = float(np.percentile(np.abs(reference - truth)[start:], 99.0)) * 1.3 or 1.0
    error_ax.set_ylim(-limit, limit)
    error_ax.set_ylabel("estimate - truth [N]")
    error_ax.set_xlabel("time [s] (shaded: start-up, left out of the RMS)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def _save(fig, path: str | Path) -> Path:
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
