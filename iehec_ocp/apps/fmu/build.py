"""Compiling the FMU's C sources with the system C compiler and packing the ``.fmu`` archive."""

from __future__ import annotations

import os
import platform
import shlex
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

from iehec_ocp.apps.fmu.codegen import GeneratedSources
from iehec_ocp.apps.fmu.errors import FmuExportError
from iehec_ocp.io.files import atomic_path

__all__ = ["find_compiler", "platform_folder", "compile_binary", "pack_fmu", "COMPILER_CANDIDATES"]

#: Compilers looked for on PATH when ``$CC`` is not set, in this order.
COMPILER_CANDIDATES = ("cc", "gcc", "clang")


def find_compiler() -> list[str]:
    """The C compiler command: ``$CC`` if set, else the first of ``cc``, ``gcc``, ``clang`` on PATH.

    Returns
    -------
    list of str
        The compiler command and its leading arguments.

    Raises
    ------
    FmuExportError
        Naming what was looked for, when none is found.
    """
    cc = os.environ.get("CC", "").strip()
    candidates = [cc] if cc else list(COMPILER_CANDIDATES)
    for cand in candidates:
        parts = shlex.split(cand)
        found = shutil.which(parts[0]) if parts else None
        if found:
            return [found, *parts[1:]]
    looked = f"$CC = {cc!r}" if cc else "$CC (not set), " + ", ".join(COMPILER_CANDIDATES)
    raise FmuExportError(
        f"no C compiler found on PATH (looked for {looked}): the binary FMU needs one to compile the CasADi-"
        "generated model code; install one (e.g. 'apt-get install gcc'), point $CC at one, or write a "
        "source-code FMU with --source-only (the importing tool compiles it)")


def platform_folder() -> tuple[str, str]:
    """The FMI 2.0 ``binaries/`` folder of this platform and its shared-library suffix.

    Returns
    -------
    folder : str
        E.g. ``"linux64"``.
    suffix : str
        E.g. ``".so"``.
    """
    system, machine = platform.system(), platform.machine().lower()
    bits = "64" if sys.maxsize > 2 ** 32 else "32"
    x86 = machine in ("x86_64", "amd64", "i386", "i686", "x86")
    if system == "Linux":
        return (f"linux{bits}" if x86 else f"{machine}-linux"), ".so"
    if system == "Darwin":
        return "darwin64", ".dylib"
    if system == "Windows":
        return f"win{bits}", ".dll"
    raise FmuExportError(f"platform {system} {machine}: no FMI binaries folder known; use --source-only")


def _run(cmds: list[list[str]], cwd: Path) -> None:
    procs = [(cmd, subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
             for cmd in cmds]
    failed = []
    for cmd, proc in procs:
        out, _ = proc.communicate()
        if proc.returncode:
            failed.append((cmd, out))
    if failed:
        cmd, out = failed[0]
        tail = "\n".join(out.strip().splitlines()[-15:])
        raise FmuExportError(f"the C compiler failed: {' '.join(cmd)}\n{tail}")


def compile_binary(sources: GeneratedSources, identifier: str, out_dir: str | Path, *, optimization: str = "-O1",
                   compiler: list[str] | None = None) -> Path:
    """Compile the FMU sources into ``out_dir/<identifier><ext>`` (one compiler process per file, in parallel).

    Parameters
    ----------
    sources : GeneratedSources
        From :func:`~iehec_ocp.apps.fmu.codegen.generate_sources`.
    identifier : str
        The model identifier (the library's file name).
    out_dir : str or path-like
        Folder of the shared library.
    optimization : str
        Optimisation flag (``-O0`` compiles fastest, ``-O1`` is the default).
    compiler : list of str, optional
        Compiler command (default :func:`find_compiler`).

    Returns
    -------
    pathlib.Path
        The shared library.
    """
    cc = compiler or find_compiler()
    _, ext = platform_folder()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    src = sources.directory
    flags = [optimization, "-fPIC", "-fvisibility=hidden", "-Wall"]
    objs = [f"{Path(u).stem}.o" for u in sources.compile_units]
    _run([[*cc, "-c", *flags, "-I.", u, "-o", o] for u, o in zip(sources.compile_units, objs, strict=True)], src)
    lib = out_dir / f"{identifier}{ext}"
    link = ["-dynamiclib"] if ext == ".dylib" else ["-shared"]
    _run([[*cc, *link, "-o", str(lib.resolve()), *objs, "-lm"]], src)
    for o in objs:
        (src / o).unlink(missing_ok=True)
    return lib


def pack_fmu(path: str | Path, model_description: str, sources: GeneratedSources, binary: Path | None,
             documentation: str | None = None) -> Path:
    """Write the ``.fmu`` archive (whole or not at all).

    Parameters
    ----------
    path : str or path-like
        The archive to write.
    model_description : str
        Text of ``modelDescription.xml``.
    sources : GeneratedSources
        Put under ``sources/``.
    binary : pathlib.Path or None
        Shared library, put under ``binaries/<platform>/`` (None: a source-code FMU).
    documentation : str, optional
        Text of ``documentation/index.html``.

    Returns
    -------
    Path
        ``path`` as a :class:`pathlib.Path`.
    """
    path = Path(path)
    with atomic_path(path) as tmp:  # whole or not at all, with the permissions of a new file
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", model_description)
            if binary is not None:
                z.write(binary, f"binaries/{platform_folder()[0]}/{binary.name}")
            for name in sources.files:
                z.write(sources.directory / name, f"sources/{name}")
            if documentation:
                z.writestr("documentation/index.html", documentation)
    return path
