"""The simulated stage's imperfections: friction against closed forms, the torque-constant error."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rfsea_core import ActuatorParams, AxisPlant, ParameterError, SensorModel, simulate
from rfsea_core.model import mass_matrix
from rfsea_core.plant import StageImperfections

EXACT = SensorModel(quantize=False)

#: A motor friction far above anything the tests' forces need: the motor stays locked
#: (1 N m holds ~7854 N at the load), so the load and the spring part move as one mass.
LOCKED_MOTOR = 10.0


def undamped() -> ActuatorParams:
    return ActuatorParams(motor_damping=0.0, load_damping=0.0, spring_damping=0.0)


def mechanical_energy(params: ActuatorParams, states: np.ndarray) -> np.ndarray:
    """Kinetic plus spring energy of each state row, J."""
    velocities = states[:, 2:4]
    kinetic = 0.5 * np.einsum("ki,ij,kj->k", velocities, mass_matrix(params), velocities)
    return kinetic + 0.5 * params.spring_stiffness * states[:, 1] ** 2


def coulomb_oscillator(friction: float, x0: float, n: int = 20000, dt: float = 1e-4):
    """The locked-motor stage released from a spring deflection x0 with load friction only."""
    params = undamped()
    stage = StageImperfections(motor_coulomb_friction=LOCKED_MOTOR, load_coulomb_friction=friction)
    result = simulate(
        params,
        n,
        dt,
        substeps=1,
        sensors=EXACT,
        initial_state=[0.0, x0, 0.0, 0.0],
        imperfections=stage,
    )
    return params, result


def turning_points(position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """Positions where the velocity changes sign or comes to rest."""
    moving = velocity != 0.0
    indices = [
        k
        for k in range(1, velocity.size)
        if moving[k - 1] and (not moving[k] or velocity[k] * velocity[k - 1] < 0.0)
    ]
    return position[indices]


def test_coulomb_oscillator_loses_two_friction_deflections_per_half_cycle():
    """Mass on a spring with Coulomb friction F: each half cycle ends 2F/Ks nearer the middle."""
    friction, x0 = 50.0, 0.01
    params, result = coulomb_oscillator(friction, x0)
    ks = params.spring_stiffness
    # the motor stayed locked (a stuck element creeps within a sub-step by O(h^2): here
    # below 1e-4 rad, 13 nm at the load, a thousandth of a spring-encoder count)
    assert np.abs(result.states[:, 0]).max() < 1e-4
    extremes = turning_points(result.states[:, 1], result.states[:, 3])
    half_cycles = math.ceil((x0 * ks / friction - 1.0) / 2.0)
    expected = [(-1) ** n * (x0 - 2 * n * friction / ks) for n in range(1, half_cycles + 1)]
    assert extremes.size == half_cycles
    np.testing.assert_allclose(extremes, expected, rtol=0, atol=2e-6)
    # at rest in the stick band, exactly still, and friction holding the spring force
    rest = int(np.flatnonzero(result.states[:, 3] != 0.0)[-1]) + 1
    assert abs(ks * result.states[-1, 1]) <= friction
    assert np.all(result.states[rest:, 2:4] == 0.0)
    # the half period of the mass Ms + Ml on Ks
    moving = np.flatnonzero(np.diff(np.sign(result.states[:rest, 3])) != 0)
    half_period = math.pi * math.sqrt((params.spring_mass + params.load_mass) / ks)
    assert np.diff(moving).mean() * 1e-4 == pytest.approx(half_period, rel=0.01)


def test_friction_dissipates_its_force_times_the_path():
    """Energy balance: E0 - E = F * (path of the load), and the final energy in closed form."""
    friction, x0 = 50.0, 0.01
    params, result = coulomb_oscillator(friction, x0)
    ks = params.spring_stiffness
    energy = mechanical_energy(params, result.states)
    load_position = result.states[:, 1] + result.states[:, 0] / params.transmission_ratio
    path = np.cumsum(np.abs(np.diff(load_position)))
    np.testing.assert_allclose(energy[0] - energy[1:], friction * path, rtol=0, atol=2e-3)
    # friction never adds energy, but for the sub-steps in which a velocity reverses (the force
    # is held over the sub-step): a few millionths of the energy
    assert np.diff(energy).max() <= 2e-6 * energy[0]
    half_cycles = math.ceil((x0 * ks / friction - 1.0) / 2.0)
    final_amplitude = x0 - 2 * half_cycles * friction / ks
    assert energy[-1] == pytest.approx(0.5 * ks * final_amplitude**2, rel=5e-3)


@pytest.mark.parametrize("ratio, moves", [(0.97, False), (1.03, True)])
def test_the_load_breaks_away_at_coulomb_plus_stribeck(ratio, moves):
    """A force on the load below the breakaway level holds it still; above, it accelerates.

    The motor is free (no torque, no friction): a moving load then turns it and
    the net force accelerates the load and the reflected motor inertia.
    """
    stage = StageImperfections(load_coulomb_friction=2.0, load_stribeck_friction=1.0)
    breakaway = stage.load_friction_level(0.0)
    assert breakaway == 3.0
    result = simulate(
        ActuatorParams(),
        500,
        1e-3,
        sensors=EXACT,
        external_force=ratio * breakaway,
        imperfections=stage,
    )
    load_velocity = result.states[:, 3] + result.states[:, 2] / 7854.0
    if moves:
        assert load_velocity[-1] > 1e-5
        assert load_velocity[-100:].mean() > load_velocity[-200:-100].mean() > 0.0
    else:
        np.testing.assert_allclose(result.states, 0.0, rtol=0, atol=1e-12)


@pytest.mark.parametrize("ratio, moves", [(0.97, False), (1.03, True)])
def test_the_motor_breaks_away_at_coulomb_plus_stribeck(params, ratio, moves):
    stage = StageImperfections(motor_coulomb_friction=3e-3, motor_stribeck_friction=1e-3)
    result = simulate(
        params, 300, 1e-3, sensors=EXACT, motor_torque=ratio * 4e-3, imperfections=stage
    )
    if moves:
        assert result.states[-1, 2] > 1.0
    else:
        np.testing.assert_allclose(result.states, 0.0, rtol=0, atol=1e-12)


def test_stribeck_level_decays_from_breakaway_to_coulomb():
    stage = StageImperfections(
        motor_coulomb_friction=3e-3,
        motor_stribeck_friction=1e-3,
        motor_stribeck_velocity=2.0,
        load_coulomb_friction=2.0,
        load_stribeck_friction=0.5,
        load_stribeck_velocity=1e-3,
    )
    assert stage.motor_friction_level(0.0) == pytest.approx(4e-3)
    assert stage.motor_friction_level(-2.0) == pytest.approx(3e-3 + 1e-3 / math.e)
    assert stage.motor_friction_level(100.0) == pytest.approx(3e-3)
    assert stage.load_friction_level(1e-3) == pytest.approx(2.0 + 0.5 / math.e)
    assert stage.load_friction_level(1.0) == pytest.approx(2.0)


def test_kinetic_friction_decelerates_a_sliding_motor_at_its_level(params):
    """A motor spun up, then left to friction alone: theta_m'' = -F / J, J the mass-matrix entry.

    The load has no friction and the spring part barely moves over the short run, so the
    motor decelerates at about F / M[0, 0] (the inverse mass matrix gives it exactly).
    """
    friction = 3e-3
    stage = StageImperfections(motor_coulomb_friction=friction)
    plant_params = params.replace(motor_damping=0.0, load_damping=0.0, spring_damping=0.0)
    start = [0.0, 0.0, 50.0, 0.0]
    result = simulate(
        plant_params, 20, 1e-4, substeps=1, sensors=EXACT, initial_state=start, imperfections=stage
    )
    inverse_mass = np.linalg.inv(mass_matrix(plant_params))
    expected = -friction * inverse_mass[0, 0]
    measured = np.diff(result.states[:3, 2]).mean() / 1e-4
    assert measured == pytest.approx(expected, rel=0.02)


def test_no_chattering_once_stuck():
    """After it stops, the friction force holds the spring force and never flips sign."""
    friction, x0 = 50.0, 0.01
    params, _ = coulomb_oscillator(friction, x0, n=1)
    stage = StageImperfections(motor_coulomb_friction=LOCKED_MOTOR, load_coulomb_friction=friction)
    plant = AxisPlant(
        params, 1e-4, sensors=EXACT, initial_state=[0.0, x0, 0.0, 0.0], imperfections=stage
    )
    forces = []
    for _ in range(20000):
        plant.step(0.0, 0.0)
        forces.append(plant.friction[1])
    tail = np.array(forces[-5000:])
    assert np.ptp(tail) <= 1e-9 * abs(tail[0])
    assert tail[0] == pytest.approx(params.spring_stiffness * plant.state[1], rel=1e-6)


def test_the_drive_applies_the_torque_constant_error(params):
    """A stage 10 % strong under tau moves as the model under 1.1 tau, and records tau."""
    torque = lambda t: 0.03 * np.sin(2 * np.pi * 8 * t)  # noqa: E731
    strong = simulate(
        params,
        500,
        motor_torque=torque,
        sensors=EXACT,
        imperfections=StageImperfections(torque_constant_error=0.1),
    )
    model = simulate(params, 500, motor_torque=lambda t: 1.1 * torque(t), sensors=EXACT)
    np.testing.assert_allclose(strong.states, model.states, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(strong.motor_torque, torque(strong.times))


def test_extra_viscous_friction_adds_to_the_model_damping(params):
    stage = StageImperfections(motor_viscous_friction=2e-4, load_viscous_friction=50.0)
    truth = params.replace(motor_damping=params.motor_damping + 2e-4, load_damping=250.0)
    run = dict(motor_torque=0.02, external_force=10.0, sensors=EXACT)
    np.testing.assert_array_equal(
        simulate(params, 300, imperfections=stage, **run).states,
        simulate(truth, 300, **run).states,
    )


def test_a_perfect_stage_is_the_model(params):
    run = dict(motor_torque=0.02, external_force=10.0, sensors=EXACT)
    np.testing.assert_array_equal(
        simulate(params, 300, imperfections=StageImperfections(), **run).states,
        simulate(params, 300, **run).states,
    )


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("motor_coulomb_friction", -1e-3, "motor_coulomb_friction.*>= 0"),
        ("load_coulomb_friction", math.nan, "load_coulomb_friction.*finite"),
        ("load_stribeck_friction", -0.1, "load_stribeck_friction"),
        ("motor_stribeck_velocity", 0.0, "motor_stribeck_velocity.*> 0"),
        ("load_viscous_friction", -1.0, "load_viscous_friction"),
        ("torque_constant_error", -1.0, "torque_constant_error.*> -1"),
        ("torque_constant_error", "0.1", "torque_constant_error.*number"),
    ],
)
def test_imperfections_are_validated(field, value, match):
    with pytest.raises(ParameterError, match=match):
        StageImperfections(**{field: value})


def test_plant_refuses_what_is_not_imperfections(params):
    with pytest.raises(ParameterError, match="StageImperfections"):
        AxisPlant(params, imperfections={"load_coulomb_friction": 2.0})  # type: ignore[arg-type]
