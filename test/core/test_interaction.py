"""The hand model and the felt-impedance fit: closed forms and independent computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rfsea_core import ActuatorParams, AxisPlant, InputError, SensorModel
from rfsea_core import interaction as ia


def test_the_streaming_fit_equals_a_batch_least_squares_fit(rng) -> None:
    velocity = rng.normal(0.0, 0.1, 2000)
    acceleration = rng.normal(0.0, 1.0, 2000)
    force = 22.0 * acceleration + 180.0 * velocity + rng.normal(0.0, 0.5, 2000)
    one_by_one = ia.ImpedanceFit()
    for f, v, a in zip(force, velocity, acceleration):
        one_by_one.add(f, v, a)
    in_chunks = ia.ImpedanceFit()
    for part in np.array_split(np.arange(2000), 7):
        in_chunks.add_many(force[part], velocity[part], acceleration[part])
    design = np.column_stack([acceleration, velocity])
    (mass, damping), *_ = np.linalg.lstsq(design, force, rcond=None)
    residual = math.sqrt(np.mean((force - design @ [mass, damping]) ** 2))
    for fit in (one_by_one.result(), in_chunks.result()):
        assert fit.mass == pytest.approx(mass, rel=1e-9)
        assert fit.damping == pytest.approx(damping, rel=1e-9)
        assert fit.fit_residual == pytest.approx(residual, rel=1e-6)
        assert fit.rms_force == pytest.approx(math.sqrt(np.mean(force**2)), rel=1e-9)
        assert fit.peak_force == pytest.approx(np.max(np.abs(force)))
    assert mass == pytest.approx(22.0, rel=0.02) and damping == pytest.approx(180.0, rel=0.02)


def test_the_fit_refuses_too_little_motion() -> None:
    fit = ia.ImpedanceFit()
    with pytest.raises(InputError, match="at least two samples"):
        fit.result()
    for _ in range(10):
        fit.add(1.0, 0.0, 0.0)
    with pytest.raises(InputError, match="load moving"):
        fit.result()
    with pytest.raises(InputError, match="one shape"):
        fit.add_many([1.0, 2.0], [0.1], [0.2, 0.3])


def test_the_hand_pulls_through_its_grip() -> None:
    hand = ia.Hand(ia.hand_motion("slow_reach"), ia.HandCoupling(2000.0, 50.0))
    t = 1.3
    position, velocity = hand.motion.trajectory(np.array([t]))
    expected = 2000.0 * (position[0] - 0.01) + 50.0 * (velocity[0] - 0.02)
    assert hand.force(t, 0.01, 0.02) == pytest.approx(expected)
    assert hand.force(0.0, 0.0, 0.0) == 0.0  # at rest where it starts


def test_the_plants_load_velocity_and_acceleration_match_its_own_motion() -> None:
    # independent: finite differences of the true load position over fine samples
    dt = 1e-5
    plant = AxisPlant(ActuatorParams(), dt, sensors=SensorModel(quantize=False))
    positions, velocities, accelerations = [], [], []
    for k in range(4000):
        torque, force = 0.03 * math.sin(2 * math.pi * 8 * k * dt), 20.0
        positions.append(plant.load_position)
        velocities.append(plant.load_velocity)
        accelerations.append(plant.load_acceleration(torque, force))
        plant.step(torque, force)
    positions_array = np.array(positions)
    numeric_velocity = np.gradient(positions_array, dt)
    numeric_acceleration = np.gradient(np.array(velocities), dt)
    inner = slice(10, -10)
    scale_v = np.max(np.abs(velocities))
    scale_a = np.max(np.abs(accelerations))
    np.testing.assert_allclose(
        np.array(velocities)[inner], numeric_velocity[inner], atol=1e-3 * scale_v
    )
    np.testing.assert_allclose(
        np.array(accelerations)[inner], numeric_acceleration[inner], atol=2e-2 * scale_a
    )


def test_a_forgetting_fit_follows_a_change_and_weighs_as_it_says(rng) -> None:
    # the first half is one impedance, the second another: a fit over the last ~500
    # samples sees the second one only; one by one equals in chunks
    n = 4000
    velocity = rng.normal(0.0, 0.1, n)
    acceleration = rng.normal(0.0, 1.0, n)
    mass = np.where(np.arange(n) < n // 2, 80.0, 20.0)
    force = mass * acceleration + 150.0 * velocity
    single, chunked = ia.ImpedanceFit(memory_samples=500), ia.ImpedanceFit(memory_samples=500)
    for f, v, a in zip(force, velocity, acceleration):
        single.add(f, v, a)
    for part in np.array_split(np.arange(n), 9):
        chunked.add_many(force[part], velocity[part], acceleration[part])
    # independent: weighted least squares with weights (1 - 1/500)^age
    weights = (1 - 1 / 500) ** np.arange(n - 1, -1, -1)
    design = np.column_stack([acceleration, velocity]) * np.sqrt(weights)[:, None]
    (m, b), *_ = np.linalg.lstsq(design, force * np.sqrt(weights), rcond=None)
    for fit in (single.result(), chunked.result()):
        assert fit.mass == pytest.approx(m, rel=1e-9) and fit.damping == pytest.approx(b, rel=1e-9)
    assert m == pytest.approx(20.0, rel=0.1)  # the old half weighs e^-4 and less
    whole = ia.ImpedanceFit()
    whole.add_many(force, velocity, acceleration)
    assert 40.0 < whole.result().mass < 60.0  # the whole run mixes the two
    with pytest.raises(InputError, match="memory_samples"):
        ia.ImpedanceFit(memory_samples=0.5)


def synthetic_run(force: np.ndarray, saturated: np.ndarray | None = None) -> ia.InteractionResult:
    """An interaction result with only the hand force (and the clipping flags) filled in."""
    n = force.size
    zeros = np.zeros(n)
    flags = np.zeros(n, dtype=bool) if saturated is None else saturated
    t = np.arange(n) * 1e-3
    return ia.InteractionResult(
        t, zeros, zeros, zeros, force, zeros, zeros, flags, 0.068, zeros, zeros, np.zeros((n, 4))
    )


def test_a_sustained_swing_is_a_limit_cycle_and_a_decaying_ring_is_not() -> None:
    t = np.arange(2000) * 1e-3
    swing = 20.0 * np.sin(2 * math.pi * 4.5 * t)
    assert ia.limit_cycles(synthetic_run(swing))
    ring = 20.0 * np.exp(-t / 0.3) * np.sin(2 * math.pi * 4.5 * t)  # e^-(0.4/0.3): 0.26 a window
    assert not ia.limit_cycles(synthetic_run(ring))
    still = 5.0 + 0.3 * np.sin(2 * math.pi * 40 * t)  # a held force with a little noise
    assert not ia.limit_cycles(synthetic_run(still))
    clipped = np.zeros(2000, dtype=bool)
    clipped[-10] = True
    assert ia.limit_cycles(synthetic_run(np.zeros(2000), clipped))
    with pytest.raises(InputError, match="two windows"):
        ia.limit_cycles(synthetic_run(np.zeros(500)))


def test_the_grip_range_spans_a_relaxed_hold_to_a_stiff_grip() -> None:
    stiffness = [c.stiffness for c in ia.HAND_COUPLINGS]
    damping = [c.damping for c in ia.HAND_COUPLINGS]
    assert min(stiffness) == 500.0 and max(stiffness) == 30000.0
    assert min(damping) == 5.0 and max(damping) == 100.0
    assert ia.STIFF_GRIP in ia.HAND_COUPLINGS
