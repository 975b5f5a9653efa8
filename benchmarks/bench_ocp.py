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
* ``--shooting``: direct multiple shooting (CVODES with forward
  sensitivities on every slot) against the Radau collocation on a 2 s
  horizon of the comparison cycle, same warm start, L-BFGS.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np

from iehec_ocp.io.model_file import load_model
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.ocp.problem import Target, load_problem
from iehec_ocp.ocp.solve import OcpError, _warm_start, solve_problem, thesis_baseline
from iehec_ocp.ocp.transcription import Collocation, build_modes, optimiser_model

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


def _relaxed_setup(prob):
    plant = load_model(prob.model).system
    topo = iehec_topology(plant)
    params, x0 = plant.params_with(prob.params), plant.state_with(prob.initial)
    modes = build_modes(topo, prob.valves)
    red = optimiser_model(plant, topo)
    base, _ = thesis_baseline(plant, prob, x0, params)
    return plant, topo, params, x0, modes, red, base


def bench_hessian(max_iter: int = 400) -> None:
    """Exact Hessian against L-BFGS on the relaxed comparison problem."""
    prob = load_problem(ROOT / "design" / "ocp_comparison.toml")
    plant, topo, params, x0, modes, red, base = _relaxed_setup(prob)
    for hess in ("limited-memory", "exact"):
        nlp = Collocation(red, prob, modes, params, x0[red.metadata["kept_states"]])
        g = _warm_start(nlp, base, plant, modes, topo.pump)
        r = nlp.solve(g, hessian=hess, max_iter=max_iter)
        print(f"  relaxed, {hess:<15}: {r.status:<28} {r.iterations:4d} it, {r.wall:7.1f} s, "
              f"energy {r.energy / 1e3:8.3f} kJ, defect {r.violation['dynamics']:.2g}")


def bench_shooting(horizon: float = 2.0) -> None:
    """Multiple shooting (CVODES per slot) against collocation on a short horizon (relaxed problem).

    The shooting objective integrates ``P_h / eta_pump`` as a CVODES quadrature
    (the exact 0.90 / 0.86 rule needs a pointwise epigraph, which multiple
    shooting does not have; this variant only measures speed and convergence).
    """
    full = load_problem(ROOT / "design" / "ocp_comparison.toml")
    frac = horizon / full.horizon
    prob = replace(full, horizon=horizon, max_switches=None,
                   targets=(Target("lift", horizon, 0.2 * frac * 2, 0.005),
                            Target("tilt", horizon, 0.78 - 0.2 * frac * 2, 0.005)))
    plant, topo, params, x0, modes, red, base = _relaxed_setup(prob)
    x0r = x0[red.metadata["kept_states"]]
    nlp = Collocation(red, prob, modes, params, x0r)
    g = _warm_start(nlp, base, plant, modes, topo.pump)
    r = nlp.solve(g)
    print(f"  collocation (Radau d={prob.degree}, {prob.elements_per_slot}/slot): {r.status}, {r.iterations} it, "
          f"{r.wall:.1f} s, energy {r.energy:.1f} J")

    nom = red.state_nominal
    nx, M, N = red.nx, len(modes), prob.n_slots
    z, w, om = ca.SX.sym("z", nx), ca.SX.sym("w", M), ca.SX.sym("om")
    xs = z * nom
    rhs = 0
    for m, mode in enumerate(modes):
        u = ca.SX(ca.DM(red.inputs_with(mode.commands)))
        u[red.input(f"{topo.pump}.omega_ref")] = om * topo.n_max
        rhs += w[m] * ca.substitute(ca.substitute(red.xdot, ca.vertcat(red.x, red.p),
                                                  ca.vertcat(xs, ca.DM(params))), red.u, u)
    ph = ca.substitute(ca.substitute(red.output_expr(f"{topo.pump}.P_hyd"), ca.vertcat(red.x, red.p),
                                     ca.vertcat(xs, ca.DM(params))), red.u, ca.DM(red.u0))
    dae = {"x": z, "p": ca.vertcat(w, om), "ode": rhs / nom, "quad": ph / nlp.eta[0]}
    F = ca.integrator("F", "cvodes", dae, 0.0, prob.slot, {"abstol": 1e-5, "reltol": 1e-5, "max_num_steps": 100000,
                                                          "disable_internal_warnings": True})
    Fm = F.map(N, "thread", 2)
    Z = ca.MX.sym("Z", nx, N)
    W = ca.MX.sym("W", M, N)
    Om = ca.MX.sym("Om", 1, N)
    z0 = ca.DM(x0r / nom)
    out = Fm(x0=ca.horzcat(z0, Z[:, :-1]), p=ca.vertcat(W, Om))
    gg = [ca.vec(out["xf"] - Z), ca.vec(ca.sum1(W))]
    X = ca.vertcat(ca.vec(Z), ca.vec(W), ca.vec(Om))
    lbz = np.full((nx, N), -np.inf)
    ubz = np.full((nx, N), np.inf)
    for t in prob.targets:
        k = red.state(f"{t.cylinder}.x")
        lbz[k, -1], ubz[k, -1] = (t.position - t.tolerance) / nom[k], (t.position + t.tolerance) / nom[k]
    lbx = np.concatenate([lbz.ravel(order="F"), np.zeros(M * N), -np.ones(N)])
    ubx = np.concatenate([ubz.ravel(order="F"), np.full(M * N, np.inf), np.ones(N)])
    solver = ca.nlpsol("ms", "ipopt", {"x": X, "f": ca.sum2(out["qf"]), "g": ca.vertcat(*gg)},
                       {"ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": 200,
                        "ipopt.print_level": 0, "print_time": False})
    # same warm start: the simulated trajectory at the slot ends
    tb = prob.slot * np.arange(1, N + 1)
    zb = np.column_stack([np.interp(tb, base.result.t, base.result.x[:, k]) for k in red.metadata["kept_states"]])
    wg = np.asarray(g[-M * N:])  # relaxed guess weights
    omg = np.clip([np.mean(base.result["pi.omega_ref"][(base.result.t > i * prob.slot) &
                                                        (base.result.t <= (i + 1) * prob.slot)])
                   for i in range(N)], -topo.n_max, topo.n_max) / topo.n_max
    x_init = np.concatenate([(zb / nom).T.ravel(), wg, omg])
    t0 = time.perf_counter()
    res = solver(x0=x_init, lbx=lbx, ubx=ubx, lbg=np.concatenate([np.zeros(nx * N), np.ones(N)]),
                 ubg=np.concatenate([np.zeros(nx * N), np.ones(N)]))
    st = solver.stats()
    print(f"  multiple shooting (CVODES, forward sensitivities): {st['return_status']}, {st['iter_count']} it, "
          f"{time.perf_counter() - t0:.1f} s, objective {float(res['f']):.1f} J (pumping-rule quadrature)")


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
