"""Ctrl-C (issue 15): exit status 130, one line with the simulated time, ``--out`` untouched, no traceback.

A real SIGINT is sent to a subprocess in the middle of a long integration (CVODES, where CasADi turns it
into a failed right-hand side) and of an IPOPT solve (where it stops the solver quietly).
"""

from __future__ import annotations

import io
import os
import re
import signal
import subprocess
import sys
import time

import pytest

import iehec_ocp.io.interrupts as interrupts
from iehec_ocp.io.output_folder import MARKER

from .conftest import DEFAULT_MODEL, ROOT

EARLIER = {MARKER: "written by iehec-ocp simulate\n", "results.csv": "t\n0\n", "energy.txt": "old\n"}


def _interrupt(args: list[str], ready: str, tmp_path, *, after: float = 0.5, env: dict | None = None):
    """Run ``iehec-ocp ARGS``, send SIGINT ``after`` seconds after stdout shows ``ready``; (code, stdout, stderr)."""
    out_log = tmp_path / "stdout.txt"
    with open(out_log, "w") as stdout:
        proc = subprocess.Popen([sys.executable, "-m", "iehec_ocp.apps.cli", *args], stdout=stdout,
                                stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                                env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})},
                                # a shell's background job starts with SIGINT ignored; a terminal's Ctrl-C does not
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        deadline = time.monotonic() + 120
        while ready not in out_log.read_text():
            assert proc.poll() is None, proc.stderr.read()
            assert time.monotonic() < deadline, "the command never got ready"
            time.sleep(0.05)
        time.sleep(after)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    return proc.returncode, out_log.read_text(), err


def _earlier_run(folder):
    folder.mkdir()
    for name, text in EARLIER.items():
        (folder / name).write_text(text)


def _unchanged(folder) -> None:
    assert {p.name: p.read_text() for p in folder.iterdir()} == EARLIER
    assert [p.name for p in folder.parent.iterdir() if p.name.startswith(f".{folder.name}.")] == []


def test_ctrl_c_during_integration(tmp_path):
    out = tmp_path / "out"
    _earlier_run(out)
    code, stdout, err = _interrupt(["simulate", str(DEFAULT_MODEL), "--duration", "2000", "--no-figures",
                                    "--out", str(out)], "model iehec_mass", tmp_path)
    assert code == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err and "rhs" not in err
    lines = [line for line in err.splitlines() if "iehec-ocp" in line]  # the rest: the progress bar
    assert len(lines) == 1, err
    m = re.fullmatch(r"iehec-ocp simulate: interrupted at t = ([0-9.]+) s; nothing written", lines[0])
    assert m and 0 < float(m.group(1)) < 2000, lines[0]
    _unchanged(out)


def test_ctrl_c_during_an_ipopt_solve(tmp_path):
    out = tmp_path / "ocp"
    _earlier_run(out)
    code, stdout, err = _interrupt(["optimize", str(ROOT / "design" / "ocp_tiny.toml"), "--out", str(out)],
                                   "relaxed OCP", tmp_path, after=0.3, env={"IEHEC_OCP_WORKERS": "1"})
    assert code == 130, err
    assert err.splitlines() == ["iehec-ocp optimize: interrupted; nothing written"], err
    assert "integer" not in stdout  # stopped, not carried on with the next stage
    _unchanged(out)


def test_casadi_echo_of_the_interrupt_is_dropped(monkeypatch):
    """CasADi writes 'rhs failed: KeyboardInterrupt' in pieces on sys.stderr; after a SIGINT the line goes."""
    buf = io.StringIO()
    monkeypatch.setattr(sys, "stderr", buf)
    with interrupts.watch_interrupts() as watch:
        sys.stderr.write("before\n")
        monkeypatch.setattr(interrupts, "_count", interrupts._count + 1)  # as the handler does on SIGINT
        assert watch.triggered
        for piece in ("rhsQ failed: ", "KeyboardInterrupt", "\n", "other ", "text\n", "tail"):
            sys.stderr.write(piece)
    assert sys.stderr is buf
    assert buf.getvalue() == "before\nother text\ntail"


def test_the_handler_is_restored(monkeypatch):
    previous = signal.getsignal(signal.SIGINT)
    with interrupts.watch_interrupts(), interrupts.watch_interrupts() as inner:
        assert signal.getsignal(signal.SIGINT) is interrupts._handler
        assert not inner.triggered
    assert signal.getsignal(signal.SIGINT) is previous
    with pytest.raises(interrupts.Interrupted, match="at t = 1.5 s"):
        raise interrupts.Interrupted(1.5)
