"""Direct multiple shooting of the switching OCP on the mode-convexified quasi-static model.

One shooting interval per slot: from the node state ``z_{i-1}`` (``z_0`` the initial state) the
convexified dynamics ``zdot = sum_m w[i, m] f(z, u_m(omega_ref[i]), p)`` (the same ``f`` and modes
as the collocation, :class:`~iehec_ocp.ocp.models.ConvexifiedModel`) are integrated over the slot
length ``h_i`` (time-scaled to ``[0, 1]``, so that switching times are a parameter of the
integrator) and the end state must equal the next node, ``z_i``.  The integrator is CVODES (BDF,
forward sensitivities for the NLP's Jacobian; the line nodes are stiff, ~2e4 1/s) or a fixed-step
RK4 (explicit: stable only below a step of ~75 us, 1400 steps per slot; measured by
``benchmarks/bench_ocp.py --shooting``).

Constraints: pressures, piston speeds, the shaft speed and the targets at the shooting nodes
(state bounds, or rows on output expressions for the crane); segment lengths, dwell times and one
mode per slot as in the collocation.  Objective: the IEHEC electric energy with the 0.90 / 0.86 rule
(spec section 1) as a smooth quadrature, ``P_el = P_h (a + b) / 2 + (a - b) / 2 sqrt(P_h^2 +
eps^2)`` with ``a = 1 / eta_pump``, ``b = eta_regen``: it exceeds the exact rule by at most ``(a - b)
eps / 2`` (0.13 W at ``eps = 1 W``, 0.08 J over 0.6 s, 1.3 J over 10 s).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from iehec_ocp.model.system import SystemModel
from iehec_ocp.ocp.modes import Mode
from iehec_ocp.ocp.nlp import TranscribedNlp
from iehec_ocp.ocp.nlp_result import NlpResult
from iehec_ocp.ocp.problem import OcpProblem

__all__ = ["MultipleShooting", "ShootingNlp", "INTEGRATORS"]

#: Integrators of :class:`MultipleShooting`.
INTEGRATORS = ("cvodes", "rk4")


@dataclass(frozen=True)
class MultipleShooting:
    """Direct multiple shooting, one interval per slot.

    Parameters
    ----------
    integrator : {"cvodes", "rk4"}
        CVODES (BDF, error-controlled, forward sensitivities) or fixed-step RK4.
    rk4_steps : int
        RK4 steps per 100 ms slot.  The circuit is stiff (eigenvalues to ~3e4 1/s): measured on the
        tiny problem's first slots against CVODES at 1e-9, RK4 is unstable up to 1300 steps per
        slot (77 us), and the largest end-state error (scaled states) is 0.037 at 1400, 3e-4 at
        3000, 6e-6 at 6000 steps.
    abstol, reltol : float
        CVODES tolerances (on the scaled states, which are of order 1).  Measured on the tiny
        problem: at 1e-6 the node defects stay at ~1e-4 (the adaptive step makes the end state a
        rough function of its inputs at the tolerance level) and IPOPT never converges; at 1e-8 the
        relaxation converges in 13 iterations from the collocation optimum.
    eps : float
        Smoothing of the 0.90 / 0.86 rule [W].
    output_points : int
        Trajectory points per slot in the result (for warm starts and reports).
    ipopt : tuple of (name, value)
        Extra IPOPT options.  Default: "acceptable" at an overall error of 1e-2 with the defects
        below 1e-5 (the dual infeasibility stays at ~1e-3, the integrator's noise in the
        sensitivities, while the objective has settled to 1e-6).
    """

    integrator: str = "cvodes"
    rk4_steps: int = 3000
    abstol: float = 1e-8
    reltol: float = 1e-8
    eps: float = 1.0
    output_points: int = 4
    ipopt: tuple[tuple[str, float], ...] = (("acceptable_tol", 1e-2), ("acceptable_constr_viol_tol", 1e-5),
                                            ("acceptable_iter", 5))
    name = "shooting"

    def __post_init__(self):
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator {self.integrator!r}; allowed: {list(INTEGRATORS)}")

    def build(self, model: SystemModel, problem: OcpProblem, modes: tuple[Mode, ...], params: np.ndarray,
              x0: np.ndarray, *, fixed_modes=None, switching_times: bool = True) -> ShootingNlp:
        """The multiple-shooting NLP (see :class:`~iehec_ocp.ocp.nlp.TranscribedNlp`).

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
        ShootingNlp
            The multiple-shooting NLP, ready to solve.
        """
        return ShootingNlp(model, problem, modes, params, x0, fixed_modes=fixed_modes,
                           switching_times=switching_times, settings=self)

    def describe(self) -> str:
        """Short description for the log.

        Returns
        -------
        str
            E.g. ``"multiple shooting (CVODES, tol 1e-08), one interval per slot"``.
        """
        how = f"RK4, {self.rk4_steps} steps/slot" if self.integrator == "rk4" else \
            f"CVODES, tol {self.reltol:g}"
        return f"multiple shooting ({how}), one interval per slot"


class ShootingNlp(TranscribedNlp):
    """The multiple-shooting NLP of one problem (relaxed or fixed-mode).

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
    settings : MultipleShooting, optional
        Integrator and its settings.
    """

    expand = False  # integrator calls (or an RK4 loop) in the graph

    def __init__(self, model: SystemModel, problem: OcpProblem, modes: tuple[Mode, ...], params: np.ndarray,
                 x0: np.ndarray, *, fixed_modes=None, switching_times: bool = True,
                 settings: MultipleShooting = MultipleShooting()):
        self.settings = settings
        super().__init__(model, problem, modes, params, x0, fixed_modes=fixed_modes,
                         switching_times=switching_times)
        self.ipopt_options.update(dict(settings.ipopt))

    # -- the slot integrator -------------------------------------------------------
    def _dae(self, exact: bool) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
        """States, parameters ``[w; om; h]``, time-scaled ODE and the electric power [kW] on ``[0, 1]``."""
        nx, M = self.model.nx, self.M
        z, p = ca.SX.sym("z", nx), ca.SX.sym("p", M + 2)
        w, om, h = p[:M], p[M], p[M + 1]
        ph = self.dynamics.Ph(z)  # kW
        a, b = 1.0 / self.eta[0], self.eta[1]
        if exact:
            pel = ca.fmax(ph * a, ph * b)
        else:  # smooth 0.90 / 0.86 rule: above the exact one by at most (a - b) eps / 2
            eps = self.settings.eps / 1e3
            pel = ph * (a + b) / 2 + (a - b) / 2 * ca.sqrt(ph ** 2 + eps ** 2)
        return z, p, h * self.dynamics.G(z, w, om), h * pel

    def slot_integrator(self, n_out: int = 1, exact: bool = False) -> ca.Function:
        """``F(z0, p) -> (zf, qf)``: one slot integrated, ``p = [w; omega_ref / n_max; h]``.

        ``zf`` holds the states (nx, n_out) and ``qf`` the cumulative energy [kJ] (1, n_out) at ``n_out`` equidistant
        points of the slot.

        Parameters
        ----------
        n_out : int, optional
            Number of output points.
        exact : bool, optional
            Integrate the exact 0.90 / 0.86 rule (else the smoothed one).

        Returns
        -------
        casadi.Function
            The integrator.
        """
        z, p, ode, quad = self._dae(exact)
        grid = [k / n_out for k in range(1, n_out + 1)]
        st = self.settings
        if st.integrator == "cvodes":
            # measured on one slot of the tiny problem: without the second-order correction of the
            # augmented (sensitivity) system Jacobian the NLP Jacobian is 2.6x cheaper, the same to 1e-8
            opts = {"abstol": st.abstol, "reltol": st.reltol, "max_num_steps": 100000,
                    "disable_internal_warnings": True, "second_order_correction": False}
            F = ca.integrator("slot", "cvodes", {"x": z, "p": p, "ode": ode, "quad": quad}, 0.0, grid, opts)
            z0, pp = ca.MX.sym("z0", z.numel()), ca.MX.sym("p", p.numel())
            out = F(x0=z0, p=pp)
            return ca.Function("slot", [z0, pp], [out["xf"], out["qf"]])
        return self._rk4(z, p, ode, quad, n_out)

    def _rk4(self, z, p, ode, quad, n_out: int) -> ca.Function:
        """Fixed-step RK4 of the augmented state ``[z; q]`` over ``[0, 1]``."""
        steps = int(np.ceil(self.settings.rk4_steps / n_out)) * n_out
        dt = 1.0 / steps
        y = ca.SX.sym("y", z.numel() + 1)
        f = ca.Function("f", [z, p], [ca.vertcat(ode, quad)])
        rhs = ca.Function("rhs", [y, p], [f(y[:-1], p)])
        k1 = rhs(y, p)
        k2 = rhs(y + dt / 2 * k1, p)
        k3 = rhs(y + dt / 2 * k2, p)
        k4 = rhs(y + dt * k3, p)
        step = ca.Function("rk4_step", [y, p], [y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
        loop = step.mapaccum("rk4", steps)
        z0, pp = ca.MX.sym("z0", z.numel()), ca.MX.sym("p", p.numel())
        Y = loop(ca.vertcat(z0, 0), ca.repmat(pp, 1, steps))
        pick = Y[:, [(k + 1) * steps // n_out - 1 for k in range(n_out)]]
        return ca.Function("slot", [z0, pp], [pick[:-1, :], pick[-1, :]])

    # -- the NLP -----------------------------------------------------------------------
    def _build(self) -> None:
        nx, N = self.model.nx, self.N
        self.Z = ca.MX.sym("Z", nx, N)  # node states at the slot ends (scaled)
        self._F = self.slot_integrator()
        Fm = self._F.map(N, "thread", 2)
        start = ca.horzcat(ca.DM(self.x0 / self.nom), self.Z[:, :-1])
        zf, qf = Fm(start, ca.vertcat(self.W, self.Om, self.Hslot))
        self._add_rows(zf - self.Z, 0.0, 0.0, "dynamics")
        self._control_rows()
        self._output_rows()
        lbz, ubz = (b.copy() for b in self.path.slot_bounds(N))  # node i ends slot i
        for tp in self.path.targets:
            if tp.state is not None:
                t, k, col = tp.target, tp.state, tp.boundary - 1
                lbz[k, col] = max(lbz[k, col], t.position - t.tolerance)
                ubz[k, col] = min(ubz[k, col], t.position + t.tolerance)
        lbz /= self.nom[:, None]
        ubz /= self.nom[:, None]
        self._finish([ca.vec(self.Z)], 1e3 * ca.sum2(qf), [lbz.ravel(order="F")], [ubz.ravel(order="F")])

    def _output_rows(self) -> None:
        """Bounds on output signals at the nodes (the crane's piston speeds, positions at targets)."""
        path = self.path
        if path.output_names:
            self._add_rows(path.outputs.map(self.N)(self.Z),
                           np.repeat(path.output_lower[:, None], self.N, 1).ravel(order="F"),
                           np.repeat(path.output_upper[:, None], self.N, 1).ravel(order="F"), "piston speed")
        if path.limit_names:
            self._add_rows(path.limits.map(self.N)(self.Z), -np.inf,
                           np.repeat(path.limit_upper[:, None], self.N, 1).ravel(order="F"), "tip speed")
        for tp in path.output_targets:
            t = tp.target
            self._add_rows(path.function((tp.signal,))(self.Z[:, tp.boundary - 1]), t.position - t.tolerance,
                           t.position + t.tolerance, "target")

    # -- initial guess -------------------------------------------------------------------
    def guess(self, t: np.ndarray, x: np.ndarray, omega_ref: np.ndarray, weights: np.ndarray | None = None,
              stage_durations: np.ndarray | None = None) -> np.ndarray:
        """Initial primal vector from a trajectory ``x(t)`` (SI, model order) and controls.

        The node states at the slot ends.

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
        h = self.slot_lengths_of(stage_durations)
        h = np.full(self.N, self.problem.slot) if h is None else h
        tb = np.cumsum(h)
        zb = np.column_stack([np.interp(tb, t, x[:, k]) for k in range(self.model.nx)]) / self.nom
        return np.concatenate([zb.T.ravel(order="F"), *self._control_guess(omega_ref, weights, stage_durations)])

    # -- results ---------------------------------------------------------------------------
    def _trajectory_function(self) -> ca.Function:
        fn = self.__dict__.get("_traj")
        if fn is None:
            fn = self.__dict__["_traj"] = self.slot_integrator(self.settings.output_points, exact=True)
        return fn

    def unpack(self, xopt: np.ndarray, stats: dict, wall: float, lam_g=None, lam_x=None) -> NlpResult:
        """Split a primal vector into a :class:`~iehec_ocp.ocp.nlp_result.NlpResult`.

        The trajectory is each slot integrated from its node (``output_points`` per slot), with the exact rule's energy.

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

        Returns
        -------
        NlpResult
            Energies, controls, slot lengths and the integrated trajectory.
        """
        nx, N, n = self.model.nx, self.N, self.settings.output_points
        Z = xopt[:nx * N].reshape((nx, N), order="F")
        w, om = self._unpack_controls(xopt)
        h = np.asarray(self._fun_grid(xopt)).ravel()
        start = np.column_stack([self.x0 / self.nom, Z[:, :-1]])
        P = np.vstack([w.T, om[None, :] / self.n_max, h[None, :]])
        zs, qs = self._trajectory_function().map(N)(start, P)
        zs, qs = np.asarray(zs), np.asarray(qs)
        t0 = np.concatenate([[0.0], np.cumsum(h)[:-1]])
        frac = np.arange(1, n + 1) / n
        t = np.concatenate([[0.0], (t0[:, None] + h[:, None] * frac[None, :]).ravel()])
        xs = np.vstack([self.x0[None, :], (zs.T * self.nom)])
        e_exact = float(1e3 * np.sum(qs.reshape(N, n)[:, -1]))  # qf is cumulative within each slot
        return self._result(xopt, stats, wall, lam_g, lam_x, t, xs, e_exact)

    def _most_binding(self, res: NlpResult) -> str | None:
        if res.dual_x is None or res.primal is None:
            return None
        nx, N = self.model.nx, self.N
        lam = np.abs(res.dual_x[: nx * N])
        if not lam.size or lam.max() <= 0:
            return None
        idx = int(np.argmax(lam))
        k, st = divmod(idx, nx)
        return self._binding_sentence(idx, st, float(np.sum(res.slot_lengths[:k + 1])), res)
