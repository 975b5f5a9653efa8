"""Relax -> round (CIA) -> fixed-mode re-solve -> verify and correct: the switching-OCP pipeline.

1. *Reference schedules* (:mod:`~iehec_ocp.ocp.baselines`), simulated on the
   full model: the thesis's 100 ms alternation and a few-switch sequential
   schedule, both with the velocity PI, and the conventional valve-controlled
   circuit on the same cycle.
2. *Relaxation*: the partially outer-convexified OCP
   (:class:`~iehec_ocp.ocp.transcription.Collocation`) on the quasi-static
   valve model, raced from the two reference schedules on two cores
   (:func:`~iehec_ocp.ocp.parallel.race`); the best local optimum is kept.
3. *Rounding*: sum-up rounding and the exact CIA branch and bound with the
   minimum dwell time and the switch budget.
4. *Fixed-mode re-solves*: shaft speed on the slot grid, then shaft speed and
   switching times (stage durations) for the rounded mode sequence; beside
   the latter the relaxation is re-solved from the integer point.
5. *Verification*: the schedule (``iehec.omega_ref`` and the valve commands)
   is replayed open loop by the simulator on the full nonlinear model; where
   a target is missed, the stage speeds are corrected on the full model
   (:mod:`~iehec_ocp.ocp.correction`).  Target errors, constraint violations
   and the energy drawn are reported.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from iehec_ocp.io.model_file import load_model
from iehec_ocp.io.schedule import Schedule
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.ocp.baselines import (
    DEFAULT_GAINS,
    ConventionalRun,
    conventional_baseline,
    sequential_baseline,
    thesis_baseline,
)
from iehec_ocp.ocp.cia import cia_branch_and_bound, cia_objective, sum_up_rounding
from iehec_ocp.ocp.correction import TargetCorrection, correct_targets
from iehec_ocp.ocp.parallel import available_workers, race, run_parallel
from iehec_ocp.ocp.problem import OcpProblem, ProblemError
from iehec_ocp.ocp.transcription import (
    Collocation,
    Mode,
    NlpResult,
    build_modes,
    check_problem_feasibility,
    optimiser_model,
)
from iehec_ocp.ocp.verification import Verification, modes_to_schedule, verify_schedule
from iehec_ocp.simulation.energy import energy_account
from iehec_ocp.simulation.simulator import SimulationError, Simulator

__all__ = ["OcpError", "Verification", "OcpSolution", "solve_problem", "thesis_baseline", "verify_schedule",
           "modes_to_schedule", "DEFAULT_GAINS",
           "fixed_mode_solve", "switch_search", "admissible"]

class OcpError(RuntimeError):
    """The OCP is infeasible or the solver failed; the message says which target or constraint."""


@dataclass
class OcpSolution:
    """Everything the pipeline produced.

    Attributes
    ----------
    problem : OcpProblem
    modes : tuple of Mode
    relaxed : NlpResult
        Best relaxed optimum found (a lower bound for this model and grid if it is the global one; the
        relaxation is non-convex, so it is the best of its local optima from the warm starts and from the
        integer point).
    slot_modes : ndarray of int
        Rounded mode per slot (CIA).
    cia : dict
        CIA objectives of sum-up rounding and of the branch and bound, switches, nodes.
    integer : NlpResult
        Fixed-mode re-solve (switching-time optimisation) of the rounded sequence.
    verification : Verification
        The integer schedule on the full model.
    thesis : Verification
        The thesis schedule with the velocity PI on the same cycle (full model).
    sequential : Verification
        The few-switch sequential schedule with the velocity PI (full model).
    conventional : ConventionalRun or None
        The conventional valve-controlled circuit on the same cycle (``[problem] conventional_model``).
    timings : dict
        Wall times of each step [s].
    """

    problem: OcpProblem
    modes: tuple[Mode, ...]
    relaxed: NlpResult
    slot_modes: np.ndarray
    cia: dict
    integer: NlpResult
    verification: Verification
    thesis: Verification
    timings: dict = field(default_factory=dict)
    pump: str = "iehec"
    thesis_schedule: Schedule | None = None
    grid: NlpResult | None = None
    reduced_integer: NlpResult | None = None
    final_stage: str = ""
    #: shaft-speed reference per slot of the verified schedule (the re-solve's, after the full-model correction)
    omega_ref: np.ndarray | None = None
    correction: TargetCorrection | None = None
    sequential: Verification | None = None
    conventional: ConventionalRun | None = None

    @property
    def gap(self) -> float:
        """Relative gap ``(integer on the slot grid - relaxed) / |relaxed|`` on the optimiser model."""
        ref = self.grid if self.grid is not None and self.grid.success else self.integer
        return (ref.energy - self.relaxed.energy) / max(abs(self.relaxed.energy), 1e-9)

    @property
    def gap_sto(self) -> float:
        """Relative gap ``(final integer solution - relaxed) / |relaxed|`` on the optimiser model.

        Negative when the switching-time solution (off the slot grid) beats the best local optimum the
        relaxation found; with ``valve_dynamics`` the final model differs from the relaxation's."""
        return (self.integer.energy - self.relaxed.energy) / max(abs(self.relaxed.energy), 1e-9)

    def to_schedule(self) -> Schedule:
        """The optimal schedule (``iehec.omega_ref`` and the eight valve commands per slot)."""
        omega = self.integer.omega_ref if self.omega_ref is None else self.omega_ref
        return modes_to_schedule(self.modes, self.slot_modes, self.integer.slot_lengths, omega, self.pump)

    def summary(self) -> dict:
        """Key numbers as a flat dict (J, s)."""
        v, th = self.verification, self.thesis
        return {
            "relaxed_energy_J": self.relaxed.energy, "integer_energy_J": self.integer.energy,
            "grid_energy_J": self.grid.energy if self.grid is not None else math.nan,
            "gap": self.gap, "gap_sto": self.gap_sto, "verified_energy_J": v.energy_iehec,
            "thesis_energy_J": th.energy_iehec,
            "sequential_energy_J": self.sequential.energy_iehec if self.sequential is not None else math.nan,
            "conventional_energy_J": self.conventional.energy if self.conventional is not None else math.nan,
            "bound_J": v.bound, "thesis_bound_J": th.bound, "regularisation_J": self.integer.regularisation,
            "boost_energy_J": v.energy_boost, "switches": int(np.sum(np.diff(self.slot_modes) != 0)),
            "targets_met": v.targets_met, "feasible": v.feasible, **{f"time_{k}_s": t for k, t in self.timings.items()},
        }

    def table(self) -> str:
        """A text table of the results."""
        v, th = self.verification, self.thesis
        rows = [
            ("relaxed optimum (best local, quasi-static valves, slot grid)", self.relaxed.energy),
            ("integer, CIA modes on the slot grid (quasi-static valves)",
             self.grid.energy if self.grid is not None else math.nan),
            (f"integer, final re-solve ({self.final_stage})", self.integer.energy),
            ("integer schedule verified on the full model", v.energy_iehec),
            ("thesis schedule + velocity PI (full model)", th.energy_iehec),
            ("sequential few-switch schedule + velocity PI (full model)",
             self.sequential.energy_iehec if self.sequential is not None else math.nan),
            ("physical bound (verified motion)", v.bound),
            ("regularisation (not in the energies above)", self.integer.regularisation),
            ("boost pump, constant (not optimised)", v.energy_boost),
        ]
        lines = [f"problem {self.problem.name}: {self.problem.horizon:g} s, {self.problem.n_slots} slots of "
                 f"{self.problem.slot * 1e3:g} ms, modes {[m.name for m in self.modes]}",
                 f"{'IEHEC electric energy (0.90/0.86 rule)':<60} {'kJ':>9}", "-" * 70]
        lines += [f"{name:<60} {e / 1e3:>9.3f}" for name, e in rows]
        lines.append(f"{'integrality gap on the grid (integer - relaxed) / relaxed':<60} {100 * self.gap:>8.2f}%")
        lines.append(f"{'gap after switching-time optimisation':<60} {100 * self.gap_sto:>8.2f}%")
        saving = 1 - v.energy_iehec / th.energy_iehec if th.energy_iehec > 0 else math.nan
        lines.append(f"{'saving against the thesis schedule (full model)':<60} {100 * saving:>8.1f}%")
        if self.sequential is not None and self.sequential.energy_iehec > 0:
            lines.append(f"{'saving against the sequential schedule (full model)':<60} "
                         f"{100 * (1 - v.energy_iehec / self.sequential.energy_iehec):>8.1f}%")
        if self.conventional is not None:
            total = v.energy_iehec + v.energy_boost
            lines.append(f"{'all electric: optimal IEHEC + boost pump (full model)':<60} {total / 1e3:>9.3f}")
            lines.append(f"{'all electric: conventional valve-controlled circuit, same cycle':<60} "
                         f"{self.conventional.energy / 1e3:>9.3f}")
            lines.append(f"{'  ratio optimal IEHEC / conventional':<60} {total / self.conventional.energy:>9.3f}")
        lines += ["", self.breakdown(), ""]
        lines.append(f"switches: {int(np.sum(np.diff(self.slot_modes) != 0))}; CIA: SUR {self.cia['sur']:.3g} s, "
                     f"B&B {self.cia['bnb']:.3g} s ({self.cia['method']}, optimal={self.cia['optimal']})")
        if self.correction is not None:
            c = self.correction
            lines.append(f"full-model correction: shaft-speed factors {', '.join(f'{f:.4f}' for f in c.factors)} per "
                         f"target ({c.simulations} simulations)")
        lines.append("targets on the full model (error mm): " + ", ".join(
            f"{k} {e * 1e3:+.2f}" for k, e in v.target_errors.items()) + ("  [met]" if v.targets_met else "  [MISSED]"))
        lines.append("thesis schedule targets (error mm):    " + ", ".join(
            f"{k} {e * 1e3:+.2f}" for k, e in th.target_errors.items()))
        lines.append(f"full model: p in [{v.min_pressure / 1e5:.1f}, {v.max_pressure / 1e5:.1f}] bar, "
                     f"max |v| {v.max_speed:.3f} m/s, relief {v.relief_volume * 1e6:.2f} cm^3; violations: "
                     + ", ".join(f"{k} {x:.3g}" for k, x in v.violations.items()))
        lines.append("wall times [s]: " + ", ".join(f"{k} {t:.2f}" for k, t in self.timings.items()))
        return "\n".join(lines)

    def breakdown(self) -> str:
        """Where the electric energy goes (kJ), optimal schedule against the references, on the full model."""
        cols = [("optimal", self.verification), ("thesis", self.thesis)]
        if self.sequential is not None:
            cols.append(("sequential", self.sequential))
        accs = [(name, energy_account(v.result)) for name, v in cols]
        keys = list(dict.fromkeys(k for _, a in accs for k in a.losses))
        lines = [f"{'where the energy goes [kJ] (full model)':<44}" + "".join(f"{n:>12}" for n, _ in accs)]
        lines.append(f"{'electric, all sources':<44}"
                     + "".join(f"{a.electric.get('total', 0.0) / 1e3:>12.3f}" for _, a in accs))
        for k in keys:
            lines.append(f"{'  loss: ' + k:<44}" + "".join(f"{a.losses.get(k, 0.0) / 1e3:>12.3f}" for _, a in accs))
        lines.append(f"{'  stored (compression, accumulator, kinetic, potential)':<44}"
                     + "".join(f"{sum(a.stored.values()) / 1e3:>12.3f}" for _, a in accs))
        return "\n".join(lines)

    def plot(self, out_dir: str | Path) -> list[Path]:
        """Figures: modes and valve signals, shaft speed, positions, pressures, power (PNG + PDF).

        Returns the PNG paths (a PDF of the same stem sits beside each).
        """
        from iehec_ocp.apps.plotting import new_figure, save_figure

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        r = self.verification.result
        th = self.thesis.result
        s = r.system
        topo = iehec_topology(s)
        paths = []
        h = self.integer.slot_lengths
        t_sl = np.concatenate([[0.0], np.cumsum(h)])
        fig, axes = new_figure(3, 1, height=2.4, width=7.5)
        ax = axes[:, 0]
        ax[0].set_title(f"Energy-optimal switching ({self.problem.name}): modes, valve signals, shaft speed")
        tr = np.concatenate([[0.0], np.cumsum(np.full(self.problem.n_slots, self.problem.slot))])
        # one band per mode: the relaxed weight (0 at the bottom of the band, 1 at its top), and the integer mode
        for m, mode in enumerate(self.modes):
            w_m = np.append(self.relaxed.weights[:, m], self.relaxed.weights[-1, m])
            ax[0].fill_between(tr, m - 0.4, m - 0.4 + 0.8 * w_m, step="post", alpha=0.35,
                               label=f"relaxed weight of {mode.name} (band height = 1)")
        ax[0].step(t_sl, np.append(self.slot_modes, self.slot_modes[-1]), where="post", color="k", lw=1.5,
                   label="integer mode")
        ax[0].set_yticks(range(len(self.modes)), [m.name for m in self.modes])
        ax[0].set_ylim(-0.5, len(self.modes) + 0.4)  # room for the legend above the bands
        ax[0].legend(fontsize=7, ncol=2, loc="upper right")
        for c in topo.cylinders:
            ax[1].plot(r.t, r[f"{c.valves[0]}.U"], label=f"{c.valves[0]}.U")
        ax[0].set_ylabel("valve mode")
        ax[1].set_ylabel("valve signal [V]")
        ax[1].legend(fontsize=7)
        ax[2].plot(r.t, r[f"{topo.pump}.omega"], label="optimal (full model)")
        omega = self.integer.omega_ref if self.omega_ref is None else self.omega_ref
        ax[2].step(t_sl, np.append(omega, omega[-1]), where="post", label="omega_ref (schedule)")
        ax[2].plot(th.t, th[f"{topo.pump}.omega"], alpha=0.5, label="thesis + PI")
        ax[2].set_ylabel("shaft speed [rad/s]")
        ax[2].set_xlabel("time [s]")
        ax[2].legend(fontsize=7)
        paths.append(save_figure(fig, out / "modes_valves_speed")[0])
        fig, axes = new_figure(3, 1, height=2.4, width=7.5)
        ax = axes[:, 0]
        ax[0].set_title(f"Energy-optimal switching ({self.problem.name}): positions, pressures, power")
        for c in topo.cylinders:
            ax[0].plot(r.t, r[f"{c.name}.x"], label=f"{c.name} optimal")
            ax[0].plot(th.t, th[f"{c.name}.x"], "--", label=f"{c.name} thesis")
        for t in self.problem.targets:
            ax[0].errorbar([t.time], [t.position], yerr=[t.tolerance], fmt="ko", ms=3)
        ax[0].set_ylabel("position [m]")
        ax[0].legend(fontsize=7)
        for n in ("line1", "line2", "lift_A", "lift_B", "tilt_A", "tilt_B"):
            if f"{n}.p" in s.state_index:
                ax[1].plot(r.t, r[f"{n}.p"] / 1e5, label=n, lw=0.8)
        ax[1].axhline(self.relaxed_p_max / 1e5, color="r", ls=":")
        ax[1].set_ylabel("gauge pressure [bar]")
        ax[1].legend(fontsize=7, ncol=3)
        ax[2].plot(r.t, r[f"{topo.pump}.P_el"] / 1e3, label="P_el optimal")
        ax[2].plot(th.t, th[f"{topo.pump}.P_el"] / 1e3, alpha=0.5, label="P_el thesis")
        if self.conventional is not None:
            rc = self.conventional.result
            ax[2].plot(rc.t, rc["electric.total"] / 1e3, alpha=0.5, label="P_el conventional circuit")
        ax[2].set_ylabel("power [kW]")
        ax[2].set_xlabel("time [s]")
        ax[2].legend(fontsize=7)
        paths.append(save_figure(fig, out / "positions_pressures_power")[0])
        return paths

    relaxed_p_max: float = 230e5


def _warm_start(coll: Collocation, base: Verification, plant: SystemModel, modes: tuple[Mode, ...],
                pump: str) -> np.ndarray:
    """Primal guess from a simulated trajectory (full model -> optimiser model states)."""
    r = base.result
    keep = coll.model.metadata["kept_states"]
    x = r.x[:, keep]
    N, slot = coll.N, coll.problem.slot
    om = np.zeros(N)
    w = np.zeros((N, len(modes)))
    om_name = "pi.omega_ref" if "pi.omega_ref" in r.system.output_index else f"{pump}.omega_in"
    omr = r[om_name]
    U = {n: r.system.input(n) for n in modes[0].commands}
    for i in range(N):
        m = (r.t > i * slot - 1e-9) & (r.t <= (i + 1) * slot + 1e-9)
        om[i] = float(np.mean(omr[m]))
        for k in np.flatnonzero(m):
            best = min(range(len(modes)), key=lambda j: sum(abs(r.u[k, U[n]] - modes[j].commands[n]) for n in U))
            w[i, best] += 1
        w[i] /= max(w[i].sum(), 1)
    return coll.guess(r.t, x, om, weights=w)


def solve_problem(problem: OcpProblem, *, quick: bool = False, log: Callable[[str], None] = print,
                  hessian: str | None = None, print_level: int = 0) -> OcpSolution:
    """Run the whole pipeline on one problem.

    Parameters
    ----------
    problem : OcpProblem
        The problem (see :func:`~iehec_ocp.ocp.problem.load_problem`).
    quick : bool
        Looser solver settings (for tests and smoke runs).
    log : callable
        Progress messages.
    hessian : {"limited-memory", "exact"}, optional
        Overrides the problem's setting.
    print_level : int
        IPOPT print level (5: one line per iteration, every 10th printed).

    Raises
    ------
    ProblemError
        A target beyond the stroke, too little time at n_max, bad names.
    OcpError
        IPOPT found the relaxed or the fixed-mode problem infeasible or failed
        (the message names the most violated target or constraint).
    """
    timings = {}
    t0 = time.perf_counter()
    plant = load_model(problem.model).system
    try:
        params = plant.params_with(problem.params)
        x0 = plant.state_with(problem.initial)
    except KeyError as exc:
        raise ProblemError(f"{problem.source}: {exc.args[0]}") from None
    topo = iehec_topology(plant, params)
    check_problem_feasibility(problem, plant, x0, params)
    modes = build_modes(topo, problem.valves)
    red = optimiser_model(plant, topo)  # quasi-static valves: relaxation, rounding, first re-solves
    x0r = x0[red.metadata["kept_states"]]
    timings["setup"] = time.perf_counter() - t0

    t1 = time.perf_counter()
    log(f"[1/5] reference schedules (velocity PI) on the full model, {problem.horizon:g} s ...")
    try:
        thesis, thesis_sched = thesis_baseline(plant, problem, x0, params)
        sequential, _ = sequential_baseline(plant, problem, x0, params)
        conventional = None
        if problem.conventional_model is not None:
            conv_plant = load_model(problem.conventional_model).system
            conventional = conventional_baseline(problem, conv_plant, {c.name: float(x0[plant.state(f"{c.name}.x")])
                                                                       for c in topo.cylinders})
    except SimulationError as exc:
        raise OcpError(f"a reference schedule simulation failed: {exc}") from None
    timings["thesis_sim"] = time.perf_counter() - t1
    for label, ref in (("thesis 100 ms alternation", thesis), ("sequential (few switches)", sequential)):
        log(f"      {label}: IEHEC {ref.energy_iehec / 1e3:.3f} kJ; target errors (mm) "
            + ", ".join(f"{k} {e * 1e3:+.1f}" for k, e in ref.target_errors.items()))
    if conventional is not None:
        log(f"      conventional circuit (position loop): electric {conventional.energy / 1e3:.3f} kJ; target errors "
            "(mm) " + ", ".join(f"{k} {e * 1e3:+.1f}" for k, e in conventional.target_errors.items()))

    t1 = time.perf_counter()
    # the relaxation has the fixed-mode problems' targets (TOLERANCE_SHARE of each tolerance; the rest absorbs
    # the full-model mismatch), so that it bounds them: measured on the asymmetric cycle, a relaxation with
    # the full tolerances sat 7 % below the integer solution of the same mode sequence, all of it from
    # stopping 2.5 mm short of the targets
    tight = tightened(problem, TOLERANCE_SHARE)
    relaxed_nlp = Collocation(red, tight, modes, params, x0r)
    bases = {"thesis": thesis, "sequential": sequential}
    guesses = [_warm_start(relaxed_nlp, bases[name], plant, modes, topo.pump) for name in problem.starts]
    log(f"[2/5] relaxed OCP: {relaxed_nlp.nlp['x'].numel()} variables, {relaxed_nlp.nlp['g'].numel()} constraints "
        f"(Radau collocation d={problem.degree}, {problem.elements_per_slot} elements/slot, "
        f"{hessian or problem.hessian} Hessian), built in {relaxed_nlp.build_wall:.2f} s; warm starts "
        f"{', '.join(problem.starts)} (on {min(available_workers(), len(guesses))} processes)")
    cb = print_level
    max_it = min(problem.max_iter, 150) if quick else None
    raced = race([partial(relaxed_nlp.solve, g, hessian=hessian, print_level=cb, max_iter=max_it) for g in guesses],
                 done=lambda r: r.success)
    for name, r in zip(problem.starts, raced, strict=True):
        if r is None:
            log(f"      from the {name} schedule: stopped (another start had converged)")
        else:
            log(f"      from the {name} schedule: {r.status}, {r.iterations} iterations, {r.wall:.2f} s; energy "
                f"{r.energy / 1e3:.3f} kJ")
    starts = [r for r in raced if r is not None]
    solved = [r for r in starts if r.success]
    # the relaxation is non-convex: keep the best local optimum found
    relaxed = min(solved, key=lambda r: r.energy) if solved else starts[0]
    timings["relaxed"] = time.perf_counter() - t1
    log(f"      relaxed optimum {relaxed.energy / 1e3:.3f} kJ (exact rule at the states "
        f"{relaxed.energy_exact / 1e3:.3f} kJ)")
    if not relaxed.success:
        raise OcpError(f"{problem.source}: relaxed problem not solved ({relaxed.status}): "
                       f"{relaxed_nlp.worst_violation(relaxed)}")

    t1 = time.perf_counter()
    w = np.clip(relaxed.weights, 0.0, None)
    w = w / w.sum(axis=1, keepdims=True)
    sur = sum_up_rounding(w, problem.slot)
    sur_obj = cia_objective(w, np.eye(len(modes))[sur], problem.slot)
    try:
        bnb = cia_branch_and_bound(w, problem.slot, min_dwell=problem.min_dwell or None,
                                   max_switches=problem.max_switches, time_limit=5.0 if quick else 20.0)
    except ValueError as exc:
        raise OcpError(f"{problem.source}: no mode sequence meets the dwell / switch constraints: {exc}") from None
    cia = {"sur": sur_obj, "bnb": bnb.objective, "method": bnb.method, "optimal": bnb.optimal,
           "switches": bnb.n_switches, "nodes": bnb.nodes, "sur_switches": int(np.sum(np.diff(sur) != 0))}
    slot_modes = np.asarray(bnb.modes, int)
    timings["cia"] = time.perf_counter() - t1
    log(f"[3/5] CIA: sum-up rounding {sur_obj:.3g} s ({cia['sur_switches']} switches), branch and bound "
        f"{bnb.objective:.3g} s ({bnb.n_switches} switches, {bnb.method}, optimal={bnb.optimal})")

    t1 = time.perf_counter()
    # initial guess: the relaxed trajectory itself when the rounding hardly changes the modes, else a
    # simulation of the rounded modes (a consistent trajectory; measured: from the relaxed trajectory
    # with a CIA deviation of one slot the re-solve did not converge, from the simulation it did)
    close = bnb.objective <= 0.25 * problem.slot
    grid, grid_nlp = fixed_mode_solve(red, tight, modes, params, x0r, slot_modes, relaxed, hessian=hessian,
                                      quick=quick, switching_times=False, print_level=cb, simulate_guess=not close,
                                      ipopt_options={"mu_init": 1e-3} if close else None)
    if not grid.success:  # the other initial guess
        retry, retry_nlp = fixed_mode_solve(red, tight, modes, params, x0r, slot_modes, relaxed, hessian=hessian,
                                            quick=quick, switching_times=False, print_level=cb, simulate_guess=close)
        log(f"      slot grid {grid.status}; retried from the " + ("simulation" if close else "relaxed trajectory")
            + f": {retry.status}, {retry.iterations} iterations")
        if retry.success or retry.violation.get("dynamics", 1.0) < grid.violation.get("dynamics", 1.0):
            grid, grid_nlp = retry, retry_nlp
    timings["fixed_grid"] = time.perf_counter() - t1
    log(f"[4/5] fixed modes on the slot grid (shaft speed only): {grid.status}, {grid.iterations} iterations, "
        f"{grid.wall:.2f} s; energy {grid.energy / 1e3:.3f} kJ")
    t1 = time.perf_counter()

    def final_solves():
        """Fixed-mode re-solves after the slot grid (optionally with valve dynamics), in this process."""
        warm = grid if grid.success else relaxed
        fmodel, fx0, integer, fixed_nlp = red, x0r, grid, grid_nlp
        res_s, nlp_s = fixed_mode_solve(fmodel, tight, modes, params, fx0, slot_modes, warm, hessian=hessian,
                                        quick=quick, print_level=cb,
                                        simulate_guess=not warm.success or warm is relaxed)
        log(f"      switching-time optimisation (shaft speed + {len(nlp_s.stages)} stage durations): "
            f"{res_s.status}, {res_s.iterations} iterations, {res_s.wall:.2f} s; energy {res_s.energy / 1e3:.3f} kJ")
        if problem.valve_dynamics and res_s.success:
            # once more on the model with the valve signal states, from a simulation of that schedule on it
            # (a consistent initial trajectory); the quasi-static result stays if this one fails
            fine = optimiser_model(plant, topo, valve_dynamics=True)
            res_f, nlp_f = fixed_mode_solve(fine, tight, modes, params, x0, slot_modes, res_s, hessian=hessian,
                                            quick=quick, print_level=cb)
            log(f"      switching-time optimisation with valve dynamics: {res_f.status}, {res_f.iterations} "
                f"iterations, {res_f.wall:.2f} s; energy {res_f.energy / 1e3:.3f} kJ")
            if res_f.success:
                return fine, x0, res_f, nlp_f, res_f, nlp_f
        return fmodel, fx0, integer, fixed_nlp, res_s, nlp_s

    tasks = [final_solves]
    # the relaxation is non-convex: its local optimum can lie above an integer point; re-solve it from the
    # integer point on the grid (beside the switching-time optimisation) and keep the better one.  Measured:
    # re-solving it from the switching-time solution averaged onto the grid took 450-780 iterations and still
    # ended above that solution, so it is not done
    resolve = grid.success and grid.energy < relaxed.energy
    if resolve:
        tasks.append(partial(relaxed_nlp.solve,
                             relaxed_nlp.guess(grid.t, grid.x, grid.omega_ref, weights=grid.weights),
                             hessian=hessian, print_level=cb))
    out = run_parallel(tasks)
    fmodel, fx0, integer, fixed_nlp, res_s, nlp_s = out[0]
    if resolve:
        again = out[1]
        log(f"      relaxed re-solved from the integer point: {again.status}, {again.iterations} iterations, "
            f"{again.wall:.2f} s; energy {again.energy / 1e3:.3f} kJ")
        if again.success and again.energy < relaxed.energy:
            relaxed = again
    timings["fixed_mode"] = time.perf_counter() - t1
    reduced_integer = None
    if res_s.success:
        integer, fixed_nlp = res_s, nlp_s
    elif not integer.success:
        raise OcpError(f"{problem.source}: fixed-mode re-solve failed ({res_s.status}): "
                       f"{nlp_s.worst_violation(res_s)}")

    if problem.switch_search > 0:
        t1 = time.perf_counter()
        slot_modes, integer, fixed_nlp, tried = switch_search(fmodel, tight, modes, params, fx0, slot_modes, integer,
                                                              fixed_nlp, budget=problem.switch_search, quick=quick,
                                                              hessian=hessian, print_level=cb)
        timings["switch_search"] = time.perf_counter() - t1
        log(f"      switch search: {tried} neighbouring sequences re-solved; energy {integer.energy / 1e3:.3f} kJ, "
            f"{int(np.sum(np.diff(slot_modes) != 0))} switches")
    if fmodel is red:
        reduced_integer = integer

    t1 = time.perf_counter()

    def verify(omega: np.ndarray) -> Verification:
        sched = modes_to_schedule(modes, slot_modes, integer.slot_lengths, omega, topo.pump)
        return verify_schedule(plant, problem, sched, x0, params, p_max=relaxed_nlp.p_max)

    def verify_and_correct():
        ver = verify(integer.omega_ref)
        log(f"[5/5] verified on the full model: IEHEC {ver.energy_iehec / 1e3:.3f} kJ, targets "
            + ("met" if ver.targets_met else "MISSED") + " (" + ", ".join(
                f"{k} {e * 1e3:+.2f} mm" for k, e in ver.target_errors.items()) + ")")
        if ver.targets_met:
            return ver, None, integer.omega_ref
        # model mismatch (valve dynamics, collocation error): shoot on the full model with one speed
        # factor per target (measured: re-solving the NLP with shifted targets failed to converge)
        corr = correct_targets(problem, modes, slot_modes, integer.slot_lengths, integer.omega_ref, verify,
                               n_max=topo.n_max, share=TOLERANCE_SHARE, max_steps=MAX_CORRECTIONS, first=ver,
                               log=log)
        ver = corr.verification
        log(f"      corrected on the full model ({corr.simulations} simulations): IEHEC "
            f"{ver.energy_iehec / 1e3:.3f} kJ, targets " + ("met" if ver.targets_met else "MISSED") + " ("
            + ", ".join(f"{k} {e * 1e3:+.2f} mm" for k, e in ver.target_errors.items()) + ")")
        return ver, corr, corr.omega_ref

    ver, correction, omega_final = verify_and_correct()
    timings["verify"] = time.perf_counter() - t1
    timings["total"] = time.perf_counter() - t0
    sol = OcpSolution(problem, modes, relaxed, slot_modes, cia, integer, ver, thesis, timings, topo.pump,
                      thesis_sched, grid=grid, reduced_integer=reduced_integer, omega_ref=omega_final,
                      correction=correction, sequential=sequential, conventional=conventional)
    sol.relaxed_p_max = relaxed_nlp.p_max
    sol.final_stage = (("switching times" if fixed_nlp.switching_times else "slot grid") + ", "
                       + ("valve dynamics" if fmodel is not red else "quasi-static valves"))
    return sol


#: Share of each target tolerance the fixed-mode re-solve may use (the rest absorbs model mismatch).
TOLERANCE_SHARE = 0.5
#: Newton steps of the full-model target correction (:func:`~iehec_ocp.ocp.correction.correct_targets`).
MAX_CORRECTIONS = 3


def admissible(problem: OcpProblem, modes: tuple[Mode, ...], seq) -> bool:
    """Mode sequence meets the dwell time (every run but the last), the switch budget, and connects
    every cylinder that has a target."""
    seq = np.asarray(seq, int)
    switches = np.flatnonzero(np.diff(seq) != 0) + 1
    if problem.max_switches is not None and switches.size > problem.max_switches:
        return False
    starts = np.concatenate([[0], switches])
    lengths = np.diff(np.append(starts, seq.size)) * problem.slot
    if lengths.size > 1 and np.any(lengths[:-1] < problem.min_dwell - 1e-9 * problem.slot):
        return False
    used = {modes[k].cylinder for k in seq}
    return {t.cylinder for t in problem.targets} <= used


def switch_search(model: SystemModel, problem: OcpProblem, modes: tuple[Mode, ...], params: np.ndarray,
                  x0: np.ndarray, seq, best: NlpResult, nlp: Collocation, *, budget: int, quick: bool = False,
                  hessian: str | None = None, print_level: int = 0):
    """Local search over the rounded sequence, re-solving each neighbour with the fixed-mode problem.

    Neighbours: one switch moved by one slot either way, or two adjacent runs swapped (their
    lengths kept).  Best-first: the best evaluated sequence not yet expanded is expanded next, until
    ``budget`` fixed-mode re-solves are used; only admissible sequences (:func:`admissible`) are tried.

    Returns
    -------
    seq, result, nlp, tried
    """
    seq = np.asarray(seq, int).copy()
    seen = {tuple(seq)}
    tried = 0
    # best-first: expand the best evaluated, not yet expanded sequence until the budget is used
    frontier = [(best.energy, tuple(seq), best, nlp)]
    expanded: set[tuple] = set()
    while tried < budget:
        open_ = [f for f in frontier if f[1] not in expanded]
        if not open_:
            break
        _, key0, res0, _ = min(open_, key=lambda f: f[0])
        expanded.add(key0)
        base = np.array(key0)
        for cand in _neighbours(base):
            key = tuple(cand)
            if key in seen or not admissible(problem, modes, cand):
                continue
            seen.add(key)
            if tried >= budget:
                break
            tried += 1
            res, cnlp = fixed_mode_solve(model, problem, modes, params, x0, cand, res0, quick=quick,
                                         hessian=hessian, print_level=print_level)
            if res.success:
                frontier.append((res.energy, key, res, cnlp))
    e, key, best, nlp = min(frontier, key=lambda f: f[0])
    seq = np.array(key)
    return seq, best, nlp, tried


def _neighbours(seq: np.ndarray) -> list[np.ndarray]:
    """Sequences with one switch moved by one slot, or two adjacent runs swapped."""
    out = []
    for i in np.flatnonzero(np.diff(seq) != 0) + 1:
        a = i - 1
        while a > 0 and seq[a - 1] == seq[i - 1]:
            a -= 1
        b = i
        while b < seq.size and seq[b] == seq[i]:
            b += 1
        out += [np.concatenate([seq[:i], [seq[i - 1]], seq[i + 1:]]),
                np.concatenate([seq[:i - 1], [seq[i]], seq[i:]]),
                np.concatenate([seq[:a], seq[i:b], seq[a:i], seq[b:]])]
    return out


def tightened(problem: OcpProblem, share: float) -> OcpProblem:
    """The problem with every target tolerance scaled by ``share`` (the optimiser's targets)."""
    from dataclasses import replace

    from iehec_ocp.ocp.problem import Target

    return replace(problem, targets=tuple(Target(t.cylinder, t.time, t.position, t.tolerance * share)
                                          for t in problem.targets))


def _stage_durations(nlp: Collocation, res: NlpResult) -> np.ndarray | None:
    if not nlp.switching_times:
        return None
    return np.array([float(np.sum(res.slot_lengths[slots])) for _, slots in nlp.stages])


def fixed_mode_solve(model: SystemModel, problem: OcpProblem, modes: tuple[Mode, ...], params: np.ndarray,
                     x0: np.ndarray, slot_modes, warm: NlpResult, *, hessian: str | None = None,
                     quick: bool = False, switching_times: bool = True, print_level: int = 0,
                     simulate_guess: bool = True, ipopt_options: dict | None = None
                     ) -> tuple[NlpResult, Collocation]:
    """Shaft speed and switching times for a fixed mode sequence.

    The initial guess is a simulation of the mode sequence with the shaft-speed
    references of ``warm`` on the optimiser model itself (a consistent
    trajectory: collocation from a plain or inconsistent guess converges badly
    on this circuit); with ``simulate_guess=False`` it is ``warm``'s trajectory.
    """
    nlp = Collocation(model, problem, modes, params, x0, fixed_modes=slot_modes, switching_times=switching_times)
    nlp.ipopt_options.update(ipopt_options or {})
    t_w, x_w = warm.t, warm.x
    if simulate_guess:
        sched = modes_to_schedule(modes, slot_modes, warm.slot_lengths, warm.omega_ref)
        try:
            sim = Simulator(model, rtol=1e-4, atol=1e-4, dt_out=5e-3).run(sched, float(np.sum(warm.slot_lengths)),
                                                                          x0=x0, params=params)
            t_w, x_w = sim.t, sim.x
        except SimulationError:
            pass
    g = nlp.guess(t_w, x_w, warm.omega_ref, stage_durations=_stage_durations(nlp, warm))
    res = nlp.solve(g, hessian=hessian, print_level=print_level,
                    max_iter=min(problem.max_iter, 150) if quick else None)
    return res, nlp
