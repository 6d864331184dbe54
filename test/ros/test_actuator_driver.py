"""actuator_driver over real DDS with the simulated plant: lifecycle, limits, watchdog, travel."""

from __future__ import annotations

import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import State as StateMsg
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

import rfsea_core
from rfsea_ros.nodes.actuator_driver import ActuatorDriver
from rfsea_ros.nodes.sim_plant import SimPlant
from rfsea_ros.ros.transport import sensor_qos
from test.ros.conftest import call_service, wait_for
from test.ros.probes import Probe

PARAMS = rfsea_core.ActuatorParams()
KT = PARAMS.torque_constant


@pytest.fixture()
def rig(graph):
    """Plant (x only, 200 Hz) + driver (unconfigured) + a probe; yields helpers."""
    graph.add(
        SimPlant(
            parameter_overrides=[Parameter("axes", value=["x"]), Parameter("rate_hz", value=200.0)]
        )
    )
    driver = graph.add(
        ActuatorDriver(
            axis="x",
            node_name="actuator_driver_x",
            parameter_overrides=[
                Parameter("activation_ramp_s", value=0.0),  # the ramp has its own tests
                # the command path under test drives a free load hard: the safety layer's force
                # and speed stops (their own tests) are out of its way
                Parameter("safety.max_force_n", value=1e4),
                Parameter("safety.max_speed_mps", value=100.0),
                Parameter("x.limits.watchdog_timeout_s", value=0.1),
                Parameter("diagnostics_period_s", value=0.2),
            ],
        )
    )
    probe = graph.add(Probe())
    probe.record("/stage/x/joint_states", JointState)
    probe.record("/stage/x/hw/current_command", Float64)
    probe.record("/diagnostics", DiagnosticArray)
    torque = probe.create_publisher(Float64, "/stage/x/torque_command", sensor_qos())
    change = probe.create_client(ChangeState, "/actuator_driver_x/change_state")
    get_state = probe.create_client(GetState, "/actuator_driver_x/get_state")

    def transition(transition_id: int) -> None:
        assert call_service(
            probe, change, ChangeState.Request(transition=Transition(id=transition_id))
        ).success

    def state() -> int:
        return call_service(probe, get_state, GetState.Request()).current_state.id

    return driver, probe, torque, transition, state


def currents_since(probe, start: int) -> list[float]:
    return [m.data for m in probe.get("/stage/x/hw/current_command")[start:]]


def wait_for_current(probe, amperes: float, what: str) -> None:
    """Wait until the latest current command the plant received is ``amperes``."""
    wait_for(
        lambda: probe.get("/stage/x/hw/current_command")[-1].data == pytest.approx(amperes),
        5,
        what,
    )


def send_torque(publisher, value: float, seconds: float, rate: float = 200.0) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        publisher.publish(Float64(data=value))
        time.sleep(1.0 / rate)


def latest_driver_status(probe):
    for array in reversed(probe.get("/diagnostics")):
        for status in array.status:
            if status.name == "rfsea actuator x":
                return status
    return None


def test_lifecycle_transitions_do_what_they_say(rig):
    driver, probe, torque, transition, state = rig
    assert state() == StateMsg.PRIMARY_STATE_UNCONFIGURED
    time.sleep(0.3)
    assert probe.count("/stage/x/joint_states") == 0  # unconfigured: silent

    transition(Transition.TRANSITION_CONFIGURE)
    assert state() == StateMsg.PRIMARY_STATE_INACTIVE
    wait_for(lambda: probe.count("/stage/x/joint_states") > 20, 10, "joint states once configured")
    msg = probe.get("/stage/x/joint_states")[-1]
    assert (
        list(msg.name) == ["x_motor", "x_spring"]
        and len(msg.position) == 2
        and len(msg.effort) == 2
    )
    start = probe.count("/stage/x/hw/current_command")
    send_torque(torque, 0.01, 0.3)
    assert driver._commands_while_inactive > 0
    assert set(currents_since(probe, start)) == {0.0}  # inactive: no torque

    transition(Transition.TRANSITION_ACTIVATE)
    assert state() == StateMsg.PRIMARY_STATE_ACTIVE
    start = probe.count("/stage/x/hw/current_command")
    send_torque(torque, 0.01, 0.4)
    applied = currents_since(probe, start)
    assert pytest.approx(0.01 / KT, rel=1e-12) in applied
    # the torque the plant applies comes back in the joint state's effort
    wait_for(
        lambda: any(abs(m.effort[0] - 0.01) < 1e-12 for m in probe.get("/stage/x/joint_states")),
        5,
        "applied torque in joint_states effort",
    )

    transition(Transition.TRANSITION_DEACTIVATE)
    assert state() == StateMsg.PRIMARY_STATE_INACTIVE
    # currents written before the deactivation may still be in flight: count from a zero on
    mark = probe.count("/stage/x/hw/current_command")
    wait_for(lambda: 0.0 in currents_since(probe, mark), 5, "the zero current of deactivation")
    start = mark + currents_since(probe, mark).index(0.0)
    send_torque(torque, 0.01, 0.3)
    assert set(currents_since(probe, start)) == {0.0}

    transition(Transition.TRANSITION_CLEANUP)
    assert state() == StateMsg.PRIMARY_STATE_UNCONFIGURED
    time.sleep(0.2)
    count = probe.count("/stage/x/joint_states")
    time.sleep(0.3)
    assert probe.count("/stage/x/joint_states") == count  # silent again


def test_watchdog_zeroes_torque_when_commands_stop(rig):
    driver, probe, torque, transition, state = rig
    transition(Transition.TRANSITION_CONFIGURE)
    transition(Transition.TRANSITION_ACTIVATE)
    send_torque(torque, 0.005, 0.4)
    wait_for_current(probe, 0.005 / KT, "the commanded current")
    stopped = time.monotonic()
    wait_for(
        lambda: probe.get("/stage/x/hw/current_command")[-1].data == 0.0,
        2,
        "zero current after timeout",
    )
    elapsed = time.monotonic() - stopped
    assert elapsed >= 0.09, "zeroed before the 0.1 s timeout"
    status = wait_for(
        lambda: (s := latest_driver_status(probe)) is not None and s.level == b"\x02" and s,
        3,
        "diagnostics ERROR",
    )
    assert "watchdog" in status.message
    send_torque(torque, 0.005, 0.2)  # commands again: torque again
    wait_for_current(probe, 0.005 / KT, "the current again")


def test_torque_and_current_limits_saturate_and_are_reported(rig):
    driver, probe, torque, transition, state = rig
    transition(Transition.TRANSITION_CONFIGURE)
    transition(Transition.TRANSITION_ACTIVATE)
    limit_torque = min(driver.guard.limits.torque_limit, driver.guard.limits.current_limit * KT)
    send_torque(torque, 10.0, 0.05)
    send_torque(torque, -10.0, 0.05)
    wait_for(
        lambda: min(currents_since(probe, 0)) == pytest.approx(-limit_torque / KT),
        5,
        "the negative limit applied",
    )
    currents = currents_since(probe, 0)
    assert max(currents) == pytest.approx(limit_torque / KT)
    assert min(currents) == pytest.approx(-limit_torque / KT)
    assert driver._saturations > 0
    values = wait_for(
        lambda: (
            (s := latest_driver_status(probe)) is not None
            and {kv.key: kv.value for kv in s.values}.get("saturations", "0") != "0"
            and s
        ),
        3,
        "saturations in diagnostics",
    )
    assert values.level in (b"\x00", b"\x01")


def test_the_load_nearing_its_travel_limit_is_a_protective_stop(graph):
    """Driven towards the travel limit, the axis stops (torque off) within the soft margin.

    The stop is latched: a reset is refused while the load is still within the
    margin, and commands (even pulling back) are not applied.
    """
    from std_srvs.srv import Trigger

    graph.add(
        SimPlant(
            parameter_overrides=[Parameter("axes", value=["x"]), Parameter("rate_hz", value=200.0)]
        )
    )
    driver = graph.add(
        ActuatorDriver(
            axis="x",
            node_name="actuator_driver_x",
            parameter_overrides=[
                Parameter("autostart", value=True),
                Parameter("activation_ramp_s", value=0.0),
                Parameter("x.limits.travel_limit", value=0.002),
                Parameter("safety.soft_limit_margin_m", value=0.001),
                Parameter("safety.max_force_n", value=1e4),
                Parameter("safety.max_speed_mps", value=100.0),
            ],
        )
    )
    probe = graph.add(Probe())
    probe.record("/stage/x/joint_states", JointState)
    probe.record("/stage/x/hw/current_command", Float64)
    torque = probe.create_publisher(Float64, "/stage/x/torque_command", sensor_qos())
    reset = probe.create_client(Trigger, "/stage/x/reset_stop")
    wait_for(lambda: probe.count("/stage/x/joint_states") > 5, 10, "joint states")
    send_torque(torque, 0.02, 1.0)
    assert driver.monitor.stopped and "travel limit" in driver.monitor.cause
    position = driver._load_position
    assert 0.001 < position  # it moved into the margin (and coasts on with the torque off)
    wait_for_current(probe, 0.0, "zero current")
    send_torque(torque, -0.02, 0.1)  # latched: not even pulling back is applied
    wait_for_current(probe, 0.0, "zero current while stopped")
    answer = call_service(probe, reset, Trigger.Request())
    assert not answer.success
    assert "travel limit" in answer.message or "moves" in answer.message


def test_axis_y_from_the_command_line_is_the_y_axis(ros_context):
    """`-p axis:=y` reaches the node as YAML's boolean true; the driver takes it as 'y'."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, args=["actuator_driver", "--ros-args", "-p", "axis:=y"])
    try:
        driver = ActuatorDriver(context=context, node_name="actuator_driver_y")
        assert driver.axis == "y"
        driver.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_a_command_older_than_the_watchdog_timeout_is_dropped(rig):
    """The age of each command (from its source timestamp) is checked when it is taken.

    One sent longer ago than the watchdog timeout is never applied.
    """
    from rfsea_ros.ros.cdr import encode_float64

    driver, probe, torque, transition, state = rig
    transition(Transition.TRANSITION_CONFIGURE)
    transition(Transition.TRANSITION_ACTIVATE)
    now = time.time_ns()
    old = now - int(0.5e9)
    # sent long ago, received just now (a flooded transport): dropped
    driver._on_torque_command(
        encode_float64(0.004), {"source_timestamp": old, "received_timestamp": now}
    )
    # sent and received long ago (this node stalled): dropped
    driver._on_torque_command(
        encode_float64(0.004), {"source_timestamp": old, "received_timestamp": old}
    )
    assert driver._stale_commands == 2 and driver._commands == 0
    driver._on_torque_command(
        encode_float64(0.004),
        {"source_timestamp": time.time_ns(), "received_timestamp": time.time_ns()},
    )
    assert driver._commands == 1
    wait_for(
        lambda: probe.get("/stage/x/hw/current_command")[-1].data == pytest.approx(0.004 / KT),
        2,
        "the fresh command applied",
    )


def test_command_age_uses_the_source_timestamp_and_falls_back_on_reception():
    from rfsea_ros.nodes.actuator_driver import command_age_s

    now = 10_000_000_000
    assert command_age_s(
        {"source_timestamp": now - 300_000_000, "received_timestamp": now}, now
    ) == pytest.approx(0.3)
    # a source clock ahead of ours: the reception time
    assert command_age_s(
        {"source_timestamp": now + 5_000_000, "received_timestamp": now - 20_000_000}, now
    ) == pytest.approx(0.02)
    assert command_age_s({}, now) == 0.0


def test_commands_are_kept_one_deep(rig):
    driver, *_ = rig
    from rfsea_ros.ros.transport import command_qos

    assert command_qos().depth == 1
    driver.trigger_configure()
    [(subscription, _, with_info)] = [
        entry
        for entry in driver._loop._subscriptions
        if entry[0].topic_name == "/stage/x/torque_command"
    ]
    assert subscription.qos_profile.depth == 1 and with_info


def test_the_plant_zeroes_the_current_when_its_driver_goes_quiet(graph):
    """A real drive's own watchdog, in sim_plant.

    sim_plant replaces a current command older than current_watchdog_s by zero (so a killed
    driver cannot leave the motor driven).
    """
    plant = graph.add(
        SimPlant(
            parameter_overrides=[
                Parameter("axes", value=["x"]),
                Parameter("rate_hz", value=200.0),
                Parameter("current_watchdog_s", value=0.1),
            ]
        )
    )
    probe = graph.add(Probe())
    current = probe.create_publisher(Float64, "/stage/x/hw/current_command", sensor_qos())
    wait_for(lambda: current.get_subscription_count() >= 1, 10, "plant subscription")
    send_torque(current, 1.0, 0.3)
    assert plant._current["x"] == 1.0
    wait_for(lambda: plant._current["x"] == 0.0, 2, "the plant's watchdog zeroing the current")
    assert plant._watchdog_zeroed["x"] == 1
    assert plant.plants["x"].end_stops is not None and plant.plants["x"].end_stops.travel_m == 0.1
