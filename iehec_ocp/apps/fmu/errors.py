"""The one error type of the FMU exporter."""

from __future__ import annotations

__all__ = ["FmuExportError"]


class FmuExportError(ValueError):
    """A model or an environment the FMU exporter cannot handle; the message says what and why.

    A ``ValueError``, so the command line prints it as one line with exit status 2.
    """
