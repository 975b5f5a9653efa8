"""The transcribed NLP of the switching OCP and the interface every transcription implements.

A *transcription* (:class:`Transcription`: :class:`~iehec_ocp.ocp.collocation.Collocation`,
:class:`~iehec_ocp.ocp.shooting.MultipleShooting`) builds a :class:`TranscribedNlp` for one
problem in one of two variants:

* the *relaxed* problem: mode weights ``w[i, m] >= 0`` free with ``sum_m w[i, m] = 1``
  (no upper bound on ``w``: it is implied, and a redundant bound makes the KKT matrix
  degenerate at the fixed-mode re-solve), fixed slot lengths;
* the *fixed-mode* problem: weights one-hot, stage durations free (switching-time
  optimisation, the slot grid stretched inside each stage) or fixed to the slot grid.

Both share what does not depend on the transcription (this module): the controls
(weights, shaft-speed reference ``omega_ref / n_max`` per slot, stage durations), the
segment-length and dwell-time rows, the regularisation ``rho * sum (delta omega_ref /
n_max)^2`` [J] (reported separately), IPOPT and the unpacking of the controls.  The
interface the pipeline uses: ``build`` / :meth:`TranscribedNlp.guess` from a trajectory /
:meth:`~TranscribedNlp.solve` / :meth:`~TranscribedNlp.unpack` /
:meth:`~TranscribedNlp.worst_violation` / :attr:`~TranscribedNlp.stages`.
"""

from __future__ import annotations

import time
from typing import Protocol

import casadi as ca
import numpy as np

from iehec_ocp.io.interrupts import raise_if_interrupted, watch_interrupts
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.ocp.models import ConvexifiedModel, relief_setting
from iehec_ocp.ocp.modes import Mode
from iehec_ocp.ocp.nlp_result import NlpResult
from iehec_ocp.ocp.problem import OcpProblem
from iehec_ocp.ocp.signals import path_constraints
from iehec_ocp.ocp.stages import dwell_groups, mode_stages, slot_share, stage_lower_bound, stage_segments

__all__ = ["Transcription", "TranscribedNlp"]


class Transcription(Protocol):
    """A transcription strategy: builds the NLP of a problem (relaxed or fixed-mode)."""

    name: str

    def build(self, model: SystemModel, problem: OcpProblem, modes: tuple[Mode, ...], params: np.ndarray,
              x0: np.ndarray, *, fixed_modes=None, switching_times: bool = True) -> TranscribedNlp:
        """The NLP of ``problem`` on ``model`` (see :class:`TranscribedNlp`).

        Parameters
        ----------
        model : SystemModel
            Optimiser model (usually :func:`~iehec_ocp.ocp.models.quasi_static_valves` of the plant).
        problem : OcpProblem
            Horizon, slots, targets, constraints and solver settings.
        modes : tuple of Mode
            The modes (``modes[0]`` all valves closed).
        params : numpy.ndarray
            Parameter vector of ``model`` (bounds and efficiencies are evaluated there).
        x0 : numpy.ndarray
            Initial state (SI, ``model`` order).
        fixed_modes : array_like of int, optional
            One mode per slot: the fixed-mode problem; without it the relaxed one.
        switching_times : bool, optional
            With ``fixed_modes``: optimise the stage durations (else they stay on the slot grid).

        Returns
        -------
        TranscribedNlp
            The NLP, ready to solve.
        """
        ...

    def describe(self) -> str:
        """A short description for the log."""
        ...


class TranscribedNlp:
    """One transcribed NLP; subclasses add the states, dynamics and objective.

    Parameters
    ----------
    model : SystemModel
        Optimiser model (usually :func:`~iehec_ocp.ocp.models.quasi_static_valves` of the plant).
    problem : OcpProblem
        Horizon, slots, targets, constraints, solver settings.
    modes : tuple of Mode
        The modes (``modes[0]`` must be all valves closed).
    params : ndarray
        Parameter vector of ``model``: every bound and efficiency is taken from the
        topology evaluated there.
    x0 : ndarray
        Initial state (SI, ``model`` order).
    fixed_modes : array_like of int, optional
        One mode per slot: builds the fixed-mode problem; without it the relaxed one.
    switching_times : bool
        With ``fixed_modes``: optimise the stage durations (else they stay at the slot grid).
    """

    #: CasADi ``expand`` of the NLP (SX graph): collocation yes, shooting (integrator calls) no.
    expand = True

    def __init__(self, model: SystemModel, problem: OcpProblem, modes: tuple[Mode, ...], params: np.ndarray,
                 x0: np.ndarray, *, fixed_modes=None, switching_times: bool = True):
        t_build = time.perf_counter()
        #: extra IPOPT options (name without the "ipopt." prefix -> value)
        self.ipopt_options: dict = {}
        self.model, self.problem, self.modes = model, problem, modes
        self.params = np.asarray(params, float)
        self.x0 = np.asarray(x0, float)
        self.topology = iehec_topology(model, self.params)
        self.N, self.M = problem.n_slots, len(modes)
        self.dynamics = ConvexifiedModel.build(model, modes, self.params, self.topology,
                                               implicit=problem.mass_matrix == "implicit")
        self.nom, self.n_max = self.dynamics.nominal, self.dynamics.n_max
        self.eta = (self.dynamics.eta_pump, self.dynamics.eta_regen)  # the 0.90 / 0.86 rule at the parameters
        self.p_max = relief_setting(model, self.params) - problem.relief_margin
        self.path = path_constraints(model, self.topology, problem, self.params, self.p_max)
        self.pressure_nodes = self.path.pressure_nodes
        self._g: list = []
        self._lbg: list = []
        self._ubg: list = []
        self._names: list[str] = []
        self._controls(fixed_modes, switching_times)
        self._build()
        self.build_wall = time.perf_counter() - t_build

    # -- controls and shared rows -------------------------------------------------
    def _controls(self, fixed_modes, switching_times: bool) -> None:
        """Weights ``W`` (M, N), speed reference ``Om`` (1, N), stage durations ``T``, slot lengths ``Hslot``."""
        N, M, prob = self.N, self.M, self.problem
        self.Om = ca.MX.sym("Om", 1, N)
        self.fixed = fixed_modes is not None
        self.stages: list = []
        self._wvars, self._tvars = [], []
        if self.fixed:
            fm = np.asarray(fixed_modes, int)
            if fm.shape != (N,):
                raise ValueError(f"fixed_modes must have {N} entries, got {fm.shape}")
            self.fixed_modes = fm
            w = np.zeros((M, N))
            w[fm, np.arange(N)] = 1.0
            self.W = ca.DM(w)
            self.stages = mode_stages(prob, fm)
            if switching_times:
                self.T = ca.MX.sym("T", len(self.stages))
                self._tvars = [self.T]
            else:
                self.T = ca.DM([prob.slot * len(s[1]) for s in self.stages])
            self.Hslot = ca.mtimes(ca.DM(slot_share(self.stages, N)), self.T).T  # (1, N)
        else:
            self.W = ca.MX.sym("W", M, N)
            self._wvars = [self.W]
            self.Hslot = ca.DM(np.full((1, N), prob.slot))
        self.switching_times = bool(self.fixed and switching_times)

    def _add_rows(self, expr, lower, upper, name: str) -> None:
        """Append constraint rows ``lower <= expr <= upper`` of one group."""
        e = ca.vec(expr)
        n = e.numel()
        self._g.append(e)
        self._lbg.append(np.broadcast_to(np.asarray(lower, float), (n,)).copy())
        self._ubg.append(np.broadcast_to(np.asarray(upper, float), (n,)).copy())
        self._names += [name] * n

    def _control_rows(self) -> None:
        """One mode per slot (relaxed: ``sum_m w = 1``); stage segments and dwell times (switching times)."""
        if not self.fixed:
            self._add_rows(ca.sum1(self.W), 1.0, 1.0, "sos1")
        if self.switching_times:
            for a, b, length in stage_segments(self.problem, self.stages):
                sel = np.zeros(len(self.stages))
                sel[a:b] = 1.0
                self._add_rows(ca.dot(ca.DM(sel), self.T), length, length, "segment length")
            for idx in dwell_groups(self.problem, self.stages):
                sel = np.zeros(len(self.stages))
                sel[idx] = 1.0
                self._add_rows(ca.dot(ca.DM(sel), self.T), self.problem.min_dwell, np.inf, "min dwell")

    def _regularisation(self):
        """``rho * sum (delta omega_ref / n_max)^2`` [J], plus the mixing penalty of the relaxed weights.

        Mixing penalty ``rho_mix * sum_i sum_m w[i, m] (1 - w[i, m])`` [J per slot] (``[solver]
        mixing_penalty``, relaxed problem only): concave, zero at every one-hot slot, so that the
        relaxation prefers modes a slot can realise (Sager's penalty homotopy for MIOCPs).
        """
        dom = self.Om[:, 1:] - self.Om[:, :-1] if self.N > 1 else ca.MX(0)
        reg = self.problem.regularisation * ca.sumsqr(dom)
        if self.fixed or not self.problem.mixing_penalty > 0:
            return reg
        return reg + self.problem.mixing_penalty * ca.sum1(ca.sum2(self.W * (1.0 - self.W)))

    def _control_vars(self) -> list:
        return [ca.vec(self.Om), *[ca.vec(v) for v in self._wvars], *[ca.vec(v) for v in self._tvars]]

    def _control_bounds(self) -> tuple[list, list]:
        lb, ub = [np.full(self.N, -1.0)], [np.full(self.N, 1.0)]
        if not self.fixed:
            lb.append(np.zeros(self.M * self.N))
            ub.append(np.full(self.M * self.N, np.inf))  # no upper bound: implied by sum = 1, w >= 0
        if self.switching_times:
            lb.append(np.array([stage_lower_bound(self.problem, s) for s in self.stages]))
            ub.append(np.full(len(self.stages), np.inf))
        return lb, ub

    def _finish(self, state_vars: list, energy, lbx: list, ubx: list) -> None:
        """The NLP dict, its bounds and the evaluation functions, from the state variables and the energy [J]."""
        reg = self._regularisation()
        X = ca.vertcat(*state_vars, *self._control_vars())
        self.n_state_vars = int(sum(v.numel() for v in state_vars))
        self.nlp = {"x": X, "f": energy + reg, "g": ca.vertcat(*self._g)}
        self.lbg = np.concatenate(self._lbg)
        self.ubg = np.concatenate(self._ubg)
        self._gname = np.array(self._names, dtype=object)
        clb, cub = self._control_bounds()
        self.lbx = np.concatenate([*lbx, *clb])
        self.ubx = np.concatenate([*ubx, *cub])
        self._fun_energy = ca.Function("energy", [X], [energy, reg])
        self._fun_grid = ca.Function("grid", [X], [self.Hslot])
        self._fun_g = ca.Function("g", [X], [self.nlp["g"]])

    def _build(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    # -- initial guess ----------------------------------------------------------------
    def slot_lengths_of(self, stage_durations: np.ndarray | None) -> np.ndarray | None:
        """Slot lengths [s] of given stage durations (None without switching times or durations).

        Parameters
        ----------
        stage_durations : numpy.ndarray or None
            Stage durations [s], or None.

        Returns
        -------
        numpy.ndarray or None
            Slot lengths [s], shape (N,), or None.
        """
        if not (self.switching_times and stage_durations is not None):
            return None
        h = np.zeros(self.N)
        for T_j, (_, slots) in zip(stage_durations, self.stages, strict=True):
            h[slots] = T_j / len(slots)
        return h

    def _control_guess(self, omega_ref: np.ndarray, weights: np.ndarray | None,
                       stage_durations: np.ndarray | None) -> list[np.ndarray]:
        parts = [np.clip(np.asarray(omega_ref, float) / self.n_max, -1, 1)]
        if not self.fixed:
            w = np.full((self.N, self.M), 1.0 / self.M) if weights is None else np.asarray(weights, float)
            parts.append(w.T.ravel(order="F"))
        if self.switching_times:
            T = np.array([self.problem.slot * len(s_[1]) for s_ in self.stages]) if stage_durations is None \
                else stage_durations
            parts.append(T)
        return parts

    def guess(self, t: np.ndarray, x: np.ndarray, omega_ref: np.ndarray, weights: np.ndarray | None = None,
              stage_durations: np.ndarray | None = None) -> np.ndarray:
        """Initial primal vector from a trajectory ``x(t)`` (SI, model order) and controls.

        Parameters
        ----------
        t : numpy.ndarray
            Times of the trajectory [s].
        x : numpy.ndarray
            States along it (SI, model order), one row per time.
        omega_ref : numpy.ndarray
            Shaft-speed reference per slot [rad/s].
        weights : numpy.ndarray, optional
            Mode weights per slot, shape (N, M) (relaxed problem; default from the fixed modes).
        stage_durations : numpy.ndarray, optional
            Stage durations [s] (fixed-mode problem with switching times).

        Returns
        -------
        numpy.ndarray
            The primal vector.
        """
        raise NotImplementedError  # pragma: no cover - abstract

    # -- solve ---------------------------------------------------------------------------
    def solver(self, *, hessian: str | None = None, max_iter: int | None = None,
               print_level: int = 0) -> ca.Function:
        """The IPOPT solver of this NLP.

        Parameters
        ----------
        hessian : str, optional
            ``"limited-memory"`` or ``"exact"`` (default: the problem's).
        max_iter : int, optional
            IPOPT iteration limit (default: the problem's).
        print_level : int, optional
            IPOPT print level.

        Returns
        -------
        casadi.Function
            The ``casadi.nlpsol`` IPOPT solver.
        """
        hess = hessian or self.problem.hessian
        opts = {
            "ipopt.print_level": print_level,
            "ipopt.max_iter": max_iter or self.problem.max_iter,
            "ipopt.tol": 1e-6,
            "ipopt.acceptable_tol": 1e-4,
            "ipopt.acceptable_iter": 10,
            # measured on the 10 s comparison cycle: the relaxed problem converges with the adaptive
            # barrier update from the (inconsistent) thesis warm start, not with the monotone one; the
            # fixed-mode problems start from consistent simulated / solved trajectories and converge
            # with the monotone update (the adaptive one let mu grow to 1e2 and diverged)
            "ipopt.mu_init": 1e-2 if not self.fixed else (1e-3 if self.switching_times else 0.1),
            "ipopt.mu_strategy": "adaptive" if not self.fixed else "monotone",
            # the adaptive update drove mu to ~5 and stalled on the asymmetric cycle; capped it converges
            "ipopt.mu_max": 0.1,
            "ipopt.hessian_approximation": hess,
            "ipopt.linear_solver": "mumps",
            "ipopt.bound_push": 1e-6,
            "ipopt.bound_frac": 1e-6,
            "ipopt.sb": "yes",
            "print_time": False,
            "expand": self.expand,
        }
        if hess == "limited-memory":
            opts["ipopt.limited_memory_max_history"] = 20
        if print_level >= 5:
            opts["ipopt.print_frequency_iter"] = 10
        opts.update({f"ipopt.{k}": v for k, v in self.ipopt_options.items()})
        return ca.nlpsol("ocp", "ipopt", self.nlp, opts)

    def solve(self, x_init: np.ndarray, *, hessian: str | None = None, max_iter: int | None = None,
              print_level: int = 0, lam_g0=None, lam_x0=None) -> NlpResult:
        """Solve from ``x_init``; returns an :class:`NlpResult`.

        Parameters
        ----------
        x_init : numpy.ndarray
            Initial primal vector (:meth:`guess`).
        hessian : str, optional
            ``"limited-memory"`` or ``"exact"`` (default: the problem's).
        max_iter : int, optional
            IPOPT iteration limit (default: the problem's).
        print_level : int, optional
            IPOPT print level.
        lam_g0 : numpy.ndarray, optional
            Initial constraint multipliers (warm start).
        lam_x0 : numpy.ndarray, optional
            Initial bound multipliers (warm start).

        Returns
        -------
        NlpResult
            The solution, with the IPOPT status and timings.
        """
        S = self.solver(hessian=hessian, max_iter=max_iter, print_level=print_level)
        x_init = np.clip(x_init, self.lbx, self.ubx)
        kw = {}
        if lam_g0 is not None:
            kw["lam_g0"] = lam_g0
        if lam_x0 is not None:
            kw["lam_x0"] = lam_x0
        t0 = time.perf_counter()
        with watch_interrupts() as watch:  # IPOPT takes a Ctrl-C for a failed iteration and stops quietly
            try:
                r = S(x0=x_init, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg, **kw)
            except RuntimeError:
                raise_if_interrupted(watch)
                raise
        raise_if_interrupted(watch)
        wall = time.perf_counter() - t0
        return self.unpack(np.asarray(r["x"]).ravel(), S.stats(), wall, np.asarray(r["lam_g"]).ravel(),
                           np.asarray(r["lam_x"]).ravel())

    # -- results ---------------------------------------------------------------------------
    def _unpack_controls(self, xopt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Weights (N, M) and speed reference [rad/s] (N,) of a primal vector."""
        N, M = self.N, self.M
        off = self.n_state_vars
        om = xopt[off:off + N] * self.n_max
        off += N
        if self.fixed:
            w = np.zeros((N, M))
            w[np.arange(N), self.fixed_modes] = 1.0
        else:
            w = xopt[off:off + M * N].reshape((M, N), order="F").T
        return w, om

    def _violations(self, xopt: np.ndarray) -> dict:
        """Largest violation per constraint group, and of the variable bounds."""
        g = np.asarray(self._fun_g(xopt)).ravel()
        viol = {}
        gv = np.maximum(self.lbg - g, 0) + np.maximum(g - self.ubg, 0)
        for name in dict.fromkeys(self._gname):
            viol[name] = float(np.max(gv[self._gname == name], initial=0.0))
        xv = np.maximum(self.lbx - xopt, 0) + np.maximum(xopt - self.ubx, 0)
        viol["bounds"] = float(np.max(xv, initial=0.0))
        return viol

    def _result(self, xopt, stats, wall, lam_g, lam_x, t, xs, e_exact) -> NlpResult:
        w, om = self._unpack_controls(xopt)
        e, reg = (float(v) for v in self._fun_energy(xopt))
        h = np.asarray(self._fun_grid(xopt)).ravel()
        status = stats.get("return_status", "?")
        ok = bool(stats.get("success", False)) or status in ("Solved_To_Acceptable_Level",)
        return NlpResult(ok, status, e, e_exact, reg, w, om, h, t, xs, int(stats.get("iter_count", 0)), wall,
                         self.build_wall, self._violations(xopt), xopt, lam_g, lam_x)

    def unpack(self, xopt: np.ndarray, stats: dict, wall: float, lam_g=None, lam_x=None) -> NlpResult:
        """Split a primal vector into a :class:`NlpResult`.

        Parameters
        ----------
        xopt : numpy.ndarray
            Primal solution vector.
        stats : dict
            IPOPT statistics (``solver.stats()``).
        wall : float
            Solve wall time [s].
        lam_g : numpy.ndarray, optional
            Constraint multipliers.
        lam_x : numpy.ndarray, optional
            Bound multipliers.
        """
        raise NotImplementedError  # pragma: no cover - abstract

    def _most_binding(self, res: NlpResult) -> str | None:
        """The state bound with the largest multiplier, as a sentence (transcription-specific)."""
        return None

    def _largest_defect(self, res: NlpResult) -> str | None:
        """``"<state> at t = ... s"`` of the largest dynamics defect (transcription-specific; None: unknown)."""
        return None

    def worst_violation(self, res: NlpResult) -> str:
        """A sentence naming the constraint violated most at ``res`` (for infeasible problems).

        Parameters
        ----------
        res : NlpResult
            A (failed) solution.

        Returns
        -------
        str
            Up to three constraints with their violations, or a note that none stands out.
        """
        msgs = []
        x = res.x
        for tp in self.path.targets:
            t = tp.target
            i = int(np.argmin(np.abs(res.t - t.time)))
            reached = float(self.path.values((tp.signal,), x[i])[0, 0])
            err = abs(reached - t.position)
            if err > t.tolerance * 1.01:
                msgs.append((err / t.tolerance, f"target {t.cylinder} = {t.position * 1e3:g} mm at {t.time:g} s "
                             f"(reached {reached * 1e3:.1f} mm, tolerance {t.tolerance * 1e3:g} mm)"))
        worst_dyn = res.violation.get("dynamics", 0.0)
        if worst_dyn > 1e-4:
            where = self._largest_defect(res)
            msgs.append((worst_dyn, f"model dynamics (defect {worst_dyn:.2g} in scaled states"
                         + (f", largest in {where}" if where else "") + ")"))
        for n in self.pressure_nodes:
            p = x[:, self.model.state(f"{n}.p")]
            if p.max() > self.p_max * 1.001:
                msgs.append((p.max() / self.p_max, f"pressure {n} <= {self.p_max / 1e5:g} bar (max "
                             f"{p.max() / 1e5:.1f} bar)"))
        binding = self._most_binding(res)
        if binding:
            msgs.append((0.5, binding))
        if not msgs:
            return "no single constraint stands out (solver failure)"
        msgs.sort(key=lambda m: -m[0])
        return "; ".join(m[1] for m in msgs[:3])

    def _binding_sentence(self, idx: int, state: int, time_: float, res: NlpResult) -> str:
        """``most binding: target/bound <state> <side> <value> <unit> at t = ...`` of primal index ``idx``
        (state index ``state`` in optimiser-model order, at time ``time_`` [s]); for the ``_most_binding`` hooks."""
        z = res.primal[idx]
        side = "upper" if abs(z - self.ubx[idx]) < abs(z - self.lbx[idx]) else "lower"
        bound = (self.ubx if side == "upper" else self.lbx)[idx] * self.nom[state]
        name = self.model.state_names[state]
        unit = self.model.units.get(name, "")
        if name.endswith(".p"):
            bound, unit = bound / 1e5, "bar"
        what = "target" if name in {tp.signal for tp in self.path.targets} else "bound"
        return f"most binding: {what} {name} {side} {bound:.4g} {unit} at t = {time_:.3f} s"
