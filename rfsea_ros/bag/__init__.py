"""Bag tools: reading, writing, simulated bags and replay (importable without rclpy).

- :mod:`~rfsea_ros.bag.errors`: the bag tools' one-line error, :class:`BagError`.
- :mod:`~rfsea_ros.bag.progress`: how the bag tools report progress.
- :mod:`~rfsea_ros.bag.reader`: reading the stage's bags (sqlite3 and mcap).
- :mod:`~rfsea_ros.bag.writer`: writing bags, never half a bag.
- :mod:`~rfsea_ros.bag.spool`: columns of a long replay on disk, read back in chunks.
- :mod:`~rfsea_ros.bag.simulated`: simulated stage runs written as bags.
- :mod:`~rfsea_ros.bag.replayer`: ``rfsea replay``, an estimator run over a recorded bag.
"""

from .errors import BagError
from .reader import (
    AxisRecord,
    ScannedBag,
    StageBag,
    open_reader,
    read_stage_bag,
    scan_stage_bag,
    stage_axes,
)
from .replayer import ReplayReport, replay
from .simulated import write_simulation_bag
from .writer import BagOutput, BagWriter

__all__ = [
    "AxisRecord",
    "BagError",
    "BagOutput",
    "BagWriter",
    "ReplayReport",
    "ScannedBag",
    "StageBag",
    "open_reader",
    "read_stage_bag",
    "replay",
    "scan_stage_bag",
    "stage_axes",
    "write_simulation_bag",
]
