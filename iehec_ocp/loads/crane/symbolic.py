"""Numbers in, numbers out; symbols in, expressions out: the helpers that let
every crane function (:mod:`~iehec_ocp.loads.crane.kinematics`,
:mod:`~iehec_ocp.loads.crane.geometry`, :mod:`~iehec_ocp.loads.crane.dynamics`)
be written once with CasADi operations.

A function tells with :func:`is_symbolic` whether any argument is a CasADi
``SX``/``MX``, splits its vector arguments with :func:`components` and hands
its result to :func:`finish`, which returns expressions as they are and
numbers as floats / NumPy arrays.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np

__all__ = [
    "is_symbolic",
    "components",
    "finish",
]


def is_symbolic(*args) -> bool:
    """Whether any argument is (or holds) a CasADi ``SX``/``MX`` expression.

    Lists and tuples are searched entry by entry, dataclass instances (the
    crane's :class:`~iehec_ocp.loads.crane.kinematics.CraneLinks`) field by
    field; anything else (floats, NumPy arrays, ``DM``) is numeric.

    Parameters
    ----------
    *args
        The arguments of a crane function.

    Returns
    -------
    bool
        True when a symbolic expression was found.
    """
    for a in args:
        if isinstance(a, ca.SX | ca.MX):
            return True
        if isinstance(a, list | tuple) and is_symbolic(*a):
            return True
        if (dataclasses.is_dataclass(a) and not isinstance(a, type)
                and is_symbolic(*(getattr(a, f.name) for f in dataclasses.fields(a)))):
            return True
    return False


def components(v, sizes: tuple[int, ...], name: str) -> list:
    """Split a vector argument into its entries; its length must be in ``sizes``.

    Parameters
    ----------
    v : sequence, array_like or casadi expression
        The vector.
    sizes : tuple of int
        Allowed numbers of entries.
    name : str
        Name of the argument (for the error message).

    Returns
    -------
    list
        The entries: CasADi elements, the sequence's items, or floats.

    Raises
    ------
    ValueError
        If the number of entries is not in ``sizes``.
    """
    if isinstance(v, ca.SX | ca.MX | ca.DM):
        n = v.numel()
        items = [v[i] for i in range(n)]
    elif isinstance(v, list | tuple):
        items = list(v)
        n = len(items)
    else:
        arr = np.asarray(v, dtype=float).ravel()
        items = [float(a) for a in arr]
        n = len(items)
    if n not in sizes:
        allowed = " or ".join(str(s) for s in sizes)
        raise ValueError(f"{name} has {n} entries; {allowed} are allowed")
    return items


def finish(expr, symbolic: bool):
    """Return expressions as they are, numbers as float / NumPy arrays.

    Parameters
    ----------
    expr : casadi expression or number
        A result.
    symbolic : bool
        Whether the inputs were symbolic (:func:`is_symbolic`).

    Returns
    -------
    float, ndarray or casadi expression
        ``expr`` itself if ``symbolic``; else a float for one entry, a 1-D
        array for a column, a 2-D array otherwise.
    """
    if symbolic:
        return expr
    arr = np.array(ca.DM(expr))
    if arr.size == 1:
        return float(arr.ravel()[0])
    if arr.ndim == 2 and arr.shape[1] == 1:
        return arr[:, 0]
    return arr
