"""The thesis's Sec. 5.2 experiments in simulation: zero-force control under a slow and a fast push.

Each push runs under the thesis's zero-force loop (``spring``) and the
``estimate`` loop; the figures are the thesis's Figs. 17-18 (estimates
against the load cell) with the gap between load cell and spring force
explained by eq. (12), and the table checks the thesis's own explanation at
its instants: in the slow push the gap is about Bl v at the peak load
velocity, in the fast push about Ml a where the gap is largest.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from rfsea_core.evaluation import compare, load_motion
from rfsea_core.params import ActuatorParams
from rfsea_core.scenarios import scenario

from .plots import ZeroForceRun, zero_force_figure

#: The thesis's figures at its instants (Sec. 5.2): load cell, spring force, velocity or
#: acceleration there, and the load term it names.
THESIS = {
    "slow": "12 N vs 5 N at 1.0 s, v = -0.03 m/s: gap 7 N ~ Bl v = 6 N",
    "fast": (
        "45 N vs 20 N at 0.35 s, a = -1.04 m/s^2: gap 25 N ~ Ml a "
        "(it says 23 N; 27 kg x 1.04 = 28 N)"
    ),
}


class Instant(NamedTuple):
    """One run's figures at the instant the thesis explains."""

    push: str  # "slow" or "fast"
    loop: str  # "spring" or "estimate"
    time_s: float
    load_cell: float
    spring_force: float
    gap: float
    damping_force: float  # Bl v
    inertia_force: float  # Ml a
    velocity: float
    acceleration: float
    rms: dict[str, float]  # RMS error against the load cell: spring, lfo, kalman


def thesis_instant(
    push: str, loop: str, params: ActuatorParams, dt: float
) -> tuple[Instant, ZeroForceRun]:
    """Run one push under one loop; its figures at the thesis's instant, and its figure data.

    The instant, as the thesis chose it: the peak load speed in the slow push,
    the largest gap between load cell and spring force in the fast one.
    """
    name = f"zero_force_{push}_push" + ("" if loop == "spring" else "_estimate")
    sc = scenario(name)
    result = sc.run(params, dt)
    motion = load_motion(result, params)
    comparison = compare(result, params, dt)
    k = int(np.argmax(np.abs(motion.velocity if push == "slow" else motion.gap)))
    spring = float(params.spring_stiffness * result.states[k, 1])
    instant = Instant(
        push,
        loop,
        float(result.times[k]),
        float(result.load_cell[k]),
        spring,
        float(motion.gap[k]),
        float(motion.damping_force[k]),
        float(motion.inertia_force[k]),
        float(motion.velocity[k]),
        float(motion.acceleration[k]),
        {kind: comparison.rms[kind] for kind in ("spring", "lfo", "kalman")},
    )
    run = ZeroForceRun(
        f"{loop} loop", result.times, result.load_cell, comparison.estimates, motion, instant.time_s
    )
    return instant, run


def thesis_experiments(params: ActuatorParams, dt: float, plots: Path) -> str:
    """Both pushes under both loops: the table (returned) and one figure per push in ``plots``."""
    lines = [
        "Sec. 5.2 in simulation: zero-force control under a hand push (5 kN/m, 100 N s/m grip),",
        "the gap between load cell and spring force at the thesis's instants (N, m/s, m/s^2),",
        "and the RMS error of spring force / LFO / Kalman against the load cell (N):",
        "",
        f"{'push':<6}{'loop':<10}{'t':>6}{'load cell':>11}{'spring':>8}{'gap':>7}{'Bl v':>7}"
        f"{'Ml a':>7}{'v':>8}{'a':>7}   {'RMS spring / lfo / kalman':<26}",
    ]
    for push, figure in (("slow", 17), ("fast", 18)):
        runs = []
        for loop in ("spring", "estimate"):
            i, run = thesis_instant(push, loop, params, dt)
            runs.append(run)
            rms = " / ".join(f"{i.rms[k]:.2f}" for k in ("spring", "lfo", "kalman"))
            lines.append(
                f"{push:<6}{loop:<10}{i.time_s:>6.2f}{i.load_cell:>11.1f}{i.spring_force:>8.1f}"
                f"{i.gap:>7.1f}{i.damping_force:>7.1f}{i.inertia_force:>7.1f}"
                f"{i.velocity:>8.3f}{i.acceleration:>7.2f}   {rms}"
            )
        lines.append(f"{'':<6}thesis: {THESIS[push]}")
        zero_force_figure(
            runs,
            f"Fig. {figure} in simulation: {push} push under zero-force control "
            "(dotted: the instant the thesis explains)",
            plots / f"fig{figure}_zero_force_{push}_push.png",
        )
    lines.append(
        "(here the spring loop holds the spring force near zero, so the load cell is about the "
        "gap;\n the fast push's start and end saturate the drive's 0.068 N m)"
    )
    return "\n".join(lines)
