"""Across processes on udp_multicast, on the interface-local group ff01::7079:1.

The drive in this process, the driver's backend in another
(``python -m rfsea_ros.canopen.check --enable``), killed with SIGKILL: the drive's heartbeat
consumer disables it by itself.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading

import pytest

from rfsea_ros.canopen.cia402 import State
from test.canopen.conftest import CountingPlant, wait_for

GROUP = "ff01::7079:1"  # interface-local: the kernel never sends it beyond this machine


@pytest.fixture()
def udp_port() -> int:
    return 43200 + os.getpid() % 700


@pytest.fixture()
def udp_drive(udp_port):
    import canopen

    from rfsea_ros.canopen.drive_sim import SimulatedDrive

    network = canopen.Network()
    network.connect(interface="udp_multicast", channel=GROUP, port=udp_port, fd=False)
    drive = SimulatedDrive(network, 1, CountingPlant())
    yield drive
    drive.stop()
    network.disconnect()


def test_a_killed_driver_leaves_the_drive_disabled(udp_drive, udp_port):
    master = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rfsea_ros.canopen.check",
            "--interface",
            "udp_multicast",
            "--channel",
            GROUP,
            "--udp-port",
            str(udp_port),
            "--enable",
            "--seconds",
            "60",
            "--tpdo-timeout",
            "0.5",  # a machine busy with other work has gaps
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(
        target=lambda: [lines.put(line) for line in master.stdout], daemon=True
    ).start()
    seen: list[str] = []

    def enabled() -> bool:
        while not lines.empty():
            seen.append(lines.get())
        return any("OPERATION ENABLED at zero torque" in line for line in seen)

    try:
        wait_for(enabled, timeout=20.0, what="the other process to enable the drive")
        assert udp_drive.state is State.OPERATION_ENABLED
        received = udp_drive.rpdos_received
        wait_for(
            lambda: udp_drive.rpdos_received > received + 100, what="RPDOs from the other process"
        )
        assert udp_drive.applied_torque_nm == 0.0  # enabled at zero torque
        os.kill(master.pid, signal.SIGKILL)
        wait_for(lambda: udp_drive.state is State.FAULT, timeout=3.0, what="the drive's own fault")
        assert udp_drive.emcy_sent == [0x8130]  # heartbeat error, and nothing else
        assert udp_drive.transitions[-2:] == [State.OPERATION_ENABLED, State.FAULT]
        assert udp_drive.applied_torque_nm == 0.0
    finally:
        master.kill()
        master.wait(timeout=10)
