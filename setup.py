"""Packaging of rfsea_ros: an ament_python package holding rfsea_core and rfsea_ros."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "rfsea_ros"
CANOPEN = ["canopen>=2.4,<3", "python-can>=4.4,<5", "msgpack>=1.0,<2"]

setup(
    name=PACKAGE,
    version="0.1.0",
    description="External force estimation for reaction-force-sensing series elastic actuators",
    license="Apache-2.0",
    packages=find_packages(include=["rfsea_core", "rfsea_core.*", "rfsea_ros", "rfsea_ros.*"]),
    package_data={"rfsea_core": ["py.typed"], "rfsea_ros": ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.eds")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/layouts", glob("layouts/*")),  # Foxglove, PlotJuggler
    ],
    python_requires=">=3.11",
    install_requires=["numpy", "scipy", "pyyaml", "rosbags>=0.11", "matplotlib"],
    extras_require={
        # Machines without a ROS 2 Jazzy install take rclpy and the messages from PyPI;
        # with /opt/ros/jazzy sourced, leave this extra out.
        "ros": ["ros-jazzy-rclpy[fastrtps]", "ros-jazzy-common-interfaces"],
        # rfsea batch --scheduler tcp://HOST:PORT: an existing Dask cluster (workers need no ROS)
        "dask": ["dask", "distributed"],
        # backend:=canopen (a CiA 402 drive) and its simulated drive; msgpack for udp_multicast
        "canopen": CANOPEN,
        "test": [
            *CANOPEN,
            # the gates, pinned: a new release must not fail CI on code that did not change
            "ruff==0.17.7",
            "mypy==2.4.1",
            "types-PyYAML==6.0.12.20261206",
            "scipy-stubs==1.17.1.5",
            "pytest",
            "filterpy",
            "colcon-core",
            "colcon-ros",
            "colcon-python-setup-py",
            "colcon-bash",
            "colcon-package-information",
            "colcon-output",  # the compact build output (summary), as colcon-common-extensions
            "dask",  # rfsea batch on a local Dask cluster (test/tools/test_batch.py)
            "distributed",
        ],
    },
    zip_safe=True,
    entry_points={
        "console_scripts": [
            "rfsea = rfsea_ros.cli.main:main",
            "actuator_driver = rfsea_ros.nodes.actuator_driver:main",
            "sim_plant = rfsea_ros.nodes.sim_plant:main",
            "force_estimator = rfsea_ros.nodes.force_estimator:main",
            "torque_profile = rfsea_ros.nodes.torque_profile:main",
            "stage = rfsea_ros.nodes.stage:main",
            "bag_player = rfsea_ros.nodes.bag_player:main",
            "zero_force_controller = rfsea_ros.nodes.zero_force_controller:main",
        ],
    },
)
