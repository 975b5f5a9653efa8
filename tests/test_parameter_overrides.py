"""A parameter overridden through ``params=`` reaches everything, as the same value changed in the model file.

For each parameter the issue names (displacement, eta_pump, eta_regen, eta_vol, n_max, bore, rod,
load mass, on/off valve nominal flow), two runs must agree to 1e-9 relative: one on the default model
with the value passed as a parameter override, one on a model file with that value changed.  Covered:
the open plant, the closed velocity PI loop with its flow feed-forward and speed saturation, the
energy account and its physical bound, trim and the exact linearisation.  Every number the
consumers use is an expression of the parameter vector, so both runs compute the same thing; a number
copied from the file at load time (as the feed-forward's displacement and the bound's efficiency
once were) makes them differ by percents.
"""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
import tomli_w

from iehec_ocp.analysis.linearize import linearize
from iehec_ocp.analysis.trim import trim
from iehec_ocp.control.gains import load_gains
from iehec_ocp.control.velocity_pi import close_velocity_loop
from iehec_ocp.io.model_file import load_model
from iehec_ocp.model.topology import iehec_topology
from iehec_ocp.simulation.cycles import thesis_cycle
from iehec_ocp.simulation.energy import energy_account
from iehec_ocp.simulation.simulator import Simulator

from .conftest import DEFAULT_GAINS, DEFAULT_MODEL

VALVES = [f"sv_{c}{p}_{k}" for c in (1, 2) for p in ("A", "B") for k in (1, 2)]

#: name -> (file edits: (component, key, value in file units), SI overrides)
CASES = {
    "displacement": ([("iehec", "displacement_cm3", 32.0)], {"iehec.displacement": 32e-6}),
    "eta_pump": ([("iehec", "eta_pump", 0.80)], {"iehec.eta_pump": 0.80}),
    "eta_regen": ([("iehec", "eta_regen", 0.70)], {"iehec.eta_regen": 0.70}),
    "eta_vol": ([("iehec", "eta_vol", 0.88)], {"iehec.eta_vol": 0.88}),
    "n_max": ([("iehec", "n_max_rpm", 1200.0)], {"iehec.n_max": 1200.0 * 2 * np.pi / 60}),
    "bore": ([("lift", "bore_mm", 90.0)], {"lift.bore": 0.09}),
    "rod": ([("lift", "rod_mm", 63.0)], {"lift.rod": 0.063}),
    "load_mass": ([("load.lift", "mass", 800.0)], {"load.lift.mass": 800.0}),
    "valve_q_nom": ([(v, "q_nom_lpm", 45.0) for v in VALVES], {f"{v}.q_nom": 45.0e-3 / 60 for v in VALVES}),
}
DURATION = 1.2  # s of the thesis cycle: both cylinders served, one valve reversal of each
RTOL = 1e-9


def _edited_model(tmp_path, edits):
    data = tomllib.loads(DEFAULT_MODEL.read_text())
    for where, key, value in edits:
        table = data["load"][where.split(".", 1)[1]] if where.startswith("load.") else data["components"][where]
        assert key in table, f"{where}.{key} not in the default model"
        table[key] = value
    path = tmp_path / "edited.toml"
    path.write_text(tomli_w.dumps(data))
    return load_model(path).system


def _close(a, b, what):
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.maximum(np.abs(a), np.abs(b))
    err = np.max(np.abs(a - b) / np.where(scale > 0, scale, 1.0), initial=0.0)
    assert err <= RTOL, f"{what}: relative difference {err:.3g}"


@pytest.fixture(scope="module")
def default_plant():
    return load_model(DEFAULT_MODEL).system


@pytest.fixture(scope="module")
def gains():
    return load_gains(DEFAULT_GAINS)


def _closed_loop_run(plant, gains, params):
    loop = close_velocity_loop(plant, gains)
    cyc = thesis_cycle(iehec_topology(plant), duration=DURATION)
    return Simulator(loop, rtol=1e-6, atol=1e-6).run(cyc.schedule, cyc.duration, params=params)


@pytest.mark.parametrize("case", sorted(CASES))
def test_override_equals_file_change(case, tmp_path, default_plant, gains):
    edits, overrides = CASES[case]
    edited = _edited_model(tmp_path, edits)
    p_override = default_plant.params_with(overrides)
    _close(p_override, edited.p0, "parameter vector")
    assert not np.allclose(p_override, default_plant.p0), "the case changes no parameter"

    # closed loop with feed-forward: states, every energy quadrature, the account and its bound
    r_o = _closed_loop_run(default_plant, gains, overrides)
    r_f = _closed_loop_run(edited, gains, None)
    _close(r_o.x[-1], r_f.x[-1], "final state of the closed loop")
    _close(r_o.q[-1], r_f.q[-1], "energy and volume quadratures")
    _close(r_o["pi.omega_ff"], r_f["pi.omega_ff"], "flow feed-forward")
    a_o, a_f = energy_account(r_o), energy_account(r_f)
    _close([a_o.bound, a_o.electric["iehec"], a_o.residual], [a_f.bound, a_f.electric["iehec"], a_f.residual],
           "energy account and physical bound")

    # trim and the exact linearisation at a lowering operating point of the lift
    op_o = trim(default_plant, cylinder="lift", speed=-0.04, position=0.25, params=overrides)
    op_f = trim(edited, cylinder="lift", speed=-0.04, position=0.25)
    _close(op_o.x, op_f.x, "trimmed state")
    _close(op_o.u, op_f.u, "trimmed inputs")
    G_o = linearize(default_plant, op_o, ["iehec.omega_ref"], ["lift.v"])
    G_f = linearize(edited, op_f, ["iehec.omega_ref"], ["lift.v"])
    for m in ("A", "B", "C", "D"):
        _close(getattr(G_o, m), getattr(G_f, m), f"linear model {m}")


def test_feedforward_follows_the_displacement(default_plant, gains):
    """The feed-forward speed is Q_ref / (V_p eta_vol) of the overridden pump (Eq. 3.2 inverted)."""
    loop = close_velocity_loop(default_plant, gains)
    x = loop.x0.copy()
    u = loop.inputs_with({"lift.v_ref": 0.1, **{f"sv_1A_{k}.U_in": 10.0 for k in (1, 2)},
                          **{f"sv_1B_{k}.U_in": 10.0 for k in (1, 2)}})
    for disp in (20e-6, 28e-6, 40e-6):
        p = loop.params_with({"iehec.displacement": disp})
        ff = loop.evaluate_outputs(x, u, p)["pi.omega_ff"]
        area = np.pi / 4 * 0.1**2
        expected = area * 0.1 / (disp / (2 * np.pi) * 0.95)
        assert ff == pytest.approx(expected, rel=1e-12)
