"""Results of a parameter sweep: the rows in case order, as arrays, CSV or Parquet files.

Written by :func:`iehec_ocp.apps.sweep.engine.run_sweep`; every file is written whole or not at
all (:func:`iehec_ocp.io.files.atomic_path`).
"""

from __future__ import annotations

import csv
import numbers
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from iehec_ocp.io.files import atomic_path

__all__ = ["SweepResult"]


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


@dataclass
class SweepResult:
    """Rows of a finished sweep, in case order.

    Parameters
    ----------
    rows : list of dict
        One dict per case with every key of ``columns``: ``case_id`` (0-based position in
        :func:`expand_cases` order), the case parameters (``None`` where a case lacks one),
        the outputs (NaN for a failed case), ``status`` (``"ok"`` or ``"failed"``),
        ``error`` (``""`` or ``"ExceptionType: message"``) and ``wall_time_s`` (time spent
        in the case function, measured on the worker).
    columns : list of str
        Column order: ``case_id``, parameters, outputs, ``status``, ``error``,
        ``wall_time_s``.
    param_names : list of str, optional
        The parameter columns.
    output_names : list of str, optional
        The output columns (union over successful cases, in order of first appearance).
    name : str, optional
        Name of the sweep.
    """

    rows: list[dict[str, Any]]
    columns: list[str]
    param_names: list[str] = field(default_factory=list)
    output_names: list[str] = field(default_factory=list)
    name: str = "sweep"

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def failed(self) -> list[dict[str, Any]]:
        """The rows whose case failed (``status == "failed"``), in case order."""
        return [row for row in self.rows if row["status"] == "failed"]

    def as_arrays(self) -> dict[str, np.ndarray]:
        """Return the columns as numpy arrays.

        Returns
        -------
        dict of str to numpy.ndarray
            ``case_id`` as int, outputs and ``wall_time_s`` as float (NaN for failures),
            parameters as float where every value is a real number (else object arrays),
            ``status`` and ``error`` as str arrays.
        """
        arrays: dict[str, np.ndarray] = {}
        for col in self.columns:
            values = [row[col] for row in self.rows]
            if col == "case_id":
                arrays[col] = np.asarray(values, dtype=int)
            elif col in ("status", "error"):
                arrays[col] = np.asarray(values, dtype=str)
            elif col == "wall_time_s" or col in self.output_names:
                arrays[col] = np.asarray(values, dtype=float)
            elif values and all(_is_number(v) for v in values):
                arrays[col] = np.asarray(values, dtype=float)
            else:
                arr = np.empty(len(values), dtype=object)
                arr[:] = values
                arrays[col] = arr
        return arrays

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write the rows to a CSV file, atomically.

        The file is written to a temporary file in the same directory, flushed to disk, then
        moved over ``path`` with :func:`os.replace`: readers see either the old file or the
        whole new one, and a failure leaves no partial file (nor the temporary file).

        Parameters
        ----------
        path : str or os.PathLike
            Destination file.

        Returns
        -------
        pathlib.Path
            ``path``.

        Notes
        -----
        Floats are written with ``repr`` (exact round trip), NaN as ``nan``, a missing
        parameter (``None``) as an empty field.
        """

        path = Path(path)
        with atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow(self.columns)
            for row in self.rows:
                writer.writerow(["" if row[c] is None else row[c] for c in self.columns])
        return path

    def to_parquet(self, path: str | os.PathLike[str]) -> Path:
        """Write the rows to a Parquet file, atomically (see :meth:`to_csv`).

        Parameters
        ----------
        path : str or os.PathLike
            Destination file.

        Returns
        -------
        pathlib.Path
            ``path``.

        Raises
        ------
        ImportError
            If neither pyarrow nor pandas (with a Parquet engine) is installed.
        """
        path = Path(path)
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            pa = pq = None
        if pa is not None:
            table = pa.Table.from_pylist([{c: row[c] for c in self.columns} for row in self.rows])
            with atomic_path(path) as tmp:
                pq.write_table(table, tmp)
            return path
        try:
            import pandas as pd
        except ImportError:
            raise ImportError(
                "SweepResult.to_parquet needs pyarrow (or pandas with a Parquet engine): "
                "pip install pyarrow"
            ) from None
        frame = pd.DataFrame(self.rows, columns=self.columns)
        with atomic_path(path) as tmp:
            frame.to_parquet(tmp, index=False)
        return path
