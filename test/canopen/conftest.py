"""CANopen fixtures: a python-can virtual bus per test, a simulated drive on it, a backend."""

from __future__ import annotations

import itertools
import os
import time
from typing import Any, Callable

import pytest

_channels = itertools.count()


class CountingPlant:
    """A plant whose encoders move by a known step per SYNC and that records the torques."""

    def __init__(self, motor_step: int = 3, spring_step: int = -1, start: tuple[int, int] = (0, 0)):
        self.motor, self.spring = start
        self.motor_step, self.spring_step = motor_step, spring_step
        self.torques: list[float] = []

    def step(self, torque_nm: float) -> tuple[int, int]:
        self.torques.append(torque_nm)
        self.motor += self.motor_step
        self.spring += self.spring_step
        return self.motor, self.spring


def wait_for(condition: Callable[[], Any], timeout: float = 5.0, what: str = "condition") -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.002)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@pytest.fixture()
def channel() -> str:
    return f"rfsea-test-{os.getpid()}-{next(_channels)}"


@pytest.fixture()
def drive_network(channel):
    import canopen

    network = canopen.Network()
    network.connect(interface="virtual", channel=channel)
    yield network
    network.disconnect()


@pytest.fixture()
def make_drive(drive_network):
    from rfsea_ros.canopen.drive_sim import SimulatedDrive

    drives = []

    def make(plant=None, node_id: int = 1, **kwargs):
        drive = SimulatedDrive(drive_network, node_id, plant or CountingPlant(), **kwargs)
        drives.append(drive)
        return drive

    yield make
    for drive in drives:
        drive.stop()


@pytest.fixture()
def make_backend(channel):
    from rfsea_ros.canopen.backend import CanopenBackend

    backends = []

    def make(**overrides):
        values = {"axis": "x", "canopen.interface": "virtual", "canopen.channel": channel}
        values["canopen.tpdo_timeout_s"] = 0.3  # a machine busy with other work has gaps
        values.update(overrides)
        backend = CanopenBackend(values)
        backends.append(backend)
        return backend

    yield make
    for backend in backends:
        backend.close()


@pytest.fixture(scope="package")
def ros_context():
    """Rclpy for this folder's driver tests, in test/ros's isolated domain.

    Package-scoped, and only if rclpy is not up already: test/ros's session fixture
    initialises it again after this folder.
    """
    import rclpy

    from test.ros import conftest as ros  # sets ROS_DOMAIN_ID and localhost discovery

    started = not rclpy.ok()
    if started:
        rclpy.init()
    yield ros
    if started:
        rclpy.try_shutdown()


@pytest.fixture()
def graph(ros_context):
    g = ros_context.Graph()
    yield g
    g.close()
