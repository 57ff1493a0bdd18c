"""The best open-loop current found: what a controller with full preview could reach.

For a reference ``r(t)`` and a wire starting from a known state, :func:`tracking_bound` is
the RMSE of the best current trajectory *found* for a controller with full knowledge of the
future reference, a perfect model and the same drive limits ``0 ≤ I ≤ I_max`` — searched
offline by IPOPT (``casadi.nlpsol("ipopt")``) from a warm start, and every answer
re-simulated on the true plant (:class:`smampc.plant.SmaActuator`: the minor-loop memory,
the unsmoothed switch, the guard and the sensor) and scored with
:func:`smampc.metrics.compute_metrics` over the same window as the controllers.

**The optimisation model simplifies the kinetics.** IPOPT works on
:func:`smampc.plant.casadi_model`: the plant's thermal model and stress-shifted logistic
branches, with (i) the heating/cooling switch smoothed (``tanh`` of the net heat flow,
width ``smoothing``), (ii) the minor loops by the bare Duhem (Liang–Rogers) kinetics,
*without* the reversal stack of the plant's return-point memory — a discrete memory has no
gradient — and (iii) its own RK4 step (``max_substep``). The Duhem kinetics ratchet inside
repeated minor loops where the plant returns to its reversal points, so the optimiser can
believe in currents that the plant does not follow; ``model_rmse_mm`` beside ``rmse_mm``
shows the gap, and the fallback below keeps a warm start the optimiser made worse.

**It is an upper estimate, not a limit.** A local optimum of a non-convex problem, over
current blocks, with a simplified model: a closed-loop controller can be below it, and the
suite's report says so when one is. :func:`multistart_bound` therefore runs IPOPT from
several warm starts (:func:`warm_starts`: the hold current, cut-to-0 A and full-heat
pulses; and every controller's applied current) and reports the **spread** of what the
starts found. A controller's ratio to the bound is taken against the best current found
**without that controller's own current as a start**
(:meth:`MultiStartBound.bound_for`): an optimiser that cannot improve a start would
otherwise make the ratio 1 by construction. :func:`noise_floor` is the metric's value with
the wire exactly on the reference (sensor noise and quantisation), printed beside it.

Formulation (multiple shooting over the whole run, ``N`` samples of ``Ts``)::

    min_{u, x}  (1/M) Σ_{k ∈ W} (p(x_k) − r(t_k))²  +  ρ Σ_k (u_(b(k)) − u_(b(k−1)))²
    s.t.        x_(k+1) = F(x_k, u_(b(k))),   x_0 = the common initial state,
                0 ≤ u_j ≤ I_max,              t_min ≤ T_k ≤ t_cutoff − guard_hysteresis,
                0 ≤ ξ_k ≤ 1

with ``F`` the model's one-interval step, ``p`` its contraction (mm), ``W`` the metric
window, the current piecewise constant over blocks of ``block`` samples
(``b(k) = k // block``; ``block = 1`` is a free current every sample) and ``ρ`` a tiny
regularisation that only fixes the current where the position does not depend on it.
Temperature is scaled by 1/100 inside the solver.

If the re-simulated optimum is worse than its re-simulated warm start, the warm start is
reported (``source = "warm_start"``, flagged, the optimiser's own figure kept in
``optimiser_rmse_mm``); ``BoundSettings(fallback=False)`` reports the optimiser's own answer
instead. A solver failure is reported in :attr:`BoundResult.status` / ``success``, never
hidden.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, cast

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.validation import check_array, check_int, check_range
from smampc.exceptions import SettingsError
from smampc.metrics import compute_metrics
from smampc.plant import PlantModel, SmaActuator, SmaParameters, casadi_model
from smampc.sim import Reference, SimResult

__all__ = ["BoundResult", "BoundSettings", "MultiStartBound", "multistart_bound", "noise_floor",
           "tracking_bound", "warm_starts"]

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
        the plant with the same (Duhem) kinetics along the optimum; a wider blend leaves a
        mismatch that IPOPT exploits.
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
    fallback : bool
        ``True`` (default): when the optimiser's current re-simulates worse on the true plant
        than its warm start, report the warm start (``source = "warm_start"``, flagged).
        ``False``: always report the optimiser's own answer (``source = "ipopt"``), however
        it re-simulates — to see what the optimiser itself found.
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
    fallback: bool = True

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
        if not isinstance(self.fallback, bool):
            raise TypeError(f"fallback={self.fallback!r} must be a bool")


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
    optimiser_rmse_mm : float
        Re-simulated RMSE of the optimiser's own current, mm (equal to ``rmse_mm`` unless
        the warm start was kept, ``source == "warm_start"``).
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
    optimiser_rmse_mm: float
    current: FloatArray = field(repr=False)
    status: str
    success: bool
    iterations: int
    wall_time_s: float
    source: str
    result: SimResult = field(repr=False)
    metrics: dict[str, float] = field(repr=False)

    def summary(self) -> dict[str, Any]:
        """JSON-friendly numbers and status.

        Returns
        -------
        dict
            The RMSEs (mm: re-simulated measured and true position, optimisation model,
            warm start, optimiser's own), solver status, success, iterations, wall time (s)
            and the reported ``source``.
        """
        return {
            "rmse_mm": self.rmse_mm,
            "rmse_position_mm": self.rmse_position_mm,
            "model_rmse_mm": self.model_rmse_mm,
            "warm_start_rmse_mm": self.warm_start_rmse_mm,
            "optimiser_rmse_mm": self.optimiser_rmse_mm,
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
        ``progress(iteration, objective)`` after every IPOPT iteration.

    Returns
    -------
    BoundResult
    """
    wall0 = time.perf_counter()
    problem = _Problem(reference, params, duration, window, settings, progress=progress)
    return problem.solve(warm_start, check_int("seed", seed, 0), wall0)


class _Problem:
    """The NLP of one reference, window and configuration, built once for several starts."""

    def __init__(self, reference: Reference, params: SmaParameters, duration: float,
                 window: tuple[float, float] | None, settings: BoundSettings | None, *,
                 progress: Callable[[int, float], None] | None = None) -> None:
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
        self.s, self.params, self.reference, self.win = s, params, reference, win
        self.n, self.r, self.sel = n, r, sel
        self.nblk = -(-n // s.block)
        self.blk = np.arange(n) // s.block
        opt_params = params
        if s.max_substep is not None:
            opt_params = dataclasses.replace(params, max_substep=min(s.max_substep, params.dt))
        self.model = model = _casadi_model(opt_params, s.smoothing)
        self.acc = model.step.mapaccum("acc", n)
        self.x0 = np.asarray(model.x0, dtype=float)
        nblk, blk = self.nblk, self.blk

        # decision variables: U (nblk), X (2 × n) = x_1 … x_n (scaled T / 100)
        self.scale = scale = np.array([100.0, 1.0])
        U = ca.MX.sym("U", nblk)
        Xs = ca.MX.sym("X", 2, n)
        X = ca.diag(ca.DM(scale)) @ Xs
        Xprev = ca.horzcat(ca.DM(self.x0), X[:, : n - 1])
        if s.block > 1:
            sel_u = ca.DM(ca.Sparsity.triplet(n, nblk, list(range(n)), blk.tolist()),
                          np.ones(n))
            Uk = (sel_u @ U).T
        else:
            Uk = U.T
        F = model.step.map(n, "serial")
        g = ca.diag(ca.DM(1.0 / scale)) @ (F(Xprev, Uk) - X)
        pos = model.output.map(n)(Xprev)  # position at t_k is a function of x_k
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
            # kept on self: the callback must outlive the solver's construction
            self._progress = _IterationProgress(w.numel(), g.numel(), progress)
            opts["iteration_callback"] = self._progress
        self.solver = cast(Any, ca.nlpsol)("bound", "ipopt", nlp, opts)
        t_hi = (params.t_cutoff - params.guard_hysteresis) / 100.0
        self.lbx = np.concatenate([np.zeros(nblk), np.tile([s.t_min / 100.0, 0.0], n)])
        self.ubx = np.concatenate([np.full(nblk, params.i_max), np.tile([t_hi, 1.0], n)])

    def solve(self, warm_start: ArrayLike | None, seed: int, wall0: float) -> BoundResult:
        """One optimisation from ``warm_start`` (None: the hold guess), re-simulated."""
        s, params, n, blk, nblk = self.s, self.params, self.n, self.blk, self.nblk
        i_max = params.i_max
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
        # the warm start, propagated through the model
        xs0 = np.asarray(self.acc(self.x0, ub0[blk].reshape(1, n)), dtype=float)
        w0 = np.concatenate([ub0, (xs0 / self.scale[:, None]).T.ravel()])
        w0 = np.clip(w0, self.lbx, self.ubx)
        sol = self.solver(x0=w0, lbx=self.lbx, ubx=self.ubx, lbg=0.0, ubg=0.0)
        stats = self.solver.stats()
        status = str(stats.get("return_status", "unknown"))
        success = bool(stats.get("success", False))
        iters = int(stats.get("iter_count", -1))
        u_opt = np.clip(np.asarray(sol["x"], dtype=float).ravel()[:nblk], 0.0, i_max)[blk]

        win, reference = self.win, self.reference
        res, met = _replay(params, u_opt, reference, win, seed)
        opt_rmse = met["rmse_mm"]
        warm_rmse = math.nan
        source = "ipopt"
        if warm_start is not None:
            res_w, met_w = _replay(params, u0, reference, win, seed)
            warm_rmse = met_w["rmse_mm"]
            if s.fallback and warm_rmse < met["rmse_mm"]:
                # the model error exceeded the optimiser's gain: the warm start is better
                res, met, u_opt, source = res_w, met_w, u0.copy(), "warm_start"
        pos_met = compute_metrics(res, window=win, signal="position")
        # the tracking RMSE of the reported current on the optimisation model (the
        # optimiser's own objective without the regulariser when source == "ipopt")
        xs = np.asarray(self.acc(self.x0, u_opt.reshape(1, n)), dtype=float)
        xprev = np.hstack([self.x0.reshape(2, 1), xs[:, : n - 1]])
        p_model = np.asarray(self.model.output.map(n)(xprev), dtype=float).ravel()
        model_rmse = float(np.sqrt(np.mean((p_model[self.sel] - self.r[self.sel]) ** 2)))
        res.metadata.update({"bound_status": status, "bound_success": success,
                             "bound_source": source})
        return BoundResult(
            rmse_mm=met["rmse_mm"],
            rmse_position_mm=pos_met["rmse_mm"],
            model_rmse_mm=model_rmse,
            warm_start_rmse_mm=warm_rmse,
            optimiser_rmse_mm=opt_rmse,
            current=u_opt,
            status=status,
            success=success,
            iterations=iters,
            wall_time_s=time.perf_counter() - wall0,
            source=source,
            result=res,
            metrics=met,
        )


@functools.lru_cache(maxsize=8)
def _casadi_model(params: SmaParameters, smoothing: float) -> PlantModel:
    """:func:`smampc.plant.casadi_model`, built once per rig and smoothing (≈ 1 s each)."""
    return casadi_model(params, smoothing=smoothing)


def _hold_guess(params: SmaParameters) -> float:
    """A current near the reset state's steady state (the default warm start), A."""
    p = dataclasses.replace(params)
    try:
        return min(p.steady_current(p.start_temperature, p.initial_martensite), p.i_max)
    except ValueError:
        return 0.5 * p.i_max


# ============================================================================ noise floor
def noise_floor(
    reference: Reference,
    params: SmaParameters,
    *,
    duration: float,
    window: tuple[float, float] | None = None,
) -> float:
    """The sensor-noise floor of the tracking metric, mm.

    The RMSE the metric would report if the wire were *exactly* on the reference: the
    potentiometer's reading ``y = q · clip(round((r + n + offset)/q), 0, 2^bits − 1)`` with
    ``n ~ N(0, σ_n²)`` (the plant's sensor model, ``sensor_noise``, ``sensor_bits``,
    ``sensor_span``, ``sensor_offset``) compared with ``r`` over the metric window. Computed
    exactly, not sampled: ``sqrt(mean_t E[(y(t) − r(t))²])`` with the expectation a sum over
    the ADC codes of their Gaussian probabilities (codes beyond ±8 σ_n + 1 code carry no
    weight; the end codes take the clipped tails). No controller's RMSE and no bound can be
    expected below it.

    Parameters
    ----------
    reference : Reference
        ``r(t)``, mm.
    params : SmaParameters
        The rig (its sensor fields and ``dt``).
    duration : float
        Run length, s.
    window : (float, float), optional
        Metric window, s (default ``reference.window()``).

    Returns
    -------
    float
        mm.
    """
    from scipy.special import ndtr

    dt = params.dt
    n = max(round(check_range("duration", duration, 0.0, 1e5, lo_open=True) / dt), 2)
    win = reference.window() if window is None else (float(window[0]), float(window[1]))
    t = dt * np.arange(n)
    sel = (t >= win[0] - 1e-9) & (t <= win[1] + 1e-9)
    if not np.any(sel):
        raise ValueError(f"window={win!r} contains no sample of the {duration:g} s run")
    r = 1e-3 * np.asarray(reference(t[sel]), dtype=float)  # m
    q = params.sensor_span / 2**params.sensor_bits
    code_max = 2**params.sensor_bits - 1
    sigma = params.sensor_noise
    centre = (r + params.sensor_offset) / q
    reach = math.ceil(8.0 * sigma / q) + 1
    k = np.floor(centre)[:, None] + np.arange(-reach, reach + 2)[None, :]  # candidate codes
    k = np.clip(k, 0, code_max)
    # P(code = k) = P(k − ½ ≤ (r + n + offset)/q < k + ½), the end codes take the tails
    lo = np.where(k <= 0, -np.inf, (k - 0.5) * q - r[:, None] - params.sensor_offset)
    hi = np.where(k >= code_max, np.inf, (k + 0.5) * q - r[:, None] - params.sensor_offset)
    if sigma > 0.0:
        prob = ndtr(hi / sigma) - ndtr(lo / sigma)
    else:
        prob = ((lo <= 0.0) & (0.0 < hi)).astype(float)
    # codes repeated by the clip (at the ADC ends) must count once
    first = np.ones_like(k, dtype=bool)
    first[:, 1:] = k[:, 1:] != k[:, :-1]
    prob = np.where(first, prob, 0.0)
    mse = np.sum(prob * (k * q - r[:, None]) ** 2, axis=1)
    return float(1e3 * np.sqrt(np.mean(mse)))


# ============================================================================ several starts
def warm_starts(
    reference: Reference,
    params: SmaParameters,
    *,
    duration: float,
    hold_current: float,
    lead: float = 2.0,
    pulse: float = 0.5,
    threshold: float = 0.05,
) -> dict[str, FloatArray]:
    """Open-loop warm starts that do not come from a controller, A per sample.

    * ``"hold"``: the hold current throughout;
    * ``"cut"``: the hold current, cut to 0 A wherever the reference will have fallen by
      more than ``threshold`` (mm) ``lead`` seconds later (free cooling ahead of a falling
      reference: the only way the wire extends);
    * ``"pulses"``: ``"cut"`` plus full-heat pulses (``i_max`` for at most ``pulse``
      seconds) at the start of every stretch where the reference will have risen by more
      than ``threshold`` ``lead`` seconds later.

    Parameters
    ----------
    reference : Reference
        mm.
    params : SmaParameters
        The rig (``dt``, ``i_max``).
    duration : float
        s.
    hold_current : float
        A, in ``[0, i_max]``.
    lead : float
        Look-ahead, s (> 0; default 2 s, about the cooling dead time from the hold state).
    pulse : float
        Longest full-heat pulse, s (> 0).
    threshold : float
        mm (> 0).

    Returns
    -------
    dict[str, ndarray]
        ``{"hold", "cut", "pulses"}`` → current, shape ``(round(duration / dt),)``.
    """
    dt = params.dt
    n = max(round(check_range("duration", duration, 0.0, 1e5, lo_open=True) / dt), 2)
    hold = check_range("hold_current", hold_current, 0.0, params.i_max)
    lead = check_range("lead", lead, 0.0, 1e4, lo_open=True)
    pulse = check_range("pulse", pulse, 0.0, 1e4, lo_open=True)
    threshold = check_range("threshold", threshold, 0.0, 1e3, lo_open=True)
    t = dt * np.arange(n)
    ahead = np.asarray(reference(t + lead), dtype=float) - np.asarray(reference(t), dtype=float)
    falling = ahead < -threshold
    rising = ahead > threshold
    cut = np.where(falling, 0.0, hold)
    heat = cut.copy()
    m = max(1, round(pulse / dt))
    run = 0
    for k in range(n):
        run = run + 1 if rising[k] else 0
        if 0 < run <= m:
            heat[k] = params.i_max
    return {"hold": np.full(n, hold), "cut": cut, "pulses": heat}


#: IPOPT return statuses that end a run normally although ``success`` is false.
_NORMAL_STOPS = ("Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded",
                 "Maximum_WallTime_Exceeded")


@dataclass(frozen=True, eq=False)
class MultiStartBound:
    """The best open-loop current found from several warm starts (:func:`multistart_bound`).

    Attributes
    ----------
    starts : dict[str, BoundResult]
        One optimisation per named warm start (controllers' names for their applied
        currents, ``"hold"``, ``"cut"``, ``"pulses"`` for :func:`warm_starts`).
    window : (float, float)
        Metric window, s.
    noise_floor_mm : float
        :func:`noise_floor` over the same window, mm.
    wall_time_s : float
        All starts, s.
    settings : BoundSettings
    """

    starts: dict[str, BoundResult]
    window: tuple[float, float]
    noise_floor_mm: float
    wall_time_s: float
    settings: BoundSettings

    def best(self, exclude: str | tuple[str, ...] = ()) -> tuple[str, BoundResult]:
        """The start with the lowest re-simulated RMSE, among those not in ``exclude``.

        Parameters
        ----------
        exclude : str or tuple of str
            Start names left out.

        Returns
        -------
        name : str
            The start's name.
        result : BoundResult
            Its bound.

        Raises
        ------
        SettingsError
            If every start is excluded.
        """
        ex = (exclude,) if isinstance(exclude, str) else tuple(exclude)
        left = {k: v for k, v in self.starts.items() if k not in ex}
        if not left:
            raise SettingsError(f"exclude={ex!r} leaves none of the starts "
                                f"{tuple(self.starts)}")
        name = min(left, key=lambda k: left[k].rmse_mm)
        return name, left[name]

    @property
    def rmse_mm(self) -> float:
        """The best RMSE found over all starts, mm."""
        return self.best()[1].rmse_mm

    @property
    def success(self) -> bool:
        """At least one start's optimisation ended normally: converged, acceptable, or
        stopped at the configuration's iteration limit (every current found is valid — it
        is re-simulated on the plant — but a solver error is reported, never hidden)."""
        return any(b.success or b.status in _NORMAL_STOPS for b in self.starts.values())

    @property
    def spread_mm(self) -> tuple[float, float]:
        """(lowest, highest) re-simulated RMSE over the starts, mm."""
        v = [b.rmse_mm for b in self.starts.values()]
        return float(min(v)), float(max(v))

    def bound_for(self, controller: str) -> tuple[str, BoundResult]:
        """The bound a controller's ratio is taken against.

        The best start that is **not** that controller's own applied current (an optimiser
        that cannot improve a start would otherwise make the ratio 1 by construction).

        Parameters
        ----------
        controller : str
            The controller's name (the name of its warm start, if it was one).

        Returns
        -------
        name : str
            The start the bound came from.
        result : BoundResult
        """
        return self.best(exclude=controller)

    def ratio(self, controller: str, rmse_mm: float) -> float:
        """A controller's RMSE as a ratio to the bound it is taken against.

        Parameters
        ----------
        controller : str
            The controller's name (:meth:`bound_for`).
        rmse_mm : float
            The controller's RMSE, mm.

        Returns
        -------
        float
            ``rmse_mm`` over :meth:`bound_for` ``(controller)``'s RMSE (NaN if that is 0).
        """
        b = self.bound_for(controller)[1].rmse_mm
        return rmse_mm / b if b > 0.0 else math.nan

    def summary(self) -> dict[str, Any]:
        """JSON-friendly: best, spread, noise floor, wall time and every start's numbers.

        Returns
        -------
        dict
            ``rmse_mm``, ``success``, ``best_start``, ``spread_mm``, ``noise_floor_mm``,
            ``window_s`` (``None`` for an open end), ``wall_time_s``, ``settings`` and
            ``starts`` (:meth:`BoundResult.summary` per start).
        """
        name, b = self.best()
        lo, hi = self.spread_mm
        return {
            "rmse_mm": b.rmse_mm,
            "success": self.success,
            "best_start": name,
            "spread_mm": [lo, hi],
            "noise_floor_mm": self.noise_floor_mm,
            "window_s": [self.window[0], self.window[1] if math.isfinite(self.window[1])
                         else None],
            "wall_time_s": self.wall_time_s,
            "settings": dataclasses.asdict(self.settings),
            "starts": {k: v.summary() for k, v in self.starts.items()},
        }


def multistart_bound(
    reference: Reference,
    params: SmaParameters,
    *,
    duration: float,
    starts: dict[str, ArrayLike],
    window: tuple[float, float] | None = None,
    seed: int = 0,
    settings: BoundSettings | None = None,
    progress: Any = None,
) -> MultiStartBound:
    """:func:`tracking_bound` from every warm start in ``starts``; see :class:`MultiStartBound`.

    Parameters
    ----------
    reference, params, duration, window, seed, settings
        As for :func:`tracking_bound` (the same for every start).
    starts : dict[str, array_like]
        Name → warm-start current, shape ``(n,)``, A (at least one).
    progress : callable, optional
        ``progress(message)`` after each start.

    Returns
    -------
    MultiStartBound
    """
    if not starts:
        raise ValueError("starts is empty: at least one warm start is needed")
    wall0 = time.perf_counter()
    s = BoundSettings() if settings is None else settings
    win = reference.window() if window is None else (float(window[0]), float(window[1]))
    seed = check_int("seed", seed, 0)
    problem = _Problem(reference, params, duration, win, s)  # built once for every start
    out: dict[str, BoundResult] = {}
    for name, u in starts.items():
        b = problem.solve(u, seed, time.perf_counter())
        out[name] = b
        if progress is not None:
            progress(f"  start {name:7s}: {b.rmse_mm:.4f} mm (optimiser "
                     f"{b.optimiser_rmse_mm:.4f}, start {b.warm_start_rmse_mm:.4f}; "
                     f"{b.status}, {b.iterations} it, {b.wall_time_s:.1f} s)")
    return MultiStartBound(
        starts=out, window=win,
        noise_floor_mm=noise_floor(reference, params, duration=duration, window=win),
        wall_time_s=time.perf_counter() - wall0, settings=s,
    )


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
