"""External-force observers: what they share, and the load force observer.

Every observer takes, per sample ``k``, the measured motor angle theta_m [rad],
spring deformation x_s [m] and the motor torque tau_m [N m] applied from that
sample on (see :mod:`rfsea_core.plant` for the timing), and returns the
estimate of the external force d_l [N] at that sample.  ``update`` streams one
sample; ``run`` takes whole arrays and loops over the same ``update``, so
streaming and batch agree exactly.

What every observer shares (this module):

- :func:`check_sample`: a sample with a NaN, an infinity or a physically
  absurd value is rejected (:class:`SampleRejected`) before any arithmetic,
  so no estimate is ever non-finite.
- :class:`IntervalGrid`: irregular stamps.  Each sample interval gets its own
  discretization, exact on a grid of intervals ``interval_resolution_s``
  apart (10 us by default) up to four nominal intervals and 1 % apart beyond
  (so that a stream with long, ever-different gaps meets a bounded number of
  grid points), interpolated linearly in between (relative error ~1e-4: a few
  microseconds of timing error would cost newtons here, since the observer
  differentiates the motion).  Grid points are discretized when first met
  and cached: nothing is prepared up front.
- :class:`SampleClock`: a stamp that is not after the previous one is
  rejected; a gap longer than ``reset_after_s``, or a clock that went back
  by more than that, restarts the observer from the new sample.

The load force observer is a fixed linear filter, :class:`LinearObserver`,
in the discrete state-space form::

    f_k = C z_k + D w_k,   z_{k+1} = A z_k + B w_k,   w_k = [theta_m_k, x_s_k, tau_{k-1}, tau_k]

fused into one matrix so that a streamed sample costs one small
matrix-vector product in plain Python floats (cheaper than numpy at this
size).  The Kalman observers (:mod:`rfsea_core.kalman`) carry a covariance as
well and have a step of their own.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from operator import mul
from typing import Callable, NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ParameterError, SampleRejected
from .params import ActuatorParams
from .validation import check_interval, is_real, validated_columns

_INF = math.inf

#: The interval grid is linear up to this many nominal intervals, geometric beyond.
LINEAR_GRID_LIMIT = 4
#: Ratio of neighbouring grid intervals in the geometric part.
LOG_GRID_RATIO = 1.01
_LOG_STEP = math.log(LOG_GRID_RATIO)

#: Readings beyond these magnitudes are physically impossible for any SEA
#: (a million motor turns, a spring deformed by 10 m, a 10 kN m motor): such a
#: sample is corrupt and rejected as ``implausible``.  They are far outside
#: anything real and far inside the range where arithmetic would overflow.
PLAUSIBLE_MOTOR_ANGLE = 2.0 * math.pi * 1e6  # rad
PLAUSIBLE_SPRING_DEFORMATION = 10.0  # m
PLAUSIBLE_MOTOR_TORQUE = 1e4  # N m


def check_sample(motor_angle: float, spring_deformation: float, motor_torque: float) -> None:
    """Raise SampleRejected for a non-finite (``not_finite``) or absurd value (``implausible``)."""
    if not (
        -PLAUSIBLE_MOTOR_ANGLE <= motor_angle <= PLAUSIBLE_MOTOR_ANGLE
        and -PLAUSIBLE_SPRING_DEFORMATION <= spring_deformation <= PLAUSIBLE_SPRING_DEFORMATION
        and -PLAUSIBLE_MOTOR_TORQUE <= motor_torque <= PLAUSIBLE_MOTOR_TORQUE
    ):
        values = (motor_angle, spring_deformation, motor_torque)
        if all(-_INF < v < _INF for v in values):
            raise SampleRejected(
                "implausible", f"sample {values} is physically impossible (a corrupt reading)"
            )
        raise SampleRejected("not_finite", "sample has a NaN or infinite value")


class ObserverRecord(NamedTuple):
    """What :meth:`run_detailed` returns, one entry per input sample.

    ``force`` is the estimate, N (a rejected sample repeats the previous
    estimate, NaN before the first); ``std`` its standard deviation, N (NaN
    for observers without a covariance); ``accepted`` False where the sample
    was rejected (an outlier of the Kalman observers' innovation gate).
    """

    force: NDArray[np.float64]
    std: NDArray[np.float64]
    accepted: NDArray[np.bool_]


class IntervalGrid:
    """Sample intervals on a grid, linear to LINEAR_GRID_LIMIT nominal intervals, geometric beyond.

    Grid point ``k`` of the linear part is ``k * resolution_ns``; beyond it,
    neighbouring points are :data:`LOG_GRID_RATIO` apart.  An observer caches
    one discretization per grid point it meets and interpolates linearly in
    between.
    """

    def __init__(self, nominal_ns: int, resolution_ns: int) -> None:
        self.nominal_ns = int(nominal_ns)
        self.resolution_ns = int(resolution_ns)
        self._linear_keys = -(-LINEAR_GRID_LIMIT * self.nominal_ns // self.resolution_ns)
        self._linear_limit_ns = self._linear_keys * self.resolution_ns
        self.nominal_key = self.nearest(self.nominal_ns)

    def position(self, interval_ns: int) -> tuple[int, float]:
        """(k, f): the interval lies a fraction f of the way from grid point k to k + 1."""
        interval_ns = int(interval_ns)
        if interval_ns <= self._linear_limit_ns:
            key, remainder = divmod(interval_ns, self.resolution_ns)
            return key, remainder / self.resolution_ns
        steps = math.log(interval_ns / self._linear_limit_ns) / _LOG_STEP
        key = self._linear_keys + int(steps)
        lower, upper = self.nanoseconds(key), self.nanoseconds(key + 1)
        return key, min(max((interval_ns - lower) / (upper - lower), 0.0), 1.0)

    def nanoseconds(self, key: int) -> float:
        """The interval of a grid point, ns."""
        if key <= self._linear_keys:
            return float(key * self.resolution_ns)
        return self._linear_limit_ns * math.exp((key - self._linear_keys) * _LOG_STEP)

    def nearest(self, interval_ns: int) -> int:
        """The grid point nearest to an interval."""
        key, fraction = self.position(interval_ns)
        return key + (fraction >= 0.5)

    def seconds(self, key: int, nominal_s: float) -> float:
        """Seconds of a grid point; exactly ``nominal_s`` for the nominal point."""
        return nominal_s if key == self.nominal_key else self.nanoseconds(key) * 1e-9


#: What :meth:`SampleClock.advance` returns when the observer must restart.
RESTART = -1


class SampleClock:
    """The stamps of a stream: intervals between accepted samples, restarts, rejections.

    ``advance(stamp_ns)`` returns the interval since the last accepted sample
    (ns; the nominal one when stamps are not given) or :data:`RESTART`; it
    raises :class:`SampleRejected` (``duplicate_stamp``,
    ``stamp_out_of_order``) for a stamp not after the last one, unless the
    clock went back by more than ``reset_after_ns`` (a bag played again, a
    restarted clock), which restarts like a long gap.  ``accept`` records the
    stamp of a sample that was used.
    """

    def __init__(self, nominal_ns: int, reset_after_ns: int) -> None:
        self.nominal_ns = nominal_ns
        self.reset_after_ns = reset_after_ns
        self.last_ns: int | None = None

    def advance(self, stamp_ns: int | None) -> int:
        """The interval to a new sample's stamp, ns, or :data:`RESTART` (see the class)."""
        last = self.last_ns
        if stamp_ns is None or last is None:
            return self.nominal_ns
        interval = stamp_ns - last
        if interval == self.nominal_ns:
            return interval
        if interval > self.reset_after_ns or interval < -self.reset_after_ns:
            return RESTART
        if interval <= 0:
            kind = "duplicate_stamp" if interval == 0 else "stamp_out_of_order"
            raise SampleRejected(
                kind, f"stamp {stamp_ns} ns is not after the previous sample's {last} ns"
            )
        return interval

    def accept(self, stamp_ns: int | None, interval_ns: int) -> None:
        """Record the stamp of a sample that was used."""
        if stamp_ns is not None:
            self.last_ns = stamp_ns
        elif self.last_ns is not None:
            self.last_ns += interval_ns


def check_observer_timing(dt: float, reset_after_s: float, interval_resolution_s: float) -> None:
    """The timing settings every observer takes, checked together."""
    check_interval(dt)
    if not (is_real(reset_after_s) and math.isfinite(reset_after_s) and reset_after_s > dt):
        raise ParameterError(
            f"parameter 'reset_after_s' must exceed dt = {dt} s, got {reset_after_s!r}"
        )
    if not (is_real(interval_resolution_s) and 1e-9 <= interval_resolution_s <= dt):
        raise ParameterError(
            "parameter 'interval_resolution_s' must be between 1 ns and dt, "
            f"got {interval_resolution_s!r}"
        )


def run_streaming(
    update: Callable[..., float],
    columns: NDArray[np.float64],
    stamps: NDArray[np.int64] | None,
    std: Callable[[], float],
) -> ObserverRecord:
    """Loop ``update`` over validated columns; rejected samples repeat the previous estimate."""
    n = columns.shape[0]
    force = np.empty(n)
    spread = np.empty(n)
    accepted = np.ones(n, dtype=bool)
    last, last_std = math.nan, math.nan
    stamp_list = [None] * n if stamps is None else stamps.tolist()
    for k, ((angle, deformation, torque), stamp) in enumerate(zip(columns.tolist(), stamp_list)):
        try:
            last = update(angle, deformation, torque, stamp)
            last_std = std()
        except SampleRejected:
            accepted[k] = False
        force[k] = last
        spread[k] = last_std
    return ObserverRecord(force, spread, accepted)


class RecentSamples:
    """The last ``duration_s`` of a stream's samples, to bring a new observer up to date.

    A node that rebuilds its observer at run time (new settings) runs the new
    one over these samples before it takes over (:meth:`warm`), so the switch
    carries no start-up transient: the new observer has seen what the old one
    saw.  Bounded: ``duration_s / dt`` samples.
    """

    def __init__(self, duration_s: float, dt: float) -> None:
        from collections import deque

        check_interval(duration_s, "duration_s")
        check_interval(dt)
        self._samples: deque[tuple[float, float, float, int | None]] = deque(
            maxlen=max(1, int(round(duration_s / dt)))
        )

    def add(
        self,
        motor_angle: float,
        spring_deformation: float,
        motor_torque: float,
        stamp_ns: int | None = None,
    ) -> None:
        """Keep one accepted sample (the oldest one goes when full)."""
        self._samples.append((motor_angle, spring_deformation, motor_torque, stamp_ns))

    def __len__(self) -> int:
        return len(self._samples)

    def samples(self) -> list[tuple[float, float, float, int | None]]:
        """The kept samples, oldest first: (angle, deformation, torque, stamp)."""
        return list(self._samples)

    def warm(self, observer: "Streaming") -> float:
        """Reset ``observer``, feed it every kept sample; its last estimate (NaN if none)."""
        observer.reset()
        for motor_angle, spring_deformation, motor_torque, stamp_ns in self._samples:
            try:
                observer.update(motor_angle, spring_deformation, motor_torque, stamp_ns)
            except SampleRejected:
                pass
        return observer.estimate


class Streaming(Protocol):
    """What every streaming observer offers (the load force observer and the Kalman observers)."""

    name: str
    dt: float
    estimate: float

    @property
    def estimate_std(self) -> float:
        """Standard deviation of the last estimate, N (NaN if unknown)."""

    def reset(self) -> None:
        """Forget all samples."""

    def update(
        self,
        motor_angle: float,
        spring_deformation: float,
        motor_torque: float,
        stamp_ns: int | None = None,
    ) -> float:
        """Use one sample; the external-force estimate at it, N."""


class BatchOfStream(ABC):
    """``run`` and ``run_detailed`` of a streaming observer: a loop over its own ``update``.

    What makes batch and streaming one: the arrays are checked, the observer
    starts afresh and every sample goes through :meth:`update`, so chunked
    streaming equals a batch run exactly.
    """

    @property
    @abstractmethod
    def estimate_std(self) -> float:
        """Standard deviation of the last estimate, N (NaN if unknown)."""

    @abstractmethod
    def reset(self) -> None:
        """Forget all samples; the next one initializes the observer."""

    @abstractmethod
    def update(
        self,
        motor_angle: float,
        spring_deformation: float,
        motor_torque: float,
        stamp_ns: int | None = None,
    ) -> float:
        """Use one sample; the external-force estimate at it, N."""

    def run(
        self,
        motor_angle: ArrayLike,
        spring_deformation: ArrayLike,
        motor_torque: ArrayLike,
        stamps_ns: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """Estimate over whole arrays (same step as :meth:`update`); starts afresh.

        Raises :class:`InputError` on arrays of different lengths, non-finite
        values or stamps that do not increase.  A sample the observer rejects
        (a reading the Kalman observers' gate refuses) repeats the previous
        estimate (see :meth:`run_detailed`).
        """
        return self.run_detailed(motor_angle, spring_deformation, motor_torque, stamps_ns).force

    def run_detailed(
        self,
        motor_angle: ArrayLike,
        spring_deformation: ArrayLike,
        motor_torque: ArrayLike,
        stamps_ns: ArrayLike | None = None,
    ) -> ObserverRecord:
        """As :meth:`run`, with the std and the rejected samples (an ObserverRecord)."""
        columns, stamps = validated_columns(
            motor_angle, spring_deformation, motor_torque, stamps_ns
        )
        self.reset()
        return run_streaming(self.update, columns, stamps, lambda: self.estimate_std)


class Discretization(NamedTuple):
    """Matrices of a linear observer for one sample interval (see module docstring).

    ``A`` (n, n), ``B`` (n, 4), ``C`` (n,), ``D`` (4,): the estimate is
    ``C @ z + D @ w`` and the next state ``A @ z + B @ w``.
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    D: NDArray[np.float64]


class LinearObserver(BatchOfStream):
    """Streaming and batch external-force estimation by a fixed linear filter, one shared step.

    Parameters
    ----------
    discretize : callable
        ``discretize(dt_seconds) -> Discretization``.
    dt : float
        Nominal sample interval, s.
    name : str
        The observer's name (``lfo``...).
    reset_after_s : float
        A stamp gap longer than this restarts the observer.
    interval_resolution_s : float
        Resolution of the interval grid, s (see :class:`IntervalGrid`).
    """

    #: No covariance: the standard deviation of the estimate is unknown.
    force_std: float | None = None

    def __init__(
        self,
        discretize: Callable[[float], Discretization],
        dt: float,
        *,
        name: str,
        reset_after_s: float = 0.25,
        interval_resolution_s: float = 1e-5,
    ) -> None:
        check_observer_timing(dt, reset_after_s, interval_resolution_s)
        self.name = name
        self.dt = float(dt)
        self._discretize = discretize
        nominal_ns = int(round(self.dt * 1e9))
        self.grid = IntervalGrid(nominal_ns, int(round(interval_resolution_s * 1e9)))
        self.clock = SampleClock(nominal_ns, int(reset_after_s * 1e9))
        self._rows_by_key: dict[int, tuple[tuple[float, ...], ...]] = {}
        nominal = discretize(self.dt)
        self._nominal = nominal
        self._nominal_rows = _fused_rows(nominal)
        self._rows_by_key[self.grid.nominal_key] = self._nominal_rows
        self.reset()

    def discretization(self, interval_s: float | None = None) -> Discretization:
        """The filter's matrices over ``interval_s`` (default the nominal interval)."""
        return self._nominal if interval_s is None else self._discretize(interval_s)

    @property
    def estimate_std(self) -> float:
        """Standard deviation of the last estimate: unknown (NaN) for a fixed filter."""
        return math.nan

    # -- streaming -------------------------------------------------------
    def reset(self) -> None:
        """Forget all samples; the next one initializes the observer."""
        self._state: list[float] | None = None
        self.clock.last_ns = None
        self._previous_torque = 0.0
        self.estimate = math.nan

    def update(
        self,
        motor_angle: float,
        spring_deformation: float,
        motor_torque: float,
        stamp_ns: int | None = None,
    ) -> float:
        """Use one sample; return the external-force estimate at it, N.

        Raises :class:`SampleRejected` (state untouched) for a non-finite or
        absurd value or a stamp not after the previous one (see
        :class:`SampleClock` for restarts).
        """
        check_sample(motor_angle, spring_deformation, motor_torque)
        if self._state is None:
            return self._start(motor_angle, spring_deformation, motor_torque, stamp_ns)
        interval = self.clock.advance(stamp_ns)
        if interval == RESTART:
            return self._start(motor_angle, spring_deformation, motor_torque, stamp_ns)
        rows = (
            self._nominal_rows if interval == self.grid.nominal_ns else self._rows_between(interval)
        )
        self.clock.accept(stamp_ns, interval)
        augmented = self._state + [
            motor_angle,
            spring_deformation,
            self._previous_torque,
            motor_torque,
        ]
        values = [sum(map(mul, row, augmented)) for row in rows]
        self.estimate = values.pop()
        self._state = values
        self._previous_torque = motor_torque
        return self.estimate

    def _start(
        self,
        motor_angle: float,
        spring_deformation: float,
        motor_torque: float,
        stamp_ns: int | None,
    ) -> float:
        """Initialize as if the sample, its torque included, had been held for ever (at rest)."""
        d = self._nominal
        w = np.array([motor_angle, spring_deformation, motor_torque, motor_torque])
        z = np.linalg.solve(np.eye(d.A.shape[0]) - d.A, d.B @ w)
        self._state = [float(v) for v in z]
        self.clock.last_ns = stamp_ns
        self._previous_torque = motor_torque
        self.estimate = float(d.C @ z + d.D @ w)
        return self.estimate

    def _rows_between(self, interval_ns: int) -> tuple[tuple[float, ...], ...] | list[list[float]]:
        """Rows for any interval: a grid point's, or linear interpolation of its two neighbours'."""
        key, fraction = self.grid.position(interval_ns)
        lower = self._grid_rows(key)
        if fraction == 0.0:
            return lower
        upper = self._grid_rows(key + 1)
        return [
            [a + fraction * (b - a) for a, b in zip(row_a, row_b)]
            for row_a, row_b in zip(lower, upper)
        ]

    def _grid_rows(self, key: int) -> tuple[tuple[float, ...], ...]:
        rows = self._rows_by_key.get(key)
        if rows is None:
            rows = self._rows_by_key[key] = _fused_rows(
                self._discretize(self.grid.seconds(key, self.dt))
            )
        return rows


def _fused_rows(d: Discretization) -> tuple[tuple[float, ...], ...]:
    """Rows of [[A, B], [C, D]] as tuples of floats: the next state, then the estimate.

    A last input column of zeros (the current torque, unused by a filter that
    ignores the torque) is left out: the step's ``map`` stops at the shorter row.
    """
    fused = np.vstack([np.hstack([d.A, d.B]), np.hstack([d.C, d.D])[None, :]])
    if not fused[:, -1].any():
        fused = fused[:, :-1]
    return tuple(tuple(float(v) for v in row) for row in fused)


# ---------------------------------------------------------------------------
# Load force observer (eqs. 24-26)
# ---------------------------------------------------------------------------


def load_force_observer(
    params: ActuatorParams,
    dt: float = 1e-3,
    *,
    cutoff_hz: float = 50.0,
    neglect_spring_motion: bool = False,
    reset_after_s: float = 0.25,
    spring_force: bool = True,
) -> LinearObserver:
    """Load force observer of eq. (25) with the sign convention of eq. (12).

    From (12), d_l = Pl^-1 x_l + Ps^-1 x_s with Pl^-1 = Ml s^2 + Bl s and
    Ps^-1 = Ms s^2 + Bs s + Ks.  With x_l = x_s + theta_m / Nm and the
    Q-filter::

        d_hat = Q(s) [(Ml s^2 + Bl s)/Nm theta_m + ((Ml+Ms) s^2 + (Bl+Bs) s + Ks) x_s]

    ``neglect_spring_motion=True`` is the thesis's simplification Ps^-1 ~ Ks
    (Ms s^2 + Bs s dropped).  Both channels share Q's denominator, so the
    filter has two continuous states, stepped with the trapezoidal rule (the
    bilinear transform, not pre-warped: that keeps the inverse dynamics exact
    at low frequency, where the force is, and moves Q's corner by under 1 %
    at 1 kHz).  The positions are samples of smooth signals, for which the
    trapezoidal rule is the fitting assumption.  The motor torque is not used.

    ``spring_force=False`` leaves out the Ks x_s term: the estimate is then
    d_l - Ks x_s filtered, the load's (and spring part's) own reaction
    Ml x_l'' + Bl x_l' + Ms x_s'' + Bs x_s' -- the gap between the external
    and the spring force the thesis measures (Sec. 5.2); the zero-force
    estimate loop feeds it forward.
    """
    if not (isinstance(cutoff_hz, (int, float)) and 0.0 < cutoff_hz and math.isfinite(cutoff_hz)):
        raise ParameterError(f"parameter 'cutoff_hz' must be a frequency > 0 Hz, got {cutoff_hz!r}")
    check_interval(dt)
    if cutoff_hz >= 0.5 / dt:
        raise ParameterError(
            f"parameter 'cutoff_hz' ({cutoff_hz} Hz) must be below the Nyquist "
            f"frequency {0.5 / dt:g} Hz of dt = {dt} s"
        )
    p = params
    n = p.transmission_ratio
    spring_mass = 0.0 if neglect_spring_motion else p.spring_mass
    spring_damping = 0.0 if neglect_spring_motion else p.spring_damping
    wc = 2.0 * math.pi * cutoff_hz
    # Numerator coefficients (s^2, s, 1) of Pl^-1/Nm on theta_m and of Pl^-1 + Ps^-1 on x_s.
    numerators = np.array(
        [
            [p.load_mass / n, p.load_damping / n, 0.0],
            [
                p.load_mass + spring_mass,
                p.load_damping + spring_damping,
                p.spring_stiffness if spring_force else 0.0,
            ],
        ]
    )
    # Both channels share Q's denominator s^2 + 2 wc s + wc^2: one observable-canonical
    # realization with two inputs.  wc^2 (a s^2 + b s + c) / den = wc^2 a + wc^2 ((b - 2 wc a) s
    # + (c - wc^2 a)) / den.
    a_c = np.array([[-2.0 * wc, 1.0], [-(wc**2), 0.0]])
    b_c = np.zeros((2, 2))
    b_c[0] = wc**2 * (numerators[:, 1] - 2.0 * wc * numerators[:, 0])
    b_c[1] = wc**2 * (numerators[:, 2] - wc**2 * numerators[:, 0])
    c_c = np.array([1.0, 0.0])
    d_c = np.array([wc**2 * numerators[0, 0], wc**2 * numerators[1, 0]])

    eye = np.eye(2)

    def discretize(interval: float) -> Discretization:
        # Trapezoidal rule on the continuous state x:  x_k = Phi x_{k-1} + Gamma (u_{k-1} + u_k).
        # The observer's state is [x_{k-1}, u_{k-1}] (u = [theta_m, x_s]), which means the same
        # thing whatever the interval, so irregular stamps switch matrices without a jump.
        ima = eye - 0.5 * interval * a_c
        phi = np.linalg.solve(ima, eye + 0.5 * interval * a_c)
        gamma = np.linalg.solve(ima, 0.5 * interval * b_c)
        a_d = np.zeros((4, 4))
        a_d[:2, :2], a_d[:2, 2:] = phi, gamma
        b_d = np.zeros((4, 4))
        b_d[:2, :2], b_d[2:, :2] = gamma, eye
        c_d = np.concatenate([c_c @ phi, c_c @ gamma])
        d_d = np.concatenate([c_c @ gamma + d_c, [0.0, 0.0]])
        return Discretization(a_d, b_d, c_d, d_d)

    name = "lfo_thesis" if neglect_spring_motion else "lfo"
    if not spring_force:
        name += "_reaction"
    return LinearObserver(discretize, dt, name=name, reset_after_s=reset_after_s)
