"""ROS test fixtures: an isolated DDS domain, rclpy in the test process, a background executor.

Every test here runs real rclpy nodes over real Fast DDS.  Each test process
has a ROS_DOMAIN_ID of its own (:func:`process_domain_id`) and keeps discovery on
localhost, so parallel runs and other machines' graphs do not interfere.
"""

from __future__ import annotations

import hashlib
import os
import threading
import time
from typing import Any, Callable

import pytest

#: The domains ROS 2 recommends for applications (0-101 on every platform).
DOMAINS = 102


def process_domain_id(environ: dict[str, str] | None = None, pid: int | None = None) -> int:
    """The ROS_DOMAIN_ID of this test process: distinct for every process of one run.

    Under pytest-xdist the workers of one run share PYTEST_XDIST_TESTRUNUID and
    are numbered (gw0, gw1, ...): the run's offset plus the worker's number,
    so no two workers of a run meet (up to 102 of them).  A lone process takes
    its pid's: two runs side by side meet only if their pids agree modulo 102,
    where a random draw met one run in 102 whatever the pids.
    """
    environ = os.environ if environ is None else environ
    worker = environ.get("PYTEST_XDIST_WORKER", "")
    run = environ.get("PYTEST_XDIST_TESTRUNUID", "")
    if worker.startswith("gw") and worker[2:].isdigit() and run:
        offset = int(hashlib.sha256(run.encode()).hexdigest(), 16) % DOMAINS
        return (offset + int(worker[2:])) % DOMAINS
    return (os.getpid() if pid is None else pid) % DOMAINS


os.environ["ROS_DOMAIN_ID"] = str(process_domain_id())
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import rclpy  # noqa: E402  (after the environment is set)
from rclpy.executors import SingleThreadedExecutor  # noqa: E402


@pytest.fixture(scope="session")
def ros_context():
    rclpy.init()
    yield
    rclpy.try_shutdown()


class Graph:
    """Nodes spun by one executor in a background thread; helpers to wait on conditions."""

    def __init__(self) -> None:
        self.executor = SingleThreadedExecutor()
        self.nodes: list[Any] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.01)

    def add(self, node: Any) -> Any:
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def remove(self, node: Any) -> None:
        self.executor.remove_node(node)
        self.nodes.remove(node)
        node.destroy_node()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        for node in list(self.nodes):
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()


def wait_for(condition: Callable[[], Any], timeout: float = 10.0, what: str = "condition") -> Any:
    """Poll until ``condition()`` is truthy; fail the test with ``what`` on timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def call_service(node: Any, client: Any, request: Any, timeout: float = 30.0) -> Any:
    wait_for(lambda: client.service_is_ready(), timeout, f"service {client.srv_name}")
    future = client.call_async(request)
    wait_for(future.done, timeout, f"response of {client.srv_name}")
    return future.result()


@pytest.fixture()
def graph(ros_context):
    g = Graph()
    yield g
    g.close()
