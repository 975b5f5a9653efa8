"""File helpers: output files written whole or not at all, and TOML input files read with clear errors."""

from __future__ import annotations

import os
import tempfile
import tomllib
from collections.abc import Callable
from pathlib import Path

__all__ = ["write_atomic", "read_toml"]


def write_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write a text file atomically: a temporary file in the same folder, then a rename.

    Parameters
    ----------
    path : path-like
        Destination (its folder is created).
    text : str
        Content.

    Returns
    -------
    pathlib.Path
        The destination.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def read_toml(path: str | os.PathLike, error: Callable[[str], Exception]) -> dict:
    """Read a TOML file; an unreadable file or bad syntax raises ``error(message)`` without a traceback.

    Parameters
    ----------
    path : path-like
        The file.
    error : callable
        Builds the exception from a message (``"cannot read the file (...)"`` or
        ``"not valid TOML: ..."``); the caller adds the file name in its own error format.

    Returns
    -------
    dict
        The parsed document.
    """
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise error(f"cannot read the file ({exc.strerror})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"not valid TOML: {exc}") from None
