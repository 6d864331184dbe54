"""Plant simulator: one RFSEA axis or the 2-axis stage, with encoder quantization.

Timing convention (shared with the observers and the ROS topics): sample ``k``
is taken at ``t_k = k dt``; it reports the encoders at ``t_k`` and the motor
torque that is applied from ``t_k`` until ``t_{k+1}`` (zero-order hold).

The integration is exact for inputs held over each sub-step (matrix
exponential of :func:`rfsea_core.model.discretize_zoh`); with ``substeps`` > 1 an
external force given as a function of time is re-evaluated inside each sample.

A real stage is not the observers' model: :class:`StageImperfections` adds
what the model lacks (Coulomb and Stribeck friction at the motor and at the
load, extra viscous friction, a torque constant off its data-sheet value).
Friction is integrated as a set-valued force held over each sub-step and
solved implicitly for the sub-step's end velocity (a time-stepping scheme in
the manner of Moreau): an element whose end velocity can be brought to zero
by a friction force within its breakaway level sticks exactly (velocity 0,
no chattering sign), otherwise it slides with its kinetic level opposite to
its end velocity.  The two elements (motor and load) are coupled through the
mass matrix and are solved together by projected Gauss-Seidel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Mapping, NamedTuple, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError, ParameterError
from .model import continuous_state_space, discretize_zoh
from .params import ActuatorParams
from .validation import (
    check_interval,
    finite_number,
    non_negative_number,
    positive_integer,
    positive_number,
)

#: A signal is a constant, an array with one value per sample, or a function of
#: time (seconds, numpy array in, array out).
Signal = Union[float, ArrayLike, Callable[[NDArray[np.float64]], NDArray[np.float64]]]


@dataclass(frozen=True)
class SensorModel:
    """What the sensors add to the true motion.

    Attributes
    ----------
    quantize : bool
        Round encoder readings to the quanta of :class:`ActuatorParams`.
    motor_angle_noise_std : float
        White noise on the motor angle before quantization, rad.
    spring_deformation_noise_std : float
        White noise on the spring deformation before quantization, m.
    load_cell_noise_std : float
        White noise of the reference load cell, N.
    """

    quantize: bool = True
    motor_angle_noise_std: float = 0.0
    spring_deformation_noise_std: float = 0.0
    load_cell_noise_std: float = 0.0

    def __post_init__(self) -> None:
        for name in (
            "motor_angle_noise_std",
            "spring_deformation_noise_std",
            "load_cell_noise_std",
        ):
            non_negative_number(getattr(self, name), name)


@dataclass(frozen=True)
class EndStops:
    """Hard mechanical stops of the load, symmetric about the start position.

    Beyond ``travel_m`` the frame pushes the load back like a stiff, damped
    contact (it only pushes, never pulls): F = -k (|x_l| - travel) - b v_l
    towards the middle, while in contact.  The force acts on the load as an
    external force does; a load cell between hand and load does not see it.

    Attributes
    ----------
    travel_m : float
        Load travel from the start position to either stop, m.
    stiffness : float
        Contact stiffness, N/m.
    damping : float
        Contact damping, N s/m.
    """

    travel_m: float = 0.1
    stiffness: float = 2e5
    damping: float = 5e3

    def __post_init__(self) -> None:
        for name in ("travel_m", "stiffness", "damping"):
            positive_number(getattr(self, name), name)

    def force(self, load_position: float, load_velocity: float) -> float:
        """The stops' force on the load, N (0 between them)."""
        if load_position > self.travel_m:
            return min(
                0.0,
                -self.stiffness * (load_position - self.travel_m) - self.damping * load_velocity,
            )
        if load_position < -self.travel_m:
            return max(
                0.0,
                -self.stiffness * (load_position + self.travel_m) - self.damping * load_velocity,
            )
        return 0.0


@dataclass(frozen=True)
class StageImperfections:
    """What the simulated stage has and the observers' model lacks: its truth, SI units.

    Never read by an observer (the parameter file's :class:`ActuatorParams` is
    what they know).  Friction force of each element (motor: on theta_m
    relative to the housing; load: on x_l against the ground), opposite to its
    velocity v::

        F(v) = coulomb + stribeck exp(-(v / stribeck_velocity)^2) + viscous |v|

    so an element at rest breaks away at ``coulomb + stribeck`` and slides at
    ``coulomb`` once fast.

    Attributes
    ----------
    motor_coulomb_friction : float
        Coulomb friction torque at the motor, N m.
    load_coulomb_friction : float
        Coulomb friction force at the load, N.
    motor_stribeck_friction : float
        Breakaway torque above the Coulomb level at rest (Stribeck), N m.
    load_stribeck_friction : float
        Breakaway force above the Coulomb level at rest (Stribeck), N.
    motor_stribeck_velocity : float
        Velocity scale of the motor's Stribeck decay, rad/s.
    load_stribeck_velocity : float
        Velocity scale of the load's Stribeck decay, m/s.
    motor_viscous_friction : float
        Viscous friction at the motor beyond the model's Bm, N m s/rad.
    load_viscous_friction : float
        Viscous friction at the load beyond the model's Bl, N s/m.
    torque_constant_error : float
        Relative error of the torque constant: the drive applies
        (1 + e) times the torque it records (+0.1: 10 % more), > -1.
    """

    motor_coulomb_friction: float = 0.0
    load_coulomb_friction: float = 0.0
    motor_stribeck_friction: float = 0.0
    load_stribeck_friction: float = 0.0
    motor_stribeck_velocity: float = 1.0
    load_stribeck_velocity: float = 1e-3
    motor_viscous_friction: float = 0.0
    load_viscous_friction: float = 0.0
    torque_constant_error: float = 0.0

    def __post_init__(self) -> None:
        for name in IMPERFECTION_DOCS:
            if name == "torque_constant_error":
                value = finite_number(
                    self.torque_constant_error, name, what=IMPERFECTION_DOCS[name]
                )
                if value <= -1.0:
                    raise ParameterError(
                        f"parameter '{name}' ({IMPERFECTION_DOCS[name]}) must be > -1 "
                        f"(the drive would apply no or a reversed torque), got {value!r}"
                    )
            else:
                value = finite_number(
                    getattr(self, name),
                    name,
                    positive=name.endswith("stribeck_velocity"),
                    minimum=0.0,
                    what=IMPERFECTION_DOCS[name],
                )
            object.__setattr__(self, name, value)

    @property
    def has_friction(self) -> bool:
        """Whether either element has Coulomb or Stribeck friction (the set-valued part)."""
        return any(
            getattr(self, f"{element}_{kind}_friction") > 0.0
            for element in ("motor", "load")
            for kind in ("coulomb", "stribeck")
        )

    def motor_friction_level(self, motor_velocity: float) -> float:
        """Magnitude of the motor's dry friction at this velocity, N m (breakaway at rest)."""
        v = motor_velocity / self.motor_stribeck_velocity
        return self.motor_coulomb_friction + self.motor_stribeck_friction * math.exp(-v * v)

    def load_friction_level(self, load_velocity: float) -> float:
        """Magnitude of the load's dry friction at this velocity, N (breakaway at rest)."""
        v = load_velocity / self.load_stribeck_velocity
        return self.load_coulomb_friction + self.load_stribeck_friction * math.exp(-v * v)

    def true_params(self, params: ActuatorParams) -> ActuatorParams:
        """The axis as it truly is: the model's damping plus the extra viscous friction."""
        if not (self.motor_viscous_friction or self.load_viscous_friction):
            return params
        return params.replace(
            motor_damping=params.motor_damping + self.motor_viscous_friction,
            load_damping=params.load_damping + self.load_viscous_friction,
        )


#: Description and unit of every :class:`StageImperfections` field (the ROS nodes
#: declare them as ``plant_<name>``).
IMPERFECTION_DOCS: dict[str, str] = {
    "motor_coulomb_friction": "the simulated stage's Coulomb friction at the motor, N m",
    "load_coulomb_friction": "the simulated stage's Coulomb friction at the load, N",
    "motor_stribeck_friction": "breakaway torque above the Coulomb level at rest (Stribeck), N m",
    "load_stribeck_friction": "breakaway force above the Coulomb level at rest (Stribeck), N",
    "motor_stribeck_velocity": "velocity scale of the motor's Stribeck decay, rad/s",
    "load_stribeck_velocity": "velocity scale of the load's Stribeck decay, m/s",
    "motor_viscous_friction": "viscous friction at the motor beyond the model's, N m s/rad",
    "load_viscous_friction": "viscous friction at the load beyond the model's, N s/m",
    "torque_constant_error": "torque constant error, fraction: applied = (1 + e) x recorded torque",
}

#: A perfect stage: exactly the model.
PERFECT_STAGE = StageImperfections()

#: Most projected Gauss-Seidel sweeps of the friction solve (two elements converge in a few).
FRICTION_SWEEPS = 30


def quantize(value: ArrayLike, quantum: float) -> NDArray[np.float64]:
    """Round to the nearest multiple of ``quantum`` (no-op for quantum 0)."""
    v = np.asarray(value, dtype=float)
    return v if quantum == 0.0 else np.round(v / quantum) * quantum


class AxisSample(NamedTuple):
    """One sample of one axis, as the hardware and a reference sensor see it."""

    stamp_ns: int
    motor_angle: float  # measured theta_m, rad
    spring_deformation: float  # measured x_s, m
    motor_torque: float  # tau_m applied from this stamp on, N m
    load_cell: float  # reference force sensor, N
    external_force: float  # true d_l at this stamp, N
    state: NDArray[np.float64]  # true [theta_m, x_s, theta_m', x_s']


class SimulationResult(NamedTuple):
    """A batch simulation, one row per sample (see module docstring for timing)."""

    stamps_ns: NDArray[np.int64]
    motor_angle: NDArray[np.float64]
    spring_deformation: NDArray[np.float64]
    motor_torque: NDArray[np.float64]
    load_cell: NDArray[np.float64]
    external_force: NDArray[np.float64]
    states: NDArray[np.float64]

    @property
    def times(self) -> NDArray[np.float64]:
        """Sample times in seconds."""
        return self.stamps_ns.astype(np.float64) * 1e-9


class AxisPlant:
    """One RFSEA axis, advanced one sample at a time.

    Parameters
    ----------
    params : ActuatorParams
        The physical axis.
    dt : float
        Sample interval, s.
    substeps : int
        Integration steps per sample (exact for held inputs; > 1 only matters
        when a force is given as a function of time).
    sensors : SensorModel
        Quantization and noise.
    seed : int or numpy Generator or None
        Noise generator.
    initial_state : array_like of 4, optional
        ``[theta_m, x_s, theta_m', x_s']`` at t = 0 (default at rest, zero).
    end_stops : EndStops or None
        Hard stops of the load (default none: free travel).  While the load
        is in contact, every sub-step re-evaluates the stops' force.
    imperfections : StageImperfections
        What the stage has beyond ``params`` (default none: the stage is the
        model).  ``step`` takes the recorded (commanded) torque; the drive
        applies ``1 + torque_constant_error`` times it.  With friction every
        sub-step solves the friction forces (see the module docstring), so
        ``substeps`` sets the friction's time resolution too.
    """

    def __init__(
        self,
        params: ActuatorParams,
        dt: float = 1e-3,
        *,
        substeps: int = 1,
        sensors: SensorModel = SensorModel(),
        seed: int | np.random.Generator | None = 0,
        initial_state: ArrayLike | None = None,
        end_stops: EndStops | None = None,
        imperfections: StageImperfections = PERFECT_STAGE,
    ) -> None:
        check_interval(dt)
        positive_integer(substeps, "substeps")
        if not isinstance(imperfections, StageImperfections):
            raise ParameterError(
                f"imperfections must be StageImperfections, got {type(imperfections).__name__}"
            )
        self.params = params
        self.imperfections = imperfections
        self._torque_gain = 1.0 + imperfections.torque_constant_error
        self._friction = imperfections.has_friction
        self.dt = float(dt)
        self.substeps = substeps
        self.sensors = sensors
        self.end_stops = end_stops
        self._rng = np.random.default_rng(seed)
        self._continuous = continuous_state_space(imperfections.true_params(params))
        self._sub = discretize_zoh(self._continuous, self.dt / substeps)
        b, n = self._sub.B, params.transmission_ratio
        #: Sub-step end velocities [theta_m', x_l'] per held friction [torque, load force].
        self._friction_response = (
            (float(b[2, 0]), float(b[2, 1])),
            (float(b[3, 0] + b[2, 0] / n), float(b[3, 1] + b[2, 1] / n)),
        )
        self._full = discretize_zoh(self._continuous, self.dt)
        self._sub_offsets = np.arange(substeps, dtype=np.float64) * (self.dt / substeps)
        self._dt_ns = int(round(self.dt * 1e9))
        self.reset(initial_state)

    def reset(self, initial_state: ArrayLike | None = None) -> None:
        """Back to t = 0 with the given (or zero) state."""
        state = np.zeros(4) if initial_state is None else np.asarray(initial_state, dtype=float)
        if state.shape != (4,):
            raise InputError(f"initial_state must have shape (4,), got {state.shape}")
        self.state = state.copy()
        self.sample_index = 0
        #: The friction [motor torque N m, load force N] of the last sub-step (0 before any).
        self.friction = (0.0, 0.0)

    @property
    def stamp_ns(self) -> int:
        """Stamp of the sample the next :meth:`step` reports."""
        return self.sample_index * self._dt_ns

    def step(
        self,
        motor_torque: float,
        external_force: float | Callable[[NDArray[np.float64]], ArrayLike],
    ) -> AxisSample:
        """Measure at the current time, then advance one sample.

        ``motor_torque`` (the recorded, commanded torque) is held over the
        sample.  ``external_force`` is either
        a number (held) or a function of time evaluated at each sub-step start.
        """
        t0 = self.sample_index * self.dt
        if callable(external_force):
            forces = _evaluate(external_force, t0 + self._sub_offsets, "external_force")
        else:
            forces = np.full(self.substeps, _finite(external_force, "external_force"))
        motor_torque = _finite(motor_torque, "motor_torque")
        sample = self._measure(motor_torque, float(forces[0]))
        self._advance(float(motor_torque), forces)
        return sample

    def _measure(self, motor_torque: float, external_force: float) -> AxisSample:
        p, sensors, x = self.params, self.sensors, self.state
        angle, deformation = x[0], x[1]
        if sensors.motor_angle_noise_std:
            angle += sensors.motor_angle_noise_std * self._rng.standard_normal()
        if sensors.spring_deformation_noise_std:
            deformation += sensors.spring_deformation_noise_std * self._rng.standard_normal()
        if sensors.quantize:
            angle = float(quantize(angle, p.motor_angle_quantum))
            deformation = float(quantize(deformation, p.spring_deformation_quantum))
        load_cell = external_force
        if sensors.load_cell_noise_std:
            load_cell += sensors.load_cell_noise_std * self._rng.standard_normal()
        return AxisSample(
            self.stamp_ns,
            float(angle),
            float(deformation),
            float(motor_torque),
            float(load_cell),
            float(external_force),
            x.copy(),
        )

    @property
    def load_position(self) -> float:
        """True load position x_l = x_s + theta_m / Nm, m."""
        return float(self.state[1] + self.state[0] / self.params.transmission_ratio)

    @property
    def load_velocity(self) -> float:
        """True load velocity x_l' = x_s' + theta_m' / Nm, m/s."""
        return float(self.state[3] + self.state[2] / self.params.transmission_ratio)

    def load_acceleration(self, motor_torque: float, external_force: float) -> float:
        """True load acceleration x_l'' now under the given torque (N m) and force (N), m/s^2.

        ``motor_torque`` is the recorded one (the torque constant's error is
        applied); the end stops' force is included while the load touches
        one, and the friction of the last sub-step.
        """
        a, b = self._continuous.A, self._continuous.B
        motor_friction, load_friction = self.friction
        inputs = np.array(
            [
                motor_torque * self._torque_gain + motor_friction,
                external_force + self._stop_force() + load_friction,
            ]
        )
        derivative = a @ self.state + b @ inputs
        return float(derivative[3] + derivative[2] / self.params.transmission_ratio)

    def _stop_force(self) -> float:
        x, n = self.state, self.params.transmission_ratio
        return self.end_stops.force(x[1] + x[0] / n, x[3] + x[2] / n) if self.end_stops else 0.0

    def _advance(self, motor_torque: float, forces: NDArray[np.float64]) -> None:
        motor_torque *= self._torque_gain  # what the drive applies
        if self._friction:
            self._advance_with_friction(motor_torque, forces)
            self.sample_index += 1
            return
        if self.end_stops is not None and (self._stop_force() != 0.0 or self._near_stop()):
            a, b = self._sub.A, self._sub.B
            for force in forces:
                self.state = a @ self.state + b @ np.array(
                    [motor_torque, force + self._stop_force()]
                )
        elif np.all(forces == forces[0]):
            self.state = self._full.A @ self.state + self._full.B @ np.array(
                [motor_torque, forces[0]]
            )
        else:
            a, b = self._sub.A, self._sub.B
            for force in forces:
                self.state = a @ self.state + b @ np.array([motor_torque, force])
        self.sample_index += 1

    def _advance_with_friction(self, motor_torque: float, forces: NDArray[np.float64]) -> None:
        """Sub-steps with the friction forces solved for each (see the module docstring)."""
        a, b = self._sub.A, self._sub.B
        torque_column, force_column = b[:, 0], b[:, 1]
        for force in forces:
            if self.end_stops is not None:
                force = force + self._stop_force()
            free = a @ self.state + torque_column * motor_torque + force_column * force
            motor_friction, load_friction = self._friction_forces(free)
            self.state = free + torque_column * motor_friction + force_column * load_friction
            self.friction = (motor_friction, load_friction)

    def _friction_forces(self, free: NDArray[np.float64]) -> tuple[float, float]:
        """Friction [torque at the motor, force at the load] held over the coming sub-step.

        ``free`` is the state the sub-step ends in without friction; with
        friction f the end velocities are v = v_free + W f (W:
        ``_friction_response``).  Each element either sticks (its end velocity
        0, |f| within its level at the start velocity: breakaway at rest) or
        slides (|f| = its level, opposite to its end velocity): the
        complementarity problem of implicit set-valued friction, solved by
        projected Gauss-Seidel (W is about h J M^-1 J', positive definite).
        """
        imperfections, x, n = self.imperfections, self.state, self.params.transmission_ratio
        motor_velocity, load_velocity = float(x[2]), float(x[3] + x[2] / n)
        levels = (
            imperfections.motor_friction_level(motor_velocity),
            imperfections.load_friction_level(load_velocity),
        )
        free_velocity = (float(free[2]), float(free[3] + free[2] / n))
        w = self._friction_response
        friction = [0.0, 0.0]
        for _ in range(FRICTION_SWEEPS):
            change = 0.0
            for i in (0, 1):
                level = levels[i]
                if level == 0.0:
                    continue
                other = 1 - i
                velocity = free_velocity[i] + w[i][other] * friction[other]
                if abs(velocity) <= w[i][i] * level:
                    new = -velocity / w[i][i]  # sticks: the force that stops it
                else:
                    new = -level if velocity > 0.0 else level  # slides
                change = max(change, abs(new - friction[i]) / level)
                friction[i] = new
            if change < 1e-12:
                break
        return friction[0], friction[1]

    def _near_stop(self) -> bool:
        """Whether the load could reach a stop within this sample (sub-steps then check contact)."""
        x, n = self.state, self.params.transmission_ratio
        reach = abs(x[3] + x[2] / n) * self.dt
        travel = self.end_stops.travel_m if self.end_stops is not None else math.inf
        return bool(abs(x[1] + x[0] / n) + reach >= travel)


def simulate(
    params: ActuatorParams,
    n_samples: int,
    dt: float = 1e-3,
    *,
    motor_torque: Signal = 0.0,
    external_force: Signal = 0.0,
    substeps: int = 10,
    sensors: SensorModel = SensorModel(),
    seed: int | np.random.Generator | None = 0,
    initial_state: ArrayLike | None = None,
    imperfections: StageImperfections = PERFECT_STAGE,
) -> SimulationResult:
    """Simulate ``n_samples`` samples of one axis (the batch form of :class:`AxisPlant`).

    ``motor_torque`` is held over each sample (ZOH, as a drive applies it; it
    is the recorded torque, see ``imperfections``); a
    function of time is sampled at the sample stamps.  ``external_force`` given
    as a function of time is evaluated at every sub-step; as an array it is
    held over each sample.
    """
    if not (isinstance(n_samples, (int, np.integer)) and n_samples >= 1):
        raise InputError(f"n_samples must be an integer >= 1, got {n_samples!r}")
    plant = AxisPlant(
        params,
        dt,
        substeps=substeps,
        sensors=sensors,
        seed=seed,
        initial_state=initial_state,
        imperfections=imperfections,
    )
    times = np.arange(n_samples, dtype=np.float64) * plant.dt
    torques = _per_sample(motor_torque, times, "motor_torque")
    if callable(external_force):
        forces = _evaluate(
            external_force, times[:, None] + plant._sub_offsets[None, :], "external_force"
        )
    else:
        forces = np.repeat(
            _per_sample(external_force, times, "external_force")[:, None], substeps, axis=1
        )
    samples: list[AxisSample] = []
    for k in range(n_samples):
        samples.append(plant._measure(torques[k], forces[k, 0]))
        plant._advance(torques[k], forces[k])
    columns = list(zip(*samples))
    return SimulationResult(
        stamps_ns=np.asarray(columns[0], dtype=np.int64),
        motor_angle=np.asarray(columns[1]),
        spring_deformation=np.asarray(columns[2]),
        motor_torque=np.asarray(columns[3]),
        load_cell=np.asarray(columns[4]),
        external_force=np.asarray(columns[5]),
        states=np.asarray(columns[6]),
    )


def _finite(value: object, name: str) -> float:
    """A finite float, or InputError naming the signal."""
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise InputError(f"{name} is NaN or infinite ({number!r})")
    return number


def _evaluate(
    function: Callable[[NDArray[np.float64]], ArrayLike], times: NDArray[np.float64], name: str
) -> NDArray[np.float64]:
    """A function of time on a grid of times: finite values of the grid's shape."""
    values = np.asarray(function(times), dtype=float)
    return _shaped(
        values,
        times.shape,
        name,
        f": the function returned shape {values.shape} for times of shape {times.shape}",
    )


def _per_sample(signal: Signal, times: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    """One finite value per sample time: from a function of time, an array or a constant."""
    if callable(signal):
        return _evaluate(signal, times, name)
    values = np.asarray(signal, dtype=float)
    return _shaped(
        values,
        times.shape,
        name,
        f" must be a number, a function of time or an array of "
        f"{times.size} samples, got shape {values.shape}",
    )


def _shaped(
    values: NDArray[np.float64], shape: tuple[int, ...], name: str, shape_error: str
) -> NDArray[np.float64]:
    try:
        values = np.broadcast_to(values, shape).astype(float)
    except ValueError:
        raise InputError(f"{name}{shape_error}") from None
    if not np.all(np.isfinite(values)):
        raise InputError(f"{name} contains NaN or infinite values")
    return values


class StagePlant:
    """The 2-DOF XY stage: one independent :class:`AxisPlant` per axis."""

    def __init__(
        self,
        params_by_axis: Mapping[str, ActuatorParams],
        dt: float = 1e-3,
        *,
        substeps: int = 1,
        sensors: SensorModel = SensorModel(),
        seed: int | None = 0,
        imperfections: StageImperfections = PERFECT_STAGE,
    ) -> None:
        if not params_by_axis:
            raise ParameterError("StagePlant needs at least one axis")
        seeds = np.random.SeedSequence(seed).spawn(len(params_by_axis))
        self.axes = {
            axis: AxisPlant(
                p,
                dt,
                substeps=substeps,
                sensors=sensors,
                seed=np.random.default_rng(s),
                imperfections=imperfections,
            )
            for (axis, p), s in zip(params_by_axis.items(), seeds)
        }

    def step(
        self,
        motor_torques: Mapping[str, float],
        external_forces: Mapping[str, float | Callable[[NDArray[np.float64]], ArrayLike]],
    ) -> dict[str, AxisSample]:
        """Advance every axis one sample; missing entries mean zero, unknown axes are refused."""
        unknown = (set(motor_torques) | set(external_forces)) - set(self.axes)
        if unknown:
            raise InputError(
                f"unknown axis {', '.join(sorted(unknown))}; the stage has {', '.join(self.axes)}"
            )
        return {
            axis: plant.step(motor_torques.get(axis, 0.0), external_forces.get(axis, 0.0))
            for axis, plant in self.axes.items()
        }
