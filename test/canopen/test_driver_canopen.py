"""actuator_driver with backend:=canopen and sim_plant with interface:=canopen, in one process.

The drives are sim_plant's simulated CiA 402 drives with the RFSEA plant behind them, on a
python-can virtual bus; the driver talks to them as to a lab's drives.
"""

from __future__ import annotations

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

import rfsea_core
from rfsea_ros.canopen.cia402 import State
from rfsea_ros.nodes.actuator_driver import ActuatorDriver
from rfsea_ros.nodes.sim_plant import SimPlant
from rfsea_ros.ros.transport import sensor_qos
from test.canopen.conftest import wait_for
from test.ros.probes import Probe

PARAMS = rfsea_core.ActuatorParams()
SUCCESS = TransitionCallbackReturn.SUCCESS


@pytest.fixture()
def rig(graph, channel):
    bus = [
        Parameter("canopen.interface", value="virtual"),
        Parameter("canopen.channel", value=channel),
    ]
    driver = graph.add(
        ActuatorDriver(
            axis="x",
            node_name="actuator_driver_x",
            parameter_overrides=[
                Parameter("backend", value="canopen"),
                # a machine busy with other work has gaps
                Parameter("canopen.tpdo_timeout_s", value=1.0),
                Parameter("canopen.heartbeat_timeout_s", value=3.0),
                Parameter("canopen.enable_timeout_s", value=5.0),
                Parameter("canopen.sync_period_s", value=0.01),  # 100 Hz: one process, one GIL
                Parameter("sample_interval_s", value=0.01),
                Parameter("diagnostics_period_s", value=0.1),
                Parameter("x.limits.watchdog_timeout_s", value=0.5),
                *bus,
            ],
        )
    )
    plant = graph.add(
        SimPlant(
            parameter_overrides=[
                Parameter("axes", value=["x"]),
                Parameter("interface", value="canopen"),
                Parameter("rate_hz", value=100.0),
                *bus,
            ]
        )
    )
    probe = graph.add(Probe())
    probe.record("/stage/x/joint_states", JointState)
    probe.record("/diagnostics", DiagnosticArray)
    torque = probe.create_publisher(Float64, "/stage/x/torque_command", sensor_qos())
    return plant, driver, probe, torque


def driver_status(probe):
    for array in reversed(probe.get("/diagnostics")):
        for status in array.status:
            if status.name == "rfsea actuator x":
                return status
    return None


def test_the_driver_brings_up_the_drive_and_applies_torque(rig):
    plant, driver, probe, torque = rig
    drive = plant.drives["x"]
    assert driver.trigger_configure() == SUCCESS
    wait_for(lambda: probe.count("/stage/x/joint_states") >= 20, what="joint states")
    assert drive.state is State.SWITCH_ON_DISABLED
    assert driver.trigger_activate() == SUCCESS
    assert drive.state is State.OPERATION_ENABLED

    def applied():  # past the activation ramp (0.2 s from zero), the whole command
        torque.publish(Float64(data=0.01))
        return drive.applied_torque_nm == pytest.approx(0.01)

    wait_for(applied, what="torque applied")
    # 0.01 N m is 100 per mille of the simulated motor's 100 mN m: exact on the bus
    assert drive.value(0x6071) == 100
    assert drive.applied_torque_nm == pytest.approx(0.01)
    # the plant got it, and the joint state's effort is the torque the drive reports back
    wait_for(
        lambda: any(abs(m.effort[0] - 0.01) < 1e-9 for m in probe.get("/stage/x/joint_states")),
        what="the applied torque in joint_states",
    )
    # the plant steps under it from the next SYNC on: the load moves toward +x
    wait_for(lambda: plant.plants["x"].load_position > 0.0, what="the load pushed toward +x")
    last = probe.get("/stage/x/joint_states")[-1]
    angle_quantum = PARAMS.motor_angle_quantum
    assert last.position[0] / angle_quantum == pytest.approx(
        round(last.position[0] / angle_quantum)
    )

    assert driver.trigger_deactivate() == SUCCESS
    wait_for(lambda: drive.state is State.READY_TO_SWITCH_ON, what="the drive disabled")
    assert drive.applied_torque_nm == 0.0


def test_a_drive_fault_is_an_error_in_the_diagnostics_and_zero_torque(rig):
    plant, driver, probe, torque = rig
    drive = plant.drives["x"]
    driver.trigger_configure()
    driver.trigger_activate()
    wait_for(
        lambda: (torque.publish(Float64(data=0.01)), drive.applied_torque_nm)[1], what="torque"
    )
    drive.inject_fault(0x7500)

    status = wait_for(
        lambda: (s := driver_status(probe)) is not None and s.level == DiagnosticStatus.ERROR and s,
        what="an ERROR status",
    )
    assert "drive fault 0x7500 communication error (EMCY)" in status.message
    current = {v.key: v.value for v in status.values}["current_a"]
    assert float(current) == 0.0
    torque.publish(Float64(data=0.01))
    assert drive.state is State.FAULT and drive.applied_torque_nm == 0.0
    # the cause gone, a reset brings the drive back (what reset_stop will call)
    drive.clear_fault()
    wait_for(driver._backend.reset_fault, what="the drive enabled again")
    assert drive.state is State.OPERATION_ENABLED
    # the hardware fault is gone from the diagnostics (the torque watchdog may now speak)
    wait_for(
        lambda: (s := driver_status(probe)) is not None and "hardware fault" not in s.message,
        what="the fault cleared",
    )
