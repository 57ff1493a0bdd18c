"""Rig identification: the one experiment whose model designs every controller of the suite.

:func:`identify_rig` runs the open-loop identification on the rig and returns an
:class:`IdentifiedRig`; the *same* identified :class:`~smampc.model.Carima` (na = 5, nb = 4,
d = 3, Ts = 0.1 s: the paper's orders) starts the adaptive GPC and cGPC and designs the PID
(:func:`smampc.pid.design_pid`), so the baseline is a fair one. All three use the drive's
current limits 0 … 0.85 A and act against them with anti-windup (GPC: the Δu history records
the applied command; PID: back-calculation).

The identification experiment: heat pulses and free cooling from the hold state
---------------------------------------------------------------------------------
(``excitation="pulses"``, :func:`~smampc.identification.heat_cool_pulses`). The wire has
return-point memory: a small signal about one current (a PRBS inside the band) moves it on
its first period and then closes a minor loop every period, leaving it where it was — the
record carries no information after the first bit (the former default PRBS identifies a
model that fails the model check on this wire; on the earlier, ratcheting kinetics it worked
only because every high bit transformed more). The wire only moves on the heating branch
above its last maximum temperature and on the cooling branch below Ms(σ), which from the hold
point takes a cut to 0 A: ±10 … 50 mA leave it in the cooling dead band. The record therefore
repeats, from the hold state every experiment starts from, a heat pulse of 0.03 … 0.12 A above
the hold current for 0.5 … 2 s (contraction), the hold current for 3 … 6 s, a cut to 0 A for
3 … 6 s (free cooling below Ms: extension) and the hold current for 3 … 6 s (re-heating: part
of the way back), durations and heights drawn with ``pulse_seed``; 120 s. The long cool and
rest phases let each move finish inside its phase: with 1 … 4 s phases the re-heating started
before the cooling had shown, and the fit saw current rises followed by extension.

The fit
-------
:func:`~smampc.identification.batch_arx` on increments (eq. 15). On this wire the position at
a constant current depends on the history, not on the current, so the unconstrained fit's
static gain is near zero; the fit is then repeated as least squares under the equality
``B(1) = g·A(1)`` with ``g`` :data:`GAIN_BOX_MARGIN` inside the model check's DC-gain box
(:func:`fit_in_gain_box`) — the box the adaptive estimator's projection keeps θ in online.
The wire's in-band heating gain (:func:`in_band_gain`) is far above it; what the model gets
right is the response over GPC's prediction horizon. :attr:`IdentifiedRig.validation`
measures exactly that on a **validation record that is not the identification record** (the
same kind of record drawn with ``validation_seed``, another sensor-noise seed): the NRMSE of
the 1 … N2-step predictions (:func:`~smampc.identification.horizon_fit`) against persistence
(the last measurement held). The README gives the measured values.

``excitation="prbs"`` (a PRBS about the current holding the wire at ``low_position``) and
``"staircase"`` (a monotone staircase from ``low_position`` to ``high_position``: its model's
slow poles give a very soft PI that limit-cycles) are kept for comparison.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smampc._lib.validation import check_int, check_range
from smampc.adaptive import AdaptiveGpcSettings, model_check
from smampc.exceptions import IdentificationError, SettingsError, SettingsTypeError
from smampc.experiments.specs import HOLD_POSITION
from smampc.identification import (
    ArxFit,
    HorizonFit,
    arx_regression,
    batch_arx,
    heat_cool_pulses,
    horizon_fit,
    nrmse_fit,
    prbs,
    simulate_arx,
)
from smampc.model import Carima
from smampc.pid import PidDesign, design_pid
from smampc.plant import SmaActuator, SmaParameters, settle_current

__all__ = [
    "EXCITATIONS",
    "GAIN_BOX_MARGIN",
    "GAIN_STEP_A",
    "QUICK_IDENTIFICATION",
    "IdentificationSettings",
    "IdentifiedRig",
    "default_gpc_settings",
    "fit_in_gain_box",
    "identify_rig",
    "in_band_gain",
]

FloatArray = NDArray[np.float64]

#: Identification excitations (:class:`IdentificationSettings`).
EXCITATIONS: tuple[str, ...] = ("pulses", "prbs", "staircase")


@dataclass(frozen=True)
class IdentificationSettings:
    """Settings of the identification experiment (frozen, validated).

    Parameters
    ----------
    hold_position : float
        Position (mm) the hold current keeps the settled wire at (heating branch).
    excitation : {"pulses", "prbs", "staircase"}
        ``"pulses"`` (default): heat pulses and free cooling from the hold state
        (:func:`~smampc.identification.heat_cool_pulses` with ``pulse_seed`` and the ranges
        below; see the module docstring), fitted under the DC-gain box of the model check;
        ``"prbs"``: PRBS about the current holding the wire at ``low_position``
        with amplitude ``amplitude_fraction · (i(high_position) − i(low_position))``;
        ``"staircase"``: the monotone staircase from i(low_position) to i(high_position)
        timed by the PRBS's rising edges (the earlier default, kept for comparison; its PID
        limit-cycles, see the module docstring).
    low_position, high_position : float
        Positions (mm, heating branch, ``low_position < high_position`` inside the stroke)
        whose settling currents define the excitation: the PRBS's bias and its amplitude
        scale, or the staircase's first and last levels.
    amplitude_fraction : float
        PRBS half-swing as a fraction of ``i(high_position) − i(low_position)``, in (0, 2].
    n_samples : int
        Length of the identification record (samples of Ts).
    clock : int
        PRBS bit length in samples (staircase: a step at each rising edge).
    prbs_order : int
        LFSR length of the PRBS (2 … 16).
    prbs_state : int
        Initial LFSR state (1 … 2^order − 1): which cyclic shift of the sequence.
    settle_time : float
        Settling time at a constant current before the record / the experiments, s.
    na, nb, delay : int
        Model orders and extra dead time (paper: 5, 4, d = 3).
    pulse_seed, validation_seed : int
        Draws of the identification and of the validation record (must differ).
    pulse_amplitude, heat_time, cool_time, rest_time : (float, float)
        Ranges of the heat pulses' height above the hold current (A) and of the durations
        (s) of ``"pulses"`` and of the validation record.
    validation_samples : int
        Length of the validation record (samples of Ts).

    Raises
    ------
    SettingsError
        A value outside its range (the message names the field, the value and the range),
        ``validation_seed == pulse_seed``, or a ``(lo, hi)`` range that is not
        ``0 < lo <= hi``.
    """

    hold_position: float = HOLD_POSITION
    excitation: str = "pulses"
    low_position: float = 1.1
    high_position: float = 4.5
    amplitude_fraction: float = 0.5
    n_samples: int = 1200
    clock: int = 20
    prbs_order: int = 9
    prbs_state: int = 7
    settle_time: float = 100.0
    na: int = 5
    nb: int = 4
    delay: int = 3
    pulse_seed: int = 0
    validation_seed: int = 1
    pulse_amplitude: tuple[float, float] = (0.03, 0.12)
    heat_time: tuple[float, float] = (0.5, 2.0)
    cool_time: tuple[float, float] = (3.0, 6.0)
    rest_time: tuple[float, float] = (3.0, 6.0)
    validation_samples: int = 1200

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        put("low_position", check_range("low_position", self.low_position, 0.0, 10.0,
                                        lo_open=True))
        put("high_position", check_range("high_position", self.high_position,
                                         self.low_position, 10.0, lo_open=True))
        put("hold_position", check_range("hold_position", self.hold_position, 0.0, 10.0,
                                         lo_open=True))
        if self.excitation not in EXCITATIONS:
            raise SettingsError(f"excitation={self.excitation!r} is outside the allowed set "
                             f"{set(EXCITATIONS)}")
        put("amplitude_fraction", check_range("amplitude_fraction", self.amplitude_fraction,
                                              0.0, 2.0, lo_open=True))
        put("n_samples", check_int("n_samples", self.n_samples, 100, 10**6))
        put("clock", check_int("clock", self.clock, 1, 10**4))
        put("prbs_order", check_int("prbs_order", self.prbs_order, 2, 16))
        put("prbs_state", check_int("prbs_state", self.prbs_state, 1, 2**self.prbs_order - 1))
        put("settle_time", check_range("settle_time", self.settle_time, 0.0, 3600.0,
                                       lo_open=True))
        put("na", check_int("na", self.na, 0, 50))
        put("nb", check_int("nb", self.nb, 1, 50))
        put("delay", check_int("delay", self.delay, 0, 100))
        put("pulse_seed", check_int("pulse_seed", self.pulse_seed, 0))
        put("validation_seed", check_int("validation_seed", self.validation_seed, 0))
        if self.validation_seed == self.pulse_seed:
            raise SettingsError(f"validation_seed={self.validation_seed} equals pulse_seed: the "
                             "validation record must not be the identification record")
        put("validation_samples", check_int("validation_samples", self.validation_samples,
                                            100, 10**6))
        for name in ("pulse_amplitude", "heat_time", "cool_time", "rest_time"):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != 2 or not 0.0 < v[0] <= v[1]:
                raise SettingsError(f"{name}={getattr(self, name)!r} must be (lo, hi) with "
                                 "0 < lo <= hi")
            put(name, v)


#: ``smampc reproduce --quick``'s identification: 30 s settles instead of 100 s and an
#: 800-sample excitation record (and validation record) instead of 1200 (a quicker, rougher
#: start-up model)
QUICK_IDENTIFICATION = IdentificationSettings(settle_time=30.0, n_samples=800,
                                              validation_samples=800)


@dataclass(frozen=True, eq=False)
class IdentifiedRig:
    """The outcome of :func:`identify_rig`: the model and everything built from it.

    Attributes
    ----------
    params : SmaParameters
        The rig as given.
    initial_params : SmaParameters
        The rig with ``initial_temperature``/``initial_martensite`` set to the common initial
        state (``SmaActuator(initial_params).reset()`` starts there).
    model : Carima
        The identified model (na = 5, nb = 4, d = 3, Ts = 0.1 s by default).
    fit : ArxFit
        The batch fit (``fit.fit`` one-step NRMSE %, ``fit.fit_simulation`` free-run %).
    hold_current : float
        A; settles the wire at ``settings.hold_position``.
    initial_state : ndarray, shape (2,)
        ``[T (°C), ξ]`` every experiment starts from.
    identification_current, identification_measured : ndarray, shape (n,)
        The record: applied current (A) and measurement (mm), sample-aligned.
    end_state : ndarray, shape (2,)
        ``[T (°C), ξ]`` after the identification record.
    staircase_currents : tuple of float
        i(``low_position``) and i(``high_position``), A: the PRBS's bias and the top of its
        amplitude scale (or the staircase's first and last levels).
    pid_design : PidDesign
        The PID's gains and margins on ``model``.
    gpc_settings : AdaptiveGpcSettings
        The adaptive controllers' settings (law ``"closed"``; cGPC uses ``law="qp"``).
    settings : IdentificationSettings
    seed : int
        Sensor-noise seed of the identification run.
    wall_time_s : float
        Time the identification and design took, s.
    in_band_gain : float
        The wire's true in-band heating gain, mm/A, measured on the plant (not the model) by a
        small step: ``(x(60 s) − x(0)) / Δi`` after ``+GAIN_STEP_A`` on the hold current from
        the common initial state (noise-free true position).
    validation : HorizonFit
        The model's predictions over GPC's horizon (1 … N2 steps) on the held-out
        validation record, against persistence (:func:`~smampc.identification.horizon_fit`).
    validation_current, validation_measured : ndarray, shape (m,)
        The validation record (heat pulses and free cooling from the hold state, drawn with
        ``settings.validation_seed``, sensor seed ``seed + 1``): A and mm.
    """

    params: SmaParameters
    initial_params: SmaParameters
    model: Carima
    fit: ArxFit = field(repr=False)
    hold_current: float
    initial_state: FloatArray
    identification_current: FloatArray = field(repr=False)
    identification_measured: FloatArray = field(repr=False)
    end_state: FloatArray
    staircase_currents: tuple[float, float]
    pid_design: PidDesign = field(repr=False)
    gpc_settings: AdaptiveGpcSettings = field(repr=False)
    settings: IdentificationSettings
    seed: int
    wall_time_s: float
    in_band_gain: float = math.nan
    validation: HorizonFit | None = None
    validation_current: FloatArray | None = field(default=None, repr=False)
    validation_measured: FloatArray | None = field(default=None, repr=False)

    @property
    def initial_position(self) -> float:
        """True contraction at the common initial state, mm."""
        return float(SmaActuator(self.initial_params, seed=0).last.position)


#: Current step (A) of :func:`in_band_gain`.
GAIN_STEP_A = 0.002


def in_band_gain(initial_params: SmaParameters, hold_current: float, *,
                 step: float = GAIN_STEP_A, duration: float = 60.0) -> float:
    """The wire's true small-step heating gain at the hold point, mm/A (measured on the plant).

    From the settled state in ``initial_params`` (the common initial state), the current
    ``hold_current + step`` is applied for ``duration``; the gain is the change of the true
    (noise-free) contraction divided by ``step``.

    Parameters
    ----------
    initial_params : SmaParameters
        The rig with its initial state set to the settled hold state.
    hold_current : float
        A.
    step : float
        A, in (0, 0.1].
    duration : float
        s, in (0, 3600].

    Returns
    -------
    float
        ``(x(duration) − x(0)) / step``, mm/A, of the true contraction x.

    Raises
    ------
    SettingsError
        ``step`` or ``duration`` outside its range.
    """
    step = check_range("step", step, 0.0, 0.1, lo_open=True)
    duration = check_range("duration", duration, 0.0, 3600.0, lo_open=True)
    plant = SmaActuator(initial_params, seed=0)
    n = max(1, round(duration / initial_params.dt))
    tr = plant.simulate(np.full(n, hold_current + step))
    return float((tr.position[-1] - tr.position[0]) / step)


def default_gpc_settings(params: SmaParameters, ident: IdentificationSettings
                         ) -> AdaptiveGpcSettings:
    """The paper's tuning with the rig's limits and sample time.

    Parameters
    ----------
    params : SmaParameters
        The rig: ``dt`` (s) and ``i_max`` (A).
    ident : IdentificationSettings
        The model orders ``na``, ``nb`` and dead time ``delay``.

    Returns
    -------
    AdaptiveGpcSettings
        The paper's defaults (N1 = 4, N2 = 20, Nu = 7, λ = 0.25, forgetting 0.98) with those
        orders, ``dt`` and the current limits ``0 … i_max``.
    """
    return AdaptiveGpcSettings(na=ident.na, nb=ident.nb, delay=ident.delay, dt=params.dt,
                               u_min=0.0, u_max=params.i_max)


def identify_rig(
    params: SmaParameters | None = None,
    *,
    seed: int = 0,
    settings: IdentificationSettings | None = None,
    gpc_settings: AdaptiveGpcSettings | None = None,
    progress: Callable[[str], None] | None = None,
    on_settled: Callable[[float, SmaParameters], None] | None = None,
) -> IdentifiedRig:
    """Run the identification experiment on the rig and design every controller from it.

    Stages (see the module docstring): hold current and common initial state
    (:func:`smampc.plant.settle_current`); the excitation record (heat pulses from the hold
    state, or a PRBS / staircase from the wire settled at ``low_position``);
    :func:`~smampc.identification.batch_arx` on increments (eq. 15), for the pulses inside
    the DC-gain box (:func:`fit_in_gain_box`); :func:`smampc.adaptive.model_check`;
    :func:`smampc.pid.design_pid`; the held-out validation record
    (:func:`~smampc.identification.horizon_fit`); :func:`in_band_gain`.

    Parameters
    ----------
    params : SmaParameters, optional
        The rig (default ``SmaParameters()``).
    seed : int
        Sensor-noise seed of the identification run (≥ 0).
    settings : IdentificationSettings, optional
        The identification experiment (default ``IdentificationSettings()``).
    gpc_settings : AdaptiveGpcSettings, optional
        Settings the model is checked against (default: the paper's tuning with the rig's
        ``i_max`` and ``dt``).
    progress : callable, optional
        ``progress(message)`` after each stage (settling currents, record, fit, PID design).
    on_settled : callable, optional
        ``on_settled(hold_current, initial_params)`` as soon as the hold current (A) and the
        common initial state are known — the returned rig's ``hold_current`` and
        ``initial_params`` — before the rest of the identification (work that needs only
        those can start early).

    Returns
    -------
    IdentifiedRig

    Raises
    ------
    IdentificationError
        If the identified model fails the adaptive controller's model check (the message
        gives the reason, the DC gain, the fit and what to change).
    SettingsError
        ``seed`` negative, ``gpc_settings``' orders or sample time not the identification's,
        a position the wire cannot reach, a PRBS outside ``[0, i_max]`` or a staircase of
        fewer than two steps.
    SettingsTypeError
        ``params`` not :class:`~smampc.plant.SmaParameters`.
    """
    wall0 = time.perf_counter()
    p, s, seed, gs = _identification_inputs(params, seed, settings, gpc_settings)

    def say(msg: str) -> None:
        if progress is not None:
            progress(f"[identification] {msg} ({time.perf_counter() - wall0:.1f} s)")

    hold, state0 = settle_current(p, s.hold_position, settle_time=s.settle_time)
    initial = _at_state(p, state0)
    say(f"hold current {hold:.4f} A at {s.hold_position:g} mm")
    if on_settled is not None:
        on_settled(float(hold), initial)
    current, state_lo, (i_lo, i_hi) = _excitation_record(s, p, hold, state0, progress=say)
    tr = SmaActuator(_at_state(p, state_lo), seed=seed).simulate(current)
    measured = tr.measured[:-1]
    fit = batch_arx(current, measured, s.na, s.nb, delay=s.delay, dt=p.dt)
    if s.excitation == "pulses":
        fit = fit_in_gain_box(fit, current, measured, gs)
    say(f"{s.excitation} record of {s.n_samples} samples fitted: DC gain "
        f"{fit.model.dc_gain:.3g} mm/A")
    _require_model_check(fit, gs, s)
    design = design_pid(fit.model, method="ms", ms_target=1.5)
    say(f"PID designed (Ms {design.ms:.2f})")
    u_val, y_val, validation = _validation_record(fit.model, s, hold, p, initial, seed=seed + 1,
                                                  horizon=gs.n2)
    gain = in_band_gain(initial, hold)
    return IdentifiedRig(
        params=p,
        initial_params=initial,
        model=fit.model,
        fit=fit,
        hold_current=float(hold),
        initial_state=state0,
        identification_current=current,
        identification_measured=measured,
        end_state=np.array([tr.temperature[-1], tr.martensite[-1]]),
        staircase_currents=(float(i_lo), float(i_hi)),
        pid_design=design,
        gpc_settings=gs,
        settings=s,
        seed=seed,
        wall_time_s=time.perf_counter() - wall0,
        in_band_gain=gain,
        validation=validation,
        validation_current=u_val,
        validation_measured=y_val,
    )


def _identification_inputs(
    params: SmaParameters | None, seed: int, settings: IdentificationSettings | None,
    gpc_settings: AdaptiveGpcSettings | None,
) -> tuple[SmaParameters, IdentificationSettings, int, AdaptiveGpcSettings]:
    """:func:`identify_rig`'s arguments with their defaults, checked against each other."""
    p = SmaParameters() if params is None else params
    if not isinstance(p, SmaParameters):
        raise SettingsTypeError(f"params={params!r} must be SmaParameters")
    s = IdentificationSettings() if settings is None else settings
    seed = check_int("seed", seed, 0)
    gs = default_gpc_settings(p, s) if gpc_settings is None else gpc_settings
    if (gs.na, gs.nb, gs.delay, gs.dt) != (s.na, s.nb, s.delay, p.dt):
        raise SettingsError(
            f"gpc_settings has (na, nb, delay, dt)=({gs.na}, {gs.nb}, {gs.delay}, {gs.dt:g}); "
            f"the identification gives ({s.na}, {s.nb}, {s.delay}, {p.dt:g})"
        )
    return p, s, seed, gs


def _at_state(params: SmaParameters, state: FloatArray) -> SmaParameters:
    """``params`` whose reset state is ``state = [T (°C), ξ]``."""
    return dataclasses.replace(params, initial_temperature=float(state[0]),
                               initial_martensite=float(state[1]))


def _excitation_record(
    s: IdentificationSettings, params: SmaParameters, hold: float, hold_state: FloatArray, *,
    progress: Callable[[str], None] | None = None,
) -> tuple[FloatArray, FloatArray, tuple[float, float]]:
    """The identification record's current and the wire state it starts from.

    Parameters
    ----------
    s : IdentificationSettings
        ``s.excitation`` chooses the record (see the module docstring).
    params : SmaParameters
        The rig.
    hold : float
        Hold current, A (the pulses' base).
    hold_state : ndarray, shape (2,)
        ``[T (°C), ξ]`` settled at ``hold`` (where ``"pulses"`` starts).
    progress : callable, optional
        ``progress(message)`` after each settling current (``"prbs"``, ``"staircase"``).

    Returns
    -------
    current : ndarray, shape (s.n_samples,)
        The excitation, A per sample.
    start_state : ndarray, shape (2,)
        ``[T (°C), ξ]`` the record starts from: the hold state (``"pulses"``) or settled at
        ``s.low_position``.
    currents : (float, float)
        ``"pulses"``: 0 A and the highest pulse (A); otherwise i(``low_position``) and
        i(``high_position``), A.

    Raises
    ------
    SettingsError
        The PRBS leaves ``[0, i_max]``, or the staircase has fewer than two steps.
    """
    say = progress if progress is not None else (lambda _msg: None)
    if s.excitation == "pulses":
        currents = (0.0, hold + s.pulse_amplitude[1])
        return _pulses(s, hold, params, s.pulse_seed, s.n_samples), hold_state, currents
    i_lo, state_lo = settle_current(params, s.low_position, settle_time=s.settle_time)
    say(f"{i_lo:.4f} A at {s.low_position:g} mm")
    i_hi, _ = settle_current(params, s.high_position, settle_time=s.settle_time)
    say(f"{i_hi:.4f} A at {s.high_position:g} mm")
    if s.excitation == "prbs":
        return _prbs_record(s, params, i_lo, i_hi), state_lo, (i_lo, i_hi)
    return _staircase_record(s, i_lo, i_hi), state_lo, (i_lo, i_hi)


def _prbs_record(s: IdentificationSettings, params: SmaParameters, i_lo: float,
                 i_hi: float) -> FloatArray:
    """The PRBS about ``i_lo`` of half-swing ``amplitude_fraction · (i_hi − i_lo)`` (A)."""
    amplitude = s.amplitude_fraction * (i_hi - i_lo)
    if not (amplitude > 0.0 and i_lo - amplitude >= 0.0 and i_lo + amplitude <= params.i_max):
        raise SettingsError(
            f"amplitude_fraction={s.amplitude_fraction:g}: PRBS {i_lo:.4g} ± "
            f"{amplitude:.4g} A is outside [0, {params.i_max:g}] A"
        )
    return prbs(s.n_samples, bias=i_lo, amplitude=amplitude, i_max=params.i_max,
                order=s.prbs_order, seed=s.prbs_state, clock=s.clock)


def _staircase_record(s: IdentificationSettings, i_lo: float, i_hi: float) -> FloatArray:
    """The monotone staircase ``i_lo → i_hi``, one step up at every rising edge of the PRBS."""
    bits = prbs(s.n_samples, bias=0.5, amplitude=0.5, i_max=1.0, order=s.prbs_order,
                seed=s.prbs_state, clock=s.clock)
    rising = np.cumsum(np.diff(np.concatenate([[0.0], bits])) > 0.5).astype(float)
    if rising[-1] < 2:
        raise SettingsError(f"n_samples={s.n_samples}, clock={s.clock}: fewer than two steps")
    return np.asarray(i_lo + (i_hi - i_lo) * rising / rising[-1], dtype=float)


def _require_model_check(fit: ArxFit, gs: AdaptiveGpcSettings,
                         s: IdentificationSettings) -> None:
    """Raise :class:`IdentificationError` if ``fit``'s model fails the adaptive model check."""
    ok, reason = model_check(fit.model, gs)
    if not ok:
        raise IdentificationError(
            f"the identified model fails the model check ({reason}); DC gain "
            f"{fit.model.dc_gain:.4g} mm/A, one-step fit {fit.fit:.1f} %, free-run fit "
            f"{fit.fit_simulation:.1f} %. Change IdentificationSettings ({s.excitation}, "
            f"positions {s.low_position:g}-{s.high_position:g} mm, {s.n_samples} samples, "
            f"clock {s.clock}, prbs_state {s.prbs_state}) so that the wire moves through its "
            "transformation band."
        )


def _validation_record(model: Carima, s: IdentificationSettings, hold: float,
                       params: SmaParameters, initial: SmaParameters, *, seed: int,
                       horizon: int) -> tuple[FloatArray, FloatArray, HorizonFit]:
    """The held-out validation record and the model's 1 … ``horizon``-step fit on it.

    The same kind of record as the identification's, other draws (``validation_seed``), from
    the hold state (``initial``), sensor-noise ``seed``; scored against persistence.
    """
    u_val = _pulses(s, hold, params, s.validation_seed, s.validation_samples)
    y_val = SmaActuator(initial, seed=seed).simulate(u_val).measured[:-1]
    return u_val, y_val, horizon_fit(model, u_val, y_val, horizon=horizon)


#: How far inside the model check's DC-gain box a constrained fit is put (relative).
GAIN_BOX_MARGIN = 0.05


def fit_in_gain_box(fit: ArxFit, u: FloatArray, y: FloatArray, gs: AdaptiveGpcSettings
                     ) -> ArxFit:
    """The least-squares fit constrained to the adaptive estimator's DC-gain box.

    On a wire with return-point memory the position at a constant current depends on the
    history, not on the current, so the unconstrained equation-error fit of a record that
    crosses both branches has a static gain near zero although its responses over the first
    seconds are right. If the fit's ``sign·B(1)/A(1)`` is outside
    ``[dc_gain_min, dc_gain_max]`` (the box the adaptive controller's projection keeps θ in
    online), the fit is repeated with the linear equality ``sign·B(1) = g·A(1)``, ``g`` the
    nearer edge moved :data:`GAIN_BOX_MARGIN` inside:
    ``θ_c = θ − M c (cᵀ M c)⁻¹ (cᵀ θ − g)``, ``M = (ΦᵀΦ)⁻¹`` (∝ the fit's covariance),
    the least-squares solution of eq. 15's regression under that constraint.

    Parameters
    ----------
    fit : ArxFit
        The unconstrained :func:`~smampc.identification.batch_arx` fit of ``(u, y)``.
    u : ndarray, shape (n,)
        The record's current, A.
    y : ndarray, shape (n,)
        The record's measured position, mm.
    gs : AdaptiveGpcSettings
        ``gain_sign``, ``dc_gain_min`` and ``dc_gain_max`` (mm/A): the model check's box.

    Returns
    -------
    ArxFit
        ``fit`` itself if its DC gain is inside the box (or ``A(1) ≤ 0``); otherwise the
        constrained fit, its residuals and fits (one-step and free-run NRMSE) on ``(u, y)``.
    """
    m = fit.model
    sign = float(gs.gain_sign)
    a_sum = float(np.sum(m.a))
    z = sign * float(np.sum(m.b))
    lo, hi = gs.dc_gain_min * a_sum, gs.dc_gain_max * a_sum
    if a_sum <= 0.0 or lo <= z <= hi:
        return fit
    g = (gs.dc_gain_min * (1.0 + GAIN_BOX_MARGIN) if z < lo
         else gs.dc_gain_max * (1.0 - GAIN_BOX_MARGIN))
    na = m.na
    c = np.concatenate([np.full(na, -g), np.full(m.nb, sign)])
    cov = fit.covariance
    theta = fit.theta - cov @ c * ((c @ fit.theta - g) / float(c @ cov @ c))
    model = Carima.from_theta(theta, na, m.nb, delay=m.delay, dt=m.dt)
    phi, target, _ = arx_regression(u, y, na, m.nb, delay=m.delay)
    res = target - phi @ theta
    return dataclasses.replace(
        fit, model=model, theta=theta, residuals=res, fit=nrmse_fit(target, phi @ theta),
        fit_simulation=nrmse_fit(y, simulate_arx(model, u, y)),
    )


def _pulses(s: IdentificationSettings, hold: float, p: SmaParameters, seed: int,
            n: int) -> FloatArray:
    """The heat-pulse / free-cooling record of ``s`` about ``hold`` (A per sample)."""
    return heat_cool_pulses(n, hold=hold, dt=p.dt, i_max=p.i_max, seed=seed,
                            amplitude=s.pulse_amplitude, heat_time=s.heat_time,
                            cool_time=s.cool_time, rest_time=s.rest_time)

