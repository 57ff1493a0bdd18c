"""UD factorisation ``P = U D Uᵀ`` and Bierman's rank-one measurement update (numpy).

``U`` is unit upper triangular, ``D`` a positive diagonal stored as a vector (Bierman,
*Factorization Methods for Discrete Sequential Estimation*, 1977, ch. V). The routines keep the
dtype of their inputs (float64 or float32) so the same code runs both precisions.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["bierman_update", "udu_compose", "udu_factor"]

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
    """Return ``P = U diag(D) Uᵀ``, exactly symmetric (upper triangle mirrored)."""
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
