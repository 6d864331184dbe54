"""rfsea report: figures, summary numbers against an independent reading, bounded state, errors."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import rfsea_core
from rfsea_core.evaluation import SETTLE_S
from rfsea_core.scenarios import scenario
from rfsea_ros.bag.errors import BagError
from rfsea_ros.bag.replayer import replay
from rfsea_ros.bag.simulated import write_simulation_bag
from rfsea_ros.bag.writer import BagWriter
from rfsea_ros.cli.report import report
from rfsea_ros.contract import joint_states_topic
from rfsea_ros.messages import force_vector, make_joint_state, make_wrench_stamped
from test.tools.bagread import read_all, stamp_ns
from test.tools.conftest import DT

PNG = b"\x89PNG\r\n\x1a\n"


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rfsea_ros.cli", *args], capture_output=True, text=True, timeout=300
    )


def by_stamp(messages, axis):
    return {stamp_ns(m): getattr(m.wrench.force, axis) for _, m in messages}


def independent_errors(bag, axis, estimate_topic, reference_topic):
    """(rms, mean, peak, count) of estimate - reference after SETTLE_S, from the whole bag."""
    everything = read_all(bag)
    joints = sorted(stamp_ns(m) for _, m in everything[f"/stage/{axis}/joint_states"])
    estimate = by_stamp(everything[estimate_topic], axis)
    reference = by_stamp(everything[reference_topic], axis)
    start = joints[0] + int(SETTLE_S * 1e9)
    error = np.array(
        [
            estimate[s] - reference[s]
            for s in joints
            if s >= start and s in estimate and s in reference
        ]
    )
    return np.sqrt(np.mean(error**2)), error.mean(), np.abs(error).max(), error.size


def test_the_summary_numbers_are_those_of_the_whole_bag_read_at_once(sim_bag, tmp_path):
    replayed = tmp_path / "replayed"
    replay(sim_bag, replayed)
    result = report(replayed, tmp_path / "report")
    for axis in "xy":
        for kind, topic in (
            ("estimate", f"/stage/{axis}/external_force"),
            ("spring", f"/stage/{axis}/spring_force"),
        ):
            rms, mean, peak, count = independent_errors(
                replayed, axis, topic, f"/stage/{axis}/load_cell"
            )
            got = result.error(axis, kind)
            assert got.samples == count == 300
            assert got.rms == pytest.approx(rms, rel=1e-12)
            assert got.mean == pytest.approx(mean, rel=1e-9, abs=1e-12)
            assert got.peak == pytest.approx(peak, rel=1e-12)
    summary = (tmp_path / "report" / "summary.md").read_text()
    x = result.error("x", "estimate")
    assert f"| x | estimate | {x.rms:.3f} | {x.mean:.3f} | {x.peak:.3f} |" in summary
    assert "reference: load cell (/stage/x/load_cell)" in summary
    for name in ("forces_x.png", "forces_y.png", "gap_x.png", "gap_y.png", "lag.png"):
        data = (tmp_path / "report" / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000, name
    assert set(result.files) == {p.name for p in (tmp_path / "report").iterdir()}


def write_delayed_bag(path, delay_samples, n=3000):
    """A 1 kHz bag whose estimate is the load cell's force ``delay_samples`` late.

    The joint states carry that force as their spring deformation, without delay.
    """
    rng = np.random.default_rng(5)
    t = np.arange(n + 100) * DT
    force = sum(
        rng.normal(0.0, 10.0) * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
        for f in (0.7, 1.9, 3.1, 5.3)
    )
    params = rfsea_core.ActuatorParams()
    with BagWriter(path) as writer:
        types = writer.types
        writer.add_topic(joint_states_topic("x"), "sensor_msgs/msg/JointState")
        for topic in ("/stage/x/load_cell", "/stage/x/external_force"):
            writer.add_topic(topic, "geometry_msgs/msg/WrenchStamped")
        for k in range(n):
            stamp = 10**18 + k * 1_000_000
            i = k + 50  # room for the shifts
            js = make_joint_state(
                types,
                "x",
                stamp,
                0.0,
                force[i] / params.spring_stiffness,
                0.0,
                params.spring_stiffness,
                array=lambda v: np.asarray(v, dtype=np.float64),
            )
            writer.write(joint_states_topic("x"), stamp, js)
            writer.write(
                "/stage/x/load_cell",
                stamp,
                make_wrench_stamped(types, stamp, force_vector("x", force[i])),
            )
            writer.write(
                "/stage/x/external_force",
                stamp,
                make_wrench_stamped(types, stamp, force_vector("x", force[i - delay_samples])),
            )
    return path


def test_the_lag_is_the_cross_correlation_peak(tmp_path):
    bag = write_delayed_bag(tmp_path / "delayed", delay_samples=7)
    result = report(bag, tmp_path / "report")
    lags = result.axes["x"].lags()
    assert lags["estimate"].lag_samples == pytest.approx(7.0, abs=0.2)
    assert lags["estimate"].correlation == pytest.approx(1.0, abs=1e-6)
    # the joint states carry the force as their spring deformation: no lag there
    assert lags["spring"].lag_samples == pytest.approx(0.0, abs=0.2)
    assert "| x | estimate |" in (tmp_path / "report" / "summary.md").read_text()
    assert "| 7.0 |" in (tmp_path / "report" / "summary.md").read_text()


def test_the_spring_force_gap_is_the_loads_reaction(tmp_path, params):
    """Eq. (12) on the simulated fast push: the gap is mostly Ml a, and Bl v + Ml a explains it."""
    sim = scenario("fast_push").run(params, DT)
    bag = write_simulation_bag(tmp_path / "fast", {"x": sim}, {"x": params})
    result = report(bag, tmp_path / "report")
    axis = result.axes["x"]
    gap, left = axis.gap.summary().rms, axis.gap_left.summary().rms
    assert gap > 10.0  # the spring force is far off in a fast, motor-driven push
    assert left < 0.25 * gap
    assert axis.inertia_term.summary().rms > 3 * axis.damping_term.summary().rms
    assert "no estimates in the bag" in (tmp_path / "report" / "summary.md").read_text()


def test_a_long_stream_keeps_bounded_state(sim_bag, tmp_path):
    """Few plot buckets: the 500-sample axes are decimated to at most 2 * bins buckets."""
    replayed = tmp_path / "replayed"
    replay(sim_bag, replayed)
    result = report(replayed, tmp_path / "report", bins=20)
    for axis in result.axes.values():
        assert axis.rows == 500
        assert axis.decimator.buckets <= 40 and axis.decimator.width >= 500 / 40
        low = axis.decimator.envelope()[1]
        assert low.shape[0] == axis.decimator.buckets


def test_a_bag_without_load_cell_uses_the_applied_force_or_says_there_is_none(tmp_path, params):
    sim = scenario("thesis_drive").run(params, DT)
    bag = write_simulation_bag(tmp_path / "sim", {"x": sim}, {"x": params})
    only_joints = tmp_path / "joints"
    everything = read_all(bag)
    with BagWriter(only_joints) as writer:
        writer.add_topic(joint_states_topic("x"), "sensor_msgs/msg/JointState")
        for log_time, msg in everything[joint_states_topic("x")]:
            writer.write(joint_states_topic("x"), log_time, msg)
    result = report(only_joints, tmp_path / "report")
    summary = (tmp_path / "report" / "summary.md").read_text()
    assert "no load cell" in summary and "no estimates in the bag" in summary
    assert result.files == ["forces_x.png", "summary.md"]
    assert not result.axes["x"].has_reference


@pytest.mark.parametrize(
    "where, message",
    [
        ("missing", "input bag not found"),
        ("inside", "lies inside the input bag"),
        ("is", "is the input bag"),
    ],
)
def test_bad_paths_are_refused_and_write_nothing(sim_bag, tmp_path, where, message):
    bag = tmp_path / "nope" if where == "missing" else sim_bag
    output = {"missing": tmp_path / "out", "inside": sim_bag / "report", "is": sim_bag}[where]
    before = sorted(p.name for p in sim_bag.iterdir())
    with pytest.raises(BagError, match=message):
        report(bag, output)
    assert sorted(p.name for p in sim_bag.iterdir()) == before
    assert not (tmp_path / "out").exists()


def test_the_command_line_says_it_in_one_line(sim_bag, tmp_path):
    result = run_cli("report", str(sim_bag), "-o", str(sim_bag / "report"), "-q")
    assert result.returncode == 1
    assert "lies inside the input bag" in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    ok = run_cli("report", str(sim_bag), "-o", str(tmp_path / "out"), "-q")
    assert ok.returncode == 0 and "summary.md" in ok.stdout


def test_an_existing_report_is_replaced_only_with_overwrite(sim_bag, tmp_path):
    out = tmp_path / "report"
    report(sim_bag, out)
    with pytest.raises(BagError, match="pass --overwrite"):
        report(sim_bag, out)
    report(sim_bag, out, overwrite=True)
    (out / "notes.txt").write_text("mine")
    with pytest.raises(BagError, match="other files than a report's"):
        report(sim_bag, out, overwrite=True)
    assert (out / "notes.txt").read_text() == "mine"


def test_a_bag_without_joint_states_is_a_one_line_error(tmp_path):
    bag = tmp_path / "empty"
    with BagWriter(bag) as writer:
        writer.add_topic("/other", "geometry_msgs/msg/WrenchStamped")
        writer.write("/other", 1, make_wrench_stamped(writer.types, 1, (0.0, 0.0, 0.0)))
    with pytest.raises(BagError, match="no joint states"):
        report(bag, tmp_path / "report")
    assert not (tmp_path / "report").exists()


def test_smoothed_estimates_logged_their_lag_later_are_joined_by_stamp(tmp_path):
    """As force_estimator records them: stamped with the sample, logged 80 ms later."""
    n, lag_ns = 1500, 80_000_000
    bag = tmp_path / "live"
    t = np.arange(n) * DT
    force = 30.0 * np.sin(2 * np.pi * 1.1 * t)
    smoothed = force + 0.05 * np.cos(2 * np.pi * 7.0 * t)
    params = rfsea_core.ActuatorParams()
    with BagWriter(bag) as writer:
        types = writer.types
        writer.add_topic(joint_states_topic("x"), "sensor_msgs/msg/JointState")
        for topic in ("/stage/x/load_cell", "/stage/x/external_force_smoothed"):
            writer.add_topic(topic, "geometry_msgs/msg/WrenchStamped")
        for k in range(n):
            stamp = 10**18 + k * 1_000_000
            js = make_joint_state(
                types,
                "x",
                stamp,
                0.0,
                force[k] / params.spring_stiffness,
                0.0,
                params.spring_stiffness,
                array=lambda v: np.asarray(v, dtype=np.float64),
            )
            writer.write(joint_states_topic("x"), stamp, js)
            writer.write(
                "/stage/x/load_cell",
                stamp,
                make_wrench_stamped(types, stamp, force_vector("x", force[k])),
            )
            late = stamp - lag_ns  # the smoothed estimate of a sample 80 ms back arrives now
            if late >= 10**18:
                j = (late - 10**18) // 1_000_000
                writer.write(
                    "/stage/x/external_force_smoothed",
                    stamp,
                    make_wrench_stamped(types, late, force_vector("x", smoothed[j])),
                )
    result = report(bag, tmp_path / "report")
    got = result.error("x", "smoothed")
    error = (smoothed - force)[int(SETTLE_S / DT) : n - 80]
    assert got.samples == error.size
    assert got.rms == pytest.approx(np.sqrt(np.mean(error**2)), rel=1e-9)
    assert result.axes["x"].lags()["smoothed"].lag_samples == pytest.approx(0.0, abs=0.2)
    assert "forces_x.png" in result.files


def test_a_truncated_data_file_is_a_one_line_error(sim_bag, tmp_path):
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(sim_bag, broken)
    [data] = list(broken.glob("*.mcap"))
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    result = run_cli("report", str(broken), "-o", str(tmp_path / "out"), "-q")
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()
