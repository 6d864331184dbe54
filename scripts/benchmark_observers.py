#!/usr/bin/env python3
"""Benchmark of the force observers (a script, not a test).

1. Accuracy: for each scenario, the RMS error against the true force of the
   spring force, the thesis LFO, the full LFO, the thesis Kalman, the default
   Kalman and the smoother, with and without encoder quantization.
2. Runs of lost samples (the live-robustness targets), a long gap, corrupt
   readings, and how fast an observer is ready after it is built.
3. Streaming cost per sample per axis of each observer's ``update``, side by
   side in one run with filterpy's KalmanFilter (predict + update) on the same
   model, the same sample count and the same inputs; and of the Kalman
   observer's full-covariance step (after a gap).

Run:  .venv/bin/python scripts/benchmark_observers.py [--samples 20000] [--repeats 5]

Every target is marked met or NOT met; the exit status is 1 if any is not met
(the cost target depends on the machine: 2 busy cores are slower than 1 idle one).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

import rfsea_core
from rfsea_core.evaluation import compare, rms_table
from rfsea_core.scenarios import SCENARIOS

#: The targets not met in this run (see :func:`verdict`).
UNMET: list[str] = []


def verdict(met: bool, target: str) -> str:
    """``met`` or ``NOT met``; a target not met is remembered for the summary and exit status."""
    if not met:
        UNMET.append(target)
    return "met" if met else "NOT met"


def accuracy_table(params: rfsea_core.ActuatorParams, dt: float) -> None:
    """RMS errors of every compared estimate in every scenario, quantized and exact."""
    print("RMS error against the true external force [N], 1 kHz, first 0.2 s left out")
    for quantized in (True, False):
        rows = [
            (name, compare(sc.run(params, dt, quantize=quantized), params, dt).rms)
            for name, sc in SCENARIOS.items()
        ]
        encoders = "quantized encoders" if quantized else "exact encoders"
        print(f"\n{encoders}:\n" + rms_table("scenario", rows))
    print()


def dropped_samples_table(params: rfsea_core.ActuatorParams, dt: float) -> None:
    """Errors when a share of the samples is lost at random (seeded), quantized case B."""
    result = SCENARIOS["thesis_drive"].run(params, dt)
    rng = np.random.default_rng(1)
    print("Samples dropped at random, thesis_drive (quantized): RMS error [N] after 0.2 s")
    print(f"{'dropped':<10}" + "".join(f"{k:>12}" for k in ("lfo", "kalman", "smoother")))
    for fraction in (0.0, 0.02, 0.3):
        keep = np.sort(
            rng.choice(
                result.stamps_ns.size,
                int(round((1 - fraction) * result.stamps_ns.size)),
                replace=False,
            )
        )
        stamps = result.stamps_ns[keep]
        start = int(np.searchsorted(stamps, 200_000_000))
        row = f"{fraction:<10.0%}"
        for kind in ("lfo", "kalman", "smoother"):
            estimate = rfsea_core.make_observer(kind, params, dt).run(
                result.motor_angle[keep],
                result.spring_deformation[keep],
                result.motor_torque[keep],
                stamps_ns=stamps,
            )
            row += (
                f"{np.sqrt(np.mean((estimate - result.external_force[keep])[start:] ** 2)):>12.3f}"
            )
        print(row)
    print()


def lost_runs(n: int, length: int, every: int, offset: int = 137) -> np.ndarray:
    """A kept-sample mask of ``n``: runs of ``length`` lost every ``every``, from ``offset``."""
    keep = np.ones(n, bool)
    for start in range(offset, n, every):
        keep[start : start + length] = False
    return keep


#: The live-robustness cases: (label, kept-sample mask maker, target RMS N).
LOSS_CASES = [
    ("10 ms lost every ~100 ms", lambda n: lost_runs(n, 10, 100), 1.0),
    ("25 ms lost every ~150 ms", lambda n: lost_runs(n, 25, 150), 1.0),
    ("60 ms lost every ~400 ms", lambda n: lost_runs(n, 60, 400), 2.0),
    (
        "one 0.5 s gap",
        lambda n: np.r_[np.ones(2500, bool), np.zeros(500, bool), np.ones(n - 3000, bool)],
        2.0,
    ),
]


def lost_runs_table(params: rfsea_core.ActuatorParams, dt: float) -> None:
    """RMS error over the received samples (after 0.2 s), thesis case B for 6 s, quantized."""
    import dataclasses

    sim = dataclasses.replace(SCENARIOS["thesis_drive"], duration_s=6.0).run(params, dt)
    n = sim.stamps_ns.size
    print(
        "Runs of lost samples, thesis_drive (quantized, 6 s): "
        "RMS error [N] over the received samples after 0.2 s"
    )
    print(
        f"{'case':<28}{'spring':>9}{'lfo':>9}{'kalman':>9}{'max err':>9}{'std max':>9}{'target':>8}"
    )
    for label, make, target in LOSS_CASES:
        keep = make(n)
        stamps = sim.stamps_ns[keep]
        late = stamps >= 200_000_000
        truth = sim.external_force[keep][late]
        args = (sim.motor_angle[keep], sim.spring_deformation[keep], sim.motor_torque[keep])
        lfo = rfsea_core.make_observer("lfo", params, dt).run(*args, stamps_ns=stamps)[late]
        record = rfsea_core.make_observer("kalman", params, dt).run_detailed(
            *args, stamps_ns=stamps
        )
        kalman = record.force[late]
        spring = params.spring_stiffness * sim.spring_deformation[keep][late]
        rms = lambda e: float(np.sqrt(np.mean(e**2)))  # noqa: E731
        error = rms(kalman - truth)
        print(
            f"{label:<28}{rms(spring - truth):>9.2f}{rms(lfo - truth):>9.2f}{error:>9.3f}"
            f"{np.abs(kalman - truth).max():>9.1f}{np.nanmax(record.std[late]):>9.1f}"
            f"{f'<= {target:g}':>8} {verdict(error <= target, f'lost runs: {label}')}"
        )
    print()


def corrupt_table(params: rfsea_core.ActuatorParams, dt: float) -> None:
    """One corrupt reading at 2 s in case B: the largest error within 0.5 s, and after."""
    sim = SCENARIOS["thesis_drive"].run(params, dt)
    k = 2000
    cases = {
        "spring encoder +1 mm": (1, 1e-3),
        "motor encoder +100 counts": (0, 100 * params.motor_angle_quantum),
        "motor angle 1e300": (0, 1e300),
    }
    print("One corrupt reading at 2 s, thesis_drive (quantized): largest |error| [N]")
    print(f"{'reading':<28}{'rejected as':>14}{'within 0.5 s':>14}{'later':>9}{'target':>10}")
    for label, (column, value) in cases.items():
        readings = [sim.motor_angle.copy(), sim.spring_deformation.copy()]
        readings[column][k] = value if value == 1e300 else readings[column][k] + value
        obs = rfsea_core.make_observer("kalman", params, dt)
        estimate, reason = np.empty(sim.stamps_ns.size), "-"
        for i in range(sim.stamps_ns.size):
            try:
                estimate[i] = obs.update(
                    readings[0][i], readings[1][i], sim.motor_torque[i], int(sim.stamps_ns[i])
                )
            except rfsea_core.SampleRejected as err:
                estimate[i], reason = obs.estimate, err.reason
        error = np.abs(estimate - sim.external_force)
        within = error[k : k + 500].max()
        print(
            f"{label:<28}{reason:>14}{within:>14.2f}{error[k + 500 :].max():>9.2f}{'<= 20':>10} "
            f"{verdict(within <= 20, f'corrupt reading: {label}')}"
        )
    print()


def startup_table(params: rfsea_core.ActuatorParams, dt: float) -> None:
    """How long building an observer takes, and how many samples until its std has settled."""
    sim = SCENARIOS["thesis_drive"].run(params, dt)
    print("Start-up, thesis_drive (quantized)")
    for kind in ("kalman", "lfo"):
        start = time.perf_counter()
        obs = rfsea_core.make_observer(kind, params, dt)
        built = time.perf_counter() - start
        record = obs.run_detailed(sim.motor_angle, sim.spring_deformation, sim.motor_torque)
        line = f"  {kind:<8} built in {built * 1e3:.1f} ms"
        if kind == "kalman":
            settled = int(np.argmax(record.std <= 1.1 * obs.force_std))
            error = np.abs(record.force - sim.external_force)
            line += (
                f"; std within 10 % of its steady {obs.force_std:.2f} N after {settled} samples; "
                f"largest error after 50 ms {error[50:].max():.1f} N, "
                f"after 200 ms {error[200:].max():.1f} N"
            )
        print(line)
    print()


def jitter_table(params: rfsea_core.ActuatorParams, dt: float, jitter_s: float = 50e-6) -> None:
    """Errors with stamps that jitter by up to +-jitter_s (the samples really taken at those times).

    The plant runs on a 10 us grid; sample k is taken at k dt + jitter_k (a multiple of 10 us) and
    its torque (the thesis's 8 Hz drive) is held until the next sample, as a drive would.
    """
    fine = 1e-5
    n = 3000
    rng = np.random.default_rng(7)
    steps = int(round(dt / fine))
    max_shift = int(round(jitter_s / fine))
    indices = np.arange(n) * steps + rng.integers(-max_shift, max_shift + 1, n)
    indices[0] = 0
    sample_times = indices * fine
    drive = SCENARIOS["thesis_drive"].motor_current
    sample_torque = params.torque_constant * drive(sample_times)
    fine_torque = sample_torque[
        np.searchsorted(indices, np.arange(indices[-1] + 1), side="right") - 1
    ]
    print(
        f"Stamps jittered by up to +-{jitter_s * 1e6:.0f} us, thesis_drive: "
        "RMS error [N] after 0.2 s"
    )
    print(f"{'encoders':<10}" + "".join(f"{k:>12}" for k in ("lfo", "kalman", "smoother")))
    for quantize in (False, True):
        sim = rfsea_core.simulate(
            params,
            indices[-1] + 1,
            fine,
            motor_torque=fine_torque,
            external_force=SCENARIOS["thesis_drive"].external_force,
            substeps=1,
            sensors=rfsea_core.SensorModel(quantize=quantize),
        )
        stamps = (indices * int(round(fine * 1e9))).astype(np.int64)
        start = int(np.searchsorted(stamps, 200_000_000))
        row = f"{'quantized' if quantize else 'exact':<10}"
        for kind in ("lfo", "kalman", "smoother"):
            estimate = rfsea_core.make_observer(kind, params, dt).run(
                sim.motor_angle[indices],
                sim.spring_deformation[indices],
                sample_torque,
                stamps_ns=stamps,
            )
            row += (
                f"{np.sqrt(np.mean((estimate - sim.external_force[indices])[start:] ** 2)):>12.3f}"
            )
        print(row)
    print()


def time_update(obs, columns: list[tuple[float, float, float]], repeats: int) -> float:
    """Best-of-``repeats`` seconds per sample of obs.update over the columns."""
    best = float("inf")
    for _ in range(repeats):
        obs.reset()
        update = obs.update
        start = time.perf_counter()
        for angle, deformation, torque in columns:
            update(angle, deformation, torque)
        best = min(best, (time.perf_counter() - start) / len(columns))
    return best


def time_filterpy(
    observer: rfsea_core.KalmanObserver, columns: list[tuple[float, float, float]], repeats: int
) -> float:
    """Filterpy's KalmanFilter on the same scaled model: predict(u) + update(z) per sample."""
    from filterpy.kalman import KalmanFilter

    design = observer.design
    ad, bd, qd = design.discrete_scaled(design.dt)
    _, _, c, _, r = design.continuous_scaled()
    scale = design.scales[:2]
    measurements = [np.array([[a * scale[0]], [x * scale[1]]]) for a, x, _ in columns]
    torques = [np.array([[t]]) for _, _, t in columns]
    best = float("inf")
    for _ in range(repeats):
        kf = KalmanFilter(dim_x=design.n_states, dim_z=2, dim_u=1)
        kf.F, kf.B, kf.H, kf.Q, kf.R = ad, bd, c, qd, r
        kf.P = observer.steady.prior.copy()  # the steady gain from the start, like the fast path
        start = time.perf_counter()
        previous = torques[0]
        for z, u in zip(measurements, torques):
            kf.predict(u=previous)
            kf.update(z)
            previous = u
        best = min(best, (time.perf_counter() - start) / len(columns))
    return best


def cost_table(params: rfsea_core.ActuatorParams, dt: float, samples: int, repeats: int) -> None:
    """Streaming cost per sample of each observer, and of filterpy's filter on the same model."""
    import dataclasses

    # one continuous trajectory (a tiled one jumps at each repeat, which the gate refuses)
    result = dataclasses.replace(SCENARIOS["thesis_drive"], duration_s=samples * dt).run(params, dt)
    columns = list(
        zip(
            result.motor_angle.tolist(),
            result.spring_deformation.tolist(),
            result.motor_torque.tolist(),
        )
    )[:samples]
    default = rfsea_core.make_observer("kalman", params, dt)
    rows = [("kalman (default, 7 states)", time_update(default, columns, repeats))]
    for kind in ("kalman_thesis", "lfo", "lfo_thesis"):
        rows.append(
            (kind, time_update(rfsea_core.make_observer(kind, params, dt), columns, repeats))
        )
    full = rfsea_core.make_observer("kalman", params, dt, settled_tolerance=0.0)
    rows.append(("kalman, full covariance (after gaps)", time_update(full, columns, repeats)))
    filterpy_cost = time_filterpy(default, columns, repeats)
    rows.append(("filterpy KalmanFilter, same model", filterpy_cost))
    print(
        "Streaming cost per sample per axis "
        f"(best of {repeats} runs of {samples} samples, one process)"
    )
    for label, cost in rows:
        print(
            f"  {label:<36}{cost * 1e6:8.2f} us   {filterpy_cost / cost:6.1f}x faster than filterpy"
            if cost is not filterpy_cost
            else f"  {label:<36}{cost * 1e6:8.2f} us"
        )
    print(
        f"  target: default observer <= 5 us per sample per axis: "
        f"{verdict(rows[0][1] <= 5e-6, 'cost of the default observer')} "
        f"({rows[0][1] * 1e6:.2f} us)"
    )


def main() -> int:
    """Print every table (with ``--skip-accuracy``, only the streaming cost)."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--skip-accuracy", action="store_true")
    args = parser.parse_args()
    params = rfsea_core.ActuatorParams()
    dt = 1e-3
    if not args.skip_accuracy:
        accuracy_table(params, dt)
        dropped_samples_table(params, dt)
        jitter_table(params, dt)
        lost_runs_table(params, dt)
        corrupt_table(params, dt)
        startup_table(params, dt)
    cost_table(params, dt, args.samples, args.repeats)
    print("targets not met: " + ("; ".join(UNMET) if UNMET else "none"))
    return 1 if UNMET else 0


if __name__ == "__main__":
    sys.exit(main())
