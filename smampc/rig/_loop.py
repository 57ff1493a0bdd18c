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
    if (duration is None) == (n_steps is None):
        raise ValueError(f"duration={duration!r}, n_steps={n_steps!r}: give exactly one")
    n = (max(1, round(check_range("duration", duration, 0.0, lo_open=True) / dt))
         if n_steps is None else check_int("n_steps", n_steps, 1))
    policy = OverrunPolicy() if overrun is None else overrun
    max_late = policy.max_lateness
    if max_late is None:
        wd = getattr(getattr(getattr(supervisor, "settings", None), "watchdog", None),
                     "max_age", None)
        max_late = float(wd) if wd is not None else 3.5 * dt
    threshold = policy.threshold * dt
    horizon = check_int("controller.horizon", getattr(controller, "horizon", 0), 0)
    if reset:
        controller.reset()
        sup_reset = getattr(supervisor, "reset", None)
        if callable(sup_reset):
            sup_reset()
    tracker = getattr(controller, "track", None)
    clock = rig.clock
    i_max = float(rig.i_max)

    t_nom: FloatArray = dt * np.arange(n, dtype=float)
    ref_all = np.asarray(reference(t_nom), dtype=float)
    offsets = dt * np.arange(horizon + 1)
    cols = {c: np.full(n, np.nan) for c in ("measured", "command", "current", "position",
                                             "temperature", "martensite", "power")}
    diag: dict[str, FloatArray] = {c: np.full(n, np.nan) for c in (
        "overrun", "cut", "adc_code", "resistance", "rig_current")}
    tim = {c: np.full(n, np.nan) for c in TIMING_COLUMNS}
    events: list[dict[str, Any]] = []
    n_done = 0
    interrupted = False
    latched = False
    consecutive = 0
    sq_err = 0.0
    cpu0 = time.process_time()
    sim_cpu0 = float(getattr(rig, "sim_cpu_s", 0.0))
    load0 = os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3

    sched = _enter_realtime(realtime_priority)
    gc.collect()
    gc_was_enabled = gc.isenabled()
    gc.disable()
    rig.start()
    t_start = clock.now()
    next_report = progress_interval
    try:
        for k in range(n):
            deadline = t_start + k * dt
            clock.sleep_until(deadline)
            t_wake = clock.now()
            s = rig.read()
            y = float(s.measured)
            w = np.asarray(reference(t_nom[k] + offsets), dtype=float)
            c0 = time.perf_counter()
            u_ctrl = float(controller.step(y, w))
            u = u_ctrl
            if supervisor is not None:
                u = float(supervisor(u_ctrl, y, float(s.time - t_start)))
            compute = time.perf_counter() - c0
            # what the latch and the drive allow; the lateness is judged at the write
            if not math.isfinite(u):
                u = 0.0
            u = min(max(u, 0.0), i_max)
            if latched:
                u = 0.0
            t_write = rig.write(u)
            late = t_write - deadline
            is_over = late > threshold
            consecutive = consecutive + 1 if is_over else 0
            if is_over:
                events.append({"time": float(t_nom[k]), "kind": "OVERRUN",
                               "detail": f"command written {1e3 * late:.2f} ms after the "
                                         f"deadline (limit {1e3 * threshold:.2f} ms)",
                               "action": "command written; counted"})
            if not latched and is_over and (consecutive >= policy.latch_after
                                            or late > max_late):
                latched = True
                rig.write(0.0)
                u = 0.0
                events.append({"time": float(t_nom[k]), "kind": "OVERRUN_LATCHED",
                               "detail": f"{consecutive} consecutive overrun(s), last "
                                         f"{1e3 * late:.2f} ms late (latch after "
                                         f"{policy.latch_after} or > {1e3 * max_late:.1f} ms)",
                               "action": "current cut to 0 A for the rest of the run"})
            if tracker is not None and abs(u - u_ctrl) > 1e-9 * max(1.0, abs(u_ctrl)):
                tracker(u)
            # log
            cols["measured"][k] = y
            cols["command"][k] = u_ctrl
            cols["current"][k] = u
            for key in ("position", "temperature", "martensite", "power"):
                cols[key][k] = float(s.truth.get(key, math.nan))
            diag["overrun"][k] = float(is_over)
            diag["cut"][k] = float(latched)
            diag["adc_code"][k] = math.nan if s.adc_code is None else float(s.adc_code)
            diag["resistance"][k] = s.resistance
            diag["rig_current"][k] = s.current
            info = getattr(controller, "info", None)
            if info:
                for key, val in info.items():
                    arr = diag.get(key)
                    if arr is None:
                        arr = diag[key] = np.full(n, np.nan)
                    arr[k] = float(val)
            tim["deadline"][k] = deadline - t_start
            tim["wake"][k] = t_wake - t_start
            tim["read"][k] = s.time - t_start
            tim["write"][k] = t_write - t_start
            tim["compute"][k] = compute
            tim["lateness"][k] = late
            n_done = k + 1
            e = ref_all[k] - y
            if math.isfinite(e):
                sq_err += e * e
            if progress is not None and t_wake - t_start >= next_report:
                next_report += progress_interval
                progress({"elapsed": t_wake - t_start, "k": float(k), "n": float(n),
                          "rmse": math.sqrt(sq_err / n_done),
                          "period": (tim["wake"][k] - tim["wake"][k - 1]) if k else math.nan,
                          "compute": compute, "overruns": float(np.nansum(diag["overrun"]))})
    except KeyboardInterrupt:
        interrupted = True
    finally:
        rig.write(0.0)  # the current is cut first, whatever happened
        if gc_was_enabled:
            gc.enable()
        _leave_realtime(sched)
    wall = clock.now() - t_start
    cpu = time.process_time() - cpu0
    sim_cpu = float(getattr(rig, "sim_cpu_s", 0.0)) - sim_cpu0
    load1 = os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3

    m = n_done
    tim = {c: v[:m] for c, v in tim.items()}
    over = diag["overrun"][:m].astype(bool)
    stats = timing_stats(tim, dt, over, threshold=policy.threshold)
    stats["overruns"]["latched"] = bool(latched)
    stats["overruns"]["policy"] = {"threshold": policy.threshold,
                                   "latch_after": policy.latch_after, "max_lateness_s": max_late}
    stats["cpu"] = {
        "process_s": cpu, "simulator_s": sim_cpu, "wall_s": wall,
        "process_fraction": cpu / wall if wall > 0 else math.nan,
        "loop_fraction": (cpu - sim_cpu) / wall if wall > 0 else math.nan,
        "note": "fractions of one core; loop = process minus the simulated wire's integration",
    }
    stats["interrupted"] = interrupted
    stats["scheduling"] = sched["report"]
    stats["clock"] = getattr(clock, "name", type(clock).__name__)
    stats["machine"] = {"cpus": os.cpu_count(), "loadavg_start": list(load0),
                        "loadavg_end": list(load1), "python": sys.version.split()[0]}
    stats["rmse_mm"] = math.sqrt(sq_err / m) if m else math.nan

    result = SimResult(
        time=t_nom[:m], reference=ref_all[:m],
        **{c: v[:m] for c, v in cols.items()},
        diagnostics={c: v[:m] for c, v in diag.items()},
        metadata={"dt": dt, "n_steps": m, "n_planned": n, "controller": type(controller).__name__,
                  "controller_horizon": horizon, "plant": type(rig).__name__,
                  "reference": reference.to_dict() if isinstance(reference, Reference)
                  else {"type": getattr(reference, "__name__", type(reference).__name__)},
                  "metric_window": list(reference.window()) if isinstance(reference, Reference)
                  else [0.0, math.inf],
                  "i_max": i_max, "interrupted": interrupted, "wall_time_s": wall,
                  **(rig.describe() if hasattr(rig, "describe") else {}), **metadata},
        events=[],
    )
    source = supervisor if supervisor is not None else getattr(controller, "supervisor", None)
    all_events = events + _supervisor_events(source)
    result.events = all_events
    return RigRun(result=result, timing=tim, stats=stats, interrupted=interrupted,
                  events=all_events)
