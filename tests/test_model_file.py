"""Model files: every documented error, unit conversion, round trip, random valid sets."""

import math
import subprocess
import sys
import tomllib

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from iehec_ocp.io.model_file import ModelFileError, load_model
from iehec_ocp.simulation.simulator import Simulator

from .conftest import DEFAULT_MODEL, ROOT

BASE = tomllib.loads(DEFAULT_MODEL.read_text())


def _write(tmp_path, mutate, name="bad.toml"):
    data = tomllib.loads(DEFAULT_MODEL.read_text())
    mutate(data)
    path = tmp_path / name
    path.write_text(tomli_w.dumps(data))
    return path


CASES = {
    "missing key": (lambda d: d["components"]["lift"].pop("bore_mm"), ["lift", "bore_mm", "missing"]),
    "unknown key": (lambda d: d["components"]["lift"].update(bore_m=0.1),
                    ["lift", "bore_m", "unknown", "bore_mm"]),
    "unknown table": (lambda d: d.update(fluids={}), ["fluids", "fluid"]),
    "non-positive volume": (lambda d: d["nodes"]["line1"].update(volume_L=0.0),
                            ["line1", "volume_L", "> 0"]),
    "negative area": (lambda d: d["components"]["tilt"].update(bore_mm=-80.0),
                      ["tilt", "bore_mm", "-80", "> 0"]),
    "rod >= bore": (lambda d: d["components"]["lift"].update(rod_mm=120.0),
                    ["lift", "rod_mm", "120", "bore_mm"]),
    "efficiency > 1": (lambda d: d["components"]["iehec"].update(eta_pump=1.2),
                       ["iehec", "eta_pump", "1.2", "(0, 1]"]),
    "efficiency 0": (lambda d: d["components"]["iehec"].update(eta_vol=0.0),
                     ["eta_vol", "(0, 1]"]),
    "relief order": (lambda d: d["components"]["relief20"].update(crack_bar=300.0),
                     ["relief20", "crack_bar", "300", "relief250"]),
    "precharge above charge relief": (
        lambda d: d["components"]["accumulator"].update(precharge_bar=25.0),
        ["accumulator", "precharge_bar", "25"]),
    "unknown node": (lambda d: d["components"]["cv21"].update(b="hp_relef"),
                     ["cv21", "hp_relef", "hp_relief"]),
    "unknown type": (lambda d: d["components"]["cv21"].update(type="chek_valve"),
                     ["cv21", "chek_valve", "check_valve"]),
    "text instead of number": (lambda d: d["fluid"].update(rho="870"), ["rho", "'870'", "number"]),
    "unknown slot": (lambda d: d["components"]["lift"].update(body="boom"), ["lift", "boom"]),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_model_file_messages(tmp_path, case):
    mutate, words = CASES[case]
    path = _write(tmp_path, mutate)
    with pytest.raises(ModelFileError) as info:
        load_model(path)
    msg = str(info.value)
    assert str(path) in msg
    for w in words:
        assert w in msg, (w, msg)


def test_bad_toml_and_missing_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("[model\nname = 1")
    with pytest.raises(ModelFileError, match="not valid TOML"):
        load_model(p)
    with pytest.raises(ModelFileError, match="cannot read"):
        load_model(tmp_path / "nope.toml")


def test_cli_reports_bad_model_without_traceback(tmp_path):
    path = _write(tmp_path, CASES["rod >= bore"][0])
    proc = subprocess.run([sys.executable, "-m", "iehec_ocp.apps.cli", "simulate", str(path),
                           "--out", str(tmp_path / "out"), "--quiet"],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "rod_mm" in proc.stderr and str(path) in proc.stderr
    assert not (tmp_path / "out" / "results.csv").exists()


def test_units_converted_to_si(model_file):
    s = model_file.system
    assert s.p0[s.param("lift.bore")] == pytest.approx(0.1)
    assert s.p0[s.param("relief250.crack")] == pytest.approx(250e5)
    assert s.p0[s.param("iehec.n_max")] == pytest.approx(3000 * 2 * math.pi / 60)
    assert s.p0[s.param("sv_1A_1.q_nom")] == pytest.approx(30e-3 / 60)
    assert s.p0[s.param("line1.volume")] == pytest.approx(0.4e-3)
    assert s.p0[s.param("iehec.displacement")] == pytest.approx(28e-6)


def test_round_trip_load_save_load(tmp_path, model_file):
    out = model_file.save(tmp_path / "copy.toml")
    again = load_model(out)
    assert again.data == model_file.data
    np.testing.assert_array_equal(again.system.p0, model_file.system.p0)
    assert again.system.state_names == model_file.system.state_names


# ---- property-based: random valid parameter sets --------------------------
RANGES = {
    ("components", "lift", "bore_mm"): (80.0, 125.0),
    ("components", "tilt", "bore_mm"): (63.0, 100.0),
    ("load", "lift", "mass"): (50.0, 800.0),
    ("load", "tilt", "mass"): (50.0, 800.0),
    ("nodes", "line1", "volume_L"): (0.1, 1.0),
    ("nodes", "line2", "volume_L"): (0.1, 1.0),
    ("fluid", "beta_e_bar", None): (7000.0, 16000.0),
    ("components", "iehec", "eta_vol"): (0.85, 1.0),
}


@st.composite
def valid_sets(draw):
    vals = {k: draw(st.floats(lo, hi)) for k, (lo, hi) in RANGES.items()}
    return vals


def _apply(data, vals):
    for (a, b, c), v in vals.items():
        if c is None:
            data[a][b] = v
        else:
            data[a][b][c] = v
    # keep the rods below the bores
    data["components"]["lift"]["rod_mm"] = 0.56 * data["components"]["lift"]["bore_mm"]
    data["components"]["tilt"]["rod_mm"] = 0.56 * data["components"]["tilt"]["bore_mm"]


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(vals=valid_sets())
def test_random_valid_parameters_run_and_stay_bounded(tmp_path_factory, vals):
    from iehec_ocp.control.gains import load_gains
    from iehec_ocp.control.velocity_pi import close_velocity_loop
    from iehec_ocp.model.topology import iehec_topology
    from iehec_ocp.simulation.cycles import thesis_cycle

    tmp = tmp_path_factory.mktemp("h")
    path = _write(tmp, lambda d: _apply(d, vals), "random.toml")
    model = load_model(path)
    # round trip holds for random sets too
    again = load_model(model.save(tmp / "again.toml"))
    assert again.data == model.data
    plant = model.system
    cl = close_velocity_loop(plant, load_gains(ROOT / "design" / "thesis_pi.toml"))
    cyc = thesis_cycle(iehec_topology(plant), duration=1.0)
    r = Simulator(cl, dt_out=2e-3).run(cyc.schedule, 1.0)
    assert np.all(np.isfinite(r.x)) and np.all(np.isfinite(r.y))
    p_atm = plant.p0[plant.param("fluid.p_atm")]
    for n in plant.state_names:
        if n.endswith(".p"):
            p = r.state(n)
            assert p.min() > -p_atm - 0.3e5, n  # not below vapour pressure (0 bar abs)
            assert p.max() < 250e5 + 15e5, n  # not above the relief setting + margin
