"""The plant next to a fold of the steady state, and what a PI can reach there (issue 14's two benchmark points).

``python benchmarks/fold_diagnosis.py [--gains design/velocity_pi_tuned.toml]``

For the two points where the first independent certificate of the envelope gains found Ms 1.44 and
3.87 (lift lifting at 0.0312 m/s, 5 % stroke, 215.4 kg, nominal; tilt lowering at 0.0958 m/s, 5 %
stroke, 381.1 kg at the corner beta_e x0.5, volumes x1.5, valve_tau x0.7, shaft_tau x1.3,
friction x2) the load line is bisected to the fold of the stable steady state
(:func:`iehec_ocp.tuning.fold_search.nearest_folds`, to 5 g), and at loads approaching it the script
prints the slowest real poles of the exact linearisation, its static gain and its gain at 30 rad/s,
``Ms`` of the given gains and of the committed gains scaled down, the smallest ``Ms`` over a
``(Kp, Ki)`` grid, and the largest ``Ki`` at the gains' ``Kp`` that keeps ``Ms`` within the bound.
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np

from iehec_ocp.control.gains import load_gains
from iehec_ocp.io.model_file import load_model
from iehec_ocp.tuning.envelope import EnvelopePoint, InfeasiblePointError
from iehec_ocp.tuning.envelope_run import envelope_problem
from iehec_ocp.tuning.fold_search import nearest_folds
from iehec_ocp.tuning.spec import load_tuning_spec

ROOT = Path(__file__).resolve().parents[1]
CORNER = (0.5, 1.5, 0.7, 1.3, 2.0)
POINTS = [EnvelopePoint("lift", 1, 0.0312, 0.05, 215.4), EnvelopePoint("tilt", -1, 0.0958, 0.05, 381.1, None, CORNER)]


def diagnose(problem, point: EnvelopePoint, kp: float, ki: float) -> None:
    """One point: its fold, then the plant and the reachable Ms at loads approaching it."""
    bound = problem.bound(point)
    case, z = (point.cylinder, point.direction, point.corner), problem.envelope.coordinates(point)
    folds = nearest_folds(lambda c, zz: problem.branch(problem.point(c, zz, clip=False)), case, z, 2,
                          point.mass / 1.05, point.mass / 0.95, tol=0.005)
    fold = min(folds, key=lambda m: abs(m - point.mass))
    print(f"\n== {point.label}: fold of the stable steady state at {fold:.3f} kg; bound Ms <= {bound}")
    side = 1.0 if point.mass > fold else -1.0
    kps, kis = np.concatenate([[0.0], np.logspace(0, 3.5, 22)]), np.concatenate([[0.0], np.logspace(0, 4.5, 28)])
    print("  distance [kg] | slowest real poles [1/s] | G(0) | |G(30j)| | Ms gains | x0.5 | x0.25 | x0.1 | "
          "min Ms (Kp, Ki) grid | largest Ki at Kp with Ms <= bound")
    for d in (100.0, 20.0, 0.05 * fold, 5.0, 1.0, 0.2, 0.05, 0.02):
        p = EnvelopePoint(point.cylinder, point.direction, point.speed, point.position, fold + side * d, None,
                          point.corner)
        try:
            r = problem.response(p)
        except InfeasiblePointError as exc:
            print(f"  {d:8.2f} | {exc}")
            continue
        real = np.sort(r.poles.real[np.abs(r.poles.imag) < 1e-9])[::-1][:3]
        scaled = [r.ms(c * kp, c * ki)[0] for c in (1.0, 0.5, 0.25, 0.1)]
        grid = min((r.ms(a, b)[0], a, b) for a in kps for b in kis if a or b)
        ki_max = max((b for b in kis if r.ms(kp, b)[0] <= bound), default=float("nan"))
        print(f"  {d:8.2f} | {np.array2string(real, precision=2)} | {r.dc_gain:.3e} | "
              f"{abs(r.response(np.array([30.0]))[0]):.3e} | " + " | ".join(f"{m:.3f}" for m in scaled)
              + f" | {grid[0]:.3f} ({grid[1]:.3g}, {grid[2]:.3g}) | {ki_max:.3g}")


def main() -> int:
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default=str(ROOT / "design" / "tune_velocity_pi.toml"))
    ap.add_argument("--gains", default=str(ROOT / "design" / "velocity_pi_tuned.toml"))
    args = ap.parse_args()
    spec = load_tuning_spec(args.spec)
    problem = envelope_problem(spec, load_model(spec.model).system)
    g = load_gains(args.gains)
    print(f"gains {args.gains}: Kp = {g.kp:.4g}, Ki = {g.ki:.4g}")
    t0 = time.perf_counter()
    for p in POINTS:
        diagnose(problem, p, g.kp, g.ki)
    print(f"\n{problem.n_trims} trims, {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
