"""Excitation signals for a wire that can only be heated: current in [0, I_max].

Both signals swing around a bias (typically the hold current, ≈ 0.45 A for the paper's wire)
and raise ``ValueError`` rather than clip when the requested swing leaves ``[0, i_max]``:
a clipped PRBS is no longer binary and a clipped multisine no longer has its spectrum.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.validation import check_array, check_int, check_range
from smampc.exceptions import SettingsError

__all__ = ["heat_cool_pulses", "multisine", "prbs"]

# Feedback taps (1-based bit positions) of maximum-length Fibonacci LFSRs, x^n + … + 1.
_MLS_TAPS: dict[int, tuple[int, ...]] = {
    2: (2, 1), 3: (3, 2), 4: (4, 3), 5: (5, 3), 6: (6, 5), 7: (7, 6), 8: (8, 6, 5, 4),
    9: (9, 5), 10: (10, 7), 11: (11, 9), 12: (12, 11, 10, 4), 13: (13, 12, 11, 8),
    14: (14, 13, 12, 2), 15: (15, 14), 16: (16, 15, 13, 4),
}  # fmt: skip


def _check_swing(bias: float, amplitude: float, i_max: float) -> tuple[float, float, float]:
    i_max = check_range("i_max", i_max, 0.0, lo_open=True)
    bias = check_range("bias", bias, 0.0, i_max)
    amplitude = check_range("amplitude", amplitude, 0.0, lo_open=True)
    if bias - amplitude < 0.0 or bias + amplitude > i_max:
        raise SettingsError(
            f"bias={bias:g} ± amplitude={amplitude:g} leaves [0, i_max={i_max:g}] A: "
            f"amplitude must be <= {min(bias, i_max - bias):g}"
        )
    return bias, amplitude, i_max


def prbs(
    n: int,
    *,
    bias: float,
    amplitude: float,
    i_max: float = 0.85,
    seed: int = 1,
    order: int = 9,
    clock: int = 1,
) -> NDArray[np.float64]:
    """Maximum-length pseudo-random binary sequence in current, ``bias ± amplitude``.

    Parameters
    ----------
    n : int
        Number of samples.
    bias : float
        Centre current in A (e.g. the hold current ≈ 0.45 A).
    amplitude : float
        Half swing in A, > 0; ``bias ± amplitude`` must lie in ``[0, i_max]``.
    i_max : float
        Drive limit in A.
    seed : int
        Initial LFSR state, ``1 … 2^order − 1`` (a cyclic shift of the same sequence).
    order : int
        LFSR length m (2 … 16): period ``2^m − 1`` bits.
    clock : int
        Samples per bit (≥ 1): the shortest level lasts ``clock · dt``; choose it near the
        plant's dominant time constant over 2–3 to put power where the dynamics are.

    Returns
    -------
    current : ndarray, shape (n,), A
        Values exactly ``bias − amplitude`` or ``bias + amplitude``.

    Examples
    --------
    >>> u = prbs(62, bias=0.45, amplitude=0.1, order=5, clock=2)
    >>> sorted(set(np.round(u, 6).tolist()))
    [0.35, 0.55]
    """
    n = check_int("n", n, 1)
    order = check_int("order", order, 2, 16)
    clock = check_int("clock", clock, 1)
    seed = check_int("seed", seed, 1, 2**order - 1)
    bias, amplitude, _ = _check_swing(bias, amplitude, i_max)
    taps = _MLS_TAPS[order]
    n_bits = -(-n // clock)
    state = seed
    bits = np.empty(n_bits, dtype=bool)
    for k in range(n_bits):
        bits[k] = bool(state & 1)
        fb = 0
        for tap in taps:
            fb ^= (state >> (order - tap)) & 1
        state = (state >> 1) | (fb << (order - 1))
    levels = np.where(np.repeat(bits, clock)[:n], 1.0, -1.0)
    return bias + amplitude * levels


def multisine(
    n: int,
    *,
    dt: float,
    bias: float,
    amplitude: float,
    i_max: float = 0.85,
    frequencies: ArrayLike | None = None,
    f_min: float = 0.02,
    f_max: float = 1.0,
    n_tones: int = 12,
    seed: int | None = None,
) -> NDArray[np.float64]:
    """Multisine in current with peak exactly ``amplitude`` around ``bias``.

    ``u(t) = bias + amplitude · s(t) / max|s|``, ``s(t) = Σ_k cos(2π f_k t dt + φ_k)``.

    Parameters
    ----------
    n : int
        Number of samples.
    dt : float
        Sample time in s.
    bias, amplitude, i_max : float
        As for :func:`prbs` (A); ``bias ± amplitude`` must lie in ``[0, i_max]``.
    frequencies : array_like, optional
        Tone frequencies in Hz, each in ``(0, 1/(2 dt))``. Default: ``n_tones`` frequencies
        log-spaced in ``[f_min, f_max]``, rounded to the record's frequency grid ``1/(n dt)``
        (so that a record holds whole periods) and made distinct.
    f_min, f_max : float
        Band of the default tones in Hz.
    n_tones : int
        Number of default tones.
    seed : int, optional
        ``None``: Schroeder phases ``φ_k = −π k (k − 1)/K`` (low crest factor, deterministic);
        an integer: uniform random phases from ``numpy.random.default_rng(seed)``.

    Returns
    -------
    current : ndarray, shape (n,), A
    """
    n = check_int("n", n, 2)
    dt = check_range("dt", dt, 0.0, lo_open=True)
    bias, amplitude, _ = _check_swing(bias, amplitude, i_max)
    nyq = 0.5 / dt
    if frequencies is None:
        f_min = check_range("f_min", f_min, 0.0, nyq, lo_open=True, hi_open=True)
        f_max = check_range("f_max", f_max, f_min, nyq, hi_open=True)
        n_tones = check_int("n_tones", n_tones, 1)
        df = 1.0 / (n * dt)
        k = np.unique(np.maximum(1, np.round(np.geomspace(f_min, f_max, n_tones) / df)))
        f = k * df
        f = f[f < nyq]
    else:
        f = check_array("frequencies", frequencies, min_len=1)
        if np.any(f <= 0.0) or np.any(f >= nyq):
            raise SettingsError(f"frequencies must lie in (0, {nyq:g}) Hz, got {f!r}")
    if f.size == 0:
        raise SettingsError("no tone below the Nyquist frequency")
    kk = np.arange(1, f.size + 1)
    if seed is None:
        ph = -math.pi * kk * (kk - 1) / f.size
    else:
        ph = np.random.default_rng(check_int("seed", seed, 0)).uniform(0.0, 2 * math.pi, f.size)
    t = np.arange(n) * dt
    s = np.cos(2 * math.pi * np.outer(t, f) + ph).sum(axis=1)
    peak = float(np.max(np.abs(s)))
    return bias + amplitude * s / peak


def heat_cool_pulses(
    n: int,
    *,
    hold: float,
    dt: float,
    i_max: float = 0.85,
    seed: int = 0,
    amplitude: tuple[float, float] = (0.03, 0.12),
    heat_time: tuple[float, float] = (0.5, 2.0),
    cool_time: tuple[float, float] = (3.0, 6.0),
    rest_time: tuple[float, float] = (3.0, 6.0),
) -> NDArray[np.float64]:
    """Heat pulses and free cooling about a hold current: an excitation for a hysteretic wire.

    Repeats, with every level and duration drawn uniformly from its range
    (``numpy.random.default_rng(seed)``)::

        hold + a  for a heat time   (a in ``amplitude``)  heating branch, a new maximum
        hold      for a rest time                         the wire stays (cooling dead band)
        0 A       for a cool time                         free cooling below Ms: it extends
        hold      for a rest time                         re-heating: part of the way back

    Why this shape: a wire with return-point memory closes a minor loop whenever it returns
    to a reversal point, so a small signal about one level (a PRBS) moves it once and then
    leaves it where it was; it only moves again on the heating branch above its last
    maximum temperature or on the cooling branch below Ms(σ), which at the hold point takes
    a cut to 0 A (smaller reductions leave it in the cooling dead band). Each cycle here
    crosses both branches, and the hold level between the moves brings the temperature back
    to the hold point, so the record stays around the operating point the experiments
    start from instead of drifting out of the band.

    Parameters
    ----------
    n : int
        Number of samples (≥ 1).
    hold : float
        Hold current, A, in ``(0, i_max)``.
    dt : float
        Sample time, s (> 0).
    i_max : float
        Drive limit, A; ``hold + max(amplitude)`` must not exceed it.
    seed : int
        Seed of the level and duration draws (≥ 0).
    amplitude : (float, float)
        Range of the heat-pulse height above ``hold``, A (``0 < lo ≤ hi``).
    heat_time, cool_time, rest_time : (float, float)
        Ranges of the durations, s (``0 < lo ≤ hi``); each is at least one sample.

    Returns
    -------
    current : ndarray, shape (n,), A
        Values in ``{0} ∪ {hold} ∪ [hold + lo, hold + hi]``.

    Examples
    --------
    >>> u = heat_cool_pulses(200, hold=0.35, dt=0.1, seed=0)
    >>> bool(u.min() == 0.0 and np.any(u == 0.35) and u.max() <= 0.35 + 0.12)
    True
    """
    n = check_int("n", n, 1)
    dt = check_range("dt", dt, 0.0, lo_open=True)
    i_max = check_range("i_max", i_max, 0.0, lo_open=True)
    hold = check_range("hold", hold, 0.0, i_max, lo_open=True, hi_open=True)
    seed = check_int("seed", seed, 0)
    ranges = {}
    for name, rng_ in (("amplitude", amplitude), ("heat_time", heat_time),
                       ("cool_time", cool_time), ("rest_time", rest_time)):
        lo_hi = check_array(name, rng_)
        if lo_hi.shape != (2,) or not 0.0 < lo_hi[0] <= lo_hi[1]:
            raise SettingsError(f"{name}={tuple(rng_)!r} must be (lo, hi) with 0 < lo <= hi")
        ranges[name] = (float(lo_hi[0]), float(lo_hi[1]))
    if hold + ranges["amplitude"][1] > i_max:
        raise SettingsError(f"hold={hold:g} + amplitude={ranges['amplitude'][1]:g} exceeds "
                         f"i_max={i_max:g} A")
    rng = np.random.default_rng(seed)

    def samples(name: str) -> int:
        return max(1, round(rng.uniform(*ranges[name]) / dt))

    out: list[float] = []
    while len(out) < n:
        out += [hold + rng.uniform(*ranges["amplitude"])] * samples("heat_time")
        out += [hold] * samples("rest_time")
        out += [0.0] * samples("cool_time")
        out += [hold] * samples("rest_time")
    return np.asarray(out[:n], dtype=float)
