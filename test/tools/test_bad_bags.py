"""Bad input to rfsea replay: a full disk, metadata that lies, messages of another type.

Each bad bag is written into tmp_path with rosbags' own writer (or a good bag
with its metadata edited); the expectations are one line and exit status 1 for
a refusal, no output left behind, the input unchanged, or a correct result
where the data allow one.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from rfsea_ros.bag.replayer import replay
from rfsea_ros.cdr import JointStateEncoder, encode_float64
from rfsea_ros.contract import joint_names
from test.tools.bagread import read_all, stamp_ns
from test.tools.test_output_safety import fingerprint

TYPES = get_typestore(Stores.ROS2_JAZZY)
EPOCH = 1_767_225_600 * 1_000_000_000
JOINT_STATE = "sensor_msgs/msg/JointState"


def run_cli(*args: str, limit_file_size: int | None = None) -> subprocess.CompletedProcess[str]:
    """``rfsea`` in a child; with ``limit_file_size`` no file it writes may grow past that.

    RLIMIT_FSIZE is how a full disk is had without privileges: a write past the
    limit fails with EFBIG, as one on a full disk fails with ENOSPC (SIGXFSZ,
    which would kill the process instead, is ignored as a daemon's shell does).
    """
    setup = ""
    if limit_file_size is not None:
        setup = (
            "import resource, signal; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
            f"resource.setrlimit(resource.RLIMIT_FSIZE, ({limit_file_size}, {limit_file_size})); "
        )
    code = setup + "import sys; from rfsea_ros.cli.main import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120
    )


def one_line_error(result: subprocess.CompletedProcess[str], *fragments: str) -> str:
    assert result.returncode == 1, (result.returncode, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


def joint_state_bytes(axis: str, k: int) -> bytes:
    """The stage at rest (no reading the observers' gates could refuse), at 1 kHz."""
    return JointStateEncoder(joint_names(axis)).encode(
        EPOCH + k * 1_000_000, (0.0, 0.0), (0.0, 0.0)
    )


def read_topic(bag: Path, topic: str) -> list:
    """The messages of one topic, read with plain rosbags (the others may not decode)."""
    with AnyReader([bag], default_typestore=TYPES) as reader:
        wanted = [c for c in reader.connections if c.topic == topic]
        return [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(wanted)]


# -- a full disk --------------------------------------------------------------------------------


def test_a_full_disk_while_writing_is_one_line_no_output_and_the_input_intact(sim_bag, tmp_path):
    before = fingerprint(sim_bag)
    input_size = sum(p.stat().st_size for p in sim_bag.iterdir())
    out = tmp_path / "out"
    result = run_cli("replay", str(sim_bag), "-o", str(out), limit_file_size=input_size // 2)
    one_line_error(result, "cannot write", str(out), "File too large", "nothing was written")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sim"]  # no output, no temporary
    assert fingerprint(sim_bag) == before


def test_a_full_disk_keeps_an_old_output_as_it_was(sim_bag, tmp_path):
    out = tmp_path / "out"
    assert run_cli("replay", str(sim_bag), "-o", str(out)).returncode == 0
    old = fingerprint(out)
    input_size = sum(p.stat().st_size for p in sim_bag.iterdir())
    result = run_cli(
        "replay", str(sim_bag), "-o", str(out), "--overwrite", limit_file_size=input_size // 2
    )
    one_line_error(result, "File too large", "the old output is as it was")
    assert fingerprint(out) == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "sim"]


# -- metadata that lies -------------------------------------------------------------------------


def test_metadata_naming_the_wrong_storage_is_refused_in_one_line(sim_bag, tmp_path):
    """The metadata says sqlite3, the file is mcap: refused.

    The metadata is what says how to read the files; guessing past it could read
    something else than was recorded.
    """
    metadata = sim_bag / "metadata.yaml"
    metadata.write_text(
        metadata.read_text().replace("storage_identifier: mcap", "storage_identifier: sqlite3")
    )
    before = fingerprint(sim_bag)
    result = run_cli("replay", str(sim_bag), "-o", str(tmp_path / "out"))
    one_line_error(result, "cannot read bag", "not a database")
    assert not (tmp_path / "out").exists() and fingerprint(sim_bag) == before


@pytest.mark.parametrize("count", [3, 10**7])
def test_metadata_with_wrong_message_counts_still_replays_every_message(sim_bag, tmp_path, count):
    """Counts too small or too large: every message of the data is replayed.

    The data are the record; the counts only size the progress bar, and the
    output's metadata has the true ones (rosbags' writer counts what it writes).
    """
    metadata = sim_bag / "metadata.yaml"
    text = metadata.read_text()
    lied = "\n".join(
        line.split(":")[0] + f": {count}" if line.strip().startswith("message_count:") else line
        for line in text.splitlines()
    )
    assert lied != text
    metadata.write_text(lied + "\n")
    out = tmp_path / "out"
    report = replay(sim_bag, out)
    after = read_all(out)
    assert report.axes["x"].samples == 500
    for axis in "xy":
        assert len(after[f"/stage/{axis}/external_force"]) == 500
        assert len(after[f"/stage/{axis}/joint_states"]) == 500
    import yaml

    info = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == sum(len(v) for v in after.values())


# -- messages of another type on the contract's topics ------------------------------------------


def write_mixed_bag(path: Path, topic: str, other_type: str, other_bytes: bytes) -> Path:
    """Joint states of x, and on ``topic`` a second connection of another type."""
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    joint = writer.add_connection("/stage/x/joint_states", JOINT_STATE, typestore=TYPES)
    other = writer.add_connection(topic, other_type, typestore=TYPES)
    for k in range(50):
        writer.write(joint, EPOCH + k * 1_000_000, joint_state_bytes("x", k))
        if k % 10 == 5:
            writer.write(other, EPOCH + k * 1_000_000 + 1, other_bytes)
    writer.close()
    return path


@pytest.mark.parametrize("topic", ["/stage/x/joint_states", "/stage/x/load_cell"])
def test_a_contract_topic_with_messages_of_two_types_is_refused_naming_both(tmp_path, topic):
    """Refused, naming the types.

    The samples of such a topic cannot all be what the contract says, and
    estimating over only those of the right type would silently drop the others.
    """
    bag = write_mixed_bag(tmp_path / "mixed", topic, "std_msgs/msg/Float64", encode_float64(1.0))
    if topic.endswith("load_cell"):  # a load cell of the right type too, so both types are there
        bag = tmp_path / "mixed_load_cell"
        writer = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        joint = writer.add_connection("/stage/x/joint_states", JOINT_STATE, typestore=TYPES)
        wrench = writer.add_connection(topic, "geometry_msgs/msg/WrenchStamped", typestore=TYPES)
        other = writer.add_connection(topic, "std_msgs/msg/Float64", typestore=TYPES)
        for k in range(50):
            writer.write(joint, EPOCH + k * 1_000_000, joint_state_bytes("x", k))
            writer.write(other, EPOCH + k * 1_000_000, encode_float64(1.0))
        writer.close()
        del wrench
    result = run_cli("replay", str(bag), "-o", str(tmp_path / "out"))
    one_line_error(result, topic, "several types", "std_msgs/msg/Float64")
    assert not (tmp_path / "out").exists()


def test_bytes_of_another_type_on_the_joint_state_connection_are_rejected_samples(tmp_path):
    """Float64 bytes recorded under the JointState connection: rejected samples, counted.

    Each such message (a mislabelled publisher) is a rejected sample
    (``malformed``) with no output since it has no stamp; the good ones are
    estimated as if it were not there (the observer bridges the gap), and the
    replay goes on rather than losing the rest of the bag.
    """
    bag = tmp_path / "mislabelled"
    writer = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    joint = writer.add_connection("/stage/x/joint_states", JOINT_STATE, typestore=TYPES)
    for k in range(50):
        raw = encode_float64(float(k)) if k in (20, 21, 35) else joint_state_bytes("x", k)
        writer.write(joint, EPOCH + k * 1_000_000, raw)
    writer.close()
    clean = tmp_path / "clean"
    writer = Writer(clean, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    joint = writer.add_connection("/stage/x/joint_states", JOINT_STATE, typestore=TYPES)
    for k in (k for k in range(50) if k not in (20, 21, 35)):
        writer.write(joint, EPOCH + k * 1_000_000, joint_state_bytes("x", k))
    writer.close()
    report = replay(bag, tmp_path / "out")
    assert report.axes["x"].rejected == {"malformed": 3}
    assert "malformed 3" in report.table()
    replay(clean, tmp_path / "clean_out")
    got, reference = (
        {stamp_ns(m): m.wrench.force.x for m in read_topic(out, "/stage/x/external_force")}
        for out in (tmp_path / "out", tmp_path / "clean_out")
    )
    assert list(got) == list(reference)  # the same stamps: none for the three
    np.testing.assert_array_equal(list(got.values()), list(reference.values()))
    assert report.axes["x"].samples == 50 and report.axes["x"].written == 47
    assert not report.axes["x"].jumps
