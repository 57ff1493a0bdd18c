"""The wire's physics as a discrete-time predictor with symbolic lot parameters.

One control period of the thermal–phase system of :mod:`smampc.plant.physics` (the same
right-hand side, heat flows and reversal memory the simulator integrates — never a second
copy of the physics), written in CasADi symbols with

* continuous state ``x = [T (°C), ξ (–)]``, input ``u`` (current, A) held over the period;
* the wire's **reversal memory** ``m`` (:class:`~smampc.plant.physics.ReversalMemory` in
  its flat layout ``[direction, depth, θ_A0, θ_M0, ξ0, s0, θ_A1, …]``, ``2 + 4 ·
  memory_depth`` numbers) as a *discrete* state: at the start of each period it is advanced
  once from the sign of the net non-latent heat flow at ``(x, u)``
  (:func:`~smampc.plant.physics.memory_update`), then held while the period is integrated
  with the branch it selects (:func:`~smampc.plant.physics.memory_slope`) — exactly the
  simulator's hold-interval rule, so a predicted minor loop closes at its reversal point and
  the dead band after a reversal (a small cut of the current does not extend the wire) is in
  the prediction;
* lot parameters ``θ = [h_scale (–), shift (K), T_amb (°C)]`` left symbolic: ``h_scale``
  multiplies the convection, ``shift`` moves all four transformation temperatures
  (As, Af, Ms, Mf) together, ``T_amb`` is the ambient. Every other number is the *nominal*
  wire's (``SmaParameters()`` defaults, the datasheet values), never the simulator's.

Why the memory is a discrete state and not smoothed: its pushes and pops are decisions
(which branch, which loop closes), not smooth functions. The linearisations ``A = ∂F/∂x``,
``B = ∂F/∂u`` (EKF, Gauss–Newton) and ``∂F/∂θ`` (grey-box fit) are taken with the period's
updated memory held fixed — the derivative of the branch the trajectory is on; a change of
branch that a different current would cause is found by evaluating that current (the
controller's candidate plans, the fit's residual), not by the derivative. The Duhem form
(``hysteresis="duhem"``: the branch blended by ``½(1 + tanh(q / smoothing))``, the memory
carried unchanged) is kept to measure what the memory changes.

The functions are built once per argument set and cached; :func:`compiled` turns a function
into C (CasADi's code generator, the system C compiler, ``casadi.external``) when a compiler
is present and keeps the CasADi virtual machine otherwise.
"""

from __future__ import annotations

import functools
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from smampc._lib.cache import find_c_compiler, load_compiled
from smampc.plant import SmaParameters
from smampc.plant import physics as ph

__all__ = [
    "HYSTERESIS",
    "LOT_NAMES",
    "NOMINAL_LOT",
    "WireModel",
    "compiled",
    "compiler_available",
    "empty_memory",
    "lot_vector",
    "memory_size",
    "wire_model",
]

FloatArray = NDArray[np.float64]

#: Names of the lot parameters θ, in order.
LOT_NAMES: tuple[str, ...] = ("h_scale", "shift", "t_amb")
#: The nominal lot: datasheet wire in still air at 25 °C.
NOMINAL_LOT: tuple[float, float, float] = (1.0, 0.0, 25.0)
#: Kinetics the predictor can use.
HYSTERESIS: tuple[str, ...] = ("memory", "duhem")


def _named(theta: Any) -> dict[str, Any]:
    """The physics numbers of the nominal wire with the lot parameters ``theta`` put in."""
    p: dict[str, Any] = dict(SmaParameters().physics_values())
    p["h_scale"] = theta[0]
    for key in ("a_s", "a_f", "m_s", "m_f"):
        p[key] = p[key] + theta[1]
    p["t_amb"] = theta[2]
    return p


def _ode(p: dict[str, Any], x: Any, u: Any, smoothing: float,
         memory: ph.ReversalMemory | None) -> Any:
    r = ph.rhs(ph.CASADI_OPS, p, x[0], x[1], u, branch="logistic", voltage=False,
               spring=False, smoothing=None if memory is not None else smoothing,
               memory=memory)
    return ca.vertcat(r["dT"], r["dxi"])


def _position_mm(p: dict[str, Any], xi: Any) -> Any:
    sigma, _ = ph.stress_of(ph.CASADI_OPS, p, xi, spring=False)
    return 1e3 * ph.contraction(ph.CASADI_OPS, p, xi, sigma)


def memory_size(memory_depth: int) -> int:
    """Length of the flat memory vector, ``2 + 4 · memory_depth``.

    Parameters
    ----------
    memory_depth : int
        Reversal points the memory holds.

    Returns
    -------
    int
        Length of the flat memory vector.
    """
    return 2 + len(ph.REVERSAL_FIELDS) * int(memory_depth)


def empty_memory(memory_depth: int) -> FloatArray:
    """The memory of a wire brought to its state by heating from martensite: no reversal
    stored, on the heating branch (the simulator's reset memory).

    Parameters
    ----------
    memory_depth : int
        Reversal points the memory holds.

    Returns
    -------
    ndarray, shape (memory_size(memory_depth),)
        The flat empty memory.
    """
    return np.asarray(ph.ReversalMemory.empty(int(memory_depth)).flat(), dtype=float)


@dataclass(frozen=True)
class WireModel:
    """CasADi functions of the discrete-time wire model (see the module docstring).

    ``m`` is the flat reversal memory (``memory_size`` numbers); every function that
    advances a period returns the advanced memory, and derivatives hold it fixed.

    Attributes
    ----------
    step : casadi.Function
        ``(x[2], m, u, θ[3]) → (x_next[2], m_next)``.
    advance : casadi.Function
        ``(x, m, u, θ) → m_next``: the memory advanced at the period's start.
    period : casadi.Function
        ``(x, m_next, u, θ) → x_next``: the period integrated with the advanced memory
        held (differentiate this one to hold the memory fixed).
    step_jac : casadi.Function
        ``(x, m, u, θ) → (x_next[2], m_next, A[2×2] = ∂F/∂x, B[2] = ∂F/∂u, pos_next (mm),
        C_next[1×2] = ∂pos/∂x at x_next)``: one EKF prediction or one sensitivity stage.
    output : casadi.Function
        ``(x, θ) → (pos (mm), C[1×2])``.
    rollout : casadi.Function
        ``(x0[2], m0, u[1×N], θ) → (pos[1×N], T[1×N])``: N periods (positions and
        temperatures after each).
    rollout_jac : casadi.Function
        ``(x0, m0, u[1×N], θ) → (x[2×N], A[4×N], B[2×N], pos[1×N], C[2×N])``: the
        trajectory and every stage's linearisation (A column-major).
    rollout_sens : casadi.Function
        ``(x0, m0, u[1×N], θ) → (T[1×N], pos[1×N], J_pos[N×N], J_T[N×N])``: the
        trajectory and its sensitivities ``∂pos(t+j+1)/∂u(t+i)``, ``∂T(t+j+1)/∂u(t+i)``
        (lower triangular) by forward recursion over the stage linearisations.
    steady : casadi.Function
        ``(ξ, u, θ) → T`` with zero net heat flow (Newton, 30 iterations): the temperature
        the held current ``u`` keeps at phase ``ξ``.
    hold : casadi.Function
        ``(x, θ) → I`` (A): the current whose Joule heat balances the loss at x (q = 0).
    xi_of_position : casadi.Function
        ``(pos (mm), θ) → ξ`` (the contraction is affine in ξ for a dead weight).
    horizon : int
        N.
    dt : float
        Period, s.
    n_substeps : int
        RK4 steps per period.
    smoothing : float
        Branch blend width of the Duhem form, W/m.
    hysteresis : {"memory", "duhem"}
    memory_depth : int
        Reversal points the memory keeps.
    reversal_heat_flow : float
        Dead zone of the memory's direction, W/m.
    hold_newton : casadi.Function
        ``(T, ξ, u, θ) → T − q/q'``: one Newton step of :attr:`steady` (which is 30 of
        them from ``T_amb + 20``).
    compiled : bool
        Whether the per-sample functions are compiled (``compile_c`` and a compiler).
    """

    step: ca.Function
    advance: ca.Function
    period: ca.Function
    step_jac: ca.Function
    output: ca.Function
    rollout: ca.Function
    rollout_jac: ca.Function
    rollout_sens: ca.Function
    steady: ca.Function
    hold: ca.Function
    xi_of_position: ca.Function
    horizon: int
    dt: float
    n_substeps: int
    smoothing: float
    hysteresis: str
    memory_depth: int
    reversal_heat_flow: float = 0.0
    compiled: bool = False
    hold_newton: ca.Function | None = None

    def symbolic(self) -> WireModel:
        """The same model with every function a CasADi graph (never a compiled library):
        the one to compose into larger graphs and to generate C from.

        Returns
        -------
        WireModel
            :func:`wire_model` with the same arguments and ``compile_c=False``.
        """
        if not self.compiled:
            return self
        return wire_model(self.horizon, dt=self.dt, n_substeps=self.n_substeps,
                          smoothing=self.smoothing, compile_c=False,
                          hysteresis=self.hysteresis, memory_depth=self.memory_depth,
                          reversal_heat_flow=self.reversal_heat_flow)

    @property
    def memory_size(self) -> int:
        """Length of the flat memory vector."""
        return memory_size(self.memory_depth)

    def empty_memory(self) -> FloatArray:
        """See :func:`empty_memory`."""
        return empty_memory(self.memory_depth)


@functools.lru_cache(maxsize=16)
def wire_model(horizon: int = 50, *, dt: float = 0.1, n_substeps: int = 5,
               smoothing: float = 0.01, compile_c: bool = False,
               hysteresis: str = "memory", memory_depth: int = 8,
               reversal_heat_flow: float = 0.0) -> WireModel:
    """The predictor's CasADi functions (cached per argument set).

    Parameters
    ----------
    horizon : int
        Prediction length N of :attr:`WireModel.rollout`, samples.
    dt : float
        Control period, s.
    n_substeps : int
        RK4 steps per period (5 × 20 ms by default; the simulator takes 5-ms steps: a
        grey-box fit with 20 steps per period gave the same parameters to four digits).
    smoothing : float
        Width of the heating/cooling blend of the Duhem form, W/m (heating at 0.85 A is
        ≈ 14 W/m); unused with the memory.
    compile_c : bool
        Compile the per-sample functions to C (:func:`compiled`) when a compiler exists.
    hysteresis : {"memory", "duhem"}
        Kinetics: the turning-point model with return-point memory (default, as the
        simulator's default wire) or the bare Duhem form.
    memory_depth : int
        Reversal points kept (the nominal wire's 8), 2 … 64.
    reversal_heat_flow : float
        Dead zone of the direction, W/m (≥ 0): a heat flow ``|q|`` at or below it keeps the
        memory's direction (0: the simulator's rule, the sign of q). For a model driven by an
        *estimate*: the EKF's temperature jitters about the hold balance (q ≈ 0), and each
        sign change would store a spurious reversal pair whose scaled branch is a dead band
        the wire does not have (measured: the model then lagged the wire's first heating
        move). 0.05 W/m is ≈ 1 K of temperature error or ≈ 4 mA at the hold current.
    """
    if hysteresis not in HYSTERESIS:
        raise ValueError(f"hysteresis={hysteresis!r} is not one of {HYSTERESIS}")
    if not 2 <= int(memory_depth) <= 64:
        raise ValueError(f"memory_depth={memory_depth!r} is outside the allowed range [2, 64]")
    depth = int(memory_depth)
    q_tol = float(reversal_heat_flow)
    if not (q_tol >= 0.0 and np.isfinite(q_tol)):
        raise ValueError(f"reversal_heat_flow={reversal_heat_flow!r} is outside the allowed "
                         "range [0, inf)")
    nm = memory_size(depth)
    ops = ph.CASADI_OPS
    x = ca.SX.sym("x", 2)
    m = ca.SX.sym("m", nm)
    m_fix = ca.SX.sym("m_fix", nm)
    u = ca.SX.sym("u")
    th = ca.SX.sym("theta", 3)
    p = _named([th[0], th[1], th[2]])
    with_memory = hysteresis == "memory"
    # the memory advanced once at the period's start, from the heat flow's sign (the
    # simulator's rule), then held: the period is integrated with m_fix
    if with_memory:
        fl = ph.heat_flows(ops, p, x[0], x[1], u, voltage=False, spring=False)
        mem_next = ph.memory_update(ops, p, ph.ReversalMemory.from_flat(m, depth),
                                    fl["theta_a"], fl["theta_m"], x[1],
                                    ca.if_else(ca.fabs(fl["q"]) > q_tol, fl["q"], 0.0),
                                    branch="logistic")
        m_next = ca.vertcat(*mem_next.flat())
        memo: ph.ReversalMemory | None = ph.ReversalMemory.from_flat(m_fix, depth)
    else:
        m_next = m
        memo = None
    h = dt / n_substeps
    xk = x
    for _ in range(n_substeps):
        k1 = _ode(p, xk, u, smoothing, memo)
        k2 = _ode(p, xk + 0.5 * h * k1, u, smoothing, memo)
        k3 = _ode(p, xk + 0.5 * h * k2, u, smoothing, memo)
        k4 = _ode(p, xk + h * k3, u, smoothing, memo)
        xk = xk + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    pos = _position_mm(p, x[1])
    output = ca.Function("wire_output", [x, th], [pos, ca.jacobian(pos, x)],
                         ["x", "theta"], ["pos", "C"])
    pos_next, c_next = output(xk, th)  # ∂pos/∂x evaluated at x_next
    a_mat = ca.jacobian(xk, x)
    b_vec = ca.jacobian(xk, u)
    # the period with its memory given (derivatives hold it fixed), then the memory put in
    period = ca.Function(
        "wire_period", [x, m_fix, u, th],
        [xk, ca.reshape(a_mat, 4, 1), b_vec, pos_next, ca.reshape(c_next, 2, 1)])
    xn, an, bn, pn, cn = period(x, m_next, u, th)
    step = ca.Function("wire_step", [x, m, u, th], [xn, m_next],
                       ["x", "m", "u", "theta"], ["x_next", "m_next"])
    advance = ca.Function("wire_advance", [x, m, u, th], [m_next],
                          ["x", "m", "u", "theta"], ["m_next"])
    period_x = ca.Function("wire_period_x", [x, m_fix, u, th], [xk],
                           ["x", "m_next", "u", "theta"], ["x_next"])
    step_jac = ca.Function(
        "wire_step_jac", [x, m, u, th], [xn, m_next, an, bn, pn, cn],
        ["x", "m", "u", "theta"], ["x_next", "m_next", "A", "B", "pos_next", "C_next"],
    )

    # rollouts: mapaccum over N periods, the state and the memory carried
    stage = ca.Function("wire_stage", [x, m, u, th], [xn, m_next, pn, xn[0]])
    acc = stage.mapaccum("wire_acc", horizon, [0, 1], [0, 1])
    x0m = ca.MX.sym("x0", 2)
    m0m = ca.MX.sym("m0", nm)
    um = ca.MX.sym("u", 1, horizon)
    thm = ca.MX.sym("theta", 3)
    _, _, ps, ts = acc(x0m, m0m, um, ca.repmat(thm, 1, horizon))
    rollout = ca.Function("wire_rollout", [x0m, m0m, um, thm], [ps, ts],
                          ["x0", "m0", "u", "theta"], ["pos", "T"])
    jac_acc = step_jac.mapaccum("wire_jac_acc", horizon, [0, 1], [0, 1])
    xs2, _, am, bm, pm, cm = jac_acc(x0m, m0m, um, ca.repmat(thm, 1, horizon))
    rollout_jac = ca.Function("wire_rollout_jac", [x0m, m0m, um, thm], [xs2, am, bm, pm, cm],
                              ["x0", "m0", "u", "theta"], ["x", "A", "B", "pos", "C"])
    # the N × N sensitivities by forward recursion over the stage linearisations:
    # S_j = ∂x_{j+1}/∂u (2 × N): S_j = A_j S_{j−1}, then column j = B_j;
    # J_pos[j] = C_j S_j, J_T[j] = S_j[0]
    a_s = ca.SX.sym("A", 4, horizon)
    b_s = ca.SX.sym("B", 2, horizon)
    c_s = ca.SX.sym("C", 2, horizon)
    sens = ca.SX(2, horizon)
    rows_p, rows_t = [], []
    for j in range(horizon):
        sens = ca.mtimes(ca.reshape(a_s[:, j], 2, 2), sens)
        sens[:, j] = b_s[:, j]
        rows_p.append(ca.mtimes(c_s[:, j].T, sens))
        rows_t.append(sens[0, :])
    sens_fn = ca.Function("wire_sens", [a_s, b_s, c_s],
                          [ca.densify(ca.vertcat(*rows_p)), ca.densify(ca.vertcat(*rows_t))])
    j_pos, j_t = sens_fn(am, bm, cm)
    rollout_sens = ca.Function("wire_rollout_sens", [x0m, m0m, um, thm],
                               [xs2[0, :], pm, j_pos, j_t],
                               ["x0", "m0", "u", "theta"], ["T", "pos", "J_pos", "J_T"])

    # steady temperature at (ξ, u): Newton on q(T) = I² R'(ξ) − loss(T) from a warm guess
    xi_s = ca.SX.sym("xi")
    t_s = ca.SX.sym("T")
    rprime = (p["rho_a"] * (1.0 - xi_s) + p["rho_m"] * xi_s) / p["area"]
    qf = ca.Function("q", [t_s, xi_s, u, th],
                     [u * u * rprime - ph.loss_per_length(ops, p, t_s)])
    dqf = ca.Function("dq", [t_s, xi_s, u, th], [ca.jacobian(qf(t_s, xi_s, u, th), t_s)])
    hold_newton = ca.Function("wire_hold_newton", [t_s, xi_s, u, th],
                              [t_s - qf(t_s, xi_s, u, th) / dqf(t_s, xi_s, u, th)],
                              ["T", "xi", "u", "theta"], ["T_next"])
    tt = th[2] + 20.0
    for _ in range(30):
        tt = hold_newton(tt, xi_s, u, th)
    steady = ca.Function("wire_steady", [xi_s, u, th], [tt], ["xi", "u", "theta"], ["T"])
    rp_x = (p["rho_a"] * (1.0 - x[1]) + p["rho_m"] * x[1]) / p["area"]
    loss_x = ph.loss_per_length(ops, p, x[0])
    hold = ca.Function("wire_hold", [x, th], [ca.sqrt(ca.fmax(loss_x, 0.0) / rp_x)],
                       ["x", "theta"], ["current"])
    pos_s = ca.SX.sym("pos")
    p0 = _position_mm(p, 0.0)
    p1 = _position_mm(p, 1.0)
    xi_of_position = ca.Function("wire_xi", [pos_s, th], [(pos_s - p1) / (p0 - p1)],
                                 ["pos", "theta"], ["xi"])
    is_compiled = False
    if compile_c and compiler_available():
        step_jac = compiled(step_jac)
        rollout = compiled(rollout)
        rollout_jac = compiled(rollout_jac)
        rollout_sens = compiled(rollout_sens)
        is_compiled = True
    return WireModel(step=step, advance=advance, period=period_x, step_jac=step_jac,
                     output=output, rollout=rollout, rollout_jac=rollout_jac,
                     rollout_sens=rollout_sens,
                     steady=steady, hold=hold, hold_newton=hold_newton,
                     xi_of_position=xi_of_position,
                     horizon=int(horizon), dt=float(dt), n_substeps=int(n_substeps),
                     smoothing=float(smoothing), hysteresis=hysteresis,
                     memory_depth=depth, reversal_heat_flow=q_tol, compiled=is_compiled)


def compiler_available() -> bool:
    """Whether a C compiler (``$CC``, else ``cc``/``gcc``) is on the path."""
    return _compiler() is not None


_compiler = find_c_compiler


def compiled(fn: ca.Function, *, flags: tuple[str, ...] = ("-O1",)) -> ca.Function:
    """``fn`` compiled to a shared library and loaded (``casadi.external``), or ``fn`` itself.

    The C source comes from CasADi's code generator and is compiled once per source into the
    user's cache (:func:`smampc._lib.cache.shared_library`, subdirectory ``pmpc-functions``:
    ``$SMAMPC_CACHE_DIR`` or the platform's cache): a later call with the same function — in
    this process or another — loads the library instead of compiling again (the predictor's
    functions take tens of seconds of CPU to compile). A cached file that does not load is
    compiled again. Without a compiler, or if compiling fails, the CasADi virtual-machine
    function is returned — the compiled and the virtual-machine functions give the same
    numbers up to rounding (the generated C evaluates the same operations).

    Parameters
    ----------
    fn : casadi.Function
        The function to compile.
    flags : tuple of str, optional
        Compiler flags.

    Returns
    -------
    casadi.Function
        The compiled function, or ``fn`` when no compiler is available or compiling failed.
    """
    if _compiler() is None:
        return fn
    name = fn.name()
    with tempfile.TemporaryDirectory(prefix="smampc_pmpc_cg_") as tmp:
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        gen.add(fn)
        source = Path(gen.generate(tmp + os.sep)).read_text()
    out = load_compiled(source, [name], stem=name, subdir="pmpc-functions", flags=flags)
    return fn if out is None else out[0]


def lot_vector(theta: Any) -> FloatArray:
    """θ as a float array of shape (3,), checked finite.

    Parameters
    ----------
    theta : array_like, shape (3,)
        Lot parameters in the order of :data:`LOT_NAMES`.

    Returns
    -------
    ndarray, shape (3,)

    Raises
    ------
    ValueError
        If ``theta`` is not three finite numbers.
    """
    t = np.asarray(theta, dtype=float).ravel()
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise ValueError(f"theta={theta!r} must be 3 finite numbers {LOT_NAMES}")
    return t
