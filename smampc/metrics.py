"""Tracking, step-response, energy and thermal metrics of a closed-loop run.

All metrics are computed over a *window* ``[t0, t1]`` of the run (s). The default is the one
the reference documents and :func:`smampc.sim.simulate_closed_loop` stores in
``result.metadata["metric_window"]``:

* sines: after the first period (``[start + period, ∞)``), so the transient from rest is out;
* steps: from the step time; pulses: from the pulse start; staircases: from the first level.

Definitions (``e = r − y`` on the measured signal by default, ``dt`` the sample time, sums
over the window's samples):

``rmse_mm``
    ``√(mean e²)``.
``max_abs_error_mm``
    ``max |e|``.
``iae_mm_s``
    ``Σ |e| dt`` (rectangle rule, consistent with the zero-order hold).
``overshoot_pct``, ``settling_time_s``, ``steady_state_error_mm``
    On the *step segment*: the first part of the window over which the reference is constant
    (a step: the whole window; a pulse: its on-phase; a staircase: its first level), ended
    ``controller_horizon`` samples (``result.metadata``; 0 for a PID) before the reference's
    next change — a predictive controller sees that change coming and leaves the level
    early, so the end of the level is not steady state. With
    ``r_f`` the reference on it, ``r_0`` the reference just before it and ``Δ = r_f − r_0``
    (the *reference* step; when the window starts at the run's first sample, ``r_0`` is
    replaced by the measurement ``y0`` there): overshoot
    ``= 100 · max(0, max(sign(Δ)(y − r_f))) / |Δ|``; settling time = time from the segment
    start to the first sample after which ``|y − r_f| < 0.02 |Δ|`` holds to the segment end
    (NaN if the last sample is outside); steady-state error = mean of ``e`` over the last 10 %
    of the segment. For a loop at rest on ``r_0`` when the step comes (``y0 = r_0``) these are
    ``control.step_info``'s definitions applied to ``y − y0`` with final value ``Δ``. Using the
    reference step rather than ``y0`` matters for predictive controllers, which start moving
    *before* the step from their preview: ``r_f − y0`` is then small and the overshoot
    relative to it meaningless. All three are NaN when the segment has fewer than 3 samples
    (a sine) or ``Δ = 0``.
``energy_J``
    ``Σ P dt`` with ``P`` the plant's power log (W), or ``Σ I² R dt`` if ``resistance`` is
    given.
``peak_temperature_C``
    Maximum wire temperature (NaN if the plant has none).
``max_current_A``, ``min_current_A``
    Extremes of the applied current.
``time_at_limit_s``
    ``dt`` times the number of samples with the applied current within ``1e-6 A`` of the upper
    limit ``I_max`` (the heating limit; time at 0 A is the plant cooling freely and is not
    counted).
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from smampc._lib.validation import check_range
from smampc.exceptions import SettingsError

__all__ = ["METRIC_KEYS", "compute_metrics", "step_segment_metrics"]

FloatArray = NDArray[np.float64]

METRIC_KEYS: tuple[str, ...] = (
    "rmse_mm",
    "max_abs_error_mm",
    "iae_mm_s",
    "overshoot_pct",
    "settling_time_s",
    "steady_state_error_mm",
    "energy_J",
    "peak_temperature_C",
    "max_current_A",
    "min_current_A",
    "time_at_limit_s",
)


def step_segment_metrics(
    time: FloatArray,
    y: FloatArray,
    r_final: float,
    *,
    band: float = 0.02,
    steady_fraction: float = 0.1,
    r_initial: float | None = None,
) -> dict[str, float]:
    """Overshoot (%), settling time (s) and steady-state error (mm) of one step segment.

    Parameters
    ----------
    time : ndarray, shape (n,), s
        Sample times; ``time[0]`` is the step time.
    y : ndarray, shape (n,), mm
        Response; ``y[0]`` is the value the step starts from.
    r_final : float
        Reference after the step (mm).
    band : float
        Settling band as a fraction of the step size ``|Δ|`` (default 2 %).
    steady_fraction : float
        Fraction of the segment, at its end, averaged for the steady-state error.
    r_initial : float, optional
        Reference before the step (mm); the step size is ``Δ = r_final − r_initial``.
        Default ``y[0]`` (``Δ = r_final − y[0]``, ``control.step_info``'s convention).

    Returns
    -------
    dict
        ``overshoot_pct``, ``settling_time_s``, ``steady_state_error_mm`` (NaN when
        ``n < 3`` or the step size is 0).
    """
    nan = {
        "overshoot_pct": math.nan,
        "settling_time_s": math.nan,
        "steady_state_error_mm": math.nan,
    }
    t = np.asarray(time, dtype=float)
    yy = np.asarray(y, dtype=float)
    if t.size < 3 or t.size != yy.size:
        return nan
    delta = float(r_final - (yy[0] if r_initial is None else r_initial))
    if delta == 0.0 or not math.isfinite(delta):
        return nan
    sgn = math.copysign(1.0, delta)
    # largest excursion beyond the final value, relative to the step
    peak = float(np.max(sgn * (yy - r_final)))
    overshoot = 100.0 * max(0.0, peak) / abs(delta)
    outside = np.nonzero(np.abs(yy - r_final) >= band * abs(delta))[0]
    settled = 0 if outside.size == 0 else int(outside[-1]) + 1
    settling = float(t[settled] - t[0]) if settled < t.size else math.nan
    n_ss = max(1, math.ceil(steady_fraction * t.size))
    sse = float(np.mean(r_final - yy[-n_ss:]))
    return {"overshoot_pct": overshoot, "settling_time_s": settling, "steady_state_error_mm": sse}


def compute_metrics(
    result: Any,
    *,
    window: tuple[float, float] | None = None,
    signal: Literal["measured", "position"] = "measured",
    resistance: float | None = None,
    i_max: float | None = None,
    band: float = 0.02,
    steady_fraction: float = 0.1,
) -> dict[str, float]:
    """The metrics of the module docstring for a :class:`smampc.sim.SimResult`.

    The stages: the window's samples (:func:`_window_samples`), the tracking metrics
    (:func:`_tracking_metrics`), the step segment (:func:`_step_segment`, then
    :func:`step_segment_metrics`), energy and heat (:func:`_energy_metrics`) and the current
    (:func:`_current_metrics`).

    Parameters
    ----------
    result : SimResult
        The run.
    window : (float, float), optional
        ``(t0, t1)`` in s, inclusive; default ``result.metadata["metric_window"]`` or the
        whole run.
    signal : {"measured", "position"}
        Track the sensor reading (default, what a controller sees) or the true position.
    resistance : float, optional
        Ω; if given, energy is ``Σ I² R dt`` instead of the plant's power log.
    i_max : float, optional
        Upper current limit (A); default ``result.metadata["i_max"]``.
    band : float
        Settling band fraction (default 0.02).
    steady_fraction : float
        Fraction of the step segment used for the steady-state error (default 0.1).

    Returns
    -------
    dict[str, float]
        Exactly the keys of :data:`METRIC_KEYS`.

    Raises
    ------
    ValueError
        Empty window, unknown ``signal``, or invalid options.
    """
    if signal not in ("measured", "position"):
        raise SettingsError(f"signal={signal!r} is not one of 'measured', 'position'")
    band = check_range("band", band, 0.0, 1.0, lo_open=True)
    steady_fraction = check_range("steady_fraction", steady_fraction, 0.0, 1.0, lo_open=True)
    meta = getattr(result, "metadata", {}) or {}
    t = np.asarray(result.time, dtype=float)
    sel, dt = _window_samples(t, window, meta)

    tw = t[sel]
    r = np.asarray(result.reference, dtype=float)[sel]
    y = np.asarray(getattr(result, signal), dtype=float)[sel]
    cur = np.asarray(result.current, dtype=float)[sel]
    out = _tracking_metrics(r - y, dt)
    end, r_before = _step_segment(r, sel, np.asarray(result.reference, dtype=float), meta)
    out.update(
        step_segment_metrics(
            tw[:end],
            y[:end],
            float(r[0]),
            band=band,
            steady_fraction=steady_fraction,
            r_initial=r_before,
        )
    )
    out.update(_energy_metrics(result, sel, cur, dt, resistance))
    out.update(_current_metrics(cur, dt, meta, i_max))
    return {k: out[k] for k in METRIC_KEYS}


def _window_samples(
    t: FloatArray, window: tuple[float, float] | None, meta: dict[str, Any]
) -> tuple[NDArray[np.bool_], float]:
    """The samples inside the metric window (a mask) and the sample time (s).

    The window is ``window`` or ``meta["metric_window"]`` (default: the whole run), inclusive
    with a relative tolerance of 1e-9 on the times.
    """
    if window is None:
        w = meta.get("metric_window", (-math.inf, math.inf))
        t0, t1 = float(w[0]), float(w[1])
    else:
        t0, t1 = float(window[0]), float(window[1])
    if math.isnan(t0) or math.isnan(t1) or t1 < t0:
        raise SettingsError(f"window=({t0!r}, {t1!r}) must be an interval with t0 <= t1")
    tol = 1e-9 * max(1.0, float(np.max(np.abs(t))) if t.size else 1.0)
    sel = (t >= t0 - tol) & (t <= t1 + tol)
    if not np.any(sel):
        raise SettingsError(f"window=({t0:g}, {t1:g}) contains no sample of the run")
    dt = float(meta.get("dt", t[1] - t[0] if t.size > 1 else 1.0))
    return sel, dt


def _tracking_metrics(e: FloatArray, dt: float) -> dict[str, float]:
    """``rmse_mm``, ``max_abs_error_mm`` and ``iae_mm_s`` of the error ``e`` (mm)."""
    return {
        "rmse_mm": float(np.sqrt(np.mean(e * e))),
        "max_abs_error_mm": float(np.max(np.abs(e))),
        "iae_mm_s": float(np.sum(np.abs(e)) * dt),
    }


def _step_segment(
    r: FloatArray, sel: NDArray[np.bool_], r_all: FloatArray, meta: dict[str, Any]
) -> tuple[int, float | None]:
    """The step segment: its length in window samples, and the reference just before it.

    The first run of constant reference from the window start, ended ``controller_horizon``
    samples before the reference's next change (the preview sees it coming; at least 3
    samples kept). The reference before it is None when the window starts at the run's first
    sample (then :func:`step_segment_metrics` measures the step from ``y[0]``).
    """
    scale = max(1.0, float(np.max(np.abs(r))))
    change = np.nonzero(np.abs(np.diff(r)) > 1e-12 * scale)[0]
    end = int(change[0]) + 1 if change.size else r.size
    if change.size:
        # the preview reaches the next change this many samples early
        horizon = int(meta.get("controller_horizon", 0) or 0)
        end = max(min(end, 3), end - horizon)
    first = int(np.argmax(sel))
    r_before = float(r_all[first - 1]) if first > 0 else None
    return end, r_before


def _energy_metrics(
    result: Any, sel: NDArray[np.bool_], cur: FloatArray, dt: float, resistance: float | None
) -> dict[str, float]:
    """``energy_J`` (the power log, or ``Σ I² R dt``) and ``peak_temperature_C``."""
    n = np.asarray(result.time).size
    out: dict[str, float] = {}
    if resistance is not None:
        res = check_range("resistance", resistance, 0.0)
        out["energy_J"] = float(np.sum(cur * cur) * res * dt)
    else:
        p = np.asarray(getattr(result, "power", np.full(n, np.nan)), dtype=float)[sel]
        out["energy_J"] = float(np.sum(p) * dt) if np.all(np.isfinite(p)) else math.nan
    temp = np.asarray(getattr(result, "temperature", np.full(n, np.nan)), dtype=float)[sel]
    out["peak_temperature_C"] = float(np.nanmax(temp)) if np.any(np.isfinite(temp)) else math.nan
    return out


def _current_metrics(
    cur: FloatArray, dt: float, meta: dict[str, Any], i_max: float | None
) -> dict[str, float]:
    """``max_current_A``, ``min_current_A`` and ``time_at_limit_s`` (within 1e-6 A of I_max)."""
    lim = meta.get("i_max", math.nan) if i_max is None else check_range("i_max", i_max)
    lim = float(lim) if lim is not None else math.nan
    at_limit = float(np.count_nonzero(cur >= lim - 1e-6) * dt) if math.isfinite(lim) else math.nan
    return {
        "max_current_A": float(np.max(cur)),
        "min_current_A": float(np.min(cur)),
        "time_at_limit_s": at_limit,
    }
