"""The bag tools, the contract and the message conversions load no rclpy (and no plotting)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import rfsea_ros

ROOT = Path(rfsea_ros.__file__).resolve().parents[1]

PROBE = """
import json, sys
import rfsea_ros.bag, rfsea_ros.contract, rfsea_ros.messages
from rfsea_ros.bag import BagOutput, read_stage_bag, replay, write_simulation_bag
print(json.dumps(sorted(sys.modules)))
"""


def test_bag_tools_load_no_rclpy(tmp_path):
    result = subprocess.run(
        [sys.executable, "-c", PROBE],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={"PYTHONPATH": str(ROOT)},
        check=True,
        timeout=120,
    )
    modules = json.loads(result.stdout.splitlines()[-1])
    assert "rfsea_ros.bag.replayer" in modules
    for forbidden in ("rclpy", "matplotlib", "rfsea_ros.ros", "rfsea_ros.nodes"):
        assert not [m for m in modules if m == forbidden or m.startswith(forbidden + ".")], (
            forbidden
        )


def test_the_bag_api_is_exported():
    import rfsea_ros.bag as bag

    for name in bag.__all__:
        assert hasattr(bag, name), name
