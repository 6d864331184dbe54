"""Force profiles and the named simulation scenarios."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate, signal

from rfsea_core import ActuatorParams, ParameterError, SensorModel
from rfsea_core.evaluation import load_motion
from rfsea_core.scenarios import (
    SCENARIOS,
    THESIS_DRIVE,
    THESIS_FORCE,
    chirp,
    push,
    scenario,
    sinusoid,
)


def test_sinusoid():
    profile = sinusoid(3.0, 4.0)
    t = np.array([0.0, 1 / 16, 1 / 8, 3 / 16])
    np.testing.assert_allclose(profile(t), [0.0, 3.0, 0.0, -3.0], atol=1e-12)


@pytest.mark.parametrize(
    "peak, duration, start", [(12.0, 2.0, 0.2), (45.0, 0.5, 0.2), (5.0, 0.1, 0.0)]
)
def test_push_is_a_raised_cosine_bump(peak, duration, start):
    profile = push(peak, duration, start)
    t = np.linspace(start - 0.5, start + duration + 0.5, 200_001)
    values = profile(t)
    assert values.max() == pytest.approx(peak, rel=1e-9)
    assert t[np.argmax(values)] == pytest.approx(start + duration / 2, abs=1e-4)
    assert profile(np.array(start + duration / 4)) == pytest.approx(peak / 2, rel=1e-12)
    outside = (t < start) | (t > start + duration)
    np.testing.assert_array_equal(values[outside], 0.0)
    assert np.all(values >= 0.0)
    # a raised cosine of height P over D has the area P D / 2 and no jumps
    assert integrate.trapezoid(values, t) == pytest.approx(peak * duration / 2, rel=1e-6)
    assert np.abs(np.diff(values)).max() < peak * 1e-3


@pytest.mark.parametrize(
    "start_hz, stop_hz, duration", [(0.2, 5.0, 4.0), (0.5, 10.0, 4.0), (8.0, 1.0, 2.0)]
)
def test_chirp_is_a_linear_sweep(start_hz, stop_hz, duration):
    t = np.linspace(0.0, duration, 40_001)
    profile = chirp(20.0, start_hz, stop_hz, duration)
    # scipy's linear chirp is cos(phase + phi); phi = -90 deg makes it a sine from 0
    expected = 20.0 * signal.chirp(t, start_hz, duration, stop_hz, method="linear", phi=-90)
    np.testing.assert_allclose(profile(t), expected, rtol=0, atol=1e-9)
    # instantaneous frequency from the spacing of zero crossings (half periods)
    values = profile(t)
    i = np.flatnonzero(np.sign(values[1:]) != np.sign(values[:-1]))
    crossings = t[i] - values[i] * (t[i + 1] - t[i]) / (values[i + 1] - values[i])
    crossings = crossings[crossings > 1e-6]
    midpoints = 0.5 * (crossings[1:] + crossings[:-1])
    measured = 0.5 / np.diff(crossings)
    linear = start_hz + (stop_hz - start_hz) * midpoints / duration
    assert crossings.size > 10
    np.testing.assert_allclose(measured, linear, rtol=0.02)


def test_thesis_signals_are_sec_4_3():
    t = np.linspace(0.0, 3.0, 3001)
    np.testing.assert_allclose(THESIS_FORCE(t), 50.0 * np.sin(2 * np.pi * t), atol=1e-12)
    np.testing.assert_allclose(THESIS_DRIVE(t), 2.0 * np.sin(2 * np.pi * 8 * t), atol=1e-12)


@pytest.mark.parametrize("name, drive", [("thesis_no_drive", False), ("thesis_drive", True)])
def test_thesis_scenarios_run_what_they_describe(name, drive):
    p = ActuatorParams(torque_constant=0.02)
    sc = scenario(name)
    assert sc.name == name and sc.duration_s == 3.0
    sim = sc.run(p, quantize=False)
    t = np.arange(3000) * 1e-3
    np.testing.assert_array_equal(sim.stamps_ns, np.arange(3000) * 1_000_000)
    np.testing.assert_allclose(sim.external_force, 50.0 * np.sin(2 * np.pi * t), atol=1e-12)
    expected_torque = 0.02 * 2.0 * np.sin(2 * np.pi * 8 * t) if drive else np.zeros(3000)
    np.testing.assert_allclose(sim.motor_torque, expected_torque, atol=1e-15)
    np.testing.assert_array_equal(sim.motor_angle, sim.states[:, 0])


@pytest.mark.parametrize(
    "name, peak, duration", [("slow_push", 12.0, 2.0), ("fast_push", 45.0, 0.5)]
)
def test_push_scenarios_peak_and_last_as_described(name, peak, duration):
    sc = scenario(name)
    t = np.arange(int(round(sc.duration_s * 1e4))) * 1e-4
    force = sc.external_force(t)
    assert force.max() == pytest.approx(peak, rel=1e-6)
    support = t[force > 0]
    assert support[-1] - support[0] == pytest.approx(duration, abs=2e-4)
    assert support[-1] < sc.duration_s  # the push ends inside the record
    assert sc.motor_current is THESIS_DRIVE


@pytest.mark.parametrize(
    "name, start_hz, stop_hz", [("chirp", 0.2, 5.0), ("chirp_10hz", 0.5, 10.0)]
)
def test_chirp_scenarios_sweep_as_described(name, start_hz, stop_hz):
    sc = scenario(name)
    t = np.linspace(0.0, sc.duration_s, 4001)
    expected = 20.0 * signal.chirp(t, start_hz, 4.0, stop_hz, method="linear", phi=-90)
    np.testing.assert_allclose(sc.external_force(t), expected, atol=1e-9)


def test_scenario_run_respects_dt_and_sensors():
    p = ActuatorParams()
    sc = scenario("fast_push")
    sim = sc.run(p, dt=2e-3, quantize=True)
    assert sim.stamps_ns.size == int(round(sc.duration_s / 2e-3))
    assert np.all(sim.stamps_ns[1:] - sim.stamps_ns[:-1] == 2_000_000)
    counts = sim.spring_deformation / p.spring_deformation_quantum
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    noisy = sc.run(p, sensors=SensorModel(quantize=False, load_cell_noise_std=1.0), seed=1)
    assert np.std(noisy.load_cell - noisy.external_force) == pytest.approx(1.0, rel=0.15)


def test_every_scenario_runs():
    p = ActuatorParams()
    for name, sc in SCENARIOS.items():
        assert scenario(name) is sc and sc.description
        sim = sc.run(p, quantize=True)
        assert sim.stamps_ns.size == int(round(sc.duration_s * 1e3))
        assert np.all(np.isfinite(sim.states))


@pytest.mark.parametrize("name", ["thesis", "", "Chirp"])
def test_unknown_scenario_is_refused(name):
    with pytest.raises(
        ParameterError, match=f"unknown scenario {name!r}; choose one of thesis_no_drive"
    ):
        scenario(name)


# -- Sec. 5.2: zero-force control under a hand push ---------------------------------------

ZERO_FORCE = [name for name in SCENARIOS if name.startswith("zero_force_")]


@pytest.mark.parametrize("name", ZERO_FORCE)
def test_zero_force_scenarios_drive_the_motor_within_its_limit(name):
    p = ActuatorParams()
    sim = scenario(name).run(p)
    assert np.max(np.abs(sim.motor_torque)) <= 0.068 + 1e-12
    assert np.max(np.abs(sim.motor_torque)) > 0.01  # the controller, not the motor off
    np.testing.assert_array_equal(sim.load_cell, sim.external_force)  # the hand's force
    counts = sim.motor_angle / p.motor_angle_quantum
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)


def test_the_load_motion_is_the_derivative_of_the_load_position():
    # independent of the model's derivative: differences of the states' load position
    p = ActuatorParams()
    sim = scenario("zero_force_fast_push").run(p, dt=1e-3, quantize=False)
    motion = load_motion(sim, p)
    n = p.transmission_ratio
    position = sim.states[:, 1] + sim.states[:, 0] / n
    inner = slice(5, -5)
    np.testing.assert_allclose(
        motion.velocity[inner], np.gradient(position, 1e-3)[inner], atol=2e-3
    )
    np.testing.assert_allclose(
        motion.acceleration[inner], np.gradient(motion.velocity, 1e-3)[inner], atol=0.1
    )
    # eq. (12): the gap is the load's and the carriage's reaction
    np.testing.assert_allclose(
        motion.gap,
        motion.inertia_force + motion.damping_force + motion.carriage_force,
        atol=1e-6 * np.max(np.abs(motion.gap)),
    )


def test_the_theses_explanations_of_the_gap_hold_in_the_pushes():
    """Sec. 5.2: slow push, the gap is about Bl v; fast push, Ml a is most of it."""
    p = ActuatorParams()
    slow = load_motion(scenario("zero_force_slow_push").run(p), p)
    k = int(np.argmax(np.abs(slow.velocity)))
    assert -0.05 < slow.velocity[k] < -0.025  # the thesis: about -0.03 m/s
    assert slow.damping_force[k] == pytest.approx(slow.gap[k], rel=0.1)
    # Ml a over +-25 ms about that instant: a sample's acceleration carries the encoders' noise
    around = slice(k - 25, k + 26)
    assert abs(np.mean(slow.inertia_force[around])) < 0.1 * abs(slow.gap[k])
    fast = load_motion(scenario("zero_force_fast_push").run(p), p)
    k = int(np.argmax(np.abs(fast.gap)))
    assert fast.acceleration[k] == pytest.approx(-1.04, rel=0.15)  # the thesis's instant
    assert abs(fast.inertia_force[k]) > 2 * abs(fast.damping_force[k])
    assert abs(fast.inertia_force[k]) > 0.5 * abs(fast.gap[k])
