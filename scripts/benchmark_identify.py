#!/usr/bin/env python3
"""Benchmark of ``rfsea identify`` on random simulated stages (a script, not a test).

For each of ``--stages`` stages whose Jm, Bm, Ml, Bl, Ms, Bs, Ks are each off
Table 1 by a uniform random factor in [0.6, 1.4] (seeded):

1. the ``calibration`` scenario (the multisine of :data:`rfsea_core.scenarios.CALIBRATION_TORQUE`,
   designed on Table 1, load free, ``--duration`` s, quantized encoders as in
   the thesis's Sec. 4.3) is simulated on the true stage and identified from
   Table 1 as the starting point, as ``rfsea identify`` does;
2. the table: true value, identified value, error %, reported uncertainty
   (1 sigma, %) and the error in reported sigmas;
3. the default observer (kalman) on the thesis's benchmark cases simulated on
   the true stage: its RMS error with the identified parameters against its
   RMS error with the true ones.

Targets (issue 10): Ks and Ml within 2 %, every other identified parameter
within 5 %, from a run of at most 30 s; the observer's RMS error with the
identified file within 10 % of that with the true parameters; every error
within 3 reported sigmas.  The exit status is 1 if any target is not met.

Run:  .venv/bin/python scripts/benchmark_identify.py [--stages 8] [--duration 30] [--seed 10]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

import rfsea_core
from rfsea_core import identification as ident
from rfsea_core.evaluation import rms_error
from rfsea_core.scenarios import CALIBRATION_TORQUE, SCENARIOS

#: Error targets per parameter, percent.
TARGETS = {
    name: 2.0 if name in ("spring_stiffness", "load_mass") else 5.0 for name in ident.IDENTIFIED
}
#: Largest error in reported sigmas.
MAX_SIGMAS = 3.0
#: Largest ratio of the observer's RMS error with identified over true parameters.
MAX_RMS_RATIO = 1.10
#: The benchmark cases for the observer (motor driven, an external force).
CASES = ("thesis_drive", "slow_push", "fast_push", "chirp")

UNMET: list[str] = []


def verdict(met: bool, target: str) -> str:
    """``met`` or ``NOT met``; a target not met is remembered for the exit status."""
    if not met:
        UNMET.append(target)
    return "met" if met else "NOT met"


def random_stage(rng: np.random.Generator) -> rfsea_core.ActuatorParams:
    """Table 1 with each identified parameter scaled by U(0.6, 1.4)."""
    table1 = rfsea_core.ActuatorParams()
    factors = rng.uniform(0.6, 1.4, len(ident.IDENTIFIED))
    return table1.replace(
        **{name: getattr(table1, name) * k for name, k in zip(ident.IDENTIFIED, factors)}
    )


def identify(
    true: rfsea_core.ActuatorParams, duration_s: float, seed: int
) -> tuple[ident.Identification, ident.TimeDomainCheck, float]:
    """Simulate the calibration run on ``true`` and identify it from Table 1."""
    dt = 1e-3
    run = SCENARIOS["calibration"].with_duration(duration_s).run(true, dt, seed=seed)
    ident.check_calibration_record(
        run.motor_torque,
        run.motor_angle,
        run.spring_deformation,
        true.transmission_ratio,
        travel_m=0.1,
    )
    settle = CALIBRATION_TORQUE.settle_s()
    response = ident.estimate_frequency_response(
        run.motor_torque,
        run.motor_angle,
        run.spring_deformation,
        dt,
        segment_s=CALIBRATION_TORQUE.period_s,
        settle_s=settle,
    )
    ident.check_coherence(response)
    result = ident.fit_parameters(response, rfsea_core.ActuatorParams())
    check = ident.time_domain_check(
        result.params,
        run.motor_torque,
        run.motor_angle,
        run.spring_deformation,
        dt,
        settle_s=settle,
    )
    load = run.spring_deformation + run.motor_angle / true.transmission_ratio
    return result, check, float(np.max(np.abs(load - load[0])))


def observer_ratios(
    true: rfsea_core.ActuatorParams, identified: rfsea_core.ActuatorParams
) -> dict[str, tuple[float, float]]:
    """RMS error [N] of the default observer with the true and the identified parameters."""
    dt = 1e-3
    out = {}
    for name in CASES:
        run = SCENARIOS[name].run(true, dt, seed=3)
        errors = []
        for params in (true, identified):
            estimate = rfsea_core.make_observer("kalman", params, dt).run(
                run.motor_angle, run.spring_deformation, run.motor_torque
            )
            errors.append(rms_error(estimate, run.external_force, dt))
        out[name] = (errors[0], errors[1])
    return out


def main() -> int:
    """Run the benchmark and print the tables; 1 if a target is not met."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--stages", type=int, default=8, help="random stages (default 8)")
    parser.add_argument("--duration", type=float, default=30.0, help="calibration run, s")
    parser.add_argument("--seed", type=int, default=10, help="seed of the stages (default 10)")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    print(
        f"rfsea identify on {args.stages} random stages (each of Jm..Ks x U(0.6, 1.4), seed "
        f"{args.seed}); calibration {args.duration:g} s at 1 kHz, quantized encoders; "
        f"excitation {CALIBRATION_TORQUE.min_frequency_hz:g}-"
        f"{CALIBRATION_TORQUE.max_frequency_hz:g} Hz, peak "
        f"{CALIBRATION_TORQUE.peak_torque * 1e3:.1f} mN m\n"
    )
    worst = {name: 0.0 for name in ident.IDENTIFIED}
    worst_sigmas = 0.0
    worst_ratio = 0.0
    started = time.perf_counter()
    for stage in range(args.stages):
        true = random_stage(rng)
        result, check, travel = identify(true, args.duration, seed=stage)
        print(
            f"stage {stage}: load travel {travel * 1e3:.1f} mm; time-domain fit motor angle "
            f"{check.motor_angle_fit:.2f} %, spring deformation "
            f"{check.spring_deformation_fit:.2f} %"
        )
        print(
            f"  {'parameter':<18}{'true':>12}{'identified':>12}{'error %':>9}{'+- %':>8}"
            f"{'sigmas':>8}"
        )
        for name in ident.IDENTIFIED:
            t, v, s = getattr(true, name), getattr(result.params, name), result.std[name]
            error = 100.0 * (v / t - 1.0)
            sigmas = abs(v - t) / s if s > 0 else float("inf")
            worst[name] = max(worst[name], abs(error))
            worst_sigmas = max(worst_sigmas, sigmas)
            print(f"  {name:<18}{t:>12.5g}{v:>12.5g}{error:>9.3f}{100 * s / v:>8.3f}{sigmas:>8.2f}")
        ratios = observer_ratios(true, result.params)
        cells = []
        for case, (with_true, with_identified) in ratios.items():
            ratio = with_identified / with_true
            worst_ratio = max(worst_ratio, ratio)
            cells.append(f"{case} {with_true:.3f} / {with_identified:.3f} N ({ratio:.3f})")
        print("  kalman RMS error, true / identified params: " + "; ".join(cells) + "\n")
    print(f"({time.perf_counter() - started:.0f} s)\n\nTargets:")
    for name in ident.IDENTIFIED:
        print(
            f"  {name:<18} worst error {worst[name]:6.3f} % (target {TARGETS[name]:g} %): "
            + verdict(worst[name] <= TARGETS[name], f"{name} within {TARGETS[name]:g} %")
        )
    print(
        f"  every error within {MAX_SIGMAS:g} reported sigmas: worst {worst_sigmas:.2f}: "
        + verdict(worst_sigmas <= MAX_SIGMAS, "errors within the reported uncertainty")
    )
    print(
        f"  observer RMS with identified / with true params: worst {worst_ratio:.3f} (target "
        f"{MAX_RMS_RATIO:g}): "
        + verdict(worst_ratio <= MAX_RMS_RATIO, "observer within 10 % of true parameters")
    )
    print(
        f"  calibration run {args.duration:g} s (target at most 30 s): "
        + verdict(args.duration <= 30.0, "run of at most 30 s")
    )
    if UNMET:
        print("\nNOT met: " + "; ".join(UNMET))
        return 1
    print("\nall targets met")
    return 0


if __name__ == "__main__":
    sys.exit(main())
