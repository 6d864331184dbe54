"""The RFSEA model: matrices, state space, eq. (14) and (19)-(23), discretization, energy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, signal

from rfsea_core import (
    ActuatorParams,
    InputError,
    continuous_state_space,
    discretize_zoh,
    load_position_per_torque,
    model,
    transfer_functions,
)
from test.core.core_support import TABLE_1, energy, equations_of_motion, first_order_form

FREQUENCIES = np.logspace(-1, 3, 81)  # 0.1 ... 1000 Hz


def random_params(rng: np.random.Generator) -> ActuatorParams:
    """Table 1 with every value scaled by a factor in [0.5, 2]."""
    return ActuatorParams(
        **{name: value * rng.uniform(0.5, 2.0) for name, value in TABLE_1.items()}
    )


def parameter_sets():
    rng = np.random.default_rng(7)
    return [
        pytest.param(ActuatorParams(), id="table1"),
        pytest.param(ActuatorParams().as_fsea(), id="fsea"),
        *[pytest.param(random_params(rng), id=f"random{i}") for i in range(3)],
    ]


def tf_channels(p: ActuatorParams, f) -> np.ndarray:
    """Eq. (14) as an array (len(f), 3 outputs [theta_m, x_s, x_l], 2 inputs [tau_m, d_l])."""
    tf = transfer_functions(p, f)
    return np.stack(
        [
            np.stack([tf.motor_angle_per_torque, tf.motor_angle_per_force], axis=-1),
            np.stack([tf.spring_deformation_per_torque, tf.spring_deformation_per_force], axis=-1),
            np.stack([tf.load_position_per_torque, tf.load_position_per_force], axis=-1),
        ],
        axis=1,
    )


# -- matrices and state space --------------------------------------------------


@pytest.mark.parametrize("p", parameter_sets())
def test_matrices_are_the_equations_of_motion(p):
    mass, damping, stiffness, inputs = equations_of_motion(p)
    np.testing.assert_allclose(model.mass_matrix(p), mass, rtol=1e-15)
    np.testing.assert_allclose(model.damping_matrix(p), damping, rtol=1e-15)
    np.testing.assert_array_equal(model.stiffness_matrix(p), stiffness)
    np.testing.assert_allclose(model.input_matrix(p), inputs, rtol=1e-15)


@pytest.mark.parametrize("p", parameter_sets())
def test_mass_positive_definite_damping_positive_semidefinite(p):
    mass, damping = model.mass_matrix(p), model.damping_matrix(p)
    np.testing.assert_array_equal(mass, mass.T)
    np.testing.assert_array_equal(damping, damping.T)
    assert np.all(np.linalg.eigvalsh(mass) > 0.0)
    # C = Bm e1 e1^T + Bs e2 e2^T + Bl g g^T with g = [1/Nm, 1]: a sum of PSD terms.
    assert np.all(np.linalg.eigvalsh(damping) >= -1e-12 * np.abs(damping).max())
    undamped = p.replace(motor_damping=0.0, spring_damping=0.0)
    # only the load damper left: rank one, null vector orthogonal to g
    c = model.damping_matrix(undamped)
    np.testing.assert_allclose(c @ np.array([1.0, -1.0 / p.transmission_ratio]), 0.0, atol=1e-12)


@pytest.mark.parametrize("p", parameter_sets())
def test_state_space_is_the_first_order_form(p):
    ss = continuous_state_space(p)
    a, b = first_order_form(p)
    np.testing.assert_allclose(ss.A, a, rtol=1e-12, atol=1e-12 * np.abs(a).max())
    np.testing.assert_allclose(ss.B, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())
    n = p.transmission_ratio
    expected_c = np.array(
        [[1, 0, 0, 0], [0, 1, 0, 0], [1 / n, 1, 0, 0], [0, p.spring_stiffness, 0, 0]]
    )
    np.testing.assert_allclose(ss.C, expected_c, rtol=1e-15)
    np.testing.assert_array_equal(ss.D, np.zeros((4, 2)))


# -- transfer functions ----------------------------------------------------------


@pytest.mark.parametrize("p", parameter_sets())
def test_state_space_frequency_response_is_eq_14(p):
    response = model.frequency_response(continuous_state_space(p), FREQUENCIES)
    assert response.shape == (FREQUENCIES.size, 4, 2)
    expected = tf_channels(p, FREQUENCIES)
    np.testing.assert_allclose(response[:, :2, :], expected[:, :2, :], rtol=1e-9)
    # x_l = x_s + theta_m / Nm is a difference of nearly equal terms at high frequency
    # (the FSEA above all): compare to the rounding of its summands.
    summands = np.abs(expected[:, 1, :]) + np.abs(expected[:, 0, :]) / p.transmission_ratio
    assert np.all(np.abs(response[:, 2, :] - expected[:, 2, :]) <= 1e-9 * summands)
    np.testing.assert_allclose(response[:, 3, :], p.spring_stiffness * expected[:, 1, :], rtol=1e-9)


@pytest.mark.parametrize("p", parameter_sets())
def test_eq_14_is_the_resolvent_of_the_equations_of_motion(p):
    # (-w^2 M + j w C + K) q = Bu u, solved directly, no state space involved.
    mass, damping, stiffness, inputs = equations_of_motion(p)
    expected = tf_channels(p, FREQUENCIES)
    for i, f in enumerate(FREQUENCIES):
        s = 2j * np.pi * f
        q = np.linalg.solve(s * s * mass + s * damping + stiffness, inputs)
        load = q[1] + q[0] / p.transmission_ratio
        np.testing.assert_allclose(expected[i], np.vstack([q, load]), rtol=1e-9)


@pytest.mark.parametrize("p", parameter_sets())
def test_eqs_19_to_23_are_the_load_position_per_torque_channel(p):
    ratio = load_position_per_torque(p)
    s = 2j * np.pi * FREQUENCIES
    polynomial = np.polyval(ratio.numerator, s) / np.polyval(ratio.denominator, s)
    np.testing.assert_allclose(
        polynomial, transfer_functions(p, FREQUENCIES).load_position_per_torque, rtol=1e-9
    )
    # its poles are the eigenvalues of the state space
    np.testing.assert_allclose(
        np.sort_complex(ratio.poles),
        np.sort_complex(np.linalg.eigvals(continuous_state_space(p).A)),
        rtol=1e-7,
        atol=1e-9,
    )


def test_rfsea_has_four_poles_one_at_zero_and_the_spring_part_zeros(params):
    ratio = load_position_per_torque(params)
    assert ratio.poles.size == 4 and ratio.zeros.size == 2
    assert np.sum(np.abs(ratio.poles) < 1e-9) == 1
    assert np.all(ratio.poles.real <= 1e-9)
    # zeros: roots of Ms s^2 + Bs s + Ks (the spring part's impedance)
    ms, bs, ks = params.spring_mass, params.spring_damping, params.spring_stiffness
    sigma, omega = -bs / (2 * ms), math.sqrt(ks / ms - (bs / (2 * ms)) ** 2)
    np.testing.assert_allclose(
        np.sort_complex(ratio.zeros),
        np.sort_complex([sigma - 1j * omega, sigma + 1j * omega]),
        rtol=1e-12,
    )


def test_fsea_has_no_finite_zeros(params):
    ratio = load_position_per_torque(params.as_fsea())
    assert ratio.zeros.size == 0
    assert ratio.poles.size == 4
    assert ratio.numerator.size == 1
    assert ratio.numerator[0] == pytest.approx(params.spring_stiffness / params.transmission_ratio)


# -- static gains, derived by hand --------------------------------------------------


def low_and_high(p):
    low, high = 1e-5, 1e5
    return transfer_functions(p, [low, high]), 2j * np.pi * low, 2j * np.pi * high


def test_low_frequency_gains_are_the_damper_balance(params):
    """At low frequency the axis drifts at a constant speed v, all masses idle.

    Force alone: d_l = Bl v + F_nut and the nut force drives the motor, F_nut =
    Nm^2 Bm v, and pushes the housing, Ks x_s = F_nut.  Torque alone: tau_m =
    Bm theta_m' + F_nut / Nm, F_nut = Bl v, Ks x_s = -F_nut, theta_m' = Nm v.
    """
    p = params
    n, bm, bl, ks = p.transmission_ratio, p.motor_damping, p.load_damping, p.spring_stiffness
    total_damping = bl + n**2 * bm  # N s/m seen by the load
    tf, s, _ = low_and_high(p)
    rel = 1e-3
    assert ks * tf.spring_deformation_per_force[0] == pytest.approx(
        n**2 * bm / total_damping, rel=rel
    )
    assert s * tf.load_position_per_force[0] == pytest.approx(1.0 / total_damping, rel=rel)
    assert s * tf.motor_angle_per_torque[0] == pytest.approx(n**2 / total_damping, rel=rel)
    assert s * tf.load_position_per_torque[0] == pytest.approx(n / total_damping, rel=rel)
    assert tf.spring_deformation_per_torque[0] == pytest.approx(
        -n * bl / (ks * total_damping), rel=rel
    )


def test_spring_force_equals_external_force_when_the_motor_holds(params):
    # At rest, eq. (13) gives tau_m = -d_l / Nm and eq. (12) Ks x_s = d_l.
    p = params
    tf, _, _ = low_and_high(p)
    spring_force = p.spring_stiffness * (
        tf.spring_deformation_per_force[0]
        - tf.spring_deformation_per_torque[0] / p.transmission_ratio
    )
    assert spring_force == pytest.approx(1.0, rel=1e-4)
    # and the load does not drift: x_l stays bounded as s -> 0
    load = tf.load_position_per_force[0] - tf.load_position_per_torque[0] / p.transmission_ratio
    assert abs(load) < 1.0 / p.spring_stiffness * 1.01


def test_high_frequency_gains_are_the_inverse_mass_matrix(params):
    # s^2 M q = Bu u when inertia dominates.
    tf, _, s = low_and_high(params)
    expected = np.linalg.solve(model.mass_matrix(params), model.input_matrix(params))
    got = (
        np.array(
            [
                [tf.motor_angle_per_torque[1], tf.motor_angle_per_force[1]],
                [tf.spring_deformation_per_torque[1], tf.spring_deformation_per_force[1]],
            ]
        )
        * s**2
    )
    np.testing.assert_allclose(got.real, expected, rtol=1e-3)


# -- the lightly damped mode -----------------------------------------------------------


def test_lightly_damped_mode_near_10_hz(params):
    """The stage has one lightly damped mode, near 10 Hz.

    Only the spring stores energy, so the undamped problem has one nonzero
    eigenvalue: w^2 = Ks (M^-1)_ss.  It lies between the motor-locked value
    Ks/(Ms+Ml) (theta_m fixed) and the load-free value Ks/Ms; with the motor's
    reflected inertia Jm Nm^2 ~ 395 kg >> Ml it sits near the locked one.
    Its damping ratio is estimated from the undamped mode shape phi:
    zeta ~ phi^T C phi / (2 w phi^T M phi) (light, nearly classical damping).
    """
    p = params
    mass, damping, stiffness, _ = equations_of_motion(p)
    omega_sq, shapes = np.linalg.eig(np.linalg.solve(mass, stiffness))
    i = int(np.argmax(omega_sq.real))
    omega_n = math.sqrt(omega_sq[i].real)
    assert omega_n**2 == pytest.approx(p.spring_stiffness * np.linalg.inv(mass)[1, 1], rel=1e-12)
    locked = p.spring_stiffness / (p.spring_mass + p.load_mass)
    free = p.spring_stiffness / p.spring_mass
    assert locked < omega_n**2 < free
    assert 9.5 < omega_n / (2 * np.pi) < 10.5
    phi = shapes[:, i].real
    zeta_modal = (phi @ damping @ phi) / (2 * omega_n * (phi @ mass @ phi))

    poles = np.linalg.eigvals(continuous_state_space(p).A)
    oscillatory = poles[np.abs(poles.imag) > 1.0]
    assert oscillatory.size == 2
    pole = oscillatory[0]
    natural, zeta = abs(pole), -pole.real / abs(pole)
    assert natural == pytest.approx(omega_n, rel=1e-2)
    assert zeta == pytest.approx(zeta_modal, rel=0.1)
    assert 0.01 < zeta < 0.2
    # the other two: the rigid-body pole at 0 and a real pole of the drift
    others = np.sort(poles[np.abs(poles.imag) <= 1.0].real)
    assert others[1] == pytest.approx(0.0, abs=1e-9)
    assert others[0] < 0.0


# -- discretization -------------------------------------------------------------------


@pytest.mark.parametrize("dt", [1e-4, 1e-3, 5e-3])
def test_discretize_zoh_matches_scipy(params, dt):
    ss = continuous_state_space(params)
    discrete = discretize_zoh(ss, dt)
    ad, bd, cd, dd, _ = signal.cont2discrete((ss.A, ss.B, ss.C, ss.D), dt, method="zoh")
    np.testing.assert_allclose(discrete.A, ad, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(discrete.B, bd, rtol=1e-10, atol=1e-16)
    np.testing.assert_array_equal(discrete.C, ss.C)
    np.testing.assert_array_equal(discrete.D, ss.D)


def test_discretize_zoh_composes(params):
    ss = continuous_state_space(params)
    one, two = discretize_zoh(ss, 1e-3), discretize_zoh(ss, 2e-3)
    np.testing.assert_allclose(one.A @ one.A, two.A, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(one.A @ one.B + one.B, two.B, rtol=1e-10, atol=1e-16)


def test_discretize_zoh_is_exact_for_held_inputs(params, rng):
    a, b = first_order_form(params)
    dt = 1e-3
    discrete = discretize_zoh(continuous_state_space(params), dt)
    state = np.array([0.3, 2e-4, 40.0, -5e-3])
    scale = np.abs(state)
    reference = state.copy()
    for _ in range(20):
        u = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-50.0, 50.0)])
        solution = integrate.solve_ivp(
            lambda t, x: a @ x + b @ u,
            (0.0, dt),
            reference,
            method="DOP853",
            rtol=1e-12,
            atol=1e-14 * scale,
        )
        reference = solution.y[:, -1]
        state = discrete.A @ state + discrete.B @ u
    np.testing.assert_allclose(state / scale, reference / scale, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("dt", [0.0, -1e-3, math.nan, math.inf])
def test_discretize_zoh_refuses_bad_intervals(params, dt):
    with pytest.raises(InputError, match="sample interval must be > 0 s"):
        discretize_zoh(continuous_state_space(params), dt)


@pytest.mark.parametrize("f", [0.0, -1.0, math.nan, math.inf, [1.0, 0.0], [10.0, math.nan]])
def test_transfer_functions_refuse_bad_frequencies(params, f):
    with pytest.raises(InputError, match="frequencies must be finite and > 0 Hz"):
        transfer_functions(params, f)


# -- energy ---------------------------------------------------------------------------


def test_mechanical_energy_is_kinetic_plus_spring(params, rng):
    states = rng.normal(size=(50, 4)) * np.array([1.0, 1e-4, 100.0, 1e-2])
    np.testing.assert_allclose(
        model.mechanical_energy(params, states), energy(params, states), rtol=1e-12
    )
    assert model.mechanical_energy(params, states[0]).shape == ()


def test_power_balance_holds_at_every_state(params, rng):
    """dE/dt along x' = Ax + Bu equals tau_m theta_m' + d_l x_l' - q'^T C q' (exact algebra)."""
    ss = continuous_state_space(params)
    mass, damping, _, _ = equations_of_motion(params)
    for _ in range(20):
        x = rng.normal(size=4) * np.array([1.0, 1e-4, 100.0, 1e-2])
        u = rng.normal(size=2) * np.array([0.02, 30.0])
        x_dot = ss.A @ x + ss.B @ u
        velocity = x[2:]
        d_energy = velocity @ mass @ x_dot[2:] + params.spring_stiffness * x[1] * x_dot[1]
        load_velocity = velocity[1] + velocity[0] / params.transmission_ratio
        power = u[0] * velocity[0] + u[1] * load_velocity - velocity @ damping @ velocity
        scale = abs(u[0] * velocity[0]) + abs(u[1] * load_velocity) + velocity @ damping @ velocity
        assert d_energy == pytest.approx(power, abs=1e-9 * scale)


def test_free_motion_never_gains_energy(params, rng):
    discrete = discretize_zoh(continuous_state_space(params), 1e-4)
    state = rng.normal(size=4) * np.array([1.0, 1e-3, 300.0, 0.1])
    energies = []
    for _ in range(20000):  # 2 s, ~20 periods of the mode
        energies.append(energy(params, state))
        state = discrete.A @ state
    energies = np.array(energies)
    assert np.all(np.diff(energies) <= 1e-12 * energies[0])
    assert energies[-1] < 0.5 * energies[0]


def test_power_balance_integrates_along_a_driven_trajectory(params):
    """E(T) - E(0) = work of tau_m and d_l - dissipation, with inputs held over h.

    With held inputs the work is exact: sum of tau_k (theta_{k+1} - theta_k) and
    d_k (x_l,k+1 - x_l,k).  The dissipation integral uses the trapezoid rule on
    h = 10 us; its relative error is ~ (w h)^2 / 12 < 1e-6 for the fastest
    motion here (the 10 Hz mode and the 8 Hz drive).
    """
    p = params
    h, n = 1e-5, 50_000  # 0.5 s
    discrete = discretize_zoh(continuous_state_space(p), h)
    t = np.arange(n) * h
    torque = 0.02 * np.sin(2 * np.pi * 8 * t)
    force = 30.0 * np.sin(2 * np.pi * 3 * t) + 10.0
    u = np.column_stack([torque, force])
    states = np.empty((n + 1, 4))
    states[0] = [0.1, 1e-4, 20.0, 0.0]
    for k in range(n):
        states[k + 1] = discrete.A @ states[k] + discrete.B @ u[k]
    load = states[:, 1] + states[:, 0] / p.transmission_ratio
    work = np.sum(torque * np.diff(states[:, 0])) + np.sum(force * np.diff(load))
    _, damping, _, _ = equations_of_motion(p)
    velocities = states[:, 2:]
    dissipated_rate = np.einsum("ki,ij,kj->k", velocities, damping, velocities)
    dissipated = integrate.trapezoid(dissipated_rate, dx=h)
    change = energy(p, states[-1]) - energy(p, states[0])
    assert abs(work) > 0.05 and dissipated > 0.05  # a non-trivial balance
    assert change == pytest.approx(work - dissipated, abs=1e-6 * (abs(work) + dissipated))
