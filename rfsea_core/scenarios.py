"""Force and torque profiles, the thesis's Sec. 4.3 simulation scenarios, and a calibration run."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from .command_guard import DriveLimits
from .control import make_controller
from .errors import ParameterError
from .identification import calibration_excitation
from .interaction import (
    Hand,
    HandCoupling,
    HandMotion,
    hand_motion,
    minimum_jerk,
    simulate_interaction,
)
from .params import ActuatorParams
from .plant import PERFECT_STAGE, SensorModel, SimulationResult, StageImperfections, simulate

Profile = Callable[[NDArray[np.float64]], NDArray[np.float64]]


def sinusoid(amplitude: float, frequency_hz: float) -> Profile:
    """Amplitude * sin(2 pi f t)."""
    return lambda t: amplitude * np.sin(2.0 * math.pi * frequency_hz * np.asarray(t))


def push(peak: float, duration_s: float, start_s: float = 0.2) -> Profile:
    """A human-like push: a raised-cosine bump of ``peak`` newtons lasting ``duration_s``."""

    def profile(t: NDArray[np.float64]) -> NDArray[np.float64]:
        phase = (np.asarray(t) - start_s) / duration_s
        inside = (phase >= 0.0) & (phase <= 1.0)
        return np.where(
            inside, 0.5 * peak * (1.0 - np.cos(2.0 * math.pi * np.clip(phase, 0, 1))), 0.0
        )

    return profile


def chirp(amplitude: float, start_hz: float, stop_hz: float, duration_s: float) -> Profile:
    """Linear chirp from ``start_hz`` to ``stop_hz`` over ``duration_s``."""
    rate = (stop_hz - start_hz) / duration_s
    return lambda t: (
        amplitude
        * np.sin(2.0 * math.pi * (start_hz * np.asarray(t) + 0.5 * rate * np.asarray(t) ** 2))
    )


def no_force(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Zero at every time (a scenario whose force comes from a hand)."""
    return np.zeros_like(np.asarray(t, dtype=np.float64))


@dataclass(frozen=True)
class Scenario:
    """A named simulation: external force and motor current profiles and a duration.

    With a ``hand`` the external force is the hand's (it moves along its
    motion and holds the load through its grip, :mod:`rfsea_core.interaction`)
    and the motor is off (``controller`` None) or driven by a zero-force
    controller of that mode whose command applies ``delay_samples`` later;
    ``external_force`` and ``motor_current`` are then unused.

    ``motor_torque`` (N m), when given, drives the motor instead of
    ``motor_current`` (A, times the torque constant).  ``stage`` is what the
    simulated stage has beyond the parameters it is run with (friction, a
    torque constant off; the recorded torque stays the commanded one); a
    hand scenario runs on the model's plant.
    """

    name: str
    description: str
    external_force: Profile
    motor_current: Profile | None
    duration_s: float
    hand: Hand | None = None
    controller: str | None = None
    delay_samples: int = 1
    motor_torque: Profile | None = None
    stage: StageImperfections = PERFECT_STAGE

    def on_stage(self, stage: StageImperfections) -> "Scenario":
        """The same scenario on a stage with these imperfections."""
        return dataclasses.replace(self, stage=stage)

    def with_duration(self, duration_s: float) -> "Scenario":
        """The same scenario run for ``duration_s`` seconds."""
        if not (math.isfinite(duration_s) and duration_s > 0.0):
            raise ParameterError(f"duration must be > 0 s, got {duration_s!r}")
        return dataclasses.replace(self, duration_s=float(duration_s))

    def run(
        self,
        params: ActuatorParams,
        dt: float = 1e-3,
        *,
        quantize: bool = True,
        sensors: SensorModel | None = None,
        seed: int = 0,
    ) -> SimulationResult:
        """Simulate the scenario on one axis (motor current times the torque constant).

        A hand scenario's encoders are quantized or exact as asked; it has no
        sensor noise (``sensors`` and ``seed`` apply to the others).
        """
        if self.hand is not None:
            controller = (
                None if self.controller is None else make_controller(self.controller, params, dt)
            )
            run = simulate_interaction(
                params,
                controller,
                self.hand.motion,
                self.hand.coupling,
                dt=dt,
                delay_samples=self.delay_samples,
                quantize_encoders=quantize if sensors is None else sensors.quantize,
            )
            return run.as_simulation()
        sensors = sensors or SensorModel(quantize=quantize)
        current = self.motor_current
        torque: Profile | float = 0.0
        if self.motor_torque is not None:
            torque = self.motor_torque
        elif current is not None:
            torque = lambda t: params.torque_constant * current(t)  # noqa: E731
        return simulate(
            params,
            int(round(self.duration_s / dt)),
            dt,
            motor_torque=torque,
            external_force=self.external_force,
            sensors=sensors,
            seed=seed,
            imperfections=self.stage,
        )


#: 1 Hz, 50 N external force; 8 Hz, 2 A motor drive (Sec. 4.3, Figs. 11-14).
THESIS_FORCE = sinusoid(50.0, 1.0)
THESIS_DRIVE = sinusoid(2.0, 8.0)

#: The hand's grip in the zero-force scenarios: a firm grip on the handle.
ZERO_FORCE_GRIP = HandCoupling(5000.0, 100.0)

#: The hand's motions of the zero-force scenarios (thesis Figs. 17-18): the slow push is the
#: interaction benchmark's; the fast one is quicker than the benchmark's so that, as in the
#: thesis (45 N, -1.04 m/s^2), the load's inertia dominates the gap (the drive's 0.068 N m
#: then saturates at the push's start and end).
ZERO_FORCE_PUSHES = {
    "slow": hand_motion("slow_push"),
    "fast": HandMotion(
        "thesis_fast_push", "-2 cm in 0.25 s (min. jerk)", 1.2, minimum_jerk(-0.02, 0.3, 0.25)
    ),
}

#: The calibration excitation of a Table 1 stage with the default drive limits (peak 80 % of
#: the 5 A current limit times Kt, travel within the default 0.1 m), for ``rfsea identify``.
CALIBRATION_TORQUE = calibration_excitation(
    ActuatorParams(),
    DriveLimits().max_torque(ActuatorParams().torque_constant),
    DriveLimits().travel_limit,
)


#: A stage with friction: 3 mN m of Coulomb friction at the motor (about 10 % of the 2 A
#: drive's 27 mN m), 2 N at the load.
FRICTION_STAGE = StageImperfections(motor_coulomb_friction=3e-3, load_coulomb_friction=2.0)

#: The same with a breakaway 30 % above the Coulomb level at rest (Stribeck).
STRIBECK_STAGE = dataclasses.replace(
    FRICTION_STAGE, motor_stribeck_friction=0.9e-3, load_stribeck_friction=0.6
)

#: Torque constants 10 % off the parameter file's, either way.
KT_HIGH_STAGE = StageImperfections(torque_constant_error=0.1)
KT_LOW_STAGE = StageImperfections(torque_constant_error=-0.1)

SCENARIOS: dict[str, Scenario] = {
    "thesis_no_drive": Scenario(
        "thesis_no_drive", "Fig. 11/13: 50 N at 1 Hz, motor not driven", THESIS_FORCE, None, 3.0
    ),
    "thesis_drive": Scenario(
        "thesis_drive",
        "Fig. 12/14: 50 N at 1 Hz, motor driven 2 A at 8 Hz",
        THESIS_FORCE,
        THESIS_DRIVE,
        3.0,
    ),
    "thesis_drive_friction": Scenario(
        "thesis_drive_friction",
        "case B on a stage with Coulomb friction: 3 mN m at the motor, 2 N at the load",
        THESIS_FORCE,
        THESIS_DRIVE,
        3.0,
        stage=FRICTION_STAGE,
    ),
    "thesis_drive_kt_high": Scenario(
        "thesis_drive_kt_high",
        "case B, the drive's torque constant 10 % above the parameter file's",
        THESIS_FORCE,
        THESIS_DRIVE,
        3.0,
        stage=KT_HIGH_STAGE,
    ),
    "thesis_drive_kt_low": Scenario(
        "thesis_drive_kt_low",
        "case B, the drive's torque constant 10 % below the parameter file's",
        THESIS_FORCE,
        THESIS_DRIVE,
        3.0,
        stage=KT_LOW_STAGE,
    ),
    "slow_push": Scenario(
        "slow_push",
        "slow human-like push, 12 N over 2 s, motor driven",
        push(12.0, 2.0),
        THESIS_DRIVE,
        3.0,
    ),
    "fast_push": Scenario(
        "fast_push", "fast push, 45 N over 0.5 s, motor driven", push(45.0, 0.5), THESIS_DRIVE, 1.5
    ),
    "chirp": Scenario(
        "chirp",
        "20 N chirp 0.2 to 5 Hz over 4 s (human force band), motor driven",
        chirp(20.0, 0.2, 5.0, 4.0),
        THESIS_DRIVE,
        4.0,
    ),
    "chirp_10hz": Scenario(
        "chirp_10hz",
        "20 N chirp 0.5 to 10 Hz over 4 s (stress case), motor driven",
        chirp(20.0, 0.5, 10.0, 4.0),
        THESIS_DRIVE,
        4.0,
    ),
    **{
        f"zero_force_{speed}_push{suffix}": Scenario(
            f"zero_force_{speed}_push{suffix}",
            f"Sec. 5.2, Fig. {figure}: {speed} hand push, "
            f"{motion.description.split(': ')[-1]} through a {ZERO_FORCE_GRIP.label} grip, {loop}",
            no_force,
            None,
            motion.duration_s,
            hand=Hand(motion, ZERO_FORCE_GRIP),
            controller=mode,
        )
        for speed, figure in (("slow", 17), ("fast", 18))
        for motion in (ZERO_FORCE_PUSHES[speed],)
        for suffix, mode, loop in (
            ("", "spring", "thesis's zero-force loop"),
            ("_estimate", "estimate", "estimate loop"),
        )
    },
    "calibration": Scenario(
        "calibration",
        f"identification run, load free: multisine torque {CALIBRATION_TORQUE.min_frequency_hz:g}-"
        f"{CALIBRATION_TORQUE.max_frequency_hz:g} Hz, period {CALIBRATION_TORQUE.period_s:g} s, "
        f"peak {CALIBRATION_TORQUE.peak_torque * 1e3:.1f} mN m (rfsea identify)",
        no_force,
        None,
        30.0,
        motor_torque=CALIBRATION_TORQUE,
    ),
}


def scenario(name: str) -> Scenario:
    """A scenario of :data:`SCENARIOS` by name."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ParameterError(
            f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}"
        ) from None
