"""IEHEC versus the conventional valve-controlled circuit (thesis 6.2, 7.3, 7.4).

Both circuits run the comparison cycle on the same cylinders, hoses, friction
and mass loads: each cylinder travels 0.2 m in its lifting direction within
5 s and back within 5 s.  The IEHEC shares its pump between the cylinders by
the fast on/off valves (100 ms alternation, velocity PI with feed-forward,
outer position loop); the conventional circuit opens one 4/3 valve after the
other (Fig. 7.10) under a position loop.  The energy drawn (IEHEC with
regeneration credited, plus its boost pump; the conventional supply pump's
hydraulic energy over 0.90) is split into the lifting and lowering phases,
with the loss breakdown, the potential-energy change and the physical bound.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from iehec_ocp.apps.plotting import new_figure, position_figure, power_figure, save_figure, velocity_figure
from iehec_ocp.control.gains import PIGains
from iehec_ocp.control.position import close_iehec_position_loop, close_valve_position_loop
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.io.files import write_atomic
from iehec_ocp.model.system import SystemModel
from iehec_ocp.model.topology import iehec_topology, proportional_roles
from iehec_ocp.simulation.cycles import comparison_cycle_conventional, comparison_cycle_iehec, comparison_targets
from iehec_ocp.simulation.energy import EnergyAccount, drive_efficiencies, energy_account
from iehec_ocp.simulation.simulator import SimulationResult, Simulator

__all__ = ["ComparisonResult", "run_comparison", "PHASES"]

#: The two phases of the comparison cycle.
PHASES = ("lifting", "lowering")


@dataclass
class ComparisonResult:
    """Both circuits on the comparison cycle.

    Attributes
    ----------
    iehec, conventional : SimulationResult
        The two simulations.
    accounts : dict
        (circuit, phase) -> :class:`~iehec_ocp.simulation.energy.EnergyAccount`, with
        phase in :data:`PHASES` and ``"cycle"``.
    targets : list
        (time, cylinder -> target position) of the cycle.
    reached : dict
        (circuit, time, cylinder) -> reached position [m].
    phase : float
        Length of each phase of the cycle, :data:`PHASES` [s].
    tolerance : float
        Target tolerance of the reached positions [m] (informative; not used in the tables).
    """

    iehec: SimulationResult
    conventional: SimulationResult
    accounts: dict[tuple[str, str], EnergyAccount]
    targets: list
    reached: dict
    phase: float
    tolerance: float = 5e-3

    @property
    def ratio(self) -> float:
        """Electric energy of the IEHEC circuit over that of the conventional one."""
        return self.accounts["iehec", "cycle"].electric["total"] / \
            self.accounts["conventional", "cycle"].electric["total"]

    def target_errors(self) -> dict[tuple[str, float, str], float]:
        """(circuit, time, cylinder) -> reached minus target [m].

        Returns
        -------
        dict
            Signed errors [m].
        """
        out = {}
        for t, tgt in self.targets:
            for circuit in ("iehec", "conventional"):
                for c, x in tgt.items():
                    out[circuit, t, c] = self.reached[circuit, t, c] - x
        return out

    def rows(self) -> list[dict]:
        """One row per circuit and phase: energies [J] and their breakdown.

        Returns
        -------
        list of dict
            One dict per (circuit, phase).
        """
        rows = []
        for (circuit, phase), acc in self.accounts.items():
            row = {"circuit": circuit, "phase": phase, "electric_total": acc.electric["total"]}
            row.update({f"electric_{k}": v for k, v in acc.electric.items() if k != "total"})
            row["regenerated"] = acc.electric_regenerated
            row.update({f"loss_{k}": v for k, v in acc.losses.items()})
            row.update({f"stored_{k}": v for k, v in acc.stored.items()})
            row["physical_bound"] = acc.bound
            row["residual"] = acc.residual
            row.update(self.metering_losses(circuit, phase))
            rows.append(row)
        return rows

    def metering_losses(self, circuit: str, phase: str) -> dict[str, float]:
        """Throttling loss [J] of every metering edge (4/3 valves) or on/off valve, Eq. 2.14.

        ``metering_<valve>_<edge>`` for the edges of each 4/3 valve, ``metering_<valve>``
        for each fast on/off valve: the integral of ``Q dp`` over the phase.

        Parameters
        ----------
        circuit : str
            ``"iehec"`` or ``"conventional"``.
        phase : str
            A phase of :data:`PHASES`, or ``"cycle"``.

        Returns
        -------
        dict
            Name -> throttling energy [J].
        """
        r = self.iehec if circuit == "iehec" else self.conventional
        if phase != "cycle":
            k = PHASES.index(phase)
            r = r.window(k * self.phase, (k + 1) * self.phase)
        out = {}
        for c in r.system.topology.components:
            if c.kind == "prop_valve_4_3":
                for edge in ("PA", "BT", "PB", "AT"):
                    out[f"metering_{c.name}_{edge}"] = float(np.trapezoid(r.output(f"{c.name}.loss_{edge}"), r.t))
            elif c.kind == "onoff_valve":
                q, dp = r.output(f"{c.name}.Q"), r.output(f"{c.name}.dp")
                out[f"metering_{c.name}"] = float(np.trapezoid(q * dp, r.t))  # Eq. 2.14
        return out

    def table(self) -> str:
        """The comparison as a text table (kJ) with the ratio and reached targets.

        Returns
        -------
        str
            The table.
        """
        lines = [f"{'':<28}" + "".join(f"{c[:4] + ' ' + p:>16}" for c in ("iehec", "conventional")
                                       for p in (*PHASES, "cycle"))]
        keys = ["electric_total", "regenerated", "loss_throttling", "loss_relief", "loss_check_valves",
                "loss_conversion", "loss_friction", "loss_end_stops", "stored_potential",
                "physical_bound"]
        rows = {(r["circuit"], r["phase"]): r for r in self.rows()}
        for k in keys:
            vals = [rows[c, p].get(k, 0.0) / 1e3 for c in ("iehec", "conventional")
                    for p in (*PHASES, "cycle")]
            lines.append(f"{k + ' [kJ]':<28}" + "".join(f"{v:>16.3f}" for v in vals))
        lines.append(f"ratio IEHEC / conventional (cycle electric energy): {self.ratio:.3f}")
        for (circuit, t, c), err in self.target_errors().items():
            lines.append(f"target {circuit:<12} t = {t:4.1f} s {c:<5}: reached "
                         f"{self.reached[circuit, t, c] * 1e3:8.1f} mm, error {err * 1e3:+6.1f} mm")
        return "\n".join(lines)

    def to_csv(self, path) -> Path:
        """Write :meth:`rows` as CSV (whole or not at all).

        Parameters
        ----------
        path : path-like
            Destination ``.csv`` file.

        Returns
        -------
        Path
            ``path`` as a :class:`pathlib.Path`.
        """
        rows = self.rows()
        cols = sorted({k for r in rows for k in r}, key=lambda k: (k not in ("circuit", "phase"), k))
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n", restval=0.0)
        w.writeheader()
        w.writerows(rows)
        return write_atomic(path, buf.getvalue())

    def figures(self, out_dir) -> dict[str, list[Path]]:
        """Stacked energy bars and the Fig. 7.7-7.12 analogues.

        Parameters
        ----------
        out_dir : path-like
            Folder to write into.

        Returns
        -------
        dict
            Figure key -> the written files (PNG and PDF).
        """
        out_dir = Path(out_dir)
        files = {"energy_bars": self._energy_bars(out_dir / "comparison_energy")}
        for label, r, figs in (("iehec", self.iehec, ("7.7", "7.8", "7.9")),
                               ("conventional", self.conventional, ("7.10", "7.11", "7.12"))):
            files.update(_motion_figures(r, label, figs, out_dir))
        return files

    def _energy_bars(self, stem) -> list[Path]:
        fig, ax = new_figure(height=3.6)
        a = ax[0, 0]
        parts = ["throttling", "relief", "check_valves", "conversion", "friction", "end_stops"]
        labels, bottoms = [], []
        x = np.arange(4)
        bottom = np.zeros(4)
        for part in parts:
            vals = np.array([self.accounts[c, p].losses[part] for c in ("iehec", "conventional")
                             for p in PHASES]) / 1e3
            a.bar(x, vals, bottom=bottom, label=part.replace("_", " "))
            bottom += vals
        stored = np.array([sum(self.accounts[c, p].stored.values()) for c in ("iehec", "conventional")
                           for p in PHASES]) / 1e3
        a.bar(x, stored, bottom=bottom, label="stored (potential, compression, ...)", hatch="//",
              color="0.8")
        total = np.array([self.accounts[c, p].electric["total"] for c in ("iehec", "conventional")
                          for p in PHASES]) / 1e3
        a.plot(x, total, "k_", markersize=30, mew=2, label="electric energy drawn")
        labels = [f"{c}\n{p}" for c in ("IEHEC", "conventional") for p in PHASES]
        a.set_xticks(x, labels)
        a.set(ylabel="energy [kJ]", title="Comparison cycle (thesis 7.4): where the electric energy goes")
        a.legend(fontsize=8, ncols=2, loc="upper right")
        del bottoms
        return save_figure(fig, stem)


def _motion_figures(r: SimulationResult, label: str, numbers, out_dir: Path) -> dict[str, list[Path]]:
    return {
        f"{label}_positions": position_figure(r, out_dir / f"{label}_positions", f"Fig. {numbers[0]} analogue "
                                              f"({label}): piston positions, comparison cycle"),
        f"{label}_velocities": velocity_figure(r, out_dir / f"{label}_velocities",
                                               f"Fig. {numbers[1]} analogue ({label}): piston velocities"),
        f"{label}_power": power_figure(r, out_dir / f"{label}_power",
                                       f"Fig. {numbers[2]} analogue ({label}): pump power"),
    }


def run_comparison(iehec: SystemModel, conventional: SystemModel, gains: PIGains, *, travel: float = 0.2,
                   phase: float = 5.0, margin: float = 0.01, valve_period: float = 0.1,
                   params_iehec: dict | None = None, params_conventional: dict | None = None,
                   progress: bool = False, rtol: float | None = None,
                   atol: float | None = None) -> ComparisonResult:
    """Simulate both circuits on the comparison cycle and account their energy.

    Parameters
    ----------
    iehec, conventional : SystemModel
        The two open-loop circuits (same cylinders and loads), e.g.
        ``load_model("models/iehec_mass.toml").system``.
    gains : PIGains
        Velocity-PI gains of the IEHEC drive.
    travel, phase : float
        Travel of each cylinder [m] and length of each phase [s].
    margin : float
        Start this far [m] inside the end of the stroke each cylinder starts
        at (lift retracted, tilt extended), so that neither circuit pushes
        against an end stop when it returns.
    valve_period : float
        Alternation period of the IEHEC's on/off valves [s].
    params_iehec, params_conventional : dict, optional
        Parameter overrides (SI, by parameter name, e.g. ``{"load.lift.mass": 300.0}``).
    progress : bool
        Show progress bars.
    rtol, atol : float, optional
        Integrator tolerances of both runs (default: each model's converged ones,
        :func:`~iehec_ocp.simulation.simulator.default_tolerances`).

    Returns
    -------
    ComparisonResult
        Both circuits' accounts; the physical bound of both uses the IEHEC's
        efficiencies (the bound of the cycle, whatever circuit runs it).
    """
    p_iehec = iehec.params_with(params_iehec)
    topo = iehec_topology(iehec, p_iehec)
    loop = close_iehec_position_loop(close_velocity_loop(iehec, gains))
    conv = close_valve_position_loop(conventional)
    roles = {r.cylinder: r for r in proportional_roles(conventional)}
    signs = {c.name: c.sign for c in topo.cylinders}
    if set(signs) != set(roles):
        raise ValueError(f"the circuits drive different cylinders: {sorted(signs)} vs {sorted(roles)}")
    x0 = {}
    for c in topo.cylinders:
        x_init = iehec.initial_value(c.position)
        x0[c.name] = x_init + margin if c.sign > 0 else x_init - margin
    targets = comparison_targets(signs, x0, travel, phase)

    def start(system, params):
        placed = system.state_with_positions(x0, params)
        return system.state_with({f"ref.{c}.x": pos for c, pos in x0.items()}, placed)

    cyc = comparison_cycle_iehec(topo, travel=travel, phase=phase, valve_period=valve_period)
    r_i = Simulator(loop, rtol=rtol, atol=atol).run(cyc.schedule, cyc.duration, x0=start(loop, p_iehec),
                                                    params=p_iehec, progress=progress)
    p_conv = conventional.params_with(params_conventional)
    cyc_c = comparison_cycle_conventional(signs, travel=travel, phase=phase)
    r_c = Simulator(conv, rtol=rtol, atol=atol).run(cyc_c.schedule, cyc_c.duration, x0=start(conv, p_conv),
                                                    params=p_conv, progress=progress)

    eta_pump, eta_regen = drive_efficiencies(r_i)
    accounts, reached = {}, {}
    for label, r in (("iehec", r_i), ("conventional", r_c)):
        accounts[label, "cycle"] = energy_account(r, eta_pump=eta_pump, eta_regen=eta_regen)
        accounts[label, "lifting"] = energy_account(r.window(0.0, phase), eta_pump=eta_pump, eta_regen=eta_regen)
        accounts[label, "lowering"] = energy_account(r.window(phase, 2 * phase), eta_pump=eta_pump,
                                                     eta_regen=eta_regen)
        for t, tgt in targets:
            k = int(np.argmin(np.abs(r.t - t)))
            for c in tgt:
                reached[label, t, c] = float(r[r.system.topology.cylinder(c).position][k])
    return ComparisonResult(r_i, r_c, accounts, targets, reached, phase)
