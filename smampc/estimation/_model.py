"""The wire's physics as a discrete-time predictor with symbolic lot parameters.

One control period of the thermal–phase system of :mod:`smampc.plant.physics` (the same
right-hand side the simulator integrates — never a second copy of the physics), written in
CasADi symbols with

* state ``x = [T (°C), ξ (–)]``, input ``u`` (current, A) held over the period;
* lot parameters ``θ = [h_scale (–), shift (K), T_amb (°C)]`` left symbolic: ``h_scale``
  multiplies the convection, ``shift`` moves all four transformation temperatures
  (As, Af, Ms, Mf) together, ``T_amb`` is the ambient. Every other number is the *nominal*
  wire's (``SmaParameters()`` defaults, the datasheet values), never the simulator's;
* the heating/cooling branch chosen smoothly, ``w = ½(1 + tanh(q / smoothing))`` of the net
  non-latent heat flow ``q`` (W/m), so that the map is differentiable;
* the memoryless (Duhem) kinetics of the physics module: the predictor carries no
  reversal-point stack. Over a 5-s prediction the estimator re-anchors ξ on the measurement
  every sample, so the branch scaling of a turning-point model changes the prediction only
  inside a minor loop that the horizon itself closes.

The functions are built once per (substeps, smoothing) and cached; :func:`compiled` turns a
function into C (CasADi's code generator, the system C compiler, ``casadi.external``) when a
compiler is present and keeps the CasADi virtual machine otherwise.
"""

from __future__ import annotations

import functools
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from smampc.plant import physics as ph
from smampc.plant._parameters import SmaParameters

__all__ = [
    "LOT_NAMES",
    "NOMINAL_LOT",
    "WireModel",
    "compiled",
    "compiler_available",
    "lot_vector",
    "wire_model",
]

FloatArray = NDArray[np.float64]

#: Names of the lot parameters θ, in order.
LOT_NAMES: tuple[str, ...] = ("h_scale", "shift", "t_amb")
#: The nominal lot: datasheet wire in still air at 25 °C.
NOMINAL_LOT: tuple[float, float, float] = (1.0, 0.0, 25.0)


def _named(theta: Any) -> dict[str, Any]:
    """The physics numbers of the nominal wire with the lot parameters ``theta`` put in."""
    p: dict[str, Any] = dict(SmaParameters().physics_values())
    p["h_scale"] = theta[0]
    for key in ("a_s", "a_f", "m_s", "m_f"):
        p[key] = p[key] + theta[1]
    p["t_amb"] = theta[2]
    return p


def _ode(p: dict[str, Any], x: Any, u: Any, smoothing: float) -> Any:
    r = ph.rhs(ph.CASADI_OPS, p, x[0], x[1], u, branch="logistic", voltage=False,
               spring=False, smoothing=smoothing)
    return ca.vertcat(r["dT"], r["dxi"])


def _position_mm(p: dict[str, Any], xi: Any) -> Any:
    sigma, _ = ph.stress_of(ph.CASADI_OPS, p, xi, spring=False)
    return 1e3 * ph.contraction(ph.CASADI_OPS, p, xi, sigma)


@dataclass(frozen=True)
class WireModel:
    """CasADi functions of the discrete-time wire model (see the module docstring).

    Attributes
    ----------
    step : casadi.Function
        ``(x[2], u, θ[3]) → x_next[2]``.
    step_jac : casadi.Function
        ``(x, u, θ) → (x_next[2], A[2×2] = ∂F/∂x, B[2] = ∂F/∂u, pos_next (mm),
        C_next[1×2] = ∂pos/∂x at x_next)``: one EKF prediction or one sensitivity stage.
    output : casadi.Function
        ``(x, θ) → (pos (mm), C[1×2])``.
    rollout : casadi.Function
        ``(x0[2], u[1×N], θ) → (pos[1×N], T[1×N])``: N periods (positions and temperatures
        after each).
    rollout_jac : casadi.Function
        ``(x0, u[1×N], θ) → (x[2×N], A[4×N], B[2×N], pos[1×N], C[2×N])``: the trajectory
        and every stage's linearisation (A column-major).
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
        Branch blend width, W/m.
    """

    step: ca.Function
    step_jac: ca.Function
    output: ca.Function
    rollout: ca.Function
    rollout_jac: ca.Function
    steady: ca.Function
    hold: ca.Function
    xi_of_position: ca.Function
    horizon: int
    dt: float
    n_substeps: int
    smoothing: float


@functools.lru_cache(maxsize=8)
def wire_model(horizon: int = 50, *, dt: float = 0.1, n_substeps: int = 5,
               smoothing: float = 0.01, compile_c: bool = False) -> WireModel:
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
        Width of the heating/cooling blend, W/m (heating at 0.85 A is ≈ 14 W/m).
    compile_c : bool
        Compile the per-sample functions to C (:func:`compiled`) when a compiler exists.
    """
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")
    th = ca.SX.sym("theta", 3)
    p = _named([th[0], th[1], th[2]])
    h = dt / n_substeps
    xk = x
    for _ in range(n_substeps):
        k1 = _ode(p, xk, u, smoothing)
        k2 = _ode(p, xk + 0.5 * h * k1, u, smoothing)
        k3 = _ode(p, xk + 0.5 * h * k2, u, smoothing)
        k4 = _ode(p, xk + h * k3, u, smoothing)
        xk = xk + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    pos = _position_mm(p, x[1])
    output = ca.Function("wire_output", [x, th], [pos, ca.jacobian(pos, x)],
                         ["x", "theta"], ["pos", "C"])
    pos_next, c_next = output(xk, th)  # ∂pos/∂x evaluated at x_next
    step = ca.Function("wire_step", [x, u, th], [xk], ["x", "u", "theta"], ["x_next"])
    a_mat = ca.jacobian(xk, x)
    b_vec = ca.jacobian(xk, u)
    step_jac = ca.Function(
        "wire_step_jac", [x, u, th],
        [xk, ca.reshape(a_mat, 4, 1), b_vec, pos_next, ca.reshape(c_next, 2, 1)],
        ["x", "u", "theta"], ["x_next", "A", "B", "pos_next", "C_next"],
    )

    # rollouts: mapaccum over N periods, the state carried
    stage = ca.Function("wire_stage", [x, u, th], [xk, pos_next, xk[0]])
    acc = stage.mapaccum("wire_acc", horizon, [0], [0])
    x0m = ca.MX.sym("x0", 2)
    um = ca.MX.sym("u", 1, horizon)
    thm = ca.MX.sym("theta", 3)
    _, ps, ts = acc(x0m, um, ca.repmat(thm, 1, horizon))
    rollout = ca.Function("wire_rollout", [x0m, um, thm], [ps, ts],
                          ["x0", "u", "theta"], ["pos", "T"])
    jac_acc = step_jac.mapaccum("wire_jac_acc", horizon, [0], [0])
    xs2, am, bm, pm, cm = jac_acc(x0m, um, ca.repmat(thm, 1, horizon))
    rollout_jac = ca.Function("wire_rollout_jac", [x0m, um, thm], [xs2, am, bm, pm, cm],
                              ["x0", "u", "theta"], ["x", "A", "B", "pos", "C"])

    # steady temperature at (ξ, u): Newton on q(T) = I² R'(ξ) − loss(T) from a warm guess
    xi_s = ca.SX.sym("xi")
    t_s = ca.SX.sym("T")
    rprime = (p["rho_a"] * (1.0 - xi_s) + p["rho_m"] * xi_s) / p["area"]
    qf = ca.Function("q", [t_s, xi_s, u, th],
                     [u * u * rprime - ph.loss_per_length(ph.CASADI_OPS, p, t_s)])
    dqf = ca.Function("dq", [t_s, xi_s, u, th], [ca.jacobian(qf(t_s, xi_s, u, th), t_s)])
    tt = th[2] + 20.0
    for _ in range(30):
        tt = tt - qf(tt, xi_s, u, th) / dqf(tt, xi_s, u, th)
    steady = ca.Function("wire_steady", [xi_s, u, th], [tt], ["xi", "u", "theta"], ["T"])
    rp_x = (p["rho_a"] * (1.0 - x[1]) + p["rho_m"] * x[1]) / p["area"]
    loss_x = ph.loss_per_length(ph.CASADI_OPS, p, x[0])
    hold = ca.Function("wire_hold", [x, th], [ca.sqrt(ca.fmax(loss_x, 0.0) / rp_x)],
                       ["x", "theta"], ["current"])
    pos_s = ca.SX.sym("pos")
    p0 = _position_mm(p, 0.0)
    p1 = _position_mm(p, 1.0)
    xi_of_position = ca.Function("wire_xi", [pos_s, th], [(pos_s - p1) / (p0 - p1)],
                                 ["pos", "theta"], ["xi"])
    if compile_c:
        step_jac = compiled(step_jac)
        rollout = compiled(rollout)
        rollout_jac = compiled(rollout_jac)
    return WireModel(step=step, step_jac=step_jac, output=output, rollout=rollout,
                     rollout_jac=rollout_jac, steady=steady, hold=hold,
                     xi_of_position=xi_of_position,
                     horizon=int(horizon), dt=float(dt), n_substeps=int(n_substeps),
                     smoothing=float(smoothing))


def compiler_available() -> bool:
    """Whether a C compiler (``$CC``, else ``cc``/``gcc``) is on the path."""
    return _compiler() is not None


def _compiler() -> str | None:
    for name in (os.environ.get("CC", ""), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return name
    return None


def compiled(fn: ca.Function, *, flags: tuple[str, ...] = ("-O1",)) -> ca.Function:
    """``fn`` compiled to a shared library and loaded (``casadi.external``), or ``fn`` itself.

    The C source comes from CasADi's code generator; it is compiled with the system compiler
    in a temporary directory that is removed once the library is loaded. Without a compiler
    (or if compiling fails) the CasADi virtual-machine function is returned unchanged — the
    two give the same numbers up to rounding (the generated C evaluates the same operations).
    """
    cc = _compiler()
    if cc is None:
        return fn
    tmp = tempfile.mkdtemp(prefix="smampc_pmpc_")
    try:
        name = fn.name()
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        gen.add(fn)
        src = gen.generate(tmp + os.sep)
        lib = os.path.join(tmp, f"{name}.so")
        subprocess.run([cc, *flags, "-shared", "-fPIC", "-o", lib, src], check=True,
                       capture_output=True, timeout=300)
        out = ca.external(name, lib)
    except (OSError, subprocess.SubprocessError, RuntimeError):
        return fn
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def lot_vector(theta: Any) -> FloatArray:
    """θ as a float array of shape (3,), checked finite."""
    t = np.asarray(theta, dtype=float).ravel()
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise ValueError(f"theta={theta!r} must be 3 finite numbers {LOT_NAMES}")
    return t
