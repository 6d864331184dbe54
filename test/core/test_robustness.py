"""The observers on an imperfect stream.

Runs of lost samples, long gaps, corrupt readings, run-time changes.  Errors are measured
against the simulation's true force.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.linalg import expm

from rfsea_core import (
    ActuatorParams,
    ParameterError,
    RecentSamples,
    SampleRejected,
    kalman_observer,
    make_observer,
)
from rfsea_core.kalman import lost_torque_shapes
from rfsea_core.scenarios import SCENARIOS
from test.core.core_support import first_order_form

DT = 1e-3
SETTLE_NS = 200_000_000


@pytest.fixture(scope="module")
def table1():
    return ActuatorParams()


@pytest.fixture(scope="module")
def drive6(table1):
    """The thesis's case B (50 N at 1 Hz, 2 A at 8 Hz), quantized, 6 s at 1 kHz."""
    return dataclasses.replace(SCENARIOS["thesis_drive"], duration_s=6.0).run(table1, DT)


def lost_runs(n, length, every, offset=137):
    keep = np.ones(n, bool)
    for start in range(offset, n, every):
        keep[start : start + length] = False
    return keep


def estimate_over(sim, keep, kind="kalman", params=None, **settings):
    obs = make_observer(kind, params or ActuatorParams(), DT, **settings)
    stamps = sim.stamps_ns[keep]
    record = obs.run_detailed(
        sim.motor_angle[keep],
        sim.spring_deformation[keep],
        sim.motor_torque[keep],
        stamps_ns=stamps,
    )
    return obs, stamps, record, record.force - sim.external_force[keep]


def rms(values):
    return float(np.sqrt(np.mean(np.square(values))))


# -- lost samples ------------------------------------------------------------------------


@pytest.mark.parametrize("length, every, target", [(10, 100, 1.0), (25, 150, 1.0), (60, 400, 2.0)])
def test_runs_of_lost_samples_stay_within_target(table1, drive6, length, every, target):
    """The issue's targets for runs of lost samples.

    Runs of 10 ms lost every 100 ms and 25 ms every 150 ms within 1 N RMS, 60 ms every
    400 ms within 2 N (received samples after 0.2 s).  The spring force is ~25 N off;
    holding or interpolating the lost torques alone gave 8-84 N here.
    """
    keep = lost_runs(drive6.stamps_ns.size, length, every)
    obs, stamps, record, error = estimate_over(drive6, keep)
    assert record.accepted.all()
    assert rms(error[stamps >= SETTLE_NS]) <= target
    assert obs.health.bridged_gaps > 10


def test_a_long_gap_restarts_and_recovers(table1, drive6):
    keep = np.ones(drive6.stamps_ns.size, bool)
    keep[2500:3000] = False  # 0.5 s: longer than reset_after_s
    obs, stamps, record, error = estimate_over(drive6, keep)
    assert obs.health.restarts == 1
    assert rms(error[stamps >= SETTLE_NS]) <= 2.0
    after = np.flatnonzero(stamps >= drive6.stamps_ns[3000])
    assert np.abs(error[after[100:]]).max() < 5.0  # settled within 0.1 s


def test_the_std_grows_across_a_gap_and_says_how_wrong_the_estimate_can_be(table1, drive6):
    """Right after a gap the published std is larger, the longer the gap.

    And errors beyond four of the std they came with are rare (they would be the std lying).
    """
    steady = kalman_observer(table1, DT).force_std
    after_gap = {}
    for length in (5, 20, 60):
        keep = lost_runs(drive6.stamps_ns.size, length, 400)
        _, stamps, record, error = estimate_over(drive6, keep)
        first_after = np.flatnonzero(np.diff(stamps) > DT * 1e9 * 1.5) + 1
        first_after = first_after[stamps[first_after] >= SETTLE_NS]
        after_gap[length] = float(np.median(record.std[first_after]))
        late = stamps >= SETTLE_NS
        assert np.mean(np.abs(error[late]) > 4 * record.std[late]) < 0.01
    assert steady < after_gap[5] < after_gap[20] < after_gap[60]


def test_the_std_returns_to_the_steady_value_after_a_gap(table1, drive6):
    keep = np.ones(drive6.stamps_ns.size, bool)
    keep[1500:1540] = False
    obs, stamps, record, _ = estimate_over(drive6, keep)
    late = stamps >= drive6.stamps_ns[2500]
    # back at the steady covariance; what remains above force_std is the innovation inflation
    assert np.all(record.std[late] >= obs.force_std)
    np.testing.assert_allclose(record.std[late], obs.force_std, rtol=0.1)
    assert obs.health.settled


# -- the lost-torque model ---------------------------------------------------------------


def test_lost_torque_shapes_are_a_bump_and_an_s_curve_of_peak_one():
    f = np.linspace(0.0, 1.0, 100001)
    bump, s_curve = lost_torque_shapes(f).T
    assert bump[0] == bump[-1] == s_curve[0] == s_curve[-1] == 0.0
    assert bump.max() == pytest.approx(1.0) and f[bump.argmax()] == pytest.approx(0.5)
    assert s_curve.max() == pytest.approx(1.0, rel=1e-6) and s_curve.min() == pytest.approx(
        -1.0, rel=1e-6
    )
    assert f[s_curve.argmax()] == pytest.approx((3 - math.sqrt(3)) / 6, abs=1e-4)


@pytest.mark.parametrize("interval_ticks", [2, 7, 30])
def test_transition_across_lost_ticks_is_the_exact_motion(table1, interval_ticks):
    """The transition across lost ticks is the exact motion.

    An independent propagation, tick by tick, of the mechanics (first_order_form, written
    from eqs. 12-13) under torques chord + bump + S-curve shapes: the transition's
    A x + b_previous tau0 + b_current tau1 + lost_shapes e is that motion, scaled.
    """
    obs = kalman_observer(table1, DT)
    design = obs.design
    t = design.transition(interval_ticks * DT)
    assert t.lost_ticks == interval_ticks - 1
    a, b = first_order_form(table1)
    step = expm(np.block([[a, b[:, :1]], [np.zeros((1, 5))]]) * DT)
    tau0, tau1, e = 0.01, -0.004, np.array([0.003, -0.002])
    rng = np.random.default_rng(5)
    x_si = np.concatenate([rng.normal(size=4) * [1e-2, 1e-5, 1.0, 1e-3], [0.0, 0.0, 0.0]])
    mech = x_si[:4].copy()
    shapes = lost_torque_shapes(np.arange(interval_ticks) / interval_ticks)
    for j in range(interval_ticks):
        f = j / interval_ticks
        torque = tau0 + f * (tau1 - tau0) + (shapes[j] @ e if j > 0 else 0.0)
        mech = (step @ np.concatenate([mech, [torque]]))[:4]
    scaled = (
        t.A @ (x_si * design.scales) + t.b_previous * tau0 + t.b_current * tau1 + t.lost_shapes @ e
    )
    np.testing.assert_allclose(scaled[:4] / design.scales[:4], mech, rtol=1e-9, atol=1e-12)


def test_an_interval_within_the_jitter_band_holds_the_previous_torque(table1):
    t = kalman_observer(table1, DT).design.transition(1.3 * DT)
    assert t.lost_ticks == 0
    assert not t.b_current.any() and not t.lost_shapes.any() and not t.lost_independent.any()


# -- corrupt samples ---------------------------------------------------------------------

SPIKE_INDEX = 2000


def corrupted(sim, kind):
    angle, deformation, torque = (
        sim.motor_angle.copy(),
        sim.spring_deformation.copy(),
        sim.motor_torque.copy(),
    )
    if kind == "spring_plus_1_mm":
        deformation[SPIKE_INDEX] += 1e-3
    elif kind == "motor_plus_100_counts":
        angle[SPIKE_INDEX] += 100 * ActuatorParams().motor_angle_quantum
    elif kind == "absurd_position":
        angle[SPIKE_INDEX] = 1e300
    elif kind == "absurd_spring":
        deformation[SPIKE_INDEX] = -1e12
    return angle, deformation, torque


def stream(obs, angle, deformation, torque, stamps):
    out, reasons = np.empty(angle.size), {}
    for k in range(angle.size):
        try:
            out[k] = obs.update(angle[k], deformation[k], torque[k], stamp_ns=int(stamps[k]))
        except SampleRejected as err:
            reasons[k] = err.reason
            out[k] = obs.estimate
    return out, reasons


@pytest.mark.parametrize(
    "kind, reason",
    [
        ("spring_plus_1_mm", "outlier"),
        ("motor_plus_100_counts", "outlier"),
        ("absurd_position", "implausible"),
        ("absurd_spring", "implausible"),
    ],
)
def test_a_corrupt_reading_is_rejected_not_believed(table1, drive6, kind, reason):
    """The issue's bound on a corrupt reading.

    |error| <= 20 N within 0.5 s of the spike and normal after (within the clean run's
    largest error); here the spike is rejected outright.
    """
    obs = kalman_observer(table1, DT)
    estimate, reasons = stream(obs, *corrupted(drive6, kind), drive6.stamps_ns)
    assert reasons == {SPIKE_INDEX: reason}
    error = estimate - drive6.external_force
    clean = np.abs(error[500:SPIKE_INDEX]).max()
    assert np.all(np.isfinite(estimate))
    assert np.abs(error[SPIKE_INDEX : SPIKE_INDEX + 500]).max() <= 20.0
    assert np.abs(error[SPIKE_INDEX + 500 :]).max() <= 1.5 * clean
    assert obs.health.outliers == (reason == "outlier")


@pytest.mark.parametrize("kind", ["lfo", "lfo_thesis", "kalman_thesis"])
def test_every_observer_rejects_absurd_values(table1, kind):
    obs = make_observer(kind, table1, DT)
    obs.update(0.0, 0.0, 0.0, stamp_ns=0)
    for bad in ((1e300, 0.0, 0.0), (0.0, 1e12, 0.0), (0.0, 0.0, -1e9)):
        with pytest.raises(SampleRejected, match="physically impossible") as caught:
            obs.update(*bad, stamp_ns=1_000_000)
        assert caught.value.reason == "implausible"


def test_estimates_stay_finite_under_random_corruption(table1, drive6):
    """Random corruption of the readings leaves every estimate and every std finite.

    Seeded fuzz: 3 % of the samples get a random value in a random field (from 1e-3 to
    1e300 times a quantum, either sign); every estimate and every std stays finite.
    """
    rng = np.random.default_rng(11)
    angle, deformation, torque = (
        drive6.motor_angle.copy(),
        drive6.spring_deformation.copy(),
        drive6.motor_torque.copy(),
    )
    for k in rng.choice(angle.size, size=angle.size * 3 // 100, replace=False):
        column = (angle, deformation, torque)[rng.integers(3)]
        column[k] += rng.choice([-1, 1]) * 10.0 ** rng.uniform(-3, 300) * 1e-5
    for kind in ("kalman", "kalman_thesis", "lfo"):
        obs = make_observer(kind, table1, DT)
        estimate, _ = stream(obs, angle, deformation, torque, drive6.stamps_ns)
        assert np.all(np.isfinite(estimate)), kind
        assert math.isfinite(obs.estimate_std) or kind == "lfo"


def test_a_run_of_outliers_restarts_the_observer_and_inflates_the_std(table1, drive6):
    """A reading the model cannot explain for long restarts the observer; its std says so.

    A reading the model cannot explain for longer than outlier_run_limit (a spring encoder
    that jumped by 1 mm and stayed) restarts the observer, and its std then says the estimate
    is not to be trusted instead of claiming the steady 0.6 N.
    """
    angle, deformation, torque = (
        drive6.motor_angle,
        drive6.spring_deformation.copy(),
        drive6.motor_torque,
    )
    deformation[SPIKE_INDEX:] += 1e-3
    # the force-only design: the default's motor-side disturbance absorbs part of such a jump
    # (its covariance admits the tenth reading), so it does not restart on it
    obs = kalman_observer(
        table1,
        DT,
        outlier_run_limit=10,
        motor_disturbance_bandwidth_hz=0.0,
        friction_adaptation_s=0.0,
    )
    _, reasons = stream(obs, angle, deformation, torque, drive6.stamps_ns)
    # nine outliers, then the tenth restarts the observer from that reading
    assert list(reasons)[:9] == list(range(SPIKE_INDEX, SPIKE_INDEX + 9))
    assert SPIKE_INDEX + 9 not in reasons
    assert obs.health.restarts >= 1
    assert obs.estimate_std > 5 * obs.force_std


def test_gate_settings_are_validated(table1):
    for name, value in (
        ("gate_sigma", 0.0),
        ("gate_sigma", math.nan),
        ("outlier_run_limit", 2.5),
        ("lost_torque_factor", -1.0),
        ("initial_std_n", math.inf),
        ("settled_tolerance", 1.0),
    ):
        with pytest.raises(ParameterError, match=name):
            kalman_observer(table1, DT, **{name: value})


# -- run-time changes ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "new_kind, settings",
    [("kalman", {"force_bandwidth_hz": 10.0}), ("lfo", {"cutoff_hz": 30.0}), ("kalman_thesis", {})],
)
def test_a_warmed_observer_takes_over_without_a_transient(table1, drive6, new_kind, settings):
    """At 3 s a new observer takes over, warmed on the last 0.5 s.

    From the switch on it gives what it would have given had it run from the start (to 1 N),
    where a cold start is tens of newtons off.  That is what makes a run-time parameter
    change bumpless.
    """
    old = kalman_observer(table1, DT)
    recent = RecentSamples(0.5, DT)
    switch = 3000
    columns = list(
        zip(
            drive6.motor_angle.tolist(),
            drive6.spring_deformation.tolist(),
            drive6.motor_torque.tolist(),
            drive6.stamps_ns.tolist(),
        )
    )
    for sample in columns[:switch]:
        old.update(*sample)
        recent.add(*sample)
    new = make_observer(new_kind, table1, DT, **settings)
    recent.warm(new)
    after = np.array([new.update(*sample) for sample in columns[switch : switch + 500]])
    all_along = make_observer(new_kind, table1, DT, **settings).run(
        drive6.motor_angle,
        drive6.spring_deformation,
        drive6.motor_torque,
        stamps_ns=drive6.stamps_ns,
    )
    assert np.abs(after - all_along[switch : switch + 500]).max() < 1.0
    cold = make_observer(new_kind, table1, DT, **settings)
    cold_after = np.array([cold.update(*sample) for sample in columns[switch : switch + 500]])
    assert np.abs(cold_after - all_along[switch : switch + 500]).max() > 5.0


def test_recent_samples_are_bounded(table1):
    recent = RecentSamples(0.05, DT)
    for k in range(1000):
        recent.add(0.0, 0.0, 0.0, k * 1_000_000)
    assert len(recent) == 50
    assert math.isnan(RecentSamples(0.1, DT).warm(kalman_observer(table1, DT)))
