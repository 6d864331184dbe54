"""A progress bar on stderr for long offline jobs: on a terminal only, with rate and ETA."""

from __future__ import annotations

import sys
import threading
import time
from typing import Callable, TextIO

#: Set by the command line's SIGINT/SIGTERM handler (which raises nothing itself).  Long jobs
#: call :meth:`Progress.update` often; it raises KeyboardInterrupt while this is set, in
#: ordinary code, where nothing can swallow it.
STOP = threading.Event()

#: Width of the bar, in characters.
BAR_WIDTH = 24


def progress_bar(quiet: bool = False) -> "Callable[[str, int], Progress]":
    """A reporter for the bag tools (:mod:`rfsea_ros.bag.progress`).

    This bar, or (``quiet``) a silent one that still stops an interrupted job.
    """
    return lambda label, total: Progress(label, total, quiet=quiet)


def duration(seconds: float) -> str:
    """``m:ss`` (or ``h:mm:ss`` from an hour on) of a number of seconds."""
    whole = max(int(round(seconds)), 0)
    hours, rest = divmod(whole, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


def rate_text(per_second: float) -> str:
    """Items per second, short: ``850/s``, ``12.3k/s``, ``1.20M/s``."""
    if per_second >= 1e6:
        return f"{per_second / 1e6:.2f}M/s"
    if per_second >= 1e4:
        return f"{per_second / 1e3:.1f}k/s"
    return f"{per_second:.0f}/s"


class Progress:
    """``label [#####.....]  42 % 12.3k/s ETA 0:07`` redrawn at most five times a second.

    Only on a terminal: in a pipe or a CI log it prints nothing (the job's
    result says what happened).  ``quiet=True`` silences it too.  The rate is
    items done since the first update over the time since then; the ETA is
    what is left at that rate.  ``clock`` is the time source (seconds).
    """

    def __init__(
        self,
        label: str,
        total: int,
        *,
        stream: TextIO | None = None,
        quiet: bool = False,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.label, self.total = label, max(int(total), 1)
        self.stream = stream or sys.stderr
        self.clock = clock
        self.quiet = quiet or not (hasattr(self.stream, "isatty") and self.stream.isatty())
        self._start = clock()
        self._last_draw = -1.0
        self._drawn = False

    def line(self, done: int, now: float) -> str:
        """The bar's text for ``done`` items at time ``now``."""
        fraction = min(max(done, 0) / self.total, 1.0)
        filled = int(fraction * BAR_WIDTH)
        text = f"{self.label} [{'#' * filled}{'.' * (BAR_WIDTH - filled)}] {100 * fraction:3.0f} %"
        elapsed = now - self._start
        if done > 0 and elapsed > 0:
            rate = done / elapsed
            text += f" {rate_text(rate)}"
            if done < self.total:
                text += f" ETA {duration((self.total - done) / rate)}"
            else:
                text += f" in {duration(elapsed)}"
        return text

    def update(self, done: int) -> None:
        """Show ``done`` of the total; raise KeyboardInterrupt once :data:`STOP` is set."""
        if STOP.is_set():
            raise KeyboardInterrupt
        if self.quiet:
            return
        now = self.clock()
        if now - self._last_draw >= 0.2 or done >= self.total:
            self._last_draw = now
            self.stream.write("\r" + self.line(done, now) + "\033[K")
            self.stream.flush()
            self._drawn = True

    def close(self) -> None:
        """End the redrawn line."""
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()
