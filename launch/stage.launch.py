"""The simulated stage as separate processes (the graph the `stage` executable runs in one).

    ros2 launch rfsea_ros stage.launch.py [params_file:=...] [rate_hz:=1000.0] [profile:=thesis]
                                          [observer:=kalman] [drive:=true]

Every node reads the same parameter file (default: the installed
config/rfsea.yaml).  Each driver estimates the external force of its axis in
its own sampling loop (estimator:=<observer>), so no sample is lost between
the encoders and the observer; force_estimator (source:=drivers) combines the
two into /stage/external_force and offers the tare.  The drivers start with
autostart (configure + activate), which suits the simulated plant; on
hardware, start them inactive and activate them with `ros2 lifecycle set`.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from launch import LaunchDescription


def generate_launch_description() -> LaunchDescription:
    """The launch arguments, sim_plant, a driver per axis, force_estimator and torque_profile."""
    default_params = os.path.join(get_package_share_directory("rfsea_ros"), "config", "rfsea.yaml")
    params_file = LaunchConfiguration("params_file")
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
            default_value="thesis",
            description="scripted external force: none, thesis, slow_push, fast_push, chirp",
        ),
        DeclareLaunchArgument(
            "observer",
            default_value="kalman",
            description="force observer: kalman, kalman_thesis, lfo, lfo_thesis",
        ),
        DeclareLaunchArgument(
            "drive",
            default_value="true",
            description="drive the motors with the thesis's 2 A, 8 Hz current",
        ),
    ]
    sim_plant = Node(
        package="rfsea_ros",
        executable="sim_plant",
        name="sim_plant",
        output="screen",
        parameters=[params_file, {"rate_hz": rate, "profile": LaunchConfiguration("profile")}],
    )
    drivers = [
        Node(
            package="rfsea_ros",
            executable="actuator_driver",
            name=f"actuator_driver_{axis}",
            output="screen",
            # a string on purpose: launch types values with YAML, which reads a bare y as true
            parameters=[
                params_file,
                {
                    "axis": ParameterValue(axis, value_type=str),
                    "autostart": True,
                    "estimator": LaunchConfiguration("observer"),
                    "sample_interval_s": interval,
                },
            ],
        )
        for axis in ("x", "y")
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
        condition=IfCondition(LaunchConfiguration("drive")),
    )
    return LaunchDescription([*arguments, sim_plant, *drivers, estimator, torque])
