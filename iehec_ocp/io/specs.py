"""One validation layer for the TOML spec files (problem, tuning, gains, sweep files), with pydantic.

A spec file's layout is a :class:`SpecModel` (pydantic v2, unknown keys forbidden, no type
coercion: TOML has its own types); :func:`load_spec` reads the file and turns the first
:class:`pydantic.ValidationError` into an :class:`~iehec_ocp.io.errors.InputFileError` naming
the file, the key path in TOML terms, the value and what is allowed::

    p.toml: [solver] hesian = 'exact': unknown key (did you mean 'hessian'?); allowed: degree, ...
    p.toml: [[targets]] #2 tolerance_mm = -1.0: out of range; allowed: > 0
    p.toml: [problem] horizon = '10': not a number; allowed: a number > 0

Paths in a spec file are relative to the file (:data:`RelativePath`, :data:`ExistingFile`).
Model files keep their own reader (:mod:`iehec_ocp.io.model_file`: unit-suffixed keys).
"""

from __future__ import annotations

import os
import re
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import annotated_types as at
from pydantic import BaseModel, BeforeValidator, ConfigDict, ValidationError, ValidationInfo
from pydantic.fields import FieldInfo

from iehec_ocp.io.errors import NO_VALUE, InputFileError, did_you_mean
from iehec_ocp.io.files import read_toml

__all__ = ["SpecModel", "RelativePath", "ExistingFile", "load_spec", "validate_spec", "key_path"]

M = TypeVar("M", bound=BaseModel)


class SpecModel(BaseModel):
    """Base of the spec-file layouts (pydantic, unknown keys are errors, frozen).

    Values keep their TOML types (an integer is accepted for a float); NaN and infinities are rejected; instances are
    frozen.
    """

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)


def _relative(value: Any, info: ValidationInfo) -> Path:
    if not isinstance(value, str) or not value:
        raise InputFileError("not a path", allowed="a file path (a string), relative to this file")
    out = Path(value)
    base = (info.context or {}).get("base")
    if not out.is_absolute() and base is not None:
        out = (Path(base) / out).resolve()
    return out


def _existing(value: Any, info: ValidationInfo) -> Path:
    out = _relative(value, info)
    if not out.exists():
        raise InputFileError(f"no such file ({out})", allowed="an existing file, relative to this file")
    return out


#: A path key: a string in the file, relative to the file's folder (as given when built in code).
RelativePath = Annotated[Path, BeforeValidator(_relative)]
#: A :data:`RelativePath` that must exist.
ExistingFile = Annotated[Path, BeforeValidator(_existing)]


def load_spec(path: str | os.PathLike, model: type[M], error: type[InputFileError] = InputFileError) -> M:
    """Read a TOML spec file and validate it against ``model``.

    Parameters
    ----------
    path : path-like
        The file.
    model : type of SpecModel
        Its layout.
    error : type of InputFileError, optional
        The exception raised: a subclass of :class:`InputFileError` with its constructor
        (``error(reason, path=..., key=..., value=..., allowed=...)``).

    Returns
    -------
    SpecModel
        The validated content (paths resolved against the file's folder).

    Raises
    ------
    InputFileError
        Of type ``error``, for an unreadable file, bad TOML, an unknown key (with a did-you-mean
        suggestion and the allowed keys), a missing key, a value of the wrong type or out of range.
    """
    path = Path(path)
    data = read_toml(path, lambda msg: error(msg, path=path))
    return validate_spec(data, model, path, error)


def validate_spec(data: Any, model: type[M], path: str | os.PathLike,
                  error: type[InputFileError] = InputFileError) -> M:
    """Validate parsed data against ``model``; errors as :func:`load_spec`'s (``path`` names the source).

    Parameters
    ----------
    data : dict
        Parsed data (e.g. from ``tomllib``).
    model : type
        The spec layout (a :class:`SpecModel` subclass).
    path : str or path-like
        The file the data came from, named in the errors.
    error : type of InputFileError, optional
        Exception class raised (a subclass of :class:`InputFileError`).

    Returns
    -------
    M
        The validated spec.
    """
    base = Path(path).parent if not str(path).startswith("<") else None
    try:
        return model.model_validate(data, context={"base": base})
    except ValidationError as exc:
        raise _spec_error(exc, data, model, path, error) from None


# ---------------------------------------------------------------------------------------- key paths

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _bare(key: str) -> str:
    return key if _BARE.match(key) else '"' + key.replace("\\", "\\\\").replace('"', '\\"') + '"'


def key_path(loc: tuple, data: Any = None) -> str:
    """Where a pydantic error location is, in TOML terms.

    ``("constraints", "v_max")`` -> ``"[constraints] v_max"``, ``("targets", 1, "tolerance_mm")``
    -> ``"[[targets]] #2 tolerance_mm"`` (array elements counted from 1), ``("initial", "lift.x")``
    -> ``'[initial] "lift.x"'``, ``("solver", "starts", 0)`` -> ``"[solver] starts #1"``.

    Parameters
    ----------
    loc : tuple
        The location (strings and list indices).
    data : Any, optional
        The parsed file, to tell tables (headers) from plain keys.

    Returns
    -------
    str
        The location as the TOML file spells it.
    """
    parts = list(loc)
    tables: list[str] = []
    head = ""
    cur = data
    i = 0
    while i < len(parts) and isinstance(parts[i], str) and isinstance(cur, dict):
        nxt = cur.get(parts[i])
        if isinstance(nxt, dict):
            tables.append(_bare(parts[i]))
            cur, i = nxt, i + 1
        elif (isinstance(nxt, list) and i + 1 < len(parts) and isinstance(parts[i + 1], int)
              and 0 <= parts[i + 1] < len(nxt) and isinstance(nxt[parts[i + 1]], dict)):
            head = f"[[{'.'.join([*tables, _bare(parts[i])])}]] #{parts[i + 1] + 1}"
            tables = []
            cur, i = nxt[parts[i + 1]], i + 2
        else:
            break
    if tables:
        head = f"{head} {'.'.join(tables)}" if head else f"[{'.'.join(tables)}]"
    rest = ""
    for p in parts[i:]:
        rest += f" #{p + 1}" if isinstance(p, int) else (f".{_bare(p)}" if rest else _bare(p))
    return " ".join(s for s in (head, rest.strip()) if s)


# ---------------------------------------------------------------------------------------- messages

def _unwrap(ann: Any) -> tuple[Any, list]:
    """Strip ``Annotated`` and ``Optional`` from an annotation; return it and the constraints met."""
    meta: list = []
    while True:
        if typing.get_origin(ann) is Annotated:
            args = typing.get_args(ann)
            ann = args[0]
            for m in args[1:]:
                meta.extend(m.metadata if isinstance(m, FieldInfo) else [m])
        elif typing.get_origin(ann) in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(ann) if a is not type(None)]
            if len(args) != 1:
                return ann, meta
            ann = args[0]
        else:
            return ann, meta


def _is_model(ann: Any) -> bool:
    return isinstance(ann, type) and issubclass(ann, BaseModel)


def _keys(model: type[BaseModel]) -> list[str]:
    return sorted(f.alias or name for name, f in model.model_fields.items())


def _field(model: type[BaseModel], key: str) -> FieldInfo | None:
    for name, f in model.model_fields.items():
        if (f.alias or name) == key:
            return f
    return None


def _locate(model: type[BaseModel], loc: tuple) -> tuple[type[BaseModel] | None, Any, list, str]:
    """(innermost model holding the leaf, the leaf's annotation, its constraints, its description)."""
    owner: type[BaseModel] | None = model
    ann: Any = model
    meta: list = []
    desc = ""
    for part in loc:
        ann, more = _unwrap(ann)
        meta = meta + more
        origin = typing.get_origin(ann)
        if _is_model(ann) and isinstance(part, str):
            f = _field(ann, part)
            owner = ann
            if f is None:
                return owner, None, [], ""
            ann, meta, desc = f.annotation, list(f.metadata), f.description or ""
        elif origin in (list, tuple) and isinstance(part, int):
            ann, meta, desc = typing.get_args(ann)[0], [], ""
        elif origin is dict and isinstance(part, str):
            ann, meta, desc = typing.get_args(ann)[1], [], ""
        else:
            return None, None, [], ""
    ann, more = _unwrap(ann)
    return owner, ann, meta + more, desc


def _range(meta: list) -> str:
    lo = next((("(", m.gt) for m in meta if isinstance(m, at.Gt)), None) or \
        next((("[", m.ge) for m in meta if isinstance(m, at.Ge)), None)
    hi = next(((")", m.lt) for m in meta if isinstance(m, at.Lt)), None) or \
        next((("]", m.le) for m in meta if isinstance(m, at.Le)), None)
    if lo and hi:
        return f"in {lo[0]}{lo[1]:g}, {hi[1]:g}{hi[0]}"
    if lo:
        return f"{'>' if lo[0] == '(' else '>='} {lo[1]:g}"
    if hi:
        return f"{'<' if hi[0] == ')' else '<='} {hi[1]:g}"
    return ""


def _kind(ann: Any, meta: list = ()) -> str:
    """What a value of this annotation is, in words: "a number > 0", "'two', 'one', 'choice'"."""
    ann, more = _unwrap(ann)
    meta = [*meta, *more]
    rng = _range(meta)
    origin = typing.get_origin(ann)
    if origin is Literal:
        return _choices(typing.get_args(ann))
    if origin in (list, tuple):
        args = typing.get_args(ann)
        item_ann, item_meta = _unwrap(args[0]) if args else (Any, [])
        if _is_model(item_ann) or typing.get_origin(item_ann) is dict:
            return "an array of tables"
        empty = "non-empty " if any(isinstance(m, at.MinLen) and m.min_length >= 1 for m in meta) else ""
        if item_ann is Any:
            return f"a {empty}list of values"
        item = _kind(item_ann, item_meta)
        return f"a {empty}list, each {'one of ' if typing.get_origin(item_ann) is Literal else ''}{item}"
    if origin is dict or _is_model(ann):
        return "a table"
    words = {float: "a number", int: "an integer", bool: "true or false", str: "a string", Path: "a file path"}
    base = words.get(ann, getattr(ann, "__name__", str(ann)))
    return f"{base} {rng}" if rng else base


def _choices(values) -> str:
    return ", ".join(repr(v) for v in values)


_TYPE_WORDS = {
    "float_type": "not a number", "float_parsing": "not a number", "int_type": "not an integer",
    "int_from_float": "not an integer", "int_parsing": "not an integer", "bool_type": "not true or false",
    "bool_parsing": "not true or false", "string_type": "not a string", "list_type": "not a list",
    "tuple_type": "not a list", "dict_type": "not a table", "model_type": "not a table",
    "model_attributes_type": "not a table", "finite_number": "not a finite number",
}
_RANGE_ERRORS = {"greater_than", "greater_than_equal", "less_than", "less_than_equal"}


def _spec_error(exc: ValidationError, data: Any, model: type[BaseModel], path, error: type[InputFileError]):
    """The first error of ``exc`` (unknown keys first: a misspelt key also makes a key missing)."""
    errors = sorted(exc.errors(), key=lambda e: e["type"] != "extra_forbidden")
    e = errors[0]
    loc = tuple(e["loc"])
    kind, value = e["type"], e.get("input", NO_VALUE)
    owner, ann, meta, desc = _locate(model, loc)
    key = key_path(loc, data)
    if kind == "extra_forbidden":
        allowed = _keys(owner) if owner is not None else []
        what = "table" if isinstance(value, dict) or (
            isinstance(value, list) and value and all(isinstance(v, dict) for v in value)) else "key"
        return error(f"unknown {what}{did_you_mean(loc[-1], allowed)}", path=path, key=key,
                     value=NO_VALUE if what == "table" else value, allowed=", ".join(allowed))
    if kind == "missing":
        if _is_model(ann):
            return error("missing table", path=path, key=f"[{'.'.join(str(p) for p in loc)}]",
                         allowed=desc or ", ".join(_keys(ann)))
        return error("missing key", path=path, key=key, allowed=desc or _kind(ann, meta))
    if kind == "value_error":
        cause = (e.get("ctx") or {}).get("error")
        if isinstance(cause, InputFileError):
            return error(cause.reason, path=path, key=key, value=value, allowed=cause.allowed)
        return error(str(cause), path=path, key=key, value=value)
    if kind == "literal_error":
        choices = typing.get_args(ann) if typing.get_origin(ann) is Literal else ()
        return error(f"not one of the choices{did_you_mean(value, choices)}", path=path, key=key, value=value,
                     allowed=_choices(choices) or (e.get("ctx") or {}).get("expected", ""))
    if kind in _RANGE_ERRORS:
        return error("out of range", path=path, key=key, value=value, allowed=_range(meta) or e["msg"])
    if kind == "too_short":
        n = (e.get("ctx") or {}).get("min_length", 1)
        return error("empty" if n == 1 and not value else f"fewer than {n} items", path=path, key=key,
                     value=value, allowed=desc or _kind(ann, meta))
    if kind in _TYPE_WORDS:
        table = typing.get_origin(ann) is dict or _is_model(ann)
        return error(_TYPE_WORDS[kind], path=path, key=key, value=value,
                     allowed=(desc if table and desc else _kind(ann, meta)) or desc)
    msg = e["msg"]
    return error(msg[:1].lower() + msg[1:], path=path, key=key, value=value, allowed=desc)
