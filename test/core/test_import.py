"""rfsea_core is pure Python: importing it pulls in neither ROS nor plotting."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import rfsea_core

#: The directory holding the rfsea_core under test, for the child interpreter.
PACKAGE_ROOT = Path(rfsea_core.__file__).resolve().parents[1]

PROBE = """
import json, sys
import rfsea_core
params = rfsea_core.load_params(None)
rfsea_core.make_observer("kalman", params).update(0.0, 0.0, 0.0)
print(json.dumps(sorted(sys.modules)))
"""


def loaded_modules(cwd: Path) -> list[str]:
    env = {**os.environ, "PYTHONPATH": str(PACKAGE_ROOT)}
    result = subprocess.run(
        [sys.executable, "-c", PROBE],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        check=True,
        timeout=60,
    )
    return json.loads(result.stdout.splitlines()[-1])


def test_import_loads_no_ros_and_no_plotting(tmp_path):
    modules = loaded_modules(tmp_path)
    assert "rfsea_core" in modules
    # yaml: params.py imports it lazily, "only file-reading users pay for it"
    for forbidden in ("rclpy", "matplotlib", "rfsea_ros", "yaml"):
        assert not [m for m in modules if m == forbidden or m.startswith(forbidden + ".")], (
            forbidden
        )


def test_public_api_is_exported():
    for name in rfsea_core.__all__:
        assert hasattr(rfsea_core, name), name
    for name in ("load_params", "make_observer", "OBSERVER_KINDS", "RfseaError", "simulate"):
        assert name in rfsea_core.__all__


def test_py_typed_marker_is_shipped():
    assert (Path(rfsea_core.__file__).parent / "py.typed").is_file()
