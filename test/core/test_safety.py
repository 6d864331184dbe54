"""The safety layer: its limits, its motion filter and its protective stops.

The monitor is fed signals that satisfy the model's equations of motion
exactly (eqs. 12-13 of MODEL.md, integrated by the exact ZOH of the
independent matrices in core_support), so any stop on them is a false alarm;
the same signals with one sensor corrupted must stop.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import pytest
from scipy.linalg import expm

from rfsea_core import ActuatorParams, ParameterError
from rfsea_core.safety import MotionFilter, SafetyLimits, SafetyMonitor, SafetyVerdict
from test.core.core_support import TABLE_1, first_order_form

P = ActuatorParams()
NM = TABLE_1["transmission_ratio"]
KS = TABLE_1["spring_stiffness"]
DT = 1e-3
TORQUE_LIMIT = 0.068


class ModelRun:
    """Samples of the model driven by a torque and an external force (held over each interval)."""

    def __init__(
        self,
        torque: Callable[[float], float],
        force: Callable[[float], float],
        duration_s: float,
        dt: float = DT,
    ) -> None:
        a, b = first_order_form(P)
        aug = np.zeros((6, 6))
        aug[:4, :4], aug[:4, 4:] = a, b
        phi = expm(aug * dt)
        n = int(round(duration_s / dt)) + 1
        self.t = np.arange(n) * dt
        self.states = np.empty((n, 4))
        self.applied = np.zeros(n)  # the torque applied from the previous sample to this one
        x = np.zeros(4)
        for k in range(n):
            self.states[k] = x
            if k + 1 < n:
                middle = 0.5 * (self.t[k] + self.t[k + 1])
                u = np.array([torque(middle), force(middle)])
                self.applied[k + 1] = u[0]
                x = (phi @ np.concatenate([x, u]))[:4]

    @property
    def angle(self) -> np.ndarray:
        return self.states[:, 0]

    @property
    def deformation(self) -> np.ndarray:
        return self.states[:, 1]

    @property
    def load(self) -> np.ndarray:
        return self.states[:, 1] + self.states[:, 0] / NM


def monitor(
    limits: SafetyLimits = SafetyLimits(), travel: float = 0.1, torque_limit: float = TORQUE_LIMIT
) -> SafetyMonitor:
    m = SafetyMonitor(P, limits, travel, torque_limit)
    m.arm(0.0)
    return m


def feed(
    m: SafetyMonitor,
    run: ModelRun,
    deformation: np.ndarray | None = None,
    angle: np.ndarray | None = None,
    load_offset: float = 0.0,
    until_stop: bool = True,
) -> float:
    """Feed the samples (all, or up to a stop); when the first stop came (NaN: none)."""
    stop = math.nan
    deformation = run.deformation if deformation is None else deformation
    angle = run.angle if angle is None else angle
    for k, t in enumerate(run.t):
        verdict = m.on_sample(
            int(round(t * 1e9)),
            float(t),
            float(angle[k]),
            float(deformation[k]),
            float(run.applied[k]),
            float(deformation[k] + angle[k] / NM + load_offset),
        )
        m.on_tick(float(t))
        if verdict.stopped and math.isnan(stop):
            stop = float(t)
            if until_stop:
                break
    return stop


def smooth_step(duration_s: float) -> Callable[[float], float]:
    return lambda t: 0.5 * (1.0 - math.cos(math.pi * min(t / duration_s, 1.0)))


def static(m: SafetyMonitor, k: int, spring_force: float, load: float = 0.0) -> SafetyVerdict:
    """Sample k of an axis held still with ``spring_force``: the torque balancing it (eq. 13)."""
    deformation = spring_force / KS
    return m.on_sample(
        k * 1_000_000, k * DT, 0.0, deformation, -spring_force / NM, load + deformation
    )


# -- the limits ------------------------------------------------------------------------------
FLOAT_LIMITS = [
    name
    for name, value in SafetyLimits().as_dict().items()
    if name not in ("max_stamp_faults", "rejected_window")
]


@pytest.mark.parametrize("name", FLOAT_LIMITS)
@pytest.mark.parametrize("value", [-1.0, 0.0, math.nan, math.inf, True, "1"])
def test_bad_float_limits_are_refused_by_name(name: str, value: object) -> None:
    with pytest.raises(ParameterError, match=rf"safety\.{name}"):
        SafetyLimits(**{name: value})  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ["max_stamp_faults", "rejected_window"])
@pytest.mark.parametrize("value", [0, -3, True, 2.0, math.nan, "3"])
def test_bad_integer_limits_are_refused_by_name(name: str, value: object) -> None:
    with pytest.raises(ParameterError, match=rf"safety\.{name}"):
        SafetyLimits(**{name: value})  # type: ignore[arg-type]


def test_the_saturation_time_must_be_shorter_than_its_window() -> None:
    for saturation, window in ((1.0, 1.0), (1.5, 1.0)):
        with pytest.raises(ParameterError, match=r"safety\.max_saturation_s"):
            SafetyLimits(max_saturation_s=saturation, saturation_window_s=window)
    SafetyLimits(max_saturation_s=0.99, saturation_window_s=1.0)


def test_a_rejected_share_of_one_or_more_is_refused() -> None:
    with pytest.raises(ParameterError, match=r"safety\.max_rejected_share"):
        SafetyLimits(max_rejected_share=1.0)


def test_the_defaults_are_valid_and_listed() -> None:
    limits = SafetyLimits().as_dict()
    assert limits["max_force_n"] < 140.0  # ISO/TS 15066 hand contact force
    assert limits["max_stamp_faults"] == 3


# -- the motion filter -----------------------------------------------------------------------
def run_filter(
    y: Callable[[np.ndarray], np.ndarray], times: np.ndarray, cutoff_hz: float = 20.0
) -> np.ndarray:
    """States [n, 3] (position, velocity, acceleration) after each sample, the driver's way."""
    f = MotionFilter(cutoff_hz, 1)
    values = y(times)
    out = np.empty((times.size, 3))
    for k, value in enumerate(values):
        held = value if k == 0 else 0.5 * (values[k - 1] + value)
        f.step(np.array([held]), 0.0 if k == 0 else float(times[k] - times[k - 1]))
        out[k] = f.states[:, 0]
    return out


def hold_bias(fc: float, dt: float) -> float:
    """Acceleration per unit input slope added by holding each interval at its mean, 1/s.

    The held staircase minus the signal is a zero-mean sawtooth whose running
    integral has mean -slope dt^2 / 12; the acceleration's impulse response
    starts at w^3, so at the samples the acceleration is off by -w^3 dt^2 / 12
    times the slope (0.165 /s at 20 Hz and 1 kHz: 1.8 % of Bm in the encoder check).
    """
    return (2 * math.pi * fc) ** 3 * dt**2 / 12.0


def test_a_ramp_gives_its_slope_and_no_acceleration() -> None:
    c, fc = 0.37, 20.0
    times = np.arange(1501) * DT
    out = run_filter(lambda t: 0.2 + c * t, times, fc)
    settled = times > 0.7
    assert np.allclose(out[settled, 1], c, rtol=1e-5)
    assert np.allclose(out[settled, 2], -hold_bias(fc, DT) * c, rtol=0.02)
    assert np.abs(out[settled, 2]).max() < 0.2 * c  # per second: no acceleration to speak of
    # (s + w)^-3 w^3 delays a ramp by 3 / w
    w = 2 * math.pi * fc
    assert np.allclose(out[settled, 0], 0.2 + c * (times[settled] - 3.0 / w), atol=1e-7)


@pytest.mark.parametrize("dt", [DT, 1e-4])
def test_a_parabola_gives_its_acceleration(dt: float) -> None:
    a, fc = -2.5, 20.0
    w = 2 * math.pi * fc
    times = np.arange(int(round(0.8 / dt)) + 1) * dt
    out = run_filter(lambda t: 0.5 * a * t**2, times, fc)
    settled = times > 0.5
    t = times[settled]
    assert np.allclose(out[settled, 2], a - hold_bias(fc, dt) * a * t, atol=5e-3 * abs(a))
    assert np.allclose(out[settled, 1], a * (t - 3.0 / w), atol=1e-6)
    if dt < DT:  # the bias goes as dt^2: at 10 kHz the acceleration is a within 0.2 %
        assert np.allclose(out[settled, 2], a, rtol=2e-3)


@pytest.mark.parametrize("f_hz", [1.0, 2.0])
def test_a_slow_sinusoid_gives_its_velocity_and_acceleration(f_hz: float) -> None:
    amplitude, fc = 0.01, 20.0
    w = 2 * math.pi * f_hz
    times = np.arange(3001) * DT
    out = run_filter(lambda t: amplitude * np.sin(w * t), times, fc)
    settled = times > 1.0
    velocity, acceleration = np.abs(out[settled, 1]).max(), np.abs(out[settled, 2]).max()
    assert velocity == pytest.approx(amplitude * w, rel=0.03)
    assert acceleration == pytest.approx(amplitude * w**2, rel=0.03)
    # and as the filter's closed form: gain and lag of (1 + j f/fc)^-3, plus the hold's bias
    gain = (1.0 + (f_hz / fc) ** 2) ** -1.5
    lag = 3.0 * math.atan(f_hz / fc)
    t = times[settled]
    v = gain * amplitude * w * np.cos(w * t - lag)
    assert np.allclose(out[settled, 1], v, atol=2e-3 * amplitude * w)
    acc = -gain * amplitude * w**2 * np.sin(w * t - lag) - hold_bias(fc, DT) * v
    assert np.allclose(out[settled, 2], acc, atol=5e-3 * amplitude * w**2)


def test_irregular_intervals_step_exactly(rng: np.random.Generator) -> None:
    # a held input stepped in random pieces (on the 10 us grid) ends where one step ends
    regular, irregular = MotionFilter(20.0, 2), MotionFilter(20.0, 2)
    held = rng.normal(0.0, 1.0, (30, 2))
    regular.step(held[0], 0.0)
    irregular.step(held[0], 0.0)
    for value in held[1:]:
        regular.step(value, 2e-3)
        cuts = np.sort(rng.choice(np.arange(1, 200), size=rng.integers(1, 5), replace=False))
        pieces = np.diff(np.concatenate([[0], cuts, [200]])) * 1e-5
        for piece in pieces:
            irregular.step(value, float(piece))
        assert np.allclose(irregular.states, regular.states, rtol=1e-9, atol=1e-9)


def test_irregular_sampling_of_a_ramp_settles_on_its_slope(rng: np.random.Generator) -> None:
    c = 0.8
    times = np.cumsum(np.concatenate([[0.0], rng.choice([50, 80, 130, 210, 300], 600) * 1e-5]))
    out = run_filter(lambda t: c * t, times)
    settled = times > 0.7
    assert np.allclose(out[settled, 1], c, rtol=5e-3)
    # each sample's acceleration carries the hold's bias of its own interval (<= 3 ms)
    assert np.abs(out[settled, 2]).max() <= 1.5 * hold_bias(20.0, 3e-3) * c


def test_the_filter_starts_at_rest_on_its_first_value() -> None:
    f = MotionFilter(20.0, 2)
    f.step(np.array([1.5, -2.0]), 1e-3)
    assert f.started
    assert np.array_equal(f.states, [[1.5, -2.0], [0.0, 0.0], [0.0, 0.0]])
    f.step(np.array([1.5, -2.0]), 1e-3)  # a constant stays put
    assert np.allclose(f.states, [[1.5, -2.0], [0.0, 0.0], [0.0, 0.0]], atol=1e-12)


# -- the encoder cross-check on the model's own signals ----------------------------------
def driven(duration_s: float = 2.0) -> ModelRun:
    """Motor driven and load pushed: spring force up to ~60 N, both encoders moving."""
    return ModelRun(
        lambda t: 0.01 * math.sin(2 * math.pi * 1.3 * t),
        lambda t: 55.0 * math.sin(2 * math.pi * 1.0 * t),
        duration_s,
    )


@pytest.fixture(scope="module")
def model_run() -> ModelRun:
    return driven(3.5)


def test_signals_of_the_model_never_stop(model_run: ModelRun) -> None:
    assert 30.0 < np.abs(KS * model_run.deformation).max() < 90.0
    m = monitor()
    residuals = []
    for k, t in enumerate(model_run.t):
        verdict = m.on_sample(
            int(round(t * 1e9)),
            float(t),
            float(model_run.angle[k]),
            float(model_run.deformation[k]),
            float(model_run.applied[k]),
            float(model_run.load[k]),
        )
        assert verdict == SafetyVerdict(True, False, "")
        residuals.append(m.encoder_residual)
    assert np.abs(residuals).max() < 0.2 * SafetyLimits().max_residual_n
    assert m.stops == 0


def first_large_force(run: ModelRun, force_n: float = 20.0) -> int:
    """The first sample above ``force_n`` of spring force once the encoder check judges.

    After a (re)start it settles and learns the torque error first.
    """
    limits = SafetyLimits()
    settled = run.t >= limits.settle_s + limits.residual_learn_s
    return int(np.flatnonzero((np.abs(KS * run.deformation) > force_n) & settled)[0])


def test_a_sign_flipped_spring_encoder_stops_within_a_tenth_of_a_second(
    model_run: ModelRun,
) -> None:
    k0 = first_large_force(model_run)
    seen = model_run.deformation.copy()
    seen[k0:] = -seen[k0:]
    m = monitor()
    stop = feed(m, model_run, deformation=seen)
    assert model_run.t[k0] <= stop <= model_run.t[k0] + 0.1
    assert "encoders" in m.cause


def test_a_stuck_spring_encoder_stops_soon_after_the_uncertainty_cannot_explain_it(
    model_run: ModelRun,
) -> None:
    """A stuck reading is invisible until it is further off than the model's uncertainty allows.

    The monitor declares Jm and Bm known to ``residual_motor_share`` and learns a torque
    constant off by up to ``residual_torque_share``: the clock starts when the reading is
    off by more than 1.5 times what those could explain (computed here from the true
    signals; 1.5 for the filter's lag) and it must stop within 0.1 s of that.
    """
    limits = SafetyLimits()
    k0 = first_large_force(model_run)
    seen = model_run.deformation.copy()
    seen[k0:] = seen[k0]
    rate = np.gradient(model_run.angle, DT)
    accel = np.gradient(rate, DT)
    explained = (
        limits.max_residual_n
        + limits.residual_motor_share
        * NM
        * (TABLE_1["motor_inertia"] * np.abs(accel) + TABLE_1["motor_damping"] * np.abs(rate))
        + limits.residual_torque_share * NM * np.abs(model_run.applied)
    )
    off = np.abs(KS * (model_run.deformation - seen)) > 1.5 * explained
    off[:k0] = False
    wrong = model_run.t[np.flatnonzero(off)[0]]
    m = monitor()
    stop = feed(m, model_run, deformation=seen)
    assert "encoders" in m.cause
    assert stop <= wrong + 0.1, f"held {KS * seen[k0]:.1f} N from {model_run.t[k0]:.3f} s"
    assert stop >= model_run.t[k0]


def test_a_stuck_motor_encoder_stops_within_a_tenth_of_a_second(model_run: ModelRun) -> None:
    speed = np.abs(np.gradient(model_run.angle, DT))
    judged = SafetyLimits().settle_s + SafetyLimits().residual_learn_s
    k0 = int(np.flatnonzero((model_run.t > judged) & (speed > 0.5 * speed.max()))[0])
    seen = model_run.angle.copy()
    seen[k0:] = seen[k0]
    m = monitor()
    stop = feed(m, model_run, angle=seen)
    assert model_run.t[k0] <= stop <= model_run.t[k0] + 0.1
    assert "encoders" in m.cause


# -- stamps, stalls and bursts ---------------------------------------------------------------
def test_three_repeated_stamps_stop_and_are_not_accepted() -> None:
    m = monitor()
    for k in range(10):
        assert static(m, k, 0.0).accepted
    last = 9 * 1_000_000
    for repeat in range(1, 4):
        verdict = m.on_sample(last, (9 + repeat) * DT, 0.0, 0.0, 0.0, 0.0)
        assert not verdict.accepted
        assert verdict.stopped == (repeat == 3)
    assert "stamps" in m.cause


def test_two_repeated_stamps_then_a_good_one_do_not_stop() -> None:
    m = monitor()
    for k in range(5):
        static(m, k, 0.0)
    for _ in range(2):
        assert not m.on_sample(4_000_000, 0.005, 0.0, 0.0, 0.0, 0.0).accepted
    for k in range(5, 8):
        assert static(m, k, 0.0).accepted
    for _ in range(2):  # the count started again
        m.on_sample(7_000_000, 0.009, 0.0, 0.0, 0.0, 0.0)
    assert not m.stopped


def test_backwards_stamps_count_as_stamp_faults() -> None:
    m = monitor()
    for k in range(5):
        static(m, k, 0.0)
    for j in range(3):
        m.on_sample(3_000_000 - j * 1_000_000, 0.005 + j * DT, 0.0, 0.0, 0.0, 0.0)
    assert m.stopped and "stamps" in m.cause


def test_no_accepted_sample_for_the_gap_stops_on_the_tick() -> None:
    gap = SafetyLimits().max_sample_gap_s
    m = monitor()
    for k in range(100):
        static(m, k, 0.0)
    last = 99 * DT
    assert not m.on_tick(last + 0.9 * gap).stopped
    assert m.on_tick(last + 1.1 * gap).stopped
    assert "no accepted sample" in m.cause


def test_samples_with_frozen_stamps_do_not_keep_the_stall_check_quiet() -> None:
    limits = SafetyLimits(max_stamp_faults=1000)  # only the stall check can see it
    m = monitor(limits)
    for k in range(50):
        static(m, k, 0.0)
    for k in range(50, 200):  # messages keep coming, their stamp does not move
        m.on_sample(49 * 1_000_000, k * DT, 0.0, 0.0, 0.0, 0.0)
        m.on_tick(k * DT)
        if m.stopped:
            break
    assert m.stopped and "no accepted sample" in m.cause
    assert 49 * DT + limits.max_sample_gap_s < k * DT <= 49 * DT + limits.max_sample_gap_s + 2 * DT


def test_an_armed_monitor_is_not_sensing_until_its_first_sample() -> None:
    """Before the first sample after arming there is nothing to stall; the driver holds zero."""
    m = SafetyMonitor(P, SafetyLimits(), 0.1, TORQUE_LIMIT)
    m.arm(5.0)
    assert not m.sensing
    assert not m.on_tick(60.0).stopped
    m.on_sample(1, 60.0, 0.0, 0.0, 0.0, 0.0)
    assert m.sensing
    assert not m.on_tick(60.05).stopped
    assert m.on_tick(60.2).stopped


def test_a_disarmed_monitor_does_not_check_for_stalls() -> None:
    m = monitor()
    static(m, 0, 0.0)
    m.disarm()
    assert not m.on_tick(10.0).stopped


def test_a_burst_of_old_samples_stops() -> None:
    backlog = SafetyLimits().max_backlog_s
    m = monitor()
    for k in range(100):
        static(m, k, 0.0)
    arrival = 99 * DT
    stopped_at = None
    for j in range(1, 300):  # taken every ms, all delivered at once
        verdict = m.on_sample((99 + j) * 1_000_000, arrival, 0.0, 0.0, 0.0, 0.0)
        assert verdict.accepted
        if verdict.stopped:
            stopped_at = j
            break
    assert stopped_at is not None and "burst" in m.cause
    # the backlog is j ms after j samples: it passes max_backlog_s at the 101st
    assert stopped_at == pytest.approx(backlog / DT, abs=2)


def test_late_but_evenly_spaced_samples_are_no_burst() -> None:
    m = monitor()
    for k in range(500):  # a constant 50 ms transport delay builds no backlog
        m.on_sample(k * 1_000_000, k * DT + 0.05, 0.0, 0.0, 0.0, 0.0)
    assert not m.stopped


# -- force, travel, saturation, speed --------------------------------------------------------
@pytest.mark.parametrize("force", [90.0, -90.0])
def test_a_spring_force_below_the_limit_does_not_stop(force: float) -> None:
    m = monitor()
    for k in range(200):
        assert not static(m, k, force).stopped


@pytest.mark.parametrize("force", [110.0, -110.0])
def test_a_spring_force_above_the_limit_stops_at_once(force: float) -> None:
    m = monitor()
    verdict = static(m, 0, force)
    assert verdict.stopped and "spring force" in verdict.cause


def test_an_estimated_external_force_above_the_limit_stops() -> None:
    m = monitor()
    for k in range(10):
        assert not m.on_sample(k * 1_000_000, k * DT, 0.0, 0.0, 0.0, 0.0, 99.0).stopped
    verdict = m.on_sample(10 * 1_000_000, 10 * DT, 0.0, 0.0, 0.0, 0.0, -101.0)
    assert verdict.stopped and "external force" in verdict.cause


@pytest.fixture(scope="module")
def pushed() -> ModelRun:
    """The load pushed by 30 N (faded in over 0.2 s), the motor free: it drifts at ~8 mm/s."""
    step = smooth_step(0.2)
    return ModelRun(lambda t: 0.0, lambda t: 30.0 * step(t), 1.5)


def test_near_the_travel_limit_moving_out_stops(pushed: ModelRun) -> None:
    edge = 0.1 - SafetyLimits().soft_limit_margin_m
    offset = 0.085
    m = monitor()
    stop = feed(m, pushed, load_offset=offset)
    assert "travel limit" in m.cause
    crossing = pushed.t[np.flatnonzero(pushed.load + offset > edge)[0]]
    assert crossing <= stop <= crossing + 2 * DT


def test_near_the_travel_limit_moving_in_does_not_stop(pushed: ModelRun) -> None:
    # the same push seen from the other end: starts inside the margin, moves away from it
    m = monitor()
    stop = feed(m, pushed, load_offset=-0.095)
    assert math.isnan(stop), m.cause
    assert (pushed.load - 0.095)[-1] > -0.09  # it left the margin


def held_torque(level: float, on: Callable[[float], bool]) -> ModelRun:
    """The torque at ``level`` while ``on(t)``, zero otherwise; a hand holding the load."""
    return ModelRun(lambda t: level if on(t) else 0.0, lambda t: 0.0, 1.6)


def test_a_torque_at_its_limit_too_long_stops() -> None:
    limits, level = SafetyLimits(), 0.01
    run = held_torque(level, lambda t: t >= 0.1)
    m = monitor(torque_limit=level)
    stop = feed(m, run)
    assert "limit cycle" in m.cause
    assert 0.1 + limits.max_saturation_s <= stop <= 0.1 + limits.max_saturation_s + 3 * DT


def test_a_torque_just_below_its_limit_does_not_stop() -> None:
    run = held_torque(0.01, lambda t: t >= 0.1)
    m = monitor(torque_limit=0.0101)
    assert math.isnan(feed(m, run)), m.cause


def test_short_saturations_far_apart_do_not_stop_close_together_they_do() -> None:
    level = 0.01
    apart = held_torque(level, lambda t: (t % 1.1) < 0.2)  # 0.2 s in any 1 s window
    m = monitor(torque_limit=level)
    assert math.isnan(feed(m, apart)), m.cause
    close = held_torque(level, lambda t: (t % 0.4) < 0.2)  # 0.6 s in a 1 s window
    m = monitor(torque_limit=level)
    stop = feed(m, close)
    assert "limit cycle" in m.cause
    assert stop < 1.0


def test_a_fast_load_stops() -> None:
    run = ModelRun(lambda t: 0.0, lambda t: 30.0 * smooth_step(0.2)(t), 1.0)
    speed = np.gradient(run.load, DT)
    limit = 0.5 * speed.max()
    m = monitor(SafetyLimits(max_speed_mps=limit))
    stop = feed(m, run)
    assert "load speed" in m.cause
    crossing = run.t[np.flatnonzero(speed > limit)[0]]
    # the filter lags by ~3 / w (24 ms at 20 Hz)
    assert crossing <= stop <= crossing + 0.05


# -- the estimator's verdicts ----------------------------------------------------------------
def test_the_estimator_refusing_more_than_its_share_stops() -> None:
    limits = SafetyLimits(rejected_window=10, max_rejected_share=0.3)
    m = monitor(limits)
    for rejected in [True] * 3 + [False] * 7:  # 3 of 10: not more than 30 %
        assert not m.on_estimator_verdict(rejected).stopped
    for _ in range(10):  # the refusals roll out of the window
        assert not m.on_estimator_verdict(False).stopped
    verdicts = [m.on_estimator_verdict(r) for r in [True] * 3 + [False] * 6 + [True]]
    assert [v.stopped for v in verdicts] == [False] * 9 + [True]  # 4 of 10
    assert "estimator refused 4 of the last 10" in m.cause


# -- the latch and the reset -----------------------------------------------------------------
def test_a_stop_stays_latched_through_good_samples() -> None:
    m = monitor()
    static(m, 0, 120.0)
    cause = m.cause
    for k in range(1, 300):
        verdict = static(m, k, 0.0)
        assert verdict == SafetyVerdict(True, True, cause)
        assert m.on_tick(k * DT).stopped
    m.trip("something else")
    assert m.cause == cause and m.stops == 1


def test_reset_is_refused_while_unsafe_and_accepted_when_safe() -> None:
    m = monitor()
    assert m.reset(0.0) == (True, "no protective stop latched")
    static(m, 0, 120.0)
    assert m.stopped
    for k in range(1, 50):
        static(m, k, 60.0)  # above half the limit
    done, why = m.reset(49 * DT)
    assert not done and "spring force" in why and m.stopped
    for k in range(50, 100):
        static(m, k, 40.0)
    done, why = m.reset(99 * DT + 0.2)  # stale
    assert not done and "no recent accepted sample" in why and m.stopped
    done, why = m.reset(99 * DT)  # safe, but the sensors not yet plausible for long enough
    assert not done and "plausible" in why and m.stopped
    for k in range(100, 700):  # reset_clean_s of plausible samples
        static(m, k, 40.0)
    done, why = m.reset(699 * DT)
    assert done and "spring force" in why and not m.stopped and m.cause == ""
    # it runs again: good samples pass, a new fault stops it again
    for k in range(700, 1000):
        assert not static(m, k, 40.0).stopped
        assert not m.on_tick(k * DT).stopped
    assert static(m, 1000, -130.0).stopped and m.stops == 2


def test_reset_is_refused_at_the_travel_limit() -> None:
    m = monitor()
    static(m, 0, 120.0, load=0.095)
    for k in range(1, 20):
        static(m, k, 0.0, load=0.095)
    done, why = m.reset(19 * DT)
    assert not done and "travel limit" in why
    for k in range(20, 600):
        static(m, k, 0.0, load=0.05)
    assert m.reset(599 * DT)[0]


def test_reset_is_refused_while_the_load_moves(pushed: ModelRun) -> None:
    m = monitor(SafetyLimits(max_speed_mps=0.01))  # the push drifts at ~8 mm/s
    m.trip("external")
    feed(m, pushed, until_stop=False)
    done, why = m.reset(float(pushed.t[-1]))
    assert not done and "moves" in why


def test_a_reset_is_refused_while_the_stamps_stay_frozen() -> None:
    m = monitor()
    for k in range(200):
        static(m, k, 0.0)
    for j in range(3):  # frozen: stopped
        m.on_sample(199 * 1_000_000, (200 + j) * DT, 0.0, 0.0, 0.0, 0.0)
    assert m.stopped and "stamps" in m.cause
    for j in range(3, 300):  # still frozen, arriving on time
        m.on_sample(199 * 1_000_000, (200 + j) * DT, 0.0, 0.0, 0.0, 0.0)
        done, why = m.reset((200 + j) * DT)
        assert not done and m.stopped
    assert "plausible" in why or "no recent accepted sample" in why


def test_a_reset_is_refused_while_the_encoders_still_disagree(model_run: ModelRun) -> None:
    """A sign-flipped motor encoder, still flipped: every reset is refused; fixed, one passes."""
    k0 = first_large_force(model_run)
    flipped = model_run.angle.copy()
    flipped[k0:] = 2 * flipped[k0] - flipped[k0:]
    m = monitor(SafetyLimits(max_force_n=1e4, max_speed_mps=1e3, soft_limit_margin_m=1e-3))
    refused = 0
    for k in range(len(model_run.t)):
        angle = flipped[k]
        m.on_sample(
            int(round(model_run.t[k] * 1e9)),
            float(model_run.t[k]),
            float(angle),
            float(model_run.deformation[k]),
            float(model_run.applied[k]),
            0.0,
        )
        if m.stopped and k % 50 == 0:
            done, _ = m.reset(float(model_run.t[k]))
            refused += not done
            assert not done, f"reset granted at {model_run.t[k]:.3f} s, the encoder still flipped"
    assert m.stopped and refused > 3


def test_the_encoder_check_settles_before_judging_a_load_already_moving(
    model_run: ModelRun,
) -> None:
    """Armed while the load moves (the driver activated mid-motion): no false stop."""
    for start in (0.3, 0.6, 0.9):
        m = monitor(SafetyLimits(max_force_n=1e4, max_speed_mps=1e3))
        k0 = int(np.flatnonzero(model_run.t >= start)[0])
        for k in range(k0, len(model_run.t)):
            m.on_sample(
                int(round(model_run.t[k] * 1e9)),
                float(model_run.t[k]),
                float(model_run.angle[k]),
                float(model_run.deformation[k]),
                float(model_run.applied[k]),
                0.0,
            )
        assert not m.stopped, f"armed at {start} s: {m.cause}"
