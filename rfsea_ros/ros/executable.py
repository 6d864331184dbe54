"""What every executable shares: --help, one-line errors, clean stops on SIGINT and SIGTERM."""

from __future__ import annotations

import re
import sys
import textwrap
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from rfsea_core.errors import ParameterError, RfseaError


def wants_help(argv: Sequence[str]) -> bool:
    """``--help``/``-h`` given before any ``--ros-args``."""
    before_ros = list(argv[1 : argv.index("--ros-args")] if "--ros-args" in argv else argv[1:])
    return "--help" in before_ros or "-h" in before_ros


#: Width of ``--help``.
HELP_WIDTH = 100
_NAME_COLUMN = 30


def print_help(executable: str, summary: str, parameters: Iterable[tuple[str, str]]) -> None:
    """Print an executable's ``--help``: usage, summary and the parameters, within 100 columns."""
    ros_args = "[--ros-args [-p NAME:=VALUE] [--params-file FILE]]"
    print(f"usage: ros2 run rfsea_ros {executable} {ros_args}\n")
    for paragraph in plain_text(summary).strip().split("\n\n"):
        print(textwrap.fill(" ".join(paragraph.split()), HELP_WIDTH) + "\n")
    print("parameters:")
    indent = " " * (_NAME_COLUMN + 2)
    for name, text in parameters:
        first = f"  {name:<{_NAME_COLUMN - 1}} " if len(name) < _NAME_COLUMN - 1 else None
        if first is None:  # a long name has its text on the next line
            print(f"  {name}")
        lines = textwrap.wrap(text, HELP_WIDTH - len(indent))
        for number, line in enumerate(lines):
            print((first if number == 0 and first is not None else indent) + line)


def plain_text(text: str) -> str:
    """A docstring's reStructuredText markup as plain text (``name``, :class:`~a.b.Name`)."""
    text = re.sub(r":\w+:`~?(?:[\w.]+\.)?([^`.]+)`", r"\1", text)  # roles: the last name
    return re.sub(r"``([^`]+)``", r"\1", text)


def reject_other_arguments(argv: Sequence[str]) -> None:
    """ParameterError for arguments outside ``--ros-args`` (our executables take none).

    ``-p duration_s:=1`` without ``--ros-args`` would otherwise be ignored
    silently (rcl reads only what follows ``--ros-args``).
    """
    from rclpy.utilities import remove_ros_args

    others = remove_ros_args(list(argv))[1:]
    if others:
        raise ParameterError(
            f"unexpected argument {others[0]!r}: parameters go after --ros-args "
            "(--ros-args -p NAME:=VALUE); --help lists them"
        )


def init_rclpy(argv: Sequence[str]) -> None:
    """``rclpy.init`` with our signal handling; a bad command line is one ParameterError.

    rcl parses ``--ros-args`` (parameter files, remaps) here; its error names
    the argument and ends with C source locations, which are cut off.
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    arguments = list(argv)
    ros_args = arguments[arguments.index("--ros-args") + 1 :] if "--ros-args" in arguments else []
    for option, value in zip(ros_args, ros_args[1:]):
        if option == "--params-file" and not Path(value).is_file():
            raise ParameterError(f"parameter file not found: {value} (--params-file)")
    try:
        rclpy.init(args=arguments, signal_handler_options=SignalHandlerOptions.NO)
    except rclpy._rclpy_pybind11.RCLError as err:  # the one type rcl's init raises
        text = str(err).replace("failed to initialize rcl: ", "")
        text = re.sub(r",? at /\S+:\d+", "", text).strip().rstrip(",")
        raise ParameterError(f"bad command line: {text}") from None
    try:
        reject_other_arguments(arguments)
    except ParameterError:
        rclpy.try_shutdown()
        raise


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


def spin(
    build: Callable[[list[Any]], None],
    argv: Sequence[str] | None = None,
    *,
    until: Callable[[], bool] | None = None,
    finish: Callable[[], None] | None = None,
) -> int:
    """rclpy.init, build nodes, spin until Ctrl-C, SIGTERM or ``until()``; clean up; exit status.

    ``build(nodes)`` creates the nodes and appends each to ``nodes`` as it
    goes, in the order they are to be destroyed (a driver first: its last act
    is zero current); a node built before a failure is destroyed all the same.
    ``finish()`` runs after spinning, before the nodes go (a summary).  Ctrl-C
    and SIGTERM are handled here (:class:`StopSignals`), not by rclpy, so
    that the context is still valid while the nodes are destroyed.  A user's
    mistake (bad parameters, a bad command line) is one line and status 1.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    with StopSignals() as stop:
        try:
            init_rclpy(sys.argv if argv is None else argv)
        except ParameterError as err:
            print(f"error: {err}", file=sys.stderr)
            return 1
        nodes: list[Any] = []
        executor = SingleThreadedExecutor()
        status = 0
        try:
            build(nodes)
            for node in nodes:
                executor.add_node(node)
            while rclpy.ok() and not stop.requested and not (until is not None and until()):
                executor.spin_once(timeout_sec=0.05)  # returns often enough for a stop to be seen
            if until is not None and not stop.requested:
                time.sleep(0.2)  # let the last messages leave
        except KeyboardInterrupt:
            pass
        except user_errors() as err:
            print(f"error: {err}", file=sys.stderr)
            status = 1
        finally:
            if finish is not None:
                finish()
            executor.shutdown(timeout_sec=2.0)
            for node in nodes:
                node.destroy_node()
            rclpy.try_shutdown()
    return status


def spin_node(
    make_node: Callable[[], Any],
    argv: Sequence[str] | None = None,
    *,
    until: Callable[[Any], bool] | None = None,
) -> int:
    """:func:`spin` for one node (``until(node)`` ends it: ``bag_player`` at the end of its bag)."""
    nodes: list[Any] = []

    def build(created: list[Any]) -> None:
        created.append(make_node())
        nodes.extend(created)

    return spin(build, argv, until=None if until is None else (lambda: until(nodes[0])))


def node_main(
    executable: str,
    summary: str,
    parameters: Iterable[tuple[str, str]],
    make_node: Callable[[], Any],
    argv: Sequence[str] | None = None,
    *,
    until: Callable[[Any], bool] | None = None,
) -> int:
    """A one-node executable: ``--help`` prints ``parameters``, else the node spun until stopped.

    Returns the exit status (see :func:`spin_node`).
    """
    arguments = list(sys.argv if argv is None else argv)
    if wants_help(arguments):
        print_help(executable, summary, parameters)
        return 0
    return spin_node(make_node, arguments, until=until)
