#!/usr/bin/env python3
"""Peak memory and time of ``rfsea replay`` against the rosbags I/O floor, side by side (a script).

For each length (default 60 s and 10 min) it writes a two-axis, 1 kHz stage bag
(the thesis's motor-driven case with a periodic push, simulated once per length
and written with the raw CDR encoders: joint states and load cell per axis, the
applied force), then runs, each in a fresh process, one after the other:

- **floor**: what any rosbags user pays to turn that bag into the replay's output
  without estimating: ``AnyReader`` reads every message, ``deserialize`` and
  ``serialize_cdr`` each one, the rosbags ``Writer`` writes it into a new mcap bag,
  and the same number of WrenchStamped messages as the replay adds (two per joint
  state, one combined per stamp, force zero) are built with the typestore's classes,
  serialized and written.  No estimation, no checks.
- **replay**: ``rfsea replay BAG -o OUT -q`` with the default observer, and with
  ``--observer smoother`` (memory target for every observer).

Peak memory is the child's own peak resident set size (``VmHWM``, read by the child
at exit); time is its wall time.  Targets (issue 9): replay peak RSS <= 300 MB at
every length, replay time <= 1.3 x the floor's.  Exit status 1 if a target is not met.

``--hour`` also replays a one-hour bag (7.2 M joint states) for its peak memory only:
about 45 minutes here (writing the 2.3 GB bag, then each replay 12-14 minutes).

Run:  .venv/bin/python scripts/benchmark_replay.py [--lengths 60 600] [--hour] [--keep DIR]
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

MEMORY_TARGET_MB = 300.0
TIME_TARGET = 1.3


SEGMENT_S = 60.0


def write_bench_bag(path: Path, seconds: float) -> int:
    """A two-axis 1 kHz stage bag of ``seconds``; returns its number of joint states.

    Simulated a minute at a time, each minute starting from the state the last one
    reached (so that an hour needs no more memory than a minute, and has no seams).
    """
    import numpy as np

    import rfsea_core
    from rfsea_core.scenarios import scenario
    from rfsea_ros.bag.simulated import SIM_EPOCH_NS
    from rfsea_ros.bag.writer import BagOutput, BagWriter
    from rfsea_ros.cdr import JointStateEncoder, WrenchStampedEncoder
    from rfsea_ros.contract import Topics, joint_names

    params = rfsea_core.ActuatorParams()
    drive = scenario("thesis_drive")
    n_total = int(round(seconds * 1000))
    per_segment = int(round(SEGMENT_S * 1000))
    period_s = 4.0
    topics = Topics()
    wrench = WrenchStampedEncoder()
    encoders = {axis: JointStateEncoder(joint_names(axis)) for axis in "xy"}
    ks = params.spring_stiffness
    state: dict[str, object] = {"x": None, "y": None}
    with BagOutput(path, overwrite=False) as temporary, BagWriter(temporary) as writer:
        for axis in "xy":
            writer.add_topic(topics.joint_states(axis), "sensor_msgs/msg/JointState")
            writer.add_topic(topics.load_cell(axis), "geometry_msgs/msg/WrenchStamped")
        writer.add_topic(topics.applied_force, "geometry_msgs/msg/WrenchStamped")
        for first in range(0, n_total, per_segment):
            n = min(per_segment, n_total - first)
            offset = first * 1e-3

            def push(t: np.ndarray, offset: float = offset) -> np.ndarray:
                # a 40 N push and release every period
                return 40.0 * np.clip(np.sin(2 * np.pi * (t + offset) / period_s), 0.0, None)

            def torque(t: np.ndarray, offset: float = offset) -> np.ndarray:
                return params.torque_constant * drive.motor_current((t + offset) % 3.0)

            results = {}
            for i, axis in enumerate("xy"):
                simulated = rfsea_core.simulate(  # one sample more: the next one's start
                    params,
                    n + 1,
                    1e-3,
                    motor_torque=torque,
                    external_force=push,
                    substeps=1,
                    seed=1_000_000 * i + first,
                    initial_state=state[axis],
                )
                state[axis] = simulated.states[-1]
                results[axis] = simulated._replace(
                    **{name: getattr(simulated, name)[:n] for name in simulated._fields}
                )
            columns = {
                axis: (
                    r.motor_angle.tolist(),
                    r.spring_deformation.tolist(),
                    r.motor_torque.tolist(),
                    r.load_cell.tolist(),
                    r.external_force.tolist(),
                )
                for axis, r in results.items()
            }
            stamps = (SIM_EPOCH_NS + first * 1_000_000 + results["x"].stamps_ns).tolist()
            for k, stamp in enumerate(stamps):
                for axis in "xy":
                    angle, deformation, tau, load_cell, _ = (c[k] for c in columns[axis])
                    writer.write_raw(
                        topics.joint_states(axis),
                        stamp,
                        encoders[axis].encode(stamp, (angle, deformation), (tau, ks * deformation)),
                    )
                    force = (load_cell, 0.0) if axis == "x" else (0.0, load_cell)
                    writer.write_raw(topics.load_cell(axis), stamp, wrench.encode(stamp, *force))
                writer.write_raw(
                    topics.applied_force,
                    stamp,
                    wrench.encode(stamp, columns["x"][4][k], columns["y"][4][k]),
                )
    return 2 * n_total


FLOOR = r"""
import sys
from pathlib import Path
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

source, target = Path(sys.argv[1]), Path(sys.argv[2])
store = get_typestore(Stores.ROS2_JAZZY)
T = store.types
WRENCH = "geometry_msgs/msg/WrenchStamped"
joint_topics = {"/stage/x/joint_states": "x", "/stage/y/joint_states": "y"}
written = 0
with AnyReader([source], default_typestore=store) as reader:
    writer = Writer(target, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    copies = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=reader.typestore)
              for c in reader.connections}
    added = {name: writer.add_connection(name, WRENCH, typestore=store) for name in (
        "/stage/x/external_force", "/stage/x/spring_force", "/stage/y/external_force",
        "/stage/y/spring_force", "/stage/external_force")}

    def wrench(stamp):
        return T[WRENCH](
            header=T["std_msgs/msg/Header"](stamp=stamp, frame_id="stage"),
            wrench=T["geometry_msgs/msg/Wrench"](
                force=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                torque=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)))

    for connection, timestamp, rawdata in reader.messages():
        msg = reader.deserialize(rawdata, connection.msgtype)
        writer.write(copies[connection.id], timestamp,
                     reader.typestore.serialize_cdr(msg, connection.msgtype))
        written += 1
        axis = joint_topics.get(connection.topic)
        if axis is None:
            continue
        outputs = [f"/stage/{axis}/external_force", f"/stage/{axis}/spring_force"]
        if axis == "y":
            outputs.append("/stage/external_force")
        for name in outputs:
            raw = store.serialize_cdr(wrench(msg.header.stamp), WRENCH)
            writer.write(added[name], timestamp, raw)
            written += 1
    writer.close()
print(written)
"""


#: Prepended to each measured program: at exit it reports the process's own peak resident set
#: (VmHWM of /proc/self/status).  Not the rusage of the child: on Linux that starts from the
#: parent's peak at fork, so a child of a big parent would seem big.
PEAK_AT_EXIT = """
import atexit, os, sys
def _report_peak():
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmHWM:"):
                os.write(2, ("\\nPEAK_KB " + line.split()[1] + "\\n").encode())
atexit.register(_report_peak)
"""

REPLAY = PEAK_AT_EXIT + "from rfsea_ros.cli.main import main\nsys.exit(main(sys.argv[1:]))\n"


def run_measured(program: str, *args: str) -> tuple[float, float, str]:
    """(wall time s, peak RSS MB, stdout) of a Python program in a child; exits on its failure."""
    start = time.perf_counter()
    result = subprocess.run(
        [sys.executable, "-c", program, *args], capture_output=True, text=True, check=False
    )
    elapsed = time.perf_counter() - start
    if result.returncode != 0:
        sys.exit(f"{' '.join(args)} failed ({result.returncode}): {result.stderr.strip()}")
    peaks = [line.split()[1] for line in result.stderr.splitlines() if line.startswith("PEAK_KB")]
    return elapsed, int(peaks[-1]) / 1024.0, result.stdout


def message_count(bag: Path) -> int:
    """Messages in a bag (its metadata, which rosbags' writer fills)."""
    import yaml

    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return int(info["message_count"])


def main() -> int:
    """Make the bags, measure, print the table; 1 if a target is not met."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--lengths", type=float, nargs="+", default=[60.0, 600.0], metavar="S")
    parser.add_argument("--hour", action="store_true", help="also replay a one-hour bag")
    parser.add_argument("--keep", type=Path, help="work in this directory and keep the bags")
    args = parser.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="rfsea-bench-replay-"))
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    ok = True
    try:
        lengths = list(args.lengths) + ([3600.0] if args.hour else [])
        for seconds in lengths:
            bag = work / f"bench_{seconds:g}s"
            if not bag.exists():
                write_bench_bag(bag, seconds)
            floor_out, replay_out, smoother_out = (
                work / f"{name}_{seconds:g}s" for name in ("floor", "replay", "smoother")
            )
            for out in (floor_out, replay_out, smoother_out):
                shutil.rmtree(out, ignore_errors=True)
            hour_only = seconds >= 3600.0
            replay = ("replay", str(bag), "-q", "-o")
            if hour_only:
                floor_time = floor_rss = math.nan
                floor_messages = 0
            else:
                floor_time, floor_rss, printed = run_measured(
                    PEAK_AT_EXIT + FLOOR, str(bag), str(floor_out)
                )
                floor_messages = int(printed.split()[-1])
            replay_time, replay_rss, _ = run_measured(REPLAY, *replay, str(replay_out))
            smoother_time, smoother_rss, _ = run_measured(
                REPLAY, *replay, str(smoother_out), "--observer", "smoother"
            )
            replay_messages = message_count(replay_out)
            if not hour_only and floor_messages != replay_messages:
                sys.exit(f"floor wrote {floor_messages} messages, replay {replay_messages}")
            ratio = replay_time / floor_time
            rows.append(
                (
                    seconds,
                    replay_messages,
                    floor_time,
                    floor_rss,
                    replay_time,
                    replay_rss,
                    ratio,
                    smoother_time,
                    smoother_rss,
                )
            )
            ok &= replay_rss <= MEMORY_TARGET_MB and smoother_rss <= MEMORY_TARGET_MB
            ok &= hour_only or ratio <= TIME_TARGET
            for out in (floor_out, replay_out, smoother_out):
                shutil.rmtree(out, ignore_errors=True)
    finally:
        if args.keep is None:
            shutil.rmtree(work, ignore_errors=True)
    print(
        "rfsea replay against the rosbags I/O floor (read, deserialize, serialize, write the same "
        "messages), two axes at 1 kHz, one process each"
    )
    print(
        f"{'bag':>7}{'messages':>10}{'floor s':>9}{'floor MB':>10}{'replay s':>10}"
        f"{'replay MB':>11}{'ratio':>7}{'smoother s':>12}{'smoother MB':>13}"
    )
    for seconds, count, ft, fm, rt, rm, ratio, st, sm in rows:
        print(
            f"{seconds:>6g}s{count:>10}{ft:>9.1f}{fm:>10.0f}{rt:>10.1f}{rm:>11.0f}{ratio:>7.2f}"
            f"{st:>12.1f}{sm:>13.0f}"
        )
    print(
        f"targets: peak RSS <= {MEMORY_TARGET_MB:.0f} MB for every observer and length, "
        f"replay time <= {TIME_TARGET} x floor: {'met' if ok else 'NOT MET'}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
