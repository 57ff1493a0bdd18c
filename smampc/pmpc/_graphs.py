"""The physics-model MPC's arithmetic as CasADi Functions (one set for Python and for C).

Every floating-point operation of :meth:`smampc.pmpc.PhysicsMpc.step` happens inside one of
the Functions built here (and those of :func:`smampc.estimation.ekf_functions`); the step
around them — loops, the ranking of the candidates, the break conditions, the counters of
the measurement latch, the copies — only compares and copies values, which is exact in any
language. Python evaluates the Functions (compiled to C by CasADi when a compiler is
present, else on CasADi's virtual machine: the same operations in the same order), and the
generated C controller (:mod:`smampc.codegen.pmpc_c`) calls their generated C, so the two
give the same command to the bit in double.

Functions (``N`` the horizon, ``K`` the candidates, ``A`` the backtracking step lengths, ``m``
the flat reversal memory, ``θ`` the lot parameters):

``candidates``
    ``(x0, m0, θ, plan[N], u_prev, u_hold, ref[N]) → (plans[N×K], cost[K], rank0)``: the
    candidate plans (shifted plan, previous current, hold, "0 A / u_max for m samples, then
    hold"), the cost of each (one batched rollout) and the shifted plan's ranking value
    ``cost[0] − candidate_margin``.
``gn_setup``
    ``(x0, m0, θ, u[N], u_prev, ref[N]) → (H[N×N], g[N])``: the Gauss–Newton normal equations
    ``H = JᵀJ``, ``g = Jᵀr`` of the stacked residual (tracking, √ρ·moves, √w_c·ceiling).
``qp_init``
    ``(H, g, u, damping) → (H_d, lo, hi, d, active, scale, done)``: the damped Hessian
    ``H + damping·(diag H + I)``, the box of the step ``u_min − u ≤ d ≤ u_max − u``, and
    the first active-set iteration from the projection of 0 (its active set: −1 lower, +1
    upper, 0 free) — with a jump (the settings' ``qp_jump``, default): if the
    equality-constrained minimiser leaves the box and its projection lowers the QP's
    objective, that projection, with every bound it clips fixed at once (the primal
    method would fix them one per iteration, each an LDLᵀ of the whole N × N system). The
    iterations that
    follow are the primal method's, so from the same final active set the QP's solution
    is the same to the bit (it differs, within the QP's tolerance, only where a variable
    sits on its bound with a zero multiplier). Measured on the suite's pulse run (seed 0):
    5.22 → 2.86 LDLᵀ factorisations per QP (2,400 QPs; 7 differ, by ≤ 3.3e-10 A).
``qp_iter``
    ``(H_d, g, lo, hi, d, active, scale) → (d, active, done)``: :data:`QP_PER_CALL`
    iterations (frozen once done) of the
    primal active-set method of :func:`smampc.pmpc.box_qp` (the free block solved by an
    LDLᵀ factorisation of the masked Hessian, the ratio test and the multiplier test as
    ordered selections).
``trial``
    ``(x0, m0, θ, u, d, ref, u_prev, shifted) → (trials[N×A], cost[A], key[A])``: the
    backtracking plans ``clip(u + α d)``, their costs, and the ranking key (``cost −
    candidate_margin`` for a start from the shifted plan).
``condition``
    ``(u_req, req_ok, u_prev, T_est, T_ok, tripped, fault) → (u, tripped, cap)``: slew,
    clamp and the thermal protection on the estimated temperature.
``hold``
    ``(x, θ) → u_hold``: the current that holds the estimate (may be non-finite).
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from smampc._lib.cache import find_c_compiler, load_compiled
from smampc.estimation import WireModel

__all__ = ["ALPHAS", "DAMPINGS", "QP_PER_CALL", "QP_TOL", "PmpcGraphs", "compiled_functions",
           "core_source", "pmpc_graphs"]

#: Backtracking step lengths of each Gauss–Newton step (evaluated in one batched rollout).
ALPHAS: tuple[float, ...] = (1.0, 0.5, 0.25, 0.1)
#: Levenberg–Marquardt dampings tried in turn until a step lowers the cost.
DAMPINGS: tuple[float, ...] = (1e-9, 1e-3, 1e-1)
#: Relative tolerance of the QP's bound and multiplier tests.
QP_TOL = 1e-12
#: Active-set iterations per call of ``qp_iter`` (the loop around it stops when one is done;
#: one: with the start's jump (``qp_init``) a QP needs ≈ 2 iterations after the first, so a
#: batch of several would mostly compute frozen copies).
QP_PER_CALL = 1


@dataclass(frozen=True)
class PmpcGraphs:
    """The controller's CasADi Functions (module docstring) and their sizes.

    Attributes
    ----------
    candidates, gn_setup, qp_init, qp_iter, trial, condition, hold : casadi.Function
    n : int
        Horizon N.
    n_candidates : int
        K.
    qp_cap : int
        Calls of ``qp_iter`` at most after ``qp_init`` (which makes the first iteration):
        ``⌈(3 N + 10 − 1) / QP_PER_CALL⌉``, or the settings' ``qp_iterations`` in place of
        ``3 N + 10``; each call :data:`QP_PER_CALL` iterations.
    """

    candidates: ca.Function
    gn_setup: ca.Function
    qp_init: ca.Function
    qp_iter: ca.Function
    trial: ca.Function
    condition: ca.Function
    hold: ca.Function
    n: int
    n_candidates: int
    qp_cap: int

    def functions(self) -> list[ca.Function]:
        """Every Function, in the order the C declares them."""
        return [self.candidates, self.gn_setup, self.qp_init, self.qp_iter, self.trial,
                self.condition, self.hold]


def _first_index(values: Any, target: Any, idx: Any) -> Any:
    """Index of the first entry of ``values`` equal to ``target`` (n if none): exact."""
    return ca.mmin(ca.if_else(values == target, idx, ca.inf))


def _qp_symbols(n: int) -> tuple[Any, ...]:
    """The inputs of a QP iteration: ``(H, g, lo, hi, d, active, scale)`` (MX)."""
    return (ca.MX.sym("H", n, n), ca.MX.sym("g", n), ca.MX.sym("lo", n), ca.MX.sym("hi", n),
            ca.MX.sym("d", n), ca.MX.sym("active", n), ca.MX.sym("scale"))


def _qp_update(h: Any, g: Any, lo: Any, hi: Any, d: Any, act: Any, scale: Any, *,
               jump: bool) -> tuple[Any, Any, Any]:
    """One active-set iteration on MX (see :func:`smampc.pmpc.box_qp` for the method),
    vectorised: every step is an elementwise operation, a product, a min/max over the
    entries or one LDLᵀ solve, so the graph (and its C) is small and the result does not
    depend on how the loops are written.

    ``jump``: when the target leaves the box, go to its projection and fix *every* free
    variable it clipped (instead of stepping to the first bound in the way and fixing that
    one) if that does not raise the QP's objective: the start of the QP
    (:func:`pmpc_graphs`' ``qp_init``), which so fixes in one iteration the bounds the
    primal method would add one per iteration, and keeps its descent (a capped QP still
    ends no worse than its start).
    Returns ``(d_next, active_next, done)``."""
    n = g.shape[0]
    idx = ca.DM(np.arange(n, dtype=float))
    free = act == 0.0
    fixed = 1.0 - free
    # the equality-constrained problem on the free variables: the masked system
    # [H_ff 0; 0 I] [t_f; t_x] = [−(g_f + H_fx d_x); d_x] (masks are 0/1: exact)
    hm = h * ca.mtimes(free, free.T) + ca.diag(fixed)
    rhs = ca.if_else(free, -(g + ca.mtimes(h, d * fixed)), d)
    sol = ca.solve(hm, rhs, "ldl")
    target = ca.if_else(free, sol, d)
    p = target - d
    btol = QP_TOL * (1.0 + ca.fabs(d))
    below = ca.logic_and(free, target < lo - btol)
    above = ca.logic_and(free, target > hi + btol)
    blocked = ca.mmax(ca.logic_or(below, above)) > 0.0
    # stationary: the target (clipped); the multipliers at a lower bound must be ≥ 0, at an
    # upper ≤ 0, else the worst violation is freed
    d_stat = ca.fmin(ca.fmax(target, lo), hi)
    grad = ca.mtimes(h, d_stat) + g
    viol = ca.if_else(act == -1.0, -grad, 0.0) + ca.if_else(act == 1.0, grad, 0.0)
    v_max = ca.mmax(viol)
    worst = _first_index(viol, v_max, idx)
    converged = v_max <= QP_TOL * scale
    a_stat = ca.if_else(ca.logic_or(converged, idx != worst), act, 0.0)
    # blocked: step to the first bound in the way (ratio test over the free variables)
    ratio = ca.if_else(p < 0.0, (lo - d) / p, ca.if_else(p > 0.0, (hi - d) / p, ca.inf))
    ratio = ca.if_else(free, ratio, ca.inf)
    r_min = ca.mmin(ratio)
    j = _first_index(ratio, r_min, idx)
    alpha = ca.fmin(ca.fmax(r_min, 0.0), 1.0)
    at_j = idx == j
    moved = ca.if_else(at_j, ca.if_else(p < 0.0, lo, hi), d + alpha * p)
    d_step = ca.fmin(ca.fmax(moved, lo), hi)
    a_step = ca.if_else(at_j, ca.if_else(p < 0.0, -1.0, 1.0), act)
    if jump:
        # or, if it lowers the QP's objective ½ dᵀHd + gᵀd (so every iterate stays no worse
        # than the start, as in the primal method), the projection of the target with the
        # clipped variables fixed at their bound
        q_jump = 0.5 * ca.dot(d_stat, grad + g)
        q_now = 0.5 * ca.dot(d, ca.mtimes(h, d) + 2.0 * g)
        take = q_jump <= q_now
        d_step = ca.if_else(take, d_stat, d_step)
        a_step = ca.if_else(take, ca.if_else(below, -1.0, ca.if_else(above, 1.0, act)), a_step)
    d_new = ca.if_else(blocked, d_step, d_stat)
    a_new = ca.if_else(blocked, a_step, a_stat)
    done = ca.if_else(blocked, 0.0, ca.if_else(converged, 1.0, 0.0))
    return d_new, a_new, done


def _qp_iteration(n: int) -> ca.Function:
    """One active-set iteration (:func:`_qp_update`) as a Function."""
    h, g, lo, hi, d, act, scale = _qp_symbols(n)
    d_new, a_new, done = _qp_update(h, g, lo, hi, d, act, scale, jump=False)
    return ca.Function("pmpc_qp_iter1", [h, g, lo, hi, d, act, scale], [d_new, a_new, done],
                       ["H", "g", "lo", "hi", "d", "active", "scale"],
                       ["d_next", "active_next", "done"])


def _qp_iterations(n: int, per_call: int) -> ca.Function:
    """``per_call`` iterations of :func:`_qp_iteration` in one call; once one reports done,
    the rest copy its result (so calling it until done is the one-iteration loop exactly)."""
    one = _qp_iteration(n)
    if per_call == 1:
        h, g, lo, hi, d, act, scale = _qp_symbols(n)
        return ca.Function("pmpc_qp_iter", [h, g, lo, hi, d, act, scale],
                           one(h, g, lo, hi, d, act, scale),
                           ["H", "g", "lo", "hi", "d", "active", "scale"],
                           ["d_next", "active_next", "done"])
    h, g, lo, hi, d, act, scale = _qp_symbols(n)
    done = ca.MX(0.0)
    dk, ak = d, act
    for _ in range(per_call):
        dn, an, fin = one(h, g, lo, hi, dk, ak, scale)
        keep = done > 0.5
        dk = ca.if_else(keep, dk, dn)
        ak = ca.if_else(keep, ak, an)
        done = ca.if_else(keep, done, fin)
    return ca.Function("pmpc_qp_iter", [h, g, lo, hi, d, act, scale], [dk, ak, done],
                       ["H", "g", "lo", "hi", "d", "active", "scale"],
                       ["d_next", "active_next", "done"])


def _stage(sym: WireModel) -> ca.Function:
    """``(x, m, u, θ) → (x_next, m_next, pos_next, T_next)``: one period of the model with
    its common subexpressions merged (CasADi's ``cse`` option, CasADi ≥ 3.6).

    The stage is the model's own step and output (:attr:`WireModel.step`,
    :attr:`WireModel.output`), inlined: the stage of :attr:`WireModel.rollout`. ``cse``
    evaluates each distinct operation on the same operands once (the memory update's heat
    flows and the first RK4 stage's, for one), so the values are the model's to the bit,
    at ≈ 80 % of its operations.
    """
    nm = sym.memory_size
    x = ca.SX.sym("x", 2)
    m = ca.SX.sym("m", nm)
    u = ca.SX.sym("u")
    th = ca.SX.sym("theta", 3)
    xn, mn = sym.step(x, m, u, th)
    pn = sym.output(xn, th)[0]
    return ca.Function("pmpc_stage", [x, m, u, th], [xn, mn, pn, xn[0]], {"cse": True})


def _rollout(stage: ca.Function, n: int) -> ca.Function:
    """``(x0, m0, u[1×n], θ) → (x[2×n], m[·×n], pos[1×n], T[1×n])``: ``n`` periods of
    ``stage`` (:func:`_stage`; state, memory, position and temperature after each). Every
    length calls the same ``stage`` object: the generated C has its code once."""
    acc = stage.mapaccum(f"pmpc_acc{n}", n, [0, 1], [0, 1])
    x0 = ca.MX.sym("x0", 2)
    m0 = ca.MX.sym("m0", stage.size1_in(1))
    um = ca.MX.sym("u", 1, n)
    thm = ca.MX.sym("theta", 3)
    xs, ms, ps, ts = acc(x0, m0, um, ca.repmat(thm, 1, n))
    return ca.Function(f"pmpc_rollout{n}", [x0, m0, um, thm], [xs, ms, ps, ts],
                       ["x0", "m0", "u", "theta"], ["x", "m", "pos", "T"])


def pmpc_graphs(model: WireModel, settings: Any) -> PmpcGraphs:
    """Build the controller's Functions for ``model`` (symbolic) and ``settings``.

    Parameters
    ----------
    model : WireModel
        The predictor; its symbolic graphs are composed (:meth:`WireModel.symbolic`).
    settings : PhysicsMpcSettings
        Horizon, weights, candidates, limits and the thermal protection (constants of the
        graphs).

    Returns
    -------
    PmpcGraphs
    """
    sym = model.symbolic()
    s = settings
    n = s.horizon
    lengths = tuple(s.candidate_lengths)
    k = 3 + 2 * len(lengths)
    na = len(ALPHAS)
    nm = sym.memory_size
    rho, wc = s.move_weight, s.ceiling_weight
    cap_iterations = 3 * n + 10 if s.qp_iterations is None else int(s.qp_iterations)
    rollouts: dict[int, ca.Function] = {}
    stage = _stage(sym)

    def rollout(length: int) -> ca.Function:
        if length not in rollouts:
            rollouts[length] = _rollout(stage, length)
        return rollouts[length]

    rollout_a = rollout(n).map(na)

    def costs(pos: Any, temp: Any, plans: Any, u_prev: Any, ref: Any, cols: int) -> Any:
        """Σ(pos − r)² + ρ Σ Δu² + w_c Σ max(0, T − T_ceil)² per column (MX)."""
        e = pos - ca.repmat(ref, 1, cols)
        prev = ca.vertcat(ca.repmat(u_prev, 1, cols), plans[: n - 1, :])
        du = plans - prev
        over = ca.fmax(temp - s.t_ceiling, 0.0)
        return (ca.sum1(e * e) + rho * ca.sum1(du * du) + wc * ca.sum1(over * over)).T

    x0 = ca.MX.sym("x0", 2)
    m0 = ca.MX.sym("m0", nm)
    th = ca.MX.sym("theta", 3)
    ref = ca.MX.sym("ref", n)
    u_prev = ca.MX.sym("u_prev")

    # ------------------------------------------------------------ candidates
    plan = ca.MX.sym("plan", n)
    u_hold = ca.MX.sym("u_hold")
    uh = ca.fmin(ca.fmax(u_hold, s.u_min), s.u_max)
    cols = [ca.vertcat(plan[1:], plan[n - 1]), ca.repmat(u_prev, n, 1), ca.repmat(uh, n, 1)]
    for level in (s.u_min, s.u_max):
        for m in lengths:
            cols.append(ca.vertcat(ca.repmat(ca.MX(level), m, 1), ca.repmat(uh, n - m, 1)))
    plans = ca.fmin(ca.fmax(ca.horzcat(*cols), s.u_min), s.u_max)
    # one rollout per plan, except that the "level for m samples, then hold" plans of a
    # level share their common first samples: one chain of max(m) samples at the level,
    # and from its state after m samples the hold's N − m (the same stage on the same
    # inputs: the same values as N samples per plan, at 83 % of the stages by default)
    pos_cols: list[Any] = []
    temp_cols: list[Any] = []
    for col in range(3):
        _, _, pc, tc = rollout(n)(x0, m0, plans[:, col].T, th)
        pos_cols.append(pc.T)
        temp_cols.append(tc.T)
    for li in range(2 if lengths else 0):
        col0 = 3 + li * len(lengths)
        longest = max(range(len(lengths)), key=lambda i: lengths[i])
        m_top = lengths[longest]
        xc, mc, pc, tc = rollout(m_top)(x0, m0, plans[:m_top, col0 + longest].T, th)
        for i, m in enumerate(lengths):
            col = col0 + i
            _, _, pt, tt = rollout(n - m)(xc[:, m - 1], mc[:, m - 1], plans[m:, col].T, th)
            pos_cols.append(ca.vertcat(pc[:m].T, pt.T))
            temp_cols.append(ca.vertcat(tc[:m].T, tt.T))
    pos = ca.horzcat(*pos_cols)
    temp = ca.horzcat(*temp_cols)
    cost_k = costs(pos, temp, plans, u_prev, ref, k)
    candidates = ca.Function(
        "pmpc_candidates", [x0, m0, th, plan, u_prev, u_hold, ref],
        [plans, cost_k, cost_k[0] - s.candidate_margin],
        ["x0", "m0", "theta", "plan", "u_prev", "u_hold", "ref"], ["plans", "cost", "rank0"])

    # ------------------------------------------------------------ Gauss–Newton setup
    u = ca.MX.sym("u", n)
    # the N × N sensitivities by forward recursion over the stage linearisations (as
    # WireModel.rollout_sens, written on MX so the graph stays O(N) nodes):
    # S_j = A_j S_{j−1}, column j = B_j; J_pos[j] = C_j S_j, J_T[j] = S_j[0]
    xs_r, a_r, b_r, pos_s, c_r = sym.rollout_jac(x0, m0, u.T, th)
    temp_s = xs_r[0, :]
    sens = ca.MX(2, n)
    rows_p, rows_t = [], []
    for jj in range(n):
        sens = ca.mtimes(ca.reshape(a_r[:, jj], 2, 2), sens)
        sens[:, jj] = b_r[:, jj]
        rows_p.append(ca.mtimes(c_r[:, jj].T, sens))
        rows_t.append(sens[0, :])
    # both Jacobians are lower triangular (causal): kept sparse, so that JᵀJ costs ≈ N³/3
    # multiply–adds per block instead of the N³ of a dense product; the moves' block is a
    # constant, DᵀD computed here once
    j_pos = ca.vertcat(*rows_p)
    j_t = ca.vertcat(*rows_t)
    over = temp_s.T - s.t_ceiling
    on = over > 0.0
    diff = ca.sparsify(ca.DM(np.eye(n) - np.eye(n, k=-1)))
    sr, sw = math.sqrt(rho), math.sqrt(wc)
    first = ca.vertcat(u_prev, ca.MX(n - 1, 1))
    r_pos = pos_s.T - ref
    r_move = sr * (ca.mtimes(diff, u) - first)
    r_ceil = sw * ca.if_else(on, over, 0.0)
    j_ceil = sw * j_t * ca.repmat(on, 1, n)
    h_gn = (ca.mtimes(j_pos.T, j_pos) + ca.mtimes(j_ceil.T, j_ceil)
            + ca.DM(rho * (diff.T @ diff)))
    g_gn = ca.mtimes(j_pos.T, r_pos) + ca.mtimes(j_ceil.T, r_ceil) + sr * ca.mtimes(diff.T, r_move)
    gn_setup = ca.Function("pmpc_gn_setup", [x0, m0, th, u, u_prev, ref],
                           [ca.densify(h_gn), ca.densify(g_gn)],
                           ["x0", "m0", "theta", "u", "u_prev", "ref"], ["H", "g"])

    # ------------------------------------------------------------ QP
    hq = ca.MX.sym("H", n, n)
    gq = ca.MX.sym("g", n)
    damp = ca.MX.sym("damping")
    # H + damping (diag H + I): the diagonal changed, the rest copied
    hd = hq + ca.diag(damp * (ca.diag(hq) + 1.0))
    lo = s.u_min - u
    hi = s.u_max - u
    d0 = ca.fmin(ca.fmax(0.0, lo), hi)
    grad0 = ca.mtimes(hd, d0) + gq
    act0 = ca.if_else(ca.logic_and(d0 >= hi, grad0 < 0.0), 1.0,
                      ca.if_else(ca.logic_and(d0 <= lo, grad0 > 0.0), -1.0, 0.0))
    scale0 = 1.0 + ca.fmax(ca.mmax(ca.fabs(gq)), 0.0)
    # the first iteration, with the jump (settings' qp_jump): from the start's active set
    # straight to the projection of the equality-constrained minimiser, every bound it
    # clips fixed, where that lowers the objective
    d1, act1, done1 = _qp_update(hd, gq, lo, hi, d0, act0, scale0, jump=bool(s.qp_jump))
    qp_init = ca.Function("pmpc_qp_init", [hq, gq, u, damp],
                          [hd, lo, hi, d1, act1, scale0, done1],
                          ["H", "g", "u", "damping"],
                          ["H_d", "lo", "hi", "d", "active", "scale", "done"])
    qp_iter = _qp_iterations(n, QP_PER_CALL)

    # ------------------------------------------------------------ backtracking trial
    dstep = ca.MX.sym("d", n)
    shifted = ca.MX.sym("shifted")
    alphas = ca.DM(ALPHAS).T
    trials = ca.fmin(ca.fmax(ca.repmat(u, 1, na) + ca.mtimes(dstep, alphas), s.u_min), s.u_max)
    _, _, pos_a, temp_a = rollout_a(x0, m0, ca.reshape(trials, 1, n * na), th)
    cost_a = costs(ca.reshape(pos_a, n, na), ca.reshape(temp_a, n, na), trials, u_prev, ref, na)
    key_a = ca.if_else(shifted > 0.5, cost_a - s.candidate_margin, cost_a)
    trial = ca.Function("pmpc_trial", [x0, m0, th, u, dstep, ref, u_prev, shifted],
                        [trials, cost_a, key_a],
                        ["x0", "m0", "theta", "u", "d", "ref", "u_prev", "shifted"],
                        ["trials", "cost", "key"])

    # ------------------------------------------------------------ conditioning
    th_m = s.thermal
    decay = math.exp(-s.thermal_hold / th_m.tau)
    names = ["u_req", "req_ok", "u_prev", "t_est", "t_ok", "tripped", "fault"]
    u_req, req_ok, up, t_est, t_ok, tripped, fault = (ca.SX.sym(nm_) for nm_ in names)
    ur = ca.if_else(req_ok > 0.5, u_req, up)
    u_s = ca.fmin(ca.fmax(ur, up - s.du_max), up + s.du_max)
    u_c = ca.fmin(ca.fmax(u_s, s.u_min), s.u_max)
    t_now = ca.if_else(t_ok > 0.5, t_est, th_m.t_trip)  # no estimate: assume the worst
    trip = ca.logic_or(t_now >= th_m.t_trip,
                        ca.logic_and(tripped > 0.5, t_now > th_m.t_reenable))
    derate = ca.fmin(ca.fmax((th_m.t_trip - t_now) / (th_m.t_trip - th_m.t_derate), 0.0), 1.0)
    headroom = (th_m.t_trip - t_now * decay) / (1.0 - decay) - th_m.t_amb
    lookahead = ca.sqrt(ca.fmax(headroom, 0.0) * th_m.conductance / th_m.resistance)
    cap = ca.if_else(trip, 0.0, ca.fmin(s.u_max * derate, lookahead))
    uu = ca.fmin(u_c, cap)
    uu = ca.fmax(uu, ca.fmin(s.u_min, cap))
    uu = ca.if_else(fault > 0.5, 0.0, uu)
    uu = ca.fmin(ca.fmax(uu, 0.0), s.u_max)
    condition = ca.Function("pmpc_condition", [u_req, req_ok, up, t_est, t_ok, tripped, fault],
                            [uu, ca.if_else(trip, 1.0, 0.0), cap], names,
                            ["u", "trip", "cap"])

    xs = ca.SX.sym("x", 2)
    ths = ca.SX.sym("theta", 3)
    hold = ca.Function("pmpc_hold", [xs, ths], [sym.hold(xs, ths)], ["x", "theta"], ["u_hold"])
    return PmpcGraphs(candidates, gn_setup, qp_init, qp_iter, trial, condition, hold,
                      n, k, -(-(cap_iterations - 1) // QP_PER_CALL))


def core_source(functions: list[ca.Function], precision: str = "double", *,
                casadi_int: str = "int") -> str:
    """CasADi's C of ``functions`` in one file ``pmpc_core.c`` (shared dependencies once).

    Parameters
    ----------
    functions : list of casadi.Function
    precision : {"double", "float"}
        ``casadi_real``.
    casadi_int : str
        ``casadi_int`` (``"int"`` for the generated C unit; ``""``: CasADi's default, for a
        library loaded with ``casadi.external``).

    Returns
    -------
    str
        The source.
    """
    opts: dict[str, Any] = {"with_header": False, "casadi_real": precision, "verbose": False,
                            "indent": 2}
    if casadi_int:
        opts["casadi_int"] = casadi_int
    cg = ca.CodeGenerator("pmpc_core.c", opts)
    for f in functions:
        cg.add(f)
    with tempfile.TemporaryDirectory(prefix="smampc_pmpc_cg_") as tmp:
        cg.generate(tmp + os.sep)
        return (Path(tmp) / "pmpc_core.c").read_text()


def compiled_functions(functions: list[ca.Function]) -> list[ca.Function]:
    """``functions`` compiled into one shared library (the C of :func:`core_source`, as the
    generated controller has it) and loaded with ``casadi.external``; ``functions``
    unchanged when no compiler is found or compiling fails (the same numbers: the C
    evaluates the same operations in the same order).

    The library is built once per source and kept in the user's cache
    (:func:`smampc._lib.cache.shared_library`, subdirectory ``pmpc-core``): building it takes
    minutes of CPU, loading it a few milliseconds.

    Parameters
    ----------
    functions : list of casadi.Function

    Returns
    -------
    list of casadi.Function
    """
    if find_c_compiler() is None:
        return functions
    source = core_source(functions, "double", casadi_int="")
    out = load_compiled(source, [f.name() for f in functions], stem="pmpc_core",
                        subdir="pmpc-core", flags=("-O2",), libs=("-lm",), timeout=900.0)
    return functions if out is None else out
