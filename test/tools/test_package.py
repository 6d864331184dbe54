"""Packaging: package.xml valid for catkin_pkg, colcon build.

Executables are found as ros2 run finds them.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from test.workspace import PACKAGE, REPO, ros2run_resolve, sourced_environment


def console_scripts() -> list[str]:
    """Executables declared in setup.py (read independently of setuptools)."""
    import ast

    tree = ast.parse((REPO / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == "console_scripts":
                    return [ast.literal_eval(item).split("=")[0].strip() for item in value.elts]
    raise AssertionError("no console_scripts in setup.py")


def test_package_xml_is_valid_for_catkin_pkg():
    from catkin_pkg.package import parse_package

    package = parse_package(str(REPO / "package.xml"))
    package.validate()
    assert package.name == PACKAGE
    assert package.package_format == 3
    assert package.get_build_type() == "ament_python"


def test_colcon_installs_the_ament_index_marker_and_share_files(workspace):
    prefix = workspace / "install" / PACKAGE
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    assert (prefix / "share" / PACKAGE / "package.xml").is_file()
    assert (prefix / "share" / PACKAGE / "config" / "rfsea.yaml").is_file()
    assert (prefix / "share" / PACKAGE / "launch" / "stage.launch.py").is_file()
    for layout in ("rfsea_foxglove.json", "rfsea_plotjuggler.xml"):
        assert (prefix / "share" / PACKAGE / "layouts" / layout).is_file()


@pytest.mark.parametrize("executable", console_scripts())
def test_every_executable_is_found_the_way_ros2_run_finds_it_and_starts(workspace, executable):
    env = sourced_environment(workspace)
    path = ros2run_resolve(env, PACKAGE, executable)
    result = subprocess.run(
        [str(path), "--help"], env=env, capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0, result.stderr
    assert "usage" in result.stdout.lower()
    # it ran the installed copy, not the source tree
    probe = subprocess.run(
        [sys.executable, "-c", "import rfsea_core, rfsea_ros; print(rfsea_core.__file__)"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        cwd=workspace,
    )
    assert str(workspace / "install") in probe.stdout, probe.stdout + probe.stderr
