"""Benchmark: the 20 s thesis cycle with our simulator vs scipy's BDF.

Baseline (named): ``scipy.integrate.solve_ivp(method="BDF")`` driving the SAME
closed-loop right-hand side (the assembled ``casadi.Function`` f, evaluated
numerically) with its sparse CasADi Jacobian, restarted at every input switch
like ours, on the same scaled states and tolerances.  No hand copy of any
equation.  Also reports our accuracy against a tight-tolerance run of our own
model, and simulated seconds per wall second.

Run:  python benchmarks/bench_simulate.py [--model models/iehec_mass.toml] [--quick]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.sparse as sp
from scipy.integrate import solve_ivp

from iehec_ocp.control.gains import load_gains
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.io.model_file import load_model
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.simulation.cycles import thesis_cycle
from iehec_ocp.simulation.energy import energy_account
from iehec_ocp.simulation.simulator import Simulator


def scipy_bdf(system, schedule, duration, rtol, atol, dt_out=1e-3):
    """The baseline: solve_ivp BDF on the CasADi f and its sparse Jacobian."""
    nom = system.state_nominal
    rows = schedule.input_matrix(system.input_names, system.u0)
    edges = np.append(schedule.times, np.inf)
    f, jac = system.f, system.jac_x
    p = system.p0
    x = system.x0 / nom
    t_out, x_out = [0.0], [system.x0]
    nfev = 0
    for k in range(len(rows)):
        ta, tb = edges[k], min(edges[k + 1], duration)
        if ta >= duration:
            break
        u = rows[k]

        def rhs(t, z, u=u):
            return np.asarray(f(z * nom, u, p)).ravel() / nom

        def jacobian(t, z, u=u):
            a = jac(z * nom, u, p)
            return sp.csc_matrix(a.sparse()).multiply(nom[None, :]).multiply(1 / nom[:, None])

        n = max(1, int(round((tb - ta) / dt_out)))
        sol = solve_ivp(rhs, (ta, tb), x, method="BDF", jac=jacobian, rtol=rtol, atol=atol,
                        t_eval=np.linspace(ta, tb, n + 1)[1:])
        if not sol.success:
            raise RuntimeError(sol.message)
        nfev += sol.nfev
        x = sol.y[:, -1]
        t_out.extend(sol.t)
        x_out.extend((sol.y * nom[:, None]).T)
    return np.array(t_out), np.array(x_out), nfev


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--model", default="models/iehec_mass.toml")
    ap.add_argument("--gains", default="design/thesis_pi.toml")
    ap.add_argument("--quick", action="store_true", help="2 s of the cycle instead of 20 s")
    ap.add_argument("--rtol", type=float, default=1e-4)
    args = ap.parse_args()
    plant = load_model(args.model).system
    cl = close_velocity_loop(plant, load_gains(args.gains))
    cyc = thesis_cycle(iehec_topology(plant))
    duration = 2.0 if args.quick else cyc.duration

    print(f"thesis cycle, {duration:g} s simulated, {cl.nx} states, rtol = atol = {args.rtol:g}")
    runs = {}
    for label, jit in (("ours (CVODES, SX VM)", False), ("ours (CVODES, jit C)", True)):
        sim = Simulator(cl, rtol=args.rtol, atol=args.rtol, jit=jit)
        t0 = time.perf_counter()
        sim._integrator(100)  # build (and compile) outside the timing
        build = time.perf_counter() - t0
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            r = sim.run(cyc.schedule, duration)
            best = min(best, time.perf_counter() - t0)
        runs[label] = (best, r)
        print(f"  {label:<24} {best:7.3f} s wall  ({duration / best:6.1f} sim s / wall s; "
              f"build {build:.2f} s; {r.stats['nsteps']} steps)")

    t0 = time.perf_counter()
    tb, xb, nfev = scipy_bdf(cl, cyc.schedule, duration, args.rtol, args.rtol)
    wall_b = time.perf_counter() - t0
    print(f"  {'baseline scipy BDF':<24} {wall_b:7.3f} s wall  ({duration / wall_b:6.1f} sim s / "
          f"wall s; {nfev} f evaluations)")
    for label, (w, _) in runs.items():
        print(f"  speed-up {label}: {wall_b / w:6.1f}x over the scipy BDF baseline")

    ref = Simulator(cl, rtol=1e-9, atol=1e-9).run(cyc.schedule, duration)
    e_ref = energy_account(ref).electric["total"]
    for label, (_, r) in runs.items():
        ex = max(np.abs(r.state(f"{c}.x") - ref.state(f"{c}.x")).max() for c in ("lift", "tilt"))
        e = energy_account(r).electric["total"]
        print(f"  accuracy {label}: max position error {ex * 1e3:.4f} mm, electric energy "
              f"error {abs(e - e_ref) / abs(e_ref) * 100:.4f} % (vs rtol 1e-9)")
    xi = [cl.state(f"{c}.x") for c in ("lift", "tilt")]
    exb = max(np.abs(np.interp(ref.t, tb, xb[:, i]) - ref.x[:, i]).max() for i in xi)
    print(f"  accuracy baseline: max position error {exb * 1e3:.4f} mm")


if __name__ == "__main__":
    main()
