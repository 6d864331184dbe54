#!/usr/bin/env python3
"""Sensor faults under a hand, with the safety layer: what the hand feels (a script, not a test).

Runs :func:`rfsea_core.safety_simulation.simulate_fault` for every fault of
:data:`~rfsea_core.safety_simulation.FAULTS` and the stall, under both
zero-force loops, the zero-force benchmark's hand (the motion and grip given),
the fault at 2 s, and prints per run: when the protective stop latched and on
what, the torque's last non-zero sample, the hand's peak force before and after
the fault, the load's largest excursion.  The issue's bars: the torque zero
within 0.25 s of the fault, or the hand force never more than 20 N above the
fault-free peak; never above 140 N; the load never at the 0.1 m travel limit.
Exit status 1 when a run misses them (the table says which).

Second part: fault-free runs on stages that are not the model (the torque
constant +-10 %, every other parameter up to 30 % off): how many stop.

Run:  .venv/bin/python scripts/benchmark_safety.py [--motion slow_oscillation] [--stages 12]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys

import numpy as np

from rfsea_core import make_controller
from rfsea_core.interaction import HandCoupling, hand_motion
from rfsea_core.params import ActuatorParams
from rfsea_core.safety_simulation import FAULTS, STALL_FAULT, simulate_fault

FAULT_S = 2.0
TORQUE_LIMIT = 0.068
HAND_LIMIT_N = 140.0
TRAVEL_M = 0.1
PERTURBED = (
    "motor_inertia",
    "motor_damping",
    "load_mass",
    "load_damping",
    "spring_mass",
    "spring_damping",
)


def short(cause: str) -> str:
    """The check's name out of a stop's cause ("-" for none)."""
    if not cause:
        return "-"
    for cut in (":", " by ", " (", " for "):
        cause = cause.split(cut)[0]
    return cause.strip()


def fault_table(motion: str, grip: HandCoupling) -> tuple[list[str], bool]:
    """The markdown rows of every fault under both loops; whether every bar was met."""
    params = ActuatorParams()
    rows = [
        "| loop | fault | stop after | on | hand peak before / after | load max | bars |",
        "|---|---|---|---|---|---|---|",
    ]
    ok = True
    for mode in ("spring", "estimate"):
        controller = make_controller(mode, params, 1e-3, torque_limit=TORQUE_LIMIT)
        clean = simulate_fault(params, controller, hand_motion(motion), grip, None)
        clean_peak = clean.peak_hand_force()
        stop = "never" if math.isnan(clean.stop_s) else f"{clean.stop_s:.3f} s"
        rows.append(
            f"| {mode} | none | {stop} | {clean.cause or '-'} | {clean_peak:.1f} N | "
            f"{np.max(np.abs(clean.load_position)) * 1000:.0f} mm | "
            f"{'met' if math.isnan(clean.stop_s) else 'STOPPED'} |"
        )
        ok &= math.isnan(clean.stop_s)
        for fault in (*FAULTS, STALL_FAULT):
            run = simulate_fault(
                params, controller, hand_motion(motion), grip, fault, fault_s=FAULT_S
            )
            after = run.peak_hand_force(FAULT_S)
            before = float(np.max(np.abs(run.hand_force[run.t < FAULT_S])))
            delay = run.stop_s - FAULT_S
            zero_in_time = not math.isnan(delay) and run.last_torque_s() - FAULT_S <= 0.25
            felt_ok = after <= clean_peak + 20.0
            travel = float(np.max(np.abs(run.load_position)))
            met = (zero_in_time or felt_ok) and after < HAND_LIMIT_N and travel < TRAVEL_M
            ok &= met
            cause = short(run.cause)
            rows.append(
                f"| {mode} | {fault} | "
                f"{'never' if math.isnan(delay) else f'{delay:.3f} s'} | {cause} | "
                f"{before:.1f} / {after:.1f} N | "
                f"{travel * 1000:.0f} mm | {'met' if met else 'MISSED'} |"
            )
    return rows, ok


def false_stops(motion: str, grip: HandCoupling, stages: int, seed: int) -> list[str]:
    """Fault-free runs on stages off the model: how many stop, and on what."""
    params = ActuatorParams()
    rng = np.random.default_rng(seed)
    lines = []
    for label, spread in (("Kt +-10 %, Table 1 exact", 0.0), ("Kt +-10 %, others +-30 %", 0.3)):
        stops: list[str] = []
        for _ in range(stages):
            plant = dataclasses.replace(
                params,
                **{n: getattr(params, n) * rng.uniform(1 - spread, 1 + spread) for n in PERTURBED},
            )
            error = float(rng.choice([-0.1, 0.1]))
            for mode in ("spring", "estimate"):
                controller = make_controller(mode, params, 1e-3, torque_limit=TORQUE_LIMIT)
                run = simulate_fault(
                    params,
                    controller,
                    hand_motion(motion),
                    grip,
                    None,
                    plant=plant,
                    torque_constant_error=error,
                )
                if run.cause:
                    stops.append(short(run.cause))
        lines.append(
            f"{label}: {len(stops)} of {2 * stages} fault-free runs stopped"
            + (f" ({', '.join(sorted(set(stops)))})" if stops else "")
        )
    return lines


def main() -> int:
    """The tables; exit status 1 when a fault run missed a bar."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--motion", default="slow_oscillation")
    parser.add_argument("--stiffness", type=float, default=2000.0, help="grip, N/m")
    parser.add_argument("--damping", type=float, default=50.0, help="grip, N s/m")
    parser.add_argument("--stages", type=int, default=12, help="random stages per case")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    grip = HandCoupling(args.stiffness, args.damping)
    print(f"hand: {args.motion}, grip {grip.label}; fault at {FAULT_S:g} s\n")
    rows, ok = fault_table(args.motion, grip)
    print("\n".join(rows))
    print()
    print("\n".join(false_stops(args.motion, grip, args.stages, args.seed)))
    if not ok:
        print("\nA fault run missed a bar (MISSED above).")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
