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
from rfsea_ros.ros.diagnostics import ERROR, OK
from rfsea_ros.ros.safety_status import (
    ACTIVE,
    INACTIVE,
    STOPPED,
    safety_qos,
    safety_status,
    safety_topic,
)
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
    # 0.3 s: a feeding thread starved on a busy machine must not look stale (one event only)
    node, probe, publisher, _ = start(graph, start_enabled=True, stale_timeout_s=0.3)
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


# -- refused samples and the drivers' safety state ---------------------------------------------


def feed_stamped(publisher, indices, deformation: float, torque: float) -> None:
    """Joint states stamped EPOCH + index ms, one per index (repeat an index: a frozen stamp)."""
    for k in indices:
        publisher.publish(joint_state(EPOCH + k * 1_000_000, 0.0, deformation, torque))
        time.sleep(0.001)


def diagnostics_say(probe, level: bytes, text: str) -> bool:
    return any(
        s.name == "rfsea zero_force x" and s.level == level and text in s.message
        for m in probe.get("/diagnostics")
        for s in m.status
    )


def commands(probe) -> list[float]:
    return [m.data for m in probe.get("/stage/x/torque_command")]


def test_refused_samples_get_no_command_then_one_zero_after_the_stale_timeout(graph):
    # stamps that stop moving: every sample refused; the last torque must not be re-published
    # (that kept the driver's watchdog fed and the hand pushed with it forever)
    # a stale timeout well above the test process's own pauses (one zero command is expected)
    node, probe, publisher, _ = start(
        graph, start_enabled=True, stale_timeout_s=0.2, diagnostics_period_s=0.1
    )
    probe.record("/diagnostics", DiagnosticArray)
    controller = node.controllers["x"]
    feed_stamped(publisher, range(300), 1e-4, 0.0)  # the driver reports zero torque applied
    wait_for(lambda: node.accepted_stamp_ns("x") == EPOCH + 299 * 1_000_000, 10, "all accepted")
    # frozen at the last accepted stamp, and still coming when the stale timer must fire: it
    # counts the time since the last accepted sample, not since the last message
    refused = "samples refused: stamps not increasing"
    frozen, deadline = 0, time.monotonic() + 10.0
    while not diagnostics_say(probe, DiagnosticStatus.ERROR, refused):
        assert time.monotonic() < deadline, "no ERROR while refused samples kept coming"
        feed_stamped(publisher, [299], 1e-4, 0.01)
        frozen += 1
    wait_for(lambda: controller.status.rejected == frozen, 10, "the frozen samples refused")
    # stamps move again (the driver now reports 0.01 N m): commands resume from it; they are
    # delivered after anything published meanwhile, so what came between is known
    feed_stamped(publisher, range(300, 500), 1e-4, 0.01)
    wait_for(lambda: node.accepted_stamp_ns("x") == EPOCH + 499 * 1_000_000, 10, "resumed")
    wait_for(lambda: 0.01 in commands(probe), 10, "the first command after resuming")
    sent = commands(probe)
    resumed = sent.index(0.01)  # the first command after resuming: from the reported torque
    assert sent[resumed - 1] == 0.0, sent[resumed - 3 : resumed + 2]  # the one zero command
    assert abs(sent[resumed - 2]) > 0.01  # before it, the loop pushing on the 14 N spring force
    # nothing for the refused samples: one command per accepted sample and per zero command
    # (a machine busy enough to pause the samples for stale_timeout_s adds a zero of its own)
    assert resumed <= 300 + node._stale_events["x"], (resumed, frozen)


def test_a_change_of_the_drivers_safety_state_engages_from_the_reported_torque(graph):
    node, probe, publisher, _ = start(graph, start_enabled=True, stale_timeout_s=1.0)
    safety = probe.create_publisher(DiagnosticStatus, safety_topic("x"), safety_qos())
    safety.publish(safety_status("x", ACTIVE, "", OK, {}))
    wait_for(lambda: node.driver_state("x") == (ACTIVE, ""), 10, "the driver's state")
    controller = node.controllers["x"]
    ramp_step = controller.dt / controller.settings.engage_s  # share of the way per sample
    # active: the loop ramps up to its steady command for a 14 N spring force
    feed_stamped(publisher, range(300), 1e-4, 0.0)
    wait_for(lambda: node.accepted_stamp_ns("x") == EPOCH + 299 * 1_000_000, 10, "phase 1")
    safety.publish(safety_status("x", STOPPED, "spring force 120 N > 100 N", ERROR, {}))
    wait_for(lambda: node.driver_state("x")[0] == STOPPED, 10, "stopped")
    # stopped: the driver applies (and reports) zero; the controller listens, commands nothing
    feed_stamped(publisher, range(300, 500), 1e-4, 0.0)
    wait_for(lambda: node.accepted_stamp_ns("x") == EPOCH + 499 * 1_000_000, 10, "phase 2")
    safety.publish(safety_status("x", ACTIVE, "", OK, {}))
    wait_for(lambda: node.driver_state("x")[0] == ACTIVE, 10, "active again")
    feed_stamped(publisher, range(500, 700), 1e-4, 0.0)
    wait_for(lambda: node.accepted_stamp_ns("x") == EPOCH + 699 * 1_000_000, 10, "phase 3")
    wait_for(lambda: sum(v == 0.0 for v in commands(probe)) >= 2, 10, "the re-engaged start")
    wait_for(lambda: len(commands(probe)) >= commands(probe).index(0.0, 1) + 20, 10, "ramp")
    sent = commands(probe)
    engaged = sent.index(0.0, 1)
    assert engaged <= 300, "commands while the driver was stopped"
    steady = sent[engaged - 1]
    assert abs(steady) > 0.01 and abs(sent[engaged - 2] - steady) < 1e-9  # phase 1 had settled
    # phase 3 ramps from the reported 0 to the same steady command, a share k * ramp_step at k
    for k in range(20):
        assert sent[engaged + k] == pytest.approx(k * ramp_step * steady, rel=1e-9, abs=1e-15)


@pytest.mark.parametrize(
    "state, cause, level",
    [
        (STOPPED, "protective stop: test", DiagnosticStatus.WARN),
        (INACTIVE, "protective stop: test", DiagnosticStatus.OK),
        (None, "unreadable safety status", DiagnosticStatus.WARN),  # no state: taken as stopped
    ],
)
def test_nothing_is_published_while_the_driver_is_not_active(graph, state, cause, level):
    # the driver's state is out before the controller starts: transient local delivers it
    source = graph.add(Probe("safety_source"))
    safety = source.create_publisher(DiagnosticStatus, safety_topic("x"), safety_qos())
    if state is None:
        safety.publish(DiagnosticStatus(name="rfsea safety x", message="no state key"))
    else:
        safety.publish(safety_status("x", state, cause, ERROR, {}))
    node, probe, publisher, _ = start(
        graph, start_enabled=True, stale_timeout_s=1.0, diagnostics_period_s=0.1
    )
    probe.record("/diagnostics", DiagnosticArray)
    state = state or STOPPED
    wait_for(
        lambda: (
            (node.driver_state("x") or ("", ""))[0] == state
            and node.driver_state("x")[1].startswith(cause)
        ),
        10,
        "the driver's state",
    )
    feed_stamped(publisher, range(300), 1e-4, 0.0)
    wait_for(lambda: node.accepted_stamp_ns("x") == EPOCH + 299 * 1_000_000, 10, "samples in")
    wait_for(
        lambda: diagnostics_say(probe, level, f"driver {state} ({cause}"),
        5,
        "diagnostics saying why nothing is commanded",
    )
    safety.publish(safety_status("x", ACTIVE, "", OK, {}))
    wait_for(lambda: node.driver_state("x")[0] == ACTIVE, 10, "active")
    feed_stamped(publisher, range(300, 400), 1e-4, 0.0)
    wait_for(lambda: len(commands(probe)) >= 20, 10, "commands once active")
    sent = commands(probe)
    # the first command delivered is the first of the active phase: the bumpless start
    assert len(sent) <= 100 and sent[0] == 0.0
    assert sent[2] == pytest.approx(2 * sent[1], rel=1e-9) and sent[1] != 0.0


def test_the_reason_given_for_a_refusal_is_the_controller_s_own_check():
    # each sample below is refused by a real controller (its counter grows), and named
    from rfsea_ros.messages import JointSample
    from rfsea_ros.nodes.zero_force_controller import refusal_reason

    controller = rfsea_core.make_controller("spring", PARAMS, 1e-3)
    last = EPOCH + 10 * 1_000_000
    for k in range(11):
        controller.update(0.0, 1e-5, stamp_ns=EPOCH + k * 1_000_000, tau_applied=0.0)
    cases = [
        (JointSample(last + 1_000_000, 0.0, 100.0, 0.0), "physically impossible"),
        (JointSample(last, 0.0, 1e-5, 0.0), "stamps not increasing (stamp +0.000000 s"),
        (JointSample(last - 3_000_000, 0.0, 1e-5, 0.0), "stamps not increasing (stamp -0.003"),
        (JointSample(last + 1_000_000, 0.0, 1e-3, 0.0), "gated: the spring force stepped"),
    ]
    for sample, reason in cases:
        rejected = controller.status.rejected
        controller.update(
            sample.motor_angle, sample.spring_deformation, stamp_ns=sample.stamp_ns, tau_applied=0.0
        )
        assert controller.status.rejected == rejected + 1, sample
        assert reason in refusal_reason(sample, last), (sample, refusal_reason(sample, last))
