"""Findings on a run's inputs and how they are reported: warnings and the first error.

The checks of :mod:`iehec_ocp.io.validation` and the cylinder limits of
:mod:`iehec_ocp.io.cylinder_limits` return :class:`Finding` records; :func:`raise_findings`
turns the first error into an :class:`~iehec_ocp.io.errors.InputFileError` (the message names
the file, the key or the row and column, the value and what is allowed) and the warnings into
:class:`RangeWarning`.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from iehec_ocp.io.errors import InputFileError

__all__ = ["RangeWarning", "Finding", "raise_findings"]


class RangeWarning(UserWarning):
    """An input inside the model's valid range but beyond what the circuit can do.

    The message says what will happen (e.g. the relief opens and the load sinks onto its end stop).
    """


@dataclass(frozen=True)
class Finding:
    """One problem of a run's inputs.

    Attributes
    ----------
    severity : str
        ``"error"`` (the run must not start) or ``"warning"`` (it may, the message says what to expect).
    key : str
        Where: a parameter name (``"load.lift.mass"``), ``"column 'x'"``, ``"row 3, column 'x'"``,
        a state name.
    value : Any
        The offending value (SI), or :data:`~iehec_ocp.io.errors.NO_VALUE`.
    reason, allowed : str
        What is wrong and what would be accepted.
    """

    severity: str
    key: str
    value: Any
    reason: str
    allowed: str = ""

    def error(self, path: str | os.PathLike | None = None,
              cls: type[InputFileError] = InputFileError) -> InputFileError:
        """This finding as an exception of type ``cls`` (naming ``path``).

        Parameters
        ----------
        path : str or path-like, optional
            The file named in the message.
        cls : type of InputFileError, optional
            Exception class (a subclass of :class:`InputFileError`).

        Returns
        -------
        InputFileError
            The exception, not raised.
        """
        return cls(self.reason, path=path, key=self.key, value=self.value, allowed=self.allowed)

    def message(self, path: str | os.PathLike | None = None) -> str:
        """The one-line message (the same as the exception's).

        Parameters
        ----------
        path : str or path-like, optional
            The file named in the message.

        Returns
        -------
        str
            The message.
        """
        return str(self.error(path))


def raise_findings(findings: Iterable[Finding], path: str | os.PathLike | None = None,
                   cls: type[InputFileError] = InputFileError, *, stacklevel: int = 3) -> None:
    """Warn the warnings (:class:`RangeWarning`) and raise the first error as ``cls``.

    Parameters
    ----------
    findings : iterable of Finding
        Findings from the ``check_*`` functions.
    path : str or path-like, optional
        The file named in the messages.
    cls : type of InputFileError, optional
        Exception class for the first error.
    stacklevel : int, optional
        Stack level of the warnings (as for :func:`warnings.warn`).
    """
    findings = list(findings)
    for f in findings:
        if f.severity == "warning":
            warnings.warn(f.message(path), RangeWarning, stacklevel=stacklevel)
    for f in findings:
        if f.severity == "error":
            raise f.error(path, cls)
