"""Energy accounting of a simulation (reference circuit, section 3).

Every term is an exact CVODES quadrature of a model output, or a state
function evaluated at the ends, so the balance

    E_el = conversion + hydraulic losses + friction + end stops
           + dE_compression + dE_accumulator + dE_kinetic + dE_potential
           - W_external

closes to the integration tolerance.  The physical bound of a cycle is the
potential-energy change of the loads, divided by ``eta_pump`` while they are
lifted and multiplied by ``eta_regen`` while they are lowered (spec section
3), with the efficiencies of the model's electric drive at the run's
parameter vector (:class:`~iehec_ocp.model.topology.Drive`).
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from iehec_ocp.io.files import write_atomic
from iehec_ocp.model.component import LOSS_CLASSES
from iehec_ocp.simulation.simulator import SimulationResult

__all__ = ["EnergyAccount", "energy_account", "physical_bound", "drive_efficiencies"]


@dataclass(frozen=True)
class EnergyAccount:
    """Energies of one simulated interval [J].

    Attributes
    ----------
    electric : dict
        Electric energy drawn by each machine (``iehec``, ``boost``) and
        ``total``; regenerated energy enters with a negative sign.
    electric_drawn, electric_regenerated : float
        IEHEC electric energy drawn (> 0) and returned (>= 0) separately.
    hydraulic : dict
        Hydraulic energy delivered by each source.
    losses : dict
        Dissipated energy by loss class (:data:`LOSS_CLASSES`).
    stored : dict
        Change of stored energy: ``compression``, ``accumulator``,
        ``kinetic``, ``potential``.
    external : float
        Work of external forces on the loads.
    bound : float
        Physical bound on the electric energy (see module docstring).
    residual : float
        Electric energy minus the sum of where it went.
    duration : float
        Length of the interval [s].
    """

    electric: dict[str, float]
    electric_drawn: float
    electric_regenerated: float
    hydraulic: dict[str, float]
    losses: dict[str, float]
    stored: dict[str, float]
    external: float
    bound: float
    residual: float
    duration: float

    @property
    def relative_residual(self) -> float:
        """``|residual|`` over the sum of the magnitudes of all terms."""
        scale = (sum(abs(v) for v in self.losses.values())
                 + sum(abs(v) for v in self.stored.values()) + abs(self.external))
        return abs(self.residual) / max(scale, 1e-12)

    def rows(self) -> list[tuple[str, str, float]]:
        """(group, item, energy [J]) rows of the account.

        Returns
        -------
        list of (str, str, float)
            ``(group, item, energy [J])`` for every entry, in table order.
        """
        out = [("electric", k, v) for k, v in self.electric.items()]
        out += [("electric", "iehec_drawn", self.electric_drawn),
                ("electric", "iehec_regenerated", self.electric_regenerated)]
        out += [("hydraulic", k, v) for k, v in self.hydraulic.items()]
        out += [("loss", k, v) for k, v in self.losses.items()]
        out += [("stored", k, v) for k, v in self.stored.items()]
        out += [("external", "work", self.external), ("bound", "physical", self.bound),
                ("balance", "residual", self.residual),
                ("balance", "relative_residual", self.relative_residual)]
        return out

    def table(self) -> str:
        """The account as an aligned text table (kJ).

        Returns
        -------
        str
            One line per entry, aligned, energies in kJ.
        """
        lines = [f"{'group':<10} {'item':<20} {'energy [kJ]':>12}", "-" * 44]
        for g, k, v in self.rows():
            if k == "relative_residual":
                lines.append(f"{g:<10} {k:<20} {v:>12.2e}")
            else:
                lines.append(f"{g:<10} {k:<20} {v / 1e3:>12.3f}")
        return "\n".join(lines)

    def to_csv(self, path: str | os.PathLike) -> Path:
        """Write the account as CSV (group, item, energy_J), whole or not at all.

        Parameters
        ----------
        path : str or path-like
            Destination ``.csv`` file.

        Returns
        -------
        Path
            ``path`` as a :class:`pathlib.Path`.
        """
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["group", "item", "energy_J"])
        for g, k, v in self.rows():
            w.writerow([g, k, repr(float(v))])
        write_atomic(Path(path), buf.getvalue())
        return Path(path)


def physical_bound(result: SimulationResult, eta_pump: float, eta_regen: float) -> float:
    """Physical bound on the electric energy of ``result``'s cycle [J].

    Integrates the rate of change of the loads' potential energy, split
    into lifting (divided by ``eta_pump``) and lowering (times
    ``eta_regen``), by the trapezoidal rule on the output samples.

    Parameters
    ----------
    result : SimulationResult
        A simulation of a circuit with a load (output of its potential energy).
    eta_pump : float
        Drive efficiency when lifting [-].
    eta_regen : float
        Drive efficiency when lowering (regenerating) [-].

    Returns
    -------
    float
        Lifting energy over ``eta_pump`` less lowering energy times ``eta_regen`` [J]: the least electric energy
        a drive with these efficiencies needs for the cycle's motion.
    """
    pe = result.output("mech.potential")
    d = np.diff(pe)
    return float(np.sum(np.clip(d, 0, None)) / eta_pump + np.sum(np.clip(d, None, 0)) * eta_regen)


def drive_efficiencies(result: SimulationResult) -> tuple[float, float]:
    """``(eta_pump, eta_regen)`` of the model's electric drive at the run's parameters.

    Parameters
    ----------
    result : SimulationResult
        A simulation of a circuit with an electric drive.

    Returns
    -------
    eta_pump : float
        Efficiency when pumping [-].
    eta_regen : float
        Efficiency when regenerating [-] (0 for a pump that cannot regenerate).

    Raises
    ------
    ValueError
        If the model has no electric drive (IEHEC or supply pump).
    """
    topo = result.system.topology
    if topo is None or topo.drive is None:
        raise ValueError(f"{result.system.name}: no electric drive (IEHEC or supply pump) whose efficiencies "
                         "give the physical bound; pass eta_pump and eta_regen")
    drive = topo.at(result.params).drive
    return float(drive.eta_pump), float(drive.eta_regen)


def energy_account(result: SimulationResult, *, eta_pump: float | None = None,
                   eta_regen: float | None = None) -> EnergyAccount:
    """Energy account of a simulation result (see module docstring).

    Parameters
    ----------
    result : SimulationResult
        A simulation of an assembled circuit.
    eta_pump : float, optional
        Drive efficiency when pumping [-], for the physical bound; default that of the model's drive.
    eta_regen : float, optional
        Drive efficiency when regenerating [-], for the physical bound; default that of the model's drive.

    Returns
    -------
    EnergyAccount
        Electric, hydraulic, dissipated, stored and external energies [J], the bound and the residual.
    """
    s = result.system
    names = s.quadrature_names

    def integ(name):
        return float(result.integral(name)[-1]) if name in names else 0.0

    electric = {n.split(".", 1)[1]: integ(n) for n in names if n.startswith("electric.")}
    hydraulic = {n.split(".", 1)[1]: integ(n) for n in names if n.startswith("hydraulic.")}
    losses = {k: integ(f"loss.{k}") for k in LOSS_CLASSES}
    ke, pe = result.output("mech.kinetic"), result.output("mech.potential")
    stored = {"compression": integ("stored.compression"),
              "accumulator": integ("stored.accumulator"),
              "kinetic": float(ke[-1] - ke[0]), "potential": float(pe[-1] - pe[0])}
    external = integ("mech.power.external")
    drawn = regen = 0.0
    pump = s.topology.iehec.pump if s.topology is not None and s.topology.iehec is not None else None
    if pump is not None and f"{pump}.P_el" in s.output_index:
        p_el = result.output(f"{pump}.P_el")
        # split by the sign of the instantaneous power (trapezoid per sample)
        dt = np.diff(result.t)
        mid = 0.5 * (p_el[1:] + p_el[:-1])
        drawn = float(np.sum(np.clip(mid, 0, None) * dt))
        regen = float(-np.sum(np.clip(mid, None, 0) * dt))
    if eta_pump is None or eta_regen is None:
        own_pump, own_regen = drive_efficiencies(result)
        eta_pump = own_pump if eta_pump is None else eta_pump
        eta_regen = own_regen if eta_regen is None else eta_regen
    total = electric.get("total", 0.0)
    residual = total - (sum(losses.values()) + sum(stored.values()) - external)
    return EnergyAccount(
        electric=electric, electric_drawn=drawn, electric_regenerated=regen,
        hydraulic=hydraulic, losses=losses, stored=stored, external=external,
        bound=physical_bound(result, eta_pump, eta_regen), residual=residual,
        duration=float(result.t[-1] - result.t[0]),
    )
