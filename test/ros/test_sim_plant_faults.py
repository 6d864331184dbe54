"""sim_plant's fault parameters: the delivered readings lie as named, the physics does not.

Each faulty plant runs beside a fault-free twin (same parameters, no current
command, the hand moving the load): their physics is the same function of the
sample index, so the twin's readings are the truth the faulty plant's must
differ from exactly as the fault says, and its load cell the physics the
faulty plant's must equal.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from rfsea_core.errors import ParameterError
from rfsea_core.safety_simulation import FAULTS, STALL_FAULT, STALL_S
from rfsea_ros.nodes.backends import EncoderReading
from rfsea_ros.nodes.sim_plant import SimPlant
from test.ros.conftest import wait_for
from test.ros.probes import Probe, stamp_ns

RATE = 500.0
FAULT_AT_S = 0.4
FAULT_SAMPLE = int(round(FAULT_AT_S * RATE))


def plant(fault: str = "none", **extra: Any) -> SimPlant:
    overrides = {
        "axes": ["x"],
        "rate_hz": RATE,
        "hand": "slow_oscillation",
        "fault": fault,
        "fault_at_s": FAULT_AT_S,
        **extra,
    }
    return SimPlant(
        start=False, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()]
    )


class Readings:
    """What one plant delivers by direct call, and its load cell, by sample index."""

    def __init__(self, node: SimPlant) -> None:
        self.node = node
        self.delivered: list[tuple[int, EncoderReading]] = []  # (plant samples then, reading)
        self.load_cell: dict[int, float] = {}
        self.stepped_at: dict[int, float] = {}  # sample index -> steady s
        self.delivered_at: list[float] = []
        self._lock = threading.Lock()
        node.connect("x", self._on_reading)
        node.listeners.append(self._on_load_cell)

    def _on_reading(self, reading: EncoderReading) -> None:
        with self._lock:
            self.delivered.append((self.node.samples, reading))
            self.delivered_at.append(time.monotonic())

    def _on_load_cell(self, axis: str, stamp: int, force: float) -> None:
        k = self.node.samples
        with self._lock:
            self.load_cell[k] = force
            self.stepped_at[k] = time.monotonic()

    def index(self, stamp: int) -> int:
        return round((stamp - self.node._start_ns) / self.node._dt_ns)


def run_pair(graph, fault: str, samples: int) -> tuple[Readings, Readings]:
    faulty, twin = graph.add(plant(fault)), graph.add(plant())
    readings, truth = Readings(faulty), Readings(twin)
    faulty.start()
    twin.start()
    wait_for(
        lambda: len(readings.delivered) >= samples and len(truth.delivered) >= samples,
        10 + 4 * samples / RATE,
        f"{samples} readings from both plants",
    )
    return readings, truth


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_each_fault_corrupts_what_the_reader_gets_and_nothing_else(graph, fault):
    samples = FAULT_SAMPLE + 200
    readings, truth = run_pair(graph, fault, samples)
    seen = [r for _, r in readings.delivered[:samples]]
    true = [r for _, r in truth.delivered[:samples]]
    start_ns = readings.node._start_ns
    dt_ns = readings.node._dt_ns
    at = FAULT_SAMPLE
    # the same physics: the load cell of every sample equals the twin's
    common = sorted(set(readings.load_cell) & set(truth.load_cell))
    assert len(common) >= samples
    assert [readings.load_cell[k] for k in common] == [truth.load_cell[k] for k in common]
    # before the fault, the very readings of the twin (its own stamps)
    for k in range(at):
        s, t = seen[k], true[k]
        assert s.stamp_ns == start_ns + k * dt_ns
        assert (s.motor_counts, s.spring_counts, s.motor_current) == (
            t.motor_counts,
            t.spring_counts,
            t.motor_current,
        )
    # the load moves: a stuck or flipped encoder is told apart from a still one
    assert len({t.motor_counts for t in true[at:]}) > 50
    assert len({t.spring_counts for t in true[at:]}) > 5
    first = true[at]
    for k in range(at, samples):
        s, t = seen[k], true[k]
        stamp = start_ns + k * dt_ns
        expected = {
            "stamps_frozen": (start_ns + at * dt_ns, t.motor_counts, t.spring_counts),
            "stamps_backwards": (
                start_ns + (2 * at - k) * dt_ns,
                t.motor_counts,
                t.spring_counts,
            ),
            "motor_encoder_stuck": (stamp, first.motor_counts, t.spring_counts),
            "motor_encoder_sign": (
                stamp,
                2 * first.motor_counts - t.motor_counts,
                t.spring_counts,
            ),
            "spring_encoder_stuck": (stamp, t.motor_counts, first.spring_counts),
            "spring_encoder_sign": (stamp, t.motor_counts, -t.spring_counts),
        }[fault]
        assert (s.stamp_ns, s.motor_counts, s.spring_counts) == expected, k
        assert s.motor_current == t.motor_current  # the drive's current is no sensor's


def test_stall_then_burst_holds_the_readings_back_then_delivers_them_at_once(graph):
    samples = FAULT_SAMPLE + int(STALL_S * RATE) + 100
    readings, truth = run_pair(graph, STALL_FAULT, samples)
    delivered = readings.delivered[:samples]

    # every reading, in order, the same as the twin's: only their delivery is wrong
    def content(readings: Readings, delivered: list[tuple[int, EncoderReading]]) -> list[Any]:
        return [
            (readings.index(r.stamp_ns), r.motor_counts, r.spring_counts, r.motor_current)
            for _, r in delivered
        ]

    assert content(readings, delivered) == content(truth, truth.delivered[:samples])
    assert [k for k, *_ in content(readings, delivered)] == list(range(samples))
    at = FAULT_SAMPLE
    # the held readings (from the fault's sample on) came in one step of the plant: the first
    # step STALL_S of wall time after the one that took the fault's sample (its listener runs
    # a moment after the fault began holding back, hence the millisecond)
    burst_step = delivered[at][0]
    burst = [k for k, (step, _) in enumerate(delivered) if step == burst_step]
    assert burst == list(range(at, burst_step + 1)) and len(burst) > 10
    assert readings.stepped_at[burst_step] - readings.stepped_at[at] >= STALL_S - 1e-3
    assert readings.delivered_at[at] >= readings.stepped_at[at] + STALL_S - 1e-3
    # before and after, each reading in its own step
    steps = [step for step, _ in delivered]
    assert len(set(steps[:at])) == at
    after = steps[burst[-1] + 1 :]
    assert after and len(set(after)) == len(after)


def test_a_fault_corrupts_the_encoder_topic_too(graph):
    """Over hw/encoders (no reader connected): a sign-flipped motor encoder, counts and stamps."""
    probe = graph.add(Probe())
    probe.record("/stage/x/hw/encoders", JointState)
    faulty = graph.add(plant("motor_encoder_sign"))
    twin = graph.add(plant())
    truth = Readings(twin)
    wait_for(
        lambda: faulty.count_subscribers("/stage/x/hw/encoders") >= 1, 10, "the probe subscribed"
    )
    faulty.start()
    twin.start()
    after = FAULT_SAMPLE + 100
    wait_for(
        lambda: (
            len(truth.delivered) > after
            and any(faulty_index(faulty, m) > after for m in probe.get("/stage/x/hw/encoders"))
        ),
        20,
        "readings after the fault",
    )
    true = {truth.index(r.stamp_ns): r for _, r in truth.delivered}
    messages = {faulty_index(faulty, m): m for m in probe.get("/stage/x/hw/encoders")}
    first = true[FAULT_SAMPLE]
    checked = 0
    for k, msg in messages.items():
        if k not in true:
            continue
        t = true[k]
        motor, spring = msg.position
        if k < FAULT_SAMPLE:
            assert (motor, spring) == (t.motor_counts, t.spring_counts)
        else:
            assert (motor, spring) == (2 * first.motor_counts - t.motor_counts, t.spring_counts)
            checked += 1
    assert checked > 50


def faulty_index(node: SimPlant, msg: Any) -> int:
    return round((stamp_ns(msg) - node._start_ns) / node._dt_ns)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"fault": "encoder_on_fire"}, "parameter 'fault' must be one of none, "),
        ({"fault": "stamps_frozen", "fault_axis": "y"}, "parameter 'fault_axis' is 'y'"),
        (
            {"fault": "stamps_frozen", "fault_axis": "z"},
            "parameter 'fault_axis' must be 'x' or 'y'",
        ),
        ({"fault_at_s": -1.0}, "parameter 'fault_at_s'"),
    ],
)
def test_bad_fault_parameters_are_one_line_errors(ros_context, overrides, message):
    values = {"axes": ["x"], **overrides}
    with pytest.raises(ParameterError) as err:
        SimPlant(
            start=False, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()]
        )
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_fault_axis_y_from_yaml_is_the_y_axis(ros_context):
    """``-p fault_axis:=y`` reaches the node as YAML's boolean true."""
    node = SimPlant(
        start=False,
        parameter_overrides=[
            Parameter("axes", value=["x", "y"]),
            Parameter("fault", value="stamps_frozen"),
            Parameter("fault_axis", value=True),
        ],
    )
    try:
        assert node._fault.axis == "y"
    finally:
        node.destroy_node()


def test_the_stage_passes_the_fault_on_to_its_plant(graph):
    from rfsea_ros.nodes.stage import build_stage

    stage = build_stage(
        {"axes": ["x"], "fault": "spring_encoder_stuck", "fault_axis": "x", "fault_at_s": 0.7}
    )
    for node in stage.nodes:
        graph.add(node)
    fault = stage.plant._fault
    assert (fault.fault, fault.axis, fault.at_s) == ("spring_encoder_stuck", "x", 0.7)
