"""Fixtures: small simulated stage bags written with the project's own writer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import rfsea_core
from rfsea_core.scenarios import scenario
from rfsea_ros.bag.simulated import SIM_EPOCH_NS, write_simulation_bag
from rfsea_ros.bag.writer import BagWriter
from rfsea_ros.contract import joint_states_topic
from rfsea_ros.messages import make_joint_state

DT = 1e-3


@pytest.fixture(scope="session")
def params() -> rfsea_core.ActuatorParams:
    return rfsea_core.ActuatorParams()


@pytest.fixture(scope="session")
def simulated(params):
    """Half a second of the thesis's motor-driven case on both axes (quantized)."""
    sc = scenario("thesis_drive")
    n = 500
    return {
        axis: rfsea_core.simulate(
            params,
            n,
            DT,
            motor_torque=lambda t: params.torque_constant * sc.motor_current(t),
            external_force=sc.external_force,
            seed=i,
        )
        for i, axis in enumerate("xy")
    }


@pytest.fixture()
def sim_bag(tmp_path, simulated, params) -> Path:
    return write_simulation_bag(tmp_path / "sim", simulated, {"x": params, "y": params})


def write_joint_states(
    path: Path, axis: str, rows, spring_stiffness: float, storage: str = "mcap", log_times=None
) -> Path:
    """A bag with one axis's joint states.

    Rows are (stamp_ns, angle, deformation, torque, names?, effort?).

    Messages are logged at their stamps, or at ``log_times`` (the bag's order) when given.
    """
    with BagWriter(path, storage) as writer:
        writer.add_topic(joint_states_topic(axis), "sensor_msgs/msg/JointState")
        for index, row in enumerate(rows):
            stamp, angle, deformation, torque = row[:4]
            msg = make_joint_state(
                writer.types,
                axis,
                stamp,
                angle,
                deformation,
                torque,
                spring_stiffness,
                array=lambda v: np.asarray(v, dtype=np.float64),
            )
            if len(row) > 4 and row[4] is not None:
                msg.name = row[4]
            if len(row) > 5 and row[5] is not None:
                msg.effort = np.asarray(row[5], dtype=np.float64)
            writer.write(
                joint_states_topic(axis), stamp if log_times is None else log_times[index], msg
            )
    return path


@pytest.fixture()
def epoch() -> int:
    return SIM_EPOCH_NS
