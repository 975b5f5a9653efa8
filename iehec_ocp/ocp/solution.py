"""Everything the switching-OCP pipeline produced (:class:`OcpSolution`), with its tables."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from iehec_ocp.io.schedule import Schedule
from iehec_ocp.ocp.baselines import ConventionalRun
from iehec_ocp.ocp.correction import TargetCorrection
from iehec_ocp.ocp.modes import Mode
from iehec_ocp.ocp.nlp_result import NlpResult
from iehec_ocp.ocp.problem import OcpProblem
from iehec_ocp.ocp.verification import Verification, modes_to_schedule
from iehec_ocp.simulation.energy import energy_account

__all__ = ["OcpSolution"]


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
    timings : dict
        Wall times of each step [s].
    pump : str
        Name of the IEHEC pump component.
    thesis_schedule : Schedule or None
        The thesis schedule.
    grid : NlpResult or None
        The fixed-mode solution on the slot grid.
    reduced_integer : NlpResult or None
        The final solution on the quasi-static model (None with valve dynamics).
    final_stage : str
        How the final solve was made (switching times or slot grid, valve model).
    omega_ref : numpy.ndarray or None
        Final shaft-speed references per slot [rad/s] (after the correction).
    correction : TargetCorrection or None
        The target correction, None if not needed.
    sequential : Verification
        The few-switch sequential schedule with the velocity PI (full model).
    conventional : ConventionalRun or None
        The conventional valve-controlled circuit on the same cycle (``[problem] conventional_model``).
    relaxed_p_max : float
        Upper pressure bound of the optimiser [Pa].
    transcription : str
        Description of the transcription used.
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
    #: upper pressure bound of the optimiser (main relief setting minus the margin) [Pa]
    relaxed_p_max: float = 230e5
    #: the transcription (its description)
    transcription: str = ""

    @property
    def gap(self) -> float:
        """Relative gap ``(integer on the slot grid - relaxed) / |relaxed|`` on the optimiser model."""
        ref = self.grid if self.grid is not None and self.grid.success else self.integer
        return (ref.energy - self.relaxed.energy) / max(abs(self.relaxed.energy), 1e-9)

    @property
    def gap_sto(self) -> float:
        """Relative gap ``(final integer solution - relaxed) / |relaxed|`` on the optimiser model.

        Negative when the switching-time solution (off the slot grid) beats the best local optimum the
        relaxation found; with ``valve_dynamics`` the final model differs from the relaxation's.
        """
        return (self.integer.energy - self.relaxed.energy) / max(abs(self.relaxed.energy), 1e-9)

    def to_schedule(self) -> Schedule:
        """The optimal schedule (``iehec.omega_ref`` and the eight valve commands per slot).

        Returns
        -------
        Schedule
            One row per slot and a closing row.
        """
        omega = self.integer.omega_ref if self.omega_ref is None else self.omega_ref
        return modes_to_schedule(self.modes, self.slot_modes, self.integer.slot_lengths, omega, self.pump)

    def summary(self) -> dict:
        """Key numbers as a flat dict (J, s).

        Returns
        -------
        dict
            Name -> energy [J], time [s] or count.
        """
        v, th = self.verification, self.thesis
        return {
            "relaxed_energy_J": self.relaxed.energy, "relaxed_converged": bool(self.relaxed.success),
            "final_stage": self.final_stage, "integer_energy_J": self.integer.energy,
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
        """A text table of the results.

        Returns
        -------
        str
            One line per solution and reference: energy, targets, constraints.
        """
        v, th = self.verification, self.thesis
        relaxed_label = ("relaxed optimum (best local, quasi-static valves, slot grid)" if self.relaxed.success
                         else "relaxed, NOT converged (no bound; reported only)")
        rows = [
            (relaxed_label, self.relaxed.energy),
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
        if self.relaxed.success and self.grid is not None:  # no gap to an unconverged relaxation, nor across
            # models (the profile stage's energy is the full model's)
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
        """Where the electric energy goes (kJ), optimal schedule against the references, on the full model.

        Returns
        -------
        str
            One column per schedule, one line per energy item [kJ].
        """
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
