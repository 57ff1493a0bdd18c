"""The GPC sample composed as CasADi Functions of θ (the stages live in their own modules).

Everything here is a function of a symbolic parameter vector ``θ = [a1 … a_na, b0 … b_(nb−1)]``
(``smampc.model`` conventions), so that one graph serves a fixed model, the adaptive loop
(a fresh θ every sample) and C code generation. Two compositions of the paper's steps:

:func:`gpc_graph` / :func:`build_gpc_graph` — the textbook law
    :func:`~smampc.gpc.diophantine.diophantine` (eqs. 29–31) →
    :func:`~smampc.gpc.prediction.step_coefficients` and
    :func:`~smampc.gpc.prediction.toeplitz_g` (G) →
    :func:`~smampc.gpc.prediction.free_response_expr` (f, eqs. 32–36, optional T filter) →
    :func:`~smampc.gpc.law.householder_lstsq` (eq. 41, the whole plan).
:func:`normal_law` / :func:`first_move_function` — the lean law (T = 1)
    :func:`~smampc.gpc.prediction.step_response` →
    :func:`~smampc.gpc.prediction.free_response_recursive` →
    :func:`~smampc.gpc.law.first_move_normal` (eq. 41, ``Δu(t)`` only).

The stage functions are also importable from this module, where they lived before
(``from smampc.gpc.graph import first_move_normal``); their homes are
:mod:`smampc.gpc.diophantine`, :mod:`smampc.gpc.prediction` and :mod:`smampc.gpc.law`.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
from numpy.typing import ArrayLike

from smampc.gpc.diophantine import atilde, diophantine
from smampc.gpc.law import first_move_normal, householder_lstsq
from smampc.gpc.prediction import (
    check_t_filter,
    free_response_expr,
    free_response_recursive,
    impulse_coefficients,
    step_coefficients,
    step_response,
    toeplitz_g,
)
from smampc.gpc.settings import GpcSettings

__all__ = [
    "GpcGraph",
    "atilde",
    "build_gpc_graph",
    "diophantine",
    "first_move_function",
    "first_move_normal",
    "free_response_expr",
    "free_response_recursive",
    "gpc_graph",
    "householder_lstsq",
    "impulse_coefficients",
    "normal_law",
    "step_coefficients",
    "step_response",
    "toeplitz_g",
]

Scalar = Any  # casadi.SX scalar or float


@dataclass(frozen=True, eq=False)
class GpcGraph:
    """The GPC graph for one design: CasADi symbols, expressions and Functions.

    Attributes
    ----------
    settings : GpcSettings
    law : casadi.Function
        ``law(theta, y_past, du_past, w) -> (du, plan, f, gain)``: the applied increment
        ``du`` (A, scalar), the whole plan ``Δũ`` (shape (nu, 1)), the free response f
        (shape (rows, 1)) and the gain row ``K`` (shape (1, rows)) with ``du = K (w − f)``.
    G : casadi.Function
        ``G(theta) -> G`` of shape (rows, nu).
    free_response : casadi.Function
        ``free_response(theta, y_past, du_past) -> f``.
    free_matrices : casadi.Function
        ``free_matrices(theta) -> (Fy, Fu)`` with ``f = Fy y_past + Fu du_past``.
    plan_matrix : casadi.Function
        ``plan_matrix(theta) -> Kp``, shape (nu, rows): ``plan = Kp (w − f)``, i.e.
        ``(GᵀG + λI)⁻¹Gᵀ`` (its first row is ``gain``).
    diophantine : casadi.Function
        ``diophantine(theta) -> (E, F)``: ``E`` shape (1, n2) holds ``e_0 … e_(n2−1)``
        (``E_j`` is its first j entries) and ``F`` shape (n2, n_f) row ``j − 1`` = ``F_j``.
    sym : dict
        The SX symbols (``theta``, ``y_past``, ``du_past``, ``w``) and expressions (``G``,
        ``f``, ``plan``, ``du``, ``gain``, ``Fy``, ``Fu``) for building further functions on
        the same graph (the QP data of :mod:`smampc.gpc.constrained`, code generation).
    """

    settings: GpcSettings
    law: Any
    G: Any
    free_response: Any
    free_matrices: Any
    plan_matrix: Any
    diophantine: Any
    sym: dict[str, Any]


def _split_theta(theta: Any, s: GpcSettings) -> tuple[list[Scalar], list[Scalar]]:
    """``θ → ([a1 … a_na], [b0 … b_(nb−1)])``."""
    return [theta[i] for i in range(s.na)], [theta[s.na + i] for i in range(s.nb)]


@functools.lru_cache(maxsize=32)
def build_gpc_graph(settings: GpcSettings) -> GpcGraph:
    """Build (once per distinct design; cached) the textbook GPC predictor and law.

    Diophantine (eqs. 29–31) → G → free response (eqs. 32–36) → Householder solve of eq. 41,
    as SX expressions of θ and the histories, and the Functions of :class:`GpcGraph`.

    Parameters
    ----------
    settings : GpcSettings
        The design (sizes, horizons, λ, T filter).

    Returns
    -------
    GpcGraph
    """
    s = settings
    theta = ca.SX.sym("theta", s.na + s.nb)
    y_past = ca.SX.sym("y_past", s.n_y_past)
    du_past = ca.SX.sym("du_past", s.n_du_past)
    w = ca.SX.sym("w", s.rows)
    a, b = _split_theta(theta, s)

    e, F = diophantine(atilde(a), s.t_filter, s.n2)
    G = toeplitz_g(step_coefficients(e, b, s.delay, s.n2), s.n1, s.n2, s.nu)
    f = free_response_expr(e, F, b, s.delay, s.t_filter, s.n1, s.n2, y_past, du_past)
    plan = householder_lstsq(G, w - f, s.move_weight)
    du = plan[0]
    gain = ca.jacobian(du, w)  # linear in w: depends on θ only
    Fy = ca.jacobian(f, y_past)
    Fu = ca.jacobian(f, du_past)
    Kp = ca.jacobian(plan, w)
    E = ca.horzcat(*[ca.SX(x) for x in e])
    Fm = ca.vertcat(*[ca.horzcat(*[ca.SX(x) for x in row]) for row in F])

    opts = {"cse": True}
    law = ca.Function("gpc_law", [theta, y_past, du_past, w], [du, plan, f, gain],
                      ["theta", "y_past", "du_past", "w"], ["du", "plan", "f", "gain"], opts)
    return GpcGraph(
        settings=s,
        law=law,
        G=ca.Function("gpc_G", [theta], [G], ["theta"], ["G"], opts),
        free_response=ca.Function("gpc_free_response", [theta, y_past, du_past], [f],
                                  ["theta", "y_past", "du_past"], ["f"], opts),
        free_matrices=ca.Function(
            "gpc_free_matrices", [theta], [Fy, Fu], ["theta"], ["Fy", "Fu"], opts
        ),
        plan_matrix=ca.Function("gpc_plan_matrix", [theta], [Kp], ["theta"], ["Kp"], opts),
        diophantine=ca.Function("gpc_diophantine", [theta], [E, Fm], ["theta"], ["E", "F"], opts),
        sym={"theta": theta, "y_past": y_past, "du_past": du_past, "w": w, "G": G, "f": f,
             "plan": plan, "du": du, "gain": gain, "Fy": Fy, "Fu": Fu},
    )


def gpc_graph(
    na: int,
    nb: int,
    delay: int,
    n1: int,
    n2: int,
    nu: int,
    move_weight: float,
    *,
    t_filter: ArrayLike | None = None,
) -> GpcGraph:
    """The GPC graph of a design given by its values (:func:`build_gpc_graph` on a GpcSettings).

    Parameters
    ----------
    na, nb, delay : int
        Model sizes (``smampc.model`` conventions; the paper: 5, 4, 3).
    n1, n2, nu : int
        Cost rows ``n1 … n2`` and control horizon (the paper: 4, 20, 7); capped at
        ``n2 ≤ N2_MAX = 100``, ``nu ≤ NU_MAX = 15`` (build time, see :class:`GpcSettings`).
    move_weight : float
        λ of eq. 41 (the paper: 0.25).
    t_filter : array_like, optional
        Monic, stable T polynomial (Clarke & Mohtadi). Off by default, as in the paper.

    Returns
    -------
    GpcGraph
        The Functions ``law``, ``G``, ``free_response``, ``free_matrices``, ``diophantine``
        and the underlying SX expressions (cached: the same object for the same design).

    Raises
    ------
    SettingsError
        If a value is out of range (see :class:`GpcSettings`).

    Examples
    --------
    >>> gr = gpc_graph(1, 2, 0, 1, 3, 3, 0.8)
    >>> out = gr.law(theta=[-0.8, 0.4, 0.6], y_past=[0, 0], du_past=[0], w=[1, 1, 1])
    >>> round(float(out["du"]), 4)
    0.5664
    """
    s = GpcSettings(na, nb, delay, n1, n2, nu, move_weight, check_t_filter(t_filter))
    return build_gpc_graph(s)


def normal_law(
    a: Sequence[Scalar],
    b: Sequence[Scalar],
    y_past: Any,
    du_past: Any,
    w_rows: Any,
    settings: GpcSettings,
) -> Scalar:
    """The lean law's ``Δu(t)`` (T = 1): step response → free response → normal equations.

    Parameters
    ----------
    a : sequence, length na
        ``a_1 … a_na`` (floats or SX).
    b : sequence, length nb
        ``b_0 … b_(nb−1)``.
    y_past : sequence or casadi.SX, length ≥ na + 1
        ``y(t), y(t−1), …`` newest first (output units).
    du_past : sequence or casadi.SX, length ≥ nb + d − 1
        ``Δu(t−1), …`` newest first (input units).
    w_rows : sequence or casadi.SX, length n2 − n1 + 1
        The reference ``r(t+n1) … r(t+n2)`` (output units).
    settings : GpcSettings
        The design (its ``t_filter`` is not used; λ must be > 0).

    Returns
    -------
    float or casadi.SX
        ``Δu(t)`` of eq. 41 (input units).
    """
    s = settings
    g = step_response(a, b, s.delay, s.n2)
    f = free_response_recursive(a, b, s.delay, s.n1, s.n2, y_past, du_past)
    rhs = [w_rows[r] - f[r] for r in range(s.rows)]
    return first_move_normal(g, s.n1, s.n2, s.nu, rhs, s.move_weight, delay=s.delay)


def first_move_function(
    na: int, nb: int, delay: int, n1: int, n2: int, nu: int, move_weight: float
) -> ca.Function:
    """The lean law as a CasADi Function ``(theta, y_past, du_past, w) -> du``.

    :func:`normal_law` on symbols (T = 1) — what the adaptive step computes with
    ``law_solver="normal"``; ``w`` holds ``r(t+n1) … r(t+n2)``. For tests and benchmarks.

    Parameters
    ----------
    na, nb, delay : int
        Model sizes.
    n1, n2, nu : int
        Cost rows and control horizon.
    move_weight : float
        λ > 0 of eq. 41.

    Returns
    -------
    casadi.Function
        ``gpc_first_move(theta, y_past[na + 1], du_past[nb + d − 1], w[n2 − n1 + 1]) -> du``.
    """
    s = GpcSettings(na, nb, delay, n1, n2, nu, move_weight)
    theta = ca.SX.sym("theta", na + nb)
    y_past = ca.SX.sym("y_past", na + 1)
    du_past = ca.SX.sym("du_past", nb + delay - 1)
    w = ca.SX.sym("w", s.rows)
    a, b = _split_theta(theta, s)
    du = normal_law(a, b, y_past, du_past, w, s)
    return ca.Function("gpc_first_move", [theta, y_past, du_past, w], [du],
                       ["theta", "y_past", "du_past", "w"], ["du"], {"cse": True})
