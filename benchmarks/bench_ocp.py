"""Benchmarks of the energy-optimal switching OCP.

``python benchmarks/bench_ocp.py [--cycles comparison asymmetric] [--reference] [--hessian] [--shooting]``

* the two benchmark cycles (``design/ocp_comparison.toml``,
  ``design/ocp_asymmetric.toml``): wall time to a verified schedule, relaxed
  / integer / thesis energies and the physical bound, against the targets of
  the issue (verified schedule in < 60 s, integer within 2 % of relaxed, never
  worse than the thesis schedule; asymmetric cycle >= 30 % less IEHEC energy
  than the fixed alternation);
* ``--reference``: the same cycles with the finer transcription (2 Radau
  elements per slot) from the thesis warm start alone, the configuration of
  the first version of the pipeline: wall-time ratio and energy difference;
* ``--hessian``: the relaxed comparison problem with the exact Hessian and
  with L-BFGS, same warm start;
* ``--shooting``: direct multiple shooting (:class:`~iehec_ocp.ocp.shooting.MultipleShooting`:
  CVODES with forward sensitivities, and RK4) against the Radau collocation on a 2 s
  horizon of the comparison cycle, same warm start, L-BFGS; and the RK4 step the stiff
  circuit needs.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np

from iehec_ocp.io.model_file import load_model
from iehec_ocp.ocp.baselines import thesis_baseline
from iehec_ocp.ocp.collocation import Collocation
from iehec_ocp.ocp.ocp import Ocp
from iehec_ocp.ocp.pipeline import reference_guess
from iehec_ocp.ocp.problem import Target, load_problem
from iehec_ocp.ocp.shooting import MultipleShooting
from iehec_ocp.ocp.solve import OcpError, solve_problem

ROOT = Path(__file__).resolve().parents[1]


def bench_cycle(name: str, **changes) -> dict:
    """Run the pipeline on ``design/ocp_<name>.toml`` (fields replaced by ``changes``) and check the
    issue's targets."""
    prob = load_problem(ROOT / "design" / f"ocp_{name}.toml")
    if changes:
        prob = replace(prob, **changes)
        print(f"   (settings changed: {changes})")
    t0 = time.perf_counter()
    sol = solve_problem(prob, log=lambda m: print("   ", m, flush=True))
    wall = time.perf_counter() - t0
    s = sol.summary()
    print(sol.table())
    saving = 1 - s["verified_energy_J"] / s["thesis_energy_J"]
    checks = {
        "verified schedule < 60 s": wall < 60,
        "integer within 2 % of the relaxed optimum (slot grid)": s["gap"] <= 0.02,
        "final integer solution (switching times) within 2 % of it": s["gap_sto"] <= 0.02,
        "never worse than the thesis schedule": s["verified_energy_J"] <= s["thesis_energy_J"],
        "never worse than the sequential schedule": s["verified_energy_J"] <= s["sequential_energy_J"],
        "targets and constraints met on the full model": bool(s["feasible"]),
    }
    if name == "asymmetric":
        checks[">= 30 % less IEHEC energy than the fixed alternation"] = saving >= 0.30
    for k, ok in checks.items():
        print(f"  [{'ok' if ok else 'MISSED'}] {k}")
    print(f"  wall {wall:.1f} s, saving {100 * saving:.1f} % against the thesis schedule; gap on the slot grid "
          f"{100 * s['gap']:.2f} %, of the final integer solution {100 * s['gap_sto']:.2f} %")
    return {"wall": wall, **s, "checks": checks}


def _relaxed_setup(prob, transcription=None):
    """The Ocp of a problem, its setup and the thesis reference (the warm start)."""
    plant = load_model(prob.model).system
    ocp = Ocp(plant, prob, transcription=transcription)
    s = ocp.setup(log=lambda m: None)
    base, _ = thesis_baseline(plant, prob, s.x0, s.params)
    return ocp, s, base


def bench_hessian(max_iter: int = 400) -> None:
    """Exact Hessian against L-BFGS on the relaxed comparison problem."""
    prob = load_problem(ROOT / "design" / "ocp_comparison.toml")
    ocp, s, base = _relaxed_setup(prob)
    for hess in ("limited-memory", "exact"):
        nlp = ocp.relaxed_nlp()
        r = nlp.solve(reference_guess(nlp, base, s.modes, s.topology.pump), hessian=hess, max_iter=max_iter)
        print(f"  relaxed, {hess:<15}: {r.status:<28} {r.iterations:4d} it, {r.wall:7.1f} s, "
              f"energy {r.energy / 1e3:8.3f} kJ, defect {r.violation['dynamics']:.2g}")


def rk4_steps_needed(s, base, steps=(500, 1000, 1300, 1400, 2000, 3000, 6000), slots: int = 3) -> None:
    """RK4 steps per 100 ms slot against CVODES (tol 1e-9) on the first slots of the thesis warm start:
    the largest end-state error (scaled states) and the stiffest eigenvalue on the way."""
    ref_nlp = MultipleShooting(reltol=1e-9, abstol=1e-9).build(s.model, s.tight, s.modes, s.params, s.x0_model)
    g = reference_guess(ref_nlp, base, s.modes, s.topology.pump)
    w, om = ref_nlp.unpack(g, {}, 0.0).weights, np.clip(g[ref_nlp.n_state_vars:][:ref_nlp.N], -1, 1)
    P = [np.concatenate([w[i], [om[i], s.problem.slot]]) for i in range(slots)]
    z0 = s.x0_model / ref_nlp.nom

    def run(F):
        z, out = z0, []
        for p in P:
            z = np.asarray(F(z, p)[0]).ravel()
            out.append(z)
        return np.array(out)

    ref = run(ref_nlp.slot_integrator())
    zz, ww, oo = ca.SX.sym("z", z0.size), ca.SX.sym("w", len(s.modes)), ca.SX.sym("om")
    jac = ca.Function("G_z", [zz, ww, oo], [ca.jacobian(ref_nlp.dynamics.G(zz, ww, oo), zz)])
    lam = max(float(np.max(np.abs(np.linalg.eigvals(np.asarray(jac(z, p[:-2], p[-2]))))))
              for z, p in zip(np.vstack([z0, ref[:-1]]), P, strict=True))
    print(f"  stiffest eigenvalue on the first {slots} slots: {lam:.3g} 1/s (RK4 stable for a step below "
          f"{2.785 / lam * 1e6:.0f} us, i.e. >= {s.problem.slot * lam / 2.785:.0f} steps per slot)")
    for n in steps:
        nlp = MultipleShooting(integrator="rk4", rk4_steps=n).build(s.model, s.tight, s.modes, s.params,
                                                                      s.x0_model)
        with np.errstate(all="ignore"):
            err = float(np.max(np.abs(run(nlp.slot_integrator()) - ref)))
        print(f"  RK4, {n:5d} steps/slot ({s.problem.slot / n * 1e6:5.0f} us): largest end-state error {err:.3g}")


def bench_shooting(horizon: float = 2.0) -> None:
    """Multiple shooting (CVODES with forward sensitivities) against the Radau collocation on a short
    horizon of the comparison cycle (relaxed problem, same warm start, L-BFGS); the same convexified
    model, constraints and 0.90 / 0.86 rule (smoothed in shooting); and the RK4 step the circuit needs."""
    full = load_problem(ROOT / "design" / "ocp_comparison.toml")
    frac = horizon / full.horizon
    prob = replace(full, horizon=horizon, max_switches=None,
                   targets=(Target("lift", horizon, 0.2 * frac * 2, 0.005),
                            Target("tilt", horizon, 0.78 - 0.2 * frac * 2, 0.005)))
    ocp, s, base = _relaxed_setup(prob)
    rk4_steps_needed(s, base)
    # RK4 at the 3000 steps per slot it needs costs seconds per Jacobian on this horizon: only the step study
    for tr in (Collocation.from_problem(prob), MultipleShooting()):
        nlp = tr.build(s.model, s.tight, s.modes, s.params, s.x0_model)
        r = nlp.solve(reference_guess(nlp, base, s.modes, s.topology.pump), max_iter=400)
        print(f"  {tr.describe()}: {r.status}, {r.iterations} it, {r.wall:.1f} s ({r.wall / max(r.iterations, 1):.2f} "
              f"s/it), energy {r.energy:.1f} J (exact rule {r.energy_exact:.1f} J), defect "
              f"{r.violation['dynamics']:.2g}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", nargs="*", default=["comparison", "asymmetric"])
    ap.add_argument("--hessian", action="store_true", help="exact Hessian against L-BFGS")
    ap.add_argument("--shooting", action="store_true", help="multiple shooting against collocation")
    ap.add_argument("--reference", action="store_true",
                    help="also run the finer, single-start configuration (2 Radau elements per slot, thesis warm "
                         "start only) and print the wall-time ratio and the energy difference")
    args = ap.parse_args()
    for name in args.cycles:
        print(f"== cycle {name}")
        ours = bench_cycle(name)
        if args.reference:
            print(f"== cycle {name}, reference configuration")
            t0 = time.perf_counter()
            try:
                ref = bench_cycle(name, elements_per_slot=2, starts=("thesis",))
            except OcpError as exc:
                wall = time.perf_counter() - t0
                print(f"  reference configuration failed after {wall:.1f} s ({wall / ours['wall']:.1f}x ours): {exc}")
                continue
            print(f"  wall: ours {ours['wall']:.1f} s, reference {ref['wall']:.1f} s, ratio "
                  f"{ref['wall'] / ours['wall']:.1f}x; verified energy ours {ours['verified_energy_J'] / 1e3:.3f} kJ, "
                  f"reference {ref['verified_energy_J'] / 1e3:.3f} kJ")
    if args.hessian:
        print("== Hessian: exact against L-BFGS (relaxed comparison problem)")
        bench_hessian()
    if args.shooting:
        print("== transcription: multiple shooting against collocation (2 s horizon)")
        bench_shooting()


if __name__ == "__main__":
    main()
