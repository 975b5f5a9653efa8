"""Run-level atomic output: a command's folder is replaced whole, and only when the run completed.

A command writes into a new temporary sibling of its ``--out`` folder (``.<name>.<pid>.<hex>.tmp``
beside it, so on the same file system); when the ``with`` block completes, the temporary folder
replaces ``--out`` in one step, and the previous folder is deleted only then.  When the block raises
(an input refused, the integrator failing, a piston leaving its stroke, Ctrl-C), the temporary folder
is deleted and ``--out`` is left exactly as it was: there is never a folder that looks complete
and is not, nor new results beside stale files of an earlier run.

The replacement is an exchange of the two folders (Linux ``renameat2(RENAME_EXCHANGE)``: atomic,
``--out`` always exists), elsewhere two renames (the old folder renamed aside, the new one moved in,
the old one restored if that fails).  A SIGINT during the replacement is held until it is done.

Because a run replaces its folder whole, a folder is accepted as ``--out`` only if it does not
exist, is empty, or was written by an earlier run (it holds the :data:`MARKER` file): a folder of
the user's own files, the working folder or one of its parents, and a file are refused before
any work (:func:`check_output_folder`).

Examples
--------
>>> folder = OutputFolder("out/run", command="simulate")   # checked now  # doctest: +SKIP
>>> with folder as tmp:                                      # doctest: +SKIP
...     write_results(tmp / "results.csv")
>>> folder.final(tmp / "results.csv")                        # doctest: +SKIP
PosixPath('out/run/results.csv')
"""

from __future__ import annotations

import contextlib
import errno
import glob
import os
import re
import shutil
import signal
import sys
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path

__all__ = ["MARKER", "OutputFolder", "check_output_folder"]

#: File that marks a folder as written by a run (and so replaceable by the next run).
MARKER = ".iehec-ocp-output"

_TMP = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)\.[0-9a-f]{8}\.(tmp|old)$")


def check_output_folder(dest: str | os.PathLike) -> Path:
    """Check that ``dest`` may be (re)written whole by a run; return it (a symbolic link resolved).

    Parameters
    ----------
    dest : path-like
        The output folder.

    Returns
    -------
    Path
        The output folder, a symbolic link resolved.

    Raises
    ------
    ValueError
        ``"<dest>: <why>; allowed: ..."`` when ``dest`` is a file, the working folder or one of
        its parents, a folder with files but without :data:`MARKER`, or cannot be created.
    """
    dest = Path(dest)
    if dest.is_symlink():
        dest = dest.resolve()
    allowed = "a new or empty folder, or one an earlier run wrote (it holds " + MARKER + ")"
    full, cwd = Path(os.path.abspath(dest)), Path.cwd()
    if full == cwd or full in cwd.parents:
        raise ValueError(f"{dest}: is the working folder or contains it; a run replaces its output folder "
                         f"whole; allowed: {allowed}")
    if dest.exists() and not dest.is_dir():
        raise ValueError(f"{dest}: exists and is not a folder; allowed: {allowed}")
    if dest.is_dir() and not (dest / MARKER).exists() and any(dest.iterdir()):
        raise ValueError(f"{dest}: holds files that no iehec-ocp run wrote (no {MARKER} in it), and a run replaces "
                         f"its output folder whole; give a new folder, or delete this one; allowed: {allowed}")
    parent = full.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{dest}: cannot be created ({parent} is not a writable folder); allowed: {allowed}")
    return dest


class OutputFolder:
    """The output folder of one run, written whole or not at all (see the module docstring).

    Parameters
    ----------
    dest : path-like
        The folder (``--out``); checked at once by :func:`check_output_folder`.
    command : str, optional
        What writes it (recorded in the marker file).

    Attributes
    ----------
    dest : pathlib.Path
        The destination.
    path : pathlib.Path or None
        The temporary folder while the ``with`` block runs.
    """

    def __init__(self, dest: str | os.PathLike, *, command: str = ""):
        self.dest = check_output_folder(dest)
        self.command = command
        self.path: Path | None = None

    def __enter__(self) -> Path:
        parent = self.dest.parent
        parent.mkdir(parents=True, exist_ok=True)
        _remove_stale(parent, self.dest.name)
        self.path = parent / f".{self.dest.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
        self.path.mkdir()  # the ordinary permissions of a new folder (unlike mkdtemp's 0o700)
        (self.path / MARKER).write_text(f"written by iehec-ocp {self.command}".rstrip() + "; the next run that writes "
                                        "here replaces this folder whole\n")
        return self.path

    def __exit__(self, exc_type, exc, tb) -> None:
        tmp = self.path
        self.path = None
        with _interrupts_held():
            if exc_type is not None:
                shutil.rmtree(tmp, ignore_errors=True)
                return
            try:
                check_output_folder(self.dest)  # nobody put files of their own there meanwhile
                _replace(tmp, self.dest)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise

    def final(self, path: str | os.PathLike) -> Path:
        """Where ``path`` (a file in the temporary folder) is once the folder is in place.

        Parameters
        ----------
        path : str or path-like
            A path inside the temporary folder (other paths are returned unchanged).

        Returns
        -------
        Path
            The corresponding path inside the destination folder.
        """
        path = Path(path)
        if self.path is None:
            return path
        real, tmp = Path(os.path.realpath(path)), Path(os.path.realpath(self.path))
        return self.dest / real.relative_to(tmp) if real.is_relative_to(tmp) else path


def _replace(tmp: Path, dest: Path) -> None:
    """Move the complete folder ``tmp`` to ``dest``; the old ``dest`` is deleted only after that."""
    if not os.path.lexists(dest):
        os.rename(tmp, dest)
        _sync_folder(dest.parent)
        return
    if _exchange(tmp, dest):
        old = tmp  # now the previous folder
    else:
        old = dest.parent / f".{dest.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.old"
        os.rename(dest, old)
        try:
            os.rename(tmp, dest)
        except BaseException:
            os.rename(old, dest)
            raise
    _sync_folder(dest.parent)
    shutil.rmtree(old, ignore_errors=True)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two folders atomically (Linux ``renameat2``); False where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP):  # old kernel, a file system without it
        return False
    raise OSError(err, os.strerror(err), os.fspath(b))


def _sync_folder(folder: Path) -> None:
    """Persist a rename in ``folder`` (POSIX), best effort."""
    if hasattr(os, "O_DIRECTORY"):
        with contextlib.suppress(OSError):
            fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)


def _remove_stale(parent: Path, name: str) -> None:
    """Delete temporary folders of ``name`` left by runs that were killed (their process is gone)."""
    for entry in parent.glob(f".{glob.escape(name)}.*"):
        m = _TMP.match(entry.name)
        if m is None or m["name"] != name or not entry.is_dir():
            continue
        pid = int(m["pid"])
        if pid == os.getpid():
            continue
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(entry, ignore_errors=True)
        except OSError:  # alive, another user's
            pass


@contextlib.contextmanager
def _interrupts_held() -> Iterator[None]:
    """Hold SIGINT while the folder is replaced or cleaned up (a few renames): it must not stop half-way."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    try:
        previous = signal.signal(signal.SIGINT, lambda *args: None)
    except (ValueError, OSError):
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous if previous is not None else signal.default_int_handler)
