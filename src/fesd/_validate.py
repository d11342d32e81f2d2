"""The argument checks every module of fesd uses (the earliest layer: NumPy and CasADi only).

Each check raises `ValueError` naming the argument and what was expected, and
returns the value in its canonical type (``int``, ``float``, ``bool``, a
float array), so that callers never repeat a check of their own. Integers are
``int`` or any NumPy integer, numbers also any NumPy float; ``bool`` is never
a number here (``True`` as a step count is a mistake, not a 1).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Collection, Container, Mapping
from dataclasses import fields
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

if TYPE_CHECKING:  # typing only: no runtime dependency
    from typing_extensions import TypeIs

__all__ = [
    "as_vector",
    "check_bool",
    "check_choice",
    "check_int",
    "check_number",
    "check_positive",
    "check_symbols",
    "is_int",
    "is_number",
    "split_options",
    "symbol_id",
    "symbol_ids",
    "symbol_vector",
]


def check_bool(name: str, value: object) -> bool:
    """``value`` if it is ``True`` or ``False`` (not 0/1, not ``np.bool_``)."""
    if not isinstance(value, bool):
        raise ValueError(f"{name}: expected True or False, got {value!r}")
    return value


def is_int(value: object) -> TypeIs[int | np.integer]:
    """``value`` is an ``int`` or NumPy integer, not a ``bool``."""
    return not isinstance(value, bool) and isinstance(value, numbers.Integral)


def is_number(value: object) -> TypeIs[float | np.integer | np.floating]:
    """``value`` is a real number (NumPy's included), not a ``bool``."""
    return not isinstance(value, bool) and isinstance(value, numbers.Real)


def check_int(name: str, value: object, low: int | None = None, *, context: str = "") -> int:
    """``value`` as an ``int``, optionally ``>= low``; ``context`` ends the expectation."""
    if not is_int(value) or (low is not None and value < low):
        bound = f" >= {low}" if low is not None else ""
        raise ValueError(f"{name}: expected an integer{bound}{context}, got {value!r}")
    return int(value)


def check_number(
    name: str,
    value: object,
    *,
    low: float | None = None,
    low_open: bool = False,
    finite: bool = True,
) -> float:
    """``value`` as a ``float``: not NaN, finite unless ``finite=False``, ``>= low`` (``> low``)."""
    if not is_number(value):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    v = float(value)
    if math.isnan(v) or (finite and math.isinf(v)):
        raise ValueError(f"{name}: expected a {'finite ' if finite else ''}number, got {value!r}")
    if low is not None and (v < low or (low_open and v == low)):
        bound = ">" if low_open else ">="
        kind = "finite number" if finite else "number"
        raise ValueError(f"{name}: expected a {kind} {bound} {low:g}, got {value!r}")
    return v


def check_positive(name: str, value: object, *, integer: bool = False, finite: bool = True):
    """``value`` ``> 0``: an ``int`` with ``integer=True``, else a ``float`` (``inf`` allowed
    with ``finite=False``)."""
    if integer:
        if not is_int(value) or value <= 0:
            raise ValueError(f"{name}: expected an integer > 0, got {value!r}")
        return int(value)
    if not is_number(value):
        raise ValueError(f"{name}: expected a number > 0, got {value!r}")
    v = float(value)
    if math.isnan(v) or v <= 0 or (finite and math.isinf(v)):
        raise ValueError(
            f"{name}: expected a {'finite ' if finite else ''}number > 0, got {value!r}"
        )
    return v


def check_fraction(name: str, value: object, *, expected: str = "a value in (0, 1)") -> float:
    """``value`` as a ``float`` strictly between 0 and 1 (a reduction factor)."""
    if not is_number(value) or not 0 < float(value) < 1:
        raise ValueError(f"{name}: expected {expected}, got {value!r}")
    return float(value)


def check_choice(name: str, value: object, choices) -> None:
    """``value`` is one of ``choices`` (any iterable of names, e.g. a registry's keys)."""
    if value not in choices:
        raise ValueError(f"{name}: expected one of {list(choices)}, got {value!r}")


def check_symbols(name: str, expr: ca.SX, known: Container[int], what: str) -> None:
    """``expr`` depends on no symbol outside ``known`` (identities, `symbol_ids`).

    Raises ``ValueError("{name}: depends on [names], which are not {what}")``,
    the foreign symbols sorted by name.
    """
    foreign = sorted(n for k, n in symbol_ids(expr).items() if k not in known)
    if foreign:
        raise ValueError(f"{name}: depends on {foreign}, which are not {what}")


def symbol_vector(value: object, name: str) -> ca.SX:
    """``value`` as a column of distinct CasADi symbols (a row is transposed).

    Raises ``ValueError`` naming ``name`` for anything else: not an ``SX``, a
    matrix, or expressions that are not plain symbols.
    """
    if not isinstance(value, ca.SX):
        raise ValueError(f"{name}: expected a CasADi SX symbol vector, got {type(value).__name__}")
    if value.size2() != 1:
        if value.size1() == 1:
            value = value.T
        else:
            raise ValueError(f"{name}: expected a column vector, got shape {value.shape}")
    if value.numel() > 0 and not value.is_valid_input():
        raise ValueError(f"{name}: must be purely symbolic (e.g. ca.SX.sym('{name}', n))")
    return value


def as_vector(
    value: object,
    n: int,
    name: str,
    *,
    broadcast: bool = False,
    finite: bool = True,
    flatten: bool = True,
) -> np.ndarray:
    """``value`` as a new float array of shape ``(n,)``.

    Parameters
    ----------
    value : array_like
    n : int
        Expected number of entries.
    name : str
        Argument name for messages.
    broadcast : bool
        Repeat a single number ``n`` times (bounds given as one value).
    finite : bool
        ``True``: every entry finite. ``False``: ``+-inf`` allowed (bounds), NaN never.
    flatten : bool
        ``True``: any shape with ``n`` entries (a column, a row). ``False``: exactly
        ``(n,)`` (or a scalar when ``n == 1``); a 2-D array is then a mistake.
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: expected numbers, got {type(value).__name__}") from err
    if flatten or arr.ndim == 0:
        arr = arr.ravel()
    if broadcast and arr.size == 1 and n != 1:
        arr = np.full(n, float(arr[0]))
    if arr.shape != (n,):
        if flatten:
            raise ValueError(f"{name}: expected {n} entries, got {arr.size}")
        raise ValueError(f"{name}: expected shape ({n},), got {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: entries must be finite, got {arr}")
    if np.any(np.isnan(arr)):
        raise ValueError(f"{name}: entry {int(np.flatnonzero(np.isnan(arr))[0])} is NaN")
    return arr


def symbol_id(sym: ca.SX) -> int:
    """The identity of a scalar CasADi symbol.

    By identity, not by name: two symbols may share a name (``SX.sym("x")``
    twice), and a name says nothing about which one an expression holds.
    """
    return sym.element_hash()


def symbol_ids(expr: ca.SX) -> dict[int, str]:
    """The symbols ``expr`` depends on: identity -> name (the name for messages)."""
    return {symbol_id(s): str(s) for s in ca.symvar(expr)}


def split_options(
    kwargs: Mapping[str, object],
    *classes: type,
    exclude: Collection[str] = (),
    context: str = "",
) -> list[dict]:
    """Route keyword options to the dataclasses that own them (by field name): one dict
    per class, each key in the first class that has that field.

    Names in ``exclude`` are no option here (a caller sets them). Raises
    ``ValueError`` naming the first keyword no class knows, with ``context``
    (such as ``" of method 'scholtes'"``) and the valid names.
    """
    names = [{f.name for f in fields(c)} - set(exclude) for c in classes]
    routed: list[dict] = [{} for _ in classes]
    for key, value in kwargs.items():
        owner = next((i for i, n in enumerate(names) if key in n), None)
        if owner is None:
            valid = sorted(set().union(*names))
            raise ValueError(f"{key}: unknown option{context}; valid options are {valid}")
        routed[owner][key] = value
    return routed
