"""The adaptive GPC sample as CasADi graphs, in named stages (:mod:`smampc.adaptive.controller`).

One sample of the adaptive controller::

    y ─► validate ─► UD RLS update (nets) ─► model check ─► law Δu ─► u = u_prev + Δu
      ─► slew / clamp / fault ─► u

Each stage is a function of the settings (:class:`~smampc.adaptive.AdaptiveGpcSettings`) and
SX expressions:

=====================================  ==========================================================
stage                                  function
=====================================  ==========================================================
validate the measurement               :func:`validate_measurement`
thermal estimate, trip (protection)    :func:`thermal_estimate`
plausibility, overrun, fault latch     :func:`fault_latch`
cooling learned online (``cooling``)   :func:`cooling_estimate` (the model of the thermal
                                       rules: :func:`protection_model`)
regressor on increments (eq. 15)       :func:`regressor`
UD RLS update with nets (eq. 13)       :func:`estimator_update` (the update itself:
                                       :func:`smampc.identification.ud_update_function`)
model check                            :func:`model_check_expr` (:func:`schur_cohn_check`)
the law's histories                    :func:`law_histories`
law Δu(t) (eq. 41)                     :func:`law_increment` (:mod:`smampc.gpc`)
``u(t) = u(t−1) + Δu(t)`` (erratum)    :func:`increment_command`
slew, limits, thermal cap, fault       :func:`condition_command`
shift the histories (applied Δu)       :func:`shift_histories`
=====================================  ==========================================================

:func:`pre_sample` and :func:`post_sample` compose them around the law, and
:func:`build_adaptive_graph` makes the Functions.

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
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from smampc._lib.ops import SX_PROTECTION_OPS, all_of, recip, smax, smin, tree_reduce, tree_sum
from smampc.exceptions import SettingsError
from smampc.gpc import graph as _g
from smampc.gpc.graph import build_gpc_graph
from smampc.gpc.law import apply_increment
from smampc.identification import RlsFlag, ud_trace, ud_update_function
from smampc.safety.cooling import STATE_NAMES as COOLING_STATE_NAMES
from smampc.safety.cooling import band_clamp, cooling_model, cooling_update, restart_hold
from smampc.safety.protection import (
    Rule,
    elapsed,
    exp_neg,
    plausibility_step,
    thermal_advance,
    thermal_cap,
    trip_next,
)

if TYPE_CHECKING:  # (the settings module imports this one)
    from smampc.adaptive.controller import AdaptiveGpcSettings

__all__ = [
    "A_SUM_MIN",
    "COOLING_SLICES",
    "DIAG_NAMES",
    "P_NAMES",
    "TRACE_SYNC_RTOL",
    "AdaptiveGraph",
    "Layout",
    "Limits",
    "Measurement",
    "PreSample",
    "assemble_state",
    "build_adaptive_graph",
    "carries_trace",
    "condition_command",
    "cooling_estimate",
    "estimator_update",
    "factor_trace",
    "fault_latch",
    "increment_command",
    "law_histories",
    "law_increment",
    "layout_of",
    "model_check_expr",
    "post_sample",
    "pre_sample",
    "protection_model",
    "regressor",
    "schur_cohn_check",
    "schur_cohn_reflections",
    "shift_histories",
    "state_fields",
    "sync_trace",
    "thermal_estimate",
    "validate_measurement",
]

#: the model check's floor on A(1) = 1 + Σa: half the estimator projection's floor
#: (``GainProjection.a_sum_min`` = 1e-3), so a θ projected onto that floor is not on the
#: check's edge either
A_SUM_MIN = 5e-4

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
    """Offsets and sizes of the slices of the flat state vector ``x``.

    Attributes
    ----------
    slices : tuple of (str, int, int)
        ``(name, offset, size)`` per slice, in the order of ``x``.
    """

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
        """The layout as ``[{"name", "offset", "size"}, …]`` (for the C manifest).

        Returns
        -------
        list of dict
            One ``{"name": str, "offset": int, "size": int}`` per slice.
        """
        return [{"name": n, "offset": o, "size": s} for n, o, s in self.slices]


#: the state slices of the online cooling estimate (``AdaptiveGpcSettings.cooling``), in
#: the order of :data:`smampc.safety.cooling.STATE_NAMES`
COOLING_SLICES = tuple(f"cool_{n}" for n in COOLING_STATE_NAMES)


def layout_of(s: AdaptiveGpcSettings) -> Layout:
    """The state layout of the graph for settings ``s`` (with the cooling slices if set).

    Parameters
    ----------
    s : AdaptiveGpcSettings

    Returns
    -------
    Layout
    """
    return _layout(s.na, s.nb, s.delay, cooling=s.cooling is not None)


def _layout(na: int, nb: int, delay: int, cooling: bool = False) -> Layout:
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
        ("frozen_t0", 1),  # rules' estimate (t_est − t_excess) when that run began (°C)
        ("rule", 1),  # reason of the latched fault (smampc.safety.protection.Rule; 0 none)
    ]
    # the worst-case start's part of t_est (K; smampc.safety.protection.start_excess): the
    # plausibility rules judge t_est − t_excess
    sizes.append(("t_excess", 1))
    if cooling:  # the online cooling estimate (smampc.safety.cooling.cooling_update)
        sizes += [(name, 1) for name in COOLING_SLICES]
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
    """The Functions of one adaptive GPC configuration (see the module docstring).

    Attributes
    ----------
    step, pre, post, post_thermal : casadi.Function
        The whole sample, its two halves around the law, and the thermal diagnostics.
    layout : Layout
        Slices of the state ``x``.
    n_w : int
        Length of the reference preview ``w`` (``n2 + 1``).
    p_names, diag_names : tuple of str
        :data:`P_NAMES`, :data:`DIAG_NAMES`.
    trace_carried : bool
        The state's ``tr_P`` is maintained by the step (a trace bound without EFRA); with
        EFRA it is carried unchanged and unused.
    """

    step: Any
    pre: Any
    post: Any
    post_thermal: Any
    layout: Layout
    n_w: int
    p_names: tuple[str, ...]
    diag_names: tuple[str, ...]
    trace_carried: bool = False


def factor_trace(x: Any, layout: Layout, n: int) -> float:
    """tr(U D Uᵀ) = Σ_j d_j (1 + Σ_(i<j) u_ij²) from the state's packed U and D.

    :func:`smampc.identification.ud_trace` on the state's slices, in its order (column by
    column): the order of the step's carried ``tr_P``, of :func:`sync_trace` and of the C
    wrapper's ``sync_trace``, so that all give the same bits.

    Parameters
    ----------
    x : ndarray
        The flat state.
    layout : Layout
        Its slices.
    n : int
        Number of parameters ``na + nb``.

    Returns
    -------
    float
        ``tr P``.
    """
    u = [float(v) for v in x[layout["U"]]]
    d = [float(v) for v in x[layout["D"]][:n]]
    return float(ud_trace(u, d))


#: relative disagreement between the carried tr P and its factors' trace beyond which the
#: carried value is replaced: 0, any disagreement. Every applied update re-derives tr P from
#: the new U and D in :func:`factor_trace`'s order, so a state the step wrote agrees to the bit
#: (and is kept); only a state written by hand (a covariance reset, a restored U or D) differs.
#: (An earlier O(n) rank-one update of the trace drifted by cancellation over long mixed duty,
#: and a small relative tolerance let such a drift stand.)
TRACE_SYNC_RTOL = 0.0


def sync_trace(x: Any, layout: Layout, n: int, rtol: float = TRACE_SYNC_RTOL) -> bool:
    """Make the carried ``tr_P`` of state ``x`` agree with its U and D (in place).

    ``tr_P`` is a cache of the factors' trace that every applied update re-derives; a state
    written by hand (a covariance reset, a restored U or D) would leave it stale until the
    next applied update (held samples carry it unchanged). A carried value within ``rtol``
    (relative) of the factors' trace is kept to the bit.

    Parameters
    ----------
    x : ndarray
        The flat state (changed in place).
    layout : Layout
        Its slices.
    n : int
        Number of parameters ``na + nb``.
    rtol : float
        Relative tolerance (:data:`TRACE_SYNC_RTOL`: any disagreement).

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


# ============================================================================ the sample's stages
# One sample (:func:`build_adaptive_graph` composes them):
#   validate_measurement → thermal_estimate → fault_latch → regressor (eq. 15) →
#   estimator_update (the UD update of smampc.identification) → model_check_expr →
#   law_histories → law_increment (eq. 41, smampc.gpc) ║ increment_command
#   (u = u(t−1) + Δu(t)) → condition_command (slew, floor, clamp; thermal cap; fault) →
#   shift_histories.
# ``pre`` is everything up to the law's inputs, ``post`` everything after the law; the step
# is ``post(pre, law(pre))``. Each stage takes the settings and SX expressions and returns SX
# expressions: building the same expressions in any order gives the same graph (CasADi sorts
# the algorithm from the outputs), so the generated C follows from the stages alone.

State = dict[str, Any]


def state_fields(x: Any, layout: Layout) -> State:
    """The slices of the flat state ``x`` by name (``{"theta": x[…], …}``).

    Parameters
    ----------
    x : casadi.SX
        The flat state vector (length ``layout.size``).
    layout : Layout
        Its slices.

    Returns
    -------
    dict of str to casadi.SX
        One entry per slice, in layout order.
    """
    return {name: x[layout[name]] for name, _, _ in layout.slices}


def assemble_state(fields: State, layout: Layout) -> Any:
    """The flat state vector from its fields, in layout order (the inverse of
    :func:`state_fields`).

    Parameters
    ----------
    fields : dict of str to casadi.SX
        One expression per slice name (vectors or scalars of the slice's size).
    layout : Layout
        The slices.

    Returns
    -------
    casadi.SX
        ``vertcat`` of the fields.
    """
    return ca.vertcat(*[fields[name] for name, _, _ in layout.slices])


@dataclass(frozen=True)
class Limits:
    """The run-time parameter vector ``p`` by name (:data:`P_NAMES`); SX scalars.

    Attributes
    ----------
    u_min, u_max : casadi.SX
        Drive limits, A.
    du_max : casadi.SX
        Slew limit per nominal period, A.
    y_min, y_max : casadi.SX
        Guard band of a plausible measurement, mm.
    dt : casadi.SX
        Measured elapsed time since the previous sample, s.
    """

    u_min: Any
    u_max: Any
    du_max: Any
    y_min: Any
    y_max: Any
    dt: Any

    @classmethod
    def of(cls, p: Any) -> Limits:
        """The entries of ``p`` (order of :data:`P_NAMES`).

        Parameters
        ----------
        p : casadi.SX
            The parameter vector.

        Returns
        -------
        Limits
        """
        return cls(*(p[i] for i in range(len(P_NAMES))))


@dataclass(frozen=True)
class Measurement:
    """Stage 1's result (:func:`validate_measurement`); SX expressions.

    Attributes
    ----------
    valid : casadi.SX
        y finite and inside the guard band.
    y_used : casadi.SX
        y, or the last valid y when invalid, mm.
    y_hist : casadi.SX
        ``y(t−1) … y(t−na−1)``, filled with y at the first valid sample, mm.
    primed, reject_run, clean_run : casadi.SX
        The state's ``primed``, ``reject_run``, ``clean_run`` next.
    """

    valid: Any
    y_used: Any
    y_hist: Any
    primed: Any
    reject_run: Any
    clean_run: Any


def validate_measurement(s: AdaptiveGpcSettings, x: State, y: Any, lim: Limits) -> Measurement:
    """Stage 1, validate: ``y`` finite and inside the guard band ``[y_min, y_max]``.

    An invalid sample is replaced by the last valid one (hold) and never reaches the
    estimator; the first valid sample fills the whole y history; the runs of consecutive
    valid and invalid samples are counted (the valid run saturates at 1e6).

    Parameters
    ----------
    s : AdaptiveGpcSettings
        Settings (``na``).
    x : dict of str to casadi.SX
        The state's fields (:func:`state_fields`).
    y : casadi.SX
        Measurement, mm.
    lim : Limits
        Run-time limits (``y_min``, ``y_max``).

    Returns
    -------
    Measurement
    """
    y_hist = x["y_hist"]
    finite_y = ca.fabs(y) < ca.inf
    valid = ca.logic_and(finite_y, ca.logic_and(y >= lim.y_min, y <= lim.y_max))
    y_used = ca.if_else(valid, y, y_hist[0])
    first = ca.logic_and(valid, ca.logic_not(x["primed"]))
    return Measurement(
        valid=valid,
        y_used=y_used,
        y_hist=ca.if_else(first, ca.repmat(y, s.na + 1, 1), y_hist),
        primed=ca.logic_or(x["primed"], valid),
        reject_run=ca.if_else(valid, 0.0, x["reject_run"] + 1.0),
        clean_run=ca.if_else(valid, smin(x["clean_run"] + 1.0, 1e6), 0.0),
    )


def thermal_estimate(s: AdaptiveGpcSettings, x: State, dt_th: Any) -> tuple[Any, Any]:
    """Stage 1b, protection in seconds: the wire's temperature estimate at this sample.

    :mod:`smampc.safety.protection` on SX, the same rules as the Supervisor's on floats: the
    estimate advanced over the measured elapsed time with the current applied over it, and
    the trip latch.

    Parameters
    ----------
    s : AdaptiveGpcSettings
        Settings (``thermal``).
    x : dict of str to casadi.SX
        The state's fields (``t_est``, ``u_prev``, ``tripped``).
    dt_th : casadi.SX
        The elapsed time to advance by, s (:func:`smampc.safety.protection.elapsed`: an
        invalid clock counts as ``thermal_hold``).

    Returns
    -------
    t_now : casadi.SX
        Estimate, °C.
    tripped : casadi.SX
        The trip latch.
    """
    model = protection_model(s, x)
    t_now = thermal_advance(model, x["t_est"], x["u_prev"], dt_th, SX_PROTECTION_OPS)
    return t_now, trip_next(model, t_now, x["tripped"], SX_PROTECTION_OPS)


def protection_model(s: AdaptiveGpcSettings, x: State) -> Any:
    """The thermal model of the protection rules: ``s.thermal``, or with ``s.cooling`` the
    cooling estimate's (:func:`smampc.safety.cooling.cooling_model` of the state's learned
    conductance ``cool_conductance``: the conservative prior until in-band data prove more).

    Parameters
    ----------
    s : AdaptiveGpcSettings
    x : dict of str to casadi.SX
        The state's fields.

    Returns
    -------
    ThermalModel or LearnedThermal
    """
    if s.cooling is None:
        assert s.thermal is not None  # set in AdaptiveGpcSettings.__post_init__
        return s.thermal
    return cooling_model(s.cooling, x["cool_conductance"], SX_PROTECTION_OPS)


def cooling_estimate(s: AdaptiveGpcSettings, x: State, y: Any, trusted: Any,
                     dt_th: Any) -> dict[str, Any]:
    """Stage 1d (with ``s.cooling``): one sample of the online cooling estimate.

    :func:`smampc.safety.cooling.cooling_update` on SX, the same rule as
    :class:`~smampc.safety.Protection`'s and the Supervisor's on floats: the in-band
    calorimeter of the current applied over the last interval, frozen unless ``trusted``.

    Parameters
    ----------
    s : AdaptiveGpcSettings
        Settings (``cooling``).
    x : dict of str to casadi.SX
        The state's fields (``u_prev``, the ``cool_*`` slices).
    y : casadi.SX
        The raw measurement, mm (read only when ``trusted``).
    trusted : casadi.SX
        The sample is valid and no fault is latched (nor a rule fired) at this sample.
    dt_th : casadi.SX
        The elapsed time, s.

    Returns
    -------
    dict of str to casadi.SX
        The ``cool_*`` slices next (empty without ``s.cooling``).
    """
    if s.cooling is None:
        return {}
    state = tuple(x[name] for name in COOLING_SLICES)
    nxt, _ = cooling_update(s.cooling, state, x["u_prev"], y, dt_th, trusted,
                            SX_PROTECTION_OPS)
    return dict(zip(COOLING_SLICES, nxt, strict=True))


def fault_latch(
    s: AdaptiveGpcSettings, x: State, y: Any, meas: Measurement, t_now: Any, dt_th: Any,
    overrun: Any,
) -> tuple[list[Any], Any, Any, Any]:
    """Stage 1c: the plausibility rules, an overrun, and the latched sensor fault.

    ``latch_after`` consecutive invalid samples, a plausibility rule
    (:func:`smampc.safety.protection.plausibility_step`) or an overrun of the elapsed time
    latch the fault; its reason (a :class:`~smampc.safety.protection.Rule` code,
    ``INVALID`` for invalid samples) is kept until re-armed.

    Parameters
    ----------
    s : AdaptiveGpcSettings
        Settings (``plausibility``, ``latch_after``).
    x : dict of str to casadi.SX
        The state's fields.
    y : casadi.SX
        The raw measurement, mm.
    meas : Measurement
        Stage 1.
    t_now : casadi.SX
        The temperature estimate, °C.
    dt_th : casadi.SX
        The elapsed time of the estimate, s.
    overrun : casadi.SX
        The elapsed time was beyond ``thermal_hold``, not finite or not positive.

    Returns
    -------
    plaus : list of casadi.SX
        ``hot_time, frozen_time, frozen_y, frozen_t0`` next.
    rule : casadi.SX
        The rule that fired at this sample (0: none).
    fault : casadi.SX
        The latch, next.
    reason : casadi.SX
        The latched fault's reason, next.
    """
    assert s.plausibility is not None  # set in AdaptiveGpcSettings.__post_init__
    timers = (x["hot_time"], x["frozen_time"], x["frozen_y"], x["frozen_t0"])
    plaus, rule = plausibility_step(s.plausibility, timers, y, meas.valid, t_now, x["u_prev"],
                                    dt_th, SX_PROTECTION_OPS)
    rule = ca.if_else(overrun, float(Rule.OVERRUN), rule)
    fault = x["fault"]
    fault_next = ca.logic_or(fault, ca.logic_or(meas.reject_run >= s.latch_after, rule > 0.5))
    reason = ca.if_else(fault, x["rule"], ca.if_else(
        fault_next, ca.if_else(rule > 0.5, rule, float(Rule.INVALID)), 0.0))
    return list(plaus), rule, fault_next, reason


def regressor(s: AdaptiveGpcSettings, y_hist: Any, du_hist: Any) -> Any:
    """The identification regressor on increments (eq. 15).

    ``φ(t) = [−Δy(t−1) … −Δy(t−na), Δu(t−1−d) … Δu(t−d−nb)]`` with
    ``Δy(t−i) = y(t−i) − y(t−i−1)``; the target is ``Δy(t) = y(t) − y(t−1)``.

    Parameters
    ----------
    s : AdaptiveGpcSettings
        Settings (``na``, ``nb``, ``delay``).
    y_hist : casadi.SX
        ``y(t−1) … y(t−na−1)``, mm.
    du_hist : casadi.SX
        ``Δu(t−1) … Δu(t−d−nb)``, A.

    Returns
    -------
    casadi.SX
        φ(t), length ``na + nb``.
    """
    return ca.vertcat(
        *[-(y_hist[i - 1] - y_hist[i]) for i in range(1, s.na + 1)],
        *[du_hist[s.delay + j] for j in range(s.nb)],
    )


def estimator_update(
    s: AdaptiveGpcSettings, ud: Any, x: State, phi: Any, dy: Any, do_update: Any,
) -> tuple[State, Any, Any]:
    """Stage 2: the UD RLS update of θ with its safety nets (eq. 13 in UD form).

    ``ud`` is :func:`smampc.identification.ud_update_function` for the settings' nets (the
    covariance law — plain forgetting, trace bound or EFRA — is chosen there); its own gate
    holds the state where ``do_update`` is 0 (one selection per entry). A trace bound without
    EFRA carries ``tr P`` in the state.

    Parameters
    ----------
    s : AdaptiveGpcSettings
        Settings (``nets``).
    ud : casadi.Function
        The update (with ``enable``, and ``tr`` when the trace is carried).
    x : dict of str to casadi.SX
        The state's fields (``theta``, ``U``, ``D``, ``tr_P``).
    phi : casadi.SX
        Regressor (eq. 15).
    dy : casadi.SX
        Target Δy(t).
    do_update : casadi.SX
        1 where the sample may update θ (valid, a clean regressor window, no rule fired).

    Returns
    -------
    fields : dict of str to casadi.SX
        ``theta``, ``U``, ``D``, ``tr_P`` next.
    e : casadi.SX
        Prediction error (NaN where not updated).
    flags : casadi.SX
        :class:`~smampc.identification.RlsFlag` bits (``REJECTED`` where not updated).
    """
    theta, U, D, tr_p = x["theta"], x["U"], x["D"], x["tr_P"]
    if carries_trace(s):
        theta_n, U_n, D_n, e_u, fl_u, tr_n = ud(theta, U, D, phi, dy, do_update, tr_p)
    else:
        theta_n, U_n, D_n, e_u, fl_u = ud(theta, U, D, phi, dy, do_update)
        tr_n = tr_p  # carried unchanged (only a trace bound maintains it)
    e = ca.if_else(do_update, e_u, np.nan)
    flags = ca.if_else(do_update, fl_u, float(RlsFlag.REJECTED))
    return {"theta": theta_n, "U": U_n, "D": D_n, "tr_P": tr_n}, e, flags


def model_check_expr(s: AdaptiveGpcSettings, theta: Any) -> tuple[Any, Any, Any]:
    """Stage 3, the model check: θ finite, A stable with margin, DC gain sign and box.

    The decisions are made without divisions (they sit on the path to the law):
    Schur–Cohn with margin (:func:`schur_cohn_check`), ``A(1) ≥ a_sum_min``,
    ``g_min A(1) ≤ sign·B(1) ≤ g_max A(1)``; a NaN or ±inf propagates into the sums.
    The DC gain and the largest reflection coefficient are diagnostics beside it.

    Parameters
    ----------
    s : AdaptiveGpcSettings
        Settings (``na``, ``nb``, ``max_reflection``, ``dc_gain_min``, ``dc_gain_max``,
        ``gain_sign``).
    theta : casadi.SX
        ``[a1 … a_na, b0 … b_(nb−1)]``.

    Returns
    -------
    ok : casadi.SX
        1 where the model may be used by the law.
    dc : casadi.SX
        ``sign·B(1)/max(A(1), a_sum_min)``, mm/A.
    kmax : casadi.SX
        Largest ``|k_m|``.
    """
    na, nb = s.na, s.nb
    a = [theta[i] for i in range(na)]
    b = [theta[na + i] for i in range(nb)]
    a_sum = 1.0 + tree_sum(a) if na else ca.SX(1.0)
    b_sum = tree_sum(b)
    th_finite = ca.fabs(a_sum + b_sum) < ca.inf
    if na:
        stable, k_abs = schur_cohn_check(a, s.max_reflection)
        kmax = tree_reduce(smax, k_abs, 0.0)
    else:
        stable, kmax = ca.SX(1.0), ca.SX(0.0)
    z_sum = s.gain_sign * b_sum
    dc = z_sum / smax(a_sum, A_SUM_MIN)
    ok = all_of([th_finite, stable, a_sum >= A_SUM_MIN, z_sum >= s.dc_gain_min * a_sum,
                 z_sum <= s.dc_gain_max * a_sum])
    return ok, dc, kmax


def law_histories(s: AdaptiveGpcSettings, y_used: Any, y_hist: Any,
                  du_hist: Any) -> tuple[Any, Any]:
    """The law's histories: ``y(t) … y(t−na)`` and the past increments it needs.

    Parameters
    ----------
    s : AdaptiveGpcSettings
        Settings (``na``, ``nb``, ``delay``).
    y_used : casadi.SX
        y(t) (the last valid one when invalid), mm.
    y_hist, du_hist : casadi.SX
        The state's histories.

    Returns
    -------
    y_past : casadi.SX
        ``y(t), y(t−1) … y(t−na)``, mm.
    du_past : casadi.SX
        ``Δu(t−1) … Δu(t−n_du_past)``, A (:attr:`smampc.gpc.GpcSettings.n_du_past`).
    """
    y_past = ca.vertcat(y_used, y_hist[0:s.na]) if s.na else y_used
    n_dup = _gpc_graph(s).settings.n_du_past
    du_past = du_hist[0:n_dup] if n_dup else ca.SX(0, 1)
    return y_past, du_past


def law_increment(s: AdaptiveGpcSettings, theta: Any, y_past: Any, du_past: Any,
                  w: Any) -> Any:
    """Stage 4, the law: Δu(t), the first move of the closed-form GPC (eq. 41).

    ``law_solver="normal"`` runs the model's difference equations for the step response g
    and the free response f (eqs. 32–36) and solves the normal equations
    ``(GᵀG + λI) x = Gᵀ(w − f)`` for Δu(t) only (:func:`smampc.gpc.graph.first_move_normal`);
    ``"householder"`` uses :func:`smampc.gpc.gpc_graph`'s Diophantine predictor (eqs.
    29–31) and the Householder QR of ``[G; √λI]`` (for ill-conditioned G).

    Parameters
    ----------
    s : AdaptiveGpcSettings
        Settings (orders, horizons, ``move_weight``, ``law_solver``).
    theta : casadi.SX
        The checked model θ.
    y_past, du_past : casadi.SX
        From :func:`law_histories`.
    w : casadi.SX
        Reference preview ``r(t) … r(t+n2)``, mm.

    Returns
    -------
    casadi.SX
        Δu(t), A.

    Raises
    ------
    SettingsError
        ``law_solver`` outside ``{"normal", "householder"}``.
    """
    na, nb, delay, n1, n2 = s.na, s.nb, s.delay, s.n1, s.n2
    if s.law_solver == "householder":
        law = _gpc_graph(s).law(theta=theta, y_past=y_past, du_past=du_past, w=w[n1 : n2 + 1])
        return law["du"]
    if s.law_solver == "normal":
        a_l = [theta[i] for i in range(na)]
        b_l = [theta[na + i] for i in range(nb)]
        g_l = _g.step_response(a_l, b_l, delay, n2)
        f_l = _g.free_response_recursive(a_l, b_l, delay, n1, n2, y_past, du_past)
        rhs = [w[n1 + r] - f_l[r] for r in range(n2 - n1 + 1)]
        return _g.first_move_normal(g_l, n1, n2, s.nu, rhs, s.move_weight, delay=delay)
    raise SettingsError(
        f"law_solver={s.law_solver!r} is outside the allowed set {{'normal', 'householder'}}"
    )


def increment_command(du: Any, u_prev: Any, valid: Any) -> Any:
    """Stage 5, the applied control ``u(t) = u(t−1) + Δu(t)`` (the requested command).

    The paper's summary has ``u_i = u_(i−1) − Δu_i``: an erratum, the increment is added.
    The command is held (``u(t−1)``) when the measurement was rejected or the law returned a
    non-finite increment. The increment itself is :func:`smampc.gpc.law.apply_increment`,
    the one the fixed-model controllers use.

    Parameters
    ----------
    du : casadi.SX
        Δu(t) from the law, A.
    u_prev : casadi.SX
        u(t−1) as applied, A.
    valid : casadi.SX
        The measurement was valid.

    Returns
    -------
    casadi.SX
        The requested u(t), A (before slew, limits and protection).
    """
    du_ok = ca.logic_and(ca.fabs(du) < ca.inf, valid)
    return ca.if_else(du_ok, apply_increment(u_prev, du), u_prev)


def condition_command(
    s: AdaptiveGpcSettings, u_req: Any, u_prev: Any, x: State, fault: Any, lim: Limits,
) -> tuple[Any, Any]:
    """Stage 6, conditioning and protection of the requested command.

    Slew limit relative to the applied command (``du_max`` per nominal period, scaled by the
    measured elapsed time; no slew without a valid clock), a floor ``u_min > 0`` reached at
    the slew rate, the drive's limits, the thermal cap (:func:`smampc.safety.protection
    .thermal_cap`: linear derating and the look-ahead over ``thermal_hold``; 0 while
    tripped), and a latched fault: zero current (protection is not slew-limited and
    overrides ``u_min``, as does a trip's cap of 0).

    Parameters
    ----------
    s : AdaptiveGpcSettings
        Settings (``thermal``, ``dt``, ``thermal_hold``).
    u_req : casadi.SX
        From :func:`increment_command`, A.
    u_prev : casadi.SX
        u(t−1), A.
    x : dict of str to casadi.SX
        Fields of the mid-sample state (``t_est``, ``tripped`` at this sample).
    fault : casadi.SX
        The latched fault at this sample.
    lim : Limits
        Run-time limits (``u_min``, ``u_max``, ``du_max``, ``dt``).

    Returns
    -------
    u : casadi.SX
        The applied command u(t), A, in ``[0, u_max]``.
    cap : casadi.SX
        The thermal cap, A.
    """
    _, slew_ratio, _ = elapsed(lim.dt, s.dt, s.thermal_hold, SX_PROTECTION_OPS)
    budget = smin(lim.du_max, 1e300) * slew_ratio
    u_s = smin(smax(u_req, u_prev - budget), u_prev + budget)
    u_floor = smin(lim.u_min, u_prev + budget)
    u_c = smin(smax(u_s, u_floor), lim.u_max)
    cap = ca.if_else(x["tripped"], 0.0, thermal_cap(protection_model(s, x), x["t_est"],
                                                     lim.u_max, s.thermal_hold,
                                                     SX_PROTECTION_OPS))
    u_t = smin(u_c, cap)
    u = ca.if_else(fault, 0.0, smin(smax(u_t, smin(u_floor, cap)), lim.u_max))
    return u, cap


def shift_histories(s: AdaptiveGpcSettings, y_used: Any, x: State, u: Any) -> State:
    """Stage 7: shift the histories with what was actually applied (anti-windup of Δ).

    The Δu history records ``u(t) − u(t−1)`` as applied, so the integral action of Δ cannot
    wind up at the limits. (Before the first valid sample the y history is a placeholder
    that the first valid sample overwrites whole, so it is shifted unconditionally.)

    Parameters
    ----------
    s : AdaptiveGpcSettings
        Settings (``na``, ``nb``, ``delay``).
    y_used : casadi.SX
        y(t) used, mm.
    x : dict of str to casadi.SX
        Fields of the mid-sample state.
    u : casadi.SX
        The applied command, A.

    Returns
    -------
    dict of str to casadi.SX
        ``y_hist``, ``du_hist``, ``u_prev`` next.
    """
    yh, dh = x["y_hist"], x["du_hist"]
    du_applied = u - x["u_prev"]
    nd = s.nb + s.delay
    return {
        "y_hist": ca.vertcat(y_used, yh[0 : s.na]) if s.na else y_used,
        "du_hist": ca.vertcat(du_applied, dh[0 : nd - 1]) if nd > 1 else du_applied,
        "u_prev": u,
    }


def carries_trace(s: AdaptiveGpcSettings) -> bool:
    """Whether the state's ``tr_P`` is maintained by the step (a trace bound without EFRA).

    Parameters
    ----------
    s : AdaptiveGpcSettings
        Settings (``nets``).

    Returns
    -------
    bool
    """
    assert s.nets is not None  # set in AdaptiveGpcSettings.__post_init__
    return s.nets.trace_bound is not None and s.nets.efra is None


def _gpc_graph(s: AdaptiveGpcSettings) -> Any:
    """The GPC graph of the settings' design (:func:`smampc.gpc.graph.build_gpc_graph`, cached)."""
    return build_gpc_graph(s.gpc)


# ============================================================================ composition
@dataclass(frozen=True)
class PreSample:
    """Everything before the law (the outputs of ``pre``); SX expressions.

    Attributes
    ----------
    x_mid : casadi.SX
        The mid-sample state (θ updated, protection estimate and latches advanced).
    theta_law : casadi.SX
        The model the law uses (the last one that passed the check).
    y_past, du_past : casadi.SX
        The law's histories (:func:`law_histories`).
    gate : casadi.SX
        ``[valid, fault]`` (``post``'s input); ``valid`` and ``fault`` also apart.
    y_used : casadi.SX
        y(t) used, mm.
    e, flags : casadi.SX
        Prediction error and RLS flags (:func:`estimator_update`).
    model_ok, dc, kmax : casadi.SX
        The model check and its diagnostics (:func:`model_check_expr`).
    do_update : casadi.SX
        1 where θ was updated.
    """

    x_mid: Any
    theta_law: Any
    y_past: Any
    du_past: Any
    gate: Any
    valid: Any
    fault: Any
    y_used: Any
    e: Any
    flags: Any
    model_ok: Any
    dc: Any
    kmax: Any
    do_update: Any


def pre_sample(s: AdaptiveGpcSettings, ud: Any, x: Any, y: Any, p: Any) -> PreSample:
    """Stages 1–3 and the law's inputs: validate, protection estimate, θ update, model check.

    Parameters
    ----------
    s : AdaptiveGpcSettings
        Settings.
    ud : casadi.Function
        The UD update (:func:`smampc.identification.ud_update_function`).
    x, y, p : casadi.SX
        State, measurement (mm), run-time limits.

    Returns
    -------
    PreSample
    """
    lay = layout_of(s)
    f = state_fields(x, lay)
    lim = Limits.of(p)
    meas = validate_measurement(s, f, y, lim)
    dt_th, _, overrun = elapsed(lim.dt, s.dt, s.thermal_hold, SX_PROTECTION_OPS)
    t_now, tripped = thermal_estimate(s, f, dt_th)
    # the start's excess decays as the estimate does; the rules judge the heat put in
    model = protection_model(s, f)
    excess = f["t_excess"] * exp_neg(dt_th * model.inv_tau, SX_PROTECTION_OPS)
    plaus, rule, fault, reason = fault_latch(s, f, y, meas, t_now - excess, dt_th, overrun)
    # learning is frozen whenever the validation, a rule or a latched fault doubts y
    cool = cooling_estimate(s, f, y, ca.logic_and(meas.valid, ca.logic_not(fault)), dt_th)
    if s.cooling is not None:  # a trusted in-band position pins the temperature
        t_now, excess = band_clamp(s.cooling, tuple(cool[n] for n in COOLING_SLICES), t_now,
                                   excess, SX_PROTECTION_OPS)
        # after a worst-case start, current waits for a cold start's estimate
        tripped = ca.logic_or(trip_next(model, t_now, f["tripped"], SX_PROTECTION_OPS),
                              restart_hold(s.cooling, excess))
    phi = regressor(s, meas.y_hist, f["du_hist"])
    dy = meas.y_used - meas.y_hist[0]
    # the regressor window y(t) … y(t−na−1) must hold only valid samples
    do_update = ca.logic_and(meas.valid, ca.logic_and(meas.clean_run >= s.na + 2, rule < 0.5))
    est, e, flags = estimator_update(s, ud, f, phi, dy, do_update)
    model_ok, dc, kmax = model_check_expr(s, est["theta"])
    theta_law = ca.if_else(model_ok, est["theta"], f["theta_law"])
    y_past, du_past = law_histories(s, meas.y_used, meas.y_hist, f["du_hist"])
    mid = {
        **f, **est, "theta_law": theta_law, "y_hist": meas.y_hist, "primed": meas.primed,
        "clean_run": meas.clean_run, "reject_run": meas.reject_run, "fault": fault,
        "t_est": t_now, "tripped": tripped, "hot_time": plaus[0], "frozen_time": plaus[1],
        "frozen_y": plaus[2], "frozen_t0": plaus[3], "rule": reason, "t_excess": excess,
        **cool,
    }
    return PreSample(
        x_mid=assemble_state(mid, lay), theta_law=theta_law, y_past=y_past, du_past=du_past,
        gate=ca.vertcat(meas.valid, fault), valid=meas.valid, fault=fault, y_used=meas.y_used,
        e=e, flags=flags, model_ok=model_ok, dc=dc, kmax=kmax, do_update=do_update,
    )


def post_sample(s: AdaptiveGpcSettings, x_mid: Any, du: Any, gate_: Any, y_used: Any,
                p: Any) -> tuple[Any, Any, Any]:
    """Stages 5–7 after the law: ``u = u(t−1) + Δu``, conditioning and protection, shift.

    Parameters
    ----------
    s : AdaptiveGpcSettings
        Settings.
    x_mid : casadi.SX
        The mid-sample state (``pre``'s ``x_mid``).
    du : casadi.SX
        Δu(t) from the law, A.
    gate_ : casadi.SX
        ``[valid, fault]``.
    y_used : casadi.SX
        y(t) used, mm.
    p : casadi.SX
        Run-time limits.

    Returns
    -------
    u : casadi.SX
        The applied command, A.
    x_next : casadi.SX
        The next state.
    thermal : casadi.SX
        ``[estimate °C, cap A, trip flag, reason of a latched fault]``.
    """
    lay = layout_of(s)
    f = state_fields(x_mid, lay)
    lim = Limits.of(p)
    u_req = increment_command(du, f["u_prev"], gate_[0])
    u, cap = condition_command(s, u_req, f["u_prev"], f, gate_[1], lim)
    x_next = assemble_state({**f, **shift_histories(s, y_used, f, u)}, lay)
    return u, x_next, ca.vertcat(f["t_est"], cap, f["tripped"], f["rule"])


def build_adaptive_graph(s: AdaptiveGpcSettings) -> AdaptiveGraph:
    """Build the adaptive-GPC sample graph (called by :class:`smampc.adaptive.AdaptiveGpc`).

    :func:`pre_sample` (validate, protection estimate, UD update, model check), the law
    (:func:`law_increment`, eq. 41) and :func:`post_sample` (``u = u(t−1) + Δu``,
    conditioning, protection, shift), as the Functions ``pre``, ``post``, ``post_thermal``
    and the whole ``step`` (see the module docstring).

    Parameters
    ----------
    s : AdaptiveGpcSettings
        Validated settings (the nets, the thermal model and the plausibility limits set).

    Returns
    -------
    AdaptiveGraph

    Raises
    ------
    SettingsError
        ``s.law_solver`` outside ``{"normal", "householder"}``.
    """
    assert s.nets is not None
    lay = layout_of(s)
    ud = ud_update_function(s.n_params, forgetting=s.forgetting, safety=s.nets, packed=True,
                            with_enable=True, with_trace=carries_trace(s))
    n_w = s.n2 + 1
    x = ca.SX.sym("x", lay.size)
    y = ca.SX.sym("y")
    w = ca.SX.sym("w", n_w)
    p = ca.SX.sym("p", len(P_NAMES))
    pre = pre_sample(s, ud, x, y, p)
    du_law = law_increment(s, pre.theta_law, pre.y_past, pre.du_past, w)
    post_fn, post_thermal_fn = _post_functions(s, lay.size, p)
    u_s, x_s = post_fn(pre.x_mid, du_law, pre.gate, pre.y_used, p)
    th_s = post_thermal_fn(pre.x_mid, du_law, pre.gate, pre.y_used, p)
    u_req = increment_command(du_law, x[lay["u_prev"]], pre.valid)
    diag = ca.vertcat(du_law, u_req, pre.e, pre.flags, pre.do_update, pre.model_ok,
                      pre.valid, pre.fault, pre.dc, pre.kmax, th_s)
    step = ca.Function("smampc_step", [x, y, w, p], [u_s, x_s, diag], ["x", "y", "w", "p"],
                       ["u", "x_next", "diag"], {"cse": True})
    return AdaptiveGraph(
        step=step, pre=_pre_function(pre, x, y, p), post=post_fn, post_thermal=post_thermal_fn,
        layout=lay, n_w=n_w, p_names=P_NAMES, diag_names=DIAG_NAMES,
        trace_carried=carries_trace(s),
    )


_PRE_OUT = ("x_mid", "theta_law", "y_past", "du_past", "gate", "y_used", "e", "flags",
            "model_ok", "dc_gain", "kmax")


def _pre_function(pre: PreSample, x: Any, y: Any, p: Any) -> ca.Function:
    """``smampc_pre(x, y, p) -> (x_mid, theta_law, …)`` from :func:`pre_sample`'s result."""
    outs = [pre.x_mid, pre.theta_law, pre.y_past, pre.du_past, pre.gate, pre.y_used, pre.e,
            pre.flags, pre.model_ok, pre.dc, pre.kmax]
    return ca.Function("smampc_pre", [x, y, p], outs, ["x", "y", "p"], list(_PRE_OUT),
                       {"cse": True})


def _post_functions(s: AdaptiveGpcSettings, nx: int, p: Any) -> tuple[ca.Function, ca.Function]:
    """``smampc_post`` and ``smampc_post_thermal`` on fresh symbols (the halves' second)."""
    xm = ca.SX.sym("x_mid", nx)
    du = ca.SX.sym("du")
    gate_ = ca.SX.sym("gate", 2)
    y_used = ca.SX.sym("y_used")
    u, x_next, thermal = post_sample(s, xm, du, gate_, y_used, p)
    ins = [xm, du, gate_, y_used, p]
    names = ["x_mid", "du", "gate", "y_used", "p"]
    post = ca.Function("smampc_post", ins, [u, x_next], names, ["u", "x_next"], {"cse": True})
    post_thermal = ca.Function("smampc_post_thermal", ins, [thermal], names, ["thermal"],
                               {"cse": True})
    return post, post_thermal
