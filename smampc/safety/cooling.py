"""Online, one-sided estimate of the wire's cooling from in-band holding current.

Inside the transformation band the wire is its own thermometer: while the position says the
wire is neither fully extended nor fully contracted (``y_band_low ≤ y ≤ y_band_high``), its
temperature lies between the stress-shifted transformation temperatures,
``t_band_low ≤ T ≤ t_band_high`` (over lot variation and load, with margin). The current that
keeps it there is a calorimeter: ``I² R ≈ h A (T_band − T_amb)``.

The bound
---------
Over a trusted in-band segment of duration ``W`` the heat balance of the wire (per unit
length, :class:`smampc.safety.ThermalModel` plus the latent heat) gives, with
``R'_A ≤ R' ≤ R'_M`` (austenite and martensite resistance), ``T_amb ≥ t_amb_min`` and the heat
the wire can store over the segment bounded by the band's width and the whole latent heat
(``slack``)::

    G' ≥ G'_L = (∫ I² R'_A dt − slack) / (W (t_band_high − t_amb_min))

a *lower* bound of the convective conductance at the band's top that no wire in the envelope
can beat (natural convection and radiation grow with temperature, so ``G'(T) ≥ G'_L`` for
``T ≥ t_band_high`` as well). Paired with the *lowest* ambient it gives a cooling power
``G'_L (T − t_amb_min)`` that is at or below the wire's ``G'(T) (T − T_amb)`` at every
``T ≥ t_band_high`` — for every split of the measured heat flow between convection and ambient.
This is how the collinearity of ``h_scale`` and ambient at one operating point is handled:
the estimate never tries to separate them; it keeps the one combination the data prove, in
the direction that matters near the trip. And the position pins the temperature only to the
band: the bound takes the band's hottest temperature and the segment's stored heat at its
largest.

The protection model (:meth:`CoolingEstimator.model`) is the better of two proven models,
compared by the heat flow they credit at the trip temperature:

* the conservative prior: ``conductance_prior`` (half the nominal convection) at
  ``t_amb_max`` — what the protection uses until data prove more;
* the learned one: ``G'_L`` at ``t_amb_min``, used once
  ``G'_L (t_trip − t_amb_min) > G'_prior (t_trip − t_amb_max)``, i.e.
  ``G'_L > conductance_even`` (:attr:`CoolingLimits.conductance_even`).

Both use the martensite resistance ``R'_M`` (the most heating per A²). Either model's
estimate stays at or above the wire's temperature above ``t_band_high`` (the comparison
principle of :class:`~smampc.safety.ThermalModel`'s notes), so switching between them keeps the
guarantee. At the learned model's own operating point the estimate sits at
``t_amb_min + (t_band_high − t_amb_min) R'_M/R'_A`` (≈ 94 °C for the default wire): the
sustained current it allows is ≈ 1.09 × the proven in-band current at the derating
temperature (110 °C) and ≈ 1.14 × at the trip. A loop whose wire needs more than the prior
allows climbs there in steps: at the cap, in band, it proves the power it is given, which
allows ≈ 10 % more current, and so on, until the wire reaches its reference or leaves the
band at the top (then nothing more is learned).

What the position proves, and the restart
------------------------------------------
Two rules make the conservative start workable (both where the learning runs):

* :func:`band_clamp`: a trusted in-band sample (the learning's own trust) proves the wire is
  at most ``t_band_high``, so the estimate becomes ``min(T_est, t_band_high)``. Without it a
  cold, well-cooled wire (h_scale ≥ 1.25 at 10 °C) fell back to the bottom of its stroke
  under the prior's cap with an estimate above the contraction temperature and the
  hot-at-bottom rule latched a fault: it never learned and never tracked;
* :func:`restart_hold` with :func:`smampc.safety.start_excess`: after a start at the worst
  case (the trip temperature) current waits until the start's excess has decayed to
  ``restart_excess`` and the plausibility rules judge the estimate without it, so that a
  genuinely cold wire at the bottom starts as after a cold start instead of latching a
  fault, while the thermal cap and trip keep acting on the full estimate (a genuinely hot
  wire stays protected).

Why the position at the bottom cannot end the restart's wait: a sensor stuck at 0 mm on a
hot, contracted wire reads exactly what a cold wire at the bottom reads. Crediting the bottom
with "at most the contraction-start temperature" (≈ 78 °C over lot variation) would let the
cap give a hot wire with that single fault a burst of ≈ 30 K above its true temperature.
Only time (the wait), or evidence from outside the position, ends it: a measured or
persisted temperature, or a declared command history (``reset(history=...)``,
``smampc_set_history``; :data:`smampc.safety.UNPOWERED` for a cold boot the caller vouches
for).

Why it is opt-in (``cooling=None`` is the default everywhere)
--------------------------------------------------------------
The conservative prior's estimate over-states a wire at the bottom of its stroke by up to
≈ 50 K (at 0.30 A: ≈ 110 °C estimated, ≈ 61 °C real on the nominal wire), and at the bottom
no position can pin it (see above). The hot-at-bottom plausibility rule judges that
estimate, so a healthy wire that is *meant* to sit at the bottom with current flowing latches
a false fault. Measured on the nominal wire with the adaptive GPC (paper tuning, seed 1):
a reference of 0.15 mm from a cold boot latches after 29.1 s; a start declared as a 0.3 A
hold (the wire at the bottom) latches after 2.9 s and never tracks 2.5 mm; with
``cooling=None`` both track (RMSE 0.033 and 0.040 mm over the last 20 s). The prior's
sustained current (≈ 0.30 A at the derating temperature) is below what the nominal wire
needs to leave the bottom (≈ 0.33 A), so the learning bootstraps only from a cold start's
burst of current; a start from a warm estimate cannot. Until a rule separates "held at the
bottom on purpose" from "a sensor stuck at the bottom" (a second measurement, e.g. the
wire's resistance, would), the learner is a choice for rigs whose references stay in the
band.

Distrust, in code
-----------------
* one-sided: the learned conductance is never credited above ``conductance_max`` (1.5 × the
  high end of the nominal convection), and a value is used only from a segment of at least
  ``window`` seconds of committed data;
* frozen: a sample that is not ``trusted`` (rejected, a latched fault, a plausibility rule
  in doubt, an invalid clock) ends the segment, and so does a position outside the band;
* a reading that has not changed (within ``frozen_epsilon`` mm) for ``frozen_max`` s ends
  the segment: a wiper stuck mid-band cannot teach "strong cooling" (a real potentiometer
  with ≈ 5 µm noise on ≈ 10 µm ADC codes changes code within a few samples); a zero
  reading, or a flicker between the bottom codes, is outside the band anyway. A fault that
  imitates sensor noise *inside* the band (a reading wandering over several codes while the
  wire is elsewhere) is not detectable from the position alone and is outside what this
  estimate guards against; the plausibility rules of :mod:`smampc.safety.protection` are
  the layer for it;
* the interval that *enters* the band is not counted (the wire's temperature at its start
  is not pinned);
* forgetting: the learned conductance relaxes back to ``conductance_even`` (the prior's
  equivalent) with time constant ``keep`` (the wire's surroundings may change), so an old
  proof fades.

Everything is a function of scalars on floats or CasADi SX through the ops of
:mod:`smampc.safety.protection` (:func:`cooling_update`), so the same estimate sits in the
adaptive step graph (and so in its generated C, bit-identical), in :class:`Protection
<smampc.safety.protection.Protection>` (the PID baseline) and in the
:class:`~smampc.safety.Supervisor`; :class:`CoolingEstimator` is the Python object.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from smampc._lib.validation import check_range
from smampc.exceptions import SettingsTypeError
from smampc.safety.protection import FLOAT_OPS, exp_neg, thermal_advance, thermal_cap

__all__ = ["DEFAULT_COOLING", "STATE_NAMES", "CoolingBounds", "CoolingEstimator", "CoolingLimits",
           "LearnedThermal", "band_clamp", "cooling_model", "cooling_update", "restart_hold"]

_D = 0.254e-3  # m, Flexinol 0.010"
_AREA = math.pi * _D * _D / 4.0
_H_NOMINAL = 60.0  # W/m²K, the low end of the default wire's convection (ThermalModel)

#: Names of the estimate's state entries (the adaptive step graph's ``cool_*`` slices, in
#: this order): segment energy J/m, segment time s, learned conductance W/(m K), last trusted
#: position mm, time that position has not changed s, inside-the-band flag (0/1).
STATE_NAMES = ("energy", "time", "conductance", "y_last", "frozen_run", "inside")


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
        Worst-case convective conductance, used (with ``t_amb_max``) until data prove more
        (default: h = 30 W/m²K, half the low end of the nominal 60–67: the conservative
        model ``h_scale`` 0.5 at 40 °C).
    conductance_max : float, W/(m K)
        The most cooling ever credited (default: h = 105 W/m²K, 1.5 × the high end).
    latent_heat : float, J/m
        ``ρ A0 ΔH`` with the largest ΔH of the literature (24 kJ/kg).
    t_amb_min, t_amb_max : float, °C
        Ambient range of the envelope (10–40 °C).
    t_band_low, t_band_high : float, °C
        The wire's temperature range while ``y_band_low ≤ y ≤ y_band_high``. Default for
        Flexinol LT under 8 N (measured on the simulated wire at lot shifts of −5, 0, +5 °C:
        0.3 mm is reached at 62.8–72.8 °C heating, 4.5 mm at 69.5–79.5 °C; cooling leaves
        4.0 mm at 43.2–53.3 °C and reaches 0.3 mm at 37.0–47.0 °C), with ≥ 5 K margin: 32–85 °C.
    y_band_low, y_band_high : float, mm
        Positions that prove the wire is partly transformed (not at either end of its
        ≈ 5 mm stroke).
    window : float, s
        Committed in-band time a segment needs before its bound is used.
    keep : float, s
        Relaxation time of the learned conductance back to ``conductance_even``.
    frozen_epsilon, frozen_max : float
        A position unchanged (within ``frozen_epsilon`` mm) for ``frozen_max`` s ends the
        segment (a stuck wiper).
    t_trip, t_derate, t_reenable : float, °C
        Protection thresholds of the models (as :class:`~smampc.safety.ThermalModel`).
    restart_excess : float, K
        After a start at the worst case, current waits (the trip latch holds) until the
        start's excess (:func:`smampc.safety.start_excess`) has decayed to this: the
        restart rule of :func:`restart_hold` (default 1 K: ≈ 50 s with the prior; at 10 K
        the estimate is still so far above a cold start's that a cold, well-cooled wire
        (h_scale 1.5 at 10 °C) could not be lifted off the bottom before the hot-at-bottom
        rule latched).
    """

    heat_capacity: float = 6450.0 * _AREA * 837.0
    resistance_low: float = 0.89e-6 / _AREA
    resistance_high: float = 1.00e-6 / _AREA
    conductance_prior: float = 0.5 * _H_NOMINAL * math.pi * _D
    conductance_max: float = 105.0 * math.pi * _D
    latent_heat: float = 6450.0 * _AREA * 24.0e3
    t_amb_min: float = 10.0
    t_amb_max: float = 40.0
    t_band_low: float = 32.0
    t_band_high: float = 85.0
    y_band_low: float = 0.3
    y_band_high: float = 4.5
    window: float = 20.0
    keep: float = 600.0
    frozen_epsilon: float = 1e-9
    frozen_max: float = 2.0
    t_trip: float = 120.0
    t_derate: float = 110.0
    t_reenable: float = 100.0
    restart_excess: float = 1.0

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "restart_excess", check_range("restart_excess", self.restart_excess, 0.0))
        for name in ("heat_capacity", "resistance_low", "conductance_prior", "window", "keep",
                     "frozen_max"):
            put(self, name, check_range(name, getattr(self, name), 0.0, lo_open=True))
        put(self, "resistance_high", check_range("resistance_high", self.resistance_high,
                                                 self.resistance_low))
        put(self, "latent_heat", check_range("latent_heat", self.latent_heat, 0.0))
        put(self, "frozen_epsilon", check_range("frozen_epsilon", self.frozen_epsilon, 0.0))
        put(self, "t_amb_min", check_range("t_amb_min", self.t_amb_min, -273.15, lo_open=True))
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
        put(self, "conductance_max", check_range("conductance_max", self.conductance_max,
                                                 self.conductance_even))

    @property
    def slack(self) -> float:
        """Heat (J/m) a segment can store: band width × C' plus the whole latent heat."""
        return self.heat_capacity * (self.t_band_high - self.t_band_low) + self.latent_heat

    @property
    def conductance_even(self) -> float:
        """The learned conductance (W/(m K)) at which the learned model credits the prior's heat
        flow at the trip: ``G'_prior (t_trip − t_amb_max) / (t_trip − t_amb_min)``."""
        return self.conductance_prior * ((self.t_trip - self.t_amb_max)
                                         / (self.t_trip - self.t_amb_min))

    def prior(self) -> LearnedThermal:
        """The conservative model used until data prove more (``conductance_prior`` at
        ``t_amb_max``).

        Returns
        -------
        LearnedThermal
        """
        return LearnedThermal(self, self.conductance_prior, self.t_amb_max)

    def initial_state(self) -> tuple[float, ...]:
        """The state of an estimate that knows nothing (:data:`STATE_NAMES` order).

        Returns
        -------
        tuple of float
            Empty segment, conductance at ``conductance_even`` (the prior in use), last
            position 0 mm, no frozen run, outside the band.
        """
        return (0.0, 0.0, self.conductance_even, 0.0, 0.0, 0.0)

    def state_ranges(self) -> tuple[tuple[str, float, float], ...]:
        """The physical range of each state entry (for a state written from outside).

        Returns
        -------
        tuple of (name, lo, hi)
            In :data:`STATE_NAMES` order; energies J/m, times s, conductance W/(m K),
            position mm (any finite one), flag 0/1.
        """
        big = 1e12
        return (("energy", 0.0, big), ("time", 0.0, big),
                ("conductance", self.conductance_even, self.conductance_max),
                ("y_last", -big, big), ("frozen_run", 0.0, big), ("inside", 0.0, 1.0))


#: The default ``cooling`` of :class:`~smampc.adaptive.AdaptiveGpcSettings` and
#: :class:`~smampc.safety.SupervisorSettings` (this very instance: settings that are given a
#: thermal model of another wire drop it, since its bounds describe the paper's wire; pass
#: ``CoolingLimits(...)`` for that wire to learn there too, or ``None`` to switch it off).
DEFAULT_COOLING = CoolingLimits()


@dataclass(frozen=True)
class CoolingBounds:
    """What the estimate says (all one-sided, in the protection's favour).

    Attributes
    ----------
    conductance : float, W/(m K)
        The model's conductance in use (``conductance_prior`` until learned).
    h_scale_low : float
        ``conductance`` over the nominal (h = 60 W/m²K).
    ambient_high : float, °C
        The ambient the protection model uses with it (``t_amb_max`` with the prior,
        ``t_amb_min`` with a learned bound: see the module docstring).
    learned : bool
        Whether a learned value is in use.
    in_band_time : float, s
        Committed time of the current trusted in-band segment.
    trip_heat_flow : float, W/m
        The cooling power the model credits at the trip temperature,
        ``conductance · (t_trip − ambient_high)``.
    """

    conductance: float
    h_scale_low: float
    ambient_high: float
    learned: bool
    in_band_time: float
    trip_heat_flow: float


class LearnedThermal:
    """A thermal model for :mod:`smampc.safety.protection`'s rules from a conductance and ambient.

    Has the attributes the rules read (``t_amb``, ``heating_gain``, ``inv_tau``, ``t_trip``,
    ``t_derate``, ``t_reenable``); works with float or SX values.

    Parameters
    ----------
    limits : CoolingLimits
        The wire's bounds (``resistance_high``, ``heat_capacity``, the trip temperatures).
    conductance : float or casadi.SX, W/(m K)
        The (worst-case) conductance ``G'``.
    ambient : float or casadi.SX, °C
        The ambient the model assumes.
    """

    def __init__(self, limits: CoolingLimits, conductance: Any, ambient: Any) -> None:
        self.conductance = conductance
        self.t_amb = ambient
        # one division (CasADi would turn ``R * (1/G)`` into ``R / G``: the float rule must
        # round as the graph does)
        self.heating_gain = limits.resistance_high / conductance
        self.inv_tau = conductance * (1.0 / limits.heat_capacity)
        self.t_trip = limits.t_trip
        self.t_derate = limits.t_derate
        self.t_reenable = limits.t_reenable

    def step(self, temperature: float, current: float, dt: float) -> float:
        """Temperature (°C) after ``current`` (A) held ``dt`` (s), as
        :meth:`ThermalModel.step <smampc.safety.ThermalModel.step>`.

        Parameters
        ----------
        temperature : float, °C
        current : float, A
        dt : float, s

        Returns
        -------
        float, °C
        """
        return float(thermal_advance(self, temperature, current, dt))

    def current_cap(self, temperature: float, u_max: float, hold: float) -> float:
        """The thermal current cap (A), as :meth:`ThermalModel.current_cap
        <smampc.safety.ThermalModel.current_cap>`.

        Parameters
        ----------
        temperature : float, °C
        u_max : float, A
        hold : float, s

        Returns
        -------
        float, A
        """
        return float(thermal_cap(self, temperature, u_max, hold))

    def steady_state(self, current: float) -> float:
        """Steady-state estimate (°C) for a held current (A): ``T_amb + I² R'_M / G'``.

        Parameters
        ----------
        current : float, A

        Returns
        -------
        float, °C
        """
        return float(self.t_amb + current * current * self.heating_gain)


def cooling_model(limits: CoolingLimits, conductance: Any, ops: Any = FLOAT_OPS
                  ) -> LearnedThermal:
    """The protection model for a learned-conductance state entry (see the module docstring).

    Parameters
    ----------
    limits : CoolingLimits
    conductance : float or casadi.SX, W/(m K)
        The state's learned conductance (≥ ``conductance_even``).
    ops : FloatProtectionOps or the step graph's CasADi ops

    Returns
    -------
    LearnedThermal
        The learned model (``conductance`` at ``t_amb_min``) when
        ``conductance > conductance_even``, else the prior (``conductance_prior`` at
        ``t_amb_max``).
    """
    learned = conductance > limits.conductance_even
    return LearnedThermal(limits, ops.where(learned, conductance, limits.conductance_prior),
                          ops.where(learned, limits.t_amb_min, limits.t_amb_max))


def cooling_update(limits: CoolingLimits, state: tuple[Any, ...], current: Any,
                   position: Any, dt: Any, trusted: Any, ops: Any = FLOAT_OPS
                   ) -> tuple[tuple[Any, ...], LearnedThermal]:
    """One sample of the cooling estimate.

    Parameters
    ----------
    limits : CoolingLimits
        The wire's bounds and the learning's windows.
    state : tuple
        :data:`STATE_NAMES`: committed ``∫ I² R'_A dt`` (J/m) and time (s) of the trusted
        in-band segment, the learned conductance (W/(m K)), the last trusted position (mm),
        how long it has not changed (s), and whether the previous sample was in the band
        (0/1).
    current : float or casadi.SX, A
        Current applied over the last ``dt``.
    position : float or casadi.SX, mm
        The measurement at the end of the interval (only read when ``trusted``).
    dt : float or casadi.SX, s
        Elapsed time (> 0).
    trusted : bool or casadi.SX
        The measurement is valid and no plausibility rule or fault doubts it.
    ops : FloatProtectionOps or the step graph's CasADi ops
        The operations beyond ``+ − × /`` (default the float ones).

    Returns
    -------
    state_next : tuple
        The state after the sample.
    model : LearnedThermal
        The protection model (:func:`cooling_model` of the new conductance).
    """
    energy, seg_t, g, y_last, run, inside = state
    same = ops.fabs(position - y_last) <= limits.frozen_epsilon
    run_next = ops.where(ops.and_(trusted, same), run + dt, 0.0)
    in_band = ops.and_(trusted, ops.and_(
        ops.and_(position >= limits.y_band_low, position <= limits.y_band_high),
        run_next < limits.frozen_max))
    # the interval counts only if the wire was in the band at both of its ends
    counts = ops.and_(in_band, inside > 0.5)
    e_next = ops.where(counts, energy + current * current * limits.resistance_low * dt, 0.0)
    t_next = ops.where(counts, seg_t + dt, 0.0)
    y_next = ops.where(trusted, position, y_last)
    g_even = limits.conductance_even
    cand = (e_next - limits.slack) * (1.0 / (limits.t_band_high - limits.t_amb_min)) / \
        ops.fmax(t_next, limits.window)
    cand = ops.where(t_next >= limits.window, ops.fmin(cand, limits.conductance_max), g_even)
    relaxed = g_even + (g - g_even) * exp_neg(dt * (1.0 / limits.keep), ops)
    g_next = ops.fmax(ops.fmax(relaxed, cand), g_even)
    inside_next = ops.where(in_band, 1.0, 0.0)
    state_next = (e_next, t_next, g_next, y_next, run_next, inside_next)
    return state_next, cooling_model(limits, g_next, ops)


def restart_hold(limits: CoolingLimits, excess: Any) -> Any:
    """The restart rule's hold: True while the worst-case start's excess exceeds
    ``restart_excess`` (the trip latch is held, so no current flows).

    Why: the conservative prior cools slowly (τ ≈ 11 s) and, at the current its cap allows
    from a high estimate (≈ 0.30 A), holds its estimate at ≈ 114 °C. A genuinely cold wire
    restarted at the bottom of its stroke then lies there — too little current to lift off,
    ≈ 61 °C for the nominal wire — while the heat put in since the restart takes the rules'
    estimate above the contraction temperature: the hot-at-bottom rule latches a fault on a
    healthy wire. A cold start has no such problem: from an estimate near ambient the cap
    admits a burst of current that lifts the wire into the band, whose position then pins the
    estimate (:func:`band_clamp`). So after a start at the worst case the current waits until
    the estimate has cooled to within ``restart_excess`` of a cold start's: then it starts as
    a cold start does. A genuinely hot wire only waits longer (it cools meanwhile, and the
    estimate stays an upper bound); a sensor stuck at the bottom of a hot wire is latched by
    the rules as after a cold start.

    Parameters
    ----------
    limits : CoolingLimits
    excess : float or casadi.SX, K
        The start's excess at this sample.

    Returns
    -------
    bool or casadi.SX
    """
    return excess > limits.restart_excess


def band_clamp(limits: CoolingLimits, state_next: tuple[Any, ...], temperature: Any,
               excess: Any, ops: Any = FLOAT_OPS) -> tuple[Any, Any]:
    """What a trusted in-band position proves about the temperature estimate.

    The sample that :func:`cooling_update` found trusted and inside the band (its
    ``inside`` entry, 1) pins the wire's temperature to at most ``t_band_high``: the estimate
    becomes ``min(T_est, t_band_high)`` and the worst-case start's excess
    (:func:`smampc.safety.protection.start_excess`) is replaced by that evidence (0).

    Why it is sound: the estimate is an upper bound of the wire's temperature (the
    comparison principle of :class:`~smampc.safety.ThermalModel`'s notes) and so is
    ``t_band_high`` at this sample, so their minimum is one too, and the upper-bound model
    carries it on from there. It trusts exactly what the learning trusts (the same
    predicate: valid, no fault or rule in doubt, a position that is not frozen, inside the
    band) and no more. Why it is needed: the conservative prior's estimate over-states a
    well-cooled wire by tens of kelvin (≈ 116 °C while a wire with h_scale 1.5 at 10 °C
    ambient is at ≈ 50 °C in the band): without the clamp its cap holds such a wire at
    ≈ 0.30 A, where it falls back to the bottom of the stroke with the estimate still above
    the contraction temperature, and the hot-at-bottom rule latches a fault; it then never
    learns and never tracks. With the clamp the wire in the band gets the current its
    reference needs while the band proves it cool, and the learning collects its segment.

    Parameters
    ----------
    limits : CoolingLimits
    state_next : tuple
        The state :func:`cooling_update` returned for this sample.
    temperature : float or casadi.SX, °C
        The estimate at this sample.
    excess : float or casadi.SX, K
        The start's excess at this sample.
    ops : FloatProtectionOps or the step graph's CasADi ops

    Returns
    -------
    temperature : float or casadi.SX, °C
    excess : float or casadi.SX, K
    """
    inside = state_next[5] > 0.5
    return (ops.where(inside, ops.fmin(temperature, limits.t_band_high), temperature),
            ops.where(inside, 0.0, excess))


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
    >>> b.learned, round(b.h_scale_low, 2), b.ambient_high
    (False, 0.5, 40.0)
    >>> for k in range(400):  # 40 s in the band at 0.42 A
    ...     b = est.update(0.42, 2.5 + 0.01 * (k % 2), 0.1)
    >>> b.learned, b.ambient_high, b.trip_heat_flow > est.bounds_of_prior().trip_heat_flow
    (True, 10.0, True)
    """

    def __init__(self, limits: CoolingLimits | None = None) -> None:
        self.limits = CoolingLimits() if limits is None else limits
        if not isinstance(self.limits, CoolingLimits):
            raise SettingsTypeError(f"limits={limits!r} must be a CoolingLimits")
        self.reset()

    def reset(self) -> None:
        """Forget everything: the conservative prior."""
        self.state: tuple[Any, ...] = self.limits.initial_state()
        self._model = cooling_model(self.limits, self.state[2])

    def set_state(self, state: tuple[float, ...]) -> None:
        """Restore a state (e.g. persisted), checked against :meth:`CoolingLimits.state_ranges`.

        Parameters
        ----------
        state : tuple of float
            :data:`STATE_NAMES` order.

        Raises
        ------
        StateRangeError
            An entry not finite or outside its range (named).
        """
        from smampc.exceptions import StateRangeError

        vals = tuple(float(v) for v in state)
        if len(vals) != len(STATE_NAMES):
            raise StateRangeError(f"state has {len(vals)} entries, expected {len(STATE_NAMES)}")
        for v, (name, lo, hi) in zip(vals, self.limits.state_ranges(), strict=True):
            if not (math.isfinite(v) and lo <= v <= hi):
                raise StateRangeError(f"cooling state {name}={v!r} is outside the physical "
                                      f"range [{lo!r}, {hi!r}]")
        self.state = vals
        self._model = cooling_model(self.limits, vals[2])

    def update(self, current: float, position: float, dt: float, *,
               trusted: bool = True) -> CoolingBounds:
        """Feed one sample (A applied over ``dt`` s, position mm at its end); the new bounds.

        ``trusted=False`` (a rejected sample, a fault, a plausibility rule in doubt) freezes
        the learning: the segment ends and the learned value only relaxes toward the prior's
        equivalent. A non-finite value is never trusted.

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
        self.state, self._model = cooling_update(self.limits, self.state, i, y, max(d, 0.0), ok)
        return self.bounds

    def _bounds(self, model: LearnedThermal, seg_t: float) -> CoolingBounds:
        g = float(model.conductance)
        return CoolingBounds(conductance=g, h_scale_low=g / (_H_NOMINAL * math.pi * _D),
                             ambient_high=float(model.t_amb),
                             learned=bool(model.t_amb != self.limits.t_amb_max
                                          or g != self.limits.conductance_prior),
                             in_band_time=seg_t,
                             trip_heat_flow=g * (self.limits.t_trip - float(model.t_amb)))

    @property
    def bounds(self) -> CoolingBounds:
        """The current bounds."""
        return self._bounds(self._model, float(self.state[1]))

    def bounds_of_prior(self) -> CoolingBounds:
        """The bounds of the conservative prior (what :attr:`bounds` says before learning).

        Returns
        -------
        CoolingBounds
        """
        return self._bounds(self.limits.prior(), 0.0)

    def model(self) -> LearnedThermal:
        """The worst-case thermal model consistent with the data (for the protection rules).

        Returns
        -------
        LearnedThermal
            The learned model, or the prior until enough in-band data.
        """
        return self._model
