"""Sweep specifications: the TOML file, its validation, and the expansion into cases.

See :mod:`iehec_ocp.apps.sweep.engine` for running them.
"""

from __future__ import annotations

import importlib
import itertools
import os
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from pydantic import Field

from iehec_ocp.apps.sweep.signature import argument_problem
from iehec_ocp.io.errors import InputFileError, did_you_mean
from iehec_ocp.io.specs import SpecModel, load_spec

__all__ = ["SweepSpecError", "SweepSpec", "expand_cases", "resolve_function", "RESERVED_COLUMNS"]

#: Columns every result row has besides the parameters and outputs.
RESERVED_COLUMNS: tuple[str, ...] = ("case_id", "status", "error", "wall_time_s")

_FUNCTION_PATH_RE = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*$")
_IDENTIFIER_RE = re.compile(r"^[A-Za-z_]\w*$")
_FUNCTION_PATH_HELP = (
    'a dotted path "package.module:function" to a top-level function, '
    'e.g. "iehec_ocp.apps.sweep.engine:example_case"'
)
_FUNCTION_KEY = "[sweep] function"


class SweepSpecError(InputFileError):
    """An invalid sweep specification.

    The message names the source (a TOML file or ``<SweepSpec>``), the offending key (e.g.
    ``"[sweep] function"``, ``"[grid] mass"``, ``"[[cases]] #2 mass"``), the bad value and what is
    allowed; the same pieces are attributes (see :class:`~iehec_ocp.io.errors.InputFileError`).
    """

    @property
    def source(self) -> str | None:
        """The file the spec was read from, or ``"<SweepSpec>"`` for a spec built in code."""
        return self.path

    @property
    def problem(self) -> str:
        """What is wrong (the ``reason``)."""
        return self.reason


class _SweepTable(SpecModel):
    name: str = Field(description="a non-empty string")
    function: str = Field(description=_FUNCTION_PATH_HELP)
    description: str = ""


class _SweepFile(SpecModel):
    sweep: _SweepTable = Field(description='a [sweep] table with "name" and "function"')
    base: dict[str, Any] = {}
    grid: dict[str, list[Any]] = {}
    cases: list[dict[str, Any]] = []


def _error(source: str, key: str, value: Any, allowed: str, problem: str = "invalid value") -> SweepSpecError:
    return SweepSpecError(problem, path=source, key=key, value=value, allowed=allowed)


def resolve_function(path: str, *, source: str = "<SweepSpec>") -> Callable[..., Any]:
    """Import and return the function named by a dotted path ``"module:function"``.

    Parameters
    ----------
    path : str
        ``"package.module:function"``; the function must be a top-level attribute of the
        module (so that it can be found again by name in worker processes).
    source : str, optional
        Named in error messages (the TOML file the path came from).

    Returns
    -------
    Callable
        The function.

    Raises
    ------
    SweepSpecError
        If the path is malformed, the module cannot be imported, the attribute is missing
        (with a did-you-mean suggestion) or is not callable.
    """
    key = _FUNCTION_KEY
    if not isinstance(path, str) or not _FUNCTION_PATH_RE.match(path):
        raise _error(source, key, path, _FUNCTION_PATH_HELP, problem="malformed path")
    module_name, func_name = path.split(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise _error(
            source,
            key,
            path,
            _FUNCTION_PATH_HELP + " whose module is importable",
            problem=f"cannot import module {module_name!r} ({type(exc).__name__}: {exc})",
        ) from exc
    try:
        func = getattr(module, func_name)
    except AttributeError:
        public = [n for n in dir(module) if not n.startswith("_")]
        raise _error(
            source,
            key,
            path,
            f"a top-level function of module {module_name!r}",
            problem=f"module {module_name!r} has no attribute {func_name!r}"
            + did_you_mean(func_name, public),
        ) from None
    if not callable(func):
        raise _error(
            source,
            key,
            path,
            f"a top-level function of module {module_name!r}",
            problem=f"{path!r} is a {type(func).__name__}, not a callable",
        )
    return func


@dataclass(frozen=True)
class SweepSpec:
    """Description of a parameter sweep.

    Parameters
    ----------
    name : str
        Name of the sweep (progress bar label, default file names).
    function : str
        Dotted path ``"package.module:function"`` of a top-level function
        ``f(**case) -> dict[str, float]``.  Only the path travels to the workers, which
        import the function themselves.
    base : Mapping[str, Any], optional
        Keyword arguments shared by every case.  A case's own values override them.
    grid : Mapping[str, Sequence[Any]], optional
        Parameter name -> list of values; the full factorial product is swept, the first
        parameter varying slowest.
    cases : Sequence[Mapping[str, Any]], optional
        Explicit cases, run after the grid cases.
    description : str, optional
        Free text, informational only.

    Notes
    -----
    The constructor validates the spec (it raises :class:`SweepSpecError`) and stores
    defensive copies: ``grid`` values and ``cases`` become tuples.  It checks only the form
    of ``function``; :meth:`from_toml` and :func:`run_sweep` also import it.
    """

    name: str
    function: str
    base: Mapping[str, Any] = field(default_factory=dict)
    grid: Mapping[str, Sequence[Any]] = field(default_factory=dict)
    cases: Sequence[Mapping[str, Any]] = ()
    description: str = ""

    def __post_init__(self) -> None:
        self._validate("<SweepSpec>")

    # Validation is shared with from_toml, which re-runs it to name the file in errors.
    def _validate(self, source: str) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise _error(source, "[sweep] name", self.name, "a non-empty string")
        if not isinstance(self.function, str) or not _FUNCTION_PATH_RE.match(self.function):
            raise _error(
                source,
                _FUNCTION_KEY,
                self.function,
                _FUNCTION_PATH_HELP,
                problem="malformed path",
            )
        if not isinstance(self.description, str):
            raise _error(source, "[sweep] description", self.description, "a string")
        if not isinstance(self.base, Mapping):
            raise _error(source, "[base]", self.base, "a table of keyword arguments")
        for key in self.base:
            _check_param_name(source, f"[base] {key}", key)

        if not isinstance(self.grid, Mapping):
            raise _error(source, "[grid]", self.grid, "a table: name -> list of values")
        grid: dict[str, tuple[Any, ...]] = {}
        for key, values in self.grid.items():
            _check_param_name(source, f"[grid] {key}", key)
            if isinstance(values, str | bytes) or not isinstance(values, Sequence):
                raise _error(
                    source,
                    f"[grid] {key}",
                    values,
                    "a non-empty list of values",
                    problem="not a list",
                )
            if len(values) == 0:
                raise _error(
                    source,
                    f"[grid] {key}",
                    values,
                    "a non-empty list of values",
                    problem="empty grid",
                )
            grid[key] = tuple(values)

        if isinstance(self.cases, Mapping | str | bytes) or not isinstance(self.cases, Sequence):
            raise _error(
                source, "[[cases]]", self.cases, "a list of tables ([[cases]] in TOML)"
            )
        cases: list[dict[str, Any]] = []
        for i, case in enumerate(self.cases):
            if not isinstance(case, Mapping):
                raise _error(source, f"[[cases]] #{i + 1}", case, "a table of keyword arguments")
            for key in case:
                _check_param_name(source, f"[[cases]] #{i + 1} {key}", key)
            cases.append(dict(case))

        if not grid and not cases:
            raise _error(
                source,
                "[grid]",
                dict(self.grid),
                "at least one [grid] entry or one [[cases]] table",
                problem="the sweep has no case",
            )
        object.__setattr__(self, "base", dict(self.base))
        object.__setattr__(self, "grid", grid)
        object.__setattr__(self, "cases", tuple(cases))

    @classmethod
    def from_toml(cls, path: str | os.PathLike[str], *, check_function: bool = True) -> SweepSpec:
        """Read a sweep spec from a TOML file.

        Parameters
        ----------
        path : str or os.PathLike
            TOML file with a ``[sweep]`` table (``name``, ``function``, optional
            ``description``), an optional ``[base]`` table, an optional ``[grid]`` table of
            lists and optional ``[[cases]]`` tables.
        check_function : bool, optional
            Also import ``[sweep] function`` now (default) and check the arguments against its
            signature (:func:`~iehec_ocp.apps.sweep.signature.argument_problem`: names, the
            arguments without a default, simple annotated types), so that a bad path or a
            misspelt argument fails here rather than in every case.

        Returns
        -------
        SweepSpec

        Raises
        ------
        SweepSpecError
            Naming the file, the key, the bad value and what is allowed, for an unreadable
            file, a TOML syntax error, an unknown key (with a did-you-mean suggestion), a
            missing or ill-typed entry, an empty grid, a bad function path, or arguments that
            do not fit the function's signature.

        Examples
        --------
        .. code-block:: toml

            [sweep]
            name = "payload"
            function = "iehec_ocp.apps.sweep.engine:example_case"
            [base]
            length = 4.0
            [grid]
            mass = [100, 300, 500]
        """
        source = os.fspath(path)
        data = load_spec(source, _SweepFile, SweepSpecError)
        try:
            spec = cls(
                name=data.sweep.name,
                function=data.sweep.function,
                base=data.base,
                grid=data.grid,
                cases=data.cases,
                description=data.sweep.description,
            )
        except SweepSpecError as exc:
            raise exc.located(source) from None  # the file's name instead of "<SweepSpec>"
        if check_function:
            func = resolve_function(spec.function, source=source)
            problem = argument_problem(func, spec.base, spec.grid, spec.cases, expand_cases(spec))
            if problem is not None:
                raise SweepSpecError(problem.reason, path=source, key=problem.key, value=problem.value,
                                     allowed=problem.allowed)
        return spec


def _check_param_name(source: str, key: str, name: Any) -> None:
    if not isinstance(name, str) or not _IDENTIFIER_RE.match(name):
        raise _error(
            source,
            key,
            name,
            "a Python identifier (it is passed as a keyword argument)",
            problem="bad parameter name",
        )
    if name in RESERVED_COLUMNS:
        raise _error(
            source,
            key,
            name,
            f"any identifier except {', '.join(RESERVED_COLUMNS)}",
            problem="reserved column name",
        )


def expand_cases(spec: SweepSpec) -> list[dict[str, Any]]:
    """List the keyword arguments of every case, in a deterministic order.

    Parameters
    ----------
    spec : SweepSpec
        The sweep spec.

    Returns
    -------
    list of dict
        First the grid cases (full factorial, in the order of the grid's keys, the first key
        varying slowest, values in their listed order), then the explicit ``cases`` in their
        listed order.  Each dict is ``base`` updated with the case's own values.
    """
    out: list[dict[str, Any]] = []
    if spec.grid:
        names = list(spec.grid)
        for combo in itertools.product(*(spec.grid[n] for n in names)):
            out.append({**spec.base, **dict(zip(names, combo, strict=True))})
    for case in spec.cases:
        out.append({**spec.base, **case})
    return out
