"""Kalman observers (eqs. 27-48 and the one-knob design) and the RTS smoother."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from scipy import integrate, linalg

from rfsea_core import (
    ActuatorParams,
    KalmanDesign,
    ParameterError,
    RfseaError,
    RtsSmoother,
    kalman_observer,
    make_observer,
    thesis_kalman_observer,
)
from rfsea_core.kalman import (
    FORCE_MODEL_ORDER,
    THESIS_MEASUREMENT_NOISE,
    THESIS_PROCESS_NOISE,
    bandwidth_process_noise,
    encoder_measurement_variance,
)
from rfsea_core.plant import quantize
from rfsea_core.scenarios import scenario
from test.core.core_support import first_order_form

DT = 1e-3


@pytest.fixture(scope="module")
def table1():
    return ActuatorParams()


@pytest.fixture(scope="module")
def drive_quantized(table1):
    return scenario("thesis_drive").run(table1, quantize=True)


@pytest.fixture(scope="module")
def drive_exact(table1):
    return scenario("thesis_drive").run(table1, quantize=False)


def designs(p):
    return {
        "kalman": kalman_observer(p, DT),
        "kalman_irw": kalman_observer(p, DT, force_model="integrated_random_walk"),
        "kalman_constant": kalman_observer(p, DT, force_model="constant"),
        "kalman_thesis": thesis_kalman_observer(p, DT),
    }


DESIGN_NAMES = ["kalman", "kalman_irw", "kalman_constant", "kalman_thesis"]


@pytest.fixture(scope="module")
def observers(table1):
    return designs(table1)


def riccati_by_iteration(ad, c, qd, r, steps=20000):
    """Prior covariance of the discrete Riccati recursion, iterated to its fixed point."""
    prior = qd + np.eye(ad.shape[0])
    for _ in range(steps):
        gain = prior @ c.T @ np.linalg.inv(c @ prior @ c.T + r)
        nxt = ad @ (prior - gain @ c @ prior) @ ad.T + qd
        nxt = 0.5 * (nxt + nxt.T)
        if np.abs(nxt - prior).max() <= 1e-14 * np.abs(prior).max():
            return nxt
        prior = nxt
    raise AssertionError("Riccati iteration did not converge")


# -- the design ---------------------------------------------------------------------


@pytest.mark.parametrize("name", DESIGN_NAMES)
def test_gain_solves_the_discrete_riccati_equation(observers, name):
    obs = observers[name]
    ad, _, qd = obs.design.discrete_scaled(DT)
    _, _, c, _, r = obs.design.continuous_scaled()
    prior, gain = obs.steady.prior, obs.steady.gain
    np.testing.assert_allclose(
        gain,
        prior @ c.T @ np.linalg.inv(c @ prior @ c.T + r),
        rtol=1e-9,
        atol=1e-12 * np.abs(gain).max(),
    )
    residual = ad @ (prior - gain @ c @ prior) @ ad.T + qd - prior
    assert np.abs(residual).max() <= 1e-9 * np.abs(prior).max()
    # the fixed point of the plain recursion is the same (stabilizing) solution
    iterated = riccati_by_iteration(ad, c, qd, r)
    iterated_gain = iterated @ c.T @ np.linalg.inv(c @ iterated @ c.T + r)
    np.testing.assert_allclose(gain, iterated_gain, rtol=1e-6, atol=1e-9 * np.abs(gain).max())


@pytest.mark.parametrize("name", DESIGN_NAMES)
def test_covariances_are_symmetric_positive_definite(observers, name):
    steady = observers[name].steady
    for covariance in (steady.prior, steady.posterior):
        np.testing.assert_array_equal(covariance, covariance.T)
        assert np.all(np.linalg.eigvalsh(covariance) > 0.0)
    # a measurement never adds uncertainty: prior - posterior is PSD
    shrink = np.linalg.eigvalsh(steady.prior - steady.posterior)
    assert shrink.min() >= -1e-9 * np.abs(steady.prior).max()


@pytest.mark.parametrize("name", DESIGN_NAMES)
def test_closed_loop_is_stable(observers, name):
    obs = observers[name]
    ad, _, _ = obs.design.discrete_scaled(DT)
    c = obs.design.continuous_scaled()[2]
    closed = (np.eye(ad.shape[0]) - obs.steady.gain @ c) @ ad
    assert max(abs(np.linalg.eigvals(closed))) < 1.0


@pytest.mark.parametrize("name", DESIGN_NAMES)
def test_force_std_is_the_posterior_force_entry(observers, name):
    obs = observers[name]
    assert obs.force_std == pytest.approx(math.sqrt(obs.steady.posterior[4, 4]), rel=1e-15)
    assert obs.design.scales[4] == 1.0  # the force state is in newtons


@pytest.mark.parametrize("name", DESIGN_NAMES)
def test_scaled_model_is_the_physical_model_in_force_units(table1, observers, name):
    """The scaled model is the physical model in force units.

    A_scaled = S A S^-1 with A the mechanics of eqs. (12)-(13) driven by the
    force state and the force chain d_l' = d1, d1' = d2 ..., and S the scales
    (theta_m Ks/Nm, x_s Ks, velocities / (2 pi 10 Hz), force derivatives likewise).
    """
    design = observers[name].design
    n = design.n_states
    end = design.force_end  # past it, the motor-side disturbance torque (scaled by Nm)
    mech_a, mech_b = first_order_form(table1)
    a = np.zeros((n, n))
    a[:4, :4] = mech_a
    a[:4, 4] = mech_b[:, 1]
    for i in range(4, end - 1):
        a[i, i + 1] = 1.0
    a[:4, end:] = mech_b[:, :1]  # the disturbance acts on the motor as the torque does
    w = 2 * np.pi * 10.0
    ks, nm = table1.spring_stiffness, table1.transmission_ratio
    scales = np.array(
        [ks / nm, ks, ks / nm / w, ks / w] + [w**-i for i in range(end - 4)] + [nm] * (n - end)
    )
    np.testing.assert_allclose(design.scales, scales, rtol=1e-15)
    a_scaled, b_scaled, c, q, r = design.continuous_scaled()
    expected = np.diag(scales) @ a @ np.diag(1 / scales)
    np.testing.assert_allclose(a_scaled, expected, rtol=1e-10, atol=1e-10 * np.abs(expected).max())
    np.testing.assert_allclose(
        b_scaled[:, 0],
        scales * np.concatenate([mech_b[:, 0], np.zeros(n - 4)]),
        rtol=1e-10,
        atol=1e-12,
    )
    np.testing.assert_array_equal(c, np.eye(2, n))
    densities = list(design.process_noise_density)
    densities += [design.motor_disturbance_density] * (n - end)
    np.testing.assert_allclose(np.diag(q), np.array(densities) * scales**2, rtol=1e-15)
    np.testing.assert_allclose(
        np.diag(r),
        np.maximum(np.array(design.measurement_variance) * scales[:2] ** 2, 1e-6),
        rtol=1e-15,
    )


@pytest.mark.parametrize("name", ["kalman", "kalman_thesis"])
def test_discrete_transition_is_the_matrix_exponential(observers, name):
    design = observers[name].design
    a = design.continuous_scaled()[0]
    for interval in (DT, 0.1):
        np.testing.assert_allclose(
            design.discrete_scaled(interval)[0], linalg.expm(a * interval), rtol=1e-10, atol=1e-12
        )


@pytest.mark.parametrize("name", ["kalman", "kalman_thesis"])
def test_discrete_input_is_the_zoh_integral(observers, name):
    design = observers[name].design
    a, b, _, _, _ = design.continuous_scaled()
    bd = design.discrete_scaled(DT)[1]
    bd_quad, _ = integrate.quad_vec(
        lambda t: linalg.expm(a * t) @ b, 0.0, DT, epsabs=0, epsrel=1e-12
    )
    np.testing.assert_allclose(bd, bd_quad, rtol=1e-9, atol=1e-12 * np.abs(bd).max())


@pytest.mark.parametrize("name", ["kalman", "kalman_thesis"])
def test_discrete_process_noise_is_the_van_loan_integral(observers, name):
    # Qd = int_0^dt e^{A t} Qc e^{A^T t} dt, by quadrature.
    design = observers[name].design
    a, _, _, q, _ = design.continuous_scaled()
    qd = design.discrete_scaled(DT)[2]
    qd_quad, _ = integrate.quad_vec(
        lambda t: linalg.expm(a * t) @ q @ linalg.expm(a * t).T, 0.0, DT, epsabs=0, epsrel=1e-12
    )
    np.testing.assert_allclose(qd, qd_quad, rtol=1e-8, atol=1e-10 * np.abs(qd).max())


# -- the filter against filterpy --------------------------------------------------------


def start_prior(obs, angle, deformation):
    """What the observer starts from (its documented prior).

    Measured positions, at rest, the force equal to the spring force; the design's initial
    covariance.
    """
    design = obs.design
    x = np.zeros(design.n_states)
    x[0], x[1] = angle * design.scales[0], deformation * design.scales[1]
    x[4] = design.params.spring_stiffness * deformation
    return x, design.initial_covariance(100.0)


def filterpy_estimates(obs, sim, settle=False):
    """Filterpy's KalmanFilter on the same scaled model, started from the observer's prior."""
    design = obs.design
    n = design.n_states
    ad, bd, qd = design.discrete_scaled(DT)
    model = design.continuous_scaled()
    kf = KalmanFilter(dim_x=n, dim_z=2, dim_u=1)
    kf.F, kf.B, kf.H, kf.Q, kf.R = ad, bd, model.C, qd, model.R
    x0, p0 = start_prior(obs, sim.motor_angle[0], sim.spring_deformation[0])
    kf.x, kf.P = x0[:, None], p0
    readings = np.column_stack([sim.motor_angle, sim.spring_deformation]) * design.scales[:2]
    reference = np.empty(readings.shape[0])
    reference[0] = x0[4]
    for k in range(1, readings.shape[0]):
        kf.predict(u=np.array([[sim.motor_torque[k - 1]]]))
        kf.update(readings[k][:, None])
        reference[k] = kf.x[4, 0]
    return reference, kf


@pytest.mark.parametrize("name", ["kalman", "kalman_thesis"])
def test_observer_with_its_full_covariance_is_filterpys_kalman_filter(
    table1, drive_quantized, name
):
    """Never settling (full covariance at every step), the observer is the textbook Kalman filter.

    Filterpy's, on the same scaled model, from the same prior, agrees to rounding on the
    quantized case-B record, and its gain converges to the steady one.
    """
    # the default without its disturbance fit (a nonlinear known input): the linear filter
    extra = {"friction_adaptation_s": 0.0} if name == "kalman" else {}
    build = kalman_observer if name == "kalman" else thesis_kalman_observer
    obs = build(table1, DT, settled_tolerance=0.0, **extra)
    sim = drive_quantized
    reference, kf = filterpy_estimates(obs, sim)
    np.testing.assert_allclose(kf.K, obs.steady.gain, rtol=1e-6, atol=1e-8 * np.abs(kf.K).max())
    record = obs.run_detailed(sim.motor_angle, sim.spring_deformation, sim.motor_torque)
    assert record.accepted.all()
    np.testing.assert_allclose(record.force, reference, rtol=0, atol=1e-6 * np.abs(reference).max())
    np.testing.assert_allclose(record.std[-1], math.sqrt(kf.P[4, 4]), rtol=1e-6)


def test_the_fast_path_takes_over_once_the_covariance_has_settled(table1, drive_quantized):
    """With the default tolerance the observer switches to the steady-state filter.

    It switches when every variance is within 1 % of its steady value; the estimates then
    differ from the full filter's by far less than the estimate's own spread
    (force_std ~ 0.6 N).
    """
    sim = drive_quantized
    args = (sim.motor_angle, sim.spring_deformation, sim.motor_torque)
    exact = kalman_observer(table1, DT, settled_tolerance=0.0).run(*args)
    fast = kalman_observer(table1, DT)
    estimate = fast.run(*args)
    assert fast.health.settled
    assert np.abs(estimate - exact).max() < 0.05 * fast.force_std
    assert not np.array_equal(estimate, exact)  # it did switch


def test_state_is_the_posterior_in_si_units(observers, drive_quantized):
    obs = observers["kalman"]
    sim = drive_quantized
    estimate = obs.run(sim.motor_angle, sim.spring_deformation, sim.motor_torque)
    state = obs.state()
    assert state.shape == (7,)
    assert state[4] == estimate[-1]
    assert state[0] == pytest.approx(sim.motor_angle[-1], abs=table1_quantum(obs, 0))
    assert state[1] == pytest.approx(sim.spring_deformation[-1], abs=table1_quantum(obs, 1))


def table1_quantum(obs, index):
    p = obs.design.params
    return (p.motor_angle_quantum, p.spring_deformation_quantum)[index]


def test_state_before_the_first_sample_is_an_error(table1):
    with pytest.raises(RfseaError, match="no state before its first sample"):
        kalman_observer(table1, DT).state()


def test_force_std_is_the_error_of_the_filter_on_its_own_model(observers):
    """force_std is the spread of the filter's error on its own model (Monte-Carlo).

    Monte-Carlo: draw states and readings from the design's discrete model
    (process noise Qd, measurement noise R) and compare the filter's error
    spread with force_std.  Ten records of 3 s (the model's quadruple
    integral of white noise drifts to impossible positions over longer
    records), the first second of each left out: 20000 errors with a
    ~10-sample correlation, the sample std good to ~1.5 %, 8 % allowed.
    """
    obs = observers["kalman"]
    design = obs.design
    ad, bd, qd = design.discrete_scaled(DT)
    model = design.continuous_scaled()
    rng = np.random.default_rng(123)
    n_samples, n = 3000, design.n_states
    errors = []
    for _ in range(10):
        process = rng.multivariate_normal(np.zeros(n), qd, size=n_samples, method="eigh")
        measurement = rng.normal(size=(n_samples, 2)) * np.sqrt(np.diag(model.R))
        torque = 0.005 * np.sin(2 * np.pi * 3.0 * np.arange(n_samples) * DT)
        x = np.zeros(n)
        truth = np.empty(n_samples)
        readings = np.empty((n_samples, 2))
        for k in range(n_samples):
            truth[k], readings[k] = x[4], model.C @ x + measurement[k]
            x = ad @ x + bd[:, 0] * torque[k] + process[k]
        record = obs.run_detailed(
            readings[:, 0] / design.scales[0], readings[:, 1] / design.scales[1], torque
        )
        assert record.accepted.all()
        errors.append((record.force - truth)[1000:])
    assert np.std(np.concatenate(errors)) == pytest.approx(obs.force_std, rel=0.08)


# -- behaviour on the thesis's simulation -------------------------------------------------


def rms(values):
    return float(np.sqrt(np.mean(np.square(values))))


def test_thesis_observer_recovers_the_force_without_quantization(table1, drive_exact):
    sim = drive_exact
    late = sim.times > 0.5
    spring_error = rms(
        (table1.spring_stiffness * sim.spring_deformation - sim.external_force)[late]
    )
    estimate = make_observer("kalman_thesis", table1, DT).run(
        sim.motor_angle, sim.spring_deformation, sim.motor_torque
    )
    assert spring_error > 10.0  # the drive makes the spring force wrong
    assert rms((estimate - sim.external_force)[late]) < 0.05 * spring_error


def test_default_observer_beats_the_lfo_under_quantization(table1, drive_quantized):
    # Sec. 4.3's claim, for the physically tuned observer.
    sim = drive_quantized
    late = sim.times > 0.5
    errors = {
        kind: rms(
            (
                make_observer(kind, table1, DT).run(
                    sim.motor_angle, sim.spring_deformation, sim.motor_torque
                )
                - sim.external_force
            )[late]
        )
        for kind in ("kalman", "lfo")
    }
    spring_error = rms(
        (table1.spring_stiffness * sim.spring_deformation - sim.external_force)[late]
    )
    assert errors["kalman"] < 0.5 * errors["lfo"]
    assert errors["kalman"] < 0.05 * spring_error


THESIS_ENTRIES = [("process", i) for i in range(5)] + [("measurement", i) for i in range(2)]


@pytest.mark.parametrize("value", [1e-12, 1e20])
@pytest.mark.parametrize("entry", THESIS_ENTRIES, ids=lambda e: f"{e[0]}{e[1]}")
def test_design_survives_the_thesis_range_of_covariances(table1, drive_quantized, entry, value):
    """Every intensity at either end of the thesis's printed range gives a sound design.

    Each of the 7 intensities moved to either end of the printed range
    1e-12 ... 1e20 gives a finite, positive definite, stable design.  The one
    exception to strict stability is a force that is modelled as (almost)
    exactly constant: then nothing pulls its estimate and its pole sits at 1.
    The posterior then spans up to ~17 decades, so definiteness is checked to
    rounding.
    """
    process, measurement = list(THESIS_PROCESS_NOISE), list(THESIS_MEASUREMENT_NOISE)
    (process if entry[0] == "process" else measurement)[entry[1]] = value
    obs = thesis_kalman_observer(table1, DT, process_noise=process, measurement_noise=measurement)
    steady = obs.steady
    assert np.all(np.isfinite(steady.gain)) and np.all(np.isfinite(steady.posterior))
    # positive semidefinite to rounding: eigenvalues are known to ~eps |P| only
    eigenvalues = np.linalg.eigvalsh(steady.posterior)
    assert eigenvalues.min() >= -1e-12 * eigenvalues.max()
    ad, _, _ = obs.design.discrete_scaled(DT)
    closed = (np.eye(5) - steady.gain @ obs.design.continuous_scaled()[2]) @ ad
    radius = max(abs(np.linalg.eigvals(closed)))
    if entry == ("process", 4) and value == 1e-12:
        assert radius <= 1.0 + 1e-12
    else:
        assert radius < 1.0
    sim = drive_quantized
    assert np.all(np.isfinite(obs.run(sim.motor_angle, sim.spring_deformation, sim.motor_torque)))


def test_an_extreme_design_still_gives_a_stable_filter(table1):
    # all process noise tiny and the readings all but ignored: the filter barely corrects, and
    # the model's own modes at s = 0 stay (to rounding) on the unit circle; nothing grows.
    obs = thesis_kalman_observer(
        table1, DT, process_noise=(1e-12,) * 5, measurement_noise=(1e20, 1e20)
    )
    ad = obs.design.discrete_scaled(DT)[0]
    closed_loop = (np.eye(5) - obs.steady.gain @ obs.design.continuous_scaled().C) @ ad
    assert np.all(np.isfinite(closed_loop))
    assert np.max(np.abs(np.linalg.eigvals(closed_loop))) <= 1.0 + 1e-12


def test_a_design_the_riccati_solver_cannot_meet_is_a_parameter_error(table1, monkeypatch):
    import scipy.linalg

    def refuse(*args, **kwargs):
        raise np.linalg.LinAlgError("Failed to find a finite solution.")

    monkeypatch.setattr(scipy.linalg, "solve_discrete_are", refuse)
    with pytest.raises(
        ParameterError, match="Kalman design failed .*check 'process_noise' and 'measurement_noise'"
    ):
        thesis_kalman_observer(table1, DT)


# -- tuning helpers ----------------------------------------------------------------


def test_encoder_variance_is_the_rounding_error_variance(table1, rng):
    values = rng.uniform(-1.0, 1.0, 200_000)
    angle_var, deformation_var = encoder_measurement_variance(table1)
    empirical = np.var(quantize(values, table1.motor_angle_quantum) - values)
    assert angle_var == pytest.approx(empirical, rel=0.02)
    assert deformation_var == pytest.approx(table1.spring_deformation_quantum**2 / 12, rel=1e-15)
    with_noise = encoder_measurement_variance(table1, 1e-3, 2e-6)
    assert with_noise[0] == pytest.approx(angle_var + 1e-6, rel=1e-15)
    assert with_noise[1] == pytest.approx(deformation_var + 4e-12, rel=1e-15)


@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("bandwidth_hz", [5.0, 20.0, 80.0])
def test_bandwidth_knob_places_butterworth_poles(table1, order, bandwidth_hz):
    """The bandwidth knob puts the Kalman-Bucy filter's Butterworth poles at radius 2 pi f.

    d_l^(order) = white noise of intensity q, observed directly with white
    noise of intensity r: the Kalman-Bucy filter's poles are the Butterworth
    poles of radius (q/r)^(1/(2 order)).  The knob must put that radius at 2 pi f.
    """
    variance = encoder_measurement_variance(table1)
    noise = bandwidth_process_noise(table1, DT, bandwidth_hz, variance, order)
    assert len(noise) == 4 + order and all(v == 0.0 for v in noise[:-1])
    r = max(table1.spring_stiffness**2 * variance[1], 1e-6) * DT
    a = np.diag(np.ones(order - 1), 1)
    c = np.eye(1, order)
    q = np.zeros((order, order))
    q[-1, -1] = noise[-1]
    p = linalg.solve_continuous_are(a.T, c.T, q, np.array([[r]]))
    poles = np.linalg.eigvals(a - p @ c.T @ c / r)
    radius = 2 * np.pi * bandwidth_hz
    np.testing.assert_allclose(np.abs(poles), radius, rtol=1e-6)
    butterworth = radius * np.exp(
        1j * np.pi * (2 * np.arange(1, order + 1) + order - 1) / (2 * order)
    )
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(butterworth), rtol=1e-6)


# -- errors ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "process_noise, message",
    [
        ((1.0,) * 4, "parameter 'process_noise' needs 5 values, got 4"),
        ((1.0,) * 6, "parameter 'process_noise' needs 5 values, got 6"),
        ((1.0, -1.0, 1.0, 1.0, 1.0), "parameter 'process_noise' values must be finite and >= 0"),
        (
            (1.0, math.nan, 1.0, 1.0, 1.0),
            "parameter 'process_noise' values must be finite and >= 0",
        ),
        (
            (1.0, 1.0, math.inf, 1.0, 1.0),
            "parameter 'process_noise' values must be finite and >= 0",
        ),
        ((1.0, 1.0, 1.0, 1.0, 0.0), "parameter 'process_noise' must let the external force vary"),
    ],
)
def test_bad_process_noise_is_refused(table1, process_noise, message):
    with pytest.raises(ParameterError, match=message):
        thesis_kalman_observer(table1, DT, process_noise=process_noise)


def test_non_numeric_process_noise_is_refused(table1):
    with pytest.raises(ParameterError, match="process_noise"):
        thesis_kalman_observer(table1, DT, process_noise=(1.0, 1.0, "x", 1.0, 1.0))


@pytest.mark.parametrize(
    "measurement_noise, message",
    [
        ((1.0,), "parameter 'measurement_noise' needs 2 values, got 1"),
        ((1.0, 1.0, 1.0), "parameter 'measurement_noise' needs 2 values, got 3"),
        ((-1.0, 1.0), "parameter 'measurement_noise' values must be finite and >= 0"),
        ((1.0, math.nan), "parameter 'measurement_noise' values must be finite and >= 0"),
        ((math.inf, 1.0), "parameter 'measurement_noise' values must be finite and >= 0"),
    ],
)
def test_bad_measurement_noise_is_refused(table1, measurement_noise, message):
    with pytest.raises(ParameterError, match=message):
        thesis_kalman_observer(table1, DT, measurement_noise=measurement_noise)


def test_unknown_force_model_is_refused(table1):
    with pytest.raises(ParameterError, match="parameter 'force_model' must be one of constant"):
        kalman_observer(table1, DT, force_model="random_walk")
    with pytest.raises(ParameterError, match="parameter 'force_model' must be one of"):
        KalmanDesign(table1, "random_walk", (1.0,) * 5, (1.0, 1.0), DT)


@pytest.mark.parametrize("bandwidth", [0.0, -1.0, 500.0, 1000.0, math.nan, math.inf, "20"])
def test_bad_force_bandwidth_is_refused(table1, bandwidth):
    with pytest.raises(
        ParameterError,
        match="parameter 'force_bandwidth_hz' must be between 0 and the Nyquist frequency 500 Hz",
    ):
        kalman_observer(table1, DT, force_bandwidth_hz=bandwidth)


def test_design_lengths_follow_the_force_model(table1):
    for model, order in FORCE_MODEL_ORDER.items():
        # the default has the motor-side disturbance as one state more
        assert kalman_observer(table1, DT, force_model=model).design.n_states == 5 + order
        assert (
            kalman_observer(
                table1, DT, force_model=model, motor_disturbance_bandwidth_hz=0.0
            ).design.n_states
            == 4 + order
        )
        with pytest.raises(ParameterError, match=f"needs {4 + order} values"):
            KalmanDesign(table1, model, (1.0,) * (5 + order), (1.0, 1.0), DT)


# -- the smoother ----------------------------------------------------------------------


def test_smoother_beats_the_filter_on_quantized_data(table1, drive_quantized):
    sim = drive_quantized
    late = sim.times > 0.5
    args = (sim.motor_angle, sim.spring_deformation, sim.motor_torque)
    filtered = make_observer("kalman", table1, DT).run(*args)
    smoothed = make_observer("smoother", table1, DT).run(*args)
    assert rms((smoothed - sim.external_force)[late]) < 0.5 * rms(
        (filtered - sim.external_force)[late]
    )


def test_smoother_is_the_rts_recursion(table1, drive_quantized):
    """The smoother is the Rauch-Tung-Striebel recursion over the Kalman filter's pass.

    An independent Rauch-Tung-Striebel pass (with the torque input) over filterpy's
    forward pass (its posterior and prior means and covariances) from the observer's prior;
    the smoother run with its full covariance (settled_tolerance 0) must agree to rounding.
    """
    sim = drive_quantized
    smoother = make_observer(
        "smoother", table1, DT, settled_tolerance=0.0, friction_adaptation_s=0.0
    )
    design = smoother.forward.design
    ad, bd, qd = design.discrete_scaled(DT)
    model = design.continuous_scaled()
    n = design.n_states
    kf = KalmanFilter(dim_x=n, dim_z=2, dim_u=1)
    kf.F, kf.B, kf.H, kf.Q, kf.R = ad, bd, model.C, qd, model.R
    x0, p0 = start_prior(smoother.forward, sim.motor_angle[0], sim.spring_deformation[0])
    readings = np.column_stack([sim.motor_angle, sim.spring_deformation]) * design.scales[:2]
    means, covariances = [x0], [p0]
    predicted_means, predicted_covariances = [None], [None]
    kf.x, kf.P = x0[:, None].copy(), p0.copy()
    for k in range(1, readings.shape[0]):
        kf.predict(u=np.array([[sim.motor_torque[k - 1]]]))
        predicted_means.append(kf.x[:, 0].copy())
        predicted_covariances.append(kf.P.copy())
        kf.update(readings[k][:, None])
        means.append(kf.x[:, 0].copy())
        covariances.append(kf.P.copy())
    smoothed = np.array(means)
    for k in range(len(means) - 2, -1, -1):
        gain = covariances[k] @ ad.T @ np.linalg.inv(predicted_covariances[k + 1])
        smoothed[k] = means[k] + gain @ (smoothed[k + 1] - predicted_means[k + 1])
    result = smoother.run(sim.motor_angle, sim.spring_deformation, sim.motor_torque)
    np.testing.assert_allclose(
        result, smoothed[:, 4], rtol=0, atol=1e-6 * np.abs(smoothed[:, 4]).max()
    )


def test_the_smoother_with_the_fast_path_is_close_to_the_full_one(table1, drive_quantized):
    sim = drive_quantized
    args = (sim.motor_angle, sim.spring_deformation, sim.motor_torque)
    full = make_observer("smoother", table1, DT, settled_tolerance=0.0).run(*args)
    fast = make_observer("smoother", table1, DT).run(*args)
    assert np.abs(fast - full).max() < 0.05


def test_smoother_does_not_stream(table1):
    smoother = make_observer("smoother", table1, DT)
    assert isinstance(smoother, RtsSmoother)
    with pytest.raises(RfseaError, match="the smoother needs the whole record"):
        smoother.update(0.0, 0.0, 0.0)


def test_smoother_is_non_causal_and_the_filter_is_causal(table1, drive_quantized):
    sim = drive_quantized
    changed = sim.motor_angle.copy()
    changed[2000] += 10 * table1.motor_angle_quantum
    for kind, causal in (("kalman", True), ("smoother", False)):
        obs = make_observer(kind, table1, DT)
        before = obs.run(sim.motor_angle, sim.spring_deformation, sim.motor_torque)
        after = obs.run(changed, sim.spring_deformation, sim.motor_torque)
        if causal:
            np.testing.assert_array_equal(before[:2000], after[:2000])
        else:
            assert abs(before[1990] - after[1990]) > 1e-3
        assert before[2000] != after[2000]


def test_smoother_with_regular_stamps_equals_no_stamps(table1, drive_quantized):
    sim = drive_quantized
    smoother = make_observer("smoother", table1, DT)
    args = (sim.motor_angle, sim.spring_deformation, sim.motor_torque)
    np.testing.assert_allclose(
        smoother.run(*args, stamps_ns=sim.stamps_ns), smoother.run(*args), rtol=0, atol=1e-12
    )


def test_smoother_smooths_segments_apart_across_a_long_gap(table1, drive_quantized):
    sim = drive_quantized
    stamps = sim.stamps_ns.copy()
    stamps[1500:] += 400_000_000  # 0.4 s > reset_after_s
    args = (sim.motor_angle, sim.spring_deformation, sim.motor_torque)
    smoother = make_observer("smoother", table1, DT)
    whole = smoother.run(*args, stamps_ns=stamps)
    first = smoother.run(*(a[:1500] for a in args))
    second = smoother.run(*(a[1500:] for a in args))
    np.testing.assert_allclose(whole, np.concatenate([first, second]), rtol=0, atol=1e-9)


def test_smoother_bridges_a_dropped_sample(table1, drive_quantized):
    sim = drive_quantized
    keep = np.ones(sim.stamps_ns.size, bool)
    keep[1700] = False
    smoother = make_observer("smoother", table1, DT)
    complete = smoother.run(sim.motor_angle, sim.spring_deformation, sim.motor_torque)
    gapped = smoother.run(
        sim.motor_angle[keep],
        sim.spring_deformation[keep],
        sim.motor_torque[keep],
        stamps_ns=sim.stamps_ns[keep],
    )
    assert np.abs(gapped - complete[keep]).max() < 2.5
