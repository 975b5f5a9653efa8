"""Direct collocation of the IEHEC switching OCP with outer-convexified modes.

The optimiser's model is the assembled circuit with quasi-static valves: the
eight valve-signal states are replaced by their commands with
``casadi.substitute`` on the :class:`~iehec_ocp.model.system.SystemModel`
expressions (no equation is copied by hand); all pressures, the shaft speed
and the piston states stay states, scaled by ``state_nominal``.

Partial outer convexification: with modes ``m = 0..M-1`` (none / cylinder k /
one-valve variants), each giving the input vector ``u_m(omega_ref)``, the
dynamics on slot ``i`` are

    ``zdot = sum_m w[i, m] f(z, u_m(omega_ref[i]), p) / nominal``,
    ``sum_m w[i, m] = 1``, ``w >= 0``

(no upper bound on ``w``: it is implied, and a redundant bound makes the KKT
matrix degenerate at the fixed-mode re-solve).

Transcription: Radau IIA collocation (L-stable, stiffly accurate) of degree
``d`` on ``E`` elements per slot.  Element boundary states are the last
collocation states of the previous element (no separate variables), so every
pressure, speed and target constraint is a simple variable bound.  The
objective is the IEHEC electric energy with the exact 0.90 / 0.86 rule as an
epigraph: a slack ``s >= P_h / eta_pump``, ``s >= P_h eta_regen`` at every
collocation point, integrated with the Radau quadrature weights; plus an
optional regularisation ``rho * sum (delta omega_ref / n_max)^2`` [J]
reported separately.

Two variants share the code: the *relaxed* problem (weights free, fixed slot
lengths) and the *fixed-mode* problem (weights fixed one-hot, stage durations
free: switching-time optimisation, with the slot grid stretched inside each
stage).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import IehecTopology, iehec_topology
from iehec_ocp.ocp.problem import OcpProblem, ProblemError

__all__ = ["Mode", "build_modes", "quasi_static_valves", "optimiser_model", "Collocation", "NlpResult",
           "radau_matrices", "relief_setting", "check_problem_feasibility"]


@dataclass(frozen=True)
class Mode:
    """One valve mode: a name, its cylinder (or None) and the valve commands [V]."""

    name: str
    cylinder: str | None
    commands: dict[str, float]


def build_modes(topology: IehecTopology, valves: str = "two") -> tuple[Mode, ...]:
    """The modes of a problem: ``none``, then per cylinder its valve variants.

    Parameters
    ----------
    topology : IehecTopology
        Circuit roles.
    valves : {"two", "one", "choice"}
        Two valves per port, one valve per port, or both variants as modes.
    """
    all_off = {n: 0.0 for n in topology.valve_inputs}
    modes = [Mode("none", None, dict(all_off))]
    variants = {"two": (2,), "one": (1,), "choice": (2, 1)}[valves]
    for c in topology.cylinders:
        for nv in variants:
            cmd = dict(all_off)
            used = set(c.valves_A[:nv]) | set(c.valves_B[:nv])
            for v in c.valves:
                cmd[f"{v}.U_in"] = topology.u_max if v in used else 0.0
            modes.append(Mode(c.name if nv == 2 and valves != "one" else f"{c.name}/{nv}", c.name, cmd))
    return tuple(modes)


def quasi_static_valves(plant: SystemModel, topology: IehecTopology | None = None) -> SystemModel:
    """The plant with every on/off valve signal state replaced by its command.

    Uses ``casadi.substitute`` on the plant's expressions; the valve states
    are removed, their outputs then equal the commands.
    """
    topo = topology or iehec_topology(plant, symbolic=True)
    valves = [v for c in topo.cylinders for v in c.valves]
    drop = {plant.state(f"{v}.U") for v in valves}
    keep = [i for i in range(plant.nx) if i not in drop]
    syms = [plant.x[plant.state(f"{v}.U")] for v in valves]
    cmds = [plant.u[plant.input(f"{v}.U_in")] for v in valves]
    xdot, y = ca.substitute([plant.xdot, plant.y], syms, cmds)
    return replace(
        plant, name=f"{plant.name}+quasi_static_valves", x=ca.vertcat(*[plant.x[i] for i in keep]),
        xdot=ca.vertcat(*[xdot[i] for i in keep]), y=y, state_names=tuple(plant.state_names[i] for i in keep),
        x0=plant.x0[keep], u0=plant.u0.copy(), p0=plant.p0.copy(), state_nominal=plant.state_nominal[keep],
        units=dict(plant.units), metadata={**plant.metadata, "reduced_from": plant.name, "kept_states": keep},
    )


def optimiser_model(plant: SystemModel, topology: IehecTopology | None = None, *,
                    valve_dynamics: bool = False) -> SystemModel:
    """The optimiser's model: quasi-static valves (default) or the plant itself.

    ``metadata["kept_states"]`` lists the plant-state indices of its states.
    """
    if not valve_dynamics:
        return quasi_static_valves(plant, topology)
    return replace(plant, metadata={**plant.metadata, "reduced_from": plant.name,
                                    "kept_states": list(range(plant.nx))})


def radau_matrices(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Collocation derivative matrix ``C`` ((d+1) x d) and quadrature weights ``B`` (d,) of Radau IIA."""
    tau = np.append(0.0, ca.collocation_points(degree, "radau"))
    d = degree
    C = np.zeros((d + 1, d))
    B = np.zeros(d)
    for j in range(d + 1):
        coeff = np.poly1d([1.0])
        for r in range(d + 1):
            if r != j:
                coeff *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        der = np.polyder(coeff)
        for r in range(1, d + 1):
            C[j, r - 1] = der(tau[r])
        if j > 0:
            B[j - 1] = np.polyint(coeff)(1.0)
    return C, B


@dataclass
class NlpResult:
    """Solution of one NLP (scaled back to SI where it matters).

    Attributes
    ----------
    success : bool
        IPOPT reported success (or an acceptable level).
    status : str
        IPOPT return status.
    energy : float
        IEHEC electric energy of the transcribed trajectory [J] (the integral
        of the epigraph slack).
    energy_exact : float
        The same integral of ``max(P_h/eta_pump, P_h eta_regen)`` evaluated
        at the states (equals ``energy`` at an optimum) [J].
    regularisation : float
        Regularisation term [J].
    weights : ndarray (N, M)
        Mode weights per slot.
    omega_ref : ndarray (N,)
        Shaft-speed reference per slot [rad/s].
    slot_lengths : ndarray (N,)
        Slot durations [s].
    t, x : ndarray
        Collocation-point times [s] and states (SI, reduced model order), with
        the initial point first.
    iterations : int
        IPOPT iterations.
    wall : float
        Solve wall time [s] (excluding construction).
    build_wall : float
        Construction wall time [s].
    violation : dict
        Largest violation per constraint group at the returned point.
    """

    success: bool
    status: str
    energy: float
    energy_exact: float
    regularisation: float
    weights: np.ndarray
    omega_ref: np.ndarray
    slot_lengths: np.ndarray
    t: np.ndarray
    x: np.ndarray
    iterations: int
    wall: float
    build_wall: float
    violation: dict
    primal: np.ndarray | None = None
    dual_g: np.ndarray | None = None
    dual_x: np.ndarray | None = None


class Collocation:
    """The collocation NLP of one problem (relaxed or fixed-mode).

    Parameters
    ----------
    model : SystemModel
        Optimiser model (usually :func:`quasi_static_valves` of the plant).
    problem : OcpProblem
        Horizon, slots, targets, constraints, solver settings.
    modes : tuple of Mode
        The modes (``modes[0]`` must be all valves closed).
    params : ndarray
        Parameter vector of ``model``.
    x0 : ndarray
        Initial state (SI, ``model`` order).
    fixed_modes : array_like of int, optional
        One mode per slot: builds the fixed-mode switching-time problem.
        Without it the relaxed problem is built.
    switching_times : bool
        With ``fixed_modes``: optimise the stage durations (else they stay at
        the slot grid).
    """

    def __init__(self, model: SystemModel, problem: OcpProblem, modes: tuple[Mode, ...], params: np.ndarray,
                 x0: np.ndarray, *, fixed_modes=None, switching_times: bool = True):
        t_build = time.perf_counter()
        #: extra IPOPT options (name without the "ipopt." prefix -> value)
        self.ipopt_options: dict = {}
        self.model, self.problem, self.modes = model, problem, modes
        self.params = np.asarray(params, float)
        self.x0 = np.asarray(x0, float)
        topo = iehec_topology(model, self.params)
        self.topology = topo
        N, E, d, M = problem.n_slots, problem.elements_per_slot, problem.degree, len(modes)
        self.N, self.E, self.d, self.M = N, E, d, M
        K = N * E
        nx = model.nx
        nom = np.asarray(model.state_nominal, float)
        self.nom = nom
        n_max = topo.n_max
        self.n_max = n_max
        eta_p, eta_r = topo.eta_pump, topo.eta_regen  # the 0.90 / 0.86 rule at the problem's parameters
        self.eta = (eta_p, eta_r)

        # ---- mode-convexified dynamics, scaled ------------------------------
        z = ca.SX.sym("z", nx)
        w = ca.SX.sym("w", M)
        om = ca.SX.sym("om")  # omega_ref / n_max
        xs = z * nom
        xdot_p = ca.substitute(model.xdot, ca.vertcat(model.x, model.p), ca.vertcat(xs, ca.DM(self.params)))
        rhs = ca.SX.zeros(nx)
        for m, mode in enumerate(modes):
            u_m = model.inputs_with({f"{topo.pump}.omega_ref": 0.0, **mode.commands})
            u_m = ca.SX(ca.DM(u_m))
            u_m[model.input(f"{topo.pump}.omega_ref")] = om * n_max
            rhs += w[m] * ca.substitute(xdot_p, model.u, u_m)
        rhs = rhs / nom
        G = ca.Function("G", [z, w, om], [rhs])
        ph = ca.substitute(model.output_expr(f"{topo.pump}.P_hyd"), ca.vertcat(model.x, model.p),
                           ca.vertcat(xs, ca.DM(self.params)))
        ph = ca.substitute(ph, model.u, ca.DM(model.u0))  # P_h depends on the states only
        Ph = ca.Function("Ph", [z], [ph / 1e3])  # kW

        # ---- decision variables --------------------------------------------
        Zc = [ca.MX.sym(f"Zc{j}", nx, K) for j in range(d)]
        S = [ca.MX.sym(f"S{j}", 1, K) for j in range(d)]  # epigraph slack [kW]
        Om = ca.MX.sym("Om", 1, N)
        rep = np.kron(np.eye(N), np.ones((1, E)))  # slot -> element
        self.fixed = fixed_modes is not None
        if self.fixed:
            fm = np.asarray(fixed_modes, int)
            if fm.shape != (N,):
                raise ValueError(f"fixed_modes must have {N} entries, got {fm.shape}")
            self.fixed_modes = fm
            Wval = np.zeros((M, N))
            Wval[fm, np.arange(N)] = 1.0
            W = ca.DM(Wval)
            stages = self._stages(fm)
            self.stages = stages
            n_st = len(stages)
            if switching_times:
                T = ca.MX.sym("T", n_st)
            else:
                T = ca.DM([problem.slot * len(s[1]) for s in stages])
            slot_of_stage = np.zeros((N, n_st))
            for j, (_, slots) in enumerate(stages):
                slot_of_stage[slots, j] = 1.0 / len(slots)
            Hslot = ca.mtimes(ca.DM(slot_of_stage), T).T  # (1, N)
            wvars = []
            tvars = [T] if switching_times else []
        else:
            Wsym = ca.MX.sym("W", M, N)
            W = Wsym
            Hslot = ca.DM(np.full((1, N), problem.slot))
            wvars = [Wsym]
            tvars = []
        self.switching_times = bool(self.fixed and switching_times)
        He = ca.mtimes(Hslot, ca.DM(rep)) / E  # (1, K) element lengths
        Wk = ca.mtimes(W, ca.DM(rep))  # (M, K)
        Omk = ca.mtimes(Om, ca.DM(rep))

        C, B = radau_matrices(d)
        self.C, self.B = C, B
        Gm = G.map(K, "thread", 2)
        Phm = Ph.map(K)
        z0 = ca.DM(self.x0 / nom)
        Zstart = ca.horzcat(ca.repmat(z0, 1, 1), Zc[d - 1][:, : K - 1])
        g, lbg, ubg, gname = [], [], [], []
        for j in range(d):
            der = C[0, j] * Zstart
            for r in range(d):
                der = der + C[r + 1, j] * Zc[r]
            defect = der - ca.repmat(He, nx, 1) * Gm(Zc[j], Wk, Omk)
            g.append(ca.vec(defect))
            lbg.append(np.zeros(nx * K))
            ubg.append(np.zeros(nx * K))
            gname += ["dynamics"] * (nx * K)
        energy = 0
        for j in range(d):
            pj = Phm(Zc[j])
            g += [ca.vec(S[j] - pj / eta_p), ca.vec(S[j] - pj * eta_r)]
            lbg += [np.zeros(K), np.zeros(K)]
            ubg += [np.full(K, np.inf), np.full(K, np.inf)]
            gname += ["epigraph"] * (2 * K)
            energy = energy + 1e3 * B[j] * ca.dot(He, S[j])  # J
        if not self.fixed:
            g.append(ca.vec(ca.sum1(Wsym)))
            lbg.append(np.ones(N))
            ubg.append(np.ones(N))
            gname += ["sos1"] * N
        if self.switching_times:
            for (a, b, length) in self._segments():
                sel = np.zeros(len(self.stages))
                sel[a:b] = 1.0
                g.append(ca.dot(ca.DM(sel), T))
                lbg.append([length])
                ubg.append([length])
                gname.append("segment length")
            for idx in self._dwell_groups():
                sel = np.zeros(len(self.stages))
                sel[idx] = 1.0
                g.append(ca.dot(ca.DM(sel), T))
                lbg.append([problem.min_dwell])
                ubg.append([np.inf])
                gname.append("min dwell")
        dom = Om[:, 1:] - Om[:, :-1] if N > 1 else ca.MX(0)
        reg = problem.regularisation * ca.sumsqr(dom)  # J
        self._gname = np.array(gname, dtype=object)
        # objective in J: with the slack in kW, each epigraph slack has a cost gradient of about
        # 1e3 B_j h_e (~10), so the barrier term mu log(gap) leaves gaps of mu / 10 kW only
        xvars = [*[ca.vec(zc) for zc in Zc], *[ca.vec(s) for s in S], ca.vec(Om), *[ca.vec(v) for v in wvars],
                 *[ca.vec(v) for v in tvars]]
        self._xsyms = xvars
        X = ca.vertcat(*xvars)
        self.nlp = {"x": X, "f": energy + reg, "g": ca.vertcat(*g)}
        self.lbg = np.concatenate([np.atleast_1d(np.asarray(v, float)) for v in lbg])
        self.ubg = np.concatenate([np.atleast_1d(np.asarray(v, float)) for v in ubg])
        self._fun_energy = ca.Function("energy", [X], [energy, reg])
        self._fun_grid = ca.Function("grid", [X], [Hslot])
        self._fun_g = ca.Function("g", [X], [self.nlp["g"]])
        self._ph_fun: ca.Function | None = None
        self._build_bounds()
        self.build_wall = time.perf_counter() - t_build

    # -- structure ------------------------------------------------------------
    def _stages(self, fm: np.ndarray) -> list[tuple[int, list[int]]]:
        """Runs of equal modes, split at target times: (mode, slot indices)."""
        cut = {int(round(t.time / self.problem.slot)) for t in self.problem.targets}
        stages: list[tuple[int, list[int]]] = []
        for i, m in enumerate(fm):
            if stages and stages[-1][0] == m and i not in cut:
                stages[-1][1].append(i)
            else:
                stages.append((int(m), [i]))
        return stages

    def _segments(self) -> list[tuple[int, int, float]]:
        """Stage ranges between target times with their fixed lengths."""
        cuts = sorted({0} | {int(round(t.time / self.problem.slot)) for t in self.problem.targets}
                      | {self.N})
        out = []
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            ja = next(j for j, s in enumerate(self.stages) if s[1][0] == a)
            jb = next(j for j, s in enumerate(self.stages) if s[1][-1] == b - 1) + 1
            out.append((ja, jb, (b - a) * self.problem.slot))
        return out

    def _dwell_groups(self) -> list[list[int]]:
        """Stage groups forming one run (mode run), except the last run, whose
        duration lower bound would not already imply the dwell time."""
        runs: list[list[int]] = []
        for j, (m, _) in enumerate(self.stages):
            if runs and self.stages[runs[-1][-1]][0] == m:
                runs[-1].append(j)
            else:
                runs.append([j])
        out = []
        for r in runs[:-1]:
            lb = sum(self._t_lower(j) for j in r)
            if lb < self.problem.min_dwell - 1e-12:
                out.append(r)
        return out

    def _t_lower(self, j: int) -> float:
        return 0.3 * self.problem.slot * len(self.stages[j][1])

    def _build_bounds(self) -> None:
        prob, model, topo = self.problem, self.model, self.topology
        nx, K, d, N, M = model.nx, self.N * self.E, self.d, self.N, self.M
        lbz = np.full((nx, K), -np.inf)
        ubz = np.full((nx, K), np.inf)
        relief = self._relief_setting()
        p_max = relief - prob.relief_margin
        self.p_max = p_max
        pnodes = [topo.line1, topo.line2] + [n for c in topo.cylinders for n in (c.chamber_A, c.chamber_B)]
        pnodes = [n for n in dict.fromkeys(pnodes) if f"{n}.p" in model.state_index]
        self.pressure_nodes = tuple(pnodes)
        for n in pnodes:
            k = model.state(f"{n}.p")
            lbz[k], ubz[k] = prob.p_min, p_max
        for c in topo.cylinders:
            k = model.state(f"{c.name}.v")
            lbz[k], ubz[k] = -prob.v_max, prob.v_max
        k = model.state(f"{topo.pump}.omega")
        lbz[k], ubz[k] = -topo.n_max, topo.n_max
        for t in prob.targets:
            i = int(round(t.time / prob.slot))
            col = i * self.E - 1
            k = model.state(f"{t.cylinder}.x")
            lbz[k, col] = max(lbz[k, col], t.position - t.tolerance)
            ubz[k, col] = min(ubz[k, col], t.position + t.tolerance)
        lbz /= self.nom[:, None]
        ubz /= self.nom[:, None]
        # the last collocation point of each element is the element end; bounds on all points
        lb, ub = [], []
        for j in range(d):
            if j == d - 1:
                lb.append(lbz.ravel(order="F"))
                ub.append(ubz.ravel(order="F"))
            else:  # the target bounds apply at the element end only
                lj, uj = lbz.copy(), ubz.copy()
                for t in prob.targets:
                    i = int(round(t.time / prob.slot))
                    k = model.state(f"{t.cylinder}.x")
                    lj[k, i * self.E - 1], uj[k, i * self.E - 1] = -np.inf, np.inf
                lb.append(lj.ravel(order="F"))
                ub.append(uj.ravel(order="F"))
        lb += [np.full(K, -np.inf)] * d
        ub += [np.full(K, np.inf)] * d
        lb.append(np.full(N, -1.0))
        ub.append(np.full(N, 1.0))
        if not self.fixed:
            lb.append(np.zeros(M * N))
            ub.append(np.full(M * N, np.inf))  # no upper bound: implied by sum = 1, w >= 0
        if self.switching_times:
            lb.append(np.array([self._t_lower(j) for j in range(len(self.stages))]))
            ub.append(np.full(len(self.stages), np.inf))
        self.lbx = np.concatenate(lb)
        self.ubx = np.concatenate(ub)

    def _relief_setting(self) -> float:
        return relief_setting(self.model, self.params)

    # -- initial guess ----------------------------------------------------------
    def collocation_times(self, slot_lengths: np.ndarray | None = None) -> np.ndarray:
        """Times of the collocation points, shape (d, K), for the given slot lengths."""
        h = np.full(self.N, self.problem.slot) if slot_lengths is None else np.asarray(slot_lengths)
        he = np.repeat(h / self.E, self.E)
        t0 = np.concatenate([[0.0], np.cumsum(he)[:-1]])
        tau = np.asarray(ca.collocation_points(self.d, "radau"))
        return t0[None, :] + tau[:, None] * he[None, :]

    def guess(self, t: np.ndarray, x: np.ndarray, omega_ref: np.ndarray, weights: np.ndarray | None = None,
              stage_durations: np.ndarray | None = None) -> np.ndarray:
        """Initial primal vector from a trajectory ``x(t)`` (SI, model order) and controls."""
        h = None
        if self.switching_times and stage_durations is not None:
            h = np.zeros(self.N)
            for T_j, (_, slots) in zip(stage_durations, self.stages, strict=True):
                h[slots] = T_j / len(slots)
        tc = self.collocation_times(h)
        zc, s = [], []
        ph_f = self._ph_si()
        for j in range(self.d):
            xj = np.column_stack([np.interp(tc[j], t, x[:, k]) for k in range(self.model.nx)])
            zc.append((xj / self.nom).T.ravel(order="F"))
            ph = ph_f(xj.T)
            s.append(np.maximum(ph / self.eta[0], ph * self.eta[1]) / 1e3 + 1e-3)
        parts = [*zc, *s, np.clip(np.asarray(omega_ref, float) / self.n_max, -1, 1)]
        if not self.fixed:
            w = np.full((self.N, self.M), 1.0 / self.M) if weights is None else np.asarray(weights, float)
            parts.append(w.T.ravel(order="F"))
        if self.switching_times:
            T = np.array([self.problem.slot * len(s_[1]) for s_ in self.stages]) if stage_durations is None \
                else stage_durations
            parts.append(T)
        return np.concatenate(parts)

    def _ph_si(self):
        """``P_hyd`` [W] of the pump at the states ``X`` (SI, one column per point); built once."""
        if self._ph_fun is None:
            topo, model = self.topology, self.model
            ph = ca.substitute(model.output_expr(f"{topo.pump}.P_hyd"), model.p, ca.DM(self.params))
            ph = ca.substitute(ph, model.u, ca.DM(model.u0))
            self._ph_fun = ca.Function("ph", [model.x], [ph])
        return lambda X: np.asarray(self._ph_fun.map(X.shape[1])(X)).ravel()

    # -- solve -------------------------------------------------------------------
    def solver(self, *, hessian: str | None = None, max_iter: int | None = None,
               print_level: int = 0) -> ca.Function:
        """The IPOPT solver of this NLP."""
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
            "expand": True,
        }
        if hess == "limited-memory":
            opts["ipopt.limited_memory_max_history"] = 20
        if print_level >= 5:
            opts["ipopt.print_frequency_iter"] = 10
        opts.update({f"ipopt.{k}": v for k, v in self.ipopt_options.items()})
        return ca.nlpsol("ocp", "ipopt", self.nlp, opts)

    def solve(self, x_init: np.ndarray, *, hessian: str | None = None, max_iter: int | None = None,
              print_level: int = 0, lam_g0=None, lam_x0=None) -> NlpResult:
        """Solve from ``x_init``; returns an :class:`NlpResult`."""
        S = self.solver(hessian=hessian, max_iter=max_iter, print_level=print_level)
        x_init = np.clip(x_init, self.lbx, self.ubx)
        kw = {}
        if lam_g0 is not None:
            kw["lam_g0"] = lam_g0
        if lam_x0 is not None:
            kw["lam_x0"] = lam_x0
        t0 = time.perf_counter()
        r = S(x0=x_init, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg, **kw)
        wall = time.perf_counter() - t0
        st = S.stats()
        return self.unpack(np.asarray(r["x"]).ravel(), st, wall, np.asarray(r["lam_g"]).ravel(),
                           np.asarray(r["lam_x"]).ravel())

    def unpack(self, xopt: np.ndarray, stats: dict, wall: float, lam_g=None, lam_x=None) -> NlpResult:
        """Split a primal vector into a :class:`NlpResult`."""
        nx, K, d, N, M = self.model.nx, self.N * self.E, self.d, self.N, self.M
        off = 0
        zc = []
        for _ in range(d):
            zc.append(xopt[off:off + nx * K].reshape((nx, K), order="F"))
            off += nx * K
        off += d * K
        om = xopt[off:off + N] * self.n_max
        off += N
        if self.fixed:
            w = np.zeros((N, M))
            w[np.arange(N), self.fixed_modes] = 1.0
        else:
            w = xopt[off:off + M * N].reshape((M, N), order="F").T
            off += M * N
        e, reg = (float(v) for v in self._fun_energy(xopt))
        h = np.asarray(self._fun_grid(xopt)).ravel()
        tc = self.collocation_times(h)
        t = np.concatenate([[0.0], tc.T.ravel()])
        xs = np.vstack([self.x0[None, :]] + [np.column_stack([zc[j][:, k] for j in range(d)]).T * self.nom
                                             for k in range(K)])
        ph = self._ph_si()(xs[1:].T)
        pel = np.maximum(ph / self.eta[0], ph * self.eta[1]).reshape((K, d))
        he = np.repeat(h / self.E, self.E)
        e_exact = float(np.sum(he * (pel @ self.B)))
        g = np.asarray(self._fun_g(xopt)).ravel()
        viol = {}
        gv = np.maximum(self.lbg - g, 0) + np.maximum(g - self.ubg, 0)
        for name in dict.fromkeys(self._gname):
            viol[name] = float(np.max(gv[self._gname == name], initial=0.0))
        xv = np.maximum(self.lbx - xopt, 0) + np.maximum(xopt - self.ubx, 0)
        viol["bounds"] = float(np.max(xv, initial=0.0))
        status = stats.get("return_status", "?")
        ok = bool(stats.get("success", False)) or status in ("Solved_To_Acceptable_Level",)
        return NlpResult(ok, status, e, e_exact, reg, w, om, h, t, xs, int(stats.get("iter_count", 0)), wall,
                         self.build_wall, viol, xopt, lam_g, lam_x)

    def worst_violation(self, res: NlpResult) -> str:
        """A sentence naming the constraint violated most at ``res`` (for infeasible problems)."""
        msgs = []
        model, prob = self.model, self.problem
        x = res.x
        for t in prob.targets:
            k = model.state(f"{t.cylinder}.x")
            i = int(np.argmin(np.abs(res.t - t.time)))
            err = abs(x[i, k] - t.position)
            if err > t.tolerance * 1.01:
                msgs.append((err / t.tolerance, f"target {t.cylinder} = {t.position * 1e3:g} mm at {t.time:g} s "
                             f"(reached {x[i, k] * 1e3:.1f} mm, tolerance {t.tolerance * 1e3:g} mm)"))
        worst_dyn = res.violation.get("dynamics", 0.0)
        if worst_dyn > 1e-4:
            msgs.append((worst_dyn, f"model dynamics (defect {worst_dyn:.2g} in scaled states)"))
        for n in self.pressure_nodes:
            p = x[:, model.state(f"{n}.p")]
            if p.max() > self.p_max * 1.001:
                msgs.append((p.max() / self.p_max, f"pressure {n} <= {self.p_max / 1e5:g} bar (max "
                             f"{p.max() / 1e5:.1f} bar)"))
        if res.dual_x is not None and res.primal is not None:
            # the state bound that pushes hardest (largest bound multiplier) names the binding constraint
            nx, K = model.nx, self.N * self.E
            lam = np.abs(res.dual_x[: self.d * nx * K])
            if lam.size and lam.max() > 0:
                idx = int(np.argmax(lam))
                j, rest = divmod(idx, nx * K)
                k, st = divmod(rest, nx)
                tc = self.collocation_times(res.slot_lengths)[j, k]
                z = res.primal[idx]
                side = "upper" if abs(z - self.ubx[idx]) < abs(z - self.lbx[idx]) else "lower"
                bound = (self.ubx if side == "upper" else self.lbx)[idx] * self.nom[st]
                name = model.state_names[st]
                unit = model.units.get(name, "")
                if name.endswith(".p"):
                    bound, unit = bound / 1e5, "bar"
                what = "target" if name.endswith(".x") else "bound"
                msgs.append((0.5, f"most binding: {what} {name} {side} {bound:.4g} {unit} at t = {tc:.3f} s"))
        if not msgs:
            return "no single constraint stands out (solver failure)"
        msgs.sort(key=lambda m: -m[0])
        return "; ".join(m[1] for m in msgs[:3])


def relief_setting(model: SystemModel, params: np.ndarray | None = None) -> float:
    """Cracking pressure of the main relief valve(s) [Pa] (the charge-circuit relief excluded), at ``params``."""
    p = model.p0 if params is None else np.asarray(params, float)
    return float(model.topology.at(p).hydraulics.relief_setting)


def check_problem_feasibility(problem: OcpProblem, plant: SystemModel, x0: np.ndarray,
                              params: np.ndarray | None = None) -> None:
    """Necessary conditions checked before solving (clear errors instead of IPOPT failures).

    Raises
    ------
    ProblemError
        If a target lies outside the stroke, a cylinder is unknown, or the
        time to a target is too short even at ``min(n_max flow, v_max)`` with the
        pump serving one cylinder at a time.
    """
    topo = iehec_topology(plant, params)
    names = topo.names
    need_total = 0.0
    last = {c: (0.0, x0[plant.state(f"{c}.x")]) for c in names}
    for t in sorted(problem.targets, key=lambda t: t.time):
        if t.cylinder not in names:
            raise ProblemError(f"{problem.source}: target cylinder {t.cylinder!r} is not in the model; "
                               f"cylinders: {list(names)}")
        role = topo.cylinder(t.cylinder)
        if not (0.0 <= t.position <= role.stroke):
            raise ProblemError(f"{problem.source}: infeasible: target {t.cylinder} = {t.position * 1e3:g} mm at "
                               f"{t.time:g} s is beyond the stroke [0, {role.stroke * 1e3:g}] mm")
        v_pump = topo.n_max * topo.flow_per_radian / role.area_line1  # Eq. 3.2 at n_max
        v_lim = min(v_pump, problem.v_max)
        t_prev, x_prev = last[t.cylinder]
        dist = max(abs(t.position - x_prev) - t.tolerance, 0.0)
        need = dist / v_lim
        need_total += need
        if need > t.time - t_prev + 1e-9:
            raise ProblemError(f"{problem.source}: infeasible: target {t.cylinder} = {t.position * 1e3:g} mm at "
                               f"{t.time:g} s needs {need:.2f} s at {v_lim:.3f} m/s (n_max / v_max), only "
                               f"{t.time - t_prev:.2f} s available")
        last[t.cylinder] = (t.time, t.position)
    if need_total > problem.horizon + 1e-9:
        raise ProblemError(f"{problem.source}: infeasible: the targets need {need_total:.2f} s of pump time at "
                           f"n_max / v_max with one cylinder connected at a time, horizon {problem.horizon:g} s")
