"""Velocity-PI tuning over an operating grid and its nonlinear verification."""

import subprocess
import sys
import warnings

import numpy as np
import pytest

from iehec_ocp.control.gains import load_gains
from iehec_ocp.tuning.run import run_tuning
from iehec_ocp.tuning.spec import TuningSpecError, load_tuning_spec

from .conftest import ROOT

SPEC = """
[tuning]
name = "{name}"
model = "{root}/models/iehec_mass.toml"
method = "{method}"
Ms_max = 1.4
hand_gains = "{root}/design/thesis_pi.toml"
output = "{out}/{name}_gains.toml"
max_evaluations = 14
[grid]
cylinders = ["lift", "tilt"]
directions = [1, -1]
positions = [0.5]
masses = [500.0]
speed = 0.05
[verify]
step = 0.005
step_duration = 0.4
cycle_duration = {cycle}
"""


def _spec(tmp_path, method, cycle=15.0, name="t"):
    p = tmp_path / f"{name}.toml"
    p.write_text(SPEC.format(name=name, root=ROOT, method=method, out=tmp_path, cycle=cycle))
    return load_tuning_spec(p)


@pytest.fixture(scope="module")
def migo(tmp_path_factory):
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    return run_tuning(_spec(tmp_path_factory.mktemp("m"), "migo"), verify=True, progress=False)


def _ms_numpy(G, kp, ki):
    """Maximum sensitivity from the state-space matrices, independently of python-control."""
    w = np.logspace(-1, 5, 20000)
    A, B, C, D = (np.asarray(M) for M in (G.A, G.B, G.C, G.D))
    n = A.shape[0]
    g = np.array([(C @ np.linalg.solve(1j * wk * np.eye(n) - A, B) + D)[0, 0] for wk in w])
    L = g * (kp + ki / (1j * w))
    return np.max(1 / np.abs(1 + L))


def test_robust_gains_respect_ms_at_every_grid_point(migo):
    assert len(migo.points) == 4
    for G in migo.plants:
        assert _ms_numpy(G, migo.design.gains.kp, migo.design.gains.ki) <= 1.4 + 2e-3
    # the schedule's per-point gains also respect the bound, each at its own point
    for pt, G in zip(migo.points, migo.plants, strict=True):
        d = migo.schedule[pt]
        assert _ms_numpy(G, d.gains.kp, d.gains.ki) <= 1.4 + 2e-3
        assert d.gains.ki >= migo.design.gains.ki * (1 - 1e-6)  # a point alone admits at least the robust Ki


def test_linear_prediction_matches_nonlinear_steps(migo):
    assert len(migo.steps) == 4
    for s in migo.steps:
        assert s["iae"] == pytest.approx(s["iae_linear"], rel=0.2), s["point"]
        assert abs(s["overshoot"] - s["overshoot_linear"]) < 0.1, s["point"]
        # the velocity reaches the new reference
        assert s["v"][-1] == pytest.approx(0.005, rel=0.05)


def test_migo_gains_stable_on_nonlinear_cycle(migo):
    assert migo.cycle["growth_tuned"] < 1.2  # no growing oscillation between identical periods
    assert np.isfinite(migo.cycle["iae_tuned"])


def test_cycle_iae_tuning_beats_hand_gains_and_stays_robust(tmp_path):
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    res = run_tuning(_spec(tmp_path, "cycle_iae", name="c"), verify=True, progress=False)
    assert res.cycle["iae_tuned"] <= res.cycle["iae_hand"]
    assert res.cycle["growth_tuned"] < 1.2
    for G in res.plants:
        assert _ms_numpy(G, res.design.gains.kp, res.design.gains.ki) <= 1.4 + 2e-3
    files = res.write(tmp_path / "out")
    g = load_gains(files["gains"])
    assert g.kp == pytest.approx(res.design.gains.kp) and g.ki == pytest.approx(res.design.gains.ki)
    assert files["csv"].read_text().count("\n") == 5


@pytest.mark.parametrize("text, words", [
    ("[tuning]\nname='x'\nmodel='m.toml'\nmethod='pid'\n", ["method", "pid"]),
    ("[tuning]\nname='x'\nmodel='m.toml'\nMs_max=0.9\n", ["Ms_max", "0.9"]),
    ("[tuning]\nname='x'\n", ["[tuning] model: missing key"]),
    ("[tuning]\nname='x'\nmodel='m.toml'\n[grid]\nspeed=0.5\n", ["speed", "0.15"]),
    ("[tunning]\n", ["unknown table"]),
])
def test_spec_errors(tmp_path, text, words):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(TuningSpecError) as info:
        load_tuning_spec(p)
    for w in [str(p), *words]:
        assert w in str(info.value)


def test_cli_tune_and_linearize(tmp_path):
    spec = _spec(tmp_path, "phase_margin", name="pm")
    proc = subprocess.run([sys.executable, "-m", "iehec_ocp.apps.cli", "tune", str(spec.source), "--no-verify",
                           "--out", str(tmp_path / "o")], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "o" / "pm_gains.toml").exists()
    assert not (tmp_path / "pm_gains.toml").exists()  # the spec's output only with --write-gains
    assert (tmp_path / "o" / "figures" / "pm_bode.png").stat().st_size > 0
    proc = subprocess.run([sys.executable, "-m", "iehec_ocp.apps.cli", "linearize", "models/iehec_mass.toml",
                           "--out", str(tmp_path / "l")], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "hydraulic natural frequency" in proc.stdout
    assert (tmp_path / "l" / "nyquist.pdf").stat().st_size > 0


def test_tune_writes_the_spec_output_only_when_told(tmp_path, capsys):
    """--write-gains writes the spec's [tuning] output (relative to the spec), whole; without an output key
    it is refused before the run; --out is replaced whole."""
    from iehec_ocp.apps.cli import main

    spec = _spec(tmp_path, "phase_margin", name="pm")
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "stale.txt").write_text("from an earlier run")
    (tmp_path / "o" / ".iehec-ocp-output").write_text("")
    assert main(["tune", str(spec.source), "--no-verify", "--write-gains", "--out", str(tmp_path / "o")]) == 0
    assert load_gains(tmp_path / "pm_gains.toml").kp == pytest.approx(load_gains(tmp_path / "o" / "pm_gains.toml").kp)
    assert not (tmp_path / "o" / "stale.txt").exists()
    assert "(--write-gains)" in capsys.readouterr().out
    bare = tmp_path / "bare.toml"
    bare.write_text(spec.source.read_text().replace(f'output = "{tmp_path}/pm_gains.toml"\n', ""))
    assert main(["tune", str(bare), "--write-gains", "--out", str(tmp_path / "o2")]) == 2
    assert "has no [tuning] output" in capsys.readouterr().err
    assert not (tmp_path / "o2").exists()


def test_trim_and_loop_plant_on_the_crane():
    """The same trim and linearisation work on the crane load (joint states carry the motion)."""
    import math

    import control

    from iehec_ocp.analysis.linearize import trim
    from iehec_ocp.io.model_file import load_model
    from iehec_ocp.tuning.run import velocity_plant
    from iehec_ocp.tuning.spec import GridPoint

    warnings.filterwarnings("ignore", category=RuntimeWarning)
    crane = load_model(ROOT / "models" / "iehec_crane.toml").system
    op = trim(crane, cylinder="lift", speed=0.05, position=0.25)
    y = crane.evaluate_outputs(op.x, op.u, op.p)
    assert y["lift.x"] == pytest.approx(0.25, abs=1e-9) and y["lift.v"] == pytest.approx(0.05, abs=1e-9)
    assert op.residual < 1e-8
    # steady extension: the pump delivers A_A v into line 1 (Eq. 3.2)
    a_a = math.pi / 4 * 0.1**2
    assert op.input("iehec.omega_ref") == pytest.approx(a_a * 0.05 / (28e-6 / (2 * math.pi) * 0.95), rel=1e-6)
    # the boom is far heavier than the 500 kg mass: a much lower, lightly damped resonance
    G, _ = velocity_plant(crane, GridPoint("lift", 1, 0.5, 1.0), 0.05)
    poles = control.poles(G)
    assert np.all(poles.real < 0)
    osc = poles[np.abs(poles.imag) > 1e-3]
    assert 5 < np.abs(osc).min() < 100


def test_migo_on_the_crane_grid_is_the_committed_pure_integral_controller(tmp_path):
    """Two crane points, one of them the active point of the committed 24-point design (regression:
    "no PI gains with Ki > 0" with slycot installed)."""
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    p = tmp_path / "crane.toml"
    p.write_text(f"""
[tuning]
name = "crane"
model = "{ROOT}/models/iehec_crane.toml"
method = "migo"
Ms_max = 1.4
[grid]
cylinders = ["lift", "tilt"]
directions = [-1]
positions = [0.9]
masses = [250.0]
speed = 0.05
""")
    res = run_tuning(load_tuning_spec(p), verify=False, progress=False)
    committed = load_gains(ROOT / "design" / "velocity_pi_crane_tuned.toml")
    assert res.design.gains.kp == 0.0
    assert res.design.gains.ki == pytest.approx(committed.ki, rel=5e-3)
    assert max(m.Ms for m in res.metrics) == pytest.approx(1.4, abs=2e-3)
    assert all(m.stable for m in res.metrics)
