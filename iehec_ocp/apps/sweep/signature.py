"""A sweep's arguments checked against its case function's signature, before any case runs.

Every key of ``[base]``, ``[grid]`` and ``[[cases]]`` must be a keyword argument of the case
function (unless it takes ``**kwargs``), every argument without a default must be given to every
case, and values must match simple annotations (``float``, ``int``, ``str``, ``bool``, their
``Optional`` / unions and ``Literal``); other annotations are not checked.
"""

from __future__ import annotations

import inspect
import math
import os
import types
import typing
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, NamedTuple

from iehec_ocp.io.errors import NO_VALUE, did_you_mean

__all__ = ["ArgumentProblem", "argument_problem"]


class ArgumentProblem(NamedTuple):
    """Where a sweep's arguments do not fit the case function, in the terms of an input-file error.

    Attributes
    ----------
    key : str
        The spec key at fault (e.g. ``"[base] mass"``).
    value : object
        Its value.
    reason : str
        What is wrong.
    allowed : str
        What is allowed.
    """

    key: str
    value: Any
    reason: str
    allowed: str


def _values(base: Mapping[str, Any], grid: Mapping[str, Sequence[Any]],
            cases: Sequence[Mapping[str, Any]]) -> Iterator[tuple[str, str, Any]]:
    """(key path, argument name, value) of every value of the spec."""
    for k, v in base.items():
        yield f"[base] {k}", k, v
    for k, vs in grid.items():
        for i, v in enumerate(vs):
            yield f"[grid] {k} #{i + 1}", k, v
    for i, case in enumerate(cases):
        for k, v in case.items():
            yield f"[[cases]] #{i + 1} {k}", k, v


def _type_words(ann: Any) -> str:
    words = {float: "a number", int: "an integer", str: "a string", bool: "true or false"}
    origin = typing.get_origin(ann)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(ann))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_words(a) for a in typing.get_args(ann) if a is not type(None))
    if ann in (Path, os.PathLike):
        return "a file path (a string)"
    return words.get(ann, getattr(ann, "__name__", str(ann)))


def _fits(value: Any, ann: Any) -> bool:
    """Whether ``value`` (a TOML value) fits the annotation (True for annotations not checked)."""
    origin = typing.get_origin(ann)
    if ann is inspect.Parameter.empty or ann is Any:
        return True
    if origin is Literal:
        return value in typing.get_args(ann)
    if origin in (typing.Union, types.UnionType):
        return any(_fits(value, a) for a in typing.get_args(ann))
    if ann is type(None):
        return value is None
    if ann is float:
        return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if ann is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if ann is bool:
        return isinstance(value, bool)
    if ann is str:
        return isinstance(value, str)
    if ann in (Path, os.PathLike):
        return isinstance(value, str | os.PathLike)
    return True


def argument_problem(func: Callable[..., Any], base: Mapping[str, Any], grid: Mapping[str, Sequence[Any]],
                     cases: Sequence[Mapping[str, Any]],
                     expanded: Sequence[Mapping[str, Any]]) -> ArgumentProblem | None:
    """The first way the spec's arguments do not fit ``func``, or None.

    Parameters
    ----------
    func : callable
        The case function.
    base : mapping
        The spec's ``[base]`` table.
    grid : mapping
        The spec's ``[grid]`` table.
    cases : sequence of mapping
        The spec's ``[[cases]]``.
    expanded : sequence of mapping
        The expanded cases (to find arguments that some case lacks).

    Returns
    -------
    ArgumentProblem or None
        The first problem, or None when the arguments fit.
    """
    try:
        sig = inspect.signature(func)
    except (TypeError, ValueError):  # builtins without a signature: nothing to check
        return None
    params = sig.parameters
    var_kw = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    named = {n: p for n, p in params.items()
             if p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)}
    try:
        hints = typing.get_type_hints(func)
    except Exception:  # unresolvable annotations: names are still checked
        hints = {}
    title = f"{getattr(func, '__name__', 'the case function')}({', '.join(named)})"
    names = [(f"[base] {k}", k, v) for k, v in base.items()] + [(f"[grid] {k}", k, list(v)) for k, v in grid.items()] \
        + [(f"[[cases]] #{i + 1} {k}", k, v) for i, case in enumerate(cases) for k, v in case.items()]
    for key, name, value in names:
        if name not in named and not var_kw:
            return ArgumentProblem(key, value, f"not an argument of the case function{did_you_mean(name, named)}",
                                   f"the arguments of {title}")
    for key, name, value in _values(base, grid, cases):
        ann = hints.get(name, named[name].annotation if name in named else inspect.Parameter.empty)
        if not _fits(value, ann):
            return ArgumentProblem(key, value, f"wrong type for argument {name!r}",
                                   f"{_type_words(ann)}, the type of {name!r} in {title}")
    required = [n for n, p in named.items() if p.default is inspect.Parameter.empty]
    for i, case in enumerate(expanded):
        missing = [n for n in required if n not in case]
        if missing:
            return ArgumentProblem(f"[base] {missing[0]}", NO_VALUE, f"missing argument (case {i} has no "
                                   f"{missing[0]!r} and the case function has no default for it)",
                                   f"a value in [base], in [grid] or in every [[cases]] table, for {title}")
    return None
