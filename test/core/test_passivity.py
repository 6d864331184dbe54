"""Passivity observer and controller: energies against closed forms, an active loop made passive."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rfsea_core import ActuatorParams, InputError, ParameterError, make_controller
from rfsea_core import interaction as ia
from rfsea_core.passivity import PassivityController, PassivitySettings

P = ActuatorParams()
DT = 1e-3


def motion(frequency_hz: float, amplitude_m: float, seconds: float) -> tuple[np.ndarray, ...]:
    """Time, a load position that starts and ends at rest (sin^2 envelope), its velocity."""
    t = np.arange(int(round(seconds / DT))) * DT
    w, envelope_w = 2 * math.pi * frequency_hz, math.pi / seconds
    envelope = np.sin(envelope_w * t) ** 2
    position = amplitude_m * envelope * np.sin(w * t)
    velocity = amplitude_m * (
        envelope * w * np.cos(w * t)
        + 2 * envelope_w * np.sin(envelope_w * t) * np.cos(envelope_w * t) * np.sin(w * t)
    )
    return t, position, velocity


def observer(**settings: float) -> PassivityController:
    """The observer alone (no damping added), the whole band, no forgetting unless asked."""
    base = dict(max_damping=0.0, memory_s=math.inf)
    return PassivityController(P, PassivitySettings(**{**base, **settings}))


def test_a_pure_damper_port_has_the_energy_of_its_dissipation() -> None:
    # the load's own damping only (Ml ~ 0, the spring at rest, all of Bl credited): the
    # observed energy is int b v^2 dt, here against the exact velocity of the motion
    params = dataclasses.replace(P, load_mass=1e-9, spring_mass=1e-9)
    damper = PassivityController(
        params,
        PassivitySettings(
            max_damping=0.0,
            memory_s=math.inf,
            damping_credit=1.0,
        ),
    )
    t, position, velocity = motion(3.0, 0.01, 2.0)
    run = damper.run(position * P.transmission_ratio, np.zeros_like(t), DT)
    expected = np.cumsum(P.load_damping * velocity**2) * DT
    # the filter's |H|^2 at 3 Hz is 0.98 (critically damped, 30 Hz); its lag is a few ms
    assert run.energy[-1] == pytest.approx(expected[-1], rel=0.03)
    assert np.max(np.abs(run.energy - expected)) < 0.05 * expected[-1]
    assert np.all(np.diff(run.energy) > -1e-9)  # a damper only takes energy in


def test_a_mass_stores_and_returns_its_kinetic_energy() -> None:
    params = dataclasses.replace(P, load_damping=1e-9)
    mass = PassivityController(params, PassivitySettings(max_damping=0.0, memory_s=math.inf))
    t, position, velocity = motion(2.0, 0.01, 1.0)
    run = mass.run(position * P.transmission_ratio, np.zeros_like(t), DT)
    kinetic = 0.5 * P.load_mass * velocity**2
    # the filter delays the velocity by its group delay, 2 / (2 pi 30 Hz) ~ 11 ms
    assert np.max(run.energy) == pytest.approx(kinetic.max(), rel=0.02)
    lag = int(round(2 / (2 * math.pi * 30.0) / DT))
    assert np.max(np.abs(run.energy[lag:] - kinetic[:-lag])) < 0.05 * kinetic.max()
    assert abs(run.energy[-1]) < 1e-3 * kinetic.max()  # all of it back at rest


def test_a_spring_force_that_pushes_with_the_motion_is_seen_as_active() -> None:
    # the spring force realizing a negative damping -b v on the load: energy -int b v^2 dt
    params = dataclasses.replace(
        P, load_mass=1e-9, load_damping=1e-9, spring_mass=1e-9, spring_damping=1e-9
    )
    active = PassivityController(params, PassivitySettings(max_damping=0.0, memory_s=math.inf))
    t, position, velocity = motion(3.0, 0.01, 2.0)
    b = 150.0
    deformation = -b * velocity / P.spring_stiffness
    angle = (position - deformation) * P.transmission_ratio  # x_l = x_s + theta_m / Nm
    run = active.run(angle, deformation, DT)
    expected = -np.cumsum(b * velocity**2) * DT
    assert run.energy[-1] == pytest.approx(expected[-1], rel=0.03)


def test_forgetting_is_a_geometric_series() -> None:
    # a constant power P into a reservoir that forgets: R_n = P dt (1 - l^n) / (1 - l)
    params = dataclasses.replace(P, load_mass=1e-9, spring_mass=1e-9)
    memory = 0.2
    damper = PassivityController(
        params,
        PassivitySettings(max_damping=0.0, memory_s=memory, damping_credit=1.0),
    )
    v = 0.05
    n = 1500
    position = v * np.arange(n) * DT
    run = damper.run(position * P.transmission_ratio, np.zeros(n), DT)
    power = P.load_damping * v * v
    keep = math.exp(-DT / memory)
    k = np.arange(1, n + 1)
    expected = power * DT * (1 - keep**k) / (1 - keep)
    # the filter starts at rest and reaches the ramp's velocity after ~11 ms; the energy
    # it missed then is forgotten like any other (e^-5 of it after 1 s)
    settled = slice(1000, None)
    np.testing.assert_allclose(run.energy[settled], expected[settled], rtol=0.01)
    assert run.energy[-1] == pytest.approx(power * DT / (1 - keep), rel=0.01)


def test_chunks_equal_one_batch(rng) -> None:
    t, position, _ = motion(5.0, 0.004, 1.0)
    deformation = rng.normal(0.0, 2e-5, t.size)
    angle = (position - deformation) * P.transmission_ratio
    settings = PassivitySettings(damping_credit=0.0, memory_s=0.05)  # often active
    batch = PassivityController(P, settings).run(angle, deformation, DT)
    assert np.count_nonzero(batch.damping) > 50
    chunked = PassivityController(P, settings)
    parts = [
        chunked.run(angle[i], deformation[i], DT) for i in np.array_split(np.arange(t.size), 7)
    ]
    for name in ("energy", "port_force", "velocity", "damping", "added_force"):
        np.testing.assert_array_equal(
            np.concatenate([getattr(p, name) for p in parts]), getattr(batch, name)
        )
    assert parts[-1].state == batch.state
    streamed = PassivityController(P, settings)
    added = [streamed.update(a, x, DT) for a, x in zip(angle, deformation)]
    np.testing.assert_array_equal(added, batch.added_force)


def test_the_controller_dissipates_only_while_the_energy_is_negative() -> None:
    t, position, velocity = motion(3.0, 0.01, 2.0)
    b = 150.0
    deformation = -b * velocity / P.spring_stiffness
    angle = (position - deformation) * P.transmission_ratio
    controller = PassivityController(P, PassivitySettings())
    run = controller.run(angle, deformation, DT)
    active = run.damping > 0
    assert np.all(run.energy[active] < 0) and np.all(run.added_force[~active] == 0)
    # the damping force opposes the motion, and stays within its bounds
    assert np.all(run.added_force[active] * run.velocity[active] > 0)
    assert np.max(run.damping) <= controller.settings.max_damping
    assert np.max(np.abs(run.added_force)) <= controller.settings.max_force_n
    assert run.state.dissipated > 0


def test_a_deliberately_active_loop_is_made_passive() -> None:
    # the estimate loop told to take over 1.6 Bl: the hand would feel -0.6 Bl, a negative
    # damping, and with a light grip the loop runs away into the torque limit.  With the
    # passivity controller the energy the hand has put in (the true one, from the
    # simulation's hand force and load velocity) stays about non-negative, and the load
    # comes to rest when the hand does.
    hand, grip = ia.hand_motion("slow_reach"), ia.HandCoupling(2000.0, 20.0)
    runs = {}
    for max_damping in (0.0, 500.0):
        controller = make_controller(
            "estimate",
            P,
            mass_compensation=0.0,
            damping_compensation=1.6,
            passivity_max_damping=max_damping,
        )
        result = ia.simulate_interaction(P, controller, hand, grip, delay_samples=2)
        true_energy = np.cumsum(result.hand_force * result.load_velocity) * DT
        tail = result.time > result.time[-1] - 0.5
        runs[max_damping] = (true_energy, np.ptp(result.hand_force[tail]), controller.status)
    (energy_off, swing_off, status_off), (energy_on, swing_on, status_on) = runs.values()
    assert status_off.passivity_dissipated == 0.0
    assert np.min(energy_off) < -0.2 and swing_off > 10.0  # active: it swings on
    assert energy_off[-1] < -0.2  # and has given the hand a net 0.2 J and more
    assert status_on.passivity_dissipated > 0.0
    assert np.min(energy_on) > 0.5 * np.min(energy_off) and swing_on < 0.2 * swing_off
    assert energy_on[-1] > -0.05  # about passive over the run (the tolerance is 0.02 J)


@pytest.mark.parametrize(
    "name, value",
    [("cutoff_hz", 0.0), ("memory_s", -1.0), ("max_damping", math.nan), ("damping_credit", 1.5)],
)
def test_bad_settings_are_refused_by_name(name: str, value: float) -> None:
    with pytest.raises(ParameterError, match=name):
        PassivitySettings(**{name: value})


def test_bad_arrays_are_refused() -> None:
    controller = PassivityController(P)
    with pytest.raises(InputError, match="one length"):
        controller.run(np.zeros(3), np.zeros(4), DT)
    with pytest.raises(InputError, match="interval_s"):
        controller.run(np.zeros(3), np.zeros(3), 0.0)
