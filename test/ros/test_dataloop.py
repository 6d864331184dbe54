"""The data loop: the one place that uses rclpy internals (its wait set, take_message).

If rclpy changes them, these tests fail, and say where to look.
"""

from __future__ import annotations

import time

import rclpy
from std_msgs.msg import Float64

from rfsea_ros.ros.cdr import decode_float64, encode_float64
from rfsea_ros.ros.dataloop import CHECKED_WITH_RCLPY, DataLoop
from rfsea_ros.ros.transport import command_qos, sensor_qos

from .conftest import wait_for

INTERNALS = (
    f"rfsea_ros/ros/dataloop.py relies on rclpy internals checked with rclpy {CHECKED_WITH_RCLPY} "
    "(rclpy_implementation.WaitSet, Subscription.handle.take_message): re-check them"
)


def test_messages_arrive_in_order_with_their_info_and_periodic_callbacks_run(ros_context):
    node = rclpy.create_node("dataloop_test")
    loop = DataLoop(node)
    received: list[tuple[float, dict]] = []
    ticks: list[float] = []
    loop.subscribe(
        Float64,
        "/dataloop_test/values",
        lambda raw, info: received.append((decode_float64(raw), info)),
        sensor_qos(),
        with_info=True,
    )
    loop.every(0.01, lambda: ticks.append(time.monotonic()))
    publisher = loop.publisher(Float64, "/dataloop_test/values", sensor_qos())
    loop.start()
    try:
        wait_for(lambda: publisher.get_subscription_count() >= 1, 10, "the loop's own subscription")
        for k in range(200):
            publisher.publish(encode_float64(float(k)))
        wait_for(lambda: len(received) == 200, 10, INTERNALS)
        assert [value for value, _ in received] == [float(k) for k in range(200)], INTERNALS
        assert all(
            info["source_timestamp"] > 0 and info["received_timestamp"] > 0 for _, info in received
        ), INTERNALS
        wait_for(lambda: len(ticks) >= 10, 5, "periodic callbacks")
        assert loop.errors == 0
    finally:
        loop.destroy()
        node.destroy_node()


def test_a_flooded_subscription_does_not_starve_periodic_callbacks(ros_context):
    """Keep-last 1 and a publisher that never stops: the periodic callback still runs.

    The flood goes on until ten periodic calls have run among the messages taken (or a
    deadline fails the test): what is checked is that they run at all during a flood, not
    how many fit in a second, which a busy machine decides.
    """
    node = rclpy.create_node("dataloop_flood")
    loop = DataLoop(node)
    taken, ticks = [0], []
    loop.subscribe(
        Float64,
        "/dataloop_flood/values",
        lambda raw: taken.__setitem__(0, taken[0] + 1),
        command_qos(),
    )
    loop.every(0.02, lambda: ticks.append(time.monotonic()))
    publisher = node.create_publisher(Float64, "/dataloop_flood/values", command_qos())
    loop.start()
    try:
        wait_for(lambda: publisher.get_subscription_count() >= 1, 10, "the loop's subscription")
        publisher.publish(Float64(data=1.0))
        wait_for(lambda: taken[0] > 0, 10, "the first message taken")
        flood_start = (len(ticks), taken[0])
        deadline = time.monotonic() + 60.0
        while len(ticks) < flood_start[0] + 10 or taken[0] < flood_start[1] + 100:
            assert time.monotonic() < deadline, (
                f"{len(ticks) - flood_start[0]} periodic calls and "
                f"{taken[0] - flood_start[1]} messages taken in 60 s of flood"
            )
            for _ in range(100):  # never a pause: the subscription always has a message
                publisher.publish(Float64(data=1.0))
        assert loop.errors == 0
    finally:
        loop.destroy()
        node.destroy_node()


def test_stop_returns_and_nothing_runs_after(ros_context):
    node = rclpy.create_node("dataloop_stop")
    loop = DataLoop(node)
    ticks: list[float] = []
    loop.every(0.005, lambda: ticks.append(time.monotonic()))
    loop.start()
    wait_for(lambda: ticks, 5, "a tick")
    loop.stop()
    count = len(ticks)
    time.sleep(0.05)
    assert len(ticks) == count and not loop.running
    loop.destroy()
    node.destroy_node()


def test_a_failing_handler_is_logged_and_the_loop_goes_on(ros_context):
    node = rclpy.create_node("dataloop_errors")
    loop = DataLoop(node)
    calls: list[int] = []

    def flaky() -> None:
        calls.append(1)
        if len(calls) == 2:
            raise ValueError("a bug in a handler")

    loop.every(0.005, flaky)
    loop.start()
    try:
        wait_for(lambda: len(calls) >= 5, 5, "calls after the failing one")
        assert loop.errors == 1
    finally:
        loop.destroy()
        node.destroy_node()
