"""Sample-by-sample CARIMA identification: the regressor of eq. 15 feeding an RLS estimator."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.validation import check_int, check_range
from smampc.exceptions import SettingsError, SettingsTypeError
from smampc.identification._nets import RlsCounters, RlsFlag, SafetyNets
from smampc.identification._rls import BiermanRLS, RecursiveLeastSquares
from smampc.model import Carima

__all__ = ["ArxIdentifier", "IdentifierCounters"]


@dataclass
class IdentifierCounters:
    """Sample-level bookkeeping of :class:`ArxIdentifier` (the estimator has its own).

    Attributes
    ----------
    samples : int
        Calls to :meth:`ArxIdentifier.observe`.
    rejected : int
        Measurements rejected (non-finite or outside ``y_range``), plus inputs outside
        ``u_range`` or non-finite (counted by :meth:`ArxIdentifier.apply_input`).
    skipped : int
        Samples with no complete regressor (warm-up, or a rejected value inside the window).
    """

    samples: int = 0
    rejected: int = 0
    skipped: int = 0


class ArxIdentifier:
    """Online CARIMA identification ``A Δy(t) = B Δu(t−1−d) + ξ(t)`` (paper eqs. 13–15).

    Fed one sample at a time, it builds ``φ(t) = [−Δy(t−1) … −Δy(t−na), Δu(t−1−d) …
    Δu(t−d−nb)]`` and updates ``θ = [a1 … a_na, b0 … b_(nb−1)]`` from the target ``Δy(t)``.
    A rejected measurement or input never reaches the estimator; every regressor window that
    contains one is skipped (counted), so no update ever mixes a substituted value in.

    Parameters
    ----------
    na, nb : int
        Orders (paper: 5 and 4).
    delay : int
        Extra dead time d (paper: 3, i.e. N1 = 4).
    dt : float
        Sample time in s.
    forgetting : float
        RLS forgetting factor λ ∈ (0, 1].
    method : {"ud", "classic"}
        :class:`BiermanRLS` (default, as in the paper) or :class:`RecursiveLeastSquares`.
    p0 : float or array_like
        Initial covariance.
    initial : Carima, optional
        Initial model (θ0 = ``initial.theta``); its orders and delay must match.
    safety : SafetyNets, "sma" or None
        Safety nets: ``"sma"`` (default) is ``SafetyNets.sma_default(na)``; ``None`` all off.
    y_range, u_range : tuple of float
        Admissible measurement (mm) and input (A) ranges; values outside are rejected.
    dtype : {numpy.float64, numpy.float32}
        Estimator precision.

    Attributes
    ----------
    estimator : BiermanRLS or RecursiveLeastSquares
        The recursive estimator (θ, P, its counters).
    counters : IdentifierCounters
        Sample-level counters.
    last_error : float
        Last prediction error of Δy (NaN if no update was attempted).
    """

    def __init__(
        self,
        na: int,
        nb: int,
        *,
        delay: int = 0,
        dt: float,
        forgetting: float = 0.98,
        method: Literal["ud", "classic"] = "ud",
        p0: ArrayLike | float = 100.0,
        initial: Carima | None = None,
        safety: SafetyNets | Literal["sma"] | None = "sma",
        y_range: tuple[float, float] = (-math.inf, math.inf),
        u_range: tuple[float, float] = (-math.inf, math.inf),
        dtype: Any = np.float64,
    ) -> None:
        self.na = check_int("na", na, 0)
        self.nb = check_int("nb", nb, 1)
        self.delay = check_int("delay", delay, 0)
        self.dt = check_range("dt", dt, 0.0, lo_open=True)
        if method not in ("ud", "classic"):
            raise SettingsError(f"method={method!r} is outside the allowed set {{'ud', 'classic'}}")
        self.method = method
        self.y_range = _check_interval("y_range", y_range)
        self.u_range = _check_interval("u_range", u_range)
        if isinstance(safety, str):
            if safety != "sma":
                raise SettingsError(f"safety={safety!r}: use 'sma', a SafetyNets or None")
            safety = SafetyNets.sma_default(self.na) if self.na >= 1 else SafetyNets()
        theta0 = None
        if initial is not None:
            if not isinstance(initial, Carima):
                raise SettingsTypeError(f"initial={initial!r} must be a Carima")
            if (initial.na, initial.nb, initial.delay) != (self.na, self.nb, self.delay):
                raise SettingsError(
                    f"initial has na={initial.na}, nb={initial.nb}, delay={initial.delay}; "
                    f"the identifier has na={self.na}, nb={self.nb}, delay={self.delay}"
                )
            theta0 = initial.theta
        cls = BiermanRLS if method == "ud" else RecursiveLeastSquares
        self.estimator: BiermanRLS | RecursiveLeastSquares = cls(
            self.na + self.nb,
            forgetting=forgetting,
            p0=p0,
            theta0=theta0,
            safety=safety,
            dtype=dtype,
        )
        self.counters = IdentifierCounters()
        self.reset()

    # ------------------------------------------------------------------ lifecycle
    def reset(self) -> None:
        """Forget the data history and return the estimator to its initial state."""
        self.estimator.reset()
        self.counters = IdentifierCounters()
        # y(t−1) … y(t−na−1) and u(t−1) … u(t−d−nb−1), newest first; NaN = missing/rejected
        self._y: deque[float] = deque([math.nan] * (self.na + 1), maxlen=self.na + 1)
        self._u: deque[float] = deque(
            [math.nan] * (self.delay + self.nb + 1), maxlen=self.delay + self.nb + 1
        )
        self.last_error = math.nan
        self._updated = False

    # ------------------------------------------------------------------ data
    def regressor(self) -> NDArray[np.float64]:
        """``φ(t)`` for the next measurement (eq. 15); NaN entries where data are missing.

        Returns
        -------
        ndarray, shape (na + nb,)
            ``[−Δy(t−1) … −Δy(t−na), Δu(t−1−d) … Δu(t−d−nb)]`` (mm, A).
        """
        y = np.fromiter(self._y, float, len(self._y))
        u = np.fromiter(self._u, float, len(self._u))
        dy = y[:-1] - y[1:]  # Δy(t−1) … Δy(t−na)
        du = u[:-1] - u[1:]  # Δu(t−1) … Δu(t−d−nb)
        return np.concatenate([-dy, du[self.delay :]])

    def observe(self, y: float) -> float:
        """Take the measurement y(t) (mm) and update θ; return the prediction error of Δy.

        Parameters
        ----------
        y : float
            Measurement y(t), mm (rejected when non-finite or outside ``y_range``).

        Returns
        -------
        float
            The prediction error of Δy(t) (eq. 13a), mm; NaN when no update was attempted
            (rejected measurement or incomplete regressor) — see :attr:`counters` and
            :attr:`last_flags`.
        """
        self.counters.samples += 1
        yv = float(y)
        self._updated = False
        e = math.nan
        if not (math.isfinite(yv) and self.y_range[0] <= yv <= self.y_range[1]):
            self.counters.rejected += 1
            yv = math.nan
        else:
            phi = self.regressor()
            target = yv - self._y[0]
            if np.all(np.isfinite(phi)) and math.isfinite(target):
                e = self.estimator.update(phi, target)
                self._updated = True
            else:
                self.counters.skipped += 1
        self._y.appendleft(yv)
        self.last_error = e
        return e

    def apply_input(self, u: float) -> None:
        """Record the input u(t) (A) applied from sample t on (enters φ from t + 1 + d).

        Parameters
        ----------
        u : float
            Applied input, A (recorded as missing when non-finite or outside ``u_range``).
        """
        uv = float(u)
        if not (math.isfinite(uv) and self.u_range[0] <= uv <= self.u_range[1]):
            self.counters.rejected += 1
            uv = math.nan
        self._u.appendleft(uv)

    def update(self, u: float, y: float) -> float:
        """One data sample: ``observe(y)`` then ``apply_input(u)``.

        Same indexing as :func:`batch_arx`'s arrays: ``u`` is u(t), applied from t on, so the
        estimate after ``update(u[t], y[t])`` does not depend on ``u[t]`` yet.

        Parameters
        ----------
        u : float
            Input u(t), A.
        y : float
            Measurement y(t), mm.

        Returns
        -------
        float
            :meth:`observe`'s prediction error, mm.
        """
        e = self.observe(y)
        self.apply_input(u)
        return e

    # ------------------------------------------------------------------ results
    @property
    def theta(self) -> NDArray[np.float64]:
        """Current ``θ = [a1 … a_na, b0 … b_(nb−1)]`` (float64 copy)."""
        return np.asarray(self.estimator.theta, dtype=float).copy()

    @property
    def model(self) -> Carima:
        """The current estimate as a :class:`~smampc.model.Carima`."""
        return Carima.from_theta(self.theta, self.na, self.nb, delay=self.delay, dt=self.dt)

    @property
    def last_flags(self) -> RlsFlag:
        """Estimator flags of the last update (``REJECTED`` if the sample never reached it)."""
        return self.estimator.last_flags if self._updated else RlsFlag.REJECTED

    @property
    def estimator_counters(self) -> RlsCounters:
        """The estimator's net counters."""
        return self.estimator.counters


def _check_interval(name: str, value: tuple[float, float]) -> tuple[float, float]:
    """``(low, high)`` as floats with ``low < high`` (±inf allowed), else raise naming ``name``."""
    try:
        lo_raw, hi_raw = value
    except (TypeError, ValueError) as exc:
        raise SettingsTypeError(
            f"{name}={value!r} must be a pair (low, high) of real numbers") from exc
    lo = check_range(f"{name}[0]", lo_raw, finite=False)
    try:
        hi = check_range(f"{name}[1]", hi_raw, lo, lo_open=True, finite=False)
    except ValueError as exc:
        raise SettingsError(f"{name}={value!r} must satisfy low < high: {exc}") from exc
    return lo, hi
