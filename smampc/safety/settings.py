"""Settings of the safety supervisor: sensor, command, thermal, watchdog and fallback limits.

Every class here is a frozen dataclass validated on construction: an invalid value raises
:class:`ValueError` (or :class:`TypeError` for a wrong type) naming the parameter, the value
and the allowed range. Limits are plain numbers, so the same numbers can be written into the C
state.

The thermal model is the lumped heat balance of the simulated rig's specification without the latent
term, per unit length of wire::

    C' dT/dt = I² R' − G' (T − T_amb),   C' = ρ A0 c,  G' = h π d,  R' = R / L0

with ``A0 = π d² / 4``. For a current held constant over ``dt`` it has the exact solution
(:meth:`ThermalModel.step`)::

    T(t + dt) = T_ss(I) + (T(t) − T_ss(I)) · exp(−dt / τ),  T_ss(I) = T_amb + I² R' / G',
    τ = C' / G'.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from smampc._lib.validation import check_finite, check_int, check_range
from smampc.safety.protection import PlausibilityLimits, thermal_advance, thermal_cap
from smampc.safety.state_ranges import DRIVE_CURRENT_MAX as _DRIVE_CURRENT_MAX

__all__ = [
    "CommandLimits",
    "FallbackSettings",
    "SensorLimits",
    "SupervisorSettings",
    "ThermalModel",
    "WatchdogSettings",
]

#: Lower end of the convection coefficient range for the default wire (W/m²K),
#: the simulated rig's specification (60–67 W/m²K at 50–110 °C): the low end over-estimates T.
H_LOW_DEFAULT = 60.0
#: Martensite resistivity of Flexinol (Ω m): the larger of the two phases, over-estimates I²R.
RESISTIVITY_MARTENSITE_DEFAULT = 1.00e-6


def _set(obj: object, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class SensorLimits:
    """Plausibility limits of the position measurement (potentiometer).

    A sample is *rejected* (the caller must skip its estimator update) when it is

    * non-finite (NaN, ±Inf) — a *disconnect*;
    * at or beyond an ADC rail, ``y <= rail_low`` or ``y >= rail_high`` — a *disconnect*;
    * outside the guard band ``[y_min, y_max]``;
    * implausibly fast: ``|y − y_ok| > max_rate · (t − t_ok) + rate_allowance``, with
      ``(t_ok, y_ok)`` the last accepted sample;
    * taken at a non-finite time or not after the previous sample's time;
    * stuck: ``stuck_samples`` consecutive samples within ``stuck_epsilon`` of each other's
      first value while the applied current exceeds ``stuck_current``.

    ``disconnect_limit`` consecutive disconnects, ``reject_limit`` consecutive rejections of
    any kind, or ``window_rejects`` rejections among the last ``window_samples`` samples (an
    intermittent sensor: a NaN on every other sample never makes a run of consecutive
    rejections) latch a FAULT (zero current until :meth:`Supervisor.rearm`). Re-arming needs
    ``rearm_samples`` consecutive accepted samples.

    Parameters
    ----------
    y_min, y_max : float, mm
        Guard band of plausible readings.
    rail_low, rail_high : float, mm
        ADC rails; a reading at or beyond them means a broken wire or wiper. Must satisfy
        ``rail_low <= y_min < y_max <= rail_high``. A rail inside the travel cannot be told
        from a real position; leave it outside and rely on the stuck detector.
    max_rate : float, mm/s
        Largest plausible speed of the wire (heating at 0.85 A covers the 5 mm stroke in
        1–2 s, the simulated rig's specification).
    rate_allowance : float, mm
        Noise and quantisation allowance added to the rate bound.
    stuck_samples : int
        Number of consecutive unchanged samples that count as stuck; 0 disables the check
        (needed for a noise-free simulated sensor at rest).
    stuck_epsilon : float, mm
        "Unchanged" tolerance.
    stuck_current : float, A
        The stuck check only runs while the applied current exceeds this.
    reject_limit : int
        Consecutive rejections of any kind that latch a FAULT.
    disconnect_limit : int
        Consecutive disconnects that latch a FAULT, in ``[1, 3]`` (the fault must be latched
        within 3 samples of a disconnect, the project's reliability targets).
    rearm_samples : int
        Consecutive accepted samples required before :meth:`Supervisor.rearm` succeeds.
    window_samples, window_rejects : int
        The intermittent-sensor rule: ``window_rejects`` rejections among the last
        ``window_samples`` latch a FAULT (defaults 5 of 10: half of one second's samples at
        0.1 s; a single glitch or spike never does). ``window_samples = 0`` disables it;
        ``1 ≤ window_rejects ≤ window_samples``.
    """

    y_min: float = -0.5
    y_max: float = 7.0
    rail_low: float = -1.0
    rail_high: float = 9.9
    max_rate: float = 20.0
    rate_allowance: float = 0.05
    stuck_samples: int = 50
    stuck_epsilon: float = 1e-9
    stuck_current: float = 0.3
    reject_limit: int = 5
    disconnect_limit: int = 2
    rearm_samples: int = 10
    window_samples: int = 10
    window_rejects: int = 5

    def __post_init__(self) -> None:
        y_min = check_finite("y_min", self.y_min)
        y_max = check_range("y_max", self.y_max, y_min, lo_open=True)
        _set(self, "y_min", y_min)
        _set(self, "y_max", y_max)
        _set(self, "rail_low", check_range("rail_low", self.rail_low, hi=y_min))
        _set(self, "rail_high", check_range("rail_high", self.rail_high, lo=y_max))
        _set(self, "max_rate", check_range("max_rate", self.max_rate, 0.0, lo_open=True))
        _set(self, "rate_allowance", check_range("rate_allowance", self.rate_allowance, 0.0))
        _set(self, "stuck_samples", check_int("stuck_samples", self.stuck_samples, 0))
        _set(self, "stuck_epsilon", check_range("stuck_epsilon", self.stuck_epsilon, 0.0))
        _set(self, "stuck_current", check_range("stuck_current", self.stuck_current, 0.0))
        _set(self, "reject_limit", check_int("reject_limit", self.reject_limit, 1))
        _set(self, "disconnect_limit", check_int("disconnect_limit", self.disconnect_limit, 1, 3))
        _set(self, "rearm_samples", check_int("rearm_samples", self.rearm_samples, 1))
        _set(self, "window_samples", check_int("window_samples", self.window_samples, 0))
        if self.window_samples:
            _set(self, "window_rejects",
                 check_int("window_rejects", self.window_rejects, 1, self.window_samples))


@dataclass(frozen=True)
class CommandLimits:
    """Limits on the current sent to the drive.

    Parameters
    ----------
    u_max : float, A
        Largest current (the drive's maximum, 0.85 A for the paper's rig), at most 5 A (the
        drive's range).
    u_min : float, A
        Smallest current a controller may request, in ``[0, u_max)``. Protection (fault,
        thermal trip or derating, watchdog) may still command less, down to 0: the drive can
        only heat, and 0 is its safe state.
    slew : float, A/s
        Largest rate of *increase* of the applied current. Decreases are never rate-limited
        (less current can only cool the wire): safety over smoothness.
    """

    u_max: float = 0.85
    u_min: float = 0.0
    slew: float = 8.5

    def __post_init__(self) -> None:
        # bounded by the drive's range (smampc.safety.state_ranges.DRIVE_CURRENT_MAX, 5 A)
        u_max = check_range("u_max", self.u_max, 0.0, _DRIVE_CURRENT_MAX, lo_open=True)
        _set(self, "u_max", u_max)
        _set(self, "u_min", check_range("u_min", self.u_min, 0.0, u_max, hi_open=True))
        _set(self, "slew", check_range("slew", self.slew, 0.0, lo_open=True))


@dataclass(frozen=True)
class ThermalModel:
    """Lumped thermal model of the wire used to estimate its temperature.

    Per unit length, ``C' dT/dt = I² R' − G' (T − T_amb)``. Build it from wire data with
    :meth:`from_wire` or from an ``SmaParameters``-like object with :meth:`from_parameters`.

    Parameters
    ----------
    heat_capacity : float, J/(m K)
        ``C' = ρ A0 c``.
    conductance : float, W/(m K)
        Convective conductance ``G' = h π d``.
    resistance : float, Ω/m
        Electrical resistance per unit length ``R' = R / L0``.
    t_amb : float, °C
        Ambient temperature (use the warmest expected).
    t_derate : float, °C
        Above this estimate the current limit falls linearly, reaching 0 at ``t_trip``.
    t_trip : float, °C
        Trip temperature: at or above it the current is cut until the estimate has cooled to
        ``t_reenable`` (enforced cool-down).
    t_reenable : float, °C
        Re-enable temperature, ``t_amb < t_reenable < t_trip``.

    Notes
    -----
    Why the estimate over-estimates the wire's temperature when it matters (near the trip):

    * :meth:`from_wire` and :meth:`from_parameters` use the higher (martensite) resistivity and
      the low end of the convection range (h rises with temperature, by natural convection and
      radiation), so the modelled heating is larger and the cooling smaller than the wire's
      where it matters. For the default wire the simulated plant's ``h`` (Churchill–Chu plus
      radiation at ε = 0.3, ``h_scale`` 1; ``air_convection_coefficient`` +
      ``radiation_coefficient`` of ``smampc.plant.physics``) is, at ambient 25 °C,
      51.1 / 60.3 / 63.7 / 69.1 W/m²K at 30 / 60 / 80 / 120 °C (58.7 at 60 °C with ambient
      40 °C), against a constant 60 in the model. It crosses 60 at ≈ 58.4 °C (ambient 25 °C;
      ≈ 65.4 °C at ambient 40 °C). Above the crossing, through the derating band and up to the
      trip, the model's right-hand side is ≥ the wire's, so by the comparison principle for
      this scalar ODE an estimate at or above the wire stays above it. Below the crossing the
      plant's ``h`` is lower than 60, the model cools faster than the wire and the estimate
      can lag it: at steady state by ``ΔT (1 − h/60)``, at most ≈ 1.1 K (wire near 39 °C,
      ambient 25 °C; ≈ 0.8 K near 51 °C at ambient 40 °C, model at that ambient) — far
      below ``t_derate``;
    * the latent heat is ignored. Above Af (≈ 78 °C, well below the derating band) the wire is
      austenite and has absorbed ΔH on its way up, so the real wire is cooler than the model
      by up to ΔH/c ≈ 14 K. The model can under-estimate only while the wire cools through
      Ms…Mf (≈ 52…42 °C), where the released heat warms it, far below ``t_derate``;
    * the estimate starts at ambient (or the temperature given to ``reset``) and integrates the
      current actually applied, exactly for piecewise-constant current.

    Measured against the simulated wire (``smampc.plant`` at the time of writing; one
    simulated hour at maximum demand, i.e. ``I_max`` requested every sample, ambient 10 and
    40 °C, ``h_scale`` 0.5, 1 and 1.5; ``tests/test_soak.py``):

    * a model from :meth:`from_parameters` of the *nominal* wire keeps the wire below the trip
      only for ``h_scale ≥ 1`` (Tmax 83.8 / 76.6 °C at 10 °C, 110.8 / 104.4 °C at 40 °C). It
      does NOT for ``h_scale = 0.5``: the wire reaches the plant's own 120 °C guard (839 guard
      trips in the hour at 10 °C, 1230 at 40 °C) — the model under-estimates a wire that cools
      half as well;
    * remedy 1, a model from the wire's own parameters (its ``h_scale`` and ambient):
      Tmax ≤ 100.4 °C in all six cases, no guard trip;
    * remedy 2, one conservative model for the worst case (``h_scale = 0.5``, 40 °C) used on
      every wire: Tmax ≤ 99.3 °C in all six cases, no guard trip, at the price of a lower
      sustained current (mean 0.305 A in the hour instead of 0.36–0.61 A);
    * the estimate is above the wire whenever the wire is above 70 °C; the largest
      under-estimate, 6.6 K, is at 42 °C while cooling through Ms…Mf.

    The guarantee is relative to this model: a wire with poorer cooling (draughts off,
    enclosure, ``h_scale < 1``) or a hotter ambient than modelled needs a model built with
    those numbers, or the conservative worst-case model.
    """

    heat_capacity: float
    conductance: float
    resistance: float
    t_amb: float = 25.0
    t_derate: float = 110.0
    t_trip: float = 120.0
    t_reenable: float = 100.0

    def __post_init__(self) -> None:
        for name in ("heat_capacity", "conductance", "resistance"):
            _set(self, name, check_range(name, getattr(self, name), 0.0, lo_open=True))
        t_amb = check_range("t_amb", self.t_amb, -273.15, lo_open=True)
        t_trip = check_range("t_trip", self.t_trip, t_amb, lo_open=True)
        _set(self, "t_amb", t_amb)
        _set(self, "t_trip", t_trip)
        _set(
            self,
            "t_derate",
            check_range("t_derate", self.t_derate, t_amb, t_trip, lo_open=True, hi_open=True),
        )
        _set(
            self,
            "t_reenable",
            check_range("t_reenable", self.t_reenable, t_amb, t_trip, lo_open=True, hi_open=True),
        )

    @property
    def tau(self) -> float:
        """Thermal time constant ``τ = C' / G'`` (s); ≈ 5.7 s for the default wire."""
        return self.heat_capacity / self.conductance

    @property
    def inv_tau(self) -> float:
        """``1/τ = G' / C'`` (1/s)."""
        return self.conductance / self.heat_capacity

    @property
    def heating_gain(self) -> float:
        """``R' / G'`` (K/A²): the steady-state temperature rise per squared ampere."""
        return self.resistance / self.conductance

    # ----------------------------------------------------------------- builders
    @classmethod
    def from_wire(
        cls,
        diameter: float,
        length: float,
        density: float,
        specific_heat: float,
        h: float,
        resistance: float,
        t_amb: float,
        t_trip: float,
        *,
        t_derate: float | None = None,
        t_reenable: float | None = None,
    ) -> ThermalModel:
        """Thermal model of a round wire from its data (numbers only).

        Parameters
        ----------
        diameter : float, m
        length : float, m
        density : float, kg/m³
        specific_heat : float, J/(kg K)
        h : float, W/(m² K)
            Convection coefficient (take the low end of its range).
        resistance : float, Ω
            Resistance of the whole wire (take the larger, martensite value).
        t_amb, t_trip : float, °C
        t_derate, t_reenable : float, °C, optional
            Default to ``t_trip − 10`` and ``t_trip − 20`` (clipped to above ambient).

        Returns
        -------
        ThermalModel
            With ``C' = ρ (π d²/4) c``, ``G' = h π d``, ``R' = R / L0``.
        """
        d = check_range("diameter", diameter, 0.0, lo_open=True)
        length_m = check_range("length", length, 0.0, lo_open=True)
        rho = check_range("density", density, 0.0, lo_open=True)
        c = check_range("specific_heat", specific_heat, 0.0, lo_open=True)
        h_v = check_range("h", h, 0.0, lo_open=True)
        r = check_range("resistance", resistance, 0.0, lo_open=True)
        t_amb_v = check_finite("t_amb", t_amb)
        t_trip_v = check_finite("t_trip", t_trip)
        band = t_trip_v - t_amb_v
        if t_derate is None:
            t_derate = max(t_trip_v - 10.0, t_amb_v + 0.5 * band)
        if t_reenable is None:
            t_reenable = max(t_trip_v - 20.0, t_amb_v + 0.25 * band)
        area = math.pi * d * d / 4.0
        return cls(
            heat_capacity=rho * area * c,
            conductance=h_v * math.pi * d,
            resistance=r / length_m,
            t_amb=t_amb_v,
            t_derate=t_derate,
            t_trip=t_trip_v,
            t_reenable=t_reenable,
        )

    @classmethod
    def from_parameters(
        cls,
        params: Any,
        *,
        h: float = H_LOW_DEFAULT,
        t_trip: float | None = None,
        t_derate: float | None = None,
        t_reenable: float | None = None,
    ) -> ThermalModel:
        """Thermal model from an ``SmaParameters``-like object (duck-typed, SI units).

        Attributes read (the first one present of each group; all in SI units and °C):

        * diameter ``diameter`` | ``d`` (m); length ``length`` | ``L0`` | ``l0`` (m);
        * ``density`` | ``rho`` (kg/m³); ``specific_heat`` | ``c`` (J/(kg K));
        * resistivity: the larger of ``resistivity_martensite`` | ``rho_m`` and
          ``resistivity_austenite`` | ``rho_a`` (Ω m), else ``resistance`` (Ω, whole wire);
        * ``t_amb`` | ``T_amb`` | ``ambient`` (°C); optional ``h_scale`` (convection multiplier,
          default 1); optional ``t_cutoff`` | ``t_trip`` | ``overheat_temperature`` (°C).

        Parameters
        ----------
        params : object
            Anything with those attributes; smampc.plant is not imported.
        h : float, W/(m² K)
            Convection coefficient before ``h_scale`` (default: the low end, 60).
        t_trip, t_derate, t_reenable : float, °C, optional
            Override the cut-off read from ``params`` (default 120 °C) and the derived bands.
        """

        def get(*names: str, default: Any = None) -> Any:
            for n in names:
                if hasattr(params, n):
                    return getattr(params, n)
            if default is None:
                raise AttributeError(
                    f"params of type {type(params).__name__} has none of the attributes {names}"
                )
            return default

        d = check_range("diameter", get("diameter", "d"), 0.0, lo_open=True)
        length_m = check_range("length", get("length", "L0", "l0"), 0.0, lo_open=True)
        rho_m = get("resistivity_martensite", "rho_m", default=math.nan)
        rho_a = get("resistivity_austenite", "rho_a", default=math.nan)
        resistivities = [float(v) for v in (rho_m, rho_a) if math.isfinite(float(v))]
        if resistivities:
            rv = check_range("resistivity", max(resistivities), 0.0, lo_open=True)
            resistance = rv * length_m / (math.pi * d * d / 4.0)
        else:
            resistance = get("resistance")
        h_scale = check_range("h_scale", get("h_scale", default=1.0), 0.0, lo_open=True)
        trip = (
            t_trip
            if t_trip is not None
            else get("t_cutoff", "t_trip", "overheat_temperature", default=120.0)
        )
        return cls.from_wire(
            diameter=d,
            length=length_m,
            density=get("density", "rho"),
            specific_heat=get("specific_heat", "c"),
            h=check_range("h", h, 0.0, lo_open=True) * h_scale,
            resistance=resistance,
            t_amb=get("t_amb", "T_amb", "ambient"),
            t_trip=trip,
            t_derate=t_derate,
            t_reenable=t_reenable,
        )

    @classmethod
    def sma_default(cls) -> ThermalModel:
        """Flexinol 0.010" LT, 120 mm, still air at 25 °C, cut-off 120 °C (sma-plant.md).

        Martensite resistance ``ρ_M L0 / A0`` ≈ 2.37 Ω and ``h = 60`` W/m²K (the low end).
        """
        d, length = 0.254e-3, 0.120
        resistance = RESISTIVITY_MARTENSITE_DEFAULT * length / (math.pi * d * d / 4.0)
        return cls.from_wire(
            diameter=d,
            length=length,
            density=6450.0,
            specific_heat=837.0,
            h=H_LOW_DEFAULT,
            resistance=resistance,
            t_amb=25.0,
            t_trip=120.0,
            t_derate=110.0,
            t_reenable=100.0,
        )

    # ----------------------------------------------------------------- physics
    def steady_state(self, current: float) -> float:
        """Steady-state temperature ``T_ss = T_amb + I² R' / G'`` (°C) for a held current (A)."""
        return self.t_amb + current * current * self.resistance / self.conductance

    def step(self, temperature: float, current: float, dt: float) -> float:
        """Temperature (°C) after holding ``current`` (A) for ``dt`` (s) from ``temperature``.

        Exact solution of the linear heat balance for constant current:
        ``T_ss + (T − T_ss) exp(−dt/τ)``, with the exponential built from basic operations
        (:func:`smampc.safety.protection.thermal_advance`, the rule shared with the adaptive step
        graph and its generated C; relative error ≤ 1e-13 against ``math.exp``).
        """
        return float(thermal_advance(self, temperature, current, dt))

    def max_current(self, temperature: float, dt: float) -> float:
        """Largest current (A) that, held for ``dt`` (s), keeps the estimate ≤ ``t_trip``.

        Solves ``T_ss(I) + (T − T_ss(I)) e^(−dt/τ) ≤ t_trip`` for I:
        ``I² ≤ (G'/R') · ((t_trip − T e^(−dt/τ)) / (1 − e^(−dt/τ)) − T_amb)``; 0 when the
        right-hand side is negative (the wire is already above the trip).
        """
        if dt <= 0.0:  # no heating possible within the hold
            return math.inf
        return float(thermal_cap(self, temperature, math.inf, dt))

    def current_cap(self, temperature: float, u_max: float, hold: float) -> float:
        """The thermal current cap (A): ``min(u_max · derate_factor(T), max_current(T, hold))``.

        The rule shared by every controller, the Supervisor and the generated C
        (:func:`smampc.safety.protection.thermal_cap`); a trip is applied separately.
        """
        return float(thermal_cap(self, temperature, u_max, hold))

    def derate_factor(self, temperature: float) -> float:
        """Linear derating factor in [0, 1]: 1 below ``t_derate``, 0 at and above ``t_trip``."""
        frac = (self.t_trip - temperature) / (self.t_trip - self.t_derate)
        return min(max(frac, 0.0), 1.0)


@dataclass(frozen=True)
class WatchdogSettings:
    """Freshness watchdog for real-time use.

    Parameters
    ----------
    max_age : float, s
        No command older than this is held: :meth:`Supervisor.command_at` returns 0 once the
        last applied command is older. Also the hold time the thermal look-ahead assumes, and
        how long a non-finite request may hold the last valid command. Default 0.35 s
        (3.5 control periods at Ts = 0.1 s).
    """

    max_age: float = 0.35

    def __post_init__(self) -> None:
        _set(self, "max_age", check_range("max_age", self.max_age, 0.0, lo_open=True))


@dataclass(frozen=True)
class FallbackSettings:
    """Hysteresis of the NORMAL ↔ FALLBACK switch (primary controller → fallback, e.g. PID).

    Parameters
    ----------
    failures_to_fallback : int
        Consecutive unhealthy reports of the primary controller that switch to FALLBACK.
    recovery_samples : int
        Consecutive healthy reports needed to return to NORMAL.
    """

    failures_to_fallback: int = 1
    recovery_samples: int = 20

    def __post_init__(self) -> None:
        _set(
            self,
            "failures_to_fallback",
            check_int("failures_to_fallback", self.failures_to_fallback, 1),
        )
        _set(self, "recovery_samples", check_int("recovery_samples", self.recovery_samples, 1))


@dataclass(frozen=True)
class SupervisorSettings:
    """All settings of a :class:`~smampc.safety.Supervisor`.

    Parameters
    ----------
    thermal : ThermalModel
    sensor : SensorLimits
    command : CommandLimits
    watchdog : WatchdogSettings
    fallback : FallbackSettings
    plausibility : PlausibilityLimits
        The plausibility rules of the measurement against the heat put in (shared with the
        adaptive step graph). The default disables their no-variance rule
        (``frozen_time = 0``): here the sensor's stuck check (``SensorLimits.stuck_samples``)
        is that rule; the hot-at-bottom and energy rules are on.
    max_events : int
        Length of the event log (oldest events are dropped first, counted in
        ``counters.events_dropped``), so that memory stays flat in long runs.
    """

    thermal: ThermalModel = field(default_factory=ThermalModel.sma_default)
    sensor: SensorLimits = field(default_factory=SensorLimits)
    command: CommandLimits = field(default_factory=CommandLimits)
    watchdog: WatchdogSettings = field(default_factory=WatchdogSettings)
    fallback: FallbackSettings = field(default_factory=FallbackSettings)
    plausibility: PlausibilityLimits = field(
        default_factory=lambda: PlausibilityLimits(frozen_time=0.0))
    max_events: int = 1000

    def __post_init__(self) -> None:
        for name, kind in (
            ("thermal", ThermalModel),
            ("sensor", SensorLimits),
            ("command", CommandLimits),
            ("watchdog", WatchdogSettings),
            ("fallback", FallbackSettings),
            ("plausibility", PlausibilityLimits),
        ):
            if not isinstance(getattr(self, name), kind):
                raise TypeError(
                    f"{name}={getattr(self, name)!r} must be a {kind.__name__} instance"
                )
        _set(self, "max_events", check_int("max_events", self.max_events, 1))

    @classmethod
    def sma_default(cls) -> SupervisorSettings:
        """Settings for the paper's rig (Flexinol 0.010" LT, 120 mm, 0–0.85 A, Ts = 0.1 s)."""
        return cls()

    @classmethod
    def from_parameters(cls, params: Any, **overrides: Any) -> SupervisorSettings:
        """Settings matched to an ``SmaParameters``-like object (duck-typed).

        The thermal model comes from :meth:`ThermalModel.from_parameters`; ``u_max`` from
        ``params.i_max`` (A) when present. Other sections keep their defaults unless given as
        keyword overrides (``sensor=SensorLimits(...)``, ``watchdog=...``, ...).
        """
        command = CommandLimits()
        if hasattr(params, "i_max"):
            command = CommandLimits(u_max=params.i_max, slew=command.slew)
        values: dict[str, Any] = {
            "thermal": ThermalModel.from_parameters(params),
            "command": command,
        }
        values.update(overrides)
        return cls(**values)
