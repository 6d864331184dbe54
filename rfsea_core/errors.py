"""The one exception hierarchy of rfsea_core.

Every error a user can cause (a bad parameter, bad signals, a sample that
cannot be used) is an :class:`RfseaError`, so that command-line tools and nodes
can catch it at their edge and print a one-line reason instead of a traceback.
(The bag tools add theirs, :class:`rfsea_ros.bag.errors.BagError`.)
"""

from __future__ import annotations


class RfseaError(Exception):
    """Base class of all errors raised by rfsea_core on bad input."""


class ParameterError(RfseaError, ValueError):
    """A parameter is missing, of the wrong type or outside its valid range.

    The message always names the parameter.
    """


class InputError(RfseaError, ValueError):
    """Signals given to a model, observer or simulator have the wrong shape or content."""


class SampleRejected(RfseaError):
    """A single streamed sample was not used (NaN, duplicate or out-of-order stamp).

    The observer's state is left untouched; the caller decides whether to count,
    log or re-raise it. ``reason`` is a short machine-friendly tag.
    """

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason
