"""Simulation of a :class:`~iehec_ocp.model.system.SystemModel` under piecewise-
constant inputs, with exact energy / volume quadratures.

Integration: CVODES (BDF, Newton with the exact sparse Jacobian CasADi
generates) over each interval where the inputs are constant; the solver is
re-initialised at every input switch (a discontinuity), states are scaled by
their nominal magnitudes (so the absolute tolerance of each state is ``atol``
times its nominal magnitude), and the energy rates of the model
(``electric.*``, ``loss.*`` ...) are integrated as CVODES quadratures.

The integrators are called through CasADi function buffers on NumPy memory:
the results land in preallocated arrays, with no ``casadi.DM`` conversion
(which costs more than the integration itself on short runs).  With
``jit=True`` the model's functions come compiled from the per-user compile
cache (:mod:`iehec_ocp.simulation.compile_cache`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from iehec_ocp.io.interrupts import Interrupted, watch_interrupts
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.io.validation import validate_run
from iehec_ocp.model.load import MechanicalLoad
from iehec_ocp.model.system import SystemModel
from iehec_ocp.simulation.memo import RunMemo, active_memo
from iehec_ocp.simulation.results import SimulationResult, evaluate_outputs
from iehec_ocp.simulation.strokes import StrokeMonitor

if TYPE_CHECKING:
    from iehec_ocp.simulation.compile_cache import CompiledLibrary

__all__ = ["SimulationResult", "Simulator", "simulate", "SimulationError", "evaluate_outputs",
           "recommended_tolerance", "default_tolerances"]


def default_tolerances(system: SystemModel) -> tuple[float, float]:
    """``(rtol, atol)`` that keep the bundled scenarios converged (see the README's benchmarks).

    ``atol`` applies to the scaled states, so a state's absolute tolerance is ``atol`` times its
    nominal magnitude (``system.state_nominal``: 100 bar for pressures, 0.1 m for positions ...).
    The values are the model's load's ``recommended_rtol`` and ``recommended_atol``.

    Parameters
    ----------
    system : SystemModel
        The model to simulate.

    Returns
    -------
    rtol : float
        Relative tolerance.
    atol : float
        Absolute tolerance on the scaled states.
    """
    load = system.topology.load if system.topology is not None else None
    if load is None:
        return MechanicalLoad.recommended_rtol, MechanicalLoad.recommended_atol
    return load.recommended_rtol, load.recommended_atol


def recommended_tolerance(system: SystemModel) -> float:
    """The default relative tolerance of a model (the first of :func:`default_tolerances`).

    Parameters
    ----------
    system : SystemModel
        The model to simulate.

    Returns
    -------
    float
        The relative tolerance.
    """
    return default_tolerances(system)[0]


class SimulationError(RuntimeError):
    """The integrator failed, or a piston left its stroke; the message says when and in which state.

    A Ctrl-C during a run is not one: it raises :class:`~iehec_ocp.io.interrupts.Interrupted` (a
    :class:`KeyboardInterrupt`) with the time of the interval being integrated, also when it
    arrives inside CVODES (which reports it as a failed right-hand side).
    """


class Simulator:
    """A reusable simulator for one system (integrators are built once).

    Parameters
    ----------
    system : SystemModel
        The model to integrate.
    rtol, atol : float, optional
        CVODES relative tolerance and absolute tolerance of the scaled states
        (states divided by their nominal magnitude).  Default: the model's
        :func:`default_tolerances`; ``atol`` defaults to ``rtol`` when only
        ``rtol`` is given.
    dt_out : float
        Output sample spacing [s] (rounded so that every input switch is a
        sample).
    max_step : float
        Largest integrator step [s] (0: unlimited).
    jit : bool
        Use the model's functions compiled to C (compiled once per model and
        compiler flags into the per-user cache, then loaded in milliseconds).
    """

    def __init__(self, system: SystemModel, *, rtol: float | None = None, atol: float | None = None,
                 dt_out: float = 1e-3, max_step: float = 0.0, jit: bool = False):
        self.system = system
        if rtol is None:
            rtol, default_atol = default_tolerances(system)
            atol = default_atol if atol is None else atol
        self.rtol, self.atol = float(rtol), float(rtol if atol is None else atol)
        self.dt_out, self.max_step, self.jit = dt_out, max_step, jit
        nom = np.asarray(system.state_nominal, float)
        self._nom = nom
        z = ca.SX.sym("z", system.nx)
        dt = ca.SX.sym("dt")
        pu = ca.vertcat(system.u, system.p, dt)
        xs = z * nom
        ode = ca.substitute(system.xdot, system.x, xs) / nom * dt
        quad = ca.substitute(system.quadrature, system.x, xs) * dt
        self._dae = {"x": z, "p": pu, "ode": ode, "quad": quad}
        self._integrators: dict[int, tuple] = {}
        self._strokes = StrokeMonitor(system)
        self._oracle: ca.Function | None = None
        self._code: str | None = None
        #: The compiled model's library in the compile cache (``jit=True`` only, after the first run).
        self.library: CompiledLibrary | None = None

    def _options(self) -> dict:
        opts = {"abstol": self.atol, "reltol": self.rtol, "max_num_steps": 200000,
                "disable_internal_warnings": True}
        if self.max_step:
            opts["max_step_size"] = self.max_step
        return opts

    def _dae_oracle(self) -> dict | ca.Function:
        """The DAE the integrators are built on: the symbolic dict, or the compiled library's ``dae``."""
        if not self.jit:
            return self._dae
        if self._oracle is None:
            from iehec_ocp.simulation.compile_cache import cached_library

            probe = ca.integrator("probe", "cvodes", self._dae, 0.0, [1.0], self._options())
            names = probe.get_function()
            self.library = cached_library(probe.get_function("dae"),
                                          [probe.get_function(n) for n in names if n != "dae"])
            self._oracle = self.library.function("dae")
        return self._oracle

    def _integrator(self, n_out: int) -> ca.Function:
        """The integrator over ``n_out`` equal output steps of the unit interval."""
        return self._evaluator(n_out)[0]

    def _evaluator(self, n_out: int) -> tuple:
        """(integrator, buffer, run, x0 array, p array) for ``n_out`` output steps, built once.

        The buffer evaluates the integrator on NumPy memory: ``x0`` and ``p`` are bound once (written
        in place before each call), the outputs are bound to the result arrays' rows per call.  A
        simulator is therefore not to be shared between threads.
        """
        if n_out not in self._integrators:
            grid = np.linspace(0.0, 1.0, n_out + 1)[1:]
            integ = ca.integrator(f"sim{n_out}", "cvodes", self._dae_oracle(), 0.0, grid, self._options())
            buf, run = integ.buffer()
            x0 = np.zeros(self.system.nx)
            pu = np.zeros(self.system.nu + self.system.n_params + 1)
            buf.set_arg(integ.index_in("x0"), memoryview(x0))
            buf.set_arg(integ.index_in("p"), memoryview(pu))
            self._integrators[n_out] = (integ, buf, run, x0, pu)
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
            Sampled states, inputs, quadratures (energies) and the parameters of the run.

        Raises
        ------
        InputFileError
            For inputs out of range (a ``ScheduleError`` for the schedule).
        SimulationError
            When the integrator fails or a piston leaves its stroke by more than the end
            stop's modelled compliance (naming the cylinder, the time and the forces).
        Interrupted
            On Ctrl-C (a :class:`KeyboardInterrupt`), with the time of the interval being integrated.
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
        rows = schedule.input_matrix(s.input_names, s.u0)
        memo, key = active_memo(), None
        if memo is not None:
            key = self._memo_key(schedule, rows, duration, x, p)
            hit = memo.get(key, s)
            if hit is not None:
                return hit
        result = self._integrate(schedule, rows, duration, x, p, progress)
        if memo is not None:
            memo.put(key, result)
        return result

    def _memo_key(self, schedule: Schedule, rows: np.ndarray, duration: float, x: np.ndarray, p: np.ndarray) -> str:
        """Everything that determines a run's result (see :mod:`iehec_ocp.simulation.memo`)."""
        if self._code is None:
            gen = ca.CodeGenerator("memo")
            gen.add(ca.Function("dae", [self._dae["x"], self._dae["p"]], [self._dae["ode"], self._dae["quad"]]))
            self._code = gen.dump()
        s = self.system
        return RunMemo.key(self._code, (s.state_names, s.input_names, s.quadrature_names, self._nom, p, x,
                                        schedule.times, rows, float(duration), self.rtol, self.atol, self.dt_out,
                                        self.max_step))

    def _integrate(self, schedule: Schedule, rows: np.ndarray, duration: float, x: np.ndarray, p: np.ndarray,
                   progress: bool) -> SimulationResult:
        """The integration of :meth:`run`."""
        s = self.system
        t0 = float(schedule.times[0])
        t_end = t0 + duration
        edges = np.append(schedule.times, np.inf)
        segs = [(max(edges[k], t0), min(edges[k + 1], t_end), rows[k])
                for k in range(len(rows)) if edges[k] < t_end and edges[k + 1] > t0]
        n_outs = [max(1, int(round((tb - ta) / self.dt_out))) for ta, tb, _ in segs]
        n = 1 + sum(n_outs)
        T, X, U = np.empty(n), np.empty((n, s.nx)), np.empty((n, s.nu))
        Q = np.empty((n, len(s.quadrature_names)))
        T[0], X[0], U[0], Q[0] = t0, x, segs[0][2], 0.0
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=duration, unit="s sim", bar_format="{l_bar}{bar}| {n:.2f}/"
                       "{total:.2f} s [{elapsed}<{remaining}]")
        nsteps, a, ta = 0, 1, t0
        try:
            with watch_interrupts() as watch:
                for (ta, tb, u), n_out in zip(segs, n_outs, strict=True):
                    h, b = tb - ta, a + n_out
                    integ, buf, run, xa, pa = self._evaluator(n_out)
                    xa[:] = x / self._nom
                    pa[: s.nu], pa[s.nu: -1], pa[-1] = u, p, h
                    buf.set_res(integ.index_out("xf"), memoryview(X[a:b]))
                    if Q.shape[1]:
                        buf.set_res(integ.index_out("qf"), memoryview(Q[a:b]))
                    try:
                        run()
                    except RuntimeError as exc:  # CasADi reports a Ctrl-C in its callbacks as a failure
                        raise (Interrupted(ta) if watch.triggered else
                               SimulationError(self._diagnose(ta, h, x, u, p, exc))) from None
                    X[a:b] *= self._nom
                    T[a:b] = ta + h * np.arange(1, n_out + 1) / n_out
                    problem = self._strokes.violation(T[a:b], X[a:b], u[None, :], p)
                    if problem:
                        raise SimulationError(problem)
                    Q[a:b] += Q[a - 1]
                    U[a:b] = u
                    nsteps += int(buf.stats().get("nsteps", 0))
                    x, a = X[b - 1], b
                    if bar is not None:
                        bar.update(h)
        except Interrupted:
            raise
        except KeyboardInterrupt:
            raise Interrupted(ta) from None
        finally:
            if bar is not None:
                bar.close()
        return SimulationResult(s, T, X, U, Q, p, {"nsteps": nsteps, "segments": len(segs)})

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


def simulate(system: SystemModel, schedule: Schedule | None = None, duration: float = 1.0,
             **kwargs) -> SimulationResult:
    """Simulate ``system`` under ``schedule`` (see :class:`Simulator`).

    Keyword arguments go to :class:`Simulator` (``rtol``, ``atol``,
    ``dt_out``, ``max_step``, ``jit``) and to :meth:`Simulator.run` (``x0``,
    ``params``, ``progress``).

    Parameters
    ----------
    system : SystemModel
        The model to simulate (a plant or a closed loop).
    schedule : Schedule, optional
        Inputs by name; None holds the nominal inputs.
    duration : float, optional
        Simulated time [s].
    **kwargs
        Options of :class:`Simulator` and of :meth:`Simulator.run`.

    Returns
    -------
    SimulationResult
        The simulation result.
    """
    sim_keys = {"rtol", "atol", "dt_out", "max_step", "jit"}
    sim = Simulator(system, **{k: v for k, v in kwargs.items() if k in sim_keys})
    return sim.run(schedule, duration, **{k: v for k, v in kwargs.items() if k not in sim_keys})
