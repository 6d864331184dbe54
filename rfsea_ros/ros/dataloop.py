"""A node's 1 kHz data path on a thread of its own, off the rclpy executor.

rclpy's executor rebuilds its wait set from every entity of its nodes and
runs each callback through a generator and a task; on these 2-core machines
that costs 200-310 us of CPU per message received and ~240 us per timer
callback (measured: a do-nothing 1 kHz timer takes 24 % of a core, a 1 kHz
raw subscription 25 % on a bare node and 39 % on a node with parameter
services).  A graph of five Python nodes at 1 kHz then needs both cores,
and with one core busy it loses a third of its samples.

:class:`DataLoop` keeps one persistent wait set of a few raw subscriptions
and waits on it directly, takes every queued message of each ready
subscription in turn, and runs periodic callbacks (a plant's steps, a
profile's commands, a watchdog) paced on the steady clock between waits:
51 us of CPU per message received, 4-5 % of a core to publish at 1 kHz.
The node's parameters, services, lifecycle and diagnostics stay on the
executor as usual; the loop's subscriptions and publishers live on a
companion node, ``<name>_data``, that no executor spins.

This module is the one place that uses rclpy internals: the
``rclpy_implementation`` wait set and ``Subscription.handle.take_message``
(as ``rclpy.wait_for_message`` and the executor themselves do), checked with
rclpy :data:`CHECKED_WITH_RCLPY` (Jazzy); ``test/ros/test_dataloop.py`` fails
loudly if they change.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable

from rclpy.node import Node

#: The rclpy release the internals used here were checked against.
CHECKED_WITH_RCLPY = "7.1"

#: Most messages taken from one subscription per wake-up before the others get their turn.
TAKE_BURST = 64


class _CompanionNode(Node):
    """A data-path companion; destroying it twice is harmless."""

    _destroyed = False

    def destroy_node(self) -> None:
        if not self._destroyed:
            self._destroyed = True
            super().destroy_node()


class DataLoop:
    """Raw subscriptions and paced callbacks of one node, served by a thread of their own.

    ``owner`` lends its name, namespace and context; topics are resolved
    through it, so the command line's remaps apply.  Add subscriptions,
    publishers and periodic callbacks, then :meth:`start`; :meth:`stop`
    joins the thread (callbacks are never running after it returns).
    Handlers run on the loop's thread: what they share with the executor's
    callbacks needs a lock.
    """

    def __init__(self, owner: Node, *, suffix: str = "_data") -> None:
        self.owner = owner
        # The companion ignores the command line (a __node remap would give it the owner's name).
        self.node = _CompanionNode(
            f"{owner.get_name()}{suffix}",
            namespace=owner.get_namespace(),
            context=owner.context,
            start_parameter_services=False,
            use_global_arguments=False,
            enable_rosout=False,
        )
        self._subscriptions: list[tuple[Any, Callable[..., None], bool]] = []
        self._periodic: list[list[Any]] = []  # [period_s, next_due, callback]
        self._wake = self.node.create_guard_condition(lambda: None)
        self._stopping = False
        self._thread: threading.Thread | None = None
        self.errors = 0

    # -- building ------------------------------------------------------------------
    def subscribe(
        self,
        msg_type: Any,
        topic: str,
        handler: Callable[..., None],
        qos: Any,
        *,
        with_info: bool = False,
    ) -> Any:
        """A raw subscription on the companion, its topic resolved through the owner.

        The handler is called as ``handler(cdr_bytes)``, or ``handler(cdr_bytes, info)`` with the
        message info (``received_timestamp``, ...) when ``with_info``.
        """
        from rclpy.event_handler import SubscriptionEventCallbacks

        self._check_not_running()
        subscription = self.node.create_subscription(
            msg_type,
            self.owner.resolve_topic_name(topic),
            lambda _: None,
            qos,
            raw=True,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False),
        )
        self._subscriptions.append((subscription, handler, with_info))
        return subscription

    def publisher(self, msg_type: Any, topic: str, qos: Any) -> Any:
        """A publisher on the companion, without QoS-event handlers.

        Publish raw bytes or messages on it.
        """
        from rclpy.event_handler import PublisherEventCallbacks

        return self.node.create_publisher(
            msg_type,
            self.owner.resolve_topic_name(topic),
            qos,
            event_callbacks=PublisherEventCallbacks(use_default_callbacks=False),
        )

    def every(self, period_s: float, callback: Callable[[], None]) -> None:
        """Call ``callback()`` every ``period_s`` on the steady clock.

        Late calls are not repeated.
        """
        self._check_not_running()
        self._periodic.append([float(period_s), time.monotonic() + period_s, callback])

    def _check_not_running(self) -> None:
        if self._thread is not None:
            raise RuntimeError("add subscriptions and periodic callbacks before DataLoop.start()")

    # -- running ---------------------------------------------------------------------
    def start(self) -> None:
        """Start the thread (once); each periodic callback is first due a period from now."""
        if self._thread is None:
            now = time.monotonic()
            for entry in self._periodic:
                entry[1] = now + entry[0]
            self._thread = threading.Thread(
                target=self._run, name=f"{self.node.get_name()}-loop", daemon=True
            )
            self._thread.start()

    def stop(self) -> None:
        """Stop the thread and wait for it (a handler in progress finishes first)."""
        self._stopping = True
        if self._thread is not None and self._thread is not threading.current_thread():
            try:
                self._wake.trigger()
            except Exception:  # the context may be gone already; the wait times out then
                pass
            self._thread.join(timeout=5.0)

    def destroy(self) -> None:
        """Stop the thread, then destroy the companion node."""
        self.stop()
        self.node.destroy_node()

    @property
    def running(self) -> bool:
        """Whether the thread is alive and has not been told to stop."""
        return self._thread is not None and self._thread.is_alive() and not self._stopping

    def _run(self) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        subscriptions = self._subscriptions
        wait_set = _rclpy.WaitSet(len(subscriptions), 1, 0, 0, 0, 0, self.node.context.handle)
        while not self._stopping:
            now = time.monotonic()
            timeout_s = min((entry[1] for entry in self._periodic), default=now + 0.1) - now
            try:
                wait_set.clear_entities()
                for subscription, _, _ in subscriptions:
                    with subscription.handle:
                        wait_set.add_subscription(subscription.handle)
                with self._wake.handle:
                    wait_set.add_guard_condition(self._wake.handle)
                wait_set.wait(max(0, int(min(timeout_s, 0.1) * 1e9)))
                ready = wait_set.get_ready_entities("subscription")
            except Exception:  # the context was shut down under us
                break
            if ready and not self._stopping:
                self._take_ready(set(ready))
            self._run_due(time.monotonic())

    def _take_ready(self, ready: set[Any]) -> None:
        """A burst of each ready subscription's queue, in turn.

        What is left waits for the next round, after the periodic callbacks (a flooded topic
        must not starve them).
        """
        for subscription, handler, with_info in self._subscriptions:
            if subscription.handle.pointer not in ready:
                continue
            for _ in range(TAKE_BURST):
                if self._stopping:
                    return
                try:
                    with subscription.handle:
                        taken = subscription.handle.take_message(subscription.msg_type, True)
                except Exception:  # destroyed while stopping
                    return
                if taken is None:
                    break
                self._call(handler, *(taken if with_info else taken[:1]))

    def _run_due(self, now: float) -> None:
        for entry in self._periodic:
            period, due, callback = entry
            if now >= due:
                entry[1] = due + period if now - due < period else now + period
                self._call(callback)

    def _call(self, callback: Callable[..., None], *args: Any) -> None:
        try:
            callback(*args)
        except Exception as err:  # a bug in a handler must not silently end the data path
            self.errors += 1
            if self.errors <= 10 or self.errors % 1000 == 0:
                self.owner.get_logger().error(
                    f"data path: {type(err).__name__}: {err} ({self.errors} errors)"
                )
