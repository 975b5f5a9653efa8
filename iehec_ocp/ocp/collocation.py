"""Direct collocation of the switching OCP: Radau IIA on the mode-convexified quasi-static model.

Radau IIA collocation (L-stable, stiffly accurate: the line nodes are stiff, ~2e4 1/s) of
degree ``d`` on ``E`` elements per slot, matrices from ``casadi.collocation_coeff``.
Element boundary states are the last collocation states of the previous element (no
separate variables), so every pressure, speed and target bound on a state is a simple
variable bound; a bound on an output (the crane's piston positions and speeds) is a
constraint row at the collocation points.  The objective is the IEHEC electric energy with
the exact 0.90 / 0.86 rule (spec section 1) as an epigraph: a slack ``s >= P_h / eta_pump``,
``s >= P_h eta_regen`` at every collocation point, integrated with the Radau quadrature
weights; plus the regularisation (:mod:`~iehec_ocp.ocp.nlp`).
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

__all__ = ["Collocation", "CollocationNlp", "radau_matrices"]


def radau_matrices(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Collocation matrix ``C`` ((d+1) x d) and quadrature weights ``B`` (d,) of Radau IIA.

    ``Z @ C`` with ``Z = [z_start, z_1 .. z_d]`` is ``h zdot`` at the collocation points
    (``casadi.collocation_coeff``).

    Parameters
    ----------
    degree : int
        Number of collocation points ``d``.

    Returns
    -------
    C : numpy.ndarray
        Shape (d + 1, d).
    B : numpy.ndarray
        Shape (d,).
    """
    C, _, B = ca.collocation_coeff(ca.collocation_points(degree, "radau"))
    return np.asarray(C, float), np.asarray(B, float).ravel()


@dataclass(frozen=True)
class Collocation:
    """Radau IIA collocation (the default transcription).

    Parameters
    ----------
    degree : int
        Collocation degree ``d`` (Radau points per element).
    elements_per_slot : int
        Elements ``E`` per slot.
    """

    degree: int = 3
    elements_per_slot: int = 1
    name = "collocation"

    @classmethod
    def from_problem(cls, problem: OcpProblem) -> Collocation:
        """The problem file's ``[solver] degree`` and ``elements_per_slot``.

        Parameters
        ----------
        problem : OcpProblem
            The problem (its ``[solver]`` settings).
        """
        return cls(problem.degree, problem.elements_per_slot)

    def build(self, model: SystemModel, problem: OcpProblem, modes: tuple[Mode, ...], params: np.ndarray,
              x0: np.ndarray, *, fixed_modes=None, switching_times: bool = True) -> CollocationNlp:
        """The collocation NLP (see :class:`~iehec_ocp.ocp.nlp.TranscribedNlp`).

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
        CollocationNlp
            The collocation NLP, ready to solve.
        """
        return CollocationNlp(model, problem, modes, params, x0, fixed_modes=fixed_modes,
                              switching_times=switching_times, degree=self.degree,
                              elements_per_slot=self.elements_per_slot)

    def describe(self) -> str:
        """Short description for the log.

        Returns
        -------
        str
            E.g. ``"Radau collocation d=3, 2 elements/slot"``.
        """
        return f"Radau collocation d={self.degree}, {self.elements_per_slot} elements/slot"


class CollocationNlp(TranscribedNlp):
    """The collocation NLP of one problem (relaxed or fixed-mode).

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
    degree : int, optional
        Radau collocation points per element.
    elements_per_slot : int, optional
        Collocation elements per slot.
    """

    def __init__(self, model: SystemModel, problem: OcpProblem, modes: tuple[Mode, ...], params: np.ndarray,
                 x0: np.ndarray, *, fixed_modes=None, switching_times: bool = True, degree: int = 3,
                 elements_per_slot: int = 1):
        self.d, self.E = int(degree), int(elements_per_slot)
        super().__init__(model, problem, modes, params, x0, fixed_modes=fixed_modes,
                         switching_times=switching_times)

    @property
    def K(self) -> int:
        """Number of elements."""
        return self.N * self.E

    def _build(self) -> None:
        nx, K, d = self.model.nx, self.K, self.d
        self.C, self.B = radau_matrices(d)
        self.Zc = [ca.MX.sym(f"Zc{j}", nx, K) for j in range(d)]
        self.S = [ca.MX.sym(f"S{j}", 1, K) for j in range(d)]  # epigraph slack [kW]
        rep = ca.DM(np.kron(np.eye(self.N), np.ones((1, self.E))))  # slot -> element
        self.He = ca.mtimes(self.Hslot, rep) / self.E  # (1, K) element lengths
        self._defect_rows(ca.mtimes(self.W, rep), ca.mtimes(self.Om, rep))
        energy = self._epigraph_rows()
        self._control_rows()
        self._output_rows()
        lbx, ubx = self._state_bounds()
        # objective in J: with the slack in kW, each epigraph slack has a cost gradient of about
        # 1e3 B_j h_e (~10), so the barrier term mu log(gap) leaves gaps of mu / 10 kW only
        self._finish([*[ca.vec(zc) for zc in self.Zc], *[ca.vec(s) for s in self.S]], energy, lbx, ubx)

    def _defect_rows(self, Wk, Omk) -> None:
        """Collocation equations ``sum_r C[r, j] Z_r = h_e G(Z_j, w, om)`` at every point j of every element."""
        nx, K, d, C = self.model.nx, self.K, self.d, self.C
        Gm = self.dynamics.G.map(K, "thread", 2)
        implicit = self.dynamics.defect  # M(q) qdd = Q rows for the load's rates (None: explicit)
        Dm = implicit.map(K, "thread", 2) if implicit is not None else None
        Zstart = ca.horzcat(ca.repmat(ca.DM(self.x0 / self.nom), 1, 1), self.Zc[d - 1][:, : K - 1])
        for j in range(d):
            der = C[0, j] * Zstart
            for r in range(d):
                der = der + C[r + 1, j] * self.Zc[r]
            if Dm is not None:
                self._add_rows(Dm(self.Zc[j], Wk, Omk, der, self.He), 0.0, 0.0, "dynamics")
            else:
                self._add_rows(der - ca.repmat(self.He, nx, 1) * Gm(self.Zc[j], Wk, Omk), 0.0, 0.0, "dynamics")

    def _epigraph_rows(self):
        """Slack ``s >= P_h / eta_pump``, ``s >= P_h eta_regen`` (0.90 / 0.86 rule); returns the energy [J]."""
        eta_p, eta_r = self.eta
        Phm = self.dynamics.Ph.map(self.K)
        energy = 0
        for j in range(self.d):
            pj = Phm(self.Zc[j])
            self._add_rows(self.S[j] - pj / eta_p, 0.0, np.inf, "epigraph")
            self._add_rows(self.S[j] - pj * eta_r, 0.0, np.inf, "epigraph")
            energy = energy + 1e3 * self.B[j] * ca.dot(self.He, self.S[j])  # J, Radau quadrature
        return energy

    def _output_rows(self) -> None:
        """Bounds on output signals (the crane's piston speeds at every point, positions at targets)."""
        path = self.path
        if path.output_names:
            Ym = path.outputs.map(self.K)
            for j in range(self.d):
                self._add_rows(Ym(self.Zc[j]), np.repeat(path.output_lower[:, None], self.K, 1).ravel(order="F"),
                               np.repeat(path.output_upper[:, None], self.K, 1).ravel(order="F"), "piston speed")
        if path.limit_names:  # derived path signals (the tip speed), bounded from above at every point
            Lm = path.limits.map(self.K)
            for j in range(self.d):
                upper = np.repeat(path.limit_upper[:, None], self.K, 1).ravel(order="F")
                self._add_rows(Lm(self.Zc[j]), -np.inf, upper, "tip speed")
        for tp in path.output_targets:
            t = tp.target
            col = tp.boundary * self.E - 1
            self._add_rows(path.function((tp.signal,))(self.Zc[self.d - 1][:, col]), t.position - t.tolerance,
                           t.position + t.tolerance, "target")

    def _state_bounds(self) -> tuple[list, list]:
        """Variable bounds of the collocation states (scaled) and slacks; targets at the element end only."""
        K, d = self.K, self.d
        slot_lb, slot_ub = self.path.slot_bounds(self.N)
        lbz = np.repeat(slot_lb, self.E, 1)  # per slot (stroke margins, joint limits), every element of it
        ubz = np.repeat(slot_ub, self.E, 1)
        for tp in self.path.targets:
            if tp.state is None:
                continue
            t, k, col = tp.target, tp.state, tp.boundary * self.E - 1
            lbz[k, col] = max(lbz[k, col], t.position - t.tolerance)
            ubz[k, col] = min(ubz[k, col], t.position + t.tolerance)
        lbz /= self.nom[:, None]
        ubz /= self.nom[:, None]
        lb, ub = [], []
        for j in range(d):
            lj, uj = lbz.copy(), ubz.copy()
            if j < d - 1:  # the last collocation point of each element is the element end
                for tp in self.path.targets:
                    if tp.state is not None:
                        col = tp.boundary * self.E - 1
                        lj[tp.state, col] = slot_lb[tp.state, tp.boundary - 1] / self.nom[tp.state]
                        uj[tp.state, col] = slot_ub[tp.state, tp.boundary - 1] / self.nom[tp.state]
            lb.append(lj.ravel(order="F"))
            ub.append(uj.ravel(order="F"))
        lb += [np.full(K, -np.inf)] * d
        ub += [np.full(K, np.inf)] * d
        return lb, ub

    # -- initial guess ----------------------------------------------------------
    def collocation_times(self, slot_lengths: np.ndarray | None = None) -> np.ndarray:
        """Times of the collocation points, shape (d, K), for the given slot lengths.

        Parameters
        ----------
        slot_lengths : numpy.ndarray, optional
            Slot lengths [s] (default: the slot grid).

        Returns
        -------
        numpy.ndarray
            Times [s], shape (d, K) for ``K`` elements.
        """
        h = np.full(self.N, self.problem.slot) if slot_lengths is None else np.asarray(slot_lengths)
        he = np.repeat(h / self.E, self.E)
        t0 = np.concatenate([[0.0], np.cumsum(he)[:-1]])
        tau = np.asarray(ca.collocation_points(self.d, "radau"))
        return t0[None, :] + tau[:, None] * he[None, :]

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
            The primal vector, interpolated onto the collocation points.
        """
        tc = self.collocation_times(self.slot_lengths_of(stage_durations))
        zc, s = [], []
        for j in range(self.d):
            xj = np.column_stack([np.interp(tc[j], t, x[:, k]) for k in range(self.model.nx)])
            zc.append((xj / self.nom).T.ravel(order="F"))
            ph = self.dynamics.hydraulic_power(xj.T)
            s.append(np.maximum(ph / self.eta[0], ph * self.eta[1]) / 1e3 + 1e-3)
        return np.concatenate([*zc, *s, *self._control_guess(omega_ref, weights, stage_durations)])

    # -- results -------------------------------------------------------------------
    def unpack(self, xopt: np.ndarray, stats: dict, wall: float, lam_g=None, lam_x=None) -> NlpResult:
        """Split a primal vector into a :class:`~iehec_ocp.ocp.nlp_result.NlpResult`.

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
            Energies, controls, slot lengths and trajectory at the collocation points.
        """
        nx, K, d = self.model.nx, self.K, self.d
        zc = [xopt[j * nx * K:(j + 1) * nx * K].reshape((nx, K), order="F") for j in range(d)]
        h = np.asarray(self._fun_grid(xopt)).ravel()
        tc = self.collocation_times(h)
        t = np.concatenate([[0.0], tc.T.ravel()])
        xs = np.vstack([self.x0[None, :]] + [np.column_stack([zc[j][:, k] for j in range(d)]).T * self.nom
                                             for k in range(K)])
        pel = self.dynamics.electric_power(xs[1:].T).reshape((K, d))
        he = np.repeat(h / self.E, self.E)
        e_exact = float(np.sum(he * (pel @ self.B)))
        return self._result(xopt, stats, wall, lam_g, lam_x, t, xs, e_exact)

    def _largest_defect(self, res: NlpResult) -> str | None:
        if res.primal is None:
            return None
        g = np.asarray(self._fun_g(res.primal)).ravel()
        dyn = np.abs(g[self._gname == "dynamics"])  # rows: point j, element k, state (as _defect_rows adds them)
        if dyn.size != self.d * self.K * self.model.nx:
            return None
        j, k, st = np.unravel_index(int(np.argmax(dyn)), (self.d, self.K, self.model.nx))
        t = self.collocation_times(res.slot_lengths)[j, k]
        return f"{self.model.state_names[st]} at t = {t:.2f} s"

    def _most_binding(self, res: NlpResult) -> str | None:
        if res.dual_x is None or res.primal is None:
            return None
        nx, K = self.model.nx, self.K
        lam = np.abs(res.dual_x[: self.d * nx * K])
        if not lam.size or lam.max() <= 0:
            return None
        idx = int(np.argmax(lam))
        j, rest = divmod(idx, nx * K)
        k, st = divmod(rest, nx)
        return self._binding_sentence(idx, st, self.collocation_times(res.slot_lengths)[j, k], res)
