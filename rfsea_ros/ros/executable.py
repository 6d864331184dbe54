"""What every executable shares: --help, one-line errors, clean stops on SIGINT and SIGTERM."""

from __future__ import annotations

import sys
import time
from typing import Any, Callable, Iterable, Sequence

from rfsea_core.errors import RfseaError


def wants_help(argv: Sequence[str]) -> bool:
    """``--help``/``-h`` given before any ``--ros-args``."""
    before_ros = list(argv[1 : argv.index("--ros-args")] if "--ros-args" in argv else argv[1:])
    return "--help" in before_ros or "-h" in before_ros


def print_help(executable: str, summary: str, parameters: Iterable[tuple[str, str]]) -> None:
    """Print an executable's ``--help``: usage, summary and one line per parameter."""
    print(
        f"usage: ros2 run rfsea_ros {executable} [--ros-args -p NAME:=VALUE | --params-file FILE]\n"
    )
    print(summary.strip() + "\n")
    print("parameters:")
    for name, text in parameters:
        print(f"  {name:<34} {text}")


def user_errors() -> tuple[type, ...]:
    """Exceptions that mean a user's mistake (a bad parameter), to report in one line."""
    from rclpy.exceptions import (
        InvalidParameterTypeException,
        InvalidParameterValueException,
        ParameterException,
        ParameterUninitializedException,
    )

    return (
        RfseaError,
        InvalidParameterTypeException,
        InvalidParameterValueException,
        ParameterUninitializedException,
        ParameterException,
    )


class StopSignals:
    """SIGINT and SIGTERM set :attr:`requested` instead of raising, while in the ``with`` block.

    A ``KeyboardInterrupt`` raised from a signal handler can land inside some
    object's ``__del__`` (an rclpy Future's, say), where Python prints
    "Exception ignored" and drops it: the process then outlives the signal.
    A flag that the spin loop polls cannot be lost.
    """

    def __init__(self) -> None:
        self.requested: str | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> "StopSignals":
        import signal

        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._request)
        return self

    def _request(self, signum: int, frame: Any) -> None:
        import signal

        self.requested = signal.Signals(signum).name

    def __exit__(self, *exc: object) -> None:
        import signal

        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def spin_node(
    make_node: Callable[[], Any],
    argv: Sequence[str] | None = None,
    *,
    until: Callable[[Any], bool] | None = None,
) -> int:
    """rclpy.init, build the node, spin until Ctrl-C, SIGTERM or ``until(node)``; clean up.

    Returns the exit status: 0, or 1 after a user's error (reported in one line).

    Ctrl-C and SIGTERM are handled here (:class:`StopSignals`), not by rclpy,
    so that the context is still valid while the node is destroyed: a
    driver's last act is to command zero current, which needs a working
    publisher.  A node's data loop (:mod:`rfsea_ros.ros.dataloop`) runs on its own
    thread and is stopped by the node's ``destroy_node``.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    with StopSignals() as stop:
        rclpy.init(
            args=list(sys.argv if argv is None else argv),
            signal_handler_options=SignalHandlerOptions.NO,
        )
        node = None
        executor = SingleThreadedExecutor()
        try:
            node = make_node()
            executor.add_node(node)
            while rclpy.ok() and not stop.requested and not (until is not None and until(node)):
                executor.spin_once(timeout_sec=0.05)  # returns often enough for a stop to be seen
            if until is not None and not stop.requested:
                time.sleep(0.2)  # let the last messages leave
        except KeyboardInterrupt:
            pass
        except user_errors() as err:
            print(f"error: {err}", file=sys.stderr)
            return 1
        finally:
            executor.shutdown(timeout_sec=2.0)
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
    return 0
