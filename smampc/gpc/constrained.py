"""Current-limited GPC: the cost of paper eq. 41 as a QP in the Nu increments, solved by OSQP.

The paper's unconstrained law asks for negative current, which an SMA drive cannot give; this
module minimises the same cost

``J(Δũ) = ‖G Δũ + f − w‖² + λ‖Δũ‖²``  (+ slack penalties)

subject to, over the control horizon i = 0 … nu − 1,

* ``u_min ≤ u(t+i) = u(t−1) + Σ_(k≤i) Δu(t+k) ≤ u_max`` (hard; default 0 … 0.85 A),
* ``|Δu(t+i)| ≤ du_max`` (hard, optional),
* ``y_lo − s_j ≤ ŷ(t+j) ≤ y_hi + s_j``, ``s_j ≥ 0`` (soft output band, optional: hard output
  limits make the QP infeasible in closed loop). With a quadratic slack weight only (the
  default), the QP is posed in variables whose constraints are all bounds (the cumulative
  increments and the band's nearest points, see ``ConstrainedGpc._build_band_qp``): the same
  minimiser, and OSQP converges in far fewer iterations (the counts are in the README).

The QP data are CasADi Functions built on the very graph of :func:`smampc.gpc.gpc_graph`
(``qp_matrices(theta) -> (Px, Ax)`` and ``qp_vectors(theta, y_past, du_past, w, u_prev) ->
(q, l, u)``; the closed-form fallback is the graph's ``law``); OSQP is set up once, updated
every step (``q``, ``l``, ``u``; ``Px``, ``Ax`` when the model changes) and warm-started
from the previous solution while the model is unchanged; a new model (``update_model``) and
any failure make the next solve a cold start, so with an adapting model most solves are cold
(the counts are in the README) — a deliberate choice: the old iterate belongs to another QP,
and the C variant solves exactly anyway.

Failure policy
---------------------------------------------
1. Before solving: ``Px``, ``Ax``, ``q`` must be finite, ``l`` and ``u`` free of NaN and
   ``l ≤ u``; otherwise the solver is not called.
2. A solution is accepted only if its status is *solved* (or *solved inaccurate* when
   ``OsqpSettings.accept_inaccurate``, the default), every entry of x is finite, and it
   satisfies the constraints to ``OsqpSettings.feasibility_tol``, checked here independently of
   OSQP. The accepted first move is then clipped onto the hard limits (removing OSQP's
   ε-level violations).
3. Otherwise the fallback chain, first finite entry wins: (1) the closed-form GPC increment
   clipped to the limits; (2) the previous accepted plan, shifted by the number of samples since
   it was computed, clipped; (3) zero current, ``Δu = −u_prev``.
4. After any failure the next solve is a cold start (x = y = 0 and the initial ρ), so a poisoned
   iterate is never reused.

The status and fallback level are recorded every step in :attr:`ConstrainedGpc.last_info`.
Clipping order: the increment is clipped to ``±du_max`` first, then ``u`` to
``[u_min, u_max]``; the current limit wins over the slew limit when both cannot hold.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, fields
from typing import Any

import casadi as ca
import numpy as np
import osqp
from numpy.typing import ArrayLike, NDArray
from scipy import sparse

from smampc._lib.validation import check_array, check_int, check_range
from smampc.exceptions import SettingsError, SettingsTypeError
from smampc.gpc.graph import GpcGraph, build_gpc_graph
from smampc.gpc.history import SampleHistory, check_history, check_reference
from smampc.gpc.law import apply_increment, qp_cost
from smampc.gpc.prediction import check_t_filter
from smampc.gpc.settings import GpcSettings
from smampc.model import Carima, check_structure
from smampc.safety.state_ranges import DRIVE_CURRENT_MAX

__all__ = [
    "ConstrainedGpc",
    "Fallback",
    "OsqpSettings",
    "SoftOutputBand",
    "SolveInfo",
]

FloatArray = NDArray[np.float64]


class Fallback(enum.IntEnum):
    """Which rule produced the applied increment (0 = the QP solution)."""

    NONE = 0
    CLIPPED_CLOSED_FORM = 1
    SHIFTED_PLAN = 2
    ZERO_CURRENT = 3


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


@dataclass(frozen=True)
class OsqpSettings:
    """OSQP settings and the acceptance rule (validated, frozen).

    Parameters
    ----------
    eps_abs, eps_rel : float
        OSQP termination tolerances, > 0.
    max_iter : int
        Iteration cap ≥ 1 (bounds the time per step).
    time_limit : float
        Seconds, ≥ 0 (0 = none).
    polishing : bool
        OSQP solution polishing (off by default: OSQP 1.1 prints "Polishing not needed" to
        stdout whenever no constraint is active, whatever ``verbose`` says).
    rho : float
        Initial ADMM step, > 0 (also restored on every cold start).
    check_termination : int
        Check the termination criteria every this many iterations (≥ 1).
    accept_inaccurate : bool
        Accept status *solved inaccurate* (still subject to the independent feasibility check).
    feasibility_tol : float
        Largest constraint violation accepted in a solution (constraint units, A), > 0.
    adaptive_rho_interval : int
        Iterations between OSQP's ρ updates (≥ 0). The default 25 makes every solve
        repeatable; 0 lets OSQP choose the interval from its measured setup time, which makes
        results depend on machine load (a "solved" answer can then differ between two runs).
    """

    eps_abs: float = 1e-7
    eps_rel: float = 1e-7
    max_iter: int = 4000
    time_limit: float = 0.0
    polishing: bool = False
    rho: float = 0.1
    check_termination: int = 10
    accept_inaccurate: bool = True
    feasibility_tol: float = 1e-4
    adaptive_rho_interval: int = 25

    def __post_init__(self) -> None:
        for name in ("eps_abs", "eps_rel", "rho", "feasibility_tol"):
            object.__setattr__(
                self, name, check_range(name, getattr(self, name), 0.0, lo_open=True)
            )
        object.__setattr__(self, "time_limit", check_range("time_limit", self.time_limit, 0.0))
        object.__setattr__(self, "max_iter", check_int("max_iter", self.max_iter, 1))
        object.__setattr__(
            self,
            "adaptive_rho_interval",
            check_int("adaptive_rho_interval", self.adaptive_rho_interval, 0),
        )
        object.__setattr__(
            self, "check_termination", check_int("check_termination", self.check_termination, 1)
        )
        for name in ("polishing", "accept_inaccurate"):
            if not isinstance(getattr(self, name), bool):
                raise SettingsTypeError(f"{name}={getattr(self, name)!r} must be a bool")

    def solver_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``osqp.OSQP.setup``.

        Returns
        -------
        dict
            These settings without the acceptance rule, plus ``verbose=False`` and
            ``warm_starting=True``.
        """
        kw = {f.name: getattr(self, f.name) for f in fields(self)}
        kw.pop("accept_inaccurate")
        kw.pop("feasibility_tol")
        if kw["time_limit"] == 0.0:
            kw.pop("time_limit")  # OSQP's own default: no limit
        return {**kw, "verbose": False, "warm_starting": True}


@dataclass(frozen=True)
class SolveInfo:
    """What happened in one :meth:`ConstrainedGpc.increment` call.

    Attributes
    ----------
    status : str
        OSQP status name (``"solved"``, ``"maximum iterations reached"``, …), or
        ``"not solved: <reason>"`` when the data check failed before solving.
    status_val : int
        OSQP status value (``osqp.SolverStatus``), 0 when the solver was not called.
    fallback : Fallback
        0 when the QP solution was applied, else the fallback rule used.
    cold_start : bool
        Whether this solve started cold (first solve, or after a failure).
    iterations : int
        OSQP iterations (0 when not called).
    reason : str
        Why the QP solution was rejected (empty when accepted).
    """

    status: str
    status_val: int
    fallback: Fallback
    cold_start: bool
    iterations: int
    reason: str = ""


def _dense_upper_pattern(n: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(rows, cols) of the upper triangle of an n × n matrix in CSC order."""
    rows = [i for j in range(n) for i in range(j + 1)]
    cols = [j for j in range(n) for _ in range(j + 1)]
    return np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class _QpLayout:
    """Fixed sparsity of the QP: variables z = [Δũ (nu); s (ns)]."""

    nz: int
    nc: int
    p_rows: NDArray[np.int64]
    p_cols: NDArray[np.int64]
    a_rows: NDArray[np.int64]
    a_cols: NDArray[np.int64]
    a_blocks: dict[str, slice] = field(default_factory=dict)
    #: the first nu variables are the cumulative increments c (Δũ = L⁻¹c), not Δũ
    cumulative: bool = False

    def plan(self, z: FloatArray, nu: int) -> FloatArray:
        """The increments Δũ (shape (nu,)) of a solution z."""
        x = np.array(z[:nu], dtype=float)
        if self.cumulative:
            x[1:] = x[1:] - z[: nu - 1]
        return x


class ConstrainedGpc:
    """GPC with current (and optional slew and soft output) limits solved as a QP by OSQP.

    Parameters
    ----------
    model : Carima
        Prediction model.
    n1, n2, nu, move_weight, t_filter
        As for :class:`smampc.gpc.Gpc` (the paper: 4, 20, 7, 0.25, none), including the caps
        ``n2 ≤ N2_MAX = 100`` and ``nu ≤ NU_MAX = 15`` (here with the QP on top; build times: see
        :class:`smampc.gpc.GpcSettings`).
    u_min, u_max : float
        Hard current limits in A, ``u_min < u_max ≤ 5`` (default 0 … 0.85 A; the bound is the
        drive's range, :data:`smampc.safety.state_ranges.DRIVE_CURRENT_MAX`).
    du_max : float, optional
        Hard limit on ``|Δu|`` per sample (A), > 0.
    y_soft : SoftOutputBand, optional
        Soft output band (slack variables, one per cost row).
    solver : OsqpSettings, optional
        OSQP settings and acceptance rule.

    Attributes
    ----------
    qp_matrices : casadi.Function
        ``qp_matrices(theta) -> (Px, Ax)``: the nonzeros of P (upper triangle) and A in the
        fixed CSC patterns ``qp_pattern()`` (used when the model changes).
    qp_vectors : casadi.Function
        ``qp_vectors(theta, y_past, du_past, w, u_prev) -> (q, l, u)`` (every step).
    qp_data : casadi.Function
        ``qp_data(theta, y_past, du_past, w, u_prev) -> (Px, q, Ax, l, u)``: the whole QP in one
        Function (for the adaptive loop and code generation).
    last_info : SolveInfo or None
        Status and fallback of the latest :meth:`increment`.
    last_plan : ndarray, shape (nu,), or None
        The accepted QP plan of the latest successful solve.
    horizon : int
        Reference preview the sample protocol needs beyond t: ``n2`` samples.
    info : dict[str, float]
        Diagnostics of the last :meth:`step`: ``du_law`` (A), ``qp_status`` (OSQP's status
        value), ``qp_fallback`` (:class:`Fallback` level), ``measurement_ok``.

    Notes
    -----
    Like :class:`smampc.gpc.Gpc`, a :class:`ConstrainedGpc` follows the sample protocol of
    :func:`smampc.sim.simulate_closed_loop` (``reset()``, ``step(y, w_future) -> u``,
    ``horizon``, ``track(u_applied)``): :meth:`step` keeps the histories and ``u_prev``
    and applies ``u(t) = u(t−1) + Δu(t)`` with Δu(t) from :meth:`increment`.
    """

    def __init__(
        self,
        model: Carima,
        *,
        n1: int,
        n2: int,
        nu: int,
        move_weight: float,
        u_min: float = 0.0,
        u_max: float = 0.85,
        du_max: float | None = None,
        y_soft: SoftOutputBand | None = None,
        t_filter: ArrayLike | None = None,
        solver: OsqpSettings | None = None,
    ) -> None:
        if not isinstance(model, Carima):
            raise SettingsTypeError(
                f"model must be a smampc.model.Carima, got {type(model).__name__}")
        self.u_min = check_range("u_min", u_min)
        self.u_max = check_range("u_max", u_max, self.u_min, DRIVE_CURRENT_MAX, lo_open=True)
        self.du_max = None if du_max is None else check_range("du_max", du_max, 0.0, lo_open=True)
        if y_soft is not None and not isinstance(y_soft, SoftOutputBand):
            raise SettingsTypeError(
                f"y_soft must be a SoftOutputBand, got {type(y_soft).__name__}")
        self.y_soft = y_soft
        if solver is not None and not isinstance(solver, OsqpSettings):
            raise SettingsTypeError(
                f"solver must be an OsqpSettings, got {type(solver).__name__}")
        self.solver_settings = solver if solver is not None else OsqpSettings()
        self.settings: GpcSettings = GpcSettings(
            model.na, model.nb, model.delay, n1, n2, nu, move_weight, check_t_filter(t_filter))
        self.graph: GpcGraph = build_gpc_graph(self.settings)
        self.model = model
        self._layout, self.qp_matrices, self.qp_vectors = self._build_qp()
        self._theta = model.theta.copy()
        self._solver: Any = None
        self._matrices_ok = False
        self.last_info: SolveInfo | None = None
        self.last_plan: FloatArray | None = None
        self._plan_age = 0
        self._cold = True
        self._set_matrices(self._theta)
        self._sample = SampleHistory(self.settings, self.u_min, self.u_max)
        self.info: dict[str, float] = {}

    @classmethod
    def from_settings(
        cls, model: Carima, settings: GpcSettings, **limits: Any
    ) -> ConstrainedGpc:
        """The current-limited GPC of a design given as one :class:`~smampc.gpc.GpcSettings`.

        Parameters
        ----------
        model : Carima
            The prediction model; its ``(na, nb, delay)`` must be the design's.
        settings : GpcSettings
            Horizons, move weight and T filter (its sizes are checked against the model).
        **limits
            ``u_min``, ``u_max``, ``du_max``, ``y_soft``, ``solver``, as for the constructor.

        Returns
        -------
        ConstrainedGpc

        Raises
        ------
        SettingsError
            If the model's structure differs from the design's.
        """
        if not isinstance(settings, GpcSettings):
            raise SettingsTypeError(
                f"settings must be a GpcSettings, got {type(settings).__name__}")
        s = settings
        check_structure("model", model, na=s.na, nb=s.nb, delay=s.delay,
                        wanted="the settings ask for")
        return cls(model, n1=s.n1, n2=s.n2, nu=s.nu, move_weight=s.move_weight,
                   t_filter=s.t_filter, **limits)

    # ------------------------------------------------------------------ QP construction
    def _build_qp(self) -> tuple[_QpLayout, Any, Any]:
        if self.y_soft is not None and self.y_soft.linear_weight == 0.0:
            return self._build_band_qp()
        s = self.settings
        sym = self.graph.sym
        nu, rows = s.nu, s.rows
        ns = rows if self.y_soft is not None else 0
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
            assert self.y_soft is not None
            Pm[nu:, nu:] = 2.0 * self.y_soft.weight * ca.SX.eye(ns)
            qv.append(self.y_soft.linear_weight * ca.SX.ones(ns))
        # Constraints: cumulative current, slew, soft output band
        blocks: dict[str, slice] = {}
        a_parts: list[ca.SX] = []
        lo: list[Any] = []
        hi: list[Any] = []
        n = 0
        L = ca.SX(np.tril(np.ones((nu, nu))))
        a_parts.append(ca.horzcat(L, ca.SX(nu, ns)))
        lo.append((self.u_min - u_prev) * ca.SX.ones(nu))
        hi.append((self.u_max - u_prev) * ca.SX.ones(nu))
        blocks["current"] = slice(n, n + nu)
        n += nu
        if self.du_max is not None:
            a_parts.append(ca.horzcat(ca.SX.eye(nu), ca.SX(nu, ns)))
            lo.append(-self.du_max * ca.SX.ones(nu))
            hi.append(self.du_max * ca.SX.ones(nu))
            blocks["slew"] = slice(n, n + nu)
            n += nu
        if ns:
            assert self.y_soft is not None
            eye = ca.SX.eye(ns)
            a_parts.append(ca.horzcat(G, -eye))  # G x − s ≤ y_hi − f
            lo.append(-inf * ca.SX.ones(rows))
            hi.append(self.y_soft.upper - f)
            a_parts.append(ca.horzcat(G, eye))  # G x + s ≥ y_lo − f
            lo.append(self.y_soft.lower - f)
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
        layout = _QpLayout(nz, n, p_rows, p_cols, a_rows.astype(np.int64),
                           a_cols.astype(np.int64), blocks)
        self.qp_data = qp_data
        return layout, qp_matrices, qp_vectors

    def _build_band_qp(self) -> tuple[_QpLayout, Any, Any]:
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
        s = self.settings
        sym = self.graph.sym
        assert self.y_soft is not None
        nu, rows = s.nu, s.rows
        nz = nu + rows
        theta, y_past, du_past, w = sym["theta"], sym["y_past"], sym["du_past"], sym["w"]
        u_prev = ca.SX.sym("u_prev")
        G, f = sym["G"], sym["f"]
        lam, rho = s.move_weight, self.y_soft.weight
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
        lo: list[Any] = [(self.u_min - u_prev) * ca.SX.ones(nu)]
        hi: list[Any] = [(self.u_max - u_prev) * ca.SX.ones(nu)]
        blocks["current"] = slice(0, nu)
        n = nu
        if self.du_max is not None:
            a_parts.append(ca.horzcat(Li, ca.SX(nu, rows)))
            lo.append(-self.du_max * ca.SX.ones(nu))
            hi.append(self.du_max * ca.SX.ones(nu))
            blocks["slew"] = slice(n, n + nu)
            n += nu
        a_parts.append(ca.horzcat(ca.SX(rows, nu), ca.SX.eye(rows)))
        ones = ca.SX.ones(rows)
        lo.append(self.y_soft.lower - f if math.isfinite(self.y_soft.lower) else -inf * ones)
        hi.append(self.y_soft.upper - f if math.isfinite(self.y_soft.upper) else inf * ones)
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
        self.qp_data = ca.Function("cgpc_qp_data", args,
                                   [Px, qv, Ax, ca.vertcat(*lo), ca.vertcat(*hi)], names,
                                   ["Px", "q", "Ax", "l", "u"], opts)
        layout = _QpLayout(nz, n, p_rows.astype(np.int64), p_cols.astype(np.int64),
                           a_rows.astype(np.int64), a_cols.astype(np.int64), blocks,
                           cumulative=True)
        return layout, qp_matrices, qp_vectors

    def _csc(self, rows: NDArray[np.int64], cols: NDArray[np.int64], vals: FloatArray,
             shape: tuple[int, int]) -> sparse.csc_matrix:
        indptr = np.searchsorted(cols, np.arange(shape[1] + 1)).astype(np.int64)
        return sparse.csc_matrix((vals, rows, indptr), shape=shape)

    def _set_matrices(self, theta: FloatArray) -> None:
        lay = self._layout
        Px, Ax = (np.array(v, dtype=float).ravel() for v in self.qp_matrices(theta))
        self._matrices_ok = bool(np.all(np.isfinite(Px)) and np.all(np.isfinite(Ax)))
        if not self._matrices_ok:
            return
        if self._solver is None:
            P = self._csc(lay.p_rows, lay.p_cols, Px, (lay.nz, lay.nz))
            A = self._csc(lay.a_rows, lay.a_cols, Ax, (lay.nc, lay.nz))
            self._solver = osqp.OSQP()
            self._solver.setup(P, np.zeros(lay.nz), A, np.full(lay.nc, -np.inf),
                               np.full(lay.nc, np.inf), **self.solver_settings.solver_kwargs())
        else:
            self._solver.update(Px=Px, Ax=Ax)
        self._A = self._csc(lay.a_rows, lay.a_cols, Ax, (lay.nc, lay.nz))

    # ------------------------------------------------------------------ public API
    def qp_pattern(self) -> tuple[sparse.csc_matrix, sparse.csc_matrix]:
        """The sparsity patterns of P (upper triangle) and A as CSC matrices of ones.

        ``Px``/``Ax`` from :attr:`qp_data` are the ``.data`` arrays of these patterns.

        Returns
        -------
        P : scipy.sparse.csc_matrix, shape (nz, nz)
        A : scipy.sparse.csc_matrix, shape (nc, nz)
        """
        lay = self._layout
        P = self._csc(lay.p_rows, lay.p_cols, np.ones(lay.p_rows.size), (lay.nz, lay.nz))
        A = self._csc(lay.a_rows, lay.a_cols, np.ones(lay.a_rows.size), (lay.nc, lay.nz))
        return P, A

    @property
    def theta(self) -> FloatArray:
        """Parameter vector of the current prediction model."""
        return self._theta.copy()

    def update_model(self, model_or_theta: Carima | ArrayLike) -> None:
        """Replace the prediction model (adaptive use): updates ``Px``/``Ax`` in OSQP.

        Parameters
        ----------
        model_or_theta : Carima or array_like, shape (na + nb,)
            A model with the same sizes and delay, or its θ. A non-finite θ is accepted and
            makes every following step use the fallback chain until a finite one arrives.

        Raises
        ------
        SettingsError
            If the model's structure or θ's length differs from the design's.
        """
        s = self.settings
        if isinstance(model_or_theta, Carima):
            m = check_structure("model", model_or_theta, na=s.na, nb=s.nb, delay=s.delay)
            theta = m.theta
        else:
            theta = check_array("theta", model_or_theta, finite=False)
            if theta.shape[0] != s.na + s.nb:
                raise SettingsError(
                    f"theta has {theta.shape[0]} values; {s.na + s.nb} expected")
        self._theta = np.array(theta, dtype=float)
        self._set_matrices(self._theta)
        self._cold = True

    def reset(self, u0: float | None = None) -> None:
        """Forget the stored plan and the last status; the next solve is a cold start.

        For the sample protocol (:meth:`step`) also empty the histories and set the last
        command to ``u0`` (A, default ``u_min``), as :meth:`smampc.gpc.Gpc.reset`.

        Parameters
        ----------
        u0 : float, optional
            Command (A) taken as applied before the first sample, in ``[u_min, u_max]``.
        """
        self.last_info = None
        self.last_plan = None
        self._plan_age = 0
        self._cold = True
        self._sample.reset(self.u_min if u0 is None else u0)
        self.info = {}

    @property
    def horizon(self) -> int:
        """Reference preview needed beyond t by :meth:`step`: ``n2`` samples."""
        return self.settings.n2

    @property
    def u_prev(self) -> float:
        """The last command applied through :meth:`step`, A."""
        return self._sample.u_prev

    def step(self, y: float, w_future: ArrayLike) -> float:
        """One sample: measurement ``y`` (mm) and preview ``w_future[k] = r(t+k)`` → u(t) (A).

        ``u(t) = u(t−1) + Δu(t)`` with Δu(t) from :meth:`increment` (QP or fallback chain)
        on the kept histories and ``w_future[n1 : n2 + 1]``; the command is finite and inside
        ``[u_min, u_max]``. ``w_future`` needs at least ``n2 + 1`` values. A non-finite ``y``
        changes no state and the last command is held.

        Parameters
        ----------
        y : float
            Measurement y(t) (mm).
        w_future : array_like, shape (≥ n2 + 1,)
            ``w_future[k] = r(t+k)`` (mm).

        Returns
        -------
        float
            u(t) (A), finite and within ``[u_min, u_max]``.

        Raises
        ------
        InputError
            If ``w_future`` has fewer than ``n2 + 1`` values.
        """
        w = self._sample.preview(w_future)
        try:
            y_in = float(y)
        except (TypeError, ValueError):
            y_in = math.nan
        if not math.isfinite(y_in):
            self.info = {"du_law": 0.0, "qp_status": 0.0, "qp_fallback": 0.0,
                         "measurement_ok": 0.0}
            return self._sample.u_prev
        y_past = self._sample.candidate(y_in)
        u_prev = self._sample.u_prev
        du = self.increment(y_past, self._sample.du_past, w, u_prev=u_prev)
        u = self._sample.clip(apply_increment(u_prev, du) if math.isfinite(du) else 0.0)
        self._sample.commit(y_past, u)
        qi = self.last_info
        self.info = {
            "du_law": du,
            "qp_status": float(qi.status_val) if qi is not None else 0.0,
            "qp_fallback": float(qi.fallback) if qi is not None else 0.0,
            "measurement_ok": 1.0,
        }
        return u

    def track(self, u_applied: float) -> None:
        """The plant applied ``u_applied`` instead of the last command: record that.

        Parameters
        ----------
        u_applied : float
            The command actually applied (A), finite.
        """
        self._sample.track(u_applied)

    def _clip(self, du: float, u_prev: float) -> float:
        if self.du_max is not None:
            du = min(max(du, -self.du_max), self.du_max)
        u = min(max(u_prev + du, self.u_min), self.u_max)
        return u - u_prev

    def _violation(self, z: FloatArray, l: FloatArray, u: FloatArray) -> float:
        Az = self._A @ z
        with np.errstate(invalid="ignore"):
            v = np.maximum(np.maximum(l - Az, Az - u), 0.0)
        return float(np.max(v)) if v.size else 0.0

    def increment(
        self, y_past: ArrayLike, du_past: ArrayLike, w: ArrayLike, *, u_prev: float
    ) -> float:
        """Δu(t) from the QP (or the fallback chain), to apply as ``u(t) = u_prev + Δu(t)``.

        Parameters
        ----------
        y_past : array_like
            ``y(t), y(t−1), …`` newest first (mm), at least ``na + 1`` values (filtered by T
            if a T filter is set). Non-finite values are not an error: they lead to a fallback.
        du_past : array_like
            ``Δu(t−1), …`` newest first (A), at least ``nb + d − 1`` values.
        w : float or array_like, shape (n2 − n1 + 1,)
            Reference over rows n1 … n2 (mm); a scalar is a constant reference.
        u_prev : float
            The current applied at t − 1 (A); must be finite.

        Returns
        -------
        float
            Δu(t) in A; ``u_prev + Δu(t)`` is finite and within ``[u_min, u_max]`` (and
            ``|Δu| ≤ du_max``) except for fallback 3 (zero current), which returns ``−u_prev``.

        Raises
        ------
        InputError
            If a history is too short or w has the wrong length.
        SettingsError
            If u_prev is not finite.
        """
        s = self.settings
        u_prev = check_range("u_prev", u_prev)
        y = check_history("y_past", y_past, s.n_y_past, "y(t), y(t−1), …", finite=False)
        du = check_history("du_past", du_past, s.n_du_past, "Δu(t−1), Δu(t−2), …", finite=False)
        w_arr = check_reference(w, s.rows, finite=False)
        q, l, u = (
            np.array(v, dtype=float).ravel()
            for v in self.qp_vectors(self._theta, y, du, w_arr, u_prev)
        )
        cold = self._cold
        reason = ""
        status, status_val, iters = "not solved", 0, 0
        if not self._matrices_ok:
            reason = "P or A not finite (model)"
        elif not np.all(np.isfinite(q)):
            reason = "q not finite"
        elif np.any(np.isnan(l)) or np.any(np.isnan(u)):
            reason = "l or u is NaN"
        elif np.any(l > u):
            reason = "l > u"
        if reason:
            status = f"not solved: {reason}"
        else:
            solver = self._solver
            if cold:
                solver.update_settings(rho=self.solver_settings.rho)
                solver.warm_start(x=np.zeros(self._layout.nz), y=np.zeros(self._layout.nc))
            solver.update(q=q, l=l, u=u)
            res = solver.solve(raise_error=False)
            status_val = int(res.info.status_val)
            status = str(res.info.status)
            iters = int(res.info.iter)
            x = np.asarray(res.x, dtype=float)
            ok_status = {int(osqp.SolverStatus.OSQP_SOLVED)}
            if self.solver_settings.accept_inaccurate:
                ok_status.add(int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE))
            if status_val not in ok_status:
                reason = f"status {status!r}"
            elif x.shape != (self._layout.nz,) or not np.all(np.isfinite(x)):
                reason = "non-finite solution"
            else:
                viol = self._violation(x, l, u)
                if viol > self.solver_settings.feasibility_tol:
                    reason = f"constraint violation {viol:.3g}"
        if not reason:
            self.last_plan = self._layout.plan(x, s.nu)
            self._plan_age = 0
            self._cold = False
            self.last_info = SolveInfo(status, status_val, Fallback.NONE, cold, iters)
            return self._clip(float(self.last_plan[0]), u_prev)
        # ---- fallback chain
        self._cold = True
        self._plan_age += 1
        du_cf = float(self.graph.law(self._theta, y, du, w_arr)[0])  # closed form, same graph
        if np.isfinite(du_cf):
            level, du_out = Fallback.CLIPPED_CLOSED_FORM, self._clip(du_cf, u_prev)
        elif self.last_plan is not None and self._plan_age < s.nu:
            level = Fallback.SHIFTED_PLAN
            du_out = self._clip(float(self.last_plan[self._plan_age]), u_prev)
        else:
            level, du_out = Fallback.ZERO_CURRENT, -u_prev
        self.last_info = SolveInfo(status, status_val, level, cold, iters, reason)
        return du_out

    def __repr__(self) -> str:
        s = self.settings
        return (
            f"ConstrainedGpc({self.model!r}, n1={s.n1}, n2={s.n2}, nu={s.nu}, "
            f"move_weight={s.move_weight:g}, u_min={self.u_min:g}, u_max={self.u_max:g}, "
            f"du_max={self.du_max}, y_soft={self.y_soft})"
        )
