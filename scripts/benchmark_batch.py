#!/usr/bin/env python3
"""The speed-up of ``rfsea batch`` on this machine's cores: the same bags, 1 worker and N.

Simulates BAGS two-axis bags of the thesis's motor-driven case (quantized,
1 kHz, SECONDS each) into a temporary directory, then runs ``rfsea batch
replay`` (or ``report``/``identify`` with ``--command``) over them with one
worker, one bag after the other in this process, and with a pool of N
workers (default: the cores), each run into a fresh output directory, and
prints the wall times and their ratio, measured in one run.  The outputs of
both runs must agree (the same RMS errors in their summaries).  Exit status
1 if the speed-up is below ``--target`` (default 1.3 on 2 cores: the bags'
reading and writing share the machine's one disk and the start of the
worker processes is paid once).

    scripts/benchmark_batch.py [--bags 8] [--seconds 20] [--workers N] [--target 1.3]
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import tempfile
import time
from pathlib import Path

import rfsea_core
from rfsea_core.scenarios import scenario
from rfsea_ros.bag.simulated import write_simulation_bag
from rfsea_ros.cli.batch import run_batch


def simulate_bags(directory: Path, count: int, seconds: float) -> list[Path]:
    """``count`` two-axis thesis_drive bags of ``seconds`` each, different noise per bag."""
    params = rfsea_core.ActuatorParams()
    case = scenario("thesis_drive").with_duration(seconds)
    directory.mkdir(parents=True)
    bags = []
    for number in range(count):
        results = {
            axis: case.run(params, 1e-3, seed=100 * number + i) for i, axis in enumerate("xy")
        }
        bags.append(
            write_simulation_bag(
                directory / f"run_{number:03d}", results, {"x": params, "y": params}
            )
        )
    return bags


def summary(path: Path) -> list[dict[str, str]]:
    """The rows of a batch's summary.csv, in the bags' order."""
    with open(path / "summary.csv", encoding="utf-8") as stream:
        return sorted(csv.DictReader(stream), key=lambda row: (row["bag"], row["axis"]))


def main() -> int:
    """Simulate the bags, run the batch with one worker and with N, print the ratio."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--bags", type=int, default=8, help="how many bags (default 8)")
    parser.add_argument("--seconds", type=float, default=20.0, help="each bag's length, s")
    parser.add_argument("--workers", type=int, help="pool size (default: the cores)")
    parser.add_argument("--command", choices=("replay", "report"), default="replay")
    parser.add_argument("--target", type=float, default=1.3, help="least speed-up (default 1.3)")
    args = parser.parse_args()
    cores = len(os.sched_getaffinity(0))
    workers = args.workers or cores
    with tempfile.TemporaryDirectory(prefix="rfsea-batch-") as scratch:
        root = Path(scratch)
        started = time.perf_counter()
        bags = simulate_bags(root / "bags", args.bags, args.seconds)
        print(
            f"{len(bags)} bags of {args.seconds:g} s (2 axes, 1 kHz) simulated in "
            f"{time.perf_counter() - started:.1f} s; {cores} cores"
        )
        times = {}
        for label, count in (("1 worker", 1), (f"{workers} workers", workers)):
            output = root / f"out_{count}"
            started = time.perf_counter()
            outcome = run_batch(args.command, bags, output, workers=count)
            times[count] = time.perf_counter() - started
            failed = [r for r in outcome.results if r.status != "done"]
            if failed:
                print(f"{label}: {failed[0].bag}: {failed[0].status}: {failed[0].reason}")
                return 1
            print(
                f"rfsea batch {args.command}, {label}: {times[count]:.2f} s "
                f"({times[count] / len(bags):.2f} s per bag)"
            )
        same = summary(root / "out_1") == summary(root / f"out_{workers}")
        speedup = times[1] / times[workers]
        print(
            f"speed-up with {workers} workers: {speedup:.2f}x (target {args.target:g}x); "
            f"summaries {'identical' if same else 'DIFFER'}"
        )
    return 0 if same and speedup >= args.target else 1


if __name__ == "__main__":
    sys.exit(main())
