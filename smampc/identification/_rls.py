"""Recursive least squares with forgetting: classic (paper eqs. 13a–c) and Bierman UD.

Both estimators share one interface (filterpy style): ``update(phi, y) -> e``, textbook
attributes ``theta``, ``P``, ``K``, ``reset()``, and the safety nets of
:class:`~smampc.identification.SafetyNets`, applied in this order on every update:

1. **reject** the sample (non-finite, or beyond ``max_abs_regressor`` / ``max_abs_target``):
   flag ``REJECTED``, return NaN, state bit-identical;
2. prediction error ``e = y − φᵀθ`` (eq. 13a's innovation);
3. **freeze** if ``‖φ‖₂ < min_regressor_norm`` (``FROZEN``) and
4. **dead zone** if ``|e| < dead_zone`` (``DEAD_ZONE``): no state change;
5. the update: eqs. 13a–c, or EFRA when ``safety.efra`` is set;
6. **projection** of θ onto the DC-gain box (``PROJECTED``);
7. if the result is non-finite (or, UD, some ``D ≤ 0``) and ``reject_nonfinite`` is on, it
   is discarded (``UNSTABLE``), state bit-identical.

Departures from the paper: the paper's eq. 11 has ``I +`` in the denominator, which for a
scalar output is ``1 +`` and with forgetting becomes ``λ +`` (eq. 13b;
the conventions (docs: Concepts)).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.ops import tree_sum
from smampc._lib.validation import check_array, check_int, check_range
from smampc.exceptions import InputError, SettingsError, SettingsTypeError
from smampc.identification._nets import RlsCounters, RlsFlag, SafetyNets, project_gain
from smampc.identification._ud import bierman_update, ud_trace, udu_compose, udu_factor

__all__ = ["BiermanRLS", "RecursiveLeastSquares"]

Array = NDArray[np.floating]
_HOLD = RlsFlag.REJECTED | RlsFlag.FROZEN | RlsFlag.DEAD_ZONE | RlsFlag.UNSTABLE


#: largest initial covariance entry: beyond it an initial P says nothing more ("no prior") and
#: the first update's products (p0 · φ², summed over n) approach float32's range
P0_MAX = 1e12


def _initial_covariance(n: int, p0: ArrayLike | float, dtype: np.dtype[Any]) -> Array:
    """``p0`` as an (n, n) symmetric positive definite matrix, entries ≤ :data:`P0_MAX`."""
    if np.ndim(p0) == 0:
        p = check_range("p0", p0, 0.0, P0_MAX, lo_open=True)
        return np.eye(n, dtype=dtype) * dtype.type(p)
    P = check_array("p0", p0, ndim=2)
    if P.shape != (n, n):
        raise SettingsError(f"p0 has shape {P.shape}; ({n}, {n}) expected")
    if np.abs(P).max() > P0_MAX:
        raise SettingsError(
            f"p0 has an entry {float(np.abs(P).max())!r}; entries must be within [-{P0_MAX:g}, "
            f"{P0_MAX:g}]"
        )
    if not np.array_equal(P, P.T):
        raise SettingsError("p0 must be symmetric")
    if np.linalg.eigvalsh(P).min() <= 0.0:
        raise SettingsError("p0 must be positive definite")
    return P.astype(dtype)


class _RlsBase(ABC):
    """Shared state, validation and safety-net logic."""

    def __init__(
        self,
        n_params: int,
        *,
        forgetting: float = 0.98,
        p0: ArrayLike | float = 100.0,
        theta0: ArrayLike | None = None,
        safety: SafetyNets | None = None,
        dtype: type[np.floating] | np.dtype[Any] = np.float64,
    ) -> None:
        self.n_params = check_int("n_params", n_params, 1)
        self.forgetting = check_range("forgetting", forgetting, 0.0, 1.0, lo_open=True)
        dt = np.dtype(dtype)
        if dt not in (np.dtype(np.float64), np.dtype(np.float32)):
            raise SettingsError(f"dtype={dt} is outside the allowed set {{float64, float32}}")
        self.dtype: np.dtype[Any] = dt
        if safety is None:
            safety = SafetyNets()
        if not isinstance(safety, SafetyNets):
            raise SettingsTypeError(f"safety={safety!r} must be a SafetyNets or None")
        if safety.projection is not None and safety.projection.na >= self.n_params:
            raise SettingsError(
                f"safety.projection.na={safety.projection.na} must be < n_params={self.n_params}"
            )
        self.safety = safety
        n = self.n_params
        if theta0 is None:
            th0 = np.zeros(n)
        else:
            th0 = check_array("theta0", theta0)
            if th0.shape != (n,):
                raise SettingsError(f"theta0 has shape {th0.shape}; ({n},) expected")
        self._theta0 = th0.astype(dt)
        self._P0 = _initial_covariance(n, p0, dt)
        if safety.efra is not None:
            top = float(np.linalg.eigvalsh(self._P0.astype(np.float64)).max())
            safety.efra.check_p0(top, self.forgetting, what=f"p0 (largest eigenvalue {top!r})")
        self._lam = dt.type(self.forgetting)
        self.counters = RlsCounters()
        self.reset()

    # ------------------------------------------------------------------ lifecycle
    def reset(self) -> None:
        """Return to ``theta0``, ``p0``; zero the counters."""
        self.theta: Array = self._theta0.copy()
        self.K: Array = np.zeros(self.n_params, dtype=self.dtype)
        self.last_error = math.nan
        self.last_flags = RlsFlag.NONE
        self.counters.reset()
        self._set_covariance(self._P0.copy())

    @abstractmethod
    def _set_covariance(self, P: Array) -> None:
        """Install the covariance ``P`` (factorising it if needed)."""

    @abstractmethod
    def _propose(self, phi: Array, e: Any) -> tuple[Array, tuple[Array, ...], Array]:
        """Return the candidate ``(theta, covariance arrays, K)`` for one update."""

    @abstractmethod
    def _commit(self, theta: Array, cov: tuple[Array, ...], K: Array) -> None:
        """Make a candidate from :meth:`_propose` the state."""

    # ------------------------------------------------------------------ update
    def _rejects(self, phi: Array, y: Any) -> bool:
        s = self.safety
        if not s.checks_samples:
            return False
        if s.rejects_nonfinite_samples and not (np.all(np.isfinite(phi)) and math.isfinite(y)):
            return True
        # NaN compares False, so a NaN sample passes these two when its rejection is off
        if np.any(np.abs(phi) > s.max_abs_regressor):
            return True
        return bool(abs(y) > s.max_abs_target)

    def update(self, phi: ArrayLike, y: float) -> float:
        """Process one sample; return the a-priori prediction error ``e = y − φᵀθ``.

        Parameters
        ----------
        phi : array_like, shape (n_params,)
            Regressor φ(t).
        y : float
            Target (for ARX on increments, Δy(t)).

        Returns
        -------
        e : float
            Prediction error before the update (NaN if the sample was rejected).
            ``last_flags`` tells what the safety nets did.
        """
        ph = np.asarray(phi, dtype=self.dtype)
        if ph.shape != (self.n_params,):
            raise InputError(f"phi has shape {ph.shape}; ({self.n_params},) expected")
        yv = self.dtype.type(y)
        flags = RlsFlag.NONE
        e: Any = math.nan
        s = self.safety
        if self._rejects(ph, yv):
            flags = RlsFlag.REJECTED
        else:
            # e(t) = y(t) − φᵀ(t) θ(t−1)     (eq. 13a)
            e = yv - ph @ self.theta
            # ‖φ‖ < m tested as φᵀφ < m² (as the symbolic update, no square root)
            if s.min_regressor_norm > 0.0 and _sumsq(ph) < s.min_regressor_norm**2:
                flags |= RlsFlag.FROZEN
            if s.dead_zone > 0.0 and abs(e) < s.dead_zone:
                flags |= RlsFlag.DEAD_ZONE
            if not flags:
                theta, cov, K = self._propose(ph, e)
                if s.projection is not None:
                    theta, projected = project_gain(theta, s.projection)
                    if projected:
                        flags |= RlsFlag.PROJECTED
                if s.reject_nonfinite and not self._valid(theta, cov):
                    flags |= RlsFlag.UNSTABLE
                else:
                    self._commit(theta, cov, K)
        self.last_error = float(e)
        self.last_flags = flags
        self.counters.record(flags)
        return float(e)

    def _valid(self, theta: Array, cov: tuple[Array, ...]) -> bool:
        return bool(np.all(np.isfinite(theta)) and all(np.all(np.isfinite(c)) for c in cov))

    @property
    def held(self) -> bool:
        """Whether the last update left the state unchanged (rejected, frozen, …)."""
        return bool(self.last_flags & _HOLD)

    @abstractmethod
    def state(self) -> tuple[Array, ...]:
        """Copies of the arrays that make up the estimator state."""


class RecursiveLeastSquares(_RlsBase):
    """Classic forgetting-factor RLS on the full covariance (paper eqs. 13a–c).

    ``θ(t) = θ(t−1) + K(t) e(t)``, ``K = Pφ / (λ + φᵀPφ)``, ``P(t) = (P − K φᵀ P) / λ``.
    With ``safety.efra`` set, the EFRA update of Salgado, Goodwin & Middleton replaces
    eqs. 13b–c (see :mod:`smampc.identification._nets`).

    Parameters
    ----------
    n_params : int
        Number of parameters n (``na + nb`` for ARX).
    forgetting : float
        Forgetting factor λ ∈ (0, 1] (the paper's λ of eq. 13; not GPC's move weight).
    p0 : float or array_like, shape (n, n)
        Initial covariance (a scalar means ``p0 · I``).
    theta0 : array_like, shape (n,), optional
        Initial estimate (default zeros).
    safety : SafetyNets, optional
        Safety nets (default: all off, the paper's plain RLS).
    dtype : {numpy.float64, numpy.float32}
        Arithmetic precision of the state.

    Attributes
    ----------
    theta : ndarray, shape (n,)
        Current estimate θ.
    P : ndarray, shape (n, n)
        Covariance matrix.
    K : ndarray, shape (n,)
        Last gain applied.
    last_error : float
        Last prediction error (NaN if rejected).
    last_flags : RlsFlag
        What the safety nets did on the last update.
    counters : RlsCounters
        Cumulative net counters.
    """

    def _set_covariance(self, P: Array) -> None:
        self.P: Array = P

    def _propose(self, phi: Array, e: Any) -> tuple[Array, tuple[Array, ...], Array]:
        P = self.P
        lam = self._lam
        Pphi = P @ phi
        phiP = phi @ P
        s = phi @ Pphi
        efra = self.safety.efra
        tb = self.safety.trace_bound
        if efra is None and tb is not None and tb.alpha is not None:
            one = self.dtype.type(1.0)
            # K(t) = α P φ / (1 + φᵀ P φ), P(t) = P/λ − K φᵀ P  (EFRA's gain, no βI − δP²)
            K = self.dtype.type(tb.alpha) * Pphi / (one + s)
            theta = self.theta + K * e
            P_new = P / lam - np.multiply.outer(K, phiP)
            tr = float(np.trace(P_new))
            if math.isfinite(tr) and tr > 0.0:
                P_new = P_new * self.dtype.type(tb.scale(tr))
        elif efra is None:
            # K(t) = P φ / (λ + φᵀ P φ)                       (eq. 13b)
            K = Pphi / (lam + s)
            # θ(t) = θ(t−1) + K e                              (eq. 13a)
            theta = self.theta + K * e
            # P(t) = (P − K φᵀ P) / λ                          (eq. 13c)
            P_new = (P - np.multiply.outer(K, phiP)) / lam
            if tb is not None:
                # bounded covariance: P ← P · clip(tr P, t_min, t_max) / tr P
                tr = float(np.trace(P_new))
                if math.isfinite(tr) and tr > 0.0:
                    P_new = P_new * self.dtype.type(tb.scale(tr))
        else:
            one = self.dtype.type(1.0)
            alpha = self.dtype.type(efra.alpha)
            # K(t) = α P φ / (1 + φᵀ P φ)                      (EFRA)
            K = alpha * Pphi / (one + s)
            # θ(t) = θ(t−1) + K e
            theta = self.theta + K * e
            # P(t) = P/λ − K φᵀ P + β I − δ P²                 (EFRA)
            P_new = (
                P / lam
                - np.multiply.outer(K, phiP)
                + self.dtype.type(efra.beta) * np.eye(self.n_params, dtype=self.dtype)
                - self.dtype.type(efra.delta) * (P @ P)
            )
        return theta, (P_new,), K

    def _valid(self, theta: Array, cov: tuple[Array, ...]) -> bool:
        # finite and positive definite (a Cholesky factor exists), as BiermanRLS's D > 0
        if not super()._valid(theta, cov):
            return False
        P = cov[0].astype(np.float64)
        try:
            np.linalg.cholesky(0.5 * (P + P.T))
        except np.linalg.LinAlgError:
            return False
        return True

    def _commit(self, theta: Array, cov: tuple[Array, ...], K: Array) -> None:
        self.theta = theta
        self.P = cov[0]
        self.K = K

    def state(self) -> tuple[Array, ...]:
        """Copies of ``(theta, P)``.

        Returns
        -------
        tuple of ndarray
            ``(theta, P)``.
        """
        return self.theta.copy(), self.P.copy()


def _sumsq(v: Array) -> float:
    """``vᵀv`` in the balanced-tree order of the symbolic update."""
    sq = np.asarray(v, dtype=float) * np.asarray(v, dtype=float)
    return float(tree_sum([float(t) for t in sq]))


def trace_scale_ud(U: Array, D: Array, tb: Any) -> Any:
    """Scale factor of a :class:`~smampc.identification.TraceBound` for ``P = U diag(D) Uᵀ``.

    ``tr P`` is :func:`~smampc.identification.ud_trace` of the factors, in the arithmetic of
    ``D``'s dtype (float64 or float32) and the order of the symbolic update.

    Parameters
    ----------
    U : ndarray, shape (n, n)
        Unit upper triangular factor (only its strictly upper triangle is read).
    D : ndarray, shape (n,)
        Diagonal factor.
    tb : TraceBound
        The bound ``[t_min, t_max]``.

    Returns
    -------
    numpy scalar of D's dtype
        ``clip(tr P, t_min, t_max) / tr P``; 1 when the trace is not finite and positive
        (the result guard rejects such an update anyway).
    """
    n = D.shape[0]
    one, zero = D.dtype.type(1.0), D.dtype.type(0.0)
    tr = ud_trace([U[i, j] for j in range(n) for i in range(j)], list(D), one=one, zero=zero)
    if not (math.isfinite(float(tr)) and tr > 0.0):
        return D.dtype.type(1.0)
    return D.dtype.type(min(max(tr, D.dtype.type(tb.t_min)), D.dtype.type(tb.t_max)) / tr)


class BiermanRLS(_RlsBase):
    """Forgetting-factor RLS in Bierman's UD-factorised form, ``P = U D Uᵀ``.

    The same estimator as :class:`RecursiveLeastSquares` (eqs. 13a–c) computed on the factors
    (Bierman 1977): ``D > 0`` holds by construction, so P stays symmetric positive definite
    even in float32. With ``safety.efra`` set, the EFRA covariance
    ``P/λ − α PφφᵀP/(1 + φᵀPφ) + βI − δP²`` is formed from the rank-one-updated factors
    (Bierman with ``r = (1 + s)/(λα) − s``, ``s = φᵀPφ``) plus the two extra terms and
    re-factorised (``O(n³)``).

    Parameters
    ----------
    n_params, forgetting, p0, theta0, safety, dtype
        As for :class:`RecursiveLeastSquares`.

    Attributes
    ----------
    theta : ndarray, shape (n,)
        Current estimate θ.
    U : ndarray, shape (n, n)
        Unit upper triangular factor.
    D : ndarray, shape (n,)
        Diagonal factor (all > 0).
    P : ndarray, shape (n, n)
        ``U diag(D) Uᵀ`` (computed on access).
    K, last_error, last_flags, counters
        As for :class:`RecursiveLeastSquares`.
    """

    def _set_covariance(self, P: Array) -> None:
        self.U, self.D = udu_factor(P)

    @property
    def P(self) -> Array:
        """Covariance ``U diag(D) Uᵀ``, shape (n, n)."""
        return udu_compose(self.U, self.D)

    def _normalised_step(
        self, phi: Array, e: Any, alpha: float
    ) -> tuple[Array, Array, Array, Array]:
        """EFRA's gain and rank-one step, ``K = α P φ/(1 + φᵀPφ)`` and
        ``P − α PφφᵀP/(1 + φᵀPφ)`` (Bierman with ``r = (1 + s)/(λα) − s``), shared by EFRA and
        by a :class:`TraceBound` with ``alpha``. Returns ``(θ⁺, U⁺, D⁺, K)`` before ``/λ``."""
        one = self.dtype.type(1.0)
        a = self.dtype.type(alpha)
        f = self.U.T @ phi
        # s = φᵀ P φ = fᵀ D f
        s = f @ (self.D * f)
        # r such that 1/(r + s) = λα/(1 + s)
        r = (one + s) / (self._lam * a) - s
        U, D, b, _ = bierman_update(self.U, self.D, phi, r)
        # K(t) = α P φ / (1 + φᵀ P φ)                          (EFRA)
        K = a * b / (one + s)
        # θ(t) = θ(t−1) + K e
        return self.theta + K * e, U, D, K

    def _propose(self, phi: Array, e: Any) -> tuple[Array, tuple[Array, ...], Array]:
        lam = self._lam
        efra = self.safety.efra
        tb = self.safety.trace_bound
        if efra is None:
            if tb is not None and tb.alpha is not None:
                theta, U, D, K = self._normalised_step(phi, e, tb.alpha)
            else:
                # U⁺D⁺U⁺ᵀ = P − P φ φᵀ P / (λ + φᵀ P φ),  b = P φ,  α_n = λ + φᵀPφ
                U, D, b, alpha_n = bierman_update(self.U, self.D, phi, lam)
                # K(t) = P φ / (λ + φᵀ P φ)                   (eq. 13b)
                K = b / alpha_n
                # θ(t) = θ(t−1) + K e                          (eq. 13a)
                theta = self.theta + K * e
            # P(t) = U⁺ (D⁺/λ) U⁺ᵀ                              (eq. 13c)
            D = D / lam
            if tb is not None:
                D = D * trace_scale_ud(U, D, tb)
            return theta, (U, D), K
        P_old = udu_compose(self.U, self.D)
        theta, U, D, K = self._normalised_step(phi, e, efra.alpha)
        # P(t) = U⁺ (D⁺/λ) U⁺ᵀ + β I − δ P²                    (EFRA)
        P_new = (
            udu_compose(U, D / lam)
            + self.dtype.type(efra.beta) * np.eye(self.n_params, dtype=self.dtype)
            - self.dtype.type(efra.delta) * (P_old @ P_old)
        )
        U, D = udu_factor(P_new)
        return theta, (U, D), K

    def _valid(self, theta: Array, cov: tuple[Array, ...]) -> bool:
        return super()._valid(theta, cov) and bool(np.all(cov[1] > 0.0))

    def _commit(self, theta: Array, cov: tuple[Array, ...], K: Array) -> None:
        self.theta = theta
        self.U, self.D = cov
        self.K = K

    def state(self) -> tuple[Array, ...]:
        """Copies of ``(theta, U, D)``.

        Returns
        -------
        tuple of ndarray
            ``(theta, U, D)``.
        """
        return self.theta.copy(), self.U.copy(), self.D.copy()
