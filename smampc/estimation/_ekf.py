"""Extended Kalman filter of the wire's temperature and martensite fraction.

State ``x = [T (°C), ξ (–)]``, measurement the potentiometer ``y`` (mm) = contraction(ξ) +
noise. Prediction by the physics predictor of :mod:`smampc.estimation._model` (the plant's
own right-hand side with the lot parameters θ, never the simulator's state).

The wire's reversal memory ``m`` (the stack of turning points of its minor loops) is carried
as a **discrete state beside the Gaussian one**: each prediction advances it once from the
*estimated* state and the applied current — the direction from the sign of the estimated
net heat flow, a reversal pushed with the estimated (θ_A, θ_M, ξ), a loop closed when the
estimated temperature passes its reversal point — as the simulator does at the start of each
hold interval; it is not corrected by the measurement and has no covariance. Why not more:
the memory changes the model's *branch* (its slope), which a Gaussian cannot represent; the
measurement corrects ξ directly every sample, and a wrong branch choice shows as an
innovation that the filter absorbs within a few samples. The alternatives — a bank of
filters over branch hypotheses, or a moving-horizon estimate over the memory's decisions —
cost a multiple of the controller's budget. Only ``y`` (mm), the applied ``u`` (A) and the
known hold current at the start are used; the start assumes the wire was brought to the
hold point by heating from martensite (no reversal stored), as the rig's start-up does.

* predict: ``m ← update(m, x, u)``, ``x⁻ = F(x, m, u, θ)``, ``P⁻ = A P Aᵀ + Q`` with
  ``A = ∂F/∂x`` (``m`` held);
* update: innovation ``ν = y − h(x⁻)``, ``S = C P⁻ Cᵀ + R``, ``K = P⁻ Cᵀ / S``,
  ``x = x⁻ + K ν``, ``P = (I − K C) P⁻ (I − K C)ᵀ + K R Kᵀ`` (Joseph form);
* innovation gate: a sample with ``|ν| > gate`` is not used (predict only), counted;
* divergence: the normalised innovation squared ``ν²/S`` averaged over the last ``window``
  used samples above ``nis_limit`` (its mean is 1 for a consistent filter), or ``gate_limit``
  consecutive gated samples, flags the filter as diverged (:attr:`ExtendedKalmanFilter.diverged`);
* start-up from the known hold current (:meth:`ExtendedKalmanFilter.start`): ξ from the first
  measurement, T the temperature at which that current holds the wire (zero net heat flow).

ξ is observable only inside the transformation band (where it moves the wire); outside it,
T is propagated by the model alone and its variance grows by ``Q``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.validation import check_int, check_range
from smampc.estimation._model import NOMINAL_LOT, WireModel, lot_vector, wire_model

__all__ = ["EkfSettings", "ExtendedKalmanFilter"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class EkfSettings:
    """Settings of :class:`ExtendedKalmanFilter` (frozen, validated).

    Parameters
    ----------
    r : float
        Measurement variance R, mm² (default (6 µm)²: 5 µm noise and 10-bit quantisation
        over 10 mm, whose q²/12 adds (2.9 µm)²).
    q_temperature, q_martensite : float
        Process-noise standard deviations per sample: K and – (model error of one period).
    p0_temperature, p0_martensite : float
        Initial standard deviations: K and –.
    gate : float
        Innovation gate, mm: larger innovations are not used.
    nis_limit : float
        Divergence threshold on the mean normalised innovation squared, > 1.
    window : int
        Samples of the NIS mean.
    gate_limit : int
        Consecutive gated samples that flag divergence.
    """

    r: float = 36e-6
    q_temperature: float = 0.3
    q_martensite: float = 0.003
    p0_temperature: float = 3.0
    p0_martensite: float = 0.02
    gate: float = 0.5
    nis_limit: float = 25.0
    window: int = 20
    gate_limit: int = 5

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        put("r", check_range("r", self.r, 0.0, 1.0, lo_open=True))
        for name in ("q_temperature", "q_martensite", "p0_temperature", "p0_martensite"):
            put(name, check_range(name, getattr(self, name), 0.0, 100.0, lo_open=True))
        put("gate", check_range("gate", self.gate, 0.0, 10.0, lo_open=True))
        put("nis_limit", check_range("nis_limit", self.nis_limit, 1.0, 1e6, lo_open=True))
        put("window", check_int("window", self.window, 1, 10_000))
        put("gate_limit", check_int("gate_limit", self.gate_limit, 1, 10_000))


class ExtendedKalmanFilter:
    """EKF on ``x = [T, ξ]`` from the potentiometer (see the module docstring).

    Parameters
    ----------
    theta : array_like, shape (3,)
        Lot parameters ``[h_scale, shift (K), T_amb (°C)]`` (nominal ``(1, 0, 25)``;
        normally those of a grey-box fit, :func:`smampc.estimation.fit_lot`).
    settings : EkfSettings, optional
    model : WireModel, optional
        The predictor (default :func:`~smampc.estimation._model.wire_model`).

    Attributes
    ----------
    x : ndarray, shape (2,)
        Estimate ``[T (°C), ξ]``.
    memory : ndarray, shape (model.memory_size,)
        The reversal memory (flat layout of :class:`smampc.plant.physics.ReversalMemory`).
    P : ndarray, shape (2, 2)
        Its covariance (K², –).
    y_pred, innovation, s : float
        Last predicted measurement (mm), innovation ν (mm), its variance S (mm²).
    gated : int
        Consecutive gated samples.
    """

    def __init__(self, theta: ArrayLike = NOMINAL_LOT, settings: EkfSettings | None = None,
                 model: WireModel | None = None) -> None:
        self.settings = EkfSettings() if settings is None else settings
        self.model = wire_model() if model is None else model
        self.theta = lot_vector(theta)
        s = self.settings
        self.Q = np.diag([s.q_temperature**2, s.q_martensite**2])
        self._nis: deque[float] = deque(maxlen=s.window)
        self.x = np.array([math.nan, math.nan])
        self.memory = self.model.empty_memory()
        self.P = np.zeros((2, 2))
        self.y_pred = math.nan
        self.innovation = math.nan
        self.s = math.nan
        self.gated = 0
        self.started = False

    # ------------------------------------------------------------------ start-up
    def start(self, y: float, hold_current: float) -> None:
        """Start at a wire held by ``hold_current`` (A) that reads ``y`` (mm).

        ξ from the reading (the contraction is affine in ξ), T the temperature at which the
        current holds that phase (zero net heat flow) — the state the wire settles to; the
        memory empty (reached by heating from martensite).

        Parameters
        ----------
        y : float
            The reading at start, mm (finite).
        hold_current : float
            The current that has held the wire, A.

        Raises
        ------
        ValueError
            If ``y`` is not finite or the hold balance has no solution.
        """
        y = float(y)
        if not math.isfinite(y):
            raise ValueError(f"y={y!r} must be finite to start the filter")
        i0 = check_range("hold_current", hold_current, 0.0, 100.0)
        xi = float(self.model.xi_of_position(y, self.theta))
        xi = min(max(xi, 0.0), 1.0)
        t = float(self.model.steady(xi, i0, self.theta))
        if not math.isfinite(t):
            t = float(self.theta[2])
        s = self.settings
        self.x = np.array([t, xi])
        self.memory = self.model.empty_memory()
        self.P = np.diag([s.p0_temperature**2, s.p0_martensite**2])
        self._nis.clear()
        self.gated = 0
        self.started = True

    def reset(self) -> None:
        """Forget the estimate (the next :meth:`start` begins again)."""
        self.x = np.array([math.nan, math.nan])
        self.memory = self.model.empty_memory()
        self.P = np.zeros((2, 2))
        self._nis.clear()
        self.gated = 0
        self.started = False
        self.y_pred = self.innovation = self.s = math.nan

    # ------------------------------------------------------------------ recursion
    def predict(self, u: float) -> None:
        """Propagate over one period with current ``u`` (A) held.

        Parameters
        ----------
        u : float
            The current applied over the period, A.
        """
        out = self.model.step_jac(self.x, self.memory, float(u), self.theta)
        x_next = np.asarray(out[0], dtype=float).ravel()
        m_next = np.asarray(out[1], dtype=float).ravel()
        a = np.asarray(out[2], dtype=float).reshape(2, 2, order="F")
        if not (np.all(np.isfinite(x_next)) and np.all(np.isfinite(a))
                and np.all(np.isfinite(m_next))):
            # a model blow-up is not propagated: keep the estimate, inflate P
            self.P = self.P + 100.0 * self.Q
            return
        self.x = x_next
        self.memory = m_next
        self.x[1] = min(max(self.x[1], 0.0), 1.0)
        # P⁻ = A P Aᵀ + Q
        self.P = a @ self.P @ a.T + self.Q

    def update(self, y: float) -> bool:
        """Correct with measurement ``y`` (mm); returns whether the sample was used.

        Parameters
        ----------
        y : float
            The measured position, mm.

        Returns
        -------
        bool
            False when the innovation gate (or a non-finite ``y``) rejected the sample.
        """
        s = self.settings
        pos, c = self.model.output(self.x, self.theta)
        c = np.asarray(c, dtype=float).ravel()
        self.y_pred = float(pos)
        # ν = y − h(x⁻),  S = C P⁻ Cᵀ + R
        nu = float(y) - self.y_pred
        big_s = float(c @ self.P @ c) + s.r
        self.innovation, self.s = nu, big_s
        if not math.isfinite(nu) or abs(nu) > s.gate:
            self.gated += 1
            return False
        self.gated = 0
        self._nis.append(nu * nu / big_s)
        # K = P⁻ Cᵀ / S
        k = (self.P @ c) / big_s
        x_old = self.x.copy()
        self.x = self.x + k * nu
        self.x[1] = min(max(self.x[1], 0.0), 1.0)
        self._translate_memory(self.x - x_old)
        # Joseph form: P = (I − K C) P⁻ (I − K C)ᵀ + K R Kᵀ
        ikc = np.eye(2) - np.outer(k, c)
        self.P = ikc @ self.P @ ikc.T + s.r * np.outer(k, k)
        return True

    def _translate_memory(self, dx: FloatArray) -> None:
        """Move the stored reversal points with a correction ``dx = [ΔT, Δξ]``.

        The correction re-anchors the state; the memory's points move with it, so the loops
        keep the shape the model gave them: the differences between the present state and
        each stored point (which set a new branch's scale and where a loop closes) contain
        the model's own motion only, not the measurement noise the corrections carry. (Left
        uncorrected, two reversals a few corrections apart give a branch scale that is the
        ratio of two noises.)
        """
        depth = round(float(self.memory[1]))
        nf = 4
        for i in range(min(depth, (self.memory.size - 2) // nf)):
            j = 2 + nf * i
            self.memory[j] += dx[0]  # θ_A
            self.memory[j + 1] += dx[0]  # θ_M
            self.memory[j + 2] += dx[1]  # ξ

    # ------------------------------------------------------------------ health
    @property
    def nis(self) -> float:
        """Mean normalised innovation squared over the window (nan before any update)."""
        return float(np.mean(self._nis)) if self._nis else math.nan

    @property
    def diverged(self) -> bool:
        """Innovation statistics inconsistent with the filter (see the module docstring)."""
        s = self.settings
        full = len(self._nis) == s.window
        return bool((full and self.nis > s.nis_limit) or self.gated >= s.gate_limit
                    or not np.all(np.isfinite(self.x)))

    @property
    def temperature(self) -> float:
        """Estimated wire temperature, °C."""
        return float(self.x[0])

    @property
    def temperature_std(self) -> float:
        """Its standard deviation, K."""
        return float(math.sqrt(max(self.P[0, 0], 0.0)))
