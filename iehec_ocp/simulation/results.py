"""Simulation results: time histories with named access, outputs evaluated on demand, and their files.

A :class:`SimulationResult` holds the states, inputs and cumulative quadratures at the output
samples.  Outputs (flows, powers, forces ...) are not stored: an output is evaluated from the
states when it is first asked for, only that output (:meth:`SimulationResult.output`), or all of
them at once (:attr:`SimulationResult.y`).  Numeric evaluation goes through CasADi function
buffers over NumPy memory (no conversion to ``casadi.DM``, which costs more than the evaluation).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from iehec_ocp.io.tables import write_csv, write_npz, write_parquet
from iehec_ocp.model.system import SystemModel
from iehec_ocp.simulation.columns import select_columns

__all__ = ["SimulationResult", "evaluate_outputs", "evaluate_function"]

_CHUNK = 256  # columns of the mapped functions: building a map costs ~10 us per column, calling one ~30 us
#: Outputs evaluated one by one on a result before all are evaluated at once (measured: one output
#: costs about 1/16 of all of them on the default model).
_FEW_OUTPUTS = 8


def evaluate_function(fn: ca.Function, X: np.ndarray, U: np.ndarray, p: np.ndarray,
                      mapped: ca.Function | None = None) -> np.ndarray:
    """Evaluate ``fn(x, u, p) -> column`` at every row of ``X`` and ``U``.

    Parameters
    ----------
    fn : casadi.Function
        Three dense column inputs (x, u, p), one dense column output.
    X, U : ndarray (n, nx), (n, nu)
        States and inputs, one sample per row.
    p : ndarray (np,)
        Parameters (the same for every sample).
    mapped : casadi.Function, optional
        ``fn`` mapped over a block of columns with ``p`` shared (as
        :meth:`~iehec_ocp.model.system.SystemModel.output_function` builds it); built here when not
        given.

    Returns
    -------
    numpy.ndarray
        Shape ``(n, n_out)``: the function's output at each sample.
    """
    n = X.shape[0]
    out = np.empty((n, fn.size1_out(0)))
    if n == 0 or out.shape[1] == 0:
        return out
    fmap = mapped if mapped is not None else fn.map(f"{fn.name()}_map", "serial", _CHUNK, [2], [])
    m = fmap.size2_in(0)
    buf, run = fmap.buffer()
    pc = np.ascontiguousarray(p, float)
    if pc.size:
        buf.set_arg(2, memoryview(pc))
    for a in range(0, n, m):
        b = min(a + m, n)
        args = [np.ascontiguousarray(X[a:b], float), np.ascontiguousarray(U[a:b], float)]
        res = out[a:b]  # a row block of a C-ordered array: column-major (n_out x m) to CasADi
        if b - a < m:  # the last block: padded with its last sample
            args = [np.concatenate([v, np.repeat(v[-1:], m - (b - a), axis=0)]) for v in args]
            res = np.empty((m, out.shape[1]))
        for i, arr in enumerate(args):
            if arr.size:
                buf.set_arg(i, memoryview(arr))
        buf.set_res(0, memoryview(res))
        run()
        if res.base is not out:
            out[a:b] = res[: b - a]
    return out


def evaluate_outputs(system: SystemModel, X: np.ndarray, U: np.ndarray, p: np.ndarray,
                     names: Sequence[str] | None = None) -> np.ndarray:
    """Outputs of ``system`` (all, or ``names``) at the rows of ``X`` and ``U``.

    Parameters
    ----------
    system : SystemModel
        The simulated model.
    X : numpy.ndarray
        States, shape ``(n, nx)``.
    U : numpy.ndarray
        Inputs, shape ``(n, nu)``.
    p : numpy.ndarray
        Parameter vector, shape ``(np,)``.
    names : sequence of str, optional
        Output names (default all).

    Returns
    -------
    ndarray (n, n_outputs)
        One column per output, in the order of ``system.output_names`` or of ``names``.
    """
    key = tuple(system.output_names if names is None else names)
    return evaluate_function(system.output_function(key), np.asarray(X, float), np.asarray(U, float), p,
                             system.output_function(key, _CHUNK))


@dataclass
class SimulationResult:
    """Time histories of a simulation.

    Attributes
    ----------
    system : SystemModel
        The simulated model.
    t : ndarray (n,)
        Sample times [s].
    x : ndarray (n, nx)
        States.
    u : ndarray (n, nu)
        Inputs in force on the interval that ends at each sample (the
        first sample: the first interval's).
    y : ndarray (n, ny)
        Outputs (evaluated from the states on first access).
    q : ndarray (n, nq)
        Cumulative integrals from ``t[0]`` of the quadrature outputs
        (energies [J], volumes [m^3]).
    params : numpy.ndarray
        Parameter vector of the run (SI), shape ``(np,)``.
    stats : dict
        Run statistics: ``nsteps`` (integrator steps), ``segments``, ``memo_hit`` (served from a memo).
    """

    system: SystemModel
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    q: np.ndarray
    params: np.ndarray
    stats: dict = field(default_factory=dict)
    _y: np.ndarray | None = field(default=None, repr=False)
    _ycols: dict = field(default_factory=dict, repr=False)

    @property
    def y(self) -> np.ndarray:
        """Outputs (n, ny), evaluated from the states on first access."""
        if self._y is None:
            self._y = evaluate_outputs(self.system, self.x, self.u, self.params)
        return self._y

    # -- named access --------------------------------------------------------
    def state(self, name: str) -> np.ndarray:
        """History of one state.

        Parameters
        ----------
        name : str
            State name.

        Returns
        -------
        numpy.ndarray
            The state at each sample, shape ``(n,)``.
        """
        return self.x[:, self.system.state(name)]

    def input(self, name: str) -> np.ndarray:
        """History of one input.

        Parameters
        ----------
        name : str
            Input name.

        Returns
        -------
        numpy.ndarray
            The input at each sample, shape ``(n,)``.
        """
        return self.u[:, self.system.input(name)]

    def outputs(self, names: Sequence[str]) -> np.ndarray:
        """Histories of some outputs (n, len(names)); only those not yet known are evaluated.

        Parameters
        ----------
        names : sequence of str
            Output names.

        Returns
        -------
        numpy.ndarray
            Shape ``(n, len(names))``, one column per output.
        """
        idx = [self.system.output(n) for n in names]
        if self._y is not None:
            return self._y[:, idx]
        missing = [n for n in dict.fromkeys(names) if n not in self._ycols]
        if len(self._ycols) + len(missing) > _FEW_OUTPUTS:  # all at once is cheaper than many one by one
            return self.y[:, idx]
        if missing:
            vals = evaluate_outputs(self.system, self.x, self.u, self.params, missing)
            self._ycols.update({n: vals[:, j] for j, n in enumerate(missing)})
        return np.column_stack([self._ycols[n] for n in names]) if names else np.empty((len(self.t), 0))

    def output(self, name: str) -> np.ndarray:
        """History of one output (evaluated on first access).

        Parameters
        ----------
        name : str
            Output name.

        Returns
        -------
        numpy.ndarray
            The output at each sample, shape ``(n,)``.
        """
        return self.outputs([name])[:, 0]

    def integral(self, name: str) -> np.ndarray:
        """Cumulative integral of a quadrature output (e.g. ``electric.iehec`` -> J).

        Parameters
        ----------
        name : str
            Quadrature name, e.g. ``"electric.iehec"``.

        Returns
        -------
        numpy.ndarray
            Cumulative integral from ``t[0]`` at each sample, shape ``(n,)`` (e.g. J for a power).
        """
        try:
            k = self.system.quadrature_names.index(name)
        except ValueError:
            raise KeyError(f"{name!r} is not integrated; integrated outputs are "
                           f"{list(self.system.quadrature_names)}") from None
        return self.q[:, k]

    def __getitem__(self, name: str) -> np.ndarray:
        """State, output or input history by name (in that order of lookup)."""
        s = self.system
        if name in s.state_index:
            return self.state(name)
        if name in s.output_index:
            return self.output(name)
        if name in s.input_index:
            return self.input(name)
        s.output(name)  # raises KeyError with suggestions
        raise KeyError(name)

    # -- sub-results ------------------------------------------------------------
    def _subset(self, m: np.ndarray, q: np.ndarray) -> SimulationResult:
        return SimulationResult(self.system, self.t[m], self.x[m], self.u[m], q, self.params, dict(self.stats),
                                None if self._y is None else self._y[m],
                                {k: v[m] for k, v in self._ycols.items()})

    def window(self, t0: float, t1: float) -> SimulationResult:
        """The samples with ``t0 <= t <= t1`` (quadratures re-based to ``t0``).

        Parameters
        ----------
        t0 : float
            Start of the window [s].
        t1 : float
            End of the window [s].

        Returns
        -------
        SimulationResult
            A new result with those samples.
        """
        m = (self.t >= t0 - 1e-12) & (self.t <= t1 + 1e-12)
        return self._subset(m, self.q[m] - self.q[m][0])

    def sampled(self, dt: float | None) -> SimulationResult:
        """The samples nearest to a grid of spacing ``dt`` from ``t[0]``, and the last sample.

        The samples are the simulation's own (no interpolation): with input switches on the grid
        (and ``dt`` a multiple of the simulation's sample spacing) they lie exactly on it.  ``None``
        or a spacing at or below the simulation's returns the result itself.

        Parameters
        ----------
        dt : float or None
            Grid spacing [s], or None.

        Returns
        -------
        SimulationResult
            A new result with the chosen samples (or this one).
        """
        if dt is None or len(self.t) < 2 or dt <= float(np.min(np.diff(self.t))) * (1 + 1e-9):
            return self
        t0, t1 = float(self.t[0]), float(self.t[-1])
        grid = t0 + dt * np.arange(int(np.floor((t1 - t0) / dt * (1 + 1e-12))) + 1)
        k = np.clip(np.searchsorted(self.t, grid), 1, len(self.t) - 1)
        k -= (grid - self.t[k - 1]) < (self.t[k] - grid)  # the nearer neighbour
        idx = np.append(k, len(self.t) - 1)  # non-decreasing; np.unique would import numpy.ma (20 ms)
        idx = idx[np.append(True, np.diff(idx) > 0)]
        return self._subset(idx, self.q[idx])

    # -- tables and files -------------------------------------------------------
    def columns(self, select: str | Sequence[str] = "all") -> tuple[list[str], np.ndarray]:
        """Column names and the table (see :mod:`iehec_ocp.simulation.columns`).

        Parameters
        ----------
        select : str or sequence of str
            ``"all"`` (default: t, states, inputs, outputs, integrals), ``"main"`` or patterns
            (:func:`~iehec_ocp.simulation.columns.select_columns`).  Only the outputs chosen are
            evaluated.

        Returns
        -------
        names : list of str
            Column names, ``t`` first.
        table : numpy.ndarray
            Shape ``(n, len(names))``.
        """
        s = self.system
        names = select_columns(s, select)
        outs = [n for n in names[1:] if n in s.output_index and n not in s.state_index]
        ycols = dict(zip(outs, self.outputs(outs).T, strict=True)) if outs else {}
        cols = []
        for n in names:
            if n == "t":
                cols.append(self.t)
            elif n in s.state_index:
                cols.append(self.x[:, s.state_index[n]])
            elif n.startswith("input.") and n[6:] in s.input_index:
                cols.append(self.u[:, s.input_index[n[6:]]])
            elif n in ycols:
                cols.append(ycols[n])
            else:
                cols.append(self.integral(n[2:]))
        return names, np.column_stack(cols)

    def to_csv(self, path: str | os.PathLike, *, columns: str | Sequence[str] = "all",
               dt: float | None = None) -> Path:
        """Write a CSV table (whole or not at all).

        Parameters
        ----------
        path : path-like
            Destination.
        columns : str or sequence of str
            Which columns (:meth:`columns`); default every signal.
        dt : float, optional
            Sample spacing of the rows [s] (:meth:`sampled`); default every sample.

        Returns
        -------
        Path
            ``path`` as a :class:`pathlib.Path`.
        """
        names, table = self.sampled(dt).columns(columns)
        return write_csv(path, names, table)

    def to_parquet(self, path: str | os.PathLike, *, columns: str | Sequence[str] = "all",
                   dt: float | None = None) -> Path:
        """Write a Parquet table (needs pyarrow; same columns and rows as :meth:`to_csv`).

        Parameters
        ----------
        path : str or path-like
            Destination file.
        columns : str or sequence of str, optional
            Which columns (:meth:`columns`); default every signal.
        dt : float, optional
            Sample spacing of the rows [s] (:meth:`sampled`); default every sample.

        Returns
        -------
        Path
            ``path`` as a :class:`pathlib.Path`.
        """
        names, table = self.sampled(dt).columns(columns)
        return write_parquet(path, names, table, {"model": self.system.name})

    def to_npz(self, path: str | os.PathLike, *, dt: float | None = None, compress: bool = False) -> Path:
        """Write every array and name list as a NumPy ``.npz`` archive (whole or not at all).

        Members: ``t, x, u, y, q, params`` and ``state_names, input_names, output_names,
        quadrature_names, param_names``.  ``compress`` deflates them (about half the size,
        many times slower to write).

        Parameters
        ----------
        path : str or path-like
            Destination file.
        dt : float, optional
            Sample spacing [s] (:meth:`sampled`); default every sample.
        compress : bool, optional
            Deflate the members.

        Returns
        -------
        Path
            ``path`` as a :class:`pathlib.Path`.
        """
        r = self.sampled(dt)
        s = self.system
        return write_npz(path, {"t": r.t, "x": r.x, "u": r.u, "y": r.y, "q": r.q, "params": r.params,
                                "state_names": np.array(s.state_names), "input_names": np.array(s.input_names),
                                "output_names": np.array(s.output_names),
                                "quadrature_names": np.array(s.quadrature_names),
                                "param_names": np.array(s.param_names)}, compress=compress)
