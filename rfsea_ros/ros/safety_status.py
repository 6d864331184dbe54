"""``/stage/<a>/safety``: the driver's safety state of one axis, as a DiagnosticStatus.

The driver publishes it on every change of its state and once a second, on a
transient-local topic of depth 1 (a late subscriber gets the current state at
once).  ``values`` holds the key ``state`` (:data:`INACTIVE`, :data:`ACTIVE`
or :data:`STOPPED`) and the key ``cause`` (why the axis is stopped or
inactive; empty when active), then whatever else the driver reports; the
level is OK, WARN or ERROR (a latched protective stop is ERROR).  A
controller engages again (ramps in from the torque the driver reports)
whenever the state changes, and commands nothing while it is not ``active``.

Build with :func:`safety_status`, read with :func:`state_of`; the topic is
:func:`safety_topic`, its QoS :func:`safety_qos`.
"""

from __future__ import annotations

from typing import Any, Mapping

from rfsea_core.errors import InputError

from ..contract import LATCHED_QOS, NAMESPACE
from .diagnostics import ERROR, OK, WARN, diagnostic_status
from .transport import qos

#: The driver is not commanding torque (unconfigured, or configured but not active).
INACTIVE = "inactive"
#: The driver applies torque commands.
ACTIVE = "active"
#: A latched protective stop: torque off until ``/stage/<a>/reset_stop`` in a safe state.
STOPPED = "stopped"

#: Every safety state, in the order above.
STATES = (INACTIVE, ACTIVE, STOPPED)

#: Levels a safety status may have (diagnostic_msgs' OK, WARN, ERROR).
LEVELS = (OK, WARN, ERROR)

#: The keys of ``values`` that carry the state and its cause.
STATE_KEY, CAUSE_KEY = "state", "cause"


def safety_topic(axis: str) -> str:
    """``/stage/<axis>/safety``: diagnostic_msgs/DiagnosticStatus, see the module docstring."""
    return f"{NAMESPACE}/{axis}/safety"


def safety_qos() -> Any:
    """The safety topic's QoS: reliable, transient local, depth 1."""
    return qos(LATCHED_QOS)


def safety_status(axis: str, state: str, cause: str, level: int, values: Mapping[str, Any]) -> Any:
    """A DiagnosticStatus of ``axis`` in ``state`` (one of :data:`STATES`) because of ``cause``.

    ``level`` is OK, WARN or ERROR (:mod:`rfsea_ros.ros.diagnostics`);
    ``values`` are further key-value pairs, after ``state`` and ``cause``
    (which they may not repeat).  The message reads ``"<state>"`` or
    ``"<state>: <cause>"``.
    """
    if state not in STATES:
        raise InputError(f"safety state must be one of {', '.join(STATES)}, got {state!r}")
    if level not in LEVELS:
        raise InputError(f"safety level must be OK, WARN or ERROR (0, 1, 2), got {level!r}")
    repeated = {STATE_KEY, CAUSE_KEY} & set(values)
    if repeated:
        raise InputError(
            f"safety values may not repeat {', '.join(sorted(repeated))}: "
            "pass them as the state and cause arguments"
        )
    return diagnostic_status(
        f"rfsea safety {axis}",
        f"rfsea_{axis}",
        level,
        f"{state}: {cause}" if cause else state,
        {STATE_KEY: state, CAUSE_KEY: cause, **values},
    )


def state_of(msg: Any) -> tuple[str, str]:
    """(state, cause) of a safety DiagnosticStatus.

    Raises :class:`~rfsea_core.errors.InputError` when the message has no
    ``state`` among :data:`STATES` (a reader should then treat the axis as
    not active).
    """
    found = {kv.key: kv.value for kv in msg.values}
    state = found.get(STATE_KEY)
    if state not in STATES:
        raise InputError(
            f"safety status {msg.name!r} has no valid state (got {state!r}; "
            f"expected one of {', '.join(STATES)})"
        )
    return str(state), str(found.get(CAUSE_KEY, ""))
