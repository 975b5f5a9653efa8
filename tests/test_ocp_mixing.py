"""The mixing penalty of the relaxed switching OCP (``[solver] mixing_penalty``).

``rho * sum_i sum_m w[i, m] (1 - w[i, m])`` [J per slot] is added to the relaxed objective so that
the relaxation prefers modes a slot can realise; 0 (the default) leaves the NLP as before.
"""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from iehec_ocp.io.model_file import load_model
from iehec_ocp.ocp.ocp import Ocp
from iehec_ocp.ocp.pipeline import reference_schedules, solve_relaxation
from iehec_ocp.ocp.problem import ProblemError, load_problem

from .conftest import ROOT

TINY = ROOT / "design" / "ocp_tiny.toml"


def _mixing(w: np.ndarray) -> float:
    """``sum w (1 - w)`` of the weights, as the penalty counts them."""
    return float(np.sum(w * (1.0 - w)))


@pytest.fixture(scope="module")
def tiny_setup():
    problem = load_problem(TINY)
    plant = load_model(problem.model).system
    return Ocp(plant, problem).setup(log=lambda m: None)


def _objective(s, rho: float):
    """The relaxed NLP's objective as a function of its variables, with penalty ``rho``."""
    nlp = s.transcription.build(s.model, replace(s.tight, mixing_penalty=rho), s.modes, s.params, s.x0_model)
    return nlp, ca.Function("f", [nlp.nlp["x"]], [nlp.nlp["f"]])


def test_penalty_adds_exactly_rho_times_mixing_and_nothing_at_zero(tiny_setup):
    """At any point the objective differs from the unpenalised one by ``rho sum w (1 - w)``;
    with ``rho = 0`` it is the same function as without the key (the default)."""
    s = tiny_setup
    assert s.tight.mixing_penalty == 0.0  # the file does not set it
    nlp0, f0 = _objective(s, 0.0)
    default = s.transcription.build(s.model, s.tight, s.modes, s.params, s.x0_model)
    f_default = ca.Function("f", [default.nlp["x"]], [default.nlp["f"]])
    _, f7 = _objective(s, 7.0)
    rng = np.random.default_rng(3)
    x = rng.uniform(-1.0, 1.0, nlp0.nlp["x"].numel())
    w = rng.uniform(0.0, 1.0, (s.problem.n_slots, len(s.modes)))
    w /= w.sum(axis=1, keepdims=True)
    n_w = w.size
    k = nlp0.n_state_vars + s.problem.n_slots  # state variables, then Om (N), then W (M x N, column major)
    x[k:k + n_w] = w.ravel()  # W[m, i] column-major == w[i, m] row-major
    assert float(f0(x)) == float(f_default(x))
    assert float(f7(x)) - float(f0(x)) == pytest.approx(7.0 * _mixing(w), rel=1e-9)
    onehot = np.eye(len(s.modes))[rng.integers(0, len(s.modes), s.problem.n_slots)]
    x[k:k + n_w] = onehot.ravel()
    assert float(f7(x)) == pytest.approx(float(f0(x)), abs=1e-9)  # nothing on integer weights


def test_penalty_drives_the_relaxed_weights_towards_integers(tiny_setup):
    """On the tiny problem the relaxation mixes lift and tilt in one slot; warm-started there, the
    penalised relaxation converges with weights closer to one-hot and an energy not below the
    unpenalised optimum (it is a restriction of the same local optimum's neighbourhood)."""
    s = tiny_setup
    relaxed, _ = solve_relaxation(s, reference_schedules(s))
    assert relaxed.success
    assert _mixing(relaxed.weights) > 0.1  # the tiny problem's relaxation does mix
    nlp, _ = _objective(s, 100.0)
    pen = nlp.solve(relaxed.primal)
    assert pen.success, pen.status
    assert _mixing(pen.weights) < _mixing(relaxed.weights) - 0.05
    assert pen.energy >= relaxed.energy - 1e-3 * abs(relaxed.energy)
    assert np.allclose(pen.weights.sum(axis=1), 1.0, atol=1e-6)


def test_negative_penalty_is_refused_with_the_key(tmp_path):
    text = TINY.read_text().replace("../models/", str(ROOT / "models") + "/")
    path = tmp_path / "p.toml"
    path.write_text(text.replace("[solver]", "[solver]\nmixing_penalty = -1.0"))
    with pytest.raises(ProblemError, match="mixing_penalty"):
        load_problem(path)
    path.write_text(text.replace("[solver]", "[solver]\nmixing_penalty = 25.0"))
    assert load_problem(path).mixing_penalty == 25.0
