"""force_estimator's fixed-lag smoother over real DDS: /stage/<a>/external_force_smoothed."""

from __future__ import annotations

import time

import numpy as np
from geometry_msgs.msg import WrenchStamped

import rfsea_core
from test.ros.conftest import wait_for
from test.ros.probes import stamp_ns
from test.ros.test_force_estimator import (
    DT,
    EPOCH,
    PARAMS,
    joint_state,
    publish_all,
    set_parameters,
    simulated,
    start_estimator,
)

SMOOTHED = "/stage/x/external_force_smoothed"


def messages_of(sim, keep=None):
    stamps = EPOCH + sim.stamps_ns
    rows = zip(stamps, sim.motor_angle, sim.spring_deformation, sim.motor_torque)
    return stamps, [
        joint_state("x", int(s), a, x, t)
        for k, (s, a, x, t) in enumerate(rows)
        if keep is None or keep[k]
    ]


def test_smoothed_estimates_are_the_core_smoother_stamped_with_the_sample_they_estimate(graph):
    estimator, probe, publisher = start_estimator(graph, smoother_lag_s=0.05)
    probe.record(SMOOTHED, WrenchStamped)
    sim = simulated(700)
    keep = np.ones(700, dtype=bool)
    keep[300:330] = False  # a run of lost samples
    stamps, messages = messages_of(sim, keep)
    stamps = stamps[keep]
    publish_all(publisher, messages)
    lag = 50
    wait_for(lambda: probe.count(SMOOTHED) == len(stamps) - lag, 20, "the smoothed estimates")
    wait_for(lambda: probe.count("/stage/x/external_force") == len(stamps), 20, "the estimates")
    time.sleep(0.2)
    smoothed = probe.get(SMOOTHED)
    assert len(smoothed) == len(stamps) - lag  # the last lag samples wait for their future
    assert [stamp_ns(m) for m in smoothed] == stamps[:-lag].tolist()
    args = (sim.motor_angle[keep], sim.spring_deformation[keep], sim.motor_torque[keep])
    expected = rfsea_core.make_observer("fixed_lag", PARAMS, DT, lag_s=0.05).run(
        *args, stamps_ns=stamps
    )
    got = np.array([m.wrench.force.x for m in smoothed])
    np.testing.assert_allclose(got, expected[:-lag], rtol=0, atol=1e-9)
    # the causal estimate beside it is unchanged: the Kalman observer's
    causal = np.array([m.wrench.force.x for m in probe.get("/stage/x/external_force")])
    kalman = rfsea_core.make_observer("kalman", PARAMS, DT).run(*args, stamps_ns=stamps)
    np.testing.assert_allclose(causal, kalman, rtol=0, atol=1e-9)
    truth = sim.external_force[keep][200:-lag]
    assert np.sqrt(np.mean((got[200:] - truth) ** 2)) < 0.5 * np.sqrt(
        np.mean((causal[200:-lag] - truth) ** 2)
    )


def test_the_smoother_is_off_by_default_and_switched_at_run_time(graph):
    estimator, probe, publisher = start_estimator(graph)
    probe.record(SMOOTHED, WrenchStamped)
    stamps, messages = messages_of(simulated(900))
    publish_all(publisher, messages[:400])
    wait_for(lambda: probe.count("/stage/x/external_force") == 400, 20, "estimates, off")
    assert probe.count(SMOOTHED) == 0 and estimator.estimations["x"].smoother is None
    for name, value, reason in (
        ("smoother_lag_s", -0.1, "smoother_lag_s"),
        ("smoother_lag_s", 5.0, "at most"),
    ):
        [result] = set_parameters(probe, [(name, value)])
        assert not result.successful and reason in result.reason
    lfo, refused = set_parameters(probe, [("observer", "lfo"), ("smoother_lag_s", 0.02)])
    assert lfo.successful and not refused.successful
    assert "needs a Kalman observer" in refused.reason
    back, on = set_parameters(probe, [("observer", "kalman"), ("smoother_lag_s", 0.02)])
    assert back.successful and on.successful
    publish_all(publisher, messages[400:])
    wait_for(lambda: probe.count("/stage/x/external_force") == 900, 20, "estimates, on")
    wait_for(lambda: probe.count(SMOOTHED) >= 900 - 400 - 20, 20, "smoothed estimates")
    got = [stamp_ns(m) for m in probe.get(SMOOTHED)]
    assert got == sorted(set(got)) and got[-1] == int(stamps[900 - 21])
    assert got[0] > int(stamps[399 - 20])  # warmed on the kept samples, nothing published twice


def test_the_driver_publishes_the_smoothed_force_from_its_sampling_loop(graph):
    """actuator_driver shares the axis estimation: its in-loop observer smooths as well."""
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from rfsea_ros.nodes.actuator_driver import ActuatorDriver
    from rfsea_ros.nodes.sim_plant import SimPlant
    from test.ros.probes import Probe

    probe = graph.add(Probe())
    for topic in ("/stage/x/external_force", SMOOTHED):
        probe.record(topic, WrenchStamped, depth=5000)
    probe.record("/stage/x/joint_states", JointState, depth=5000)
    graph.add(
        SimPlant(
            parameter_overrides=[Parameter("axes", value=["x"]), Parameter("rate_hz", value=200.0)]
        )
    )
    graph.add(
        ActuatorDriver(
            axis="x",
            node_name="actuator_driver_x",
            parameter_overrides=[
                Parameter("observer", value="kalman"),
                Parameter("sample_interval_s", value=0.005),
                Parameter("smoother_lag_s", value=0.05),
                Parameter("autostart", value=True),
            ],
        )
    )
    wait_for(lambda: probe.count(SMOOTHED) > 100, 30, "smoothed estimates from the driver")
    time.sleep(0.2)
    # the smoothed first: each was published after the causal estimate 10 samples on
    smoothed = [(stamp_ns(m), m.wrench.force.x) for m in probe.get(SMOOTHED)]
    causal = {stamp_ns(m): m.wrench.force.x for m in probe.get("/stage/x/external_force")}
    joints = {stamp_ns(m) for m in probe.get("/stage/x/joint_states")}
    stamps = [s for s, _ in smoothed]
    assert stamps == sorted(set(stamps))
    assert set(stamps) <= joints and set(stamps) <= set(causal)
    assert all(np.isfinite(v) for _, v in smoothed)
    # each smoothed estimate is published with the causal estimate 10 accepted samples later
    later = sorted(causal)
    assert later.index(stamps[-1]) <= len(later) - 1 - 10
