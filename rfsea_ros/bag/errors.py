"""The bag tools' error: a bag that cannot be read or written, said in one line."""

from __future__ import annotations

from rfsea_core.errors import RfseaError


class BagError(RfseaError):
    """A bag cannot be read or written (missing, wrong topics, an output that must not be touched...)."""
