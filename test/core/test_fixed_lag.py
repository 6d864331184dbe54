"""The fixed-lag smoother: between the causal Kalman observer (lag 0) and the RTS smoother."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rfsea_core import ActuatorParams, ParameterError, SampleRejected, make_observer
from rfsea_core.evaluation import rms_error
from rfsea_core.fixed_lag import FixedLagSmoother, SmoothedEstimate, lag_samples
from rfsea_core.kalman import kalman_observer
from rfsea_core.scenarios import SCENARIOS

DT = 1e-3
DT_NS = 1_000_000


@pytest.fixture(scope="module")
def table1():
    return ActuatorParams()


@pytest.fixture(scope="module")
def rough_stream(table1):
    """2 s of the quantized drive as a live graph delivers it.

    Runs of lost samples (10-60 ms), scattered drops, one corrupt reading and one gap that
    restarts the observer (300 ms).
    """
    sim = dataclasses.replace(SCENARIOS["thesis_drive"], duration_s=2.0).run(table1, DT)
    n = sim.times.size
    keep = np.ones(n, dtype=bool)
    for start, length in ((300, 12), (520, 60), (1500, 25)):
        keep[start : start + length] = False
    keep[900:1200] = False  # > reset_after_s: a restart
    rng = np.random.default_rng(7)
    keep[rng.choice(n, 80, replace=False)] = False
    keep[:2] = True
    angle = sim.motor_angle.copy()
    angle[700] += 200 * table1.motor_angle_quantum  # an outlier the gate refuses
    stamps = np.arange(n, dtype=np.int64) * DT_NS
    columns = (angle[keep], sim.spring_deformation[keep], sim.motor_torque[keep])
    return columns, stamps[keep], sim.external_force[keep]


#: The observers' full covariance at every step (never the settled fast path).
EXACT = {"settled_tolerance": 0.0}


def test_the_fast_path_smoothers_agree_within_millinewtons(table1, rough_stream):
    """With the default fast path the two smoothers approximate alike to a few mN."""
    columns, stamps, _ = rough_stream
    rts = make_observer("smoother", table1, DT).run(*columns, stamps_ns=stamps)
    whole = make_observer("fixed_lag", table1, DT, lag_s=len(stamps) * DT)
    assert np.abs(whole.run(*columns, stamps_ns=stamps) - rts).max() < 0.02


def test_a_lag_as_long_as_the_record_is_the_rts_smoother(table1, rough_stream):
    """The existing RTS path (its own backward recursion) over the same forward pass.

    Both with the full covariance at every step (``EXACT``): the two recursions are then the
    same algebra; the fast path's 1 % settled tolerance approximates each differently (by
    a few mN with the default's disturbance state, which settles slowly after gaps).
    """
    columns, stamps, _ = rough_stream
    rts = make_observer("smoother", table1, DT, **EXACT).run_detailed(*columns, stamps_ns=stamps)
    whole = make_observer("fixed_lag", table1, DT, lag_s=len(stamps) * DT, **EXACT)
    fixed = whole.run_detailed(*columns, stamps_ns=stamps)
    np.testing.assert_array_equal(fixed.accepted, rts.accepted)
    assert not fixed.accepted.all()  # the outlier was refused, by both
    np.testing.assert_allclose(fixed.force, rts.force, rtol=0, atol=1e-8)


def test_lag_zero_is_the_causal_filter(table1, rough_stream):
    columns, stamps, _ = rough_stream
    causal = make_observer("kalman", table1, DT).run(*columns, stamps_ns=stamps)
    fixed = make_observer("fixed_lag", table1, DT, lag_s=0.0).run(*columns, stamps_ns=stamps)
    np.testing.assert_array_equal(fixed, causal)


@pytest.mark.parametrize("end", [400, 1100, 1500])
def test_the_estimate_lag_samples_back_is_the_rts_smoother_of_the_record_so_far(
    table1, rough_stream, end
):
    """The definition: the estimate of sample k - L uses the readings up to sample k."""
    columns, stamps, _ = rough_stream
    lag = 50
    smoother = make_observer("fixed_lag", table1, DT, lag_s=lag * DT, **EXACT)
    out: dict[int, float] = {}
    for k in range(end + 1):
        try:
            out.update(
                (e.sample, e.force) for e in smoother.update(*(c[k] for c in columns), stamps[k])
            )
        except SampleRejected:
            pass
    head = tuple(c[: end + 1] for c in columns)
    rts = make_observer("smoother", table1, DT, **EXACT).run_detailed(
        *head, stamps_ns=stamps[: end + 1]
    )
    accepted = np.flatnonzero(rts.accepted)
    # the accepted sample L accepted samples back (unless a restart flushed it with less)
    sample = int(accepted[-1 - lag])
    assert sample in out
    assert out[sample] == pytest.approx(rts.force[sample], abs=1e-8)


def test_streaming_in_chunks_equals_the_batch_run(table1, rough_stream):
    columns, stamps, _ = rough_stream
    batch = make_observer("fixed_lag", table1, DT, lag_s=0.05).run(*columns, stamps_ns=stamps)
    smoother = make_observer("fixed_lag", table1, DT, lag_s=0.05)
    assert isinstance(smoother, FixedLagSmoother)
    smoother.reset()
    streamed = np.full(len(stamps), np.nan)
    bounds = [0, 1, 37, 500, 501, 1333, len(stamps)]
    for lo, hi in zip(bounds, bounds[1:]):
        for k in range(lo, hi):
            try:
                for estimate in smoother.update(*(c[k] for c in columns), int(stamps[k])):
                    streamed[estimate.sample] = estimate.force
            except SampleRejected:
                pass
    for estimate in smoother.flush():
        streamed[estimate.sample] = estimate.force
    emitted = ~np.isnan(streamed)
    np.testing.assert_array_equal(streamed[emitted], batch[emitted])
    assert emitted.sum() == len(stamps) - 1  # every sample but the rejected one


def test_each_estimate_carries_the_stamp_of_the_sample_it_estimates(table1, rough_stream):
    columns, stamps, _ = rough_stream
    smoother = make_observer("fixed_lag", table1, DT, lag_s=0.02)
    emitted: list[SmoothedEstimate] = []
    for k in range(len(stamps)):
        try:
            emitted += smoother.update(*(c[k] for c in columns), int(stamps[k]))
        except SampleRejected:
            continue
        assert smoother.pending <= smoother.lag == 20
    emitted += smoother.flush()
    assert [e.stamp_ns for e in emitted] == [int(stamps[e.sample]) for e in emitted]
    assert [e.sample for e in emitted] == sorted(e.sample for e in emitted)


def test_an_estimate_is_independent_of_readings_more_than_lag_samples_later(table1):
    sim = dataclasses.replace(SCENARIOS["thesis_drive"], duration_s=1.0).run(table1, DT)
    changed = sim.motor_angle.copy()
    changed[600] += 10 * table1.motor_angle_quantum
    lag = 30
    smoother = make_observer("fixed_lag", table1, DT, lag_s=lag * DT)
    before = smoother.run(sim.motor_angle, sim.spring_deformation, sim.motor_torque)
    after = smoother.run(changed, sim.spring_deformation, sim.motor_torque)
    np.testing.assert_array_equal(before[: 600 - lag], after[: 600 - lag])
    assert abs(before[600 - lag] - after[600 - lag]) > 1e-6  # the first that sees it


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_its_error_falls_from_the_causal_filter_to_the_rts_smoother_with_the_lag(table1, name):
    """Against the true force: below the causal error, within 10 % of the RTS gain at 200 ms.

    (The RTS smoother is the best estimate for the model's force process, not for a scenario's
    force: at 200 ms the fixed-lag one may come out a little below it, so that side is loose.)
    """
    sim = SCENARIOS[name].run(table1, DT)
    args = (sim.motor_angle, sim.spring_deformation, sim.motor_torque)
    truth = sim.external_force

    def error(kind, **settings):
        return rms_error(make_observer(kind, table1, DT, **settings).run(*args), truth, DT)

    causal, rts = error("kalman"), error("smoother")
    short, long = error("fixed_lag", lag_s=0.02), error("fixed_lag", lag_s=0.2)
    assert long < short < causal
    assert abs(long - rts) < 0.1 * (causal - rts)  # 200 ms buys what the RTS smoother gets


def test_the_pending_samples_are_bounded_by_the_lag(table1):
    sim = dataclasses.replace(SCENARIOS["thesis_drive"], duration_s=0.5).run(table1, DT)
    smoother = FixedLagSmoother(kalman_observer(table1, DT), 40)
    counts = []
    for sample in zip(sim.motor_angle, sim.spring_deformation, sim.motor_torque):
        counts.append(len(smoother.update(*sample)))
        assert smoother.pending <= 40
    assert counts[:40] == [0] * 40 and set(counts[40:]) == {1}
    assert len(smoother.flush()) == 40 and smoother.pending == 0


def test_settings_and_errors(table1):
    assert lag_samples(0.1, 1e-3) == 100
    assert make_observer("fixed_lag", table1, DT).lag == 100  # the default, 100 ms
    assert make_observer("fixed_lag", table1, 2e-3, lag_s=0.05).lag == 25
    for bad in (-0.01, math.nan, math.inf, "0.1", True):
        with pytest.raises(ParameterError, match="parameter 'lag_s'"):
            make_observer("fixed_lag", table1, DT, lag_s=bad)
    for bad_lag in (-1, 1.5, True):
        with pytest.raises(ParameterError, match="parameter 'lag'"):
            FixedLagSmoother(kalman_observer(table1, DT), bad_lag)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="force_bandwidth_hz"):
        make_observer("fixed_lag", table1, DT, force_bandwidth_hz=-1.0)
