"""Time-domain passivity of the interaction port: an observer of its energy, a damping controller.

A hand holding the load is stable with any (passive) grip if the device it
holds is passive at the port where the two meet: the energy the hand has put
into the device, E(t) = int_0^t d_l v_l dt (d_l the hand's force on the load,
v_l the load's velocity), never goes below what the device stored at the
start.  The zero-force loops are not passive at every frequency: cancelling
the motor's ~395 kg of reflected inertia with 2-3 ms of command delay leaves
a negative real part of the driving-point impedance around 5-8 Hz (about
-Mr w^2 T), where a stiff grip with little damping (30 kN/m on ~30 kg)
puts its own mode.

Ryu & Hannaford ("Time domain passivity control of haptic interfaces", IEEE
T-RA 18(1), 2002) watch E in the time domain (the passivity observer, PO)
and, only while it is negative, add a variable damping that dissipates the
excess (the passivity controller, PC).  This module does that on one axis.

The port force
--------------
The controller has no load cell; it estimates d_l from eq. (12)::

    d_l = Ks x_s + Ms x_s'' + Bs x_s' + Ml x_l'' + Bl x_l'

the spring force it measures plus the load's and the carriage's reactions
(the load force observer's sum, x_l = x_s + theta_m / Nm).  That holds for
either loop: it is the mechanics, not the control law.  The port power is
then P = d_l v_l.  Its inertial part Ml x_l'' v_l is the rate of the load's
kinetic energy and is counted as that state, 1/2 Ml v_l^2, not integrated
(so no drift and no double differentiation of the load's position); the
load's own damping Bl v_l^2 is credited only by ``damping_credit`` (0.7: the
design must hold with Bl 30 % lower than Table 1, and an observer that
credits more dissipation than there is misses activity).  Positions, rates
and accelerations come from one critically damped state-variable filter at
``cutoff_hz`` applied to x_l and to x_s alike, so that force and velocity
carry the same phase lag and their product keeps the sign of the true power.

Forgetting (the later energy-bounding variants)
-----------------------------------------------
The plain PO lets energy dissipated long ago (every second of normal use
banks some Bl v^2) pay for activity now, so an oscillation could run for
seconds before the PC sees anything.  The observed energy is therefore::

    E[k] = R[k] + 1/2 Ml v_l[k]^2,    R[k] = lambda R[k-1] + P'[k] dt,  lambda = exp(-dt / memory_s)

(P' the port power without the inertial term): a reservoir that forgets over
``memory_s``, in the spirit of the bounded energy reference of Ryu, Kim and
Hannaford ("Sampled- and continuous-time passivity and stability of virtual
environments", IEEE T-RO 20(4), 2004) and Ryu, Preusche, Hannaford and
Hirzinger (reference energy following, Presence 2005).  Forgetting keeps a
mass that the loop takes over passive: with P' = -g Ml x_l'' v_l (the
estimate loop's mass compensation, g < 1), integrating by parts gives
R >= -g 1/2 Ml v_l^2, so E >= (1 - g) 1/2 Ml v_l^2 >= 0.

The controller
--------------
While E < 0 the PC asks the spring to add a damping force alpha v_l on the
load, alpha = -E / (v_l^2 ``dissipate_s``): the deficit dissipated over
``dissipate_s`` (Ryu & Hannaford take one sample; the spring delivers the
force only through the inner loop and the command delay, a few samples, so
one-sample dissipation would overshoot and chatter).  alpha is bounded by
``max_damping`` (0 turns the PC off; the PO still observes) and the force
by ``max_force_n`` (the drive's torque limit times Nm).  Its realized force
reaches the PO through the measured spring force, so the PO sees the PC's
real effect, not what was asked.

What it does not do
-------------------
An energy observer sees net energy only.  A loop that is linearly unstable
with a stiff grip settles into a limit cycle at the torque limit in which the
device gives out no more than the grip's few N s/m dissipate (30 kN/m with
5 N s/m: ~5 mW, against the ~60 mW that 30 % of Bl is worth at that swing), so
the observer cannot tell it from passive use.  The zero-force loops are
therefore tuned to be linearly stable on the whole grip range (the start-up
design check), and this controller is the net for gross activity: a negative
damping the loop was told to render, a plant off the analysed errors
(``test/core/test_passivity.py`` makes such a loop passive).

One step (:func:`passivity_step`) serves the streaming
:class:`PassivityController` and its batch :meth:`PassivityController.run`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError, ParameterError
from .model import zoh
from .params import ActuatorParams
from .validation import is_real

Matrix = NDArray[np.float64]


@dataclass(frozen=True)
class PassivitySettings:
    """Settings of the passivity observer and controller (see the module docstring).

    Attributes
    ----------
    cutoff_hz : float
        Cut-off of the state-variable filter of positions, rates and accelerations, Hz.
    memory_s : float
        Time constant over which the observed energy forgets, s (``math.inf``: never).
    dissipate_s : float
        Time over which the controller dissipates an energy deficit, s.
    max_damping : float
        Largest damping the controller adds, N s/m (0: the controller is off).
    max_force_n : float
        Largest force the controller adds, N.
    damping_credit : float
        Share (0..1) of the load's damping Bl credited as dissipation.
    tolerance_j : float
        The controller acts only on a deficit beyond this, J: the observer's own
        errors (quantized encoders, lost samples) are not activity.
    """

    cutoff_hz: float = 30.0
    memory_s: float = 0.5
    dissipate_s: float = 0.02
    max_damping: float = 500.0
    max_force_n: float = 500.0
    tolerance_j: float = 0.0
    damping_credit: float = 0.7

    def __post_init__(self) -> None:
        for name in ("cutoff_hz", "memory_s", "dissipate_s"):
            value = getattr(self, name)
            if not (is_real(value) and value > 0 and not math.isnan(value)):
                raise ParameterError(f"parameter '{name}' must be > 0, got {value!r}")
        if math.isinf(self.cutoff_hz) or math.isinf(self.dissipate_s):
            raise ParameterError("parameters 'cutoff_hz' and 'dissipate_s' must be finite")
        for name in ("max_damping", "max_force_n", "tolerance_j"):
            value = getattr(self, name)
            if not (is_real(value) and math.isfinite(value) and value >= 0):
                raise ParameterError(
                    f"parameter '{name}' must be a finite number >= 0, got {value!r}"
                )
        credit = self.damping_credit
        if not (is_real(credit) and 0.0 <= credit <= 1.0):
            raise ParameterError(f"parameter 'damping_credit' must be in [0, 1], got {credit!r}")

    @property
    def active(self) -> bool:
        """Whether the controller may add damping (the observer always observes)."""
        return self.max_damping > 0.0 and self.max_force_n > 0.0


class PassivityState(NamedTuple):
    """What the observer carries from sample to sample (SI units)."""

    filter: tuple[float, float, float, float]  # filtered x_l, x_l', x_s, x_s' (m, m/s)
    reservoir: float  # R: the forgetting integral of the port power without Ml a v, J
    dissipated: float  # energy the controller's damping has dissipated so far, J
    active: int  # samples at which the controller added damping, so far
    started: bool  # False until the first sample (which sets the filter to it, at rest)


class PassivitySample(NamedTuple):
    """The observer's and controller's figures at one sample."""

    energy: float  # E = R + 1/2 Ml v^2, J
    port_force: float  # the estimated d_l, N
    velocity: float  # the filtered load velocity v_l, m/s
    damping: float  # alpha, N s/m (0 while E >= 0)
    added_force: float  # alpha v_l, bounded: the force the spring is asked to add, N


#: The state before the first sample.
INITIAL_STATE = PassivityState((0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0, False)


class PortModel(NamedTuple):
    """The constants one step needs (from :class:`ActuatorParams` and the settings)."""

    transmission_ratio: float  # Nm, rad/m
    spring_stiffness: float  # Ks, N/m
    spring_mass: float  # Ms, kg
    spring_damping: float  # Bs, N s/m
    load_mass: float  # Ml, kg
    credited_damping: float  # damping_credit Bl, N s/m
    omega: float  # the filter's 2 pi cutoff, rad/s
    settings: PassivitySettings


def port_model(params: ActuatorParams, settings: PassivitySettings) -> PortModel:
    """The :class:`PortModel` of ``params`` (Table 1 by default) with ``settings``."""
    return PortModel(
        params.transmission_ratio,
        params.spring_stiffness,
        params.spring_mass,
        params.spring_damping,
        params.load_mass,
        settings.damping_credit * params.load_damping,
        2.0 * math.pi * settings.cutoff_hz,
        settings,
    )


def filter_matrices(omega: float, interval_s: float) -> tuple[Matrix, Matrix]:
    """(Ad, Bd) of the filter y'' = w^2 (x - y) - 2 w y' over ``interval_s`` (ZOH)."""
    a = np.array([[0.0, 1.0], [-(omega**2), -2.0 * omega]])
    b = np.array([[0.0], [omega**2]])
    ad, bd = zoh(a, b, interval_s)
    return ad, bd[:, 0]


def passivity_step(
    model: PortModel,
    state: PassivityState,
    motor_angle: float,
    spring_deformation: float,
    interval_s: float,
    matrices: tuple[Matrix, Matrix],
) -> tuple[PassivityState, PassivitySample]:
    """One sample [rad, m] after ``interval_s``; ``matrices`` from :func:`filter_matrices`.

    Returns the next state and this sample's figures.  The filter outputs of
    this sample use the sample itself (their accelerations do); the filter
    then advances over the next interval with the sample held.
    """
    load_position = spring_deformation + motor_angle / model.transmission_ratio
    w = model.omega
    settings = model.settings
    if state.started:
        xl, vl, xs, vs = state.filter
        reservoir = state.reservoir
    else:  # the first sample: the filter at rest on it
        xl, vl, xs, vs = load_position, 0.0, spring_deformation, 0.0
        reservoir = 0.0
    al = w * w * (load_position - xl) - 2.0 * w * vl
    spring_acceleration = w * w * (spring_deformation - xs) - 2.0 * w * vs
    without_inertia = (
        model.spring_stiffness * xs
        + model.spring_mass * spring_acceleration
        + model.spring_damping * vs
        + model.credited_damping * vl
    )
    port_force = without_inertia + model.load_mass * al
    forget = 0.0 if math.isinf(settings.memory_s) else interval_s / settings.memory_s
    reservoir = math.exp(-forget) * reservoir + without_inertia * vl * interval_s
    energy = reservoir + 0.5 * model.load_mass * vl * vl
    damping = added = 0.0
    dissipated, active = state.dissipated, state.active
    deficit = -energy - settings.tolerance_j
    if deficit > 0.0 and settings.active:
        active += 1
        v2 = vl * vl
        damping = settings.max_damping
        if v2 * settings.dissipate_s * damping > deficit:
            damping = deficit / (v2 * settings.dissipate_s)
        added = damping * vl
        if abs(added) > settings.max_force_n:
            added = math.copysign(settings.max_force_n, added)
            damping = abs(added / vl)
        dissipated += added * vl * interval_s
    ad, bd = matrices
    next_l = (
        ad[0, 0] * xl + ad[0, 1] * vl + bd[0] * load_position,
        ad[1, 0] * xl + ad[1, 1] * vl + bd[1] * load_position,
    )
    next_s = (
        ad[0, 0] * xs + ad[0, 1] * vs + bd[0] * spring_deformation,
        ad[1, 0] * xs + ad[1, 1] * vs + bd[1] * spring_deformation,
    )
    next_state = PassivityState(
        (next_l[0], next_l[1], next_s[0], next_s[1]), reservoir, dissipated, active, True
    )
    return next_state, PassivitySample(energy, port_force, vl, damping, added)


class PassivityRun(NamedTuple):
    """A batch run's figures per sample (arrays of one length) and the final state."""

    energy: Matrix
    port_force: Matrix
    velocity: Matrix
    damping: Matrix
    added_force: Matrix
    state: PassivityState


class PassivityController:
    """The passivity observer and controller of one axis, streaming or in batch.

    ``update(theta_m, x_s, interval_s)`` takes one encoder sample and returns
    the force the spring should add, N (``alpha v_l``, 0 while the observed
    energy is not negative).  :meth:`run` does the same over arrays, from
    (and leaving) the same state, so chunks equal one batch.
    """

    def __init__(self, params: ActuatorParams, settings: PassivitySettings | None = None) -> None:
        self.settings = PassivitySettings() if settings is None else settings
        self.model = port_model(params, self.settings)
        self._matrices: dict[int, tuple[Matrix, Matrix]] = {}
        self.state = INITIAL_STATE
        self.last = PassivitySample(0.0, 0.0, 0.0, 0.0, 0.0)

    def reset(self) -> None:
        """Forget the samples and the energy (the next sample starts at rest)."""
        self.state = INITIAL_STATE._replace(
            dissipated=self.state.dissipated, active=self.state.active
        )
        self.last = PassivitySample(0.0, 0.0, 0.0, 0.0, 0.0)

    def matrices(self, interval_s: float) -> tuple[Matrix, Matrix]:
        """The filter's (Ad, Bd) over ``interval_s``, cached on a 10 us grid."""
        key = max(1, int(round(interval_s * 1e5)))
        cached = self._matrices.get(key)
        if cached is None:
            cached = filter_matrices(self.model.omega, key * 1e-5)
            if len(self._matrices) < 4096:
                self._matrices[key] = cached
        return cached

    def update(self, motor_angle: float, spring_deformation: float, interval_s: float) -> float:
        """One sample [rad, m], ``interval_s`` after the previous; the force to add, N."""
        self.state, self.last = passivity_step(
            self.model,
            self.state,
            motor_angle,
            spring_deformation,
            interval_s,
            self.matrices(interval_s),
        )
        return self.last.added_force

    def run(
        self, motor_angle: ArrayLike, spring_deformation: ArrayLike, interval_s: ArrayLike
    ) -> PassivityRun:
        """:meth:`update` over arrays (``interval_s`` a scalar or one per sample)."""
        angle = np.asarray(motor_angle, dtype=np.float64)
        deformation = np.asarray(spring_deformation, dtype=np.float64)
        if angle.ndim != 1 or angle.shape != deformation.shape:
            raise InputError(
                f"motor_angle and spring_deformation must be 1-D of one length, got "
                f"{angle.shape} and {deformation.shape}"
            )
        intervals = np.broadcast_to(np.asarray(interval_s, dtype=np.float64), angle.shape)
        if not np.all(intervals > 0):
            raise InputError("interval_s must be > 0 for every sample")
        out = np.empty((angle.size, 5))
        for k in range(angle.size):
            self.update(float(angle[k]), float(deformation[k]), float(intervals[k]))
            out[k] = self.last
        energy, port_force, velocity, damping, added_force = (out[:, i].copy() for i in range(5))
        return PassivityRun(energy, port_force, velocity, damping, added_force, self.state)
