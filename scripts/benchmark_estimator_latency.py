#!/usr/bin/env python3
"""Latency and losses of the force_estimator node, side by side with a do-nothing relay.

A script, not a test.  One run, four processes on an isolated DDS domain (localhost only):

- publisher: /stage/x/joint_states and /stage/y/joint_states at --rate Hz each for --duration s,
  header.stamp = the sample's scheduled time (the contract's sample time; a late publisher
  shows as latency);
- relay: JointState in -> WrenchStamped out on /bench/<a>/relay with the same stamp, no maths
  (the floor that rclpy and DDS set);
- force_estimator: the real node (default Kalman observer), publishing
  /stage/<a>/external_force; the joint states replay the thesis's motor-driven simulation as
  one continuous trajectory;
- measurer: subscribes to both outputs on a data loop (rfsea_ros.ros.dataloop),
  latency = receive time - stamp.

Both sinks see the same input stream at the same time, so their figures compare like with like.
Target: no lost samples, estimator p99 within 1.5x the relay's p99.

Run:  .venv/bin/python scripts/benchmark_estimator_latency.py [--duration 30] [--rate 1000]
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from local_graph import environment

HERE = Path(__file__).resolve()
AXES = ("x", "y")


def role_publisher(rate: float, duration: float, expect_subscribers: int) -> None:
    """The publisher: both axes' joint states at ``rate`` for ``duration``, then the counts sent.

    It waits for ``expect_subscribers`` subscribers per topic first; the counts are printed as
    JSON.
    """
    import rclpy
    from sensor_msgs.msg import JointState

    from rfsea_ros.ros.transport import sensor_qos

    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    publishers = {
        a: node.create_publisher(JointState, f"/stage/{a}/joint_states", sensor_qos(1000))
        for a in AXES
    }
    deadline = time.monotonic() + 30
    while min(p.get_subscription_count() for p in publishers.values()) < expect_subscribers:
        rclpy.spin_once(node, timeout_sec=0.1)
        if time.monotonic() > deadline:
            raise SystemExit("publisher: subscribers did not appear")
    time.sleep(2.0)  # let every side finish matching
    import rfsea_core
    from rfsea_core.scenarios import scenario

    params = rfsea_core.ActuatorParams()
    import dataclasses

    # one continuous physical trajectory for the whole run (a looped one jumps at each loop,
    # which the observers' innovation gate rightly refuses)
    sim = dataclasses.replace(scenario("thesis_drive"), duration_s=duration + 1.0).run(
        params, 1.0 / rate
    )
    rows = list(
        zip(sim.motor_angle.tolist(), sim.spring_deformation.tolist(), sim.motor_torque.tolist())
    )
    messages = {
        a: JointState(name=[f"{a}_motor", f"{a}_spring"], position=[0.0, 0.0], effort=[0.0, 0.0])
        for a in AXES
    }
    sent = {a: 0 for a in AXES}
    end = time.monotonic() + duration
    state = {"k": 0}

    start_ns = time.time_ns()

    def tick() -> None:
        k = state["k"]
        state["k"] += 1
        # the sample's time, as the contract has it: when it was due, whether or not the
        # publisher was on time (latency = receive time - stamp then includes the publisher's
        # lateness)
        stamp = start_ns + int(round(k * 1e9 / rate))
        for a in AXES:
            msg = messages[a]
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            angle, deformation, torque = rows[k % len(rows)]
            msg.position = [angle, deformation]
            msg.effort = [torque, params.spring_stiffness * deformation]
            publishers[a].publish(msg)
            sent[a] += 1

    period = 1.0 / rate
    next_time = time.monotonic()
    while next_time < end:  # a sleeping loop keeps the rate better than an rclpy timer
        delay = next_time - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        tick()
        next_time += period
    time.sleep(1.0)
    print(json.dumps({"sent": sent}), flush=True)
    node.destroy_node()
    rclpy.shutdown()


def role_relay() -> None:
    """The relay: each joint state back out as a WrenchStamped with its stamp, until SIGINT."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from sensor_msgs.msg import JointState

    from rfsea_ros.ros.transport import WrenchPublisher, data_subscription, sensor_qos

    rclpy.init()
    node = rclpy.create_node("bench_relay")
    for a in AXES:
        out = WrenchPublisher(node, f"/bench/{a}/relay", sensor_qos(1000))

        def relay(msg, out=out, a=a) -> None:
            stamp = msg.header.stamp
            out.publish_axis(stamp.sec * 1_000_000_000 + stamp.nanosec, a, msg.position[1])

        data_subscription(node, JointState, f"/stage/{a}/joint_states", relay, sensor_qos(1000))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def role_measurer(duration: float, warmup: float) -> None:
    """The measurer: both sinks' outputs, received as raw CDR on a data loop of its own.

    The stamp is read straight from the bytes, so that the measurer itself is not what falls
    behind.  The figures per sink and axis are printed as JSON.
    """
    import struct

    import numpy as np
    import rclpy
    from geometry_msgs.msg import WrenchStamped

    from rfsea_ros.ros.dataloop import DataLoop
    from rfsea_ros.ros.transport import sensor_qos

    stamp_of = struct.Struct("<iI").unpack_from
    rclpy.init()
    node = rclpy.create_node("bench_measurer")
    loop = DataLoop(node)
    sinks = {"relay": "/bench/{a}/relay", "force_estimator": "/stage/{a}/external_force"}
    records: dict[tuple[str, str], list[tuple[int, int]]] = {
        (s, a): [] for s in sinks for a in AXES
    }
    for sink, pattern in sinks.items():
        for a in AXES:

            def store(data, rows=records[(sink, a)]) -> None:
                sec, nanosec = stamp_of(data, 4)
                rows.append((sec * 1_000_000_000 + nanosec, time.time_ns()))

            loop.subscribe(WrenchStamped, pattern.format(a=a), store, sensor_qos(1000))
    loop.start()
    end = time.monotonic() + duration + 60
    idle_since = time.monotonic()
    last_total = 0
    while time.monotonic() < end:
        time.sleep(0.05)
        total = sum(len(v) for v in records.values())
        if total != last_total:
            last_total, idle_since = total, time.monotonic()
        elif total and time.monotonic() - idle_since > 3.0:
            break
    loop.destroy()
    result = {}
    for (sink, a), rows in records.items():
        if not rows:
            result[f"{sink}/{a}"] = {"received": 0}
            continue
        stamps = np.array([r[0] for r in rows])
        first_ns = stamps.min()
        latency = np.array([r[1] - r[0] for r in rows if r[0] >= first_ns + warmup * 1e9]) * 1e-6
        result[f"{sink}/{a}"] = {
            "received": len(rows),
            "unique_stamps": int(np.unique(stamps).size),
            "p50_ms": float(np.percentile(latency, 50)),
            "p99_ms": float(np.percentile(latency, 99)),
            "max_ms": float(latency.max()),
        }
    print(json.dumps(result), flush=True)
    node.destroy_node()
    rclpy.shutdown()


def orchestrate(args: argparse.Namespace) -> None:
    """The whole benchmark: start the four processes, then print the table and the targets."""
    env = dict(environment(), PYTHONUNBUFFERED="1")
    python = sys.executable
    estimator_exe = Path(python).with_name("force_estimator")
    me = [python, str(HERE)]
    print(
        f"{args.duration:g} s at {args.rate:g} Hz per axis, axes x and y, "
        f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}",
        flush=True,
    )
    background = [
        subprocess.Popen(me + ["--role", "relay"], env=env),
        subprocess.Popen(
            [
                str(estimator_exe),
                "--ros-args",
                "-p",
                f"sample_interval_s:={1.0 / args.rate}",
                "--log-level",
                "warn",
            ],
            env=env,
        ),
    ]
    measurer = subprocess.Popen(
        me + ["--role", "measurer", "--duration", str(args.duration), "--warmup", str(args.warmup)],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    time.sleep(1.0)
    publisher = subprocess.Popen(
        me
        + [
            "--role",
            "publisher",
            "--rate",
            str(args.rate),
            "--duration",
            str(args.duration),
            "--expect-subscribers",
            "2",
        ],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    sent = json.loads(
        publisher.communicate(timeout=args.duration + 120)[0].strip().splitlines()[-1]
    )["sent"]
    result = json.loads(measurer.communicate(timeout=180)[0].strip().splitlines()[-1])
    for process in background:
        process.send_signal(signal.SIGINT)
        process.wait(timeout=20)
    print(
        f"\n{'sink':<22}{'sent':>8}{'received':>10}{'lost':>7}"
        f"{'p50 [ms]':>10}{'p99 [ms]':>10}{'max [ms]':>10}"
    )
    for key, row in result.items():
        sink, axis = key.split("/")
        lost = sent[axis] - row.get("unique_stamps", 0)
        print(
            f"{key:<22}{sent[axis]:>8}{row['received']:>10}{lost:>7}"
            + (
                f"{row['p50_ms']:>10.2f}{row['p99_ms']:>10.2f}{row['max_ms']:>10.2f}"
                if row["received"]
                else ""
            )
        )
    ratios = [
        result[f"force_estimator/{a}"]["p99_ms"] / result[f"relay/{a}"]["p99_ms"]
        for a in AXES
        if result[f"relay/{a}"].get("received")
    ]
    losses = sum(sent[a] - result[f"force_estimator/{a}"].get("unique_stamps", 0) for a in AXES)
    print(
        f"\nestimator p99 / relay p99: {', '.join(f'{r:.2f}' for r in ratios)} (target <= 1.5); "
        f"estimator lost samples: {losses} (target 0)"
    )


def main() -> None:
    """Run the role the command line names (by default, the whole benchmark)."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--role", choices=("orchestrate", "publisher", "relay", "measurer"), default="orchestrate"
    )
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument(
        "--warmup", type=float, default=1.0, help="left out of the latency figures, s"
    )
    parser.add_argument("--expect-subscribers", type=int, default=2)
    args = parser.parse_args()
    if args.role == "publisher":
        role_publisher(args.rate, args.duration, args.expect_subscribers)
    elif args.role == "relay":
        role_relay()
    elif args.role == "measurer":
        role_measurer(args.duration, args.warmup)
    else:
        orchestrate(args)


if __name__ == "__main__":
    main()
