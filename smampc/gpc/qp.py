"""Eq. 41's cost as a QP with current, slew and soft output limits: its data as CasADi Functions.

The cost ``J(Δũ) = ‖G Δũ + f − w‖² + λ‖Δũ‖²`` (:func:`smampc.gpc.law.qp_cost`) subject to,
over the control horizon i = 0 … nu − 1,

* ``u_min ≤ u(t+i) = u(t−1) + Σ_(k≤i) Δu(t+k) ≤ u_max`` (hard),
* ``|Δu(t+i)| ≤ du_max`` (hard, optional),
* ``y_lo − s_j ≤ ŷ(t+j) ≤ y_hi + s_j``, ``s_j ≥ 0`` (soft output band, optional).

:func:`build_qp` builds, on the graph of :func:`smampc.gpc.build_gpc_graph`, the Functions
``qp_matrices(theta) -> (Px, Ax)``, ``qp_vectors(theta, y_past, du_past, w, u_prev) -> (q, l,
u)`` and ``qp_data`` (all five), with fixed sparsity patterns (:class:`QpLayout`).
:class:`smampc.gpc.ConstrainedGpc` solves them with OSQP; the generated C of the current-limited
adaptive step uses the same data with an exact active-set solver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from smampc._lib.validation import check_range
from smampc.exceptions import SettingsError
from smampc.gpc.graph import GpcGraph
from smampc.gpc.law import qp_cost

__all__ = ["QpData", "QpLayout", "SoftOutputBand", "build_qp"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SoftOutputBand:
    """Soft output limits ``lower ≤ ŷ(t+j) ≤ upper`` over rows n1 … n2, enforced by slacks.

    Parameters
    ----------
    lower, upper : float
        Band in output units (mm); ``±inf`` for one-sided; ``lower ≤ upper``.
    weight : float
        Quadratic slack weight ρ > 0 (cost ``ρ Σ s_j²``, per output unit²).
    linear_weight : float
        Linear slack weight ≥ 0 (cost ``Σ linear_weight · s_j``); large enough makes the
        penalty exact (no violation when the band is reachable).
    """

    lower: float = -math.inf
    upper: float = math.inf
    weight: float = 1e3
    linear_weight: float = 0.0

    def __post_init__(self) -> None:
        for name in ("lower", "upper"):  # ±inf allowed (one-sided band)
            object.__setattr__(self, name, check_range(name, getattr(self, name), finite=False))
        if self.lower > self.upper:
            raise SettingsError(f"lower={self.lower:g} > upper={self.upper:g}: empty output band")
        if math.isinf(self.lower) and math.isinf(self.upper):
            raise SettingsError("lower and upper are both infinite: give at least one finite limit")
        object.__setattr__(
            self, "weight", check_range("weight", self.weight, 0.0, lo_open=True)
        )
        object.__setattr__(
            self, "linear_weight", check_range("linear_weight", self.linear_weight, 0.0)
        )


def _dense_upper_pattern(n: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(rows, cols) of the upper triangle of an n × n matrix in CSC order."""
    rows = [i for j in range(n) for i in range(j + 1)]
    cols = [j for j in range(n) for _ in range(j + 1)]
    return np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class QpLayout:
    """Fixed sparsity of the QP: variables z = [Δũ (nu); s (ns)] (or [c; d], see ``cumulative``).

    Attributes
    ----------
    nz, nc : int
        Number of variables and of constraint rows.
    p_rows, p_cols : ndarray of int64
        CSC pattern of P's upper triangle (the order of ``Px``).
    a_rows, a_cols : ndarray of int64
        CSC pattern of A (the order of ``Ax``).
    a_blocks : dict of slice
        Constraint rows of each kind (``current``, ``slew``, ``soft`` or ``band``).
    cumulative : bool
        The first nu variables are the cumulative increments c (Δũ = L⁻¹c), not Δũ.
    """

    nz: int
    nc: int
    p_rows: NDArray[np.int64]
    p_cols: NDArray[np.int64]
    a_rows: NDArray[np.int64]
    a_cols: NDArray[np.int64]
    a_blocks: dict[str, slice] = field(default_factory=dict)
    cumulative: bool = False

    def plan(self, z: FloatArray, nu: int) -> FloatArray:
        """The increments Δũ of a solution z.

        Parameters
        ----------
        z : ndarray, shape (nz,)
            A QP solution.
        nu : int
            Control horizon.

        Returns
        -------
        ndarray, shape (nu,)
            Δũ (A).
        """
        x = np.array(z[:nu], dtype=float)
        if self.cumulative:
            x[1:] = x[1:] - z[: nu - 1]
        return x


@dataclass(frozen=True, eq=False)
class QpData:
    """The QP of one design and limits: its layout and CasADi Functions.

    Attributes
    ----------
    layout : QpLayout
    matrices : casadi.Function
        ``qp_matrices(theta) -> (Px, Ax)`` (the nonzeros in the layout's patterns).
    vectors : casadi.Function
        ``qp_vectors(theta, y_past, du_past, w, u_prev) -> (q, l, u)``.
    data : casadi.Function
        ``qp_data(theta, y_past, du_past, w, u_prev) -> (Px, q, Ax, l, u)``.
    """

    layout: QpLayout
    matrices: Any
    vectors: Any
    data: Any


def build_qp(
    graph: GpcGraph, *, u_min: float, u_max: float, du_max: float | None = None,
    y_soft: SoftOutputBand | None = None,
) -> QpData:
    """The QP data of eq. 41's cost under the limits, on ``graph``'s expressions.

    With a soft band whose linear weight is 0 the QP is posed in variables whose constraints
    are all bounds (:func:`_band_qp`); otherwise with explicit slacks (:func:`_slack_qp`).

    Parameters
    ----------
    graph : GpcGraph
        The GPC graph (its ``G`` and ``f`` expressions).
    u_min, u_max : float
        Current limits (A).
    du_max : float, optional
        Slew limit per sample (A).
    y_soft : SoftOutputBand, optional
        Soft output band.

    Returns
    -------
    QpData
    """
    if y_soft is not None and y_soft.linear_weight == 0.0:
        return _band_qp(graph, u_min=u_min, u_max=u_max, du_max=du_max, y_soft=y_soft)
    return _slack_qp(graph, u_min=u_min, u_max=u_max, du_max=du_max, y_soft=y_soft)


def _slack_qp(
    graph: GpcGraph, *, u_min: float, u_max: float, du_max: float | None,
    y_soft: SoftOutputBand | None,
) -> QpData:
    """The QP in ``z = [Δũ; s]``: current limits as cumulative sums, slacks for the band.

    Eq. 41's cost (:func:`~smampc.gpc.law.qp_cost`) plus ``ρ Σ s_j² + ρ_lin Σ s_j``; rows:
    ``u_min ≤ u(t−1) + L Δũ ≤ u_max`` (L lower-triangular ones), ``|Δũ| ≤ du_max`` if set, and
    ``G Δũ − s ≤ y_hi − f``, ``G Δũ + s ≥ y_lo − f``, ``s ≥ 0`` with a band.
    """
    s = graph.settings
    sym = graph.sym
    nu, rows = s.nu, s.rows
    ns = rows if y_soft is not None else 0
    nz = nu + ns
    theta, y_past, du_past, w = sym["theta"], sym["y_past"], sym["du_past"], sym["w"]
    u_prev = ca.SX.sym("u_prev")
    G, f = sym["G"], sym["f"]
    inf = math.inf

    # Cost ½ zᵀPz + qᵀz with P = blockdiag(2(GᵀG + λI), 2ρI), q = [2Gᵀ(f − w); ρ_lin 1]
    Pm = ca.SX(nz, nz)
    P_u, q_u = qp_cost(G, f, w, s.move_weight)  # eq. 41's cost in the increments
    Pm[:nu, :nu] = P_u
    qv = [q_u]
    if ns:
        assert y_soft is not None
        Pm[nu:, nu:] = 2.0 * y_soft.weight * ca.SX.eye(ns)
        qv.append(y_soft.linear_weight * ca.SX.ones(ns))
    # Constraints: cumulative current, slew, soft output band
    blocks: dict[str, slice] = {}
    a_parts: list[ca.SX] = []
    lo: list[Any] = []
    hi: list[Any] = []
    n = 0
    L = ca.SX(np.tril(np.ones((nu, nu))))
    a_parts.append(ca.horzcat(L, ca.SX(nu, ns)))
    lo.append((u_min - u_prev) * ca.SX.ones(nu))
    hi.append((u_max - u_prev) * ca.SX.ones(nu))
    blocks["current"] = slice(n, n + nu)
    n += nu
    if du_max is not None:
        a_parts.append(ca.horzcat(ca.SX.eye(nu), ca.SX(nu, ns)))
        lo.append(-du_max * ca.SX.ones(nu))
        hi.append(du_max * ca.SX.ones(nu))
        blocks["slew"] = slice(n, n + nu)
        n += nu
    if ns:
        assert y_soft is not None
        eye = ca.SX.eye(ns)
        a_parts.append(ca.horzcat(G, -eye))  # G x − s ≤ y_hi − f
        lo.append(-inf * ca.SX.ones(rows))
        hi.append(y_soft.upper - f)
        a_parts.append(ca.horzcat(G, eye))  # G x + s ≥ y_lo − f
        lo.append(y_soft.lower - f)
        hi.append(inf * ca.SX.ones(rows))
        a_parts.append(ca.horzcat(ca.SX(ns, nu), eye))  # s ≥ 0
        lo.append(ca.SX.zeros(ns))
        hi.append(inf * ca.SX.ones(ns))
        blocks["soft"] = slice(n, n + 3 * rows)
        n += 3 * rows
    Am = ca.vertcat(*a_parts)
    # Fixed patterns: dense upper block of P and dense G blocks of A (values may be 0).
    p_rows, p_cols = _dense_upper_pattern(nu)
    p_rows = np.concatenate([p_rows, np.arange(nu, nz)])
    p_cols = np.concatenate([p_cols, np.arange(nu, nz)])
    mask = np.zeros((n, nz), dtype=bool)
    mask[blocks["current"], :nu] = np.tril(np.ones((nu, nu), dtype=bool))
    if "slew" in blocks:
        mask[blocks["slew"], :nu] = np.eye(nu, dtype=bool)
    if ns:
        base = blocks["soft"].start
        mask[base : base + 2 * rows, :nu] = True
        mask[base : base + 2 * rows, nu:] = np.vstack([np.eye(ns), np.eye(ns)]).astype(bool)
        mask[base + 2 * rows :, nu:] = np.eye(ns, dtype=bool)
    a_cols, a_rows = np.nonzero(mask.T)  # column-major (CSC) order
    Px = ca.vertcat(*[Pm[int(i), int(j)] for i, j in zip(p_rows, p_cols, strict=True)])
    Ax = ca.vertcat(*[Am[int(i), int(j)] for i, j in zip(a_rows, a_cols, strict=True)])
    opts = {"cse": True}
    qp_matrices = ca.Function(
        "cgpc_qp_matrices", [theta], [Px, Ax], ["theta"], ["Px", "Ax"], opts
    )
    qp_vectors = ca.Function(
        "cgpc_qp_vectors",
        [theta, y_past, du_past, w, u_prev],
        [ca.vertcat(*qv), ca.vertcat(*lo), ca.vertcat(*hi)],
        ["theta", "y_past", "du_past", "w", "u_prev"],
        ["q", "l", "u"],
        opts,
    )
    qp_data = ca.Function(
        "cgpc_qp_data",
        [theta, y_past, du_past, w, u_prev],
        [Px, ca.vertcat(*qv), Ax, ca.vertcat(*lo), ca.vertcat(*hi)],
        ["theta", "y_past", "du_past", "w", "u_prev"],
        ["Px", "q", "Ax", "l", "u"],
        opts,
    )
    layout = QpLayout(nz, n, p_rows, p_cols, a_rows.astype(np.int64),
                      a_cols.astype(np.int64), blocks)
    return QpData(layout, qp_matrices, qp_vectors, qp_data)


def _band_qp(
    graph: GpcGraph, *, u_min: float, u_max: float, du_max: float | None,
    y_soft: SoftOutputBand | None,
) -> QpData:
    """The QP with a quadratic soft output band, in variables whose constraints are bounds.

    ``z = [c; d]``: ``c_i = Σ_(k≤i) Δu(t+k)`` (the current relative to ``u(t−1)``, so the
    current limits are bounds on c; ``Δũ = L⁻¹c``) and ``d_j ∈ [y_lo − f_j, y_hi − f_j]``,
    the nearest point of the band to the prediction, relative to the free response. The
    slack penalty ``ρ Σ s_j²`` with ``s_j = dist(ŷ_j, band)`` is
    ``min over d ρ ‖G Δũ − d‖²``, so the cost

    ``‖G L⁻¹c + f − w‖² + λ‖L⁻¹c‖² + ρ‖G L⁻¹c − d‖²``

    over the box is the same QP as the slack form's (same minimiser Δũ), without its
    ``3·rows`` coupled, degenerate rows: OSQP needed up to its 4 000-iteration cap (and
    the fallback) on cold solves with a 1 mm band at the default ρ = 1e3; here a few
    hundred at most (the test compares with an exact bounded least-squares solution; the
    counts are in the README). The slew limit, if any, is the rows ``L⁻¹c``. A
    linear slack weight needs the slacks themselves: that case keeps the slack form.
    """
    s = graph.settings
    sym = graph.sym
    assert y_soft is not None
    nu, rows = s.nu, s.rows
    nz = nu + rows
    theta, y_past, du_past, w = sym["theta"], sym["y_past"], sym["du_past"], sym["w"]
    u_prev = ca.SX.sym("u_prev")
    G, f = sym["G"], sym["f"]
    lam, rho = s.move_weight, y_soft.weight
    inf = math.inf
    Li = ca.SX(np.eye(nu) - np.eye(nu, k=-1))  # L⁻¹: Δũ = L⁻¹ c
    GL = ca.mtimes(G, Li)
    # ½ zᵀPz + qᵀz, P = 2[(1+ρ)(GL)ᵀGL + λ L⁻ᵀL⁻¹, −ρ(GL)ᵀ; −ρ GL, ρI], q = [2(GL)ᵀ(f−w); 0]
    Pm = ca.SX(nz, nz)
    Pm[:nu, :nu] = 2.0 * ((1.0 + rho) * ca.mtimes(GL.T, GL) + lam * ca.mtimes(Li.T, Li))
    Pm[:nu, nu:] = -2.0 * rho * GL.T
    Pm[nu:, nu:] = 2.0 * rho * ca.SX.eye(rows)
    qv = ca.vertcat(2.0 * ca.mtimes(GL.T, f - w), ca.SX.zeros(rows))
    blocks: dict[str, slice] = {}
    a_parts: list[ca.SX] = [ca.horzcat(ca.SX.eye(nu), ca.SX(nu, rows))]
    lo: list[Any] = [(u_min - u_prev) * ca.SX.ones(nu)]
    hi: list[Any] = [(u_max - u_prev) * ca.SX.ones(nu)]
    blocks["current"] = slice(0, nu)
    n = nu
    if du_max is not None:
        a_parts.append(ca.horzcat(Li, ca.SX(nu, rows)))
        lo.append(-du_max * ca.SX.ones(nu))
        hi.append(du_max * ca.SX.ones(nu))
        blocks["slew"] = slice(n, n + nu)
        n += nu
    a_parts.append(ca.horzcat(ca.SX(rows, nu), ca.SX.eye(rows)))
    ones = ca.SX.ones(rows)
    lo.append(y_soft.lower - f if math.isfinite(y_soft.lower) else -inf * ones)
    hi.append(y_soft.upper - f if math.isfinite(y_soft.upper) else inf * ones)
    blocks["band"] = slice(n, n + rows)
    n += rows
    Am = ca.vertcat(*a_parts)
    # fixed patterns: P's dense upper c-block, the dense c–d coupling and d's diagonal
    pr, pc = _dense_upper_pattern(nu)
    p_rows = np.concatenate([pr] + [np.r_[np.arange(nu), j] for j in range(nu, nz)])
    p_cols = np.concatenate([pc] + [np.full(nu + 1, j) for j in range(nu, nz)])
    mask = np.zeros((n, nz), dtype=bool)
    mask[blocks["current"], :nu] = np.eye(nu, dtype=bool)
    if "slew" in blocks:
        mask[blocks["slew"], :nu] = (np.eye(nu) - np.eye(nu, k=-1)) != 0
    mask[blocks["band"], nu:] = np.eye(rows, dtype=bool)
    a_cols, a_rows = np.nonzero(mask.T)  # column-major (CSC) order
    Px = ca.vertcat(*[Pm[int(i), int(j)] for i, j in zip(p_rows, p_cols, strict=True)])
    Ax = ca.vertcat(*[Am[int(i), int(j)] for i, j in zip(a_rows, a_cols, strict=True)])
    opts = {"cse": True}
    args = [theta, y_past, du_past, w, u_prev]
    names = ["theta", "y_past", "du_past", "w", "u_prev"]
    qp_matrices = ca.Function("cgpc_qp_matrices", [theta], [Px, Ax], ["theta"],
                              ["Px", "Ax"], opts)
    qp_vectors = ca.Function("cgpc_qp_vectors", args,
                             [qv, ca.vertcat(*lo), ca.vertcat(*hi)], names,
                             ["q", "l", "u"], opts)
    qp_data = ca.Function("cgpc_qp_data", args,
                          [Px, qv, Ax, ca.vertcat(*lo), ca.vertcat(*hi)], names,
                          ["Px", "q", "Ax", "l", "u"], opts)
    layout = QpLayout(nz, n, p_rows.astype(np.int64), p_cols.astype(np.int64),
                      a_rows.astype(np.int64), a_cols.astype(np.int64), blocks,
                      cumulative=True)
    return QpData(layout, qp_matrices, qp_vectors, qp_data)
