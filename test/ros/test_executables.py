"""The node executables, found as `ros2 run` finds them, run and stop cleanly.

Each node executable, found the way `ros2 run` finds it in a colcon install, runs in its own process
over real DDS and shuts down cleanly on Ctrl-C.
"""

from __future__ import annotations

import re
import shlex
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

import rfsea_core
from rfsea_core.scenarios import scenario
from rfsea_ros.bag.simulated import write_simulation_bag
from test.ros.conftest import call_service, wait_for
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
        "observer:=kalman",
        "-p",
        "sample_interval_s:=0.005",
    ),
    "force_estimator": ("--ros-args", "-p", "axes:=[x]"),
    "torque_profile": ("--ros-args", "-p", "axes:=[x]", "-p", "rate_hz:=200.0"),
    "stage": ("--ros-args", "-p", "duration_s:=0.0", "-p", "rate_hz:=250.0"),
    "zero_force_controller": ("--ros-args", "-p", "axes:=[x]", "-p", "diagnostics_period_s:=0.2"),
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
    if executable == "actuator_driver":  # its last command, zero current, arrives
        wait_for(
            lambda: probe.get("/stage/x/hw/current_command")[-1].data == 0.0,
            10,
            "the driver's last current command to be zero",
        )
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


TYPO_FILE = "/**:\n  ros__parameters:\n    x:\n      spring_stifness: 1000.0\n"

#: A user's mistakes and the reason each must be told in one line (exit status 1).
MISTAKES = {
    "a word for a number": (
        "torque_profile",
        ("--ros-args", "-p", "frequency_hz:=eight"),
        "error: parameter 'frequency_hz' must be a number, got 'eight'",
    ),
    "a negative frequency": (
        "torque_profile",
        ("--ros-args", "-p", "frequency_hz:=-8.0"),
        "error: parameter 'frequency_hz' must be >= 0",
    ),
    "a misspelled observer": (
        "stage",
        ("--ros-args", "-p", "observer:=kalmn"),
        "error: parameter 'observer' must be one of kalman,",
    ),
    "the offline smoother live": (
        "actuator_driver",
        ("--ros-args", "-p", "observer:=smoother"),
        "offline only",
    ),
    "a backend that does not exist": (
        "actuator_driver",
        ("--ros-args", "-p", "backend:=no_such_module:Backend"),
        "error: parameter 'backend': cannot load 'no_such_module:Backend'",
    ),
    "a parameter of the last release": (
        "actuator_driver",
        ("--ros-args", "-p", "estimator:=kalman"),
        "it is now 'observer'",
    ),
    "a misspelled parameter": (
        "stage",
        ("--ros-args", "-p", "duraton_s:=1.0"),
        "error: unknown parameter 'duraton_s'",
    ),
    "a misspelled key in a parameter file": (
        "sim_plant",
        ("--ros-args", "--params-file", "{typo_file}"),
        "did you mean 'x.spring_stiffness'?",
    ),
    "an unstable zero-force design": (
        "zero_force_controller",
        ("--ros-args", "-p", "mode:=estimate", "-p", "mass_compensation:=0.9"),
        "is unstable with a hand of",
    ),
    "a zero-force mode that does not exist": (
        "zero_force_controller",
        ("--ros-args", "-p", "mode:=admittance"),
        "error: parameter 'mode' must be one of spring, estimate",
    ),
    "a simulated stage with negative friction": (
        "sim_plant",
        ("--ros-args", "-p", "plant_load_coulomb_friction:=-2.0"),
        "error: parameter 'plant_load_coulomb_friction' must be >= 0",
    ),
    "parameters without --ros-args": (
        "stage",
        ("-p", "duration_s:=1.0"),
        "error: unexpected argument '-p': parameters go after --ros-args",
    ),
}


@pytest.mark.parametrize("mistake", list(MISTAKES))
def test_a_users_mistake_is_one_line_naming_it(run, tmp_path, mistake):
    """Nothing starts on a bad parameter: one line says what is wrong, exit status 1."""
    executable, args, expected = MISTAKES[mistake]
    typo_file = tmp_path / "typo.yaml"
    typo_file.write_text(TYPO_FILE)
    process = run(executable, *(a.format(typo_file=typo_file) for a in args))
    code, output = process.popen.wait(timeout=30), process.popen.stdout.read()
    assert code == 1, output
    assert len(output.strip().splitlines()) == 1 and expected in output, output


def test_the_shared_parameter_file_suits_every_node(run, graph, workspace):
    """config/rfsea.yaml (axis blocks for every node) is no unknown parameter to any of them.

    Each node is up once it answers for its parameters (an unknown one would have ended it
    with one line), with the file's values; then it stops cleanly.
    """
    config = workspace / "install" / "rfsea_ros" / "share" / "rfsea_ros" / "config" / "rfsea.yaml"
    for executable in (
        "sim_plant",
        "torque_profile",
        "force_estimator",
        "stage",
        "zero_force_controller",
    ):
        process = run(executable, "--ros-args", "--params-file", str(config))
        asked = ["use_sim_time"] + (["x.load_mass"] if executable == "force_estimator" else [])
        try:
            values = parameter_values(graph, executable, asked, timeout=90)
        except AssertionError:
            raise AssertionError(f"{executable} did not come up:\n{stopped_cleanly(process)}")
        assert values[0] is False and values[1:] in ([], [27.0]), values
        stopped_cleanly(process)


def _declared(node) -> set[str]:
    names = set(node._parameters) - {"use_sim_time", "start_type_description_service"}
    return {re.sub(r"^[xy]\.", "<axis>.", name) for name in names}


def test_help_lists_every_declared_parameter_within_100_columns(graph):
    """Each executable's --help names exactly the parameters its node declares."""
    from rfsea_ros.nodes import (
        actuator_driver,
        bag_player,
        force_estimator,
        sim_plant,
        stage,
        torque_profile,
        zero_force_controller,
    )

    nodes = {
        sim_plant: lambda: sim_plant.SimPlant(start=False),
        actuator_driver: lambda: actuator_driver.ActuatorDriver(axis="x"),
        force_estimator: lambda: force_estimator.ForceEstimator(),
        torque_profile: lambda: torque_profile.TorqueProfile(),
        stage: lambda: stage.StageSettings(),
        zero_force_controller: lambda: zero_force_controller.ZeroForceControllerNode(),
    }
    for module, make in nodes.items():
        executable = module.__name__.rsplit(".", 1)[1]
        node = make()
        try:
            declared = _declared(node)
        finally:
            node.destroy_node()
        result = subprocess.run(
            [sys.executable, "-m", module.__name__, "--help"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert result.returncode == 0, result.stderr
        lines = result.stdout.splitlines()
        assert max(len(line) for line in lines) <= 100, executable
        listed = lines[lines.index("parameters:") + 1 :]
        names = {line.split()[0] for line in listed if line.startswith("  ") and line[2] != " "}
        assert names == declared, executable
        assert "``" not in result.stdout and ":class:" not in result.stdout, executable
    # bag_player needs a bag to start; its help lists its table all the same
    result = subprocess.run(
        [sys.executable, "-m", bag_player.__name__, "--help"], capture_output=True, text=True
    )
    assert {s.name for s in bag_player.SETTINGS} <= set(result.stdout.split())


# -- the README's forms, parameter files as ROS merges them ----------------------------------

README_TEXT = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")


def readme_arguments(executable: str) -> list[str]:
    """The arguments of the README's ``ros2 run rfsea_ros EXECUTABLE ... axes:=`` line.

    As bash hands them over: ``-p axes:="[x, y]"`` is ``axes:=[x, y]``.
    """
    [line] = [
        line
        for line in README_TEXT.splitlines()
        if line.startswith(f"ros2 run rfsea_ros {executable} ") and "axes:=" in line
    ]
    return shlex.split(line)[4:]


def parameter_values(graph, node_name: str, names: list[str], timeout: float = 60.0) -> list:
    """The values of a running node's parameters, asked through its get_parameters service."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    probe = graph.add(rclpy.create_node(f"parameters_of_{node_name}_{len(graph.nodes)}"))
    client = probe.create_client(GetParameters, f"/{node_name}/get_parameters")
    response = call_service(probe, client, GetParameters.Request(names=names), timeout)
    return [parameter_value_to_python(value) for value in response.values]


def test_the_readme_zero_force_command_runs_as_written(run, graph):
    arguments = readme_arguments("zero_force_controller")
    assert "axes:=[x, y]" in arguments  # YAML 1.1: [x, true], which rcl alone refuses
    process = run("zero_force_controller", *arguments)
    assert parameter_values(graph, "zero_force_controller", ["axes", "mode"]) == [
        ["x", "y"],
        "spring",
    ]
    stopped_cleanly(process)


@pytest.mark.parametrize("axes", ["[x,y]", "[x, y]", "[y]"])
def test_stage_takes_a_list_of_axes_with_a_bare_y(run, axes):
    stage = run("stage", "--ros-args", "-p", f"axes:={axes}", "-p", "duration_s:=1.0")
    out, _ = stage.popen.communicate(timeout=120)
    assert stage.popen.returncode == 0, out
    rows = re.findall(r"^([xy]) +\d+ of \d+", out, re.MULTILINE)  # the summary: one per axis
    assert rows == [a.strip() for a in axes.strip("[]").split(",")], out


NODE_SECTION = """\
force_estimator:
  ros__parameters:
    x:
      load_mass: 30.0
"""
WILDCARD_SECTION = """\
/**:
  ros__parameters:
    x:
      load_mass: 27.0
      load_damping: 150.0
"""


@pytest.mark.parametrize("node_first", [True, False], ids=["node first", "wildcard first"])
def test_a_nodes_own_section_overrides_the_wildcard_whatever_the_order(
    run, graph, tmp_path, node_first
):
    path = tmp_path / "params.yaml"
    sections = (NODE_SECTION, WILDCARD_SECTION) if node_first else (WILDCARD_SECTION, NODE_SECTION)
    path.write_text("".join(sections))
    process = run("force_estimator", "--ros-args", "--params-file", str(path))
    names = ["x.load_mass", "x.load_damping", "y.load_mass"]
    table_1 = rfsea_core.ActuatorParams().load_mass
    assert parameter_values(graph, "force_estimator", names) == [30.0, 150.0, table_1]
    stopped_cleanly(process)
    assert path.read_text() == "".join(sections)  # the user's file as it was


def test_a_parameter_file_may_list_axes_with_a_bare_y(run, graph, tmp_path):
    path = tmp_path / "params.yaml"
    path.write_text("/**:\n  ros__parameters:\n    axes: [x, y]  # both\n")
    process = run("zero_force_controller", "--ros-args", "--params-file", str(path))
    assert parameter_values(graph, "zero_force_controller", ["axes"]) == [["x", "y"]]
    stopped_cleanly(process)
