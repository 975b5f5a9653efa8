"""Thesis chapter 7 reproduction, mass loads (Fig. 7.1-7.6) and its energy account."""

from __future__ import annotations

from pathlib import Path

from iehec_ocp.apps.plotting import thesis_figures
from iehec_ocp.apps.report import Artifact
from iehec_ocp.control.gains import load_gains
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.io.model_file import load_model
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.simulation.cycles import thesis_cycle
from iehec_ocp.simulation.energy import energy_account
from iehec_ocp.simulation.simulator import Simulator

ROOT = Path(__file__).resolve().parents[1]
TITLE = "Thesis chapter 7: the 20 s cycle on the mass-load circuit"
ORDER = 10
MODELS = [str(ROOT / "models" / "iehec_mass.toml"), str(ROOT / "design" / "thesis_pi.toml")]

CAPTIONS = {
    "fig7_1_direction": "IEHEC direction signal (thesis Fig. 7.1).",
    "fig7_2_valves": "Fast on/off valve commands and signals over the first 2 s (thesis Fig. 7.2).",
    "fig7_3_speed": "Shaft speed and its saturated reference (thesis Fig. 7.3).",
    "fig7_4_positions": "Piston positions (thesis Fig. 7.4).",
    "fig7_5_velocities": "Piston velocities over the first 6 s (thesis Fig. 7.5).",
    "fig7_6_power": "IEHEC electric and hydraulic power (thesis Fig. 7.6).",
}


def run(out: Path, quick: bool) -> list[Artifact]:
    """Simulate the thesis cycle and write Fig. 7.1-7.6 analogues and the energy account."""
    plant = load_model(MODELS[0]).system
    cyc = thesis_cycle(iehec_topology(plant), duration=10.0 if quick else 20.0)
    loop = close_velocity_loop(plant, load_gains(MODELS[1]))
    result = Simulator(loop).run(cyc.schedule, cyc.duration)  # the tuning study's hand-gain run: shared (memo)
    figs = thesis_figures(result, out)
    acc = energy_account(result)
    table = acc.to_csv(out / "energy_account.csv")
    arts = [Artifact("figure", paths[0], CAPTIONS[key] + f" {cyc.duration:g} s cycle, 500 kg on each cylinder.")
            for key, paths in figs.items()]
    arts.append(Artifact("table", table, f"Energy account of the {cyc.duration:g} s thesis cycle [J] "
                         f"(balance residual {acc.relative_residual:.1e})."))
    return arts
