"""Every public docstring of the package is valid numpydoc (``numpydoc.validate``).

What is checked: each module of ``iehec_ocp`` is imported and every public object DEFINED in it
(functions, classes, and the public methods and properties a class defines itself) is validated by
``numpydoc.validate.validate``.  Names starting with ``_`` are skipped, as are objects imported from
another module (their own module checks them), dataclass- and pydantic-generated members and enum
members.  One test per module, so a failure names the file; its message lists every failure as
``module.qualname: CODE message``.

Checks enforced (``CHECKS``):

- GL02, GL03, GL05, GL06, GL07, GL08, GL09, GL10: closing quotes on their own line, no double blank
  lines, no tabs, only numpydoc sections and in numpydoc's order, a docstring exists, deprecation
  first, reST directives with ``::``.  GL01 is NOT enforced: the project puts the summary on the
  first line, right after the opening quotes (``\"\"\"Summary.``), which GL01 accepts anyway but some
  numpydoc versions flag for one-line docstrings.
- SS01, SS02, SS03, SS06: a one-line summary that starts with a capital and ends with a period.
  SS05 (infinitive verb) is not enforced: summaries such as "Energy account of a run." are nouns.
- PR01-PR10: every parameter of the signature documented, in order, with a type and a sentence.
- RT01-RT05: a function that returns something has a Returns section with a type and a sentence.
- YD01: a generator has a Yields section.

Not enforced: ES01 (extended summary), SA01-SA04 (See Also), EX01 (Examples).

Convention for dataclasses, named tuples and pydantic models: their fields are documented once,
under ``Attributes`` (they are what a reader of the object uses).  numpydoc takes the generated
constructor's signature for the class and reports the fields as undocumented parameters (PR01) or
out of order (PR03); here the class's parameters count as documented when they appear under
``Parameters`` or ``Attributes``, in the signature's order.  Private fields (``_cache``) are not
asked for, and fields inherited from a base dataclass are documented by the class that declares
them.  A class with a hand-written ``__init__`` documents its arguments under ``Parameters`` in the
class docstring, as numpydoc expects; a class that inherits its constructor unchanged (a component
subclass of :class:`~iehec_ocp.model.component.Component`, an exception) is not asked to repeat the
base class's ``Parameters``; neither are an enum's "constructor" (a value lookup) and a
``typing.Protocol`` (never instantiated).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import importlib
import inspect
import pkgutil

import numpydoc.docscrape
import numpydoc.validate
import pytest

import iehec_ocp

CHECKS = frozenset(
    {"GL02", "GL03", "GL05", "GL06", "GL07", "GL08", "GL09", "GL10"}
    | {"SS01", "SS02", "SS03", "SS06"}
    | {f"PR{i:02d}" for i in range(1, 11)}
    | {f"RT{i:02d}" for i in range(1, 6)}
    | {"YD01"}
)
# parameter-matching checks that the Attributes convention replaces for field-generated constructors
SIGNATURE_CHECKS = frozenset({"PR01", "PR02", "PR03"})


def _module_names() -> list[str]:
    names = [iehec_ocp.__name__]
    for info in pkgutil.walk_packages(iehec_ocp.__path__, prefix=iehec_ocp.__name__ + "."):
        names.append(info.name)
    return sorted(names)


def _is_pydantic_model(cls: type) -> bool:
    return any(base.__module__.startswith("pydantic") and base.__name__ == "BaseModel" for base in cls.__mro__)


def _has_generated_init(cls: type) -> bool:
    """Whether the constructor is generated from the fields (dataclass, named tuple, pydantic)."""
    if _is_pydantic_model(cls):
        return "__init__" not in vars(cls)
    if dataclasses.is_dataclass(cls):
        # the generated __init__ is compiled from a string: it has no source file
        code = getattr(getattr(cls, "__init__", None), "__code__", None)
        return code is not None and code.co_filename.startswith("<")
    return issubclass(cls, tuple) and hasattr(cls, "_fields")


def _inherits_init(cls: type) -> bool:
    """Whether the constructor comes unchanged from a base class (documented there)."""
    return not any(name in vars(cls) for name in ("__init__", "__new__", "__signature__"))


def _is_protocol(cls: type) -> bool:
    return bool(getattr(cls, "_is_protocol", False))


def _member_function(cls: type, name: str, value: object) -> object | None:
    """The function behind a class member, or None when it is not a checked method or property."""
    if isinstance(value, (staticmethod, classmethod)):
        value = value.__func__
    if isinstance(value, property):
        return value if value.fget is not None and value.fget.__module__ == cls.__module__ else None
    if isinstance(value, functools.cached_property):
        return value if value.func.__module__ == cls.__module__ else None
    if inspect.isfunction(value) and value.__module__ == cls.__module__:
        return value
    return None


def _public_objects(module_name: str) -> list[tuple[str, object]]:
    """(qualified name, object) of every public function, class, method and property defined in a module."""
    module = importlib.import_module(module_name)
    out = []
    for name, obj in vars(module).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != module_name:
            continue
        if inspect.isfunction(obj):
            out.append((f"{module_name}.{name}", obj))
        elif inspect.isclass(obj):
            out.append((f"{module_name}.{name}", obj))
            for attr, value in vars(obj).items():
                if attr.startswith("_") or (issubclass(obj, enum.Enum) and isinstance(value, obj)):
                    continue
                if _member_function(obj, attr, value) is not None:
                    out.append((f"{module_name}.{name}.{attr}", value))
    return out


def _documented_names(section: list) -> list[str]:
    names = []
    for param in section:
        names += [n.strip() for n in param.name.split(",") if n.strip()]
    return names


def _field_signature_errors(obj: type) -> list[tuple[str, str]]:
    """PR01/PR02/PR03 for a field-generated constructor: fields may be under Parameters or Attributes."""
    try:
        params = [p for p in inspect.signature(obj).parameters if p not in ("self", "cls")]
    except (TypeError, ValueError):
        return []
    doc = numpydoc.docscrape.ClassDoc(obj, config={"show_class_members": False})
    documented = _documented_names(doc["Parameters"]) + _documented_names(doc["Attributes"])
    # private fields (``_cache``) are not part of the documented interface; fields inherited from a base
    # dataclass are documented by the class that declares them
    own = vars(obj).get("__annotations__", {})
    params = [p for p in params if not p.startswith("_") and (p in own or p in documented)]
    errs = []
    missing = [p for p in params if p not in documented]
    if missing:
        errs.append(("PR01", f"Parameters {missing} documented neither under Parameters nor Attributes"))
    order = [d for d in documented if d in params]
    if not missing and order != params:
        errs.append(("PR03", f"Wrong parameters order. Actual: {params}. Documented: {order}"))
    return errs


def _errors(qualified: str, obj: object) -> list[tuple[str, str]]:
    result = numpydoc.validate.validate(qualified)
    errs = [(code, msg) for code, msg in result["errors"] if code in CHECKS]
    if inspect.isclass(obj) and _has_generated_init(obj):
        errs = [e for e in errs if e[0] not in SIGNATURE_CHECKS] + _field_signature_errors(obj)
    elif inspect.isclass(obj) and (issubclass(obj, enum.Enum) or _inherits_init(obj) or _is_protocol(obj)):
        # an enum's "constructor" is a value lookup; an inherited constructor is documented by its class;
        # a typing.Protocol is never instantiated
        errs = [e for e in errs if e[0] not in SIGNATURE_CHECKS]
    return errs


@pytest.mark.parametrize("module_name", _module_names())
def test_docstrings_are_numpydoc(module_name):
    failures = [
        f"{qualified}: {code} {msg}"
        for qualified, obj in _public_objects(module_name)
        for code, msg in _errors(qualified, obj)
    ]
    if failures:
        pytest.fail(f"{len(failures)} numpydoc failures in {module_name}:\n" + "\n".join(failures), pytrace=False)
