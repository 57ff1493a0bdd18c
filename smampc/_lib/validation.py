"""Validation helpers shared by every settings object in smampc.

Every invalid setting raises a :class:`~smampc.exceptions.SettingsError` (a ``ValueError``),
or :class:`~smampc.exceptions.SettingsTypeError` (also a ``TypeError``) for a wrong type, whose
message names the parameter, the value received and the allowed range, e.g.::

    ValueError: forgetting=1.5 is outside the allowed range (0, 1]
    TypeError: du_max='x' must be a real number in the allowed range (0, inf]
    ValueError: dt=nan is not a number; the allowed range is (0, inf]
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc.exceptions import SettingsError, SettingsTypeError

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


def _as_real(name: str, value: Any, allowed: str) -> float:
    """``float(value)`` for a real scalar, else ``TypeError`` naming name, value and range.

    Strings, bytes, ``None``, booleans and complex numbers are refused even where ``float``
    would accept them (``float("1.5")``, ``float(True)``): a setting is a number, not a
    spelling of one.
    """
    if isinstance(value, (str, bytes, bool, np.bool_, complex, np.complexfloating)) or (
        value is None
    ):
        raise SettingsTypeError(
            f"{name}={value!r} must be a real number in the allowed range {allowed}")
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError) as exc:
        raise SettingsTypeError(
            f"{name}={value!r} must be a real number in the allowed range {allowed}"
        ) from exc


def check_finite(name: str, value: Any) -> float:
    """Return ``value`` as a float, raising if it is not a finite real number.

    Raises
    ------
    TypeError
        ``value`` is not a real number (a string, ``None``, a bool, …).
    ValueError
        ``value`` is NaN or ±inf.
    """
    allowed = "(-inf, inf)"
    v = _as_real(name, value, allowed)
    if not math.isfinite(v):
        raise SettingsError(f"{name}={v!r} must be finite; the allowed range is {allowed}")
    return v


def check_range(
    name: str,
    value: Any,
    lo: float = -math.inf,
    hi: float = math.inf,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    finite: bool = True,
) -> float:
    """Return ``value`` as a float inside the interval, else raise.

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
    finite : bool
        If True (default) ±inf are refused even at an unbounded end (the message still shows
        that end as ``inf]``, the format the messages have always had); if False an infinite
        end is included unless it is open (``(0, inf]``: ``inf`` allowed, as for an optional
        limit that is off at inf).

    Raises
    ------
    TypeError
        ``value`` is not a real number, e.g. ``"du_max='x' must be a real number in the
        allowed range (0, inf]"``.
    ValueError
        ``value`` is NaN, infinite (``finite=True``) or outside the interval, e.g.
        ``"forgetting=1.5 is outside the allowed range (0, 1]"``.
    """
    allowed = _fmt_interval(lo, hi, lo_open, hi_open)
    v = _as_real(name, value, allowed)
    if math.isnan(v):
        raise SettingsError(f"{name}=nan is not a number; the allowed range is {allowed}")
    if finite and math.isinf(v):
        raise SettingsError(f"{name}={v!r} must be finite; the allowed range is {allowed}")
    bad_lo = v <= lo if lo_open else v < lo
    bad_hi = v >= hi if hi_open else v > hi
    if bad_lo or bad_hi:
        raise SettingsError(f"{name}={v:g} is outside the allowed range {allowed}")
    return v


def check_int(name: str, value: Any, minimum: int = 0, maximum: int | None = None) -> int:
    """Return ``value`` as an int in ``[minimum, maximum]``, else raise.

    Raises
    ------
    TypeError
        ``value`` is not an integer (floats, strings, ``None`` and bools are refused), e.g.
        ``"n2='x' must be an integer in the allowed range [1, inf]"``.
    ValueError
        ``value`` is outside the range, e.g. ``"n2=0 is outside the allowed range [1, inf]"``.
    """
    hi = "inf" if maximum is None else str(maximum)
    allowed = f"[{minimum}, {hi}]"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise SettingsTypeError(
            f"{name}={value!r} must be an integer in the allowed range {allowed}")
    v = int(value)
    if v < minimum or (maximum is not None and v > maximum):
        raise SettingsError(f"{name}={v} is outside the allowed range {allowed}")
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
        raise SettingsTypeError(
            f"{name} must be array-like of real numbers, got {value!r}") from exc
    if arr.ndim != ndim:
        raise SettingsError(f"{name} must be {ndim}-dimensional, got shape {arr.shape}")
    if ndim == 1 and arr.shape[0] < min_len:
        raise SettingsError(f"{name} needs at least {min_len} values, got {arr.shape[0]}")
    if finite and not np.all(np.isfinite(arr)):
        raise SettingsError(f"{name} must contain only finite values, got {arr!r}")
    return arr
