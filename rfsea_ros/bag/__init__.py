"""Bag tools: reading, writing, simulated bags and replay (importable without rclpy).

- :mod:`~rfsea_ros.bag.errors`: the bag tools' one-line error, :class:`BagError`.
- :mod:`~rfsea_ros.bag.progress`: how the bag tools report progress.
- :mod:`~rfsea_ros.bag.reader`: the one reader of the stage's bags (sqlite3 and mcap,
  rclpy's bytes and rosbags').
- :mod:`~rfsea_ros.bag.writer`: writing bags, never half a bag.
- :mod:`~rfsea_ros.bag.spool`: columns of a long replay on disk, read back in chunks.
- :mod:`~rfsea_ros.bag.simulated`: simulated stage runs written as bags.
- :mod:`~rfsea_ros.bag.replayer`: ``rfsea replay``, an estimator run over a recorded bag.
"""

from .errors import BagError
from .reader import (
    AxisRecord,
    BagReader,
    ForceRecord,
    JointRecord,
    ScannedBag,
    StageBag,
    open_reader,
    read_stage_bag,
    scan_stage_bag,
    stage_axes,
    stage_layout,
    stage_messages,
)
from .replayer import ReplayReport, replay
from .simulated import write_simulation_bag
from .writer import BagOutput, BagWriter

__all__ = [
    "AxisRecord",
    "BagError",
    "BagReader",
    "BagOutput",
    "BagWriter",
    "ForceRecord",
    "JointRecord",
    "ReplayReport",
    "ScannedBag",
    "StageBag",
    "open_reader",
    "read_stage_bag",
    "replay",
    "scan_stage_bag",
    "stage_axes",
    "stage_layout",
    "stage_messages",
    "write_simulation_bag",
]
