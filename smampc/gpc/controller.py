"""Generalized Predictive Control (Clarke, Mohtadi & Tuffs 1987) built symbolically in CasADi.

The predictor and the law are CasADi SX expressions of the model parameters
``θ = [a1 … a_na, b0 … b_(nb−1)]``, built once for given sizes (:func:`gpc_graph`). The same
graph serves a fixed model (:class:`Gpc`), the adaptive loop (a fresh θ every sample) and
C code generation.

Paper equations and where this module departs from the paper:

* CARIMA model, eqs. 14–15: ``A y(t) = B u(t−1−d) + T ξ(t)/Δ`` (the paper has T = C = 1;
  T is offered here as the optional filter of Clarke & Mohtadi).
* Diophantine recursion, eqs. 19–31: the paper's recursion is garbled; the corrected one is
  ``E_1 = 1``, ``F_1 = q(1 − Ã)``, ``E_(j+1) = E_j + f_(j,0) q⁻ʲ``,
  ``F_(j+1) = q(F_j − f_(j,0) Ã)`` with ``Ã = AΔ`` (long division of T by Ã in general).
* Predictor, eqs. 32–36: ``ŷ(t+j) = F_j y(t) + E_j B Δu(t+j−1−d)``; the past part of
  ``E_j B`` gives the free response f, the rest gives G.
* G is ``(n2 − n1 + 1) × nu`` (not "N × N"), ``G[j − n1, i] = g_(j−i)`` with ``g_k`` the step
  response of ``q⁻⁽ᵈ⁺¹⁾B/A``.
* Law, eq. 41: ``Δũ = (GᵀG + λI)⁻¹ Gᵀ (w − f)``, first element applied as
  ``u(t) = u(t−1) + Δu(t)`` (the paper's summary has a minus sign; it is a plus).
  The solve is a Householder QR of ``[G; √λ I]`` unrolled in the graph.

History conventions (all newest first)
--------------------------------------
``y_past = [y(t), y(t−1), …]`` with at least ``na + 1`` values and
``du_past = [Δu(t−1), Δu(t−2), …]`` with at least ``nb + d − 1`` values (none when
``nb + d = 1``). Extra values are ignored. With a T filter of degree nt the histories are of
the *filtered* signals ``y_f = y/T`` and ``Δu_f = Δu/T`` and need ``max(na + 1, nt)`` and
``max(nb + d − 1, nt)`` values; :func:`t_filter_history` computes them from raw records.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.validation import check_array, check_int, check_range
from smampc.gpc import graph as _g
from smampc.model import Carima

__all__ = [
    "N2_MAX",
    "NU_MAX",
    "Gpc",
    "GpcGraph",
    "GpcSettings",
    "gpc_graph",
    "t_filter_history",
]

FloatArray = NDArray[np.float64]


# ---------------------------------------------------------------------------- settings
#: Largest prediction horizon ``n2`` accepted (see :class:`GpcSettings` for the build times).
N2_MAX = 100
#: Largest control horizon ``nu`` accepted (see :class:`GpcSettings` for the build times).
NU_MAX = 15


def _check_horizon(name: str, value: object, lo: int, hi: int, cap: int) -> int:
    """``check_int(name, value, lo, hi)``; a value above ``cap`` also says why ``cap`` exists."""
    try:
        return check_int(name, value, lo, hi)
    except ValueError as exc:
        if hi == cap and isinstance(value, (int, np.integer)) and value > cap:
            raise ValueError(
                f"{exc} ({name} is capped at {cap}: the symbolic build time grows roughly "
                "as n2·nu², see GpcSettings)"
            ) from None
        raise


def _check_t_filter(t_filter: ArrayLike | None) -> tuple[float, ...]:
    """Validate a T polynomial: monic, finite, all roots strictly inside the unit circle."""
    if t_filter is None:
        return (1.0,)
    t = check_array("t_filter", t_filter, min_len=1)
    if t[0] != 1.0:
        raise ValueError(f"t_filter[0]={t[0]!r}: the T polynomial must be monic (t_filter[0] == 1)")
    t = np.trim_zeros(t, "b")
    if t.size > 1:
        radius = float(np.max(np.abs(np.roots(t))))
        if radius >= 1.0:
            raise ValueError(
                f"t_filter={t.tolist()!r} has a root of modulus {radius:g}; T must be stable "
                "(all roots of z^nt T(z⁻¹) inside the unit circle)"
            )
    return tuple(float(x) for x in t)


@dataclass(frozen=True)
class GpcSettings:
    """Validated GPC tuning and model sizes (frozen).

    Parameters
    ----------
    na : int
        Number of A coefficients after the leading 1 (≥ 0).
    nb : int
        Number of B coefficients (≥ 1).
    delay : int
        Extra dead time d ≥ 0 (total input delay d + 1 samples).
    n1, n2 : int
        First and last cost rows, ``1 ≤ n1 ≤ n2 ≤ N2_MAX = 100`` (the paper: N1 = 4, N2 = 20).
    nu : int
        Control horizon, ``1 ≤ nu ≤ min(n2 − n1 + 1, NU_MAX = 15)`` (the paper: Nu = 7).
    move_weight : float
        GPC's λ ≥ 0 (the paper: 0.25). With λ = 0, G must have full column rank, which
        requires at least ``nu ≤ n2 − d``.
    t_filter : tuple of float
        Monic, stable T polynomial in ascending powers of q⁻¹; ``(1.0,)`` (no filter) by default.

    Notes
    -----
    The horizons are capped because the graph is built symbolically (the Householder QR of
    ``[G; √λ I]`` unrolled, then Jacobians): the build time grows roughly as ``n2·nu²``.
    The caps ``N2_MAX = 100`` and ``NU_MAX = 15`` keep every accepted build to a few seconds
    (n2 = 100 is 10 s of preview at the rig's Ts = 0.1 s, five times the paper's N2); the
    measured build times are in the README.
    """

    na: int
    nb: int
    delay: int
    n1: int
    n2: int
    nu: int
    move_weight: float
    t_filter: tuple[float, ...] = field(default=(1.0,))

    def __post_init__(self) -> None:
        set_ = functools.partial(object.__setattr__, self)
        set_("na", check_int("na", self.na, 0))
        set_("nb", check_int("nb", self.nb, 1))
        set_("delay", check_int("delay", self.delay, 0))
        set_("n1", check_int("n1", self.n1, 1, N2_MAX))
        set_("n2", _check_horizon("n2", self.n2, self.n1, N2_MAX, N2_MAX))
        rows = self.n2 - self.n1 + 1
        set_("nu", _check_horizon("nu", self.nu, 1, min(rows, NU_MAX), NU_MAX))
        set_("move_weight", check_range("move_weight", self.move_weight, 0.0))
        set_("t_filter", _check_t_filter(self.t_filter))
        if self.move_weight == 0.0 and self.nu > self.n2 - self.delay:
            raise ValueError(
                f"move_weight=0 with nu={self.nu} > n2 - delay={self.n2 - self.delay}: the last "
                "columns of G are zero, so GᵀG is singular; use move_weight > 0 or a smaller nu"
            )

    @property
    def rows(self) -> int:
        """Number of cost rows ``n2 − n1 + 1`` (length of w and f)."""
        return self.n2 - self.n1 + 1

    @property
    def nt(self) -> int:
        """Degree of the T polynomial (0 when there is no filter)."""
        return len(self.t_filter) - 1

    @property
    def n_y_past(self) -> int:
        """Values of ``y_past`` needed: ``max(na + 1, nt)``."""
        return max(self.na + 1, self.nt)

    @property
    def n_du_past(self) -> int:
        """Values of ``du_past`` needed: ``max(nb + d − 1, nt)``."""
        return max(self.nb + self.delay - 1, self.nt)

    @property
    def n_f(self) -> int:
        """Number of coefficients of each ``F_j``: ``max(na + 1, nt)``."""
        return max(self.na + 1, self.nt)


# ---------------------------------------------------------------------------- graph
@dataclass(frozen=True, eq=False)
class GpcGraph:
    """The GPC graph for one set of sizes: CasADi symbols, expressions and Functions.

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


@functools.lru_cache(maxsize=32)
def _build(s: GpcSettings) -> GpcGraph:
    theta = ca.SX.sym("theta", s.na + s.nb)
    y_past = ca.SX.sym("y_past", s.n_y_past)
    du_past = ca.SX.sym("du_past", s.n_du_past)
    w = ca.SX.sym("w", s.rows)
    a = [theta[i] for i in range(s.na)]
    b = [theta[s.na + i] for i in range(s.nb)]

    at = _g.atilde(a)
    e, F = _g.diophantine(at, s.t_filter, s.n2)
    g = _g.step_coefficients(e, b, s.delay, s.n2)
    G = _g.toeplitz_g(g, s.n1, s.n2, s.nu)
    f = _g.free_response_expr(e, F, b, s.delay, s.t_filter, s.n1, s.n2, y_past, du_past)
    plan = _g.householder_lstsq(G, w - f, s.move_weight)
    du = plan[0]
    gain = ca.jacobian(du, w)  # linear in w: depends on θ only
    Fy = ca.jacobian(f, y_past)
    Fu = ca.jacobian(f, du_past)
    Kp = ca.jacobian(plan, w)
    E = ca.horzcat(*[ca.SX(x) for x in e])
    Fm = ca.vertcat(*[ca.horzcat(*[ca.SX(x) for x in row]) for row in F])

    opts = {"cse": True}
    law = ca.Function(
        "gpc_law",
        [theta, y_past, du_past, w],
        [du, plan, f, gain],
        ["theta", "y_past", "du_past", "w"],
        ["du", "plan", "f", "gain"],
        opts,
    )
    return GpcGraph(
        settings=s,
        law=law,
        G=ca.Function("gpc_G", [theta], [G], ["theta"], ["G"], opts),
        free_response=ca.Function(
            "gpc_free_response",
            [theta, y_past, du_past],
            [f],
            ["theta", "y_past", "du_past"],
            ["f"],
            opts,
        ),
        free_matrices=ca.Function(
            "gpc_free_matrices", [theta], [Fy, Fu], ["theta"], ["Fy", "Fu"], opts
        ),
        plan_matrix=ca.Function("gpc_plan_matrix", [theta], [Kp], ["theta"], ["Kp"], opts),
        diophantine=ca.Function("gpc_diophantine", [theta], [E, Fm], ["theta"], ["E", "F"], opts),
        sym={
            "theta": theta,
            "y_past": y_past,
            "du_past": du_past,
            "w": w,
            "G": G,
            "f": f,
            "plan": plan,
            "du": du,
            "gain": gain,
            "Fy": Fy,
            "Fu": Fu,
        },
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
    """Build (once per distinct settings; cached) the symbolic GPC predictor and law.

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
        and the underlying SX expressions.

    Examples
    --------
    >>> gr = gpc_graph(1, 2, 0, 1, 3, 3, 0.8)
    >>> out = gr.law(theta=[-0.8, 0.4, 0.6], y_past=[0, 0], du_past=[0], w=[1, 1, 1])
    >>> round(float(out["du"]), 4)
    0.5664
    """
    s = GpcSettings(na, nb, delay, n1, n2, nu, move_weight, _check_t_filter(t_filter))
    return _build(s)


# ---------------------------------------------------------------------------- histories
def _history(
    name: str, value: ArrayLike, need: int, what: str, *, finite: bool = True
) -> FloatArray:
    """Validate a newest-first history and keep its first ``need`` values."""
    arr = check_array(name, value, finite=finite)
    if arr.shape[0] < need:
        raise ValueError(
            f"{name} has {arr.shape[0]} values; at least {need} are needed ({what}, newest first)"
        )
    return arr[:need]


def _reference(w: ArrayLike, rows: int, *, finite: bool = True) -> FloatArray:
    """A scalar (constant reference) or exactly ``rows`` values."""
    try:
        arr = np.asarray(w, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"w must be a real number or array-like of them, got {w!r}") from exc
    if arr.ndim == 0:
        arr = np.full(rows, float(arr))
    arr = check_array("w", arr, finite=finite)
    if arr.shape[0] != rows:
        raise ValueError(
            f"w has {arr.shape[0]} values; a scalar or exactly n2 - n1 + 1 = {rows} values "
            "(the reference at t+n1 … t+n2) are expected"
        )
    return arr


def t_filter_history(
    t_filter: ArrayLike, y: ArrayLike, du: ArrayLike, *, n_y: int, n_du: int
) -> tuple[FloatArray, FloatArray]:
    """T-filtered histories for a :class:`Gpc` with ``t_filter`` set, from raw records.

    Filters ``y_f = y/T`` and ``Δu_f = Δu/T``. The filter on y starts at the steady state of
    the first sample (``y_f = y(0)/T(1)`` before the record); the filter on Δu starts from rest
    (``Δu = 0`` before the record).

    Parameters
    ----------
    t_filter : array_like
        Monic, stable T polynomial.
    y : array_like, shape (t + 1,)
        ``y(0) … y(t)``, oldest first (output units, e.g. mm).
    du : array_like, shape (t,)
        ``Δu(0) … Δu(t−1)``, oldest first (input units, e.g. A).
    n_y, n_du : int
        Number of values to return (``GpcSettings.n_y_past``, ``n_du_past``); missing
        history before the record is filled with the initial state.

    Returns
    -------
    y_past, du_past : ndarray
        Newest first: ``y_f(t), y_f(t−1), …`` and ``Δu_f(t−1), Δu_f(t−2), …``.
    """
    from scipy import signal

    t = np.asarray(_check_t_filter(t_filter))
    y_arr = check_array("y", y, min_len=1)
    du_arr = check_array("du", du)
    n_y = check_int("n_y", n_y, 0)
    n_du = check_int("n_du", n_du, 0)
    y0 = float(y_arr[0]) / float(np.sum(t))
    # the filter's state at rest with the input held at y(0): its output is then y0
    zi = signal.lfilter_zi([1.0], t) * float(y_arr[0]) if t.size > 1 else np.zeros(0)
    yf = signal.lfilter([1.0], t, y_arr, zi=zi)[0] if t.size > 1 else y_arr.copy()
    duf = signal.lfilter([1.0], t, du_arr) if du_arr.size else du_arr
    y_hist = np.concatenate([yf[::-1], np.full(max(0, n_y - yf.size), y0)])[:n_y]
    du_hist = np.concatenate([np.asarray(duf)[::-1], np.zeros(max(0, n_du - duf.size))])[:n_du]
    return np.asarray(y_hist, dtype=float), np.asarray(du_hist, dtype=float)


# ---------------------------------------------------------------------------- sample protocol
class _SampleHistory:
    """The state of the sample protocol (``reset``/``step``) of :class:`Gpc` and ConstrainedGpc.

    Keeps ``y_past`` and ``du_past`` (T-filtered when a T filter is set: ``y_f(t) = y(t) −
    Σ t_i y_f(t−i)``, the same recursion :func:`t_filter_history` computes in one go) and the
    last applied command ``u_prev``. Before the first sample the y history is the steady state
    of the first measurement (``y_f = y(0)/T(1)``) and the Δu history is at rest.
    """

    def __init__(self, settings: GpcSettings, u_min: float, u_max: float) -> None:
        self.settings = settings
        self.u_min = u_min
        self.u_max = u_max
        self._t = np.asarray(settings.t_filter[1:], dtype=float)
        self.reset(u_min)

    def reset(self, u0: float) -> None:
        self.u_prev = check_range("u0", u0, self.u_min, self.u_max)
        self.y_past: FloatArray | None = None
        self.du_past: FloatArray = np.zeros(self.settings.n_du_past)

    def preview(self, w_future: ArrayLike) -> FloatArray:
        """``w_future[k] = r(t+k)`` → the reference over the cost rows ``t+n1 … t+n2``."""
        s = self.settings
        w = np.asarray(w_future, dtype=float).ravel()
        if w.shape[0] < s.n2 + 1:
            raise ValueError(
                f"w_future has {w.shape[0]} values; {s.n2 + 1} are needed (r(t) … r(t+{s.n2}))"
            )
        return w[s.n1 : s.n2 + 1]

    def candidate(self, y: float) -> FloatArray:
        """``y_past`` with the new measurement ``y`` (not yet committed)."""
        nt = self._t.size
        if self.y_past is None:
            y0 = y / (1.0 + float(np.sum(self._t)))
            hist = np.full(self.settings.n_y_past, y0)
        else:
            hist = self.y_past
        y_new = y - float(self._t @ hist[:nt]) if nt else y
        return np.concatenate([[y_new], hist[:-1]])

    def clip(self, u: float) -> float:
        return min(max(u, self.u_min), self.u_max)

    def commit(self, y_past: FloatArray, u: float) -> None:
        """Accept the sample: the new ``y_past`` and the applied command ``u`` (A)."""
        du = u - self.u_prev
        nt = self._t.size
        if self.du_past.size:
            du_new = du - float(self._t @ self.du_past[:nt]) if nt else du
            self.du_past = np.concatenate([[du_new], self.du_past[:-1]])
        self.y_past = y_past
        self.u_prev = u

    def track(self, u_applied: float) -> None:
        """The plant applied ``u_applied`` instead of the last command: correct Δu(t−1)."""
        u = check_range("u_applied", u_applied)
        delta = u - self.u_prev
        if self.du_past.size:  # the filter is linear with a leading 1: Δu_f(t−1) moves by δ
            self.du_past = self.du_past.copy()
            self.du_past[0] += delta
        self.u_prev = u


# ---------------------------------------------------------------------------- Gpc
class Gpc:
    """Unconstrained GPC for a fixed CARIMA model (paper eq. 41), evaluated from the CasADi graph.

    Parameters
    ----------
    model : Carima
        The prediction model (sizes na, nb, delay are taken from it).
    n1, n2 : int
        Cost rows ``n1 … n2`` (``1 ≤ n1 ≤ n2 ≤ N2_MAX = 100``; the paper: 4, 20;
        ``n1 = d + 1`` is sensible).
    nu : int
        Control horizon ``1 ≤ nu ≤ min(n2 − n1 + 1, NU_MAX = 15)`` (the paper: 7). The caps
        bound the build time (see :class:`GpcSettings`).
    move_weight : float
        λ ≥ 0 (the paper: 0.25).
    t_filter : array_like, optional
        Monic, stable T polynomial; then ``y_past``/``du_past`` must be the T-filtered
        histories (see :func:`t_filter_history`). Off by default.
    u_min, u_max : float
        Command limits of the sample protocol (:meth:`step`), A, ``u_min < u_max`` (default
        0 … 0.85 A, the rig's drive). The law itself (:meth:`increment`, :meth:`plan`, and
        the linear analysis) is the unconstrained eq. 41.

    Attributes
    ----------
    horizon : int
        Reference preview the sample protocol needs beyond t: ``n2`` samples.
    info : dict[str, float]
        Diagnostics of the last :meth:`step` (``du_law``: the law's Δu(t), A;
        ``measurement_ok``: 1, or 0 when a non-finite y was ignored).
    G : ndarray, shape (n2 − n1 + 1, nu)
        Step-response (dynamic) matrix.
    gain : ndarray, shape (n2 − n1 + 1,)
        First row ``K`` of ``(GᵀG + λI)⁻¹Gᵀ``; ``Δu(t) = K (w − f)``.
    E : tuple of ndarray
        ``E_1 … E_n2`` (``E_j`` has j coefficients, ascending powers of q⁻¹).
    F : ndarray, shape (n2, n_f)
        Row ``j − 1`` holds ``F_j``.
    Fy, Fu : ndarray
        Free response as ``f = Fy y_past + Fu du_past``.
    law : casadi.Function
        The symbolic law (see :class:`GpcGraph`); evaluate with ``theta=model.theta``.

    Notes
    -----
    A :class:`Gpc` follows the sample protocol of :func:`smampc.sim.simulate_closed_loop`
    (``reset()``, ``step(y, w_future) -> u``, ``horizon``, ``track(u_applied)``), so a law
    designed for a fixed model can be simulated as it is: :meth:`step` keeps the y and Δu
    histories (T-filtered when ``t_filter`` is set), applies ``u(t) = u(t−1) + Δu(t)`` and
    clips it to ``[u_min, u_max]``; the Δu history records the applied command (anti-windup).

    Examples
    --------
    >>> m = Carima([1.0, -0.8], [0.4, 0.6], dt=1.0)
    >>> c = Gpc(m, n1=1, n2=3, nu=3, move_weight=0.8)
    >>> np.round(c.gain, 4).tolist()
    [0.1334, 0.2859, 0.1471]

    The same law in closed loop on the model itself, following a step to 1 (output units):

    >>> from smampc.sim import LinearPlant, Step, simulate_closed_loop
    >>> c = Gpc(m, n1=1, n2=3, nu=3, move_weight=0.8, u_min=-10.0, u_max=10.0)
    >>> res = simulate_closed_loop(c, LinearPlant(m), Step(1.0, time=1.0), n_steps=30)
    >>> round(float(res.measured[-1]), 6)
    1.0
    """

    def __init__(
        self,
        model: Carima,
        *,
        n1: int,
        n2: int,
        nu: int,
        move_weight: float,
        t_filter: ArrayLike | None = None,
        u_min: float = 0.0,
        u_max: float = 0.85,
    ) -> None:
        if not isinstance(model, Carima):
            raise TypeError(f"model must be a smampc.model.Carima, got {type(model).__name__}")
        u_min = check_range("u_min", u_min)
        u_max = check_range("u_max", u_max, u_min, lo_open=True)
        self.model = model
        self.graph = gpc_graph(
            model.na, model.nb, model.delay, n1, n2, nu, move_weight, t_filter=t_filter
        )
        self.settings = self.graph.settings
        theta = model.theta
        self.G: FloatArray = np.array(self.graph.G(theta), dtype=float)
        Fy, Fu = self.graph.free_matrices(theta)
        self.Fy: FloatArray = np.array(Fy, dtype=float).reshape(self.settings.rows, -1)
        self.Fu: FloatArray = np.array(Fu, dtype=float).reshape(self.settings.rows, -1)
        zero_y = np.zeros(self.settings.n_y_past)
        zero_u = np.zeros(self.settings.n_du_past)
        out = self.graph.law(theta, zero_y, zero_u, np.zeros(self.settings.rows))
        self.gain: FloatArray = np.array(out[3], dtype=float).ravel()
        # plan = P (w − f): the full plan map, from the Jacobian of the same graph
        self._plan_map: FloatArray = np.array(
            self.graph.plan_matrix(theta), dtype=float
        ).reshape(self.settings.nu, self.settings.rows)
        E, F = self.graph.diophantine(theta)
        e = np.array(E, dtype=float).ravel()
        self.E: tuple[FloatArray, ...] = tuple(e[: j + 1].copy() for j in range(self.settings.n2))
        self.F: FloatArray = np.array(F, dtype=float).reshape(self.settings.n2, -1)
        if not (np.all(np.isfinite(self.G)) and np.all(np.isfinite(self.gain))):
            raise ValueError(
                "the GPC gain is not finite for this model (G rank-deficient with "
                f"move_weight={self.settings.move_weight:g}); use move_weight > 0"
            )
        self._sample = _SampleHistory(self.settings, u_min, u_max)
        self.info: dict[str, float] = {}

    @property
    def law(self) -> Any:
        """The symbolic law ``law(theta, y_past, du_past, w) -> (du, plan, f, gain)``."""
        return self.graph.law

    @property
    def theta(self) -> FloatArray:
        """The model's parameter vector (the ``theta`` input of :attr:`law`)."""
        return self.model.theta

    def _histories(self, y_past: ArrayLike, du_past: ArrayLike) -> tuple[FloatArray, FloatArray]:
        s = self.settings
        filt = " filtered by T" if s.nt else ""
        y = _history("y_past", y_past, s.n_y_past, f"y(t), y(t−1), …{filt}")
        du = _history("du_past", du_past, s.n_du_past, f"Δu(t−1), Δu(t−2), …{filt}")
        return y, du

    def free_response(self, y_past: ArrayLike, du_past: ArrayLike) -> FloatArray:
        """Free response f (prediction with future Δu = 0) over rows n1 … n2 (eqs. 32–36).

        Parameters
        ----------
        y_past : array_like
            ``y(t), y(t−1), …`` newest first, at least ``na + 1`` values (output units).
        du_past : array_like
            ``Δu(t−1), …`` newest first, at least ``nb + d − 1`` values (input units).

        Returns
        -------
        f : ndarray, shape (n2 − n1 + 1,)
        """
        y, du = self._histories(y_past, du_past)
        return np.asarray(self.Fy @ y + self.Fu @ du, dtype=float)

    def plan(self, y_past: ArrayLike, du_past: ArrayLike, w: ArrayLike) -> FloatArray:
        """The whole unconstrained plan ``Δũ = (GᵀG + λI)⁻¹Gᵀ(w − f)``, shape (nu,) (eq. 41)."""
        f = self.free_response(y_past, du_past)
        return np.asarray(self._plan_map @ (_reference(w, self.settings.rows) - f), dtype=float)

    def increment(self, y_past: ArrayLike, du_past: ArrayLike, w: ArrayLike) -> float:
        """The increment Δu(t) to apply as ``u(t) = u(t−1) + Δu(t)`` (eq. 41, first element).

        Parameters
        ----------
        y_past, du_past : array_like
            Histories, see :meth:`free_response`.
        w : float or array_like, shape (n2 − n1 + 1,)
            Reference over rows ``t+n1 … t+n2`` (a scalar means a constant reference).

        Returns
        -------
        float
            Δu(t) in input units (A).
        """
        f = self.free_response(y_past, du_past)
        return float(self.gain @ (_reference(w, self.settings.rows) - f))

    # ------------------------------------------------------------------ sample protocol
    @property
    def horizon(self) -> int:
        """Reference preview needed beyond t by :meth:`step`: ``n2`` samples."""
        return self.settings.n2

    @property
    def u_min(self) -> float:
        """Lower command limit of :meth:`step`, A."""
        return self._sample.u_min

    @property
    def u_max(self) -> float:
        """Upper command limit of :meth:`step`, A."""
        return self._sample.u_max

    @property
    def u_prev(self) -> float:
        """The last applied command, A."""
        return self._sample.u_prev

    def reset(self, u0: float | None = None) -> None:
        """Empty histories; the last command is ``u0`` (A, default ``u_min``).

        The first measurement after a reset is taken as the steady state before it (the
        y history is filled with it) and the Δu history is at rest, so a plant settled at
        ``u0`` starts bumplessly.
        """
        self._sample.reset(self.u_min if u0 is None else u0)
        self.info = {}

    def step(self, y: float, w_future: ArrayLike) -> float:
        """One sample: measurement ``y`` and preview ``w_future[k] = r(t+k)`` → u(t) (A).

        ``u(t) = clip(u(t−1) + Δu(t), u_min, u_max)`` with Δu(t) from :meth:`increment` on
        the kept histories and ``w_future[n1 : n2 + 1]``. ``w_future`` needs at least
        ``n2 + 1`` values (``ValueError`` otherwise; values beyond are ignored). A non-finite
        ``y`` changes no state and the last command is held.
        """
        w = self._sample.preview(w_future)
        try:
            y_in = float(y)
        except (TypeError, ValueError):
            y_in = math.nan
        if not math.isfinite(y_in):
            self.info = {"du_law": 0.0, "measurement_ok": 0.0}
            return self._sample.u_prev
        y_past = self._sample.candidate(y_in)
        du = self.increment(y_past, self._sample.du_past, w)
        u = self._sample.u_prev if not math.isfinite(du) else self._sample.u_prev + du
        u = self._sample.clip(u)
        self._sample.commit(y_past, u)
        self.info = {"du_law": du, "measurement_ok": 1.0}
        return u

    def track(self, u_applied: float) -> None:
        """The plant applied ``u_applied`` (A) instead of the last command: record that."""
        self._sample.track(u_applied)

    def __repr__(self) -> str:
        s = self.settings
        return (
            f"Gpc({self.model!r}, n1={s.n1}, n2={s.n2}, nu={s.nu}, "
            f"move_weight={s.move_weight:g}, t_filter={list(s.t_filter)})"
        )
