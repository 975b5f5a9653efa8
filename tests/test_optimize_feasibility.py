"""``optimize`` refuses a problem whose pressure window cannot be kept (issue 15), before any IPOPT run.

The model's numbers (``models/iehec_mass.toml``): main relief 250 bar, charge pressure 20 bar, holding
pressures of the 500 kg loads 6.2 bar (lift, 100 mm bore) and 9.8 bar (tilt, 80 mm bore).
"""

from __future__ import annotations

import time

import pytest

from iehec_ocp.apps.cli import main

from .conftest import ROOT

TINY = (ROOT / "design" / "ocp_tiny.toml").read_text().replace("../models/", f"{ROOT}/models/")


def _problem(tmp_path, old: str, new: str, extra: str = "") -> str:
    assert old in TINY
    path = tmp_path / "p.toml"
    path.write_text(TINY.replace(old, new) + extra)
    return str(path)


@pytest.mark.parametrize("old, new, extra, fragments", [
    ("p_min_bar = 2.0", "p_min_bar = 300.0", "",
     ["[constraints] p_min_bar = 300.0: infeasible: the pressure window is empty", "relief valve opens at 250 bar",
      "250 bar - 20 bar = 230 bar", "allowed: p_min_bar < 230 bar"]),
    ("relief_margin_bar = 20.0", "relief_margin_bar = 1000.0", "",
     ["[constraints] relief_margin_bar = 1000.0: infeasible: the pressure window is empty",
      "250 bar - 1000 bar = -750 bar is not above p_min_bar = 2 bar", "allowed: relief_margin_bar < 248 bar"]),
    ("relief_margin_bar = 20.0", "relief_margin_bar = 240.0", "",
     ["[constraints] relief_margin_bar = 240.0: infeasible", "= 10 bar is below the charge pressure 20 bar",
      "make-up check valves"]),
    ("relief_margin_bar = 20.0", "relief_margin_bar = 200.0", '[params]\n"load.lift.mass" = 5000.0\n',
     ["[constraints] relief_margin_bar = 200.0: infeasible", "= 50 bar is below the 62.45 bar that holds the load "
      "of lift in its piston chamber (gravity 4.905e+04 N on 78.54 cm^2)", "allowed: relief_margin_bar < 187.5 bar"]),
])
def test_an_impossible_pressure_window_is_exit_2_before_ipopt(tmp_path, capsys, old, new, extra, fragments):
    path = _problem(tmp_path, old, new, extra)
    t0 = time.perf_counter()
    code = main(["optimize", path, "--out", str(tmp_path / "out")])
    seconds = time.perf_counter() - t0
    captured = capsys.readouterr()
    assert code == 2, captured.err
    (line,) = captured.err.splitlines()
    assert line.startswith(f"error: {path}: ") and "Traceback" not in captured.err
    for fragment in fragments:
        assert fragment in line, line
    assert "EXIT" not in captured.out and "relaxed" not in captured.out  # no solver ran
    assert not (tmp_path / "out").exists()
    assert seconds < 30


def test_a_window_the_circuit_can_keep_passes_the_checks():
    """The bundled problems (2 bar to 230 bar) are not refused."""
    from iehec_ocp.io.model_file import load_model
    from iehec_ocp.ocp.feasibility import check_pressure_window
    from iehec_ocp.ocp.problem import load_problem

    for name in ("ocp_tiny", "ocp_comparison", "ocp_asymmetric"):
        problem = load_problem(ROOT / "design" / f"{name}.toml")
        plant = load_model(problem.model).system
        check_pressure_window(problem, plant, plant.x0)


@pytest.mark.parametrize("argv, fragment", [
    (["optimize", "p.toml", "--out", "."], "argument --out: .: is the working folder"),
    (["optimize", "p.toml", "--quick", "--out", "{file}"], "exists and is not a folder"),
])
def test_optimize_options_are_checked_by_argparse(tmp_path, capsys, monkeypatch, argv, fragment):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "f.txt").write_text("x")
    with pytest.raises(SystemExit) as info:
        main([a.format(file=tmp_path / "f.txt") for a in argv])
    assert info.value.code == 2
    assert fragment in capsys.readouterr().err
