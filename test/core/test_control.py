"""The zero-force controllers, against eq. (12), closed forms and physical limits.

The felt impedance is checked two independent ways: the linear closed loop's
driving-point impedance, and a least-squares fit of d_l = m a + b v to a
simulated hand (the two share only the plant model).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rfsea_core import (
    CONTROLLER_MODES,
    ActuatorParams,
    ParameterError,
    make_controller,
)
from rfsea_core import interaction as ia
from rfsea_core.scenarios import SCENARIOS
from test.core.core_support import TABLE_1

P = ActuatorParams()
BAND = np.linspace(0.1, 1.5, 30)
HOLD = ia.HandCoupling(2000.0, 50.0)


def felt(
    mode: str | None, motion: str = "slow_oscillation", quantized: bool = True, **settings: float
) -> ia.ApparentImpedance:
    controller = None if mode is None else make_controller(mode, P, **settings)
    result = ia.simulate_interaction(
        P, controller, ia.hand_motion(motion), HOLD, delay_samples=2, quantize_encoders=quantized
    )
    return ia.apparent_impedance(result)


def test_the_motor_off_feels_load_and_reflected_motor_at_low_frequency() -> None:
    # with the motor free, a slow push drags the load and the motor through the screw:
    # Z -> (Ml + Jm Nm^2) s + Bl + Bm Nm^2 (the spring barely moves)
    nm = TABLE_1["transmission_ratio"]
    mass = TABLE_1["load_mass"] + TABLE_1["motor_inertia"] * nm**2
    damping = TABLE_1["load_damping"] + TABLE_1["motor_damping"] * nm**2
    f = np.array([0.002, 0.005, 0.01])
    z = ia.driving_point_impedance(None, P, f)
    expected = damping + 2j * np.pi * f * mass
    assert np.allclose(z, expected, rtol=0.01)


def test_the_motor_off_is_passive_everywhere() -> None:
    f = np.logspace(-2, math.log10(450.0), 300)
    assert np.all(ia.driving_point_impedance(None, P, f).real > 0)


def test_the_spring_loop_leaves_about_the_loads_own_impedance() -> None:
    # eq. (12) with x_s = 0: d_l = Ml a_l + Bl v_l
    mass, damping = ia.fit_impedance(
        BAND, ia.driving_point_impedance(make_controller("spring", P), P, BAND, 2)
    )
    assert mass == pytest.approx(TABLE_1["load_mass"], rel=0.15)
    assert damping == pytest.approx(TABLE_1["load_damping"], rel=0.1)
    simulated = felt("spring")
    assert simulated.mass == pytest.approx(TABLE_1["load_mass"], rel=0.15)
    assert simulated.damping == pytest.approx(TABLE_1["load_damping"], rel=0.1)


def test_the_estimate_loop_takes_over_its_shares_of_the_loads_impedance() -> None:
    # eq. (12) with the spring pushing by -(gm Ml a + gb Bl v): the hand feels
    # (1 - gm) Ml and (1 - gb) Bl (plus what the spring part's own motion adds)
    # (the principle, with a stiff inner loop: kp 40; the default kp 5 tracks too slowly
    # for the spring to take over inertia, which the stiff grips of the range forbid anyway)
    stiff_inner = dict(force_gain=40.0, force_rate_gain=0.2, rate_cutoff_hz=100.0)
    for gm, gb in ((0.25, 0.5), (0.1, 0.3)):
        found = felt(
            "estimate",
            quantized=False,
            mass_compensation=gm,
            damping_compensation=gb,
            **stiff_inner,
        )
        assert found.mass == pytest.approx((1 - gm) * TABLE_1["load_mass"], rel=0.15)
        assert found.damping == pytest.approx((1 - gb) * TABLE_1["load_damping"], rel=0.1)


def test_the_estimate_loop_feels_lighter_than_the_spring_loop() -> None:
    spring, estimate = felt("spring"), felt("estimate")
    assert estimate.damping <= 0.6 * spring.damping
    assert estimate.rms_force < spring.rms_force


@pytest.mark.parametrize("mode", CONTROLLER_MODES)
def test_designs_survive_every_coupling_plant_error_and_delay(mode: str) -> None:
    controller = make_controller(mode, P)
    plants = [P] + [ia.perturbed(P, name, factor) for name, factor in ia.PLANT_ERRORS]
    for plant in plants:
        for coupling in ia.HAND_COUPLINGS:
            for delay in (2, 3):  # the live graph's loop delay (scripts/measure_loop_delay.py)
                loop = ia.closed_loop(controller, plant, coupling, delay)
                assert ia.is_stable(loop, coupled=True), (plant, coupling, delay)
    found = ia.margins(controller, P, ia.HandCoupling(10000.0, 10.0), 2)
    assert found.torque_gain_low < 0.8 and found.torque_gain_high > 1.5
    assert found.delay_ms >= 1.0


def test_an_unstable_design_is_found_unstable() -> None:
    # the same check must be able to fail: far too much mass compensation with a stiff grip
    controller = make_controller("estimate", P, mass_compensation=0.9, damping_compensation=0.9)
    loop = ia.closed_loop(controller, P, ia.HandCoupling(10000.0, 10.0), 2)
    assert not ia.is_stable(loop, coupled=True)


def test_the_analysis_agrees_with_the_simulation_on_the_felt_impedance() -> None:
    controller = make_controller("estimate", P)
    mass, damping = ia.fit_impedance(BAND, ia.driving_point_impedance(controller, P, BAND, 2))
    simulated = felt("estimate", quantized=False)
    assert simulated.mass == pytest.approx(mass, rel=0.1)
    assert simulated.damping == pytest.approx(damping, rel=0.1)


@pytest.mark.parametrize("mode", CONTROLLER_MODES)
def test_the_torque_is_finite_and_within_the_limit_whatever_comes_in(mode: str) -> None:
    controller = make_controller(mode, P, torque_limit=0.05)
    rng = np.random.default_rng(3)
    garbage = [math.nan, math.inf, -math.inf, 1e300, -1e300, 5.0, -5.0]
    outputs = []
    for k in range(3000):
        angle = rng.normal(0.0, 1.0) if k % 7 else garbage[k % len(garbage)]
        deformation = rng.normal(0.0, 1e-3) if k % 11 else garbage[(k // 11) % len(garbage)]
        outputs.append(controller.update(angle, deformation, tau_applied=rng.normal(0.0, 0.1)))
    outputs = np.array(outputs)
    assert np.all(np.isfinite(outputs))
    assert np.all(np.abs(outputs) <= 0.05)
    assert controller.status.rejected > 0
    assert controller.status.saturated > 0


def test_a_start_is_bumpless_from_the_applied_torque() -> None:
    controller = make_controller("spring", P, engage_s=0.05)
    sim = SCENARIOS["slow_push"].run(P, 1e-3)
    outputs = [
        controller.update(a, x, tau_applied=0.02 if k == 0 else None)
        for k, (a, x) in enumerate(zip(sim.motor_angle[:200], sim.spring_deformation[:200]))
    ]
    assert outputs[0] == pytest.approx(0.02)
    # the ramp spreads the hand-over over 50 samples: no step of more than the whole change / 10
    steps = np.abs(np.diff(outputs[:60]))
    assert steps.max() <= 0.1 * max(abs(outputs[55] - 0.02), 1e-3) + 2e-3


def test_irregular_stamps_and_a_long_gap_restart_cleanly() -> None:
    controller = make_controller("spring", P)
    stamps = np.cumsum(np.r_[0, np.full(100, 1_000_000), [400_000_000], np.full(100, 1_000_000)])
    for stamp in stamps:
        assert math.isfinite(controller.update(0.0, 0.0, stamp_ns=int(stamp)))
    assert controller.status.restarts == 2
    before = controller.status.rejected
    controller.update(0.0, 0.0, stamp_ns=int(stamps[-1]))  # same stamp again
    assert controller.status.rejected == before + 1


def test_an_untrusted_estimate_hands_over_to_the_spring_loop_and_back() -> None:
    controller = make_controller("estimate", P)
    angle, deformation = 0.0, 0.0  # the load at rest, nobody pushing
    for _ in range(600):
        controller.update(angle, deformation)
    assert controller.status.trusted
    assert controller.status.estimate_share == pytest.approx(1.0)
    # a corrupt spring reading (+1 mm: 141 N in 1 ms) is refused: the estimate loop steps aside
    before = controller.status.fallbacks
    torque = controller.update(angle, deformation + 1e-3)
    assert controller.status.fallbacks == before + 1
    assert not controller.status.trusted
    assert abs(torque) < 0.01
    shares = []
    for _ in range(400):
        controller.update(angle, deformation)
        shares.append(controller.status.estimate_share)
    assert min(shares) < 1.0 and shares[-1] == pytest.approx(1.0)


def test_a_clock_that_goes_back_restarts_instead_of_holding() -> None:
    # a bag played again or a restarted clock: the controller starts again from the sample,
    # as every observer does, rather than holding its last torque until time catches up
    controller = make_controller("spring", P)
    for k in range(100):
        controller.update(0.0, 1e-5, stamp_ns=1_000_000_000 + k * 1_000_000)
    restarts, rejected = controller.status.restarts, controller.status.rejected
    controller.update(0.0, 1e-5, stamp_ns=0)
    assert controller.status.restarts == restarts + 1
    assert controller.status.rejected == rejected
    controller.update(0.0, 1e-5, stamp_ns=1_000_000)
    assert controller.status.rejected == rejected


@pytest.mark.parametrize(
    "setting, value", [("dob_cutoff_hz", 0.0), ("force_gain", -1.0), ("torque_limit", math.nan)]
)
def test_bad_settings_are_refused_by_name(setting: str, value: float) -> None:
    with pytest.raises(ParameterError, match=setting):
        make_controller("spring", P, **{setting: value})


def test_unknown_modes_and_settings_are_refused() -> None:
    with pytest.raises(ParameterError, match="mode"):
        make_controller("admittance", P)
    with pytest.raises(ParameterError, match="dob_cutof"):
        make_controller("spring", P, dob_cutof_hz=10.0)


# -- issue 15: the whole grip range, the passivity controller, chatter ----------------------


@pytest.mark.parametrize("mode", CONTROLLER_MODES)
def test_the_stiff_grip_does_not_limit_cycle(mode: str) -> None:
    # 30 kN/m with 5 N s/m, 3 ms of delay, the torque limit and quantized encoders: a fast
    # push, then the hand held still; the load must come to rest
    controller = make_controller(mode, P)
    result = ia.simulate_interaction(
        P, controller, ia.PUSH_AND_HOLD, ia.STIFF_GRIP, delay_samples=3
    )
    assert not ia.limit_cycles(result)  # no saturation at the end, and any ring decays
    tail = result.time > result.time[-1] - 0.4
    assert np.max(np.abs(result.hand_force[tail])) < 10.0


def test_the_old_spring_design_limit_cycles_with_the_stiff_grip() -> None:
    # the check above can fail: the gains of before (kp 10, kd 0.02 s at 100 Hz) swing at
    # the torque limit with that grip, as the issue reports (4-5 Hz, 60-109 N)
    controller = make_controller(
        "spring", P, force_gain=10.0, force_rate_gain=0.02, rate_cutoff_hz=100.0
    )
    result = ia.simulate_interaction(
        P, controller, ia.PUSH_AND_HOLD, ia.STIFF_GRIP, delay_samples=3
    )
    assert ia.limit_cycles(result)
    tail = result.time > result.time[-1] - 0.4
    assert np.any(result.saturated[tail])


@pytest.mark.parametrize("mode", CONTROLLER_MODES)
def test_the_passivity_observer_reports_and_a_setting_turns_its_controller_off(mode: str) -> None:
    # in normal use (the firm hold, a slow reach) the loops are passive: the observer's
    # energy stays positive and its controller adds nothing, so off and on give one torque
    motion = ia.hand_motion("slow_reach")
    runs = {}
    for max_damping in (0.0, 500.0):
        controller = make_controller(mode, P, passivity_max_damping=max_damping)
        result = ia.simulate_interaction(P, controller, motion, HOLD, delay_samples=2)
        runs[max_damping] = (ia.apparent_impedance(result), controller.status)
    (felt_off, status_off), (felt_on, status_on) = runs.values()
    assert status_off.passivity_dissipated == 0.0 and status_off.passivity_damping == 0.0
    assert status_on.passivity_energy > 0.0
    # at most a brush (a few samples), which leaves what the hand feels as it was
    assert status_on.passivity_dissipated < 1e-4
    assert felt_on.mass == pytest.approx(felt_off.mass, rel=0.02)
    assert felt_on.damping == pytest.approx(felt_off.damping, rel=0.02)
    # the status keeps its fields' order, the new ones last
    assert status_on._fields[-3:] == (
        "passivity_energy",
        "passivity_dissipated",
        "passivity_damping",
    )
    assert status_on._fields[:9] == (
        "mode",
        "estimate_share",
        "trusted",
        "reaction",
        "reference",
        "fallbacks",
        "rejected",
        "saturated",
        "restarts",
    )


#: p99 of |torque step| with the firm hold, N m: what the loops achieve with the 1.41 N quantum
#: of the spring encoder (issue 15's target of 0.005 N m is not reached yet; see the benchmark)
CHATTER_BOUND = {"spring": 0.021, "estimate": 0.021}


@pytest.mark.parametrize("mode", CONTROLLER_MODES)
def test_the_torque_chatter_stays_within_its_bound(mode: str) -> None:
    result = ia.simulate_interaction(
        P, make_controller(mode, P), ia.hand_motion("fast_oscillation"), HOLD, delay_samples=2
    )
    steps = np.abs(np.diff(result.motor_torque))
    assert np.percentile(steps, 99) < CHATTER_BOUND[mode]
    # without quantization the same loop is smooth: the chatter is the encoder's, not the loop's
    exact = ia.simulate_interaction(
        P,
        make_controller(mode, P),
        ia.hand_motion("fast_oscillation"),
        HOLD,
        delay_samples=2,
        quantize_encoders=False,
    )
    assert np.percentile(np.abs(np.diff(exact.motor_torque)), 99) < 0.1 * CHATTER_BOUND[mode]
