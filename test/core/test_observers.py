"""Load force observer (eqs. 24-26) and the streaming/batch machinery every observer shares."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from rfsea_core import (
    OBSERVER_KINDS,
    ActuatorParams,
    InputError,
    ParameterError,
    RfseaError,
    SampleRejected,
    load_force_observer,
    make_observer,
)
from test.core.core_support import ExactSampler, thesis_drive_torque, tustin

DT = 1e-3
DT_NS = 1_000_000
# the smoothers: the RTS one does not stream, the fixed-lag one streams lagged estimates
# (its streaming is tested in test_fixed_lag.py)
STREAMING_KINDS = [kind for kind in OBSERVER_KINDS if kind not in ("smoother", "fixed_lag")]
FORCE_AMPLITUDE, FORCE_HZ = 50.0, 1.0  # Sec. 4.3: 50 N at 1 Hz


# -- data --------------------------------------------------------------------------


def exact_record(params, stamps_ns, drive: bool):
    """Exact (unquantized) readings under the Sec. 4.3 force, optionally the 8 Hz drive."""
    torque = thesis_drive_torque(params, stamps_ns) if drive else np.zeros(len(stamps_ns))
    states, force = ExactSampler(params, FORCE_AMPLITUDE, FORCE_HZ).run(stamps_ns, torque)
    return states[:, 0], states[:, 1], torque, force


@pytest.fixture(scope="module")
def table1():
    return ActuatorParams()


@pytest.fixture(scope="module")
def regular(table1):
    stamps = np.arange(3000, dtype=np.int64) * DT_NS
    return stamps, *exact_record(table1, stamps, drive=True)


@pytest.fixture(scope="module")
def quiet(table1):
    stamps = np.arange(3000, dtype=np.int64) * DT_NS
    return stamps, *exact_record(table1, stamps, drive=False)


# -- the load force observer: frequency response ----------------------------------------


def eq_25(params, s, cutoff_hz=50.0, spring_motion=True):
    """Q(s) times the inverse dynamics of eq. (12) (plus signs), per reading [theta_m, x_s]."""
    p = params
    wc = 2 * np.pi * cutoff_hz
    q = wc**2 / (s * s + 2 * wc * s + wc**2)
    ms = p.spring_mass if spring_motion else 0.0
    bs = p.spring_damping if spring_motion else 0.0
    motor = (p.load_mass * s * s + p.load_damping * s) / p.transmission_ratio
    spring = (p.load_mass + ms) * s * s + (p.load_damping + bs) * s + p.spring_stiffness
    return np.stack([q * motor, q * spring], axis=-1)


def discrete_response(obs, interval, frequencies):
    """C (zI - A)^-1 B + D at z = exp(j w interval), per input [theta_m, x_s, torques...]."""
    d = obs._discretize(interval)
    n = d.A.shape[0]
    out = []
    for f in frequencies:
        z = np.exp(2j * np.pi * f * interval)
        out.append(d.C @ np.linalg.solve(z * np.eye(n) - d.A, d.B) + d.D)
    return np.array(out)


@pytest.mark.parametrize("kind", ["lfo", "lfo_thesis"])
@pytest.mark.parametrize("interval", [DT, 1.05e-3, 2e-3])
def test_lfo_is_the_bilinear_image_of_eq_25(table1, kind, interval):
    """The discrete LFO is the bilinear image of eq. (25).

    The bilinear map (trapezoidal rule) sends z = exp(j w T) to s = j w' with
    w' = (2 / T) tan(w T / 2): the discrete response at w is eq. (25) at w'.
    """
    obs = make_observer(kind, table1, DT)
    frequencies = np.logspace(-1, math.log10(0.45 / interval), 40)
    response = discrete_response(obs, interval, frequencies)
    warped = (2.0 / interval) * np.tan(np.pi * frequencies * interval)
    expected = eq_25(table1, 1j * warped[:, None], spring_motion=(kind == "lfo"))[:, 0, :]
    np.testing.assert_allclose(response[:, :2], expected, rtol=1e-8)
    np.testing.assert_array_equal(response[:, 2:], 0.0)  # the torque is not used


@pytest.mark.parametrize("cutoff_hz", [20.0, 50.0, 100.0])
def test_q_filter_corner_is_close_to_the_continuous_one(table1, cutoff_hz):
    # Q(j wc) = wc^2 / (2 j wc^2) = -j/2: magnitude 1/2, phase -90 degrees.  Without
    # pre-warping the bilinear map moves the corner by tan(wc T/2)/(wc T/2) - 1 (1.3 % at
    # 100 Hz, 1 ms), so magnitude and phase at the corner are within a few percent.
    obs = load_force_observer(table1, DT, cutoff_hz=cutoff_hz)
    response = discrete_response(obs, DT, [cutoff_hz])[0, :2]
    inverse_dynamics = eq_25(table1, 2j * np.pi * cutoff_hz, cutoff_hz)
    inverse_dynamics = inverse_dynamics / (-0.5j)  # strip the continuous Q(j wc)
    ratio = response / inverse_dynamics
    shift = math.tan(math.pi * cutoff_hz * DT) / (math.pi * cutoff_hz * DT) - 1
    np.testing.assert_allclose(np.abs(ratio), 0.5, rtol=4 * shift)
    np.testing.assert_allclose(np.angle(ratio), -np.pi / 2, atol=4 * shift)


def test_lfo_matches_eq_25_at_low_frequency(table1):
    """Below a few hertz the discrete LFO is eq. (25).

    The bilinear map's frequency distortion tan(w T/2)/(w T/2) - 1 is about (w T)^2/12,
    1.3e-5 at 2 Hz and 1 ms.
    """
    obs = make_observer("lfo", table1, DT)
    frequencies = np.linspace(0.1, 2.0, 20)
    response = discrete_response(obs, DT, frequencies)[:, :2]
    expected = eq_25(table1, 2j * np.pi * frequencies[:, None])[:, 0, :]
    assert np.all(np.abs(response / expected - 1) <= 1e-4)


def test_lfo_equals_an_independent_tustin_filter(table1, regular):
    # Eq. (25) with s -> k (1 - z^-1)/(1 + z^-1), k = 2 / T, filtered with
    # scipy.signal.lfilter: a different realization of the same maths.
    _, angle, deformation, torque, _ = regular
    p = table1
    wc = 2 * np.pi * 50.0
    k = 2.0 / DT
    q_den = [1.0, 2 * wc, wc**2]
    motor = tustin(
        np.array([p.load_mass, p.load_damping, 0.0]) * wc**2 / p.transmission_ratio, q_den, k
    )
    spring = tustin(
        np.array(
            [p.load_mass + p.spring_mass, p.load_damping + p.spring_damping, p.spring_stiffness]
        )
        * wc**2,
        q_den,
        k,
    )
    expected = signal.lfilter(*motor, angle) + signal.lfilter(*spring, deformation)
    estimate = make_observer("lfo", p, DT).run(angle, deformation, torque)
    np.testing.assert_allclose(estimate, expected, rtol=0, atol=1e-6)


# -- the load force observer: behaviour on the thesis's simulation ------------------------


def q_minus_one_error(t, cutoff_hz=50.0):
    """Error of d_hat = Q d_l for d_l = A sin(w t) in steady state: Im((Q(jw) - 1) A e^{jwt})."""
    w, wc = 2 * np.pi * FORCE_HZ, 2 * np.pi * cutoff_hz
    q = wc**2 / ((1j * w) ** 2 + 2 * wc * 1j * w + wc**2)
    return np.imag((q - 1.0) * FORCE_AMPLITUDE * np.exp(1j * w * t))


def test_lfo_error_on_a_1_hz_force_is_what_1_minus_q_predicts(table1, quiet):
    """On exact readings the LFO's error on a 1 Hz force is what 1 - Q predicts.

    Exact readings: the LFO inverts the dynamics, so d_hat - d_l = (Q - 1) d_l,
    a ~2 N lag at 1 Hz.  Tolerance 5 % of it: the pre-warp shifts Q's phase by
    ~1 - kappa = 0.8 %, and the start-up transient (wc = 314/s) is gone after 0.5 s.
    """
    stamps, angle, deformation, torque, force = quiet
    t = stamps * 1e-9
    predicted = q_minus_one_error(t)
    error = make_observer("lfo", table1, DT).run(angle, deformation, torque) - force
    after = t > 0.5
    amplitude = np.abs(predicted).max()
    assert 1.9 < amplitude < 2.1
    assert np.abs(error - predicted)[after].max() < 0.05 * amplitude


def fit_sinusoids(t, values, frequencies):
    """Least-squares phasors X_f with values ~ c + sum Im(X_f e^{j 2 pi f t})."""
    columns = [np.ones_like(t)]
    for f in frequencies:
        columns += [np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)]
    design = np.column_stack(columns)
    coef, *_ = np.linalg.lstsq(design, values, rcond=None)
    residual = values - design @ coef
    return [coef[1 + 2 * i] + 1j * coef[2 + 2 * i] for i in range(len(frequencies))], residual


@pytest.mark.parametrize("drive", [False, True])
def test_lfo_thesis_differs_by_the_spring_part_dynamics(table1, drive, regular, quiet):
    """Lfo - lfo_thesis = Q(s) (Ms s^2 + Bs s) x_s.

    With x_s fitted as 1 Hz + 8 Hz sinusoids (after the 10 Hz mode's transient, e^{-4.1 t},
    has decayed) the difference is predicted to within the pre-warp's 1 - kappa^2 = 1.6 %
    (3 % allowed).  The 8 Hz drive, close to the 10 Hz mode, makes it large; without it it
    is small.
    """
    stamps, angle, deformation, torque, _ = regular if drive else quiet
    t = stamps * 1e-9
    difference = make_observer("lfo", table1, DT).run(angle, deformation, torque) - make_observer(
        "lfo_thesis", table1, DT
    ).run(angle, deformation, torque)
    late = t > 1.5
    phasors, residual = fit_sinusoids(t[late], deformation[late], [1.0, 8.0])
    assert np.abs(residual).max() < 1e-3 * np.abs(deformation[late]).max()
    wc = 2 * np.pi * 50.0
    predicted = np.zeros(late.sum())
    for f, phasor in zip([1.0, 8.0], phasors):
        s = 2j * np.pi * f
        q = wc**2 / (s * s + 2 * wc * s + wc**2)
        predicted += np.imag(
            q
            * (table1.spring_mass * s * s + table1.spring_damping * s)
            * phasor
            * np.exp(s * t[late])
        )
    amplitude = np.abs(difference[late]).max()
    assert np.abs(difference[late] - predicted).max() < 0.03 * amplitude + 5e-3
    if drive:
        assert amplitude > 3.0
    else:
        assert amplitude < 0.5


def test_lfo_ignores_the_torque(table1, regular, rng):
    _, angle, deformation, torque, _ = regular
    obs = make_observer("lfo", table1, DT)
    np.testing.assert_array_equal(
        obs.run(angle, deformation, torque),
        obs.run(angle, deformation, rng.normal(size=torque.size)),
    )


@pytest.mark.parametrize("cutoff_hz", [0.0, -5.0, math.nan, math.inf, "50"])
def test_lfo_refuses_bad_cutoffs(table1, cutoff_hz):
    with pytest.raises(ParameterError, match="parameter 'cutoff_hz' must be a frequency > 0 Hz"):
        load_force_observer(table1, DT, cutoff_hz=cutoff_hz)


@pytest.mark.parametrize("cutoff_hz, dt", [(500.0, 1e-3), (600.0, 1e-3), (60.0, 1e-2)])
def test_lfo_refuses_cutoffs_above_nyquist(table1, cutoff_hz, dt):
    with pytest.raises(ParameterError, match="parameter 'cutoff_hz' .* must be below the Nyquist"):
        load_force_observer(table1, dt, cutoff_hz=cutoff_hz)


# -- factory -----------------------------------------------------------------------


@pytest.mark.parametrize("kind", list(OBSERVER_KINDS))
def test_every_kind_is_built_by_name(table1, kind):
    obs = make_observer(kind, table1, 2e-3)
    assert obs.name == kind
    assert obs.dt == 2e-3


def test_unknown_kind_is_refused(table1):
    with pytest.raises(ParameterError, match="unknown observer 'kalmann'; choose one of kalman"):
        make_observer("kalmann", table1)


def test_params_must_be_actuator_params():
    with pytest.raises(ParameterError, match="params must be ActuatorParams .* got dict"):
        make_observer("lfo", {"load_mass": 27.0})


@pytest.mark.parametrize(
    "kind, setting",
    [
        ("lfo", "force_bandwidth_hz"),
        ("kalman", "cutoff_hz"),
        ("kalman_thesis", "force_bandwidth_hz"),
        ("smoother", "process_noise"),
    ],
)
def test_settings_of_another_kind_are_refused(table1, kind, setting):
    with pytest.raises(ParameterError, match=f"observer '{kind}': .*{setting}"):
        make_observer(kind, table1, **{setting: 1.0})


@pytest.mark.parametrize("kind", list(OBSERVER_KINDS))
@pytest.mark.parametrize("dt", [0.0, -1e-3, math.nan, "1e-3"])
def test_bad_dt_is_refused_by_name(table1, kind, dt):
    with pytest.raises(ParameterError, match="parameter 'dt'"):
        make_observer(kind, table1, dt)


@pytest.mark.parametrize("kind", STREAMING_KINDS)
@pytest.mark.parametrize("reset_after_s", [math.nan, -1.0])
def test_bad_reset_after_is_refused_by_name(table1, kind, reset_after_s):
    with pytest.raises(ParameterError, match="reset_after_s"):
        make_observer(kind, table1, DT, reset_after_s=reset_after_s)


# -- streaming equals batch ----------------------------------------------------------


@pytest.mark.parametrize("kind", STREAMING_KINDS)
def test_run_equals_a_loop_of_update(table1, regular, kind):
    _, angle, deformation, torque, _ = regular
    obs = make_observer(kind, table1, DT)
    batch = obs.run(angle, deformation, torque)
    obs.reset()
    streamed = [obs.update(a, x, u) for a, x, u in zip(angle, deformation, torque)]
    np.testing.assert_array_equal(streamed, batch)
    assert obs.estimate == batch[-1]


@pytest.mark.parametrize("kind", STREAMING_KINDS)
def test_chunked_streaming_equals_run(table1, regular, kind):
    stamps, angle, deformation, torque, _ = regular
    batch = make_observer(kind, table1, DT).run(angle, deformation, torque, stamps_ns=stamps)
    obs = make_observer(kind, table1, DT)
    edges = [0, 1, 17, 500, 1999, 3000]
    chunks = []
    for start, stop in zip(edges, edges[1:]):
        chunks.extend(
            obs.update(float(a), float(x), float(u), stamp_ns=int(s))
            for a, x, u, s in zip(
                angle[start:stop], deformation[start:stop], torque[start:stop], stamps[start:stop]
            )
        )
    np.testing.assert_array_equal(chunks, batch)


@pytest.mark.parametrize("kind", STREAMING_KINDS)
def test_update_continues_where_run_stopped(table1, regular, kind):
    _, angle, deformation, torque, _ = regular
    whole = make_observer(kind, table1, DT).run(angle, deformation, torque)
    obs = make_observer(kind, table1, DT)
    first = obs.run(angle[:1200], deformation[:1200], torque[:1200])
    rest = [obs.update(a, x, u) for a, x, u in zip(angle[1200:], deformation[1200:], torque[1200:])]
    np.testing.assert_array_equal(np.concatenate([first, rest]), whole)


@pytest.mark.parametrize("kind", STREAMING_KINDS)
@pytest.mark.parametrize("epoch_ns", [0, 1_718_000_000_123_456_789])
def test_regular_stamps_give_the_same_result_as_none(table1, regular, kind, epoch_ns):
    stamps, angle, deformation, torque, _ = regular
    obs = make_observer(kind, table1, DT)
    np.testing.assert_array_equal(
        obs.run(angle, deformation, torque, stamps_ns=stamps + epoch_ns),
        obs.run(angle, deformation, torque),
    )


# -- irregular sampling ---------------------------------------------------------------


@pytest.fixture(scope="module")
def with_drops(table1):
    """The case-B record with samples 1500 and 2200 lost.

    The torque is flat around each lost sample (tau_{k-1} = tau_k = tau_{k+1}), so whatever
    the observer assumes about the lost torque (held or interpolated) is the truth: it
    misses a measurement, not an input.
    """
    stamps = np.arange(3000, dtype=np.int64) * DT_NS
    torque = thesis_drive_torque(table1, stamps)
    dropped = [1500, 2200]
    for k in dropped:
        torque[k] = torque[k + 1] = torque[k - 1]
    states, force = ExactSampler(table1, FORCE_AMPLITUDE, FORCE_HZ).run(stamps, torque)
    keep = np.ones(stamps.size, bool)
    keep[dropped] = False
    return stamps, states, torque, force, keep


@pytest.mark.parametrize("kind", STREAMING_KINDS)
def test_a_dropped_sample_is_bridged(table1, with_drops, kind):
    # Tolerance: 5 % of the force amplitude, against the estimate from every sample.
    stamps, states, torque, force, keep = with_drops
    obs = make_observer(kind, table1, DT)
    complete = obs.run(states[:, 0], states[:, 1], torque, stamps_ns=stamps)
    gapped = obs.run(states[keep, 0], states[keep, 1], torque[keep], stamps_ns=stamps[keep])
    assert np.abs(gapped - complete[keep]).max() < 0.05 * FORCE_AMPLITUDE


@pytest.mark.parametrize("kind", STREAMING_KINDS)
def test_a_20_ms_gap_is_bridged(table1, quiet, kind):
    """A 20 ms gap in the no-drive record is bridged.

    19 samples lost in the no-drive record (torque zero, so only readings are
    missing): well below reset_after_s, so the gap is bridged.  The force moves
    by at most 2 pi f A 20 ms = 6 N meanwhile; 5 % of the amplitude allowed
    against the estimate from every sample.  The thesis's tuning trusts each
    reading so much that the two samples after the gap may be off by up to
    1.5 times that motion; from the third on, the same 5 % hold.
    """
    stamps, angle, deformation, torque, _ = quiet
    keep = np.ones(stamps.size, bool)
    keep[1501:1520] = False
    obs = make_observer(kind, table1, DT)
    complete = obs.run(angle, deformation, torque, stamps_ns=stamps)
    gapped = obs.run(angle[keep], deformation[keep], torque[keep], stamps_ns=stamps[keep])
    deviation = np.abs(gapped - complete[keep])
    after = slice(1501, 1503)
    if kind == "kalman_thesis":
        assert deviation[after].max() < 1.5 * 2 * np.pi * FORCE_HZ * FORCE_AMPLITUDE * 0.020
        deviation[after] = 0.0
    assert deviation.max() < 0.05 * FORCE_AMPLITUDE


def jittered_stamps() -> np.ndarray:
    """1 ms +- 50 us (uniform, whole microseconds), seeded."""
    rng = np.random.default_rng(42)
    nominal = np.arange(3000, dtype=np.int64) * DT_NS
    stamps = nominal + rng.integers(-50, 51, nominal.size) * 1000
    stamps[0] = 0
    return stamps


@pytest.mark.parametrize("kind", STREAMING_KINDS)
@pytest.mark.parametrize("drive", [False, True], ids=["no_drive", "drive"])
def test_jittered_stamps_are_used(table1, kind, drive):
    """Readings taken exactly at jittered stamps (the torque held between them).

    With the stamps, +-50 us jitter costs at most 5 % of the force amplitude over the
    regular-sampling error; ignoring the stamps is worse.
    """
    obs = make_observer(kind, table1, DT)
    regular = np.arange(3000, dtype=np.int64) * DT_NS
    angle, deformation, torque, force = exact_record(table1, regular, drive)
    regular_error = np.abs(obs.run(angle, deformation, torque) - force)[500:].max()
    stamps = jittered_stamps()
    angle, deformation, torque, force = exact_record(table1, stamps, drive)
    with_stamps = np.abs(obs.run(angle, deformation, torque, stamps_ns=stamps) - force)[500:].max()
    without = np.abs(obs.run(angle, deformation, torque) - force)[500:].max()
    assert with_stamps < regular_error + 0.05 * FORCE_AMPLITUDE
    assert with_stamps < without


@pytest.mark.parametrize("kind", STREAMING_KINDS)
def test_a_long_gap_restarts_the_observer(table1, regular, kind):
    stamps, angle, deformation, torque, _ = regular
    obs = make_observer(kind, table1, DT, reset_after_s=0.25)
    late = stamps.copy()
    late[1000:] += 300_000_000  # 0.3 s gap before sample 1000
    gapped = obs.run(angle, deformation, torque, stamps_ns=late)
    fresh = make_observer(kind, table1, DT).run(angle[1000:], deformation[1000:], torque[1000:])
    np.testing.assert_array_equal(gapped[1000:], fresh)
    # a shorter gap is bridged, not restarted
    late[1000:] -= 100_000_000  # 0.2 s < 0.25 s
    bridged = obs.run(angle, deformation, torque, stamps_ns=late)
    assert not np.array_equal(bridged[1000:1010], fresh[:10])


@pytest.mark.parametrize("kind", STREAMING_KINDS)
def test_starting_on_a_static_equilibrium_gives_the_static_force(table1, kind):
    """At rest with the motor holding: tau_m = -F/Nm, Ks x_s = F (eqs. 12-13).

    The observer starts "as if the sample had been held for ever", so its very first
    estimate, and every later one, must be F.  This is also what a restart after a long gap
    does in the middle of a push.
    """
    force = 20.0
    n = 300
    angle = np.full(n, 0.7)
    deformation = np.full(n, force / table1.spring_stiffness)
    torque = np.full(n, -force / table1.transmission_ratio)
    estimate = make_observer(kind, table1, DT).run(angle, deformation, torque)
    np.testing.assert_allclose(estimate, force, rtol=1e-6)


@pytest.mark.parametrize("kind", STREAMING_KINDS)
def test_stamps_closer_than_a_microsecond_do_not_crash(table1, kind):
    obs = make_observer(kind, table1, DT)
    obs.update(0.0, 0.0, 0.0, stamp_ns=0)
    try:
        value = obs.update(1e-6, 0.0, 0.0, stamp_ns=300)
    except SampleRejected:
        pass
    else:
        assert math.isfinite(value)


# -- rejected samples ------------------------------------------------------------------


@pytest.mark.parametrize("kind", STREAMING_KINDS)
@pytest.mark.parametrize(
    "bad",
    [
        (math.nan, 0.0, 0.0),
        (0.0, math.nan, 0.0),
        (0.0, 0.0, math.nan),
        (math.inf, 0.0, 0.0),
        (0.0, -math.inf, 0.0),
    ],
)
def test_non_finite_sample_is_rejected_and_leaves_the_state(table1, regular, kind, bad):
    stamps, angle, deformation, torque, _ = regular
    reference = make_observer(kind, table1, DT).run(angle[:600], deformation[:600], torque[:600])
    obs = make_observer(kind, table1, DT)
    obs.run(angle[:599], deformation[:599], torque[:599])
    before = obs.estimate
    with pytest.raises(SampleRejected, match="NaN or infinite") as info:
        obs.update(*bad)
    assert info.value.reason == "not_finite"
    assert obs.estimate == before
    assert obs.update(angle[599], deformation[599], torque[599]) == reference[599]


@pytest.mark.parametrize("kind", STREAMING_KINDS)
def test_rejection_of_the_first_sample(table1, kind):
    obs = make_observer(kind, table1, DT)
    with pytest.raises(SampleRejected):
        obs.update(math.nan, 0.0, 0.0, stamp_ns=0)
    assert math.isnan(obs.estimate)
    fresh = make_observer(kind, table1, DT)
    assert obs.update(0.1, 1e-5, 0.0, stamp_ns=5) == fresh.update(0.1, 1e-5, 0.0, stamp_ns=5)


@pytest.mark.parametrize("kind", STREAMING_KINDS)
@pytest.mark.parametrize(
    "offset_ns, reason",
    [(0, "duplicate_stamp"), (-1, "stamp_out_of_order"), (-DT_NS, "stamp_out_of_order")],
)
def test_bad_stamp_is_rejected_and_leaves_the_state(table1, regular, kind, offset_ns, reason):
    stamps, angle, deformation, torque, _ = regular
    reference = make_observer(kind, table1, DT).run(
        angle[:600], deformation[:600], torque[:600], stamps_ns=stamps[:600]
    )
    obs = make_observer(kind, table1, DT)
    obs.run(angle[:599], deformation[:599], torque[:599], stamps_ns=stamps[:599])
    with pytest.raises(SampleRejected, match="is not after the previous sample") as info:
        obs.update(
            angle[599] + 0.01, deformation[599], torque[599], stamp_ns=int(stamps[598] + offset_ns)
        )
    assert info.value.reason == reason
    assert (
        obs.update(angle[599], deformation[599], torque[599], stamp_ns=int(stamps[599]))
        == reference[599]
    )


def test_sample_rejected_is_an_rfsea_error():
    assert issubclass(SampleRejected, RfseaError)


# -- batch input errors -----------------------------------------------------------------


@pytest.mark.parametrize("kind", list(OBSERVER_KINDS))
def test_arrays_of_different_lengths_are_refused(table1, kind):
    obs = make_observer(kind, table1, DT)
    with pytest.raises(InputError, match=r"same length, got \[10, 9, 10\]"):
        obs.run(np.zeros(10), np.zeros(9), np.zeros(10))


@pytest.mark.parametrize("kind", list(OBSERVER_KINDS))
def test_two_dimensional_arrays_are_refused(table1, kind):
    obs = make_observer(kind, table1, DT)
    with pytest.raises(
        InputError, match=r"motor_torque must be one-dimensional, got shape \(5, 2\)"
    ):
        obs.run(np.zeros(5), np.zeros(5), np.zeros((5, 2)))


@pytest.mark.parametrize("kind", list(OBSERVER_KINDS))
@pytest.mark.parametrize("column", ["motor_angle", "spring_deformation", "motor_torque"])
def test_non_finite_values_in_arrays_are_refused(table1, kind, column):
    arrays = {name: np.zeros(10) for name in ("motor_angle", "spring_deformation", "motor_torque")}
    arrays[column][7] = math.nan
    obs = make_observer(kind, table1, DT)
    with pytest.raises(InputError, match=f"{column} has a NaN or infinite value at index 7"):
        obs.run(**arrays)


@pytest.mark.parametrize("kind", list(OBSERVER_KINDS))
@pytest.mark.parametrize("stamps", [[0, 1, 1, 3], [0, 2, 1, 3], [3, 2, 1, 0]])
def test_non_increasing_stamps_are_refused(table1, kind, stamps):
    obs = make_observer(kind, table1, DT)
    with pytest.raises(InputError, match="stamps_ns must increase; sample [12] is not after"):
        obs.run(np.zeros(4), np.zeros(4), np.zeros(4), stamps_ns=np.array(stamps) * DT_NS)


@pytest.mark.parametrize("kind", list(OBSERVER_KINDS))
@pytest.mark.parametrize("stamps", [np.arange(4) * 1e-3, np.arange(5) * DT_NS])
def test_stamps_must_be_integer_nanoseconds_one_per_sample(table1, kind, stamps):
    obs = make_observer(kind, table1, DT)
    with pytest.raises(InputError, match=r"stamps_ns must be integers \(ns\), one per sample"):
        obs.run(np.zeros(4), np.zeros(4), np.zeros(4), stamps_ns=stamps)


@pytest.mark.parametrize("kind", STREAMING_KINDS)
def test_a_clock_going_back_by_more_than_a_gap_restarts_instead_of_rejecting(table1, quiet, kind):
    # a bag played in a loop: the same record again, with its stamps starting over
    stamps, angle, deformation, torque, _ = quiet
    obs = make_observer(kind, table1, DT)
    first = obs.run(angle, deformation, torque, stamps_ns=stamps)
    again = [
        obs.update(a, x, t, stamp_ns=int(s))
        for a, x, t, s in zip(angle, deformation, torque, stamps)
    ]
    np.testing.assert_allclose(again, first, rtol=0, atol=1e-9)
    with pytest.raises(SampleRejected, match="not after"):
        obs.update(
            angle[-1], deformation[-1], torque[-1], stamp_ns=int(stamps[-1]) - 1_000_000
        )  # small step back
