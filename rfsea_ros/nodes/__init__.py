"""The stage's nodes, each an executable (``ros2 run rfsea_ros <node>``), and the drivers' backends.

- :mod:`~rfsea_ros.nodes.actuator_driver`: one axis, from encoder counts and motor current to
  the ROS contract.
- :mod:`~rfsea_ros.nodes.backends`: the hardware side of one axis, as the driver sees it.
- :mod:`~rfsea_ros.nodes.sim_plant`: the simulated 2-DOF stage, looking like hardware.
- :mod:`~rfsea_ros.nodes.force_estimator`: the external force on each axis, live.
- :mod:`~rfsea_ros.nodes.torque_profile`: a scripted motor-torque command.
- :mod:`~rfsea_ros.nodes.bag_player`: a recorded bag played into the graph, with /clock.
- :mod:`~rfsea_ros.nodes.stage`: the whole simulated stage in one process, with a live view.
"""
