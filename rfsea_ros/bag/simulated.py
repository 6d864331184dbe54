"""Writing simulated stage runs as bags in the contract's topics."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from rfsea_core.params import ActuatorParams
from rfsea_core.plant import SimulationResult

from ..contract import Topics
from ..messages import force_vector, make_joint_state, make_wrench_stamped
from .progress import Reporter, silent
from .writer import BagOutput, BagWriter

#: Stamps of simulated bags start here (2026-01-01T00:00:00Z), so that bags are reproducible.
SIM_EPOCH_NS = 1_767_225_600 * 1_000_000_000


def write_simulation_bag(
    path: str | Path,
    results: Mapping[str, SimulationResult],
    params: Mapping[str, ActuatorParams],
    *,
    storage: str = "mcap",
    overwrite: bool = False,
    epoch_ns: int = SIM_EPOCH_NS,
    topics: Topics | None = None,
    progress: Reporter | None = None,
) -> Path:
    """Write one bag of a simulated run and return its path.

    Per axis joint states and load cell, plus the applied force.
    ``/stage/applied_force`` carries the true external force of every axis (the
    simulation's ground truth); ``/stage/<a>/load_cell`` the simulated load cell.
    ``topics`` names them otherwise (a lab's names, :class:`rfsea_ros.contract.Topics`).
    """
    path = Path(path)
    topics = topics or Topics()
    destination = BagOutput(path, overwrite=overwrite)
    axes = list(results)
    n = min(r.stamps_ns.size for r in results.values())
    with destination as temporary, BagWriter(temporary, storage) as writer:
        for axis in axes:
            writer.add_topic(topics.joint_states(axis), "sensor_msgs/msg/JointState")
            writer.add_topic(topics.load_cell(axis), "geometry_msgs/msg/WrenchStamped")
        writer.add_topic(topics.applied_force, "geometry_msgs/msg/WrenchStamped")
        types = writer.types
        as_array = lambda values: np.asarray(values, dtype=np.float64)  # noqa: E731
        report = (progress or silent)("writing", n)
        for k in range(n):
            if k % 1000 == 0:
                report.update(k)
            stamp = epoch_ns + int(results[axes[0]].stamps_ns[k])
            for axis in axes:
                r = results[axis]
                writer.write(
                    topics.joint_states(axis),
                    stamp,
                    make_joint_state(
                        types,
                        axis,
                        stamp,
                        float(r.motor_angle[k]),
                        float(r.spring_deformation[k]),
                        float(r.motor_torque[k]),
                        params[axis].spring_stiffness,
                        array=as_array,
                    ),
                )
                writer.write(
                    topics.load_cell(axis),
                    stamp,
                    make_wrench_stamped(types, stamp, force_vector(axis, float(r.load_cell[k]))),
                )
            truth = {axis: float(results[axis].external_force[k]) for axis in axes}
            writer.write(
                topics.applied_force,
                stamp,
                make_wrench_stamped(types, stamp, force_vector(None, 0.0, other=truth)),
            )
        report.close()
    return path
