"""Physical ranges of the adaptive controller's state (see :mod:`smampc.adaptive`).

A state written from outside — by hand, restored from non-volatile memory, or a restart's
temperature — must not switch a protection off: a temperature estimate below ambient hides a
hot wire from the thermal cap, a negative count of rejected samples delays the sensor-fault
latch, and huge factors make the covariance's trace overflow, after which every step is
refused and the controller is silently dead. :func:`state_ranges` lists, per named slice of
the state vector ``x``, the interval its entries may take; :func:`check_state` raises
:class:`StateRangeError` naming the field, the value and the range. The generated C checks
the same ranges in ``smampc_set_x`` and ``smampc_init`` (``SMAMPC_E_STATE``).

The ranges, and why:

========== ====================================== =============================================
field      range                                  reason
========== ====================================== =============================================
theta,     ``|θ_i| ≤ 1e6``                        ARX coefficients of a mm/A model; beyond it
theta_law                                         the law's products leave the float range
U          ``|u_ij| ≤ 1e6``                       with D below, ``tr P`` stays ≤ 1e26 (finite
D          ``0 < d_j ≤ 1e12`` (``P0_MAX``)        in float32 too); ``D > 0``: P definite
y_hist     ``[y_min, y_max]``, mm                 only validated samples enter the history
du_hist    ``[−u_max, u_max]``, A                 a difference of two applied commands
u_prev     ``[0, u_max]``, A                      an applied command
primed,    ``{0, 1}``                             flags
fault,
tripped
clean_run, integers in ``[0, 1e6]``               counters (clean_run saturates at 1e6)
reject_run
t_est      ``[t_amb, T_hot]``, °C                 the lumped model cannot cool a Joule-heated
                                                  wire below ambient, nor heat it beyond
                                                  ``T_hot = max(t_trip, T_ss(u_max))``, its
                                                  steady state at the largest command
tr_P       ``(0, n·1e12·(1 + (n−1)·1e12)]``       re-derived from U and D anyway
t_excess   ``[0, T_hot − t_amb]``, K              the worst-case start's part of ``t_est``
                                                  (:func:`smampc.safety.start_excess`)
cool_*     :meth:`CoolingLimits.state_ranges          with ``cooling`` set: energies and times
           <smampc.safety.CoolingLimits.state_ranges>` ≥ 0, the learned conductance between the
                                                  prior's equivalent and the most ever
                                                  credited, a 0/1 flag; the estimate's range
                                                  then spans the envelope's ambients
========== ====================================== =============================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smampc.exceptions import StateRangeError

__all__ = [
    "COUNT_MAX",
    "DRIVE_CURRENT_MAX",
    "D_MAX",
    "FACTOR_ABS_MAX",
    "THETA_ABS_MAX",
    "FieldRange",
    "StateRangeError",
    "c_range_constants",
    "check_state",
    "hottest_wire",
    "state_ranges",
]

#: largest |θ_i| (ARX coefficients) a written state may hold
THETA_ABS_MAX = 1e6
#: largest |u_ij| of the UD factor U
FACTOR_ABS_MAX = 1e6
#: largest D entry (the estimator's P0_MAX)
D_MAX = 1e12
#: largest sample counter
COUNT_MAX = 1e6
#: the drive's range, A: the largest current limit ``u_max`` any controller accepts. SMA wires
#: up to 0.5 mm diameter need at most ≈ 4 A to actuate (the paper's wire: 0.85 A); a finite
#: but absurd limit (1e308) would otherwise pass and disarm the clamp
DRIVE_CURRENT_MAX = 5.0


@dataclass(frozen=True)
class FieldRange:
    """The interval one named slice of ``x`` may take.

    Attributes
    ----------
    name : str
        Slice name (:class:`smampc.adaptive.graph.Layout`).
    lo, hi : float
        Bounds (``hi`` may be ``inf``).
    lo_open : bool
        ``lo`` excluded.
    integer : bool
        Entries must be whole numbers.
    unit : str
        For the message.
    """

    name: str
    lo: float
    hi: float
    lo_open: bool = False
    integer: bool = False
    unit: str = ""

    def admits(self, v: float) -> bool:
        """Whether the finite value ``v`` lies in the range.

        Parameters
        ----------
        v : float
            One entry of the slice.

        Returns
        -------
        bool
            False for a non-finite value, one outside ``[lo, hi]`` (``(lo, hi]`` when
            ``lo_open``) or a fraction where integers are required.
        """
        if not math.isfinite(v):
            return False
        if v > self.hi or v < self.lo or (self.lo_open and v == self.lo):
            return False
        return not (self.integer and v != math.floor(v))

    def describe(self) -> str:
        """The range as text, for a message.

        Returns
        -------
        str
            E.g. ``"[0, 0.85] A"`` or ``"integers in [0, 1]"``.
        """
        left = "(" if self.lo_open else "["
        kind = "integers in " if self.integer else ""
        unit = f" {self.unit}" if self.unit else ""
        return f"{kind}{left}{self.lo:g}, {self.hi:g}]{unit}"


def hottest_wire(thermal: Any, u_max: float) -> float:
    """``max(t_trip, T_ss(u_max))``, °C: the hottest temperature the estimate can reach.

    Parameters
    ----------
    thermal : ThermalModel
        Its ``t_amb``, ``t_trip`` (°C), ``resistance`` (Ω/m) and ``conductance`` (W/(m K)).
    u_max : float, A
        The largest current the drive applies.

    Returns
    -------
    float, °C
    """
    t_ss = thermal.t_amb + u_max * u_max * (thermal.resistance / thermal.conductance)
    return float(max(thermal.t_trip, t_ss))


#: Largest code of a protection rule (``smampc.safety.protection.Rule``).
RULE_MAX = 5.0


def state_ranges(settings: Any) -> tuple[FieldRange, ...]:
    """The physical range of every named slice of the adaptive state for ``settings``.

    Parameters
    ----------
    settings : AdaptiveGpcSettings
        Limits (``u_max``, ``y_min``, ``y_max``), orders and the thermal model.

    Returns
    -------
    tuple of FieldRange
        One per named slice of the state (``theta``, ``U``, ``D``, …, ``rule``).
    """
    s = settings
    n = s.n_params
    th = s.thermal
    t_lo, t_hi = th.t_amb, hottest_wire(th, s.u_max)
    cool: tuple[FieldRange, ...] = ()
    lim = getattr(s, "cooling", None)
    if lim is not None:  # the learned model's estimate: any ambient of the envelope, and
        # the hottest steady state of the least conductance it can hold at the lowest ambient
        t_lo = min(t_lo, lim.t_amb_min)
        g_min = lim.conductance_even
        t_hi = max(t_hi, lim.t_trip,
                   lim.t_amb_min + s.u_max * s.u_max * lim.resistance_high / g_min,
                   lim.t_amb_max + s.u_max * s.u_max * lim.resistance_high
                   / lim.conductance_prior)
        units = {"energy": "J/m", "time": "s", "conductance": "W/(m K)", "y_last": "mm",
                 "frozen_run": "s", "inside": ""}
        cool = tuple(FieldRange(f"cool_{name}", lo, hi, integer=(name == "inside"),
                                unit=units[name])
                     for name, lo, hi in lim.state_ranges())
    return (
        FieldRange("theta", -THETA_ABS_MAX, THETA_ABS_MAX),
        FieldRange("U", -FACTOR_ABS_MAX, FACTOR_ABS_MAX),
        FieldRange("D", 0.0, D_MAX, lo_open=True),
        FieldRange("theta_law", -THETA_ABS_MAX, THETA_ABS_MAX),
        # (0 mm is the placeholder of a history that no valid sample has filled yet)
        FieldRange("y_hist", min(s.y_min, 0.0), max(s.y_max, 0.0), unit="mm"),
        FieldRange("du_hist", -s.u_max, s.u_max, unit="A"),
        FieldRange("u_prev", 0.0, s.u_max, unit="A"),
        FieldRange("primed", 0.0, 1.0, integer=True),
        FieldRange("clean_run", 0.0, COUNT_MAX, integer=True),
        FieldRange("reject_run", 0.0, COUNT_MAX, integer=True),
        FieldRange("fault", 0.0, 1.0, integer=True),
        FieldRange("t_est", t_lo, t_hi, unit="°C"),
        FieldRange("tripped", 0.0, 1.0, integer=True),
        FieldRange("tr_P", 0.0, n * D_MAX * (1.0 + (n - 1) * FACTOR_ABS_MAX**2), lo_open=True),
        # the plausibility rules' timers and references (smampc.safety.protection)
        FieldRange("hot_time", 0.0, COUNT_MAX, unit="s"),
        FieldRange("frozen_time", 0.0, COUNT_MAX, unit="s"),
        FieldRange("frozen_y", min(s.y_min, 0.0), max(s.y_max, 0.0), unit="mm"),
        # (the rules' estimate t_est − t_excess: 1 K below ambient for the subtraction's
        # rounding)
        FieldRange("frozen_t0", t_lo - 1.0, t_hi, unit="°C"),
        FieldRange("rule", 0.0, RULE_MAX, integer=True),
        FieldRange("t_excess", 0.0, t_hi - t_lo, unit="K"),
        *cool,
    )


def check_state(x: NDArray[np.float64], layout: Any, settings: Any,
                only: tuple[str, ...] | None = None) -> None:
    """Raise :class:`StateRangeError` for the first entry of ``x`` outside its range.

    Parameters
    ----------
    x : ndarray, shape (NX,)
        The state.
    layout : Layout
        Its slices.
    settings : AdaptiveGpcSettings
        For :func:`state_ranges`.
    only : tuple of str, optional
        Check these slices only (default: every slice the layout has). Slices of the layout
        without a listed range are not checked here (only for finiteness by the caller).
    """
    names = {nm for nm, _, _ in layout.slices}
    for r in state_ranges(settings):
        if r.name not in names or (only is not None and r.name not in only):
            continue
        vals = np.asarray(x[layout[r.name]], dtype=float)
        for i, v in enumerate(vals.tolist()):
            if not r.admits(v):
                where = f"x[{r.name!r}]" if vals.size == 1 else f"x[{r.name!r}][{i}]"
                raise StateRangeError(
                    f"{where}={v!r} is outside the physical range {r.describe()}"
                )


def c_range_constants(settings: Any) -> dict[str, float]:
    """The constants of the generated header's physical ranges (``SMAMPC_*``), for ``settings``.

    Parameters
    ----------
    settings : AdaptiveGpcSettings
        For :func:`state_ranges`.

    Returns
    -------
    dict[str, float]
        ``THETA_ABS_MAX``, ``FACTOR_ABS_MAX``, ``D_MAX``, ``COUNT_MAX``, ``T_EST_MIN``,
        ``T_EST_MAX``, ``TR_P_MAX``, ``U_DRIVE_MAX``, ``RULE_MAX``, and the cooling
        estimate's ``COOL_G_MIN``, ``COOL_G_MAX``, ``COOL_BIG`` (those of the default
        :class:`~smampc.safety.CoolingLimits` when the settings learn none: the header
        always defines them, the checks exist only for the slices the state has).
    """
    from smampc.safety.cooling import CoolingLimits

    r = {f.name: f for f in state_ranges(settings)}
    lim = getattr(settings, "cooling", None) or CoolingLimits()
    cool = {name: (lo, hi) for name, lo, hi in lim.state_ranges()}
    return {
        "THETA_ABS_MAX": THETA_ABS_MAX,
        "FACTOR_ABS_MAX": FACTOR_ABS_MAX,
        "D_MAX": D_MAX,
        "COUNT_MAX": COUNT_MAX,
        "T_EST_MIN": r["t_est"].lo,
        "T_EST_MAX": r["t_est"].hi,
        "TR_P_MAX": r["tr_P"].hi,
        "U_DRIVE_MAX": DRIVE_CURRENT_MAX,
        "RULE_MAX": RULE_MAX,
        "COOL_G_MIN": cool["conductance"][0],
        "COOL_G_MAX": cool["conductance"][1],
        "COOL_BIG": cool["energy"][1],
    }
