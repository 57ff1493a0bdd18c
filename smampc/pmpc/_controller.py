"""Physics-model predictive control of the SMA wire (``PhysicsMpc``).

The receding-horizon structure of GPC — preview of the reference, a move weight, the current
box — with the CARIMA predictor replaced by the wire's own physics (a NEPSAC/EPSAC-style
nonlinear GPC): the thermal–phase model of :mod:`smampc.estimation` predicts the position
over ``N`` samples from the EKF's state estimate. The predictor carries the wire's reversal
memory (return-point memory and wiping-out, the simulator's turning-point model): every
prediction over the horizon starts from the EKF's current memory and advances it once per
sample exactly as the EKF (and the simulator) does, so a plan that cuts the current after a
heating move sees the dead band it enters, and a plan that re-heats after a cooling move sees
the loop close at its reversal point. Each sample:

1. **validate** the measurement (finite, inside ``[y_min, y_max]``); an invalid sample is
   not given to the estimator and holds the command; ``latch_after`` consecutive invalid
   samples latch a fault (0 A until :meth:`PhysicsMpc.rearm`);
2. **estimate**: EKF predict with the current applied over the last period, update with the
   valid measurement (innovation gate); a diverged filter (innovation statistics) is
   restarted from the measurement and the command held for that sample (``info["healthy"]
   = 0``, so a :class:`smampc.safety.Supervised` wrapper can switch to its fallback);
3. **plan**: minimise over the current plan ``u(t) … u(t+N−1)``::

       J = Σ_{j=1..N} (pos(t+j) − r(t+j))² + ρ Σ_{j=0..N−1} (u(t+j) − u(t+j−1))²
           + w_c Σ_{j=1..N} max(0, T(t+j) − T_ceil)²,    u_min ≤ u ≤ u_max

   by Gauss–Newton: each iteration linearises the N-step rollout (the stage Jacobians
   ``∂F/∂x``, ``∂F/∂u`` and ``∂pos/∂x``, the N × N sensitivity by forward recursion) into
   the normal equations ``H = JᵀJ``, ``g = Jᵀr``, solves the box-constrained least-squares
   step by the primal active-set method of :func:`smampc.pmpc.box_qp` (each iteration one
   LDLᵀ solve of the masked free block), with Levenberg–Marquardt damping on failure, and
   backtracks (α = 1, ½, ¼, 0.1); a fixed iteration cap. The cost is flat inside the wire's
   dead band (a small current change moves nothing for seconds), so Gauss–Newton from
   "hold" finds no gradient: every sample also evaluates **candidate plans** — the shifted
   previous plan, the previous current, the current that holds the present estimate, and
   "0 A (or u_max) for m samples, then hold" for ``m ∈ candidate_lengths`` — in one batched
   rollout, and runs Gauss–Newton from the ``n_starts`` cheapest (a candidate must beat the
   shifted plan by ``candidate_margin``);
4. **condition** the first move as :class:`smampc.adaptive.AdaptiveGpc` does: slew limit,
   clamp, thermal protection (linear derating, look-ahead cap over ``thermal_hold``, trip
   with enforced cool-down; :class:`smampc.safety.ThermalModel`'s rules) — fed by the
   **estimated** temperature, not a lumped model.

The command is always finite and inside ``[u_min, u_max]`` (0 A on a latched fault or a
thermal trip).

Every floating-point operation of the step is inside a CasADi Function
(:mod:`smampc.pmpc._graphs`, :func:`smampc.estimation.ekf_functions`); the step around them
only compares and copies. The generated C (``smampc codegen --controller pmpc``,
:mod:`smampc.codegen.pmpc_c`) calls the same Functions' C, so its command equals this
step's to the bit in double.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.fastcall import buffered_fields
from smampc._lib.validation import check_int, check_range
from smampc.estimation import (
    HYSTERESIS,
    MAX_FIT_RMSE,
    NOMINAL_LOT,
    EkfFunctions,
    EkfSettings,
    ExtendedKalmanFilter,
    LotFit,
    WireModel,
    compiler_available,
    ekf_functions,
    fit_lot,
    lot_vector,
    run_identification,
    wire_model,
)
from smampc.pmpc._graphs import DAMPINGS, PmpcGraphs, compiled_functions, pmpc_graphs
from smampc.safety import ThermalModel

__all__ = ["PhysicsMpc", "PhysicsMpcSettings"]

FloatArray = NDArray[np.float64]


#: The embedded (Cortex-M4F) tuning, as :class:`PhysicsMpcSettings` keyword arguments:
#: horizon 40, 2 RK4 steps per sample, one Gauss–Newton start and iteration, one damping,
#: at most 4 QP iterations from the primal start (``qp_jump=False``: with 4 iterations the
#: jump start's path tracked worse, sine20 seed 1 2.29 mm vs 0.13 mm), eight "0 A / u_max for
#: m samples" candidates. Its measured cost and
#: tracking are at :data:`smampc.codegen.pmpc_c.EMBEDDED_SETTINGS` (the same dict).
EMBEDDED_TUNING: dict[str, Any] = {
    "horizon": 40,
    "n_substeps": 2,
    "n_starts": 1,
    "gn_iterations": 1,
    "candidate_lengths": (2, 6, 15, 30),
    "qp_iterations": 4,
    "dampings": (1e-3,),
    "qp_jump": False,
}


@dataclass(frozen=True)
class PhysicsMpcSettings:
    """Settings of :class:`PhysicsMpc` (frozen, validated).

    Parameters
    ----------
    horizon : int
        Prediction length N, samples (50 = 5 s at Ts = 0.1 s: longer than the ≈ 3 s of
        passive cooling a cut to 0 A needs before the wire moves).
    move_weight : float
        ρ, mm²/A² (1e-3: a 0.1 A move costs as much as a 3 µm error over one sample).
    t_ceiling : float
        Soft temperature ceiling T_ceil, °C.
    ceiling_weight : float
        w_c, mm²/K².
    gn_iterations : int
        Gauss–Newton iterations per start (fixed cap).
    n_starts : int
        Starts of Gauss–Newton (the cheapest candidates).
    candidate_lengths : tuple of int
        m of the "0 A / u_max for m samples, then hold" candidates (each < N).
    candidate_margin : float
        A candidate must beat the shifted plan by this much (mm²) to displace it.
    u_min, u_max : float
        Drive limits, A.
    du_max : float
        Slew limit per sample, A (inf = off).
    y_min, y_max : float
        Guard band of a plausible measurement, mm.
    latch_after : int
        Consecutive invalid samples that latch a fault.
    thermal : ThermalModel or None
        Thresholds and conductance of the thermal protection (default
        :meth:`ThermalModel.sma_default`); the temperature it acts on is the EKF's.
    thermal_hold : float
        Look-ahead of the thermal cap, s.
    dt : float
        Sample time, s.
    ekf : EkfSettings or None
        Estimator settings (default :class:`EkfSettings`).
    compiled : bool or None
        Compile the predictor to C (None: when a compiler is present).
    hysteresis : {"memory", "duhem"}
        The predictor's kinetics (:func:`smampc.estimation.wire_model`): with return-point
        memory (default) or the bare Duhem form.
    memory_depth : int
        Reversal points the predictor's memory keeps (2 … 64).
    reversal_heat_flow : float
        Dead zone of the memory's direction in the EKF and the predictor, W/m
        (:func:`smampc.estimation.wire_model`; 0 = the simulator's rule). The default 0.05 W/m
        (≈ 1 K of estimate error at the hold balance, ≈ 4 mA) keeps the estimate's jitter
        about the hold balance from storing spurious reversals, which with 0 made a step's
        rise late on some noise seeds (the README's physics-MPC section has the figures).
    n_substeps : int
        RK4 steps per sample of the predictor and the EKF (1 … 20; 5 × 20 ms by default).
    qp_iterations : int or None
        Cap of the active-set iterations of each QP, the start's included (None:
        ``3 N + 10``); every iterate is feasible, so a capped QP still returns a usable
        step (rounded up to 1 + a multiple of :data:`smampc.pmpc._graphs.QP_PER_CALL`).
    dampings : tuple of float
        Levenberg–Marquardt dampings tried in turn until a Gauss–Newton step lowers the cost
        (default ``(1e-9, 1e-3, 1e-1)``).
    qp_jump : bool
        Start each QP with the jump (:mod:`smampc.pmpc._graphs`, ``qp_init``): every bound
        the first equality-constrained step clips fixed at once, where that lowers the QP's
        objective (default). The same solution as the primal start's (to the bit, but for
        variables on a bound with a zero multiplier) in fewer LDLᵀ factorisations (suite
        pulse, seed 0: 2.86 vs 5.22 per QP); False: the primal start (the path of a QP
        capped by ``qp_iterations`` is then the one the embedded tuning was tuned on).
    """

    horizon: int = 50
    move_weight: float = 1e-3
    t_ceiling: float = 105.0
    ceiling_weight: float = 1e-2
    gn_iterations: int = 2
    n_starts: int = 2
    candidate_lengths: tuple[int, ...] = (1, 2, 3, 6, 10, 15, 20, 30, 40)
    candidate_margin: float = 1e-3
    u_min: float = 0.0
    u_max: float = 0.85
    du_max: float = math.inf
    y_min: float = -0.5
    y_max: float = 10.5
    latch_after: int = 3
    thermal: ThermalModel | None = None
    thermal_hold: float = 0.35
    dt: float = 0.1
    ekf: EkfSettings | None = field(default=None)
    compiled: bool | None = None
    hysteresis: str = "memory"
    memory_depth: int = 8
    reversal_heat_flow: float = 0.05
    n_substeps: int = 5
    qp_iterations: int | None = None
    dampings: tuple[float, ...] = DAMPINGS
    qp_jump: bool = True

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        put("horizon", check_int("horizon", self.horizon, 2, 200))
        put("move_weight", check_range("move_weight", self.move_weight, 0.0, lo_open=True))
        put("t_ceiling", check_range("t_ceiling", self.t_ceiling, 0.0, 500.0))
        put("ceiling_weight", check_range("ceiling_weight", self.ceiling_weight, 0.0))
        put("gn_iterations", check_int("gn_iterations", self.gn_iterations, 0, 50))
        put("n_starts", check_int("n_starts", self.n_starts, 1, 20))
        lengths = tuple(int(check_int("candidate_lengths", m, 1, self.horizon - 1))
                        for m in self.candidate_lengths)
        put("candidate_lengths", lengths)
        put("candidate_margin", check_range("candidate_margin", self.candidate_margin, 0.0))
        put("u_min", check_range("u_min", self.u_min, 0.0))
        put("u_max", check_range("u_max", self.u_max, self.u_min, lo_open=True))
        put("du_max", check_range("du_max", self.du_max, 0.0, lo_open=True, finite=False))
        put("y_min", check_range("y_min", self.y_min))
        put("y_max", check_range("y_max", self.y_max, self.y_min, lo_open=True))
        put("latch_after", check_int("latch_after", self.latch_after, 1))
        put("thermal_hold", check_range("thermal_hold", self.thermal_hold, 0.0, lo_open=True))
        put("dt", check_range("dt", self.dt, 0.0, 60.0, lo_open=True))
        if self.hysteresis not in HYSTERESIS:
            raise ValueError(f"hysteresis={self.hysteresis!r} is not one of {HYSTERESIS}")
        put("memory_depth", check_int("memory_depth", self.memory_depth, 2, 64))
        put("reversal_heat_flow", check_range("reversal_heat_flow", self.reversal_heat_flow,
                                              0.0, 10.0))
        put("n_substeps", check_int("n_substeps", self.n_substeps, 1, 20))
        if self.qp_iterations is not None:
            put("qp_iterations", check_int("qp_iterations", self.qp_iterations, 1, 10_000))
        damp = tuple(float(check_range("dampings", v, 0.0, 1e6)) for v in self.dampings)
        if not damp:
            raise ValueError("dampings=() must hold at least one value in [0, 1e6]")
        put("dampings", damp)
        if not isinstance(self.qp_jump, (bool, np.bool_)):
            raise TypeError(f"qp_jump={self.qp_jump!r} must be a bool (True or False)")
        put("qp_jump", bool(self.qp_jump))
        if self.thermal is None:
            put("thermal", ThermalModel.sma_default())
        elif not isinstance(self.thermal, ThermalModel):
            raise TypeError(f"thermal={self.thermal!r} must be a ThermalModel or None")
        if self.ekf is None:
            put("ekf", EkfSettings())
        elif not isinstance(self.ekf, EkfSettings):
            raise TypeError(f"ekf={self.ekf!r} must be an EkfSettings or None")


class PhysicsMpc:
    """Physics-model predictive controller of the SMA wire (see the module docstring).

    Parameters
    ----------
    hold_current : float
        The current the wire is held at when the controller starts (A): the EKF starts at the
        state it holds, and the first command continues it (bumpless start).
    theta : array_like, shape (3,)
        Lot parameters ``[h_scale, shift (K), T_amb (°C)]`` of the predictor: nominal, or a
        grey-box fit's (:meth:`from_fit`).
    settings : PhysicsMpcSettings, optional

    Attributes
    ----------
    horizon : int
        Reference preview beyond t required by :meth:`step` (N).
    info : dict of float
        Diagnostics of the latest step.
    ekf : ExtendedKalmanFilter
    plan : ndarray, shape (N,)
        The current plan after the last step (first entry: the applied command).
    """

    def __init__(self, hold_current: float, theta: ArrayLike = NOMINAL_LOT,
                 settings: PhysicsMpcSettings | None = None) -> None:
        s = PhysicsMpcSettings() if settings is None else settings
        if not isinstance(s, PhysicsMpcSettings):
            raise TypeError(f"settings must be PhysicsMpcSettings, got {type(s).__name__}")
        self.settings = s
        self.hold_current = check_range("hold_current", hold_current, s.u_min, s.u_max)
        self.theta = lot_vector(theta)
        use_c = compiler_available() if s.compiled is None else bool(s.compiled)
        # the model's own functions are composed into the controller's graphs, never called
        # on their own: the graphs (and the filter's) are what is compiled
        self.model: WireModel = wire_model(s.horizon, dt=s.dt, n_substeps=s.n_substeps,
                                           compile_c=False,
                                           hysteresis=s.hysteresis,
                                           memory_depth=s.memory_depth,
                                           reversal_heat_flow=s.reversal_heat_flow)
        self.compiled = use_c and compiler_available()
        self.horizon = s.horizon
        self.graphs: PmpcGraphs = _graphs_for(self.model, s)
        self._fn = self.graphs
        ekf_fast = None
        if self.compiled:
            self._fn, ekf_fast = _fast_graphs_for(self.model, s)
        self.ekf = ExtendedKalmanFilter(self.theta, s.ekf, self.model, fast=False)
        if ekf_fast is not None:
            self.ekf.functions = ekf_fast
        # called through preallocated buffers (smampc._lib.fastcall): the same Functions and
        # results, without SWIG's conversions, which cost more than the arithmetic; each
        # controller has its own buffers
        self._fn = buffered_fields(self._fn)
        self.ekf.functions = buffered_fields(self.ekf.functions)
        self.info: dict[str, float] = {}
        self.step_times: list[float] = []
        self.reset()

    @classmethod
    def from_identification(
        cls, step: Callable[[float], float], hold_current: float, *,
        settings: PhysicsMpcSettings | None = None, max_rmse: float = MAX_FIT_RMSE,
    ) -> PhysicsMpc:
        """Identify the wire's lot parameters on the rig, then build the controller on them.

        Runs :func:`smampc.estimation.run_identification` through ``step(current) ->
        measured mm`` (a wire settled at ``hold_current``; it ends back at the hold current),
        fits :func:`smampc.estimation.fit_lot` and refuses a poor fit
        (:class:`smampc.estimation.PoorFitError`, threshold ``max_rmse`` mm). The fit is kept
        as :attr:`fit`.

        Parameters
        ----------
        step : callable
            ``step(current) -> measured`` (A → mm), one sample of the rig.
        hold_current : float
            The current that holds the wire at its start point, A.
        settings : PhysicsMpcSettings, optional
            The controller's settings (defaults if omitted).
        max_rmse : float, optional
            Largest acceptable residual RMS of the fit, mm.

        Returns
        -------
        PhysicsMpc
            The controller on the fitted lot parameters.

        Raises
        ------
        PoorFitError
            If the fit is worse than ``max_rmse`` or a parameter is on its bound.
        """
        s = PhysicsMpcSettings() if settings is None else settings
        u, y = run_identification(step, hold_current, i_max=s.u_max, dt=s.dt)
        fit = fit_lot(u, y, hold_current, dt=s.dt, hysteresis=s.hysteresis).require(max_rmse)
        ctrl = cls(hold_current, fit.theta, s)
        ctrl.fit = fit
        return ctrl

    fit: LotFit | None = None

    # ------------------------------------------------------------------ protocol
    def reset(self) -> None:
        """Back to the start: estimator un-started, plan = hold current, no fault."""
        s = self.settings
        self.ekf.reset()
        self.u_prev = self.hold_current
        self.plan = np.full(s.horizon, self.hold_current)
        self.fault = False
        self.tripped = False
        self._reject_run = 0
        self.info = {}
        self.step_times = []

    def rearm(self) -> None:
        """Clear a latched sensor fault (the only way out of it)."""
        self.fault = False
        self._reject_run = 0

    def track(self, u_applied: float) -> None:
        """The current actually applied (when the drive changed the command), A.

        Parameters
        ----------
        u_applied : float
            The applied current, A; a non-finite or non-numeric value is ignored.
        """
        try:
            u = float(u_applied)
        except (TypeError, ValueError):
            return
        if math.isfinite(u):
            self.u_prev = min(max(u, 0.0), self.settings.u_max)

    def step(self, y: float, w_future: ArrayLike) -> float:
        """One sample: measurement ``y`` (mm), preview ``w_future[k] = r(t+k)`` → u(t) (A).

        ``w_future`` needs at least ``horizon + 1`` values (``ValueError`` otherwise). The
        command is always finite and inside ``[u_min, u_max]`` whatever ``y`` and the
        preview's values are (a non-finite preview value is replaced by the last finite one,
        or by the measurement).

        Parameters
        ----------
        y : float
            The measured position, mm (any float; invalid samples are rejected and latched).
        w_future : array_like, shape (horizon + 1,) or longer
            The reference ``r(t) … r(t + horizon)``, mm.

        Returns
        -------
        float
            The command u(t), A, finite and inside ``[u_min, u_max]``.

        Raises
        ------
        ValueError
            If ``w_future`` is shorter than ``horizon + 1``.
        """
        t0 = time.perf_counter()
        s = self.settings
        w = np.asarray(w_future, dtype=float).ravel()
        if w.shape[0] < s.horizon + 1:
            raise ValueError(
                f"w_future has {w.shape[0]} values; {s.horizon + 1} are needed "
                f"(r(t) … r(t+{s.horizon}))"
            )
        try:
            y_in = float(y)
        except (TypeError, ValueError):
            y_in = math.nan
        valid = math.isfinite(y_in) and s.y_min <= y_in <= s.y_max
        self._reject_run = 0 if valid else self._reject_run + 1
        if self._reject_run >= s.latch_after:
            self.fault = True
        healthy = 1.0
        used = 0.0
        # ---------------------------------------------------------------- estimate
        if not self.ekf.started:
            if valid:
                self.ekf.start(y_in, self.u_prev)
                used = 1.0
        else:
            self.ekf.predict(self.u_prev)
            if valid:
                used = float(self.ekf.update(y_in))
            if self.ekf.diverged:
                healthy = 0.0
                if valid:
                    self.ekf.start(y_in, self.u_prev)
        # ---------------------------------------------------------------- plan
        cost = math.nan
        chosen = -1.0
        u_req = self.u_prev
        if self.ekf.started and valid and healthy > 0.5 and not self.fault:
            ref = _finite_preview(w[1 : s.horizon + 1], y_in)
            try:
                plan, cost, chosen = self._optimise(ref)
            except (ArithmeticError, ValueError, np.linalg.LinAlgError):
                plan = None
                healthy = 0.0
            if plan is not None and np.all(np.isfinite(plan)):
                self.plan = plan
                u_req = float(plan[0])
        # ---------------------------------------------------------------- condition
        u = self._condition(u_req)
        self.plan = np.concatenate(([u], self.plan[1:]))
        self.u_prev = u
        elapsed = time.perf_counter() - t0
        self.step_times.append(elapsed)
        self.info = {
            "u_request": float(u_req),
            "cost": float(cost),
            "candidate": float(chosen),
            "measurement_ok": float(valid),
            "measurement_used": used,
            "fault": float(self.fault),
            "healthy": healthy,
            "temperature_estimate": float(self.ekf.x[0]),
            "temperature_std": self.ekf.temperature_std if self.ekf.started else math.nan,
            "martensite_estimate": float(self.ekf.x[1]),
            "reversals": float(self.ekf.memory[1]),
            "innovation": float(self.ekf.innovation),
            "nis": self.ekf.nis,
            "thermal_cap": self._cap,
            "thermal_trip": float(self.tripped),
            "step_time": elapsed,
        }
        return u

    # ------------------------------------------------------------------ internals
    # Every floating-point operation below is inside a CasADi Function of self._fn
    # (smampc.pmpc._graphs); the code around the calls only compares and copies, exactly as
    # the generated C (smampc.codegen.pmpc_c) does, so the two agree to the bit.
    def _optimise(self, ref: FloatArray) -> tuple[FloatArray, float, float]:
        """Candidates, then Gauss–Newton from the best ``n_starts``: (plan, cost, index)."""
        s = self.settings
        fn = self._fn
        x0 = self.ekf.x.copy()
        m0 = self.ekf.memory.copy()
        u_hold = float(fn.hold(x0, self.theta))
        if not math.isfinite(u_hold):
            u_hold = self.u_prev
        plans_dm, costs_dm, rank0 = fn.candidates(x0, m0, self.theta, self.plan, self.u_prev,
                                                  u_hold, ref)
        plans = np.asarray(plans_dm, dtype=float)
        costs = _inf_if_not_finite(np.asarray(costs_dm, dtype=float).ravel())
        rank = costs.copy()
        # the shifted plan is kept unless clearly beaten (rank0 = cost0 − margin)
        rank[0] = float(rank0) if math.isfinite(costs[0]) else math.inf
        order = _smallest(rank, s.n_starts)
        best: tuple[float, float, FloatArray, int] | None = None
        for ix in order:
            if not math.isfinite(costs[ix]):
                continue
            plan, c, key = self._gauss_newton(x0, m0, plans[:, ix].copy(), float(costs[ix]),
                                              float(rank[ix]), ref, ix == 0)
            if best is None or key < best[0]:
                best = (key, c, plan, int(ix))
        if best is None:
            raise ArithmeticError("no candidate plan has a finite cost")
        return best[2], best[1], float(best[3])

    def _gauss_newton(self, x0: FloatArray, m0: FloatArray, u: FloatArray, cost: float,
                      key: float, ref: FloatArray,
                      shifted: bool) -> tuple[FloatArray, float, float]:
        """Gauss–Newton from plan ``u``: (plan, cost, ranking key)."""
        s = self.settings
        fn = self._fn
        cap = self.graphs.qp_cap
        for _ in range(s.gn_iterations):
            # the rollout, its sensitivities and the normal equations in one call
            h_dm, g_dm = fn.gn_setup(x0, m0, self.theta, u, self.u_prev, ref)
            h = np.asarray(h_dm, dtype=float)
            g = np.asarray(g_dm, dtype=float).ravel()
            if not (np.all(np.isfinite(h)) and np.all(np.isfinite(g))):
                raise ArithmeticError("the Gauss–Newton step is not finite")
            # Levenberg–Marquardt damping on failure: the dead band and the branch switch
            # make the linearisation poor far from the current plan
            improved = False
            for damping in s.dampings:
                hd, lo, hi, d, act, scale, done = fn.qp_init(h, g, u, damping)
                for _ in range(cap):
                    if float(done) > 0.5:
                        break
                    d, act, done = fn.qp_iter(hd, g, lo, hi, d, act, scale)
                tr_dm, ck_dm, kk_dm = fn.trial(x0, m0, self.theta, u, d, ref, self.u_prev,
                                               1.0 if shifted else 0.0)
                ck = _inf_if_not_finite(np.asarray(ck_dm, dtype=float).ravel())
                b = _first_min(ck)
                if ck[b] < cost:
                    u = np.asarray(tr_dm, dtype=float)[:, b].copy()
                    cost = float(ck[b])
                    key = float(np.asarray(kk_dm, dtype=float).ravel()[b])
                    improved = True
                    break
            if not improved:
                break
        return u, cost, key

    def _condition(self, u_req: float) -> float:
        """Slew, clamp, thermal protection on the estimated temperature, fault."""
        t_now = float(self.ekf.x[0]) if self.ekf.started else math.nan
        u, tripped, cap = self._fn.condition(
            u_req, 1.0 if math.isfinite(u_req) else 0.0, self.u_prev, t_now,
            1.0 if math.isfinite(t_now) else 0.0, 1.0 if self.tripped else 0.0,
            1.0 if self.fault else 0.0)
        self.tripped = float(tripped) > 0.5
        self._cap = float(cap)
        return float(u)

    _cap: float = math.nan


#: the controller's graphs per (model, settings): symbolic, and compiled
_GRAPHS: dict[tuple[int, PhysicsMpcSettings], PmpcGraphs] = {}
_FAST: dict[tuple[int, PhysicsMpcSettings], tuple[PmpcGraphs, EkfFunctions]] = {}


def _graph_key(model: WireModel, s: PhysicsMpcSettings) -> tuple[int, PhysicsMpcSettings]:
    # the settings that shape the graphs (the compiled flag does not)
    return (id(model.symbolic()), dataclasses.replace(s, compiled=None))


def _graphs_for(model: WireModel, s: PhysicsMpcSettings) -> PmpcGraphs:
    key = _graph_key(model, s)
    if key not in _GRAPHS:
        _GRAPHS[key] = pmpc_graphs(model, s)
    return _GRAPHS[key]


def _fast_graphs_for(model: WireModel,
                     s: PhysicsMpcSettings) -> tuple[PmpcGraphs, EkfFunctions]:
    """The graphs and the filter's functions compiled into one library (the C the
    generated controller has), once per process and settings."""
    key = _graph_key(model, s)
    if key not in _FAST:
        g = _graphs_for(model, s)
        assert s.ekf is not None
        e = ekf_functions(model, s.ekf)
        fns = compiled_functions([e.start, e.predict, e.update, e.nis_mean, *g.functions()])
        c = fns[4:]
        _FAST[key] = (PmpcGraphs(c[0], c[1], c[2], c[3], c[4], c[5], c[6], g.n,
                                 g.n_candidates, g.qp_cap),
                      EkfFunctions(fns[0], fns[1], fns[2], fns[3]))
    return _FAST[key]


def _inf_if_not_finite(v: FloatArray) -> FloatArray:
    """Non-finite entries replaced by +inf (a copy; no arithmetic)."""
    out = v.copy()
    for i in range(out.size):
        if not math.isfinite(out[i]):
            out[i] = math.inf
    return out


def _first_min(v: FloatArray) -> int:
    """Index of the first smallest entry (ordered comparisons, as the C)."""
    b = 0
    for i in range(1, v.size):
        if v[i] < v[b]:
            b = i
    return b


def _smallest(v: FloatArray, count: int) -> list[int]:
    """Indices of the ``count`` smallest entries, ties by index (a stable sort's head)."""
    chosen: list[int] = []
    for _ in range(min(count, v.size)):
        b = -1
        for i in range(v.size):
            if i in chosen:
                continue
            if b < 0 or v[i] < v[b]:
                b = i
        chosen.append(b)
    return chosen


def _finite_preview(r: FloatArray, y: float) -> FloatArray:
    """The preview with non-finite entries replaced by the last finite one (or y)."""
    if np.all(np.isfinite(r)):
        return r
    out = r.copy()
    last = y
    for i, v in enumerate(out):
        if math.isfinite(v):
            last = v
        else:
            out[i] = last
    return out
