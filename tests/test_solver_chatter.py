"""CasADi's solver warnings on the command line are captured and counted, everything else passes."""

from __future__ import annotations

import io
import sys

import casadi as ca

from iehec_ocp.io.solver_chatter import SolverChatter


def _failing_kinsol() -> ca.Function:
    z = ca.SX.sym("z")
    rf = ca.Function("f", [z], [z**2 + 1.0])  # no real root: KINSOL fails and CasADi warns
    return ca.rootfinder("g", "kinsol", rf, {"error_on_fail": False, "verbose": False,
                                             "disable_internal_warnings": True})


def test_a_failing_kinsol_solve_is_counted_not_printed(monkeypatch):
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    G = _failing_kinsol()
    with SolverChatter() as chatter:
        print("progress 1/2", file=sys.stderr)
        G(0.5)
        sys.stderr.write("\rbar 50%")  # a progress bar's partial line passes at once
        sys.stderr.write("\rbar 100%\n")
        print("Cannot converge? no, a plain line starting with C", file=sys.stderr)
    text = err.getvalue()
    assert "KINSol" not in text and "WARNING" not in text, text
    assert "progress 1/2\n" in text and "\rbar 50%\rbar 100%\n" in text
    assert "Cannot converge? no, a plain line starting with C\n" in text
    assert chatter.counts["KINSol"] >= 1 and len(chatter.messages) == sum(chatter.counts.values())
    assert chatter.summary().startswith(f"{len(chatter.messages)} solver warnings captured (KINSol")
    assert sys.stderr is err  # restored


def test_verbose_shows_everything(monkeypatch):
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    with SolverChatter(verbose=True) as chatter:
        _failing_kinsol()(0.5)
    assert "KINSol" in err.getvalue()
    assert chatter.summary() == ""


def test_an_unfinished_block_is_not_swallowed(monkeypatch):
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    with SolverChatter() as chatter:
        sys.stderr.write("CasADi - but no source location follows\n")
    assert err.getvalue() == "CasADi - but no source location follows\n"
    assert not chatter.messages


def test_a_nan_residual_in_kinsol_is_counted_not_printed(monkeypatch):
    """KINSOL's ``func failed: ... not-a-number`` lines (a residual that is NaN) are one captured message."""
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    z = ca.SX.sym("z")
    G = ca.rootfinder("g", "kinsol", ca.Function("f", [z], [ca.sqrt(z) - 1.0]), {"error_on_fail": False})
    with SolverChatter() as chatter:
        print("before", file=sys.stderr)
        G(-4.0)  # sqrt of a negative number: NaN at the first call
        G(-9.0)
        print("func failed is only a block with its colon-space; this line is plain", file=sys.stderr)
        print("after", file=sys.stderr)
    text = err.getvalue()
    assert "not-a-number" not in text and "func failed: " not in text, text
    assert "The system function failed" not in text, text
    assert text.startswith("before\n") and text.endswith("after\n")
    assert "this line is plain\n" in text
    assert chatter.counts["KINSol"] >= 2, chatter.counts
    assert all("not-a-number" in m for m in chatter.messages if m.startswith("func failed: "))
