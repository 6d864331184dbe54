"""Taring an external-force estimate: average it over a window at rest."""

from __future__ import annotations

import math
from collections import deque

from .errors import RfseaError
from .validation import positive_integer, positive_number


class TareWindow:
    """The most recent estimates of one axis, to tare against.

    Parameters
    ----------
    samples : int
        Window length, samples.
    max_std : float
        Largest standard deviation of the estimate over the window for the
        stage to count as at rest, N.
    """

    def __init__(self, samples: int, max_std: float) -> None:
        positive_integer(samples, "tare_window", minimum=2)
        self.max_std = positive_number(max_std, "tare_max_std")
        self.samples = samples
        self._values: deque[float] = deque(maxlen=samples)

    def add(self, estimate: float) -> None:
        """Keep one estimate, N (the oldest goes when the window is full)."""
        self._values.append(estimate)

    def clear(self) -> None:
        """Forget every estimate kept."""
        self._values.clear()

    def bias(self) -> float:
        """Mean of the window, N; raises RfseaError when it is not full or not at rest."""
        n = len(self._values)
        if n < self.samples:
            raise RfseaError(f"only {n} of {self.samples} samples in the tare window yet")
        mean = math.fsum(self._values) / n
        std = math.sqrt(math.fsum((v - mean) ** 2 for v in self._values) / (n - 1))
        if std > self.max_std:
            raise RfseaError(
                f"not at rest: the estimate varied by {std:.3f} N (std) over the window, "
                f"more than {self.max_std:g} N"
            )
        return mean
