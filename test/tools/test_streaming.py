"""rfsea replay in bounded memory: chunked streaming equals the core's batch ``run``.

The replay reads a bag once into column files, feeds the observers chunk by
chunk and keeps the smoother's forward pass on disk.  The reference here is
independent of all of that: the bag read back with plain rosbags
(test/tools/bagread.py) into numpy arrays and the core's ``run`` over them.
Chunks are made tiny (7 records) so that every boundary case is crossed many
times on small bags.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import rfsea_core
import rfsea_ros.bag.spool as spool
from rfsea_core.scenarios import scenario
from rfsea_ros.bag.replayer import nominal_interval_of_chunks, replay
from rfsea_ros.bag.simulated import write_simulation_bag
from test.tools.bagread import read_all, stamp_ns

BAGS = Path(__file__).resolve().parents[2] / "bags"


@pytest.fixture()
def tiny_chunks(monkeypatch):
    monkeypatch.setattr(spool, "CHUNK", 7)


def joint_arrays(bag: Path, axis: str) -> dict[str, np.ndarray]:
    """The joint states of an axis as arrays, read with plain rosbags."""
    messages = [m for _, m in read_all(bag)[f"/stage/{axis}/joint_states"]]
    return {
        "stamps": np.array([stamp_ns(m) for m in messages], dtype=np.int64),
        "motor_angle": np.array([m.position[0] for m in messages]),
        "spring_deformation": np.array([m.position[1] for m in messages]),
        "motor_torque": np.array([m.effort[0] for m in messages]),
    }


def replayed(out: Path, topic: str, axis: str) -> tuple[list[int], np.ndarray]:
    messages = [m for _, m in read_all(out)[topic]]
    return [stamp_ns(m) for m in messages], np.array(
        [getattr(m.wrench.force, axis) for m in messages]
    )


def batch(observer: str, columns: dict[str, np.ndarray], dt: float = 1e-3) -> np.ndarray:
    params = rfsea_core.ActuatorParams()
    return rfsea_core.make_observer(observer, params, dt).run(
        columns["motor_angle"],
        columns["spring_deformation"],
        columns["motor_torque"],
        stamps_ns=columns["stamps"],
    )


@pytest.mark.parametrize(
    ("bag", "observer"),
    [
        ("thesis_drive", "kalman"),
        ("fast_push", "kalman"),
        ("fast_push", "lfo"),
        ("thesis_drive", "smoother"),
        ("thesis_drive", "fixed_lag"),
    ],
)
def test_streaming_replay_of_the_example_bags_equals_the_core_batch_run(
    tiny_chunks, tmp_path, bag, observer
):
    """Exactly equal (the same arithmetic in the same order), at 1 kHz as bags/README says."""
    columns = joint_arrays(BAGS / bag, "x")
    out = tmp_path / "out"
    replay(BAGS / bag, out, observer=observer)
    stamps, estimates = replayed(out, "/stage/x/external_force", "x")
    assert stamps == columns["stamps"].tolist()
    np.testing.assert_array_equal(estimates, batch(observer, columns))
    _, spring = replayed(out, "/stage/x/spring_force", "x")
    np.testing.assert_array_equal(
        spring, rfsea_core.ActuatorParams().spring_stiffness * columns["spring_deformation"]
    )


@pytest.mark.parametrize("observer", ["smoother", "fixed_lag"])
def test_streaming_smoother_over_restarts_gaps_and_an_outlier_equals_the_in_memory_one(
    tiny_chunks, tmp_path, observer
):
    """The covariances on disk (not settled after a restart, a bridged gap, an outlier) too.

    The fixed-lag smoother's estimates, completed up to its lag after their
    samples and across chunks, land on the right samples too.  Two axes, so
    the combined topic is checked as well: each of its messages carries both
    axes' smoothed estimates at its stamp.
    """
    params = rfsea_core.ActuatorParams()
    sc = scenario("fast_push")
    full = {
        axis: rfsea_core.simulate(
            params,
            900,
            1e-3,
            motor_torque=0.0,
            external_force=sc.external_force,
            substeps=1,
            seed=i,
        )
        for i, axis in enumerate("xy")
    }
    keep = np.ones(900, dtype=bool)
    keep[300:305] = False  # 5 lost samples: a gap the observer bridges
    keep[600:890] = False  # 290 ms lost, longer than reset_after_s: the observer restarts
    results = {
        axis: r._replace(**{name: getattr(r, name)[keep] for name in r._fields})
        for axis, r in full.items()
    }
    spiked = results["x"].spring_deformation.copy()
    spiked[100] += 5e-3  # one corrupt reading: the gate refuses it
    results["x"] = results["x"]._replace(spring_deformation=spiked)
    bag = write_simulation_bag(tmp_path / "gappy", results, {"x": params, "y": params})
    out = tmp_path / "out"
    report = replay(bag, out, observer=observer)
    assert report.axes["x"].rejected == {"outlier": 1}
    assert any("jump forward" in line for line in report.axes["x"].jumps)
    expected = {}
    for axis in "xy":
        columns = joint_arrays(bag, axis)
        stamps, estimates = replayed(out, f"/stage/{axis}/external_force", axis)
        assert stamps == columns["stamps"].tolist()
        expected[axis] = dict(zip(stamps, batch(observer, columns)))
        np.testing.assert_array_equal(estimates, list(expected[axis].values()))
    combined = [m for _, m in read_all(out)["/stage/external_force"]]
    assert len(combined) == keep.sum()
    for msg in combined:
        assert msg.wrench.force.x == expected["x"][stamp_ns(msg)]
        assert msg.wrench.force.y == expected["y"][stamp_ns(msg)]


@pytest.mark.parametrize("n", [2, 3, 10, 1001, 5000])
def test_nominal_interval_of_chunks_is_numpys_median_of_the_intervals(n):
    rng = np.random.default_rng(n)
    steps = rng.choice([999_400, 999_900, 1_000_000, 1_000_500, 1_001_499, 1_500_000, 7], n - 1)
    steps = steps + rng.integers(0, 3, n - 1)
    stamps = 1_767_225_600 * 10**9 + np.concatenate([[0], np.cumsum(steps)])
    cuts = np.sort(rng.choice(np.arange(1, n), size=min(n - 1, 6), replace=False))
    chunks = np.split(stamps, cuts)
    expected = max(round(float(np.median(np.diff(stamps))) / 1000.0), 1) * 1e-6
    assert nominal_interval_of_chunks(lambda: iter(chunks)) == expected


def test_a_half_microsecond_median_rounds_as_numpy_then_python_round(tmp_path):
    """Two middle intervals 1000 ns apart: the mean lands on .5 us, rounded half to even."""
    stamps = np.cumsum([0, 1_000_000, 1_001_000, 1_000_000, 1_001_000])
    expected = max(round(float(np.median(np.diff(stamps))) / 1000.0), 1) * 1e-6
    assert nominal_interval_of_chunks(lambda: iter([stamps[:2], stamps[2:]])) == expected
