"""Validation helpers shared by every parameter dataclass.

One helper writes every message the same way, naming the field, the allowed type and range and
the value given, e.g. ``ValueError: APTSMCParams.k1 must be in (0, 1); got 1.5`` or
``ValueError: ASMCParams.lam must be a real number in (0, inf); got '0.5' (str)``.

The helpers check types as well as ranges: a real number is an ``int``, ``float`` or NumPy
integer/floating scalar (never a ``bool``, a string or None); an integer is an ``int`` or NumPy
integer (never a ``bool`` or a float); a vector is a list, tuple or 1-D array of real numbers.
When a helper reads the value from a dataclass instance (``value`` not given), it stores the
validated value back on it: a real number as a Python ``float``, an integer as ``int``, a
vector as a tuple of Python floats and a choice as the matching element of ``choices``. A frozen dataclass thus never keeps a list, an
array or a NumPy scalar given for one of its fields.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

__all__ = [
    "check_range", "check_vector", "check_choice", "check_int", "check_bool", "check_instance",
    "check_items", "fmt_interval", "is_real",
]

#: Marks "read the value from ``obj``" (None is a value to check, not a request to read it).
_FROM_OBJ: Any = object()


def _fmt(v: Any) -> str:
    """repr of a value, with NumPy scalars shown as plain Python numbers."""
    if isinstance(v, np.generic):
        v = v.item()
    return repr(v)


def _got(v: Any) -> str:
    """The value and its type, for a type error (``'0.5' (str)``)."""
    text = _fmt(v)
    if len(text) > 80:
        text = text[:77] + "..."
    return f"{text} ({type(v).__name__})"


def _owner(obj: Any) -> str:
    return obj if isinstance(obj, str) else type(obj).__name__


def _read(obj: Any, name: str, value: Any) -> Any:
    return getattr(obj, name) if value is _FROM_OBJ else value


def _store(obj: Any, name: str, value: Any, converted: Any) -> None:
    """Store the converted value back on a dataclass the value was read from."""
    if value is _FROM_OBJ and not isinstance(obj, str) and dataclasses.is_dataclass(obj):
        current = getattr(obj, name)
        if type(current) is not type(converted) or current != converted:
            object.__setattr__(obj, name, converted)


def is_real(v: Any) -> bool:
    """True for an int, float or NumPy integer/floating scalar (or 0-d array); False for a bool."""
    if isinstance(v, np.ndarray):
        return v.ndim == 0 and v.dtype.kind in "iuf"
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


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
    value: Any = _FROM_OBJ,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """Check that a scalar field is a finite real number in an interval.

    Parameters
    ----------
    obj : object or str
        The owner (its class name prefixes the message) or a name string.
    name : str
        Field name; read from ``obj`` when ``value`` is not given (and then stored back on a
        dataclass ``obj`` as a Python float).
    value : object, optional
        The value to check.
    low, high : float, optional
        Bounds; None means unbounded.
    low_open, high_open : bool
        Whether the bound itself is excluded.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        Not a real number (a bool, a string, None, a sequence ...), not finite, or outside the
        interval; the message names the field, the interval and the value given.
    """
    v = _read(obj, name, value)
    where = f"{_owner(obj)}.{name}"
    interval = fmt_interval(low, high, low_open, high_open)
    if not is_real(v):
        raise ValueError(f"{where} must be a real number in {interval}; got {_got(v)}")
    fv = float(v)
    if not _in_range(fv, low, high, low_open, high_open):
        raise ValueError(f"{where} must be in {interval}; got {_fmt(v)}")
    _store(obj, name, value, fv)
    return fv


def check_vector(
    obj: Any,
    name: str,
    value: Any = _FROM_OBJ,
    *,
    size: int,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> np.ndarray:
    """Check a fixed-length finite vector of real numbers, elementwise in an interval.

    A list, tuple or 1-D array is accepted (a string, None, a scalar, a mapping or a set is not,
    nor an element that is a bool or a string); read from a dataclass ``obj``, the value is
    stored back as a tuple of Python floats.

    Returns
    -------
    ndarray (size,)
    """
    v = _read(obj, name, value)
    where = f"{_owner(obj)}.{name}"
    interval = fmt_interval(low, high, low_open, high_open)
    what = f"a sequence of {size} real numbers in {interval}"
    if isinstance(v, np.ndarray):
        ok = v.dtype.kind in "iuf" or (v.dtype.kind == "O" and all(is_real(e) for e in v.ravel()))
    elif isinstance(v, (list, tuple)):
        ok = all(is_real(e) for e in v)
    else:
        ok = False
    if not ok:
        raise ValueError(f"{where} must be {what}; got {_got(v)}")
    arr = np.asarray(v, dtype=float)
    if arr.shape != (size,):
        raise ValueError(f"{where} must have shape ({size},); got shape {arr.shape}")
    for i, e in enumerate(arr):
        if not _in_range(float(e), low, high, low_open, high_open):
            raise ValueError(f"{where}[{i}] must be in {interval}; got {_fmt(e)}")
    _store(obj, name, value, tuple(float(e) for e in arr))
    return arr


def check_choice(obj: Any, name: str, choices, value: Any = _FROM_OBJ) -> Any:
    """Check that a field is one of a fixed set of choices (of the same type: ``True`` is not
    ``1``, ``1.0`` is not ``"1.0"``); read from a dataclass ``obj``, the matching choice is
    stored back."""
    v = _read(obj, name, value)
    for c in choices:
        if isinstance(c, bool) != isinstance(v, bool):
            continue
        if isinstance(c, str) != isinstance(v, str):
            continue
        try:
            same = bool(v == c)
        except Exception:  # noqa: BLE001 - arrays and odd types compare to no choice
            same = False
        if same:
            _store(obj, name, value, c)
            return c
    opts = ", ".join(repr(c) for c in choices)
    raise ValueError(f"{_owner(obj)}.{name} must be one of {opts}; got {_got(v) if not isinstance(v, str) else _fmt(v)}")


def check_int(obj: Any, name: str, value: Any = _FROM_OBJ, *, low: int | None = None,
              high: int | None = None) -> int:
    """Check an integer field in a closed interval (an int or NumPy integer; not a bool, not a
    float, not a string); read from a dataclass ``obj``, it is stored back as ``int``."""
    v = _read(obj, name, value)
    where = f"{_owner(obj)}.{name}"
    interval = fmt_interval(low, high, False, False)
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise ValueError(f"{where} must be an integer in {interval}; got {_got(v)}")
    if (low is not None and v < low) or (high is not None and v > high):
        raise ValueError(f"{where} must be an integer in {interval}; got {_fmt(v)}")
    _store(obj, name, value, int(v))
    return int(v)


def check_bool(obj: Any, name: str, value: Any = _FROM_OBJ) -> bool:
    """Check a flag: ``True`` or ``False`` (or a NumPy bool), never 0/1 or a string; read from a
    dataclass ``obj``, it is stored back as ``bool``."""
    v = _read(obj, name, value)
    if not isinstance(v, (bool, np.bool_)):
        raise ValueError(f"{_owner(obj)}.{name} must be True or False; got {_got(v)}")
    _store(obj, name, value, bool(v))
    return bool(v)


def _a(cls: type) -> str:
    n = cls.__name__
    return f"an {n}" if n[:1] in "AEIOU" else f"a {n}"


def check_instance(obj: Any, name: str, types: type | tuple[type, ...], value: Any = _FROM_OBJ, *,
                   optional: bool = False, hint: str = "") -> Any:
    """Check that a field is an instance of ``types`` (or None when ``optional``).

    The message names the field, the type(s) wanted and the value given, e.g.
    ``Scenario.noise must be a SensorNoise or None; got 5 (int)``; ``hint`` is appended to the
    wanted type (e.g. ``" (None: no obstacles)"``).
    """
    v = _read(obj, name, value)
    if v is None and optional:
        return None
    types = types if isinstance(types, tuple) else (types,)
    if not isinstance(v, types):
        want = " or ".join(_a(t) for t in types) + (" or None" if optional else "")
        raise ValueError(f"{_owner(obj)}.{name} must be {want}{hint}; got {_got(v)}")
    return v


def check_items(obj: Any, name: str, types: type | tuple[type, ...], value: Any = _FROM_OBJ, *,
                min_len: int = 0) -> tuple:
    """Check a list or tuple whose items are instances of ``types`` (at least ``min_len``);
    read from a dataclass ``obj``, it is stored back as a tuple."""
    v = _read(obj, name, value)
    types = types if isinstance(types, tuple) else (types,)
    want = " or ".join(t.__name__ for t in types)
    where = f"{_owner(obj)}.{name}"
    want = (f"a non-empty tuple of {want}" if min_len == 1
            else f"a tuple of at least {min_len} {want}" if min_len else f"a tuple of {want}")
    if not isinstance(v, (list, tuple)) or len(v) < min_len:
        raise ValueError(f"{where} must be {want}; got {_got(v)}")
    for i, e in enumerate(v):
        if not isinstance(e, types):
            raise ValueError(f"{where}[{i}] must be {' or '.join(_a(t) for t in types)}; got {_got(e)}")
    _store(obj, name, value, tuple(v))
    return tuple(v)
