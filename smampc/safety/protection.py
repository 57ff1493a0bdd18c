"""Protection rules written once, for every controller, the Supervisor and the generated C.

The rules of the safety layer that act on the wire's temperature and on the measurement's
plausibility are written here a single time, as functions of scalars that work on Python
floats and on CasADi ``SX`` expressions alike. The operations they need beyond ``+ − × /``
and comparisons come in through an *ops* object: :data:`FLOAT_OPS`
(:class:`smampc._lib.ops.FloatProtectionOps`, plain ``math``, used by
:class:`~smampc.safety.ThermalModel`, the :class:`~smampc.safety.Supervisor` and
:class:`Protection`) or the CasADi ops of the adaptive step graph (so the generated C holds
the very same rules).

Rules
-----
* thermal estimate (:func:`thermal_advance`): the lumped heat balance of
  :class:`~smampc.safety.ThermalModel` advanced by the *measured* elapsed time with the current
  actually applied: ``T ← T_ss(u) + (T − T_ss(u)) e^(−dt/τ)``. ``e^(−x)`` is
  :func:`exp_neg`, built from additions and multiplications only (scaling by 2⁻⁸, a
  degree-12 Taylor polynomial, eight squarings), so Python, the host C and a Cortex-M4 build
  give the same bits wherever the compiler does not fuse multiply–adds (relative error
  against ``math.exp`` ≤ 1e-13 in double);
* trip latch with enforced cool-down (:func:`trip_next`) and the current cap
  (:func:`thermal_cap`): linear derating and the look-ahead bound over the hold time;
* loop overrun (:func:`elapsed`): an elapsed time that is not finite, not positive or beyond
  the bound latches a fault (the thermal look-ahead covers a command held at most that long);
* plausibility of the measurement against the heat put in (:func:`plausibility_step`):
  a wire whose estimate is above the temperature where it must be contracted while the
  position stays near the bottom (an exact 0 mm, a 0/1-code flicker, a broken wire);
  a position that does not move while the estimate rises by a stated amount into the range
  where the wire must be contracted (energy in without position change: a stuck wiper while
  the command heats); optionally, a position without any variance while current flows (off
  by default: a noise-free simulated sensor at rest has none).

Restart
-------
:func:`start_temperature` gives the estimate a controller starts from: the worst case (the
trip temperature, so that a restart after a hot run cools down before current flows) unless
a measured or persisted temperature, or the command history applied, is given.
:func:`start_excess` gives the part of that start which is an assumption rather than heat put in
(the worst case's height above the model's ambient, decaying as the estimate does): the
hot-at-bottom and energy rules judge the estimate without it (see :func:`start_excess`).
:func:`encode_temperature_record` / :func:`decode_temperature_record` define the persisted
format (:data:`RECORD_SIZE` bytes, little-endian: magic ``b"SMAT"``, version, temperature °C,
time stamp s, CRC-32 of the preceding bytes); the generated C reads and writes the same
bytes (``smampc_thermal_save`` / ``smampc_thermal_restore``).
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from typing import Any

from smampc._lib.ops import FLOAT_PROTECTION_OPS, FloatProtectionOps
from smampc._lib.validation import check_range
from smampc.exceptions import SettingsError
from smampc.safety.state_ranges import DRIVE_CURRENT_MAX

__all__ = [
    "FLOAT_OPS",
    "RECORD_SIZE",
    "UNPOWERED",
    "FloatOps",
    "PlausibilityLimits",
    "Protection",
    "Rule",
    "decode_temperature_record",
    "elapsed",
    "encode_temperature_record",
    "exp_neg",
    "plausibility_step",
    "start_excess",
    "start_temperature",
    "thermal_advance",
    "thermal_cap",
    "trip_next",
]


# ============================================================================ ops
#: The float ops of the rules (:class:`smampc._lib.ops.FloatProtectionOps`; ``fmin``/``fmax`` as
#: the selections of the step graph: a NaN in the first argument gives the second).
FloatOps = FloatProtectionOps
FLOAT_OPS = FLOAT_PROTECTION_OPS

# ============================================================================ exp(−x)
#: e^(−x) is evaluated on x clipped to [0, EXP_X_MAX]: e^(−40) ≈ 4e-18 is 0 for every use
EXP_X_MAX = 40.0
#: scaling by 2^−EXP_SQUARINGS (exact), then as many squarings
EXP_SQUARINGS = 8
#: Taylor degree of e^(−y) for y ≤ 40/256: truncation ≤ y¹³/13! ≈ 5e-21
EXP_DEGREE = 12
_EXP_COEFFS = tuple((-1.0) ** k / math.factorial(k) for k in range(EXP_DEGREE + 1))


def exp_neg(x: Any, ops: Any = FLOAT_OPS) -> Any:
    """``e^(−x)`` for ``x ≥ 0`` from additions and multiplications only.

    ``x`` is clipped to ``[0, 40]`` (a NaN gives ``e^0 = 1``), scaled by ``2⁻⁸``, the
    exponential of the small argument is a degree-12 Taylor polynomial in Horner form and is
    squared eight times. Relative error against ``math.exp`` ≤ 1e-13 in double (≈ 2e-5 in
    float: 256 roundings compound); the same operations in the same order in Python and C,
    so the results agree to the bit on any IEEE-754 target that does not contract
    multiply–adds (the generated C is compiled without ``-ffp-contract=fast`` on the
    double build; on a single-precision FPU with FMA contraction, the float build differs
    from Python by that float tolerance).

    Parameters
    ----------
    x : float or casadi.SX
        The exponent's magnitude, ≥ 0 (clipped to ``[0, 40]``).
    ops : FloatProtectionOps or the step graph's CasADi ops
        The operations beyond ``+ − × /`` (default the float ones, :data:`FLOAT_OPS`).

    Returns
    -------
    float or casadi.SX
        ``e^(−x)``.
    """
    xc = ops.fmin(ops.fmax(x, 0.0), EXP_X_MAX)
    y = xc * (1.0 / (1 << EXP_SQUARINGS))
    acc: Any = _EXP_COEFFS[EXP_DEGREE]
    for k in range(EXP_DEGREE - 1, -1, -1):
        acc = _EXP_COEFFS[k] + y * acc
    for _ in range(EXP_SQUARINGS):
        acc = acc * acc
    return acc


# ============================================================================ thermal
def thermal_advance(model: Any, temperature: Any, current: Any, dt: Any,
                    ops: Any = FLOAT_OPS) -> Any:
    """Temperature estimate (°C) after ``current`` (A) held for ``dt`` (s) from ``temperature``.

    ``T_ss + (T − T_ss) e^(−dt/τ)`` with ``T_ss = T_amb + I² R'/G'`` — the exact solution of
    :class:`~smampc.safety.ThermalModel`'s heat balance for a constant current, with
    :func:`exp_neg`. ``model`` is a ThermalModel (its ``t_amb``, ``heating_gain = R'/G'`` and
    ``inv_tau = 1/τ``).

    Parameters
    ----------
    model : ThermalModel
        Or any object with ``t_amb`` (°C), ``heating_gain`` (K/A²) and ``inv_tau`` (1/s).
    temperature : float or casadi.SX, °C
        The estimate at the start of the hold.
    current : float or casadi.SX, A
        The current held.
    dt : float or casadi.SX, s
        The hold, ≥ 0.
    ops : FloatProtectionOps or the step graph's CasADi ops
        The operations beyond ``+ − × /`` (default the float ones, :data:`FLOAT_OPS`).

    Returns
    -------
    float or casadi.SX, °C
        The estimate at the end of the hold.
    """
    t_ss = model.t_amb + current * current * model.heating_gain
    return t_ss + (temperature - t_ss) * exp_neg(dt * model.inv_tau, ops)


def hold_constants(model: Any, hold: float, ops: Any = FLOAT_OPS) -> tuple[Any, Any]:
    """``(e^(−hold/τ), 1/(1 − e^(−hold/τ)))`` for the look-ahead cap.

    Floats when the model's ``inv_tau`` is a number (a fixed model: the graph gets
    constants); expressions in ``ops`` when it is one (a learned model).

    Parameters
    ----------
    model : ThermalModel
        Its ``inv_tau`` (1/s) is a number or an expression.
    hold : float, s
        The hold the look-ahead covers.
    ops : FloatProtectionOps or the step graph's CasADi ops
        The operations beyond ``+ − × /`` (default the float ones, :data:`FLOAT_OPS`).

    Returns
    -------
    decay : float or casadi.SX
        ``e^(−hold/τ)``.
    inv_one_minus : float or casadi.SX
        ``1/(1 − e^(−hold/τ))`` (``inf`` for a zero hold of a fixed model).
    """
    if isinstance(model.inv_tau, (int, float)):
        decay = exp_neg(hold * model.inv_tau)
        one_minus = 1.0 - decay
        return decay, (1.0 / one_minus if one_minus > 0.0 else math.inf)
    decay = exp_neg(hold * model.inv_tau, ops)
    return decay, 1.0 / (1.0 - decay)


def thermal_cap(model: Any, temperature: Any, u_max: Any, hold: float,
                ops: Any = FLOAT_OPS) -> Any:
    """Largest current (A) the thermal rules allow at estimate ``temperature`` (°C).

    The smaller of the linear derating ``u_max · clip((t_trip − T)/(t_trip − t_derate), 0, 1)``
    and the look-ahead bound: the current that, held for ``hold`` s, keeps the estimate
    ≤ ``t_trip``, ``I² ≤ (G'/R') ((t_trip − T e^(−hold/τ)) / (1 − e^(−hold/τ)) − T_amb)``.
    A trip is applied separately (:func:`trip_next`).

    Parameters
    ----------
    model : ThermalModel
    temperature : float or casadi.SX, °C
        The estimate now.
    u_max : float or casadi.SX, A
        The drive's limit (``inf`` gives the look-ahead bound alone).
    hold : float, s
        The longest a command is held (the look-ahead).
    ops : FloatProtectionOps or the step graph's CasADi ops
        The operations beyond ``+ − × /`` (default the float ones, :data:`FLOAT_OPS`).

    Returns
    -------
    float or casadi.SX, A
        ``min(u_max · derate, look-ahead bound)``, ≥ 0.
    """
    decay, inv_one_minus = hold_constants(model, hold, ops)
    derate = ops.fmin(
        ops.fmax((model.t_trip - temperature) * (1.0 / (model.t_trip - model.t_derate)), 0.0),
        1.0,
    )
    headroom = (model.t_trip - temperature * decay) * inv_one_minus - model.t_amb
    lookahead = ops.sqrt(ops.fmax(headroom, 0.0) * (1.0 / model.heating_gain))
    return ops.fmin(u_max * derate, lookahead)


def trip_next(model: Any, temperature: Any, tripped: Any, ops: Any = FLOAT_OPS) -> Any:
    """Trip latch: set at ``T ≥ t_trip``, held until ``T ≤ t_reenable`` (enforced cool-down).

    Parameters
    ----------
    model : ThermalModel
        Its ``t_trip`` and ``t_reenable`` (°C).
    temperature : float or casadi.SX, °C
        The estimate now.
    tripped : bool or casadi.SX
        The latch before this sample.
    ops : FloatProtectionOps or the step graph's CasADi ops
        The operations beyond ``+ − × /`` (default the float ones, :data:`FLOAT_OPS`).

    Returns
    -------
    bool or casadi.SX
        The latch after this sample.
    """
    return ops.or_(temperature >= model.t_trip,
                   ops.and_(tripped, temperature > model.t_reenable))


def elapsed(dt: Any, nominal: float, overrun: float, ops: Any = FLOAT_OPS) -> tuple[Any, Any, Any]:
    """Check a measured elapsed time (s) since the previous sample.

    Parameters
    ----------
    dt : float or casadi.SX, s
        The measured elapsed time (any value).
    nominal : float, s
        The nominal sample period (the slew budget's unit).
    overrun : float, s
        The longest allowed elapsed time (the thermal look-ahead's hold).
    ops : FloatProtectionOps or the step graph's CasADi ops
        The operations beyond ``+ − × /`` (default the float ones, :data:`FLOAT_OPS`).

    Returns
    -------
    dt_thermal : s
        The time the thermal estimate advances by: ``dt`` when it is finite and positive,
        else ``overrun`` (a broken clock cannot prove a short hold: the longest allowed).
    slew_ratio :
        ``dt / nominal`` for a valid ``dt``, else 0 (no slew budget without a clock).
    overrun_fault :
        True when ``dt`` is not finite, not positive or beyond ``overrun``: latches a fault.
    """
    ok = ops.and_(dt > 0.0, dt <= overrun)  # False for NaN
    dt_ok = ops.and_(dt > 0.0, ops.fabs(dt) < math.inf)
    dt_th = ops.where(dt_ok, dt, overrun)
    ratio = ops.where(ok, dt, 0.0) * (1.0 / nominal)
    return dt_th, ratio, ops.not_(ok)


# ============================================================================ plausibility
class Rule:
    """Codes of the plausibility rules (``diag`` / :attr:`Protection.reason`)."""

    OK = 0
    HOT_AT_BOTTOM = 1  #: estimate above t_contracted while y ≤ y_bottom, current flowing
    NO_VARIANCE = 2  #: y unchanged for frozen_time while the current exceeds frozen_current
    ENERGY = 3  #: y unchanged while the estimate rose by energy_rise to ≥ t_contracted
    OVERRUN = 4  #: elapsed time beyond the overrun bound (or not finite / not positive)
    INVALID = 5  #: latch_after consecutive invalid samples (non-finite, outside the band)


@dataclass(frozen=True)
class PlausibilityLimits:
    """Limits of the plausibility rules (what the heat put in must do to the position).

    Parameters
    ----------
    t_contracted : float, °C
        Above this protection estimate the wire must be contracted: the highest Af(σ) over lot
        variation and stress plus margin (Flexinol LT: Af 78 °C at 172 MPa, ±5 °C lot;
        default 90 °C). The estimate over-estimates the wire near the trip
        (:class:`~smampc.safety.ThermalModel`), so a real wire can be cooler: the rule is
        distrustful by design — it latches a fault rather than heat a wire it cannot see.
    y_bottom : float, mm
        "Near the bottom": a position at or below it is the extended (martensite) wire.
    hot_time : float, s
        Time the estimate may stay above ``t_contracted`` with ``y ≤ y_bottom`` and current
        flowing before a fault latches (a cold wire heated from the bottom lifts off within
        ≈ 1–2 s at the currents the cap allows).
    frozen_epsilon : float, mm
        "Unchanged" tolerance of the position.
    frozen_time : float, s
        Time a position may stay unchanged while the current exceeds ``frozen_current``
        before a fault latches (the no-variance rule; default 0: off, since a noise-free
        simulated sensor at rest has no variance; a real potentiometer with ≈ 5 µm noise on
        ≈ 10 µm codes changes code within a few samples, so 5 s is a sound value there).
    frozen_current : float, A
    energy_rise : float, K
        The energy rule: a run of unchanged positions above ``y_bottom`` (the bottom is the
        hot-at-bottom rule's) during which the estimate rose by at
        least this and reached ``t_contracted`` latches a fault (the heat put in must have
        moved the wire: a wire heated from below the band starts moving long before the
        estimate is 25 K higher and above the contraction temperature); ``inf`` disables it.
    """

    t_contracted: float = 90.0
    y_bottom: float = 0.3
    hot_time: float = 3.0
    frozen_epsilon: float = 1e-9
    frozen_time: float = 0.0
    frozen_current: float = 0.3
    energy_rise: float = 25.0

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "t_contracted", check_range("t_contracted", self.t_contracted, -273.15,
                                              lo_open=True))
        put(self, "y_bottom", check_range("y_bottom", self.y_bottom))
        put(self, "hot_time", check_range("hot_time", self.hot_time, 0.0, lo_open=True))
        put(self, "frozen_epsilon", check_range("frozen_epsilon", self.frozen_epsilon, 0.0))
        put(self, "frozen_time", check_range("frozen_time", self.frozen_time, 0.0))
        put(self, "frozen_current", check_range("frozen_current", self.frozen_current, 0.0))
        put(self, "energy_rise", check_range("energy_rise", self.energy_rise, 0.0, lo_open=True,
                                             finite=False))


def plausibility_step(
    limits: PlausibilityLimits,
    state: tuple[Any, Any, Any, Any],
    y: Any,
    valid: Any,
    temperature: Any,
    current: Any,
    dt: Any,
    ops: Any = FLOAT_OPS,
) -> tuple[tuple[Any, Any, Any, Any], Any]:
    """One sample of the plausibility rules.

    Parameters
    ----------
    limits : PlausibilityLimits
    state : (hot_time, frozen_time, frozen_y, frozen_t0)
        Time (s) the hot-at-bottom condition has held; time (s) the position has stayed
        within ``frozen_epsilon`` of ``frozen_y`` (mm); the estimate (°C) when that run began.
    y : mm
        The measurement (only used when ``valid``).
    valid :
        The sample passed validation (finite, inside the guard band).
    temperature : °C
        The protection estimate at this sample.
    current : A
        The current applied over the last interval.
    dt : s
        Elapsed time since the previous sample (as used by the thermal estimate).

    Returns
    -------
    state_next : tuple
    rule : Rule code of the first rule that fires (``Rule.OK`` = 0 if none), as a number.
    """
    hot_t, frz_t, frz_y, frz_t0 = state
    flowing = current > 0.0
    hot = ops.and_(valid, ops.and_(flowing, ops.and_(
        y <= limits.y_bottom, temperature >= limits.t_contracted)))
    hot_next = ops.where(hot, hot_t + dt, 0.0)
    same = ops.and_(valid, ops.fabs(y - frz_y) <= limits.frozen_epsilon)
    frz_next = ops.where(same, frz_t + ops.where(current > limits.frozen_current, dt, 0.0),
                         0.0)
    frz_y_next = ops.where(ops.and_(valid, ops.not_(same)), y, frz_y)
    frz_t0_next = ops.where(same, frz_t0, temperature)
    r_hot = hot_next >= limits.hot_time
    # (frozen_time = 0 disables the rule: frz_next ≥ 0 is never below −1)
    r_frozen = frz_next >= limits.frozen_time if limits.frozen_time > 0.0 else frz_next < -1.0
    # (above the bottom only: at the bottom the hot-at-bottom rule, with its hot_time grace,
    # judges the same evidence; without the grace a cold, well-cooled wire heated from the
    # bottom by the conservative model's burst tripped it before it could lift off)
    r_energy = ops.and_(ops.and_(same, y > limits.y_bottom), ops.and_(
        temperature - frz_t0 >= limits.energy_rise, temperature >= limits.t_contracted))
    rule = ops.where(r_hot, float(Rule.HOT_AT_BOTTOM),
                     ops.where(r_frozen, float(Rule.NO_VARIANCE),
                               ops.where(r_energy, float(Rule.ENERGY), 0.0)))
    return (hot_next, frz_next, frz_y_next, frz_t0_next), rule


# ============================================================================ restart
#: bytes of a persisted temperature record
RECORD_SIZE = 28
_RECORD_MAGIC = b"SMAT"
_RECORD_VERSION = 1
_RECORD_HEAD = struct.Struct("<4sHHdd")  # magic, version, reserved, temperature, time


def encode_temperature_record(temperature: float, time_s: float) -> bytes:
    """The persisted form of a temperature estimate (for non-volatile memory).

    Layout (little-endian, :data:`RECORD_SIZE` = 28 bytes): ``b"SMAT"``, version ``u16`` (1),
    reserved ``u16`` (0), temperature ``f64`` (°C), time stamp ``f64`` (s, on the clock the
    restart will read), CRC-32 ``u32`` (IEEE 802.3, ``zlib.crc32``) of the first 24 bytes.

    Parameters
    ----------
    temperature : float, °C
        The estimate to save (finite, above −273.15 °C).
    time_s : float, s
        When it was valid (finite).

    Returns
    -------
    bytes
        :data:`RECORD_SIZE` bytes.
    """
    t = check_range("temperature", temperature, -273.15, lo_open=True)
    ts = check_range("time_s", time_s)
    head = _RECORD_HEAD.pack(_RECORD_MAGIC, _RECORD_VERSION, 0, t, ts)
    return head + struct.pack("<I", zlib.crc32(head) & 0xFFFFFFFF)


def decode_temperature_record(record: bytes, now: float, max_age: float
                              ) -> tuple[float, float] | None:
    """Read a persisted record; ``None`` if it is not to be trusted.

    ``None`` for a wrong size, magic, version or checksum, a non-finite or implausible
    temperature (not in (−273.15, 1000) °C), a time stamp in the future, or one older than
    ``max_age`` s at ``now`` — the caller then starts from the worst case.

    Parameters
    ----------
    record : bytes
        :data:`RECORD_SIZE` bytes as written by :func:`encode_temperature_record`.
    now : float, s
        The time now, on the clock the record's time stamp was taken on.
    max_age : float, s
        The oldest record still trusted.

    Returns
    -------
    (temperature °C, age s) or None
    """
    if not isinstance(record, (bytes, bytearray)) or len(record) != RECORD_SIZE:
        return None
    head = bytes(record[:24])
    (crc,) = struct.unpack("<I", bytes(record[24:]))
    if zlib.crc32(head) & 0xFFFFFFFF != crc:
        return None
    magic, version, _, temp, ts = _RECORD_HEAD.unpack(head)
    if magic != _RECORD_MAGIC or version != _RECORD_VERSION:
        return None
    age = float(now) - ts
    if not (-273.15 < temp < 1000.0) or not (0.0 <= age <= max_age):
        return None
    return temp, age


def start_temperature(
    model: Any,
    *,
    temperature: float | None = None,
    age: float = 0.0,
    history: tuple[float, float] | None = None,
) -> float:
    """The temperature estimate a controller starts from (°C).

    * a measured or persisted ``temperature`` (°C), ``age`` s old: cooled at zero current over
      the age by the model (whose low convection cools slowly: an upper estimate);
    * else a command ``history`` ``(current A, duration s)`` the drive applied up to now:
      the worst case ``t_trip`` advanced over it (``duration = inf``: the model's steady
      state for that current);
    * else the worst case, ``t_trip``: the wire may be as hot as the protection ever allowed
      (a restart right after a run at maximum demand), so current waits for the cool-down.

    Parameters
    ----------
    model : ThermalModel
        The model the estimate follows.
    temperature : float, °C, optional
        A measured or persisted temperature (above −273.15 °C).
    age : float, s
        Age of ``temperature``, ≥ 0 (``inf`` allowed: the ambient).
    history : (float, float), optional
        ``(current A in [0, DRIVE_CURRENT_MAX], duration s ≥ 0)`` applied up to now
        (``inf`` allowed: the steady state; ``(0.0, off_s)``: the drive has been off for at
        least ``off_s`` s, e.g. a cold boot that an RTC or a hold-up timer vouches for).

    Returns
    -------
    float, °C
        The start estimate.

    Raises
    ------
    SettingsError
        A value outside the ranges above.
    """
    if temperature is not None:
        t0 = check_range("temperature", temperature, -273.15, lo_open=True)
        a = check_range("age", age, 0.0, finite=False)
        return float(thermal_advance(model, t0, 0.0, a))
    if history is not None:
        current, duration = history
        i = check_range("history current", current, 0.0, DRIVE_CURRENT_MAX)
        d = check_range("history duration", duration, 0.0, finite=False)
        return float(thermal_advance(model, model.t_trip, i, d))
    return float(model.t_trip)


def start_excess(
    model: Any,
    *,
    temperature: float | None = None,
    history: tuple[float, float] | None = None,
) -> float:
    """The part (K) of a start estimate that is the worst-case assumption, not heat put in.

    The restart rule of the plausibility checks. A restart without a measured or persisted
    temperature starts the estimate at the trip temperature (:func:`start_temperature`):
    right for the thermal cap (the wire may be that hot), wrong as *evidence*. The
    hot-at-bottom rule reads "the estimate says the wire must be contracted, yet the position
    stays at the bottom" as a sensor fault; judged on the worst-case start it latches a fault
    on every genuinely cold wire at the bottom after a restart (the estimate cools slowly, the
    wire needs current, and several seconds of estimate above ``t_contracted`` with current
    flowing pass before it lifts off). So the estimate carries this excess, decayed each
    sample by the same factor ``e^(−dt/τ)`` as the estimate itself (the lumped model is
    affine in T, so ``T_est − excess`` is exactly the estimate the same current would give
    from the model's ambient), and the plausibility rules judge ``T_est − excess``: the heat
    put in since the restart, as after a cold start. The thermal cap and trip still act on
    the full estimate, so a genuinely hot wire is protected as before; a sensor stuck at the
    bottom of a hot wire still latches once the heat put in since the restart would have
    contracted the wire (as on a cold start). A position in the transformation band pins the
    temperature (:func:`smampc.safety.cooling.band_clamp`): the assumption is replaced by
    evidence and the excess drops to 0.

    Parameters
    ----------
    model : ThermalModel
        The model the estimate starts with (its ``t_trip``, ``t_amb``, ``inv_tau``).
    temperature : float, °C, optional
        A measured or persisted temperature: the caller vouches for it, no excess (0).
    history : (float, float), optional
        ``(current A, duration s)`` applied up to now: the worst case's excess decayed over
        the duration, ``(t_trip − t_amb) e^(−duration/τ)`` (0 for ``inf``).

    Returns
    -------
    float, K
        ``t_trip − t_amb`` for the worst-case start, ≥ 0.
    """
    if temperature is not None:
        return 0.0
    full = max(float(model.t_trip - model.t_amb), 0.0)
    if history is not None:
        d = check_range("history duration", history[1], 0.0, finite=False)
        return 0.0 if math.isinf(d) else float(full * exp_neg(d * model.inv_tau))
    return full


#: The command history of a wire that has been unpowered for long: ``(0 A, inf s)``, for
#: ``reset(history=UNPOWERED)`` (and ``smampc_set_history(s, 0.0, INFINITY)`` in the C) —
#: the cold boot, when the caller vouches for it (the suite's fresh simulated wire; a rig
#: whose drive an RTC or a hold-up timer proves off). Without it a restart waits for the
#: worst case to cool (:func:`start_temperature`).
UNPOWERED: tuple[float, float] = (0.0, math.inf)


# ============================================================================ Protection
class Protection:
    """The protection of one controller in Python: latch, plausibility, thermal, clamp.

    The same rules, in the same order, as the adaptive step graph (and so its generated C):
    validate the measurement (finite, inside ``[y_min, y_max]``); ``latch_after`` consecutive
    invalid samples, an overrun of the elapsed time or a plausibility rule latch a fault
    (zero current until :meth:`rearm`); the thermal estimate advances by the measured elapsed
    time with the current applied; the command is clamped to ``[u_min, u_max]``, capped by
    the thermal rules, and 0 while tripped or faulted. Used by :class:`smampc.pid.Pid`.

    Parameters
    ----------
    thermal : ThermalModel
    dt : float, s
        Nominal sample period.
    u_min, u_max : float, A
    y_min, y_max : float, mm
        Guard band of a plausible measurement.
    latch_after : int
        Consecutive invalid samples that latch a fault.
    hold : float, s
        Look-ahead of the thermal cap and overrun bound (≥ ``dt``).
    plausibility : PlausibilityLimits or None
        ``None``: the defaults.
    cooling : CoolingEstimator or None
        Learn the wire's cooling online (:class:`smampc.safety.CoolingEstimator`): the
        thermal rules then use its worst-case model consistent with the data (the
        conservative prior until enough in-band data) instead of ``thermal``; learning is
        frozen on a rejected sample, a fault or a plausibility rule in doubt.
    """

    def __init__(self, thermal: Any, *, dt: float, u_min: float = 0.0, u_max: float = 0.85,
                 y_min: float = -0.5, y_max: float = 10.5, latch_after: int = 3,
                 hold: float = 0.35, plausibility: PlausibilityLimits | None = None,
                 cooling: Any = None) -> None:
        self.thermal = thermal
        self.cooling = cooling
        self.dt = check_range("dt", dt, 0.0, lo_open=True)
        self.hold = check_range("hold", hold, self.dt)
        self.u_min = check_range("u_min", u_min, 0.0)
        self.u_max = check_range("u_max", u_max, self.u_min, lo_open=True)
        self.y_min = check_range("y_min", y_min)
        self.y_max = check_range("y_max", y_max, self.y_min, lo_open=True)
        if isinstance(latch_after, bool) or not isinstance(latch_after, int) or latch_after < 1:
            raise SettingsError(
                f"latch_after={latch_after!r} is outside the allowed range [1, inf)")
        self.latch_after = latch_after
        self.plausibility = PlausibilityLimits() if plausibility is None else plausibility
        self.reset()

    def reset(self, *, temperature: float | None = None, age: float = 0.0,
              history: tuple[float, float] | None = None) -> None:
        """No fault, zero current, estimate from :func:`start_temperature`.

        Parameters
        ----------
        temperature, age, history
            As :func:`start_temperature` (the worst case, ``t_trip``, without any of them);
            ``history`` also sets the last command (its current, clamped to ``[0, u_max]``).
        """
        if self.cooling is not None:
            self.cooling.reset()
        self.temperature = start_temperature(self.model, temperature=temperature, age=age,
                                             history=history)
        #: the worst-case start's part of the estimate (K, :func:`start_excess`): the
        #: plausibility rules judge ``temperature − excess``
        self.excess = start_excess(self.model, temperature=temperature, history=history)
        self.tripped = bool(trip_next(self.thermal, self.temperature, False))
        self.u = 0.0 if history is None else min(max(history[0], 0.0), self.u_max)
        self.fault = False
        self.reason = Rule.OK
        self.reject_run = 0
        self.valid = True
        self._plaus: tuple[Any, Any, Any, Any] = (0.0, 0.0, math.nan,
                                                  self.temperature - self.excess)

    @property
    def model(self) -> Any:
        """The thermal model in use: the cooling estimate's, else ``thermal``."""
        return self.thermal if self.cooling is None else self.cooling.model()

    def rearm(self) -> None:
        """Clear a latched fault."""
        self.fault = False
        self.reject_run = 0
        self.reason = Rule.OK
        self._plaus = (0.0, 0.0, math.nan, self.temperature - self.excess)

    def check(self, y: float, dt: float | None = None) -> bool:
        """Validate ``y`` (mm) ``dt`` s after the previous sample; True if usable.

        Advances the thermal estimate with the current applied since the previous sample,
        runs the overrun and plausibility rules and the reject-run latch. False for a rejected
        sample or while a fault is latched (the controller must hold its state).

        Parameters
        ----------
        y : float, mm
            The measurement (any value: a non-number is invalid).
        dt : float, s, optional
            Elapsed time since the previous sample (default the nominal ``dt``); a non-finite,
            non-positive or too long one latches the overrun fault.

        Returns
        -------
        bool
            The sample may drive the controller (valid and no fault latched).
        """
        d = self.dt if dt is None else float(dt)
        dt_th, _, over = elapsed(d, self.dt, self.hold)
        model = self.model
        self.temperature = float(thermal_advance(model, self.temperature, self.u, dt_th))
        self.excess = self.excess * exp_neg(dt_th * model.inv_tau)
        was_tripped = self.tripped
        self.tripped = bool(trip_next(model, self.temperature, was_tripped))
        try:
            yf = float(y)
        except (TypeError, ValueError):
            yf = math.nan
        valid = math.isfinite(yf) and self.y_min <= yf <= self.y_max
        self.reject_run = 0 if valid else self.reject_run + 1
        # the rules judge the heat put in, not the worst-case start (start_excess)
        self._plaus, rule = plausibility_step(self.plausibility, self._plaus, yf, valid,
                                              self.temperature - self.excess, self.u, dt_th)
        why = Rule.OVERRUN if over else int(rule)
        if not why and self.reject_run >= self.latch_after:
            why = Rule.INVALID
        if why and not self.fault:
            self.fault = True
            self.reason = why
        if self.cooling is not None:  # frozen whenever a rule or the validation doubts y
            self.cooling.update(self.u, yf, dt_th, trusted=valid and not self.fault)
            # a trusted in-band position pins the temperature (cooling.band_clamp)
            from smampc.safety.cooling import band_clamp, restart_hold

            lim = self.cooling.limits
            t_c, self.excess = band_clamp(lim, self.cooling.state, self.temperature,
                                          self.excess)
            self.temperature = float(t_c)
            # after a worst-case start, current waits for a cold start's estimate
            self.tripped = bool(trip_next(model, self.temperature, was_tripped)
                                or restart_hold(lim, self.excess))
        self.valid = valid
        return valid and not self.fault

    def condition(self, u_request: float) -> float:
        """The command to apply (A): finite, clamped, thermally capped, 0 on trip or fault.

        Parameters
        ----------
        u_request : float, A
            The controller's command; a non-finite one holds the last command while the sample
            was valid, else gives 0.

        Returns
        -------
        float, A
            In ``[0, u_max]`` (``[u_min, u_max]`` unless capped, tripped or faulted).
        """
        r = float(u_request)
        if not math.isfinite(r):
            r = self.u if self.valid else 0.0
        u = min(max(r, self.u_min), self.u_max)
        cap = 0.0 if self.tripped else float(thermal_cap(self.model, self.temperature,
                                                         self.u_max, self.hold))
        u = min(u, cap)
        if self.fault:
            u = 0.0
        self.u = max(u, 0.0)
        return self.u
