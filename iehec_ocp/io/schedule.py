"""Piecewise-constant input schedules and their CSV files.

A schedule file is a CSV (UTF-8, a byte-order mark is ignored) with a column
``t`` [s] and one column per named input of the model (SI units, see the
README for the names).  Each row's values hold from its ``t`` until the next
row's ``t``; inputs without a column keep the model's nominal value.  Lines
starting with ``#`` and empty lines are skipped; errors name the file's line
as ``row N`` (the header is row 1).  What needs the model (known columns,
command ranges) is checked by :mod:`iehec_ocp.io.validation`.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from iehec_ocp.io.errors import InputFileError, did_you_mean
from iehec_ocp.io.files import write_atomic

__all__ = ["Schedule", "ScheduleError"]


class ScheduleError(InputFileError):
    """A schedule (or schedule file) that cannot be used."""


@dataclass(frozen=True)
class Schedule:
    """Inputs held constant between switching times.

    Parameters
    ----------
    times : array_like
        Increasing start times of the rows [s]; the first is the start.
    values : mapping
        Input name -> array of the same length as ``times`` (SI).
    lines : sequence of int, optional
        The file line of each row (set by :meth:`from_csv`, for messages).
    """

    times: np.ndarray
    values: Mapping[str, np.ndarray]
    lines: tuple[int, ...] | None = field(default=None, compare=False, repr=False)

    def __post_init__(self):
        t = np.asarray(self.times, dtype=float).ravel()
        if self.lines is not None and len(self.lines) != t.size:
            object.__setattr__(self, "lines", None)
        if t.size == 0:
            raise ScheduleError("a schedule needs at least one row")
        if not np.all(np.isfinite(t)):
            k = int(np.flatnonzero(~np.isfinite(t))[0])
            raise ScheduleError("not a finite time", key=f"{self.row_name(k)}, column 't'", value=float(t[k]),
                                allowed="finite times [s], strictly increasing")
        if np.any(np.diff(t) <= 0):
            k = int(np.argmax(np.diff(t) <= 0))
            raise ScheduleError(f"times must increase strictly: t = {t[k + 1]:g} follows t = {t[k]:g}",
                                key=f"{self.row_name(k + 1)}, column 't'", value=float(t[k + 1]),
                                allowed=f"a time > {t[k]:g} s")
        vals = {}
        for name, v in self.values.items():
            arr = np.asarray(v, dtype=float).ravel()
            if arr.size == 1:
                arr = np.full(t.size, float(arr[0]))
            if arr.size != t.size:
                raise ScheduleError(f"input {name!r} has {arr.size} values for {t.size} times")
            if not np.all(np.isfinite(arr)):
                k = int(np.flatnonzero(~np.isfinite(arr))[0])
                raise ScheduleError("not a finite number", key=f"{self.row_name(k)}, column {name!r}",
                                    value=float(arr[k]), allowed="a finite number (SI units)")
            vals[name] = arr
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "values", vals)

    def row_name(self, k: int) -> str:
        """How messages name row ``k`` (0-based): ``"row 5"`` (the file line) or ``"row #1"`` (built in code).

        Parameters
        ----------
        k : int
            Row index, 0-based.

        Returns
        -------
        str
            ``"row <file line>"`` for a schedule read from a file, else ``"row #<k + 1>"``.
        """
        return f"row {self.lines[k]}" if self.lines is not None else f"row #{k + 1}"

    # ------------------------------------------------------------------
    @classmethod
    def constant(cls, values: Mapping[str, float], t0: float = 0.0) -> Schedule:
        """A schedule holding ``values`` from ``t0`` on.

        Parameters
        ----------
        values : mapping
            Input name -> value held (SI).
        t0 : float, optional
            Time [s] of the single row.
        """
        return cls(np.array([t0]), {k: np.array([v]) for k, v in values.items()})

    def at(self, t: float) -> dict[str, float]:
        """Input values in force at time ``t`` (the last row with ``times <= t``).

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        dict
            Input name -> value (SI) in force at ``t``.
        """
        k = max(int(np.searchsorted(self.times, t, side="right")) - 1, 0)
        return {n: float(v[k]) for n, v in self.values.items()}

    def merged(self, other: Schedule) -> Schedule:
        """Union of two schedules (disjoint inputs) on the union of their times.

        Parameters
        ----------
        other : Schedule
            A schedule of other inputs.

        Returns
        -------
        Schedule
            The union, each input held between its own rows.
        """
        clash = set(self.values) & set(other.values)
        if clash:
            raise ScheduleError(f"both schedules set {sorted(clash)}")
        t = np.union1d(self.times, other.times)
        vals = {}
        for sch in (self, other):
            idx = np.clip(np.searchsorted(sch.times, t, side="right") - 1, 0, None)
            vals.update({n: v[idx] for n, v in sch.values.items()})
        return Schedule(t, vals)

    def input_matrix(self, input_names, nominal: np.ndarray) -> np.ndarray:
        """Rows of full input vectors (len(times) x n_inputs), nominal elsewhere.

        Parameters
        ----------
        input_names : sequence of str
            Names of the model's inputs, in the order of ``u``.
        nominal : numpy.ndarray
            Nominal input vector (SI), used for inputs the schedule does not set.

        Returns
        -------
        numpy.ndarray
            Array of shape ``(len(times), len(input_names))``, one input vector per row.
        """
        names = list(input_names)
        unknown = [n for n in self.values if n not in names]
        if unknown:
            msg = ", ".join(f"{n!r}{did_you_mean(n, names)}" for n in unknown)
            raise ScheduleError(f"unknown input(s) {msg}; inputs are {names}")
        out = np.tile(np.asarray(nominal, float), (self.times.size, 1))
        for n, v in self.values.items():
            out[:, names.index(n)] = v
        return out

    # ------------------------------------------------------------------
    def to_csv(self, path: str | os.PathLike) -> Path:
        """Write the schedule file (whole or not at all).

        Parameters
        ----------
        path : str or path-like
            Destination ``.csv`` file.

        Returns
        -------
        Path
            ``path`` as a :class:`pathlib.Path`.
        """
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        names = list(self.values)
        w.writerow(["t", *names])
        for k, t in enumerate(self.times):
            w.writerow([repr(float(t))] + [repr(float(self.values[n][k])) for n in names])
        write_atomic(Path(path), buf.getvalue())
        return Path(path)

    @classmethod
    def from_csv(cls, path: str | os.PathLike) -> Schedule:
        """Read a schedule file; errors name the file, row and column.

        Parameters
        ----------
        path : str or path-like
            Schedule ``.csv`` file: a ``t`` column [s] and one column per input.
        """
        path = Path(path)
        rows, lines = _read_rows(path)
        if not rows:
            raise ScheduleError("empty schedule file", path=path, allowed="a header t,<input>,... and rows")
        header = [h.strip() for h in rows[0]]
        if not header or header[0] != "t":
            raise ScheduleError("the first column must be 't' (time in s)", path=path, key="row 1, column 1",
                                value=header[0] if header else "", allowed="'t'")
        empty = [j + 1 for j, h in enumerate(header) if not h]
        if empty:
            raise ScheduleError("a column without a name", path=path, key=f"row 1, column {empty[0]}",
                                allowed="an input name")
        dup = sorted({h for h in header if header.count(h) > 1})
        if dup:
            raise ScheduleError("duplicate column name", path=path, key=f"row 1, column {dup[0]!r}",
                                allowed="each column once")
        data = []
        for line, r in zip(lines[1:], rows[1:], strict=True):
            if len(r) != len(header):
                raise ScheduleError(f"{len(r)} values where the header has {len(header)}", path=path,
                                    key=f"row {line}", allowed=f"{len(header)} comma-separated numbers")
            try:
                data.append([float(v) for v in r])
            except ValueError:
                j = next(j for j, v in enumerate(r) if not _is_float(v))
                raise ScheduleError("not a number", path=path, key=f"row {line}, column {header[j]!r}",
                                    value=r[j], allowed="a number (SI units)") from None
        if not data:
            raise ScheduleError("no rows after the header", path=path, allowed="at least one row of numbers")
        arr = np.array(data)
        try:
            return cls(arr[:, 0], {h: arr[:, j] for j, h in enumerate(header) if j}, lines=tuple(lines[1:]))
        except ScheduleError as exc:
            raise exc.located(path) from None


def _read_rows(path: Path) -> tuple[list[list[str]], list[int]]:
    """The non-comment, non-empty rows of a CSV file and the line number of each."""
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise ScheduleError(f"cannot read the file ({exc.strerror})", path=path) from None
    except UnicodeDecodeError as exc:
        raise ScheduleError(f"not a text file (byte {exc.start} is not UTF-8)", path=path,
                            allowed="a CSV text file (UTF-8)") from None
    if "\0" in text:
        raise ScheduleError("not a text file (it contains NUL bytes)", path=path, allowed="a CSV text file (UTF-8)")
    reader = csv.reader(io.StringIO(text))
    rows, lines = [], []
    for r in reader:
        if r and any(v.strip() for v in r) and not r[0].lstrip().startswith("#"):
            rows.append(r)
            lines.append(reader.line_num)
    return rows, lines


def _is_float(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True
