"""A lifecycle node's ``~/change_state`` service that refuses invalid transitions, never raises.

rclpy's ``LifecycleNode`` (Jazzy) turns a transition requested by label that
is not valid in the current state into ``success: false``, but one requested
by id (``ChangeState`` with ``transition.id = 3``, activate, on an
unconfigured node) goes straight to rcl, whose error escapes the service
callback and the executor: the node's process dies, with its torque off only
if something else notices.  :func:`guard_lifecycle_services` wraps the
service's callback (the ``callback`` attribute the executor calls) so that a
transition not available in the current state, by id or by label, is
answered ``success: false`` with one warning in the log naming it and the
transitions available, and anything rcl still refuses is answered the same
way.  Valid transitions run as before.
"""

from __future__ import annotations

from typing import Any, Callable

from rclpy.node import Node

#: The lifecycle services the guard uses, by the last part of their name.
CHANGE_STATE, GET_STATE, AVAILABLE_TRANSITIONS = (
    "change_state",
    "get_state",
    "get_available_transitions",
)


def _service(node: Node, name: str) -> Any:
    """The node's own ``~/<name>`` service; LookupError when it has none."""
    full = f"{node.get_fully_qualified_name().rstrip('/')}/{name}"
    for service in node.services:
        if service.srv_name == full:
            return service
    raise LookupError(f"node {node.get_fully_qualified_name()} has no {name} service")


def _describe(transition: Any) -> str:
    """The transition as asked: ``'label'`` when a label was given (it wins), else ``id N``."""
    return f"{transition.label!r}" if transition.label else f"id {transition.id}"


def guard_lifecycle_services(node: Node) -> None:
    """Make ``node``'s ``~/change_state`` answer ``success: false`` to an invalid transition.

    ``node`` is an rclpy ``LifecycleNode`` with its communication interface
    (the lifecycle services); call this once, after its ``__init__``.
    Raises LookupError when the node has no lifecycle services.
    """
    from lifecycle_msgs.srv import GetAvailableTransitions, GetState
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    change_state = _service(node, CHANGE_STATE)
    get_state = _service(node, GET_STATE)
    available = _service(node, AVAILABLE_TRANSITIONS)
    unguarded: Callable[[Any, Any], Any] = change_state.callback
    logger = node.get_logger()

    def refuse(request: Any, response: Any, why: str) -> Any:
        state = get_state.callback(GetState.Request(), GetState.Response()).current_state
        transitions = available.callback(
            GetAvailableTransitions.Request(), GetAvailableTransitions.Response()
        ).available_transitions
        valid = ", ".join(f"{t.transition.label} ({t.transition.id})" for t in transitions)
        logger.warning(
            f"lifecycle transition {_describe(request.transition)} refused in state "
            f"{state.label}: {why}; available: {valid or 'none'}"
        )
        response.success = False
        return response

    def guarded(request: Any, response: Any) -> Any:
        transitions = available.callback(
            GetAvailableTransitions.Request(), GetAvailableTransitions.Response()
        ).available_transitions
        wanted = request.transition
        if wanted.label:
            ok = any(t.transition.label == wanted.label for t in transitions)
        else:
            ok = any(t.transition.id == wanted.id for t in transitions)
        if not ok:
            return refuse(request, response, "not a transition from this state")
        try:
            return unguarded(request, response)
        except _rclpy.RCLError as err:  # what rcl refuses all the same: answered, not raised
            return refuse(request, response, str(err).splitlines()[0])

    change_state.callback = guarded
