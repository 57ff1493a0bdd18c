"""UD factorisation ``P = U D Uᵀ`` and Bierman's rank-one measurement update (numpy).

``U`` is unit upper triangular, ``D`` a positive diagonal stored as a vector (Bierman,
*Factorization Methods for Discrete Sequential Estimation*, 1977, ch. V). The routines keep the
dtype of their inputs (float64 or float32) so the same code runs both precisions.

:func:`ud_trace` (with :func:`ud_trace_columns`) is the one definition of the covariance trace
``tr(U D Uᵀ)`` from the factors; it takes floats, numpy scalars or arrays, and CasADi symbols
alike, and sums in one fixed order, so the estimators, the step graph (and so the generated C)
and the state checks agree to the bit.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["bierman_update", "ud_trace", "ud_trace_columns", "udu_compose", "udu_factor"]

Array = NDArray[np.floating]


def udu_factor(P: Array) -> tuple[Array, Array]:
    """Factor a symmetric positive definite ``P`` as ``U diag(D) Uᵀ``.

    Only the upper triangle (with the diagonal) of ``P`` is read.

    Parameters
    ----------
    P : ndarray, shape (n, n)
        Symmetric positive definite matrix.

    Returns
    -------
    U : ndarray, shape (n, n)
        Unit upper triangular factor.
    D : ndarray, shape (n,)
        Diagonal factor; a non-positive entry means P was not positive definite (no error is
        raised here so that callers can flag it).
    """
    n = P.shape[0]
    W = np.array(P, copy=True)
    U = np.eye(n, dtype=P.dtype)
    D = np.zeros(n, dtype=P.dtype)
    for j in range(n - 1, -1, -1):
        # d_j = P_jj − Σ_(k>j) U_jk² d_k   (already subtracted from W)
        D[j] = W[j, j]
        # U_ij = (P_ij − Σ_(k>j) U_ik U_jk d_k) / d_j,  i < j
        u = W[:j, j] / D[j]
        U[:j, j] = u
        # remove column j's contribution from the leading block:  W ← W − d_j u uᵀ
        W[:j, :j] -= D[j] * np.multiply.outer(u, u)
    return U, D


def udu_compose(U: Array, D: Array) -> Array:
    """Return ``P = U diag(D) Uᵀ``, exactly symmetric (upper triangle mirrored).

    Parameters
    ----------
    U : ndarray, shape (n, n)
        Unit upper triangular factor.
    D : ndarray, shape (n,)
        Diagonal factor.

    Returns
    -------
    ndarray, shape (n, n)
        P.
    """
    P = (U * D) @ U.T
    iu = np.triu_indices(P.shape[0], 1)
    P.T[iu] = P[iu]
    return P


def bierman_update(U: Array, D: Array, phi: Array, r: float) -> tuple[Array, Array, Array, float]:
    """Bierman's rank-one update ``U⁺D⁺U⁺ᵀ = P − P φ φᵀ P / (r + φᵀ P φ)``.

    Parameters
    ----------
    U : ndarray, shape (n, n)
        Unit upper triangular factor of P.
    D : ndarray, shape (n,)
        Diagonal factor of P.
    phi : ndarray, shape (n,)
        Regressor φ.
    r : float
        Measurement weight (> 0). Forgetting-factor RLS uses ``r = λ`` and divides ``D⁺``
        by λ afterwards (paper eq. 13c).

    Returns
    -------
    U_new, D_new : ndarray
        Updated factors (new arrays).
    b : ndarray, shape (n,)
        ``P φ`` (with the old P); the gain is ``b / alpha``.
    alpha : float
        ``r + φᵀ P φ``.
    """
    n = D.shape[0]
    U = np.array(U, copy=True)
    D = np.array(D, copy=True)
    # f = Uᵀ φ
    f = U.T @ phi
    # g = D f
    g = D * f
    b = np.zeros(n, dtype=D.dtype)
    alpha = D.dtype.type(r)
    for j in range(n):
        alpha_prev = alpha
        # α_j = α_(j−1) + f_j g_j
        alpha = alpha_prev + f[j] * g[j]
        # d_j⁺ = d_j α_(j−1) / α_j
        D[j] = D[j] * alpha_prev / alpha
        # ν_j = −f_j / α_(j−1)
        nu = -f[j] / alpha_prev
        # U_ij⁺ = U_ij + b_i ν_j,   b_i ← b_i + U_ij g_j   (i < j, with the old U_ij)
        col = U[:j, j].copy()
        U[:j, j] = col + b[:j] * nu
        b[:j] = b[:j] + col * g[j]
        b[j] = g[j]
    return U, D, b, alpha


def ud_trace_columns(u_upper: Sequence[Any], n: int, *, one: Any = 1.0) -> list[Any]:
    """Column weights ``c_j = 1 + Σ_(i<j) u_ij²`` of ``tr(U D Uᵀ) = Σ_j d_j c_j``.

    Parameters
    ----------
    u_upper : sequence
        The strictly upper triangle of the unit upper triangular ``U``, column by column
        (``u_01, u_02, u_12, u_03, …``; length n(n−1)/2) — floats, numpy scalars or arrays
        (one column per time step), or CasADi SX.
    n : int
        Size of ``U``.
    one : float or numpy scalar
        The 1 to start each column from (``D.dtype.type(1.0)`` for float32 arithmetic).

    Returns
    -------
    list
        ``[c_0, …, c_(n−1)]``, each summed as ``((1 + u_0j²) + u_1j²) + …``.
    """
    cols: list[Any] = []
    k = 0
    for j in range(n):
        c: Any = one
        for _ in range(j):
            c = c + u_upper[k] * u_upper[k]
            k += 1
        cols.append(c)
    return cols


def ud_weighted_trace(d: Sequence[Any], cols: Sequence[Any], *, zero: Any = 0.0) -> Any:
    """``Σ_j d_j c_j`` summed in column order (the second half of :func:`ud_trace`).

    Parameters
    ----------
    d : sequence
        Diagonal factor ``D`` (floats, numpy scalars or arrays, or CasADi SX).
    cols : sequence
        :func:`ud_trace_columns` of ``U``.
    zero : float or numpy scalar
        The 0 the sum starts from.

    Returns
    -------
    float, numpy scalar or array, or casadi.SX
        ``((0 + d_0 c_0) + d_1 c_1) + …``.
    """
    t: Any = zero
    for dj, cj in zip(d, cols, strict=True):
        t = t + dj * cj
    return t


def ud_trace(u_upper: Sequence[Any], d: Sequence[Any], *, one: Any = 1.0,
             zero: Any = 0.0) -> Any:
    """Trace of ``P = U diag(D) Uᵀ`` from its factors: ``Σ_j d_j (1 + Σ_(i<j) u_ij²)``.

    ``O(n²)``; the trace bound of :class:`~smampc.identification.TraceBound` works on it.
    Written once for floats, numpy (scalars of either precision, or arrays with one column
    per step) and CasADi SX, and summed in one order — column by column,
    :func:`ud_trace_columns` then :func:`ud_weighted_trace` — by the estimators, the
    symbolic update, the adaptive step's carried ``tr_P`` and its re-derivation, so they agree
    to the bit.

    Parameters
    ----------
    u_upper : sequence
        Strictly upper triangle of ``U`` column by column (length n(n−1)/2).
    d : sequence
        Diagonal factor ``D`` (length n).
    one, zero : float or numpy scalar
        The 1 and 0 of the arithmetic (pass ``D.dtype.type(…)`` for float32).

    Returns
    -------
    float, numpy scalar or array, or casadi.SX
        ``tr P``.
    """
    return ud_weighted_trace(d, ud_trace_columns(u_upper, len(d), one=one), zero=zero)
