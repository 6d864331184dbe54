"""guard_lifecycle_services: an invalid lifecycle transition is answered, never kills the node.

rclpy's LifecycleNode lets rcl's error about a transition requested by id that
is not valid in the current state out of the service callback; the executor
and the process die with it.  These tests ask the driver, over real DDS, for
invalid transitions by id and by label, then valid ones, and check it still
answers; one test runs the driver as its own process, as on a robot.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys

import pytest
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.msg import Parameter as ParamMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import (
    DescribeParameters,
    GetParameters,
    SetParameters,
    SetParametersAtomically,
)
from rclpy.lifecycle import LifecycleNode
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import SetBool, Trigger

from rfsea_ros.nodes.actuator_driver import ActuatorDriver
from rfsea_ros.nodes.force_estimator import ForceEstimator
from rfsea_ros.nodes.sim_plant import SimPlant
from rfsea_ros.nodes.torque_profile import TorqueProfile
from rfsea_ros.nodes.zero_force_controller import ZeroForceControllerNode
from rfsea_ros.ros.lifecycle import guard_lifecycle_services
from rfsea_ros.ros.parameters import ValidatedParameters, current_values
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


# -- every other service of every node answers whatever it is asked ----------------------------


#: Values every parameter is set to in turn: wrong types for most, unusable values for all.
WRONG_VALUES = [
    ParameterValue(type=ParameterType.PARAMETER_NOT_SET),
    ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="not a number"),
    ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=""),
    ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=math.nan),
    ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=-1e300),
    ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=-(2**63)),
    ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=True),
    ParameterValue(type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=["x", "x"]),
    ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[]),
]


NODES = {
    "sim_plant": lambda: SimPlant(start=False),
    "actuator_driver": lambda: ActuatorDriver(axis="x"),
    "force_estimator": lambda: ForceEstimator(parameter_overrides=[Parameter("axes", value=["x"])]),
    "force_estimator_drivers": lambda: ForceEstimator(
        parameter_overrides=[Parameter("source", value="drivers")]
    ),
    "torque_profile": lambda: TorqueProfile(),
    "zero_force_controller": lambda: ZeroForceControllerNode(),
}


@pytest.mark.parametrize("which", list(NODES))
def test_no_parameter_or_service_request_crashes_a_node(graph, which):
    """Wrong types, unusable values, unknown names, read-only parameters: answered, not raised.

    A callback that raises takes the executor (in a node's process, the process) with it;
    here the graph's executor would stop and the last request go unanswered.
    """
    node = graph.add(NODES[which]())
    name = node.get_name()
    probe = graph.add(Probe(f"probe_{which}"))
    set_one = probe.create_client(SetParameters, f"/{name}/set_parameters")
    set_all = probe.create_client(SetParametersAtomically, f"/{name}/set_parameters_atomically")
    get = probe.create_client(GetParameters, f"/{name}/get_parameters")
    describe = probe.create_client(DescribeParameters, f"/{name}/describe_parameters")
    declared = {n: node.get_parameter(n).type_.value for n in node._parameters}
    before = {n: node.get_parameter(n).value for n in declared}
    # one request per wrong value, naming every parameter (each answered on its own), and the
    # same atomically (refused as a whole)
    for value in WRONG_VALUES:
        parameters = [ParamMsg(name=n, value=value) for n in [*declared, "no_such_parameter"]]
        results = call_service(probe, set_one, SetParameters.Request(parameters=parameters))
        assert len(results.results) == len(parameters)
        call_service(probe, set_all, SetParametersAtomically.Request(parameters=parameters))
    unknown = ["no_such_parameter", ""]
    call_service(probe, get, GetParameters.Request(names=unknown))
    call_service(probe, describe, DescribeParameters.Request(names=unknown))
    for service, srv_type, request in SERVICES.get(which, ()):
        client = probe.create_client(srv_type, service)
        call_service(probe, client, request)
    # still answering; a parameter changed only to a value of its type that the node accepts
    values = call_service(probe, get, GetParameters.Request(names=list(declared))).values
    assert [v.type for v in values] == list(declared.values())
    for n in declared:
        value = node.get_parameter(n).value
        if value != before[n]:
            assert type(value) is type(before[n]), (n, value)
            assert not isinstance(value, float) or math.isfinite(value), (n, value)
    if isinstance(node, ValidatedParameters):
        node.build_settings(current_values(node))  # what it holds still builds


#: Services of each node beyond parameters and lifecycle, asked what any client may send.
SERVICES = {
    "force_estimator": [
        ("/stage/tare", Trigger, Trigger.Request()),
        ("/stage/force_tare", Trigger, Trigger.Request()),
        ("/stage/clear_tare", Trigger, Trigger.Request()),
    ],
    "force_estimator_drivers": [
        ("/stage/tare", Trigger, Trigger.Request()),
        ("/stage/force_tare", Trigger, Trigger.Request()),
        ("/stage/clear_tare", Trigger, Trigger.Request()),
    ],
    "zero_force_controller": [
        ("/stage/zero_force/enable", SetBool, SetBool.Request(data=True)),
        ("/stage/zero_force/enable", SetBool, SetBool.Request(data=True)),
        ("/stage/zero_force/enable", SetBool, SetBool.Request(data=False)),
    ],
}
