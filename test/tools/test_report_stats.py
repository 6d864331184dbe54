"""The streaming accumulators of rfsea report: bounded state, and what one pass over all gives."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from rfsea_ros.cli.report import RowJoin
from rfsea_ros.cli.report_stats import (
    CrossCorrelation,
    ErrorStatistics,
    LoadMotion,
    MinMaxDecimator,
)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261214)


def chunks(size, rng, largest=5000):
    """Random chunk boundaries over ``size`` rows (some of one row)."""
    bounds = [0]
    while bounds[-1] < size:
        bounds.append(min(size, bounds[-1] + int(rng.integers(1, largest))))
    return list(zip(bounds, bounds[1:]))


def test_the_decimator_keeps_at_most_2_bins_buckets_each_the_min_and_max_of_its_rows(rng):
    n, bins = 300_001, 64
    values = np.column_stack([rng.normal(size=n), np.cumsum(rng.normal(size=n))])
    values[rng.choice(n, 1000), 0] = np.nan  # missing values are ignored
    times = np.arange(n) * 1e-3
    decimator = MinMaxDecimator(2, bins)
    for lo, hi in chunks(n, rng):
        decimator.add(times[lo:hi], values[lo:hi])
        assert decimator.buckets <= 2 * bins
    starts, low, high = decimator.envelope()
    width = decimator.width
    assert bins * width <= n < 2 * bins * width + width  # as coarse as needed, no coarser
    for j in range(starts.size):  # an independent min/max over each bucket's rows
        rows = slice(j * width, min((j + 1) * width, n))
        assert starts[j] == times[rows.start]
        np.testing.assert_array_equal(low[j], np.nanmin(values[rows], axis=0))
        np.testing.assert_array_equal(high[j], np.nanmax(values[rows], axis=0))
    assert decimator.rows == n


def test_a_short_stream_is_kept_whole(rng):
    values = rng.normal(size=(50, 1))
    decimator = MinMaxDecimator(1, 100)
    decimator.add(np.arange(50.0), values)
    times, line = decimator.polyline(0)
    np.testing.assert_array_equal(line[::2], values[:, 0])
    np.testing.assert_array_equal(times[::2], np.arange(50.0))


def test_error_statistics_in_chunks_are_numpys_over_the_whole(rng):
    n = 100_000
    error = rng.normal(0.3, 2.0, size=n)
    error[rng.choice(n, 100)] = np.nan
    error[77_777] = -40.0
    times = np.arange(n) * 1e-3
    stats = ErrorStatistics()
    for lo, hi in chunks(n, rng):
        stats.add(times[lo:hi], error[lo:hi])
    s = stats.summary()
    finite = error[np.isfinite(error)]
    assert s.samples == finite.size
    assert s.rms == pytest.approx(np.sqrt(np.mean(finite**2)), rel=1e-12)
    assert s.mean == pytest.approx(finite.mean(), rel=1e-10)
    assert s.peak == 40.0 and s.peak_time_s == pytest.approx(77.777)
    assert math.isnan(ErrorStatistics().summary().rms)


def test_cross_correlation_in_chunks_is_pearsons_at_every_lag(rng):
    n, max_lag, delay = 20_000, 30, 12
    base = signal.lfilter([1.0], [1.0, -0.95], rng.normal(size=n + max_lag))
    reference = base[max_lag:]
    late = base[max_lag - delay : n + max_lag - delay] + 0.1 * rng.normal(size=n)
    reference[rng.choice(n, 50)] = np.nan
    correlation = CrossCorrelation(max_lag)
    for lo, hi in chunks(n, rng, largest=700):
        correlation.add(reference[lo:hi], late[lo:hi])
    estimate = correlation.estimate()
    assert estimate is not None
    for lag in (-max_lag, -5, 0, 1, delay, max_lag):  # numpy's corrcoef on the shifted pairs
        if lag >= 0:
            a, b = reference[: n - lag], late[lag:]
        else:
            a, b = reference[-lag:], late[: n + lag]
        both = np.isfinite(a) & np.isfinite(b)
        expected = np.corrcoef(a[both], b[both])[0, 1]
        assert estimate.curve[lag + max_lag] == pytest.approx(expected, rel=1e-9)
    assert estimate.lag_samples == pytest.approx(delay, abs=0.5)


def test_load_motion_is_the_filtered_derivative_and_chunks_change_nothing(rng):
    dt, n = 1e-3, 6000
    t = np.arange(n) * dt
    position = 0.01 * np.sin(2 * np.pi * 1.3 * t) + 0.002 * np.sin(2 * np.pi * 4.0 * t)
    velocity = 0.01 * 2 * np.pi * 1.3 * np.cos(
        2 * np.pi * 1.3 * t
    ) + 0.002 * 2 * np.pi * 4.0 * np.cos(2 * np.pi * 4.0 * t)
    gap = 100.0 * velocity
    deformation = np.zeros(n)
    whole = LoadMotion(dt).add(t, position, gap, deformation)
    motion = LoadMotion(dt)
    parts = [
        motion.add(t[lo:hi], position[lo:hi], gap[lo:hi], deformation[lo:hi])
        for lo, hi in chunks(n, rng, 900)
    ]
    for column in range(5):
        joined = np.concatenate([part[column] for part in parts])
        np.testing.assert_allclose(joined, whole[column], rtol=0, atol=1e-9, equal_nan=True)
    # the same low-pass on the analytic velocity (filtering commutes with differentiation)
    sos = signal.butter(4, 20.0, fs=1 / dt, output="sos")
    expected = signal.sosfilt(sos, velocity - velocity[0]) + velocity[0]
    late = slice(1000, None)
    scale = np.abs(velocity).max()
    assert np.abs(whole[0][late] - expected[late]).max() < 0.01 * scale
    assert np.abs(whole[2][late] - 100.0 * signal.sosfilt(sos, velocity)[late]).max() < 1e-6 * 100
    assert np.isnan(whole[0][0]) and np.isnan(whole[1][:2]).all()


def test_the_join_holds_only_its_window(rng):
    join = RowJoin(hold_ns=50_000_000)  # 50 ms at 1 kHz: 50 rows
    released = 0
    for k in range(20_000):
        stamp = k * 1_000_000
        join.joint(stamp, 0.0, 0.0)
        join.value(stamp, 3, float(k))
        join.value(stamp + 777, 3, 1.0)  # a wrench whose joint state never comes
        if join.since_release >= 100:
            stamps, rows = join.release()
            assert all(row[3] == s // 1_000_000 for s, row in zip(stamps, rows))
            released += len(stamps)
        assert len(join._rows) <= 2 * (100 + 50) + 4096 + 2
    stamps, _ = join.release(final=True)
    assert released + len(stamps) == 20_000
