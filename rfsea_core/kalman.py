"""Kalman state observers of the external force, and the RTS smoother.

The state is the axis's mechanical state augmented with a model of the
external force (eq. 27)::

    force_model="constant" (the thesis):
        x = [theta_m, x_s, theta_m', x_s', d_l]
    force_model="integrated_random_walk":
        x = [theta_m, x_s, theta_m', x_s', d_l, d_l']
    force_model="double_integrated_random_walk":
        x = [theta_m, x_s, theta_m', x_s', d_l, d_l', d_l'']

and, with a motor-side disturbance (the default of kalman_observer: the
integrated random walk and the disturbance), one state more at the end: the
disturbance torque tau_d [N m], a random walk acting on the motor as tau_m does.

measured y = [theta_m, x_s], input u = tau_m.  The matrices come from
:func:`rfsea_core.model.continuous_state_space` (not from the thesis's printed
eqs. 30-45, which contain typos).

Numerics: in SI units the model mixes radians, metres and newtons and its
Riccati solution spans ~14 decades.  Every design is therefore done in scaled
coordinates where each state is expressed as the force it stands for
(theta_m Ks/Nm, x_s Ks, velocities divided by a model frequency), which brings
the condition numbers to a few decades; results are mapped back to SI.

A real stream is not the design's regular one: samples are lost in runs,
stamps jitter, readings get corrupted.  :class:`KalmanObserver` is therefore
a time-varying Kalman filter that carries its covariance, with a fast path:

- While the covariance is at its steady state and samples come about one
  interval apart, a step is the steady-state filter in plain Python floats
  (a few microseconds).
- Across lost samples the torque of the lost ticks is unknown.  It is taken
  on the straight line between the torques around the gap, and the deviation
  from that line is modelled as a random input (two smooth shapes over the
  gap plus independent ticks, scaled by how curved the torque has been
  recently, :meth:`KalmanDesign.transition`), so the covariance grows as the
  uncertainty does.  The filter then runs with its full covariance (numpy)
  until the covariance is back at its steady state.
- Every reading passes an innovation gate: one whose normalized innovation
  squared exceeds ``gate_sigma ** 2`` is rejected (``SampleRejected("outlier")``)
  and treated as lost; after ``outlier_run_limit`` rejections in a row the
  observer restarts from the reading (the model, not the sensor, lost track).
- A (re)start initializes at the static equilibrium of the first reading with
  a wide covariance, so the filter converges in a few samples.
- ``estimate_std`` is the covariance's force entry, inflated when the recent
  innovations are larger than the covariance predicts (a model or noise
  mismatch), so it is never a constant that lies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from operator import mul
from typing import Any, Iterable, Iterator, Literal, NamedTuple, Protocol, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg

from .errors import ParameterError, RfseaError, SampleRejected
from .model import continuous_state_space, zoh
from .observers import (
    RESTART,
    BatchOfStream,
    IntervalGrid,
    ObserverRecord,
    SampleClock,
    check_observer_timing,
    check_sample,
)
from .params import ActuatorParams
from .validation import (
    check_interval,
    is_real,
    non_negative_number,
    non_negative_values,
    positive_integer,
    positive_number,
)

ForceModel = Literal["constant", "integrated_random_walk", "double_integrated_random_walk"]

#: Number of force states of each force model: d_l, then its derivatives.
FORCE_MODEL_ORDER = {"constant": 1, "integrated_random_walk": 2, "double_integrated_random_walk": 3}

#: Our reading of the thesis's eqs. (47)-(48) (the PDF text is garbled): the
#: diagonal process-noise intensities of [theta_m, x_s, theta_m', x_s', d_l]
#: and measurement-noise intensities of [theta_m, x_s], continuous-time, SI.
THESIS_PROCESS_NOISE = (1.0, 1e-12, 1e-7, 1e17, 1e20)
THESIS_MEASUREMENT_NOISE = (1e-2, 1e-5)

#: Frequency used to scale velocities (rad/s), about the axis's resonance.
_VELOCITY_SCALE_FREQUENCY = 2.0 * math.pi * 10.0

#: Measurement noise floor, expressed as a force standard deviation [N]: keeps the
#: design regular when the quanta and noise are configured to zero.
_MEASUREMENT_FLOOR_N = 1e-3

#: A matrix or vector of floats.
Matrix = NDArray[np.float64]

#: What a forward pass records per accepted sample, for the smoother:
#: (interval_ns or None at a start, predicted state, prior covariance or None if settled,
#: posterior state, posterior covariance or None if settled).
Step = tuple[int | None, list[float] | None, Matrix | None, list[float], Matrix | None]


class StepRecorder(Protocol):
    """Where a forward pass records its steps: a list, or a store on disk for long records."""

    def append(self, step: Step, /) -> None:
        """Keep one step (see :data:`Step`)."""


#: Index of the force d_l in every state vector.
FORCE = 4

#: Velocity scale of the smooth sign of friction, motor rad/s (2 rad/s: 0.25 mm/s at the
#: load, about the noise of the estimated motor velocity with Table 1's encoder quantum;
#: larger scales blur the sign changes, benchmark_robustness).
DEFAULT_FRICTION_VELOCITY_SCALE = 2.0

#: Defaults of :func:`kalman_observer`, from ``scripts/benchmark_robustness.py``: the force
#: bandwidth, Hz; the motor-side disturbance's bandwidth, Hz; the disturbance fit's memory, s.
DEFAULT_FORCE_BANDWIDTH_HZ = 22.0
DEFAULT_MOTOR_DISTURBANCE_BANDWIDTH_HZ = 60.0
DEFAULT_FRICTION_ADAPTATION_S = 0.5

#: Prior (and cap) of the disturbance fit's covariance: (kappa^2, kappa c, c^2), c in N m.
FIT_PRIOR = (1e2, 0.0, 1.0)

#: The disturbance fit takes one step every this many accepted samples (it is slow, a
#: memory of hundreds of samples: a step per sample would cost a quarter of the steady step).
FIT_EVERY = 4

#: Largest |kappa| (torque-constant error) and c (motor Coulomb friction, N m) the fit returns.
FIT_LIMITS = (0.5, 0.1)

#: Sample intervals within this factor of the nominal one (jitter) keep the steady-state
#: covariance; longer ones mean lost samples and a covariance that grows.
JITTER_BAND = (0.5, 1.5)


class ScaledModel(NamedTuple):
    """The continuous design model in scaled coordinates (see module docstring).

    ``A`` (n, n), ``B`` (n, 1) motor torque input, ``C`` (2, n) picks the scaled
    readings, ``Qc`` (n, n) process-noise intensity, ``R`` (2, 2) per-sample
    measurement variance.
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    Qc: NDArray[np.float64]
    R: NDArray[np.float64]


class Transition(NamedTuple):
    """How the scaled state moves over one sample interval (see :meth:`KalmanDesign.transition`).

    ``x(t + h) = A x + b_previous tau_{k-1} + b_current tau_k + (lost-torque deviation)``;
    the deviation of the lost ticks' torques from the straight line enters as
    ``lost_shapes @ e`` (e ~ N(0, I) per unit torque std, two smooth shapes)
    plus a covariance ``lost_independent`` (per unit variance, independent ticks).
    ``lost_ticks`` is the number of lost samples (0 without a gap).
    """

    A: NDArray[np.float64]
    b_previous: NDArray[np.float64]
    b_current: NDArray[np.float64]
    lost_shapes: NDArray[np.float64]
    lost_independent: NDArray[np.float64]
    lost_ticks: int


class SteadyState(NamedTuple):
    """Scaled steady-state gain K and prior/posterior covariances."""

    gain: NDArray[np.float64]
    prior: NDArray[np.float64]
    posterior: NDArray[np.float64]


def lost_torque_shapes(fractions: NDArray[np.float64]) -> NDArray[np.float64]:
    """The two smooth shapes of a lost torque's deviation from the chord, at fractions of the gap.

    A bump 4 f (1 - f) and an S-curve f (1 - f) (1 - 2 f) scaled to the
    same peak 1: what a smooth torque does between two known samples (the
    parabola of its curvature, and a change of that curvature).
    """
    f = np.asarray(fractions, dtype=float)
    return np.column_stack(
        [4.0 * f * (1.0 - f), 6.0 * math.sqrt(3.0) * f * (1.0 - f) * (1.0 - 2.0 * f)]
    )


@dataclass(frozen=True)
class KalmanDesign:
    """A Kalman observer design, in SI units.

    Attributes
    ----------
    params : ActuatorParams
    force_model : {"constant", "integrated_random_walk", "double_integrated_random_walk"}
    process_noise_density : tuple of float
        Diagonal continuous-time process-noise intensity per state (SI units
        squared per second), length 5, 6 or 7 to match ``force_model``.
    measurement_variance : tuple of float
        Per-sample variance of the theta_m [rad^2] and x_s [m^2] readings.
    dt : float
        Nominal sample interval, s.
    motor_disturbance_density : float
        Continuous-time intensity of a motor-side disturbance torque modelled
        as a random walk, (N m)^2/s; > 0 adds it as the last state (it drives
        the motor as the torque does: friction, a torque constant off, Jm or
        Bm off), 0 (the default) leaves it out.
    """

    params: ActuatorParams
    force_model: ForceModel
    process_noise_density: tuple[float, ...]
    measurement_variance: tuple[float, float]
    dt: float
    motor_disturbance_density: float = 0.0
    scales: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.force_model not in FORCE_MODEL_ORDER:
            raise ParameterError(
                f"parameter 'force_model' must be one of {', '.join(FORCE_MODEL_ORDER)}, "
                f"got {self.force_model!r}"
            )
        check_interval(self.dt)
        non_negative_number(self.motor_disturbance_density, "motor_disturbance_density")
        n = self.n_states
        non_negative_values(self.process_noise_density, "process_noise", self.force_end)
        non_negative_values(self.measurement_variance, "measurement_noise", 2)
        if not any(v > 0 for v in self.process_noise_density[FORCE:]):
            raise ParameterError(
                "parameter 'process_noise' must let the external force vary "
                "(its force entries are all zero)"
            )
        p = self.params
        position = np.array([p.spring_stiffness / p.transmission_ratio, p.spring_stiffness])
        force = _VELOCITY_SCALE_FREQUENCY ** -np.arange(self.force_end - FORCE)
        # a motor torque is scaled as the force it makes at the load through the transmission
        disturbance = [p.transmission_ratio] * (n - self.force_end)
        scales = np.concatenate(
            [position, position / _VELOCITY_SCALE_FREQUENCY, force, disturbance]
        )
        object.__setattr__(self, "scales", scales)

    @property
    def n_states(self) -> int:
        """Number of states: the four mechanical ones, the force model's, the disturbance's."""
        return self.force_end + (self.motor_disturbance_density > 0.0)

    @property
    def force_end(self) -> int:
        """One past the last force state (d_l and its derivatives)."""
        return FORCE + FORCE_MODEL_ORDER[self.force_model]

    @property
    def disturbance_index(self) -> int | None:
        """Index of the motor-side disturbance torque state (None: not modelled)."""
        return self.force_end if self.motor_disturbance_density > 0.0 else None

    # -- scaled continuous model -----------------------------------------
    def continuous_scaled(self) -> ScaledModel:
        """The continuous model in scaled coordinates (copies)."""
        return ScaledModel(*(m.copy() for m in self._continuous))

    @cached_property
    def _continuous(self) -> ScaledModel:
        n = self.n_states
        mech = continuous_state_space(self.params)
        a = np.zeros((n, n))
        a[:4, :4] = mech.A
        a[:4, FORCE] = mech.B[:, 1]  # d_l drives the mechanics
        for i in range(FORCE, self.force_end - 1):
            a[i, i + 1] = 1.0  # each force derivative integrates into the one before
        if self.disturbance_index is not None:
            a[:4, self.disturbance_index] = mech.B[:, 0]  # acts on the motor as tau_m does
        b = np.zeros((n, 1))
        b[:4, 0] = mech.B[:, 0]
        s = self.scales
        a_scaled = (s[:, None] * a) / s[None, :]
        b_scaled = s[:, None] * b
        c = np.zeros((2, n))
        c[0, 0] = c[1, 1] = 1.0
        densities = list(self.process_noise_density) + [self.motor_disturbance_density] * (
            n - self.force_end
        )
        q = np.diag(np.asarray(densities) * s**2)
        r = np.diag(np.asarray(self.measurement_variance) * s[:2] ** 2)
        floor = _MEASUREMENT_FLOOR_N**2
        r = np.maximum(r, np.diag([floor, floor]))
        return ScaledModel(a_scaled, b_scaled, c, q, r)

    def discrete_input(self, interval: float) -> tuple[Matrix, Matrix]:
        """(Ad, Bd) over ``interval`` seconds, zero-order-hold input (:func:`rfsea_core.model.zoh`).

        A zero interval (stamps closer than the interval grid's resolution) is
        the identity.
        """
        model = self._continuous
        if interval == 0.0:
            return np.eye(self.n_states), np.zeros((self.n_states, 1))
        return zoh(model.A, model.B, interval)

    def discrete_scaled(self, interval: float) -> tuple[Matrix, Matrix, Matrix]:
        """(Ad, Bd, Qd) over ``interval`` seconds: ZOH input, Van Loan noise integral.

        The Van Loan block is used for Qd only, with the noise normalised
        first (Qd is linear in Qc), so that huge intensities (the thesis's
        1e20) do not swamp the transition.
        """
        a, q = self._continuous.A, self._continuous.Qc
        ad, bd = self.discrete_input(interval)
        n = a.shape[0]
        if interval == 0.0:
            return ad, bd, np.zeros((n, n))
        scale = float(np.max(np.abs(q))) or 1.0
        block = np.zeros((2 * n, 2 * n))
        block[:n, :n] = -a
        block[:n, n:] = q / scale
        block[n:, n:] = a.T
        phi = linalg.expm(block * interval)
        qd = scale * (phi[n:, n:].T @ phi[:n, n:])
        return ad, bd, 0.5 * (qd + qd.T)

    def steady_state(self, interval: float | None = None) -> SteadyState:
        """Steady-state gain and covariances for samples ``interval`` apart (default dt)."""
        ad, _, qd = self.discrete_scaled(self.dt if interval is None else interval)
        c, r = self._continuous.C, self._continuous.R
        try:
            riccati = linalg.solve_discrete_are(ad.T, c.T, qd, r)
        except (np.linalg.LinAlgError, ValueError) as err:
            raise ParameterError(
                f"Kalman design failed ({err}); check 'process_noise' and 'measurement_noise'"
            ) from err
        prior: Matrix = np.asarray(0.5 * (riccati + riccati.T), dtype=np.float64)
        gain, posterior = measurement_update(prior, c, r)
        return SteadyState(gain, prior, posterior)

    def transition(self, interval: float) -> Transition:
        """The motion over ``interval`` seconds from one accepted sample to the next.

        Within about one nominal interval (jitter) the previous sample's torque
        is held (zero-order hold; ``b_current`` = 0), which is what a drive does.
        An interval of m >= 2 nominal intervals means m - 1 samples were lost:
        their torques are unknown.  They are taken on the straight line
        between the torques of the samples around the gap, tau_{k-1} + j/m
        (tau_k - tau_{k-1}), each held for one nominal interval, and their
        deviation from it is a random input: the two smooth shapes of
        :func:`lost_torque_shapes` (``lost_shapes``, one column each) and
        independent ticks (``lost_independent``).  With this transmission
        1 mN m is ~8 N at the load, so what the lost torques did matters.
        """
        m = max(1, int(round(interval / self.dt)))
        n = self.n_states
        if m == 1:
            ad, bd = self.discrete_input(interval)
            return Transition(ad, bd[:, 0], np.zeros(n), np.zeros((n, 2)), np.zeros((n, n)), 0)
        step_a, step_b = self.discrete_input(self.dt)
        last_a, last_b = self.discrete_input(interval - (m - 1) * self.dt)
        shapes = lost_torque_shapes(np.arange(m) / m)
        ad, b_previous, b_current = np.eye(n), np.zeros(n), np.zeros(n)
        lost_shapes, lost_independent = np.zeros((n, 2)), np.zeros((n, n))
        for j in range(m):
            a, b = (step_a, step_b[:, 0]) if j < m - 1 else (last_a, last_b[:, 0])
            fraction = j / m
            ad = a @ ad
            b_previous = a @ b_previous + (1.0 - fraction) * b
            b_current = a @ b_current + fraction * b
            lost_shapes = a @ lost_shapes + np.outer(b, shapes[j])
            lost_independent = a @ lost_independent @ a.T
            if j > 0:
                lost_independent += np.outer(b, b)
        return Transition(ad, b_previous, b_current, lost_shapes, lost_independent, m - 1)

    def initial_covariance(self, initial_std_n: float) -> NDArray[np.float64]:
        """Covariance of a (re)start, scaled.

        The readings' own variance for the positions, ``initial_std_n`` for the
        velocities and the force, a tenth of it for the force's derivatives (a
        human force changes by tens of newtons in tenths of a second).

        Every scaled state is a force (N), so one spread serves velocities and force alike.
        """
        n = self.n_states
        spread = np.full(n, float(initial_std_n))
        spread[FORCE + 1 : self.force_end] *= 0.1
        covariance = np.diag(spread**2)
        covariance[:2, :2] = self._continuous.R
        return covariance


def _float_rows(matrix: NDArray[np.float64]) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in matrix)


def measurement_update(prior: Matrix, c: Matrix, r: Matrix) -> tuple[Matrix, Matrix]:
    """(gain, posterior) of a Kalman update from a prior covariance (Joseph form, symmetrized)."""
    gain = prior @ c.T @ np.linalg.inv(c @ prior @ c.T + r)
    i_kc = np.eye(prior.shape[0]) - gain @ c
    posterior = i_kc @ prior @ i_kc.T + gain @ r @ gain.T
    return gain, 0.5 * (posterior + posterior.T)


def encoder_measurement_variance(
    params: ActuatorParams,
    motor_angle_noise_std: float = 0.0,
    spring_deformation_noise_std: float = 0.0,
) -> tuple[float, float]:
    """Per-sample variance of the encoder readings: quantum^2/12 plus white noise."""
    return (
        params.motor_angle_quantum**2 / 12.0 + motor_angle_noise_std**2,
        params.spring_deformation_quantum**2 / 12.0 + spring_deformation_noise_std**2,
    )


def bandwidth_process_noise(
    params: ActuatorParams,
    dt: float,
    force_bandwidth_hz: float,
    measurement_variance: tuple[float, float],
    order: int = 2,
) -> tuple[float, ...]:
    """Process noise of an ``order``-fold integrated random walk force model from one knob.

    For d_l^(n) = w (n = ``order``) observed directly with white noise of
    intensity r (N^2 s), the Kalman-Bucy filter is an n-th order Butterworth
    low-pass of natural frequency (q / r)^(1/2n).  The force reaches the
    encoders through the spring, so r is the spring-force measurement noise
    Ks^2 var(x_s) dt (floored, see ``_MEASUREMENT_FLOOR_N``), and
    q = (2 pi f)^(2n) r puts the force bandwidth at f.  (The observer also
    sees the force through the motion, so its actual bandwidth differs; the
    knob is monotone and the benchmark states what it gives.)
    """
    if not (
        isinstance(force_bandwidth_hz, (int, float))
        and math.isfinite(force_bandwidth_hz)
        and 0.0 < force_bandwidth_hz < 0.5 / dt
    ):
        raise ParameterError(
            "parameter 'force_bandwidth_hz' must be between 0 and the Nyquist "
            f"frequency {0.5 / dt:g} Hz, got {force_bandwidth_hz!r}"
        )
    spring_force_variance = max(
        params.spring_stiffness**2 * measurement_variance[1], _MEASUREMENT_FLOOR_N**2
    )
    intensity = (2.0 * math.pi * force_bandwidth_hz) ** (2 * order) * spring_force_variance * dt
    return (0.0,) * (3 + order) + (intensity,)


def disturbance_process_noise(
    params: ActuatorParams,
    dt: float,
    bandwidth_hz: float,
    measurement_variance: tuple[float, float],
) -> float:
    """Intensity of the motor-side disturbance torque's random walk from its bandwidth, (N m)^2/s.

    As :func:`bandwidth_process_noise` for a first-order model (a random walk
    observed with noise of intensity r is tracked with a first-order low-pass
    of (q / r)^(1/2) rad/s), the disturbance expressed as the force it makes at
    the load (tau Nm): q = (2 pi f)^2 r / Nm^2 with r the spring-force
    measurement noise.  0 Hz: no disturbance state.
    """
    if not (
        is_real(bandwidth_hz) and math.isfinite(bandwidth_hz) and 0.0 <= bandwidth_hz < 0.5 / dt
    ):
        raise ParameterError(
            "parameter 'motor_disturbance_bandwidth_hz' must be between 0 (none) and the "
            f"Nyquist frequency {0.5 / dt:g} Hz, got {bandwidth_hz!r}"
        )
    spring_force_variance = max(
        params.spring_stiffness**2 * measurement_variance[1], _MEASUREMENT_FLOOR_N**2
    )
    return (
        (2.0 * math.pi * bandwidth_hz) ** 2
        * spring_force_variance
        * dt
        / params.transmission_ratio**2
    )


class IntervalModel(NamedTuple):
    """Everything a full step over one grid interval needs (scaled), cached per grid point.

    ``fused`` is [A | b_previous | b_current] (the mean's prediction from
    [x, tau_{k-1}, tau_k]); ``lost_smooth`` and ``lost_independent`` are the
    covariances per unit lost-torque variance of the transition's shapes and
    ticks; ``steady_prior`` is A P+ A' + Qd from the steady posterior.
    """

    transition: Transition
    fused: NDArray[np.float64]
    process_noise: NDArray[np.float64]
    lost_smooth: NDArray[np.float64]
    lost_independent: NDArray[np.float64]
    steady_prior: NDArray[np.float64]

    @property
    def lost_ticks(self) -> int:
        """Samples lost within the interval (0 without a gap)."""
        return self.transition.lost_ticks


class FastRows(NamedTuple):
    """The steady-state filter over one interval, as plain floats: prediction rows and gain columns.

    The mechanics' rows act on [x | tau_{k-1}]; the force states evolve by
    themselves (their block of A is zero towards the mechanics and the
    torque), so their rows act on the force states alone.
    """

    mechanics: tuple[tuple[float, ...], ...]  # rows 0-3 of [A | b_previous]
    force: tuple[tuple[float, ...], ...]  # rows 4.. of A, force columns only
    gain_angle: tuple[float, ...]  # K[:, 0]
    gain_spring: tuple[float, ...]  # K[:, 1]

    def predict(
        self, x: list[float], previous_torque: float, load_force: float = 0.0
    ) -> list[float]:
        """The predicted state from the posterior ``x`` and the inputs held over the interval.

        ``previous_torque`` acts on the motor, ``load_force`` (a known force at
        the load besides d_l: its friction) on the mechanics as d_l does.
        """
        augmented = x + [previous_torque]
        if load_force:
            augmented[FORCE] += load_force
        forces = x[FORCE:]
        return [sum(map(mul, row, augmented)) for row in self.mechanics] + [
            sum(map(mul, row, forces)) for row in self.force
        ]


class ObserverHealth(NamedTuple):
    """How far a Kalman observer's estimate can be trusted right now.

    ``estimate_std`` standard deviation of the last estimate, N (inflated by
    ``innovation_ratio`` when that exceeds 1); ``innovation_ratio`` recent
    mean normalized innovation squared per reading (about 1 when the model
    and the noise assumptions hold); ``settled`` True when the covariance is
    at its steady state (no recent gap, restart or outlier);
    ``outliers_in_a_row`` rejected readings since the last accepted one;
    ``outliers``, ``restarts``, ``bridged_gaps`` counts since construction.
    """

    estimate_std: float
    innovation_ratio: float
    settled: bool
    outliers_in_a_row: int
    outliers: int
    restarts: int
    bridged_gaps: int


class KalmanObserver(BatchOfStream):
    """Time-varying Kalman observer of the external force (streams and runs in batch).

    Parameters
    ----------
    design : KalmanDesign
    name : str
    reset_after_s : float
        A stamp gap longer than this restarts the observer, s.
    gate_sigma : float
        Innovation gate: a reading whose normalized innovation squared exceeds
        ``gate_sigma**2`` is rejected as an outlier.
    outlier_run_limit : int
        After this many outliers in a row the observer restarts from the reading.
    lost_torque_factor : float
        Scale of the lost-torque deviation (:meth:`KalmanDesign.transition`)
        relative to what the recent torque curvature predicts (1: the
        parabola of the RMS curvature).
    initial_std_n : float
        Spread of the velocity and force states at a (re)start, N (scaled).
    settled_tolerance : float
        The covariance counts as back at its steady state, and the fast path
        takes over, when every variance is within this fraction of its steady
        value (0: never; the filter then always carries its full covariance).
    interval_resolution_s : float
        Resolution of the interval grid, s.
    friction_adaptation_s : float
        With a motor-side disturbance state in the design: the memory, s, of
        a recursive least-squares fit of the estimated disturbance torque to
        ``kappa tau_m - c sgn(theta_m')`` (a torque-constant error kappa and
        an unknown Coulomb friction c at the motor), whose result is then
        applied as a known input so that the disturbance state only carries
        what the fit does not explain.  0: no fit.
    friction_velocity_scale : float
        Velocity scale v0 of the smooth sign tanh(v / v0) used for friction
        (known or fitted), in the motor's rad/s; the load's is v0 / Nm (m/s).
        It keeps the friction input from chattering while the estimated
        velocity is within its noise of zero.

    Known friction comes from the parameters (``motor_coulomb_friction`` N m
    at the motor, ``load_coulomb_friction`` N at the load): over each
    interval it is applied as an input opposite to the posterior velocity
    at the interval's start (smooth sign as above).

    ``force_std`` is the steady-state posterior standard deviation of the
    estimate (N, the design's figure); ``estimate_std`` the current one.
    Build with :func:`kalman_observer` or :func:`thesis_kalman_observer`.
    """

    #: Weight of a new sample in the running innovation and torque-curvature means.
    INNOVATION_SMOOTHING = 0.01
    CURVATURE_SMOOTHING = 0.01

    def __init__(
        self,
        design: KalmanDesign,
        *,
        name: str,
        reset_after_s: float = 0.25,
        gate_sigma: float = 8.0,
        outlier_run_limit: int = 25,
        lost_torque_factor: float = 2.0,
        initial_std_n: float = 100.0,
        settled_tolerance: float = 1e-2,
        interval_resolution_s: float = 1e-5,
        friction_adaptation_s: float = 0.0,
        friction_velocity_scale: float = DEFAULT_FRICTION_VELOCITY_SCALE,
    ) -> None:
        check_observer_timing(design.dt, reset_after_s, interval_resolution_s)
        non_negative_number(friction_adaptation_s, "friction_adaptation_s")
        positive_number(friction_velocity_scale, "friction_velocity_scale")
        if not (is_real(settled_tolerance) and 0.0 <= settled_tolerance < 1.0):
            raise ParameterError(
                f"parameter 'settled_tolerance' must be in [0, 1), got {settled_tolerance!r}"
            )
        self.settled_tolerance = float(settled_tolerance)
        positive_number(gate_sigma, "gate_sigma")
        positive_integer(outlier_run_limit, "outlier_run_limit")
        positive_number(lost_torque_factor, "lost_torque_factor")
        positive_number(initial_std_n, "initial_std_n")
        self.design = design
        self.name = name
        self.dt = design.dt
        self.gate_sigma = float(gate_sigma)
        self.outlier_run_limit = int(outlier_run_limit)
        self.lost_torque_factor = float(lost_torque_factor)
        model = design.continuous_scaled()
        self._c, self._r = model.C, model.R
        self._scales = design.scales
        self._scale_angle, self._scale_spring = float(design.scales[0]), float(design.scales[1])
        self._n = design.n_states
        self.steady = design.steady_state()
        self.force_std = math.sqrt(max(self.steady.posterior[FORCE, FORCE], 0.0))
        self._initial_covariance = design.initial_covariance(initial_std_n)
        nominal_ns = int(round(self.dt * 1e9))
        self.grid = IntervalGrid(nominal_ns, int(round(interval_resolution_s * 1e9)))
        self.clock = SampleClock(nominal_ns, int(reset_after_s * 1e9))
        self._band_ns = (JITTER_BAND[0] * nominal_ns, JITTER_BAND[1] * nominal_ns)
        self._models: dict[int, IntervalModel] = {}
        self._fast: dict[int, FastRows] = {}
        self._gate = self.gate_sigma**2
        self._steady_variances = self.steady.posterior.diagonal().copy()
        self._r_diagonal = self._r.diagonal().copy()
        self._r_angle, self._r_spring = (float(v) for v in self._r_diagonal)
        s_inverse = np.linalg.inv(self.steady.prior[:2, :2] + self._r)
        self._nominal_fast = self._fast_rows(self.grid.nominal_key)
        self._s_inverse = (float(s_inverse[0, 0]), float(s_inverse[0, 1]), float(s_inverse[1, 1]))
        self.outliers = self.restarts = self.bridged_gaps = 0
        self.recorder: StepRecorder | None = None
        p = design.params
        # known friction, and the smooth sign's scales for the scaled velocities
        self._motor_friction = p.motor_coulomb_friction
        self._load_friction = p.load_coulomb_friction
        self._motor_velocity_scale = float(friction_velocity_scale) * float(design.scales[2])
        self._load_velocity_rows = (
            1.0 / (float(design.scales[2]) * p.transmission_ratio),
            1.0 / float(design.scales[3]),
        )
        self._load_velocity_scale = float(friction_velocity_scale) / p.transmission_ratio
        self._disturbance = design.disturbance_index
        self._disturbance_at = -1 if self._disturbance is None else self._disturbance
        self._disturbance_scale = (
            0.0 if self._disturbance is None else float(design.scales[self._disturbance])
        )
        self.friction_adaptation_s = float(friction_adaptation_s)
        self._adapt = self._disturbance is not None and friction_adaptation_s > 0.0
        self._forgetting = (
            math.exp(-FIT_EVERY * self.dt / friction_adaptation_s) if self._adapt else 1.0
        )
        self._inputs_known = bool(self._motor_friction or self._load_friction or self._adapt)
        self.reset()

    # -- state -----------------------------------------------------------------
    def reset(self) -> None:
        """Forget all samples; the next one initializes the observer."""
        self._x: list[float] | None = None
        self._covariance: NDArray[np.float64] | None = None  # None: the steady posterior
        self.clock.last_ns = None
        self._previous_torque = 0.0
        self._torques = (0.0, 0.0)  # tau_{k-2}, tau_{k-1} of regularly spaced samples
        self._regular_run = 0
        self._curvature_ms = 0.0  # running mean of squared second differences of the torque
        self._innovation_mean = 1.0
        self._outlier_run = 0
        self.estimate = math.nan
        self._reset_fit()

    def _reset_fit(self) -> None:
        """Forget the fit of the motor-side disturbance (see the class)."""
        #: The fitted torque-constant error (fraction) and motor Coulomb friction, N m.
        self.torque_constant_error = 0.0
        self.motor_friction_fit = 0.0
        self._fit_covariance = FIT_PRIOR
        self._regressor = (0.0, 0.0)
        self._fit_countdown = FIT_EVERY

    @property
    def estimate_std(self) -> float:
        """Standard deviation of the last estimate, N (NaN before the first sample).

        The covariance's force entry, times sqrt(innovation_ratio) when the
        recent innovations are larger than the covariance predicts.
        """
        if self._x is None:
            return math.nan
        variance = (self.steady.posterior if self._covariance is None else self._covariance)[
            FORCE, FORCE
        ]
        return math.sqrt(max(variance, 0.0) * max(1.0, self._innovation_mean))

    @property
    def health(self) -> ObserverHealth:
        """The observer's trust figures now (see :class:`ObserverHealth`)."""
        return ObserverHealth(
            self.estimate_std,
            self._innovation_mean,
            self._covariance is None,
            self._outlier_run,
            self.outliers,
            self.restarts,
            self.bridged_gaps,
        )

    def state(self) -> NDArray[np.float64]:
        """The current posterior state in SI units ([theta_m, x_s, theta_m', x_s', d_l, ...])."""
        if self._x is None:
            raise RfseaError("the observer has no state before its first sample")
        return np.asarray(self._x) / self._scales

    # -- streaming ---------------------------------------------------------------
    def update(
        self,
        motor_angle: float,
        spring_deformation: float,
        motor_torque: float,
        stamp_ns: int | None = None,
    ) -> float:
        """Use one sample; return the external-force estimate at it, N.

        Raises :class:`SampleRejected` (state untouched) for a non-finite or
        absurd value, a stamp not after the previous one, or a reading the
        innovation gate refuses (``outlier``; the sample then counts as lost).
        A gap longer than ``reset_after_s``, a clock that went back by more
        than that, or ``outlier_run_limit`` outliers in a row restart the
        observer from this sample instead.
        """
        check_sample(motor_angle, spring_deformation, motor_torque)
        x = self._x
        if x is None:
            return self._start(motor_angle, spring_deformation, motor_torque, stamp_ns)
        interval = self.clock.advance(stamp_ns)
        if (
            interval == self.grid.nominal_ns
            and self._covariance is None
            and self._regular_run >= 2
            and self.recorder is None
        ):
            # the common case, inlined: settled, one nominal interval after two regular ones
            # (the same arithmetic as _fast_step and _track_torque)
            rows = self._nominal_fast
            if self._inputs_known:
                predicted = rows.predict(x, *self._interval_inputs(x, self._previous_torque))
            else:
                predicted = rows.predict(x, self._previous_torque)
            nu_angle = motor_angle * self._scale_angle - predicted[0]
            nu_spring = spring_deformation * self._scale_spring - predicted[1]
            s00, s01, s11 = self._s_inverse
            nis = (
                s00 * nu_angle * nu_angle
                + 2.0 * s01 * nu_angle * nu_spring
                + s11 * nu_spring * nu_spring
            )
            mean = self._innovation_mean
            if nis <= self._gate * (mean if mean > 1.0 else 1.0):
                self._innovation_mean = mean + self.INNOVATION_SMOOTHING * (0.5 * nis - mean)
                self._x = x = [
                    p + ka * nu_angle + ks * nu_spring
                    for p, ka, ks in zip(predicted, rows.gain_angle, rows.gain_spring)
                ]
                self._outlier_run = 0
                self.clock.accept(stamp_ns, interval)
                previous = self._torques[1]
                second = motor_torque - 2.0 * previous + self._torques[0]
                self._curvature_ms += self.CURVATURE_SMOOTHING * (
                    second * second - self._curvature_ms
                )
                self._torques = (previous, motor_torque)
                self._regular_run += 1
                self._previous_torque = motor_torque
                if self._adapt:
                    self._fit_countdown -= 1
                    if not self._fit_countdown:
                        self._fit_disturbance(x)
                self.estimate = x[FORCE]
                return self.estimate
        if interval == RESTART:
            self.restarts += 1
            return self._start(motor_angle, spring_deformation, motor_torque, stamp_ns)
        y_angle, y_spring = motor_angle * self._scale_angle, spring_deformation * self._scale_spring
        try:
            if self._covariance is None and self._band_ns[0] <= interval <= self._band_ns[1]:
                x = self._fast_step(x, interval, y_angle, y_spring)
            else:
                x = self._full_step(x, interval, y_angle, y_spring, motor_torque)
        except SampleRejected:
            self.outliers += 1
            self._outlier_run += 1
            if self._outlier_run < self.outlier_run_limit:
                raise
            self.restarts += 1
            estimate = self._start(motor_angle, spring_deformation, motor_torque, stamp_ns)
            # the readings disagreed with the model for a whole run: until the innovations say
            # otherwise, the estimate's spread is that of a reading at the gate
            self._innovation_mean = 0.5 * self._gate
            return estimate
        self._outlier_run = 0
        self.clock.accept(stamp_ns, interval)
        self._track_torque(motor_torque, interval)
        self._previous_torque = motor_torque
        if self._adapt:
            self._fit_countdown -= 1
            if not self._fit_countdown:
                self._fit_disturbance(x)
        self.estimate = x[FORCE]
        return self.estimate

    def _interval_inputs(self, x: list[float], torque: float) -> tuple[float, float]:
        """(motor torque N m, known load force N) over the interval starting at posterior ``x``.

        The recorded torque corrected by the fitted torque-constant error, the
        known and fitted motor friction and the known load friction, each
        opposite to its velocity (smooth sign).  Keeps the fit's regressor of
        this interval.
        """
        motor_sign = math.tanh(x[2] / self._motor_velocity_scale)
        friction = self._motor_friction + self.motor_friction_fit
        applied = torque * (1.0 + self.torque_constant_error) - friction * motor_sign
        self._regressor = (torque, -motor_sign)
        if not self._load_friction:
            return applied, 0.0
        rows = self._load_velocity_rows
        load_velocity = x[2] * rows[0] + x[3] * rows[1]
        return applied, -self._load_friction * math.tanh(load_velocity / self._load_velocity_scale)

    def _fit_disturbance(self, x: list[float]) -> None:
        """One recursive least-squares step of the motor-side disturbance fit (see the class).

        Taken every :data:`FIT_EVERY` accepted samples (the fit is slow; the
        forgetting is per step), on the last interval's disturbance.

        The disturbance over the last interval is the state's estimate plus
        what the fit already applied; its regression on [tau_m, -sgn(theta_m')]
        with exponential forgetting gives [kappa, c], kept within
        :data:`FIT_LIMITS`.  The covariance is capped at its prior, so a
        still stage (no excitation) does not wind it up.
        """
        self._fit_countdown = FIT_EVERY
        phi0, phi1 = self._regressor
        kappa, friction = self.torque_constant_error, self.motor_friction_fit
        total = x[self._disturbance_at] / self._disturbance_scale + kappa * phi0 + friction * phi1
        p00, p01, p11 = self._fit_covariance
        lam = self._forgetting
        g0, g1 = p00 * phi0 + p01 * phi1, p01 * phi0 + p11 * phi1
        denominator = lam + phi0 * g0 + phi1 * g1
        g0, g1 = g0 / denominator, g1 / denominator
        residual = total - kappa * phi0 - friction * phi1
        limit_kappa, limit_friction = FIT_LIMITS
        self.torque_constant_error = min(max(kappa + g0 * residual, -limit_kappa), limit_kappa)
        self.motor_friction_fit = min(max(friction + g1 * residual, 0.0), limit_friction)
        prior = FIT_PRIOR
        self._fit_covariance = (
            min((p00 - g0 * (phi0 * p00 + phi1 * p01)) / lam, prior[0]),
            (p01 - g0 * (phi0 * p01 + phi1 * p11)) / lam,
            min((p11 - g1 * (phi0 * p01 + phi1 * p11)) / lam, prior[2]),
        )

    def _fast_step(
        self, x: list[float], interval_ns: int, y_angle: float, y_spring: float
    ) -> list[float]:
        """The steady-state filter over an interval in the jitter band (its covariance stays)."""
        if interval_ns == self.grid.nominal_ns:
            rows = self._nominal_fast
        else:
            rows = self._fast_between(interval_ns)
        if self._inputs_known:
            predicted = rows.predict(x, *self._interval_inputs(x, self._previous_torque))
        else:
            predicted = rows.predict(x, self._previous_torque)
        nu_angle, nu_spring = y_angle - predicted[0], y_spring - predicted[1]
        s00, s01, s11 = self._s_inverse
        nis = (
            s00 * nu_angle * nu_angle
            + 2.0 * s01 * nu_angle * nu_spring
            + s11 * nu_spring * nu_spring
        )
        self._gate_reading(nis)
        self._x = x = [
            p + ka * nu_angle + ks * nu_spring
            for p, ka, ks in zip(predicted, rows.gain_angle, rows.gain_spring)
        ]
        if self.recorder is not None:
            self.recorder.append((interval_ns, predicted, None, list(x), None))
        return x

    def _full_step(
        self, x: list[float], interval_ns: int, y_angle: float, y_spring: float, motor_torque: float
    ) -> list[float]:
        """A Kalman step with the full covariance (after gaps, restarts, outliers)."""
        model, fused = self.interval_model_between(interval_ns)
        covariance = self.steady.posterior if self._covariance is None else self._covariance
        a = model.transition.A
        if self._inputs_known:
            previous, load_force = self._interval_inputs(x, self._previous_torque)
            current = previous + (motor_torque - self._previous_torque) * (
                1.0 + self.torque_constant_error
            )
            predicted = fused.dot(np.array(x + [previous, current]))
            if load_force:
                predicted[:FORCE] += a[:FORCE, FORCE] * load_force
        else:
            predicted = fused.dot(np.array(x + [self._previous_torque, motor_torque]))
        prior = a.dot(covariance).dot(a.T)
        prior += model.process_noise
        if model.lost_ticks:
            smooth, rough = self._lost_torque_std(model.lost_ticks)
            prior += smooth * smooth * model.lost_smooth + rough * rough * model.lost_independent
        (p00, p01), (_, p11) = prior[:2, :2].tolist()
        s00, s01, s11 = p00 + self._r_angle, p01, p11 + self._r_spring
        determinant = s00 * s11 - s01 * s01
        i00, i01, i11 = s11 / determinant, -s01 / determinant, s00 / determinant
        nu_angle, nu_spring = y_angle - float(predicted[0]), y_spring - float(predicted[1])
        nis = (
            i00 * nu_angle * nu_angle
            + 2.0 * i01 * nu_angle * nu_spring
            + i11 * nu_spring * nu_spring
        )
        self._gate_reading(nis)
        gain = prior[:, :2].dot(np.array([[i00, i01], [i01, i11]]))
        self._x = x = (predicted + gain.dot(np.array([nu_angle, nu_spring]))).tolist()
        # Joseph form with C = [I 0]: (I - K C) P- (I - K C)' + K R K'
        reduced = prior - gain.dot(prior[:2, :])
        posterior = reduced - reduced[:, :2].dot(gain.T) + (gain * self._r_diagonal).dot(gain.T)
        posterior += posterior.T
        posterior *= 0.5
        if model.lost_ticks:
            self.bridged_gaps += 1
        settled = (
            not model.lost_ticks
            and self._band_ns[0] <= interval_ns <= self._band_ns[1]
            and self._is_settled(posterior)
        )
        self._covariance = None if settled else posterior
        if self.recorder is not None:
            self.recorder.append(
                (
                    interval_ns,
                    predicted.tolist(),
                    prior,
                    list(x),
                    None if settled else posterior,
                )
            )
        return x

    def _gate_reading(self, nis: float) -> None:
        """Accept a reading or raise SampleRejected("outlier"); keep the running innovation ratio.

        The gate is ``gate_sigma`` times the innovations' spread, widened by the
        running innovation ratio when that exceeds 1: readings that are all
        larger than the model expects (stamps that jitter against the true
        sample times, parameters off) widen it until they pass, while a
        single corrupt reading is refused.  A rejected reading enters the
        running ratio capped at four times the gate, so that one spike moves
        it by little.
        """
        limit = self._gate * max(1.0, self._innovation_mean)
        if nis <= limit:
            self._innovation_mean += self.INNOVATION_SMOOTHING * (0.5 * nis - self._innovation_mean)
            return
        capped = 0.5 * min(nis, 4.0 * limit) if nis == nis else 2.0 * limit
        self._innovation_mean += self.INNOVATION_SMOOTHING * (capped - self._innovation_mean)
        raise SampleRejected(
            "outlier",
            f"reading {math.sqrt(nis):.1f} sigma off the prediction (gate {math.sqrt(limit):.1f})",
        )

    def _is_settled(self, posterior: NDArray[np.float64]) -> bool:
        """Whether every variance is within ``settled_tolerance`` (relative) of its steady value."""
        tolerance = self.settled_tolerance
        if abs(posterior[FORCE, FORCE] / self._steady_variances[FORCE] - 1.0) > tolerance:
            return False  # the usual answer, at the price of one element
        return bool(np.abs(posterior.diagonal() / self._steady_variances - 1.0).max() <= tolerance)

    def _lost_torque_std(self, lost_ticks: int) -> tuple[float, float]:
        """(smooth, rough): spreads of the lost torques' deviation from the chord, N m.

        From the running RMS second difference c of the torque (per sample):
        a smooth torque deviates from the chord over m intervals by about
        c m^2 / 8 at the middle (its parabola), ``lost_torque_factor`` times
        that is the smooth spread; c / sqrt(6) is the spread of a white-noise
        torque with that second difference, per lost tick.
        """
        c = math.sqrt(self._curvature_ms)
        m = lost_ticks + 1
        return self.lost_torque_factor * c * m * m / 8.0, c / math.sqrt(6.0)

    def _track_torque(self, motor_torque: float, interval_ns: int) -> None:
        if (
            interval_ns != self.grid.nominal_ns
            and not self._band_ns[0] <= interval_ns <= self._band_ns[1]
        ):
            self._regular_run = 0
        else:
            self._regular_run += 1
        if self._regular_run >= 2:
            second = motor_torque - 2.0 * self._torques[1] + self._torques[0]
            self._curvature_ms += self.CURVATURE_SMOOTHING * (second * second - self._curvature_ms)
        self._torques = (self._torques[1], motor_torque)

    def _start(
        self,
        motor_angle: float,
        spring_deformation: float,
        motor_torque: float,
        stamp_ns: int | None,
    ) -> float:
        """Initialize from this sample alone, with the wide initial covariance.

        The mean is the plain guess: the measured positions, at rest, the
        external force equal to the spring force (at a static equilibrium that
        is exact, eq. 12, and the estimate stays there); the covariance lets
        the next readings correct velocities and force within a few samples.
        """
        x = [0.0] * self._n
        x[0], x[1] = motor_angle * self._scale_angle, spring_deformation * self._scale_spring
        x[FORCE] = self.design.params.spring_stiffness * spring_deformation
        self._x = x
        self._covariance = self._initial_covariance.copy()
        self.clock.last_ns = stamp_ns
        self._previous_torque = motor_torque
        self._torques = (motor_torque, motor_torque)
        self._regular_run = 0
        self._innovation_mean = 1.0
        self._outlier_run = 0
        self._reset_fit()  # a restart forgets the past, the stage's fit included
        self.estimate = x[FORCE]
        if self.recorder is not None:
            self.recorder.append((None, None, None, list(x), self._covariance))
        return self.estimate

    # -- interval models -----------------------------------------------------------
    def interval_model(self, key: int) -> IntervalModel:
        """The cached :class:`IntervalModel` of a grid point."""
        model = self._models.get(key)
        if model is None:
            interval = self.grid.seconds(key, self.dt)
            t = self.design.transition(interval)
            qd = self.design.discrete_scaled(interval)[2]
            prior = t.A @ self.steady.posterior @ t.A.T + qd
            fused = np.hstack([t.A, t.b_previous[:, None], t.b_current[:, None]])
            model = self._models[key] = IntervalModel(
                t,
                fused,
                qd,
                t.lost_shapes @ t.lost_shapes.T,
                t.lost_independent,
                0.5 * (prior + prior.T),
            )
        return model

    def interval_model_between(self, interval_ns: int) -> tuple[IntervalModel, NDArray[np.float64]]:
        """(model of the nearest grid point, fused mean transition interpolated to the interval).

        The mean needs the exact interval (a few microseconds cost newtons
        here); the covariance does not, and the nearest grid point's spares
        interpolating six more matrices per sample.
        """
        key, fraction = self.grid.position(interval_ns)
        lower = self.interval_model(key)
        if fraction == 0.0:
            return lower, lower.fused
        upper = self.interval_model(key + 1)
        if lower.lost_ticks != upper.lost_ticks:  # the grid points straddle a tick boundary
            nearest = lower if fraction < 0.5 else upper
            return nearest, nearest.fused
        return (lower if fraction < 0.5 else upper), lower.fused + fraction * (
            upper.fused - lower.fused
        )

    def _fast_rows(self, key: int) -> FastRows:
        rows = self._fast.get(key)
        if rows is None:
            model = self.interval_model(key)
            gain, _ = measurement_update(model.steady_prior, self._c, self._r)
            t = model.transition
            if t.A[FORCE:, :FORCE].any() or t.b_previous[FORCE:].any():
                raise RfseaError("internal: the force model is not decoupled from the mechanics")
            fused = np.hstack([t.A[:FORCE], t.b_previous[:FORCE, None]])
            rows = self._fast[key] = FastRows(
                _float_rows(fused),
                _float_rows(t.A[FORCE:, FORCE:]),
                tuple(float(v) for v in gain[:, 0]),
                tuple(float(v) for v in gain[:, 1]),
            )
        return rows

    def _fast_between(self, interval_ns: int) -> FastRows:
        key, fraction = self.grid.position(interval_ns)
        lower = self._fast_rows(key)
        if fraction == 0.0:
            return lower
        upper = self._fast_rows(key + 1)

        def mix(a: Sequence[float], b: Sequence[float]) -> tuple[float, ...]:
            return tuple(u + fraction * (v - u) for u, v in zip(a, b))

        return FastRows(
            tuple(mix(a, b) for a, b in zip(lower.mechanics, upper.mechanics)),
            tuple(mix(a, b) for a, b in zip(lower.force, upper.force)),
            mix(lower.gain_angle, upper.gain_angle),
            mix(lower.gain_spring, upper.gain_spring),
        )


def kalman_observer(
    params: ActuatorParams,
    dt: float = 1e-3,
    *,
    force_bandwidth_hz: float = DEFAULT_FORCE_BANDWIDTH_HZ,
    force_model: ForceModel = "integrated_random_walk",
    motor_angle_noise_std: float = 0.0,
    spring_deformation_noise_std: float = 0.0,
    motor_disturbance_bandwidth_hz: float = DEFAULT_MOTOR_DISTURBANCE_BANDWIDTH_HZ,
    friction_adaptation_s: float = DEFAULT_FRICTION_ADAPTATION_S,
    friction_velocity_scale: float = DEFAULT_FRICTION_VELOCITY_SCALE,
    **options: Any,
) -> KalmanObserver:
    """The default observer: robust to what the model lacks at the motor, physically tuned.

    The state is the mechanics, an integrated random walk for the external
    force and a random-walk disturbance torque at the motor (friction, a
    torque constant off, Jm or Bm off: through ~395 kg of reflected motor
    inertia a few mN m of torque error would otherwise be tens of newtons at
    the load).  A slow fit of that disturbance to a torque-constant error and
    a Coulomb friction at the motor (``friction_adaptation_s``, see
    :class:`KalmanObserver`) turns what it learns into a known input, so the
    disturbance state can stay slow (``motor_disturbance_bandwidth_hz``) and
    the perfect model loses little.  Friction given in the parameters is a
    known input.

    R comes from the encoder quanta (quantum^2/12) plus any known white noise,
    Q from two knobs, the force bandwidth (see :func:`bandwidth_process_noise`)
    and the disturbance's (:func:`disturbance_process_noise`; 0 leaves the
    disturbance state out, with ``friction_adaptation_s`` 0 this is the
    force-only observer of earlier versions).  ``force_model`` may also be
    ``"double_integrated_random_walk"`` (one state more: less lag on fast
    forces, more overshoot on force steps).  ``scripts/benchmark_robustness.py``
    measures the defaults against the alternatives.  ``options`` go to
    :class:`KalmanObserver` (``reset_after_s``, ``gate_sigma``, ...).
    """
    check_interval(dt)
    non_negative_number(motor_angle_noise_std, "motor_angle_noise_std")
    non_negative_number(spring_deformation_noise_std, "spring_deformation_noise_std")
    variance = encoder_measurement_variance(
        params, motor_angle_noise_std, spring_deformation_noise_std
    )
    if force_model not in FORCE_MODEL_ORDER:
        raise ParameterError(
            f"parameter 'force_model' must be one of {', '.join(FORCE_MODEL_ORDER)}, "
            f"got {force_model!r}"
        )
    q = bandwidth_process_noise(
        params, dt, force_bandwidth_hz, variance, FORCE_MODEL_ORDER[force_model]
    )
    disturbance = disturbance_process_noise(params, dt, motor_disturbance_bandwidth_hz, variance)
    design = KalmanDesign(params, force_model, q, variance, dt, disturbance)
    return KalmanObserver(
        design,
        name="kalman",
        friction_adaptation_s=friction_adaptation_s,
        friction_velocity_scale=friction_velocity_scale,
        **options,
    )


def thesis_kalman_observer(
    params: ActuatorParams,
    dt: float = 1e-3,
    *,
    process_noise: Sequence[float] = THESIS_PROCESS_NOISE,
    measurement_noise: Sequence[float] = THESIS_MEASUREMENT_NOISE,
    **options: Any,
) -> KalmanObserver:
    """The thesis's observer: constant-force model, 5 + 2 hand-set intensities.

    ``process_noise`` and ``measurement_noise`` are continuous-time
    intensities in SI units as in eqs. (47)-(48); the per-sample measurement
    variance is intensity / dt.  ``options`` as for :func:`kalman_observer`.
    """
    check_interval(dt)
    measurement, process = tuple(measurement_noise), tuple(process_noise)
    non_negative_values(measurement, "measurement_noise", 2)
    non_negative_values(process, "process_noise", 5)
    design = KalmanDesign(
        params,
        "constant",
        tuple(float(v) for v in process),
        (float(measurement[0]) / dt, float(measurement[1]) / dt),
        dt,
    )
    return KalmanObserver(design, name="kalman_thesis", **options)


class RtsSmoother:
    """Rauch-Tung-Striebel smoother over a whole record (offline: no lag).

    Runs the forward :class:`KalmanObserver` (same step as streaming) and
    keeps, per accepted sample, what the forward pass predicted and its
    covariances (the steady ones by reference while it was settled); the
    backward pass is then the textbook recursion with J = P+_k A' (P-_{k+1})^-1
    and needs nothing else of the forward filter.  Segments between restarts
    are smoothed apart; rejected samples repeat the previous smoothed value.
    """

    name = "smoother"
    force_std = None

    def __init__(self, forward: KalmanObserver) -> None:
        self.forward = forward
        self.dt = forward.dt

    def update(self, *args: object, **kwargs: object) -> float:
        """Refused: a smoother needs the whole record (:meth:`run`)."""
        raise RfseaError(
            "the smoother needs the whole record: call run() on arrays (use 'kalman' for streaming)"
        )

    def run(
        self,
        motor_angle: ArrayLike,
        spring_deformation: ArrayLike,
        motor_torque: ArrayLike,
        stamps_ns: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """Smoothed external force, N, one value per sample."""
        return self.run_detailed(motor_angle, spring_deformation, motor_torque, stamps_ns).force

    def run_detailed(
        self,
        motor_angle: ArrayLike,
        spring_deformation: ArrayLike,
        motor_torque: ArrayLike,
        stamps_ns: ArrayLike | None = None,
    ) -> ObserverRecord:
        """As :meth:`run`, with the rejected samples (the std is NaN: not computed)."""
        forward = self.forward
        steps: list[Step] = []
        forward.recorder = steps
        try:
            record = forward.run_detailed(motor_angle, spring_deformation, motor_torque, stamps_ns)
        finally:
            forward.recorder = None
        smoothed = smooth_states(forward, steps)[:, FORCE]
        force = np.full(record.force.shape, np.nan)
        accepted_index = np.flatnonzero(record.accepted)
        force[accepted_index] = smoothed
        # rejected samples repeat the previous smoothed value
        last = np.maximum.accumulate(np.where(record.accepted, np.arange(force.size), -1))
        force = np.where(last >= 0, force[last.clip(min=0)], np.nan)
        return ObserverRecord(force, np.full(force.shape, np.nan), record.accepted)


def smooth_states(forward: KalmanObserver, steps: list[Step]) -> NDArray[np.float64]:
    """RTS backward pass over a forward pass's recorded steps: smoothed scaled states, one per step.

    Each step is ``(interval_ns, predicted, prior, posterior_x, posterior)``:
    ``interval_ns`` None at a (re)start, ``prior``/``posterior`` None where
    the forward filter was settled (the steady covariances of that interval).
    The recursion is :func:`smooth_backward`'s, over the steps held in memory.
    """
    if not steps:
        return np.zeros((0, forward.design.n_states))
    smoothed = list(smooth_backward(forward, reversed(steps)))
    smoothed.reverse()
    return np.array(smoothed)


#: Most settled smoother gains kept at once (one per distinct sample interval, ns).
GAIN_CACHE_SIZE = 4096


def smooth_backward(forward: KalmanObserver, steps_last_first: Iterable[Step]) -> Iterator[Matrix]:
    """The RTS backward recursion, streaming: steps last first in, smoothed states last first out.

    x^s_k = x_k + J_k (x^s_{k+1} - x^-_{k+1}), J_k = P+_k A' (P-_{k+1})^-1, with A of
    the interval from k to k+1; a step after a (re)start begins a segment of its own
    (x^s_k = x_k).  Only the step after the current one is kept, so the steps may come
    from a store on disk read backwards (bounded memory whatever the record's length).
    """
    steady_posterior = forward.steady.posterior
    gains: dict[int, Matrix] = {}
    later: tuple[int | None, list[float] | None, Matrix | None, Matrix] | None = None
    for interval_ns, predicted, prior, posterior_x, posterior in steps_last_first:
        state = np.asarray(posterior_x, dtype=np.float64)
        later_interval = None if later is None else later[0]
        if later is not None and later_interval is not None:
            _, later_predicted, later_prior, later_smoothed = later
            model, _ = forward.interval_model_between(later_interval)
            a = model.transition.A
            if later_prior is None and posterior is None:  # both settled: one gain per interval
                gain = gains.get(later_interval)
                if gain is None:
                    if len(gains) >= GAIN_CACHE_SIZE:  # stamps with ns jitter: a new interval
                        gains.clear()  # at nearly every sample; the cache stays bounded
                    gain = gains[later_interval] = linalg.solve(
                        model.steady_prior, a @ steady_posterior, assume_a="pos"
                    ).T
            else:
                p = steady_posterior if posterior is None else posterior
                gain = linalg.solve(
                    model.steady_prior if later_prior is None else later_prior,
                    a @ p,
                    assume_a="pos",
                ).T
            state = state + gain @ (later_smoothed - np.asarray(later_predicted))
        yield state
        later = (interval_ns, predicted, prior, state)
