"""Plant simulator: quantization, equilibria, exactness of the integration, noise, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from rfsea_core import (
    AxisPlant,
    EndStops,
    InputError,
    ParameterError,
    SensorModel,
    StagePlant,
    simulate,
)
from rfsea_core.plant import quantize
from test.core.core_support import ExactSampler, first_order_form

EXACT = SensorModel(quantize=False)


# -- quantization ------------------------------------------------------------------


def test_quantize_rounds_to_the_nearest_multiple(rng):
    quantum = 3.141592654e-4
    values = rng.uniform(-10.0, 10.0, 1000)
    rounded = quantize(values, quantum)
    counts = rounded / quantum
    np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-9)
    assert np.all(np.abs(rounded - values) <= 0.5 * quantum * (1 + 1e-9))
    assert quantize(0.26, 0.1) == pytest.approx(0.3)
    assert quantize(-0.26, 0.1) == pytest.approx(-0.3)
    assert quantize(0.04, 0.1) == 0.0


def test_quantum_zero_is_a_no_op(rng):
    values = rng.normal(size=10)
    np.testing.assert_array_equal(quantize(values, 0.0), values)


def test_quantized_readings_are_multiples_of_the_quanta(params):
    sim = simulate(
        params,
        1500,
        external_force=lambda t: 50 * np.sin(2 * np.pi * t),
        motor_torque=lambda t: 0.02 * np.sin(2 * np.pi * 8 * t),
    )
    for measured, true, quantum in [
        (sim.motor_angle, sim.states[:, 0], params.motor_angle_quantum),
        (sim.spring_deformation, sim.states[:, 1], params.spring_deformation_quantum),
    ]:
        counts = measured / quantum
        np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-6)
        assert np.all(np.abs(measured - true) <= 0.5 * quantum * (1 + 1e-9))
        assert np.unique(np.round(counts)).size > 20  # the signal does move


def test_unquantized_readings_are_the_true_state(params):
    sim = simulate(params, 200, external_force=10.0, sensors=EXACT)
    np.testing.assert_array_equal(sim.motor_angle, sim.states[:, 0])
    np.testing.assert_array_equal(sim.spring_deformation, sim.states[:, 1])
    np.testing.assert_array_equal(sim.load_cell, sim.external_force)


# -- physics ---------------------------------------------------------------------


def test_motor_holding_an_external_force_settles_at_ks_xs_equal_force(params):
    """Eq. (13) at rest: -d_l/Nm = tau_m; eq. (12) at rest: Ks x_s = d_l.

    The slowest decay is the 10 Hz mode's -4.1/s, so 5 s leave ~1e-9 of the
    initial transient.
    """
    force = 20.0
    sim = simulate(
        params,
        5000,
        motor_torque=-force / params.transmission_ratio,
        external_force=force,
        sensors=EXACT,
    )
    final = sim.states[-1]
    assert params.spring_stiffness * final[1] == pytest.approx(force, rel=1e-6)
    assert abs(final[3]) < 1e-9 and abs(final[2]) < 1e-6
    # the load stops: theta_m / Nm + x_s has stopped moving
    load = sim.states[:, 1] + sim.states[:, 0] / params.transmission_ratio
    assert abs(load[-1] - load[-2]) < 1e-12


def test_free_motor_drifts_at_the_damper_speed(params):
    # With tau_m = 0 the load moves at v = d_l / (Bl + Nm^2 Bm) and the nut
    # force Nm^2 Bm v compresses the spring (see test_model's low-frequency gains).
    p, force = params, 20.0
    total = p.load_damping + p.transmission_ratio**2 * p.motor_damping
    sim = simulate(p, 4000, external_force=force, sensors=EXACT)
    final = sim.states[-1]
    load_velocity = final[3] + final[2] / p.transmission_ratio
    assert load_velocity == pytest.approx(force / total, rel=1e-6)
    assert p.spring_stiffness * final[1] == pytest.approx(
        force * p.transmission_ratio**2 * p.motor_damping / total, rel=1e-6
    )


def test_timing_torque_applies_from_its_sample_on(params):
    torque = np.zeros(10)
    torque[4] = 0.01
    pulsed = simulate(params, 10, motor_torque=torque, sensors=EXACT)
    quiet = simulate(params, 10, sensors=EXACT)
    np.testing.assert_array_equal(pulsed.states[:5], quiet.states[:5])
    assert pulsed.states[5, 2] > 0.0
    np.testing.assert_array_equal(pulsed.stamps_ns, np.arange(10) * 1_000_000)
    np.testing.assert_allclose(pulsed.times, np.arange(10) * 1e-3, rtol=1e-15)


def test_callable_signals_are_sampled_at_the_stamps(params):
    sim = simulate(
        params,
        50,
        dt=2e-3,
        motor_torque=lambda t: 0.01 * t,
        external_force=lambda t: 3.0 + 100.0 * t,
        sensors=EXACT,
    )
    t = np.arange(50) * 2e-3
    np.testing.assert_allclose(sim.motor_torque, 0.01 * t, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(sim.external_force, 3.0 + 100.0 * t, rtol=1e-12)


# -- streaming and batch; exactness of the integration -------------------------------


def test_step_equals_simulate_sample_for_sample(params, rng):
    n, substeps = 300, 5
    sensors = SensorModel(
        motor_angle_noise_std=1e-4, spring_deformation_noise_std=2e-6, load_cell_noise_std=0.3
    )
    torques = rng.uniform(-0.02, 0.02, n)
    force = lambda t: 40.0 * np.sin(2 * np.pi * 3.0 * np.asarray(t)) + 5.0  # noqa: E731
    batch = simulate(
        params,
        n,
        motor_torque=torques,
        external_force=force,
        substeps=substeps,
        sensors=sensors,
        seed=11,
    )
    plant = AxisPlant(params, substeps=substeps, sensors=sensors, seed=11)
    samples = [plant.step(torques[k], force) for k in range(n)]
    assert plant.stamp_ns == n * 1_000_000
    for field in (
        "stamp_ns",
        "motor_angle",
        "spring_deformation",
        "motor_torque",
        "load_cell",
        "external_force",
    ):
        column = "stamps_ns" if field == "stamp_ns" else field
        np.testing.assert_array_equal(
            [getattr(s, field) for s in samples], getattr(batch, column), err_msg=field
        )
    np.testing.assert_array_equal(np.array([s.state for s in samples]), batch.states)


def test_held_force_substeps_do_not_change_the_result(params, rng):
    n = 400
    torques = rng.uniform(-0.02, 0.02, n)
    forces = rng.uniform(-50.0, 50.0, n)
    one = simulate(
        params, n, motor_torque=torques, external_force=forces, substeps=1, sensors=EXACT
    )
    ten = simulate(
        params, n, motor_torque=torques, external_force=forces, substeps=10, sensors=EXACT
    )
    scale = np.abs(one.states).max(axis=0)
    np.testing.assert_allclose(ten.states / scale, one.states / scale, rtol=0, atol=1e-12)


def test_substeps_are_exact_for_a_force_held_over_each_substep(params, rng):
    """A force constant on each sub-step is integrated exactly.

    Compare with an independent exponential of the equations of motion over h = dt/substeps.
    """
    n, substeps, dt = 100, 4, 1e-3
    h = dt / substeps
    table = rng.uniform(-50.0, 50.0, n * substeps)
    force = lambda t: table[np.rint(np.asarray(t) / h).astype(int)]  # noqa: E731
    torques = rng.uniform(-0.02, 0.02, n)
    sim = simulate(
        params, n, dt, motor_torque=torques, external_force=force, substeps=substeps, sensors=EXACT
    )
    a, b = first_order_form(params)
    block = np.zeros((6, 6))
    block[:4, :4], block[:4, 4:] = a, b
    phi = expm(block * h)
    state = np.zeros(4)
    expected = []
    for k in range(n):
        expected.append(state)
        for j in range(substeps):
            state = phi[:4, :4] @ state + phi[:4, 4:] @ np.array(
                [torques[k], table[k * substeps + j]]
            )
    expected = np.array(expected)
    scale = np.abs(expected).max(axis=0)
    np.testing.assert_allclose(sim.states / scale, expected / scale, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(sim.external_force, table[::substeps])


def test_callable_force_converges_as_substeps_grow(params):
    # Reference: a 25 Hz force generated exactly (core_support.ExactSampler).  The
    # plant holds the force over each sub-step, a first-order hold error: O(h).
    n, dt = 200, 1e-3
    stamps = np.arange(n, dtype=np.int64) * 1_000_000
    exact, _ = ExactSampler(params, 40.0, 25.0).run(stamps, np.zeros(n))
    force = lambda t: 40.0 * np.sin(2 * np.pi * 25.0 * np.asarray(t))  # noqa: E731
    scale = np.abs(exact).max(axis=0)
    errors = []
    for substeps in (1, 4, 16, 64):
        sim = simulate(params, n, dt, external_force=force, substeps=substeps, sensors=EXACT)
        errors.append(np.abs((sim.states - exact) / scale).max())
    for coarse, fine in zip(errors, errors[1:]):
        assert fine < coarse / 3.0  # ~4x per 4x more sub-steps
    assert errors[-1] < 1e-2


def test_initial_state_and_reset(params):
    start = np.array([0.5, 1e-4, 0.0, 0.0])
    plant = AxisPlant(params, initial_state=start, sensors=EXACT)
    first = plant.step(0.0, 0.0)
    np.testing.assert_array_equal(first.state, start)
    assert first.motor_angle == 0.5
    plant.step(0.0, 0.0)
    plant.reset()
    assert plant.stamp_ns == 0
    np.testing.assert_array_equal(plant.state, np.zeros(4))


# -- the stage -------------------------------------------------------------------


def test_stage_axes_are_independent(params):
    sensors = SensorModel(motor_angle_noise_std=1e-4)
    y_params = params.replace(load_mass=15.0)
    runs = []
    for y_force in (0.0, 30.0):
        stage = StagePlant({"x": params, "y": y_params}, sensors=sensors, seed=5)
        runs.append([stage.step({"x": 0.01}, {"x": 20.0, "y": y_force}) for _ in range(200)])
    quiet_y, pushed_y = runs
    # x does not see what happens to y (state and noise)
    for a, b in zip(quiet_y, pushed_y):
        assert a["x"].motor_angle == b["x"].motor_angle
        assert a["x"].spring_deformation == b["x"].spring_deformation
        np.testing.assert_array_equal(a["x"].state, b["x"].state)
    assert quiet_y[-1]["x"].state[0] != 0.0
    # y with no input stays at rest; with a force it moves like its own axis
    assert all(np.array_equal(s["y"].state, np.zeros(4)) for s in quiet_y)
    alone = simulate(y_params, 200, external_force=30.0, substeps=1, sensors=EXACT)
    np.testing.assert_allclose(
        np.array([s["y"].state for s in pushed_y]), alone.states, rtol=1e-12, atol=1e-15
    )
    # each axis has its own noise stream
    x_noise = np.array([s["x"].motor_angle - s["x"].state[0] for s in quiet_y])
    y_noise = np.array([s["y"].motor_angle - s["y"].state[0] for s in quiet_y])
    assert not np.allclose(x_noise, y_noise)


def test_stage_needs_an_axis():
    with pytest.raises(ParameterError, match="at least one axis"):
        StagePlant({})


# -- noise -----------------------------------------------------------------------

NOISY = SensorModel(
    quantize=False,
    motor_angle_noise_std=2e-3,
    spring_deformation_noise_std=5e-6,
    load_cell_noise_std=0.5,
)


def test_noise_is_seeded_and_reproducible(params):
    a = simulate(params, 500, external_force=10.0, sensors=NOISY, seed=3)
    b = simulate(params, 500, external_force=10.0, sensors=NOISY, seed=3)
    c = simulate(params, 500, external_force=10.0, sensors=NOISY, seed=4)
    d = simulate(params, 500, external_force=10.0, sensors=NOISY, seed=np.random.default_rng(3))
    for column in ("motor_angle", "spring_deformation", "load_cell"):
        np.testing.assert_array_equal(getattr(a, column), getattr(b, column))
        np.testing.assert_array_equal(getattr(a, column), getattr(d, column))
        assert not np.array_equal(getattr(a, column), getattr(c, column))
    np.testing.assert_array_equal(a.states, c.states)  # noise does not touch the motion


def test_noise_has_the_configured_standard_deviation(params):
    # 4000 samples: the sample std is within ~1.1 % (1 sigma) of the true one.
    sim = simulate(params, 4000, external_force=10.0, sensors=NOISY, seed=8)
    for measured, true, std in [
        (sim.motor_angle, sim.states[:, 0], 2e-3),
        (sim.spring_deformation, sim.states[:, 1], 5e-6),
        (sim.load_cell, sim.external_force, 0.5),
    ]:
        error = measured - true
        assert np.std(error) == pytest.approx(std, rel=0.06)
        assert abs(np.mean(error)) < 4 * std / math.sqrt(error.size)


@pytest.mark.parametrize(
    "name", ["motor_angle_noise_std", "spring_deformation_noise_std", "load_cell_noise_std"]
)
@pytest.mark.parametrize("value", [-1.0, math.nan, math.inf, "0.1"])
def test_sensor_model_refuses_bad_noise(name, value):
    with pytest.raises(ParameterError, match=f"parameter '{name}' must be a finite number >= 0"):
        SensorModel(**{name: value})


# -- bad inputs ------------------------------------------------------------------


@pytest.mark.parametrize("dt", [0.0, -1e-3, math.nan, math.inf, "1e-3"])
def test_bad_dt_is_refused(params, dt):
    with pytest.raises(
        ParameterError, match="parameter 'dt' must be a finite number of seconds > 0"
    ):
        AxisPlant(params, dt)
    with pytest.raises(ParameterError, match="parameter 'dt'"):
        simulate(params, 10, dt)


@pytest.mark.parametrize("substeps", [0, -2, 2.0, "4"])
def test_bad_substeps_are_refused(params, substeps):
    with pytest.raises(ParameterError, match="parameter 'substeps' must be an integer >= 1"):
        AxisPlant(params, substeps=substeps)


@pytest.mark.parametrize("n_samples", [0, -5, 2.5, "10"])
def test_bad_sample_count_is_refused(params, n_samples):
    with pytest.raises(InputError, match="n_samples must be an integer >= 1"):
        simulate(params, n_samples)


@pytest.mark.parametrize("signal", ["motor_torque", "external_force"])
@pytest.mark.parametrize("value", [np.zeros(9), np.zeros(11), np.zeros((10, 2))])
def test_arrays_of_the_wrong_length_are_refused(params, signal, value):
    with pytest.raises(
        InputError, match=f"{signal} must be a number, a function of time or an array of 10 samples"
    ):
        simulate(params, 10, **{signal: value})


@pytest.mark.parametrize("signal", ["motor_torque", "external_force"])
def test_functions_of_the_wrong_shape_are_refused(params, signal):
    with pytest.raises(InputError, match=signal):
        simulate(params, 10, **{signal: lambda t: np.zeros(3)})


@pytest.mark.parametrize("signal", ["motor_torque", "external_force"])
@pytest.mark.parametrize("form", ["array", "function"])
def test_nan_signals_are_refused(params, signal, form):
    values = np.zeros(10)
    values[3] = math.nan
    value = (
        values if form == "array" else (lambda t: np.where(np.asarray(t) > 2.5e-3, math.nan, 0.0))
    )
    with pytest.raises(InputError, match=f"{signal} contains NaN or infinite values"):
        simulate(params, 10, **{signal: value})


@pytest.mark.parametrize("torque, force", [(math.nan, 0.0), (math.inf, 0.0), (0.0, math.nan)])
def test_step_refuses_non_finite_inputs(params, torque, force):
    plant = AxisPlant(params)
    with pytest.raises(InputError, match="NaN or infinite"):
        plant.step(torque, force)
    np.testing.assert_array_equal(plant.state, np.zeros(4))


@pytest.mark.parametrize("state", [np.zeros(3), np.zeros((4, 1)), [0.0] * 5])
def test_initial_state_of_the_wrong_shape_is_refused(params, state):
    with pytest.raises(InputError, match=r"initial_state must have shape \(4,\)"):
        AxisPlant(params, initial_state=state)
    with pytest.raises(InputError, match=r"initial_state must have shape \(4,\)"):
        simulate(params, 10, initial_state=state)


# -- end stops ------------------------------------------------------------------------


def test_end_stops_change_nothing_away_from_them(params, rng):
    torques = rng.uniform(-0.01, 0.01, 400)
    free = AxisPlant(params, sensors=EXACT, substeps=4)
    stopped = AxisPlant(params, sensors=EXACT, substeps=4, end_stops=EndStops(travel_m=0.5))
    for torque in torques:
        a, b = free.step(torque, 5.0), stopped.step(torque, 5.0)
        assert a.motor_angle == b.motor_angle and a.spring_deformation == b.spring_deformation


def test_a_held_torque_drives_the_load_into_the_stop_and_it_rests_there(params):
    """A held motor torque drives the load into the stop, where it rests.

    A constant motor torque tau pushes the load with Nm tau (eq. 13 at rest); at rest in
    the stop the contact spring balances it: x_l = travel + Nm tau / k.
    """
    stops = EndStops(travel_m=0.05, stiffness=2e5, damping=5e3)
    plant = AxisPlant(params, substeps=10, sensors=EXACT, end_stops=stops)
    torque = 1.23 * params.torque_constant
    positions = []
    for _ in range(6000):
        plant.step(torque, 0.0)
        positions.append(plant.load_position)
    expected = stops.travel_m + params.transmission_ratio * torque / stops.stiffness
    assert plant.load_position == pytest.approx(expected, rel=1e-3)
    assert max(positions) < stops.travel_m + 3 * (expected - stops.travel_m)


def test_end_stops_only_push(params):
    stops = EndStops(travel_m=0.1)
    assert stops.force(0.12, 0.0) < 0 and stops.force(-0.12, 0.0) > 0
    assert stops.force(0.12, -10.0) == 0.0  # leaving the stop fast: no pull
    assert stops.force(0.05, 3.0) == 0.0


@pytest.mark.parametrize("field", ["travel_m", "stiffness", "damping"])
def test_end_stop_settings_are_validated(field):
    with pytest.raises(ParameterError, match=field):
        EndStops(**{field: 0.0})
