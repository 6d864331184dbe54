"""Columns of a long replay kept on disk, read back in chunks: memory bounded by the chunk.

A replay needs each axis's samples more than once (the median interval before
the first estimate, the estimates, the combined topic, the output), and the
smoother needs its forward pass again, backwards.  :class:`RecordFile` keeps
fixed-size numpy records in a file (appended through a small buffer) and reads
them back a chunk at a time, forwards or backwards, with plain reads rather than
a memory map, so that no more than a chunk is ever resident.  :class:`StepStore`
is the smoother's :class:`rfsea_core.kalman.StepRecorder` on disk.

The files live in the output's temporary directory (:class:`~.writer.BagOutput`),
which goes on success and on failure alike.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterator

import numpy as np
from numpy.typing import NDArray

from rfsea_core.kalman import Step

#: Records per chunk read or written at once (read when a chunk is made: tests set it small).
CHUNK = 8192


class RecordFile:
    """Records of one numpy ``dtype`` in a file: appended, then read in chunks.

    ``append`` buffers rows (tuples in the dtype's field order) and writes them
    ``CHUNK`` at a time; ``chunks`` and ``chunks_backward`` flush and read.
    """

    def __init__(self, path: Path, dtype: np.dtype[Any]) -> None:
        self.path = path
        self.dtype = dtype
        self._file = open(path, "w+b")  # noqa: SIM115 - closed by close(), the spool's owner
        self._rows: list[tuple[Any, ...]] = []
        self._count = 0

    def __len__(self) -> int:
        return self._count + len(self._rows)

    def append(self, row: tuple[Any, ...]) -> None:
        """Keep one record."""
        self._rows.append(row)
        if len(self._rows) >= CHUNK:
            self.flush()

    def extend(self, records: NDArray[Any]) -> None:
        """Keep an array of records (in this file's dtype)."""
        self.flush()
        self._file.seek(self._count * self.dtype.itemsize)
        self._file.write(np.ascontiguousarray(records, dtype=self.dtype).tobytes())
        self._count += int(records.shape[0])

    def flush(self) -> None:
        """Write the buffered records."""
        if self._rows:
            rows, self._rows = self._rows, []
            self.extend(np.array(rows, dtype=self.dtype))

    def read(self, start: int, stop: int) -> NDArray[Any]:
        """Records ``start`` to ``stop`` (exclusive)."""
        self.flush()
        stop = min(stop, self._count)
        if stop <= start:
            return np.zeros(0, dtype=self.dtype)
        self._file.seek(start * self.dtype.itemsize)
        data = self._file.read((stop - start) * self.dtype.itemsize)
        return np.frombuffer(data, dtype=self.dtype)

    def write_at(self, start: int, records: NDArray[Any]) -> None:
        """Overwrite (or extend) the file from record ``start`` on."""
        self.flush()
        self._file.seek(start * self.dtype.itemsize)
        self._file.write(np.ascontiguousarray(records, dtype=self.dtype).tobytes())
        self._count = max(self._count, start + int(records.shape[0]))

    def chunks(self, size: int | None = None) -> Iterator[NDArray[Any]]:
        """Every record, first to last, ``size`` (default :data:`CHUNK`) at a time."""
        self.flush()
        size = size or CHUNK
        for start in range(0, self._count, size):
            yield self.read(start, start + size)

    def chunks_backward(self, size: int | None = None) -> Iterator[tuple[int, NDArray[Any]]]:
        """(start, records) of every chunk, last chunk first (records in file order)."""
        self.flush()
        size = size or CHUNK
        stop = self._count
        while stop > 0:
            start = max(0, stop - size)
            yield start, self.read(start, stop)
            stop = start

    def close(self) -> None:
        """Close the file (it goes with the temporary directory)."""
        self._file.close()


class StepStore:
    """The smoother's forward pass on disk: a :class:`~rfsea_core.kalman.StepRecorder`.

    One record per step (interval, predicted and posterior states, the index of
    each covariance that is not the steady one); the covariances in a file of
    their own, since settled steps (most) have none.
    """

    def __init__(self, directory: Path, name: str, n_states: int) -> None:
        n = n_states
        self.n_states = n
        self.steps = RecordFile(
            directory / f"{name}.steps",
            np.dtype(
                [
                    ("interval_ns", "<i8"),
                    ("predicted", "<f8", (n,)),
                    ("posterior_x", "<f8", (n,)),
                    ("prior", "<i8"),
                    ("posterior", "<i8"),
                ]
            ),
        )
        self.covariances = RecordFile(
            directory / f"{name}.covariances", np.dtype([("matrix", "<f8", (n, n))])
        )
        self._nan = [float("nan")] * n

    def __len__(self) -> int:
        return len(self.steps)

    def _keep(self, matrix: NDArray[np.float64] | None) -> int:
        if matrix is None:
            return -1
        index = len(self.covariances)
        self.covariances.append((matrix,))
        return index

    def append(self, step: Step, /) -> None:
        """Keep one step of the forward pass."""
        interval_ns, predicted, prior, posterior_x, posterior = step
        self.steps.append(
            (
                -1 if interval_ns is None else interval_ns,
                self._nan if predicted is None else predicted,
                posterior_x,
                self._keep(prior),
                self._keep(posterior),
            )
        )

    def backward(self, size: int | None = None) -> Iterator[Step]:
        """Every step, last first, as the forward pass recorded it."""
        for _, chunk in self.steps.chunks_backward(size):
            indices = np.concatenate([chunk["prior"], chunk["posterior"]])
            kept = indices[indices >= 0]
            first = int(kept.min()) if kept.size else 0
            matrices = (
                self.covariances.read(first, int(kept.max()) + 1)["matrix"] if kept.size else None
            )
            for row in chunk[::-1]:
                interval = int(row["interval_ns"])
                prior, posterior = int(row["prior"]), int(row["posterior"])
                yield (
                    None if interval < 0 else interval,
                    None if interval < 0 else row["predicted"].tolist(),
                    None if prior < 0 or matrices is None else matrices[prior - first],
                    row["posterior_x"].tolist(),
                    None if posterior < 0 or matrices is None else matrices[posterior - first],
                )

    def close(self) -> None:
        """Close both files."""
        self.steps.close()
        self.covariances.close()
