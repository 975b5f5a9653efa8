"""The one-command report and the sweep command."""

import re
import subprocess
import sys
from html.parser import HTMLParser

import pytest

from .conftest import ROOT


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.links = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.links.append(a["src"])
        if tag == "a" and not a.get("href", "#").startswith("#"):
            self.links.append(a["href"])


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    proc = subprocess.run([sys.executable, "-m", "iehec_ocp.apps.cli", "report", "--quick", "--out", str(out)],
                          capture_output=True, text=True, cwd=ROOT, timeout=1500)
    return out, proc


def test_quick_report_runs_end_to_end(quick_report):
    out, proc = quick_report
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    # progress per study
    assert len(re.findall(r"^\[\d+/\d+\] .* \.\.\.$", proc.stdout, flags=re.M)) >= 5


def test_every_referenced_file_exists_and_is_not_empty(quick_report):
    out, _ = quick_report
    html = (out / "index.html").read_text()
    parser = _Links()
    parser.feed(html)
    figures = [s for s in parser.links if s.endswith(".png")]
    tables = [s for s in parser.links if s.endswith(".csv")]
    assert len(figures) >= 20 and len(tables) >= 6
    for rel in parser.links:
        path = out / rel
        assert path.exists() and path.stat().st_size > 0, rel
    for rel in figures:  # every PNG has its PDF
        assert (out / rel).with_suffix(".pdf").stat().st_size > 0
    for needle in ("Fig. 7.1", "Fig. 7.7", "Fig. 7.10", "Package versions", "casadi", "iehec_mass.toml",
                   "beta_e_bar"):
        assert needle in html, needle


def test_sweep_command_reports_failed_cases(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nname = "m"\nfunction = "iehec_ocp.apps.sweep.cases:comparison_energy"\n'
                    '[grid]\nmass = [-1.0, 300.0]\n')
    proc = subprocess.run([sys.executable, "-m", "iehec_ocp.apps.cli", "sweep", str(spec), "--workers", "2",
                           "--out", str(tmp_path / "o")], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 1, proc.stderr  # issue 15: a sweep with a failed case exits 1, with the count
    assert "iehec-ocp sweep: error: 1 of 2 cases failed" in proc.stderr and "Traceback" not in proc.stderr
    rows = (tmp_path / "o" / "m.csv").read_text().splitlines()
    assert len(rows) == 3
    failed = [r for r in rows[1:] if "failed" in r]
    assert len(failed) == 1 and "mass = -1.0 must be > 0" in failed[0]
    ok = [r for r in rows[1:] if ",ok," in r]
    assert len(ok) == 1
    assert "1 failed" in proc.stdout
