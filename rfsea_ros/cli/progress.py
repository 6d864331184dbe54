"""A small progress line on stderr for long offline jobs."""

from __future__ import annotations

import sys
import threading
import time
from typing import Callable, TextIO

#: Set by the command line's SIGINT/SIGTERM handler (which raises nothing itself).  Long jobs
#: call :meth:`Progress.update` often; it raises KeyboardInterrupt while this is set, in
#: ordinary code, where nothing can swallow it.
STOP = threading.Event()


def progress_bar(quiet: bool = False) -> "Callable[[str, int], Progress]":
    """A reporter for the bag tools (:mod:`rfsea_ros.bag.progress`).

    This bar, or (``quiet``) a silent one that still stops an interrupted job.
    """
    return lambda label, total: Progress(label, total, quiet=quiet)


class Progress:
    """Shows ``label: done/total (pct)`` at most a few times a second.

    On a terminal it redraws one line; otherwise (CI logs) it prints a line
    every 25 %.  ``quiet=True`` silences it.
    """

    def __init__(
        self, label: str, total: int, *, stream: TextIO | None = None, quiet: bool = False
    ) -> None:
        self.label, self.total = label, max(int(total), 1)
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self._tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last_draw = 0.0
        self._last_quarter = -1

    def update(self, done: int) -> None:
        """Show ``done`` of the total; raise KeyboardInterrupt once :data:`STOP` is set."""
        if STOP.is_set():
            raise KeyboardInterrupt
        if self.quiet:
            return
        fraction = min(done / self.total, 1.0)
        if self._tty:
            now = time.monotonic()
            if now - self._last_draw >= 0.2 or done >= self.total:
                self._last_draw = now
                self.stream.write(f"\r{self.label}: {done}/{self.total} ({100 * fraction:3.0f} %)")
                self.stream.flush()
        else:
            quarter = int(fraction * 4)
            if quarter > self._last_quarter:
                self._last_quarter = quarter
                self.stream.write(f"{self.label}: {done}/{self.total} ({100 * fraction:3.0f} %)\n")

    def close(self) -> None:
        """End the redrawn line on a terminal."""
        if not self.quiet and self._tty:
            self.stream.write("\n")
            self.stream.flush()
