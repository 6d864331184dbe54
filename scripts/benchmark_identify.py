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
within 3 reported sigmas.

Then records that are not the calibration (issue 16): on ``--stages`` stages
each of Jm..Ks off Table 1 by U(0.7, 1.3) (seed + 1), 30 s of a log chirp
(0.5-40 Hz), of a PRBS (10 ms bits) -- both non-periodic, peaking at half the
drive's torque -- and of a multisine of period 3 s (not the calibration's 2 s),
quantized encoders, identified with no options from Table 1
(:func:`rfsea_core.identification.identify_record`: windowed estimates and
the time-domain fit, or the periodic fit for a period it finds).  Target: the
default observer with the identified parameters at most 0.6 N RMS on the
thesis's case B (``thesis_drive``) simulated on the true stage.

The exit status is 1 if any target is not met.

Run:  .venv/bin/python scripts/benchmark_identify.py [--stages 8] [--duration 30] [--seed 10]
      [--part calibration|records|both]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from scipy import signal

import rfsea_core
from rfsea_core import identification as ident
from rfsea_core.command_guard import DriveLimits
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

#: Largest RMS error of the default observer on case B with parameters identified from a
#: record that is not the calibration, N.
MAX_CASE_B_RMS = 0.6
#: Length of those records, s.
RECORD_S = 30.0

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


def record_excitations(peak: float) -> dict[str, np.ndarray]:
    """The torques of the records that are not the calibration, at 1 kHz, peak ``peak`` N m."""
    dt = 1e-3
    t = np.arange(int(round(RECORD_S / dt))) * dt
    bits = np.random.default_rng(1).choice([-1.0, 1.0], t.size // 10 + 1)
    multisine = ident.CalibrationExcitation(peak_torque=peak, period_s=3.0, fade_in_s=1.0)
    return {
        "log chirp": peak * signal.chirp(t, 0.5, RECORD_S, 40.0, method="logarithmic"),
        "PRBS": peak * np.repeat(bits, 10)[: t.size],
        "multisine 3 s": multisine(t),
    }


def case_b_rms(true: rfsea_core.ActuatorParams, params: rfsea_core.ActuatorParams) -> float:
    """RMS error [N] of the default observer with ``params`` on case B simulated on ``true``."""
    dt = 1e-3
    run = SCENARIOS["thesis_drive"].run(true, dt, seed=3)
    estimate = rfsea_core.make_observer("kalman", params, dt).run(
        run.motor_angle, run.spring_deformation, run.motor_torque
    )
    return rms_error(estimate, run.external_force, dt)


def records_part(stages: int, seed: int) -> None:
    """Identification from records that are not the calibration; the case B target."""
    table1 = rfsea_core.ActuatorParams()
    peak = 0.5 * DriveLimits().max_torque(table1.torque_constant)
    torques = record_excitations(peak)
    print(
        f"records that are not the calibration: {stages} stages (each of Jm..Ks x U(0.7, 1.3), "
        f"seed {seed}), {RECORD_S:g} s at 1 kHz, quantized, peak torque {peak * 1e3:.1f} mN m "
        "(half the drive's), identified from Table 1 with no options\n"
    )
    rng = np.random.default_rng(seed)
    worst = {name: 0.0 for name in torques}
    started = time.perf_counter()
    header = "".join(f"{ident.SYMBOLS[n]:>7}" for n in ident.IDENTIFIED)
    print(f"  {'stage':<6}{'record':<15}{'how':<10}{header}   case B RMS true / identified")
    for stage in range(stages):
        factors = rng.uniform(0.7, 1.3, len(ident.IDENTIFIED))
        true = table1.replace(
            **{name: getattr(table1, name) * k for name, k in zip(ident.IDENTIFIED, factors)}
        )
        with_true = case_b_rms(true, true)
        for name, torque in torques.items():
            dt = 1e-3
            run = rfsea_core.simulate(true, torque.size, dt, motor_torque=torque, seed=stage)
            found = ident.identify_record(
                run.motor_torque, run.motor_angle, run.spring_deformation, dt, table1
            )
            identified = found.result.params
            errors = "".join(
                f"{100 * (getattr(identified, n) / getattr(true, n) - 1):>+7.2f}"
                for n in ident.IDENTIFIED
            )
            how = "windowed" if found.period_s is None else f"T={found.period_s:g} s"
            rms = case_b_rms(true, identified)
            worst[name] = max(worst[name], rms)
            print(f"  {stage:<6}{name:<15}{how:<10}{errors}   {with_true:.3f} / {rms:.3f} N")
    print(f"  (parameter errors in %; {time.perf_counter() - started:.0f} s)\n\nTargets:")
    for name, rms in worst.items():
        print(
            f"  {name}: worst case B RMS with the identified parameters {rms:.3f} N (target "
            f"{MAX_CASE_B_RMS:g} N): "
            + verdict(rms <= MAX_CASE_B_RMS, f"case B within {MAX_CASE_B_RMS:g} N from a {name}")
        )


def main() -> int:
    """Run the benchmark and print the tables; 1 if a target is not met."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--stages", type=int, default=8, help="random stages (default 8)")
    parser.add_argument("--duration", type=float, default=30.0, help="calibration run, s")
    parser.add_argument("--seed", type=int, default=10, help="seed of the stages (default 10)")
    parser.add_argument(
        "--part",
        choices=("calibration", "records", "both"),
        default="both",
        help="the calibration run, the records that are not one, or both (default)",
    )
    args = parser.parse_args()
    if args.part != "records":
        calibration_part(args)
    if args.part != "calibration":
        print()
        records_part(args.stages, args.seed + 1)
    if UNMET:
        print("\nNOT met: " + "; ".join(UNMET))
        return 1
    print("\nall targets met")
    return 0


def calibration_part(args: argparse.Namespace) -> None:
    """The calibration run on stages off by U(0.6, 1.4): parameters, sigmas, observer ratios."""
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


if __name__ == "__main__":
    sys.exit(main())
