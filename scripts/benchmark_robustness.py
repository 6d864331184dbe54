#!/usr/bin/env python3
"""Benchmark: the observers on stages that are not their model (a script, not a test).

The parameter file is Table 1 throughout; the simulated stage is not:

- exactly the model;
- the torque constant 10 % off, either way (the drive applies 1.1 or 0.9 times
  the torque the joint states record);
- Coulomb friction, 3 mN m at the motor and 2 N at the load (and the same with
  that friction written in the parameter file; and with a 30 % Stribeck
  breakaway on top);
- every mechanical parameter (Jm, Bm, Ml, Bl, Ms, Bs, Ks) up to 30 % off
  Table 1 (seeded draws).

For the thesis's case B (50 N at 1 Hz, motor driven 2 A at 8 Hz) and two
human-like pushes (12 N over 2 s, 45 N over 0.5 s, motor driven), 1 kHz,
quantized encoders: the RMS error against the true external force of the
default ``kalman``, of the Kalman observer without the motor-side
disturbance (the package's previous default), of the LFO and of the spring
force, and the share of the default's samples whose error lies within
3 sigma (its ``estimate_std``).  Then the streaming cost per sample of both
Kalman variants, side by side in one run.

Run:  .venv/bin/python scripts/benchmark_robustness.py [--quick]

Every target is marked met or NOT met; the exit status is 1 if any is not met.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any, NamedTuple

import numpy as np

import rfsea_core
from rfsea_core.evaluation import SETTLE_S
from rfsea_core.plant import StageImperfections
from rfsea_core.scenarios import (
    FRICTION_STAGE,
    KT_HIGH_STAGE,
    KT_LOW_STAGE,
    SCENARIOS,
    STRIBECK_STAGE,
)

#: The Kalman observer without the motor-side disturbance: the package's previous default
#: (a double-integrated random-walk force at 20 Hz, trusting the motor torque).
FORCE_ONLY = {
    "force_model": "double_integrated_random_walk",
    "force_bandwidth_hz": 20.0,
    "motor_disturbance_bandwidth_hz": 0.0,
    "friction_adaptation_s": 0.0,
}

#: The mechanical parameters drawn off Table 1 in the "parameters off" cases.
MECHANICAL = (
    "motor_inertia",
    "motor_damping",
    "load_mass",
    "load_damping",
    "spring_mass",
    "spring_damping",
    "spring_stiffness",
)

UNMET: list[str] = []


def verdict(met: bool, target: str) -> str:
    """``met`` or ``NOT met``; a target not met is remembered for the exit status."""
    if not met:
        UNMET.append(target)
    return "met" if met else "NOT met"


class StageCase(NamedTuple):
    """A simulated stage: its truth (params and imperfections), the file the observers get."""

    label: str
    truth: rfsea_core.ActuatorParams
    stage: StageImperfections
    known: rfsea_core.ActuatorParams
    target_n: float | None


def off_table1(seed: int, spread: float = 0.3) -> rfsea_core.ActuatorParams:
    """Table 1 with every mechanical parameter scaled by a factor within 1 +- spread (seeded)."""
    table1 = rfsea_core.ActuatorParams()
    rng = np.random.default_rng(seed)
    factors = 1.0 + rng.uniform(-spread, spread, len(MECHANICAL))
    return table1.replace(
        **{name: getattr(table1, name) * f for name, f in zip(MECHANICAL, factors)}
    )


def stage_cases(draws: int) -> list[StageCase]:
    """The stages of the table, with their RMS targets (None: none set)."""
    table1 = rfsea_core.ActuatorParams()
    friction_known = table1.replace(
        motor_coulomb_friction=FRICTION_STAGE.motor_coulomb_friction,
        load_coulomb_friction=FRICTION_STAGE.load_coulomb_friction,
    )
    perfect = StageImperfections()
    cases = [
        StageCase("exactly the model", table1, perfect, table1, 0.6),
        StageCase("Kt 10 % high", table1, KT_HIGH_STAGE, table1, 1.5),
        StageCase("Kt 10 % low", table1, KT_LOW_STAGE, table1, 1.5),
        StageCase("Coulomb 3 mN m + 2 N", table1, FRICTION_STAGE, table1, 3.5),
        StageCase("the same, in the file", table1, FRICTION_STAGE, friction_known, 1.0),
        StageCase("+ 30 % Stribeck", table1, STRIBECK_STAGE, table1, None),
    ]
    cases += [
        StageCase(f"params 30 % off, draw {seed}", off_table1(seed), perfect, table1, None)
        for seed in range(draws)
    ]
    return cases


def rms(error: np.ndarray) -> float:
    """Root-mean-square, N."""
    return float(np.sqrt(np.mean(error**2)))


def accuracy_table(settings: dict[str, Any], draws: int, scenarios: list[str]) -> None:
    """RMS errors [N] of every estimate on every stage, and the default's 3-sigma share."""
    dt = 1e-3
    start = int(round(SETTLE_S / dt))
    columns = ("kalman", "force-only", "lfo", "spring", "in 3 sigma")
    for name in scenarios:
        scenario = SCENARIOS[name]
        print(f"{name}: {scenario.description}; RMS error [N] after {SETTLE_S:g} s, 1 kHz")
        print(f"{'stage':<30}" + "".join(f"{c:>12}" for c in columns) + f"{'target':>9}")
        for case in stage_cases(draws):
            sim = scenario.on_stage(case.stage).run(case.truth, dt)
            # the drive's record: the torque the parameter file's Kt makes of the current
            args = (sim.motor_angle, sim.spring_deformation, sim.motor_torque)
            truth = sim.external_force[start:]
            default = rfsea_core.make_observer("kalman", case.known, dt, **settings)
            record = default.run_detailed(*args)
            error = record.force[start:] - truth
            within = float(np.mean(np.abs(error) <= 3.0 * record.std[start:]))
            plain = rfsea_core.make_observer("kalman", case.known, dt, **FORCE_ONLY).run(*args)
            lfo = rfsea_core.make_observer("lfo", case.known, dt).run(*args)
            spring = case.known.spring_stiffness * sim.spring_deformation
            row = f"{case.label:<30}{rms(error):>12.2f}"
            row += "".join(
                f"{rms(estimate[start:] - truth):>12.2f}" for estimate in (plain, lfo, spring)
            )
            row += f"{within * 100:>11.1f}%"
            checks = [verdict(within >= 0.95, f"{name}, {case.label}: 95 % within 3 sigma")]
            if case.target_n is not None:
                row += f"{f'<= {case.target_n:g}':>9}"
                checks.insert(0, verdict(rms(error) <= case.target_n, f"{name}, {case.label}: RMS"))
            else:
                row += f"{'-':>9}"
            print(f"{row}  {' / '.join(checks)}")
        print()


def cost_table(settings: dict[str, Any], samples: int, repeats: int) -> None:
    """Streaming cost per sample of the default and the force-only Kalman, in one run."""
    params = rfsea_core.ActuatorParams()
    dt = 1e-3
    sim = SCENARIOS["thesis_drive"].with_duration(samples * dt).run(params, dt)
    columns = list(
        zip(sim.motor_angle.tolist(), sim.spring_deformation.tolist(), sim.motor_torque.tolist())
    )
    print(f"Streaming cost per sample (best of {repeats} runs of {samples} samples, case B)")
    costs = {}
    for label, kwargs in (("kalman (default)", settings), ("force-only kalman", FORCE_ONLY)):
        observer = rfsea_core.make_observer("kalman", params, dt, **kwargs)
        best = float("inf")
        for _ in range(repeats):
            observer.reset()
            update = observer.update
            begin = time.perf_counter()
            for angle, deformation, torque in columns:
                update(angle, deformation, torque)
            best = min(best, (time.perf_counter() - begin) / len(columns))
        costs[label] = best
        print(f"  {label:<22}{best * 1e6:8.2f} us")
    ratio = costs["kalman (default)"] / costs["force-only kalman"]
    print(f"  default / force-only: {ratio:.2f}")
    print()


def main() -> int:
    """Both tables; the exit status says whether every target was met."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="case B only, one draw")
    parser.add_argument("--draws", type=int, default=3, help="draws of the 30 %% off stages")
    parser.add_argument(
        "--settings", default="{}", help="observer settings for the default, JSON (exploring)"
    )
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    settings = json.loads(args.settings)
    scenarios = ["thesis_drive"] if args.quick else ["thesis_drive", "slow_push", "fast_push"]
    accuracy_table(settings, 1 if args.quick else args.draws, scenarios)
    cost_table(settings, args.samples, args.repeats)
    print("targets not met: " + ("; ".join(UNMET) if UNMET else "none"))
    return 1 if UNMET else 0


if __name__ == "__main__":
    sys.exit(main())
