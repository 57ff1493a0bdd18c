"""Adaptive GPC: identification and the predictive law, one sample end to end (paper Fig. 2).

Every sample :meth:`AdaptiveGpc.step` runs the path of the project's architecture (the
developer guide), in the named stages of :mod:`smampc.adaptive.graph`:

1. **validate** the measurement (finite, inside the guard band ``[y_min, y_max]``); an invalid
   sample is replaced by the last valid one for the law, is never given to the estimator, and
   holds the command; ``latch_after`` consecutive invalid samples latch a fault (zero current
   from that sample on, until :meth:`AdaptiveGpc.rearm`);
2. **update θ** with the Bierman UD RLS and its safety nets (:mod:`smampc.identification`) on
   the incremental regressor of eq. 15 — only when the whole regressor window holds valid
   samples;
3. **check the model**: θ finite, A stable with margin (Schur–Cohn reflection coefficients
   ``|k| ≤ max_reflection``), DC gain sign and magnitude in a box; a model that fails is not
   used — the law keeps the last model that passed;
4. **law**: Δu(t) from the closed-form GPC of eq. 41 (:mod:`smampc.gpc.controller`) or from the
   current-limited QP (:mod:`smampc.gpc.constrained`, OSQP);
5. ``u(t) = u(t−1) + Δu(t)`` (the paper's summary has a minus: erratum), then slew limit,
   thermal protection (the lumped I²R-vs-convection estimate of
   :class:`smampc.safety.ThermalModel`: linear derating, a look-ahead cap over
   ``thermal_hold``, trip with enforced cool-down — decreases for protection are not
   slew-limited) and clamp to ``[u_min, u_max]``; the history of Δu records what was
   *applied* (so the integral action of Δ cannot wind up at the limits).

Steps 1–5 are one CasADi graph (:func:`build_step_function`); Python calls that graph (closed
form) or its two halves around OSQP (``law="qp"``), and code generation turns the very same
graph into C.

Defaults are the paper's tuning: N1 = 4, N2 = 20, Nu = 7, na = 5, nb = 4 (d = 3 so that
N1 = d + 1), λ = 0.25, Ts = 0.1 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.validation import check_finite, check_int, check_range
from smampc.adaptive.graph import (
    A_SUM_MIN,
    COOLING_SLICES,
    DIAG_NAMES,
    P_NAMES,
    AdaptiveGraph,
    build_adaptive_graph,
    schur_cohn_check,
    sync_trace,
)
from smampc.exceptions import InputError, SettingsError, SettingsTypeError
from smampc.gpc.constrained import ConstrainedGpc, OsqpSettings
from smampc.gpc.controller import N2_MAX, NU_MAX
from smampc.gpc.settings import GpcSettings
from smampc.identification import P0_MAX, GainProjection, SafetyNets, batch_arx
from smampc.model import Carima, check_structure
from smampc.safety.cooling import DEFAULT_COOLING, CoolingLimits
from smampc.safety.protection import (
    PlausibilityLimits,
    encode_temperature_record,
    start_excess,
    start_temperature,
)
from smampc.safety.state_ranges import (
    DRIVE_CURRENT_MAX,
    StateRangeError,
    c_range_constants,
    check_state,
    state_ranges,
)
from smampc.safety.thermal import ThermalModel

__all__ = [
    "AdaptiveGpc",
    "AdaptiveGpcSettings",
    "build_step_function",
    "default_start_model",
    "model_check",
]

FloatArray = NDArray[np.float64]

#: the estimator's DC-gain projection box is the model check's box shrunk by this factor
_PROJECTION_MARGIN = 1.01
#: the model check's floor on A(1) (:data:`smampc.adaptive.graph.A_SUM_MIN`)
_A_SUM_MIN = A_SUM_MIN


@dataclass(frozen=True)
class AdaptiveGpcSettings:
    """Settings of :class:`AdaptiveGpc` (frozen, validated). Defaults: the paper's tuning.

    Parameters
    ----------
    na, nb, delay : int
        Model orders and extra dead time (paper: 5, 4, d = 3).
    n1, n2, nu : int
        Cost rows and control horizon (paper: 4, 20, 7): ``1 ≤ n1 ≤ n2 ≤ 100`` and
        ``1 ≤ nu ≤ min(n2 − n1 + 1, 15)`` (:data:`smampc.gpc.N2_MAX`, :data:`~smampc.gpc.NU_MAX`:
        the symbolic build time grows as n2·nu², see :class:`smampc.gpc.GpcSettings`).
    move_weight : float
        GPC's λ (paper: 0.25).
    dt : float
        Sample time, s (0.1 s: the paper does not state it; N2 = 20 then spans the wire's
        2–5 s response).
    forgetting : float
        RLS forgetting factor λ ∈ (0, 1] (eq. 13).
    p0 : float
        Initial covariance ``P0 = p0·I``, in (0, 1e12].
    nets : SafetyNets or None
        Estimator safety nets; ``None`` gives :meth:`SafetyNets.sma_default` for ``na`` with
        ``covariance="trace"`` (the ``O(n²)`` trace bound, not EFRA's ``O(n³)``
        re-factorisation: the step has a 250 ns budget in C), with its DC-gain projection box
        1 % inside the model check's box (see ``dc_gain_min``).
    u_min, u_max : float
        Drive limits, A (0 … 0.85 A), 0 ≤ u_min < u_max ≤ 5 A (the drive's range,
        :data:`smampc.safety.state_ranges.DRIVE_CURRENT_MAX`): the drive can only heat (Joule
        heating goes as I², so a negative current would heat the wire past the thermal
        protection, which caps the command from above). A latched sensor fault and a thermal
        trip cut the current to 0 A even when u_min > 0; from below (a start at 0 A, after a
        fault or a trip) the command climbs to u_min no faster than du_max per sample.
    du_max : float
        Slew limit per sample, A (``inf`` = off).
    y_min, y_max : float
        Guard band of a plausible measurement, mm (the potentiometer spans 0 … 10 mm).
    latch_after : int
        Consecutive invalid samples that latch a fault (≥ 1; at most 3 for a prompt latch).
    max_reflection : float
        Model check: largest admissible Schur–Cohn reflection coefficient, in (0, 1).
    dc_gain_min, dc_gain_max : float
        Model check: box for ``sign · DC gain`` in mm/A.
    gain_sign : {+1, −1}
        Sign of the DC gain (+1: the wire contracts when heated).
    law : {"closed", "qp"}
        Closed-form law (eq. 41, then clamp) or the current-limited QP.
    law_solver : {"normal", "householder"}
        Numerics of the closed-form law: ``"normal"`` (default) computes g and f by the
        model's difference equations and ``Δu(t)`` alone from the normal equations
        ``(GᵀG + λI) x = Gᵀ(w − f)`` (a fraction of the operations; relative error
        ≈ ε·cond); ``"householder"`` uses the Diophantine predictor and the
        Householder QR of ``[G; √λI]`` (error ≈ ε·√cond, for ill-conditioned designs).
    thermal : ThermalModel or None
        Lumped wire model for the in-graph thermal protection (the same estimate, derating,
        look-ahead cap and trip/cool-down as :class:`smampc.safety.Supervisor`); ``None``
        gives :meth:`ThermalModel.sma_default` (the paper's wire in still air at 25 °C — build
        one from the wire's own parameters with :meth:`ThermalModel.from_parameters` for
        poorer cooling or a hotter ambient, see its notes).
    thermal_hold : float
        Look-ahead of the thermal cap, s: the command must keep the estimate below the trip
        if held this long (default 0.35 s, the Supervisor's watchdog age). Also the overrun
        bound: a measured elapsed time (``step(..., dt=)``) beyond it, not finite or not
        positive latches a fault (``thermal_hold ≥ dt``).
    plausibility : PlausibilityLimits or None
        Limits of the plausibility rules of the measurement against the heat put in
        (:class:`smampc.safety.PlausibilityLimits`; ``None``: its defaults).
    cooling : CoolingLimits or None
        Learn the wire's cooling online inside the step graph (and so in its generated C):
        :func:`smampc.safety.cooling.cooling_update`, the same rule as
        :class:`~smampc.safety.Protection` and the Supervisor use; the protection then
        follows the estimate's worst-case model (the conservative prior, h_scale 0.5 at
        the hottest ambient, until in-band data prove more; a trusted in-band position
        bounds the estimate by the band's top, :func:`smampc.safety.cooling.band_clamp`)
        instead of ``thermal``, whose role is then only to fill the fields the default
        needs. The state has the ``cool_*`` slices
        (:data:`smampc.adaptive.graph.COOLING_SLICES`). Opt-in:
        ``cooling=smampc.safety.DEFAULT_COOLING`` (the paper's wire over h_scale 0.5–1.5
        and ambient 10–40 °C) or ``CoolingLimits(...)`` for another wire; default ``None``,
        the fixed ``thermal`` model. Not the default because the conservative prior's
        estimate over-states a wire at the bottom of its stroke by up to ≈ 50 K, where no
        position can pin it: a reference below the band (0.15 mm) or a start from a 0.3 A
        hold with the wire at the bottom latches a false hot-at-bottom fault on the healthy
        nominal wire (after 29 s and 2.9 s); see :mod:`smampc.safety.cooling`.
    osqp : OsqpSettings or None
        Settings of the QP solver (``law="qp"``).
    """

    na: int = 5
    nb: int = 4
    delay: int = 3
    n1: int = 4
    n2: int = 20
    nu: int = 7
    move_weight: float = 0.25
    dt: float = 0.1
    forgetting: float = 0.98
    p0: float = 10.0
    nets: SafetyNets | None = None
    u_min: float = 0.0
    u_max: float = 0.85
    du_max: float = math.inf
    y_min: float = -0.5
    y_max: float = 10.5
    latch_after: int = 3
    max_reflection: float = 0.999
    dc_gain_min: float = 0.5
    dc_gain_max: float = 500.0
    gain_sign: int = 1
    law: Literal["closed", "qp"] = "closed"
    law_solver: Literal["normal", "householder"] = "normal"
    osqp: OsqpSettings | None = field(default=None)
    thermal: ThermalModel | None = None
    thermal_hold: float = 0.35
    plausibility: PlausibilityLimits | None = None
    cooling: CoolingLimits | None = None

    def __post_init__(self) -> None:
        # the checks in the order of the fields; each names the parameter, value and range
        self._check_model_and_horizons()
        self._check_estimator()
        self._check_drive_and_band()
        self._check_model_check()
        self._check_protection()
        self._check_law()
        self._check_nets()

    def _put(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)

    def _check_model_and_horizons(self) -> None:
        """Orders, delay, horizons (capped as in GpcSettings: the symbolic build time grows
        as n2·nu²), GPC's λ and the sample time."""
        put = self._put
        put("na", check_int("na", self.na, 0))
        put("nb", check_int("nb", self.nb, 1))
        put("delay", check_int("delay", self.delay, 0))
        put("n1", check_int("n1", self.n1, 1, N2_MAX))
        put("n2", check_int("n2", self.n2, self.n1, N2_MAX))
        put("nu", check_int("nu", self.nu, 1, min(self.n2 - self.n1 + 1, NU_MAX)))
        put("move_weight", check_range("move_weight", self.move_weight, 0.0, lo_open=True))
        put("dt", check_range("dt", self.dt, 0.0, lo_open=True))

    def _check_estimator(self) -> None:
        """RLS forgetting factor (eq. 13) and initial covariance."""
        self._put("forgetting",
                  check_range("forgetting", self.forgetting, 0.0, 1.0, lo_open=True))
        self._put("p0", check_range("p0", self.p0, 0.0, P0_MAX, lo_open=True))

    def _check_drive_and_band(self) -> None:
        """Drive limits and slew, the measurement's guard band, the fault latch."""
        put = self._put
        put("u_min", check_range("u_min", self.u_min, 0.0))
        put("u_max", check_range("u_max", self.u_max, self.u_min, DRIVE_CURRENT_MAX,
                                 lo_open=True))
        put("du_max", check_range("du_max", self.du_max, 0.0, lo_open=True, finite=False))
        put("y_min", check_range("y_min", self.y_min))
        put("y_max", check_range("y_max", self.y_max, self.y_min, lo_open=True))
        put("latch_after", check_int("latch_after", self.latch_after, 1))

    def _check_model_check(self) -> None:
        """The model check: stability margin, DC-gain box and sign."""
        put = self._put
        put("max_reflection", check_range("max_reflection", self.max_reflection, 0.0, 1.0,
                                          lo_open=True, hi_open=True))
        put("dc_gain_min", check_range("dc_gain_min", self.dc_gain_min, 0.0, lo_open=True))
        put("dc_gain_max",
            check_range("dc_gain_max", self.dc_gain_max, self.dc_gain_min, lo_open=True))
        if isinstance(self.gain_sign, bool) or self.gain_sign not in (-1, 1):
            raise SettingsError(
                f"gain_sign={self.gain_sign!r} is outside the allowed set {{-1, +1}}")
        put("gain_sign", int(self.gain_sign))  # 1.0 → 1 (the projection wants an integer)

    def _check_protection(self) -> None:
        """Thermal look-ahead/overrun bound, plausibility limits, thermal model (defaults)."""
        put = self._put
        put("thermal_hold", check_range("thermal_hold", self.thermal_hold, self.dt))
        if self.plausibility is None:
            put("plausibility", PlausibilityLimits())
        elif not isinstance(self.plausibility, PlausibilityLimits):
            raise SettingsTypeError(
                f"plausibility={self.plausibility!r} must be a PlausibilityLimits")
        if self.cooling is not None and not isinstance(self.cooling, CoolingLimits):
            raise SettingsTypeError(f"cooling={self.cooling!r} must be a CoolingLimits or None")
        if (self.cooling is DEFAULT_COOLING and self.thermal is not None
                and self.thermal != ThermalModel.sma_default()):
            put("cooling", None)  # another wire's model: the default bounds do not apply
        if self.thermal is None:
            put("thermal", ThermalModel.sma_default())
        elif not isinstance(self.thermal, ThermalModel):
            raise SettingsTypeError(f"thermal={self.thermal!r} must be a ThermalModel or None")

    def _check_law(self) -> None:
        """The law, its closed-form numerics and the QP solver's settings."""
        if self.law_solver not in ("normal", "householder"):
            raise SettingsError(
                f"law_solver={self.law_solver!r} is outside the allowed set "
                "{'normal', 'householder'}"
            )
        if self.law not in ("closed", "qp"):
            raise SettingsError(
                f"law={self.law!r} is outside the allowed set {{'closed', 'qp'}}")
        if self.osqp is not None and not isinstance(self.osqp, OsqpSettings):
            raise SettingsTypeError(f"osqp={self.osqp!r} must be an OsqpSettings or None")

    def _check_nets(self) -> None:
        """The estimator's nets: the default, EFRA's bound on p0, and a DC-gain projection
        that agrees with the model check."""
        if self.nets is None:
            self._put("nets", _default_nets(self))
        elif not isinstance(self.nets, SafetyNets):
            raise SettingsTypeError(f"nets={self.nets!r} must be a SafetyNets or None")
        assert self.nets is not None
        if self.nets.efra is not None:
            self.nets.efra.check_p0(self.p0, self.forgetting, what=f"p0={self.p0!r}")
        if self.nets.projection is not None:
            _check_projection_agrees(self.nets.projection, self)

    @property
    def n_params(self) -> int:
        """Length of θ, ``na + nb``."""
        return self.na + self.nb

    @property
    def horizon(self) -> int:
        """Reference preview needed beyond t: ``n2`` samples."""
        return self.n2

    @property
    def gpc(self) -> GpcSettings:
        """The GPC design inside these settings (model sizes, horizons, move weight; no T
        filter), as one :class:`~smampc.gpc.GpcSettings`."""
        return GpcSettings(self.na, self.nb, self.delay, self.n1, self.n2, self.nu,
                           self.move_weight)

    @property
    def limits(self) -> FloatArray:
        """The run-time parameter vector ``p`` of the graph (order of ``P_NAMES``; ``dt`` is
        the nominal period, replaced by the measured elapsed time in ``step(..., dt=)``)."""
        return np.array([self.u_min, self.u_max, self.du_max, self.y_min, self.y_max, self.dt])


def _default_nets(s: AdaptiveGpcSettings) -> SafetyNets:
    """:meth:`SafetyNets.sma_default` with the trace bound, its projection box 1 % inside
    the model check's box.

    A projected θ lies on the projection's edge, and an edge shared with the check would make
    ``model_ok`` flip on 1e-16 differences (seen between the float and double C).
    """
    if s.na < 1:
        return SafetyNets(reject_nonfinite=True)
    return SafetyNets.sma_default(
        s.na,
        sign=s.gain_sign,
        dc_gain_min=s.dc_gain_min * _PROJECTION_MARGIN,
        dc_gain_max=s.dc_gain_max / _PROJECTION_MARGIN,
        covariance="trace",
    )


def _check_projection_agrees(pr: GainProjection, s: AdaptiveGpcSettings) -> None:
    """Raise unless the nets' DC-gain projection agrees with the model check.

    A projection that disagrees with the check would hold θ where the check rejects every
    model: the law would stay on the start-up model, silently.
    """
    if pr.na != s.na:
        raise SettingsError(f"nets.projection.na={pr.na!r} must equal na={s.na!r} (θ = [a, b])")
    if pr.sign != s.gain_sign:
        raise SettingsError(
            f"nets.projection.sign={pr.sign!r} must equal gain_sign={s.gain_sign!r}")
    if not (s.dc_gain_min <= pr.dc_gain_min and pr.dc_gain_max <= s.dc_gain_max):
        raise SettingsError(
            f"nets.projection's DC-gain box [{pr.dc_gain_min!r}, {pr.dc_gain_max!r}] "
            f"must lie inside the model check's [dc_gain_min, dc_gain_max] = "
            f"[{s.dc_gain_min!r}, {s.dc_gain_max!r}] mm/A"
        )


def model_check(model: Carima, settings: AdaptiveGpcSettings) -> tuple[bool, str]:
    """The graph's model check, in plain numpy (for start-up models and for tests).

    The same decisions as :func:`smampc.adaptive.graph.model_check_expr`: θ finite, A stable
    with margin (Schur–Cohn, ``|k| ≤ max_reflection``), ``A(1) ≥`` :data:`A_SUM_MIN`, and
    ``dc_gain_min ≤ sign·B(1)/A(1) ≤ dc_gain_max`` (tested by multiplication).

    Parameters
    ----------
    model : Carima
        The model to check.
    settings : AdaptiveGpcSettings
        ``max_reflection``, ``dc_gain_min``, ``dc_gain_max`` (mm/A), ``gain_sign``.

    Returns
    -------
    ok : bool
    reason : str
        Empty when ``ok``.
    """
    th = model.theta
    if not np.all(np.isfinite(th)):
        return False, "non-finite θ"
    stable, k_abs = schur_cohn_check([float(v) for v in model.a[1:]], settings.max_reflection)
    if not stable:
        kmax = max(k_abs, default=0.0)
        return False, f"A not stable with margin (max |k| ≥ {kmax:.6g})"
    a_sum = float(np.sum(model.a))
    if a_sum < _A_SUM_MIN:
        return False, f"A(1)={a_sum:.3g} below {_A_SUM_MIN:g}"
    z = settings.gain_sign * float(np.sum(model.b))
    dc = z / a_sum
    # as in the graph: the box tested by multiplication, sign·B(1) against g·A(1)
    if not settings.dc_gain_min * a_sum <= z <= settings.dc_gain_max * a_sum:
        return False, (
            f"sign·DC gain={dc:.4g} outside [{settings.dc_gain_min:g}, {settings.dc_gain_max:g}]"
        )
    return True, ""


def _graph(s: AdaptiveGpcSettings) -> AdaptiveGraph:
    assert s.nets is not None and s.thermal is not None  # set in __post_init__
    return build_adaptive_graph(s)


#: ``frozen_y`` of a state without an unchanged run yet: 0 mm, inside every state range (a
#: first sample at exactly 0 mm then continues a run that began at the start estimate; the
#: energy rule needs 25 K above it, above the trip for the worst-case start: harmless)
_NO_RUN_Y = 0.0


def start_model(s: AdaptiveGpcSettings) -> Any:
    """The thermal model the estimate starts (and restarts) with: ``s.thermal``, or with
    ``s.cooling`` its conservative prior (a learned proof is not persisted over a restart).

    Parameters
    ----------
    s : AdaptiveGpcSettings

    Returns
    -------
    ThermalModel or LearnedThermal
    """
    assert s.thermal is not None
    return s.thermal if s.cooling is None else s.cooling.prior()


def _set_temperature(x: FloatArray, lay: Any, thermal: Any, temp: float,
                     excess: float = 0.0) -> None:
    """Start the state's estimate at ``temp`` (°C), ``excess`` K of it the worst-case start's
    assumption (:func:`smampc.safety.start_excess`): trip latch as the estimate says."""
    x[lay["t_est"]] = temp
    x[lay["tripped"]] = float(temp >= thermal.t_trip)
    x[lay["t_excess"]] = excess
    x[lay["frozen_t0"]] = temp - excess
    x[lay["hot_time"]] = 0.0


def _initial_state(graph: AdaptiveGraph, s: AdaptiveGpcSettings, model: Carima,
                   temperature: float | None = None, excess: float | None = None
                   ) -> FloatArray:
    lay = graph.layout
    x = np.zeros(lay.size)
    x[lay["theta"]] = model.theta
    x[lay["D"]] = s.p0
    x[lay["tr_P"]] = s.p0 * s.n_params  # trace of P0 = p0·I (U = I)
    x[lay["theta_law"]] = model.theta
    th = start_model(s)
    # the worst case unless told (smampc.safety.start_temperature): a restart may follow a
    # run at maximum demand, so the trip holds the current at 0 until the estimate cooled
    if temperature is None:
        _set_temperature(x, lay, th, th.t_trip, start_excess(th))
    else:
        _set_temperature(x, lay, th, temperature, 0.0 if excess is None else excess)
    x[lay["frozen_y"]] = _NO_RUN_Y
    if s.cooling is not None:  # nothing learned: the conservative prior
        for name, v in zip(COOLING_SLICES, s.cooling.initial_state(), strict=True):
            x[lay[name]] = v
    return x


class AdaptiveGpc:
    """Adaptive GPC for the SMA wire: UD RLS + GPC law, rebuilt every sample (paper Fig. 2).

    Parameters
    ----------
    initial_model : Carima
        Start-up model (e.g. from :meth:`from_experiment` or :func:`smampc.batch_arx`); its
        sizes must match ``settings`` and it must pass :func:`model_check`.
    settings : AdaptiveGpcSettings, optional
        Tuning, limits and nets (paper defaults).

    Attributes
    ----------
    horizon : int
        Reference preview beyond t required by :meth:`step` (``n2``).
    info : dict of float
        Diagnostics of the latest step (keys of ``DIAG_NAMES`` plus QP status for ``"qp"``).
    x : ndarray
        The flat controller state (θ, U, D, histories, …; see :attr:`layout`). It may be
        written between steps (e.g. a covariance reset ``x[layout["U"]] = 0``,
        ``x[layout["D"]] = p0``): the carried trace ``tr_P`` that the trace bound works on is
        then re-derived from U and D at the next step if it disagrees with them
        (:func:`smampc.adaptive.graph.sync_trace`; the generated C's ``smampc_set_x``
        does the same). A written state must be finite (the next :meth:`step` raises
        ``ValueError`` otherwise, as ``smampc_set_x`` returns ``SMAMPC_E_CONFIG``) and every
        entry inside its physical range (:func:`smampc.safety.state_ranges.state_ranges`: e.g. a
        temperature estimate in ``[t_amb, max(t_trip, T_ss(u_max))]``, non-negative whole
        counters, ``D > 0``); the next :meth:`step` raises
        :class:`smampc.safety.state_ranges.StateRangeError` (a ``ValueError``) naming the field,
        the value and the range otherwise, as ``smampc_set_x`` returns ``SMAMPC_E_STATE``.

    Examples
    --------
    >>> m = Carima([1.0, -0.9], [0.05], delay=0, dt=0.1)
    >>> s = AdaptiveGpcSettings(na=1, nb=1, delay=0, n1=1, n2=10, nu=3, dc_gain_max=10)
    >>> ctrl = AdaptiveGpc(m, s)
    >>> u = ctrl.step(0.0, np.full(11, 1.0))
    >>> 0.0 <= u <= 0.85
    True
    """

    def __init__(self, initial_model: Carima, settings: AdaptiveGpcSettings | None = None) -> None:
        s = AdaptiveGpcSettings() if settings is None else settings
        if not isinstance(s, AdaptiveGpcSettings):
            raise SettingsTypeError(
                f"settings must be AdaptiveGpcSettings, got {type(s).__name__}")
        if not isinstance(initial_model, Carima):
            raise SettingsTypeError(
                f"initial_model must be a Carima, got {type(initial_model).__name__}")
        check_structure("initial_model", initial_model, na=s.na, nb=s.nb, delay=s.delay,
                        wanted="settings ask for")
        ok, reason = model_check(initial_model, s)
        if not ok:
            raise SettingsError(f"initial_model fails the model check: {reason}")
        self.settings = s
        self.initial_model = initial_model
        self.graph = _graph(s)
        self.layout = self.graph.layout
        from smampc.codegen import StepBackend  # lazily: smampc.codegen imports this module

        # the graph's Functions, evaluated as compiled C where a compiler is present, else by
        # CasADi — the same numbers to the bit (``backend`` names the one in use)
        if s.law == "closed":
            self._step_fn = StepBackend(self.graph.step)
        else:
            self._pre_fn, self._post_fn, self._post_thermal_fn = (
                StepBackend(f) for f in (self.graph.pre, self.graph.post, self.graph.post_thermal))
        self._theta_slice = self.layout["theta"]
        self.horizon = s.horizon
        self._p = s.limits
        self._qp: ConstrainedGpc | None = None
        if s.law == "qp":
            self._qp = ConstrainedGpc.from_settings(
                initial_model,
                s.gpc,
                u_min=s.u_min,
                u_max=s.u_max,
                du_max=None if math.isinf(s.du_max) else s.du_max,
                solver=s.osqp,
            )
        self.x = _initial_state(self.graph, s, initial_model)
        self._x_seen = self.x.copy()  # the state as the last step left it (edits are detected)
        self.info: dict[str, float] = {}
        self._log: list[FloatArray] = []
        self._theta_log: list[FloatArray] = []

    # ------------------------------------------------------------------ construction helpers
    @classmethod
    def from_experiment(
        cls, u: ArrayLike, y: ArrayLike, settings: AdaptiveGpcSettings | None = None
    ) -> AdaptiveGpc:
        """Start-up by a short identification phase: batch ARX on (u, y), then adapt.

        Parameters
        ----------
        u : array_like, shape (n,)
            Applied current, A (e.g. :func:`smampc.identification.prbs` around the hold
            current).
        y : array_like, shape (n,)
            Measured position, mm, sample-aligned with ``u``.
        settings : AdaptiveGpcSettings, optional
            Tuning (paper defaults); its orders and delay are those of the fit.

        Returns
        -------
        AdaptiveGpc
            Started on the batch ARX model (:func:`smampc.identification.batch_arx`).
        """
        s = AdaptiveGpcSettings() if settings is None else settings
        fit = batch_arx(
            np.asarray(u, dtype=float), np.asarray(y, dtype=float), s.na, s.nb,
            delay=s.delay, dt=s.dt,
        )
        return cls(fit.model, s)

    # ------------------------------------------------------------------ protocol
    def reset(
        self,
        *,
        temperature: float | None = None,
        age: float = 0.0,
        history: tuple[float, float] | None = None,
    ) -> None:
        """Back to the start-up model, empty histories, no fault; the estimate as told.

        Parameters
        ----------
        temperature : float, °C, optional
            A measured or persisted wire temperature (e.g. from
            :func:`smampc.safety.decode_temperature_record`), ``age`` s old.
        age : float, s
            Age of ``temperature``; the estimate is cooled over it at zero current.
        history : (current A, duration s), optional
            The command the drive has applied up to now (e.g. a hold current for
            ``duration = inf``): the estimate is the worst case advanced over it, and the
            last applied command ``u_prev`` is that current.

        Notes
        -----
        Without ``temperature`` or ``history`` the estimate starts at the worst case, the
        trip temperature (:func:`smampc.safety.start_temperature`): a restart right after a
        run at maximum demand finds the wire as hot as the protection allowed, so the trip
        holds the current at 0 until the estimate has cooled to ``t_reenable`` (≈ 1.4 s for
        the default model), then the derating and look-ahead caps apply. The generated C
        starts the same way (``smampc_init``; ``smampc_thermal_restore``,
        ``smampc_set_temperature``).
        """
        th = start_model(self.settings)
        temp = start_temperature(th, temperature=temperature, age=age, history=history)
        excess = start_excess(th, temperature=temperature, history=history)
        self.x = _initial_state(self.graph, self.settings, self.initial_model, temp, excess)
        if history is not None:
            self.x[self.layout["u_prev"]] = min(max(float(history[0]), self.settings.u_min),
                                                self.settings.u_max)
        self._x_seen = self.x.copy()
        self.info = {}
        self._log.clear()
        self._theta_log.clear()
        if self._qp is not None:
            self._qp.update_model(self.initial_model)
            self._qp.reset()

    def set_temperature_estimate(self, temperature: float) -> None:
        """Set the thermal estimate to ``temperature`` (°C), e.g. a measured one.

        The trip latch follows the new estimate (set at or above ``t_trip``). After
        :meth:`reset` the estimate is the worst case (``t_trip``); a measured temperature
        lets current flow at once.

        Parameters
        ----------
        temperature : float
            Wire temperature, °C.

        Raises
        ------
        StateRangeError
            (a ``ValueError``) ``temperature`` is outside the physical range
            ``[t_amb, max(t_trip, T_ss(u_max))]`` of the thermal model: below ambient it would
            hide a hot wire from the thermal cap.
        """
        t = check_finite("temperature", temperature)
        # the estimate's physical range: never below ambient, never above the hottest the
        # wire can get (smampc.safety.state_ranges); a colder start would hide a hot wire
        r = next(f for f in state_ranges(self.settings) if f.name == "t_est")
        if not r.admits(t):
            raise StateRangeError(
                f"temperature={t!r} is outside the physical range {r.describe()}"
            )
        _set_temperature(self.x, self.layout, start_model(self.settings), t)

    def temperature_record(self, now: float) -> bytes:
        """The estimate as a persisted record valid at time ``now`` (s), for a restart.

        See :func:`smampc.safety.encode_temperature_record` (28 bytes, CRC-32); read it back
        with :func:`smampc.safety.decode_temperature_record` and pass the result to
        :meth:`reset` (``temperature=``, ``age=``). The generated C writes the same bytes
        (``smampc_thermal_save``).

        Parameters
        ----------
        now : float
            Time the record is valid at, s (the caller's clock).

        Returns
        -------
        bytes
            The record.
        """
        return encode_temperature_record(self.temperature_estimate, now)

    @property
    def temperature_estimate(self) -> float:
        """The in-graph thermal estimate of the wire at the last sample, °C."""
        return float(self.x[self.layout["t_est"]][0])

    def rearm(self) -> None:
        """Clear a latched sensor fault (the only way out of it); plausibility timers restart."""
        self.x[self.layout["fault"]] = 0.0
        self.x[self.layout["reject_run"]] = 0.0
        self.x[self.layout["hot_time"]] = 0.0
        self.x[self.layout["frozen_time"]] = 0.0
        self.x[self.layout["frozen_y"]] = _NO_RUN_Y
        self.x[self.layout["rule"]] = 0.0

    def _preview(self, w_future: ArrayLike) -> FloatArray:
        w = np.asarray(w_future, dtype=float).ravel()
        if w.shape[0] < self.graph.n_w:
            raise InputError(
                f"w_future has {w.shape[0]} values; {self.graph.n_w} are needed "
                f"(r(t) … r(t+{self.settings.n2}))"
            )
        return w[: self.graph.n_w]

    def step(self, y: float, w_future: ArrayLike, dt: float | None = None) -> float:
        """One sample: measurement ``y`` (mm) and preview ``w_future[k] = r(t+k)`` → u(t) (A).

        ``dt`` is the measured time since the previous sample (s; default the nominal
        ``settings.dt``): the thermal estimate advances by it and the slew limit scales with
        it; one that is not finite, not positive or beyond ``settings.thermal_hold`` latches
        a fault (an overrun). The generated C takes it as an argument
        (``smampc_step_dt``).

        The command is always finite and inside ``[u_min, u_max]``, whatever ``y`` is (0 A
        while a sensor fault is latched or the thermal protection has tripped). ``w_future``
        needs at least ``n2 + 1`` values (``ValueError`` otherwise); it is flattened and
        values beyond ``r(t+n2)`` are ignored, so a longer reference window can be passed
        as is.

        Parameters
        ----------
        y : float
            Measured position, mm (any value: a non-finite or out-of-band one is rejected).
        w_future : array_like
            Reference preview ``r(t) … r(t+n2)``, mm (at least ``n2 + 1`` values).
        dt : float, optional
            Measured time since the previous sample, s.

        Returns
        -------
        float
            The command u(t), A, in ``[0, u_max]``.

        Raises
        ------
        InputError
            ``w_future`` is too short, or a state written by hand is not finite (a
            :class:`~smampc.exceptions.StateRangeError` if outside its physical range).
        """
        w = self._preview(w_future)
        try:
            y_in = float(y)
        except (TypeError, ValueError):
            y_in = math.nan
        x = self.x
        # (the byte comparison first: a few hundred ns instead of array_equal's microseconds;
        # only when the bytes differ is the value comparison needed)
        if not (type(x) is np.ndarray and x.dtype == np.float64
                and x.tobytes() == self._x_seen.tobytes()) and not np.array_equal(x, self._x_seen):
            self._accept_written_state()
        p = self._p
        if dt is not None:
            p = p.copy()
            try:
                p[-1] = float(dt)
            except (TypeError, ValueError):
                p[-1] = math.nan
        if self._qp is None:
            out = self._step_fn(self.x, y_in, w, p)
            u = float(out[0])
            self.x = np.asarray(out[1], dtype=float).ravel()
            diag = np.asarray(out[2], dtype=float).ravel()
            self.info = dict(zip(DIAG_NAMES, diag.tolist(), strict=True))
            self._log.append(diag)  # a new array every step, the values of ``info``
        else:
            u = self._step_qp(y_in, w, p)
            self._log.append(np.array([self.info[k] for k in DIAG_NAMES]))
        self._x_seen = self.x.copy()
        self._theta_log.append(self.x[self._theta_slice].copy())
        return u

    def _accept_written_state(self) -> None:
        """The state was written since the last step: check it, keep tr P true to U and D."""
        try:
            x = np.array(self.x, dtype=float).ravel()
        except (TypeError, ValueError) as exc:
            raise InputError(f"x must be a real vector of length {self.layout.size}") from exc
        if x.shape != (self.layout.size,):
            raise InputError(f"x has shape {np.shape(self.x)}; ({self.layout.size},) expected")
        bad = [n for n, o, k in self.layout.slices if not np.all(np.isfinite(x[o : o + k]))]
        if bad:
            raise InputError(f"x written by hand is not finite in {bad}: a state must be finite")
        if self.graph.trace_carried:
            lay = self.layout
            # only an edit of U, D or tr_P can make the carried trace stale (re-arming or a
            # temperature start leaves it, and its bits, alone)
            if not all(np.array_equal(x[lay[k]], self._x_seen[lay[k]])
                       for k in ("U", "D", "tr_P")):
                sync_trace(x, lay, self.settings.n_params)
        # every field inside its physical range (StateRangeError names field, value, range)
        check_state(x, self.layout, self.settings)
        self.x = x

    def _step_qp(self, y: float, w: FloatArray, p: FloatArray) -> float:
        assert self._qp is not None
        s = self.settings
        pre = self._pre_fn(self.x, y, p)
        x_mid, th_law, y_past, du_past, gate, y_used = (
            np.asarray(v, dtype=float).ravel() for v in pre[:6]
        )
        e, flags, model_ok, dc, kmax = (float(v) for v in pre[6:])
        if not np.array_equal(th_law, self._qp.theta):
            self._qp.update_model(th_law)
        u_prev = float(x_mid[self.layout["u_prev"]][0])
        if gate[0] > 0.5 and gate[1] < 0.5:
            du = self._qp.increment(y_past, du_past, w[s.n1 : s.n2 + 1], u_prev=u_prev)
            qi = self._qp.last_info
            status = float(qi.status_val) if qi is not None else 0.0
            fallback = float(qi.fallback) if qi is not None else 0.0
        else:
            du, status, fallback = 0.0, 0.0, 0.0
        u_arr, x_next = self._post_fn(x_mid, du, gate, float(y_used[0]), p)
        th = self._post_thermal_fn(x_mid, du, gate, float(y_used[0]), p)
        u = float(u_arr)
        t_est, cap, trip, rule = (float(v) for v in np.asarray(th, dtype=float).ravel())
        self.x = np.asarray(x_next, dtype=float).ravel()
        u_req = u_prev + du if gate[0] > 0.5 else u_prev
        self.info = {
            "du_law": du,
            "u_request": u_req,
            "prediction_error": e,
            "rls_flags": flags,
            "rls_updated": float(not math.isnan(e)),
            "model_ok": model_ok,
            "measurement_ok": float(gate[0]),
            "fault": float(gate[1]),
            "dc_gain": dc,
            "max_reflection": kmax,
            "temperature_estimate": t_est,
            "thermal_cap": cap,
            "thermal_trip": trip,
            "protection_rule": rule,
            "qp_status": status,
            "qp_fallback": fallback,
        }
        return u

    # ------------------------------------------------------------------ inspection
    @property
    def theta(self) -> FloatArray:
        """Current RLS estimate θ(t)."""
        return self.x[self.layout["theta"]].copy()

    @property
    def model(self) -> Carima:
        """The model the law currently uses (the last one that passed the check)."""
        s = self.settings
        return Carima.from_theta(
            self.x[self.layout["theta_law"]], s.na, s.nb, delay=s.delay, dt=s.dt
        )

    @property
    def fault(self) -> bool:
        """Whether a sensor fault is latched."""
        return bool(self.x[self.layout["fault"]][0] > 0.5)

    @property
    def backend(self) -> str:
        """``"compiled"`` or ``"casadi"``: what evaluates the graph now (the step, or for
        ``law="qp"`` the halves around OSQP; :class:`smampc.codegen.StepBackend`,
        ``SMAMPC_BACKEND`` selects)."""
        return (self._step_fn if self.settings.law == "closed" else self._pre_fn).name

    @property
    def u_prev(self) -> float:
        """The last applied command, A."""
        return float(self.x[self.layout["u_prev"]][0])

    def diagnostics(self) -> dict[str, FloatArray]:
        """Per-step log since the last reset: each diagnostic as an array, plus ``theta``.

        Returns
        -------
        dict of str to ndarray
            One array (length: steps since reset) per name of ``DIAG_NAMES``, and
            ``"theta"``, shape (steps, na + nb).
        """
        log = np.array(self._log) if self._log else np.zeros((0, len(DIAG_NAMES)))
        out = {k: log[:, i] for i, k in enumerate(DIAG_NAMES)}
        out["theta"] = (
            np.array(self._theta_log) if self._theta_log else np.zeros((0, self.settings.n_params))
        )
        return out

    def __repr__(self) -> str:
        s = self.settings
        return (
            f"AdaptiveGpc(law={s.law!r}, na={s.na}, nb={s.nb}, d={s.delay}, n1={s.n1}, "
            f"n2={s.n2}, nu={s.nu}, λ={s.move_weight:g}, forgetting={s.forgetting:g})"
        )


def default_start_model(settings: AdaptiveGpcSettings | None = None) -> Carima:
    """A first-order-plus-delay SMA-like start-up model padded to the settings' orders.

    ``A = 1 − 0.98 q⁻¹`` (τ ≈ 5 s at Ts = 0.1 s), ``B = [b0, 0, …]`` with DC gain 10 mm/A,
    the settings' delay and dt: the default initial state of :func:`build_step_function`
    (and so of the generated C) when no identified model is given.

    Parameters
    ----------
    settings : AdaptiveGpcSettings, optional
        Orders, delay and sample time (paper defaults).

    Returns
    -------
    Carima
        The start-up model.
    """
    s = AdaptiveGpcSettings() if settings is None else settings
    a = np.zeros(s.na + 1)
    a[0] = 1.0
    if s.na:
        a[1] = -0.98
    b = np.zeros(s.nb)
    b[0] = 10.0 * float(np.sum(a))
    return Carima(a, b, delay=s.delay, dt=s.dt)


def build_step_function(
    settings: AdaptiveGpcSettings | None = None,
    initial_model: Carima | None = None,
    *,
    constrained: bool = False,
) -> tuple[Any, dict[str, Any]]:
    """The adaptive step as one CasADi Function and its manifest (for code generation).

    Parameters
    ----------
    settings : AdaptiveGpcSettings, optional
        Tuning (paper defaults).
    initial_model : Carima, optional
        Start-up model stored as the initial state ``x0``; default
        :func:`default_start_model` (pole 0.98, DC gain 10 mm/A).
    constrained : bool
        The current-limited variant in C is not generated from this graph; only
        ``False`` is accepted here.

    Returns
    -------
    step : casadi.Function
        ``smampc_step(x, y, w, p) -> (u, x_next, diag)``.
    manifest : dict
        Slices of x, p and diag, sizes, ``x0``, ``p0``.
    """
    if constrained:
        raise SettingsError(
            "constrained=True: the current-limited variant's C step is built by "
            "smampc.codegen.build_constrained_step_function (pre/post halves of this graph "
            "around a dense active-set QP), not by this function"
        )
    s = AdaptiveGpcSettings() if settings is None else settings
    if initial_model is None:
        initial_model = default_start_model(s)
    ok, reason = model_check(initial_model, s)
    if not ok:
        raise SettingsError(f"initial_model fails the model check: {reason}")
    g = _graph(s)
    x0 = _initial_state(g, s, initial_model)
    g_th = start_model(s)
    manifest = {
        "x": g.layout.as_dicts(),
        "p": [{"name": n, "offset": i, "size": 1} for i, n in enumerate(P_NAMES)],
        "diag": [{"name": n, "offset": i, "size": 1} for i, n in enumerate(DIAG_NAMES)],
        "NW": g.n_w,
        "x0": x0.tolist(),
        "p0": [v if math.isfinite(v) else 1e300 for v in s.limits.tolist()],
        # the step maintains x's tr_P (trace bound): smampc_set_x re-derives a stale one
        "trace_carried": g.trace_carried,
        # physical ranges smampc_set_x / smampc_init check (smampc.safety.state_ranges)
        "state_ranges": c_range_constants(s),
        # the thermal model's numbers the C needs to start an estimate (restart API)
        "thermal": {"t_amb": g_th.t_amb, "t_trip": g_th.t_trip, "inv_tau": g_th.inv_tau,
                    "heating_gain": g_th.heating_gain},
    }
    return g.step, manifest
