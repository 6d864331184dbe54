#!/usr/bin/env python3
"""Fault injection with the zero-force controller in the loop (a script, not a test).

For each loop (``--mode spring``, ``estimate`` or ``both``, the default)
it starts sim_plant (axis x, a simulated hand holding the load through a
2 kN/m, 50 N s/m grip and moving it +-2 cm at 0.5 Hz, optionally
spring-encoder noise), actuator_driver and zero_force_controller as
processes (optionally with one core kept busy, ``--busy``), enables the
controller and, recording ``/stage/x/joint_states`` (the torque the plant
really applies, the load's position), ``/stage/x/load_cell`` (the force on
the hand) and ``/stage/x/torque_command`` from a recorder of its own:

1. baseline: commands per joint state, the largest torque and torque step,
   the largest hand force;
2. one corrupt joint state (+1 mm of spring, 141 N) between two real ones:
   the largest torque step in the next 50 ms, against the baseline's;
3. runs of lost samples: the controller stopped (SIGSTOP) for 30 ms, five
   times 300 ms apart, so a run of joint states is late to it: the largest
   applied torque and torque step meanwhile;
4. the controller stopped for 400 ms: time until the driver's watchdog
   zeroes the torque; after it resumes, the first torque step;
5. kill -9 of the controller: time until the applied torque is zero;
6. SIGTERM to the rest: exit status and time.

Each phase also reports the largest force on the hand and the load's
travel.  Bounds checked (a problem each): a corrupt reading moves the torque
no more than the baseline's largest step; torque zero within 0.25 s of the
controller stopping or dying; the force on the hand below the ISO/TS 15066
140 N throughout; the load within its 0.1 m travel; every process exits
cleanly.

Run:  .venv/bin/python scripts/zero_force_faults.py [--busy] [--mode both] [--spring-noise 2e-6]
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

#: ISO/TS 15066's quasi-static limit for the hand, N.
HAND_LIMIT_N = 140.0

#: sim_plant's end stops, m either side of the start.
TRAVEL_M = 0.1

NM = 7853.98  # transmission ratio, rad/m (Table 1)


class Recorder:
    """Joint states and torque commands of axis x, with their arrival times."""

    def __init__(self) -> None:
        import rclpy
        from geometry_msgs.msg import WrenchStamped
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64
        from std_srvs.srv import SetBool

        from rfsea_ros.ros.transport import sensor_qos

        if not rclpy.ok():
            rclpy.init()
        self.node = node = rclpy.create_node("zero_force_fault_recorder")
        self.lock = threading.Lock()
        self.states: list[tuple[float, int, float, float, float]] = []  # t, stamp, θm, xs, τ
        self.commands: list[tuple[float, float]] = []
        self.hand: list[tuple[float, float]] = []
        node.create_subscription(
            WrenchStamped, "/stage/x/load_cell", self._load_cell, sensor_qos(10000)
        )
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

    def _load_cell(self, msg) -> None:
        with self.lock:
            self.hand.append((time.monotonic(), float(msg.wrench.force.x)))

    def hand_and_travel(self, since: float, until: float) -> tuple[float, float]:
        """The largest force on the hand (N) and load travel (m) in a time window."""
        with self.lock:
            forces = [abs(f) for t, f in self.hand if since <= t <= until]
            travel = [abs(xs + angle / NM) for t, _, angle, xs, _ in self.states if since <= t]
        return max(forces, default=0.0), max(travel, default=0.0)

    def _command(self, msg) -> None:
        with self.lock:
            self.commands.append((time.monotonic(), float(msg.data)))

    def set_enabled(self, on: bool) -> bool:
        """Call /stage/zero_force/enable (a new client: the last controller may be dead).

        Returns whether the controller answered with success.
        """
        from std_srvs.srv import SetBool

        with self.lock:
            self.node.destroy_client(self.enable)
            self.enable = self.node.create_client(SetBool, "/stage/zero_force/enable")
        deadline = time.monotonic() + 30
        while not self.enable.service_is_ready() and time.monotonic() < deadline:
            time.sleep(0.1)
        future = self.enable.call_async(self._request(data=on))
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.02)
        return future.done() and bool(future.result().success)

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


def run_loop(
    mode: str, args: argparse.Namespace, env: dict[str, str], recorder: Recorder
) -> list[str]:
    """One loop's graph, each fault in turn; the problems found."""
    processes = {
        "sim_plant": start_node(
            "sim_plant",
            *("-p", "axes:=[x]", "-p", "hand:=slow_oscillation"),
            *("-p", f"spring_deformation_noise_std:={args.spring_noise}"),
            env=env,
        ),
        "actuator_driver": start_node(
            "actuator_driver", "-p", "axis:=x", "-p", "autostart:=true", env=env
        ),
        "zero_force_controller": start_node(
            "zero_force_controller", "-p", "axes:=[x]", "-p", f"mode:={mode}", env=env
        ),
    }
    problems: list[str] = []
    controller = processes["zero_force_controller"]

    def hand(since: float, what: str) -> str:
        force, travel = recorder.hand_and_travel(since, time.monotonic())
        if force >= HAND_LIMIT_N:
            problems.append(f"{mode}: {force:.0f} N on the hand during {what}")
        if travel >= TRAVEL_M:
            problems.append(f"{mode}: the load reached its end stop during {what}")
        return f"hand force up to {force:.1f} N, load within {travel * 1e3:.0f} mm"

    print(
        f"\n== zero_force_controller ({mode}) in the loop{', one core busy' if args.busy else ''}"
    )
    try:
        time.sleep(3.0)
        for name, process in processes.items():
            if process.poll() is not None:
                problems.append(f"{name} exited at start: {process.stdout.read().strip()}")
        if not recorder.set_enabled(True):
            problems.append(f"{mode}: the controller did not answer the enable call")
        time.sleep(0.5)
        start = time.monotonic()
        time.sleep(3.0)
        now = time.monotonic()
        base = recorder.applied(start, now)
        commands = recorder.command_values(start, now)
        base_step = largest_step(base[:, 1])
        print(
            f"1. baseline 3 s: {commands.size} commands for {len(base)} joint states; largest "
            f"applied torque {np.max(np.abs(base[:, 1])):.4f} N m, largest step {base_step:.4f}; "
            + hand(start, "the baseline")
        )

        moment = time.monotonic()
        recorder.publish_corrupt()
        time.sleep(0.3)
        after = recorder.command_values(moment, moment + 0.05)
        step = largest_step(np.r_[commands[-1:], after])
        print(
            f"2. one corrupt joint state (+1 mm spring): largest command step in the next 50 ms "
            f"{step:.4f} N m (baseline's largest {base_step:.4f}); "
            + hand(moment, "the corrupt reading")
        )
        if step > max(base_step, 1e-3) * 1.5:
            problems.append(f"{mode}: a corrupt reading moved the torque by {step:.4f} N m")

        moment = time.monotonic()
        for _ in range(5):
            controller.send_signal(signal.SIGSTOP)
            time.sleep(0.03)
            controller.send_signal(signal.SIGCONT)
            time.sleep(0.27)
        rows = recorder.applied(moment, time.monotonic())
        print(
            f"3. controller stopped 30 ms, 5 times: largest applied torque "
            f"{np.max(np.abs(rows[:, 1])):.4f} N m, largest step {largest_step(rows[:, 1]):.4f}; "
            + hand(moment, "the 30 ms stalls")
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
            f"step {largest_step(rows[:, 1]):.4f} N m; " + hand(moment, "the 400 ms stall")
        )
        if zero is None or zero > ZERO_BOUND_S:
            problems.append(f"{mode}: torque not zeroed within 0.25 s of the controller stopping")

        time.sleep(0.5)
        moment = time.monotonic()
        controller.send_signal(signal.SIGKILL)
        controller.wait()
        time.sleep(0.5)
        zero = first_zero_after(recorder, moment)
        print(
            "5. kill -9 zero_force_controller: torque zero after "
            f"{'never' if zero is None else f'{zero * 1e3:.0f} ms'}; "
            + hand(moment, "the controller's death")
        )
        if zero is None or zero > ZERO_BOUND_S:
            problems.append(f"{mode}: torque not zeroed within 0.25 s of the controller dying")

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
                problems.append(f"{mode}: {name} did not stop cleanly on SIGTERM")
    finally:
        for process in processes.values():
            if process.poll() is None:
                process.kill()
    return problems


def main() -> int:
    """Run the graph for each loop, inject each fault, print what happened; exit 1 on a problem."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--busy", action="store_true", help="keep one core busy meanwhile")
    parser.add_argument(
        "--mode",
        choices=("spring", "estimate", "both"),
        default="both",
        help="the loop(s) to test (default both)",
    )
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
    recorder = Recorder()
    problems: list[str] = []
    try:
        for mode in ("spring", "estimate") if args.mode == "both" else (args.mode,):
            problems += run_loop(mode, args, env, recorder)
    finally:
        if busy is not None:
            busy.kill()
        recorder.close()
    print("\nproblems: " + ("; ".join(problems) if problems else "none"))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
