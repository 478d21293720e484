"""Checks of public arguments: each error names the argument, what it got and what it needs.

Wrong types raise ``TypeError``, wrong values ``ValueError`` (the Rust core checks the ranges).
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np


def _got(v: Any) -> str:
    text = repr(v)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{text} ({type(v).__name__})"


def is_int(v: Any) -> bool:
    """An integer that is not a bool (numpy integers included)."""
    return isinstance(v, numbers.Integral) and not isinstance(v, bool | np.bool_)


def is_real(v: Any) -> bool:
    """A real number that is not a bool (ints, floats, numpy reals)."""
    return isinstance(v, numbers.Real) and not isinstance(v, bool | np.bool_)


def integer(name: str, v: Any, *, minimum: int | None = None) -> int:
    """``v`` as an int; a ``TypeError`` for anything that is not an integer (1.5, '3', True)."""
    if not is_int(v):
        raise TypeError(f"{name}: expected an integer, got {_got(v)}")
    v = int(v)
    if minimum is not None and v < minimum:
        raise ValueError(f"{name}: must be >= {minimum}, got {v}")
    return v


def optional_integer(name: str, v: Any, *, minimum: int | None = None) -> int | None:
    return None if v is None else integer(name, v, minimum=minimum)


def real(name: str, v: Any) -> float:
    """``v`` as a float; a ``TypeError`` for strings, bools, complex numbers, objects."""
    if not is_real(v):
        raise TypeError(f"{name}: expected a number, got {_got(v)}")
    return float(v)


def optional_real(name: str, v: Any) -> float | None:
    return None if v is None else real(name, v)


def boolean(name: str, v: Any) -> bool:
    """``v`` as a bool: ``True``/``False`` (or numpy's) only, not ``'yes'`` or 1."""
    if not isinstance(v, bool | np.bool_):
        raise TypeError(f"{name}: expected True or False, got {_got(v)}")
    return bool(v)


def sequence(name: str, v: Any, item: Any, length: int | None = None) -> list[Any]:
    """A list or tuple (or 1-D array) whose items pass ``item(name[i], x)``."""
    if isinstance(v, np.ndarray):
        if v.ndim != 1:
            raise ValueError(f"{name}: expected a 1-D sequence, got shape {v.shape}")
        v = v.tolist()
    if isinstance(v, str | bytes) or not isinstance(v, Sequence):
        raise TypeError(f"{name}: expected a list of numbers, got {_got(v)}")
    if length is not None and len(v) != length:
        raise ValueError(f"{name}: expected {length} numbers, got {len(v)}")
    return [item(f"{name}[{i}]", x) for i, x in enumerate(v)]


def optional_sequence(name: str, v: Any, item: Any, length: int | None = None) -> list[Any] | None:
    return None if v is None else sequence(name, v, item, length)


def options_dict(v: Any, allowed: Sequence[str]) -> dict[str, Any]:
    """``reset(options=...)``: None or a dict with only the ``allowed`` keys."""
    if v is None:
        return {}
    if not isinstance(v, dict):
        raise TypeError(f"options: expected a dict or None, got {_got(v)}")
    unknown = sorted(str(k) for k in v if k not in allowed)
    if unknown:
        want = ", ".join(allowed) if allowed else "none"
        raise ValueError(f"options: unknown key {unknown[0]!r} (expected: {want})")
    return v


def real_array(name: str, v: Any) -> np.ndarray:
    """``v`` as a float64 array; a ``TypeError`` for bools, complex, strings, objects."""
    try:
        a = np.asarray(v)
    except Exception as e:  # ragged lists and the like
        raise ValueError(f"{name}: not an array of numbers ({e})") from None
    if a.dtype.kind not in "fiu":
        raise TypeError(f"{name}: expected an array of real numbers, got dtype {a.dtype}")
    return a.astype(np.float64)
