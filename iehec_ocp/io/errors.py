"""The one error type of a wrong input file, and the "did you mean" of its messages.

Every reader of an input file (model files, problem files, tuning specs, gains
files, sweep specs, schedule files) raises a subclass of :class:`InputFileError`,
so that a command-line tool can catch one type and print one line.  The message
names the file, the key, the value, what is wrong and what is allowed::

    design/ocp_tiny.toml: [[targets]] #2 tolerance_mm = -1.0: out of range; allowed: > 0
"""

from __future__ import annotations

import difflib
import os
import reprlib
from collections.abc import Iterable
from typing import Any

__all__ = ["InputFileError", "NO_VALUE", "did_you_mean"]


class _NoValue:
    """Marker of an error without a value (a missing key, an unreadable file)."""

    def __repr__(self) -> str:
        return "NO_VALUE"

    def __reduce__(self) -> str:  # unpickles as the one NO_VALUE
        return "NO_VALUE"


#: ``value`` of an :class:`InputFileError` that has no value to show.
NO_VALUE: Any = _NoValue()

_REPR = reprlib.Repr()
_REPR.maxstring = 80
_REPR.maxother = 80
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = 8


class InputFileError(ValueError):
    """An input file (or an object built in code) that cannot be used.

    The message reads ``"{path}: {key} = {value!r}: {reason}; allowed: {allowed}"``;
    the parts that are not known are left out (no ``path`` for an object built
    in code, no ``= value`` for a missing key, no ``allowed`` when the reason
    says it all).

    Parameters
    ----------
    reason : str
        What is wrong, e.g. ``"unknown key (did you mean 'hessian'?)"``.
    path : str or path-like, optional
        The file (or a label such as ``"<SweepSpec>"``).
    key : str, optional
        Where in the file: the table and key path, e.g. ``"[[targets]] #2 tolerance_mm"``.
    value : Any, optional
        The offending value (:data:`NO_VALUE` when there is none).
    allowed : str, optional
        What would have been accepted.

    Attributes
    ----------
    path, key, value, reason, allowed
        The parts of the message.
    """

    def __init__(self, reason: str, *, path: str | os.PathLike | None = None, key: str = "",
                 value: Any = NO_VALUE, allowed: str = "") -> None:
        self.reason = str(reason)
        self.path = None if path is None else os.fspath(path)
        self.key = key
        self.value = value
        self.allowed = allowed
        super().__init__(self._message())

    def _message(self) -> str:
        parts = [self.path] if self.path else []
        if self.key:
            parts.append(self.key if self.value is NO_VALUE else f"{self.key} = {_REPR.repr(self.value)}")
        parts.append(self.reason)
        text = ": ".join(p for p in parts if p)
        return f"{text}; allowed: {self.allowed}" if self.allowed else text

    def located(self, path: str | os.PathLike) -> InputFileError:
        """The same error (same class) with ``path`` as its file, e.g. when re-raised by a file reader.

        Parameters
        ----------
        path : str or path-like
            The file the error is about.

        Returns
        -------
        InputFileError
            A new error of the same class, message and key, naming ``path``.
        """
        out = type(self).__new__(type(self))
        InputFileError.__init__(out, self.reason, path=path, key=self.key, value=self.value, allowed=self.allowed)
        return out

    def __reduce__(self):  # pickles (e.g. from a worker process) despite the keyword-only arguments
        return _rebuild, (type(self), self.reason, self.path, self.key, self.value, self.allowed)


def _rebuild(cls: type[InputFileError], reason: str, path, key: str, value: Any, allowed: str) -> InputFileError:
    out = cls.__new__(cls)
    InputFileError.__init__(out, reason, path=path, key=key, value=value, allowed=allowed)
    return out


def did_you_mean(word: Any, choices: Iterable[Any], n: int = 1) -> str:
    """A ``" (did you mean 'x'?)"`` hint for a misspelt name, or ``""`` when nothing is close.

    Parameters
    ----------
    word : Any
        The unknown name (converted with ``str``).
    choices : iterable
        The known names.
    n : int, optional
        At most this many suggestions (joined with "or").

    Returns
    -------
    str
        With a leading space, to append to a message.

    Examples
    --------
    >>> did_you_mean("hesian", ["hessian", "degree"])
    " (did you mean 'hessian'?)"
    """
    close = difflib.get_close_matches(str(word), [str(c) for c in choices], n=n, cutoff=0.6)
    return f" (did you mean {' or '.join(repr(c) for c in close)}?)" if close else ""
