"""Simulation of a :class:`~iehec_ocp.model.system.SystemModel` under piecewise-
constant inputs, with exact energy / volume quadratures.

Integration: CVODES (BDF, Newton with the exact sparse Jacobian CasADi
generates) over each interval where the inputs are constant; the solver is
re-initialised at every input switch (a discontinuity), states are scaled by
their nominal magnitudes so that one absolute tolerance fits all, and the
energy rates of the model (``electric.*``, ``loss.*`` ...) are integrated as
CVODES quadratures.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from iehec_ocp.io.files import atomic_path, write_atomic
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.io.validation import validate_run
from iehec_ocp.model.system import SystemModel
from iehec_ocp.simulation.strokes import StrokeMonitor

__all__ = ["SimulationResult", "Simulator", "simulate", "SimulationError", "evaluate_outputs",
           "recommended_tolerance"]


def recommended_tolerance(system: SystemModel) -> float:
    """Integrator tolerance measured to be reliable for a model (see the README's benchmarks).

    1e-4 for mass loads (0.09 mm, 0.06 % energy against rtol 1e-9 on the thesis
    cycle; 1e-3 is not reliable); 1e-6 for the crane, whose heavy, lightly
    damped boom modes make looser runs stick or run away.
    """
    load = system.topology.load if system.topology is not None else None
    return load.recommended_rtol if load is not None else 1e-4


class SimulationError(RuntimeError):
    """The integrator failed, or a piston left its stroke; the message says when and in which state."""


@dataclass
class SimulationResult:
    """Time histories of a simulation.

    Attributes
    ----------
    t : ndarray (n,)
        Sample times [s].
    x : ndarray (n, nx)
        States.
    u : ndarray (n, nu)
        Inputs in force on the interval that ends at each sample (the
        first sample: the first interval's).
    y : ndarray (n, ny)
        Outputs.
    q : ndarray (n, nq)
        Cumulative integrals from ``t[0]`` of the quadrature outputs
        (energies [J], volumes [m^3]).
    """

    system: SystemModel
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    q: np.ndarray
    params: np.ndarray
    stats: dict = field(default_factory=dict)
    _y: np.ndarray | None = field(default=None, repr=False)

    @property
    def y(self) -> np.ndarray:
        """Outputs (n, ny), evaluated from the states on first access."""
        if self._y is None:
            self._y = evaluate_outputs(self.system, self.x, self.u, self.params)
        return self._y

    # -- named access --------------------------------------------------------
    def state(self, name: str) -> np.ndarray:
        """History of one state."""
        return self.x[:, self.system.state(name)]

    def input(self, name: str) -> np.ndarray:
        """History of one input."""
        return self.u[:, self.system.input(name)]

    def output(self, name: str) -> np.ndarray:
        """History of one output."""
        return self.y[:, self.system.output(name)]

    def integral(self, name: str) -> np.ndarray:
        """Cumulative integral of a quadrature output (e.g. ``electric.iehec`` -> J)."""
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

    def window(self, t0: float, t1: float) -> SimulationResult:
        """The samples with ``t0 <= t <= t1`` (quadratures re-based to ``t0``)."""
        m = (self.t >= t0 - 1e-12) & (self.t <= t1 + 1e-12)
        q = self.q[m] - self.q[m][0]
        return SimulationResult(self.system, self.t[m], self.x[m], self.u[m], q, self.params,
                                dict(self.stats), None if self._y is None else self._y[m])

    # -- files ----------------------------------------------------------------
    def columns(self) -> tuple[list[str], np.ndarray]:
        """Column names and the table (t, states, inputs, outputs, integrals)."""
        s = self.system
        names = (["t"] + list(s.state_names) + [f"input.{n}" for n in s.input_names]
                 + [n for n in s.output_names if n not in s.state_index]
                 + [f"E.{n}" for n in s.quadrature_names])
        out_idx = [i for i, n in enumerate(s.output_names) if n not in s.state_index]
        table = np.column_stack([self.t, self.x, self.u, self.y[:, out_idx], self.q])
        return names, table

    def to_csv(self, path: str | os.PathLike) -> Path:
        """Write every history as a CSV table (whole or not at all)."""
        names, table = self.columns()
        import io

        buf = io.StringIO()
        buf.write(",".join(names) + "\n")
        np.savetxt(buf, table, delimiter=",", fmt="%.10g")
        write_atomic(Path(path), buf.getvalue())
        return Path(path)

    def to_npz(self, path: str | os.PathLike) -> Path:
        """Write the result as a NumPy ``.npz`` archive (whole or not at all)."""
        path = Path(path)
        s = self.system
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:  # a file object: savez adds no ".npz" to the name
                np.savez_compressed(fh, t=self.t, x=self.x, u=self.u, y=self.y, q=self.q,
                                    params=self.params, state_names=np.array(s.state_names),
                                    input_names=np.array(s.input_names),
                                    output_names=np.array(s.output_names),
                                    quadrature_names=np.array(s.quadrature_names),
                                    param_names=np.array(s.param_names))
            with zipfile.ZipFile(tmp):
                pass
        return path


class Simulator:
    """A reusable simulator for one system (integrators are built once).

    Parameters
    ----------
    system : SystemModel
        The model to integrate.
    rtol, atol : float
        CVODES relative tolerance and absolute tolerance of the scaled states
        (states divided by their nominal magnitude).
    dt_out : float
        Output sample spacing [s] (rounded so that every input switch is a
        sample).
    max_step : float
        Largest integrator step [s] (0: unlimited).
    jit : bool
        Compile the model functions to C with the system compiler first
        (faster on long runs; a one-off compile cost of about a second).
    """

    def __init__(self, system: SystemModel, *, rtol: float = 1e-5, atol: float = 1e-5,
                 dt_out: float = 1e-3, max_step: float = 0.0, jit: bool = False):
        self.system = system
        self.rtol, self.atol, self.dt_out = rtol, atol, dt_out
        self.max_step, self.jit = max_step, jit
        nom = np.asarray(system.state_nominal, float)
        self._nom = nom
        z = ca.SX.sym("z", system.nx)
        dt = ca.SX.sym("dt")
        pu = ca.vertcat(system.u, system.p, dt)
        xs = z * nom
        ode = ca.substitute(system.xdot, system.x, xs) / nom * dt
        quad = ca.substitute(system.quadrature, system.x, xs) * dt
        self._dae = {"x": z, "p": pu, "ode": ode, "quad": quad}
        self._integrators: dict[int, ca.Function] = {}
        self._strokes = StrokeMonitor(system)

    def _integrator(self, n_out: int) -> ca.Function:
        if n_out not in self._integrators:
            opts = {"abstol": self.atol, "reltol": self.rtol, "max_num_steps": 200000,
                    "disable_internal_warnings": True}
            if self.max_step:
                opts["max_step_size"] = self.max_step
            if self.jit:
                opts.update(jit=True, compiler="shell", jit_options={"flags": ["-O2"]})
            grid = np.linspace(0.0, 1.0, n_out + 1)[1:]
            self._integrators[n_out] = ca.integrator(f"sim{n_out}", "cvodes", self._dae, 0.0,
                                                     grid, opts)
        return self._integrators[n_out]

    def run(self, schedule: Schedule | None, duration: float, *, x0=None, params=None,
            progress: bool = False, validate: bool = True) -> SimulationResult:
        """Integrate from ``schedule.times[0]`` for ``duration`` seconds.

        Parameters
        ----------
        schedule : Schedule or None
            Inputs (by name); None holds the nominal inputs.
        duration : float
            Simulated time [s].
        x0 : array_like, optional
            Initial state (default: the model's).
        params : array_like or mapping, optional
            Parameter vector, or a name -> value mapping of overrides.
        progress : bool
            Show a progress bar.
        validate : bool
            Check the inputs first (:func:`~iehec_ocp.io.validation.validate_run`: known
            columns, command ranges, forces, parameters and initial state in the model's
            valid range).  Whatever it says, every segment's samples are checked for pistons
            leaving their strokes.

        Returns
        -------
        SimulationResult

        Raises
        ------
        InputFileError
            For inputs out of range (a ``ScheduleError`` for the schedule).
        SimulationError
            When the integrator fails or a piston leaves its stroke by more than the end
            stop's modelled compliance (naming the cylinder, the time and the forces).
        """
        s = self.system
        if schedule is None:
            schedule = Schedule.constant({})
        if not duration > 0:
            raise ValueError(f"duration must be > 0, got {duration}")
        p = s.params_with(params) if params is None or isinstance(params, dict) \
            else np.asarray(params, float)
        x = np.asarray(s.x0 if x0 is None else x0, float).copy()
        if validate:
            validate_run(s, schedule, p, x)
        self._strokes.start(p, x)
        t0 = float(schedule.times[0])
        t_end = t0 + duration
        rows = schedule.input_matrix(s.input_names, s.u0)
        edges = np.append(schedule.times, np.inf)
        seg_t = [(max(edges[k], t0), min(edges[k + 1], t_end), rows[k])
                 for k in range(len(rows)) if edges[k] < t_end and edges[k + 1] > t0]
        ts, xs, us, qs = [np.array([t0])], [x[None, :]], [seg_t[0][2][None, :]], \
            [np.zeros((1, len(s.quadrature_names)))]
        q_acc = np.zeros(len(s.quadrature_names))
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=duration, unit="s sim", bar_format="{l_bar}{bar}| {n:.2f}/"
                       "{total:.2f} s [{elapsed}<{remaining}]")
        nsteps = 0
        try:
            for ta, tb, u in seg_t:
                h = tb - ta
                n_out = max(1, int(round(h / self.dt_out)))
                integ = self._integrator(n_out)
                try:
                    r = integ(x0=x / self._nom, p=np.concatenate([u, p, [h]]))
                except RuntimeError as exc:
                    raise SimulationError(self._diagnose(ta, h, x, u, p, exc)) from None
                X = np.asarray(r["xf"]).T * self._nom
                problem = self._strokes.violation(ta + h * np.arange(1, n_out + 1) / n_out, X, u[None, :], p)
                if problem:
                    raise SimulationError(problem)
                Q = np.asarray(r["qf"]).T + q_acc
                nsteps += int(integ.stats().get("nsteps", 0))
                ts.append(ta + h * np.arange(1, n_out + 1) / n_out)
                xs.append(X)
                us.append(np.tile(u, (n_out, 1)))
                qs.append(Q)
                x = X[-1]
                q_acc = Q[-1]
                if bar is not None:
                    bar.update(h)
        finally:
            if bar is not None:
                bar.close()
        return SimulationResult(s, np.concatenate(ts), np.vstack(xs), np.vstack(us),
                                np.vstack(qs), p, {"nsteps": nsteps, "segments": len(seg_t)})

    def _diagnose(self, t, h, x, u, p, exc) -> str:
        s = self.system
        xdot = np.asarray(s.f(x, u, p)).ravel()
        bad = [n for n, v in zip(s.state_names, xdot, strict=True) if not np.isfinite(v)]
        rate = np.abs(xdot) / np.maximum(self._nom, 1e-12)
        worst = s.state_names[int(np.argmax(np.where(np.isfinite(rate), rate, np.inf)))]
        msg = (f"integration failed on the interval starting at t = {t:.6g} s "
               f"(length {h:.3g} s): {str(exc).splitlines()[-1].strip()}")
        if bad:
            msg += f"; non-finite derivative of {bad}"
        msg += f"; fastest-changing state there: {worst} = {x[s.state(worst)]:.6g}"
        return msg


def evaluate_outputs(system: SystemModel, X: np.ndarray, U: np.ndarray, p: np.ndarray) -> np.ndarray:
    """All outputs of ``system`` at the rows of ``X`` and ``U`` (vectorised, chunked)."""
    fmap = system.h_chunked
    n = X.shape[0]
    out = np.empty((n, len(system.output_names)))
    chunk = fmap.size2_in(0)  # columns per call
    pt = np.tile(np.asarray(p, float)[:, None], (1, chunk))
    for a in range(0, n, chunk):
        b = min(a + chunk, n)
        xs = np.zeros((system.nx, chunk))
        us = np.zeros((system.nu, chunk))
        xs[:, : b - a] = X[a:b].T
        us[:, : b - a] = U[a:b].T
        xs[:, b - a:] = X[a][:, None]
        us[:, b - a:] = U[a][:, None]
        out[a:b] = np.asarray(fmap(xs, us, pt)).T[: b - a]
    return out


def simulate(system: SystemModel, schedule: Schedule | None = None, duration: float = 1.0,
             **kwargs) -> SimulationResult:
    """Simulate ``system`` under ``schedule`` (see :class:`Simulator`).

    Keyword arguments go to :class:`Simulator` (``rtol``, ``atol``,
    ``dt_out``, ``max_step``, ``jit``) and to :meth:`Simulator.run` (``x0``,
    ``params``, ``progress``).
    """
    sim_keys = {"rtol", "atol", "dt_out", "max_step", "jit"}
    sim = Simulator(system, **{k: v for k, v in kwargs.items() if k in sim_keys})
    return sim.run(schedule, duration, **{k: v for k, v in kwargs.items() if k not in sim_keys})
