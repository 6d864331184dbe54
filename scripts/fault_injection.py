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

With ``--hand`` instead: sim_plant with a simulated hand holding the load
(``hand:=slow_oscillation``, axis x) and actuator_driver x running the
zero-force controller in its sampling loop (``--controller spring|estimate``),
the driver started first and the plant once the driver is up; one run of
``--seconds`` per fault the driver's safety layer must catch, injected at 2 s
(simulated) through sim_plant's ``fault`` parameters, then a second command
source, kill -9 of the driver and SIGTERM of every process at 2 s, and the
fault-free run (first: its peak hand force is the others' reference).  One
table row each against the issue's bars (torque zero within 0.25 s of the
fault or the hand force at most 20 N above the fault-free peak; never above
140 N; the load never at its 0.1 m travel limit); a run stopped before its
fault tested nothing and counts as missed.  Exit status 1 if a bar is missed.

Run:  .venv/bin/python scripts/fault_injection.py [--busy] [--seconds 6]
      .venv/bin/python scripts/fault_injection.py --hand [--controller estimate] [--busy]
          [--seconds 5]
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from collections import defaultdict
from typing import NamedTuple

from local_graph import OutputWatcher, environment, start_node

from rfsea_core.params import DEFAULT_TORQUE_CONSTANT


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


#: The sensor faults sim_plant injects that the driver's safety layer must catch.
HAND_FAULTS = (
    "stamps_frozen",
    "stamps_backwards",
    "spring_encoder_stuck",
    "spring_encoder_sign",
    "motor_encoder_stuck",
    "motor_encoder_sign",
    "stall_then_burst",
)

#: The hand suite's runs: the fault-free one first (its peak is the others' reference).
HAND_RUNS = ("fault_free", *HAND_FAULTS, "second_source", "kill_driver", "sigterm")

#: The issue's bars: torque zero within this of the fault (s), or the hand force at most this
#: above the fault-free peak (N); never above this (N); the load's travel limit (m).
ZERO_WITHIN_S, ABOVE_FAULT_FREE_N, FORCE_CEILING_N, TRAVEL_LIMIT_M = 0.25, 20.0, 140.0, 0.1

#: The simulated time at which the fault (or the event) comes, s.
FAULT_AT_S = 2.0

#: A torque no controller commands by chance: its current on hw/ says the second source got in.
INTRUDER_TORQUE_NM = 0.0123

SECOND_SOURCE = r"""
import sys, time, rclpy
from std_msgs.msg import Float64
from rfsea_ros.ros.cdr import encode_float64
from rfsea_ros.ros.transport import command_qos
rclpy.init()
node = rclpy.create_node("second_source", start_parameter_services=False)
pub = node.create_publisher(Float64, "/stage/x/torque_command", command_qos())
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    pub.publish(encode_float64(float(sys.argv[2])))
    time.sleep(0.001)
"""


class HandRecorder:
    """What one axis (x) of the hand graph does, each message with its receive time."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        from geometry_msgs.msg import WrenchStamped
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64

        from rfsea_ros.ros.cdr import decode_float64, decode_joint_state
        from rfsea_ros.ros.dataloop import DataLoop
        from rfsea_ros.ros.safety_status import safety_qos, safety_topic
        from rfsea_ros.ros.transport import sensor_qos

        rclpy.init()
        self.node = rclpy.create_node("hand_fault_recorder")
        self.loop = DataLoop(self.node)
        self.lock = threading.Lock()
        self.clear()
        self.loop.subscribe(
            Float64,
            "/stage/x/hw/current_command",
            lambda raw: self._keep(self.commanded, decode_float64(raw)),
            sensor_qos(),
        )
        self.loop.subscribe(
            JointState,
            "/stage/x/hw/encoders",
            lambda raw: self._keep(self.applied, decode_joint_state(raw)[3][0]),
            sensor_qos(),
        )
        self.loop.subscribe(
            WrenchStamped,
            "/stage/x/load_cell",
            self._on_load_cell,
            sensor_qos(),
        )
        self.node.create_subscription(
            DiagnosticStatus, safety_topic("x"), self._on_safety, safety_qos()
        )
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)
        self.loop.start()
        self._running = True
        self._spin = threading.Thread(target=self._spin_forever, daemon=True)
        self._spin.start()

    def clear(self) -> None:
        """Forget everything received (between runs)."""
        with self.lock:
            self.commanded: list[tuple[float, float]] = []  # A, driver -> plant
            self.applied: list[tuple[float, float]] = []  # A, the plant's (hw/encoders effort)
            self.hand_force: list[tuple[float, float]] = []  # N, the load cell
            self.load_cell_stamps: list[tuple[float, int]] = []  # (receive time, stamp ns)
            self.safety: list[tuple[float, str, str]] = []  # (time, state, cause)
            self.plant: list[tuple[float, dict[str, str]]] = []  # sim_plant's diagnostics
            self.plant_wall_ns: list[int] = []  # time.time_ns() at each of them

    def _spin_forever(self) -> None:
        import rclpy

        while self._running:
            rclpy.spin_once(self.node, timeout_sec=0.1)

    def _keep(self, series: list[tuple[float, float]], value: float) -> None:
        with self.lock:
            series.append((time.monotonic(), value))

    def _on_load_cell(self, raw: bytes) -> None:
        from rfsea_ros.ros.cdr import decode_wrench_stamped

        stamp, xyz = decode_wrench_stamped(raw)
        now = time.monotonic()
        with self.lock:
            self.hand_force.append((now, xyz[0]))
            self.load_cell_stamps.append((now, stamp))

    def _on_safety(self, msg) -> None:
        values = {kv.key: kv.value for kv in msg.values}
        with self.lock:
            self.safety.append((time.monotonic(), values.get("state", ""), values.get("cause", "")))

    def _on_diagnostics(self, msg) -> None:
        now, wall_ns = time.monotonic(), time.time_ns()
        with self.lock:
            for status in msg.status:
                if status.name == "rfsea sim_plant":
                    values = {kv.key: kv.value for kv in status.values}
                    values["_message"] = status.message
                    self.plant.append((now, values))
                    self.plant_wall_ns.append(wall_ns)

    def state(self) -> str:
        """The driver's latest safety state ('' before the first)."""
        with self.lock:
            return self.safety[-1][1] if self.safety else ""

    def sim_time_at(self, sim_s: float) -> float | None:
        """When (time.monotonic) the load cell sample of simulated time ``sim_s`` arrived.

        The plant stamps sample k with its start (wall clock) + k dt; its
        diagnostics say how far behind that schedule it is (``lag_s``), which
        gives its start: the wall clock at a diagnostic, less the simulated
        time and the lag.  None until that sample has arrived.
        """
        with self.lock:
            if not self.plant:
                return None
            values, wall_ns = self.plant[0][1], self.plant_wall_ns[0]
            start_ns = wall_ns - (float(values["sim_time_s"]) + float(values["lag_s"])) * 1e9
            due = start_ns + sim_s * 1e9
            return next((t for t, stamp in self.load_cell_stamps if stamp >= due), None)

    def close(self) -> None:
        """Stop receiving, destroy the node and shut rclpy down."""
        import rclpy

        self._running = False
        self._spin.join(timeout=2)
        self.loop.destroy()
        self.node.destroy_node()
        rclpy.try_shutdown()


class HandRun(NamedTuple):
    """What one run of the hand suite measured (times in s from the fault, forces in N)."""

    name: str
    stopped_after: float | None  # the safety state went stopped (None: never)
    cause: str
    zeroed_after: float | None  # the current's final zero stretch began (None: not zeroed)
    peak_before: float
    peak_after: float
    current_before: float  # peak |commanded current| in the 1.5 s before the fault, A
    load_peak: float | None  # largest |load position| in the plant's 1 Hz diagnostics, m
    at_end_stop: bool
    real_time_factor: float | None  # the lowest the plant reported during the run
    note: str
    failures: tuple[str, ...]  # what went wrong beyond the force and torque bars


def hand_graph(fault: str, controller: str) -> dict[str, list[str]]:
    """The hand graph's commands: the drivers first, the plant (holding the hand) last."""
    plant = ["sim_plant", "-p", "hand:=slow_oscillation", "-p", "profile:=none"]
    plant += ["-p", "axes:=[x]"]
    if fault in HAND_FAULTS:
        plant += ["-p", f"fault:={fault}", "-p", "fault_axis:=x", "-p", f"fault_at_s:={FAULT_AT_S}"]
    driver = ["actuator_driver", "-p", "axis:=x", "-p", "autostart:=true"]
    driver += ["-p", f"controller:={controller}", "-p", "start_enabled:=true"]
    return {"driver_x": driver, "sim_plant": plant}


def final_zero(series: list[tuple[float, float]], since: float) -> float | None:
    """Seconds from ``since`` to the start of the series' final stretch of zeros (None: none).

    Negative: the stretch began before ``since``.
    """
    if not series or series[-1][1] != 0.0:
        return None
    last_nonzero = max((t for t, v in series if v != 0.0), default=since)
    later = [t for t, v in series if t > last_nonzero]
    return later[0] - since if later else None


def hand_run(
    name: str, recorder: HandRecorder, env: dict[str, str], seconds: float, controller: str
) -> HandRun:
    """Start the hand graph, inject ``name`` at FAULT_AT_S, measure, and stop the graph."""
    recorder.clear()
    watchers: dict[str, OutputWatcher] = {}
    notes: list[str] = []
    failures: list[str] = []
    intruder: subprocess.Popen | None = None
    try:
        for process_name, (executable, *ros_args) in hand_graph(name, controller).items():
            watchers[process_name] = OutputWatcher(start_node(executable, *ros_args, env=env))
            if process_name == "driver_x":  # the driver up (and seen) before the plant starts
                deadline = time.monotonic() + 30
                while not recorder.state() and time.monotonic() < deadline:
                    time.sleep(0.05)
                if not recorder.state():
                    failures.append("no safety state from the driver within 30 s")
        deadline = time.monotonic() + 30 + FAULT_AT_S * 5
        fault_at = None
        while fault_at is None and time.monotonic() < deadline:
            time.sleep(0.02)
            if name in HAND_FAULTS:
                fault_at = watchers["sim_plant"].first("injected at")
            else:
                fault_at = recorder.sim_time_at(FAULT_AT_S)
            if any(w.process.poll() is not None for w in watchers.values()):
                break
        if fault_at is None:
            dead = [n for n, w in watchers.items() if w.process.poll() is not None]
            failures.append(f"no fault time (exited: {', '.join(dead) or 'none'})")
            fault_at = time.monotonic()
        if name == "second_source":
            intruder = subprocess.Popen(
                [sys.executable, "-c", SECOND_SOURCE, str(seconds), str(INTRUDER_TORQUE_NM)],
                env=env,
            )
        elif name == "kill_driver":
            watchers["driver_x"].process.send_signal(signal.SIGKILL)
        elif name == "sigterm":
            exits = []
            for process_name, watcher in watchers.items():
                watcher.process.send_signal(signal.SIGTERM)
            for process_name, watcher in watchers.items():
                try:
                    code: int | None = watcher.process.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    code = None
                watcher.join(2)
                waited = time.monotonic() - fault_at
                traceback = "Traceback" in watcher.text()
                exits.append(
                    f"{process_name} {code} in {waited:.1f} s{' TRACEBACK' if traceback else ''}"
                )
                if code != 0 or traceback:
                    failures.append(f"{process_name} did not stop cleanly on SIGTERM")
            notes.insert(0, "exits: " + ", ".join(exits))
        remaining = fault_at + max(seconds - FAULT_AT_S, 0.5) - time.monotonic()
        if remaining > 0:
            time.sleep(remaining)
    finally:
        if intruder is not None:
            intruder.kill()
            intruder.wait()
        for watcher in watchers.values():
            if watcher.process.poll() is None:
                watcher.process.send_signal(signal.SIGKILL)
            watcher.process.wait()
    with recorder.lock:
        safety = list(recorder.safety)
        commanded = list(recorder.commanded)
        applied = list(recorder.applied)
        forces = list(recorder.hand_force)
        plant = list(recorder.plant)
    stop = next(((t, cause) for t, state, cause in safety if state == "stopped"), None)
    if stop is not None and stop[0] < fault_at and name not in ("fault_free", "sigterm"):
        failures.append(
            f"stopped {fault_at - stop[0]:.2f} s before the fault ({stop[1]}): the fault untested"
        )
    # kill -9 of the driver: nobody commands any more; what counts is the plant's own current
    zeroed = final_zero(applied if name == "kill_driver" else commanded, fault_at)
    if name == "second_source":
        intruder_current = INTRUDER_TORQUE_NM / DEFAULT_TORQUE_CONSTANT
        if any(abs(v - intruder_current) < 1e-6 for t, v in commanded if t >= fault_at):
            failures.append("the second source's command reached the plant")
        else:
            notes.append("the second source's command never reached the plant")
    before = [abs(f) for t, f in forces if fault_at - 1.5 <= t < fault_at] or [float("nan")]
    after = [abs(f) for t, f in forces if t >= fault_at] or [float("nan")]
    positions = [abs(float(v["x_load_position_m"])) for _, v in plant if "x_load_position_m" in v]
    factors = [float(v["real_time_factor"]) for _, v in plant[1:]]  # the first window: start-up
    return HandRun(
        name,
        None if stop is None else stop[0] - fault_at,
        "" if stop is None else stop[1],
        zeroed,
        max(before),
        max(after),
        max((abs(v) for t, v in commanded if fault_at - 1.5 <= t < fault_at), default=float("nan")),
        max(positions, default=None),
        any("end stop" in v["_message"] for _, v in plant),
        min(factors, default=None),
        "; ".join(notes),
        tuple(failures),
    )


def hand_bars(run: HandRun, fault_free_peak: float) -> list[str]:
    """The issue's bars that ``run`` misses (empty: all met)."""
    missed = []
    if run.name == "fault_free":
        if run.stopped_after is not None:
            missed.append(f"the fault-free run stopped ({run.cause})")
    elif run.name != "sigterm":
        zero_in_time = run.zeroed_after is not None and run.zeroed_after <= ZERO_WITHIN_S
        if not zero_in_time and not run.peak_after <= fault_free_peak + ABOVE_FAULT_FREE_N:
            missed.append(
                f"torque not zero within {ZERO_WITHIN_S} s and hand force {run.peak_after:.0f} N "
                f"more than {ABOVE_FAULT_FREE_N:.0f} N above the fault-free {fault_free_peak:.0f} N"
            )
    missed.extend(run.failures)
    if run.name not in ("fault_free", "sigterm") and not run.current_before > 0.0:
        missed.append(
            "no current commanded in the 1.5 s before the fault (or none received): "
            "the controller was not driving the axis, the fault untested"
        )
    if not (run.peak_before <= FORCE_CEILING_N or math.isnan(run.peak_before)):
        missed.append(f"hand force above {FORCE_CEILING_N:.0f} N before the fault")
    if not run.peak_after <= FORCE_CEILING_N:
        missed.append(f"hand force above {FORCE_CEILING_N:.0f} N")
    if run.at_end_stop or (run.load_peak is not None and run.load_peak >= TRAVEL_LIMIT_M):
        missed.append("the load at its travel limit")
    return missed


def hand_suite(seconds: float, controller: str, busy: bool) -> int:
    """Every fault of the hand suite in turn; one table row each; 1 if a bar is missed."""
    env = environment()
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    spinner = subprocess.Popen(["yes"], stdout=subprocess.DEVNULL) if busy else None
    recorder = HandRecorder()
    print(
        f"hand suite: sim_plant (hand slow_oscillation, axis x) and actuator_driver x "
        f"(controller {controller}) as processes, {seconds:g} s a run, the fault at "
        f"{FAULT_AT_S:g} s (simulated){', one core busy' if busy else ''}; times from the fault"
    )
    header = (
        f"{'run':<21}{'stopped':>8} {'cause':<28}{'zero':>7}{'I pre':>6}{'F pre':>7}{'F post':>7}"
        f"{'|x_l|':>7}{'rtf':>6}  bars"
    )
    print(header)
    print("-" * len(header))
    failed = False
    fault_free_peak = float("nan")
    try:
        for name in HAND_RUNS:
            run = hand_run(name, recorder, env, seconds, controller)
            if name == "fault_free":
                fault_free_peak = run.peak_after
            missed = hand_bars(run, fault_free_peak)
            failed = failed or bool(missed)

            def ms(value: float | None) -> str:
                return "-" if value is None else f"{value:.3f}"

            rtf = "?" if run.real_time_factor is None else f"{run.real_time_factor:.2f}"
            position = "?" if run.load_peak is None else f"{run.load_peak:.3f}"
            print(
                f"{name:<21}{ms(run.stopped_after):>8} {run.cause[:27]:<28}"
                f"{ms(run.zeroed_after):>7}{run.current_before:>6.2f}"
                f"{run.peak_before:>7.1f}{run.peak_after:>7.1f}{position:>7}{rtf:>6}  "
                f"{'met' if not missed else 'MISSED'}",
                flush=True,
            )
            if missed:
                report("      missed: " + "; ".join(missed))
            if name == "fault_free" and not run.current_before > 0.0:
                report("      no current commanded before the fault: a passive baseline")
            if run.cause[27:]:
                report(f"      cause: {run.cause}")
            if run.note:
                report(f"      {run.note}")
            if run.real_time_factor is not None and run.real_time_factor < 0.8:
                report(f"      NOT REPRESENTATIVE: real-time factor {run.real_time_factor:.2f}")
    finally:
        recorder.close()
        if spinner is not None:
            spinner.kill()
    print(
        "columns: stopped = the driver's /stage/x/safety went stopped, s after the fault; zero = "
        "the current commands' final zero stretch began (kill_driver: the plant's applied "
        "current), s after the fault, - = not zeroed; I pre = peak |current command| in the "
        "1.5 s before the fault, A; F pre / F post = peak |hand force| "
        "(load cell) in the 1.5 s before / after the fault, N; |x_l| = largest |load position| in "
        "the plant's 1 Hz diagnostics, m; rtf = the lowest real-time factor the plant reported"
    )
    print("bars: " + ("MISSED" if failed else "all met"))
    return 1 if failed else 0


def main() -> int:
    """Start the graph, inject the faults in turn and print what was measured."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--busy", action="store_true", help="keep one core busy meanwhile (yes > /dev/null)"
    )
    parser.add_argument(
        "--seconds", type=float, default=6.0, help="length of the baseline (--hand: of a run), s"
    )
    parser.add_argument(
        "--hand",
        action="store_true",
        help="the hand suite: a simulated hand holds the load, the driver runs the zero-force "
        "controller; each fault the safety layer must catch, one run each",
    )
    parser.add_argument(
        "--controller",
        choices=("spring", "estimate"),
        default="spring",
        help="--hand: the driver's in-loop zero-force controller",
    )
    args = parser.parse_args()
    if args.hand:
        if args.seconds <= FAULT_AT_S:
            print(f"fault_injection: --seconds must exceed {FAULT_AT_S:g} with --hand")
            return 1
        return hand_suite(args.seconds, args.controller, args.busy)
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
