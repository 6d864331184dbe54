"""guard_lifecycle_services: an invalid lifecycle transition is answered, never kills the node.

rclpy's LifecycleNode lets rcl's error about a transition requested by id that
is not valid in the current state out of the service callback; the executor
and the process die with it.  These tests ask the driver, over real DDS, for
invalid transitions by id and by label, then valid ones, and check it still
answers; one test runs the driver as its own process, as on a robot.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.lifecycle import LifecycleNode
from rclpy.node import Node

from rfsea_ros.nodes.actuator_driver import ActuatorDriver
from rfsea_ros.ros.lifecycle import guard_lifecycle_services
from test.ros.conftest import call_service
from test.ros.probes import Probe


def lifecycle_clients(probe: Node, node_name: str):
    change = probe.create_client(ChangeState, f"/{node_name}/change_state")
    get_state = probe.create_client(GetState, f"/{node_name}/get_state")

    def request(*, transition_id: int = 0, label: str = "") -> bool:
        wanted = Transition(id=transition_id, label=label)
        return call_service(probe, change, ChangeState.Request(transition=wanted)).success

    def state() -> int:
        return call_service(probe, get_state, GetState.Request()).current_state.id

    return request, state


def test_invalid_transitions_by_id_and_label_are_refused_and_valid_ones_work(graph):
    graph.add(ActuatorDriver(axis="x", node_name="guarded_driver_x"))
    probe = graph.add(Probe())
    request, state = lifecycle_clients(probe, "guarded_driver_x")
    assert state() == State.PRIMARY_STATE_UNCONFIGURED
    # activate by id from unconfigured: what killed the driver
    assert request(transition_id=Transition.TRANSITION_ACTIVATE) is False
    assert request(transition_id=99) is False  # no such transition at all
    assert request(label="activate") is False
    assert request(label="no_such_transition") is False
    assert state() == State.PRIMARY_STATE_UNCONFIGURED
    assert request(label="configure") is True
    assert state() == State.PRIMARY_STATE_INACTIVE
    assert request(transition_id=Transition.TRANSITION_CONFIGURE) is False  # configured already
    assert request(transition_id=Transition.TRANSITION_ACTIVATE) is True
    assert state() == State.PRIMARY_STATE_ACTIVE
    assert request(label="cleanup") is False  # active: deactivate first
    assert request(label="deactivate") is True
    assert request(transition_id=Transition.TRANSITION_CLEANUP) is True
    assert state() == State.PRIMARY_STATE_UNCONFIGURED


def test_a_plain_lifecycle_node_is_guarded_too_and_a_node_without_services_is_refused(graph):
    node = graph.add(LifecycleNode("guarded_lifecycle_node"))
    guard_lifecycle_services(node)
    probe = graph.add(Probe())
    request, state = lifecycle_clients(probe, "guarded_lifecycle_node")
    assert request(transition_id=Transition.TRANSITION_DEACTIVATE) is False
    assert request(transition_id=Transition.TRANSITION_CONFIGURE) is True
    assert state() == State.PRIMARY_STATE_INACTIVE
    plain = graph.add(Node("not_a_lifecycle_node"))
    with pytest.raises(LookupError, match="has no change_state service"):
        guard_lifecycle_services(plain)


def test_the_driver_process_survives_an_activate_by_id_while_unconfigured(graph):
    probe = graph.add(Probe())
    request, state = lifecycle_clients(probe, "guard_process_driver")
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rfsea_ros.nodes.actuator_driver",
            "--ros-args",
            "-p",
            "axis:=x",
            "-r",
            "__node:=guard_process_driver",
        ],
        env=dict(os.environ),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        assert state() == State.PRIMARY_STATE_UNCONFIGURED
        assert request(transition_id=Transition.TRANSITION_ACTIVATE) is False
        assert request(label="activate") is False
        assert state() == State.PRIMARY_STATE_UNCONFIGURED  # still there, still answering
        assert process.poll() is None
        assert request(label="configure") is True
        assert state() == State.PRIMARY_STATE_INACTIVE
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
        try:
            out, _ = process.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            process.kill()
            out, _ = process.communicate()
    assert "Traceback" not in out, out
    refusals = [line for line in out.splitlines() if "refused in state unconfigured" in line]
    assert len(refusals) == 2, out  # one warning per refused request
    assert "id 3" in refusals[0] and "'activate'" in refusals[1], refusals
    assert "configure (1)" in refusals[0], refusals
