"""Taring an external-force estimate: average it over a window at rest.

A tare removes the small bias of an unloaded stage (a few newtons of
friction or model error).  A large bias is more likely a load: someone
leaning on the stage, a fixture left on it.  Tared away, that load would
shift every later estimate and every force limit that reads it, so
:meth:`TareWindow.tare` refuses a bias beyond a limit
(:class:`TareRefused`) unless forced.
"""

from __future__ import annotations

import math
from collections import deque

from .errors import RfseaError
from .validation import positive_integer, positive_number

#: The largest tare bias accepted without forcing it, N.
DEFAULT_MAX_BIAS_N = 5.0


class TareRefused(RfseaError):
    """The tare bias would exceed its limit: likely a load on the stage (forcing tares anyway).

    ``bias_n`` is the bias the tare would have set, ``limit_n`` the limit, N.
    """

    def __init__(self, bias_n: float, limit_n: float) -> None:
        super().__init__(
            f"the bias would be {bias_n:+.3f} N, beyond the limit of {limit_n:g} N: "
            "is something pushing on the load?"
        )
        self.bias_n = bias_n
        self.limit_n = limit_n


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

    def tare(
        self, max_bias_n: float, *, previous_bias_n: float = 0.0, force: bool = False
    ) -> float:
        """The new tare bias, N: ``previous_bias_n`` plus the window's mean (:meth:`bias`).

        ``previous_bias_n`` is the bias already subtracted from the estimates
        the window holds (0 for raw estimates).  A new bias beyond
        ``max_bias_n`` in magnitude raises :class:`TareRefused`, unless
        ``force``; a window not full or not at rest is refused either way
        (its mean is no bias).
        """
        limit = positive_number(max_bias_n, "tare_max_bias_n")
        new_bias = previous_bias_n + self.bias()
        if abs(new_bias) > limit and not force:
            raise TareRefused(new_bias, limit)
        return new_bias
