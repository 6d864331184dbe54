"""Every bag tool on what ``ros2 bag record`` stores: JointStates serialized by rclpy.

rclpy's serializer pads the end of a JointState (and fills alignment gaps with
whatever was in its buffer), which rosbags' strict deserializer refuses ("CDR
message size mismatch").  These bags are written as a recording writes them:
``rclpy.serialization.serialize_message`` bytes stored raw, in mcap and in
sqlite3; each tool must read them, and read what a rosbags-written twin of the
same run holds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState

import rfsea_core
from rfsea_core import identification as ident
from rfsea_core.scenarios import CALIBRATION_TORQUE, scenario
from rfsea_ros.bag.reader import read_stage_bag
from rfsea_ros.bag.simulated import SIM_EPOCH_NS, write_simulation_bag
from rfsea_ros.cli.main import main
from rfsea_ros.contract import FRAME_ID, Topics, joint_names, split_stamp

from .bagread import stamp_ns

TYPES = get_typestore(Stores.ROS2_JAZZY)
DT = 1e-3
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}

#: A stage off Table 1 (as in test_identify), so that identification must find its values.
STAGE = rfsea_core.ActuatorParams().replace(
    motor_inertia=0.8e-5,
    motor_damping=0.45e-4,
    load_mass=33.0,
    load_damping=150.0,
    spring_mass=8.0,
    spring_damping=120.0,
    spring_stiffness=110_000.0,
)


def _header(msg, stamp: int) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = split_stamp(stamp)
    msg.header.frame_id = FRAME_ID


def write_rclpy_bag(path: Path, runs, params, storage: str) -> Path:
    """A bag of simulated runs as rclpy's bytes, as ``ros2 bag record`` keeps them."""
    topics = Topics()
    writer = Writer(path, version=9, storage_plugin=STORAGES[storage])
    writer.open()
    joint, load_cell = {}, {}
    for axis in runs:
        joint[axis] = writer.add_connection(
            topics.joint_states(axis), "sensor_msgs/msg/JointState", typestore=TYPES
        )
        load_cell[axis] = writer.add_connection(
            topics.load_cell(axis), "geometry_msgs/msg/WrenchStamped", typestore=TYPES
        )
    n = min(r.stamps_ns.size for r in runs.values())
    for k in range(n):
        for axis, r in runs.items():
            stamp = SIM_EPOCH_NS + int(r.stamps_ns[k])
            msg = JointState()
            _header(msg, stamp)
            msg.name = joint_names(axis)
            msg.position = [float(r.motor_angle[k]), float(r.spring_deformation[k])]
            msg.effort = [
                float(r.motor_torque[k]),
                params[axis].spring_stiffness * float(r.spring_deformation[k]),
            ]
            writer.write(joint[axis], stamp, serialize_message(msg))
            force = WrenchStamped()
            _header(force, stamp)
            setattr(force.wrench.force, axis, float(r.load_cell[k]))
            writer.write(load_cell[axis], stamp, serialize_message(force))
    writer.close()
    return path


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> dict[str, Path]:
    """A calibration run (mcap) and a driven run with a load cell (sqlite3), each twice.

    Once as rclpy's bytes, once through the package's own writer (rosbags).
    """
    root = tmp_path_factory.mktemp("recorded")
    calibration = {
        "x": rfsea_core.simulate(
            STAGE, 12_000, DT, motor_torque=CALIBRATION_TORQUE, substeps=1, seed=2
        )
    }
    table1 = rfsea_core.ActuatorParams()
    sc = scenario("thesis_drive").with_duration(3.0)
    drive = {axis: sc.run(table1, DT, seed=5 + i) for i, axis in enumerate("xy")}
    both = {"x": table1, "y": table1}
    return {
        "calibration": write_rclpy_bag(root / "calibration", calibration, {"x": STAGE}, "mcap"),
        "calibration_twin": write_simulation_bag(
            root / "calibration_twin", calibration, {"x": STAGE}
        ),
        "drive": write_rclpy_bag(root / "drive", drive, both, "sqlite3"),
        "drive_twin": write_simulation_bag(root / "drive_twin", drive, both, storage="sqlite3"),
    }


def test_the_bags_hold_rclpy_bytes_that_rosbags_refuses(recorded):
    """The premise: rosbags' own deserializer fails on these bags; rclpy reads them back."""
    with AnyReader([recorded["calibration"]], default_typestore=TYPES) as reader:
        connection, _, raw = next(reader.messages())
        with pytest.raises(Exception, match="size mismatch"):
            reader.deserialize(raw, connection.msgtype)
    assert list(deserialize_message(raw, JointState).name) == joint_names("x")


@pytest.mark.parametrize("name", ["calibration", "drive"])
def test_the_reader_reads_the_same_samples_as_from_a_rosbags_bag(recorded, name):
    ours, twin = (read_stage_bag(recorded[key]) for key in (name, f"{name}_twin"))
    assert list(ours.records) == list(twin.records)
    for axis, record in ours.records.items():
        other = twin.records[axis]
        assert record.size == other.size > 0 and record.valid.all() and not record.rejected
        for column in ("stamps_ns", "motor_angle", "spring_deformation", "motor_torque"):
            np.testing.assert_array_equal(getattr(record, column), getattr(other, column))
        reference = ours.topics.load_cell(axis)
        assert ours.references[reference] == twin.references[reference]


def estimates(path: Path, axis: str) -> list:
    """The estimates of a replayed bag (written by rosbags: its deserializer reads them)."""
    with AnyReader([path], default_typestore=TYPES) as reader:
        wanted = [c for c in reader.connections if c.topic == f"/stage/{axis}/external_force"]
        return [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(wanted)]


def raw_messages(path: Path, topic: str) -> list[bytes]:
    with AnyReader([path], default_typestore=TYPES) as reader:
        wanted = [c for c in reader.connections if c.topic == topic]
        return [bytes(raw) for _, _, raw in reader.messages(wanted)]


def test_replay_and_report_read_rclpy_bytes(recorded, tmp_path, capsys):
    for key in ("drive", "drive_twin"):
        out = tmp_path / key
        assert main(["replay", str(recorded[key]), "-o", str(out), "-q"]) == 0, capsys.readouterr()
    for axis in "xy":
        got, twin = (
            [(stamp_ns(m), getattr(m.wrench.force, axis)) for m in estimates(tmp_path / key, axis)]
            for key in ("drive", "drive_twin")
        )
        assert len(got) == 3000 and got == twin  # one per joint state, as from the twin
    # the input's messages are copied as they were: rclpy's bytes, not re-encoded
    copied, recorded_bytes = (
        raw_messages(path, "/stage/x/joint_states")
        for path in (tmp_path / "drive", recorded["drive"])
    )
    assert copied == recorded_bytes and len(copied) == 3000
    status = main(["report", str(recorded["drive"]), "-o", str(tmp_path / "report"), "-q"])
    assert status == 0, capsys.readouterr().err
    summary = (tmp_path / "report" / "summary.md").read_text()
    assert "load cell" in summary and "rejected" not in summary


def test_identify_and_analyze_read_rclpy_bytes(recorded, tmp_path, capsys):
    output = tmp_path / "params.yaml"
    status = main(["identify", str(recorded["calibration"]), "-o", str(output), "--no-plot"])
    assert status == 0, capsys.readouterr().err
    identified = rfsea_core.load_params(output, "x")
    for name in ident.IDENTIFIED:
        target = 0.02 if name in ("load_mass", "spring_stiffness") else 0.05
        assert getattr(identified, name) == pytest.approx(getattr(STAGE, name), rel=target), name
    status = main(["analyze", "-o", str(tmp_path / "a"), "--bag", str(recorded["calibration"])])
    out = capsys.readouterr().out
    assert status == 0 and "measured: 80 lines 0.5-40 Hz from calibration" in out, out


def test_tune_reads_rclpy_bytes(recorded, capsys):
    curves = []
    for key in ("drive", "drive_twin"):
        assert main(["tune", str(recorded[key]), "--axis", "x"]) == 0
        curves.append(capsys.readouterr().out)
    assert "best: force_bandwidth_hz" in curves[0] and curves[0] == curves[1].replace(
        "drive_twin", "drive"
    )


@pytest.mark.parametrize(
    "command",
    [
        ["replay", "BAG", "-o", "OUT", "-q"],
        ["report", "BAG", "-o", "OUT", "-q"],
        ["identify", "BAG", "-o", "OUT.yaml", "--no-plot"],
        ["tune", "BAG"],
        ["analyze", "-o", "OUT", "--bag", "BAG"],
    ],
    ids=lambda command: command[0],
)
def test_a_truncated_recording_is_one_line_naming_the_bag_in_every_tool(
    recorded, tmp_path, capsys, command
):
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(recorded["calibration"], broken)
    [data] = list(broken.glob("*.mcap"))
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    argv = [
        str(broken) if word == "BAG" else str(tmp_path / word) if "OUT" in word else word
        for word in command
    ]
    status = main(argv)
    err = capsys.readouterr().err
    assert status == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert f"cannot read bag {broken}" in lines[0], lines[0]
    assert not (tmp_path / "OUT").exists() and not (tmp_path / "OUT.yaml").exists()
