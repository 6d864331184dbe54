"""The command line's progress bar: rate and ETA on a terminal, nothing otherwise."""

from __future__ import annotations

import io

import pytest

from rfsea_ros.cli.progress import STOP, Progress, duration, rate_text


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_the_bar_shows_the_rate_and_the_time_left_at_that_rate():
    clock, stream = Clock(), Terminal()
    bar = Progress("writing", 60_000, stream=stream, clock=clock)
    clock.now += 2.0
    bar.update(20_000)  # 10 000 items/s, 40 000 left: 4 s
    last = stream.getvalue().split("\r")[-1]
    assert "writing [########................]  33 %" in last
    assert "10.0k/s" in last and "ETA 0:04" in last
    clock.now += 4.0
    bar.update(60_000)
    bar.close()
    last = stream.getvalue().split("\r")[-1]
    assert "100 %" in last and "in 0:06" in last and last.endswith("\n")


def test_nothing_is_printed_off_a_terminal_or_when_quiet():
    for stream, quiet in ((io.StringIO(), False), (Terminal(), True)):
        bar = Progress("reading", 10, stream=stream, quiet=quiet)
        bar.update(5)
        bar.close()
        assert stream.getvalue() == ""


def test_an_interrupt_stops_the_job_even_when_quiet():
    bar = Progress("reading", 10, stream=io.StringIO(), quiet=True)
    STOP.set()
    try:
        with pytest.raises(KeyboardInterrupt):
            bar.update(1)
    finally:
        STOP.clear()


@pytest.mark.parametrize(
    ("seconds", "text"), [(0.4, "0:00"), (59.6, "1:00"), (3599, "59:59"), (3600 + 61, "1:01:01")]
)
def test_durations(seconds, text):
    assert duration(seconds) == text


@pytest.mark.parametrize(
    ("rate", "text"), [(850, "850/s"), (12_345, "12.3k/s"), (1.2e6, "1.20M/s")]
)
def test_rates(rate, text):
    assert rate_text(rate) == text
