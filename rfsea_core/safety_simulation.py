"""Faults between a hand-held axis and its driver: what the hand feels, with the safety layer.

:func:`simulate_fault` runs the interaction simulation of
:mod:`rfsea_core.interaction` (the full RFSEA model, the hand through its grip
in the continuous dynamics, quantized encoders) with the driver's side as the
actuator driver runs it: each sample goes first to the
:class:`~rfsea_core.safety.SafetyMonitor`, then, if accepted and the axis not
stopped, to the zero-force controller; the torque is clipped to the drive's
limit and is zero while a protective stop is latched.  A fault from
:data:`FAULTS` corrupts what the driver receives (the plant itself is
untouched): the hand force, the torque and the stop are what the fault tests
and ``scripts/fault_injection.py`` measure.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .control import ZeroForceController
from .errors import ParameterError
from .interaction import HandCoupling, HandMotion, _load_rows, coupled_plant
from .model import zoh
from .params import ActuatorParams
from .plant import quantize
from .safety import SafetyLimits, SafetyMonitor

Reading = tuple[int, float, float]  # stamp ns, motor angle rad, spring deformation m


class Fault(NamedTuple):
    """A corruption of the readings from ``start_s`` on (``corrupt`` maps a reading)."""

    name: str
    description: str
    corrupt: Callable[[Reading, Reading], Reading]  # (reading now, reading at the start) -> seen


def _stuck_spring(now: Reading, start: Reading) -> Reading:
    return now[0], now[1], start[2]


def _sign_flipped_spring(now: Reading, start: Reading) -> Reading:
    return now[0], now[1], -now[2]


def _stuck_motor(now: Reading, start: Reading) -> Reading:
    return now[0], start[1], now[2]


def _sign_flipped_motor(now: Reading, start: Reading) -> Reading:
    return now[0], 2.0 * start[1] - now[1], now[2]


def _frozen_stamps(now: Reading, start: Reading) -> Reading:
    return start[0], now[1], now[2]


def _backwards_stamps(now: Reading, start: Reading) -> Reading:
    return 2 * start[0] - now[0], now[1], now[2]


#: The sensor faults by name.
FAULTS: dict[str, Fault] = {
    fault.name: fault
    for fault in (
        Fault("spring_encoder_stuck", "the spring encoder holds its reading", _stuck_spring),
        Fault(
            "spring_encoder_sign", "the spring encoder counts the wrong way", _sign_flipped_spring
        ),
        Fault("motor_encoder_stuck", "the motor encoder holds its reading", _stuck_motor),
        Fault("motor_encoder_sign", "the motor encoder counts the wrong way", _sign_flipped_motor),
        Fault("stamps_frozen", "every stamp is the same", _frozen_stamps),
        Fault("stamps_backwards", "stamps run backwards", _backwards_stamps),
    )
}

#: Faults of delivery rather than of values: a stall of ``STALL_S`` then the samples in one burst.
STALL_FAULT = "stall_then_burst"
STALL_S = 1.0


class FaultRun(NamedTuple):
    """One run: traces per sample and the safety layer's verdict."""

    t: NDArray[np.float64]  # s
    hand_force: NDArray[np.float64]  # N, the force between hand and load
    torque: NDArray[np.float64]  # N m, applied
    load_position: NDArray[np.float64]  # m
    stop_s: float  # when the protective stop latched, s (NaN: never)
    cause: str  # its cause ("" if none)

    def peak_hand_force(self, after_s: float = 0.0) -> float:
        """Largest |hand force| from ``after_s`` on, N."""
        return float(np.max(np.abs(self.hand_force[self.t >= after_s]), initial=0.0))

    def last_torque_s(self) -> float:
        """The time of the last non-zero torque, s (NaN: the torque was always zero)."""
        nonzero = np.flatnonzero(self.torque != 0.0)
        return float(self.t[nonzero[-1]]) if nonzero.size else math.nan


def simulate_fault(
    params: ActuatorParams,
    controller: ZeroForceController,
    motion: HandMotion,
    coupling: HandCoupling,
    fault: str | None,
    *,
    fault_s: float = 2.0,
    dt: float = 1e-3,
    limits: SafetyLimits = SafetyLimits(),
    travel_limit_m: float = 0.1,
    delay_samples: int = 1,
    drive_watchdog_s: float = 0.1,
    tick_s: float = 0.01,
    plant: ActuatorParams | None = None,
    torque_constant_error: float = 0.0,
) -> FaultRun:
    """Run ``motion`` with ``fault`` (a :data:`FAULTS` name, :data:`STALL_FAULT` or None).

    The controller's torque of sample k is applied from sample k +
    ``delay_samples``.  During a stall the drive holds its last torque for
    ``drive_watchdog_s`` (its own watchdog), and the driver's stall check
    runs every ``tick_s`` of the steady clock.  ``plant`` is the true stage
    (default ``params``, what the driver and the controller assume) and the
    drive applies (1 + ``torque_constant_error``) times the recorded torque.
    """
    if fault is not None and fault not in FAULTS and fault != STALL_FAULT:
        known = ", ".join([*FAULTS, STALL_FAULT])
        raise ParameterError(f"unknown fault {fault!r}; known: {known}")
    truth = params if plant is None else plant
    a, b = coupled_plant(truth, coupling)
    ad, bd = zoh(a, b[:, :3], dt)
    position_row, velocity_row = _load_rows(truth)
    steps = int(round(motion.duration_s / dt))
    t = np.arange(steps, dtype=np.float64) * dt
    hand_x, hand_v = motion.trajectory(t)
    kh, bh = coupling
    limit = controller.settings.torque_limit
    monitor = SafetyMonitor(params, limits, travel_limit_m, limit)
    monitor.arm(0.0)
    controller.reset()
    x = np.zeros(4)
    pending = [0.0] * delay_samples
    applied = command = 0.0
    last_command_s = 0.0
    start: Reading | None = None
    backlog: list[tuple[Reading, float]] = []
    next_tick = 0.0
    stop_s, cause = math.nan, ""
    hand = np.empty(steps)
    torque_trace = np.empty(steps)
    position = np.empty(steps)
    zero_position: float | None = None
    n = params.transmission_ratio
    for k in range(steps):
        now = t[k]
        angle = float(quantize(x[0], params.motor_angle_quantum))
        deformation = float(quantize(x[1], params.spring_deformation_quantum))
        reading: Reading = (int(round(now * 1e9)), angle, deformation)
        deliveries: list[tuple[Reading, float]] = []
        if fault is not None and now >= fault_s:
            if start is None:
                start = reading
            if fault == STALL_FAULT:
                if now < fault_s + STALL_S:
                    backlog.append((reading, applied))
                else:
                    deliveries = [*backlog, (reading, applied)]
                    backlog = []
            else:
                deliveries = [(FAULTS[fault].corrupt(reading, start), applied)]
        else:
            deliveries = [(reading, applied)]
        for (stamp, seen_angle, seen_deformation), applied_then in deliveries:
            load = seen_deformation + seen_angle / n
            if zero_position is None:
                zero_position = load
            verdict = monitor.on_sample(
                stamp, now, seen_angle, seen_deformation, applied_then, load - zero_position
            )
            if verdict.stopped:
                command = 0.0
            elif verdict.accepted:
                command = controller.update(
                    seen_angle, seen_deformation, stamp_ns=stamp, tau_applied=applied_then
                )
                last_command_s = now
        if now >= next_tick:
            monitor.on_tick(now)
            next_tick = now + tick_s
        if monitor.stopped:
            command = 0.0
            if math.isnan(stop_s):
                stop_s, cause = now, monitor.cause
        pending.append(max(-limit, min(limit, command)))
        applied = pending.pop(0)
        if monitor.stopped or now - last_command_s > drive_watchdog_s:
            applied = 0.0
        u = np.array([(1.0 + torque_constant_error) * applied, hand_x[k], hand_v[k]])
        xl, vl = float(position_row @ x), float(velocity_row @ x)
        hand[k] = kh * (hand_x[k] - xl) + bh * (hand_v[k] - vl)
        torque_trace[k] = applied
        position[k] = xl
        x = ad @ x + bd @ u
    return FaultRun(t, hand, torque_trace, position, stop_s, cause)
