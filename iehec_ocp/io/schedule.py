"""Piecewise-constant input schedules and their CSV files.

A schedule file is a CSV with a column ``t`` [s] and one column per named
input of the model (SI units, see the README for the names).  Each row's
values hold from its ``t`` until the next row's ``t``; inputs without a
column keep the model's nominal value.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Mapping
from dataclasses import dataclass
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
    """

    times: np.ndarray
    values: Mapping[str, np.ndarray]

    def __post_init__(self):
        t = np.asarray(self.times, dtype=float).ravel()
        if t.size == 0:
            raise ScheduleError("a schedule needs at least one row")
        if np.any(np.diff(t) <= 0):
            k = int(np.argmax(np.diff(t) <= 0))
            raise ScheduleError(f"times must increase strictly: t[{k + 1}] = {t[k + 1]} "
                                f"follows t[{k}] = {t[k]}")
        vals = {}
        for name, v in self.values.items():
            arr = np.asarray(v, dtype=float).ravel()
            if arr.size == 1:
                arr = np.full(t.size, float(arr[0]))
            if arr.size != t.size:
                raise ScheduleError(f"input {name!r} has {arr.size} values for {t.size} times")
            if not np.all(np.isfinite(arr)):
                raise ScheduleError(f"input {name!r} has a non-finite value")
            vals[name] = arr
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "values", vals)

    # ------------------------------------------------------------------
    @classmethod
    def constant(cls, values: Mapping[str, float], t0: float = 0.0) -> Schedule:
        """A schedule holding ``values`` from ``t0`` on."""
        return cls(np.array([t0]), {k: np.array([v]) for k, v in values.items()})

    def at(self, t: float) -> dict[str, float]:
        """Input values in force at time ``t`` (the last row with ``times <= t``)."""
        k = max(int(np.searchsorted(self.times, t, side="right")) - 1, 0)
        return {n: float(v[k]) for n, v in self.values.items()}

    def merged(self, other: Schedule) -> Schedule:
        """Union of two schedules (disjoint inputs) on the union of their times."""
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
        """Rows of full input vectors (len(times) x n_inputs), nominal elsewhere."""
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
        """Write the schedule file (whole or not at all)."""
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
        """Read a schedule file; errors name the file, row and column."""
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as exc:
            raise ScheduleError(f"cannot read the file ({exc.strerror})", path=path) from None
        rows = [r for r in csv.reader(io.StringIO(text)) if r and not r[0].startswith("#")]
        if not rows:
            raise ScheduleError("empty schedule file", path=path)
        header = [h.strip() for h in rows[0]]
        if not header or header[0] != "t":
            raise ScheduleError(f"the first column must be 't' (time in s), got {header[:1]}", path=path)
        if len(set(header)) != len(header):
            raise ScheduleError(f"duplicate column names in {header}", path=path)
        data = []
        for i, r in enumerate(rows[1:], start=2):
            if len(r) != len(header):
                raise ScheduleError(f"{len(r)} values where the header has {len(header)}", path=path,
                                    key=f"row {i}")
            try:
                data.append([float(v) for v in r])
            except ValueError:
                bad = next(v for v in r if not _is_float(v))
                col = header[r.index(bad)]
                raise ScheduleError("not a number", path=path, key=f"row {i}, column {col!r}", value=bad) from None
        if not data:
            raise ScheduleError("no rows after the header", path=path)
        arr = np.array(data)
        try:
            return cls(arr[:, 0], {h: arr[:, j] for j, h in enumerate(header) if j})
        except ScheduleError as exc:
            raise exc.located(path) from None


def _is_float(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True
