#!/usr/bin/env python3
"""Benchmark of the fixed-lag smoother (a script, not a test).

1. Accuracy per lag: RMS error against the true external force (first 0.2 s
   left out) of the causal Kalman observer, the fixed-lag smoother at each lag
   and the full RTS smoother, on every benchmark scenario (quantized encoders,
   1 kHz), and on the thesis drive as a live graph delivers it (runs of lost
   samples of 10-60 ms, 5 % scattered drops, one long gap that restarts).
2. Streaming cost per sample per axis: the causal observer's ``update`` and the
   smoother's ``update`` (which runs the same forward filter) at each lag, side
   by side in one run on the same samples, best of ``--repeats``.

Run:  .venv/bin/python scripts/benchmark_smoother.py [--lags-ms 0 20 50 100 200]
                                                   [--samples 20000] [--repeats 3]

Targets (each marked met or NOT met; the exit status is 1 if any is not met):
at every lag > 0 the smoother's error is below the causal observer's; at
200 ms it is within 10 % of the RTS smoother's gain over the causal observer,
from either side (the RTS smoother is the best estimate for the model's force
process, not for a scenario's force: a fixed-lag one can come out a little
below it); at 200 ms a sample costs at most 200 us (a fifth of a 1 kHz
period, one axis).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np

import rfsea_core
from rfsea_core.evaluation import rms_error
from rfsea_core.scenarios import SCENARIOS

DT = 1e-3

#: The targets not met in this run.
UNMET: list[str] = []


def verdict(met: bool, target: str) -> str:
    """``met`` or ``NOT met``; a target not met is remembered for the exit status."""
    if not met:
        UNMET.append(target)
    return "met" if met else "NOT met"


def lossy(result: rfsea_core.SimulationResult, seed: int = 3):
    """(columns, stamps, truth) of a record as a live graph delivers it: runs of lost samples."""
    n = result.times.size
    rng = np.random.default_rng(seed)
    keep = np.ones(n, dtype=bool)
    start = 300
    while start < n:
        length = int(rng.integers(10, 61))
        keep[start : start + length] = False
        start += length + int(rng.integers(200, 800))
    keep[rng.random(n) < 0.05] = False
    keep[n // 2 : n // 2 + 300] = False  # one gap past reset_after_s: a restart
    keep[:2] = True
    stamps = np.arange(n, dtype=np.int64) * int(DT * 1e9)
    columns = (result.motor_angle[keep], result.spring_deformation[keep], result.motor_torque[keep])
    return columns, stamps[keep], result.external_force[keep]


def accuracy(params: rfsea_core.ActuatorParams, lags_ms: list[float]) -> None:
    """RMS errors per scenario: causal, fixed-lag per lag, RTS."""
    header = ["causal"] + [f"{lag:g} ms" for lag in lags_ms] + ["RTS"]
    print("RMS error against the true external force [N], quantized encoders, 1 kHz")
    print(f"  {'case':<24}" + "".join(f"{h:>10}" for h in header))
    cases = [(name, sc.run(params, DT), False) for name, sc in SCENARIOS.items()]
    cases.append(("thesis_drive, lossy", SCENARIOS["thesis_drive"].run(params, DT), True))
    shares: list[float] = []
    for name, result, lose in cases:
        if lose:
            columns, stamps, truth = lossy(result)
        else:
            columns = (result.motor_angle, result.spring_deformation, result.motor_torque)
            stamps, truth = None, result.external_force

        def error(kind: str, **settings: float) -> float:
            obs = rfsea_core.make_observer(kind, params, DT, **settings)
            return rms_error(obs.run(*columns, stamps_ns=stamps), truth, DT)

        causal, rts = error("kalman"), error("smoother")
        lagged = [error("fixed_lag", lag_s=lag * 1e-3) for lag in lags_ms]
        row = [causal, *lagged, rts]
        print(f"  {name:<24}" + "".join(f"{v:10.4f}" for v in row))
        for lag, value in zip(lags_ms, lagged):
            if lag > 0 and not value < causal:
                verdict(False, f"{name}: {lag:g} ms not below the causal error")
        if 200.0 in lags_ms and causal > rts:
            share = (causal - lagged[lags_ms.index(200.0)]) / (causal - rts)
            shares.append(share)
            if abs(share - 1.0) > 0.1:
                verdict(False, f"{name}: 200 ms gets {share:.0%} of the RTS gain")
    print(
        "  target: every lag > 0 below causal, 200 ms within 10 % of the RTS gain: "
        + ("met" if not UNMET else "NOT met (" + "; ".join(UNMET) + ")")
    )
    if shares:
        print(
            f"  share of the RTS gain at 200 ms: {min(shares):.1%} to {max(shares):.1%} "
            "(above 100 %: below the RTS error)"
        )
    print()


def time_updates(update, columns: list[tuple[float, float, float]], repeats: int, reset) -> float:
    """Best-of-``repeats`` seconds per sample of ``update`` over the columns."""
    best = float("inf")
    for _ in range(repeats):
        reset()
        start = time.perf_counter()
        for angle, deformation, torque in columns:
            update(angle, deformation, torque)
        best = min(best, (time.perf_counter() - start) / len(columns))
    return best


def cost(
    params: rfsea_core.ActuatorParams, lags_ms: list[float], samples: int, repeats: int
) -> None:
    """Per-sample cost of the causal observer and of the smoother at each lag, one run."""
    result = dataclasses.replace(SCENARIOS["thesis_drive"], duration_s=samples * DT).run(params, DT)
    columns = list(
        zip(
            result.motor_angle.tolist(),
            result.spring_deformation.tolist(),
            result.motor_torque.tolist(),
        )
    )[:samples]
    causal = rfsea_core.make_observer("kalman", params, DT)
    base = time_updates(causal.update, columns, repeats, causal.reset)
    print(f"Streaming cost per sample per axis (best of {repeats} runs of {len(columns)} samples)")
    print(f"  {'causal kalman (update)':<34}{base * 1e6:9.2f} us")
    costs = {}
    for lag in lags_ms:
        smoother = rfsea_core.make_observer("fixed_lag", params, DT, lag_s=lag * 1e-3)
        costs[lag] = time_updates(smoother.update, columns, repeats, smoother.reset)
        print(
            f"  {f'fixed-lag {lag:g} ms (L = {smoother.lag})':<34}{costs[lag] * 1e6:9.2f} us"
            f"   {costs[lag] / base:5.1f}x the causal observer"
        )
    if 200.0 in costs:
        print(
            "  target: 200 ms lag <= 200 us per sample per axis: "
            f"{verdict(costs[200.0] <= 200e-6, 'cost at 200 ms')} ({costs[200.0] * 1e6:.1f} us)"
        )
    print()


def main() -> int:
    """Print both tables; exit status 1 if a target is not met."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--lags-ms", type=float, nargs="+", default=[0, 20, 50, 100, 200])
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--skip-accuracy", action="store_true", help="only the cost table")
    args = parser.parse_args()
    params = rfsea_core.ActuatorParams()
    if not args.skip_accuracy:
        accuracy(params, args.lags_ms)
    cost(params, args.lags_ms, args.samples, args.repeats)
    if UNMET:
        print("targets not met: " + "; ".join(UNMET))
        return 1
    print("all targets met")
    return 0


if __name__ == "__main__":
    sys.exit(main())
