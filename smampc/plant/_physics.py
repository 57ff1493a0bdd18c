"""The SMA wire's physics, written once for floats and for CasADi symbols.

Every function here takes ``ops`` (:data:`FLOAT_OPS` for plain floats, :data:`CASADI_OPS` for
``casadi.SX``/``MX``) and ``p``, a mapping from the names in :data:`PHYSICS_NAMES` to numbers
or symbols (built by :func:`physics_vector`). The same code therefore drives the CasADi
integrator, the plain-Python reference integrator and the validation measurements, so they
cannot drift apart.

Model (``../shared/sma-plant.md``; all SI, temperatures in °C, per unit wire length):

* Joule heating ``P' = I² R'(ξ)``, ``R' = (ρ_A (1−ξ) + ρ_M ξ) / A0``.
* Heat balance ``ρ A0 c dT/dt = P' − q_loss(T) + ρ A0 ΔH dξ/dt`` with
  ``q_loss = π d (h_scale h_conv(T) + h_rad(T)) (T − T_amb)``; ``h_conv`` from the
  Churchill–Chu (laminar) correlation for a horizontal cylinder in still air at 1 atm (air
  properties at the film temperature), ``h_rad = ε σ_SB (T⁴ − T_amb⁴)/(T − T_amb)``
  (radiation written as a conductance: exact, rather than the 4 ε σ T_m³ linearisation).
* Stress-shifted transformation temperatures ``X(σ) = X + (σ − σ_ref)/C``: the branches are
  functions of the effective temperatures ``θ_A = T − (σ − σ_ref)/C_A`` and
  ``θ_M = T − (σ − σ_ref)/C_M``.
* Liang–Rogers branches in differential (Duhem) form; major heating branch ``f_h`` (1 at As →
  0 at Af), cooling branch ``f_c`` (0 at Ms → 1 at Mf)::

      heating:  dξ/dt = (ξ / f_h) · df_h/dθ_A · dθ_A/dt
      cooling:  dξ/dt = ((1 − ξ)/(1 − f_c)) · df_c/dθ_M · dθ_M/dt

  Both branch slopes ``g = dξ/dθ`` are ≤ 0.

Direction and the implicit latent heat
--------------------------------------
The direction (which branch) follows the sign of the effective temperature rate, but with
latent heat ``dT/dt`` itself depends on ``dξ/dt``. Write the active branch as
``dξ/dt = g · dθ/dt`` with ``g ≤ 0``. For a dead weight (σ constant) ``dθ/dt = dT/dt`` and the
heat balance ``C' dT/dt = q + Λ' g dT/dt`` (``C' = ρ A0 c``, ``Λ' = ρ A0 ΔH``,
``q = P' − q_loss`` the net non-latent heat flow) gives::

    dT/dt = q / (C' − Λ' g),      dξ/dt = g dT/dt.

Because ``g ≤ 0`` the denominator is ≥ C' > 0 on *both* branches, so ``sign(dT/dt) =
sign(q)`` whichever branch is assumed: the choice is consistent, and the sign of ``q`` selects
the branch. With a bias spring σ depends on ξ, ``σ = σ(ξ)`` with ``s = dσ/dξ ≤ 0`` (contraction
stretches the spring), ``dθ/dt = dT/dt − s ξ̇ / C``; solving ``ξ̇ = g (Ṫ − s ξ̇ / C)`` gives
``ξ̇ = g' Ṫ`` with ``g' = g / (1 + g s / C) ≤ 0`` (``g s ≥ 0``), and ``dθ/dt = Ṫ/(1 + g s/C)``
has the sign of ``Ṫ``, hence of ``q`` again. At ``q = 0`` both branches give ``Ṫ = ξ̇ = 0``, so
the right-hand side is continuous across the switch (not differentiable).

* Strain ``ε = σ / E(ξ) + ε_T(σ) ξ`` with the Reuss modulus ``1/E = ξ/E_M + (1−ξ)/E_A`` and
  ``ε_T(σ) = H_max (1 − exp(−k_t σ))``; contraction ``x = L0 (ε(ξ=1, σ_0) − ε(ξ, σ))`` where
  ``σ_0`` is the stress at ξ = 1 (the dead weight, or the spring preload).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import casadi as ca

__all__ = [
    "CASADI_OPS",
    "FLOAT_OPS",
    "PHYSICS_NAMES",
    "Ops",
    "air_convection_coefficient",
    "branch_cooling",
    "branch_heating",
    "contraction",
    "loss_per_length",
    "physics_vector",
    "radiation_coefficient",
    "rhs",
    "strain",
    "stress_of",
]

#: Stefan–Boltzmann constant, W/(m² K⁴).
SIGMA_SB = 5.670374419e-8
#: Kelvin offset.
T_ZERO = 273.15
#: Gravitational acceleration, m/s².
G_ACC = 9.80665
#: Air: Prandtl number (constant over 0…300 °C within 3 %), specific gas constant J/(kg K),
#: pressure Pa, Sutherland constants for viscosity (μ0 Pa s, S K) and conductivity
#: (k0 W/(m K), S K).
PR_AIR = 0.71
R_AIR = 287.05
P_AIR = 101325.0
MU0, S_MU = 1.716e-5, 110.4
K0, S_K = 0.0241, 194.0
#: Churchill–Chu's (laminar) Prandtl-number factor [1 + (0.559/Pr)^(9/16)]^(4/9).
_CC_PR = (1.0 + (0.559 / PR_AIR) ** (9.0 / 16.0)) ** (4.0 / 9.0)
#: Smoothing of |T − T_amb| inside the Rayleigh number, K (keeps Ra^(1/4) differentiable).
_DT_SMOOTH = 1e-3


@dataclass(frozen=True)
class Ops:
    """Elementary operations for one number type (plain floats or CasADi symbols)."""

    exp: Callable[[Any], Any]
    log: Callable[[Any], Any]
    sqrt: Callable[[Any], Any]
    cos: Callable[[Any], Any]
    sin: Callable[[Any], Any]
    tanh: Callable[[Any], Any]
    fmin: Callable[[Any, Any], Any]
    fmax: Callable[[Any, Any], Any]
    if_else: Callable[[Any, Any, Any], Any]


def _py_if(c: Any, a: Any, b: Any) -> Any:
    return a if c else b


FLOAT_OPS = Ops(
    exp=math.exp,
    log=math.log,
    sqrt=math.sqrt,
    cos=math.cos,
    sin=math.sin,
    tanh=math.tanh,
    fmin=min,
    fmax=max,
    if_else=_py_if,
)
CASADI_OPS = Ops(
    exp=ca.exp,
    log=ca.log,
    sqrt=ca.sqrt,
    cos=ca.cos,
    sin=ca.sin,
    tanh=ca.tanh,
    fmin=ca.fmin,
    fmax=ca.fmax,
    if_else=lambda c, a, b: ca.if_else(c, a, b, True),
)

#: Names of the numbers the physics needs (derived from :class:`SmaParameters`).
PHYSICS_NAMES: tuple[str, ...] = (
    "d",  # diameter, m
    "length",  # L0, m
    "area",  # A0, m²
    "cap",  # C' = ρ A0 c, J/(m K)
    "lat",  # Λ' = ρ A0 ΔH, J/m
    "rho_a",  # resistivity austenite, Ω m
    "rho_m",  # resistivity martensite, Ω m
    "t_amb",  # °C
    "h_scale",  # –
    "emissivity",  # –
    "a_s",
    "a_f",
    "m_s",
    "m_f",  # °C at sigma_ref
    "sigma_ref",  # Pa
    "c_a",
    "c_m",  # Pa/K
    "inv_e_a",
    "inv_e_m",  # 1/Pa
    "h_max",  # –
    "k_t",  # 1/Pa
    "load",  # N (dead weight or spring preload)
    "spring_rate",  # N/m
    "k_log_a",
    "k_log_m",  # logistic slopes, 1/K
)


def physics_vector(values: Mapping[str, float]) -> list[float]:
    """Order ``values`` as :data:`PHYSICS_NAMES` (the layout of CasADi parameter vectors)."""
    return [float(values[name]) for name in PHYSICS_NAMES]


# ----------------------------------------------------------------------------- heat transfer
def air_convection_coefficient(ops: Ops, p: Mapping[str, Any], temperature: Any) -> Any:
    """Natural-convection coefficient of a horizontal cylinder, W/(m² K) (before ``h_scale``).

    Churchill & Chu (1975), their correlation for the laminar range
    (1e-6 ≤ Ra ≤ 1e9): ``Nu = 0.36 + 0.518 Ra^(1/4) / [1 + (0.559/Pr)^(9/16)]^(4/9)``, with
    ``Ra = g β |T − T_amb| d³ Pr / ν²``; air as an ideal gas at 1 atm with Sutherland viscosity
    and conductivity, all at the film temperature; ``β = 1/T_film``; ``h = Nu k / d``.
    The wire's Ra is 1e-4 … 1, where this form is the accurate one (Churchill–Chu's
    all-range form ``{0.60 + 0.387 Ra^(1/6)/[…]^(8/27)}²`` is 12–15 % higher there and would
    put the 0.003" wire's cooling time outside Dynalloy's figure). It gives h ≈ 58–68 W/(m² K)
    (with radiation) for the 0.010" wire at 50–110 °C (58.2 / 63.75 / 67.9 at 50 / 80 / 110 °C;
    the spec states ≈ 60–66).
    """
    tk = temperature + T_ZERO
    tak = p["t_amb"] + T_ZERO
    tf = 0.5 * (tk + tak)
    mu = MU0 * (tf / T_ZERO) * ops.sqrt(tf / T_ZERO) * (T_ZERO + S_MU) / (tf + S_MU)
    k_air = K0 * (tf / T_ZERO) * ops.sqrt(tf / T_ZERO) * (T_ZERO + S_K) / (tf + S_K)
    nu = mu * R_AIR * tf / P_AIR
    dt_abs = ops.sqrt((temperature - p["t_amb"]) ** 2 + _DT_SMOOTH**2)
    d = p["d"]
    ra = G_ACC * dt_abs * d**3 * PR_AIR / (tf * nu * nu)
    nusselt = 0.36 + 0.518 * ops.sqrt(ops.sqrt(ra)) / _CC_PR
    return nusselt * k_air / d


def radiation_coefficient(ops: Ops, p: Mapping[str, Any], temperature: Any) -> Any:
    """Radiative conductance ``ε σ_SB (T² + T_a²)(T + T_a)``, W/(m² K) (temperatures in K)."""
    tk = temperature + T_ZERO
    tak = p["t_amb"] + T_ZERO
    return p["emissivity"] * SIGMA_SB * (tk * tk + tak * tak) * (tk + tak)


def loss_per_length(ops: Ops, p: Mapping[str, Any], temperature: Any) -> Any:
    """Heat lost to the surroundings per metre, ``π d (h_scale h_conv + h_rad)(T − T_amb)``, W/m."""
    h = p["h_scale"] * air_convection_coefficient(ops, p, temperature)
    h = h + radiation_coefficient(ops, p, temperature)
    return math.pi * p["d"] * h * (temperature - p["t_amb"])


# ----------------------------------------------------------------------------- mechanics
def strain(ops: Ops, p: Mapping[str, Any], xi: Any, sigma: Any) -> Any:
    """``ε = σ (ξ/E_M + (1−ξ)/E_A) + H_max (1 − exp(−k_t σ)) ξ`` (–)."""
    compliance = xi * p["inv_e_m"] + (1.0 - xi) * p["inv_e_a"]
    return sigma * compliance + p["h_max"] * (1.0 - ops.exp(-p["k_t"] * sigma)) * xi


def _strain_partials(ops: Ops, p: Mapping[str, Any], xi: Any, sigma: Any) -> tuple[Any, Any]:
    """(∂ε/∂ξ, ∂ε/∂σ)."""
    e_t = p["h_max"] * (1.0 - ops.exp(-p["k_t"] * sigma))
    d_xi = sigma * (p["inv_e_m"] - p["inv_e_a"]) + e_t
    d_sigma = xi * p["inv_e_m"] + (1.0 - xi) * p["inv_e_a"]
    d_sigma = d_sigma + p["h_max"] * p["k_t"] * ops.exp(-p["k_t"] * sigma) * xi
    return d_xi, d_sigma


def stress_of(
    ops: Ops, p: Mapping[str, Any], xi: Any, *, spring: bool, newton_iterations: int = 4
) -> tuple[Any, Any]:
    """Wire stress σ (Pa) and its sensitivity ``s = dσ/dξ`` (Pa) for martensite fraction ξ.

    Dead weight: ``σ = F/A0``, ``s = 0``. Bias spring (``spring=True``): the force
    ``F = F0 + k_b x`` depends on the contraction ``x(ξ, σ)``; σ solves
    ``A0 σ = F0 + k_b L0 (ε(1, σ_0) − ε(ξ, σ))`` by Newton's method from σ_0 = F0/A0 (the map
    is a contraction for any realistic spring; four iterations reach rounding error), and
    ``s = −k_b L0 ∂ε/∂ξ / (A0 + k_b L0 ∂ε/∂σ)`` by implicit differentiation.
    """
    sigma0 = p["load"] / p["area"]
    if not spring:
        return sigma0, 0.0
    kl = p["spring_rate"] * p["length"]
    eps1 = strain(ops, p, 1.0, sigma0)
    sigma = sigma0
    for _ in range(newton_iterations):
        resid = p["area"] * sigma - p["load"] - kl * (eps1 - strain(ops, p, xi, sigma))
        _, de_ds = _strain_partials(ops, p, xi, sigma)
        sigma = sigma - resid / (p["area"] + kl * de_ds)
    de_dxi, de_ds = _strain_partials(ops, p, xi, sigma)
    s = -kl * de_dxi / (p["area"] + kl * de_ds)
    return sigma, s


def contraction(ops: Ops, p: Mapping[str, Any], xi: Any, sigma: Any) -> Any:
    """Contraction ``x = L0 (ε(ξ=1, σ_0) − ε(ξ, σ))``, m (before the hard stops)."""
    sigma0 = p["load"] / p["area"]
    return p["length"] * (strain(ops, p, 1.0, sigma0) - strain(ops, p, xi, sigma))


# ----------------------------------------------------------------------------- kinetics
def branch_heating(
    ops: Ops, p: Mapping[str, Any], xi: Any, theta: Any, *, branch: str
) -> tuple[Any, Any]:
    """Heating (M→A) branch: ``(f_h(θ_A), g_h = (ξ/f_h) df_h/dθ_A)``, g_h ≤ 0 (1/K).

    logistic: ``f_h = 1/(1 + exp(k_A (θ − (As+Af)/2)))``, so ``g_h = −k_A ξ (1 − f_h)``
    (no division); cosine (Liang–Rogers): ``f_h = ½(1 + cos(π (θ − As)/(Af − As)))`` inside
    [As, Af], 1 below, 0 above, with ``ξ/f_h`` limited to [0, 1].
    """
    a_s, a_f = p["a_s"], p["a_f"]
    if branch == "logistic":
        z = p["k_log_a"] * (theta - 0.5 * (a_s + a_f))
        f = 1.0 / (1.0 + ops.exp(ops.fmin(z, 700.0)))
        return f, -p["k_log_a"] * xi * (1.0 - f)
    w = a_f - a_s
    u = ops.fmin(ops.fmax((theta - a_s) / w, 0.0), 1.0)
    f = 0.5 * (1.0 + ops.cos(math.pi * u))
    df = -0.5 * math.pi / w * ops.sin(math.pi * u)
    ratio = ops.fmax(ops.fmin(xi / ops.fmax(f, 1e-12), 1.0), 0.0)
    return f, ratio * df


def branch_cooling(
    ops: Ops, p: Mapping[str, Any], xi: Any, theta: Any, *, branch: str
) -> tuple[Any, Any]:
    """Cooling (A→M) branch: ``(f_c(θ_M), g_c = ((1−ξ)/(1−f_c)) df_c/dθ_M)``, g_c ≤ 0 (1/K).

    logistic: ``f_c = 1/(1 + exp(k_M (θ − (Ms+Mf)/2)))``, ``g_c = −k_M (1 − ξ) f_c``;
    cosine: ``f_c = ½(1 − cos(π (Ms − θ)/(Ms − Mf)))`` inside [Mf, Ms], 0 above, 1 below,
    with ``(1−ξ)/(1−f_c)`` limited to [0, 1].
    """
    m_s, m_f = p["m_s"], p["m_f"]
    if branch == "logistic":
        z = p["k_log_m"] * (theta - 0.5 * (m_s + m_f))
        f = 1.0 / (1.0 + ops.exp(ops.fmin(z, 700.0)))
        return f, -p["k_log_m"] * (1.0 - xi) * f
    w = m_s - m_f
    u = ops.fmin(ops.fmax((m_s - theta) / w, 0.0), 1.0)
    f = 0.5 * (1.0 - ops.cos(math.pi * u))
    df = -0.5 * math.pi / w * ops.sin(math.pi * u)
    ratio = ops.fmax(ops.fmin((1.0 - xi) / ops.fmax(1.0 - f, 1e-12), 1.0), 0.0)
    return f, ratio * df


def rhs(
    ops: Ops,
    p: Mapping[str, Any],
    temperature: Any,
    xi: Any,
    drive: Any,
    *,
    branch: str,
    voltage: bool,
    spring: bool,
    smoothing: float | None = None,
) -> dict[str, Any]:
    """Right-hand side of the thermal–phase system and the flows it implies.

    Parameters
    ----------
    ops, p
        Operations and physics numbers (see module docstring).
    temperature : float or SX
        Wire temperature T, °C.
    xi : float or SX
        Martensite fraction ξ, –.
    drive : float or SX
        Current I (A), or voltage V (V) when ``voltage`` is true (then I = V/R(ξ)).
    branch : {"logistic", "cosine"}
    voltage, spring : bool
        Structural options (voltage drive, bias spring).
    smoothing : float, optional
        If given (W/m), the branch switch is blended with ``w = ½(1 + tanh(q/smoothing))``
        instead of the exact sign test — for gradient-based optimisation only.

    Returns
    -------
    dict
        ``dT`` (K/s), ``dxi`` (1/s), ``power`` (W, whole wire), ``loss`` (W, whole wire),
        ``current`` (A), ``q`` (net non-latent heat flow, W/m).
    """
    rprime = (p["rho_a"] * (1.0 - xi) + p["rho_m"] * xi) / p["area"]
    current = drive / (rprime * p["length"]) if voltage else drive
    joule = current * current * rprime
    loss = loss_per_length(ops, p, temperature)
    q = joule - loss
    sigma, s = stress_of(ops, p, xi, spring=spring)
    theta_a = temperature - (sigma - p["sigma_ref"]) / p["c_a"]
    theta_m = temperature - (sigma - p["sigma_ref"]) / p["c_m"]
    _, g_h = branch_heating(ops, p, xi, theta_a, branch=branch)
    _, g_c = branch_cooling(ops, p, xi, theta_m, branch=branch)
    if spring:
        g_h = g_h / (1.0 + g_h * s / p["c_a"])
        g_c = g_c / (1.0 + g_c * s / p["c_m"])
    if smoothing is None:
        g = ops.if_else(q > 0.0, g_h, g_c)
    else:
        w = 0.5 * (1.0 + ops.tanh(q / smoothing))
        g = w * g_h + (1.0 - w) * g_c
    d_t = q / (p["cap"] - p["lat"] * g)
    return {
        "dT": d_t,
        "dxi": g * d_t,
        "power": joule * p["length"],
        "loss": loss * p["length"],
        "current": current,
        "q": q,
    }
