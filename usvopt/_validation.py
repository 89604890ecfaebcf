"""Validation helpers shared by every parameter dataclass.

One helper writes every message the same way, e.g.
``ValueError: APTSMCParams.k1 must be in (0, 1); got 1.5``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["check_range", "check_vector", "check_choice", "check_int", "fmt_interval"]


def _fmt(v: Any) -> str:
    """repr of a value, with NumPy scalars shown as plain Python numbers."""
    if isinstance(v, np.generic):
        v = v.item()
    return repr(v)


def _owner(obj: Any) -> str:
    return obj if isinstance(obj, str) else type(obj).__name__


def fmt_interval(low: float | None, high: float | None, low_open: bool, high_open: bool) -> str:
    """Format an interval such as ``(0, 1]`` or ``[0, inf)``."""
    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    left = "(" if (low is None or low_open) else "["
    right = ")" if (high is None or high_open) else "]"
    return f"{left}{lo}, {hi}{right}"


def _in_range(v: float, low, high, low_open, high_open) -> bool:
    if not math.isfinite(v):
        return False
    if low is not None and (v < low or (low_open and v == low)):
        return False
    if high is not None and (v > high or (high_open and v == high)):
        return False
    return True


def check_range(
    obj: Any,
    name: str,
    value: Any = None,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """Check that a scalar field lies in an interval; raise ``ValueError`` naming it.

    Parameters
    ----------
    obj : object or str
        The owner (its class name prefixes the message) or a name string.
    name : str
        Field name; read from ``obj`` when ``value`` is None.
    low, high : float, optional
        Bounds; None means unbounded.
    low_open, high_open : bool
        Whether the bound itself is excluded.
    """
    v = getattr(obj, name) if value is None else value
    where = f"{_owner(obj)}.{name}"
    interval = fmt_interval(low, high, low_open, high_open)
    try:
        fv = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{where} must be a real number in {interval}; got {_fmt(v)}") from None
    if not _in_range(fv, low, high, low_open, high_open):
        raise ValueError(f"{where} must be in {interval}; got {_fmt(v)}")
    return fv


def check_vector(
    obj: Any,
    name: str,
    value: Any = None,
    *,
    size: int,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> np.ndarray:
    """Check a fixed-length finite vector, elementwise in an interval."""
    v = getattr(obj, name) if value is None else value
    where = f"{_owner(obj)}.{name}"
    try:
        arr = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{where} must be a sequence of {size} real numbers; got {_fmt(v)}") from None
    if arr.shape != (size,):
        raise ValueError(f"{where} must have shape ({size},); got shape {arr.shape}")
    for i, e in enumerate(arr):
        if not _in_range(float(e), low, high, low_open, high_open):
            interval = fmt_interval(low, high, low_open, high_open)
            raise ValueError(f"{where}[{i}] must be in {interval}; got {_fmt(e)}")
    return arr


def check_choice(obj: Any, name: str, choices, value: Any = None) -> Any:
    """Check that a field is one of a fixed set of choices."""
    v = getattr(obj, name) if value is None else value
    if v not in choices:
        opts = ", ".join(repr(c) for c in choices)
        raise ValueError(f"{_owner(obj)}.{name} must be one of {opts}; got {_fmt(v)}")
    return v


def check_int(obj: Any, name: str, value: Any = None, *, low: int | None = None,
              high: int | None = None) -> int:
    """Check an integer field in a closed interval."""
    v = getattr(obj, name) if value is None else value
    where = f"{_owner(obj)}.{name}"
    interval = fmt_interval(low, high, False, False)
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise ValueError(f"{where} must be an integer in {interval}; got {_fmt(v)}")
    if (low is not None and v < low) or (high is not None and v > high):
        raise ValueError(f"{where} must be an integer in {interval}; got {_fmt(v)}")
    return int(v)
