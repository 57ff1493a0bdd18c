"""The Diophantine recursion of GPC (paper eqs. 29–31, corrected): ``T = E_j Ã + q⁻ʲ F_j``.

The paper's recursion is garbled; the form implemented here is the one that satisfies the
identity ``1 = E_j Ã + q⁻ʲ F_j`` for every j, with ``Ã = A Δ = A(q⁻¹)(1 − q⁻¹)`` (monic,
degree na + 1):

``E_1 = 1``, ``F_1 = q(1 − Ã)``; ``E_(j+1) = E_j + f_(j,0) q⁻ʲ``,
``F_(j+1) = q(F_j − f_(j,0) Ã)``, i.e. ``f_(j+1,i) = f_(j,i+1) − f_(j,0) ã_(i+1)``.

It is the long division of T by Ã, and is written for a monic T polynomial (the optional
filter of Clarke & Mohtadi; the paper has T = C = 1). Every function works on Python floats
and on CasADi ``SX`` scalars alike (the coefficients are plain lists), so the same code is the
numeric recursion and the symbolic graph that becomes C.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

__all__ = ["atilde", "diophantine"]

Scalar = Any  # casadi.SX scalar or float


def atilde(a: Sequence[Scalar]) -> list[Scalar]:
    """Coefficients of ``Ã = A(q⁻¹)·(1 − q⁻¹)`` (the A of paper eqs. 29–31 times Δ).

    Parameters
    ----------
    a : sequence of float or casadi.SX, length na
        ``[a1 … a_na]``, the coefficients of the monic A after its leading 1.

    Returns
    -------
    list, length na + 2
        ``[1, ã_1, …, ã_(na+1)]``, ascending powers of q⁻¹ (``ã_i = a_i − a_(i−1)``).
    """
    full = [1.0, *a, 0.0]
    return [full[0]] + [full[i] - full[i - 1] for i in range(1, len(full))]


def diophantine(
    at: Sequence[Scalar], t_poly: Sequence[float], n: int
) -> tuple[list[Scalar], list[list[Scalar]]]:
    """E_j, F_j of ``T = E_j Ã + q⁻ʲ F_j`` for j = 1 … n (paper eqs. 29–31, corrected).

    Long division of T by Ã. With ``T = 1`` it is exactly the recursion of the module
    docstring: ``E_1 = 1``, ``F_1 = q(1 − Ã)``, ``E_(j+1) = E_j + f_(j,0) q⁻ʲ``,
    ``f_(j+1,i) = f_(j,i+1) − f_(j,0) ã_(i+1)``.

    Parameters
    ----------
    at : sequence of float or casadi.SX, length na + 2
        ``Ã = AΔ`` coefficients (monic; :func:`atilde`).
    t_poly : sequence of float, length nt + 1
        Monic T polynomial (``[1.0]`` for the paper's C = T = 1).
    n : int
        Largest j (the prediction horizon n2).

    Returns
    -------
    e : list, length n
        ``e_0 … e_(n−1)``; ``E_j`` is the prefix ``e[:j]`` (the E_j are nested).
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
