"""Streaming statistics of ``rfsea report``: bounded memory whatever the length of the bag.

Every accumulator takes the rows of a stream in chunks (numpy arrays, in
time order) and keeps a fixed amount of state, so an hour-long bag costs no
more memory than a minute of it:

- :class:`MinMaxDecimator`: at most ``2 * bins`` buckets per channel, each
  with the smallest and largest value of its samples (the envelope a plot
  needs: every peak stays visible), bucket width doubling as the stream grows.
- :class:`ErrorStatistics`: RMS, mean and peak absolute error and the time of the peak.
- :class:`CrossCorrelation`: the Pearson correlation of a signal against a
  reference at every lag within +-``max_lag`` samples, over the whole stream
  (each pair counted once: it is added when its later sample arrives).
- :class:`LoadMotion`: load velocity and acceleration from the load position
  through a streaming low-pass (the same filter on the spring-force gap), for
  the ``Bl v + Ml a`` explanation of the gap between load cell and spring force.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy import signal

Array = NDArray[np.float64]


class MinMaxDecimator:
    """The min/max envelope of a stream of rows of ``channels`` values, in at most 2 bins buckets.

    Bucket ``j`` holds rows ``[j * width, (j + 1) * width)`` of the stream
    (the last one possibly fewer); when ``2 * bins`` buckets are full, pairs
    merge and ``width`` doubles.  NaN (a value missing from a row) is ignored
    unless a bucket has nothing else.
    """

    def __init__(self, channels: int, bins: int = 2000) -> None:
        if channels < 1 or bins < 1:
            raise ValueError("a decimator needs at least one channel and one bin")
        self.channels, self.bins = channels, bins
        self.width = 1
        capacity = 2 * bins
        self._times = np.zeros(capacity)
        self._low = np.zeros((capacity, channels))
        self._high = np.zeros((capacity, channels))
        self._done = 0
        self._count = 0  # rows in the partial bucket
        self._partial_time = 0.0
        self._partial_low = np.full(channels, np.nan)
        self._partial_high = np.full(channels, np.nan)
        self.rows = 0

    @property
    def buckets(self) -> int:
        """Buckets kept (full ones and the partial one)."""
        return self._done + (1 if self._count else 0)

    def add(self, times: Array, values: Array) -> None:
        """Rows ``values`` (n, channels) at ``times`` (n,), in order after the previous ones."""
        values = np.asarray(values, dtype=float).reshape(len(times), self.channels)
        times = np.asarray(times, dtype=float)
        n, i = len(times), 0
        self.rows += n
        while i < n:
            width = self.width
            if self._count or n - i < width:
                take = min(width - self._count, n - i)
                block = values[i : i + take]
                if self._count == 0:
                    self._partial_time = float(times[i])
                    self._partial_low = np.fmin.reduce(block, axis=0)
                    self._partial_high = np.fmax.reduce(block, axis=0)
                else:
                    self._partial_low = np.fmin(self._partial_low, np.fmin.reduce(block, axis=0))
                    self._partial_high = np.fmax(self._partial_high, np.fmax.reduce(block, axis=0))
                self._count += take
                i += take
                if self._count == width:
                    d = self._done
                    self._times[d] = self._partial_time
                    self._low[d], self._high[d] = self._partial_low, self._partial_high
                    self._done, self._count = d + 1, 0
            else:
                full = min((n - i) // width, 2 * self.bins - self._done)
                block = values[i : i + full * width].reshape(full, width, self.channels)
                d = self._done
                self._times[d : d + full] = times[i : i + full * width : width]
                self._low[d : d + full] = np.fmin.reduce(block, axis=1)
                self._high[d : d + full] = np.fmax.reduce(block, axis=1)
                self._done += full
                i += full * width
            if self._done == 2 * self.bins:
                self._merge()

    def _merge(self) -> None:
        half = self._done // 2
        self._times[:half] = self._times[: 2 * half : 2]
        self._low[:half] = np.fmin(self._low[: 2 * half : 2], self._low[1 : 2 * half : 2])
        self._high[:half] = np.fmax(self._high[: 2 * half : 2], self._high[1 : 2 * half : 2])
        self._done = half
        self.width *= 2

    def envelope(self) -> tuple[Array, Array, Array]:
        """(bucket start times (m,), minima (m, channels), maxima (m, channels)), copies."""
        d = self._done
        times, low, high = self._times[:d], self._low[:d], self._high[:d]
        if self._count:
            times = np.append(times, self._partial_time)
            low = np.vstack([low, self._partial_low])
            high = np.vstack([high, self._partial_high])
        return times.copy(), low.copy(), high.copy()

    def polyline(self, channel: int) -> tuple[Array, Array]:
        """(times, values) for a line plot: each bucket's minimum then maximum, at its start."""
        times, low, high = self.envelope()
        return np.repeat(times, 2), np.column_stack([low[:, channel], high[:, channel]]).ravel()


class ErrorSummary(NamedTuple):
    """RMS, mean and peak absolute error (N) over ``samples`` values; ``peak_time_s``: the peak."""

    rms: float
    mean: float
    peak: float
    peak_time_s: float
    samples: int


class ErrorStatistics:
    """Running RMS, mean and peak of an error signal (rows where it is NaN left out)."""

    def __init__(self) -> None:
        self.count = 0
        self._sum = self._squares = 0.0
        self._peak, self._peak_time = -1.0, math.nan

    def add(self, times: Array, error: Array) -> None:
        """A chunk of errors at ``times``."""
        error = np.asarray(error, dtype=float)
        finite = np.isfinite(error)
        if not finite.any():
            return
        values, at = error[finite], np.asarray(times, dtype=float)[finite]
        self.count += values.size
        self._sum += float(values.sum())
        self._squares += float(np.dot(values, values))
        index = int(np.argmax(np.abs(values)))
        if abs(values[index]) > self._peak:
            self._peak, self._peak_time = float(abs(values[index])), float(at[index])

    def summary(self) -> ErrorSummary:
        """The figures so far (NaN without samples)."""
        if not self.count:
            return ErrorSummary(math.nan, math.nan, math.nan, math.nan, 0)
        return ErrorSummary(
            math.sqrt(self._squares / self.count),
            self._sum / self.count,
            self._peak,
            self._peak_time,
            self.count,
        )


class LagEstimate(NamedTuple):
    """Where the cross-correlation peaks.

    ``lag_samples`` (sub-sample, > 0: the signal is late), its ``correlation``
    there, and the correlation at every lag (``lags``, ``curve``).
    """

    lag_samples: float
    correlation: float
    lags: NDArray[np.int64]
    curve: Array


class CrossCorrelation:
    """Pearson correlation of ``signal[k + j]`` with ``reference[k]`` for |j| <= max_lag.

    Streaming: the last ``max_lag`` rows are carried from chunk to chunk; a
    pair enters the sums when the later of its two samples arrives, so every
    pair of the stream is counted once.  Pairs with a NaN are left out.  A lag
    j > 0 means the signal follows the reference j samples late.
    """

    def __init__(self, max_lag: int) -> None:
        if max_lag < 1:
            raise ValueError("max_lag must be at least 1 sample")
        self.max_lag = max_lag
        self.lags = np.arange(-max_lag, max_lag + 1)
        self._sums = np.zeros((self.lags.size, 6))  # n, sum a, sum b, sum a^2, sum b^2, sum ab
        self._reference = np.zeros(0)
        self._signal = np.zeros(0)

    def add(self, reference: Array, signal_values: Array) -> None:
        """A chunk of the reference and of the signal (same rows)."""
        reference = np.concatenate([self._reference, np.asarray(reference, dtype=float)])
        signal_values = np.concatenate([self._signal, np.asarray(signal_values, dtype=float)])
        start = self._reference.size  # the new rows begin here
        size = reference.size
        for row, lag in enumerate(self.lags):
            shift = abs(int(lag))
            first = max(start, shift)
            if first >= size:
                continue
            later = slice(first, size)
            earlier = slice(first - shift, size - shift)
            if lag >= 0:  # the signal's sample is the later one
                a, b = reference[earlier], signal_values[later]
            else:
                a, b = reference[later], signal_values[earlier]
            both = np.isfinite(a) & np.isfinite(b)
            if not both.all():
                a, b = a[both], b[both]
            self._sums[row] += (a.size, a.sum(), b.sum(), a.dot(a), b.dot(b), a.dot(b))
        keep = min(self.max_lag, size)
        self._reference = reference[size - keep :].copy()
        self._signal = signal_values[size - keep :].copy()

    def estimate(self) -> LagEstimate | None:
        """The correlation curve and its peak (parabolic sub-sample), None without variance."""
        n, sa, sb, saa, sbb, sab = self._sums.T
        with np.errstate(invalid="ignore", divide="ignore"):
            variance = (n * saa - sa * sa) * (n * sbb - sb * sb)
            curve = np.where(
                (n > 2) & (variance > 0), (n * sab - sa * sb) / np.sqrt(variance), np.nan
            )
        if not np.isfinite(curve).any():
            return None
        peak = int(np.nanargmax(curve))
        offset = 0.0
        if 0 < peak < curve.size - 1 and np.isfinite(curve[peak - 1 : peak + 2]).all():
            left, centre, right = curve[peak - 1 : peak + 2]
            bend = left - 2.0 * centre + right
            if bend < 0:
                offset = 0.5 * (left - right) / bend
        return LagEstimate(float(self.lags[peak] + offset), float(curve[peak]), self.lags, curve)


class LoadMotion:
    """Load velocity and acceleration, and the spring-force gap, through one streaming low-pass.

    The load position ``x_l = x_s + theta_m / Nm`` (eq. 1-2) is low-passed
    (Butterworth, ``order``, ``cutoff_hz``, at the nominal interval ``dt``)
    and differenced over the stamps; the gap ``reference - Ks x_s`` goes
    through the same filter, so that it can be compared with ``Bl v + Ml a``
    (eq. 12: the load's reaction is what the spring does not feel).  The
    filter's state carries from chunk to chunk (scipy's ``sosfilt`` with
    ``zi``), so chunks give what one pass would.
    """

    def __init__(self, dt: float, cutoff_hz: float = 20.0, order: int = 4) -> None:
        self._sos = signal.butter(order, cutoff_hz, fs=1.0 / dt, output="sos")
        self._unit_state = signal.sosfilt_zi(self._sos)
        self._position_state: Array | None = None
        self._gap_state: Array | None = None
        self._spring_state: Array | None = None
        self._carry: dict[int, tuple[float, float, float]] = {}

    def add(
        self, times: Array, load_position: Array, gap: Array, spring_deformation: Array
    ) -> tuple[Array, Array, Array, Array, Array]:
        """One chunk: (load velocity, acceleration, filtered gap, spring velocity, acceleration).

        SI units (m/s, m/s^2, N).  A missing input value holds the previous one.
        """
        times = np.asarray(times, dtype=float)
        position = _fill(np.asarray(load_position, dtype=float))
        gap_values = _fill(np.asarray(gap, dtype=float))
        deformation = _fill(np.asarray(spring_deformation, dtype=float))
        if self._position_state is None:
            self._position_state = self._unit_state * position[0]
            self._gap_state = self._unit_state * (gap_values[0] if gap_values.size else 0.0)
            self._spring_state = self._unit_state * deformation[0]
        filtered, self._position_state = signal.sosfilt(
            self._sos, position, zi=self._position_state
        )
        gap_filtered, self._gap_state = signal.sosfilt(self._sos, gap_values, zi=self._gap_state)
        spring_filtered, self._spring_state = signal.sosfilt(
            self._sos, deformation, zi=self._spring_state
        )
        velocity, acceleration = self._derivatives(times, filtered, 0)
        spring_velocity, spring_acceleration = self._derivatives(times, spring_filtered, 1)
        return velocity, acceleration, gap_filtered, spring_velocity, spring_acceleration

    def _derivatives(self, times: Array, values: Array, which: int) -> tuple[Array, Array]:
        """Backward differences over the stamps, carried across chunks (NaN at the very start)."""
        carry = self._carry.get(which)  # (time, value, velocity) of the previous sample
        before_t = math.nan if carry is None else carry[0]
        before_x = math.nan if carry is None else carry[1]
        before_v = math.nan if carry is None else carry[2]
        t = np.concatenate([[before_t], times])
        steps = np.diff(t)
        steps[~(steps > 0)] = np.nan
        velocity = np.diff(np.concatenate([[before_x], values])) / steps
        acceleration = np.diff(np.concatenate([[before_v], velocity])) / steps
        self._carry[which] = (float(times[-1]), float(values[-1]), float(velocity[-1]))
        return velocity, acceleration


def _fill(values: Array) -> Array:
    """NaN replaced by the previous finite value (the first finite one at the start)."""
    finite = np.isfinite(values)
    if finite.all() or not finite.any():
        return np.nan_to_num(values)
    index = np.where(finite, np.arange(values.size), 0)
    np.maximum.accumulate(index, out=index)
    filled = values[index]
    first = int(np.argmax(finite))
    filled[:first] = values[first]
    return filled
