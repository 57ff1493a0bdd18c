"""Extended Kalman filter of the wire's temperature and martensite fraction.

State ``x = [T (°C), ξ (–)]``, measurement the potentiometer ``y`` (mm) = contraction(ξ) +
noise. Prediction by the physics predictor of :mod:`smampc.estimation._model` (the plant's
own right-hand side with the lot parameters θ, never the simulator's state).

The wire's reversal memory ``m`` (the stack of turning points of its minor loops) is carried
as a **discrete state beside the Gaussian one**: each prediction advances it once from the
*estimated* state and the applied current — the direction from the sign of the estimated
net heat flow, a reversal pushed with the estimated (θ_A, θ_M, ξ), a loop closed when the
estimated temperature passes its reversal point — as the simulator does at the start of each
hold interval; it is not corrected by the measurement and has no covariance. Why not more:
the memory changes the model's *branch* (its slope), which a Gaussian cannot represent; the
measurement corrects ξ directly every sample, and a wrong branch choice shows as an
innovation that the filter absorbs within a few samples. The alternatives — a bank of
filters over branch hypotheses, or a moving-horizon estimate over the memory's decisions —
cost a multiple of the controller's budget. Only ``y`` (mm), the applied ``u`` (A) and the
known hold current at the start are used; the start assumes the wire was brought to the
hold point by heating from martensite (no reversal stored), as the rig's start-up does.

* predict: ``m ← update(m, x, u)``, ``x⁻ = F(x, m, u, θ)``, ``P⁻ = A P Aᵀ + Q`` with
  ``A = ∂F/∂x`` (``m`` held);
* update: innovation ``ν = y − h(x⁻)``, ``S = C P⁻ Cᵀ + R``, ``K = P⁻ Cᵀ / S``,
  ``x = x⁻ + K ν``, ``P = (I − K C) P⁻ (I − K C)ᵀ + K R Kᵀ`` (Joseph form);
* innovation gate: a sample with ``|ν| > gate`` is not used (predict only), counted;
* divergence: the normalised innovation squared ``ν²/S`` averaged over the last ``window``
  used samples above ``nis_limit`` (its mean is 1 for a consistent filter), or ``gate_limit``
  consecutive gated samples, flags the filter as diverged (:attr:`ExtendedKalmanFilter.diverged`);
* start-up from the known hold current (:meth:`ExtendedKalmanFilter.start`): ξ from the first
  measurement, T the temperature at which that current holds the wire (zero net heat flow).

ξ is observable only inside the transformation band (where it moves the wire); outside it,
T is propagated by the model alone and its variance grows by ``Q``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.validation import check_int, check_range
from smampc.estimation._model import (
    NOMINAL_LOT,
    WireModel,
    compiled,
    lot_vector,
    wire_model,
)

__all__ = ["EkfFunctions", "EkfSettings", "ExtendedKalmanFilter", "ekf_functions"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class EkfSettings:
    """Settings of :class:`ExtendedKalmanFilter` (frozen, validated).

    Parameters
    ----------
    r : float
        Measurement variance R, mm² (default (6 µm)²: 5 µm noise and 10-bit quantisation
        over 10 mm, whose q²/12 adds (2.9 µm)²).
    q_temperature, q_martensite : float
        Process-noise standard deviations per sample: K and – (model error of one period).
    p0_temperature, p0_martensite : float
        Initial standard deviations: K and –.
    gate : float
        Innovation gate, mm: larger innovations are not used.
    nis_limit : float
        Divergence threshold on the mean normalised innovation squared, > 1.
    window : int
        Samples of the NIS mean.
    gate_limit : int
        Consecutive gated samples that flag divergence.
    """

    r: float = 36e-6
    q_temperature: float = 0.3
    q_martensite: float = 0.003
    p0_temperature: float = 3.0
    p0_martensite: float = 0.02
    gate: float = 0.5
    nis_limit: float = 25.0
    window: int = 20
    gate_limit: int = 5

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        put("r", check_range("r", self.r, 0.0, 1.0, lo_open=True))
        for name in ("q_temperature", "q_martensite", "p0_temperature", "p0_martensite"):
            put(name, check_range(name, getattr(self, name), 0.0, 100.0, lo_open=True))
        put("gate", check_range("gate", self.gate, 0.0, 10.0, lo_open=True))
        put("nis_limit", check_range("nis_limit", self.nis_limit, 1.0, 1e6, lo_open=True))
        put("window", check_int("window", self.window, 1, 10_000))
        put("gate_limit", check_int("gate_limit", self.gate_limit, 1, 10_000))


@dataclass(frozen=True)
class EkfFunctions:
    """The filter's arithmetic as CasADi Functions (every floating-point operation of
    :class:`ExtendedKalmanFilter` happens in one of them; the filter around them only
    compares and copies, so a C port that calls their generated C is bit-identical).

    Attributes
    ----------
    start : casadi.Function
        ``(y (mm), i0 (A), θ) → (x[2], P0[4], t_fallback)``: ξ from the reading (clipped to
        [0, 1]), T the hold balance of ``i0`` at that ξ (may be non-finite: then use
        ``t_fallback`` = T_amb), P0 column-major.
    predict : casadi.Function
        ``(x, P[4], m, u, θ) → (x_raw[2], m_next, A[4], x_next[2], P_next[4], P_inflated[4])``:
        ``x_next`` is ``x_raw`` with ξ clipped, ``P_next = A P Aᵀ + Q``; ``P_inflated = P +
        100 Q`` is the covariance kept when ``x_raw``, ``A`` or ``m_next`` is not finite.
    update : casadi.Function
        ``(x, P, m, y, θ) → (y_pred, ν, S, over_gate, x_new, m_new, P_new, nis)``: the
        innovation, its variance, ``|ν| > gate`` (0/1), the corrected state (ξ clipped), the
        memory translated with the correction, the Joseph-form covariance and ``ν²/S``.
    nis_mean : casadi.Function
        ``(window[W], count) → mean`` of the first ``count`` entries (oldest first).
    """

    start: ca.Function
    predict: ca.Function
    update: ca.Function
    nis_mean: ca.Function


_EKF_FUNCTIONS: dict[tuple[Any, ...], EkfFunctions] = {}
_EKF_FAST: dict[tuple[Any, ...], EkfFunctions] = {}


def ekf_functions(model: WireModel, settings: EkfSettings, *,
                  fast: bool = False) -> EkfFunctions:
    """The filter's CasADi Functions for ``model`` and ``settings`` (built once, cached).

    Parameters
    ----------
    model : WireModel
        The predictor (its symbolic graphs are used, :meth:`WireModel.symbolic`).
    settings : EkfSettings
        Q, R, the gate and the window are constants of the graphs.
    fast : bool
        Return the functions compiled to C (:func:`smampc.estimation.compiled`; the graphs
        themselves when no compiler is present): the same numbers as the graphs.

    Returns
    -------
    EkfFunctions
    """
    sym = model.symbolic()
    key = (sym.horizon, sym.dt, sym.n_substeps, sym.smoothing, sym.hysteresis,
           sym.memory_depth, sym.reversal_heat_flow, settings)
    if key not in _EKF_FUNCTIONS:
        _EKF_FUNCTIONS[key] = _build_ekf_functions(sym, settings)
    graphs = _EKF_FUNCTIONS[key]
    if not fast:
        return graphs
    if key not in _EKF_FAST:
        _EKF_FAST[key] = EkfFunctions(*(compiled(f) for f in (
            graphs.start, graphs.predict, graphs.update, graphs.nis_mean)))
    return _EKF_FAST[key]


def _build_ekf_functions(sym: WireModel, s: EkfSettings) -> EkfFunctions:
    nm = sym.memory_size
    depth = sym.memory_depth
    th = ca.SX.sym("theta", 3)
    # start: ξ from the reading
    # T: the hold balance (WireModel.steady's 30 Newton steps, as a loop: short C)
    ym = ca.MX.sym("y")
    i0m = ca.MX.sym("i0")
    thm = ca.MX.sym("theta", 3)
    xim = ca.fmin(ca.fmax(sym.xi_of_position(ym, thm), 0.0), 1.0)
    assert sym.hold_newton is not None
    tm = sym.hold_newton.fold(30)(thm[2] + 20.0, ca.repmat(xim, 1, 30),
                                  ca.repmat(i0m, 1, 30), ca.repmat(thm, 1, 30))
    start = ca.Function("ekf_start", [ym, i0m, thm],
                        [ca.vertcat(tm, xim), ca.DM([s.p0_temperature**2, 0.0, 0.0,
                                                     s.p0_martensite**2]), thm[2]],
                        ["y", "i0", "theta"], ["x", "P0", "t_fallback"])
    # predict: P⁻ = A P Aᵀ + Q (on MX: the model's step_jac is called, not inlined, so the
    # generated C shares it with the rollouts)
    x = ca.MX.sym("x", 2)
    pv = ca.MX.sym("P", 4)
    m = ca.MX.sym("m", nm)
    u = ca.MX.sym("u")
    thm = ca.MX.sym("theta", 3)
    q = ca.DM([[s.q_temperature**2, 0.0], [0.0, s.q_martensite**2]])
    out = sym.step_jac(x, m, u, thm)
    x_raw, m_next, a_v = out[0], out[1], out[2]
    a = ca.reshape(a_v, 2, 2)
    pm = ca.reshape(pv, 2, 2)
    x_next = ca.vertcat(x_raw[0], ca.fmin(ca.fmax(x_raw[1], 0.0), 1.0))
    p_next = ca.mtimes(ca.mtimes(a, pm), a.T) + q
    p_infl = pm + 100.0 * q
    predict = ca.Function(
        "ekf_predict", [x, pv, m, u, thm],
        [x_raw, m_next, a_v, x_next, ca.reshape(p_next, 4, 1), ca.reshape(p_infl, 4, 1)],
        ["x", "P", "m", "u", "theta"],
        ["x_raw", "m_next", "A", "x_next", "P_next", "P_inflated"])
    xs = ca.SX.sym("x", 2)
    pvs = ca.SX.sym("P", 4)
    ms = ca.SX.sym("m", nm)
    pms = ca.reshape(pvs, 2, 2)
    # update: ν = y − h(x⁻), S = C P⁻ Cᵀ + R, K = P⁻ Cᵀ / S, Joseph form
    pos, c = sym.output(xs, th)
    c = ca.reshape(c, 2, 1)
    y = ca.SX.sym("y")
    nu = y - pos
    big_s = ca.mtimes(ca.mtimes(c.T, pms), c) + s.r
    k = ca.mtimes(pms, c) / big_s
    xk = xs + k * nu
    x_new = ca.vertcat(xk[0], ca.fmin(ca.fmax(xk[1], 0.0), 1.0))
    dx = x_new - xs
    # the stored reversal points move with the correction: the correction re-anchors the
    # state, and the memory's points move with it so the loops keep the shape the model gave
    # them — the differences between the present state and each stored point (which set a
    # new branch's scale and where a loop closes) contain the model's own motion only, not
    # the measurement noise the corrections carry (left uncorrected, two reversals a few
    # corrections apart give a branch scale that is the ratio of two noises)
    m_list = [ms[i] for i in range(nm)]
    for i in range(depth):
        j = 2 + 4 * i
        on = i < ms[1]
        m_list[j] = ca.if_else(on, ms[j] + dx[0], ms[j])
        m_list[j + 1] = ca.if_else(on, ms[j + 1] + dx[0], ms[j + 1])
        m_list[j + 2] = ca.if_else(on, ms[j + 2] + dx[1], ms[j + 2])
    ikc = ca.SX.eye(2) - ca.mtimes(k, c.T)
    p_new = ca.mtimes(ca.mtimes(ikc, pms), ikc.T) + s.r * ca.mtimes(k, k.T)
    update = ca.Function(
        "ekf_update", [xs, pvs, ms, y, th],
        [pos, nu, big_s, ca.fabs(nu) > s.gate, x_new, ca.vertcat(*m_list),
         ca.reshape(p_new, 4, 1), nu * nu / big_s],
        ["x", "P", "m", "y", "theta"],
        ["y_pred", "nu", "S", "over_gate", "x_new", "m_new", "P_new", "nis"])
    # mean NIS over the window (oldest first)
    win = ca.SX.sym("window", s.window)
    cnt = ca.SX.sym("count")
    total = ca.SX(0.0)
    for i in range(s.window):
        total = total + ca.if_else(i < cnt, win[i], 0.0)
    nis_mean = ca.Function("ekf_nis_mean", [win, cnt], [total / cnt],
                           ["window", "count"], ["mean"])
    return EkfFunctions(start, predict, update, nis_mean)


def _finite(*values: Any) -> bool:
    return all(bool(np.all(np.isfinite(np.asarray(v, dtype=float)))) for v in values)


class ExtendedKalmanFilter:
    """EKF on ``x = [T, ξ]`` from the potentiometer (see the module docstring).

    Parameters
    ----------
    theta : array_like, shape (3,)
        Lot parameters ``[h_scale, shift (K), T_amb (°C)]`` (nominal ``(1, 0, 25)``;
        normally those of a grey-box fit, :func:`smampc.estimation.fit_lot`).
    settings : EkfSettings, optional
    model : WireModel, optional
        The predictor (default :func:`~smampc.estimation._model.wire_model`).
    fast : bool, optional
        Evaluate the filter's functions (:func:`ekf_functions`) compiled to C (default: when
        ``model`` is compiled).

    Attributes
    ----------
    x : ndarray, shape (2,)
        Estimate ``[T (°C), ξ]``.
    memory : ndarray, shape (model.memory_size,)
        The reversal memory (flat layout of :class:`smampc.plant.physics.ReversalMemory`).
    P : ndarray, shape (2, 2)
        Its covariance (K², –).
    y_pred, innovation, s : float
        Last predicted measurement (mm), innovation ν (mm), its variance S (mm²).
    gated : int
        Consecutive gated samples.
    """

    def __init__(self, theta: ArrayLike = NOMINAL_LOT, settings: EkfSettings | None = None,
                 model: WireModel | None = None, *, fast: bool | None = None) -> None:
        self.settings = EkfSettings() if settings is None else settings
        self.model = wire_model() if model is None else model
        self.theta = lot_vector(theta)
        s = self.settings
        use_fast = self.model.compiled if fast is None else bool(fast)
        self.functions = ekf_functions(self.model, s, fast=use_fast)
        self.Q = np.diag([s.q_temperature**2, s.q_martensite**2])
        # the NIS window, oldest first (a fixed array: its mean is a graph, see nis)
        self.window = np.zeros(s.window)
        self.window_count = 0
        self.x = np.array([math.nan, math.nan])
        self.memory = self.model.empty_memory()
        self.P = np.zeros((2, 2))
        self.y_pred = math.nan
        self.innovation = math.nan
        self.s = math.nan
        self.gated = 0
        self.started = False

    # ------------------------------------------------------------------ start-up
    def start(self, y: float, hold_current: float) -> None:
        """Start at a wire held by ``hold_current`` (A) that reads ``y`` (mm).

        ξ from the reading (the contraction is affine in ξ), T the temperature at which the
        current holds that phase (zero net heat flow) — the state the wire settles to; the
        memory empty (reached by heating from martensite).

        Parameters
        ----------
        y : float
            The reading at start, mm (finite).
        hold_current : float
            The current that has held the wire, A.

        Raises
        ------
        ValueError
            If ``y`` is not finite or the hold balance has no solution.
        """
        y = float(y)
        if not math.isfinite(y):
            raise ValueError(f"y={y!r} must be finite to start the filter")
        i0 = check_range("hold_current", hold_current, 0.0, 100.0)
        x, p0, t_fb = self.functions.start(y, i0, self.theta)
        self.x = np.asarray(x, dtype=float).ravel()
        if not math.isfinite(self.x[0]):
            self.x[0] = float(t_fb)
        self.memory = self.model.empty_memory()
        self.P = np.asarray(p0, dtype=float).reshape(2, 2, order="F")
        self.window[:] = 0.0
        self.window_count = 0
        self.gated = 0
        self.started = True

    def reset(self) -> None:
        """Forget the estimate (the next :meth:`start` begins again)."""
        self.x = np.array([math.nan, math.nan])
        self.memory = self.model.empty_memory()
        self.P = np.zeros((2, 2))
        self.window[:] = 0.0
        self.window_count = 0
        self.gated = 0
        self.started = False
        self.y_pred = self.innovation = self.s = math.nan

    # ------------------------------------------------------------------ recursion
    def predict(self, u: float) -> None:
        """Propagate over one period with current ``u`` (A) held.

        A non-finite prediction is not propagated: the estimate is kept and ``P`` inflated
        by ``100 Q``.

        Parameters
        ----------
        u : float
            The current applied over the period, A.
        """
        x_raw, m_next, a, x_next, p_next, p_infl = self.functions.predict(
            self.x, self.P.ravel(order="F"), self.memory, float(u), self.theta)
        if not _finite(x_raw, a, m_next):
            self.P = np.asarray(p_infl, dtype=float).reshape(2, 2, order="F")
            return
        self.x = np.asarray(x_next, dtype=float).ravel()
        self.memory = np.asarray(m_next, dtype=float).ravel()
        # P⁻ = A P Aᵀ + Q
        self.P = np.asarray(p_next, dtype=float).reshape(2, 2, order="F")

    def update(self, y: float) -> bool:
        """Correct with measurement ``y`` (mm); returns whether the sample was used.

        Parameters
        ----------
        y : float
            The measured position, mm.

        Returns
        -------
        bool
            False when the innovation gate (or a non-finite ``y``) rejected the sample.
        """
        # ν = y − h(x⁻), S = C P⁻ Cᵀ + R, K = P⁻ Cᵀ / S, x = x⁻ + K ν (the stored reversal
        # points translated with the correction), Joseph form for P
        y_pred, nu, big_s, over, x_new, m_new, p_new, nis = self.functions.update(
            self.x, self.P.ravel(order="F"), self.memory, float(y), self.theta)
        self.y_pred = float(y_pred)
        nu = float(nu)
        self.innovation, self.s = nu, float(big_s)
        if not math.isfinite(nu) or float(over) > 0.5:
            self.gated += 1
            return False
        self.gated = 0
        w = self.settings.window
        if self.window_count == w:
            self.window[:-1] = self.window[1:].copy()
            self.window[-1] = float(nis)
        else:
            self.window[self.window_count] = float(nis)
            self.window_count += 1
        self.x = np.asarray(x_new, dtype=float).ravel()
        self.memory = np.asarray(m_new, dtype=float).ravel()
        self.P = np.asarray(p_new, dtype=float).reshape(2, 2, order="F")
        return True

    # ------------------------------------------------------------------ health
    @property
    def nis(self) -> float:
        """Mean normalised innovation squared over the window (nan before any update)."""
        if self.window_count == 0:
            return math.nan
        return float(self.functions.nis_mean(self.window, float(self.window_count)))

    @property
    def diverged(self) -> bool:
        """Innovation statistics inconsistent with the filter (see the module docstring)."""
        s = self.settings
        full = self.window_count == s.window
        return bool((full and self.nis > s.nis_limit) or self.gated >= s.gate_limit
                    or not np.all(np.isfinite(self.x)))

    @property
    def temperature(self) -> float:
        """Estimated wire temperature, °C."""
        return float(self.x[0])

    @property
    def temperature_std(self) -> float:
        """Its standard deviation, K."""
        return float(math.sqrt(max(self.P[0, 0], 0.0)))
