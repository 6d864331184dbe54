"""The committed example bags: what bags/README.md says they are.

They are reproducible from its command.
"""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import pytest

from rfsea_ros.bag.replayer import replay
from test.tools.bagread import read_all, stamp_ns

BAGS = Path(__file__).resolve().parents[2] / "bags"
LENGTHS = {
    "thesis_no_drive": 3000,
    "thesis_drive": 3000,
    "fast_push": 1500,
    "zero_force_slow_push": 2500,
    "zero_force_fast_push": 1200,
    "zero_force_slow_push_estimate": 2500,
    "zero_force_fast_push_estimate": 1200,
    "calibration": 12000,
}


def make_bags_commands() -> list[list[str]]:
    """The ``rfsea simulate`` arguments of the Makefile's ``bags`` target (the README's command)."""
    makefile = (BAGS.parent / "Makefile").read_text()
    lines = [line for line in makefile.splitlines() if "rfsea simulate" in line]
    return [line.split("rfsea simulate", 1)[1].split() for line in lines]


def make_bags_scenarios() -> list[str]:
    """The scenarios the ``bags`` target simulates."""
    return [
        name
        for words in make_bags_commands()
        for name in itertools.takewhile(lambda word: not word.startswith("-"), words)
    ]


def test_every_committed_bag_is_documented_and_made_by_make_bags():
    committed = {p.name for p in BAGS.iterdir() if p.is_dir()}
    assert committed == set(LENGTHS) == set(make_bags_scenarios())
    readme = (BAGS / "README.md").read_text()
    for name in committed:
        assert f"`{name}/`" in readme, name


@pytest.mark.parametrize("name", sorted(LENGTHS))
def test_bag_has_the_documented_topics_and_length(name):
    messages = read_all(BAGS / name)
    assert set(messages) == {"/stage/x/joint_states", "/stage/x/load_cell", "/stage/applied_force"}
    assert all(len(v) == LENGTHS[name] for v in messages.values())
    first = messages["/stage/x/joint_states"][0][1]
    assert stamp_ns(first) == 1_767_225_600 * 1_000_000_000  # 2026-01-01T00:00:00Z


def test_replaying_the_thesis_bag_shows_what_the_readme_says(tmp_path):
    """The replay's figures are the core's on the same simulation, and the READMEs' numbers."""
    import rfsea_core
    from rfsea_core.evaluation import SETTLE_S, compare
    from rfsea_core.scenarios import scenario

    report = replay(BAGS / "thesis_drive", tmp_path / "out")
    spring, estimate, count = report.errors_against["x"]["load cell"]
    assert count == 3000 - round(SETTLE_S / 1e-3)  # the start-up is left out, as everywhere
    params = rfsea_core.ActuatorParams()
    core = compare(scenario("thesis_drive").run(params, 1e-3), params, 1e-3).rms
    assert spring == pytest.approx(core["spring"], rel=1e-9)
    assert estimate == pytest.approx(core["kalman"], rel=1e-9)
    readme = (BAGS.parent / "README.md").read_text() + (BAGS / "README.md").read_text()
    assert f"{spring:.1f} N" in readme and f"{estimate:.2f} N" in readme


def test_bags_are_reproducible_from_the_documented_command(tmp_path):
    for words in make_bags_commands():
        words = [str(tmp_path) if w == "bags" else w for w in words if w != "--overwrite"]
        result = subprocess.run(
            [sys.executable, "-m", "rfsea_ros.cli", "simulate", *words],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert result.returncode == 0, result.stderr
    for name in LENGTHS:
        made, committed = read_all(tmp_path / name), read_all(BAGS / name)
        for topic in committed:
            assert [(t, repr(m)) for t, m in made[topic]] == [
                (t, repr(m)) for t, m in committed[topic]
            ], topic
