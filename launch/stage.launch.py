"""The simulated stage as separate processes (the graph the `stage` executable runs in one).

    ros2 launch rfsea_ros stage.launch.py [params_file:=...] [rate_hz:=1000.0] [profile:=auto]
                                          [observer:=kalman] [drive:=true] [activate:=true]
                                          [controller:=none] [hand:=auto]
                                          [backend:=sim] [can_interface:=udp_multicast]
                                          [can_channel:=ff01::7079:1] [sim_drives:=true]

Every node reads the same parameter file (default: the installed
config/rfsea.yaml).  Each driver estimates the external force of its axis in
its own sampling loop (its `observer` parameter), so no sample is lost
between the encoders and the observer; force_estimator (source:=drivers)
combines the two into /stage/external_force and offers the tare.

controller:=spring or estimate runs that zero-force controller in each driver's
sampling loop (no DDS hop between the encoders and the torque), enabled from the
start, in place of the torque profile, and a simulated hand holds the load
(hand:=auto is slow_oscillation then, none otherwise; profile:=auto is the
thesis's force without a controller or a hand, none with either); sim_plant's diagnostics
report the mass and damping the hand feels.

backend:=canopen runs the drivers on CANopen (CiA 402, node ids 1 and 2, the x driver
sending the SYNC) and sim_plant's simulated drives on the same bus (interface:=canopen), by
default on udp_multicast's interface-local group; on a lab's drives:
backend:=canopen can_interface:=socketcan can_channel:=can0 sim_drives:=false.

The drivers are lifecycle nodes brought up by launch: configured once their
process is up, then activated when they reach `inactive` (activate:=false
leaves them inactive, at zero torque, for `ros2 lifecycle set` by hand, as
on hardware).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, RegisterEventHandler
from launch.conditions import IfCondition
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from launch_ros.parameter_descriptions import ParameterValue
from lifecycle_msgs.msg import Transition


def lifecycle_driver(axis, params_file, observer, interval, controller, bus):
    """One axis's driver and the launch actions that configure and activate it."""
    driver = LifecycleNode(
        package="rfsea_ros",
        executable="actuator_driver",
        name=f"actuator_driver_{axis}",
        namespace="",
        output="screen",
        # a string on purpose: launch types values with YAML, which reads a bare y as true
        parameters=[
            params_file,
            {
                "axis": ParameterValue(axis, value_type=str),
                "observer": observer,
                "sample_interval_s": interval,
                "controller": ParameterValue(controller, value_type=str),
                "start_enabled": ParameterValue(
                    PythonExpression(["'", controller, "' != 'none'"]), value_type=bool
                ),
                **bus,
                "canopen.node_id": 1 if axis == "x" else 2,
                "canopen.sync_producer": axis == "x",  # one SYNC for the bus
            },
        ],
    )
    configure = EmitEvent(
        event=ChangeState(
            lifecycle_node_matcher=matches_action(driver),
            transition_id=Transition.TRANSITION_CONFIGURE,
        )
    )
    activate_when_inactive = RegisterEventHandler(
        OnStateTransition(
            target_lifecycle_node=driver,
            goal_state="inactive",
            entities=[
                LogInfo(msg=f"actuator_driver_{axis} configured: activating"),
                EmitEvent(
                    event=ChangeState(
                        lifecycle_node_matcher=matches_action(driver),
                        transition_id=Transition.TRANSITION_ACTIVATE,
                    )
                ),
            ],
        ),
        condition=IfCondition(LaunchConfiguration("activate")),
    )
    return [activate_when_inactive, driver, configure]


def generate_launch_description() -> LaunchDescription:
    """The stage's graph: sim_plant, two lifecycle drivers, force_estimator, torque_profile.

    With a controller: the drivers run it in their sampling loops (no torque_profile), and the
    hand holds the load.
    """
    default_params = os.path.join(get_package_share_directory("rfsea_ros"), "config", "rfsea.yaml")
    params_file = LaunchConfiguration("params_file")
    observer = LaunchConfiguration("observer")
    controller = LaunchConfiguration("controller")
    with_controller = ["'", controller, "' != 'none'"]
    profile = PythonExpression(
        [
            "'",
            LaunchConfiguration("profile"),
            "' if '",
            LaunchConfiguration("profile"),
            "' != 'auto' else ('none' if ",
            *with_controller,
            " or '",
            LaunchConfiguration("hand"),
            "' not in ('auto', 'none') else 'thesis')",
        ]
    )
    hand = PythonExpression(
        [
            "'",
            LaunchConfiguration("hand"),
            "' if '",
            LaunchConfiguration("hand"),
            "' != 'auto' else ('slow_oscillation' if ",
            *with_controller,
            " else 'none')",
        ]
    )
    backend = LaunchConfiguration("backend")
    on_canopen = ["'", backend, "' == 'canopen'"]
    bus = {
        "backend": ParameterValue(backend, value_type=str),
        "canopen.interface": ParameterValue(LaunchConfiguration("can_interface"), value_type=str),
        "canopen.channel": ParameterValue(LaunchConfiguration("can_channel"), value_type=str),
    }
    rate = ParameterValue(LaunchConfiguration("rate_hz"), value_type=float)
    interval = ParameterValue(
        PythonExpression(["1.0 / ", LaunchConfiguration("rate_hz")]), value_type=float
    )
    arguments = [
        DeclareLaunchArgument(
            "params_file",
            default_value=default_params,
            description="ROS 2 parameter file with the x: and y: axis blocks",
        ),
        DeclareLaunchArgument("rate_hz", default_value="1000.0", description="sample rate, Hz"),
        DeclareLaunchArgument(
            "profile",
            default_value="auto",
            description="scripted external force: auto, none, thesis, slow_push, fast_push, chirp",
        ),
        DeclareLaunchArgument(
            "controller",
            default_value="none",
            description="zero-force control in place of the torque profile: none, spring, estimate",
        ),
        DeclareLaunchArgument(
            "hand",
            default_value="auto",
            description="simulated hand's motion: auto, none, slow_reach, fast_reach, "
            "slow_oscillation, fast_oscillation, slow_push, fast_push",
        ),
        DeclareLaunchArgument(
            "observer",
            default_value="kalman",
            description="the drivers' observer: kalman, kalman_thesis, lfo, lfo_thesis",
        ),
        DeclareLaunchArgument(
            "drive",
            default_value="true",
            description="drive the motors with the thesis's 2 A, 8 Hz current",
        ),
        DeclareLaunchArgument(
            "backend",
            default_value="sim",
            description="the drivers' hardware: sim (sim_plant's topics) or canopen (CiA 402)",
        ),
        DeclareLaunchArgument(
            "can_interface",
            default_value="udp_multicast",
            description="backend:=canopen: python-can interface (socketcan for real drives)",
        ),
        DeclareLaunchArgument(
            "can_channel",
            default_value="ff01::7079:1",
            description="backend:=canopen: channel (can0; udp_multicast: interface-local group)",
        ),
        DeclareLaunchArgument(
            "sim_drives",
            default_value="true",
            description="backend:=canopen: simulate the drives (false: a lab's real drives)",
        ),
        DeclareLaunchArgument(
            "activate",
            default_value="true",
            description="activate the drivers once configured (false: leave them inactive)",
        ),
    ]
    sim_plant = Node(
        package="rfsea_ros",
        executable="sim_plant",
        name="sim_plant",
        output="screen",
        parameters=[
            params_file,
            {
                "rate_hz": rate,
                "profile": ParameterValue(profile, value_type=str),
                "hand": ParameterValue(hand, value_type=str),
                "interface": PythonExpression(["'canopen' if ", *on_canopen, " else 'topics'"]),
                "canopen.interface": bus["canopen.interface"],
                "canopen.channel": bus["canopen.channel"],
            },
        ],
        condition=IfCondition(
            PythonExpression(
                ["not (", *on_canopen, " and '", LaunchConfiguration("sim_drives"), "' == 'false')"]
            )
        ),
    )
    drivers = [
        action
        for axis in ("x", "y")
        for action in lifecycle_driver(axis, params_file, observer, interval, controller, bus)
    ]
    estimator = Node(
        package="rfsea_ros",
        executable="force_estimator",
        name="force_estimator",
        output="screen",
        parameters=[params_file, {"source": "drivers", "sample_interval_s": interval}],
    )
    torque = Node(
        package="rfsea_ros",
        executable="torque_profile",
        name="torque_profile",
        output="screen",
        parameters=[params_file, {"rate_hz": rate}],
        condition=IfCondition(
            PythonExpression(
                [
                    "'",
                    LaunchConfiguration("drive"),
                    "'.lower() == 'true' and not (",
                    *with_controller,
                    ")",
                ]
            )
        ),
    )
    return LaunchDescription([*arguments, sim_plant, *drivers, estimator, torque])
