"""Online replay equals offline replay: bag_player -> force_estimator over DDS, and rfsea replay.

The same two-axis bag goes through the live graph (``bag_player`` and
``force_estimator`` as separate processes, real Fast DDS, the default
observer) and through ``rfsea replay``; both must give the same estimate
per stamp, to round-off, on both axes.

What the equality covers: every stamp from the first sample on, up to the
first joint state whose estimate the test's probe did not receive (a
best-effort graph may drop one; after a drop, the live observer has seen a
gap the offline one has not, and the two legitimately part).  Playback at a
quarter of the recorded pace (250 Hz per axis) makes drops rare, so the
comparison normally covers the whole bag; it must cover at least the first
``MIN_COVERED`` samples, the start-up transient and the settled filter.
Both paths run the core's streaming observer over the same CDR bytes; the
only difference allowed is floating-point round-off (none is expected).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped

import rfsea_core
from rfsea_core.scenarios import scenario
from rfsea_ros.bag.replayer import replay
from rfsea_ros.bag.simulated import write_simulation_bag
from test.ros.conftest import wait_for
from test.ros.probes import Probe, stamp_ns
from test.tools.bagread import read_all

SAMPLES = 800
MIN_COVERED = 400


def start(module: str, *ros_args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", module, "--ros-args", "--log-level", "warn", *ros_args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


@pytest.fixture()
def two_axis_bag(tmp_path):
    params = rfsea_core.ActuatorParams()
    sc = scenario("thesis_drive")
    results = {
        axis: rfsea_core.simulate(
            params,
            SAMPLES,
            1e-3,
            motor_torque=lambda t: params.torque_constant * sc.motor_current(t),
            external_force=sc.external_force,
            seed=i,
        )
        for i, axis in enumerate("xy")
    }
    return write_simulation_bag(tmp_path / "bag", results, {"x": params, "y": params})


def test_live_graph_and_rfsea_replay_give_the_same_estimates_per_stamp(
    ros_context, graph, two_axis_bag, tmp_path
):
    offline_bag = tmp_path / "offline"
    replay(two_axis_bag, offline_bag)
    offline = read_all(offline_bag)
    topics = {axis: f"/stage/{axis}/external_force" for axis in "xy"}
    probe = graph.add(Probe("online_offline_probe"))
    for topic in topics.values():
        probe.record(topic, WrenchStamped, depth=4 * SAMPLES)
    estimator = start("rfsea_ros.nodes.force_estimator", "-p", "axes:=['x', 'y']")
    player = None
    try:
        for topic in topics.values():
            wait_for(lambda: probe.count_publishers(topic) >= 1, 30, f"a publisher of {topic}")
        player = start(
            "rfsea_ros.nodes.bag_player",
            "-p",
            f"bag:={two_axis_bag}",
            "-p",
            "rate:=0.25",
            "-p",
            "publish_clock:=false",
            "-p",
            "topics:=[/stage/x/joint_states,/stage/y/joint_states]",
            "-p",
            "wait_for_subscribers:=1",
        )
        out, _ = player.communicate(timeout=120)
        assert player.returncode == 0, out
        last_stamp = stamp_ns(offline[topics["x"]][-1][1])

        def arrived(topic: str) -> bool:
            return any(stamp_ns(m) == last_stamp for m in probe.get(topic))

        try:
            wait_for(lambda: all(arrived(t) for t in topics.values()), 20, "the last estimates")
        except AssertionError:
            pass  # the last sample was dropped: the comparison below stops before the drop
    finally:
        for process in (player, estimator):
            if process is not None and process.poll() is None:
                process.terminate()
                process.communicate(timeout=30)
    for axis, topic in topics.items():
        expected = [(stamp_ns(m), getattr(m.wrench.force, axis)) for _, m in offline[topic]]
        live = {stamp_ns(m): getattr(m.wrench.force, axis) for m in probe.get(topic)}
        covered = 0
        while covered < len(expected) and expected[covered][0] in live:
            covered += 1
        assert covered >= MIN_COVERED, f"{axis}: the live path lost sample {covered} already"
        stamps = [stamp for stamp, _ in expected[:covered]]
        np.testing.assert_allclose(
            [live[s] for s in stamps],
            [value for _, value in expected[:covered]],
            rtol=1e-12,
            atol=1e-9,
            err_msg=f"axis {axis}, {covered} of {len(expected)} stamps compared",
        )
        print(f"axis {axis}: {covered} of {len(expected)} stamps compared")
