#!/usr/bin/env python3
"""Interaction benchmark of the zero-force controllers (a script, not a test).

A hand moves along its own trajectory and holds the load through an
arm-and-grip impedance (``rfsea_core.interaction``: 500 N/m to 30 kN/m, 5 and
100 N s/m).  For the motor off, the thesis's ``spring`` loop and the
``estimate`` loop (each with its passivity observer and controller, as
``make_controller`` builds them):

1. what the hand feels in each motion: apparent mass and damping (least
   squares of d_l = m a_l + b v_l), RMS and peak interaction force, peak torque
   against the drive's limit, samples clipped;
2. for every grip of the range: whether the linear loop is stable (2 and 3 ms
   of delay), whether the nonlinear interaction simulation (torque limit,
   quantized encoders, 3 ms of delay) limit-cycles after a fast push and hold,
   the p99 torque step, the felt mass and damping (slow oscillation), and what
   the passivity controller did (samples active, energy dissipated);
3. the linear design figures on the full RFSEA model: felt impedance over
   0.1-1.5 Hz, where Re Z < 0 starts, the least damped pole with the stiffest
   grip, torque-gain and delay margins, and every case (coupling x plant error
   of +-30 % in Ml, Bl, Ks x the command delay and one sample more) that is unstable.

The command delay is 2 samples, the separate-process graph's loop delay
measured by ``scripts/measure_loop_delay.py`` (2 ms in 94 % of the commands,
3 ms in 4 %), unless ``--delay`` says otherwise; stability is checked at that
delay and one more.  Figures go to ``--output`` (default
``out/zero_force``).  Every target is marked met or NOT met; the exit status
is 1 if any is not met.

Run:  .venv/bin/python scripts/benchmark_zero_force.py [--delay 1] [--output out/zero_force]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

import rfsea_core
from rfsea_core import interaction as ia
from rfsea_ros.cli.design import (
    CASES,
    controller,
    design_report,
    design_summaries,
    impedance_figure,
)

#: The targets not met in this run.
UNMET: list[str] = []

#: The firm hold of the per-motion table and the figure.
HOLD = ia.HandCoupling(2000.0, 50.0)

#: ISO/TS 15066 quasi-static limit for the hand (palm / fingers), N.
HAND_FORCE_LIMIT_N = 140.0

#: The chatter target: p99 of the torque's sample-to-sample step, N m (issue 15).
TORQUE_STEP_TARGET = 0.005

#: Today's (before issue 15) felt figures with the 2 kN/m hold, medians over the motions.
BEFORE = {"spring": (26.6, 197.0), "estimate": (0.75 * 26.6, 0.51 * 197.0)}


def verdict(met: bool, target: str) -> str:
    """``met`` or ``NOT met``; a target not met is remembered for the summary and exit status."""
    if not met:
        UNMET.append(target)
    return "met" if met else "NOT met"


def controllers(
    params: rfsea_core.ActuatorParams,
) -> dict[str, rfsea_core.ZeroForceController | None]:
    """The compared cases (``rfsea design``'s): motor off and the two designs, their defaults."""
    return {label: controller(label, params) for label in CASES}


def torque_figures(result: ia.InteractionResult) -> tuple[float, float]:
    """(step, clipped): p99 of the torque's |sample-to-sample step|, N m; share clipped."""
    return torque_step(result), float(np.mean(result.saturated))


def torque_step(result: ia.InteractionResult) -> float:
    """The p99 of the torque's |sample-to-sample step|, N m."""
    return float(np.percentile(np.abs(np.diff(result.motor_torque)), 99))


def grip_table(params: rfsea_core.ActuatorParams, delay: int) -> dict[str, list[str]]:
    """Every grip of the range, both loops: linear and nonlinear stability, chatter, felt, PC.

    Returns the (loop -> grips) that limit-cycle or are linearly unstable.
    """
    sim_delay = delay + 1
    print(
        f"Every grip of the range: linear loop at {delay} and {delay + 1} ms; interaction "
        f"simulation at {sim_delay} ms"
    )
    header = (
        f"{'loop':<10}{'grip':<20}{'linear':>9}{'push+hold':>11}{'tau p99':>9}"
        f"{'m kg':>7}{'b N s/m':>9}{'PC on':>8}{'PC J':>8}"
    )
    print(header)
    print("-" * len(header))
    failing: dict[str, list[str]] = {"spring": [], "estimate": []}
    for label in ("spring", "estimate"):
        for grip in ia.HAND_COUPLINGS:
            probe = rfsea_core.make_controller(label, params)
            linear = all(
                ia.is_stable(ia.closed_loop(probe, params, grip, d), coupled=True)
                for d in (delay, delay + 1)
            )
            held = rfsea_core.make_controller(label, params)
            hold = ia.simulate_interaction(
                params, held, ia.PUSH_AND_HOLD, grip, delay_samples=sim_delay
            )
            cycles = ia.limit_cycles(hold)
            moving = rfsea_core.make_controller(label, params)
            oscillation = ia.simulate_interaction(
                params, moving, ia.hand_motion("slow_oscillation"), grip, delay_samples=delay
            )
            fit = ia.apparent_impedance(oscillation)
            step = max(torque_step(hold), torque_step(oscillation))
            active = held.passivity.state.active / hold.time.size
            dissipated = held.status.passivity_dissipated
            if cycles or not linear:
                failing[label].append(grip.label)
            print(
                f"{label:<10}{grip.label:<20}{'stable' if linear else 'UNSTABLE':>9}"
                f"{'LIMIT CYCLE' if cycles else 'rests':>11}{step:>9.4f}{fit.mass:>7.1f}"
                f"{fit.damping:>9.1f}{active:>8.1%}{dissipated:>8.3f}"
            )
    print(
        "(push+hold: the fast push, then the hand still; rests / LIMIT CYCLE; PC on: share of\n"
        " samples the passivity controller added damping in it, PC J: the energy it dissipated)\n"
    )
    return failing


def interaction_table(
    params: rfsea_core.ActuatorParams, delay: int
) -> tuple[dict[str, list[ia.ApparentImpedance]], dict[tuple[str, str], ia.InteractionResult]]:
    """Felt impedance per motion and case, with a firm hold (2 kN/m, 50 N s/m).

    Returns the fits per case and the runs per (motion, case).
    """
    hold = HOLD
    print(f"What the hand feels, hold {hold.label}, command delay {delay} ms")
    header = f"{'motion':<18}{'case':<10}{'m kg':>8}{'b N s/m':>9}{'F rms':>8}{'F peak':>8}"
    header += f"{'tau peak':>10}{'step p99':>9}{'clipped':>9}"
    print(header)
    print("-" * len(header))
    found: dict[str, list[ia.ApparentImpedance]] = {}
    runs: dict[tuple[str, str], ia.InteractionResult] = {}
    for motion in ia.HAND_MOTIONS:
        for label, case in controllers(params).items():
            result = ia.simulate_interaction(params, case, motion, hold, delay_samples=delay)
            runs[motion.name, label] = result
            fit = ia.apparent_impedance(result)
            found.setdefault(label, []).append(fit)
            step, clipped = torque_figures(result)
            print(
                f"{motion.name:<18}{label:<10}{fit.mass:>8.1f}{fit.damping:>9.1f}"
                f"{fit.rms_force:>8.2f}{fit.peak_force:>8.2f}{fit.peak_torque:>10.4f}"
                f"{step:>9.4f}{clipped:>9.1%}"
            )
    print("(step p99: the p99 of the torque's |sample-to-sample step|, N m)\n")
    return found, runs


def resolution_table(params: rfsea_core.ActuatorParams, delay: int) -> None:
    """The estimate loop's felt impedance and torque jitter against the spring encoder's quantum."""
    import dataclasses

    hold = HOLD
    motion = ia.hand_motion("slow_oscillation")
    print(f"Estimate loop against the spring encoder's resolution ({motion.name}, {hold.label})")
    print(f"{'spring quantum':<34}{'m kg':>8}{'b N s/m':>9}{'step p99':>12}{'clipped':>9}")
    quantum = params.spring_deformation_quantum
    cases = [
        (f"{quantum:.3g} m (thesis Sec. 4.3, 1.41 N)", params, True),
        (
            f"{quantum / 10:.3g} m (the hardware text, 0.14 N)",
            dataclasses.replace(params, spring_deformation_quantum=quantum / 10),
            True,
        ),
        ("exact readings", params, False),
    ]
    for label, plant, quantized in cases:
        controller = rfsea_core.make_controller("estimate", params)
        result = ia.simulate_interaction(
            plant, controller, motion, hold, delay_samples=delay, quantize_encoders=quantized
        )
        fit = ia.apparent_impedance(result)
        step, clipped = torque_figures(result)
        print(f"{label:<34}{fit.mass:>8.1f}{fit.damping:>9.1f}{step:>12.4f}{clipped:>9.1%}")
    print()


def couplings_table(params: rfsea_core.ActuatorParams, delay: int) -> float:
    """Peak force of every motion under every coupling (the estimate loop), and the largest."""
    controller = rfsea_core.make_controller("estimate", params)
    print(f"Estimate loop, peak interaction force [N] per coupling, delay {delay} ms")
    print(f"{'motion':<18}" + "".join(f"{c.label:>20}" for c in ia.HAND_COUPLINGS[::2]))
    print("(the 100 N s/m grips are run too; the largest peak counts all of them)")
    worst = 0.0
    for motion in ia.HAND_MOTIONS:
        row = f"{motion.name:<18}"
        for coupling in ia.HAND_COUPLINGS:
            result = ia.simulate_interaction(
                params, controller, motion, coupling, delay_samples=delay
            )
            peak = ia.apparent_impedance(result).peak_force
            worst = max(worst, peak if math.isfinite(peak) else math.inf)
            if coupling in ia.HAND_COUPLINGS[::2]:
                row += f"{peak:>20.2f}"
        print(row)
    print()
    return worst


def plots(
    params: rfsea_core.ActuatorParams,
    delay: int,
    runs: dict[tuple[str, str], ia.InteractionResult],
    output: Path,
) -> None:
    """Felt impedance |Z| and Re Z against frequency; the fast push's force and torque."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    output.mkdir(parents=True, exist_ok=True)
    impedance_figure(params, delay, output / "impedance.png")

    motion = ia.hand_motion("fast_push")
    hold = HOLD
    fig, (force, torque) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for label in CASES:
        result = runs[motion.name, label]
        force.plot(result.time, result.hand_force, label=label)
        torque.plot(result.time, result.motor_torque, label=label)
    limit = runs[motion.name, "spring"].torque_limit
    for sign in (1, -1):
        torque.axhline(sign * limit, color="k", lw=0.8, ls="--")
    force.set_ylabel("hand force d_l [N]")
    torque.set_ylabel("motor torque [N m]")
    torque.set_xlabel("time [s]")
    force.set_title(f"{motion.description}, hold {hold.label}")
    force.legend(loc="lower left")
    for axis in (force, torque):
        axis.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(output / "fast_push.png", dpi=120)
    plt.close(fig)
    print(f"figures: {output}/impedance.png, {output}/fast_push.png\n")


def main() -> int:
    """Print every table, draw the figures, and judge the targets."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--delay",
        type=int,
        default=2,
        help="command delay, samples (1 ms; the live graph's, scripts/measure_loop_delay.py)",
    )
    parser.add_argument("--output", type=Path, default=Path("out/zero_force"), help="figures")
    args = parser.parse_args()
    if args.delay < 0:
        parser.error("--delay must be >= 0")
    params = rfsea_core.ActuatorParams()
    felt, runs = interaction_table(params, args.delay)
    resolution_table(params, args.delay)
    worst_peak = couplings_table(params, args.delay)
    failing = grip_table(params, args.delay)
    designs = design_summaries(params, args.delay)
    print(design_report(params, args.delay, designs) + "\n")
    plots(params, args.delay, runs, args.output)

    spring_m = float(np.median([f.mass for f in felt["spring"]]))
    spring_b = float(np.median([f.damping for f in felt["spring"]]))
    estimate_m = float(np.median([f.mass for f in felt["estimate"]]))
    estimate_b = float(np.median([f.damping for f in felt["estimate"]]))
    steps = {
        label: max(torque_step(run) for (_, case), run in runs.items() if case == label)
        for label in ("spring", "estimate")
    }
    limit = min(run.torque_limit for (_, label), run in runs.items() if label != "motor off")
    peak_torque = max(f.peak_torque for fits in felt.values() for f in fits)
    print("Targets (medians over the motions)")
    print(
        f"  spring: {spring_m:.1f} kg <= 40, {spring_b:.0f} N s/m <= 260: "
        + verdict(spring_m <= 40 and spring_b <= 260, "spring loop <= 40 kg, <= 260 N s/m")
    )
    for label, (m, b) in (("spring", (spring_m, spring_b)), ("estimate", (estimate_m, estimate_b))):
        before_m, before_b = BEFORE[label]
        print(
            f"  {label}: {m:.1f} kg / {b:.0f} N s/m, before {before_m:.1f} / {before_b:.0f}: "
            + verdict(
                m <= before_m * 1.02 and b <= before_b * 1.02,
                f"{label} loop's felt mass and damping no worse than before (2 %)",
            )
        )
        print(
            f"  {label}: p99 torque step {steps[label]:.4f} N m < {TORQUE_STEP_TARGET}: "
            + verdict(
                steps[label] < TORQUE_STEP_TARGET,
                f"{label} loop's p99 torque step < {TORQUE_STEP_TARGET} N m",
            )
        )
        print(
            f"  {label}: every grip linearly stable and no limit cycle: "
            + verdict(not failing[label], f"{label} loop stable on every grip")
            + (f" ({'; '.join(failing[label])})" if failing[label] else "")
        )
    print(
        f"  estimate / spring, mass: {estimate_m / spring_m:.2f} <= 0.5: "
        + verdict(estimate_m <= 0.5 * spring_m, "estimate loop's mass <= half of the spring loop's")
    )
    print(
        f"  estimate / spring, damping: {estimate_b / spring_b:.2f} <= 0.5: "
        + verdict(
            estimate_b <= 0.5 * spring_b, "estimate loop's damping <= half of the spring loop's"
        )
    )
    print(
        f"  peak torque {peak_torque:.4f} N m <= {limit:.3f}: "
        + verdict(peak_torque <= limit + 1e-12, "torque within the limit")
    )
    print(
        f"  largest interaction peak {worst_peak:.1f} N < {HAND_FORCE_LIMIT_N:g} N (ISO/TS 15066): "
        + verdict(worst_peak < HAND_FORCE_LIMIT_N, "interaction peaks below 140 N")
    )
    for label in ("spring", "estimate"):
        unstable = designs[label].unstable
        print(
            f"  {label}: stable for every coupling, plant error and delay: "
            + verdict(not unstable, f"{label} loop stable in every case")
        )
    print("targets not met: " + ("; ".join(UNMET) if UNMET else "none"))
    return 1 if UNMET else 0


if __name__ == "__main__":
    sys.exit(main())
