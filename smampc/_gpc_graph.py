"""Symbolic (CasADi SX) construction of the GPC predictor and law — private builder.

Everything here is a function of a symbolic parameter vector ``θ = [a1 … a_na, b0 … b_(nb−1)]``
(``smampc.model`` conventions), so that one graph serves a fixed model, the adaptive loop
(a fresh θ every sample) and C code generation. The public entry point is
:func:`smampc.gpc.gpc_graph`; this module holds the pieces:

* :func:`diophantine` — the corrected recursion of paper eqs. 29–31 (``../shared/paper-notes.md``),
  generalised to a T polynomial (Clarke & Mohtadi): ``T = E_j Ã + q⁻ʲ F_j``, ``Ã = AΔ``;
* :func:`step_coefficients` — the step response ``g_k`` of ``q⁻ᵈ B/(AΔ)`` (the entries of G);
* :func:`free_response_expr` — the free response f (eqs. 32–36, future Δu = 0);
* :func:`householder_lstsq` — the regularised least squares of eq. 41 solved by Householder QR
  of the stacked matrix ``[G; √λ I]`` (never the normal equations, never ``casadi.solve``).

The functions work on plain Python lists of scalars (``casadi.SX`` or ``float``), so the same
code can be exercised numerically.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import casadi as ca

__all__ = [
    "atilde",
    "diophantine",
    "free_response_expr",
    "householder_lstsq",
    "step_coefficients",
    "toeplitz_g",
]

Scalar = Any  # casadi.SX scalar or float


def atilde(a: Sequence[Scalar]) -> list[Scalar]:
    """Coefficients of ``Ã = A(q⁻¹)·(1 − q⁻¹)`` given ``a = [a1 … a_na]`` (A monic).

    Returns a list of length na + 2 with ``Ã[0] = 1``.
    """
    full = [1.0, *a, 0.0]
    return [full[0]] + [full[i] - full[i - 1] for i in range(1, len(full))]


def diophantine(
    at: Sequence[Scalar], t_poly: Sequence[float], n: int
) -> tuple[list[Scalar], list[list[Scalar]]]:
    """E_j, F_j of ``T = E_j Ã + q⁻ʲ F_j`` for j = 1 … n (corrected paper eqs. 29–31).

    This is long division of T by Ã. With ``T = 1`` it is exactly the recursion of
    ``../shared/paper-notes.md``: ``E_1 = 1``, ``F_1 = q(1 − Ã)``,
    ``E_(j+1) = E_j + f_(j,0) q⁻ʲ``, ``f_(j+1,i) = f_(j,i+1) − f_(j,0) ã_(i+1)``.
    (The paper's own eqs. 29–31 are garbled; this is the form that satisfies the identity.)

    Parameters
    ----------
    at : sequence, length na + 2
        ``Ã = AΔ`` coefficients (monic).
    t_poly : sequence of float, length nt + 1
        Monic T polynomial (``[1.0]`` for the paper's C = T = 1).
    n : int
        Largest j.

    Returns
    -------
    e : list, length n
        ``e_0 … e_(n−1)``; ``E_j`` is the prefix ``e[:j]``.
    F : list of lists, shape (n, nf)
        ``F[j−1]`` holds the coefficients of ``F_j`` (ascending powers of q⁻¹),
        ``nf = max(na + 1, nt)``.
    """
    width = max(len(at), len(t_poly))  # length of the running remainder before the shift
    at_p = list(at) + [0.0] * (width - len(at))
    rem: list[Scalar] = list(t_poly) + [0.0] * (width - len(t_poly))
    e: list[Scalar] = []
    rows: list[list[Scalar]] = []
    for _ in range(n):
        lead = rem[0]
        e.append(lead)
        # R_j = q (R_(j−1) − e_(j−1) Ã): subtract, then drop the (zero) leading coefficient.
        rem = [rem[i] - lead * at_p[i] for i in range(1, width)] + [0.0]
        rows.append(rem[: width - 1])
    return e, rows


def impulse_coefficients(e: Sequence[Scalar], b: Sequence[Scalar], n: int) -> list[Scalar]:
    """First n coefficients ``c_k = Σ_l e_l b_(k−l)`` of ``E B`` (equal to those of B/Ã)."""
    out: list[Scalar] = []
    for k in range(n):
        terms = [e[l] * b[k - l] for l in range(max(0, k - len(b) + 1), min(k, len(e) - 1) + 1)]
        out.append(_sum(terms))
    return out


def step_coefficients(e: Sequence[Scalar], b: Sequence[Scalar], delay: int, n: int) -> list[Scalar]:
    """Step-response samples ``g_0 … g_n`` of ``q⁻⁽ᵈ⁺¹⁾ B / A`` (``g_k = 0`` for k ≤ d).

    ``g_k = c_(k−1−d)`` with ``c`` the coefficients of ``E_n B`` (series of ``B/Ã``).
    """
    c = impulse_coefficients(e, b, n)
    return [0.0 if k - 1 - delay < 0 else c[k - 1 - delay] for k in range(n + 1)]


def toeplitz_g(g: Sequence[Scalar], n1: int, n2: int, nu: int) -> ca.SX:
    """``G[j − n1, i] = g_(j−i)`` (zero for j − i < 1), shape (n2 − n1 + 1, nu)."""
    rows = n2 - n1 + 1
    G = ca.SX(rows, nu)
    for r in range(rows):
        j = n1 + r
        for i in range(nu):
            k = j - i
            if k >= 1:
                G[r, i] = g[k]
    return G


def free_response_expr(
    e: Sequence[Scalar],
    F: Sequence[Sequence[Scalar]],
    b: Sequence[Scalar],
    delay: int,
    t_poly: Sequence[float],
    n1: int,
    n2: int,
    y_past: ca.SX,
    du_past: ca.SX,
) -> ca.SX:
    """Free response ``f_j = F_j y(t) + [E_j B Δu(t+j−1−d)]_past`` for j = n1 … n2.

    Paper eqs. 32–36 with the corrections of ``paper-notes.md``. With a T polynomial, the
    inputs are the filtered histories ``y_f = y/T``, ``Δu_f = Δu/T`` and the predictor is
    ``ŷ(t+j) = F_j y_f(t) + E_j B Δu_f(t+j−1−d)`` with ``T = E_j Ã + q⁻ʲ F_j``; the future
    filtered increments are those of the free motion, ``Δu_f(t+m) = −Σ_(i≥1) t_i Δu_f(t+m−i)``
    (future Δu = 0), which vanish when T = 1.

    Parameters
    ----------
    y_past : casadi.SX, shape (ny, 1)
        ``y(t), y(t−1), …`` (newest first; filtered if T ≠ 1).
    du_past : casadi.SX, shape (ndu, 1)
        ``Δu(t−1), Δu(t−2), …`` (newest first; filtered if T ≠ 1).
    """
    ndu = du_past.shape[0]
    nt = len(t_poly) - 1
    # v[m] = Δu_f(t + m) for m = −ndu … n2 (future part: free motion of 1/T).
    v: dict[int, Scalar] = {-(i + 1): du_past[i] for i in range(ndu)}
    for m in range(n2 + 1):
        terms = [-t_poly[i] * v[m - i] for i in range(1, nt + 1) if m - i in v]
        v[m] = _sum(terms)
    rows = []
    for j in range(n1, n2 + 1):
        Fj = F[j - 1]
        acc = [Fj[i] * y_past[i] for i in range(len(Fj))]
        # H_j = E_j B, degree (j − 1) + (nb − 1); index k multiplies Δu_f(t + j − 1 − d − k).
        for k in range(j + len(b) - 1):
            m = j - 1 - delay - k
            if m >= 0 and nt == 0:
                continue  # a future increment: its effect is in G, and 1/T has no free motion
            # m < 0: a past filtered increment; m ≥ 0: the free motion of 1/T (T ≠ 1 only).
            lo, hi = max(0, k - len(b) + 1), min(k, j - 1)
            h = _sum([e[l] * b[k - l] for l in range(lo, hi + 1)])
            acc.append(h * v[m])
        rows.append(_sum(acc))
    return cast(ca.SX, ca.vertcat(*rows))


def householder_lstsq(G: ca.SX, rhs: ca.SX, move_weight: float) -> ca.SX:
    """Solve ``min ‖G x − rhs‖² + λ‖x‖²`` by Householder QR of ``[G; √λ I]`` (paper eq. 41).

    Equivalent to ``x = (GᵀG + λI)⁻¹ Gᵀ rhs`` but with the conditioning of the stacked matrix
    (√cond(GᵀG + λI)) instead of that of the normal equations. The reflections are unrolled into
    the SX graph (no pivoting is needed: with λ > 0 the stacked matrix has full column rank; with
    λ = 0 G itself must have full column rank, else the result is non-finite).

    Parameters
    ----------
    G : casadi.SX, shape (m, nu)
    rhs : casadi.SX, shape (m, 1)
    move_weight : float
        λ ≥ 0.

    Returns
    -------
    x : casadi.SX, shape (nu, 1)
    """
    nu = G.shape[1]
    R = ca.vertcat(G, ca.sqrt(move_weight) * ca.SX.eye(nu)) if move_weight > 0 else G
    c = ca.vertcat(rhs, ca.SX(nu, 1)) if move_weight > 0 else rhs
    R = ca.densify(R)
    c = ca.densify(c)
    rows = R.shape[0]
    for k in range(nu):
        x = R[k:rows, k]
        normx = ca.sqrt(ca.sumsqr(x))
        sgn = ca.if_else(x[0] >= 0, 1.0, -1.0)
        alpha = -sgn * normx
        v = ca.vertcat(x[0] - alpha, x[1:])
        # vᵀv = 2‖x‖(‖x‖ + |x0|); H = I − 2vvᵀ/(vᵀv)
        beta = 2.0 / ca.sumsqr(v)
        sub = R[k:rows, k:nu]
        R[k:rows, k:nu] = sub - beta * ca.mtimes(v, ca.mtimes(v.T, sub))
        cs = c[k:rows]
        c[k:rows] = cs - beta * v * ca.dot(v, cs)
    # Back substitution R[:nu, :nu] x = c[:nu]
    xs: list[Scalar] = [0.0] * nu
    for i in reversed(range(nu)):
        s = c[i] - _sum([R[i, j] * xs[j] for j in range(i + 1, nu)])
        xs[i] = s / R[i, i]
    return cast(ca.SX, ca.vertcat(*xs))


def _sum(terms: Sequence[Scalar]) -> Scalar:
    """Sum of a list (0.0 when empty), without a leading ``0 +`` node."""
    if not terms:
        return 0.0
    acc = terms[0]
    for t in terms[1:]:
        acc = acc + t
    return acc
