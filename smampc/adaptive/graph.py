"""The adaptive GPC sample as CasADi graphs (private; see :mod:`smampc.adaptive.controller`).

One sample of the adaptive controller::

    y ─► validate ─► UD RLS update (nets) ─► model check ─► law Δu ─► u = u_prev + Δu
      ─► slew / clamp / fault ─► u

is built here, once for given settings, as SX expressions of a flat state vector ``x``, the
measurement ``y``, the reference preview ``w`` (``w[k] = r(t+k)``, k = 0 … n2) and a vector
of run-time limits ``p``. Three Functions share the graph:

``step(x, y, w, p) -> (u, x_next, diag)``
    the whole sample with the closed-form law — the function Python calls every sample and
    code generation turns into C;
``pre(x, y, p) -> (x_mid, theta_law, y_past, du_past, gate)``
    everything before the law (for the current-limited variant, whose QP is solved by OSQP
    between ``pre`` and ``post``);
``post(x_mid, du, gate, y_used, p) -> (u, x_next)``
    everything after the law (``post_thermal``, same inputs, gives the thermal diagnostics:
    estimate °C, current cap A, trip flag, and the reason of a latched fault).

The protection rules (thermal estimate over the measured elapsed time ``p["dt"]``, trip,
cap, overrun, plausibility) are :mod:`smampc.safety.protection`'s functions on SX, the same ones
the Supervisor and the PID run on floats.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from smampc._lib.ops import all_of, recip, smax, smin, tree_reduce
from smampc.gpc import graph as _g
from smampc.gpc.controller import gpc_graph
from smampc.identification._nets import RlsFlag, SafetyNets
from smampc.identification._symbolic import ud_update_function
from smampc.safety.protection import (
    PlausibilityLimits,
    elapsed,
    plausibility_step,
    thermal_advance,
    thermal_cap,
    trip_next,
)
from smampc.safety.supervisor import ThermalModel

__all__ = [
    "AdaptiveGraph",
    "Layout",
    "build_adaptive_graph",
    "schur_cohn_check",
    "schur_cohn_reflections",
]

#: names and order of the run-time parameter vector ``p`` (``dt``: the measured elapsed time
#: since the previous sample, s — the nominal period unless the caller measures it)
P_NAMES = ("u_min", "u_max", "du_max", "y_min", "y_max", "dt")
#: names and order of the diagnostics vector ``diag``
DIAG_NAMES = (
    "du_law",
    "u_request",
    "prediction_error",
    "rls_flags",
    "rls_updated",
    "model_ok",
    "measurement_ok",
    "fault",
    "dc_gain",
    "max_reflection",
    "temperature_estimate",
    "thermal_cap",
    "thermal_trip",
    "protection_rule",  # reason of the latched fault (Rule code)
)


@dataclass(frozen=True)
class Layout:
    """Offsets and sizes of the slices of the flat state vector ``x``."""

    slices: tuple[tuple[str, int, int], ...]

    @property
    def size(self) -> int:
        """Total length NX of ``x``."""
        last = self.slices[-1]
        return last[1] + last[2]

    def __getitem__(self, name: str) -> slice:
        for n, off, size in self.slices:
            if n == name:
                return slice(off, off + size)
        raise KeyError(name)

    def as_dicts(self) -> list[dict[str, Any]]:
        """The layout as ``[{"name", "offset", "size"}, …]`` (for the C manifest)."""
        return [{"name": n, "offset": o, "size": s} for n, o, s in self.slices]


def _layout(na: int, nb: int, delay: int) -> Layout:
    n = na + nb
    sizes = [
        ("theta", n),  # RLS estimate θ(t)
        ("U", n * (n - 1) // 2),  # UD factor U, packed strictly upper, column by column
        ("D", n),  # UD factor D
        ("theta_law", n),  # last model that passed the check (used by the law)
        ("y_hist", na + 1),  # y(t−1) … y(t−na−1), newest first (mm)
        ("du_hist", nb + delay),  # Δu(t−1) … Δu(t−d−nb), newest first (A)
        ("u_prev", 1),  # u(t−1) as applied (A)
        ("primed", 1),  # 1 once a valid measurement has filled y_hist
        ("clean_run", 1),  # consecutive valid samples (saturates)
        ("reject_run", 1),  # consecutive invalid samples
        ("fault", 1),  # latched sensor fault (cleared only by re-arm)
        ("t_est", 1),  # lumped wire-temperature estimate at the last sample (°C)
        ("tripped", 1),  # thermal trip latched (cool-down to t_reenable in progress)
        ("tr_P", 1),  # trace of P = U D Uᵀ, re-derived from U and D by every update
        # plausibility rules (smampc.safety.protection.plausibility_step)
        ("hot_time", 1),  # s the estimate has been above t_contracted with y near the bottom
        ("frozen_time", 1),  # s y has stayed unchanged while current flowed
        ("frozen_y", 1),  # y of the current unchanged run (mm; 0 before the first sample)
        ("frozen_t0", 1),  # estimate when that run began (°C)
        ("rule", 1),  # reason of the latched fault (smampc.safety.protection.Rule; 0 none)
    ]
    out = []
    off = 0
    for name, size in sizes:
        out.append((name, off, size))
        off += size
    return Layout(tuple(out))


def schur_cohn_reflections(a: list[Any]) -> list[Any]:
    """Reflection coefficients of the monic polynomial ``1 + a1 z⁻¹ + … + a_n z⁻ⁿ``.

    Schur–Cohn (step-down) recursion: ``k_m = a_m^(m)``,
    ``a_i^(m−1) = (a_i^(m) − k_m a_(m−i)^(m)) / (1 − k_m²)``. All roots lie strictly inside
    the unit circle iff every ``|k_m| < 1``. Works on floats and on CasADi SX alike; the
    division is guarded (``1 − k² ≥ 1e-12``) so the expression stays finite — a guarded
    stage has ``|k| ≥ 1`` anyway, which already marks the polynomial unstable.

    Parameters
    ----------
    a : list
        ``[a1, …, a_n]`` (without the leading 1).

    Returns
    -------
    list
        ``[k_n, k_(n−1), …, k_1]``.
    """
    p = [1.0, *a]
    ks: list[Any] = []
    for m in range(len(a), 0, -1):
        k = p[m]
        ks.append(k)
        if isinstance(k, ca.SX):
            den = ca.fmax(1.0 - k * k, 1e-12)
        elif abs(k) >= 1.0:  # unstable: the remaining coefficients are not needed
            break
        else:
            den = 1.0 - k * k
        p = [(p[i] - k * p[m - i]) / den for i in range(m)]
    return ks


def schur_cohn_check(a: list[Any], max_reflection: float) -> tuple[Any, list[Any]]:
    """Stability-with-margin test of ``1 + a1 z⁻¹ + … + a_n z⁻ⁿ`` without dividing by k.

    The same step-down recursion as :func:`schur_cohn_reflections`, written on the
    *unnormalised* stage polynomial ``q``: ``k_m = q_m / q_0`` and
    ``q_i ← (q_0 q_i − q_m q_(m−i)) / q_0``. The test ``|k_m| ≤ k_max`` is made as
    ``|q_m| ≤ k_max q_0`` with ``q_0 > 0``, and the products are formed beside the one
    reciprocal ``1/q_0`` per stage, so a stage costs a multiply, a subtract and a multiply on
    the dependency chain (the normalised form: two divisions). The leading coefficient shrinks
    by ``1 − k_m²`` per stage, as in the normalised form (no overflow, also in float). A NaN
    anywhere makes the test false. Works on floats (stops at the first failed stage) and on
    CasADi SX.

    Parameters
    ----------
    a : list
        ``[a1, …, a_n]`` (without the leading 1).
    max_reflection : float
        ``k_max`` in (0, 1).

    Returns
    -------
    ok : bool or casadi.SX
        All roots inside the circle of radius given by the margin (every ``|k_m| ≤ k_max``).
    k_abs : list
        ``[|k_n|, …, |k_1|]`` (for diagnostics; shorter for floats if a stage failed).
    """
    q: list[Any] = [1.0, *a]
    conds: list[Any] = []
    k_abs: list[Any] = []
    symbolic = any(isinstance(v, ca.SX) for v in a)
    for m in range(len(a), 0, -1):
        q0, qm = q[0], q[m]
        r = recip(q0) if symbolic else 1.0 / q0
        k_abs.append(ca.fabs(qm) * r if symbolic else abs(qm) * r)
        if symbolic:
            # (q0 > 0 needs no test: q0 = 1 at the first stage, and a stage that passes has
            # |k| ≤ k_max < 1, so the next leading coefficient q0(1 − k²) is positive)
            conds.append(ca.fabs(qm) <= max_reflection * q0)
        else:
            if not (abs(qm) <= max_reflection * q0 and q0 > 0.0):
                return False, k_abs
        if m > 1:
            q = [(q0 * q[i] - qm * q[m - i]) * r for i in range(m)]
    if not symbolic:
        return True, k_abs
    ok: Any = conds[0] if conds else ca.SX(1.0)
    for c in conds[1:]:
        ok = ca.logic_and(ok, c)
    return ok, k_abs


@dataclass(frozen=True, eq=False)
class AdaptiveGraph:
    """The Functions of one adaptive GPC configuration (see the module docstring)."""

    step: Any
    pre: Any
    post: Any
    post_thermal: Any
    layout: Layout
    n_w: int
    p_names: tuple[str, ...]
    diag_names: tuple[str, ...]
    #: the state's ``tr_P`` is maintained by the step (a trace bound without EFRA); with EFRA
    #: it is carried unchanged and unused
    trace_carried: bool = False


def factor_trace(x: Any, layout: Layout, n: int) -> float:
    """tr(U D Uᵀ) = Σ_j d_j (1 + Σ_(i<j) u_ij²) from the state's packed U and D.

    Summed in this order (column by column) by :func:`sync_trace` and by the C wrapper's
    ``sync_trace``, so that both give the same bits.
    """
    u = x[layout["U"]]
    d = x[layout["D"]]
    t = 0.0
    k = 0
    for j in range(n):
        c = 1.0
        for _ in range(j):
            c += float(u[k]) * float(u[k])
            k += 1
        t += float(d[j]) * c
    return t


#: relative disagreement between the carried tr P and its factors' trace beyond which the
#: carried value is replaced: 0, any disagreement. Every applied update re-derives tr P from
#: the new U and D in :func:`factor_trace`'s order, so a state the step wrote agrees to the bit
#: (and is kept); only a state written by hand (a covariance reset, a restored U or D) differs.
#: (An earlier O(n) rank-one update of the trace drifted by cancellation — 1e-6 relative after
#: 29 minutes of mixed duty, 0.9 after 46 — and a 0.1 % tolerance let such a drift stand.)
TRACE_SYNC_RTOL = 0.0


def sync_trace(x: Any, layout: Layout, n: int, rtol: float = TRACE_SYNC_RTOL) -> bool:
    """Make the carried ``tr_P`` of state ``x`` agree with its U and D (in place).

    ``tr_P`` is a cache of the factors' trace that every applied update re-derives; a state
    written by hand (a covariance reset, a restored U or D) would leave it stale until the
    next applied update (held samples carry it unchanged). A carried value within ``rtol``
    (relative) of the factors' trace is kept to the bit.

    Returns
    -------
    bool
        True if ``tr_P`` was replaced.
    """
    t = factor_trace(x, layout, n)
    sl = layout["tr_P"]
    carried = float(x[sl][0])
    if abs(carried - t) <= rtol * abs(t):
        return False
    x[sl] = t
    return True


def _tree_sum(xs: list[Any]) -> Any:
    return tree_reduce(lambda p, q: p + q, list(xs), 0.0)


class _SxOps:
    """The operations of :mod:`smampc.safety.protection`'s rules on CasADi SX (selections)."""

    fmin = staticmethod(smin)
    fmax = staticmethod(smax)
    where = staticmethod(ca.if_else)
    and_ = staticmethod(ca.logic_and)
    or_ = staticmethod(ca.logic_or)
    not_ = staticmethod(ca.logic_not)
    sqrt = staticmethod(ca.sqrt)
    fabs = staticmethod(ca.fabs)

    @staticmethod
    def flag(c: Any) -> Any:
        return c


SX_OPS = _SxOps()


def build_adaptive_graph(
    *,
    na: int,
    nb: int,
    delay: int,
    n1: int,
    n2: int,
    nu: int,
    move_weight: float,
    forgetting: float,
    nets: SafetyNets,
    dc_gain_box: tuple[float, float, int],
    max_reflection: float,
    latch_after: int,
    thermal: ThermalModel,
    dt: float,
    thermal_hold: float,
    a_sum_min: float = 1e-3,
    law_solver: str = "normal",
    plausibility: PlausibilityLimits | None = None,
) -> AdaptiveGraph:
    """Build the adaptive-GPC sample graph (called by :class:`smampc.adaptive.AdaptiveGpc`).

    Parameters are those of :class:`smampc.adaptive.AdaptiveGpcSettings`; ``dc_gain_box`` is
    ``(min, max, sign)`` of the model check; ``thermal`` the lumped wire model of
    :class:`smampc.safety.ThermalModel` (the same exact first-order step, derating, look-ahead
    cap and trip/cool-down latch as :class:`smampc.safety.Supervisor`, sample-synchronous with
    nominal period ``dt``, the measured elapsed time ``p["dt"]``, look-ahead and overrun bound
    ``thermal_hold`` s; :mod:`smampc.safety.protection`'s rules, the same functions as the
    Supervisor's). ``plausibility`` holds the limits of the plausibility rules (default
    :class:`~smampc.safety.protection.PlausibilityLimits`). ``law_solver`` picks the closed-form
    law's numerics: ``"normal"`` (default) runs the model's difference equations for g and f
    and solves the normal equations for ``Δu(t)`` only
    (:func:`smampc.gpc.graph.first_move_normal`);
    ``"householder"`` uses :func:`smampc.gpc.gpc_graph`'s Diophantine predictor and the
    Householder QR of ``[G; √λI]`` (more accurate on ill-conditioned G, ≈ 4× the operations).
    """
    n = na + nb
    lay = _layout(na, nb, delay)
    gr = gpc_graph(na, nb, delay, n1, n2, nu, move_weight)
    carry_trace = nets.trace_bound is not None and nets.efra is None
    ud = ud_update_function(
        n, forgetting=forgetting, safety=nets, packed=True, with_enable=True,
        with_trace=carry_trace,
    )
    n_w = n2 + 1
    nx = lay.size
    x = ca.SX.sym("x", nx)
    y = ca.SX.sym("y")
    w = ca.SX.sym("w", n_w)
    p = ca.SX.sym("p", len(P_NAMES))
    u_min, u_max, du_max, y_min, y_max, dt_meas = (p[i] for i in range(len(P_NAMES)))
    plaus = PlausibilityLimits() if plausibility is None else plausibility

    def part(name: str) -> Any:
        return x[lay[name]]

    theta, U, D, theta_law = part("theta"), part("U"), part("D"), part("theta_law")
    y_hist, du_hist = part("y_hist"), part("du_hist")
    u_prev, primed, clean_run = part("u_prev"), part("primed"), part("clean_run")
    reject_run, fault = part("reject_run"), part("fault")

    # 1. validate the measurement: finite and inside the guard band
    finite = ca.fabs(y) < ca.inf
    valid = ca.logic_and(finite, ca.logic_and(y >= y_min, y <= y_max))
    # an invalid sample is replaced by the last valid one (hold), never used by the estimator
    y_used = ca.if_else(valid, y, y_hist[0])
    first = ca.logic_and(valid, ca.logic_not(primed))
    y_hist = ca.if_else(first, ca.repmat(y, na + 1, 1), y_hist)
    primed_next = ca.logic_or(primed, valid)
    reject_next = ca.if_else(valid, 0.0, reject_run + 1.0)
    # protection in seconds (smampc.safety.protection): the thermal estimate advanced by the
    # measured elapsed time with the current applied over it, the trip latch, an overrun
    # of the elapsed time and the plausibility rules latch the fault as invalid samples do
    dt_th, _, overrun = elapsed(dt_meas, dt, thermal_hold, SX_OPS)
    t_now = thermal_advance(thermal, part("t_est"), u_prev, dt_th, SX_OPS)
    tripped_now = trip_next(thermal, t_now, part("tripped"), SX_OPS)
    plaus_next, rule = plausibility_step(
        plaus, (part("hot_time"), part("frozen_time"), part("frozen_y"), part("frozen_t0")),
        y, valid, t_now, u_prev, dt_th, SX_OPS)
    rule = ca.if_else(overrun, 4.0, rule)  # Rule.OVERRUN
    fault_next = ca.logic_or(fault, ca.logic_or(reject_next >= latch_after, rule > 0.5))
    # the reason of the latched fault (Rule code; 5 = INVALID samples), kept until re-armed
    reason_next = ca.if_else(fault, part("rule"),
                             ca.if_else(fault_next, ca.if_else(rule > 0.5, rule, 5.0), 0.0))
    clean_next = ca.if_else(valid, smin(clean_run + 1.0, 1e6), 0.0)

    # 2. UD RLS on increments (eq. 15): φ(t) = [−Δy(t−1) … −Δy(t−na), Δu(t−1−d) … Δu(t−d−nb)]
    phi = ca.vertcat(
        *[-(y_hist[i - 1] - y_hist[i]) for i in range(1, na + 1)],
        *[du_hist[delay + j] for j in range(nb)],
    )
    dy = y_used - y_hist[0]
    # the regressor window y(t) … y(t−na−1) must hold only valid samples
    window_ok = clean_next >= na + 2
    do_update = ca.logic_and(valid, ca.logic_and(window_ok, rule < 0.5))
    # the estimator's own gate holds the state where do_update is 0 (one selection per entry)
    tr_p = part("tr_P")
    if carry_trace:
        theta_next, U_next, D_next, e_u, fl_u, tr_next = ud(theta, U, D, phi, dy, do_update, tr_p)
    else:
        theta_next, U_next, D_next, e_u, fl_u = ud(theta, U, D, phi, dy, do_update)
        tr_next = tr_p  # carried unchanged (only a trace bound maintains it)
    e_out = ca.if_else(do_update, e_u, np.nan)
    flags = ca.if_else(do_update, fl_u, float(RlsFlag.REJECTED))

    # 3. model check: finite, stable (Schur–Cohn with margin), DC gain sign and box — the
    #    decisions without divisions (they sit on the path to the law); dc and kmax are the
    #    diagnostics, computed beside it
    a = [theta_next[i] for i in range(na)]
    b = [theta_next[na + i] for i in range(nb)]
    a_sum = 1.0 + _tree_sum(a) if na else ca.SX(1.0)
    b_sum = _tree_sum(b)
    # finite θ: NaN and ±inf propagate into the sums already formed for the DC gain
    th_finite = ca.fabs(a_sum + b_sum) < ca.inf
    if na:
        stable, k_abs = schur_cohn_check(a, max_reflection)
        kmax = tree_reduce(smax, k_abs, 0.0)
    else:
        stable, kmax = ca.SX(1.0), ca.SX(0.0)
    g_lo, g_hi, sign = dc_gain_box
    z_sum = sign * b_sum
    dc = z_sum / smax(a_sum, a_sum_min)
    model_ok = all_of(
        [th_finite, stable, a_sum >= a_sum_min, z_sum >= g_lo * a_sum, z_sum <= g_hi * a_sum]
    )
    theta_law_next = ca.if_else(model_ok, theta_next, theta_law)

    # 4. the law's histories
    y_past = ca.vertcat(y_used, y_hist[0:na]) if na else y_used
    n_dup = gr.settings.n_du_past
    du_past = du_hist[0:n_dup] if n_dup else ca.SX(0, 1)
    gate = ca.vertcat(valid, fault_next)

    x_mid = ca.vertcat(
        theta_next,
        U_next,
        D_next,
        theta_law_next,
        y_hist,
        du_hist,
        u_prev,
        primed_next,
        clean_next,
        reject_next,
        fault_next,
        t_now,
        tripped_now,
        tr_next,
        *plaus_next,
        reason_next,
    )

    def post_expr(xm: Any, du: Any, gate_: Any, yu: Any) -> tuple[Any, Any, Any]:
        """Command conditioning and the state shift (step 5–6)."""
        valid_, fault_ = gate_[0], gate_[1]
        up = xm[lay["u_prev"]]
        yh = xm[lay["y_hist"]]
        dh = xm[lay["du_hist"]]
        # 5. u = u(t−1) + Δu(t)  (the paper's summary has a minus: erratum); hold when the
        #    measurement was rejected or the law returned a non-finite increment
        du_ok = ca.logic_and(ca.fabs(du) < ca.inf, valid_)
        u_req = ca.if_else(du_ok, up + du, up)
        # slew limit (relative to the applied command, per nominal period scaled by the
        # measured elapsed time; none without a valid clock), then the drive's limits
        _, slew_ratio, _ = elapsed(dt_meas, dt, thermal_hold, SX_OPS)
        budget = smin(du_max, 1e300) * slew_ratio
        u_s = smin(smax(u_req, up - budget), up + budget)
        # a floor u_min > 0 is reached at the slew rate too (after a fault or a trip cut the
        # current to 0, the command ramps back up to u_min instead of jumping)
        u_floor = smin(u_min, up + budget)
        u_c = smin(smax(u_s, u_floor), u_max)
        # thermal protection (smampc.safety.protection, as smampc.safety.Supervisor): the estimate
        # at this sample and the trip latch come from the first half (x_mid); cap the command
        # by linear derating and by the look-ahead over ``thermal_hold``
        t_now = xm[lay["t_est"]]
        tripped = xm[lay["tripped"]]
        cap = ca.if_else(tripped, 0.0, thermal_cap(thermal, t_now, u_max, thermal_hold, SX_OPS))
        u_t = smin(u_c, cap)
        # latched fault: zero current from this sample on (protection is not slew-limited),
        # also below a u_min > 0; a trip's cap of 0 likewise overrides u_min
        u = ca.if_else(fault_, 0.0, smin(smax(u_t, smin(u_floor, cap)), u_max))
        # 6. shift the histories with what was actually applied (anti-windup of Δ)
        du_applied = u - up
        # (before the first valid sample the history is a placeholder that the first valid
        # sample overwrites whole, so it is shifted unconditionally)
        yh_next = ca.vertcat(yu, yh[0:na]) if na else yu
        nd = nb + delay
        dh_next = ca.vertcat(du_applied, dh[0 : nd - 1]) if nd > 1 else du_applied
        xn = ca.vertcat(
            xm[lay["theta"]],
            xm[lay["U"]],
            xm[lay["D"]],
            xm[lay["theta_law"]],
            yh_next,
            dh_next,
            u,
            xm[lay["primed"]],
            xm[lay["clean_run"]],
            xm[lay["reject_run"]],
            xm[lay["fault"]],
            t_now,
            tripped,
            xm[lay["tr_P"]],
            xm[lay["hot_time"]],
            xm[lay["frozen_time"]],
            xm[lay["frozen_y"]],
            xm[lay["frozen_t0"]],
            xm[lay["rule"]],
        )
        return u, xn, ca.vertcat(t_now, cap, tripped, xm[lay["rule"]])

    # the closed-form law on the checked model
    if law_solver == "householder":
        law = gr.law(theta=theta_law_next, y_past=y_past, du_past=du_past, w=w[n1 : n2 + 1])
        du_law = law["du"]
    elif law_solver == "normal":
        a_l = [theta_law_next[i] for i in range(na)]
        b_l = [theta_law_next[na + i] for i in range(nb)]
        g_l = _g.step_response(a_l, b_l, delay, n2)
        f_l = _g.free_response_recursive(a_l, b_l, delay, n1, n2, y_past, du_past)
        rhs = [w[n1 + r] - f_l[r] for r in range(n2 - n1 + 1)]
        du_law = _g.first_move_normal(g_l, n1, n2, nu, rhs, move_weight, delay=delay)
    else:
        raise ValueError(
            f"law_solver={law_solver!r} is outside the allowed set {{'normal', 'householder'}}"
        )
    du_sym = ca.SX.sym("du")
    gate_sym = ca.SX.sym("gate", 2)
    xm_sym = ca.SX.sym("x_mid", nx)
    y_used_sym = ca.SX.sym("y_used")
    u_post, x_post, th_post = post_expr(xm_sym, du_sym, gate_sym, y_used_sym)
    post = ca.Function(
        "smampc_post",
        [xm_sym, du_sym, gate_sym, y_used_sym, p],
        [u_post, x_post],
        ["x_mid", "du", "gate", "y_used", "p"],
        ["u", "x_next"],
        {"cse": True},
    )
    post_thermal = ca.Function(
        "smampc_post_thermal",
        [xm_sym, du_sym, gate_sym, y_used_sym, p],
        [th_post],
        ["x_mid", "du", "gate", "y_used", "p"],
        ["thermal"],
        {"cse": True},
    )
    pre = ca.Function(
        "smampc_pre",
        [x, y, p],
        [x_mid, theta_law_next, y_past, du_past, gate, y_used, e_out, flags, model_ok, dc, kmax],
        ["x", "y", "p"],
        [
            "x_mid",
            "theta_law",
            "y_past",
            "du_past",
            "gate",
            "y_used",
            "e",
            "flags",
            "model_ok",
            "dc_gain",
            "kmax",
        ],
        {"cse": True},
    )
    u_s, x_s = post(x_mid, du_law, gate, y_used, p)
    th_s = post_thermal(x_mid, du_law, gate, y_used, p)
    u_req_s = ca.if_else(ca.logic_and(ca.fabs(du_law) < ca.inf, valid), u_prev + du_law, u_prev)
    diag = ca.vertcat(
        du_law, u_req_s, e_out, flags, do_update, model_ok, valid, fault_next, dc, kmax, th_s
    )
    step = ca.Function(
        "smampc_step",
        [x, y, w, p],
        [u_s, x_s, diag],
        ["x", "y", "w", "p"],
        ["u", "x_next", "diag"],
        {"cse": True},
    )
    return AdaptiveGraph(
        step=step,
        pre=pre,
        post=post,
        post_thermal=post_thermal,
        layout=lay,
        n_w=n_w,
        p_names=P_NAMES,
        diag_names=DIAG_NAMES,
        trace_carried=carry_trace,
    )
