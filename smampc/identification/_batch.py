"""Batch (offline) least-squares identification of ARX/CARIMA models.

Regressors follow the conventions (docs: Concepts) (eq. 15): on increments,
``φ(t) = [−Δy(t−1) … −Δy(t−na), Δu(t−1−d) … Δu(t−d−nb)]`` with target ``Δy(t)``; on levels
(``increments=False``) the same with ``y``, ``u`` (no offset term: use increments when the
data have an offset).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.validation import check_array, check_int, check_range
from smampc.exceptions import InputError, SettingsError
from smampc.model import Carima

__all__ = ["ArxFit", "HorizonFit", "arx_regression", "batch_arx", "horizon_fit", "nrmse_fit",
           "predict_arx", "simulate_arx"]

FloatArray = NDArray[np.float64]


def arx_regression(
    u: ArrayLike,
    y: ArrayLike,
    na: int,
    nb: int,
    *,
    delay: int = 0,
    increments: bool = True,
) -> tuple[FloatArray, FloatArray, NDArray[np.intp]]:
    """Stack the regression ``target(t) = φ(t)ᵀ θ + ε(t)`` over a data record.

    Parameters
    ----------
    u, y : array_like, shape (N,)
        Input u(t) and output y(t), same sample times (u(t) is applied from t on).
    na, nb : int
        Number of A and B coefficients (``na ≥ 0``, ``nb ≥ 1``).
    delay : int
        Extra dead time d ≥ 0 (total input delay d + 1).
    increments : bool
        Regress ``Δy`` on increments (eq. 15, CARIMA) rather than ``y`` on levels.

    Returns
    -------
    Phi : ndarray, shape (M, na + nb)
        Regressors, one row per usable sample.
    target : ndarray, shape (M,)
        ``Δy(t)`` (or ``y(t)``).
    t : ndarray of int, shape (M,)
        The sample index t of each row.
    """
    na = check_int("na", na, 0)
    nb = check_int("nb", nb, 1)
    d = check_int("delay", delay, 0)
    u_arr = check_array("u", u)
    y_arr = check_array("y", y)
    if u_arr.shape != y_arr.shape:
        raise InputError(f"u has shape {u_arr.shape}; y has shape {y_arr.shape}")
    if increments:
        yy = np.diff(y_arr)  # yy[k] = Δy(k + 1)
        uu = np.diff(u_arr)
        off = 1
    else:
        yy, uu, off = y_arr, u_arr, 0
    t0 = max(na, d + nb) + off
    n = y_arr.shape[0]
    if n - t0 < 1:
        raise InputError(f"need more than {t0} samples for na={na}, nb={nb}, delay={d}")
    t = np.arange(t0, n)
    cols = [-yy[t - i - off] for i in range(1, na + 1)]
    cols += [uu[t - 1 - d - j - off] for j in range(nb)]
    Phi = np.column_stack(cols) if cols else np.zeros((t.shape[0], 0))
    return Phi, yy[t - off], t


def nrmse_fit(measured: ArrayLike, predicted: ArrayLike) -> float:
    """NRMSE fit in percent, ``100 (1 − ‖y − ŷ‖ / ‖y − mean(y)‖)`` (MATLAB ``compare``).

    100 is a perfect fit, 0 is no better than the mean, negative is worse.

    Parameters
    ----------
    measured : array_like, shape (n,)
        Measured output y.
    predicted : array_like, shape (n,)
        Predicted or simulated output ŷ.

    Returns
    -------
    float
        The fit, %.

    Raises
    ------
    InputError
        Shapes differ, or ``measured`` is constant.
    """
    y = check_array("measured", measured)
    yh = check_array("predicted", predicted)
    if y.shape != yh.shape:
        raise InputError(f"measured has shape {y.shape}; predicted has shape {yh.shape}")
    den = float(np.linalg.norm(y - y.mean()))
    if den == 0.0:
        raise InputError("measured is constant: the NRMSE fit is undefined")
    return 100.0 * (1.0 - float(np.linalg.norm(y - yh)) / den)


def simulate_arx(
    model: Carima,
    u: ArrayLike,
    y: ArrayLike,
    *,
    n_init: int | None = None,
    increments: bool = True,
) -> FloatArray:
    """Free-run simulation of an ARX model, started from measured data.

    On increments ``Δŷ(t) = −Σ a_i Δŷ(t−i) + Σ b_j Δu(t−1−d−j)``, ``ŷ(t) = ŷ(t−1) + Δŷ(t)``
    (on levels the same recursion with ŷ, u); the first ``n_init`` samples
    (default ``max(na, d + nb) + 1``) are taken from ``y``. This is the infinite-horizon
    prediction used for validation (MATLAB ``compare``).

    Parameters
    ----------
    model : Carima
        Model ``A Δy(t) = B Δu(t−1−d)``.
    u, y : array_like, shape (N,)
        Input and measured output.
    n_init : int, optional
        Number of measured samples used as initial conditions.
    increments : bool
        Whether the model is on increments (CARIMA) or on levels.

    Returns
    -------
    y_sim : ndarray, shape (N,)
        Simulated output (equal to ``y`` on the first ``n_init`` samples).
    """
    u_arr = check_array("u", u)
    y_arr = check_array("y", y)
    if u_arr.shape != y_arr.shape:
        raise InputError(f"u has shape {u_arr.shape}; y has shape {y_arr.shape}")
    na, nb, d = model.na, model.nb, model.delay
    lag = max(na, d + nb) + 1
    k0 = lag if n_init is None else check_int("n_init", n_init, lag, y_arr.shape[0])
    a = model.a[1:]
    b = model.b
    if increments:
        du = np.diff(u_arr, prepend=u_arr[0])
        dy = np.diff(y_arr, prepend=y_arr[0])
    else:
        du, dy = u_arr, y_arr.copy()
    ys = y_arr.copy()
    for t in range(k0, y_arr.shape[0]):
        past_dy = dy[t - na : t][::-1]
        dyt = -float(a @ past_dy) + float(b @ du[t - d - nb : t - d][::-1])
        dy[t] = dyt
        ys[t] = ys[t - 1] + dyt if increments else dyt
    return ys


def predict_arx(
    model: Carima,
    u: ArrayLike,
    y: ArrayLike,
    *,
    horizon: int,
    increments: bool = True,
) -> FloatArray:
    """``horizon``-step-ahead prediction ``ŷ(t | t − k)`` of an ARX/CARIMA model.

    Each prediction starts from the measured data up to ``t − k`` and runs the model ``k``
    steps with the known inputs: what GPC's predictor does over its horizon (``k = N2``
    for the farthest row of G). ``k = 1`` is the one-step predictor.

    Parameters
    ----------
    model : Carima
        The model.
    u, y : array_like, shape (N,)
        Input and measured output.
    horizon : int
        k ≥ 1.
    increments : bool
        Whether the model is on increments (CARIMA) or on levels.

    Returns
    -------
    y_pred : ndarray, shape (N,)
        ``ŷ(t | t − k)``; NaN where fewer than ``max(na, d + nb) + 1`` samples precede
        ``t − k``.
    """
    u_arr = check_array("u", u)
    y_arr = check_array("y", y)
    if u_arr.shape != y_arr.shape:
        raise InputError(f"u has shape {u_arr.shape}; y has shape {y_arr.shape}")
    k = check_int("horizon", horizon, 1)
    na, nb, d = model.na, model.nb, model.delay
    a, b = model.a[1:], model.b
    if increments:
        du = np.diff(u_arr, prepend=u_arr[0])
        dy = np.diff(y_arr, prepend=y_arr[0])
    else:
        du, dy = u_arr, y_arr
    n = y_arr.shape[0]
    out = np.full(n, np.nan)
    s = np.arange(max(na, d + nb), n - k)  # start sample (last measured)
    if s.size == 0:
        return out
    pred = np.zeros((s.size, k + 1))  # pred[:, j] = Δŷ(s + j)
    for j in range(1, k + 1):
        acc = np.zeros(s.size)
        for i in range(1, na + 1):
            past = dy[s + j - i] if j - i <= 0 else pred[:, j - i]
            acc -= a[i - 1] * past
        for m in range(nb):
            acc += b[m] * du[s + j - 1 - d - m]
        pred[:, j] = acc
    out[s + k] = y_arr[s] + pred[:, 1:].sum(axis=1) if increments else pred[:, k]
    return out


@dataclass(frozen=True, eq=False)
class ArxFit:
    """Result of :func:`batch_arx`.

    Attributes
    ----------
    model : Carima
        Identified model.
    theta : ndarray, shape (na + nb,)
        ``[a1 … a_na, b0 … b_(nb−1)]``.
    covariance : ndarray, shape (na + nb, na + nb)
        Estimate of cov(θ̂): ``σ² (ΦᵀWΦ)⁻¹ ΦᵀW²Φ (ΦᵀWΦ)⁻¹`` (``σ² (ΦᵀΦ)⁻¹`` unweighted).
    residual_variance : float
        ``σ²``: weighted mean square residual corrected for the ``n`` fitted parameters
        (``RSS/(N − n)`` unweighted), in target units².
    fit : float
        NRMSE fit (%) of the one-step prediction of the target (Δy on increments).
    fit_simulation : float
        NRMSE fit (%) of the free-run simulation (:func:`simulate_arx`) of y.
    n_samples : int
        Number of regression rows N.
    residuals : ndarray, shape (N,)
        ``target − Φθ``.
    """

    model: Carima
    theta: FloatArray
    covariance: FloatArray
    residual_variance: float
    fit: float
    fit_simulation: float
    n_samples: int
    residuals: FloatArray


def batch_arx(
    u: ArrayLike,
    y: ArrayLike,
    na: int,
    nb: int,
    *,
    delay: int = 0,
    dt: float,
    increments: bool = True,
    forgetting: float = 1.0,
    weights: ArrayLike | None = None,
) -> ArxFit:
    """Least-squares ARX/CARIMA fit of ``A Δy(t) = B Δu(t−1−d) + ξ(t)`` (eq. 15).

    Solves ``min_θ Σ w_t (target(t) − φ(t)ᵀθ)²`` by QR on the √w-scaled rows.

    Parameters
    ----------
    u, y : array_like, shape (N,)
        Input (A) and output (mm) records.
    na, nb : int
        Orders (paper: 5 and 4).
    delay : int
        Extra dead time d (paper: 3).
    dt : float
        Sample time in s (> 0).
    increments : bool
        Identify on increments (CARIMA, default) or on levels.
    forgetting : float
        Exponential weighting ``w_t = λ^(M−1−k)`` on row k of M, λ ∈ (0, 1]
        (the batch counterpart of RLS with forgetting λ).
    weights : array_like, shape (M,), optional
        Explicit non-negative row weights (M = number of regression rows); excludes
        ``forgetting``.

    Returns
    -------
    ArxFit

    Raises
    ------
    ValueError
        Invalid settings, too few samples, or data that are not informative: a
        rank-deficient regressor matrix (e.g. constant or all-zero ``u``/``y``) or a target
        that does not vary.
    """
    dt = check_range("dt", dt, 0.0, lo_open=True)
    lam = check_range("forgetting", forgetting, 0.0, 1.0, lo_open=True)
    Phi, target, _ = arx_regression(u, y, na, nb, delay=delay, increments=increments)
    m, n = Phi.shape
    if m <= n:
        raise InputError(f"{m} regression rows for {n} parameters: more data needed")
    if weights is not None:
        if lam != 1.0:
            raise SettingsError("give either forgetting or weights, not both")
        w = check_array("weights", weights)
        if w.shape != (m,):
            raise InputError(f"weights has shape {w.shape}; ({m},) expected")
        if np.any(w < 0.0) or not np.any(w > 0.0):
            raise InputError("weights must be non-negative and not all zero")
    else:
        w = lam ** np.arange(m - 1, -1, -1, dtype=float)
    sw = np.sqrt(w)
    sol, _, rank, _ = np.linalg.lstsq(Phi * sw[:, None], target * sw, rcond=None)
    if rank < n:
        raise InputError(
            f"batch_arx: the data u, y are not informative for na={na}, nb={nb}, "
            f"delay={delay}: the (weighted) regressor matrix has rank {rank} < {n} parameters "
            "(e.g. a constant or all-zero input or output, or an input that does not excite "
            "the system); record with a persistently exciting input (prbs, multisine)"
        )
    if np.ptp(target) == 0.0:
        what = "Δy (y is constant or a ramp)" if increments else "y (constant)"
        raise InputError(
            f"batch_arx: the data u, y are not informative: the target {what} does not vary, "
            "so the fit is undefined"
        )
    theta = np.asarray(sol, dtype=float)
    res = target - Phi @ theta
    n_eff = float(w.sum() ** 2 / np.sum(w * w))
    if n_eff <= n:
        raise InputError(f"effective sample count {n_eff:.1f} <= {n} parameters")
    sigma2 = float(np.sum(w * res * res) / w.sum() * n_eff / (n_eff - n))
    Minv = np.linalg.inv((Phi * w[:, None]).T @ Phi)
    meat = (Phi * (w * w)[:, None]).T @ Phi
    cov = sigma2 * Minv @ meat @ Minv
    cov = 0.5 * (cov + cov.T)
    model = Carima.from_theta(theta, na, nb, delay=delay, dt=dt)
    fit1 = nrmse_fit(target, Phi @ theta)
    y_arr = np.asarray(y, dtype=float)
    fit_sim = nrmse_fit(y_arr, simulate_arx(model, u, y_arr, increments=increments))
    return ArxFit(
        model=model,
        theta=theta,
        covariance=cov,
        residual_variance=sigma2,
        fit=fit1,
        fit_simulation=fit_sim,
        n_samples=m,
        residuals=res,
    )


@dataclass(frozen=True)
class HorizonFit:
    """Multi-step prediction quality of a model on a record (:func:`horizon_fit`).

    Attributes
    ----------
    horizon : int
        Largest prediction step k (GPC's N2).
    nrmse : float
        ``sqrt(mean_(k,t) (y(t) − ŷ(t | t−k))²) / std(y)`` over k = 1 … horizon and the
        common samples t (dimensionless; 0 is perfect).
    persistence_nrmse : float
        The same for the persistence predictor ``ŷ(t | t−k) = y(t−k)`` (the last
        measurement held): a model is only informative where ``nrmse`` is below it.
    nrmse_at_horizon : float
        ``nrmse`` for k = horizon alone.
    persistence_at_horizon : float
        ``persistence_nrmse`` for k = horizon alone.
    n_samples : int
        Samples t per step k.
    """

    horizon: int
    nrmse: float
    persistence_nrmse: float
    nrmse_at_horizon: float
    persistence_at_horizon: float
    n_samples: int


def horizon_fit(
    model: Carima, u: ArrayLike, y: ArrayLike, *, horizon: int, increments: bool = True
) -> HorizonFit:
    """How well ``model`` predicts ``y`` over 1 … ``horizon`` steps, against persistence.

    Each prediction ``ŷ(t | t−k)`` (:func:`predict_arx`) starts from the measured record up
    to ``t − k`` and runs the model with the known inputs, as GPC's predictor does over
    its horizon; every t that all k = 1 … ``horizon`` can predict is used. Evaluate it on a
    record the model was **not** fitted on.

    Parameters
    ----------
    model : Carima
    u, y : array_like, shape (N,)
        Input and measured output of the validation record.
    horizon : int
        ≥ 1 (GPC's N2: 20 with the paper's tuning).
    increments : bool
        Whether the model is on increments (CARIMA) or on levels.

    Returns
    -------
    HorizonFit

    Raises
    ------
    ValueError
        A record too short for the horizon, or a constant output.
    """
    u_arr = check_array("u", u)
    y_arr = check_array("y", y)
    k_max = check_int("horizon", horizon, 1)
    lag = max(model.na, model.delay + model.nb)
    t = np.arange(lag + k_max, y_arr.shape[0])
    if t.size < 2:
        raise InputError(f"a record of {y_arr.shape[0]} samples is too short for horizon "
                         f"{k_max} (model lag {lag})")
    sd = float(np.std(y_arr[t]))
    if sd == 0.0:
        raise InputError("y is constant over the record: the NRMSE is undefined")
    err = np.empty((k_max, t.size))
    per = np.empty((k_max, t.size))
    for k in range(1, k_max + 1):
        yh = predict_arx(model, u_arr, y_arr, horizon=k, increments=increments)
        err[k - 1] = y_arr[t] - yh[t]
        per[k - 1] = y_arr[t] - y_arr[t - k]
    return HorizonFit(
        horizon=k_max,
        nrmse=float(np.sqrt(np.mean(err**2)) / sd),
        persistence_nrmse=float(np.sqrt(np.mean(per**2)) / sd),
        nrmse_at_horizon=float(np.sqrt(np.mean(err[-1] ** 2)) / sd),
        persistence_at_horizon=float(np.sqrt(np.mean(per[-1] ** 2)) / sd),
        n_samples=int(t.size),
    )
