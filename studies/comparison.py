"""IEHEC vs the conventional valve-controlled circuit on the comparison cycle (thesis 7.3, 7.4)."""

from __future__ import annotations

from pathlib import Path

from iehec_ocp.apps.comparison import run_comparison
from iehec_ocp.apps.report import Artifact
from iehec_ocp.control.gains import load_gains
from iehec_ocp.io.model_file import load_model

ROOT = Path(__file__).resolve().parents[1]
TITLE = "IEHEC versus the conventional valve-controlled circuit (thesis 7.3, 7.4)"
ORDER = 20
MODELS = [str(ROOT / "models" / "iehec_mass.toml"), str(ROOT / "models" / "conventional_mass.toml")]

CAPTIONS = {
    "energy_bars": "Electric energy per phase and where it goes, both circuits, comparison cycle.",
    "iehec_positions": "IEHEC circuit, piston positions on the comparison cycle (thesis Fig. 7.7).",
    "iehec_velocities": "IEHEC circuit, piston velocities (thesis Fig. 7.8).",
    "iehec_power": "IEHEC circuit, pump power (thesis Fig. 7.9).",
    "conventional_positions": "Conventional circuit, piston positions, one valve after the other "
                              "(thesis Fig. 7.10).",
    "conventional_velocities": "Conventional circuit, piston velocities (thesis Fig. 7.11).",
    "conventional_power": "Conventional circuit, supply-pump power (thesis Fig. 7.12).",
}


def run(out: Path, quick: bool) -> list[Artifact]:
    """Run both circuits and write the energy table, bars and Fig. 7.7-7.12 analogues."""
    res = run_comparison(load_model(MODELS[0]).system, load_model(MODELS[1]).system,
                         load_gains(ROOT / "design" / "thesis_pi.toml"))
    table = res.to_csv(out / "comparison_energy.csv")
    (out / "comparison.txt").write_text(res.table() + "\n")
    figs = res.figures(out)
    arts = [Artifact("figure", p[0], CAPTIONS[k]) for k, p in figs.items()]
    arts.append(Artifact("table", table, f"Energy per circuit and phase [J]; ratio IEHEC / conventional "
                         f"{res.ratio:.3f}."))
    return arts
