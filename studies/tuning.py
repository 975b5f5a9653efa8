"""PI tuning of the velocity loop and its verification on the nonlinear model (thesis 5.4)."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

from iehec_ocp.apps.report import Artifact
from iehec_ocp.apps.tuning_figures import tuning_figures
from iehec_ocp.tuning.run import load_tuning_spec, run_tuning

ROOT = Path(__file__).resolve().parents[1]
TITLE = "PI tuning of the cylinder-velocity loop (MIGO, Ms <= 1.4) and its verification"
ORDER = 30
MODELS = [str(ROOT / "design" / "tune_velocity_pi.toml")]


def run(out: Path, quick: bool) -> list[Artifact]:
    """Tune over the grid of ``design/tune_velocity_pi.toml`` (a 4-point grid when quick)."""
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    spec = load_tuning_spec(MODELS[0])
    if quick:
        # cycle_duration: the chapter-7 study's quick cycle, so that its run with the hand gains is shared (memo)
        spec = dataclasses.replace(spec, positions=(0.5,), masses=(500.0,), cycle_duration=10.0, step_duration=0.4)
    res = run_tuning(spec, progress=False)
    files = res.write(out)
    figs = tuning_figures(res, out)
    d = res.design
    return [
        Artifact("figure", figs["bode_plants"][0], "Bode diagrams of the loop plants (shaft-speed reference to "
                 "piston velocity) at every grid point."),
        Artifact("figure", figs["nyquist_worst"][0], f"Nyquist diagram of the worst loop with the tuned gains "
                 f"(Kp = {d.gains.kp:.0f}, Ki = {d.gains.ki:.0f}) and the Ms = {spec.Ms_max} circle."),
        Artifact("figure", figs["steps"][0], "Velocity-reference steps: nonlinear model against the linear "
                 "prediction."),
        Artifact("table", files["csv"], f"Margins, Ms, bandwidth and step metrics per grid point; thesis-cycle "
                 f"IAE tuned {res.cycle['iae_tuned']:.3f} m vs hand gains {res.cycle['iae_hand']:.3f} m."),
    ]
