"""File helpers: output files written whole or not at all, and TOML input files read with clear errors.

Every output file of the package goes through :func:`atomic_path` (or :func:`write_atomic`, built on
it): the content is written to a temporary file beside the destination, flushed to disk, then moved
over the destination with :func:`os.replace`.  Readers see either the old file or the whole new one,
and a failure leaves neither a partial file nor the temporary file.
"""

from __future__ import annotations

import contextlib
import os
import re
import tomllib
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

__all__ = ["atomic_path", "write_atomic", "read_toml"]


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary sibling of ``path`` to write; on success it replaces ``path``.

    For writers that need a file name (``np.savez``, ``fig.savefig``, ``pq.write_table``).
    The temporary file exists (empty, with the ordinary permissions of a new file, unlike
    :func:`tempfile.mkstemp`'s 0o600) and ends with the destination's suffix, so that writers
    which append a suffix (``np.savez``) keep its name.

    Parameters
    ----------
    path : path-like
        Destination (its folder is created).

    Yields
    ------
    pathlib.Path
        The temporary file to write.  When the ``with`` block raises, it is removed and
        ``path`` is left as it was.

    Examples
    --------
    >>> with atomic_path(tmp_path / "result.npz") as tmp:  # doctest: +SKIP
    ...     np.savez(tmp, t=t)
    """
    path = Path(path)
    directory = path.parent
    directory.mkdir(parents=True, exist_ok=True)
    tmp = directory / f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp{path.suffix}"
    os.close(os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    if hasattr(os, "O_DIRECTORY"):  # persist the rename itself (POSIX), best effort
        with contextlib.suppress(OSError):
            fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)


def write_atomic(path: str | os.PathLike, data: str | bytes) -> Path:
    """Write a file whole or not at all (see :func:`atomic_path`).

    Parameters
    ----------
    path : path-like
        Destination (its folder is created).
    data : str or bytes
        Content: text (written as UTF-8) or bytes.

    Returns
    -------
    pathlib.Path
        The destination.
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        if isinstance(data, bytes):
            tmp.write_bytes(data)
        else:
            with open(tmp, "w", encoding="utf-8") as fh:
                fh.write(data)
    return path


def read_toml(path: str | os.PathLike, error: Callable[[str], Exception]) -> dict:
    """Read a TOML file; an unreadable file or bad syntax raises ``error(message)`` without a traceback.

    Parameters
    ----------
    path : path-like
        The file.
    error : callable
        Builds the exception from a message (``"cannot read the file (...)"``, ``"not a text
        file: ..."`` or ``"not valid TOML: ..."``); the caller adds the file name in its own
        error format.

    Returns
    -------
    dict
        The parsed document.
    """
    try:
        text = Path(path).read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise error(f"cannot read the file ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise error(f"not a text file: byte {exc.start} is not UTF-8 (a TOML file is UTF-8 text)") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"not valid TOML: {exc}{_quote_line(text, str(exc))}") from None


def _quote_line(text: str, message: str) -> str:
    """``": line 18 reads 'rho = 880.0'"`` for a TOML error message naming a line, else ``""``."""
    m = re.search(r"at line (\d+)", message)
    lines = text.splitlines()
    if m is None or not 1 <= int(m.group(1)) <= len(lines):
        return ""
    line = lines[int(m.group(1)) - 1].strip()
    return f"; the line reads {line[:80]!r}" if line else ""
