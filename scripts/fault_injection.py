#!/usr/bin/env python3
"""Fault injection on the separate-process graph (the launch file's graph), a script, not a test.

Starts sim_plant, two actuator_drivers estimating in their sampling loop,
force_estimator (source drivers) and torque_profile as processes, the way
`ros2 launch rfsea_ros stage.launch.py` does, optionally with one core kept
busy (``--busy``), and measures from a recorder process of its own:

1. baseline: samples the drivers estimated out of those the plant produced,
   estimate and spring-force RMS error against the simulated load cell;
2. kill -9 torque_profile: time until the driver commands zero current;
3. a command flood (a process publishing torque commands as fast as it can):
   the driver's sample rate meanwhile, and how late a changed command lands;
4. kill -9 a driver: time until the plant's own watchdog zeroes its current,
   and the load's largest excursion afterwards (end stops at 0.1 m);
5. kill -9 force_estimator, kill -9 sim_plant: what the others report;
6. SIGTERM to every process: exit status and time to exit.

Run:  .venv/bin/python scripts/fault_injection.py [--busy] [--seconds 6]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from collections import defaultdict

from local_graph import environment, start_node


class Graph:
    """The launch file's processes."""

    COMMANDS = {
        "sim_plant": ["sim_plant", "-p", "profile:=thesis"],
        "driver_x": [
            "actuator_driver",
            "-p",
            "axis:=x",
            "-p",
            "autostart:=true",
            "-p",
            "observer:=kalman",
        ],
        "driver_y": [
            "actuator_driver",
            "-p",
            "axis:=y",
            "-p",
            "autostart:=true",
            "-p",
            "observer:=kalman",
        ],
        "force_estimator": ["force_estimator", "-p", "source:=drivers"],
        "torque_profile": ["torque_profile"],
    }

    def __init__(self, env: dict[str, str]) -> None:
        self.env = env
        self.processes: dict[str, subprocess.Popen] = {}
        for name, command in self.COMMANDS.items():
            self.start(name)

    def start(self, name: str) -> None:
        """Start one of the graph's processes by name (its output captured)."""
        executable, *args = self.COMMANDS[name]
        self.processes[name] = start_node(executable, *args, env=self.env)

    def kill(self, name: str) -> None:
        """Kill one of the graph's processes with SIGKILL and wait for it."""
        self.processes[name].send_signal(signal.SIGKILL)
        self.processes[name].wait()

    def terminate_all(self) -> list[tuple[str, int | None, float, bool]]:
        """SIGTERM to each living process.

        Returns (name, exit status, seconds to exit, traceback printed) of each.
        """
        results = []
        for name, process in self.processes.items():
            if process.poll() is not None:
                continue
            start = time.monotonic()
            process.send_signal(signal.SIGTERM)
            try:
                out, _ = process.communicate(timeout=15)
            except subprocess.TimeoutExpired:
                process.kill()
                out, _ = process.communicate()
                results.append((name, None, 15.0, "Traceback" in out))
                continue
            results.append((name, process.returncode, time.monotonic() - start, "Traceback" in out))
        return results


class Recorder:
    """Receives what the graph publishes (raw, on a data loop) and keeps receive times."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64

        from rfsea_ros.ros.dataloop import DataLoop
        from rfsea_ros.ros.transport import sensor_qos

        rclpy.init()
        self.node = rclpy.create_node("fault_recorder")
        self.loop = DataLoop(self.node)
        self.lock = threading.Lock()
        self.currents: dict[str, list[tuple[float, float]]] = defaultdict(list)  # driver -> plant
        self.applied: dict[str, list[tuple[float, float]]] = defaultdict(
            list
        )  # plant's actual current
        self.forces: dict[str, dict[int, dict[str, float]]] = defaultdict(dict)
        self.diagnostics: dict[str, dict[str, str]] = {}
        from rfsea_ros.ros.cdr import decode_float64, decode_joint_state, decode_wrench_stamped

        for axis in "x":  # one axis: a recorder of both would load the machine it measures
            self.loop.subscribe(
                Float64,
                f"/stage/{axis}/hw/current_command",
                lambda raw, a=axis: self._keep(self.currents[a], decode_float64(raw)),
                sensor_qos(),
            )
            self.loop.subscribe(
                JointState,
                f"/stage/{axis}/hw/encoders",
                lambda raw, a=axis: self._keep(self.applied[a], decode_joint_state(raw)[3][0]),
                sensor_qos(),
            )
            for kind in ("external_force", "spring_force", "load_cell"):

                def force(raw: bytes, a: str = axis, k: str = kind) -> None:
                    stamp, xyz = decode_wrench_stamped(raw)
                    with self.lock:
                        self.forces[a].setdefault(stamp, {})[k] = xyz[0 if a == "x" else 1]

                self.loop.subscribe(WrenchStamped, f"/stage/{axis}/{kind}", force, sensor_qos())
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)
        self.loop.start()
        self._spin = threading.Thread(target=self._spin_forever, daemon=True)
        self._running = True
        self._spin.start()

    def _spin_forever(self) -> None:
        import rclpy

        while self._running:
            rclpy.spin_once(self.node, timeout_sec=0.1)

    def _keep(self, series: list[tuple[float, float]], value: float) -> None:
        with self.lock:
            series.append((time.monotonic(), value))

    def _on_diagnostics(self, msg) -> None:
        with self.lock:
            for status in msg.status:
                values = {kv.key: kv.value for kv in status.values}
                values["_message"], values["_level"] = status.message, str(status.level[0])
                self.diagnostics[status.name] = values

    def status(self, name: str) -> dict[str, str]:
        """The latest values of the diagnostic status ``name`` (empty before the first)."""
        with self.lock:
            return dict(self.diagnostics.get(name, {}))

    def first_after(
        self, series: list[tuple[float, float]], since: float, predicate
    ) -> float | None:
        """Seconds from ``since`` to the first later value that ``predicate`` accepts, or None."""
        with self.lock:
            for t, value in series:
                if t >= since and predicate(value):
                    return t - since
        return None

    def delivered(self, axis: str, since_stamp: int) -> tuple[int, int]:
        """(stamps with an estimate, stamps the plant sampled: its load cell) since a stamp."""
        with self.lock:
            rows = [
                r for s, r in self.forces[axis].items() if s >= since_stamp and "load_cell" in r
            ]
        return sum("external_force" in r for r in rows), len(rows)

    def rms_errors(self, axis: str, since_stamp: int) -> tuple[float, float, int]:
        """RMS errors of the estimate and the spring force against the load cell, and the count.

        Over the stamps since ``since_stamp`` that have all three.
        """
        with self.lock:
            rows = [r for s, r in self.forces[axis].items() if s >= since_stamp and len(r) == 3]
        if not rows:
            return float("nan"), float("nan"), 0
        est = sum((r["external_force"] - r["load_cell"]) ** 2 for r in rows) / len(rows)
        spring = sum((r["spring_force"] - r["load_cell"]) ** 2 for r in rows) / len(rows)
        return est**0.5, spring**0.5, len(rows)

    def close(self) -> None:
        """Stop receiving, destroy the node and shut rclpy down."""
        import rclpy

        self._running = False
        self._spin.join(timeout=2)
        self.loop.destroy()
        self.node.destroy_node()
        rclpy.try_shutdown()


FLOOD = r"""
import sys, time, rclpy
from std_msgs.msg import Float64
from rfsea_ros.ros.cdr import encode_float64
from rfsea_ros.ros.transport import command_qos
rclpy.init()
node = rclpy.create_node("flooder", start_parameter_services=False)
pub = node.create_publisher(Float64, "/stage/x/torque_command", command_qos())
end, switch = time.monotonic() + float(sys.argv[1]), time.monotonic() + float(sys.argv[1]) / 2
sent = 0
while time.monotonic() < end:
    value = 0.001 if time.monotonic() < switch else 0.005
    pub.publish(encode_float64(value)); sent += 1
print(sent, switch)     # CLOCK_MONOTONIC is the same in every process of the machine
"""


def main() -> int:
    """Start the graph, inject the faults in turn and print what was measured."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--busy", action="store_true", help="keep one core busy meanwhile (yes > /dev/null)"
    )
    parser.add_argument("--seconds", type=float, default=6.0, help="length of the baseline, s")
    args = parser.parse_args()
    env = environment()
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    busy = subprocess.Popen(["yes"], stdout=subprocess.DEVNULL) if args.busy else None
    kt = 13.6e-3
    graph = Graph(env)
    recorder = Recorder()
    problems: list[str] = []
    try:
        time.sleep(4.0)  # start-up and discovery
        for name, process in graph.processes.items():
            if process.poll() is not None:  # a process that did not start is no graph
                out = process.stdout.read().strip() if process.stdout else ""
                problems.append(f"{name} exited at start ({process.returncode}): {out}")
        report(f"graph: 5 processes at 1 kHz{', one core busy' if busy else ''}")
        start_samples = int(recorder.status("rfsea sim_plant").get("samples", 0))
        start_accepted = {
            a: int(recorder.status(f"rfsea force_estimator {a}").get("accepted", 0)) for a in "xy"
        }
        start_stamp = time.time_ns()
        time.sleep(args.seconds)
        plant = recorder.status("rfsea sim_plant")
        produced = int(plant.get("samples", 0)) - start_samples
        report(f"1. baseline {args.seconds:g} s, real-time factor {plant.get('real_time_factor')}")
        for axis in "xy":
            estimation = recorder.status(f"rfsea force_estimator {axis}")
            accepted = int(estimation.get("accepted", 0)) - start_accepted[axis]
            line = (
                f"   {axis}: estimated {accepted} of {produced} samples "
                f"(~{100 * accepted / max(produced, 1):.0f} %, "
                f"from diagnostics), max gap {estimation.get('max_stamp_gap_ms')} ms"
            )
            if axis == "x":
                estimated, sampled = recorder.delivered(axis, start_stamp)
                line = (
                    f"   {axis}: estimated {estimated} of the {sampled} samples the plant took "
                    f"({100 * estimated / max(sampled, 1):.1f} %), "
                    f"max gap {estimation.get('max_stamp_gap_ms')} ms"
                )
                estimate, spring, rows = recorder.rms_errors(axis, start_stamp)
                if not spring > 5.0:  # the 2 A drive puts the spring ~25 N off the load cell
                    problems.append(
                        f"spring force within {spring:.1f} N of the load cell: the torque "
                        "profile's commands were not applied"
                    )
                line += (
                    f"; RMS error against the load cell: estimate {estimate:.2f} N, "
                    f"spring {spring:.2f} N "
                    f"({rows} samples)"
                )
            report(line)

        killed = time.monotonic()
        graph.kill("torque_profile")
        time.sleep(0.6)
        zero = recorder.first_after(recorder.currents["x"], killed, lambda v: v == 0.0)
        if zero is None or zero > 0.25:
            problems.append("driver x did not zero the current within 250 ms")
        report(
            f"2. kill -9 torque_profile: driver x commands zero current after "
            f"{'never' if zero is None else f'{zero * 1e3:.0f} ms'} (watchdog 100 ms, bound 250 ms)"
        )

        seconds = 4.0
        rate_before = float(recorder.status("rfsea actuator x").get("reading_rate_hz", 0))
        commands_before = len(recorder.currents["x"])
        plant_before = int(recorder.status("rfsea sim_plant").get("samples", 0))
        flooder = subprocess.Popen(
            [sys.executable, "-c", FLOOD, str(seconds)], env=env, stdout=subprocess.PIPE, text=True
        )
        sent_text, switch_text = flooder.communicate(timeout=60)[0].split()
        sent, switched = int(sent_text), float(switch_text)
        landed = recorder.first_after(
            recorder.currents["x"], switched, lambda v: abs(v - 0.005 / kt) < 1e-9
        )
        time.sleep(1.2)
        plant_samples = int(recorder.status("rfsea sim_plant").get("samples", 0)) - plant_before
        # the driver writes a current command for every reading it handles (and every 50 ms)
        driver_commands = len(recorder.currents["x"]) - commands_before
        dropped = recorder.status("rfsea actuator x").get("stale_commands_dropped")
        applied = "never" if landed is None else f"{landed * 1e3:.0f} ms"
        report(
            f"3. command flood: {sent / seconds:.0f} commands/s for {seconds:g} s; the plant "
            f"simulated {plant_samples} samples meanwhile, driver x wrote {driver_commands} "
            f"current commands (one per reading it handled, and one each 50 ms; "
            f"{rate_before:.0f} readings/s before); a changed command applied after {applied}; "
            f"{dropped} stale commands dropped"
        )
        time.sleep(0.5)

        graph.start("torque_profile")
        restarted = time.monotonic()
        deadline = restarted + 20
        while (
            time.monotonic() < deadline
            and recorder.first_after(
                recorder.applied["x"], restarted + 0.5, lambda v: abs(v) > 0.05
            )
            is None
        ):
            time.sleep(0.1)  # until the plant applies a current again
        time.sleep(0.5)
        killed = time.monotonic()
        graph.kill("driver_x")
        time.sleep(1.5)
        zeroed = recorder.first_after(recorder.applied["x"], killed, lambda v: v == 0.0)
        if zeroed is None or zeroed > 0.25:
            problems.append("the plant did not zero the current within 250 ms")
        plant = recorder.status("rfsea sim_plant")
        report(
            f"4. kill -9 driver x: the plant applies zero current after "
            f"{'never' if zeroed is None else f'{zeroed * 1e3:.0f} ms'} "
            "(its watchdog 100 ms, bound 250 ms); "
            f"load x at {plant.get('x_load_position_m')} m; plant says: {plant.get('_message')}"
        )

        graph.kill("force_estimator")
        before = int(recorder.status("rfsea force_estimator y").get("accepted", 0))
        time.sleep(2.2)
        after = int(recorder.status("rfsea force_estimator y").get("accepted", 0))
        report(
            "5. kill -9 force_estimator: driver y kept estimating "
            f"({after - before} samples in ~2 s)"
        )
        graph.kill("sim_plant")
        time.sleep(2.5)
        driver = recorder.status("rfsea actuator y")
        report(
            f"   kill -9 sim_plant: driver y says '{driver.get('_message')}' "
            f"(level {driver.get('_level')})"
        )
        report("6. SIGTERM to the rest:")
        for name, code, seconds_, traceback in graph.terminate_all():
            if code != 0 or traceback:
                problems.append(f"{name} did not stop cleanly on SIGTERM")
            report(
                f"   {name}: exit status {code} after {seconds_:.2f} s"
                f"{', TRACEBACK' if traceback else ''}"
            )
    finally:
        recorder.close()
        for process in graph.processes.values():
            if process.poll() is None:
                process.kill()
        if busy is not None:
            busy.kill()
    print("problems: " + ("; ".join(problems) if problems else "none"))
    return 1 if problems else 0


def report(text: str) -> None:
    """Print one finding within 100 columns (continued lines indented)."""
    print(textwrap.fill(text, 100, subsequent_indent="      "), flush=True)


if __name__ == "__main__":
    sys.exit(main())
