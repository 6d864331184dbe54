"""Identification: the calibration excitation, the FRF estimate, the fit, its checks and refusals.

The references are independent of the code under test: a numpy FFT of the
excitation, scipy.signal's own ZOH discretization of the equations of motion
written out again (core_support), the true parameters of simulated stages,
and the exact scaling of every impedance with the torque scale.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from rfsea_core import ActuatorParams, SensorModel, simulate
from rfsea_core import identification as ident
from rfsea_core.command_guard import DriveLimits
from rfsea_core.errors import InputError, ParameterError
from rfsea_core.scenarios import CALIBRATION_TORQUE, SCENARIOS
from test.core.core_support import TABLE_1, equations_of_motion

DT = 1e-3
EXCITATION = ident.CalibrationExcitation(peak_torque=0.05)


def random_stage(rng: np.random.Generator) -> ActuatorParams:
    """Table 1 with each identified parameter scaled by U(0.6, 1.4), independently."""
    factors = rng.uniform(0.6, 1.4, len(ident.IDENTIFIED))
    return ActuatorParams().replace(
        **{name: TABLE_1[name] * k for name, k in zip(ident.IDENTIFIED, factors)}
    )


def calibration_run(params: ActuatorParams, duration_s: float = 14.0, *, quantize: bool = True):
    return simulate(
        params,
        int(round(duration_s / DT)),
        DT,
        motor_torque=CALIBRATION_TORQUE,
        substeps=1,
        sensors=SensorModel(quantize=quantize),
    )


def response_of(run, excitation=CALIBRATION_TORQUE):
    return ident.estimate_frequency_response(
        run.motor_torque,
        run.motor_angle,
        run.spring_deformation,
        DT,
        segment_s=excitation.period_s,
        settle_s=excitation.settle_s(),
    )


# --- the excitation -------------------------------------------------------------------------


def test_excitation_has_exactly_its_lines_with_equal_amplitudes_and_its_peak():
    period = int(round(EXCITATION.period_s / DT))
    t = EXCITATION.settle_s() + np.arange(period) * DT
    torque = EXCITATION(t)
    spectrum = np.fft.rfft(torque) / period * 2.0  # one-sided amplitude per bin
    frequencies = np.fft.rfftfreq(period, DT)
    excited = np.isin(np.round(frequencies, 9), np.round(EXCITATION.frequencies_hz, 9))
    assert excited.sum() == EXCITATION.frequencies_hz.size == 80  # 0.5 to 40 Hz every 0.5 Hz
    np.testing.assert_allclose(np.abs(spectrum[excited]), EXCITATION.line_amplitude, rtol=1e-9)
    assert np.max(np.abs(spectrum[~excited])) < 1e-12
    # the peak over a period, sampled 10 times finer than the record, is the peak asked for
    fine = EXCITATION(EXCITATION.settle_s() + np.arange(10 * period) * DT / 10)
    assert np.max(np.abs(fine)) == pytest.approx(EXCITATION.peak_torque, rel=1e-3)
    assert np.max(np.abs(fine)) <= EXCITATION.peak_torque * (1 + 1e-9)
    # Schroeder phases keep the crest factor low (a random-phase multisine is near 3 to 4)
    assert np.max(np.abs(torque)) / np.sqrt(np.mean(torque**2)) < 2.0


def test_excitation_is_periodic_after_its_fade_in_and_starts_at_zero():
    t = np.arange(30_000) * DT
    torque = EXCITATION(t)
    assert torque[0] == 0.0 and abs(torque[1]) < 1e-6
    shift = int(round(EXCITATION.period_s / DT))
    settled = t >= EXCITATION.fade_in_s
    np.testing.assert_allclose(
        torque[shift:][settled[:-shift]], torque[:-shift][settled[:-shift]], atol=1e-12
    )
    assert np.all(EXCITATION(np.array([-1.0, -0.1])) == 0.0)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"peak_torque": 0.0}, "peak_torque"),
        ({"period_s": -1.0}, "period_s"),
        ({"min_frequency_hz": 0.1}, "min_frequency_hz .* must be at least 1 / period_s"),
        ({"min_frequency_hz": 10.0, "max_frequency_hz": 10.5}, "at least 3 frequency lines"),
        ({"fade_in_s": math.nan}, "fade_in_s"),
    ],
)
def test_excitation_refuses_bad_settings(changes, message):
    with pytest.raises(ParameterError, match=message):
        ident.CalibrationExcitation(**changes)


def test_calibration_excitation_keeps_torque_and_travel_within_the_drive_and_stops():
    params = ActuatorParams()
    limits = DriveLimits()
    max_torque = limits.max_torque(params.torque_constant)
    wide = ident.calibration_excitation(params, max_torque, limits.travel_limit)
    assert wide.peak_torque == pytest.approx(0.8 * max_torque)
    # a short travel lowers the amplitude; simulated, the load stays within it either way
    travel = 0.004
    narrow = ident.calibration_excitation(params, max_torque, travel)
    assert narrow.peak_torque < wide.peak_torque
    run = simulate(
        params, 20_000, DT, motor_torque=narrow, substeps=1, sensors=SensorModel(quantize=False)
    )
    load = run.states[:, 1] + run.states[:, 0] / params.transmission_ratio
    assert np.max(np.abs(load - load[0])) < travel
    with pytest.raises(ParameterError, match="torque_fraction"):
        ident.calibration_excitation(params, max_torque, 0.1, torque_fraction=1.5)


def test_predicted_travel_matches_the_simulated_steady_state():
    params = ActuatorParams()
    run = simulate(
        params, 12_000, DT, motor_torque=EXCITATION, substeps=1, sensors=SensorModel(quantize=False)
    )
    load = run.states[:, 1] + run.states[:, 0] / params.transmission_ratio
    last_periods = load[-4000:]
    simulated = float(np.ptp(last_periods))
    assert ident.predicted_travel(params, EXCITATION, margin=1.0) == pytest.approx(
        simulated, rel=0.03
    )


def test_calibration_scenario_is_the_excitation_load_free():
    sc = SCENARIOS["calibration"]
    assert sc.duration_s <= 30.0
    run = sc.with_duration(4.0).run(ActuatorParams())
    np.testing.assert_array_equal(run.external_force, 0.0)
    np.testing.assert_allclose(run.motor_torque, CALIBRATION_TORQUE(run.times), atol=1e-15)
    limit = DriveLimits().max_torque(ActuatorParams().torque_constant)
    assert np.max(np.abs(run.motor_torque)) <= 0.8 * limit * (1 + 1e-9)
    with pytest.raises(ParameterError, match="duration must be > 0 s"):
        sc.with_duration(0.0)


# --- the sampled model and the FRF estimate -------------------------------------------------


def independent_sampled_response(params: ActuatorParams, f: np.ndarray) -> tuple:
    """theta_m/tau_m, x_s/tau_m: C (zI - Ad)^-1 Bd, scipy.signal.cont2discrete of M, C, K."""
    mass, damping, stiffness, inputs = equations_of_motion(params)
    inv = np.linalg.inv(mass)
    a = np.block([[np.zeros((2, 2)), np.eye(2)], [-inv @ stiffness, -inv @ damping]])
    b = np.vstack([np.zeros((2, 1)), inv @ inputs[:, :1]])
    c = np.hstack([np.eye(2), np.zeros((2, 2))])
    ad, bd, _, _, _ = signal.cont2discrete((a, b, c, np.zeros((2, 1))), DT, method="zoh")
    z = np.exp(2j * np.pi * f * DT)
    states = np.array([np.linalg.solve(zk * np.eye(4) - ad, bd[:, 0]) for zk in z])
    return states[:, 0], states[:, 1]


def test_sampled_response_is_the_zoh_discretization_of_the_equations_of_motion(rng):
    f = np.geomspace(0.3, 200.0, 40)
    for params in (ActuatorParams(), random_stage(rng)):
        motor, spring = ident.sampled_response(params, f, DT)
        ref_motor, ref_spring = independent_sampled_response(params, f)
        np.testing.assert_allclose(motor, ref_motor, rtol=1e-7)
        np.testing.assert_allclose(spring, ref_spring, rtol=1e-7)


def test_frf_of_an_exact_record_is_the_sampled_model():
    params = ActuatorParams()
    run = calibration_run(params, 12.0, quantize=False)
    response = response_of(run)
    assert response.segments == 4 and response.frequencies_hz.size == 80
    motor, spring = ident.sampled_response(params, response.frequencies_hz, DT)
    np.testing.assert_allclose(response.motor_angle_per_torque, motor, rtol=1e-5)
    np.testing.assert_allclose(response.spring_deformation_per_torque, spring, rtol=1e-4)
    assert np.all(response.motor_angle_coherence > 0.999999)


# --- the fit --------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [3, 17])
def test_fit_finds_random_stages_within_the_targets_and_its_uncertainty(seed):
    true = random_stage(np.random.default_rng(seed))
    result = ident.fit_parameters(response_of(calibration_run(true)), ActuatorParams())
    for name in ident.IDENTIFIED:
        value, expected = getattr(result.params, name), getattr(true, name)
        target = 0.02 if name in ("spring_stiffness", "load_mass") else 0.05
        assert value == pytest.approx(expected, rel=target), name
        assert abs(value - expected) <= 4.0 * result.std[name], name
        assert 0.0 < result.std[name] < 0.02 * value, name
    for name in ("transmission_ratio", "torque_constant", "motor_angle_quantum"):
        assert getattr(result.params, name) == getattr(true, name)
    assert result.fixed == () and result.residual_rms < 3.0


def test_fixed_parameters_stay_and_the_rest_is_still_found(rng):
    true = random_stage(rng)
    response = response_of(calibration_run(true))
    result = ident.fit_parameters(
        response, ActuatorParams(), {"load_mass": true.load_mass, "spring_stiffness": 1e5}
    )
    assert result.params.load_mass == true.load_mass and result.std["load_mass"] == 0.0
    assert result.params.spring_stiffness == 1e5 and result.fixed == (
        "load_mass",
        "spring_stiffness",
    )
    exact = ident.fit_parameters(response, ActuatorParams(), {"load_mass": true.load_mass})
    assert exact.params.motor_inertia == pytest.approx(true.motor_inertia, rel=0.01)


def test_a_wrong_torque_scale_scales_every_value_by_the_same_factor():
    # the effort is Kt times current: with Kt off by k, every impedance the fit sees is off by k
    true = ActuatorParams()
    run = calibration_run(true, 14.0)
    base = ident.fit_parameters(response_of(run), true)
    k = 1.3
    scaled = ident.estimate_frequency_response(
        k * run.motor_torque,
        run.motor_angle,
        run.spring_deformation,
        DT,
        segment_s=CALIBRATION_TORQUE.period_s,
        settle_s=CALIBRATION_TORQUE.settle_s(),
    )
    wrong = ident.fit_parameters(scaled, true)
    for name in ident.IDENTIFIED:
        assert getattr(wrong.params, name) == pytest.approx(
            k * getattr(base.params, name), rel=1e-4
        )


@pytest.mark.parametrize(
    ("fixed", "message"),
    [
        ({"transmission_ratio": 7000.0}, "cannot fix 'transmission_ratio'"),
        ({"load_mass": -1.0}, "load_mass"),
        ({name: 1.0 for name in ident.IDENTIFIED}, "every identified parameter is fixed"),
    ],
)
def test_fit_refuses_bad_fixed_parameters(fixed, message):
    response = response_of(calibration_run(ActuatorParams(), 11.0, quantize=False))
    with pytest.raises(ParameterError, match=message):
        ident.fit_parameters(response, ActuatorParams(), fixed)


def test_time_domain_check_tells_the_true_model_from_table_1(rng):
    true = random_stage(rng)
    run = calibration_run(true, 12.0, quantize=False)
    arguments = (run.motor_torque, run.motor_angle, run.spring_deformation, DT)
    exact = ident.time_domain_check(true, *arguments)
    assert exact.motor_angle_fit > 99.99 and exact.spring_deformation_fit > 99.99
    off = ident.time_domain_check(ActuatorParams(), *arguments)
    assert off.spring_deformation_fit < exact.spring_deformation_fit - 5.0


# --- refusals -------------------------------------------------------------------------------


def test_too_short_a_record_is_refused():
    run = calibration_run(ActuatorParams(), 9.0)
    with pytest.raises(InputError, match=r"record too short: 9\.0 s.*record at least 11 s"):
        response_of(run)


def test_too_little_excitation_is_refused():
    weak = ident.CalibrationExcitation(peak_torque=2e-5)
    run = simulate(ActuatorParams(), 14_000, DT, motor_torque=weak, substeps=1)
    response = response_of(run, weak)
    with pytest.raises(InputError, match="too little excitation: the spring deformation .* raise"):
        ident.check_coherence(response)


def test_a_constant_torque_is_refused():
    n = 14_000
    with pytest.raises(InputError, match="motor torque is constant"):
        ident.estimate_frequency_response(np.full(n, 0.01), np.zeros(n), np.zeros(n), DT)


def test_clipped_torque_is_refused():
    params = ActuatorParams()
    torque = np.clip(CALIBRATION_TORQUE(np.arange(14_000) * DT), -0.03, 0.03)
    run = simulate(params, torque.size, DT, motor_torque=torque, substeps=1)
    with pytest.raises(InputError, match="motor torque is clipped: .* lower the excitation"):
        ident.check_calibration_record(
            run.motor_torque,
            run.motor_angle,
            run.spring_deformation,
            params.transmission_ratio,
            travel_m=0.1,
        )
    unclipped = calibration_run(params, 14.0)
    ident.check_calibration_record(
        unclipped.motor_torque,
        unclipped.motor_angle,
        unclipped.spring_deformation,
        params.transmission_ratio,
        travel_m=0.1,
    )
    with pytest.raises(InputError, match="reached the drive's limit"):
        ident.check_calibration_record(
            unclipped.motor_torque,
            unclipped.motor_angle,
            unclipped.spring_deformation,
            params.transmission_ratio,
            travel_m=0.1,
            torque_limit=float(np.max(np.abs(unclipped.motor_torque))),
        )


def test_a_travel_hit_is_refused():
    params = ActuatorParams()
    run = calibration_run(params, 12.0)
    load = run.spring_deformation + run.motor_angle / params.transmission_ratio
    excursion = float(np.max(np.abs(load - load[0])))
    ident.check_calibration_record(
        run.motor_torque,
        run.motor_angle,
        run.spring_deformation,
        params.transmission_ratio,
        travel_m=1.1 * excursion,
    )
    with pytest.raises(InputError, match="at the end of its travel.*lower the excitation"):
        ident.check_calibration_record(
            run.motor_torque,
            run.motor_angle,
            run.spring_deformation,
            params.transmission_ratio,
            travel_m=excursion,
        )


def test_mismatched_signals_are_refused():
    with pytest.raises(InputError, match="1-D arrays of one length"):
        ident.estimate_frequency_response(np.zeros(10), np.zeros(11), np.zeros(10), DT)


# --- observer tuning ------------------------------------------------------------------------


def test_tuning_picks_the_least_error_of_the_curve_and_refuses_a_load_free_run():
    params = ActuatorParams()
    run = SCENARIOS["thesis_drive"].with_duration(2.0).run(params, DT, seed=1)
    bandwidths = [5.0, 20.0, 80.0]
    curve = ident.tune_force_bandwidth(
        params,
        run.motor_angle,
        run.spring_deformation,
        run.motor_torque,
        run.load_cell,
        DT,
        bandwidths_hz=bandwidths,
    )
    from rfsea_core.evaluation import rms_error
    from rfsea_core.factory import make_observer

    for bandwidth, error in zip(bandwidths, curve.rms_error):
        estimate = make_observer("kalman", params, DT, force_bandwidth_hz=bandwidth).run(
            run.motor_angle, run.spring_deformation, run.motor_torque
        )
        assert error == pytest.approx(rms_error(estimate, run.external_force, DT), rel=1e-12)
    assert curve.best_rms == min(curve.rms_error)
    assert curve.best_hz == bandwidths[int(np.argmin(curve.rms_error))]
    calibration = calibration_run(params, 2.0)
    with pytest.raises(InputError, match="load cell reads no force"):
        ident.tune_force_bandwidth(
            params,
            calibration.motor_angle,
            calibration.spring_deformation,
            calibration.motor_torque,
            calibration.load_cell,
            DT,
        )


# --- records that are not the calibration's multisine -----------------------------------------

#: A stage off Table 1 by up to 30 %, each parameter its own way.
OFF_STAGE = ActuatorParams().replace(
    **{
        name: TABLE_1[name] * k
        for name, k in zip(ident.IDENTIFIED, (1.25, 0.75, 1.3, 0.8, 0.72, 1.2, 0.78))
    }
)


def prbs(duration_s: float, amplitude: float = 0.03, hold_s: float = 0.01, seed: int = 4):
    """A pseudo-random binary torque held over ``hold_s`` (flat spectrum up to ~1 / (2 hold))."""
    rng = np.random.default_rng(seed)
    n, hold = int(round(duration_s / DT)), int(round(hold_s / DT))
    return amplitude * np.repeat(rng.choice([-1.0, 1.0], n // hold + 1), hold)[:n]


def driven(params: ActuatorParams, torque, quantize: bool = True):
    torque = np.asarray(torque)
    return simulate(
        params,
        torque.size,
        DT,
        motor_torque=torque,
        substeps=1,
        sensors=SensorModel(quantize=quantize),
        seed=7,
    )


def identify(run, **options):
    return ident.identify_record(
        run.motor_torque, run.motor_angle, run.spring_deformation, DT, ActuatorParams(), **options
    )


def test_the_fast_simulation_is_the_plants():
    """simulate_encoders against the plant simulator (matrix exponential, state by state)."""
    torque = prbs(5.0)
    run = driven(OFF_STAGE, torque, quantize=False)
    theta, xs = ident.simulate_encoders(OFF_STAGE, torque, DT)
    np.testing.assert_allclose(theta, run.motor_angle, rtol=0, atol=1e-9 * np.ptp(theta))
    np.testing.assert_allclose(xs, run.spring_deformation, rtol=0, atol=1e-9 * np.ptp(xs))


def test_windowed_estimates_of_an_exact_record_are_near_the_sampled_model():
    """Away from the spring mode (where the window smears it) and the lowest bins, near the model.

    Windowed estimates of a non-periodic record leak (hence the time-domain
    fit after them): a few per cent per line, unbiased on the median.
    """
    run = driven(OFF_STAGE, prbs(30.0), quantize=False)
    response = ident.windowed_frequency_response(
        run.motor_torque, run.motor_angle, run.spring_deformation, DT
    )
    f = response.frequencies_hz
    motor, spring = ident.sampled_response(OFF_STAGE, f, DT)
    away = (np.abs(f - ident.spring_mode_hz(OFF_STAGE)) > 3.0) & (f > 1.0) & (f < 40.0)
    assert np.count_nonzero(away) > 100
    for measured, model in (
        (response.motor_angle_per_torque, motor),
        (response.spring_deformation_per_torque, spring),
    ):
        error = np.abs(measured[away] / model[away] - 1.0)
        assert np.median(error) < 0.02 and np.max(error) < 0.2


def test_a_prbs_record_is_identified_by_the_time_domain_fit_within_its_uncertainty():
    run = driven(OFF_STAGE, prbs(20.0))
    found = identify(run)
    assert found.period_s is None and found.result.method == "time-domain fit"
    for name in ident.IDENTIFIED:
        value, true = getattr(found.result.params, name), getattr(OFF_STAGE, name)
        assert value == pytest.approx(true, rel=0.01), name
        assert abs(value - true) <= 4.0 * found.result.std[name], name
    # the residual is the encoders' quantization: about 1 in units of it
    assert 0.8 < found.result.residual_rms < 1.3


def test_a_log_chirp_is_identified():
    t = np.arange(30_000) * DT
    run = driven(OFF_STAGE, 0.05 * signal.chirp(t, 0.5, 30.0, 40.0, method="logarithmic"))
    found = identify(run)
    assert found.period_s is None
    for name in ident.IDENTIFIED:
        assert getattr(found.result.params, name) == pytest.approx(
            getattr(OFF_STAGE, name), rel=0.01
        ), name


def test_a_multisine_of_another_period_is_found_periodic_and_fitted_as_one():
    excitation = ident.CalibrationExcitation(peak_torque=0.05, period_s=3.0)
    run = driven(OFF_STAGE, excitation(np.arange(16_000) * DT))
    assert ident.detect_period(run.motor_torque, DT) == pytest.approx(3.0)
    assert not ident.is_periodic(run.motor_torque, DT, 2.0, 3.0)
    found = identify(run)  # told nothing: the default period is 2 s
    assert found.period_s == pytest.approx(3.0) and found.result.method == "frequency responses"
    for name in ident.IDENTIFIED:
        target = 0.02 if name in ("load_mass", "spring_stiffness") else 0.05
        assert getattr(found.result.params, name) == pytest.approx(
            getattr(OFF_STAGE, name), rel=target
        ), name


def test_a_record_of_one_sine_is_refused_naming_the_bands_it_lacks():
    """The thesis's 8 Hz drive (an ordinary experiment): periodic, but one line."""
    t = np.arange(20_000) * DT
    run = driven(OFF_STAGE, 0.02 * np.sin(2 * math.pi * 8.0 * t))
    with pytest.raises(InputError) as refused:
        identify(run)
    text = str(refused.value)
    assert text.startswith("too little excitation")
    assert "excites nothing in 0.5-" in text and "(below the spring mode)" in text
    assert "excites only 8 Hz in" in text and "(above the spring mode)" in text


def test_a_broadband_record_buried_in_quantization_is_refused_naming_the_response():
    """Torque so small that the spring encoder barely moves: its response is what is missing."""
    run = driven(OFF_STAGE, prbs(20.0, amplitude=3e-5))
    with pytest.raises(InputError, match="too little excitation") as refused:
        identify(run)
    assert "the spring deformation (best coherence" in str(refused.value)
    assert "excites nothing" not in str(refused.value)


def test_a_sine_whose_period_is_whole_samples_is_not_clipped():
    t = np.arange(10_000) * DT
    torque = 0.02 * np.sin(2 * math.pi * 8.0 * t)  # the same peak sample every 125 samples
    ident.check_calibration_record(torque, np.zeros_like(t), np.zeros_like(t), 7854.0, travel_m=0.1)
    with pytest.raises(InputError, match="clipped"):
        ident.check_calibration_record(
            np.clip(torque, -0.015, 0.015), np.zeros_like(t), np.zeros_like(t), 7854.0, travel_m=0.1
        )
