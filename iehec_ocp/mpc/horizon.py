"""The short-horizon problem of the receding-horizon controller, on the reduced model.

Stage ``i = 0..N-1`` (one slot of length ``h`` each).  State: the piston positions ``x``, the charge
circuit's stored oil ``c`` (a fraction of its resting volume), the previous slot's mode weights ``w_prev``
(for the switch cost) and mean speeds ``d_prev`` (for the speed regularisation), so that every term
couples one stage only.  Controls: the relaxed mode weights ``w`` (``none`` first, then one mode per
cylinder, SOS1: ``sum w = 1``, ``w >= 0``), each cylinder's mean speed ``d_k = w_k v_k`` over the slot
(``v_k`` its speed while connected), the epigraph slacks ``e_k`` of its electric power [kW], the slacks
``s_m >= |w_m - w_prev,m|`` of the switch cost and ``sigma`` of the charge reserve.  Partial outer
convexification of the reduced model (:mod:`~iehec_ocp.mpc.reduced`):

* ``x_k+ = x_k + h d_k`` (a mode moves only its own cylinder, Eq. 3.2 in quasi-steady form);
* ``c+ = c + h (S(c) - sum_k w_k q_k(d_k / w_k)) / V_rest``: the boost pump minus the charge relief
  (Eq. 3.9) against the differential flow the connected cylinder draws through the PO check valves;
* ``e_k >= w_k P_k(d_k / w_k) / eta_pump``, ``e_k >= w_k P_k(d_k / w_k) eta_regen``: the exact 0.90 / 0.86
  rule (``w max(a, b) = max(w a, w b)`` for ``w >= 0``) on the perspective of ``P_k``, convex where ``P_k``
  is (the relaxed problem is a convex program up to the splines' slight bends at the quadrant corners);
* ``v_min,k w_k <= d_k <= v_max,k w_k``: the piston speed limit, ``n_max`` and every main pressure in
  ``[p_min, p_max]`` (the reliefs closed, no cavitation), the bounds of the offline problem mapped to
  speeds while connected; ``c + sigma >= c_min``: the accumulator keeps a reserve, else the charge
  pressure and with it the suction line collapse (the cavitation bound of a longer motion).

Objective [kJ internally, reported in J]: ``h sum e`` (energy) ``+ q h sum |x - r|^2`` (tracking of the
reference positions ``r``, the commands integrated) ``+ q_N |x_N - r_N|^2 + c_sw / 2 sum s`` (a switch
costs ``c_sw``) ``+ rho sum sigma`` plus a small speed regularisation.  One SX graph in the stage order
``x_0, u_0, x_1, ..., x_N`` with the gap-closing rows ``x_{i+1} - F(x_i, u_i)`` first in each stage: the
structure fatrop exploits (``structure_detection = "manual"``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from iehec_ocp.mpc.reduced import ReducedModel
from iehec_ocp.mpc.weights import HorizonWeights

__all__ = ["HorizonWeights", "HorizonNlp", "HorizonSolution", "SOLVERS", "TOL", "FEASIBLE_TOL"]

#: Convergence tolerance (objective in kJ).  Measured on an operator trace (75 steps, fatrop): at 1e-6
#: 17 solves end at the iteration limit, crawling under inertia corrections where the B-splines of the
#: power maps bend slightly concave (Stribeck region, quadrant corners); at 1e-5 none (median 22, max 41).
#: On the 30 s operator trace ``operator_0_0`` (300 steps, compiled): 1e-4 takes a median of 14.7 ms per
#: step instead of 23.6 ms (p95 41 against 53 ms) for +1 % energy and +0.2 mm RMS tracking error.
TOL = 1e-4
#: Largest constraint violation of an iterate accepted at the iteration limit (positions in m, weights, the
#: charge as a fraction of its resting oil, powers in kW): 1e-6 m of position, 1e-6 of a slot.
FEASIBLE_TOL = 1e-6
#: Regularisation of the perspective ``(w + eps) P(d / (w + eps))`` at ``w = 0`` (a mode not used).
_EPS = 1e-3
#: Cost of a charge-reserve violation [kJ per unit of the resting volume]: an exact penalty.
_RESERVE_COST = 100.0

#: The solvers :meth:`HorizonNlp.solver` builds: ``fatrop`` (structure-exploiting interior point, the
#: default) and ``ipopt`` (the same NLP, general sparse).
SOLVERS = ("fatrop", "ipopt")


@dataclass
class HorizonSolution:
    """The solution of one short-horizon problem.

    Attributes
    ----------
    success : bool
    status : str
    weights : ndarray (N, M)
        Relaxed mode weights per slot.
    speeds : ndarray (N, n_cyl)
        Piston speed of each cylinder while connected [m/s].
    positions : ndarray (N + 1, n_cyl)
        Predicted positions [m].
    charge : ndarray (N + 1,)
        Predicted stored charge oil [fraction of the resting volume].
    objective, energy : float
        Objective and predicted electric energy over the horizon [J].
    iterations : int
    wall : float
        Solve time [s].
    primal : ndarray
        For the warm start.
    violation : float
        Largest violation of a constraint or bound at ``primal`` (scaled units of the NLP).
    """

    success: bool
    status: str
    weights: np.ndarray
    speeds: np.ndarray
    positions: np.ndarray
    charge: np.ndarray
    objective: float
    energy: float
    iterations: int
    wall: float
    primal: np.ndarray
    violation: float = 0.0

    @property
    def feasible(self) -> bool:
        """Whether the iterate satisfies every constraint to :data:`FEASIBLE_TOL`.

        Also when the solver stopped at its iteration limit: a suboptimal but admissible plan, as a
        real-time iteration's.
        """
        return bool(np.isfinite(self.violation) and self.violation <= FEASIBLE_TOL and np.all(np.isfinite(self.primal)))


class HorizonNlp:
    """The short-horizon NLP of one reduced model (see the module docstring).

    Parameters
    ----------
    model : ReducedModel
        The controller model.
    n_slots : int
        ``N``.
    slot : float
        ``h`` [s].
    weights : HorizonWeights
        Objective weights (default :class:`HorizonWeights`).
    fixed_first : bool
        The first slot's weights are parameters (equality rows ``w_0 = p_w``, the last ``M`` entries of the
        parameter vector): the problem after rounding the first slot, the rest relaxed.  The variables
        are those of the relaxed problem, so either warm-starts the other.
    """

    def __init__(self, model: ReducedModel, n_slots: int, slot: float, weights: HorizonWeights | None = None, *,
                 fixed_first: bool = False):
        self.model, self.N, self.h = model, int(n_slots), float(slot)
        self.fixed_first = bool(fixed_first)
        self.weights = weights or HorizonWeights()
        self.nc = len(model.maps)
        self.M = self.nc + 1
        nc, M = self.nc, self.M
        # stage state: positions, charge, previous weights, previous mean speeds, previous shaft speed
        self.ix = {"x": slice(0, nc), "c": nc, "w": slice(nc + 1, nc + 1 + M), "d": slice(nc + 1 + M, 2 * nc + 1 + M),
                   "om": 2 * nc + 1 + M}
        self.nxs = 2 * nc + 2 + M
        # stage controls: weights, mean speeds, power epigraphs, switch slacks, reserve slack, shaft speed
        self.iu = {"w": slice(0, M), "d": slice(M, M + nc), "e": slice(M + nc, M + 2 * nc),
                   "s": slice(M + 2 * nc, 2 * M + 2 * nc), "sigma": 2 * M + 2 * nc, "om": 2 * M + 2 * nc + 1}
        self.nus = 2 * M + 2 * nc + 2
        self.stride = self.nxs + self.nus
        self.L = model.n_levels
        self.nq = nc * self.L + 2 * nc  # the load schedule: level weights, speed bounds while connected
        self._build()
        self._solvers: dict = {}

    # -- construction ---------------------------------------------------------------
    def _stage_functions(self):
        """``F(x, u, q) -> x+``, the path constraints ``g(x, u, q)`` and the stage cost ``l(x, u, r, q)`` [kJ];
        ``q`` the load schedule (:meth:`~iehec_ocp.mpc.reduced.ReducedModel.schedule`), held over the horizon."""
        nc, h, W, m, ix, iu, L = self.nc, self.h, self.weights, self.model, self.ix, self.iu, self.L
        x = ca.SX.sym("x", self.nxs)
        u = ca.SX.sym("u", self.nus)
        r = ca.SX.sym("r", nc)
        q = ca.SX.sym("q", self.nq)
        lam = [q[k * L:(k + 1) * L] for k in range(nc)]
        vlo, vhi = q[nc * L:nc * L + nc], q[nc * L + nc:]
        w, d, e, s, sigma, om = u[iu["w"]], u[iu["d"]], u[iu["e"]], u[iu["s"]], u[iu["sigma"]], u[iu["om"]]
        c = x[ix["c"]]
        g = [ca.sum1(w) - 1.0]
        draw = 0
        spread = (om - x[ix["om"]]) ** 2  # the shaft speed's change from the last slot [(omega / n_max)^2]
        for k in range(nc):
            g += [d[k] - vlo[k] * w[k + 1], vhi[k] * w[k + 1] - d[k]]  # v_min <= v_k <= v_max while connected
        for k in range(nc):
            wk = w[k + 1] + _EPS
            pk = wk * m.power(k, d[k] / wk, lam[k]) / 1e3  # perspective w P(d / w) [kW]: convex if P is
            g += [e[k] - pk / m.eta_pump, e[k] - pk * m.eta_regen]
            draw += wk * m.charge_draw(k, d[k] / wk, lam[k])  # w q_k(v) [m^3/s]
            spread += wk * (m.omega(k, d[k] / wk, lam[k]) / m.n_max - om) ** 2  # each connected mode's speed off it
        g += [s - (w - x[ix["w"]]), s + (w - x[ix["w"]])]
        g += [c + sigma - m.charge.reserve]
        c_next = c + h * (m.charge.supply(c) - draw / m.charge.v_rest)  # Eq. 3.9, explicit Euler (h / tau ~ 0.4)
        nxt = ca.vertcat(x[ix["x"]] + h * d, c_next, w, d, om)
        cost = h * ca.sum1(e) + _RESERVE_COST * sigma + 1e-3 * (
            W.tracking * h * ca.sumsqr(nxt[ix["x"]] - r) + 0.5 * W.switch * ca.sum1(s)
            + W.speed_regularisation * ca.sumsqr(d - x[ix["d"]]) + W.shaft * m.n_max**2 * spread)
        return (ca.Function("F", [x, u, q], [nxt]), ca.Function("g", [x, u, q], [ca.vertcat(*g)]),
                ca.Function("l", [x, u, r, q], [cost]))

    def _build(self) -> None:
        N, nc, M = self.N, self.nc, self.M
        F, g, l = self._stage_functions()
        X = [ca.SX.sym(f"X{i}", self.nxs) for i in range(N + 1)]
        U = [ca.SX.sym(f"U{i}", self.nus) for i in range(N)]
        n_fix = M if self.fixed_first else 0
        # x0, references at the slot ends, the load schedule, the fixed first weights
        P = ca.SX.sym("P", self.nxs + N * nc + self.nq + n_fix)
        R = ca.reshape(P[self.nxs:self.nxs + N * nc], nc, N)
        Q = P[self.nxs + N * nc:self.nxs + N * nc + self.nq]
        self.ng_path = int(g.size1_out(0))
        gs, lbg, ubg, eq = [], [], [], []

        def rows(expr, lo, hi, equal):
            gs.append(expr)
            lbg.append(np.broadcast_to(lo, (expr.numel(),)))
            ubg.append(np.broadcast_to(hi, (expr.numel(),)))
            eq.extend([equal] * expr.numel())

        J = 0
        for i in range(N):
            rows(X[i + 1] - F(X[i], U[i], Q), 0.0, 0.0, True)  # gap closing first, then the stage's path rows
            if i == 0:  # the initial state (and the fixed first weights): path rows of stage 0
                rows(X[0] - P[: self.nxs], 0.0, 0.0, True)
                if n_fix:
                    rows(U[0][self.iu["w"]] - P[self.nxs + N * nc + self.nq:], 0.0, 0.0, True)
            gi = g(X[i], U[i], Q)
            rows(gi[0], 0.0, 0.0, True)
            rows(gi[1:], 0.0, np.inf, False)
            J += l(X[i], U[i], R[:, i], Q)
        J += 1e-3 * self.weights.terminal * ca.sumsqr(X[N][self.ix["x"]] - R[:, N - 1])
        z = []
        for i in range(N):
            z += [X[i], U[i]]
        z.append(X[N])
        self.nlp = {"x": ca.vertcat(*z), "p": P, "f": J, "g": ca.vertcat(*gs)}
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        self.equality = eq
        self.nz = int(self.nlp["x"].numel())
        vlo = np.array([min(lv.v_min for lv in self.model.levels[k]) for k in range(nc)])  # the levels' envelope
        vhi = np.array([max(lv.v_max for lv in self.model.levels[k]) for k in range(nc)])
        ulo = np.concatenate([np.zeros(M), vlo, np.full(nc, -np.inf), np.zeros(M), [0.0, -1.0]])
        uhi = np.concatenate([np.ones(M), vhi, np.full(nc, np.inf), np.full(M, np.inf), [np.inf, 1.0]])
        free = np.full(self.nxs, np.inf)
        self.lbx = np.concatenate([np.concatenate([-free, ulo])] * N + [-free])
        self.ubx = np.concatenate([np.concatenate([free, uhi])] * N + [free])
        e = ca.vertcat(*[U[i][self.iu["e"]] for i in range(N)])
        self._energy = ca.Function("energy", [self.nlp["x"]], [1e3 * self.h * ca.sum1(e)])

    # -- indices ------------------------------------------------------------------------
    def u_index(self, i: int) -> int:
        """Offset of stage ``i``'s controls in the primal vector.

        Parameters
        ----------
        i : int
            Stage.

        Returns
        -------
        int
            Index into the primal vector.
        """
        return i * self.stride + self.nxs

    def x_index(self, i: int) -> int:
        """Offset of stage ``i``'s state in the primal vector.

        Parameters
        ----------
        i : int
            Stage.

        Returns
        -------
        int
            Index into the primal vector.
        """
        return i * self.stride

    # -- solvers --------------------------------------------------------------------------
    def solver(self, name: str = "fatrop", *, max_iter: int = 100, jit: bool = False) -> ca.Function:
        """The solver of this NLP (built once per name, iteration limit and ``jit``).

        Parameters
        ----------
        name : str
            One of :data:`SOLVERS`.
        max_iter : int
            Iteration limit.
        jit : bool
            Compile the NLP's functions to C first (``gcc -O1``, ~8 s): about half the time per iteration.

        Returns
        -------
        casadi.Function
            The ``nlpsol``.
        """
        key = (name, max_iter, jit)
        if key in self._solvers:
            return self._solvers[key]
        common = {"expand": True, "print_time": False, "error_on_fail": False}
        if jit:
            common.update(jit=True, compiler="shell", jit_options={"flags": ["-O1"], "verbose": False})
        ip = {"print_level": 0, "max_iter": max_iter, "tol": TOL, "mu_init": 1e-2, "bound_push": 1e-6,
              "bound_frac": 1e-6}
        if name == "fatrop":
            ng0 = self.nxs + self.ng_path + (self.M if self.fixed_first else 0)  # x0 rows, fixed weights, path
            ng = [ng0] + [self.ng_path] * (self.N - 1) + [0]
            opts = {**common, "structure_detection": "manual", "N": self.N, "nx": [self.nxs] * (self.N + 1),
                    "nu": [self.nus] * self.N + [0], "ng": ng, "equality": self.equality, "fatrop": ip}
        elif name == "ipopt":
            opts = {**common, "ipopt": {**ip, "sb": "yes", "linear_solver": "mumps"}}
        else:
            raise ValueError(f"solver {name!r}; allowed: {', '.join(SOLVERS)}")
        S = ca.nlpsol(f"mpc_{name}", name, self.nlp, opts)
        self._solvers[key] = S
        return S

    def state(self, positions: np.ndarray, charge: float, previous_mode: int,
              previous_speeds: np.ndarray | None = None, omega: float = 0.0) -> np.ndarray:
        """A stage state from the measurements and the last slot.

        Positions [m], stored charge oil [fraction], the last mode, its mean speeds [m/s], the shaft
        speed [rad/s].

        Parameters
        ----------
        positions : ndarray (n_cyl,)
            Piston positions [m].
        charge : float
            Stored charge oil [fraction of the resting volume].
        previous_mode : int
            The mode applied last.
        previous_speeds : ndarray, optional
            Mean speeds of the last slot [m/s] (default 0).
        omega : float
            Shaft speed [rad/s].

        Returns
        -------
        ndarray
            The stage state.
        """
        wprev = np.zeros(self.M)
        wprev[previous_mode] = 1.0
        dprev = np.zeros(self.nc) if previous_speeds is None else np.asarray(previous_speeds, float)
        return np.concatenate([np.asarray(positions, float), [float(charge)], wprev, dprev,
                               [float(np.clip(omega / self.model.n_max, -1.0, 1.0))]])

    def parameters(self, x0: np.ndarray, references: np.ndarray, first_mode: int | None = None,
                   schedule: tuple | None = None) -> np.ndarray:
        """The parameter vector of one solve.

        The initial stage state (:meth:`state`), references (N, n_cyl) [m], the load schedule and, for
        ``fixed_first``, the first slot's mode.

        Parameters
        ----------
        x0 : ndarray
            The initial stage state.
        references : ndarray (N, n_cyl)
            Reference positions at the slots' ends [m].
        first_mode : int, optional
            The first slot's mode (``fixed_first`` only).
        schedule : tuple, optional
            ``(lam, v_min, v_max)`` of :meth:`~iehec_ocp.mpc.reduced.ReducedModel.schedule` at the measured
            loads (default: the nominal maps).

        Returns
        -------
        ndarray
            The parameter vector.
        """
        lam, lo, hi = self.model.schedule(None) if schedule is None else schedule
        parts = [np.asarray(x0, float), np.asarray(references, float).ravel(),
                 np.concatenate([np.asarray(lam, float).ravel(), lo, hi])]
        if self.fixed_first:
            if first_mode is None:
                raise ValueError("fixed_first: the first slot's mode is needed")
            w0 = np.zeros(self.M)
            w0[first_mode] = 1.0
            parts.append(w0)
        return np.concatenate(parts)

    def solve(self, p: np.ndarray, z0: np.ndarray, *, solver: str = "fatrop", max_iter: int = 100,
              jit: bool = False) -> HorizonSolution:
        """Solve from ``z0`` with parameters ``p``.

        Parameters
        ----------
        p : ndarray
            :meth:`parameters`.
        z0 : ndarray
            Initial point (clipped to the bounds).
        solver : str
            One of :data:`SOLVERS`.
        max_iter : int
            Iteration limit.
        jit : bool
            The compiled solver (:meth:`solver`).

        Returns
        -------
        HorizonSolution
            Also when the solver failed (``success`` False; ``feasible`` tells whether the iterate is
            admissible).
        """
        S = self.solver(solver, max_iter=max_iter, jit=jit)
        t0 = time.perf_counter()
        r = S(x0=np.clip(z0, self.lbx, self.ubx), p=p, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        wall = time.perf_counter() - t0
        st = S.stats()
        z = np.asarray(r["x"]).ravel()
        N, nc, M = self.N, self.nc, self.M
        U = np.array([z[self.u_index(i):self.u_index(i) + self.nus] for i in range(N)])
        Xs = np.array([z[self.x_index(i):self.x_index(i) + self.nxs] for i in range(N + 1)])
        w, d = U[:, :M], U[:, M:M + nc]
        ok = bool(st.get("success", False)) and bool(np.all(np.isfinite(z)))
        gv = np.asarray(r["g"]).ravel()
        viol = float(np.max(np.concatenate([[0.0], self.lbg - gv, gv - self.ubg, self.lbx - z, z - self.ubx])))
        return HorizonSolution(ok, str(st.get("return_status", "")), w, d / (w[:, 1:] + _EPS), Xs[:, :nc],
                               Xs[:, nc], 1e3 * float(r["f"]), float(self._energy(z)), int(st.get("iter_count", 0)),
                               wall, z, viol if np.isfinite(viol) else np.inf)

    # -- initial points ------------------------------------------------------------------------
    def initial_guess(self, x0: np.ndarray, references: np.ndarray, schedule: tuple | None = None) -> np.ndarray:
        """A consistent initial point.

        Equal weights, the mean speeds that follow the references (half the bounds at most), the
        charge held, slacks just off their bounds.

        Parameters
        ----------
        x0 : ndarray
            The initial stage state.
        references : ndarray (N, n_cyl)
            Reference positions [m].
        schedule : tuple, optional
            The load schedule (:meth:`parameters`).

        Returns
        -------
        ndarray
            A primal point.
        """
        N, nc, M, m = self.N, self.nc, self.M, self.model
        z = np.zeros(self.nz)
        xs = np.asarray(x0, float).copy()
        lam, vlo, vhi = m.schedule(None) if schedule is None else schedule
        w = np.full(M, 1.0 / M)
        for i in range(N):
            z[self.x_index(i):self.x_index(i) + self.nxs] = xs
            v = np.clip((references[i] - xs[:nc]) / (self.h * w[1:]), 0.5 * vlo, 0.5 * vhi)
            pw = [(w[k + 1] + _EPS) * float(m.power(k, v[k], lam[k])) / 1e3 for k in range(nc)]
            e = [max(p / m.eta_pump, p * m.eta_regen) + 1e-3 for p in pw]
            om = xs[self.ix["om"]]
            u = np.concatenate([w, w[1:] * v, e, np.abs(w - xs[self.ix["w"]]) + 1e-3, [1e-3, om]])
            z[self.u_index(i):self.u_index(i) + self.nus] = u
            xs = np.concatenate([xs[:nc] + self.h * w[1:] * v, [xs[nc]], w, w[1:] * v, [om]])
        z[self.x_index(N):self.x_index(N) + self.nxs] = xs
        return z

    def shifted(self, z: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """The previous solution shifted by one slot (the last stage repeated), re-anchored at ``x0``.

        The measured positions and charge offset every stage, the first stage's memory replaced.

        Parameters
        ----------
        z : ndarray
            The previous primal solution.
        x0 : ndarray
            The new initial stage state.

        Returns
        -------
        ndarray
            A primal point.
        """
        N, nc = self.N, self.nc
        st = self.stride
        out = np.empty_like(z)
        out[: (N - 1) * st] = z[st: N * st]
        out[(N - 1) * st:N * st] = z[(N - 1) * st:N * st]
        out[N * st:] = z[N * st:]
        x0 = np.asarray(x0, float)
        delta = x0[: nc + 1] - out[: nc + 1]
        for i in range(N + 1):
            out[self.x_index(i):self.x_index(i) + nc + 1] += delta
        out[: self.nxs] = x0
        return out
