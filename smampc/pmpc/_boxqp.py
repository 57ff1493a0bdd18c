"""Dense box-constrained QP by a primal active-set method (exact, finite).

Solves ``min ½ dᵀ H d + gᵀ d`` subject to ``lo ≤ d ≤ hi`` for a symmetric positive definite
``H`` (n ≲ 100). The same method as the C solver of the generated constrained GPC: from a
feasible point, each iteration solves the equality-constrained problem on the free
variables (one Cholesky), steps to it or to the first bound in the way (which becomes
active), and at a stationary point frees the active bound whose multiplier has the wrong
sign. Every iterate is feasible, so stopping at the iteration cap still returns a feasible
point that is no worse than the start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dpotrf, dpotrs

__all__ = ["BoxQpResult", "box_qp"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class BoxQpResult:
    """Outcome of :func:`box_qp`.

    Attributes
    ----------
    d : ndarray, shape (n,)
        The minimiser (feasible even when ``converged`` is false).
    iterations : int
    converged : bool
        Whether the KKT conditions hold (to ``tol``) at ``d``.
    """

    d: FloatArray
    iterations: int
    converged: bool


def box_qp(h: FloatArray, g: FloatArray, lo: FloatArray, hi: FloatArray, *,
           d0: FloatArray | None = None, max_iter: int | None = None,
           tol: float = 1e-12) -> BoxQpResult:
    """Minimise ``½ dᵀ h d + gᵀ d`` over the box ``lo ≤ d ≤ hi``.

    Parameters
    ----------
    h : ndarray, shape (n, n)
        Symmetric positive definite.
    g : ndarray, shape (n,)
    lo, hi : ndarray, shape (n,)
        Bounds, ``lo ≤ hi`` (may be ±inf).
    d0 : ndarray, shape (n,), optional
        Start (projected onto the box; default the projection of 0).
    max_iter : int, optional
        Iteration cap (default ``3 n + 10``).
    tol : float
        Relative tolerance of the bound and multiplier tests.

    Raises
    ------
    ValueError
        Shapes disagree, a bound pair is crossed, or the data are not finite.
    numpy.linalg.LinAlgError
        ``h`` restricted to the free variables is not positive definite.
    """
    h = np.asarray(h, dtype=float)
    g = np.asarray(g, dtype=float).ravel()
    n = g.shape[0]
    lo = np.broadcast_to(np.asarray(lo, dtype=float), (n,)).copy()
    hi = np.broadcast_to(np.asarray(hi, dtype=float), (n,)).copy()
    if h.shape != (n, n):
        raise ValueError(f"h has shape {h.shape}; ({n}, {n}) expected")
    if not (np.all(np.isfinite(h)) and np.all(np.isfinite(g))):
        raise ValueError("h and g must be finite")
    if np.any(lo > hi) or np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
        raise ValueError("lo ≤ hi is required for every variable")
    cap = 3 * n + 10 if max_iter is None else int(max_iter)
    d = np.zeros(n) if d0 is None else np.asarray(d0, dtype=float).ravel().copy()
    d = np.minimum(np.maximum(d, lo), hi)
    scale = 1.0 + float(np.max(np.abs(g), initial=0.0))
    # active: −1 at lower, +1 at upper, 0 free; start with the variables on a bound whose
    # gradient pushes outwards
    grad = h @ d + g
    active = np.zeros(n, dtype=int)
    active[(d <= lo) & (grad > 0.0)] = -1
    active[(d >= hi) & (grad < 0.0)] = 1
    for it in range(1, cap + 1):
        free = active == 0
        target = d.copy()
        if np.any(free):
            fi = np.flatnonzero(free)
            fx = np.flatnonzero(~free)
            h_f = h.take(fi, axis=0)
            rhs = -(g[fi] + h_f.take(fx, axis=1) @ d[fx])
            # one Cholesky of the free block (LAPACK potrf/potrs, called directly)
            c, info = dpotrf(h_f.take(fi, axis=1), lower=1, clean=0)
            if info != 0:
                raise np.linalg.LinAlgError(
                    f"h restricted to the free variables is not positive definite "
                    f"(potrf info {info})")
            sol, info = dpotrs(c, rhs, lower=1)
            target[fi] = sol
        p = target - d
        bound_tol = tol * (1.0 + np.abs(d))
        below = free & (target < lo - bound_tol)
        above = free & (target > hi + bound_tol)
        if not (np.any(below) or np.any(above)):
            d = np.minimum(np.maximum(target, lo), hi)
            grad = h @ d + g
            # multipliers: at a lower bound the gradient must be ≥ 0, at an upper ≤ 0
            viol = np.where(active == -1, -grad, 0.0) + np.where(active == 1, grad, 0.0)
            worst = int(np.argmax(viol)) if n else 0
            if n == 0 or viol[worst] <= tol * scale:
                return BoxQpResult(d, it, True)
            active[worst] = 0
            continue
        # step to the first bound in the way (ratio test over the free variables)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(p < 0.0, (lo - d) / p, np.where(p > 0.0, (hi - d) / p, np.inf))
        ratio = np.where(free, ratio, np.inf)
        j = int(np.argmin(ratio))
        alpha = float(min(max(ratio[j], 0.0), 1.0))
        d = d + alpha * p
        d[j] = lo[j] if p[j] < 0.0 else hi[j]
        d = np.minimum(np.maximum(d, lo), hi)
        active[j] = -1 if p[j] < 0.0 else 1
    return BoxQpResult(d, cap, False)
