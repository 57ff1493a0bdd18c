"""Parameters of the simulated SMA wire rig (``SmaParameters``)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from smampc._lib.validation import check_finite, check_int, check_range
from smampc.plant import physics as ph

__all__ = ["FLEXINOL_OHM_PER_M", "SmaParameters"]

#: Dynalloy Flexinol technical data: resistance per metre (Ω/m) by nominal diameter (inch).
FLEXINOL_OHM_PER_M: dict[float, float] = {
    0.003: 200.0,
    0.004: 150.0,
    0.005: 50.0,
    0.006: 50.0,
    0.008: 29.0,
    0.010: 18.5,
    0.012: 12.2,
    0.015: 8.3,
    0.020: 4.3,
}
_INCH = 0.0254
_REF_DIAMETER_INCH = 0.010
_BRANCHES = ("logistic", "cosine")
_DRIVES = ("current", "voltage")
_HYSTERESIS = ("memory", "duhem")


@dataclass(frozen=True, kw_only=True)
class SmaParameters:
    """Physical parameters of the SMA wire rig (defaults: Dynalloy Flexinol 0.010" LT).

    All quantities are SI with temperatures in °C; every field is validated on construction
    (``ValueError`` naming the field, the value and the allowed range). Use
    :func:`dataclasses.replace` to change fields (the copy is validated again).

    ======================  ==============  ===============================================
    field                   default         meaning [source]
    ======================  ==============  ===============================================
    diameter                0.254e-3 m      wire diameter d [fits the paper: 2 V, 0.85 A, 8 N]
    length                  0.120 m         active length L0 [idem]
    density                 6450 kg/m³      ρ [Dynalloy Flexinol technical data]
    specific_heat           837 J/(kg K)    c [Dynalloy]
    latent_heat             12e3 J/kg       ΔH [Müller–Achenbach–Seelecke sets; range 4–24 kJ/kg]
    resistivity_austenite   0.89e-6 Ω m     ρ_A [MAS-type sets; 17.6 Ω/m at 0.010"]
    resistivity_martensite  1.00e-6 Ω m     ρ_M [MAS-type sets; 19.7 Ω/m at 0.010"]
    a_s, a_f                68, 78 °C       austenite start/finish at ``sigma_ref`` [Dynalloy LT]
    m_s, m_f                52, 42 °C       martensite start/finish at ``sigma_ref`` [Dynalloy LT]
    sigma_ref               172e6 Pa        stress at which the temperatures are quoted [Dynalloy]
    c_a, c_m                10e6 Pa/K       stress-influence coefficients [Liang–Rogers, Elahinia]
    e_a, e_m                75e9, 28e9 Pa   Young's moduli [Liang–Rogers, Elahinia]
    h_max                   0.040           saturated transformation strain [Lagoudas-type]
    k_t                     0.02e-6 1/Pa    saturation rate of ε_T(σ) [Lagoudas-type]
    load                    8.0 N           dead weight (or spring preload F0) [paper]
    spring_rate             0.0 N/m         bias-spring rate k_b; 0 = pure dead weight
    t_amb                   25 °C           ambient temperature
    emissivity              0.3             wire surface emissivity (oxidised NiTi)
    h_scale                 1.0             convection multiplier (draughts)
    i_max                   0.85 A          drive limit [paper]
    v_max                   2.0 V           voltage-drive limit [paper: ≈2 V]
    drive                   "current"       "current" (input in A) or "voltage" (I = V/R)
    pwm_bits                0               drive resolution: command rounded to 2^bits − 1
                                            steps of the range; 0 = continuous
    t_cutoff                120 °C          overheat guard cut-off [protection]
    guard_hysteresis        10 K            guard re-enables below t_cutoff − this
    dt                      0.1 s           control period Ts [paper-notes.md]
    max_substep             5e-3 s          largest RK4 step inside a control period
    branch                  "logistic"      phase-kinetics branch shape ("logistic"/"cosine")
    branch_tolerance        0.025           logistic: f_h(As) = 1 − δ, f_h(Af) = δ (same for M)
    hysteresis              "memory"        minor loops: "memory" (return-point memory and
                                            wiping-out, turning-point model) or "duhem"
                                            (bare Liang–Rogers/Duhem kinetics, which ratchet)
    memory_depth            8               reversal points the memory keeps (oldest dropped)
    stop_min, stop_max      -5e-4, 6e-3 m   hard stops on the contraction
    sensor_span             10e-3 m         potentiometer span [typical]
    sensor_bits             10              ADC resolution [typical]
    sensor_noise            5e-6 m          σ_n, white Gaussian [typical]
    sensor_offset           0.0 m           additive sensor zero error
    initial_temperature     None            °C at reset; None = t_amb
    initial_martensite      1.0             ξ at reset
    ======================  ==============  ===============================================
    """

    diameter: float = 0.254e-3
    length: float = 0.120
    density: float = 6450.0
    specific_heat: float = 837.0
    latent_heat: float = 12e3
    resistivity_austenite: float = 0.89e-6
    resistivity_martensite: float = 1.00e-6
    a_s: float = 68.0
    a_f: float = 78.0
    m_s: float = 52.0
    m_f: float = 42.0
    sigma_ref: float = 172e6
    c_a: float = 10e6
    c_m: float = 10e6
    e_a: float = 75e9
    e_m: float = 28e9
    h_max: float = 0.040
    k_t: float = 0.02e-6
    load: float = 8.0
    spring_rate: float = 0.0
    t_amb: float = 25.0
    emissivity: float = 0.3
    h_scale: float = 1.0
    i_max: float = 0.85
    v_max: float = 2.0
    drive: str = "current"
    pwm_bits: int = 0
    t_cutoff: float = 120.0
    guard_hysteresis: float = 10.0
    dt: float = 0.1
    max_substep: float = 5e-3
    branch: str = "logistic"
    branch_tolerance: float = 0.025
    hysteresis: str = "memory"
    memory_depth: int = 8
    stop_min: float = -0.5e-3
    stop_max: float = 6e-3
    sensor_span: float = 10e-3
    sensor_bits: int = 10
    sensor_noise: float = 5e-6
    sensor_offset: float = 0.0
    initial_temperature: float | None = None
    initial_martensite: float = 1.0

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        inf = math.inf
        positive = {
            "diameter": 1e-2,
            "length": 10.0,
            "density": 1e5,
            "specific_heat": 1e5,
            "resistivity_austenite": 1e-3,
            "resistivity_martensite": 1e-3,
            "sigma_ref": 2e9,
            "c_a": 1e9,
            "c_m": 1e9,
            "e_a": 1e13,
            "e_m": 1e13,
            "h_scale": 100.0,
            "i_max": 100.0,
            "v_max": 1000.0,
            "guard_hysteresis": 100.0,
            "dt": 60.0,
            "sensor_span": 10.0,
        }
        for name, hi in positive.items():
            put(name, check_range(name, getattr(self, name), 0.0, hi, lo_open=True))
        put("latent_heat", check_range("latent_heat", self.latent_heat, 0.0, 1e6))
        put("h_max", check_range("h_max", self.h_max, 0.0, 0.2))
        put("k_t", check_range("k_t", self.k_t, 0.0, 1e-3, lo_open=True))
        put("load", check_range("load", self.load, 0.0, 1e4))
        put("spring_rate", check_range("spring_rate", self.spring_rate, 0.0, 1e6))
        put("t_amb", check_range("t_amb", self.t_amb, -60.0, 80.0))
        put("emissivity", check_range("emissivity", self.emissivity, 0.0, 1.0))
        put("sensor_noise", check_range("sensor_noise", self.sensor_noise, 0.0, 1e-2))
        put("sensor_offset", check_range("sensor_offset", self.sensor_offset, -1.0, 1.0))
        put("branch_tolerance", check_range("branch_tolerance", self.branch_tolerance,
                                            0.0, 0.25, lo_open=True, hi_open=True))
        put("pwm_bits", check_int("pwm_bits", self.pwm_bits, 0, 24))
        put("sensor_bits", check_int("sensor_bits", self.sensor_bits, 1, 24))
        for name in ("a_s", "a_f", "m_s", "m_f"):
            put(name, check_range(name, getattr(self, name), -100.0, 300.0))
        put("a_f", check_range("a_f", self.a_f, self.a_s, inf, lo_open=True))
        put("m_s", check_range("m_s", self.m_s, self.m_f, inf, lo_open=True))
        put("t_cutoff", check_range("t_cutoff", self.t_cutoff, self.t_amb, 500.0, lo_open=True))
        put("guard_hysteresis", check_range("guard_hysteresis", self.guard_hysteresis, 0.0,
                                            self.t_cutoff - self.t_amb, lo_open=True))
        put("max_substep", check_range("max_substep", self.max_substep, 0.0, self.dt,
                                       lo_open=True))
        put("stop_min", check_finite("stop_min", self.stop_min))
        put("stop_max", check_range("stop_max", self.stop_max, self.stop_min, inf,
                                    lo_open=True))
        put("initial_martensite",
            check_range("initial_martensite", self.initial_martensite, 0.0, 1.0))
        if self.initial_temperature is not None:
            put("initial_temperature", check_range("initial_temperature",
                                                   self.initial_temperature, -60.0,
                                                   self.t_cutoff))
        if self.branch not in _BRANCHES:
            raise ValueError(f"branch={self.branch!r} is not one of {_BRANCHES}")
        if self.hysteresis not in _HYSTERESIS:
            raise ValueError(f"hysteresis={self.hysteresis!r} is not one of {_HYSTERESIS}")
        put("memory_depth", check_int("memory_depth", self.memory_depth, 2, 32))
        if self.drive not in _DRIVES:
            raise ValueError(f"drive={self.drive!r} is not one of {_DRIVES}")

    # ------------------------------------------------------------------ presets
    @classmethod
    def flexinol(cls, diameter_inch: float, **overrides: Any) -> SmaParameters:
        """Dynalloy Flexinol LT wire of a catalogue diameter (0.003"–0.020").

        The resistivities are the defaults scaled by the datasheet's resistance per metre
        (:data:`FLEXINOL_OHM_PER_M`) relative to the 0.010" wire, so ``flexinol(0.010)`` equals
        the defaults. The dead weight scales with the cross-section (same ≈158 MPa stress as
        8 N on 0.010"), and ``i_max`` so that the Joule heating per unit volume at ``i_max``
        matches 0.85 A on 0.010" (``I ∝ A0 / √ρ``). Length, temperatures and the sensor stay.

        Parameters
        ----------
        diameter_inch : float
            One of the keys of :data:`FLEXINOL_OHM_PER_M`.
        **overrides
            Further fields to set (validated).
        """
        key = round(check_finite("diameter_inch", diameter_inch), 6)
        if key not in FLEXINOL_OHM_PER_M:
            raise ValueError(
                f"diameter_inch={diameter_inch!r} is not a Flexinol catalogue size "
                f"{sorted(FLEXINOL_OHM_PER_M)}"
            )
        base = cls()
        d = key * _INCH
        area_ratio = (d / base.diameter) ** 2
        scale = (FLEXINOL_OHM_PER_M[key] * area_ratio) / FLEXINOL_OHM_PER_M[_REF_DIAMETER_INCH]
        fields: dict[str, Any] = {
            "diameter": d,
            "resistivity_austenite": base.resistivity_austenite * scale,
            "resistivity_martensite": base.resistivity_martensite * scale,
            "load": base.load * area_ratio,
            "i_max": base.i_max * area_ratio / math.sqrt(scale),
        }
        fields.update(overrides)
        return dataclasses.replace(base, **fields)

    def lot_variation(self, seed: int | np.random.SeedSequence | None) -> SmaParameters:
        """A randomised copy of these parameters (one wire from a production lot).

        Distributions (independent, from ``numpy.random.default_rng(seed)``):

        * transformation temperatures: one common shift ``δ ~ U(−5, 5)`` K added to As, Af,
          Ms, Mf, plus independent ``U(−1, 1)`` K on each band width (orderings preserved);
        * ``h_scale × U(0.5, 1.5)`` (convection ±50 %, draughts);
        * ``load × U(0.9, 1.1)``;
        * ``t_amb ~ U(10, 40)`` °C (the cut-off and initial temperature are kept).

        Parameters
        ----------
        seed : int, numpy.random.SeedSequence or None
            Seed of ``numpy.random.default_rng``; None draws fresh entropy.

        Returns
        -------
        SmaParameters
            A copy with the randomised fields replaced.
        """
        rng = np.random.default_rng(seed)
        shift = rng.uniform(-5.0, 5.0)
        dw_a, dw_m = rng.uniform(-1.0, 1.0, size=2)
        return dataclasses.replace(
            self,
            a_s=self.a_s + shift,
            a_f=self.a_f + shift + float(dw_a),
            m_s=self.m_s + shift,
            m_f=self.m_f + shift - float(dw_m),
            h_scale=self.h_scale * float(rng.uniform(0.5, 1.5)),
            load=self.load * float(rng.uniform(0.9, 1.1)),
            t_amb=float(rng.uniform(10.0, 40.0)),
        )

    # ------------------------------------------------------------------ derived numbers
    @property
    def area(self) -> float:
        """Cross-section ``A0 = π d²/4``, m²."""
        return math.pi * self.diameter**2 / 4.0

    @property
    def mass(self) -> float:
        """Wire mass ``ρ A0 L0``, kg."""
        return self.density * self.area * self.length

    @property
    def heat_capacity_per_length(self) -> float:
        """``ρ A0 c``, J/(m K)."""
        return self.density * self.area * self.specific_heat

    @property
    def heat_capacity(self) -> float:
        """Whole-wire heat capacity ``ρ A0 L0 c``, J/K (sensible heat only)."""
        return self.heat_capacity_per_length * self.length

    @property
    def latent_heat_total(self) -> float:
        """Latent heat of a full transformation of the wire ``ρ A0 L0 ΔH``, J."""
        return self.mass * self.latent_heat

    @property
    def stress(self) -> float:
        """Stress at ξ = 1 (dead weight or spring preload over A0), Pa."""
        return self.load / self.area

    @property
    def start_temperature(self) -> float:
        """Temperature at reset, °C."""
        return self.t_amb if self.initial_temperature is None else self.initial_temperature

    def resistance(self, martensite: float = 1.0) -> float:
        """Wire resistance ``L0 (ρ_A (1−ξ) + ρ_M ξ)/A0`` at martensite fraction ξ, Ω.

        Parameters
        ----------
        martensite : float, default 1.0
            Martensite fraction ξ, – (in [0, 1]).

        Returns
        -------
        float
            Whole-wire resistance, Ω.

        Raises
        ------
        TypeError
            ``martensite`` is not a real number.
        ValueError
            ``martensite`` is NaN or outside [0, 1].
        """
        xi = check_range("martensite", martensite, 0.0, 1.0)
        return self.length * (self.resistivity_austenite * (1 - xi)
                              + self.resistivity_martensite * xi) / self.area

    def heat_transfer_coefficient(self, temperature: float) -> float:
        """Total surface coefficient ``h_scale h_conv(T) + h_rad(T)``, W/(m² K).

        Parameters
        ----------
        temperature : float
            Wire temperature, °C.

        Returns
        -------
        float
            Surface heat-transfer coefficient, W/(m² K).

        Raises
        ------
        TypeError
            ``temperature`` is not a real number.
        ValueError
            ``temperature`` is NaN or ±inf.
        """
        t = check_finite("temperature", temperature)
        p = self.physics_values()
        return (self.h_scale * ph.air_convection_coefficient(ph.FLOAT_OPS, p, t)
                + ph.radiation_coefficient(ph.FLOAT_OPS, p, t))

    def convective_conductance(self, temperature: float) -> float:
        """Whole-wire conductance to ambient ``h(T) π d L0``, W/K (convection + radiation).

        Parameters
        ----------
        temperature : float
            Wire temperature, °C.

        Returns
        -------
        float
            Conductance from the wire to ambient, W/K.

        Raises
        ------
        TypeError
            ``temperature`` is not a real number.
        ValueError
            ``temperature`` is NaN or ±inf.
        """
        return self.heat_transfer_coefficient(temperature) * math.pi * self.diameter * self.length

    def thermal_time_constant(self, temperature: float) -> float:
        """``τ = ρ c d / (4 h(T))``, s (sensible heat only).

        Parameters
        ----------
        temperature : float
            Wire temperature at which h is evaluated, °C.

        Returns
        -------
        float
            Thermal time constant τ, s.

        Raises
        ------
        TypeError
            ``temperature`` is not a real number.
        ValueError
            ``temperature`` is NaN or ±inf.
        """
        return (self.density * self.specific_heat * self.diameter
                / (4.0 * self.heat_transfer_coefficient(temperature)))

    def steady_current(self, temperature: float, martensite: float = 0.0) -> float:
        """Current holding the wire at ``temperature`` in still air, A (``I²R = G(T)(T−T_a)``).

        Parameters
        ----------
        temperature : float
            Temperature to hold, °C (at or below ambient the current is 0).
        martensite : float, default 0.0
            Martensite fraction ξ used for the resistance, – (in [0, 1]).

        Returns
        -------
        float
            Steady holding current, A.

        Raises
        ------
        TypeError
            An argument is not a real number.
        ValueError
            An argument is NaN or ±inf, or ``martensite`` is outside [0, 1].
        """
        t = check_finite("temperature", temperature)
        g = self.convective_conductance(t) * max(t - self.t_amb, 0.0)
        return math.sqrt(g / self.resistance(martensite))

    def transformation_temperatures(self, stress: float | None = None) -> dict[str, float]:
        """As, Af, Ms, Mf (°C) shifted to ``stress`` (Pa; default :attr:`stress`).

        Parameters
        ----------
        stress : float, optional
            Wire stress, Pa; default :attr:`stress` (the load over A0).

        Returns
        -------
        dict of str to float
            ``a_s``, ``a_f``, ``m_s``, ``m_f``: the shifted temperatures, °C.

        Raises
        ------
        TypeError
            ``stress`` is not a real number.
        ValueError
            ``stress`` is NaN or ±inf.
        """
        s = self.stress if stress is None else check_finite("stress", stress)
        da = (s - self.sigma_ref) / self.c_a
        dm = (s - self.sigma_ref) / self.c_m
        return {"a_s": self.a_s + da, "a_f": self.a_f + da,
                "m_s": self.m_s + dm, "m_f": self.m_f + dm}

    def full_stroke(self) -> float:
        """Contraction from ξ = 1 to ξ = 0 at the dead-weight stress, m."""
        p = self.physics_values()
        return float(ph.contraction(ph.FLOAT_OPS, p, 0.0, self.stress))

    # ------------------------------------------------------------------ for the physics
    def physics_values(self) -> dict[str, float]:
        """The numbers :mod:`smampc.plant.physics` uses, by name (see ``PHYSICS_NAMES``)."""
        k_log = 2.0 * math.log((1.0 - self.branch_tolerance) / self.branch_tolerance)
        return {
            "d": self.diameter,
            "length": self.length,
            "area": self.area,
            "cap": self.heat_capacity_per_length,
            "lat": self.density * self.area * self.latent_heat,
            "rho_a": self.resistivity_austenite,
            "rho_m": self.resistivity_martensite,
            "t_amb": self.t_amb,
            "h_scale": self.h_scale,
            "emissivity": self.emissivity,
            "a_s": self.a_s,
            "a_f": self.a_f,
            "m_s": self.m_s,
            "m_f": self.m_f,
            "sigma_ref": self.sigma_ref,
            "c_a": self.c_a,
            "c_m": self.c_m,
            "inv_e_a": 1.0 / self.e_a,
            "inv_e_m": 1.0 / self.e_m,
            "h_max": self.h_max,
            "k_t": self.k_t,
            "load": self.load,
            "spring_rate": self.spring_rate,
            "k_log_a": k_log / (self.a_f - self.a_s),
            "k_log_m": k_log / (self.m_s - self.m_f),
        }
