"""The stage's nodes, each an executable (``ros2 run rfsea_ros <node>``), and the drivers' backends.

- :mod:`~rfsea_ros.nodes.actuator_driver`: one axis, from encoder counts and motor current to
  the ROS contract.
- :mod:`~rfsea_ros.nodes.backends`: the hardware side of one axis, as the driver sees it.
- :mod:`~rfsea_ros.nodes.sim_plant`: the simulated 2-DOF stage, looking like hardware.
- :mod:`~rfsea_ros.nodes.force_estimator`: the external force on each axis, live.
- :mod:`~rfsea_ros.nodes.torque_profile`: a scripted motor-torque command.
- :mod:`~rfsea_ros.nodes.zero_force_controller`: zero-force control, enabled by a service.
- :mod:`~rfsea_ros.nodes.bag_player`: a recorded bag played into the graph, with /clock.
- :mod:`~rfsea_ros.nodes.stage`: the whole simulated stage in one process, with a live view.
"""

from __future__ import annotations

import functools


@functools.lru_cache(maxsize=1)
def parameter_names() -> frozenset[str]:
    """Every parameter name of the package's nodes, per-axis blocks of both axes included.

    What a parameter file shared by all nodes may hold; any other name is a
    mistake (:func:`rfsea_ros.ros.parameters.reject_unknown_overrides`).
    """
    from ..contract import AXES
    from ..ros.parameters import axis_parameter_names
    from . import (
        actuator_driver,
        bag_player,
        force_estimator,
        sim_plant,
        stage,
        torque_profile,
        zero_force_controller,
    )

    modules = (
        actuator_driver,
        bag_player,
        force_estimator,
        sim_plant,
        stage,
        torque_profile,
        zero_force_controller,
    )
    names = {setting.name for module in modules for setting in module.SETTINGS}
    names.update(name for axis in AXES for name in axis_parameter_names(axis))
    return frozenset(names)
