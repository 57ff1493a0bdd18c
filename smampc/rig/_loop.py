"""The real-time loop: absolute deadlines, overrun accounting, safe stop, timing statistics.

One sample ``k`` (nominal time ``t_k = k Ts``, deadline ``d_k = t_start + k Ts`` on the rig's
clock)::

    sleep until d_k               (absolute deadline: no drift, no busy-wait)
    s = rig.read()                (measurement and its timestamp)
    u = controller.step(y, w)     (w = r(t_k + j Ts), j = 0 … horizon)
    u = supervisor(u, y, t)       (optional: smampc.safety.Supervisor, actual times)
    rig.write(u)                  (t_write)

*Overrun*: sample ``k`` overruns when its command is written more than ``threshold · Ts``
(default 20 %) after ``d_k``. The deadlines stay on the grid: a late sample does not shift the
next deadline (no drift); when the loop is more than a period late the next sample starts at
once (never skipped, so the controller's sample count and the reference stay aligned) and is
late too.

*Overrun policy* (:class:`OverrunPolicy`), wired to the safety rules: a late command has been
held longer than Ts, i.e. the controller's model of the loop no longer holds and the wire
integrates current it did not plan. ``latch_after`` consecutive overruns (default 3), or one
sample written more than ``max_lateness`` after its deadline (default: the supervisor's
watchdog ``max_age``, else 3.5 Ts — the age after which ``Supervisor.command_at`` would drop
a command), **latch a current cut**: 0 A is written at once and on every later sample of the
run (the controller keeps stepping on the measurements, told the applied 0 A through
``track`` when it has one). Only a new run clears the latch. A single overrun is counted and
logged, and its command is still written: it is the freshest one there is. The supervisor, if
any, sees the actual measurement times, so its thermal estimate integrates the current over
the real (late) intervals.

*Ctrl-C* (``KeyboardInterrupt``) or any exception: 0 A is written first, then the samples
completed so far are returned (``interrupted=True``) — the log stays complete up to the last
written command; other exceptions are re-raised after the cut.
"""

from __future__ import annotations

import gc
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smampc._lib.validation import check_int, check_range
from smampc.rig._base import Rig
from smampc.sim import Reference, SimResult

__all__ = ["OverrunPolicy", "RigRun", "run_realtime", "timing_stats"]

FloatArray = NDArray[np.float64]

#: Per-sample timing columns of :attr:`RigRun.timing` (s on the rig clock, relative to start).
TIMING_COLUMNS = ("deadline", "wake", "read", "write", "compute", "lateness")


@dataclass(frozen=True)
class OverrunPolicy:
    """When a late loop cuts the current (see the module docstring).

    Parameters
    ----------
    threshold : float
        A sample overruns when its command is written more than ``threshold · Ts`` after its
        deadline; in (0, 10]. Default 0.2 (20 %).
    latch_after : int
        Consecutive overruns that latch the current cut (≥ 1). Default 3.
    max_lateness : float, optional
        s; one command written later than this after its deadline latches the cut at once.
        Default: the supervisor's watchdog ``max_age``, else ``3.5 Ts``.
    """

    threshold: float = 0.2
    latch_after: int = 3
    max_lateness: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "threshold",
                           check_range("threshold", self.threshold, 0.0, 10.0, lo_open=True))
        object.__setattr__(self, "latch_after", check_int("latch_after", self.latch_after, 1))
        if self.max_lateness is not None:
            object.__setattr__(self, "max_lateness", check_range(
                "max_lateness", self.max_lateness, 0.0, lo_open=True))


@dataclass
class RigRun:
    """A real-time run.

    Attributes
    ----------
    result : SimResult
        The signals on the nominal grid ``t_k = k Ts`` (``command``: the controller's output;
        ``current``: what was written to the drive after the supervisor and the overrun
        latch; ``position``/``temperature``/``martensite``/``power``: the simulator's truth,
        NaN on a real rig) and diagnostics (the controller's ``info``, ``overrun``,
        ``cut``, the rig's ``adc_code``, ``resistance``, ``rig_current``).
    timing : dict of str to ndarray
        Per sample, s: ``deadline``, ``wake``, ``read``, ``write`` (relative to the start),
        ``compute`` (controller + supervisor), ``lateness`` (write − deadline).
    stats : dict
        :func:`timing_stats` (what ``timing.json`` holds).
    interrupted : bool
        Stopped by Ctrl-C before the end.
    events : list of dict
        Overrun and latch events (``time``, ``kind``, ``detail``, ``action``), then the
        supervisor's.
    """

    result: SimResult
    timing: dict[str, FloatArray]
    stats: dict[str, Any]
    interrupted: bool = False
    events: list[dict[str, Any]] = field(default_factory=list)


def _pct(a: FloatArray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else math.nan


def _summary(a: FloatArray) -> dict[str, float]:
    return {"p50": _pct(a, 50), "p99": _pct(a, 99), "max": float(np.max(a)) if a.size
            else math.nan, "mean": float(np.mean(a)) if a.size else math.nan}


def timing_stats(timing: dict[str, FloatArray], dt: float, overrun: FloatArray,
                 *, threshold: float) -> dict[str, Any]:
    """Period, jitter, compute and overrun figures of a run (s; the ``timing.json`` body).

    ``period`` is the difference of successive wake-ups; ``jitter`` is ``period − Ts``
    (``p99_abs``: the 99th percentile of its magnitude); ``wake_latency`` is wake − deadline;
    ``latency`` is write − deadline (what the overrun rule measures).

    Parameters
    ----------
    timing : dict of str to ndarray
        Per sample, s: at least ``deadline``, ``wake``, ``compute`` and ``lateness``
        (:data:`TIMING_COLUMNS`).
    dt : float
        Sample time Ts, s.
    overrun : array_like of bool, shape (n,)
        Which samples overran.
    threshold : float
        The overrun threshold as a fraction of Ts (:attr:`OverrunPolicy.threshold`).

    Returns
    -------
    dict
        ``ts_s``, ``n_samples``, and p50/p99/max/mean summaries (s) of ``period_s``,
        ``wake_latency_s``, ``compute_s``, ``latency_s``; ``jitter_s`` (``p99_abs``,
        ``max_abs``, ``std``); ``overruns`` (``threshold_s``, ``count``, ``longest_s``,
        ``longest_consecutive``). NaN where there are no samples.
    """
    wake = timing["wake"]
    period = np.diff(wake)
    jitter = period - dt
    late = timing["lateness"]
    over = np.asarray(overrun, dtype=bool)
    longest_run = 0
    run = 0
    for flag in over:
        run = run + 1 if flag else 0
        longest_run = max(longest_run, run)
    return {
        "ts_s": dt,
        "n_samples": int(wake.size),
        "period_s": _summary(period),
        "jitter_s": {"p99_abs": _pct(np.abs(jitter), 99),
                     "max_abs": float(np.max(np.abs(jitter))) if jitter.size else math.nan,
                     "std": float(np.std(jitter)) if jitter.size else math.nan},
        "wake_latency_s": _summary(wake - timing["deadline"]),
        "compute_s": _summary(timing["compute"]),
        "latency_s": _summary(late),
        "overruns": {"threshold_s": threshold * dt, "count": int(np.sum(over)),
                     "longest_s": float(np.max(late[over])) if np.any(over) else 0.0,
                     "longest_consecutive": int(longest_run)},
    }


def _supervisor_events(source: Any) -> list[dict[str, Any]]:
    out = []
    for ev in getattr(source, "events", None) or []:
        kind = getattr(ev, "kind", "")
        out.append({"time": float(getattr(ev, "time", math.nan)),
                    "kind": getattr(kind, "name", str(kind)),
                    "detail": str(getattr(ev, "detail", "")),
                    "action": str(getattr(ev, "action", ""))})
    return out


def _enter_realtime(priority: int | None) -> dict[str, Any]:
    """Switch this process to SCHED_FIFO at ``priority`` if asked and allowed."""
    if priority is None:
        return {"report": "normal (SCHED_OTHER)", "restore": None}
    prio = check_int("realtime_priority", priority, 1, 99)
    if not hasattr(os, "sched_setscheduler"):
        return {"report": "normal: SCHED_FIFO is not available on this system", "restore": None}
    try:
        old = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except OSError as exc:
        return {"report": f"normal: SCHED_FIFO refused ({exc.strerror})", "restore": None}
    return {"report": f"SCHED_FIFO priority {prio}", "restore": old}


def _leave_realtime(sched: dict[str, Any]) -> None:
    old = sched.get("restore")
    if old is not None:
        try:
            os.sched_setscheduler(0, old[0], old[1])
        except OSError:  # pragma: no cover - restoring a lower priority is always allowed
            pass


def _sample_count(dt: float, duration: float | None, n_steps: int | None) -> int:
    """The run's length in samples from exactly one of ``duration`` (s) and ``n_steps``."""
    if (duration is None) == (n_steps is None):
        raise ValueError(f"duration={duration!r}, n_steps={n_steps!r}: give exactly one")
    if n_steps is None:
        return max(1, round(check_range("duration", duration, 0.0, lo_open=True) / dt))
    return check_int("n_steps", n_steps, 1)


def _max_lateness(policy: OverrunPolicy, supervisor: Any, dt: float) -> float:
    """The lateness (s) past which one late command latches the cut: the policy's, else the
    supervisor's watchdog ``max_age``, else ``3.5 Ts``."""
    if policy.max_lateness is not None:
        return policy.max_lateness
    wd = getattr(getattr(getattr(supervisor, "settings", None), "watchdog", None),
                 "max_age", None)
    return float(wd) if wd is not None else 3.5 * dt


def _reset(controller: Any, supervisor: Any) -> None:
    """Reset the controller, and the supervisor when it has a ``reset``."""
    controller.reset()
    sup_reset = getattr(supervisor, "reset", None)
    if callable(sup_reset):
        sup_reset()


def _allowed(u: float, i_max: float, latched: bool) -> float:
    """What the drive may be given: a non-finite command → 0 A, then clamped to
    ``[0, i_max]``; 0 A while the overrun cut is latched."""
    if not math.isfinite(u):
        u = 0.0
    u = min(max(u, 0.0), i_max)
    return 0.0 if latched else u


@dataclass
class _OverrunLatch:
    """The overrun policy's state over a run (see the module docstring).

    Attributes
    ----------
    policy : OverrunPolicy
    threshold : float
        s; a command written later than this after its deadline is an overrun.
    max_late : float
        s; one command this late latches the cut at once.
    consecutive : int
        Overruns in a row up to the last sample.
    latched : bool
        The current cut is latched (until the end of the run).
    events : list of dict
        ``OVERRUN`` and ``OVERRUN_LATCHED`` events.
    """

    policy: OverrunPolicy
    threshold: float
    max_late: float
    consecutive: int = 0
    latched: bool = False
    events: list[dict[str, Any]] = field(default_factory=list)

    def judge(self, t: float, late: float) -> tuple[bool, bool]:
        """Account a command written ``late`` s after its deadline (nominal time ``t``, s).

        Returns
        -------
        is_over : bool
            The sample overran.
        cut_now : bool
            This sample latched the cut (the caller writes 0 A at once).
        """
        is_over = late > self.threshold
        self.consecutive = self.consecutive + 1 if is_over else 0
        if is_over:
            self.events.append({"time": t, "kind": "OVERRUN",
                                "detail": f"command written {1e3 * late:.2f} ms after the "
                                          f"deadline (limit {1e3 * self.threshold:.2f} ms)",
                                "action": "command written; counted"})
        cut_now = (not self.latched and is_over
                   and (self.consecutive >= self.policy.latch_after or late > self.max_late))
        if cut_now:
            self.latched = True
            self.events.append({
                "time": t, "kind": "OVERRUN_LATCHED",
                "detail": f"{self.consecutive} consecutive overrun(s), last {1e3 * late:.2f} ms "
                          f"late (latch after {self.policy.latch_after} or > "
                          f"{1e3 * self.max_late:.1f} ms)",
                "action": "current cut to 0 A for the rest of the run"})
        return is_over, cut_now


class _RunLog:
    """The per-sample log of a run: signals, diagnostics, timing (relative to ``t_start``)
    and the running squared tracking error."""

    def __init__(self, n: int, reference: FloatArray) -> None:
        self.n = n
        self.reference = reference
        self.cols = {c: np.full(n, np.nan) for c in ("measured", "command", "current",
                                                       "position", "temperature",
                                                       "martensite", "power")}
        self.diag: dict[str, FloatArray] = {c: np.full(n, np.nan) for c in (
            "overrun", "cut", "adc_code", "resistance", "rig_current")}
        self.tim = {c: np.full(n, np.nan) for c in TIMING_COLUMNS}
        self.n_done = 0
        self.sq_err = 0.0

    def record(self, k: int, s: Any, u_ctrl: float, u: float, *, is_over: bool,
               latched: bool, info: Any, times: tuple[float, ...]) -> None:
        """Log sample ``k``: measurement ``s``, the controller's command ``u_ctrl`` and the
        current written ``u`` (A), the overrun flags, the controller's ``info``, and
        ``times`` (s) in the order of :data:`TIMING_COLUMNS`."""
        y = float(s.measured)
        self.cols["measured"][k] = y
        self.cols["command"][k] = u_ctrl
        self.cols["current"][k] = u
        for key in ("position", "temperature", "martensite", "power"):
            self.cols[key][k] = float(s.truth.get(key, math.nan))
        diag = self.diag
        diag["overrun"][k] = float(is_over)
        diag["cut"][k] = float(latched)
        diag["adc_code"][k] = math.nan if s.adc_code is None else float(s.adc_code)
        diag["resistance"][k] = s.resistance
        diag["rig_current"][k] = s.current
        if info:
            for key, val in info.items():
                arr = diag.get(key)
                if arr is None:
                    arr = diag[key] = np.full(self.n, np.nan)
                arr[k] = float(val)
        for col, value in zip(TIMING_COLUMNS, times, strict=True):
            self.tim[col][k] = value
        self.n_done = k + 1
        e = self.reference[k] - y
        if math.isfinite(e):
            self.sq_err += e * e

    def progress(self, k: int, elapsed: float, compute: float) -> dict[str, float]:
        """The ``progress`` callback's figures after sample ``k``."""
        wake = self.tim["wake"]
        return {"elapsed": elapsed, "k": float(k), "n": float(self.n),
                "rmse": math.sqrt(self.sq_err / self.n_done),
                "period": (wake[k] - wake[k - 1]) if k else math.nan,
                "compute": compute, "overruns": float(np.nansum(self.diag["overrun"]))}
class _Loop:
    """One run's sample, in the order of the module docstring: sleep to the deadline, read,
    step the controller (and the supervisor), condition the command, write, judge the
    lateness (:class:`_OverrunLatch`), tell the controller the applied current, log."""

    def __init__(self, controller: Any, rig: Rig, reference: Any, supervisor: Any, *,
                 dt: float, t_nom: FloatArray, horizon: int, latch: _OverrunLatch,
                 log: _RunLog) -> None:
        self.controller, self.rig, self.reference = controller, rig, reference
        self.supervisor, self.dt, self.t_nom = supervisor, dt, t_nom
        self.latch, self.log = latch, log
        self.offsets = dt * np.arange(horizon + 1)
        self.tracker = getattr(controller, "track", None)
        self.clock = rig.clock
        self.i_max = float(rig.i_max)

    def sample(self, k: int, t_start: float) -> tuple[float, float]:
        """Run sample ``k`` of a run started at ``t_start`` (rig clock, s); return its wake-up
        time (rig clock, s) and compute time (controller + supervisor, s)."""
        deadline = t_start + k * self.dt
        self.clock.sleep_until(deadline)
        t_wake = self.clock.now()
        s = self.rig.read()
        y = float(s.measured)
        w = np.asarray(self.reference(self.t_nom[k] + self.offsets), dtype=float)
        c0 = time.perf_counter()
        u_ctrl = float(self.controller.step(y, w))
        u = u_ctrl
        if self.supervisor is not None:
            u = float(self.supervisor(u_ctrl, y, float(s.time - t_start)))
        compute = time.perf_counter() - c0
        # what the latch and the drive allow; the lateness is judged at the write
        u = _allowed(u, self.i_max, self.latch.latched)
        t_write = self.rig.write(u)
        late = t_write - deadline
        is_over, cut_now = self.latch.judge(float(self.t_nom[k]), late)
        if cut_now:
            self.rig.write(0.0)
            u = 0.0
        if self.tracker is not None and abs(u - u_ctrl) > 1e-9 * max(1.0, abs(u_ctrl)):
            self.tracker(u)
        self.log.record(k, s, u_ctrl, u, is_over=is_over, latched=self.latch.latched,
                        info=getattr(self.controller, "info", None),
                        times=(deadline - t_start, t_wake - t_start, s.time - t_start,
                               t_write - t_start, compute, late))
        return t_wake, compute


def _usage(rig: Rig) -> tuple[float, float, tuple[float, ...]]:
    """Process CPU time (s), the simulated wire's own CPU time (s) and the load averages."""
    load = os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3
    return time.process_time(), float(getattr(rig, "sim_cpu_s", 0.0)), load


def _run_stats(log: _RunLog, *, dt: float, latch: _OverrunLatch, usage0: tuple[Any, ...],
               usage1: tuple[Any, ...], wall: float, interrupted: bool, sched: dict[str, Any],
               clock: Any) -> tuple[dict[str, FloatArray], dict[str, Any]]:
    """The completed samples' timing columns and ``timing.json``: :func:`timing_stats`, the
    latch and policy, CPU use, scheduling, clock, machine and the tracking RMSE (mm)."""
    m = log.n_done
    tim = {c: v[:m] for c, v in log.tim.items()}
    over = log.diag["overrun"][:m].astype(bool)
    policy = latch.policy
    stats = timing_stats(tim, dt, over, threshold=policy.threshold)
    stats["overruns"]["latched"] = bool(latch.latched)
    stats["overruns"]["policy"] = {"threshold": policy.threshold,
                                   "latch_after": policy.latch_after,
                                   "max_lateness_s": latch.max_late}
    cpu = usage1[0] - usage0[0]
    sim_cpu = usage1[1] - usage0[1]
    stats["cpu"] = {
        "process_s": cpu, "simulator_s": sim_cpu, "wall_s": wall,
        "process_fraction": cpu / wall if wall > 0 else math.nan,
        "loop_fraction": (cpu - sim_cpu) / wall if wall > 0 else math.nan,
        "note": "fractions of one core; loop = process minus the simulated wire's integration",
    }
    stats["interrupted"] = interrupted
    stats["scheduling"] = sched["report"]
    stats["clock"] = getattr(clock, "name", type(clock).__name__)
    stats["machine"] = {"cpus": os.cpu_count(), "loadavg_start": list(usage0[2]),
                        "loadavg_end": list(usage1[2]), "python": sys.version.split()[0]}
    stats["rmse_mm"] = math.sqrt(log.sq_err / m) if m else math.nan
    return tim, stats


def _sim_result(log: _RunLog, t_nom: FloatArray, *, controller: Any, rig: Rig,
                reference: Any, dt: float, horizon: int, i_max: float, wall: float,
                interrupted: bool, metadata: dict[str, Any]) -> SimResult:
    """The completed samples as a :class:`~smampc.sim.SimResult` on the nominal grid."""
    m = log.n_done
    is_ref = isinstance(reference, Reference)
    return SimResult(
        time=t_nom[:m], reference=log.reference[:m],
        **{c: v[:m] for c, v in log.cols.items()},
        diagnostics={c: v[:m] for c, v in log.diag.items()},
        metadata={"dt": dt, "n_steps": m, "n_planned": log.n,
                  "controller": type(controller).__name__,
                  "controller_horizon": horizon, "plant": type(rig).__name__,
                  "reference": reference.to_dict() if is_ref
                  else {"type": getattr(reference, "__name__", type(reference).__name__)},
                  "metric_window": list(reference.window()) if is_ref else [0.0, math.inf],
                  "i_max": i_max, "interrupted": interrupted, "wall_time_s": wall,
                  **(rig.describe() if hasattr(rig, "describe") else {}), **metadata},
        events=[],
    )


def run_realtime(
    controller: Any,
    rig: Rig,
    reference: Reference | Callable[[FloatArray], FloatArray],
    *,
    dt: float,
    duration: float | None = None,
    n_steps: int | None = None,
    supervisor: Any = None,
    overrun: OverrunPolicy | None = None,
    reset: bool = True,
    progress: Callable[[dict[str, float]], None] | None = None,
    progress_interval: float = 1.0,
    realtime_priority: int | None = None,
    **metadata: Any,
) -> RigRun:
    """Run ``controller`` on ``rig`` in real time at ``dt`` (see the module docstring).

    Parameters
    ----------
    controller : Controller
        ``reset()``, ``step(y, w_future) -> u`` (A), ``horizon``; optional ``info`` and
        ``track(u_applied)``.
    rig : Rig
        Started here (``rig.start()``); not closed (the caller owns it), but left at 0 A.
    reference : Reference or callable
        ``r(t)`` in mm on the nominal grid.
    dt : float
        Sample time Ts, s.
    duration, n_steps : optional
        Give exactly one: s (``n = round(duration/dt)``) or samples.
    supervisor : callable, optional
        ``supervisor(u, y, t) -> u`` (e.g. :class:`smampc.safety.Supervisor`; reset with the
        controller), called with the measurement's time relative to the start.
    overrun : OverrunPolicy, optional
    reset : bool
        Reset the controller (and supervisor) first.
    progress : callable, optional
        Called about every ``progress_interval`` s of run time with ``elapsed`` (s), ``k``,
        ``rmse`` (mm, so far), ``period`` and ``compute`` (s, last sample), ``overruns``.
    realtime_priority : int, optional
        Run the loop under ``SCHED_FIFO`` at this priority (1–99; Linux, needs root or
        CAP_SYS_NICE) and restore the policy after; if refused, the run goes on at the normal
        priority and ``timing.json`` says so. The garbage collector is paused during every
        run (collected before), so no collection lands inside a sample.
    **metadata
        Added to ``result.metadata``.

    Returns
    -------
    RigRun
    """
    dt = check_range("dt", dt, 0.0, 3600.0, lo_open=True)
    n = _sample_count(dt, duration, n_steps)
    policy = OverrunPolicy() if overrun is None else overrun
    latch = _OverrunLatch(policy, policy.threshold * dt, _max_lateness(policy, supervisor, dt))
    horizon = check_int("controller.horizon", getattr(controller, "horizon", 0), 0)
    if reset:
        _reset(controller, supervisor)
    t_nom: FloatArray = dt * np.arange(n, dtype=float)
    log = _RunLog(n, np.asarray(reference(t_nom), dtype=float))
    loop = _Loop(controller, rig, reference, supervisor, dt=dt, t_nom=t_nom, horizon=horizon,
                 latch=latch, log=log)
    clock = rig.clock
    interrupted = False
    usage0 = _usage(rig)

    sched = _enter_realtime(realtime_priority)
    gc.collect()
    gc_was_enabled = gc.isenabled()
    gc.disable()
    rig.start()
    t_start = clock.now()
    next_report = progress_interval
    try:
        for k in range(n):
            t_wake, compute = loop.sample(k, t_start)
            if progress is not None and t_wake - t_start >= next_report:
                next_report += progress_interval
                progress(log.progress(k, t_wake - t_start, compute))
    except KeyboardInterrupt:
        interrupted = True
    finally:
        rig.write(0.0)  # the current is cut first, whatever happened
        if gc_was_enabled:
            gc.enable()
        _leave_realtime(sched)
    wall = clock.now() - t_start
    tim, stats = _run_stats(log, dt=dt, latch=latch, usage0=usage0, usage1=_usage(rig),
                            wall=wall, interrupted=interrupted, sched=sched, clock=clock)
    result = _sim_result(log, t_nom, controller=controller, rig=rig, reference=reference,
                         dt=dt, horizon=horizon, i_max=loop.i_max, wall=wall,
                         interrupted=interrupted, metadata=metadata)
    source = supervisor if supervisor is not None else getattr(controller, "supervisor", None)
    all_events = latch.events + _supervisor_events(source)
    result.events = all_events
    return RigRun(result=result, timing=tim, stats=stats, interrupted=interrupted,
                  events=all_events)
