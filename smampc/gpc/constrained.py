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
  increments and the band's nearest points, see :mod:`smampc.gpc.qp`): the same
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
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import osqp
from numpy.typing import ArrayLike, NDArray
from scipy import sparse

from smampc._lib.validation import check_array, check_int, check_range
from smampc.exceptions import SettingsError, SettingsTypeError
from smampc.gpc.graph import GpcGraph, build_gpc_graph
from smampc.gpc.history import SampleHistory, check_history, check_reference
from smampc.gpc.law import apply_increment
from smampc.gpc.prediction import check_t_filter
from smampc.gpc.qp import QpLayout, SoftOutputBand, build_qp
from smampc.gpc.settings import GpcSettings, design_keywords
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
        qp = build_qp(self.graph, u_min=self.u_min, u_max=self.u_max, du_max=self.du_max,
                      y_soft=self.y_soft)
        self._layout: QpLayout = qp.layout
        self.qp_matrices, self.qp_vectors, self.qp_data = qp.matrices, qp.vectors, qp.data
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
        return cls(model, **design_keywords(model, settings), **limits)

    # ------------------------------------------------------------------ QP construction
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
        status, status_val, iters = "not solved", 0, 0
        reason = self._data_problem(q, l, u)  # failure policy, step 1
        if reason:
            status = f"not solved: {reason}"
        else:
            x, status, status_val, iters = self._solve(q, l, u, cold)
            reason = self._rejection(x, status, status_val, l, u)  # step 2
        if not reason:
            self.last_plan = self._layout.plan(x, s.nu)
            self._plan_age = 0
            self._cold = False
            self.last_info = SolveInfo(status, status_val, Fallback.NONE, cold, iters)
            return self._clip(float(self.last_plan[0]), u_prev)
        self._cold = True  # step 4: the next solve starts cold
        self._plan_age += 1
        level, du_out = self._fallback(y, du, w_arr, u_prev)  # step 3
        self.last_info = SolveInfo(status, status_val, level, cold, iters, reason)
        return du_out

    def _data_problem(self, q: FloatArray, l: FloatArray, u: FloatArray) -> str:
        """Failure policy, step 1: why the QP data must not be solved ("" when they may)."""
        if not self._matrices_ok:
            return "P or A not finite (model)"
        if not np.all(np.isfinite(q)):
            return "q not finite"
        if np.any(np.isnan(l)) or np.any(np.isnan(u)):
            return "l or u is NaN"
        if np.any(l > u):
            return "l > u"
        return ""

    def _solve(
        self, q: FloatArray, l: FloatArray, u: FloatArray, cold: bool
    ) -> tuple[FloatArray, str, int, int]:
        """One OSQP solve (cold: x = y = 0 and the initial ρ): ``(x, status, status_val, iter)``."""
        solver = self._solver
        if cold:
            solver.update_settings(rho=self.solver_settings.rho)
            solver.warm_start(x=np.zeros(self._layout.nz), y=np.zeros(self._layout.nc))
        solver.update(q=q, l=l, u=u)
        res = solver.solve(raise_error=False)
        x = np.asarray(res.x, dtype=float)
        return x, str(res.info.status), int(res.info.status_val), int(res.info.iter)

    def _rejection(
        self, x: FloatArray, status: str, status_val: int, l: FloatArray, u: FloatArray
    ) -> str:
        """Failure policy, step 2: why a solution is not accepted ("" when it is).

        Accepted: status *solved* (or *solved inaccurate* with ``accept_inaccurate``), every
        entry finite, constraints met to ``feasibility_tol`` (checked here, not by OSQP).
        """
        ok_status = {int(osqp.SolverStatus.OSQP_SOLVED)}
        if self.solver_settings.accept_inaccurate:
            ok_status.add(int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE))
        if status_val not in ok_status:
            return f"status {status!r}"
        if x.shape != (self._layout.nz,) or not np.all(np.isfinite(x)):
            return "non-finite solution"
        viol = self._violation(x, l, u)
        if viol > self.solver_settings.feasibility_tol:
            return f"constraint violation {viol:.3g}"
        return ""

    def _fallback(
        self, y: FloatArray, du: FloatArray, w: FloatArray, u_prev: float
    ) -> tuple[Fallback, float]:
        """Failure policy, step 3: the first finite rule of the fallback chain.

        (1) the closed-form increment (eq. 41 on the same graph) clipped to the limits; (2) the
        previous accepted plan shifted by the samples since it was computed, clipped; (3) zero
        current, ``Δu = −u_prev``.
        """
        du_cf = float(self.graph.law(self._theta, y, du, w)[0])
        if np.isfinite(du_cf):
            return Fallback.CLIPPED_CLOSED_FORM, self._clip(du_cf, u_prev)
        if self.last_plan is not None and self._plan_age < self.settings.nu:
            return Fallback.SHIFTED_PLAN, self._clip(float(self.last_plan[self._plan_age]), u_prev)
        return Fallback.ZERO_CURRENT, -u_prev

    def __repr__(self) -> str:
        s = self.settings
        return (
            f"ConstrainedGpc({self.model!r}, n1={s.n1}, n2={s.n2}, nu={s.nu}, "
            f"move_weight={s.move_weight:g}, u_min={self.u_min:g}, u_max={self.u_max:g}, "
            f"du_max={self.du_max}, y_soft={self.y_soft})"
        )
