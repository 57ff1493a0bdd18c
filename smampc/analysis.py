"""The fixed-model unconstrained GPC as an equivalent linear (RST) controller, and its margins.

For a fixed model the law of paper eq. 41 is linear: ``Δu(t) = K (w − f)`` with
``f = Fy y_past + Fu du_past``. With a **constant future reference** ``w(t+j) = r(t)`` for
j = n1 … n2 (the convention used throughout this module) it is the RST controller

``R(q⁻¹) Δu(t) = T(q⁻¹) r(t) − S(q⁻¹) y(t)``,

``R = T_c + Σ_(k≥1) (K Fu)_k q⁻ᵏ``, ``S = Σ_(i≥0) (K Fy)_i q⁻ⁱ``, ``T = (Σ_j K_j) T_c``

with ``T_c`` the T-filter polynomial (1 without filter). Integral action: ``S(1) = T(1)``
because every ``F_j(1) = T_c(1)``.

With the plant ``P = q⁻⁽ᵈ⁺¹⁾B/A`` the loop is ``L = P S/(RΔ)``, the closed-loop
characteristic polynomial ``P_c = AΔR + q⁻⁽ᵈ⁺¹⁾BS``, and the sensitivities
``S_y = AΔR/P_c`` (output sensitivity), ``T_y = q⁻⁽ᵈ⁺¹⁾BS/P_c`` (complementary) and
``KS = AS/P_c`` (reference/noise to control).

:func:`frozen_time_margins` repeats the analysis for each θ logged along an adaptive run
(the "frozen-time" view: each sample's law, as if the model stayed fixed), using the CasADi
graph of :func:`smampc.gpc.build_gpc_graph` to get R, S, T from θ.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.validation import check_array, check_int, check_range
from smampc.exceptions import SettingsError, SettingsTypeError
from smampc.gpc import Gpc, GpcSettings, build_gpc_graph
from smampc.gpc.prediction import check_t_filter
from smampc.model import Carima

__all__ = [
    "FrozenTimeMargins",
    "LinearAnalysis",
    "RstController",
    "analyze",
    "frozen_time_margins",
    "rst_from_gpc",
]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


def _pad(p: ArrayLike, n: int) -> FloatArray:
    a = np.asarray(p, dtype=float)
    return np.pad(a, (0, n - a.size))


def _add(p: ArrayLike, q: ArrayLike) -> FloatArray:
    n = max(np.size(p), np.size(q))
    return _pad(p, n) + _pad(q, n)


def _eval_qinv(p: FloatArray, omega: FloatArray, dt: float) -> ComplexArray:
    """Evaluate the polynomial ``p(q⁻¹)`` at ``q = e^(jωdt)``."""
    zinv = np.exp(-1j * np.outer(omega * dt, np.arange(p.size)))
    return np.asarray(zinv @ p, dtype=complex)


def _tf(num: ArrayLike, den: ArrayLike, dt: float) -> Any:
    """python-control TransferFunction of ``num(q⁻¹)/den(q⁻¹)`` (ascending powers of q⁻¹)."""
    import control

    n = max(np.size(num), np.size(den))
    nb, db = _pad(num, n), _pad(den, n)
    # multiply by z^(n−1): the same arrays are then descending powers of z
    while n > 1 and nb[-1] == 0.0 and db[-1] == 0.0:
        nb, db, n = nb[:-1], db[:-1], n - 1
    return control.tf(nb, db, dt)


@dataclass(frozen=True, eq=False)
class RstController:
    """``R(q⁻¹) Δu(t) = T(q⁻¹) r(t) − S(q⁻¹) y(t)``, polynomials in ascending powers of q⁻¹.

    Attributes
    ----------
    R : ndarray
        Monic; acts on the increments Δu (A).
    S : ndarray
        Acts on the measured output y (mm).
    T : ndarray
        Acts on the (constant-future) reference r (mm).
    dt : float
        Sample time (s).
    """

    R: FloatArray
    S: FloatArray
    T: FloatArray
    dt: float

    def feedback_tf(self) -> Any:
        """Feedback part ``C(z) = S/(R Δ)`` as a discrete TransferFunction (``u = −C y + …``).

        Returns
        -------
        control.TransferFunction
        """
        return _tf(self.S, np.convolve(self.R, [1.0, -1.0]), self.dt)

    def reference_tf(self) -> Any:
        """Reference part ``T/(R Δ)`` as a discrete TransferFunction (``u = … + T/(RΔ) r``).

        Returns
        -------
        control.TransferFunction
        """
        return _tf(self.T, np.convolve(self.R, [1.0, -1.0]), self.dt)

    def step(self, r: float, y_hist: ArrayLike, du_hist: ArrayLike, r_hist: ArrayLike) -> float:
        """Δu(t) from the difference equation ``R Δu = T r − S y``.

        Parameters
        ----------
        r : float
            Reference r(t) (mm).
        y_hist : array_like
            ``y(t), y(t−1), …`` newest first (mm); missing values count as zero.
        du_hist : array_like
            ``Δu(t−1), Δu(t−2), …`` newest first (A); missing values count as zero.
        r_hist : array_like
            ``r(t−1), r(t−2), …`` newest first (mm); missing values count as zero.

        Returns
        -------
        float
            Δu(t) (A).
        """
        y = _pad(np.asarray(y_hist, dtype=float)[: self.S.size], self.S.size)
        du = _pad(np.asarray(du_hist, dtype=float)[: self.R.size - 1], self.R.size - 1)
        rr = np.concatenate([[r], np.asarray(r_hist, dtype=float)])[: self.T.size]
        rr = _pad(rr, self.T.size)
        return float(self.T @ rr - self.S @ y - self.R[1:] @ du)


@functools.lru_cache(maxsize=16)
def _rst_function(s: GpcSettings) -> Any:
    """CasADi Function ``rst(theta) -> (R_tail, S, gain_sum)`` on the GPC graph."""
    g = build_gpc_graph(s)
    K, Fy, Fu = g.sym["gain"], g.sym["Fy"], g.sym["Fu"]
    return ca.Function(
        "gpc_rst",
        [g.sym["theta"]],
        [ca.mtimes(K, Fu), ca.mtimes(K, Fy), ca.sum2(K)],
        ["theta"],
        ["R_tail", "S", "gain_sum"],
    )


def _rst_from_parts(
    r_tail: FloatArray, s_poly: FloatArray, gain_sum: float, t_c: FloatArray, dt: float
) -> RstController:
    R = _add(t_c, np.concatenate([[0.0], r_tail]))
    return RstController(R=R, S=np.asarray(s_poly, dtype=float), T=gain_sum * t_c, dt=dt)


def rst_from_gpc(gpc: Gpc) -> RstController:
    """The RST form of a fixed-model :class:`~smampc.gpc.Gpc` (constant future reference).

    ``R = T_c + Σ_(k≥1) (K Fu)_k q⁻ᵏ``, ``S = K Fy``, ``T = (Σ_j K_j) T_c`` from the gain row K
    of eq. 41 and the free-response matrices of eqs. 32–36.

    Parameters
    ----------
    gpc : Gpc
        Fixed-model unconstrained GPC.

    Returns
    -------
    RstController

    Raises
    ------
    SettingsTypeError
        If ``gpc`` is not a :class:`~smampc.gpc.Gpc`.
    """
    if not isinstance(gpc, Gpc):
        raise SettingsTypeError(f"gpc must be a smampc.gpc.Gpc, got {type(gpc).__name__}")
    t_c = np.asarray(gpc.settings.t_filter, dtype=float)
    return _rst_from_parts(gpc.gain @ gpc.Fu, gpc.gain @ gpc.Fy, float(np.sum(gpc.gain)), t_c,
                           gpc.model.dt)


@dataclass(frozen=True, eq=False)
class LinearAnalysis:
    """Closed-loop analysis of an RST controller on a CARIMA plant.

    Attributes
    ----------
    rst : RstController
    plant : Carima
    loop : control.TransferFunction
        ``L = P S/(RΔ)``.
    char_poly : ndarray
        ``P_c = AΔR + q⁻⁽ᵈ⁺¹⁾BS`` (ascending powers of q⁻¹).
    poles : ndarray of complex
        Closed-loop poles (roots of ``z^n P_c(z⁻¹)``, poles at the origin dropped).
    stable : bool
        All poles strictly inside the unit circle.
    gain_margin : float
        Gain margin (factor, inf when the phase never crosses −180°); python-control's
        convention: with several phase crossovers, the one closest to 1 in log scale (a
        factor < 1 is a gain-*reduction* margin). All of them: ``gain_margins``.
    phase_margin : float
        Phase margin in degrees (inf when ``|L|`` never crosses 1); python-control's convention:
        with several gain crossovers, the signed margin of smallest magnitude, wrapped to
        (−180°, 180°] — a negative value can occur at a stable loop (check ``stable``) that
        crosses ``|L| = 1`` more than once. All of them: ``phase_margins``.
    gain_margins, phase_margins : tuple of float
        Every gain margin (at each −180° crossing) and every phase margin (deg, at each
        ``|L| = 1`` crossing), as ``control.stability_margins(loop, returnall=True)`` gives them.
    modulus_margin : float
        ``1 / max_ω |S_y|`` = distance of L to −1 (from ``control.stability_margins``).
    omega : ndarray
        Frequency grid (rad/s) up to the Nyquist frequency.
    sensitivity, complementary, control_sensitivity : ndarray of complex
        ``S_y``, ``T_y`` and ``KS`` on ``omega``.
    """

    rst: RstController
    plant: Carima
    loop: Any
    char_poly: FloatArray
    poles: ComplexArray
    stable: bool
    gain_margin: float
    phase_margin: float
    modulus_margin: float
    omega: FloatArray
    sensitivity: ComplexArray
    complementary: ComplexArray
    control_sensitivity: ComplexArray
    gain_margins: tuple[float, ...] = ()
    phase_margins: tuple[float, ...] = ()

    @property
    def max_sensitivity(self) -> float:
        """``max |S_y|`` on the grid (Ms)."""
        return float(np.max(np.abs(self.sensitivity)))

    def closed_loop_tf(self) -> Any:
        """Reference to output ``y/r = q⁻⁽ᵈ⁺¹⁾ B T / P_c`` as a TransferFunction.

        Returns
        -------
        control.TransferFunction
        """
        return _tf(np.convolve(_plant_num(self.plant), self.rst.T), self.char_poly, self.rst.dt)


def _plant_num(plant: Carima) -> FloatArray:
    return np.concatenate([np.zeros(plant.nk), plant.b])


def _analyze_rst(rst: RstController, plant: Carima, omega: FloatArray | None) -> LinearAnalysis:
    import control

    dt = plant.dt
    a_delta = np.convolve(plant.a, [1.0, -1.0])
    den = np.convolve(a_delta, rst.R)
    num = np.convolve(_plant_num(plant), rst.S)
    pc = _add(den, num)
    pc_trim = np.trim_zeros(pc, "b")
    poles = np.roots(pc_trim).astype(complex) if pc_trim.size > 1 else np.zeros(0, complex)
    stable = bool(np.all(np.abs(poles) < 1.0))
    loop = _tf(num, den, dt)
    om = np.linspace(1e-4, math.pi / dt, 2048) if omega is None else np.asarray(omega, float)
    Pc = _eval_qinv(pc, om, dt)
    S = _eval_qinv(den, om, dt) / Pc
    T = _eval_qinv(num, om, dt) / Pc
    KS = _eval_qinv(np.convolve(plant.a, rst.S), om, dt) / Pc
    with warnings.catch_warnings():
        # python-control evaluates L at its candidate crossings, z = 1 (Δ's pole) included,
        # and makes numpy warn about the division by zero there (an infinite gain it discards)
        warnings.filterwarnings("ignore", message="(divide by zero|invalid value) encountered",
                                category=RuntimeWarning)
        gm, pm, sm, *_ = control.stability_margins(loop)
        gms, pms, *_ = control.stability_margins(loop, returnall=True)
    return LinearAnalysis(
        rst=rst, plant=plant, loop=loop, char_poly=pc, poles=poles, stable=stable,
        gain_margin=float(gm), phase_margin=float(pm), modulus_margin=float(sm), omega=om,
        sensitivity=S, complementary=T, control_sensitivity=KS,
        gain_margins=tuple(float(v) for v in np.atleast_1d(gms)),
        phase_margins=tuple(float(v) for v in np.atleast_1d(pms)),
    )


def analyze(
    gpc: Gpc, *, plant: Carima | None = None, omega: ArrayLike | None = None
) -> LinearAnalysis:
    """Equivalent linear controller of ``gpc``, closed-loop poles, margins and sensitivities.

    Parameters
    ----------
    gpc : Gpc
        Fixed-model unconstrained GPC.
    plant : Carima, optional
        The plant the loop is closed on; default the prediction model itself (nominal loop).
        Must have the same ``dt``.
    omega : array_like, optional
        Frequencies (rad/s) for the sensitivity functions; default 2048 points up to π/dt.

    Returns
    -------
    LinearAnalysis

    Raises
    ------
    SettingsTypeError
        If ``gpc`` or ``plant`` has the wrong type.
    SettingsError
        If the plant's ``dt`` differs from the model's.
    """
    rst = rst_from_gpc(gpc)
    p = gpc.model if plant is None else plant
    if not isinstance(p, Carima):
        raise SettingsTypeError(f"plant must be a smampc.model.Carima, got {type(p).__name__}")
    if p.dt != gpc.model.dt:
        raise SettingsError(f"plant.dt={p.dt:g} differs from the model's dt={gpc.model.dt:g}")
    om = None if omega is None else check_array("omega", omega, min_len=1)
    return _analyze_rst(rst, p, om)


@dataclass(frozen=True, eq=False)
class FrozenTimeMargins:
    """Margins of the frozen-time linear loops along a logged adaptive run.

    All arrays have one entry per logged θ (NaN where θ was not finite or the law not
    finite). The loop is closed on the model θ itself (nominal frozen-time analysis).

    Attributes
    ----------
    time : ndarray
        Sample times ``k · dt`` (s).
    gain_margin, phase_margin, modulus_margin : ndarray
        Factor, degrees, and distance to −1.
    pole_radius : ndarray
        Largest closed-loop pole modulus.
    stable : ndarray of bool
    """

    time: FloatArray
    gain_margin: FloatArray
    phase_margin: FloatArray
    modulus_margin: FloatArray
    pole_radius: FloatArray
    stable: NDArray[np.bool_]


def frozen_time_margins(
    thetas: ArrayLike,
    *,
    na: int,
    nb: int,
    delay: int,
    n1: int,
    n2: int,
    nu: int,
    move_weight: float,
    dt: float,
    t_filter: ArrayLike | None = None,
) -> FrozenTimeMargins:
    """Gain, phase and modulus margins vs time from the θ logged along an adaptive run.

    Parameters
    ----------
    thetas : array_like, shape (n_samples, na + nb)
        Logged ``θ = [a1 … a_na, b0 … b_(nb−1)]``, one row per sample.
    na, nb, delay, n1, n2, nu, move_weight, t_filter
        The adaptive controller's sizes and tuning (one :class:`~smampc.gpc.GpcSettings`).
    dt : float
        Sample time (s), > 0.

    Returns
    -------
    FrozenTimeMargins

    Raises
    ------
    SettingsError
        If ``thetas`` does not have ``na + nb`` columns or a setting is out of range.
    """
    th = check_array("thetas", thetas, ndim=2, finite=False)
    na, nb = check_int("na", na, 0), check_int("nb", nb, 1)
    dt = check_range("dt", dt, 0.0, lo_open=True)
    if th.shape[1] != na + nb:
        raise SettingsError(
            f"thetas has {th.shape[1]} columns; na + nb = {na + nb} expected")
    design = GpcSettings(na, nb, delay, n1, n2, nu, move_weight, check_t_filter(t_filter))
    fn = _rst_function(design)
    t_c = np.asarray(design.t_filter, dtype=float)
    n = th.shape[0]
    out = {k: np.full(n, np.nan) for k in ("gm", "pm", "mm", "rad")}
    stable = np.zeros(n, dtype=bool)
    for k in range(n):
        if not np.all(np.isfinite(th[k])):
            continue
        r_tail, s_poly, ksum = (np.array(v, dtype=float).ravel() for v in fn(th[k]))
        if not (np.all(np.isfinite(r_tail)) and np.all(np.isfinite(s_poly))):
            continue
        rst = _rst_from_parts(r_tail, s_poly, float(ksum[0]), t_c, dt)
        model = Carima.from_theta(th[k], na, nb, delay=delay, dt=dt)
        res = _analyze_rst(rst, model, np.linspace(1e-4, math.pi / dt, 16))
        out["gm"][k], out["pm"][k], out["mm"][k] = (
            res.gain_margin, res.phase_margin, res.modulus_margin)
        out["rad"][k] = float(np.max(np.abs(res.poles))) if res.poles.size else 0.0
        stable[k] = res.stable
    return FrozenTimeMargins(
        time=np.arange(n, dtype=float) * dt, gain_margin=out["gm"], phase_margin=out["pm"],
        modulus_margin=out["mm"], pole_radius=out["rad"], stable=stable,
    )
