"""Data is sacred: rfsea replay never harms its input and never leaves half a bag.

It refuses in one line before it reads anything, and writes bags as rosbag2 names them.
"""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

import rfsea_core
from rfsea_core.errors import ParameterError
from rfsea_core.scenarios import scenario
from rfsea_ros.bag.errors import BagError
from rfsea_ros.bag.replayer import replay
from rfsea_ros.bag.simulated import write_simulation_bag
from rfsea_ros.bag.writer import BagOutput
from test.tools.bagread import read_all


def fingerprint(path: Path) -> dict[str, str]:
    """Every file under a path and the hash of its bytes."""
    return {
        str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(path.rglob("*"))
        if p.is_file()
    }


def run_cli(*args: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rfsea_ros.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
        **kwargs,
    )


def one_line_error(result: subprocess.CompletedProcess, *fragments: str) -> None:
    assert result.returncode == 1, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


@pytest.fixture()
def guarded_bag(sim_bag):
    """The simulated bag and its fingerprint, checked unchanged after the test."""
    before = fingerprint(sim_bag)
    yield sim_bag
    assert fingerprint(sim_bag) == before, "the input bag was modified"


# -- outputs that would harm the input ---------------------------------------------------


@pytest.mark.parametrize(
    "where, message",
    [
        (lambda bag: bag, "is the input bag"),
        (lambda bag: bag.parent, "contains the input bag"),
        (lambda bag: bag / "sub", "lies inside the input bag"),
        (lambda bag: next(bag.glob("*.mcap")), "lies inside the input bag"),
    ],
)
def test_an_output_that_is_contains_or_lies_inside_the_input_is_refused(
    guarded_bag, where, message
):
    with pytest.raises(BagError, match=message):
        replay(guarded_bag, where(guarded_bag), overwrite=True)


def test_symlinks_are_resolved(guarded_bag, tmp_path):
    link = tmp_path / "link_to_input"
    link.symlink_to(guarded_bag, target_is_directory=True)
    with pytest.raises(BagError, match="is the input bag"):
        replay(guarded_bag, link, overwrite=True)
    parent_link = tmp_path / "parent_link"
    parent_link.symlink_to(guarded_bag.parent, target_is_directory=True)
    with pytest.raises(BagError, match="contains the input bag"):
        replay(guarded_bag, parent_link, overwrite=True)


def test_overwrite_replaces_only_a_bag(guarded_bag, tmp_path):
    folder = tmp_path / "my_results"
    folder.mkdir()
    (folder / "notes.txt").write_text("a week of work")
    with pytest.raises(BagError, match="exists and is not a bag; refusing to replace it"):
        replay(guarded_bag, folder, overwrite=True)
    assert (folder / "notes.txt").read_text() == "a week of work"
    plain = tmp_path / "plain_file"
    plain.write_text("keep me")
    with pytest.raises(BagError, match="not a bag"):
        replay(guarded_bag, plain, overwrite=True)
    assert plain.read_text() == "keep me"


def test_an_unwritable_or_missing_output_directory_is_refused_before_reading(tmp_path, monkeypatch):
    """The bag named here does not even exist: the output is checked first."""
    missing_input = tmp_path / "not_there"
    with pytest.raises(BagError, match="output directory .* does not exist"):
        replay(missing_input, tmp_path / "nowhere" / "out")
    monkeypatch.setattr(os, "access", lambda path, mode: False)  # (root may write anywhere)
    with pytest.raises(BagError, match="is not writable"):
        replay(missing_input, tmp_path / "out")


def test_parameters_are_checked_before_the_bag_is_read(tmp_path, sim_bag, monkeypatch):
    import rfsea_ros.bag.replayer as module

    def never(*args, **kwargs):
        raise AssertionError("the bag was read before the parameters were checked")

    monkeypatch.setattr(module, "scan_stage_bag", never)
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "/**:\n  ros__parameters:\n    x:\n      load_mass: -3.0\n    y:\n      load_mass: 27.0\n"
    )
    with pytest.raises(ParameterError, match="load_mass"):
        replay(sim_bag, tmp_path / "out", params_file=bad)
    with pytest.raises(ParameterError, match="force_bandwidth_hz"):
        replay(sim_bag, tmp_path / "out", settings={"force_bandwidth_hz": -1.0})
    with pytest.raises(BagError, match="unknown storage"):
        replay(sim_bag, tmp_path / "out", storage="rosbag1")
    assert not (tmp_path / "out").exists()


def test_binary_and_directory_parameter_files_are_one_line_errors(sim_bag, tmp_path):
    binary = tmp_path / "params.bin"
    binary.write_bytes(bytes(range(256)) * 4)
    one_line_error(
        run_cli("replay", str(sim_bag), "-o", str(tmp_path / "out"), "--params", str(binary)),
        "not a text file",
    )
    one_line_error(
        run_cli("replay", str(sim_bag), "-o", str(tmp_path / "out"), "--params", str(tmp_path)),
        "is a directory",
    )


@pytest.mark.parametrize("corruption", ["garbage", "truncated", "wrong_count", "empty"])
def test_a_corrupt_metadata_file_is_a_one_line_error(sim_bag, tmp_path, corruption):
    metadata = sim_bag / "metadata.yaml"
    text = metadata.read_text()
    metadata.write_text(
        {
            "garbage": "\x00\x01 not yaml: [",
            "truncated": text[: len(text) // 3],
            "wrong_count": text.replace("version: 9", "version: 999"),
            "empty": "",
        }[corruption]
    )
    one_line_error(run_cli("replay", str(sim_bag), "-o", str(tmp_path / "out")), "cannot read bag")
    assert not (tmp_path / "out").exists()


# -- what is written, and what is left after an interrupt ------------------------------------


def test_data_files_are_named_as_rosbag2_names_them(guarded_bag, tmp_path):
    out = tmp_path / "estimated"
    replay(guarded_bag, out)
    assert sorted(p.name for p in out.iterdir()) == ["estimated_0.mcap", "metadata.yaml"]
    info = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["relative_file_paths"] == ["estimated_0.mcap"]
    assert [f["path"] for f in info["files"]] == ["estimated_0.mcap"]
    assert read_all(out)["/stage/x/external_force"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], (
        "a hidden temporary was left"
    )
    sqlite = tmp_path / "as_sqlite"
    replay(guarded_bag, sqlite, storage="sqlite3")
    assert (sqlite / "as_sqlite_0.db3").is_file()


def test_the_committed_example_bags_are_named_as_rosbag2_names_them():
    bags = Path(__file__).resolve().parents[2] / "bags"
    for bag in (p for p in bags.iterdir() if p.is_dir()):
        assert {p.name for p in bag.iterdir()} == {f"{bag.name}_0.mcap", "metadata.yaml"}, bag


def test_a_failure_while_writing_leaves_no_partial_and_the_old_output(
    guarded_bag, tmp_path, monkeypatch
):
    out = tmp_path / "out"
    replay(guarded_bag, out)
    old = fingerprint(out)
    import rfsea_ros.bag.replayer as module

    original = module.BagWriter.write_raw

    def failing(self, topic, timestamp, msg):
        if topic == "/stage/external_force":
            raise OSError(28, "No space left on device")
        return original(self, topic, timestamp, msg)

    monkeypatch.setattr(module.BagWriter, "write_raw", failing)
    with pytest.raises(BagError, match="No space left on device; nothing was written"):
        replay(guarded_bag, out, overwrite=True)
    assert fingerprint(out) == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "sim"]


def test_a_partial_left_by_a_killed_run_is_cleaned_by_the_next(guarded_bag, tmp_path):
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    ).stdout.strip()
    stale = tmp_path / f".out.rfsea-partial-{dead}"
    (stale / "out").mkdir(parents=True)
    replay(guarded_bag, tmp_path / "out")
    assert not stale.exists()


@pytest.fixture(scope="module")
def long_bag(tmp_path_factory):
    """Two axes for 20 s: long enough for a replay to be interrupted half way."""
    params = rfsea_core.ActuatorParams()
    sc = scenario("thesis_drive")
    results = {
        axis: rfsea_core.simulate(
            params,
            20000,
            1e-3,
            motor_torque=lambda t: params.torque_constant * sc.motor_current(t),
            external_force=sc.external_force,
            substeps=1,
            seed=i,
        )
        for i, axis in enumerate("xy")
    }
    return write_simulation_bag(
        tmp_path_factory.mktemp("long") / "long", results, {"x": params, "y": params}
    )


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupt_leaves_no_partial_directory_and_the_input_intact(long_bag, tmp_path, signum):
    before = fingerprint(long_bag)
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rfsea_ros.cli",
            "replay",
            str(long_bag),
            "-o",
            str(tmp_path / "out"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while (
        not list(tmp_path.glob(".out.rfsea-partial-*"))
        and process.poll() is None
        and time.monotonic() < deadline
    ):
        time.sleep(0.02)  # writing has begun: the worst moment
    process.send_signal(signum)
    _, err = process.communicate(timeout=60)
    assert process.returncode == (130 if signum == signal.SIGINT else 143), err
    messages = [
        line for line in err.strip().splitlines() if not line.startswith(("reading:", "writing:"))
    ]
    assert len(messages) == 1 and "interrupted" in messages[0] and "Traceback" not in err, err
    assert list(tmp_path.iterdir()) == []
    assert fingerprint(long_bag) == before


def test_bag_output_checks_have_no_side_effects(tmp_path):
    BagOutput(tmp_path / "new", overwrite=False)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(BagError, match="names no bag directory"):
        BagOutput(tmp_path / "..", overwrite=True)


def test_simulated_bags_write_no_nan(tmp_path):
    params = rfsea_core.ActuatorParams()
    bag = write_simulation_bag(
        tmp_path / "sim", {"x": scenario("fast_push").run(params)}, {"x": params}
    )
    for topic, messages in read_all(bag).items():
        for _, msg in messages:
            values = list(getattr(msg, "position", [])) + list(getattr(msg, "effort", []))
            if hasattr(msg, "wrench"):
                values += [msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z]
            assert np.all(np.isfinite(values)), topic
