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


#: A YAML flow list of bare axis names: ``[x, y]``, ``[y,x]``, ``[y]``.
_AXIS_LIST = re.compile(r"\[\s*[xyXY]\s*(?:,\s*[xyXY]\s*)*\]")


def quote_axis_lists(argv: Sequence[str]) -> list[str]:
    """``argv`` with every ``-p NAME:=[x, y]`` of ``--ros-args`` written ``-p NAME:=['x', 'y']``.

    rcl types ``-p`` values as YAML 1.1, where a bare ``y`` is the boolean
    true: ``axes:=[x, y]`` would be ``[x, true]``, a list rcl refuses ("Sequence
    should be of same type").  A list of bare axis names is meant as strings,
    so it is quoted before rcl sees it; every other value is left as it is.
    """
    arguments = list(argv)
    in_ros_args = False
    for index, argument in enumerate(arguments):
        if argument == "--ros-args":
            in_ros_args = True
        elif argument == "--":
            in_ros_args = False
        elif in_ros_args and index > 0 and arguments[index - 1] in ("-p", "--param"):
            name, assign, value = argument.partition(":=")
            if assign and _AXIS_LIST.fullmatch(value.strip()):
                axes = re.findall(r"[xyXY]", value)
                arguments[index] = f"{name}:=[{', '.join(repr(a.lower()) for a in axes)}]"
    return arguments


def wildcard_sections_first(text: str) -> str | None:
    """A parameter file's text with its wildcard sections (``/**:``) moved first; None if in order.

    ROS's rule is that a node's own section overrides the wildcard whatever
    their order in the file; rclpy merges the sections that match a node in
    file order, so a ``/**`` after the node's section would win.  Moving the
    top-level wildcard sections first, as whole blocks of text (comments and
    values untouched, so rcl types every value as before), gives ROS's rule.
    A file not in block layout (flow style at the top) is left as it is.
    """
    head: list[str] = []
    blocks: list[tuple[bool, list[str]]] = []
    for line in text.splitlines(keepends=True):
        if line[:1].strip() and line[0] != "#" and not line.startswith(("---", "...", "%")):
            if line[0] in "{[":
                return None
            key = line.split(":", 1)[0].strip().strip("'\"")
            blocks.append(("*" in key, [line]))
        elif blocks:
            blocks[-1][1].append(line)
        else:
            head.append(line)
    wildcards = [lines for wildcard, lines in blocks if wildcard]
    others = [lines for wildcard, lines in blocks if not wildcard]
    if (
        not wildcards
        or not others
        or [w for w, _ in blocks][: len(wildcards)] == [True] * len(wildcards)
    ):
        return None
    ordered = [line for lines in wildcards + others for line in lines]
    ordered = [line if line.endswith("\n") else line + "\n" for line in ordered]
    return "".join(head) + "".join(ordered)


#: A parameter file's line ``name: [x, y]`` (a flow list of bare axis names, maybe a comment).
_AXIS_LIST_LINE = re.compile(
    r"^(?P<key>\s*[\w.\"']+\s*:\s*)(?P<list>\[\s*[xyXY]\s*(?:,\s*[xyXY]\s*)*\])"
    r"(?P<rest>\s*(?:#.*)?)$"
)


def quote_axis_lists_in_file(text: str) -> str | None:
    """A parameter file's ``axes: [x, y]`` lines as ``axes: ['x', 'y']``; None if there are none.

    The same YAML 1.1 trap as on the command line (:func:`quote_axis_lists`).
    """
    changed = False
    lines = text.splitlines(keepends=True)
    for number, line in enumerate(lines):
        body = line.rstrip("\r\n")
        match = _AXIS_LIST_LINE.match(body)
        if match:
            axes = ", ".join(repr(a.lower()) for a in re.findall(r"[xyXY]", match["list"]))
            lines[number] = f"{match['key']}[{axes}]{match['rest']}{line[len(body) :]}"
            changed = True
    return "".join(lines) if changed else None


def _wildcards_first_file(path: Path) -> str | None:
    """A temporary copy of ``path`` as ROS reads it, or None if the file is that already.

    Its wildcard sections first (:func:`wildcard_sections_first`) and its
    lists of bare axes quoted (:func:`quote_axis_lists_in_file`).
    """
    import tempfile

    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None  # rcl reads it and says what is wrong
    reordered = wildcard_sections_first(text)
    quoted = quote_axis_lists_in_file(reordered if reordered is not None else text)
    reordered = quoted if quoted is not None else reordered
    if reordered is None:
        return None
    handle, name = tempfile.mkstemp(prefix=f".{path.stem}-", suffix=".yaml")
    with open(handle, "w", encoding="utf-8") as stream:
        stream.write(reordered)
    return name


def init_rclpy(argv: Sequence[str]) -> None:
    """``rclpy.init`` with our signal handling; a bad command line is one ParameterError.

    rcl parses ``--ros-args`` (parameter files, remaps) here; its error names
    the argument and ends with C source locations, which are cut off.
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    arguments = quote_axis_lists(argv)
    start = arguments.index("--ros-args") + 1 if "--ros-args" in arguments else len(arguments)
    reordered: dict[str, str] = {}  # temporary file -> the user's file
    try:
        for index in range(start, len(arguments) - 1):
            if arguments[index] != "--params-file":
                continue
            given = arguments[index + 1]
            if not Path(given).is_file():
                raise ParameterError(f"parameter file not found: {given} (--params-file)")
            temporary = _wildcards_first_file(Path(given))
            if temporary is not None:
                reordered[temporary] = given
                arguments[index + 1] = temporary
        try:
            rclpy.init(args=arguments, signal_handler_options=SignalHandlerOptions.NO)
        except rclpy._rclpy_pybind11.RCLError as err:  # the one type rcl's init raises
            text = str(err).replace("failed to initialize rcl: ", "")
            text = re.sub(r",? at /\S+:\d+", "", text).strip().rstrip(",")
            for temporary, given in reordered.items():
                text = text.replace(temporary, given)
            raise ParameterError(f"bad command line: {text}") from None
        try:
            reject_other_arguments(arguments)  # (parses the arguments again, the files too)
        except ParameterError:
            rclpy.try_shutdown()
            raise
    finally:
        for temporary in reordered:  # rcl has read them (parameter files are parsed at init)
            Path(temporary).unlink(missing_ok=True)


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
