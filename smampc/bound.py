"""The tracking bound: the best open-loop current with full preview found (issue 5, item 4).

For a reference ``r(t)`` and a wire starting from a known state, the bound is the RMSE of the
best current trajectory *found* for a controller with full knowledge of the future reference,
a perfect model and the same drive limits ``0 ≤ I ≤ I_max`` — searched offline by IPOPT
(``casadi.nlpsol("ipopt")``) on :func:`smampc.plant.casadi_model`, the simulator's own RK4
with the heating/cooling switch smoothed for the gradient solver.

It is an **upper estimate** of the physical limit, not a proof that no controller can do
better: a local optimum of a non-convex problem, with the current held over ``block``
samples, the smoothed model at its own step and a temperature ceiling below the plant's
cut-off (``guard_hysteresis``), and — when the optimum re-simulates worse than its warm
start — the warm start itself (``source = "warm_start"``: then the best controller's RMSE by
construction). A review found open-loop currents 26–47 % below the suite's bounds on the sines
(block 1, the plant's own step, several starts). Ratios of controller RMSE to it are lower
estimates of the distance to the limit.

Formulation (multiple shooting over the whole run, ``N`` samples of ``Ts``)::

    min_{u, x}  (1/M) Σ_{k ∈ W} (p(x_k) − r(t_k))²  +  ρ Σ_k (u_(b(k)) − u_(b(k−1)))²
    s.t.        x_(k+1) = F(x_k, u_(b(k))),   x_0 = the common initial state,
                0 ≤ u_j ≤ I_max,              40 °C ≤ T_k ≤ t_cutoff − guard_hysteresis,
                0 ≤ ξ_k ≤ 1

with ``F`` the smoothed one-interval model, ``p`` its contraction (mm), ``W`` the metric
window (sines: after the first period) and the current piecewise constant over blocks of
``block`` samples (``b(k) = k // block``). ``ρ`` is a tiny regularisation of the moves that
only fixes the current where the position does not depend on it (in the dead band).
Temperature is scaled by 1/100 inside the solver.

The bound reported is **not** the solver's objective: the optimal current is re-simulated on
the true plant (:class:`smampc.plant.SmaActuator`, unsmoothed switching, guard, sensor) and
scored with :func:`smampc.metrics.compute_metrics` over the same window as the controllers.
The solver's own RMSE is kept (``model_rmse_mm``) to show the smoothing error is small; if
the re-simulated warm start is better than the re-simulated optimum (the smoothing error
exceeded the optimiser's improvement) the warm start is reported, with ``source``. The
warm start is a given current trajectory (the suite uses the best controller's applied
current, whose re-simulated RMSE the solution must then beat) propagated through the model.
A solver failure is reported in :attr:`BoundResult.status` / ``success``, never hidden.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, cast

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._validation import check_array, check_int, check_range
from smampc.metrics import compute_metrics
from smampc.plant import SmaActuator, SmaParameters, casadi_model
from smampc.sim import Reference, SimResult

__all__ = ["BoundResult", "BoundSettings", "tracking_bound"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class BoundSettings:
    """Settings of :func:`tracking_bound` (frozen, validated).

    Parameters
    ----------
    block : int
        Samples per piecewise-constant current block (1 = a free current every Ts).
    smoothing : float
        Branch-blend width of :func:`smampc.plant.casadi_model`, W/m (> 0). 0.01 W/m
        (≈ 0.1 % of the heating power at 0.85 A) keeps the smoothed model within a few µm of
        the plant along the optimum (measured: 3.849 vs 3.856 µm RMSE on the quick 80 s sine;
        0.05 W/m left 6–7 µm of smoothing error, which IPOPT exploited).
    move_weight : float
        ρ, regularisation of block-to-block current moves, mm²/A² (≥ 0, tiny).
    max_iter : int
        IPOPT iteration limit.
    tol : float
        IPOPT tolerance.
    t_min : float
        Lower temperature bound in the solver, °C (keeps it away from nonsense states).
    print_level : int
        IPOPT print level (0 = silent).
    acceptable_tol : float
        IPOPT's "acceptable" tolerance and objective-change tolerance (5 iterations).
    max_substep : float or None
        RK4 step of the *optimisation* model, s (``None``: the plant's own, 5 ms). 20 ms
        (5 steps per Ts) makes each IPOPT iteration ≈ 4× cheaper; the re-simulation always
        uses the true plant, and ``model_rmse_mm`` shows the resulting mismatch.
    hessian : {"exact", "limited-memory"}
        IPOPT's Hessian: L-BFGS (default; its solutions re-simulate closely on the true
        plant) or exact (fewer iterations, but exploits the smoothing more).
    """

    block: int = 1
    smoothing: float = 0.01
    move_weight: float = 1e-4
    max_iter: int = 600
    tol: float = 1e-8
    t_min: float = 20.0
    print_level: int = 0
    hessian: str = "limited-memory"
    max_substep: float | None = 0.02
    acceptable_tol: float = 1e-4

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        put("block", check_int("block", self.block, 1, 10**4))
        put("smoothing", check_range("smoothing", self.smoothing, 0.0, 1e3, lo_open=True))
        put("move_weight", check_range("move_weight", self.move_weight, 0.0, 1e3))
        put("max_iter", check_int("max_iter", self.max_iter, 1, 10**5))
        put("tol", check_range("tol", self.tol, 0.0, 1.0, lo_open=True))
        put("t_min", check_range("t_min", self.t_min, -60.0, 300.0))
        put("acceptable_tol", check_range("acceptable_tol", self.acceptable_tol, 0.0, 1.0,
                                          lo_open=True))
        put("print_level", check_int("print_level", self.print_level, 0, 12))
        if self.max_substep is not None:
            put("max_substep", check_range("max_substep", self.max_substep, 0.0, 60.0,
                                           lo_open=True))
        if self.hessian not in ("exact", "limited-memory"):
            raise ValueError(f"hessian={self.hessian!r} is not one of 'exact', 'limited-memory'")


@dataclass(frozen=True, eq=False)
class BoundResult:
    """Outcome of :func:`tracking_bound`.

    Attributes
    ----------
    rmse_mm : float
        The bound: RMSE of the optimal current re-simulated on the true plant (measured
        signal, same window and metric as the controllers), mm.
    rmse_position_mm : float
        The same on the true (noise-free) position, mm.
    model_rmse_mm : float
        Tracking RMSE of the reported current on the smoothed model (the optimiser's own
        objective, without the regulariser, when ``source == "ipopt"``), mm.
    warm_start_rmse_mm : float
        Re-simulated RMSE of the warm-start current, mm (NaN without one).
    current : ndarray, shape (n,)
        Optimal current, A (one value per sample).
    status : str
        IPOPT's return status (``"Solve_Succeeded"``, ``"Solved_To_Acceptable_Level"``, …).
    success : bool
        IPOPT reports success.
    iterations : int
    wall_time_s : float
    source : {"ipopt", "warm_start"}
        Which trajectory the bound is: the optimiser's, or — when the smoothing error made
        the optimised current worse on the true plant than its warm start — the warm start
        (the bound is the best open-loop current found, both re-simulated the same way).
    result : SimResult
        The re-simulated run (``command`` = ``current``).
    metrics : dict[str, float]
        :func:`smampc.metrics.compute_metrics` of ``result`` over the window.
    """

    rmse_mm: float
    rmse_position_mm: float
    model_rmse_mm: float
    warm_start_rmse_mm: float
    current: FloatArray = field(repr=False)
    status: str
    success: bool
    iterations: int
    wall_time_s: float
    source: str
    result: SimResult = field(repr=False)
    metrics: dict[str, float] = field(repr=False)

    def summary(self) -> dict[str, Any]:
        """JSON-friendly numbers and status."""
        return {
            "rmse_mm": self.rmse_mm,
            "rmse_position_mm": self.rmse_position_mm,
            "model_rmse_mm": self.model_rmse_mm,
            "warm_start_rmse_mm": self.warm_start_rmse_mm,
            "solver_status": self.status,
            "success": self.success,
            "iterations": self.iterations,
            "wall_time_s": self.wall_time_s,
            "source": self.source,
        }


def _replay(params: SmaParameters, current: FloatArray, reference: Reference,
            window: tuple[float, float], seed: int) -> tuple[SimResult, dict[str, float]]:
    """Open-loop replay of ``current`` on the true plant, as a SimResult, and its metrics."""
    plant = SmaActuator(params, seed=seed)
    tr = plant.simulate(current)
    n = current.shape[0]
    t: FloatArray = params.dt * np.arange(n, dtype=float)
    res = SimResult(
        time=t,
        reference=np.asarray(reference(t), dtype=float),
        measured=tr.measured[:-1].copy(),
        position=tr.position[:-1].copy(),
        command=current.copy(),
        current=tr.current.copy(),
        temperature=tr.temperature[:-1].copy(),
        martensite=tr.martensite[:-1].copy(),
        power=tr.power.copy(),
        metadata={"dt": params.dt, "n_steps": n, "controller": "tracking_bound",
                  "plant": "SmaActuator", "seed": seed, "reference": reference.to_dict(),
                  "metric_window": [window[0], window[1]], "i_max": params.i_max},
    )
    return res, compute_metrics(res, window=window)


def tracking_bound(
    reference: Reference,
    params: SmaParameters,
    *,
    duration: float,
    window: tuple[float, float] | None = None,
    warm_start: ArrayLike | None = None,
    seed: int = 0,
    settings: BoundSettings | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> BoundResult:
    """Best open-loop current for ``reference`` on the rig (see the module docstring).

    Parameters
    ----------
    reference : Reference
        ``r(t)``, mm.
    params : SmaParameters
        The rig; its reset state (``initial_temperature``, ``initial_martensite``) is the
        initial state of the optimisation and of the re-simulation.
    duration : float
        Length, s (``n = round(duration / dt)`` samples).
    window : (float, float), optional
        Metric window, s (default ``reference.window()``).
    warm_start : array_like, shape (n,), optional
        Initial guess of the current, A (default: the constant current that holds the
        initial state).
    seed : int
        Sensor-noise seed of the re-simulation.
    settings : BoundSettings, optional
    progress : callable, optional
        ``progress(iteration, objective)`` after every IPOPT iteration (the objective in
        mm², regulariser included), e.g. to show that a long optimisation is alive.

    Returns
    -------
    BoundResult
    """
    wall0 = time.perf_counter()
    s = BoundSettings() if settings is None else settings
    if not isinstance(reference, Reference):
        raise TypeError(f"reference={reference!r} must be a smampc.sim.Reference")
    dt = params.dt
    n = round(check_range("duration", duration, 0.0, 1e5, lo_open=True) / dt)
    n = max(n, 2)
    win = reference.window() if window is None else (float(window[0]), float(window[1]))
    t = dt * np.arange(n)
    r = np.asarray(reference(t), dtype=float)
    sel = (t >= win[0] - 1e-9) & (t <= win[1] + 1e-9)
    if not np.any(sel):
        raise ValueError(f"window={win!r} contains no sample of the {duration:g} s run")
    seed = check_int("seed", seed, 0)
    i_max = params.i_max
    nblk = -(-n // s.block)
    blk = np.arange(n) // s.block

    # the warm start, propagated through the smoothed model
    opt_params = params
    if s.max_substep is not None:
        opt_params = dataclasses.replace(params, max_substep=min(s.max_substep, params.dt))
    model = casadi_model(opt_params, smoothing=s.smoothing)
    if warm_start is None:
        u0 = np.full(n, np.nan)
    else:
        u0 = check_array("warm_start", warm_start)
        if u0.shape != (n,):
            raise ValueError(f"warm_start has shape {u0.shape}; ({n},) expected")
    if np.any(np.isnan(u0)):
        u0 = np.full(n, _hold_guess(params))
    u0 = np.clip(u0, 0.0, i_max)
    ub0 = np.array([np.mean(u0[blk == j]) for j in range(nblk)])
    acc = model.step.mapaccum("acc", n)
    x0 = np.asarray(model.x0, dtype=float)
    xs0 = np.asarray(acc(x0, ub0[blk].reshape(1, n)), dtype=float)  # 2 × n: x_1 … x_n

    # decision variables: U (nblk), X (2 × n) = x_1 … x_n (scaled T / 100)
    scale = np.array([100.0, 1.0])
    U = ca.MX.sym("U", nblk)
    Xs = ca.MX.sym("X", 2, n)
    X = ca.diag(ca.DM(scale)) @ Xs
    Xprev = ca.horzcat(ca.DM(x0), X[:, : n - 1])
    if s.block > 1:
        sel_u = ca.DM(ca.Sparsity.triplet(n, nblk, list(range(n)), blk.tolist()),
                      np.ones(n))
        Uk = (sel_u @ U).T
    else:
        Uk = U.T
    F = model.step.map(n, "thread", 2)
    g = ca.diag(ca.DM(1.0 / scale)) @ (F(Xprev, Uk) - X)
    pos = model.output.map(n)(Xprev)  # position at t_k is a function of x_k (k = 0 … n−1)
    e = (pos - ca.DM(r).T)[:, np.nonzero(sel)[0].tolist()]
    m = int(np.count_nonzero(sel))
    f = ca.sumsqr(e) / m
    if s.move_weight > 0.0 and nblk > 1:
        f = f + s.move_weight * ca.sumsqr(U[1:] - U[:-1])
    w = ca.vertcat(U, ca.vec(Xs))
    nlp: dict[str, Any] = {"x": w, "f": f, "g": ca.vec(g)}
    opts: dict[str, Any] = {
        "ipopt.print_level": s.print_level,
        "print_time": False,
        "ipopt.max_iter": s.max_iter,
        "ipopt.tol": s.tol,
        "ipopt.acceptable_tol": s.acceptable_tol,
        "ipopt.acceptable_obj_change_tol": s.acceptable_tol,
        "ipopt.acceptable_iter": 5,
        "ipopt.hessian_approximation": s.hessian,
        "ipopt.sb": "yes",
    }
    if progress is not None:
        opts["iteration_callback"] = _IterationProgress(w.numel(), g.numel(), progress)
    solver = cast(Any, ca.nlpsol)("bound", "ipopt", nlp, opts)
    t_hi = (params.t_cutoff - params.guard_hysteresis) / 100.0
    lbx = np.concatenate([np.zeros(nblk), np.tile([s.t_min / 100.0, 0.0], n)])
    ubx = np.concatenate([np.full(nblk, i_max), np.tile([t_hi, 1.0], n)])
    w0 = np.concatenate([ub0, (xs0 / scale[:, None]).T.ravel()])
    w0 = np.clip(w0, lbx, ubx)
    sol = solver(x0=w0, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
    stats = solver.stats()
    status = str(stats.get("return_status", "unknown"))
    success = bool(stats.get("success", False))
    iters = int(stats.get("iter_count", -1))
    u_opt = np.clip(np.asarray(sol["x"], dtype=float).ravel()[:nblk], 0.0, i_max)[blk]

    res, met = _replay(params, u_opt, reference, win, seed)
    warm_rmse = math.nan
    source = "ipopt"
    if warm_start is not None:
        res_w, met_w = _replay(params, u0, reference, win, seed)
        warm_rmse = met_w["rmse_mm"]
        if warm_rmse < met["rmse_mm"]:
            # the smoothing error exceeded the optimiser's gain: the warm start is better
            res, met, u_opt, source = res_w, met_w, u0.copy(), "warm_start"
    pos_met = compute_metrics(res, window=win, signal="position")
    # the tracking RMSE of the reported current on the smoothed model (the optimiser's own
    # objective without the regulariser when source == "ipopt")
    xs = np.asarray(acc(x0, u_opt.reshape(1, n)), dtype=float)
    xprev = np.hstack([x0.reshape(2, 1), xs[:, : n - 1]])
    p_model = np.asarray(model.output.map(n)(xprev), dtype=float).ravel()
    model_rmse = float(np.sqrt(np.mean((p_model[sel] - r[sel]) ** 2)))
    res.metadata.update({"bound_status": status, "bound_success": success,
                         "bound_source": source})
    return BoundResult(
        rmse_mm=met["rmse_mm"],
        rmse_position_mm=pos_met["rmse_mm"],
        model_rmse_mm=model_rmse,
        warm_start_rmse_mm=warm_rmse,
        current=u_opt,
        status=status,
        success=success,
        iterations=iters,
        wall_time_s=time.perf_counter() - wall0,
        source=source,
        result=res,
        metrics=met,
    )


def _hold_guess(params: SmaParameters) -> float:
    """A current near the reset state's steady state (the default warm start), A."""
    p = dataclasses.replace(params)
    try:
        return min(p.steady_current(p.start_temperature, p.initial_martensite), p.i_max)
    except ValueError:
        return 0.5 * p.i_max


class _IterationProgress(ca.Callback):
    """IPOPT's iteration callback as ``progress(iteration, objective)``."""

    def __init__(self, nx: int, ng: int, progress: Callable[[int, float], None]) -> None:
        ca.Callback.__init__(self)
        self._nx, self._ng, self._progress = nx, ng, progress
        self._k = 0
        self.construct("bound_progress", {})

    def get_n_in(self) -> int:
        return int(ca.nlpsol_n_out())

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return str(ca.nlpsol_out(i))

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> Any:
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self._nx)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self._ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg: Any) -> list[Any]:
        self._progress(self._k, float(arg[1]))
        self._k += 1
        return [0]
