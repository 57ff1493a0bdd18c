"""Measure the simulator's validation targets (the SMA rig's specification) on the simulator.

Every function runs the simulated rig (:class:`~smampc.plant.SmaActuator`) and returns a list
of :class:`ValidationResult` rows: the measured value, the target, the acceptance interval and
whether the measurement falls inside it. :func:`run_validations` runs all of them;
:func:`format_table` renders the rows as text.

Where the spec gives a target without a tolerance ("about 1 s", "≈ 5 s") the interval chosen
here is stated in the row's ``note``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from smampc.plant import physics as ph
from smampc.plant._actuator import SmaActuator
from smampc.plant._parameters import SmaParameters
from smampc.plant._settling import settle_current

__all__ = [
    "DYNALLOY_COOLING_TIMES",
    "ValidationResult",
    "format_table",
    "run_validations",
    "validate_cooling_dead_time",
    "validate_cooling_time_constants",
    "validate_full_stroke",
    "validate_heating_times",
    "validate_lot_variation",
    "validate_minor_loops",
    "validate_overheat_and_energy",
    "validate_return_point_memory",
]

#: Dynalloy's published LT cooling (relaxation) times, s, by diameter in inches.
DYNALLOY_COOLING_TIMES: dict[float, float] = {
    0.003: 0.8, 0.004: 1.1, 0.005: 1.6, 0.006: 2.0, 0.008: 3.2,
    0.010: 5.4, 0.012: 8.1, 0.015: 10.5, 0.020: 16.8,
}


@dataclass(frozen=True)
class ValidationResult:
    """One measured validation target.

    Attributes
    ----------
    item : int
        Number of the target in the spec (1–7).
    name : str
        What was measured.
    measured : float
        The measured value, in ``unit``.
    target : float
        The spec's value.
    lower, upper : float
        Acceptance interval (inclusive).
    unit : str
        Unit of ``measured``/``target``.
    note : str
        How it was measured / where the tolerance comes from.
    """

    item: int
    name: str
    measured: float
    target: float
    lower: float
    upper: float
    unit: str
    note: str = ""

    @property
    def passed(self) -> bool:
        """``lower ≤ measured ≤ upper`` (and finite)."""
        return bool(math.isfinite(self.measured) and self.lower <= self.measured <= self.upper)


def _crossing_time(t: NDArray[np.float64], v: NDArray[np.float64], level: float,
                   *, rising: bool) -> float:
    """First time ``v`` crosses ``level`` (linear interpolation), NaN if never."""
    hit = v >= level if rising else v <= level
    idx = np.flatnonzero(hit)
    if idx.size == 0:
        return math.nan
    k = int(idx[0])
    if k == 0:
        return float(t[0])
    v0, v1 = v[k - 1], v[k]
    frac = (level - v0) / (v1 - v0) if v1 != v0 else 0.0
    return float(t[k - 1] + frac * (t[k] - t[k - 1]))


# ----------------------------------------------------------------------------- 1
def validate_cooling_time_constants(
    base: SmaParameters | None = None, *, tolerance: float = 0.25
) -> list[ValidationResult]:
    """Target 1: thermal time constant vs Dynalloy's cooling times, nine diameters, ±25 %.

    For each Flexinol size the wire starts fully austenitic at ``Af(σ) + 5 K`` with no current;
    the measured τ is the log-mean cooling time over the stretch the wire cools through
    before it relaxes, ``τ = (t₂ − t₁) / ln((T₁ − T_a)/(T₂ − T_a))`` between ``T₁ = Af(σ)``
    and ``T₂ = Ms(σ)`` (sensible heat only there; equals ``ρ c d / (4 h)`` at the effective
    mean h).

    Parameters
    ----------
    base : SmaParameters, optional
        Source of ``t_amb`` and ``h_scale`` for every size; default ``SmaParameters()``.
    tolerance : float, default 0.25
        Relative acceptance band around each target, –.

    Returns
    -------
    list of ValidationResult
        One row per diameter (τ in s).
    """
    base = SmaParameters() if base is None else base
    out = []
    for inch, target in DYNALLOY_COOLING_TIMES.items():
        p = SmaParameters.flexinol(inch, t_amb=base.t_amb, h_scale=base.h_scale)
        tt = p.transformation_temperatures()
        p = dataclasses.replace(p, initial_temperature=tt["a_f"] + 5.0, initial_martensite=0.0)
        step = max(target / 200.0, 0.002)
        n = math.ceil(3.0 * target / step)
        tr = SmaActuator(p, seed=0).simulate(np.zeros(n), dt=min(step, p.dt))
        t1 = _crossing_time(tr.time, tr.temperature, tt["a_f"], rising=False)
        t2 = _crossing_time(tr.time, tr.temperature, tt["m_s"], rising=False)
        tau = (t2 - t1) / math.log((tt["a_f"] - p.t_amb) / (tt["m_s"] - p.t_amb))
        out.append(ValidationResult(
            1, f'cooling time constant {inch:.3f}"', tau, target, target * (1 - tolerance),
            target * (1 + tolerance), "s",
            f"log-mean cooling Af(σ)→Ms(σ), Dynalloy LT ±{tolerance:.0%}"))
    return out


# ----------------------------------------------------------------------------- 2
def _heated_and_cooled(params: SmaParameters) -> tuple[float, float]:
    """Contraction (mm) after holding Af(σ) + 20 K, and after cooling back to ambient."""
    hot = params.transformation_temperatures()["a_f"] + 20.0
    act = SmaActuator(params, seed=0)
    current = params.steady_current(hot, 0.0)
    act.simulate(np.full(int(20.0 / params.dt), min(current, params.i_max)))
    x_hot = act.last.position
    act.simulate(np.zeros(int(60.0 / params.dt)))
    return x_hot, act.last.position


def validate_full_stroke(params: SmaParameters | None = None) -> list[ValidationResult]:
    """Target 2: full stroke under 8 N, 5.0 ± 0.3 mm (heated to Af(σ)+20 K, then cooled).

    Parameters
    ----------
    params : SmaParameters, optional
        The wire and plant settings; default ``SmaParameters()``.

    Returns
    -------
    list of ValidationResult
        One row (stroke in mm).
    """
    params = SmaParameters() if params is None else params
    x_hot, x_cold = _heated_and_cooled(params)
    return [ValidationResult(2, "full stroke under the dead weight", x_hot - x_cold, 5.0,
                             4.7, 5.3, "mm", "held at Af(σ)+20 K for 20 s, cooled 60 s")]


# ----------------------------------------------------------------------------- 3
def validate_heating_times(params: SmaParameters | None = None) -> list[ValidationResult]:
    """Target 3: time to 95 % of stroke from ambient at 0.85 A (1–2 s) and 1.05 A (≈1 s).

    Parameters
    ----------
    params : SmaParameters, optional
        The wire and plant settings; default ``SmaParameters()``. ``i_max`` is raised to at
        least 1.05 A for this test.

    Returns
    -------
    list of ValidationResult
        One row per current (times in s).
    """
    params = SmaParameters() if params is None else params
    stroke = params.full_stroke() * 1e3
    p = dataclasses.replace(params, i_max=max(params.i_max, 1.05))
    out = []
    for current, target, lo, hi, note in (
        (0.85, 1.5, 1.0, 2.0, "spec: 1–2 s"),
        (1.05, 1.0, 0.7, 1.3, "spec: about 1 s (Dynalloy's 1 s current); ±0.3 s chosen here"),
    ):
        tr = SmaActuator(p, seed=0).simulate(np.full(400, current), dt=0.01)
        t95 = _crossing_time(tr.time, tr.position, 0.95 * stroke, rising=True)
        out.append(ValidationResult(3, f"time to 95 % stroke at {current:.2f} A", t95, target,
                                    lo, hi, "s", note))
    return out


# ----------------------------------------------------------------------------- 4
def validate_cooling_dead_time(params: SmaParameters | None = None) -> list[ValidationResult]:
    """Target 4: after a heating→cooling reversal at 87 °C the wire holds until Ms(σ).

    Heated at 0.85 A (10 ms steps) until T ≥ 87 °C, then 0 A. Measured: the time until the
    contraction has fallen by 2 % of the stroke (target ≈ 5 s; 3.5–6.5 s accepted), and the
    wire temperature at that moment against Ms(σ) (±2 K).

    Parameters
    ----------
    params : SmaParameters, optional
        The wire and plant settings; default ``SmaParameters()``.

    Returns
    -------
    list of ValidationResult
        Dead time (s) and temperature at the start of extension (°C).
    """
    params = SmaParameters() if params is None else params
    act = SmaActuator(params, seed=0)
    while act.last.temperature < 87.0:
        act.step(min(0.85, params.i_max), 0.01)
    x0 = act.last.position
    t_rev = act.time
    tr = act.simulate(np.zeros(1500), dt=0.01)
    level = x0 - 0.02 * params.full_stroke() * 1e3
    t_on = _crossing_time(tr.time, tr.position, level, rising=False)
    temp_on = float(np.interp(t_on, tr.time, tr.temperature))
    ms = params.transformation_temperatures()["m_s"]
    return [
        ValidationResult(4, "cooling dead time after reversal at 87 °C", t_on - t_rev, 5.0,
                         3.5, 6.5, "s", "until 2 % of stroke is lost; spec ≈ 5 s, ±1.5 s here"),
        ValidationResult(4, "temperature when extension starts", temp_on, ms, ms - 2.0,
                         ms + 2.0, "°C", "target Ms(σ) ± 2 K"),
    ]


# ----------------------------------------------------------------------------- 5
def major_branches(params: SmaParameters, temperature: NDArray[np.float64],
                   stress: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                       NDArray[np.float64]]:
    """Major-loop bounds of ξ at given T (°C) and σ (Pa): ``(f_c(θ_M), f_h(θ_A))``.

    Parameters
    ----------
    params : SmaParameters
        The wire and plant settings.
    temperature : ndarray, shape (n,)
        Wire temperatures, °C.
    stress : ndarray, shape (n,)
        Wire stresses, Pa.

    Returns
    -------
    fc : ndarray, shape (n,)
        Lower bound f_c(θ_M), –.
    fh : ndarray, shape (n,)
        Upper bound f_h(θ_A), –.
    """
    pv = params.physics_values()
    fc = np.empty_like(temperature)
    fh = np.empty_like(temperature)
    for i, (t, s) in enumerate(zip(temperature, stress, strict=True)):
        fh[i] = ph.branch_heating(ph.FLOAT_OPS, pv, 0.0, t - (s - params.sigma_ref) / params.c_a,
                                  branch=params.branch)[0]
        fc[i] = ph.branch_cooling(ph.FLOAT_OPS, pv, 0.0, t - (s - params.sigma_ref) / params.c_m,
                                  branch=params.branch)[0]
    return fc, fh


def minor_loop_current(params: SmaParameters, dt: float) -> NDArray[np.float64]:
    """A current programme of partial loops: heat into the band, reverse, repeat, re-join.

    Heats to the middle of the austenite band, cools into the martensite band, heats back
    part way (nested minor loops), then heats through Af(σ) and finally cools through Mf(σ):
    the path must stay inside the major loop and re-join it at both band ends.

    Parameters
    ----------
    params : SmaParameters
        The wire settings (``i_max`` limits the heating current).
    dt : float
        Sample period of the programme, s.

    Returns
    -------
    ndarray, shape (n,)
        Current per sample, A.
    """
    def seg(current: float, seconds: float) -> NDArray[np.float64]:
        return np.full(round(seconds / dt), current)

    i1 = min(0.85, params.i_max)
    return np.concatenate([
        seg(i1, 1.25), seg(0.0, 6.0), seg(0.5, 1.2), seg(0.0, 1.5), seg(0.45, 2.0),
        seg(0.0, 4.0), seg(0.6, 1.0), seg(0.0, 2.0), seg(i1, 2.0), seg(0.0, 3.0),
        seg(0.5, 1.5), seg(0.0, 25.0),
    ])


def validate_minor_loops(params: SmaParameters | None = None) -> list[ValidationResult]:
    """Target 5: minor loops inside the major loop, re-joining it; rate (in)dependence.

    Measured (all on simulator runs):

    * largest excursion of ξ outside ``[f_c(θ_M), f_h(θ_A)]`` along the minor-loop
      programme (target 0; ≤ 1e-4 accepted, i.e. 0.5 µm of stroke);
    * distance ``|ξ − f_h|`` once heated through Af(σ)+5 K and ``|ξ − f_c|`` once cooled to
      Mf(σ)−5 K after the minor loops (re-joining; ≤ 2e-3);
    * position-vs-temperature: heating from ambient at 0.55 A and at 1.0 A traces the same
      x(T) (max difference over the band, ≤ 1e-3 mm: rate-independent);
    * position-vs-current: the current at half stroke on the rising leg of a 20 s and of an
      80 s triangle differ (thermal lag, ≥ 0.01 A: rate-dependent).

    Parameters
    ----------
    params : SmaParameters, optional
        The wire and plant settings; default ``SmaParameters()``.

    Returns
    -------
    list of ValidationResult
        One row per measurement above.
    """
    params = SmaParameters() if params is None else params
    tt = params.transformation_temperatures()
    dt = 0.02
    act = SmaActuator(params, seed=0)
    tr = act.simulate(minor_loop_current(params, dt), dt=dt)
    fc, fh = major_branches(params, tr.temperature, tr.stress)
    excursion = float(np.max(np.maximum(tr.martensite - fh, fc - tr.martensite)))
    excursion = max(excursion, 0.0)
    # re-joining: last time above Af+5 (heating end) and the end of the final cooling
    hot = np.flatnonzero(tr.temperature >= tt["a_f"] + 5.0)
    rejoin_h = float(np.max(np.abs(tr.martensite[hot] - fh[hot]))) if hot.size else math.nan
    cold_idx = np.flatnonzero(tr.temperature <= tt["m_f"] - 5.0)
    cold_idx = cold_idx[cold_idx > (hot[-1] if hot.size else 0)]
    rejoin_c = float(np.max(np.abs(tr.martensite[cold_idx] - fc[cold_idx]))) \
        if cold_idx.size else math.nan

    p_hi = dataclasses.replace(params, i_max=max(params.i_max, 1.0))
    grid = np.linspace(tt["a_s"] - 2.0, tt["a_f"] + 2.0, 60)
    curves = []
    for current in (0.55, 1.0):
        h = SmaActuator(p_hi, seed=0).simulate(np.full(4000, current), dt=0.002)
        k = int(np.argmax(h.temperature >= tt["a_f"] + 3.0))
        curves.append(np.interp(grid, h.temperature[: k + 1], h.position[: k + 1]))
    xt_diff = float(np.max(np.abs(curves[0] - curves[1])))

    half = 0.5 * params.full_stroke() * 1e3
    i_half = []
    for period in (20.0, 80.0):
        n = int(period / params.dt)
        tri = np.concatenate([np.linspace(0, 0.6, n // 2), np.linspace(0.6, 0, n - n // 2)])
        t = SmaActuator(params, seed=0).simulate(tri)
        k = int(np.argmax(t.position[1:] >= half))
        i_half.append(float(tri[k]))
    xi_lag = i_half[0] - i_half[1]
    return [
        ValidationResult(5, "excursion outside the major loop", excursion, 0.0, 0.0, 1e-4, "–",
                         "max of ξ − f_h, f_c − ξ along nested partial loops (1e-4 of ξ "
                         "= 0.5 µm; RK4 error at the cosine branches' kinks is ~3e-6)"),
        ValidationResult(5, "re-joins heating branch above Af(σ)+5 K", rejoin_h, 0.0, 0.0,
                         2e-3, "–", "|ξ − f_h(θ_A)|"),
        ValidationResult(5, "re-joins cooling branch below Mf(σ)−5 K", rejoin_c, 0.0, 0.0,
                         2e-3, "–", "|ξ − f_c(θ_M)|"),
        ValidationResult(5, "x(T) at 0.55 A vs 1.0 A heating", xt_diff, 0.0, 0.0, 1e-3, "mm",
                         "rate-independent material loop"),
        ValidationResult(5, "I at half stroke: 20 s vs 80 s triangle", xi_lag, 0.05, 0.01,
                         math.inf, "A", "rate-dependent x(I) loop (thermal lag), > 0.01 A"),
    ]


# ----------------------------------------------------------------------------- 5 (memory)
def hold_state_actuator(params: SmaParameters, position: float = 2.5, *,
                        settle_time: float = 100.0) -> tuple[SmaActuator, float]:
    """An actuator settled at ``position`` (mm) on the heating branch from ambient.

    The hold current is :func:`~smampc.plant.settle_current` (18 bisection steps); returns
    the actuator in that state and the current (A).

    Parameters
    ----------
    params : SmaParameters
        The wire and plant settings.
    position : float, default 2.5
        Contraction to hold, mm.
    settle_time : float, default 100.0
        Time the hold current is applied, s.

    Returns
    -------
    actuator : SmaActuator
        The actuator after settling.
    current : float
        The hold current, A.
    """
    n = round(settle_time / params.dt)
    current, _ = settle_current(params, position, settle_time=settle_time, iterations=18)
    act = SmaActuator(params, seed=0)
    act.simulate(np.full(n, current))
    return act, current


def dither_drift(params: SmaParameters, amplitude: float, period: float, *,
                 duration: float = 40.0, position: float = 2.5) -> tuple[float, float]:
    """Drift of a constant-mean-power square current dither from the hold state.

    From the hold state at ``position``, the current alternates every half ``period`` between
    ``I_h + amplitude`` and ``√(2 I_h² − (I_h + amplitude)²)`` (same mean I², hence the same
    mean Joule power as the hold current I_h) for ``duration`` s. Returns ``(first, drift)``:
    the position change over the first period, and the position change from the end of the
    first period to the end (mm).

    Parameters
    ----------
    params : SmaParameters
        The wire and plant settings.
    amplitude : float
        Upward current step of the dither above the hold current, A.
    period : float
        Dither period, s.
    duration : float, default 40.0
        Length of the dither run, s.
    position : float, default 2.5
        Hold position, mm.

    Returns
    -------
    first : float
        Position change over the first period, mm.
    drift : float
        Position change from the end of the first period to the end, mm.
    """
    act, i_hold = hold_state_actuator(params, position)
    n = max(2, round(period / params.dt))
    hi = i_hold + amplitude
    lo = math.sqrt(max(2.0 * i_hold**2 - hi**2, 0.0))
    cycle = np.concatenate([np.full(n // 2, hi), np.full(n - n // 2, lo)])
    tr = act.simulate(np.tile(cycle, max(2, round(duration / period))))
    return float(tr.position[n] - tr.position[0]), float(tr.position[-1] - tr.position[n])


def _run_until(act: SmaActuator, current: float, stop: Callable[[SmaActuator], bool],
               dt: float, limit: float = 120.0) -> list[tuple[float, float, float, float]]:
    """Hold ``current`` in steps of ``dt`` until ``stop``; returns (T, ξ, x mm, θ_A) rows."""
    rows = []
    sigma_shift = None
    t0 = act.time
    while not stop(act) and act.time - t0 < limit:
        act.step(current, dt)
        last = act.last
        if sigma_shift is None:
            sigma_shift = (last.stress - act.params.sigma_ref) / act.params.c_a
        rows.append((last.temperature, last.martensite, last.position,
                     last.temperature - sigma_shift))
    return rows


def return_point_excursion(params: SmaParameters, *, t_cool: float | None = None,
                           dt: float = 0.005) -> dict[str, float]:
    """Heat from martensite to mid-band T₁, cool to T₂ inside the band, reheat through T₁.

    T₁ is the middle of the heating band, Af(σ)/As(σ) mean; T₂ (default Mf(σ) + 2 K) is low
    enough that the cooling transforms ξ substantially. Measured, interpolating the reheating
    leg at the reversal's effective temperature θ_A,1 (stored in the plant's memory):

    * ``return_error``: |ξ(θ_A,1) on reheating − ξ at the reversal|;
    * ``cooling_dxi``: ξ gained while cooling (the excursion must transform);
    * ``cooling_dx_mm`` / ``strain_dx_mm``: the position change over the cooling and the change
      the strain law implies for that ξ change;
    * ``wipe_error``: after re-passing T₁, max |ξ − ξ_ref| against a wire heated to the same
      temperatures without the excursion (the branch it was on before);
    * ``inside_error``: largest excursion of ξ outside the major loop.

    Parameters
    ----------
    params : SmaParameters
        The wire and plant settings.
    t_cool : float, optional
        Lower temperature T₂, °C; default Mf(σ) + 2 K.
    dt : float, default 0.005
        Simulation step, s.

    Returns
    -------
    dict of str to float
        The quantities above (ξ errors in –, ``*_mm`` in mm) and ``t1``, ``t2`` (°C).
    """
    tt = params.transformation_temperatures()
    t1 = 0.5 * (tt["a_s"] + tt["a_f"])
    t2 = tt["m_f"] + 2.0 if t_cool is None else t_cool
    i_heat = min(0.6, params.i_max)
    act = SmaActuator(params, seed=0)
    rise = _run_until(act, i_heat, lambda a: a.last.temperature >= t1, dt)
    # the reversal: the last sample of the heating leg (the heat flow turns there)
    _, xi_r, x_r, theta_r = rise[-1]
    cool = _run_until(act, 0.0, lambda a: a.last.temperature <= t2, dt)
    xi_cold, x_cold = cool[-1][1], cool[-1][2]
    heat = _run_until(act, i_heat, lambda a: a.last.temperature >= tt["a_f"] + 3.0, dt)
    th = np.array([r[3] for r in heat])
    xi = np.array([r[1] for r in heat])
    k = int(np.argmax(th >= theta_r))
    frac = (theta_r - th[k - 1]) / (th[k] - th[k - 1])
    xi_back = float(xi[k - 1] + frac * (xi[k] - xi[k - 1]))
    # reference: straight heating (no excursion), ξ as a function of θ_A after the reversal
    ref = SmaActuator(params, seed=0)
    ref_rows = _run_until(ref, i_heat, lambda a: a.last.temperature >= tt["a_f"] + 3.0, dt)
    th_ref = np.array([r[3] for r in ref_rows])
    xi_ref = np.array([r[1] for r in ref_rows])
    after = th > theta_r + 0.05
    wipe = float(np.max(np.abs(xi[after] - np.interp(th[after], th_ref, xi_ref))))
    pv = params.physics_values()
    sigma = params.stress

    def x_of(v: float) -> float:
        return 1e3 * float(ph.contraction(ph.FLOAT_OPS, pv, v, sigma))

    t_all = np.array([r[0] for r in cool + heat])
    xi_all = np.array([r[1] for r in cool + heat])
    fc, fh = major_branches(params, t_all, np.full_like(t_all, sigma))
    inside = float(max(np.max(np.maximum(xi_all - fh, fc - xi_all)), 0.0))
    return {
        "return_error": abs(xi_back - xi_r), "cooling_dxi": xi_cold - xi_r,
        "cooling_dx_mm": x_cold - x_r, "strain_dx_mm": x_of(xi_cold) - x_of(xi_r),
        "wipe_error": wipe, "inside_error": inside, "t1": t1, "t2": t2,
    }


def _hotter(act: SmaActuator, *, level: float) -> bool:
    return act.last.temperature >= level


def congruency_deviation(params: SmaParameters, *, dt: float = 0.005) -> float:
    """Height difference (ξ) of two minor loops between the same temperatures at two histories.

    Both loops cycle between Ms(σ) − 4 K and As(σ) + 4 K; one is entered from full
    martensite (after heating to the lower end), the other after a partial transformation
    (heated to mid-band first). A Preisach model would give congruent loops (equal height);
    the turning-point model need not — this is the deviation it has.

    Parameters
    ----------
    params : SmaParameters
        The wire and plant settings.
    dt : float, default 0.005
        Simulation step, s.

    Returns
    -------
    float
        Absolute difference of the two loop heights, – (in ξ).
    """
    tt = params.transformation_temperatures()
    lo_t, hi_t = tt["m_s"] - 4.0, tt["a_s"] + 4.0
    heights = []
    for first in (lo_t, 0.5 * (tt["a_s"] + tt["a_f"])):
        act = SmaActuator(params, seed=0)
        _run_until(act, 0.6, functools.partial(_hotter, level=first), dt)
        _run_until(act, 0.0, lambda a: a.last.temperature <= lo_t, dt)
        up = _run_until(act, 0.6, lambda a: a.last.temperature >= hi_t, dt)
        down = _run_until(act, 0.0, lambda a: a.last.temperature <= lo_t, dt)
        heights.append(max(r[1] for r in down) - min(r[1] for r in up))
    return abs(heights[0] - heights[1])


def validate_return_point_memory(params: SmaParameters | None = None
                                 ) -> list[ValidationResult]:
    """Target 5 (memory): dither drift, return-point memory, wiping-out, inner loops transform.

    * constant-mean-power current dither from the hold state (2.5 mm), ±0.02 and ±0.05 A at
      periods 0.4, 1 and 2 s for 40 s: position drift after the first period ≤ 0.05 mm;
    * :func:`return_point_excursion`: ξ back at the reversal within 1e-3, the cooling changes
      ξ by ≥ 0.2 and moves the wire by the change the strain law implies (±2 %), the reheated
      trajectory re-joins the branch it was on (≤ 2e-3), inside the major loop (≤ 1e-4);
    * congruency of minor loops is not required: its deviation is reported (no limit).

    With ``hysteresis="duhem"`` the dither and return-point rows fail: that is the artefact
    the memory removes.

    Parameters
    ----------
    params : SmaParameters, optional
        The wire and plant settings; default ``SmaParameters()``.

    Returns
    -------
    list of ValidationResult
        Dither, return-point, wiping-out and congruency rows.
    """
    params = SmaParameters() if params is None else params
    rows = []
    for amp in (0.02, 0.05):
        for period in (0.4, 1.0, 2.0):
            _, drift = dither_drift(params, amp, period)
            rows.append(ValidationResult(
                5, f"dither ±{amp:.2f} A, {period:g} s: drift after 1st period", abs(drift),
                0.0, 0.0, 0.05, "mm", "constant mean Joule power from the hold state, 40 s"))
    ex = return_point_excursion(params)
    rows += [
        ValidationResult(5, "return point: ξ back at the reversal", ex["return_error"], 0.0,
                         0.0, 1e-3, "–", f"heat to {ex['t1']:.1f} °C, cool to "
                         f"{ex['t2']:.1f} °C, reheat"),
        ValidationResult(5, "return point: ξ change of the excursion", ex["cooling_dxi"], 0.2,
                         0.2, 1.0, "–", "the minor loop must transform (≥ 0.2)"),
        ValidationResult(5, "return point: wire moves as ξ implies",
                         abs(ex["cooling_dx_mm"] / ex["strain_dx_mm"] - 1.0)
                         if ex["strain_dx_mm"] else math.nan, 0.0, 0.0, 0.02, "–",
                         "|Δx / Δx(ξ) − 1| over the cooling"),
        ValidationResult(5, "wiping-out: back on the earlier branch", ex["wipe_error"], 0.0,
                         0.0, 2e-3, "–", "max |ξ − ξ(no excursion)| after re-passing T₁"),
        ValidationResult(5, "return point: inside the major loop", ex["inside_error"], 0.0,
                         0.0, 1e-4, "–", "max of ξ − f_h, f_c − ξ"),
        ValidationResult(5, "congruency deviation of minor loops (reported)",
                         congruency_deviation(params), 0.0, 0.0, math.inf, "–",
                         "not required; two loops Ms−4 K … As+4 K, different histories"),
    ]
    return rows


# ----------------------------------------------------------------------------- 6
def validate_overheat_and_energy(params: SmaParameters | None = None
                                 ) -> list[ValidationResult]:
    """Target 6: continuous 0.85 A trips the guard; the energy balance closes.

    60 s at ``i_max``: guard trips (≥ 1), peak temperature (≤ t_cutoff + 1 K), and the
    relative closure ``|E_J − E_loss − (C ΔT − Λ Δξ)| / E_J`` (≤ 1e-9), with C the wire's heat
    capacity and Λ its latent heat of full transformation.

    Parameters
    ----------
    params : SmaParameters, optional
        The wire and plant settings; default ``SmaParameters()``.

    Returns
    -------
    list of ValidationResult
        Guard trips, peak temperature (°C) and energy closure (–).
    """
    params = SmaParameters() if params is None else params
    act = SmaActuator(params, seed=0)
    u = params.i_max if params.drive == "current" else params.v_max
    tr = act.simulate(np.full(int(60.0 / params.dt), u))
    d_t = tr.temperature[-1] - tr.temperature[0]
    d_xi = tr.martensite[-1] - tr.martensite[0]
    e_store = params.heat_capacity * d_t - params.latent_heat_total * d_xi
    e_in = tr.energy_joule[-1] - tr.energy_loss[-1]
    closure = abs(e_in - e_store) / tr.energy_joule[-1]
    return [
        ValidationResult(6, "guard trips under continuous i_max (60 s)", tr.guard_trips, 1.0,
                         1.0, math.inf, "trips", f"cut-off {params.t_cutoff:g} °C"),
        ValidationResult(6, "peak temperature under the guard", float(tr.temperature.max()),
                         params.t_cutoff, params.t_amb, params.t_cutoff + 1.0, "°C",
                         "≤ cut-off + 1 K (guard sampled every RK4 step)"),
        ValidationResult(6, "energy balance closure", closure, 0.0, 0.0, 1e-9, "–",
                         "|∫P − ∫Q − (CΔT − ΛΔξ)| / ∫P"),
    ]


# ----------------------------------------------------------------------------- 7
def validate_lot_variation(params: SmaParameters | None = None, *, n_lots: int = 40,
                           seed: int = 2024) -> list[ValidationResult]:
    """Target 7: lot variation randomises temperatures (±5 °C), h_scale, load and ambient.

    Draws ``n_lots`` wires; measures the largest |As shift| (≤ 5 °C), the spread of h_scale,
    load and ambient actually produced, that the same seed reproduces the same wire, and the
    spread of the hot contraction of the varied wires heated at 0.6 A for 8 s (all
    within 4.5–5.6 mm: every lot wire is a working actuator).

    Parameters
    ----------
    params : SmaParameters, optional
        The wire and plant settings; default ``SmaParameters()``.
    n_lots : int, default 40
        Number of lot wires drawn.
    seed : int, default 2024
        Seed of the generator that draws the per-wire seeds.

    Returns
    -------
    list of ValidationResult
        One row per measurement above.
    """
    params = SmaParameters() if params is None else params
    rng = np.random.default_rng(seed)
    seeds = rng.integers(0, 2**31, size=n_lots)
    lots = [params.lot_variation(int(s)) for s in seeds]
    shift = np.array([q.a_s - params.a_s for q in lots])
    hs = np.array([q.h_scale / params.h_scale for q in lots])
    loads = np.array([q.load / params.load for q in lots])
    amb = np.array([q.t_amb for q in lots])
    same = float(params.lot_variation(int(seeds[0])) == lots[0])
    strokes = []
    for q in lots[:12]:
        tr = SmaActuator(q, seed=0).simulate(np.full(80, 0.6))
        strokes.append(tr.position[-1])
    s = np.array(strokes)
    return [
        ValidationResult(7, "largest |As shift| over lots", float(np.max(np.abs(shift))), 5.0,
                         2.5, 5.0, "°C", f"{n_lots} lots; used range must approach ±5 °C"),
        ValidationResult(7, "h_scale spread (max/min)", float(hs.max() / hs.min()), 3.0, 1.5,
                         3.0, "–", "U(0.5, 1.5)"),
        ValidationResult(7, "load spread (max/min)", float(loads.max() / loads.min()), 1.22,
                         1.05, 1.23, "–", "U(0.9, 1.1)"),
        ValidationResult(7, "ambient range", float(amb.max() - amb.min()), 30.0, 15.0, 30.0,
                         "K", "U(10, 40) °C"),
        ValidationResult(7, "same seed → same wire", same, 1.0, 1.0, 1.0, "–", "equality"),
        ValidationResult(7, "smallest hot contraction of lot wires (0.6 A, 8 s)",
                         float(s.min()), 5.0, 4.5, 5.6, "mm", "12 lot wires"),
    ]


# ----------------------------------------------------------------------------- all
VALIDATIONS: tuple[Callable[[SmaParameters], list[ValidationResult]], ...] = (
    validate_cooling_time_constants,
    validate_full_stroke,
    validate_heating_times,
    validate_cooling_dead_time,
    validate_minor_loops,
    validate_return_point_memory,
    validate_overheat_and_energy,
    validate_lot_variation,
)


def run_validations(params: SmaParameters | None = None, *,
                    progress: Callable[[str], None] | None = None) -> list[ValidationResult]:
    """Run all seven validations; ``progress`` (if given) is called with each one's name.

    Parameters
    ----------
    params : SmaParameters, optional
        The wire and plant settings; default ``SmaParameters()``.
    progress : callable, optional
        Called with each validation's function name before it runs.

    Returns
    -------
    list of ValidationResult
        The rows of all validations, in order.
    """
    params = SmaParameters() if params is None else params
    rows: list[ValidationResult] = []
    for fn in VALIDATIONS:
        if progress is not None:
            progress(fn.__name__)
        rows.extend(fn(params))
    return rows


def format_table(rows: Sequence[ValidationResult]) -> str:
    """The rows as a fixed-width text table (measured vs acceptance interval, pass/fail).

    Parameters
    ----------
    rows : sequence of ValidationResult
        The results to tabulate.

    Returns
    -------
    str
        The table, one line per row plus a header and a pass count.
    """
    lines = [f"{'#':>2} {'quantity':<46} {'measured':>12} {'target':>9} "
             f"{'accepted':>22} {'unit':<6} result"]
    for r in rows:
        acc = f"[{r.lower:.4g}, {r.upper:.4g}]"
        lines.append(f"{r.item:>2} {r.name:<46} {r.measured:>12.5g} {r.target:>9.4g} "
                     f"{acc:>22} {r.unit:<6} {'pass' if r.passed else 'FAIL'}")
    n_pass = sum(r.passed for r in rows)
    lines.append(f"{n_pass}/{len(rows)} passed")
    return "\n".join(lines)
