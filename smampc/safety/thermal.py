"""The wire's lumped thermal model: the heat balance the safety layer estimates T from.

The lumped heat balance of the simulated rig's specification without the latent term, per unit
length of wire::

    C' dT/dt = I² R' − G' (T − T_amb),   C' = ρ A0 c,  G' = h π d,  R' = R / L0

with ``A0 = π d² / 4``. For a current held constant over ``dt`` it has the exact solution
(:meth:`ThermalModel.step`)::

    T(t + dt) = T_ss(I) + (T(t) − T_ss(I)) · exp(−dt / τ),  T_ss(I) = T_amb + I² R' / G',
    τ = C' / G'.

The rules that use it (advance, derating cap, trip latch) are written once in
:mod:`smampc.safety.protection`, for floats and for the step graph's CasADi symbols.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from smampc._lib.validation import check_finite, check_range
from smampc.safety.protection import thermal_advance, thermal_cap

__all__ = ["H_LOW_DEFAULT", "RESISTIVITY_MARTENSITE_DEFAULT", "ThermalModel"]

#: Lower end of the convection coefficient range for the default wire (W/m²K),
#: the simulated rig's specification (60–67 W/m²K at 50–110 °C): the low end over-estimates T.
H_LOW_DEFAULT = 60.0
#: Martensite resistivity of Flexinol (Ω m): the larger of the two phases, over-estimates I²R.
RESISTIVITY_MARTENSITE_DEFAULT = 1.00e-6


def _set(obj: object, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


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

    A model from :meth:`from_parameters` of the *nominal* wire does not cover a wire that
    cools half as well (``h_scale = 0.5``): held at maximum demand, such a wire reaches the
    plant's own overheat guard. Two remedies keep it below the trip: a model from the wire's
    own parameters (its ``h_scale`` and ambient), or one conservative model for the worst case
    (``h_scale = 0.5``, hottest ambient) used on every wire, at the price of a lower sustained
    current. The estimate under-estimates the wire only while it cools through Ms…Mf (the
    released latent heat), far below ``t_derate``.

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

        Returns
        -------
        ThermalModel
            Via :meth:`from_wire` with ``h · h_scale`` and the larger resistivity.

        Raises
        ------
        AttributeError
            ``params`` lacks a required attribute.
        SettingsError
            A value outside its range.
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

        Returns
        -------
        ThermalModel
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
        """Steady-state temperature ``T_ss = T_amb + I² R' / G'`` (°C) for a held current (A).

        Parameters
        ----------
        current : float, A
            The held current.

        Returns
        -------
        float, °C
        """
        return self.t_amb + current * current * self.resistance / self.conductance

    def step(self, temperature: float, current: float, dt: float) -> float:
        """Temperature (°C) after holding ``current`` (A) for ``dt`` (s) from ``temperature``.

        Exact solution of the linear heat balance for constant current:
        ``T_ss + (T − T_ss) exp(−dt/τ)``, with the exponential built from basic operations
        (:func:`smampc.safety.protection.thermal_advance`, the rule shared with the adaptive step
        graph and its generated C; relative error ≤ 1e-13 against ``math.exp``).

        Parameters
        ----------
        temperature : float, °C
            The estimate at the start of the hold.
        current : float, A
            The held current.
        dt : float, s
            The hold, ≥ 0.

        Returns
        -------
        float, °C
            The estimate at the end of the hold.
        """
        return float(thermal_advance(self, temperature, current, dt))

    def max_current(self, temperature: float, dt: float) -> float:
        """Largest current (A) that, held for ``dt`` (s), keeps the estimate ≤ ``t_trip``.

        Solves ``T_ss(I) + (T − T_ss(I)) e^(−dt/τ) ≤ t_trip`` for I:
        ``I² ≤ (G'/R') · ((t_trip − T e^(−dt/τ)) / (1 − e^(−dt/τ)) − T_amb)``; 0 when the
        right-hand side is negative (the wire is already above the trip).

        Parameters
        ----------
        temperature : float, °C
            The estimate now.
        dt : float, s
            The hold.

        Returns
        -------
        float, A
            ≥ 0; ``inf`` for ``dt ≤ 0``.
        """
        if dt <= 0.0:  # no heating possible within the hold
            return math.inf
        return float(thermal_cap(self, temperature, math.inf, dt))

    def current_cap(self, temperature: float, u_max: float, hold: float) -> float:
        """The thermal current cap (A): ``min(u_max · derate_factor(T), max_current(T, hold))``.

        The rule shared by every controller, the Supervisor and the generated C
        (:func:`smampc.safety.protection.thermal_cap`); a trip is applied separately.

        Parameters
        ----------
        temperature : float, °C
            The estimate now.
        u_max : float, A
            The drive's limit.
        hold : float, s
            The longest a command is held.

        Returns
        -------
        float, A
            In ``[0, u_max]``.
        """
        return float(thermal_cap(self, temperature, u_max, hold))

    def derate_factor(self, temperature: float) -> float:
        """Linear derating factor in [0, 1]: 1 below ``t_derate``, 0 at and above ``t_trip``.

        Parameters
        ----------
        temperature : float, °C
            The estimate.

        Returns
        -------
        float
        """
        frac = (self.t_trip - temperature) / (self.t_trip - self.t_derate)
        return min(max(frac, 0.0), 1.0)


