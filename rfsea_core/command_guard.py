"""What the actuator driver enforces: torque and current limits, a command watchdog, travel limits.

:class:`CommandGuard` is the driver's safety logic, pure so that it is tested
without ROS; :data:`LIMIT_DOCS` describes the :class:`DriveLimits` fields as
parameters (``<axis>.limits.<name>`` of the driver).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from .errors import ParameterError
from .validation import positive_number

#: Description and unit of every drive-limit parameter.
LIMIT_DOCS: dict[str, str] = {
    "torque_limit": "largest motor torque magnitude applied, N m",
    "current_limit": "largest motor current magnitude commanded, A",
    "watchdog_timeout_s": "no torque command for this long (steady clock) -> zero torque, s",
    "travel_limit": "largest load travel from the start position, m",
}


@dataclass(frozen=True)
class DriveLimits:
    """Limits the actuator driver enforces.

    Attributes
    ----------
    torque_limit : float
        Largest motor torque magnitude applied, N m.
    current_limit : float
        Largest motor current magnitude commanded, A.
    watchdog_timeout_s : float
        No torque command for this long (steady clock) -> zero torque, s.
    travel_limit : float
        Largest load travel from the position at start-up, m; beyond it,
        torque that pushes further out is refused.
    """

    torque_limit: float = 0.1
    current_limit: float = 5.0
    watchdog_timeout_s: float = 0.1
    travel_limit: float = 0.1

    def __post_init__(self) -> None:
        for name in ("torque_limit", "current_limit", "watchdog_timeout_s", "travel_limit"):
            positive_number(getattr(self, name), name)

    def max_torque(self, torque_constant: float) -> float:
        """The largest torque magnitude applied with this torque constant (N m/A), N m."""
        return min(self.torque_limit, self.current_limit * torque_constant)


class GuardedCommand(NamedTuple):
    """The torque and current the driver applies, and why it differs from the request."""

    torque: float  # N m, applied
    current: float  # A, written to the drive
    saturated: bool  # the request exceeded a torque or current limit
    watchdog_expired: bool  # commands stopped for longer than the timeout: zero torque
    travel_blocked: bool  # the load is past its travel limit and the torque pushed further out


class CommandGuard:
    """Turns torque requests into safe current commands (pure; the node supplies the clock).

    Positive motor torque moves the load towards +x_l (the static gain of
    x_l/tau_m is positive), which is what the travel check relies on.
    """

    def __init__(self, limits: DriveLimits, torque_constant: float) -> None:
        if not torque_constant > 0:
            raise ParameterError(
                f"parameter 'torque_constant' must be > 0, got {torque_constant!r}"
            )
        self.limits = limits
        self.torque_constant = float(torque_constant)
        self._requested = 0.0
        self._last_command_s: float | None = None
        self._armed_s: float | None = None

    @property
    def max_torque(self) -> float:
        """The largest torque magnitude applied, N m (torque or current limit)."""
        return self.limits.max_torque(self.torque_constant)

    def command(self, torque: float, now_s: float) -> bool:
        """Record a torque request, N m, sent at steady time ``now_s``; True if it saturates."""
        self._requested = float(torque) if math.isfinite(torque) else 0.0
        self._last_command_s = now_s
        return abs(self._requested) > self.max_torque

    def reset(self, now_s: float | None = None) -> None:
        """Forget the last request (deactivation), or arm the watchdog from ``now_s`` (activation).

        Once armed, no command within the timeout counts as the commands having stopped.
        """
        self._requested = 0.0
        self._last_command_s = None
        self._armed_s = now_s

    def apply(self, now_s: float, load_position: float) -> GuardedCommand:
        """The command to write now, given the steady-clock time and the load position (m)."""
        limits = self.limits
        never = self._last_command_s is None
        since = self._armed_s if never else self._last_command_s
        expired = since is not None and now_s - since > limits.watchdog_timeout_s
        torque = 0.0 if (never or expired) else self._requested
        max_torque = self.max_torque
        saturated = abs(torque) > max_torque
        torque = max(-max_torque, min(max_torque, torque))
        blocked = (load_position > limits.travel_limit and torque > 0.0) or (
            load_position < -limits.travel_limit and torque < 0.0
        )
        if blocked:
            torque = 0.0
        return GuardedCommand(torque, torque / self.torque_constant, saturated, expired, blocked)
