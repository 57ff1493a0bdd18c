"""Validation helpers shared by every settings object in smampc.

Every invalid setting raises a :class:`ValueError` (or :class:`TypeError` for a wrong
type) whose message names the parameter, the value received and the allowed range, e.g.::

    ValueError: forgetting=1.5 is outside the allowed range (0, 1]
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "check_array",
    "check_finite",
    "check_int",
    "check_range",
]


def _fmt_interval(lo: float, hi: float, lo_open: bool, hi_open: bool) -> str:
    left = "(" if lo_open else "["
    right = ")" if hi_open else "]"
    return f"{left}{lo:g}, {hi:g}{right}"


def check_finite(name: str, value: Any) -> float:
    """Return ``value`` as a float, raising if it is not a finite real number."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name}={value!r} must be a real number") from exc
    if not math.isfinite(v):
        raise ValueError(f"{name}={v!r} must be finite")
    return v


def check_range(
    name: str,
    value: Any,
    lo: float = -math.inf,
    hi: float = math.inf,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """Return ``value`` as a finite float inside the interval, else raise ``ValueError``.

    Parameters
    ----------
    name : str
        Parameter name quoted in the error message.
    value : float
        Value to check.
    lo, hi : float
        Interval ends (``±inf`` for unbounded).
    lo_open, hi_open : bool
        Whether the corresponding end is excluded.
    """
    v = check_finite(name, value)
    bad_lo = v <= lo if lo_open else v < lo
    bad_hi = v >= hi if hi_open else v > hi
    if bad_lo or bad_hi:
        raise ValueError(
            f"{name}={v:g} is outside the allowed range {_fmt_interval(lo, hi, lo_open, hi_open)}"
        )
    return v


def check_int(name: str, value: Any, minimum: int = 0, maximum: int | None = None) -> int:
    """Return ``value`` as an int in ``[minimum, maximum]``, else raise."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name}={value!r} must be an integer")
    v = int(value)
    if v < minimum or (maximum is not None and v > maximum):
        hi = "inf" if maximum is None else str(maximum)
        raise ValueError(f"{name}={v} is outside the allowed range [{minimum}, {hi}]")
    return v


def check_array(
    name: str,
    value: ArrayLike | Iterable[float],
    *,
    ndim: int = 1,
    min_len: int = 0,
    finite: bool = True,
) -> NDArray[np.float64]:
    """Return ``value`` as a float64 array of dimension ``ndim``, validated."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be array-like of real numbers, got {value!r}") from exc
    if arr.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-dimensional, got shape {arr.shape}")
    if ndim == 1 and arr.shape[0] < min_len:
        raise ValueError(f"{name} needs at least {min_len} values, got {arr.shape[0]}")
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must contain only finite values, got {arr!r}")
    return arr
