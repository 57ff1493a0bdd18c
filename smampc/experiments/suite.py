"""The paper's experiments on the simulated rig (paper section 4, Figs. 3–9).

One identification experiment designs every controller
---------------------------------------------------------
:func:`identify_rig` runs the open-loop identification on the rig and returns an
:class:`IdentifiedRig`; the *same* identified :class:`~smampc.model.Carima` (na = 5, nb = 4,
d = 3, Ts = 0.1 s: the paper's orders) starts the adaptive GPC and cGPC and designs the PID
(:func:`smampc.pid.design_pid`), so the baseline is a fair one. All three use the drive's
current limits 0 … 0.85 A and act against them with anti-windup (GPC: the Δu history records
the applied command; PID: back-calculation).

*The identification experiment: heat pulses and free cooling from the hold state*
(``excitation="pulses"``, :func:`~smampc.identification.heat_cool_pulses`). The wire has
return-point memory: a small signal about one current (a PRBS inside the band) moves it on
its first period and then closes a minor loop every period, leaving it where it was — the
record carries no information after the first bit (measured: the former default PRBS now
identifies a model with DC gain 0.065 mm/A, which fails the model check; on the earlier,
ratcheting kinetics it worked only because every high bit transformed more). The wire only
moves on the heating branch above its last maximum temperature and on the cooling branch
below Ms(σ), which from the hold point (71.6 °C) takes a cut to 0 A: ±10 … 50 mA leave it in
the cooling dead band. The record therefore repeats, from the hold state every experiment
starts from, a heat pulse of 0.03 … 0.12 A above the hold current for 0.5 … 2 s (contraction),
the hold current for 3 … 6 s, a cut to 0 A for 3 … 6 s (free cooling below Ms: extension) and
the hold current for 3 … 6 s (re-heating: part of the way back), durations and heights drawn
with ``pulse_seed``; 120 s, the wire moves over ≈ 1 … 3.7 mm. The long cool and rest phases
let each move finish inside its phase: with 1 … 4 s phases the re-heating started before the
cooling had shown, and the fit saw current rises followed by extension.

The fit is :func:`~smampc.identification.batch_arx` on increments (eq. 15). On this wire the
position at a constant current depends on the history, not on the current, so the
unconstrained fit's static gain is near zero (measured −0.01 … 0.04 mm/A); the fit is then
repeated as least squares under the equality ``B(1) = g·A(1)`` with ``g`` 5 % inside the
model check's DC-gain box (0.525 mm/A by default) — the box the adaptive estimator's
projection keeps θ in online. The wire's in-band heating gain (≈ 113 mm/A after 60 s of a
+2 mA step from the hold state) is far above it; what the model gets right is the response
over GPC's prediction horizon. :attr:`IdentifiedRig.validation` measures exactly that on a
**validation record that is not the identification record** (the same kind of record drawn
with ``validation_seed``, another sensor-noise seed): the NRMSE of the 1 … N2-step
predictions (:func:`~smampc.identification.horizon_fit`) against persistence (the last
measurement held). Measured (seed 0): 0.214 against persistence 0.276 (at N2 alone 0.366
against 0.439). For comparison, on the earlier ratcheting kinetics
(``SmaParameters(hysteresis="duhem")``) the former PRBS identification gives 0.227 against
persistence 0.292 on the same kind of record; on the wire with memory it gives no usable
model at all.
The PID designed from the model (Ms ≤ 1.5) has Kp ≈ 2.2 A/mm, Ki ≈ 2.4 A/(mm s).

``excitation="prbs"`` (a PRBS about the current holding the wire at ``low_position``) and
``"staircase"`` (a monotone staircase from ``low_position`` to ``high_position``: its model's
slow poles give a very soft PI that limit-cycles) are kept for comparison.

Common initial state
--------------------
Every run starts from the same wire state: settled (100 s) at the *hold current* that keeps the
wire at ``hold_position`` = 2.5 mm on the heating branch, reached from ambient (martensite).
The state ``(T, ξ)`` is exact (the Duhem kinetics keep no other memory) and is put into the
plant's ``initial_temperature``/``initial_martensite``, so ``reset()`` returns to it. The
controllers start bumplessly at the hold current (:class:`StartFromHold`).

Experiments (:data:`EXPERIMENTS`) against the paper's figures
-------------------------------------------------------------
The paper gives no amplitudes; its wire strokes ≈ 5 mm. All references live inside the band
where this wire has gain in both directions (≈ 0.4 … 4.6 mm) and start at the hold position:

``pulse`` (Figs. 3–4)
    2.5 mm → 4.0 mm at t = 2 s for 15 s, back to 2.5 mm (a heating and a cooling move; the
    control signal is plotted as in Fig. 4); 40 s; metrics from t = 2 s.
``step`` (Figs. 5–6)
    2.5 mm → 4.0 mm at t = 2 s; 30 s; metrics from the step time.
``sine20`` (Fig. 7)
    2.5 ± 1.5 mm, period 20 s, three periods; metrics after the first period.
``sine80`` (Figs. 8–9)
    2.5 ± 1.5 mm, period 80 s, two periods (the input–output plot of Fig. 9 is the second
    cycle); metrics after the first period.

±1.5 mm (1.0 … 4.0 mm) rather than ±2 mm keeps the bottom of the sine above the slow end of
the cooling branch (near Mf the wire cools at a few K/s only), where no controller has
authority. ``quick=True`` shortens every run (for tests).

Controllers (:func:`make_controller`)
-------------------------------------
``gpc``
    :class:`~smampc.adaptive.AdaptiveGpc`, closed-form law (eq. 41), the paper's tuning
    (N1 = 4, N2 = 20, Nu = 7, na = 5, nb = 4, λ = 0.25), RLS forgetting 0.98, command clamped
    into 0 … 0.85 A.
``cgpc``
    the same with ``law="qp"``: the current limits inside the optimisation (OSQP).
``pid``
    :func:`~smampc.pid.design_pid` on the same model, ``method="ms"`` (largest integral gain
    with maximum sensitivity ≤ 1.5 on the identified model), PI form, same limits,
    back-calculation anti-windup.
``pmpc``
    :class:`~smampc.pmpc.PhysicsMpc`: the wire's physics as the predictor (nominal datasheet
    parameters corrected by a grey-box fit of [h_scale, shift, ambient] to a 60-s record of
    heat pulses and free cooling taken on the rig from the hold state,
    :func:`smampc.estimation.fit_lot`), EKF state estimate, 5-s horizon, Gauss–Newton with
    candidate plans, same limits. It does not use the CARIMA model.

No supervisor is used, for any of the three: the drive's clamp (0 … 0.85 A) and overheat
guard (120 °C) are the plant's, and the spec limits are checked on the results.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smampc._lib.validation import check_int, check_range
from smampc.adaptive.controller import AdaptiveGpc, AdaptiveGpcSettings, model_check
from smampc.exceptions import IdentificationError
from smampc.gpc.constrained import ConstrainedGpc
from smampc.gpc.controller import Gpc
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
from smampc.metrics import compute_metrics
from smampc.model import Carima
from smampc.pid import Pid, PidDesign, design_pid
from smampc.plant import SmaActuator, SmaParameters
from smampc.sim import Pulse, Reference, SimResult, Sine, Step, simulate_closed_loop

__all__ = [
    "AVAILABLE_CONTROLLERS",
    "CONTROLLERS",
    "EXCITATIONS",
    "EXPERIMENTS",
    "GAIN_STEP_A",
    "QUICK_IDENTIFICATION",
    "ExperimentSpec",
    "IdentificationError",
    "IdentificationSettings",
    "IdentifiedRig",
    "StartFromHold",
    "fit_in_gain_box",
    "identify_rig",
    "in_band_gain",
    "make_controller",
    "pmpc_fit",
    "reproduce_main",
    "run_experiment",
    "settle_current",
]

FloatArray = NDArray[np.float64]

#: Identification excitations (:class:`IdentificationSettings`).
EXCITATIONS: tuple[str, ...] = ("pulses", "prbs", "staircase")

#: Controller names of the suite, in the order of the report's tables.
CONTROLLERS: tuple[str, ...] = ("gpc", "cgpc", "pid", "pmpc")
#: Every controller :func:`make_controller` builds (the suite's: ``pmpc``, the physics-model
#: MPC, carries the wire's reversal memory in its predictor and grey-box fit).
AVAILABLE_CONTROLLERS: tuple[str, ...] = CONTROLLERS


# ============================================================================ experiments
@dataclass(frozen=True)
class ExperimentSpec:
    """One experiment of the suite.

    Attributes
    ----------
    name : str
        Key in :data:`EXPERIMENTS`.
    reference : Reference
        ``r(t)`` in mm (:mod:`smampc.sim`).
    duration : float
        Run length, s.
    quick_duration : float
        Run length with ``quick=True``, s.
    figure : str
        The paper's figure(s) it mirrors.
    description : str
        One line for the report.
    """

    name: str
    reference: Reference
    duration: float
    quick_duration: float
    figure: str
    description: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration",
                           check_range("duration", self.duration, 0.0, 1e5, lo_open=True))
        object.__setattr__(self, "quick_duration",
                           check_range("quick_duration", self.quick_duration, 0.0,
                                       self.duration, lo_open=True))
        if not isinstance(self.reference, Reference):
            raise TypeError(f"reference={self.reference!r} must be a smampc.sim.Reference")

    @property
    def window(self) -> tuple[float, float]:
        """Metric window ``(t0, t1)``, s (the reference's: sines after the first period)."""
        return self.reference.window()

    def run_duration(self, quick: bool) -> float:
        """Duration of a run, s."""
        return self.quick_duration if quick else self.duration

    @property
    def is_sine(self) -> bool:
        """Whether the experiment has a tracking bound (the sines)."""
        return isinstance(self.reference, Sine)


#: Hold position (mm) every experiment starts from (see the module docstring).
HOLD_POSITION = 2.5

EXPERIMENTS: dict[str, ExperimentSpec] = {
    "pulse": ExperimentSpec(
        "pulse", Pulse(amplitude=1.5, start=2.0, width=15.0, base=HOLD_POSITION), 40.0, 25.0,
        "Figs. 3-4", "pulse 2.5 -> 4.0 -> 2.5 mm (15 s wide)",
    ),
    "step": ExperimentSpec(
        "step", Step(final=4.0, time=2.0, initial=HOLD_POSITION), 30.0, 15.0,
        "Figs. 5-6", "step 2.5 -> 4.0 mm at t = 2 s",
    ),
    "sine20": ExperimentSpec(
        "sine20", Sine(period=20.0, amplitude=1.5, offset=HOLD_POSITION), 60.0, 40.0,
        "Fig. 7", "sine 2.5 +/- 1.5 mm, period 20 s",
    ),
    "sine80": ExperimentSpec(
        "sine80", Sine(period=80.0, amplitude=1.5, offset=HOLD_POSITION), 160.0, 100.0,
        "Figs. 8-9", "sine 2.5 +/- 1.5 mm, period 80 s",
    ),
}


# ============================================================================ identification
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
            raise ValueError(f"excitation={self.excitation!r} is outside the allowed set "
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
            raise ValueError(f"validation_seed={self.validation_seed} equals pulse_seed: the "
                             "validation record must not be the identification record")
        put("validation_samples", check_int("validation_samples", self.validation_samples,
                                            100, 10**6))
        for name in ("pulse_amplitude", "heat_time", "cool_time", "rest_time"):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != 2 or not 0.0 < v[0] <= v[1]:
                raise ValueError(f"{name}={getattr(self, name)!r} must be (lo, hi) with "
                                 "0 < lo <= hi")
            put(name, v)


#: ``smampc reproduce --quick``'s identification: 30 s settles instead of 100 s and an
#: 800-sample excitation record (and validation record) instead of 1200 (a quicker, rougher
#: start-up model)
QUICK_IDENTIFICATION = IdentificationSettings(settle_time=30.0, n_samples=800,
                                              validation_samples=800)


def settle_current(
    params: SmaParameters, position: float, *, settle_time: float = 50.0, iterations: int = 15
) -> tuple[float, FloatArray]:
    """The constant current that settles the wire at ``position`` from its reset state.

    Bisection on ``[0, i_max]`` of the true contraction after ``settle_time`` at a constant
    current, starting from ``params``' reset state (ambient, martensite: the heating branch).
    The contraction is non-decreasing in the current on that path.

    Parameters
    ----------
    params : SmaParameters
        The rig.
    position : float
        Target contraction, mm, inside the stroke.
    settle_time : float
        s.
    iterations : int
        Bisection steps (15: ≈ 3e-5 A, ≈ 3 µm on the heating branch).

    Returns
    -------
    current : float
        A.
    state : ndarray, shape (2,)
        ``[T (°C), ξ]`` after settling at that current.

    Raises
    ------
    ValueError
        If ``position`` cannot be reached within ``[0, i_max]``.
    """
    position = check_range("position", position, 0.0, 10.0, lo_open=True)
    iterations = check_int("iterations", iterations, 1, 60)
    n = max(1, round(check_range("settle_time", settle_time, 0.0, 3600.0, lo_open=True)
                     / params.dt))
    plant = SmaActuator(params, seed=0)

    def run(i: float) -> tuple[float, FloatArray]:
        plant.reset()
        tr = plant.simulate(np.full(n, i))
        return float(tr.position[-1]), np.array([tr.temperature[-1], tr.martensite[-1]])

    lo, hi = 0.0, params.i_max
    x_hi, _ = run(hi)
    if x_hi < position:
        raise ValueError(
            f"position={position:g} mm is outside the reachable range: {params.i_max:g} A "
            f"settles the wire at {x_hi:.3g} mm"
        )
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if run(mid)[0] < position:
            lo = mid
        else:
            hi = mid
    current = 0.5 * (lo + hi)
    return current, run(current)[1]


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
        s, > 0.
    """
    step = check_range("step", step, 0.0, 0.1, lo_open=True)
    duration = check_range("duration", duration, 0.0, 3600.0, lo_open=True)
    plant = SmaActuator(initial_params, seed=0)
    n = max(1, round(duration / initial_params.dt))
    tr = plant.simulate(np.full(n, hold_current + step))
    return float((tr.position[-1] - tr.position[0]) / step)


def default_gpc_settings(params: SmaParameters, ident: IdentificationSettings
                         ) -> AdaptiveGpcSettings:
    """The paper's tuning with the rig's limits and sample time."""
    return AdaptiveGpcSettings(na=ident.na, nb=ident.nb, delay=ident.delay, dt=params.dt,
                               u_min=0.0, u_max=params.i_max)


def identify_rig(
    params: SmaParameters | None = None,
    *,
    seed: int = 0,
    settings: IdentificationSettings | None = None,
    gpc_settings: AdaptiveGpcSettings | None = None,
    progress: Callable[[str], None] | None = None,
) -> IdentifiedRig:
    """Run the identification experiment on the rig and design every controller from it.

    Steps (see the module docstring): hold current and common initial state by
    :func:`settle_current`; the PRBS-timed staircase from ``low_position`` to
    ``high_position`` (wire settled at the first level); :func:`batch_arx` on increments
    (eq. 15); :func:`smampc.adaptive.model_check`; :func:`smampc.pid.design_pid`.

    Parameters
    ----------
    params : SmaParameters, optional
        The rig (default ``SmaParameters()``).
    seed : int
        Sensor-noise seed of the identification run (≥ 0).
    settings : IdentificationSettings, optional
    gpc_settings : AdaptiveGpcSettings, optional
        Settings the model is checked against (default: the paper's tuning with the rig's
        ``i_max`` and ``dt``).
    progress : callable, optional
        ``progress(message)`` after each stage (settling currents, record, fit, PID design).

    Returns
    -------
    IdentifiedRig

    Raises
    ------
    IdentificationError
        If the identified model fails the adaptive controller's model check (the message
        gives the reason, the DC gain, the fit and what to change).
    """
    wall0 = time.perf_counter()
    p = SmaParameters() if params is None else params
    if not isinstance(p, SmaParameters):
        raise TypeError(f"params={params!r} must be SmaParameters")
    s = IdentificationSettings() if settings is None else settings
    seed = check_int("seed", seed, 0)
    gs = default_gpc_settings(p, s) if gpc_settings is None else gpc_settings
    if (gs.na, gs.nb, gs.delay, gs.dt) != (s.na, s.nb, s.delay, p.dt):
        raise ValueError(
            f"gpc_settings has (na, nb, delay, dt)=({gs.na}, {gs.nb}, {gs.delay}, {gs.dt:g}); "
            f"the identification gives ({s.na}, {s.nb}, {s.delay}, {p.dt:g})"
        )
    def say(msg: str) -> None:
        if progress is not None:
            progress(f"[identification] {msg} ({time.perf_counter() - wall0:.1f} s)")

    hold, state0 = settle_current(p, s.hold_position, settle_time=s.settle_time)
    initial = dataclasses.replace(p, initial_temperature=float(state0[0]),
                                  initial_martensite=float(state0[1]))
    say(f"hold current {hold:.4f} A at {s.hold_position:g} mm")
    if s.excitation == "pulses":
        i_lo, i_hi = 0.0, hold + s.pulse_amplitude[1]
        state_lo = state0
        current = _pulses(s, hold, p, s.pulse_seed, s.n_samples)
    else:
        i_lo, state_lo = settle_current(p, s.low_position, settle_time=s.settle_time)
        say(f"{i_lo:.4f} A at {s.low_position:g} mm")
        i_hi, _ = settle_current(p, s.high_position, settle_time=s.settle_time)
        say(f"{i_hi:.4f} A at {s.high_position:g} mm")
    if s.excitation == "prbs":
        amplitude = s.amplitude_fraction * (i_hi - i_lo)
        if not (amplitude > 0.0 and i_lo - amplitude >= 0.0 and i_lo + amplitude <= p.i_max):
            raise ValueError(
                f"amplitude_fraction={s.amplitude_fraction:g}: PRBS {i_lo:.4g} ± "
                f"{amplitude:.4g} A is outside [0, {p.i_max:g}] A"
            )
        current = prbs(s.n_samples, bias=i_lo, amplitude=amplitude, i_max=p.i_max,
                       order=s.prbs_order, seed=s.prbs_state, clock=s.clock)
    elif s.excitation == "staircase":  # one step up at every rising edge of the PRBS
        bits = prbs(s.n_samples, bias=0.5, amplitude=0.5, i_max=1.0, order=s.prbs_order,
                    seed=s.prbs_state, clock=s.clock)
        rising = np.cumsum(np.diff(np.concatenate([[0.0], bits])) > 0.5).astype(float)
        if rising[-1] < 2:
            raise ValueError(f"n_samples={s.n_samples}, clock={s.clock}: fewer than two steps")
        current = i_lo + (i_hi - i_lo) * rising / rising[-1]
    start = dataclasses.replace(p, initial_temperature=float(state_lo[0]),
                                initial_martensite=float(state_lo[1]))
    plant = SmaActuator(start, seed=seed)
    tr = plant.simulate(current)
    measured = tr.measured[:-1]
    fit = batch_arx(current, measured, s.na, s.nb, delay=s.delay, dt=p.dt)
    if s.excitation == "pulses":
        fit = fit_in_gain_box(fit, current, measured, gs)
    say(f"{s.excitation} record of {s.n_samples} samples fitted: DC gain "
        f"{fit.model.dc_gain:.3g} mm/A")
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
    design = design_pid(fit.model, method="ms", ms_target=1.5)
    say(f"PID designed (Ms {design.ms:.2f})")
    # the held-out validation record: the same kind of record, other draws, from the hold
    # state, another noise seed; scored over GPC's prediction horizon against persistence
    u_val = _pulses(s, hold, p, s.validation_seed, s.validation_samples)
    y_val = SmaActuator(initial, seed=seed + 1).simulate(u_val).measured[:-1]
    validation = horizon_fit(fit.model, u_val, y_val, horizon=gs.n2)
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


#: How far inside the model check's DC-gain box a constrained fit is put (relative).
GAIN_BOX_MARGIN = 0.05


def fit_in_gain_box(fit: ArxFit, u: FloatArray, y: FloatArray, gs: AdaptiveGpcSettings
                     ) -> ArxFit:
    """The least-squares fit constrained to the adaptive estimator's DC-gain box.

    On a wire with return-point memory the position at a constant current depends on the
    history, not on the current, so the unconstrained equation-error fit of a record that
    crosses both branches has a static gain near zero (measured: −0.015 … 0.04 mm/A on the
    default record) although its responses over the first seconds are right. If the fit's
    ``sign·B(1)/A(1)`` is outside ``[dc_gain_min, dc_gain_max]`` (the box the adaptive
    controller's projection keeps θ in online), the fit is repeated with the linear equality
    ``sign·B(1) = g·A(1)``, ``g`` the nearer edge moved :data:`GAIN_BOX_MARGIN` inside:
    ``θ_c = θ − M c (cᵀ M c)⁻¹ (cᵀ θ − g)``, ``M = (ΦᵀΦ)⁻¹`` (∝ the fit's covariance),
    the least-squares solution under that constraint.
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


# ============================================================================ controllers
class StartFromHold:
    """A controller that starts bumplessly at the hold current.

    ``reset()`` resets the inner controller and then presets its last command to ``u0``
    (AdaptiveGpc: the applied-command state ``u_prev``; Pid: the integral state via
    ``reset(u0)``), so the first sample continues the hold current instead of stepping from
    0 A. An AdaptiveGpc's thermal estimate starts at its model's steady state for ``u0``
    (the wire has been held there), not at ambient, so its thermal protection does not
    under-estimate the warm wire. Everything else is forwarded (``step``, ``info``,
    ``horizon``, ``track``).

    Parameters
    ----------
    inner : AdaptiveGpc or Pid
    u0 : float
        Hold current, A.
    name : str
        Label (``"gpc"``, ``"cgpc"``, ``"pid"``).
    """

    def __init__(self, inner: AdaptiveGpc | Pid | Gpc | ConstrainedGpc, u0: float, *,
                 name: str) -> None:
        if not isinstance(inner, (AdaptiveGpc, Pid, Gpc, ConstrainedGpc)):
            raise TypeError(f"inner={inner!r} must be an AdaptiveGpc, Gpc, ConstrainedGpc "
                            "or a Pid")
        self.inner = inner
        self.u0 = check_range("u0", u0, 0.0)
        self.name = name
        self.horizon = int(inner.horizon)
        self.reset()

    def reset(self) -> None:
        """Reset the inner controller, then preset its last command to ``u0``."""
        if isinstance(self.inner, AdaptiveGpc):
            self.inner.reset()
            self.inner.x[self.inner.layout["u_prev"]] = self.u0
            # the hold current is the command history: the estimate starts at the worst case
            # advanced over an unlimited hold (the model's steady state for u0)
            self.inner.reset(history=self.start_history)
            self.inner.x[self.inner.layout["u_prev"]] = self.u0
        else:
            self.inner.reset(self.u0)

    @property
    def start_history(self) -> tuple[float, float]:
        """The command history the wire starts from: ``(u0 A, inf s)`` (the hold)."""
        return (self.u0, math.inf)

    def step(self, y: float, w_future: FloatArray) -> float:
        """One sample of the inner controller (A)."""
        return float(self.inner.step(y, w_future))

    @property
    def info(self) -> dict[str, float]:
        """The inner controller's diagnostics."""
        return self.inner.info

    @property
    def theta(self) -> FloatArray | None:
        """The inner GPC's θ (the adaptive estimate, or the fixed model's), None for a PID."""
        return None if isinstance(self.inner, Pid) else self.inner.theta

    @property
    def model(self) -> Carima | None:
        """The inner GPC's model, None for a PID."""
        return None if isinstance(self.inner, Pid) else self.inner.model

    def track(self, u_applied: float) -> None:
        """Forward the applied current to the anti-windup (no-op for the adaptive GPC)."""
        if not isinstance(self.inner, AdaptiveGpc):
            self.inner.track(u_applied)

    def __repr__(self) -> str:
        return f"StartFromHold({self.name}, u0={self.u0:.5g} A, {self.inner!r})"


def make_controller(name: str, rig: IdentifiedRig, params: SmaParameters | None = None
                    ) -> Any:
    """A fresh controller ``"gpc"``, ``"cgpc"``, ``"pid"`` or ``"pmpc"`` built from ``rig``.

    ``gpc``, ``cgpc`` and ``pid`` come from ``rig``'s model (a :class:`StartFromHold`);
    ``pmpc`` is a :class:`~smampc.pmpc.PhysicsMpc` on the lot parameters fitted to its own
    identification record (:func:`pmpc_fit`, taken once per rig), started at the hold current.

    Parameters
    ----------
    name : {"gpc", "cgpc", "pid", "pmpc"}
    rig : IdentifiedRig
    params : SmaParameters, optional
        For the current limit ``i_max`` (default ``rig.params``).

    Raises
    ------
    ValueError
        Unknown name.
    """
    p = rig.params if params is None else params
    if name == "gpc":
        gs = dataclasses.replace(rig.gpc_settings, law="closed", u_max=p.i_max)
        return StartFromHold(AdaptiveGpc(rig.model, gs), rig.hold_current, name=name)
    if name == "cgpc":
        gs = dataclasses.replace(rig.gpc_settings, law="qp", u_max=p.i_max)
        return StartFromHold(AdaptiveGpc(rig.model, gs), rig.hold_current, name=name)
    if name == "pid":
        pid = rig.pid_design.pid(u_min=0.0, u_max=p.i_max)
        return StartFromHold(pid, rig.hold_current, name=name)
    if name == "pmpc":
        from smampc.pmpc import PhysicsMpc, PhysicsMpcSettings

        fit = pmpc_fit(rig, i_max=p.i_max)
        return PhysicsMpc(rig.hold_current, fit.theta,
                          PhysicsMpcSettings(u_max=p.i_max, dt=p.dt))
    raise ValueError(f"name={name!r} is not one of {AVAILABLE_CONTROLLERS}")


_PMPC_FITS: weakref.WeakKeyDictionary[IdentifiedRig, Any] = weakref.WeakKeyDictionary()


def pmpc_fit(rig: IdentifiedRig, *, i_max: float | None = None) -> Any:
    """The grey-box fit of the physics MPC for ``rig`` (run once per rig, then cached).

    The identification record (:func:`smampc.estimation.run_identification`: heat pulses and
    free cooling, 60 s) is taken on the rig's wire from the common initial state, with the
    rig's noise seed; only its (current, measurement) pairs reach the fit. A fit worse than
    :data:`smampc.estimation.MAX_FIT_RMSE` raises :class:`smampc.estimation.PoorFitError`.
    """
    from smampc.estimation import fit_lot, run_identification

    if rig in _PMPC_FITS:
        return _PMPC_FITS[rig]
    i_top = rig.params.i_max if i_max is None else i_max
    plant = SmaActuator(rig.initial_params, seed=rig.seed)
    u, y = run_identification(plant.step, rig.hold_current, i_max=i_top, dt=rig.params.dt)
    fit = fit_lot(u, y, rig.hold_current, dt=rig.params.dt).require()
    _PMPC_FITS[rig] = fit
    return fit


def run_experiment(
    experiment: str,
    controller_name: str,
    params: SmaParameters | None = None,
    *,
    seed: int = 0,
    rig: IdentifiedRig | None = None,
    quick: bool = False,
    progress: bool = False,
) -> tuple[SimResult, dict[str, float]]:
    """Run one experiment with one controller from the common initial state.

    Parameters
    ----------
    experiment : str
        Key of :data:`EXPERIMENTS`.
    controller_name : {"gpc", "cgpc", "pid", "pmpc"}
    params : SmaParameters, optional
        The rig (default ``rig.params`` or ``SmaParameters()``).
    seed : int
        Sensor-noise seed of the run (the identification, if run here, uses it too).
    rig : IdentifiedRig, optional
        Reuse an identification (default: :func:`identify_rig` on ``params``).
    quick : bool
        Shortened run.
    progress : bool
        Progress bar on stderr.

    Returns
    -------
    result : SimResult
        With metadata ``experiment``, ``controller_name``, ``seed``, ``hold_current``.
    metrics : dict[str, float]
        :func:`smampc.metrics.compute_metrics` over the experiment's window.
    """
    if experiment not in EXPERIMENTS:
        raise ValueError(f"experiment={experiment!r} is not one of {tuple(EXPERIMENTS)}")
    spec = EXPERIMENTS[experiment]
    seed = check_int("seed", seed, 0)
    if rig is None:
        rig = identify_rig(params, seed=seed)
    p = rig.params if params is None else params
    ctrl = make_controller(controller_name, rig, p)
    plant_params = dataclasses.replace(
        p, initial_temperature=float(rig.initial_state[0]),
        initial_martensite=float(rig.initial_state[1]),
    )
    plant = SmaActuator(plant_params, seed=seed)
    result = simulate_closed_loop(
        ctrl, plant, spec.reference, duration=spec.run_duration(quick), progress=progress,
        experiment=experiment, controller_name=controller_name, seed=seed,
        hold_current=rig.hold_current, quick=quick,
    )
    return result, compute_metrics(result, window=spec.window)


# ============================================================================ the suite
def _stage(msg: str) -> None:
    sys.stderr.write(msg + "\n")
    sys.stderr.flush()


def reproduce_main(out: Path, *, quick: bool = False, seed: int = 0,
                   formats: tuple[str, ...] = ("png",)) -> int:
    """``smampc reproduce``: the whole suite, figures, ``metrics.json`` and ``report.md``.

    Parameters
    ----------
    out : Path
        Output directory (created). The results are written into a staging directory
        inside it and moved into place at the end, ``metrics.json`` last: an interrupted
        run leaves the previous complete results, or no ``metrics.json`` — never one that
        describes other files. ``metrics.json["run"]`` holds the run's ``id``, ``seed``,
        ``quick``, ``smampc_version`` and UTC start/finish times.
    quick : bool
        Shortened runs, a shortened identification
        (:data:`QUICK_IDENTIFICATION`: 30 s settles, 800 samples) and a shortened bound
        (:func:`smampc.experiments.reproduce.quick_bound_settings`; it may stop at its
        iteration cap, which is not a failure here).
    seed : int
        Sensor-noise seed.
    formats : tuple of {"png", "svg", "pdf"}
        Figure formats.

    Returns
    -------
    int
        Exit code: 0 on success, 1 if the identification failed or a bound optimisation did
        not converge (the outputs are still written and say so), 2 on an invalid ``seed``
        (one line on stderr, nothing written).
    """
    from smampc.experiments.plotting import FIGURE_FORMATS
    from smampc.experiments.reproduce import run_suite, write_outputs

    try:
        seed = check_int("seed", seed, 0)
        bad = [f for f in formats if f not in FIGURE_FORMATS]
        if bad or not formats:
            raise ValueError(f"formats={list(formats)!r}: each must be one of {FIGURE_FORMATS}")
    except (TypeError, ValueError) as exc:
        print(f"smampc reproduce: {exc}", file=sys.stderr)
        return 2
    from smampc import __version__
    from smampc._lib.outputs import new_run_id, staging, utc_now

    t0 = time.perf_counter()
    out = Path(out)
    run_id = new_run_id()
    run: dict[str, Any] = {"id": run_id, "seed": seed, "quick": bool(quick),
           "smampc_version": __version__, "started_utc": utc_now()}
    _stage(f"[run] {run['id']} (seed {seed}{', quick' if quick else ''}), "
           f"smampc {__version__}")
    try:
        # --quick: shortened identification and bound (said in the progress and the README)
        suite = run_suite(seed=seed, quick=quick, progress=_stage,
                          identification=QUICK_IDENTIFICATION if quick else None,
                          quick_bound=quick)
    except IdentificationError as exc:
        _stage(f"identification failed: {exc}")
        return 1
    run["finished_utc"] = utc_now()
    with staging(out, run_id) as stage:  # published only when everything is written
        write_outputs(suite, stage, progress=_stage, run=run, formats=formats)
    _stage(f"[outputs] published in {out} (run {run_id})")
    wall = time.perf_counter() - t0
    print(f"total wall time {wall:.1f} s")
    # a start that stops at its iteration cap (the quick bound's, by design) is a normal stop
    ok = all(b.success for b in suite.bounds.values())
    return 0 if ok else 1
