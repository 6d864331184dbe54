"""sim_plant: the simulated 2-DOF stage, looking like hardware to the drivers.

Both axes run the full RFSEA model (:class:`rfsea_core.AxisPlant`) at
``rate_hz``.  Per axis and sample it publishes the raw encoders on
``/stage/<a>/hw/encoders`` (counts, and the actual motor current applied from
that stamp on) and the load cell on ``/stage/<a>/load_cell`` (true external
force plus noise); it applies the latest ``/stage/<a>/hw/current_command``
(A) through the torque constant.  The external force is
``/stage/applied_force`` (held) plus an optional scripted profile plus,
with ``hand`` set, a simulated hand: it moves along one of the interaction
benchmark's motions and holds the load through a grip of
``hand_stiffness`` and ``hand_damping`` (the load cell sits in that grip).
Then the node also fits the impedance the hand feels, d_l = m a_l + b v_l
(from the true load motion), and reports it in its diagnostics and
:meth:`SimPlant.felt_impedance`: the closed loop of a zero-force controller
runs in the graph.

It behaves as a real drive would when its master dies: a current command
older than ``current_watchdog_s`` (steady clock) is replaced by zero, and
hard end stops ``end_stop_m`` either side of the start position hold the
load (a stiff, damped contact the load cell does not see).

The ``plant_*`` parameters are what a real stage has and the model lacks
(:class:`rfsea_core.plant.StageImperfections`: Coulomb and Stribeck friction
at the motor and the load, extra viscous friction, a torque constant off by
``plant_torque_constant_error``: the drive applies (1 + e) times the torque
the parameter file's Kt makes of the current).  They are the simulated
stage's truth; no observer or controller reads them.

``real_time_factor`` > 1 runs faster than real time; then ``publish_clock``
must be true and the other nodes run with ``use_sim_time``.

In one process (the ``stage`` executable) a driver may :meth:`SimPlant.connect`
to an axis instead: it then gets each reading by a direct call and writes the
current the same way (:class:`rfsea_ros.nodes.backends.InProcessPlantBackend`), as a
driver on a fieldbus would, without a DDS hop that could lose samples.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any, Callable

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from rfsea_core.errors import InputError, ParameterError, RfseaError
from rfsea_core.interaction import (
    HAND_MOTIONS,
    ApparentImpedance,
    Hand,
    HandCoupling,
    ImpedanceFit,
    hand_motion,
)
from rfsea_core.plant import (
    IMPERFECTION_DOCS,
    PERFECT_STAGE,
    AxisPlant,
    EndStops,
    SensorModel,
    StageImperfections,
)
from rfsea_core.safety_simulation import FAULTS, STALL_FAULT, STALL_S, Reading
from rfsea_core.scenarios import SCENARIOS

from ..canopen.settings import SETTINGS as CANOPEN_SETTINGS
from ..contract import (
    APPLIED_FORCE_TOPIC,
    current_command_topic,
    encoder_names,
    encoders_topic,
    load_cell_topic,
    split_stamp,
)
from ..ros.cdr import decode_float64
from ..ros.dataloop import DataLoop
from ..ros.diagnostics import OK, WARN, DiagnosticsPublisher, diagnostic_status
from ..ros.executable import node_main
from ..ros.parameters import (
    Setting,
    axis_help_rows,
    axis_list,
    axis_name,
    axis_params,
    current_values,
    declare_axis_parameters,
    declare_settings,
    encoder_geometry,
    help_rows,
    number,
    reject_unknown_overrides,
)
from ..ros.transport import (
    JointStatePublisher,
    WrenchPublisher,
    command_qos,
    data_subscription,
    sensor_qos,
)
from . import parameter_names
from .backends import EncoderReading

#: The bus settings the simulated drives share with the drivers (interface:=canopen).
DRIVE_BUS_SETTINGS = tuple(
    s
    for s in CANOPEN_SETTINGS
    if s.name in ("canopen.interface", "canopen.channel", "canopen.bitrate", "canopen.udp_port")
)

SUMMARY = __doc__.split("\n\n", 1)[1]

#: Scripted external-force profiles: the force profiles of the core scenarios.
PROFILES = {
    "none": None,
    "thesis": SCENARIOS["thesis_drive"].external_force,
    "slow_push": SCENARIOS["slow_push"].external_force,
    "fast_push": SCENARIOS["fast_push"].external_force,
    "chirp": SCENARIOS["chirp"].external_force,
}

#: The simulated stage's truth beyond the parameter file, for both axes: ``plant_<field>`` of
#: :class:`rfsea_core.plant.StageImperfections`.
PLANT_SETTINGS = tuple(
    Setting(f"plant_{name}", float(getattr(PERFECT_STAGE, name)), text)
    for name, text in IMPERFECTION_DOCS.items()
)


def stage_imperfections(values: dict[str, Any]) -> StageImperfections:
    """The ``plant_*`` parameters as :class:`StageImperfections` (errors name the parameter)."""
    fields = {}
    for name in IMPERFECTION_DOCS:
        key = f"plant_{name}"
        fields[name] = number(values[key], key)
    try:
        return StageImperfections(**fields)
    except ParameterError as err:
        raise ParameterError(str(err).replace("parameter '", "parameter 'plant_", 1)) from None


#: The plant's parameters (the per-axis Table 1 and encoder blocks come on top).
SETTINGS = (
    Setting("axes", ["x", "y"], "axes to simulate", dynamic_typing=True),
    Setting("rate_hz", 1000.0, "sample rate, Hz"),
    Setting(
        "real_time_factor",
        1.0,
        "simulated seconds per wall second (other than 1 needs publish_clock)",
    ),
    Setting("publish_clock", False, "publish /clock with the simulation time"),
    Setting("profile", "none", "scripted external force, N", choices=tuple(PROFILES)),
    Setting("profile_period_s", 0.0, "repeat the profile with this period, s (0: once)"),
    Setting(
        "hand",
        "none",
        "a simulated hand holding the load, moving along this motion",
        choices=("none", *(m.name for m in HAND_MOTIONS)),
    ),
    Setting("hand_stiffness", 2000.0, "the hand's grip stiffness, N/m"),
    Setting("hand_damping", 50.0, "the hand's grip damping, N s/m"),
    Setting("quantize", True, "round the encoders to whole counts"),
    Setting("motor_angle_noise_std", 0.0, "motor angle noise before quantization, rad"),
    Setting("spring_deformation_noise_std", 0.0, "spring deformation noise, m"),
    Setting("load_cell_noise_std", 0.0, "load cell noise, N"),
    Setting("seed", 0, "noise seed, an integer >= 0"),
    Setting("current_watchdog_s", 0.1, "a current command older than this is replaced by zero, s"),
    Setting(
        "end_stop_m", 0.1, "hard end stops this far either side of the start position, m (0: none)"
    ),
    Setting(
        "interface",
        "topics",
        "how the drivers reach the plant: topics (/stage/<a>/hw/), or canopen (simulated "
        "CiA 402 drives on canopen.interface and canopen.channel, stepped by the SYNC)",
        choices=("topics", "canopen"),
    ),
    Setting(
        "drive_node_ids",
        [1, 2],
        "interface canopen: node ids of the simulated drives of the axes x and y",
        dynamic_typing=True,
    ),
    Setting(
        "drive_rated_torque_mnm",
        100,
        "interface canopen: the simulated motors' rated torque (0x6076), mN m",
    ),
    *DRIVE_BUS_SETTINGS,
    *PLANT_SETTINGS,
    Setting(
        "fault",
        "none",
        "from fault_at_s on, the readings of fault_axis lie this way (the physics does not)",
        choices=("none", *FAULTS, STALL_FAULT),
    ),
    Setting("fault_axis", "x", "the axis whose readings the fault corrupts", dynamic_typing=True),
    Setting("fault_at_s", 2.0, "the fault starts at this simulated time, s"),
)


class SimPlant(Node):
    """Simulated stage; see the module docstring for topics and parameters.

    ``start=False`` holds the simulation until :meth:`start` (so that in-process
    drivers can connect first).
    """

    def __init__(self, *, start: bool = True, **kwargs: Any) -> None:
        super().__init__("sim_plant", **kwargs)
        declare_settings(self, SETTINGS)
        axes = axis_list(self.get_parameter("axes").value)
        for axis in axes:
            declare_axis_parameters(self, axis, encoder=True)
        reject_unknown_overrides(self, parameter_names())
        values = current_values(self)
        self.axes = axes
        rate = number(values["rate_hz"], "rate_hz", positive=True)
        factor = number(values["real_time_factor"], "real_time_factor", positive=True)
        seed = values["seed"]
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ParameterError(f"parameter 'seed' must be an integer >= 0, got {seed!r}")
        if factor != 1.0 and not values["publish_clock"]:
            raise ParameterError(
                "parameter 'real_time_factor' other than 1 needs publish_clock:=true "
                "(and use_sim_time:=true on the other nodes)"
            )
        self.dt = 1.0 / rate
        self._profile = PROFILES[values["profile"]]
        self._profile_period = number(values["profile_period_s"], "profile_period_s", minimum=0.0)
        self.hand: Hand | None = None
        if values["hand"] != "none":
            coupling = HandCoupling(
                number(values["hand_stiffness"], "hand_stiffness", positive=True),
                number(values["hand_damping"], "hand_damping", minimum=0.0),
            )
            self.hand = Hand(hand_motion(values["hand"]), coupling)
        self._felt = {a: ImpedanceFit() for a in axes}
        memory = self.FELT_MEMORY_S / self.dt
        self._felt_recent = {a: ImpedanceFit(memory_samples=memory) for a in axes}
        sensors = SensorModel(
            quantize=False,
            motor_angle_noise_std=values["motor_angle_noise_std"],
            spring_deformation_noise_std=values["spring_deformation_noise_std"],
            load_cell_noise_std=values["load_cell_noise_std"],
        )
        seeds = np.random.SeedSequence(seed).spawn(len(axes))
        self.params = {a: axis_params(values, a) for a in axes}
        self.geometry = {a: encoder_geometry(values, a) for a in axes}
        self.current_watchdog_s = number(
            values["current_watchdog_s"], "current_watchdog_s", positive=True
        )
        end_stop = number(values["end_stop_m"], "end_stop_m", minimum=0.0)
        stops = EndStops(travel_m=end_stop) if end_stop > 0 else None
        self.imperfections = stage_imperfections(values)
        self.plants = {
            a: AxisPlant(
                self.params[a],
                self.dt,
                substeps=1,
                sensors=sensors,
                seed=np.random.default_rng(s),
                end_stops=stops,
                imperfections=self.imperfections,
            )
            for a, s in zip(axes, seeds)
        }
        self._quantize = bool(values["quantize"])
        self._fault = SensorFaultInjection.from_values(values, axes, self.get_logger().warning)
        self._current = {a: 0.0 for a in axes}
        self._current_at = {a: -math.inf for a in axes}  # steady-clock time of the last command
        self._watchdog_zeroed = {a: 0 for a in axes}
        self._zeroed_at_window: dict[str, int] = {}
        self._applied = {a: 0.0 for a in axes}
        self._readers: dict[str, Callable[[EncoderReading], None]] = {}
        #: Called with (axis, stamp_ns, load cell force) for every sample (in-process observers).
        self.listeners: list[Callable[[str, int, float], None]] = []
        from geometry_msgs.msg import WrenchStamped
        from std_msgs.msg import Float64

        qos = sensor_qos()
        self.loop = loop = DataLoop(self)
        resolve = self.resolve_topic_name
        self._encoder_pubs = {
            a: JointStatePublisher(loop.node, resolve(encoders_topic(a)), encoder_names(a), qos)
            for a in axes
        }
        self._load_cell_pubs = {
            a: WrenchPublisher(loop.node, resolve(load_cell_topic(a)), qos) for a in axes
        }
        self.interface = values["interface"]
        for a in axes if self.interface == "topics" else ():
            loop.subscribe(
                Float64,
                current_command_topic(a),
                lambda raw, a=a: self._on_current(a, raw),
                command_qos(),
            )
        data_subscription(self, WrenchStamped, APPLIED_FORCE_TOPIC, self._on_applied_force, qos)
        self._publish_clock = bool(values["publish_clock"])
        if self._publish_clock:
            from rosgraph_msgs.msg import Clock as ClockMessage

            self._clock_msg = ClockMessage()
            self._clock_pub = loop.publisher(ClockMessage, "/clock", 10)
        self._diagnostics = DiagnosticsPublisher(self)
        # Paced on the steady clock (never on /clock, which this node may be the one to publish):
        # each tick steps as many samples as the wall time since the start asks for, a bounded
        # number at once, so that short stalls are caught up and a slow machine shows as a
        # real-time factor below the asked one in the diagnostics.
        self._factor = factor
        self._start_ns = time.time_ns()
        self._wall_start = time.monotonic()
        self._dt_ns = int(round(self.dt * 1e9))
        self._samples = 0
        self._window = (self._wall_start, 0)
        self.drives: dict[str, Any] = {}
        self._drive_network: Any = None
        self._axis_samples = {a: 0 for a in axes}
        if self.interface == "canopen":
            if factor != 1.0:
                raise ParameterError(
                    "parameter 'real_time_factor' must be 1 with interface:=canopen "
                    "(the drivers' SYNC paces the plant)"
                )
            self._open_drives(values)
        else:
            loop.every(max(self.dt / factor, 1e-3), self._tick)
        self.create_timer(
            1.0, self._publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        if start:
            self.start()
        self.get_logger().info(
            f"simulating axes {', '.join(axes)} at {rate:g} Hz, "
            f"real-time factor {factor:g}, profile {values['profile']}"
        )

    def start(self) -> None:
        """Start simulating (time zero is now)."""
        if not self.loop.running:
            self._start_ns = time.time_ns()
            self._wall_start = time.monotonic()
            self._window = (self._wall_start, 0)
            self.loop.start()

    def destroy_node(self) -> None:
        """Destroy the data loop (its thread and companion node), then the node."""
        self._close_drives()
        self.loop.destroy()
        super().destroy_node()

    # -- the drives' side ------------------------------------------------------------
    def _open_drives(self, values: dict[str, Any]) -> None:
        """One simulated CiA 402 drive per axis on the CAN bus, each stepping its axis on SYNC."""
        try:
            import canopen

            from ..canopen.drive_sim import SimulatedDrive
            from ..canopen.settings import bus_arguments
        except ImportError as err:
            raise ParameterError(
                f"parameter 'interface': canopen needs python-canopen and python-can ({err})"
            ) from None
        ids = values["drive_node_ids"]
        if (
            not isinstance(ids, (list, tuple))
            or len(ids) != 2
            or len(set(ids)) != 2
            or not all(isinstance(i, int) and 1 <= i <= 127 for i in ids)
        ):
            raise ParameterError(
                f"parameter 'drive_node_ids' must be two distinct node ids 1-127, got {ids!r}"
            )
        rated = values["drive_rated_torque_mnm"]
        if isinstance(rated, bool) or not isinstance(rated, int) or rated <= 0:
            raise ParameterError(
                f"parameter 'drive_rated_torque_mnm' must be an integer > 0, got {rated!r}"
            )
        arguments = bus_arguments(values)
        network = canopen.Network()
        try:
            network.connect(**arguments)
        except Exception as err:
            raise ParameterError(
                f"parameter 'canopen.interface': cannot open {arguments['interface']} "
                f"{arguments['channel']!r}: {err}"
            ) from None
        self._drive_network = network
        for axis in self.axes:
            node_id = ids[0 if axis == "x" else 1]
            self.drives[axis] = SimulatedDrive(
                network, node_id, _DriveAxis(self, axis), rated_torque_mnm=rated
            )
        self.get_logger().info(
            "simulated CiA 402 drives on "
            + f"{arguments['interface']} {arguments['channel']}: "
            + ", ".join(f"axis {a} node {d.node_id}" for a, d in self.drives.items())
        )

    def _close_drives(self) -> None:
        for drive in self.drives.values():
            drive.stop()
        self.drives = {}
        if self._drive_network is not None:
            self._drive_network.disconnect()
            self._drive_network = None

    def step_on_sync(self, axis: str, torque_nm: float) -> tuple[float, float]:
        """One sample of ``axis`` when its drive gets a SYNC (interface canopen); counts."""
        k = self._axis_samples[axis]
        self._axis_samples[axis] = k + 1
        if k == 0 and all(n == 0 for a, n in self._axis_samples.items() if a != axis):
            self._start_ns = time.time_ns()
            self._wall_start = time.monotonic()
            self._window = (self._wall_start, 0)
        t = k * self.dt
        current = torque_nm / self.params[axis].torque_constant
        self._current[axis] = current
        counts = self._step_axis(
            axis, self._start_ns + k * self._dt_ns, t, self._scripted_force(t), current
        )
        self._samples = min(self._axis_samples.values())
        return counts

    def _on_current(self, axis: str, raw: bytes) -> None:
        try:
            value = decode_float64(raw)
        except RfseaError:
            return
        self.command_current(axis, value)

    def command_current(self, axis: str, amperes: float) -> None:
        """Set an axis's motor current, A (non-finite: zero).

        It holds for ``current_watchdog_s``.
        """
        self._current[axis] = amperes if math.isfinite(amperes) else 0.0
        self._current_at[axis] = time.monotonic()

    def connect(self, axis: str, on_reading: Callable[[EncoderReading], None]) -> None:
        """Deliver the axis's readings to ``on_reading`` by direct call (no hw/encoders topic)."""
        if axis not in self.plants:
            raise ParameterError(f"sim_plant simulates axes {', '.join(self.axes)}, not {axis!r}")
        self._readers[axis] = on_reading

    def disconnect(self, axis: str) -> None:
        """Stop delivering the axis's readings by direct call (back to the hw/encoders topic)."""
        self._readers.pop(axis, None)

    @property
    def simulated_s(self) -> float:
        """Simulated time so far, s."""
        return self._samples * self.dt

    @property
    def wall_s(self) -> float:
        """Wall time since the simulation started, s."""
        return time.monotonic() - self._wall_start

    @property
    def samples(self) -> int:
        """Samples simulated so far (per axis)."""
        return self._samples

    def _on_applied_force(self, msg: Any) -> None:
        force = msg.wrench.force
        for axis in self.axes:
            value = float(getattr(force, axis))
            self._applied[axis] = value if math.isfinite(value) else 0.0

    def _scripted_force(self, t: float) -> float:
        if self._profile is None:
            return 0.0
        if self._profile_period > 0:
            t = math.fmod(t, self._profile_period)
        return float(self._profile(np.asarray(t)))

    #: Most samples stepped in one tick when catching up.
    MAX_CATCH_UP = 20

    #: Start-up left out of the felt-impedance fit, s.
    FELT_SKIP_S = 0.2

    #: The diagnostics' felt impedance is over roughly the last this many seconds.
    FELT_MEMORY_S = 5.0

    def felt_impedance(self, axis: str, recent: bool = False) -> ApparentImpedance | None:
        """The impedance the simulated hand has felt on ``axis`` (None: no hand, no fit).

        Over the whole run, or with ``recent`` over about the last
        :data:`FELT_MEMORY_S` (what the diagnostics show: a controller
        enabled later is then seen alone).
        """
        if self.hand is None:
            return None
        try:
            return (self._felt_recent if recent else self._felt)[axis].result()
        except InputError:
            return None

    def _tick(self) -> None:
        due = int((time.monotonic() - self._wall_start) * self._factor / self.dt) + 1
        for _ in range(min(due - self._samples, self.MAX_CATCH_UP)):
            self._step()

    def _step(self) -> None:
        k = self._samples
        stamp = self._start_ns + k * self._dt_ns
        t = k * self.dt
        if self._publish_clock:
            clock = self._clock_msg.clock
            clock.sec, clock.nanosec = split_stamp(stamp)
            self._clock_pub.publish(self._clock_msg)
        scripted = self._scripted_force(t)
        stale_before = time.monotonic() - self.current_watchdog_s
        for axis in self.axes:
            if self._current_at[axis] < stale_before and self._current[axis] != 0.0:
                self._current[axis] = 0.0  # the drive's own watchdog: its master went quiet
                self._watchdog_zeroed[axis] += 1
            current = self._current[axis]
            counts = self._step_axis(axis, stamp, t, scripted, current)
            reading = self._reading(axis, stamp, counts)
            for seen, seen_current in self._fault.deliver(axis, t, reading, current):
                self._deliver(axis, seen, seen_current)
        self._samples += 1

    def _reading(self, axis: str, stamp: int, counts: tuple[float, float]) -> Reading:
        """The reading the encoders' counts say (stamp ns, motor angle rad, spring m)."""
        geometry = self.geometry[axis]
        return (
            stamp,
            counts[0] * geometry.motor_angle_per_count,
            counts[1] * geometry.spring_deformation_per_count,
        )

    def _deliver(self, axis: str, reading: Reading, current: float) -> None:
        """Hand one reading to the axis's driver: counts, on hw/encoders or by direct call."""
        stamp, angle, deformation = reading
        geometry = self.geometry[axis]
        if self._quantize:
            counts = geometry.to_counts(angle, deformation)
        else:
            counts = (
                angle / geometry.motor_angle_per_count,
                deformation / geometry.spring_deformation_per_count,
            )
        reader = self._readers.get(axis)
        if reader is None:
            self._encoder_pubs[axis].publish(
                stamp, [float(counts[0]), float(counts[1])], [current, 0.0]
            )
        else:
            reader(EncoderReading(stamp, float(counts[0]), float(counts[1]), current))

    def _step_axis(
        self, axis: str, stamp: int, t: float, scripted: float, current: float
    ) -> tuple[float, float]:
        """One sample of one axis under ``current`` (A); its encoders, counts."""
        torque = self.params[axis].torque_constant * current
        force = self._applied[axis] + scripted
        plant = self.plants[axis]
        if self.hand is not None:
            velocity = plant.load_velocity
            hand_force = self.hand.force(t, plant.load_position, velocity)
            force += hand_force
            if t >= self.FELT_SKIP_S:
                acceleration = plant.load_acceleration(torque, force)
                self._felt[axis].add(hand_force, velocity, acceleration, torque)
                self._felt_recent[axis].add(hand_force, velocity, acceleration, torque)
        sample = plant.step(torque, force)
        angle, deformation = sample.motor_angle, sample.spring_deformation
        geometry = self.geometry[axis]
        if self._quantize:
            counts = geometry.to_counts(angle, deformation)
        else:  # fractional counts: the exact positions, for tests of the estimator alone
            counts = (
                angle / geometry.motor_angle_per_count,
                deformation / geometry.spring_deformation_per_count,
            )
        self._load_cell_pubs[axis].publish_axis(stamp, axis, sample.load_cell)
        for listener in self.listeners:
            listener(axis, stamp, sample.load_cell)
        return float(counts[0]), float(counts[1])

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        window_start, window_samples = self._window
        self._window = (now, self._samples)
        achieved = (self._samples - window_samples) * self.dt / max(now - window_start, 1e-9)
        lag = (now - self._wall_start) * self._factor - self._samples * self.dt
        zeroed = {a: n - self._zeroed_at_window.get(a, 0) for a, n in self._watchdog_zeroed.items()}
        self._zeroed_at_window = dict(self._watchdog_zeroed)
        stopped = [
            a
            for a, plant in self.plants.items()
            if plant.end_stops is not None and abs(plant.load_position) > plant.end_stops.travel_m
        ]
        level, message = OK, "simulating"
        if any(zeroed.values()):
            level, message = (
                WARN,
                (
                    "current commands stopped on axis "
                    + ", ".join(a for a, n in zeroed.items() if n)
                    + ": the drive's watchdog zeroed the current"
                ),
            )
        elif stopped:
            level, message = WARN, f"load against its end stop on axis {', '.join(stopped)}"
        elif achieved < 0.95 * self._factor:
            level, message = (
                WARN,
                (
                    f"falling behind: {achieved:.2f} simulated s per wall s "
                    f"(asked {self._factor:g}), {lag:.2f} s behind"
                ),
            )
        status = diagnostic_status(
            "rfsea sim_plant",
            "rfsea_sim",
            level,
            message,
            {
                "samples": self._samples,
                "sim_time_s": f"{self._samples * self.dt:.3f}",
                "real_time_factor": f"{achieved:.3f}",
                "lag_s": f"{lag:.3f}",
                **{f"{a}_current_a": f"{self._current[a]:.4f}" for a in self.axes},
                **{f"{a}_watchdog_zeroed": self._watchdog_zeroed[a] for a in self.axes},
                **{
                    f"{a}_load_position_m": f"{self.plants[a].load_position:.5f}" for a in self.axes
                },
                **{f"{a}_applied_force_n": f"{self._applied[a]:.3f}" for a in self.axes},
                **self._felt_values(),
            },
        )
        self._diagnostics.publish([status])

    def _felt_values(self) -> dict[str, str]:
        values = {}
        for axis in self.axes:
            felt = self.felt_impedance(axis, recent=True)
            if felt is not None:
                values[f"{axis}_felt_mass_kg"] = f"{felt.mass:.2f}"
                values[f"{axis}_felt_damping_ns_per_m"] = f"{felt.damping:.1f}"
                values[f"{axis}_hand_peak_force_n"] = f"{felt.peak_force:.2f}"
        return values


class _DriveAxis:
    """One axis of the plant behind its simulated drive (rfsea_ros.canopen.drive_sim.DrivePlant)."""

    def __init__(self, plant: SimPlant, axis: str) -> None:
        self._plant, self._axis = plant, axis

    def step(self, torque_nm: float) -> tuple[int, int]:
        motor, spring = self._plant.step_on_sync(self._axis, torque_nm)
        return int(round(motor)), int(round(spring))


Delivery = tuple[Reading, float]  # a reading (stamp ns, motor angle rad, spring m) and its A


class SensorFaultInjection:
    """The ``fault`` parameters: one axis's readings lie from ``fault_at_s`` (simulated) on.

    A fault of :data:`rfsea_core.safety_simulation.FAULTS` maps each reading
    (stamp ns, motor angle rad, spring deformation m, before the encoders
    count it) with the one at the fault's start; ``stall_then_burst`` holds
    the readings back for ``STALL_S`` of wall time, then delivers them all at
    once (and the next ones as usual).  The plant's physics, its load cell and
    the current each reading reports are never touched: a lying sensor, as
    :func:`rfsea_core.safety_simulation.simulate_fault` has it.
    """

    def __init__(
        self, fault: str, axis: str, at_s: float, warn: Callable[[str], Any] | None = None
    ) -> None:
        self.fault, self.axis, self.at_s = fault, axis, at_s
        self._warn = warn
        self._start: Reading | None = None
        self._held: list[Delivery] = []
        self._stall_from: float | None = None  # steady s
        self._stall_over = False

    @classmethod
    def from_values(
        cls, values: dict[str, Any], axes: list[str], warn: Callable[[str], Any] | None = None
    ) -> "SensorFaultInjection":
        """The injection the parameters ask for; ParameterError naming a bad one."""
        axis = axis_name(values["fault_axis"], "fault_axis")
        at_s = number(values["fault_at_s"], "fault_at_s", minimum=0.0)
        fault = str(values["fault"])
        if fault != "none" and axis not in axes:
            raise ParameterError(
                f"parameter 'fault_axis' is {axis!r}, but sim_plant simulates only "
                f"{', '.join(axes)}"
            )
        return cls(fault, axis, at_s, warn)

    @property
    def started(self) -> bool:
        """Whether the fault has begun."""
        return self._start is not None

    def deliver(self, axis: str, t: float, reading: Reading, current: float) -> list[Delivery]:
        """What the axis's encoders deliver now for its true ``reading`` at simulated ``t``, s."""
        if self.fault == "none" or axis != self.axis or t < self.at_s:
            return [(reading, current)]
        if self._start is None:
            self._start = reading
            if self._warn is not None:
                self._warn(f"axis {axis}: fault '{self.fault}' injected at {t:.3f} s (simulated)")
        if self.fault != STALL_FAULT:
            return [(FAULTS[self.fault].corrupt(reading, self._start), current)]
        if self._stall_over:
            return [(reading, current)]
        now = time.monotonic()
        if self._stall_from is None:
            self._stall_from = now
        self._held.append((reading, current))
        if now - self._stall_from < STALL_S:
            return []
        self._stall_over = True
        burst, self._held = self._held, []
        return burst


def main(argv: list[str] | None = None) -> int:
    """The ``sim_plant`` executable: ``--help``, or the node spun until stopped.

    Returns the exit status.
    """
    return node_main(
        "sim_plant", SUMMARY, help_rows(SETTINGS) + axis_help_rows(encoder=True), SimPlant, argv
    )


if __name__ == "__main__":
    sys.exit(main())
