"""Every command and snippet of the README runs as written, on a fresh clone of the repository.

The blocks run in the README's order, as a newcomer would type them: ```bash blocks as
scripts (``bash -e``) from the clone, ```python blocks with the venv's interpreter.  A
comment ``<!-- readme-test: ... -->`` right before a block says what is special about it:

- ``runs make demo; not make test, ...``: ``make test`` is what runs this test;
- ``together``: the lines are separate terminals: started at once, left running, stopped with
  Ctrl-C; each must exit cleanly;
- ``skip, <reason>``: the command needs what no registry here offers (``ros2 launch``,
  ``ros2 service call``); the test checks what it can instead: the installed launch file
  declares every argument used, a ``ros2 run`` executable is installed and prints its help,
  a called service's type imports and an installed node creates that service.

The clone is the committed HEAD (``git clone``), with the venv linked in; ``HOME`` is a
scratch directory; ``ros2 run`` is a stand-in that resolves executables as ros2run does
(ament index -> ``<prefix>/lib/<package>/<executable>``) and refuses every other verb.
"""

from __future__ import annotations

import ast
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import NamedTuple

import pytest

from test.ros.conftest import process_domain_id

REPO = Path(__file__).resolve().parents[1]
DIRECTIVE = re.compile(r"<!-- readme-test: (.*?) -->")
KNOWN = ("runs make demo", "together", "skip,")

ROS2_STAND_IN = '''#!/usr/bin/env python3
"""`ros2 run PKG EXE ARGS`, resolved as ros2run does; no other verb."""
import os, sys
args = sys.argv[1:]
if len(args) < 3 or args[0] != "run":
    sys.exit(f"ros2 {' '.join(args[:1])}: not available here (only ros2 run)")
package, executable = args[1], args[2]
for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
    index = os.path.join(prefix, "share", "ament_index", "resource_index", "packages")
    if os.path.isfile(os.path.join(index, package)):
        path = os.path.join(prefix, "lib", package, executable)
        if os.access(path, os.X_OK):
            os.execv(path, [path, *args[3:]])
        sys.exit(f"no executable {executable} in package {package}")
sys.exit(f"package {package} not found")
'''


class Block(NamedTuple):
    line: int
    language: str
    code: str
    directive: str


def readme_blocks() -> list[Block]:
    """Every fenced code block of the README, with the directive comment right before it."""
    lines = README.read_text(encoding="utf-8").splitlines()
    blocks, k = [], 0
    while k < len(lines):
        fence = re.match(r"^```(\w*)\s*$", lines[k])
        if not fence:
            k += 1
            continue
        end = next(j for j in range(k + 1, len(lines)) if lines[j].startswith("```"))
        before = lines[k - 1] if k else ""
        directive = DIRECTIVE.search(before)
        blocks.append(
            Block(
                k + 1,
                fence.group(1),
                "\n".join(lines[k + 1 : end]) + "\n",
                directive.group(1) if directive else "",
            )
        )
        k = end + 1
    return blocks


README = REPO / "README.md"
BLOCKS = readme_blocks()


@pytest.fixture(scope="module")
def clone(tmp_path_factory):
    """A fresh clone of the repository, the venv linked in, a scratch HOME, the ros2 stand-in."""
    base = tmp_path_factory.mktemp("readme")
    repo = base / "rfsea_ros"
    subprocess.run(["git", "clone", "-q", str(REPO), str(repo)], check=True, timeout=120)
    (repo / ".venv").symlink_to(Path(sys.prefix), target_is_directory=True)
    home, tools = base / "home", base / "bin"
    home.mkdir()
    tools.mkdir()
    (tools / "ros2").write_text(ROS2_STAND_IN)
    (tools / "ros2").chmod(0o755)
    env = {
        key: value
        for key, value in os.environ.items()
        if not key.startswith(("VIRTUAL_ENV", "AMENT_"))
    }
    env.update(
        HOME=str(home),
        PATH=f"{tools}{os.pathsep}{env.get('PATH', '')}",
        ROS_DOMAIN_ID=str(process_domain_id()),  # this process's: no other run of the suite's
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        PYTHONUNBUFFERED="1",
    )
    return repo, env


def test_every_block_is_python_or_bash_and_every_directive_is_known():
    assert len(BLOCKS) >= 8
    for block in BLOCKS:
        assert block.language in ("bash", "python"), f"README line {block.line}: {block.language!r}"
        assert not block.directive or block.directive.startswith(KNOWN), block.directive
        if block.directive.startswith("skip,"):
            assert len(block.directive) > 20, "a skip says why"


def run_bash(script: str, repo: Path, env: dict[str, str], timeout: float = 600) -> str:
    result = subprocess.run(
        ["bash", "-e", "-o", "pipefail", "-c", script],
        cwd=repo,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    assert "Traceback" not in output, output
    return output


def expected_node(line: str) -> str:
    """The node a ``ros2 run rfsea_ros EXECUTABLE ...`` line starts (a driver: per axis)."""
    executable = line.split()[3]
    axis = re.search(r"-p axis:=(\w)", line)
    return (
        f"{executable}_{axis.group(1)}" if executable == "actuator_driver" and axis else executable
    )


def run_together(block: Block, repo: Path, env: dict[str, str], timeout: float = 120.0) -> None:
    """The block's lines as separate terminals in the workspace: all up, then Ctrl-C each.

    Up means: every line's node is in the graph and the graph does its work (the combined
    estimate arrives), each process still running then; no fixed wait.
    """
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor

    from rfsea_ros.ros.transport import sensor_qos

    workspace = Path(env["HOME"]) / "rfsea_ws"
    lines = [line for line in block.code.splitlines() if line.strip() and not line.startswith("#")]
    expected = {expected_node(line) for line in lines}
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    watcher = rclpy.create_node("readme_together_watch", context=context)
    estimates: list[object] = []
    watcher.create_subscription(
        WrenchStamped, "/stage/external_force", estimates.append, sensor_qos()
    )
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(watcher)
    processes = [
        subprocess.Popen(
            ["bash", "-c", f"cd {workspace} && source install/setup.bash && exec {line}"],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for line in lines
    ]
    try:
        deadline = time.monotonic() + timeout
        while not (expected <= set(watcher.get_node_names()) and len(estimates) >= 50):
            for line, process in zip(lines, processes):
                assert process.poll() is None, f"{line!r} ended early:\n{process.communicate()[0]}"
            assert time.monotonic() < deadline, (
                f"after {timeout} s: nodes {sorted(set(watcher.get_node_names()))}, expected "
                f"{sorted(expected)}; {len(estimates)} combined estimates"
            )
            executor.spin_once(timeout_sec=0.05)
        for line, process in zip(lines, processes):
            assert process.poll() is None, f"{line!r} ended early:\n{process.communicate()[0]}"
        for process in processes:
            process.send_signal(signal.SIGINT)
        for line, process in zip(lines, processes):
            out, _ = process.communicate(timeout=30)
            assert process.returncode == 0, f"{line!r}:\n{out}"
            assert "Traceback" not in out, f"{line!r}:\n{out}"
    finally:
        for process in processes:
            if process.poll() is None:
                process.kill()
        executor.shutdown()
        watcher.destroy_node()
        rclpy.try_shutdown(context=context)


def check_skipped_commands(block: Block, env: dict[str, str]) -> None:
    """What the commands of a block that cannot run here can be checked for."""
    lines = block.code.splitlines()
    workspace = Path(env["HOME"]) / "rfsea_ws"
    checked = 0
    if any(line.startswith("ros2 launch") for line in lines):
        check_launch_command(block, env)
        checked += 1
    for line in lines:
        if line.startswith("ros2 run "):
            _, _, package, executable, *_ = line.split()
            path = workspace / "install" / package / "lib" / package / executable
            assert path.is_file(), f"{path} was not installed"
            result = subprocess.run(
                [str(path), "--help"], env=env, capture_output=True, text=True, timeout=60
            )
            assert result.returncode == 0, result.stdout + result.stderr
            checked += 1
        elif line.startswith("ros2 service call "):
            _, _, _, service, type_name, *_ = line.split()
            package, _, name = type_name.split("/")
            module = __import__(f"{package}.srv", fromlist=[name])
            assert hasattr(module, name), type_name
            sources = (workspace / "install").rglob("rfsea_ros/nodes/*.py")
            # a per-axis service is named with the axis as a placeholder in the node's source
            names = {f'"{service}"', 'f"' + service.replace("/x/", "/{self.axis}/") + '"'}
            assert any(name in source.read_text() for source in sources for name in names), service
            checked += 1
    assert checked, f"README line {block.line}: nothing in a skipped block could be checked"


def check_launch_command(block: Block, env: dict[str, str]) -> None:
    """What a launch command here can be checked for: the installed file and its arguments."""
    workspace = Path(env["HOME"]) / "rfsea_ws"
    [command] = [line for line in block.code.splitlines() if line.startswith("ros2 launch")]
    _, _, package, name, *arguments = command.split()
    installed = workspace / "install" / package / "share" / package / "launch" / name
    assert installed.is_file(), f"{installed} was not installed"
    declared = {
        node.args[0].value
        for node in ast.walk(ast.parse(installed.read_text()))
        if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "DeclareLaunchArgument"
    }
    for argument in arguments:
        assert argument.split(":=")[0] in declared, argument
    text = README.read_text(encoding="utf-8")
    for mentioned in re.findall(r"`(\w+):=", text):
        if mentioned in ("activate", "rate_hz", "observer", "profile", "drive", "params_file"):
            assert mentioned in declared, mentioned


@pytest.mark.parametrize("block", BLOCKS, ids=[f"line{b.line}" for b in BLOCKS])
def test_readme_block_runs_as_written(block, clone):
    repo, env = clone
    if block.language == "python":
        result = subprocess.run(
            [sys.executable, "-c", block.code],
            cwd=repo,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert result.returncode == 0, result.stdout + result.stderr
        return
    if block.directive.startswith("skip,"):
        check_skipped_commands(block, env)
        return
    if block.directive.startswith("together"):
        run_together(block, repo, env)
        return
    script = block.code
    if block.directive.startswith("runs make demo"):
        script = "\n".join(line for line in script.splitlines() if not line.startswith("make test"))
        # the venv is installed already: make must not reinstall it from this clone
        (repo / ".venv" / ".rfsea-installed").touch()
    run_bash(script, repo, env)
