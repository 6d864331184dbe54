"""What the nodes share on the ROS side: transport, data path, parameters, estimation.

- :mod:`~rfsea_ros.ros.transport`: QoS of the contract, publishers and subscriptions without
  event handlers.
- :mod:`~rfsea_ros.ros.cdr`: direct CDR encoding of the messages on the 1 kHz path.
- :mod:`~rfsea_ros.ros.dataloop`: a node's 1 kHz data path on a thread of its own.
- :mod:`~rfsea_ros.ros.parameters`: node parameters, declared and validated.
- :mod:`~rfsea_ros.ros.estimation`: live estimation of one axis and the combined force.
- :mod:`~rfsea_ros.ros.diagnostics`: diagnostic statuses on /diagnostics.
- :mod:`~rfsea_ros.ros.executable`: --help, one-line errors and clean stops of every executable.
"""
