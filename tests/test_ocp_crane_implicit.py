"""The crane's mass matrix in the collocation: implicit ``M(q) qdd = Q`` defects against the closed-form solve.

The crane load publishes its Lagrange equations ``M(q) qdd = Q`` as outputs
(``load.mass_matrix.<i><j>``, ``load.generalized_force.<rate>``); with ``[solver] mass_matrix =
"implicit"`` the collocation's rate rows are ``M(q) nominal dz - h Q`` instead of ``dz - h
solve(M, Q) / nominal``.  Both have the same zeros, so the two NLPs have the same optima.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from iehec_ocp.io.model_file import load_model
from iehec_ocp.ocp.models import ConvexifiedModel, mass_matrix_rows
from iehec_ocp.ocp.ocp import Ocp
from iehec_ocp.ocp.pipeline import smooth_guess
from iehec_ocp.ocp.problem import ProblemError, load_problem

from .conftest import ROOT
from .test_ocp_crane import CRANE, TILT_TARGET, TINY


def _text(form: str, pos_mm: float) -> str:
    """The tiny crane problem of :mod:`tests.test_ocp_crane` with ``[solver] mass_matrix = form``."""
    targets = TILT_TARGET.replace("POS", f"{pos_mm:.3f}")
    return (TINY.replace("MODEL", str(CRANE)).replace("TARGETS", targets)
            .replace("max_iter = 300", f'max_iter = 300\nmass_matrix = "{form}"'))


@pytest.fixture(scope="module")
def crane():
    return load_model(CRANE).system


def _ocp(crane, tmp_path, form: str) -> Ocp:
    path = tmp_path / f"tiny_{form}.toml"
    path.write_text(_text(form, crane.initial_value("tilt.x") * 1e3 - 15.0))
    return Ocp(crane, load_problem(path))


def test_mass_matrix_outputs_are_lagranges_equations(crane):
    """``M`` is the Hessian of the kinetic energy in the joint rates, and ``M xdot_rates = Q`` holds for
    the simulator's closed-form derivatives, at a random state (pressures, angles, rates) of the crane."""
    rates, M, Q = mass_matrix_rows(crane)
    assert [crane.state_names[r] for r in rates] == ["crane.omega1", "crane.omega2"]
    qd = crane.x[rates]
    hess = ca.hessian(crane.output_expr("mech.kinetic"), qd)[0]  # T = 1/2 qd' M(q) qd
    fun = ca.Function("f", [crane.x, crane.u, crane.p], [M, Q, hess, crane.xdot[rates]])
    rng = np.random.default_rng(1)
    x = crane.x0 + 0.3 * crane.state_nominal * rng.standard_normal(crane.nx)
    Mv, Qv, Hv, qdd = (np.asarray(v, float) for v in fun(x, crane.u0, crane.p0))
    assert Mv == pytest.approx(Hv, rel=1e-12, abs=1e-9)
    assert Mv @ qdd.ravel() == pytest.approx(Qv.ravel(), rel=1e-9, abs=1e-9 * np.abs(Qv).max())
    assert mass_matrix_rows(load_model(ROOT / "models" / "iehec_mass.toml").system) is None  # no M: explicit


def test_implicit_defects_are_the_explicit_ones_times_the_scaled_mass_matrix(crane, tmp_path):
    """At a random point ``(z, w, om, dz, h)``: the non-rate defects equal the explicit ones, the rate
    rows are ``M(q) nominal (dz - h G) / (M_rr(x0) nominal_r)`` (the round trip through the explicit form)."""
    ocp = _ocp(crane, tmp_path, "implicit")
    s = ocp.setup(log=lambda m: None)
    model, nom = s.model, s.model.state_nominal
    dyn = ConvexifiedModel.build(model, s.modes, s.params, ocp.topology, implicit=True)
    rates, M, _ = mass_matrix_rows(model)
    Mf = ca.Function("M", [model.x, model.p], [ca.substitute(M, model.u, ca.DM(model.u0))])
    rng = np.random.default_rng(2)
    z = model.x0 / nom * (1 + 0.1 * rng.standard_normal(model.nx))
    w = rng.random(len(s.modes))
    w /= w.sum()
    om, h = 0.4, 0.07
    dz = 0.1 * rng.standard_normal(model.nx)
    explicit = dz - h * np.asarray(dyn.G(z, w, om)).ravel()
    implicit = np.asarray(dyn.defect(z, w, om, dz, h)).ravel()
    others = [k for k in range(model.nx) if k not in rates]
    assert implicit[others] == pytest.approx(explicit[others], abs=1e-12)
    Mz, M0 = np.asarray(Mf(z * nom, s.params)), np.asarray(Mf(model.x0, s.params))
    expected = Mz @ (nom[rates] * explicit[rates]) / (np.diag(M0) * nom[rates])
    assert implicit[rates] == pytest.approx(expected, rel=1e-9)


def test_both_forms_have_the_same_relaxed_optimum_on_the_tiny_crane_problem(crane, tmp_path):
    """The explicit relaxed optimum satisfies the implicit defects (to IPOPT's tolerance times the scaled
    mass matrix's norm, < 1e-5) and the implicit NLP started there stays at its energy (0.1 %)."""
    explicit, implicit = (_ocp(crane, tmp_path, form) for form in ("explicit", "implicit"))
    s = explicit.setup(log=lambda m: None)
    nlp_e, nlp_i = explicit.relaxed_nlp(), implicit.relaxed_nlp()
    res_e = nlp_e.solve(smooth_guess(s, nlp_e))
    assert res_e.success, res_e.status
    assert nlp_i.unpack(res_e.primal, {}, 0.0).violation["dynamics"] < 1e-5
    res_i = nlp_i.solve(res_e.primal, lam_g0=res_e.dual_g, lam_x0=res_e.dual_x)
    assert res_i.success, res_i.status
    assert res_i.energy == pytest.approx(res_e.energy, rel=1e-3)


def test_unknown_mass_matrix_form_names_the_key(tmp_path):
    """A ``[solver] mass_matrix`` outside the choices gives a ProblemError naming key and choices."""
    path = tmp_path / "bad.toml"
    path.write_text(_text("symbolic", 700.0))
    with pytest.raises(ProblemError, match=r"mass_matrix.*explicit.*implicit"):
        load_problem(path)
