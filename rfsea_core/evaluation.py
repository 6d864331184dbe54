"""Comparing force estimates against the true force on simulated scenarios."""

from __future__ import annotations

from typing import Mapping, NamedTuple, Sequence

import numpy as np
from numpy.typing import NDArray

from .factory import make_observer
from .model import continuous_state_space
from .params import ActuatorParams
from .plant import SimulationResult

#: Samples left out of RMS figures at the start of a run (observer start-up), s.
SETTLE_S = 0.2

#: The estimates compared by :func:`estimate_all`, in table order.
COMPARED = ("spring", "lfo_thesis", "lfo", "kalman_thesis", "kalman", "smoother")

LABELS = {
    "spring": "spring force Ks*xs",
    "lfo_thesis": "LFO, spring motion neglected (thesis)",
    "lfo": "LFO, full",
    "kalman_thesis": "Kalman, thesis (constant force)",
    "kalman": "Kalman, default",
    "smoother": "RTS smoother (offline)",
}


def rms_error(
    estimate: NDArray[np.float64], truth: NDArray[np.float64], dt: float, settle_s: float = SETTLE_S
) -> float:
    """Root-mean-square of ``estimate - truth`` after the first ``settle_s`` seconds, N."""
    start = int(round(settle_s / dt))
    error = np.asarray(estimate)[start:] - np.asarray(truth)[start:]
    return float(np.sqrt(np.mean(error**2)))


def estimate_all(
    result: SimulationResult,
    params: ActuatorParams,
    dt: float,
    settings: Mapping[str, Mapping[str, object]] | None = None,
) -> dict[str, NDArray[np.float64]]:
    """Every estimate of :data:`COMPARED` on one simulated record."""
    settings = settings or {}
    out = {"spring": params.spring_stiffness * result.spring_deformation}
    for kind in COMPARED[1:]:
        obs = make_observer(kind, params, dt, **dict(settings.get(kind, {})))
        out[kind] = obs.run(result.motor_angle, result.spring_deformation, result.motor_torque)
    return out


class Comparison(NamedTuple):
    """Every estimate of one record (by :data:`COMPARED` name) and its RMS error, N."""

    estimates: dict[str, NDArray[np.float64]]
    rms: dict[str, float]


def compare(
    result: SimulationResult,
    params: ActuatorParams,
    dt: float,
    settings: Mapping[str, Mapping[str, object]] | None = None,
) -> Comparison:
    """Estimates and their RMS errors against the true external force."""
    estimates = estimate_all(result, params, dt, settings)
    return Comparison(
        estimates, {k: rms_error(v, result.external_force, dt) for k, v in estimates.items()}
    )


def rms_table(title: str, rows: Sequence[tuple[str, Mapping[str, float]]]) -> str:
    """RMS errors as a plain-text table: one row per case, one column per :data:`COMPARED`.

    ``title`` heads the first column; the columns fit 100 characters for
    case names up to 15 characters.
    """
    column = max(len(k) for k in COMPARED) + 1
    first = max([len(title), *(len(label) for label, _ in rows)]) + 1
    header = f"{title:<{first}}" + "".join(f"{k:>{column}}" for k in COMPARED)
    lines = [header, "-" * len(header)]
    for label, rms in rows:
        lines.append(f"{label:<{first}}" + "".join(f"{rms[k]:>{column}.3f}" for k in COMPARED))
    return "\n".join(lines)


class LoadMotion(NamedTuple):
    """The load's true motion over a simulated record and the terms of its equation (12).

    By eq. (12), d_l - Ks x_s = (Ml a_l + Bl v_l) + (Ms a_s + Bs v_s): the gap
    between the external force and the spring force is the load's reaction
    plus the spring carriage's own.
    """

    velocity: NDArray[np.float64]  # x_l', m/s
    acceleration: NDArray[np.float64]  # x_l'', m/s^2
    damping_force: NDArray[np.float64]  # Bl x_l', N
    inertia_force: NDArray[np.float64]  # Ml x_l'', N
    carriage_force: NDArray[np.float64]  # Ms x_s'' + Bs x_s', N
    gap: NDArray[np.float64]  # external force - Ks x_s (true spring force), N


def load_motion(result: SimulationResult, params: ActuatorParams) -> LoadMotion:
    """The load's velocity and acceleration from the record's true states and inputs.

    Accelerations come from the model's derivative at each sample (torque and
    external force as applied from that sample on), not from differences.
    """
    model = continuous_state_space(params)
    inputs = np.column_stack([result.motor_torque, result.external_force])
    derivative = result.states @ model.A.T + inputs @ model.B.T
    n = params.transmission_ratio
    velocity = result.states[:, 3] + result.states[:, 2] / n
    acceleration = derivative[:, 3] + derivative[:, 2] / n
    carriage = params.spring_mass * derivative[:, 3] + params.spring_damping * result.states[:, 3]
    return LoadMotion(
        velocity,
        acceleration,
        params.load_damping * velocity,
        params.load_mass * acceleration,
        carriage,
        result.external_force - params.spring_stiffness * result.states[:, 1],
    )
