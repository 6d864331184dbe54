#!/usr/bin/env python3
"""Fault injection with the zero-force controller in the loop (a script, not a test).

Starts sim_plant (axis x, a slow push repeated, optionally spring-encoder
noise), actuator_driver and zero_force_controller as processes (optionally
with one core kept busy, ``--busy``), enables the controller and, recording
``/stage/x/joint_states`` (the torque the plant really applies) and
``/stage/x/torque_command`` from a recorder of its own:

1. baseline: commands per joint state, the largest torque and torque step;
2. one corrupt joint state (+1 mm of spring, 141 N) between two real ones:
   the largest torque step in the next 50 ms, against the baseline's;
3. runs of lost samples: the controller stopped (SIGSTOP) for 30 ms, five
   times 300 ms apart, so a run of joint states is late to it: the largest
   applied torque and torque step meanwhile;
4. the controller stopped for 400 ms: time until the driver's watchdog
   zeroes the torque; after it resumes, the first torque step;
5. kill -9 of the controller: time until the applied torque is zero;
6. SIGTERM to the rest: exit status and time.

Bounds checked (a problem each): a corrupt reading moves the torque no more
than the baseline's largest step; torque zero within 0.25 s of the
controller stopping or dying; every process exits cleanly.

The spring loop only: sim_plant's scripted external force is a force source,
not a hand, and the estimate loop, which takes part of the load's own
impedance away, lets it carry the load to the travel limit (measured: 0.1 m
within 2 s).  The estimate loop needs a hand model in the plant first.

Run:  .venv/bin/python scripts/zero_force_faults.py [--busy] [--spring-noise 2e-6]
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

#: The driver's watchdog must zero the torque within this of its command source stopping, s.
ZERO_BOUND_S = 0.25


class Recorder:
    """Joint states and torque commands of axis x, with their arrival times."""

    def __init__(self) -> None:
        import rclpy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64
        from std_srvs.srv import SetBool

        from rfsea_ros.ros.transport import sensor_qos

        rclpy.init()
        self.node = node = rclpy.create_node("zero_force_fault_recorder")
        self.lock = threading.Lock()
        self.states: list[tuple[float, int, float, float, float]] = []  # t, stamp, θm, xs, τ
        self.commands: list[tuple[float, float]] = []
        node.create_subscription(
            JointState, "/stage/x/joint_states", self._state, sensor_qos(10000)
        )
        node.create_subscription(
            Float64, "/stage/x/torque_command", self._command, sensor_qos(10000)
        )
        self.fake = node.create_publisher(JointState, "/stage/x/joint_states", sensor_qos())
        self.enable = node.create_client(SetBool, "/stage/zero_force/enable")
        self._message = JointState
        self._request = SetBool.Request
        self._spinning = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        import rclpy

        while self._spinning:
            rclpy.spin_once(self.node, timeout_sec=0.05)

    def _state(self, msg) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        row = (time.monotonic(), stamp, msg.position[0], msg.position[1], float(msg.effort[0]))
        with self.lock:
            self.states.append(row)

    def _command(self, msg) -> None:
        with self.lock:
            self.commands.append((time.monotonic(), float(msg.data)))

    def set_enabled(self, on: bool) -> None:
        """Call /stage/zero_force/enable and wait for the answer."""
        deadline = time.monotonic() + 30
        while not self.enable.service_is_ready() and time.monotonic() < deadline:
            time.sleep(0.1)
        future = self.enable.call_async(self._request(data=on))
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.02)

    def publish_corrupt(self) -> None:
        """A joint state 0.5 ms after the last one, its spring 1 mm further: a corrupt reading."""
        with self.lock:
            _, stamp, angle, deformation, torque = self.states[-1]
        msg = self._message(
            name=["x_motor", "x_spring"],
            position=[angle, deformation + 1e-3],
            effort=[torque, 141.35],
        )
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp + 500_000, 1_000_000_000)
        msg.header.frame_id = "stage"
        self.fake.publish(msg)

    def applied(self, since: float, until: float | None = None) -> np.ndarray:
        """(arrival, applied torque) rows of the joint states in a time window."""
        with self.lock:
            rows = [(t, tau) for t, _, _, _, tau in self.states if t >= since]
        a = np.array(rows) if rows else np.zeros((0, 2))
        return a if until is None else a[a[:, 0] <= until]

    def command_values(self, since: float, until: float) -> np.ndarray:
        """The torque commands received in a time window, N m."""
        with self.lock:
            return np.array([v for t, v in self.commands if since <= t <= until])

    def close(self) -> None:
        """Stop spinning and shut rclpy down."""
        import rclpy

        self._spinning = False
        self._thread.join(timeout=2)
        self.node.destroy_node()
        rclpy.try_shutdown()


def largest_step(values: np.ndarray) -> float:
    """The largest sample-to-sample change of a torque series, N m."""
    return float(np.max(np.abs(np.diff(values)))) if values.size > 1 else 0.0


def first_zero_after(recorder: Recorder, moment: float) -> float | None:
    """Seconds from ``moment`` until the applied torque is zero, or None."""
    rows = recorder.applied(moment)
    zero = rows[rows[:, 1] == 0.0] if rows.size else rows
    return None if zero.size == 0 else float(zero[0, 0] - moment)


def main() -> int:
    """Run the graph, inject each fault, print what happened; exit 1 on a problem."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--busy", action="store_true", help="keep one core busy meanwhile")
    parser.add_argument(
        "--spring-noise",
        type=float,
        default=0.0,
        metavar="M",
        help="spring-encoder noise before quantization, m (default 0)",
    )
    args = parser.parse_args()
    env = environment()
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    busy = subprocess.Popen(["yes"], stdout=subprocess.DEVNULL) if args.busy else None
    processes = {
        "sim_plant": start_node(
            "sim_plant",
            *("-p", "axes:=[x]", "-p", "profile:=slow_push", "-p", "profile_period_s:=3.0"),
            *("-p", f"spring_deformation_noise_std:={args.spring_noise}"),
            env=env,
        ),
        "actuator_driver": start_node(
            "actuator_driver", "-p", "axis:=x", "-p", "autostart:=true", env=env
        ),
        "zero_force_controller": start_node(
            "zero_force_controller", "-p", "axes:=[x]", "-p", "mode:=spring", env=env
        ),
    }
    recorder = Recorder()
    problems: list[str] = []
    controller = processes["zero_force_controller"]
    print(f"zero_force_controller (spring) in the loop{', one core busy' if busy else ''}")
    try:
        time.sleep(3.0)
        for name, process in processes.items():
            if process.poll() is not None:
                problems.append(f"{name} exited at start: {process.stdout.read().strip()}")
        recorder.set_enabled(True)
        time.sleep(0.5)
        start = time.monotonic()
        time.sleep(3.0)
        now = time.monotonic()
        base = recorder.applied(start, now)
        commands = recorder.command_values(start, now)
        base_step = largest_step(base[:, 1])
        print(
            f"1. baseline 3 s: {commands.size} commands for {len(base)} joint states; largest "
            f"applied torque {np.max(np.abs(base[:, 1])):.4f} N m, largest step {base_step:.4f}"
        )

        moment = time.monotonic()
        recorder.publish_corrupt()
        time.sleep(0.3)
        after = recorder.command_values(moment, moment + 0.05)
        step = largest_step(np.r_[commands[-1:], after])
        print(
            f"2. one corrupt joint state (+1 mm spring): largest command step in the next 50 ms "
            f"{step:.4f} N m (baseline's largest {base_step:.4f})"
        )
        if step > max(base_step, 1e-3) * 1.5:
            problems.append(f"a corrupt reading moved the torque by {step:.4f} N m")

        moment = time.monotonic()
        for _ in range(5):
            controller.send_signal(signal.SIGSTOP)
            time.sleep(0.03)
            controller.send_signal(signal.SIGCONT)
            time.sleep(0.27)
        rows = recorder.applied(moment, time.monotonic())
        print(
            f"3. controller stopped 30 ms, 5 times: largest applied torque "
            f"{np.max(np.abs(rows[:, 1])):.4f} N m, largest step {largest_step(rows[:, 1]):.4f}"
        )

        moment = time.monotonic()
        controller.send_signal(signal.SIGSTOP)
        time.sleep(0.4)
        zero = first_zero_after(recorder, moment)
        resumed = time.monotonic()
        controller.send_signal(signal.SIGCONT)
        time.sleep(0.5)
        rows = recorder.applied(resumed, time.monotonic())
        print(
            "4. controller stopped 400 ms: torque zero after "
            f"{'never' if zero is None else f'{zero * 1e3:.0f} ms'}; after it resumed, largest "
            f"step {largest_step(rows[:, 1]):.4f} N m"
        )
        if zero is None or zero > ZERO_BOUND_S:
            problems.append("the torque was not zeroed within 0.25 s of the controller stopping")

        time.sleep(0.5)
        moment = time.monotonic()
        controller.send_signal(signal.SIGKILL)
        controller.wait()
        time.sleep(0.5)
        zero = first_zero_after(recorder, moment)
        print(
            "5. kill -9 zero_force_controller: torque zero after "
            f"{'never' if zero is None else f'{zero * 1e3:.0f} ms'}"
        )
        if zero is None or zero > ZERO_BOUND_S:
            problems.append("the torque was not zeroed within 0.25 s of the controller dying")

        print("6. SIGTERM to the rest:")
        for name in ("actuator_driver", "sim_plant"):
            process = processes[name]
            begin = time.monotonic()
            process.send_signal(signal.SIGTERM)
            try:
                code = process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                process.kill()
                code = None
            output = process.stdout.read() if process.stdout else ""
            print(f"   {name}: exit status {code} after {time.monotonic() - begin:.2f} s")
            if code != 0 or "Traceback" in output:
                problems.append(f"{name} did not stop cleanly on SIGTERM")
    finally:
        for process in processes.values():
            if process.poll() is None:
                process.kill()
        if busy is not None:
            busy.kill()
        recorder.close()
    print("problems: " + ("; ".join(problems) if problems else "none"))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
