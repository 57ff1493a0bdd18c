"""Fixed-step RK4 integration of the wire over one hold interval, in CasADi and plain Python.

The integrator state starts with eight entries (``STATE_NAMES``): temperature T (°C),
martensite fraction ξ, the overheat-guard latch (0/1), and five running integrals over the
interval — Joule energy (J), heat lost to the surroundings (J), charge (C), guard trips (count)
and the time the guard held the current off (s). The hysteresis memory follows
(:func:`state_names`): the direction (±1), the number of stored reversal points and
``memory_depth`` slots of (θ_A, θ_M, ξ, branch scale)
(:class:`~smampc.plant.physics.ReversalMemory`).
The memory is advanced at the start of every hold interval, from the heat flow's sign there,
and held over the interval (the drive changes only at interval starts, and under a constant
drive the heat flow keeps its sign, so reversals happen there; the guard switching inside an
interval is noticed at the next one). Inside the interval a loop that closes switches to the
enclosing branch at once (:func:`~smampc.plant.physics.memory_slope`).

The interval ``[0, dt]`` is split into ``n_sub = ceil(Ts / max_substep)`` equal RK4 steps;
the guard is sampled at the start of every step (``T ≥ t_cutoff`` latches the current off,
``T ≤ t_cutoff − hysteresis`` releases it) and holds for that step. The integrals use the
same RK4 stages as T and ξ, so ``C' L0 ΔT − Λ' L0 Δξ = E_J − E_loss`` holds to rounding
(the discrete energy balance): no clipping is ever applied to the state after a step.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from smampc._lib.validation import check_range
from smampc.plant import physics as ph
from smampc.plant._parameters import SmaParameters

__all__ = [
    "STATE_NAMES",
    "PlantModel",
    "casadi_model",
    "initial_state",
    "interval_function",
    "n_state",
    "n_substeps",
    "parameter_vector",
    "python_interval",
    "run_trajectory",
    "state_names",
    "trajectory_function",
]

STATE_NAMES: tuple[str, ...] = (
    "temperature",
    "martensite",
    "latch",
    "energy_joule",
    "energy_loss",
    "charge",
    "trips",
    "time_latched",
)
#: Entries before the memory slots.
N_CORE = len(STATE_NAMES)
#: Index of the memory's direction entry (then depth, then the slots).
I_MEMORY = N_CORE


def state_names(memory_depth: int) -> tuple[str, ...]:
    """Names of every entry of the integrator state for a memory of ``memory_depth`` slots.

    Parameters
    ----------
    memory_depth : int
        Number of reversal-point slots of the hysteresis memory.

    Returns
    -------
    tuple of str
        One name per state entry, length ``n_state(memory_depth)``.
    """
    slots = tuple(f"reversal{i}_{field}" for i in range(memory_depth)
                  for field in ph.REVERSAL_FIELDS)
    return (*STATE_NAMES, "direction", "depth", *slots)


def n_state(memory_depth: int) -> int:
    """Length of the integrator state, ``8 + 2 + 4 · memory_depth``.

    Parameters
    ----------
    memory_depth : int
        Number of reversal-point slots of the hysteresis memory.

    Returns
    -------
    int
        Number of state entries.
    """
    return N_CORE + 2 + len(ph.REVERSAL_FIELDS) * memory_depth


def initial_state(params: SmaParameters) -> NDArray[np.float64]:
    """The integrator state at reset: ``start_temperature``, ``initial_martensite``, no
    reversal stored, on the heating branch.

    Parameters
    ----------
    params : SmaParameters
        The wire and plant settings.

    Returns
    -------
    ndarray, shape (n_state(params.memory_depth),)
        State vector at reset (layout as :func:`state_names`).
    """
    z = np.zeros(n_state(params.memory_depth))
    z[0] = params.start_temperature
    z[1] = params.initial_martensite
    z[I_MEMORY] = 1.0
    return z
#: Extra numbers after the physics vector: guard cut-off (°C), guard hysteresis (K),
#: hard stops (m).
_EXTRA = ("t_cutoff", "guard_hysteresis", "stop_min", "stop_max")
N_PARAM = len(ph.PHYSICS_NAMES) + len(_EXTRA)


def n_substeps(params: SmaParameters) -> int:
    """RK4 steps per control period: ``ceil(dt / max_substep)``.

    Parameters
    ----------
    params : SmaParameters
        The wire and plant settings.

    Returns
    -------
    int
        Number of RK4 substeps per control period (≥ 1).
    """
    return max(1, math.ceil(params.dt / params.max_substep - 1e-9))


def parameter_vector(params: SmaParameters) -> NDArray[np.float64]:
    """The numeric parameter vector the CasADi functions take, shape (N_PARAM,).

    Parameters
    ----------
    params : SmaParameters
        The wire and plant settings.

    Returns
    -------
    ndarray, shape (N_PARAM,)
        The physics vector followed by t_cutoff (°C), guard_hysteresis (K), stop_min and
        stop_max (m).
    """
    extra = [params.t_cutoff, params.guard_hysteresis, params.stop_min, params.stop_max]
    return np.array(ph.physics_vector(params.physics_values()) + extra, dtype=float)


Structure = tuple[str, bool, bool, int, str, int]


def _structure(params: SmaParameters) -> Structure:
    return (params.branch, params.drive == "voltage", params.spring_rate > 0.0,
            n_substeps(params), params.hysteresis, params.memory_depth)


def _outputs(ops: ph.Ops, p: Mapping[str, Any], xi: Any, spring: bool) -> list[Any]:
    """[position (m, within the hard stops), stress (Pa), resistance (Ω)] at ξ."""
    sigma, _ = ph.stress_of(ops, p, xi, spring=spring)
    x = ph.contraction(ops, p, xi, sigma)
    x = ops.fmin(ops.fmax(x, p["stop_min"]), p["stop_max"])
    r = p["length"] * (p["rho_a"] * (1.0 - xi) + p["rho_m"] * xi) / p["area"]
    return [x, sigma, r]


def _interval(
    ops: ph.Ops, p: Mapping[str, Any], z: list[Any], u: Any, dt: Any,
    *, branch: str, voltage: bool, spring: bool, n_sub: int, hysteresis: str = "memory",
    memory_depth: int = 8,
) -> list[Any]:
    """One hold interval of ``n_sub`` RK4 steps; ``z`` as :func:`state_names`. Returns new z."""
    t, xi, latch, e_j, e_l, chg, trips, t_l = z[:N_CORE]
    mem = ph.ReversalMemory.from_flat(z[N_CORE:], memory_depth)
    with_memory = hysteresis == "memory"
    h = dt / n_sub
    cut, hyst = p["t_cutoff"], p["guard_hysteresis"]

    for k_sub in range(n_sub):
        new_latch = ops.if_else(t >= cut, 1.0, ops.if_else(t <= cut - hyst, 0.0, latch))
        trips = trips + ops.fmax(new_latch - latch, 0.0)
        latch = new_latch
        t_l = t_l + latch * h
        ue = u * (1.0 - latch)
        fl = ph.heat_flows(ops, p, t, xi, ue, voltage=voltage, spring=spring)
        memo: ph.ReversalMemory | None = None
        if with_memory and k_sub == 0:
            mem = ph.memory_update(ops, p, mem, fl["theta_a"], fl["theta_m"], xi, fl["q"],
                                   branch=branch)
        if with_memory:
            memo = mem

        def f(tt: Any, xx: Any, uu: Any, flows: dict[str, Any] | None = None,
              memo: ph.ReversalMemory | None = memo) -> dict[str, Any]:
            return ph.rhs(ops, p, tt, xx, uu, branch=branch, voltage=voltage, spring=spring,
                          memory=memo, flows=flows)

        k1 = f(t, xi, ue, fl)
        k2 = f(t + 0.5 * h * k1["dT"], xi + 0.5 * h * k1["dxi"], ue)
        k3 = f(t + 0.5 * h * k2["dT"], xi + 0.5 * h * k2["dxi"], ue)
        k4 = f(t + h * k3["dT"], xi + h * k3["dxi"], ue)

        def comb(key: str, k1: dict[str, Any] = k1, k2: dict[str, Any] = k2,
                 k3: dict[str, Any] = k3, k4: dict[str, Any] = k4) -> Any:
            return (h / 6.0) * (k1[key] + 2.0 * k2[key] + 2.0 * k3[key] + k4[key])

        t = t + comb("dT")
        xi = xi + comb("dxi")
        e_j = e_j + comb("power")
        e_l = e_l + comb("loss")
        chg = chg + comb("current")
    return [t, xi, latch, e_j, e_l, chg, trips, t_l, *mem.flat()]


def _named(pv: Any) -> dict[str, Any]:
    names = ph.PHYSICS_NAMES + _EXTRA
    return {name: pv[i] for i, name in enumerate(names)}


@functools.lru_cache(maxsize=16)
def _interval_function_cached(branch: str, voltage: bool, spring: bool, n_sub: int,
                              hysteresis: str, memory_depth: int) -> ca.Function:
    nz = n_state(memory_depth)
    z = ca.SX.sym("z", nz)
    u = ca.SX.sym("u")
    dt = ca.SX.sym("dt")
    pv = ca.SX.sym("p", N_PARAM)
    p = _named(pv)
    zn = _interval(ph.CASADI_OPS, p, [z[i] for i in range(nz)], u, dt,
                   branch=branch, voltage=voltage, spring=spring, n_sub=n_sub,
                   hysteresis=hysteresis, memory_depth=memory_depth)
    out = _outputs(ph.CASADI_OPS, p, zn[1], spring)
    return ca.Function("sma_interval", [z, u, dt, pv], [ca.vertcat(*zn), ca.vertcat(*out)],
                       ["z", "u", "dt", "p"], ["z_next", "y"])


def interval_function(params: SmaParameters) -> ca.Function:
    """CasADi ``(z[nz], u, dt, p) → (z_next[nz], y[3])`` for one hold interval.

    ``nz = n_state(params.memory_depth)``; ``y = [position (m), stress (Pa), resistance (Ω)]``
    at the end of the interval. The function is built once per structure (branch, drive,
    spring, substeps, hysteresis model, memory depth) and cached.

    Parameters
    ----------
    params : SmaParameters
        Settings; only their structure selects the (cached) function.

    Returns
    -------
    casadi.Function
        Inputs ``z``, ``u``, ``dt``, ``p``; outputs ``z_next``, ``y``.
    """
    return _interval_function_cached(*_structure(params))


@functools.lru_cache(maxsize=64)
def _trajectory_function_cached(structure: Structure, n: int) -> ca.Function:
    f = _interval_function_cached(*structure)
    acc = f.mapaccum("sma_acc", n)
    z = ca.MX.sym("z", n_state(structure[5]))
    u = ca.MX.sym("u", 1, n)
    dt = ca.MX.sym("dt")
    pv = ca.MX.sym("p", N_PARAM)
    zs, ys = acc(z, u, ca.repmat(dt, 1, n), ca.repmat(pv, 1, n))
    return ca.Function("sma_trajectory", [z, u, dt, pv], [zs, ys],
                       ["z0", "u", "dt", "p"], ["z", "y"])


def trajectory_function(params: SmaParameters, n: int) -> ca.Function:
    """``(z0[nz], u[1×n], dt, p) → (z[nz×n], y[3×n])``: ``n`` intervals via ``mapaccum``.

    Parameters
    ----------
    params : SmaParameters
        Settings; only their structure selects the (cached) function.
    n : int
        Number of hold intervals.

    Returns
    -------
    casadi.Function
        Inputs ``z0``, ``u``, ``dt``, ``p``; outputs ``z``, ``y``.
    """
    return _trajectory_function_cached(_structure(params), int(n))


_MAX_CHUNK_LOG2 = 12


def run_trajectory(
    params: SmaParameters, z0: NDArray[np.float64], u: NDArray[np.float64], dt: float,
    pv: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Integrate ``len(u)`` hold intervals from ``z0``; returns ``(z[nz×n], y[3×n])``.

    The sequence is cut into power-of-two chunks (at most 4096 intervals), each run by a
    cached ``mapaccum`` function, so any length costs at most a few CasADi calls and no
    per-length build. Each interval is the same function as in :func:`interval_function`,
    so the result equals calling it interval by interval, bit for bit.

    Parameters
    ----------
    params : SmaParameters
        Settings; their structure selects the CasADi functions.
    z0 : ndarray, shape (nz,)
        Initial state, ``nz = n_state(params.memory_depth)``.
    u : ndarray, shape (n,)
        Drive per interval: current, A (voltage, V, with the voltage drive).
    dt : float
        Hold interval, s.
    pv : ndarray, shape (N_PARAM,)
        Numeric parameters, as from :func:`parameter_vector`.

    Returns
    -------
    z : ndarray, shape (nz, n)
        State after each interval.
    y : ndarray, shape (3, n)
        Position (m), stress (Pa) and resistance (Ω) after each interval.
    """
    structure = _structure(params)
    n = int(u.shape[0])
    zs = np.empty((n_state(params.memory_depth), n))
    ys = np.empty((3, n))
    z = z0
    start = 0
    while start < n:
        size = 1 << min((n - start).bit_length() - 1, _MAX_CHUNK_LOG2)
        fn = _trajectory_function_cached(structure, size)
        zc, yc = fn(z, u[start:start + size].reshape(1, size), dt, pv)
        zs[:, start:start + size] = zc.full()
        ys[:, start:start + size] = yc.full()
        z = zs[:, start + size - 1]
        start += size
    return zs, ys


def python_interval(params: SmaParameters, z: list[float], u: float, dt: float) -> list[float]:
    """The same interval in plain Python floats (reference and speed baseline).

    Parameters
    ----------
    params : SmaParameters
        The wire and plant settings.
    z : list of float, length nz
        State at the start, layout as :func:`state_names`.
    u : float
        Drive held over the interval: current, A (voltage, V, with the voltage drive).
    dt : float
        Hold interval, s.

    Returns
    -------
    list of float, length nz
        State at the end of the interval.
    """
    p = _named(parameter_vector(params).tolist())
    branch, voltage, spring, n_sub, hysteresis, depth = _structure(params)
    return [float(v) for v in _interval(ph.FLOAT_OPS, p, list(z), u, dt, branch=branch,
                                        voltage=voltage, spring=spring, n_sub=n_sub,
                                        hysteresis=hysteresis, memory_depth=depth)]


# ----------------------------------------------------------------------------- for IPOPT
@dataclass(frozen=True)
class PlantModel:
    """Smooth discrete-time model of the wire for gradient-based optimisation.

    Attributes
    ----------
    step : casadi.Function
        ``(x[2], u) → x_next[2]``: state ``x = [T (°C), ξ (–)]`` after holding current
        ``u`` (A; volts with the voltage drive) for one control period ``dt``.
    output : casadi.Function
        ``x[2] → position (mm)`` (contraction, without the hard stops).
    ode : casadi.Function
        ``(x[2], u) → dx/dt[2]``, the continuous smoothed right-hand side.
    x0 : ndarray, shape (2,)
        State at reset.
    dt : float
        Control period, s.
    n_substeps : int
        RK4 steps per period.
    smoothing : float
        Width of the branch blend, W/m.
    """

    step: ca.Function
    output: ca.Function
    ode: ca.Function
    x0: NDArray[np.float64]
    dt: float
    n_substeps: int
    smoothing: float


def casadi_model(params: SmaParameters | None = None, *, smoothing: float = 0.05) -> PlantModel:
    """Differentiable one-interval dynamics of the wire (for the tracking-bound optimisation).

    The branch switch ``sign(q)`` of the simulator is replaced by the blend
    ``w = ½(1 + tanh(q / smoothing))`` of the heating and cooling slopes (``q`` the net
    non-latent heat flow, W/m; see :mod:`smampc.plant.physics`). The kinetics are the bare
    Duhem form, without the simulator's reversal memory (a fixed-depth stack with discrete
    pushes and pops has no useful gradient): a planner on this model sees no dead band after a
    partial reheating and so under-estimates the current an excursion needs; whatever it
    plans must therefore be re-simulated on the true plant (as the bound does). The
    overheat guard, hard stops, PWM and sensor are not part of it; the integrator is the
    simulator's RK4 with the same substeps, so as ``smoothing → 0`` the model tends to the
    simulator with ``hysteresis="duhem"`` away from the cut-off. Use the logistic branches
    (the default) when differentiating.

    Parameters
    ----------
    params : SmaParameters, optional
        Defaults to ``SmaParameters()``.
    smoothing : float, optional
        Blend width in W/m, > 0 (heating at 0.85 A is ≈ 14 W/m, passive cooling a few W/m).
    """
    params = SmaParameters() if params is None else params
    smoothing = check_range("smoothing", smoothing, 0.0, 1e3, lo_open=True)
    branch, voltage, spring, n_sub, _, _ = _structure(params)
    p = params.physics_values()
    ops = ph.CASADI_OPS
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")

    def f(xx: Any, uu: Any) -> Any:
        r = ph.rhs(ops, p, xx[0], xx[1], uu, branch=branch, voltage=voltage, spring=spring,
                   smoothing=smoothing)
        return ca.vertcat(r["dT"], r["dxi"])

    h = params.dt / n_sub
    xk = x
    for _ in range(n_sub):
        k1 = f(xk, u)
        k2 = f(xk + 0.5 * h * k1, u)
        k3 = f(xk + 0.5 * h * k2, u)
        k4 = f(xk + h * k3, u)
        xk = xk + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    sigma, _ = ph.stress_of(ops, p, x[1], spring=spring)
    pos = 1e3 * ph.contraction(ops, p, x[1], sigma)
    return PlantModel(
        step=ca.Function("sma_step", [x, u], [xk], ["x", "u"], ["x_next"]),
        output=ca.Function("sma_position", [x], [pos], ["x"], ["position"]),
        ode=ca.Function("sma_ode", [x, u], [f(x, u)], ["x", "u"], ["xdot"]),
        x0=np.array([params.start_temperature, params.initial_martensite]),
        dt=params.dt,
        n_substeps=n_sub,
        smoothing=smoothing,
    )
