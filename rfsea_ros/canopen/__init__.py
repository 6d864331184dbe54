"""CANopen: a CiA 402 drive as the driver's hardware, and a simulated one to test it against.

- :mod:`~rfsea_ros.canopen.cia402`: the drive profile's state machine, statusword,
  controlword and error codes (pure).
- :mod:`~rfsea_ros.canopen.pdo`: PDO mapping entries and packing (pure).
- :mod:`~rfsea_ros.canopen.settings`: the driver's ``canopen.*`` parameters.
- :mod:`~rfsea_ros.canopen.backend`: :class:`CanopenBackend` (``backend:=canopen``).
- :mod:`~rfsea_ros.canopen.drive_sim`: :class:`SimulatedDrive`, a python-canopen
  ``LocalNode`` with a plant behind it.
- :mod:`~rfsea_ros.canopen.busload`: CAN frame lengths (bit stuffing included) and bus load.

Only ``backend`` and ``drive_sim`` import python-canopen and python-can, and only when used.
"""
