"""Working-directory independence (issue 15): the bundled defaults are found beside the package.

The repository's ``models/``, ``design/`` and ``studies/`` are the only copies; ``pyproject.toml`` ships
them as ``iehec_ocp.data.*``.  The install test builds a wheel (no build isolation: offline), installs it
into a fresh virtual environment (its dependencies taken from this environment through a ``.pth`` file,
so nothing is downloaded) and runs ``iehec-ocp simulate --cycle thesis`` from an empty folder.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
from pathlib import Path

import pytest

from iehec_ocp.io.bundled import DATA_FOLDERS, DEFAULT_GAINS, DEFAULT_MODEL, bundled_file, data_root

from .conftest import ROOT

PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def test_the_package_list_names_every_code_package_and_the_data_folders():
    from setuptools import find_packages

    code = sorted(find_packages(str(ROOT), include=["iehec_ocp", "iehec_ocp.*"]))
    data = [f"iehec_ocp.data.{f}" for f in DATA_FOLDERS]
    assert sorted(PYPROJECT["packages"]) == sorted(code + data), "add a new package to pyproject.toml"
    assert PYPROJECT["package-dir"] == {f"iehec_ocp.data.{f}": f for f in DATA_FOLDERS}
    assert not (ROOT / "iehec_ocp" / "data").exists()  # no second copy in the source tree


def test_bundled_files_are_found_from_the_source_tree():
    assert data_root() == ROOT
    for rel in (DEFAULT_MODEL, DEFAULT_GAINS, "models/conventional_mass.toml", "studies/thesis_ch7.py"):
        assert bundled_file(rel).is_file()


def _simulate_from(folder: Path, python: str | None = None, env: dict | None = None, *args: str):
    folder.mkdir(exist_ok=True)
    cmd = [python, "-m", "iehec_ocp.apps.cli"] if python else [sys.executable, "-m", "iehec_ocp.apps.cli"]
    return subprocess.run([*cmd, "simulate", "--cycle", "thesis", "--duration", "0.5", "--no-figures", *args],
                          capture_output=True, text=True, cwd=folder, timeout=300,
                          env=env or {**os.environ, "PYTHONPATH": str(ROOT)})


def test_simulate_runs_from_an_empty_folder_on_the_bundled_model(tmp_path):
    proc = _simulate_from(tmp_path / "empty")
    assert proc.returncode == 0, proc.stderr
    assert f"({ROOT / 'models' / 'iehec_mass.toml'})" in proc.stdout
    assert (tmp_path / "empty" / "out" / "results.csv").is_file()


def _can_build_offline() -> bool:
    try:
        import setuptools
        import wheel  # noqa: F401
    except ImportError:
        return False
    return int(setuptools.__version__.split(".")[0]) >= 61


@pytest.mark.skipif(not _can_build_offline(), reason="needs setuptools >= 61 and wheel to build the wheel offline")
def test_a_non_editable_install_runs_from_an_empty_folder(tmp_path):
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".git", ".venv*", "__pycache__", "build", "*.egg-info",
                                                             "out", "report", ".pytest_cache", ".ruff_cache"))
    wheels = tmp_path / "wheels"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                            "-w", str(wheels), str(src)], capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr
    (wheel_file,) = wheels.glob("iehec_ocp-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    bindir = venv / ("Scripts" if os.name == "nt" else "bin")
    python = str(bindir / "python")
    site = subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True).stdout.strip()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}  # not this checkout
    install = subprocess.run([python, "-m", "pip", "install", "--no-deps", "--no-index", "--force-reinstall", "-q",
                              str(wheel_file)], capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path)
    assert install.returncode == 0, install.stderr
    # then the dependencies from this environment (after the venv's own site-packages, so its iehec_ocp wins;
    # its .pth files, such as an editable install's finder, are not read)
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    Path(site, "_iehec_test_dependencies.pth").write_text("\n".join(sorted(deps)) + "\n")
    where = subprocess.run([python, "-c", "import iehec_ocp, iehec_ocp.io.bundled as b; "
                            "print(iehec_ocp.__file__); print(b.data_root())"],
                           capture_output=True, text=True, cwd=tmp_path, env=env, check=True).stdout.split()
    assert where[0].startswith(site) and where[1] == str(Path(site, "iehec_ocp", "data")), where
    for rel in (DEFAULT_MODEL, DEFAULT_GAINS):
        assert Path(where[1], rel).read_bytes() == (ROOT / rel).read_bytes()
    empty = tmp_path / "empty"
    empty.mkdir()
    proc = subprocess.run([str(bindir / "iehec-ocp"), "simulate", "--cycle", "thesis", "--duration", "1",
                           "--no-figures"], capture_output=True, text=True, cwd=empty, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert str(Path(where[1], "models", "iehec_mass.toml")) in proc.stdout
    assert (empty / "out" / "energy.txt").is_file()
