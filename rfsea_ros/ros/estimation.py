"""Live estimation of one axis: observer, outputs, statistics, diagnostics.

One :class:`AxisEstimation` runs wherever the samples are:

- in ``actuator_driver``'s sampling loop (``-p observer:=kalman``), where
  every hardware sample and the torque applied over it are known and nothing
  is lost between the encoders and the observer (as ros2_control runs its
  broadcasters in the control loop);
- in ``force_estimator``, from ``/stage/<a>/joint_states`` (recorded bags,
  drivers of other makes).

Either way it publishes ``/stage/<a>/external_force`` (estimate minus the
tare bias), ``/stage/<a>/spring_force`` and ``/stage/<a>/external_force_std``
for every accepted sample, stamped with the sample's stamp, and reports how
far the estimate can be trusted (:meth:`AxisEstimation.status`).  With
``smoother_lag_s`` > 0 (Kalman observers) it also publishes
``/stage/<a>/external_force_smoothed``: the fixed-lag smoother's estimate
(:class:`rfsea_core.fixed_lag.FixedLagSmoother`, over the same forward
filter) of the sample ``smoother_lag_s`` back, stamped with that sample's
stamp, minus the tare bias.  Rejected
samples (non-finite, absurd, stamps out of order, innovation outliers) get
no output at all: nothing non-finite and no stamp out of order ever leaves.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Mapping

from rfsea_core.errors import ParameterError, SampleRejected
from rfsea_core.factory import make_observer
from rfsea_core.fixed_lag import FixedLagSmoother, SmoothedEstimate, lag_samples
from rfsea_core.kalman import DEFAULT_FORCE_BANDWIDTH_HZ
from rfsea_core.observers import RecentSamples
from rfsea_core.params import ActuatorParams
from rfsea_core.tare import DEFAULT_MAX_BIAS_N, TareWindow

from ..contract import external_force_topic, smoothed_force_topic, spring_force_topic
from ..messages import JointSample
from .diagnostics import ERROR, OK, WARN
from .parameters import Setting, number
from .transport import WrenchPublisher, sensor_qos

#: Observers that stream (the smoother needs a whole record: rfsea replay).
STREAMING_OBSERVERS = ("kalman", "kalman_thesis", "lfo", "lfo_thesis")

#: Why the smoother is not among them, for the error of a node given it.
OFFLINE_ONLY = "the smoother is offline only: rfsea replay --observer smoother"

#: How much of the stream a new observer is warmed on when settings change, s.
WARM_START_S = 0.5

#: The observers the fixed-lag smoother can run over (it needs the Kalman covariances).
SMOOTHABLE_OBSERVERS = ("kalman", "kalman_thesis")

#: Longest lag of the live fixed-lag smoother, s (its cost per sample grows with the lag).
MAX_SMOOTHER_LAG_S = 1.0

#: The estimation parameters every estimating node declares (besides ``observer``).
ESTIMATOR_SETTINGS = (
    Setting(
        "sample_interval_s",
        1e-3,
        "nominal sample interval, s (other intervals are handled exactly, per sample)",
    ),
    Setting("force_bandwidth_hz", DEFAULT_FORCE_BANDWIDTH_HZ, "kalman: force bandwidth, Hz"),
    Setting("cutoff_hz", 50.0, "lfo: Q-filter cut-off, Hz"),
    Setting(
        "smoother_lag_s",
        0.0,
        "kalman: lag of the fixed-lag smoother published on /stage/<a>/external_force_smoothed "
        f"(stamped with the sample it estimates), s, 0 = off, at most {MAX_SMOOTHER_LAG_S:g}",
    ),
    Setting("tare_window_s", 0.5, "tare: averaging window, s"),
    Setting("tare_max_std", 0.5, "tare: largest std of the estimate over the window at rest, N"),
    Setting("std_warn_n", 2.0, "diagnostics WARN when the estimate's std exceeds this, N"),
    Setting("std_error_n", 10.0, "diagnostics ERROR when the estimate's std exceeds this, N"),
)

#: The tare's limit, declared by the node that offers ``/stage/tare`` (the force estimator).
TARE_SETTINGS = (
    Setting(
        "tare_max_bias_n",
        DEFAULT_MAX_BIAS_N,
        "tare: /stage/tare refuses a bias beyond this (a load on the stage?), "
        "/stage/force_tare tares anyway, N",
    ),
)


def force_std_topic(axis: str) -> str:
    """``/stage/<axis>/external_force_std``: the standard deviation of the axis's estimate, N."""
    return f"/stage/{axis}/external_force_std"


def force_bias_topic(axis: str) -> str:
    """``/stage/<axis>/force_bias``: the tare bias subtracted from the axis's estimate, N."""
    return f"/stage/{axis}/force_bias"


@dataclass(frozen=True)
class EstimatorSettings:
    """What an axis estimation is built from, validated (see :func:`estimator_settings`)."""

    observer: str
    sample_interval_s: float
    observer_options: Mapping[str, Any]
    params: ActuatorParams
    tare_samples: int
    tare_max_std: float
    std_warn_n: float
    std_error_n: float
    smoother_lag_s: float = 0.0
    tare_max_bias_n: float = DEFAULT_MAX_BIAS_N

    def build_observer(self) -> Any:
        """A fresh observer: cheap (its interval grid fills lazily, as intervals occur)."""
        return make_observer(
            self.observer, self.params, self.sample_interval_s, **self.observer_options
        )

    def build_smoother(self, observer: Any) -> FixedLagSmoother | None:
        """The fixed-lag smoother over ``observer`` (a fresh Kalman observer), None when off."""
        if self.smoother_lag_s == 0.0:
            return None
        return FixedLagSmoother(observer, lag_samples(self.smoother_lag_s, self.sample_interval_s))

    def same_observer(self, other: "EstimatorSettings | None") -> bool:
        """Whether ``other`` builds the same observer (kind, interval, options and parameters)."""
        return other is not None and (
            self.observer,
            self.sample_interval_s,
            dict(self.observer_options),
            self.params,
            self.smoother_lag_s,
        ) == (
            other.observer,
            other.sample_interval_s,
            dict(other.observer_options),
            other.params,
            other.smoother_lag_s,
        )


def estimator_setting_table(*, read_only: bool) -> tuple[Setting, ...]:
    """:data:`ESTIMATOR_SETTINGS`, read-only or changeable at run time."""
    return tuple(setting._replace(read_only=read_only) for setting in ESTIMATOR_SETTINGS)


def estimator_settings(values: Mapping[str, Any], params: ActuatorParams) -> EstimatorSettings:
    """Validated settings from parameter values; ParameterError naming the parameter otherwise.

    Every option is checked, whichever observer is selected now, and the
    observer is built once, which checks what only its builder knows.
    """
    observer = values["observer"]
    if observer not in STREAMING_OBSERVERS:
        raise ParameterError(
            f"parameter 'observer' must be one of {', '.join(STREAMING_OBSERVERS)} "
            f"({OFFLINE_ONLY}), got {observer!r}"
        )
    dt = number(values["sample_interval_s"], "sample_interval_s", minimum=1e-5)
    nyquist = 0.5 / dt
    bandwidth = number(values["force_bandwidth_hz"], "force_bandwidth_hz", positive=True)
    cutoff = number(values["cutoff_hz"], "cutoff_hz", positive=True)
    for name, value in (("force_bandwidth_hz", bandwidth), ("cutoff_hz", cutoff)):
        if value >= nyquist:
            raise ParameterError(
                f"parameter '{name}' ({value:g} Hz) must be below the Nyquist frequency "
                f"{nyquist:g} Hz of sample_interval_s = {dt:g} s"
            )
    options: dict[str, Any] = {}
    if observer == "kalman":
        options["force_bandwidth_hz"] = bandwidth
    elif observer.startswith("lfo"):
        options["cutoff_hz"] = cutoff
    lag = number(values.get("smoother_lag_s", 0.0), "smoother_lag_s", minimum=0.0)
    if lag > MAX_SMOOTHER_LAG_S:
        raise ParameterError(
            f"parameter 'smoother_lag_s' must be at most {MAX_SMOOTHER_LAG_S:g} s, got {lag:g}"
        )
    if lag > 0.0 and observer not in SMOOTHABLE_OBSERVERS:
        raise ParameterError(
            f"parameter 'smoother_lag_s' needs a Kalman observer "
            f"({', '.join(SMOOTHABLE_OBSERVERS)}), not {observer!r}; set it to 0 for {observer}"
        )
    window = number(values["tare_window_s"], "tare_window_s", positive=True)
    warn = number(values["std_warn_n"], "std_warn_n", positive=True)
    error = number(values["std_error_n"], "std_error_n", positive=True)
    if error <= warn:
        raise ParameterError(
            f"parameter 'std_error_n' ({error:g} N) must exceed std_warn_n ({warn:g} N)"
        )
    settings = EstimatorSettings(
        observer,
        dt,
        options,
        params,
        max(2, int(round(window / dt))),
        number(values["tare_max_std"], "tare_max_std", positive=True),
        warn,
        error,
        lag,
        number(values.get("tare_max_bias_n", DEFAULT_MAX_BIAS_N), "tare_max_bias_n", positive=True),
    )
    TareWindow(settings.tare_samples, settings.tare_max_std)  # validates the tare settings
    settings.build_smoother(settings.build_observer())
    return settings


#: Called with (axis, stamp_ns, force, spring_force, std) for every published estimate.
Listener = Callable[[str, int, float, float, float], None]


class WindowStatistics:
    """Counts of one diagnostics period (and running totals) of one axis's stream."""

    def __init__(self) -> None:
        self.received = self.accepted = 0
        self.rejected: dict[str, int] = {}
        self.start()

    def start(self) -> None:
        """Start a new diagnostics period (the running totals go on)."""
        self.window_start = time.monotonic()
        self.window_received = self.window_accepted = self.window_rejected = 0
        self.window_uncertain = 0  # samples whose std exceeded the warning level
        self.max_gap_ns = 0
        self.max_std = 0.0

    def reject(self, reason: str) -> None:
        """Count a rejected sample, by reason."""
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.window_rejected += 1


class AxisEstimation:
    """Observer, outputs and trust figures of one axis (see the module docstring).

    ``node`` owns the publishers; ``resolve`` maps the contract's topic names
    (a node's ``resolve_topic_name``, so that remaps apply).  Thread-safe:
    samples may arrive on one thread while settings, tare and diagnostics are
    handled on another.
    """

    def __init__(
        self,
        node: Any,
        axis: str,
        settings: EstimatorSettings,
        resolve: Callable[[str], str] = lambda topic: topic,
    ) -> None:
        self.axis = axis
        self.settings = settings
        self.observer = settings.build_observer()
        self.smoother = settings.build_smoother(self.observer)
        self.recent = RecentSamples(WARM_START_S, settings.sample_interval_s)
        self.tare = TareWindow(settings.tare_samples, settings.tare_max_std)
        self.bias = 0.0
        self.listeners: list[Listener] = []
        self.stats = WindowStatistics()
        self._lock = threading.Lock()
        qos = sensor_qos()
        self._force = WrenchPublisher(node, resolve(external_force_topic(axis)), qos)
        self._spring = WrenchPublisher(node, resolve(spring_force_topic(axis)), qos)
        self._std = WrenchPublisher(node, resolve(force_std_topic(axis)), qos)
        self._node, self._resolve = node, resolve
        self._smoothed: WrenchPublisher | None = None  # created when the smoother is first on
        self._last_smoothed_stamp = -1
        if self.smoother is not None:
            self._smoothed_publisher()
        self._published_std: float | None = None
        self._last_stamp: int | None = None
        self._health_at_window = self._health_counts()

    def publishers(self) -> list[Any]:
        """The axis's publishers: external force, spring force, the estimate's std, smoothed force.

        (The last only once the smoother has been on.)
        """
        smoothed = [] if self._smoothed is None else [self._smoothed.publisher]
        return [self._force.publisher, self._spring.publisher, self._std.publisher, *smoothed]

    def _smoothed_publisher(self) -> WrenchPublisher:
        if self._smoothed is None:
            self._smoothed = WrenchPublisher(
                self._node, self._resolve(smoothed_force_topic(self.axis)), sensor_qos()
            )
        return self._smoothed

    # -- the data path ------------------------------------------------------------
    def on_sample(self, sample: JointSample) -> float | None:
        """Estimate at one sample and publish; None (and no output) if the sample was rejected."""
        stats = self.stats
        with self._lock:
            stats.received += 1
            stats.window_received += 1
            smoothed: list[SmoothedEstimate] = []
            try:
                if self.smoother is None:
                    estimate = self.observer.update(
                        sample.motor_angle,
                        sample.spring_deformation,
                        sample.motor_torque,
                        stamp_ns=sample.stamp_ns,
                    )
                else:  # the smoother runs the observer (its forward filter) and lags behind
                    smoothed = self.smoother.update(
                        sample.motor_angle,
                        sample.spring_deformation,
                        sample.motor_torque,
                        stamp_ns=sample.stamp_ns,
                    )
                    estimate = self.observer.estimate
            except SampleRejected as err:
                stats.reject(err.reason)
                return None
            stamp = sample.stamp_ns
            self.recent.add(
                sample.motor_angle, sample.spring_deformation, sample.motor_torque, stamp
            )
            self.tare.add(estimate)
            std = self.observer.estimate_std
            stats.accepted += 1
            stats.window_accepted += 1
            if self._last_stamp is not None and stamp > self._last_stamp:
                stats.max_gap_ns = max(stats.max_gap_ns, stamp - self._last_stamp)
            self._last_stamp = stamp
            if std > stats.max_std:
                stats.max_std = std
            if std > self.settings.std_warn_n:
                stats.window_uncertain += 1
            force = estimate - self.bias
            smoothed_out = self._new_smoothed(smoothed)
            bias = self.bias
        spring = self.settings.params.spring_stiffness * sample.spring_deformation
        axis = self.axis
        self._force.publish_axis(stamp, axis, force)
        self._spring.publish_axis(stamp, axis, spring)
        if smoothed_out:
            publisher = self._smoothed_publisher()
            for estimate_back in smoothed_out:
                publisher.publish_axis(
                    int(estimate_back.stamp_ns or 0), axis, estimate_back.force - bias
                )
        if _std_changed(self._published_std, std):
            self._std.publish_axis(stamp, axis, std)
            self._published_std = std
        for listener in self.listeners:
            listener(axis, stamp, force, spring, std)
        return force

    def _new_smoothed(self, smoothed: list[SmoothedEstimate]) -> list[SmoothedEstimate]:
        """The smoothed estimates not published yet (stamps only increase on the topic)."""
        out = [
            e for e in smoothed if e.stamp_ns is not None and e.stamp_ns > self._last_smoothed_stamp
        ]
        if out:
            self._last_smoothed_stamp = int(out[-1].stamp_ns or 0)
        return out

    # -- settings, tare ---------------------------------------------------------------
    def apply(self, settings: EstimatorSettings) -> None:
        """New settings; a new observer is warmed on the last samples first.

        So the new observer has no start-up transient.  The tare window starts afresh if its
        settings changed.
        """
        with self._lock:
            if not settings.same_observer(self.settings):
                observer = settings.build_observer()
                smoother = settings.build_smoother(observer)
                if smoother is None:
                    self.recent.warm(observer)
                else:
                    _warm_smoother(smoother, self.recent)
                    self._smoothed_publisher()
                self.observer, self.smoother = observer, smoother
                self.recent = _resized(self.recent, settings.sample_interval_s)
                self._published_std = None
                self._health_at_window = self._health_counts()
            if (settings.tare_samples, settings.tare_max_std) != (
                self.settings.tare_samples,
                self.settings.tare_max_std,
            ):
                self.tare = TareWindow(settings.tare_samples, settings.tare_max_std)
            self.settings = settings

    def tare_bias(self, *, force: bool = False) -> float:
        """The mean raw estimate over the tare window, the new bias.

        RfseaError when the window is not full or not at rest; TareRefused when the bias
        exceeds ``tare_max_bias_n`` and not ``force``.
        """
        with self._lock:
            return self.tare.tare(self.settings.tare_max_bias_n, force=force)

    # -- diagnostics ------------------------------------------------------------------
    def _health_counts(self) -> tuple[int, int, int]:
        health = getattr(self.observer, "health", None)
        return (health.outliers, health.restarts, health.bridged_gaps) if health else (0, 0, 0)

    def status(self) -> tuple[int, str, dict[str, Any]]:
        """(level, message, values) of the last diagnostics period; starts the next one.

        ERROR: most samples rejected, the observer restarted on readings it
        could not explain, or the estimate's std beyond ``std_error_n``;
        WARN: no samples, std beyond ``std_warn_n`` (after gaps), outliers,
        long gaps, innovations larger than the model expects.
        """
        now = time.monotonic()
        with self._lock:
            s = self.stats
            period = max(now - s.window_start, 1e-9)
            received, accepted, rejected = s.window_received, s.window_accepted, s.window_rejected
            gap_ms, max_std, uncertain = s.max_gap_ns * 1e-6, s.max_std, s.window_uncertain
            outliers, restarts, gaps = (
                a - b for a, b in zip(self._health_counts(), self._health_at_window)
            )
            self._health_at_window = self._health_counts()
            health = getattr(self.observer, "health", None)
            std = self.observer.estimate_std
            rejected_total = dict(s.rejected)
            s.start()
            self._published_std = None  # republished with the next sample
        nominal_ms = self.settings.sample_interval_s * 1e3
        error = self.settings.std_error_n
        level, message = OK, "estimating"
        if received == 0:
            level, message = WARN, "no joint states"
        elif rejected > 0.5 * received:
            reasons = ", ".join(f"{k} {v}" for k, v in sorted(rejected_total.items()))
            level, message = (
                ERROR,
                f"{rejected} of the last {received} samples rejected ({reasons})",
            )
        elif std > error:
            level, message = ERROR, f"estimate not to be trusted: std {std:.1f} N (> {error:g} N)"
        elif restarts and outliers:
            level, message = (
                ERROR,
                (
                    f"readings the model cannot explain: {outliers} outliers, {restarts} "
                    "restarts (encoder fault or wrong parameters?)"
                ),
            )
        elif uncertain:
            level, message = (
                WARN,
                (
                    f"estimate uncertain for {uncertain} samples (std up to {max_std:.1f} N) "
                    f"after gaps up to {gap_ms:.0f} ms"
                ),
            )
        elif outliers:
            level, message = WARN, f"{outliers} outlier readings rejected"
        elif restarts:
            level, message = (
                WARN,
                f"observer restarted {restarts} times (long gaps or the clock went back)",
            )
        elif gap_ms > 5 * nominal_ms:
            level, message = WARN, f"stamp gaps up to {gap_ms:.1f} ms ({gaps} bridged)"
        if level == OK and health is not None and health.innovation_ratio > 4.0:
            level = WARN
            message = (
                f"innovations {health.innovation_ratio:.1f} x their expected variance: model or "
                "noise mismatch"
            )
        values = {
            "observer": self.settings.observer,
            "input_rate_hz": f"{received / period:.1f}",
            "estimate_rate_hz": f"{accepted / period:.1f}",
            "max_stamp_gap_ms": f"{gap_ms:.3f}",
            "received": s.received,
            "accepted": s.accepted,
            "rejected": sum(rejected_total.values()),
            **{f"rejected_{k}": v for k, v in sorted(rejected_total.items())},
            "force_std_n": f"{std:.4f}",
            "max_force_std_n": f"{max_std:.4f}",
            "bias_n": f"{self.bias:.4f}",
            "bridged_gaps": gaps,
            "outliers": outliers,
            "restarts": restarts,
        }
        if health is not None:
            values["innovation_ratio"] = f"{health.innovation_ratio:.3f}"
        return level, message, values


def _std_changed(published: float | None, std: float) -> bool:
    """Whether the std is worth publishing: first of a period, or 5 % off the last one published.

    (NaN, the load force observers' unknown std, is published once a period.)
    """
    if published is None:
        return True
    if math.isnan(std) or math.isnan(published):
        return math.isnan(std) != math.isnan(published)
    return abs(std - published) > 0.05 * published


def _warm_smoother(smoother: FixedLagSmoother, recent: RecentSamples) -> None:
    """Bring a new smoother (and its observer) up to date on the kept samples.

    What it completes was published by the smoother before it (stamps not after the last one
    published are not published again).
    """
    smoother.reset()
    for motor_angle, spring_deformation, motor_torque, stamp_ns in recent.samples():
        try:
            smoother.update(motor_angle, spring_deformation, motor_torque, stamp_ns)
        except SampleRejected:
            pass


def _resized(recent: RecentSamples, dt: float) -> RecentSamples:
    resized = RecentSamples(WARM_START_S, dt)
    for sample in recent.samples():
        resized.add(*sample)
    return resized


class Combiner:
    """``/stage/external_force``: one message per stamp once every axis has reached it.

    Each axis's value is its estimate at that stamp or the latest one before
    it, so an axis that runs ahead does not shift the other.  Stamps only
    increase; when an axis's stamps jump back by more than ``reset_after_ns``
    (a bag played again) the combiner starts over.
    """

    def __init__(
        self,
        axes: list[str],
        publish: Callable[[int, float, float], None],
        reset_after_ns: int = 250_000_000,
    ) -> None:
        self.axes = axes
        self._publish = publish
        self._reset_after_ns = reset_after_ns
        self._lock = threading.Lock()
        self.reset()

    def reset(self) -> None:
        """Forget every axis's estimates and start over."""
        self._history: dict[str, deque[tuple[int, float]]] = {
            a: deque(maxlen=1024) for a in self.axes
        }
        self._latest = {a: -1 for a in self.axes}
        self._combined = -1

    def add(self, axis: str, stamp_ns: int, force: float) -> None:
        """Take one axis's estimate; publish the stamp's combined force once every axis has it."""
        with self._lock:
            if stamp_ns < self._latest[axis] - self._reset_after_ns:
                self.reset()
            if stamp_ns <= self._latest[axis]:
                return
            self._history[axis].append((stamp_ns, force))
            self._latest[axis] = stamp_ns
            if stamp_ns <= self._combined or any(s < stamp_ns for s in self._latest.values()):
                return
            at = {a: _value_at(self._history[a], stamp_ns) for a in self.axes}
            if any(math.isnan(v) for v in at.values()):
                return  # an axis that started later has no estimate this early
            self._combined = stamp_ns
        self._publish(stamp_ns, at.get("x", 0.0), at.get("y", 0.0))

    @property
    def latest_stamp_ns(self) -> int:
        """The stamp of the last combined message published (-1 before the first)."""
        return self._combined


def _value_at(history: deque[tuple[int, float]], stamp_ns: int) -> float:
    """The newest value stamped at or before ``stamp_ns`` (NaN if none is kept)."""
    for stamp, value in reversed(history):
        if stamp <= stamp_ns:
            return value
    return math.nan
