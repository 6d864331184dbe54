"""zero_force_controller over real DDS: disabled until enabled, bumpless, one command per sample."""

from __future__ import annotations

import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool

import rfsea_core
from rfsea_core.errors import ParameterError
from rfsea_ros.nodes.zero_force_controller import ZeroForceControllerNode
from rfsea_ros.ros.transport import sensor_qos
from test.ros.conftest import call_service, wait_for
from test.ros.probes import Probe

PARAMS = rfsea_core.ActuatorParams()
EPOCH = 1_800_000_000 * 1_000_000_000


def joint_state(stamp: int, angle: float, deformation: float, torque: float) -> JointState:
    msg = JointState(
        name=["x_motor", "x_spring"],
        position=[angle, deformation],
        effort=[torque, PARAMS.spring_stiffness * deformation],
    )
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
    msg.header.frame_id = "stage"
    return msg


def start(graph, **overrides):
    parameters = [Parameter("axes", value=["x"])]
    parameters += [Parameter(k, value=v) for k, v in overrides.items()]
    node = graph.add(ZeroForceControllerNode(parameter_overrides=parameters))
    probe = graph.add(Probe())
    probe.record("/stage/x/torque_command", Float64)
    publisher = probe.create_publisher(JointState, "/stage/x/joint_states", sensor_qos())
    client = probe.create_client(SetBool, "/stage/zero_force/enable")
    wait_for(lambda: publisher.get_subscription_count() >= 1, 10, "controller subscription")
    wait_for(lambda: probe.get_publishers_info_by_topic("/stage/x/torque_command"), 10, "pub")
    return node, probe, publisher, client


def feed(publisher, start_index: int, count: int, deformation: float, torque: float) -> None:
    for k in range(start_index, start_index + count):
        publisher.publish(joint_state(EPOCH + k * 1_000_000, 0.0, deformation, torque))
        time.sleep(0.001)


@pytest.mark.parametrize("mode", rfsea_core.CONTROLLER_MODES)
def test_nothing_is_published_until_enabled_and_after_disabled(graph, mode):
    # "nothing published" is checked on what the node took in, not after a wait: the node counts
    # the joint states it handled and the commands it published (its data loop's counters, which
    # its diagnostics reset: none in this test)
    node, probe, publisher, client = start(graph, mode=mode, diagnostics_period_s=1e6)
    feed(publisher, 0, 300, 0.0, 0.0)
    wait_for(lambda: node._received["x"] >= 250, 30, "the joint states handled while disabled")
    assert node._published["x"] == 0 and probe.count("/stage/x/torque_command") == 0
    response = call_service(probe, client, SetBool.Request(data=True))
    assert response.success and node.enabled
    feed(publisher, 300, 300, 0.0, 0.0)
    wait_for(lambda: probe.count("/stage/x/torque_command") >= 250, 10, "commands once enabled")
    call_service(probe, client, SetBool.Request(data=False))
    handled = node._received["x"]
    feed(publisher, 600, 50, 0.0, 0.0)
    # a sample handled after disabling: whatever was under way before it is done (one thread)
    wait_for(lambda: node._received["x"] > handled, 30, "a joint state after disabling")
    published, handled = node._published["x"], node._received["x"]
    feed(publisher, 650, 200, 0.0, 0.0)
    wait_for(lambda: node._received["x"] >= handled + 150, 30, "joint states after disabling")
    assert node._published["x"] == published  # none of them gave a command
    assert probe.count("/stage/x/torque_command") <= published


def test_enabling_starts_from_the_torque_another_source_applies(graph):
    # another source has applied 0.02 N m with the spring pushed 0.1 mm (14 N); the first
    # command after enabling continues from 0.02 N m, not from the controller's own idea
    node, probe, publisher, client = start(graph)
    feed(publisher, 0, 400, 1e-4, 0.02)
    call_service(probe, client, SetBool.Request(data=True))
    feed(publisher, 400, 200, 1e-4, 0.02)
    wait_for(lambda: probe.count("/stage/x/torque_command") >= 100, 10, "commands")
    first = [m.data for m in probe.get("/stage/x/torque_command")[:5]]
    assert abs(first[0] - 0.02) < 0.002, first
    assert all(abs(v) <= 0.068 for v in first)


def test_an_unstable_design_is_refused_before_anything_starts(ros_context):
    with pytest.raises(ParameterError, match="unstable with a hand of"):
        ZeroForceControllerNode(
            parameter_overrides=[
                Parameter("axes", value=["x"]),
                Parameter("mode", value="estimate"),
                Parameter("mass_compensation", value=0.9),
            ]
        )


def test_stale_joint_states_give_one_zero_command_then_recover(graph):
    # enabled from the start; the spring pushed 0.1 mm: the controller commands torque
    node, probe, publisher, _ = start(graph, start_enabled=True, stale_timeout_s=0.05)
    probe.record("/diagnostics", DiagnosticArray)
    feed(publisher, 0, 300, 1e-4, 0.0)
    wait_for(lambda: probe.count("/stage/x/torque_command") >= 250, 10, "commands while fed")
    assert any(abs(m.data) > 1e-4 for m in probe.get("/stage/x/torque_command"))
    # the joint states stop: one zero command (the commands of the fed samples, in flight or
    # not, all come before it: one publisher, in order), and the diagnostics go ERROR
    wait_for(lambda: probe.get("/stage/x/torque_command")[-1].data == 0.0, 10, "the zero command")
    wait_for(
        lambda: any(
            s.name == "rfsea zero_force x" and s.level == DiagnosticStatus.ERROR
            for m in probe.get("/diagnostics")
            for s in m.status
        ),
        10,
        "diagnostics ERROR while stale",
    )
    stale = probe.count("/stage/x/torque_command")
    # data returns: commands again, starting from the torque the driver reports (zero)
    feed(publisher, 800, 300, 1e-4, 0.0)
    wait_for(lambda: probe.count("/stage/x/torque_command") >= stale + 250, 10, "commands again")
    commands = [m.data for m in probe.get("/stage/x/torque_command")]
    fed, resumed = commands[:stale], commands[stale:]
    assert node._stale_events["x"] == 1
    trailing_zeros = next(k for k, v in enumerate(reversed(fed)) if v != 0.0)
    assert trailing_zeros == 1, fed[-5:]  # exactly one zero while stale, not one per period
    assert resumed[:2] != [0.0, 0.0], resumed[:5]  # nor more of them before the data returned
    assert abs(resumed[0]) < 0.01, resumed[:5]
    assert all(abs(v) <= 0.068 for v in resumed)
