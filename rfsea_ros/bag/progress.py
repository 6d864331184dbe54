"""How the bag tools report progress: a reporter the caller supplies (the command line's bar).

A :data:`Reporter` is called as ``reporter(label, total)`` and returns an
object with ``update(done)`` and ``close()``; :func:`silent` reports nothing.
Long jobs call ``update`` every few thousand messages, which is also where
the command line's reporter stops a job that was interrupted.
"""

from __future__ import annotations

from typing import Callable, Protocol


class Report(Protocol):
    """The progress report of one job, as a :data:`Reporter` returns it."""

    def update(self, done: int) -> None:
        """Say that ``done`` of the job's ``total`` items are done."""

    def close(self) -> None:
        """End the report."""


Reporter = Callable[[str, int], Report]


class _Silent:
    def update(self, done: int) -> None:
        pass

    def close(self) -> None:
        pass


def silent(label: str, total: int) -> Report:
    """A reporter that reports nothing."""
    return _Silent()


__all__ = ["Report", "Reporter", "silent"]
