"""The driver's safety layer over real DDS: sensor faults from sim_plant, command sources, ramps.

The faults come from the simulated hardware itself (sim_plant's ``fault``
parameters: the readings lie, the physics does not), under the one-process
stage's graph with the spring zero-force controller in the driver and a hand
(``slow_oscillation``) holding the load, as a lab would run it.  What the
motor gets is read on the plant's side: the current the plant holds at each
of its samples (in-process), or the ``hw/current_command`` it receives.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger

import rfsea_core
from rfsea_core.safety_simulation import STALL_S
from rfsea_ros.nodes.actuator_driver import ActuatorDriver
from rfsea_ros.nodes.backends import InProcessPlantBackend
from rfsea_ros.nodes.sim_plant import SimPlant
from rfsea_ros.nodes.stage import build_stage
from rfsea_ros.ros.safety_status import ACTIVE, STOPPED, state_of
from rfsea_ros.ros.transport import sensor_qos
from test.ros.conftest import Graph, call_service, wait_for
from test.ros.probes import Probe

RATE = 1000.0
DDS_RATE = 500.0
FAULT_AT_S = 1.0
KT = rfsea_core.ActuatorParams().torque_constant

#: The issue's bar: the torque is zero within this long of the fault becoming detectable, s.
TORQUE_OFF_WITHIN_S = 0.25


class SafetyProbe(Probe):
    """A probe that also keeps every ``/stage/x/safety`` state with the plant's sample count."""

    def __init__(self, name: str, plant: Any = None) -> None:
        super().__init__(name)
        self.plant = plant
        self.safety: list[tuple[int, str, str]] = []  # (plant samples at reception, state, cause)
        latched = QoSProfile(
            depth=100,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.create_subscription(DiagnosticStatus, "/stage/x/safety", self._on_safety, latched)
        self.record("/diagnostics", DiagnosticArray)

    def _on_safety(self, msg: Any) -> None:
        state, cause = state_of(msg)
        samples = self.plant.samples if self.plant is not None else 0
        with self._lock:
            self.safety.append((samples, state, cause))

    def states(self) -> list[tuple[int, str, str]]:
        with self._lock:
            return list(self.safety)

    def first_stop(self) -> tuple[int, str, str] | None:
        return next((s for s in self.states() if s[1] == STOPPED), None)

    def driver_status(self, condition: Any = lambda status: True) -> Any:
        """The latest diagnostics status of the x driver meeting ``condition`` (None: none)."""
        for array in reversed(self.get("/diagnostics")):
            for status in array.status:
                if status.name == "rfsea actuator x" and condition(status):
                    return status
        return None


def values_of(status: Any) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


class CurrentRecord:
    """The current the plant holds for axis x at each of its samples: (sample index, A)."""

    def __init__(self, plant: SimPlant) -> None:
        self.plant = plant
        self.rows: list[tuple[int, float]] = []
        plant.listeners.append(self._on_sample)

    def _on_sample(self, axis: str, stamp_ns: int, force: float) -> None:
        if axis == "x":  # after the driver's reading of this sample: what the drive holds next
            self.rows.append((self.plant.samples, self.plant._current["x"]))

    def since(self, sample: int) -> list[float]:
        return [current for k, current in list(self.rows) if k >= sample]

    def between(self, first: int, last: int) -> list[float]:
        return [current for k, current in list(self.rows) if first <= k < last]


def wait_simulated(plant: SimPlant, seconds: float, what: str = "") -> None:
    """Wait until the plant has simulated ``seconds`` (a deadline generous for a busy machine)."""
    wait_for(lambda: plant.simulated_s >= seconds, 10 + 6 * seconds, what or f"{seconds} s")


def in_process_stage(graph: Graph, fault: str = "none") -> tuple[Any, SafetyProbe, CurrentRecord]:
    """The one-process stage: axis x, spring controller in the driver, the hand, ``fault``."""
    stage = build_stage(
        {
            "axes": ["x"],
            "rate_hz": RATE,
            "controller": "spring",
            "hand": "slow_oscillation",
            "drive": False,
            "fault": fault,
            "fault_axis": "x",
            "fault_at_s": FAULT_AT_S,
        }
    )
    currents = CurrentRecord(stage.plant)
    probe = graph.add(SafetyProbe("safety_probe", stage.plant))
    for node in stage.nodes:
        graph.add(node)
    return stage, probe, currents


# -- sensor faults: a latched protective stop -------------------------------------------------


#: What each fault's cause must name (the check that found it).
CAUSES = {
    "stamps_frozen": ("stamps not increasing",),
    # the encoder cross-check, or the observer, whose estimate the flipped motor angle throws
    "motor_encoder_sign": ("encoders disagree", "estimated external force", "estimator refused"),
    "stall_then_burst": ("no accepted sample", "faster than they were taken"),
}


@dataclass
class FaultRun:
    """What one run of the stage with a sensor fault showed (the tests below read it)."""

    fault: str
    fault_sample: int
    stop: tuple[int, str, str] | None = None
    currents_before_fault: list[float] = field(default_factory=list)
    currents_after_stop: list[float] = field(default_factory=list)
    first_zero_for_good: int | None = None
    error_status: Any = None
    reset: Any = None
    currents_after_reset: list[float] = field(default_factory=list)


def run_fault(graph: Graph, fault: str) -> FaultRun:
    stage, probe, currents = in_process_stage(graph, fault)
    plant = stage.plant
    run = FaultRun(fault, int(round(FAULT_AT_S * RATE)))
    # a stop, or the fault (a stall included) and a second more simulated without one
    give_up_s = FAULT_AT_S + STALL_S + 1.0
    wait_for(
        lambda: probe.first_stop() or plant.simulated_s > give_up_s,
        10 + 6 * give_up_s,
        f"a protective stop after {fault}",
    )
    run.stop = probe.first_stop()
    if run.stop is None:
        return run  # never stopped: the tests say so
    received = run.stop[0]
    wait_simulated(plant, received / RATE + 0.5, "0.5 s after the stop")
    run.currents_before_fault = currents.between(int(0.5 * RATE), run.fault_sample)
    run.currents_after_stop = currents.since(received)
    rows = list(currents.rows)
    last_nonzero = max((k for k, current in rows if current != 0.0), default=None)
    run.first_zero_for_good = None if last_nonzero is None else last_nonzero + 1
    run.error_status = wait_for(
        lambda: probe.driver_status(
            lambda s: s.level == DiagnosticStatus.ERROR and "protective stop" in s.message
        ),
        10,
        "diagnostics ERROR: protective stop",
    )
    client = probe.create_client(Trigger, "/stage/x/reset_stop")
    run.reset = call_service(probe, client, Trigger.Request())
    after_reset = plant.samples
    wait_simulated(plant, after_reset / RATE + 0.3, "0.3 s after the reset request")
    run.currents_after_reset = currents.since(after_reset)
    return run


@pytest.fixture(
    scope="module",
    params=[
        "stamps_frozen",
        "motor_encoder_sign",
        pytest.param("stall_then_burst", id="stall_then_burst"),
    ],
)
def fault_run(request, ros_context) -> FaultRun:
    graph = Graph()
    try:
        run = run_fault(graph, request.param)
    finally:
        graph.close()  # before the other tests: what the run showed is all they read
    return run


def test_a_sensor_fault_is_a_latched_stop_with_the_torque_off(fault_run, request):
    assert any(c != 0.0 for c in fault_run.currents_before_fault), "the controller never acted"
    assert fault_run.stop is not None, f"{fault_run.fault}: the axis never stopped"
    _, state, cause = fault_run.stop
    assert state == STOPPED
    assert any(name in cause for name in CAUSES[fault_run.fault]), cause
    # from the stop on, the plant holds exactly zero current
    assert fault_run.currents_after_stop and set(fault_run.currents_after_stop) == {0.0}
    assert fault_run.first_zero_for_good is not None
    assert fault_run.first_zero_for_good >= fault_run.fault_sample  # not before the fault
    assert fault_run.first_zero_for_good - fault_run.fault_sample <= TORQUE_OFF_WITHIN_S * RATE
    status = fault_run.error_status
    assert status.level == DiagnosticStatus.ERROR
    assert "protective stop" in status.message and cause in status.message
    values = values_of(status)
    assert values["safety_state"] == STOPPED and values["safety_cause"] == cause


def test_a_reset_is_refused_while_the_fault_persists(fault_run, request):
    assert fault_run.reset is not None, "no stop to reset"
    assert not fault_run.reset.success, fault_run.reset.message
    assert set(fault_run.currents_after_reset) == {0.0}


# -- the same over DDS: sim_plant and the driver as separate nodes -------------------------------


def dds_rig(
    graph: Graph, fault: str = "none", **driver: Any
) -> tuple[SimPlant, Any, SafetyProbe, CurrentRecord]:
    """sim_plant (the hand, ``fault``) and a driver on the hw topics, the spring controller on.

    The driver is active before the plant starts (as in the stage): its monitor's filters then
    start on a load at rest.  500 Hz, and stall and burst limits of 0.5 s rather than 0.1 s:
    in one Python process on a busy machine, sim_plant itself falls behind and catches up
    (0.3-0.4 s seen with other work on both cores), which the driver rightly takes for a
    stall or a burst; the injected stall is a full second.
    """
    overrides = {
        "autostart": True,
        "sample_interval_s": 1.0 / DDS_RATE,
        "controller": "spring",
        "start_enabled": True,
        "diagnostics_period_s": 0.2,
        "safety.max_sample_gap_s": 0.5,
        "safety.max_backlog_s": 0.5,
        **driver,
    }
    driver_node = graph.add(
        ActuatorDriver(
            axis="x",
            node_name="actuator_driver_x",
            parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
        )
    )
    plant = SimPlant(
        start=False,
        parameter_overrides=[
            Parameter("axes", value=["x"]),
            Parameter("rate_hz", value=DDS_RATE),
            Parameter("hand", value="slow_oscillation"),
            Parameter("fault", value=fault),
            Parameter("fault_at_s", value=FAULT_AT_S),
        ],
    )
    currents = CurrentRecord(plant)
    probe = graph.add(SafetyProbe("safety_probe", plant))
    graph.add(plant)
    return plant, driver_node, probe, currents


def reset_client(probe: Probe) -> Any:
    client = probe.create_client(Trigger, "/stage/x/reset_stop")
    wait_for(client.service_is_ready, 10, "the reset service")
    return client


def test_over_dds_a_stall_then_a_burst_stops_and_a_reset_waits_for_the_sensors(graph):
    plant, driver, probe, currents = dds_rig(graph, "stall_then_burst")
    client = reset_client(probe)
    plant.start()
    stop = wait_for(probe.first_stop, 30, "a protective stop after the stall")
    _, state, cause = stop
    assert any(name in cause for name in CAUSES["stall_then_burst"]), cause
    # during the stall (no reading delivered for a second of wall time): a reset is refused
    answer = call_service(probe, client, Trigger.Request())
    assert not answer.success and "no recent accepted sample" in answer.message, answer.message
    received = stop[0]
    assert plant._fault.started and received >= FAULT_AT_S * DDS_RATE
    wait_for(lambda: plant._fault._stall_over, 10, "the burst")
    mark = plant.samples
    wait_simulated(plant, mark / DDS_RATE + 0.3, "0.3 s after the burst")
    assert any(c != 0.0 for c in currents.between(int(0.5 * DDS_RATE), int(FAULT_AT_S * DDS_RATE)))
    assert set(currents.since(received)) == {0.0}
    assert driver.monitor.stopped and driver.monitor.cause == cause  # latched: the first cause


def test_over_dds_frozen_stamps_stop_and_a_reset_is_refused(graph):
    plant, driver, probe, currents = dds_rig(graph, "stamps_frozen")
    client = reset_client(probe)
    plant.start()
    stop = wait_for(probe.first_stop, 30, "a protective stop after the stamps froze")
    assert any(name in stop[2] for name in CAUSES["stamps_frozen"]), stop[2]
    # once no sample has been accepted for the stall limit (0.5 s here); a reset asked sooner
    # is granted (the monitor's reset checks no plausibility; see the in-process tests)
    wait_simulated(plant, stop[0] / DDS_RATE + 0.8, "0.8 s after the stop")
    answer = call_service(probe, client, Trigger.Request())
    assert not answer.success and "no recent accepted sample" in answer.message
    mark = plant.samples
    wait_simulated(plant, mark / DDS_RATE + 0.3, "0.3 s after the reset request")
    assert any(c != 0.0 for c in currents.between(int(0.5 * DDS_RATE), int(FAULT_AT_S * DDS_RATE)))
    assert set(currents.since(stop[0])) == {0.0}
    assert driver.monitor.stopped


# -- fault-free ----------------------------------------------------------------------------------


def test_a_fault_free_run_never_stops_and_a_reset_says_there_is_no_stop(graph):
    stage, probe, currents = in_process_stage(graph)
    plant = stage.plant
    wait_simulated(plant, 4.0, "4 s of the hand moving the load")
    # the driver publishes its safety state with its diagnostics (1 s): several by now
    wait_for(lambda: len(probe.states()) >= 3, 10, "the driver's safety states")
    assert {state for _, state, _ in probe.states()} <= {ACTIVE, "inactive"}
    assert probe.states()[-1][1] == ACTIVE
    driver = stage.drivers[0]
    assert driver.monitor.stops == 0 and not driver.monitor.stopped
    assert sum(1 for c in currents.since(int(0.5 * RATE)) if c != 0.0) > 0.9 * 3.5 * RATE
    client = probe.create_client(Trigger, "/stage/x/reset_stop")
    answer = call_service(probe, client, Trigger.Request())
    assert answer.success and "no protective stop" in answer.message
    assert not driver.monitor.stopped


# -- command sources -----------------------------------------------------------------------------


class Source:
    """A node publishing a constant torque on /stage/x/torque_command from a thread (200 Hz)."""

    def __init__(self, graph: Graph, name: str, torque: float, period_s: float = 0.005) -> None:
        from rclpy.node import Node

        self.node = graph.add(Node(name))
        self.publisher = self.node.create_publisher(
            Float64, "/stage/x/torque_command", sensor_qos()
        )
        self.torque = torque
        self.period_s = period_s
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> "Source":
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            self.publisher.publish(Float64(data=self.torque))
            self.sent += 1
            time.sleep(self.period_s)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)


def test_while_the_driver_controller_is_enabled_an_external_command_is_refused(graph):
    stage, probe, currents = in_process_stage(graph)
    wait_simulated(stage.plant, 0.5, "the controller running")
    external = 0.003
    source = Source(graph, "external_source", external).start()
    try:
        status = wait_for(
            lambda: probe.driver_status(
                lambda s: int(values_of(s).get("commands_refused_other_source", "0")) > 10
            ),
            10,
            "refused commands in the diagnostics",
        )
    finally:
        source.stop()
    values = values_of(status)
    assert values["command_owner"] == "spring controller in this driver"
    assert values["controller_enabled"] == "True"
    assert "/external_source" in values["command_publishers"]
    assert pytest.approx(external / KT) not in currents.since(0)


def set_enabled(probe: Probe, enable: bool) -> Any:
    client = probe.create_client(SetBool, "/stage/zero_force/enable")
    return call_service(probe, client, SetBool.Request(data=enable))


def test_disabled_the_driver_controller_stops_and_external_commands_take_over(graph):
    stage, probe, currents = in_process_stage(graph)
    plant = stage.plant
    wait_simulated(plant, 0.5, "the controller running")
    assert any(c != 0.0 for c in currents.since(int(0.3 * RATE)))
    answer = set_enabled(probe, False)
    assert answer.success and "disabled" in answer.message
    mark = plant.samples
    # the guard's watchdog lets the controller's last command go: zero current for good
    wait_for(
        lambda: len(currents.since(mark)) > 300 and set(currents.since(mark)[-300:]) == {0.0},
        10,
        "0.3 s of zero current after disabling",
    )
    zero_from = plant.samples - 300
    torque = 0.002
    source = Source(graph, "external_source", torque).start()
    try:
        wait_for(
            lambda: pytest.approx(torque / KT, rel=1e-12) in currents.since(zero_from),
            10,
            "the external command applied",
        )
        status = wait_for(
            lambda: probe.driver_status(
                lambda s: values_of(s)["command_owner"] == "/external_source"
            ),
            10,
            "the external source as the owner",
        )
    finally:
        source.stop()
    assert values_of(status)["controller_enabled"] == "False"
    assert not stage.drivers[0].monitor.stopped
    # between the controller's last command and the source's first: no torque at all
    applied = currents.since(zero_from)
    first = applied.index(pytest.approx(torque / KT, rel=1e-12))
    assert set(applied[:first]) == {0.0}


def commanded_axis(graph: Graph) -> tuple[SimPlant, Any, SafetyProbe, CurrentRecord]:
    """The plant (the hand) and a driver taking external commands, in-process as in the stage.

    No controller in the driver; its watchdog is 0.5 s, so that a first source starved for a
    moment on a busy machine does not let the axis go (a silent holder loses it: by design).
    """
    plant = SimPlant(
        start=False,
        parameter_overrides=[
            Parameter("axes", value=["x"]),
            Parameter("rate_hz", value=RATE),
            Parameter("hand", value="slow_oscillation"),
        ],
    )
    driver = ActuatorDriver(
        axis="x",
        node_name="actuator_driver_x",
        backend=InProcessPlantBackend(plant),
        parameter_overrides=[
            Parameter("autostart", value=True),
            Parameter("sample_interval_s", value=1.0 / RATE),
            Parameter("activation_ramp_s", value=0.0),
            Parameter("diagnostics_period_s", value=0.2),
            Parameter("x.limits.watchdog_timeout_s", value=0.5),
        ],
    )
    currents = CurrentRecord(plant)
    probe = graph.add(SafetyProbe("safety_probe", plant))
    graph.add(driver)
    graph.add(plant)
    plant.start()
    return plant, driver, probe, currents


@pytest.mark.parametrize("second_period_s", [0.005, 0.001], ids=["as_fast", "faster"])
def test_two_command_sources_apply_neither_and_are_named(graph, second_period_s):
    """A second publisher starting while a first publishes: neither is applied, both named.

    Messages carry no publisher identity here, so the driver cannot tell
    the two streams apart (a faster one catches up with the holder's
    sequence numbers): zero torque, diagnostics ERROR naming both, until one
    stops; then the one left holds the axis again.
    """
    plant, driver, probe, currents = commanded_axis(graph)
    first_torque, second_torque = 0.002, 0.004
    first = Source(graph, "first_source", first_torque).start()
    second = None
    try:
        wait_for(
            lambda: pytest.approx(first_torque / KT, rel=1e-12) in currents.since(0),
            10,
            "the first source's command applied",
        )
        second = Source(graph, "second_source", second_torque, period_s=second_period_s)
        wait_for(
            lambda: second.publisher.get_subscription_count() >= 1, 10, "the driver subscribed"
        )
        mark = plant.samples
        second.start()
        status = wait_for(
            lambda: probe.driver_status(
                lambda s: s.level == DiagnosticStatus.ERROR and "two torque" in s.message
            ),
            10,
            "diagnostics ERROR naming two sources",
        )
        assert "/first_source" in status.message and "/second_source" in status.message
        assert "/second_source" in values_of(status)["command_publishers"]
        wait_for(lambda: currents.since(mark)[-1:] == [0.0], 10, "zero current")
        zero_from = plant.samples
        wait_for(lambda: plant.samples > zero_from + 0.5 * RATE, 10, "0.5 s more")
        assert set(currents.since(zero_from)) == {0.0}  # neither source is applied
        applied = currents.since(mark)
        second.stop()
        second = None
        wait_for(
            lambda: (
                pytest.approx(first_torque / KT, rel=1e-12) in currents.since(plant.samples - 5)
            ),
            10,
            "the first source's command applied again once it is alone",
        )
    finally:
        first.stop()
        if second is not None:
            second.stop()
    assert pytest.approx(second_torque / KT, rel=1e-12) not in applied
    assert not driver.monitor.stopped


# -- bumpless activation -------------------------------------------------------------------------


def test_activation_ramps_the_torque_in(graph):
    ramp_s = 0.5
    plant = graph.add(
        SimPlant(
            parameter_overrides=[Parameter("axes", value=["x"]), Parameter("rate_hz", value=500.0)]
        )
    )
    graph.add(
        ActuatorDriver(
            axis="x",
            node_name="actuator_driver_x",
            parameter_overrides=[Parameter("activation_ramp_s", value=ramp_s)],
        )
    )
    probe = graph.add(Probe("ramp_probe"))
    received: list[tuple[float, float]] = []  # (steady s at reception, A)
    probe.create_subscription(
        Float64,
        "/stage/x/hw/current_command",
        lambda msg: received.append((time.monotonic(), msg.data)),
        sensor_qos(1000),
    )
    change = probe.create_client(ChangeState, "/actuator_driver_x/change_state")

    def transition(transition_id: int) -> None:
        request = ChangeState.Request(transition=Transition(id=transition_id))
        assert call_service(probe, change, request).success

    transition(Transition.TRANSITION_CONFIGURE)
    torque = 0.002
    full = torque / KT
    source = Source(graph, "ramp_source", torque).start()
    try:
        wait_for(lambda: plant.samples > 100, 10, "the plant running")
        activated_s = time.monotonic()
        mark = len(received)
        transition(Transition.TRANSITION_ACTIVATE)
        wait_for(
            lambda: pytest.approx(full, rel=1e-12) in [c for _, c in received[mark:]],
            10,
            "the full command applied",
        )
    finally:
        source.stop()
    after = received[mark:]
    first_full = next(i for i, (_, c) in enumerate(after) if c == pytest.approx(full, rel=1e-12))
    ramp = [c for _, c in after[:first_full] if c != 0.0]
    assert len(ramp) > 10, "no ramp: the command came in at once"
    assert all(0.0 < c < full for c in ramp)
    assert ramp == sorted(ramp)  # rising (one command held, the share grows)
    # the full command cannot come before the ramp's time has passed since activation
    assert after[first_full][0] - activated_s >= ramp_s
