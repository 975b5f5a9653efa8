"""Run-level atomic output (issue 15): a command's folder is replaced whole, and only when the run completed."""

from __future__ import annotations

import os
import stat

import pytest

import iehec_ocp.io.output_folder as output_folder
from iehec_ocp.apps.cli import main
from iehec_ocp.io.output_folder import MARKER, OutputFolder, check_output_folder

from .conftest import DEFAULT_MODEL, ROOT


def _earlier_run(folder) -> dict[str, str]:
    """A folder as an earlier run left it: the marker and two files."""
    folder.mkdir(parents=True)
    files = {MARKER: "written by iehec-ocp simulate\n", "results.csv": "t\n0\n", "stale.txt": "old"}
    for name, text in files.items():
        (folder / name).write_text(text)
    return files


def _contents(folder) -> dict[str, str]:
    return {p.name: p.read_text() for p in folder.iterdir()}


def _siblings(folder) -> list[str]:
    return sorted(p.name for p in folder.parent.iterdir() if p.name != folder.name)


def test_a_new_folder_appears_whole_with_its_marker(tmp_path):
    dest = tmp_path / "runs" / "out"
    folder = OutputFolder(dest, command="simulate")
    with folder as tmp:
        assert not dest.exists() and tmp.parent == dest.parent
        (tmp / "results.csv").write_text("t\n")
        assert folder.final(tmp / "results.csv") == dest / "results.csv"
        assert folder.final((tmp / "figures" / "a.png").resolve()) == dest / "figures" / "a.png"
        assert folder.final(tmp_path / "elsewhere.txt") == tmp_path / "elsewhere.txt"
    assert sorted(p.name for p in dest.iterdir()) == [MARKER, "results.csv"]
    assert "iehec-ocp simulate" in (dest / MARKER).read_text()
    assert _siblings(dest) == []  # no temporary folder left
    mode = stat.S_IMODE(dest.stat().st_mode)
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o777 & ~umask  # an ordinary new folder, not mkdtemp's 0o700


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two renames"])
def test_an_earlier_run_is_kept_until_the_new_one_is_complete(tmp_path, monkeypatch, exchange):
    if not exchange:
        monkeypatch.setattr(output_folder, "_exchange", lambda a, b: False)
    dest = tmp_path / "out"
    old = _earlier_run(dest)
    with OutputFolder(dest) as tmp:
        (tmp / "results.csv").write_text("t\n0\n1\n")
        assert _contents(dest) == old  # untouched while the run writes
    assert sorted(_contents(dest)) == [MARKER, "results.csv"]  # no stale file beside the new ones
    assert (dest / "results.csv").read_text() == "t\n0\n1\n"
    assert _siblings(dest) == []


@pytest.mark.parametrize("error", [RuntimeError("integration failed"), KeyboardInterrupt()])
def test_a_failed_or_interrupted_run_leaves_the_folder_as_it_was(tmp_path, error):
    dest, new = tmp_path / "out", tmp_path / "new"
    old = _earlier_run(dest)
    for target in (dest, new):
        with pytest.raises(type(error)), OutputFolder(target) as tmp:
            (tmp / "results.csv").write_text("partial")
            raise error
    assert _contents(dest) == old
    assert not new.exists()
    assert _siblings(dest) == []  # nothing beside the earlier folder


def test_refused_destinations(tmp_path, monkeypatch):
    (tmp_path / "file.txt").write_text("x")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("my own file")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="mine: holds files that no iehec-ocp run wrote"):
        check_output_folder(mine)
    monkeypatch.chdir(mine)
    for dest, words in [(tmp_path / "file.txt", "exists and is not a folder"),
                        (mine, "is the working folder"), (tmp_path, "is the working folder or contains it"),
                        (".", "is the working folder")]:
        with pytest.raises(ValueError, match=words):
            check_output_folder(dest)
    assert check_output_folder(tmp_path / "empty") == tmp_path / "empty"
    assert check_output_folder(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert (mine / "notes.txt").read_text() == "my own file"


def test_temporary_folders_of_killed_runs_are_removed(tmp_path):
    dead = tmp_path / ".out.999999999.0123abcd.tmp"  # no such process
    dead.mkdir()
    alive = tmp_path / f".out.{os.getppid()}.0123abcd.tmp"  # a live process (another run, perhaps)
    alive.mkdir()
    other = tmp_path / ".other.999999999.0123abcd.tmp"
    other.mkdir()
    with OutputFolder(tmp_path / "out"):
        pass
    assert not dead.exists() and alive.exists() and other.exists()


def _simulate(out, *more) -> list[str]:
    return ["simulate", str(DEFAULT_MODEL), "--duration", "0.05", "--no-figures", "--quiet", "--out", str(out), *more]


def test_simulate_replaces_its_folder_and_refuses_a_foreign_one(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(_simulate(out, "--format", "csv,npz")) == 0
    assert main(_simulate(out, "--format", "csv")) == 0  # the second run's folder alone: no results.npz
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "energy.csv", "energy.txt", "results.csv"]
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    with pytest.raises(SystemExit) as info:
        main(_simulate(mine))
    assert info.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()[-1:]
    assert "argument --out" in line and "holds files that no iehec-ocp run wrote" in line
    assert _contents(mine) == {"notes.txt": "keep"}


def test_failed_and_refused_runs_keep_an_earlier_folder(tmp_path, capsys, monkeypatch):
    """Exit 1 (a piston pressed through its end stop) and exit 2 (a bad schedule) leave --out as it was."""
    import iehec_ocp.io.validation as validation

    out = tmp_path / "out"
    old = _earlier_run(out)
    bad = tmp_path / "bad.csv"
    bad.write_text("t,lift.v_ref\n0,abc\n")
    args = ["--schedule", str(bad), "--gains", str(ROOT / "design" / "thesis_pi.toml")]
    assert main(_simulate(out, *args)) == 2
    monkeypatch.setattr(validation, "validate_run", lambda *a, **k: None)
    push = tmp_path / "push.csv"
    push.write_text("t,tilt.F_ext\n0,0\n0.05,1e6\n")
    assert main([*_simulate(out, "--schedule", str(push)), "--duration", "0.2"]) == 1
    assert "left its stroke" in capsys.readouterr().err
    assert _contents(out) == old
    assert _siblings(out) == [bad.name, push.name]


def test_a_keyboard_interrupt_while_writing_is_one_line_exit_130(tmp_path, capsys, monkeypatch):
    import iehec_ocp.apps.simulate_cli as simulate_cli

    out = tmp_path / "out"
    old = _earlier_run(out)
    real = simulate_cli.write_simulation_outputs

    def interrupted(folder, *args, **kw):
        real(folder, *args, **kw)  # everything written into the temporary folder, then Ctrl-C
        raise KeyboardInterrupt

    monkeypatch.setattr(simulate_cli, "write_simulation_outputs", interrupted)
    assert main(_simulate(out)) == 130
    assert capsys.readouterr().err.splitlines() == ["iehec-ocp simulate: interrupted; nothing written"]
    assert _contents(out) == old
    assert _siblings(out) == []


def test_export_controller_writes_its_folder_whole(tmp_path, capsys):
    out = tmp_path / "c"
    _earlier_run(out)
    assert main(["export-controller", str(DEFAULT_MODEL), "--out", str(out)]) == 0
    names = {p.name for p in out.iterdir()}
    assert "stale.txt" not in names and {"iehec_velocity_pi.c", "Makefile", MARKER} <= names
    assert f"in {out}" in capsys.readouterr().out
