"""``rfsea design``: the zero-force designs on the full RFSEA model, as a table and a figure.

For the motor off and each controller: the felt mass and damping over the
hands' band, where Re Z < 0 begins (not passive), the least damped pole with
the stiffest grip, the torque-constant range and extra delay it tolerates,
and every (grip, plant error, delay) case with an unstable loop; then the
felt impedance with Ml, Bl, Ks each off by +-30 % (the controller on Table 1).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

import rfsea_core
from rfsea_core import interaction as ia

#: The compared cases.
CASES = ("motor off", "spring", "estimate")


def controller(
    label: str, params: rfsea_core.ActuatorParams
) -> rfsea_core.ZeroForceController | None:
    """The controller of a case (None: the motor off), with its defaults."""
    return None if label == "motor off" else rfsea_core.make_controller(label, params)


def design_summaries(params: rfsea_core.ActuatorParams, delay: int) -> dict[str, ia.DesignSummary]:
    """The linear figures of each case, checked at ``delay`` and one sample more."""
    return {
        label: ia.design_summary(label, controller(label, params), params, (delay, delay + 1))
        for label in CASES
    }


def design_report(
    params: rfsea_core.ActuatorParams,
    delay: int,
    summaries: dict[str, ia.DesignSummary] | None = None,
) -> str:
    """The design table and the plant-error table, as text within 100 columns.

    ``summaries``: those of :func:`design_summaries`, if already computed.
    """
    if summaries is None:
        summaries = design_summaries(params, delay)
    lines = [f"Zero-force designs on the full RFSEA model, command delay {delay} ms"]
    header = (
        f"{'case':<10}{'m kg':>7}{'b N s/m':>9}{'Re Z<0 from':>13}{'pole Hz':>9}{'zeta':>7}"
        f"{'Kt range':>14}{'+delay':>8}{'unstable':>11}"
    )
    lines += [header, "-" * len(header)]
    for label, s in summaries.items():
        passive = "never" if math.isinf(s.passive_up_to_hz) else f"{s.passive_up_to_hz:.1f} Hz"
        if s.margins is None:
            kt, extra = "-", "-"
        else:
            kt = f"{s.margins.torque_gain_low:.2f}-{s.margins.torque_gain_high:.2f}"
            extra = f"{s.margins.delay_ms:.0f} ms"
        lines.append(
            f"{label:<10}{s.mass:>7.1f}{s.damping:>9.1f}{passive:>13}{s.slowest_pole_hz:>9.2f}"
            f"{s.least_damping_ratio:>7.3f}{kt:>14}{extra:>8}{len(s.unstable):>5} of {s.cases}"
        )
    lines.append(
        f"(m, b: fit of Z over {ia.HAND_BAND_HZ[0]:g}-{ia.HAND_BAND_HZ[1]:g} Hz; pole: the least "
        f"damped with a {ia.STIFF_GRIP.label} grip;\n Kt range: torque-constant errors "
        "survived; +delay: extra delay survived;\n unstable: of the grips x plant errors x delays)"
    )
    for label, s in summaries.items():
        for case in s.unstable[:6]:
            lines.append(f"  {label} unstable: {case}")
        if len(s.unstable) > 6:
            lines.append(f"  ... and {len(s.unstable) - 6} more")
    lines.append("")
    lines.append(
        "Felt mass [kg] / damping [N s/m] with the plant off Table 1 (controller on Table 1)"
    )
    plants = [("Table 1", params)] + [
        (f"{name} x{factor:g}", ia.perturbed(params, name, factor))
        for name, factor in ia.PLANT_ERRORS
    ]
    lines.append(f"{'plant':<24}" + "".join(f"{label:>14}      " for label in CASES).rstrip())
    band = np.linspace(*ia.HAND_BAND_HZ, 30)
    for plant_label, plant in plants:
        row = f"{plant_label:<24}"
        for label in CASES:
            mass, damping = ia.fit_impedance(
                band, ia.driving_point_impedance(controller(label, params), plant, band, delay)
            )
            row += f"{mass:>11.1f} / {damping:<6.0f}"  # the slashes one above the other
        lines.append(row.rstrip())
    return "\n".join(lines)


def impedance_figure(params: rfsea_core.ActuatorParams, delay: int, path: Path) -> str:
    """|Z| and Re Z the hand feels for each case (plant errors as thin lines); the path written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = np.logspace(-1, 2, 300)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    colors = {"motor off": "C0", "spring": "C1", "estimate": "C2"}
    for label in CASES:
        ctrl = controller(label, params)
        for name, factor in ia.PLANT_ERRORS:
            z = ia.driving_point_impedance(ctrl, ia.perturbed(params, name, factor), f, delay)
            top.loglog(f, np.abs(z), color=colors[label], lw=0.5, alpha=0.4)
            bottom.semilogx(f, z.real, color=colors[label], lw=0.5, alpha=0.4)
        z = ia.driving_point_impedance(ctrl, params, f, delay)
        top.loglog(f, np.abs(z), color=colors[label], lw=1.8, label=label)
        bottom.semilogx(f, z.real, color=colors[label], lw=1.8, label=label)
    bottom.axhline(params.load_damping, color="0.5", lw=0.8, ls=":")
    bottom.annotate(
        f"Bl = {params.load_damping:g} N s/m", (0.12, params.load_damping), fontsize=8, color="0.4"
    )
    bottom.axhline(0.0, color="k", lw=0.8)
    bottom.set_yscale("symlog", linthresh=100.0)
    top.set_ylabel("|Z| = |F / v|  [N s/m]")
    bottom.set_ylabel("Re Z  [N s/m]  (< 0: not passive)")
    bottom.set_xlabel("frequency [Hz]")
    top.set_title(
        f"Driving-point impedance the hand feels, {delay} ms delay (thin: Ml, Bl, Ks ±30 %)"
    )
    top.legend(loc="upper left")
    for axis in (top, bottom):
        axis.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return f"wrote {path}"
