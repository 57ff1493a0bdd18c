"""Grey-box identification of the wire's lot parameters from one purpose-designed run.

The lot parameters ``θ = [h_scale (–), shift (K), T_amb (°C)]`` of the physics predictor
(:mod:`smampc.estimation._model`) are fitted to a measured record by **output error**: the
model is simulated over the whole record from the state the known hold current keeps (ξ from
the first readings, T from the zero-heat-flow balance), and

    min_θ  Σ_k ((y_k − pos_k(θ)) / σ_y)² + Σ_i ((θ_i − θ_prior,i) / σ_prior,i)²

is solved by bounded least squares (``scipy.optimize.least_squares``, trust-region
reflective, the Jacobian ∂pos/∂θ by CasADi's forward mode). The weak prior (σ 0.5, 5 K,
10 K about the nominal 1, 0 K, 25 °C) only settles the directions the record does not
excite.

Why a purpose-designed record (:func:`identification_current`): a PRBS about a hold current
climbs only the heating branch — the shift then runs to its box edge. The record here crosses
both branches: heat pulses to austenite and free cooling (0 A) back into the band, at two
held power levels, because ``h_scale`` and ``T_amb`` are nearly collinear at one operating
point (both set the loss there) while the cooling rate and a second level separate them.

The model is the predictor with the wire's reversal memory (or, on request, the bare Duhem
form), started with no reversal stored. The start temperature's offset from the hold balance,
``δT0`` (K, weak prior 2 K), is fitted with θ as a nuisance parameter: a wire that has not
quite settled at the hold current is still creeping when the record starts.

The parameter uncertainty is the θ block of the Gauss–Newton covariance ``s² (JᵀJ)⁻¹`` of
the weighted problem in ``[θ, δT0]`` with ``s² = max(1, RSS_data / (n − 4) / σ_y²)``
(inflated when the residual exceeds the noise model, i.e. under model mismatch). A fit whose
residual RMS exceeds :data:`MAX_FIT_RMSE` or whose parameters sit on their bounds is refused
(:class:`PoorFitError`, raised by :meth:`LotFit.require`): a controller built on it would
predict the wrong wire.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from smampc._lib.validation import check_range
from smampc.estimation._model import (
    HYSTERESIS,
    LOT_NAMES,
    NOMINAL_LOT,
    compiled,
    compiler_available,
    wire_model,
)
from smampc.exceptions import PoorFitError

__all__ = [
    "LOT_BOUNDS",
    "LOT_PRIOR_STD",
    "MAX_FIT_RMSE",
    "LotFit",
    "PoorFitError",
    "fit_lot",
    "identification_current",
    "run_identification",
]

FloatArray = NDArray[np.float64]

#: Refusal threshold on the fit's residual RMS, mm. The nominal wire's residual is the
#: sensor's (≈ 6 µm); 0.05 mm is ≈ 1 % of the stroke, the size of a tracking error the
#: controller is meant to remove.
MAX_FIT_RMSE = 0.05
#: Box of the fit: h_scale, shift (K), T_amb (°C).
LOT_BOUNDS: tuple[tuple[float, float], ...] = ((0.2, 3.0), (-15.0, 15.0), (-10.0, 60.0))
#: Standard deviations of the weak prior about :data:`NOMINAL_LOT`.
LOT_PRIOR_STD: tuple[float, float, float] = (0.5, 5.0, 10.0)
#: Samples at the hold current at the start of the record (ξ0 from their mean).
N_LEAD = 10
#: Model-error floor of h_scale's reported standard deviation, relative. Measured on three
#: lot-varied wires (h_scale 0.7 … 1.3, ±4 K shift, 20 … 30 °C): h_scale errors 0.5–2.7 %
#: against statistical standard deviations of 0.7–0.9 % — the film temperature of the
#: convection correlation couples h_scale to the common offset of shift and ambient, which
#: a position record hardly determines (see ``shift``/``t_amb``'s standard deviations).
H_SCALE_FLOOR = 0.02
#: Weak prior (standard deviation, K) and box of the start temperature's offset from the
#: hold balance, fitted with θ: a wire held for 30 s instead of 100 s before the record is
#: still ≈ 0.2 K below it and creeping, which a fit from the balance explains by moving the
#: shift to its bound.
START_OFFSET_STD = 2.0
START_OFFSET_BOUNDS = (-10.0, 10.0)
#: Evaluation cap of the optimiser.
MAX_NFEV = 400


@dataclass(frozen=True)
class LotFit:
    """Outcome of :func:`fit_lot`.

    Attributes
    ----------
    theta : ndarray, shape (3,)
        ``[h_scale, shift (K), T_amb (°C)]``.
    std : ndarray, shape (3,)
        Their standard deviations: the Gauss–Newton covariance's (see the module docstring),
        h_scale's combined with the model-error floor :data:`H_SCALE_FLOOR`.
    covariance : ndarray, shape (3, 3)
        The Gauss–Newton covariance (statistical part only).
    rmse : float
        Residual RMS of the measurement, mm.
    n : int
        Samples fitted.
    at_bound : tuple of str
        Names of the parameters on their box edge.
    success : bool
        The optimiser's verdict.
    message : str
    predicted : ndarray, shape (n,)
        The fitted model's position, mm.
    start_offset : float
        Fitted offset of the record's start temperature from the hold balance, K (a
        nuisance parameter: the wire need not have settled completely).
    """

    theta: FloatArray
    std: FloatArray
    covariance: FloatArray
    rmse: float
    n: int
    at_bound: tuple[str, ...]
    success: bool
    message: str
    predicted: FloatArray
    start_offset: float = 0.0

    def require(self, max_rmse: float = MAX_FIT_RMSE) -> LotFit:
        """Return ``self`` if the fit is usable, else raise :class:`PoorFitError`.

        Usable: the optimiser converged, the residual RMS is at most ``max_rmse`` (mm) and no
        parameter sits on its bound.

        Parameters
        ----------
        max_rmse : float, optional
            Largest acceptable residual RMS, mm (default :data:`MAX_FIT_RMSE`).

        Returns
        -------
        LotFit
            ``self``.

        Raises
        ------
        PoorFitError
            If the fit is not usable; the message lists every reason.
        """
        max_rmse = check_range("max_rmse", max_rmse, 0.0, lo_open=True)
        problems = []
        if not self.success:
            problems.append(f"the optimiser failed ({self.message})")
        if not self.rmse <= max_rmse:
            problems.append(f"residual RMS {self.rmse:.4g} mm > {max_rmse:g} mm")
        if self.at_bound:
            problems.append(f"{', '.join(self.at_bound)} on the bound of the fit")
        if problems:
            raise PoorFitError("grey-box fit refused: " + "; ".join(problems)
                               + f" (theta = {np.round(self.theta, 4).tolist()})")
        return self

    def summary(self) -> dict[str, float]:
        """Plain numbers: each parameter and its std, the residual RMS (mm)."""
        out = {name: float(v) for name, v in zip(LOT_NAMES, self.theta, strict=True)}
        out.update({f"{name}_std": float(v) for name, v in zip(LOT_NAMES, self.std,
                                                               strict=True)})
        out["rmse_mm"] = self.rmse
        return out


def identification_current(hold_current: float, *, i_max: float = 0.85,
                           dt: float = 0.1) -> FloatArray:
    """The identification record's current, A (60 s at ``dt``; see the module docstring).

    From the hold state: 1 s hold, a 2-s pulse at ``0.7 i_max``, 10 s free cooling, 10 s
    at the hold current, a 3-s pulse at ``0.6 i_max``, 8 s cooling, 10 s at 1.15 × the hold
    current (the second power level), 7 s cooling, 9 s at the hold current.

    Parameters
    ----------
    hold_current : float
        The current that holds the wire at its start point, A, in ``[0, i_max]``.
    i_max : float, optional
        The drive's maximum current, A.
    dt : float, optional
        Sample period, s.

    Returns
    -------
    ndarray, shape (n,)
        The current of each sample, A.
    """
    i0 = check_range("hold_current", hold_current, 0.0, i_max)
    dt = check_range("dt", dt, 0.0, 10.0, lo_open=True)
    segments = [(1.0, i0), (2.0, 0.7 * i_max), (10.0, 0.0), (10.0, i0), (3.0, 0.6 * i_max),
                (8.0, 0.0), (10.0, min(1.15 * i0, i_max)), (7.0, 0.0), (9.0, i0)]
    return np.concatenate([np.full(round(t / dt), v) for t, v in segments])


def run_identification(step: Callable[[float], float], hold_current: float, *,
                       i_max: float = 0.85, dt: float = 0.1) -> tuple[FloatArray, FloatArray]:
    """Apply :func:`identification_current` through ``step(current) -> measured mm``.

    ``step`` is the rig (e.g. ``SmaActuator.step`` of a wire settled at the hold current):
    only its measurements are used. Returns ``(current, measured)``, sample-aligned (the
    reading taken at the end of each held interval).

    Parameters
    ----------
    step : callable
        ``step(current) -> measured`` (A → mm), one sample of the rig.
    hold_current : float
        The wire's hold current, A.
    i_max : float, optional
        The drive's maximum current, A.
    dt : float, optional
        Sample period, s.

    Returns
    -------
    current : ndarray, shape (n,)
        The applied current, A.
    measured : ndarray, shape (n,)
        The measured position, mm.
    """
    u = identification_current(hold_current, i_max=i_max, dt=dt)
    y = np.array([float(step(float(v))) for v in u])
    return u, y


@functools.lru_cache(maxsize=8)
def _record_functions(n: int, dt: float, hysteresis: str = "memory"
                      ) -> tuple[ca.Function, ca.Function]:
    """``(x0, m0, u[1×n], θ) → (pos[1×n], A[4×n], Bθ[6×n], C[2×n])`` and
    ``(ξ0, i0, θ) → (T0, ∂T0/∂θ)``.

    One SX stage (a period and its derivatives in x and θ, the period's memory held fixed as
    in :mod:`smampc.estimation._model`) accumulated over the record by ``mapaccum`` with the
    state and the memory carried; the sensitivity ``∂pos/∂θ`` is then a 2 × 3 forward
    recursion (:func:`_simulate`). Compiled to C when a compiler is present.
    """
    m = wire_model(2, dt=dt, hysteresis=hysteresis)
    nm = m.memory_size
    x = ca.SX.sym("x", 2)
    mem = ca.SX.sym("m", nm)
    m_fix = ca.SX.sym("m_fix", nm)
    u = ca.SX.sym("u")
    th = ca.SX.sym("theta", 3)
    x_fix = m.period(x, m_fix, u, th)
    held = ca.Function("id_period", [x, m_fix, u, th],
                       [x_fix, ca.reshape(ca.jacobian(x_fix, x), 4, 1),
                        ca.reshape(ca.jacobian(x_fix, th), 6, 1)])
    m_next = m.advance(x, mem, u, th)
    x_next, a_k, b_k = held(x, m_next, u, th)
    pos, c = m.output(x_next, th)
    stage = ca.Function("id_stage", [x, mem, u, th],
                        [x_next, m_next, pos, a_k, b_k, ca.reshape(c, 2, 1)])
    acc = stage.mapaccum("id_acc", n, [0, 1], [0, 1])
    x0m = ca.MX.sym("x0", 2)
    m0m = ca.MX.sym("m0", nm)
    um = ca.MX.sym("u", 1, n)
    thm = ca.MX.sym("theta", 3)
    outs = acc(x0m, m0m, um, ca.repmat(thm, 1, n))
    record = ca.Function("id_record", [x0m, m0m, um, thm], list(outs[2:]))
    xi0 = ca.SX.sym("xi0")
    i0 = ca.SX.sym("i0")
    t0 = m.steady(xi0, i0, th)
    start = ca.Function("id_start", [xi0, i0, th], [t0, ca.jacobian(t0, th)])
    if compiler_available():
        record = compiled(record)
    return record, start


def _simulate(record: ca.Function, start: ca.Function, xi0: float, i0: float,
              u_row: FloatArray, th: FloatArray, m0: FloatArray
              ) -> tuple[FloatArray, FloatArray]:
    """Model positions (mm) over the record and their sensitivity to θ, shape (n, 3)."""
    """Model positions (mm) over the record and their sensitivity to ``φ = [θ, δT0]``, shape
    (n, 4); ``δT0`` (K) is the start temperature's offset from the hold balance."""
    t0, dt0 = start(xi0, i0, th[:3])
    pos, am, bm, cm = (np.asarray(v, dtype=float) for v in record(
        np.array([float(t0) + th[3], xi0]), m0, u_row, th[:3]))
    n = u_row.shape[1]
    sens = np.zeros((2, 4))
    sens[0, :3] = np.asarray(dt0, dtype=float).ravel()
    sens[0, 3] = 1.0
    b_theta = np.zeros((2, 4))
    jac = np.empty((n, 4))
    for k in range(n):
        # S_{k+1} = A_k S_k + ∂F/∂φ,  ∂pos_k/∂φ = C_k S_{k+1}
        b_theta[:, :3] = bm[:, k].reshape(2, 3, order="F")
        sens = am[:, k].reshape(2, 2, order="F") @ sens + b_theta
        jac[k] = cm[:, k] @ sens
    return pos.ravel(), jac


def fit_lot(current: ArrayLike, measured: ArrayLike, hold_current: float, *,
            dt: float = 0.1, sigma_y: float = 6e-3,
            prior: ArrayLike = NOMINAL_LOT, prior_std: ArrayLike = LOT_PRIOR_STD,
            hysteresis: str = "memory") -> LotFit:
    """Output-error fit of the lot parameters to a record from the hold state.

    Parameters
    ----------
    current : array_like, shape (n,)
        Applied current, A; the first :data:`N_LEAD` samples at the hold current.
    measured : array_like, shape (n,)
        Readings at the end of each interval, mm.
    hold_current : float
        The current the wire was settled at before the record, A.
    dt : float
        Sample time, s.
    sigma_y : float
        Measurement standard deviation, mm.
    prior, prior_std : array_like, shape (3,)
        Weak prior (mean and standard deviation).
    hysteresis : {"memory", "duhem"}
        The model's kinetics (:func:`smampc.estimation.wire_model`): the turning-point model
        with return-point memory (default; the record starts with no reversal stored, the
        wire having been brought to the hold point by heating from martensite), or the bare
        Duhem form.
    """
    u = np.asarray(current, dtype=float).ravel()
    y = np.asarray(measured, dtype=float).ravel()
    if u.shape != y.shape or u.shape[0] < 2 * N_LEAD:
        raise ValueError(f"current and measured must have the same length ≥ {2 * N_LEAD}; "
                         f"got {u.shape[0]} and {y.shape[0]}")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise ValueError("current and measured must be finite")
    i0 = check_range("hold_current", hold_current, 0.0, 100.0)
    sigma_y = check_range("sigma_y", sigma_y, 0.0, 1.0, lo_open=True)
    # fitted: φ = [θ, δT0]; δT0 the start temperature's offset from the hold balance (a wire
    # not yet settled when the record starts), a nuisance parameter with its own weak prior
    th_p = np.r_[np.asarray(prior, dtype=float).ravel(), 0.0]
    sd_p = np.r_[np.asarray(prior_std, dtype=float).ravel(), START_OFFSET_STD]
    n = u.shape[0]
    if hysteresis not in HYSTERESIS:
        raise ValueError(f"hysteresis={hysteresis!r} is not one of {HYSTERESIS}")
    record, start = _record_functions(n, float(dt), hysteresis)
    model = wire_model(2, dt=float(dt), hysteresis=hysteresis)
    m0 = model.empty_memory()
    y0 = float(np.mean(y[: N_LEAD // 2]))
    xi0 = min(max(float(model.xi_of_position(y0, th_p[:3])), 0.0), 1.0)
    u_row = u.reshape(1, n)
    lo = np.array([b[0] for b in (*LOT_BOUNDS, START_OFFSET_BOUNDS)])
    hi = np.array([b[1] for b in (*LOT_BOUNDS, START_OFFSET_BOUNDS)])

    cache: dict[bytes, tuple[FloatArray, FloatArray]] = {}

    def evaluate(th: FloatArray) -> tuple[FloatArray, FloatArray]:
        key = th.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = _simulate(record, start, xi0, i0, u_row, th, m0)
        return cache[key]

    def residual(th: FloatArray) -> FloatArray:
        pos, _ = evaluate(th)
        r = np.concatenate(((y - pos) / sigma_y, (th - th_p) / sd_p))
        return np.where(np.isfinite(r), r, 1e6)

    def jacobian(th: FloatArray) -> FloatArray:
        _, jac = evaluate(th)
        j = np.vstack((-jac / sigma_y, np.diag(1.0 / sd_p)))
        return np.where(np.isfinite(j), j, 0.0)

    x0 = np.clip(th_p, lo + 1e-6, hi - 1e-6)
    sol: Any = least_squares(residual, x0, jac=jacobian, bounds=(lo, hi), method="trf",
                             x_scale=sd_p, max_nfev=MAX_NFEV, xtol=1e-10, ftol=1e-12)
    phi = np.asarray(sol.x, dtype=float)
    pos, _ = evaluate(phi)
    res = y - pos
    rss = float(res @ res)
    rmse = math.sqrt(rss / n)
    j = jacobian(phi)
    s2 = max(1.0, rss / max(n - phi.size, 1) / sigma_y**2)
    try:
        # the marginal covariance of θ (δT0's uncertainty included)
        cov = (s2 * np.linalg.inv(j.T @ j))[:3, :3]
    except np.linalg.LinAlgError:
        cov = np.full((3, 3), math.inf)
    th = phi[:3]
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    std[0] = math.hypot(std[0], H_SCALE_FLOOR * th[0])
    span = hi - lo
    edge = tuple(name for name, v, a, b, w in zip((*LOT_NAMES, "start_offset"), phi, lo, hi,
                                                   span, strict=True)
                 if v <= a + 1e-3 * w or v >= b - 1e-3 * w)
    return LotFit(theta=th, std=std, covariance=cov,
                  rmse=rmse, n=n, at_bound=edge, success=bool(sol.success),
                  message=str(sol.message), predicted=pos, start_offset=float(phi[3]))
