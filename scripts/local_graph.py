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
import threading
import time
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


class OutputWatcher:
    """Reads a started node's output on a thread and keeps each line with its receive time.

    (A pipe nobody reads fills up and blocks the node; the times tell when the
    node said something, e.g. that a fault was injected.)
    """

    def __init__(self, process: subprocess.Popen[str]) -> None:
        self.process = process
        self.lines: list[tuple[float, str]] = []
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            with self._lock:
                self.lines.append((time.monotonic(), line.rstrip()))

    def first(self, text: str) -> float | None:
        """The receive time (time.monotonic) of the first line containing ``text``, or None."""
        with self._lock:
            return next((t for t, line in self.lines if text in line), None)

    def text(self) -> str:
        """Everything the node printed so far."""
        with self._lock:
            return "\n".join(line for _, line in self.lines)

    def join(self, timeout: float) -> None:
        """Wait (up to ``timeout`` s) until the node's output has ended."""
        self._thread.join(timeout)
