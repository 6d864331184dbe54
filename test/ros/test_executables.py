"""The node executables, found as `ros2 run` finds them, run and stop cleanly.

Each node executable, found the way `ros2 run` finds it in a colcon install, runs in its own process
over real DDS and shuts down cleanly on Ctrl-C.
"""

from __future__ import annotations

import signal
import subprocess
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

import rfsea_core
from rfsea_core.scenarios import scenario
from rfsea_ros.bag.simulated import write_simulation_bag
from test.ros.conftest import wait_for
from test.ros.probes import Probe
from test.workspace import ros2run_resolve, sourced_environment


class Process:
    def __init__(self, env, path, *args):
        self.popen = subprocess.Popen(
            [str(path), *args], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )

    def stop(self) -> tuple[int, str]:
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
        try:
            out, _ = self.popen.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            out, _ = self.popen.communicate()
            raise AssertionError(f"did not stop on SIGINT:\n{out}")
        return self.popen.returncode, out


@pytest.fixture()
def run(workspace, graph):
    env = sourced_environment(workspace)
    started: list[Process] = []

    def start(executable: str, *args: str) -> Process:
        process = Process(env, ros2run_resolve(env, "rfsea_ros", executable), *args)
        started.append(process)
        return process

    yield start
    for process in started:
        if process.popen.poll() is None:
            process.popen.kill()
            process.popen.communicate()


def stopped_cleanly(process: Process) -> str:
    code, out = process.stop()
    assert code == 0, out
    assert "Traceback" not in out, out
    return out


def test_sim_plant_driver_and_estimator_as_separate_processes(run, graph):
    probe = graph.add(Probe())
    probe.record("/stage/x/joint_states", JointState)
    probe.record("/stage/x/external_force", WrenchStamped)
    probe.record("/stage/x/torque_command", Float64)
    plant = run(
        "sim_plant",
        "--ros-args",
        "-p",
        "axes:=[x]",
        "-p",
        "rate_hz:=200.0",
        "-p",
        "profile:=thesis",
    )
    driver = run("actuator_driver", "--ros-args", "-p", "axis:=x", "-p", "autostart:=true")
    estimator = run(
        "force_estimator", "--ros-args", "-p", "axes:=[x]", "-p", "sample_interval_s:=0.005"
    )
    torque = run("torque_profile", "--ros-args", "-p", "axes:=[x]", "-p", "rate_hz:=200.0")
    wait_for(
        lambda: probe.count("/stage/x/external_force") > 100, 30, "estimates from the process graph"
    )
    wait_for(
        lambda: probe.count("/stage/x/torque_command") > 10,
        30,
        "torque commands from torque_profile",
    )
    wait_for(lambda: "actuator_driver_x" in probe.get_node_names(), 10, "the driver in the graph")
    for process in (torque, estimator, driver, plant):
        stopped_cleanly(process)


def test_stage_runs_for_its_duration_and_prints_the_summary(run):
    stage = run("stage", "--ros-args", "-p", "duration_s:=2.0", "-p", "rate_hz:=250.0")
    out, _ = stage.popen.communicate(timeout=60)
    assert stage.popen.returncode == 0, out
    assert "estimate RMS error" in out and " | x: " in out
    assert max(len(line) for line in out.splitlines() if not line.startswith("[")) <= 100, out


def test_bag_player_plays_a_bag_into_the_graph(run, graph, tmp_path):
    params = rfsea_core.ActuatorParams()
    sim = {"x": scenario("thesis_drive").run(params)}
    bag = write_simulation_bag(tmp_path / "bag", {"x": _shorten(sim["x"], 300)}, {"x": params})
    probe = graph.add(Probe())
    probe.record("/stage/x/joint_states", JointState)
    from rosgraph_msgs.msg import Clock

    probe.record("/clock", Clock)
    player = run(
        "bag_player",
        "--ros-args",
        "-p",
        f"bag:={bag}",
        "-p",
        "rate:=2.0",
        "-p",
        "wait_for_subscribers:=1",
    )
    wait_for(
        lambda: probe.count("/stage/x/joint_states") == 300, 30, "every joint state of the bag"
    )
    out, _ = player.popen.communicate(timeout=30)
    assert player.popen.returncode == 0, out
    assert "900 messages played" in out  # joint states, load cell, applied force
    assert probe.count("/clock") > 10
    first = probe.get("/stage/x/joint_states")[0]
    assert first.position[1] == sim["x"].spring_deformation[0]


def _shorten(result, n):
    return result._replace(**{name: getattr(result, name)[:n] for name in result._fields})


SIGNALLED = {
    "sim_plant": ("--ros-args", "-p", "axes:=[x]", "-p", "rate_hz:=200.0"),
    "actuator_driver": (
        "--ros-args",
        "-p",
        "axis:=x",
        "-p",
        "autostart:=true",
        "-p",
        "estimator:=kalman",
        "-p",
        "sample_interval_s:=0.005",
    ),
    "force_estimator": ("--ros-args", "-p", "axes:=[x]"),
    "torque_profile": ("--ros-args", "-p", "axes:=[x]", "-p", "rate_hz:=200.0"),
    "stage": ("--ros-args", "-p", "duration_s:=0.0", "-p", "rate_hz:=250.0"),
}


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("executable", list(SIGNALLED))
def test_every_executable_stops_cleanly_on_sigint_and_sigterm(run, graph, executable, signum):
    """Started as ros2 run would, running, then signalled: the executable exits cleanly.

    Exit status 0 within 15 s, no traceback, no process left.  A driver's last current
    command is zero.
    """
    probe = graph.add(Probe(f"probe_{executable}_{signum.name}".lower()))
    probe.record("/stage/x/hw/current_command", Float64)
    probe.record("/stage/x/torque_command", Float64)
    probe.record("/diagnostics", DiagnosticArray)
    plant = run("sim_plant", *SIGNALLED["sim_plant"]) if executable == "actuator_driver" else None
    process = run(executable, *SIGNALLED[executable])
    alive = "/stage/x/torque_command" if executable == "torque_profile" else "/diagnostics"
    wait_for(lambda: probe.count(alive) > 0, 30, f"{executable} running")
    if executable == "actuator_driver":
        wait_for(
            lambda: probe.count("/stage/x/hw/current_command") > 10,
            30,
            "the driver commanding the plant",
        )
    process.popen.send_signal(signum)
    try:
        out, _ = process.popen.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        process.popen.kill()
        out, _ = process.popen.communicate()
        raise AssertionError(f"{executable} did not stop on {signum.name}:\n{out}")
    assert process.popen.returncode == 0, out
    assert "Traceback" not in out and "Exception ignored" not in out, out
    if executable == "actuator_driver":
        time.sleep(0.3)
        assert probe.get("/stage/x/hw/current_command")[-1].data == 0.0
        stopped_cleanly(plant)


def test_bad_node_parameters_end_with_a_reason_not_a_traceback(run):
    bad = run("sim_plant", "--ros-args", "-p", "profile:=nonsense")
    code, output = bad.popen.wait(timeout=30), bad.popen.stdout.read()
    assert code == 1 and "profile" in output and "Traceback" not in output
    missing = run("bag_player")
    code, output = missing.popen.wait(timeout=30), missing.popen.stdout.read()
    assert code == 1 and "parameter 'bag' is required" in output


def test_a_bad_parameter_file_path_is_one_line(run):
    for executable in ("sim_plant", "stage"):
        bad = run(executable, "--ros-args", "--params-file", "/nonexistent/rfsea.yaml")
        code, output = bad.popen.wait(timeout=30), bad.popen.stdout.read()
        assert code == 1 and "Traceback" not in output, output
        assert (
            output.strip()
            == "error: parameter file not found: /nonexistent/rfsea.yaml (--params-file)"
        )
