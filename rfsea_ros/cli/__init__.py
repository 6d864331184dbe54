"""The ``rfsea`` command line: offline tools that need no ROS graph.

- :mod:`~rfsea_ros.cli.main`: the ``rfsea`` command and its subcommands.
- :mod:`~rfsea_ros.cli.progress`: a progress line on stderr for long jobs.
- :mod:`~rfsea_ros.cli.plots`: figures of the model and of estimation runs, as PNG.
- :mod:`~rfsea_ros.cli.__main__`: ``python -m rfsea_ros.cli``.
"""
