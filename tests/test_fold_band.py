"""The boundary search of the envelope tuning and the critical load band.

A synthetic family plants a fold (no steady state above a load that moves with the speed; a real
pole that runs into the origin as the load approaches it, so ``Ms`` of a fixed PI grows without
bound there): the boundary search finds the fold, the certificate holds at the points just inside
it (``fold_margin = 0``) or at the edges of the excluded band, and lists what it excludes.  On the
circuit, the band is where the model says: the PO check valves' critical load region of lift
lifting, a stable branch whose slow pole runs into the origin and then ends.
"""

from __future__ import annotations

import math
import warnings

import control
import numpy as np
import pytest

from iehec_ocp.io.model_file import load_model
from iehec_ocp.tuning.envelope import (
    CriticalLoadError,
    Envelope,
    EnvelopePoint,
    InfeasiblePointError,
    make_envelope,
)
from iehec_ocp.tuning.fold_band import fold_edges
from iehec_ocp.tuning.fold_search import folds_on_line, nearest_folds, same_branch
from iehec_ocp.tuning.loop_response import LoopResponse
from iehec_ocp.tuning.robust import EnvelopeProblem, RefineOptions, certify, gains_function

K, TAU, P0 = 2e-4, 0.02, 300.0
GAINS = (300.0, 15000.0)


def m_fold(speed: float) -> float:
    """The planted fold: no steady state above this load (unit box), moving with the speed."""
    return 0.6 + 0.2 * speed


def pole(p: EnvelopePoint) -> float:
    """The slow real pole [1/s]: runs into the origin as the load approaches the fold (a saddle-node, sqrt)."""
    return P0 * math.sqrt(max(m_fold(p.speed) - p.mass, 0.0)) + 1e-6


def plant(p: EnvelopePoint, params: dict) -> control.TransferFunction:
    if p.mass > m_fold(p.speed):
        raise InfeasiblePointError(f"no steady state at {p.label}")
    a = pole(p)
    return control.tf([K * a], np.polymul([1.0, a], [TAU, 1.0]))  # static gain K on the whole branch


def ms_numpy(p: EnvelopePoint, kp: float, ki: float) -> float:
    """Ms of the PI loop around the family by numpy polynomials on a dense grid (independent of the package)."""
    a = pole(p)
    den = np.polymul([1.0, a], [TAU, 1.0])
    if np.any(np.roots(np.polyadd(np.polymul([1.0, 0.0], den), np.polymul([kp, ki], [K * a]))).real >= 0):
        return math.inf
    s = 1j * np.logspace(-3, 4, 40001)
    return float(np.max(1 / np.abs(1 + K * a / np.polyval(den, s) * (kp + ki / s))))


def problem(fold_margin: float) -> EnvelopeProblem:
    env = Envelope({("syn", 1): (0.0, 1.0)}, (0.0, 1.0), (0.1, 1.0), fold_margin=fold_margin)
    return EnvelopeProblem(None, env, plant=plant)


OPTS = RefineOptions(n_sample=24, n_starts=2, max_local=30, final_factor=1, fold_lines=4, seed=3)


def test_fold_search_finds_a_planted_fold_and_follows_a_branch():
    def branch(case, z):
        return None if z[2] > m_fold(z[0]) else 1.0 + 0.01 * z[2]  # a slow drift of the static gain: one branch

    folds = folds_on_line(branch, "a", [0.5, 0.5, 0.0], 2, 0.0, 1.0, n_scan=5, tol=1e-4)
    assert len(folds) == 1 and folds[0].side == -1
    assert folds[0].value == pytest.approx(m_fold(0.5), abs=1e-4)
    assert nearest_folds(branch, "a", [0.5, 0.5, 0.6], 2, 0.4, 0.9, tol=1e-4) == [pytest.approx(0.7, abs=1e-4)]
    assert nearest_folds(branch, "a", [0.5, 0.5, 0.3], 2, 0.2, 0.5, tol=1e-4) == []
    # a jump of the static gain is a change of branch (the other side of the PO check valves' fold)
    assert not same_branch(7.9e-4, 2.3e-4, 1.5) and same_branch(7.9e-4, 7.8e-4, 1.5) and not same_branch(None, 1, 1.5)
    two = folds_on_line(lambda c, z: 1.0 if z[2] < 0.5 else 3.0, "a", [0, 0, 0], 2, 0.0, 1.0, n_scan=3, tol=1e-4)
    assert sorted(f.side for f in two) == [-1, 1] and all(f.value == pytest.approx(0.5, abs=1e-4) for f in two)


def test_certificate_includes_the_points_just_inside_a_planted_fold():
    prob = problem(0.0)
    cert = certify(prob, _gains(), OPTS)
    tol = prob.fold_tol * 0.9
    assert cert.folds and all(abs(m - m_fold(p.speed)) < tol for p, m in cert.folds), cert.folds
    # the worst Ms is at a last stable point next to the fold, checked independently
    w = cert.nominal.point
    assert m_fold(w.speed) - w.mass < 2 * tol, cert.table()
    assert cert.nominal.value == pytest.approx(ms_numpy(w, *GAINS), rel=2e-3)
    # far above what the sample and the local searches alone find: the fold is a thin sliver
    alone = certify(problem(0.0), _gains(), RefineOptions(**{**OPTS.__dict__, "fold_lines": 0}))
    assert cert.nominal.value > alone.nominal.value + 0.5, (cert.nominal.value, alone.nominal.value)
    assert not cert.band and "last stable points next to the folds" in cert.table()


def test_critical_load_band_is_excluded_and_its_edges_are_certified():
    f = 0.1
    prob = problem(f)
    near = [EnvelopePoint("syn", 1, v, 0.5, round(m_fold(v) - 1e-4, 10)) for v in (0.2, 0.7)]
    for p in near:  # visited points next to the fold (as a search meets them): the certificate re-evaluates them
        prob.response(p)
    cert = certify(prob, _gains(), OPTS)
    # the points inside the band whose Ms exceeds the bound are excluded with the fold's load
    assert cert.band and all(why.startswith("critical load band") for _, why in cert.band)
    assert set(near) <= {p for p, _ in cert.band}
    assert all(m_fold(p.speed) * (1 - f) < p.mass + 1e-9 for p, _ in cert.band)
    # the edges lie a fraction f of the fold's load below it, and Ms there is the package's and numpy's
    edges = [(p, v) for p, v in cert.edges]
    assert edges and all(abs(p.mass - m_fold(p.speed) * (1 - f)) < 3 * prob.fold_tol for p, _ in edges)
    for p, v in edges:
        assert v == pytest.approx(ms_numpy(p, *GAINS), rel=2e-3)
    # the worst Ms certified covers the band's edges; above the bound it could only be outside the band
    w = cert.nominal.point
    assert cert.nominal.value >= max(v for _, v in edges) - 1e-9
    assert cert.nominal.value <= 1.4 or prob.fold_near(w) is None
    # the band test itself
    mf = prob.fold_near(EnvelopePoint("syn", 1, 0.5, 0.5, 0.97 * m_fold(0.5)))  # bisected only until decided
    assert mf is not None and 0.97 * m_fold(0.5) < mf < 0.97 * m_fold(0.5) / (1 - f)
    assert prob.fold_near(EnvelopePoint("syn", 1, 0.5, 0.5, 0.8 * m_fold(0.5))) is None
    with pytest.raises(CriticalLoadError, match="critical load band"):
        prob.ms(EnvelopePoint("syn", 1, 0.5, 0.5, m_fold(0.5) - 1e-4), gains_function(_gains()))
    d = cert.as_dict()
    assert d["fold_margin"] == f and d["critical_load_band"] and d["band_edges"] and d["folds"]


def _gains():
    from iehec_ocp.control.gains import PIGains
    return PIGains(*GAINS)


@pytest.fixture(scope="module")
def circuit():
    return load_model("models/iehec_mass.toml").system


def test_critical_load_band_of_the_circuit_is_where_the_model_has_a_fold(circuit):
    """Lift lifting at 0.031 m/s, 5 % stroke: the stable branch ends between 150 and 300 kg (PO check valves)."""
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    env = make_envelope(circuit, cylinders=["lift"], directions=[1], speed_min=0.02, speed_max="limit",
                        positions=(0.05, 0.95), masses=(150.0, 300.0), fold_margin=0.05)
    prob = EnvelopeProblem(circuit, env)
    folds = fold_edges(prob, [()], 0, n_scan=4, through=[EnvelopePoint("lift", 1, 0.0312, 0.05, 200.0)])
    ends = [(p, m) for p, m in folds.folds if p.mass < m]  # a stable branch below the fold
    assert ends, folds.folds
    last, m_f = ends[0]
    tol = prob.fold_tol * 150.0
    assert abs(last.mass - m_f) < tol
    # just beyond the fold: no stable steady state on this branch (none at all, or the other branch's gain)
    beyond = EnvelopePoint("lift", 1, 0.0312, 0.05, m_f + 2 * tol)
    assert not same_branch(prob.branch(beyond), prob.branch(last), 1.5)
    # approaching it, a real pole runs towards the origin (a saddle-node: det A -> 0) and Ms of fixed gains grows
    rs = [LoopResponse(prob.plant(EnvelopePoint("lift", 1, 0.0312, 0.05, m), {})) for m in (m_f - 10.0, m_f - 1.0,
                                                                                            m_f - 5 * tol)]
    dets = [abs(np.prod(r.poles)) for r in rs]
    assert dets[2] < 0.5 * dets[1] < 0.5 * dets[0] and all(r.open_loop_stable for r in rs), dets
    ms = [r.ms(163.0, 7531.0)[0] for r in rs]
    assert ms[0] < ms[1] < ms[2], ms
    # the band: within 5 % of the fold's load; its edge is outside, stable and on the same branch
    inside = EnvelopePoint("lift", 1, 0.0312, 0.05, m_f * 0.97)
    assert inside.mass < prob.fold_near(inside) < inside.mass / 0.95
    edge = [e for e in folds.edges if e.mass < m_f][0]
    assert edge.mass == pytest.approx(m_f * 0.95, abs=3 * tol)
    assert prob.fold_near(edge) is None and same_branch(prob.branch(edge), prob.branch(last), 1.5)


def test_fold_margin_in_the_spec_reaches_the_envelope_and_is_checked(tmp_path, circuit):
    from pathlib import Path

    from iehec_ocp.tuning.envelope_run import envelope_problem
    from iehec_ocp.tuning.spec import TuningSpecError, load_tuning_spec

    text = Path("design/tune_velocity_pi.toml").read_text()
    assert "fold_margin = 0.05" in text
    good = tmp_path / "design" / "x.toml"
    good.parent.mkdir()
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "iehec_mass.toml").write_text(Path("models/iehec_mass.toml").read_text())
    good.write_text(text.replace("fold_margin = 0.05", "fold_margin = 0.1"))
    env = envelope_problem(load_tuning_spec(good), circuit).envelope
    assert env.fold_margin == 0.1 and "within 10 % of the load at a fold" in env.describe()
    good.write_text(text.replace("fold_margin = 0.05", ""))
    assert envelope_problem(load_tuning_spec(good), circuit).envelope.fold_margin == 0.05  # the default
    good.write_text(text.replace("fold_margin = 0.05", "fold_margin = 0.7"))
    with pytest.raises(TuningSpecError, match=r"\[envelope\] fold_margin = 0.7.*allowed: in \[0, 0.5\)"):
        load_tuning_spec(good)
