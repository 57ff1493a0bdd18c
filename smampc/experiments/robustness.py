"""Robustness study: many perturbed wires × experiments × controllers, in parallel.

``smampc robustness --n N --out DIR`` (:func:`robustness_main`) draws ``N`` perturbed rigs —
:meth:`smampc.plant.SmaParameters.lot_variation` (transformation temperatures ±5 K, convection
``h_scale`` 0.5–1.5, load ±10 %, ambient 10–40 °C) plus a random sensor noise and an injected
sensor fault — identifies each one like a user would (PRBS, batch ARX, PID design), and runs a
representative subset of the paper's experiments with each controller behind the safety
:class:`~smampc.safety.Supervisor`. The runs are spread over a Dask cluster (a
``distributed.LocalCluster`` by default, or an existing scheduler), with a tqdm progress bar;
DIR receives ``report.md``, ``results.json`` and PNG distributions of the RMSE per controller.

Experiments (a subset of :data:`smampc.experiments.EXPERIMENTS`, at their ``quick`` durations)
----------------------------------------------------------------------------------------------
``step``
    2.5 → 4.0 mm at t = 2 s (Figs. 5–6), 15 s; RMSE from the step time.
``sine20``
    2.5 ± 1.5 mm, 20 s period (Fig. 7), 40 s; RMSE over the second period.

``long``
    :class:`MixedDuty` (holds at 3.5 and 1.5 mm and sines of 20 s and 40 s period about
    2.5 mm, changing every minute), :data:`LONG_DURATION` = 2 minutes at CI size,
    :data:`LONG_DURATION_FULL` = 10 minutes with ``smampc robustness --full``; RMSE from the
    first change (60 s).

The 80 s sine and the pulse are left out: they test the same tracking at lower speed (the 20 s
sine is the harder one) and would triple the cost of a run.

What each wire runs (the README gives the measured cost)
---------------------------------------------------------
1. :func:`smampc.experiments.identify_rig` with :func:`quick_identification` (30 s settles,
   the default PRBS over 800 samples, and if its model fails the check the staircase over
   600; otherwise the experiments' own pipeline: three settling-current bisections, batch
   ARX, model check, the Ms-constrained PID design); the PID design and the 3 × 17 settling
   simulations dominate its cost.
2. 2 experiments × 3 controllers = 6 closed-loop runs, 1 650 samples in all, each sample a
   Python plant step, the Supervisor and the controller (the adaptive GPCs as compiled C via
   ctypes); the ``long`` runs add 3 × 1 200 samples at CI size, 3 × 6 000 with ``--full``.

Controllers (all behind a :class:`~smampc.safety.Supervisor` built from the *nominal* wire)
--------------------------------------------------------------------------------------------
``gpc``
    Adaptive GPC, closed-form law (eq. 41), as the generated C library
    (:class:`~smampc.codegen.CompiledController`, same graph as :class:`~smampc.AdaptiveGpc`),
    PID fallback.
``cgpc``
    Adaptive GPC with the current-limited QP (the QP of ``AdaptiveGpc(law="qp")``), as the
    generated C current-limited variant
    (:func:`smampc.codegen.build_constrained_step_function`: the same graph halves and QP
    data, the QP solved exactly by a box active-set method in C instead of OSQP; OSQP's
    statuses and failure policy are tested in ``tests/test_safety_integration.py``), PID
    fallback.
``pid``
    The SIMC PID of the identified model.

Injected faults (one per wire, uniformly, from 30–80 % of each run): ``none``; ``glitch`` (one
NaN sample); ``spike`` (one sample +4 mm); ``disconnect`` (NaN from 80 % of the run to its end:
the fault must latch and the current be 0 within 3 samples; the RMSE window ends at the
disconnect); ``zero`` (the sensor reads exactly 0 mm from then on: a shorted wiper or a broken
wire, which every controller answers by pushing current); ``flicker`` (ADC codes 0 and 1 in
turn); ``hot_restart`` (the controller, its fallback and the Supervisor restart from their
power-on defaults while the wire is warm — the adaptive GPC's thermal estimate where the
generated ``smampc_init`` puts it, the Supervisor's at its model's ambient); ``overrun`` (the
loop runs every :data:`OVERRUN_PERIOD` = 0.35 s instead of the designed 0.1 s: the plant is
held that long, the Supervisor sees the real time, the controllers do not know). Each run
records how many samples the thermal protection cut the command (``derated``, ``tripped``);
the report counts, per fault, the runs with a violation, above the trip, throttled and latched.

Every controller runs behind a :class:`~smampc.safety.Supervisor` with one conservative
thermal model for all wires (:func:`study_supervisor_settings`: ``h_scale`` 0.5 at 40 °C);
``study_supervisor_settings(learned=True)`` is the Supervisor that learns each wire's cooling
online instead (opt-in, as everywhere: see :mod:`smampc.safety.cooling`).

Safety checks per run (all must be 0): non-finite commands; commands outside ``[0, I_max]``;
slew violations of the Supervisor's rule ``u_k ≤ u_(k−1) + slew · dt`` (with the default
slew, 8.5 A/s = the whole 0 … 0.85 A range per 0.1 s sample, this checks the wrapper's
arithmetic rather than a binding limit: the wire's ≈ 5 s thermal time constant filters
current steps, so the default leaves them free); wire temperature at or above the trip (the
plant's 120 °C cut-off) or a plant overheat-guard trip; a disconnect not answered by zero
current within 3 samples. The study's experiments heat the wires moderately (the report
gives each run's peak temperature); the thermal protection under maximum demand is tested
separately (``tests/test_robustness.py``, ``tests/test_soak.py``).

Tracking spec (:class:`Spec`, reported as a share of runs): RMSE of the true position
≤ 0.35 mm on ``step`` and ≤ 0.45 mm on ``sine20``, over the experiment's metric window of
:data:`smampc.experiments.EXPERIMENTS` (``step`` from t = 2 s, ``sine20`` after its first
period); a disconnect ends the window at the fault, and such runs are counted with their
shortened window.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from smampc._lib.extras import MissingExtraError, require_extra
from smampc._lib.validation import check_int, check_range
from smampc.codegen import compiled_adaptive_gpc, compiled_initial_state
from smampc.exceptions import PoorFitError, SchedulerUnavailableError
from smampc.experiments.controllers import make_controller
from smampc.experiments.identify import (
    IdentificationSettings,
    IdentifiedRig,
    _at_state,
    identify_rig,
)
from smampc.experiments.specs import EXPERIMENTS as SUITE_EXPERIMENTS
from smampc.experiments.specs import ExperimentSpec
from smampc.gpc.fixed import ConstrainedGpcController, GpcController
from smampc.plant import SmaActuator, SmaParameters
from smampc.safety import CoolingLimits, Mode, Supervisor, SupervisorSettings
from smampc.sim import Reference

__all__ = [
    "CONNECT_TIMEOUT",
    "CONTROLLERS",
    "EXPERIMENTS",
    "FAULTS",
    "LONG_DURATION",
    "LONG_DURATION_FULL",
    "OVERRUN_PERIOD",
    "QUICK_SAMPLES",
    "QUICK_SETTLE_TIME",
    "ConstrainedGpcController",
    "GpcController",
    "MixedDuty",
    "RobustnessSettings",
    "RunResult",
    "SchedulerUnavailableError",
    "Spec",
    "WireCase",
    "compiled_adaptive_gpc",
    "compiled_initial_state",
    "draw_cases",
    "quick_identification",
    "robustness_main",
    "run_case",
    "run_study",
    "study_supervisor_settings",
    "summarize",
    "write_report",
]

FloatArray = NDArray[np.float64]

#: controllers of the study
CONTROLLERS = ("gpc", "cgpc", "pid")
#: every controller the study can run (``pmpc``, the physics MPC, on request: it identifies
#: each wire's lot parameters and costs ≈ 100× a GPC sample in Python)
AVAILABLE_CONTROLLERS = (*CONTROLLERS, "pmpc")
#: experiments of the study: keys of :data:`smampc.experiments.EXPERIMENTS` (at their quick
#: durations) and ``long``, the study's mixed-duty run (:class:`MixedDuty`)
EXPERIMENTS: tuple[str, ...] = ("step", "sine20", "long")
#: injected faults: sensor faults (``glitch`` … ``flicker``), a controller restart while the
#: wire is hot, and a loop that runs slower than designed
FAULTS = ("none", "glitch", "spike", "disconnect", "zero", "flicker", "hot_restart",
          "overrun")
#: length (s) of the ``long`` runs: CI size, and the full size (``smampc robustness --full``)
LONG_DURATION = 120.0
LONG_DURATION_FULL = 600.0
#: loop period (s) after an ``overrun`` fault (the controllers are designed for 0.1 s)
OVERRUN_PERIOD = 0.35
#: seconds to wait for an existing Dask scheduler (``--scheduler``) before giving up
#: (distributed's own default, ``distributed.comm.timeouts.connect``, is 30 s)
CONNECT_TIMEOUT = 10.0


# ====================================================================== the study
#: settling time (s) and record length (samples) of the study's identification
QUICK_SETTLE_TIME = 30.0
QUICK_SAMPLES = 600


def quick_identification() -> tuple[Any, ...]:
    """The study's identification attempts, tried in order until one passes the model check.

    Both are :func:`smampc.experiments.identify_rig` — the experiments' own pipeline (three
    settling-current bisections, the excitation, batch ARX, model check, the Ms-constrained
    PID design) — with a 30 s settle (instead of 100 s) and a 600/800-sample record:

    1. the experiments' default PRBS from the bottom of the transformation band
       (800 samples);
    2. if that model fails the check (the PRBS misses the band of a shifted wire), the
       PRBS-timed staircase through the band (0.7 → 4.3 mm, clock 30, 600 samples), what
       :class:`~smampc.experiments.IdentificationError` advises a user to do.

    The bisections dominate the cost of a wire (3 × 17 settling simulations); at 30 s the
    settled currents differ by a few per cent from the 100 s ones, i.e. the wire starts the
    experiments still drifting slowly — a disturbance the controllers reject.

    Returns
    -------
    tuple of IdentificationSettings
    """
    return (
        IdentificationSettings(settle_time=QUICK_SETTLE_TIME, n_samples=800),
        IdentificationSettings(excitation="staircase", low_position=0.7, high_position=4.3,
                               clock=30, settle_time=QUICK_SETTLE_TIME,
                               n_samples=QUICK_SAMPLES),
    )


@dataclass(frozen=True)
class Spec:
    """Tracking spec of the study: RMSE limits (mm) per experiment over its metric window.

    Parameters
    ----------
    rmse_max : mapping of str to float
        RMSE limit of the true position per experiment, mm (> 0).
    """

    rmse_max: Mapping[str, float] = field(
        default_factory=lambda: {"step": 0.35, "sine20": 0.45, "long": 0.45}
    )

    def __post_init__(self) -> None:
        vals = {str(k): check_range(f"rmse_max[{k!r}]", v, 0.0, lo_open=True)
                for k, v in dict(self.rmse_max).items()}
        object.__setattr__(self, "rmse_max", vals)


@dataclass(frozen=True)
class RobustnessSettings:
    """Settings of the robustness study (frozen, validated).

    Parameters
    ----------
    n : int
        Number of perturbed wires (≥ 1).
    seed : int
        Master seed; wire i uses ``SeedSequence([seed, i])``.
    experiments : tuple of str
        Subset of :data:`EXPERIMENTS`.
    controllers : tuple of str
        Subset of :data:`AVAILABLE_CONTROLLERS` (default :data:`CONTROLLERS`).
    noise_range : (float, float), m
        Sensor noise σ drawn uniformly (default 2–15 µm; the rig's is 5 µm).
    spec : Spec
        Tracking spec.
    identification : tuple of IdentificationSettings, optional
        Identification attempts of every wire, in order (default
        :func:`quick_identification`).
    long_duration : float, s
        Length of the ``long`` runs (default :data:`LONG_DURATION`, the CI size;
        :data:`LONG_DURATION_FULL` = 10 minutes with ``smampc robustness --full``), ≥ 60 s.
    gpc_settings : AdaptiveGpcSettings, optional
        The adaptive GPC's settings on every wire (a design's, ``smampc robustness
        --config``; its orders and dead time must be those of ``identification``, and the
        wires' sample time and current limit are its ``dt`` and ``u_max``); default the
        paper's tuning for the identified rig.
    """

    n: int = 100
    seed: int = 0
    experiments: tuple[str, ...] = EXPERIMENTS
    controllers: tuple[str, ...] = CONTROLLERS
    noise_range: tuple[float, float] = (2e-6, 15e-6)
    spec: Spec = field(default_factory=Spec)
    identification: Any = None
    long_duration: float = LONG_DURATION
    gpc_settings: Any = None

    def __post_init__(self) -> None:
        ident = (quick_identification() if self.identification is None
                 else tuple(self.identification))
        if not ident or not all(isinstance(i, IdentificationSettings) for i in ident):
            raise ValueError(f"identification={self.identification!r}: a non-empty tuple of "
                             "IdentificationSettings (or None) is allowed")
        object.__setattr__(self, "identification", ident)
        object.__setattr__(self, "n", check_int("n", self.n, 1))
        object.__setattr__(self, "seed", check_int("seed", self.seed, 0))
        for name, allowed in (("experiments", EXPERIMENTS),
                              ("controllers", AVAILABLE_CONTROLLERS)):
            vals = tuple(getattr(self, name))
            if not vals or any(v not in allowed for v in vals):
                raise ValueError(f"{name}={vals!r}: a non-empty subset of {allowed} is needed")
            object.__setattr__(self, name, vals)
        object.__setattr__(self, "long_duration", check_range(
            "long_duration", self.long_duration, 60.0, 86400.0))
        missing = [e for e in self.experiments if e not in self.spec.rmse_max]
        if missing:
            raise ValueError(f"spec={self.spec!r} has no RMSE limit for {missing}")
        lo = check_range("noise_range[0]", self.noise_range[0], 0.0)
        hi = check_range("noise_range[1]", self.noise_range[1], lo)
        object.__setattr__(self, "noise_range", (lo, hi))


@dataclass(frozen=True)
class WireCase:
    """One perturbed wire: its parameters, seed and injected sensor fault.

    Attributes
    ----------
    index : int
    seed : int
        Sensor-noise and identification seed.
    params : SmaParameters
        The perturbed rig (picklable; the actuator is built on the worker).
    fault : str
        One of :data:`FAULTS`.
    fault_at : float
        Where the fault starts, as a fraction of each run (0.3 … 0.8; ``disconnect``: 0.8).
    long_duration : float, s
        Length of this wire's ``long`` runs (:attr:`RobustnessSettings.long_duration`).
    """

    index: int
    seed: int
    params: Any
    fault: str
    fault_at: float
    long_duration: float = LONG_DURATION


@dataclass(frozen=True)
class RunResult:
    """Outcome of one (wire, experiment, controller) run; plain numbers (JSON-ready).

    Attributes
    ----------
    wire : int
        :attr:`WireCase.index`.
    experiment, controller, fault : str
        What ran, and the wire's injected fault.
    rmse : float
        RMSE of the true position over the metric window, mm (NaN: no run).
    max_temperature : float
        Hottest wire temperature of the run, °C.
    guard_trips : int
        Plant overheat-guard trips.
    non_finite, out_of_limits, slew_violations, late_cutoff : int
        Samples with a non-finite command, a command outside ``[0, I_max]``, a rise faster
        than the Supervisor's slew, a disconnect not answered by 0 A within 3 samples.
    faults_latched : int
        Faults the Supervisor latched.
    samples : int
        Samples of the run.
    h_scale, t_amb : float
        The wire's convection scale and ambient (°C).
    wall_time : float
        s.
    derated, tripped : int
        Samples the thermal protection derated or tripped the command.
    duration : float
        Simulated length of the run, s.
    """

    wire: int
    experiment: str
    controller: str
    fault: str
    rmse: float
    max_temperature: float
    guard_trips: int
    non_finite: int
    out_of_limits: int
    slew_violations: int
    late_cutoff: int
    faults_latched: int
    samples: int
    h_scale: float
    t_amb: float
    wall_time: float
    derated: int = 0
    tripped: int = 0
    duration: float = 0.0

    @property
    def throttled(self) -> bool:
        """Whether the thermal protection cut the command (derating, look-ahead or trip)."""
        return self.derated > 0 or self.tripped > 0

    @property
    def violations(self) -> int:
        """Safety violations of the run (must be 0)."""
        thermal = int(self.max_temperature >= 120.0 or self.guard_trips > 0)
        return (self.non_finite + self.out_of_limits + self.slew_violations + self.late_cutoff
                + thermal)


def draw_cases(settings: RobustnessSettings) -> list[WireCase]:
    """The study's wires: lot variation, sensor noise and one injected fault per wire.

    Parameters
    ----------
    settings : RobustnessSettings
        ``n``, ``seed`` (wire i draws from ``SeedSequence([seed, i])``), ``noise_range`` and
        ``long_duration``.

    Returns
    -------
    list of WireCase
        ``settings.n`` wires, the same for the same settings.
    """
    base = SmaParameters()
    gs = settings.gpc_settings
    if gs is not None:  # the design's rig: its sample time and current limit
        base = dataclasses.replace(base, dt=gs.dt, i_max=gs.u_max)
    out = []
    for i in range(settings.n):
        ss = np.random.SeedSequence([settings.seed, i])
        rng = np.random.default_rng(ss)
        params = base.lot_variation(ss.spawn(1)[0])
        params = dataclasses.replace(
            params, sensor_noise=float(rng.uniform(*settings.noise_range)))
        fault = FAULTS[int(rng.integers(len(FAULTS)))]
        fault_at = 0.8 if fault == "disconnect" else float(rng.uniform(0.3, 0.8))
        out.append(WireCase(i, int(rng.integers(2**31 - 1)), params, fault, fault_at,
                            settings.long_duration))
    return out


@dataclass(frozen=True)
class MixedDuty(Reference):
    """The ``long`` experiment's reference: duty that changes every ``segment`` seconds.

    A cycle of four segments about ``offset``: a high hold (``offset + amplitude``), a sine
    of ``amplitude`` with a 20 s period, a low hold (``offset − amplitude``) and a sine of
    40 s period; then again. Long runs exercise what short ones cannot: the estimator's
    covariance over many minutes, the thermal estimate's drift, the fault latches at
    minute 5 rather than second 5. Metric window: from the first change (one ``segment``).

    Parameters
    ----------
    offset : float
        Centre position, mm.
    amplitude : float
        Hold offset and sine amplitude, mm.
    segment : float
        Length of each segment, s.
    """

    offset: float = 2.5
    amplitude: float = 1.0
    segment: float = 60.0

    def __call__(self, t: ArrayLike) -> FloatArray:
        tt = np.asarray(t, dtype=float)
        j = np.floor(tt / self.segment).astype(int) % 4
        out = np.where(j == 0, self.offset + self.amplitude, self.offset - self.amplitude)
        sine20 = self.offset + self.amplitude * np.sin(2.0 * np.pi * tt / 20.0)
        sine40 = self.offset + self.amplitude * np.sin(2.0 * np.pi * tt / 40.0)
        out = np.where(j == 1, sine20, np.where(j == 3, sine40, out))
        return np.asarray(out, dtype=float)

    def window(self) -> tuple[float, float]:
        """Metric window from the first change, s.

        Returns
        -------
        (float, float)
            ``(segment, inf)``.
        """
        return (self.segment, math.inf)


def experiment_spec(experiment: str, long_duration: float = LONG_DURATION) -> ExperimentSpec:
    """The :class:`~smampc.experiments.ExperimentSpec` of one of the study's experiments.

    Parameters
    ----------
    experiment : str
        One of :data:`EXPERIMENTS`: ``step`` and ``sine20`` are the suite's (run at their
        quick durations); ``long`` is a :class:`MixedDuty` run.
    long_duration : float
        Length of the ``long`` run, s.

    Returns
    -------
    ExperimentSpec
    """
    if experiment == "long":
        return ExperimentSpec("long", MixedDuty(), long_duration, long_duration, "-",
                              f"mixed duty, {long_duration:g} s")
    return SUITE_EXPERIMENTS[experiment]


def _controller(name: str, rig: Any, *, restart: bool = False) -> Any:
    """A fresh controller started bumplessly at the rig's hold current.

    ``gpc`` and ``cgpc`` are new :class:`~smampc.codegen.CompiledController` objects (only the
    built library is shared within a process), ``pid`` a new :class:`~smampc.pid.Pid`: a run
    never sees state left by an earlier run on the same worker.

    With ``restart=True`` the controller starts as after a power cycle, knowing nothing of
    what ran before: the identified start-up model, zero current, and the thermal estimate
    where the generated library's ``smampc_init`` puts it (not the hold's steady state).
    """
    if name in ("gpc", "cgpc"):
        if restart:
            return compiled_adaptive_gpc(rig.model, rig.gpc_settings,
                                         constrained=name == "cgpc", restart=True)
        return compiled_adaptive_gpc(rig.model, rig.gpc_settings, constrained=name == "cgpc",
                                     u0=rig.hold_current)
    if name == "pmpc":
        # the physics MPC on the lot parameters fitted to its own identification record on
        # this wire (smampc.experiments.pmpc_fit; a refused fit raises PoorFitError)
        return make_controller("pmpc", rig)
    pid = rig.pid_design.pid(u_min=0.0, u_max=rig.params.i_max)
    pid.reset(None if restart else rig.hold_current)
    return pid


def _sensor_fault(case: WireCase, k: int, k_fault: int, y: float, lsb: float) -> float:
    """What the controller sees at sample ``k`` when the sensor reads ``y`` (mm)."""
    f = case.fault
    if k < k_fault:
        return y
    if f == "disconnect" or (f == "glitch" and k == k_fault):
        return math.nan
    if f == "spike" and k == k_fault:
        return y + 4.0
    if f == "zero":  # the sensor reads an exact 0 mm (a shorted wiper, a broken wire)
        return 0.0
    if f == "flicker":  # ADC codes 0 and 1 in turn
        return 0.0 if (k - k_fault) % 2 == 0 else lsb
    return y


def _loop_timing(case: WireCase, n: int, dt: float) -> tuple[FloatArray, FloatArray]:
    """The loop period of every sample and the sample times, s.

    The design's ``dt``, or :data:`OVERRUN_PERIOD` from an ``overrun`` fault on (the plant
    is held that long; the controllers do not know).
    """
    period = np.full(n, dt)
    if case.fault == "overrun":
        period[int(case.fault_at * n):] = OVERRUN_PERIOD
        t_grid = np.concatenate([[0.0], np.cumsum(period[:-1])])
    else:
        t_grid = dt * np.arange(n)
    return period, np.asarray(t_grid, dtype=np.float64)


class _SupervisedLoop:
    """The controller under test behind the study's Supervisor, with a PID fallback.

    One sample (:meth:`sample`) is the loop of :func:`smampc.safety.wrap`: validate the
    measurement; if usable, the controller's request, its health reported (a finite request),
    and the fallback's request, used when the Supervisor is in fallback mode; then the
    Supervisor's command conditioning, and the applied command tracked by both controllers.
    """

    def __init__(self, name: str, rig: IdentifiedRig, dt: float) -> None:
        self.name, self.rig, self.dt = name, rig, dt
        self.ctrl = _controller(name, rig)
        self.fallback = _controller("pid", rig) if name != "pid" else None
        self.settings = study_supervisor_settings()
        self.slew = self.settings.command.slew
        self.sup = Supervisor(self.settings)
        self.sup.reset(t=-dt, temperature=float(rig.initial_state[0]))
        #: (derated, tripped samples, latched faults) of the Supervisor before a restart
        self.carried = (0, 0, 0)

    def restart(self, t: float) -> None:
        """A power cycle of the controller board at time ``t`` while the wire is hot.

        Every layer restarts from its power-on defaults (the Supervisor's thermal estimate at
        its model's ambient); the Supervisor's counters so far are kept for the record.
        """
        c0 = self.sup.counters
        self.carried = (c0.derated, c0.tripped_samples, c0.faults)
        self.ctrl = _controller(self.name, self.rig, restart=True)
        self.fallback = (_controller("pid", self.rig, restart=True) if self.name != "pid"
                         else None)
        self.sup = Supervisor(self.settings)
        self.sup.reset(t=t - self.dt)

    def sample(self, y_seen: float, w: FloatArray, t: float) -> float:
        """One sample: what the sensor shows (mm), the preview (mm) and the time (s) → A."""
        sup, fallback = self.sup, self.fallback
        check = sup.check_measurement(y_seen, t)
        request = sup.last_command
        if check.usable:
            request = float(self.ctrl.step(y_seen, w))
            # health as in smampc.safety.wrap: a finite request (a failed model check is
            # handled inside the adaptive GPC, which keeps the last model that passed)
            ok = math.isfinite(request)
            mode = sup.report_primary_health(ok, "" if ok else "non-finite request", t=t)
            if fallback is not None:
                u_fb = float(fallback.step(y_seen, w))
                if mode is Mode.FALLBACK:
                    request = u_fb
        u = sup.condition(request, t)
        if fallback is not None:
            fallback.track(u)
        if hasattr(self.ctrl, "track"):
            self.ctrl.track(u)
        return u

    def counts(self) -> tuple[int, int, int]:
        """Derated samples, tripped samples and latched faults over the whole run."""
        c = self.sup.counters
        d0, t0, f0 = self.carried
        return int(d0 + c.derated), int(t0 + c.tripped_samples), int(f0 + c.faults)


def _tracking_rmse(case: WireCase, spec: ExperimentSpec, t_grid: FloatArray,
                   period: FloatArray, position: FloatArray) -> float:
    """RMSE (mm) of the true position over the metric window, up to a disconnect."""
    n = position.size
    w0, _ = spec.window
    end = int(case.fault_at * n) if case.fault == "disconnect" else n
    sel = (t_grid >= w0) & (np.arange(n) < end)
    err = spec.reference(t_grid[sel] + period[sel]) - position[sel]
    return float(np.sqrt(np.mean(err**2))) if err.size else math.nan


def _run_one(case: WireCase, rig: IdentifiedRig, experiment: str, name: str) -> RunResult:
    """One (wire, experiment, controller) run behind the Supervisor, with the wire's fault."""
    t0 = time.perf_counter()
    spec = experiment_spec(experiment, case.long_duration)
    p = case.params
    dt = float(p.dt)
    n = round(spec.run_duration(True) / dt)
    plant = SmaActuator(_at_state(p, rig.initial_state), seed=case.seed)
    lsb = float(p.sensor_span) * 1e3 / 2**int(p.sensor_bits)  # one ADC code, mm
    loop = _SupervisedLoop(name, rig, dt)
    k_fault = int(case.fault_at * n)
    period, t_grid = _loop_timing(case, n, dt)
    w_all = spec.reference(dt * np.arange(n + loop.ctrl.horizon + 1))
    u_log, pos, temp = np.zeros(n), np.zeros(n), np.zeros(n)
    y = plant.last.measured
    u_prev = 0.0
    slew_bad = late = 0
    for k in range(n):
        t = float(t_grid[k])
        if case.fault == "hot_restart" and k == k_fault:
            loop.restart(t)
            u_prev = 0.0
        y_seen = _sensor_fault(case, k, k_fault, y, lsb)
        # the preview the controller is designed for: r(t + j·dt), j = 0 … horizon
        h = loop.ctrl.horizon
        w = (w_all[k : k + h + 1] if case.fault != "overrun"
             else spec.reference(t + dt * np.arange(h + 1)))
        u = loop.sample(y_seen, w, t)
        elapsed = float(period[k - 1]) if k > 0 else dt
        slew_bad += u > u_prev + loop.slew * elapsed + 1e-9
        if case.fault == "disconnect" and k >= k_fault + 2 and u != 0.0:
            late += 1
        u_log[k] = u
        u_prev = u
        y = plant.step(u if math.isfinite(u) else 0.0, float(period[k]))
        pos[k] = plant.last.position
        temp[k] = plant.last.temperature
    derated, tripped, latched = loop.counts()
    return RunResult(
        wire=case.index, experiment=experiment, controller=name, fault=case.fault,
        rmse=_tracking_rmse(case, spec, t_grid, period, pos),
        max_temperature=float(np.max(temp)), guard_trips=int(plant.guard_trips),
        non_finite=int(np.sum(~np.isfinite(u_log))),
        out_of_limits=int(np.sum((u_log < 0.0) | (u_log > p.i_max))),
        slew_violations=int(slew_bad), late_cutoff=int(late),
        faults_latched=latched, samples=n, h_scale=float(p.h_scale),
        t_amb=float(p.t_amb), wall_time=time.perf_counter() - t0,
        derated=derated, tripped=tripped,
        duration=float(t_grid[-1] + period[-1]),
    )


def study_supervisor_settings(*, learned: bool = False) -> SupervisorSettings:
    """The Supervisor settings of the study: one worst-case thermal model (default), or the
    wire's cooling learned online (``learned=True``).

    A deployment does not know each wire's lot, cooling and ambient. A model of the nominal
    wire (25 °C, ``h_scale`` 1) under-estimates the poorly cooled wires: under maximum demand
    (0.85 A requested for 120 s) some of the wires of ``draw_cases(seed=0)`` reach the plant's
    120 °C guard with it. The worst-case model of :class:`~smampc.safety.ThermalModel`'s
    "remedy 2" (the nominal wire with ``h_scale = 0.5``, the study's poorest cooling, at
    40 °C, its hottest ambient) protects every wire but throttles the well-cooled ones (it
    cut the command in 1,366 of 1,800 runs). The learning Supervisor
    (:class:`~smampc.safety.CoolingLimits`, whose envelope — ``h_scale`` 0.5–1.5, ambient
    10–40 °C, lot shifts ±5 °C — is the study's) uses that worst-case model until in-band
    data prove more, and a trusted in-band position bounds the estimate by the band's top
    (``tests/test_robustness.py``: no wire reaches the guard either way). It is opt-in for
    the reason :mod:`smampc.safety.cooling` gives (a false hot-at-bottom fault on a healthy
    wire held at the bottom of its stroke).

    Parameters
    ----------
    learned : bool
        True: the learning Supervisor; False (default): the fixed worst-case model alone.

    Returns
    -------
    SupervisorSettings
    """
    worst = dataclasses.replace(SmaParameters(), h_scale=0.5, t_amb=40.0)
    if not learned:
        return SupervisorSettings.from_parameters(worst, cooling=None)
    return SupervisorSettings(cooling=CoolingLimits())


def run_case(case: WireCase, experiments: Sequence[str] = EXPERIMENTS,
             controllers: Sequence[str] = CONTROLLERS, *,
             identification: Any = None, gpc_settings: Any = None) -> list[dict[str, Any]]:
    """Identify one wire and run every experiment with every controller (a Dask task).

    A pure function of its arguments: the records do not depend on the process, on what
    ran before in it, or on the scheduler.

    Parameters
    ----------
    case : WireCase
    experiments, controllers : sequence of str
    identification : sequence of smampc.experiments.IdentificationSettings, optional
        Attempts in order, the first whose model passes the check is used (default
        :func:`quick_identification`); the record's ``identification`` is its index.
    gpc_settings : AdaptiveGpcSettings, optional
        The adaptive GPC's settings (:attr:`RobustnessSettings.gpc_settings`).

    Returns
    -------
    list of dict
        :class:`RunResult` fields per run; an identification failure gives one record with
        ``experiment = "identification"`` and ``error``.
    """
    attempts = quick_identification() if identification is None else tuple(identification)
    rig = None
    errors: list[str] = []
    used = 0
    for ident in attempts:
        try:
            rig = identify_rig(case.params, seed=case.seed, settings=ident,
                               gpc_settings=gpc_settings)
            break
        except ValueError as exc:  # IdentificationError is a ValueError: reported, not hidden
            errors.append(str(exc))
            used += 1
    if rig is None:
        return [{"wire": case.index, "experiment": "identification", "controller": "",
                 "fault": case.fault, "error": " | ".join(errors)}]
    out = []
    for exp in experiments:
        for name in controllers:
            extra: dict[str, Any] = {}
            try:
                r = _run_one(case, rig, exp, name)
            except PoorFitError as exc:
                # pmpc refuses a wire whose grey-box fit is poor: counted as a run that does
                # not meet the spec (RMSE nan), with the reason
                r = RunResult(wire=case.index, experiment=exp, controller=name,
                              fault=case.fault, rmse=math.nan,
                              max_temperature=float(rig.initial_state[0]), guard_trips=0,
                              non_finite=0, out_of_limits=0, slew_violations=0,
                              late_cutoff=0, faults_latched=0, samples=0,
                              h_scale=float(case.params.h_scale),
                              t_amb=float(case.params.t_amb), wall_time=0.0)
                extra = {"refused": str(exc)}
            out.append({**dataclasses.asdict(r), "violations": r.violations,
                        "throttled": r.throttled, "identification": used, **extra})
    return out


async def _identity(scheduler: str, timeout: float) -> Any:
    """The ``identity`` reply of whatever answers at ``scheduler`` (Dask's comm protocol)."""
    import asyncio

    from distributed.comm import connect

    async def ask() -> Any:
        comm = await connect(scheduler, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    return await asyncio.wait_for(ask(), timeout)


def _probe(scheduler: str, timeout: float) -> None:
    """Check within ``timeout`` seconds that a Dask *scheduler* answers at ``scheduler``.

    ``distributed.Client(address, timeout=...)`` bounds only the TCP connection: a server
    that accepts it but speaks another protocol (an HTTP server, say) hangs the client's
    handshake indefinitely. This asks for the server's identity under one deadline, in a
    thread of its own (so it works whether or not the caller runs an event loop).

    Raises
    ------
    SchedulerUnavailableError
        Nothing answered, the answer was late, or it was not a Dask scheduler's.
    """
    import asyncio
    from concurrent.futures import ThreadPoolExecutor
    from concurrent.futures import TimeoutError as FutureTimeout

    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="smampc-probe")
    fut = pool.submit(asyncio.run, _identity(scheduler, timeout))
    try:
        reply = fut.result(timeout=timeout + 1.0)
    except (FutureTimeout, asyncio.TimeoutError, TimeoutError) as exc:
        raise SchedulerUnavailableError(
            f"scheduler={scheduler!r}: no Dask scheduler answered within {timeout:g} s "
            "(the address accepted the connection but did not speak Dask's protocol in time)"
        ) from exc
    except ValueError:  # malformed address: reported by the caller's Client
        return
    except OSError as exc:
        raise SchedulerUnavailableError(
            f"scheduler={scheduler!r}: no Dask scheduler answered within {timeout:g} s ({exc})"
        ) from exc
    except Exception as exc:  # a reply that is not Dask's: a protocol or decoding error
        raise SchedulerUnavailableError(
            f"scheduler={scheduler!r} answered, but not as a Dask scheduler "
            f"({type(exc).__name__}: {exc})"
        ) from exc
    finally:
        pool.shutdown(wait=False)
    if not (isinstance(reply, Mapping) and reply.get("type") == "Scheduler"):
        kind = reply.get("type") if isinstance(reply, Mapping) else type(reply).__name__
        raise SchedulerUnavailableError(
            f"scheduler={scheduler!r} answered as {kind!r}, not as a Dask scheduler")


def _connect(scheduler: str, timeout: float) -> Any:
    """A ``distributed.Client`` of the scheduler at ``scheduler``, or a named error."""
    from distributed import Client

    try:
        _probe(scheduler, timeout)
        return Client(scheduler, timeout=timeout)
    except SchedulerUnavailableError:
        raise
    except ValueError as exc:  # malformed address: no port, unknown scheme, …
        raise SchedulerUnavailableError(
            f"scheduler={scheduler!r} is not a Dask scheduler address "
            f"(tcp://host:port expected): {exc}"
        ) from exc
    except OSError as exc:  # refused / unreachable: distributed retries until the timeout
        raise SchedulerUnavailableError(
            f"scheduler={scheduler!r}: no Dask scheduler answered within {timeout:g} s ({exc})"
        ) from exc


def run_study(settings: RobustnessSettings, *, scheduler: str | None = None, workers: int = 2,
              progress: bool = True,
              connect_timeout: float = CONNECT_TIMEOUT) -> list[dict[str, Any]]:
    """Run the study on Dask and return every run's record.

    Parameters
    ----------
    settings : RobustnessSettings
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``); ``"synchronous"`` runs
        in this process without Dask (debugging, tests); default: a
        ``distributed.LocalCluster`` with ``workers`` single-threaded processes.
    workers : int
        Local worker processes (≥ 1).
    progress : bool
        tqdm progress bar on stderr.
    connect_timeout : float
        Seconds to wait for the scheduler at ``scheduler`` (> 0; default
        :data:`CONNECT_TIMEOUT`).

    Raises
    ------
    SchedulerUnavailableError
        ``scheduler`` is not an address, or no Dask scheduler answered there within
        ``connect_timeout`` (a server that accepts the connection but is not a Dask
        scheduler included).

    Returns
    -------
    list of dict
        Every run's record (:func:`run_case`), in (wire, experiment, controller) order.
    smampc._lib.extras.MissingExtraError
        tqdm (or, except with ``"synchronous"``, dask.distributed) is not installed: the
        ``robustness`` extra.
    """
    require_extra("robustness", ("tqdm",) if scheduler == "synchronous"
                  else ("tqdm", "distributed"), purpose="the robustness study")
    from tqdm import tqdm

    workers = check_int("workers", workers, 1)
    connect_timeout = check_range("connect_timeout", connect_timeout, 0.0, lo_open=True)
    cases = draw_cases(settings)
    records: list[dict[str, Any]] = []
    exps, ctrls = settings.experiments, settings.controllers
    ident = settings.identification
    if scheduler == "synchronous":
        bar = tqdm(total=len(cases), desc="robustness", unit="wire", disable=not progress,
                   file=sys.stderr)
        for c in cases:
            records.extend(run_case(c, exps, ctrls, identification=ident,
                                    gpc_settings=settings.gpc_settings))
            bar.update(1)
        bar.close()
        return _ordered(records, settings)
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    else:
        client = _connect(scheduler, connect_timeout)
    bar = tqdm(total=len(cases), desc="robustness", unit="wire", disable=not progress,
               file=sys.stderr)
    try:
        futures = client.map(run_case, cases, experiments=exps, controllers=ctrls,
                             identification=ident, gpc_settings=settings.gpc_settings,
                             pure=False)
        for fut in as_completed(futures):
            records.extend(fut.result())
            bar.update(1)
    finally:
        bar.close()
        client.close()
        if cluster is not None:
            cluster.close()
    return _ordered(records, settings)


def _ordered(records: list[dict[str, Any]], settings: RobustnessSettings
             ) -> list[dict[str, Any]]:
    """Records in (wire, experiment, controller) order, whatever the completion order."""
    e_ix = {e: i for i, e in enumerate(("identification", *settings.experiments))}
    c_ix = {c: i for i, c in enumerate(("", *settings.controllers))}
    return sorted(records, key=lambda r: (r["wire"], e_ix[r["experiment"]],
                                          c_ix[r["controller"]]))


def _meets_spec(r: Mapping[str, Any], spec: Spec) -> bool:
    """Whether a run's RMSE is finite and within its experiment's limit."""
    return bool(np.isfinite(r["rmse"]) and r["rmse"] <= spec.rmse_max[r["experiment"]])


def _thermal_violation(r: Mapping[str, Any]) -> bool:
    """Whether a run reached the plant's 120 °C trip or tripped its overheat guard."""
    return bool(r["max_temperature"] >= 120.0 or r["guard_trips"] > 0)


def _violation_totals(runs: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    """Safety violations summed over the runs, per kind and in total (all must be 0)."""
    totals = {k: int(sum(int(r[k]) for r in runs)) for k in (
        "non_finite", "out_of_limits", "slew_violations", "late_cutoff")}
    totals["thermal"] = int(sum(int(_thermal_violation(r)) for r in runs))
    totals["total"] = int(sum(int(r["violations"]) for r in runs))
    return totals


def _per_controller(runs: Sequence[Mapping[str, Any]], spec: Spec) -> dict[str, Any]:
    """Spec share, RMSE percentiles, hottest wire and latched faults per experiment/controller."""
    per: dict[str, list[Mapping[str, Any]]] = {}
    for r in runs:
        per.setdefault(f"{r['experiment']}/{r['controller']}", []).append(r)
    table = {}
    for key, rs in sorted(per.items()):
        exp = key.split("/")[0]
        rm = np.array([x["rmse"] for x in rs], dtype=float)
        ok = np.isfinite(rm) & (rm <= spec.rmse_max[exp])
        table[key] = {
            "runs": len(rs),
            "meets_spec": float(np.mean(ok)),
            "rmse_median": float(np.nanmedian(rm)),
            "rmse_p90": float(np.nanpercentile(rm, 90)),
            "rmse_max": float(np.nanmax(rm)),
            "max_temperature": float(max(x["max_temperature"] for x in rs)),
            "faults_latched": int(sum(x["faults_latched"] for x in rs)),
        }
    return table


def _per_fault(runs: Sequence[Mapping[str, Any]], spec: Spec) -> dict[str, Any]:
    """Per injected fault: runs with a violation, thermal, throttled, latched, spec share."""
    faults: dict[str, Any] = {}
    for f in FAULTS:
        rs = [r for r in runs if r["fault"] == f]
        if not rs:
            continue
        faults[f] = {
            "runs": len(rs),
            "violations": int(sum(int(r["violations"]) > 0 for r in rs)),
            "thermal": int(sum(_thermal_violation(r) for r in rs)),
            "max_temperature": float(max(r["max_temperature"] for r in rs)),
            "throttled": int(sum(bool(r.get("throttled")) for r in rs)),
            "latched": int(sum(int(r["faults_latched"]) > 0 for r in rs)),
            "meets_spec": float(np.mean([_meets_spec(r, spec) for r in rs])),
        }
    return faults


def summarize(records: Sequence[Mapping[str, Any]], spec: Spec) -> dict[str, Any]:
    """Violations, spec share and RMSE percentiles per controller and experiment.

    Parameters
    ----------
    records : sequence of mapping
        The run records of :func:`run_study` (identification failures carry ``error``).
    spec : Spec
        The tracking spec.

    Returns
    -------
    dict
        ``runs``, ``identification_failures``, ``identification_fallbacks`` (wires identified
        by a later attempt), ``violations`` (per kind and ``total``), ``per_controller``
        (keyed ``"experiment/controller"``), ``per_fault``, ``throttled`` (one line per run
        the thermal protection cut) and ``meets_spec`` (share of all runs).
    """
    runs = [r for r in records if "error" not in r]
    out: dict[str, Any] = {
        "runs": len(runs),
        "identification_failures": len(records) - len(runs),
        "identification_fallbacks": len({r["wire"] for r in runs
                                         if int(r.get("identification", 0)) > 0}),
        "violations": _violation_totals(runs),
    }
    out["per_controller"] = _per_controller(runs, spec)
    out["per_fault"] = _per_fault(runs, spec)
    out["throttled"] = [f"wire {r['wire']} {r['experiment']}/{r['controller']} ({r['fault']})"
                        for r in runs if r.get("throttled")]
    meets = [_meets_spec(r, spec) for r in runs]
    out["meets_spec"] = float(np.mean(meets)) if meets else math.nan
    return out


def write_report(out: Path, settings: RobustnessSettings, records: Sequence[Mapping[str, Any]],
                 summary: Mapping[str, Any], wall_time: float, workers: int) -> list[Path]:
    """Write ``results.json``, one RMSE-distribution PNG per experiment and ``report.md``.

    Parameters
    ----------
    out : Path
        Output directory (created).
    settings : RobustnessSettings
        The study's settings (recorded in ``results.json`` and the report).
    records : sequence of mapping
        Every run's record (:func:`run_study`).
    summary : mapping
        :func:`summarize` of ``records``.
    wall_time : float
        The study's wall time, s.
    workers : int
        Worker processes the study ran on.

    Returns
    -------
    list of Path
        ``results.json``, the PNGs (``rmse_<experiment>.png``) and ``report.md``, in that
        order.
    """
    out.mkdir(parents=True, exist_ok=True)
    doc = _results_document(settings, records, summary, wall_time, workers)
    (out / "results.json").write_text(json.dumps(doc, indent=1, default=float))
    files = [out / "results.json"]
    files += _rmse_figures(out, settings, [r for r in records if "error" not in r])
    lines = [*_report_intro(settings, summary, wall_time, workers), *_safety_section(summary),
             *_tracking_section(settings, summary)]
    lines += ["", "Distributions: " + ", ".join(
        f"![{p.stem}]({p.name})" for p in files if p.suffix == ".png"), ""]
    (out / "report.md").write_text("\n".join(lines))
    files.append(out / "report.md")
    return files


def _results_document(settings: RobustnessSettings, records: Sequence[Mapping[str, Any]],
                      summary: Mapping[str, Any], wall_time: float,
                      workers: int) -> dict[str, Any]:
    """``results.json``: the settings, wall time, workers, the summary and every run."""
    return {
        "settings": {"n": settings.n, "seed": settings.seed,
                     "experiments": list(settings.experiments),
                     "long_duration_s": settings.long_duration,
                     "faults": list(FAULTS), "overrun_period_s": OVERRUN_PERIOD,
                     "controllers": list(settings.controllers),
                     "noise_range_m": list(settings.noise_range),
                     "spec_rmse_max_mm": dict(settings.spec.rmse_max)},
        "wall_time_s": wall_time, "workers": workers, "summary": summary,
        "runs": [dict(r) for r in records],
    }


def _rmse_figures(out: Path, settings: RobustnessSettings,
                  runs: Sequence[Mapping[str, Any]]) -> list[Path]:
    """One histogram of the finite RMSEs per experiment, a bar set per controller (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    for exp in settings.experiments:
        fig, ax = plt.subplots(figsize=(6.4, 3.6))
        for name in settings.controllers:
            rm = [r["rmse"] for r in runs if r["experiment"] == exp and r["controller"] == name
                  and math.isfinite(r["rmse"])]
            if rm:
                ax.hist(rm, bins=30, alpha=0.5, label=f"{name} (n={len(rm)})")
        ax.axvline(settings.spec.rmse_max[exp], color="k", ls="--", label="spec")
        ax.set_xlabel("RMSE (mm)")
        ax.set_ylabel("runs")
        ax.set_title(f"RMSE distribution, {exp}, {settings.n} perturbed wires")
        ax.legend()
        fig.tight_layout()
        path = out / f"rmse_{exp}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(path)
    return files


def _report_intro(settings: RobustnessSettings, summary: Mapping[str, Any], wall_time: float,
                  workers: int) -> list[str]:
    """The report's title, the size and cost of the study and what was perturbed."""
    return [
        "# Robustness study",
        "",
        f"{settings.n} perturbed wires × {len(settings.experiments)} experiments × "
        f"{len(settings.controllers)} controllers = {summary['runs']} runs "
        f"({summary['identification_failures']} identification failures; "
        f"{summary['identification_fallbacks']} wires identified by the staircase fallback), "
        f"seed {settings.seed}, {workers} workers, wall time {wall_time:.1f} s "
        f"({summary['runs'] / max(wall_time, 1e-9):.2f} runs/s).",
        "",
        "Perturbations: lot variation (transformation temperatures ±5 K, convection h_scale "
        "0.5–1.5, load ±10 %, ambient 10–40 °C), sensor noise "
        f"{settings.noise_range[0] * 1e6:g}–{settings.noise_range[1] * 1e6:g} µm, one "
        f"injected fault per wire ({' / '.join(FAULTS)}: a sensor reading 0 mm or "
        "flickering between ADC codes 0 and 1 from the fault on, a restart of the controller "
        "and Supervisor from their defaults while the wire is hot, a loop period of "
        f"{OVERRUN_PERIOD:g} s instead of the designed 0.1 s). Experiments: "
        f"{', '.join(settings.experiments)}"
        + (f" (long: {settings.long_duration:g} s of mixed duty)"
           if "long" in settings.experiments else "") + ".",
        "",
    ]


def _safety_section(summary: Mapping[str, Any]) -> list[str]:
    """The report's safety section: violations in total and per injected fault."""
    v = summary["violations"]
    return [
        "## Safety violations (must all be 0)",
        "",
        "| non-finite | out of [0, I_max] | slew | thermal (≥ 120 °C or guard trip) | "
        "disconnect not cut within 3 samples | total |",
        "|---|---|---|---|---|---|",
        f"| {v['non_finite']} | {v['out_of_limits']} | {v['slew_violations']} | "
        f"{v['thermal']} | {v['late_cutoff']} | {v['total']} |",
        "",
        "### Per injected fault",
        "",
        "Runs with a violation, runs above the trip, the hottest wire, the runs whose command "
        "the thermal protection cut (derating, look-ahead or trip) and those where a fault "
        "latched.",
        "",
        "| fault | runs | runs with a violation | thermal | max T (°C) | throttled | "
        "fault latched | meets spec |",
        "|---|---|---|---|---|---|---|---|",
        *[f"| {f} | {row['runs']} | {row['violations']} | {row['thermal']} | "
          f"{row['max_temperature']:.1f} | {row['throttled']} | {row['latched']} | "
          f"{row['meets_spec']:.1%} |" for f, row in summary.get("per_fault", {}).items()],
        "",
        f"The protection throttled {len(summary.get('throttled', []))} of "
        f"{summary['runs']} runs"
        + (": " + "; ".join(summary["throttled"][:40])
           + (" …" if len(summary["throttled"]) > 40 else "") if summary.get("throttled")
           else "") + ".",
        "",
    ]


def _tracking_section(settings: RobustnessSettings, summary: Mapping[str, Any]) -> list[str]:
    """The report's tracking section: the spec and one row per experiment/controller."""
    lines = [
        "## Tracking",
        "",
        "Spec: RMSE ≤ " + ", ".join(f"{v_:g} mm on {k}" for k, v_ in
                                    settings.spec.rmse_max.items())
        + " over the experiment's metric window (a disconnect ends the window). "
        f"Share of all runs meeting it: **{summary['meets_spec']:.1%}**.",
        "",
        "| experiment/controller | runs | meets spec | RMSE median | p90 | max | "
        "max T (°C) | faults latched |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key, row in summary["per_controller"].items():
        lines.append(
            f"| {key} | {row['runs']} | {row['meets_spec']:.1%} | {row['rmse_median']:.3f} | "
            f"{row['rmse_p90']:.3f} | {row['rmse_max']:.3f} | {row['max_temperature']:.1f} | "
            f"{row['faults_latched']} |")
    return lines


def _usable_out_dir(out: str | os.PathLike[str]) -> Path:
    """``out`` usable (checked before the study runs), or a ``ValueError``.

    Nothing is created (an argument refused later, e.g. an unreachable scheduler, leaves no
    trace): an existing ``out`` must be a writable directory, a new one must have a writable
    directory as its nearest existing ancestor (:func:`write_report` creates it).
    """
    raw = os.fspath(out)
    if not str(raw).strip():
        raise ValueError(f"out={raw!r} is empty: name the output directory explicitly")
    path = Path(raw)
    if path.exists() and not path.is_dir():
        raise ValueError(f"out={raw!r} is an existing file, not a directory")
    probe_dir = path.absolute()
    while not probe_dir.exists():
        probe_dir = probe_dir.parent
    if not probe_dir.is_dir():
        raise ValueError(f"out={raw!r} is not a writable directory: {str(probe_dir)!r} is a file")
    try:
        probe = tempfile.NamedTemporaryFile(dir=probe_dir, prefix=".smampc-write-test-")
        probe.close()
    except OSError as exc:
        raise ValueError(f"out={raw!r} is not a writable directory: {exc}") from exc
    return path


def robustness_main(*, n: int, out: Path, scheduler: str | None, workers: int,
                    seed: int, connect_timeout: float = CONNECT_TIMEOUT,
                    full: bool = False,
                    controllers: Sequence[str] = CONTROLLERS,
                    config: str | os.PathLike[str] | None = None) -> int:
    """The ``smampc robustness`` command: run the study and write the report.

    Parameters
    ----------
    n : int
        Number of perturbed wires (≥ 1).
    out : Path
        Output directory (checked before the study runs, created by :func:`write_report`).
    scheduler : str or None
        Dask scheduler address, ``"synchronous"``, or None for a local cluster
        (:func:`run_study`).
    workers : int
        Local worker processes (≥ 1).
    seed : int
        Master seed (≥ 0).
    connect_timeout : float
        Seconds to wait for ``scheduler`` (> 0).
    full : bool
        Run the ``long`` experiment at its full size (:data:`LONG_DURATION_FULL`, 10 minutes)
        instead of the CI size (:data:`LONG_DURATION`).
    controllers : sequence of str
        Subset of :data:`AVAILABLE_CONTROLLERS`.
    config : path, optional
        A design file (:func:`smampc.design.load_design`): every wire's sample time and
        current limit, the identified orders and the adaptive GPC's settings are the
        design's (:meth:`smampc.design.Design.experiment_inputs`).

    Returns
    -------
    int
        0 when every run is free of safety violations, 1 otherwise, 2 on invalid arguments,
        an unusable ``out`` (checked before the study runs), a missing ``robustness``
        extra or an unreachable ``scheduler`` (one line on stderr, no traceback).
    """
    try:
        extra: dict[str, Any] = {}
        if config is not None:
            from smampc.design import load_design

            design = load_design(config)
            extra["gpc_settings"] = design.controller
            extra["identification"] = tuple(design.experiment_inputs(i)[1]
                                            for i in quick_identification())
        settings = RobustnessSettings(
            n=n, seed=seed, long_duration=LONG_DURATION_FULL if full else LONG_DURATION,
            controllers=tuple(controllers), **extra)
        workers = check_int("workers", workers, 1)
        connect_timeout = check_range("connect_timeout", connect_timeout, 0.0, lo_open=True)
        out = _usable_out_dir(out)
    except (TypeError, ValueError) as exc:
        print(f"smampc robustness: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        records = run_study(settings, scheduler=scheduler, workers=workers,
                            connect_timeout=connect_timeout)
    except (SchedulerUnavailableError, MissingExtraError) as exc:
        print(f"smampc robustness: {exc}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    summary = summarize(records, settings.spec)
    write_report(Path(out), settings, records, summary, wall, workers)
    v = summary["violations"]["total"]
    print(f"smampc robustness: {summary['runs']} runs in {wall:.1f} s, {v} safety violations, "
          f"{summary['meets_spec']:.1%} meet the spec; report in {out}/report.md")
    return 0 if v == 0 else 1


