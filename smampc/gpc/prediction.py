"""The GPC predictor: step response and matrix G, and the free response f (paper eqs. 32–36).

With the Diophantine polynomials of :mod:`smampc.gpc.diophantine` the j-step predictor of the
CARIMA model ``A y(t) = B u(t−1−d) + T ξ(t)/Δ`` is (paper eqs. 32–36, corrected)

``ŷ(t+j) = F_j y(t) + E_j B Δu(t+j−1−d)``;

the part of ``E_j B`` that multiplies past increments goes into the free response f (the
prediction with all future Δu = 0), the rest into the step-response matrix G:

``ŷ = G Δũ + f``, ``G[j − n1, i] = g_(j−i)`` (zero when j − i < 1), shape
``(n2 − n1 + 1) × nu`` — not the paper's "N × N" — with ``g_k`` the step response of
``q⁻⁽ᵈ⁺¹⁾B/A``.

Two forms of each quantity, the same numbers:

* from the Diophantine polynomials — :func:`step_coefficients` (E·B), :func:`free_response_expr`
  (``F_j y + [E_j B Δu]_past``, with the optional T filter): the textbook route, which also
  yields E and F themselves (:class:`smampc.gpc.Gpc` exposes them);
* by running the model's difference equation — :func:`step_response`,
  :func:`free_response_recursive` (T = 1 only): a fraction of the operations and a shorter
  dependency chain, used by the adaptive step's default law.

T filter (Clarke & Mohtadi; off by default as in the paper): with a monic, stable T
(:func:`check_t_filter`) the predictor acts on the filtered histories ``y_f = y/T``,
``Δu_f = Δu/T`` (:func:`smampc.gpc.t_filter_history`).

Every function works on Python floats and on CasADi ``SX`` scalars (plain lists of
coefficients); a Python ``0.0`` is a structural zero that makes no graph node.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from smampc._lib.ops import chain_sum
from smampc._lib.validation import check_array
from smampc.exceptions import SettingsError

__all__ = [
    "check_t_filter",
    "free_response_expr",
    "free_response_recursive",
    "impulse_coefficients",
    "step_coefficients",
    "step_response",
    "toeplitz_g",
]

Scalar = Any  # casadi.SX scalar or float


# ---------------------------------------------------------------------------- T filter
def check_t_filter(t_filter: ArrayLike | None) -> tuple[float, ...]:
    """Validate a T polynomial: monic, finite, all roots strictly inside the unit circle.

    Parameters
    ----------
    t_filter : array_like or None
        ``[1, t_1, …, t_nt]`` in ascending powers of q⁻¹; None means no filter.

    Returns
    -------
    tuple of float
        The polynomial with trailing zeros removed; ``(1.0,)`` for None.

    Raises
    ------
    SettingsError
        If ``t_filter[0] != 1`` or a root of ``z^nt T(z⁻¹)`` has modulus ≥ 1.
    """
    if t_filter is None:
        return (1.0,)
    t = check_array("t_filter", t_filter, min_len=1)
    if t[0] != 1.0:
        raise SettingsError(
            f"t_filter[0]={t[0]!r}: the T polynomial must be monic (t_filter[0] == 1)")
    t = np.trim_zeros(t, "b")
    if t.size > 1:
        radius = float(np.max(np.abs(np.roots(t))))
        if radius >= 1.0:
            raise SettingsError(
                f"t_filter={t.tolist()!r} has a root of modulus {radius:g}; T must be stable "
                "(all roots of z^nt T(z⁻¹) inside the unit circle)"
            )
    return tuple(float(x) for x in t)


# ---------------------------------------------------------------------------- G
def impulse_coefficients(e: Sequence[Scalar], b: Sequence[Scalar], n: int) -> list[Scalar]:
    """First n coefficients ``c_k = Σ_l e_l b_(k−l)`` of ``E B`` (equal to those of B/Ã).

    Parameters
    ----------
    e : sequence, length ≥ n
        ``e_0 … e_(n−1)`` of the Diophantine E (:func:`smampc.gpc.diophantine.diophantine`).
    b : sequence, length nb
        ``b_0 … b_(nb−1)``.
    n : int
        Number of coefficients.

    Returns
    -------
    list, length n
        ``c_0 … c_(n−1)``.
    """
    out: list[Scalar] = []
    for k in range(n):
        terms = [e[l] * b[k - l] for l in range(max(0, k - len(b) + 1), min(k, len(e) - 1) + 1)]
        out.append(chain_sum(terms))
    return out


def step_coefficients(e: Sequence[Scalar], b: Sequence[Scalar], delay: int, n: int) -> list[Scalar]:
    """Step-response samples ``g_0 … g_n`` of ``q⁻⁽ᵈ⁺¹⁾ B / A`` from the Diophantine E.

    ``g_k = c_(k−1−d)`` with ``c`` the coefficients of ``E_n B`` (the series of ``B/Ã``), and
    ``g_k = 0`` for k ≤ d.

    Parameters
    ----------
    e : sequence, length ≥ n
        Diophantine ``e_0 … e_(n−1)``.
    b : sequence, length nb
        ``b_0 … b_(nb−1)``.
    delay : int
        Extra dead time d ≥ 0 (samples).
    n : int
        Largest k (the prediction horizon n2).

    Returns
    -------
    list, length n + 1
        ``g_0 … g_n`` (output units per input unit).
    """
    c = impulse_coefficients(e, b, n)
    return [0.0 if k - 1 - delay < 0 else c[k - 1 - delay] for k in range(n + 1)]


def step_response(a: Sequence[Scalar], b: Sequence[Scalar], delay: int, n: int) -> list[Scalar]:
    """Step-response samples ``g_0 … g_n`` of ``q⁻⁽ᵈ⁺¹⁾ B / A`` by the difference equation.

    ``g_k = Σ_(j ≤ k−1−d) b_j − Σ_i a_i g_(k−i)`` for ``k > d`` and ``g_k = 0`` (a Python
    ``0.0``, so no graph node) for ``k ≤ d`` — the same numbers as :func:`step_coefficients`
    from the Diophantine E. The sum adds the input term first and ``a_1 g_(k−1)`` last, so the
    chain from one sample to the next is one multiply and one add.

    Parameters
    ----------
    a : sequence, length na
        ``a_1 … a_na`` (monic A without its leading 1).
    b : sequence, length nb
        ``b_0 … b_(nb−1)``.
    delay : int
        Extra dead time d ≥ 0 (samples).
    n : int
        Largest k (the prediction horizon n2).

    Returns
    -------
    list, length n + 1
        ``g_0 … g_n`` (output units per input unit).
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


def toeplitz_g(g: Sequence[Scalar], n1: int, n2: int, nu: int) -> ca.SX:
    """The step-response matrix ``G[j − n1, i] = g_(j−i)`` (zero for j − i < 1).

    Parameters
    ----------
    g : sequence, length n2 + 1
        Step-response samples ``g_0 … g_n2``.
    n1, n2 : int
        First and last cost rows.
    nu : int
        Control horizon (columns).

    Returns
    -------
    casadi.SX, shape (n2 − n1 + 1, nu)
        G (the paper's "N × N lower-triangular" matrix, with its correct shape).
    """
    rows = n2 - n1 + 1
    G = ca.SX(rows, nu)
    for r in range(rows):
        j = n1 + r
        for i in range(nu):
            k = j - i
            if k >= 1:
                G[r, i] = g[k]
    return G


# ---------------------------------------------------------------------------- f
def _free_filtered_increments(
    t_poly: Sequence[float], n2: int, du_past: Any
) -> dict[int, Scalar]:
    """``Δu_f(t + m)`` for m = −ndu … n2: the past values, then the free motion of ``1/T``.

    The future filtered increments with future Δu = 0 obey ``Δu_f(t+m) = −Σ_(i≥1) t_i
    Δu_f(t+m−i)``; they vanish when T = 1.
    """
    ndu = du_past.shape[0]
    nt = len(t_poly) - 1
    v: dict[int, Scalar] = {-(i + 1): du_past[i] for i in range(ndu)}
    for m in range(n2 + 1):
        terms = [-t_poly[i] * v[m - i] for i in range(1, nt + 1) if m - i in v]
        v[m] = chain_sum(terms)
    return v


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
    """Free response ``f_j = F_j y(t) + [E_j B Δu(t+j−1−d)]_past``, j = n1 … n2 (eqs. 32–36).

    With a T polynomial, the inputs are the filtered histories ``y_f = y/T``, ``Δu_f = Δu/T``
    and the predictor is ``ŷ(t+j) = F_j y_f(t) + E_j B Δu_f(t+j−1−d)`` with
    ``T = E_j Ã + q⁻ʲ F_j``; the future filtered increments are those of the free motion
    (future Δu = 0), which vanish when T = 1.

    Parameters
    ----------
    e : sequence, length ≥ n2
        Diophantine ``e_0 … e_(n2−1)`` (:func:`smampc.gpc.diophantine.diophantine`).
    F : sequence of sequences, shape (n2, nf)
        ``F[j−1]`` = coefficients of ``F_j``.
    b : sequence, length nb
        ``b_0 … b_(nb−1)``.
    delay : int
        Extra dead time d ≥ 0 (samples).
    t_poly : sequence of float
        Monic T polynomial (``[1.0]``: no filter).
    n1, n2 : int
        First and last cost rows.
    y_past : casadi.SX, shape (ny, 1)
        ``y(t), y(t−1), …`` (newest first; filtered if T ≠ 1), output units.
    du_past : casadi.SX, shape (ndu, 1)
        ``Δu(t−1), Δu(t−2), …`` (newest first; filtered if T ≠ 1), input units.

    Returns
    -------
    casadi.SX, shape (n2 − n1 + 1, 1)
        ``f_(n1) … f_(n2)``, output units.
    """
    nt = len(t_poly) - 1
    v = _free_filtered_increments(t_poly, n2, du_past)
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
            h = chain_sum([e[l] * b[k - l] for l in range(lo, hi + 1)])
            acc.append(h * v[m])
        rows.append(chain_sum(acc))
    return cast(ca.SX, ca.vertcat(*rows))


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
    a : sequence, length na
        ``a_1 … a_na``.
    b : sequence, length nb
        ``b_0 … b_(nb−1)``.
    delay : int
        Extra dead time d ≥ 0 (samples).
    n1, n2 : int
        First and last cost rows.
    y_past : sequence or casadi.SX, length ≥ na + 1
        ``y(t), y(t−1), …`` (newest first), output units.
    du_past : sequence or casadi.SX, length ≥ nb + d − 1
        ``Δu(t−1), Δu(t−2), …`` (newest first), input units.

    Returns
    -------
    list, length n2 − n1 + 1
        ``f_(n1) … f_(n2)``, output units.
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
        acc: Scalar = chain_sum(terms)
        for i in range(na, 0, -1):
            term = a[i - 1] * dy[j - i]
            acc = -term if not terms and i == na else acc - term
        dy[j] = acc
        y = y + acc
        if j >= n1:
            out.append(y)
    return out
