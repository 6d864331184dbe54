#!/usr/bin/env python3
"""Loop delay of the live zero-force graph: driver -> zero_force_controller -> driver over DDS.

Starts sim_plant, actuator_driver (axis x) and zero_force_controller as
processes (optionally with one core kept busy, ``--busy``), enables the
controller, and records ``/stage/x/joint_states`` and ``/stage/x/torque_command``
in a recorder of its own.  A command answers the latest joint state that
reached the recorder before it; the driver's joint states report the torque
it applies from each sample on, so the sample at which a command's value is
first applied tells how many samples after its source it took effect.  Small
encoder noise on the plant makes every command's value distinct.

The delay of the core's convention (``ctrl.update`` at sample k, applied from
k) is 0; the interaction benchmark assumes 1 (``--delay``).

Run:  .venv/bin/python scripts/measure_loop_delay.py [--busy] [--seconds 10] [--mode spring]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
from local_graph import environment, start_node


def main() -> int:
    """Run the graph, measure, print the delay distribution; exit 1 if nothing was matched."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=10.0, help="recording time, s")
    parser.add_argument("--busy", action="store_true", help="keep one core busy meanwhile")
    parser.add_argument("--mode", default="spring", choices=("spring", "estimate"))
    args = parser.parse_args()
    env = environment()
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})

    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64
    from std_srvs.srv import SetBool

    from rfsea_ros.ros.transport import sensor_qos

    busy = subprocess.Popen(["yes"], stdout=subprocess.DEVNULL) if args.busy else None
    processes = [
        start_node(
            "sim_plant",
            "-p",
            "axes:=[x]",
            "-p",
            "profile:=slow_push",
            "-p",
            "profile_period_s:=3.0",
            "-p",
            "spring_deformation_noise_std:=2e-6",
            env=env,
        ),
        start_node("actuator_driver", "-p", "axis:=x", "-p", "autostart:=true", env=env),
        start_node("zero_force_controller", "-p", "axes:=[x]", "-p", f"mode:={args.mode}", env=env),
    ]
    rclpy.init()
    node = rclpy.create_node("loop_delay_recorder")
    lock = threading.Lock()
    states: list[tuple[float, int, float]] = []  # arrival, stamp, applied torque
    commands: list[tuple[float, float]] = []  # arrival, value

    def on_state(msg: JointState) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        with lock:
            states.append((time.monotonic(), stamp, float(msg.effort[0])))

    def on_command(msg: Float64) -> None:
        with lock:
            commands.append((time.monotonic(), float(msg.data)))

    node.create_subscription(JointState, "/stage/x/joint_states", on_state, sensor_qos(10000))
    node.create_subscription(Float64, "/stage/x/torque_command", on_command, sensor_qos(10000))
    client = node.create_client(SetBool, "/stage/zero_force/enable")
    spinning = True

    def spin() -> None:
        while spinning:
            rclpy.spin_once(node, timeout_sec=0.05)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 30
        while not client.service_is_ready() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(2.0)  # the driver active, the plant running
        future = client.call_async(SetBool.Request(data=True))
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(args.seconds)
        client.call_async(SetBool.Request(data=False))
        time.sleep(0.3)
    finally:
        spinning = False
        thread.join(timeout=2)
        for process in processes:
            process.send_signal(signal.SIGINT)
        for process in processes:
            try:
                process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                process.kill()
        if busy is not None:
            busy.kill()
        node.destroy_node()
        rclpy.try_shutdown()

    with lock:
        state_arrivals = np.array([s[0] for s in states])
        state_stamps = np.array([s[1] for s in states])
        applied = np.array([s[2] for s in states])
        command_list = list(commands)
    first_applied: dict[float, int] = {}
    for index, value in enumerate(applied):
        first_applied.setdefault(value, index)
    delays = []
    turnaround = []
    for arrival, value in command_list:
        source = int(np.searchsorted(state_arrivals, arrival)) - 1
        if source < 0 or value not in first_applied:
            continue
        used = first_applied[value]
        if used <= source:
            continue  # a repeated value (saturation), not this command
        delays.append((state_stamps[used] - state_stamps[source]) / 1e6)
        turnaround.append((arrival - state_arrivals[source]) * 1e3)
    load = "one core busy" if args.busy else "idle"
    print(f"zero_force_controller ({args.mode}), sim_plant and actuator_driver, {load}")
    print(f"  joint states recorded {len(states)}, commands {len(command_list)}")
    if not delays:
        print("  no command matched to the sample that applied it")
        return 1
    d = np.array(delays)
    t = np.array(turnaround)
    print(f"  matched {d.size} commands ({d.size / max(len(command_list), 1):.0%})")
    print(
        "  delay from a command's source sample to the sample applying it [ms]: "
        f"median {np.median(d):.1f}, p95 {np.percentile(d, 95):.1f}, max {d.max():.1f}"
    )
    for ms in range(int(d.min()), min(int(d.max()), 6) + 1):
        print(f"    {ms} ms: {np.mean(np.round(d) == ms):.1%}")
    print(
        "  controller turnaround at the recorder (joint state in -> command out) [ms]: "
        f"median {np.median(t):.2f}, p95 {np.percentile(t, 95):.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
