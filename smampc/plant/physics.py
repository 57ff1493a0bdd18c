"""The SMA wire's physics, written once for floats and for CasADi symbols.

Every function here takes ``ops`` (:data:`FLOAT_OPS` for plain floats, :data:`CASADI_OPS` for
``casadi.SX``/``MX``) and ``p``, a mapping from the names in :data:`PHYSICS_NAMES` to numbers
or symbols (built by :func:`physics_vector`). The same code therefore drives the CasADi
integrator, the plain-Python reference integrator and the validation measurements, so they
cannot drift apart.

Model:

* Joule heating ``P' = I² R'(ξ)``, ``R' = (ρ_A (1−ξ) + ρ_M ξ) / A0``.
* Heat balance ``ρ A0 c dT/dt = P' − q_loss(T) + ρ A0 ΔH dξ/dt`` with
  ``q_loss = π d (h_scale h_conv(T) + h_rad(T)) (T − T_amb)``; ``h_conv`` from the
  Churchill–Chu (laminar) correlation for a horizontal cylinder in still air at 1 atm (air
  properties at the film temperature), ``h_rad = ε σ_SB (T⁴ − T_amb⁴)/(T − T_amb)``
  (radiation written as a conductance: exact, rather than the 4 ε σ T_m³ linearisation).
* Stress-shifted transformation temperatures ``X(σ) = X + (σ − σ_ref)/C``: the branches are
  functions of the effective temperatures ``θ_A = T − (σ − σ_ref)/C_A`` and
  ``θ_M = T − (σ − σ_ref)/C_M``.
* Phase kinetics on the major heating branch ``f_h`` (1 at As → 0 at Af) and cooling branch
  ``f_c`` (0 at Ms → 1 at Mf), with **return-point memory and wiping-out** (the default,
  ``SmaParameters(hysteresis="memory")``): a turning-point model that stores the reversal
  points in a bounded stack and follows, after each reversal, the major branch of the new
  direction scaled to pass through the reversal and the point where the enclosing branch was
  left (:class:`ReversalMemory`). Written, like the Duhem form, as ``dξ/dt = g · dθ/dt`` with
  a slope ``g ≤ 0``. The bare Liang–Rogers/Duhem form (``hysteresis="duhem"``)::

      heating:  dξ/dt = (ξ / f_h) · df_h/dθ_A · dθ_A/dt
      cooling:  dξ/dt = ((1 − ξ)/(1 − f_c)) · df_c/dθ_M · dθ_M/dt

  conserves ξ/f_h on heating, so every cool-then-reheat excursion inside the band transforms
  more: a constant-mean-power current dither makes that wire creep ("ratchet") through the
  band, which real NiTi does not do. It is kept selectable so the difference stays measurable,
  and it is what the memory model falls back to from the current point when fewer than two
  reversals are stored (there it *is* the major branch).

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
    "REVERSAL_FIELDS",
    "Ops",
    "ReversalMemory",
    "air_convection_coefficient",
    "branch_cooling",
    "branch_heating",
    "contraction",
    "heat_flows",
    "loss_per_length",
    "major_cooling",
    "major_heating",
    "memory_slope",
    "memory_update",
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
    """Order ``values`` as :data:`PHYSICS_NAMES` (the layout of CasADi parameter vectors).

    Parameters
    ----------
    values : Mapping[str, float]
        Numbers keyed by (at least) every name in :data:`PHYSICS_NAMES`, e.g.
        ``SmaParameters.physics_values()``.

    Returns
    -------
    list of float, length len(PHYSICS_NAMES)
        The values in that order.
    """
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

    Parameters
    ----------
    ops : Ops
        :data:`FLOAT_OPS` or :data:`CASADI_OPS`.
    p : Mapping[str, Any]
        Physics numbers keyed by :data:`PHYSICS_NAMES` (floats or CasADi symbols).
    temperature : float or SX
        Wire temperature T, °C.

    Returns
    -------
    float or SX
        Convection coefficient h_conv, W/(m² K).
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
    """Radiative conductance ``ε σ_SB (T² + T_a²)(T + T_a)``, W/(m² K) (temperatures in K).

    Parameters
    ----------
    ops : Ops
        :data:`FLOAT_OPS` or :data:`CASADI_OPS`.
    p : Mapping[str, Any]
        Physics numbers keyed by :data:`PHYSICS_NAMES` (floats or CasADi symbols).
    temperature : float or SX
        Wire temperature T, °C.

    Returns
    -------
    float or SX
        Radiation coefficient h_rad, W/(m² K).
    """
    tk = temperature + T_ZERO
    tak = p["t_amb"] + T_ZERO
    return p["emissivity"] * SIGMA_SB * (tk * tk + tak * tak) * (tk + tak)


def loss_per_length(ops: Ops, p: Mapping[str, Any], temperature: Any) -> Any:
    """Heat lost to the surroundings per metre, ``π d (h_scale h_conv + h_rad)(T − T_amb)``, W/m.

    Parameters
    ----------
    ops : Ops
        :data:`FLOAT_OPS` or :data:`CASADI_OPS`.
    p : Mapping[str, Any]
        Physics numbers keyed by :data:`PHYSICS_NAMES` (floats or CasADi symbols).
    temperature : float or SX
        Wire temperature T, °C.

    Returns
    -------
    float or SX
        Heat loss per unit length, W/m.
    """
    h = p["h_scale"] * air_convection_coefficient(ops, p, temperature)
    h = h + radiation_coefficient(ops, p, temperature)
    return math.pi * p["d"] * h * (temperature - p["t_amb"])


# ----------------------------------------------------------------------------- mechanics
def strain(ops: Ops, p: Mapping[str, Any], xi: Any, sigma: Any) -> Any:
    """``ε = σ (ξ/E_M + (1−ξ)/E_A) + H_max (1 − exp(−k_t σ)) ξ`` (–).

    Parameters
    ----------
    ops : Ops
        :data:`FLOAT_OPS` or :data:`CASADI_OPS`.
    p : Mapping[str, Any]
        Physics numbers keyed by :data:`PHYSICS_NAMES` (floats or CasADi symbols).
    xi : float or SX
        Martensite fraction ξ, –.
    sigma : float or SX
        Wire stress σ, Pa.

    Returns
    -------
    float or SX
        Strain ε, –.
    """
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

    Parameters
    ----------
    ops : Ops
        :data:`FLOAT_OPS` or :data:`CASADI_OPS`.
    p : Mapping[str, Any]
        Physics numbers keyed by :data:`PHYSICS_NAMES` (floats or CasADi symbols).
    xi : float or SX
        Martensite fraction ξ, –.
    spring : bool
        Bias spring (True) or dead weight (False).
    newton_iterations : int, default 4
        Newton steps for the spring case.

    Returns
    -------
    sigma : float or SX
        Wire stress σ, Pa.
    s : float or SX
        Sensitivity dσ/dξ, Pa (0 for a dead weight).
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
    """Contraction ``x = L0 (ε(ξ=1, σ_0) − ε(ξ, σ))``, m (before the hard stops).

    Parameters
    ----------
    ops : Ops
        :data:`FLOAT_OPS` or :data:`CASADI_OPS`.
    p : Mapping[str, Any]
        Physics numbers keyed by :data:`PHYSICS_NAMES` (floats or CasADi symbols).
    xi : float or SX
        Martensite fraction ξ, –.
    sigma : float or SX
        Wire stress σ, Pa.

    Returns
    -------
    float or SX
        Contraction x, m (positive when the wire shortens).
    """
    sigma0 = p["load"] / p["area"]
    return p["length"] * (strain(ops, p, 1.0, sigma0) - strain(ops, p, xi, sigma))


# ----------------------------------------------------------------------------- kinetics
def major_heating(ops: Ops, p: Mapping[str, Any], theta: Any, *, branch: str) -> tuple[Any, Any]:
    """Major heating (M→A) branch ``(f_h(θ_A), df_h/dθ_A)`` (–, 1/K): 1 at As → 0 at Af.

    logistic: ``f_h = 1/(1 + exp(k_A (θ − (As+Af)/2)))``, ``df_h/dθ = −k_A f_h (1 − f_h)``;
    cosine (Liang–Rogers): ``f_h = ½(1 + cos(π (θ − As)/(Af − As)))`` inside [As, Af], 1 below,
    0 above.

    Parameters
    ----------
    ops : Ops
        :data:`FLOAT_OPS` or :data:`CASADI_OPS`.
    p : Mapping[str, Any]
        Physics numbers keyed by :data:`PHYSICS_NAMES` (floats or CasADi symbols).
    theta : float or SX
        Effective temperature θ_A, °C.
    branch : {"logistic", "cosine"}
        Shape of the major branches.

    Returns
    -------
    f : float or SX
        Branch value f_h, –.
    df : float or SX
        Derivative df_h/dθ_A, 1/K.
    """
    a_s, a_f = p["a_s"], p["a_f"]
    if branch == "logistic":
        z = p["k_log_a"] * (theta - 0.5 * (a_s + a_f))
        f = 1.0 / (1.0 + ops.exp(ops.fmin(z, 700.0)))
        return f, -p["k_log_a"] * f * (1.0 - f)
    w = a_f - a_s
    u = ops.fmin(ops.fmax((theta - a_s) / w, 0.0), 1.0)
    return 0.5 * (1.0 + ops.cos(math.pi * u)), -0.5 * math.pi / w * ops.sin(math.pi * u)


def major_cooling(ops: Ops, p: Mapping[str, Any], theta: Any, *, branch: str) -> tuple[Any, Any]:
    """Major cooling (A→M) branch ``(f_c(θ_M), df_c/dθ_M)`` (–, 1/K): 0 at Ms → 1 at Mf.

    logistic: ``f_c = 1/(1 + exp(k_M (θ − (Ms+Mf)/2)))``, ``df_c/dθ = −k_M f_c (1 − f_c)``;
    cosine: ``f_c = ½(1 − cos(π (Ms − θ)/(Ms − Mf)))`` inside [Mf, Ms], 0 above, 1 below.

    Parameters
    ----------
    ops : Ops
        :data:`FLOAT_OPS` or :data:`CASADI_OPS`.
    p : Mapping[str, Any]
        Physics numbers keyed by :data:`PHYSICS_NAMES` (floats or CasADi symbols).
    theta : float or SX
        Effective temperature θ_M, °C.
    branch : {"logistic", "cosine"}
        Shape of the major branches.

    Returns
    -------
    f : float or SX
        Branch value f_c, –.
    df : float or SX
        Derivative df_c/dθ_M, 1/K.
    """
    m_s, m_f = p["m_s"], p["m_f"]
    if branch == "logistic":
        z = p["k_log_m"] * (theta - 0.5 * (m_s + m_f))
        f = 1.0 / (1.0 + ops.exp(ops.fmin(z, 700.0)))
        return f, -p["k_log_m"] * f * (1.0 - f)
    w = m_s - m_f
    u = ops.fmin(ops.fmax((m_s - theta) / w, 0.0), 1.0)
    return 0.5 * (1.0 - ops.cos(math.pi * u)), -0.5 * math.pi / w * ops.sin(math.pi * u)


def branch_heating(
    ops: Ops, p: Mapping[str, Any], xi: Any, theta: Any, *, branch: str
) -> tuple[Any, Any]:
    """Duhem heating slope: ``(f_h(θ_A), g_h = (ξ / f_h) df_h/dθ_A)``, g_h ≤ 0 (1/K).

    The Liang–Rogers differential form, which conserves ξ/f_h while heating. logistic:
    ``g_h = −k_A ξ (1 − f_h)`` (no division); cosine: ``ξ/f_h`` limited to [0, 1].

    Parameters
    ----------
    ops : Ops
        :data:`FLOAT_OPS` or :data:`CASADI_OPS`.
    p : Mapping[str, Any]
        Physics numbers keyed by :data:`PHYSICS_NAMES` (floats or CasADi symbols).
    xi : float or SX
        Martensite fraction ξ, –.
    theta : float or SX
        Effective temperature θ_A, °C.
    branch : {"logistic", "cosine"}
        Shape of the major branches.

    Returns
    -------
    f : float or SX
        Major-branch value f_h, –.
    g : float or SX
        Slope g_h = dξ/dθ_A, 1/K (≤ 0).
    """
    f, df = major_heating(ops, p, theta, branch=branch)
    if branch == "logistic":
        return f, -p["k_log_a"] * xi * (1.0 - f)
    ratio = ops.fmax(ops.fmin(xi / ops.fmax(f, 1e-12), 1.0), 0.0)
    return f, ratio * df


def branch_cooling(
    ops: Ops, p: Mapping[str, Any], xi: Any, theta: Any, *, branch: str
) -> tuple[Any, Any]:
    """Duhem cooling slope: ``(f_c(θ_M), g_c = ((1 − ξ)/(1 − f_c)) df_c/dθ_M)``, g_c ≤ 0 (1/K).

    logistic: ``g_c = −k_M (1 − ξ) f_c``; cosine: ``(1−ξ)/(1−f_c)`` limited to [0, 1].

    Parameters
    ----------
    ops : Ops
        :data:`FLOAT_OPS` or :data:`CASADI_OPS`.
    p : Mapping[str, Any]
        Physics numbers keyed by :data:`PHYSICS_NAMES` (floats or CasADi symbols).
    xi : float or SX
        Martensite fraction ξ, –.
    theta : float or SX
        Effective temperature θ_M, °C.
    branch : {"logistic", "cosine"}
        Shape of the major branches.

    Returns
    -------
    f : float or SX
        Major-branch value f_c, –.
    g : float or SX
        Slope g_c = dξ/dθ_M, 1/K (≤ 0).
    """
    f, df = major_cooling(ops, p, theta, branch=branch)
    if branch == "logistic":
        return f, -p["k_log_m"] * (1.0 - xi) * f
    ratio = ops.fmax(ops.fmin((1.0 - xi) / ops.fmax(1.0 - f, 1e-12), 1.0), 0.0)
    return f, ratio * df


# ----------------------------------------------------------------------------- memory
#: Entries of one stored reversal point: effective temperatures θ_A, θ_M (°C), ξ (–) and the
#: scale of the branch that starts there (–; see :class:`ReversalMemory`).
REVERSAL_FIELDS: tuple[str, ...] = ("theta_a", "theta_m", "xi", "scale")
_NF = len(REVERSAL_FIELDS)
#: A reversal closer than this (K, in θ_A) to the one on top of the stack cancels it instead
#: of being stored: an excursion this small is a loop of zero size (rounding chatter of the
#: heat flow's sign at equilibrium must not evict real reversal points from the stack).
REVERSAL_MERGE = 1e-6
#: Largest scale of a scaled branch (the major branches have 1); guards a branch whose two
#: end points have nearly equal major-branch values (only reachable after the stack lost
#: points to its depth limit).
SCALE_MAX = 50.0
#: Loops closed per memory update (further ones close at the next update).
POP_PASSES = 2

Point = tuple[Any, Any, Any, Any]
_ZERO: Point = (0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ReversalMemory:
    """The wire's hysteresis memory: direction and a bounded stack of reversal points.

    Attributes
    ----------
    direction : float or SX
        +1 while the effective temperature rises (heating branch), −1 while it falls.
    depth : float or SX
        Number of stored reversal points, 0 … ``len(points)``.
    points : tuple of (θ_A, θ_M, ξ, s)
        The stack, newest first (``points[0]`` is the latest reversal). θ in °C, ξ and the
        branch scale s in –. Entries at and beyond ``depth`` are unused.

    Notes
    -----
    Turning-point model (Ikuta, Tsukamoto & Hirose 1991; Madill & Wang 1998): the branch
    followed since the latest reversal r = ``points[0]`` is the major branch of the current
    direction scaled affinely to pass through r and the reversal before it, t = ``points[1]``
    (the point where the enclosing branch was left)::

        heating:  ξ(θ) = ξ_t + s_h (f_h(θ_A) − f_h(θ_A,t)),
                  s_h = (ξ_r − ξ_t) / (f_h(θ_A,r) − f_h(θ_A,t))
        cooling:  ξ(θ) = ξ_t + s_c (f_c(θ_M) − f_c(θ_M,t)),
                  s_c = (ξ_r − ξ_t) / (f_c(θ_M,r) − f_c(θ_M,t))

    (s is computed when r is stored and kept with it), so a minor loop that returns to t's
    temperature returns to ξ_t (**return-point memory**); there r and t are removed and the
    trajectory continues on the branch it was on before the excursion (**wiping-out**). With
    fewer than two points the Duhem form (:func:`branch_heating`, :func:`branch_cooling`) is
    used from the current point; it is the major branch from the fully martensitic or fully
    austenitic states. When the stack is full the oldest point is dropped (its loop is then
    closed by the Duhem form). Congruency (equal loops between equal temperature limits) is
    not a property of this model, unlike a Preisach model; the validation reports its size.
    """

    direction: Any
    depth: Any
    points: tuple[Point, ...]

    @property
    def size(self) -> int:
        """Maximum depth (number of slots)."""
        return len(self.points)

    def flat(self) -> list[Any]:
        """``[direction, depth, θ_A0, θ_M0, ξ0, s0, θ_A1, …]`` (the integrator's layout)."""
        out: list[Any] = [self.direction, self.depth]
        for pt in self.points:
            out.extend(pt)
        return out

    @classmethod
    def from_flat(cls, values: Any, size: int) -> ReversalMemory:
        """Inverse of :meth:`flat` for a stack of ``size`` slots.

        Parameters
        ----------
        values : sequence of float or SX, length 2 + 4 size
            ``[direction, depth, θ_A0, θ_M0, ξ0, s0, …]``; entries beyond are ignored.
        size : int
            Number of reversal-point slots.

        Returns
        -------
        ReversalMemory
        """
        pts = tuple(tuple(values[2 + _NF * i + k] for k in range(_NF)) for i in range(size))
        return cls(values[0], values[1], pts)

    @classmethod
    def empty(cls, size: int, *, direction: float = 1.0) -> ReversalMemory:
        """No reversal stored yet (``direction`` +1: on the heating branch).

        Parameters
        ----------
        size : int
            Number of reversal-point slots.
        direction : float, default 1.0
            +1 on the heating branch, −1 on the cooling branch.

        Returns
        -------
        ReversalMemory
            Depth 0, all slots zero.
        """
        return cls(direction, 0.0, tuple(_ZERO for _ in range(size)))


def _shift(ops: Ops, pts: tuple[Point, ...], cond: Any, by: int,
           fill: Point) -> tuple[Point, ...]:
    """``pts`` shifted towards the bottom (``by`` < 0: push ``fill`` on top) or the top
    (``by`` > 0: pop ``by`` points) where ``cond`` holds, unchanged elsewhere."""
    n = len(pts)
    out = []
    for i in range(n):
        j = i + by
        src = fill if j < 0 else (pts[j] if j < n else _ZERO)
        out.append(tuple(ops.if_else(cond, src[k], pts[i][k]) for k in range(_NF)))
    return tuple(out)


def _scale(ops: Ops, xi_r: Any, xi_t: Any, f_r: Any, f_t: Any) -> Any:
    """Scale ``(ξ_r − ξ_t)/(f_r − f_t)`` of a branch through r and t, limited to [0, SCALE_MAX]."""
    num = xi_r - xi_t
    den = f_r - f_t
    small = ops.fmax(den, -den) < 1e-12
    s = num / ops.if_else(small, 1.0, den)
    return ops.if_else(small, 0.0, ops.fmin(ops.fmax(s, 0.0), SCALE_MAX))


def memory_update(ops: Ops, p: Mapping[str, Any], mem: ReversalMemory, theta_a: Any,
                  theta_m: Any, xi: Any, q: Any, *, branch: str) -> ReversalMemory:
    """Advance the memory to the state (θ_A, θ_M, ξ) with net non-latent heat flow ``q``.

    The direction follows ``sign(q)`` (which is the sign of the effective temperature rate,
    see the module docstring; ``q = 0`` keeps it). On a reversal the current point is pushed
    with the scale of the branch it starts (the oldest point is dropped from a full stack),
    unless it lies within :data:`REVERSAL_MERGE` of the top point, which it then cancels.
    Then loops are closed (wiping-out, up to two levels): heating past the target's θ_A, or
    cooling past its θ_M, pops the latest reversal and its target.

    Parameters
    ----------
    ops : Ops
        :data:`FLOAT_OPS` or :data:`CASADI_OPS`.
    p : Mapping[str, Any]
        Physics numbers keyed by :data:`PHYSICS_NAMES` (floats or CasADi symbols).
    mem : ReversalMemory
        The memory before the update.
    theta_a : float or SX
        Effective temperature θ_A, °C.
    theta_m : float or SX
        Effective temperature θ_M, °C.
    xi : float or SX
        Martensite fraction ξ, –.
    q : float or SX
        Net non-latent heat flow per length, W/m.
    branch : {"logistic", "cosine"}
        Shape of the major branches.

    Returns
    -------
    ReversalMemory
        The updated memory (same number of slots).
    """
    size = mem.size
    d_new = ops.if_else(q > 0.0, 1.0, ops.if_else(q < 0.0, -1.0, mem.direction))
    reversal = d_new * mem.direction < 0.0
    top = mem.points[0]
    near = ops.fmax(theta_a - top[0], top[0] - theta_a) < REVERSAL_MERGE
    merge = ops.if_else(mem.depth >= 1.0, near, 0.0)
    do_pop1 = ops.if_else(reversal, merge, 0.0)
    do_push = ops.if_else(reversal, 1.0 - merge, 0.0)
    s_heat = _scale(ops, xi, top[2], major_heating(ops, p, theta_a, branch=branch)[0],
                    major_heating(ops, p, top[0], branch=branch)[0])
    s_cool = _scale(ops, xi, top[2], major_cooling(ops, p, theta_m, branch=branch)[0],
                    major_cooling(ops, p, top[1], branch=branch)[0])
    new: Point = (theta_a, theta_m, xi, ops.if_else(d_new > 0.0, s_heat, s_cool))
    pts = _shift(ops, mem.points, do_push, -1, new)
    pts = _shift(ops, pts, do_pop1, 1, _ZERO)
    depth = mem.depth + do_push * ops.if_else(mem.depth < size, 1.0, 0.0) - do_pop1
    for _ in range(POP_PASSES):
        tgt = pts[1]
        passed = ops.if_else(d_new > 0.0, theta_a >= tgt[0], theta_m <= tgt[1])
        close = ops.if_else(depth >= 2.0, passed, 0.0)
        pts = _shift(ops, pts, close, 2, _ZERO)
        depth = depth - 2.0 * close
    return ReversalMemory(d_new, depth, pts)


def memory_slope(ops: Ops, p: Mapping[str, Any], mem: ReversalMemory, xi: Any, theta_a: Any,
                 theta_m: Any, *, branch: str) -> Any:
    """Slope ``g = dξ/dθ`` (1/K, ≤ 0) of the branch the memory selects at (θ_A, θ_M, ξ).

    The direction is ``mem.direction``, fixed over an integration step (the sign of dT/dt
    still follows the heat flow, so a step that over-runs a reversal moves back along the same
    branch). Beyond the target of the latest branch the enclosing branch applies (the loop
    closes inside the step; :func:`memory_update` pops it at the next step).

    Parameters
    ----------
    ops : Ops
        :data:`FLOAT_OPS` or :data:`CASADI_OPS`.
    p : Mapping[str, Any]
        Physics numbers keyed by :data:`PHYSICS_NAMES` (floats or CasADi symbols).
    mem : ReversalMemory
        The current memory (direction and reversal stack).
    xi : float or SX
        Martensite fraction ξ, –.
    theta_a : float or SX
        Effective temperature θ_A, °C.
    theta_m : float or SX
        Effective temperature θ_M, °C.
    branch : {"logistic", "cosine"}
        Shape of the major branches.

    Returns
    -------
    float or SX
        Slope g = dξ/dθ, 1/K (≤ 0).
    """
    pts = mem.points
    slopes = []
    for major, theta, idx in ((major_heating, theta_a, 0), (major_cooling, theta_m, 1)):
        f, df = major(ops, p, theta, branch=branch)
        if branch == "logistic":
            k = p["k_log_a"] if idx == 0 else p["k_log_m"]
            g_duhem = -k * xi * (1.0 - f) if idx == 0 else -k * (1.0 - xi) * f
        else:
            num, den = (xi, f) if idx == 0 else (1.0 - xi, 1.0 - f)
            g_duhem = ops.fmax(ops.fmin(num / ops.fmax(den, 1e-12), 1.0), 0.0) * df
        g_outer = (ops.if_else(mem.depth >= 4.0, pts[2][3] * df, g_duhem) if len(pts) >= 4
                   else g_duhem)
        beyond = theta >= pts[1][idx] if idx == 0 else theta <= pts[1][idx]
        slopes.append(ops.if_else(mem.depth >= 2.0,
                                  ops.if_else(beyond, g_outer, pts[0][3] * df), g_duhem))
    return ops.if_else(mem.direction > 0.0, slopes[0], slopes[1])


def heat_flows(
    ops: Ops, p: Mapping[str, Any], temperature: Any, xi: Any, drive: Any, *,
    voltage: bool, spring: bool,
) -> dict[str, Any]:
    """The non-kinetic part of the right-hand side at (T, ξ, drive).

    Returns
    -------
    dict
        ``rprime`` (Ω/m), ``current`` (A), ``joule`` and ``loss`` (W/m), ``q = joule − loss``
        (W/m), ``sigma`` (Pa), ``s = dσ/dξ`` (Pa), ``theta_a``, ``theta_m`` (°C).

    Parameters
    ----------
    ops : Ops
        :data:`FLOAT_OPS` or :data:`CASADI_OPS`.
    p : Mapping[str, Any]
        Physics numbers keyed by :data:`PHYSICS_NAMES` (floats or CasADi symbols).
    temperature : float or SX
        Wire temperature T, °C.
    xi : float or SX
        Martensite fraction ξ, –.
    drive : float or SX
        Current I (A), or voltage V (V) when ``voltage`` is true.
    voltage : bool
        Voltage drive (I = V/R(ξ)) instead of current drive.
    spring : bool
        Bias spring instead of a dead weight.
    """
    rprime = (p["rho_a"] * (1.0 - xi) + p["rho_m"] * xi) / p["area"]
    current = drive / (rprime * p["length"]) if voltage else drive
    joule = current * current * rprime
    loss = loss_per_length(ops, p, temperature)
    sigma, s = stress_of(ops, p, xi, spring=spring)
    return {
        "rprime": rprime, "current": current, "joule": joule, "loss": loss,
        "q": joule - loss, "sigma": sigma, "s": s,
        "theta_a": temperature - (sigma - p["sigma_ref"]) / p["c_a"],
        "theta_m": temperature - (sigma - p["sigma_ref"]) / p["c_m"],
    }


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
    memory: ReversalMemory | None = None,
    flows: dict[str, Any] | None = None,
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
        If given (W/m), the Duhem branch switch is blended with ``w = ½(1 + tanh(q/smoothing))``
        instead of the exact sign test — for gradient-based optimisation only.
    memory : ReversalMemory, optional
        Return-point memory: the slope is the memory's branch (:func:`memory_slope`) instead
        of the Duhem branch selected by ``sign(q)``.
    flows : dict, optional
        :func:`heat_flows` at these arguments, if already computed.

    Returns
    -------
    dict
        ``dT`` (K/s), ``dxi`` (1/s), ``power`` (W, whole wire), ``loss`` (W, whole wire),
        ``current`` (A), ``q`` (net non-latent heat flow, W/m).
    """
    fl = flows if flows is not None else heat_flows(ops, p, temperature, xi, drive,
                                                    voltage=voltage, spring=spring)
    q, s = fl["q"], fl["s"]
    theta_a, theta_m = fl["theta_a"], fl["theta_m"]
    if memory is not None:
        g = memory_slope(ops, p, memory, xi, theta_a, theta_m, branch=branch)
        if spring:
            g = g / (1.0 + g * s / ops.if_else(memory.direction > 0.0, p["c_a"], p["c_m"]))
    else:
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
        "power": fl["joule"] * p["length"],
        "loss": fl["loss"] * p["length"],
        "current": fl["current"],
        "q": q,
    }
