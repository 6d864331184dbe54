#!/usr/bin/env python3
"""What the scripts that run a graph of the package's executables share (a module, not a script).

The executables are the venv's (next to the interpreter); the graph runs on
the user's ROS domain if one is set, else on one at random, with discovery
kept on localhost so that other graphs on the machine do not interfere.
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
from pathlib import Path

#: Where the venv's executables are.
BIN = Path(sys.executable).parent


def environment() -> dict[str, str]:
    """Our environment on a localhost-only ROS domain (the user's, or one at random)."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = os.environ.get("ROS_DOMAIN_ID") or str(
        random.SystemRandom().randint(0, 101)
    )
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


def start_node(executable: str, *ros_arguments: str, env: dict[str, str]) -> subprocess.Popen[str]:
    """One of the package's executables with ``--ros-args`` (logging at warn), output captured."""
    return subprocess.Popen(
        [str(BIN / executable), "--ros-args", *ros_arguments, "--log-level", "warn"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
