"""The safety layer of one axis: protective stops that trust neither the controller nor one sensor.

:class:`SafetyMonitor` is fed by the actuator driver with every hardware
sample (before any controller sees it) and with the torque the driver applied;
it decides whether the axis may carry torque.  It never computes a command: it
can only veto one.  Its checks, each with its limit in :class:`SafetyLimits`:

- **force**: the measured spring force Ks x_s, or the estimated external force
  when the driver estimates one, beyond ``max_force_n``;
- **speed**: the load speed (filtered from both encoders) beyond ``max_speed_mps``;
- **travel**: the load within ``soft_limit_margin_m`` of the travel limit and
  moving towards it;
- **saturation**: the torque at the drive's limit for longer than
  ``max_saturation_s`` within ``saturation_window_s`` (a limit cycle);
- **plausibility** of the sensors:

  * *stamps* that do not increase (frozen, or running backwards),
    ``max_stamp_faults`` in a row; such samples are never accepted;
  * a *stall*: no accepted sample for ``max_sample_gap_s`` (steady clock):
    the time since the last accepted sample, not since the last message;
  * a *burst*: samples delivered faster than they were taken, by more than
    ``max_backlog_s`` (a stall upstream released all at once: each sample is
    old news by the time it arrives);
  * the *two encoders disagree*: the motor encoder and the torque give the
    force the spring exerts on the motor, Nm (Jm θm'' + Bm θm' - τm) (eq. 13
    with eq. 12 substituted: the motor is accelerated by its torque and the
    spring's reaction Ms x_s'' + Bs x_s' + Ks x_s only), independent of the
    spring encoder and of the load.  When it and the spring encoder's
    Ms x_s'' + Bs x_s' + Ks x_s differ by more than ``max_residual_n``
    (+ ``residual_torque_share`` of Nm |τm|, for a torque constant off by that
    share) for ``residual_time_s``, one of them lies: a stuck or sign-flipped
    spring encoder, a stuck motor encoder, a torque that is not the one
    recorded.  Both signals go through the same low-pass state-variable
    filter (``motion_filter_hz``), so their derivatives are consistent;
  * the estimator refusing the readings (its innovation gate): more than
    ``max_rejected_share`` of the last ``rejected_window`` samples.

Any check latches a **protective stop**: IEC 60204-1 stop category 0, torque
off at once (the drive stays powered and keeps reading).  Category 0 rather
than a controlled (category 1) stop because several causes are sensors that
lie: a braking controller would act on the very reading that is wrong.  With
the torque off, the motor's own reflected inertia and damping (Jm Nm² ~ 395 kg,
Bm Nm² ~ 3.7 kN s/m with Table 1) are all the hand holds: passive, and the
spring can give back only the energy it holds.  The stop stays latched until
:meth:`SafetyMonitor.reset` finds the axis in a safe state (recent accepted
samples, force and speed below half their limits, not at the travel limit).

Pure: the driver gives the clock (steady seconds) and the samples; every
method is a few float operations per sample.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass, fields
from typing import NamedTuple, Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm

from .errors import ParameterError
from .params import ActuatorParams
from .validation import positive_number

#: Motor speed at which the Coulomb friction model reaches 76 % of its value, rad/s.
_FRICTION_RATE = 5.0

#: Description and unit of every safety limit, as the driver's ``safety.<name>`` parameters.
SAFETY_DOCS: dict[str, str] = {
    "max_force_n": "protective stop: spring force or estimated external force above this, N",
    "max_speed_mps": "protective stop: load speed above this, m/s",
    "soft_limit_margin_m": "protective stop: load this close to the travel limit, moving out, m",
    "max_saturation_s": "protective stop: torque saturated longer than this within the window, s",
    "saturation_window_s": "window of the saturation check, s",
    "max_sample_gap_s": "protective stop: no accepted sample for this long (steady clock), s",
    "max_backlog_s": "protective stop: samples delivered this much faster than taken (burst), s",
    "max_stamp_faults": "protective stop: this many non-increasing sample stamps in a row",
    "max_residual_n": "protective stop: motor-side and spring-encoder forces disagree by this, N",
    "residual_torque_share": "encoder check: largest torque-constant error it learns, share",
    "residual_motor_share": "encoder check: Jm and Bm are known to this share",
    "residual_friction_nm": "encoder check: largest unknown motor Coulomb friction it learns, N m",
    "residual_memory_s": "encoder check: memory of its torque-error fit, s",
    "residual_learn_s": "encoder check: after a (re)start it learns the torque error so long, s",
    "residual_time_s": "the encoders must disagree this long to stop, s",
    "motion_filter_hz": "cut-off of the filter giving velocities and accelerations, Hz",
    "max_rejected_share": "protective stop: estimator refuses more than this share of samples",
    "rejected_window": "samples over which the estimator's refusals are counted",
    "settle_s": "after a (re)start the encoder check waits this long for its filter to settle, s",
    "reset_clean_s": "a reset needs this long of plausible samples (stamps, encoders), s",
}


@dataclass(frozen=True)
class SafetyLimits:
    """The limits of the safety layer (units in the names; see :data:`SAFETY_DOCS`).

    The defaults suit the thesis's stage held by a hand: ISO/TS 15066 allows
    140 N of quasi-static contact force on a hand; the layer stops at 100 N.
    A person guiding the load moves it at up to ~0.1-0.2 m/s.
    """

    max_force_n: float = 100.0
    max_speed_mps: float = 0.3
    soft_limit_margin_m: float = 0.01
    max_saturation_s: float = 0.3
    saturation_window_s: float = 1.0
    max_sample_gap_s: float = 0.1
    max_backlog_s: float = 0.1
    max_stamp_faults: int = 3
    max_residual_n: float = 15.0
    residual_torque_share: float = 0.15
    residual_motor_share: float = 0.1
    residual_friction_nm: float = 0.005
    residual_memory_s: float = 10.0
    residual_learn_s: float = 1.0
    residual_time_s: float = 0.03
    motion_filter_hz: float = 20.0
    max_rejected_share: float = 0.3
    rejected_window: int = 100
    settle_s: float = 0.15
    reset_clean_s: float = 0.5

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("max_stamp_faults", "rejected_window"):
                if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                    raise ParameterError(
                        f"parameter 'safety.{f.name}' must be an integer >= 1, got {value!r}"
                    )
            else:
                positive_number(value, f"safety.{f.name}")
        if self.max_saturation_s >= self.saturation_window_s:
            raise ParameterError(
                f"parameter 'safety.max_saturation_s' ({self.max_saturation_s:g} s) must be "
                f"shorter than safety.saturation_window_s ({self.saturation_window_s:g} s)"
            )
        if self.max_rejected_share >= 1.0:
            raise ParameterError(
                "parameter 'safety.max_rejected_share' must be < 1, "
                f"got {self.max_rejected_share!r}"
            )

    def as_dict(self) -> dict[str, float | int]:
        """The limits by name."""
        return asdict(self)


class SafetyVerdict(NamedTuple):
    """What the monitor says after a sample or a tick."""

    accepted: bool  # the sample may be used (stamp increasing, axis not stopped)
    stopped: bool  # a protective stop is latched: torque off
    cause: str  # why it stopped ("" while running)


#: (Ad, the held input's Bd, the ramp's rise Bd) as flat tuples of floats.
_Transition = tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]


class MotionFilter:
    """Position, velocity and acceleration of several signals: a third-order low-pass.

    Each signal y goes through (s + w)^-3 w^3 in state-variable form, so its
    filtered position, velocity and acceleration are all states (none feeds
    the input straight through, which would put w^2 times every sample's step
    into the acceleration).  Over each interval an input is either held (a
    torque applied over it) or the straight line between its two samples (a
    sampled position: held at either end, or at their mean, a position's
    saw-tooth would bias the acceleration by w^3 dt^2 / 12 times the velocity,
    ~80 N of motor inertia at 200 Hz); each interval is stepped exactly,
    cached on a 10 us grid, so irregular intervals are exact.  The first sample
    sets the states at rest on it.
    """

    def __init__(self, cutoff_hz: float, signals: int) -> None:
        w = 2.0 * math.pi * positive_number(cutoff_hz, "cutoff_hz")
        self.omega = w
        self._a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-(w**3), -3 * w**2, -3 * w]])
        self._b = np.array([0.0, 0.0, w**3])
        self._discrete: dict[int, _Transition] = {}
        self._signals = signals
        # per signal [position, velocity, acceleration], plain floats (this runs per sample)
        self._state = [[0.0, 0.0, 0.0] for _ in range(signals)]
        self.started = False

    @property
    def states(self) -> NDArray[np.float64]:
        """The states, shape (3, signals): rows position, velocity, acceleration."""
        return np.array(self._state, dtype=np.float64).T

    def signal(self, index: int) -> tuple[float, float, float]:
        """(position, velocity, acceleration) of one signal."""
        p, v, a = self._state[index]
        return p, v, a

    def reset(self) -> None:
        """Forget the signals; the next values start the filter at rest."""
        self.started = False
        self._state = [[0.0, 0.0, 0.0] for _ in range(self._signals)]

    def _transition(self, interval_s: float) -> _Transition:
        """(Ad, Bd for a held input, Bd of a ramp's rise) over the interval, as flat tuples."""
        key = max(1, int(round(interval_s * 1e5)))
        cached = self._discrete.get(key)
        if cached is None:
            span = key * 1e-5
            # expm([[A T, B T, 0], [0, 0, 1], [0, 0, 0]]) holds Ad, the held input's integral
            # and the integral of a ramp's rise, weighted (1 - s/T) s before the interval's end
            augmented = np.zeros((5, 5))
            augmented[:3, :3] = self._a * span
            augmented[:3, 3] = self._b * span
            augmented[3, 4] = 1.0
            blocks = expm(augmented)
            held, ramp = blocks[:3, 3], blocks[:3, 4]
            cached = (
                tuple(blocks[:3, :3].ravel().tolist()),
                tuple(held.tolist()),
                tuple(ramp.tolist()),
            )
            if len(self._discrete) < 1024:
                self._discrete[key] = cached
        return cached

    def step(
        self, start: Sequence[float], interval_s: float, end: Sequence[float] | None = None
    ) -> None:
        """Advance over ``interval_s``: each input held at ``start``, or linear to ``end`` (exact).

        With ``end`` the input is the straight line between the two samples
        (a first-order hold): a sampled position then needs no hold of its
        own, and a ramp is filtered without the saw-tooth of a held one.
        """
        if not self.started or interval_s <= 0.0:
            if not self.started:
                values = start if end is None else end
                self._state = [[float(value), 0.0, 0.0] for value in values]
                self.started = True
            return
        (a00, a01, a02, a10, a11, a12, a20, a21, a22), (b0, b1, b2), (r0, r1, r2) = (
            self._transition(interval_s)
        )
        ends = start if end is None else end
        for state, first, last in zip(self._state, start, ends):
            p, v, a = state
            rise = last - first
            state[0] = a00 * p + a01 * v + a02 * a + b0 * first + r0 * rise
            state[1] = a10 * p + a11 * v + a12 * a + b1 * first + r1 * rise
            state[2] = a20 * p + a21 * v + a22 * a + b2 * first + r2 * rise


class SafetyMonitor:
    """The protective-stop logic of one axis (module docstring).

    Parameters
    ----------
    params : ActuatorParams
        The axis's model (Jm, Bm, Ms, Bs, Ks, Nm are used by the encoder check).
    limits : SafetyLimits
        The limits.
    travel_limit_m : float
        The drive's travel limit of the load from its start position, m.
    torque_limit_nm : float
        The drive's torque limit, N m: a torque at it counts as saturated.
    """

    def __init__(
        self,
        params: ActuatorParams,
        limits: SafetyLimits,
        travel_limit_m: float,
        torque_limit_nm: float,
    ) -> None:
        self.params = params
        self.limits = limits
        self.travel_limit_m = positive_number(travel_limit_m, "travel_limit")
        self.torque_limit_nm = positive_number(torque_limit_nm, "torque_limit")
        self.stops = 0
        self._stopped = False
        self._cause = ""
        self._last_accepted_s: float | None = None
        self._armed_s: float | None = None
        self._filter = MotionFilter(limits.motion_filter_hz, 3)  # θm, x_s, τm
        self._previous = [0.0, 0.0]
        self._saturation: deque[tuple[float, float]] = deque()
        self._error_bounds = (limits.residual_torque_share, limits.residual_friction_nm)
        n = params.transmission_ratio
        # a prior of no error, as strong as 0.1 s of data with 10 N of torque and the motor turning
        self._prior = (100.0 * 10.0**2, 100.0 * n * n)
        self._rejections: deque[bool] = deque(maxlen=limits.rejected_window)
        self.restart()

    # -- state ----------------------------------------------------------------
    @property
    def stopped(self) -> bool:
        """Whether a protective stop is latched (torque off)."""
        return self._stopped

    @property
    def cause(self) -> str:
        """Why the axis stopped ("" while running)."""
        return self._cause

    @property
    def verdict(self) -> SafetyVerdict:
        """The state now, as a :class:`SafetyVerdict` (accepted refers to no sample)."""
        return SafetyVerdict(not self._stopped, self._stopped, self._cause)

    @property
    def load_speed(self) -> float:
        """The filtered load velocity, m/s (x_s' + θm'/Nm)."""
        motor_rate = self._filter.signal(0)[1]
        return self._filter.signal(1)[1] + motor_rate / self.params.transmission_ratio

    @property
    def encoder_residual(self) -> float:
        """The last disagreement of the motor-side and the spring-encoder force, N."""
        return self._residual

    @property
    def saturated_s(self) -> float:
        """Torque-saturated time within the last window, s."""
        return self._saturated_sum

    def restart(self) -> None:
        """Forget the signals (not a latched stop): after activation, a gap, a reset."""
        self._filter.reset()
        self._last_stamp_ns: int | None = None
        self._last_arrival_s: float | None = None
        self._stamp_faults = 0
        self._backlog_s = 0.0
        self._residual = 0.0
        self._residual_since_s: float | None = None
        # exponentially weighted normal equations of the torque-error fit: s11, s12, s22, m1, m2
        self._fit = (0.0, 0.0, 0.0, 0.0, 0.0)
        #: the torque error learnt: (share of the recorded torque, motor Coulomb friction N m)
        self.torque_error = (0.0, 0.0)
        self._saturation.clear()
        self._saturated_sum = 0.0
        self._rejections.clear()
        self._spring_force = 0.0
        self._external_force = 0.0
        self._load_position = 0.0
        self._started_s: float | None = None  # the filters' first sample since the restart
        self._clean_since_s: float | None = None  # plausible samples since then (for a reset)

    def arm(self, now_s: float) -> None:
        """Start watching for samples from ``now_s`` (the driver became active)."""
        self.restart()
        self._armed_s = now_s
        self._last_accepted_s = None

    def disarm(self) -> None:
        """Stop the stall check (the driver is inactive: it applies no torque)."""
        self._armed_s = None

    def trip(self, cause: str) -> SafetyVerdict:
        """Latch a protective stop for ``cause`` (also for causes found outside: a drive fault)."""
        if not self._stopped:
            self._stopped = True
            self._cause = cause
            self.stops += 1
        return self.verdict

    def reset(self, now_s: float) -> tuple[bool, str]:
        """Clear a latched stop if the axis is safe now; (done, why not or what was cleared)."""
        if not self._stopped:
            return True, "no protective stop latched"
        limits = self.limits
        last = self._last_accepted_s
        if last is None or now_s - last > limits.max_sample_gap_s:
            return False, "no recent accepted sample: the sensors must deliver first"
        if abs(self._spring_force) > 0.5 * limits.max_force_n:
            return False, (
                f"spring force {self._spring_force:+.1f} N is above half the limit "
                f"({0.5 * limits.max_force_n:g} N): release the load first"
            )
        if abs(self._external_force) > 0.5 * limits.max_force_n:
            return False, (
                f"estimated external force {self._external_force:+.1f} N is above half the limit "
                f"({0.5 * limits.max_force_n:g} N): release the load first"
            )
        if abs(self.load_speed) > 0.5 * limits.max_speed_mps:
            return False, f"the load moves at {self.load_speed:+.3f} m/s: hold it still first"
        edge = self.travel_limit_m - limits.soft_limit_margin_m
        if abs(self._load_position) > edge:
            return False, (
                f"the load is at {self._load_position:+.4f} m, within "
                f"{limits.soft_limit_margin_m:g} m of the travel limit: move it back first"
            )
        clean = self._clean_since_s
        if clean is None or last - clean < limits.reset_clean_s:
            return False, (
                f"the sensors have not been plausible for {limits.reset_clean_s:g} s "
                "(stamps increasing, the encoders agreeing): the fault is still there"
            )
        cleared = self._cause
        self._stopped = False
        self._cause = ""
        last_stamp, previous = self._last_stamp_ns, list(self._previous)
        self.restart()
        self._last_stamp_ns = last_stamp  # stamps must go on increasing across the reset
        self._previous = previous
        self._last_accepted_s = now_s
        return True, f"protective stop cleared (was: {cleared})"

    # -- per sample -----------------------------------------------------------
    def on_sample(
        self,
        stamp_ns: int,
        arrival_s: float,
        motor_angle: float,
        spring_deformation: float,
        applied_torque: float,
        load_position: float,
        external_force: float | None = None,
    ) -> SafetyVerdict:
        """Check one sample [ns, steady s, rad, m, N m applied since, m from start, N].

        ``applied_torque`` is the torque the drive applied from the previous
        sample to this one.  A sample with a stamp not after the previous one
        is not accepted (and counts towards the stamp check).
        """
        limits = self.limits
        last_stamp = self._last_stamp_ns
        if last_stamp is not None and stamp_ns <= last_stamp:
            self._clean_since_s = None
            self._stamp_faults += 1
            if self._stamp_faults >= limits.max_stamp_faults:
                self.trip(
                    f"sample stamps not increasing ({self._stamp_faults} in a row: "
                    "frozen or running backwards)"
                )
            return SafetyVerdict(False, self._stopped, self._cause)
        self._stamp_faults = 0
        interval_s = 0.0 if last_stamp is None else (stamp_ns - last_stamp) * 1e-9
        last_arrival = self._last_arrival_s
        if last_arrival is not None:
            # samples delivered faster than they were taken pile up as backlog
            self._backlog_s = max(0.0, self._backlog_s + interval_s - (arrival_s - last_arrival))
        self._last_stamp_ns = stamp_ns
        self._last_arrival_s = arrival_s
        self._last_accepted_s = arrival_s
        if interval_s > limits.max_sample_gap_s:
            # the filters' history is too old to differentiate across
            self._filter.reset()
            self._residual_since_s = None
            interval_s = 0.0
        if not self._filter.started:
            self._started_s = arrival_s
        p = self.params
        self._spring_force = p.spring_stiffness * spring_deformation
        self._load_position = load_position
        previous = self._previous
        # the positions along the line between their samples, the torque held as applied
        self._filter.step(
            (previous[0], previous[1], applied_torque),
            interval_s,
            (motor_angle, spring_deformation, applied_torque),
        )
        previous[0], previous[1] = motor_angle, spring_deformation
        if self._stopped:
            # stopped (no torque): the encoders are still cross-checked, for a reset to rely on
            self._plausible(arrival_s, self._encoder_cause(arrival_s, interval_s) == "")
            return SafetyVerdict(True, True, self._cause)
        cause = (
            self._force_cause(external_force)
            or self._motion_cause(load_position)
            or self._saturation_cause(arrival_s, applied_torque, interval_s)
            or self._encoder_cause(arrival_s, interval_s)
            or self._backlog_cause()
        )
        if cause:
            self.trip(cause)
        self._plausible(arrival_s, not cause)
        return SafetyVerdict(True, self._stopped, self._cause)

    def _plausible(self, now_s: float, plausible: bool) -> None:
        """Track since when the samples have been plausible (what a reset asks for)."""
        if not plausible:
            self._clean_since_s = None
        elif self._clean_since_s is None:
            self._clean_since_s = now_s

    @property
    def sensing(self) -> bool:
        """Whether a sample was accepted since arming (before one, the driver applies no torque)."""
        return self._last_accepted_s is not None

    def on_tick(self, now_s: float) -> SafetyVerdict:
        """The stall check, on the driver's timer (steady seconds).

        It counts from the last accepted sample; before the first one after
        arming there is nothing to stall (the driver applies no torque then).
        """
        since = self._last_accepted_s
        if not self._stopped and self._armed_s is not None and since is not None:
            gap = now_s - since
            if gap > self.limits.max_sample_gap_s:
                self.trip(f"no accepted sample for {gap:.3f} s (sensors or stamps stalled)")
        return self.verdict

    def on_external_force(self, force_n: float) -> SafetyVerdict:
        """The estimated external force at the last sample, N (the force check; a reset)."""
        self._external_force = force_n
        cause = self._external_force_cause()
        if cause and not self._stopped:
            self.trip(cause)
        return self.verdict

    def on_estimator_verdict(self, rejected: bool) -> SafetyVerdict:
        """Count the estimator's verdict on the last sample (True: its gate refused it)."""
        window = self._rejections
        window.append(rejected)
        if not self._stopped and len(window) == window.maxlen:
            refused = sum(window)
            if refused > self.limits.max_rejected_share * len(window):
                self.trip(
                    f"readings the model cannot explain: the estimator refused {refused} "
                    f"of the last {len(window)} samples"
                )
        return self.verdict

    # -- the checks -----------------------------------------------------------
    def _force_cause(self, external_force: float | None) -> str:
        limit = self.limits.max_force_n
        if abs(self._spring_force) > limit:
            return f"spring force {self._spring_force:+.1f} N beyond {limit:g} N"
        if external_force is not None:
            self._external_force = external_force
            return self._external_force_cause()
        return ""

    def _external_force_cause(self) -> str:
        force, limit = self._external_force, self.limits.max_force_n
        if abs(force) > limit:
            return f"estimated external force {force:+.1f} N beyond {limit:g} N"
        return ""

    def _motion_cause(self, load_position: float) -> str:
        limits = self.limits
        speed = self.load_speed
        if abs(speed) > limits.max_speed_mps:
            return f"load speed {speed:+.3f} m/s beyond {limits.max_speed_mps:g} m/s"
        edge = self.travel_limit_m - limits.soft_limit_margin_m
        if abs(load_position) > edge and load_position * speed > 0.0:
            return (
                f"load at {load_position:+.4f} m moving towards the travel limit "
                f"({self.travel_limit_m:g} m, margin {limits.soft_limit_margin_m:g} m)"
            )
        return ""

    def _saturation_cause(self, now_s: float, torque: float, interval_s: float) -> str:
        limits = self.limits
        window = self._saturation
        if abs(torque) >= self.torque_limit_nm * (1.0 - 1e-9) and interval_s > 0.0:
            window.append((now_s, interval_s))
            self._saturated_sum += interval_s
        while window and window[0][0] < now_s - limits.saturation_window_s:
            self._saturated_sum -= window.popleft()[1]
        if self._saturated_sum > limits.max_saturation_s:
            return (
                f"torque at its limit for {self._saturated_sum:.2f} s of the last "
                f"{limits.saturation_window_s:g} s (a limit cycle)"
            )
        return ""

    def _encoder_cause(self, now_s: float, interval_s: float) -> str:
        """The encoder cross-check: what the torque error the stage may have cannot explain."""
        p, limits = self.params, self.limits
        _, rate, accel = self._filter.signal(0)
        deformation, deformation_rate, deformation_accel = self._filter.signal(1)
        torque = self._filter.signal(2)[0]
        n = p.transmission_ratio
        motor_side = n * (p.motor_inertia * accel + p.motor_damping * rate - torque)
        known_friction = getattr(p, "motor_coulomb_friction", 0.0)
        if known_friction:
            motor_side += n * known_friction * math.tanh(rate / _FRICTION_RATE)
        spring_side = (
            p.spring_mass * deformation_accel
            + p.spring_damping * deformation_rate
            + p.spring_stiffness * deformation
        )
        residual = motor_side - spring_side
        started = self._started_s
        if started is None or now_s - started < limits.settle_s:
            self._residual = 0.0  # the filter still settles on a load that was moving
            self._residual_since_s = None
            return ""
        # a torque constant off and unknown motor friction are learnt (each is tens of N here)
        r1, r2 = n * torque, n * math.tanh(rate / _FRICTION_RATE)
        share, friction = self.torque_error
        unexplained = residual + r1 * share + r2 * friction
        self._residual = unexplained
        learning = self._started_s is not None and now_s - self._started_s < (
            limits.settle_s + limits.residual_learn_s
        )
        if (learning or abs(unexplained) < 0.5 * limits.max_residual_n) and interval_s > 0.0:
            forget = math.exp(-interval_s / limits.residual_memory_s)
            s11, s12, s22, m1, m2 = self._fit
            s11 = forget * s11 + r1 * r1
            s12 = forget * s12 + r1 * r2
            s22 = forget * s22 + r2 * r2
            m1 = forget * m1 - r1 * residual
            m2 = forget * m2 - r2 * residual
            self._fit = (s11, s12, s22, m1, m2)
            p11, p22 = s11 + self._prior[0], s22 + self._prior[1]
            det = p11 * p22 - s12 * s12
            bound_share, bound_friction = self._error_bounds
            share = (p22 * m1 - s12 * m2) / det
            friction = (p11 * m2 - s12 * m1) / det
            self.torque_error = (
                max(-bound_share, min(bound_share, share)),
                max(-bound_friction, min(bound_friction, friction)),
            )
        if learning:  # a torque constant off or friction is learnt before it is judged
            self._residual_since_s = None
            return ""
        # what the declared uncertainty of Jm and Bm may explain
        allowed = limits.max_residual_n + limits.residual_motor_share * n * (
            p.motor_inertia * abs(accel) + p.motor_damping * abs(rate)
        )
        if abs(unexplained) <= allowed:
            self._residual_since_s = None
            return ""
        if self._residual_since_s is None:
            self._residual_since_s = now_s
        if now_s - self._residual_since_s >= limits.residual_time_s:
            return (
                f"the encoders disagree by {unexplained:+.1f} N: the motor side says "
                f"{motor_side:+.1f} N on the spring, the spring encoder {spring_side:+.1f} N "
                "(a stuck or sign-flipped encoder, or a torque that is not the one recorded)"
            )
        return ""

    def _backlog_cause(self) -> str:
        if self._backlog_s > self.limits.max_backlog_s:
            return (
                f"samples arrive {self._backlog_s:.3f} s faster than they were taken "
                "(a stall released as a burst)"
            )
        return ""
