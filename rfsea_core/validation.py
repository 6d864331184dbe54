"""The checks of values at the package's boundaries, in one place.

Settings (numbers, integers, intervals, lists of intensities) raise
:class:`~rfsea_core.errors.ParameterError` naming the parameter; signals
(the arrays of a batch run) raise :class:`~rfsea_core.errors.InputError`
naming the signal.  Used by the core's constructors and by the ROS nodes'
parameter handling alike; never in a per-sample loop.
"""

from __future__ import annotations

import math
import numbers
from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError, ParameterError


def is_real(value: object) -> bool:
    """A real number that is not a ``bool`` (which Python counts as an integer)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def finite_number(
    value: Any, name: str, *, minimum: float | None = None, positive: bool = False, what: str = ""
) -> float:
    """A finite float (``bool`` refused), > 0 with ``positive``, >= ``minimum`` if given.

    ``what`` (e.g. "Ks, total spring stiffness, N/m") is added to range errors.
    """
    if not is_real(value):
        raise ParameterError(f"parameter '{name}' must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ParameterError(f"parameter '{name}' must be finite, got {value!r}")
    about = f" ({what})" if what else ""
    if positive and not value > 0:
        raise ParameterError(f"parameter '{name}' must be > 0{about}, got {value!r}")
    if minimum is not None and value < minimum:
        raise ParameterError(f"parameter '{name}' must be >= {minimum:g}{about}, got {value!r}")
    return float(value)


def positive_number(value: Any, name: str) -> float:
    """A finite number > 0."""
    if not (is_real(value) and math.isfinite(value) and value > 0):
        raise ParameterError(f"parameter '{name}' must be a finite number > 0, got {value!r}")
    return float(value)


def non_negative_number(value: Any, name: str) -> float:
    """A finite number >= 0."""
    if not (is_real(value) and math.isfinite(value) and value >= 0):
        raise ParameterError(f"parameter '{name}' must be a finite number >= 0, got {value!r}")
    return float(value)


def positive_integer(value: Any, name: str, minimum: int = 1) -> int:
    """An integer >= ``minimum`` (``bool`` refused)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ParameterError(f"parameter '{name}' must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_interval(dt: Any, name: str = "dt") -> float:
    """A sample interval in seconds: a finite number > 0."""
    if not (is_real(dt) and math.isfinite(dt) and dt > 0):
        raise ParameterError(
            f"parameter '{name}' must be a finite number of seconds > 0, got {dt!r}"
        )
    return float(dt)


def non_negative_values(values: Sequence[Any], name: str, length: int) -> tuple[float, ...]:
    """Exactly ``length`` finite numbers >= 0 (diagonal intensities and the like)."""
    if len(values) != length:
        raise ParameterError(f"parameter '{name}' needs {length} values, got {len(values)}")
    for v in values:
        if not (is_real(v) and math.isfinite(v) and v >= 0):
            raise ParameterError(f"parameter '{name}' values must be finite and >= 0, got {v!r}")
    return tuple(float(v) for v in values)


def validated_columns(
    motor_angle: ArrayLike,
    spring_deformation: ArrayLike,
    motor_torque: ArrayLike,
    stamps_ns: ArrayLike | None,
) -> tuple[NDArray[np.float64], NDArray[np.int64] | None]:
    """The batch inputs of an observer's ``run`` as an (n, 3) array and int64 stamps.

    Raises :class:`InputError` naming the signal: not one-dimensional,
    lengths that differ, a NaN or infinity (with its index), stamps that are
    not integers or do not increase.
    """
    arrays = [np.asarray(a, dtype=float) for a in (motor_angle, spring_deformation, motor_torque)]
    names = ("motor_angle", "spring_deformation", "motor_torque")
    for name, a in zip(names, arrays):
        if a.ndim != 1:
            raise InputError(f"{name} must be one-dimensional, got shape {a.shape}")
    if len({a.size for a in arrays}) != 1:
        raise InputError(
            "motor_angle, spring_deformation and motor_torque must have the same "
            f"length, got {[a.size for a in arrays]}"
        )
    for name, a in zip(names, arrays):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise InputError(f"{name} has a NaN or infinite value at index {bad[0]}")
    stamps = None
    if stamps_ns is not None:
        stamps = np.asarray(stamps_ns)
        if stamps.shape != arrays[0].shape or not np.issubdtype(stamps.dtype, np.integer):
            raise InputError(
                f"stamps_ns must be integers (ns), one per sample; got "
                f"{stamps.dtype} of shape {stamps.shape}"
            )
        bad = np.flatnonzero(np.diff(stamps) <= 0)
        if bad.size:
            raise InputError(
                f"stamps_ns must increase; sample {bad[0] + 1} is not after sample {bad[0]}"
            )
        stamps = stamps.astype(np.int64)
    return np.column_stack(arrays), stamps
