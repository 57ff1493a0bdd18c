"""Symbolic (CasADi SX) construction of the GPC predictor and law — private builder.

Everything here is a function of a symbolic parameter vector ``θ = [a1 … a_na, b0 … b_(nb−1)]``
(``smampc.model`` conventions), so that one graph serves a fixed model, the adaptive loop
(a fresh θ every sample) and C code generation. The public entry point is
:func:`smampc.gpc.gpc_graph`; this module holds the pieces:

* :func:`diophantine` — the corrected recursion of paper eqs. 29–31,
  generalised to a T polynomial (Clarke & Mohtadi): ``T = E_j Ã + q⁻ʲ F_j``, ``Ã = AΔ``;
* :func:`step_coefficients` — the step response ``g_k`` of ``q⁻ᵈ B/(AΔ)`` (the entries of G);
* :func:`free_response_expr` — the free response f (eqs. 32–36, future Δu = 0);
* :func:`householder_lstsq` — the regularised least squares of eq. 41 solved by Householder QR
  of the stacked matrix ``[G; √λ I]`` (never ``casadi.solve``);

and the lean forms the adaptive step uses by default (same quantities, fewer operations and a
shorter dependency chain; checked against the ones above in ``tests/test_gpc_lean.py``):

* :func:`step_response` — ``g_k`` by running the model's difference equation on a unit step;
* :func:`free_response_recursive` — f by running the incremental model ``A Δy = B Δu`` forward
  with future ``Δu = 0`` (T = 1 only);
* :func:`first_move_normal` — only ``Δu(t)`` of eq. 41, from the normal equations
  ``(GᵀG + λI) x = Gᵀ(w − f)``: ``GᵀG`` by the shift structure of the Toeplitz G, then a
  reverse-order symmetric elimination (UDUᵀ) that leaves ``x_0`` last.

The functions work on plain Python lists of scalars (``casadi.SX`` or ``float``), so the same
code can be exercised numerically.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import casadi as ca

from smampc._lib.ops import recip

__all__ = [
    "atilde",
    "diophantine",
    "first_move_function",
    "first_move_normal",
    "free_response_expr",
    "free_response_recursive",
    "householder_lstsq",
    "step_coefficients",
    "step_response",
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
    the conventions (docs: Concepts): ``E_1 = 1``, ``F_1 = q(1 − Ã)``,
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


def step_response(a: Sequence[Scalar], b: Sequence[Scalar], delay: int, n: int) -> list[Scalar]:
    """Step-response samples ``g_0 … g_n`` of ``q⁻⁽ᵈ⁺¹⁾ B / A`` by the difference equation.

    ``g_k = Σ_(j ≤ k−1−d) b_j − Σ_i a_i g_(k−i)`` for ``k > d`` and ``g_k = 0`` (a Python
    ``0.0``, so no graph node) for ``k ≤ d`` — the same numbers as :func:`step_coefficients`
    from the Diophantine E. The sum adds the input term first and ``a_1 g_(k−1)`` last, so the
    chain from one sample to the next is one multiply and one add.
    """
    bc: list[Scalar] = []
    acc_b: Scalar = 0.0
    for bj in b:
        acc_b = bj if isinstance(acc_b, float) and acc_b == 0.0 else acc_b + bj
        bc.append(acc_b)
    g: list[Scalar] = [0.0] * (n + 1)
    for k in range(delay + 1, n + 1):
        acc = bc[min(k - 1 - delay, len(b) - 1)]
        for i in range(len(a), 0, -1):
            if k - i > delay:
                acc = acc - a[i - 1] * g[k - i]
        g[k] = acc
    return g


def free_response_recursive(
    a: Sequence[Scalar],
    b: Sequence[Scalar],
    delay: int,
    n1: int,
    n2: int,
    y_past: Any,
    du_past: Any,
) -> list[Scalar]:
    """Free response ``f_j``, j = n1 … n2, by running ``A Δy = q⁻⁽ᵈ⁺¹⁾B Δu`` forward (T = 1).

    ``Δŷ(t+j) = Σ_k b_k Δu(t+j−1−d−k) − Σ_i a_i Δŷ(t+j−i)`` with ``Δu(t+m) = 0`` for m ≥ 0
    and ``ŷ(t+j) = ŷ(t+j−1) + Δŷ(t+j)``: the same numbers as :func:`free_response_expr`
    (``F_j y(t) + H_j Δu_past``, eqs. 32–36) at a fraction of the operations.

    Parameters
    ----------
    y_past : sequence or casadi.SX, length ≥ na + 1
        ``y(t), y(t−1), …`` (newest first).
    du_past : sequence or casadi.SX, length ≥ nb + d − 1
        ``Δu(t−1), Δu(t−2), …`` (newest first).
    """
    na, nb = len(a), len(b)
    dy: dict[int, Scalar] = {-i: y_past[i] - y_past[i + 1] for i in range(na)}
    y: Scalar = y_past[0]
    out: list[Scalar] = []
    for j in range(1, n2 + 1):
        terms: list[Scalar] = []
        for k in range(nb - 1, -1, -1):
            m = j - 1 - delay - k
            if m < 0:
                terms.append(b[k] * du_past[-m - 1])
        acc: Scalar = _sum(terms)
        for i in range(na, 0, -1):
            term = a[i - 1] * dy[j - i]
            acc = -term if not terms and i == na else acc - term
        dy[j] = acc
        y = y + acc
        if j >= n1:
            out.append(y)
    return out


def first_move_normal(
    g: Sequence[Scalar],
    n1: int,
    n2: int,
    nu: int,
    rhs: Sequence[Scalar],
    move_weight: float,
    *,
    delay: int,
) -> Scalar:
    """``Δu(t)``, the first entry of ``(GᵀG + λI)⁻¹ Gᵀ rhs`` (eq. 41), by the normal equations.

    ``G[r, i] = g_(n1+r−i)`` is Toeplitz, so ``H = GᵀG`` needs only its last column as sums;
    the rest follows from ``H_(i,k) = H_(i+1,k+1) − g_(n1−1−i) g_(n1−1−k) + g_(n2−i) g_(n2−k)``
    (the subtracted product vanishes when ``n1 ≤ d + 1``: then only positive terms are added).
    The variables ``x_(nu−1) … x_1`` are then eliminated in turn (UDUᵀ order:
    ``l_i = H_ij/H_jj``, ``H_ik −= l_i H_kj``), each pivot inverted once, leaving
    ``x_0 = c_0 / H'_00``.

    With ``λ > 0`` every pivot is ≥ λ (a Schur complement of the SPD matrix ``GᵀG + λI``), so no
    division can fail. The price of the normal equations is accuracy: the relative error is of
    order ``ε · cond(GᵀG + λI) ≤ ε (1 + ‖G‖²/λ)`` instead of Householder's ``ε·√cond``
    (``householder_lstsq``) — about 1e-13 on the paper's tuning and the identified wire models.

    Parameters
    ----------
    g : sequence
        ``g_0 … g_(n2)`` (:func:`step_response`); ``g_k`` for ``k ≤ delay`` must be 0.
    rhs : sequence, length n2 − n1 + 1
        ``w − f``.
    move_weight : float
        λ > 0.
    delay : int
        The model's d (entries ``g_k``, ``k ≤ d``, are structural zeros).
    """
    if not move_weight > 0.0:
        raise ValueError(f"move_weight={move_weight!r} is outside the allowed range (0, inf)")
    rows = n2 - n1 + 1

    def gg(k: int) -> Scalar:
        return 0.0 if k <= delay or k > n2 else g[k]

    def mul(x: Scalar, y: Scalar) -> Scalar:
        if _is_zero(x) or _is_zero(y):
            return 0.0
        return x * y

    # last column of GᵀG as sums (the shortest: n2 − n1 + 1 − (nu − 1) terms each, ordered by
    # row so that g_k enters as the recursion produces it), the rest along the diagonals by
    # H_(i,k) = H_(i+1,k+1) − g_(n1−1−i) g_(n1−1−k) + g_(n2−i) g_(n2−k)
    H: list[list[Scalar]] = [[0.0] * nu for _ in range(nu)]
    last = nu - 1
    for i in range(nu):
        H[i][last] = _sum([t for t in (mul(gg(n1 + r - i), gg(n1 + r - last))
                                       for r in range(rows)) if not _is_zero(t)])
    for k in range(last - 1, -1, -1):
        for i in range(k, -1, -1):
            sub = mul(gg(n1 - 1 - i), gg(n1 - 1 - k))
            add = mul(gg(n2 - i), gg(n2 - k))
            h = H[i + 1][k + 1]
            if not _is_zero(sub):
                h = h - sub
            if not _is_zero(add):
                h = h + add
            H[i][k] = h
    for i in range(nu):
        H[i][i] = H[i][i] + move_weight
    c = [
        _sum([t for t in (mul(gg(n1 + r - i), rhs[r]) for r in range(rows)) if not _is_zero(t)])
        for i in range(nu)
    ]
    # reverse elimination: x_(nu−1) … x_1; the products are formed beside the one reciprocal
    for j in range(nu - 1, 0, -1):
        rj = recip(H[j][j])
        lj = [H[i][j] * rj for i in range(j)]  # column j of the unit factor
        for i in range(j):
            for k in range(i, j):
                H[i][k] = H[i][k] - lj[i] * H[k][j]
            c[i] = c[i] - lj[i] * c[j]
    return c[0] / H[0][0]


def first_move_function(
    na: int, nb: int, delay: int, n1: int, n2: int, nu: int, move_weight: float
) -> ca.Function:
    """The lean law as a CasADi Function ``(theta, y_past, du_past, w) -> du``.

    :func:`step_response`, :func:`free_response_recursive` and :func:`first_move_normal`
    composed (T = 1) — what the adaptive step computes with ``law_solver="normal"``; ``w``
    holds ``r(t+n1) … r(t+n2)``. For tests and benchmarks.
    """
    theta = ca.SX.sym("theta", na + nb)
    y_past = ca.SX.sym("y_past", na + 1)
    n_dup = nb + delay - 1
    du_past = ca.SX.sym("du_past", n_dup)
    w = ca.SX.sym("w", n2 - n1 + 1)
    a = [theta[i] for i in range(na)]
    b = [theta[na + i] for i in range(nb)]
    g = step_response(a, b, delay, n2)
    f = free_response_recursive(a, b, delay, n1, n2, y_past, du_past)
    rhs = [w[r] - f[r] for r in range(n2 - n1 + 1)]
    du = first_move_normal(g, n1, n2, nu, rhs, move_weight, delay=delay)
    return ca.Function(
        "gpc_first_move",
        [theta, y_past, du_past, w],
        [du],
        ["theta", "y_past", "du_past", "w"],
        ["du"],
        {"cse": True},
    )


def _is_zero(x: Scalar) -> bool:
    return isinstance(x, float) and x == 0.0


def _sum(terms: Sequence[Scalar]) -> Scalar:
    """Sum of a list (0.0 when empty), without a leading ``0 +`` node."""
    if not terms:
        return 0.0
    acc = terms[0]
    for t in terms[1:]:
        acc = acc + t
    return acc
