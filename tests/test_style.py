"""The code base is ruff clean (configuration in pyproject.toml)."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import ROOT


def test_ruff_clean():
    # the venv's own ruff first (a venv's python run without activating it has no ruff on PATH)
    beside = Path(sys.executable).parent / "ruff"
    ruff = str(beside) if beside.is_file() else shutil.which("ruff")
    if ruff is None:
        pytest.fail("ruff is part of the test extras: pip install -e '.[test]'")
    proc = subprocess.run([ruff, "check", "."], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_flat_public_namespace_resolves():
    import iehec_ocp

    for name in iehec_ocp.__all__:
        obj = getattr(iehec_ocp, name)
        assert obj is not None, name
        if callable(obj) and name[0].islower():
            assert obj.__doc__, f"{name} has no docstring"
