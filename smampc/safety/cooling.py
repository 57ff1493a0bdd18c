"""Online, one-sided estimate of the wire's cooling from in-band holding current.

Inside the transformation band the wire is its own thermometer: while the position says the
wire is neither fully extended nor fully contracted (``y_band_low ≤ y ≤ y_band_high``), its
temperature lies between the stress-shifted transformation temperatures,
``t_band_low ≤ T ≤ t_band_high`` (over lot variation and load, with margin). The current that
keeps it there is a calorimeter. Over a contiguous in-band segment of duration ``W`` the heat
balance of the wire (per unit length, ``smampc.safety.ThermalModel`` plus the latent heat)
gives, with ``R'_A ≤ R' ≤ R'_M`` (austenite and martensite resistance), ``T_amb ≥ t_amb_min``
and the stored heat bounded by the band's width and the whole latent heat::

    G' ≥ G'_L = (∫ I² R'_A dt − C' (t_band_high − t_band_low) − L') / (W (t_band_high − t_amb_min))

a *lower* bound of the convective conductance ``G'`` that no wire in the envelope can beat.
The protection model built from it (:meth:`CoolingEstimator.model`: conductance ``G'_L``,
resistance ``R'_M``, ambient ``t_amb_min``) predicts a steady state at least as hot as the
wire's for every current at or above the in-band holding current (``T_m(I) − T(I) ≥ 0`` for
``I ≥ I_hold``; below it the wire is below ``t_band_high``, far from the trip). This is the
resolution of the collinearity of convection and ambient at one operating point: the bound
pairs the lowest ambient with the conductance it implies, instead of fitting both.

Distrust, in code:

* one-sided: the learned conductance is never below the worst-case prior
  (``conductance_prior``: half the nominal convection) nor above ``conductance_max``
  (1.5 × the high end), and it is used only after ``window`` seconds of in-band data;
  until then the model is the worst case (prior conductance at ``t_amb_max``);
* frozen: a sample that is not ``trusted`` (rejected, a latched fault, a plausibility
  rule in doubt) ends the segment, and so does a position that has not changed for
  ``frozen_max`` seconds (a stuck wiper reading mid-band would otherwise "prove" any
  current safe) or that leaves the band;
* forgetting: between segments the learned conductance relaxes back to the prior with time
  constant ``keep`` (the wire's surroundings may change), so an old proof fades.

Everything is a function of scalars on floats or CasADi SX through the ops of
:mod:`smampc.safety.protection` (:func:`cooling_update`), so the same estimate can sit in a step
graph and its generated C; :class:`CoolingEstimator` is the Python object.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from smampc._lib.validation import check_range
from smampc.exceptions import SettingsTypeError
from smampc.safety.protection import FLOAT_OPS, exp_neg

__all__ = ["CoolingBounds", "CoolingEstimator", "CoolingLimits", "LearnedThermal",
           "cooling_update"]

_D = 0.254e-3  # m, Flexinol 0.010"
_AREA = math.pi * _D * _D / 4.0


@dataclass(frozen=True)
class CoolingLimits:
    """Bounds of the envelope the cooling estimate is guaranteed over (SI units, °C).

    Parameters
    ----------
    heat_capacity : float, J/(m K)
        ``C' = ρ A0 c``.
    resistance_low, resistance_high : float, Ω/m
        ``R'_A`` and ``R'_M`` (austenite, martensite): the least and the most heating per A².
    conductance_prior : float, W/(m K)
        Worst-case convective conductance, used until data prove more (default: h = 30
        W/m²K, half the low end of the nominal 60–67).
    conductance_max : float, W/(m K)
        The most cooling ever credited (default: h = 105 W/m²K, 1.5 × the high end).
    latent_heat : float, J/m
        ``ρ A0 ΔH`` with the largest ΔH of the literature (24 kJ/kg).
    t_amb_min, t_amb_max : float, °C
        Ambient range of the envelope (10–40 °C).
    t_band_low, t_band_high : float, °C
        The wire's temperature range while ``y_band_low ≤ y ≤ y_band_high`` (Flexinol LT:
        Mf 42 … Af 78 °C at 172 MPa, shifted by the stress, ±5 °C lot variation, 3 K margin).
    y_band_low, y_band_high : float, mm
        Positions that prove the wire is partly transformed (not at either end of its stroke).
    window : float, s
        In-band time before a learned value is used.
    keep : float, s
        Relaxation time of the learned conductance back to the prior.
    frozen_epsilon, frozen_max : float
        A position unchanged (within ``frozen_epsilon`` mm) for ``frozen_max`` s ends the
        segment.
    t_trip, t_derate, t_reenable : float, °C
        Protection thresholds of the model (as :class:`~smampc.safety.ThermalModel`).
    """

    heat_capacity: float = 6450.0 * _AREA * 837.0
    resistance_low: float = 0.89e-6 / _AREA
    resistance_high: float = 1.00e-6 / _AREA
    conductance_prior: float = 30.0 * math.pi * _D
    conductance_max: float = 105.0 * math.pi * _D
    latent_heat: float = 6450.0 * _AREA * 24.0e3
    t_amb_min: float = 10.0
    t_amb_max: float = 40.0
    t_band_low: float = 32.0
    t_band_high: float = 85.0
    y_band_low: float = 0.3
    y_band_high: float = 4.0
    window: float = 30.0
    keep: float = 600.0
    frozen_epsilon: float = 1e-9
    frozen_max: float = 2.0
    t_trip: float = 120.0
    t_derate: float = 110.0
    t_reenable: float = 100.0

    def __post_init__(self) -> None:
        put = object.__setattr__
        for name in ("heat_capacity", "resistance_low", "conductance_prior", "window", "keep",
                     "frozen_max"):
            put(self, name, check_range(name, getattr(self, name), 0.0, lo_open=True))
        put(self, "resistance_high", check_range("resistance_high", self.resistance_high,
                                                 self.resistance_low))
        put(self, "conductance_max", check_range("conductance_max", self.conductance_max,
                                                 self.conductance_prior))
        put(self, "latent_heat", check_range("latent_heat", self.latent_heat, 0.0))
        put(self, "frozen_epsilon", check_range("frozen_epsilon", self.frozen_epsilon, 0.0))
        put(self, "t_amb_max", check_range("t_amb_max", self.t_amb_max, self.t_amb_min))
        put(self, "t_band_high", check_range("t_band_high", self.t_band_high, self.t_amb_max,
                                             lo_open=True))
        put(self, "t_band_low", check_range("t_band_low", self.t_band_low, hi=self.t_band_high))
        put(self, "y_band_high", check_range("y_band_high", self.y_band_high, self.y_band_low,
                                             lo_open=True))
        put(self, "t_trip", check_range("t_trip", self.t_trip, self.t_band_high, lo_open=True))
        put(self, "t_derate", check_range("t_derate", self.t_derate, self.t_amb_max,
                                          self.t_trip, lo_open=True, hi_open=True))
        put(self, "t_reenable", check_range("t_reenable", self.t_reenable, self.t_amb_max,
                                            self.t_trip, lo_open=True, hi_open=True))

    @property
    def slack(self) -> float:
        """Heat (J/m) a segment can store: band width × C' plus the whole latent heat."""
        return self.heat_capacity * (self.t_band_high - self.t_band_low) + self.latent_heat


@dataclass(frozen=True)
class CoolingBounds:
    """What the estimate says (all one-sided, in the protection's favour).

    Attributes
    ----------
    conductance : float, W/(m K)
        Lower bound of ``G' = h π d`` in use (the prior until learned).
    h_scale_low : float
        ``conductance`` over the nominal (h = 60 W/m²K): a lower bound of the wire's
        convection multiplier at the band's temperatures.
    ambient_high : float, °C
        The ambient the protection model uses with it (``t_amb_max`` with the prior,
        ``t_amb_min`` with a learned bound: see the module docstring).
    learned : bool
        Whether a learned value is in use.
    in_band_time : float, s
        Length of the current trusted in-band segment.
    """

    conductance: float
    h_scale_low: float
    ambient_high: float
    learned: bool
    in_band_time: float


class LearnedThermal:
    """A thermal model for :mod:`smampc.safety.protection`'s rules from a conductance and ambient.

    Has the attributes the rules read (``t_amb``, ``heating_gain``, ``inv_tau``, ``t_trip``,
    ``t_derate``, ``t_reenable``); works with float or SX values.

    Parameters
    ----------
    limits : CoolingLimits
        The wire's bounds (``resistance_high``, ``heat_capacity``, the trip temperatures).
    conductance : float or casadi.SX, W/(m K)
        The learned (worst-case) conductance ``G'``.
    ambient : float or casadi.SX, °C
        The ambient the model assumes.
    """

    def __init__(self, limits: CoolingLimits, conductance: Any, ambient: Any) -> None:
        self.t_amb = ambient
        self.heating_gain = limits.resistance_high * (1.0 / conductance)
        self.inv_tau = conductance * (1.0 / limits.heat_capacity)
        self.t_trip = limits.t_trip
        self.t_derate = limits.t_derate
        self.t_reenable = limits.t_reenable


def cooling_update(limits: CoolingLimits, state: tuple[Any, Any, Any, Any, Any],
                   current: Any, position: Any, dt: Any, trusted: Any,
                   ops: Any = FLOAT_OPS) -> tuple[tuple[Any, Any, Any, Any, Any], Any, Any]:
    """One sample of the cooling estimate.

    Parameters
    ----------
    limits : CoolingLimits
        The wire's bounds and the learning's windows.
    state : (energy J/m, time s, conductance W/(m K), y_last mm, frozen_run s)
        The trusted in-band segment's ``∫ I² R'_A dt`` and duration, the learned conductance,
        the last position and how long it has not changed.
    current : A
        Current applied over the last ``dt``.
    position : mm
        The measurement at the end of the interval.
    dt : s
        Elapsed time.
    trusted :
        The measurement is valid and no plausibility rule or fault doubts it.
    ops : FloatProtectionOps or the step graph's CasADi ops
        The operations beyond ``+ − × /`` (default the float ones).

    Returns
    -------
    state_next, conductance, ambient
        The model's conductance (W/(m K)) and ambient (°C) for the protection.
    """
    energy, seg_t, g, y_last, run = state
    same = ops.fabs(position - y_last) <= limits.frozen_epsilon
    run_next = ops.where(same, run + dt, 0.0)
    in_band = ops.and_(trusted, ops.and_(
        ops.and_(position >= limits.y_band_low, position <= limits.y_band_high),
        run_next < limits.frozen_max))
    e_next = ops.where(in_band, energy + current * current * limits.resistance_low * dt, 0.0)
    t_next = ops.where(in_band, seg_t + dt, 0.0)
    cand = (e_next - limits.slack) * (1.0 / (limits.t_band_high - limits.t_amb_min)) / \
        ops.fmax(t_next, limits.window)
    cand = ops.where(t_next >= limits.window, ops.fmin(cand, limits.conductance_max), 0.0)
    relaxed = limits.conductance_prior + (g - limits.conductance_prior) * exp_neg(
        dt * (1.0 / limits.keep), ops)
    g_next = ops.fmax(ops.fmax(relaxed, cand), limits.conductance_prior)
    y_next = ops.where(trusted, position, y_last)
    learned = g_next > limits.conductance_prior
    ambient = ops.where(learned, limits.t_amb_min, limits.t_amb_max)
    return (e_next, t_next, g_next, y_next, run_next), g_next, ambient


class CoolingEstimator:
    """The cooling estimate as a Python object (see the module docstring).

    Parameters
    ----------
    limits : CoolingLimits, optional
        Defaults: the paper's wire (Flexinol 0.010" LT, 120 mm, 8 N) over h_scale 0.5–1.5
        and ambient 10–40 °C.

    Examples
    --------
    >>> est = CoolingEstimator()
    >>> b = est.bounds
    >>> b.learned, round(b.h_scale_low, 2)
    (False, 0.5)
    >>> for _ in range(400):  # 40 s holding mid-band at 0.42 A
    ...     b = est.update(0.42, 2.5 + 0.01 * (_ % 2), 0.1)
    >>> b.learned and b.conductance > est.limits.conductance_prior
    True
    """

    def __init__(self, limits: CoolingLimits | None = None) -> None:
        self.limits = CoolingLimits() if limits is None else limits
        if not isinstance(self.limits, CoolingLimits):
            raise SettingsTypeError(f"limits={limits!r} must be a CoolingLimits")
        self.reset()

    def reset(self) -> None:
        """Forget everything: the worst-case prior."""
        self._state: tuple[Any, ...] = (0.0, 0.0, self.limits.conductance_prior, -1e3, 0.0)
        self._g = self.limits.conductance_prior
        self._amb = self.limits.t_amb_max

    def update(self, current: float, position: float, dt: float, *,
               trusted: bool = True) -> CoolingBounds:
        """Feed one sample (A applied over ``dt`` s, position mm at its end); the new bounds.

        ``trusted=False`` (a rejected sample, a fault, a plausibility rule in doubt) freezes
        the learning: the segment ends and the learned value only relaxes toward the prior.
        A non-finite value is never trusted.

        Parameters
        ----------
        current : float, A
            Current applied over the interval.
        position : float, mm
            The measurement at its end.
        dt : float, s
            The interval's length (> 0 for a trusted sample).
        trusted : bool
            The sample may feed the learning.

        Returns
        -------
        CoolingBounds
            The bounds after the sample (:attr:`bounds`).
        """
        vals = (float(current), float(position), float(dt))
        ok = bool(trusted) and all(math.isfinite(v) for v in vals) and vals[2] > 0.0
        i, y, d = (v if math.isfinite(v) else 0.0 for v in vals)
        d = max(d, 0.0)
        self._state, self._g, self._amb = cooling_update(
            self.limits, self._state, i, y if ok else self._state[3], d, ok)
        return self.bounds

    @property
    def bounds(self) -> CoolingBounds:
        """The current bounds."""
        nominal = 60.0 * math.pi * _D
        return CoolingBounds(conductance=float(self._g), h_scale_low=float(self._g) / nominal,
                             ambient_high=float(self._amb),
                             learned=bool(self._g > self.limits.conductance_prior),
                             in_band_time=float(self._state[1]))

    def model(self) -> LearnedThermal:
        """The worst-case thermal model consistent with the data (for the protection rules).

        Returns
        -------
        LearnedThermal
            With the learned conductance and the ambient it allows.
        """
        return LearnedThermal(self.limits, self._g, self._amb)
