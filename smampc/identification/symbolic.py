"""The Bierman UD update with its safety nets as one CasADi ``Function``.

:func:`ud_update_function` builds, for given sizes and options, the SX function

``(theta, U, D, phi, y) -> (theta_next, U_next, D_next, e, flags)``

that computes exactly what :meth:`BiermanRLS.update <smampc.identification.BiermanRLS.update>`
computes, with every data-dependent decision made by ``if_else`` / comparisons (no Python
branching on data), so the graph can be composed into the adaptive step and turned into C.
``U`` is passed either packed (its strictly upper triangle, column by column:
``U[0,1], U[0,2], U[1,2], U[0,3], …``, length n(n−1)/2) or as the full matrix.
``flags`` is the sum of the :class:`~smampc.identification.RlsFlag` bits (a float).

:func:`ud_run` evaluates the function over a long record with ``mapaccum`` in chunks
(optionally JIT-compiled), e.g. for the 10⁶-step soaks.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.ops import SxOps, all_of, dot, finite, gate, recip, smax, smin, tree_sum
from smampc._lib.validation import check_int, check_range
from smampc.exceptions import InputError, SettingsError
from smampc.identification._nets import (
    Efra,
    GainProjection,
    RlsFlag,
    SafetyNets,
    TraceBound,
    project_xz,
)
from smampc.identification._ud import ud_trace, ud_trace_columns, ud_weighted_trace

__all__ = [
    "SoakSummary",
    "UdChunk",
    "jit_function",
    "pack_u",
    "ud_run",
    "ud_soak",
    "ud_update_function",
    "unpack_u",
]

FloatArray = NDArray[np.float64]


def pack_u(U: ArrayLike) -> FloatArray:
    """Strictly upper triangle of ``U`` column by column, shape (n(n−1)/2,).

    Parameters
    ----------
    U : array_like, shape (n, n)
        Unit upper triangular factor.

    Returns
    -------
    ndarray, shape (n(n−1)/2,)
        ``U[0,1], U[0,2], U[1,2], U[0,3], …``.
    """
    Um = np.asarray(U, dtype=float)
    n = Um.shape[0]
    return np.array([Um[i, j] for j in range(n) for i in range(j)], dtype=float)


def unpack_u(u: ArrayLike, n: int) -> FloatArray:
    """Unit upper triangular ``U`` from :func:`pack_u`'s vector.

    Parameters
    ----------
    u : array_like, shape (n(n−1)/2,)
        The packed strictly upper triangle.
    n : int
        Size of ``U``.

    Returns
    -------
    ndarray, shape (n, n)
        ``U``.

    Raises
    ------
    InputError
        ``u`` has the wrong length.
    """
    v = np.asarray(u, dtype=float).ravel()
    n = check_int("n", n, 1)
    if v.shape[0] != n * (n - 1) // 2:
        raise InputError(f"packed U has {v.shape[0]} values; {n * (n - 1) // 2} expected")
    U = np.eye(n)
    k = 0
    for j in range(n):
        for i in range(j):
            U[i, j] = v[k]
            k += 1
    return U


def _bierman(
    U: list[list[Any]], D: list[Any], phi: list[Any], r: Any
) -> tuple[list[list[Any]], list[Any], list[Any], Any, Any]:
    """Bierman's rank-one update on scalar SX lists (same steps as ``bierman_update``).

    Returns ``(U⁺, D⁺, b, α_n, 1/α_n)``; one reciprocal per column, the divisions of the
    textbook form are multiplications by it.
    """
    n = len(D)
    # f = Uᵀ φ
    f = [dot([U[i][j] for i in range(n)], phi) for j in range(n)]
    # g = D f
    g = [D[j] * f[j] for j in range(n)]
    U = [row[:] for row in U]
    D = D[:]
    b: list[Any] = [0.0] * n
    alpha = r
    r_prev = recip(r)
    for j in range(n):
        alpha_prev = alpha
        # α_j = α_(j−1) + f_j g_j
        alpha = alpha_prev + f[j] * g[j]
        r_j = recip(alpha)
        # d_j⁺ = d_j α_(j−1) / α_j
        D[j] = D[j] * alpha_prev * r_j
        # ν_j = −f_j / α_(j−1)
        nu = -f[j] * r_prev
        for i in range(j):
            col = U[i][j]
            # U_ij⁺ = U_ij + b_i ν_j,   b_i ← b_i + U_ij g_j
            U[i][j] = col + b[i] * nu
            b[i] = b[i] + col * g[j]
        b[j] = g[j]
        r_prev = r_j
    return U, D, b, alpha, r_prev


def _compose_upper(U: list[list[Any]], D: list[Any]) -> list[list[Any]]:
    """Symmetric ``U diag(D) Uᵀ`` as a full list-of-lists (upper computed, mirrored)."""
    n = len(D)
    P: list[list[Any]] = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i, n):
            P[i][j] = dot([U[i][k] * D[k] for k in range(j, n)], [U[j][k] for k in range(j, n)])
            P[j][i] = P[i][j]
    return P


def _factor(P: list[list[Any]]) -> tuple[list[list[Any]], list[Any]]:
    """UD factorisation reading the upper triangle (same steps as ``udu_factor``)."""
    n = len(P)
    W = [row[:] for row in P]
    U: list[list[Any]] = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    D: list[Any] = [0.0] * n
    for j in range(n - 1, -1, -1):
        D[j] = W[j][j]
        u = [W[i][j] / D[j] for i in range(j)]
        for i in range(j):
            U[i][j] = u[i]
        for i in range(j):
            for k in range(j):
                W[i][k] = W[i][k] - D[j] * (u[i] * u[k])
    return U, D


def _project(theta: list[Any], proj: GainProjection) -> tuple[list[Any], Any]:
    """Symbolic :func:`~smampc.identification.project_gain` (the same :func:`project_xz`).

    θ moves by ``Δa``/``Δb``, which are exactly 0 when θ is admissible (the projected point
    is then ``(x, z)`` itself), so no per-coefficient selection is needed.
    """
    na = proj.na
    nb = len(theta) - na
    s = float(proj.sign)
    x = 1.0 + tree_sum(theta[:na])
    z = s * tree_sum(theta[na:])
    (bx, bz), inside = project_xz(x, z, proj, nb, SxOps())
    da = (bx - x) * (1.0 / na)
    db = s * (bz - z) * (1.0 / nb)
    out = [t + da for t in theta[:na]] + [t + db for t in theta[na:]]
    return out, ca.logic_not(inside)


# ============================================================================ the UD update
# One update, in the order of :class:`~smampc.identification.BiermanRLS.update`:
#   sample_gate → innovation (eq. 13a) → freeze_gate, dead_zone_gate → the covariance law
#   (plain_forgetting_update | trace_bound_update | efra_update) → project_theta →
#   result_guard → gated_state, update_flags.
# Every decision is a comparison or an ``if_else`` (no Python branching on data): the functions
# take CasADi SX scalars (lists of them) and build one graph.


@dataclass(frozen=True)
class UdProposal:
    """What a covariance law proposes for one update (before projection and the guard).

    Attributes
    ----------
    theta : list of casadi.SX
        θ⁺ (n entries).
    U : list of list of casadi.SX
        U⁺, unit upper triangular (n × n; entries below the diagonal unused).
    D : list of casadi.SX
        D⁺ (n entries), with the forgetting ``1/λ`` and any trace rescaling applied.
    trace : casadi.SX or None
        ``tr P⁺`` before a trace bound's rescaling (only a trace bound computes it; the
        result guard then tests it instead of every entry).
    trace_next : casadi.SX or None
        The trace of the returned factors (a trace bound with a carried trace only).
    """

    theta: list[Any]
    U: list[list[Any]]
    D: list[Any]
    trace: Any = None
    trace_next: Any = None


def sample_gate(phi: list[Any], y: Any, nets: SafetyNets) -> Any:
    """Regressor and target validity gate (step 1 of the update; flag ``REJECTED``).

    A sample is rejected when an entry of φ or the target is non-finite (with
    ``nets.rejects_nonfinite_samples``) or beyond ``max_abs_regressor`` / ``max_abs_target``.
    Where both tests are on they are one comparison ``|v| ≤ bound`` (a NaN compares false,
    ±inf exceeds any finite bound); a NaN passes a bound alone, as in ``BiermanRLS``.

    Parameters
    ----------
    phi : list of casadi.SX
        Regressor φ(t) (eq. 15).
    y : casadi.SX
        Target Δy(t).
    nets : SafetyNets
        The nets.

    Returns
    -------
    casadi.SX or int
        1 where the sample may be used (the int 1 when no test is on).
    """
    rej = nets.rejects_nonfinite_samples

    def entry_ok(v: Any, bound: float) -> Any:
        if rej and np.isfinite(bound):
            return ca.fabs(v) <= bound
        if rej:
            return finite(v)
        return ca.logic_not(ca.fabs(v) > bound)  # NaN passes, as in BiermanRLS

    tests: list[Any] = []
    if rej or np.isfinite(nets.max_abs_regressor):
        tests += [entry_ok(p, nets.max_abs_regressor) for p in phi]
    if rej or np.isfinite(nets.max_abs_target):
        tests.append(entry_ok(y, nets.max_abs_target))
    return all_of(tests) if tests else 1


def innovation(phi: list[Any], theta: list[Any], y: Any) -> Any:
    """Prediction error ``e(t) = y(t) − φᵀ(t) θ(t−1)`` (eq. 13a's innovation).

    Parameters
    ----------
    phi, theta : list of casadi.SX
        Regressor φ(t) and the estimate θ(t−1).
    y : casadi.SX
        Target.

    Returns
    -------
    casadi.SX
        e(t).
    """
    return y - dot(phi, theta)


def freeze_gate(phi: list[Any], nets: SafetyNets) -> Any:
    """1 where ``‖φ‖₂ < min_regressor_norm`` (no information: flag ``FROZEN``).

    Tested as ``φᵀφ < m²`` (no square root on the path); 0 when the net is off.

    Parameters
    ----------
    phi : list of casadi.SX
        Regressor φ(t).
    nets : SafetyNets
        The nets.

    Returns
    -------
    casadi.SX or int
    """
    if nets.min_regressor_norm > 0.0:
        return tree_sum([v * v for v in phi]) < nets.min_regressor_norm**2
    return 0


def dead_zone_gate(e: Any, nets: SafetyNets) -> Any:
    """1 where ``|e| < dead_zone`` (flag ``DEAD_ZONE``); 0 when the net is off.

    Parameters
    ----------
    e : casadi.SX
        Prediction error (eq. 13a).
    nets : SafetyNets
        The nets.

    Returns
    -------
    casadi.SX or int
    """
    if nets.dead_zone > 0.0:
        return ca.fabs(e) < nets.dead_zone
    return 0


def forgetting_gain(
    U: list[list[Any]], D: list[Any], phi: list[Any], e: Any, lam: float
) -> tuple[list[list[Any]], list[Any], list[Any], Any]:
    """Bierman's rank-one step with ``r = λ`` and the gain of eq. 13b, ``K e = b e / α_n``.

    ``U⁺ D⁺ U⁺ᵀ = P − P φ φᵀ P / (λ + φᵀ P φ)`` (before the ``1/λ`` of eq. 13c), ``b = P φ``,
    ``K = P φ / (λ + φᵀ P φ) = b / α_n``.

    Parameters
    ----------
    U, D : lists of casadi.SX
        Factors of P(t−1).
    phi : list of casadi.SX
        Regressor.
    e : casadi.SX
        Prediction error.
    lam : float
        Forgetting factor λ.

    Returns
    -------
    U1, D1 : lists of casadi.SX
        The rank-one-updated factors.
    b : list of casadi.SX
        ``P φ``.
    gain_e : casadi.SX
        ``e / α_n`` (so that ``K e = b · gain_e``).
    """
    U1, D1, b, _, r_n = _bierman(U, D, phi, lam)
    return U1, D1, b, e * r_n


def normalised_gain(
    U: list[list[Any]], D: list[Any], phi: list[Any], e: Any, lam: float, alpha: float
) -> tuple[list[list[Any]], list[Any], list[Any], Any]:
    """EFRA's normalised gain ``K = α P φ / (1 + φᵀ P φ)`` with its rank-one step.

    The covariance step ``P/λ − α PφφᵀP/(1 + φᵀPφ)`` is Bierman with
    ``r = (1 + s)/(λα) − s``, ``s = φᵀ P φ = fᵀ D f`` (before the ``1/λ``).

    Parameters
    ----------
    U, D : lists of casadi.SX
        Factors of P(t−1).
    phi : list of casadi.SX
        Regressor.
    e : casadi.SX
        Prediction error.
    lam : float
        Forgetting factor λ.
    alpha : float
        Gain scaling α ∈ (0, 1].

    Returns
    -------
    U1, D1 : lists of casadi.SX
        The rank-one-updated factors.
    b : list of casadi.SX
        ``P φ``.
    gain_e : casadi.SX
        ``α e / (1 + s)`` (so that ``K e = b · gain_e``: one product per coefficient).
    """
    n = len(D)
    f = [dot([U[i][j] for i in range(n)], phi) for j in range(n)]
    sq = dot(f, [D[j] * f[j] for j in range(n)])
    r_g = (1.0 + sq) * (1.0 / (lam * alpha)) - sq
    U1, D1, b, _, _ = _bierman(U, D, phi, r_g)
    return U1, D1, b, (alpha * e) * recip(1.0 + sq)


def apply_gain(theta: list[Any], b: list[Any], gain_e: Any) -> list[Any]:
    """``θ(t) = θ(t−1) + K(t) e(t)`` with ``K e = b · gain_e`` (eq. 13a).

    Parameters
    ----------
    theta : list of casadi.SX
        θ(t−1).
    b : list of casadi.SX
        ``P φ``.
    gain_e : casadi.SX
        From :func:`forgetting_gain` or :func:`normalised_gain`.

    Returns
    -------
    list of casadi.SX
        θ(t).
    """
    return [t + bi * gain_e for t, bi in zip(theta, b, strict=True)]


def plain_forgetting_update(
    theta: list[Any], U: list[list[Any]], D: list[Any], phi: list[Any], e: Any, lam: float
) -> UdProposal:
    """The paper's RLS with forgetting in UD form (eqs. 13a–c).

    Eq. 13b's gain (:func:`forgetting_gain`), eq. 13a (:func:`apply_gain`) and eq. 13c
    ``P(t) = U⁺ (D⁺/λ) U⁺ᵀ``.

    Parameters
    ----------
    theta, U, D : lists of casadi.SX
        θ(t−1) and the factors of P(t−1).
    phi : list of casadi.SX
        Regressor.
    e : casadi.SX
        Prediction error.
    lam : float
        Forgetting factor λ.

    Returns
    -------
    UdProposal
    """
    U1, D1, b, gain_e = forgetting_gain(U, D, phi, e, lam)
    th1 = apply_gain(theta, b, gain_e)
    return UdProposal(th1, U1, [di * (1.0 / lam) for di in D1])


def trace_rescale(
    U1: list[list[Any]], D1: list[Any], lam: float, bound: TraceBound, *, with_trace: bool
) -> tuple[list[Any], Any, Any]:
    """Eq. 13c's ``1/λ`` with the trace bound: ``D ← D · clip(tr P, t_min, t_max) / tr P``.

    ``tr P = (1/λ) Σ_j d_j (1 + Σ_(i<j) u_ij²)`` (:func:`~smampc.identification.ud_trace`),
    re-derived from the factors every update (``O(n²)``; the rank-one identity
    ``tr P − bᵀb/α_n`` cancels catastrophically once ``bᵀb/α_n ≈ tr P``, and a trace carried
    by it drifted to O(1) relative error within an hour of mixed duty); the ``1/λ`` rides on
    the trace and on the one scale factor.

    Parameters
    ----------
    U1, D1 : lists of casadi.SX
        Rank-one-updated factors (before ``1/λ``).
    lam : float
        Forgetting factor λ.
    bound : TraceBound
        ``[t_min, t_max]``.
    with_trace : bool
        Also return the trace of the rescaled factors (for a carried ``tr_P``).

    Returns
    -------
    D : list of casadi.SX
        The rescaled diagonal factor.
    trace : casadi.SX
        ``tr P`` before the rescaling.
    trace_next : casadi.SX or None
        ``tr`` of ``(U1, D)``, summed in :func:`~smampc.identification.ud_trace`'s order (the
        carried value is that trace to the bit); None unless ``with_trace``.
    """
    n = len(D1)
    cols = ud_trace_columns([U1[i][j] for j in range(n) for i in range(j)], n)
    tr = ud_weighted_trace(D1, cols) * (1.0 / lam)
    scale = smin(smax(tr, bound.t_min), bound.t_max) / tr
    factor = scale * (1.0 / lam)
    D = [di * factor for di in D1]
    return D, tr, (ud_weighted_trace(D, cols) if with_trace else None)


def trace_bound_update(
    theta: list[Any], U: list[list[Any]], D: list[Any], phi: list[Any], e: Any, lam: float,
    bound: TraceBound, *, with_trace: bool,
) -> UdProposal:
    """RLS with a trace bound (:class:`~smampc.identification.TraceBound`), ``O(n²)``.

    The gain of eq. 13b (:func:`forgetting_gain`) or, with ``bound.alpha``, EFRA's normalised
    gain (:func:`normalised_gain`); eq. 13a (:func:`apply_gain`); eq. 13c's ``1/λ`` with the
    trace rescaling (:func:`trace_rescale`) instead of EFRA's ``+ βI − δP²`` (which needs an
    ``O(n³)`` re-factorisation).

    Parameters
    ----------
    theta, U, D : lists of casadi.SX
        θ(t−1) and the factors of P(t−1).
    phi : list of casadi.SX
        Regressor.
    e : casadi.SX
        Prediction error.
    lam : float
        Forgetting factor λ.
    bound : TraceBound
        The bound and the gain choice.
    with_trace : bool
        Return the trace of the returned factors too (``UdProposal.trace_next``).

    Returns
    -------
    UdProposal
    """
    if bound.alpha is None:
        U1, D1, b, gain_e = forgetting_gain(U, D, phi, e, lam)
    else:
        U1, D1, b, gain_e = normalised_gain(U, D, phi, e, lam, bound.alpha)
    th1 = apply_gain(theta, b, gain_e)
    D2, tr, tr_next = trace_rescale(U1, D1, lam, bound, with_trace=with_trace)
    return UdProposal(th1, U1, D2, tr, tr_next)


def efra_update(
    theta: list[Any], U: list[list[Any]], D: list[Any], phi: list[Any], e: Any, lam: float,
    efra: Efra,
) -> UdProposal:
    """EFRA (Salgado, Goodwin & Middleton 1988) on the UD factors, ``O(n³)``.

    ``K = α P φ / (1 + φᵀ P φ)``, ``θ⁺ = θ + K e``,
    ``P⁺ = U⁺ (D⁺/λ) U⁺ᵀ + β I − δ P²`` (the rank-one step by Bierman with
    ``r = (1 + s)/(λα) − s``), re-factorised.

    Parameters
    ----------
    theta, U, D : lists of casadi.SX
        θ(t−1) and the factors of P(t−1).
    phi : list of casadi.SX
        Regressor.
    e : casadi.SX
        Prediction error.
    lam : float
        Forgetting factor λ.
    efra : Efra
        α, β, δ.

    Returns
    -------
    UdProposal
    """
    n = len(D)
    alpha = efra.alpha
    P_old = _compose_upper(U, D)
    f = [dot([U[i][j] for i in range(n)], phi) for j in range(n)]
    # s = fᵀ D f
    sq = dot(f, [D[j] * f[j] for j in range(n)])
    r = (1.0 + sq) / (lam * alpha) - sq
    U1, D1, b, _, _ = _bierman(U, D, phi, r)
    # K = α P φ / (1 + φᵀ P φ)                                          (EFRA)
    K = [alpha * bi / (1.0 + sq) for bi in b]
    th1 = [t + ki * e for t, ki in zip(theta, K, strict=True)]
    # P⁺ = U⁺ (D⁺/λ) U⁺ᵀ + β I − δ P²                                   (EFRA)
    Pr = _compose_upper(U1, [di / lam for di in D1])
    P_new = [
        [
            Pr[i][j]
            + (efra.beta if i == j else 0.0)
            - efra.delta * dot(P_old[i], [P_old[q][j] for q in range(n)])
            for j in range(n)
        ]
        for i in range(n)
    ]
    U2, D2 = _factor(P_new)
    return UdProposal(th1, U2, D2)


def covariance_update(
    theta: list[Any], U: list[list[Any]], D: list[Any], phi: list[Any], e: Any, lam: float,
    nets: SafetyNets, *, with_trace: bool,
) -> UdProposal:
    """The covariance law the nets choose: EFRA, a trace bound, or plain forgetting.

    Parameters
    ----------
    theta, U, D : lists of casadi.SX
        θ(t−1) and the factors of P(t−1).
    phi : list of casadi.SX
        Regressor.
    e : casadi.SX
        Prediction error.
    lam : float
        Forgetting factor λ.
    nets : SafetyNets
        ``efra`` (:func:`efra_update`), ``trace_bound`` (:func:`trace_bound_update`), neither
        (:func:`plain_forgetting_update`).
    with_trace : bool
        See :func:`trace_bound_update`.

    Returns
    -------
    UdProposal
    """
    if nets.efra is not None:
        return efra_update(theta, U, D, phi, e, lam, nets.efra)
    if nets.trace_bound is not None:
        return trace_bound_update(theta, U, D, phi, e, lam, nets.trace_bound,
                                  with_trace=with_trace)
    return plain_forgetting_update(theta, U, D, phi, e, lam)


def project_theta(theta: list[Any], nets: SafetyNets) -> tuple[list[Any], Any]:
    """The DC-gain projection of θ⁺ (flag ``PROJECTED``), when the net is on.

    Parameters
    ----------
    theta : list of casadi.SX
        θ⁺.
    nets : SafetyNets
        ``nets.projection`` (None: θ⁺ unchanged).

    Returns
    -------
    theta : list of casadi.SX
        The projected θ⁺.
    projected : casadi.SX or int
        1 where θ⁺ was outside the box.
    """
    if nets.projection is None:
        return theta, 0
    return _project(theta, nets.projection)


def result_guard(prop: UdProposal, theta: list[Any], nets: SafetyNets) -> Any:
    """1 where the update's result may be kept (flag ``UNSTABLE`` otherwise).

    With ``reject_nonfinite``: a finite result and ``D > 0``. NaN and ±inf propagate through
    a sum, so one finiteness test of a balanced sum replaces the entry-wise tests (stricter
    only when finite entries sum beyond the float range, ≳ 1e306, where rejecting the update
    is the safe answer anyway): of ``tr P + Σθ`` where a trace bound summed the trace from
    every ``d_j`` and ``u_ij²`` (and ``tr P > 0``), else of ``Σθ + ΣU + ΣD``.

    Parameters
    ----------
    prop : UdProposal
        The covariance law's result.
    theta : list of casadi.SX
        θ⁺ after the projection.
    nets : SafetyNets
        The nets.

    Returns
    -------
    casadi.SX or int
    """
    if not nets.reject_nonfinite:
        return 1
    n = len(prop.D)
    if prop.trace is not None:
        total = prop.trace + tree_sum(list(theta))
        checks = [finite(total), prop.trace > 0.0]
    else:
        u_entries = [prop.U[i][j] for j in range(n) for i in range(j)]
        total = tree_sum(list(theta) + u_entries + list(prop.D))
        checks = [finite(total)]
    return all_of(checks + [di > 0.0 for di in prop.D])


def gated_state(
    apply: Any, new: tuple[list[Any], list[list[Any]], list[Any]],
    old: tuple[list[Any], list[list[Any]], list[Any]], *, packed: bool,
) -> tuple[Any, Any, Any]:
    """The state out: the update where ``apply``, else the old state (one selection each).

    Parameters
    ----------
    apply : casadi.SX
        1 where the update is kept.
    new, old : (theta, U, D)
        Lists of SX (``U`` as a list of lists).
    packed : bool
        ``U`` out as its packed strictly upper triangle, else as the full matrix.

    Returns
    -------
    theta, U, D : casadi.SX
        Column vectors (``U`` packed, or n × n).
    """
    (th1, U1, D1), (th, U, D) = new, old
    n = len(D)
    th_out = ca.vertcat(*[ca.if_else(apply, a, b_) for a, b_ in zip(th1, th, strict=True)])
    D_out = ca.vertcat(*[ca.if_else(apply, a, b_) for a, b_ in zip(D1, D, strict=True)])
    if packed:
        U_out = ca.vertcat(*[gate(apply, U1[i][j], U[i][j]) for j in range(n) for i in range(j)])
    else:
        U_out = ca.SX.eye(n)
        for j in range(n):
            for i in range(j):
                U_out[i, j] = gate(apply, U1[i][j], U[i][j])
    return th_out, U_out, D_out


def update_flags(ok: Any, frozen: Any, dead: Any, attempt: Any, projected: Any,
                 valid: Any) -> Any:
    """The :class:`~smampc.identification.RlsFlag` bits of one update, summed as a float.

    Parameters
    ----------
    ok : casadi.SX
        :func:`sample_gate`.
    frozen, dead : casadi.SX
        :func:`freeze_gate`, :func:`dead_zone_gate`.
    attempt : casadi.SX
        An update was computed (ok, not frozen, not in the dead zone).
    projected : casadi.SX
        :func:`project_theta`'s flag.
    valid : casadi.SX
        :func:`result_guard`.

    Returns
    -------
    casadi.SX
        ``REJECTED + FROZEN + DEAD_ZONE + PROJECTED + UNSTABLE`` as they apply.
    """
    return (
        float(RlsFlag.REJECTED) * ca.logic_not(ok)
        + float(RlsFlag.FROZEN) * ca.logic_and(ok, frozen)
        + float(RlsFlag.DEAD_ZONE) * ca.logic_and(ok, dead)
        + float(RlsFlag.PROJECTED) * ca.logic_and(attempt, projected)
        + float(RlsFlag.UNSTABLE) * ca.logic_and(attempt, ca.logic_not(valid))
    )


def _check_ud_options(n_params: int, forgetting: float, safety: SafetyNets | None,
                      with_trace: bool) -> tuple[int, float, SafetyNets]:
    """Validated ``(n, λ, nets)`` of :func:`ud_update_function`."""
    n = check_int("n_params", n_params, 1)
    lam = check_range("forgetting", forgetting, 0.0, 1.0, lo_open=True)
    s = SafetyNets() if safety is None else safety
    if s.projection is not None and s.projection.na >= n:
        raise SettingsError(f"safety.projection.na={s.projection.na} must be < n_params={n}")
    if with_trace and (s.trace_bound is None or s.efra is not None):
        raise SettingsError("with_trace=True needs safety.trace_bound (and no efra)")
    return n, lam, s


def _unit_upper(U_in: Any, n: int, packed: bool) -> list[list[Any]]:
    """``U`` as a list of lists of SX from the packed or the full input."""
    U: list[list[Any]] = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    k = 0
    for j in range(n):
        for i in range(j):
            U[i][j] = U_in[k] if packed else U_in[i, j]
            k += 1
    return U


def ud_update_function(
    n_params: int,
    *,
    forgetting: float,
    safety: SafetyNets | None = None,
    packed: bool = True,
    name: str = "ud_rls_update",
    with_enable: bool = False,
    with_trace: bool = False,
) -> ca.Function:
    """Build the CasADi function of one safety-netted Bierman UD update.

    The stages, in :class:`~smampc.identification.BiermanRLS`'s order: :func:`sample_gate`,
    :func:`innovation` (eq. 13a), :func:`freeze_gate`, :func:`dead_zone_gate`, the covariance
    law (:func:`covariance_update`: :func:`plain_forgetting_update` for eqs. 13a–c,
    :func:`trace_bound_update`, :func:`efra_update`), :func:`project_theta`,
    :func:`result_guard`, then :func:`gated_state` and :func:`update_flags`.

    Parameters
    ----------
    n_params : int
        Number of parameters n.
    forgetting : float
        λ ∈ (0, 1].
    safety : SafetyNets, optional
        The nets (default all off), as for :class:`~smampc.identification.BiermanRLS`.
    packed : bool
        ``U`` as its packed strictly upper triangle (default) or as the full (n, n) matrix
        (only its strictly upper triangle is read; the output has a unit diagonal and zeros
        below it).
    name : str
        CasADi function name (also the C symbol in generated code).
    with_enable : bool
        Add a last input ``enable``: where it is 0 the state is returned unchanged (one
        selection per state entry, shared with the nets' own gate — the adaptive step uses it
        instead of selecting the outputs a second time).
    with_trace : bool
        With a :class:`~smampc.identification.TraceBound`: add a last input ``tr`` (the
        trace of the incoming P, carried by the caller) and a last output ``tr_next``: the
        trace of the returned factors (:func:`~smampc.identification.ud_trace`), re-derived
        from them on every applied update (O(n²)), and ``tr`` unchanged when the update is
        held. (The rank-one identity ``tr P − bᵀb/α_n`` would be O(n) but cancels: a carried
        trace drifted by it.)

    Returns
    -------
    casadi.Function
        ``(theta[n], U[n(n−1)/2] or U[n×n], D[n], phi[n], y) ->
        (theta_next[n], U_next, D_next[n], e, flags)``; ``e`` is NaN for a rejected sample.

    Raises
    ------
    SettingsError
        ``n_params`` or ``forgetting`` out of range, a projection with ``na ≥ n_params``, or
        ``with_trace`` without a trace bound (or with EFRA).
    """
    n, lam, s = _check_ud_options(n_params, forgetting, safety, with_trace)
    th_in = ca.SX.sym("theta", n)
    U_in = ca.SX.sym("U", n * (n - 1) // 2) if packed else ca.SX.sym("U", n, n)
    D_in = ca.SX.sym("D", n)
    phi_in = ca.SX.sym("phi", n)
    y = ca.SX.sym("y")
    enable = ca.SX.sym("enable")
    tr_in = ca.SX.sym("tr")
    th = [th_in[i] for i in range(n)]
    D = [D_in[i] for i in range(n)]
    phi = [phi_in[i] for i in range(n)]
    U = _unit_upper(U_in, n, packed)

    ok = sample_gate(phi, y, s)
    e = innovation(phi, th, y)
    frozen = freeze_gate(phi, s)
    dead = dead_zone_gate(e, s)
    prop = covariance_update(th, U, D, phi, e, lam, s, with_trace=with_trace)
    th1, projected = project_theta(prop.theta, s)
    valid = result_guard(prop, th1, s)
    attempt = ca.logic_and(ok, ca.logic_not(ca.logic_or(frozen, dead)))
    apply = ca.logic_and(attempt, valid)
    if with_enable:
        apply = ca.logic_and(apply, enable)

    th_out, U_out, D_out = gated_state(apply, (th1, prop.U, prop.D), (th, U, D), packed=packed)
    e_out = ca.if_else(ok, e, np.nan)
    flags = update_flags(ok, frozen, dead, attempt, projected, valid)
    ins = [th_in, U_in, D_in, phi_in, y] + ([enable] if with_enable else [])
    names = ["theta", "U", "D", "phi", "y"] + (["enable"] if with_enable else [])
    outs = [th_out, U_out, D_out, e_out, flags]
    out_names = ["theta_next", "U_next", "D_next", "e", "flags"]
    if with_trace:
        ins.append(tr_in)
        names.append("tr")
        outs.append(ca.if_else(apply, prop.trace_next, tr_in))
        out_names.append("tr_next")
    return ca.Function(name, ins, outs, names, out_names)


def jit_function(fn: ca.Function, *, directory: str | None = None) -> ca.Function:
    """Compile an SX function with the system C compiler (CasADi ``jit``, ``-O2``).

    Compiled with ``-ffp-contract=off`` (no fused multiply–add), so on x86-64 it gives the
    same doubles as CasADi's virtual machine.

    Parameters
    ----------
    fn : casadi.Function
        Function to compile (e.g. from :func:`ud_update_function`).
    directory : str, optional
        Where the compiler's temporary files go (default: the system's temporary directory).

    Returns
    -------
    casadi.Function
        The same inputs and outputs, evaluated by the compiled code.
    """
    jit_opts: dict[str, Any] = {"flags": ["-O2", "-ffp-contract=off"]}
    if directory is not None:
        jit_opts["directory"] = directory
    x = [ca.SX.sym(f"i{i}", fn.sparsity_in(i)) for i in range(fn.n_in())]
    return ca.Function(
        fn.name() + "_jit",
        x,
        fn.call(x),
        fn.name_in(),
        fn.name_out(),
        {"jit": True, "compiler": "shell", "jit_options": jit_opts},
    )


@dataclass(frozen=True)
class UdChunk:
    """One chunk of :func:`ud_run`: the states after each step of the chunk.

    Attributes
    ----------
    theta : ndarray, shape (n, m)
    U : ndarray, shape (n(n−1)/2, m), packed
    D : ndarray, shape (n, m)
    e : ndarray, shape (m,)
    flags : ndarray, shape (m,)
    """

    theta: FloatArray
    U: FloatArray
    D: FloatArray
    e: FloatArray
    flags: FloatArray

    def trace(self) -> FloatArray:
        """``trace(U D Uᵀ)`` after each step (:func:`~smampc.identification.ud_trace`).

        Returns
        -------
        ndarray, shape (m,)
            The trace per step.
        """
        return np.asarray(ud_trace(list(self.U), list(self.D)), dtype=float)


def ud_run(
    fn: ca.Function,
    theta: ArrayLike,
    U: ArrayLike,
    D: ArrayLike,
    phi: ArrayLike,
    y: ArrayLike,
    *,
    n_steps: int,
    chunk: int = 10_000,
) -> Iterator[UdChunk]:
    """Run a packed :func:`ud_update_function` for ``n_steps`` with ``mapaccum``.

    Parameters
    ----------
    fn : casadi.Function
        From :func:`ud_update_function` with ``packed=True``.
    theta, U, D : array_like
        Initial state (``U`` packed, or full (n, n)).
    phi : array_like, shape (n,) or (n, n_steps)
        Regressors; a single column is held constant.
    y : array_like, scalar or shape (n_steps,)
        Targets; a scalar is held constant.
    n_steps : int
        Number of updates.
    chunk : int
        Steps per ``mapaccum`` call (memory ∝ chunk). Pass a :func:`jit_function` of
        ``fn`` for speed.

    Yields
    ------
    UdChunk
        States after each step, chunk by chunk; the last state continues the next chunk.
    """
    n_steps = check_int("n_steps", n_steps, 1)
    chunk = check_int("chunk", chunk, 1)
    n = fn.size1_in(0)
    th = np.asarray(theta, dtype=float).reshape(n, 1)
    Ua = np.asarray(U, dtype=float)
    u = (pack_u(Ua) if Ua.ndim == 2 else Ua).reshape(-1, 1)
    d = np.asarray(D, dtype=float).reshape(n, 1)
    ph = np.asarray(phi, dtype=float)
    ph = ph.reshape(n, -1)
    yy = np.atleast_1d(np.asarray(y, dtype=float)).reshape(1, -1)
    const_phi = ph.shape[1] == 1
    const_y = yy.shape[1] == 1
    if not const_phi and ph.shape[1] != n_steps:
        raise InputError(f"phi has {ph.shape[1]} columns; 1 or n_steps={n_steps} expected")
    if not const_y and yy.shape[1] != n_steps:
        raise InputError(f"y has {yy.shape[1]} values; 1 or n_steps={n_steps} expected")
    cache: dict[int, ca.Function] = {}
    done = 0
    while done < n_steps:
        m = min(chunk, n_steps - done)
        if m not in cache:
            cache[m] = fn.mapaccum("acc", m, 3)
        p = ph if const_phi else ph[:, done : done + m]
        yv = yy if const_y else yy[:, done : done + m]
        if const_phi and m > 1:
            p = np.repeat(p, m, axis=1)
        if const_y and m > 1:
            yv = np.repeat(yv, m, axis=1)
        out = cache[m](th, u, d, p, yv)
        T, Uo, Do, e, fl = (np.asarray(o, dtype=float) for o in out)
        yield UdChunk(theta=T, U=Uo, D=Do, e=e.ravel(), flags=fl.ravel())
        th, u, d = T[:, -1:], Uo[:, -1:], Do[:, -1:]
        done += m


@dataclass(frozen=True)
class SoakSummary:
    """Result of :func:`ud_soak`: final state and extremes over every step.

    Attributes
    ----------
    theta, U, D : ndarray
        Final state (``U`` full, unit upper triangular).
    trace_min, trace_max : float
        Extremes of ``trace(P)`` after each step.
    d_min, d_max : float
        Extremes of the entries of ``D`` after each step.
    theta_drift : float
        ``max_t ‖θ(t) − θ(0)‖_∞``.
    nonfinite : int
        Steps after which some state entry was non-finite.
    flag_counts : dict of str to int
        How many steps raised each :class:`~smampc.identification.RlsFlag`.
    n_steps : int
    """

    theta: FloatArray
    U: FloatArray
    D: FloatArray
    trace_min: float
    trace_max: float
    d_min: float
    d_max: float
    theta_drift: float
    nonfinite: int
    flag_counts: dict[str, int]
    n_steps: int


_FLAG_BITS = [RlsFlag.REJECTED, RlsFlag.FROZEN, RlsFlag.DEAD_ZONE, RlsFlag.PROJECTED,
              RlsFlag.UNSTABLE]  # fmt: skip


# compiled soak steps, keyed by the serialised update function (compile once per process)
_SOAK_CACHE: dict[tuple[str, bool], tuple[ca.Function, int]] = {}


def _soak_step(fn: ca.Function) -> tuple[ca.Function, int]:
    """One step of ``fn`` on a single accumulator vector with running statistics.

    Layout: ``[theta(n), U(m), D(n), phi(n), y, theta_ref(n), tr_min, tr_max, d_min, d_max,
    drift, nonfinite, count per flag bit (5)]``.
    """
    n = fn.size1_in(0)
    m = n * (n - 1) // 2
    size = n + m + n + n + 1 + n + 6 + len(_FLAG_BITS)
    v = ca.SX.sym("acc", size)
    o = 0

    def take(k: int) -> Any:
        nonlocal o
        out = v[o : o + k]
        o += k
        return out

    th, u, d, phi, y, ref = take(n), take(m), take(n), take(n), take(1), take(n)
    tr_min, tr_max, d_min, d_max, drift, bad = (take(1) for _ in range(6))
    counts = take(len(_FLAG_BITS))
    th1, u1, d1, _, flags = fn(th, u, d, phi, y)
    tr = ud_trace([u1[k] for k in range(m)], [d1[j] for j in range(n)])
    state = ca.vertcat(th1, u1, d1)
    any_bad = ca.logic_not(all_of([finite(state[i]) for i in range(state.shape[0])]))
    new_counts = []
    for i, bit in enumerate(_FLAG_BITS):
        # bit test on the float flag sum: floor(flags / bit) is odd
        q = ca.floor(flags / float(bit))
        new_counts.append(counts[i] + (q - 2.0 * ca.floor(q / 2.0)))
    out = ca.vertcat(
        th1, u1, d1, phi, y, ref,
        ca.fmin(tr_min, tr), ca.fmax(tr_max, tr),
        ca.fmin(d_min, ca.mmin(d1)), ca.fmax(d_max, ca.mmax(d1)),
        ca.fmax(drift, ca.mmax(ca.fabs(th1 - ref))),
        bad + any_bad,
        *new_counts,
    )  # fmt: skip
    return ca.Function("soak_step", [v], [out]), size


def ud_soak(
    fn: ca.Function,
    theta: ArrayLike,
    U: ArrayLike,
    D: ArrayLike,
    phi: ArrayLike,
    y: float,
    *,
    n_steps: int,
    chunk: int = 10_000,
    jit: bool = True,
    directory: str | None = None,
) -> SoakSummary:
    """Run ``n_steps`` updates with constant ``phi`` and ``y``; keep only the extremes.

    The step function is wrapped with running statistics (trace, D, θ drift, non-finite
    count, flag counts), optionally JIT-compiled (:func:`jit_function`), and iterated with
    CasADi ``fold`` in chunks (10⁶ steps are practical).

    Parameters
    ----------
    fn : casadi.Function
        A packed :func:`ud_update_function`.
    theta, U, D : array_like
        Initial state (``U`` packed or full).
    phi : array_like, shape (n,)
        Constant regressor.
    y : float
        Constant target.
    n_steps, chunk : int
        Steps in total and per ``fold`` call.
    jit : bool
        Compile the step (needs a C compiler); compiled once per process and update
        function, then reused.
    directory : str, optional
        Directory for the compiler's temporary files (used on the first compile).

    Returns
    -------
    SoakSummary
    """
    n_steps = check_int("n_steps", n_steps, 1)
    chunk = check_int("chunk", chunk, 1)
    n = fn.size1_in(0)
    key = (fn.serialize(), jit)
    if key not in _SOAK_CACHE:
        step, size = _soak_step(fn)
        if jit:
            step = jit_function(step, directory=directory)
        _SOAK_CACHE[key] = (step, size)
    step, size = _SOAK_CACHE[key]
    th = np.asarray(theta, dtype=float).ravel()
    Ua = np.asarray(U, dtype=float)
    u = pack_u(Ua) if Ua.ndim == 2 else Ua.ravel()
    acc = np.concatenate(
        [
            th, u, np.asarray(D, dtype=float).ravel(), np.asarray(phi, dtype=float).ravel(),
            [float(y)], th,
            [np.inf, -np.inf, np.inf, -np.inf, 0.0, 0.0], np.zeros(len(_FLAG_BITS)),
        ]
    )  # fmt: skip
    if acc.shape[0] != size:
        raise InputError("theta, U, D, phi sizes do not match the function")
    folds: dict[int, ca.Function] = {}
    done = 0
    while done < n_steps:
        k = min(chunk, n_steps - done)
        if k not in folds:
            folds[k] = step.fold(k)
        acc = np.asarray(folds[k](acc), dtype=float).ravel()
        done += k
    m = n * (n - 1) // 2
    o = 3 * n + m + 1 + n
    stats = acc[o:]
    return SoakSummary(
        theta=acc[:n].copy(),
        U=unpack_u(acc[n : n + m], n),
        D=acc[n + m : 2 * n + m].copy(),
        trace_min=float(stats[0]),
        trace_max=float(stats[1]),
        d_min=float(stats[2]),
        d_max=float(stats[3]),
        theta_drift=float(stats[4]),
        nonfinite=int(stats[5]),
        flag_counts={str(bit.name): int(c) for bit, c in zip(_FLAG_BITS, stats[6:], strict=True)},
        n_steps=n_steps,
    )
