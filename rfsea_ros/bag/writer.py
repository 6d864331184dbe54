"""Writing rosbag2 bags of the stage with ``rosbags`` (mcap by default), never half a bag.

:class:`BagOutput` checks where a bag goes before any work is done and
writes it so that nothing is ever left half done; :class:`BagWriter` writes
the messages.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any, Iterable

from .errors import BagError
from .reader import jazzy_typestore, message_types

STORAGES = ("mcap", "sqlite3")


def storage_plugin(name: str) -> Any:
    """The rosbags storage plugin of a storage name (mcap or sqlite3), or BagError."""
    from rosbags.rosbag2 import StoragePlugin

    if name not in STORAGES:
        raise BagError(f"unknown storage {name!r}; choose one of {', '.join(STORAGES)}")
    return StoragePlugin.MCAP if name == "mcap" else StoragePlugin.SQLITE3


#: What a rosbag2 bag directory may hold (metadata, data files and their sqlite side files).
BAG_FILE_SUFFIXES = (".mcap", ".db3", ".db3-shm", ".db3-wal", ".zstd", ".yaml")


def is_bag_directory(path: Path) -> bool:
    """A directory holding ``metadata.yaml`` and nothing but bag files."""
    if not path.is_dir() or path.is_symlink() or not (path / "metadata.yaml").is_file():
        return False
    return all(
        entry.is_file() and entry.name.endswith(BAG_FILE_SUFFIXES) for entry in path.iterdir()
    )


class BagOutput:
    """Where a new bag goes, checked before any work and written so that nothing is ever half done.

    On construction (no side effects): the output must not be, contain or lie
    inside any input (symlinks resolved); an existing output is replaced only
    with ``overwrite`` and only if it is a bag (never a directory of anything
    else, nor a file); its directory must exist and be writable.  Used as a
    context manager it yields a hidden temporary bag path beside the output
    (``.<name>.rfsea-partial-<pid>/<name>``); on success the data file is
    named as rosbag2 names it (``<name>_0.mcap``) and the bag moves into place
    (an old one is replaced only then); on any failure, an interrupt
    included, the temporary goes and an old output is left as it was.
    """

    def __init__(
        self, output: str | Path, *, overwrite: bool, inputs: tuple[Path, ...] = ()
    ) -> None:
        output = checked_output_path(output, inputs, "bag directory")
        if output.exists() or output.is_symlink():
            if not overwrite:
                raise BagError(f"output {output} exists; pass --overwrite to replace it")
            if not is_bag_directory(output):
                raise BagError(f"output {output} exists and is not a bag; refusing to replace it")
        check_parent_writable(output)
        self.output = output
        self._partial = output.parent / f".{output.name}.rfsea-partial-{os.getpid()}"
        self.path = self._partial / output.name

    def __enter__(self) -> Path:
        _remove_stale_partials(self.output)
        start_partial(self._partial, self.output)
        return self.path

    def __exit__(self, exc_type: Any, exc: Any, traceback: Any) -> None:
        try:
            if exc_type is None:
                _name_data_files_as_rosbag2(self.path)
                move_into_place(self.path, self.output)
        finally:
            if self._partial.exists():
                shutil.rmtree(self._partial, ignore_errors=True)


def start_partial(partial: Path, output: Path) -> None:
    """A fresh, empty temporary directory ``partial`` (beside ``output``); BagError if not."""
    if partial.exists():
        shutil.rmtree(partial)
    try:
        partial.mkdir()
    except OSError as err:
        raise BagError(f"cannot write in {output.parent}: {err.strerror}") from err


def move_into_place(staged: Path, output: Path) -> None:
    """``staged`` takes ``output``'s place; an old output goes only once the new one is there."""
    if output.exists() or output.is_symlink():
        old = output.parent / f".{output.name}.rfsea-old-{os.getpid()}"
        if old.exists():
            shutil.rmtree(old)
        output.rename(old)
        staged.rename(output)
        shutil.rmtree(old) if old.is_dir() else old.unlink()
    else:
        staged.rename(output)


def checked_output_path(output: str | Path, inputs: Iterable[Path], kind: str) -> Path:
    """``output`` expanded, refused (BagError) if it names no ``kind`` or overlaps an input.

    It may not be an input, lie inside one, or contain one (symlinks resolved).
    """
    output = Path(output).expanduser()
    if output.name in ("", ".", ".."):
        raise BagError(f"output {output} names no {kind}; give a new directory name")
    resolved = output.resolve()
    for source in inputs:
        source = Path(source).expanduser().resolve()
        if resolved == source:
            raise BagError(f"output {output} is the input bag; choose another output path")
        if source in resolved.parents:
            raise BagError(
                f"output {output} lies inside the input bag {source}; choose a path outside it"
            )
        if resolved in source.parents:
            raise BagError(
                f"output {output} contains the input bag {source}; choose another output path"
            )
    return output


def check_parent_writable(output: Path) -> None:
    """Refuse (BagError) an output whose directory is missing or not writable."""
    parent = output.parent
    if not parent.is_dir():
        raise BagError(f"output directory {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise BagError(f"output directory {parent} is not writable")


def _remove_stale_partials(output: Path) -> None:
    """Temporaries of earlier runs on this output whose process is gone (killed with -9)."""
    for entry in output.parent.glob(f".{output.name}.rfsea-partial-*"):
        pid = entry.name.rsplit("-", 1)[-1]
        if pid.isdigit() and int(pid) != os.getpid() and not _process_alive(int(pid)):
            shutil.rmtree(entry, ignore_errors=True)


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _name_data_files_as_rosbag2(bag: Path) -> None:
    """``<name>.mcap`` (what rosbags writes) -> ``<name>_0.mcap`` (what rosbag2 writes).

    The metadata too.
    """
    metadata = bag / "metadata.yaml"
    text = metadata.read_text(encoding="utf-8")
    for suffix in (".mcap", ".db3"):
        written = bag / f"{bag.name}{suffix}"
        if written.exists():
            renamed = f"{bag.name}_0{suffix}"
            written.rename(bag / renamed)
            text = text.replace(f" {written.name}\n", f" {renamed}\n")
    metadata.write_text(text, encoding="utf-8")


class BagWriter:
    """A rosbag2 writer for stage topics, with typed helpers and translated errors."""

    def __init__(self, path: Path, storage: str = "mcap") -> None:
        from rosbags.rosbag2 import Writer, WriterError

        self._writer_error = WriterError
        self.typestore = jazzy_typestore()
        self.types = message_types(self.typestore)
        try:
            self._writer = Writer(path, version=9, storage_plugin=storage_plugin(storage))
            self._writer.open()
        except WriterError as err:
            raise BagError(f"cannot create bag {path}: {err}") from err
        self._connections: dict[str, Any] = {}

    def add_topic(self, topic: str, msgtype: str, *, typestore: Any = None, qos: Any = ()) -> None:
        """Add a connection for ``topic`` of type ``msgtype`` (offering the QoS ``qos``).

        The type's definition comes from ``typestore``, else the Jazzy typestore.
        """
        try:
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=typestore or self.typestore, offered_qos_profiles=qos
            )
        except self._writer_error as err:
            raise BagError(f"cannot add topic {topic}: {err}") from err

    def has_topic(self, topic: str) -> bool:
        """Whether a connection for ``topic`` was added."""
        return topic in self._connections

    def write(self, topic: str, timestamp_ns: int, msg: Any) -> None:
        """Serialize ``msg`` to CDR and write it on ``topic`` at ``timestamp_ns``."""
        msgtype = self._connections[topic].msgtype
        self._writer.write(
            self._connections[topic], timestamp_ns, self.typestore.serialize_cdr(msg, msgtype)
        )

    def write_raw(self, topic: str, timestamp_ns: int, rawdata: bytes | memoryview) -> None:
        """Write an already serialized (CDR) message on ``topic`` at ``timestamp_ns``."""
        self._writer.write(self._connections[topic], timestamp_ns, rawdata)

    def close(self) -> None:
        """Close the bag (rosbags writes its metadata then)."""
        self._writer.close()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
