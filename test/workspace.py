"""A colcon workspace with this package built in it.

It is shared by the packaging and executable tests.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "rfsea_ros"
IGNORED = shutil.ignore_patterns(
    ".venv", ".git", "out", "build", "install", "log", "__pycache__", "*.egg-info", ".pytest_cache"
)


def build_workspace(ws: Path) -> Path:
    """Copy the repository into ``ws/src`` and ``colcon build`` it.

    Checks that colcon sees an ament_python package.
    """
    shutil.copytree(REPO, ws / "src" / PACKAGE, ignore=IGNORED)
    colcon = Path(sys.executable).with_name("colcon")
    listed = subprocess.run(
        [str(colcon), "list"], cwd=ws, capture_output=True, text=True, timeout=120
    )
    assert listed.returncode == 0, listed.stderr
    assert listed.stdout.split()[:3] == [PACKAGE, f"src/{PACKAGE}", "(ros.ament_python)"], (
        listed.stdout
    )
    built = subprocess.run(
        [str(colcon), "build"], cwd=ws, capture_output=True, text=True, timeout=600
    )
    assert built.returncode == 0, built.stdout + built.stderr
    return ws


def sourced_environment(ws: Path) -> dict[str, str]:
    """The environment after `source install/setup.bash`, as a user's shell would have it."""
    script = f"source {ws / 'install' / 'setup.bash'} && env -0"
    out = subprocess.run(["bash", "-c", script], capture_output=True, timeout=60, check=True).stdout
    return dict(item.split("=", 1) for item in out.decode().split("\0") if "=" in item)


def ros2run_resolve(env: dict[str, str], package: str, executable: str) -> Path:
    """What `ros2 run package executable` executes.

    AMENT_PREFIX_PATH -> ament index -> lib/<pkg>/<exe>.
    """
    for prefix in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        marker = Path(prefix) / "share" / "ament_index" / "resource_index" / "packages" / package
        if marker.is_file():
            candidate = Path(prefix) / "lib" / package / executable
            if candidate.is_file() and os.access(candidate, os.X_OK):
                return candidate
            raise AssertionError(
                f"{package} is indexed in {prefix} but has no executable {executable}"
            )
    raise AssertionError(
        f"package {package} not found on AMENT_PREFIX_PATH={env.get('AMENT_PREFIX_PATH')}"
    )
