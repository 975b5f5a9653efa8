"""The short-horizon problem of the receding-horizon controller, on the reduced model.

Stage ``i = 0..N-1`` (one slot of length ``h`` each): the state is the cylinders' piston positions ``x``,
the previous slot's mode weights ``w_prev`` (for the switch cost) and mean speeds ``d_prev`` (for the
speed regularisation), so that every term couples one stage only; the controls are the relaxed mode
weights ``w`` (``none`` first, then one mode per cylinder, SOS1: ``sum w = 1``, ``w >= 0``), each
cylinder's mean speed ``d_k = w_k v_k`` over the slot (``v_k`` its speed while connected), the epigraph
slacks ``e_k`` of its electric power [kW] and the slacks ``s_m >= |w_m - w_prev,m|`` of the switch cost.
Partial outer convexification of the reduced model (:mod:`~iehec_ocp.mpc.reduced`):

* ``x_k+ = x_k + h d_k`` (a mode moves only its own cylinder, Eq. 3.2 in quasi-steady form);
* ``e_k >= w_k P_k(d_k / w_k) / eta_pump``, ``e_k >= w_k P_k(d_k / w_k) eta_regen``: the exact 0.90 / 0.86
  rule (``w max(a, b) = max(w a, w b)`` for ``w >= 0``) on the perspective of ``P_k``, which is convex
  where ``P_k`` is (the relaxed problem is then a convex program: no inertia corrections);
* ``v_min,k w_k <= d_k <= v_max,k w_k``: the piston speed limit, ``n_max`` and every main pressure in
  ``[p_min, p_max]`` (the reliefs closed, no cavitation), the bounds of the offline problem, mapped to
  speeds while connected.

Objective [J]: ``h sum e`` (energy) ``+ q h sum |x - r|^2`` (tracking of the reference positions ``r``,
the commands integrated) ``+ q_N |x_N - r_N|^2 + c_sw / 2 sum s`` (a switch costs ``c_sw``, measured on
the full model) plus a small speed regularisation.  Everything is one SX graph in the stage order
``x_0, u_0, x_1, ..., x_N`` that fatrop's structure detection reads (``x_{i+1} - F(x_i, u_i) = 0``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from iehec_ocp.mpc.reduced import ReducedModel

__all__ = ["HorizonWeights", "HorizonNlp", "HorizonSolution", "SOLVERS"]

#: Convergence tolerance (objective in kJ).  Measured on an operator trace (75 steps, fatrop): at 1e-6
#: 17 solves end at the iteration limit, crawling under inertia corrections where the B-splines of the
#: power maps bend slightly concave (Stribeck region, quadrant corners); at 1e-5 none (median 22, max 41).
TOL = 1e-5
#: Regularisation of the perspective ``(w + eps) P(d / (w + eps))`` at ``w = 0`` (a mode not used).
_EPS = 1e-3

#: The solvers :meth:`HorizonNlp.solver` builds: ``fatrop`` (structure-exploiting interior point, the
#: default), ``ipopt`` (the same NLP, general sparse), ``sqp`` (``sqpmethod`` with ``qrqp``).
SOLVERS = ("fatrop", "ipopt", "sqp")


@dataclass(frozen=True)
class HorizonWeights:
    """Weights of the short-horizon objective.

    Attributes
    ----------
    tracking : float
        ``q`` [J / (m^2 s)]: a 1 cm error held for 1 s costs ``1e-4 q`` J.
    terminal : float
        ``q_N`` [J / m^2] on the position error at the end of the horizon.
    switch : float
        ``c_sw`` [J] per valve switch (default: about the measured cost of one on the full model).
    speed_regularisation : float
        [J / (m/s)^2] on the change of each connected speed between slots.
    """

    tracking: float = 2e6
    terminal: float = 2e5
    switch: float = 10.0
    speed_regularisation: float = 10.0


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
    objective : float
        [J].
    energy : float
        Predicted electric energy over the horizon [J].
    iterations : int
    wall : float
        Solve time [s].
    primal, lam_g, lam_x : ndarray
        For the warm start.
    """

    success: bool
    status: str
    weights: np.ndarray
    speeds: np.ndarray
    positions: np.ndarray
    objective: float
    energy: float
    iterations: int
    wall: float
    primal: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray


class HorizonNlp:
    """The short-horizon NLP of one reduced model (see the module docstring).

    Parameters
    ----------
    model : ReducedModel
    n_slots : int
        ``N``.
    slot : float
        ``h`` [s].
    weights : HorizonWeights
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
        self.nxs = 2 * self.nc + self.M  # stage state: positions, previous weights, previous mean speeds
        self.nus = self.M + 2 * self.nc + self.M  # w, v, e, s
        self._build()
        self._solvers: dict = {}

    # -- construction ---------------------------------------------------------------
    def _stage_functions(self):
        """``F(x, u) -> x+``, the path constraints ``g(x, u)`` and the stage cost ``l(x, u, r)`` [kJ]."""
        nc, M, h, W, m = self.nc, self.M, self.h, self.weights, self.model
        x = ca.SX.sym("x", self.nxs)
        u = ca.SX.sym("u", self.nus)
        r = ca.SX.sym("r", nc)
        pos, wprev, dprev = x[:nc], x[nc:nc + M], x[nc + M:]
        w, d, e, s = u[:M], u[M:M + nc], u[M + nc:M + 2 * nc], u[M + 2 * nc:]
        nxt = ca.vertcat(pos + h * d, w, d)  # x_k+ = x_k + h w_k v_k, with d_k = w_k v_k
        g = [ca.sum1(w) - 1.0]
        for k in range(nc):
            lo, hi = m.bounds(k)
            g += [d[k] - lo * w[k + 1], hi * w[k + 1] - d[k]]  # v_min <= v_k <= v_max while connected
        for k in range(nc):
            wk = w[k + 1] + _EPS
            pk = wk * m.power(k, d[k] / wk) / 1e3  # perspective w P(d / w) [kW]: convex if P is
            g += [e[k] - pk / m.eta_pump, e[k] - pk * m.eta_regen]
        g += [s - (w - wprev), s + (w - wprev)]
        cost = h * ca.sum1(e) + 1e-3 * (W.tracking * h * ca.sumsqr(nxt[:nc] - r) + 0.5 * W.switch * ca.sum1(s)
                                        + W.speed_regularisation * ca.sumsqr(d - dprev))
        return (ca.Function("F", [x, u], [nxt]), ca.Function("g", [x, u], [ca.vertcat(*g)]),
                ca.Function("l", [x, u, r], [cost]))

    def _build(self) -> None:
        N, nc, M = self.N, self.nc, self.M
        F, g, l = self._stage_functions()
        self.F = F
        X = [ca.SX.sym(f"X{i}", self.nxs) for i in range(N + 1)]
        U = [ca.SX.sym(f"U{i}", self.nus) for i in range(N)]
        n_fix = M if self.fixed_first else 0
        # x0 (positions, previous mode, previous speeds), references at the slot ends, the fixed first weights
        P = ca.SX.sym("P", self.nxs + N * nc + n_fix)
        R = ca.reshape(P[self.nxs:self.nxs + N * nc], nc, N)
        gs, lbg, ubg, eq = [], [], [], []
        ng_path = 1 + 4 * nc + 2 * M
        lo_path = np.concatenate([[0.0], np.zeros(4 * nc + 2 * M)])
        hi_path = np.concatenate([[0.0], np.full(4 * nc + 2 * M, np.inf)])
        eq_path = [True] + [False] * (ng_path - 1)
        self.ng_path = ng_path
        J = 0
        for i in range(N):
            gs.append(X[i + 1] - F(X[i], U[i]))  # gap closing first, then the stage's path constraints
            lbg.append(np.zeros(self.nxs))
            ubg.append(np.zeros(self.nxs))
            eq += [True] * self.nxs
            if i == 0:  # the initial state (and the fixed first weights): path constraints of stage 0
                gs.append(X[0] - P[: self.nxs])
                lbg.append(np.zeros(self.nxs))
                ubg.append(np.zeros(self.nxs))
                eq += [True] * self.nxs
                if n_fix:
                    gs.append(U[0][:M] - P[self.nxs + N * nc:])
                    lbg.append(np.zeros(M))
                    ubg.append(np.zeros(M))
                    eq += [True] * M
            gs.append(g(X[i], U[i]))
            lbg.append(lo_path)
            ubg.append(hi_path)
            eq += eq_path
            J += l(X[i], U[i], R[:, i])
        J += 1e-3 * self.weights.terminal * ca.sumsqr(X[N][:nc] - R[:, N - 1])
        z = []
        for i in range(N):
            z += [X[i], U[i]]
        z.append(X[N])
        self.nlp = {"x": ca.vertcat(*z), "p": P, "f": J, "g": ca.vertcat(*gs)}
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        self.equality = eq
        self.nz = int(self.nlp["x"].numel())
        lbx, ubx = [], []
        vlo = np.array([self.model.bounds(k)[0] for k in range(nc)])
        vhi = np.array([self.model.bounds(k)[1] for k in range(nc)])
        for _ in range(N):
            lbx += [np.full(self.nxs, -np.inf), np.zeros(M), vlo, np.full(nc, -np.inf), np.zeros(M)]
            ubx += [np.full(self.nxs, np.inf), np.ones(M), vhi, np.full(nc, np.inf), np.full(M, np.inf)]
        lbx.append(np.full(self.nxs, -np.inf))
        ubx.append(np.full(self.nxs, np.inf))
        self.lbx, self.ubx = np.concatenate(lbx), np.concatenate(ubx)
        self._energy = ca.Function("energy", [self.nlp["x"]], [1e3 * self.h * ca.sum1(ca.vertcat(
            *[U[i][M + nc:M + 2 * nc] for i in range(N)]))])
        self.stride = self.nxs + self.nus

    # -- indices ------------------------------------------------------------------------
    def u_index(self, i: int) -> int:
        """Offset of stage ``i``'s controls in the primal vector."""
        return i * self.stride + self.nxs

    def x_index(self, i: int) -> int:
        """Offset of stage ``i``'s state in the primal vector."""
        return i * self.stride

    # -- solvers --------------------------------------------------------------------------
    def solver(self, name: str = "fatrop", *, max_iter: int = 100) -> ca.Function:
        """The solver of this NLP (built once per name)."""
        key = (name, max_iter)
        if key in self._solvers:
            return self._solvers[key]
        common = {"expand": True, "print_time": False, "error_on_fail": False}
        if name == "fatrop":
            ng0 = self.nxs + self.ng_path + (self.M if self.fixed_first else 0)
            ng = [ng0] + [self.ng_path] * (self.N - 1) + [0]
            opts = {**common, "structure_detection": "manual", "N": self.N, "nx": [self.nxs] * (self.N + 1),
                    "nu": [self.nus] * self.N + [0], "ng": ng, "equality": self.equality,
                    "fatrop": {"print_level": 0, "max_iter": max_iter, "tol": TOL, "mu_init": 1e-2,
                               "bound_push": 1e-6, "bound_frac": 1e-6}}
        elif name == "ipopt":
            opts = {**common, "ipopt": {"print_level": 0, "max_iter": max_iter, "tol": TOL, "mu_init": 1e-2,
                                        "bound_push": 1e-6, "bound_frac": 1e-6, "sb": "yes",
                                        "linear_solver": "mumps"}}
        elif name == "sqp":
            opts = {**common, "qpsol": "qrqp", "max_iter": max_iter, "print_header": False,
                    "print_iteration": False, "print_status": False, "qpsol_options": {"print_iter": False,
                                                                                      "print_header": False,
                                                                                      "error_on_fail": False},
                    "convexify_strategy": "regularize", "tol_pr": 1e-6, "tol_du": 1e-6}
            name = "sqpmethod"
        else:
            raise ValueError(f"solver {name!r}; allowed: {', '.join(SOLVERS)}")
        S = ca.nlpsol(f"mpc_{name}", name, self.nlp, opts)
        self._solvers[key] = S
        return S

    def parameters(self, positions: np.ndarray, previous_mode: int, references: np.ndarray,
                   previous_speeds: np.ndarray | None = None, first_mode: int | None = None) -> np.ndarray:
        """The parameter vector: current positions [m], the mode applied last, references (N, n_cyl) [m],
        the mean speeds of the last slot [m/s] (default 0), and for ``fixed_first`` the first slot's mode."""
        wprev = np.zeros(self.M)
        wprev[previous_mode] = 1.0
        dprev = np.zeros(self.nc) if previous_speeds is None else np.asarray(previous_speeds, float)
        parts = [np.asarray(positions, float), wprev, dprev, np.asarray(references, float).ravel()]
        if self.fixed_first:
            if first_mode is None:
                raise ValueError("fixed_first: the first slot's mode is needed")
            w0 = np.zeros(self.M)
            w0[first_mode] = 1.0
            parts.append(w0)
        return np.concatenate(parts)

    def solve(self, p: np.ndarray, z0: np.ndarray, *, solver: str = "fatrop", lam_g=None, lam_x=None,
              lbx: np.ndarray | None = None, ubx: np.ndarray | None = None, max_iter: int = 100) -> HorizonSolution:
        """Solve from ``z0`` with parameters ``p`` (optional bounds, e.g. fixed first-slot weights)."""
        S = self.solver(solver, max_iter=max_iter)
        lbx = self.lbx if lbx is None else lbx
        ubx = self.ubx if ubx is None else ubx
        kw = {}
        if lam_g is not None:
            kw["lam_g0"] = lam_g
        if lam_x is not None:
            kw["lam_x0"] = lam_x
        t0 = time.perf_counter()
        r = S(x0=np.clip(z0, lbx, ubx), p=p, lbx=lbx, ubx=ubx, lbg=self.lbg, ubg=self.ubg, **kw)
        wall = time.perf_counter() - t0
        st = S.stats()
        z = np.asarray(r["x"]).ravel()
        return self._unpack(z, st, wall, 1e3 * float(r["f"]), np.asarray(r["lam_g"]).ravel(),
                            np.asarray(r["lam_x"]).ravel())

    def _unpack(self, z, st, wall, f, lam_g, lam_x) -> HorizonSolution:
        N, nc, M = self.N, self.nc, self.M
        w = np.array([z[self.u_index(i):self.u_index(i) + M] for i in range(N)])
        d = np.array([z[self.u_index(i) + M:self.u_index(i) + M + nc] for i in range(N)])
        v = d / (w[:, 1:] + _EPS)  # the speed while connected
        x = np.array([z[self.x_index(i):self.x_index(i) + nc] for i in range(N + 1)])
        ok = bool(st.get("success", False)) and np.all(np.isfinite(z))
        return HorizonSolution(ok, str(st.get("return_status", "")), w, v, x, f, float(self._energy(z)),
                               int(st.get("iter_count", 0)), wall, z, lam_g, lam_x)

    # -- warm starts ------------------------------------------------------------------------
    def initial_guess(self, positions: np.ndarray, previous_mode: int, references: np.ndarray) -> np.ndarray:
        """A cold start: the previous mode held at the speeds that follow the references."""
        N, nc, M = self.N, self.nc, self.M
        z = np.zeros(self.nz)
        x = np.asarray(positions, float).copy()
        wp = np.zeros(M)
        wp[previous_mode] = 1.0
        dp = np.zeros(nc)
        for i in range(N):
            z[self.x_index(i):self.x_index(i) + self.nxs] = np.concatenate([x, wp, dp])
            w = np.full(M, 1.0 / M)
            vlo = np.array([self.model.bounds(k)[0] for k in range(nc)])
            vhi = np.array([self.model.bounds(k)[1] for k in range(nc)])
            v = np.clip((references[i] - x) / (self.h * w[1:]), 0.5 * vlo, 0.5 * vhi)
            a = self.u_index(i)
            z[a:a + M] = w
            z[a + M:a + M + nc] = w[1:] * v
            e = [max((w[k + 1] + _EPS) * float(self.model.power(k, v[k])) / 1e3 / self.model.eta_pump,
                     (w[k + 1] + _EPS) * float(self.model.power(k, v[k])) / 1e3 * self.model.eta_regen) + 1e-3
                 for k in range(nc)]
            z[a + M + nc:a + M + 2 * nc] = e
            z[a + M + 2 * nc:a + 2 * M + 2 * nc] = np.abs(w - wp) + 1e-3
            x = x + self.h * w[1:] * v
            wp, dp = w, w[1:] * v
        z[self.x_index(N):self.x_index(N) + self.nxs] = np.concatenate([x, wp, dp])
        return z

    def shifted(self, z: np.ndarray, positions: np.ndarray, applied_mode: int,
                previous_speeds: np.ndarray | None = None) -> np.ndarray:
        """The previous solution shifted by one slot (the last stage repeated), re-anchored at the measurement."""
        N, nc, M = self.N, self.nc, self.M
        out = np.empty_like(z)
        out[: N * self.stride - self.stride] = z[self.stride: N * self.stride]
        out[(N - 1) * self.stride:N * self.stride] = z[(N - 1) * self.stride:N * self.stride]
        out[N * self.stride:] = z[N * self.stride:]
        dx = np.asarray(positions, float) - out[:nc]
        for i in range(N + 1):
            out[self.x_index(i):self.x_index(i) + nc] += dx
        wp = np.zeros(M)
        wp[applied_mode] = 1.0
        out[nc:nc + M] = wp
        out[nc + M:nc + M + nc] = 0.0 if previous_speeds is None else previous_speeds
        return out
