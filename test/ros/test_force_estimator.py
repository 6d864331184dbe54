"""force_estimator over real DDS.

Contract, equality with the core batch observer, bad input, run-time parameters, tare.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

import rfsea_core
from rfsea_core.scenarios import scenario
from rfsea_ros.nodes.force_estimator import ForceEstimator
from rfsea_ros.ros.transport import sensor_qos
from test.ros.conftest import call_service, wait_for
from test.ros.probes import Probe, stamp_ns

DT = 1e-3
EPOCH = 1_800_000_000 * 1_000_000_000
PARAMS = rfsea_core.ActuatorParams()


def simulated(n: int = 600):
    sc = scenario("thesis_drive")
    return rfsea_core.simulate(
        PARAMS,
        n,
        DT,
        motor_torque=lambda t: PARAMS.torque_constant * sc.motor_current(t),
        external_force=sc.external_force,
    )


def joint_state(
    axis: str,
    stamp: int,
    angle: float,
    deformation: float,
    torque: float,
    names: list[str] | None = None,
    effort: list[float] | None = None,
) -> JointState:
    msg = JointState(
        name=names if names is not None else [f"{axis}_motor", f"{axis}_spring"],
        position=[angle, deformation],
        effort=effort if effort is not None else [torque, PARAMS.spring_stiffness * deformation],
    )
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
    msg.header.frame_id = "stage"
    return msg


def start_estimator(graph, **overrides):
    parameters = [Parameter("axes", value=["x"]), Parameter("sample_interval_s", value=DT)]
    parameters += [Parameter(k, value=v) for k, v in overrides.items()]
    estimator = graph.add(
        ForceEstimator(parameter_overrides=parameters)
    )  # its data loop spins itself
    probe = graph.add(Probe())
    for topic in (
        "/stage/x/external_force",
        "/stage/x/spring_force",
        "/stage/x/external_force_std",
        "/stage/external_force",
    ):
        probe.record(topic, WrenchStamped)
    probe.record("/stage/x/force_bias", WrenchStamped)
    probe.record("/diagnostics", DiagnosticArray)
    publisher = probe.create_publisher(JointState, "/stage/x/joint_states", sensor_qos())
    wait_for(lambda: publisher.get_subscription_count() >= 1, 10, "estimator subscription")
    wait_for(
        lambda: estimator.estimations["x"].publishers()[0].get_subscription_count() >= 1,
        10,
        "probe subscription",
    )
    return estimator, probe, publisher


def publish_all(publisher, messages, pause: float = 0.0004) -> None:
    for msg in messages:
        publisher.publish(msg)
        time.sleep(pause)


def test_outputs_equal_the_core_batch_observer_on_the_same_samples(graph):
    estimator, probe, publisher = start_estimator(graph)
    sim = simulated()
    stamps = EPOCH + sim.stamps_ns
    publish_all(
        publisher,
        [
            joint_state("x", int(s), a, x, t)
            for s, a, x, t in zip(stamps, sim.motor_angle, sim.spring_deformation, sim.motor_torque)
        ],
    )
    wait_for(
        lambda: probe.count("/stage/x/external_force") == len(stamps), 20, "one estimate per sample"
    )
    outputs = probe.get("/stage/x/external_force")
    assert [stamp_ns(m) for m in outputs] == stamps.tolist()
    expected = rfsea_core.make_observer("kalman", PARAMS, DT).run(
        sim.motor_angle, sim.spring_deformation, sim.motor_torque, stamps_ns=stamps
    )
    got = np.array([m.wrench.force.x for m in outputs])
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    for msg in outputs:
        assert msg.header.frame_id == "stage"
        assert msg.wrench.force.y == 0.0 and msg.wrench.force.z == 0.0
    spring = np.array([m.wrench.force.x for m in probe.get("/stage/x/spring_force")])
    np.testing.assert_allclose(spring, PARAMS.spring_stiffness * sim.spring_deformation, atol=1e-9)
    # the std: published when it moved by 5 %, each value the observer's std at its stamp
    record = rfsea_core.make_observer("kalman", PARAMS, DT).run_detailed(
        sim.motor_angle, sim.spring_deformation, sim.motor_torque, stamps_ns=stamps
    )
    std_at = dict(zip(stamps.tolist(), record.std))
    std = probe.get("/stage/x/external_force_std")
    assert len(std) >= 3 and stamp_ns(std[0]) == stamps[0]
    for m in std:
        assert m.wrench.force.x == pytest.approx(std_at[stamp_ns(m)], rel=1e-9)
    assert std[0].wrench.force.x > 50.0  # the start: the force is not known yet
    assert std[-1].wrench.force.x < 1.0  # settled: ~0.6 N
    combined = probe.get("/stage/external_force")
    assert len(combined) == len(stamps) and combined[-1].wrench.force.x == got[-1]
    # the physics: after start-up the estimate tracks the true force far better than the spring
    truth = sim.external_force[200:]
    assert np.sqrt(np.mean((got[200:] - truth) ** 2)) < 0.1 * np.sqrt(
        np.mean((spring[200:] - truth) ** 2)
    )


def test_bad_samples_are_counted_and_do_not_poison_the_estimate(graph):
    estimator, probe, publisher = start_estimator(graph)
    sim = simulated(300)
    stamps = (EPOCH + sim.stamps_ns).tolist()
    good = [
        joint_state("x", s, a, x, t)
        for s, a, x, t in zip(stamps, sim.motor_angle, sim.spring_deformation, sim.motor_torque)
    ]
    bad = {
        100: joint_state("x", stamps[100] + 1, math.nan, 0.0, 0.0),
        150: joint_state("x", stamps[150], 0.0, 0.0, 0.0),  # duplicate stamp
        175: joint_state("x", stamps[170], 0.0, 0.0, 0.0),  # out of order
        200: joint_state("x", stamps[200] + 1, 0.0, 0.0, 0.0, effort=[]),  # missing effort
        250: joint_state("x", stamps[250] + 1, 0.0, 0.0, 0.0, names=["a", "b"]),
    }
    sequence = []
    for k, msg in enumerate(good):
        sequence.append(msg)
        if k in bad:
            sequence.append(bad[k])
    publish_all(publisher, sequence)
    wait_for(
        lambda: probe.count("/stage/x/external_force") == len(good),
        20,
        "estimates of the good samples",
    )
    time.sleep(0.2)
    outputs = probe.get("/stage/x/external_force")
    assert len(outputs) == len(good)  # rejected samples get no output
    expected = rfsea_core.make_observer("kalman", PARAMS, DT).run(
        sim.motor_angle, sim.spring_deformation, sim.motor_torque, stamps_ns=np.array(stamps)
    )
    np.testing.assert_allclose([m.wrench.force.x for m in outputs], expected, atol=1e-9)
    stats = estimator.estimations["x"].stats
    assert stats.rejected == {
        "not_finite": 1,
        "duplicate_stamp": 1,
        "stamp_out_of_order": 1,
        "missing_effort": 1,
        "wrong_names": 1,
    }

    def rejected_in_diagnostics():
        for array in probe.get("/diagnostics"):
            for status in array.status:
                values = {kv.key: kv.value for kv in status.values}
                if status.name == "rfsea force_estimator x" and values.get("rejected") == "5":
                    return values
        return None

    values = wait_for(rejected_in_diagnostics, 5, "diagnostics reporting 5 rejected samples")
    assert values["rejected_not_finite"] == "1" and values["rejected_duplicate_stamp"] == "1"


def set_parameters(probe, names_values):
    client = probe.create_client(SetParameters, "/force_estimator/set_parameters")
    request = SetParameters.Request(
        parameters=[Parameter(n, value=v).to_parameter_msg() for n, v in names_values]
    )
    return call_service(probe, client, request).results


def test_run_time_parameter_changes_are_validated(graph):
    estimator, probe, _ = start_estimator(graph)
    for name, value, reason in [
        ("observer", "bogus", "must be one of"),
        ("observer", "smoother", "offline only"),
        ("force_bandwidth_hz", -1.0, "force_bandwidth_hz"),
        ("cutoff_hz", 900.0, "Nyquist"),  # checked even while the kalman runs
        ("sample_interval_s", 1e-9, "sample_interval_s"),
        ("x.load_mass", -1.0, "load_mass"),
        ("tare_window_s", 0.0, "tare_window_s"),
    ]:
        result = set_parameters(probe, [(name, value)])[0]
        if reason is None:
            assert result.successful
            continue
        assert not result.successful, name
        assert reason in result.reason, result.reason
    assert estimator.settings["x"].observer == "kalman"
    observer = estimator.estimations["x"].observer
    [ok] = set_parameters(probe, [("tare_window_s", 0.2)])  # not an observer setting:
    assert (
        ok.successful and estimator.estimations["x"].observer is observer
    )  # the observer keeps running
    results = set_parameters(probe, [("cutoff_hz", 40.0), ("observer", "lfo")])
    assert all(r.successful for r in results)
    settings = estimator.settings["x"]
    assert settings.observer == "lfo" and settings.observer_options == {"cutoff_hz": 40.0}
    assert estimator.estimations["x"].observer.name == "lfo"
    results = set_parameters(probe, [("observer", "kalman"), ("force_bandwidth_hz", 5.0)])
    assert all(r.successful for r in results)
    assert estimator.settings["x"].observer_options == {"force_bandwidth_hz": 5.0}


def test_tare_subtracts_the_bias_at_rest_and_refuses_in_motion(graph):
    # the 5 N bias is at the default tare_max_bias_n: allow it (the limit is tested below)
    estimator, probe, publisher = start_estimator(graph, tare_window_s=0.1, tare_max_bias_n=10.0)
    client = probe.create_client(Trigger, "/stage/tare")
    # at rest under a constant 5 N push balanced by the motor: x_s = 5 N / Ks, torque = -5/Nm
    deformation = 5.0 / PARAMS.spring_stiffness
    rest = [
        joint_state("x", EPOCH + k * 1_000_000, 0.0, deformation, -5.0 / PARAMS.transmission_ratio)
        for k in range(300)
    ]
    publish_all(publisher, rest)
    wait_for(lambda: probe.count("/stage/x/external_force") == 300, 20, "estimates at rest")
    assert abs(probe.get("/stage/x/external_force")[-1].wrench.force.x - 5.0) < 0.05
    response = call_service(probe, client, Trigger.Request())
    assert response.success, response.message
    assert abs(estimator.biases["x"] - 5.0) < 0.05
    wait_for(
        lambda: any(
            abs(m.wrench.force.x - estimator.biases["x"]) < 1e-12
            for m in probe.get("/stage/x/force_bias")
        ),
        5,
        "latched bias message",
    )
    publish_all(
        publisher,
        [
            joint_state(
                "x",
                EPOCH + (300 + k) * 1_000_000,
                0.0,
                deformation,
                -5.0 / PARAMS.transmission_ratio,
            )
            for k in range(20)
        ],
    )
    wait_for(lambda: probe.count("/stage/x/external_force") == 320, 10, "estimates after tare")
    assert abs(probe.get("/stage/x/external_force")[-1].wrench.force.x) < 0.05
    # in motion: a sinusoidal force makes the window vary, the tare is refused
    sim = simulated(300)
    publish_all(
        publisher,
        [
            joint_state("x", EPOCH + (400 + k) * 1_000_000, a, x, t)
            for k, (a, x, t) in enumerate(
                zip(sim.motor_angle, sim.spring_deformation, sim.motor_torque)
            )
        ],
    )
    wait_for(lambda: probe.count("/stage/x/external_force") >= 600, 20, "estimates in motion")
    refused = call_service(probe, client, Trigger.Request())
    assert not refused.success and "not at rest" in refused.message
    clear = probe.create_client(Trigger, "/stage/clear_tare")
    assert call_service(probe, clear, Trigger.Request()).success
    assert estimator.biases["x"] == 0.0


def test_topic_remaps_reach_the_data_path_and_node_names_stay_unique(ros_context):
    """Remapping rules of the command line apply to the data-path companion's topics.

    A __node remap renames the estimator without giving the companion the same name.
    """
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(
        context=context,
        args=[
            "force_estimator",
            "--ros-args",
            "-r",
            "__node:=my_estimator",
            "-r",
            "/stage/x/joint_states:=/other/joint_states",
        ],
    )
    try:
        estimator = ForceEstimator(
            context=context, parameter_overrides=[Parameter("axes", value=["x"])]
        )
        assert estimator.get_name() == "my_estimator"
        assert estimator.data_node.get_name() == "my_estimator_data"
        topics = {sub.topic_name for sub in estimator.data_node.subscriptions}
        assert topics == {"/other/joint_states"}
        estimator.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_combined_force_takes_each_axis_at_the_same_stamp_when_one_runs_ahead(graph):
    parameters = [Parameter("axes", value=["x", "y"]), Parameter("sample_interval_s", value=DT)]
    estimator = graph.add(
        ForceEstimator(parameter_overrides=parameters)
    )  # its data loop spins itself
    probe = graph.add(Probe())
    for topic in ("/stage/x/external_force", "/stage/y/external_force", "/stage/external_force"):
        probe.record(topic, WrenchStamped)
    publishers = {
        a: probe.create_publisher(JointState, f"/stage/{a}/joint_states", sensor_qos())
        for a in "xy"
    }
    wait_for(
        lambda: all(p.get_subscription_count() >= 1 for p in publishers.values()),
        10,
        "subscriptions",
    )
    wait_for(
        lambda: estimator._combined_pub.publisher.get_subscription_count() >= 1,
        10,
        "probe subscription",
    )
    sim = simulated(200)
    stamps = (EPOCH + sim.stamps_ns).tolist()
    for axis, scale in (("x", 1.0), ("y", -0.5)):  # x entirely first, then y
        publish_all(
            publishers[axis],
            [
                joint_state(axis, s, scale * a, scale * x, scale * t)
                for s, a, x, t in zip(
                    stamps, sim.motor_angle, sim.spring_deformation, sim.motor_torque
                )
            ],
        )
    wait_for(
        lambda: probe.count("/stage/external_force") == len(stamps),
        20,
        "one combined message per stamp",
    )
    x = {stamp_ns(m): m.wrench.force.x for m in probe.get("/stage/x/external_force")}
    y = {stamp_ns(m): m.wrench.force.y for m in probe.get("/stage/y/external_force")}
    for msg in probe.get("/stage/external_force"):
        s = stamp_ns(msg)
        assert (msg.wrench.force.x, msg.wrench.force.y) == (x[s], y[s])


def latest_status(probe, name):
    for array in reversed(probe.get("/diagnostics")):
        for status in array.status:
            if status.name == name:
                return status
    return None


def test_a_run_time_change_takes_over_without_a_transient(graph):
    """force_bandwidth_hz changed mid-stream: the new observer is warmed on the last 0.5 s.

    From the switch on it gives what it would have given all along (to 1 N).
    """
    estimator, probe, publisher = start_estimator(graph)
    sim = simulated(1600)
    stamps = EPOCH + sim.stamps_ns
    messages = [
        joint_state("x", int(s), a, x, t)
        for s, a, x, t in zip(stamps, sim.motor_angle, sim.spring_deformation, sim.motor_torque)
    ]
    publish_all(publisher, messages[:1000])
    wait_for(
        lambda: probe.count("/stage/x/external_force") == 1000, 20, "estimates before the change"
    )
    [result] = set_parameters(probe, [("force_bandwidth_hz", 8.0)])
    assert result.successful
    publish_all(publisher, messages[1000:])
    wait_for(
        lambda: probe.count("/stage/x/external_force") == 1600, 20, "estimates after the change"
    )
    got = np.array([m.wrench.force.x for m in probe.get("/stage/x/external_force")])
    all_along = rfsea_core.make_observer("kalman", PARAMS, DT, force_bandwidth_hz=8.0).run(
        sim.motor_angle, sim.spring_deformation, sim.motor_torque, stamps_ns=stamps
    )
    assert np.abs(got[1000:] - all_along[1000:]).max() < 1.0
    assert np.abs(np.diff(got[990:1010])).max() < 2.0  # no step at the switch


def test_lost_runs_raise_the_published_std_and_the_diagnostics_say_so(graph):
    estimator, probe, publisher = start_estimator(graph, diagnostics_period_s=0.3)
    sim = simulated(1500)
    stamps = EPOCH + sim.stamps_ns
    keep = np.ones(stamps.size, bool)
    for start in range(600, 1500, 200):
        keep[start : start + 40] = False  # runs of 40 lost samples
    publish_all(
        publisher,
        [
            joint_state("x", int(s), a, x, t)
            for s, a, x, t, k in zip(
                stamps, sim.motor_angle, sim.spring_deformation, sim.motor_torque, keep
            )
            if k
        ],
    )
    wait_for(lambda: probe.count("/stage/x/external_force") == keep.sum(), 20, "estimates")
    std = {stamp_ns(m): m.wrench.force.x for m in probe.get("/stage/x/external_force_std")}
    after_gap = int(stamps[640])
    steady = estimator.estimations["x"].observer.force_std
    # published right after the gap (the default's 40 ms of unknown torques: ~3.5 x its steady)
    assert std.get(after_gap, 0.0) > 3 * steady
    status = wait_for(
        lambda: (
            (s := latest_status(probe, "rfsea force_estimator x")) is not None
            and s.level == b"\x01"
            and s
        ),
        5,
        "a WARN",
    )
    assert "uncertain" in status.message or "gaps" in status.message, status.message


def test_readings_the_model_cannot_explain_are_an_error(graph):
    estimator, probe, publisher = start_estimator(graph, diagnostics_period_s=0.3)
    sim = simulated(1500)
    deformation = sim.spring_deformation.copy()
    deformation[700:] += 1e-3  # the spring encoder jumped and stayed
    stamps = EPOCH + sim.stamps_ns
    publish_all(
        publisher,
        [
            joint_state("x", int(s), a, x, t)
            for s, a, x, t in zip(stamps, sim.motor_angle, deformation, sim.motor_torque)
        ],
    )
    status = wait_for(
        lambda: (
            (s := latest_status(probe, "rfsea force_estimator x")) is not None
            and s.level == b"\x02"
            and s
        ),
        10,
        "an ERROR",
    )
    assert any(
        words in status.message
        for words in ("cannot explain", "not to be trusted", "rejected (outlier")
    ), status.message
    values = {kv.key: kv.value for kv in status.values}
    assert float(values["force_std_n"]) > 2.0 or int(values["restarts"]) > 0


def test_outputs_have_increasing_stamps_and_no_nan_whatever_the_input(graph):
    parameters = [Parameter("axes", value=["x", "y"]), Parameter("sample_interval_s", value=DT)]
    estimator = graph.add(ForceEstimator(parameter_overrides=parameters))
    probe = graph.add(Probe())
    topics = (
        "/stage/x/external_force",
        "/stage/y/external_force",
        "/stage/x/spring_force",
        "/stage/x/external_force_std",
        "/stage/external_force",
    )
    for topic in topics:
        probe.record(topic, WrenchStamped)
    publishers = {
        a: probe.create_publisher(JointState, f"/stage/{a}/joint_states", sensor_qos())
        for a in "xy"
    }
    wait_for(
        lambda: all(p.get_subscription_count() >= 1 for p in publishers.values()),
        10,
        "subscriptions",
    )
    wait_for(
        lambda: estimator._combined_pub.publisher.get_subscription_count() >= 1,
        10,
        "probe subscription",
    )
    sim = simulated(300)
    rng = np.random.default_rng(3)
    order = np.arange(300)
    for k in rng.choice(299, 20, replace=False):  # swap neighbours: out of order
        order[k], order[k + 1] = order[k + 1], order[k]
    for k in order:
        angle = sim.motor_angle[k] if k % 37 else math.nan
        for axis in "xy":
            publishers[axis].publish(
                joint_state(
                    axis,
                    int(EPOCH + sim.stamps_ns[k]),
                    angle,
                    sim.spring_deformation[k],
                    sim.motor_torque[k],
                )
            )
        time.sleep(0.0004)
    time.sleep(1.0)
    for topic in topics:
        messages = probe.get(topic)
        assert messages, topic
        stamps = [stamp_ns(m) for m in messages]
        assert all(b > a for a, b in zip(stamps, stamps[1:])), topic
        values = [
            v for m in messages for v in (m.wrench.force.x, m.wrench.force.y, m.wrench.force.z)
        ]
        assert all(math.isfinite(v) for v in values), topic


def test_a_node_started_into_a_running_graph_handles_its_first_message(graph):
    """Messages already flowing when the node starts reach a node that is fully set up.

    The data path runs on its own thread from the moment it starts; started
    before the node had all it needs, the first messages would fail in it.
    """
    import threading

    probe = graph.add(Probe())
    publisher = probe.create_publisher(WrenchStamped, "/stage/x/external_force", sensor_qos())
    stop = threading.Event()

    def flood() -> None:
        msg = WrenchStamped()
        while not stop.is_set():
            publisher.publish(msg)
            time.sleep(0.0002)

    flooder = threading.Thread(target=flood, daemon=True)
    flooder.start()
    try:
        for attempt in range(5):
            estimator = ForceEstimator(
                parameter_overrides=[
                    Parameter("axes", value=["x"]),
                    Parameter("source", value="drivers"),
                ]
            )
            try:
                wait_for(lambda: estimator._received_estimates["x"] > 20, 10, "messages received")
                assert estimator.loop.errors == 0, f"attempt {attempt}"
            finally:
                estimator.destroy_node()
    finally:
        stop.set()
        flooder.join(timeout=5)


def rest_at(axis: str, force_n: float, first: int, count: int) -> list[JointState]:
    """Samples at rest under a constant push ``force_n`` balanced by the motor."""
    deformation = force_n / PARAMS.spring_stiffness
    torque = -force_n / PARAMS.transmission_ratio
    return [
        joint_state(axis, EPOCH + (first + k) * 1_000_000, 0.0, deformation, torque)
        for k in range(count)
    ]


def test_a_tare_beyond_tare_max_bias_n_is_refused_and_force_tare_tares_it(graph):
    # someone leans on the load with 12 N: beyond the default 5 N limit
    estimator, probe, publisher = start_estimator(graph, tare_window_s=0.1)
    assert estimator.settings["x"].tare_max_bias_n == 5.0
    tare = probe.create_client(Trigger, "/stage/tare")
    force_tare = probe.create_client(Trigger, "/stage/force_tare")
    publish_all(publisher, rest_at("x", 12.0, 0, 300))
    wait_for(lambda: probe.count("/stage/x/external_force") == 300, 20, "estimates at rest")
    assert abs(probe.get("/stage/x/external_force")[-1].wrench.force.x - 12.0) < 0.05
    biases_before = probe.count("/stage/x/force_bias")
    refused = call_service(probe, tare, Trigger.Request())
    assert not refused.success
    for part in ("axis x", "bias would be +12.0", "limit of 5 N", "/stage/force_tare"):
        assert part in refused.message, refused.message
    assert estimator.biases["x"] == 0.0 and estimator.estimations["x"].bias == 0.0
    # the estimates go on unchanged (a later one proves the graph delivers), no new bias
    publish_all(publisher, rest_at("x", 12.0, 300, 20))
    wait_for(lambda: probe.count("/stage/x/external_force") == 320, 10, "estimates after refusal")
    assert abs(probe.get("/stage/x/external_force")[-1].wrench.force.x - 12.0) < 0.05
    assert probe.count("/stage/x/force_bias") == biases_before
    forced = call_service(probe, force_tare, Trigger.Request())
    assert forced.success and "forced" in forced.message, forced.message
    assert abs(estimator.biases["x"] - 12.0) < 0.05
    wait_for(
        lambda: any(
            abs(m.wrench.force.x - estimator.biases["x"]) < 1e-12
            for m in probe.get("/stage/x/force_bias")
        ),
        5,
        "the forced bias published",
    )
    publish_all(publisher, rest_at("x", 12.0, 320, 20))
    wait_for(lambda: probe.count("/stage/x/external_force") == 340, 10, "estimates after force")
    assert abs(probe.get("/stage/x/external_force")[-1].wrench.force.x) < 0.05


def test_combining_drivers_the_limit_holds_for_the_total_bias(graph):
    # the drivers' estimates arrive with the current bias subtracted: a second tare adds to it
    estimator = graph.add(
        ForceEstimator(
            subscribe=False,
            parameter_overrides=[
                Parameter("axes", value=["x", "y"]),
                Parameter("source", value="drivers"),
                Parameter("sample_interval_s", value=DT),
                Parameter("tare_window_s", value=0.05),
            ],
        )
    )
    probe = graph.add(Probe())
    tare = probe.create_client(Trigger, "/stage/tare")

    def estimates(x: float, y: float, first: int) -> None:
        for k in range(first, first + 60):
            estimator.on_axis_estimate("x", EPOCH + k * 1_000_000, x)
            estimator.on_axis_estimate("y", EPOCH + k * 1_000_000, y)

    estimates(3.0, -1.0, 0)
    assert call_service(probe, tare, Trigger.Request()).success
    assert estimator.biases == pytest.approx({"x": 3.0, "y": -1.0})
    estimates(3.0, 0.0, 60)  # x reads 3 N more: 6 N in all, refused; y is not tared either
    refused = call_service(probe, tare, Trigger.Request())
    assert not refused.success and "axis x" in refused.message and "+6.000 N" in refused.message
    assert estimator.biases == pytest.approx({"x": 3.0, "y": -1.0})
    estimates(-1.0, 0.5, 120)
    assert call_service(probe, tare, Trigger.Request()).success
    assert estimator.biases == pytest.approx({"x": 2.0, "y": -0.5})
