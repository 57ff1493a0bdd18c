"""The GPC law (paper eq. 41) and the applied command ``u(t) = u(t−1) + Δu(t)``.

Eq. 41 minimises ``J(Δũ) = ‖G Δũ + f − w‖² + λ‖Δũ‖²`` over the nu future increments:

``Δũ = (GᵀG + λI)⁻¹ Gᵀ (w − f)``,

of which only the first element ``Δu(t)`` is applied, as ``u(t) = u(t−1) + Δu(t)``
(:func:`apply_increment`; the paper's summary writes ``u_i = u_(i−1) − Δu_i``, an erratum).

Solvers of eq. 41, side by side
-------------------------------
The same minimiser is computed four ways; each exists for a reason:

:func:`householder_lstsq`
    Householder QR of the stacked matrix ``[G; √λ I]``, unrolled into the CasADi graph. The
    accurate form: its error grows with ``√cond(GᵀG + λI)``, and it returns the whole plan
    Δũ (and, by differentiation of the graph, the gain row and the plan matrix). It is the law
    of :func:`smampc.gpc.gpc_graph` (:class:`smampc.gpc.Gpc`, the QP's closed-form fallback)
    and of the adaptive step with ``law_solver="householder"``.
:func:`first_move_normal`
    Only ``Δu(t)``, from the normal equations ``(GᵀG + λI) x = Gᵀ(w − f)``: ``GᵀG`` by the
    shift structure of the Toeplitz G, then a reverse-order symmetric elimination. The lean
    form — a fraction of the operations and a short dependency chain, which is what a
    microcontroller sample pays for — used by the adaptive step by default
    (``law_solver="normal"``; composed in :func:`smampc.gpc.graph.first_move_function`). Its
    error grows with ``cond(GᵀG + λI)`` instead of the square root; λ > 0 is required.
:func:`qp_cost` with :class:`smampc.gpc.ConstrainedGpc`
    The same cost as a QP in Δũ, so that current (and slew, soft output) limits can be added;
    solved by OSQP in Python. With no constraint active its solution is eq. 41's. It is the
    reference for the current-limited law.
the generated C's active-set solver
    The current-limited law in C (``smampc_box_qp`` in the C templates of
    :mod:`smampc.codegen`, set up by ``smampc.codegen`` from the same QP data): the QP
    rewritten in the absolute currents is a box-constrained one, solved exactly by a primal
    active-set method with a fixed iteration cap, instead of OSQP's ε-accurate iterate.

Every function here works on Python floats and on CasADi ``SX`` scalars, except
:func:`householder_lstsq` and :func:`qp_cost`, which take ``SX`` matrices.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import casadi as ca

from smampc._lib.ops import chain_sum, is_structural_zero, recip
from smampc.exceptions import SettingsError

__all__ = ["apply_increment", "first_move_normal", "householder_lstsq", "qp_cost"]

Scalar = Any  # casadi.SX scalar or float


# ---------------------------------------------------------------------------- the erratum
def apply_increment(u_prev: Scalar, du: Scalar) -> Scalar:
    """The applied command ``u(t) = u(t−1) + Δu(t)`` (the paper's summary has a minus: erratum).

    The law is posed in increments (the CARIMA model's Δ gives integral action); the command
    is the previous *applied* command plus the law's first increment.

    Parameters
    ----------
    u_prev : float or casadi.SX
        ``u(t−1)``, the command applied at the previous sample (A).
    du : float or casadi.SX
        ``Δu(t)``, the first element of eq. 41's plan (A).

    Returns
    -------
    float or casadi.SX
        ``u(t)`` (A), before any clipping to the drive's limits.
    """
    return u_prev + du


# ---------------------------------------------------------------------------- Householder
def householder_lstsq(G: ca.SX, rhs: ca.SX, move_weight: float) -> ca.SX:
    """Solve ``min ‖G x − rhs‖² + λ‖x‖²`` by Householder QR of ``[G; √λ I]`` (paper eq. 41).

    Equivalent to ``x = (GᵀG + λI)⁻¹ Gᵀ rhs`` but with the conditioning of the stacked matrix
    (√cond(GᵀG + λI)) instead of that of the normal equations. The reflections are unrolled into
    the SX graph (no pivoting is needed: with λ > 0 the stacked matrix has full column rank; with
    λ = 0 G itself must have full column rank, else the result is non-finite).

    Parameters
    ----------
    G : casadi.SX, shape (m, nu)
        Step-response matrix (:func:`smampc.gpc.prediction.toeplitz_g`).
    rhs : casadi.SX, shape (m, 1)
        ``w − f`` (output units).
    move_weight : float
        λ ≥ 0 (input units⁻², relative to the tracking term).

    Returns
    -------
    casadi.SX, shape (nu, 1)
        The plan ``Δũ`` (input units).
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
        s = c[i] - chain_sum([R[i, j] * xs[j] for j in range(i + 1, nu)])
        xs[i] = s / R[i, i]
    return cast(ca.SX, ca.vertcat(*xs))


# ---------------------------------------------------------------------------- normal equations
def _mul(x: Scalar, y: Scalar) -> Scalar:
    """``x · y``, or a structural 0.0 (no node) when either factor is one."""
    if is_structural_zero(x) or is_structural_zero(y):
        return 0.0
    return x * y


def _toeplitz_gram(
    gg: Any, n1: int, n2: int, nu: int
) -> list[list[Scalar]]:
    """``H = GᵀG`` (upper triangle) from the step response, by the Toeplitz shift structure.

    The last column as sums (the shortest: ``n2 − n1 + 1 − (nu − 1)`` terms each, ordered by
    row so that ``g_k`` enters as the recursion produces it), the rest along the diagonals by
    ``H_(i,k) = H_(i+1,k+1) − g_(n1−1−i) g_(n1−1−k) + g_(n2−i) g_(n2−k)`` (the subtracted
    product vanishes when ``n1 ≤ d + 1``: then only positive terms are added).
    ``gg(k)`` is ``g_k`` with the structural zeros (k ≤ d, k > n2) as Python 0.0.
    """
    rows = n2 - n1 + 1
    H: list[list[Scalar]] = [[0.0] * nu for _ in range(nu)]
    last = nu - 1
    for i in range(nu):
        prods = (_mul(gg(n1 + r - i), gg(n1 + r - last)) for r in range(rows))
        H[i][last] = chain_sum([t for t in prods if not is_structural_zero(t)])
    for k in range(last - 1, -1, -1):
        for i in range(k, -1, -1):
            sub = _mul(gg(n1 - 1 - i), gg(n1 - 1 - k))
            add = _mul(gg(n2 - i), gg(n2 - k))
            h = H[i + 1][k + 1]
            if not is_structural_zero(sub):
                h = h - sub
            if not is_structural_zero(add):
                h = h + add
            H[i][k] = h
    return H


def _toeplitz_gradient(
    gg: Any, n1: int, n2: int, nu: int, rhs: Sequence[Scalar]
) -> list[Scalar]:
    """``c = Gᵀ rhs`` with ``G[r, i] = g_(n1+r−i)`` (structural zeros skipped)."""
    rows = n2 - n1 + 1
    out = []
    for i in range(nu):
        prods = (_mul(gg(n1 + r - i), rhs[r]) for r in range(rows))
        out.append(chain_sum([t for t in prods if not is_structural_zero(t)]))
    return out


def _first_of_solution(H: list[list[Scalar]], c: list[Scalar]) -> Scalar:
    """``x_0`` of ``H x = c`` (H symmetric positive definite, upper triangle given).

    Eliminates ``x_(nu−1) … x_1`` in turn (UDUᵀ order: ``l_i = H_ij/H_jj``,
    ``H_ik −= l_i H_kj``, ``c_i −= l_i c_j``), each pivot inverted once and the products formed
    beside that one reciprocal, leaving ``x_0 = c_0 / H'_00``. H and c are overwritten.
    """
    nu = len(c)
    for j in range(nu - 1, 0, -1):
        rj = recip(H[j][j])
        lj = [H[i][j] * rj for i in range(j)]  # column j of the unit factor
        for i in range(j):
            for k in range(i, j):
                H[i][k] = H[i][k] - lj[i] * H[k][j]
            c[i] = c[i] - lj[i] * c[j]
    return c[0] / H[0][0]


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

    Three stages: ``H = GᵀG`` by the shift structure of the Toeplitz G (only its last column
    as sums), ``H += λI`` and ``c = Gᵀ rhs``; then the reverse elimination of
    ``x_(nu−1) … x_1`` leaves ``x_0``.

    With ``λ > 0`` every pivot is ≥ λ (a Schur complement of the SPD matrix ``GᵀG + λI``), so no
    division can fail. The price of the normal equations is accuracy: the relative error is of
    order ``ε · cond(GᵀG + λI) ≤ ε (1 + ‖G‖²/λ)`` instead of Householder's ``ε·√cond``
    (:func:`householder_lstsq`).

    Parameters
    ----------
    g : sequence, length ≥ n2 + 1
        ``g_0 … g_(n2)`` (:func:`smampc.gpc.prediction.step_response`); ``g_k`` for
        ``k ≤ delay`` must be 0.
    n1, n2 : int
        First and last cost rows.
    nu : int
        Control horizon.
    rhs : sequence, length n2 − n1 + 1
        ``w − f`` (output units).
    move_weight : float
        λ > 0.
    delay : int
        The model's d (entries ``g_k``, ``k ≤ d``, are structural zeros).

    Returns
    -------
    float or casadi.SX
        ``Δu(t)`` (input units).

    Raises
    ------
    SettingsError
        If ``move_weight`` is not > 0.
    """
    if not move_weight > 0.0:
        raise SettingsError(
            f"move_weight={move_weight!r} is outside the allowed range (0, inf)")

    def gg(k: int) -> Scalar:
        return 0.0 if k <= delay or k > n2 else g[k]

    H = _toeplitz_gram(gg, n1, n2, nu)
    for i in range(nu):
        H[i][i] = H[i][i] + move_weight
    c = _toeplitz_gradient(gg, n1, n2, nu, rhs)
    return _first_of_solution(H, c)


# ---------------------------------------------------------------------------- QP form
def qp_cost(G: ca.SX, f: ca.SX, w: ca.SX, move_weight: float) -> tuple[ca.SX, ca.SX]:
    """Eq. 41's cost as the QP ``½ Δũᵀ P Δũ + qᵀ Δũ`` (plus a constant).

    ``‖G Δũ + f − w‖² + λ‖Δũ‖² = Δũᵀ(GᵀG + λI)Δũ + 2(f − w)ᵀG Δũ + const``, so
    ``P = 2(GᵀG + λI)`` and ``q = 2Gᵀ(f − w)``; its unconstrained minimiser is eq. 41's plan.
    :class:`smampc.gpc.ConstrainedGpc` adds the current (and slew, soft output) limits.

    Parameters
    ----------
    G : casadi.SX, shape (m, nu)
        Step-response matrix.
    f : casadi.SX, shape (m, 1)
        Free response (output units).
    w : casadi.SX, shape (m, 1)
        Reference over the cost rows (output units).
    move_weight : float
        λ ≥ 0.

    Returns
    -------
    P : casadi.SX, shape (nu, nu)
    q : casadi.SX, shape (nu, 1)
    """
    nu = G.shape[1]
    P = 2.0 * (ca.mtimes(G.T, G) + move_weight * ca.SX.eye(nu))
    q = 2.0 * ca.mtimes(G.T, f - w)
    return P, q
