"""IEHEC vs conventional on the comparison cycle (thesis 7.4): targets, balances, ranking."""

import numpy as np
import pytest

from iehec_ocp.apps.comparison import PHASES, run_comparison
from iehec_ocp.control.gains import load_gains
from iehec_ocp.io.model_file import load_model

from .conftest import ROOT


@pytest.fixture(scope="module")
def comparison():
    return run_comparison(load_model(ROOT / "models" / "iehec_mass.toml").system,
                          load_model(ROOT / "models" / "conventional_mass.toml").system,
                          load_gains(ROOT / "design" / "thesis_pi.toml"))


def test_both_circuits_reach_every_target(comparison):
    errors = comparison.target_errors()
    assert len(errors) == 8
    for key, err in errors.items():
        assert abs(err) < 5e-3, key


def test_energy_balances_close(comparison):
    for (circuit, phase), acc in comparison.accounts.items():
        assert acc.relative_residual < 1e-4, (circuit, phase)
        assert abs(acc.residual) < 1e-4 * abs(acc.electric["total"]), (circuit, phase)


def test_the_cycle_returns_the_loads(comparison):
    """Lifting stores what lowering releases: the potential-energy change over the cycle is only what the
    target errors leave (m g |error| per cylinder), a small fraction of the lifting phase's."""
    for circuit in ("iehec", "conventional"):
        lifted = comparison.accounts[circuit, "lifting"].stored["potential"]
        lowered = comparison.accounts[circuit, "lowering"].stored["potential"]
        assert lifted > 1e3 and lowered < -1e3  # 500 kg over 0.2 m each: about 2 kJ
        cycle = comparison.accounts[circuit, "cycle"].stored["potential"]
        slack = sum(500.0 * 9.81 * abs(comparison.reached[circuit, 10.0, c] - x)
                    for c, x in comparison.targets[-1][1].items())
        assert abs(cycle) <= slack + 1e-6 * lifted, circuit
        assert abs(lifted + lowered) <= slack + 1e-6 * lifted, circuit


def test_iehec_draws_less_and_nobody_beats_the_bound(comparison):
    e_i = comparison.accounts["iehec", "cycle"].electric["total"]
    e_c = comparison.accounts["conventional", "cycle"].electric["total"]
    assert e_i < e_c
    for circuit in ("iehec", "conventional"):
        for phase in (*PHASES, "cycle"):
            acc = comparison.accounts[circuit, phase]
            assert acc.electric["total"] >= acc.bound
    # the lifting phase raises both loads by the same height in both circuits
    pe = [comparison.accounts[c, "lifting"].stored["potential"] for c in ("iehec", "conventional")]
    assert pe[0] == pytest.approx(pe[1], rel=0.05)


def test_metering_loss_is_the_sum_over_edges_of_q_dp(comparison):
    r = comparison.conventional
    total = r.integral("loss.throttling")[-1]
    by_edge = 0.0
    for valve in ("pv_lift", "pv_tilt"):
        for edge in ("PA", "BT", "PB", "AT"):
            q, dp = r.output(f"{valve}.Q_{edge}"), r.output(f"{valve}.dp_{edge}")
            by_edge += np.trapezoid(q * dp, r.t)
    assert by_edge == pytest.approx(total, rel=1e-3)


def test_metering_losses_per_edge_add_up_to_the_throttling_loss(comparison):
    for (circuit, phase), acc in comparison.accounts.items():
        per_edge = comparison.metering_losses(circuit, phase)
        assert len(per_edge) == 8  # 2 valves x 4 edges, or 8 on/off valves
        assert sum(per_edge.values()) == pytest.approx(acc.losses["throttling"], rel=2e-3), (circuit, phase)


def test_outputs_written(comparison, tmp_path):
    path = comparison.to_csv(tmp_path / "c.csv")
    lines = path.read_text().splitlines()
    assert lines[0].startswith("circuit,phase") and len(lines) == 7
    files = comparison.figures(tmp_path / "fig")
    assert len(files) == 7
    for paths in files.values():
        for p in paths:
            assert p.stat().st_size > 0
    assert "ratio IEHEC / conventional" in comparison.table()
