"""Fast writers of numeric tables: CSV (vectorised), NumPy ``.npz`` and Parquet, each written whole.

Every writer goes through :func:`iehec_ocp.io.files.atomic_path` / :func:`~iehec_ocp.io.files.write_atomic`:
readers see the old file or the whole new one.

The CSV text is formatted by one ``%`` operation over the whole table (a row template repeated
``n`` times), not row by row as :func:`numpy.savetxt` does: about 0.1 microsecond per value.
"""

from __future__ import annotations

import importlib.util
import os
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from iehec_ocp.io.files import atomic_path, write_atomic

__all__ = ["FORMATS", "csv_text", "write_csv", "write_npz", "write_parquet", "parquet_available",
           "available_formats"]

#: Table file formats, in the order they are offered.
FORMATS = ("csv", "npz", "parquet")

#: Format of one CSV value: ten significant digits.
_FMT = "%.10g"


def parquet_available() -> bool:
    """Whether pyarrow (needed for Parquet files) is installed, without importing it.

    Returns
    -------
    bool
        True when ``pyarrow`` can be imported.
    """
    return importlib.util.find_spec("pyarrow") is not None


def available_formats() -> tuple[str, ...]:
    """The formats this installation can write (Parquet only with pyarrow).

    Returns
    -------
    tuple of str
        The format names, e.g. ``("csv", "npz")``.
    """
    return tuple(f for f in FORMATS if f != "parquet" or parquet_available())


def csv_text(names: Sequence[str], table: np.ndarray, fmt: str = _FMT) -> str:
    """A CSV document: the header line and one line per row of ``table``.

    Parameters
    ----------
    names : sequence of str
        Column names (no commas or quotes in them).
    table : ndarray (n, len(names))
        The values.
    fmt : str
        ``%``-format of one value (default ``%.10g``: ten significant digits).

    Returns
    -------
    str
        The text, with ``\\n`` line ends.
    """
    table = np.asarray(table, dtype=float)
    if table.ndim != 2 or table.shape[1] != len(names):
        raise ValueError(f"table of shape {table.shape} for {len(names)} column names")
    bad = [n for n in names if "," in n or '"' in n or "\n" in n]
    if bad:
        raise ValueError(f"column names with a comma, quote or line break: {bad}")
    header = ",".join(names) + "\n"
    if table.shape[0] == 0:
        return header
    row = ",".join([fmt] * table.shape[1]) + "\n"
    return header + (row * table.shape[0]) % tuple(table.ravel().tolist())


def write_csv(path: str | os.PathLike, names: Sequence[str], table: np.ndarray, fmt: str = _FMT) -> Path:
    """Write a table as CSV (see :func:`csv_text`), whole or not at all.

    Parameters
    ----------
    path : str or path-like
        Destination file.
    names : sequence of str
        Column names.
    table : numpy.ndarray
        Array of shape ``(rows, len(names))``.
    fmt : str, optional
        ``printf``-style format of each number.

    Returns
    -------
    Path
        ``path`` as a :class:`pathlib.Path`.
    """
    return write_atomic(Path(path), csv_text(names, table, fmt))


def write_npz(path: str | os.PathLike, arrays: Mapping[str, np.ndarray], *, compress: bool = False) -> Path:
    """Write arrays as a NumPy ``.npz`` archive, whole or not at all.

    Parameters
    ----------
    path : path-like
        Destination (the name is kept as given; no ``.npz`` is appended).
    arrays : mapping
        Archive member name -> array.
    compress : bool
        Deflate the members (``numpy.savez_compressed``): about half the size for simulation
        results, but about 30x slower to write than the default stored archive.

    Returns
    -------
    Path
        ``path`` as a :class:`pathlib.Path`.
    """
    path = Path(path)
    save = np.savez_compressed if compress else np.savez
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:  # a file object: savez adds no ".npz" to the name
            save(fh, **{k: np.asarray(v) for k, v in arrays.items()})
        with zipfile.ZipFile(tmp):  # a readable archive, or the destination is left alone
            pass
    return path


def write_parquet(path: str | os.PathLike, names: Sequence[str], table: np.ndarray,
                  metadata: Mapping[str, str] | None = None) -> Path:
    """Write a table as a Parquet file (one float64 column per name), whole or not at all.

    Parameters
    ----------
    path : str or path-like
        Destination file.
    names : sequence of str
        Column names.
    table : numpy.ndarray
        Array of shape ``(rows, len(names))``.
    metadata : mapping, optional
        Key-value pairs stored in the file's schema metadata.

    Returns
    -------
    Path
        ``path`` as a :class:`pathlib.Path`.

    Raises
    ------
    ImportError
        If pyarrow is not installed (the message says how to install it).
    """
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ImportError("Parquet output needs pyarrow: pip install pyarrow (or choose --format csv or npz)") \
            from None
    table = np.asarray(table, dtype=float)
    cols = {n: pa.array(np.ascontiguousarray(table[:, j])) for j, n in enumerate(names)}
    tab = pa.table(cols)
    if metadata:
        tab = tab.replace_schema_metadata({str(k): str(v) for k, v in metadata.items()})
    path = Path(path)
    with atomic_path(path) as tmp:
        pq.write_table(tab, tmp)
    return path
