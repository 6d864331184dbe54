"""The RFSEA model: equations of motion, state space and transfer functions.

Generalized coordinates q = [theta_m, x_s] (motor angle [rad], spring
deformation [m]); the load position is x_l = x_s + theta_m / Nm (eq. 2).
The Lagrangian of Sec. 3.1.1 gives (eqs. 12-13)::

    M q'' + C q' + K q = [tau_m + d_l / Nm, d_l]

    M = [[Jm + Ml/Nm^2, Ml/Nm], [Ml/Nm, Ms + Ml]]
    C = [[Bm + Bl/Nm^2, Bl/Nm], [Bl/Nm, Bs + Bl]]
    K = [[0, 0], [0, Ks]]

with inputs tau_m (motor torque, N m) and d_l (external force on the load, N,
positive towards +x_l; at rest Ks x_s = d_l).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm

from .errors import InputError
from .params import ActuatorParams
from .validation import is_real

#: Names of the state, input and output vectors of :func:`continuous_state_space`.
STATE_NAMES = ("motor_angle", "spring_deformation", "motor_velocity", "spring_velocity")
INPUT_NAMES = ("motor_torque", "external_force")
OUTPUT_NAMES = ("motor_angle", "spring_deformation", "load_position", "spring_force")


class StateSpace(NamedTuple):
    """x' = A x + B u, y = C x + D u (or the discrete x[k+1] = A x[k] + B u[k])."""

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    D: NDArray[np.float64]


def mass_matrix(params: ActuatorParams) -> NDArray[np.float64]:
    """Generalized mass matrix M of q = [theta_m, x_s]."""
    p = params
    n = p.transmission_ratio
    return np.array(
        [
            [p.motor_inertia + p.load_mass / n**2, p.load_mass / n],
            [p.load_mass / n, p.spring_mass + p.load_mass],
        ]
    )


def damping_matrix(params: ActuatorParams) -> NDArray[np.float64]:
    """Generalized damping matrix C (Rayleigh dissipation function)."""
    p = params
    n = p.transmission_ratio
    return np.array(
        [
            [p.motor_damping + p.load_damping / n**2, p.load_damping / n],
            [p.load_damping / n, p.spring_damping + p.load_damping],
        ]
    )


def stiffness_matrix(params: ActuatorParams) -> NDArray[np.float64]:
    """Generalized stiffness matrix K (only the spring stores energy)."""
    return np.array([[0.0, 0.0], [0.0, params.spring_stiffness]])


def input_matrix(params: ActuatorParams) -> NDArray[np.float64]:
    """Generalized forces per input: Q = input_matrix @ [tau_m, d_l]."""
    return np.array([[1.0, 1.0 / params.transmission_ratio], [0.0, 1.0]])


def continuous_state_space(params: ActuatorParams) -> StateSpace:
    """Continuous state space of one axis.

    States ``[theta_m, x_s, theta_m', x_s']``, inputs ``[tau_m, d_l]``,
    outputs ``[theta_m, x_s, x_l, Ks x_s]`` (rad, m, m, N).
    """
    m_inv = np.linalg.inv(mass_matrix(params))
    a = np.zeros((4, 4))
    a[0:2, 2:4] = np.eye(2)
    a[2:4, 0:2] = -m_inv @ stiffness_matrix(params)
    a[2:4, 2:4] = -m_inv @ damping_matrix(params)
    b = np.zeros((4, 2))
    b[2:4, :] = m_inv @ input_matrix(params)
    c = np.zeros((4, 4))
    c[0, 0] = 1.0
    c[1, 1] = 1.0
    c[2, 0] = 1.0 / params.transmission_ratio
    c[2, 1] = 1.0
    c[3, 1] = params.spring_stiffness
    return StateSpace(a, b, c, np.zeros((4, 2)))


def zoh(
    a: NDArray[np.float64], b: NDArray[np.float64], dt: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(Ad, Bd) of x' = A x + B u over ``dt`` seconds with u held (zero-order hold), exactly.

    The matrix exponential of the augmented matrix [[A, B], [0, 0]] dt; the
    one discretization of the package (plant, observers).
    """
    if not (is_real(dt) and dt > 0.0 and math.isfinite(dt)):
        raise InputError(f"sample interval must be > 0 s and finite, got {dt!r}")
    n, m = b.shape
    augmented = np.zeros((n + m, n + m))
    augmented[:n, :n] = a
    augmented[:n, n:] = b
    phi = expm(augmented * dt)
    return phi[:n, :n], phi[:n, n:]


def discretize_zoh(system: StateSpace, dt: float) -> StateSpace:
    """Exact zero-order-hold discretization of a :class:`StateSpace` over ``dt`` s (:func:`zoh`).

    x[k+1] = Ad x[k] + Bd u[k] is exact for inputs held over each interval.
    """
    ad, bd = zoh(system.A, system.B, dt)
    return StateSpace(ad, bd, system.C, system.D)


def mechanical_energy(params: ActuatorParams, state: ArrayLike) -> NDArray[np.float64]:
    """Kinetic + spring energy [J] of states ``[..., 4]`` (same layout as the state space)."""
    x = np.asarray(state, dtype=float)
    velocities = x[..., 2:4]
    kinetic = 0.5 * np.einsum("...i,ij,...j->...", velocities, mass_matrix(params), velocities)
    return np.asarray(kinetic + 0.5 * params.spring_stiffness * x[..., 1] ** 2, dtype=np.float64)


class TransferFunctions(NamedTuple):
    """The six responses of eq. (14), complex arrays over the given frequencies.

    Units: rad/(N m), m/(N m), m/(N m) for motor torque; rad/N, m/N, m/N for
    external force.
    """

    motor_angle_per_torque: NDArray[np.complex128]
    spring_deformation_per_torque: NDArray[np.complex128]
    load_position_per_torque: NDArray[np.complex128]
    motor_angle_per_force: NDArray[np.complex128]
    spring_deformation_per_force: NDArray[np.complex128]
    load_position_per_force: NDArray[np.complex128]


def transfer_functions(params: ActuatorParams, frequencies_hz: ArrayLike) -> TransferFunctions:
    """Evaluate eq. (14) at ``frequencies_hz`` (s = j 2 pi f), f > 0.

    With Pm = 1/(Jm s^2 + Bm s), Pl = 1/(Ml s^2 + Bl s), Ps = 1/(Ms s^2 + Bs s + Ks)
    and D = Nm^-2 Pm + Pl + Ps::

        theta_m = Pm (Ps + Pl)/D tau_m        + Nm^-1 Pm Pl/D d_l
        x_s     = -Nm^-1 Pm Ps/D tau_m        + Ps Pl/D d_l
        x_l     = Nm^-1 Pm Pl/D tau_m         + Pl (Ps + Nm^-2 Pm)/D d_l
    """
    f = np.asarray(frequencies_hz, dtype=float)
    if np.any(~np.isfinite(f)) or np.any(f <= 0.0):
        raise InputError("frequencies must be finite and > 0 Hz (the model has poles at s = 0)")
    p = params
    s = 2j * np.pi * f
    n = p.transmission_ratio
    pm = 1.0 / (p.motor_inertia * s**2 + p.motor_damping * s)
    pl = 1.0 / (p.load_mass * s**2 + p.load_damping * s)
    ps = 1.0 / (p.spring_mass * s**2 + p.spring_damping * s + p.spring_stiffness)
    d = pm / n**2 + pl + ps
    return TransferFunctions(
        motor_angle_per_torque=pm * (ps + pl) / d,
        spring_deformation_per_torque=-pm * ps / (n * d),
        load_position_per_torque=pm * pl / (n * d),
        motor_angle_per_force=pm * pl / (n * d),
        spring_deformation_per_force=ps * pl / d,
        load_position_per_force=pl * (ps + pm / n**2) / d,
    )


def frequency_response(system: StateSpace, frequencies_hz: ArrayLike) -> NDArray[np.complex128]:
    """C (sI - A)^-1 B + D at s = j 2 pi f; shape (len(f), outputs, inputs)."""
    f = np.atleast_1d(np.asarray(frequencies_hz, dtype=float))
    if np.any(~np.isfinite(f)) or np.any(f < 0.0):
        raise InputError("frequencies must be finite and >= 0 Hz")
    n = system.A.shape[0]
    out = np.empty((f.size, system.C.shape[0], system.B.shape[1]), dtype=complex)
    for i, fi in enumerate(f):
        try:
            resolvent = np.linalg.solve(2j * np.pi * fi * np.eye(n) - system.A, system.B)
        except np.linalg.LinAlgError:
            raise InputError(
                f"the system has a pole at {fi} Hz: no finite response there"
            ) from None
        out[i] = system.C @ resolvent + system.D
    return out


class PolesZeros(NamedTuple):
    """Rational transfer function num(s)/den(s) (highest power first) with its roots."""

    numerator: NDArray[np.float64]
    denominator: NDArray[np.float64]
    zeros: NDArray[np.complex128]
    poles: NDArray[np.complex128]


def load_position_per_torque(params: ActuatorParams) -> PolesZeros:
    """Load position per motor torque, x_l / tau_m, of eqs. (19)-(23).

    ::

        x_l / tau_m = Nm^-1 (Ms s^2 + Bs s + Ks) / (a1 s^4 + a2 s^3 + a3 s^2 + a4 s)

    For the FSEA pass ``params.as_fsea()``: Ms = Bs = 0 leaves a constant
    numerator and so no finite zeros.
    """
    p = params
    n = p.transmission_ratio
    jm, bm, ml, bl, ms, bs, ks = (
        p.motor_inertia,
        p.motor_damping,
        p.load_mass,
        p.load_damping,
        p.spring_mass,
        p.spring_damping,
        p.spring_stiffness,
    )
    a1 = ml * ms / n**2 + jm * ms + jm * ml
    a2 = (ml * bs + ms * bl) / n**2 + jm * bs + (ms + ml) * bm + jm * bl
    a3 = (ml * ks + bs * bl) / n**2 + jm * ks + bm * bs + bm * bl
    a4 = bl * ks / n**2 + bm * ks
    numerator = np.trim_zeros(np.array([ms, bs, ks]) / n, "f")
    denominator = np.array([a1, a2, a3, a4, 0.0])
    zeros = np.roots(numerator).astype(np.complex128)
    return PolesZeros(numerator, denominator, zeros, np.roots(denominator).astype(np.complex128))
