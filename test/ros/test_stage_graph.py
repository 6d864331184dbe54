"""The simulated stage as a running graph: the topic contract.

Names, types, frames, stamps, units.
"""

from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState

import rfsea_core
from rfsea_ros.nodes.stage import build_stage
from test.ros.conftest import wait_for
from test.ros.probes import Probe, stamp_ns

RATE = 250.0
PARAMS = rfsea_core.ActuatorParams()
CONTRACT = {
    "/stage/x/joint_states": "sensor_msgs/msg/JointState",
    "/stage/y/joint_states": "sensor_msgs/msg/JointState",
    "/stage/x/torque_command": "std_msgs/msg/Float64",
    "/stage/y/torque_command": "std_msgs/msg/Float64",
    "/stage/x/external_force": "geometry_msgs/msg/WrenchStamped",
    "/stage/y/external_force": "geometry_msgs/msg/WrenchStamped",
    "/stage/x/spring_force": "geometry_msgs/msg/WrenchStamped",
    "/stage/y/spring_force": "geometry_msgs/msg/WrenchStamped",
    "/stage/external_force": "geometry_msgs/msg/WrenchStamped",
    "/stage/x/load_cell": "geometry_msgs/msg/WrenchStamped",
    "/stage/y/load_cell": "geometry_msgs/msg/WrenchStamped",
    "/stage/applied_force": "geometry_msgs/msg/WrenchStamped",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


def test_running_stage_keeps_the_topic_contract(graph):
    values = {
        "axes": ["x", "y"],
        "rate_hz": RATE,
        "profile": "thesis",
        "profile_period_s": 0.0,
        "observer": "kalman",
        "drive": True,
    }
    probe = Probe()
    for axis in "xy":
        probe.record(f"/stage/{axis}/joint_states", JointState)
        for kind in ("external_force", "spring_force", "load_cell"):
            probe.record(f"/stage/{axis}/{kind}", WrenchStamped)
    probe.record("/stage/external_force", WrenchStamped)
    probe.record("/diagnostics", DiagnosticArray)
    graph.add(probe)
    stage = build_stage(values)
    for node in stage.nodes:
        graph.add(node)
    wait_for(lambda: probe.count("/stage/y/external_force") > 1.5 * RATE, 30, "1.5 s of estimates")
    time.sleep(0.3)

    topics = dict((name, types) for name, types in probe.get_topic_names_and_types())
    for name, msgtype in CONTRACT.items():
        assert name in topics, f"{name} missing from the graph"
        assert msgtype in topics[name], f"{name} has types {topics[name]}"

    snapshot = {
        topic: probe.get(topic) for topic in list(probe.messages)
    }  # outputs first, then inputs
    snapshot.update(
        {f"/stage/{a}/joint_states": probe.get(f"/stage/{a}/joint_states") for a in "xy"}
    )
    for axis, other in (("x", "y"), ("y", "x")):
        joints = snapshot[f"/stage/{axis}/joint_states"]
        stamps = np.array([stamp_ns(m) for m in joints])
        assert np.all(np.diff(stamps) > 0)
        assert np.median(np.diff(stamps)) == round(1e9 / RATE)
        for m in joints:
            assert list(m.name) == [f"{axis}_motor", f"{axis}_spring"]
            assert len(m.position) == 2 and len(m.effort) == 2
            assert m.effort[1] == PARAMS.spring_stiffness * m.position[1]  # N = N/m * m
        by_stamp = {stamp_ns(m): m for m in joints}
        # the motor angle is whole encoder counts: 2 pi / 20000 rad
        counts = np.array([m.position[0] for m in joints]) / PARAMS.motor_angle_quantum
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
        for kind in ("external_force", "spring_force"):
            outputs = snapshot[f"/stage/{axis}/{kind}"]
            assert outputs
            for m in outputs:
                assert m.header.frame_id == "stage"
                assert stamp_ns(m) in by_stamp, "an output whose stamp is no joint state's"
                assert getattr(m.wrench.force, other) == 0.0 and m.wrench.force.z == 0.0
        spring = {
            stamp_ns(m): m.wrench.force.x if axis == "x" else m.wrench.force.y
            for m in snapshot[f"/stage/{axis}/spring_force"]
        }
        for s, value in spring.items():
            assert value == by_stamp[s].effort[1]
        # live physics: the estimate follows the load cell, the spring force does not
        truth = {
            stamp_ns(m): getattr(m.wrench.force, axis) for m in snapshot[f"/stage/{axis}/load_cell"]
        }
        estimate = {
            stamp_ns(m): getattr(m.wrench.force, axis)
            for m in snapshot[f"/stage/{axis}/external_force"]
        }
        common = sorted(set(truth) & set(estimate) & set(spring))[int(0.5 * RATE) :]
        assert len(common) > 0.5 * RATE
        est_err = np.sqrt(np.mean([(estimate[s] - truth[s]) ** 2 for s in common]))
        spring_err = np.sqrt(np.mean([(spring[s] - truth[s]) ** 2 for s in common]))
        assert est_err < 2.0 and spring_err > 5 * est_err, (est_err, spring_err)

    x = {stamp_ns(m): m.wrench.force.x for m in probe.get("/stage/x/external_force")}
    y = {stamp_ns(m): m.wrench.force.y for m in probe.get("/stage/y/external_force")}
    combined = snapshot["/stage/external_force"]
    assert len(combined) > RATE
    for m in combined:
        s = stamp_ns(m)
        assert m.header.frame_id == "stage" and m.wrench.force.z == 0.0
        assert m.wrench.force.x == x[s] and m.wrench.force.y == y[s]

    # in one process the plant hands every reading to its driver, which estimates every one of them
    for driver in stage.drivers:
        stats = driver.estimation.stats
        assert stats.received == driver._readings and stats.accepted == stats.received
        assert driver._readings >= stage.plant.samples - 5  # (the last few may be on their way)

    expected = {
        "rfsea sim_plant",
        "rfsea actuator x",
        "rfsea actuator y",
        "rfsea force_estimator x",
        "rfsea force_estimator y",
    }
    wait_for(
        lambda: (
            expected
            <= {status.name for array in probe.get("/diagnostics") for status in array.status}
        ),
        10,
        "diagnostics from every node",
    )


def remove_all(graph) -> None:
    for node in list(graph.nodes):
        graph.remove(node)


def felt_in_the_stage(graph, controller: str, seconds: float):
    """Run the stage with a hand (slow oscillation, 2 kN/m, 50 N s/m) and fit what it felt."""
    stage = build_stage(
        {
            "axes": ["x"],
            "rate_hz": 1000.0,
            "controller": controller,
            "hand": "slow_oscillation",
            "drive": False,
        }
    )
    for node in stage.nodes:
        graph.add(node)
    wait_for(lambda: stage.plant.simulated_s > seconds, 4 * seconds + 20, f"{seconds} s simulated")
    felt = stage.plant.felt_impedance("x")
    assert felt is not None
    return felt, stage


def test_the_zero_force_loops_close_through_the_graph(graph):
    # Motor off, the hand drags the load, the spring and the reflected motor (Mr ~ 405 kg,
    # Br ~ 3900 N s/m in total): far more than the load's own 27 kg and 200 N s/m.  The
    # thesis's spring loop leaves about the load's own impedance; the estimate loop takes
    # half of the load's damping away too (issue targets: spring <= 40 kg and <= 260 N s/m;
    # stable with grips to 30 kN/m, 5 N s/m, it takes over none of the load's inertia; the
    # live fit of the mass at 0.5 Hz, on a busy machine, is coarse).
    off, _ = felt_in_the_stage(graph, "none", 3.0)
    remove_all(graph)
    spring, stage = felt_in_the_stage(graph, "spring", 3.0)
    assert stage.controller == "spring"
    assert all(d.controller is not None and d.controller.mode == "spring" for d in stage.drivers)
    assert all(d._controller_enabled for d in stage.drivers)  # in the drivers' sampling loops
    assert stage.torque is None  # the controller, not the drive profile, commands the motor
    remove_all(graph)
    estimate, _ = felt_in_the_stage(graph, "estimate", 3.0)
    load_mass, load_damping = PARAMS.load_mass, PARAMS.load_damping
    assert off.mass > 5 * load_mass and off.damping > 10 * load_damping
    assert 0.7 * load_mass < spring.mass <= 40.0 and 0.7 * load_damping < spring.damping <= 260.0
    assert estimate.mass < 1.6 * spring.mass and estimate.damping < 0.8 * spring.damping
    for felt in (spring, estimate):
        assert felt.peak_torque <= 0.068 + 1e-9 and felt.peak_force < 140.0
