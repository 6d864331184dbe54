#!/usr/bin/env python3
"""Peak memory of ``rfsea report`` against the length of the bag (a script, not a test).

Writes synthetic 1 kHz bags of one axis (joint states, load cell, estimate and
spring force: four messages per sample, a smooth force with a motor-driven
oscillation) of each length in ``--minutes``, runs ``rfsea report`` on each in
a fresh process and prints that process's peak resident set size and time.
Bounded memory means the peak does not grow with the length.

Run:  .venv/bin/python scripts/measure_report_memory.py [--minutes 1 10] [--keep DIR]

Target (marked met or NOT met; exit status 1 if not): the longest bag's peak
RSS within 1.25x the shortest's.
"""

from __future__ import annotations

import argparse
import math
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rfsea_ros.bag.writer import BagWriter
from rfsea_ros.contract import joint_names
from rfsea_ros.ros.cdr import JointStateEncoder, WrenchStampedEncoder

KS = 141_350.0
NM = 7854.0

#: Run in the child: the report, then its own peak RSS (kB on Linux) on the last line.
CHILD = (
    "import resource, sys\n"
    "from rfsea_ros.cli.main import main\n"
    "status = main(['report', sys.argv[1], '-o', sys.argv[2], '-q'])\n"
    "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
    "sys.exit(status)\n"
)


def write_bag(path: Path, minutes: float) -> int:
    """A synthetic bag of ``minutes`` at 1 kHz; its message count."""
    samples = int(minutes * 60_000)
    joint = JointStateEncoder(joint_names("x"))
    wrench = WrenchStampedEncoder()
    with BagWriter(path) as writer:
        writer.add_topic("/stage/x/joint_states", "sensor_msgs/msg/JointState")
        for topic in ("/stage/x/load_cell", "/stage/x/external_force", "/stage/x/spring_force"):
            writer.add_topic(topic, "geometry_msgs/msg/WrenchStamped")
        for k in range(samples):
            t = k * 1e-3
            stamp = 1_700_000_000_000_000_000 + k * 1_000_000
            force = 20.0 * math.sin(2 * math.pi * 0.5 * t) + 5.0 * math.sin(2 * math.pi * 3.0 * t)
            deformation = (force - 15.0 * math.sin(2 * math.pi * 8.0 * t)) / KS
            angle = 0.05 * math.sin(2 * math.pi * 0.5 * t) * NM
            writer.write_raw(
                "/stage/x/joint_states",
                stamp,
                joint.encode(stamp, (angle, deformation), (0.0, KS * deformation)),
            )
            writer.write_raw("/stage/x/load_cell", stamp, wrench.encode(stamp, force))
            writer.write_raw(
                "/stage/x/external_force", stamp, wrench.encode(stamp, force + 0.3 * math.sin(k))
            )
            writer.write_raw("/stage/x/spring_force", stamp, wrench.encode(stamp, KS * deformation))
    return 4 * samples


def main() -> int:
    """Write the bags, report on each, print the peaks."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, nargs="+", default=[1.0, 10.0])
    parser.add_argument("--keep", type=Path, help="write the bags and reports here and keep them")
    args = parser.parse_args()
    root = args.keep or Path(tempfile.mkdtemp(prefix="rfsea-report-memory-"))
    root.mkdir(parents=True, exist_ok=True)
    peaks = []
    try:
        print(f"{'bag':>10}{'messages':>12}{'peak RSS':>12}{'report time':>14}")
        for minutes in args.minutes:
            bag = root / f"synthetic_{minutes:g}min"
            if bag.exists():
                shutil.rmtree(bag)
            count = write_bag(bag, minutes)
            out = root / f"report_{minutes:g}min"
            if out.exists():
                shutil.rmtree(out)
            start = time.perf_counter()
            child = subprocess.run(
                [sys.executable, "-c", CHILD, str(bag), str(out)], capture_output=True, text=True
            )
            elapsed = time.perf_counter() - start
            if child.returncode != 0:
                print(child.stderr, file=sys.stderr)
                return 1
            peak_mb = int(child.stdout.strip().splitlines()[-1]) / 1024
            peaks.append(peak_mb)
            print(f"{minutes:>7g} min{count:>12}{peak_mb:>9.0f} MB{elapsed:>12.1f} s")
    finally:
        if args.keep is None:
            shutil.rmtree(root, ignore_errors=True)
    ratio = peaks[-1] / peaks[0]
    met = ratio <= 1.25
    print(
        f"target: peak RSS of the longest bag within 1.25x the shortest's: "
        f"{'met' if met else 'NOT met'} ({ratio:.2f}x)"
    )
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
