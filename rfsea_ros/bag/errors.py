"""The bag tools' error: a bag that cannot be read or written, said in one line."""

from __future__ import annotations

from rfsea_core.errors import RfseaError


class BagError(RfseaError):
    """A bag cannot be read or written.

    The bag is missing, has the wrong topics, is an output that must not be touched...
    """
