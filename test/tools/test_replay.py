"""rfsea replay: the output contract, equality with the core batch observer, bad input."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

import rfsea_core
from rfsea_ros.bag.errors import BagError
from rfsea_ros.bag.replayer import replay
from test.tools.bagread import read_all, stamp_ns
from test.tools.conftest import DT, write_joint_states

ESTIMATE_TOPICS = {
    "/stage/x/external_force",
    "/stage/y/external_force",
    "/stage/x/spring_force",
    "/stage/y/spring_force",
    "/stage/external_force",
}


def test_output_has_every_input_topic_and_one_estimate_per_joint_state(sim_bag, tmp_path):
    out = tmp_path / "out"
    replay(sim_bag, out)
    before, after = read_all(sim_bag), read_all(out)
    for topic, messages in before.items():
        assert len(after[topic]) == len(messages), topic
    assert ESTIMATE_TOPICS <= set(after)
    for axis in "xy":
        joints = after[f"/stage/{axis}/joint_states"]
        for topic in (f"/stage/{axis}/external_force", f"/stage/{axis}/spring_force"):
            outputs = after[topic]
            assert len(outputs) == len(joints)
            assert [stamp_ns(m) for _, m in outputs] == [stamp_ns(m) for _, m in joints]
            for _, msg in outputs:
                assert msg.header.frame_id == "stage"
                other = "y" if axis == "x" else "x"
                assert getattr(msg.wrench.force, other) == 0.0 and msg.wrench.force.z == 0.0
                assert msg.wrench.torque.x == msg.wrench.torque.y == msg.wrench.torque.z == 0.0


def test_estimates_equal_the_core_batch_observer_on_the_same_samples(
    sim_bag, tmp_path, simulated, params
):
    out = tmp_path / "out"
    replay(sim_bag, out, observer="kalman")
    after = read_all(out)
    for axis in "xy":
        sim = simulated[axis]
        expected = rfsea_core.make_observer("kalman", params, DT).run(
            sim.motor_angle, sim.spring_deformation, sim.motor_torque
        )
        got = np.array(
            [getattr(m.wrench.force, axis) for _, m in after[f"/stage/{axis}/external_force"]]
        )
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
        spring = np.array(
            [getattr(m.wrench.force, axis) for _, m in after[f"/stage/{axis}/spring_force"]]
        )
        np.testing.assert_allclose(
            spring, params.spring_stiffness * sim.spring_deformation, atol=1e-9
        )


def test_combined_topic_has_one_message_per_stamp_with_both_axes(sim_bag, tmp_path):
    out = tmp_path / "out"
    replay(sim_bag, out)
    after = read_all(out)
    combined = after["/stage/external_force"]
    x = {stamp_ns(m): m.wrench.force.x for _, m in after["/stage/x/external_force"]}
    y = {stamp_ns(m): m.wrench.force.y for _, m in after["/stage/y/external_force"]}
    assert len(combined) == len(x)
    for _, msg in combined:
        s = stamp_ns(msg)
        assert msg.wrench.force.x == x[s] and msg.wrench.force.y == y[s]
        assert msg.wrench.force.z == 0.0 and msg.header.frame_id == "stage"


@pytest.mark.parametrize("observer", ["lfo", "smoother", "kalman_thesis", "lfo_thesis"])
def test_every_observer_replays_and_kalman_beats_the_spring_force(sim_bag, tmp_path, observer):
    report = replay(sim_bag, tmp_path / observer, observer=observer)
    spring_rms, estimate_rms, count = report.errors_against["x"]["applied"]
    assert count == 500 - 200  # the first 0.2 s (the observer's start-up) is left out
    if observer == "smoother":
        assert estimate_rms < 0.2 * spring_rms


def test_sqlite3_input_and_output(sim_bag, tmp_path):
    sqlite_out = tmp_path / "as_sqlite"
    replay(sim_bag, sqlite_out, storage="sqlite3")
    assert list(sqlite_out.glob("*.db3"))
    again = tmp_path / "from_sqlite"
    replay(sqlite_out, again)
    assert list(again.glob("*.mcap"))
    first, second = read_all(sqlite_out), read_all(again)
    assert [m.wrench.force.x for _, m in first["/stage/x/external_force"]] == [
        m.wrench.force.x for _, m in second["/stage/x/external_force"]
    ]


def test_replaying_a_replayed_bag_replaces_the_estimates(sim_bag, tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    replay(sim_bag, first, observer="lfo")
    report = replay(first, second, observer="kalman")
    assert set(report.replaced_topics) == ESTIMATE_TOPICS
    after = read_all(second)
    assert len(after["/stage/x/external_force"]) == len(after["/stage/x/joint_states"])


def test_existing_output_is_refused_unless_overwrite(sim_bag, tmp_path):
    out = tmp_path / "out"
    replay(sim_bag, out)
    with pytest.raises(BagError, match="exists; pass --overwrite"):
        replay(sim_bag, out)
    replay(sim_bag, out, observer="lfo", overwrite=True)
    assert not list(tmp_path.glob(".*"))  # no temporary or backup left behind
    with pytest.raises(BagError, match="is the input bag"):
        replay(sim_bag, sim_bag, overwrite=True)


def test_bad_samples_are_counted_and_get_outputs_that_repeat_the_last_good_one(
    tmp_path, params, epoch
):
    """A bad sample with a sane stamp repeats the last good estimate and spring force.

    A duplicate stamp gets no output: no output holds a NaN and every topic's stamps
    increase.
    """
    rows = [(epoch + k * 1_000_000, 0.0, 0.0, 0.0) for k in range(20)]
    rows[5] = (rows[5][0], float("nan"), 0.0, 0.0)  # NaN
    rows[8] = (rows[7][0], 0.0, 0.0, 0.0)  # duplicate stamp
    rows[11] = (rows[11][0], 0.0, 0.0, 0.0, None, [])  # no effort
    rows[14] = (rows[14][0], 0.0, math.inf, 0.0, ["a", "b"])  # wrong names (and an infinity)
    bag = write_joint_states(tmp_path / "bad", "x", rows, params.spring_stiffness)
    report = replay(bag, tmp_path / "out")
    assert report.axes["x"].rejected == {
        "not_finite": 1,
        "duplicate_stamp": 1,
        "missing_effort": 1,
        "wrong_names": 1,
    }
    out = read_all(tmp_path / "out")
    for topic in ("/stage/x/external_force", "/stage/x/spring_force", "/stage/external_force"):
        messages = [m for _, m in out[topic]]
        stamps = [stamp_ns(m) for m in messages]
        assert len(messages) == 19, topic  # all but the duplicate
        assert stamps == sorted(set(stamps))  # strictly increasing
        assert rows[8][0] == rows[7][0] and stamps.count(rows[7][0]) == 1
        assert all(math.isfinite(m.wrench.force.x) for m in messages)
    forces = {stamp_ns(m): m.wrench.force.x for _, m in out["/stage/x/external_force"]}
    assert forces[rows[5][0]] == forces[rows[4][0]]
    spring = {stamp_ns(m): m.wrench.force.x for _, m in out["/stage/x/spring_force"]}
    assert spring[rows[14][0]] == spring[rows[13][0]]
    assert "rejected: " in report.table() and "no output" in report.table()


def test_stamp_jumps_are_reported_and_later_samples_keep_their_order(tmp_path, params, epoch):
    hour = 3600 * 1_000_000_000
    rows = [(epoch + k * 1_000_000, 0.0, 0.0, 0.0) for k in range(10)]
    rows += [(epoch + hour + k * 1_000_000, 0.0, 0.0, 0.0) for k in range(10)]  # an hour later
    rows += [
        (epoch + k * 1_000_000 + 500_000, 0.0, 0.0, 0.0) for k in range(5)
    ]  # back to the start
    logged = [epoch + k * 1_000_000 for k in range(len(rows))]  # the recorder's clock ran on
    bag = write_joint_states(
        tmp_path / "jumps", "x", rows, params.spring_stiffness, log_times=logged
    )
    report = replay(bag, tmp_path / "out")
    table = report.table()
    assert "jump forward by 3599.991 s after joint state 9" in table
    assert (
        "jump back by 3600.0" in table
        and "5 joint states before the previous stamp have no output" in table
    )
    stamps = [stamp_ns(m) for _, m in read_all(tmp_path / "out")["/stage/x/external_force"]]
    assert len(stamps) == 20 and stamps == sorted(stamps)


def test_bag_without_joint_states_names_the_topics_present(tmp_path, sim_bag):
    from rfsea_ros.bag.writer import BagWriter

    path = tmp_path / "other"
    with BagWriter(path) as writer:
        writer.add_topic("/chatter", "std_msgs/msg/String")
        writer.write("/chatter", 1, writer.typestore.types["std_msgs/msg/String"](data="hi"))
    with pytest.raises(
        BagError,
        match=r"no joint states: no topic /stage/x/joint_states \(x\) or "
        r"/stage/y/joint_states \(y\).*/chatter",
    ):
        replay(path, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rfsea_ros.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_cli_replay_success_and_one_line_errors(sim_bag, tmp_path):
    ok = run_cli("replay", str(sim_bag), "-o", str(tmp_path / "out"), "--observer", "lfo", "-q")
    assert ok.returncode == 0, ok.stderr
    assert "observer lfo" in ok.stdout and "x vs applied" in ok.stdout
    assert max(len(line) for line in ok.stdout.splitlines() if str(tmp_path) not in line) <= 100
    for args, message in [
        (("replay", str(sim_bag), "-o", str(tmp_path / "out")), "exists; pass --overwrite"),
        (("replay", str(tmp_path / "missing"), "-o", str(tmp_path / "o2")), "input bag not found"),
        (
            (
                "replay",
                str(sim_bag),
                "-o",
                str(tmp_path / "o3"),
                "--params",
                str(tmp_path / "nope.yaml"),
            ),
            "parameter file not found",
        ),
        (
            (
                "replay",
                str(sim_bag),
                "-o",
                str(tmp_path / "o4"),
                "--observer",
                "lfo",
                "--force-bandwidth-hz",
                "5",
            ),
            "applies to kalman and smoother only",
        ),
        (
            (
                "replay",
                str(sim_bag),
                "-o",
                str(tmp_path / "o5"),
                "--cutoff-hz",
                "900",
                "--observer",
                "lfo",
            ),
            "Nyquist",
        ),
    ]:
        result = run_cli(*args)
        assert result.returncode == 1, (args, result.stderr)
        assert message in result.stderr
        assert "Traceback" not in result.stderr
        lines = [
            line
            for line in result.stderr.strip().splitlines()
            if not line.startswith(("reading:", "writing:"))
        ]  # progress lines
        assert len(lines) == 1, lines


def test_cli_replay_with_params_file(sim_bag, tmp_path):
    params_file = tmp_path / "p.yaml"
    params_file.write_text(
        "/**:\n  ros__parameters:\n    x: {load_mass: 30.0}\n    y: {load_mass: 30.0}\n"
    )
    ok = run_cli(
        "replay", str(sim_bag), "-o", str(tmp_path / "out"), "--params", str(params_file), "-q"
    )
    assert ok.returncode == 0, ok.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    x: {load_mas: 30.0}\n")
    result = run_cli("replay", str(sim_bag), "-o", str(tmp_path / "out2"), "--params", str(bad))
    assert result.returncode == 1 and "load_mas" in result.stderr


@pytest.mark.parametrize("make", ["empty_directory", "plain_file"])
def test_a_path_that_is_not_a_bag_is_a_one_line_error(tmp_path, make):
    path = tmp_path / "input"
    if make == "empty_directory":
        path.mkdir()
    else:
        path.write_text("not a bag")
    result = run_cli("replay", str(path), "-o", str(tmp_path / "out"), "-q")
    assert result.returncode == 1
    assert result.stderr.strip().startswith("rfsea replay: error: cannot read bag")
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr


def lab_bag(tmp_path, simulated, params, names):
    """The simulated x axis under a lab's own topic names."""
    from rfsea_ros.bag import BagWriter
    from rfsea_ros.messages import force_vector, make_joint_state, make_wrench_stamped

    sim = simulated["x"]
    path = tmp_path / "lab"
    with BagWriter(path) as writer:
        writer.add_topic(names["joint_states"], "sensor_msgs/msg/JointState")
        writer.add_topic(names["load_cell"], "geometry_msgs/msg/WrenchStamped")
        for k, stamp in enumerate((sim.stamps_ns + 1_767_225_600 * 1_000_000_000).tolist()):
            writer.write(
                names["joint_states"],
                stamp,
                make_joint_state(
                    writer.types,
                    "x",
                    stamp,
                    float(sim.motor_angle[k]),
                    float(sim.spring_deformation[k]),
                    float(sim.motor_torque[k]),
                    params.spring_stiffness,
                    array=lambda v: np.asarray(v, float),
                ),
            )
            writer.write(
                names["load_cell"],
                stamp,
                make_wrench_stamped(
                    writer.types, stamp, force_vector("x", float(sim.load_cell[k]))
                ),
            )
    return path


def test_a_labs_topic_names_are_mapped(tmp_path, simulated, params, sim_bag):
    names = {
        "joint_states": "/robot/rfsea_x/joint_states",
        "load_cell": "/robot/rfsea_x/force_sensor",
    }
    bag = lab_bag(tmp_path, simulated, params, names)
    refused = run_cli("replay", str(bag), "-o", str(tmp_path / "refused"))
    assert refused.returncode == 1
    assert "JointState topics in the bag: /robot/rfsea_x/joint_states" in refused.stderr
    assert "--joint-states AXIS=TOPIC" in refused.stderr
    ok = run_cli(
        "replay",
        str(bag),
        "-o",
        str(tmp_path / "out"),
        "--namespace",
        "/robot/stage",
        "--joint-states",
        f"x={names['joint_states']}",
        "--load-cell",
        f"x={names['load_cell']}",
    )
    assert ok.returncode == 0, ok.stderr
    assert "x vs load cell" in ok.stdout
    out = read_all(tmp_path / "out")
    assert {
        "/robot/stage/x/external_force",
        "/robot/stage/x/spring_force",
        "/robot/stage/external_force",
    } <= set(out)
    mapped = [m.wrench.force.x for _, m in out["/robot/stage/x/external_force"]]
    replay(sim_bag, tmp_path / "contract")
    reference = [
        m.wrench.force.x for _, m in read_all(tmp_path / "contract")["/stage/x/external_force"]
    ]
    np.testing.assert_array_equal(mapped, reference)


def test_bad_topic_mappings_are_one_line_errors(sim_bag, tmp_path):
    for args, message in (
        (("--joint-states", "x/robot/js"), "takes AXIS=TOPIC"),
        (("--joint-states", "z=/robot/js"), "unknown axis z"),
        (("--namespace", "robot"), "absolute topic name"),
    ):
        result = run_cli("replay", str(sim_bag), "-o", str(tmp_path / "out"), *args)
        assert result.returncode == 1 and message in result.stderr, result.stderr
        assert len(result.stderr.strip().splitlines()) == 1
